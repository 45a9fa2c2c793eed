"""Inspect a recorded bag (info) or complete a truncated one (recover).

`activeclass bag info BAG` prints the topics, message counts, duration and run metadata;
`activeclass bag recover BAG [-o OUT]` rewrites what a killed recorder left as a complete
MCAP file (default OUT: BAG with suffix .recovered.mcap) that every ROS 2 tool reads.
"""

from __future__ import annotations

import argparse

from .common import print_json


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="bag_command", required=True, metavar="ACTION")
    info = sub.add_parser("info", help="topics, counts, duration and run metadata of a bag")
    info.add_argument("bag", help="the .mcap file")
    info.add_argument("--json", action="store_true", help="print one JSON line")
    recover = sub.add_parser("recover", help="rewrite a truncated bag as a complete one")
    recover.add_argument("bag", help="the .mcap file a killed recorder left")
    recover.add_argument("--output", "-o", help="where to write (default: BAG.recovered.mcap)")


def run(args: argparse.Namespace) -> int:
    from ..bag.metadata import RUN_RECORD  # mcap and rosbags only for this command
    from ..bag.reader import read_bag
    from ..bag.recovery import bag_summary, recover_bag

    if args.bag_command == "recover":
        result = recover_bag(args.bag, args.output)
        state = f"was damaged: {result.damage}" if result.damage else "was already complete"
        print(f"{result.output}: {result.messages} messages recovered ({result.source} {state})")
        return 0
    summary = bag_summary(read_bag(args.bag))
    if args.json:
        print_json(summary)
        return 0
    state = "complete" if summary["complete"] else f"INCOMPLETE: {summary['damage']} (activeclass bag recover)"
    print(f"{summary['path']}: {summary['messages']} messages over {summary['duration_s']:.3f} s, {state}")
    width = max((len(t["topic"]) for t in summary["topics"]), default=0)
    for topic in summary["topics"]:
        print(f"  {topic['topic']:<{width}}  {topic['messages']:>7}  {topic['type']}")
    run_record = summary["metadata"].get(RUN_RECORD)
    if run_record:
        for key in ("scenario", "model", "planner", "seed", "overrides", "parameters", "package_version",
                    "bag_format", "created"):
            print(f"  {key}: {run_record.get(key, '')}")
    else:
        print(f"  (no {RUN_RECORD} metadata: not recorded by activeclass)")
    return 0
