"""Crash-tolerant MCAP writer in the ROS 2 profile (``ros2msg`` schemas, ``cdr`` messages).

Messages go into small zstd chunks; the open chunk is closed and handed to the operating
system at least every ``flush_interval`` seconds (``BagWriter.write`` checks on every message,
a recorder also calls :meth:`BagWriter.flush_if_due` from a timer).  A writer killed
without :meth:`BagWriter.close` therefore leaves a file whose every flushed chunk is intact
and whose only loss is the unflushed last ``flush_interval``; it lacks the summary and
footer, which :func:`activeclass_ros.bag.recovery.recover_bag` rewrites
(``activeclass bag recover``).

What rosbag2 writes, a bag written here carries too: the ``rosbag2`` metadata record with
``ROS_DISTRO``, each channel's ``offered_qos_profiles`` and ``topic_type_hash`` (the RIHS01
hash rosidl generates for the type, computed from the channel's own definition), and messages
in log-time order (:meth:`BagWriter.write` refuses one older than the last).
:class:`Rosbag2Writer` writes the rosbag2 directory form: ``metadata.yaml`` and one or more
``<name>_<i>.mcap`` files (split at ``max_file_size`` bytes, like ``ros2 bag record -b``).
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Callable

import yaml
from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
from mcap.writer import CompressionType, Writer

from .metadata import ROSBAG2_RECORD, package_version, ros_distro
from .schemas import definition_problem, message_definition, type_hash

DEFAULT_FLUSH_INTERVAL = 0.5  # seconds
DEFAULT_CHUNK_SIZE = 64 * 1024  # bytes of uncompressed messages per chunk, at most


def offered_qos_profiles(*, reliable: bool, transient_local: bool, depth: int, keep_all: bool = False) -> str:
    """The ``offered_qos_profiles`` channel metadata of rosbag2 (one keep-last or keep-all profile, YAML)."""
    zero = "{sec: 0, nsec: 0}"
    return "\n".join([
        f"- history: {'keep_all' if keep_all else 'keep_last'}",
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
        records = {ROSBAG2_RECORD: {"ROS_DISTRO": ros_distro()}, **(metadata or {})}
        for name, data in records.items():
            self._mcap.add_metadata(name, data)
        self._schema_ids: dict[tuple[str, str], int] = {}
        self._sequence: dict[int, int] = {}
        self.message_count = 0
        self.last_log_time = 0
        self.first_log_time: int | None = None
        self.counts: dict[int, int] = {}
        self._pending = False
        self._closed = False
        self.unhashed: dict[str, str] = {}  # topic -> why it has no topic_type_hash
        self.flush()

    def add_topic(self, topic: str, type_name: str, *, definition: str | None = None,
                  schema_encoding: str = SchemaEncoding.ROS2, message_encoding: str = MessageEncoding.CDR,
                  channel_metadata: dict[str, str] | None = None) -> int:
        """Register a channel; ``definition`` defaults to the installed ``ros2msg`` text of the type.

        The channel metadata gains ``topic_type_hash`` unless it has one, the schema is not ros2msg
        or the hash cannot be computed from it (a definition lacking a type it uses: such a channel
        is written without a hash and named in :attr:`unhashed`).  ``type_name`` "" with
        ``schema_encoding`` "" is a channel without a schema (MCAP schema id 0).
        """
        text = message_definition(type_name) if definition is None else definition
        key = (type_name, text)
        if not type_name and not schema_encoding:
            self._schema_ids[key] = 0
        elif key not in self._schema_ids:
            self._schema_ids[key] = self._mcap.register_schema(type_name, schema_encoding, text.encode())
        channel_metadata = dict(channel_metadata or {})
        if schema_encoding == SchemaEncoding.ROS2 and "topic_type_hash" not in channel_metadata:
            problem = definition_problem(type_name, text)
            if problem:
                self.unhashed[topic] = problem
            else:
                channel_metadata["topic_type_hash"] = type_hash(type_name, text)
        channel_id = self._mcap.register_channel(topic, message_encoding, self._schema_ids[key], channel_metadata)
        self._sequence[channel_id] = 0
        self.counts[channel_id] = 0
        return channel_id

    def write(self, channel_id: int, data: bytes, log_time: int, publish_time: int | None = None) -> None:
        """Append one serialized message (times in nanoseconds); flushes when the interval is due.

        Messages must come in log-time order (ValueError otherwise), so the file is in that order.
        """
        if log_time < self.last_log_time:
            raise ValueError(f"{self.path}: message at log time {log_time} ns after one at {self.last_log_time} ns: "
                             "messages must be written in log-time order")
        self.last_log_time = log_time
        if self.first_log_time is None:
            self.first_log_time = log_time
        self.counts[channel_id] += 1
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

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record written now (after the messages so far), e.g. what a recovery lost."""
        self._mcap.add_metadata(name, data)

    def abandon(self) -> None:
        """Close the file without finishing it (writing failed: the disk is full); what was flushed
        stays, for ``activeclass bag recover``."""
        self._closed = True
        try:
            self._file.close()
        except OSError:
            pass  # the buffered rest could not be written either: it is lost, the file keeps the flushed part

    @property
    def size(self) -> int:
        """Bytes written to the file so far."""
        return self._file.tell()

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Rosbag2Writer:
    """A rosbag2 directory: ``<dir>/<dir name>_<i>.mcap`` files and, on :meth:`close`, ``metadata.yaml``.

    Same interface as :class:`BagWriter`; with ``max_file_size`` > 0 a new file is started once
    the current one holds that many bytes (every file has all topics and the metadata records).
    """

    def __init__(self, path: str | Path, *, metadata: dict[str, dict[str, str]] | None = None,
                 max_file_size: int = 0, file_stem: str | None = None, **writer_options):
        self.path = Path(path)
        self.file_stem = file_stem or self.path.name   # another when writing into a temporary directory
        self.path.mkdir(parents=False, exist_ok=True)
        self.max_file_size = max_file_size
        self._metadata = metadata
        self._options = writer_options
        self._topics: list[tuple[str, str, dict]] = []       # (topic, type name, add_topic options)
        self._channels: list[int] = []                       # channel id in the current file, per topic
        self._done: list[dict] = []                          # the finished files' entries of metadata.yaml
        self.counts: dict[int, int] = {}
        self.unhashed: dict[str, str] = {}  # topic -> why it has no topic_type_hash
        self.message_count = 0
        self._writer = self._open_file()

    def _open_file(self) -> BagWriter:
        writer = BagWriter(self.path / f"{self.file_stem}_{len(self._done)}.mcap", metadata=self._metadata,
                           **self._options)
        self._channels = [writer.add_topic(topic, type_name, **options) for topic, type_name, options in self._topics]
        return writer

    def add_topic(self, topic: str, type_name: str, **options) -> int:
        """Register a topic in every file; the id to :meth:`write` it with."""
        self._topics.append((topic, type_name, options))
        self._channels.append(self._writer.add_topic(topic, type_name, **options))
        self.unhashed.update(self._writer.unhashed)
        self.counts[len(self._topics)] = 0
        return len(self._topics)

    def write(self, topic_id: int, data: bytes, log_time: int, publish_time: int | None = None) -> None:
        if self.max_file_size and self._writer.message_count and self._writer.size >= self.max_file_size:
            self._finish_file()
            last = self._writer.last_log_time
            self._writer = self._open_file()
            self._writer.last_log_time = last
        self._writer.write(self._channels[topic_id - 1], data, log_time, publish_time)
        self.counts[topic_id] += 1
        self.message_count += 1

    def flush_if_due(self) -> None:
        self._writer.flush_if_due()

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._writer.add_metadata(name, data)

    def abandon(self) -> None:
        """Close the current file unfinished, and write no ``metadata.yaml`` (see :meth:`BagWriter.abandon`)."""
        self._writer.abandon()

    def flush(self) -> None:
        self._writer.flush()

    def _finish_file(self) -> None:
        writer = self._writer
        writer.close()
        start = writer.first_log_time or 0
        self._done.append({"path": writer.path.name, "starting_time": {"nanoseconds_since_epoch": start},
                           "duration": {"nanoseconds": writer.last_log_time - start},
                           "message_count": writer.message_count})

    def close(self) -> None:
        """Finish the last file and write ``metadata.yaml`` (atomically: temporary file, rename)."""
        if self._writer is None:
            return
        self._finish_file()
        self._writer = None
        started = [f["starting_time"]["nanoseconds_since_epoch"] for f in self._done if f["message_count"]]
        ends = [f["starting_time"]["nanoseconds_since_epoch"] + f["duration"]["nanoseconds"]
                for f in self._done if f["message_count"]]
        start = min(started, default=0)
        topics = []
        for index, (topic, type_name, options) in enumerate(self._topics, start=1):
            definition = options.get("definition")
            definition = message_definition(type_name) if definition is None else definition
            channel_metadata = options.get("channel_metadata") or {}
            ros2msg = options.get("schema_encoding", SchemaEncoding.ROS2) == SchemaEncoding.ROS2
            topics.append({"topic_metadata": {
                "name": topic, "type": type_name, "serialization_format": options.get("message_encoding", "cdr"),
                "offered_qos_profiles": yaml.safe_load(channel_metadata.get("offered_qos_profiles", "")) or [],
                "type_description_hash": channel_metadata.get("topic_type_hash")
                or ("" if not ros2msg or definition_problem(type_name, definition) else type_hash(type_name, definition)),
            }, "message_count": self.counts[index]})
        info = {"rosbag2_bagfile_information": {
            "version": 9, "storage_identifier": "mcap",
            "duration": {"nanoseconds": max(ends, default=0) - start},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": self.message_count, "topics_with_message_count": topics,
            "compression_format": "", "compression_mode": "",
            "relative_file_paths": [f["path"] for f in self._done], "files": self._done,
            "custom_data": {}, "ros_distro": ros_distro(),
        }}
        target = self.path / "metadata.yaml"
        temporary = target.with_name(f".{target.name}.tmp")
        temporary.write_text(yaml.safe_dump(info, sort_keys=False))
        os.replace(temporary, target)

    def __enter__(self) -> "Rosbag2Writer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def is_directory_form(path: str | Path) -> bool:
    """Whether a bag written to ``path`` is a rosbag2 directory (any name not ending in ``.mcap``)."""
    return Path(path).suffix != ".mcap"


def open_writer(path: str | Path, *, directory: bool | None = None, max_file_size: int = 0,
                file_stem: str | None = None, **options) -> BagWriter | Rosbag2Writer:
    """A :class:`BagWriter`, or with ``directory`` a :class:`Rosbag2Writer` (default: by the name,
    :func:`is_directory_form`)."""
    path = Path(path)
    if not (is_directory_form(path) if directory is None else directory):
        if max_file_size:
            raise ValueError(f"{path}: splitting (max_file_size) needs the rosbag2 directory form (no .mcap suffix)")
        return BagWriter(path, **options)
    return Rosbag2Writer(path, max_file_size=max_file_size, file_stem=file_stem, **options)
