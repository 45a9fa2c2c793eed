"""Planner registry: ``make_planner(name, problem, ...)`` for the CLI, evaluation and nodes."""

from __future__ import annotations

import dataclasses
import importlib
import time

from .exact import solve_exact
from .planner import ExactPlanner, Planner
from .problem import ClassificationProblem

#: Names accepted by ``--solver`` / ``--planner`` and the classifier node's ``planner`` parameter.
PLANNER_NAMES = ("exact", "ams", "mcts", "heuristic")

#: Sampling planners: name -> (module under ``core``, class, default ``samples``).  They are
#: imported on first use, so that the exact solver's users never import numba.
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


def make_planner(name: str, problem: ClassificationProblem, *, samples: int | None = None,
                 seed: int | None = None, time_limit: float | None = None, **options) -> Planner:
    """Build the named planner for ``problem``.

    ``samples`` is CB-AMS's ``N_i`` (default 300) or MCTS's simulations per decision (default
    1000); ``time_limit`` is the per-decision wall-clock limit used when ``plan`` gets no
    deadline.  ``exact`` ignores all three; ``heuristic`` (the problem's ``default_action``,
    :mod:`~activeclass_ros.core.heuristic`) takes only ``seed``.  ``options`` are those of
    :data:`PLANNER_OPTIONS` (``None`` values mean the planner's default); another option is a
    ``ValueError``.
    """
    if name not in PLANNER_OPTIONS:
        raise ValueError(f"unknown planner {name!r} (choose from {', '.join(PLANNER_NAMES)})")
    options = {k: v for k, v in options.items() if v is not None}
    unknown = sorted(set(options) - set(PLANNER_OPTIONS[name]))
    if unknown:
        allowed = ", ".join(PLANNER_OPTIONS[name]) or "none"
        raise ValueError(f"planner {name!r} has no option {unknown[0]!r} (options: {allowed})")
    if name == "exact":
        return ExactPlanner(problem)
    if name == "heuristic":
        from .heuristic import HeuristicPlanner

        return HeuristicPlanner(problem, seed=seed)
    module, cls, default_samples = _SAMPLING[name]
    planner = getattr(importlib.import_module(f"{__package__}.{module}"), cls)
    return planner(problem, samples=default_samples if samples is None else samples, seed=seed,
                   time_limit=time_limit, **options)


def load_kernels(name: str, problem: ClassificationProblem, **planner_arguments) -> float:
    """Load the compiled kernels the named planner runs on ``problem`` (from numba's cache, or
    compiling them), so that a decision timed after this is the decision alone; returns the
    seconds it took.

    Loading is a throw-away run of the same code: for ``exact`` one layer of the unfolding
    and its DP (:func:`~activeclass_ros.core.exact.solve_exact` from the root moved to the
    last step, every kernel of a full solve with the same argument types); for the others a
    decision at the root by a planner of their own built with ``planner_arguments`` (those of
    :func:`make_planner`), so that a planner the caller builds afterwards starts as cold as
    before (a sampling planner's belief graph empty), minus the loading.
    """
    start = time.perf_counter()
    if name == "exact":
        last_step = dataclasses.replace(problem.root(), step=max(0, problem.horizon - 1))
        solve_exact(problem, last_step)
    else:
        make_planner(name, problem, **planner_arguments).plan(problem.root())
    return time.perf_counter() - start
