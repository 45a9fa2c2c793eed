"""Read a bag -- one MCAP file, or a rosbag2 directory of them -- streaming, whatever its state.

:func:`read_bag` opens the file(s) with :func:`~activeclass_ros.bag.mcap_file.open_mcap`: a
finished file is known from its summary alone (topics, counts, metadata: ``bag info`` reads
nothing else), a killed recorder's or a damaged one is scanned, skipping what is corrupt.
:meth:`Bag.messages` then streams the messages in log-time order, merging the chunks of every
file by their time spans, so memory holds only the chunks that overlap in time (one, for a
bag this package wrote).  Whatever could not be read is a :class:`Loss` in :attr:`Bag.losses`,
with the messages per topic and the time span it cost.  Messages are kept serialized;
:meth:`Bag.decode` deserializes them with types built from the bag's own ``ros2msg`` schemas
(rosbags), so a bag is read by what it says it contains, not by the definitions installed today.

A rosbag2 directory is read through its ``metadata.yaml`` (``relative_file_paths``, split
bags included); a directory without one (a rosbag2 recorder that was killed) by its ``.mcap``
files in name order (``run_2`` before ``run_10``).
"""

from __future__ import annotations

import heapq
import re
from bisect import bisect_right
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from operator import itemgetter
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, NamedTuple

import yaml
from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
from .cdr import CdrError, record_decoder
from .errors import BagError
from .mcap_file import McapFile, McapFormatError, Segment, SegmentError, chunk_message_counts, open_mcap
from .metadata import RUN_RECORD, RunMetadata
from .schemas import SchemaError, definition_problem, message_definition

#: The rosbag2 directory's description of its files.
ROSBAG2_METADATA_FILE = "metadata.yaml"


@dataclass(frozen=True)
class BagChannel:
    """A topic of the bag with its schema (one per topic and definition, across split files)."""

    id: int
    topic: str
    type_name: str
    schema_encoding: str
    definition: str
    message_encoding: str
    metadata: dict[str, str]


class BagMessage(NamedTuple):
    """One serialized message; times are nanoseconds."""

    channel: BagChannel
    log_time: int
    publish_time: int
    data: bytes

    @property
    def topic(self) -> str:
        return self.channel.topic


@dataclass(frozen=True)
class Loss:
    """Part of a bag that could not be read, and what it held as far as the file still tells."""

    kind: str                        # "corrupt" (later data kept), "truncated" (the file ends) or
                                     # "appended" (bytes after the end of a finished file: no loss)
    file: Path
    offset: int
    length: int
    reason: str
    messages: dict[str, int] | None  # lost messages per topic; None when the file no longer says
    start_ns: int | None = None
    end_ns: int | None = None

    @property
    def lost_data(self) -> bool:
        """Whether messages were lost: some counted, or unknown ones in bytes that were not read
        (not a missing or cut summary, which repeats what the data section holds, nor appended bytes)."""
        return bool(self.messages) or (self.messages is None and self.length > 0)

    def describe(self) -> str:
        if self.messages is None:
            what = "an unknown number of messages"
        elif not self.messages:
            what = "no messages"
        else:
            what = ", ".join(f"{n} on {topic}" for topic, n in sorted(self.messages.items()))
        span = "" if self.start_ns is None else f" between log times {self.start_ns} and {self.end_ns} ns"
        where = f"{self.file.name} bytes {self.offset}-{self.offset + self.length}"
        return f"{self.kind}: {where} ({self.reason}): lost {what}{span}"

    def to_json(self) -> dict[str, Any]:
        return {"kind": self.kind, "file": str(self.file), "offset": self.offset, "length": self.length,
                "reason": self.reason, "messages": self.messages, "start_ns": self.start_ns,
                "end_ns": self.end_ns}


@dataclass
class Bag:
    """A bag opened by :func:`read_bag`: its topics and metadata; messages on demand."""

    path: Path
    files: list[McapFile] = field(default_factory=list)
    library: str = ""
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    channels: dict[int, BagChannel] = field(default_factory=dict)
    losses: list[Loss] = field(default_factory=list)   # grows when messages() meets a bad chunk
    _channel_of: dict[tuple[int, int], BagChannel] = field(default_factory=dict)
    _reported: set[tuple[int, int]] = field(default_factory=set)

    @property
    def complete(self) -> bool:
        """Every file was finished by its writer and nothing found so far is damaged."""
        return all(f.has_footer for f in self.files) and not self.losses

    @property
    def lost_data(self) -> bool:
        """Whether any message found so far could not be read (see :attr:`Loss.lost_data`)."""
        return any(loss.lost_data for loss in self.losses)

    @property
    def damage(self) -> str:
        """What is wrong with the bag, one line ("" when nothing is)."""
        return "; ".join(loss.describe() for loss in self.losses)

    @property
    def truncated(self) -> bool:
        return any(loss.kind == "truncated" for loss in self.losses)

    @property
    def run(self) -> RunMetadata:
        """The run metadata; :class:`BagError` if the bag was not recorded by activeclass."""
        if RUN_RECORD not in self.metadata:
            raise BagError(f"{self.path}: no {RUN_RECORD!r} metadata record: not recorded by activeclass "
                           "(`activeclass bag info` shows what it holds)")
        return RunMetadata.from_record(self.metadata[RUN_RECORD], str(self.path))

    def topic_counts(self) -> dict[str, int]:
        """Messages per topic as the bag records them (its summary, or what the scan found)."""
        counts = {c.topic: 0 for c in self.channels.values()}
        for index, file in enumerate(self.files):
            per_channel = file.statistics if file.statistics is not None else _segment_counts(file.segments)
            for channel_id, n in per_channel.items():
                channel = self._channel(index, channel_id)
                if channel is not None:
                    counts[channel.topic] += n
        return counts

    def time_span(self) -> tuple[int, int] | None:
        """``(first, last)`` log time in nanoseconds, None for a bag without messages."""
        segments = [s for f in self.files for s in f.segments if s.counts or f.from_summary]
        if not segments:
            return None
        return min(s.start_time for s in segments), max(s.end_time for s in segments)

    def messages(self, *type_names: str) -> Iterator[BagMessage]:
        """The messages (of channels carrying ``type_names``, default all) in log-time order, streamed.

        A chunk that turns out corrupt is skipped and added to :attr:`losses`.
        """
        wanted = set(type_names)
        segments = sorted(((s.start_time, i, s.offset, s) for i, f in enumerate(self.files) for s in f.segments),
                          key=itemgetter(0, 1, 2))
        starts = [t for t, *_ in segments] + [float("inf")]
        heap: list[tuple[int, int, list, list, int]] = []  # (next time, serial, times, rows, position)
        following = 0
        while True:
            while following < len(segments) and (not heap or starts[following] <= heap[0][0]):
                _, index, _, segment = segments[following]
                following += 1
                rows = self._rows(index, segment, wanted)
                if rows:
                    rows.sort(key=itemgetter(0))
                    times = [r[0] for r in rows]
                    heapq.heappush(heap, (times[0], following, times, rows, 0))
            if not heap:
                return
            _, serial, times, rows, position = heapq.heappop(heap)
            bound = min(starts[following], heap[0][0] if heap else float("inf"))
            stop = max(position + 1, bisect_right(times, bound, position))
            for log_time, channel, publish_time, data in rows[position:stop]:
                yield BagMessage(channel, log_time, publish_time, data)
            if stop < len(rows):
                heapq.heappush(heap, (times[stop], serial, times, rows, stop))

    def of_type(self, type_name: str) -> list[BagMessage]:
        """The messages of ``type_name`` (``pkg/msg/Type``) as a list, in log-time order (small bags)."""
        return list(self.messages(type_name))

    def _rows(self, index: int, segment: Segment, wanted: set[str]) -> list[tuple[int, BagChannel, int, bytes]]:
        file = self.files[index]
        try:
            raw = file.segment_messages(segment)
        except SegmentError as err:
            self._lose(index, segment, str(err))
            return []
        rows, orphans = [], 0
        for log_time, channel_id, publish_time, data in raw:
            channel = self._channel(index, channel_id)
            if channel is None:
                orphans += 1
            elif not wanted or channel.type_name in wanted:
                rows.append((log_time, channel, publish_time, data))
        if orphans and (index, segment.offset) not in self._reported:
            self._reported.add((index, segment.offset))
            self.losses.append(Loss("corrupt", file.path, segment.offset, segment.length,
                                    "messages of channels defined only in a lost chunk",
                                    {"(unknown topic)": orphans}, segment.start_time, segment.end_time))
        return rows

    def _lose(self, index: int, segment: Segment, reason: str) -> None:
        if (index, segment.offset) in self._reported:
            return
        self._reported.add((index, segment.offset))
        file = self.files[index]
        counts = chunk_message_counts(file, segment)
        self.losses.append(Loss("corrupt", file.path, segment.offset, segment.length, reason,
                                self._topics(index, counts) if counts else None,
                                segment.start_time, segment.end_time))

    def _channel(self, index: int, channel_id: int) -> BagChannel | None:
        channel = self._channel_of.get((index, channel_id))
        if channel is None and channel_id in self.files[index].channels:  # defined inside a chunk just read
            self._register(index, self.files[index].channels[channel_id])
            channel = self._channel_of[(index, channel_id)]
        return channel

    def _register(self, index: int, record) -> None:
        schema = self.files[index].schemas.get(record.schema_id)
        key = (record.topic, schema.name if schema else "", schema.encoding if schema else "",
               schema.data.decode() if schema else "", record.message_encoding)
        channel = next((c for c in self.channels.values()
                        if (c.topic, c.type_name, c.schema_encoding, c.definition, c.message_encoding) == key), None)
        if channel is None:
            channel = BagChannel(len(self.channels) + 1, key[0], key[1], key[2], key[3], key[4], dict(record.metadata))
            self.channels[channel.id] = channel
        self._channel_of[(index, record.id)] = channel

    def _topics(self, index: int, counts: dict[int, int]) -> dict[str, int]:
        out: dict[str, int] = {}
        for channel_id, n in counts.items():
            channel = self._channel(index, channel_id)
            topic = channel.topic if channel is not None else f"(channel {channel_id})"
            out[topic] = out.get(topic, 0) + n
        return out

    def foreign_topics(self) -> dict[str, str]:
        """The topics this package cannot decode, with why (:func:`foreign_reason`): the tools pass
        over their messages (``bag recover`` copies them as they are)."""
        out: dict[str, str] = {}
        for channel in self.channels.values():
            reason = foreign_reason(channel)
            if reason:
                out.setdefault(channel.topic, reason)
        return out

    def foreign_note(self) -> str:
        """One line naming the foreign topics and their messages ("" when there are none)."""
        foreign = self.foreign_topics()
        if not foreign:
            return ""
        counts = self.topic_counts()
        total = sum(counts.get(topic, 0) for topic in foreign)
        named = "; ".join(f"{topic} ({counts.get(topic, 0)} messages: {why})" for topic, why in foreign.items())
        return f"passed over {total} messages on {len(foreign)} foreign topic(s): {named}"

    def require(self, type_names: Iterable[str], purpose: str) -> None:
        """:class:`BagError` unless every type has messages whose definition this version reads."""
        type_names = list(type_names)
        self.require_definitions(type_names, purpose)
        counts = self.topic_counts()
        for type_name in type_names:
            topics = [c.topic for c in self.channels.values() if c.type_name == type_name]
            if not any(counts[t] for t in topics):
                raise BagError(f"{self.path}: topic {topics[0]} has no messages ({purpose} needs them)")

    def require_definitions(self, type_names: Iterable[str], purpose: str) -> None:
        """:class:`BagError` unless every type has a topic recorded with the installed definition
        (or with it less its last field ``signature``, as before signing: such a message decodes by
        its own schema; :mod:`.unsigned` makes its bytes the installed type's)."""
        for type_name in type_names:
            channels = [c for c in self.channels.values() if c.type_name == type_name]
            if not channels:
                have = ", ".join(f"{c.topic} ({c.type_name})" for c in self.channels.values()) or "no topics"
                raise BagError(f"{self.path}: no {type_name} topic ({purpose} needs it); the bag has {have}")
            for channel in channels:
                self._check_definition(channel)

    def _check_definition(self, channel: BagChannel) -> None:
        if channel.message_encoding != MessageEncoding.CDR or channel.schema_encoding != SchemaEncoding.ROS2:
            raise BagError(f"{self.path}: {channel.topic} is {channel.message_encoding!r} with "
                           f"{channel.schema_encoding!r} schemas; expected cdr with ros2msg")
        try:
            installed = _parsed_types(message_definition(channel.type_name), channel.type_name)
        except SchemaError as err:
            raise BagError(f"{self.path}: {err}") from None
        recorded = self._types_of(channel)
        if channel.type_name in recorded:
            installed = before_signing(installed, channel.type_name, recorded)
        for type_name, fields in installed.items():
            if recorded.get(type_name) != fields:
                version = self.metadata.get(RUN_RECORD, {}).get("package_version", "an unknown version")
                raise BagError(f"{self.path}: {channel.topic} was recorded with another definition of "
                               f"{type_name} (activeclass_ros {version}); this version cannot read it")

    def _types_of(self, channel: BagChannel) -> dict[str, Any]:
        from rosbags.typesys.base import TypesysError

        try:
            return _parsed_types(channel.definition, channel.type_name)
        except (TypesysError, ValueError) as err:
            raise BagError(f"{self.path}: unreadable schema of {channel.topic}: {err}") from None

    @cached_property
    def _typestore(self):
        """The types of every channel that is not foreign (those are never decoded)."""
        return _typestore_for(tuple(sorted({(c.type_name, c.definition) for c in self.channels.values()
                                            if not foreign_reason(c)})))

    def encode(self, value: Any, type_name: str) -> bytes:
        """CDR bytes of a decoded (possibly modified) message, by the bag's definition of its type."""
        return bytes(self._typestore.serialize_cdr(value, type_name))

    def reader_of(self, channel: BagChannel) -> Callable[[BagMessage], Any]:
        """A fast, read-only decoder of ``channel``'s messages: records with the fields of its
        recorded definition (:mod:`.cdr`); :meth:`decode` where that module cannot (or for a
        foreign channel, whose messages it refuses alike)."""
        fast = None if foreign_reason(channel) else record_decoder(channel.type_name, channel.definition)
        if fast is None:
            return self.decode

        def read(message: BagMessage) -> Any:
            if message.data[1:2] == b"\x00":  # big-endian CDR: rosbags reads it
                return self.decode(message)
            try:
                return fast(message.data)
            except CdrError as err:
                raise BagError(f"{self.path}: cannot decode a {channel.type_name} message on "
                               f"{channel.topic}: {err}") from None

        return read

    def decode(self, message: BagMessage) -> Any:
        """The message as an object with the fields of its recorded definition."""
        try:
            return self._typestore.deserialize_cdr(message.data, message.channel.type_name)
        except Exception as err:  # noqa: BLE001 - rosbags raises several kinds on bad bytes
            raise BagError(f"{self.path}: cannot decode a {message.channel.type_name} message on "
                           f"{message.topic}: {err}") from None


def foreign_reason(channel: BagChannel) -> str:
    """Why this package cannot decode the channel's messages ("" when it can): not ``cdr`` with a
    ``ros2msg`` schema (protobuf, JSON, no schema), or a ``ros2msg`` schema that does not parse or
    lacks a type it uses."""
    if not channel.schema_encoding:
        return f"{channel.message_encoding or 'unknown'} messages without a schema"
    if channel.message_encoding != MessageEncoding.CDR or channel.schema_encoding != SchemaEncoding.ROS2:
        return f"{channel.message_encoding} messages with a {channel.schema_encoding} schema"
    return definition_problem(channel.type_name, channel.definition)


def before_signing(installed: dict[str, Any], type_name: str, recorded: dict[str, Any]) -> dict[str, Any]:
    """The installed types of ``type_name`` as they were before signing (``docs/recording.md``): its
    last field ``signature`` and the ``Signature`` type dropped, when ``recorded`` has neither."""
    consts, fields = installed[type_name]
    if not fields or fields[-1][0] != "signature" or any(name == "signature" for name, _ in recorded[type_name][1]):
        return installed
    signature_type = fields[-1][1][1]
    return {**{t: v for t, v in installed.items() if t != signature_type}, type_name: (consts, fields[:-1])}


@lru_cache(maxsize=64)
def _parsed_types(definition: str, type_name: str) -> dict[str, Any]:
    from rosbags.typesys.msg import get_types_from_msg  # rosbags only to decode: `bag info` starts faster

    return get_types_from_msg(definition, type_name)


@lru_cache(maxsize=16)
def _typestore_for(definitions: tuple[tuple[str, str], ...]):
    """A rosbags type store of these ``(type name, ros2msg definition)`` pairs (shared by bags)."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.EMPTY)
    for type_name, definition in definitions:
        store.register(_parsed_types(definition, type_name))
    return store


def _segment_counts(segments: list[Segment]) -> dict[int, int]:
    out: dict[int, int] = {}
    for segment in segments:
        for channel_id, n in segment.counts.items():
            out[channel_id] = out.get(channel_id, 0) + n
    return out


def bag_files(path: Path) -> list[Path]:
    """The MCAP files of a bag: the file itself, or a rosbag2 directory's (split) files in order."""
    if not path.exists():
        raise BagError(f"{path}: no such file or directory")
    if not path.is_dir():
        return [path]
    described = path / ROSBAG2_METADATA_FILE
    if described.is_file():
        try:
            info = yaml.safe_load(described.read_text())["rosbag2_bagfile_information"]
            names = list(info["relative_file_paths"])
            storage = info.get("storage_identifier", "mcap")
        except (yaml.YAMLError, KeyError, TypeError) as err:
            raise BagError(f"{described}: not a rosbag2 metadata file ({type(err).__name__}: {err})") from None
        if storage != "mcap":
            raise BagError(f"{path}: a rosbag2 bag in {storage!r} storage; only mcap is read "
                           "(`ros2 bag convert` it to mcap)")
        files = [path / name for name in names]
        missing = [str(f) for f in files if not f.is_file()]
        if missing:
            raise BagError(f"{path}: {ROSBAG2_METADATA_FILE} lists files that are not there: {', '.join(missing)}")
        return files
    files = sorted(path.glob("*.mcap"), key=lambda f: [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", f.name)])
    if not files:
        raise BagError(f"{path}: a directory with neither {ROSBAG2_METADATA_FILE} nor .mcap files, not a bag")
    return files


def read_bag(path: str | Path) -> Bag:
    """Open a bag (an .mcap file or a rosbag2 directory); :class:`BagError` if it is not one.

    Damage does not fail: it is listed in :attr:`Bag.losses` and costs only what is damaged.
    """
    path = Path(path)
    bag = Bag(path)
    for index, file_path in enumerate(bag_files(path)):
        try:
            file = open_mcap(file_path)
        except McapFormatError as err:
            raise BagError(f"{file_path}: {err}") from None
        if file.profile != Profile.ROS2:
            file.close()
            raise BagError(f"{file_path}: MCAP profile {file.profile!r}, expected 'ros2' (a ROS 2 bag)")
        bag.files.append(file)
        bag.library = bag.library or file.library
        for name, values in file.metadata:
            bag.metadata.setdefault(name, values)
        for record in file.channels.values():
            bag._register(index, record)
        for damage in file.damage:
            bag.losses.append(Loss(damage.kind, file.path, damage.offset, damage.length, damage.reason,
                                   None if damage.counts is None else bag._topics(index, damage.counts),
                                   damage.start_time, damage.end_time))
    return bag
