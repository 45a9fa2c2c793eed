"""One closed-loop episode of online (receding-horizon) classification: the one episode loop.

From the initial node the planner picks an action, the true system moves, the belief is
updated with eq. (2) and the cost with eq. (3), until the node is terminal for the reason
:mod:`~activeclass_ros.core.outcome` gives.  :func:`play_episode` is the loop that
evaluation, the experiments, the Gymnasium-style environment's users and the tests run; a
per-step callback sees every step (the experiments draw frames with it).

The true system is a :class:`ModelWorld`: the hidden model ``i`` is drawn from the prior
``b_hat`` (or fixed) and moves with ``T_i`` and ``O_i``
(:meth:`~activeclass_ros.core.problem.ClassificationProblem.sample_world`).  With the model
drawn from the prior, the probability that an episode is classified is exactly the policy's
value ``P_mu(B_safe U^{<=H} G)`` (eq. (7)), so the classified rate of ``mu*`` estimates it.

Episodes are independent and seeded: episode ``k`` of seed ``s`` (:func:`seeded_episode`) takes
its randomness from ``SeedSequence(s, spawn_key=(k,))`` -- one stream for the world (the true
model and its moves), one for the planner (which is reset with it) -- so its result depends
on neither where it runs nor the order episodes finish in (:mod:`activeclass_ros.scaleout`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .outcome import Outcome
from .planner import Planner, PlanResult, terminal_result
from .problem import ClassificationProblem, Node


class ModelWorld:
    """The true system of one episode: one hidden model of ``problem``, moved with ``rng``.

    ``true_model`` fixes the model (an index); otherwise it is drawn from the prior with
    ``rng``, which then draws every transition and observation.
    """

    def __init__(self, problem: ClassificationProblem, rng: np.random.Generator, true_model: int | None = None):
        self.problem = problem
        self.rng = rng
        if true_model is None:
            priors = problem.priors
            true_model = int(rng.choice(len(priors), p=priors / priors.sum()))
        elif not 0 <= true_model < problem.n_models:
            raise ValueError(f"true model index {true_model} is outside 0..{problem.n_models - 1}")
        self.true_model = int(true_model)

    def step(self, state: int, action: int) -> tuple[int, int]:
        """Draw ``(s', z)`` after ``action`` in ``state`` from the true model."""
        return self.problem.sample_world(state, self.true_model, action, self.rng)


@dataclass(frozen=True)
class Step:
    """One step of an episode: the node planned at, the planner's answer and the node reached."""

    node: Node
    result: PlanResult
    next_node: Node
    observation: int  # the extra observation z received (-1: none)


@dataclass(frozen=True)
class EpisodeResult:
    """How one target episode ended, as every summary counts it (:mod:`~activeclass_ros.core.summary`).

    ``value`` is the classified value (empty unless ``outcome`` is ``CLASSIFIED``);
    ``true_value`` is the true model's value of the attribute (empty when unknown).
    ``latencies`` are seconds per decision: the planner's time offline, observation stamp ->
    action stamp online; ``planning_times`` are the planner's own seconds.
    """

    outcome: Outcome
    true_model: str = ""
    true_value: str = ""
    value: str = ""
    cost: float = 0.0
    steps: int = 0
    latencies: tuple[float, ...] = ()
    planning_times: tuple[float, ...] = ()
    simulations: int = 0

    @property
    def classified(self) -> bool:
        """The belief reached the goal ``G`` (the paper's success)."""
        return self.outcome == Outcome.CLASSIFIED

    @property
    def correct(self) -> bool:
        """Classified, with the value the true model has."""
        return self.classified and bool(self.true_value) and self.value == self.true_value

    @property
    def wrong(self) -> bool:
        """Classified, with a value the true model does not have."""
        return self.classified and bool(self.true_value) and self.value != self.true_value

    @property
    def decided(self) -> bool:
        """The episode ended with a decision (not timed out or aborted)."""
        return self.outcome not in (Outcome.TIMEOUT, Outcome.ABORTED, Outcome.MODEL_MISMATCH, Outcome.OPEN)


def play_episode(problem: ClassificationProblem, planner: Planner, world: ModelWorld,
                 planner_seed: int | None = None, on_step: Callable[[Step], None] | None = None) -> EpisodeResult:
    """One closed-loop episode from the initial node; the planner is reset (with ``planner_seed``) first.

    ``on_step(step)`` is called after each step, once the reached node is known.
    """
    planner.reset(planner_seed)
    node = problem.root()
    latencies: list[float] = []
    simulations = 0
    while (end := terminal_result(problem, node)) is None:
        result = planner.plan(node)
        if result.action is None:
            raise RuntimeError(f"planner {planner.name} returned no action at an open node ({result.reason})")
        latencies.append(result.seconds)
        simulations += result.simulations
        next_state, observation = world.step(node.state, result.action)
        next_node = problem.observe(node, result.action, next_state, observation)
        if on_step is not None:
            on_step(Step(node, result, next_node, observation))
        node = next_node
    attribute = problem.task.attribute
    value = problem.decision(node.belief)[0] if end.outcome == Outcome.CLASSIFIED else ""
    return EpisodeResult(end.outcome, problem.model_names[world.true_model],
                         problem.model_values[world.true_model][attribute], value, node.cost, node.step,
                         tuple(latencies), tuple(latencies), simulations)


def episode_streams(seed: int, index: int) -> tuple[np.random.Generator, int]:
    """The world's random generator and the planner's seed for episode ``index`` of ``seed``."""
    world, planner = np.random.SeedSequence(seed, spawn_key=(index,)).spawn(2)
    return np.random.default_rng(world), int(planner.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))


def seeded_episode(problem: ClassificationProblem, planner: Planner, seed: int, index: int,
                   true_model: int | None = None) -> EpisodeResult:
    """Episode ``index`` of ``seed`` (:func:`episode_streams`) with ``planner``."""
    world_rng, planner_seed = episode_streams(seed, index)
    return play_episode(problem, planner, ModelWorld(problem, world_rng, true_model), planner_seed)
