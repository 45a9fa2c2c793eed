"""Observation messages -> plain :class:`~activeclass_ros.environment.TargetReport` values (no ROS).

:func:`report_from_msg` reads the fields of an ``activeclass_msgs/TargetObservation`` by name,
so it takes an rclpy message (the classifier node) and a message a bag decoded with rosbags
(``activeclass replay``) alike, and imports neither.
"""

from __future__ import annotations

from typing import Any

from .environment import DetectionReport, Point, TargetReport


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
        terminal=msg.terminal, scenario=msg.scenario)
