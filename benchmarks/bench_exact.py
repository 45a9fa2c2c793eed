"""Benchmark of the exact solver on the paper's medical example; prints one JSON object.

For lambda_a/b/c = (0.8, 0.7)/(0.9, 0.8)/(0.95, 0.9), with and without B_safe = {s != s3},
D = 10 and H in 6, 8, 12, 16, 20: seconds of the unfolding (Algorithm 1) and the DP
(Section 4.1), each the fastest of ``--repeat`` runs; node and transition counts; nodes per
second (nodes / fastest unfold + DP).  The compiled unfolding (``solve_exact``) is timed beside
the numpy reference (``solve_exact(..., compiled=False)``: one ``expand`` call per action,
sort-based ``merge_labels``) in the same run: ``reference_seconds`` and ``speedup_over_reference``,
and beside the plain-Python node-by-node reference (``core/reference_exact.py``, the fastest of
``--plain-repeat`` runs): ``plain_python_seconds`` and ``speedup_over_plain_python``.

Each case also exports *our* unfolded MDP to stormpy (``test/reference_stormpy.py``) and
times stormpy building it and checking ``Pmax=? [ !"unsafe" U<=H "goal" ]`` on it, in the
same run; ``stormpy_over_exact`` is (build + check) / (unfold + DP) and the values must agree.

Usage: ``python benchmarks/bench_exact.py [--repeat 5] [--plain-repeat 3] [--horizons 6 8 12 16 20] [--no-stormpy]``
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

from tqdm import tqdm

from activeclass_ros.core.exact import solve_exact
from activeclass_ros.core.reference_exact import solve_plain
from activeclass_ros.domains.scenarios import load_problem

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))
from reference_stormpy import export_layers, stormpy_pmax  # noqa: E402

LAMBDAS = {"a": (0.8, 0.7), "b": (0.9, 0.8), "c": (0.95, 0.9)}
#: Targets of the issue: (lambda, safe, H) -> seconds of unfold + DP.
TARGETS = {("c", True, 8): 0.020, ("c", True, 20): 0.020}
#: ... and the speed-up over the plain-Python reference at lambda_c, safe, H = 20.
PLAIN_PYTHON_TARGET = (("c", True, 20), 65.0)


def best_of(repeat: int, function):
    """``(min seconds, last result)`` of ``repeat`` calls of ``function()``."""
    best, result = float("inf"), None
    for _ in range(repeat):
        start = time.perf_counter()
        result = function()
        best = min(best, time.perf_counter() - start)
    return best, result


def bench_case(lam: str, safe: bool, horizon: int, repeat: int, plain_repeat: int, with_stormpy: bool) -> dict:
    first, second = LAMBDAS[lam]
    overrides = {"horizon": horizon, "thresholds.1": first, "thresholds.2": second}
    if not safe:
        overrides["unsafe_states"] = []
    problem = load_problem("medical", overrides)
    runs = [solve_exact(problem) for _ in range(repeat)]
    references = [solve_exact(problem, compiled=False) for _ in range(repeat)]
    solution = runs[-1]
    seconds = min(run.seconds for run in runs)
    seconds_dp = min(run.seconds_dp for run in runs)
    reference_seconds = min(run.seconds for run in references)
    plain_seconds, (plain_value, _) = best_of(plain_repeat, lambda: solve_plain(problem))
    record = {
        "lambda": lam, "safe": safe, "horizon": horizon, "value": solution.value,
        "seconds": seconds, "seconds_unfold": min(run.seconds_unfold for run in runs), "seconds_dp": seconds_dp,
        "nodes": solution.n_nodes, "transitions": solution.n_transitions,
        "nodes_per_second": solution.n_nodes / seconds,
        "reference_seconds": reference_seconds, "speedup_over_reference": reference_seconds / seconds,
        "reference_value_equal": references[-1].value == solution.value,
        "plain_python_seconds": plain_seconds, "speedup_over_plain_python": plain_seconds / seconds,
        "plain_python_value_equal": plain_value == solution.value,
    }
    if with_stormpy:
        build, mdp = best_of(repeat, lambda: export_layers(solution.layers, problem.n_actions))
        check, values = best_of(repeat, lambda: stormpy_pmax(mdp, horizon))
        record.update({
            "stormpy_build_seconds": build, "stormpy_check_seconds": check, "stormpy_value": float(values[0]),
            "values_agree": abs(float(values[0]) - solution.value) <= 1e-9,
            "stormpy_over_exact": (build + check) / seconds,
            "stormpy_check_over_dp": check / seconds_dp,
        })
    return record


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="runs per case; the fastest counts")
    parser.add_argument("--plain-repeat", type=int, default=3,
                        help="runs of the plain-Python reference per case; the fastest counts")
    parser.add_argument("--horizons", type=int, nargs="+", default=[6, 8, 12, 16, 20])
    parser.add_argument("--no-stormpy", action="store_true", help="skip the stormpy comparison")
    parser.add_argument("--progress", action="store_true", help="progress bar even when stderr is not a terminal")
    args = parser.parse_args(argv)
    cases = [(lam, safe, h) for lam in LAMBDAS for safe in (True, False) for h in args.horizons]
    records = [bench_case(lam, safe, h, args.repeat, args.plain_repeat, not args.no_stormpy)
               for lam, safe, h in tqdm(cases, disable=not (args.progress or sys.stderr.isatty()))]
    by_case = {(r["lambda"], r["safe"], r["horizon"]): r for r in records}
    targets = [{"lambda": lam, "safe": safe, "horizon": h, "limit_seconds": limit,
                "seconds": by_case[lam, safe, h]["seconds"], "met": by_case[lam, safe, h]["seconds"] < limit}
               for (lam, safe, h), limit in TARGETS.items() if (lam, safe, h) in by_case]
    case, factor = PLAIN_PYTHON_TARGET
    if case in by_case:
        speedup = by_case[case]["speedup_over_plain_python"]
        targets.append({"lambda": case[0], "safe": case[1], "horizon": case[2], "min_speedup_over_plain_python": factor,
                        "speedup_over_plain_python": speedup, "met": speedup >= factor})
    print(json.dumps({
        "benchmark": "exact solver, medical example (Section 5.1), D = 10",
        "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine(),
                    "cpus": os.cpu_count(), "load_average": os.getloadavg()},
        "repeat": args.repeat,
        "cases": records,
        "targets": targets,
    }, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
