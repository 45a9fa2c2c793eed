"""Where the episodes run: this process, a local Dask cluster, or a running scheduler.

* ``Cluster()`` (``--jobs 1``): in this process, no Dask at all;
* ``Cluster(jobs=N)``: a ``distributed.LocalCluster`` of ``N`` worker processes with one
  thread each, listening on the loopback interface only, without dashboards, started on
  first use;
* ``Cluster(scheduler="tcp://HOST:PORT")``: a running scheduler (``dask scheduler`` with
  ``dask worker`` processes, or one that dask-jobqueue / dask-kubernetes started).

``distributed`` is imported only when a cluster is used.  Use it as a context manager: the
local cluster (or the connection) is closed at the end.
"""

from __future__ import annotations

import logging
import os
import signal

#: Seconds to wait for a scheduler to answer.
CONNECT_TIMEOUT = 10


class Cluster:
    """Where an :class:`~activeclass_ros.scaleout.engine.EpisodeRunner` sends its tasks."""

    def __init__(self, jobs: int = 1, scheduler: str | None = None):
        if jobs < 1:
            raise ValueError(f"--jobs must be at least 1, got {jobs}")
        if scheduler is not None and jobs != 1:
            raise ValueError("give either --jobs (a local cluster) or --scheduler (a running one), not both")
        self.jobs, self.scheduler = jobs, scheduler
        self._client = self._local = None

    @property
    def in_process(self) -> bool:
        """No cluster: the tasks run here, one after the other."""
        return self.jobs == 1 and self.scheduler is None

    def describe(self) -> str:
        if self.scheduler is not None:
            return f"scheduler {self.scheduler}"
        return "this process" if self.in_process else f"local cluster of {self.jobs} worker processes"

    def client(self):
        """The ``distributed.Client`` (started or connected on first use)."""
        if self._client is None:
            from distributed import Client, LocalCluster

            quiet = logging.DEBUG if os.environ.get("ACTIVECLASS_DEBUG") else logging.ERROR
            logging.getLogger("distributed").setLevel(quiet)
            if self.scheduler is not None:
                try:
                    self._client = Client(self.scheduler, timeout=CONNECT_TIMEOUT, set_as_default=False)
                except (OSError, TimeoutError) as err:
                    raise ValueError(f"--scheduler {self.scheduler}: cannot connect ({err})") from None
            else:
                # no dashboard; the scheduler's small HTTP server (health routes) on a free loopback port
                self._local = LocalCluster(n_workers=self.jobs, threads_per_worker=1, processes=True,
                                           host="127.0.0.1", dashboard_address=None, silence_logs=quiet,
                                           scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                                           preload=[__name__])  # dask_setup below
                self._client = Client(self._local, set_as_default=False)
        return self._client

    def workers(self) -> int:
        """Worker threads now (1 in process; for a scheduler without workers yet, 1)."""
        if self.in_process:
            return 1
        return max(1, sum(self.client().nthreads().values()))

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
        if self._local is not None:
            self._local.close()
        self._client = self._local = None

    def __enter__(self) -> "Cluster":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def dask_setup(worker) -> None:
    """Run by Dask in each local worker process as it starts (``preload``): ignore Ctrl-C.

    A terminal's Ctrl-C reaches the whole process group; the client handles it (prints the
    completed part, then closes the cluster, which stops the workers), so the workers need
    not die of it, each with a traceback.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
