"""Simulated targets: what the simulator node plays, without ROS.

:class:`SimulatedTarget` plays one target from its true model with the domains'
Gymnasium-style :class:`~activeclass_ros.domains.env.ClassificationEnv` (a problem without a
grid, such as the medical example or any model file, gets an empty grid view), and
:class:`Simulation` runs the episodes of several targets and reports them as
:class:`~activeclass_ros.online.reports.TargetReport` values.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.problem import ClassificationProblem
from ..domains.env import ClassificationEnv, GridObservation
from ..domains.grid import Cell
from .reports import ORIGIN, DetectionReport, TargetReport, grid_of, point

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

    def __init__(self, problem: ClassificationProblem, target_id: str, max_steps: int, run_id: str = ""):
        self.problem = problem
        self.run_id = run_id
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
            terminated=obs.terminated, truncated=obs.step >= self.max_steps, scenario=self.problem.name,
            run_id=self.run_id)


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
    Every report carries ``run_id`` (the simulator node draws a new one at each start).
    A target is *active* from its step-0 report until the world ends its episode or
    :meth:`end_target` (the classifier's decision) stops it, and *undecided* until its
    decision arrives; :attr:`last_reports` holds each target's latest report of the episode
    (what is re-sent when the classifier stays silent).
    """

    def __init__(self, problem: ClassificationProblem, target_ids: tuple[str, ...], max_steps: int,
                 seed: int, true_model: str = "", run_id: str = ""):
        if not target_ids or len(set(target_ids)) != len(target_ids):
            raise ValueError(f"target ids {list(target_ids)}: need at least one, all distinct")
        self.problem = problem
        self.true_model = self._model_index(true_model) if true_model else None
        self.run_id = run_id
        self.targets = {tid: SimulatedTarget(problem, tid, max_steps, run_id) for tid in target_ids}
        self.seed: int | None = seed  # applied at the next episode start
        self.episode = -1  # none played yet
        self.active: set[str] = set()
        self.undecided: set[str] = set()
        self.last_reports: dict[str, TargetReport] = {}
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
        self.undecided = set(self.targets)
        self.last_reports = {r.target_id: r for r in reports}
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

    def check_action(self, target_id: str, episode: int, step: int, action: str, run_id: str = "") -> int:
        """The index of an action planned for ``target_id`` at ``step`` of this run; raises :class:`RejectedAction`."""
        target = self.targets.get(target_id)
        if target is None:
            raise RejectedAction(f"unknown target {target_id[:64]!r}")
        if run_id != self.run_id:
            raise RejectedAction(f"target {target_id!r}: action for run {run_id[:64]!r}, this is run {self.run_id!r}")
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
        self.last_reports[target_id] = report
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
        """The classifier decided ``target_id`` in ``episode``: stop it (False if it was decided already)."""
        if episode != self.episode or target_id not in self.undecided:
            return False
        self.active.discard(target_id)
        self.undecided.discard(target_id)
        return True
