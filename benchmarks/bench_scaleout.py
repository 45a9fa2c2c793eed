"""The scale-out engine on the wildlife sweep: one process against local worker processes; prints JSON.

The same jobs as ``activeclass experiment wildlife`` (one MCTS episode per layout seed, grid
size and horizon; by default a small sweep) run twice in one invocation: in this process
(``--jobs 1``) and on ``--workers`` local worker processes (``--jobs N``: forked from this
one, :mod:`activeclass_ros.scaleout.cluster`).  Printed per run: wall seconds, tasks, seconds
inside the tasks, the per-task overhead ``(wall x workers - task seconds) / tasks``, and the
classified count (the same in both runs unless a decision hit the experiment's time limit);
for the workers also the start-up of a pool (the wall time of a run of ``--workers`` empty
tasks) and the round trip of an empty task in a run of 200.

Usage: ``.venv/bin/python benchmarks/bench_scaleout.py [--sizes 10 25] [--horizons 5 10]
[--seeds 8] [--samples 200] [--workers 2]``.  On a shared 2-core machine the speed-up is
bounded by what the other jobs leave free (the load average is printed).
"""

from __future__ import annotations

import argparse
import json
import os
import time

from activeclass_ros.experiments.wildlife import TIME_LIMIT, episode_jobs
from activeclass_ros.scaleout.cluster import Cluster
from activeclass_ros.scaleout.engine import EpisodeRunner
from activeclass_ros.core.solvers import PlannerSettings
from activeclass_ros.scaleout.jobs import Task, run_task


def empty_run_seconds(cluster: Cluster, tasks: int) -> float:
    start = time.perf_counter()
    list(cluster.run([Task(())] * tasks, run_task))
    return time.perf_counter() - start


def measure(cluster: Cluster, jobs) -> dict:
    workers = cluster.workers()
    done = EpisodeRunner(cluster, progress=False).run(jobs)
    out = {"workers": workers, "wall_seconds": done.seconds, "tasks": done.tasks,
           "task_seconds": done.task_seconds,
           "overhead_per_task_seconds": (done.seconds * workers - done.task_seconds) / max(done.tasks, 1),
           "episodes": len(done.all()), "classified": sum(r.classified for r in done.all())}
    if not cluster.in_process:
        started = empty_run_seconds(cluster, workers)
        out.update(start_seconds=started, empty_task_seconds=(empty_run_seconds(cluster, 200) - started) / 200)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 25], help="grid sizes N")
    parser.add_argument("--horizons", type=int, nargs="+", default=[5, 10], help="horizons H")
    parser.add_argument("--seeds", type=int, default=8, help="layout seeds per (N, H)")
    parser.add_argument("--samples", type=int, default=200, help="MCTS simulations per decision")
    parser.add_argument("--workers", type=int, default=2, help="local worker processes")
    args = parser.parse_args()
    planner = PlannerSettings("mcts", args.samples, time_limit=TIME_LIMIT)
    jobs = [j for n in args.sizes for h in args.horizons for j in episode_jobs("mcts", planner, n, h, range(args.seeds))]
    with Cluster() as here, Cluster(args.workers) as local:
        one, many = measure(here, jobs), measure(local, jobs)
    print(json.dumps({"benchmark": "scaleout", "jobs": len(jobs), "sizes": args.sizes, "horizons": args.horizons,
                      "seeds": args.seeds, "samples": args.samples, "one_process": one, "local_workers": many,
                      "speedup": one["wall_seconds"] / many["wall_seconds"],
                      "same_classified": one["classified"] == many["classified"], "cpus": os.cpu_count(),
                      "load_average_1min": os.getloadavg()[0]}))


if __name__ == "__main__":
    main()
