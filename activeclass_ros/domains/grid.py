"""Grid-world utilities shared by the surveillance domains (paper Sections 5.2 and 5.3).

Cells are ``(row, col)`` with row 0 at the top (as the ASCII maps are written); a cell's
flat index is ``row * n_cols + col`` and its centre is ``(x, y) = (col + 0.5, row + 0.5)``.
Moves are the four cardinal directions :data:`MOVES` (north = row - 1); a move into the
border or an obstacle leaves the mover where it is.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..core.model import ModelError

#: Move names and their ``(d_row, d_col)``, in action order.
MOVES: tuple[tuple[str, tuple[int, int]], ...] = (
    ("north", (-1, 0)), ("east", (0, 1)), ("south", (1, 0)), ("west", (0, -1)),
)
MOVE_DELTAS = np.array([delta for _, delta in MOVES], dtype=np.int64)

Cell = tuple[int, int]


@dataclass(frozen=True)
class Grid:
    """A rectangular grid with blocked (obstacle) cells."""

    blocked: np.ndarray  # (n_rows, n_cols) bool

    @property
    def n_rows(self) -> int:
        return self.blocked.shape[0]

    @property
    def n_cols(self) -> int:
        return self.blocked.shape[1]

    @property
    def n_cells(self) -> int:
        return self.blocked.size

    def index(self, cell: Cell) -> int:
        return cell[0] * self.n_cols + cell[1]

    def cell(self, index: int) -> Cell:
        return divmod(int(index), self.n_cols)

    def contains(self, cell: Cell) -> bool:
        return 0 <= cell[0] < self.n_rows and 0 <= cell[1] < self.n_cols

    def is_free(self, cell: Cell) -> bool:
        return self.contains(cell) and not self.blocked[cell]

    @cached_property
    def free_cells(self) -> np.ndarray:
        """Flat indices of the free cells, ascending."""
        return np.flatnonzero(~self.blocked.ravel())

    @cached_property
    def move_table(self) -> np.ndarray:
        """``(n_cells, 4)`` flat index reached by each move of :data:`MOVES` (blocked: stay)."""
        rows, cols = np.divmod(np.arange(self.n_cells), self.n_cols)
        to_r = rows[:, None] + MOVE_DELTAS[:, 0]
        to_c = cols[:, None] + MOVE_DELTAS[:, 1]
        inside = (to_r >= 0) & (to_r < self.n_rows) & (to_c >= 0) & (to_c < self.n_cols)
        target = np.where(inside, to_r * self.n_cols + to_c, 0)
        ok = inside & ~self.blocked.ravel()[target]
        return np.where(ok, target, np.arange(self.n_cells)[:, None])

    def distances_to(self, targets: np.ndarray) -> np.ndarray:
        """Breadth-first shortest-path length (moves over free cells) to the nearest target.

        ``targets`` are flat indices; unreachable and blocked cells get ``-1``.
        """
        dist = np.full(self.n_cells, -1, dtype=np.int64)
        queue = deque(int(t) for t in targets)
        dist[list(queue)] = 0
        table = self.move_table
        while queue:
            here = queue.popleft()
            for there in table[here]:
                if dist[there] < 0:
                    dist[there] = dist[here] + 1
                    queue.append(int(there))
        dist[self.blocked.ravel()] = -1
        return dist

    def components(self) -> np.ndarray:
        """Label of the 4-connected free component of each cell (-1 on obstacles)."""
        label = np.full(self.n_cells, -1, dtype=np.int64)
        for start in self.free_cells:
            if label[start] < 0:
                label[self.distances_to(np.array([start])) >= 0] = label.max() + 1
        return label


def centre(cell: Cell) -> tuple[float, float]:
    """``(x, y)`` of a cell's centre."""
    return cell[1] + 0.5, cell[0] + 0.5


def line_cells(start: Cell, end: Cell) -> list[Cell]:
    """Cells of the Bresenham line from ``start`` to ``end``, both included, in order.

    The line of sight between two cells is clear when no cell strictly between them is an
    obstacle (see :func:`line_of_sight`); adjacent cells always see each other.
    """
    (r0, c0), (r1, c1) = start, end
    dr, dc = abs(r1 - r0), abs(c1 - c0)
    sr, sc = (1 if r1 > r0 else -1), (1 if c1 > c0 else -1)
    err = dc - dr
    cells = [(r0, c0)]
    r, c = r0, c0
    while (r, c) != (r1, c1):
        twice = 2 * err
        if twice > -dr:
            err -= dr
            c += sc
        if twice < dc:
            err += dc
            r += sr
        cells.append((r, c))
    return cells


def line_of_sight(grid: Grid, start: Cell, end: Cell) -> bool:
    """True when no obstacle lies on the Bresenham line strictly between the two cells."""
    return not any(grid.blocked[cell] for cell in line_cells(start, end)[1:-1])


# ------------------------------------------------------------------------------ ASCII maps
#: Characters of an ASCII map (``docs/scenarios.md``).
FREE, OBSTACLE = ".", "#"


def parse_ascii_map(rows: list[str], markers: str, where: str = "map") -> tuple[Grid, dict[str, list[Cell]]]:
    """Parse ASCII rows: ``'.'`` free, ``'#'`` obstacle, each of ``markers`` a free cell so marked.

    Returns the grid and, per marker character, its cells in reading order.
    """
    if not isinstance(rows, list) or not rows or not all(isinstance(r, str) for r in rows):
        raise ModelError(f"{where}: must be a non-empty list of strings, one per row")
    width = len(rows[0])
    allowed = FREE + OBSTACLE + markers
    found: dict[str, list[Cell]] = {m: [] for m in markers}
    for r, row in enumerate(rows):
        if len(row) != width:
            raise ModelError(f"{where}[{r}]: has {len(row)} columns, row 0 has {width}")
        for c, ch in enumerate(row):
            if ch not in allowed:
                raise ModelError(f"{where}[{r}][{c}]: unknown character {ch!r} (allowed: {' '.join(allowed)})")
            if ch in found:
                found[ch].append((r, c))
    blocked = np.array([[ch == OBSTACLE for ch in row] for row in rows], dtype=bool)
    return Grid(blocked), found


def random_obstacles(size: int, density: float, rng: np.random.Generator) -> Grid:
    """A ``size x size`` grid whose cells are obstacles independently with probability ``density``."""
    return Grid(rng.random((size, size)) < density)
