"""Example episodes drawn step by step (grid, target, belief), like the paper's Fig. 7.

The classifier loop is the one episode loop (:func:`~activeclass_ros.core.episode.play_episode`):
plan at the current node, move the true model, update the belief with eq. (2); each step
becomes a frame.  Shown episodes:

* intruder, exact policy ``mu*``, one episode per true class: the first seed whose episode
  ends in a classification *and* uses the alarm (the situation Fig. 7 illustrates);
* wildlife (N = 10, H = 20), MCTS with 1000 simulations per decision: the first seed
  whose episode ends in a classification after at least ``MIN_WILDLIFE_STEPS`` steps
  (``--quick``: the first seed, whatever happens).

Writes ``episode_intruder.png``, ``episode_wildlife.png`` and ``episodes.json``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.episode import ModelWorld, Step, play_episode
from ..core.planner import Planner
from ..core.outcome import Outcome
from ..core.problem import ClassificationProblem
from ..core.solvers import PlannerSettings, make_planner
from ..domains.env import GridObservation, grid_observation
from ..domains.scenarios import load_problem
from .common import ExperimentOptions, machine, write_json
from .plots import GREEN, HIDING, START, draw_belief, draw_cells, draw_trail, plt, save

SEARCH = 200  # seeds tried before giving up on the selection rule
MIN_WILDLIFE_STEPS = 6  # a wildlife episode shorter than this shows little
#: What the experiment writes under the output folder.
FILES = ("episodes.json", "episode_intruder.png", "episode_wildlife.png")


@dataclass(frozen=True)
class Frame:
    """The world and the belief after ``observation.step`` steps, and the action chosen next."""

    observation: GridObservation
    belief: np.ndarray
    cost: float
    next_action: str  # empty at the end
    outcome: str  # "" while running; the terminal reason at the end


def record_episode(problem: ClassificationProblem, planner: Planner, seed: int, true_model: int | str) -> list[Frame]:
    """One closed-loop episode (:func:`~activeclass_ros.core.episode.play_episode`), frame by frame."""
    model = true_model if isinstance(true_model, int) else problem.model_names.index(true_model)
    frames: list[Frame] = []
    shown = [problem.root(), grid_observation(problem, problem.initial_state, -1, 0, "")]  # the next frame's

    def add_frame(step: Step) -> None:
        node, view = shown
        action = problem.action_names[step.result.action]
        frames.append(Frame(view, node.belief, node.cost, action, ""))
        shown[:] = [step.next_node, grid_observation(problem, step.next_node.state, step.observation,
                                                     step.next_node.step, action)]

    end = play_episode(problem, planner, ModelWorld(problem, np.random.default_rng(seed), model), seed,
                       on_step=add_frame)
    node, view = shown
    frames.append(Frame(view, node.belief, node.cost, "", end.outcome.name))
    return frames


def first_episode(problem, planner, true_model, accept, start: int) -> tuple[int, list[Frame]]:
    """The first seed from ``start`` whose episode satisfies ``accept(frames)``."""
    for seed in range(start, start + SEARCH):
        frames = record_episode(problem, planner, seed, true_model)
        if accept(frames):
            return seed, frames
    raise RuntimeError(f"no episode of {problem.name} within {SEARCH} seeds satisfies the selection rule")


def run(options: ExperimentOptions) -> dict:
    intruder = load_problem("intruder")
    exact = make_planner(PlannerSettings("exact"), intruder)
    shown = {}
    for cls in intruder.model_names:
        seed, frames = first_episode(intruder, exact, cls, lambda f: f[-1].outcome == Outcome.CLASSIFIED.name and any(
            x.next_action == "alarm" for x in f), options.seed)
        shown[cls] = (seed, frames)

    samples, horizon = (20, 4) if options.quick else (1000, 20)
    for layout_seed in range(options.seed, options.seed + SEARCH):
        wild = load_problem("wildlife", {"grid_size": 10, "horizon": horizon, "seed": layout_seed})
        truth = wild.model_names[int(np.random.default_rng(layout_seed).integers(wild.n_models))]
        wild_frames = record_episode(wild, make_planner(PlannerSettings("mcts", samples=samples), wild), layout_seed, truth)
        if (wild_frames[-1].outcome == Outcome.CLASSIFIED.name and len(wild_frames) > MIN_WILDLIFE_STEPS) or options.quick:
            break
    json_file, intruder_png, wildlife_png = (options.out_dir / f for f in FILES)
    record = {"experiment": "episodes", "machine": machine(), "quick": options.quick,
              "intruder": {cls: {"seed": seed, "frames": [_frame_json(f) for f in frames]}
                           for cls, (seed, frames) in shown.items()},
              "wildlife": {"seed": layout_seed, "samples": samples, "true_model": truth,
                           "frames": [_frame_json(f) for f in wild_frames]}}
    record["files"] = [p.name for p in (draw_intruder(intruder, shown, intruder_png),
                                        draw_wildlife(wild, wild_frames, truth, wildlife_png),
                                        write_json(json_file, record))]
    return record


def _frame_json(frame: Frame) -> dict:
    obs = frame.observation
    return {"step": obs.step, "state": obs.state_name, "target_cells": obs.target_cells,
            "sensor_cell": obs.sensor_cell, "observation": obs.observation_name, "belief": frame.belief.tolist(),
            "cost": frame.cost, "next_action": frame.next_action, "outcome": frame.outcome}


def draw_intruder(problem, shown, path):
    layout = problem.layout
    columns = max(len(frames) for _, frames in shown.values())
    fig, axes = plt.subplots(2 * len(shown), columns, figsize=(1.7 * columns, 3.9 * len(shown)),
                             gridspec_kw={"height_ratios": [3, 1.3] * len(shown)})
    thresholds = [problem.task.thresholds[c] for c in problem.model_names]
    for block, (cls, (seed, frames)) in enumerate(shown.items()):
        for t in range(columns):
            grid_ax, belief_ax = axes[2 * block, t], axes[2 * block + 1, t]
            if t >= len(frames):
                grid_ax.axis("off")
                belief_ax.axis("off")
                continue
            frame = frames[t]
            draw_cells(grid_ax, layout.grid, {GREEN: list(layout.green), HIDING: [layout.hiding],
                                              START: [layout.start]})
            trail = [f.observation.target_cells[0] for f in frames[:t + 1]]
            draw_trail(grid_ax, trail, "black", "o")
            label = f"next: {frame.next_action}" if frame.next_action else f"end: {frame.outcome}"
            grid_ax.set_title(f"t={t}, cost {frame.cost:g}\n{label}", fontsize=7)
            draw_belief(belief_ax, list(problem.model_names), frame.belief, thresholds, ["#d62728", "#1f77b4"],
                        y_labels=t == 0)
        axes[2 * block, 0].set_ylabel(f"true: {cls}\n(seed {seed})", fontsize=8)
    fig.suptitle("intruder, exact policy $\\mu^*$ ($\\gamma$=0.1, H=6, D=8)", fontsize=10)
    return save(fig, path)


def draw_wildlife(problem, frames, truth: str, path, panels: int = 6):
    grid = problem.layout.grid
    picks = sorted(set(np.linspace(0, len(frames) - 1, min(panels, len(frames))).round().astype(int).tolist()))
    fig, axes = plt.subplots(2, len(picks), figsize=(2.2 * len(picks), 3.9), gridspec_kw={"height_ratios": [3, 1.4]},
                             squeeze=False)
    short = ["KK", "KO", "OK", "OO"]
    thresholds = [problem.task.thresholds.get(v, 0.0) for v in problem.model_names]
    for col, t in enumerate(picks):
        frame = frames[t]
        ax = axes[0, col]
        draw_cells(ax, grid)
        draw_trail(ax, [f.observation.sensor_cell for f in frames[:t + 1]], "#1f77b4", "^", "UAV")
        for j, colour in enumerate(("#ff7f0e", "#9467bd")):
            draw_trail(ax, [f.observation.target_cells[j] for f in frames[:t + 1]], colour, "o", f"animal {j + 1}")
        seen = ", ".join(f"{d.observed_type[0].upper()}@{d.distance:.1f}{'' if d.line_of_sight else ' (blocked)'}"
                         for d in frame.observation.detections)
        ax.set_title(f"t={t}" + (f": {seen}" if seen else "") + (f"\nend: {frame.outcome}" if frame.outcome else ""),
                     fontsize=6)
        draw_belief(axes[1, col], short, frame.belief, thresholds, y_labels=col == 0)
    axes[0, 0].legend(fontsize=5, loc="lower left")
    fig.suptitle(f"wildlife N={grid.n_rows}, MCTS; true types {truth} (K: kangaroo, O: other)", fontsize=9)
    return save(fig, path)
