"""MCTS (paper Algorithm 3) as four plain functions: the readable reference of the compiled kernel.

One simulation from the root ``q0`` is :func:`select` (lines 8-10), :func:`expand` (line 11),
:func:`simulate` (line 12) and :func:`backpropagate` (lines 13-16), in :func:`run_simulation`;
:func:`search` runs ``samples`` of them.  This is the search of
:class:`~activeclass_ros.core.mcts.MCTSPlanner` written top-down, for reading and for testing
its kernel (:func:`~activeclass_ros.core.mcts_kernel.search_kernel`, a resumable state
machine) against it: it draws the same uniform numbers in the same order, so for a seed it
builds the same statistics (``test_reference_algorithms.py``).  It is far slower; planners
use the kernel.  The anytime deadline and the planner's choice among equally valued root
actions are the planner's, not the algorithm's, and are not repeated here.

Slips of the printed pseudocode, fixed (each marked ``[fix n]`` where it applies):

1. backpropagation reads ``Q <- gamma (R - Q)``; it is ``Q <- Q + gamma (R - Q)``, with
   ``gamma = 1 / N(q, a)`` the running mean of the returns (``backup="mean"``);
2. ``Select``'s ``ln n`` is the visit count ``n(q)`` of the parent node ``q``;
3. ``Expand``'s ``Q(q) <- Q(parent)`` is dropped: a new node starts at ``N = 0``;
4. the chance node draws ``q'`` from eq. (1), with the belief of eq. (2) and the cost of eq. (3).

Beyond the pseudocode (``[design]``; measured in ``docs/planners.md``): statistics live on the
nodes of a :class:`~activeclass_ros.core.belief_graph.BeliefGraph`, so equal nodes share them
(transpositions) and a later search from a reached node reuses its subtree; the default
backup is the partial Bellman backup (``backup="bellman"``); the rollout is Rao-Blackwellised
(it collects the goal probability of each step) unless the problem has a ``rollout`` hook.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .belief_graph import UNAVAILABLE, BeliefGraph
from .kernels import UniformStream
from .outcome import Outcome
from .problem import Node
from .reference_ams import ucb1


@dataclass
class SearchTree:
    """The statistics of Algorithm 3 on the nodes of ``graph``, kept between searches (subtree reuse)."""

    graph: BeliefGraph
    exploration: float = 1.0  # UCB1's constant c (1: the paper's sqrt(2 ln n / N))
    backup: str = "bellman"  # or "mean"
    rollout_hook: Callable[[Node, np.random.Generator], tuple[float, int]] | None = None  # problem.rollout
    rollout_rng: np.random.Generator | None = None  # the hook's Generator
    nodes: set[int] = field(default_factory=set)  # the nodes in the tree
    visits: defaultdict[int, int] = field(default_factory=lambda: defaultdict(int))  # n(q)
    count: dict[int, np.ndarray] = field(default_factory=dict)  # N(q, a)
    total: dict[int, np.ndarray] = field(default_factory=dict)  # N(q, a) Q(q, a), so Q(q, a) = total / N
    value: dict[int, float] = field(default_factory=dict)  # V(q): a leaf's return, then max_a Q(q, a) (bellman)

    def statistics(self, q: int) -> tuple[np.ndarray, np.ndarray]:
        """``(N(q, .), Q(q, .))`` (``Q`` 0 where ``N`` is), zero for a node never expanded."""
        if q not in self.count:
            self.count[q] = np.zeros(self.graph.n_actions, dtype=np.int64)
            self.total[q] = np.zeros(self.graph.n_actions)
        count = self.count[q]
        return count, self.total[q] / np.maximum(count, 1)


def search(tree: SearchTree, root: int, samples: int, uniforms: UniformStream) -> None:
    """Algorithm 3's loop (lines 3-7): ``samples`` simulations from ``root``."""
    tree.nodes.add(root)  # the root is in the tree: the first simulation selects an action there
    for _ in range(samples):
        run_simulation(tree, root, uniforms)


def run_simulation(tree: SearchTree, root: int, uniforms: UniformStream) -> None:
    """One simulation: Select, Expand, Simulate, Backpropagate."""
    path, actions = select(tree, root, uniforms)
    leaf = path[-1]
    outcome = Outcome(int(tree.graph.outcome[leaf]))
    if outcome != Outcome.OPEN:  # a terminal node met during selection returns its value
        reward = outcome.value_of_node
    else:
        expand(tree, leaf)
        reward = simulate(tree, leaf, uniforms)
    backpropagate(tree, path, actions, reward)


def select(tree: SearchTree, root: int, uniforms: UniformStream) -> tuple[list[int], list[int]]:
    """Lines 8-10: from the root, UCB1 at each tree node and a draw at each chance node, down to
    a terminal node or the first node not in the tree.  Returns the path's nodes and actions."""
    graph, path, actions = tree.graph, [root], []
    while graph.outcome[path[-1]] == Outcome.OPEN and path[-1] in tree.nodes:
        q = path[-1]
        count, q_value = tree.statistics(q)
        available = np.flatnonzero(graph.first_edge[q] != UNAVAILABLE)
        a = ucb1(available, count, q_value, tree.visits[q], tree.exploration)  # [fix 2] n = n(q), the parent's
        actions.append(a)
        path.append(graph.draw_child(q, a, uniforms.next()))  # [fix 4] q' ~ P(. | q, a), eqs. (1)-(3)
    return path, actions


def expand(tree: SearchTree, leaf: int) -> None:
    """Line 11: the leaf joins the tree, with ``N(leaf, .) = 0`` [fix 3: no ``Q(leaf) <- Q(parent)``]."""
    tree.nodes.add(leaf)


def simulate(tree: SearchTree, leaf: int, uniforms: UniformStream) -> float:
    """Line 12: the return of a random rollout from the open ``leaf``: the probability that uniformly
    random available actions reach ``G`` (before leaving ``B_safe``, the horizon or the cost bound).

    With the problem's hook, its 0/1 return (and the rollout's nodes never join the graph).  Else [design] Rao-Blackwellised: each step adds the
    probability of landing in ``G`` (known from the enumerated distribution) and goes on into an
    open child drawn with probability ``p_k / P(open)`` -- the expectation of the paper's 0/1
    rollout, with less variance.
    """
    graph = tree.graph
    if tree.rollout_hook is not None:
        node = Node(int(graph.state[leaf]), graph.belief[leaf].copy(), float(graph.cost[leaf]), int(graph.step[leaf]))
        reward, _steps = tree.rollout_hook(node, tree.rollout_rng)
        return float(reward)
    ret, still_open, q = 0.0, 1.0, leaf  # the goal probability collected; P(the rollout is still open)
    while True:
        available = np.flatnonzero(graph.first_edge[q] != UNAVAILABLE)
        a = int(available[int(uniforms.next() * len(available))])  # a uniformly random available action
        children, probs = chance_distribution(graph, q, a)
        goal_mass = open_mass = 0.0
        for c, p in zip(children, probs):
            if graph.outcome[c] == Outcome.CLASSIFIED:
                goal_mass += p
            elif graph.outcome[c] == Outcome.OPEN:
                open_mass += p
        ret += still_open * goal_mass
        still_open *= open_mass
        if open_mass == 0.0:  # every child is terminal: the rollout ends
            return ret
        u = uniforms.next() * open_mass  # an open child, with probability p_k / P(open), by inversion
        for c, p in zip(children, probs):
            if graph.outcome[c] == Outcome.OPEN:
                q = c  # (round-off: u beyond the open mass picks the last open child)
                if u < p:
                    break
                u -= p


def backpropagate(tree: SearchTree, path: list[int], actions: list[int], reward: float) -> None:
    """Lines 13-16: the leaf records its return; every ``(q, a)`` on the path gets ``N += 1`` and a new ``Q``."""
    leaf = path[-1]
    tree.visits[leaf] += 1
    tree.value[leaf] = reward
    for q, a in zip(reversed(path[:-1]), reversed(actions)):
        count, _ = tree.statistics(q)
        total = tree.total[q]
        count[a] += 1
        tree.visits[q] += 1
        if tree.backup == "bellman":  # [design] Q(q, a) = sum_k p_k V(q'_k) / sum_k p_k over the valued children
            total[a] = partial_bellman(tree, q, a) * count[a]
            tree.value[q] = max(float(total[b] / count[b]) for b in np.flatnonzero(count))  # V(q) = max_a Q(q, a)
        else:  # [fix 1] Q <- Q + gamma (R - Q) with gamma = 1 / N(q, a), the running mean: total / N
            total[a] += reward


def partial_bellman(tree: SearchTree, q: int, a: int) -> float:
    """``sum_k p_k V(q'_k) / sum_k p_k`` over the children ``q'_k`` of ``(q, a)`` already valued:
    terminal (value 1 in ``G``, else 0) or in the tree (``V`` from its subtree or its rollout)."""
    graph = tree.graph
    mass = weighted = 0.0
    for c, p in zip(*chance_distribution(graph, q, a)):
        outcome = Outcome(int(graph.outcome[c]))
        if outcome != Outcome.OPEN:
            mass += p
            weighted += p * outcome.value_of_node
        elif c in tree.nodes:
            mass += p
            weighted += p * tree.value[c]
    return weighted / mass


def chance_distribution(graph: BeliefGraph, q: int, a: int) -> tuple[list[int], list[float]]:
    """The children of ``(q, a)`` and their probabilities (eq. (1)), from the graph's cumulative ones."""
    children, cumulative = graph.chance_node(q, a)
    return children.tolist(), np.diff(cumulative, prepend=0.0).tolist()
