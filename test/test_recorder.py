"""The recorder node on a live (isolated) ROS graph: clean stop, SIGKILL, and the bag player.

Each test runs its processes on its own random ROS domain, localhost only.  A small
publisher process plays the simulator/classifier side with known messages, so every
recorded message can be checked field by field; ``test_demo_record`` records the real
``activeclass demo`` when it is available.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

import activeclass_msgs.msg  # noqa: F401,E402 - built by `make` (scripts/build_msgs.sh): fail, never skip

from activeclass_msgs.msg import Belief  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from rclpy.duration import Duration  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from rosbags.highlevel import AnyReader  # noqa: E402

from activeclass_ros.nodes import ros_interface as ri  # noqa: E402
from activeclass_ros.bag import BagError, read_bag  # noqa: E402
from activeclass_ros.bag.metadata import ROSBAG2_RECORD  # noqa: E402
from activeclass_ros.bag.recovery import recover_bag  # noqa: E402
from activeclass_ros.files.outputs import partial_path  # noqa: E402
from activeclass_ros.bag.replay import replay_bag  # noqa: E402
from activeclass_ros.nodes.recorder_node import message_class, recorder_arguments  # noqa: E402

pytestmark = pytest.mark.ros
OBSERVATION_TYPE = "activeclass_msgs/msg/TargetObservation"
SHARE = Path(sys.prefix) / "share"

#: Publishes every interface topic with step-numbered messages; prints "SENT <step> <time_ns>".
PUBLISHER = textwrap.dedent("""
    import sys, time
    import rclpy
    from activeclass_msgs.msg import (Belief, ClassificationDecision, GroundTruth, PlannedAction,
                                      TargetObservation, TypeDetection)
    from activeclass_ros.nodes import ros_interface as ri
    count, period = int(sys.argv[1]), float(sys.argv[2])
    rclpy.init()
    node = rclpy.create_node("fake_loop")
    pubs = {t.name: node.create_publisher(type_, t.name, t.qos) for t, type_ in zip(ri.TOPICS, (
        TargetObservation, PlannedAction, Belief, ClassificationDecision, GroundTruth))}
    deadline = time.monotonic() + 30
    while any(p.get_subscription_count() == 0 for p in pubs.values()):
        if time.monotonic() > deadline:
            sys.exit("the recorder never subscribed")
        time.sleep(0.05)
    pubs[ri.GROUND_TRUTH_TOPIC].publish(GroundTruth(target_id="t0", episode=1, model_name="human",
                                                    attribute_names=["class"], attribute_values=["human"]))
    for step in range(count):
        obs = TargetObservation(target_id="t0", scenario="intruder", episode=1, step=step, state=f"r{step}c0",
                                row=step, col=0, last_action="observe")
        obs.position.x, obs.position.y = 0.5, step + 0.5
        obs.detections = [TypeDetection(animal_id="a1", observed_type="kangaroo", distance=float(step))]
        pubs[ri.OBSERVATION_TOPIC].publish(obs)
        pubs[ri.ACTION_TOPIC].publish(PlannedAction(target_id="t0", episode=1, step=step, action="alarm",
                                                    planner="exact", planning_time=0.001 * step))
        pubs[ri.BELIEF_TOPIC].publish(Belief(target_id="t0", episode=1, step=step, model_names=["human", "animal"],
                                             probabilities=[0.5 + step / (2 * count), 0.5 - step / (2 * count)]))
        print(f"SENT {step} {time.time_ns()}", flush=True)
        time.sleep(period)
    pubs[ri.DECISION_TOPIC].publish(ClassificationDecision(target_id="t0", episode=1, value="human",
                                                           outcome=0, outcome_name="CLASSIFIED"))
    print("DONE", flush=True)
    time.sleep(1.0)
""")


def at_root(name: str) -> str:
    """An interface topic (relative) as a node in the root namespace resolves it: what bags hold."""
    return "/" + name


#: The interface topics as bags recorded in the root namespace hold them (beside /parameter_events, ...).
INTERFACE_TOPICS = frozenset(at_root(t.name) for t in ri.TOPICS)
INTERFACE_TYPES = tuple(t.type_name for t in ri.TOPICS)


def interface_counts(bag) -> dict[str, int]:
    """Messages per interface topic (what the fake loop publishes: no parameter events, diagnostics)."""
    return {topic: n for topic, n in bag.topic_counts().items() if topic in INTERFACE_TOPICS}


def ros_env() -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(random.randint(1, 200)), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               FASTDDS_BUILTIN_TRANSPORTS="UDPv4", PYTHONUNBUFFERED="1")
    env.pop("ROS_LOCALHOST_ONLY", None)
    env.pop("ROS_STATIC_PEERS", None)
    return env


def start_recorder(output: Path, env: dict[str, str], flush_interval: float = 0.5, *extra: str) -> subprocess.Popen:
    args = recorder_arguments(str(output), scenario="intruder", overrides={"gamma": 0.2}, planner="exact", seed=7,
                              run_parameters={"episodes": 1})
    return subprocess.Popen([sys.executable, "-m", "activeclass_ros.nodes.recorder_node", *args,
                             "-p", f"flush_interval:={flush_interval}", *extra],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def wait_for_file(output: Path, process: subprocess.Popen, timeout: float = 30.0) -> None:
    """Until the recorder has started writing ``output`` (as ``output.partial`` until it finishes)."""
    path = partial_path(output)
    deadline = time.monotonic() + timeout
    while not path.exists() or (path.is_file() and path.stat().st_size == 0):
        if process.poll() is not None:
            pytest.fail(f"recorder exited early:\n{process.stdout.read()}")
        assert time.monotonic() < deadline, "the recorder never created its bag"
        time.sleep(0.05)


def run_publisher(env, count: int, period: float) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", PUBLISHER, str(count), str(period)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def stop(process: subprocess.Popen, sig=signal.SIGINT, timeout: float = 20.0) -> str:
    process.send_signal(sig)
    try:
        out, _ = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        out, _ = process.communicate()
        pytest.fail(f"process did not stop on {sig!r}:\n{out}")
    return out or ""


def test_recorded_loop_reads_back_with_rosbags_and_rclpy(tmp_path):
    env, bag_path, count = ros_env(), tmp_path / "run.mcap", 40
    recorder = start_recorder(bag_path, env)
    try:
        wait_for_file(bag_path, recorder)
        publisher = run_publisher(env, count, 0.01)
        out, err = publisher.communicate(timeout=60)
        assert publisher.returncode == 0, err
        assert "DONE" in out
    finally:
        log = stop(recorder)
    assert recorder.returncode == 0, log

    bag = read_bag(bag_path)
    assert bag.complete, bag.damage
    run = bag.run
    assert (run.scenario, run.planner, run.seed, run.overrides, run.parameters) == (
        "intruder", "exact", 7, {"gamma": 0.2}, {"episodes": 1})
    assert "gamma: 0.2" in run.scenario_config
    expected = {at_root(ri.OBSERVATION_TOPIC): count, at_root(ri.ACTION_TOPIC): count, at_root(ri.BELIEF_TOPIC): count,
                at_root(ri.DECISION_TOPIC): 1, at_root(ri.GROUND_TRUTH_TOPIC): 1}
    assert interface_counts(bag) == expected

    with AnyReader([bag_path]) as reader:  # rosbags, from the bag's own schemas
        got = {c.topic: c.msgcount for c in reader.connections if c.topic in INTERFACE_TOPICS}
        assert got == expected
        latched = {c.topic for c in reader.connections if c.topic in INTERFACE_TOPICS
                   and c.ext.offered_qos_profiles[0].durability.name == "TRANSIENT_LOCAL"}
        assert latched == {at_root(ri.DECISION_TOPIC), at_root(ri.GROUND_TRUTH_TOPIC)}
        steps = [reader.deserialize(raw, c.msgtype).step
                 for c, _, raw in reader.messages() if c.topic == at_root(ri.OBSERVATION_TOPIC)]
        assert steps == list(range(count))

    types = {at_root(t.name): message_class(t.type_name) for t in ri.TOPICS}
    messages = list(bag.messages(*INTERFACE_TYPES))
    decoded = [deserialize_message(m.data, types[m.topic]) for m in messages]  # rclpy
    observations = [m for m, raw in zip(decoded, messages) if raw.topic == at_root(ri.OBSERVATION_TOPIC)]
    assert [(o.step, o.row, o.position.y, o.detections[0].distance) for o in observations] == [
        (i, i, i + 0.5, float(i)) for i in range(count)]
    beliefs = [m for m, raw in zip(decoded, messages) if raw.topic == at_root(ri.BELIEF_TOPIC)]
    assert [b.probabilities[0] for b in beliefs] == pytest.approx([0.5 + i / (2 * count) for i in range(count)])
    decision = next(m for m, raw in zip(decoded, messages) if raw.topic == at_root(ri.DECISION_TOPIC))
    assert (decision.value, decision.outcome_name) == ("human", "CLASSIFIED")
    assert all(m.publish_time <= m.log_time + 10**9 for m in messages)
    assert not partial_path(bag_path).exists()  # renamed into place when the recorder finished

    # what rosbag2 writes: the rosbag2 record, type hashes as rosidl generates them, log-time order
    assert bag.metadata[ROSBAG2_RECORD]["ROS_DISTRO"] == "kilted"
    assert {c.topic: c.metadata["topic_type_hash"] for c in bag.channels.values()} == {
        t.name if t.name.startswith("/") else at_root(t.name): rosidl_type_hash(t.type_name) for t in ri.RECORDED_TOPICS}
    assert file_order_log_times(bag_path) == sorted(file_order_log_times(bag_path))


@pytest.mark.slow
def test_demo_record_reads_back_with_rosbags_and_rclpy_and_replays(tmp_path):
    """`activeclass demo --record`: every topic and message, in both readers, and a faithful replay."""
    bag_path, episodes = tmp_path / "demo.mcap", 3
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROS_")}
    demo = subprocess.run([sys.executable, "-m", "activeclass_ros.cli", "demo", "--scenario", "medical",
                           "--planner", "exact", "--episodes", str(episodes), "--deadline", "0",
                           "--domain-id", str(random.randint(1, 101)), "--record", str(bag_path)],
                          env=env, capture_output=True, text=True, timeout=240)
    assert demo.returncode == 0, demo.stdout + demo.stderr
    bag = read_bag(bag_path)
    assert bag.complete and bag.run.scenario == "medical" and bag.run.parameters["episodes"] == episodes
    counts = interface_counts(bag)
    assert counts[at_root(ri.DECISION_TOPIC)] == counts[at_root(ri.GROUND_TRUTH_TOPIC)] == episodes
    assert counts[at_root(ri.BELIEF_TOPIC)] == counts[at_root(ri.OBSERVATION_TOPIC)] > 0
    assert counts[at_root(ri.ACTION_TOPIC)] == counts[at_root(ri.OBSERVATION_TOPIC)] - episodes  # no action after a decision

    types = {at_root(t.name): message_class(t.type_name) for t in ri.TOPICS}
    with AnyReader([bag_path]) as reader:
        connections = [c for c in reader.connections if c.topic in INTERFACE_TOPICS]
        assert {c.topic: c.msgcount for c in connections} == counts
        by_rosbags = [(c.topic, reader.deserialize(raw, c.msgtype)) for c, _, raw in reader.messages(connections)]
    by_rclpy = [(m.topic, deserialize_message(m.data, types[m.topic])) for m in bag.messages(*INTERFACE_TYPES)]
    assert len(by_rosbags) == len(by_rclpy) == sum(counts.values())
    key = {at_root(ri.OBSERVATION_TOPIC): lambda m: (m.target_id, m.episode, m.step, m.state, m.last_action),
           at_root(ri.ACTION_TOPIC): lambda m: (m.target_id, m.episode, m.step, m.action),
           at_root(ri.BELIEF_TOPIC): lambda m: (m.target_id, m.episode, m.step, tuple(m.probabilities)),
           at_root(ri.DECISION_TOPIC): lambda m: (m.target_id, m.episode, m.value, m.outcome_name),
           at_root(ri.GROUND_TRUTH_TOPIC): lambda m: (m.target_id, m.episode, m.model_name)}
    assert sorted((t, key[t](m)) for t, m in by_rosbags) == sorted((t, key[t](m)) for t, m in by_rclpy)
    report = replay_bag(bag)
    assert report.identical, report.differences()


def test_sigkill_loses_at_most_about_a_second(tmp_path):
    env, bag_path = ros_env(), tmp_path / "killed.mcap"
    recorder = start_recorder(bag_path, env, flush_interval=0.5)
    publisher = None
    try:
        wait_for_file(bag_path, recorder)
        publisher = run_publisher(env, 100000, 0.02)
        sent: dict[int, int] = {}
        deadline = time.monotonic() + 60
        while len(sent) < 150:  # about 3 s of a 50 Hz loop
            line = publisher.stdout.readline()
            assert line, f"publisher stopped: {publisher.stderr.read()}"
            if line.startswith("SENT"):
                _, step, stamp = line.split()
                sent[int(step)] = int(stamp)
            assert time.monotonic() < deadline
        killed_at = time.time_ns()
        recorder.send_signal(signal.SIGKILL)
        recorder.wait(timeout=10)
    finally:
        if publisher is not None:
            publisher.kill()
            publisher.wait()
        if recorder.poll() is None:
            recorder.kill()
            recorder.wait()

    assert not bag_path.exists()  # never renamed into place: the recording did not finish
    bag = read_bag(partial_path(bag_path))  # readable as it is
    assert not bag.complete
    steps = sorted(_observation_steps(bag))
    assert steps, bag.damage
    assert steps == list(range(len(steps))), "the kept messages are a gap-free prefix"
    lost = [step for step, stamp in sent.items() if step not in set(steps) and stamp < killed_at - 1.2e9]
    assert lost == [], f"messages older than ~1 s before the kill were lost: {lost[:5]}..."

    recovery = recover_bag(bag, tmp_path / "recovered.mcap")
    with AnyReader([recovery.output]) as reader:  # complete again for every other tool
        assert sum(c.msgcount for c in reader.connections) == recovery.messages == sum(1 for _ in bag.messages())


def _observation_steps(bag):
    return [bag.decode(m).step for m in bag.messages(OBSERVATION_TYPE)]


def rosidl_type_hash(type_name: str) -> str:
    """The RIHS01 hash in the type description rosidl generated for the installed package."""
    package, _, name = type_name.split("/")
    description = json.loads((SHARE / package / "msg" / f"{name}.json").read_text())
    return next(h["hash_string"] for h in description["type_hashes"] if h["type_name"] == type_name)


def file_order_log_times(path: Path) -> list[int]:
    """The log times of a finished MCAP file's messages in the order they lie in the file (mcap)."""
    with open(path, "rb") as stream:
        return [m.log_time for _, _, m in make_reader(stream).iter_messages(log_time_order=False)]


@pytest.mark.slow
def test_rosbag2_directory_split_reads_with_rosbags_and_matching_hashes(tmp_path):
    env, bag_dir, count = ros_env(), tmp_path / "run", 120
    recorder = start_recorder(bag_dir, env, 0.5, "-p", "max_file_size:=8000")
    try:
        wait_for_file(bag_dir, recorder)
        publisher = run_publisher(env, count, 0.005)
        publisher.communicate(timeout=60)
    finally:
        log = stop(recorder)
    assert recorder.returncode == 0, log
    files = sorted(p.name for p in bag_dir.iterdir())
    assert "metadata.yaml" in files and len([f for f in files if f.endswith(".mcap")]) >= 2, files  # split
    expected = {at_root(ri.OBSERVATION_TOPIC): count, at_root(ri.ACTION_TOPIC): count, at_root(ri.BELIEF_TOPIC): count,
                at_root(ri.DECISION_TOPIC): 1, at_root(ri.GROUND_TRUTH_TOPIC): 1}
    with AnyReader([bag_dir]) as reader:  # rosbags reads the directory through metadata.yaml
        assert {c.topic: c.msgcount for c in reader.connections if c.topic in INTERFACE_TOPICS} == expected
        assert {c.topic: c.digest for c in reader.connections if c.topic in INTERFACE_TOPICS} == {
            at_root(t.name): rosidl_type_hash(t.type_name) for t in ri.TOPICS}
        steps = [reader.deserialize(raw, c.msgtype).step for c, _, raw in reader.messages()
                 if c.topic == at_root(ri.OBSERVATION_TOPIC)]
    assert steps == list(range(count))
    bag = read_bag(bag_dir)  # and every command here takes it
    assert bag.complete and len(bag.files) >= 2 and interface_counts(bag) == expected
    assert [bag.decode(m).step for m in bag.messages(OBSERVATION_TYPE)] == list(range(count))
    for file in bag.files:
        assert file_order_log_times(file.path) == sorted(file_order_log_times(file.path))


def test_recorder_refuses_an_existing_output(tmp_path):
    existing = tmp_path / "old.mcap"
    existing.write_bytes(b"yesterday's recording")
    result = subprocess.run([sys.executable, "-m", "activeclass_ros.nodes.recorder_node",
                             *recorder_arguments(str(existing), scenario="intruder")],
                            env=ros_env(), capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert "exists; give --force" in result.stderr + result.stdout
    assert existing.read_bytes() == b"yesterday's recording"
    assert not partial_path(existing).exists()


def record_and_play(tmp_path: Path, count: int, period: float, rate: str):
    """Record the fake loop (``count`` steps, ``period`` s apart), then, on a fresh graph, record what
    the player sends of that bag at ``rate``; ``(source bag, copy bag, the player's result)``."""
    env, bag_path = ros_env(), tmp_path / "source.mcap"
    recorder = start_recorder(bag_path, env)
    try:
        wait_for_file(bag_path, recorder)
        run_publisher(env, count, period).communicate(timeout=60)
    finally:
        stop(recorder)
    env = ros_env()
    copy_path = tmp_path / "copy.mcap"
    recorder = start_recorder(copy_path, env)
    try:
        wait_for_file(copy_path, recorder)
        player = subprocess.run([sys.executable, "-m", "activeclass_ros.nodes.bag_player_node", str(bag_path),
                                 "--rate", rate, "--wait-for-subscribers", "30", "--delay", "1.0"], env=env,
                                capture_output=True, text=True, timeout=120)
        source = read_bag(bag_path)
        wait_until_recorded(copy_path, interface_counts(source), recorder)
    finally:
        stop(recorder, signal.SIGTERM)  # SIGTERM finishes the bag like SIGINT
    return source, read_bag(copy_path), player


def wait_until_recorded(output: Path, counts: dict[str, int], recorder: subprocess.Popen,
                        timeout: float = 30.0) -> None:
    """Until the recorder's partial file holds ``counts`` interface messages (it flushes every
    ``flush_interval``), or ``timeout``: the caller's assertions then say what is missing."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and recorder.poll() is None:
        try:
            if interface_counts(read_bag(partial_path(output))) == counts:
                return
        except BagError:  # the first chunk is not written yet
            pass
        time.sleep(0.1)


@pytest.mark.slow
def test_bag_player_republishes_at_rate(tmp_path):
    source, copy, player = record_and_play(tmp_path, 20, 0.05, "2")  # about 1 s of messages
    assert player.returncode == 0, player.stderr
    assert copy.complete, copy.damage
    assert interface_counts(copy) == interface_counts(source)
    assert [m.data for m in copy.messages(OBSERVATION_TYPE)] == [m.data for m in source.messages(OBSERVATION_TYPE)]
    span = lambda bag: (lambda t: (max(t) - min(t)) / 1e9)(  # noqa: E731
        [m.log_time for m in bag.messages(OBSERVATION_TYPE)])
    assert span(copy) == pytest.approx(span(source) / 2, abs=0.25)


@pytest.mark.slow
def test_bag_player_delivers_every_message_as_fast_as_possible(tmp_path):
    """--rate inf: every message reaches a reliable subscriber (it used to get about a third)."""
    count = 400
    source, copy, player = record_and_play(tmp_path, count, 0.001, "inf")
    assert sum(interface_counts(source).values()) == 3 * count + 2
    assert player.returncode == 0, player.stderr
    assert f"republished {3 * count + 2} messages" in player.stderr and "all acknowledged" in player.stderr
    assert interface_counts(copy) == interface_counts(source)
    assert [m.data for m in copy.messages(OBSERVATION_TYPE)] == [m.data for m in source.messages(OBSERVATION_TYPE)]


def test_bag_player_refuses_a_bag_without_activeclass_topics(tmp_path):
    from activeclass_ros.bag import BagWriter
    path = tmp_path / "other.mcap"
    with BagWriter(path) as writer:
        writer.add_topic("/chatter", "activeclass_msgs/msg/TypeDetection")
    result = subprocess.run([sys.executable, "-m", "activeclass_ros.nodes.bag_player_node", str(path)],
                            env=ros_env(), capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert "no activeclass topic to play (it has /chatter)" in result.stderr + result.stdout


def test_bag_player_refuses_missing_topic(tmp_path):
    from activeclass_ros.bag import BagWriter
    path = tmp_path / "empty.mcap"
    with BagWriter(path) as writer:
        writer.add_topic(at_root(ri.OBSERVATION_TOPIC), "activeclass_msgs/msg/TargetObservation")
    result = subprocess.run([sys.executable, "-m", "activeclass_ros.nodes.bag_player_node", str(path),
                             "--topics", at_root(ri.BELIEF_TOPIC)], env=ros_env(), capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 2
    assert "has no activeclass topic /activeclass/belief (it has /activeclass/observation)" in result.stderr
    assert "Traceback" not in result.stderr


def test_recorder_reports_bad_scenario(tmp_path):
    result = subprocess.run([sys.executable, "-m", "activeclass_ros.nodes.recorder_node",
                             *recorder_arguments(str(tmp_path / "x.mcap"), scenario="intruder",
                                                 overrides={"no_such_key": 1})],
                            env=ros_env(), capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert "no_such_key" in result.stderr + result.stdout
    assert "Traceback" not in result.stderr


def play_to_check(bag_path: Path, *player_args: str, stop_subscriber: bool = False,
                  check_args: tuple[str, ...] = ()) -> tuple[subprocess.CompletedProcess, dict | None]:
    """Play ``bag_path`` (``bag_player`` ``player_args``) to a delivery check, both real processes on
    a fresh graph; ``(the player's result, the check's JSON)``.  ``stop_subscriber``: the check is
    stopped (SIGSTOP) once the player has matched it, so it acknowledges nothing; no JSON then."""
    env = ros_env()
    check = subprocess.Popen([sys.executable, "-m", "activeclass_ros.nodes.delivery_check", str(bag_path),
                              "--idle", "3", *check_args], env=env, stdout=subprocess.PIPE, text=True)
    try:
        assert check.stdout.readline().strip() == "READY"
        player = subprocess.Popen([sys.executable, "-m", "activeclass_ros.nodes.bag_player_node", str(bag_path),
                                   "--wait-for-subscribers", "30", "--delay", "1.0", *player_args], env=env,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        said = []
        if stop_subscriber:  # once the player has matched it, still inside the --delay: nothing sent yet
            while "subscriber(s); playing in" not in (said[-1] if said else ""):
                said.append(player.stderr.readline())
                assert said[-1], "the player ended before it matched the check"
            check.send_signal(signal.SIGSTOP)
        out, err = player.communicate(timeout=120)
        err = "".join(said) + err
        result = subprocess.CompletedProcess(player.args, player.returncode, out, err)
        if stop_subscriber:
            return result, None
        return result, json.loads(check.communicate(timeout=60)[0].strip().splitlines()[-1])
    finally:
        if check.poll() is None:
            check.kill()
            check.wait()


def timed_bag(path: Path, messages: int, seconds: float, extra_topics: bool = False) -> Path:
    """The fake loop's messages (steps 0, 1, ...: observation, action, belief) spread over ``seconds``
    of log time; with ``extra_topics`` also a map and a scene MarkerArray and a DiagnosticArray."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rclpy.serialization import serialize_message
    from visualization_msgs.msg import Marker, MarkerArray
    from activeclass_msgs.msg import Belief, PlannedAction, TargetObservation
    from activeclass_ros.bag import BagWriter

    start, gap = 10**18, int(seconds * 1e9 / max(messages - 1, 1))
    with BagWriter(path) as writer:
        ids = {t.name: writer.add_topic(at_root(t.name), t.type_name) for t in ri.TOPICS[:3]}
        extras = {}
        if extra_topics:
            extras = {t.name: writer.add_topic(t.name if t.name.startswith("/") else at_root(t.name), t.type_name)
                      for t in (ri.MAP_MARKERS, ri.SCENE_MARKERS, ri.DIAGNOSTICS)}
        for k in range(messages):
            step = k // 3
            message = (TargetObservation(target_id="t0", episode=1, step=step, state=f"r{step}c0"),
                       PlannedAction(target_id="t0", episode=1, step=step, action="observe"),
                       Belief(target_id="t0", episode=1, step=step, probabilities=[0.5, 0.5]))[k % 3]
            writer.write(ids[ri.TOPICS[k % 3].name], serialize_message(message), start + k * gap)
        for j, (name, message) in enumerate(((ri.MAP_MARKERS.name, MarkerArray(markers=[Marker(ns="map", id=1)])),
                                             (ri.SCENE_MARKERS.name, MarkerArray(markers=[Marker(ns="scene", id=2)])),
                                             (ri.DIAGNOSTICS.name, DiagnosticArray(status=[DiagnosticStatus(
                                                 name="classifier", message="ok")])))):
            if name in extras:
                writer.write(extras[name], serialize_message(message), start + messages * gap + j)
    return path


def test_bag_player_paces_by_the_bags_timestamps(tmp_path):
    """4 s of log time at rate 4: the first to the last arrival about 1 s apart, every message there."""
    result, got = play_to_check(timed_bag(tmp_path / "timed.mcap", 300, 4.0), "--rate", "4")
    assert result.returncode == 0, result.stderr
    assert "republished 300 messages in 1.0" in result.stderr and "all acknowledged" in result.stderr
    assert (got["received"], got["lost"], got["unexpected"], got["in_order"]) == (300, 0, 0, True), got
    assert got["arrival_seconds"] == pytest.approx(1.0, abs=0.15)


def test_bag_player_at_rate_inf_delivers_every_message_in_order(tmp_path):
    result, got = play_to_check(timed_bag(tmp_path / "many.mcap", 6000, 60.0), "--rate", "inf")
    assert result.returncode == 0, result.stderr
    assert "republished 6000 messages" in result.stderr and "all acknowledged" in result.stderr
    assert (got["received"], got["lost"], got["unexpected"], got["in_order"]) == (6000, 0, 0, True), got
    assert got["arrival_seconds"] < 6.0  # not the 60 s of the bag (nor 23 s at the old 258 msg/s)


def test_bag_player_republishes_markers_and_diagnostics_when_asked(tmp_path):
    path = timed_bag(tmp_path / "extras.mcap", 30, 0.3, extra_topics=True)
    result, got = play_to_check(path, "--rate", "inf", "--markers", "--diagnostics",
                                check_args=("--markers", "--diagnostics"))
    assert result.returncode == 0, result.stderr
    assert "republished 33 messages" in result.stderr
    extra = {at_root(ri.MAP_MARKERS.name), at_root(ri.SCENE_MARKERS.name), ri.DIAGNOSTICS.name}
    assert {t: (r["received"], r["lost"]) for t, r in got["topics"].items() if t in extra} == {t: (1, 0) for t in extra}
    result, got = play_to_check(path, "--rate", "inf")  # not without the options
    assert "republished 30 messages" in result.stderr and set(got["topics"]) == INTERFACE_TOPICS - {
        at_root(ri.DECISION_TOPIC), at_root(ri.GROUND_TRUTH_TOPIC)}


def test_bag_player_counts_what_a_stopped_subscriber_never_acknowledged(tmp_path):
    """The subscriber is stopped after it matched: nothing of the 60 messages is acknowledged, so the
    player says all 60 are unconfirmed (per topic: 20 each), refuses none, and exits 1."""
    result, _ = play_to_check(timed_bag(tmp_path / "small.mcap", 60, 0.5), "--rate", "inf", "--ack-timeout", "1",
                              stop_subscriber=True)
    assert result.returncode == 1, result.stderr
    assert "republished 60 messages" in result.stderr and "60 not known to be delivered" in result.stderr
    for topic in (ri.OBSERVATION_TOPIC, ri.ACTION_TOPIC, ri.BELIEF_TOPIC):
        assert f"{at_root(topic)}: 0 refused (never sent), 20 unconfirmed" in result.stderr


def test_a_stalled_recorder_states_every_message_it_lost(tmp_path, domain):
    """SIGSTOP of the recorder while 20000 beliefs go out on the keep-last-1000 topic: what the
    publisher overwrote is lost, and said: logged, counted per topic in the bag's gaps record --
    the bag's beliefs plus the counted loss are exactly what was published -- and `bag info`
    (with --verify too) never calls the recording complete."""
    from activeclass_ros.bag.metadata import GAPS_RECORD
    from activeclass_ros.nodes.episode_driver import IsolatedNode

    output, log = tmp_path / "stalled.mcap", tmp_path / "recorder.log"
    with open(log, "w") as log_file:
        recorder = subprocess.Popen([sys.executable, "-m", "activeclass_ros.nodes.recorder_node",
                                     *recorder_arguments(str(output), scenario="intruder")],
                                    stdout=log_file, stderr=subprocess.STDOUT)
    wait_for_file(output, recorder)
    published = 0
    with IsolatedNode("stall_probe", domain) as probe:
        publisher = probe.node.create_publisher(Belief, ri.BELIEF_TOPIC, ri.BELIEF_QOS)
        assert probe.spin_until(lambda: publisher.get_subscription_count() > 0, 30.0)
        probe.settle()

        def publish(count: int) -> None:
            nonlocal published
            for _ in range(count):
                publisher.publish(Belief(target_id="t0", episode=1, step=published))
                published += 1

        publish(100)
        recorder.send_signal(signal.SIGSTOP)
        try:
            publish(20000)
        finally:
            recorder.send_signal(signal.SIGCONT)
        publish(100)
        assert publisher.wait_for_all_acked(Duration(seconds=30))
    recorder.send_signal(signal.SIGINT)
    recorder.wait(timeout=30)
    out = log.read_text()
    assert recorder.returncode == 0 and output.exists(), out
    bag = read_bag(output)
    recorded = bag.topic_counts()[at_root(ri.BELIEF_TOPIC)]
    record = bag.metadata[GAPS_RECORD]
    assert recorded < published and int(record["lost"]) == published - recorded, (recorded, record)
    assert at_root(ri.BELIEF_TOPIC) in record and "lost before the recorder took them" in out, out
    for verify in ([], ["--verify"]):
        info = subprocess.run([sys.executable, "-m", "activeclass_ros.cli", "bag", "info", str(output), *verify],
                              capture_output=True, text=True, timeout=60)
        assert "the recording has gaps" in info.stdout and f"{published - recorded} message(s) never recorded" in (
            info.stdout), info.stdout


def test_a_full_disk_ends_the_recording_in_one_line(tmp_path, domain):
    """The bag's ``.partial`` on a device that is always full (``/dev/full``: every write fails
    with ENOSPC, as on a full disk): the recorder exits non-zero with one error line naming the
    cause, the partial file and the command that recovers it; no traceback."""
    output = tmp_path / "full.mcap"
    partial_path(output).symlink_to("/dev/full")
    recorder = start_recorder(output, dict(os.environ), 0.1, "-p", "force:=true")
    publisher = run_publisher(dict(os.environ), 200, 0.01)
    try:
        out, _ = recorder.communicate(timeout=60)
    finally:
        for process in (recorder, publisher):
            if process.poll() is None:
                process.kill()
                process.wait()
    assert recorder.returncode not in (0, None), out
    assert "No space left on device" in out and "Traceback" not in out, out
    errors = [line for line in out.splitlines() if "[ERROR]" in line or "[FATAL]" in line]
    assert any(str(partial_path(output)) in line for line in errors), out
    if recorder.returncode == 3:  # it failed while recording (not already when the file was opened)
        assert any(f"activeclass bag recover {partial_path(output)}" in line for line in errors), out


def test_a_write_failing_mid_recording_ends_it_in_one_line_and_the_partial_recovers(tmp_path, domain):
    """The recorder's files limited to 256 KiB (RLIMIT_FSIZE: a write past it fails, EFBIG, the
    way a full disk fails with ENOSPC): mid-recording the recorder says in one error line what
    failed, which partial holds what was written and the command that recovers it, exits 3, and
    that command recovers the messages."""
    import resource

    def limit_files() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (256 * 1024, 256 * 1024))

    output, log = tmp_path / "limited.mcap", tmp_path / "recorder.log"
    with open(log, "w") as log_file:
        recorder = subprocess.Popen([sys.executable, "-m", "activeclass_ros.nodes.recorder_node",
                                     *recorder_arguments(str(output), scenario="intruder"),
                                     "-p", "flush_interval:=0.1"], stdout=log_file, stderr=subprocess.STDOUT,
                                    preexec_fn=limit_files)
    wait_for_file(output, recorder)
    publisher = run_publisher(dict(os.environ), 5000, 0.001)
    try:
        recorder.wait(timeout=120)
    finally:
        for process in (recorder, publisher):
            if process.poll() is None:
                process.kill()
                process.wait()
    out = log.read_text()
    partial = partial_path(output)
    assert recorder.returncode == 3, out
    [error] = [line for line in out.splitlines() if "recording failed" in line]
    assert "File too large" in error and f"activeclass bag recover {partial}" in error, out
    assert "Traceback" not in out and not output.exists()
    recovered = subprocess.run([sys.executable, "-m", "activeclass_ros.cli", "bag", "recover", str(partial),
                                "-o", str(tmp_path / "recovered.mcap")], capture_output=True, text=True, timeout=60)
    assert recovered.returncode in (0, 1), recovered.stderr  # 1: the unflushed tail is lost, and said
    assert read_bag(tmp_path / "recovered.mcap").topic_counts()[at_root(ri.OBSERVATION_TOPIC)] > 100
