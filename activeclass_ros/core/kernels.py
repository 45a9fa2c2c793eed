"""What the compiled kernels of CB-AMS and MCTS share: the numba shim, the pause protocol,
the uniform stream and the helpers that read a chance node.

The searches (:mod:`~activeclass_ros.core.ams_kernel`, :mod:`~activeclass_ros.core.mcts_kernel`)
walk the flat arrays of a :class:`~activeclass_ros.core.belief_graph.BeliefGraph`, passed as
one :class:`~activeclass_ros.core.belief_graph.GraphArrays` record, and never call the problem.
A kernel runs until it is done or needs something only Python can give, and then returns one
of

* :data:`NEED_EXPANSION`: ``(g, a)`` (in ``request``) is not enumerated yet -- call
  :meth:`BeliefGraph.expand` and call the kernel again;
* :data:`NEED_RANDOM`: its block of uniform numbers is used up -- call
  :meth:`UniformStream.refill`.

The kernels keep their whole state in arrays, pause *before* drawing a random number and
resume exactly where they stopped, so the numbers drawn, and therefore every result, do not
depend on what the graph already held: a cold and a warm cache give the same answer.  The
plain Python references (:mod:`~activeclass_ros.core.reference_ams`,
:mod:`~activeclass_ros.core.reference_mcts`) draw from the same stream with
:meth:`UniformStream.next`, in the same order, and so build the same statistics.

The kernels are compiled with numba when it is installed; without it they run as plain
Python (same results, far slower).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .belief_graph import UNAVAILABLE, GraphArrays
from .jit import njit
from .outcome import GOAL_CODE, OPEN_CODE


#: Kernel return codes.
DONE, NEED_EXPANSION, NEED_RANDOM = 0, 1, 2

#: Uniform numbers drawn per refill of a :class:`UniformStream`.
UNIFORM_BLOCK = 4096


class Uniforms(NamedTuple):
    """The kernel's view of a :class:`UniformStream`: it reads ``buffer[cursor[0]]`` and advances ``cursor``."""

    buffer: np.ndarray
    cursor: np.ndarray


class UniformStream:
    """Uniform numbers on ``[0, 1)`` for the kernels, drawn from a seeded numpy Generator.

    A refill draws the next block, so the numbers consumed are the Generator's stream in
    order, however the calls are split.
    """

    def __init__(self, seed: int | None, size: int = UNIFORM_BLOCK):
        self.rng = np.random.default_rng(seed)
        self.buffer = np.zeros(size)
        self.cursor = np.array([size], dtype=np.int64)  # empty: the first use refills
        self.arrays = plain(Uniforms(self.buffer, self.cursor))  # the kernels' argument; refills write into it

    def refill(self) -> None:
        self.buffer[:] = self.rng.random(len(self.buffer))
        self.cursor[0] = 0

    def next(self) -> float:
        """The next number, as a kernel would read it (refilling when the block is used up)."""
        if self.cursor[0] == len(self.buffer):
            self.refill()
        u = float(self.buffer[self.cursor[0]])
        self.cursor[0] += 1
        return u


def plain(record: tuple) -> tuple:
    """``record`` as a plain tuple, the form a kernel takes it in (it names the fields again).

    numba types a plain tuple of arrays and scalars in its C dispatcher, but a NamedTuple in
    Python, and building a NamedTuple costs about as much again: records passed as NamedTuples
    made a kernel call about 10 us slower (3 us before, measured), which MCTS pays once per
    simulation with a rollout hook.  Records whose arrays never change are converted once per
    decision; those built at every call are written as plain tuples in their record's order.
    """
    return tuple.__new__(tuple, record)


@njit(cache=True)
def sample_child(graph, g, action, u):
    """The child of ``(g, action)`` that the uniform number ``u`` selects (eq. (1))."""
    start, n = graph.first_edge[g, action], graph.edge_count[g, action]
    # np.searchsorted(cumprob[start:start + n], u, side="right") written out: the first edge
    # whose cumulative probability exceeds u (numba's own would make loading every kernel that
    # calls this one import numba's array maths and scipy, core/jit.py)
    lo, hi = 0, n
    while lo < hi:
        mid = (lo + hi) // 2
        if graph.cumprob[start + mid] <= u:
            lo = mid + 1
        else:
            hi = mid
    return graph.child[start + min(lo, n - 1)]


@njit(cache=True)
def ucb1_action(first_edge, count, total, g, visits, exploration):
    """UCB1 at node ``g``: an untried available action first (lowest index), else the argmax of
    ``total / count + exploration * sqrt(2 ln(visits) / count)`` (Alg. 2 line 12, Alg. 3 Select)."""
    best, best_score = -1, -np.inf
    log_visits = np.log(max(visits, 1))
    for a in range(first_edge.shape[1]):
        if first_edge[g, a] == UNAVAILABLE:
            continue
        if count[g, a] == 0:
            return a
        score = total[g, a] / count[g, a] + exploration * np.sqrt(2.0 * log_visits / count[g, a])
        if score > best_score:
            best, best_score = a, score
    return best


@njit(cache=True)
def best_mean(count, total, g):
    """``max_a total[g, a] / count[g, a]`` over the tried actions of node ``g`` (0 if none)."""
    best = 0.0
    for a in range(count.shape[1]):
        if count[g, a] > 0:
            best = max(best, total[g, a] / count[g, a])
    return best


@njit(cache=True)
def _edge_probability(cumprob, start, k):
    """``p_k`` of edge ``k`` of the block at ``start`` (the difference of the cumulative probabilities)."""
    return cumprob[start + k] - (cumprob[start + k - 1] if k > 0 else 0.0)


@njit(cache=True)
def backup_action_values(graph, value, g, out):
    """``out[a] = sum_k p_k V(q'_k) / sum_k p_k`` over the children of ``(g, a)`` whose value is known
    (terminal: 1 in ``G`` else 0; open: ``value[c]`` not NaN), the partial Bellman backup of the
    DP of Section 4.1 over the memoised children; ``-inf`` where no child value is known."""
    for a in range(graph.first_edge.shape[1]):
        out[a] = -np.inf
        start = graph.first_edge[g, a]
        if start < 0:
            continue
        weighted, mass = 0.0, 0.0
        for k in range(graph.edge_count[g, a]):
            c = graph.child[start + k]
            if graph.outcome[c] != OPEN_CODE:
                v = 1.0 if graph.outcome[c] == GOAL_CODE else 0.0
            elif np.isnan(value[c]):
                continue
            else:
                v = value[c]
            p = _edge_probability(graph.cumprob, start, k)
            weighted += p * v
            mass += p
        if mass > 0.0:
            out[a] = weighted / mass


@njit(cache=True)
def explored_bounds(graph_fields, root, max_depth):
    """Bounds ``lower <= P_max(q) <= upper`` at every node ``q`` reachable from ``root`` in the explored
    graph: the DP of Section 4.1 over the enumerated edges, terminal nodes at their value, an action
    not enumerated yet worth anything in ``[0, 1]``.  Exact (``lower == upper``) where the explored
    graph below the node is closed.  Returns ``(lower, upper)`` (NaN at nodes not reached).
    ``graph_fields`` is :meth:`BeliefGraph.kernel_arrays` (a plain tuple, named here)."""
    graph = GraphArrays(*graph_fields)
    n, n_actions = graph.first_edge.shape
    lower, upper = np.full(n, np.nan), np.full(n, np.nan)
    if graph.outcome[root] != OPEN_CODE:
        lower[root] = upper[root] = 1.0 if graph.outcome[root] == GOAL_CODE else 0.0
        return lower, upper
    node = np.empty(max_depth + 1, dtype=np.int64)  # depth-first, one cursor (action, edge) per depth
    action = np.zeros(max_depth + 1, dtype=np.int64)
    edge = np.zeros(max_depth + 1, dtype=np.int64)
    depth, node[0] = 0, root
    while depth >= 0:
        g = node[depth]
        descended = False
        while action[depth] < n_actions and not descended:
            start = graph.first_edge[g, action[depth]]
            while start >= 0 and edge[depth] < graph.edge_count[g, action[depth]]:
                c = graph.child[start + edge[depth]]
                edge[depth] += 1
                if np.isnan(lower[c]):
                    if graph.outcome[c] != OPEN_CODE:
                        lower[c] = upper[c] = 1.0 if graph.outcome[c] == GOAL_CODE else 0.0
                    else:
                        node[depth + 1], action[depth + 1], edge[depth + 1] = c, 0, 0
                        descended = True
                        break
            if not descended:
                action[depth] += 1
                edge[depth] = 0
        if descended:
            depth += 1
            continue
        best_lower, best_upper = 0.0, 0.0
        for a in range(n_actions):
            start = graph.first_edge[g, a]
            if start == UNAVAILABLE:
                continue
            if start < 0:  # not enumerated: anything in [0, 1]
                best_upper = 1.0
                continue
            low, high = 0.0, 0.0
            for k in range(graph.edge_count[g, a]):
                p = _edge_probability(graph.cumprob, start, k)
                low += p * lower[graph.child[start + k]]
                high += p * upper[graph.child[start + k]]
            best_lower, best_upper = max(best_lower, low), max(best_upper, high)
        lower[g], upper[g] = best_lower, best_upper
        depth -= 1
    return lower, upper
