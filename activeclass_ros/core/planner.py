"""The planner interface shared by the exact solver, CB-AMS and MCTS (receding horizon).

Each step, the online classifier hands the current node ``(s, b, e, k)`` to
:meth:`Planner.plan`, executes the returned action, observes, updates the belief (eq. (2))
and calls :meth:`Planner.advance` so planners can keep what they learnt (a subtree, a
policy).  ``solve(planner, problem)`` is the one-shot form used by ``activeclass solve``.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

from .exact import ExactSolution, solve_exact
from .problem import ClassificationProblem, Node, Status


@dataclass(frozen=True)
class PlanResult:
    """A planner's answer at one node.

    ``action`` is ``None`` when the node is terminal (goal or unsafe), has no step left or no
    affordable action; ``reason`` then says which, ``stats["terminal"]`` names it (``goal``,
    ``unsafe``, ``horizon`` or ``cost``), and ``value`` is the node's exact value (1 at a goal,
    else 0).
    """

    action: int | None
    value: float
    simulations: int = 0
    seconds: float = 0.0
    reason: str = ""
    stats: dict = field(default_factory=dict)


def terminal_result(problem: ClassificationProblem, node: Node) -> PlanResult | None:
    """The answer at a node where no planning is possible, else ``None``."""
    status = problem.node_status(node)
    if status == Status.GOAL:
        return PlanResult(None, 1.0, reason="goal: the belief is already classified", stats={"terminal": "goal"})
    if status == Status.UNSAFE:
        return PlanResult(None, 0.0, reason="unsafe: the node is outside B_safe", stats={"terminal": "unsafe"})
    if node.step >= problem.horizon:
        return PlanResult(None, 0.0, reason="horizon reached: no step left", stats={"terminal": "horizon"})
    if len(problem.available_actions(node)) == 0:
        return PlanResult(None, 0.0, reason="cost exhausted: no action fits the cost bound", stats={"terminal": "cost"})
    return None


class Planner(ABC):
    """Chooses an action at a belief node; one instance per target and episode stream."""

    name: str = "planner"

    def __init__(self, problem: ClassificationProblem):
        self.problem = problem

    def plan(self, node: Node, deadline: float | None = None) -> PlanResult:
        """Best action at ``node``; ``deadline`` is a ``time.perf_counter()`` instant (or None)."""
        start = time.perf_counter()
        result = terminal_result(self.problem, node) or self._plan(node, deadline)
        return PlanResult(result.action, result.value, result.simulations,
                          time.perf_counter() - start, result.reason, result.stats)

    @abstractmethod
    def _plan(self, node: Node, deadline: float | None) -> PlanResult:
        """Plan at a non-terminal node that has at least one available action."""

    def advance(self, node: Node, action: int, next_node: Node) -> None:
        """The executed ``action`` led from ``node`` to ``next_node`` (default: forget nothing)."""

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
        action, value = found
        stats = {"resolved": resolved, "nodes": self.solution.n_nodes}
        return PlanResult(action if action >= 0 else None, value, 0, reason="" if action >= 0 else "no action", stats=stats)

    def reset(self, seed: int | None = None) -> None:
        """Keep the unfolding: it is valid for every episode that starts at the same root."""
