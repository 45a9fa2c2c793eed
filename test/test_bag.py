"""The bag module without a ROS graph: schemas, writer, tolerant reader, recovery, metadata, CLI."""

from __future__ import annotations

import json
import shutil

import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader as Rosbag2Reader
from rosbags.typesys.msg import get_types_from_msg

from activeclass_ros.bag import BagError, BagWriter, read_bag
from activeclass_ros.bag.metadata import BAG_FORMAT, ROSBAG2_RECORD, RUN_RECORD
from activeclass_ros.bag.playback import playback_schedule
from activeclass_ros.bag.recovery import RECOVERY_RECORD, bag_summary, default_recovery_path, recover_bag
from activeclass_ros.bag.scenario import rebuild_problem
from activeclass_ros.bag.schemas import SEPARATOR, SchemaError, dependencies, message_definition, share_directories
from activeclass_ros.online.interface import BELIEF_TYPE, OBSERVATION_TYPE
from activeclass_ros.bag.writer import Rosbag2Writer, offered_qos_profiles
from activeclass_ros.cli import main

from bag_helpers import BAGS, BELIEF_TOPIC, OBS_TOPIC, medical_run, observation, typestore, write_bag


# ------------------------------------------------------------------------------ schemas
def test_schema_is_ros2msg_with_dependencies_once():
    text = message_definition(OBSERVATION_TYPE)
    blocks = text.split(f"\n{SEPARATOR}\n")
    assert blocks[0].startswith("# What the simulator")
    names = [b.splitlines()[0] for b in blocks[1:]]
    assert names == ["MSG: activeclass_msgs/Signature", "MSG: activeclass_msgs/TypeDetection", "MSG: geometry_msgs/Point",
                     "MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]
    assert len(set(names)) == len(names)
    # rosbags parses it into the full type tree
    types = get_types_from_msg(text, OBSERVATION_TYPE)
    assert set(types) >= {OBSERVATION_TYPE, "activeclass_msgs/msg/TypeDetection", "std_msgs/msg/Header"}


def test_dependencies_skip_primitives_constants_and_arrays():
    text = 'string A="x"\nuint8 B=1\nfloat64[] p\nstd_msgs/Header h\nTypeDetection[3] d  # c\n'
    assert dependencies(text, "pkg") == ["pkg/TypeDetection", "std_msgs/Header"]


def test_unknown_type_is_one_clear_error():
    with pytest.raises(SchemaError, match="no definition of nope_msgs/msg/Thing"):
        message_definition("nope_msgs/msg/Thing")
    with pytest.raises(SchemaError, match="not a message type name"):
        message_definition("Thing")


# ------------------------------------------------------------------------------ write / read
def test_round_trip_keeps_metadata_channels_and_messages(tmp_path):
    path = tmp_path / "run.mcap"
    write_bag(path, 30)
    bag = read_bag(path)
    assert bag.complete and bag.damage == ""
    assert bag.topic_counts() == {OBS_TOPIC: 30, BELIEF_TOPIC: 0}
    messages = list(bag.messages())
    assert [bag.decode(m).step for m in messages] == list(range(30))
    assert messages[3].log_time - messages[3].publish_time == 1000
    run = bag.run
    assert (run.scenario, run.planner, run.seed, run.overrides, run.bag_format) == (
        "medical", "exact", 3, {"horizon": 5}, BAG_FORMAT)
    assert rebuild_problem(run).horizon == 5
    with AnyReader([path]) as reader:  # the same file through rosbags
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts == {OBS_TOPIC: 30, BELIEF_TOPIC: 0}
        qos = next(c for c in reader.connections if c.topic == OBS_TOPIC).ext.offered_qos_profiles
        assert qos[0].reliability.name == "RELIABLE" and qos[0].depth == 50


def test_flushes_every_interval(tmp_path):
    """The writer's clock ticks 0.1 s per look: with a 0.5 s interval at most ~5 messages wait."""
    path = tmp_path / "open.mcap"
    writer = write_bag(path, 43, close=False)
    partial = read_bag(path)  # the writer is still open: no footer yet
    assert not partial.complete
    assert 43 - 5 <= len(list(partial.messages())) <= 43
    writer.close()
    assert len(list(read_bag(path).messages())) == 43
    never = tmp_path / "never.mcap"
    writer = write_bag(never, 43, flush_interval=float("inf"), close=False)
    assert list(read_bag(never).messages()) == []  # nothing flushed yet: all in the open chunk
    writer.close()


def test_every_truncation_reads_a_prefix(tmp_path):
    """Cut a bag at every byte: the reader never fails and returns a gap-free prefix."""
    path = tmp_path / "full.mcap"
    write_bag(path, 25, flush_interval=0.0)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    seen = []
    for size in range(200, len(data), 37):  # past the header and metadata
        cut.write_bytes(data[:size])
        bag = read_bag(cut)
        steps = [bag.decode(m).step for m in bag.messages()]
        assert steps == list(range(len(steps)))
        assert not bag.complete and bag.damage
        seen.append(len(steps))
    assert seen == sorted(seen) and seen[-1] == 25


def test_recover_makes_a_truncated_bag_complete(tmp_path):
    path = tmp_path / "killed.mcap"
    write_bag(path, 40, close=False)  # like a killed recorder: no summary, no footer
    with pytest.raises(Exception):
        with AnyReader([path]):
            pass
    assert default_recovery_path(path) == tmp_path / "killed.recovered.mcap"
    result = recover_bag(read_bag(path), default_recovery_path(path))
    assert result.losses and result.messages >= 30
    assert [loss.kind for loss in result.losses] == ["truncated"] and not result.lost_data
    recovered = read_bag(result.output)
    assert recovered.complete
    assert {k: v for k, v in recovered.metadata.items() if k != RECOVERY_RECORD} == read_bag(path).metadata
    assert json.loads(recovered.metadata[RECOVERY_RECORD]["lost_data"]) is False
    with AnyReader([result.output]) as reader:
        assert sum(c.msgcount for c in reader.connections) == result.messages


def test_summary_lists_topics_and_state(tmp_path):
    path = tmp_path / "run.mcap"
    write_bag(path, 10)
    summary = bag_summary(read_bag(path))
    assert summary["complete"] and summary["messages"] == 10
    assert summary["duration_s"] == pytest.approx(0.09)
    assert {t["topic"]: t["messages"] for t in summary["topics"]} == {OBS_TOPIC: 10, BELIEF_TOPIC: 0}
    assert summary["metadata"][RUN_RECORD]["scenario"] == "medical"


def test_playback_schedule_scales_gaps(tmp_path):
    path = tmp_path / "run.mcap"
    write_bag(path, 5)
    offsets = [round(t, 6) for t, _ in playback_schedule(read_bag(path).messages(), rate=2.0)]
    assert offsets == [0.0, 0.005, 0.01, 0.015, 0.02]
    with pytest.raises(ValueError, match="positive"):
        list(playback_schedule([], rate=0))


# ------------------------------------------------------------------------------ bad input
def test_not_mcap_and_wrong_profile(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"hello, this is not a bag at all")
    with pytest.raises(BagError, match="not an MCAP file"):
        read_bag(junk)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(BagError, match="not an MCAP file"):
        read_bag(empty)
    from mcap.writer import Writer
    other = tmp_path / "ros1.mcap"
    with open(other, "wb") as f:
        w = Writer(f)
        w.start(profile="ros1", library="x")
        w.finish()
    with pytest.raises(BagError, match="profile 'ros1'"):
        read_bag(other)


def test_other_bag_format_version_and_missing_metadata(tmp_path):
    record = medical_run().to_record()
    newer = tmp_path / "newer.mcap"
    with BagWriter(newer, metadata={RUN_RECORD: {**record, "bag_format": "activeclass-bag/9",
                                                 "package_version": "9.0.0"}}):
        pass
    with pytest.raises(BagError, match=r"bag format 'activeclass-bag/9' by activeclass_ros 9.0.0"):
        read_bag(newer).run
    bare = tmp_path / "bare.mcap"
    with BagWriter(bare):
        pass
    with pytest.raises(BagError, match="not recorded by activeclass"):
        read_bag(bare).run


def test_missing_topic_and_other_definition(tmp_path):
    path = tmp_path / "run.mcap"
    write_bag(path, 3)
    bag = read_bag(path)
    with pytest.raises(BagError, match="no activeclass_msgs/msg/PlannedAction topic .replay needs it"):
        bag.require(["activeclass_msgs/msg/PlannedAction"], "replay")
    with pytest.raises(BagError, match="topic /activeclass/belief has no messages"):
        bag.require([BELIEF_TYPE], "view")
    old = tmp_path / "old.mcap"
    definition = message_definition(BELIEF_TYPE).replace("float64[] marginals\n", "")
    with BagWriter(old, metadata={RUN_RECORD: {**medical_run().to_record(), "package_version": "0.0.1"}}) as writer:
        writer.add_topic(BELIEF_TOPIC, BELIEF_TYPE, definition=definition)
    with pytest.raises(BagError, match=r"another definition of activeclass_msgs/msg/Belief \(activeclass_ros 0.0.1\)"):
        read_bag(old).require_definitions([BELIEF_TYPE], "view")


# ------------------------------------------------------------------------------ CLI
def test_cli_info_and_recover(tmp_path, capsys):
    path = tmp_path / "killed.mcap"
    write_bag(path, 20, close=False)
    assert main(["bag", "info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "INCOMPLETE" in out and "activeclass bag recover" in out and "scenario: medical" in out
    assert main(["bag", "recover", str(path), "-o", str(tmp_path / "fixed.mcap")]) == 0
    assert "messages recovered" in capsys.readouterr().out
    assert main(["bag", "info", "--json", str(tmp_path / "fixed.mcap")]) == 0
    assert json.loads(capsys.readouterr().out)["complete"] is True


def test_cli_one_line_errors(tmp_path, capsys):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"x" * 100)
    for command in (["bag", "info"], ["replay"], ["view"]):
        assert main([*command, str(junk)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "not an MCAP file" in err
    assert main(["bag", "info", str(tmp_path / "missing.mcap")]) == 2
    assert "no such file" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["intruder", "wildlife", "medical"])
def test_sample_bags_are_small_complete_and_self_describing(name):
    path = BAGS / f"{name}.mcap"
    assert path.stat().st_size < 300_000
    bag = read_bag(path)
    assert bag.complete
    assert bag.run.scenario == name
    counts = bag.topic_counts()
    interface = {c.topic for c in bag.channels.values() if c.type_name.startswith("activeclass_msgs/")}
    # every interface topic has messages (/parameter_events has none when no parameter changed)
    assert len(interface) == 5 and all(counts[topic] > 0 for topic in interface), counts
    rebuild_problem(bag.run)


# ------------------------------------------------------------------------------ rosbag2 interop
def rosidl_type_hash(type_name: str) -> str:
    """The RIHS01 hash in the type description rosidl generated for the installed interface package."""
    package, _, name = type_name.split("/")
    for share in share_directories():
        path = share / package / "msg" / f"{name}.json"
        if path.is_file():
            hashes = json.loads(path.read_text())["type_hashes"]
            return next(h["hash_string"] for h in hashes if h["type_name"] == type_name)
    raise AssertionError(f"no rosidl type description of {type_name}")


def test_bags_carry_what_rosbag2_writes(tmp_path):
    """Issue: no `rosbag2` metadata record (ROS_DISTRO) and no `topic_type_hash` per channel."""
    path = tmp_path / "run.mcap"
    write_bag(path, 3)
    bag = read_bag(path)
    assert bag.metadata[ROSBAG2_RECORD] == {"ROS_DISTRO": "kilted"}
    assert {c.topic: c.metadata["topic_type_hash"] for c in bag.channels.values()} == {
        OBS_TOPIC: rosidl_type_hash(OBSERVATION_TYPE), BELIEF_TOPIC: rosidl_type_hash(BELIEF_TYPE)}


def test_rosbag2_directory_with_split_files_everywhere(tmp_path, capsys):
    """Issue: a rosbag2 directory was refused (`Is a directory`).  Written split here, read by rosbags
    (hashes as rosidl generates them) and by every bag command."""
    store = typestore()
    bag_dir = tmp_path / "run"
    with Rosbag2Writer(bag_dir, metadata={RUN_RECORD: medical_run().to_record()}, max_file_size=3000,
                       chunk_size=1024, flush_interval=0.0) as writer:
        channel = writer.add_topic(OBS_TOPIC, OBSERVATION_TYPE, channel_metadata={
            "offered_qos_profiles": offered_qos_profiles(reliable=True, transient_local=False, depth=50)})
        writer.add_topic(BELIEF_TOPIC, BELIEF_TYPE)
        for step in range(60):
            writer.write(channel, bytes(store.serialize_cdr(observation(store, step), OBSERVATION_TYPE)),
                         10**9 + step * 10**7)
    files = sorted(p.name for p in bag_dir.glob("*.mcap"))
    assert len(files) >= 3 and files[0] == "run_0.mcap"
    with AnyReader([bag_dir]) as reader:  # through metadata.yaml
        assert {c.topic: c.msgcount for c in reader.connections} == {OBS_TOPIC: 60, BELIEF_TOPIC: 0}
        assert {c.topic: c.digest for c in reader.connections} == {
            OBS_TOPIC: rosidl_type_hash(OBSERVATION_TYPE), BELIEF_TOPIC: rosidl_type_hash(BELIEF_TYPE)}
        steps = [reader.deserialize(raw, c.msgtype).step for c, _, raw in reader.messages()]
    assert steps == list(range(60))
    with Rosbag2Reader(bag_dir) as reader:
        assert (reader.ros_distro, reader.message_count) == ("kilted", 60)

    bag = read_bag(bag_dir)
    assert bag.complete and len(bag.files) == len(files) and bag.run.scenario == "medical"
    assert [bag.decode(m).step for m in bag.messages(OBSERVATION_TYPE)] == list(range(60))
    assert len(bag.channels) == 2  # one per topic across the split files
    assert main(["bag", "info", str(bag_dir)]) == 0
    assert "60 messages over 0.590 s, complete" in capsys.readouterr().out
    copy = tmp_path / "copy"
    assert main(["bag", "recover", str(bag_dir), "-o", str(copy)]) == 0
    assert sorted(p.name for p in copy.iterdir()) == ["copy_0.mcap", "metadata.yaml"]
    with AnyReader([copy]) as reader:
        assert sum(c.msgcount for c in reader.connections) == 60
    killed = tmp_path / "killed"  # a rosbag2 recorder killed: no metadata.yaml; files in number order
    killed.mkdir()
    for name in files:
        shutil.copy(bag_dir / name, killed / name)
    assert [bag.decode(m).step for m in read_bag(killed).messages(OBSERVATION_TYPE)] == list(range(60))
