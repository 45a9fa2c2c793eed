"""Scale-out engine: blocks and tasks, the results file, resume, Ctrl-C, local worker processes
and a real Dask cluster.

The local workers (``--jobs N``) must give the in-process result episode for episode, also
when one of them dies.  The cluster tests start ``dask scheduler`` and ``dask worker`` processes on 127.0.0.1 (free
ports) and check that ``evaluate --scheduler`` gives exactly the in-process result, also when
a worker is SIGKILLed mid-run, and that a run interrupted with SIGINT resumes to it.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest

from activeclass_ros.cli import main
from activeclass_ros.core.episode import EpisodeResult
from activeclass_ros.scaleout.evaluate import evaluate
from activeclass_ros.core.outcome import Outcome
from activeclass_ros.scaleout import jobs as tasks
from activeclass_ros.scaleout.cluster import Cluster
from activeclass_ros.scaleout.engine import EpisodeRunner, Interrupted
from activeclass_ros.core.solvers import PlannerSettings
from activeclass_ros.scaleout.jobs import EpisodeJob, ScenarioRef, plan_tasks, run_task
from activeclass_ros.scaleout.results_file import ResultsFile

BIN = Path(sys.executable).parent
#: Summary fields that are wall-clock times (everything else must be identical).
TIMING = {"latency_p50", "latency_p95", "latency_max", "planning_time_p50", "planning_time_p95", "seconds"}
#: The CLI record's fields that say how it ran, not what came out.
HOW = TIMING | {"jobs", "scheduler", "out", "interrupted"}
#: The cluster workload: MCTS on the medical example, 40 blocks of 15 episodes.
WORKLOAD = ["medical", "--solver", "mcts", "--samples", "300", "--episodes", "600", "--batch", "15", "--seed", "4"]


def outcome_of(record: dict) -> dict:
    return {k: v for k, v in record.items() if k not in HOW}


def medical_job(episodes: int, batch: int, name: str = "m") -> EpisodeJob:
    return EpisodeJob(name, ScenarioRef("medical"), PlannerSettings("mcts", 100), seed=3, episodes=episodes, batch=batch)


# ---------------------------------------------------------------------- blocks and tasks
def test_tasks_hold_every_missing_block_whole_and_once():
    a, b = medical_job(23, 5, "a"), medical_job(4, 10, "b")
    done = {("a", k) for k in range(10)} | {("a", 12)}  # blocks 0-4, 5-9 done; 10-14 partly
    for workers in (1, 2, 7):
        planned = plan_tasks([a, b], done, workers)
        blocks = [(job.name, list(block)) for task in planned for job, block in task.blocks]
        assert blocks == [("a", [10, 11, 12, 13, 14]), ("a", [15, 16, 17, 18, 19]), ("a", [20, 21, 22]),
                          ("b", [0, 1, 2, 3])]
    small = medical_job(40, 2)  # 20 blocks of 2: tasks of about 40 / (8 workers) episodes
    assert [len(t.blocks) for t in plan_tasks([small], set(), 1)] == [2] * 10
    assert [len(t.blocks) for t in plan_tasks([small], set(), 5)] == [1] * 20


def test_a_block_gives_the_same_episodes_in_any_task():
    """A block runs with a fresh planner: alone, after another block, or after another job's block."""
    a, b = medical_job(12, 6, "a"), medical_job(6, 6, "b")
    alone = untimed(run_task(tasks.Task(((a, range(6, 12)),))).episodes)
    after = untimed(run_task(tasks.Task(((b, range(0, 6)), (a, range(0, 6)), (a, range(6, 12))))).episodes)
    assert after[-6:] == alone and [k for _, k, _ in alone] == list(range(6, 12))
    assert len({r for _, _, r in after}) > 1  # not all alike


def untimed(episodes):
    return [(name, k, replace(r, latencies=(), planning_times=())) for name, k, r in episodes]


# ---------------------------------------------------------------------- the results file
def episode(outcome=Outcome.CLASSIFIED, cost=1.0 / 3) -> EpisodeResult:
    return EpisodeResult(outcome, "d1", "1", "1" if outcome == Outcome.CLASSIFIED else "", cost, 2,
                         (0.1 + 1e-17, 2.0 / 7), (0.1, 2.0 / 7), 600)


def test_results_file_round_trips_episodes_exactly_and_drops_a_torn_line(tmp_path):
    path, job = tmp_path / "r.jsonl", medical_job(3, 3)
    with ResultsFile(path) as file:
        assert file.declare([job]) == {}
        file.append(job, 0, episode())
        file.append(job, 2, episode(Outcome.UNSAFE, 5.0))
    with path.open("a") as torn:
        torn.write('{"job": "m", "episode": 1, "outc')
    with ResultsFile(path, resume=True) as file:
        assert file.declare([job]) == {("m", 0): episode(), ("m", 2): episode(Outcome.UNSAFE, 5.0)}
        file.append(job, 1, episode(Outcome.HORIZON_REACHED))
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    assert [line.get("episode") for line in lines] == [None, None, 0, 2, 1]
    assert lines[2]["seed"] == 3 and lines[2]["latencies"] == [0.1 + 1e-17, 2.0 / 7]


def test_results_file_is_never_replaced_or_mixed_up(tmp_path):
    path, job = tmp_path / "r.jsonl", medical_job(3, 3)
    with ResultsFile(path) as file:
        file.declare([job])
    with pytest.raises(ValueError, match="exists; give --force"):
        ResultsFile(path)
    other = EpisodeJob("m", ScenarioRef("medical"), PlannerSettings("mcts", 200), seed=3, episodes=3, batch=3)
    with pytest.raises(ValueError, match=r"job 'm' was run with other settings \(planner\)"):
        ResultsFile(path, resume=True).declare([other])
    before = path.read_text()
    (tmp_path / "notes.txt").write_text("my notes\n")
    with pytest.raises(ValueError, match="not an activeclass-episodes file"):
        ResultsFile(tmp_path / "notes.txt", resume=True).declare([job])
    assert path.read_text() == before and (tmp_path / "notes.txt").read_text() == "my notes\n"
    with ResultsFile(path, force=True) as file:  # --force starts afresh
        assert file.declare([other]) == {}
    assert len(path.read_text().splitlines()) == 2


# ---------------------------------------------------------------------- resume and Ctrl-C in process
def test_resume_gives_the_uninterrupted_result(tmp_path, medical):
    kwargs = dict(episodes=40, seed=8, batch=6)
    reference = evaluate(medical, PlannerSettings("mcts", samples=100), **kwargs)
    path = tmp_path / "r.jsonl"
    with ResultsFile(path) as file:
        evaluate(medical, PlannerSettings("mcts", samples=100), runner=EpisodeRunner(results=file, progress=False), **kwargs)
    lines = path.read_text().splitlines()
    # keep the header, the job and 17 episodes (two whole blocks and part of a third), then a torn line
    path.write_text("\n".join(lines[:19]) + "\n" + lines[19][:25])
    with ResultsFile(path, resume=True) as file:
        runner = EpisodeRunner(results=file, progress=False)
        resumed = evaluate(medical, PlannerSettings("mcts", samples=100), runner=runner, **kwargs)
    assert outcome_of(resumed) == outcome_of(reference)
    episodes = [json.loads(line)["episode"] for line in path.read_text().splitlines()[2:]]
    assert sorted(episodes) == list(range(40))


def kernel_interrupt() -> SystemError:
    """What CPython raises when Ctrl-C lands while a numba dispatcher is being called."""
    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as interrupt:
            raise SystemError("CPUDispatcher(<function _index_ids>) returned a result with an exception set") \
                from interrupt
    except SystemError as err:
        return err


@pytest.mark.parametrize("interrupt", [KeyboardInterrupt, kernel_interrupt], ids=["python", "in-a-kernel"])
def test_ctrl_c_raises_with_the_completed_part(tmp_path, medical, monkeypatch, interrupt):
    real, calls = tasks.run_task, []

    def interrupted_second_task(task):
        calls.append(task)
        if len(calls) == 2:
            raise interrupt()
        return real(task)

    monkeypatch.setattr(tasks, "run_task", interrupted_second_task)
    monkeypatch.setattr(tasks, "MAX_TASK_EPISODES", 5)  # one block per task
    path = tmp_path / "r.jsonl"
    with ResultsFile(path) as file, pytest.raises(Interrupted) as stop:
        evaluate(medical, PlannerSettings("mcts", samples=100), episodes=20, seed=1, batch=5, runner=EpisodeRunner(results=file, progress=False))
    summary = stop.value.summary
    assert summary["interrupted"] is True and summary["episodes"] == 5 == sum(summary["outcomes"].values())
    assert [json.loads(line)["episode"] for line in path.read_text().splitlines()[2:]] == [0, 1, 2, 3, 4]


@pytest.mark.parametrize("delay", [0.5, 1.0, 2.0, 4.0])
def test_ctrl_c_at_any_moment_of_an_in_process_evaluate_is_a_clean_interrupt(delay):
    """SIGINT while the command imports its stack, compiles its kernels or runs episodes: exit
    status 130, "interrupted" (with the summary of what was done once episodes ran), no traceback,
    never an internal error."""
    run = subprocess.Popen([sys.executable, "-m", "activeclass_ros.cli", "evaluate", "intruder", "--solver", "mcts",
                            "--samples", "200", "--episodes", "100000"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    time.sleep(delay)  # when the signal lands: the moment under test, not a wait for something
    run.send_signal(signal.SIGINT)
    out, err = run.communicate(timeout=120)
    assert run.returncode == 130, (out, err)
    assert "Traceback" not in err and "internal error" not in err, err
    assert "INTERRUPTED" in out or "activeclass: interrupted" in err, (out, err)


def test_a_system_error_that_is_no_interrupt_stays_an_error(medical, monkeypatch):
    def broken(task):
        raise SystemError("a real one")

    monkeypatch.setattr(tasks, "run_task", broken)
    with pytest.raises(SystemError, match="a real one"):
        evaluate(medical, PlannerSettings("mcts", samples=100), episodes=5, seed=1, batch=5,
                 runner=EpisodeRunner(progress=False))


# ---------------------------------------------------------------------- local worker processes
#: 12 blocks of 10 MCTS episodes: tasks of one or two blocks on 2 or 3 workers.
LOCAL = ["medical", "--solver", "mcts", "--samples", "100", "--episodes", "120", "--batch", "10", "--seed", "6"]


def untimed_lines(path: Path) -> list[str]:
    """The results file's episode lines without their wall-clock fields, in episode order (the
    workers append them as their tasks complete)."""
    episodes = [json.loads(line) for line in path.read_text().splitlines() if '"episode"' in line]
    return [json.dumps({k: v for k, v in e.items() if k not in ("latencies", "planning_times")})
            for e in sorted(episodes, key=lambda e: e["episode"])]


@pytest.mark.parametrize("jobs", [2, 3])
def test_local_workers_give_the_in_process_result_episode_for_episode(tmp_path, capsys, jobs):
    """--jobs N (forked local workers) against --jobs 1: the same summary and, line for line,
    the same episodes in the results file."""
    records, lines = {}, {}
    for run in (1, jobs):
        out = tmp_path / f"jobs{run}.jsonl"
        assert main(["evaluate", *LOCAL, "--jobs", str(run), "--out", str(out), "--json"]) == 0
        records[run], lines[run] = json.loads(capsys.readouterr().out), untimed_lines(out)
    assert records[jobs]["jobs"] == jobs and len(lines[1]) == 120
    assert outcome_of(records[jobs]) == outcome_of(records[1]) and lines[jobs] == lines[1]


def square_or_die_once(item: tuple[int, str]) -> int:
    """``value ** 2``; the first worker to get the value 3 exits at once (``marker`` says it did)."""
    value, marker = item
    if value == 3:
        try:
            os.close(os.open(marker, os.O_CREAT | os.O_EXCL))
        except FileExistsError:
            pass
        else:
            os._exit(3)
    return value * value


def test_a_local_worker_that_dies_loses_no_task_and_repeats_none(tmp_path):
    marker = tmp_path / "died"
    with Cluster(2) as cluster:
        results = list(cluster.run([(value, str(marker)) for value in range(12)], square_or_die_once))
    assert marker.exists() and sorted(results) == [value * value for value in range(12)]


def sleep_then(seconds: float) -> float:
    time.sleep(seconds)
    return seconds


def test_closing_a_local_run_stops_its_workers_at_once():
    """What Ctrl-C does to a run on local workers (the runner closes the iterator): the running
    tasks are stopped, not waited for."""
    with Cluster(2) as cluster:
        run = cluster.run([0.0, 60.0, 60.0, 60.0], sleep_then)
        assert next(run) == 0.0
        run.close()
    deadline = time.monotonic() + 10.0
    while multiprocessing.active_children() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert multiprocessing.active_children() == []


def test_cli_refuses_to_replace_a_results_file(tmp_path, capsys):
    out = tmp_path / "r.jsonl"
    out.write_text("precious\n")
    assert main(["evaluate", "medical", "--episodes", "2", "--out", str(out)]) == 2
    assert "exists; give --force" in capsys.readouterr().err and out.read_text() == "precious\n"
    assert main(["evaluate", "medical", "--episodes", "2", "--resume"]) == 2
    assert "--resume needs a results file" in capsys.readouterr().err
    assert main(["evaluate", "medical", "--episodes", "2", "--jobs", "2", "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert "not both" in capsys.readouterr().err


def test_experiments_never_replace_results_without_force(tmp_path, capsys):
    (tmp_path / "medical_times.png").write_bytes(b"committed figure")
    assert main(["experiment", "medical", "--quick", "--no-progress", "--out", str(tmp_path)]) == 2
    assert "medical_times.png: exists; give --force" in capsys.readouterr().err
    assert (tmp_path / "medical_times.png").read_bytes() == b"committed figure"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["medical_times.png"]  # nothing else written either


# ---------------------------------------------------------------------- a real cluster
def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_worker(address: str, name: str, cwd: Path) -> subprocess.Popen:
    return subprocess.Popen([str(BIN / "dask"), "worker", address, "--host", "127.0.0.1", "--nthreads", "1",
                             "--no-nanny", "--no-dashboard", "--name", name], cwd=cwd,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def wait_for_workers(address: str, count: int) -> None:
    from distributed import Client

    with Client(address, timeout=30, set_as_default=False) as client:
        client.wait_for_workers(count, timeout=90)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A ``dask scheduler`` and two ``dask worker`` processes on loopback: the scheduler address."""
    cwd = tmp_path_factory.mktemp("dask")
    address = f"tcp://127.0.0.1:{free_port()}"
    processes = [subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port",
                                   address.rsplit(":", 1)[1], "--no-dashboard"], cwd=cwd,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        processes += [start_worker(address, f"w{i}", cwd) for i in (1, 2)]
        wait_for_workers(address, 2)
        yield address, cwd
    finally:
        for process in reversed(processes):
            process.terminate()
        for process in processes:
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                process.kill()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The workload's result with --jobs 1 (in this process)."""
    cwd = tmp_path_factory.mktemp("reference")
    return json.loads(run_cli(WORKLOAD + ["--jobs", "1", "--json"], cwd).stdout)


def cli(arguments: list[str], cwd: Path, **kwargs) -> subprocess.Popen:
    return subprocess.Popen([str(BIN / "activeclass"), "evaluate", *arguments], cwd=cwd, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, **kwargs)


def run_cli(arguments: list[str], cwd: Path) -> subprocess.CompletedProcess:
    process = cli(arguments, cwd)
    stdout, stderr = process.communicate(timeout=240)
    assert process.returncode == 0, stderr
    return subprocess.CompletedProcess(process.args, process.returncode, stdout, stderr)


def wait_for_episodes(path: Path, count: int, process: subprocess.Popen) -> None:
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and process.poll() is None:
        if path.exists() and path.read_text().count('"episode"') >= count:
            return
        time.sleep(0.05)
    raise AssertionError(f"{path}: fewer than {count} episodes before the run ended or timed out")


def episodes_in(path: Path) -> list[int]:
    return sorted(json.loads(line)["episode"] for line in path.read_text().splitlines() if '"episode"' in line)


@pytest.mark.slow
def test_scheduler_gives_the_same_result_as_one_process(cluster, reference, tmp_path):
    address, _ = cluster
    record = json.loads(run_cli(WORKLOAD + ["--scheduler", address, "--json"], tmp_path).stdout)
    assert record["scheduler"] == address and record["interrupted"] is False
    assert outcome_of(record) == outcome_of(reference)


@pytest.mark.slow
def test_a_worker_killed_mid_run_changes_nothing(cluster, reference, tmp_path):
    address, cwd = cluster
    victim = start_worker(address, "victim", cwd)
    try:
        wait_for_workers(address, 3)
        out = tmp_path / "r.jsonl"
        run = cli(WORKLOAD + ["--scheduler", address, "--out", str(out), "--json"], tmp_path)
        wait_for_episodes(out, 60, run)
        victim.send_signal(signal.SIGKILL)
        stdout, stderr = run.communicate(timeout=240)
    finally:
        victim.kill()
        victim.wait()
    assert run.returncode == 0, stderr
    assert outcome_of(json.loads(stdout)) == outcome_of(reference)
    assert episodes_in(out) == list(range(600))  # every episode once


@pytest.mark.slow
def test_an_interrupted_run_resumes_to_the_same_result(cluster, reference, tmp_path):
    address, _ = cluster
    out = tmp_path / "r.jsonl"
    run = cli(WORKLOAD + ["--scheduler", address, "--out", str(out), "--json"], tmp_path)
    wait_for_episodes(out, 60, run)
    run.send_signal(signal.SIGINT)
    stdout, stderr = run.communicate(timeout=120)
    partial = json.loads(stdout)
    assert run.returncode == 130, stderr
    assert partial["interrupted"] is True and 60 <= partial["episodes"] < 600
    assert len(episodes_in(out)) == partial["episodes"]
    record = json.loads(run_cli(WORKLOAD + ["--scheduler", address, "--out", str(out), "--resume", "--json"],
                                tmp_path).stdout)
    assert outcome_of(record) == outcome_of(reference)
    assert episodes_in(out) == list(range(600))


@pytest.mark.slow
def test_local_cluster_experiment_resumes(tmp_path):
    """--jobs 2 (local worker processes) on the quick wildlife sweep; the episode file, cut short, resumes."""
    first = tmp_path / "first"
    assert main(["experiment", "wildlife", "--quick", "--no-progress", "--jobs", "2", "--out", str(first)]) == 0
    log = first / "wildlife.episodes.jsonl"
    lines = log.read_text().splitlines()
    assert len(episodes_in(log)) == 12  # 2 planners x 3 (N, H) x 2 seeds
    again = tmp_path / "again"
    again.mkdir()
    (again / log.name).write_text("\n".join(lines[:-3]) + "\n")  # the last three episodes are missing
    assert main(["experiment", "wildlife", "--quick", "--no-progress", "--resume", "--out", str(again)]) == 0
    resumed = (again / log.name).read_text().splitlines()
    assert resumed[:len(lines) - 3] == lines[:-3]  # kept as they were, the missing three appended
    assert episodes_in(again / log.name) == [0] * 12  # one episode (index 0) per layout job
    # the summary counts the kept and the new episodes; the decision budget is wall time, so under
    # load a new episode may differ from the first run's: check the rows against the file instead
    steps = sum(json.loads(line)["steps"] for line in resumed if '"episode"' in line)
    rows = [json.loads((d / "wildlife.json").read_text())["rows"] for d in (first, again)]
    assert [(r["planner"], r["grid_size"], r["horizon"], r["seeds"]) for r in rows[0]] == \
           [(r["planner"], r["grid_size"], r["horizon"], r["seeds"]) for r in rows[1]]
    assert sum(r["decisions"] for r in rows[1]) == steps
