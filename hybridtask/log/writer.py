"""Streaming, atomic MCAP writer of a task's samples (README: MCAP output)."""

from __future__ import annotations

import contextlib
import json
import math
import os
import weakref
from collections.abc import Callable, Mapping, Sequence
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np
from mcap.writer import CompressionType, Writer

from hybridtask import __version__ as hybridtask_version
from hybridtask.errors import NumericalError, TaskFileError
from hybridtask.inputs import reason_of
from hybridtask.log.schemas import SCHEMA_NAMES, build_schemas
from hybridtask.outputs import file_mode, fsync_dir, temporary_beside

__all__ = ["SUMMARY_METADATA", "McapLogWriter", "default_library"]

SUMMARY_METADATA = "hybridtask.summary"
_NS = 1_000_000_000
_SEQ_MASK = 0xFFFFFFFF

# One encoder for every message: the same output as
# json.dumps(msg, allow_nan=False, separators=(",", ":")), without building an encoder per call.
_ENCODE = json.JSONEncoder(allow_nan=False, separators=(",", ":"), check_circular=False).encode


def _mcap_version() -> str:
    try:
        return version("mcap")
    except PackageNotFoundError:  # pragma: no cover - mcap installed from a source tree
        return "unknown"


def default_library() -> str:
    """The header's ``library``: hybridtask's and mcap's versions."""
    return f"hybridtask {hybridtask_version}; mcap {_mcap_version()}"


def _compression() -> CompressionType:
    try:
        import zstandard  # noqa: F401
    except ImportError:
        try:
            import lz4.frame  # noqa: F401
        except ImportError:
            return CompressionType.NONE
        return CompressionType.LZ4
    return CompressionType.ZSTD


def _names(names: Sequence[str], what: str) -> tuple[str, ...]:
    out = tuple(names)
    for n in out:
        if not isinstance(n, str) or not n:
            raise ValueError(f"{what}: every name must be a non-empty string, got {n!r}")
    if len(set(out)) != len(out):
        dup = sorted({n for n in out if out.count(n) > 1})
        raise ValueError(f"{what}: duplicate names {dup}")
    return out


def _floats(x: Any, n: int, what: str) -> list[float]:
    """A length-``n`` list of Python floats (numpy arrays converted once with ``tolist``)."""
    if isinstance(x, np.ndarray):
        v = (x if x.ndim == 1 else x.reshape(-1)).tolist()
    else:
        v = [float(a) for a in x]
    if len(v) != n:
        raise ValueError(f"{what}: expected {n} values, got {len(v)}")
    return v


def _named(names: tuple[str, ...], values: Mapping[str, Any], what: str) -> dict[str, float]:
    if len(values) != len(names):
        raise ValueError(f"{what}: expected the names {list(names)}, got {list(values)}")
    try:
        return {n: float(values[n]) for n in names}
    except KeyError as e:
        raise ValueError(f"{what}: missing {e.args[0]!r}; expected {list(names)}") from None


def _find_nonfinite(obj: Any, path: str) -> tuple[str, float] | None:
    """The first non-finite float of a message and its path, e.g. ``joints[elbow].velocity``."""
    if isinstance(obj, float):
        return None if math.isfinite(obj) else (path, obj)
    if isinstance(obj, dict):
        for k, v in obj.items():
            hit = _find_nonfinite(v, f"{path}.{k}" if path else str(k))
            if hit:
                return hit
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            label = v.get("name", v.get("child_frame_id", i)) if isinstance(v, dict) else i
            hit = _find_nonfinite(v, f"{path}[{label}]")
            if hit:
                return hit
    return None


def _json_ready(obj: Any) -> Any:
    """Summary values as JSON: numpy types converted, non-finite floats as strings."""
    if isinstance(obj, Mapping):
        return {str(k): _json_ready(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return _json_ready(obj.tolist())
    if isinstance(obj, list | tuple):
        return [_json_ready(v) for v in obj]
    if isinstance(obj, np.generic):
        return _json_ready(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return str(obj)
    return obj


def _pass_fail(value: Any) -> str | None:
    if isinstance(value, bool | np.bool_):
        return "pass" if value else "fail"
    if isinstance(value, Mapping) and isinstance(value.get("passed"), bool | np.bool_):
        return "pass" if value["passed"] else "fail"
    return None


def summary_metadata(summary: Mapping[str, Any]) -> dict[str, str]:
    """The ``hybridtask.summary`` metadata: all of it as JSON under ``summary``, plus flat
    ``passed`` and ``check.<name>`` = ``pass``/``fail`` keys when the summary has them."""
    ready = _json_ready(summary)
    out = {"summary": json.dumps(ready, allow_nan=False, separators=(",", ":"))}
    if isinstance(ready.get("passed"), bool):
        out["passed"] = "true" if ready["passed"] else "false"
    checks = summary.get("checks")
    items: list[tuple[str, Any]] = []
    if isinstance(checks, Mapping):
        items = [(str(k), v) for k, v in checks.items()]
    elif isinstance(checks, list | tuple):
        items = [(str(c["name"]), c) for c in checks if isinstance(c, Mapping) and "name" in c]
    for name, value in items:
        verdict = _pass_fail(value)
        if verdict is not None:
            out[f"check.{name}"] = verdict
    return out


def _discard(file: IO[bytes], tmp: str) -> None:
    try:
        with contextlib.suppress(OSError):  # a full disk fails the last flush too
            file.close()
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


class McapLogWriter:
    """Writes one message per topic and sample to an MCAP file, atomically.

    The file is written to a temporary file beside ``path`` and renamed to ``path`` by
    :meth:`close` (or a clean exit of the ``with`` block); an exception inside the block,
    or :meth:`abort`, removes the temporary file and leaves ``path`` untouched. Messages are
    streamed to disk in compressed chunks: memory does not grow with the number of samples.

    Args:
        path: the final ``.mcap`` file.
        joint_names: names of the robot's joints, in the order of ``q``.
        coordinate_names: names of the environment's coordinates, in the order of ``s``.
        active_names, reaction_names: names of the entries of ``lambda_A`` and ``lambda_R``.
        check_names: names of the checks logged on ``/checks`` every sample.
        desired_names: names logged on ``/task/desired``; ``None`` takes the first sample's.
        attachments: ``(name, media_type, data)`` written at close (task file, URDF).
        library: the MCAP header's ``library``.
        guard: called right before the rename onto ``path``; it raises to refuse it
            (:meth:`hybridtask.outputs.Output.check`).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        joint_names: Sequence[str],
        coordinate_names: Sequence[str],
        active_names: Sequence[str],
        reaction_names: Sequence[str],
        check_names: Sequence[str],
        desired_names: Sequence[str] | None = None,
        attachments: Sequence[tuple[str, str, bytes]] = (),
        library: str | None = None,
        chunk_size: int = 1024 * 1024,
        guard: Callable[[], None] | None = None,
    ) -> None:
        self.path = Path(path)
        self._joints = _names(joint_names, "joint_names")
        self._coords = _names(coordinate_names, "coordinate_names")
        self._active = _names(active_names, "active_names")
        self._reaction = _names(reaction_names, "reaction_names")
        self._checks = _names(check_names, "check_names")
        self._desired = None if desired_names is None else _names(desired_names, "desired_names")
        self._attachments = [(str(n), str(m), bytes(d)) for n, m, d in attachments]
        self._last_ns = -1
        self._seq = 0
        self._state = "open"  # "open", "closed" (renamed to path) or "aborted"
        self._guard = guard
        fd, name = temporary_beside(self.path)
        file = os.fdopen(fd, "wb")
        self._file = file
        self.temp_path = Path(name)
        self._finalizer = weakref.finalize(self, _discard, file, name)
        try:
            self._writer = Writer(
                file, chunk_size=chunk_size, compression=_compression(),
                enable_crcs=True, enable_data_crcs=True,
            )
            self._writer.start(profile="", library=default_library() if library is None
                               else library)
            self._channels: dict[str, int] = {}
            if self._desired is not None:
                self._register_all()
        except BaseException:
            self.abort()
            raise

    # -- channels --------------------------------------------------------------------------

    def _register_all(self) -> None:
        """Register every schema and channel, once (at the start, or at the first sample
        when the desired names come from it)."""
        schemas = build_schemas(
            coordinate_names=self._coords, active_names=self._active,
            reaction_names=self._reaction, desired_names=self._desired or (),
            check_names=self._checks,
        )
        for topic, name in SCHEMA_NAMES.items():
            data = json.dumps(schemas[topic], ensure_ascii=False, separators=(",", ":"))
            schema_id = self._writer.register_schema(
                name=name, encoding="jsonschema", data=data.encode()
            )
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="json", schema_id=schema_id
            )

    # -- samples ---------------------------------------------------------------------------

    @property
    def samples_written(self) -> int:
        return self._seq

    def write_sample(
        self,
        t: float,
        *,
        q: Any,
        qdot: Any,
        qddot: Any,
        u: Any,
        frames: Mapping[str, tuple[Any, Any, str]],
        s: Any,
        sdot: Any,
        sddot: Any,
        wrench6: Any,
        lambda_A: Any,
        lambda_R: Any,
        desired: Mapping[str, float],
        checks: Mapping[str, float],
    ) -> None:
        """Write one sample at simulated time ``t`` [s]: one message on every topic.

        log_time = publish_time = round(t·1e9) ns. Arrays may be numpy arrays or sequences;
        ``frames`` maps a child frame to ``(position xyz, quaternion xyzw, parent frame)``.
        A NaN or inf anywhere raises :class:`NumericalError` naming the topic and field,
        and nothing of the sample is written.
        """
        if self._state != "open":
            raise RuntimeError(f"{self.path}: the log writer is {self._state}")
        if not math.isfinite(t):
            raise NumericalError("MCAP log", f"non-finite sample time t={t}")
        ns = round(t * _NS)
        if ns < 0 or ns < self._last_ns:
            raise ValueError(
                f"sample time t={t} s is negative or before the previous sample "
                f"({self._last_ns / _NS} s)"
            )
        sec, nsec = divmod(ns, _NS)
        stamp = {"sec": sec, "nsec": nsec}

        n = len(self._joints)
        qv = _floats(q, n, "q")
        qdv = _floats(qdot, n, "qdot")
        qddv = _floats(qddot, n, "qddot")
        uv = _floats(u, n, "u")
        joints = [
            {"name": nm, "position": a, "velocity": b, "acceleration": c, "effort": d}
            for nm, a, b, c, d in zip(self._joints, qv, qdv, qddv, uv, strict=True)
        ]
        transforms = []
        for child, (pos, quat, parent) in frames.items():
            px, py, pz = _floats(pos, 3, f"frames[{child}] position")
            rx, ry, rz, rw = _floats(quat, 4, f"frames[{child}] quaternion")
            if not isinstance(parent, str):
                raise ValueError(f"frames[{child}]: the parent frame must be a string")
            transforms.append({
                "timestamp": stamp, "parent_frame_id": parent, "child_frame_id": child,
                "translation": {"x": px, "y": py, "z": pz},
                "rotation": {"x": rx, "y": ry, "z": rz, "w": rw},
            })
        e = len(self._coords)
        coords = self._coords
        fx, fy, fz, tx, ty, tz = _floats(wrench6, 6, "wrench6")
        if not self._channels:
            self._desired = _names(list(desired), "desired")
            self._register_all()
        desired_names = self._desired or ()

        messages = (
            ("/joint_states", {"timestamp": stamp, "joints": joints}),
            ("/tf", {"transforms": transforms}),
            ("/environment/state", {
                "timestamp": stamp,
                "s": dict(zip(coords, _floats(s, e, "s"), strict=True)),
                "s_dot": dict(zip(coords, _floats(sdot, e, "sdot"), strict=True)),
                "s_ddot": dict(zip(coords, _floats(sddot, e, "sddot"), strict=True)),
            }),
            ("/contact/wrench", {
                "timestamp": stamp, "frame_id": "world",
                "wrench": {"force": {"x": fx, "y": fy, "z": fz},
                           "torque": {"x": tx, "y": ty, "z": tz}},
            }),
            ("/contact/lambda", {
                "timestamp": stamp,
                "active": dict(zip(self._active, _floats(
                    lambda_A, len(self._active), "lambda_A"), strict=True)),
                "reaction": dict(zip(self._reaction, _floats(
                    lambda_R, len(self._reaction), "lambda_R"), strict=True)),
            }),
            ("/task/desired", {
                "timestamp": stamp, "values": _named(desired_names, desired, "desired"),
            }),
            ("/checks", {"timestamp": stamp, "values": _named(self._checks, checks, "checks")}),
        )
        # Serialise everything first: a NaN anywhere leaves the sample unwritten.
        encoded = []
        for topic, msg in messages:
            try:
                encoded.append((self._channels[topic], _ENCODE(msg).encode()))
            except ValueError:
                hit = _find_nonfinite(msg, "")
                if hit is None:
                    raise
                raise NumericalError(
                    f"MCAP log topic {topic}",
                    f"non-finite value {hit[1]} in field '{hit[0]}' at t={t} s "
                    "(the sample was not written)",
                ) from None
        seq = self._seq & _SEQ_MASK
        add = self._writer.add_message
        try:
            for channel, data in encoded:
                add(channel_id=channel, log_time=ns, data=data, publish_time=ns, sequence=seq)
        except OSError as e:  # the disk is full, the file system went away, ...
            self.abort()
            raise TaskFileError(None, f"cannot write {self.path}: {reason_of(e)}") from e
        self._last_ns = ns
        self._seq += 1

    # -- closing ---------------------------------------------------------------------------

    def close(self, summary: Mapping[str, Any] | None = None) -> Path:
        """Write the summary metadata and the attachments, finish, fsync and rename.

        Returns the final path. On any failure the temporary file is removed and the
        final path is left as it was.
        """
        if self._state == "closed":
            return self.path
        if self._state == "aborted":
            raise RuntimeError(f"{self.path}: the log writer was aborted")
        try:
            if not self._channels:
                self._register_all()
            for name, media_type, data in self._attachments:
                self._writer.add_attachment(
                    create_time=0, log_time=0, name=name, media_type=media_type, data=data
                )
            self._writer.add_metadata(SUMMARY_METADATA, summary_metadata(summary or {}))
            self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
            os.chmod(self.temp_path, file_mode())
            self._file.close()
            if self._guard is not None:
                self._guard()
            os.replace(self.temp_path, self.path)
        except OSError as e:
            self.abort()
            raise TaskFileError(None, f"cannot write {self.path}: {reason_of(e)}") from e
        except BaseException:
            self.abort()
            raise
        self._state = "closed"
        self._finalizer.detach()
        fsync_dir(self.path.parent)
        return self.path

    def abort(self) -> None:
        """Drop the log: remove the temporary file; the final path is left untouched."""
        if self._state == "open":
            self._state = "aborted"
        self._finalizer()

    def __enter__(self) -> McapLogWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
