"""Where the grid lies in the world: the georeference of a grid map (REP 103/105, no ROS).

A grid of ``R`` rows and ``C`` columns lies in the ``map`` frame (x east, y north, metres) with
cells of ``resolution`` metres and its lower-left (south-west) corner at ``origin = (x0, y0)``.
Row 0 is the *northern* row, as in a Nav2 map image (and as the scenarios' ASCII maps are
written), so cell ``(row, col)`` covers::

    x in [x0 + col * res, x0 + (col + 1) * res),   y in [y0 + (R - 1 - row) * res, y0 + (R - row) * res)

Any position inside a cell is that cell (the half-open intervals give each point on a border
to one cell: the eastern and northern borders of the map are outside it).  The model's own
coordinates (``TargetObservation`` positions, the simulator's markers: ``x = col + 0.5``,
``y = row + 0.5``) are *grid units*, not metres; :meth:`Georeference.centre` gives the metric
centre of a cell.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..core.model import ModelError
from .grid import Cell

Point2 = tuple[float, float]


@dataclass(frozen=True)
class Georeference:
    """A grid of ``n_rows x n_cols`` cells of ``resolution`` metres, lower-left corner at ``origin``."""

    resolution: float
    origin: Point2
    n_rows: int
    n_cols: int

    def __post_init__(self):
        if not (math.isfinite(self.resolution) and self.resolution > 0):
            raise ModelError(f"map resolution {self.resolution!r}: must be a positive number of metres per cell")
        if len(self.origin) != 2 or not all(math.isfinite(v) for v in self.origin):
            raise ModelError(f"map origin {self.origin!r}: must be two finite numbers [x, y] (metres)")

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(x_min, y_min, x_max, y_max)`` of the map, metres (the maxima are outside it)."""
        x0, y0 = self.origin
        return x0, y0, x0 + self.n_cols * self.resolution, y0 + self.n_rows * self.resolution

    def cell_of(self, x: float, y: float) -> Cell | None:
        """The cell that contains ``(x, y)``; ``None`` outside the map."""
        x0, y0 = self.origin
        col = math.floor((x - x0) / self.resolution)
        from_south = math.floor((y - y0) / self.resolution)
        if not (0 <= col < self.n_cols and 0 <= from_south < self.n_rows):
            return None
        return self.n_rows - 1 - from_south, col

    def centre(self, cell: Cell) -> Point2:
        """The metric centre of ``cell``."""
        row, col = cell
        x0, y0 = self.origin
        return x0 + (col + 0.5) * self.resolution, y0 + (self.n_rows - row - 0.5) * self.resolution

    def describe(self) -> str:
        x0, y0, x1, y1 = self.bounds
        return (f"{self.n_rows}x{self.n_cols} cells of {self.resolution:g} m, x in [{x0:g}, {x1:g}), "
                f"y in [{y0:g}, {y1:g})")

    def polygon_cells(self, polygon: Sequence[Sequence[float]]) -> list[Cell]:
        """The cells whose centre lies inside ``polygon`` (``[[x, y], ...]``, metres, >= 3 corners), in
        reading order (row by row, north first)."""
        corners = np.asarray(polygon, dtype=float)
        if corners.ndim != 2 or corners.shape[1] != 2 or len(corners) < 3 or not np.isfinite(corners).all():
            raise ModelError(f"polygon {polygon!r}: needs at least three [x, y] corners (metres)")
        return [(r, c) for r in range(self.n_rows) for c in range(self.n_cols)
                if _inside(self.centre((r, c)), corners)]


#: The classifier's ``map_resolution`` and ``map_origin`` defaults: a grid in grid units at the origin.
DEFAULT_RESOLUTION, DEFAULT_ORIGIN = 1.0, (0.0, 0.0)


def grid_georeference(map_georeference: Georeference | None, n_rows: int, n_cols: int, resolution: float,
                      origin: Sequence[float]) -> Georeference:
    """Where a scenario's grid lies: the georeference of its ``map_file`` map, else the one that
    ``resolution`` and ``origin`` give its ``n_rows x n_cols`` grid.  With a map file, ``resolution``
    and ``origin`` must be the defaults or agree with the map's (two georeferences: one error)."""
    if len(origin) != 2:
        raise ModelError(f"map origin {list(origin)!r}: must be [x, y] (metres)")
    origin = (float(origin[0]), float(origin[1]))
    if map_georeference is None:
        return Georeference(float(resolution), origin, n_rows, n_cols)
    given = (float(resolution), origin)
    if given != (DEFAULT_RESOLUTION, DEFAULT_ORIGIN) and given != (map_georeference.resolution, map_georeference.origin):
        raise ModelError(f"map_resolution {resolution:g} and map_origin {list(origin)} disagree with the map_file's "
                         f"resolution {map_georeference.resolution:g} and origin {list(map_georeference.origin)}: "
                         "leave them unset with a map_file")
    return map_georeference


def _inside(point: Point2, corners: np.ndarray) -> bool:
    """Even-odd rule: does a ray east from ``point`` cross the polygon's edges an odd number of times?"""
    x, y = point
    inside = False
    for (xa, ya), (xb, yb) in zip(corners, np.roll(corners, -1, axis=0)):
        if (ya > y) != (yb > y) and x < xa + (y - ya) * (xb - xa) / (yb - ya):
            inside = not inside
    return inside
