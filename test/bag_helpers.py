"""Bag helpers of the bag, replay, view and output tests: sample bags, a small written bag, a
copy with messages left out, an .rrd read back.  Fixtures live in conftest.py."""

from __future__ import annotations

import dataclasses
from collections import defaultdict
from pathlib import Path

import numpy as np

from rerun.chunk import RrdReader
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.msg import get_types_from_msg

from activeclass_ros.bag import BagWriter, RunMetadata, read_bag
from activeclass_ros.bag.metadata import RUN_RECORD
from activeclass_ros.bag.scenario import run_metadata
from activeclass_ros.bag.schemas import message_definition
from activeclass_ros.bag.writer import offered_qos_profiles
from activeclass_ros.online.interface import BELIEF_TYPE, OBSERVATION_TYPE

BAGS = Path(__file__).resolve().parents[1] / "bags"
OBS_TOPIC = "/activeclass/observation"
BELIEF_TOPIC = "/activeclass/belief"


def typestore():
    store = get_typestore(Stores.EMPTY)
    for type_name in (OBSERVATION_TYPE, BELIEF_TYPE):
        store.register(get_types_from_msg(message_definition(type_name), type_name))
    return store


def observation(store, step: int):
    """An observation of the installed definition (string, number and flag fields not set here are empty)."""
    cls = store.types[OBSERVATION_TYPE]
    point, header, time = (store.types["geometry_msgs/msg/Point"], store.types["std_msgs/msg/Header"],
                           store.types["builtin_interfaces/msg/Time"])
    values = dict(header=header(stamp=time(sec=step, nanosec=0), frame_id="map"), target_id="t0", scenario="medical",
                  episode=1, step=step, state="s1", row=-1, col=-1, position=point(x=0.0, y=0.0, z=0.0),
                  sensor_position=point(x=0.0, y=0.0, z=0.0), observation="", detections=[],
                  last_action="a1" if step else "", terminal=False,
                  signature=store.types["activeclass_msgs/msg/Signature"](sender="", counter=0,
                                                                          tag=np.zeros(64, dtype=np.uint8)))
    empty = {"str": "", "int": 0, "float": 0.0, "bool": False}
    values.update({f.name: empty[f.type] for f in dataclasses.fields(cls) if f.name not in values and f.type in empty})
    return cls(**values)


def write_bag(path: Path, count: int = 50, *, run: RunMetadata | None = None, flush_interval: float = 0.5,
              close: bool = True) -> BagWriter:
    """A bag of ``count`` observations 10 ms apart (a clock that advances 0.1 s per message)."""
    store = typestore()
    ticks = iter(range(10**9))
    writer = BagWriter(path, metadata={RUN_RECORD: (run or medical_run()).to_record()},
                       flush_interval=flush_interval, clock=lambda: next(ticks) * 0.1)
    channel = writer.add_topic(OBS_TOPIC, OBSERVATION_TYPE, channel_metadata={
        "offered_qos_profiles": offered_qos_profiles(reliable=True, transient_local=False, depth=50)})
    writer.add_topic(BELIEF_TOPIC, BELIEF_TYPE)
    for step in range(count):
        data = bytes(store.serialize_cdr(observation(store, step), OBSERVATION_TYPE))
        writer.write(channel, data, 10**9 + step * 10**7, 10**9 + step * 10**7 - 1000)
    if close:
        writer.close()
    return writer


def medical_run() -> RunMetadata:
    return run_metadata("medical", {"horizon": 5}, planner="exact", seed=3, parameters={"samples": 10})


def copy_bag(source: Path, target: Path, keep=lambda message: True, cut_fraction: float | None = None) -> Path:
    """Rewrite ``source`` with only the messages ``keep`` accepts (or only the first part of the file)."""
    bag = read_bag(source)
    with BagWriter(target, metadata=bag.metadata) as writer:
        ids = {c.id: writer.add_topic(c.topic, c.type_name, definition=c.definition, channel_metadata=c.metadata)
               for c in bag.channels.values()}
        for m in bag.messages():
            if keep(m):
                writer.write(ids[m.channel.id], m.data, m.log_time, m.publish_time)
    if cut_fraction is not None:
        data = target.read_bytes()
        target.write_bytes(data[:int(len(data) * cut_fraction)])
    return target


#: The timelines of a recording (columns read back as integers).
TIMELINES = {"time", "episode", "step"}


def read_rrd(path: Path) -> dict[str, dict[str, list]]:
    """``entity -> column -> values`` of the recording store (temporal rows in file order; the
    timelines as ``time``, ``episode``, ``step``; static entities as ``static:<entity>``)."""
    columns: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    static: dict[str, dict[str, list]] = defaultdict(dict)
    for chunk in RrdReader(path).stream().to_chunks():
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if ":" in name or name in TIMELINES:
                column = batch.column(name)
                values = column.cast("int64").to_pylist() if name in TIMELINES else column.to_pylist()
                if chunk.is_static:
                    static[chunk.entity_path][name] = values
                else:
                    columns[chunk.entity_path][name].extend(values)
    return {**{f"static:{k}": v for k, v in static.items()}, **columns}
