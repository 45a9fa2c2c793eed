"""The planner interface shared by the exact solver, CB-AMS and MCTS (receding horizon).

Each step, the online classifier hands the current node ``(s, b, e, k)`` to
:meth:`Planner.plan`, executes the returned action, observes and updates the belief
(eq. (2)); the next call plans from the reached node (planners keep what they learnt, a
subtree or a policy, keyed by node).  :meth:`Planner.reset` starts a new episode.  The
registry :func:`~activeclass_ros.core.solvers.make_planner` builds a planner by name, and
:func:`~activeclass_ros.core.episode.play_episode` runs one closed loop.
"""

from __future__ import annotations

import dataclasses
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

from .exact import ExactSolution, solve_exact
from .outcome import REASONS, Outcome
from .problem import ClassificationProblem, Node


@dataclass(frozen=True)
class PlanResult:
    """A planner's answer at one node.

    ``action`` is ``None`` exactly when the node is terminal: ``outcome`` then says why (see
    :mod:`~activeclass_ros.core.outcome`), ``reason`` says it in words and ``value`` is the
    node's exact value (1 when classified, else 0).
    """

    action: int | None
    value: float
    simulations: int = 0
    seconds: float = 0.0
    reason: str = ""
    stats: dict = field(default_factory=dict)
    outcome: Outcome = Outcome.OPEN


def terminal_result(problem: ClassificationProblem, node: Node) -> PlanResult | None:
    """The answer at a terminal node (no planning possible), else ``None``."""
    outcome = problem.outcome(node)
    if outcome == Outcome.OPEN:
        return None
    return PlanResult(None, outcome.value_of_node, reason=REASONS[outcome], outcome=outcome)


class Planner(ABC):
    """Chooses an action at a belief node; one instance per target and episode stream."""

    name: str = "planner"

    def __init__(self, problem: ClassificationProblem):
        self.problem = problem

    def plan(self, node: Node, deadline: float | None = None) -> PlanResult:
        """Best action at ``node``; ``deadline`` is a ``time.perf_counter()`` instant (or None)."""
        start = time.perf_counter()
        result = terminal_result(self.problem, node) or self._plan(node, deadline)
        return dataclasses.replace(result, seconds=time.perf_counter() - start)

    @abstractmethod
    def _plan(self, node: Node, deadline: float | None) -> PlanResult:
        """Plan at a non-terminal node that has at least one available action."""

    def reset(self, seed: int | None = None) -> None:
        """A new episode starts: drop per-episode state (and restart the random stream at ``seed``)."""


class ExactPlanner(Planner):
    """Follows ``mu*`` of one unfolding; re-solves from the reached node when it is not in it."""

    name = "exact"

    def __init__(self, problem: ClassificationProblem):
        super().__init__(problem)
        self.solution: ExactSolution | None = None

    def _plan(self, node: Node, deadline: float | None) -> PlanResult:
        found = self.solution.policy_action(node) if self.solution is not None else None
        resolved = found is None
        if resolved:
            self.solution = solve_exact(self.problem, node)
            found = (self.solution.action, self.solution.value)
        action, value = found  # an open node with an available action: mu* has an action there
        return PlanResult(action, value, 0, stats={"resolved": resolved, "nodes": self.solution.n_nodes})

    def reset(self, seed: int | None = None) -> None:
        """Keep the unfolding: it is valid for every episode that starts at the same root."""
