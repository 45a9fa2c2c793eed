"""Start-up and small batch runs (issue 24): each figure beside its target; prints JSON.

Every figure is taken in fresh processes, as a user starts them, ``--repeat`` times (after one
untimed run that fills numba's cache and the page cache), interleaved where two settings are
compared, with the 1-minute load average beside each run; for the commands also their CPU
seconds (user + system, ``wait4``), which depend far less on the other jobs than wall time:

* ``solve_cold``: ``activeclass solve medical -H 20 --set thresholds.1=0.95 --set
  thresholds.2=0.9 --json`` -- the process's wall time (target <= 0.8 s), the solve it
  reports (``seconds``, target <= 50 ms) and the kernel loading it reports apart
  (``load_seconds``; absent before issue 24, when the reported solve included it);
* ``mcts_cold``: ``activeclass solve medical --solver mcts --samples 1000 --json`` -- wall and
  the reported cold decision (a fresh planner, empty belief graph, kernels loaded apart);
* ``classifier_ready``: the classifier node alone (``python -m
  activeclass_ros.nodes.classifier_node``, the console script's code, with
  ``config/params/classifier.yaml``: intruder, MCTS 1000, 0.1 s deadline) on a free ROS
  domain: from ``Popen`` to the ``active`` line of its log (configured and active, target
  <= 1 s), and the warm-up decision it logs;
* ``restart_resume``: simulator (intruder, ``auto_episodes``) and classifier running, the
  classifier killed with SIGKILL after a few actions and started again at once: from the
  restart to the third new ``PlannedAction`` (target <= 2 s; the simulator re-sends an
  unanswered report after its ``resend_timeout``, 2 s by default, which bounds this from below
  when the kill falls right after a report);
* ``batch``: ``activeclass evaluate intruder --samples 100 --episodes 2000 --json`` with
  ``--jobs 1`` and ``--jobs 2`` -- wall of the whole command and the run's reported seconds
  (target: ``--jobs 2`` no slower than ``--jobs 1``; the results must be the same).

``--source DIR`` benchmarks another checkout of the package (an older commit, say) with this
script.  Usage: ``.venv/bin/python benchmarks/bench_startup.py [--repeat 5] [--skip-nodes]
[--skip-batch] [--source DIR]``.  On a shared 2-core machine every figure depends on what the
other jobs leave free: compare medians taken at similar load averages.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from statistics import median

REPO = Path(__file__).resolve().parents[1]
SOLVE = ["solve", "medical", "-H", "20", "--set", "thresholds.1=0.95", "--set", "thresholds.2=0.9", "--json"]
MCTS = ["solve", "medical", "--solver", "mcts", "--samples", "1000", "--json"]
BATCH = ["evaluate", "intruder", "--samples", "100", "--episodes", "2000", "--json"]
#: Summary fields that are wall-clock times (the rest must be equal between --jobs).
TIMING = {"latency_p50", "latency_p95", "latency_max", "planning_time_p50", "planning_time_p95", "seconds", "jobs"}
LOG_TIME = r"\[INFO\] \[(\d+\.\d+)\] \[classifier\]: "


def load() -> float:
    return round(os.getloadavg()[0], 2)


def spread(values: list[float]) -> dict:
    rounded = [round(v, 4) for v in values]
    return {"median": median(rounded), "min": min(rounded), "max": max(rounded), "runs": rounded} if values else {}


def environment(source: Path) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(source), os.environ.get("PYTHONPATH")]))}


def command(arguments: list[str], env: dict[str, str]) -> tuple[float, dict, float, float]:
    """``activeclass ARGUMENTS`` in a fresh process: (wall seconds, its JSON record, load before,
    CPU seconds: user + system of the process and the workers it waited for, from ``wait4``)."""
    before = load()
    start = time.perf_counter()
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        process = subprocess.Popen([str(Path(sys.executable).with_name("activeclass")), *arguments], env=env,
                                   stdout=out, stderr=err, text=True)
        _, status, usage = os.wait4(process.pid, 0)
        wall = time.perf_counter() - start
        process.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        if process.returncode != 0:
            raise RuntimeError(f"activeclass {' '.join(arguments)}: {err.read().strip()}")
        record = json.loads(out.read().strip().splitlines()[-1])
    return wall, record, before, usage.ru_utime + usage.ru_stime


def cold_solve(arguments: list[str], env: dict[str, str], repeat: int, wall_target: float | None,
               reported_target: float | None) -> dict:
    command(arguments, env)  # untimed: numba's cache and the page cache filled
    runs = [command(arguments, env) for _ in range(repeat)]
    walls = [r[0] for r in runs]
    reported = [r[1]["seconds"] for r in runs]
    loading = [r[1]["load_seconds"] for r in runs if r[1].get("load_seconds") is not None]
    out = {"command": "activeclass " + " ".join(arguments), "wall_seconds": spread(walls),
           "cpu_seconds": spread([r[3] for r in runs]), "reported_seconds": spread(reported),
           "reported_load_seconds": spread(loading), "load_average": [r[2] for r in runs]}
    if wall_target is not None:
        out.update(wall_target=wall_target, wall_met=median(walls) <= wall_target)
    if reported_target is not None:
        out.update(reported_target=reported_target, reported_met=median(reported) <= reported_target)
    return out


def log_seconds(path: Path, message: str, timeout: float, process: subprocess.Popen) -> float | None:
    """The wall-clock stamp of the classifier's first log line starting with ``message``."""
    end = time.monotonic() + timeout
    pattern = re.compile(LOG_TIME + re.escape(message))
    while time.monotonic() < end:
        found = pattern.search(path.read_text(errors="replace")) if path.exists() else None
        if found:
            return float(found.group(1))
        if process.poll() is not None:
            raise RuntimeError(f"the classifier exited: {path.read_text(errors='replace')[-2000:]}")
        time.sleep(0.01)
    return None


def classifier_ready(env: dict[str, str], repeat: int, params: Path) -> dict:
    from activeclass_ros.nodes.processes import NodeProcess, claim_domain, isolated_environment

    ready, warm_up, loads = [], [], []
    for k in range(repeat + 1):  # the first, untimed
        domain_id, lock = claim_domain(None)
        with lock, tempfile.TemporaryDirectory(prefix="bench-startup-") as log_dir:
            before = load()
            started = time.time()
            node = NodeProcess("classifier_node", params / "classifier.yaml", {},
                               {**env, **isolated_environment(domain_id)}, Path(log_dir))
            try:
                active = log_seconds(node.log_path, "active", 60.0, node.process)
                text = node.log_path.read_text(errors="replace")
            finally:
                node.stop()
        if k == 0 or active is None:
            continue
        ready.append(active - started)
        found = re.search(r"planner warmed up in (\d+\.\d+) s", text)
        warm_up.append(float(found.group(1)) if found else float("nan"))
        loads.append(before)
    return {"start_to_active_seconds": spread(ready), "warm_up_seconds": spread(warm_up), "load_average": loads,
            "target": 1.0, "met": bool(ready) and median(ready) <= 1.0}


def restart_resume(env: dict[str, str], repeat: int, params: Path, resend_timeout: float) -> dict:
    from activeclass_msgs.msg import PlannedAction

    from activeclass_ros.nodes.processes import NodeProcess, claim_domain, isolated_environment
    from activeclass_ros.nodes.episode_driver import IsolatedNode
    from activeclass_ros.nodes import ros_interface as ri

    resumed, loads = [], []
    domain_id, lock = claim_domain(None)
    env = {**env, **isolated_environment(domain_id)}
    os.environ.update(isolated_environment(domain_id))  # this process's probe joins the same domain
    with lock, tempfile.TemporaryDirectory(prefix="bench-restart-") as log_dir:
        def start(name: str, k: int, parameters: dict) -> NodeProcess:
            folder = Path(log_dir) / f"{name}-{k}"
            folder.mkdir()
            return NodeProcess(f"{name}_node", params / f"{name}.yaml", parameters, env, folder)

        simulator = start("simulator", 0, {"scenario": "intruder", "auto_episodes": 100000, "min_subscribers": 1,
                                           "seed": 4, "resend_timeout": resend_timeout})
        classifier = start("classifier", 0, {"scenario": "intruder"})
        arrivals: list[float] = []
        try:
            with IsolatedNode("bench_startup_probe", domain_id) as probe:
                probe.node.create_subscription(PlannedAction, ri.ACTION_TOPIC,
                                               lambda _: arrivals.append(time.monotonic()), ri.ACTION_QOS)
                if not probe.spin_until(lambda: len(arrivals) >= 5, 90.0):
                    raise RuntimeError(f"no actions: {classifier.tail()}\n{simulator.tail()}")
                for k in range(1, repeat + 1):
                    before = load()
                    classifier.process.send_signal(signal.SIGKILL)
                    classifier.process.wait(timeout=10)
                    restarted = time.monotonic()
                    seen = len(arrivals)
                    classifier = start("classifier", k, {"scenario": "intruder"})
                    if not probe.spin_until(lambda: len(arrivals) >= seen + 3, 60.0):
                        raise RuntimeError(f"the loop did not resume: {classifier.tail()}\n{simulator.tail()}")
                    resumed.append(arrivals[seen + 2] - restarted)
                    loads.append(before)
                    probe.spin_until(lambda: len(arrivals) >= seen + 6, 30.0)  # running again before the next kill
        finally:
            classifier.stop()
            simulator.stop()
    return {"restart_to_third_action_seconds": spread(resumed), "simulator_resend_timeout": resend_timeout,
            "load_average": loads, "target": 2.0, "met": bool(resumed) and median(resumed) <= 2.0}


def batch(env: dict[str, str], repeat: int) -> dict:
    command(BATCH + ["--jobs", "1"], env)  # untimed
    runs: dict[int, list] = {1: [], 2: []}
    for _ in range(repeat):
        for jobs in (1, 2):
            runs[jobs].append(command(BATCH + ["--jobs", str(jobs)], env))
    outcomes = [{k: v for k, v in r[1].items() if k not in TIMING} for rs in runs.values() for r in rs]
    walls = {jobs: [r[0] for r in rs] for jobs, rs in runs.items()}
    out = {"command": "activeclass " + " ".join(BATCH) + " --jobs N",
           **{f"jobs{jobs}": {"wall_seconds": spread(walls[jobs]), "cpu_seconds": spread([r[3] for r in rs]),
                              "reported_seconds": spread([r[1]["seconds"] for r in rs]),
                              "load_average": [r[2] for r in rs]} for jobs, rs in runs.items()},
           "same_results": all(o == outcomes[0] for o in outcomes), "target": "jobs2 wall <= jobs1 wall"}
    out["met"] = median(walls[2]) <= median(walls[1]) and out["same_results"]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="timed runs of each figure")
    parser.add_argument("--source", type=Path, default=REPO, help="the checkout whose package is benchmarked")
    parser.add_argument("--skip-nodes", action="store_true", help="no ROS figures (classifier start, restart)")
    parser.add_argument("--skip-batch", action="store_true", help="no batch figures")
    parser.add_argument("--resend-timeout", type=float, default=2.0,
                        help="the simulator's resend_timeout (default: its own default)")
    args = parser.parse_args()
    env = environment(args.source.resolve())
    os.chdir(tempfile.gettempdir())  # `python -m` (the nodes) puts the working directory first on the path
    out = {"benchmark": "startup", "source": str(args.source.resolve()), "cpus": os.cpu_count(),
           "solve_cold": cold_solve(SOLVE, env, args.repeat, 0.8, 0.05),
           "mcts_cold": cold_solve(MCTS, env, args.repeat, None, None)}
    if not args.skip_nodes:
        params = args.source.resolve() / "config" / "params"
        out["classifier_ready"] = classifier_ready(env, args.repeat, params)
        out["restart_resume"] = restart_resume(env, args.repeat, params, args.resend_timeout)
    if not args.skip_batch:
        out["batch"] = batch(env, args.repeat)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
