"""The belief graph's merge index, compiled: the incremental merge rule with open-addressing tables.

:class:`HashedMergeIndex` is :class:`~activeclass_ros.core.node_merge.MergeIndex` (a node joins
the first earlier node that shares a cell with it on some grid) with one numba hash table per
grid instead of one dict per grid; the belief graph of CB-AMS and MCTS
(:mod:`~activeclass_ros.core.belief_graph`) adds its nodes through it.  The cells are hashed as
the exact solver's layer merge hashes them (:func:`~activeclass_ros.core.expansion_kernel.cell_slot`).
"""

from __future__ import annotations

import numpy as np

from .expansion_kernel import cell_slot
from .jit import njit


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
    slot = cell_slot(row, mask)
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
