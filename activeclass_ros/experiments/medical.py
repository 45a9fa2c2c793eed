"""Medical experiment (paper Section 5.1): the analogue of Table 2 and of the missing mu* figure.

For the threshold sets lambda_a, lambda_b, lambda_c and H = 1..6 (D = 10): the exact value
and run time (unfolding + DP), and the CB-AMS (N_i = 300) and MCTS (N = 100 simulations,
the paper's settings) estimates of ``P_max`` from the root with their run times, each
repeated with different seeds; all with ``B_safe = {s != s3}`` (eq. (15)) and without it.
Writes ``medical.json``, ``medical_times.png`` and ``medical_values.png``.
"""

from __future__ import annotations

from statistics import median

from ..core.exact import solve_exact
from ..core.solvers import PlannerSettings, make_planner
from ..domains.scenarios import load_problem
from .common import ExperimentOptions, interval90, machine, progress, timed, write_json
from .plots import plt, save

#: The threshold sets of Fig. 5: lambda_1 (disease 1), lambda_2 (disease 2).
THRESHOLDS = {"a": (0.8, 0.7), "b": (0.9, 0.8), "c": (0.95, 0.9)}
#: Table 2 of the paper (seconds; Unfold = PRISM on the unfolding, C++ CB-AMS, Python MCTS).
PAPER_TABLE_2 = {
    "a": {"exact": [0.40, 0.71, 2.39, 7.62, 30.34, 229.89], "ams": [0.03, 0.15, 0.66, 2.12, 5.76, 12.76],
          "mcts": [1.74, 3.24, 4.26, 5.22, 5.64, 6.15]},
    "b": {"exact": [0.01, 0.92, 3.04, 12.31, 94.13, 1054.71], "ams": [0.03, 0.15, 0.80, 4.0, 13.52, 42.31],
          "mcts": [1.60, 3.71, 5.28, 6.39, 7.25, 7.33]},
    "c": {"exact": [0.01, 0.12, 4.35, 17.76, 180.36, 2211.70], "ams": [0.04, 0.21, 0.92, 3.95, 14.3681, 46.26],
          "mcts": [1.61, 3.97, 5.82, 7.64, 8.80, 9.83]},
}
SAMPLES = {"ams": 300, "mcts": 100}
#: What the experiment writes under the output folder.
FILES = ("medical.json", "medical_times.png", "medical_values.png")


def run(options: ExperimentOptions) -> dict:
    horizons = [1, 2] if options.quick else [1, 2, 3, 4, 5, 6]
    runs = 1 if options.quick else 20
    rows = []
    cases = [(key, h, safe) for key in THRESHOLDS for safe in (True, False) for h in horizons]
    for key, horizon, safe in progress(cases, options, "medical"):
        lam1, lam2 = THRESHOLDS[key]
        problem = load_problem("medical", {"thresholds.1": lam1, "thresholds.2": lam2, "horizon": horizon,
                                           **({} if safe else {"unsafe_states": []})})
        exact = [timed(lambda: solve_exact(problem)) for _ in range(3)]
        row = {"thresholds": key, "horizon": horizon, "safety": safe, "exact": {
            "value": exact[0][0].value, "seconds_median": median(t for _, t in exact), "nodes": exact[0][0].n_nodes}}
        for name, samples in SAMPLES.items():
            results = [make_planner(PlannerSettings(name, samples=samples, seed=options.seed + k), problem).plan(problem.root())
                       for k in range(runs)]
            row[name] = {"samples": samples, "value": interval90(r.value for r in results),
                         "seconds_median": median(r.seconds for r in results)}
        rows.append(row)
    record = {"experiment": "medical", "machine": machine(), "quick": options.quick, "runs": runs,
              "samples": SAMPLES, "paper_table_2": PAPER_TABLE_2, "rows": rows}
    json_file, times_png, values_png = (options.out_dir / f for f in FILES)
    record["files"] = [p.name for p in (plot_times(rows, times_png), plot_values(rows, values_png),
                                        write_json(json_file, record))]
    return record


def _select(rows, key, safe):
    return sorted((r for r in rows if r["thresholds"] == key and r["safety"] == safe), key=lambda r: r["horizon"])


def plot_times(rows, path):
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.2), sharey=True)
    for ax, key in zip(axes, THRESHOLDS):
        sel = _select(rows, key, True)
        h = [r["horizon"] for r in sel]
        for name, style in (("exact", "o-"), ("ams", "s-"), ("mcts", "^-")):
            ax.semilogy(h, [max(r[name]["seconds_median"], 1e-5) for r in sel], style, label=f"{name} (ours)")
            paper = PAPER_TABLE_2[key][name][:len(h)]
            ax.semilogy(h, paper, style.replace("-", ":"), alpha=0.4, color=ax.lines[-1].get_color(),
                        label=f"{name} (paper)")
        ax.set_title(f"$\\lambda_{key}$ = {THRESHOLDS[key]}, with $B_{{safe}}$", fontsize=9)
        ax.set_xlabel("horizon H")
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("run time (s)")
    axes[0].legend(fontsize=6, ncol=2)
    return save(fig, path)


def plot_values(rows, path):
    fig, axes = plt.subplots(2, 3, figsize=(11, 6), sharex=True, sharey=True)
    for col, key in enumerate(THRESHOLDS):
        for row_index, safe in enumerate((True, False)):
            ax = axes[row_index, col]
            sel = _select(rows, key, safe)
            h = [r["horizon"] for r in sel]
            ax.plot(h, [r["exact"]["value"] for r in sel], "k-o", label="exact $\\mu^*$")
            for name, dx, style in (("ams", -0.1, "s"), ("mcts", 0.1, "^")):
                mean = [r[name]["value"]["mean"] for r in sel]
                # a skewed sample can put its mean (by round-off) just outside its 5%-95% range
                low = [max(m - r[name]["value"]["low"], 0.0) for m, r in zip(mean, sel)]
                high = [max(r[name]["value"]["high"] - m, 0.0) for m, r in zip(mean, sel)]
                ax.errorbar([x + dx for x in h], mean, yerr=[low, high], fmt=style, capsize=3,
                            label=f"{name} (N={SAMPLES[name]}), 90% range")
            ax.set_title(f"$\\lambda_{key}$, {'with' if safe else 'without'} $B_{{safe}}$", fontsize=9)
            ax.grid(alpha=0.3)
            ax.set_ylim(0, 1.02)
    for ax in axes[1]:
        ax.set_xlabel("horizon H")
    for ax in axes[:, 0]:
        ax.set_ylabel("$P_{max}$")
    axes[0, 0].legend(fontsize=7)
    return save(fig, path)
