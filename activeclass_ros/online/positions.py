"""Position mode: an outside tracker's metric positions as the classifier's steps (no ROS).

In position mode (the classifier's ``input:=position``, ``docs/field.md``) the sensor sends no
step reports: it sends where each target is (``activeclass_msgs/TargetPosition``, or a
``geometry_msgs/PointStamped`` for one target), at its own pace.  :class:`PositionFeed` turns
each position into the :class:`~activeclass_ros.online.reports.TargetReport` the
:class:`~activeclass_ros.online.tracking.Tracker` takes:

* it is **checked**: the frame must be the classifier's ``map_frame`` (there is no tf2 here:
  a tracker in another frame transforms first), the numbers finite, the position inside the map
  (:class:`~activeclass_ros.domains.georef.Georeference`) and in a cell that is a state (not an
  obstacle, unknown space or a pocket the target cannot reach).  A position that fails is
  rejected with the reason and changes nothing;
* the cell that contains it is the target's state (any position inside a cell is that cell); the
  step report names it as the simulator's do (``row``/``col``, the centre in grid units);
* **each accepted position is one model step** (no resampling by time: a tracker that sends
  faster than the target moves a cell reports "stays" that the models must explain);
* **sessions**: a target id's first position (or its first after ``session_timeout`` seconds
  without one) starts a new episode at step 0; each later position is the next step; after the
  episode's decision the id stays decided -- its positions are counted and ignored (the
  tracker answers them ``terminal``) -- until ``session_timeout`` without positions ends the
  session, so the next position starts a new episode.  Episode numbers count the sessions of
  this feed over all targets (0, 1, 2, ...);
* the **action in force** is the ``last_action`` of the step: the last action the classifier
  published for the target before this position arrived (the tracker's plan of the current
  step if it was published, else the one before), and the first action of the model
  (``observe`` for the intruder) before any was published;
* the run id is the feed's (drawn once per classifier start, as a simulator's), so the
  tracker's protocol (stale and repeated steps, stamps) applies unchanged: a position whose
  stamp is older than the target's last accepted one is rejected.

A position impossible under every model (a jump, a move through a wall) is taken by the
tracker's mismatch policy (``mismatch_limit``, :class:`~activeclass_ros.online.tracking.Tracker`):
the state re-synchronises to the observed cell with the belief kept, and repeated mismatch
ends the episode ``MODEL_MISMATCH``.  Only grid scenarios whose state is one target cell (the
intruder) take positions; the wildlife state (the UAV and two animals with their headings,
plus the type detections) is not a position (``docs/field.md`` says what is out of scope).
"""

from __future__ import annotations

import math
import secrets
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Callable

from ..core.problem import ClassificationProblem
from ..domains.georef import Georeference
from .reports import TargetReport, point
from .tracking import ENDED_MEMORY, Tracker

#: Marker of the position mode's run ids (``position-`` and 12 hex digits).
RUN_PREFIX = "position-"
#: The classifier's default ``mismatch_limit``.
DEFAULT_MISMATCH_LIMIT = 3


@dataclass(frozen=True)
class PositionReport:
    """One position of one target from an outside tracker (``TargetPosition``)."""

    target_id: str
    x: float
    y: float
    z: float = 0.0
    frame_id: str = ""
    stamp: float = 0.0  # measurement time, seconds
    covariance: tuple[float, ...] = ()  # row-major 3x3, m^2; empty or zeros: not known


def position_from_msg(msg: Any) -> PositionReport:
    """The position a ``TargetPosition`` message carries (rclpy's or a bag's decoded message)."""
    p, stamp = msg.position, msg.header.stamp
    return PositionReport(msg.target_id, p.x, p.y, p.z, msg.header.frame_id, stamp.sec + stamp.nanosec * 1e-9,
                          tuple(float(v) for v in msg.covariance))


def position_from_point(msg: Any, target_id: str) -> PositionReport:
    """The position of a ``geometry_msgs/PointStamped`` as the one target ``target_id``."""
    p, stamp = msg.point, msg.header.stamp
    return PositionReport(target_id, p.x, p.y, p.z, msg.header.frame_id, stamp.sec + stamp.nanosec * 1e-9)


def supports_positions(problem: ClassificationProblem) -> bool:
    """Whether each state of ``problem`` is one target cell (what a position names): the intruder."""
    layout = getattr(problem, "layout", None)
    return layout is not None and hasattr(layout, "state_cells")


@dataclass(frozen=True)
class PositionInput:
    """The classifier's position mode: where its grid lies, the frame positions must be in, and
    the repeated mismatch that ends an episode (``mismatch_limit``, at least 1)."""

    georeference: Georeference
    map_frame: str = "map"
    mismatch_limit: int = DEFAULT_MISMATCH_LIMIT


@dataclass
class _Session:
    episode: int
    step: int
    heard: float  # feed clock at the last accepted position
    action: str  # the action in force


class PositionRejected(ValueError):
    """A position that is not a step (the message says why, in one line)."""


class PositionFeed:
    """Positions -> the tracker's step reports for one classifier (see the module docstring).

    ``georeference`` places the problem's grid in ``map_frame``; ``session_timeout`` (seconds of
    ``clock``; ``None``: never) is the silence that ends a session.
    """

    def __init__(self, problem: ClassificationProblem, georeference: Georeference, map_frame: str,
                 session_timeout: float | None, clock: Callable[[], float], run_id: str = ""):
        if not supports_positions(problem):
            raise ValueError(f"scenario {problem.name!r} does not take positions: its state is not one target "
                             "cell (position mode takes the intruder world; docs/field.md)")
        grid = problem.layout.grid
        if (georeference.n_rows, georeference.n_cols) != (grid.n_rows, grid.n_cols):
            raise ValueError(f"the georeference is {georeference.n_rows}x{georeference.n_cols} cells, the map "
                             f"{grid.n_rows}x{grid.n_cols}")
        self.problem, self.georeference, self.map_frame = problem, georeference, map_frame
        self.session_timeout, self.clock = session_timeout, clock
        self.run_id = run_id or RUN_PREFIX + secrets.token_hex(6)
        self.states = {cell: i for i, cell in enumerate(problem.layout.state_cells)}
        self.sessions: OrderedDict[str, _Session] = OrderedDict()  # least recently heard first
        self.episodes = 0  # sessions started

    def retune(self, problem: ClassificationProblem) -> None:
        """The same map with another task (new thresholds): the states are those of ``problem``."""
        self.problem = problem

    def report(self, position: PositionReport, tracker: Tracker) -> TargetReport:
        """The step report of ``position`` (not yet taken: call :meth:`taken` once the tracker accepted
        it); raises :class:`PositionRejected`."""
        cell = self.cell_of(position)
        now = self.clock()
        session = self.sessions.get(position.target_id)
        if session is None or self._silent(session, now):
            episode, step, action = self.episodes, 0, ""
        else:
            episode, step, action = session.episode, session.step + 1, self._in_force(session, tracker, position)
        return TargetReport(target_id=position.target_id, episode=episode, step=step,
                            state=self.problem.state_name(self.states[cell]), last_action=action,
                            row=cell[0], col=cell[1], position=point(cell), run_id=self.run_id, stamp=position.stamp)

    def taken(self, report: TargetReport) -> None:
        """``report`` (of :meth:`report`) was taken by the tracker (accepted, or ignored as decided)."""
        if report.step == 0:
            self.episodes = max(self.episodes, report.episode + 1)
        self.sessions[report.target_id] = _Session(report.episode, report.step, self.clock(),
                                                   report.last_action or self.problem.action_names[0])
        self.sessions.move_to_end(report.target_id)
        while len(self.sessions) > ENDED_MEMORY and self._silent(next(iter(self.sessions.values())), self.clock()):
            self.sessions.popitem(last=False)

    def cell_of(self, position: PositionReport) -> tuple[int, int]:
        """The state cell of ``position``; raises :class:`PositionRejected` (frame, numbers, map, obstacle)."""
        where = f"target {position.target_id[:64]!r}: position ({position.x:g}, {position.y:g})"
        if position.frame_id != self.map_frame:
            raise PositionRejected(f"{where} is in frame {position.frame_id!r}, not {self.map_frame!r} (no tf2 "
                                   "here: transform it into the map frame first)")
        if not all(math.isfinite(v) for v in (position.x, position.y, position.z)):
            raise PositionRejected(f"{where}, z {position.z:g}: not finite")
        cell = self.georeference.cell_of(position.x, position.y)
        if cell is None:
            raise PositionRejected(f"{where} is outside the map ({self.georeference.describe()})")
        if cell not in self.states:
            raise PositionRejected(f"{where} is in cell {cell}, an obstacle (or unknown or unreachable space), "
                                   "not a state")
        return cell

    def _silent(self, session: _Session, now: float) -> bool:
        return self.session_timeout is not None and now - session.heard > self.session_timeout

    def _in_force(self, session: _Session, tracker: Tracker, position: PositionReport) -> str:
        """The action the target moved under: the plan of the current step if it went out, else the last."""
        tracked = tracker.sessions.get(position.target_id)
        if (tracked is not None and tracked.is_open and tracked.last_plan is not None
                and (tracked.run_id, tracked.episode, tracked.node.step) == (self.run_id, session.episode, session.step)):
            session.action = self.problem.action_names[tracked.last_plan.action]
        return session.action
