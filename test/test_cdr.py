"""The records decoder (activeclass_ros/bag/cdr.py) against rosbags, the independent reference."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from activeclass_ros.bag import BagError, read_bag
from activeclass_ros.bag.cdr import CdrError, record_decoder

BAGS = Path(__file__).resolve().parents[1] / "bags"


def same(record, reference, where: str) -> None:
    """``record`` has every field of the rosbags message ``reference``, with equal values."""
    if hasattr(record, "_fields"):
        names = [f.name for f in dataclasses.fields(reference)  # rosbags adds the type name and the
                 if f.name != "__msgtype__" and not f.name.isupper()]  # constants (upper case in ROS 2)
        assert list(record._fields) == names, where
        for name in record._fields:
            same(getattr(record, name), getattr(reference, name), f"{where}.{name}")
    elif isinstance(reference, np.ndarray):
        expected = reference.tobytes() if reference.dtype == np.uint8 else reference.tolist()
        assert (record if isinstance(record, bytes) else list(record)) == expected, where
    elif isinstance(reference, list):
        assert len(record) == len(reference), where
        for index, (a, b) in enumerate(zip(record, reference)):
            same(a, b, f"{where}[{index}]")
    else:
        assert record == reference and type(record) is type(reference), (where, record, reference)


@pytest.mark.parametrize("name", ["intruder", "medical", "wildlife"])
def test_records_equal_rosbags_messages_for_every_message_of_the_shipped_bags(name):
    """Every topic, the diagnostics, markers and parameter events included: nested messages,
    sequences of messages, of strings and of numbers, fixed arrays."""
    bag = read_bag(BAGS / f"{name}.mcap")
    seen = set()
    for message in bag.messages():
        channel = message.channel
        decode = record_decoder(channel.type_name, channel.definition)
        assert decode is not None, channel.type_name
        same(decode(message.data), bag.decode(message), channel.type_name)
        seen.add(channel.type_name)
    assert len(seen) >= 5


def test_bytes_that_do_not_decode_are_one_clear_error():
    bag = read_bag(BAGS / "medical.mcap")
    message = next(bag.messages("activeclass_msgs/msg/Belief"))
    read = bag.reader_of(message.channel)
    assert read(message).target_id == "t0"
    for bad in (message.data[:30], message.data[:4] + b"\xff" * 200, b"\x01\x00" + message.data[2:]):
        with pytest.raises(CdrError):
            record_decoder(message.channel.type_name, message.channel.definition)(bad)
        with pytest.raises(BagError, match="cannot decode a activeclass_msgs/msg/Belief message on /activeclass/belief"):
            read(message._replace(data=bad))


def test_big_endian_messages_are_read_by_rosbags():
    bag = read_bag(BAGS / "medical.mcap")
    message = next(bag.messages("activeclass_msgs/msg/Belief"))
    value = bag.decode(message)
    big = bytes(bag._typestore.serialize_cdr(value, message.channel.type_name, little_endian=False))
    assert big[:2] == b"\x00\x00"
    read = bag.reader_of(message.channel)
    assert list(read(message._replace(data=big)).marginals) == list(value.marginals)
