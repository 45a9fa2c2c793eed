"""The simulator and classifier nodes as separate processes on a private ROS domain.

Every test gets its own random ``ROS_DOMAIN_ID``, discovery limited to this host and the
UDPv4 transport only (no shared-memory files left behind by a killed process).
"""

from __future__ import annotations

import math
import re
import subprocess
import sys

import numpy as np
import pytest

import rclpy  # noqa: E402 - pinned ROS 2 wheels and the package `make` builds: fail, never skip
import activeclass_msgs.msg  # noqa: F401,E402

from geometry_msgs.msg import Point  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from activeclass_msgs.msg import Belief  # noqa: E402

from activeclass_ros.core.exact import solve_exact  # noqa: E402
from activeclass_ros.online.simulation import SimulatedTarget  # noqa: E402
from activeclass_ros.nodes import messages  # noqa: E402
from activeclass_ros.nodes.classifier_node import ClassifierNode  # noqa: E402
from activeclass_ros.nodes.episode_driver import EpisodeDriver  # noqa: E402
from activeclass_ros.nodes.processes import NodeProcess  # noqa: E402
from activeclass_ros.nodes.params import ParameterError  # noqa: E402
from activeclass_ros.nodes.simulator_node import SimulatorNode  # noqa: E402
from activeclass_ros.domains.scenarios import load_problem  # noqa: E402

from ros_helpers import PARAMS, Probe  # noqa: E402

pytestmark = pytest.mark.ros


def driver_for(domain: int, *nodes: NodeProcess) -> EpisodeDriver:
    return EpisodeDriver(domain, check_alive=lambda: [n.check_alive() for n in nodes])


# ------------------------------------------------------------------------------ episodes
@pytest.mark.parametrize("planner", ["exact", "mcts"])
def test_episodes_complete_and_decisions_match_the_truth(domain, start, planner):
    problem = load_problem("intruder")
    p_max = solve_exact(problem, problem.root()).value  # ~0.81: P(reach G within H and D)
    nodes = [start("simulator", scenario="intruder", n_targets=2, seed=11),
             start("classifier", scenario="intruder", planner=planner, samples=1000, deadline=0.5)]
    with driver_for(domain, *nodes) as driver:
        driver.wait_until_ready(60.0)
        log = driver.run_episodes(12, ("t0", "t1"), timeout=30.0)
    summary = log.summary()
    assert summary["episodes"] == 24 and summary["outcomes"]["TIMEOUT"] == 0, summary
    # 24 episodes: the classified share is within ~3 standard deviations of P_max, and a
    # classification at lambda = 0.9 is right about 90% of the time
    assert abs(summary["classified_rate"] - p_max) < 0.3, summary
    assert summary["correct"] >= 0.75 * summary["classified"], summary
    assert set(log.truths) == set(log.results)
    assert summary["decisions"] > 24 and summary["latency_p50"] > 0


def test_classifier_logs_a_live_rerun_recording(domain, start, tmp_path):
    """``rerun:=<file>.rrd``: the belief of every step is in the recording, each episode from the prior."""
    from bag_helpers import read_rrd

    problem = load_problem("medical")
    path = tmp_path / "live.rrd"
    nodes = [start("simulator", scenario="medical", seed=2),
             start("classifier", scenario="medical", planner="exact", rerun=str(path))]
    with driver_for(domain, *nodes) as driver:
        driver.wait_until_ready(60.0)
        log = driver.run_episodes(2, ("t0",), timeout=20.0)
    assert log.summary()["outcomes"]["TIMEOUT"] == 0
    nodes[1].stop()  # SIGINT: the node closes the logger, which writes the rest
    assert nodes[1].process.returncode == 0, nodes[1].tail()
    assert "logging to rerun" in nodes[1].log_path.read_text()
    rrd = read_rrd(path)
    texts = [t[0] for t in rrd["/targets/t0/log"]["TextLog:text"]]
    decisions = sum("steps, cost" in t for t in texts)
    actions = sum("(exact: P(classified in time)" in t for t in texts)
    assert decisions == 2 and actions > 0
    observations = len(rrd["/targets/t0/stage"]["StateChange:state"])
    assert observations == actions + decisions  # every observation but the last of an episode is acted on
    prior = problem.goal_mass(problem.priors)[0]
    masses = []
    for j, value in enumerate(problem.goal_values):
        logged = np.array([v[0] for v in rrd[f"/targets/t0/belief/{value}"]["Scalars:scalars"]])
        starts = np.flatnonzero(np.isnan(logged)) + 1  # a gap before each episode's step-0 belief
        assert len(starts) == 2 and logged[starts] == pytest.approx([prior[j]] * 2)
        masses.append(logged[~np.isnan(logged)])
        assert len(masses[-1]) == observations
    assert np.sum(masses, axis=0) == pytest.approx(np.ones(observations))  # every model has a value


def test_reset_service(domain, start):
    nodes = [start("simulator", scenario="medical"), start("classifier", scenario="medical", planner="exact")]
    with driver_for(domain, *nodes) as driver:
        driver.wait_until_ready(60.0)
        first = driver.run_episode(("t0",), 20.0, true_model="d2", episode=4)
        refused = driver.reset(episode=4)
        unknown = driver.reset(true_model="d7")
        second = driver.run_episode(("t0",), 20.0, seed=3)
        driver.spin_until(lambda: len(driver.log.truths) == 2, 5.0)
    assert first == 4 and second == 5
    assert not refused.success and "must increase" in refused.message
    assert not unknown.success and "d7" in unknown.message
    assert driver.log.truths[("t0", 4)] == {"disease": "2"}
    assert driver.log.decided("t0", 4) and driver.log.decided("t0", 5)


def test_auto_episodes_without_reset_calls(domain, start):
    nodes = [start("simulator", scenario="intruder", auto_episodes=3),
             start("classifier", scenario="intruder", planner="exact")]
    with driver_for(domain, *nodes) as driver:
        assert driver.spin_until(lambda: all(driver.log.decided("t0", k) for k in range(3)), 60.0)


def test_timer_mode_applies_the_default_action_when_no_action_arrives(domain, start):
    start("simulator", scenario="intruder", mode="timer", step_period=0.3, default_action="alarm",
          true_model="animal")
    with Probe(domain) as probe:  # its action publisher makes it look like a classifier
        assert probe.spin_until(probe.reset_client.service_is_ready, 30.0)
        probe.settle()
        future = probe.reset_client.call_async(probe.reset_request())
        assert probe.spin_until(future.done, 10.0) and future.result().success
        assert probe.spin_until(lambda: len(probe.observations) >= 2, 10.0)
        probe.publish_action(probe.observations[-1], "observe")
        assert probe.spin_until(lambda: len(probe.observations) >= 4, 10.0)
    steps = {o.step: o.last_action for o in probe.observations}
    assert steps[1] == "alarm"  # nothing was sent for step 0
    assert steps[probe.acted_on + 1] == "observe" and steps[probe.acted_on + 2] == "alarm"


# ------------------------------------------------------------------------------ bad input
def test_bad_observations_over_the_topic_are_rejected(domain, start):
    problem = load_problem("intruder")
    classifier = start("classifier", scenario="intruder", planner="exact")
    world = SimulatedTarget(problem, "t0", problem.horizon)
    stamp = rclpy.clock.Clock().now().to_msg()

    def msg(report, **fields):
        out = messages.observation_msg(report, stamp)
        for key, value in fields.items():
            setattr(out, key, value)
        return out

    with Probe(domain) as probe:
        assert probe.spin_until(lambda: probe.observation_pub.get_subscription_count() > 0
                                and probe.belief_sub.get_publisher_count() > 0
                                and probe.action_sub.get_publisher_count() > 0, 60.0)
        classifier.check_alive()
        first = world.reset(0, seed=1, true_model=0)
        answer = probe.send(msg(first))
        assert answer.status == Belief.STATUS_OK
        assert probe.spin_until(lambda: probe.actions, 10.0)
        action = problem.action_names.index(probe.actions[-1].action)
        good = world.step(action)
        impossible = "r0c0" if good.state != "r0c0" else "r0c1"
        cases = {
            "NaN position": msg(good, position=Point(x=math.nan, y=1.0, z=0.0)),
            "out-of-grid cell": msg(good, row=12, col=3),
            "unknown state": msg(good, state="r42c0", row=-1, col=-1),
            "impossible under every model": msg(good, state=impossible, row=int(impossible[1]), col=int(impossible[3]),
                                                position=Point(x=int(impossible[3]) + 0.5, y=int(impossible[1]) + 0.5)),
            "unknown target id": msg(good, target_id="intruder-99"),
            "skipped step": msg(good, step=3),
            "unknown action": msg(good, last_action="teleport"),
        }
        answers = {name: probe.send(m) for name, m in cases.items()}
        accepted = probe.send(msg(good))
        repeated = probe.send(msg(good))
        classifier.check_alive()
    for name, belief in answers.items():
        assert belief.status == Belief.STATUS_REJECTED and belief.status_detail, name
        if name != "unknown target id":  # the last good belief: the prior of step 0
            assert (belief.step, list(belief.probabilities)) == (0, list(problem.priors)), name
    assert answers["unknown target id"].probabilities.tolist() == []
    assert accepted.status in (Belief.STATUS_OK, Belief.STATUS_TERMINAL) and accepted.step == 1
    assert repeated.status in (Belief.STATUS_REJECTED, Belief.STATUS_TERMINAL)
    log = classifier.log_path.read_text()
    assert log.count("rejected observation") >= len(cases)


# ------------------------------------------------------------------------------ parameters
@pytest.fixture
def context(domain):
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    yield ctx
    rclpy.try_shutdown(context=ctx)


@pytest.mark.parametrize("node_class, name, value, message", [
    (ClassifierNode, "planner", "greedy", "not one of exact, ams, mcts"),
    (ClassifierNode, "samples", 0, "samples"),
    (ClassifierNode, "deadline", -0.5, "deadline"),
    (ClassifierNode, "deadline", math.nan, "deadline"),
    (ClassifierNode, "deadline", "soon", "deadline"),
    (ClassifierNode, "thresholds", [0.4], "outside (0.5, 1]"),
    (ClassifierNode, "thresholds", [0.9, 0.9, 0.9], "give 1 or 2 values"),
    (ClassifierNode, "horizon", -2, "horizon"),
    (ClassifierNode, "scenario", "mars", "not one of"),
    (ClassifierNode, "model_path", "/no/such/model.yaml", "no such model file"),
    (ClassifierNode, "overrides", ["gamma"], "expected key=value"),
    (ClassifierNode, "rerun", "nowhere", "rerun sink 'nowhere'"),
    (SimulatorNode, "mode", "fast", "not one of lockstep, timer"),
    (SimulatorNode, "step_period", 0.0, "step_period"),
    (SimulatorNode, "default_action", "shout", "not one of observe, alarm"),
    (SimulatorNode, "true_model", "alien", "true model 'alien'"),
    (SimulatorNode, "target_ids", ["a", "a"], "all distinct"),
    (SimulatorNode, "n_targets", 0, "n_targets"),
])
def test_invalid_parameters_are_refused(context, node_class, name, value, message):
    overrides = [Parameter("planner", value="exact")] if node_class is ClassifierNode and name != "planner" else []
    with pytest.raises(ParameterError) as err:
        node_class(context=context, parameter_overrides=overrides + [Parameter(name, value=value)])
    assert message in str(err.value) and name.split("_")[0] in str(err.value)


def test_rerun_spawn_without_a_display_is_refused_with_the_reason(context, monkeypatch):
    """``rerun:=spawn`` where no viewer can open: a start-up error that says why, not a
    classifier logging into a viewer that exited."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    from activeclass_ros.viz import viewer

    monkeypatch.setattr(viewer, "DEFAULT_PORT", viewer.free_port())  # not a viewer someone runs on 9876
    with pytest.raises(ParameterError, match="parameter rerun: .*neither DISPLAY nor WAYLAND_DISPLAY"):
        ClassifierNode(context=context, parameter_overrides=[Parameter("planner", value="exact"),
                                                             Parameter("rerun", value="spawn")])


def test_valid_parameters_configure_the_task(context):
    node = ClassifierNode(context=context, parameter_overrides=[
        Parameter("planner", value="exact"), Parameter("thresholds", value=[0.95]), Parameter("horizon", value=4),
        Parameter("cost_bound", value=math.inf), Parameter("deadline", value=1)])
    try:
        task = node.loop.problem.task
        assert task.thresholds == {"human": 0.95, "animal": 0.95} and task.horizon == 4
        assert math.isinf(task.cost_bound) and node.loop.deadline == 1.0
    finally:
        node.destroy_node()


def test_rerun_is_imported_only_when_asked_for(domain):
    code = ("import sys, rclpy\n"
            "from rclpy.parameter import Parameter\n"
            "from activeclass_ros.nodes.classifier_node import ClassifierNode\n"
            "rclpy.init()\n"
            "ClassifierNode(parameter_overrides=[Parameter('planner', value='exact')]).destroy_node()\n"
            "print('rerun' in sys.modules)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split()[-1] == "False"


def test_launch_overrides_are_the_params_file_and_command_line_settings(tmp_path):
    from activeclass_ros.nodes.classifier_params import launch_overrides

    params_file = tmp_path / "classifier.yaml"
    params_file.write_text("classifier:\n  ros__parameters:\n    horizon: 5\n    thresholds: [0.95]\n")
    overrides = launch_overrides(params_file, {"scenario": "intruder", "overrides": ["gamma=0.2"]})
    assert overrides == {"gamma": 0.2, "horizon": 5, "thresholds.human": 0.95, "thresholds.animal": 0.95}
    assert launch_overrides(params_file, {"scenario": "intruder", "horizon": 3})["horizon"] == 3
    assert launch_overrides(PARAMS / "classifier.yaml", {"scenario": "medical"}) == {}


def test_bad_parameter_exits_with_one_line(domain):
    result = subprocess.run([sys.executable, "-m", "activeclass_ros.nodes.classifier_node", "--ros-args",
                             "-p", "planner:=greedy"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert "parameter planner: 'greedy' is not one of" in result.stderr and "Traceback" not in result.stderr


@pytest.mark.parametrize("module", ["simulator_node", "classifier_node"])
def test_help(module):
    result = subprocess.run([sys.executable, "-m", f"activeclass_ros.nodes.{module}", "--help"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and "parameters" in result.stdout and "scenario" in result.stdout
    assert not re.search(r":[a-z]+:`|``", result.stdout), "raw Sphinx markup in --help"
