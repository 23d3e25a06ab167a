"""MCAP output (SPEC §11): schemas, round trip, determinism, atomicity, CRCs, streaming."""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.JointStates_pb2 import JointStates
from mcap.reader import make_reader

from hybridtask.errors import NumericalError, TaskFileError, UnknownNameError
from hybridtask.log import (
    SCHEMA_NAMES,
    McapLogWriter,
    log_arrays,
    read_log,
    summarize_log,
)

NS = 1_000_000_000
JOINTS = [f"joint{i}" for i in range(1, 7)]
COORDS = ["theta", "phi"]
ACTIVE = ["f_n", "m_x", "m_y"]
REACTION = ["r_axis"]
CHECKS = ["consistency", "residual.dynamics", "sigma_min"]
FRAMES = ["link2", "link4", "tool0", "knob"]
TASK = b"name: crank\nduration: 10\n# \xc3\xa9 utf-8 and a NUL \x00 byte\n"
URDF = b'<?xml version="1.0"?>\n<robot name="arm"><link name="base"/></robot>\n'
ATTACHMENTS = (("task.yaml", "application/yaml", TASK), ("robot.urdf", "application/xml", URDF))
SUMMARY: dict[str, Any] = {
    "passed": False,
    "input_sha256": "ab" * 32,
    "versions": {"hybridtask": "0.1.0"},
    "checks": {
        "consistency": {"passed": True, "value": 1e-12, "time": 0.25},
        "residual.dynamics": {"passed": False, "value": 0.5, "time": 0.1},
        "sigma_min": True,
    },
}


def _writer(path: Path, **kw: Any) -> McapLogWriter:
    return McapLogWriter(
        path, joint_names=JOINTS, coordinate_names=COORDS, active_names=ACTIVE,
        reaction_names=REACTION, check_names=CHECKS, attachments=ATTACHMENTS, **kw,
    )


def _sample(i: int) -> dict[str, Any]:
    """A synthetic sample at t = i ms (numpy arrays, as the simulator gives them)."""
    t = i / 1000
    c = np.arange(1.0, 7.0)
    half = 0.5 * t
    return {
        "q": np.sin(c * t), "qdot": c * np.cos(c * t), "qddot": -c * c * np.sin(c * t),
        "u": 10.0 * np.cos(t + c),
        "frames": {
            name: (np.array([0.1 * k, 0.2, t]),
                   np.array([0.0, 0.0, math.sin(half), math.cos(half)]),
                   "world" if k == 0 else FRAMES[k - 1])
            for k, name in enumerate(FRAMES)
        },
        "s": np.array([t, -t]), "sdot": np.array([1.0, -1.0]), "sddot": np.zeros(2),
        "wrench6": np.array([1.0, 2.0, 3.0 + t, 0.1, 0.2, 0.3]),
        "lambda_A": np.array([5.0, 0.0, -0.5 * t]), "lambda_R": np.array([t]),
        "desired": {"s_D": t, "s_D_dot": 1.0, "f_t": 5.0},
        "checks": {"consistency": 1e-12 * i, "residual.dynamics": 0.0, "sigma_min": 0.7},
    }


def _write(path: Path, n: int, summary: dict[str, Any] | None = None) -> Path:
    with _writer(path) as w:
        for i in range(n):
            w.write_sample(i / 1000, **_sample(i))
        w.close(SUMMARY if summary is None else summary)
    return path


@pytest.fixture(scope="module")
def log500(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _write(tmp_path_factory.mktemp("log") / "run.mcap", 500)


def test_round_trip(log500: Path) -> None:
    log = read_log(log500)
    assert log.topics == dict.fromkeys(SCHEMA_NAMES, 500)
    assert log.schema_names["/joint_states"] == "foxglove.JointStates"
    assert log.schema_names["/tf"] == "foxglove.FrameTransforms"
    assert log.library.startswith("foxglove-sdk-python/")  # the MCAP header: the SDK's
    assert log.metadata["hybridtask.summary"]["library"].startswith("hybridtask ")
    assert "; foxglove-sdk " in log.metadata["hybridtask.summary"]["library"]
    assert log.attachments == {"task.yaml": TASK, "robot.urdf": URDF}
    assert log.media_types == {"task.yaml": "application/yaml", "robot.urdf": "application/xml"}
    assert log.summary == SUMMARY
    flat = log.metadata["hybridtask.summary"]
    assert flat["passed"] == "false"
    assert flat["check.consistency"] == "pass"
    assert flat["check.residual.dynamics"] == "fail"
    assert flat["check.sigma_min"] == "pass"
    assert all(isinstance(v, str) for v in flat.values())
    assert log.start_time == 0 and log.end_time == round(499 / 1000 * 1e9)


def _raw_messages(path: Path) -> dict[str, list[tuple[int, int, bytes]]]:
    """topic -> (log_time, publish_time, data) of its messages, read by the mcap library."""
    out: dict[str, list[tuple[int, int, bytes]]] = {}
    with path.open("rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append(
                (message.log_time, message.publish_time, bytes(message.data)))
    return out


def test_foxglove_topics_decode_with_the_official_schemas(log500: Path) -> None:
    raw = _raw_messages(log500)
    times = [round(i / 1000 * 1e9) for i in range(500)]
    for topic, messages in raw.items():
        assert [m[0] for m in messages] == times, topic
        assert [m[1] for m in messages] == times, topic  # publish_time = log_time
    for i, (log_time, _, data) in enumerate(raw["/joint_states"]):
        js = JointStates.FromString(data)
        assert js.timestamp.seconds * NS + js.timestamp.nanos == log_time
        assert [j.name for j in js.joints] == JOINTS
        ref = _sample(i)
        assert [j.effort for j in js.joints] == ref["u"].tolist()
        assert [j.acceleration for j in js.joints] == ref["qddot"].tolist()
    for i, (log_time, _, data) in enumerate(raw["/tf"]):
        tf = FrameTransforms.FromString(data)
        assert [t.timestamp.seconds * NS + t.timestamp.nanos for t in tf.transforms] == [
            log_time] * len(FRAMES)
        frames = _sample(i)["frames"]
        assert [t.child_frame_id for t in tf.transforms] == FRAMES
        assert [t.parent_frame_id for t in tf.transforms] == [frames[f][2] for f in FRAMES]
        last = tf.transforms[-1]
        assert [last.translation.x, last.translation.y, last.translation.z] == frames[
            "knob"][0].tolist()
        assert [last.rotation.x, last.rotation.y, last.rotation.z, last.rotation.w] == frames[
            "knob"][1].tolist()


def test_every_message_has_the_sample_time(log500: Path) -> None:
    log = read_log(log500)
    for topic in SCHEMA_NAMES:
        times = []
        for log_time, msg in log.messages(topic):
            times.append(log_time)
            stamps = [tr["timestamp"] for tr in msg["transforms"]] if topic == "/tf" else [
                msg["timestamp"]]
            for stamp in stamps:
                assert stamp["sec"] * NS + stamp["nsec"] == log_time
        assert times == [round(i / 1000 * 1e9) for i in range(500)]


def test_schemas_name_every_field(log500: Path) -> None:
    fields = read_log(log500).fields
    assert fields["/environment/state"] == [
        "timestamp.sec", "timestamp.nsec", *(f"{f}.{c}" for f in ("s", "s_dot", "s_ddot")
                                             for c in COORDS)]
    assert fields["/contact/lambda"][2:] == [f"active.{n}" for n in ACTIVE] + [
        f"reaction.{n}" for n in REACTION]
    # check names map to [A-Za-z0-9_] field names: residual.dynamics -> residual_dynamics
    assert fields["/checks"][2:] == ["values.consistency", "values.residual_dynamics",
                                     "values.sigma_min"]
    assert fields["/task/desired"][2:] == ["values.s_D", "values.s_D_dot", "values.f_t"]
    assert fields["/joint_states"][2:] == [
        "joints.name", "joints.position", "joints.velocity", "joints.acceleration",
        "joints.effort"]
    assert fields["/contact/wrench"][2:] == ["frame_id"] + [
        f"wrench.{p}.{a}" for p in ("force", "torque") for a in "xyz"]
    for topic_fields in fields.values():
        assert all(re.fullmatch(r"[A-Za-z0-9_]+", part) for f in topic_fields
                   for part in f.split("."))


def test_names_that_map_to_one_field_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"'a\.b' and 'a_b' are both logged as the field 'a_b'"):
        McapLogWriter(tmp_path / "x.mcap", joint_names=JOINTS, coordinate_names=COORDS,
                      active_names=ACTIVE, reaction_names=REACTION,
                      check_names=["a.b", "a_b"], desired_names=["s_D"])
    assert list(tmp_path.iterdir()) == []


def test_message_content(log500: Path) -> None:
    log = read_log(log500)
    i = 123
    ref = _sample(i)
    _, js = list(log.messages("/joint_states"))[i]
    assert [j["name"] for j in js["joints"]] == JOINTS
    assert [j["effort"] for j in js["joints"]] == ref["u"].tolist()
    _, tf = list(log.messages("/tf"))[i]
    assert [(x["parent_frame_id"], x["child_frame_id"]) for x in tf["transforms"]] == [
        ("world", "link2"), ("link2", "link4"), ("link4", "tool0"), ("tool0", "knob")]
    assert tf["transforms"][0]["rotation"]["w"] == math.cos(0.5 * i / 1000)
    _, wrench = list(log.messages("/contact/wrench"))[i]
    assert wrench["frame_id"] == "world"
    assert wrench["wrench"]["force"] == {"x": 1.0, "y": 2.0, "z": 3.0 + i / 1000}


def test_log_arrays(log500: Path) -> None:
    a = log_arrays(log500, "/joint_states", ["joints.position", "joints.effort", "t", "log_time"])
    assert a["joints.position"].shape == (500, 6)
    np.testing.assert_array_equal(a["joints.position"][7], _sample(7)["q"])
    np.testing.assert_array_equal(a["t"], np.arange(500) / 1000)
    assert a["log_time"].dtype == np.int64
    w = log_arrays(log500, "/contact/wrench", ["wrench"])["wrench"]
    assert w.shape == (500, 6)
    np.testing.assert_array_equal(w[9], _sample(9)["wrench6"])
    s = log_arrays(log500, "/environment/state", ["s", "s.theta"])
    assert s["s"].shape == (500, 2) and s["s.theta"].shape == (500,)
    with pytest.raises(UnknownNameError):
        log_arrays(log500, "/contact/wrench", ["wrench.force.w"])
    with pytest.raises(UnknownNameError):
        read_log(log500).messages("/nope")


def test_summarize_log(log500: Path) -> None:
    info = summarize_log(log500)
    json.dumps(info)  # JSON-ready, for `inspect --json`
    assert info["samples"] == 500
    assert info["duration"] == pytest.approx(0.499)
    assert info["topics"]["/tf"] == {"messages": 500, "schema": "foxglove.FrameTransforms"}
    assert set(info["attachments"]) == {"task.yaml", "robot.urdf"}
    assert info["passed"] is False
    assert info["checks"] == {"consistency": "pass", "residual.dynamics": "fail",
                              "sigma_min": "pass"}


def test_deterministic(tmp_path: Path) -> None:
    a = _write(tmp_path / "a.mcap", 300).read_bytes()
    b = _write(tmp_path / "b.mcap", 300).read_bytes()
    assert a == b


def test_exception_leaves_no_file(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with pytest.raises(RuntimeError, match="boom"), _writer(path) as w:
        for i in range(50):
            w.write_sample(i / 1000, **_sample(i))
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []

    path.write_bytes(b"previous run")
    with pytest.raises(KeyboardInterrupt), _writer(path) as w:
        w.write_sample(0.0, **_sample(0))
        raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == [path]
    assert path.read_bytes() == b"previous run"


def test_existing_file_replaced_on_success(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    path.write_bytes(b"old")
    _write(path, 5)
    assert read_log(path).topics["/joint_states"] == 5
    assert list(tmp_path.iterdir()) == [path]


@pytest.mark.parametrize(
    ("field", "value", "topic", "where"),
    [
        ("q", np.array([0, 0, np.nan, 0, 0, 0.0]), "/joint_states", "joints[joint3].position"),
        ("u", np.array([0, 0, 0, 0, 0, np.inf]), "/joint_states", "joints[joint6].effort"),
        ("frames", {"tool0": ([0, np.nan, 0], [0, 0, 0, 1], "world")}, "/tf",
         "transforms[tool0].translation.y"),
        ("sddot", np.array([0.0, -np.inf]), "/environment/state", "s_ddot.phi"),
        ("wrench6", np.array([0, 0, 0, 0, np.nan, 0.0]), "/contact/wrench", "wrench.torque.y"),
        ("lambda_R", np.array([np.nan]), "/contact/lambda", "reaction.r_axis"),
        ("desired", {"s_D": 0.0, "s_D_dot": np.nan, "f_t": 1.0}, "/task/desired",
         "values.s_D_dot"),
        ("checks", {"consistency": 0.0, "residual.dynamics": math.nan, "sigma_min": 1.0},
         "/checks", "values.residual_dynamics"),
    ],
)
def test_nan_is_never_written(
    tmp_path: Path, field: str, value: Any, topic: str, where: str
) -> None:
    path = tmp_path / "run.mcap"
    with pytest.raises(NumericalError) as info, _writer(path) as w:
        for i in range(20):
            w.write_sample(i / 1000, **_sample(i))
        w.write_sample(0.02, **{**_sample(20), field: value})
    assert topic in str(info.value) and where in str(info.value)
    assert list(tmp_path.iterdir()) == []


def test_nan_sample_is_not_half_written(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with _writer(path) as w:
        w.write_sample(0.0, **_sample(0))
        with pytest.raises(NumericalError):
            w.write_sample(0.001, **{**_sample(1), "checks": {**_sample(1)["checks"],
                                                              "sigma_min": math.inf}})
        w.write_sample(0.002, **_sample(2))
        w.close({})
    assert read_log(path).topics == dict.fromkeys(SCHEMA_NAMES, 2)


def test_bad_input(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with _writer(path) as w:
        with pytest.raises(ValueError, match="expected 6"):
            w.write_sample(0.0, **{**_sample(0), "q": np.zeros(5)})
        with pytest.raises(ValueError, match="missing"):
            w.write_sample(0.0, **{**_sample(0), "checks": {"a": 1.0, "b": 2.0, "c": 3.0}})
        w.write_sample(0.5, **_sample(0))
        with pytest.raises(ValueError, match="before the previous"):
            w.write_sample(0.4, **_sample(0))
        w.close({})
    with pytest.raises(TaskFileError, match="cannot write"):
        _writer(tmp_path / "missing" / "run.mcap")


def test_corrupt_byte_is_detected(tmp_path: Path) -> None:
    good = _write(tmp_path / "good.mcap", 20).read_bytes()
    bad = tmp_path / "bad.mcap"
    # One flipped byte anywhere is caught: chunks, attachments, metadata, header, summary.
    for offset in [*range(8, len(good) - 8, 97), good.find(b"crank"), good.find(b"passed")]:
        data = bytearray(good)
        data[offset] ^= 0x20
        bad.write_bytes(bytes(data))
        with pytest.raises(TaskFileError, match=r"bad\.mcap"):
            read_log(bad)
    # A flipped opcode (e.g. turning DataEnd into an unknown, skipped record) is caught too.
    offset = 8
    while offset < len(good) - 8:
        data = bytearray(good)
        data[offset] ^= 0x80
        bad.write_bytes(bytes(data))
        with pytest.raises(TaskFileError, match=r"bad\.mcap"):
            read_log(bad)
        offset += 9 + int.from_bytes(good[offset + 1 : offset + 9], "little")
    assert offset == len(good) - 8
    # ... and a CRC is what catches a flip in the attachment's bytes.
    data = bytearray(good)
    data[good.find(b"crank")] ^= 0x01
    bad.write_bytes(bytes(data))
    with pytest.raises(TaskFileError, match="crc"):
        read_log(bad)


def test_missing_and_truncated_files(tmp_path: Path) -> None:
    with pytest.raises(TaskFileError, match=r"nothere\.mcap"):
        read_log(tmp_path / "nothere.mcap")
    (tmp_path / "empty.mcap").write_bytes(b"")
    with pytest.raises(TaskFileError, match=r"empty\.mcap"):
        read_log(tmp_path / "empty.mcap")
    good = _write(tmp_path / "good.mcap", 20).read_bytes()
    (tmp_path / "cut.mcap").write_bytes(good[: len(good) // 2])
    with pytest.raises(TaskFileError, match=r"cut\.mcap"):
        read_log(tmp_path / "cut.mcap")
    (tmp_path / "text.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(TaskFileError, match=r"text\.mcap"):
        read_log(tmp_path / "text.mcap")


def _peak_while_writing(path: Path, n: int, samples: list[dict[str, Any]]) -> int:
    tracemalloc.start()
    try:
        with _writer(path) as w:
            for i in range(n):
                w.write_sample(i / 1000, **samples[i % len(samples)])
            w.close({})
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_streaming_memory(tmp_path: Path) -> None:
    samples = [_sample(i) for i in range(100)]
    small = _peak_while_writing(tmp_path / "small.mcap", 1_000, samples)
    large = _peak_while_writing(tmp_path / "large.mcap", 10_000, samples)
    assert read_log(tmp_path / "large.mcap").topics["/tf"] == 10_000
    assert large - small < 2 * 1024 * 1024, (small, large)


def test_pymcap_cli_doctor(log500: Path) -> None:
    exe = shutil.which("pymcap-cli")
    if exe is None:
        pytest.skip("pymcap-cli is not installed")
    run = subprocess.run([exe, "doctor", str(log500)], capture_output=True, text=True,
                         timeout=120, check=False)
    assert run.returncode == 0, run.stdout + run.stderr
