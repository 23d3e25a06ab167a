"""Streaming, atomic MCAP writer of a task's samples: protobuf messages, the Foxglove SDK.

The messages of a block of samples are packed at once from their topic's fixed layout
(:mod:`hybridtask.log.wire`) and handed one by one as bytes to the Foxglove SDK's MCAP writer
(``foxglove-sdk``, a Rust core), which chunks, compresses (zstd) and checksums the file. The
SDK writes no wall-clock time: the same samples give the same bytes.
"""

from __future__ import annotations

import collections
import contextlib
import itertools
import json
import math
import operator
import os
import weakref
from collections.abc import Callable, Mapping, Sequence
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import foxglove
import numpy as np
from foxglove.mcap import MCAPCompression, MCAPWriteOptions

from hybridtask import __version__ as hybridtask_version
from hybridtask.errors import NumericalError, TaskFileError
from hybridtask.inputs import reason_of
from hybridtask.log.schemas import (
    FRAME_TRANSFORMS,
    STRING_JSONSCHEMA,
    STRING_SCHEMA,
    TF_STATIC,
    OwnSchemas,
    field_names,
    file_descriptor_set,
    static_frames_message,
)
from hybridtask.log.topics import TOPICS, Block, Names, Topic
from hybridtask.log.wire import Packer, timestamps
from hybridtask.outputs import file_mode, fsync_dir, signals_deferred, temporary_beside
from hybridtask.trajectory import json_ready

__all__ = ["SUMMARY_METADATA", "McapLogWriter", "default_library"]

SUMMARY_METADATA = "hybridtask.summary"
# The MCAP header's profile: hybridtask's generator mark (hybridtask.outputs recognises its own
# files by it), since the header's library is the SDK's.
PROFILE = "hybridtask"
_NS = 1_000_000_000
_ROWS = 64  # samples packed at once: larger buffers would cost fresh memory pages each time


def _sdk_version() -> str:
    try:
        return version("foxglove-sdk")
    except PackageNotFoundError:  # pragma: no cover - the SDK installed from a source tree
        return "unknown"


def default_library() -> str:
    """Who wrote the log: hybridtask's and the Foxglove SDK's versions (the MCAP header's
    ``library`` is the SDK's own, so this goes in the ``hybridtask.summary`` metadata)."""
    return f"hybridtask {hybridtask_version}; foxglove-sdk {_sdk_version()}"


def _names(names: Sequence[str], what: str) -> tuple[str, ...]:
    out = tuple(names)
    for n in out:
        if not isinstance(n, str) or not n:
            raise ValueError(f"{what}: every name must be a non-empty string, got {n!r}")
    if len(set(out)) != len(out):
        dup = sorted({n for n in out if out.count(n) > 1})
        raise ValueError(f"{what}: duplicate names {dup}")
    return out


def _numbers(x: Any, what: str) -> np.ndarray:
    """``x`` as a float64 array; integers and booleans are numbers, anything else is not."""
    a = x if isinstance(x, np.ndarray) else np.asarray(x)
    if a.dtype.kind not in "biuf":
        bad = [v for v in a.reshape(-1).tolist() if not isinstance(v, int | float)]
        if bad:
            raise ValueError(f"{what}: {bad[0]!r} is not a number; expected numbers")
        if a.dtype.kind != "O":
            raise ValueError(f"{what}: expected numbers, got an array of {a.dtype}")
    return a.astype(np.float64, copy=False)


def _floats(x: Any, n: int, what: str) -> list[Any]:
    """The ``n`` numbers of an array or a list, as a list (numpy arrays with ``tolist``)."""
    if type(x) is list:
        v = x
    elif isinstance(x, np.ndarray):
        v = (x if x.ndim == 1 else x.reshape(-1)).tolist()
    else:
        v = list(x)
    if len(v) != n:
        raise ValueError(f"{what}: expected {n} values, got {len(v)}")
    return v


def _rows(x: Any, shape: tuple[int, ...], what: str) -> np.ndarray:
    """An array of a block, of shape ``shape`` (one row per sample)."""
    a = _numbers(x, what)
    if a.shape != shape:
        raise ValueError(f"{what}: expected an array of shape {shape}, got {a.shape}")
    return a


def _named(names: tuple[str, ...], values: Mapping[str, Any], what: str) -> list[Any]:
    """The values of ``names`` in order; exactly these names are expected."""
    if len(values) != len(names):
        raise ValueError(f"{what}: expected the names {list(names)}, got {list(values)}")
    try:
        return [values[n] for n in names]
    except KeyError as e:
        raise ValueError(f"{what}: missing {e.args[0]!r}; expected {list(names)}") from None


def _frames(frames: Mapping[str, tuple[Any, Any, str]]) -> tuple[tuple[tuple[str, str], ...],
                                                                list[Any]]:
    """``((child, parent), ...)`` and the 7 pose numbers of every frame."""
    keys = []
    poses: list[Any] = []
    for child, (pos, quat, parent) in frames.items():
        if len(pos) != 3 or len(quat) != 4:
            raise ValueError(f"frames[{child}]: expected a position of 3 values and a "
                             f"quaternion of 4, got {len(pos)} and {len(quat)}")
        keys.append((child, parent))
        poses.extend(pos.tolist() if isinstance(pos, np.ndarray) else pos)
        poses.extend(quat.tolist() if isinstance(quat, np.ndarray) else quat)
    return tuple(keys), poses


def _block(frames: tuple[tuple[str, str], ...], rows: np.ndarray,
           widths: Mapping[str, int]) -> Block:
    """The samples ``rows`` (one a row: the numbers of each field of :class:`Block` in turn,
    ``widths`` of them) as a block."""
    views, first = {}, 0
    for what, width in widths.items():
        views[what] = rows[:, first:first + width]
        first += width
    return Block(frames=frames, **views)


def _frame_pairs(names: Sequence[str] | None,
                 parents: Sequence[str] | None) -> tuple[tuple[str, str], ...] | None:
    """``((child, parent), ...)`` of the frames given at construction."""
    if names is None:
        if parents is not None:
            raise ValueError("frame_parents given without frame_names")
        return None
    children = _names(names, "frame_names")
    parents = ("world",) * len(children) if parents is None else tuple(parents)
    if len(parents) != len(children):
        raise ValueError(f"frame_parents: expected {len(children)} names, got {len(parents)}")
    for n in parents:
        if not isinstance(n, str) or not n:
            raise ValueError(f"frame_parents: every name must be a non-empty string, got {n!r}")
    return tuple(zip(children, parents, strict=True))


def _pass_fail(value: Any) -> str | None:
    if isinstance(value, bool | np.bool_):
        return "pass" if value else "fail"
    if isinstance(value, Mapping) and isinstance(value.get("passed"), bool | np.bool_):
        return "pass" if value["passed"] else "fail"
    return None


def summary_metadata(summary: Mapping[str, Any]) -> dict[str, str]:
    """The ``hybridtask.summary`` metadata: all of it as JSON under ``summary``, plus flat
    ``passed`` and ``check.<name>`` = ``pass``/``fail`` keys when the summary has them."""
    ready = json_ready(summary)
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


class _Sink:
    """The file as the SDK writes it, keeping the first ``OSError`` (the SDK reports it as a
    ``RuntimeError``, or only in its own log): a full disk is then reported as such."""

    def __init__(self, file: IO[bytes]) -> None:
        self._file = file
        self.error: OSError | None = None

    def write(self, data: bytes | bytearray) -> int:
        try:
            return self._file.write(data)
        except OSError as e:
            self.error = self.error or e
            raise

    def seek(self, offset: int, whence: int = os.SEEK_SET) -> int:
        return self._file.seek(offset, whence)

    def tell(self) -> int:
        return self._file.tell()

    def flush(self) -> None:
        try:
            self._file.flush()
        except OSError as e:
            self.error = self.error or e
            raise


def _discard(file: IO[bytes], tmp: str, mcap: list[Any]) -> None:
    """Close the SDK's writer (its summary goes to a file about to go), the file, remove it;
    a second interrupt waits until this cleanup is done."""
    with signals_deferred():
        try:
            with contextlib.suppress(Exception):
                if mcap:
                    mcap.pop().close()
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
        desired_names: names logged on ``/task/desired``; ``None`` takes the first sample's
            (:meth:`write_sample` only).
        frame_names: the child frames of ``/tf`` written by :meth:`write_block`, in the order
            of its frame arrays (``None``: :meth:`write_block` cannot be used).
        frame_parents: their parent frames (``None``: ``world`` for every frame).
        static_frames: ``(parent, child, translation xyz [m], rotation xyzw)`` of the constant
            transforms, one ``/tf_static`` message at the start.
        descriptions: ``(topic, text)`` written once at the start as the JSON ``{"data":
            text}`` (``/robot_description``: the URDF, for Foxglove's URDF layer).
        start_ns: the log time of t = 0 [ns since the Unix epoch]; 0 (the default) keeps the
            file's bytes a function of the samples alone.
        attachments: ``(name, media_type, data)`` written at close (task file, URDF).
        library: who wrote the log, the ``library`` key of the ``hybridtask.summary``
            metadata (default :func:`default_library`).
        chunk_size: uncompressed size at which a chunk is closed [bytes].
        guard: called right before the rename onto ``path``; it raises to refuse it
            (:meth:`hybridtask.outputs.Output.check`).
        extra_topics: topics logged after :data:`~hybridtask.log.topics.TOPICS` by
            :meth:`write_block` only (``/scene``: :class:`hybridtask.log.scene.SceneTopic`).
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
        frame_names: Sequence[str] | None = None,
        frame_parents: Sequence[str] | None = None,
        static_frames: Sequence[tuple[str, str, Sequence[float], Sequence[float]]] = (),
        descriptions: Sequence[tuple[str, str]] = (),
        start_ns: int = 0,
        attachments: Sequence[tuple[str, str, bytes]] = (),
        library: str | None = None,
        chunk_size: int = 1024 * 1024,
        guard: Callable[[], None] | None = None,
        extra_topics: Sequence[Topic] = (),
    ) -> None:
        self.path = Path(path)
        self._topics = (*TOPICS, *extra_topics)
        self._joints = _names(joint_names, "joint_names")
        self._coords = _names(coordinate_names, "coordinate_names")
        self._active = _names(active_names, "active_names")
        self._reaction = _names(reaction_names, "reaction_names")
        self._checks = _names(check_names, "check_names")
        self._desired = None if desired_names is None else _names(desired_names, "desired_names")
        self._frames = _frame_pairs(frame_names, frame_parents)
        self._static = static_frames_message(static_frames) if static_frames else None
        self._static_frames = tuple(static_frames)  # (parent, child, xyz, xyzw)
        self._descriptions = [(str(topic), str(text)) for topic, text in descriptions]
        if not 0 <= start_ns < 1 << 62:
            raise ValueError(f"start_ns: expected 0 <= start_ns < 2**62, got {start_ns}")
        self._start_ns = int(start_ns)
        self._attachments = [(str(n), str(m), bytes(d)) for n, m, d in attachments]
        self._library = default_library() if library is None else library
        self._last_ns = -1  # the log time of the last sample accepted [ns]
        # samples accepted by write_sample, written as a block of _ROWS (or by the next
        # write_block, or close): their times [ns], /tf frames and numbers
        self._queue: list[tuple[int, tuple[tuple[str, str], ...], np.ndarray]] = []
        self._state = "open"  # "open", "closed" (renamed to path) or "aborted"
        self._guard = guard
        # The temporary file, the SDK's writer on it and their removal come into being
        # together: an interrupt between two of them would leave a file behind, or a writer
        # that writes to a closed file when it is collected.
        with signals_deferred():
            fd, name = temporary_beside(self.path)
            file = os.fdopen(fd, "wb")
            self._file = file
            self.temp_path = Path(name)
            self._mcap_ref: list[Any] = []  # the SDK's writer, for the finalizer to close
            self._finalizer = weakref.finalize(self, _discard, file, name, self._mcap_ref)
            try:
                self._sink = _Sink(file)
                self._mcap = self._open(self._sink, chunk_size)
                self._mcap_ref.append(self._mcap)
            except BaseException:
                self.abort()
                raise
        try:
            self._channels: list[tuple[Topic, Callable[..., None]]] = []
            self._packers: dict[Any, Packer] = {}
            self._last: tuple[Any, Packer | None] = (None, None)
            self._names: Names | None = None
            if self._desired is not None:
                self._register_all()
        except BaseException:
            self.abort()
            raise

    def _open(self, sink: _Sink, chunk_size: int) -> Any:
        """The MCAP writer on ``sink`` (the Foxglove SDK's): zstd chunks of ``chunk_size``
        [bytes] uncompressed, every CRC."""
        options = MCAPWriteOptions(
            compression=MCAPCompression.Zstd, profile=PROFILE, chunk_size=chunk_size,
            calculate_chunk_crcs=True, calculate_data_section_crc=True,
            calculate_summary_section_crc=True, calculate_attachment_crcs=True,
            compression_threads=0,  # in this thread: no thread pool per log
        )
        self._context = foxglove.Context()
        return foxglove.open_mcap(sink, context=self._context, writer_options=options)

    # -- channels --------------------------------------------------------------------------

    def _register_all(self) -> None:
        """Register every topic's schema and channel, once (at the start, or at the first
        sample when the desired names come from it)."""
        desired = self._desired or ()
        names = Names(
            joints=self._joints, coordinates=field_names(self._coords, "coordinate_names"),
            active=field_names(self._active, "active_names"),
            reaction=field_names(self._reaction, "reaction_names"),
            desired=field_names(desired, "desired_names"),
            checks=field_names(self._checks, "check_names"),
        )
        own = OwnSchemas(coordinates=names.coordinates, active=names.active,
                         reaction=names.reaction, desired=names.desired, checks=names.checks)
        self._messages = []
        for topic in self._topics:
            message = topic.message_type(own)
            schema = foxglove.Schema(name=topic.schema, encoding="protobuf",
                                     data=file_descriptor_set(message))
            channel = foxglove.Channel(topic.topic, schema=schema, message_encoding="protobuf",
                                       context=self._context)
            self._channels.append((topic, channel.base.log))
            self._messages.append(message)
        self._names = names
        self._write_once()

    def _write_once(self) -> None:
        """The messages of the start: ``/tf_static`` and the descriptions (JSON)."""
        start = self._start_ns
        once: list[tuple[foxglove.Channel, bytes]] = []
        if self._static is not None:
            message = self._static(start)
            schema = foxglove.Schema(name=FRAME_TRANSFORMS.full_name, encoding="protobuf",
                                     data=file_descriptor_set(FRAME_TRANSFORMS))
            once.append((foxglove.Channel(TF_STATIC, schema=schema, message_encoding="protobuf",
                                          context=self._context), message))
        for topic, text in self._descriptions:
            schema = foxglove.Schema(name=STRING_SCHEMA, encoding="jsonschema",
                                     data=json.dumps(STRING_JSONSCHEMA).encode())
            data = json.dumps({"data": text}, separators=(",", ":")).encode()
            once.append((foxglove.Channel(topic, schema=schema, message_encoding="json",
                                          context=self._context), data))
        with signals_deferred():  # the SDK writes through Python callbacks (see _log)
            for channel, data in once:
                channel.base.log(data, start)

    def _layouts(self, block: Block, stamp_size: int) -> Packer:
        """The messages of all topics for this block's layout, compiled."""
        assert self._names is not None
        return Packer([topic.layout(message, self._names, block, stamp_size)
                       for (topic, _), message in zip(self._channels, self._messages,
                                                      strict=True)])

    def _packer(self, block: Block, stamp_size: int) -> Packer:
        """The packer of this block's layout (the last one's, most often)."""
        key = tuple(topic.key(block, stamp_size) for topic, _ in self._channels)
        last_key, last = self._last
        if last is not None and key == last_key:
            return last
        packer = self._packers.get(key)
        if packer is None:
            packer = self._packers[key] = self._layouts(block, stamp_size)
        self._last = (key, packer)
        return packer

    # -- samples ---------------------------------------------------------------------------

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
        and nothing of the sample is written. The sample is checked here and written with
        the next ones as one block (of 64, or at the next :meth:`write_block` or
        :meth:`close`): the bytes of :meth:`write_block` of one sample; an error of the
        file itself (a full disk) is raised by the call that writes the block.
        """
        self._check_open()
        if len(self._topics) > len(TOPICS):
            raise ValueError("write_sample does not log the extra topics: use write_block")
        ns, error = self._times([t])
        if error is not None:
            raise error
        n, e = len(self._joints), len(self._coords)
        tf_keys, poses = _frames(frames)
        if not self._channels:
            self._desired = _names(list(desired), "desired")
            self._register_all()
        parts = {
            "q": _floats(q, n, "q"), "qdot": _floats(qdot, n, "qdot"),
            "qddot": _floats(qddot, n, "qddot"), "u": _floats(u, n, "u"), "poses": poses,
            "s": _floats(s, e, "s"), "sdot": _floats(sdot, e, "sdot"),
            "sddot": _floats(sddot, e, "sddot"), "wrench6": _floats(wrench6, 6, "wrench6"),
            "lambda_A": _floats(lambda_A, len(self._active), "lambda_A"),
            "lambda_R": _floats(lambda_R, len(self._reaction), "lambda_R"),
            "desired": _named(self._desired or (), desired, "desired"),
            "checks": _named(self._checks, checks, "checks"),
        }
        try:
            row = _numbers([v for part in parts.values() for v in part], "")[None, :]
        except ValueError:
            for what, part in parts.items():
                _numbers(part, "frames" if what == "poses" else what)
            raise
        if not np.isfinite(row).all():
            block = _block(tf_keys, row, {what: len(part) for what, part in parts.items()})
            doubles = self._doubles(block)
            raise self._nonfinite(block, doubles, np.isfinite(doubles), [t])
        if self._queue and self._queue[-1][1] != tf_keys:
            self._flush()  # another layout of /tf
        self._queue.append((ns[0], tf_keys, row))
        self._last_ns = ns[0]
        if len(self._queue) == _ROWS:
            self._flush()

    def _flush(self) -> None:
        """Write the samples queued by :meth:`write_sample` (checked already), as a block."""
        queue, self._queue = self._queue, []
        if queue:
            frames = queue[0][1]
            block = _block(frames, np.concatenate([row for *_, row in queue]),
                           self._widths(frames))
            self._log(np.array([ns for ns, _, _ in queue], np.int64), block,
                      self._doubles(block))

    def write_block(
        self,
        t: Any,
        *,
        q: Any,
        qdot: Any,
        qddot: Any,
        u: Any,
        frame_positions: Any,
        frame_quaternions: Any,
        s: Any,
        sdot: Any,
        sddot: Any,
        wrench6: Any,
        lambda_A: Any,
        lambda_R: Any,
        desired: Any,
        checks: Any,
        scene: Any = None,
    ) -> None:
        """Write N samples at simulated times ``t`` (N,) [s]: one message on every topic each.

        One row per sample: ``q``, ``qdot``, ``qddot``, ``u`` (N, joints); ``frame_positions``
        (N, frames, 3) [m] and ``frame_quaternions`` (N, frames, 4) xyzw of the frames given
        at construction; ``s``, ``sdot``, ``sddot`` (N, coordinates); ``wrench6`` (N, 6);
        ``lambda_A``, ``lambda_R`` (N, active), (N, reaction); ``desired``, ``checks``
        (N, names) in the order of ``desired_names``, ``check_names``; ``scene`` (N, ·) the
        numbers of the extra topics (:func:`hybridtask.log.scene.scene_doubles`). The bytes
        are those of :meth:`write_sample` called for each sample in turn; so is an error: the
        samples before it are written, and neither the sample it names nor any after it.
        """
        self._check_open()
        self._flush()
        if not self._channels or self._frames is None:
            raise ValueError("write_block needs the desired_names and the frame_names at "
                             "construction")
        times = _numbers(t, "t")
        if times.ndim != 1:
            raise ValueError(f"t: expected an array of shape (N,), got {times.shape}")
        m = len(times)
        n, e, k = len(self._joints), len(self._coords), len(self._frames)
        positions = _rows(frame_positions, (m, k, 3), "frame_positions")
        quaternions = _rows(frame_quaternions, (m, k, 4), "frame_quaternions")
        block = Block(
            q=_rows(q, (m, n), "q"), qdot=_rows(qdot, (m, n), "qdot"),
            qddot=_rows(qddot, (m, n), "qddot"), u=_rows(u, (m, n), "u"),
            frames=self._frames,
            poses=np.concatenate((positions, quaternions), axis=2).reshape(m, 7 * k),
            s=_rows(s, (m, e), "s"), sdot=_rows(sdot, (m, e), "sdot"),
            sddot=_rows(sddot, (m, e), "sddot"), wrench6=_rows(wrench6, (m, 6), "wrench6"),
            lambda_A=_rows(lambda_A, (m, len(self._active)), "lambda_A"),
            lambda_R=_rows(lambda_R, (m, len(self._reaction)), "lambda_R"),
            desired=_rows(desired, (m, len(self._desired or ())), "desired"),
            checks=_rows(checks, (m, len(self._checks)), "checks"),
        )
        if len(self._topics) > len(TOPICS):
            if scene is None:
                raise ValueError("scene: the extra topics' numbers are needed")
            block.scene = _numbers(scene, "scene")
            if block.scene.ndim != 2 or len(block.scene) != m:
                raise ValueError(f"scene: expected an array of {m} rows, got {block.scene.shape}")
        self._write(times.tolist(), block)

    def _check_open(self) -> None:
        if self._state != "open":
            raise RuntimeError(f"{self.path}: the log writer is {self._state}")

    def _times(self, t: list[Any]) -> tuple[list[int], Exception | None]:
        """The log times [ns] of the samples up to the first whose time is refused, and the
        error refusing it (``None`` if none is)."""
        out: list[int] = []
        last = self._last_ns
        for x in t:
            if not math.isfinite(x):
                return out, NumericalError("MCAP log", f"non-finite sample time t={x}")
            ns = round(x * _NS)
            if ns < 0 or ns < last:
                return out, ValueError(
                    f"sample time t={x} s is negative or before the previous sample "
                    f"({last / _NS} s)"
                )
            if ns >= (1 << 63) - self._start_ns:
                return out, ValueError(f"sample time t={x} s is too late for an MCAP log")
            out.append(ns)
            last = ns
        return out, None

    def _doubles(self, block: Block) -> np.ndarray:
        """The doubles of every topic, one row per sample, in the order of the channels."""
        return np.concatenate([topic.doubles(block) for topic, _ in self._channels], axis=1)

    def _widths(self, frames: tuple[tuple[str, str], ...]) -> dict[str, int]:
        """How many numbers each field of a sample has (in the order of :class:`Block`)."""
        n, e = len(self._joints), len(self._coords)
        return {"q": n, "qdot": n, "qddot": n, "u": n, "poses": 7 * len(frames), "s": e,
                "sdot": e, "sddot": e, "wrench6": 6, "lambda_A": len(self._active),
                "lambda_R": len(self._reaction), "desired": len(self._desired or ()),
                "checks": len(self._checks)}

    def _nonfinite(self, block: Block, doubles: np.ndarray, finite: np.ndarray,
                   t: list[Any]) -> NumericalError:
        """The error of the first sample of ``block`` with a NaN or an inf (``finite``: which
        of its ``doubles`` are finite), naming its topic, its first such field, its time."""
        bad = int(np.argmin(finite.all(axis=1)))
        column = int(np.argmin(finite[bad]))
        label = self._layouts(block, 0).labels[column]
        widths = np.cumsum([topic.doubles(block).shape[1] for topic, _ in self._channels])
        topic = self._channels[int(np.searchsorted(widths, column, side="right"))][0]
        return NumericalError(
            f"MCAP log topic {topic.topic}",
            f"non-finite value {float(doubles[bad, column])} in field '{label}' at "
            f"t={t[bad]} s (the sample was not written)",
        )

    def _write(self, t: list[Any], block: Block) -> None:
        """Pack and log the samples of ``block`` at times ``t`` [s], up to the first one
        refused (its time, or a NaN or inf in it), then raise that sample's error."""
        ns, error = self._times(t)
        for first in range(0, len(ns), _ROWS):
            rows = ns[first:first + _ROWS]
            part = block if len(rows) == len(t) else block.rows(slice(first, first + len(rows)))
            doubles = self._doubles(part)
            finite = np.isfinite(doubles)
            if not finite.all():  # the samples before the first with a NaN or an inf
                bad = int(np.argmin(finite.all(axis=1)))
                if bad:
                    self._log(np.array(rows[:bad], np.int64), part, doubles[:bad])
                raise self._nonfinite(part, doubles, finite, t[first:])
            self._log(np.array(rows, np.int64), part, doubles)
        if error is not None:
            raise error

    def _log(self, ns: np.ndarray, block: Block, doubles: np.ndarray) -> None:
        """Pack the messages of the samples at times ``ns`` [ns] (their ``doubles`` one row
        each), then log them in order: sample after sample, topic after topic."""
        topics = len(self._channels)
        messages: list[bytes] = []
        for rows, stamps in timestamps(ns + self._start_ns):  # runs of samples, in order
            packer = self._packer(block, stamps.shape[1])
            data = packer.pack(stamps, doubles[rows])
            # a row's messages follow each other: where each one starts, in order
            ends = (np.arange(0, len(data), packer.size)[:, None] + packer.starts).ravel().tolist()
            ends.append(len(data))
            messages += map(data.__getitem__, map(slice, ends, itertools.islice(ends, 1, None)))
        logs = [log for _, log in self._channels] * len(ns)
        times = np.repeat(ns + self._start_ns, topics).tolist()
        try:
            with signals_deferred():  # the SDK calls back into Python (the file's write):
                # an interrupt there would break its writer
                collections.deque(map(operator.call, logs, messages, times), maxlen=0)
        except (OSError, RuntimeError) as err:  # the disk is full, the file system went away
            self._write_failed(err)
        if self._sink.error is not None:
            self._write_failed(self._sink.error)
        self._last_ns = int(ns[-1])

    def _write_failed(self, err: BaseException) -> None:
        """Abort and raise the write error as an input error (exit 2) naming the file."""
        self.abort()
        cause = self._sink.error or err
        if not isinstance(cause, OSError):
            raise err
        raise TaskFileError(None, f"cannot write {self.path}: {reason_of(cause)}") from cause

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
            self._flush()
            if not self._channels:
                self._register_all()
            metadata = summary_metadata(summary or {})
            metadata["library"] = self._library
            with signals_deferred():  # the SDK writes through Python callbacks (see above)
                for name, media_type, data in self._attachments:
                    self._mcap.attach(log_time=0, create_time=0, name=name,
                                      media_type=media_type, data=data)
                self._mcap.write_metadata(SUMMARY_METADATA, metadata)
                self._mcap_ref.clear()
                self._mcap.close()
            self._file.flush()
            os.fsync(self._file.fileno())
            os.chmod(self.temp_path, file_mode())
            self._file.close()
            if self._guard is not None:
                self._guard()
            os.replace(self.temp_path, self.path)
        except (OSError, RuntimeError) as e:
            self._write_failed(e)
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
        self._queue.clear()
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
