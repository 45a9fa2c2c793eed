"""Re-classify a recorded bag offline and report where it agrees with the recording.

Feeds the bag's observations to the belief and planner (the classifier node's own tracker),
with the problem rebuilt from the bag's metadata.  By default the recorded planner, seed,
samples and deadline are used, and the replay should be identical; give --planner, --seed,
--samples, --deadline or --set (thresholds.<value>=..., horizon=..., any scenario key) to
see what another setting would have done with the same data.  Exit status: 0, or with
--check 4 when the replay differs from the recording; 1 when part of the bag could not be read
(said on stderr: only the rest was replayed); 2 bad input.
"""

from __future__ import annotations

import argparse
import sys

from ..core.solvers import PLANNER_NAMES, PlannerSettings
from ..domains.scenarios import parse_overrides
from . import EXIT_DATA_LOST, EXIT_DIFFERS, EXIT_OK
from .common import add_planner_option_arguments, planner_options, print_json


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bag", help="the .mcap file or rosbag2 directory")
    p.add_argument("--planner", choices=PLANNER_NAMES, help="planner (default: the recorded one)")
    p.add_argument("--samples", "-N", type=int, help="planner samples per decision (default: recorded)")
    p.add_argument("--seed", type=int, help="planner seed (default: recorded)")
    p.add_argument("--deadline", type=float, help="seconds per step, 0: none (default: recorded)")
    add_planner_option_arguments(p)  # each defaults to the recorded value
    p.add_argument("--set", action="append", metavar="KEY=VALUE", default=[],
                   help="override a scenario or task setting (repeatable), e.g. --set thresholds.human=0.8")
    p.add_argument("--json", action="store_true", help="print one JSON line")
    p.add_argument("--check", action="store_true", help="exit with status 4 unless the replay is identical")
    p.add_argument("--keystore", metavar="DIR",
                   help="check the observations' authentication tags first and say how many are not authentic")


def run(args: argparse.Namespace) -> int:
    from ..bag.reader import read_bag  # the bag and planner stack only for this command
    from ..bag.replay import recorded_parameters, replay_bag

    bag = read_bag(args.bag)
    values = recorded_parameters(bag)
    values.update({k: getattr(args, k) for k in ("planner", "samples", "seed", "deadline") if getattr(args, k) is not None})
    values.update(planner_options(args, values["planner"]))
    settings = PlannerSettings.from_parameters(values)
    report = replay_bag(bag, settings, parse_overrides(args.set))
    provenance = observation_provenance(bag, args.keystore)
    print(f"note: {provenance['note']}", file=sys.stderr)
    if args.json:
        print_json({"bag": str(bag.path), "complete": bag.complete, "lost_data": bag.lost_data,
                    "losses": [loss.to_json() for loss in bag.losses], "foreign_topics": bag.foreign_topics(),
                    **report.to_json(), "observations_verified": provenance["verified"],
                    "observations_unverified": provenance["unverified"]})
    else:
        print_report(str(bag.path), bag.run.scenario, bag.damage, report, bag.foreign_note())
    if args.check and not report.identical:
        return EXIT_DIFFERS
    return EXIT_DATA_LOST if bag.lost_data else EXIT_OK


def observation_provenance(bag, keystore: str | None) -> dict:
    """How many of the replayed observations are authentic (all unverified without a keystore)."""
    from ..bag.authenticity import verify_bag
    from ..online.interface import OBSERVATION_TYPE

    topics = {c.topic for c in bag.channels.values() if c.type_name == OBSERVATION_TYPE}
    total = sum(n for topic, n in bag.topic_counts().items() if topic in topics)
    if not keystore:
        return {"verified": None, "unverified": total,
                "note": f"re-classifying {total} unverified observation(s) (--keystore DIR checks their tags)"}
    from ..trust.keystore import load_public_keys
    result = verify_bag(bag, load_public_keys(keystore), (OBSERVATION_TYPE,))
    verified, unverified = sum(result.verified.values()), result.rejected_count()
    note = (f"all {verified} observation(s) authentic" if not unverified else
            f"re-classifying {unverified} UNVERIFIED observation(s) (unsigned or failing their tag; "
            f"{verified} authentic): `bag info --verify --keystore` lists them")
    return {"verified": verified, "unverified": unverified, "note": note}


def print_report(path: str, scenario: str, damage: str, report, foreign: str = "") -> None:
    s, r, c = report.settings, report.recorded_settings, report.counts()

    def describe(x) -> str:
        options = "".join(f", {k} {v}" for k, v in x.options.items())
        return f"{x.planner} (seed {x.seed}, {x.samples} samples, deadline {x.time_limit or 0:g} s{options})"

    print(f"{path}: {scenario}, recorded with {describe(r)}")
    print(f"  replayed with {describe(s)}" + (f", --set {report.overrides}" if report.overrides else ""))
    if damage:
        print(f"note: {path}: {damage}; replayed what is readable", file=sys.stderr)
    if foreign:
        print(f"note: {path}: {foreign}", file=sys.stderr)
    print(f"  decisions  {c['decisions_agree']}/{c['decisions']} agree")
    print(f"  actions    {c['actions_agree']}/{c['actions']} agree")
    print(f"  beliefs    {c['beliefs_agree']}/{c['beliefs']} agree (max |difference| {c['max_belief_difference']:.3g})")
    if c["cut_short"]:
        print(f"  searches   {c['cut_short']}/{c['actions']} ran another number of simulations than recorded "
              f"(cut short by the {r.time_limit or 0:g} s deadline; --deadline 0 replays the sample budget alone)")
    differences = report.differences()
    print("  identical to the recording" if report.identical else f"  {len(differences)} differences:")
    for line in differences[:20]:
        print(f"    {line}")
    if len(differences) > 20:
        print(f"    ... and {len(differences) - 20} more (--json lists all)")
