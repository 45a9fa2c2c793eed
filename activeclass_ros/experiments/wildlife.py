"""Wildlife experiment (paper Section 5.3, the two plots of Fig. 8): MCTS online on N x N grids.

For every grid size N, horizon H and seed, the layout (obstacles, UAV and animal starts)
and the true types come from the seed; one closed-loop episode runs MCTS at every step
(receding horizon) until a joint model reaches 0.9 or the horizon ends.  A decision runs
``SAMPLES`` simulations or stops at ``TIME_LIMIT`` seconds, whichever comes first (the
online budget; the simulations actually run are reported).  Reported per (N, H): the mean
wall-clock time and simulations per decision, and the classified rate (90% Wilson interval)
over the seeds.  Writes ``wildlife.json``, ``wildlife_time.png`` and ``wildlife_classified.png``.

Every (N, H, seed) is one job of one episode (:func:`episode_jobs`); all of them go to the
scale-out engine at once, so ``--jobs`` / ``--scheduler`` spread the sweep and ``--resume``
continues it.  The workers load each layout themselves from its scenario reference.
"""

from __future__ import annotations

import numpy as np

from ..scaleout.jobs import EpisodeJob, PlannerSpec, ScenarioRef
from .common import ExperimentOptions, binomial90, machine, write_json
from .plots import plt, save

SIZES = (10, 25, 50, 100)
HORIZONS = (5, 10, 20, 30)
SEEDS = 100
#: MCTS simulations per decision, and the wall-clock budget of one decision (seconds).
SAMPLES, TIME_LIMIT = 1000, 0.1
#: What the experiment writes under the output folder.
FILES = ("wildlife.json", "wildlife_time.png", "wildlife_classified.png")


def episode_jobs(size: int, horizon: int, seeds: range, samples: int) -> list[EpisodeJob]:
    """One job per seed on the N x N grid with horizon H: the layout of ``seed`` and its episode 0 (MCTS)."""
    return [EpisodeJob(f"N={size} H={horizon} seed={seed}",
                       ScenarioRef("wildlife", (("grid_size", size), ("horizon", horizon), ("seed", seed))),
                       PlannerSpec("mcts", samples, TIME_LIMIT), seed, 1)
            for seed in seeds]


def run(options: ExperimentOptions) -> dict:
    sizes, horizons, seeds, samples = ((10, 25), (3, 5), 2, 50) if options.quick else (SIZES, HORIZONS, SEEDS, SAMPLES)
    jobs = {(n, h): episode_jobs(n, h, range(options.seed, options.seed + seeds), samples)
            for n in sizes for h in horizons}
    done = options.episodes().run([j for case in jobs.values() for j in case], desc="wildlife episodes").results
    rows = []
    for (size, horizon), case in jobs.items():
        episodes = [done[job.name][0] for job in case]
        classified = sum(e.classified for e in episodes)
        latencies = [t for e in episodes for t in e.latencies]
        simulations = sum(e.simulations for e in episodes)
        rows.append({"grid_size": size, "horizon": horizon, "seeds": seeds, "classified": binomial90(classified, seeds),
                     "decisions": len(latencies), "seconds_per_decision_mean": float(np.mean(latencies)),
                     "seconds_per_decision_p95": float(np.percentile(latencies, 95)),
                     "simulations_per_decision": simulations / max(len(latencies), 1)})
    record = {"experiment": "wildlife", "machine": machine(), "quick": options.quick, "samples": samples,
              "time_limit": TIME_LIMIT, "rows": rows}
    json_file, time_png, classified_png = (options.out_dir / f for f in FILES)
    record["files"] = [p.name for p in (plot(rows, "seconds_per_decision_mean", time_png),
                                        plot(rows, "classified", classified_png), write_json(json_file, record))]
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
        ax.set_title(f"MCTS, {rows[0]['seeds']} seeds per point", fontsize=9)
    return save(fig, path)
