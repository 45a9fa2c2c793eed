"""Closed-loop evaluation: many seeded episodes of one planner, aggregated into the one summary.

Episode ``k`` of seed ``s`` is :func:`~activeclass_ros.core.episode.seeded_episode` ``(s, k)``,
so the result depends on neither where the episodes run (this process, a local Dask cluster,
a remote one) nor the order they finish in; :func:`evaluate` runs them with the engine of
this sub-package and returns :func:`~activeclass_ros.core.summary.summarise`.
"""

from __future__ import annotations

from ..core.problem import ClassificationProblem
from ..core.solvers import PlannerSettings
from ..core.summary import summarise
from .cluster import Cluster
from .engine import EpisodeRunner, Interrupted
from .jobs import BATCH, EpisodeJob


def evaluate(problem: ClassificationProblem, settings: PlannerSettings, *, episodes: int, seed: int = 0,
             jobs: int = 1, true_model: int | None = None, progress: bool | None = None,
             runner: EpisodeRunner | None = None, identity: dict | None = None, batch: int | None = None) -> dict:
    """Run ``episodes`` closed-loop episodes of the planner ``settings`` describe and aggregate them.

    ``seed`` is the run's seed (the episodes' streams; each block's planner is built from
    ``settings`` and reset per episode).  The episodes run on ``runner`` (an
    :class:`~activeclass_ros.scaleout.engine.EpisodeRunner`: a cluster, a results file to
    stream to and resume from, a progress bar); without one, on ``jobs`` local workers
    (``1``: this process) with a progress bar when ``progress`` (default: stderr is a
    terminal).  ``batch`` is the episodes per block, each block with a fresh planner (default
    :data:`~activeclass_ros.scaleout.jobs.BATCH`; the result depends on it, see
    :mod:`~activeclass_ros.scaleout.jobs`).  ``identity`` names the problem in a results file.
    Returns the summary; Ctrl-C raises :class:`~activeclass_ros.scaleout.engine.Interrupted`
    with the summary of the completed episodes.
    """
    if episodes < 1:
        raise ValueError(f"need at least one episode, got {episodes}")
    if true_model is not None and not 0 <= true_model < problem.n_models:
        raise ValueError(f"true model index {true_model} is outside 0..{problem.n_models - 1}")
    if runner is not None and jobs != 1:
        raise ValueError("give either jobs or a runner, not both")
    job = EpisodeJob(f"{problem.name}/{settings.planner}", problem, settings, seed, episodes, true_model, identity,
                     BATCH if batch is None else batch)
    with Cluster(jobs) as cluster:
        try:
            done = (runner or EpisodeRunner(cluster, progress=progress)).run([job], desc=f"{settings.planner} episodes")
        except Interrupted as stop:
            raise Interrupted(stop.done, {**summarise(stop.done.all(), stop.done.seconds), "interrupted": True}) \
                from None
    return summarise(done.results[job.name], done.seconds)
