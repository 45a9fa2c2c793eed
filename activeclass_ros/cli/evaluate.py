"""Closed-loop evaluation: success rate (90% CI), costs, steps, failure causes, planning latency.

Runs --episodes independent episodes with the true model drawn from the prior (or fixed with
--true-model), replanning at every step; the same --seed gives the same result for any --jobs.
"""

from __future__ import annotations

import argparse

from ..core.evaluation import FAILURE_CAUSES, evaluate
from .common import add_planner_arguments, add_problem_arguments, print_json, problem_from_args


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
    report = evaluate(problem, args.solver, episodes=args.episodes, samples=args.samples, seed=args.seed,
                      jobs=args.jobs, true_model=true_model, time_limit=args.time_limit)
    record = {"model": problem.name, "solver": args.solver,
              "samples": None if args.solver == "exact" else args.samples, "seed": args.seed, "jobs": args.jobs,
              "true_model": args.true_model, "horizon": problem.horizon, "cost_bound": problem.cost_bound,
              **report.as_dict()}
    if args.json:
        print_json(record)
    else:
        low, high = report.ci90
        failures = ", ".join(f"{cause} {report.failures[cause]}" for cause in FAILURE_CAUSES)
        print(f"{problem.name}: success {report.success_rate:.4f} (90% CI {low:.4f}-{high:.4f}) over "
              f"{report.episodes} episodes ({args.solver}); failures: {failures}; mean cost {report.mean_cost:.3f}, "
              f"mean steps {report.mean_steps:.3f}; latency p50 {report.latency_p50 * 1e3:.2f} ms, "
              f"p95 {report.latency_p95 * 1e3:.2f} ms, max {report.latency_max * 1e3:.2f} ms; "
              f"{report.seconds:.1f} s")
    return 0
