"""Protobuf wire format of fixed-layout messages, packed by one ``struct`` call per message.

Every message hybridtask logs has the same layout at every sample: the same fields, the same
strings (joint and frame names), a double in each numeric field. Only the numbers change, and
the timestamp, whose varints change length. A :class:`Layout` is the message as pieces —
constant bytes and slots — laid out once from the message's descriptor (field numbers and
types are taken from it, never written by hand); :meth:`Layout.packer` turns it into a
:class:`Packer` that writes one message from the slots' values.

Every field is written, zeros included, in the order it is laid out: valid protobuf that any
parser reads back to the same message (proto3 parsers accept an explicit default value).
"""

from __future__ import annotations

import operator
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field

from google.protobuf.descriptor import Descriptor, FieldDescriptor

__all__ = ["Layout", "Packer", "timestamp_bytes"]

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


def timestamp_bytes(sec: int, nsec: int) -> bytes:
    """A ``google.protobuf.Timestamp`` message body: seconds (field 1), nanos (field 2)."""
    return b"\x08" + varint(sec) + b"\x10" + varint(nsec)


@dataclass(frozen=True)
class _Slot:
    """A value written at each sample: a double (8 bytes) or, for a timestamp, ``size`` bytes."""

    size: int
    index: int  # where its value is in the values given to :meth:`Packer.pack`
    label: str  # the field path, e.g. ``joints[elbow].velocity``
    is_time: bool = False

    @property
    def code(self) -> str:
        return f"{self.size}s" if self.is_time else "d"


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
        consts: list[bytes] = [b""]
        slots: list[_Slot] = []
        for piece in self.pieces:
            if isinstance(piece, bytes):
                consts[-1] += piece
            else:
                slots.append(piece)
                consts.append(b"")
        fmt = "<" + "".join(f"{len(c)}s{s.code}" for c, s in zip(consts, slots, strict=False))
        fmt += f"{len(consts[-1])}s"
        args: list[bytes | float] = []
        for c in consts[:-1]:
            args += [c, 0.0]
        args.append(consts[-1])
        doubles = sorted((s.index, s.label) for s in slots if not s.is_time)
        if [i for i, _ in doubles] != list(range(1, len(doubles) + 1)):
            raise ValueError(f"{self.descriptor.full_name}: the slots do not take values[1:] "
                             "once each")
        return Packer(struct.Struct(fmt), args, [s.index for s in slots],
                      tuple(label for _, label in doubles))


class Packer:
    """Writes one message of a fixed layout from ``values``: the timestamp, then the doubles."""

    __slots__ = ("_args", "_pick", "_struct", "labels")

    def __init__(self, st: struct.Struct, args: list[bytes | float], order: list[int],
                 labels: tuple[str, ...]) -> None:
        self._struct = st
        self._args = args
        self._pick = operator.itemgetter(*order) if len(order) > 1 else (
            lambda v: (v[order[0]],) if order else ())
        self.labels = labels  # the field path of values[1:], in order

    def pack(self, values: Sequence[bytes | float]) -> bytes:
        """The message with ``values[0]`` as every timestamp and ``values[1:]`` as doubles."""
        args = self._args
        args[1::2] = self._pick(values)
        return self._struct.pack(*args)
