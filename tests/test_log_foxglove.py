"""What Foxglove reads in a log: /tf as the URDF's tree, /tf_static, /robot_description,
field names in its message-path grammar, Foxglove's own JSON schemas, --start-time."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pinocchio as pin
import pytest
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.JointStates_pb2 import JointStates
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf import json_format
from mcap.reader import make_reader
from typer.testing import CliRunner

from hybridtask.cli import app
from hybridtask.commands.compile import compile_task
from hybridtask.errors import TaskFileError, UnknownNameError
from hybridtask.log import log_arrays, read_log
from hybridtask.log.start import start_time_ns
from hybridtask.model.frame_tree import urdf_joints
from hybridtask.model.system import build_system
from hybridtask.taskfile import load_task

ROOT = Path(__file__).resolve().parent.parent
TASKS = ROOT / "tasks"
SCHEMAS = Path(__file__).resolve().parent / "data" / "foxglove_schemas"
FIELD = re.compile(r"[A-Za-z0-9_]+")
GRIPPER = TASKS / "crank_gripper_arm7.yaml"  # locked fingers, fixed joints, C on a fixed link
TABLE = TASKS / "table_slide.yaml"  # a constraint check: constraint.pressing
RATE = 100.0  # [Hz]: a short log
START = "2024-05-01T12:00:00Z"
START_NS = 1_714_564_800 * 10**9


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The gripper task at 100 Hz from t = 0 and from START, and the table task."""
    folder = tmp_path_factory.mktemp("foxglove")
    out = {"gripper": folder / "gripper.mcap", "shifted": folder / "shifted.mcap",
           "table": folder / "table.mcap"}
    compile_task(GRIPPER, out["gripper"], rate=RATE)
    compile_task(GRIPPER, out["shifted"], rate=RATE, start_time=START)
    compile_task(TABLE, out["table"], rate=RATE)
    return out


def _world_poses(messages: list[dict[str, Any]]) -> dict[str, pin.SE3]:
    """Every frame's pose in world, composed along the transforms of ``messages``."""
    edges = {t["child_frame_id"]: (t["parent_frame_id"], pin.XYZQUATToSE3(np.array(
        [t["translation"][a] for a in "xyz"] + [t["rotation"][a] for a in "xyzw"])))
        for m in messages for t in m["transforms"]}
    poses = {"world": pin.SE3.Identity()}

    def pose(frame: str) -> pin.SE3:
        if frame not in poses:
            parent, transform = edges[frame]
            poses[frame] = pose(parent) * transform
        return poses[frame]

    for frame in edges:
        pose(frame)
    return poses


def test_tf_is_the_urdf_tree_and_composes_to_the_link_poses(logs: dict[str, Path]) -> None:
    task = load_task(GRIPPER)
    system = build_system(task)
    robot = system.robot
    log = read_log(logs["gripper"])
    static = [m for _, m in log.messages("/tf_static")]
    assert log.topics["/tf_static"] == 1 and log.topics["/robot_description"] == 1
    urdf = {(parent, child) for _, parent, child in urdf_joints(robot.urdf_text)}
    pairs = {(t["parent_frame_id"], t["child_frame_id"])
             for m in static for t in m["transforms"]}
    # world → root, every fixed and locked URDF joint, C in its URDF frame: nothing else
    assert pairs == {("world", "link0"), ("link7", "tool0"), ("tool0", "hand"),
                     ("hand", "finger1_link"), ("hand", "finger2_link"), ("hand", "tcp"),
                     ("tcp", "hybridtask_contact")}
    finger = next(t for t in static[0]["transforms"] if t["child_frame_id"] == "finger1_link")
    assert finger["translation"]["y"] == pytest.approx(0.02)  # its locked value [m]
    q = log_arrays(log, "/joint_states", ["joints.position"])["joints.position"]
    for row, (_, message) in enumerate(log.messages("/tf")):
        moving = [(t["parent_frame_id"], t["child_frame_id"]) for t in message["transforms"]]
        assert moving[:-1] == [(f"link{i}", f"link{i + 1}") for i in range(7)]
        assert set(moving[:-1]) <= urdf and moving[-1] == ("world", "environment/contact")
        if row % 50:
            continue
        poses = _world_poses([*static, message])
        positions, quaternions = robot.link_poses_block(q[row][None])
        for name, p, quat in zip(robot.link_names, positions[0], quaternions[0], strict=True):
            expected = pin.XYZQUATToSE3(np.concatenate((p, quat)))
            assert np.abs((poses[name].inverse() * expected).homogeneous
                          - np.eye(4)).max() < 1e-12, name
        env = system.environment_pose(log_arrays(log, "/environment/state", ["s"])["s"][row])
        assert np.allclose(poses["environment/contact"].translation, env.translation,
                           atol=1e-12)


def test_robot_and_environment_descriptions(logs: dict[str, Path]) -> None:
    task = load_task(GRIPPER)
    log = read_log(logs["gripper"])
    assert log.schema_names["/robot_description"] == "std_msgs/String"
    (t, urdf), = log.messages("/robot_description")
    assert t == 0 and urdf == {"data": build_system(task).robot.urdf_text}
    (t, env), = log.messages("/environment/description")
    description = json.loads(env["data"])
    assert t == 0 and description["frame"] == "environment/contact"
    assert description["environment"]["pose"]["rotation"] == [{"x": "s_K"}]
    for topic in ("/robot_description", "/environment/description"):
        jsonschema.validate(urdf if topic == "/robot_description" else env, log.schemas[topic])


def _timestamps_as_foxglove(value: Any) -> Any:
    """json_format's RFC 3339 timestamps as Foxglove's JSON ``{sec, nsec}``."""
    if isinstance(value, dict):
        if set(value) == {"seconds", "nanos"}:
            return {"sec": value["seconds"], "nsec": value["nanos"]}
        return {k: _timestamps_as_foxglove(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_timestamps_as_foxglove(v) for v in value]
    return value


def _as_json(message: Any) -> dict[str, Any]:
    """A protobuf message as Foxglove's JSON encoding of it (field names kept, defaults
    printed, a Timestamp as {sec, nsec})."""
    raw = json_format.MessageToDict(message, preserving_proto_field_name=True,
                                    always_print_fields_with_no_presence=True)
    for field in message.DESCRIPTOR.fields:  # Timestamp fields: seconds and nanos as numbers
        if field.message_type is not None and field.message_type.full_name.endswith("Timestamp"):
            raw[field.name] = {"seconds": getattr(message, field.name).seconds,
                               "nanos": getattr(message, field.name).nanos}
    if isinstance(message, FrameTransforms):
        raw["transforms"] = [{**_as_json(t)} for t in message.transforms]
    return _timestamps_as_foxglove(raw)


@pytest.mark.parametrize("topic, message_type, schema", [
    ("/tf", FrameTransforms, "FrameTransforms"), ("/tf_static", FrameTransforms,
                                                  "FrameTransforms"),
    ("/joint_states", JointStates, "JointStates")])
def test_messages_match_foxglove_json_schemas(logs: dict[str, Path], topic: str,
                                              message_type: Any, schema: str) -> None:
    validator = jsonschema.Draft7Validator(json.loads((SCHEMAS / f"{schema}.json").read_text()))
    with logs["shifted"].open("rb") as f:
        records = [(c.topic, m.data) for _, c, m in make_reader(f).iter_messages()
                   if c.topic == topic]
    assert records
    for _, data in records[:20]:
        message = _as_json(message_type.FromString(data))
        validator.validate(message)
        assert message.get("timestamp", message.get("transforms", [{}])[0].get(
            "timestamp"))["sec"] >= START_NS // 10**9


def _foxglove_json(message: Any) -> Any:
    """A protobuf message as Foxglove's JSON encoding of it: every field (defaults included),
    times and durations as ``{sec, nsec}``, enums as numbers."""
    if message.DESCRIPTOR.full_name in ("google.protobuf.Timestamp", "google.protobuf.Duration"):
        return {"sec": message.seconds, "nsec": message.nanos}
    out: dict[str, Any] = {}
    for field in message.DESCRIPTOR.fields:
        value = getattr(message, field.name)
        repeated = field.is_repeated
        if field.message_type is not None:
            out[field.name] = ([_foxglove_json(v) for v in value] if repeated
                               else _foxglove_json(value))
        else:
            out[field.name] = list(value) if repeated else value
    return out


def test_scene_messages_match_foxglove_s_json_schema(logs: dict[str, Path]) -> None:
    """/scene against Foxglove's own SceneUpdate.json (vendored): arrows, cubes, cylinders."""
    validator = jsonschema.Draft7Validator(json.loads((SCHEMAS / "SceneUpdate.json").read_text()))
    with logs["shifted"].open("rb") as f:
        records = [m.data for _, c, m in make_reader(f).iter_messages() if c.topic == "/scene"]
    assert records
    for data in [*records[:20], records[-1]]:
        message = _foxglove_json(SceneUpdate.FromString(data))
        validator.validate(message)
        kinds = {kind for entity in message["entities"] for kind in ("arrows", "cubes",
                                                                     "cylinders")
                 if entity[kind]}
        assert "arrows" in kinds and len(message["entities"]) >= 3


def _keys(value: Any, prefix: str = "") -> list[str]:
    if isinstance(value, dict):
        return [k for key, v in value.items() for k in [f"{prefix}{key}",
                                                        *_keys(v, f"{prefix}{key}.")]]
    if isinstance(value, list):
        return [k for v in value for k in _keys(v, prefix)]
    return []


@pytest.mark.parametrize("name", ["gripper", "table"])
def test_every_field_name_is_a_foxglove_message_path_name(logs: dict[str, Path],
                                                          name: str) -> None:
    log = read_log(logs[name])
    for topic, fields in log.fields.items():
        for path in fields:
            assert all(FIELD.fullmatch(part) for part in path.split(".")), (topic, path)
    for topic in log.topics:
        _, message = next(iter(log.messages(topic)))
        for path in _keys(message):
            assert all(FIELD.fullmatch(part) for part in path.split(".")), (topic, path)


def test_a_dotted_check_name_is_read_by_its_field_name(logs: dict[str, Path]) -> None:
    log = read_log(logs["table"])
    assert "values.constraint_pressing" in log.fields["/checks"]
    values = log_arrays(log, "/checks", ["values.constraint_pressing"])
    assert values["values.constraint_pressing"].shape == (log.topics["/checks"],)
    with pytest.raises(UnknownNameError) as error:
        log_arrays(log, "/checks", ["values.constraint.pressing"])
    assert "unknown /checks field 'values.constraint.pressing'" in str(error.value)
    assert "/checkss" not in str(error.value)
    assert "values.constraint_pressing" in str(error.value)


def _records(path: Path) -> list[tuple[str, int, int, bytes]]:
    with path.open("rb") as f:
        return [(c.topic, m.log_time, m.publish_time, m.data)
                for _, c, m in make_reader(f).iter_messages(log_time_order=False)]


def test_start_time_shifts_every_log_time_and_stamp_by_exactly_its_ns(
        logs: dict[str, Path]) -> None:
    assert start_time_ns(START) == START_NS
    plain, shifted = _records(logs["gripper"]), _records(logs["shifted"])
    assert len(plain) == len(shifted)
    for (topic, t, p, data), (topic2, t2, p2, data2) in zip(plain, shifted, strict=True):
        assert topic == topic2 and t2 == t + START_NS and p2 == p + START_NS
        if data == data2:  # only the JSON descriptions carry no stamp
            assert topic.endswith("description")
    a, b = read_log(logs["gripper"]), read_log(logs["shifted"])
    assert (a.attachments, a.metadata, a.topics) == (b.attachments, b.metadata, b.topics)

    def unstamped(log: Any, topic: str) -> list[Any]:
        out = []
        for t, message in log.messages(topic):
            text = json.dumps(message)
            stamp = t // 10**9, t % 10**9
            out.append(text.replace(json.dumps({"sec": stamp[0], "nsec": stamp[1]}), "STAMP"))
        return out

    for topic in a.topics:
        assert unstamped(a, topic) == unstamped(b, topic), topic
    t = log_arrays(b, "/joint_states", ["t"])["t"]
    assert np.array_equal(t, log_arrays(a, "/joint_states", ["t"])["t"])


@pytest.mark.parametrize("value", ["yesterday", "2024-13-01", "1969-12-31T23:59:59Z"])
def test_a_bad_start_time_is_an_input_error(value: str, tmp_path: Path) -> None:
    with pytest.raises(TaskFileError, match="--start-time"):
        start_time_ns(value)
    result = CliRunner().invoke(app, ["compile", str(TABLE), "-o", str(tmp_path / "x.mcap"),
                                      "--start-time", value])
    assert result.exit_code == 2, result.output
    assert not (tmp_path / "x.mcap").exists()


def test_start_time_now_is_the_wall_clock() -> None:
    import time

    before = time.time_ns()
    assert before <= start_time_ns("now") <= time.time_ns()
    assert start_time_ns(None) == 0 and start_time_ns("2024-05-01T14:00:00+02:00") == START_NS
