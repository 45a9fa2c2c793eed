"""Convert a bag to a rerun recording: ``activeclass view``.

The bag is streamed: each activeclass message is decoded, logged at its recorded log time
through :class:`~.rerun_log.RerunLog` and dropped, and the rows are sent every
:data:`SEND_ROWS` rows, so memory does not grow with the bag.  The problem (and so the map) is
rebuilt from the bag's run metadata.

Every bag is read by the package's own reader (:meth:`~activeclass_ros.bag.reader.Bag.messages`,
the one every tool uses), which skips what is damaged and lists it in
:attr:`~activeclass_ros.bag.reader.Bag.losses`; foreign topics are never decoded.  Messages are
decoded read-only into records (:mod:`activeclass_ros.bag.cdr`), several times faster than
rosbags' objects.
"""

from __future__ import annotations

import gc
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Iterator

import rerun as rr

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
    """``(type name, message, log time)`` of every message of ``type_names``, in log-time order,
    decoded read-only (:meth:`~activeclass_ros.bag.reader.Bag.reader_of`)."""
    readers: dict[int, Any] = {}
    for message in bag.messages(*type_names):
        channel = message.channel
        read = readers.get(channel.id)
        if read is None:
            read = readers[channel.id] = bag.reader_of(channel)
        yield channel.type_name, read(message), message.log_time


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
