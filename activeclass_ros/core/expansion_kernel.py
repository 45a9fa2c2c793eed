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
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .jit import njit
from .node_merge import MERGE_RESOLUTION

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
    starts, order, scaled, others = _bucketed(exact, np.ascontiguousarray(costs, dtype=float),
                                              np.ascontiguousarray(beliefs, dtype=float))
    parent = np.arange(len(order))  # union-find over positions; the smaller position (= node index) is the root
    n_buckets = len(starts) - 1
    threads = MERGE_THREADS if len(order) >= THREADED_MERGE_MIN else 1
    if threads == 1:
        _merge_buckets(starts, 0, n_buckets, scaled, others, parent)
    else:  # bucket ranges of about equal entries
        cuts = np.searchsorted(starts, np.linspace(0, len(order), threads + 1)[1:-1])
        bounds = [0, *cuts.tolist(), n_buckets]
        list(_pool().map(lambda k: _merge_buckets(starts, bounds[k], bounds[k + 1], scaled, others, parent),
                         range(threads)))
    return _numbered(parent, order)


#: Threads that merge the buckets of a large layer (:func:`merge_layer`): the CPUs this
#: process may use, at most 4.
MERGE_THREADS = min(4, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)
#: Entries from which a layer's merge is split between threads (below, one thread is faster).
THREADED_MERGE_MIN = 200_000
_POOL: list[ThreadPoolExecutor] = []


def _pool() -> ThreadPoolExecutor:
    if not _POOL:
        _POOL.append(ThreadPoolExecutor(MERGE_THREADS, thread_name_prefix="activeclass-merge"))
    return _POOL[0]


@njit(cache=True)
def _bucketed(exact, costs, beliefs):
    """The stable counting sort of :func:`merge_layer` by state: ``(starts, order, scaled,
    others)`` -- bucket ``b`` holds positions ``starts[b]:starts[b + 1]``, ``order[p]`` is the
    node at position ``p``, ``scaled[p]`` its coordinates in cells, ``others[p]`` its exact
    columns after the state (the state is the bucket's: no need to compare it)."""
    n, d = beliefs.shape
    n_exact = exact.shape[1]
    n_buckets = 1
    for k in range(n):
        n_buckets = max(n_buckets, exact[k, 0] + 1)
    starts = np.zeros(n_buckets + 1, dtype=np.int64)
    for k in range(n):
        starts[exact[k, 0] + 1] += 1
    for b in range(n_buckets):
        starts[b + 1] += starts[b]
    order = np.empty(n, dtype=np.int64)  # position -> node
    fill = starts[:-1].copy()
    for k in range(n):
        order[fill[exact[k, 0]]] = k
        fill[exact[k, 0]] += 1
    scaled = np.empty((n, d))
    others = np.empty((n, n_exact - 1), dtype=np.int64)
    for p in range(n):
        k = order[p]
        scaled[p, 0] = costs[k] / MERGE_RESOLUTION
        for c in range(1, d):
            scaled[p, c] = beliefs[k, c - 1] / MERGE_RESOLUTION
        for c in range(1, n_exact):
            others[p, c - 1] = exact[k, c]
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
                h = np.uint64(0)
                for c in range(width):
                    h = (h ^ np.uint64(cells[p, c])) * _MIX
                slot = (h ^ (h >> np.uint64(31))) & mask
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
def _numbered(parent, order):
    """``(inverse, first)`` of :func:`merge_layer` from the union-find over positions: groups
    numbered in order of their representative, the smallest member."""
    n = len(order)
    root = np.empty(n, dtype=np.int64)
    is_first = np.zeros(n, dtype=np.bool_)
    for p in range(n):
        root[p] = _root(parent, p)
        if root[p] == p:
            is_first[order[p]] = True
    group = np.empty(n, dtype=np.int64)
    first = np.empty(n, dtype=np.int64)
    groups = 0
    for k in range(n):
        if is_first[k]:
            group[k], first[groups] = groups, k
            groups += 1
    inverse = np.empty(n, dtype=np.int64)
    for p in range(n):
        inverse[order[p]] = group[order[root[p]]]
    return inverse, first[:groups]


class HashedMergeIndex:
    """:class:`~activeclass_ros.core.node_merge.MergeIndex` with compiled open-addressing tables.

    The same rule on the same cells (:func:`~activeclass_ros.core.node_merge.grid_cells`): a
    node joins the first earlier node that shares a cell with it on some grid (grids in order),
    and its cells on every grid then lead to that node; the same ids, also within a batch.
    One table per grid holds each cell's key in full, so a hash collision costs a probe, never
    a wrong merge.  Tables start with ``capacity`` slots (4096: the medical example's graph
    fits without a rehash, which costs a cold decision ~0.3 ms) and double when half full.
    """

    def __init__(self, capacity: int = 4096):
        self._capacity = capacity
        self._keys: np.ndarray | None = None  # (grids, capacity, width), made at the first call
        self._values: np.ndarray | None = None  # (grids, capacity): node id, -1 for an empty slot
        self._counts: np.ndarray | None = None  # (grids,): occupied slots

    def ids(self, cells: list[np.ndarray], next_id: int) -> tuple[np.ndarray, list[int]]:
        """Ids of the nodes whose :func:`grid_cells` are ``cells`` and the rows that are new
        (:meth:`MergeIndex.ids <activeclass_ros.core.node_merge.MergeIndex.ids>`)."""
        stacked = np.ascontiguousarray(np.stack(cells), dtype=np.int64)  # (grids, n, width)
        grids, n, width = stacked.shape
        if self._keys is None:
            self._keys = np.zeros((grids, self._capacity, width), dtype=np.int64)
            self._values = np.full((grids, self._capacity), -1, dtype=np.int64)
            self._counts = np.zeros(grids, dtype=np.int64)
        while 2 * (int(self._counts.max()) + n) > self._values.shape[1]:
            self._keys, self._values = _rehashed(self._keys, self._values, 2 * self._values.shape[1])
        ids, is_new = _index_ids(self._keys, self._values, self._counts, stacked, next_id)
        return ids, np.flatnonzero(is_new).tolist()


@njit(cache=True)
def _key_slot(keys, values, j, row, mask):
    """The slot of grid ``j``'s table that holds ``row`` or, if none does, the empty slot it goes in."""
    h = np.uint64(0)
    for c in range(len(row)):
        h = (h ^ np.uint64(row[c])) * _MIX
    slot = (h ^ (h >> np.uint64(31))) & mask
    while values[j, slot] >= 0:
        same = True
        for c in range(len(row)):
            if keys[j, slot, c] != row[c]:
                same = False
                break
        if same:
            break
        slot = (slot + np.uint64(1)) & mask
    return slot


@njit(cache=True)
def _index_ids(keys, values, counts, cells, next_id):
    grids, n, _ = cells.shape
    mask = np.uint64(values.shape[1] - 1)
    ids = np.empty(n, dtype=np.int64)
    is_new = np.zeros(n, dtype=np.bool_)
    slots = np.empty(grids, dtype=np.uint64)
    fresh = 0
    for k in range(n):
        found = -1
        for j in range(grids):
            slots[j] = _key_slot(keys, values, j, cells[j, k], mask)
            if found < 0 and values[j, slots[j]] >= 0:
                found = values[j, slots[j]]
        if found < 0:
            found = next_id + fresh
            fresh += 1
            is_new[k] = True
        for j in range(grids):  # setdefault on every grid
            if values[j, slots[j]] < 0:
                values[j, slots[j]] = found
                keys[j, slots[j]] = cells[j, k]
                counts[j] += 1
        ids[k] = found
    return ids, is_new


@njit(cache=True)
def _rehashed(keys, values, capacity):
    grids, old, width = keys.shape
    new_keys = np.zeros((grids, capacity, width), dtype=np.int64)
    new_values = np.full((grids, capacity), -1, dtype=np.int64)
    mask = np.uint64(capacity - 1)
    for j in range(grids):
        for s in range(old):
            if values[j, s] >= 0:
                slot = _key_slot(new_keys, new_values, j, keys[j, s], mask)
                new_values[j, slot] = values[j, s]
                new_keys[j, slot] = keys[j, s]
    return new_keys, new_values
