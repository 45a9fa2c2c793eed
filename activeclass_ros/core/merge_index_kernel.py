"""The belief graph's merge index, compiled: the incremental merge rule with open-addressing tables.

:class:`HashedMergeIndex` is :class:`~activeclass_ros.core.node_merge.MergeIndex` (a node joins
the first earlier node that shares a cell with it on some grid) with one numba hash table per
grid instead of one dict per grid; the belief graph of CB-AMS and MCTS
(:mod:`~activeclass_ros.core.belief_graph`) adds its nodes through it.  The kernel computes each
node's cells itself, as :func:`~activeclass_ros.core.node_merge.grid_cells` does, and hashes them
as the exact solver's layer merge does (:func:`~activeclass_ros.core.expansion_kernel.cell_slot`).
"""

from __future__ import annotations

import numpy as np

from .expansion_kernel import cell_slot
from .jit import njit
from .node_merge import MERGE_RESOLUTION


class HashedMergeIndex:
    """:class:`~activeclass_ros.core.node_merge.MergeIndex` with compiled open-addressing tables.

    The same rule on the same cells (:func:`~activeclass_ros.core.node_merge.grid_cells`): a
    node joins the first earlier node that shares a cell with it on some grid (grids in order),
    and its cells on every grid then lead to that node; the same ids, also within a batch.
    Each slot of a grid's table holds the node id (-1: empty) and the cell's key in full, in
    one row, so that a probe reads one cache line and a hash collision costs a probe, never a
    wrong merge.  Tables start with ``capacity`` slots (4096: the medical example's graph fits
    without a rehash, which costs a cold decision ~0.3 ms) and double when half full.
    """

    def __init__(self, capacity: int = 4096):
        self._capacity = capacity
        self._slots: np.ndarray | None = None  # (grids, capacity, 1 + width): id, then key; made at the first call
        self._counts: np.ndarray | None = None  # (grids,): occupied slots

    def ids(self, exact: np.ndarray, costs: np.ndarray, beliefs: np.ndarray, next_id: int) -> tuple[np.ndarray, list[int]]:
        """Ids of the nodes with exact columns ``exact`` (n, e), costs ``costs`` (n,) and beliefs
        ``beliefs`` (n, M), and the rows that are new: :meth:`MergeIndex.ids
        <activeclass_ros.core.node_merge.MergeIndex.ids>` of their :func:`grid_cells`; a node
        that equals no earlier node gets the next free id from ``next_id``."""
        exact = np.ascontiguousarray(exact, dtype=np.int64)
        beliefs = np.ascontiguousarray(beliefs, dtype=float)
        n, width = len(exact), exact.shape[1] + beliefs.shape[1]
        if self._slots is None:
            grids = beliefs.shape[1] + 1
            self._slots = np.full((grids, self._capacity, 1 + width), -1, dtype=np.int64)
            self._counts = np.zeros(grids, dtype=np.int64)
        while 2 * (int(self._counts.max()) + n) > self._slots.shape[1]:
            self._slots = _rehashed(self._slots, 2 * self._slots.shape[1])
        ids, is_new = _index_ids(self._slots, self._counts, exact, np.ascontiguousarray(costs, dtype=float),
                                 beliefs, next_id)
        return ids, np.flatnonzero(is_new).tolist()


@njit(cache=True)
def _index_ids(slots, counts, exact, costs, beliefs, next_id):
    """The ids of :meth:`HashedMergeIndex.ids` (and whether each is new), the tables updated.

    Node ``k``'s key on grid ``j`` is :func:`~activeclass_ros.core.node_merge.grid_cells`'s
    row: its exact columns, then ``floor(x / MERGE_RESOLUTION + j / (d + 1))`` of its cost and
    first ``|M| - 1`` belief entries."""
    grids = slots.shape[0]
    n, n_exact = exact.shape
    d = grids - 1
    mask = np.uint64(slots.shape[1] - 1)
    ids = np.empty(n, dtype=np.int64)
    is_new = np.zeros(n, dtype=np.bool_)
    width = n_exact + d
    keys = np.empty((grids, width), dtype=np.int64)
    where = np.empty(grids, dtype=np.uint64)
    fresh = 0
    for k in range(n):
        found = -1
        for j in range(grids):
            offset = j / grids
            for c in range(n_exact):
                keys[j, c] = exact[k, c]
            keys[j, n_exact] = np.int64(np.floor(costs[k] / MERGE_RESOLUTION + offset))
            for c in range(1, d):
                keys[j, n_exact + c] = np.int64(np.floor(beliefs[k, c - 1] / MERGE_RESOLUTION + offset))
            slot = cell_slot(keys[j], mask)  # probe for the key, or the empty slot it goes in
            while slots[j, slot, 0] >= 0:  # (written out here: as a function taking the table, 4x slower)
                same = True
                for c in range(width):
                    if slots[j, slot, 1 + c] != keys[j, c]:
                        same = False
                        break
                if same:
                    break
                slot = (slot + np.uint64(1)) & mask
            where[j] = slot
            if found < 0 and slots[j, slot, 0] >= 0:
                found = slots[j, slot, 0]
        if found < 0:
            found = next_id + fresh
            fresh += 1
            is_new[k] = True
        for j in range(grids):  # setdefault on every grid
            if slots[j, where[j], 0] < 0:
                slots[j, where[j], 0] = found
                slots[j, where[j], 1:] = keys[j]
                counts[j] += 1
        ids[k] = found
    return ids, is_new


@njit(cache=True)
def _rehashed(slots, capacity):
    """The tables with ``capacity`` slots each, every entry re-inserted."""
    grids, old, row = slots.shape
    new_slots = np.full((grids, capacity, row), -1, dtype=np.int64)
    mask = np.uint64(capacity - 1)
    for j in range(grids):
        for s in range(old):
            if slots[j, s, 0] >= 0:  # keys are distinct: the first empty slot from the key's
                slot = cell_slot(slots[j, s, 1:], mask)
                while new_slots[j, slot, 0] >= 0:
                    slot = (slot + np.uint64(1)) & mask
                new_slots[j, slot] = slots[j, s]
    return new_slots
