"""activeclass messages -> rerun entities, one subtree per target, sent in columns.

:class:`RerunLog` takes decoded messages (rclpy messages or a bag's rosbags objects: the
same fields) one by one with :meth:`RerunLog.add`, buffers what each entity shows at that
moment, and :meth:`RerunLog.send` ships the buffer with ``send_columns``: one call per
entity, so converting a whole bag is fast, and a live logger just sends more often.

Every row carries three timelines: ``time`` (the log time), ``episode`` and ``step`` (the
message's episode and step of the receding-horizon loop), so the time panel scrubs by wall
time, by episode or by step.

Entities (``t`` a target id; coordinates of :mod:`.scene`):

* ``map/grid``, ``map/cells`` -- the map image and cell borders (static, shared);
* ``targets/t/map/target``, ``targets/t/map/trail`` -- the target and its path in the current episode;
* ``targets/t/map/uav``, ``targets/t/map/uav_trail`` -- the sensor (a black cross) and its path;
  ``targets/t/map/animals``, ``targets/t/map/animal_trails``, ``targets/t/map/sight`` -- the
  detected animals (dots coloured by observed type, labelled by id; paths one colour per animal)
  and the lines of sight (wildlife);
* ``targets/t/belief/<value>`` -- belief mass of each value of the classified attribute
  (the goal ``b(value) >= lambda`` of Section 3);
* ``targets/t/belief/lambda_<l>`` -- one threshold line per distinct lambda, named with the values it covers;
* ``targets/t/belief/decisions/<OUTCOME>[_<value>]`` -- one row per decision: a marker at the
  decision's confidence, its series named by outcome and value;
* ``targets/t/bars`` -- the current belief as bars, ``targets/t/bars/labels`` their values and
  ``targets/t/bars/thresholds`` a mark at each value's lambda (targets side by side);
* ``targets/t/stage``, ``targets/t/treatment`` -- state and action names as state changes, for a
  problem without a map (the medical example);
* ``targets/t/log`` -- actions, decisions, ground truths and rejected reports as text.
"""

from __future__ import annotations

import math
from collections import defaultdict
from itertools import chain
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
import pyarrow as pa
import rerun as rr

from ..online.interface import ACTION_TYPE, BELIEF_TYPE, DECISION_TYPE, GROUND_TRUTH_TYPE, OBSERVATION_TYPE
from ..core.problem import ClassificationProblem
from .scene import UAV_COLOUR, UNKNOWN_COLOUR, grid_scene, value_colour

TIMELINE = "time"
EPISODE_TIMELINE = "episode"
STEP_TIMELINE = "step"
#: Colours of the targets on the map (none of them a colour of the map or of an animal type).
TARGET_COLOURS = ((30, 80, 200), (0, 150, 150), (150, 40, 150), (120, 80, 20), (0, 0, 0), (90, 90, 90))
#: An animal's dot: the type the sensor saw it as; its path: one colour per animal.
TYPE_COLOURS = {"kangaroo": (235, 130, 20), "other": (130, 60, 200)}
ANIMAL_TRAIL_COLOURS = ((0, 150, 150), (150, 100, 40), (200, 60, 120), (90, 140, 40))
GREY = (150, 150, 150)
MARK_COLOUR = (225, 225, 225)
#: Bar view geometry, in scene units: one slot per value (an empty one between targets), a
#: bar ``BAR_WIDTH`` wide in each, a belief of 1 ``BAR_SCALE`` high, its value written below.
BAR_SLOT = 3.0
BAR_WIDTH = 2.0
BAR_SCALE = 6.0
BAR_LABEL_Y = 0.8
#: Half the size of the UAV's cross, in cells.
UAV_CROSS = 0.45
#: Marker of each outcome's decisions on the belief plot (a wrong classification: :data:`WRONG_MARKER`).
OUTCOME_MARKERS = {"CLASSIFIED": "Circle", "UNSAFE": "Diamond", "COST_EXHAUSTED": "Square", "HORIZON_REACHED": "Down",
                   "ABORTED": "Asterisk", "MODEL_MISMATCH": "Plus"}
#: A classification that contradicts the ground truth: a red cross, whatever the value.
WRONG_MARKER, WRONG_COLOUR = "Cross", (255, 30, 30)
#: Stage colours of the medical timeline: safe states, then unsafe ones (each its own shade).
SAFE_STATE_COLOURS = ((70, 170, 80), (230, 180, 40), (60, 140, 200), (150, 110, 200))
UNSAFE_STATE_COLOURS = ((200, 30, 30), (150, 0, 90), (240, 90, 40))


def target_colour(index: int) -> tuple[int, int, int]:
    return TARGET_COLOURS[index % len(TARGET_COLOURS)]


def _xy(point: Any) -> tuple[float, float]:
    return float(point.x), float(point.y)


def target_root(target_id: str) -> str:
    """The entity subtree of one target."""
    return f"targets/{target_id}"


@dataclass
class EpisodeSpan:
    """First and last log time (ns) of one episode, over all targets."""

    start: int
    end: int


@dataclass
class RunLayout:
    """What the blueprint depends on, as far as the messages have shown it."""

    target_ids: list[str] = field(default_factory=list)
    episodes: dict[int, EpisodeSpan] = field(default_factory=dict)
    has_uav: bool = False
    #: ``(target, episode) -> `` how the episode ended and, against the ground truth, whether rightly.
    verdicts: dict[tuple[str, int], str] = field(default_factory=dict)


@dataclass
class _EpisodeFacts:
    """What the messages of one target's episode said that its decision is judged by."""

    truth: str | None = None         # the true value of the classified attribute
    last_state: str | None = None    # the state of the last observation
    last_step: int = -1
    decision: tuple | None = None    # (message, log time), until it can be judged


@dataclass(frozen=True)
class _BeliefLayout:
    """What every belief of one target with the same values and thresholds draws alike."""

    value_entities: list[str]
    threshold_entities: list[tuple[str, float]]  # one line per distinct lambda
    bars_entity: str
    labels_entity: str
    marks_entity: str
    x: list[float]
    label_positions: list[tuple[float, float]]
    colours: list[tuple[int, int, int]]
    marks: tuple  # a ``strips`` payload: a mark at each value's lambda


class RerunLog:
    """Buffers the rerun rows of the messages of one run; :meth:`send` writes them."""

    def __init__(self, problem: ClassificationProblem, recording: rr.RecordingStream, truths: bool = True):
        """``truths``: ground truths will come (a bag's), so a decision waits for its own to be judged;
        without (the classifier's live log: it never sees them) each is drawn at once, unjudged."""
        self.problem = problem
        self.truths = truths
        self.recording = recording
        self.scene = grid_scene(problem)
        self.value_index = {value: j for j, value in enumerate(problem.goal_values)}
        self.layout = RunLayout()
        self._rows: dict[tuple[str, str], list[tuple[int, int, int, Any]]] = defaultdict(list)
        self.buffered = 0
        self._targets: dict[str, int] = {}
        self._episodes: dict[str, int] = {}  # the episode of each target's trails
        self._current: dict[str, tuple[int, int]] = {}  # (episode, step) of each target's rows
        self._styled: set[str] = set()
        self._belief_layouts: dict[tuple, _BeliefLayout] = {}
        self._trails: dict[tuple[str, str], list[tuple[float, float]]] = {}
        self._facts: dict[tuple[str, int], _EpisodeFacts] = defaultdict(_EpisodeFacts)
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
        root = target_root(msg.target_id)
        self._at(msg.target_id, msg.episode, msg.step, time_ns)
        facts = self._facts[(msg.target_id, int(msg.episode))]
        if msg.step >= facts.last_step:
            facts.last_step, facts.last_state = int(msg.step), msg.state
        if self._episodes.get(msg.target_id) != msg.episode or msg.step == 0:
            self._episodes[msg.target_id] = msg.episode
            self._trails = {k: v for k, v in self._trails.items() if k[0] != msg.target_id}
            self._text(msg.target_id, time_ns, f"episode {msg.episode}: starts in {msg.state}", "INFO")
            for value in self.problem.goal_values:  # NaN: a gap, so episodes are not joined by a line
                self._row(f"{root}/belief/{value}", "scalar", time_ns - 1, msg.target_id, math.nan)
        if self.scene is None:
            self._row(f"{root}/stage", "state", time_ns, msg.target_id, msg.state)
            return
        colour = target_colour(target)
        if msg.row >= 0:
            trail = self._trail(msg.target_id, "target", _xy(msg.position))
            self._row(f"{root}/map/trail", "strips", time_ns, msg.target_id, _path([trail], [colour]))
            self._row(f"{root}/map/target", "points", time_ns, msg.target_id, ([trail[-1]], [colour], [msg.target_id]))
        sensor = _xy(msg.sensor_position)
        if sensor != (0.0, 0.0):
            self.layout.has_uav = True
            trail = self._trail(msg.target_id, "uav", sensor)
            self._row(f"{root}/map/uav_trail", "strips", time_ns, msg.target_id, _path([trail], [UAV_COLOUR], 0.04))
            self._row(f"{root}/map/uav", "strips", time_ns, msg.target_id, _cross(sensor))
        if len(msg.detections) or sensor != (0.0, 0.0):
            self._detections(msg, root, sensor, time_ns)

    def _detections(self, msg: Any, root: str, sensor: tuple[float, float], time_ns: int) -> None:
        positions, colours, labels, trails, trail_colours, sight = [], [], [], [], [], []
        for k, d in enumerate(msg.detections):
            position = _xy(d.position)
            positions.append(position)
            colours.append(TYPE_COLOURS.get(d.observed_type, UNKNOWN_COLOUR))
            labels.append(d.animal_id)
            trails.append(self._trail(msg.target_id, f"animal {d.animal_id}", position))
            trail_colours.append(ANIMAL_TRAIL_COLOURS[k % len(ANIMAL_TRAIL_COLOURS)])
            if d.line_of_sight:
                sight.append([sensor, position])
        target = msg.target_id
        self._row(f"{root}/map/animals", "points", time_ns, target, (positions, colours, labels))
        self._row(f"{root}/map/animal_trails", "strips", time_ns, target, _path(trails, trail_colours))
        self._row(f"{root}/map/sight", "strips", time_ns, target, _path(sight, [GREY] * len(sight), 0.03))

    def belief(self, msg: Any, time_ns: int) -> None:
        target = self._target(msg.target_id)
        self._at(msg.target_id, msg.episode, msg.step, time_ns)
        if msg.status == "rejected":
            self._text(msg.target_id, time_ns, f"episode {msg.episode} step {msg.step}: rejected: "
                                               f"{msg.status_detail}", "WARN")
        marginals, thresholds = [float(m) for m in msg.marginals], [float(t) for t in msg.thresholds]
        if len(marginals) == 0 or len(marginals) != len(msg.values) or len(thresholds) != len(marginals):
            return
        bars = self._bar_layout(msg.target_id, target, tuple(msg.values), tuple(thresholds))
        target_id = msg.target_id
        for entity, mass in zip(bars.value_entities, marginals):
            self._row(entity, "scalar", time_ns, target_id, mass)
        for entity, threshold in bars.threshold_entities:
            self._row(entity, "scalar", time_ns, target_id, threshold)
        self._row(bars.bars_entity, "boxes", time_ns, target_id, (bars.x, marginals, bars.colours))
        self._row(bars.labels_entity, "labels", time_ns, target_id, (
            bars.label_positions, bars.colours, [f"{v}\n{m:.2f}" for v, m in zip(msg.values, marginals)]))
        self._row(bars.marks_entity, "strips", time_ns, target_id, bars.marks)

    def _bar_layout(self, target_id: str, target: int, values: tuple[str, ...],
                    thresholds: tuple[float, ...]) -> "_BeliefLayout":
        """Entity names and geometry of a target's belief rows (the same for all its beliefs
        with these values and thresholds); logs each threshold line's name the first time."""
        key = (target_id, values, thresholds)
        layout = self._belief_layouts.get(key)
        if layout is not None:
            return layout
        root = target_root(target_id)
        by_threshold: dict[float, list[str]] = {}
        for value, threshold in zip(values, thresholds):
            by_threshold.setdefault(threshold, []).append(value)
        threshold_entities = []
        for threshold, covered in by_threshold.items():
            entity = f"{root}/belief/lambda_{threshold:g}"
            if entity not in self._styled:
                self._styled.add(entity)
                colour = value_colour(self.value_index.get(covered[0], 0)) if len(covered) == 1 else GREY
                self.recording.log(entity, rr.SeriesLines(colors=colour, widths=1.0, names=(
                    f"lambda = {threshold:g} ({', '.join(covered)})")), static=True)
            threshold_entities.append((entity, threshold))
        left = target * (len(values) + 1)
        x = [BAR_SLOT * (left + j) for j in range(len(values))]
        marks = [((xi - BAR_WIDTH / 2, -t * BAR_SCALE), (xi + BAR_WIDTH / 2, -t * BAR_SCALE))
                 for xi, t in zip(x, thresholds)]
        layout = self._belief_layouts[key] = _BeliefLayout(
            value_entities=[f"{root}/belief/{value}" for value in values], threshold_entities=threshold_entities,
            bars_entity=f"{root}/bars", labels_entity=f"{root}/bars/labels", marks_entity=f"{root}/bars/thresholds",
            x=x, label_positions=[(xi, BAR_LABEL_Y) for xi in x],
            colours=[value_colour(self.value_index.get(v, j)) for j, v in enumerate(values)],
            marks=(marks, [MARK_COLOUR] * len(marks), [0.06] * len(marks), [""] * len(marks)))
        return layout

    def action(self, msg: Any, time_ns: int) -> None:
        self._at(msg.target_id, msg.episode, msg.step, time_ns)
        searched = f", {msg.simulations} simulations" if msg.simulations else ""
        self._text(msg.target_id, time_ns, f"episode {msg.episode} step {msg.step}: {msg.action} "
                                           f"({msg.planner}: P(classified in time) {msg.value_estimate:.3f}{searched}, "
                                           f"{msg.planning_time * 1000:.1f} ms)", "DEBUG")
        if self.scene is None:
            self._row(f"{target_root(msg.target_id)}/treatment", "state", time_ns, msg.target_id, msg.action)

    def decision(self, msg: Any, time_ns: int) -> None:
        """A decision is drawn once it can be judged: when its ground truth has come, else at
        :meth:`finish` (a bag's topics may come one after the other); at once without ``truths``."""
        self._target(msg.target_id)
        self._at(msg.target_id, msg.episode, msg.steps, time_ns)
        facts = self._facts[(msg.target_id, int(msg.episode))]
        facts.decision = (msg, time_ns)
        if facts.truth is not None or not self.truths:
            self._judge(msg.target_id, int(msg.episode))

    def ground_truth(self, msg: Any, time_ns: int) -> None:
        self._target(msg.target_id)  # published as the episode starts: step 0, not in the episode's span
        self._current[msg.target_id] = (int(msg.episode), 0)
        truth = ", ".join(f"{k}={v}" for k, v in zip(msg.attribute_names, msg.attribute_values))
        self._text(msg.target_id, time_ns, f"episode {msg.episode}: ground truth {msg.model_name} ({truth})", "INFO")
        values = dict(zip(msg.attribute_names, msg.attribute_values))
        facts = self._facts[(msg.target_id, int(msg.episode))]
        facts.truth = values.get(self.problem.task.attribute, msg.model_name)
        if facts.decision is not None:
            self._judge(msg.target_id, int(msg.episode))

    def finish(self) -> None:
        """Draw the decisions still waiting for a ground truth (judged without one), then :meth:`send`."""
        for (target_id, episode), facts in self._facts.items():
            if facts.decision is not None:
                self._judge(target_id, episode)
        self.send()

    def verdict(self, msg: Any, facts: "_EpisodeFacts") -> tuple[str, str]:
        """``(right | wrong | "", words)``: how an episode ended and, for a classification with a
        ground truth, whether it is right; for an end without one, which state or bound ended it."""
        task = self.problem.task
        truth = "" if facts.truth is None else f", truth {facts.truth}"
        steps = f"after {msg.steps} steps"
        if msg.value:
            judged = "" if facts.truth is None else ("right" if msg.value == facts.truth else "wrong")
            said = {"right": ": right", "wrong": ": WRONG", "": ""}[judged]
            return judged, f"{msg.outcome_name} {msg.value} ({msg.confidence:.3f}) {steps}{said}{truth}"
        if msg.detail:
            why = msg.detail
        elif msg.outcome_name == "UNSAFE":
            why = (f"entered {facts.last_state}, outside B_safe" if facts.last_state in task.unsafe_states
                   else f"in {facts.last_state}, a belief bound of B_safe was crossed")
        elif msg.outcome_name == "HORIZON_REACHED":
            why = f"all H = {task.horizon} steps used, no value reached its lambda (largest belief {msg.confidence:.3f})"
        elif msg.outcome_name == "COST_EXHAUSTED":
            why = f"cost {msg.cost:g} of D = {task.cost_bound:g}: no affordable action left"
        else:
            why = "ended before the belief could end it"
        return "", f"{msg.outcome_name} {steps}: {why}{truth}"

    def _judge(self, target_id: str, episode: int) -> None:
        """Draw one decision: its marker (named by outcome, value and verdict) and its log line."""
        facts = self._facts[(target_id, episode)]
        msg, time_ns = facts.decision
        facts.decision = None
        judged, words = self.verdict(msg, facts)
        self.layout.verdicts[(target_id, episode)] = words
        at = (episode, int(msg.steps))
        level = "WARN" if judged == "wrong" or not msg.value else "INFO"
        self._text(target_id, time_ns, f"episode {episode}: {words}, cost {msg.cost:g}", level, at)
        name = "_".join(part for part in (msg.outcome_name, msg.value, judged) if part)
        entity = f"{target_root(target_id)}/belief/decisions/{name}"
        if entity not in self._styled:
            self._styled.add(entity)
            label = f"{msg.outcome_name} {msg.attribute}={msg.value}" if msg.value else msg.outcome_name
            if judged == "wrong":
                colour, marker, label = WRONG_COLOUR, WRONG_MARKER, f"{label}, WRONG"
            else:
                colour = value_colour(self.value_index[msg.value]) if msg.value in self.value_index else GREY
                marker, label = OUTCOME_MARKERS.get(msg.outcome_name, "Asterisk"), label + (", right" if judged else "")
            self.recording.log(entity, rr.SeriesPoints(colors=colour, markers=marker, marker_sizes=10.0 if judged ==
                                                       "wrong" else 8.0, names=f"decision: {label}"), static=True)
        self._row(entity, "scalar", time_ns, target_id, msg.confidence, at)

    # ------------------------------------------------------------------ output
    def send(self) -> None:
        """Write every buffered row (one ``send_columns`` per entity) and clear the buffer."""
        rows, self._rows, self.buffered = self._rows, defaultdict(list), 0
        for (entity, kind), entries in rows.items():
            indexes = [rr.TimeColumn(TIMELINE, timestamp=np.array([e[0] for e in entries], dtype="datetime64[ns]")),
                       rr.TimeColumn(EPISODE_TIMELINE, sequence=[e[1] for e in entries]),
                       rr.TimeColumn(STEP_TIMELINE, sequence=[e[2] for e in entries])]
            rr.send_columns(entity, indexes=indexes, columns=_COLUMNS[kind]([e[3] for e in entries]),
                            recording=self.recording)

    # ------------------------------------------------------------------ helpers
    def _at(self, target_id: str, episode: int, step: int, time_ns: int) -> None:
        """Note that ``target_id`` is at ``episode``/``step`` at ``time_ns`` (for rows and the blueprint)."""
        self._current[target_id] = (int(episode), int(step))
        span = self.layout.episodes.get(episode)
        if span is None:
            self.layout.episodes[episode] = EpisodeSpan(time_ns, time_ns)
        else:
            span.start, span.end = min(span.start, time_ns), max(span.end, time_ns)

    def _row(self, entity: str, kind: str, time_ns: int, target_id: str, payload: Any,
             at: tuple[int, int] | None = None) -> None:
        """Buffer one row at the target's current (or the given) ``(episode, step)``."""
        self._rows[(entity, kind)].append((time_ns, *(at or self._current[target_id]), payload))
        self.buffered += 1

    def _text(self, target_id: str, time_ns: int, text: str, level: str, at: tuple[int, int] | None = None) -> None:
        self._row(f"{target_root(target_id)}/log", "text", time_ns, target_id, (text, level), at)

    def _trail(self, target_id: str, what: str, point: tuple[float, float]) -> list[tuple[float, float]]:
        trail = self._trails.setdefault((target_id, what), [])
        trail.append(point)
        return list(trail)

    def _target(self, target_id: str) -> int:
        if target_id not in self._targets:
            self._targets[target_id] = index = len(self._targets)
            self.layout.target_ids.append(target_id)
            self._style_target(target_id, index)
        return self._targets[target_id]

    def _style_target(self, target_id: str, index: int) -> None:
        root, log = target_root(target_id), self.recording.log
        for j, value in enumerate(self.problem.goal_values):
            log(f"{root}/belief/{value}", rr.SeriesLines(colors=value_colour(j), widths=2.5,
                                                          names=f"b({value})" if index == 0 else f"{target_id}: b({value})"),
                static=True)
        if self.scene is None:
            self._style_states(root)

    def _style_states(self, root: str) -> None:
        """The medical stage timeline: each unsafe state its own shade of red, labelled "(unsafe)";
        the safe states other colours."""
        states = list(self.problem.model.states)
        unsafe = [s for s in states if s in self.problem.task.unsafe_states]
        safe = [s for s in states if s not in unsafe]
        colours = {s: SAFE_STATE_COLOURS[j % len(SAFE_STATE_COLOURS)] for j, s in enumerate(safe)}
        colours.update({s: UNSAFE_STATE_COLOURS[j % len(UNSAFE_STATE_COLOURS)] for j, s in enumerate(unsafe)})
        self.recording.log(f"{root}/stage", rr.StateConfiguration(
            values=states, labels=[f"{s} (unsafe)" if s in unsafe else s for s in states],
            colors=[colours[s] for s in states]), static=True)

    def _log_map(self) -> None:
        if self.scene is None:
            return
        self.recording.log("map/grid", rr.Image(self.scene.image()), static=True)
        if max(self.scene.shape) <= 40:
            self.recording.log("map/cells", rr.LineStrips2D(self.scene.grid_lines(), colors=(120, 120, 120),
                                                            radii=0.01), static=True)


def _scalars(payloads: list) -> rr.ComponentColumnList:
    return rr.Scalars.columns(scalars=np.asarray(payloads, dtype=float))


def _states(payloads: list) -> rr.ComponentColumnList:
    return rr.StateChange.columns(state=payloads)


def _points(payloads: list, radius: float = 0.3) -> rr.ComponentColumnList:
    positions = [p for pos, _, _ in payloads for p in pos]
    colours = [c for _, cols, _ in payloads for c in cols]
    labels = [label for _, _, ls in payloads for label in ls]
    return rr.Points2D.columns(positions=np.array(positions, dtype=float).reshape(-1, 2), colors=colours,
                               labels=labels, radii=[radius] * len(positions)).partition([len(p) for p, _, _ in payloads])


def _labels(payloads: list) -> rr.ComponentColumnList:
    """Text at a point too small to see (the values under the bars)."""
    return _points(payloads, 0.01)


def _path(points: list, colours: list, radius: float = 0.06) -> tuple:
    """A ``strips`` payload of unlabeled polylines (trails, lines of sight): sequences of ``(x, y)``."""
    return points, colours, [radius] * len(points), [""] * len(points)


def _cross(centre: tuple[float, float]) -> tuple:
    """A ``strips`` payload: the UAV as a black cross (a shape no target or animal has)."""
    x, y = centre
    return _path([[(x - UAV_CROSS, y - UAV_CROSS), (x + UAV_CROSS, y + UAV_CROSS)],
                  [(x - UAV_CROSS, y + UAV_CROSS), (x + UAV_CROSS, y - UAV_CROSS)]], [UAV_COLOUR] * 2, 0.08)


_STRIP_TYPE = rr.components.LineStrip2DBatch._ARROW_DATATYPE


def _strip_array(strips: list) -> pa.ListArray:
    """The polylines as one Arrow array of rerun's ``LineStrip2D`` type, built in bulk (rerun's own
    conversion handles one polyline at a time, which dominated converting a large bag)."""
    offsets = np.zeros(len(strips) + 1, dtype=np.int32)
    np.cumsum([len(strip) for strip in strips], out=offsets[1:])
    flat = np.fromiter(chain.from_iterable(chain.from_iterable(strips)), dtype=np.float32, count=2 * int(offsets[-1]))
    points = pa.FixedSizeListArray.from_arrays(pa.array(flat, pa.float32()), type=_STRIP_TYPE.value_type)
    return pa.ListArray.from_arrays(pa.array(offsets), points, type=_STRIP_TYPE)


def _strips(payloads: list) -> rr.ComponentColumnList:
    strips = [s for ss, _, _, _ in payloads for s in ss]
    labels = [label for _, _, _, ls in payloads for label in ls]
    return rr.LineStrips2D.columns(strips=_strip_array(strips),
                                   colors=np.array([c for _, cs, _, _ in payloads for c in cs],
                                                   dtype=np.uint8).reshape(-1, 3),
                                   radii=np.array([r for _, _, rs, _ in payloads for r in rs], dtype=np.float32),
                                   labels=labels if any(labels) else None).partition(
        [len(ss) for ss, _, _, _ in payloads])


def _boxes(payloads: list) -> rr.ComponentColumnList:
    """Solid bars: a box outline as thick as half the bar fills it (Boxes2D has no fill)."""
    x = np.array([xi for x, _, _ in payloads for xi in x], dtype=float)
    height = np.array([m for _, ms, _ in payloads for m in ms], dtype=float) * BAR_SCALE
    stroke = np.clip(height / 2, 0.02, BAR_WIDTH / 4)  # a low bar gets a thin outline, so it stays low
    half = np.column_stack([BAR_WIDTH / 2 - stroke, np.maximum(height / 2 - stroke, 0.0)])
    return rr.Boxes2D.columns(centers=np.column_stack([x, -np.maximum(height / 2, stroke)]), half_sizes=half,
                              radii=stroke, colors=[c for _, _, cs in payloads for c in cs]).partition(
        [len(x) for x, _, _ in payloads])


def _texts(payloads: list) -> rr.ComponentColumnList:
    return rr.TextLog.columns(text=[t for t, _ in payloads], level=[level for _, level in payloads])


_COLUMNS: dict[str, Callable[[list], rr.ComponentColumnList]] = {
    "scalar": _scalars, "state": _states, "points": _points, "labels": _labels, "strips": _strips, "boxes": _boxes,
    "text": _texts,
}
