"""Planner registry: ``make_planner(name, problem, ...)`` for the CLI, evaluation and nodes."""

from __future__ import annotations

import importlib

from .planner import ExactPlanner, Planner
from .problem import ClassificationProblem

#: Names accepted by ``--solver`` / ``--planner`` and the classifier node's ``planner`` parameter.
PLANNER_NAMES = ("exact", "ams", "mcts")

#: Sampling planners: name -> (module under ``core``, class, default ``samples``).  They are
#: imported on first use, so that the exact solver's users never import numba.
_SAMPLING = {"ams": ("ams", "CBAMSPlanner", 300), "mcts": ("mcts", "MCTSPlanner", 1000)}


def make_planner(name: str, problem: ClassificationProblem, *, samples: int | None = None,
                 seed: int | None = None, time_limit: float | None = None) -> Planner:
    """Build the named planner for ``problem``.

    ``samples`` is CB-AMS's ``N_i`` (default 300) or MCTS's simulations per decision (default
    1000); ``time_limit`` is the per-decision wall-clock limit used when ``plan`` gets no
    deadline.  ``exact`` ignores all three.
    """
    if name == "exact":
        return ExactPlanner(problem)
    if name in _SAMPLING:
        module, cls, default_samples = _SAMPLING[name]
        planner = getattr(importlib.import_module(f"{__package__}.{module}"), cls)
        return planner(problem, samples=default_samples if samples is None else samples, seed=seed,
                       time_limit=time_limit)
    raise ValueError(f"unknown planner {name!r} (choose from {', '.join(PLANNER_NAMES)})")
