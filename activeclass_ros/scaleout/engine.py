"""The one engine that runs many seeded episodes: in process or as Dask tasks, resumable.

:meth:`EpisodeRunner.run` takes :class:`~activeclass_ros.scaleout.jobs.EpisodeJob` s and

1. reads back the episodes the results file already holds (``--resume``) and plans tasks for
   the blocks still missing some (:func:`~activeclass_ros.scaleout.jobs.plan_tasks`);
2. runs the tasks (:func:`~activeclass_ros.scaleout.jobs.run_task`) on the
   :class:`~activeclass_ros.scaleout.cluster.Cluster` -- here, one after the other, on local
   worker processes or on a Dask scheduler -- and takes them as they complete.  A worker that
   dies loses its running tasks, which run again on another worker (a new local pool, or the
   scheduler's other workers); a task's result arrives once, so every episode is counted once
   (an episode that arrives twice -- a rerun block -- is the same and is dropped);
3. appends every finished episode to the results file and moves the progress bar (episodes,
   classified so far, ETA);
4. returns the results of each job in episode order -- the same for any cluster and any
   order of completion.

Ctrl-C cancels what is left and raises :class:`Interrupted` with the completed part.
"""

from __future__ import annotations

import sys
import time
from contextlib import closing
from dataclasses import dataclass, field
from typing import Sequence

from tqdm import tqdm

from ..core.episode import EpisodeResult
from . import jobs as tasks
from .cluster import Cluster
from .jobs import EpisodeJob, TaskResult
from .results_file import ResultsFile


@dataclass
class JobResults:
    """What :meth:`EpisodeRunner.run` returns: each job's results in episode order.

    ``resumed`` episodes came from the results file; ``tasks`` ran now and spent
    ``task_seconds`` inside :func:`~activeclass_ros.scaleout.jobs.run_task` (summed over
    workers), against ``seconds`` of wall time on ``workers`` workers.
    """

    results: dict[str, list[EpisodeResult]]
    interrupted: bool = False
    resumed: int = 0
    tasks: int = 0
    task_seconds: float = 0.0
    seconds: float = 0.0
    workers: int = 1

    def all(self) -> list[EpisodeResult]:
        return [r for results in self.results.values() for r in results]


def is_interrupt(err: BaseException) -> bool:
    """Whether ``err`` is Ctrl-C: a ``KeyboardInterrupt``, or the ``SystemError`` CPython makes of one
    that landed while a compiled (numba) kernel was being called ("CPUDispatcher(...) returned a
    result with an exception set": the interrupt is its cause)."""
    while err is not None:
        if isinstance(err, KeyboardInterrupt):
            return True
        if not isinstance(err, SystemError):
            return False
        err = err.__cause__ or err.__context__
    return False


class Interrupted(KeyboardInterrupt):
    """Ctrl-C during a run: ``done`` holds the completed episodes (``summary``: their summary,
    where the caller made one)."""

    def __init__(self, done: JobResults, summary: dict | None = None):
        super().__init__("interrupted")
        self.done, self.summary = done, summary


@dataclass
class EpisodeRunner:
    """Runs episode jobs on ``cluster`` (default: this process), appending to ``results``.

    ``progress`` (default: stderr is a terminal) shows a tqdm bar.
    """

    cluster: Cluster = field(default_factory=Cluster)
    results: ResultsFile | None = None
    progress: bool | None = None

    def run(self, jobs: Sequence[EpisodeJob], desc: str = "episodes") -> JobResults:
        names = [job.name for job in jobs]
        if len(set(names)) != len(names):
            raise ValueError(f"job names must be unique in a run: {names}")
        start = time.perf_counter()
        found = self.results.declare(jobs) if self.results is not None else {}
        done: dict[tuple[str, int], EpisodeResult] = {
            (job.name, k): found[(job.name, k)] for job in jobs for k in range(job.episodes) if (job.name, k) in found}
        by_name = {job.name: job for job in jobs}
        total = sum(job.episodes for job in jobs)
        show = sys.stderr.isatty() if self.progress is None else self.progress
        stats = JobResults({}, resumed=len(done), workers=self.cluster.workers())
        with tqdm(total=total, initial=len(done), desc=desc, unit="ep", file=sys.stderr, disable=not show,
                  dynamic_ncols=True) as bar:
            classified = [sum(r.classified for r in done.values())]

            def take(task: TaskResult) -> None:
                before = len(done)
                for name, index, result in task.episodes:
                    if (name, index) in done:
                        continue
                    if self.results is not None:
                        self.results.append(by_name[name], index, result)
                    done[(name, index)] = result
                    classified[0] += result.classified
                stats.tasks += 1
                stats.task_seconds += task.seconds
                bar.set_postfix_str(f"classified {classified[0]}/{len(done)}", refresh=False)
                bar.update(len(done) - before)

            planned = tasks.plan_tasks(jobs, done, stats.workers)
            try:
                with closing(self.cluster.run(planned, tasks.run_task, tasks.prepare)) as finished:
                    for task in finished:
                        take(task)
            except (KeyboardInterrupt, SystemError) as err:
                if not is_interrupt(err):
                    raise
                stats.interrupted = True
        stats.results = {job.name: [done[(job.name, k)] for k in range(job.episodes) if (job.name, k) in done]
                         for job in jobs}
        stats.seconds = time.perf_counter() - start
        if stats.interrupted:
            raise Interrupted(stats)
        return stats
