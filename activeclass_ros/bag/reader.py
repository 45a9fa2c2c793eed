"""Read an MCAP bag record by record, tolerating a truncated tail.

:func:`read_bag` streams the file from the start, so it needs no summary section: a bag
whose recorder was killed reads up to its last intact chunk, and :attr:`Bag.complete` /
:attr:`Bag.damage` say what was cut.  Messages are kept serialized; :meth:`Bag.decode`
deserializes them with types built from the bag's own ``ros2msg`` schemas (rosbags), so a
bag is read by what it says it contains, not by the definitions installed today.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from pathlib import Path
from typing import Any, Iterable

from mcap.exceptions import InvalidMagic, McapError
from mcap.records import Channel, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.base import TypesysError
from rosbags.typesys.msg import get_types_from_msg

from .errors import BagError
from .metadata import RUN_RECORD, RunMetadata
from .schemas import SchemaError, message_definition


@dataclass(frozen=True)
class BagChannel:
    """A topic of the bag with its schema."""

    id: int
    topic: str
    type_name: str
    schema_encoding: str
    definition: str
    message_encoding: str
    metadata: dict[str, str]


@dataclass(frozen=True)
class BagMessage:
    """One serialized message; times are nanoseconds."""

    channel: BagChannel
    log_time: int
    publish_time: int
    data: bytes

    @property
    def topic(self) -> str:
        return self.channel.topic


@dataclass
class Bag:
    """Everything :func:`read_bag` found in a file, in file order."""

    path: Path
    library: str = ""
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    channels: dict[int, BagChannel] = field(default_factory=dict)
    messages: list[BagMessage] = field(default_factory=list)
    complete: bool = False          # the footer was read: the writer finished the file
    damage: str = ""                # why reading stopped early ("" when complete)

    @property
    def run(self) -> RunMetadata:
        """The run metadata; :class:`BagError` if the bag was not recorded by activeclass."""
        if RUN_RECORD not in self.metadata:
            raise BagError(f"{self.path}: no {RUN_RECORD!r} metadata record: not recorded by activeclass "
                           "(`activeclass bag info` shows what it holds)")
        return RunMetadata.from_record(self.metadata[RUN_RECORD], str(self.path))

    def topic_counts(self) -> dict[str, int]:
        counts = {c.topic: 0 for c in self.channels.values()}
        for message in self.messages:
            counts[message.topic] += 1
        return counts

    def of_type(self, type_name: str) -> list[BagMessage]:
        """The messages whose channel carries ``type_name`` (``pkg/msg/Type``), in file order."""
        return [m for m in self.messages if m.channel.type_name == type_name]

    def require(self, type_names: Iterable[str], purpose: str) -> None:
        """:class:`BagError` unless every type has messages whose definition this version reads."""
        type_names = list(type_names)
        self.require_definitions(type_names, purpose)
        for type_name in type_names:
            if not self.of_type(type_name):
                topic = next(c.topic for c in self.channels.values() if c.type_name == type_name)
                raise BagError(f"{self.path}: topic {topic} has no messages ({purpose} needs them)")

    def require_definitions(self, type_names: Iterable[str], purpose: str) -> None:
        """:class:`BagError` unless every type has a topic recorded with the installed definition."""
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
        for type_name, fields in installed.items():
            if recorded.get(type_name) != fields:
                version = self.metadata.get(RUN_RECORD, {}).get("package_version", "an unknown version")
                raise BagError(f"{self.path}: {channel.topic} was recorded with another definition of "
                               f"{type_name} (activeclass_ros {version}); this version cannot read it")

    def _types_of(self, channel: BagChannel) -> dict[str, Any]:
        try:
            return _parsed_types(channel.definition, channel.type_name)
        except (TypesysError, ValueError) as err:
            raise BagError(f"{self.path}: unreadable schema of {channel.topic}: {err}") from None

    @cached_property
    def _typestore(self):
        definitions = tuple(sorted({(c.type_name, c.definition) for c in self.channels.values()
                                    if c.schema_encoding == SchemaEncoding.ROS2}))
        for channel in self.channels.values():
            self._types_of(channel)  # one clear error for an unreadable schema
        return _typestore_for(definitions)

    def encode(self, value: Any, type_name: str) -> bytes:
        """CDR bytes of a decoded (possibly modified) message, by the bag's definition of its type."""
        return bytes(self._typestore.serialize_cdr(value, type_name))

    def decode(self, message: BagMessage) -> Any:
        """The message as an object with the fields of its recorded definition."""
        try:
            return self._typestore.deserialize_cdr(message.data, message.channel.type_name)
        except Exception as err:  # noqa: BLE001 - rosbags raises several kinds on bad bytes
            raise BagError(f"{self.path}: cannot decode a {message.channel.type_name} message on "
                           f"{message.topic}: {err}") from None


@lru_cache(maxsize=64)
def _parsed_types(definition: str, type_name: str) -> dict[str, Any]:
    return get_types_from_msg(definition, type_name)


@lru_cache(maxsize=16)
def _typestore_for(definitions: tuple[tuple[str, str], ...]):
    """A rosbags type store of these ``(type name, ros2msg definition)`` pairs (shared by bags)."""
    store = get_typestore(Stores.EMPTY)
    for type_name, definition in definitions:
        store.register(_parsed_types(definition, type_name))
    return store


def read_bag(path: str | Path) -> Bag:
    """Read a bag; a truncated or damaged tail ends the read (see :attr:`Bag.damage`)."""
    path = Path(path)
    bag = Bag(path)
    schemas: dict[int, Schema] = {}
    with open(path, "rb") as stream:
        records = StreamReader(stream, validate_crcs=True).records
        try:
            header = next(records)
        except InvalidMagic:
            raise BagError(f"{path}: not an MCAP file (bad magic bytes)") from None
        except (McapError, struct.error):
            raise BagError(f"{path}: not an MCAP file (it ends before its header does)") from None
        if not isinstance(header, Header) or header.profile != Profile.ROS2:
            profile = getattr(header, "profile", "?")
            raise BagError(f"{path}: MCAP profile {profile!r}, expected 'ros2' (a ROS 2 bag)")
        bag.library = header.library
        try:
            for record in records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    if record.id not in bag.channels:
                        schema = schemas.get(record.schema_id)
                        bag.channels[record.id] = BagChannel(
                            record.id, record.topic, schema.name if schema else "",
                            schema.encoding if schema else "", schema.data.decode() if schema else "",
                            record.message_encoding, dict(record.metadata))
                elif isinstance(record, Message):
                    bag.messages.append(BagMessage(bag.channels[record.channel_id], record.log_time,
                                                   record.publish_time, record.data))
                elif isinstance(record, Metadata):
                    bag.metadata[record.name] = dict(record.metadata)
                elif isinstance(record, (DataEnd, Footer)):
                    bag.complete = isinstance(record, Footer)
        except Exception as err:  # noqa: BLE001 - any failure past the header is a damaged tail
            bag.damage = (f"truncated after {stream.tell()} bytes ({type(err).__name__}"
                          + (f": {err}" if str(err) else "") + ")")
            bag.complete = False
    if not bag.complete and not bag.damage:
        bag.damage = "no footer (the writer did not finish)"
    return bag
