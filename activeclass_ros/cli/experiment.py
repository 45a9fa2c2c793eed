"""Reproduce one of the paper's experiments: JSON and PNG files under docs/results/.

Names: medical (Table 2, mu* vs H), intruder (Section 5.2), wildlife (Section 5.3),
episodes (one episode per domain drawn step by step), convergence (sampled estimates
against mu* as the budget grows), or all.  --quick runs a small version
of every code path in seconds (not the published numbers), into build/quick-results/ unless
--out says otherwise.  Existing results are never replaced without --force.

The episodes of intruder (closed loop) and wildlife run on --jobs local worker processes or
a --scheduler (docs/scale-out.md) and stream to NAME.episodes.jsonl in the output folder;
--resume continues an interrupted run from it.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

from ..experiments import EXPERIMENTS, check_outputs, run_experiment
from ..experiments.common import ExperimentOptions
from ..scaleout.cluster import Cluster
from ..scaleout.engine import Interrupted
from .common import add_scaleout_arguments, episode_runner, print_json
from ..files.outputs import check_output

#: Default output folder: docs/results/ of the source tree (the committed full runs).
RESULTS = Path(__file__).resolve().parents[2] / "docs" / "results"
#: Default output folder of --quick runs: throw-away figures, never over the committed ones.
QUICK_RESULTS = Path(__file__).resolve().parents[2] / "build" / "quick-results"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", choices=[*EXPERIMENTS, "all"], help="experiment to run")
    p.add_argument("--out", type=Path, default=None,
                   help=f"output folder (default {RESULTS}; with --quick {QUICK_RESULTS})")
    p.add_argument("--quick", action="store_true", help="small settings: checks the code path, not the numbers")
    p.add_argument("--seed", type=int, default=0, help="base random seed")
    p.add_argument("--no-progress", action="store_true", help="never show progress bars")
    add_scaleout_arguments(p, force_help="replace existing results (and episode files) in the output folder")


def episodes_file(out: Path, name: str) -> Path:
    """Where experiment ``name`` streams its finished episodes."""
    return out / f"{name}.episodes.jsonl"


def run(args: argparse.Namespace) -> int:
    out = args.out if args.out is not None else QUICK_RESULTS if args.quick else RESULTS
    options = ExperimentOptions(out_dir=out, quick=args.quick, seed=args.seed,
                                progress=False if args.no_progress else None, force=args.force)
    names = list(EXPERIMENTS) if args.name == "all" else [args.name]
    for name in names:  # refuse before anything runs
        check_outputs(name, options)
        if not args.resume:
            check_output(episodes_file(out, name), force=args.force)
    with Cluster(args.jobs, args.scheduler) as cluster:
        for name in names:
            start = time.perf_counter()
            log = episodes_file(out, name)
            with episode_runner(cluster, log, args, progress=options.progress) as runner:
                try:
                    record = run_experiment(name, replace(options, runner=runner))
                except Interrupted as stop:
                    print_json({"experiment": name, "interrupted": True, "out": str(out),
                                "episodes_done": len(stop.done.all()), "episodes_file": str(log),
                                "seconds": time.perf_counter() - start})
                    return 130
            print_json({"experiment": name, "out": str(out), "files": record["files"],
                        "episodes_file": str(log) if log.exists() else None,
                        "seconds": time.perf_counter() - start})
    return 0
