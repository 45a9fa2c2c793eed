"""Fault injection across real processes: kill -9 and restart of either node, bursts, many
targets, signals during the classifier's warm-up, a busy ROS domain, /clock going back, a
classifier deactivated for longer than session_timeout, two nodes of one name, a foreign node
joining the demo's domain, re-sent and QoS-incompatible reports in the diagnostics
(docs/ros.md, "Protocol").

Every test runs on its own random ``ROS_DOMAIN_ID`` with discovery limited to this host (the
``domain`` fixture of test_nodes).  The simulator re-sends after 1 s here (default 2 s), so
a recovery takes a few seconds, most of it the restarted node's start-up.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from activeclass_msgs.msg import Belief, ClassificationDecision, TargetObservation
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from activeclass_ros.files.outputs import partial_path
from activeclass_ros.nodes.processes import NodeProcess
from activeclass_ros.domains.scenarios import load_problem
from activeclass_ros.nodes import messages
from activeclass_ros.nodes import ros_interface as ri
from activeclass_ros.online.simulation import SimulatedTarget
from ros_helpers import PARAMS, Probe

pytestmark = pytest.mark.ros
RESEND = 1.0


class Watcher(Probe):
    """A probe that also collects decisions, keyed ``(run_id, target_id, episode)``."""

    def __init__(self, domain_id: int):
        super().__init__(domain_id)
        self.decisions: dict[tuple[str, str, int], ClassificationDecision] = {}
        self.runs: list[str] = []  # simulator runs, in the order their reports appeared
        self.last_observation: TargetObservation | None = None
        self.node.create_subscription(ClassificationDecision, ri.DECISION_TOPIC, self._on_decision, ri.DECISION_QOS)
        self.node.create_subscription(TargetObservation, ri.OBSERVATION_TOPIC, self._on_run, ri.OBSERVATION_QOS)

    def _on_decision(self, msg: ClassificationDecision) -> None:
        self.decisions[(msg.run_id, msg.target_id, msg.episode)] = msg

    def _on_run(self, msg: TargetObservation) -> None:
        self.last_observation = msg
        if msg.run_id not in self.runs:
            self.runs.append(msg.run_id)

    def decided(self, run_id: str) -> list[ClassificationDecision]:
        return [d for (run, _, _), d in self.decisions.items() if run == run_id]


@pytest.fixture
def nodes(tmp_path, domain):  # noqa: F811
    """``nodes.start(name, **parameters)``; every process still running is stopped (SIGINT) at the end."""

    class Nodes:
        def __init__(self):
            self.started: list[NodeProcess] = []

        def start(self, name: str, **parameters) -> NodeProcess:
            log_dir = tmp_path / f"{name}-{len(self.started)}"
            log_dir.mkdir()
            node = NodeProcess(f"{name}_node", PARAMS / f"{name}.yaml", parameters, dict(os.environ), log_dir)
            self.started.append(node)
            return node

    out = Nodes()
    yield out
    for node in out.started:
        node.stop()


# min_subscribers: the classifier and the watcher (which must see every decision: a killed
# classifier takes its latched ones with it)
SIMULATOR = dict(scenario="intruder", n_targets=2, seed=4, resend_timeout=RESEND, min_subscribers=2)
# each step plans for the whole deadline (below RESEND: no report is re-sent while it plans), so
# a kill right after a report lands inside its episode even when the test process is held up
# for a few hundred milliseconds on a loaded machine (at 0.3 s that once missed)
CLASSIFIER = dict(scenario="intruder", planner="mcts", samples=10**6, deadline=0.6)


def mid_episode(watch: "Watcher") -> bool:
    last = watch.last_observation
    return last is not None and last.step >= 1 and not last.terminal


def start_pair_mid_episode(watch: "Watcher", nodes, when: str):
    """Simulator and classifier running, ``when`` = "episode 0" or "later" (6 decisions in), and
    a fresh report just seen: the episode is open.  Returns both processes and the run id."""
    simulator = nodes.start("simulator", auto_episodes=1000, **SIMULATOR)
    classifier = nodes.start("classifier", **CLASSIFIER)
    assert watch.spin_until(lambda: watch.runs, 60.0), simulator.tail()
    run = watch.runs[0]
    if when == "later":
        assert watch.spin_until(lambda: len(watch.decided(run)) >= 6, 60.0), classifier.tail()
    watch.last_observation = None  # a fresh report: its classifier is planning, the episode open
    assert watch.spin_until(lambda: mid_episode(watch), 30.0)
    return simulator, classifier, run


@pytest.mark.slow
@pytest.mark.parametrize("when", ["episode 0", "later"])
def test_classifier_killed_and_restarted_the_loop_resumes(domain, nodes, when):  # noqa: F811
    """kill -9 of the classifier right after a report of an open episode, and a restart: the new
    classifier answers the re-sent report of the episode it never saw start with ABORTED, and
    the loop goes on by itself.  A kill that still falls between two episodes loses nothing
    (nothing to abort): then the restarted classifier is killed again, at most three times."""
    with Watcher(domain) as watch:
        simulator, classifier, run = start_pair_mid_episode(watch, nodes, when)
        logs = []
        for _ in range(3):
            classifier.kill()
            before = len(watch.decided(run))
            killed = time.monotonic()
            logs.append(classifier.tail(40))
            classifier = nodes.start("classifier", **CLASSIFIER)
            # the simulator re-sends, and goes on with its next episodes by itself
            assert watch.spin_until(lambda: len(watch.decided(run)) >= before + 6, 60.0), simulator.tail()
            recovery = time.monotonic() - killed
            assert recovery < 30.0
            simulator.check_alive()
            if any(d.outcome == ClassificationDecision.ABORTED for d in watch.decided(run)):
                break
            watch.last_observation = None  # again, right after a fresh report of an open episode
            assert watch.spin_until(lambda: mid_episode(watch), 30.0)
    aborted = [d for d in watch.decided(run) if d.outcome == ClassificationDecision.ABORTED]
    assert aborted and all("never arrived" in d.detail for d in aborted), (
        [d.detail for d in aborted], logs, classifier.tail(40), simulator.tail(40))
    assert "re-sent the last report" in simulator.log_path.read_text()
    episodes = sorted({d.episode for d in watch.decided(run)})
    assert episodes == list(range(len(episodes)))  # no episode left without a decision


@pytest.mark.slow
@pytest.mark.parametrize("when", ["episode 0", "later"])
def test_simulator_killed_and_restarted_the_loop_resumes(domain, nodes, when):  # noqa: F811
    with Watcher(domain) as watch:
        simulator, classifier, first = start_pair_mid_episode(watch, nodes, when)
        seen = watch.last_observation  # the report just sent: its episode was open in the world
        simulator.kill()
        simulator = nodes.start("simulator", auto_episodes=1000, **SIMULATOR)
        assert watch.spin_until(lambda: len(watch.runs) == 2 and len(watch.decided(watch.runs[1])) >= 6, 60.0), (
            simulator.tail() + classifier.tail())
        second = watch.runs[1]
        # what was open when the simulator died is ABORTED, by the new run's step 0 (or the timeout)
        assert watch.spin_until(lambda: len({d.target_id for d in watch.decided(first)
                                             if d.episode == max(e.episode for e in watch.decided(first))}) == 2, 10.0)
        classifier.check_alive()
    # the seen report's episode ended either by that very report (the classifier decided at its step)
    # or ABORTED for the restart: never silently, never by anything else
    assert watch.spin_until(lambda: (first, seen.target_id, seen.episode) in watch.decisions, 10.0)
    end = watch.decisions[(first, seen.target_id, seen.episode)]
    if end.outcome == ClassificationDecision.ABORTED:
        assert "simulator restarted" in end.detail or "no report for" in end.detail, end.detail
    else:
        assert end.steps == seen.step, (end.outcome, end.steps, seen.step)
    assert second != first
    assert sorted({d.episode for d in watch.decided(second)})[0] == 0  # the new run counts from 0 again


def test_a_burst_of_80_targets_is_all_decided(domain, nodes):  # noqa: F811
    nodes.start("simulator", scenario="medical", n_targets=80, auto_episodes=1, resend_timeout=RESEND)
    classifier = nodes.start("classifier", scenario="medical", planner="exact")
    with Watcher(domain) as watch:  # decisions are latched: a watcher that joins after the episode still gets them
        assert watch.spin_until(lambda: len(watch.decisions) == 80, 90.0), classifier.tail()
    assert {d.target_id for d in watch.decisions.values()} == {f"t{k}" for k in range(80)}
    assert len({d.run_id for d in watch.decisions.values()}) == 1  # one simulator run


def test_a_burst_of_2000_reports_is_answered_or_counted(domain, nodes):  # noqa: F811
    """2000 step-0 reports at once (40 targets x 50 episodes): every one gets a belief answer."""
    problem = load_problem("medical")
    classifier = nodes.start("classifier", scenario="medical", planner="exact")
    step0 = SimulatedTarget(problem, "t", problem.horizon).reset(0, seed=1, true_model=0)
    with Watcher(domain) as watch:
        assert watch.spin_until(lambda: watch.observation_pub.get_subscription_count() > 0
                                and watch.belief_sub.get_publisher_count() > 0, 60.0), classifier.tail()
        stamp = watch.node.get_clock().now().to_msg()
        for k in range(2000):
            report = messages.observation_msg(step0, stamp)
            report.target_id, report.episode, report.run_id = f"b{k % 40}", k // 40, "burst"
            watch.observation_pub.publish(report)
        watch.spin_until(lambda: len(watch.beliefs) >= 2000, 60.0)
    log = classifier.log_path.read_text()
    dropped = sum(int(line.split("observation(s) dropped")[0].split()[-1]) for line in log.splitlines()
                  if "observation(s) dropped" in line)
    assert len(watch.beliefs) + dropped == 2000, (len(watch.beliefs), dropped)
    assert len(watch.beliefs) == 2000
    statuses = {b.status for b in watch.beliefs}
    assert statuses <= {Belief.STATUS_OK, Belief.STATUS_TERMINAL}, statuses
    # each newer episode of a target cut the older one short, explicitly
    superseded = [d for d in watch.decisions.values() if d.outcome == ClassificationDecision.ABORTED]
    assert len(superseded) >= 40 * 49 - 40 and all("started before it ended" in d.detail for d in superseded)


def in_imports(node: NodeProcess) -> bool:
    """The node module runs its imports (numpy, imported after its signal handlers, is mapped)."""
    return "_multiarray_umath" in Path(f"/proc/{node.process.pid}/maps").read_text()


#: Moments of a classifier's start-up: reached when the test holds for the node process.
START_UP_MOMENTS = {"imports": in_imports,
                    "warmed up": lambda node: "planner warmed up" in node.log_path.read_text(),
                    "active": lambda node: "]: active" in node.log_path.read_text()}


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize("moment", START_UP_MOMENTS)
def test_a_signal_at_any_moment_of_start_up_is_a_clean_stop(domain, nodes, sig, moment):  # noqa: F811
    classifier = nodes.start("classifier", scenario="wildlife", planner="mcts")
    reached, deadline = START_UP_MOMENTS[moment], time.monotonic() + 60.0
    while not reached(classifier) and time.monotonic() < deadline:
        classifier.check_alive()
        time.sleep(0.005)
    assert reached(classifier), classifier.tail()
    classifier.process.send_signal(sig)
    classifier.process.wait(timeout=30)
    log = classifier.log_path.read_text()
    assert classifier.process.returncode == 0 and "Traceback" not in log, log


def test_demo_refuses_a_busy_domain_id(domain, nodes):  # noqa: F811
    nodes.start("simulator", scenario="medical")
    result = subprocess.run([sys.executable, "-m", "activeclass_ros.cli", "demo", "--scenario", "medical",
                             "--domain-id", str(domain), "--episodes", "1"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode != 0
    assert f"ROS domain {domain} is in use" in result.stderr and "/simulator" in result.stderr, result.stderr


class ClockedWatcher(Watcher):
    """A watcher that also publishes ``/clock`` (100 Hz while it spins), at sim time
    ``start + wall seconds``; :meth:`jump` moves it."""

    def __init__(self, domain_id: int, start: float = 1000.0):
        super().__init__(domain_id)
        self.offset = start - time.monotonic()
        self.clock_pub = self.node.create_publisher(Clock, "/clock", 10)
        self.node.create_timer(0.01, self._tick)  # the probe's own clock is system time

    def _tick(self) -> None:
        now = time.monotonic() + self.offset
        self.clock_pub.publish(Clock(clock=Time(sec=int(now), nanosec=int(now % 1.0 * 1e9))))

    def jump(self, seconds: float) -> None:
        self.offset += seconds


def test_clock_going_back_ends_the_open_episodes_and_the_loop_goes_on(domain, nodes):  # noqa: F811
    """use_sim_time on both nodes and /clock going back 60 s mid-episode (a bag player started
    again): the open episodes end ABORTED ("clock jumped back 60.0 s") and the next episodes,
    stamped with the jumped-back clock, are decided within seconds (not once the clock has
    caught up with the old stamps a minute later)."""
    with ClockedWatcher(domain) as watch:
        simulator = nodes.start("simulator", auto_episodes=1000, use_sim_time=True, **SIMULATOR)
        classifier = nodes.start("classifier", use_sim_time=True, **CLASSIFIER)
        assert watch.spin_until(lambda: watch.runs, 60.0), simulator.tail()
        run = watch.runs[0]
        assert watch.spin_until(lambda: len(watch.decided(run)) >= 2, 60.0), classifier.tail()
        watch.last_observation = None
        assert watch.spin_until(lambda: mid_episode(watch), 30.0)
        open_episode = watch.last_observation.episode
        watch.jump(-60.0)
        jumped = time.monotonic()

        def resumed() -> bool:
            return any(d.episode > open_episode and d.outcome != ClassificationDecision.ABORTED
                       for d in watch.decided(run))

        assert watch.spin_until(resumed, 40.0), classifier.tail(30) + simulator.tail(30)
        print(f"clock jumped back 60 s: next episode decided {time.monotonic() - jumped:.1f} s later")
        simulator.check_alive()
        classifier.check_alive()
    # what was open ends by the jump: the classifier's own clock jumped back (60 s less the sim time
    # between two /clock ticks), or a report stamped after the jump came first; what the report
    # seen last had already decided ends as it did.  Never by the 30 s session timeout.
    by_jump = re.compile(r"clock jumped back (59\.[5-9]|60\.0) s|.*the sender's clock went back (59\.[5-9]|60\.0) s")
    ended = [d for d in watch.decided(run) if d.episode == open_episode]
    assert ended and all(bool(by_jump.fullmatch(d.detail)) == (d.outcome == ClassificationDecision.ABORTED)
                         for d in ended), [(d.outcome_name, d.detail) for d in ended]
    assert not any("no report for" in d.detail for d in watch.decided(run))
    episodes = sorted({d.episode for d in watch.decided(run)})
    assert episodes == list(range(len(episodes)))  # no episode left without a decision


def active_diagnostics(watch: Watcher, node: NodeProcess) -> list[DiagnosticArray]:
    """Waits until ``node`` publishes ``/diagnostics`` (it does only while active, its publishers
    matched to the watcher); the list the arrays go on arriving in."""
    arrays: list[DiagnosticArray] = []
    watch.node.create_subscription(DiagnosticArray, "/diagnostics", arrays.append, 10)
    assert watch.spin_until(lambda: arrays, 60.0), node.tail()
    watch.settle()
    return arrays


def change_state(watch: Watcher, node: str, transition: int) -> None:
    client = watch.node.create_client(ChangeState, f"/{node}/change_state")
    assert watch.spin_until(client.service_is_ready, 30.0)
    future = client.call_async(ChangeState.Request(transition=Transition(id=transition)))
    assert watch.spin_until(future.done, 30.0) and future.result().success
    watch.node.destroy_client(client)


def test_a_classifier_deactivated_longer_than_session_timeout_loses_nothing(domain, nodes):  # noqa: F811
    """Deactivated mid-episode for twice ``session_timeout``, the next report arriving while it is
    inactive: no decision goes into a disabled publisher, and once active again the re-sent report
    is answered (the episode goes on, or gets its decision)."""
    problem = load_problem("medical")
    classifier = nodes.start("classifier", scenario="medical", planner="exact", session_timeout=1.0)
    world = SimulatedTarget(problem, "t", problem.horizon)
    stamp = lambda: watch.node.get_clock().now().to_msg()  # noqa: E731
    with Watcher(domain) as watch:
        active_diagnostics(watch, classifier)
        watch.send(messages.observation_msg(world.reset(0, seed=3, true_model=0), stamp()))
        assert watch.spin_until(lambda: watch.actions, 10.0), classifier.tail()
        change_state(watch, "classifier", Transition.TRANSITION_DEACTIVATE)
        step1 = messages.observation_msg(world.step(problem.action_names.index(watch.actions[-1].action)), stamp())
        watch.observation_pub.publish(step1)  # heard while inactive: dropped (counted)
        inactive = time.monotonic()
        assert not watch.spin_until(lambda: watch.decisions, 2.0)  # twice session_timeout: nothing
        assert time.monotonic() - inactive >= 2.0
        change_state(watch, "classifier", Transition.TRANSITION_ACTIVATE)
        activated = time.monotonic()
        answer = watch.send(step1)  # the simulator's re-send
        assert answer.status != Belief.STATUS_TERMINAL or answer.status_detail != "episode already decided", (
            answer, classifier.tail())
        assert watch.spin_until(lambda: any(a.step == 1 for a in watch.actions) or watch.decisions, 10.0), (
            classifier.tail())
        print(f"re-activated: the re-sent report answered {time.monotonic() - activated:.2f} s later")
    assert not any("no report for" in d.detail for d in watch.decisions.values())
    log = classifier.log_path.read_text()
    assert "1 observation(s) dropped (the classifier is inactive)" in log, log


def test_a_second_classifier_of_the_same_name_refuses_to_activate(domain, nodes):  # noqa: F811
    first = nodes.start("classifier", scenario="medical", planner="exact")
    with Watcher(domain) as watch:
        active_diagnostics(watch, first)
        second = nodes.start("classifier", scenario="medical", planner="exact")
        assert watch.spin_until(lambda: second.process.poll() is not None, 60.0), second.tail()
        assert second.process.returncode == 2, second.tail()
        assert "another node named /classifier is on the ROS graph" in second.log_path.read_text(), second.tail()
        first.check_alive()
        # the first still answers
        problem = load_problem("medical")
        step0 = SimulatedTarget(problem, "t", problem.horizon).reset(0, seed=1, true_model=0)
        assert watch.send(messages.observation_msg(step0, watch.node.get_clock().now().to_msg())).status == (
            Belief.STATUS_OK)


def test_resent_reports_and_an_incompatible_publisher_in_the_diagnostics(domain, nodes):  # noqa: F811
    """A re-sent report is counted as such, not as a rejection (no WARN for it); a best-effort
    publisher on the reliable observation topic is shown (WARN); ``hardware_id`` names the host."""
    problem = load_problem("medical")
    classifier = nodes.start("classifier", scenario="medical", planner="exact")
    with Watcher(domain) as watch:
        diagnostics = active_diagnostics(watch, classifier)
        step0 = messages.observation_msg(SimulatedTarget(problem, "t", problem.horizon).reset(0, seed=1, true_model=0),
                                         watch.node.get_clock().now().to_msg())
        watch.send(step0)
        assert watch.spin_until(lambda: watch.actions, 10.0)
        watch.send(step0)  # re-sent: the same action again
        assert watch.spin_until(lambda: len(watch.actions) == 2, 10.0)

        def values(array: DiagnosticArray) -> dict[str, str]:
            return {kv.key: kv.value for kv in array.status[0].values}

        assert watch.spin_until(lambda: values(diagnostics[-1])["re-sent reports"] == "1", 10.0)
        status = diagnostics[-1].status[0]
        assert values(diagnostics[-1])["rejected reports"] == "0" and "rejected" not in status.message
        assert status.hardware_id == socket.gethostname()
        best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        watch.node.create_publisher(TargetObservation, ri.OBSERVATION_TOPIC, best_effort)
        assert watch.spin_until(lambda: "incompatible QoS" in diagnostics[-1].status[0].message, 20.0), (
            diagnostics[-1], classifier.tail())
        assert diagnostics[-1].status[0].level == DiagnosticStatus.WARN


def wait_while_running(process: subprocess.Popen, reached, seconds: float) -> None:
    """Until ``reached()``; fails with the process's output if it ends first or ``seconds`` pass."""
    deadline = time.monotonic() + seconds
    while not reached():
        assert process.poll() is None and time.monotonic() < deadline, process.communicate()
        time.sleep(0.1)


def test_a_foreign_node_joining_the_demos_domain_ends_it(domain, tmp_path):  # noqa: F811
    """The demo's claim holds for the whole run: a node it did not start that joins its domain
    later ends it, non-zero, with one clear line."""
    env = {**os.environ, "TMPDIR": str(tmp_path)}  # the demo's node logs land here: seen when it runs
    demo = subprocess.Popen([sys.executable, "-m", "activeclass_ros.cli", "demo", "--scenario", "medical",
                             "--planner", "exact", "--domain-id", str(domain), "--episodes", "100000"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_while_running(demo, lambda: any(": active" in p.read_text()
                                             for p in tmp_path.glob("activeclass-demo-*/classifier.log")), 90.0)
        with Watcher(domain) as watch:  # the foreign node
            joined = time.monotonic()
            watch.spin_until(lambda: demo.poll() is not None, 60.0)
        out, err = demo.communicate(timeout=30)
    finally:
        if demo.poll() is None:
            demo.kill()
            demo.wait()
    print(f"the demo ended {time.monotonic() - joined:.1f} s after a foreign node joined")
    assert demo.returncode != 0, (out, err)
    assert f"ROS domain {domain} is in use: /probe joined it during the run" in err, err
    assert "Traceback" not in err


def children(pid: int) -> dict[int, str]:
    """The child processes of ``pid``: their command lines."""
    found = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            if int(fields[1]) == pid:
                found[int(stat.parent.name)] = (stat.parent / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, IndexError, ValueError):
            continue  # gone meanwhile
    return found


def test_a_demo_whose_recorder_dies_says_so_and_how_to_recover(domain, tmp_path):  # noqa: F811
    """kill -9 of the demo's recorder mid-run: the demo exits non-zero with one line naming the
    cause, the partial bag and the command that recovers it; no traceback."""
    output = tmp_path / "crash.mcap"
    partial = partial_path(output)
    demo = subprocess.Popen([sys.executable, "-m", "activeclass_ros.cli", "demo", "--scenario", "medical",
                             "--planner", "exact", "--domain-id", str(domain), "--episodes", "100000",
                             "--record", str(output)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # writing messages, past the header
        wait_while_running(demo, lambda: partial.exists() and partial.stat().st_size > 4096, 120.0)
        [recorder] = [pid for pid, command in children(demo.pid).items() if "recorder_node" in command]
        os.kill(recorder, signal.SIGKILL)
        killed = time.monotonic()
        out, err = demo.communicate(timeout=60)
    finally:
        if demo.poll() is None:
            demo.kill()
            demo.wait()
    print(f"the demo ended {time.monotonic() - killed:.1f} s after its recorder was killed")
    assert demo.returncode not in (0, None), (out, err)
    first = err.splitlines()[0]
    assert "the recorder node was killed (signal 9)" in first and f"activeclass bag recover {partial}" in first, err
    assert "Traceback" not in err and not output.exists()
