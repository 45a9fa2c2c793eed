"""Exact solver: cost-bounded unfolding (Algorithm 1) and the finite-horizon DP (Section 4.1).

The unfolding is layered: layer ``k`` holds the distinct nodes ``(s, b, e)`` reached after
``k`` actions (equal nodes merged, see :mod:`~activeclass_ros.core.node_merge`), so the DP
index ``i`` of the paper is ``H - k``.  Each layer comes from the last by one
:meth:`~activeclass_ros.core.problem.ClassificationProblem.successor_layer` call (expanded,
merged by hashing and classified; fused compiled kernels for explicit models,
:mod:`~activeclass_ros.core.expansion_kernel`); goal (``Q^yes``) and unsafe (``Q^no``) nodes
are terminal and not expanded (Algorithm 1, line 14).

The DP of Section 4.1 then runs backwards over the layers::

    P(q, i) = 1 on Q^yes,  0 on Q^no,  0 on Q^? when i = 0,
    P(q, i) = max_a sum_q' T(q, a, q') P(q', i - 1)   otherwise,

where only actions with ``e + C(s, a) <= D`` are available and an open node without an
available action has value 0.  ``mu*_i(q)`` is the maximising action (lowest index on ties).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .jit import njit
from .node_merge import MERGE_RESOLUTION
from .outcome import GOAL_CODE, OPEN_CODE, Outcome
from .problem import ClassificationProblem, Node


@dataclass
class Layer:
    """The distinct nodes after ``k`` actions, the edges into the next layer, and the DP result."""

    states: np.ndarray  # (n,)
    beliefs: np.ndarray  # (n, M)
    costs: np.ndarray  # (n,)
    outcome: np.ndarray  # (n,) Outcome codes of the nodes
    # Edges to layer k+1 (one per successor): parent index, action, probability, child index
    # (int32, as the compiled unfolding makes them: the DP kernel is then loaded for one signature)
    edge_parent: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int32))
    edge_action: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int32))
    edge_prob: np.ndarray = field(default_factory=lambda: np.zeros(0))
    edge_child: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int32))
    value: np.ndarray | None = None  # P(q, H - k)
    q_values: np.ndarray | None = None  # (n, A); -inf where the action is unavailable
    best_action: np.ndarray | None = None  # (n,), -1 for terminal or action-less nodes

    def __len__(self) -> int:
        return len(self.states)


@dataclass
class ExactSolution:
    """``mu*`` and the unfolded belief MDP it was computed on."""

    problem: ClassificationProblem
    root: Node
    layers: list[Layer]
    seconds_unfold: float
    seconds_dp: float

    @property
    def value(self) -> float:
        """``P_max(B_safe U^{<=H} G)`` from the root (eq. (7))."""
        return float(self.layers[0].value[0])

    @property
    def action(self) -> int:
        """The optimal first action (-1 if the root is terminal or has no available action)."""
        return int(self.layers[0].best_action[0])

    @property
    def seconds(self) -> float:
        return self.seconds_unfold + self.seconds_dp

    @property
    def nodes_per_layer(self) -> list[int]:
        return [len(layer) for layer in self.layers]

    @property
    def n_nodes(self) -> int:
        return sum(self.nodes_per_layer)

    @property
    def n_transitions(self) -> int:
        return sum(len(layer.edge_prob) for layer in self.layers)

    def find(self, node: Node) -> tuple[int, int] | None:
        """``(layer, index)`` of ``node`` in the unfolding, or ``None`` if it was never reached.

        Matches the state exactly and the cost and belief within the merge resolution.
        """
        k = node.step - self.root.step
        if not 0 <= k < len(self.layers):
            return None
        layer = self.layers[k]
        tol = 4 * MERGE_RESOLUTION
        hit = np.flatnonzero(
            (layer.states == node.state)
            & (np.abs(layer.costs - node.cost) <= tol)
            & np.all(np.abs(layer.beliefs - node.belief) <= tol, axis=1)
        )
        return (k, int(hit[0])) if len(hit) else None

    def policy_action(self, node: Node) -> tuple[int, float] | None:
        """``(mu*(node), P_max(node))`` for a node reached online, or ``None`` if not in the unfolding."""
        where = self.find(node)
        if where is None:
            return None
        layer = self.layers[where[0]]
        return int(layer.best_action[where[1]]), float(layer.value[where[1]])


def unfold(problem: ClassificationProblem, root: Node | None = None, compiled: bool = True) -> list[Layer]:
    """Algorithm 1, layered: the reachable nodes within ``H - root.step`` actions and cost ``D``.

    Each layer comes from one :meth:`~activeclass_ros.core.problem.ClassificationProblem.successor_layer`
    call: expanded, merged by hashing (:func:`~activeclass_ros.core.expansion_kernel.merge_layer`)
    and classified by the outcome rule, in fused kernels for explicit models;
    ``compiled=False`` runs the numpy references instead (the problem's per-action
    :meth:`~activeclass_ros.core.problem.ClassificationProblem.expand` and
    :func:`~activeclass_ros.core.node_merge.merge_labels`), which give the same layers.
    """
    root = problem.root() if root is None else root
    states = np.array([root.state], dtype=np.int64)
    beliefs = root.belief[None, :].astype(float)
    costs = np.array([root.cost], dtype=float)
    layers = [Layer(states, beliefs, costs, problem.outcomes(states, beliefs, costs, root.step))]
    for step in range(root.step + 1, problem.horizon + 1):
        layer = layers[-1]
        succ = problem.successor_layer(layer.states, layer.beliefs, layer.costs, layer.outcome, step,
                                       compiled=compiled)  # Algorithm 1, lines 5-14
        if len(succ.edge_prob) == 0:  # no open node, or none with an affordable action
            break
        layer.edge_parent, layer.edge_action = succ.edge_parent, succ.edge_action
        layer.edge_prob, layer.edge_child = succ.edge_prob, succ.edge_child
        layers.append(Layer(succ.states, succ.beliefs, succ.costs, succ.outcome))
    return layers


def backward_induction(problem: ClassificationProblem, layers: list[Layer], compiled: bool = True) -> None:
    """The DP of Section 4.1, filling ``value``, ``q_values`` and ``best_action`` of every layer
    (:func:`_layer_backup` compiled; ``compiled=False``: numpy, the same floats)."""
    n_actions = problem.n_actions
    next_value = None
    for layer in reversed(layers):
        n = len(layer)
        if compiled:
            layer.q_values, layer.value, layer.best_action = _layer_backup(
                layer.edge_parent, layer.edge_action, layer.edge_prob, layer.edge_child,
                np.zeros(0) if next_value is None else next_value, layer.outcome, n_actions)
            next_value = layer.value
            continue
        q = np.full((n, n_actions), -np.inf)
        if next_value is not None and len(layer.edge_prob):
            flat = layer.edge_parent * n_actions + layer.edge_action
            sums = np.bincount(flat, weights=layer.edge_prob * next_value[layer.edge_child], minlength=n * n_actions)
            present = np.zeros(n * n_actions, dtype=bool)
            present[flat] = True
            q.reshape(-1)[present] = sums[present]
        is_open = layer.outcome == Outcome.OPEN
        has_action = np.isfinite(q).any(axis=1) & is_open
        best = np.where(has_action, np.argmax(q, axis=1), -1)
        value = np.where(layer.outcome == Outcome.CLASSIFIED, 1.0, 0.0)
        value[has_action] = q[has_action, best[has_action]]
        layer.value, layer.q_values, layer.best_action = value, q, best
        next_value = value


@njit(cache=True)
def _layer_backup(edge_parent, edge_action, edge_prob, edge_child, next_value, outcome, n_actions):
    """One step of the DP: ``q(q, a) = sum_q' T(q, a, q') P(q', i - 1)`` summed in edge order (as
    ``np.bincount``), ``-inf`` for an action without edges; the value and the first maximising
    action of each open node, 1 / 0 and -1 for the others.  Returns ``(q_values, value, best_action)``."""
    n = len(outcome)
    q = np.full((n, n_actions), -np.inf)
    for e in range(len(edge_prob)):
        p, a = edge_parent[e], edge_action[e]
        weight = edge_prob[e] * next_value[edge_child[e]]
        q[p, a] = weight if q[p, a] == -np.inf else q[p, a] + weight
    value = np.empty(n)
    best = np.full(n, -1, dtype=np.int64)
    for k in range(n):
        value[k] = 1.0 if outcome[k] == GOAL_CODE else 0.0
        if outcome[k] != OPEN_CODE:
            continue
        for a in range(n_actions):
            if q[k, a] > -np.inf and (best[k] < 0 or q[k, a] > q[k, best[k]]):
                best[k] = a
        if best[k] >= 0:
            value[k] = q[k, best[k]]
    return q, value, best


def solve_exact(problem: ClassificationProblem, root: Node | None = None, compiled: bool = True) -> ExactSolution:
    """Unfold from ``root`` (default: the initial node) and solve; returns ``mu*`` and statistics
    (``compiled=False``: the numpy reference unfolding and DP, see :func:`unfold`)."""
    root = problem.root() if root is None else root
    t0 = time.perf_counter()
    layers = unfold(problem, root, compiled)
    t1 = time.perf_counter()
    backward_induction(problem, layers, compiled)
    t2 = time.perf_counter()
    return ExactSolution(problem, root, layers, t1 - t0, t2 - t1)
