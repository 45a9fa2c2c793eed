"""Simulated targets and the report format between simulator and classifier (no ROS).

A :class:`TargetReport` is the content of one ``activeclass_msgs/TargetObservation`` as plain
values.  :class:`SimulatedTarget` plays one target from its true model with the domains'
Gymnasium-style :class:`~activeclass_ros.domains.env.ClassificationEnv` (a problem without a
grid, such as the medical example or any model file, gets an empty grid view), and
:class:`Simulation` runs the episodes of several targets: together, what the simulator
node plays.  :class:`ReportDecoder` checks a report against the model and turns its names
back into the indices of eq. (2): what the classifier runs.

Positions are ``(x, y, 0)`` with ``(x, y)`` the centre of a ``(row, col)`` cell
(:func:`~activeclass_ros.domains.grid.centre`).  A report gives the target's cell in
``row``/``col`` when it has exactly one (the intruder), else ``-1``; the wildlife animals are
in ``detections``, the UAV in ``sensor_position``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .core.problem import ClassificationProblem
from .domains.env import ClassificationEnv, GridObservation
from .domains.grid import Cell, Grid, centre

Point = tuple[float, float, float]
ORIGIN: Point = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class DetectionReport:
    """One type detection of one animal by the sensor (``activeclass_msgs/TypeDetection``)."""

    animal_id: str
    observed_type: str
    distance: float
    line_of_sight: bool
    position: Point = ORIGIN


@dataclass(frozen=True)
class TargetReport:
    """What the simulator (a sensor) reports about one target after ``step`` actions."""

    target_id: str
    episode: int
    step: int
    state: str
    observation: str = ""  # the extra observation z; empty when the model has none
    last_action: str = ""  # the action applied to reach this step; empty at step 0
    row: int = -1
    col: int = -1
    position: Point = ORIGIN
    sensor_position: Point = ORIGIN
    detections: tuple[DetectionReport, ...] = ()
    terminal: bool = False  # the world ended the episode (step limit or unsafe state)
    scenario: str = ""


def point(cell: Cell) -> Point:
    x, y = centre(cell)
    return float(x), float(y), 0.0


def grid_of(problem: ClassificationProblem) -> Grid | None:
    """The grid of a grid domain (intruder, wildlife), ``None`` for other problems."""
    layout = getattr(problem, "layout", None)
    return None if layout is None else layout.grid


# ---------------------------------------------------------------------------- simulator side
class GridlessView:
    """A problem without cells seen as a grid domain with no cells (for ClassificationEnv)."""

    def __init__(self, problem: ClassificationProblem):
        self._problem = problem

    def __getattr__(self, name):
        return getattr(self._problem, name)

    def target_cells(self, state: int) -> tuple[Cell, ...]:
        return ()

    def sensor_cell(self, state: int) -> Cell | None:
        return None

    def detections(self, state: int, observation: int) -> tuple:
        return ()


class SimulatedTarget:
    """One target in its true model; the world ends an episode after ``max_steps`` steps or
    in an unsafe state (the intruder reached ``S_green``, the disease its late stage)."""

    def __init__(self, problem: ClassificationProblem, target_id: str, max_steps: int):
        self.problem = problem
        self.env = ClassificationEnv(problem if grid_of(problem) is not None else GridlessView(problem))
        self.target_id = target_id
        self.max_steps = max_steps
        self.episode = -1
        self.step_count = 0

    @property
    def true_model(self) -> int:
        return self.env.true_model

    def reset(self, episode: int, seed: int | None, true_model: int | None) -> TargetReport:
        """Start ``episode``: re-seed if ``seed`` is given; the true model, or one from the prior."""
        self.episode = episode
        observation, _ = self.env.reset(seed=seed, options={"true_model": true_model})
        return self._report(observation)

    def step(self, action: int) -> TargetReport:
        observation, _ = self.env.step(action)
        return self._report(observation)

    def _report(self, obs: GridObservation) -> TargetReport:
        self.step_count = obs.step
        cells = obs.target_cells
        return TargetReport(
            target_id=self.target_id, episode=self.episode, step=obs.step, state=obs.state_name,
            observation=obs.observation_name, last_action=obs.last_action,
            row=cells[0][0] if len(cells) == 1 else -1, col=cells[0][1] if len(cells) == 1 else -1,
            position=point(cells[0]) if len(cells) == 1 else ORIGIN,
            sensor_position=ORIGIN if obs.sensor_cell is None else point(obs.sensor_cell),
            detections=tuple(DetectionReport(d.animal_id, d.observed_type, float(d.distance), bool(d.line_of_sight),
                                             point(d.cell)) for d in obs.detections),
            terminal=obs.terminal or obs.step >= self.max_steps, scenario=self.problem.name)


class RejectedAction(ValueError):
    """An action message the simulation cannot apply (unknown target, stale step, ...)."""


@dataclass(frozen=True)
class GroundTruth:
    """The true model of one target in one episode (published for evaluation only)."""

    target_id: str
    episode: int
    model_name: str
    attributes: dict[str, str]


class Simulation:
    """Episodes of several simulated targets: what the simulator node plays, without ROS.

    Episode numbers increase; target ``k`` has its own random stream, seeded
    ``(seed, k)``, and its own true model, fixed by ``true_model`` or drawn from the prior.
    A target is *active* from its step-0 report until the world ends its episode or
    :meth:`end_target` (the classifier's decision) stops it.
    """

    def __init__(self, problem: ClassificationProblem, target_ids: tuple[str, ...], max_steps: int,
                 seed: int, true_model: str = ""):
        if not target_ids or len(set(target_ids)) != len(target_ids):
            raise ValueError(f"target ids {list(target_ids)}: need at least one, all distinct")
        self.problem = problem
        self.true_model = self._model_index(true_model) if true_model else None
        self.targets = {tid: SimulatedTarget(problem, tid, max_steps) for tid in target_ids}
        self.seed: int | None = seed  # applied at the next episode start
        self.episode = -1  # none played yet
        self.active: set[str] = set()
        self.queued: dict[str, tuple[int, int]] = {}  # timer mode: target -> (step, action)

    def _model_index(self, name: str) -> int:
        if name not in self.problem.model_names:
            raise ValueError(f"true model {name!r}: not one of {', '.join(self.problem.model_names)}")
        return self.problem.model_names.index(name)

    def start_episode(self, episode: int = 0, seed: int = -1, true_model: str = "") -> list[TargetReport]:
        """Start episode ``episode`` (0: the next number) for every target; their step-0 reports.

        ``seed >= 0`` restarts the random streams; ``true_model`` (empty: the configured one,
        else drawn from the prior) applies to every target.
        """
        number = self.episode + 1 if episode == 0 else episode
        if number <= self.episode:
            raise ValueError(f"episode {episode}: episode numbers must increase (last was {self.episode})")
        fixed = self._model_index(true_model) if true_model else self.true_model
        if seed >= 0:
            self.seed = seed
        self.episode = number
        reports = [target.reset(number, self._target_seed(k), fixed) for k, target in enumerate(self.targets.values())]
        self.seed = None
        self.active = {r.target_id for r in reports if not r.terminal}
        self.queued.clear()
        return reports

    def _target_seed(self, k: int) -> int | None:
        """The seed of target ``k``'s stream when the streams restart, else ``None`` (continue)."""
        return None if self.seed is None else int(np.random.SeedSequence([self.seed, k]).generate_state(1)[0])

    def ground_truth(self) -> list[GroundTruth]:
        """The true model of every target in the current episode."""
        problem = self.problem
        return [GroundTruth(tid, self.episode, problem.model_names[t.true_model], dict(problem.model_values[t.true_model]))
                for tid, t in self.targets.items()]

    def check_action(self, target_id: str, episode: int, step: int, action: str) -> int:
        """The index of an action planned for ``target_id`` at ``step``; raises :class:`RejectedAction`."""
        target = self.targets.get(target_id)
        if target is None:
            raise RejectedAction(f"unknown target {target_id!r}")
        if episode != self.episode or target_id not in self.active:
            raise RejectedAction(f"target {target_id!r}: episode {episode} is not running")
        if step != target.step_count:
            raise RejectedAction(f"target {target_id!r}: action for step {step}, the target is at step {target.step_count}")
        if action not in self.problem.action_names:
            raise RejectedAction(f"target {target_id!r}: unknown action {action!r}")
        return self.problem.action_names.index(action)

    def step(self, target_id: str, action: int) -> TargetReport:
        """Apply ``action`` to an active target; its next report."""
        report = self.targets[target_id].step(action)
        if report.terminal:
            self.active.discard(target_id)
        return report

    def queue(self, target_id: str, step: int, action: int) -> None:
        """Timer mode: ``action`` (checked) is to be applied to ``target_id`` at ``step``."""
        self.queued[target_id] = (step, action)

    def step_all(self, default_action: int) -> list[TargetReport]:
        """Timer mode: one step of every active target, with its queued action for its current
        step or else ``default_action``; their reports."""
        reports = []
        for target_id in sorted(self.active):
            step, action = self.queued.pop(target_id, (-1, default_action))
            reports.append(self.step(target_id, action if step == self.targets[target_id].step_count else default_action))
        return reports

    def end_target(self, target_id: str, episode: int) -> bool:
        """The classifier decided ``target_id`` in ``episode``: stop it (False if not active)."""
        if episode != self.episode or target_id not in self.active:
            return False
        self.active.discard(target_id)
        return True


# ---------------------------------------------------------------------------- classifier side
class InvalidReport(ValueError):
    """A report that does not decode against the model (the message says which field)."""


class Decoded(NamedTuple):
    """The indices of a report: state ``s'``, observation ``z`` (-1: none), applied action (-1 at step 0)."""

    state: int
    observation: int
    action: int


class ReportDecoder:
    """Validates a :class:`TargetReport` against the model; raises :class:`InvalidReport`."""

    def __init__(self, problem: ClassificationProblem):
        self.problem = problem
        self.actions = {a: i for i, a in enumerate(problem.action_names)}
        self.grid = grid_of(problem)

    def decode(self, report: TargetReport) -> Decoded:
        problem = self.problem
        self._check_numbers(report)
        try:
            state = problem.state_from_name(report.state)
        except ValueError as err:
            raise InvalidReport(f"state {report.state!r}: not a state of model {problem.name!r} ({err})") from None
        observation = -1
        if report.observation or report.step > 0:  # step 0 comes before any observation
            try:
                observation = problem.observation_from_name(report.observation)
            except ValueError as err:
                if not report.observation:
                    raise InvalidReport(f"observation: model {problem.name!r} emits one after every step; "
                                        "none given") from None
                raise InvalidReport(f"observation {report.observation!r}: not an observation of model "
                                    f"{problem.name!r} ({err})") from None
        self._check_cells(report, state, observation)
        if report.step == 0:
            return Decoded(state, observation, -1)
        action = self.actions.get(report.last_action)
        if action is None:
            raise InvalidReport(f"last_action {report.last_action!r}: not an action ({', '.join(problem.action_names)})")
        return Decoded(state, observation, action)

    def _check_numbers(self, report: TargetReport) -> None:
        """Positions finite and on the grid; a distance may be +inf (no line of sight), not NaN."""
        points = {"position": report.position, "sensor_position": report.sensor_position}
        for k, d in enumerate(report.detections):
            points[f"detections[{k}].position"] = d.position
            if math.isnan(d.distance):
                raise InvalidReport(f"detections[{k}].distance: NaN")
        for name, (x, y, z) in points.items():
            if not all(math.isfinite(v) for v in (x, y, z)):
                raise InvalidReport(f"{name}: ({x}, {y}, {z}) is not finite")
            if self.grid is not None and not (0 <= x <= self.grid.n_cols and 0 <= y <= self.grid.n_rows):
                raise InvalidReport(f"{name}: ({x}, {y}) is outside the {self.grid.n_rows}x{self.grid.n_cols} grid")

    def _check_cells(self, report: TargetReport, state: int, observation: int) -> None:
        """``row``/``col`` and the detections must be those of the state (and observation)."""
        cell = (report.row, report.col)
        if cell != (-1, -1):
            grid = self.grid
            if grid is None:
                raise InvalidReport(f"cell {cell}: model {self.problem.name!r} has no grid")
            if not grid.contains(cell):
                raise InvalidReport(f"cell {cell}: outside the {grid.n_rows}x{grid.n_cols} grid")
            cells = self.problem.target_cells(state)
            if len(cells) != 1 or tuple(cells[0]) != cell:
                raise InvalidReport(f"cell {cell}: not the cell of state {report.state!r}")
        if report.detections:
            expected = self.problem.detections(state, observation) if self.grid is not None and observation >= 0 else ()
            got = [(d.animal_id, d.observed_type, d.line_of_sight, d.position[:2]) for d in report.detections]
            want = [(d.animal_id, d.observed_type, d.line_of_sight, centre(d.cell)) for d in expected]
            if got != want:
                raise InvalidReport(f"detections: {got} disagree with state {report.state!r} and observation "
                                    f"{report.observation!r}")
