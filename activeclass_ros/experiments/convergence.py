"""Convergence of the sampled estimates to ``mu*`` as the budget grows (future work of the paper).

For the medical example (Section 5.1, lambda_a, H = 6, D = 10, with ``B_safe``) and the
intruder (Section 5.2, H = 6, D = 8), each sampling planner and each of its estimator /
backup variants -- CB-AMS (Algorithm 2) with ``estimator`` ``max``, ``paper`` and ``backup``,
MCTS (Algorithm 3) with ``backup`` ``bellman`` and ``mean`` -- plans once from the root with a
budget of 10 ... 10,000 (CB-AMS: ``N_i`` samples per stage; MCTS: simulations) for 20 seeds.
Per budget: the bias (mean estimate minus ``mu*``), the mean absolute error, the root mean
square error, the 5%-95% range of the estimates, how often the chosen action is optimal
(its exact ``Q*`` within 1e-9 of ``mu*``) and its mean regret ``mu* - Q*(a)``, the median seconds and, for CB-AMS, how often the
explored graph was closed (its interval is ``mu*`` itself).  Writes ``convergence.json`` and
``convergence.png``.
"""

from __future__ import annotations

from statistics import median

import numpy as np

from ..core.exact import solve_exact
from ..core.solvers import PlannerSettings, make_planner
from ..domains.scenarios import load_problem
from .common import ExperimentOptions, machine, progress, write_json
from .plots import plt, save

#: The problems: name -> (scenario, overrides).
PROBLEMS = {"medical": ("medical", {"thresholds.1": 0.8, "thresholds.2": 0.7, "horizon": 6}),
            "intruder": ("intruder", {})}
#: The variants: label -> (planner, options).
VARIANTS = {"ams max": ("ams", {"estimator": "max"}), "ams paper": ("ams", {"estimator": "paper"}),
            "ams backup": ("ams", {"estimator": "backup"}), "mcts bellman": ("mcts", {"backup": "bellman"}),
            "mcts mean": ("mcts", {"backup": "mean"})}
BUDGETS = (10, 30, 100, 300, 1000, 3000, 10000)
SEEDS = 20
#: Errors below this are drawn at it on the log axis (exact answers have error ~1e-16).
ERROR_FLOOR = 1e-6
#: What the experiment writes under the output folder.
FILES = ("convergence.json", "convergence.png")


def run(options: ExperimentOptions) -> dict:
    budgets = (10, 100) if options.quick else BUDGETS
    seeds = 2 if options.quick else SEEDS
    rows = []
    cases = [(p, v, b) for p in PROBLEMS for v in VARIANTS for b in budgets]
    exact = {}
    for problem_name, variant, budget in progress(cases, options, "convergence"):
        scenario, overrides = PROBLEMS[problem_name]
        problem = load_problem(scenario, overrides)
        if problem_name not in exact:
            exact[problem_name] = solve_exact(problem)
        solution = exact[problem_name]
        planner_name, planner_options = VARIANTS[variant]
        results = [make_planner(PlannerSettings(planner_name, samples=budget, seed=options.seed + k, **planner_options), problem)
                   .plan(problem.root()) for k in range(seeds)]
        rows.append(summarise(problem_name, variant, budget, results, solution))
    record = {"experiment": "convergence", "machine": machine(), "quick": options.quick, "seeds": seeds,
              "budgets": list(budgets), "problems": {name: {"scenario": s, "overrides": o, "mu_star": exact[name].value}
                                                     for name, (s, o) in PROBLEMS.items()},
              "variants": {label: {"planner": p, **o} for label, (p, o) in VARIANTS.items()}, "rows": rows}
    json_file, png = (options.out_dir / f for f in FILES)
    record["files"] = [p.name for p in (plot(rows, list(PROBLEMS), png), write_json(json_file, record))]
    return record


def summarise(problem: str, variant: str, budget: int, results, solution) -> dict:
    """One row: the estimates of ``results`` against ``mu* = solution.value``."""
    mu = solution.value
    estimates = np.array([r.value for r in results])
    error = estimates - mu
    q_star = solution.layers[0].q_values[0]
    row = {"problem": problem, "variant": variant, "budget": budget, "mu_star": mu,
           "bias": float(error.mean()), "mean_abs_error": float(np.abs(error).mean()),
           "rmse": float(np.sqrt((error ** 2).mean())),
           "low": float(np.quantile(estimates, 0.05)), "high": float(np.quantile(estimates, 0.95)),
           "optimal_action_rate": float(np.mean([q_star[r.action] >= mu - 1e-9 for r in results])),
           "regret_mean": float(np.mean([mu - q_star[r.action] for r in results])),
           "seconds_median": median(r.seconds for r in results), "runs": len(results)}
    if "closed" in results[0].stats:
        row["closed_rate"] = float(np.mean([r.stats["closed"] for r in results]))
        row["interval_width_mean"] = float(np.mean([r.stats["interval"][1] - r.stats["interval"][0]
                                                    for r in results]))
    return row


def plot(rows, problems, path):
    fig, axes = plt.subplots(len(problems), 2, figsize=(10, 3.4 * len(problems)), squeeze=False)
    for row_index, problem in enumerate(problems):
        for col, (key, label) in enumerate((("bias", "bias (mean estimate - $\\mu^*$)"),
                                            ("mean_abs_error", f"mean |estimate - $\\mu^*$| (floor {ERROR_FLOOR:g})"))):
            ax = axes[row_index, col]
            for variant in VARIANTS:
                sel = sorted((r for r in rows if r["problem"] == problem and r["variant"] == variant),
                             key=lambda r: r["budget"])
                style = "s-" if variant.startswith("ams") else "^--"
                values = [r[key] if key == "bias" else max(r[key], ERROR_FLOOR) for r in sel]
                ax.plot([r["budget"] for r in sel], values, style, label=variant, markersize=4)
            ax.set_xscale("log")
            if key == "bias":
                ax.axhline(0.0, color="k", lw=0.8)
            else:
                ax.set_yscale("log")
                ax.set_ylim(ERROR_FLOOR / 2, 1.0)
            ax.set_title(f"{problem}: {label}", fontsize=9)
            ax.set_xlabel("budget (CB-AMS: $N_i$ per stage; MCTS: simulations)")
            ax.grid(alpha=0.3, which="both")
    axes[0, 0].legend(fontsize=7)
    fig.subplots_adjust(hspace=0.45)
    return save(fig, path)
