"""Closed-loop evaluation: classified and correct rates (90% CI), outcomes, costs, steps, latency.

Runs --episodes independent episodes with the true model drawn from the prior (or fixed with
--true-model), replanning at every step; the same --seed gives the same result for any --jobs.
"""

from __future__ import annotations

import argparse

from ..core.evaluation import evaluate
from ..core.summary import summary_text
from .common import add_planner_arguments, add_problem_arguments, planner_options, print_json, problem_from_args


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_problem_arguments(p)
    add_planner_arguments(p)
    p.add_argument("--episodes", "-K", type=int, default=1000, help="number of episodes")
    p.add_argument("--jobs", "-j", type=int, default=1, help="worker processes")
    p.add_argument("--true-model", metavar="NAME", help="fix the true model (default: drawn from the prior)")
    p.add_argument("--json", action="store_true", help="print one JSON line")


def run(args: argparse.Namespace) -> int:
    problem = problem_from_args(args)
    true_model = None
    if args.true_model is not None:
        if args.true_model not in problem.model_names:
            raise ValueError(f"--true-model {args.true_model!r}: unknown model "
                             f"(models: {', '.join(problem.model_names)})")
        true_model = problem.model_names.index(args.true_model)
    options = planner_options(args)
    summary = evaluate(problem, args.solver, episodes=args.episodes, samples=args.samples, seed=args.seed,
                       jobs=args.jobs, true_model=true_model, time_limit=args.time_limit, **options)
    record = {"model": problem.name, "solver": args.solver,
              "samples": None if args.solver == "exact" else args.samples, "options": options, "seed": args.seed,
              "jobs": args.jobs, "true_model": args.true_model, "horizon": problem.horizon,
              "cost_bound": problem.cost_bound, **summary}
    if args.json:
        print_json(record)
    else:
        print(f"{problem.name}: {summary['episodes']} episodes, planner {args.solver}"
              + ("" if args.solver == "exact" else f" ({args.samples} samples)")
              + f", H={problem.horizon}, D={problem.cost_bound:g}, seed {args.seed}")
        print("\n".join(summary_text(summary)))
        print(f"  wall time       {summary['seconds']:.1f} s", flush=True)
    return 0
