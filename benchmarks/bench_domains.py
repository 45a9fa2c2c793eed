"""Benchmarks of the surveillance domains; prints one JSON object.

* intruder exact at H=6, D=8 (target < 0.5 s; paper 6.01 s), and the largest H solved
  within 10 s, with D = 8 and without a cost bound;
* intruder exact without a cost bound at H=23 (3.3 M nodes; target < 1.5 s): the compiled
  unfolding beside the numpy reference (``compiled=False``, skipped with ``--quick``), the
  peak RSS growth of the process while solving and the bytes the unfolding's arrays hold;
* wildlife N=100: an MCTS decision of 1000 simulations (target < 100 ms), and the cost of
  the domain's primitives (batched ``expand``, ``sample_successor``, compiled ``rollout``).

Timings are wall-clock medians; on a shared machine they are noisy (the load average is
printed with them).  Usage: ``.venv/bin/python benchmarks/bench_domains.py [--quick]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import time
from statistics import median

import numpy as np

from activeclass_ros.core.exact import solve_exact
from activeclass_ros.core.solvers import PlannerSettings, make_planner
from activeclass_ros.domains.scenarios import load_problem
from timing import median_seconds


def intruder(quick: bool) -> dict:
    problem = load_problem("intruder")
    solution = solve_exact(problem)
    # first: the peak RSS growth it reports must not be hidden by the larger unfoldings below
    h23 = intruder_h23(problem.with_task(horizon=23, cost_bound=math.inf), quick)
    out = {"H6_D8_seconds": median_seconds(lambda: solve_exact(problem), 3 if quick else 20), "H6_D8_value": solution.value,
           "H6_D8_nodes": solution.n_nodes}
    budget = 1.0 if quick else 10.0
    for label, cost_bound in (("D8", 8.0), ("no_cost_bound", math.inf)):
        reached, horizon = [], 6
        while True:
            p = problem.with_task(horizon=horizon, cost_bound=cost_bound)
            start = time.perf_counter()
            s = solve_exact(p)
            took = time.perf_counter() - start
            if took > budget:
                break
            reached.append({"horizon": horizon, "seconds": took, "value": s.value, "nodes": s.n_nodes})
            if horizon >= 40:  # with D = 8 the unfolding stops growing at H = 8 (each step costs >= 1)
                break
            horizon += 1 if cost_bound == math.inf else 2
        out[f"largest_H_within_{budget:g}s_{label}"] = reached[-1] if reached else None
    out["H23_no_cost_bound"] = h23
    return out


def intruder_h23(problem, quick: bool) -> dict:
    """Compiled unfolding + DP at H=23 without a cost bound, and the numpy reference in the same run."""
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    solution = solve_exact(problem)
    rss_growth = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss_before
    array_bytes = sum(a.nbytes for layer in solution.layers for a in vars(layer).values() if isinstance(a, np.ndarray))
    seconds = [solution.seconds] + [solve_exact(problem).seconds for _ in range(1 if quick else 2)]
    out = {"seconds_min": min(seconds), "seconds_runs": seconds, "target_seconds": 1.5,
           "met": min(seconds) < 1.5, "value": solution.value, "nodes": solution.n_nodes,
           "transitions": solution.n_transitions, "unfold_seconds": solution.seconds_unfold,
           "dp_seconds": solution.seconds_dp, "peak_rss_growth_mib": rss_growth / 1024,
           "unfolding_arrays_mib": array_bytes / 2**20}
    del solution
    if not quick:
        reference = solve_exact(problem, compiled=False)
        out.update({"reference_seconds": reference.seconds, "speedup_over_reference": reference.seconds / min(seconds),
                    "reference_value_equal": reference.value == out["value"]})
    return out


def wildlife(quick: bool) -> dict:
    warm = load_problem("wildlife", {"grid_size": 10, "horizon": 5})
    make_planner(PlannerSettings("mcts", samples=10), warm).plan(warm.root())  # load the compiled kernels
    decisions = []
    for seed in range(2 if quick else 10):
        problem = load_problem("wildlife", {"grid_size": 100, "horizon": 20, "seed": seed})
        result = make_planner(PlannerSettings("mcts", samples=1000, seed=seed), problem).plan(problem.root())  # a cold graph
        decisions.append({"seed": seed, "seconds": result.seconds, "simulations": result.simulations,
                          "graph_nodes": result.stats.get("graph_nodes")})
    problem = load_problem("wildlife", {"grid_size": 100, "horizon": 20, "seed": 1})
    rng = np.random.default_rng(0)
    node = problem.root()
    problem.rollout(node, rng)  # compile
    nodes = [node]
    for _ in range(63):
        nodes.append(problem.sample_successor(nodes[-1], int(rng.integers(4)), rng))
    states, beliefs = np.array([n.state for n in nodes]), np.array([n.belief for n in nodes])
    n = 200 if quick else 2000
    return {
        "mcts_1000_decision_seconds_median": median(d["seconds"] for d in decisions),
        "mcts_1000_decision_seconds_max": max(d["seconds"] for d in decisions),
        "mcts_decisions": decisions,
        "expand_64_nodes_seconds": median_seconds(lambda: problem.expand(states, beliefs, 1), n // 10),
        "sample_successor_seconds": median_seconds(lambda: problem.sample_successor(node, 1, rng), n),
        "rollout_H20_seconds": median_seconds(lambda: problem.rollout(node, rng), n),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats, 1 s budget")
    args = parser.parse_args()
    load = os.getloadavg()[0]
    record = {"intruder": intruder(args.quick), "wildlife": wildlife(args.quick), "cpus": os.cpu_count(),
              "load_average_1min_before": load, "load_average_1min_after": os.getloadavg()[0]}
    print(json.dumps(record, indent=1, default=lambda x: None if isinstance(x, float) and math.isinf(x) else x))


if __name__ == "__main__":
    main()
