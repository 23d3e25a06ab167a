"""Reading hybridtask MCAP logs back, with every CRC checked and every size bounded.

A record is read only if its length is within :data:`MAX_RECORD_BYTES`, and a chunk is
decompressed only if it declares at most :data:`MAX_CHUNK_BYTES`, by a decompressor that stops
there: a small file cannot make the reader allocate more than these.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import io
import json
import mmap
import os
import struct
import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Literal, cast

import lz4.frame
import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import RecordLengthLimitExceeded
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    Metadata,
    Schema,
    Statistics,
)
from mcap.stream_reader import CRCValidationError, StreamReader

from hybridtask.errors import HybridTaskError, TaskFileError, UnknownNameError
from hybridtask.inputs import open_input
from hybridtask.log.decode import decoder, message_fields
from hybridtask.log.writer import SUMMARY_METADATA

__all__ = ["MAX_CHUNK_BYTES", "MAX_COMPRESSION_RATIO", "MAX_RECORD_BYTES", "LogContents",
           "log_arrays", "read_log", "read_topic", "summarize_log"]

# Our writer closes a chunk at 1 MiB and the mcap CLI at 4 MiB; 64 MiB leaves room for other
# writers while bounding what one chunk takes to decompress and split into records.
MAX_CHUNK_BYTES = 64 << 20
# Largest record read whole: a chunk (compressed, so at most about its uncompressed size), an
# attachment (our writer attaches the task file, read within 1 MiB, and the URDF, within
# 8 MiB) or a metadata record.
MAX_RECORD_BYTES = MAX_CHUNK_BYTES + (1 << 20)
# How many times its compressed size a chunk of more than 1 MiB may expand to: our logs expand
# at most ~25-fold; a chunk of zeros or empty records expands ~20,000-fold, and splitting
# 64 MiB of empty records into records takes seconds. The work of a read is then bounded by
# a multiple of the file's size.
MAX_COMPRESSION_RATIO = 1000
# The zstd window (the memory a frame makes the decompressor reserve) a chunk can need is at
# most the chunk itself.
_ZSTD_MAX_WINDOW = MAX_CHUNK_BYTES

_NS = 1_000_000_000
_FOOTER_TAIL = 4 + 8  # the footer's summary_crc and the closing magic


class _MapStream:
    """A read-only, seekable file-like view of a memory map.

    Reads past the end return what is left instead of allocating the requested size, so a
    corrupt length field cannot make the reader allocate gigabytes.
    """

    def __init__(self, buf: mmap.mmap) -> None:
        self._buf = buf

    def read(self, n: int = -1) -> bytes:
        return self._buf.read(n)

    def seek(self, pos: int, whence: Literal[0, 1, 2] = os.SEEK_SET) -> int:
        self._buf.seek(pos, whence)
        return self._buf.tell()

    def tell(self) -> int:
        return self._buf.tell()

    def seekable(self) -> bool:
        return True


class _TooLargeError(ValueError):
    """A record or chunk larger than this reader accepts."""


def _fail(path: Path, e: BaseException) -> TaskFileError:
    if isinstance(e, _TooLargeError):
        return TaskFileError(None, f"{path}: {e}")
    if isinstance(e, RecordLengthLimitExceeded):
        return TaskFileError(None, f"{path}: {e} bytes (the largest record of a log "
                             "hybridtask writes is an attachment of at most 8 MiB)")
    if isinstance(e, OSError):
        return TaskFileError(None, f"{path}: cannot read the MCAP log: {e.strerror or e}")
    if isinstance(e, CRCValidationError):
        return TaskFileError(None, f"{path}: corrupt MCAP log: {e}")
    return TaskFileError(None, f"{path}: not a valid MCAP log ({type(e).__name__}: {e})")


@contextlib.contextmanager
def _mapped(path: Path) -> Iterator[mmap.mmap]:
    with open_input(path, what="MCAP log", limit=None) as f:
        if os.fstat(f.fileno()).st_size == 0:
            raise ValueError("the file is empty")
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as buf:
            yield buf


@dataclass(frozen=True)
class LogContents:
    """What an MCAP log holds, read with every CRC checked.

    Attributes:
        path: the file.
        library: the header's ``library``.
        summary: the run's summary (decoded from the ``hybridtask.summary`` metadata).
        metadata: every metadata record, name -> key -> value.
        attachments: attachment name -> bytes.
        media_types: attachment name -> media type.
        topics: topic -> number of messages.
        schema_names: topic -> schema name.
        schemas: topic -> JSON schema of its messages (topics with a ``jsonschema`` schema).
        fields: topic -> the field paths of its messages (topics with a ``protobuf`` schema),
            e.g. ``joints.effort`` or ``values.cond_Q``.
        start_time, end_time: first and last log_time [ns].
    """

    path: Path
    library: str
    summary: dict[str, Any]
    metadata: dict[str, dict[str, str]]
    attachments: dict[str, bytes]
    media_types: dict[str, str]
    topics: dict[str, int]
    schema_names: dict[str, str]
    schemas: dict[str, dict[str, Any]] = field(repr=False)
    fields: dict[str, list[str]] = field(repr=False)
    start_time: int
    end_time: int

    @property
    def duration(self) -> float:
        """Time from the first to the last message [s]."""
        return (self.end_time - self.start_time) / _NS

    def messages(self, topic: str) -> Iterator[tuple[int, dict[str, Any]]]:
        """``(log_time ns, message as a dict)`` of every message on ``topic``, in file order.

        JSON messages are decoded as they are; protobuf messages by their schema, every field
        present, a ``google.protobuf.Timestamp`` as ``{"sec", "nsec"}`` (as in Foxglove's JSON
        schemas).

        hybridtask writes its messages in log-time order; a file that does not is read as it is
        (checks such as ``simulate --torques`` report times that go backwards).
        """
        if topic not in self.topics:
            raise UnknownNameError(None, "topic", topic, self.topics)
        return _iter_messages(self.path, topic)


def _inflate(chunk: Chunk, index: int) -> Chunk:
    """The chunk with its records decompressed: at most MAX_CHUNK_BYTES, exactly as declared."""
    size = chunk.uncompressed_size
    if size > MAX_CHUNK_BYTES:
        raise _TooLargeError(f"chunk {index} declares {size:,} uncompressed bytes; at most "
                             f"{MAX_CHUNK_BYTES:,} are read (hybridtask writes 1 MiB chunks)")
    packed = len(chunk.data)
    if chunk.compression and size > max(1 << 20, MAX_COMPRESSION_RATIO * packed):
        raise _TooLargeError(f"chunk {index} would expand {size / max(packed, 1):,.0f}-fold "
                             f"({packed:,} to {size:,} bytes); at most "
                             f"{MAX_COMPRESSION_RATIO:,}-fold is read (hybridtask's logs expand "
                             "at most ~25-fold)")
    if chunk.compression == "":
        data = chunk.data
    elif chunk.compression == "zstd":
        data = _unzstd(chunk.data, size)
    elif chunk.compression == "lz4":
        data = lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=size + 1)
    else:
        raise ValueError(f"chunk {index} has the unsupported compression {chunk.compression!r}")
    if len(data) != size:
        held = "more" if len(data) > size else f"only {len(data):,}"
        raise ValueError(f"chunk {index} declares {size:,} uncompressed bytes but holds {held}")
    return dataclasses.replace(chunk, compression="", data=data)


def _unzstd(data: bytes, size: int) -> bytes:
    """At most ``size + 1`` bytes of a zstd stream, whatever size its frames declare."""
    out = bytearray()
    decompressor = zstandard.ZstdDecompressor(max_window_size=_ZSTD_MAX_WINDOW)
    with decompressor.stream_reader(io.BytesIO(data), read_across_frames=True) as stream:
        while len(out) <= size:
            piece = stream.read(size + 1 - len(out))
            if not piece:
                break
            out += piece
    return bytes(out)


class _Reader(StreamReader):
    """mcap's stream reader, its message indexes skipped unparsed (they are read for the
    data section's CRC, but the messages themselves are in the chunks)."""

    def _read_record(self, opcode: int, length: int) -> McapRecord | None:
        if opcode == Opcode.MESSAGE_INDEX:
            self._stream.read(length)
            return None
        return super()._read_record(opcode, length)


_RECORD = struct.Struct("<BQ")
_MESSAGE = struct.Struct("<HIQQ")


@dataclass(frozen=True)
class _Messages:
    """The message records of a chunk, in order: channel ids, log times, and each one's
    data as ``data[start:end]``."""

    channel_ids: list[int]
    log_times: list[int]
    bounds: list[tuple[int, int]]
    data: bytes

    def of(self, channels: Mapping[int, object]) -> Iterator[tuple[int, int, bytes]]:
        """(channel id, log time, data) of the messages on ``channels``."""
        for cid, log_time, (a, b) in zip(self.channel_ids, self.log_times, self.bounds,
                                         strict=True):
            if cid in channels:
                yield cid, log_time, self.data[a:b]


def _chunk_records(chunk: Chunk, index: int) -> Iterator[McapRecord | _Messages]:
    """The records of a decompressed chunk, its CRC checked (mcap's ``breakup_chunk``):
    its channels and schemas as records, its messages as one :class:`_Messages` after them
    (split by ``struct``, ~0.5 µs a message: hybridtask's chunks hold schemas and channels
    before the messages on them, so the order between kinds does not matter)."""
    data = chunk.data
    if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise CRCValidationError(expected=chunk.uncompressed_crc, actual=zlib.crc32(data),
                                 record=chunk)
    at, size = 0, len(data)
    messages = _Messages([], [], [], data)
    unpack_record, unpack_message, header = _RECORD.unpack_from, _MESSAGE.unpack_from, \
        _MESSAGE.size
    while at < size:
        if at + 9 > size:
            raise ValueError(f"chunk {index} ends inside a record's header")
        opcode, length = unpack_record(data, at)
        at += 9
        end = at + length
        if end > size:
            raise ValueError(f"chunk {index}: a record of {length:,} bytes runs past its end")
        if opcode == Opcode.MESSAGE:
            if length < header:
                raise ValueError(f"chunk {index}: a message record of {length} bytes")
            channel_id, _, log_time, _ = unpack_message(data, at)
            messages.channel_ids.append(channel_id)
            messages.log_times.append(log_time)
            messages.bounds.append((at + header, end))
        elif opcode in (Opcode.CHANNEL, Opcode.SCHEMA):
            stream = ReadDataStream(io.BytesIO(data[at:end]))
            yield Channel.read(stream) if opcode == Opcode.CHANNEL else Schema.read(stream)
        at = end
    if messages.channel_ids:
        yield messages


def _records(buf: mmap.mmap) -> Iterator[McapRecord | _Messages]:
    """Every record of the log in file order, each chunk's records in place of the chunk
    (its messages as one :class:`_Messages`).

    The stream reader checks the chunk CRCs and the data section's CRC (which covers the
    header, attachments and metadata); no record above MAX_RECORD_BYTES is read.
    """
    reader = _Reader(cast(IO[bytes], _MapStream(buf)), emit_chunks=True,
                     validate_crcs=True, record_size_limit=MAX_RECORD_BYTES)
    chunks = 0
    for record in reader.records:
        if isinstance(record, Chunk):
            chunks += 1
            yield from _chunk_records(_inflate(record, chunks), chunks)
        else:
            yield record


def _iter_messages(path: Path, topic: str) -> Iterator[tuple[int, dict[str, Any]]]:
    try:
        with _mapped(path) as buf:
            schemas: dict[int, Schema] = {}
            decoders: dict[int, Callable[[bytes], Any]] = {}
            for record in _records(buf):
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel) and record.topic == topic:
                    decoders[record.id] = decoder(record, schemas.get(record.schema_id))
                elif isinstance(record, _Messages):
                    for cid, log_time, data in record.of(decoders):
                        yield log_time, decoders[cid](data)
                elif isinstance(record, Message) and record.channel_id in decoders:
                    yield record.log_time, decoders[record.channel_id](record.data)
                elif isinstance(record, DataEnd):
                    return
    except HybridTaskError:
        raise
    except Exception as e:
        raise _fail(path, e) from e


def _check_summary_crc(buf: mmap.mmap, footer: Footer) -> None:
    if footer.summary_start == 0 or footer.summary_crc == 0:
        return
    end = len(buf) - _FOOTER_TAIL
    if not 0 < footer.summary_start <= end:
        raise ValueError(f"summary offset {footer.summary_start} outside the file")
    actual = zlib.crc32(buf[footer.summary_start:end])
    if actual != footer.summary_crc:
        raise CRCValidationError(expected=footer.summary_crc, actual=actual, record=footer)


Decoder = Callable[[Channel, Schema | None], Callable[[bytes], Any]]


def _scan(path: Path, buf: mmap.mmap, topic: str | None = None, decode: Decoder = decoder
          ) -> tuple[LogContents, list[tuple[int, Any]]]:
    """The log's contents and the messages of ``topic`` (log time [ns], decoded by the
    function ``decode`` gives for their channel)."""
    library = ""
    decoders: dict[int, Callable[[bytes], Any]] = {}
    kept: list[tuple[int, int, bytes]] = []
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    counts: dict[int, int] = {}
    metadata: dict[str, dict[str, str]] = {}
    attachments: dict[str, bytes] = {}
    media_types: dict[str, str] = {}
    statistics: Statistics | None = None
    footer: Footer | None = None
    start = end = None
    data_end = False
    for record in _records(buf):  # the summary's CRC is checked below
        if isinstance(record, _Messages):
            for cid, n in collections.Counter(record.channel_ids).items():
                counts[cid] = counts.get(cid, 0) + n
            low, high = min(record.log_times), max(record.log_times)
            start = low if start is None else min(start, low)
            end = high if end is None else max(end, high)
            kept.extend(record.of(decoders))
        elif isinstance(record, Message):
            counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
            start = record.log_time if start is None else min(start, record.log_time)
            end = record.log_time if end is None else max(end, record.log_time)
            if record.channel_id in decoders:
                kept.append((record.channel_id, record.log_time, record.data))
        elif isinstance(record, Header):
            library = record.library
        elif isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
            if record.topic == topic:
                decoders[record.id] = decode(record, schemas.get(record.schema_id))
        elif isinstance(record, Metadata):
            metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Attachment):
            attachments[record.name] = bytes(record.data)
            media_types[record.name] = record.media_type
        elif isinstance(record, Statistics):
            statistics = record
        elif isinstance(record, DataEnd):
            data_end = True
        elif isinstance(record, Footer):
            footer = record
    if footer is None or not data_end:
        # Without its DataEnd record the data section's CRC would go unchecked.
        raise ValueError("no footer" if footer is None else "no DataEnd record")
    _check_summary_crc(buf, footer)
    total = sum(counts.values())
    if statistics is not None and statistics.message_count != total:
        raise ValueError(
            f"the statistics count {statistics.message_count} messages, the file holds {total}"
        )
    topics: dict[str, int] = {}
    schema_names: dict[str, str] = {}
    topic_schemas: dict[str, dict[str, Any]] = {}
    topic_fields: dict[str, list[str]] = {}
    for cid, channel in sorted(channels.items()):
        topics[channel.topic] = counts.get(cid, 0)
        schema = schemas.get(channel.schema_id)
        if schema is not None:
            schema_names[channel.topic] = schema.name
            if schema.encoding == "jsonschema":
                topic_schemas[channel.topic] = json.loads(schema.data)
            elif schema.encoding == "protobuf":
                topic_fields[channel.topic] = message_fields(schema)
    raw = metadata.get(SUMMARY_METADATA, {}).get("summary")
    summary = json.loads(raw) if raw else {}
    return LogContents(
        path=path, library=library, summary=summary, metadata=metadata,
        attachments=attachments, media_types=media_types, topics=topics,
        schema_names=schema_names, schemas=topic_schemas, fields=topic_fields,
        start_time=start or 0, end_time=end or 0,
    ), [(log_time, decoders[cid](data)) for cid, log_time, data in kept]


def read_log(path: str | os.PathLike[str]) -> LogContents:
    """Read a log's summary, attachments and message counts, checking every CRC.

    Raises:
        TaskFileError: the file is missing, unreadable, truncated, corrupt or not MCAP.
    """
    return read_topic(path, None)[0]


def read_topic(path: str | os.PathLike[str], topic: str | None, decode: Decoder = decoder
               ) -> tuple[LogContents, list[tuple[int, Any]]]:
    """:func:`read_log`, and in the same pass every message on ``topic`` as
    :meth:`LogContents.messages` gives them: ``(log_time ns, message as a dict)`` in file
    order (none if the log has no such topic); ``decode(channel, schema)`` gives the
    function decoding a message of a channel (default: every field, as a dict).

    Raises:
        TaskFileError: the file is missing, unreadable, truncated, corrupt or not MCAP.
    """
    p = Path(path)
    try:
        with _mapped(p) as buf:
            return _scan(p, buf, topic, decode)
    except HybridTaskError:
        raise
    except Exception as e:
        raise _fail(p, e) from e


def _leaves(value: Any) -> list[Any]:
    if isinstance(value, dict):
        return [x for v in value.values() for x in _leaves(v)]
    if isinstance(value, list):
        return [x for v in value for x in _leaves(v)]
    return [value]


def _get(msg: Any, parts: Sequence[str]) -> Any:
    """Follow a dotted path; a list maps the rest of the path over its items."""
    for i, key in enumerate(parts):
        if isinstance(msg, list):
            return [_get(item, parts[i:]) for item in msg]
        msg = msg[key]
    return msg


def log_arrays(
    path: str | os.PathLike[str] | LogContents, topic: str, fields: Sequence[str]
) -> dict[str, np.ndarray]:
    """Fields of every message on ``topic`` as arrays, one row per message.

    A field is a dotted path into the message; through a list it maps over the items
    (``joints.position`` on ``/joint_states`` is the (N, n) joint positions). A field that
    is an object or a list is flattened in order (``wrench`` on ``/contact/wrench`` is
    (N, 6): force xyz then torque xyz; ``s`` on ``/environment/state`` is (N, e)). A field
    that is one number gives an (N,) array. ``log_time`` gives the (N,) log times [ns] and
    ``t`` the times [s] from the log's first message (the task's t, whatever the log's start
    time, ``--start-time``). Field names are ``[A-Za-z0-9_]+`` (a check ``constraint.pushing``
    is ``values.constraint_pushing``: :func:`~hybridtask.log.schemas.field_name`).
    """
    contents = path if isinstance(path, LogContents) else read_log(path)
    split = {f: f.split(".") for f in fields}
    rows: dict[str, list[Any]] = {f: [] for f in fields}
    for log_time, msg in contents.messages(topic):
        for f in fields:
            if f == "log_time":
                rows[f].append(log_time)
            elif f == "t":
                rows[f].append((log_time - contents.start_time) / _NS)
            else:
                try:
                    value = _get(msg, split[f])
                except (KeyError, TypeError):
                    raise UnknownNameError(
                        None, f"{topic} field", f, _field_names(msg)
                    ) from None
                rows[f].append(value if isinstance(value, int | float) else _leaves(value))
    out: dict[str, np.ndarray] = {}
    for f in fields:
        dtype = np.int64 if f == "log_time" else np.float64
        try:
            out[f] = np.asarray(rows[f], dtype=dtype)
        except (TypeError, ValueError, OverflowError) as e:
            raise TaskFileError(None, f"{contents.path}: {f} of {topic} is not one number, or "
                                f"the same count of numbers, in every message ({e})") from e
    return out


def _field_names(msg: Any, prefix: str = "") -> list[str]:
    if isinstance(msg, list):
        return _field_names(msg[0], prefix) if msg else ([prefix] if prefix else [])
    if not isinstance(msg, dict):
        return [prefix]
    out = [prefix] if prefix else []
    for k, v in msg.items():
        out += _field_names(v, f"{prefix}.{k}" if prefix else k)
    return out


def summarize_log(path: str | os.PathLike[str]) -> dict[str, Any]:
    """What ``hybridtask inspect FILE.mcap`` shows: JSON-ready.

    Keys: ``path``, ``library``, ``duration`` [s], ``start_time``/``end_time`` [s],
    ``samples`` (messages on ``/joint_states``), ``topics`` (topic -> count, schema name),
    ``attachments`` (name -> media type, size), ``passed`` (or None) and ``checks``
    (check -> "pass"/"fail").
    """
    log = read_log(path)
    flat: Mapping[str, str] = log.metadata.get(SUMMARY_METADATA, {})
    passed = flat.get("passed")
    return {
        "path": str(log.path),
        "library": log.library,
        "duration": log.duration,
        "start_time": log.start_time / _NS,
        "end_time": log.end_time / _NS,
        "samples": log.topics.get("/joint_states", 0),
        "topics": {
            t: {"messages": n, "schema": log.schema_names.get(t, "")}
            for t, n in log.topics.items()
        },
        "attachments": {
            name: {"media_type": log.media_types[name], "size": len(data)}
            for name, data in log.attachments.items()
        },
        "passed": None if passed is None else passed == "true",
        "checks": {k[len("check."):]: v for k, v in flat.items() if k.startswith("check.")},
    }
