"""Reproduce one of the paper's experiments: JSON and PNG files under docs/results/.

Names: medical (Table 2, mu* vs H), intruder (Section 5.2), wildlife (Section 5.3),
episodes (one episode per domain drawn step by step), or all.  --quick runs a small version
of every code path in seconds (not the published numbers).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ..experiments import EXPERIMENTS, run_experiment
from ..experiments.common import ExperimentOptions
from .common import print_json

#: Default output folder: docs/results/ of the source tree.
RESULTS = Path(__file__).resolve().parents[2] / "docs" / "results"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", choices=[*EXPERIMENTS, "all"], help="experiment to run")
    p.add_argument("--out", type=Path, default=RESULTS, help=f"output folder (default {RESULTS})")
    p.add_argument("--quick", action="store_true", help="small settings: checks the code path, not the numbers")
    p.add_argument("--seed", type=int, default=0, help="base random seed")
    p.add_argument("--no-progress", action="store_true", help="never show progress bars")


def run(args: argparse.Namespace) -> int:
    options = ExperimentOptions(out_dir=args.out, quick=args.quick, seed=args.seed,
                                progress=False if args.no_progress else None)
    for name in EXPERIMENTS if args.name == "all" else [args.name]:
        start = time.perf_counter()
        record = run_experiment(name, options)
        print_json({"experiment": name, "out": str(args.out), "files": record["files"],
                    "seconds": time.perf_counter() - start})
    return 0
