"""The project-wide ROS 2 interface: topic and service names, message types and QoS profiles.

Every node, the recorder and the tests import these.  The names themselves are spelled once, in
the ROS-free :mod:`activeclass_ros.online.interface` (the bag tools use it too); this module
adds the QoS profiles.

=========================  =====================================  ===============================
name (relative)            type                                   QoS
=========================  =====================================  ===============================
activeclass/observation    activeclass_msgs/TargetObservation     reliable, volatile, keep last 1000
activeclass/action         activeclass_msgs/PlannedAction         reliable, volatile, keep last 1000
activeclass/belief         activeclass_msgs/Belief                reliable, volatile, keep last 1000
activeclass/decision       activeclass_msgs/ClassificationDecision  reliable, transient local, 1000
activeclass/ground_truth   activeclass_msgs/GroundTruth           reliable, transient local, 1000
activeclass/reset_episode  activeclass_msgs/ResetEpisode (srv)    services default
=========================  =====================================  ===============================

The names resolve in the node's namespace: ``/activeclass/...`` by default,
``/r1/activeclass/...`` under ``-r __ns:=/r1`` (or ``namespace:=r1`` in the launch file).

Why: a lost observation or action stalls a lock-step episode, so both are reliable; 1000 keeps a
burst of many targets queued (80 targets starting at once, a burst of 2000 reports: the
classifier's callback only queues, so the middleware queue drains at once; what is lost anyway
is counted through the ``message_lost`` QoS event and recovered by the re-send protocol,
``docs/ros.md``).  Decisions and ground truth are *latched* (transient local): an evaluator or
recorder that starts late still gets the last 1000 of them.
"""

from __future__ import annotations

from typing import NamedTuple

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_parameter_events

from ..online.interface import (ACTION_TOPIC, ACTION_TYPE, BELIEF_TOPIC, BELIEF_TYPE, CLOCK_TOPIC,  # noqa: F401
                                CLOCK_TYPE, DECISION_TOPIC, DECISION_TYPE, DIAGNOSTICS_TOPIC, DIAGNOSTICS_TYPE, GROUND_TRUTH_TOPIC,
                                GROUND_TRUTH_TYPE, MAP_MARKERS_TOPIC, MARKER_ARRAY_TYPE, OBSERVATION_TOPIC,
                                OBSERVATION_TYPE, PARAMETER_EVENTS_TOPIC, PARAMETER_EVENTS_TYPE, RESET_EPISODE_SERVICE,
                                SCENE_MARKERS_TOPIC, POINT_TOPIC, POINT_TYPE, POSE_STAMPED_TYPE, POSITION_STEPS_TOPIC,
                                POSITION_TOPIC, POSITION_TYPE, TARGET_MARKERS_TOPIC, UAV_GOAL_TOPIC)

#: Queue depth of every topic: enough for a burst of many targets, or many latched episodes.
DEPTH = 1000


def _reliable(durability: DurabilityPolicy, depth: int = DEPTH) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE, durability=durability)


#: Reports are never overwritten in a queue: keep-all on both ends, so a burst the classifier
#: has not taken yet waits in the middleware (the writer's reliable history) instead of being
#: replaced unseen, which keep-last does without any event the reader could count.
#: (``depth`` is what the bag player keeps unacknowledged at most: half of it.)
OBSERVATION_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
ACTION_QOS = _reliable(DurabilityPolicy.VOLATILE)
BELIEF_QOS = _reliable(DurabilityPolicy.VOLATILE)
DECISION_QOS = _reliable(DurabilityPolicy.TRANSIENT_LOCAL)
GROUND_TRUTH_QOS = _reliable(DurabilityPolicy.TRANSIENT_LOCAL)


class Topic(NamedTuple):
    """A topic of the interface: its name, ROS type name (as rosbag2/MCAP write it) and QoS."""

    name: str
    type_name: str
    qos: QoSProfile


TOPICS: tuple[Topic, ...] = (
    Topic(OBSERVATION_TOPIC, OBSERVATION_TYPE, OBSERVATION_QOS),
    Topic(ACTION_TOPIC, ACTION_TYPE, ACTION_QOS),
    Topic(BELIEF_TOPIC, BELIEF_TYPE, BELIEF_QOS),
    Topic(DECISION_TOPIC, DECISION_TYPE, DECISION_QOS),
    Topic(GROUND_TRUTH_TOPIC, GROUND_TRUTH_TYPE, GROUND_TRUTH_QOS),
)

#: rclpy's (absolute) parameter event topic: the recorder keeps it, so a bag shows every runtime
#: parameter change (``ros2 param set``) at the time it was made.
PARAMETER_EVENTS = Topic(PARAMETER_EVENTS_TOPIC, PARAMETER_EVENTS_TYPE, qos_profile_parameter_events)
#: Every node's health (:mod:`activeclass_ros.nodes.diagnostics`), about once a second.
DIAGNOSTICS = Topic(DIAGNOSTICS_TOPIC, DIAGNOSTICS_TYPE, _reliable(DurabilityPolicy.VOLATILE, depth=10))

#: The simulator's markers: the map latched (the last one), each step's scene as it happens.
MAP_MARKERS = Topic(MAP_MARKERS_TOPIC, MARKER_ARRAY_TYPE, _reliable(DurabilityPolicy.TRANSIENT_LOCAL, depth=1))
SCENE_MARKERS = Topic(SCENE_MARKERS_TOPIC, MARKER_ARRAY_TYPE, _reliable(DurabilityPolicy.VOLATILE))

#: Position mode (``docs/field.md``): a tracker's positions (reliable like the reports, keep the last
#: 1000; the classifier's ``position_qos:=best_effort`` takes a best-effort tracker's instead), one
#: target's points, and the classifier's reading of each accepted position as a step report.
POSITION_QOS = _reliable(DurabilityPolicy.VOLATILE)
POSITIONS = Topic(POSITION_TOPIC, POSITION_TYPE, POSITION_QOS)
POINTS = Topic(POINT_TOPIC, POINT_TYPE, POSITION_QOS)
POSITION_STEPS = Topic(POSITION_STEPS_TOPIC, OBSERVATION_TYPE, _reliable(DurabilityPolicy.VOLATILE))
#: The classifier's markers of its targets (map_frame) and, in wildlife, the UAV's goal for a flight controller.
TARGET_MARKERS = Topic(TARGET_MARKERS_TOPIC, MARKER_ARRAY_TYPE, _reliable(DurabilityPolicy.VOLATILE))
UAV_GOAL = Topic(UAV_GOAL_TOPIC, POSE_STAMPED_TYPE, _reliable(DurabilityPolicy.VOLATILE, depth=10))

#: What the recorder writes: the interface topics and, beside them, the markers, parameter events,
#: diagnostics and the position mode's topics.
RECORDED_TOPICS: tuple[Topic, ...] = TOPICS + (MAP_MARKERS, SCENE_MARKERS, PARAMETER_EVENTS, DIAGNOSTICS, POSITIONS,
                                               POINTS, POSITION_STEPS, TARGET_MARKERS, UAV_GOAL)

#: ``/clock`` as rosbag2's player offers it and rclpy's time source takes it (best effort, the latest).
CLOCK = Topic(CLOCK_TOPIC, CLOCK_TYPE, QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
