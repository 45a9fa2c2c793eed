"""The ROS type names of the activeclass messages, as bags store them (``pkg/msg/Type``).

The bag tools find topics by type, not by name, so a bag recorded with remapped topics still
replays and converts.
"""

OBSERVATION_TYPE = "activeclass_msgs/msg/TargetObservation"
ACTION_TYPE = "activeclass_msgs/msg/PlannedAction"
BELIEF_TYPE = "activeclass_msgs/msg/Belief"
DECISION_TYPE = "activeclass_msgs/msg/ClassificationDecision"
GROUND_TRUTH_TYPE = "activeclass_msgs/msg/GroundTruth"
