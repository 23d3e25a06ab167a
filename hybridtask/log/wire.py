"""Protobuf wire format of fixed-layout messages, packed a block of samples at a time.

Every message hybridtask logs has the same layout at every sample: the same fields, the same
strings (joint and frame names), a double in each numeric field. Only the numbers change, and
the timestamp, whose varints change length. A :class:`Layout` is the message as pieces —
constant bytes and slots — laid out once from the message's descriptor (field numbers and
types are taken from it, never written by hand); a :class:`Packer` compiles layouts (one
per topic) and writes their messages for N samples with a few numpy operations: the constant
bytes copied to every row, the doubles' little-endian bytes and the timestamp scattered into
their columns.

Every field is written, zeros included, in the order it is laid out: valid protobuf that any
parser reads back to the same message (proto3 parsers accept an explicit default value).
"""

from __future__ import annotations

import itertools
import struct
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from functools import cache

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


_VARINT_LIMITS = np.array([1 << (7 * k) for k in range(1, 9)], np.int64)


@cache
def _stamp_pattern(a: int, b: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per byte of a timestamp body of an ``a``-byte seconds and a ``b``-byte nanos varint:
    whether its value is the seconds, its shift, the mask kept and the bits added (tags,
    continuation bits)."""
    seconds = [True] * (1 + a) + [False] * (1 + b)
    shift = [0, *range(0, 7 * a, 7), 0, *range(0, 7 * b, 7)]
    keep = [0, *[0x7F] * a, 0, *[0x7F] * b]
    add = [0x08, *[0x80] * (a - 1), 0, 0x10, *[0x80] * (b - 1), 0]
    return np.array(seconds), np.array(shift), np.array(keep), np.array(add)


def timestamps(ns: np.ndarray) -> Iterator[tuple[slice, np.ndarray]]:
    """``google.protobuf.Timestamp`` message bodies of times ``ns`` [ns] (int64, ≥ 0): seconds
    (field 1), nanos (field 2), both varints, both always written.

    Yields ``(rows, stamps)``: each run of consecutive rows whose varints have the same sizes
    (a few for sorted times), and their bodies, ``(rows, size)`` bytes.
    """
    if len(ns) == 0:
        return
    sec, nsec = np.divmod(ns, 1_000_000_000)
    # 16 × (bytes of the seconds' varint − 1) + bytes of the nanos' varint − 1
    code = (np.searchsorted(_VARINT_LIMITS, sec, side="right") * 16
            + np.searchsorted(_VARINT_LIMITS, nsec, side="right"))
    cuts = [0, *(np.flatnonzero(code[1:] != code[:-1]) + 1).tolist(), len(ns)]
    for a, b in itertools.pairwise(cuts):
        high, low = divmod(int(code[a]), 16)
        seconds, shift, keep, add = _stamp_pattern(high + 1, low + 1)
        values = np.where(seconds, sec[a:b, None], nsec[a:b, None])
        yield slice(a, b), ((values >> shift) & keep | add).astype(np.uint8)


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

    def constant(self, name: str, value: float) -> Layout:
        """A ``double`` field of constant value."""
        self.pieces.append(self._tag(name, _FIXED64) + struct.pack("<d", value))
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


class Packer:
    """Writes the messages of fixed layouts (one message of each) for a block of samples: their
    timestamp, then their doubles, one row per sample."""

    __slots__ = ("_columns", "_stamp_size", "_template", "_times", "bounds", "labels", "size",
                 "starts")

    def __init__(self, layouts: Sequence[Layout]) -> None:
        """The layouts compiled, their messages one after the other; the doubles of each take
        ``values[1:]`` once each, those of all are given in the order of the layouts."""
        template = bytearray()
        self._times: list[int] = []  # where each timestamp body starts
        self.bounds: list[tuple[int, int]] = []  # each message's bytes in a row
        doubles: list[tuple[int, int, str]] = []  # (index, offset, label)
        stamp_sizes = set()
        for layout in layouts:
            start, first, found = len(template), len(doubles), []
            for piece in layout.pieces:
                if isinstance(piece, _Slot):
                    if piece.is_time:
                        self._times.append(len(template))
                        stamp_sizes.add(piece.size)
                    else:
                        found.append(piece.index)
                        doubles.append((first + piece.index, len(template), piece.label))
                    template += bytes(piece.size)
                else:
                    template += piece
            if sorted(found) != list(range(1, len(found) + 1)):
                raise ValueError(f"{layout.descriptor.full_name}: the slots do not take "
                                 "values[1:] once each")
            self.bounds.append((start, len(template)))
        if len(stamp_sizes) > 1:
            raise ValueError(f"timestamps of different sizes {sorted(stamp_sizes)}")
        self._finish(template, doubles, stamp_sizes.pop() if stamp_sizes else 0)

    def _finish(self, template: bytearray, doubles: list[tuple[int, int, str]],
                stamp_size: int) -> None:
        """The row template and the byte columns of its doubles (``(index, offset, label)``)
        and stamps (at :attr:`_times`, ``stamp_size`` bytes each)."""
        self._stamp_size = stamp_size
        doubles.sort()
        self.size = len(template)  # bytes of a row
        self.starts = np.array([a for a, _ in self.bounds])  # where each message starts
        self._template = np.frombuffer(bytes(template), np.uint8)
        # the byte columns of the doubles, in the order of their values, then of the stamps
        offsets = np.array([offset for _, offset, _ in doubles], np.intp)
        self._columns = np.concatenate([
            (offsets[:, None] + np.arange(8)).reshape(-1),
            *(np.arange(start, start + stamp_size) for start in self._times)])
        self.labels = tuple(label for _, _, label in doubles)  # each double's field path

    def pack(self, stamps: np.ndarray, doubles: np.ndarray) -> bytes:
        """The messages of every row, row after row (each message at :attr:`bounds` in its
        row of :attr:`size` bytes): ``stamps`` (N, stamp size) bytes as every timestamp,
        ``doubles`` (N, len(labels)) as the doubles."""
        if self._times and stamps.shape[1] != self._stamp_size:
            raise ValueError(f"timestamps of {stamps.shape[1]} bytes in a layout of "
                             f"{self._stamp_size}")
        out = np.empty((len(doubles), self.size), np.uint8)
        out[:] = self._template
        out[:, self._columns] = np.concatenate(
            [np.ascontiguousarray(doubles, "<f8").view(np.uint8), *[stamps] * len(self._times)],
            axis=1)
        return out.tobytes()
