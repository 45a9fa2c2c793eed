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
from .georef import Georeference
from .grid import FREE, OBSTACLE, Cell, Grid, parse_ascii_map
from .nav2_map import SiteMap, load_nav2_map

#: Map characters beyond ``.`` and ``#``: sensitive zone, hiding cell, start cell.
GREEN, HIDING, START = "G", "H", "S"
ACTIONS = ("observe", "alarm")  # a1, a2
CLASSES = ("human", "animal")  # class 1, class 2
#: The uniform choice among the four moves, over the outcomes (north, east, south, west, stay).
UNIFORM_MOVES = np.array([0.25, 0.25, 0.25, 0.25, 0.0])
CONFIG_KEYS = {"name", "map", "gamma", "animal_wander", "costs", "thresholds", "prior", "horizon", "cost_bound",
               "map_file", "sensitive", "hiding", "start"}
#: Keys that name the map's special cells instead of its letters (``null``: the letter's cells).
PLACE_KEYS = {"sensitive": GREEN, "hiding": HIDING, "start": START}


@dataclass(frozen=True)
class IntruderLayout:
    """The map: grid, ``S_green``, hiding and start cells, and the state of each free cell."""

    grid: Grid
    green: tuple[Cell, ...]
    hiding: Cell
    start: Cell
    state_cells: tuple[Cell, ...]  # state index -> cell
    #: Where the grid lies in the map frame, for a map loaded from a ``map_file``; ``None`` for an
    #: ASCII map (the classifier's ``map_resolution``/``map_origin`` parameters place it).
    georeference: Georeference | None = None

    @staticmethod
    def from_ascii(rows: list[str], places: dict[str, Any] | None = None) -> "IntruderLayout":
        """The layout of an ASCII map; ``places`` (``sensitive``/``hiding``/``start`` as cells) replace
        the map's letters where given."""
        grid, marks = parse_ascii_map(rows, GREEN + HIDING + START, where="intruder.map")
        marks.update(_places(places or {}, None))
        return IntruderLayout.on_grid(grid, marks, "intruder.map")

    @staticmethod
    def from_site(site: SiteMap, places: dict[str, Any]) -> "IntruderLayout":
        """The layout of a Nav2 map (:mod:`.nav2_map`): its free cells, and the sensitive zone, hiding
        and start cells of ``places`` (cells, or metric polygons and points); free cells not connected
        to the start cell are obstacles (a real map has pockets the target cannot reach)."""
        missing = [key for key in PLACE_KEYS if places.get(key) is None]
        if missing:
            raise ModelError(f"intruder: with map_file, set {', '.join(missing)} (cells, or a polygon / a point in "
                             "metres; docs/scenarios.md)")
        marks = _places(places, site.georeference)
        grid = Grid(site.blocked.copy())
        start = marks[START]
        if len(start) == 1 and grid.is_free(start[0]):
            labels = grid.components()
            grid.blocked[labels.reshape(grid.blocked.shape) != labels[grid.index(start[0])]] = True
        return IntruderLayout.on_grid(Grid(grid.blocked), marks, f"intruder.map_file {str(site.path)!r}",
                                      site.georeference)

    @staticmethod
    def on_grid(grid: Grid, marks: dict[str, list[Cell]], where: str,
                georeference: Georeference | None = None) -> "IntruderLayout":
        for mark, what in ((HIDING, "hiding cell"), (START, "start cell")):
            if len(marks[mark]) != 1:
                raise ModelError(f"{where}: needs exactly one {what} {mark!r}, found {len(marks[mark])}")
        if not marks[GREEN]:
            raise ModelError(f"{where}: needs at least one sensitive cell {GREEN!r}")
        for mark, what in ((GREEN, "sensitive"), (HIDING, "hiding"), (START, "start")):
            for cell in marks[mark]:
                if not grid.is_free(cell):
                    raise ModelError(f"{where}: {what} cell {cell} is not a free cell of the "
                                     f"{grid.n_rows}x{grid.n_cols} map")
        if marks[START][0] in marks[GREEN]:
            raise ModelError(f"{where}: the start cell must not be in S_green")
        labels = grid.components()
        free = grid.free_cells
        if len(set(labels[free].tolist())) != 1:
            lonely = grid.cell(free[labels[free] != labels[grid.index(marks[START][0])]][0])
            raise ModelError(f"{where}: free cell {lonely} is not connected to the start cell")
        cells = tuple(grid.cell(i) for i in free)
        return IntruderLayout(grid, tuple(marks[GREEN]), marks[HIDING][0], marks[START][0], cells, georeference)

    def ascii_rows(self) -> list[str]:
        """The map in the ASCII form of ``config/scenarios/intruder.yaml``."""
        rows = [[OBSTACLE if b else FREE for b in row] for row in self.grid.blocked]
        for cells, mark in ((self.green, GREEN), ((self.hiding,), HIDING), ((self.start,), START)):
            for r, c in cells:
                rows[r][c] = mark
        return ["".join(row) for row in rows]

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
    places = {key: read.config.get(key) for key in PLACE_KEYS}
    map_file = read.config.get("map_file") or ""
    if not isinstance(map_file, str):
        raise read.fail("map_file", f"{map_file!r} is not a file name")
    layout = (IntruderLayout.from_site(load_nav2_map(map_file), places) if map_file
              else IntruderLayout.from_ascii(read.raw("map"), places))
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
        "metadata": {"scenario": "intruder", "map": layout.ascii_rows(), "gamma": gamma, "animal_wander": wander,
                     **({"map_file": map_file} if map_file else {})},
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


def _places(places: dict[str, Any], georeference: Georeference | None) -> dict[str, list[Cell]]:
    """The cells of the ``sensitive`` (``{cells: [[row, col], ...]}`` or ``{polygon: [[x, y], ...]}``),
    ``hiding`` and ``start`` (``{cell: [row, col]}`` or ``{point: [x, y]}``) keys given, by map letter;
    metric forms need a georeferenced map."""
    out: dict[str, list[Cell]] = {}
    for key, mark in PLACE_KEYS.items():
        spec = places.get(key)
        if spec is None:
            continue
        forms = ("cells", "polygon") if key == "sensitive" else ("cell", "point")
        if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in forms:
            raise ModelError(f"intruder.{key}: {spec!r} must be {{{forms[0]}: ...}} or {{{forms[1]}: ...}}")
        form, value = next(iter(spec.items()))
        if form in ("polygon", "point") and georeference is None:
            raise ModelError(f"intruder.{key}: a {form} in metres needs a map_file (an ASCII map has no "
                             f"georeference; give {forms[0]})")
        if form == "polygon":
            cells = georeference.polygon_cells(value)
        else:
            try:
                numbers = [[float(v) for v in pair] for pair in (value if form == "cells" else [value])]
            except (TypeError, ValueError):
                raise ModelError(f"intruder.{key}: {spec!r} is not {form} of numbers") from None
            if not all(len(pair) == 2 for pair in numbers):
                raise ModelError(f"intruder.{key}: {spec!r}: each {form[:4]} has two numbers")
            if form == "point":
                cell = georeference.cell_of(*numbers[0])
                if cell is None:
                    raise ModelError(f"intruder.{key}: point {value!r} is outside the map ({georeference.describe()})")
                cells = [cell]
            else:
                cells = [(int(r), int(c)) for r, c in numbers]
        if not cells:
            raise ModelError(f"intruder.{key}: {spec!r} names no cell")
        out[mark] = cells
    return out
