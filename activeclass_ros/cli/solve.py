"""Solve a problem from its initial node: P_max, the first action, statistics.

With --solver exact the answer is the optimum mu* of the cost-bounded unfolding; with a
sampling planner it is that planner's estimate after --samples simulations.  The time
reported is the solve (a sampling planner's decision starts cold: an empty belief graph);
loading the compiled kernels it runs is done and reported before it.
"""

from __future__ import annotations

import argparse
import time

from ..core.solvers import PlannerSettings, load_kernels, make_planner
from .common import add_planner_arguments, add_problem_arguments, planner_options, print_json, problem_from_args


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_problem_arguments(p)
    add_planner_arguments(p)
    p.add_argument("--json", action="store_true", help="print one JSON line")


def run(args: argparse.Namespace) -> int:
    problem = problem_from_args(args)
    settings = PlannerSettings(args.solver, samples=args.samples, seed=args.seed, time_limit=args.time_limit,
                               **planner_options(args))
    loading = load_kernels(settings, problem)
    planner = make_planner(settings, problem)
    start = time.perf_counter()
    deadline = None if args.time_limit is None else start + args.time_limit
    result = planner.plan(problem.root(), deadline)
    seconds = time.perf_counter() - start
    action = None if result.action is None else problem.action_names[result.action]
    record = {
        "model": problem.name,
        "solver": args.solver,
        "value": result.value,
        "action": action,
        "seconds": seconds,
        "load_seconds": loading,
        "nodes": result.stats.get("nodes"),
        "simulations": result.simulations,
        "horizon": problem.horizon,
        "cost_bound": problem.cost_bound,
        "reason": result.reason or None,
        **{k: v for k, v in result.stats.items() if k not in ("nodes",)},
    }
    if args.json:
        print_json(record)
    else:
        print(f"{problem.name}: P_max = {result.value:.6f} with first action {action} "
              f"({args.solver}, H={problem.horizon}, D={problem.cost_bound:g}, {seconds * 1000:.1f} ms"
              + (f", {record['nodes']} nodes" if record["nodes"] is not None else "")
              + (f", {result.simulations} simulations" if result.simulations else "")
              + f"; kernels loaded in {loading * 1000:.0f} ms before)"
              + (f"; {result.reason}" if result.reason else ""))
    return 0
