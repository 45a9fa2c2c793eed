"""Closed-loop evaluation: many episodes of :func:`~activeclass_ros.core.episode.play_episode`.

Episodes are independent and seeded: episode ``k`` of seed ``s`` takes its randomness from
``SeedSequence(s, spawn_key=(k,))`` -- one stream for the world (the true model and its
moves), one for the planner (which is reset with it) -- so the result depends on neither
where the episodes run (this process, local worker processes, a Dask cluster) nor the order
they finish in.  :func:`evaluate` runs them with the scale-out engine
(:mod:`activeclass_ros.scaleout`); the result is the one summary of
:mod:`~activeclass_ros.core.summary`.
"""

from __future__ import annotations

import numpy as np

from .episode import EpisodeResult, ModelWorld, play_episode
from .planner import Planner
from .problem import ClassificationProblem
from .summary import summarise


def episode_streams(seed: int, index: int) -> tuple[np.random.Generator, int]:
    """The world's random generator and the planner's seed for episode ``index``."""
    world, planner = np.random.SeedSequence(seed, spawn_key=(index,)).spawn(2)
    return np.random.default_rng(world), int(planner.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))


def seeded_episode(problem: ClassificationProblem, planner: Planner, seed: int, index: int,
                   true_model: int | None = None) -> EpisodeResult:
    """Episode ``index`` of ``seed`` (:func:`episode_streams`) with ``planner``."""
    world_rng, planner_seed = episode_streams(seed, index)
    return play_episode(problem, planner, ModelWorld(problem, world_rng, true_model), planner_seed)


def evaluate(problem: ClassificationProblem, solver: str, *, episodes: int, samples: int | None = None,
             seed: int = 0, jobs: int = 1, true_model: int | None = None, time_limit: float | None = None,
             progress: bool | None = None, runner=None, identity: dict | None = None, batch: int | None = None,
             **options) -> dict:
    """Run ``episodes`` closed-loop episodes of the named planner and aggregate them.

    The episodes run on ``runner`` (an :class:`~activeclass_ros.scaleout.engine.EpisodeRunner`:
    a cluster, a results file to stream to and resume from, a progress bar); without one, on
    ``jobs`` local worker processes (``1``: this process) with a progress bar when
    ``progress`` (default: stderr is a terminal).  ``batch`` is the episodes per block, each
    block with a fresh planner (default :data:`~activeclass_ros.scaleout.jobs.BATCH`; the
    result depends on it, see :mod:`~activeclass_ros.scaleout.jobs`).  ``identity`` names the
    problem in a results file; ``options`` go to :func:`~activeclass_ros.core.solvers.make_planner`.  Returns the
    summary (:func:`~activeclass_ros.core.summary.summarise`); Ctrl-C raises
    :class:`~activeclass_ros.scaleout.engine.Interrupted` with the summary of the completed
    episodes.
    """
    from ..scaleout.cluster import Cluster
    from ..scaleout.engine import EpisodeRunner, Interrupted
    from ..scaleout.jobs import BATCH, EpisodeJob, PlannerSpec

    if episodes < 1:
        raise ValueError(f"need at least one episode, got {episodes}")
    if true_model is not None and not 0 <= true_model < problem.n_models:
        raise ValueError(f"true model index {true_model} is outside 0..{problem.n_models - 1}")
    if runner is not None and jobs != 1:
        raise ValueError("give either jobs or a runner, not both")
    job = EpisodeJob(f"{problem.name}/{solver}", problem, PlannerSpec(solver, samples, time_limit,
                                                                      tuple(sorted(options.items()))),
                     seed, episodes, true_model, identity, BATCH if batch is None else batch)
    with Cluster(jobs) as cluster:
        try:
            done = (runner or EpisodeRunner(cluster, progress=progress)).run([job], desc=f"{solver} episodes")
        except Interrupted as stop:
            raise Interrupted(stop.done, {**summarise(stop.done.all(), stop.done.seconds), "interrupted": True}) \
                from None
    return summarise(done.results[job.name], done.seconds)
