"""Where the episodes run: this process, local worker processes, or a running Dask scheduler.

* ``Cluster()`` (``--jobs 1``): in this process, one task after the other;
* ``Cluster(jobs=N)``: a pool of ``N`` local worker processes, each a copy of this process
  made with ``fork`` (on Linux; elsewhere spawned), so a worker starts in milliseconds with
  every module imported and the problem and planner kernels this process loaded
  (:func:`~activeclass_ros.scaleout.jobs.prepare`); a run of fewer than two tasks stays in
  this process, where a pool has nothing to share out.  The episodes are mostly Python
  (the planners' Python side, the episode loop), which holds the GIL, so threads would not
  run them in parallel; processes do.  A Dask ``LocalCluster`` took seconds to start (9.5 s
  measured under load) and ~37 ms per task, which made small runs slower with more jobs;
* ``Cluster(scheduler="tcp://HOST:PORT")``: a running Dask scheduler (``dask scheduler`` with
  ``dask worker`` processes, or one that dask-jobqueue / dask-kubernetes started).

``distributed`` is imported only for a scheduler.  A local worker that dies breaks the pool:
the tasks whose results had not arrived run again on a new pool (their episodes come out the
same), up to :data:`POOL_RESTARTS` times.  Use it as a context manager: the connection to a
scheduler is closed at the end.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import sys
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Callable, Iterator, Sequence, TypeVar

#: Seconds to wait for a scheduler to answer.
CONNECT_TIMEOUT = 10
#: New pools a run may start after local workers died, before it gives up.
POOL_RESTARTS = 3

T = TypeVar("T")
R = TypeVar("R")


class Cluster:
    """Where an :class:`~activeclass_ros.scaleout.engine.EpisodeRunner` runs its tasks."""

    def __init__(self, jobs: int = 1, scheduler: str | None = None):
        if jobs < 1:
            raise ValueError(f"--jobs must be at least 1, got {jobs}")
        if scheduler is not None and jobs != 1:
            raise ValueError("give either --jobs (local workers) or --scheduler (a running one), not both")
        self.jobs, self.scheduler = jobs, scheduler
        self._client = None

    @property
    def in_process(self) -> bool:
        """No workers at all: every task runs here, one after the other."""
        return self.jobs == 1 and self.scheduler is None

    def describe(self) -> str:
        if self.scheduler is not None:
            return f"scheduler {self.scheduler}"
        return "this process" if self.in_process else f"{self.jobs} local worker processes"

    def client(self):
        """The ``distributed.Client`` of the scheduler (connected on first use)."""
        if self.scheduler is None:
            raise ValueError("no scheduler: the local workers are not a Dask cluster")
        if self._client is None:
            from distributed import Client

            logging.getLogger("distributed").setLevel(logging.DEBUG if os.environ.get("ACTIVECLASS_DEBUG")
                                                      else logging.ERROR)
            try:
                self._client = Client(self.scheduler, timeout=CONNECT_TIMEOUT, set_as_default=False)
            except (OSError, TimeoutError) as err:
                raise ValueError(f"--scheduler {self.scheduler}: cannot connect ({err})") from None
        return self._client

    def workers(self) -> int:
        """Tasks that can run at once (1 in process; for a scheduler without workers yet, 1)."""
        if self.scheduler is None:
            return self.jobs
        return max(1, sum(self.client().nthreads().values()))

    def run(self, tasks: Sequence[T], function: Callable[[T], R], prepare: Callable[[T], None] | None = None
            ) -> Iterator[R]:
        """``function(task)`` of every task, yielded as each completes (in order when in process).

        ``prepare(task)``, called here for every task before local workers are forked, loads
        what they would otherwise each load again (problems, kernels).  Closing the iterator
        (Ctrl-C in the caller) cancels the tasks not started.
        """
        if self.scheduler is not None:
            yield from self._run_on_scheduler(tasks, function)
        elif self.jobs == 1 or len(tasks) < 2:
            for task in tasks:
                yield function(task)
        else:
            if prepare is not None:
                for task in tasks:
                    prepare(task)
            yield from self._run_on_pool(tasks, function, min(self.jobs, len(tasks)))

    def _run_on_pool(self, tasks: Sequence[T], function: Callable[[T], R], workers: int) -> Iterator[R]:
        # fork on Linux (where it is the default and safe with numba); elsewhere the platform's
        # default (spawn): each worker then imports and loads for itself
        context = multiprocessing.get_context("fork" if sys.platform.startswith("linux") else None)
        pending = dict(enumerate(tasks))
        for restart in range(POOL_RESTARTS + 1):
            pool = ProcessPoolExecutor(workers, mp_context=context, initializer=_ignore_ctrl_c)
            try:
                futures = {pool.submit(function, task): k for k, task in pending.items()}
                while futures:
                    done, _ = wait(futures, return_when=FIRST_COMPLETED)
                    for future in done:
                        result = future.result()  # BrokenProcessPool: a worker died
                        del pending[futures.pop(future)]
                        yield result
                return
            except BrokenProcessPool:
                logging.getLogger(__name__).warning("a local worker process died: %d task(s) run again",
                                                    len(pending))
            finally:
                if pending:  # stopped early (Ctrl-C, a failed task, a dead worker): stop the running tasks too
                    _terminate_workers(pool)
                pool.shutdown(wait=False, cancel_futures=True)
        raise RuntimeError(f"local worker processes died {POOL_RESTARTS + 1} times; {len(pending)} task(s) not run")

    def _run_on_scheduler(self, tasks: Sequence[T], function: Callable[[T], R]) -> Iterator[R]:
        from distributed import as_completed

        client = self.client()
        futures = [client.submit(function, task, pure=False) for task in tasks]
        try:
            for future in as_completed(futures, loop=client.loop):
                yield future.result()
        finally:
            client.cancel([f for f in futures if not f.done()])

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
        self._client = None

    def __enter__(self) -> "Cluster":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _terminate_workers(pool: ProcessPoolExecutor) -> None:
    """SIGTERM the pool's workers (``terminate_workers`` from Python 3.14; before, its processes)."""
    terminate = getattr(pool, "terminate_workers", None)
    if terminate is not None:
        terminate()
        return
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        if process.is_alive():
            process.terminate()


def _ignore_ctrl_c() -> None:
    """Run in each local worker as it starts: ignore Ctrl-C.

    A terminal's Ctrl-C reaches the whole process group; the parent handles it (prints the
    completed part and stops the workers with SIGTERM), so the workers need not die of it,
    each with a traceback.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
