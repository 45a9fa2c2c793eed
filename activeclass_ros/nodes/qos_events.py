"""QoS incompatibilities and middleware losses of a node's topics, counted for ``/diagnostics``.

A publisher and a subscription whose QoS do not match (a best-effort publisher on a reliable
topic) never exchange a message; rclpy only logs that once.  :class:`QosEvents` gives the event
callbacks of a node's subscriptions and publishers, logs each event and counts it per topic, so
the node's diagnostics show it (WARN, since the node was built: the event comes once per endpoint).
"""

from __future__ import annotations

from collections import Counter

from rclpy.event_handler import PublisherEventCallbacks, QoSRequestedIncompatibleQoSInfo, SubscriptionEventCallbacks
from rclpy.qos import qos_policy_name_from_kind


class QosEvents:
    """The incompatible-QoS events of one node, per topic (``incompatible``: count since built)."""

    def __init__(self, node):
        self.node = node
        self.incompatible: Counter[str] = Counter()

    def _on_incompatible(self, topic: str, side: str):
        def record(info: QoSRequestedIncompatibleQoSInfo) -> None:
            self.incompatible[topic] += info.total_count_change
            self.node.get_logger().warning(
                f"a {side} on {topic} has an incompatible QoS ({qos_policy_name_from_kind(info.last_policy_kind)}): "
                f"no message passes between them ({self.incompatible[topic]} such endpoint(s) seen)")
        return record

    def subscription(self, topic: str, **callbacks) -> SubscriptionEventCallbacks:
        """The event callbacks of a subscription to ``topic`` (``callbacks``: the others, e.g. message_lost)."""
        return SubscriptionEventCallbacks(incompatible_qos=self._on_incompatible(topic, "publisher"), **callbacks)

    def publisher(self, topic: str) -> PublisherEventCallbacks:
        return PublisherEventCallbacks(incompatible_qos=self._on_incompatible(topic, "subscription"))

    def describe(self) -> str:
        """``topic (count), ...`` of the topics with an incompatible endpoint."""
        return ", ".join(f"{topic} ({count})" for topic, count in sorted(self.incompatible.items()))
