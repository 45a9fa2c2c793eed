"""Foreign topics, exit statuses, SIGTERM and recovery names of the bag tools (issue 23)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from activeclass_ros.bag import BagWriter, read_bag
from activeclass_ros.cli import EXIT_BAD_INPUT, EXIT_DATA_LOST, EXIT_INTERNAL, EXIT_OK, EXIT_TERMINATED, main

BAGS = Path(__file__).resolve().parents[1] / "bags"
#: Three channels no activeclass tool can decode, with their messages.
FOREIGN = {
    "/camera/proto": dict(type_name="pkg.Image", definition="\x0a\x05image", schema_encoding="protobuf",
                          message_encoding="protobuf"),
    "/notes": dict(type_name="", definition="", schema_encoding="", message_encoding="json"),
    "/foo/thing": dict(type_name="foo_msgs/msg/Thing", definition="foo_msgs/Missing m\nint32 x\n",
                       schema_encoding="ros2msg", message_encoding="cdr"),
}


def with_foreign_topics(path: Path, per_topic: int = 3) -> Path:
    """``bags/medical.mcap`` with the :data:`FOREIGN` channels' messages among its own."""
    source = read_bag(BAGS / "medical.mcap")
    with BagWriter(path, metadata=source.metadata) as writer:
        ids = {c.id: writer.add_topic(c.topic, c.type_name, definition=c.definition, channel_metadata=c.metadata)
               for c in source.channels.values()}
        foreign = [writer.add_topic(topic, **options) for topic, options in FOREIGN.items()]
        for index, m in enumerate(source.messages()):
            writer.write(ids[m.channel.id], m.data, m.log_time, m.publish_time)
            if index < per_topic:
                for channel in foreign:
                    writer.write(channel, b'{"x": 1}', m.log_time)
    return path


def test_foreign_topics_are_named_and_passed_over_by_every_tool(tmp_path, capsys):
    """Issue: a protobuf or schemaless channel made `replay` exit 2; a ros2msg schema lacking a type
    made `recover` fail with an internal KeyError."""
    bag = with_foreign_topics(tmp_path / "mixed.mcap")
    assert set(read_bag(bag).foreign_topics()) == set(FOREIGN)
    assert main(["bag", "info", str(bag)]) == EXIT_OK
    out = capsys.readouterr().out
    assert "/camera/proto" in out and "(foreign: protobuf messages with a protobuf schema)" in out
    assert "(foreign: json messages without a schema)" in out
    assert "(foreign: its ros2msg schema uses foo_msgs/msg/Missing, which it does not define)" in out
    assert main(["bag", "info", "--verify", str(bag)]) == EXIT_OK
    assert "87 messages" in capsys.readouterr().out  # 78 of the sample, 9 foreign

    assert main(["replay", str(bag), "--check"]) == EXIT_OK
    captured = capsys.readouterr()
    assert "identical to the recording" in captured.out
    assert "passed over 9 messages on 3 foreign topic(s): /camera/proto (3 messages" in captured.err

    assert main(["view", str(bag), "--rrd", str(tmp_path / "mixed.rrd")]) == EXIT_OK
    captured = capsys.readouterr()
    assert "78 messages of 1 target(s)" in captured.out and "passed over 9 messages" in captured.err

    out = tmp_path / "copy.mcap"
    assert main(["bag", "recover", str(bag), "-o", str(out)]) == EXIT_OK
    captured = capsys.readouterr()
    assert "warning: /foo/thing: copied without a topic_type_hash (its ros2msg schema uses foo_msgs/msg/Missing" \
        in captured.err
    with open(out, "rb") as stream:  # copied as they were: encodings, the schemaless channel without a schema
        summary = make_reader(stream).get_summary()
    channels = {c.topic: c for c in summary.channels.values()}
    assert channels["/notes"].schema_id == 0 and channels["/notes"].message_encoding == "json"
    assert summary.schemas[channels["/camera/proto"].schema_id].encoding == "protobuf"
    assert "topic_type_hash" not in channels["/foo/thing"].metadata
    assert read_bag(out).topic_counts()["/notes"] == 3


def test_exit_statuses_are_distinct(tmp_path, capsys, monkeypatch):
    """0 ok, 1 data lost but written, 2 bad input, 3 internal error (issue: every internal error was 1)."""
    assert len({EXIT_OK, EXIT_DATA_LOST, EXIT_BAD_INPUT, EXIT_INTERNAL}) == 4
    assert main(["bag", "info", str(tmp_path / "missing.mcap")]) == EXIT_BAD_INPUT
    assert capsys.readouterr().err.count("\n") == 1

    def broken(*args, **kwargs):
        raise KeyError("a bug")

    monkeypatch.setattr("activeclass_ros.bag.recovery.bag_summary", broken)
    assert main(["bag", "info", str(BAGS / "medical.mcap")]) == EXIT_INTERNAL
    assert "internal error: KeyError" in capsys.readouterr().err


def test_a_bag_without_its_footer_loses_nothing_and_recovers_under_the_documented_name(tmp_path, capsys):
    """Issue: `recover` exited 1 when only the footer was missing, and `bag recover X.mcap.partial`
    wrote a directory `X.mcap.recovered.partial/` instead of `X.recovered.mcap`."""
    data = (BAGS / "medical.mcap").read_bytes()
    partial = tmp_path / "run.mcap.partial"
    partial.write_bytes(data[:-30])  # the footer and magic are gone, every record before them is there
    assert main(["bag", "info", str(partial)]) == EXIT_OK
    assert "INCOMPLETE, nothing lost" in capsys.readouterr().out
    assert main(["bag", "recover", str(partial)]) == EXIT_OK
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap.partial", "run.recovered.mcap"]
    recovered = read_bag(tmp_path / "run.recovered.mcap")
    assert recovered.complete and sum(recovered.topic_counts().values()) == 78


def test_appended_bytes_are_named_as_such_and_lose_nothing(tmp_path, capsys):
    """Issue: 1000 appended random bytes were described as "the writer did not finish"."""
    bag = tmp_path / "padded.mcap"
    bag.write_bytes((BAGS / "medical.mcap").read_bytes() + os.urandom(1000))
    assert main(["bag", "info", "--verify", str(bag)]) == EXIT_OK
    out = capsys.readouterr().out
    assert "78 messages" in out and "1000 bytes after the end of the MCAP file" in out
    assert "did not finish" not in out
    assert read_bag(bag).files[0].from_summary  # the summary before the garbage is still used


def repeated_medical(path: Path, copies: int) -> Path:
    """``bags/medical.mcap``'s messages ``copies`` times over (a bag that takes seconds to convert)."""
    source = read_bag(BAGS / "medical.mcap")
    messages = list(source.messages())
    span = messages[-1].log_time - messages[0].log_time + 1
    with BagWriter(path, metadata=source.metadata) as writer:
        ids = {c.id: writer.add_topic(c.topic, c.type_name, definition=c.definition, channel_metadata=c.metadata)
               for c in source.channels.values()}
        for copy in range(copies):
            for m in messages:
                writer.write(ids[m.channel.id], m.data, m.log_time + copy * span)
    return path


@pytest.mark.parametrize("command", ["view", "recover"])
def test_sigterm_leaves_no_temporary_file(tmp_path, command):
    """Issue: SIGTERM of `view` or `recover` left hidden temporary files of several MB."""
    bag = repeated_medical(tmp_path / "big.mcap", 1500)  # 117k messages
    out = tmp_path / ("big.rrd" if command == "view" else "big.fixed.mcap")
    argv = ["view", str(bag), "--rrd", str(out)] if command == "view" else ["bag", "recover", str(bag), "-o", str(out)]
    child = subprocess.Popen([sys.executable, "-m", "activeclass_ros.cli", *argv], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not any(p.name.startswith(f".{out.name}.") for p in tmp_path.iterdir()):
        assert child.poll() is None and time.monotonic() < deadline, "the temporary never appeared"
        time.sleep(0.01)
    time.sleep(0.2)
    child.send_signal(signal.SIGTERM)
    _, err = child.communicate(timeout=60)
    assert child.returncode == EXIT_TERMINATED, err
    assert "terminated" in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["big.mcap"]

