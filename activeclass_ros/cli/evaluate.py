"""Closed-loop evaluation: classified and correct rates (90% CI), outcomes, costs, steps, latency.

Runs --episodes independent episodes with the true model drawn from the prior (or fixed with
--true-model), replanning at every step; the same --seed gives the same result for any --jobs
or --scheduler (docs/scale-out.md).  --out FILE streams one JSON line per finished episode;
--resume continues such a file.  Ctrl-C prints the completed part, marked interrupted.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..scaleout.evaluate import evaluate
from ..core.solvers import PlannerSettings
from ..core.summary import summary_text
from ..scaleout.cluster import Cluster
from ..scaleout.engine import Interrupted
from ..scaleout.jobs import BATCH
from .common import (add_planner_arguments, add_problem_arguments, add_scaleout_arguments, episode_runner,
                     planner_options, print_json, problem_from_args)


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_problem_arguments(p)
    add_planner_arguments(p)
    p.add_argument("--episodes", "-K", type=int, default=1000, help="number of episodes")
    p.add_argument("--true-model", metavar="NAME", help="fix the true model (default: drawn from the prior)")
    p.add_argument("--json", action="store_true", help="print one JSON line (and no progress bar)")
    p.add_argument("--batch", type=int, default=BATCH,
                   help=f"episodes per block, each with a fresh planner (default {BATCH}; part of the result)")
    p.add_argument("--out", type=Path, metavar="FILE", help="results file: one JSON line per finished episode")
    add_scaleout_arguments(p, force_help="replace an existing --out file")


def run(args: argparse.Namespace) -> int:
    problem = problem_from_args(args)
    true_model = None
    if args.true_model is not None:
        if args.true_model not in problem.model_names:
            raise ValueError(f"--true-model {args.true_model!r}: unknown model "
                             f"(models: {', '.join(problem.model_names)})")
        true_model = problem.model_names.index(args.true_model)
    options = planner_options(args)
    identity = {"model": args.model, "set": args.set, "horizon": problem.horizon, "cost_bound": problem.cost_bound}
    status = 0
    with Cluster(args.jobs, args.scheduler) as cluster, \
            episode_runner(cluster, args.out, args, progress=False if args.json else None) as runner:
        try:
            summary = evaluate(problem, PlannerSettings(args.solver, samples=args.samples, time_limit=args.time_limit, **options), episodes=args.episodes, seed=args.seed, true_model=true_model, runner=runner, identity=identity, batch=args.batch)
        except Interrupted as stop:
            summary, status = stop.summary, 130
    record = {"model": problem.name, "solver": args.solver,
              "samples": None if args.solver == "exact" else args.samples, "options": options, "seed": args.seed,
              "batch": args.batch, "jobs": args.jobs, "scheduler": args.scheduler, "true_model": args.true_model,
              "horizon": problem.horizon, "cost_bound": problem.cost_bound, "planned_episodes": args.episodes,
              "interrupted": bool(status), "out": None if args.out is None else str(args.out), **summary}
    if args.json:
        print_json(record)
    else:
        print(f"{problem.name}: {summary['episodes']} episodes"
              + (f" of {args.episodes} (INTERRUPTED)" if status else "") + f", planner {args.solver}"
              + ("" if args.solver == "exact" else f" ({args.samples} samples)")
              + f", H={problem.horizon}, D={problem.cost_bound:g}, seed {args.seed}")
        print("\n".join(summary_text(summary)))
        print(f"  wall time       {summary['seconds']:.1f} s", flush=True)
    return status
