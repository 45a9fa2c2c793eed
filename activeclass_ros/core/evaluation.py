"""Closed-loop evaluation: many episodes of :func:`~activeclass_ros.core.episode.play_episode`.

Episodes are independent and seeded: episode ``k`` of seed ``s`` takes its randomness from
``SeedSequence(s, spawn_key=(k,))`` -- one stream for the world (the true model and its
moves), one for the planner (which is reset with it) -- so the result depends on neither the
number of worker processes (``jobs``) nor the order the episodes run in.  The result is the
one summary of :mod:`~activeclass_ros.core.summary`.
"""

from __future__ import annotations

import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_all_start_methods, get_context

import numpy as np
from tqdm import tqdm

from .episode import EpisodeResult, ModelWorld, play_episode
from .planner import Planner
from .problem import ClassificationProblem
from .solvers import make_planner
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
             progress: bool | None = None, **options) -> dict:
    """Run ``episodes`` closed-loop episodes of the named planner and aggregate them.

    ``jobs > 1`` spreads the episodes over worker processes (each builds its own planner);
    ``progress`` (default: stderr is a terminal) shows a progress bar; ``options`` go to
    :func:`~activeclass_ros.core.solvers.make_planner`.  Returns the summary
    (:func:`~activeclass_ros.core.summary.summarise`).
    """
    if episodes < 1:
        raise ValueError(f"need at least one episode, got {episodes}")
    if true_model is not None and not 0 <= true_model < problem.n_models:
        raise ValueError(f"true model index {true_model} is outside 0..{problem.n_models - 1}")
    jobs = max(1, min(jobs, episodes))
    spec = (solver, samples, time_limit, options)
    chunks = _chunks(episodes, jobs)
    start = time.perf_counter()
    results: list[EpisodeResult] = []
    with tqdm(total=episodes, desc=f"{solver} episodes", unit="ep", file=sys.stderr,
              disable=not (sys.stderr.isatty() if progress is None else progress)) as bar:
        if jobs == 1:
            planner = _build_planner(problem, spec)
            for lo, hi in chunks:
                results += _run_range(problem, planner, true_model, seed, lo, hi)
                bar.update(hi - lo)
        else:
            with ProcessPoolExecutor(jobs, mp_context=_context(), initializer=_init_worker,
                                     initargs=(problem, spec)) as pool:
                futures = [pool.submit(_run_chunk, true_model, seed, lo, hi) for lo, hi in chunks]
                for future, (lo, hi) in zip(futures, chunks):
                    results += future.result()
                    bar.update(hi - lo)
    return summarise(results, time.perf_counter() - start)


# ---------------------------------------------------------------------- workers
def _build_planner(problem: ClassificationProblem, spec: tuple) -> Planner:
    solver, samples, time_limit, options = spec
    return make_planner(solver, problem, samples=samples, seed=0, time_limit=time_limit, **options)


def _run_range(problem: ClassificationProblem, planner: Planner, true_model: int | None, seed: int,
               lo: int, hi: int) -> list[EpisodeResult]:
    """Episodes ``lo .. hi - 1`` of ``seed`` with one planner (its caches serve them all)."""
    return [seeded_episode(problem, planner, seed, index, true_model) for index in range(lo, hi)]


_worker: dict = {}  # the problem and planner of a worker process


def _init_worker(problem: ClassificationProblem, spec: tuple) -> None:
    _worker.update(problem=problem, planner=_build_planner(problem, spec))


def _run_chunk(true_model: int | None, seed: int, lo: int, hi: int) -> list[EpisodeResult]:
    return _run_range(_worker["problem"], _worker["planner"], true_model, seed, lo, hi)


def _chunks(episodes: int, jobs: int) -> list[tuple[int, int]]:
    """Episode index ranges: about 8 per worker (balance) and at most 250 episodes each (progress)."""
    size = max(1, min(250, math.ceil(episodes / (8 * jobs))))
    return [(lo, min(lo + size, episodes)) for lo in range(0, episodes, size)]


def _context():
    """Fork where available (workers inherit compiled kernels and loaded models), else spawn."""
    return get_context("fork" if "fork" in get_all_start_methods() else "spawn")
