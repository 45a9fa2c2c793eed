"""ROS helpers of the node tests (rclpy): a probe node that plays the simulator or the classifier.

The ``domain`` and ``start`` fixtures are in ``conftest.py``.
"""

from __future__ import annotations

from activeclass_msgs.msg import Belief, PlannedAction, TargetObservation

from activeclass_ros.domains.scenarios import config_dir
from activeclass_ros.nodes import ros_interface as ri
from activeclass_ros.nodes.episode_driver import IsolatedNode

#: The nodes' params files.
PARAMS = config_dir() / "params"


class Probe(IsolatedNode):
    """A test node that plays the simulator (observations) or the classifier (actions)."""

    def __init__(self, domain_id: int):
        super().__init__("probe", domain_id)
        self.observations: list[TargetObservation] = []
        self.beliefs: list[Belief] = []
        self.actions: list[PlannedAction] = []
        self.acted_on = -1
        node = self.node
        self.observation_pub = node.create_publisher(TargetObservation, ri.OBSERVATION_TOPIC, ri.OBSERVATION_QOS)
        self.action_pub = node.create_publisher(PlannedAction, ri.ACTION_TOPIC, ri.ACTION_QOS)
        node.create_subscription(TargetObservation, ri.OBSERVATION_TOPIC, self.observations.append, ri.OBSERVATION_QOS)
        self.belief_sub = node.create_subscription(Belief, ri.BELIEF_TOPIC, self.beliefs.append, ri.BELIEF_QOS)
        self.action_sub = node.create_subscription(PlannedAction, ri.ACTION_TOPIC, self.actions.append, ri.ACTION_QOS)
        from activeclass_msgs.srv import ResetEpisode
        self.reset_client = node.create_client(ResetEpisode, ri.RESET_EPISODE_SERVICE)
        self.reset_request = ResetEpisode.Request

    def publish_action(self, observation: TargetObservation, action: str) -> None:
        self.acted_on = observation.step
        self.action_pub.publish(PlannedAction(target_id=observation.target_id, run_id=observation.run_id,
                                              episode=observation.episode, step=observation.step, action=action))

    def send(self, msg: TargetObservation, timeout: float = 10.0) -> Belief:
        """Publish one observation; the belief message the classifier answers with."""
        count = len(self.beliefs)
        self.observation_pub.publish(msg)
        assert self.spin_until(lambda: len(self.beliefs) > count, timeout), "no belief answer"
        return self.beliefs[count]
