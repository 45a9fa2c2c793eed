"""The static picture of a problem: its grid map (obstacles, sensitive zone, hiding cell).

Map coordinates are those of the messages: a cell ``(row, col)`` spans ``[col, col + 1] x
[row, row + 1]`` and its centre is ``(col + 0.5, row + 0.5)``, row 0 at the top, so the map
image has one pixel per cell.  Colours follow the paper's Fig. 6: obstacles red, the
sensitive zone ``S_green`` green, the hiding cell yellow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.problem import ClassificationProblem

Cell = tuple[int, int]

FREE_COLOUR = (236, 236, 236)
OBSTACLE_COLOUR = (200, 55, 55)
SENSITIVE_COLOUR = (70, 170, 80)
HIDING_COLOUR = (240, 200, 40)
#: Colours of the values of the classified attribute (belief curves, bars, decision markers; the
#: RViz markers of the targets), of a target whose belief is unknown, and of the UAV.
VALUE_COLOURS = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
                 (227, 119, 194), (23, 190, 207))
UNKNOWN_COLOUR = (128, 128, 128)
UAV_COLOUR = (20, 20, 20)


def value_colour(index: int) -> tuple[int, int, int]:
    return VALUE_COLOURS[index % len(VALUE_COLOURS)]


@dataclass(frozen=True)
class GridScene:
    """What the map view draws: blocked cells and the marked zones."""

    blocked: np.ndarray  # (rows, cols) bool
    sensitive: tuple[Cell, ...] = ()
    hiding: tuple[Cell, ...] = ()

    @property
    def shape(self) -> tuple[int, int]:
        return self.blocked.shape

    def image(self) -> np.ndarray:
        """``(rows, cols, 3)`` RGB, one pixel per cell."""
        img = np.empty((*self.shape, 3), dtype=np.uint8)
        img[:] = FREE_COLOUR
        img[self.blocked] = OBSTACLE_COLOUR
        for cells, colour in ((self.sensitive, SENSITIVE_COLOUR), (self.hiding, HIDING_COLOUR)):
            for cell in cells:
                img[cell] = colour
        return img

    def grid_lines(self) -> list[np.ndarray]:
        """Cell borders as 2-point strips."""
        rows, cols = self.shape
        vertical = [np.array([[c, 0.0], [c, rows]]) for c in range(cols + 1)]
        horizontal = [np.array([[0.0, r], [cols, r]]) for r in range(rows + 1)]
        return vertical + horizontal


def grid_scene(problem: ClassificationProblem) -> GridScene | None:
    """The map of a grid problem (one with a ``layout.grid``), else ``None`` (medical)."""
    layout = getattr(problem, "layout", None)
    grid = getattr(layout, "grid", None)
    if grid is None:
        return None
    hiding = getattr(layout, "hiding", None)
    return GridScene(np.asarray(grid.blocked, dtype=bool), tuple(getattr(layout, "green", ())),
                     () if hiding is None else (tuple(hiding),))
