"""Protobuf wire format of fixed-layout messages, packed a block of samples at a time.

Every message hybridtask logs has the same layout at every sample: the same fields, the same
strings (joint and frame names), a double in each numeric field. Only the numbers change, and
the timestamp, whose varints change length. A :class:`Layout` is the message as pieces —
constant bytes and slots — laid out once from the message's descriptor (field numbers and
types are taken from it, never written by hand); :meth:`Layout.packer` turns it into a
:class:`Packer` that writes the messages of N samples with a few numpy operations: the
constant bytes copied to every row, the doubles' little-endian bytes and the timestamp
scattered into their columns.

Every field is written, zeros included, in the order it is laid out: valid protobuf that any
parser reads back to the same message (proto3 parsers accept an explicit default value).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np
from google.protobuf.descriptor import Descriptor, FieldDescriptor

__all__ = ["Layout", "Packer", "timestamps"]

_VARINT = 0
_FIXED64 = 1
_LENGTH_DELIMITED = 2
_WIRE_TYPES = {
    FieldDescriptor.TYPE_DOUBLE: _FIXED64,
    FieldDescriptor.TYPE_STRING: _LENGTH_DELIMITED,
    FieldDescriptor.TYPE_MESSAGE: _LENGTH_DELIMITED,
}


def varint(n: int) -> bytes:
    """Base-128 varint of a non-negative integer (protobuf's encoding of int32/int64/uint)."""
    out = bytearray()
    while n > 0x7F:
        out.append((n & 0x7F) | 0x80)
        n >>= 7
    out.append(n)
    return bytes(out)


def _varint_sizes(v: np.ndarray) -> np.ndarray:
    """Bytes of the varint of each non-negative int64 (1 to 9)."""
    size = np.ones(v.shape, np.int64)
    for k in range(1, 9):
        size += v >> (7 * k) > 0
    return size


def _varint_columns(v: np.ndarray, size: int) -> np.ndarray:
    """The ``size``-byte varints of ``v``, whose varints all take ``size`` bytes: (len(v), size)."""
    out = np.empty((len(v), size), np.uint8)
    for k in range(size):
        out[:, k] = (v >> (7 * k)) & 0x7F | (0x80 if k < size - 1 else 0)
    return out


def timestamps(ns: np.ndarray) -> Iterator[tuple[slice | np.ndarray, np.ndarray]]:
    """``google.protobuf.Timestamp`` message bodies of times ``ns`` [ns] (int64, ≥ 0): seconds
    (field 1), nanos (field 2), both varints, both always written.

    Yields ``(rows, stamps)``: the rows of ``ns`` whose stamps have one layout of varints and
    their bodies, ``(len(rows), size)`` bytes; every row once.
    """
    if len(ns) == 0:
        return
    sec, nsec = np.divmod(ns, 1_000_000_000)
    sec_size, nsec_size = _varint_sizes(sec), _varint_sizes(nsec)
    code = sec_size * 16 + nsec_size
    rows_of: list[slice | np.ndarray]
    if code.min() == code.max():
        rows_of = [slice(None)]
    else:
        rows_of = [np.flatnonzero(code == c) for c in np.unique(code)]
    for rows in rows_of:
        a, b = int(sec_size[rows][0]), int(nsec_size[rows][0])
        out = np.empty((len(code[rows]), 2 + a + b), np.uint8)
        out[:, 0] = 0x08
        out[:, 1:1 + a] = _varint_columns(sec[rows], a)
        out[:, 1 + a] = 0x10
        out[:, 2 + a:] = _varint_columns(nsec[rows], b)
        yield rows, out


@dataclass(frozen=True)
class _Slot:
    """A value written at each sample: a double (8 bytes) or, for a timestamp, ``size`` bytes."""

    size: int
    index: int  # where its value is in the values given to :meth:`Packer.pack`
    label: str  # the field path, e.g. ``joints[elbow].velocity``
    is_time: bool = False


@dataclass
class Layout:
    """A message as constant bytes and slots, built field by field from its descriptor."""

    descriptor: Descriptor
    pieces: list[bytes | _Slot] = field(default_factory=list)

    def _tag(self, name: str, wire_type: int) -> bytes:
        fd = self.descriptor.fields_by_name.get(name)
        if fd is None:
            raise KeyError(f"{self.descriptor.full_name} has no field {name!r}")
        if _WIRE_TYPES.get(fd.type) != wire_type:
            raise TypeError(f"{self.descriptor.full_name}.{name} is not of the wire type "
                            f"{wire_type}")
        return varint(fd.number << 3 | wire_type)

    @property
    def size(self) -> int:
        """Bytes of the message body."""
        return sum(len(p) if isinstance(p, bytes) else p.size for p in self.pieces)

    def double(self, name: str, index: int, label: str) -> Layout:
        """A ``double`` field: ``values[index]`` at each sample, ``label`` its field path."""
        self.pieces += [self._tag(name, _FIXED64), _Slot(8, index, label)]
        return self

    def string(self, name: str, value: str) -> Layout:
        """A ``string`` field of constant value."""
        if not isinstance(value, str):
            raise ValueError(f"{self.descriptor.full_name}.{name} must be a string, got "
                             f"{value!r}")
        data = value.encode()
        self.pieces.append(self._tag(name, _LENGTH_DELIMITED) + varint(len(data)) + data)
        return self

    def timestamp(self, name: str, size: int) -> Layout:
        """A ``google.protobuf.Timestamp`` field: ``values[0]`` (``size`` bytes) at each sample."""
        self.pieces += [self._tag(name, _LENGTH_DELIMITED) + varint(size),
                        _Slot(size, 0, name, is_time=True)]
        return self

    def message(self, name: str) -> Layout:
        """An empty layout of the message type of field ``name``, to fill and :meth:`add`."""
        fd = self.descriptor.fields_by_name.get(name)
        if fd is None or fd.message_type is None:
            raise KeyError(f"{self.descriptor.full_name} has no message field {name!r}")
        return Layout(fd.message_type)

    def add(self, name: str, sub: Layout) -> Layout:
        """Field ``name`` (a message, or one item of a repeated message) holding ``sub``."""
        self.pieces += [self._tag(name, _LENGTH_DELIMITED) + varint(sub.size), *sub.pieces]
        return self

    def doubles(self, name: str, names: Sequence[str], first: int) -> Layout:
        """Field ``name``: a message of one double per name, ``values[first:]`` in order."""
        sub = self.message(name)
        for i, n in enumerate(names):
            sub.double(n, first + i, f"{name}.{n}")
        return self.add(name, sub)

    def packer(self) -> Packer:
        """The compiled layout."""
        template = bytearray()
        times: list[int] = []
        doubles: list[tuple[int, int, str]] = []  # (index, offset, label)
        for piece in self.pieces:
            if isinstance(piece, bytes):
                template += piece
                continue
            if piece.is_time:
                times.append(len(template))
            else:
                doubles.append((piece.index, len(template), piece.label))
            template += bytes(piece.size)
        doubles.sort()
        if [i for i, _, _ in doubles] != list(range(1, len(doubles) + 1)):
            raise ValueError(f"{self.descriptor.full_name}: the slots do not take values[1:] "
                             "once each")
        stamp_sizes = {p.size for p in self.pieces if isinstance(p, _Slot) and p.is_time}
        return Packer(bytes(template), times, stamp_sizes.pop() if stamp_sizes else 0,
                      [offset for _, offset, _ in doubles],
                      tuple(label for _, _, label in doubles))


class Packer:
    """Writes the messages of a fixed layout for a block of samples: their timestamp, then
    their doubles, one row per sample."""

    __slots__ = ("_columns", "_stamp_size", "_template", "_times", "labels", "size")

    def __init__(self, template: bytes, times: list[int], stamp_size: int,
                 offsets: list[int], labels: tuple[str, ...]) -> None:
        self.size = len(template)  # bytes of a message
        self._template = np.frombuffer(template, np.uint8)
        self._times = times  # where each timestamp body starts
        self._stamp_size = stamp_size
        # the byte columns of the doubles, in the order of their values
        self._columns = (np.asarray(offsets, np.intp)[:, None] + np.arange(8)).reshape(-1)
        self.labels = labels  # the field path of each double, in order

    def pack(self, stamps: np.ndarray, doubles: np.ndarray) -> list[bytes]:
        """The message of every row: ``stamps`` (N, stamp size) bytes as every timestamp,
        ``doubles`` (N, len(labels)) as the doubles."""
        n = len(doubles)
        out = np.empty((n, self.size), np.uint8)
        out[:] = self._template
        if self._columns.size:
            out[:, self._columns] = np.ascontiguousarray(doubles, "<f8").view(np.uint8)
        if self._times:
            if stamps.shape[1] != self._stamp_size:
                raise ValueError(f"timestamps of {stamps.shape[1]} bytes in a layout of "
                                 f"{self._stamp_size}")
            for start in self._times:
                out[:, start:start + self._stamp_size] = stamps
        data = out.tobytes()
        size = self.size
        return [data[i:i + size] for i in range(0, n * size, size)]
