"""The report format between simulator and classifier, and its validation (no ROS).

A :class:`TargetReport` is the content of one ``activeclass_msgs/TargetObservation`` as plain
values; :func:`report_from_msg` reads one from a message by field name, so it takes an rclpy
message (the classifier node) and a message a bag decoded with rosbags (``activeclass replay``)
alike, and imports neither.  :class:`ReportDecoder` checks a report against the model and
turns its names back into the indices of eq. (2): what the classifier runs.

Positions are ``(x, y, 0)`` with ``(x, y)`` the centre of a ``(row, col)`` cell
(:func:`~activeclass_ros.domains.grid.centre`).  A report gives the target's cell in
``row``/``col`` when it has exactly one (the intruder), else ``-1``; the wildlife animals are
in ``detections``, the UAV in ``sensor_position``.

What the decoder checks (the trust model, ``docs/ros.md``): the target id (1 to
:data:`MAX_TARGET_ID_LENGTH` printable characters), the scenario the report names (empty or the
model's name), the state, observation and action names, and that every geometric field is the
one the state implies, where given: ``row``/``col`` the state's cell, ``position`` its centre,
``sensor_position`` the centre of the sensor cell and the detections those of the state and
observation (``-1`` and the origin mean "not given").  A grid field on a model without a grid
is rejected.  The run id, episode, step, stamp and ``terminal`` (``terminated`` or ``truncated``,
one bit on the wire) are checked against the
target's session by :class:`~activeclass_ros.online.tracking.Tracker`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

from ..core.problem import ClassificationProblem
from ..domains.grid import Cell, Grid, centre

Point = tuple[float, float, float]
ORIGIN: Point = (0.0, 0.0, 0.0)
#: The longest target id accepted (characters): ids are echoed in every answer and keyed in memory.
MAX_TARGET_ID_LENGTH = 64
#: How far (grid units) a reported position may be from the centre of its cell (float round-off).
POSITION_TOLERANCE = 1e-6


@dataclass(frozen=True)
class DetectionReport:
    """One type detection of one animal by the sensor (``activeclass_msgs/TypeDetection``)."""

    animal_id: str
    observed_type: str
    distance: float
    line_of_sight: bool
    position: Point = ORIGIN


@dataclass(frozen=True)
class TargetReport:
    """What the simulator (a sensor) reports about one target after ``step`` actions."""

    target_id: str
    episode: int
    step: int
    state: str
    observation: str = ""  # the extra observation z; empty when the model has none
    last_action: str = ""  # the action applied to reach this step; empty at step 0
    row: int = -1
    col: int = -1
    position: Point = ORIGIN
    sensor_position: Point = ORIGIN
    detections: tuple[DetectionReport, ...] = ()
    terminated: bool = False  # the world ended the episode: the target entered an unsafe state
    truncated: bool = False  # the world ended the episode at its step limit
    scenario: str = ""
    run_id: str = ""  # the simulator run that sent it (a new one per simulator start)
    stamp: float = 0.0  # header stamp, seconds; 0: none


    @property
    def terminal(self) -> bool:
        """The world ended the episode (terminated or truncated): the one bit of the message."""
        return self.terminated or self.truncated


def point(cell: Cell) -> Point:
    x, y = centre(cell)
    return float(x), float(y), 0.0


def grid_of(problem: ClassificationProblem) -> Grid | None:
    """The grid of a grid domain (intruder, wildlife), ``None`` for other problems."""
    layout = getattr(problem, "layout", None)
    return None if layout is None else layout.grid


class InvalidReport(ValueError):
    """A report that does not decode against the model (the message says which field)."""


class Decoded(NamedTuple):
    """The indices of a report: state ``s'``, observation ``z`` (-1: none), applied action (-1 at step 0)."""

    state: int
    observation: int
    action: int


class ReportDecoder:
    """Validates a :class:`TargetReport` against the model; raises :class:`InvalidReport`."""

    def __init__(self, problem: ClassificationProblem):
        self.problem = problem
        self.actions = {a: i for i, a in enumerate(problem.action_names)}
        self.grid = grid_of(problem)

    def decode(self, report: TargetReport) -> Decoded:
        problem = self.problem
        self._check_names(report)
        self._check_numbers(report)
        try:
            state = problem.state_from_name(report.state)
        except ValueError as err:
            raise InvalidReport(f"state {report.state!r}: not a state of model {problem.name!r} ({err})") from None
        observation = -1
        if report.observation or report.step > 0:  # step 0 comes before any observation
            try:
                observation = problem.observation_from_name(report.observation)
            except ValueError as err:
                if not report.observation:
                    raise InvalidReport(f"observation: model {problem.name!r} emits one after every step; "
                                        "none given") from None
                raise InvalidReport(f"observation {report.observation!r}: not an observation of model "
                                    f"{problem.name!r} ({err})") from None
        self._check_cells(report, state, observation)
        if report.step == 0:
            return Decoded(state, observation, -1)
        action = self.actions.get(report.last_action)
        if action is None:
            raise InvalidReport(f"last_action {report.last_action!r}: not an action ({', '.join(problem.action_names)})")
        return Decoded(state, observation, action)

    def _check_names(self, report: TargetReport) -> None:
        """The target id is 1..MAX_TARGET_ID_LENGTH printable characters; the scenario is ours."""
        target_id = report.target_id
        if not target_id or len(target_id) > MAX_TARGET_ID_LENGTH or not target_id.isprintable():
            shown = target_id[:MAX_TARGET_ID_LENGTH] + ("..." if len(target_id) > MAX_TARGET_ID_LENGTH else "")
            raise InvalidReport(f"target_id {shown!r} ({len(target_id)} characters): need 1 to "
                                f"{MAX_TARGET_ID_LENGTH} printable characters")
        if report.scenario and report.scenario != self.problem.name:
            raise InvalidReport(f"scenario {report.scenario[:MAX_TARGET_ID_LENGTH]!r}: this classifier runs "
                                f"{self.problem.name!r}")

    def _check_numbers(self, report: TargetReport) -> None:
        """Positions finite and on the grid; a distance may be +inf (no line of sight), not NaN."""
        points = {"position": report.position, "sensor_position": report.sensor_position}
        for k, d in enumerate(report.detections):
            points[f"detections[{k}].position"] = d.position
            if math.isnan(d.distance):
                raise InvalidReport(f"detections[{k}].distance: NaN")
        for name, (x, y, z) in points.items():
            if not all(math.isfinite(v) for v in (x, y, z)):
                raise InvalidReport(f"{name}: ({x}, {y}, {z}) is not finite")
            if self.grid is not None and not (0 <= x <= self.grid.n_cols and 0 <= y <= self.grid.n_rows):
                raise InvalidReport(f"{name}: ({x}, {y}) is outside the {self.grid.n_rows}x{self.grid.n_cols} grid")

    def _check_cells(self, report: TargetReport, state: int, observation: int) -> None:
        """``row``/``col``, the positions and the detections, where given, must be those of the state
        (and observation); ``-1`` and the origin mean "not given"."""
        cell = (report.row, report.col)
        grid = self.grid
        given = {name: getattr(report, name) for name in ("position", "sensor_position")
                 if getattr(report, name) != ORIGIN}
        if grid is None:
            if cell != (-1, -1):
                raise InvalidReport(f"cell {cell}: model {self.problem.name!r} has no grid")
            if given:
                name, got = next(iter(given.items()))
                raise InvalidReport(f"{name}: {got}: model {self.problem.name!r} has no grid")
            return
        if cell != (-1, -1) and not grid.contains(cell):
            raise InvalidReport(f"cell {cell}: outside the {grid.n_rows}x{grid.n_cols} grid")
        cells = self.problem.target_cells(state)
        own = tuple(cells[0]) if len(cells) == 1 else None
        if cell != (-1, -1) and cell != own:
            raise InvalidReport(f"cell {cell}: not the cell of state {report.state!r} ({own or 'none'})")
        sensor = self.problem.sensor_cell(state)
        for name, got in given.items():
            where = own if name == "position" else sensor
            if where is None or max(abs(a - b) for a, b in zip(got, point(where))) > POSITION_TOLERANCE:
                raise InvalidReport(f"{name}: {got} is not where state {report.state!r} puts it "
                                    f"({'nowhere' if where is None else point(where)})")
        if report.detections:
            expected = self.problem.detections(state, observation) if self.grid is not None and observation >= 0 else ()
            got = [(d.animal_id, d.observed_type, d.line_of_sight, d.position[:2]) for d in report.detections]
            want = [(d.animal_id, d.observed_type, d.line_of_sight, centre(d.cell)) for d in expected]
            if got != want:
                raise InvalidReport(f"detections: {got} disagree with state {report.state!r} and observation "
                                    f"{report.observation!r}")


# ---------------------------------------------------------------------------- messages
def _xyz(p: Any) -> Point:
    return p.x, p.y, p.z


def report_from_msg(msg: Any) -> TargetReport:
    """The report a ``TargetObservation`` message carries."""
    return TargetReport(
        target_id=msg.target_id, episode=msg.episode, step=msg.step, state=msg.state,
        observation=msg.observation, last_action=msg.last_action, row=msg.row, col=msg.col,
        position=_xyz(msg.position), sensor_position=_xyz(msg.sensor_position),
        detections=tuple(DetectionReport(d.animal_id, d.observed_type, d.distance, d.line_of_sight, _xyz(d.position))
                         for d in msg.detections),
        # One bit on the wire; a receiver's own model ends every episode it considers over (unsafe,
        # classified, H) before reading it, so the bit only ever ends an episode at the world's step limit
        truncated=msg.terminal, scenario=msg.scenario, run_id=getattr(msg, "run_id", ""),  # older bags: none
        stamp=msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
