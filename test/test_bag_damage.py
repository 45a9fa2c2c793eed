"""Damaged bags cost only what is damaged; the summary is read alone; messages come in log-time order.

Each test names the defect of issue 13 it pins down.  Bags are written here (no ROS graph):
``chunked_bag`` makes a bag of many small chunks, and bytes are flipped or cut at known places.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from mcap.writer import Writer
from rosbags.highlevel import AnyReader

from activeclass_ros.bag import BagError, BagWriter, read_bag
from activeclass_ros.bag.recovery import RECOVERY_RECORD, bag_summary, recover_bag
from activeclass_ros.bag.schemas import message_definition
from activeclass_ros.cli import EXIT_DATA_LOST, main
from bag_helpers import BELIEF_TOPIC, OBS_TOPIC, observation, typestore
from activeclass_ros.online.interface import BELIEF_TYPE, OBSERVATION_TYPE

COUNT = 600  # observations; with 4 kB chunks about 14 chunks, as in the recording


def chunked_bag(path: Path, count: int = COUNT) -> list[tuple[int, int]]:
    """Observations 10 ms apart in ~4 kB chunks; returns ``(offset, length)`` of every chunk."""
    store = typestore()
    with BagWriter(path, chunk_size=4096, flush_interval=float("inf")) as writer:
        channel = writer.add_topic(OBS_TOPIC, OBSERVATION_TYPE)
        writer.add_topic(BELIEF_TOPIC, BELIEF_TYPE)
        for step in range(count):
            writer.write(channel, bytes(store.serialize_cdr(observation(store, step), OBSERVATION_TYPE)),
                         10**9 + step * 10**7)
    return [(s.offset, s.length) for s in read_bag(path).files[0].segments]


def steps_of(bag) -> list[int]:
    return [bag.decode(m).step for m in bag.messages(OBSERVATION_TYPE)]


def flipped(source: Path, target: Path, offset: int, cut: int | None = None) -> Path:
    data = bytearray(source.read_bytes())
    data[offset] ^= 0xFF
    target.write_bytes(bytes(data[:cut]))
    return target


def test_a_flipped_byte_in_an_early_chunk_costs_only_that_chunk(tmp_path):
    """Issue: `bag info` called it truncated and `bag recover` kept 1 of 2967 messages, exit 0."""
    chunks = chunked_bag(tmp_path / "run.mcap")
    assert len(chunks) >= 10
    offset, length = chunks[1]
    bad = flipped(tmp_path / "run.mcap", tmp_path / "bad.mcap", offset + length // 2)
    bag = read_bag(bad)
    steps = steps_of(bag)
    assert len(bag.losses) == 1 and bag.losses[0].kind == "corrupt" and not bag.truncated
    lost, first = bag.losses[0].messages[OBS_TOPIC], first_lost(steps)
    assert 0 < lost < 100
    assert steps == [s for s in range(COUNT) if not first <= s < first + lost]  # every other chunk kept
    assert bag.losses[0].start_ns == 10**9 + first * 10**7  # the chunk's time span
    assert bag.losses[0].end_ns == 10**9 + (first + lost - 1) * 10**7

    out = tmp_path / "fixed.mcap"
    assert main(["bag", "recover", str(bad), "-o", str(out)]) == EXIT_DATA_LOST  # written, but data was lost
    fixed = read_bag(out)
    assert fixed.complete and steps_of(fixed) == steps
    record = fixed.metadata[RECOVERY_RECORD]
    assert json.loads(record["lost_data"]) is True
    assert json.loads(record["losses"])[0]["messages"] == {OBS_TOPIC: lost}
    with AnyReader([out]) as reader:
        assert sum(c.msgcount for c in reader.connections) == COUNT - lost


def first_lost(steps: list[int]) -> int:
    return next(i for i, s in enumerate(steps) if s != i)


def test_info_tells_corruption_from_truncation(tmp_path, capsys):
    chunks = chunked_bag(tmp_path / "run.mcap")
    offset, length = chunks[2]
    flipped(tmp_path / "run.mcap", tmp_path / "bad.mcap", offset + length // 2)
    assert main(["bag", "info", "--verify", str(tmp_path / "bad.mcap")]) == EXIT_DATA_LOST
    out = capsys.readouterr().out
    assert "DAMAGED: data lost" in out and "corrupt: bad.mcap bytes" in out and "truncated:" not in out
    assert f"on {OBS_TOPIC} between log times" in out
    cut = tmp_path / "cut.mcap"
    cut.write_bytes((tmp_path / "run.mcap").read_bytes()[:chunks[-3][0] + 50])  # inside a chunk
    assert main(["bag", "info", str(cut)]) == EXIT_DATA_LOST  # the rest of the cut chunk is gone
    out = capsys.readouterr().out
    assert "truncated: cut.mcap bytes" in out and "corrupt:" not in out


def test_without_a_summary_the_scan_resumes_after_a_bad_chunk(tmp_path):
    """A killed recorder's file (no summary) with a flipped byte: later chunks are still found."""
    chunks = chunked_bag(tmp_path / "run.mcap")
    offset, length = chunks[1]
    cut_at = chunks[-1][0]  # the last chunk, the summary and the footer are gone
    bag = read_bag(flipped(tmp_path / "run.mcap", tmp_path / "bad.mcap", offset + length // 2, cut=cut_at))
    assert not bag.files[0].from_summary
    kinds = [loss.kind for loss in bag.losses]
    assert kinds == ["corrupt", "truncated"], bag.damage
    lost = bag.losses[0].messages[OBS_TOPIC]  # counted from the message index after the chunk
    steps = steps_of(bag)
    in_last_chunk = COUNT - max(steps) - 1
    assert len(steps) == COUNT - lost - in_last_chunk > COUNT // 2


def test_a_bad_record_length_is_skipped_by_searching_for_the_next_chunk(tmp_path):
    chunks = chunked_bag(tmp_path / "run.mcap")
    offset, _ = chunks[1]
    bag = read_bag(flipped(tmp_path / "run.mcap", tmp_path / "bad.mcap", offset + 6, cut=chunks[-1][0]))
    steps = steps_of(bag)
    assert bag.losses[0].kind == "corrupt" and bag.losses[0].messages is None  # its index was skipped too
    assert steps[:first_lost(steps)] == list(range(first_lost(steps)))
    assert len(steps) > COUNT // 2 and steps == sorted(steps)


def test_info_reads_only_the_summary(tmp_path):
    """Issue: `bag info` scanned every record although the summary was there.  Here every chunk is
    destroyed: info still answers from the summary; --verify reads the chunks and finds out."""
    chunks = chunked_bag(tmp_path / "run.mcap")
    data = bytearray((tmp_path / "run.mcap").read_bytes())
    for offset, length in chunks:
        data[offset + 60:offset + length] = bytes(length - 60)
    wrecked = tmp_path / "wrecked.mcap"
    wrecked.write_bytes(bytes(data))
    summary = bag_summary(read_bag(wrecked))
    assert summary["complete"] and summary["from_summary"] and summary["messages"] == COUNT
    verified = bag_summary(read_bag(wrecked), verify=True)
    assert not verified["complete"] and verified["messages"] == 0
    assert len(verified["losses"]) == len(chunks)
    assert sum(loss["messages"][OBS_TOPIC] for loss in verified["losses"]) == COUNT


def test_recovering_nothing_usable_is_an_error(tmp_path, capsys):
    chunks = chunked_bag(tmp_path / "run.mcap", count=20)
    data = (tmp_path / "run.mcap").read_bytes()
    stub = tmp_path / "stub.mcap"
    stub.write_bytes(data[:chunks[0][0]])  # header and metadata only
    assert main(["bag", "recover", str(stub), "-o", str(tmp_path / "out.mcap")]) == 2
    assert "nothing to recover" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap", "stub.mcap"]  # no output, no temporary


def test_messages_come_in_log_time_order_and_the_writer_keeps_it(tmp_path):
    """Issue: messages were not in log-time order within the file.  A bag written out of order by
    another tool reads in order (chunks merged by time) and recovers into a file in order."""
    store = typestore()
    path = tmp_path / "shuffled.mcap"
    times = [5, 1, 4, 2, 3, 9, 6, 8, 7, 0]
    with open(path, "wb") as stream:
        writer = Writer(stream, chunk_size=200)
        writer.start(profile="ros2", library="test")
        schema = writer.register_schema(OBSERVATION_TYPE, "ros2msg", message_definition(OBSERVATION_TYPE).encode())
        channel = writer.register_channel(OBS_TOPIC, "cdr", schema, {})
        for t in times:
            data = bytes(store.serialize_cdr(observation(store, t), OBSERVATION_TYPE))
            writer.add_message(channel, 10**9 + t * 10**6, data, 10**9 + t * 10**6)
        writer.finish()
    bag = read_bag(path)
    assert len(bag.files[0].segments) > 2
    assert steps_of(bag) == sorted(times)
    result = recover_bag(bag, tmp_path / "sorted.mcap")
    from mcap.reader import make_reader
    with open(result.output, "rb") as stream:
        in_file = [m.log_time for _, _, m in make_reader(stream).iter_messages(log_time_order=False)]
    assert in_file == sorted(in_file) and len(in_file) == len(times)
    with BagWriter(tmp_path / "strict.mcap") as strict:
        c = strict.add_topic(OBS_TOPIC, OBSERVATION_TYPE)
        strict.write(c, b"\0" * 8, 2000)
        with pytest.raises(ValueError, match="log-time order"):
            strict.write(c, b"\0" * 8, 1000)


def test_not_a_bag_directory_is_one_clear_error(tmp_path):
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(BagError, match="neither metadata.yaml nor .mcap files"):
        read_bag(tmp_path)
