"""The belief MDP ``B``, expanded lazily into flat arrays: the model cache of CB-AMS and MCTS.

Sampling planners enumerate the successors of each node under each action once, with
:meth:`ClassificationProblem.expand` or, while the graph is small, every action of a batch at
once with :meth:`ClassificationProblem.expand_layer` (eqs. (1)-(3); the exact solver's
compiled expansion for explicit models), and keep the answer: node ``g`` of the
graph is a belief node ``(s, b, e, k)`` and the pair ``(g, a)`` owns the edge block
``first_edge[g, a] : first_edge[g, a] + edge_count[g, a]`` of children with their
cumulative probabilities.  Equal nodes reached
along different paths are merged by the exact solver's rule (state and step exactly, cost and
belief on the offset grids of :mod:`~activeclass_ros.core.node_merge`, in the compiled hash
tables of :class:`~activeclass_ros.core.merge_index_kernel.HashedMergeIndex`), so the graph of the
medical example never exceeds the 1,280 nodes of its unfolding however many simulations
run.  The compiled kernels of :mod:`~activeclass_ros.core.ams_kernel` and
:mod:`~activeclass_ros.core.mcts_kernel` walk these arrays (one :class:`GraphArrays` record;
their pause protocol is in :mod:`~activeclass_ros.core.kernels`); they never call the problem.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .jit import njit
from .merge_index_kernel import HashedMergeIndex
from .outcome import COST_CODE, GOAL_CODE, HORIZON_CODE, OPEN_CODE, UNSAFE_CODE
from .problem import ClassificationProblem, LayerExpansion, Node, _cost_slack

#: ``first_edge`` value of an affordable action whose successors are not enumerated yet.
NOT_EXPANDED = -1
#: ``first_edge`` value of an action that is not available (cost bound, terminal node).
UNAVAILABLE = -2

#: Node outcomes as the kernels read them: the codes of :class:`~activeclass_ros.core.outcome.Outcome`.
OPEN, GOAL, UNSAFE, HORIZON, COST = OPEN_CODE, GOAL_CODE, UNSAFE_CODE, HORIZON_CODE, COST_CODE

#: A graph larger than this is cleared between episodes (:meth:`BeliefGraph.trim`).
MAX_GRAPH_NODES = 1_000_000

#: Most nodes enumerated by one :meth:`BeliefGraph.expand` call, and how far back it looks for them.
PREFETCH, PREFETCH_WINDOW = 64, 4096
#: No prefetching once the graph is this large: the belief MDP is too big to be covered, and
#: nodes enumerated ahead would mostly never be asked for.
PREFETCH_GRAPH_LIMIT = 20_000

#: Node rows of a new graph, and edge slots per node row (both arrays double when full).
INITIAL_CAPACITY, EDGES_PER_NODE = 1024, 4


class GraphArrays(NamedTuple):
    """The arrays every kernel walks (one record, so that kernels take one argument for the graph)."""

    first_edge: np.ndarray  # (nodes, actions): start of the edge block of (g, a), or NOT_EXPANDED / UNAVAILABLE
    edge_count: np.ndarray  # (nodes, actions): length of that block
    child: np.ndarray  # (edges,): the child node of each edge
    cumprob: np.ndarray  # (edges,): cumulative probability within its block (eq. (1)), ending at 1
    outcome: np.ndarray  # (nodes,): the node's outcome code (OPEN while open)


class BeliefGraph:
    """Lazily enumerated belief nodes and successor distributions of one problem."""

    def __init__(self, problem: ClassificationProblem, capacity: int = INITIAL_CAPACITY):
        self.problem = problem
        self.n_actions = problem.n_actions
        self._cost_limit = problem.cost_bound + _cost_slack(problem.cost_bound)
        self.clear(capacity)

    def clear(self, capacity: int = INITIAL_CAPACITY) -> None:
        """Forget every node (the results of later searches do not change)."""
        m, a = self.problem.n_models, self.n_actions
        self.state = np.zeros(capacity, dtype=np.int64)
        self.step = np.zeros(capacity, dtype=np.int64)
        self.cost = np.zeros(capacity)
        self.belief = np.zeros((capacity, m))
        self.outcome = np.zeros(capacity, dtype=np.int8)
        self.first_edge = np.full((capacity, a), UNAVAILABLE, dtype=np.int64)
        self.edge_count = np.zeros((capacity, a), dtype=np.int64)
        self.child = np.zeros(EDGES_PER_NODE * capacity, dtype=np.int64)
        self.cumprob = np.zeros(EDGES_PER_NODE * capacity)
        self.n_nodes = 0
        self.n_edges = 0
        self._index = HashedMergeIndex()

    def trim(self, max_nodes: int = MAX_GRAPH_NODES) -> None:
        """Clear the graph if it holds more than ``max_nodes`` nodes (bounds memory on huge domains)."""
        if self.n_nodes > max_nodes:
            self.clear()

    @property
    def capacity(self) -> int:
        return len(self.state)

    # ------------------------------------------------------------------ nodes
    def node_id(self, node: Node) -> int:
        """The graph node equal to ``node`` (added if new)."""
        return int(self.add_nodes(np.array([node.state]), node.belief[None, :], np.array([node.cost]),
                                  np.array([node.step]))[0])

    def add_nodes(self, states: np.ndarray, beliefs: np.ndarray, costs: np.ndarray, steps: np.ndarray) -> np.ndarray:
        """Ids of the given nodes, adding those not in the graph (the merge rule of
        :class:`~activeclass_ros.core.node_merge.MergeIndex`, in compiled hash tables:
        :class:`~activeclass_ros.core.merge_index_kernel.HashedMergeIndex`; the compiled outcome rule)."""
        ids, new = self._index.ids(np.column_stack([states, steps]), costs, beliefs, self.n_nodes)
        if new:
            self._register(states[new], beliefs[new], costs[new], steps[new])
        return ids

    def _register(self, states: np.ndarray, beliefs: np.ndarray, costs: np.ndarray, steps: np.ndarray) -> None:
        """Append new nodes with their outcome (:meth:`ClassificationProblem.outcomes`)."""
        problem = self.problem
        n = len(states)
        self._grow_nodes(self.n_nodes + n)
        outcome = problem.outcomes(states, beliefs, costs, steps)
        affordable = costs[:, None] + problem.action_costs(states) <= self._cost_limit
        rows = slice(self.n_nodes, self.n_nodes + n)
        self.state[rows], self.belief[rows], self.cost[rows], self.step[rows] = states, beliefs, costs, steps
        self.outcome[rows] = outcome
        self.first_edge[rows] = np.where(affordable & (outcome == OPEN)[:, None], NOT_EXPANDED, UNAVAILABLE)
        self.n_nodes += n

    # ------------------------------------------------------------------ edges
    def expand(self, g: int, action: int, candidates: np.ndarray | None = None) -> None:
        """Enumerate the successors of node ``g`` under ``action`` (eqs. (1)-(3)).

        While the graph is small (:data:`PREFETCH_GRAPH_LIMIT`), recently added nodes of the
        same step that also lack ``action`` are enumerated in the same call (at most
        :data:`PREFETCH` nodes), and so are their other actions not enumerated yet, with one
        :meth:`~ClassificationProblem.expand_layer` call (compiled for explicit models): the
        searches ask for them next (every action of a visited node is tried), and one call for
        many nodes costs about as much as a call for one.  Prefetching changes no result, only
        when the work is done.  A caller that knows better which nodes will ask for ``action``
        passes them as ``candidates``: the first ``PREFETCH - 1`` of them that still lack it
        join ``g``'s call instead.
        """
        if self.first_edge[g, action] != NOT_EXPANDED:
            return
        if candidates is None:
            parents = self._prefetch_batch(g, action)
        else:
            others = candidates[(candidates != g) & (self.first_edge[candidates, action] == NOT_EXPANDED)]
            parents = np.concatenate([[g], others[:PREFETCH - 1]]).astype(np.int64)
        if self.n_nodes < PREFETCH_GRAPH_LIMIT:  # every action the batch still lacks
            succ = self.problem.expand_layer(self.state[parents], self.belief[parents], self.cost[parents])
            wanted = self.first_edge[parents, :] == NOT_EXPANDED
        else:  # ``action`` alone
            single = self.problem.expand(self.state[parents], self.belief[parents], action)
            next_cost = self.cost[parents] + self.problem.action_costs(self.state[parents])[:, action]
            succ = LayerExpansion(single.parent, np.full(len(single.parent), action), single.prob, single.next_state,
                                  single.observation, single.next_belief, next_cost[single.parent])
            wanted = np.zeros((len(parents), self.n_actions), dtype=bool)
            wanted[:, action] = True
        wanted = wanted.reshape(-1)  # by (parent row, action)
        order, starts, counts, missing = _edge_blocks(succ.parent, succ.action, wanted, self.n_actions)
        if missing >= 0:
            row, a = divmod(missing, self.n_actions)
            raise ValueError(f"action {self.problem.action_names[a]} has no successor from "
                             f"{self.problem.state_name(int(self.state[parents[row]]))}")
        children = self.add_nodes(succ.next_state[order], succ.next_belief[order], succ.next_cost[order],
                                  self.step[parents][succ.parent[order]] + 1)
        self._grow_edges(self.n_edges + len(order))
        _fill_edge_blocks(succ.prob[order], children, starts, counts, wanted, parents, self.n_edges, self.child,
                          self.cumprob, self.first_edge, self.edge_count)
        self.n_edges += len(order)

    def _prefetch_batch(self, g: int, action: int) -> np.ndarray:
        """``g`` and up to ``PREFETCH - 1`` recent nodes of its step still lacking ``action``."""
        if self.n_nodes >= PREFETCH_GRAPH_LIMIT:
            return np.array([g], dtype=np.int64)
        lo = max(0, self.n_nodes - PREFETCH_WINDOW)
        window = slice(lo, self.n_nodes)
        pending = lo + np.flatnonzero((self.first_edge[window, action] == NOT_EXPANDED)
                                      & (self.step[window] == self.step[g]))
        others = pending[pending != g]
        return np.concatenate([[g], others[max(0, len(others) - PREFETCH + 1):]]).astype(np.int64)

    def kernel_arrays(self) -> tuple[np.ndarray, ...]:
        """The arrays every kernel walks, a plain tuple in the order of :class:`GraphArrays` (the
        kernel names them; see :func:`~activeclass_ros.core.kernels.plain`).  Built at every call:
        the arrays are replaced when the graph grows."""
        return self.first_edge, self.edge_count, self.child, self.cumprob, self.outcome

    def chance_node(self, g: int, action: int) -> tuple[np.ndarray, np.ndarray]:
        """``(children, cumulative probabilities)`` of ``(g, action)`` (eq. (1)), enumerated if needed.

        The plain Python references read the graph through this; the kernels read the same
        block from :class:`GraphArrays`.
        """
        self.expand(g, action)
        block = slice(self.first_edge[g, action], self.first_edge[g, action] + self.edge_count[g, action])
        return self.child[block], self.cumprob[block]

    def draw_child(self, g: int, action: int, u: float) -> int:
        """The child of ``(g, action)`` that the uniform number ``u`` selects: eq. (1) by inversion."""
        children, cumulative = self.chance_node(g, action)
        k = int(np.searchsorted(cumulative, u, side="right"))
        return int(children[min(k, len(children) - 1)])  # min: a guard, as in the kernels

    # ------------------------------------------------------------------ storage
    def _grow_nodes(self, needed: int) -> None:
        if needed <= self.capacity:
            return
        size = max(needed, 2 * self.capacity)
        self.state, self.step, self.cost, self.outcome = (
            resized(x, size, 0) for x in (self.state, self.step, self.cost, self.outcome))
        self.belief = resized(self.belief, size, 0.0)
        self.first_edge = resized(self.first_edge, size, UNAVAILABLE)
        self.edge_count = resized(self.edge_count, size, 0)

    def _grow_edges(self, needed: int) -> None:
        if needed > len(self.child):
            size = max(needed, 2 * len(self.child))
            self.child, self.cumprob = resized(self.child, size, 0), resized(self.cumprob, size, 0.0)


def resized(array: np.ndarray, rows: int, fill) -> np.ndarray:
    """``array`` with ``rows`` rows (a copy, the new rows set to ``fill``); itself if long enough.

    Planners keep per-node statistics in arrays of the graph's capacity and grow them with it.
    """
    if len(array) >= rows:
        return array
    out = np.full((rows,) + array.shape[1:], fill, dtype=array.dtype)
    out[: len(array)] = array
    return out


@njit(cache=True)
def _edge_blocks(parent, action, wanted, n_actions):
    """The successors of :meth:`BeliefGraph.expand` grouped into edge blocks.

    ``wanted`` (parents x actions, flat) marks the blocks to fill.  Returns ``(order, starts,
    counts, missing)``: ``order`` lists the wanted entries block by block (blocks in
    ``(parent row, action)`` order, entries in their order within a block: a stable counting
    sort), block ``f`` holds ``order[starts[f]:starts[f] + counts[f]]``, and ``missing`` is the
    first wanted block without a successor (-1: none).
    """
    counts = np.zeros(len(wanted), dtype=np.int64)
    for e in range(len(parent)):
        f = parent[e] * n_actions + action[e]
        if wanted[f]:
            counts[f] += 1
    starts = np.zeros(len(wanted), dtype=np.int64)
    missing = -1
    total = 0
    for f in range(len(wanted)):
        starts[f] = total
        total += counts[f]
        if missing < 0 and wanted[f] and counts[f] == 0:
            missing = f
    order = np.empty(total, dtype=np.int64)
    fill = starts.copy()
    for e in range(len(parent)):
        f = parent[e] * n_actions + action[e]
        if wanted[f]:
            order[fill[f]] = e
            fill[f] += 1
    return order, starts, counts, missing


@njit(cache=True)
def _fill_edge_blocks(prob, children, starts, counts, wanted, parents, n_edges, child, cumprob, first_edge,
                      edge_count):
    """Write the blocks of :func:`_edge_blocks` from edge ``n_edges`` on: the children, the
    cumulative probabilities of eq. (1) within each block (summed in entry order, divided by the
    block's total so that it ends at 1: a block does not depend on the batch it came in) and
    ``first_edge`` / ``edge_count`` of each wanted ``(parent, action)``."""
    n_actions = first_edge.shape[1]
    for k in range(len(children)):
        child[n_edges + k] = children[k]
    for f in range(len(wanted)):
        if not wanted[f]:
            continue
        g, a = parents[f // n_actions], f % n_actions
        first_edge[g, a], edge_count[g, a] = n_edges + starts[f], counts[f]
        lo, hi = starts[f], starts[f] + counts[f]
        running = 0.0
        for k in range(lo, hi):
            running += prob[k]
            cumprob[n_edges + k] = running
        for k in range(lo, hi):
            cumprob[n_edges + k] /= running
