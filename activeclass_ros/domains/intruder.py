"""Intruder classification (paper Section 5.2) as an explicit HMMDP built from an ASCII map.

The state is the target's free cell; the actions are ``a1 = observe`` and ``a2 = alarm``;
the two models are a hostile ``human`` (class 1) and an ``animal`` (class 2).  Each model
has an *intended* distribution ``pi`` over the five outcomes {north, east, south, west,
stay}, and the randomness ``gamma`` of Section 5.2 mixes it with the uniform choice among
the four moves::

    P(move m) = (1 - gamma) * pi(m) + gamma / 4,     P(stay) = (1 - gamma) * pi(stay),

so ``gamma = 0`` is deterministic and ``gamma = 1`` is uniform over the moves for every
class.  A move into the border or an obstacle leaves the target in its cell.  "Heading for"
a set of cells means a shortest-path move: ``pi`` is uniform over the moves that decrease
the breadth-first distance (over free cells) to the nearest cell of the set, and ``pi`` is
``stay`` once the target is in the set.

* human, a1: heads for ``S_green``;  human, a2: heads for the hiding cell (Section 5.2);
* animal, a2: startled, uniform over the four moves (``pi`` uniform);
* animal, a1 (our choice; the paper leaves it open): it grazes, drifting towards the green
  zone with probability ``1 - animal_wander`` and wandering uniformly otherwise,
  ``pi = (1 - animal_wander) pi_green + animal_wander * uniform``.  Observing alone then
  separates the classes only slowly, and the alarm is the informative, costly action, as
  in the paper's simulation (Fig. 7).  ``animal_wander = 1`` makes the animal a uniform
  random walker under both actions.

``B_safe = {b_s | s not in S_green}``; the task is ``b(class) >= lambda_class`` within
``H`` steps and cost ``D`` (eqs. (4)-(6)).  The model is generated as a model-file mapping
(``docs/model_format.md``) and validated by the same code that reads model files, so
``activeclass export intruder`` writes exactly the model the solvers use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from ..core.explicit_problem import ExplicitProblem
from ..core.model import HMMDP, ModelError, Task
from ..core.model_file import model_from_dict
from .config import ConfigReader
from .env import Detection
from .grid import Cell, Grid, parse_ascii_map

#: Map characters beyond ``.`` and ``#``: sensitive zone, hiding cell, start cell.
GREEN, HIDING, START = "G", "H", "S"
ACTIONS = ("observe", "alarm")  # a1, a2
CLASSES = ("human", "animal")  # class 1, class 2
#: The uniform choice among the four moves, over the outcomes (north, east, south, west, stay).
UNIFORM_MOVES = np.array([0.25, 0.25, 0.25, 0.25, 0.0])
CONFIG_KEYS = {"name", "map", "gamma", "animal_wander", "costs", "thresholds", "prior", "horizon", "cost_bound"}


@dataclass(frozen=True)
class IntruderLayout:
    """The map: grid, ``S_green``, hiding and start cells, and the state of each free cell."""

    grid: Grid
    green: tuple[Cell, ...]
    hiding: Cell
    start: Cell
    state_cells: tuple[Cell, ...]  # state index -> cell

    @staticmethod
    def from_ascii(rows: list[str]) -> "IntruderLayout":
        grid, marks = parse_ascii_map(rows, GREEN + HIDING + START, where="intruder.map")
        for mark, what in ((HIDING, "hiding cell"), (START, "start cell")):
            if len(marks[mark]) != 1:
                raise ModelError(f"intruder.map: needs exactly one {what} {mark!r}, found {len(marks[mark])}")
        if not marks[GREEN]:
            raise ModelError(f"intruder.map: needs at least one sensitive cell {GREEN!r}")
        if marks[START][0] in marks[GREEN]:
            raise ModelError("intruder.map: the start cell must not be in S_green")
        labels = grid.components()
        free = grid.free_cells
        if len(set(labels[free].tolist())) != 1:
            lonely = grid.cell(free[labels[free] != labels[grid.index(marks[START][0])]][0])
            raise ModelError(f"intruder.map: free cell {lonely} is not connected to the start cell")
        cells = tuple(grid.cell(i) for i in free)
        return IntruderLayout(grid, tuple(marks[GREEN]), marks[HIDING][0], marks[START][0], cells)

    @staticmethod
    def state_label(cell: Cell) -> str:
        return f"r{cell[0]}c{cell[1]}"

    @property
    def state_names(self) -> tuple[str, ...]:
        return tuple(self.state_label(c) for c in self.state_cells)

    @cached_property
    def outcome_cells(self) -> np.ndarray:
        """``(S, 5)`` state reached by north, east, south, west, stay from each state."""
        grid = self.grid
        state_of = np.full(grid.n_cells, -1, dtype=np.int64)
        state_of[grid.free_cells] = np.arange(len(grid.free_cells))
        moves = grid.move_table[grid.free_cells]
        return np.column_stack([state_of[moves], np.arange(len(grid.free_cells))])

    def heading_for(self, targets: tuple[Cell, ...]) -> np.ndarray:
        """``(S, 5)`` intended distribution of a shortest-path walker towards ``targets``.

        Uniform over the moves that decrease the BFS distance to the nearest target (ties
        split evenly); ``stay`` on a target cell.
        """
        grid = self.grid
        dist = grid.distances_to(np.array([grid.index(c) for c in targets]))[grid.free_cells]
        outcome = self.outcome_cells
        closer = dist[outcome[:, :4]] == dist[:, None] - 1
        pi = np.zeros(outcome.shape)
        pi[:, :4] = closer
        pi[dist == 0, 4] = 1.0
        return pi / pi.sum(axis=1, keepdims=True)


def move_distribution(intended: np.ndarray, gamma: float) -> np.ndarray:
    """``(1 - gamma) pi + gamma * uniform(moves)``: the randomness of Section 5.2."""
    return (1.0 - gamma) * intended + gamma * UNIFORM_MOVES


def intruder_model(config: dict[str, Any]) -> tuple[dict[str, Any], IntruderLayout]:
    """The model-file mapping of an intruder configuration (validated key by key) and its map."""
    read = ConfigReader(config, "intruder")
    read.check_keys(CONFIG_KEYS)
    layout = IntruderLayout.from_ascii(read.raw("map"))
    gamma = read.number("gamma", 0.0, 1.0)
    wander = read.number("animal_wander", 0.0, 1.0)
    costs = {a: read.number(f"costs.{a}", 0.0) for a in read.mapping("costs", ACTIONS)}
    thresholds = {c: read.threshold(f"thresholds.{c}") for c in read.mapping("thresholds", CLASSES)}
    prior = {c: read.number(f"prior.{c}", 0.0, 1.0) for c in read.mapping("prior", CLASSES)}
    cost_bound = read.optional_number("cost_bound")

    to_green = layout.heading_for(layout.green)
    uniform = np.broadcast_to(UNIFORM_MOVES, to_green.shape)
    intended = {
        ("human", "observe"): to_green,
        ("human", "alarm"): layout.heading_for((layout.hiding,)),
        ("animal", "observe"): (1.0 - wander) * to_green + wander * uniform,
        ("animal", "alarm"): uniform,
    }
    names = layout.state_names
    outcome = layout.outcome_cells

    def table(pi: np.ndarray) -> dict[str, dict[str, float]]:
        probs = move_distribution(pi, gamma)
        rows = {}
        for s, name in enumerate(names):
            row = np.bincount(outcome[s], weights=probs[s], minlength=len(names))
            rows[name] = {names[t]: float(row[t]) for t in np.flatnonzero(row)}
        return rows

    models = [{"name": c, "prior": prior[c], "attributes": {"class": c},
               "transitions": {a: table(intended[(c, a)]) for a in ACTIONS}} for c in CLASSES]
    data = {
        "name": str(read.raw("name")),
        "description": "Intruder classification (Wu et al., Section 5.2), generated from config/scenarios/intruder.yaml",
        "states": list(names),
        "actions": list(ACTIONS),
        "initial_state": layout.state_label(layout.start),
        "costs": {s: dict(costs) for s in names},
        "attributes": ["class"],
        "models": models,
        "task": {
            "attribute": "class",
            "thresholds": thresholds,
            "unsafe_states": [layout.state_label(c) for c in layout.green],
            "horizon": read.integer("horizon"),
            "cost_bound": None if math.isinf(cost_bound) else cost_bound,
        },
        "metadata": {"scenario": "intruder", "map": list(read.raw("map")), "gamma": gamma, "animal_wander": wander},
    }
    return data, layout


class IntruderProblem(ExplicitProblem):
    """The intruder HMMDP with its map (for the simulator, the renderer and the ROS nodes)."""

    def __init__(self, model: HMMDP, task: Task, layout: IntruderLayout, config: dict[str, Any]):
        super().__init__(model, task)
        self.layout = layout
        self.config = config

    @staticmethod
    def from_config(config: dict[str, Any]) -> "IntruderProblem":
        data, layout = intruder_model(config)
        model, task = model_from_dict(data)
        return IntruderProblem(model, task, layout, config)

    def with_task(self, **changes) -> "IntruderProblem":
        return IntruderProblem(self.model, self.task.replace(**changes), self.layout, self.config)

    def target_cells(self, state: int) -> tuple[Cell, ...]:
        return (self.layout.state_cells[state],)

    def sensor_cell(self, state: int) -> Cell | None:
        return None

    def detections(self, state: int, observation: int) -> tuple[Detection, ...]:
        return ()

