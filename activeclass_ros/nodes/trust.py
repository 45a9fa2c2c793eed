"""A node's message authentication: sign what it publishes, accept only authenticated messages.

The rclpy side of :mod:`activeclass_ros.trust` (docs/ros.md, "Security").  With the ``keystore``
parameter a node signs every activeclass message it publishes as its ``identity`` (default: its
node name) and accepts a received one only if :class:`~activeclass_ros.trust.verifier.Verifier`
does (an allowed sender of :data:`~activeclass_ros.online.senders.ALLOWED_SENDERS`, a valid tag,
a fresh counter); a rejected message is dropped, counted on ``/diagnostics`` and logged, rate
limited.  Without a keystore it publishes unsigned, accepts everything, as before, and says so
once.
"""

from __future__ import annotations

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message

from ..online.senders import ALLOWED_SENDERS
from ..trust.keystore import KeystoreError, load_private_key, load_public_keys
from ..trust.tags import tag_of
from ..trust.verifier import DEFAULT_WINDOW, RejectionLog, Signer, Verifier
from . import diagnostics
from .params import ParameterError, Spec

#: The parameters of every node that publishes or takes activeclass messages.
TRUST_SPECS = (
    Spec("keystore", "", "keystore directory (activeclass keys init DIR): sign what this node publishes and "
         "accept only authenticated messages; empty: no authentication"),
    Spec("identity", "", "this node's identity (key name) in the keystore; empty: the node name"),
    Spec("replay_window", DEFAULT_WINDOW, "seconds a message's counter may differ from this host's clock",
         low=0.001, high=86400.0),
)


def type_name(msg) -> str:
    """``activeclass_msgs/msg/PlannedAction`` of a message object."""
    return f"{type(msg).__module__.split('.')[0]}/msg/{type(msg).__name__}"


class NodeTrust:
    """``node``'s signer and verifier from its :data:`TRUST_SPECS` values (``values``), or neither;
    ``signs=False``: a verifier only (it needs only the public keys: the episode driver); ``quiet``:
    no word about a missing keystore (the driver of an unsigned demo)."""

    def __init__(self, node, values: dict, signs: bool = True, quiet: bool = False):
        self.node, self.log = node, RejectionLog()
        self.signer: Signer | None = None
        self.verifier: Verifier | None = None
        self.reported = 0  # rejections at the last diagnostics
        self.recorded: Verifier | None = None  # the bag player's check of recorded tags
        if not values["keystore"]:
            if not quiet:
                node.get_logger().warning("no keystore: messages are not authenticated (neither signed nor "
                                          "checked: anyone on the ROS domain is obeyed); -p keystore:=DIR")
            return
        identity = values["identity"] or node.get_name()
        try:
            if signs:
                self.signer = Signer(identity, load_private_key(values["keystore"], identity))
            self.verifier = Verifier(load_public_keys(values["keystore"]), ALLOWED_SENDERS, values["replay_window"])
        except KeystoreError as err:
            raise ParameterError(f"parameter keystore: {err}") from None
        node.get_logger().info((f"signing as {identity!r}; " if signs else "")
                               + f"accepting messages signed by the {len(self.verifier.public_keys)} "
                               f"identities of {values['keystore']}")

    def publish(self, publisher, msg) -> None:
        """Sign ``msg`` (its ``signature`` is set to what goes out) and publish it."""
        if self.signer is None:
            publisher.publish(msg)
            return
        signer = self.signer
        with signer.lock:  # counters go out in order
            msg.signature.sender, msg.signature.counter = signer.name, signer.next_counter()
            data = signer.seal(type_name(msg), serialize_message(msg))
            msg.signature.tag = np.frombuffer(tag_of(data), dtype=np.uint8)
            publisher.publish(data)

    def subscription(self, msg_type, topic: str, callback, qos, with_info: bool = False, **options):
        """``node.create_subscription`` whose ``callback`` gets only authentic messages (``with_info``:
        and the message info); without a keystore, every message.

        The tag is checked on the bytes as received (a raw subscription, then deserialized): CDR
        leaves its alignment padding undefined, so a message serialized again need not have the
        sender's bytes."""
        if self.verifier is None:
            return self.node.create_subscription(msg_type, topic, callback, qos, **options)
        name = f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"

        def receive(data: bytes, info) -> None:
            msg = deserialize_message(data, msg_type)
            if self.accepts(name, data, msg, topic):
                callback(msg, info) if with_info else callback(msg)

        return self.node.create_subscription(msg_type, topic, receive, qos, raw=True, **options)

    def resigned(self, msg_type, data: bytes, topic: str) -> bytes | None:
        """A recorded message re-signed as this node (the bag player), if its recorded tag verifies
        with the keystore (no time window: it is old by design; counters rising); ``None``, counted
        and said, if not: a player never launders a forged or unsigned recording."""
        msg = deserialize_message(data, msg_type)
        name = type_name(msg)
        if self.recorded is None:
            self.recorded = Verifier(self.verifier.public_keys, ALLOWED_SENDERS, window=None)
        reason = self.recorded.check(name, data, msg.signature.sender, msg.signature.counter)
        if reason is not None:
            line = self.log.note(topic, reason, msg.signature.sender)
            if line:
                self.node.get_logger().warning(f"in the bag: {line}; not republished")
            return None
        with self.signer.lock:
            msg.signature.sender, msg.signature.counter = self.signer.name, self.signer.next_counter()
            return self.signer.seal(name, serialize_message(msg))

    def accepts(self, name: str, data: bytes, msg, topic: str) -> bool:
        """Whether ``msg`` (``data`` deserialized), received on ``topic``, is authentic; said when not."""
        signature = msg.signature
        reason = self.verifier.check(name, data, signature.sender, signature.counter)
        if reason is None:
            return True
        line = self.log.note(topic, reason, signature.sender)
        if line:
            self.node.get_logger().warning(line)
        return False

    def report(self, health: diagnostics.Health, values: dict) -> None:
        """Authentication on ``/diagnostics``: WARN for messages rejected in the last period."""
        if self.verifier is None:
            values["authentication"] = "off (no keystore)"
            return
        verifier = self.verifier
        values["authentication"] = "ed25519" + (f", signing as {self.signer.name}" if self.signer else "")
        values["messages authenticated"] = verifier.accepted
        values["messages rejected"] = verifier.rejected_total()
        for reason, count in sorted(verifier.rejected.items(), key=lambda item: item[0].name):
            values[f"rejected: {reason.value}"] = count
        new, self.reported = verifier.rejected_total() - self.reported, verifier.rejected_total()
        if new:
            health.warn(f"{new} message(s) rejected as not authentic in the last {diagnostics.PERIOD:g} s")
