"""Hostile MCAP logs: decompression bombs, oversized records, bad torques for simulate --torques.

Each ends as an input error (exit 2 / TaskFileError naming the file and the reason); the
bombs run in a child process that reports its own peak memory.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import lz4.frame
import numpy as np
import pytest
import zstandard
from helpers import cli_invoke, cli_output
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import Chunk, DataEnd, Footer, Header
from mcap.writer import Writer

from hybridtask.commands.simulate import _compiled_torques
from hybridtask.errors import TaskFileError
from hybridtask.log import log_arrays
from hybridtask.log.reader import MAX_CHUNK_BYTES, MAX_COMPRESSION_RATIO, MAX_RECORD_BYTES
from hybridtask.model.system import build_system
from hybridtask.run.reference import task_profiles
from hybridtask.taskfile import load_task

ROOT = Path(__file__).resolve().parents[1]
MAGIC = b"\x89MCAP0\r\n"
BOMB = 1536 << 20  # what the hostile chunk expands to [bytes]
PEAK_RSS = 600 << 20  # a child reading a bomb stays below [bytes] (it needs ~150 MiB)


def _zstd_zeros(size: int) -> bytes:
    """A zstd frame of ``size`` zero bytes that declares its size, built 1 MiB at a time."""
    compressor = zstandard.ZstdCompressor().compressobj(size=size)
    block = bytes(1 << 20)
    parts = [compressor.compress(block) for _ in range(size >> 20)]
    return b"".join([*parts, compressor.flush()])


def _lz4_zeros(size: int) -> bytes:
    compressor = lz4.frame.LZ4FrameCompressor()
    block = bytes(1 << 20)
    parts = [compressor.begin(), *(compressor.compress(block) for _ in range(size >> 20))]
    return b"".join([*parts, compressor.flush()])


def _log_of(*records: Any, tail: bytes = b"") -> bytes:
    """A log file of a header, ``records``, DataEnd and Footer (no summary)."""
    builder = RecordBuilder()
    Header(profile="", library="hostile").write(builder)
    for record in records:
        record.write(builder)
    body = builder.end() + tail
    builder = RecordBuilder()
    DataEnd(0).write(builder)
    Footer(0, 0, 0).write(builder)
    return MAGIC + body + builder.end() + MAGIC


def _bomb(compression: str, data: bytes, declared: int) -> bytes:
    chunk = Chunk(compression=compression, data=data, message_end_time=0, message_start_time=0,
                  uncompressed_crc=1, uncompressed_size=declared)
    return _log_of(chunk)


def _inspect_in_child(path: Path) -> tuple[int, str, int]:
    """(exit code, output, peak RSS [bytes]) of ``hybridtask inspect path`` in a child."""
    code = (
        "import resource, sys\n"
        "from hybridtask.cli import main\n"
        f"sys.argv = ['hybridtask', 'inspect', {str(path)!r}]\n"
        "try:\n    main()\nfinally:\n"
        "    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
        "    print(f'PEAK {peak * 1024}', file=sys.stderr)\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300, cwd=ROOT, check=False)
    peak = [int(line.split()[1]) for line in run.stderr.splitlines() if line.startswith("PEAK ")]
    assert peak, run.stdout + run.stderr
    return run.returncode, run.stdout + run.stderr, peak[0]


@pytest.mark.parametrize(
    ("name", "compression", "declared", "needle"),
    [
        # The chunk says it expands to 1.5 GB: refused before decompressing.
        ("declared", "zstd", BOMB, f"declares {BOMB:,} uncompressed bytes; at most "
                                   f"{MAX_CHUNK_BYTES:,}"),
        # The chunk says 1,000 bytes, its zstd frame says 1.5 GB: the decompressor stops.
        ("zstd_lies", "zstd", 1_000, "declares 1,000 uncompressed bytes but holds more"),
    ],
)
def test_zstd_bomb_is_refused_with_bounded_memory(
    tmp_path: Path, name: str, compression: str, declared: int, needle: str
) -> None:
    path = tmp_path / f"{name}.mcap"
    path.write_bytes(_bomb(compression, _zstd_zeros(BOMB), declared))
    assert path.stat().st_size < 100_000
    code, out, peak = _inspect_in_child(path)
    assert code == 2, out
    assert str(path) in out and needle in out, out
    assert "internal error" not in out and "Traceback" not in out
    assert peak < PEAK_RSS, peak


def test_lz4_bomb_is_refused_with_bounded_memory(tmp_path: Path) -> None:
    path = tmp_path / "lz4.mcap"
    path.write_bytes(_bomb("lz4", _lz4_zeros(512 << 20), 1_000))
    code, out, peak = _inspect_in_child(path)
    assert code == 2, out
    assert "declares 1,000 uncompressed bytes but holds more" in out, out
    assert peak < PEAK_RSS, peak


def test_a_chunk_that_expands_too_much_is_refused(tmp_path: Path) -> None:
    """8 MiB of zeros in a few hundred bytes: within the size cap, over the ratio cap."""
    size = 8 << 20
    path = tmp_path / "ratio.mcap"
    path.write_bytes(_bomb("zstd", _zstd_zeros(size), size))
    result = cli_invoke("inspect", path)
    assert result.exit_code == 2
    text = " ".join(cli_output(result).split())
    assert f"to {size:,} bytes); at most {MAX_COMPRESSION_RATIO:,}-fold is read" in text, text


def test_short_chunk_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "short.mcap"
    path.write_bytes(_bomb("zstd", zstandard.compress(b"\0" * 100), 1_000))
    result = cli_invoke("inspect", path)
    assert result.exit_code == 2
    assert "declares 1,000 uncompressed bytes but holds only 100" in cli_output(result)


@pytest.mark.parametrize("opcode", [Opcode.ATTACHMENT, Opcode.METADATA, Opcode.CHUNK])
def test_oversized_record_is_refused_before_it_is_read(tmp_path: Path, opcode: Opcode) -> None:
    length = MAX_RECORD_BYTES + 1
    # The record claims more than the cap; the file holds far less (nothing is allocated).
    tail = bytes([opcode]) + length.to_bytes(8, "little") + b"\0" * 64
    path = tmp_path / "record.mcap"
    path.write_bytes(_log_of(tail=tail))
    result = cli_invoke("inspect", path)
    out = cli_output(result)
    assert result.exit_code == 2, out
    assert str(path) in out and f"{opcode.name} record has length {length}" in out, out
    assert f"exceeds limit {MAX_RECORD_BYTES} bytes" in out


# ---------------------------------------------------------------------------- --torques

JOINTS = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
          "wrist_2_joint", "wrist_3_joint"]
_MS = 1_000_000


def _joint_states(path: Path, messages: list[tuple[int, Any]]) -> Path:
    """An MCAP of ``/joint_states`` messages (log time [ns], JSON body) by the raw Writer."""
    with path.open("wb") as f:
        writer = Writer(f)
        writer.start()
        schema = writer.register_schema("foxglove.JointStates", "jsonschema", b"{}")
        channel = writer.register_channel("/joint_states", "json", schema)
        for log_time, body in messages:
            data = body if isinstance(body, bytes) else json.dumps(body).encode()
            writer.add_message(channel, log_time=log_time, data=data, publish_time=log_time)
        writer.finish()
    return path


def _state(efforts: list[Any], names: list[str] = JOINTS) -> dict[str, Any]:
    return {"joints": [{"name": n, "position": 0.0, "velocity": 0.0, "acceleration": 0.0,
                        "effort": e} for n, e in zip(names, efforts, strict=True)]}


@pytest.fixture(scope="module")
def crank() -> tuple[Any, Any]:
    task = load_task(ROOT / "tasks" / "crank_free_knob.yaml")
    system = build_system(task)
    return system, task_profiles(task, system.environment)


GOOD = [(i * _MS, _state([float(i)] * 6)) for i in range(3)]


@pytest.mark.parametrize(
    ("messages", "needles"),
    [
        ([*GOOD, (3 * _MS, _state([0.0] * 5, JOINTS[:5]))],
         ("message 3 (log time 3000000 ns)", "torques are for the joints")),
        ([*GOOD, (2 * _MS, _state([0.0] * 6))], ("message 3", "not after the previous")),
        ([*GOOD, (1 * _MS, _state([0.0] * 6))], ("message 3", "strictly increasing")),
        ([*GOOD, (3 * _MS, _state([0.0, "1", 0.0, 0.0, 0.0, 0.0]))],
         ("joints[shoulder_lift_joint].effort is '1'", "finite number")),
        ([*GOOD, (3 * _MS, _state([0.0, 0.0, None, 0.0, 0.0, 0.0]))],
         ("joints[elbow_joint].effort is None",)),
        ([*GOOD, (3 * _MS, json.dumps(_state([0.0] * 5 + [float("nan")])).encode())],
         ("joints[wrist_3_joint].effort is nan",)),
        ([*GOOD, (3 * _MS, _state([0.0] * 5 + [10**400]))], ("wrist_3_joint", "finite")),
        ([*GOOD, (3 * _MS, {"joints": "none"})], ("joints is str",)),
        ([*GOOD, (3 * _MS, [1, 2])], ("message 3", "joints is NoneType")),
        ([*GOOD, (3 * _MS, {"joints": [1] * 6})], ("joints [None, None",)),
        ([], ("no /joint_states messages",)),
    ],
)
def test_bad_torques_are_input_errors(
    tmp_path: Path, crank: tuple[Any, Any], messages: list[tuple[int, Any]],
    needles: tuple[str, ...],
) -> None:
    path = _joint_states(tmp_path / "torques.mcap", messages)
    with pytest.raises(TaskFileError) as info:
        _compiled_torques(path, *crank)
    assert str(info.value).startswith(f"{path}: ")
    for needle in needles:
        assert needle in str(info.value)


def test_good_torques_are_read(tmp_path: Path, crank: tuple[Any, Any]) -> None:
    path = _joint_states(tmp_path / "torques.mcap", GOOD)
    np.testing.assert_array_equal(_compiled_torques(path, *crank),
                                  np.repeat(np.arange(3.0)[:, None], 6, axis=1))


def test_bad_torques_through_simulate(tmp_path: Path) -> None:
    path = _joint_states(tmp_path / "torques.mcap",
                         [*GOOD, (3 * _MS, _state([0.0, 0.0, None, 0.0, 0.0, 0.0]))])
    result = cli_invoke("simulate", ROOT / "tasks" / "crank_free_knob.yaml", "-o",
                        tmp_path / "out", "--torques", path)
    out = cli_output(result)
    assert result.exit_code == 2, out
    assert "joints[elbow_joint].effort is None" in out


def test_ragged_log_arrays_is_an_input_error(tmp_path: Path) -> None:
    path = _joint_states(tmp_path / "ragged.mcap",
                         [*GOOD, (3 * _MS, _state([0.0] * 5, JOINTS[:5]))])
    with pytest.raises(TaskFileError, match=r"joints\.effort of /joint_states"):
        log_arrays(path, "/joint_states", ["joints.effort"])
