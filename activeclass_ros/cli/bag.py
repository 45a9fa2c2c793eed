"""Inspect a recorded bag (info) or rewrite a damaged or unfinished one as a complete bag (recover).

`activeclass bag info BAG` prints the topics, message counts, duration, state and run metadata,
from the bag's summary when it has one (--verify also reads every chunk); `activeclass bag
recover BAG [-o OUT] [--force]` writes everything readable as a complete bag (default OUT:
BAG.recovered.mcap; a name without .mcap: a rosbag2 directory).  BAG is an .mcap file or a
rosbag2 directory.  Exit status: 0 nothing lost (at most the summary or footer was missing),
1 data was lost (info: listed; recover: OUT written with the rest, the losses listed and
recorded in its metadata), 2 error (nothing written), 3 internal error.  Topics of other
encodings (protobuf, no schema, a ros2msg schema lacking a type) are listed as foreign; recover
copies them as they are.  `bag info --verify --keystore DIR` also checks the authentication tag
of every activeclass message against the keystore's public keys and lists the unsigned and
failing ones (exit status 1 if there is any: the recording is not authentic).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import EXIT_DATA_LOST, EXIT_OK


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="bag_command", required=True, metavar="ACTION")
    info = sub.add_parser("info", help="topics, counts, duration, state and run metadata of a bag")
    info.add_argument("bag", help="the .mcap file or rosbag2 directory")
    info.add_argument("--verify", action="store_true",
                      help="read every chunk (finds corruption a finished file's summary cannot show)")
    info.add_argument("--keystore", metavar="DIR",
                      help="check every message's authentication tag with this keystore's public keys "
                           "(exit status 1 if one is unsigned or fails)")
    info.add_argument("--json", action="store_true", help="print one JSON line")
    recover = sub.add_parser("recover", help="rewrite a damaged or unfinished bag as a complete one")
    recover.add_argument("bag", help="the .mcap file or rosbag2 directory")
    recover.add_argument("--output", "-o", help="where to write (default: BAG.recovered.mcap); "
                                                "a name without .mcap is a rosbag2 directory")
    recover.add_argument("--force", action="store_true", help="replace OUTPUT if it exists")
    recover.add_argument("--json", action="store_true", help="print one JSON line")


def run(args: argparse.Namespace) -> int:
    from ..bag.metadata import RUN_RECORD, recorded_gaps  # mcap and rosbags only for this command
    from ..bag.reader import read_bag
    from ..bag.recovery import bag_summary, default_recovery_path, recover_bag
    from ..bag.writer import is_directory_form
    from ..files.outputs import check_output, safe_output

    if args.bag_command == "recover":
        output = Path(args.output) if args.output else default_recovery_path(Path(args.bag))
        check_output(output, inputs=[args.bag], force=args.force)  # before reading anything
        bag = read_bag(args.bag)
        with safe_output(output, inputs=[args.bag], force=args.force,
                         directory=is_directory_form(output)) as temporary:
            result = recover_bag(bag, temporary, file_stem=output.name)
        for topic, why in result.unhashed.items():
            print(f"warning: {topic}: copied without a topic_type_hash ({why})", file=sys.stderr)
        if args.json:
            from .common import print_json  # it imports the planner stack: only for --json
            print_json({"source": str(result.source), "output": str(output), "messages": result.messages,
                        "lost_data": result.lost_data, "losses": [loss.to_json() for loss in result.losses]})
        else:
            state = "nothing lost" if not result.losses else "; ".join(loss.describe() for loss in result.losses)
            print(f"{output}: {result.messages} messages recovered from {result.source} ({state})")
        return EXIT_DATA_LOST if result.lost_data else EXIT_OK
    bag = read_bag(args.bag)
    summary = bag_summary(bag, verify=args.verify)
    status = EXIT_DATA_LOST if bag.lost_data else EXIT_OK
    authenticity = None
    if args.keystore:
        from ..bag.authenticity import verify_bag
        from ..trust.keystore import load_public_keys
        authenticity = verify_bag(bag, load_public_keys(args.keystore))
        summary["authenticity"] = authenticity.to_json()
    if authenticity is not None and not authenticity.authentic:
        status = EXIT_DATA_LOST  # the recording cannot be trusted
    if args.json:
        from .common import print_json
        print_json(summary)
        return status
    if summary["complete"]:
        state = "complete" + (", every chunk verified" if args.verify else " (summary read; --verify reads the chunks)")
    elif bag.lost_data:
        state = "DAMAGED: data lost (activeclass bag recover keeps the rest)"
    else:
        state = "INCOMPLETE, nothing lost (activeclass bag recover)"
    gaps = recorded_gaps(summary["metadata"])
    if gaps:  # the file may be whole, the recording is not
        state = f"{'complete' if summary['complete'] else 'INCOMPLETE'} file, but the recording has gaps: {gaps}"
        status = EXIT_DATA_LOST
    print(f"{summary['path']}: {summary['messages']} messages over {summary['duration_s']:.3f} s, {state}")
    for loss in bag.losses:
        print(f"  {loss.describe()}")
    width = max((len(t["topic"]) for t in summary["topics"]), default=0)
    for topic in summary["topics"]:
        foreign = f"  (foreign: {topic['foreign']})" if topic["foreign"] else ""
        print(f"  {topic['topic']:<{width}}  {topic['messages']:>7}  {topic['type'] or '(no schema)'}{foreign}")
    run_record = summary["metadata"].get(RUN_RECORD)
    if run_record:
        for key in ("scenario", "model", "planner", "seed", "overrides", "parameters", "package_version",
                    "ros_distro", "bag_format", "created"):
            print(f"  {key}: {run_record.get(key, '')}")
    else:
        print(f"  (no {RUN_RECORD} metadata: not recorded by activeclass)", file=sys.stderr)
    if authenticity is not None:
        print_authenticity(authenticity, args.keystore)
    return status


def print_authenticity(result, keystore: str) -> None:
    """The tag check of ``bag info --keystore``: a line per topic, then the first rejections."""
    verdict = ("every message authentic" if result.authentic
               else f"{result.rejected_count()} message(s) NOT authentic (unsigned or failing)")
    print(f"  authentication ({keystore}): {sum(result.verified.values())} verified, {verdict}")
    for topic in sorted(set(result.verified) | set(result.rejected)):
        rejected = "; ".join(f"{n} {reason.value}" for reason, n in sorted(result.rejected.get(topic, {}).items(),
                                                                           key=lambda item: item[0].name))
        print(f"    {topic}: {result.verified[topic]} verified" + (f", {rejected}" if rejected else ""))
    for example in result.examples:
        print(f"    rejected: {example['topic']} at {example['log_time']} from "
              f"{example['sender'] or '(unsigned)'}: {example['reason']}")

