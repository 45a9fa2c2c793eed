"""Crash-tolerant MCAP writer in the ROS 2 profile (``ros2msg`` schemas, ``cdr`` messages).

Messages go into small zstd chunks; the open chunk is closed and handed to the operating
system at least every ``flush_interval`` seconds (``BagWriter.write`` checks on every message,
a recorder also calls :meth:`BagWriter.flush_if_due` from a timer).  A writer killed
without :meth:`BagWriter.close` therefore leaves a file whose every flushed chunk is intact
and whose only loss is the unflushed last ``flush_interval``; it lacks the summary and
footer, which :func:`activeclass_ros.bag.recovery.recover_bag` rewrites
(``activeclass bag recover``).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
from mcap.writer import CompressionType, Writer

from .metadata import package_version
from .schemas import message_definition

DEFAULT_FLUSH_INTERVAL = 0.5  # seconds
DEFAULT_CHUNK_SIZE = 64 * 1024  # bytes of uncompressed messages per chunk, at most


def offered_qos_profiles(*, reliable: bool, transient_local: bool, depth: int) -> str:
    """The ``offered_qos_profiles`` channel metadata of rosbag2 (one keep-last profile, YAML)."""
    zero = "{sec: 0, nsec: 0}"
    return "\n".join([
        "- history: keep_last",
        f"  depth: {depth}",
        f"  reliability: {'reliable' if reliable else 'best_effort'}",
        f"  durability: {'transient_local' if transient_local else 'volatile'}",
        f"  deadline: {zero}",
        f"  lifespan: {zero}",
        "  liveliness: automatic",
        f"  liveliness_lease_duration: {zero}",
        "  avoid_ros_namespace_conventions: false",
    ])


class BagWriter:
    """Writes one MCAP file: metadata records first, then channels and raw CDR messages."""

    def __init__(self, path: str | Path, *, metadata: dict[str, dict[str, str]] | None = None,
                 flush_interval: float = DEFAULT_FLUSH_INTERVAL, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 clock: Callable[[], float] = time.monotonic):
        self.path = Path(path)
        self.flush_interval = flush_interval
        self._clock = clock
        self._file = open(self.path, "wb")
        self._mcap = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._mcap.start(profile=Profile.ROS2, library=f"activeclass_ros {package_version()}")
        for name, data in (metadata or {}).items():
            self._mcap.add_metadata(name, data)
        self._schema_ids: dict[tuple[str, str], int] = {}
        self._sequence: dict[int, int] = {}
        self.message_count = 0
        self._pending = False
        self._closed = False
        self.flush()

    def add_topic(self, topic: str, type_name: str, *, definition: str | None = None,
                  schema_encoding: str = SchemaEncoding.ROS2, message_encoding: str = MessageEncoding.CDR,
                  channel_metadata: dict[str, str] | None = None) -> int:
        """Register a channel; ``definition`` defaults to the installed ``ros2msg`` text of the type."""
        text = message_definition(type_name) if definition is None else definition
        key = (type_name, text)
        if key not in self._schema_ids:
            self._schema_ids[key] = self._mcap.register_schema(type_name, schema_encoding, text.encode())
        channel_id = self._mcap.register_channel(topic, message_encoding, self._schema_ids[key],
                                                 dict(channel_metadata or {}))
        self._sequence[channel_id] = 0
        return channel_id

    def write(self, channel_id: int, data: bytes, log_time: int, publish_time: int | None = None) -> None:
        """Append one serialized message (times in nanoseconds); flushes when the interval is due."""
        self._sequence[channel_id] += 1
        self._mcap.add_message(channel_id, log_time, data, log_time if publish_time is None else publish_time,
                               self._sequence[channel_id])
        self.message_count += 1
        self._pending = True
        self.flush_if_due()

    def flush_if_due(self) -> None:
        """Flush if messages are waiting and ``flush_interval`` has passed since the last flush."""
        if self._pending and self._clock() - self._last_flush >= self.flush_interval:
            self.flush()

    def flush(self) -> None:
        """Close the open chunk and hand everything written so far to the operating system."""
        self._mcap.flush()
        self._last_flush = self._clock()
        self._pending = False

    def close(self) -> None:
        """Write the summary and footer (the file is then complete) and close it."""
        if not self._closed:
            self._closed = True
            self._mcap.finish()
            self._file.close()

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
