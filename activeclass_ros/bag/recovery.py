"""Inspect a bag, and rewrite a damaged or unfinished one as a complete bag.

:func:`bag_summary` describes a bag from its summary (``bag info``), or from a scan when it has
none; ``verify`` reads every chunk as well, which is the only way to find a corrupt chunk in a
file whose summary is intact.  :func:`recover_bag` streams everything readable (metadata,
schemas, channels, every message of every intact chunk, in log-time order) into a new,
finished bag that rosbags, ``ros2 bag`` and Foxglove open like any other; what could not be
read is listed in the result and in the new bag's ``activeclass_recovery`` metadata record.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from ..files.outputs import PARTIAL_SUFFIX
from .errors import BagError
from .reader import Bag, Loss
from .writer import open_writer

#: Metadata record of a recovered bag: its source, whether data was lost, and the losses (JSON).
RECOVERY_RECORD = "activeclass_recovery"


@dataclass(frozen=True)
class Recovery:
    """What :func:`recover_bag` wrote."""

    source: Path
    output: Path
    messages: int
    losses: tuple[Loss, ...]   # what the source lacked or could not give
    unhashed: dict[str, str]   # topics copied without a topic_type_hash, and why

    @property
    def lost_data(self) -> bool:
        """Whether messages of the source were lost (:attr:`Loss.lost_data`; not a missing summary or footer)."""
        return any(loss.lost_data for loss in self.losses)


def default_recovery_path(source: Path) -> Path:
    """``run.mcap`` (or a killed recorder's ``run.mcap.partial``) -> ``run.recovered.mcap``; a rosbag2
    directory ``run`` (or ``run.partial``) -> ``run.recovered``."""
    name = source.name.removesuffix(PARTIAL_SUFFIX)
    if source.is_dir():
        return source.with_name(f"{name}.recovered")
    stem = name.removesuffix(".mcap")
    return source.with_name(f"{stem}.recovered.mcap")


def recover_bag(bag: Bag, output: str | Path, file_stem: str | None = None) -> Recovery:
    """Write the readable part of ``bag`` as a complete bag at ``output`` (``.mcap``: one file,
    else a rosbag2 directory whose files are named ``<file_stem>_<i>.mcap``, default its name);
    :class:`BagError` if nothing is readable."""
    output = Path(output)
    with open_writer(output, metadata=bag.metadata, flush_interval=float("inf"), file_stem=file_stem) as writer:
        channel_ids = {
            channel.id: writer.add_topic(channel.topic, channel.type_name, definition=channel.definition,
                                         schema_encoding=channel.schema_encoding,
                                         message_encoding=channel.message_encoding,
                                         channel_metadata=channel.metadata)
            for channel in bag.channels.values()
        }
        written = 0
        for message in bag.messages():
            writer.write(channel_ids[message.channel.id], message.data, message.log_time, message.publish_time)
            written += 1
        if not written:
            raise BagError(f"{bag.path}: nothing to recover: no readable messages"
                           + (f" ({bag.damage})" if bag.damage else ""))
        losses = tuple(bag.losses)
        writer.add_metadata(RECOVERY_RECORD, {
            "source": str(bag.path), "messages": str(written),
            "lost_data": json.dumps(any(loss.lost_data for loss in losses)),
            "losses": json.dumps([loss.to_json() for loss in losses]),
        })
        unhashed = dict(writer.unhashed)
    return Recovery(bag.path, output, written, losses, unhashed)


def bag_summary(bag: Bag, verify: bool = False) -> dict:
    """A JSON-able description: state, duration, topics with counts, losses and the run metadata.

    Counts are what the bag records (its summary), or with ``verify`` what could be read.
    """
    if verify:
        counts = {c.topic: 0 for c in bag.channels.values()}
        for message in bag.messages():
            counts[message.topic] += 1
    else:
        counts = bag.topic_counts()
    span = bag.time_span()
    foreign = bag.foreign_topics()
    topics = {}
    for channel in bag.channels.values():
        topics.setdefault(channel.topic, {"topic": channel.topic, "type": channel.type_name,
                                          "messages": counts[channel.topic],
                                          "type_hash": channel.metadata.get("topic_type_hash", ""),
                                          "foreign": foreign.get(channel.topic, "")})
    return {
        "path": str(bag.path),
        "files": [str(f.path) for f in bag.files],
        "complete": bag.complete,
        "lost_data": bag.lost_data,
        "verified": verify,
        "from_summary": all(f.from_summary for f in bag.files),
        "damage": bag.damage,
        "losses": [loss.to_json() for loss in bag.losses],
        "library": bag.library,
        "messages": sum(t["messages"] for t in topics.values()),
        "start_ns": span[0] if span else None,
        "duration_s": (span[1] - span[0]) / 1e9 if span else 0.0,
        "topics": list(topics.values()),
        "metadata": bag.metadata,
    }
