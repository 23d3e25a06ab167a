"""Protobuf schemas of the MCAP topics: Foxglove's official ones, and ours built from names.

``foxglove.JointStates`` and ``foxglove.FrameTransforms`` are Foxglove's published schemas, taken
from the ``foxglove-schemas-protobuf`` package (never copied here). The others are ours
(``hybridtask.*``), one ``.proto`` file each, built from the task's names: each name becomes a
``double`` field, so Foxglove offers every value for plotting by name. A topic's schema record
holds a ``FileDescriptorSet`` of its file and every file it imports.

Field names: Foxglove's message paths (and protobuf) take ``[A-Za-z0-9_]+`` field names, so a
name is mapped by :func:`field_name`: every other character becomes ``_``, and a leading digit
gets a ``_`` in front (``constraint.pushing`` -> ``constraint_pushing``, ``2nd`` -> ``_2nd``).
Two names that map to the same field name are refused.

Once at the start: ``/tf_static`` (``foxglove.FrameTransforms``, built here by
:func:`static_frames_message`) and the descriptions, JSON ``{"data": text}`` messages of the
schema :data:`STRING_SCHEMA` (as ROS's ``std_msgs/String``, what Foxglove's URDF layer reads
on ``/robot_description``).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from typing import Any

from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.JointStates_pb2 import JointStates
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf import descriptor_pb2, descriptor_pool
from google.protobuf.descriptor import Descriptor, FileDescriptor
from google.protobuf.timestamp_pb2 import Timestamp

__all__ = [
    "FRAME_TRANSFORMS",
    "JOINT_STATES",
    "STRING_JSONSCHEMA",
    "STRING_SCHEMA",
    "TF_STATIC",
    "OwnSchemas",
    "field_name",
    "field_names",
    "file_descriptor_set",
    "static_frames_message",
]

JOINT_STATES: Descriptor = JointStates.DESCRIPTOR
FRAME_TRANSFORMS: Descriptor = FrameTransforms.DESCRIPTOR

TF_STATIC = "/tf_static"
STRING_SCHEMA = "std_msgs/String"
STRING_JSONSCHEMA: dict[str, Any] = {
    "title": STRING_SCHEMA, "type": "object",
    "properties": {"data": {"type": "string"}}, "required": ["data"],
}
_NS = 1_000_000_000

_NOT_FIELD_CHAR = re.compile(r"[^A-Za-z0-9_]")
_TIMESTAMP = Timestamp.DESCRIPTOR.full_name
_VECTOR3 = Vector3.DESCRIPTOR.full_name


def field_name(name: str) -> str:
    """The protobuf field name of a name: ``[A-Za-z0-9_]`` kept, anything else -> ``_``."""
    out = _NOT_FIELD_CHAR.sub("_", name)
    return f"_{out}" if out[:1].isdigit() else out


def field_names(names: Sequence[str], what: str) -> tuple[str, ...]:
    """:func:`field_name` of each name; two names mapping to one field are a ``ValueError``."""
    seen: dict[str, str] = {}
    for n in names:
        f = field_name(n)
        if f in seen:
            raise ValueError(f"{what}: the names {seen[f]!r} and {n!r} are both logged as the "
                             f"field {f!r} (a field name keeps only [A-Za-z0-9_])")
        seen[f] = n
    return tuple(seen)


def _files(descriptor: Descriptor) -> list[FileDescriptor]:
    """The message's file and every file it imports, each after its imports."""
    out: list[FileDescriptor] = []

    def visit(f: FileDescriptor) -> None:
        if f in out:
            return
        for dep in f.dependencies:
            visit(dep)
        out.append(f)

    visit(descriptor.file)
    return out


def file_descriptor_set(descriptor: Descriptor) -> bytes:
    """The schema record's data of a message type: a serialized ``FileDescriptorSet``."""
    fds = descriptor_pb2.FileDescriptorSet()
    for f in _files(descriptor):
        f.CopyToProto(fds.file.add())
    return fds.SerializeToString()


_DOUBLE = descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE
_STRING = descriptor_pb2.FieldDescriptorProto.TYPE_STRING
_MESSAGE = descriptor_pb2.FieldDescriptorProto.TYPE_MESSAGE


def _field(msg: descriptor_pb2.DescriptorProto, name: str, kind: str) -> None:
    """Add field ``name`` to ``msg``: ``double``, ``string`` or a message type's full name."""
    f = msg.field.add(name=name, number=len(msg.field) + 1,
                      label=descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL)
    if kind == "double":
        f.type = _DOUBLE
    elif kind == "string":
        f.type = _STRING
    else:
        f.type, f.type_name = _MESSAGE, f".{kind}"


class OwnSchemas:
    """Our ``hybridtask.*`` message types, built from the task's (mapped) names.

    Each schema is a ``hybridtask/<Name>.proto`` file in a pool of its own, so that two logs
    of different tasks never share a definition.
    """

    PACKAGE = "hybridtask"

    def __init__(self, *, coordinates: Sequence[str], active: Sequence[str],
                 reaction: Sequence[str], desired: Sequence[str], checks: Sequence[str]) -> None:
        self._pool = descriptor_pool.DescriptorPool()
        for dep in (Timestamp.DESCRIPTOR, Vector3.DESCRIPTOR):
            for f in _files(dep):
                proto = descriptor_pb2.FileDescriptorProto()
                f.CopyToProto(proto)
                self._pool.Add(proto)
        stamp = ("timestamp", _TIMESTAMP)
        self._add("EnvironmentState", [stamp], [("Coordinates", [
            ("s", coordinates), ("s_dot", coordinates), ("s_ddot", coordinates)])])
        self._add("ContactWrench", [stamp, ("frame_id", "string"), ("wrench", "Wrench")],
                  [], wrench=True)
        self._add("ContactLambda", [stamp], [("Active", [("active", active)]),
                                            ("Reaction", [("reaction", reaction)])])
        self._add("TaskDesired", [stamp], [("Values", [("values", desired)])])
        self._add("Checks", [stamp], [("Values", [("values", checks)])])

    def _add(self, name: str, fields: list[tuple[str, str]],
             groups: list[tuple[str, list[tuple[str, Sequence[str]]]]],
             wrench: bool = False) -> None:
        proto = descriptor_pb2.FileDescriptorProto(
            name=f"{self.PACKAGE}/{name}.proto", package=self.PACKAGE, syntax="proto3",
            dependency=[Timestamp.DESCRIPTOR.file.name]
            + ([Vector3.DESCRIPTOR.file.name] if wrench else []),
        )
        msg = proto.message_type.add(name=name)
        full = f"{self.PACKAGE}.{name}"
        for field, kind in fields:
            if kind == "Wrench":
                nested = msg.nested_type.add(name="Wrench")
                _field(nested, "force", _VECTOR3)
                _field(nested, "torque", _VECTOR3)
                kind = f"{full}.Wrench"
            _field(msg, field, kind)
        for type_name, members in groups:
            nested = msg.nested_type.add(name=type_name)
            for n in members[0][1]:
                _field(nested, n, "double")
            for field, _ in members:
                _field(msg, field, f"{full}.{type_name}")
        self._pool.Add(proto)

    def __getitem__(self, schema_name: str) -> Descriptor:
        """The message type of a schema name, e.g. ``hybridtask.Checks``."""
        return self._pool.FindMessageTypeByName(schema_name)


def static_frames_message(frames: Sequence[tuple[str, str, Sequence[float], Sequence[float]]]
                          ) -> Callable[[int], bytes]:
    """The ``/tf_static`` message of ``(parent, child, translation xyz [m], rotation xyzw)``
    transforms, as a function of its time [ns]; a NaN or inf is a ``ValueError``."""
    for _, child, xyz, xyzw in frames:
        if len(xyz) != 3 or len(xyzw) != 4 or not all(map(math.isfinite, (*xyz, *xyzw))):
            raise ValueError(f"static_frames[{child}]: expected 3 and 4 finite numbers, got "
                             f"{list(xyz)} and {list(xyzw)}")

    def message(ns: int) -> bytes:
        stamp = Timestamp(seconds=ns // _NS, nanos=ns % _NS)
        return FrameTransforms(transforms=[FrameTransform(
            timestamp=stamp, parent_frame_id=parent, child_frame_id=child,
            translation=Vector3(x=xyz[0], y=xyz[1], z=xyz[2]),
            rotation=Quaternion(x=xyzw[0], y=xyzw[1], z=xyzw[2], w=xyzw[3]))
            for parent, child, xyz, xyzw in frames]).SerializeToString(deterministic=True)

    return message
