"""The names of the activeclass ROS 2 interface: topics, the service and message types (no ROS).

The one place these names are spelled: the nodes (``nodes/ros_interface.py`` adds the QoS
profiles) and the bag tools import them.  The names are *relative*: in the root namespace they
resolve to ``/activeclass/...``, a node started with ``-r __ns:=/r1`` uses ``/r1/activeclass/...``,
and any one of them can be remapped.  The recorder writes the resolved names; the bag tools find
topics by *type*, not by name, so a bag recorded in a namespace or with remapped topics still
replays and converts.
"""

from __future__ import annotations

OBSERVATION_TOPIC = "activeclass/observation"
ACTION_TOPIC = "activeclass/action"
BELIEF_TOPIC = "activeclass/belief"
DECISION_TOPIC = "activeclass/decision"
GROUND_TRUTH_TOPIC = "activeclass/ground_truth"
RESET_EPISODE_SERVICE = "activeclass/reset_episode"

# The ROS type names of the activeclass messages, as bags store them (``pkg/msg/Type``).
OBSERVATION_TYPE = "activeclass_msgs/msg/TargetObservation"
ACTION_TYPE = "activeclass_msgs/msg/PlannedAction"
BELIEF_TYPE = "activeclass_msgs/msg/Belief"
DECISION_TYPE = "activeclass_msgs/msg/ClassificationDecision"
GROUND_TRUTH_TYPE = "activeclass_msgs/msg/GroundTruth"

# Position mode (``docs/field.md``): an outside tracker's positions in, the classifier's reading of
# each accepted position as a step report out (recorded, so ``replay`` and ``view`` take the bag).
POSITION_TOPIC = "activeclass/position"
POSITION_TYPE = "activeclass_msgs/msg/TargetPosition"
POINT_TOPIC = "activeclass/point"  # one target's geometry_msgs/PointStamped (id: point_target_id)
POINT_TYPE = "geometry_msgs/msg/PointStamped"
POSITION_STEPS_TOPIC = "activeclass/position_steps"  # of OBSERVATION_TYPE
# The classifier's own markers (in map_frame, metres) and, in wildlife, the UAV's next cell as a goal.
TARGET_MARKERS_TOPIC = "activeclass/markers/targets"
UAV_GOAL_TOPIC = "activeclass/uav_goal"
POSE_STAMPED_TYPE = "geometry_msgs/msg/PoseStamped"

# The simulator's RViz/Foxglove markers (relative, like the interface): the latched map and each
# step's targets and UAV (``nodes/markers.py``).
MAP_MARKERS_TOPIC = "activeclass/markers/map"
SCENE_MARKERS_TOPIC = "activeclass/markers/scene"
MARKER_ARRAY_TYPE = "visualization_msgs/msg/MarkerArray"

# Beside the interface, by ROS convention absolute (one topic for the whole robot): runtime
# parameter changes (rclpy publishes them) and the nodes' health; the recorder keeps both.
PARAMETER_EVENTS_TOPIC = "/parameter_events"
PARAMETER_EVENTS_TYPE = "rcl_interfaces/msg/ParameterEvent"
DIAGNOSTICS_TOPIC = "/diagnostics"
DIAGNOSTICS_TYPE = "diagnostic_msgs/msg/DiagnosticArray"
#: Simulated time (the bag player's ``--clock``), absolute by convention; nodes follow it with
#: ``use_sim_time:=true``.
CLOCK_TOPIC = "/clock"
CLOCK_TYPE = "rosgraph_msgs/msg/Clock"
