"""The one planner description and the registry: ``make_planner(PlannerSettings(...), problem)``.

Every caller describes the planner it wants with a :class:`PlannerSettings` -- the command
line, the evaluation jobs (:mod:`~activeclass_ros.scaleout.jobs`), the classifier node's
parameters (:meth:`PlannerSettings.from_parameters`), a bag's recorded run -- and
:func:`make_planner` builds it, in the spirit of POMDPs.jl's ``solve(solver, problem)``.
"""

from __future__ import annotations

import dataclasses
import importlib
import time
import zlib
from dataclasses import dataclass, fields, replace
from typing import Any, Callable, Mapping

from .exact import solve_exact
from .planner import ExactPlanner, Planner
from .problem import ClassificationProblem

#: Names accepted by ``--solver`` / ``--planner`` and the classifier node's ``planner`` parameter.
PLANNER_NAMES = ("exact", "ams", "mcts", "heuristic")

#: Sampling planners: name -> (module under ``core``, class, default ``samples``).  They are
#: imported on first use, so that the exact solver's users never import their kernels.
_SAMPLING = {"ams": ("ams", "CBAMSPlanner", 300), "mcts": ("mcts", "MCTSPlanner", 1000)}

#: The options each sampling planner takes beside ``samples``, ``seed`` and ``time_limit``:
#: UCB1's ``exploration`` constant (both), CB-AMS's ``estimator`` (``max``, ``paper`` or
#: ``backup``), MCTS's ``backup`` (``bellman`` or ``mean``) and ``keep_statistics`` (keep the
#: node statistics across episodes; default true); see ``docs/planners.md``.
PLANNER_OPTIONS = {"exact": (), "ams": ("exploration", "estimator"),
                   "mcts": ("exploration", "backup", "keep_statistics"), "heuristic": ()}

#: CB-AMS estimators: the largest per-action mean at a finished node (default), as printed, or the
#: Bellman backup ``max_a sum_k p_k V(q'_k)`` over the memoised children.
ESTIMATORS = ("max", "paper", "backup")
#: MCTS backups: the partial Bellman backup (default), or the running mean of Algorithm 3.
BACKUPS = ("bellman", "mean")


#: Multiplier of the run seed in :meth:`PlannerSettings.for_target` (a prime: runs and targets do not collide).
PLANNER_SEED_STRIDE = 1_000_003


@dataclass(frozen=True)
class PlannerSettings:
    """Which planner, with what budget, seed, time limit and options: the one planner description.

    ``samples`` is CB-AMS's ``N_i`` or MCTS's simulations per decision (``None``: the planner's
    default, 300 or 1000); ``time_limit`` is the per-decision wall-clock limit in seconds used
    when ``plan`` gets no deadline (``None``: none).  ``exact`` ignores all three;
    ``heuristic`` (:mod:`~activeclass_ros.core.heuristic`) takes only ``seed``.  The options
    (``None``: the planner's default) are those of :data:`PLANNER_OPTIONS`; an unknown planner,
    or an option the planner does not take, is a ``ValueError`` here, when it is described.
    """

    planner: str
    samples: int | None = None
    seed: int | None = 0
    time_limit: float | None = None
    exploration: float | None = None
    estimator: str | None = None
    backup: str | None = None
    keep_statistics: bool | None = None

    def __post_init__(self):
        if self.planner not in PLANNER_OPTIONS:
            raise ValueError(f"unknown planner {self.planner!r} (choose from {', '.join(PLANNER_NAMES)})")
        given = [name for name in OPTION_NAMES if getattr(self, name) is not None]
        unknown = [name for name in given if name not in PLANNER_OPTIONS[self.planner]]
        if unknown:
            allowed = ", ".join(PLANNER_OPTIONS[self.planner]) or "none"
            raise ValueError(f"planner {self.planner!r} has no option {unknown[0]!r} (options: {allowed})")

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> PlannerSettings:
        """The settings of a classifier's parameter values (``planner``, ``samples``, ``seed``,
        ``deadline`` in seconds, 0 for none, and the options the planner takes; absent ones
        take their defaults): the node's parameters, or those a bag recorded."""
        planner = str(values["planner"])
        deadline = float(values.get("deadline") or 0.0)
        return cls(planner, int(values.get("samples", 1000)), int(values.get("seed", 0)), deadline or None,
                   **{name: values[name] for name in PLANNER_OPTIONS.get(planner, ()) if name in values})

    @property
    def options(self) -> dict[str, Any]:
        """The options given (not ``None``), by name."""
        return {name: getattr(self, name) for name in OPTION_NAMES if getattr(self, name) is not None}

    def for_target(self, target_id: str) -> PlannerSettings:
        """The same settings with a per-target seed, stable across runs (two targets' planners differ)."""
        seed = ((self.seed or 0) * PLANNER_SEED_STRIDE + zlib.crc32(target_id.encode())) % 2**31
        return replace(self, seed=seed)

    def describe(self) -> dict[str, Any]:
        """The settings as a results file records them (``seed`` apart: a job has its own)."""
        return {"solver": self.planner, "samples": None if self.planner == "exact" else self.samples,
                "time_limit": self.time_limit, "options": self.options}


#: The planner options, by name (the fields of :class:`PlannerSettings` after ``time_limit``).
OPTION_NAMES = tuple(f.name for f in fields(PlannerSettings))[4:]


def make_planner(settings: PlannerSettings, problem: ClassificationProblem) -> Planner:
    """Build the planner ``settings`` describe for ``problem``."""
    if settings.planner == "exact":
        return ExactPlanner(problem)
    if settings.planner == "heuristic":
        from .heuristic import HeuristicPlanner

        return HeuristicPlanner(problem, seed=settings.seed)
    module, cls, default_samples = _SAMPLING[settings.planner]
    planner = getattr(importlib.import_module(f"{__package__}.{module}"), cls)
    return planner(problem, samples=default_samples if settings.samples is None else settings.samples,
                   seed=settings.seed, time_limit=settings.time_limit, **settings.options)


def target_planners(settings: PlannerSettings, problem: ClassificationProblem) -> Callable[[str], Planner]:
    """The per-target planner factory of an online loop: target ``t``'s planner is
    ``make_planner(settings.for_target(t), problem)`` (each target its own stable seed)."""
    return lambda target_id: make_planner(settings.for_target(target_id), problem)


def load_kernels(settings: PlannerSettings, problem: ClassificationProblem) -> float:
    """Load the compiled kernels the planner ``settings`` describe runs on ``problem`` (from numba's
    cache, or compiling them), so that a decision timed after this is the decision alone and a
    first decision under a deadline is not cut short by loading; returns the seconds it took.
    ``activeclass solve`` reports them apart, the classifier node and the offline replay call it
    before their first target (so both plan that decision alike), and each scale-out worker once
    per kind of job.

    Loading is a throw-away run of the same code: for ``exact`` one layer of the unfolding and
    its DP (:func:`~activeclass_ros.core.exact.solve_exact` from the root moved to the last step,
    every kernel of a full solve with the same argument types); for the others a decision at the
    root within ``time_limit`` by a planner of their own, so that a planner the caller builds
    afterwards starts as cold as before (a sampling planner's belief graph empty), minus the
    loading.
    """
    start = time.perf_counter()
    if settings.planner == "exact":
        last_step = dataclasses.replace(problem.root(), step=max(0, problem.horizon - 1))
        solve_exact(problem, last_step)
    else:
        deadline = None if settings.time_limit is None else start + settings.time_limit
        make_planner(settings.for_target(""), problem).plan(problem.root(), deadline)
    return time.perf_counter() - start
