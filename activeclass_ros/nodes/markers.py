"""RViz/Foxglove markers of the scene (``visualization_msgs/MarkerArray``, frame ``map``).

The simulator publishes two arrays (``docs/ros.md``, "Markers"):

* ``activeclass/markers/map``, latched (transient local, depth 1), once: the grid's cell borders
  (grids up to :data:`MAX_GRID_LINES` cells a side), the obstacles (red blocks), the sensitive
  zone (green) and the hiding cell (yellow), as :func:`~activeclass_ros.viz.scene.grid_scene`
  draws them for rerun;
* ``activeclass/markers/scene``, with every report: per target a sphere at its cell coloured by
  the classifier's current belief (the values' colours weighted by their belief mass, grey until
  a belief is known), a label (id, the leading value and its mass), and the UAV (a black cube)
  where the report has a sensor position; the animals the UAV detects as small spheres.

Coordinates are those of the messages: the cell ``(row, col)`` has its centre at
``(col + 0.5, row + 0.5)``, so rows grow along ``y``.  A problem without a grid (medical) has no
map and no scene markers.
"""

from __future__ import annotations

from typing import Sequence

from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from ..online.reports import TargetReport
from ..viz.scene import (HIDING_COLOUR, OBSTACLE_COLOUR, SENSITIVE_COLOUR, UAV_COLOUR, UNKNOWN_COLOUR, GridScene,
                         value_colour)
from .messages import FRAME_ID

#: Cell borders are drawn for grids up to this many cells a side (larger ones: too dense to see).
MAX_GRID_LINES = 40
GRID_COLOUR = (120, 120, 120)
DETECTION_COLOUR = (235, 130, 20)


def colour(rgb: Sequence[float], alpha: float = 1.0) -> ColorRGBA:
    return ColorRGBA(r=rgb[0] / 255, g=rgb[1] / 255, b=rgb[2] / 255, a=alpha)


def belief_colour(marginals: Sequence[float] | None) -> ColorRGBA:
    """The values' colours weighted by their belief mass; grey when the belief is unknown."""
    if not marginals:
        return colour(UNKNOWN_COLOUR)
    total = sum(marginals) or 1.0
    mixed = [sum(m * value_colour(j)[k] for j, m in enumerate(marginals)) / total for k in range(3)]
    return colour(mixed)


def _marker(ns: str, marker_id: int, kind: int, stamp, rgba: ColorRGBA, size: tuple[float, float, float],
            frame: str = FRAME_ID) -> Marker:
    marker = Marker(ns=ns, id=marker_id, type=kind, action=Marker.ADD, color=rgba)
    marker.header.frame_id, marker.header.stamp = frame, stamp
    marker.pose.orientation.w = 1.0
    marker.scale.x, marker.scale.y, marker.scale.z = size
    return marker


def _cells(ns: str, cells, rgba: ColorRGBA, height: float, stamp) -> Marker:
    marker = _marker(ns, 0, Marker.CUBE_LIST, stamp, rgba, (1.0, 1.0, height))
    marker.points = [Point(x=col + 0.5, y=row + 0.5, z=height / 2) for row, col in cells]
    return marker


def map_markers(scene: GridScene, stamp) -> MarkerArray:
    """The latched map: borders, obstacles, sensitive zone, hiding cell."""
    rows, cols = scene.shape
    markers = [_cells("obstacles", [tuple(c) for c in zip(*scene.blocked.nonzero())], colour(OBSTACLE_COLOUR), 0.5,
                      stamp),
               _cells("sensitive", scene.sensitive, colour(SENSITIVE_COLOUR, 0.6), 0.02, stamp),
               _cells("hiding", scene.hiding, colour(HIDING_COLOUR, 0.8), 0.04, stamp)]
    if max(rows, cols) <= MAX_GRID_LINES:
        grid = _marker("grid", 0, Marker.LINE_LIST, stamp, colour(GRID_COLOUR), (0.02, 0.0, 0.0))
        for c in range(cols + 1):
            grid.points += [Point(x=float(c), y=0.0), Point(x=float(c), y=float(rows))]
        for r in range(rows + 1):
            grid.points += [Point(x=0.0, y=float(r)), Point(x=float(cols), y=float(r))]
        markers.append(grid)
    return MarkerArray(markers=markers)


def scene_markers(report: TargetReport, index: int, marginals: Sequence[float] | None, values: Sequence[str],
                  stamp) -> MarkerArray:
    """One target's markers after ``report`` (``index``: the target's marker id); ``marginals`` the
    classifier's current belief over ``values`` (``None``: none heard yet)."""
    markers = []
    if report.row >= 0:
        x, y = report.position[0], report.position[1]
        target = _marker("targets", index, Marker.SPHERE, stamp, belief_colour(marginals), (0.7, 0.7, 0.7))
        target.pose.position = Point(x=x, y=y, z=0.5)
        label = _marker("labels", index, Marker.TEXT_VIEW_FACING, stamp, colour((0, 0, 0)), (0.0, 0.0, 0.4))
        label.pose.position = Point(x=x, y=y, z=1.2)
        best = max(range(len(marginals)), key=lambda j: marginals[j]) if marginals else None
        label.text = report.target_id + ("" if best is None else f" {values[best]} {marginals[best]:.2f}")
        markers += [target, label]
    sx, sy = report.sensor_position[0], report.sensor_position[1]
    if (sx, sy) != (0.0, 0.0):
        uav = _marker("uav", index, Marker.CUBE, stamp, colour(UAV_COLOUR), (0.6, 0.6, 0.2))
        uav.pose.position = Point(x=sx, y=sy, z=1.5)
        animals = _marker("detections", index, Marker.SPHERE_LIST, stamp, belief_colour(marginals)
                          if marginals else colour(DETECTION_COLOUR), (0.4, 0.4, 0.4))
        animals.points = [Point(x=d.position[0], y=d.position[1], z=0.3) for d in report.detections]
        markers += [uav, animals]
    return MarkerArray(markers=markers)


#: Namespaces of the classifier's own markers (``activeclass/markers/targets``).
TARGET_NAMESPACES = ("classified_targets", "classified_labels")


def target_markers(target_id: str, marker_id: int, where: tuple[float, float], marginals: Sequence[float],
                   values: Sequence[str], size: float, frame: str, stamp) -> MarkerArray:
    """The classifier's marker of one target in ``frame`` (metres): a sphere of ``size`` at ``where``
    coloured by the belief (``marginals`` over ``values``) and a label with the id, the leading value
    and its mass."""
    x, y = where
    sphere = _marker(TARGET_NAMESPACES[0], marker_id, Marker.SPHERE, stamp, belief_colour(marginals),
                     (0.7 * size, 0.7 * size, 0.7 * size), frame)
    sphere.pose.position = Point(x=float(x), y=float(y), z=0.5 * size)
    label = _marker(TARGET_NAMESPACES[1], marker_id, Marker.TEXT_VIEW_FACING, stamp, colour((0, 0, 0)),
                    (0.0, 0.0, 0.4 * size), frame)
    label.pose.position = Point(x=float(x), y=float(y), z=1.2 * size)
    best = max(range(len(marginals)), key=lambda j: marginals[j]) if marginals else None
    label.text = target_id + ("" if best is None else f" {values[best]} {marginals[best]:.2f}")
    return MarkerArray(markers=[sphere, label])


def deleted_target_markers(marker_id: int, frame: str, stamp) -> MarkerArray:
    """DELETE of one target's markers (its session ended)."""
    out = []
    for ns in TARGET_NAMESPACES:
        marker = Marker(ns=ns, id=marker_id, action=Marker.DELETE)
        marker.header.frame_id, marker.header.stamp = frame, stamp
        out.append(marker)
    return MarkerArray(markers=out)
