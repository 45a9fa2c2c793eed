"""ROS 2 conventions across real processes: namespaces, live parameters, lifecycle, diagnostics,
markers, /clock, the launch file (docs/ros.md).

Every test gets its own random ``ROS_DOMAIN_ID`` with discovery limited to this host
(the ``domain`` and ``start`` fixtures of conftest.py).
"""

from __future__ import annotations

import sys
import time

import pytest

import rclpy  # noqa: F401 - pinned ROS 2 wheels: fail, never skip

from activeclass_ros.nodes.episode_driver import EpisodeDriver
from activeclass_ros.nodes import ros_interface as ri

from ros_helpers import PARAMS

pytestmark = pytest.mark.ros


# ------------------------------------------------------------------------------ namespaces
def test_two_namespaced_pairs_on_one_domain_run_independently(domain, start):  # noqa: F811
    """/r1 plays medical target a0, /r2 medical target b0 with another true model: each driver sees
    only its own pair's traffic, and every name resolves under its namespace."""
    nodes = {ns: [start("simulator", namespace=ns, scenario="medical", target_ids=[target], true_model=model),
                  start("classifier", namespace=ns, scenario="medical", planner="exact")]
             for ns, target, model in (("/r1", "a0", "d1"), ("/r2", "b0", "d2"))}
    logs = {}
    for ns, target in (("/r1", "a0"), ("/r2", "b0")):
        with EpisodeDriver(domain, lambda: [n.check_alive() for n in nodes[ns]], namespace=ns) as driver:
            driver.wait_until_ready(60.0)
            logs[ns] = driver.run_episodes(2, (target,), timeout=20.0)
            names = [f"{ns}/{topic.name}" for topic in ri.TOPICS]  # every topic under the namespace
            assert driver.spin_until(lambda: all(driver.node.get_publishers_info_by_topic(n) for n in names), 10.0)
            assert f"{ns}/{ri.RESET_EPISODE_SERVICE}" in dict(driver.node.get_service_names_and_types())
            assert not any(name.startswith("/activeclass/") for name, _ in driver.node.get_topic_names_and_types())
    for ns, target, model in (("/r1", "a0", "d1"), ("/r2", "b0", "d2")):
        log = logs[ns]
        assert log.summary()["outcomes"]["TIMEOUT"] == 0
        assert {t for t, _ in log.truths} == {t for t, _ in log.results} == {target}  # nothing of the other pair
        assert set(log.true_models.values()) == {model}


# ------------------------------------------------------------------------------ parameters
def call(driver: EpisodeDriver, send, timeout: float = 10.0, resend_after: float = 2.0):
    """The answer to the request ``send()`` makes, sent again every ``resend_after`` seconds.

    Only for requests that may be repeated.  A service whose response writer has not yet matched
    a new client's reader drops the response (Fast DDS waits 100 ms, then gives up); on a loaded
    machine that can happen to a client's first requests even after
    :meth:`~activeclass_ros.nodes.episode_driver.IsolatedNode.settle`, so a lost answer is asked for again.
    """
    futures = [send()]
    end = time.monotonic() + timeout
    while not driver.spin_until(lambda: any(f.done() for f in futures), resend_after):
        assert time.monotonic() < end, f"no answer within {timeout:g} s"
        futures.append(send())
    return next(f for f in futures if f.done()).result()


def simulations_of(log, episode: int) -> set[int]:
    return {simulations for (_, ep, _), (_, _, simulations) in log.acted_at.items() if ep == episode}


def test_parameters_read_in_one_call_and_samples_set_at_runtime_takes_effect(domain, start, tmp_path):  # noqa: F811
    """Bulk get answers every listed parameter; ``samples`` set over the parameter service applies from
    the next decision (and is recorded as a parameter event); bad and read-only values are refused
    with a reason."""
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    from activeclass_ros.bag import read_bag

    bag_path = tmp_path / "params.mcap"
    nodes = [start("simulator", scenario="intruder", seed=4, min_subscribers=3),
             start("classifier", scenario="intruder", planner="mcts", samples=300, deadline=0.0),
             start("recorder", scenario="intruder", output=str(bag_path))]
    with EpisodeDriver(domain, lambda: [n.check_alive() for n in nodes]) as driver:
        driver.wait_until_ready(60.0)
        driver.wait_for_recorder(30.0)
        client = AsyncParameterClient(driver.node, "classifier")
        assert client.wait_for_services(10.0)
        names = call(driver, lambda: client.list_parameters()).result.names
        values = call(driver, lambda: client.get_parameters(names)).values
        assert len(values) == len(names) > 15 and all(v.type != 0 for v in values)  # every one has a value
        by_name = dict(zip(names, values))
        assert by_name["overrides"].type == Parameter.Type.STRING_ARRAY.value
        assert list(by_name["thresholds"].double_array_value) == []
        descriptors = dict(zip(names, call(driver, lambda: client.describe_parameters(names)).descriptors))
        assert not descriptors["samples"].read_only and descriptors["seed"].read_only
        assert "read-only" in descriptors["seed"].description

        driver.run_episode(("t0",), 30.0, episode=1)
        results = call(driver, lambda: client.set_parameters([Parameter("samples", value=40)])).results
        assert results[0].successful, results[0].reason
        refused = call(driver, lambda: client.set_parameters([Parameter("thresholds", value=[0.4])])).results[0]
        assert not refused.successful and "outside (0.5, 1]" in refused.reason
        read_only = call(driver, lambda: client.set_parameters([Parameter("seed", value=5)])).results[0]
        assert not read_only.successful and "read-only" in read_only.reason
        driver.run_episode(("t0",), 30.0, episode=2)
        assert call(driver, lambda: client.get_parameters(["samples"])).values[0].integer_value == 40
    assert max(simulations_of(driver.log, 1)) == 300 and max(simulations_of(driver.log, 2)) == 40
    assert simulations_of(driver.log, 2) <= set(range(1, 41))
    for node in nodes:
        node.stop()
    log = nodes[1].log_path.read_text()
    assert "set samples=40: applies from the next decision" in log and "refused to set thresholds" in log
    events = [m for m in read_bag(bag_path).messages("rcl_interfaces/msg/ParameterEvent")]
    from rclpy.serialization import deserialize_message
    from rcl_interfaces.msg import ParameterEvent
    changed = [(e.node, p.name, p.value.integer_value) for e in (deserialize_message(m.data, ParameterEvent)
                                                                  for m in events) for p in e.changed_parameters]
    assert ("/classifier", "samples", 40) in changed


def test_an_unknown_parameter_override_is_an_error_listing_the_valid_names(domain, tmp_path):  # noqa: F811
    import subprocess

    params_file = tmp_path / "typo.yaml"
    params_file.write_text("/**/simulator:\n  ros__parameters:\n    n_target: 2\n")
    bag = PARAMS.parent.parent / "bags" / "medical.mcap"
    for module, args, typo, valid in (("classifier_node", ["--ros-args", "-p", "sampels:=10"], "sampels", "samples"),
                                      ("simulator_node", ["--ros-args", "--params-file", str(params_file)],
                                       "n_target", "n_targets"),
                                      ("bag_player_node", [str(bag), "--ros-args", "-p", "rate:=2"], "rate",
                                       "use_sim_time")):
        result = subprocess.run([sys.executable, "-m", f"activeclass_ros.nodes.{module}", *args],
                                capture_output=True, text=True, timeout=60)
        assert result.returncode == 2, result.stderr
        assert f"unknown parameter {typo} for node" in result.stderr and "Traceback" not in result.stderr
        assert valid in result.stderr.split("valid: ")[1].strip().split(", ")


# ------------------------------------------------------------------------------ lifecycle
class LifecycleClient:
    """``ros2 lifecycle get/set`` for one node, from a driver's node."""

    GOAL = {"configure": "inactive", "activate": "active", "deactivate": "inactive", "cleanup": "unconfigured",
            "unconfigured_shutdown": "finalized"}

    def __init__(self, driver: EpisodeDriver, node_name: str):
        from lifecycle_msgs.srv import ChangeState, GetState

        self.driver, self.ChangeState, self.GetState = driver, ChangeState, GetState
        self.get = driver.node.create_client(GetState, f"{node_name}/get_state")
        self.change = driver.node.create_client(ChangeState, f"{node_name}/change_state")
        assert driver.spin_until(lambda: self.get.service_is_ready() and self.change.service_is_ready(), 30.0)
        driver.settle()

    def state(self) -> str:
        return call(self.driver, lambda: self.get.call_async(self.GetState.Request())).current_state.label

    def set(self, transition: str) -> bool:
        """Whether the transition succeeded.  A transition is not repeated: when its answer is lost
        (see :func:`call`), the node's state tells whether it took place."""
        from lifecycle_msgs.msg import Transition

        request = self.ChangeState.Request()
        request.transition.id = getattr(Transition, f"TRANSITION_{transition.upper()}")
        before, future = self.state(), self.change.call_async(request)
        if self.driver.spin_until(future.done, 5.0):
            return future.result().success
        return self.state() == self.GOAL[transition] != before


def test_lifecycle_transitions_from_a_client(domain, start):  # noqa: F811
    """autostart:=false waits unconfigured; configure -> inactive (no answers), activate -> the episode
    is decided, deactivate/cleanup/shutdown as Nav2's servers; an inactive simulator refuses resets."""
    nodes = [start("simulator", scenario="medical", resend_timeout=0.3),
             start("classifier", scenario="medical", planner="exact", autostart=False)]
    with EpisodeDriver(domain, lambda: [n.check_alive() for n in nodes]) as driver:
        classifier, simulator = LifecycleClient(driver, "classifier"), LifecycleClient(driver, "simulator")
        assert (classifier.state(), simulator.state()) == ("unconfigured", "active")
        assert classifier.set("configure") and classifier.state() == "inactive"
        driver.wait_until_ready(30.0)  # the configured classifier's publishers are there
        episode = driver.reset(episode=1).episode
        driver.log.expect("t0", episode)
        assert not driver.spin_until(lambda: driver.log.decided("t0", episode), 1.5)  # inactive: no answer
        assert not driver.log.acted_at
        assert classifier.set("activate") and classifier.state() == "active"
        assert driver.spin_until(lambda: driver.log.decided("t0", episode), 20.0)  # the re-sent report is answered
        assert classifier.set("deactivate") and classifier.state() == "inactive"
        assert classifier.set("cleanup") and classifier.state() == "unconfigured"
        assert not classifier.set("activate")  # not from unconfigured
        assert classifier.set("unconfigured_shutdown") and classifier.state() == "finalized"
        assert simulator.set("deactivate") and simulator.state() == "inactive"
        refused = driver.reset(episode=2)
        assert not refused.success and "not active" in refused.message
        assert simulator.set("activate") and driver.reset(episode=3).success
    log = nodes[1].log_path.read_text()
    assert "planner warmed up" in log and "shut down (finalized)" in log


# ------------------------------------------------------------------------------ diagnostics
def test_diagnostics_are_published_about_once_a_second_with_meaningful_levels(domain, start):  # noqa: F811
    """OK while the loop runs (decisions, planner, latency p95 among the values); a rejected report
    turns the classifier's status to WARN for the next period."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from activeclass_msgs.msg import TargetObservation
    from activeclass_ros.domains.scenarios import load_problem
    from activeclass_ros.nodes import messages
    from activeclass_ros.online.simulation import SimulatedTarget

    nodes = [start("simulator", scenario="medical"),
             start("classifier", scenario="medical", planner="exact")]
    arrays: list[tuple[float, DiagnosticArray]] = []
    with EpisodeDriver(domain, lambda: [n.check_alive() for n in nodes]) as driver:

        driver.node.create_subscription(DiagnosticArray, ri.DIAGNOSTICS.name,
                                        lambda m: arrays.append((time.monotonic(), m)), ri.DIAGNOSTICS.qos)
        driver.wait_until_ready(60.0)
        log = driver.run_episodes(2, ("t0",), timeout=20.0)
        assert log.summary()["outcomes"]["TIMEOUT"] == 0, "\n".join(n.tail(30) for n in nodes)
        statuses = lambda name: [(t, s) for t, a in arrays for s in a.status if s.name == name]  # noqa: E731
        assert driver.spin_until(lambda: len(statuses("classifier: planning")) >= 3, 5.0)
        _, ok = statuses("classifier: planning")[-1]
        values = {kv.key: kv.value for kv in ok.values}
        assert ok.level == DiagnosticStatus.OK, ok.message
        assert values["planner"] == "exact" and int(values["decisions"]) > 0 and values["episodes decided"] == "2"
        assert float(values["latency p95 (s)"]) > 0 and values["rejected reports"] == "0"
        assert {"targets open", "deadline misses", "simulations per decision"} <= set(values)
        times = [t for t, _ in statuses("classifier: planning")]
        assert all(0.5 < b - a < 1.6 for a, b in zip(times, times[1:])), times  # ~1 Hz
        assert statuses("simulator: episodes")[-1][1].level == DiagnosticStatus.OK

        problem = load_problem("medical")
        bad = messages.observation_msg(SimulatedTarget(problem, "x", problem.horizon).reset(0, seed=1, true_model=0),
                                       driver.node.get_clock().now().to_msg())
        bad.scenario = "wildlife"
        publisher = driver.node.create_publisher(TargetObservation, ri.OBSERVATION_TOPIC, ri.OBSERVATION_QOS)
        assert driver.spin_until(lambda: publisher.get_subscription_count() >= 2, 10.0)
        count = len(statuses("classifier: planning"))
        publisher.publish(bad)
        warned = lambda: [s for _, s in statuses("classifier: planning")[count:]  # noqa: E731
                          if s.level == DiagnosticStatus.WARN]
        assert driver.spin_until(warned, 5.0)
        assert "1 report(s) rejected" in warned()[0].message


# ------------------------------------------------------------------------------ markers
def test_markers_of_the_map_and_the_targets_are_published_and_recorded(domain, start, tmp_path):  # noqa: F811
    """A late subscriber gets the latched map (every obstacle, the sensitive zone, the hiding cell);
    each report's target sphere is grey until the classifier's belief is known, then that belief's
    colour; the recorder keeps the markers and /diagnostics."""
    from visualization_msgs.msg import Marker, MarkerArray

    from activeclass_ros.bag import read_bag
    from activeclass_ros.domains.scenarios import load_problem
    from activeclass_ros.nodes.markers import belief_colour
    from activeclass_ros.viz.scene import grid_scene

    bag_path = tmp_path / "markers.mcap"
    nodes = [start("simulator", scenario="intruder", seed=3, min_subscribers=3),
             start("classifier", scenario="intruder", planner="exact"),
             start("recorder", scenario="intruder", output=str(bag_path))]
    scenes: list[MarkerArray] = []
    with EpisodeDriver(domain, lambda: [n.check_alive() for n in nodes]) as driver:
        driver.node.create_subscription(MarkerArray, ri.SCENE_MARKERS.name, scenes.append, ri.SCENE_MARKERS.qos)
        driver.wait_until_ready(60.0)
        driver.wait_for_recorder(30.0)
        driver.run_episodes(2, ("t0",), timeout=20.0)
        maps: list[MarkerArray] = []
        driver.node.create_subscription(MarkerArray, ri.MAP_MARKERS.name, maps.append, ri.MAP_MARKERS.qos)
        assert driver.spin_until(lambda: maps, 10.0)  # latched: a late subscriber gets it
        driver.spin_until(lambda: False, 1.5)  # a diagnostics period for the bag
    scene = grid_scene(load_problem("intruder"))
    by_ns = {m.ns: m for m in maps[0].markers}
    assert {m.header.frame_id for m in maps[0].markers} == {"map"}
    assert len(by_ns["obstacles"].points) == int(scene.blocked.sum()) > 0
    assert len(by_ns["sensitive"].points) == len(scene.sensitive) > 0 and len(by_ns["hiding"].points) == 1
    assert by_ns["grid"].type == Marker.LINE_LIST
    spheres = [m for array in scenes for m in array.markers if m.ns == "targets"]
    assert len(spheres) == len(driver.log.observed_at) > 0  # one per report
    rgb = lambda c: (round(c.r, 3), round(c.g, 3), round(c.b, 3))  # noqa: E731 - float32 on the wire
    grey = rgb(belief_colour(None))
    assert rgb(spheres[0].color) == grey and any(rgb(s.color) != grey for s in spheres)
    labels = [m.text for array in scenes for m in array.markers if m.ns == "labels"]
    assert labels[0] == "t0" and any(text.startswith("t0 ") for text in labels)  # id, then the leading value

    for node in nodes:
        node.stop()
    counts = read_bag(bag_path).topic_counts()
    assert counts["/activeclass/markers/map"] == 1 and counts["/activeclass/markers/scene"] == len(spheres)
    assert counts["/diagnostics"] >= 2


# ------------------------------------------------------------------------------ /clock
def test_bag_player_publishes_clock_and_a_node_with_use_sim_time_follows_it(domain, start):  # noqa: F811
    """``bag_player --clock``: /clock runs through the bag's log times, never backwards; a classifier
    with use_sim_time:=true answers the replayed observations with stamps in bag time (its latched
    decisions show it)."""
    import subprocess
    import sys

    from rosgraph_msgs.msg import Clock
    from activeclass_msgs.msg import ClassificationDecision
    from activeclass_ros.bag import read_bag
    from activeclass_ros.domains.scenarios import config_dir
    from activeclass_ros.nodes.messages import seconds

    bag_path = config_dir().parent / "bags" / "medical.mcap"
    log_times = [m.log_time for m in read_bag(bag_path).messages()]
    first, last = min(log_times) / 1e9, max(log_times) / 1e9
    classifier = start("classifier", scenario="medical", planner="exact", use_sim_time=True)
    clock: list[float] = []
    decisions: list[ClassificationDecision] = []
    with EpisodeDriver(domain, classifier.check_alive) as driver:
        driver.node.create_subscription(Clock, ri.CLOCK.name, lambda m: clock.append(seconds(m.clock)), ri.CLOCK.qos)
        assert driver.spin_until(lambda: driver.node.count_publishers(ri.DECISION_TOPIC) > 0, 60.0)
        player = subprocess.Popen([sys.executable, "-m", "activeclass_ros.nodes.bag_player_node", str(bag_path),
                                   "--topics", "/" + ri.OBSERVATION_TOPIC, "--rate", "0.05", "--clock", "50",
                                   # the classifier and this driver subscribe to both topics: wait for
                                   # both, else the classifier's /clock subscription alone starts the play
                                   "--wait-for-subscribers", "30", "--subscribers", "2"],
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                  text=True)
        driver.spin_until(lambda: player.poll() is not None, 60.0)
        out = player.communicate(timeout=10)[0]
        assert player.returncode == 0, out
        driver.node.create_subscription(ClassificationDecision, ri.DECISION_TOPIC, decisions.append,
                                        ri.DECISION_QOS)  # latched: every decision of the replay
        assert driver.spin_until(lambda: len(decisions) == 6, 10.0), len(decisions)  # the bag's 6 episodes
    assert len(clock) > 10 and clock == sorted(clock)
    assert first - 1e-6 <= clock[0] and clock[-1] <= last + 1e-6 and clock[-1] - clock[0] > 0.5 * (last - first)
    stamps = [seconds(d.header.stamp) for d in decisions]
    assert all(first - 1.0 <= s <= last + 1.0 for s in stamps), (first, last, stamps)


# ------------------------------------------------------------------------------ launch file
LAUNCH_FILE = PARAMS.parent.parent / "launch" / "surveillance.launch.py"
REQUIRED_LAUNCH_ARGUMENTS = {"namespace", "params_file", "use_sim_time", "log_level", "scenario", "planner",
                             "autostart"}


def load_launch_file(monkeypatch):
    """The launch file's description with the few ROS 2 launch classes it uses stubbed (launch has no
    PyPI wheel): ``(declared arguments: name -> default, every LaunchConfiguration it reads, the
    OpaqueFunction's function)``."""
    import importlib.util
    import types

    read: list[str] = []

    class LaunchConfiguration:
        def __init__(self, name):
            self.name = name
            read.append(name)

        def perform(self, context):
            return context[self.name]

    class Recorded:
        def __init__(self, *args, **kwargs):
            self.args, self.kwargs = args, kwargs

    stubs = {"launch": {"LaunchDescription": Recorded}, "launch.actions": {
        "DeclareLaunchArgument": Recorded, "OpaqueFunction": Recorded},
        "launch.substitutions": {"LaunchConfiguration": LaunchConfiguration},
        "launch_ros": {}, "launch_ros.actions": {"Node": Recorded},
        "ament_index_python.packages": {"get_package_share_directory": lambda package: str(PARAMS.parent.parent)}}
    for name, attributes in stubs.items():
        monkeypatch.setitem(sys.modules, name, types.SimpleNamespace(**attributes))
    spec = importlib.util.spec_from_file_location("surveillance_launch", LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    description = module.generate_launch_description()
    entities = description.args[0]
    declared = {e.args[0]: e.kwargs["default_value"] for e in entities if "default_value" in e.kwargs}
    function = next(e.kwargs["function"] for e in entities if "function" in e.kwargs)
    return declared, read, function


def test_every_launch_argument_and_parameter_exists_and_the_launched_nodes_run(domain, tmp_path, monkeypatch):  # noqa: F811
    """The launch file declares the documented arguments and reads no other; every parameter it sets
    (its dict and the params files) is one the node declares; the two nodes started as it starts
    them (namespace, log level, params files, parameters) run an episode."""
    import signal
    import subprocess

    import yaml

    from activeclass_ros.nodes.classifier_params import CLASSIFIER_SPECS
    from activeclass_ros.nodes.lifecycle import LIFECYCLE_SPECS
    from activeclass_ros.nodes.simulator_node import SIMULATOR_SPECS

    declared, read, surveillance_nodes = load_launch_file(monkeypatch)
    assert REQUIRED_LAUNCH_ARGUMENTS <= set(declared)
    valid = {"simulator": {s.name for s in SIMULATOR_SPECS + LIFECYCLE_SPECS} | {"use_sim_time"},
             "classifier": {s.name for s in CLASSIFIER_SPECS + LIFECYCLE_SPECS} | {"use_sim_time"}}
    extra = tmp_path / "both.yaml"
    extra.write_text("/**/simulator:\n  ros__parameters:\n    seed: 5\n"
                     "/**/classifier:\n  ros__parameters:\n    samples: 200\n    deadline: 0.0\n")
    context = {**declared, "namespace": "lt", "log_level": "warn", "scenario": "medical", "planner": "mcts",
               "params_file": str(extra), "auto_episodes": "0"}
    nodes = surveillance_nodes(context)
    assert set(read) <= set(declared)  # every argument it reads is declared
    processes = []
    try:
        for node in nodes:
            name = node.kwargs["executable"]
            assert name == node.kwargs["name"] and name in valid
            files, values = node.kwargs["parameters"][:-1], node.kwargs["parameters"][-1]
            assert files[-1] == str(extra)
            assert set(values) <= valid[name], set(values) - valid[name]
            for path in files:
                sections = yaml.safe_load(open(path))
                assert set(sections[f"/**/{name}"]["ros__parameters"]) <= valid[name], path
            command = [sys.executable, "-m", f"activeclass_ros.nodes.{name}_node", "--ros-args",
                       "-r", f"__ns:=/{node.kwargs['namespace'].perform(context)}",
                       *[a.perform(context) if hasattr(a, "perform") else a for a in node.kwargs["arguments"][1:]]]
            for path in files:
                command += ["--params-file", path]
            for key, value in values.items():
                command += ["-p", f"{key}:={value.perform(context)}"]
            log = open(tmp_path / f"{name}.log", "w")
            processes.append((name, subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT)))
        check = lambda: [p.poll() is None or pytest.fail(open(tmp_path / f"{n}.log").read())  # noqa: E731
                         for n, p in processes]
        with EpisodeDriver(domain, check, namespace="/lt") as driver:
            driver.wait_until_ready(60.0)
            log = driver.run_episodes(1, ("t0",), timeout=20.0)
        assert log.summary()["outcomes"]["TIMEOUT"] == 0
        assert log.acted_at, (log.results, log.observed_at)
        assert max(s for _, _, s in log.acted_at.values()) == 200  # the params_file's samples, no deadline
    finally:
        for _, process in processes:
            process.send_signal(signal.SIGINT)
            process.wait(timeout=10)
    assert all(process.returncode == 0 for _, process in processes)
    assert "planner warmed up" not in open(tmp_path / "classifier.log").read()  # log_level warn: no INFO
