"""Merging equal belief nodes despite floating-point round-off (Algorithm 1, ``if q' not in Q``).

Two nodes ``(s, b, e)`` and ``(s, b', e')`` are the same node of the belief MDP when
``s = s'`` and ``(e, b)`` equals ``(e', b')``; computed along different paths, equal
beliefs differ by round-off (~1e-16).  Comparing on one rounding grid of cell ``delta``
fails when a value sits next to a cell boundary, so we compare on ``d + 1`` grids, each
shifted by ``delta / (d + 1)``, where ``d`` is the number of coordinates (the cost and the
first ``|M| - 1`` belief entries; the last is implied).  Two nodes merge if some grid puts
them in the same cell, transitively (connected components).

Guarantees, with ``delta =`` :data:`MERGE_RESOLUTION`:

* nodes closer than ``delta / (d + 1)`` in every coordinate always merge: a pair that close
  straddles the cell boundaries of at most one grid per coordinate, so at most ``d`` of the
  ``d + 1`` grids separate it;
* nodes that differ by more than ``delta`` in some coordinate are never put in one cell,
  so they merge only through a chain of nodes each within ``delta`` of the next.

Round-off is many orders of magnitude below ``delta / (d + 1)``, and distinct beliefs of
the examples differ by far more than ``delta``: equal nodes merge, different ones do not.

One rule, two users: the exact solver merges a whole layer at once (:func:`merge_labels`,
connected components); the belief graph of CB-AMS and MCTS adds nodes one batch at a time
(:class:`MergeIndex`: a node joins the first earlier node that shares a cell with it on some
grid, and its cells on every grid then lead to that node).  Both compare on the cells of
:func:`grid_cells`, so the guarantees above hold for both.
"""

from __future__ import annotations

import numpy as np

#: Cell size of the comparison grids (belief entries are in [0, 1]; costs are compared absolutely).
MERGE_RESOLUTION = 1e-9

_MIX = np.int64(-7046029254386353131)  # odd 64-bit constant (splitmix64 multiplier)


def merge_labels(states: np.ndarray, costs: np.ndarray, beliefs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Group equal nodes.

    Returns ``(inverse, first)``: node ``k`` belongs to group ``inverse[k]``, and group ``g``
    is represented by node ``first[g]`` (its lowest index).  Groups are numbered in order of
    their representative.
    """
    n = len(states)
    if n == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    groupings = [_group(cells) for cells in grid_cells(states[:, None], costs, beliefs)]
    labels = np.arange(n)
    changed = True
    while changed:  # propagate the smallest member index through every grid's cells
        changed = False
        for group, n_groups in groupings:
            smallest = np.full(n_groups, n)
            np.minimum.at(smallest, group, labels)
            updated = smallest[group]
            if not np.array_equal(updated, labels):
                labels, changed = updated, True
    is_first = np.zeros(n, dtype=bool)
    is_first[labels] = True  # labels are member indices: renumber without sorting
    return (np.cumsum(is_first) - 1)[labels], np.flatnonzero(is_first)


def grid_cells(exact: np.ndarray, costs: np.ndarray, beliefs: np.ndarray) -> list[np.ndarray]:
    """The cell of each node on each of the ``d + 1`` offset grids.

    ``exact`` holds the columns compared exactly (the state; the belief graph adds the step).
    Returns one int64 array per grid, shape ``(n, exact columns + d)``: the exact columns,
    then the cell of ``(e, b(1), ..., b(|M| - 1))`` on grid ``j``, offset by ``j delta / (d + 1)``.
    """
    coords = np.column_stack([costs, beliefs[:, :-1]]) / MERGE_RESOLUTION
    grids = coords.shape[1] + 1
    exact = np.asarray(exact, dtype=np.int64).reshape(len(coords), -1)
    return [np.column_stack([exact, np.floor(coords + j / grids).astype(np.int64)]) for j in range(grids)]


class MergeIndex:
    """Incremental form of the merge rule: the id of the earlier node each new node equals."""

    def __init__(self):
        self._cells: list[dict[bytes, int]] | None = None  # one dict per grid, made at the first add

    def ids(self, cells: list[np.ndarray], next_id: int) -> tuple[np.ndarray, list[int]]:
        """Ids of the nodes whose :func:`grid_cells` are ``cells``; a node that equals no earlier
        node gets the next free id from ``next_id``.  Returns the ids and the rows that are new."""
        if self._cells is None:
            self._cells = [{} for _ in cells]
        keys = [np.ascontiguousarray(c).view(np.dtype((np.void, c.shape[1] * 8))).ravel().tolist() for c in cells]
        ids, new = np.empty(len(cells[0]), dtype=np.int64), []
        for k in range(len(ids)):
            found = None
            for index, key in zip(self._cells, keys):
                found = index.get(key[k])
                if found is not None:
                    break
            if found is None:
                found = next_id + len(new)
                new.append(k)
            for index, key in zip(self._cells, keys):
                index.setdefault(key[k], found)
            ids[k] = found
        return ids, new


def _group(columns: np.ndarray) -> tuple[np.ndarray, int]:
    """Group equal rows of ``columns``: ``(group id per row, number of groups)``.

    Rows are hashed to one int64 for a fast 1-D sort; the groups are then checked row by row
    and recomputed exactly in the (astronomically unlikely) case of a hash collision.
    """
    with np.errstate(over="ignore"):
        digest = np.zeros(len(columns), dtype=np.int64)
        for col in columns.T:
            digest = (digest ^ col) * _MIX
            digest ^= digest >> 29
    order = np.argsort(digest)
    starts = np.ones(len(order), dtype=bool)
    starts[1:] = digest[order[1:]] != digest[order[:-1]]
    group = np.empty(len(order), dtype=np.int64)
    group[order] = np.cumsum(starts) - 1
    if not np.array_equal(columns, columns[order[starts]][group]):
        _, group = np.unique(columns, axis=0, return_inverse=True)
        return group.ravel(), int(group.max()) + 1
    return group, int(starts.sum())
