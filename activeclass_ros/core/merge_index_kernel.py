"""The belief graph's merge index, compiled: the incremental merge rule with open-addressing tables.

:class:`HashedMergeIndex` is :class:`~activeclass_ros.core.node_merge.MergeIndex` (a node joins
the first earlier node that shares a cell with it on some grid) with one numba hash table per
grid instead of one dict per grid; the belief graph of CB-AMS and MCTS
(:mod:`~activeclass_ros.core.belief_graph`) adds its nodes through it.  The kernel computes each
node's cells itself, as :func:`~activeclass_ros.core.node_merge.grid_cells` does, and hashes them
as the exact solver's layer merge does (:func:`~activeclass_ros.core.expansion_kernel.cell_slot`).

A slot does not hold its cell's key: it holds the node id the cell leads to and the *source*,
the node whose cell it is, and the sources are kept once, their exact columns and coordinates,
from which the key on any grid is computed again (the same arithmetic, so the same integers).
With ``d + 1`` grids of ``e + d`` key columns, stored keys cost ``8 (e + d + 1)`` bytes a slot
and a slot now 8, plus ``8 (e + d)`` a source: on the wildlife example (5 grids, 6 columns) the
index of a 186k-node graph took 140 MB with keys in the slots, and doubling it in the middle of
a decision took about 0.3 s.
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
    Each slot of a grid's table holds the id its cell leads to (-1: empty) and its source (the
    node whose cell it is, an index into the sources); a probe compares the cells in full, so
    a hash collision costs a probe, never a wrong merge.  Tables start with ``capacity`` slots
    (4096: the medical example's graph fits without a rehash) and double when half full.
    """

    def __init__(self, capacity: int = 4096):
        self._capacity = capacity
        self._slots: np.ndarray | None = None  # (grids, capacity, 2) int32: id, source; made at the first call
        self._counts: np.ndarray | None = None  # (grids,): occupied slots
        self._source_exact: np.ndarray | None = None  # (sources, e): the exact columns of each source
        self._source_coords: np.ndarray | None = None  # (sources, d): its cost and first |M| - 1 belief entries
        self._n_sources = np.zeros(1, dtype=np.int64)

    def ids(self, exact: np.ndarray, costs: np.ndarray, beliefs: np.ndarray, next_id: int) -> tuple[np.ndarray, list[int]]:
        """Ids of the nodes with exact columns ``exact`` (n, e), costs ``costs`` (n,) and beliefs
        ``beliefs`` (n, M), and the rows that are new: :meth:`MergeIndex.ids
        <activeclass_ros.core.node_merge.MergeIndex.ids>` of their :func:`grid_cells`; a node
        that equals no earlier node gets the next free id from ``next_id``."""
        exact = np.ascontiguousarray(exact, dtype=np.int64)
        beliefs = np.ascontiguousarray(beliefs, dtype=float)
        n = len(exact)
        if self._slots is None:
            grids = beliefs.shape[1] + 1
            self._slots = np.full((grids, self._capacity, 2), -1, dtype=np.int32)
            self._counts = np.zeros(grids, dtype=np.int64)
            self._source_exact = np.zeros((self._capacity // 2, exact.shape[1]), dtype=np.int64)
            self._source_coords = np.zeros((self._capacity // 2, grids - 1))
        while 2 * (int(self._counts.max()) + n) > self._slots.shape[1]:
            self._slots = _rehashed(self._slots, self._source_exact, self._source_coords, 2 * self._slots.shape[1])
        needed = int(self._n_sources[0]) + n  # each node is a source at most once
        if needed > len(self._source_exact):
            size = max(needed, 2 * len(self._source_exact))
            self._source_exact = _grown(self._source_exact, size)
            self._source_coords = _grown(self._source_coords, size)
        if next_id + n >= 2**31:
            raise OverflowError("the merge index holds ids below 2**31")
        ids, is_new = _index_ids(self._slots, self._counts, self._source_exact, self._source_coords,
                                 self._n_sources, exact, np.ascontiguousarray(costs, dtype=float), beliefs, next_id)
        return ids, np.flatnonzero(is_new).tolist()


def _grown(array: np.ndarray, rows: int) -> np.ndarray:
    out = np.zeros((rows,) + array.shape[1:], dtype=array.dtype)
    out[: len(array)] = array
    return out


@njit(cache=True)
def _cell(x, offset):
    """The cell of coordinate ``x`` on the grid shifted by ``offset`` cells: the one formula of
    a node's keys and of the keys computed again from a source, so both give the same integers."""
    return np.int64(np.floor(x / MERGE_RESOLUTION + offset))


@njit(cache=True)
def _index_ids(slots, counts, source_exact, source_coords, n_sources, exact, costs, beliefs, next_id):
    """The ids of :meth:`HashedMergeIndex.ids` (and whether each is new), the tables updated.

    Node ``k``'s key on grid ``j`` is :func:`~activeclass_ros.core.node_merge.grid_cells`'s
    row: its exact columns, then ``floor(x / MERGE_RESOLUTION + j / (d + 1))`` of its cost and
    first ``|M| - 1`` belief entries; a slot's key is that of its source, computed the same way.
    A node that sets a slot on some grid becomes a source (appended at ``n_sources[0]``)."""
    grids = slots.shape[0]
    n, n_exact = exact.shape
    d = grids - 1
    width = n_exact + d
    mask = np.uint64(slots.shape[1] - 1)
    ids = np.empty(n, dtype=np.int64)
    is_new = np.zeros(n, dtype=np.bool_)
    keys = np.empty((grids, width), dtype=np.int64)
    where = np.empty(grids, dtype=np.uint64)
    fresh = 0
    for k in range(n):
        found = -1
        for j in range(grids):
            offset = j / grids
            for c in range(n_exact):
                keys[j, c] = exact[k, c]
            keys[j, n_exact] = _cell(costs[k], offset)
            for c in range(1, d):
                keys[j, n_exact + c] = _cell(beliefs[k, c - 1], offset)
            slot = cell_slot(keys[j], mask)  # probe for the key, or the empty slot it goes in
            while slots[j, slot, 0] >= 0:  # (written out here: as a function taking the table, 4x slower)
                s = slots[j, slot, 1]
                same = True
                for c in range(n_exact):
                    if source_exact[s, c] != keys[j, c]:
                        same = False
                        break
                if same:
                    for c in range(d):
                        if _cell(source_coords[s, c], offset) != keys[j, n_exact + c]:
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
        source = -1
        for j in range(grids):  # setdefault on every grid
            if slots[j, where[j], 0] < 0:
                if source < 0:  # k becomes a source
                    source = n_sources[0]
                    n_sources[0] += 1
                    for c in range(n_exact):
                        source_exact[source, c] = exact[k, c]
                    source_coords[source, 0] = costs[k]
                    for c in range(1, d):
                        source_coords[source, c] = beliefs[k, c - 1]
                slots[j, where[j], 0] = found
                slots[j, where[j], 1] = source
                counts[j] += 1
        ids[k] = found
    return ids, is_new


@njit(cache=True)
def _rehashed(slots, source_exact, source_coords, capacity):
    """The tables with ``capacity`` slots each, every entry re-inserted at its source's key."""
    grids, old, _ = slots.shape
    n_exact, d = source_exact.shape[1], source_coords.shape[1]
    new_slots = np.full((grids, capacity, 2), -1, dtype=np.int32)
    mask = np.uint64(capacity - 1)
    key = np.empty(n_exact + d, dtype=np.int64)
    for j in range(grids):
        offset = j / grids
        for t in range(old):
            if slots[j, t, 0] >= 0:  # keys are distinct: the first empty slot from the key's
                s = slots[j, t, 1]
                for c in range(n_exact):
                    key[c] = source_exact[s, c]
                for c in range(d):
                    key[n_exact + c] = _cell(source_coords[s, c], offset)
                slot = cell_slot(key, mask)
                while new_slots[j, slot, 0] >= 0:
                    slot = (slot + np.uint64(1)) & mask
                new_slots[j, slot, 0], new_slots[j, slot, 1] = slots[j, t, 0], s
    return new_slots
