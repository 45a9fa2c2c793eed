"""Large synthetic bags for the benchmarks: the episodes of a sample bag repeated.

``repeated_bag(source, target, messages)`` writes ``target`` with the episodes of ``source``
copied (renumbered, shifted in time) until it holds ``messages`` messages.  Each source message
is decoded once; a copy only changes its episode number and re-encodes it.  With ``seconds``
the messages are spread evenly over that many seconds of log time instead (in the same order:
the player's benchmark wants a bag of a known duration).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from activeclass_ros.bag import BagWriter, read_bag


def repeated_bag(source: Path, target: Path, messages: int, seconds: float | None = None) -> int:
    """Repeat the episodes of ``source`` up to ``messages`` messages (over ``seconds`` of log time
    if given); returns how many were written."""
    bag = read_bag(source)
    originals = [(m, bag.decode(m)) for m in bag.messages()]
    span = originals[-1][0].log_time - originals[0][0].log_time + 10**8
    episodes = 1 + max(getattr(d, "episode", 0) for _, d in originals)
    start = originals[0][0].log_time
    gap = None if seconds is None else seconds * 1e9 / max(messages - 1, 1)
    written = copy = 0
    with BagWriter(target, metadata=bag.metadata) as writer:
        ids = {c.id: writer.add_topic(c.topic, c.type_name, definition=c.definition, channel_metadata=c.metadata)
               for c in bag.channels.values()}
        while written < messages:
            for k, (message, value) in enumerate(originals[: messages - written]):
                renumbered = dataclasses.replace(value, episode=value.episode + copy * episodes)
                log_time = message.log_time + copy * span if gap is None else start + round((written + k) * gap)
                writer.write(ids[message.channel.id], bag.encode(renumbered, message.channel.type_name), log_time)
            written += min(len(originals), messages - written)
            copy += 1
    return written
