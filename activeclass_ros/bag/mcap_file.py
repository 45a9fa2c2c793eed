"""One MCAP file, read the way a damaged file needs: by its summary, or by a forward scan.

:func:`open_mcap` maps the file and returns an :class:`McapFile` listing its schemas, channels,
metadata records and data *segments* (a chunk, or a run of records outside chunks), each with
its file position, time span and message counts per channel where known:

* a file that ends with an intact footer and summary (CRC checked) is read from the summary
  alone: chunk indexes, statistics, metadata indexes -- nothing else is touched;
* otherwise the data section is scanned record by record from the start.  A record that does
  not parse (a bad length, an unknown opcode, a chunk whose CRC or compression fails) is a
  :class:`Damage`; the scan then searches forward for the next valid record (a chunk whose
  header is consistent and whose CRC matches, or the data end), so one bad chunk costs only
  its own messages.  The message index records that follow a lost chunk still say how many
  messages of which channel it held.

:meth:`McapFile.segment_messages` decodes the messages of one segment; a chunk found bad
there (the summary does not vouch for chunk contents) raises :class:`SegmentError`.  Record
layouts follow the MCAP specification (https://mcap.dev/spec).
"""

from __future__ import annotations

import mmap
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
import lz4.frame
import zstandard

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_MESSAGE_INDEX = 1, 2, 3, 4, 5, 6, 7
OP_CHUNK_INDEX, OP_STATISTICS, OP_METADATA, OP_DATA_END = 8, 11, 12, 15
KNOWN_OPCODES = frozenset(range(1, 16))
FOOTER_LENGTH = 20
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_RECORD_HEAD = struct.Struct("<BQ")
_MESSAGE_HEAD = struct.Struct("<HIQQ")          # channel id, sequence, log time, publish time
_CHUNK_HEAD = struct.Struct("<QQQI")            # start, end, uncompressed size, uncompressed crc
#: The compression field of a chunk (length-prefixed string), searched for when resynchronising.
_CHUNK_COMPRESSIONS = (b"\x04\x00\x00\x00zstd", b"\x03\x00\x00\x00lz4")


class McapFormatError(ValueError):
    """The file is not a readable MCAP file at all (magic, header)."""


class SegmentError(ValueError):
    """A data segment whose bytes are corrupt (CRC, compression or record framing)."""


@dataclass(frozen=True)
class Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True)
class Channel:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


@dataclass
class Segment:
    """Where messages lie: a chunk record, or a run of message records outside any chunk."""

    offset: int                     # file offset of the chunk record / of the first loose record
    length: int                     # bytes from offset
    start_time: int
    end_time: int
    chunked: bool = True
    counts: dict[int, int] = field(default_factory=dict)   # messages per channel id, when known


@dataclass
class Damage:
    """A byte range that was not read, and what it held as far as the file still tells."""

    kind: str                       # "corrupt" (bad bytes, data after it kept), "truncated" (file ends)
                                    # or "appended" (bytes after the end of a finished file)
    offset: int
    length: int
    reason: str
    counts: dict[int, int] | None = None   # lost messages per channel id; None: unknown
    start_time: int | None = None
    end_time: int | None = None


@dataclass
class McapFile:
    """What one MCAP file holds (see the module docstring)."""

    path: Path
    profile: str = ""
    library: str = ""
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[tuple[str, dict[str, str]]] = field(default_factory=list)
    segments: list[Segment] = field(default_factory=list)
    damage: list[Damage] = field(default_factory=list)
    statistics: dict[int, int] | None = None   # messages per channel id, from the summary
    from_summary: bool = False      # read from an intact summary (no data was scanned)
    has_footer: bool = False        # the writer finished the file
    _data: mmap.mmap | bytes = b""

    def close(self) -> None:
        if isinstance(self._data, mmap.mmap):
            self._data.close()

    def segment_messages(self, segment: Segment) -> list[tuple[int, int, int, bytes]]:
        """``(log_time, channel_id, publish_time, data)`` of every message of ``segment``, in file order.

        Schema and channel records inside a chunk are added to :attr:`schemas`/:attr:`channels`.
        """
        data = self._data
        if segment.chunked:
            records = _chunk_records(data, segment.offset)
        else:
            records = bytes(data[segment.offset:segment.offset + segment.length])
        return _parse_records(records, self)


def open_mcap(path: Path) -> McapFile:
    """Map and index ``path``; :class:`McapFormatError` if it is not MCAP at all."""
    with open(path, "rb") as stream:
        size = stream.seek(0, 2)
        if size == 0:
            raise McapFormatError("not an MCAP file (it is empty)")
        data = mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ)
    file = McapFile(path, _data=data)
    if data[:len(MAGIC)] != MAGIC:
        file.close()
        raise McapFormatError("not an MCAP file (bad magic bytes)")
    try:
        header = _record_at(data, len(MAGIC))
    except SegmentError:
        file.close()
        raise McapFormatError("not an MCAP file (it ends before its header does)") from None
    if header[0] != OP_HEADER:
        file.close()
        raise McapFormatError("not an MCAP file (no header record)")
    body = data[header[1]:header[2]]
    file.profile, pos = _string(body, 0)
    file.library, _ = _string(body, pos)
    if not _read_summary(file, size):
        end = _end_of_mcap(data, size)  # bytes appended after a finished file: its summary is still read
        if end is not None and _read_summary(file, end):
            file.damage.append(_appended(end, size))
        else:
            _scan(file, header[2], size)
    return file


# --- record primitives ---------------------------------------------------------------------

def _record_at(data, pos: int) -> tuple[int, int, int]:
    """``(opcode, content start, content end)`` of the record at ``pos``; SegmentError if it cannot be."""
    if pos + 9 > len(data):
        raise SegmentError(f"the file ends inside a record header at byte {pos}")
    opcode, length = _RECORD_HEAD.unpack_from(data, pos)
    if opcode not in KNOWN_OPCODES:
        raise SegmentError(f"unknown record opcode 0x{opcode:02x} at byte {pos}")
    end = pos + 9 + length
    if end > len(data):
        raise SegmentError(f"a record at byte {pos} claims {length} bytes, past the end of the file")
    return opcode, pos + 9, end


def _string(buf, pos: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise struct.error("string past the end of its record")
    return bytes(buf[pos + 4:end]).decode(), end


def _string_map(buf, pos: int) -> tuple[dict[str, str], int]:
    (n,) = _U32.unpack_from(buf, pos)
    end, pos, out = pos + 4 + n, pos + 4, {}
    while pos < end:
        key, pos = _string(buf, pos)
        out[key], pos = _string(buf, pos)
    return out, end


def _schema(buf) -> Schema:
    (schema_id,) = _U16.unpack_from(buf, 0)
    name, pos = _string(buf, 2)
    encoding, pos = _string(buf, pos)
    (n,) = _U32.unpack_from(buf, pos)
    return Schema(schema_id, name, encoding, bytes(buf[pos + 4:pos + 4 + n]))


def _channel(buf) -> Channel:
    channel_id, schema_id = struct.unpack_from("<HH", buf, 0)
    topic, pos = _string(buf, 4)
    encoding, pos = _string(buf, pos)
    metadata, _ = _string_map(buf, pos)
    return Channel(channel_id, schema_id, topic, encoding, metadata)


def _metadata(buf) -> tuple[str, dict[str, str]]:
    name, pos = _string(buf, 0)
    values, _ = _string_map(buf, pos)
    return name, values


def _message_index_counts(buf) -> tuple[int, int]:
    """``(channel id, number of messages)`` of a message index record."""
    (channel_id,) = _U16.unpack_from(buf, 0)
    (n,) = _U32.unpack_from(buf, 2)
    if n % 16 or 6 + n != len(buf):
        raise struct.error("inconsistent message index")
    return channel_id, n // 16


def _chunk_records(data, pos: int) -> bytes:
    """The decompressed, CRC-checked records of the chunk record at ``pos``."""
    opcode, start, end = _record_at(data, pos)
    if opcode != OP_CHUNK:
        raise SegmentError(f"no chunk record at byte {pos}")
    try:
        _, _, size, crc = _CHUNK_HEAD.unpack_from(data, start)
        compression, p = _string(data, start + _CHUNK_HEAD.size)
        (n,) = _U64.unpack_from(data, p)
    except (struct.error, UnicodeDecodeError):
        raise SegmentError(f"a chunk header at byte {pos} does not parse") from None
    if p + 8 + n != end:
        raise SegmentError(f"the chunk at byte {pos} has an inconsistent length")
    raw = data[p + 8:end]
    try:
        if compression == "zstd":
            records = _zstd_records(raw, size)
        elif compression == "lz4":
            records = lz4.frame.decompress(raw)
        elif compression == "":
            records = bytes(raw)
        else:
            raise SegmentError(f"the chunk at byte {pos} uses unknown compression {compression!r}")
    except (zstandard.ZstdError, RuntimeError, MemoryError, OverflowError) as err:
        raise SegmentError(f"the chunk at byte {pos} does not decompress ({type(err).__name__}: {err})") from None
    if len(records) != size:
        raise SegmentError(f"the chunk at byte {pos} decompresses to {len(records)} bytes, not the {size} "
                           "its header says")
    if crc and zlib.crc32(records) != crc:
        raise SegmentError(f"the chunk at byte {pos} fails its CRC check")
    return records


def _zstd_records(raw, size: int) -> bytes:
    """A zstd frame decompressed: at once into ``size`` bytes when its header declares that size
    too, else streamed (never allocating what a damaged size field claims)."""
    if zstandard.frame_content_size(raw) == size:
        return zstandard.ZstdDecompressor().decompress(raw)
    return zstandard.ZstdDecompressor().decompressobj().decompress(raw)


def _add_definition(file: McapFile, opcode: int, body) -> None:
    """A schema or channel record (inside a chunk or not); the first definition of an id stays."""
    if opcode == OP_SCHEMA:
        schema = _schema(body)
        file.schemas.setdefault(schema.id, schema)
    else:
        channel = _channel(body)
        file.channels.setdefault(channel.id, channel)


def _parse_records(records: bytes, file: McapFile) -> list[tuple[int, int, int, bytes]]:
    out = []
    pos, n = 0, len(records)
    head, message_head, append = _RECORD_HEAD, _MESSAGE_HEAD, out.append
    try:
        while pos < n:
            opcode, length = head.unpack_from(records, pos)
            start, end = pos + 9, pos + 9 + length
            if end > n:
                raise SegmentError("a record runs past the end of its chunk")
            if opcode == OP_MESSAGE:
                channel_id, _, log_time, publish_time = message_head.unpack_from(records, start)
                append((log_time, channel_id, publish_time, records[start + 22:end]))
            elif opcode in (OP_SCHEMA, OP_CHANNEL):
                _add_definition(file, opcode, records[start:end])
            pos = end
    except (struct.error, UnicodeDecodeError):
        raise SegmentError("a record inside a chunk does not parse") from None
    return out


# --- summary ---------------------------------------------------------------------------------

def _read_summary(file: McapFile, size: int) -> bool:
    """Fill ``file`` from its summary section; False (nothing changed) unless it is intact."""
    data = file._data
    footer_at = size - len(MAGIC) - 9 - FOOTER_LENGTH
    if footer_at < len(MAGIC) or data[size - len(MAGIC):size] != MAGIC:
        return False
    opcode, length = _RECORD_HEAD.unpack_from(data, footer_at)
    if opcode != OP_FOOTER or length != FOOTER_LENGTH:
        return False
    summary_start, _, summary_crc = struct.unpack_from("<QQI", data, footer_at + 9)
    if not len(MAGIC) < summary_start <= footer_at:
        return False
    if summary_crc and zlib.crc32(data[summary_start:footer_at + 9 + 16]) != summary_crc:
        return False
    schemas, channels, segments, metadata_at, counts = {}, {}, [], [], None
    try:
        pos = summary_start
        while pos < footer_at:
            opcode, start, end = _record_at(data, pos)
            body = data[start:end]
            if opcode == OP_SCHEMA:
                schema = _schema(body)
                schemas[schema.id] = schema
            elif opcode == OP_CHANNEL:
                channel = _channel(body)
                channels[channel.id] = channel
            elif opcode == OP_CHUNK_INDEX:
                segments.append(_chunk_index(body))
            elif opcode == 0x0D:  # metadata index: offset, length, name
                metadata_at.append(_U64.unpack_from(body, 0)[0])
            elif opcode == OP_STATISTICS:
                counts = _statistics_counts(body)
            pos = end
        metadata = []
        for offset in metadata_at:
            opcode, start, end = _record_at(data, offset)
            if opcode != OP_METADATA:
                return False
            metadata.append(_metadata(data[start:end]))
    except (SegmentError, struct.error, UnicodeDecodeError):
        return False
    if counts is None or (sum(counts.values()) and not segments):  # messages outside chunks: scan
        return False
    file.statistics = counts
    file.schemas, file.channels, file.segments, file.metadata = schemas, channels, segments, metadata
    file.from_summary = file.has_footer = True
    return True


def _chunk_index(buf) -> Segment:
    start, end, offset, length = struct.unpack_from("<QQQQ", buf, 0)
    return Segment(offset, length, start, end)


def _statistics_counts(buf) -> dict[int, int]:
    (n,) = _U32.unpack_from(buf, 42)
    return {cid: count for cid, count in (struct.unpack_from("<HQ", buf, 46 + i) for i in range(0, n, 10))}


def chunk_message_counts(file: McapFile, segment: Segment) -> dict[int, int]:
    """Messages per channel of a chunk, from the message index records that follow it ({} if unreadable)."""
    counts: dict[int, int] = {}
    pos = segment.offset + segment.length
    try:
        while pos < len(file._data):
            opcode, start, end = _record_at(file._data, pos)
            if opcode != OP_MESSAGE_INDEX:
                break
            channel_id, n = _message_index_counts(file._data[start:end])
            counts[channel_id] = counts.get(channel_id, 0) + n
            pos = end
    except (SegmentError, struct.error):
        return {}
    return counts


# --- forward scan ----------------------------------------------------------------------------

def _scan(file: McapFile, pos: int, size: int) -> None:
    """Read the data section record by record, skipping what is damaged (module docstring)."""
    data = file._data
    loose: Segment | None = None
    lost: Damage | None = None      # the damage that the next message index records describe
    while pos < size:
        try:
            opcode, start, end = _record_at(data, pos)
            if opcode == OP_CHUNK:
                counts = _chunk_counts(file, pos)
                chunk_start, chunk_end = struct.unpack_from("<QQ", data, start)
                file.segments.append(Segment(pos, end - pos, chunk_start, chunk_end, True, counts))
                loose = lost = None
            elif opcode == OP_MESSAGE:
                _, _, log_time, _ = _MESSAGE_HEAD.unpack_from(data, start)
                (channel_id,) = _U16.unpack_from(data, start)
                if loose is None or loose.offset + loose.length != pos:
                    loose = Segment(pos, 0, log_time, log_time, chunked=False)
                    file.segments.append(loose)
                loose.length = end - loose.offset
                loose.start_time, loose.end_time = min(loose.start_time, log_time), max(loose.end_time, log_time)
                loose.counts[channel_id] = loose.counts.get(channel_id, 0) + 1
            elif opcode == OP_MESSAGE_INDEX:
                if lost is not None:
                    channel_id, n = _message_index_counts(data[start:end])
                    lost.counts = lost.counts or {}
                    lost.counts[channel_id] = lost.counts.get(channel_id, 0) + n
            elif opcode in (OP_SCHEMA, OP_CHANNEL):
                _add_definition(file, opcode, data[start:end])
            elif opcode == OP_METADATA:
                file.metadata.append(_metadata(data[start:end]))
            elif opcode in (OP_DATA_END, OP_FOOTER):
                file_end = _summary_end(data, pos, size)
                file.has_footer = file_end is not None
                if file_end is None:
                    file.damage.append(Damage("truncated", end, size - end, "the file ends inside its summary "
                                              "section (the writer did not finish; every message is there)",
                                              counts={}))
                elif file_end < size:
                    file.damage.append(_appended(file_end, size))
                return
            pos = end
        except (SegmentError, struct.error, UnicodeDecodeError) as err:
            reason = str(err) if isinstance(err, SegmentError) else f"a record at byte {pos} does not parse"
            resume = _next_valid_record(data, pos + 1, size)
            framed_end = _framed_end(data, pos)
            if framed_end is not None and framed_end <= resume:
                resume = framed_end  # only the record's content is bad: its message indexes follow
            lost = Damage("corrupt" if resume < size else "truncated", pos, resume - pos, reason)
            _describe_chunk(data, pos, lost)
            file.damage.append(lost)
            loose, pos = None, resume
    if not file.damage or file.damage[-1].offset + file.damage[-1].length < size:
        file.damage.append(Damage("truncated", size, 0, f"the file ends after {size} bytes without a footer "
                                  "(the writer did not finish)"))


def _chunk_counts(file: McapFile, pos: int) -> dict[int, int]:
    """Messages per channel of the chunk at ``pos`` (decoded: the scan reads its channels too)."""
    counts: dict[int, int] = {}
    for _, channel_id, _, _ in _parse_records(_chunk_records(file._data, pos), file):
        counts[channel_id] = counts.get(channel_id, 0) + 1
    return counts


def _framed_end(data, pos: int) -> int | None:
    """The end of the record at ``pos`` if a plausible record (index, chunk, data end) follows it."""
    try:
        _, _, end = _record_at(data, pos)
        following = _record_at(data, end)[0] if end < len(data) else None
    except SegmentError:
        return None
    return end if following in (OP_MESSAGE_INDEX, OP_CHUNK, OP_DATA_END, None) else None


def _describe_chunk(data, pos: int, damage: Damage) -> None:
    """The time span of a lost chunk, if its header is still there."""
    try:
        opcode, length = _RECORD_HEAD.unpack_from(data, pos)
        start, end = struct.unpack_from("<QQ", data, pos + 9)
    except struct.error:
        return
    if opcode == OP_CHUNK and start <= end:
        damage.start_time, damage.end_time = start, end


def _valid_chunk_at(data, pos: int) -> bool:
    try:
        _chunk_records(data, pos)
        return True
    except (SegmentError, struct.error):
        return False


def _next_valid_record(data, pos: int, size: int) -> int:
    """The offset of the next intact chunk or data end record after ``pos`` (``size`` if none)."""
    best = size
    data_end = data.find(b"\x0f\x04\x00\x00\x00\x00\x00\x00\x00", pos)
    if data_end >= 0:
        best = data_end
    for signature in _CHUNK_COMPRESSIONS:
        at = data.find(signature, pos + 9 + _CHUNK_HEAD.size)
        while 0 <= at < best:
            candidate = at - 9 - _CHUNK_HEAD.size
            if candidate >= pos and data[candidate] == OP_CHUNK and _valid_chunk_at(data, candidate):
                best = candidate
                break
            at = data.find(signature, at + 1)
    return best


def _summary_end(data, pos: int, size: int) -> int | None:
    """Where the file ends (after footer and magic) when the records from ``pos`` (the data end
    record) run intact through the summary to the footer; None if they do not."""
    try:
        while True:
            opcode, _, end = _record_at(data, pos)
            if opcode == OP_FOOTER:
                return end + len(MAGIC) if data[end:end + len(MAGIC)] == MAGIC else None
            pos = end
    except SegmentError:
        return None


def _end_of_mcap(data, size: int) -> int | None:
    """The end of a finished MCAP file followed by other bytes: just after the last footer
    record and magic before ``size`` (None if there is none)."""
    at = data.rfind(MAGIC, len(MAGIC), size - 1)
    while at >= len(MAGIC) + 9 + FOOTER_LENGTH:
        footer_at = at - 9 - FOOTER_LENGTH
        if _RECORD_HEAD.unpack_from(data, footer_at) == (OP_FOOTER, FOOTER_LENGTH):
            return at + len(MAGIC)
        at = data.rfind(MAGIC, len(MAGIC), at)
    return None


def _appended(end: int, size: int) -> Damage:
    return Damage("appended", end, size - end, f"{size - end} bytes after the end of the MCAP file, "
                  "not part of the bag (appended to it)", counts={})

