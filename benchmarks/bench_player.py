"""Bag player benchmark; prints one JSON line.

Two plays, each on its own ROS domain (localhost only), with a subscriber that keeps up: the
delivery check (``activeclass_ros.nodes.delivery_check``, a separate process: reliable,
keep-all, a take loop), which compares what it got with the bag byte for byte:

* ``--rate inf`` of a bag of ``--messages`` messages (the episodes of bags/intruder.mcap
  repeated, :mod:`large_bags`): the player's publishing rate (messages / seconds from the first
  to the last publish), the subscriber's arrival rate (first to last arrival), the seconds
  until every message was acknowledged, and the losses either side counted;
* ``--rate 10`` of a bag of ``--rate-messages`` messages spread over 20 s of log time: the
  seconds from the first to the last publish (the bag's 20 s divided by 10) and the wall time
  of the whole play with the final acknowledgements.

Targets (issue 23): at least 20,000 msg/s at ``--rate inf`` (published and arrived, nothing
lost); a 20 s bag at rate 10 in about 2 s (``rate10_publish_seconds`` within 10 % of 2).

Usage: benchmarks/bench_player.py [--messages 50000] [--rate-messages 10000]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from large_bags import repeated_bag

ROOT = Path(__file__).resolve().parents[1]
TARGETS = {"inf_messages_per_second_min": 20000, "rate10_publish_seconds": 2.0, "rate10_tolerance": 0.1}


def play(bag_path: Path, rate: float) -> dict:
    """Play ``bag_path`` at ``rate`` in this process to a delivery check in another; both results."""
    import rclpy

    from activeclass_ros.bag import read_bag
    from activeclass_ros.nodes.bag_player_node import BagPlayerNode, playable_topics

    os.environ.update(ROS_DOMAIN_ID=str(random.randint(1, 200)), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    check = subprocess.Popen([sys.executable, "-m", "activeclass_ros.nodes.delivery_check", str(bag_path),
                              "--idle", "5"], stdout=subprocess.PIPE, text=True, cwd=ROOT)
    assert check.stdout.readline().strip() == "READY"
    bag = read_bag(bag_path)
    rclpy.init()
    node = BagPlayerNode(bag, playable_topics(bag, None))
    try:
        if not node.wait_for_subscribers(30.0):
            raise SystemExit("the delivery check never subscribed")
        started = time.monotonic()
        report = node.play(rate, 0.5)
        wall = time.monotonic() - started - 0.5
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    received = json.loads(check.communicate(timeout=180)[0].strip().splitlines()[-1])
    return {"messages": report.published, "publish_seconds": report.publish_seconds,
            "published_per_second": report.published / report.publish_seconds,
            "acknowledged_after_seconds": report.seconds, "wall_seconds": wall,
            "refused": report.refused, "unconfirmed": report.unconfirmed,
            "subscriber_arrival_seconds": received["arrival_seconds"],
            "subscriber_per_second": received["messages_per_second"], "subscriber_received": received["received"],
            "subscriber_lost": received["lost"], "subscriber_unexpected": received["unexpected"],
            "subscriber_in_order": received["in_order"]}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--messages", type=int, default=50000, help="messages of the --rate inf bag")
    p.add_argument("--rate-messages", type=int, default=10000, help="messages of the 20 s bag played at rate 10")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        fast, timed = Path(tmp) / "fast.mcap", Path(tmp) / "timed.mcap"
        repeated_bag(ROOT / "bags" / "intruder.mcap", fast, args.messages)
        repeated_bag(ROOT / "bags" / "intruder.mcap", timed, args.rate_messages, seconds=20.0)
        inf, rate10 = play(fast, float("inf")), play(timed, 10.0)
    low, high = (TARGETS["rate10_publish_seconds"] * (1 + s * TARGETS["rate10_tolerance"]) for s in (-1, 1))
    print(json.dumps({
        "load_average": os.getloadavg()[0], "cpus": os.cpu_count(),
        "inf": inf, "rate10_20s_bag": rate10, "targets": TARGETS,
        "inf_target_met": min(inf["published_per_second"], inf["subscriber_per_second"] or 0)
        >= TARGETS["inf_messages_per_second_min"] and inf["subscriber_lost"] == 0,
        "rate10_target_met": low <= rate10["publish_seconds"] <= high and rate10["subscriber_lost"] == 0,
    }))


if __name__ == "__main__":
    main()
