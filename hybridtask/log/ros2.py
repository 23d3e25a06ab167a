"""The ``ros2`` profile of the log: the same samples as ROS 2 messages, for ``ros2 bag play``.

The MCAP header's profile is ``ros2``; every schema is a complete ROS 2 message definition
(encoding ``ros2msg``, :mod:`hybridtask.log.ros2_msgs`), every message CDR (encoding ``cdr``,
packed a block at a time by :mod:`hybridtask.log.cdr`). Only standard message types are used
(``ros2 bag play`` needs each type installed). Topics, one message each per sample at
log_time = publish_time = header stamp = the simulated time [ns]:

- ``/joint_states`` (``sensor_msgs/msg/JointState``): ``name``, ``position`` q [rad, m],
  ``velocity`` q̇, ``effort`` u [N·m, N];
- ``/joint_states/acceleration`` (``std_msgs/msg/Float64MultiArray``): q̈ by joint;
- ``/tf`` (``tf2_msgs/msg/TFMessage``): the frames of the foxglove profile's ``/tf``,
  ``header.frame_id`` the parent;
- ``/contact/wrench`` (``geometry_msgs/msg/WrenchStamped``): the contact wrench in ``world``;
- ``/environment/state``, ``/contact/lambda``, ``/task/desired``, ``/checks``
  (``std_msgs/msg/Float64MultiArray``): the foxglove profile's fields, in its order.

A ``Float64MultiArray`` has one dimension whose ``label`` names its entries, comma-separated:
the field paths of the foxglove profile (``s.s_K``, ``s_dot.s_K``, ``active.f_t``,
``reaction.f_b``) or the names (joints, desired values, checks). ``/robot_description``
(``std_msgs/msg/String``): the URDF once, at t = 0. The metadata and attachments are the
foxglove profile's; the header's library is hybridtask's (its generator mark).
"""

from __future__ import annotations

import collections
import itertools
import operator
from collections.abc import Callable, Hashable, Mapping, Sequence
from importlib.metadata import version
from typing import IO, Any

import numpy as np
from mcap.writer import CompressionType, Writer

from hybridtask import __version__ as hybridtask_version
from hybridtask.errors import TaskFileError
from hybridtask.log.cdr import CdrLayout, CdrPacker, stamps
from hybridtask.log.ros2_msgs import message_definition
from hybridtask.log.topics import Block, Names, Topic
from hybridtask.log.writer import McapLogWriter

__all__ = ["LOG_PROFILES", "ROS2_TOPICS", "Ros2LogWriter", "log_writer_class"]

_AXES = ("x", "y", "z")
_QUATERNION = ("x", "y", "z", "w")
_ARRAY = "std_msgs/msg/Float64MultiArray"
_STRING = "std_msgs/msg/String"
_STAMP = 8  # bytes of a builtin_interfaces/Time


class Ros2Topic(Topic):
    """A topic of the ``ros2`` profile: ``schema`` is its ROS 2 message type; :meth:`cdr` its
    message's layout (built once per :meth:`~hybridtask.log.topics.Topic.key`)."""

    def cdr(self, names: Names, block: Block) -> CdrLayout:
        raise NotImplementedError


class JointStateTopic(Ros2Topic):
    """``/joint_states``: q, q̇ and u of every joint, by name (JointState has no q̈)."""

    topic = "/joint_states"
    schema = "sensor_msgs/msg/JointState"

    def doubles(self, block: Block) -> np.ndarray:
        return np.concatenate((block.q, block.qdot, block.u), axis=1)

    def cdr(self, names: Names, block: Block) -> CdrLayout:
        out = CdrLayout(self.schema).header("").strings(names.joints)
        n = len(names.joints)
        for k, f in enumerate(("position", "velocity", "effort")):
            out.doubles_array(k * n, [f"{f}[{j}]" for j in names.joints])
        return out


class TFMessageTopic(Ros2Topic):
    """``/tf``: every frame in its parent, translation [m] and rotation (quaternion)."""

    topic = "/tf"
    schema = "tf2_msgs/msg/TFMessage"

    def key(self, block: Block, stamp_size: int) -> Hashable:
        return block.frames

    def doubles(self, block: Block) -> np.ndarray:
        return block.poses

    def cdr(self, names: Names, block: Block) -> CdrLayout:
        out = CdrLayout(self.schema).uint32(len(block.frames))
        for k, (child, parent) in enumerate(block.frames):
            out.header(parent).string(child)
            path = f"transforms[{child}].transform"
            for i, axis in enumerate(_AXES):
                out.double(7 * k + i, f"{path}.translation.{axis}")
            for i, c in enumerate(_QUATERNION):
                out.double(7 * k + 3 + i, f"{path}.rotation.{c}")
        return out


class WrenchStampedTopic(Ros2Topic):
    """``/contact/wrench``: the contact wrench in ``world``, force [N], torque [N·m]."""

    topic = "/contact/wrench"
    schema = "geometry_msgs/msg/WrenchStamped"

    def doubles(self, block: Block) -> np.ndarray:
        return block.wrench6

    def cdr(self, names: Names, block: Block) -> CdrLayout:
        out = CdrLayout(self.schema).header("world")
        for k, part in enumerate(("force", "torque")):
            for i, axis in enumerate(_AXES):
                out.double(3 * k + i, f"wrench.{part}.{axis}")
        return out


class ArrayTopic(Ros2Topic):
    """A ``std_msgs/msg/Float64MultiArray`` of named entries: one dimension, its label the
    entries' names joined by commas, size = stride = their count, data_offset 0."""

    schema = _ARRAY

    def entries(self, names: Names) -> tuple[str, ...]:
        raise NotImplementedError

    def cdr(self, names: Names, block: Block) -> CdrLayout:
        entries = self.entries(names)
        return (CdrLayout(self.schema).uint32(1).string(",".join(entries))
                .uint32(len(entries)).uint32(len(entries)).uint32(0)
                .doubles_array(0, [f"data[{e}]" for e in entries]))


def _paths(parts: Sequence[str], names: Sequence[str]) -> tuple[str, ...]:
    return tuple(f"{p}.{n}" for p in parts for n in names)


class AccelerationTopic(ArrayTopic):
    """``/joint_states/acceleration``: q̈ [rad/s², m/s²] by joint."""

    topic = "/joint_states/acceleration"

    def entries(self, names: Names) -> tuple[str, ...]:
        return names.joints

    def doubles(self, block: Block) -> np.ndarray:
        return block.qddot


class EnvironmentTopic(ArrayTopic):
    """``/environment/state``: s, ṡ, s̈ by coordinate (``s.<name>``, ``s_dot.<name>``, …)."""

    topic = "/environment/state"

    def entries(self, names: Names) -> tuple[str, ...]:
        return _paths(("s", "s_dot", "s_ddot"), names.coordinates)

    def doubles(self, block: Block) -> np.ndarray:
        return np.concatenate((block.s, block.sdot, block.sddot), axis=1)


class LambdaTopic(ArrayTopic):
    """``/contact/lambda``: λ_A then λ_R [N, N·m] (``active.<name>``, ``reaction.<name>``)."""

    topic = "/contact/lambda"

    def entries(self, names: Names) -> tuple[str, ...]:
        return _paths(("active",), names.active) + _paths(("reaction",), names.reaction)

    def doubles(self, block: Block) -> np.ndarray:
        return np.concatenate((block.lambda_A, block.lambda_R), axis=1)


class DesiredTopic(ArrayTopic):
    """``/task/desired``: the desired values by name."""

    topic = "/task/desired"

    def entries(self, names: Names) -> tuple[str, ...]:
        return names.desired

    def doubles(self, block: Block) -> np.ndarray:
        return block.desired


class ChecksTopic(ArrayTopic):
    """``/checks``: the value of every check at the sample, by name."""

    topic = "/checks"

    def entries(self, names: Names) -> tuple[str, ...]:
        return names.checks

    def doubles(self, block: Block) -> np.ndarray:
        return block.checks


ROS2_TOPICS: tuple[Ros2Topic, ...] = (
    JointStateTopic(), AccelerationTopic(), TFMessageTopic(), EnvironmentTopic(),
    WrenchStampedTopic(), LambdaTopic(), DesiredTopic(), ChecksTopic(),
)


def ros2_library() -> str:
    """Who wrote the log: hybridtask's and the ``mcap`` library's versions."""
    return f"hybridtask {hybridtask_version}; mcap {version('mcap')}"


class _Ros2Mcap:
    """The ``mcap`` library's writer (profile ``ros2``) behind the calls
    :class:`~hybridtask.log.writer.McapLogWriter` makes of the SDK's, and ROS 2 channels."""

    def __init__(self, sink: IO[bytes], chunk_size: int, library: str) -> None:
        self._writer = Writer(sink, chunk_size=chunk_size, compression=CompressionType.ZSTD,
                              enable_crcs=True, enable_data_crcs=True)
        self._writer.start(profile="ros2", library=library)
        self._schemas: dict[str, int] = {}

    def channel(self, topic: str, type_name: str) -> Callable[[bytes, int], None]:
        """Register ``topic`` of ROS 2 type ``type_name``; its ``log(data, log_time)``."""
        schema = self._schemas.get(type_name)
        if schema is None:
            schema = self._schemas[type_name] = self._writer.register_schema(
                type_name, "ros2msg", message_definition(type_name).encode())
        channel = self._writer.register_channel(topic, "cdr", schema)
        add = self._writer.add_message

        def log(data: bytes, log_time: int) -> None:
            add(channel, log_time, data, log_time)

        return log

    def attach(self, *, log_time: int, create_time: int, name: str, media_type: str,
               data: bytes) -> None:
        self._writer.add_attachment(create_time, log_time, name, media_type, data)

    def write_metadata(self, name: str, metadata: Mapping[str, str]) -> None:
        self._writer.add_metadata(name, dict(metadata))

    def close(self) -> None:
        self._writer.finish()


class Ros2LogWriter(McapLogWriter):
    """:class:`~hybridtask.log.writer.McapLogWriter` (the same arguments, checks, atomic
    file) writing the ``ros2`` profile; ``robot_description``: the URDF text published on
    ``/robot_description`` at t = 0 (``None``: no such topic)."""

    def __init__(self, path: Any, *, robot_description: str | None = None,
                 library: str | None = None, **kwargs: Any) -> None:
        self._robot_description = robot_description
        super().__init__(path, library=ros2_library() if library is None else library,
                         **kwargs)

    def _open(self, sink: Any, chunk_size: int) -> _Ros2Mcap:
        return _Ros2Mcap(sink, chunk_size, self._library)

    def _register_all(self) -> None:
        """Register every topic's schema and channel, once; write ``/robot_description``."""
        names = Names(joints=self._joints, coordinates=self._coords, active=self._active,
                      reaction=self._reaction, desired=self._desired or (),
                      checks=self._checks)
        for what in ("joints", "coordinates", "active", "reaction", "desired", "checks"):
            bad = [n for n in getattr(names, what) if "," in n]
            if bad:
                raise ValueError(f"{what}: the ros2 profile's array labels separate names by "
                                 f"commas; these have one: {bad}")
        start = self._start_ns
        if self._robot_description is not None:
            self._mcap.channel("/robot_description", _STRING)(
                bytes(CdrLayout(_STRING).string(self._robot_description).data), start)
        if self._static_frames:  # the constant transforms, once, as /tf's TFMessage
            static = Block.static(tuple((child, parent) for parent, child, *_ in
                                        self._static_frames),
                                  np.array([[*xyz, *xyzw] for *_, xyz, xyzw in
                                            self._static_frames], dtype=float).reshape(1, -1))
            packer = CdrPacker([TFMessageTopic().cdr(Names((), (), (), (), (), ()), static)])
            data = packer.pack(stamps(np.array([start], dtype=np.int64)), static.poses)
            self._mcap.channel("/tf_static", TFMessageTopic.schema)(bytes(data), start)
        self._channels = [(topic, self._mcap.channel(topic.topic, topic.schema))
                          for topic in ROS2_TOPICS]
        self._names = names

    def _layouts(self, block: Block, stamp_size: int) -> CdrPacker:
        assert self._names is not None
        names = self._names
        return CdrPacker([topic.cdr(names, block) for topic, _ in self._channels
                          if isinstance(topic, Ros2Topic)])

    def _log(self, ns: np.ndarray, block: Block, doubles: np.ndarray) -> None:
        """Pack the messages of the samples at times ``ns`` [ns], then log them in order:
        sample after sample, topic after topic."""
        times = ns + self._start_ns  # the log's times: the simulated ones from --start-time
        packer = self._packer(block, _STAMP)
        data = packer.pack(stamps(times), doubles)
        ends = (np.arange(0, len(data), packer.size)[:, None] + packer.starts).ravel().tolist()
        ends.append(len(data))
        messages = map(data.__getitem__, map(slice, ends, itertools.islice(ends, 1, None)))
        logs = [log for _, log in self._channels] * len(ns)
        try:
            collections.deque(map(operator.call, logs, messages,
                                  np.repeat(times, len(self._channels)).tolist()), maxlen=0)
        except OSError as err:  # the disk is full, the file system went away
            self._write_failed(err)
        self._last_ns = int(ns[-1])


LOG_PROFILES: dict[str, type[McapLogWriter]] = {"foxglove": McapLogWriter,
                                                 "ros2": Ros2LogWriter}


def log_writer_class(profile: str) -> type[McapLogWriter]:
    """The writer of a log profile (``foxglove``, ``ros2``); another is an input error."""
    try:
        return LOG_PROFILES[profile]
    except KeyError:
        raise TaskFileError(None, f"unknown log profile '{profile}'. Available profiles: "
                            f"{', '.join(LOG_PROFILES)}") from None
