"""Compiled belief expansion: the successors of a whole layer (eqs. (1)-(3)) and the merge rule.

Two numba kernels that the exact unfolding (:func:`~activeclass_ros.core.exact.unfold`) runs
once per layer instead of one numpy call per action and a sort-based merge:

* :func:`explicit_layer` enumerates, for every open node and every affordable action
  (``e + C(s, a) <= D``, Algorithm 1 line 8), the successors of an explicit HMMDP from its CSR
  transition table: probability ``sum_i b(i) T_i(s, a, s') O_i(z | s')`` (eq. (1)), posterior
  ``b(i) T_i O_i / P`` (eq. (2)) and cost ``e + C(s, a)`` (eq. (3)); zero-probability
  successors are pruned.  Entries come action by action, parent by parent, successor by
  successor, observation by observation, and every sum is taken in model order -- the order
  and the arithmetic of :meth:`ExplicitProblem.expand <activeclass_ros.core.explicit_problem.
  ExplicitProblem.expand>` driven by the numpy loop of
  :meth:`~activeclass_ros.core.problem.ClassificationProblem.expand_layer`, so both give the
  same floats bit for bit (``test_exact.py``);
* :func:`merge_layer` is :func:`~activeclass_ros.core.node_merge.merge_labels` with hash
  tables: on each of the ``d + 1`` offset grids of :func:`~activeclass_ros.core.node_merge.
  grid_cells` a node is united with the first node of its cell (union-find, the smaller index
  is the root), which gives the same connected components, the same representatives (the
  lowest index) and the same numbering.  Cells are compared in full, so a hash collision
  costs a probe, never a wrong merge.

For an explicit HMMDP the two run fused, two kernels a layer
(:meth:`ExplicitProblem.successor_layer <activeclass_ros.core.explicit_problem.ExplicitProblem.
successor_layer>`): :func:`explicit_open_successors` picks the open nodes, looks up ``C(s, a)``,
expands and buckets; :func:`merged_buckets` merges; :func:`merged_explicit_layer` numbers the
children, gathers the distinct nodes and applies the outcome rule -- the same calls as
``expand_layer`` + ``merge_layer`` + ``outcomes``, without the numpy gathers and Python calls
between them (a sixth of the medical example's unfolding time at H = 20: 8.4 -> 7.0 ms).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .jit import njit
from .node_merge import MERGE_RESOLUTION
from .outcome import OPEN_CODE, outcome_codes

#: Hash multiplier of the cell keys (the splitmix64 constant of :mod:`~activeclass_ros.core.node_merge`).
_MIX = np.uint64(0x9E3779B97F4A7C15)


@njit(cache=True)
def explicit_layer(states, beliefs, costs, step_costs, cost_limit, indptr, next_state, prob, observation_prob,
                   n_states):
    """Successors of the nodes ``(states[k], beliefs[k], costs[k])`` under every affordable action.

    ``step_costs`` is ``C(s, a)`` of each node, ``(n, A)``; ``observation_prob`` is ``O_i(z | s')``,
    ``(M, S, Z)``, with ``Z = 0`` for a model without observations (then ``observation`` is -1).
    Returns ``(parent, action, prob, child_state, observation, child_belief, child_cost)``.
    """
    n, n_actions = step_costs.shape
    n_models = beliefs.shape[1]
    n_obs = observation_prob.shape[2]
    per_successor = max(n_obs, 1)
    bound = 0  # entries before pruning: sizes the outputs
    for a in range(n_actions):
        for k in range(n):
            if costs[k] + step_costs[k, a] <= cost_limit:
                row = a * n_states + states[k]
                bound += (indptr[row + 1] - indptr[row]) * per_successor
    out_parent = np.empty(bound, dtype=np.int64)
    out_action = np.empty(bound, dtype=np.int64)
    out_prob = np.empty(bound)
    out_state = np.empty(bound, dtype=np.int64)
    out_obs = np.empty(bound, dtype=np.int64)
    out_belief = np.empty((bound, n_models))
    out_cost = np.empty(bound)
    joint = np.empty(n_models)
    m = 0
    for a in range(n_actions):
        for k in range(n):
            cost = costs[k] + step_costs[k, a]
            if cost > cost_limit:
                continue
            row = a * n_states + states[k]
            for e in range(indptr[row], indptr[row + 1]):
                s_next = next_state[e]
                for z in range(per_successor):
                    total = 0.0
                    for i in range(n_models):
                        joint[i] = beliefs[k, i] * prob[i, e]  # b(i) T_i(s, a, s')
                        if n_obs > 0:
                            joint[i] *= observation_prob[i, s_next, z]  # ... O_i(z | s')
                        total += joint[i]  # eq. (1)
                    if total > 0.0:
                        out_parent[m], out_action[m], out_prob[m] = k, a, total
                        out_state[m], out_obs[m], out_cost[m] = s_next, z if n_obs > 0 else -1, cost
                        for i in range(n_models):
                            out_belief[m, i] = joint[i] / total  # eq. (2)
                        m += 1
    return (out_parent[:m], out_action[:m], out_prob[:m], out_state[:m], out_obs[:m], out_belief[:m],
            out_cost[:m])


@njit(cache=True)
def explicit_open_successors(states, beliefs, costs, outcome, state_costs, cost_limit, indptr, next_state, prob,
                             observation_prob, n_states):
    """:func:`explicit_layer` on the open nodes of a whole layer, its children bucketed for the merge.

    The first half of one layer of Algorithm 1 (lines 5-13) for an explicit HMMDP, in one
    call: the nodes with ``outcome`` OPEN are expanded under every affordable action
    (``state_costs`` is ``C(s, a)`` of every state, ``(S, A)``) and their children bucketed by
    state (:func:`_bucketed`).  Returns ``(parent, action, prob, child_state, child_belief,
    child_cost, starts, order, scaled, others)``: the entries of :func:`explicit_layer`, with
    ``parent`` an index into the layer (``parent`` and ``action`` int32), then the buckets.
    """
    # np.flatnonzero written out: numba's own makes loading this kernel import numba's array
    # maths, and with it scipy (0.2-0.3 s of a cold start; core/jit.py)
    open_nodes = np.empty(len(outcome), dtype=np.int64)
    n_open = 0
    for k in range(len(outcome)):
        if outcome[k] == OPEN_CODE:
            open_nodes[n_open] = k
            n_open += 1
    open_nodes = open_nodes[:n_open]
    open_states = states[open_nodes]
    parent, action, p, child_state, _, child_belief, child_cost = explicit_layer(
        open_states, beliefs[open_nodes], costs[open_nodes], state_costs[open_states], cost_limit, indptr, next_state,
        prob, observation_prob, n_states)
    edge_parent = np.empty(len(parent), dtype=np.int32)  # the edges are kept: 4 bytes an index, not 8
    edge_action = np.empty(len(parent), dtype=np.int32)
    for e in range(len(parent)):
        edge_parent[e], edge_action[e] = open_nodes[parent[e]], action[e]
    starts, order, scaled, others = _bucketed(child_state, np.empty((len(child_state), 0), dtype=np.int64),
                                              child_cost, child_belief)
    return edge_parent, edge_action, p, child_state, child_belief, child_cost, starts, order, scaled, others


@njit(cache=True)
def merged_explicit_layer(parent, order, child_state, child_belief, child_cost, unsafe, state_costs, step,
                          bound_matrix, bound_lower, bound_upper, goal_matrix, goal_thresholds, tolerance, horizon,
                          cost_limit):
    """The second half of a layer of Algorithm 1 (line 14) for an explicit HMMDP: the children
    of :func:`explicit_open_successors` numbered by the merged forest ``parent``
    (:func:`merged_buckets`), the distinct nodes and their outcome codes
    (:func:`~activeclass_ros.core.outcome.outcome_codes`; ``unsafe`` (S,) marks the unsafe
    states, ``state_costs`` is ``C(s, a)``, the rest are the rule's parameters).  Returns
    ``(child, states, beliefs, costs, outcome)``: the node each child is (int32), then the nodes."""
    child, first = _numbered(parent, order, np.empty(len(order), dtype=np.int32))
    states, beliefs, costs = child_state[first], child_belief[first], child_cost[first]
    outcome = outcome_codes(unsafe[states], beliefs, costs, np.full(len(first), step), state_costs[states],
                            bound_matrix, bound_lower, bound_upper, goal_matrix, goal_thresholds, tolerance, horizon,
                            cost_limit)
    return child, states, beliefs, costs, outcome


@njit(cache=True)
def cell_slot(row, mask):
    """The first slot of the cell key ``row`` (int64 columns) in an open-addressing table of
    ``mask + 1`` slots: a splitmix64-style multiply-xor hash of the columns."""
    h = np.uint64(0)
    for c in range(len(row)):
        h = (h ^ np.uint64(row[c])) * _MIX
    return (h ^ (h >> np.uint64(31))) & mask


@njit(cache=True)
def _root(parent, k):
    while parent[k] != k:
        parent[k] = parent[parent[k]]  # path halving
        k = parent[k]
    return k


@njit(cache=True)
def _same_row(columns, k, r):
    for c in range(columns.shape[1]):
        if columns[k, c] != columns[r, c]:
            return False
    return True


def merge_layer(exact, costs, beliefs):
    """Group equal nodes: :func:`~activeclass_ros.core.node_merge.merge_labels` by hashing.

    ``exact`` holds the columns compared exactly (``(n, e)`` int64, the first one a state index);
    the coordinates are the cost ``costs`` (n,) and the first ``|M| - 1`` belief entries of
    ``beliefs`` (n, M), ``d = |M|`` of them.  Returns ``(inverse, first)`` as ``merge_labels``.

    Equal nodes have equal states, so the nodes are bucketed by state (a stable counting sort,
    which keeps the index order within a bucket, :func:`_bucketed`) and each bucket is merged
    alone (:func:`_merge_buckets`), with a hash table of its own size that stays in cache (2x
    faster than one table for the layer) and keys without the state, which the bucket's nodes
    share.  Buckets share nothing, so a layer of at least
    :data:`THREADED_MERGE_MIN` entries has its buckets split between :data:`MERGE_THREADS`
    threads (the kernels release the GIL); every bucket is still merged by one thread in index
    order, so the result does not depend on the threads.
    """
    exact = np.ascontiguousarray(exact, dtype=np.int64)
    starts, order, scaled, others = _bucketed(exact[:, 0], exact[:, 1:], np.ascontiguousarray(costs, dtype=float),
                                              np.ascontiguousarray(beliefs, dtype=float))
    return _numbered(merged_buckets(starts, scaled, others), order, np.empty(len(order), dtype=np.int64))


def merged_buckets(starts, scaled, others) -> np.ndarray:
    """The union-find forest over positions (the smaller position, = node index, is each root)
    after :func:`_merge_buckets` on every bucket of :func:`_bucketed`'s output -- split between
    threads from :data:`THREADED_MERGE_MIN` entries (see :func:`merge_layer`)."""
    parent = np.arange(len(scaled))
    n_buckets = len(starts) - 1
    threads = MERGE_THREADS if len(scaled) >= THREADED_MERGE_MIN else 1
    if threads == 1:
        _merge_buckets(starts, 0, n_buckets, scaled, others, parent)
    else:  # bucket ranges of about equal entries
        cuts = np.searchsorted(starts, np.linspace(0, len(scaled), threads + 1)[1:-1])
        bounds = [0, *cuts.tolist(), n_buckets]
        list(_pool().map(lambda k: _merge_buckets(starts, bounds[k], bounds[k + 1], scaled, others, parent),
                         range(threads)))
    return parent


#: Threads that merge the buckets of a large layer (:func:`merge_layer`): the CPUs this
#: process may use, at most 4.
MERGE_THREADS = min(4, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)
#: Entries from which a layer's merge is split between threads (below, one thread is faster).
THREADED_MERGE_MIN = 200_000
_POOL: list[ThreadPoolExecutor] = []
if hasattr(os, "register_at_fork"):  # a forked process has none of its parent's threads: its own pool
    os.register_at_fork(after_in_child=_POOL.clear)


def _pool() -> ThreadPoolExecutor:
    if not _POOL:
        _POOL.append(ThreadPoolExecutor(MERGE_THREADS, thread_name_prefix="activeclass-merge"))
    return _POOL[0]


@njit(cache=True)
def _bucketed(states, exact_others, costs, beliefs):
    """The stable counting sort of :func:`merge_layer` by state: ``(starts, order, scaled,
    others)`` -- bucket ``b`` holds positions ``starts[b]:starts[b + 1]``, ``order[p]`` is the
    node at position ``p``, ``scaled[p]`` its coordinates in cells, ``others[p]`` its exact
    columns after the state, ``exact_others[order[p]]`` (the state is the bucket's: no need to
    compare it)."""
    n, d = beliefs.shape
    n_buckets = 1
    for k in range(n):
        n_buckets = max(n_buckets, states[k] + 1)
    starts = np.zeros(n_buckets + 1, dtype=np.int64)
    for k in range(n):
        starts[states[k] + 1] += 1
    for b in range(n_buckets):
        starts[b + 1] += starts[b]
    order = np.empty(n, dtype=np.int64)  # position -> node
    fill = starts[:-1].copy()
    for k in range(n):
        order[fill[states[k]]] = k
        fill[states[k]] += 1
    scaled = np.empty((n, d))
    others = np.empty((n, exact_others.shape[1]), dtype=np.int64)
    for p in range(n):
        k = order[p]
        scaled[p, 0] = costs[k] / MERGE_RESOLUTION
        for c in range(1, d):
            scaled[p, c] = beliefs[k, c - 1] / MERGE_RESOLUTION
        for c in range(exact_others.shape[1]):
            others[p, c] = exact_others[k, c]
    return starts, order, scaled, others


@njit(cache=True)
def _merge_buckets(starts, b_lo, b_hi, scaled, others, parent):
    """Unite the nodes of buckets ``b_lo:b_hi`` that share a cell on one of the ``d + 1`` grids.

    A node whose cell on a grid is its component root's cell is not looked up on that grid: the
    root's entry already leads that cell to the component (the root, a smaller index, came
    first and, being a root then, was looked up), so the components do not change."""
    d = scaled.shape[1]
    n_others = others.shape[1]  # the exact columns but the state, which all of a bucket share
    width = n_others + d
    largest = 0
    for b in range(b_lo, b_hi):
        largest = max(largest, starts[b + 1] - starts[b])
    size = 1
    while size < 2 * largest:
        size *= 2
    table = np.empty(size, dtype=np.int64)  # positions within the bucket, -1: empty slot
    cells = np.empty((largest, width), dtype=np.int64)  # the bucket's rows of grid_cells(...)[j]
    for b in range(b_lo, b_hi):
        lo, m = starts[b], starts[b + 1] - starts[b]
        if m == 0:
            continue
        bucket_size = 1
        while bucket_size < 2 * m:
            bucket_size *= 2
        mask = np.uint64(bucket_size - 1)
        for j in range(d + 1):  # the d + 1 offset grids
            offset = j / (d + 1)
            for p in range(m):
                for c in range(n_others):
                    cells[p, c] = others[lo + p, c]
                for c in range(d):
                    cells[p, n_others + c] = np.int64(np.floor(scaled[lo + p, c] + offset))
            table[:bucket_size] = -1
            for p in range(m):
                mine = _root(parent, lo + p)
                if mine != lo + p and _same_row(cells, p, mine - lo):
                    continue  # the root's entry already leads this cell to the component
                slot = cell_slot(cells[p], mask)
                while True:
                    q = table[slot]
                    if q < 0:
                        table[slot] = p
                        break
                    if _same_row(cells, p, q):  # same cell: one node (union, the smaller root wins)
                        other = _root(parent, lo + q)
                        if mine < other:
                            parent[other] = mine
                        elif other < mine:
                            parent[mine] = other
                        break
                    slot = (slot + np.uint64(1)) & mask


@njit(cache=True)
def _numbered(parent, order, inverse):
    """``(inverse, first)`` of :func:`merge_layer` from the union-find over positions ``parent``
    (left flattened: each entry its root): groups numbered in order of their representative, the
    smallest member.  ``inverse`` (n,) is filled and returned (its dtype is the caller's choice)."""
    n = len(order)
    is_first = np.zeros(n, dtype=np.bool_)
    for p in range(n):
        parent[p] = _root(parent, p)
        if parent[p] == p:
            is_first[order[p]] = True
    first = np.empty(n, dtype=np.int64)
    groups = 0
    for k in range(n):
        if is_first[k]:  # a representative: its own group's number
            inverse[k], first[groups] = groups, k
            groups += 1
    for p in range(n):
        if parent[p] != p:
            inverse[order[p]] = inverse[order[parent[p]]]
    return inverse, first[:groups]
