"""Planner registry: ``make_planner(name, problem, ...)`` for the CLI, evaluation and nodes."""

from __future__ import annotations

from .planner import ExactPlanner, Planner
from .problem import ClassificationProblem

#: Names accepted by ``--solver`` / ``--planner`` and the classifier node's ``planner`` parameter.
PLANNER_NAMES = ("exact",)


def make_planner(name: str, problem: ClassificationProblem, *, samples: int | None = None,
                 seed: int | None = None, time_limit: float | None = None) -> Planner:
    """Build the named planner for ``problem`` (``samples``/``seed`` are ignored by ``exact``)."""
    if name == "exact":
        return ExactPlanner(problem)
    raise ValueError(f"unknown planner {name!r} (choose from {', '.join(PLANNER_NAMES)})")
