"""Delivery check: subscribes to a bag's topics and says exactly which of its messages arrived.

``delivery_check BAG [--topics T ...] [--markers] [--diagnostics] [--idle S] [--timeout S]``
subscribes (reliable, keep-all, so nothing it acknowledged is dropped unseen) to the topics the
bag player would republish, takes every message as it comes (serialized, no decode: a loop
over the subscriptions, not an executor, so it keeps up with the player at any rate), and ends
``--idle`` seconds after the last message (or ``--timeout`` seconds after it started).  It then
compares, per topic, what it received with the bag's messages of that topic, byte for byte
(up to the zero padding the middleware adds to a multiple of 4 bytes):
``lost`` (in the bag, never received), ``unexpected`` (received, not in the bag, or more often
than there), ``in_order`` (the received sequence is the bag's), and prints one JSON line with
them and the arrival rate (messages / seconds from the first to the last arrival).  Exit
status 0 when nothing was lost or unexpected and everything came in order, 1 otherwise, 2 for
a bad bag.  The player's own count (``bag_player``) says what the middleware acknowledged;
this says what a subscriber's application got.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter

import rclpy
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args

from ..bag.errors import BagError
from ..bag.reader import read_bag
from .bag_player_node import EXTRA_TOPICS, playable_topics
from .recorder_node import message_class

NODE_NAME = "delivery_check"
#: Seconds slept when no subscription has a message.
POLL_SECONDS = 0.0005
#: Subscriber QoS: reliable and keep-all (a full history withholds acknowledgements instead of
#: dropping what was acknowledged), volatile (it matches a latched publisher too).
CHECK_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def parse_arguments(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="delivery_check", description=__doc__.splitlines()[0])
    p.add_argument("bag", help="the .mcap file or rosbag2 directory being played")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these recorded topics (as the player's)")
    p.add_argument("--markers", action="store_true", help="the markers too (as the player's --markers)")
    p.add_argument("--diagnostics", action="store_true", help="/diagnostics too (as the player's --diagnostics)")
    p.add_argument("--idle", type=float, default=5.0, metavar="SECONDS",
                   help="end this long after the last message (default 5)")
    p.add_argument("--timeout", type=float, default=120.0, metavar="SECONDS",
                   help="end this long after the start at the latest (default 120)")
    return p.parse_args(argv)


def padded(data: bytes) -> bytes:
    """A serialized message as the middleware delivers it: zero-padded to a multiple of 4 bytes
    (a bag's CDR, e.g. one rosbags wrote, may end unpadded)."""
    return bytes(data) + b"\0" * (-len(data) % 4)


def compare(expected: list[bytes], received: list[bytes]) -> dict:
    """``lost``, ``unexpected`` and ``in_order`` of one topic's ``received`` payloads against the bag's."""
    want, got = Counter(expected), Counter(received)
    return {"expected": len(expected), "received": len(received), "lost": sum((want - got).values()),
            "unexpected": sum((got - want).values()), "in_order": received == expected}


def main(args: list[str] | None = None) -> int:
    argv = sys.argv if args is None else args
    options = parse_arguments(remove_ros_args(argv)[1:])
    extras = tuple(name for name in EXTRA_TOPICS if getattr(options, name))
    try:
        bag = read_bag(options.bag)
        topics = playable_topics(bag, options.topics, extras)
    except (BagError, OSError) as err:
        print(f"delivery_check: {err}", file=sys.stderr)
        return 2
    expected: dict[str, list[bytes]] = {p.name: [] for p in topics}
    for message in bag.messages(*{p.topic.type_name for p in topics}):
        if message.topic in expected:
            expected[message.topic].append(padded(message.data))
    rclpy.init(args=argv)
    node = rclpy.create_node(NODE_NAME)
    subscriptions = {p.name: node.create_subscription(message_class(p.topic.type_name), p.name, lambda _: None,
                                                       CHECK_QOS, raw=True) for p in topics}
    received: dict[str, list[bytes]] = {name: [] for name in subscriptions}
    print("READY", flush=True)
    started = time.monotonic()
    first = last = None
    try:
        while True:
            now = time.monotonic()
            took = 0
            for name, subscription in subscriptions.items():
                with subscription.handle:
                    while (taken := subscription.handle.take_message(subscription.msg_type, True)) is not None:
                        received[name].append(padded(taken[0]))
                        took += 1
            if took:
                last = now
                first = now if first is None else first
            elif (last is not None and now - last > options.idle) or now - started > options.timeout:
                break
            else:
                time.sleep(POLL_SECONDS)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    results = {name: compare(expected[name], received[name]) for name in subscriptions}
    count = sum(len(r) for r in received.values())
    span = (last - first) if first is not None else 0.0
    print(json.dumps({"topics": results, "received": count, "lost": sum(r["lost"] for r in results.values()),
                      "unexpected": sum(r["unexpected"] for r in results.values()),
                      "in_order": all(r["in_order"] for r in results.values()), "arrival_seconds": span,
                      "messages_per_second": count / span if span > 0 else None}), flush=True)
    clean = all(r["lost"] == 0 and r["unexpected"] == 0 and r["in_order"] for r in results.values())
    return 0 if clean else 1


if __name__ == "__main__":
    sys.exit(main())
