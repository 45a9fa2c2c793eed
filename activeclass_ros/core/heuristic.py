"""The domain's default policy as a planner of its own: the baseline MCTS has to beat.

A problem may offer ``default_action(node, rng) -> int`` (looked up with ``getattr``, like the
``rollout`` hook; see :class:`~activeclass_ros.core.problem.ClassificationProblem`): an
informed policy that needs no search (wildlife: intercept and shadow the nearest animal
whose type is unsettled, :mod:`~activeclass_ros.domains.wildlife`).  MCTS runs it in its
rollouts and falls back on it when its search has no signal; :class:`HeuristicPlanner`
simply follows it, one call per decision, with ties broken by its seeded Generator.
"""

from __future__ import annotations

import numpy as np

from .planner import Planner, PlanResult
from .problem import ClassificationProblem, Node


class HeuristicPlanner(Planner):
    """Follows ``problem.default_action``; reports ``value`` NaN (it estimates nothing)."""

    name = "heuristic"

    def __init__(self, problem: ClassificationProblem, seed: int | None = 0):
        super().__init__(problem)
        policy = getattr(problem, "default_action", None)
        if not callable(policy):
            raise ValueError(f"planner 'heuristic': problem {problem.name!r} has no default policy "
                             "(default_action); use exact, ams or mcts")
        self._policy = policy
        self.rng = np.random.default_rng(seed)

    def _plan(self, node: Node, deadline: float | None) -> PlanResult:
        return PlanResult(int(self._policy(node, self.rng)), float("nan"))

    def reset(self, seed: int | None = None) -> None:
        """New episode: restart the tie-breaking stream at ``seed`` (when given)."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
