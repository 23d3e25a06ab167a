"""Decoding a channel's messages to dicts: JSON as it is, protobuf by the schema in the file."""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.descriptor import Descriptor, FieldDescriptor
from google.protobuf.message import Message as ProtoMessage
from mcap.records import Channel, Schema

__all__ = ["decoder", "message_fields", "message_type"]

_TIMESTAMP = "google.protobuf.Timestamp"


def message_type(schema: Schema) -> Descriptor:
    """The message type a protobuf schema record names, from its ``FileDescriptorSet``."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for proto in fds.file:
        pool.Add(proto)
    return pool.FindMessageTypeByName(schema.name)


def _converter(descriptor: Descriptor, done: dict[str, Callable[[Any], Any]]
               ) -> Callable[[Any], Any]:
    """A function from a message of this type to a dict of every field (recursive types are
    followed only as far as the data goes: an unset message field is ``None``)."""
    name = descriptor.full_name
    if name in done:
        return done[name]
    if name == _TIMESTAMP:
        done[name] = lambda m: {"sec": m.seconds, "nsec": m.nanos}
        return done[name]
    fields: list[tuple[str, bool, bool, Callable[[Any], Any] | None]] = []

    def convert(m: Any) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for fname, repeated, singular_message, sub in fields:
            value = getattr(m, fname)
            if sub is None:
                out[fname] = list(value) if repeated else value
            elif repeated:
                out[fname] = [sub(v) for v in value]
            else:
                out[fname] = sub(value) if not singular_message or m.HasField(fname) else None
        return out

    done[name] = convert
    for fd in descriptor.fields:
        is_message = fd.type == FieldDescriptor.TYPE_MESSAGE
        sub = _converter(fd.message_type, done) if is_message else None
        fields.append((fd.name, fd.is_repeated, is_message and not fd.is_repeated, sub))
    return convert


def decoder(channel: Channel, schema: Schema | None) -> Callable[[bytes], Any]:
    """The function decoding one message of ``channel`` to a dict (JSON or protobuf)."""
    if channel.message_encoding == "json":
        return json.loads
    if channel.message_encoding == "protobuf" and schema is not None and (
            schema.encoding == "protobuf"):
        descriptor = message_type(schema)
        parse = message_factory.GetMessageClass(descriptor).FromString
        convert = _converter(descriptor, {})

        def decode(data: bytes) -> Any:
            message: ProtoMessage = parse(data)
            return convert(message)

        return decode
    raise ValueError(
        f"channel {channel.topic} has the message encoding {channel.message_encoding!r} with a "
        f"{getattr(schema, 'encoding', 'missing')!r} schema; expected json, or protobuf with "
        "a protobuf schema"
    )


def message_fields(schema: Schema) -> list[str]:
    """The field paths of a protobuf schema's messages, as :func:`~hybridtask.log.log_arrays`
    takes them (a repeated field adds no index; a timestamp is ``.sec`` and ``.nsec``)."""
    out: list[str] = []

    def walk(d: Descriptor, prefix: str, seen: tuple[str, ...]) -> None:
        if d.full_name == _TIMESTAMP:
            out.extend((f"{prefix}.sec", f"{prefix}.nsec"))
            return
        for fd in d.fields:
            path = f"{prefix}.{fd.name}" if prefix else fd.name
            if fd.type != FieldDescriptor.TYPE_MESSAGE:
                out.append(path)
            elif fd.message_type.full_name not in seen:
                walk(fd.message_type, path, (*seen, fd.message_type.full_name))

    walk(message_type(schema), "", (schema.name,))
    return out
