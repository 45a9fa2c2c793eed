"""Signed messages across real processes: forged, tampered, replayed and keyless senders are not obeyed.

The simulator and classifier run as node processes with ``-p keystore:=DIR``; the test process
plays the forger (no keys, another identity's key, a key not in the keystore) and replays or
tampers with genuine messages it signs with the keystore's simulator key.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message

from activeclass_msgs.msg import ClassificationDecision, PlannedAction, TargetObservation
from diagnostic_msgs.msg import DiagnosticArray

from activeclass_ros.bag.reader import read_bag
from activeclass_ros.bag.writer import BagWriter
from activeclass_ros.domains.scenarios import config_dir, load_problem
from activeclass_ros.nodes import messages
from activeclass_ros.nodes import ros_interface as ri
from activeclass_ros.nodes.episode_driver import EpisodeDriver
from activeclass_ros.nodes.processes import NodeProcess
from activeclass_ros.nodes.trust import type_name
from activeclass_ros.online.senders import ALLOWED_SENDERS
from activeclass_ros.online.simulation import SimulatedTarget
from activeclass_ros.trust.keystore import add_identity, init_keystore, load_private_key, load_public_keys
from activeclass_ros.trust.tags import seal
from activeclass_ros.trust.verifier import Reason, Verifier

from bag_helpers import BAGS
from ros_helpers import Probe

pytestmark = pytest.mark.ros


@pytest.fixture
def keystore(tmp_path) -> str:
    init_keystore(tmp_path / "keys")
    return str(tmp_path / "keys")


def signed(msg, keystore: str, identity: str, sender: str | None = None, counter: int | None = None) -> bytes:
    """``msg`` serialized and sealed with ``identity``'s key, claiming to be ``sender``."""
    msg.signature.sender = identity if sender is None else sender
    msg.signature.counter = time.time_ns() if counter is None else counter
    data = seal(load_private_key(keystore, identity), type_name(msg), serialize_message(msg))
    msg.signature.tag = list(data[-64:])
    return data


def watch_diagnostics(node: Node) -> dict[str, dict[str, str]]:
    """Status name -> the values of its latest ``/diagnostics`` message (kept up to date)."""
    latest: dict[str, dict[str, str]] = {}

    def keep(msg: DiagnosticArray) -> None:
        for status in msg.status:
            latest[status.name] = {kv.key: kv.value for kv in status.values}

    node.create_subscription(DiagnosticArray, ri.DIAGNOSTICS.name, keep, ri.DIAGNOSTICS.qos)
    return latest


def count(values: dict[str, str], reason: Reason) -> int:
    return int(values.get(f"rejected: {reason.value}", 0))


def test_signed_classifier_answers_only_authentic_fresh_reports(domain, start, keystore, tmp_path):
    problem = load_problem("intruder")
    classifier = start("classifier", scenario="intruder", planner="exact", keystore=keystore)
    world = SimulatedTarget(problem, "t0", problem.horizon)
    stamp = rclpy.clock.Clock().now().to_msg()
    add_identity(tmp_path / "elsewhere", "stranger")
    with Probe(domain) as probe:
        diagnostics = watch_diagnostics(probe.node)
        assert probe.spin_until(lambda: probe.observation_pub.get_subscription_count() > 0
                                and probe.belief_sub.get_publisher_count() > 0
                                and probe.action_sub.get_publisher_count() > 0, 60.0)
        classifier.check_alive()
        first = messages.observation_msg(world.reset(0, seed=1, true_model=0), stamp)
        genuine = signed(first, keystore, "simulator")
        probe.observation_pub.publish(genuine)
        assert probe.spin_until(lambda: probe.beliefs and probe.actions, 20.0), "no answer to a genuine report"
        assert probe.actions[0].signature.sender == "classifier" and probe.beliefs[0].target_id == "t0"

        copied = messages.observation_msg(world.reset(0, seed=1, true_model=0), stamp)
        copied.target_id = "t1"  # a genuine report's signature under a new target id
        copied.signature = first.signature
        unsigned = messages.observation_msg(world.reset(0, seed=2, true_model=0), stamp)
        unsigned.target_id = "t2"
        tampered = bytearray(genuine)
        at = bytes(genuine).index(b"t0\x00")
        tampered[at + 1] = ord("3")  # t0 -> t3
        other_key = messages.observation_msg(world.reset(0, seed=3, true_model=0), stamp)
        other_key.target_id = "t4"
        not_allowed, stale = (messages.observation_msg(world.reset(0, seed=4, true_model=0), stamp) for _ in range(2))
        not_allowed.target_id, stale.target_id = "t5", "t6"
        stranger = messages.observation_msg(world.reset(0, seed=5, true_model=0), stamp)
        stranger.target_id = "t7"
        forged = {
            Reason.REPLAYED: [genuine],
            Reason.BAD_TAG: [serialize_message(copied), bytes(tampered),
                             signed(other_key, keystore, "classifier", sender="simulator")],
            Reason.UNSIGNED: [serialize_message(unsigned)],
            Reason.NOT_ALLOWED: [signed(not_allowed, keystore, "classifier")],
            Reason.OUTSIDE_WINDOW: [signed(stale, keystore, "simulator", counter=time.time_ns() - 120 * 10**9)],
            Reason.UNKNOWN_SENDER: [signed(stranger, str(tmp_path / "elsewhere"), "stranger")],
        }
        answered = len(probe.beliefs)
        for data in (d for batch in forged.values() for d in batch):
            probe.observation_pub.publish(data)
        # a genuine report after them: once it is answered, the forged ones (earlier, same writer) were handled
        last = messages.observation_msg(world.reset(0, seed=6, true_model=0), stamp)
        last.target_id = "t9"
        probe.observation_pub.publish(signed(last, keystore, "simulator"))
        assert probe.spin_until(lambda: len(probe.beliefs) > answered, 20.0)
        expected = sum(len(batch) for batch in forged.values())
        assert probe.spin_until(lambda: int(diagnostics.get("classifier: planning", {}).get(
            "messages rejected", 0)) >= expected, 20.0), diagnostics
        classifier.check_alive()
    assert [b.target_id for b in probe.beliefs[answered:]] == ["t9"]  # nothing answered the forged ones
    values = diagnostics["classifier: planning"]
    assert {reason: count(values, reason) for reason in forged} == {r: len(b) for r, b in forged.items()}, values
    assert values["messages rejected"] == str(expected) and values["messages authenticated"] == "2"
    log = classifier.log_path.read_text()
    assert log.count("rejected a message on activeclass/observation") == 6  # one line per reason and sender


def test_a_node_without_keys_is_not_obeyed_and_the_signed_loop_decides_as_before(domain, start, keystore):
    """The same seeded episodes (exact planner, one target) unsigned, then signed while a keyless
    node answers every report with a forged "animal" decision and an action: the same decisions."""
    def run(keys: dict, forge: bool) -> tuple[list, dict, NodeProcess]:
        nodes = [start("simulator", scenario="intruder", n_targets=1, seed=5, **keys),
                 start("classifier", scenario="intruder", planner="exact", **keys)]
        with EpisodeDriver(domain, check_alive=lambda: [n.check_alive() for n in nodes],
                           keystore=keys.get("keystore", "")) as driver:
            forger = Node("forger", context=driver.context)  # no keys
            driver.executor.add_node(forger)
            diagnostics = watch_diagnostics(forger)
            decision_pub = forger.create_publisher(ClassificationDecision, ri.DECISION_TOPIC, ri.DECISION_QOS)
            action_pub = forger.create_publisher(PlannedAction, ri.ACTION_TOPIC, ri.ACTION_QOS)
            forged = []

            def answer(msg: TargetObservation) -> None:
                action_pub.publish(PlannedAction(target_id=msg.target_id, run_id=msg.run_id, episode=msg.episode,
                                                 step=msg.step, action="alarm"))
                decision_pub.publish(ClassificationDecision(
                    target_id=msg.target_id, run_id=msg.run_id, episode=msg.episode, attribute="type",
                    value="animal", confidence=1.0, outcome=ClassificationDecision.CLASSIFIED,
                    outcome_name="CLASSIFIED"))
                forged.append(msg.step)

            if forge:
                forger.create_subscription(TargetObservation, ri.OBSERVATION_TOPIC, answer, ri.OBSERVATION_QOS)
            driver.wait_until_ready(60.0)
            log = driver.run_episodes(6, ("t0",), timeout=30.0)
            if forge:  # every forged message counted by the simulator
                assert driver.spin_until(lambda: int(diagnostics.get("simulator: episodes", {}).get(
                    f"rejected: {Reason.UNSIGNED.value}", 0)) >= 2 * len(forged), 20.0), diagnostics
            decisions = sorted((key, r.outcome.name, r.value, r.steps) for key, r in log.results.items())
            values = diagnostics.get("simulator: episodes", {})
            forger.destroy_node()
        for node in nodes:
            node.stop()
        return decisions, {**values, "forged": len(forged)}, nodes[0]

    plain, _, _ = run({}, forge=False)
    decisions, values, simulator = run({"keystore": keystore}, forge=True)
    assert len(plain) == 6 and decisions == plain  # every episode decided, by the genuine classifier
    assert values["forged"] >= 6 and values["actions ignored"] == "0", values
    assert count(values, Reason.UNSIGNED) >= 2 * values["forged"], values
    log = simulator.log_path.read_text()
    assert log.count("rejected a message on activeclass/decision from a sender without keys") == 1
    assert log.count("rejected a message on activeclass/action from a sender without keys") == 1


def test_a_keystoreless_simulator_is_rejected_by_a_signed_classifier_and_told_once(domain, start, keystore):
    simulator = start("simulator", scenario="intruder", auto_episodes=1, resend_timeout=0.3)
    classifier = start("classifier", scenario="intruder", planner="exact", keystore=keystore)
    with Probe(domain) as probe:
        diagnostics = watch_diagnostics(probe.node)
        assert probe.spin_until(lambda: count(diagnostics.get("classifier: planning", {}), Reason.UNSIGNED) >= 3,
                                90.0), diagnostics
        simulator.check_alive()
        classifier.check_alive()
    assert probe.actions == []  # none of its reports answered
    assert classifier.log_path.read_text().count(
        "rejected a message on activeclass/observation from a sender without keys: unsigned") == 1
    assert simulator.log_path.read_text().count("messages are not authenticated") == 1


def test_a_group_or_world_readable_key_is_refused(domain, keystore, tmp_path):
    os.chmod(Path(keystore) / "classifier.key", 0o644)
    node = NodeProcess("classifier_node", config_dir() / "params" / "classifier.yaml", {"keystore": keystore},
                       dict(os.environ), tmp_path)
    assert node.process.wait(timeout=120) == 2
    assert "classifier.key is readable by group or others (mode 0644): refused" in node.tail()


def test_bag_info_verifies_a_signed_recording_and_finds_tampering_and_the_player_resigns(domain, keystore,
                                                                                          tmp_path):
    bag_path = tmp_path / "signed.mcap"
    demo = subprocess.run([sys.executable, "-m", "activeclass_ros.cli", "demo", "--episodes", "2", "--planner",
                           "exact", "--keystore", keystore, "--record", str(bag_path)],
                          capture_output=True, text=True, timeout=300)
    assert demo.returncode == 0, demo.stderr[-2000:]

    def info(path: Path) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "activeclass_ros.cli", "bag", "info", str(path), "--verify",
                               "--keystore", keystore], capture_output=True, text=True, timeout=120)

    checked = info(bag_path)
    assert checked.returncode == 0 and "every message authentic" in checked.stdout, checked.stdout
    assert "/activeclass/decision: 2 verified" in checked.stdout

    source, tampered = read_bag(bag_path), tmp_path / "tampered.mcap"
    with BagWriter(tampered, metadata=source.metadata) as writer:
        ids = {c.id: writer.add_topic(c.topic, c.type_name, definition=c.definition, channel_metadata=c.metadata)
               for c in source.channels.values()}
        changed = 0
        for m in source.messages():
            data = m.data
            if m.channel.type_name == ri.DECISION_TYPE and not changed:
                data = data[:8] + bytes([data[8] ^ 1]) + data[9:]  # the header stamp: still a decision
                changed = 1
            writer.write(ids[m.channel.id], data, m.log_time, m.publish_time)
    broken = info(tampered)
    assert broken.returncode == 1 and "1 message(s) NOT authentic" in broken.stdout, broken.stdout
    assert "/activeclass/decision: 1 verified, 1 bad tag" in broken.stdout

    old = info(BAGS / "medical.mcap")  # recorded before signing: read as ever, every message unsigned
    assert old.returncode == 1 and "0 verified" in old.stdout and "unsigned" in old.stdout, old.stdout

    # the player republishes the authentic decision re-signed as bag_player, and not the tampered one
    verifier = Verifier(load_public_keys(keystore), ALLOWED_SENDERS)
    heard: list[tuple[str, Reason | None]] = []
    with Probe(domain) as probe:
        def check(data: bytes) -> None:
            msg = deserialize_message(data, ClassificationDecision)
            heard.append((msg.signature.sender, verifier.check(ri.DECISION_TYPE, data, msg.signature.sender,
                                                               msg.signature.counter)))

        probe.node.create_subscription(ClassificationDecision, ri.DECISION_TOPIC, check, ri.DECISION_QOS, raw=True)
        player = subprocess.Popen([sys.executable, "-m", "activeclass_ros.nodes.bag_player_node", str(tampered),
                                   "--topics", "/activeclass/decision", "--rate", "inf", "--wait-for-subscribers",
                                   "60", "--keystore", keystore], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                  text=True)
        assert probe.spin_until(lambda: player.poll() is not None and heard, 120.0)
    output = player.communicate()[0]
    assert player.returncode == 0, output
    assert heard == [("bag_player", None)], (heard, output)
    assert "1 recorded message(s) were not authentic" in output and "bad tag" in output


@pytest.mark.parametrize("name", ["intruder", "medical", "wildlife"])
def test_a_recording_from_before_signing_reads_as_unsigned_messages_of_this_version(name):
    """bags/*.mcap (no signature field): each message's bytes with an empty signature appended are
    the installed type's, with every recorded field as the bag's own schema decodes it."""
    from activeclass_ros.bag.unsigned import recorded_before_signing, with_empty_signature
    from activeclass_ros.nodes.recorder_node import message_class

    bag = read_bag(BAGS / f"{name}.mcap")
    checked = 0
    for message in bag.messages(*ALLOWED_SENDERS):
        assert recorded_before_signing(message.channel)
        recorded = bag.decode(message)
        upgraded = deserialize_message(with_empty_signature(message.data), message_class(message.channel.type_name))
        assert upgraded.signature.sender == "" and upgraded.signature.counter == 0 and not upgraded.signature.tag.any()
        for field in upgraded.get_fields_and_field_types():
            if field != "signature":
                assert repr_of(getattr(upgraded, field)) == repr_of(getattr(recorded, field)), field
        checked += 1
    assert checked > 20


def repr_of(value) -> object:
    """A field's value in plain Python (rclpy and rosbags objects and arrays alike)."""
    if hasattr(value, "__slots__") or hasattr(value, "__dataclass_fields__"):
        names = value.get_fields_and_field_types() if hasattr(value, "get_fields_and_field_types") \
            else value.__dataclass_fields__
        return {n: repr_of(getattr(value, n)) for n in names if n != "__msgtype__"}
    if isinstance(value, (list, tuple)) or hasattr(value, "tolist"):
        return [repr_of(v) for v in (value.tolist() if hasattr(value, "tolist") else value)]
    return value
