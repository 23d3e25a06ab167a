"""MCAP log written a block of samples at a time: the bytes of one sample at a time, exactly."""

from __future__ import annotations

import hashlib
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader

from hybridtask.errors import NumericalError
from hybridtask.log import SCHEMA_NAMES, McapLogWriter, log_arrays, read_log
from hybridtask.log.wire import timestamps, varint

JOINTS = [f"joint{i}" for i in range(1, 7)]
COORDS = ["s_K", "s_D"]
ACTIVE = ["f_t"]
REACTION = ["f_b", "f_c", "m_y0", "m_z0"]
DESIRED = ["s_K", "s_K_dot", "s_D", "s_D_dot", "f_t"]
CHECKS = [f"check_{i}" for i in range(19)] + ["constraint.pushing"]
FRAMES = [f"link{i}" for i in range(9)] + ["environment_contact"]
PARENTS = ["world", *FRAMES[:-2], "world"]
# timestamps of every size: nanos of 1 to 5 varint bytes, seconds of 1 to 3, equal times
TIMES = [0.0, 0.0, 1e-9, 1.27e-7, 1.28e-7, 1.6384e-5, 0.002097152, 0.25, 0.999999999, 1.0,
         1.0, 1.5, 2.0, 127.0, 127.75, 128.0, 128.000000001, 16383.5, 16384.0, 16384.001,
         *(20000.0 + k / 1000 for k in range(200))]
# sha256 of (topic, log_time, data) of every message of these samples, as written one sample
# at a time by the struct packer before blocks (commit 275bfab): the bytes are unchanged.
DIGEST = "dbc212e38dc6f040f27b9c4362afa34862b1d40ca01900a8930f7ae39ddf51d0"
WIDTHS = {"q": 6, "qdot": 6, "qddot": 6, "u": 6, "poses": 70, "s": 2, "sdot": 2, "sddot": 2,
          "wrench6": 6, "lambda_A": 1, "lambda_R": 4, "desired": 5, "checks": 20}


def _values(i: int, count: int) -> np.ndarray:
    """``count`` doubles of sample ``i``: signs, zeros, -0.0, subnormals, tiny and huge
    magnitudes, from exact IEEE operations only (the same bits on every machine)."""
    k = np.arange(count) + 31 * i
    v = ((k * 7919) % 10007 - 5003) / 113.0 * 2.0 ** ((k % 11) * 7 - 35)
    v[(k % 13) == 0] = 0.0
    v[(k % 17) == 0] = -0.0
    v[(k % 19) == 0] = 5e-324
    return v


def _arrays(n: int) -> dict[str, np.ndarray]:
    """The first ``n`` samples' arrays, one row per sample."""
    rows = np.array([_values(i, sum(WIDTHS.values())) for i in range(n)])
    out, first = {}, 0
    for name, width in WIDTHS.items():
        out[name] = rows[:, first:first + width]
        first += width
    return out


def _writer(path: Path) -> McapLogWriter:
    return McapLogWriter(path, joint_names=JOINTS, coordinate_names=COORDS,
                         active_names=ACTIVE, reaction_names=REACTION, check_names=CHECKS,
                         desired_names=DESIRED, frame_names=FRAMES, frame_parents=PARENTS)


def _sample(a: dict[str, np.ndarray], i: int) -> dict[str, Any]:
    """Sample ``i`` as :meth:`McapLogWriter.write_sample` takes it."""
    poses = a["poses"][i].reshape(-1, 7)
    return {
        **{k: a[k][i] for k in ("q", "qdot", "qddot", "u", "s", "sdot", "sddot", "wrench6",
                                "lambda_A", "lambda_R")},
        "frames": {f: (poses[k, :3], poses[k, 3:], PARENTS[k]) for k, f in enumerate(FRAMES)},
        "desired": dict(zip(DESIRED, a["desired"][i], strict=True)),
        "checks": dict(zip(CHECKS, a["checks"][i], strict=True)),
    }


def _block(a: dict[str, np.ndarray], rows: slice) -> dict[str, Any]:
    """The samples ``rows`` as :meth:`McapLogWriter.write_block` takes them."""
    poses = a["poses"][rows].reshape(-1, len(FRAMES), 7)
    return {**{k: v[rows] for k, v in a.items() if k != "poses"},
            "frame_positions": poses[:, :, :3], "frame_quaternions": poses[:, :, 3:]}


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            h.update(channel.topic.encode())
            h.update(message.log_time.to_bytes(8, "little"))
            h.update(message.data)
    return h.hexdigest()


def test_timestamps_are_protobuf_varints() -> None:
    ns = np.array([0, 1, 127, 128, 999_999_999, 1_000_000_000, 127 * 10**9 + 5, 128 * 10**9,
                   16384 * 10**9 + 2**21, 2**62, 2**63 - 1, 5, 2**35], np.int64)
    got: dict[int, bytes] = {}
    for rows, stamps in timestamps(ns):
        for r, stamp in zip(np.arange(len(ns))[rows].tolist(), stamps, strict=True):
            got[r] = stamp.tobytes()
    assert sorted(got) == list(range(len(ns)))
    for r, t in enumerate(ns.tolist()):
        sec, nsec = divmod(t, 10**9)
        assert got[r] == b"\x08" + varint(sec) + b"\x10" + varint(nsec), t
    assert list(timestamps(np.zeros(0, np.int64))) == []


@pytest.mark.parametrize("sizes", [[len(TIMES)], [1, 7, 64, 100, 48], [3] * 73 + [1]])
def test_blocks_write_the_bytes_of_samples(tmp_path: Path, sizes: list[int]) -> None:
    a = _arrays(len(TIMES))
    one = tmp_path / "one.mcap"
    with _writer(one) as w:
        for i, t in enumerate(TIMES):
            w.write_sample(t, **_sample(a, i))
        w.close({"passed": True})
    assert _digest(one) == DIGEST
    blocks = tmp_path / "blocks.mcap"
    with _writer(blocks) as w:
        first = 0
        for size in sizes:
            rows = slice(first, first + size)
            w.write_block(np.array(TIMES[rows]), **_block(a, rows))
            first += size
        assert first == len(TIMES)
        w.close({"passed": True})
    assert blocks.read_bytes() == one.read_bytes()
    log = read_log(blocks)
    assert log.topics == dict.fromkeys(SCHEMA_NAMES, len(TIMES))
    js = log_arrays(blocks, "/joint_states", ["joints.position", "joints.effort", "log_time"])
    np.testing.assert_array_equal(js["joints.position"], a["q"])
    np.testing.assert_array_equal(js["joints.effort"], a["u"])
    assert js["log_time"].tolist() == [round(t * 1e9) for t in TIMES]
    np.testing.assert_array_equal(
        log_arrays(blocks, "/checks", ["values"])["values"], a["checks"])
    _, tf = list(log.messages("/tf"))[17]
    assert [(x["parent_frame_id"], x["child_frame_id"]) for x in tf["transforms"]] == list(
        zip(PARENTS, FRAMES, strict=True))
    last = tf["transforms"][-1]
    assert [last["rotation"][c] for c in "xyzw"] == a["poses"][17, -4:].tolist()


def test_samples_and_blocks_mix(tmp_path: Path) -> None:
    a = _arrays(len(TIMES))
    path = tmp_path / "mixed.mcap"
    with _writer(path) as w:
        for i in range(30):
            w.write_sample(TIMES[i], **_sample(a, i))
        w.write_block(np.array(TIMES[30:150]), **_block(a, slice(30, 150)))
        for i in range(150, len(TIMES)):
            w.write_sample(TIMES[i], **_sample(a, i))
        w.close({"passed": True})
    assert _digest(path) == DIGEST


def test_a_nan_late_in_a_long_block(tmp_path: Path) -> None:
    a = _arrays(200)
    block = _block(a, slice(0, 200))
    block["u"] = block["u"].copy()
    block["u"][130, 5] = -math.inf
    path = tmp_path / "run.mcap"
    with _writer(path) as w:
        with pytest.raises(NumericalError, match=r"-inf in field 'joints\[joint6\]\.effort' "
                                                 r"at t=0\.13 s"):
            w.write_block(np.arange(200) / 1000, **block)
        w.close({})
    np.testing.assert_array_equal(
        log_arrays(path, "/joint_states", ["joints.effort"])["joints.effort"], a["u"][:130])


@pytest.mark.parametrize(
    ("field", "column", "topic", "where"),
    [
        ("qddot", 2, "/joint_states", "joints[joint3].acceleration"),
        ("frame_quaternions", (9, 3), "/tf", "transforms[environment_contact].rotation.w"),
        ("sdot", 1, "/environment/state", "s_dot.s_D"),
        ("lambda_R", 0, "/contact/lambda", "reaction.f_b"),
        ("checks", 19, "/checks", "values.constraint_pushing"),
    ],
)
def test_a_nan_in_a_block_stops_it_at_its_sample(
    tmp_path: Path, field: str, column: Any, topic: str, where: str
) -> None:
    a = _arrays(10)
    block = _block(a, slice(0, 10))
    block[field] = block[field].copy()
    block[field][6][column] = math.nan
    block["checks"] = block["checks"].copy()
    block["checks"][8, 0] = math.inf  # later: not the one reported
    path = tmp_path / "run.mcap"
    with _writer(path) as w:
        with pytest.raises(NumericalError) as info:
            w.write_block(np.arange(10) / 1000, **block)
        w.close({})
    assert str(info.value).endswith(
        f"MCAP log topic {topic}: non-finite value nan in field '{where}' at t=0.006 s "
        "(the sample was not written)")
    assert read_log(path).topics == dict.fromkeys(SCHEMA_NAMES, 6)  # the samples before it

    sample = _sample(_arrays(7), 6)  # the same sample alone: the same message
    with _writer(tmp_path / "one.mcap") as w, pytest.raises(NumericalError) as one:
        poses = block["frame_positions"][6], block["frame_quaternions"][6]
        w.write_sample(0.006, **{
            **sample, **{k: block[k][6] for k in WIDTHS if k in block},
            "frames": {f: (poses[0][k], poses[1][k], PARENTS[k]) for k, f in enumerate(FRAMES)},
            "desired": dict(zip(DESIRED, block["desired"][6], strict=True)),
            "checks": dict(zip(CHECKS, block["checks"][6], strict=True))})
    assert str(one.value) == str(info.value)


def test_a_time_out_of_order_stops_a_block_at_its_sample(tmp_path: Path) -> None:
    a = _arrays(5)
    path = tmp_path / "run.mcap"
    with _writer(path) as w:
        with pytest.raises(ValueError, match=r"t=0\.001 s is negative or before the previous"):
            w.write_block(np.array([0.0, 0.002, 0.003, 0.001, 0.004]), **_block(a, slice(0, 5)))
        with pytest.raises(NumericalError, match="non-finite sample time t=nan"):
            w.write_block(np.array([0.005, math.nan]), **_block(a, slice(0, 2)))
        w.close({})
    assert log_arrays(path, "/contact/wrench", ["log_time"])["log_time"].tolist() == [
        0, 2_000_000, 3_000_000, 5_000_000]


def test_bad_blocks_write_nothing(tmp_path: Path) -> None:
    a = _arrays(4)
    path = tmp_path / "run.mcap"
    t = np.arange(4) / 1000
    with _writer(path) as w:
        with pytest.raises(ValueError, match=r"q: expected an array of shape \(4, 6\), got"):
            w.write_block(t, **{**_block(a, slice(0, 4)), "q": a["q"][:, :5]})
        with pytest.raises(ValueError, match=r"frame_positions: expected an array of shape"):
            w.write_block(t, **{**_block(a, slice(0, 4)),
                                "frame_positions": np.zeros((4, 9, 3))})
        with pytest.raises(ValueError, match="checks: 'x' is not a number"):
            w.write_block(t, **{**_block(a, slice(0, 4)),
                                "checks": [["x"] * 20 for _ in range(4)]})
        w.close({})
    assert read_log(path).topics == {}  # no message
    unnamed = McapLogWriter(tmp_path / "x.mcap", joint_names=JOINTS, coordinate_names=COORDS,
                            active_names=ACTIVE, reaction_names=REACTION, check_names=CHECKS,
                            desired_names=DESIRED)
    with pytest.raises(ValueError, match="frame_names"):
        unnamed.write_block(t, **_block(a, slice(0, 4)))
    unnamed.abort()
    with pytest.raises(ValueError, match="frame_parents: expected 10 names"):
        McapLogWriter(tmp_path / "y.mcap", joint_names=JOINTS, coordinate_names=COORDS,
                      active_names=ACTIVE, reaction_names=REACTION, check_names=CHECKS,
                      frame_names=FRAMES, frame_parents=["world"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]
