"""CDR (XCDR1, little endian: ROS 2's ``cdr`` message encoding) of fixed-layout messages,
packed a block of samples at a time.

A ROS 2 message hybridtask logs has the same layout at every sample: its strings and array
lengths are constant, each number a float64 and each stamp a ``builtin_interfaces/Time``
(int32 sec, uint32 nanosec): 8 bytes, whatever the time. A :class:`CdrLayout` is the message
written once with zeros in its slots (alignment counted from the end of the 4-byte
encapsulation header, as ROS 2 does); a :class:`CdrPacker` is protobuf's
:class:`~hybridtask.log.wire.Packer` built from such layouts: it writes the messages of N
samples with a few numpy operations.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np

from hybridtask.log.wire import Packer

__all__ = ["CdrLayout", "CdrPacker", "stamps"]

_HEADER = b"\x00\x01\x00\x00"  # CDR_LE encapsulation, no options
_NS = 1_000_000_000
_MAX_SEC = 1 << 31  # builtin_interfaces/Time.sec is an int32


class CdrLayout:
    """A message as constant bytes and slots, written field by field in declaration order."""

    def __init__(self, name: str) -> None:
        self.name = name  # the message type, for errors
        self.data = bytearray(_HEADER)
        self.doubles: list[tuple[int, int, str]] = []  # (index, offset, label)
        self.stamps: list[int] = []  # where each stamp starts

    def _align(self, size: int) -> None:
        self.data += bytes(-(len(self.data) - len(_HEADER)) % size)

    def uint32(self, value: int) -> CdrLayout:
        """A constant ``uint32`` (a sequence's length, a ``MultiArrayDimension.size``)."""
        self._align(4)
        self.data += struct.pack("<I", value)
        return self

    def string(self, value: str) -> CdrLayout:
        """A constant ``string``: its length with the NUL, its UTF-8 bytes, the NUL."""
        data = value.encode()
        self.uint32(len(data) + 1)
        self.data += data + b"\x00"
        return self

    def strings(self, values: Sequence[str]) -> CdrLayout:
        """A constant ``string[]``."""
        self.uint32(len(values))
        for v in values:
            self.string(v)
        return self

    def stamp(self) -> CdrLayout:
        """A ``builtin_interfaces/Time``: the sample's time at each sample."""
        self._align(4)
        self.stamps.append(len(self.data))
        self.data += bytes(8)
        return self

    def header(self, frame_id: str) -> CdrLayout:
        """A ``std_msgs/Header``: the sample's time, ``frame_id``."""
        return self.stamp().string(frame_id)

    def double(self, index: int, label: str) -> CdrLayout:
        """A ``float64``: ``values[index]`` at each sample, ``label`` its field path."""
        self._align(8)
        self.doubles.append((index, len(self.data), label))
        self.data += bytes(8)
        return self

    def doubles_array(self, first: int, labels: Sequence[str]) -> CdrLayout:
        """A ``float64[]`` of ``len(labels)`` entries: ``values[first:]`` in order."""
        self.uint32(len(labels))
        for i, label in enumerate(labels):
            self.double(first + i, label)
        return self


def stamps(ns: np.ndarray) -> np.ndarray:
    """``builtin_interfaces/Time`` of times ``ns`` (N,) [ns] ≥ 0: (N, 8) bytes, int32 sec
    then uint32 nanosec."""
    sec, nsec = np.divmod(np.asarray(ns, np.int64), _NS)
    if len(sec) and int(sec.max()) >= _MAX_SEC:
        raise ValueError(f"sample time {int(sec.max())} s is too late for a ROS 2 stamp")
    out = np.empty((len(sec), 2), "<u4")
    out[:, 0], out[:, 1] = sec, nsec
    return out.view(np.uint8)


class CdrPacker(Packer):
    """:class:`~hybridtask.log.wire.Packer` of CDR layouts: the same :meth:`pack`, given the
    :func:`stamps` of the samples."""

    __slots__ = ()

    def __init__(self, layouts: Sequence[CdrLayout]) -> None:
        """The layouts compiled, their messages one after the other; the doubles of each take
        ``values[0:]`` once each, those of all are given in the order of the layouts."""
        template = bytearray()
        doubles: list[tuple[int, int, str]] = []  # (index, offset, label)
        self._times = []  # where each stamp starts
        self.bounds = []
        for layout in layouts:
            start, first = len(template), len(doubles)
            if sorted(i for i, _, _ in layout.doubles) != list(range(len(layout.doubles))):
                raise ValueError(f"{layout.name}: the slots do not take values[0:] once each")
            doubles += [(first + i, start + offset, label) for i, offset, label in layout.doubles]
            self._times += [start + offset for offset in layout.stamps]
            template += layout.data
            self.bounds.append((start, len(template)))
        self._finish(template, doubles, 8)
