"""Run the simulator and classifier nodes as two processes on a private ROS domain; summarise.

Starts simulator and classifier (the same executables as `ros2 run`) with the params files of
config/params (--set overrides go to both as their overrides parameter) on a free ROS domain
limited to this host (the claim holds for the whole run: a node the demo did not start that
joins the domain ends it with an error), starts each episode through the
activeclass/reset_episode service, waits for every target's decision and prints the classified
and correct rates (reached the goal; with the ground truth's value), the outcomes, mean cost and
steps, and the decision latency: observation header stamp (set by the simulator when it
publishes) to action header stamp (set by the classifier when it publishes), in seconds.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from ..core.outcome import Outcome
from ..core.solvers import PLANNER_NAMES
from ..core.summary import summary_text
from ..domains.scenarios import SCENARIOS, config_dir, parse_overrides
from ..nodes.processes import DriverError, NodeProcess, claim_domain, classifier_processes, isolated_environment
from . import CommandError
from .common import add_planner_option_arguments, planner_options, print_json

#: Seconds to wait for both nodes to come up (imports, model, planner warm-up, discovery).
STARTUP_TIMEOUT = 60.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", choices=tuple(SCENARIOS), default="intruder", help="scenario to play")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", default=[],
                   help="override a scenario or task setting in both nodes (repeatable), e.g. --set horizon=4")
    p.add_argument("--true-model", default="", metavar="NAME",
                   help="true model of every target (default: drawn from the prior per target and episode)")
    p.add_argument("--planner", choices=PLANNER_NAMES, default="mcts" if "mcts" in PLANNER_NAMES else "exact",
                   help="classifier planner")
    p.add_argument("--episodes", type=int, default=20, help="number of episodes")
    p.add_argument("--targets", type=int, default=1, help="targets per episode, each with its own true model")
    p.add_argument("--shards", type=int, default=1,
                   help="classifier processes splitting the targets by a stable hash of their ids (default 1)")
    p.add_argument("--samples", "-N", type=int, default=1000, help="planner samples per decision")
    p.add_argument("--deadline", type=float, default=0.1, help="classifier deadline per step, seconds (0: none)")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulator and the planners")
    add_planner_option_arguments(p)
    p.add_argument("--episode-timeout", type=float, default=60.0, help="seconds to wait for an episode's decisions")
    p.add_argument("--domain-id", type=int, default=None,
                   help="ROS domain id, checked free (default: a free one drawn from 1..101)")
    p.add_argument("--json", action="store_true", help="end with one JSON line of the summary")
    p.add_argument("--record", metavar="BAG.mcap", help="record every topic to this MCAP bag (recorder node); "
                                                         "a name without .mcap records a rosbag2 directory")
    p.add_argument("--rerun", metavar="SINK", default="",
                   help="the classifier logs live to rerun: a .rrd path, 'spawn' (a viewer) or a rerun+http:// URL; "
                        "it draws what `activeclass view` draws from the bag")
    p.add_argument("--force", action="store_true", help="replace the --record bag (or --rerun .rrd) if it exists")
    p.add_argument("--keystore", metavar="DIR", default="",
                   help="sign and authenticate every message of the loop with this keystore (activeclass keys init DIR)")


# ------------------------------------------------------------------------------ the run
#: Seconds the demo waits after the recorder appears in the graph: Fast DDS usually matches in
#: ~0.5 s, but a missed initial announcement waits for the next one (every 3 s).
RECORDER_SETTLE_SECONDS = 3.0


def run(args: argparse.Namespace) -> int:
    if args.episodes < 1 or args.targets < 1:
        raise CommandError("--episodes and --targets must be at least 1")
    if args.shards < 1:
        raise CommandError("--shards must be at least 1")
    if args.shards > 1 and args.rerun:
        raise CommandError("--rerun logs one classifier: give it with --shards 1")
    started = time.perf_counter()
    from ..nodes.episode_driver import EpisodeDriver  # rclpy only for this command

    parse_overrides(args.set)  # a malformed --set fails here, not in the nodes
    params = config_dir() / "params"
    common = {"scenario": args.scenario, "seed": args.seed, "overrides": args.set}
    true_model = {"true_model": args.true_model} if args.true_model else {}
    # the first reports go out once the classifiers, this driver and the recorder (if any) are matched
    simulator = {**common, "n_targets": args.targets, "min_subscribers": args.shards + 1 + bool(args.record),
                 **true_model}
    options = planner_options(args, args.planner)
    classifier = {**common, "planner": args.planner, "samples": args.samples, "deadline": float(args.deadline),
                  **options}
    if args.keystore:  # the nodes run in another directory
        from ..trust.keystore import load_public_keys
        identities = load_public_keys(args.keystore)  # a missing or empty keystore fails here, not in the nodes
        shards = [f"classifier_{k}" for k in range(args.shards)] if args.shards > 1 else []
        missing = [name for name in ("simulator", *shards) if name not in identities]
        if missing:  # each shard signs as its node name: one counter sequence per identity
            raise CommandError(f"--keystore {args.keystore} has no key of {', '.join(missing)} "
                               f"(activeclass keys add {args.keystore} NAME)")
        simulator["keystore"] = classifier["keystore"] = str(Path(args.keystore).resolve())
    if args.rerun:
        if args.rerun.endswith(".rrd"):
            from ..files.outputs import check_output
            check_output(args.rerun, force=args.force)
            args.rerun = str(Path(args.rerun).resolve())  # the node runs in another directory
        classifier["rerun"] = args.rerun
    if args.record:  # the recorded metadata describes the classifier's actual settings
        from ..nodes.classifier_params import launch_overrides
        from ..nodes.recorder_node import recorder_parameters
        from ..files.outputs import check_output
        check_output(args.record, force=args.force)  # before any node starts
        run_parameters = {"samples": args.samples, "deadline": float(args.deadline), "episodes": args.episodes,
                          "targets": args.targets, **options, **true_model}
        recorder = recorder_parameters(str(Path(args.record).resolve()), scenario=args.scenario,
                                       overrides=launch_overrides(params / "classifier.yaml", classifier),
                                       planner=args.planner, seed=args.seed, run_parameters=run_parameters,
                                       force=args.force)
    os.environ.update(isolated_environment(0))  # localhost discovery for the probe (its domain is explicit)
    try:
        domain_id, domain_lock = claim_domain(args.domain_id)
    except DriverError as err:
        raise CommandError(str(err)) from None
    ros_env = isolated_environment(domain_id)
    os.environ.update(ros_env)  # this process joins the domain as the episode driver
    with domain_lock, tempfile.TemporaryDirectory(prefix="activeclass-demo-") as log_dir:
        nodes = [
            NodeProcess("simulator_node", params / "simulator.yaml", simulator, {**os.environ, **ros_env},
                        Path(log_dir)),
            *classifier_processes(args.shards, params / "classifier.yaml", classifier, {**os.environ, **ros_env},
                                  Path(log_dir)),
        ]
        if args.record:  # last in the list: stopped last, so it keeps the final decisions
            nodes.append(NodeProcess("recorder_node", params / "recorder.yaml", recorder, {**os.environ, **ros_env},
                                     Path(log_dir)))
        try:
            with EpisodeDriver(domain_id, check_alive=lambda: [n.check_alive() for n in nodes],
                               expected_nodes=tuple(f"/{n.name}" for n in nodes),
                               keystore=simulator.get("keystore", "")) as driver:
                driver.wait_until_ready(STARTUP_TIMEOUT, classifiers=args.shards)
                if args.record:
                    driver.wait_for_recorder(STARTUP_TIMEOUT, RECORDER_SETTLE_SECONDS)
                startup = time.perf_counter() - started
                target_ids = tuple(f"t{k}" for k in range(args.targets))
                log = driver.run_episodes(args.episodes, target_ids, args.episode_timeout)
        except DriverError as err:
            for node in nodes:
                node.stop()
            note = "" if "bag recover" in str(err) else recording_note(args, nodes)  # the recorder said it
            raise CommandError(f"{err}{note}\n"
                               + "\n".join(f"--- {n.name} log:\n{n.tail()}" for n in nodes)) from None
        finally:
            for node in nodes:
                node.stop()
        note = recording_note(args, nodes)
        if note:
            recorder_log = nodes[-1].tail()
            raise CommandError(f"the recording did not finish{note}\n--- recorder log:\n{recorder_log}")
    wall = time.perf_counter() - started
    summary = {"scenario": args.scenario, "planner": args.planner, "samples": args.samples, "options": options,
               "episodes_per_target": args.episodes, "targets": args.targets, "shards": args.shards,
               "domain_id": domain_id,
               **log.summary(wall), "latency_unit": "s", "startup_seconds": startup, "wall_seconds": wall}
    print_summary(summary)
    if args.json:
        print_json(summary)
    return 0 if summary["outcomes"][Outcome.TIMEOUT.name] == 0 else 1


def recording_note(args: argparse.Namespace, nodes: list[NodeProcess]) -> str:
    """``; <partial> holds ...: activeclass bag recover <partial>`` when ``--record`` left no finished
    bag (the recorder died, or failed: disk full), else empty."""
    if not args.record:
        return ""
    recorder, output = nodes[-1], Path(args.record)
    if recorder.process.returncode == 0 and output.exists():
        return ""
    from ..files.outputs import partial_path
    partial = partial_path(output)
    status = recorder.process.returncode
    how = "was killed" if status is not None and status < 0 else f"exited with status {status}"
    if not partial.exists():
        return f" (the recorder {how}; no bag was written)"
    return f" (the recorder {how}); {partial} holds what it wrote: activeclass bag recover {partial}"


def print_summary(s: dict) -> None:
    print(f"{s['scenario']}: {s['episodes_per_target']} episodes x {s['targets']} target(s), planner {s['planner']}"
          + ("" if s['planner'] in ("exact", "heuristic") else f" ({s['samples']} samples)")
          + (f", {s['shards']} classifier shards" if s["shards"] > 1 else "") + f", ROS domain {s['domain_id']}")
    print("\n".join(summary_text(s, "observation stamp -> action stamp")))
    print(f"  wall time       {s['wall_seconds']:.1f} s (start-up {s['startup_seconds']:.1f} s)", flush=True)
