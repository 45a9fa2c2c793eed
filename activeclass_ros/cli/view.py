"""Convert a recorded bag to a rerun recording and show it (or write it as .rrd).

The map (obstacles, sensitive zone, hiding cell) comes from the bag's own metadata; the
target's (and UAV's) trajectory, the belief in every class with its threshold, the current
belief as bars and the actions and decisions as a text log share the recording's time line;
the medical example shows stage and treatment timelines instead of a map.  With a display
the viewer opens; without one (or with --rrd) the recording is written to a file to open
later with `rerun FILE.rrd`.  --screenshot renders it headless to a PNG.  A damaged bag is
shown as far as it is readable: what was lost is said on stderr and the exit status is 1;
foreign topics are passed over (named on stderr).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from . import EXIT_DATA_LOST, EXIT_OK, CommandError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bag", help="the .mcap file or rosbag2 directory")
    p.add_argument("--rrd", metavar="OUT.rrd", help="write the recording here instead of opening the viewer")
    p.add_argument("--screenshot", metavar="OUT.png", help="also render the recording headless to a PNG")
    p.add_argument("--force", action="store_true", help="replace OUT.rrd / OUT.png if they exist")
    p.add_argument("--episode", type=int, metavar="K",
                   help="episode the belief plots open on, zoomed (default: the last; the whole run is one tab away)")
    p.add_argument("--at", type=float, metavar="SECONDS",
                   help="time cursor of the screenshot: seconds after the first message "
                        "(default: the end of the episode shown)")


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def run(args: argparse.Namespace) -> int:
    from ..bag.reader import read_bag  # rerun only for this command
    from ..viz.convert import bag_to_rrd, log_bag, new_recording, viewable_problem
    from ..viz.screenshot import screenshot_rrd
    from ..viz.viewer import ViewerUnavailable, spawn_viewer
    from ..files.outputs import check_output, safe_output

    rrd = args.rrd or (None if has_display() and not args.screenshot else str(Path(args.bag).with_suffix(".rrd")))
    for output in (rrd, args.screenshot):  # refused before anything is read or written
        if output is not None:
            check_output(output, inputs=[args.bag], force=args.force)
    bag = read_bag(args.bag)
    if not bag.complete:
        print(f"note: {bag.path}: {bag.damage or 'unfinished'}; showing what is readable", file=sys.stderr)
    if bag.foreign_note():
        print(f"note: {bag.path}: {bag.foreign_note()}", file=sys.stderr)
    found_before = len(bag.losses)
    if rrd is None:
        problem = viewable_problem(bag)  # a bad bag fails before a viewer opens
        recording = new_recording(bag)
        try:
            recording.connect_grpc(spawn_viewer())  # a viewer on 127.0.0.1 only (rerun's spawn() binds all)
        except ViewerUnavailable as err:
            raise CommandError(f"no viewer: {err}; write a file with --rrd instead") from None
        result = log_bag(bag, recording, problem, args.episode)
        recording.flush()
        print(f"{bag.path}: {result.messages} messages of {result.targets} target(s) sent to the viewer")
        return _report_losses(bag, found_before)
    with safe_output(rrd, inputs=[args.bag], force=args.force) as temporary:
        result = bag_to_rrd(bag, temporary, args.episode)
    print(f"{rrd}: {result.messages} messages of {result.targets} target(s)"
          + ("" if args.rrd or args.screenshot else " (no display: open it with `rerun " + rrd + "`)"))
    status = _report_losses(bag, found_before)
    if args.screenshot:
        try:
            span = bag.time_span()
            if args.at is not None and span is not None:
                at_ns = span[0] + int(args.at * 1e9)
            else:  # the end of the episode the blueprint opens on
                at_ns = None if result.shown_episode is None else result.layout.episodes[result.shown_episode].end
            with safe_output(args.screenshot, inputs=[args.bag, rrd], force=args.force) as temporary:
                screenshot_rrd(rrd, temporary, at_ns=at_ns)
            print(f"{args.screenshot}: screenshot")
        except ViewerUnavailable as err:
            raise CommandError(f"--screenshot: {err}") from None
    return status


def _report_losses(bag, found_before: int) -> int:
    """Say what reading the chunks found lost (a finished file's summary cannot show it); the exit status."""
    for loss in bag.losses[found_before:]:
        print(f"note: {bag.path}: {loss.describe()}; shown without it", file=sys.stderr)
    return EXIT_DATA_LOST if bag.lost_data else EXIT_OK
