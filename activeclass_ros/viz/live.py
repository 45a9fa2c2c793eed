"""Live rerun logging of a running classifier (its ``rerun`` parameter).

``LiveRerunLogger.open(problem, "spawn")`` starts a viewer listening on 127.0.0.1
(:func:`~activeclass_ros.viz.viewer.spawn_viewer`), ``"rerun+http://host:9876/proxy"``
connects to a running one and ``"run.rrd"`` saves to a file.  The classifier calls
:meth:`LiveRerunLogger.log` with each message it receives or publishes (an rclpy message of
``activeclass_msgs``) *after* publishing, so the loop does not wait for logging; rows are
buffered and sent at most every ``send_period`` seconds, and :meth:`LiveRerunLogger.close`
sends the rest.  It draws exactly what ``activeclass view`` draws from a bag: the same
entities and timelines, and the same blueprint, sent again whenever a new target appears and
on :meth:`LiveRerunLogger.close` (then opening on the last episode, as ``view`` does).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import rerun as rr

from ..core.problem import ClassificationProblem
from .blueprint import activeclass_blueprint
from .convert import APPLICATION_ID
from .rerun_log import RerunLog
from .viewer import spawn_viewer

DEFAULT_SEND_PERIOD = 0.2  # seconds


def type_name_of(message: Any) -> str:
    """``pkg/msg/Type`` of an rclpy message instance (``activeclass_msgs.msg._belief.Belief``)."""
    return f"{type(message).__module__.split('.')[0]}/msg/{type(message).__name__}"


class LiveRerunLogger:
    """Buffers messages into a :class:`RerunLog` and sends them periodically."""

    def __init__(self, problem: ClassificationProblem, recording: rr.RecordingStream,
                 send_period: float = DEFAULT_SEND_PERIOD):
        self.recording = recording
        self.send_period = send_period
        self.problem = problem
        self.rerun_log = RerunLog(problem, recording, truths=False)  # the classifier never sees them
        self._send_blueprint()
        self._last_send = time.monotonic()

    @staticmethod
    def open(problem: ClassificationProblem, sink: str, send_period: float = DEFAULT_SEND_PERIOD) -> "LiveRerunLogger":
        """``sink``: ``"spawn"`` (a new viewer), a ``rerun+http://`` URL, or a path ending in ``.rrd``."""
        is_url = sink.startswith(("rerun://", "rerun+http://", "rerun+https://"))
        if sink != "spawn" and not is_url and not sink.endswith(".rrd"):
            raise ValueError(f"rerun sink {sink!r}: expected 'spawn', a rerun+http:// URL or a .rrd path")
        recording = rr.RecordingStream(APPLICATION_ID)
        if sink == "spawn":
            recording.connect_grpc(spawn_viewer())  # on 127.0.0.1 only: rerun's spawn() binds every interface
        elif is_url:
            recording.connect_grpc(sink)
        else:
            recording.save(str(Path(sink)))
        return LiveRerunLogger(problem, recording, send_period)

    def log(self, message: Any, time_ns: int | None = None) -> None:
        """Buffer one message (now, unless ``time_ns`` is given); send if the period is due."""
        self.rerun_log.add(type_name_of(message), message, time.time_ns() if time_ns is None else time_ns)
        if time.monotonic() - self._last_send >= self.send_period:
            self.send()

    def send(self) -> None:
        self.rerun_log.send()
        if len(self.rerun_log.target_ids) != self._blueprint_targets:
            self._send_blueprint()
        self._last_send = time.monotonic()

    def _send_blueprint(self) -> None:
        self._blueprint_targets = len(self.rerun_log.target_ids)
        self.recording.send_blueprint(activeclass_blueprint(self.problem, self.rerun_log.layout))

    def close(self) -> None:
        self.rerun_log.finish()
        self.send()
        self._send_blueprint()
        self.recording.flush()
        self.recording.disconnect()
