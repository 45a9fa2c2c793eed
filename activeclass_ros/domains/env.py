"""Gymnasium-style simulators of the true world for the grid domains (what the ROS simulator wraps).

:class:`ClassificationEnv` owns its random generator, holds the *true* model (drawn from
the prior at :meth:`~ClassificationEnv.reset` or set with ``options={"true_model": ...}``)
and moves the world with the domain's ``sample_world``.  Its observations are small typed
records that map one-to-one onto ``activeclass_msgs/TargetObservation`` and
``TypeDetection``::

    env = ClassificationEnv(load_problem("intruder"))
    obs, info = env.reset(seed=1, options={"true_model": "human"})
    obs, info = env.step("observe")

There is no reward: the environment is the world, not the belief MDP.  Classification,
safety and the budget are judged by the classifier (``problem.outcome``) from the
observations, exactly as a deployed classifier would.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.episode import ModelWorld
from ..core.problem import ClassificationProblem
from .grid import Cell, centre


@dataclass(frozen=True)
class Detection:
    """One animal-type detection (``activeclass_msgs/TypeDetection``)."""

    animal_id: str
    observed_type: str
    distance: float
    line_of_sight: bool
    cell: Cell

    @property
    def position(self) -> tuple[float, float]:
        return centre(self.cell)


@dataclass(frozen=True)
class GridObservation:
    """What the sensors report after a reset or a step (``activeclass_msgs/TargetObservation``).

    ``state`` indexes the model's states; ``observation`` is the extra observation ``z``
    (-1 when the domain has none).  ``target_cells`` has one ``(row, col)`` per target
    (the intruder; each animal), ``sensor_cell`` is the UAV's cell (``None`` without one).
    ``terminated`` is true when the state itself is outside ``B_safe`` (the environment never
    truncates: the step limit is its user's, :class:`~activeclass_ros.online.simulation.SimulatedTarget`).
    """

    step: int
    last_action: str
    state: int
    state_name: str
    target_cells: tuple[Cell, ...]
    sensor_cell: Cell | None
    observation: int
    observation_name: str
    detections: tuple[Detection, ...] = field(default_factory=tuple)
    terminated: bool = False

    @property
    def target_positions(self) -> tuple[tuple[float, float], ...]:
        return tuple(centre(c) for c in self.target_cells)

    @property
    def sensor_position(self) -> tuple[float, float] | None:
        return None if self.sensor_cell is None else centre(self.sensor_cell)


class ClassificationEnv:
    """Simulator of one target (or group of targets) of a grid domain, Gymnasium style.

    ``problem`` is a grid domain: a :class:`ClassificationProblem` that also provides
    ``target_cells(state)``, ``sensor_cell(state)`` and ``detections(state, observation)``
    (:class:`~activeclass_ros.domains.intruder.IntruderProblem`,
    :class:`~activeclass_ros.domains.wildlife.WildlifeProblem`).
    """

    def __init__(self, problem: ClassificationProblem, true_model: str | int | None = None):
        self.problem = problem
        self._fixed_model = None if true_model is None else self._model_index(true_model)
        self._rng = np.random.default_rng()
        self._world: ModelWorld | None = None
        self.state = problem.initial_state
        self.steps = 0
        self.cost = 0.0

    @property
    def action_names(self) -> tuple[str, ...]:
        return self.problem.action_names

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[GridObservation, dict]:
        """Start an episode at the initial state; the true model is ``options["true_model"]``,
        the constructor's, or drawn from the prior ``b_hat``."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        options = dict(options or {})
        unknown = sorted(set(options) - {"true_model"})
        if unknown:
            raise ValueError(f"reset: unknown option {unknown[0]!r} (allowed: true_model)")
        fixed = self._fixed_model if options.get("true_model") is None else self._model_index(options["true_model"])
        self._world = ModelWorld(self.problem, self._rng, fixed)
        self.state, self.steps, self.cost = self.problem.initial_state, 0, 0.0
        return grid_observation(self.problem, self.state, -1, 0, ""), self._info()

    @property
    def true_model(self) -> int:
        """The index of this episode's true model (-1 before the first reset)."""
        return -1 if self._world is None else self._world.true_model

    def step(self, action: int | str) -> tuple[GridObservation, dict]:
        """Apply ``action`` (index or name) in the true model; returns the new observation."""
        if self._world is None:
            raise RuntimeError("step: call reset() first")
        a = self._action_index(action)
        self.cost += float(self.problem.action_costs(np.array([self.state]))[0, a])
        self.state, z = self._world.step(self.state, a)
        self.steps += 1
        return grid_observation(self.problem, self.state, z, self.steps, self.problem.action_names[a]), self._info()

    # ------------------------------------------------------------------------ helpers

    def _info(self) -> dict:
        m = self.true_model
        return {"true_model": self.problem.model_names[m], "true_values": dict(self.problem.model_values[m]),
                "cost": self.cost}

    def _model_index(self, model: str | int) -> int:
        return _index(model, self.problem.model_names, "true model")

    def _action_index(self, action: int | str) -> int:
        return _index(action, self.problem.action_names, "action")


def grid_observation(problem: ClassificationProblem, state: int, observation: int, step: int,
                     last_action: str) -> GridObservation:
    """What the sensors of grid domain ``problem`` report in ``state`` with observation ``z``."""
    return GridObservation(
        step=step, last_action=last_action, state=state, state_name=problem.state_name(state),
        target_cells=problem.target_cells(state), sensor_cell=problem.sensor_cell(state),
        observation=observation, observation_name=problem.observation_name(observation),
        detections=problem.detections(state, observation) if observation >= 0 else (),
        terminated=bool(problem.unsafe_states(np.array([state]))[0]),
    )


def _index(key: str | int, names: tuple[str, ...], what: str) -> int:
    """Index of ``key`` (a name from ``names`` or an index into it); ``ValueError`` otherwise."""
    if isinstance(key, str):
        if key not in names:
            raise ValueError(f"unknown {what} {key!r} (choose from {', '.join(names)})")
        return names.index(key)
    if not 0 <= int(key) < len(names):
        raise ValueError(f"{what} index {key} is outside 0..{len(names) - 1}")
    return int(key)
