"""The online loop against the number of targets: latency and classifier RSS; prints JSON.

For each target count (default 1, 5, 20, 50) the simulator and classifier nodes run as two
processes on a free ROS domain (as ``activeclass demo``), all targets starting their episodes
at once, for ``--episodes`` episodes; printed per count: observation -> action latency
p50/p95/max (header stamps, seconds), mean simulations per decision, the outcome counts, and
the classifier's RSS (MiB, ``/proc/<pid>/status``) at the end.  Then, without ROS, ``--ids``
distinct target ids (default 10,000) each run one planned step and a terminal report through
one :class:`~activeclass_ros.online.tracking.Tracker` with the node's default ``max_targets``,
after one warm-up decision (the node's, which loads the compiled kernels): the RSS growth of
that process (MiB) after the first ``max_targets`` ids and after all.

With ``--shards 1 2`` each count runs with one classifier and with two shards (their RSS
added up).  Usage: ``.venv/bin/python benchmarks/bench_online.py [--scenario intruder]
[--targets 1 5 20 50] [--shards 1 2] [--episodes 3] [--ids 10000]``.  On a shared 2-core machine the latencies depend on what the
other jobs leave free (the load average is printed).
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import os
import tempfile
import time
from pathlib import Path

from activeclass_ros.nodes.processes import NodeProcess, claim_domain, classifier_processes, isolated_environment
from activeclass_ros.domains.scenarios import config_dir, load_problem
from activeclass_ros.online.simulation import SimulatedTarget
from activeclass_ros.core.solvers import PlannerSettings, target_planners
from activeclass_ros.online.tracking import DEFAULT_MAX_TARGETS, Tracker

PARAMS = config_dir() / "params"


def rss_mib(pid: int | str = "self") -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc status")


def loop(scenario: str, targets: int, episodes: int, deadline: float, shards: int = 1) -> dict:
    """Latency and RSS of one run of the simulator and ``shards`` classifiers with ``targets`` targets."""
    from activeclass_ros.nodes.episode_driver import EpisodeDriver

    os.environ.update(isolated_environment(0))
    domain_id, lock = claim_domain(None)
    env = {**os.environ, **isolated_environment(domain_id)}
    with lock, tempfile.TemporaryDirectory(prefix="bench-online-") as log_dir:
        common = {"scenario": scenario}
        nodes = [NodeProcess("simulator_node", PARAMS / "simulator.yaml",
                             {**common, "n_targets": targets, "min_subscribers": shards + 1}, env, Path(log_dir)),
                 *classifier_processes(shards, PARAMS / "classifier.yaml", {**common, "deadline": deadline}, env,
                                       Path(log_dir))]
        try:
            with EpisodeDriver(domain_id, check_alive=lambda: [n.check_alive() for n in nodes]) as driver:
                driver.wait_until_ready(60.0, classifiers=shards)
                log = driver.run_episodes(episodes, tuple(f"t{k}" for k in range(targets)), 120.0)
                rss = sum(rss_mib(node.process.pid) for node in nodes[1:])
        finally:
            for node in nodes:
                node.stop()
    s = log.summary()
    return {"targets": targets, "shards": shards, "episodes": s["episodes"], "decisions": s["decisions"],
            "latency_p50": s["latency_p50"], "latency_p95": s["latency_p95"], "latency_max": s["latency_max"],
            "mean_simulations": s["mean_simulations"], "outcomes": {k: v for k, v in s["outcomes"].items() if v},
            "classifier_rss_mib": round(rss, 1)}


def many_ids(scenario: str, ids: int, deadline: float) -> dict:
    """RSS growth of one tracker fed ``ids`` distinct targets (one planned step and an end each)."""
    problem = load_problem(scenario)
    planners = target_planners(PlannerSettings("mcts", 1000, 0, deadline), problem)
    tracker = Tracker(problem, planners, max_targets=DEFAULT_MAX_TARGETS)
    world = SimulatedTarget(problem, "w", problem.horizon)
    start = world.reset(0, seed=1, true_model=0)
    step = dataclasses.replace(world.step(0), truncated=True)
    planners("warm-up").plan(problem.root(), time.perf_counter() + deadline)  # as the node does
    gc.collect()
    before = rss_mib()
    after_bound = before
    started = time.perf_counter()
    for k in range(ids):
        target_id = f"id-{k:06d}"
        update = tracker.observe(dataclasses.replace(start, target_id=target_id))
        if update.plan_next:
            tracker.plan(target_id, time.perf_counter() + 0.001)
        tracker.observe(dataclasses.replace(step, target_id=target_id))
        if k + 1 == DEFAULT_MAX_TARGETS:
            gc.collect()
            after_bound = rss_mib()
    gc.collect()
    return {"ids": ids, "max_targets": DEFAULT_MAX_TARGETS, "sessions": len(tracker.sessions),
            "ended_remembered": len(tracker.ended), "rss_growth_first_max_targets_mib": round(after_bound - before, 1),
            "rss_growth_all_mib": round(rss_mib() - before, 1),
            "rss_growth_after_max_targets_mib": round(rss_mib() - after_bound, 1),
            "seconds": round(time.perf_counter() - started, 1)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="intruder")
    parser.add_argument("--targets", type=int, nargs="+", default=[1, 5, 20, 50])
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--shards", type=int, nargs="+", default=[1], help="classifier shards (each count in turn)")
    parser.add_argument("--deadline", type=float, default=0.1)
    parser.add_argument("--ids", type=int, default=10_000)
    args = parser.parse_args()
    out = {"scenario": args.scenario, "deadline": args.deadline, "load_average": os.getloadavg(),
           "loop": [loop(args.scenario, n, args.episodes, args.deadline, shards)
                    for n in args.targets for shards in args.shards]}
    if args.ids:
        out["many_ids"] = many_ids(args.scenario, args.ids, args.deadline)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
