"""Convert a bag to a rerun recording: ``activeclass view``.

The bag is streamed: each activeclass message is decoded, logged at its recorded log time
through :class:`~.rerun_log.RerunLog` and dropped, and the rows are sent every
:data:`SEND_ROWS` rows, so memory does not grow with the bag.  The problem (and so the map) is
rebuilt from the bag's run metadata.

Decoding: a finished, undamaged bag is decoded by rerun's MCAP reader (Rust, ``ros2_reflection``:
by the bag's own schemas), the observations first and then the other topics, each in log-time
order -- :class:`RerunLog` needs no other order; any other bag through
:meth:`~activeclass_ros.bag.reader.Bag.messages` and rosbags, which skips what is damaged.
"""

from __future__ import annotations

import gc
import re
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Iterable, Iterator

import pyarrow as pa
import rerun as rr
from rerun.chunk import McapReader

from ..bag.errors import BagError
from ..bag.reader import Bag
from ..bag.scenario import rebuild_problem
from ..online.interface import OBSERVATION_TYPE
from ..core.problem import ClassificationProblem
from .blueprint import activeclass_blueprint, shown_episode
from .rerun_log import RerunLog, RunLayout

APPLICATION_ID = "activeclass"
#: Buffered rows that trigger a send while converting (bounds the memory of a conversion).
SEND_ROWS = 50_000
#: rerun's decoder of ``ros2msg``/``cdr`` messages by their schema.
ROS2_DECODER = "ros2_reflection"


@dataclass(frozen=True)
class Conversion:
    """What :func:`log_bag` logged."""

    messages: int
    targets: int
    has_map: bool
    layout: RunLayout
    shown_episode: int | None


def new_recording(bag: Bag) -> rr.RecordingStream:
    """A recording stream named after the bag (not the global one)."""
    return rr.RecordingStream(APPLICATION_ID, recording_id=f"{bag.path.stem}-{bag.run.created}")


def viewable_problem(bag: Bag) -> ClassificationProblem:
    """The recorded problem; :class:`~activeclass_ros.bag.BagError` if the bag cannot be shown."""
    bag.require([OBSERVATION_TYPE], "view")
    return rebuild_problem(bag.run)


def log_bag(bag: Bag, recording: rr.RecordingStream, problem: ClassificationProblem | None = None,
            episode: int | None = None) -> Conversion:
    """Log every activeclass message of ``bag`` (streamed) to ``recording``, then the blueprint,
    which opens on ``episode`` (default: the last)."""
    problem = problem or viewable_problem(bag)
    log = RerunLog(problem, recording)
    logged = 0
    with _collector_paused():
        for type_name, message, log_time in decoded_messages(bag, log.handlers):
            log.add(type_name, message, log_time)
            logged += 1
            if log.buffered >= SEND_ROWS:
                log.send()
        log.finish()
    try:
        blueprint = activeclass_blueprint(problem, log.layout, episode)
    except ValueError as err:
        raise BagError(f"{bag.path}: --episode: {err}") from None
    recording.send_blueprint(blueprint)
    return Conversion(logged, len(log.target_ids), log.scene is not None, log.layout,
                      shown_episode(log.layout, episode))


def bag_to_rrd(bag: Bag, rrd_path: str | Path, episode: int | None = None) -> Conversion:
    """Write the recording of ``bag`` to an ``.rrd`` file."""
    problem = viewable_problem(bag)
    recording = new_recording(bag)
    recording.save(str(rrd_path))
    try:
        return log_bag(bag, recording, problem, episode)
    finally:
        recording.flush()
        recording.disconnect()


def decoded_messages(bag: Bag, type_names: Iterable[str]) -> Iterator[tuple[str, Any, int]]:
    """``(type name, message, log time)`` of every message of ``type_names``: observations first,
    each type in log-time order (see the module docstring for which decoder)."""
    type_names = sorted(type_names, key=lambda name: name != OBSERVATION_TYPE)
    if not bag.complete:
        for message in bag.messages(*type_names):
            yield message.channel.type_name, bag.decode(message), message.log_time
        return
    topics = {name: [c.topic for c in bag.channels.values() if c.type_name == name] for name in type_names}
    passes = [[OBSERVATION_TYPE], [name for name in type_names if name != OBSERVATION_TYPE]]
    for file in bag.files:
        for names in passes:
            wanted = [f"^{re.escape(topic)}$" for name in names for topic in topics.get(name, [])]
            if not wanted:
                continue
            columns = {f"{name.replace('/', '.')}:message": name for name in names}
            reader = McapReader(file.path, decoders=[ROS2_DECODER], include_topic_regex=wanted)
            for chunk in reader.stream():  # lazily, one chunk at a time
                batch = chunk.to_record_batch()
                for column in set(columns) & set(batch.schema.names):
                    times = batch.column("message_log_time").cast(pa.int64()).to_pylist()
                    messages = as_messages(batch.column(column).flatten())  # one message per row
                    for log_time, message in zip(times, messages, strict=True):
                        yield columns[column], message, log_time


def as_messages(array: pa.Array) -> list:
    """The values of a column rerun's reader decoded, as Python values; a message (a struct) as an
    object with attribute access, as a rosbags or rclpy message has (``msg.position.x``), built
    field by field; without its ``header``, which no :class:`RerunLog` handler reads (the log time
    is the row's time)."""
    kind = array.type
    if pa.types.is_struct(kind):
        children = [(kind.field(i).name, child) for i, child in enumerate(array.flatten())]  # (slice-aware)
        names = [name for name, _ in children if name != "header"]
        columns = [as_messages(child) for name, child in children if name != "header"]
        return [SimpleNamespace(**dict(zip(names, values))) for values in zip(*columns)]
    if pa.types.is_list(kind) and pa.types.is_struct(kind.value_type):
        items = as_messages(array.flatten())
        offsets = array.offsets.to_numpy()
        offsets = (offsets - offsets[0]).tolist()
        return [items[start:stop] for start, stop in zip(offsets, offsets[1:])]
    return array.to_pylist()


@contextmanager
def _collector_paused() -> Iterator[None]:
    """Pause Python's cyclic garbage collector (reference counting still frees every row): a
    conversion allocates millions of short-lived, acyclic rows, and the collector's passes over
    them took half the time of converting a large bag."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()
