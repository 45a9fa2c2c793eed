"""Wildlife classification (paper Section 5.3): a UAV classifies two animals on an N x N grid.

World (deterministic given the layout, identical in the four models):

* the grid has random obstacles, each cell independently with probability
  ``obstacle_density`` (drawn from ``seed``, like everything in the layout);
* the UAV starts in a random free cell of the largest connected free region and moves
  north, east, south or west (the actions); a move into the border or an obstacle is
  a no-op.  Every move costs 1 (there is no cost bound by default);
* each animal starts in a random free cell with a random axis (vertical or horizontal) and
  heading, and walks back and forth *across the gridworld* along its axis (the paper: "move
  either vertically or horizontally back-and-forth across the gridworld"): at the border it
  turns around and steps the other way in the same step.  Obstacles block the camera's line
  of sight, not the animals' paths (an animal passes rocks and trees; a UAV cannot fly
  through them), so an animal's cell after ``k`` steps has a closed form (period
  ``2 (N - 1)``, :func:`_animal_cell_after`), which the default policy uses to intercept it.

Models: each animal is a ``kangaroo`` or ``other`` (prior ``kangaroo_prior``), so there are
four joint models ``t1+t2``.  They differ only in the observation ``z = (o_1, o_2)``
emitted after every step: ``o_j`` is correct with probability::

    acc(d) = max(max_accuracy - exp(-accuracy_decay / d), 0.5),   acc(0) = max_accuracy,

where ``d`` is the Euclidean distance between the cell centres of the UAV and animal ``j``
after the step, and ``acc = 0.5`` (a fair coin) when an obstacle blocks the line of sight
(the Bresenham line, :func:`~activeclass_ros.domains.grid.line_of_sight`).  With the
paper's constants ``acc(d) = 0.5`` for ``d >= 5.01``, so only obstacles within that radius
matter and they are looked up in a table of precomputed offsets.  The belief update is
eq. (2) with ``O_i(z | s')`` (the transition factor is common to all models and cancels).

State encoding (an ``int64``): with ``C = N^2`` cells and an animal's sub-state
``cell * 2 + heading`` (``heading`` 0: towards +row/+col, 1: towards -row/-col)::

    s = uav + C * (animal_1 + 2 C * animal_2).

The joint state is never enumerated: :meth:`WildlifeProblem.expand` computes the at most
four successors of many nodes at once and :meth:`WildlifeProblem.rollout` runs the rollouts
of MCTS, both in compiled kernels (numba; plain Python where it is missing).

Default policy (:meth:`WildlifeProblem.default_action`, also the policy of the rollouts and
of the ``heuristic`` planner): the motion of the animals is known, so the UAV flies to
*intercept* the nearest animal it still needs to classify -- the first cell of that
animal's path it can reach in time (Manhattan distance, ignoring obstacles) -- and then
shadows it, staying on its cell (accuracy 0.95, never blocked).  An animal needs observing
while its type's marginal belief is below ``sqrt(lambda)`` (joint attribute: the belief
factorises, so both marginals at ``sqrt(lambda)`` reach ``lambda``) or ``lambda`` (the
animal's own attribute; the other animal is ignored).  A move that shortens the distance
is taken (random among two, seeded); when obstacles block both, a random open move.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..core.model import THRESHOLD_TOLERANCE, Task
from ..core.problem import ClassificationProblem, Expansion, Node, _cost_slack
from .config import ConfigReader
from .env import Detection
from .georef import Georeference
from .grid import MOVES, Cell, Grid, line_cells, line_of_sight, random_obstacles
from .nav2_map import SiteMap, load_nav2_map
from .wildlife_kernels import _accuracies, _default_action, _expand, _likelihood_table, _pair_accuracy, _rollout

TYPES = ("kangaroo", "other")
ANIMALS = ("animal_1", "animal_2")
ACTIONS = tuple(name for name, _ in MOVES)
ATTRIBUTES = ("joint",) + ANIMALS
CONFIG_KEYS = {"name", "grid_size", "obstacle_density", "seed", "attribute", "threshold", "kangaroo_prior",
               "max_accuracy", "accuracy_decay", "horizon", "cost_bound", "map_file"}
#: The largest grid whose joint state fits the int64 encoding comfortably.
MAX_GRID_SIZE = 1000
#: The default policy's cache of distance fields: at most this many targets' fields ...
FIELD_CACHE_ROWS = 64
#: ... and this many cells in all (8 MiB; one field where a grid has more cells).
FIELD_CACHE_CELLS = 1 << 20
_STATE_NAME = re.compile(r"uav=r(\d+)c(\d+) a1=r(\d+)c(\d+)([NESW]) a2=r(\d+)c(\d+)([NESW])")


@dataclass(frozen=True)
class DetectionModel:
    """``acc(d) = max(max_accuracy - exp(-decay / d), 0.5)``, ``acc(0) = max_accuracy`` (Sec. 5.3)."""

    max_accuracy: float = 0.95
    decay: float = 4.0

    @property
    def radius(self) -> float:
        """Distance from which ``acc = 0.5``: ``decay / ln(1 / (max_accuracy - 0.5))``."""
        return self.decay / math.log(1.0 / (self.max_accuracy - 0.5))

    def accuracy(self, distance: np.ndarray) -> np.ndarray:
        d = np.asarray(distance, dtype=float)
        with np.errstate(divide="ignore"):
            acc = self.max_accuracy - np.exp(-self.decay / d)
        return np.maximum(np.where(d > 0, acc, self.max_accuracy), 0.5)


@dataclass(frozen=True)
class WildlifeLayout:
    """Obstacles, the UAV's start, and each animal's start cell, axis (0: vertical) and heading."""

    grid: Grid
    uav_start: Cell
    animal_starts: tuple[Cell, Cell]
    animal_axes: tuple[int, int]
    animal_headings: tuple[int, int]  # 0: towards +row/+col, 1: towards -row/-col
    #: Where the grid lies in the map frame, for a ``map_file`` map; ``None`` for a drawn grid.
    georeference: Georeference | None = None

    @staticmethod
    def random(size: int, density: float, seed: int) -> "WildlifeLayout":
        """Draw a layout; the UAV starts in the largest connected free region."""
        rng = np.random.default_rng(seed)
        return WildlifeLayout.on_grid(random_obstacles(size, density, rng), rng, f"seed {seed} gives a grid")

    @staticmethod
    def on_site(site: SiteMap, seed: int) -> "WildlifeLayout":
        """A Nav2 map's obstacles (:mod:`.nav2_map`: occupied and unknown cells), the starts drawn from ``seed``."""
        layout = WildlifeLayout.on_grid(Grid(site.blocked), np.random.default_rng(seed), f"map_file {str(site.path)!r} has")
        return replace(layout, georeference=site.georeference)

    @staticmethod
    def on_grid(grid: Grid, rng: np.random.Generator, where: str) -> "WildlifeLayout":
        """The UAV's start in the largest connected free region, the animals' starts, axes and headings."""
        free = grid.free_cells
        if len(free) == 0:
            raise ValueError(f"wildlife: {where} without free cells (lower obstacle_density)")
        labels = grid.components()
        largest = np.bincount(labels[free]).argmax()
        uav = grid.cell(rng.choice(free[labels[free] == largest]))
        animals = tuple(grid.cell(c) for c in rng.choice(free, size=2))
        axes = tuple(int(x) for x in rng.integers(0, 2, size=2))
        headings = tuple(int(x) for x in rng.integers(0, 2, size=2))
        return WildlifeLayout(grid, uav, animals, axes, headings)


class WildlifeProblem(ClassificationProblem):
    """The belief MDP of Section 5.3 over integer-encoded joint states."""

    def __init__(self, layout: WildlifeLayout, detection: DetectionModel, task: Task,
                 kangaroo_prior: float = 0.5, name: str = "wildlife"):
        self.layout = layout
        self.detection = detection
        self.name = name
        self.model_names = tuple(f"{a}+{b}" for a in TYPES for b in TYPES)
        self.model_values = tuple({"joint": f"{a}+{b}", ANIMALS[0]: a, ANIMALS[1]: b} for a in TYPES for b in TYPES)
        single = np.array([kangaroo_prior, 1.0 - kangaroo_prior])
        self.priors = np.outer(single, single).ravel()
        self.action_names = ACTIONS
        grid = layout.grid
        self.n_cells = grid.n_cells
        self._uav_next = grid.move_table
        self._animal_next = np.stack([self._bounce_table(axis) for axis in layout.animal_axes])
        subs = [grid.index(c) * 2 + h for c, h in zip(layout.animal_starts, layout.animal_headings)]
        self.initial_state = self.encode(grid.index(layout.uav_start), *subs)
        self._world = (self.n_cells, self._uav_next, self._animal_next)  # arguments of the kernels
        self._sight = self._sight_table()
        super().__init__(task)
        self._policy = self._policy_arguments()

    # ------------------------------------------------------------------ state encoding
    def encode(self, uav: int | np.ndarray, animal_1: int | np.ndarray, animal_2: int | np.ndarray) -> int | np.ndarray:
        """The state of the UAV cell and the animals' sub-states; works on ints and arrays."""
        c = self.n_cells
        return uav + c * (animal_1 + 2 * c * animal_2)

    def decode(self, state: int | np.ndarray) -> tuple:
        """``(uav cell, animal_1 sub-state, animal_2 sub-state)``; works on ints and arrays."""
        c = self.n_cells
        rest, uav = divmod(state, c)
        animal_2, animal_1 = divmod(rest, 2 * c)
        return uav, animal_1, animal_2

    def _bounce_table(self, axis: int) -> np.ndarray:
        """``(2C,)`` next sub-state of a back-and-forth walker along ``axis`` (0: vertical) that
        turns at the border only (obstacles do not stop animals)."""
        forward, backward = (2, 0) if axis == 0 else (1, 3)  # MOVES: north, east, south, west
        moves = Grid(np.zeros_like(self.layout.grid.blocked)).move_table
        cells = np.arange(self.n_cells)
        out = np.empty(2 * self.n_cells, dtype=np.int64)
        for heading, (ahead, behind) in enumerate(((forward, backward), (backward, forward))):
            step = moves[:, ahead]
            back = moves[:, behind]
            go_on = step != cells
            turn = np.where(back != cells, back, cells)
            out[cells * 2 + heading] = np.where(go_on, step * 2 + heading, turn * 2 + (1 - heading))
        return out

    def next_states(self, states: np.ndarray, action: int) -> np.ndarray:
        """The deterministic successor of each state under ``action``."""
        uav, a1, a2 = self.decode(np.asarray(states, dtype=np.int64))
        return self.encode(self._uav_next[uav, action], self._animal_next[0][a1], self._animal_next[1][a2])

    # ------------------------------------------------------------------ detection model
    def _sight_table(self) -> tuple:
        """The detection kernels' arguments: the accuracy (with line of sight) and the in-between
        cells of every offset within range, as padded arrays, and the obstacles."""
        reach = int(math.floor(self.detection.radius)) if self.detection.max_accuracy > 0.5 else 0
        span = np.arange(-reach, reach + 1)
        dr, dc = np.meshgrid(span, span, indexing="ij")
        accuracy = self.detection.accuracy(np.hypot(dr, dc)).ravel()
        between = [line_cells((0, 0), (int(r), int(c)))[1:-1] for r, c in zip(dr.ravel(), dc.ravel())]
        width = max(1, max(len(b) for b in between))
        cells = np.zeros((len(between), width, 2), dtype=np.int64)
        valid = np.zeros((len(between), width), dtype=bool)
        for k, line in enumerate(between):
            if line:
                cells[k, :len(line)] = line
                valid[k, :len(line)] = True
        grid = self.layout.grid
        return grid.n_cols, reach, accuracy, cells, valid, grid.blocked

    def accuracies(self, uav: np.ndarray, animal: np.ndarray) -> np.ndarray:
        """Probability that an animal's type is observed correctly, per (UAV cell, animal cell) pair."""
        return _accuracies(np.asarray(uav, dtype=np.int64), np.asarray(animal, dtype=np.int64), *self._sight)

    def detection_accuracies(self, states: np.ndarray) -> np.ndarray:
        """``(n, 2)`` accuracy of each animal's observation in each state (UAV after the move)."""
        uav, a1, a2 = self.decode(np.asarray(states, dtype=np.int64))
        return np.column_stack([self.accuracies(uav, a1 // 2), self.accuracies(uav, a2 // 2)])

    def observation_likelihood(self, states: np.ndarray) -> np.ndarray:
        """``O_i(z | s')`` for each state: ``(n, 4 models, 4 observations)``."""
        return _likelihood_table(self.detection_accuracies(states))

    # ------------------------------------------------------------------ ClassificationProblem
    def action_costs(self, states: np.ndarray) -> np.ndarray:
        return np.ones((len(np.atleast_1d(states)), len(ACTIONS)))

    def unsafe_states(self, states: np.ndarray) -> np.ndarray:
        return np.zeros(len(np.atleast_1d(states)), dtype=bool)

    def expand(self, states: np.ndarray, beliefs: np.ndarray, action: int) -> Expansion:
        """The successors of eqs. (1)-(2), compiled.  Outcomes that differ only in the type
        reported for an animal seen at accuracy 0.5 have the same posterior and are merged into
        one (whose ``observation`` reports that animal as a kangaroo)."""
        parent, prob, nxt, z, posterior = _expand(np.asarray(states, dtype=np.int64), np.asarray(beliefs, dtype=float),
                                                  action, *self._world, *self._sight)
        return Expansion(parent=parent, prob=prob, next_state=nxt, observation=z, next_belief=posterior)

    def likelihood(self, state: int, action: int, next_state: int, observation: int) -> np.ndarray:
        if int(self.next_states(np.array([state]), action)[0]) != next_state:
            return np.zeros(4)
        if not 0 <= observation < 4:
            raise ValueError(f"wildlife: observation {observation} is outside 0..3")
        return self.observation_likelihood(np.array([next_state]))[0, :, observation]

    def sample_world(self, state: int, model: int, action: int, rng: np.random.Generator) -> tuple[int, int]:
        nxt = int(self.next_states(np.array([state]), action)[0])
        uav, a1, a2 = self.decode(nxt)
        z = 0
        for j, sub in enumerate((a1, a2)):
            true_type = (model >> (1 - j)) & 1
            correct = rng.random() < _pair_accuracy(uav, sub // 2, *self._sight)
            z = 2 * z + (true_type if correct else 1 - true_type)
        return nxt, z

    def rollout(self, node: Node, rng: np.random.Generator) -> tuple[float, int]:
        """Simulate of Algorithm 3 from ``node``: the default policy until a terminal node.

        Returns ``(1.0, steps)`` if the belief reaches ``G`` within the horizon (and the cost
        bound) after ``steps`` moves, else ``(0.0, steps)``.  Each step takes
        :meth:`default_action`, draws ``s'`` and ``z`` from eq. (1) -- the model from the
        belief, then its observation -- and applies eq. (2), in a compiled loop.
        """
        uniforms = rng.random(4 * max(self.horizon - node.step, 0))
        limit = self.cost_bound + _cost_slack(self.cost_bound)
        reward, steps = _rollout(node.state, np.asarray(node.belief, dtype=float), node.cost, node.step, uniforms,
                                 self.horizon, limit, self.goal_matrix, self.goal_thresholds - THRESHOLD_TOLERANCE,
                                 *self._world, *self._sight, *self._policy)
        return float(reward), int(steps)

    def default_action(self, node: Node, rng: np.random.Generator) -> int:
        """The informed default policy (module docstring): intercept, then shadow, the nearest
        animal whose type is not settled yet; ``rng`` breaks ties between equally short moves."""
        return int(_default_action(int(node.state), np.asarray(node.belief, dtype=float), rng.random(),
                                   self.n_cells, self._uav_next, *self._policy))

    def _policy_arguments(self) -> tuple:
        """The default policy's kernel arguments: the grid shape, the animals' axes, which
        animals the attribute asks about, the marginal confidence that settles one, and the
        navigation's scratch: the cache of distance fields (:data:`FIELD_CACHE_CELLS` cells in all,
        at most :data:`FIELD_CACHE_ROWS` targets), the search queue, and the cache's index."""
        attribute, level = self.task.attribute, float(max(self.goal_thresholds))
        if attribute == "joint":
            relevant, level = np.array([True, True]), math.sqrt(level)
        else:
            relevant = np.array([name == attribute for name in ANIMALS])
        grid = self.layout.grid
        rows = max(1, min(FIELD_CACHE_ROWS, FIELD_CACHE_CELLS // self.n_cells))
        return (grid.n_rows, grid.n_cols, np.array(self.layout.animal_axes, dtype=np.int64), relevant, level,
                np.empty((rows, self.n_cells), dtype=np.int64), np.zeros(self.n_cells, dtype=np.int64),
                np.full(self.n_cells, -1, dtype=np.int64), np.full(rows, -1, dtype=np.int64),
                np.zeros(1, dtype=np.int64))

    # ------------------------------------------------------------------ names and grid view
    def state_name(self, state: int) -> str:
        uav, *subs = self.decode(int(state))
        grid = self.layout.grid
        heads = []
        for j, sub in enumerate(subs):
            axis = self.layout.animal_axes[j]
            arrow = ("S", "N")[sub % 2] if axis == 0 else ("E", "W")[sub % 2]
            heads.append("a{}=r{}c{}{}".format(j + 1, *grid.cell(sub // 2), arrow))
        return "uav=r{}c{} ".format(*grid.cell(uav)) + " ".join(heads)

    def state_from_name(self, name: str) -> int:
        """Inverse of :meth:`state_name` (for decoding reports); raises ``ValueError``."""
        match = _STATE_NAME.fullmatch(name.strip())
        grid = self.layout.grid
        if match is None:
            raise ValueError(f"wildlife state {name!r}: expected 'uav=r<row>c<col> a1=r<row>c<col><N|E|S|W> a2=...'")
        r, c, r1, c1, h1, r2, c2, h2 = match.groups()
        subs = []
        for j, (row, col, head) in enumerate(((r1, c1, h1), (r2, c2, h2))):
            axis_heads = "SN" if self.layout.animal_axes[j] == 0 else "EW"
            if head not in axis_heads:
                raise ValueError(f"wildlife state {name!r}: animal {j + 1} walks {'NS' if axis_heads == 'SN' else 'EW'}")
            subs.append((int(row), int(col), axis_heads.index(head)))
        if not grid.is_free((int(r), int(c))):
            raise ValueError(f"wildlife state {name!r}: UAV cell ({r}, {c}) is outside the grid or an obstacle")
        for row, col, _ in subs:  # animals walk over obstacles
            if not grid.contains((row, col)):
                raise ValueError(f"wildlife state {name!r}: animal cell ({row}, {col}) is outside the grid")
        return self.encode(grid.index((int(r), int(c))), *(grid.index((row, col)) * 2 + h for row, col, h in subs))

    def observation_from_name(self, name: str) -> int:
        """Inverse of :meth:`observation_name`; raises ``ValueError``."""
        for z in range(4):
            if self.observation_name(z) == name.strip():
                return z
        raise ValueError(f"wildlife observation {name!r}: expected e.g. {self.observation_name(1)!r}")

    def observation_name(self, observation: int) -> str:
        if observation < 0:
            return ""
        return ",".join(f"{ANIMALS[j]}={TYPES[(observation >> (1 - j)) & 1]}" for j in range(2))

    def target_cells(self, state: int) -> tuple[Cell, ...]:
        _, a1, a2 = self.decode(int(state))
        return self.layout.grid.cell(a1 // 2), self.layout.grid.cell(a2 // 2)

    def sensor_cell(self, state: int) -> Cell | None:
        return self.layout.grid.cell(self.decode(int(state))[0])

    def detections(self, state: int, observation: int) -> tuple[Detection, ...]:
        uav = self.sensor_cell(state)
        out = []
        for j, cell in enumerate(self.target_cells(state)):
            distance = math.dist(uav, cell)
            out.append(Detection(ANIMALS[j], TYPES[(observation >> (1 - j)) & 1], distance,
                                 line_of_sight(self.layout.grid, uav, cell), cell))
        return tuple(out)

    @staticmethod
    def from_config(config: dict[str, Any]) -> "WildlifeProblem":
        read = ConfigReader(config, "wildlife")
        read.check_keys(CONFIG_KEYS)
        size = read.integer("grid_size", 2, MAX_GRID_SIZE)
        map_file = read.config.get("map_file") or ""
        if not isinstance(map_file, str):
            raise read.fail("map_file", f"{map_file!r} is not a file name")
        if map_file:  # the site's obstacles instead of grid_size and obstacle_density
            site = load_nav2_map(map_file)
            if max(site.blocked.shape) > MAX_GRID_SIZE:
                raise read.fail("map_file", f"{site.blocked.shape[0]}x{site.blocked.shape[1]} cells: at most "
                                            f"{MAX_GRID_SIZE} a side")
            layout = WildlifeLayout.on_site(site, read.integer("seed"))
        else:
            layout = WildlifeLayout.random(size, read.number("obstacle_density", 0.0, 0.9), read.integer("seed"))
        detection = DetectionModel(read.number("max_accuracy", 0.5, 1.0), read.number("accuracy_decay", 0.0))
        attribute = read.raw("attribute")
        if attribute not in ATTRIBUTES:
            raise read.fail("attribute", f"{attribute!r} is not one of {', '.join(ATTRIBUTES)}")
        threshold = read.threshold("threshold")
        values = [f"{a}+{b}" for a in TYPES for b in TYPES] if attribute == "joint" else list(TYPES)
        task = Task(attribute=attribute, thresholds={v: threshold for v in values},
                    horizon=read.integer("horizon"), cost_bound=read.optional_number("cost_bound"))
        prior = read.number("kangaroo_prior", 0.0, 1.0)
        return WildlifeProblem(layout, detection, task, prior, name=str(read.raw("name")))

