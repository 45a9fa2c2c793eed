"""activeclass messages -> rerun entities on the ``time`` timeline, sent in columns.

:class:`RerunLog` takes decoded messages (rclpy messages or a bag's rosbags objects: the
same fields) one by one with :meth:`RerunLog.add`, buffers what each entity shows at that
time, and :meth:`RerunLog.send` ships the buffer with ``send_columns``: one call per entity,
so converting a whole bag is fast, and a live logger just sends more often.

Entities (``t`` a target id; coordinates of :mod:`.scene`):

* ``map/grid``, ``map/cells`` -- the map image and cell borders (static);
* ``map/t/target``, ``map/t/trail`` -- the target and its path in the current episode;
* ``map/t/uav``, ``map/t/uav_trail``, ``map/t/animals``, ``map/t/animal_trails``,
  ``map/t/sight`` -- the sensor, the detected animals (coloured by observed type) and the
  lines of sight (wildlife);
* ``belief/t/<value>``, ``belief/t/threshold_<value>`` -- belief mass of each value of the
  classified attribute, and its threshold lambda;
* ``bars/t`` -- the current belief as bars (one slot per value, targets side by side) with
  threshold marks (``bars/t/thresholds``);
* ``timeline/t/stage``, ``timeline/t/treatment`` -- state and action indices (1-based) of a
  problem without a map (the medical example);
* ``log`` -- actions, decisions, ground truths and rejected reports as text.
"""

from __future__ import annotations

import math
from collections import defaultdict
from typing import Any, Callable

import numpy as np
import rerun as rr

from ..online.interface import ACTION_TYPE, BELIEF_TYPE, DECISION_TYPE, GROUND_TRUTH_TYPE, OBSERVATION_TYPE
from ..core.problem import ClassificationProblem
from .scene import grid_scene

TIMELINE = "time"
PALETTE = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
           (227, 119, 194), (23, 190, 207))
TYPE_COLOURS = {"kangaroo": (235, 130, 20), "other": (70, 90, 210)}
UNKNOWN_COLOUR = (128, 128, 128)
GREY = (150, 150, 150)
BAR_WIDTH = 0.8
#: Scene units of a belief of 1 in the bar view (bars are ``BAR_WIDTH`` wide).
BAR_SCALE = 4.0


def _colour(index: int) -> tuple[int, int, int]:
    return PALETTE[index % len(PALETTE)]


def _xy(point: Any) -> tuple[float, float]:
    return float(point.x), float(point.y)


class RerunLog:
    """Buffers the rerun rows of the messages of one run; :meth:`send` writes them."""

    def __init__(self, problem: ClassificationProblem, recording: rr.RecordingStream):
        self.problem = problem
        self.recording = recording
        self.scene = grid_scene(problem)
        self.state_numbers = ({name: i + 1 for i, name in enumerate(problem.model.states)}
                              if self.scene is None and hasattr(problem, "model") else {})
        self.action_numbers = {name: i + 1 for i, name in enumerate(problem.action_names)}
        self._rows: dict[tuple[str, str], list[tuple[int, Any]]] = defaultdict(list)
        self._targets: dict[str, int] = {}
        self._episodes: dict[str, int] = {}
        self._trails: dict[tuple[str, str], list[tuple[float, float]]] = {}
        self.handlers: dict[str, Callable[[Any, int], None]] = {
            OBSERVATION_TYPE: self.observation, BELIEF_TYPE: self.belief, ACTION_TYPE: self.action,
            DECISION_TYPE: self.decision, GROUND_TRUTH_TYPE: self.ground_truth,
        }
        self._log_map()

    @property
    def target_ids(self) -> tuple[str, ...]:
        """The targets seen so far, in order of appearance."""
        return tuple(self._targets)

    # ------------------------------------------------------------------ input
    def add(self, type_name: str, message: Any, time_ns: int) -> None:
        """Buffer one message of ``type_name`` (``pkg/msg/Type``) received at ``time_ns``."""
        handler = self.handlers.get(type_name)
        if handler is not None:
            handler(message, time_ns)

    def observation(self, msg: Any, time_ns: int) -> None:
        target = self._target(msg.target_id)
        if self._episodes.get(msg.target_id) != msg.episode or msg.step == 0:
            self._episodes[msg.target_id] = msg.episode
            self._trails = {k: v for k, v in self._trails.items() if k[0] != msg.target_id}
            self._text(time_ns, f"{msg.target_id} episode {msg.episode}: starts in {msg.state}", "INFO")
            for value in self.problem.goal_values:  # NaN: a gap, so episodes are not joined by a line
                self._row(f"belief/{msg.target_id}/{value}", "scalar", time_ns - 1, math.nan)
        if self.scene is None:
            if msg.state in self.state_numbers:
                self._row(f"timeline/{msg.target_id}/stage", "scalar", time_ns, self.state_numbers[msg.state])
            return
        colour = _colour(target)
        if msg.row >= 0:
            trail = self._trail(msg.target_id, "target", _xy(msg.position))
            self._row(f"map/{msg.target_id}/trail", "strips", time_ns, _path([trail], [colour]))
            self._row(f"map/{msg.target_id}/target", "points", time_ns, ([trail[-1]], [colour], [msg.target_id]))
        sensor = _xy(msg.sensor_position)
        if sensor != (0.0, 0.0):
            trail = self._trail(msg.target_id, "uav", sensor)
            self._row(f"map/{msg.target_id}/uav_trail", "strips", time_ns, _path([trail], [colour]))
            self._row(f"map/{msg.target_id}/uav", "points", time_ns, ([sensor], [colour], ["UAV"]))
        if len(msg.detections) or sensor != (0.0, 0.0):
            self._detections(msg, sensor, time_ns)

    def _detections(self, msg: Any, sensor: tuple[float, float], time_ns: int) -> None:
        positions, colours, labels, trails, sight = [], [], [], [], []
        for d in msg.detections:
            position = _xy(d.position)
            colour = TYPE_COLOURS.get(d.observed_type, UNKNOWN_COLOUR)
            positions.append(position)
            colours.append(colour)
            labels.append(f"{d.animal_id}: {d.observed_type}")
            trails.append(self._trail(msg.target_id, f"animal {d.animal_id}", position))
            if d.line_of_sight:
                sight.append([sensor, position])
        self._row(f"map/{msg.target_id}/animals", "points", time_ns, (positions, colours, labels))
        self._row(f"map/{msg.target_id}/animal_trails", "strips", time_ns, _path(trails, colours))
        self._row(f"map/{msg.target_id}/sight", "strips", time_ns, _path(sight, [GREY] * len(sight), 0.03))

    def belief(self, msg: Any, time_ns: int) -> None:
        target = self._target(msg.target_id)
        if msg.status == "rejected":
            self._text(time_ns, f"{msg.target_id} episode {msg.episode} step {msg.step}: rejected: "
                                f"{msg.status_detail}", "WARN")
        marginals, thresholds = np.asarray(msg.marginals, float), np.asarray(msg.thresholds, float)
        if len(marginals) == 0 or len(marginals) != len(msg.values) or len(thresholds) != len(marginals):
            return
        for j, value in enumerate(msg.values):
            self._row(f"belief/{msg.target_id}/{value}", "scalar", time_ns, marginals[j])
            self._row(f"belief/{msg.target_id}/threshold_{value}", "scalar", time_ns, thresholds[j])
        left = target * (len(marginals) + 1)
        x = left + np.arange(len(marginals), dtype=float)
        self._row(f"bars/{msg.target_id}", "boxes", time_ns,
                  (x, marginals, [_colour(j) for j in range(len(x))], [f"{v}: {m:.2f}" for v, m in zip(msg.values, marginals)]))
        marks = [np.array([[xi - BAR_WIDTH / 2, -t * BAR_SCALE], [xi + BAR_WIDTH / 2, -t * BAR_SCALE]])
                 for xi, t in zip(x, thresholds)]
        self._row(f"bars/{msg.target_id}/thresholds", "strips", time_ns,
                  (marks, [(240, 240, 240)] * len(marks), [0.02] * len(marks), [""] * len(marks)))

    def action(self, msg: Any, time_ns: int) -> None:
        self._text(time_ns, f"{msg.target_id} episode {msg.episode} step {msg.step}: {msg.action} "
                            f"({msg.planner}, value {msg.value_estimate:.3f}, {msg.planning_time * 1000:.1f} ms)",
                   "DEBUG")
        if self.scene is None and msg.action in self.action_numbers:
            self._row(f"timeline/{msg.target_id}/treatment", "scalar", time_ns, self.action_numbers[msg.action])

    def decision(self, msg: Any, time_ns: int) -> None:
        what = f"{msg.attribute}={msg.value} ({msg.confidence:.3f})" if msg.value else "no classification"
        self._text(time_ns, f"{msg.target_id} episode {msg.episode}: {msg.outcome_name} {what} after "
                            f"{msg.steps} steps, cost {msg.cost:g}", "INFO" if msg.value else "WARN")

    def ground_truth(self, msg: Any, time_ns: int) -> None:
        truth = ", ".join(f"{k}={v}" for k, v in zip(msg.attribute_names, msg.attribute_values))
        self._text(time_ns, f"{msg.target_id} episode {msg.episode}: ground truth {msg.model_name} ({truth})", "INFO")

    # ------------------------------------------------------------------ output
    def send(self) -> None:
        """Write every buffered row (one ``send_columns`` per entity) and clear the buffer."""
        rows, self._rows = self._rows, defaultdict(list)
        for (entity, kind), entries in rows.items():
            times = np.array([t for t, _ in entries], dtype="datetime64[ns]")
            payloads = [p for _, p in entries]
            rr.send_columns(entity, indexes=[rr.TimeColumn(TIMELINE, timestamp=times)],
                            columns=_COLUMNS[kind](payloads), recording=self.recording)

    # ------------------------------------------------------------------ helpers
    def _row(self, entity: str, kind: str, time_ns: int, payload: Any) -> None:
        self._rows[(entity, kind)].append((time_ns, payload))

    def _text(self, time_ns: int, text: str, level: str) -> None:
        self._row("log", "text", time_ns, (text, level))

    def _trail(self, target_id: str, what: str, point: tuple[float, float]) -> list[tuple[float, float]]:
        trail = self._trails.setdefault((target_id, what), [])
        trail.append(point)
        return list(trail)

    def _target(self, target_id: str) -> int:
        if target_id not in self._targets:
            self._targets[target_id] = index = len(self._targets)
            self._style_target(target_id, index)
        return self._targets[target_id]

    def _style_target(self, target_id: str, index: int) -> None:
        log = self.recording.log
        for j, value in enumerate(self.problem.goal_values):
            log(f"belief/{target_id}/{value}", rr.SeriesLines(colors=_colour(j), widths=2.5,
                                                               names=f"{target_id}: {value}"), static=True)
            log(f"belief/{target_id}/threshold_{value}", rr.SeriesLines(colors=_colour(j), widths=1.0,
                                                                         names=f"{target_id}: lambda {value}"),
                static=True)
        if self.scene is None:
            log(f"timeline/{target_id}/stage", rr.SeriesLines(colors=_colour(2 * index), widths=2.5,
                                                               names=f"{target_id}: stage",
                                                               interpolation_mode="StepAfter"), static=True)
            log(f"timeline/{target_id}/treatment", rr.SeriesPoints(colors=_colour(2 * index + 1), marker_sizes=5,
                                                                   names=f"{target_id}: treatment"), static=True)

    def _log_map(self) -> None:
        if self.scene is None:
            return
        self.recording.log("map/grid", rr.Image(self.scene.image()), static=True)
        if max(self.scene.shape) <= 40:
            self.recording.log("map/cells", rr.LineStrips2D(self.scene.grid_lines(), colors=(120, 120, 120),
                                                            radii=0.01), static=True)


def _scalars(payloads: list) -> rr.ComponentColumnList:
    return rr.Scalars.columns(scalars=np.asarray(payloads, dtype=float))


def _points(payloads: list) -> rr.ComponentColumnList:
    positions = [p for pos, _, _ in payloads for p in pos]
    colours = [c for _, cols, _ in payloads for c in cols]
    labels = [label for _, _, ls in payloads for label in ls]
    return rr.Points2D.columns(positions=np.array(positions, dtype=float).reshape(-1, 2), colors=colours,
                               labels=labels, radii=[0.3] * len(positions)).partition([len(p) for p, _, _ in payloads])


def _path(points: list, colours: list, radius: float = 0.06) -> tuple:
    """A ``strips`` payload of unlabeled polylines (trails, lines of sight)."""
    return [np.array(p, dtype=float).reshape(-1, 2) for p in points], colours, [radius] * len(points), [""] * len(points)


def _strips(payloads: list) -> rr.ComponentColumnList:
    strips = [s for ss, _, _, _ in payloads for s in ss]
    labels = [label for _, _, _, ls in payloads for label in ls]
    return rr.LineStrips2D.columns(strips=strips, colors=[c for _, cs, _, _ in payloads for c in cs],
                                   radii=[r for _, _, rs, _ in payloads for r in rs],
                                   labels=labels if any(labels) else None).partition(
        [len(ss) for ss, _, _, _ in payloads])


def _boxes(payloads: list) -> rr.ComponentColumnList:
    """Solid bars: a box outline as thick as half the bar fills it (Boxes2D has no fill)."""
    x = np.concatenate([x for x, _, _, _ in payloads])
    height = np.concatenate([m for _, m, _, _ in payloads]) * BAR_SCALE
    stroke = BAR_WIDTH / 4
    half = np.column_stack([np.full_like(x, stroke), np.maximum(height / 2 - stroke, 0.0)])
    return rr.Boxes2D.columns(centers=np.column_stack([x, -np.maximum(height / 2, stroke)]), half_sizes=half,
                              radii=np.full(len(x), stroke), colors=[c for _, _, cs, _ in payloads for c in cs],
                              labels=[label for _, _, _, ls in payloads for label in ls]).partition(
        [len(x) for x, _, _, _ in payloads])


def _texts(payloads: list) -> rr.ComponentColumnList:
    return rr.TextLog.columns(text=[t for t, _ in payloads], level=[level for _, level in payloads])


_COLUMNS: dict[str, Callable[[list], rr.ComponentColumnList]] = {
    "scalar": _scalars, "points": _points, "strips": _strips, "boxes": _boxes, "text": _texts,
}
