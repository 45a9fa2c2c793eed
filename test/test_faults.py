"""Fault injection across real processes: kill -9 and restart of either node, bursts, many
targets, signals during the classifier's warm-up, a busy ROS domain (docs/ros.md, "Protocol").

Every test runs on its own random ``ROS_DOMAIN_ID`` with discovery limited to this host (the
``domain`` fixture of test_nodes).  The simulator re-sends after 1 s here (default 2 s), so
a recovery takes a few seconds, most of it the restarted node's start-up.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from activeclass_msgs.msg import Belief, ClassificationDecision, TargetObservation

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
