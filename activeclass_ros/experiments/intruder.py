"""Intruder experiment (paper Section 5.2): mu* at gamma = 0.1, the three algorithms, closed loop,
mu* against gamma, and how much the (redrawn) map matters.

Writes ``intruder.json``, ``intruder_map.png``, ``intruder_gamma.png`` and
``intruder_start_cells.png``.  The paper reports, on its own (unpublished) map, exact
``mu* = 0.802`` in 6.01 s, CB-AMS 0.79 in 0.40 s and MCTS 0.79 in 0.074 s (averaged over
100 runs).
"""

from __future__ import annotations

import math
from statistics import median

import numpy as np

from ..scaleout.evaluate import evaluate
from ..core.exact import solve_exact
from ..core.solvers import PlannerSettings, make_planner
from ..domains.scenarios import load_problem
from .common import ExperimentOptions, interval90, machine, progress, timed, write_json
from .plots import GREEN, HIDING, START, draw_cells, plt, save

#: The paper's numbers for this experiment (Section 5.2).
PAPER = {"exact": {"value": 0.802, "seconds": 6.01}, "ams": {"value": 0.79, "seconds": 0.40},
         "mcts": {"value": 0.79, "seconds": 0.074}}
#: What the experiment writes under the output folder.
FILES = ("intruder.json", "intruder_map.png", "intruder_gamma.png", "intruder_start_cells.png")


def run(options: ExperimentOptions) -> dict:
    quick = options.quick
    problem = load_problem("intruder")
    record: dict = {"experiment": "intruder", "machine": machine(), "quick": quick, "paper": PAPER,
                    "config": problem.config}
    record["algorithms"] = compare_algorithms(problem, options)
    record["closed_loop"] = closed_loop(problem, options)
    record["gamma_sweep"] = gamma_sweep(options)
    record["start_cells"] = start_cell_sweep(problem, options)
    record["animal_wander_sweep"] = [
        {"animal_wander": w, "value": solve_exact(load_problem("intruder", {"animal_wander": w})).value}
        for w in ((0.0, 1.0) if quick else np.round(np.linspace(0, 1, 11), 2).tolist())]
    json_file, map_png, gamma_png, start_png = (options.out_dir / f for f in FILES)
    record["files"] = [str(p.name) for p in (
        draw_map(problem, map_png),
        plot_gamma(record["gamma_sweep"], gamma_png),
        plot_start_cells(problem, record["start_cells"], start_png),
        write_json(json_file, record))]
    return record


def compare_algorithms(problem, options: ExperimentOptions) -> dict:
    """Exact (median time of repeats), CB-AMS (N_i = 300) and MCTS (N = 100, as the paper) from the root."""
    repeats = 2 if options.quick else 10
    exact_runs = [timed(lambda: solve_exact(problem)) for _ in range(repeats)]
    solution = exact_runs[0][0]
    out = {"exact": {"value": solution.value, "first_action": problem.action_names[solution.action],
                     "seconds_median": median(t for _, t in exact_runs), "nodes": solution.n_nodes}}
    settings = {"ams": (300, 2 if options.quick else 20), "mcts": (100, 2 if options.quick else 100)}
    for name, (samples, runs) in settings.items():
        values, seconds = [], []
        for seed in progress(range(runs), options, f"intruder {name}"):
            planner = make_planner(PlannerSettings(name, samples=samples, seed=options.seed + seed), problem)
            result = planner.plan(problem.root())
            values.append(result.value)
            seconds.append(result.seconds)
        out[name] = {"samples": samples, "value": interval90(values), "seconds_mean": float(np.mean(seconds)),
                     "seconds_median": median(seconds)}
    return out


def closed_loop(problem, options: ExperimentOptions) -> dict:
    """Classified and correct rates of online classification against the simulator (true class from the
    prior), on the experiment's episode runner."""
    episodes = {"exact": 20 if options.quick else 5000, "ams": 3 if options.quick else 500,
                "mcts": 5 if options.quick else 2000}
    samples = {"exact": None, "ams": 300, "mcts": 100}
    return {name: {"samples": samples[name],
                   **evaluate(problem, PlannerSettings(name, samples=samples[name]), episodes=n, seed=options.seed, runner=options.episodes())}
            for name, n in episodes.items()}


def gamma_sweep(options: ExperimentOptions) -> list[dict]:
    """Exact mu* for gamma in [0, 0.5]; also without the safety constraint and without the cost bound."""
    gammas = [0.0, 0.5] if options.quick else np.round(np.linspace(0, 0.5, 21), 3).tolist()
    rows = []
    for gamma in progress(gammas, options, "intruder gamma"):
        problem = load_problem("intruder", {"gamma": gamma})
        (solution, seconds) = timed(lambda: solve_exact(problem))
        unsafe_free = solve_exact(problem.with_task(unsafe_states=frozenset())).value
        unbounded = solve_exact(problem.with_task(cost_bound=math.inf)).value
        rows.append({"gamma": gamma, "value": solution.value, "value_without_safety": unsafe_free,
                     "value_without_cost_bound": unbounded, "first_action": problem.action_names[solution.action],
                     "seconds": seconds})
    return rows


def start_cell_sweep(problem, options: ExperimentOptions) -> list[dict]:
    """Exact mu* with the start moved to every free cell outside S_green (same map otherwise)."""
    layout = problem.layout
    rows = [r.replace("S", ".") for r in problem.config["map"]]
    cells = [c for c in layout.state_cells if c not in layout.green and c != layout.hiding]
    if options.quick:
        cells = cells[:2]
    out = []
    for r, c in progress(cells, options, "intruder start cells"):
        moved = [row[:c] + "S" + row[c + 1:] if k == r else row for k, row in enumerate(rows)]
        solution = solve_exact(load_problem("intruder", {"map": moved}))
        out.append({"cell": [r, c], "value": solution.value, "first_action": problem.action_names[solution.action]})
    return out


# ---------------------------------------------------------------------- figures
def _marks(layout):
    return {GREEN: list(layout.green), HIDING: [layout.hiding], START: [layout.start]}


def draw_map(problem, path):
    layout = problem.layout
    fig, ax = plt.subplots(figsize=(3.6, 3.6))
    draw_cells(ax, layout.grid, _marks(layout))
    for cell, text in ((layout.start, "S"), (layout.hiding, "H")):
        ax.text(cell[1], cell[0], text, ha="center", va="center", fontsize=11, weight="bold")
    for cell in layout.green:
        ax.text(cell[1], cell[0], "G", ha="center", va="center", fontsize=9, color="white")
    ax.set_title("intruder map (config/scenarios/intruder.yaml)", fontsize=8)
    return save(fig, path)


def plot_gamma(rows, path):
    fig, ax = plt.subplots(figsize=(5, 3.3))
    g = [r["gamma"] for r in rows]
    ax.plot(g, [r["value"] for r in rows], "o-", label="paper task: $B_{safe}$, H=6, D=8")
    ax.plot(g, [r["value_without_safety"] for r in rows], "s--", markersize=4, label="without the safety constraint")
    ax.plot(g, [r["value_without_cost_bound"] for r in rows], "^:", label="without the cost bound ($D=\\infty$)")
    ax.axvline(0.1, color="grey", linewidth=0.8, linestyle=":")
    ax.plot([0.1], [PAPER["exact"]["value"]], "k*", markersize=10, label="paper, $\\gamma=0.1$ (other map)")
    ax.set_xlabel("randomness $\\gamma$")
    ax.set_ylabel("exact $\\mu^*$")
    ax.set_ylim(0, 1.02)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    return save(fig, path)


def plot_start_cells(problem, rows, path):
    layout = problem.layout
    value = np.full(layout.grid.blocked.shape, math.nan)
    for r in rows:
        value[tuple(r["cell"])] = r["value"]
    fig, ax = plt.subplots(figsize=(4.4, 3.6))
    draw_cells(ax, layout.grid, {GREEN: list(layout.green), HIDING: [layout.hiding]})
    image = ax.imshow(np.ma.masked_invalid(value), cmap="viridis", vmin=0, vmax=1, interpolation="nearest")
    for r in rows:
        (i, j) = r["cell"]
        ax.text(j, i, f"{r['value']:.2f}\n{'o' if r['first_action'] == 'observe' else 'A'}", ha="center",
                va="center", fontsize=6, color="white" if r["value"] < 0.6 else "black")
    ax.plot(layout.start[1], layout.start[0], "s", markerfacecolor="none", markeredgecolor="red", markersize=22)
    fig.colorbar(image, ax=ax, fraction=0.046, label="exact $\\mu^*$")
    ax.set_title("$\\mu^*$ by start cell (o: observe first, A: alarm first)", fontsize=8)
    return save(fig, path)
