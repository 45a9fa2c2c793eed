"""Wildlife experiment (paper Section 5.3, the two plots of Fig. 8): MCTS online on N x N grids.

For every grid size N, horizon H and seed, the layout (obstacles, UAV and animal starts)
and the true types come from the seed; one closed-loop episode per planner replans at every
step (receding horizon) until a joint model reaches 0.9 or the horizon ends.  The planners
(:data:`PLANNERS`): MCTS with the paper's ``N = 100`` simulations per decision and with
1000, each stopped at ``TIME_LIMIT`` seconds (the online budget; the simulations actually run
are reported), and the ``heuristic`` baseline (the domain's default policy, no search).  The
settings are the paper's sizes x horizons plus the large grids :data:`LARGE` (N = 100 up to
H = 200).  Reported per (planner, N, H): the classified rate (90% Wilson interval), the
wrong-classification rate, mean steps, and the mean, p95 wall-clock time and simulations per
decision.  Writes ``wildlife.json``, ``wildlife_time.png`` and ``wildlife_classified.png``
(the plots show MCTS with 1000 simulations).

Every (planner, N, H, seed) is one job of one episode (:func:`episode_jobs`); all of them go
to the scale-out engine at once, so ``--jobs`` / ``--scheduler`` spread the sweep and
``--resume`` continues it.  The workers load each layout themselves from its scenario reference.
"""

from __future__ import annotations

import numpy as np

from ..core.summary import summarise
from ..core.solvers import PlannerSettings
from ..scaleout.jobs import EpisodeJob, ScenarioRef
from .common import ExperimentOptions, binomial90, machine, write_json
from .plots import plt, save

SIZES = (10, 25, 50, 100)
HORIZONS = (5, 10, 20, 30)
#: Large grids beyond the paper's horizons: (N, H).
LARGE = ((50, 100), (100, 100), (100, 150), (100, 200))
SEEDS = 100
#: The wall-clock budget of one decision (seconds): 50 ms, the issue's online target.
TIME_LIMIT = 0.05
#: Planners by label: MCTS with the paper's N = 100 and with 1000 simulations, and the baseline.
PLANNERS = {"mcts-100": PlannerSettings("mcts", 100, time_limit=TIME_LIMIT), "mcts-1000": PlannerSettings("mcts", 1000, time_limit=TIME_LIMIT),
            "heuristic": PlannerSettings("heuristic")}
#: The planner the plots show.
PLOTTED = "mcts-1000"
#: What the experiment writes under the output folder.
FILES = ("wildlife.json", "wildlife_time.png", "wildlife_classified.png")


def episode_jobs(label: str, planner: PlannerSettings, size: int, horizon: int, seeds: range) -> list[EpisodeJob]:
    """One job per seed on the N x N grid with horizon H: the layout of ``seed`` and its episode 0."""
    return [EpisodeJob(f"{label} N={size} H={horizon} seed={seed}",
                       ScenarioRef("wildlife", (("grid_size", size), ("horizon", horizon), ("seed", seed))),
                       planner, seed, 1)
            for seed in seeds]


def run(options: ExperimentOptions) -> dict:
    if options.quick:
        cases, seeds = [(10, 3), (10, 5), (25, 10)], 2
        planners = {"mcts-50": PlannerSettings("mcts", 50, time_limit=TIME_LIMIT), "heuristic": PlannerSettings("heuristic")}
        plotted = "mcts-50"
    else:
        cases, seeds, planners, plotted = [(n, h) for n in SIZES for h in HORIZONS] + list(LARGE), SEEDS, PLANNERS, PLOTTED
    jobs = {(label, n, h): episode_jobs(label, spec, n, h, range(options.seed, options.seed + seeds))
            for label, spec in planners.items() for n, h in cases}
    done = options.episodes().run([j for case in jobs.values() for j in case], desc="wildlife episodes").results
    rows = []
    for (label, size, horizon), case in jobs.items():
        episodes = [done[job.name][0] for job in case]
        summary = summarise(episodes)
        latencies = [t for e in episodes for t in e.latencies]
        rows.append({"planner": label, "grid_size": size, "horizon": horizon, "seeds": seeds,
                     "classified": binomial90(summary["classified"], seeds), "wrong_rate": summary["wrong_rate"],
                     "mean_steps": summary["mean_steps"], "decisions": len(latencies),
                     "seconds_per_decision_mean": float(np.mean(latencies)),
                     "seconds_per_decision_p95": float(np.percentile(latencies, 95)),
                     "simulations_per_decision": summary["mean_simulations"]})
    record = {"experiment": "wildlife", "machine": machine(), "quick": options.quick,
              "planners": {label: spec.describe() for label, spec in planners.items()}, "time_limit": TIME_LIMIT,
              "rows": rows}
    json_file, time_png, classified_png = (options.out_dir / f for f in FILES)
    shown = [r for r in rows if r["planner"] == plotted]
    record["files"] = [p.name for p in (plot(shown, "seconds_per_decision_mean", time_png),
                                        plot(shown, "classified", classified_png), write_json(json_file, record))]
    return record


def plot(rows, key, path):
    keys = ("seconds_per_decision_mean", "simulations_per_decision") if key != "classified" else ("classified",)
    fig, axes = plt.subplots(1, len(keys), figsize=(5 * len(keys), 3.4), squeeze=False)
    labels = {"classified": "classified rate (90% interval)", "seconds_per_decision_mean": "mean time per decision (ms)",
              "simulations_per_decision": "simulations per decision"}
    for ax, k in zip(axes[0], keys):
        for size in sorted({r["grid_size"] for r in rows}):
            sel = sorted((r for r in rows if r["grid_size"] == size), key=lambda r: r["horizon"])
            h = [r["horizon"] for r in sel]
            if k == "classified":
                rate = np.array([r["classified"]["rate"] for r in sel])
                err = [rate - [r["classified"]["low"] for r in sel],
                       np.array([r["classified"]["high"] for r in sel]) - rate]
                ax.errorbar(h, rate, yerr=err, fmt="o-", capsize=3, label=f"N = {size}")
                ax.set_ylim(-0.02, 1.02)
            else:
                ax.plot(h, [r[k] * (1e3 if k.startswith("seconds") else 1) for r in sel], "o-", label=f"N = {size}")
        ax.set_xlabel("horizon H")
        ax.set_ylabel(labels[k])
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        ax.set_title(f"{rows[0]['planner']}, {rows[0]['seeds']} seeds per point", fontsize=9)
    return save(fig, path)
