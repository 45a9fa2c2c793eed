"""The belief MDP ``B`` of an HMMDP classification problem (paper Section 2.2, eqs. (1)-(3)).

A node of ``B`` is ``q = (s, b, e)``: the observed state, the belief over models and the
accumulated cost; planners also track the step ``k`` (``H - k`` actions remain).  The
:class:`ClassificationProblem` base class owns the task semantics shared by every domain;
a subclass supplies the dynamics (an explicit HMMDP, or a generative grid world):

* :meth:`expand` enumerates the successors of many nodes under one action, with the
  transition probability of eq. (1) and the posterior of eq. (2) -- used by the exact solver
  and by the belief graph that CB-AMS and MCTS sample from;
* :meth:`sample_successor` draws one successor from eq. (1): the plain belief-MDP simulator
  that tests and benchmarks check the planners' sampling and the domains' rollouts against;
* :meth:`sample_world` moves the *true* model (simulators), and :meth:`update_belief`
  applies eq. (2) to an observation received online (the classifier node).

Semantics (documented in ``docs/semantics.md`` and pinned by tests): an action is available
at ``(s, b, e)`` only if ``e + C(s, a) <= D``, and :meth:`ClassificationProblem.outcomes`
applies the one outcome rule of :mod:`~activeclass_ros.core.outcome` (unsafe, then goal,
then horizon, then cost).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .expansion_kernel import merge_layer
from .model import THRESHOLD_TOLERANCE, Task
from .node_merge import merge_labels
from .outcome import Outcome, outcome_codes


class ImpossibleObservation(ValueError):
    """An observation with zero likelihood under every model with positive belief."""


@dataclass(frozen=True)
class Node:
    """A node ``(s, b, e)`` of the belief MDP reached after ``step`` actions."""

    state: int
    belief: np.ndarray
    cost: float = 0.0
    step: int = 0


@dataclass(frozen=True)
class Expansion:
    """Successors of several parent nodes under one action (flattened, zero-probability pruned).

    Entry ``k`` is reached from parent ``parent[k]`` with probability ``prob[k]`` (eq. (1)),
    lands in ``next_state[k]`` with extra observation ``observation[k]`` (-1: none) and has
    posterior ``next_belief[k]`` (eq. (2)).
    """

    parent: np.ndarray
    prob: np.ndarray
    next_state: np.ndarray
    observation: np.ndarray
    next_belief: np.ndarray


class LayerExpansion(NamedTuple):
    """Successors of several parent nodes under every affordable action (Algorithm 1, lines 6-13).

    Entry ``k`` is reached from parent ``parent[k]`` under ``action[k]`` with probability
    ``prob[k]`` (eq. (1)); it lands in ``next_state[k]`` with observation ``observation[k]``
    (-1: none), posterior ``next_belief[k]`` (eq. (2)) and cost ``next_cost[k]`` (eq. (3)).
    Entries come action by action, and within an action in the order of :meth:`ClassificationProblem.expand`.
    """

    parent: np.ndarray
    action: np.ndarray
    prob: np.ndarray
    next_state: np.ndarray
    observation: np.ndarray
    next_belief: np.ndarray
    next_cost: np.ndarray


class SuccessorLayer(NamedTuple):
    """The edges out of a layer's open nodes and the merged layer they lead to (Algorithm 1,
    lines 5-14, for a whole layer).

    Edge ``k`` goes from node ``edge_parent[k]`` of the layer under ``edge_action[k]`` with
    probability ``edge_prob[k]`` (eq. (1)) to node ``edge_child[k]`` of the next layer, whose
    distinct nodes are ``(states, beliefs, costs)`` with their :class:`Outcome` codes ``outcome``.
    """

    edge_parent: np.ndarray
    edge_action: np.ndarray
    edge_prob: np.ndarray
    edge_child: np.ndarray
    states: np.ndarray
    beliefs: np.ndarray
    costs: np.ndarray
    outcome: np.ndarray


class ClassificationProblem(ABC):
    """Belief-MDP view of an active classification problem: dynamics + :class:`Task`.

    Optional hook ``rollout(node, rng) -> (reward, steps)`` (no default; looked up with
    ``getattr``): the Simulate phase of Algorithm 3 from the open ``node`` -- the problem's
    default policy (or uniformly random available actions), successors drawn from eq. (1) with
    ``rng`` (a ``numpy.random.Generator``), until a terminal node -- returning ``reward`` 1.0
    if it reaches ``G`` and 0.0 otherwise (unsafe, cost bound, horizon), and the ``steps``
    taken.  When a problem has it, :class:`~activeclass_ros.core.mcts.MCTSPlanner` calls it at
    each new leaf instead of enumerating rollout nodes into its belief graph, which pays off
    where a compiled simulator is much cheaper than enumerating successors (wildlife), and
    prefers, among equally valued actions, the one whose rollouts classify in fewer steps.

    Optional hook ``default_action(node, rng) -> int``: an informed policy that needs no
    search (``rng`` breaks its ties).  MCTS and CB-AMS take it among equally valued actions
    (e.g. when no rollout reached ``G``), and the ``heuristic`` planner
    (:mod:`~activeclass_ros.core.heuristic`) follows it alone.
    """

    name: str
    model_names: tuple[str, ...]
    model_values: tuple[dict[str, str], ...]
    priors: np.ndarray
    action_names: tuple[str, ...]
    initial_state: int
    task: Task

    def __init__(self, task: Task):
        self.task = task
        values = [v[task.attribute] for v in self.model_values]
        self.goal_values = tuple(task.thresholds)
        self.goal_matrix = np.array([[float(v == g) for v in values] for g in self.goal_values])
        self.goal_thresholds = np.array([task.thresholds[g] for g in self.goal_values])
        bounds = task.belief_bounds
        self.bound_matrix = np.array(
            [[float(v[b.attribute] == b.value) for v in self.model_values] for b in bounds]
        ).reshape(len(bounds), len(self.model_names))
        self.bound_lower = np.array([b.lower for b in bounds])
        self.bound_upper = np.array([b.upper for b in bounds])

    # ----------------------------------------------------------------- dynamics (subclass)
    @abstractmethod
    def action_costs(self, states: np.ndarray) -> np.ndarray:
        """``C(s, a)`` for each state: an ``(n, |A|)`` array."""

    @abstractmethod
    def expand(self, states: np.ndarray, beliefs: np.ndarray, action: int) -> Expansion:
        """All successors of the nodes ``(states[k], beliefs[k])`` under ``action``."""

    @abstractmethod
    def likelihood(self, state: int, action: int, next_state: int, observation: int) -> np.ndarray:
        """``T_i(s, a, s') O_i(z | s')`` for every model ``i`` (the numerator of eq. (2))."""

    @abstractmethod
    def sample_world(self, state: int, model: int, action: int, rng: np.random.Generator) -> tuple[int, int]:
        """Draw ``(s', z)`` from the true model ``model``: what a simulator does."""

    @abstractmethod
    def unsafe_states(self, states: np.ndarray) -> np.ndarray:
        """Boolean mask: is the state itself outside ``B_safe``?"""

    @abstractmethod
    def state_name(self, state: int) -> str:
        """Human-readable name of a state index."""

    @abstractmethod
    def state_from_name(self, name: str) -> int:
        """Inverse of :meth:`state_name`; ``ValueError`` with a readable reason for an unknown name.

        The classifier turns the names in a target report back into indices with this and
        :meth:`observation_from_name`; the error message becomes the rejected-observation
        status on the belief topic.
        """

    @abstractmethod
    def observation_from_name(self, name: str) -> int:
        """Inverse of :meth:`observation_name`: ``""`` is -1 only where a step may carry no observation."""

    def observation_name(self, observation: int) -> str:
        """Human-readable name of an extra observation (empty when there is none)."""
        return "" if observation < 0 else str(observation)

    # ----------------------------------------------------------------- shared semantics
    @property
    def n_models(self) -> int:
        return len(self.model_names)

    @property
    def n_actions(self) -> int:
        return len(self.action_names)

    @property
    def horizon(self) -> int:
        return self.task.horizon

    @property
    def cost_bound(self) -> float:
        return self.task.cost_bound

    def root(self) -> Node:
        """The initial node ``q_hat = (s_hat, b_hat, 0)``."""
        return Node(self.initial_state, self.priors.copy(), 0.0, 0)

    def goal_mass(self, beliefs: np.ndarray) -> np.ndarray:
        """``sum_{C_j(i)=v} b(i)`` for each goal value ``v``: shape ``(n, |values|)``."""
        return _masses(np.atleast_2d(beliefs), self.goal_matrix)

    def outcomes(self, states: np.ndarray, beliefs: np.ndarray, costs: np.ndarray | float = 0.0,
                 steps: np.ndarray | int = 0) -> np.ndarray:
        """The :class:`~activeclass_ros.core.outcome.Outcome` code (int8) of each node ``(s, b, e, k)``.

        The one outcome rule, compiled (:func:`~activeclass_ros.core.outcome.outcome_codes`):
        unsafe (``B_safe``: unsafe state or a violated belief bound), then the goal ``G``
        (non-strict, within :data:`~activeclass_ros.core.model.THRESHOLD_TOLERANCE`), then no step
        left, then no affordable action; else open.  ``costs`` and ``steps`` default to those of
        the root.
        """
        states = np.atleast_1d(states)
        n = len(states)
        costs, steps = np.asarray(costs, dtype=float), np.asarray(steps, dtype=np.int64)
        costs = np.full(n, costs) if costs.ndim == 0 else costs  # (np.broadcast_to costs ~15 us a call)
        steps = np.full(n, steps) if steps.ndim == 0 else steps
        return outcome_codes(np.asarray(self.unsafe_states(states), dtype=np.bool_),
                             np.ascontiguousarray(np.atleast_2d(beliefs), dtype=float), costs, steps,
                             np.asarray(self.action_costs(states), dtype=float), *self._outcome_rule())

    def _outcome_rule(self) -> tuple:
        """The task's parameters of :func:`~activeclass_ros.core.outcome.outcome_codes`, in its
        order after the per-node arrays: belief bounds, goal, tolerance, horizon, cost limit."""
        return (self.bound_matrix, self.bound_lower, self.bound_upper, self.goal_matrix, self.goal_thresholds,
                THRESHOLD_TOLERANCE, self.horizon, self.cost_bound + _cost_slack(self.cost_bound))

    def outcome(self, node: Node) -> Outcome:
        """The :class:`~activeclass_ros.core.outcome.Outcome` of one node (see :meth:`outcomes`)."""
        return Outcome(int(self.outcomes(np.array([node.state]), node.belief[None, :], node.cost, node.step)[0]))

    def decision(self, belief: np.ndarray) -> tuple[str, float]:
        """The value with the largest margin over its threshold, and its belief mass."""
        mass = self.goal_mass(belief)[0]
        best = int(np.argmax(mass - self.goal_thresholds))
        return self.goal_values[best], float(mass[best])

    def available_actions(self, node: Node) -> np.ndarray:
        """Actions ``a`` with ``e + C(s, a) <= D`` (indices), empty when no step is left."""
        if node.step >= self.horizon:
            return np.zeros(0, dtype=np.int64)
        costs = self.action_costs(np.array([node.state]))[0]
        return np.flatnonzero(node.cost + costs <= self.cost_bound + _cost_slack(self.cost_bound))

    def expand_layer(self, states: np.ndarray, beliefs: np.ndarray, costs: np.ndarray,
                     compiled: bool = True) -> LayerExpansion:
        """All successors of the nodes ``(states[k], beliefs[k], costs[k])`` under every action
        ``a`` with ``e + C(s, a) <= D`` (Algorithm 1, line 8): one :meth:`expand` call per action.

        This is the reference; a problem with a compiled expansion overrides it and uses the
        reference when ``compiled`` is false (the same entries, in the same order).
        """
        limit = self.cost_bound + _cost_slack(self.cost_bound)
        step_costs = self.action_costs(states)
        parts = []
        for action in range(self.n_actions):
            new_costs = costs + step_costs[:, action]
            avail = np.flatnonzero(new_costs <= limit)
            if len(avail) == 0:
                continue
            succ = self.expand(states[avail], beliefs[avail], action)
            parts.append(LayerExpansion(avail[succ.parent], np.full(len(succ.parent), action), succ.prob,
                                        succ.next_state, succ.observation, succ.next_belief,
                                        new_costs[avail][succ.parent]))
        if not parts:
            empty = np.zeros(0, dtype=np.int64)
            return LayerExpansion(empty, empty, np.zeros(0), empty, empty, np.zeros((0, self.n_models)), np.zeros(0))
        return LayerExpansion(*(np.concatenate(x) for x in zip(*parts)))

    def successor_layer(self, states: np.ndarray, beliefs: np.ndarray, costs: np.ndarray, outcome: np.ndarray,
                        step: int, compiled: bool = True) -> SuccessorLayer:
        """One layer of Algorithm 1 (lines 5-14): the nodes ``(states[k], beliefs[k], costs[k])``
        with ``outcome`` OPEN expanded under every affordable action (:meth:`expand_layer`), their
        children merged (:func:`~activeclass_ros.core.expansion_kernel.merge_layer`; the
        reference :func:`~activeclass_ros.core.node_merge.merge_labels` when ``compiled`` is
        false) and the outcome rule applied to the merged nodes, ``step`` actions from the root.

        This is the generic composition; :class:`~activeclass_ros.core.explicit_problem.ExplicitProblem`
        fuses it into compiled kernels (the same layer).
        """
        open_nodes = np.flatnonzero(outcome == Outcome.OPEN)
        succ = self.expand_layer(states[open_nodes], beliefs[open_nodes], costs[open_nodes], compiled=compiled)
        if compiled:
            child, first = merge_layer(succ.next_state[:, None], succ.next_cost, succ.next_belief)
        else:
            child, first = merge_labels(succ.next_state, succ.next_cost, succ.next_belief)
        states, beliefs, costs = succ.next_state[first], succ.next_belief[first], succ.next_cost[first]
        return SuccessorLayer(open_nodes[succ.parent], succ.action, succ.prob, child, states, beliefs, costs,
                              self.outcomes(states, beliefs, costs, step))

    def successors(self, node: Node, action: int) -> Expansion:
        """Successors of one node (convenience wrapper of :meth:`expand`)."""
        return self.expand(np.array([node.state]), node.belief[None, :], action)

    def step_node(self, node: Node, action: int, next_state: int, observation: int, belief: np.ndarray) -> Node:
        """The child node of ``node`` after ``action``: cost ``e + C(s, a)`` (eq. (3))."""
        cost = node.cost + float(self.action_costs(np.array([node.state]))[0, action])
        return Node(int(next_state), belief, cost, node.step + 1)

    def sample_successor(self, node: Node, action: int, rng: np.random.Generator) -> Node:
        """Draw a successor of ``node`` from eq. (1) (a belief-MDP simulator step)."""
        succ = self.successors(node, action)
        k = int(np.searchsorted(np.cumsum(succ.prob), rng.random() * succ.prob.sum(), side="right"))
        k = min(k, len(succ.prob) - 1)
        return self.step_node(node, action, succ.next_state[k], succ.observation[k], succ.next_belief[k])

    def update_belief(self, state: int, belief: np.ndarray, action: int, next_state: int, observation: int) -> np.ndarray:
        """Posterior of eq. (2) after an observed transition; raises :class:`ImpossibleObservation`."""
        joint = belief * self.likelihood(state, action, next_state, observation)
        total = joint.sum()
        if not np.isfinite(total) or total <= 0.0:
            raise ImpossibleObservation(
                f"transition {self.state_name(state)} --{self.action_names[action]}--> "
                f"{self.state_name(next_state)}"
                + (f" with observation {self.observation_name(observation)}" if observation >= 0 else "")
                + " has zero likelihood under every model with positive belief"
            )
        return joint / total

    def resynchronised(self, node: Node, action: int, next_state: int) -> Node:
        """The node after a transition no model explains, where the world is trusted over the model
        (the position mode's mismatch policy, ``docs/field.md``): the state is the observed one, the
        belief is kept (eq. (2) is undefined at zero likelihood), cost (eq. (3)) and step advance."""
        return self.step_node(node, action, next_state, -1, node.belief)

    def observe(self, node: Node, action: int, next_state: int, observation: int) -> Node:
        """The one belief step of every online loop: the node reached from ``node`` after ``action``
        when ``next_state`` and ``observation`` are observed -- the posterior of eq. (2) and the
        cost of eq. (3); raises :class:`ImpossibleObservation` when no model explains it."""
        belief = self.update_belief(node.state, node.belief, action, next_state, observation)
        return self.step_node(node, action, next_state, observation, belief)


def _masses(beliefs: np.ndarray, members: np.ndarray) -> np.ndarray:
    """``beliefs @ members.T``, the belief mass of each row of 0/1 ``members``, without BLAS: on
    (n, M) x (M, few) a threaded BLAS call took 20-60x longer on the shared 2-core machine."""
    return np.einsum("nm,gm->ng", beliefs, members)


def _cost_slack(cost_bound: float) -> float:
    """Round-off allowance of the cost test ``e' <= D`` (costs are sums of floats)."""
    return 0.0 if math.isinf(cost_bound) else 1e-9 * max(1.0, abs(cost_bound))
