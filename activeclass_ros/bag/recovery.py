"""Inspect a bag, and make a truncated one (a killed recorder's) complete again.

:func:`recover_bag` copies everything :func:`~activeclass_ros.bag.reader.read_bag` can read
(metadata, schemas, channels and every message of the intact chunks) into a new, finished
MCAP file that rosbags, ``ros2 bag`` and Foxglove open like any other.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .errors import BagError
from .reader import Bag, read_bag
from .writer import BagWriter


@dataclass(frozen=True)
class Recovery:
    """What :func:`recover_bag` wrote."""

    source: Path
    output: Path
    messages: int
    damage: str  # what was wrong with the source ("" if it was complete)


def default_recovery_path(source: Path) -> Path:
    """``run.mcap`` -> ``run.recovered.mcap``."""
    return source.with_name(f"{source.stem}.recovered{source.suffix or '.mcap'}")


def recover_bag(source: str | Path, output: str | Path | None = None) -> Recovery:
    """Rewrite the readable part of ``source`` as a complete bag at ``output``."""
    source = Path(source)
    output = default_recovery_path(source) if output is None else Path(output)
    if output.resolve() == source.resolve():
        raise BagError(f"{output}: the recovered bag must not overwrite its source")
    bag = read_bag(source)
    with BagWriter(output, metadata=bag.metadata, flush_interval=float("inf")) as writer:
        channel_ids = {
            channel.id: writer.add_topic(channel.topic, channel.type_name, definition=channel.definition,
                                         schema_encoding=channel.schema_encoding,
                                         message_encoding=channel.message_encoding,
                                         channel_metadata=channel.metadata)
            for channel in bag.channels.values()
        }
        for message in bag.messages:
            writer.write(channel_ids[message.channel.id], message.data, message.log_time, message.publish_time)
    return Recovery(source, output, len(bag.messages), bag.damage)


def bag_summary(bag: Bag) -> dict:
    """A JSON-able description: state, duration, topics with counts, and the run metadata."""
    times = [m.log_time for m in bag.messages]
    counts = bag.topic_counts()
    topics = [{"topic": c.topic, "type": c.type_name, "messages": counts[c.topic]} for c in bag.channels.values()]
    return {
        "path": str(bag.path),
        "complete": bag.complete,
        "damage": bag.damage,
        "library": bag.library,
        "messages": len(bag.messages),
        "start_ns": min(times) if times else None,
        "duration_s": (max(times) - min(times)) / 1e9 if times else 0.0,
        "topics": topics,
        "metadata": bag.metadata,
    }
