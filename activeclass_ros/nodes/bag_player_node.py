"""Bag player node: republishes a bag's topics onto the live graph at the recorded timing.

``bag_player BAG [--rate R] [--topics T ...] [--wait-for-subscribers S [--subscribers N]] [--delay S]
[--ack-timeout S] [--clock [HZ]] [--ros-args ...]``.  BAG is an .mcap file or a rosbag2 directory,
streamed.  Messages go out as recorded (serialized CDR, no decode), in log-time order, spaced by
their recorded gaps divided by ``--rate`` (``inf``: as fast as they are delivered), with the QoS of
:mod:`activeclass_ros.nodes.ros_interface` (latched topics stay transient local).  A topic whose
recorded definition differs from the installed one is refused with one line, since
subscribers would misread its bytes (but for a bag recorded before signing, whose messages go
out with an empty signature appended, :mod:`~activeclass_ros.bag.unsigned`); a bag with no
activeclass topic is an error.  With
``--clock`` the player also publishes ``/clock`` (``rosgraph_msgs/Clock``): each message's log
time just before it, and the bag time in between (``HZ`` ticks a second), so nodes started with
``use_sim_time:=true`` stamp and time what they do in the bag's time.

Delivery: every topic is reliable and keeps the last ``depth`` messages for retransmission,
so a publisher never has more than half its depth unacknowledged -- after that many it waits
(``Publisher.wait_for_all_acked``) until every matched reliable subscriber has them.  A
subscriber that keeps up therefore gets every message at any rate.  A window not acknowledged
within ``--ack-timeout`` seconds is counted as not delivered, and the player ends with
exit status 1 naming how many messages were.

Authentication (``docs/ros.md``, "Security"): without ``--keystore`` the recorded bytes go out
as recorded, old tags included, which nodes with a keystore reject (outside their time window).
With ``--keystore DIR`` the player republishes only the activeclass messages whose recorded tag
verifies with DIR's public keys, each re-signed now as ``--identity`` (default ``bag_player``,
an identity the receivers accept on every activeclass topic); the others are counted, said and
not played.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import NamedTuple

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.time import Time
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock

from . import ros_interface as ri
from ..bag.errors import BagError
from ..bag.playback import playback_schedule
from ..bag.reader import Bag, read_bag
from ..bag.unsigned import recorded_before_signing, with_empty_signature
from .params import ParameterError, refuse_unknown_overrides
from .recorder_node import message_class
from .trust import NodeTrust
from ..online.senders import ALLOWED_SENDERS
from ..trust.verifier import DEFAULT_WINDOW

NODE_NAME = "bag_player"
#: ``--clock`` without a rate: ticks a second, as ``ros2 bag play --clock``.
DEFAULT_CLOCK_HZ = 40.0


def parse_arguments(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="bag_player", description=__doc__.splitlines()[0])
    p.add_argument("bag", help="the .mcap file or rosbag2 directory")
    p.add_argument("--rate", type=float, default=1.0, help="speed factor (2: twice as fast; inf: no waiting)")
    p.add_argument("--topics", nargs="+", metavar="TOPIC",
                   help="only these recorded topics (default: every activeclass topic of the bag)")
    p.add_argument("--wait-for-subscribers", type=float, default=0.0, metavar="SECONDS",
                   help="first wait (at most this long) until every republished topic (and /clock) has a subscriber")
    p.add_argument("--subscribers", type=int, default=1, metavar="N",
                   help="with --wait-for-subscribers: wait for N subscribers on every topic (default 1)")
    p.add_argument("--delay", type=float, default=0.5, help="then wait this long before the first message")
    p.add_argument("--keystore", metavar="DIR", default="",
                   help="republish only the activeclass messages whose recorded tag verifies with this keystore, "
                        "re-signed as --identity (docs/ros.md, Security); default: as recorded, unauthenticated")
    p.add_argument("--identity", default=NODE_NAME, help=f"the identity to sign as (default {NODE_NAME})")
    p.add_argument("--ack-timeout", type=float, default=10.0, metavar="SECONDS",
                   help="how long to wait for subscribers to acknowledge a window of messages")
    p.add_argument("--clock", type=float, nargs="?", const=DEFAULT_CLOCK_HZ, default=0.0, metavar="HZ",
                   help=f"publish /clock (rosgraph_msgs/Clock) from the bag's log times, HZ times a second "
                        f"(default {DEFAULT_CLOCK_HZ:g}) and with every message, for nodes with use_sim_time:=true")
    return p.parse_args(argv)


class PlayedTopic(NamedTuple):
    """A recorded topic to republish: its name in the bag (published as is) and its interface topic."""

    name: str
    topic: ri.Topic


def playable_topics(bag: Bag, wanted: list[str] | None) -> list[PlayedTopic]:
    """The recorded activeclass topics to republish, found by type (so a bag recorded in a namespace
    or with remapped topics plays under its recorded names); :class:`BagError` for an unknown or
    unreadable one.  ``wanted`` names recorded topics."""
    by_type = {t.type_name: t for t in ri.TOPICS}
    recorded = {c.topic: by_type[c.type_name] for c in bag.channels.values() if c.type_name in by_type}
    present = sorted({c.topic for c in bag.channels.values()})
    names = wanted or sorted(recorded)
    for name in names:
        if name not in recorded:
            raise BagError(f"{bag.path}: has no activeclass topic {name} (it has {', '.join(present) or 'none'})")
    if not names:
        raise BagError(f"{bag.path}: no activeclass topic to play (it has {', '.join(present) or 'no topics'})")
    played = [PlayedTopic(n, recorded[n]) for n in names]
    bag.require_definitions({p.topic.type_name for p in played}, "republishing")  # or before signing
    return played


class Delivery:
    """Paces one publisher on acknowledgements: at most ``window`` messages unacknowledged."""

    def __init__(self, publisher, window: int, timeout: float):
        self.publisher, self.window, self.timeout = publisher, window, Duration(seconds=timeout)
        self.unacknowledged = 0   # published since the last acknowledged window
        self.undelivered = 0      # in windows not acknowledged within the timeout

    def publish(self, data: bytes) -> None:
        if self.unacknowledged >= self.window:
            self.settle()
        self.publisher.publish(data)
        self.unacknowledged += 1

    def settle(self) -> None:
        """Wait until everything published is acknowledged (or count it as undelivered)."""
        if self.unacknowledged and not self.publisher.wait_for_all_acked(self.timeout):
            self.undelivered += self.unacknowledged
        self.unacknowledged = 0


class BagPlayerNode(Node):
    """One raw publisher per topic; :meth:`play` sends the schedule."""

    def __init__(self, bag: Bag, topics: list[PlayedTopic], ack_timeout: float = 10.0, clock_hz: float = 0.0,
                 keystore: str = "", identity: str = NODE_NAME, **node_options):
        super().__init__(NODE_NAME, **node_options)
        self.trust = NodeTrust(self, {"keystore": keystore, "identity": identity, "replay_window": DEFAULT_WINDOW})
        self.not_authentic = 0  # recorded messages not republished: their tags failed
        self.before_signing = {c.id for c in bag.channels.values()
                               if c.type_name in ALLOWED_SENDERS and recorded_before_signing(c)}
        self.bag = bag
        self.topics = topics
        self.clock_pub = self.create_publisher(Clock, ri.CLOCK.name, ri.CLOCK.qos) if clock_hz > 0 else None
        self.clock_period = 1.0 / clock_hz if clock_hz > 0 else None
        self.publishers_by_topic = {p.name: self.create_publisher(message_class(p.topic.type_name), p.name, p.topic.qos)
                                    for p in topics}
        self.deliveries = {p.name: Delivery(self.publishers_by_topic[p.name], max(1, p.topic.qos.depth // 2),
                                            ack_timeout) for p in topics}

    def wait_for_subscribers(self, timeout: float, count: int = 1) -> bool:
        """Until every publisher (``/clock``'s too, with ``--clock``) has ``count`` subscribers, at
        most ``timeout`` seconds; whether they all do."""
        publishers = [*self.publishers_by_topic.values(), *([self.clock_pub] if self.clock_pub is not None else [])]
        end = time.monotonic() + timeout
        while not all(p.get_subscription_count() >= count for p in publishers):
            if time.monotonic() >= end:
                return False
            time.sleep(0.05)
        return True

    def sleep_until(self, wake: float, log_time: int, rate: float) -> None:
        """Sleep until ``wake`` (``time.monotonic``), when the message of ``log_time`` is due; with
        ``--clock``, tick ``/clock`` every clock period meanwhile, at the bag time of the moment
        (``log_time`` less the wall time left, times ``rate``)."""
        while (left := wake - time.monotonic()) > 0:
            if self.clock_period is None:
                time.sleep(left)
                return
            time.sleep(min(self.clock_period, left))
            self.publish_clock(log_time - max(0, int((wake - time.monotonic()) * rate * 1e9)))

    def publish_clock(self, nanoseconds: int) -> None:
        """``/clock`` at a bag time (with ``--clock``)."""
        if self.clock_pub is not None:
            self.clock_pub.publish(Clock(clock=Time(nanoseconds=nanoseconds).to_msg()))

    def play(self, rate: float, delay: float) -> tuple[int, int]:
        """Publish the schedule; ``(messages published, messages not acknowledged)``."""
        messages = (m for m in self.bag.messages(*{p.topic.type_name for p in self.topics})
                    if m.topic in self.publishers_by_topic)
        time.sleep(delay)
        start = time.monotonic()
        sent = 0
        for offset, message in playback_schedule(messages, rate):
            self.sleep_until(start + offset, message.log_time, rate)
            if not rclpy.ok():
                break
            self.publish_clock(message.log_time)
            data = message.data
            if message.channel.id in self.before_signing:
                data = with_empty_signature(data)
            if self.trust.signer is not None and message.channel.type_name in ALLOWED_SENDERS:
                data = self.trust.resigned(message_class(message.channel.type_name), data, message.topic)
                if data is None:
                    self.not_authentic += 1
                    continue
            self.deliveries[message.topic].publish(data)
            sent += 1
        for delivery in self.deliveries.values():
            delivery.settle()
        undelivered = sum(d.undelivered for d in self.deliveries.values())
        log = self.get_logger()
        if undelivered:
            log.error(f"republished {sent} messages from {self.bag.path} at rate {rate:g}; {undelivered} of them "
                      "were not acknowledged by every subscriber (not delivered)")
        else:
            log.info(f"republished {sent} messages from {self.bag.path} at rate {rate:g}, all acknowledged")
        if self.not_authentic:
            log.warning(f"{self.not_authentic} recorded message(s) were not authentic (unsigned or failing their "
                        "tag): not republished")
        if self.bag.losses:
            log.warning(f"{self.bag.path}: {self.bag.damage}")
        return sent, undelivered


def main(args: list[str] | None = None) -> int:
    argv = sys.argv if args is None else args
    options = parse_arguments(remove_ros_args(argv)[1:])
    logger = rclpy.logging.get_logger(NODE_NAME)
    try:
        bag = read_bag(options.bag)
        topics = playable_topics(bag, options.topics)
        if not bag.complete:
            logger.warning(f"{options.bag}: {bag.damage or 'unfinished'}; playing what is readable")
        if not options.rate > 0:
            raise BagError(f"--rate {options.rate:g}: must be positive")
        if not options.clock >= 0:
            raise BagError(f"--clock {options.clock:g}: must be a positive rate in Hz")
    except (BagError, OSError) as err:
        logger.fatal(str(err))
        return 2
    rclpy.init(args=argv)
    try:
        node = BagPlayerNode(bag, topics, options.ack_timeout, options.clock, options.keystore, options.identity)
    except ParameterError as err:
        logger.fatal(str(err))
        rclpy.try_shutdown()
        return 2
    try:
        refuse_unknown_overrides(node)  # its settings are options; -p sets only rclpy's (use_sim_time)
    except ParameterError as err:
        logger.fatal(str(err))
        node.destroy_node()
        rclpy.try_shutdown()
        return 2
    undelivered = 0
    try:
        if options.wait_for_subscribers > 0 and not node.wait_for_subscribers(options.wait_for_subscribers,
                                                                              options.subscribers):
            logger.warning(f"not every topic has {options.subscribers} subscriber(s) after "
                           f"{options.wait_for_subscribers:g} s; playing anyway")
        _, undelivered = node.play(options.rate, options.delay)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 1 if undelivered else 0


if __name__ == "__main__":
    sys.exit(main())
