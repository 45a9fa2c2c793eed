"""Bag player node: republishes a bag's topics onto the live graph at the recorded timing.

``bag_player BAG [--rate R] [--topics T ...] [--markers] [--diagnostics] [--wait-for-subscribers S
[--subscribers N]] [--delay S] [--ack-timeout S] [--clock [HZ]] [--ros-args ...]``.  BAG is an
.mcap file or a rosbag2 directory, streamed.  Messages go out as recorded (serialized CDR, no
decode), in log-time order, each at its recorded log time less the first one's, divided by
``--rate`` (``inf``: at once, one after the other), with the durability of
:mod:`activeclass_ros.nodes.ros_interface` (latched topics stay transient local).  ``--markers``
and ``--diagnostics`` also republish the simulator's markers and the nodes' ``/diagnostics``.  A
topic whose recorded definition differs from the installed one is refused with one line, since
subscribers would misread its bytes (but for a bag recorded before signing, whose messages go
out with an empty signature appended, :mod:`~activeclass_ros.bag.unsigned`); a bag with no
activeclass topic is an error.  With
``--clock`` the player also publishes ``/clock`` (``rosgraph_msgs/Clock``): each message's log
time just before it, and the bag time in between (``HZ`` ticks a second), so nodes started with
``use_sim_time:=true`` stamp and time what they do in the bag's time.

Delivery: every topic is published reliable with a *keep-all* history, so the middleware keeps
each message until every matched reliable subscriber has acknowledged it (a keep-last history
would drop the oldest unacknowledged ones, unseen).  The player never waits for
acknowledgements while it plays -- with Fast DDS's default heartbeat period an acknowledgement
takes up to 3 s, and pacing on them (as before) capped the player at a few hundred messages a
second -- except when a history is full: ``publish`` then fails, and the player retries that
message for at most ``--ack-timeout`` seconds before it counts it as *refused* (never sent).
At the end it waits (at most ``--ack-timeout`` seconds) until every subscriber has acknowledged
everything.  It counts, per topic, and logs:

* *refused*: messages the middleware never took (exact);
* *unconfirmed*: messages published after the last moment every matched subscriber had
  acknowledged all of the topic's messages, when the final wait ends without that moment
  coming again -- the messages whose delivery is not known (rclpy tells only whether all are
  acknowledged; some of them may have arrived).  A subscriber that keeps up acknowledges
  everything within a heartbeat period, so both are 0 and the player says ``all acknowledged``.

Exit status 0 when both are 0, 1 when not (the counts logged), 2 for a bad bag or option.
What a subscriber does with a message it acknowledged is its own: a keep-last subscription
whose callback falls behind drops the oldest of its queue, which no publisher can see.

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
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile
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
#: Seconds of idle time between two checks whether every subscriber has acknowledged everything.
CONFIRM_PERIOD = 0.1
#: Messages between two checks whether the player was stopped (``rclpy.ok``; a few microseconds each).
OK_CHECK_MESSAGES = 256
#: ``--markers`` and ``--diagnostics``: the recorded topics beside the interface they add.
EXTRA_TOPICS = {"markers": (ri.MAP_MARKERS, ri.SCENE_MARKERS), "diagnostics": (ri.DIAGNOSTICS,)}


def parse_arguments(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="bag_player", description=__doc__.splitlines()[0])
    p.add_argument("bag", help="the .mcap file or rosbag2 directory")
    p.add_argument("--rate", type=float, default=1.0, help="speed factor (2: twice as fast; inf: no waiting)")
    p.add_argument("--topics", nargs="+", metavar="TOPIC",
                   help="only these recorded topics (default: every activeclass topic of the bag)")
    p.add_argument("--markers", action="store_true",
                   help="also republish the simulator's markers (activeclass/markers/map and .../scene)")
    p.add_argument("--diagnostics", action="store_true", help="also republish /diagnostics")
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
                   help="how long to wait at the end for every subscriber to acknowledge every message "
                        "(and to retry a message while a subscriber's backlog fills the history)")
    p.add_argument("--clock", type=float, nargs="?", const=DEFAULT_CLOCK_HZ, default=0.0, metavar="HZ",
                   help=f"publish /clock (rosgraph_msgs/Clock) from the bag's log times, HZ times a second "
                        f"(default {DEFAULT_CLOCK_HZ:g}) and with every message, for nodes with use_sim_time:=true")
    return p.parse_args(argv)


class PlayedTopic(NamedTuple):
    """A recorded topic to republish: its name in the bag (published as is) and its interface topic."""

    name: str
    topic: ri.Topic


def playable_topics(bag: Bag, wanted: list[str] | None, extras: tuple[str, ...] = ()) -> list[PlayedTopic]:
    """The recorded activeclass topics to republish, found by type (so a bag recorded in a namespace
    or with remapped topics plays under its recorded names), and those of ``extras`` (keys of
    :data:`EXTRA_TOPICS`), found by type and name; :class:`BagError` for an unknown or unreadable
    one, or an extra the bag lacks.  ``wanted`` names recorded topics."""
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
    for extra in extras:
        found = {c.topic: PlayedTopic(c.topic, t) for t in EXTRA_TOPICS[extra] for c in bag.channels.values()
                 if c.type_name == t.type_name and _resolves(c.topic, t.name)}
        if not found:
            raise BagError(f"{bag.path}: --{extra}: the bag has no {' or '.join(t.name for t in EXTRA_TOPICS[extra])} "
                           f"(it has {', '.join(present)})")
        played += [found[name] for name in sorted(found)]
    bag.require_definitions({p.topic.type_name for p in played}, "republishing")
    return played


def _resolves(recorded: str, name: str) -> bool:
    """Whether ``recorded`` is the interface topic ``name`` (absolute, or relative in any namespace)."""
    return recorded == name if name.startswith("/") else recorded.endswith("/" + name)


def keep_all(qos: QoSProfile) -> QoSProfile:
    """``qos`` with a keep-all history: nothing leaves it before every reliable subscriber has it."""
    return QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=qos.depth, reliability=qos.reliability,
                      durability=qos.durability)


class Delivery:
    """One republished topic: its publisher and what became of its messages (see the module docstring)."""

    def __init__(self, publisher):
        self.publisher = publisher
        self.published = 0    # taken by the middleware
        self.refused = 0      # not taken within the patience: never sent
        self.confirmed = 0    # published before the last moment every subscriber had acknowledged all
        self.stalled = False  # the last message was refused

    @property
    def unconfirmed(self) -> int:
        return self.published - self.confirmed

    def publish(self, data: bytes, patience: float) -> bool:
        """Hand ``data`` to the middleware.  While the keep-all history is full (a subscriber has
        not acknowledged what it holds) ``publish`` blocks for the middleware's blocking time and
        fails; retried for ``patience`` seconds, then counted as refused -- and, until a message
        is taken again, each next one is tried once (a subscriber that stopped acknowledging does
        not hold the player ``patience`` seconds per message)."""
        patience = 0.0 if self.stalled else patience
        give_up = None
        while True:
            try:
                self.publisher.publish(data)
            except _rclpy.RCLError:
                now = time.monotonic()
                give_up = now + patience if give_up is None else give_up
                if now < give_up and rclpy.ok():
                    continue
                self.refused += 1
                self.stalled = True
                return False
            self.published += 1
            self.stalled = False
            return True

    def confirm(self, timeout: float) -> bool:
        """Whether every matched subscriber acknowledges all published messages within ``timeout``
        seconds (0: whether it has); if so they are confirmed."""
        published = self.published
        if published == self.confirmed:
            return True
        if not self.publisher.wait_for_all_acked(Duration(seconds=max(timeout, 0.0))):
            return False
        self.confirmed = published
        return True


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
        self.ack_timeout = ack_timeout
        self.clock_pub = self.create_publisher(Clock, ri.CLOCK.name, ri.CLOCK.qos) if clock_hz > 0 else None
        self.clock_period = 1.0 / clock_hz if clock_hz > 0 else None
        self.deliveries = {p.name: Delivery(self.create_publisher(message_class(p.topic.type_name), p.name,
                                                                  keep_all(p.topic.qos)))
                           for p in topics}
        self._confirmed_at = 0.0

    def wait_for_subscribers(self, timeout: float, count: int = 1) -> bool:
        """Until every publisher (``/clock``'s too, with ``--clock``) has ``count`` subscribers, at
        most ``timeout`` seconds; whether they all do."""
        publishers = [*(d.publisher for d in self.deliveries.values()),
                      *([self.clock_pub] if self.clock_pub is not None else [])]
        end = time.monotonic() + timeout
        while not all(p.get_subscription_count() >= count for p in publishers):
            if time.monotonic() >= end:
                return False
            time.sleep(0.05)
        return True

    def sleep_until(self, wake: float, log_time: int, rate: float) -> None:
        """Sleep until ``wake`` (``time.monotonic``), when the message of ``log_time`` is due; with
        ``--clock``, tick ``/clock`` every clock period meanwhile, at the bag time of the moment
        (``log_time`` less the wall time left, times ``rate``).  Idle time, at most every
        :data:`CONFIRM_PERIOD` seconds, first notes what every subscriber has acknowledged."""
        if time.monotonic() - self._confirmed_at >= CONFIRM_PERIOD:
            for delivery in self.deliveries.values():
                delivery.confirm(0.0)
            self._confirmed_at = time.monotonic()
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

    def outgoing(self, message) -> bytes | None:
        """The bytes to republish for a recorded message: as recorded (a pre-signing one with an empty
        signature appended); with a keystore re-signed, or ``None`` (counted) when not authentic."""
        data = message.data
        if message.channel.id in self.before_signing:
            data = with_empty_signature(data)
        if self.trust.signer is not None and message.channel.type_name in ALLOWED_SENDERS:
            data = self.trust.resigned(message_class(message.channel.type_name), data, message.topic)
            if data is None:
                self.not_authentic += 1
        return data

    def play(self, rate: float, delay: float) -> "PlayReport":
        """Publish the schedule, then wait for the acknowledgements; what became of the messages."""
        type_names = {p.topic.type_name for p in self.topics}
        messages = (m for m in self.bag.messages(*type_names) if m.topic in self.deliveries)
        time.sleep(delay)
        start = time.monotonic()
        deliveries, patience, clock = self.deliveries, self.ack_timeout, self.clock_pub is not None
        for count, (offset, message) in enumerate(playback_schedule(messages, rate)):
            if start + offset > time.monotonic():
                self.sleep_until(start + offset, message.log_time, rate)
            if count % OK_CHECK_MESSAGES == 0 and not rclpy.ok():
                break
            if clock:
                self.publish_clock(message.log_time)
            data = self.outgoing(message)
            if data is None:
                continue
            if not deliveries[message.topic].publish(data, patience) and not rclpy.ok():
                break
        sent = time.monotonic()
        end = sent + self.ack_timeout
        for delivery in self.deliveries.values():
            delivery.confirm(end - time.monotonic())
        report = PlayReport({name: (d.published, d.refused, d.unconfirmed) for name, d in self.deliveries.items()},
                            sent - start, time.monotonic() - start)
        log = self.get_logger()
        (log.error if report.lost else log.info)(f"{self.bag.path} at rate {rate:g}: {report.describe()}")
        if self.not_authentic:
            log.warning(f"{self.not_authentic} recorded message(s) were not authentic (unsigned or failing their "
                        "tag): not republished")
        if self.bag.losses:
            log.warning(f"{self.bag.path}: {self.bag.damage}")
        return report


class PlayReport(NamedTuple):
    """What :meth:`BagPlayerNode.play` did: per topic ``(published, refused, unconfirmed)``, the
    seconds it took to publish and, with the final wait for acknowledgements, in all."""

    topics: dict[str, tuple[int, int, int]]
    publish_seconds: float
    seconds: float

    @property
    def published(self) -> int:
        return sum(p for p, _, _ in self.topics.values())

    @property
    def refused(self) -> int:
        return sum(r for _, r, _ in self.topics.values())

    @property
    def unconfirmed(self) -> int:
        return sum(u for _, _, u in self.topics.values())

    @property
    def lost(self) -> bool:
        """Whether any message is not known to be delivered."""
        return bool(self.refused or self.unconfirmed)

    def describe(self) -> str:
        rate = self.published / self.publish_seconds if self.publish_seconds > 0 else float("inf")
        said = (f"republished {self.published} messages in {self.publish_seconds:.3f} s ({rate:.0f} msg/s), "
                f"{self.seconds:.3f} s with the acknowledgements; ")
        if not self.lost:
            return said + "all acknowledged"
        parts = [f"{name}: {refused} refused (never sent), {unconfirmed} unconfirmed (not acknowledged by every "
                 "subscriber since the last time all were)" for name, (_, refused, unconfirmed) in self.topics.items()
                 if refused or unconfirmed]
        return said + f"{self.refused + self.unconfirmed} not known to be delivered: " + "; ".join(parts)


def main(args: list[str] | None = None) -> int:
    argv = sys.argv if args is None else args
    options = parse_arguments(remove_ros_args(argv)[1:])
    logger = rclpy.logging.get_logger(NODE_NAME)
    extras = tuple(name for name in EXTRA_TOPICS if getattr(options, name))
    try:
        bag = read_bag(options.bag)
        topics = playable_topics(bag, options.topics, extras)
        if not bag.complete:
            logger.warning(f"{options.bag}: {bag.damage or 'unfinished'}; playing what is readable")
        if not options.rate > 0:
            raise BagError(f"--rate {options.rate:g}: must be positive")
        if not options.clock >= 0:
            raise BagError(f"--clock {options.clock:g}: must be a positive rate in Hz")
        if not options.ack_timeout >= 0:
            raise BagError(f"--ack-timeout {options.ack_timeout:g}: must be 0 or more seconds")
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
    lost = False
    try:
        if options.wait_for_subscribers > 0:
            if node.wait_for_subscribers(options.wait_for_subscribers, options.subscribers):
                logger.info(f"every topic has {options.subscribers} subscriber(s); playing in {options.delay:g} s")
            else:
                logger.warning(f"not every topic has {options.subscribers} subscriber(s) after "
                               f"{options.wait_for_subscribers:g} s; playing anyway")
        lost = node.play(options.rate, options.delay).lost
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 1 if lost else 0


if __name__ == "__main__":
    sys.exit(main())
