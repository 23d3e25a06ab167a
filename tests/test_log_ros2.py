"""The ros2 log profile (hybridtask.log.ros2): the foxglove profile's numbers as standard ROS 2
messages, CDR with complete ros2msg definitions, as ``ros2 bag play`` reads them."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader

from hybridtask.commands.compile import compile_task
from hybridtask.commands.simulate import SimulationOptions, simulate_task
from hybridtask.errors import NumericalError, TaskFileError
from hybridtask.log import log_arrays, read_log
from hybridtask.log.ros2 import Ros2LogWriter
from hybridtask.log.ros2_msgs import DEFINITIONS, message_definition
from tests.helpers import cli_invoke, cli_output

mcap_ros2 = pytest.importorskip("mcap_ros2")
from mcap_ros2._dynamic import serialize_dynamic  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402

TASK = Path(__file__).resolve().parent / "data" / "compile_cli" / "crank_short.yaml"
SAMPLES = 1001  # at the task's own rate, 1 kHz: 16 blocks, the last one short
NS = 1_000_000_000
ONCE = ("/robot_description", "/tf_static")  # written once, at t = 0
TYPES = {
    "/robot_description": "std_msgs/msg/String",
    "/tf_static": "tf2_msgs/msg/TFMessage",
    "/joint_states": "sensor_msgs/msg/JointState",
    "/joint_states/acceleration": "std_msgs/msg/Float64MultiArray",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/environment/state": "std_msgs/msg/Float64MultiArray",
    "/contact/wrench": "geometry_msgs/msg/WrenchStamped",
    "/contact/lambda": "std_msgs/msg/Float64MultiArray",
    "/task/desired": "std_msgs/msg/Float64MultiArray",
    "/checks": "std_msgs/msg/Float64MultiArray",
}


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """crank_short (every check passes) compiled once in each profile (the CLI's --profile)."""
    folder = tmp_path_factory.mktemp("ros2")
    out = {}
    for profile in ("foxglove", "ros2"):
        out[profile] = folder / f"{profile}.mcap"
        result = cli_invoke("compile", TASK, "-o", out[profile], "--profile", profile)
        assert result.exit_code == 0, cli_output(result)
    return out


def decoded(path: Path) -> dict[str, list[tuple[int, Any, bytes]]]:
    """topic -> [(log_time, message decoded by mcap_ros2, CDR bytes)], in file order."""
    out: dict[str, list[tuple[int, Any, bytes]]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()], validate_crcs=True)
        for _schema, channel, message, msg in reader.iter_decoded_messages(
                log_time_order=False):
            assert message.publish_time == message.log_time
            out.setdefault(channel.topic, []).append((message.log_time, msg, bytes(message.data)))
    return out


def stamp_ns(stamp: Any) -> int:
    return stamp.sec * NS + stamp.nanosec


def array(rows: list[tuple[int, Any, bytes]]) -> tuple[list[str], np.ndarray]:
    """The entry names (the dimension's label) and the data of a Float64MultiArray topic."""
    labels = {tuple(d.label for d in m.layout.dim) for _, m, _ in rows}
    assert len(labels) == 1, labels
    (label,) = labels.pop()
    names = label.split(",")
    for _, m, _ in rows:
        assert [(d.size, d.stride) for d in m.layout.dim] == [(len(names), len(names))]
        assert m.layout.data_offset == 0
    return names, np.array([m.data for _, m, _ in rows])


def test_the_header_schemas_and_encodings_are_what_ros2_bag_expects(
        logs: dict[str, Path]) -> None:
    with open(logs["ros2"], "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        header = reader.get_header()
        summary = reader.get_summary()
    assert summary is not None
    assert header.profile == "ros2"
    assert header.library.startswith("hybridtask ")  # hybridtask's mark: it may replace it
    channels = {c.topic: c for c in summary.channels.values()}
    assert {t: summary.schemas[c.schema_id].name for t, c in channels.items()} == TYPES
    for channel in channels.values():
        schema = summary.schemas[channel.schema_id]
        assert channel.message_encoding == "cdr"
        assert schema.encoding == "ros2msg"
        assert schema.data.decode() == message_definition(schema.name)
    counts = summary.statistics.channel_message_counts if summary.statistics else {}
    assert {t: counts[c.id] for t, c in channels.items()} == {
        t: 1 if t in ONCE else SAMPLES for t in TYPES}


def test_every_message_definition_is_complete_and_parses() -> None:
    """Each definition: the type's fields, then each type it uses once after a 80-'=' line
    and 'MSG: pkg/msg/Type'; the ROS 2 parser (mcap_ros2's rosidl adapter) reads every part."""
    for name in DEFINITIONS:
        text = message_definition(name)
        parts = text.split("=" * 80 + "\n")
        assert parts[0] == DEFINITIONS[name]
        deps = []
        for part in parts[1:]:
            first, _, body = part.partition("\n")
            match = re.fullmatch(r"MSG: (\w+/msg/\w+)", first)
            assert match, first
            assert body == DEFINITIONS[match.group(1)]
            deps.append(match.group(1))
        assert len(set(deps)) == len(deps) and name not in deps
        encoders = serialize_dynamic(name, text)
        assert name in encoders and set(deps) <= set(encoders)
    assert "MSG: builtin_interfaces/msg/Time" in message_definition("tf2_msgs/msg/TFMessage")


def test_the_bytes_are_those_of_the_ros2_encoder(logs: dict[str, Path]) -> None:
    """Our block packer's CDR equals mcap_ros2's encoding of the decoded message (alignment,
    string NULs, sequence lengths), on every topic, on the first block and the last sample."""
    with open(logs["ros2"], "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    definitions = {s.name: s.data.decode() for s in summary.schemas.values()}
    for topic, rows in decoded(logs["ros2"]).items():
        encode = serialize_dynamic(TYPES[topic], definitions[TYPES[topic]])[TYPES[topic]]
        for _, msg, data in [*rows[:64], rows[-1]]:
            assert encode(msg) == data, topic


def test_every_value_equals_the_foxglove_profiles(logs: dict[str, Path]) -> None:
    fox = read_log(logs["foxglove"])
    ros = decoded(logs["ros2"])
    times = log_arrays(fox, "/joint_states", ["log_time"])["log_time"]
    assert len(times) == SAMPLES
    for topic, rows in ros.items():
        if topic in ONCE:
            assert [t for t, _, _ in rows] == [0], topic
            continue
        assert [t for t, _, _ in rows] == times.tolist(), topic
        for t, msg, _ in rows:  # every header's stamp is the log time
            for header in ([tf.header for tf in msg.transforms] if topic == "/tf" else
                           [msg.header] if hasattr(msg, "header") else []):
                assert stamp_ns(header.stamp) == t

    joints = fox.messages("/joint_states")
    names = [j["name"] for j in next(iter(joints))[1]["joints"]]
    js = ros["/joint_states"]
    assert all(m.name == names and m.header.frame_id == "" for _, m, _ in js)
    for field, ros_field in (("position", "position"), ("velocity", "velocity"),
                             ("effort", "effort")):
        expected = log_arrays(fox, "/joint_states", [f"joints.{field}"])[f"joints.{field}"]
        assert np.array_equal(np.array([getattr(m, ros_field) for _, m, _ in js]), expected)
    labels, qddot = array(ros["/joint_states/acceleration"])
    assert labels == names
    assert np.array_equal(qddot, log_arrays(fox, "/joint_states", ["joints.acceleration"])[
        "joints.acceleration"])

    fox_tf = [m for _, m in fox.messages("/tf")]
    for (_, msg, _), expected in zip(ros["/tf"], fox_tf, strict=True):
        assert [(tf.child_frame_id, tf.header.frame_id) for tf in msg.transforms] == [
            (tf["child_frame_id"], tf["parent_frame_id"]) for tf in expected["transforms"]]
        got = [[getattr(tf.transform.translation, a) for a in "xyz"]
               + [getattr(tf.transform.rotation, a) for a in "xyzw"] for tf in msg.transforms]
        assert got == [[tf["translation"][a] for a in "xyz"] + [tf["rotation"][a] for a in "xyzw"]
                       for tf in expected["transforms"]]

    wrench = ros["/contact/wrench"]
    assert {m.header.frame_id for _, m, _ in wrench} == {"world"}
    assert np.array_equal(
        np.array([[getattr(getattr(m.wrench, p), a) for p in ("force", "torque") for a in "xyz"]
                  for _, m, _ in wrench]),
        log_arrays(fox, "/contact/wrench", ["wrench"])["wrench"])

    for topic, groups in (("/environment/state", ("s", "s_dot", "s_ddot")),
                          ("/contact/lambda", ("active", "reaction")),
                          ("/task/desired", ("values",)), ("/checks", ("values",))):
        labels, data = array(ros[topic])
        fields = fox.fields[topic]
        expected_labels = [f.removeprefix("values.") for f in fields
                           if f.split(".")[0] in groups]
        assert labels == expected_labels, topic
        assert np.array_equal(data, np.hstack([
            log_arrays(fox, topic, [g])[g] for g in groups])), topic


def test_the_robot_description_metadata_and_attachments(logs: dict[str, Path]) -> None:
    fox, ros = read_log(logs["foxglove"]), read_log(logs["ros2"])
    ((t, msg, _),) = decoded(logs["ros2"])["/robot_description"]
    urdf = [data for name, data in fox.attachments.items() if name.endswith(".urdf")]
    assert t == 0 and [msg.data.encode()] == urdf
    assert ros.attachments == fox.attachments and ros.media_types == fox.media_types
    assert ros.summary == fox.summary and ros.summary["passed"] is True
    meta = {k: v for k, v in ros.metadata["hybridtask.summary"].items() if k != "library"}
    assert meta == {k: v for k, v in fox.metadata["hybridtask.summary"].items()
                    if k != "library"}
    assert ros.metadata["hybridtask.summary"]["library"] == ros.library


def test_same_input_same_bytes_and_the_file_may_be_replaced(logs: dict[str, Path],
                                                            tmp_path: Path) -> None:
    """Compiled again over its own file (no --force: hybridtask's mark is in the header's
    library, the profile being ros2's), the file is byte for byte the same."""
    out = tmp_path / "again.mcap"
    shutil.copyfile(logs["ros2"], out)
    compile_task(TASK, out, log_profile="ros2")
    assert out.read_bytes() == logs["ros2"].read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["again.mcap"]  # no temporary left


def test_an_unknown_profile_is_refused_before_the_run(tmp_path: Path) -> None:
    out = tmp_path / "x.mcap"
    result = cli_invoke("compile", TASK, "-o", out, "--profile", "ros1")
    assert result.exit_code == 2
    assert "unknown log profile 'ros1'. Available profiles: foxglove, ros2" in cli_output(result)
    with pytest.raises(TaskFileError, match="unknown log profile"):
        simulate_task(TASK, SimulationOptions(log_profile="rosbag"), log=out)
    assert list(tmp_path.iterdir()) == []


def test_simulate_writes_the_ros2_profile(tmp_path: Path) -> None:
    out = tmp_path / "sim.mcap"
    simulate_task(TASK, SimulationOptions(duration=0.02, log_profile="ros2"), log=out)
    ros = decoded(out)
    assert set(ros) == set(TYPES)
    assert len(ros["/joint_states"]) == 21 and len(ros["/robot_description"]) == 1
    assert len(ros["/tf_static"]) == 1
    labels, _ = array(ros["/checks"])
    assert "coupling_residual" in labels and "velocity_residual" not in labels


def _writer(path: Path) -> Ros2LogWriter:
    return Ros2LogWriter(path, joint_names=["j1", "j2"], coordinate_names=["s1"],
                         active_names=["f"], reaction_names=["m"], check_names=["c"],
                         desired_names=["s1"], frame_names=["tool"])


def _block(n: int) -> dict[str, Any]:
    rows = np.arange(n, dtype=float)[:, None]
    pair = rows + np.array([0.0, 1.0])
    quaternion = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1, 1))
    return dict(q=pair, qdot=pair * 2, qddot=pair * 3, u=-pair,
                frame_positions=np.zeros((n, 1, 3)) + rows[:, :, None],
                frame_quaternions=quaternion, s=rows, sdot=rows, sddot=rows,
                wrench6=np.zeros((n, 6)) + rows, lambda_A=rows, lambda_R=rows, desired=rows,
                checks=rows)


def test_a_nan_names_its_topic_and_field_and_writes_no_later_sample(tmp_path: Path) -> None:
    path = tmp_path / "nan.mcap"
    data = _block(100)
    data["qddot"][70, 1] = np.nan
    with _writer(path) as writer, pytest.raises(NumericalError) as err:
        writer.write_block(np.arange(100) / 100, **data)
    assert "/joint_states/acceleration" in str(err.value)
    assert "data[j2]" in str(err.value) and "t=0.7 s" in str(err.value)
    ros = decoded(path)  # the writer closed: the samples before the NaN are in the file
    assert {topic: len(rows) for topic, rows in ros.items()} == {
        t: 70 for t in TYPES if t not in ONCE}


def test_an_aborted_log_leaves_no_file(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError, match="stop"), _writer(tmp_path / "x.mcap") as writer:
        writer.write_block(np.arange(3) / 100, **_block(3))
        raise RuntimeError("stop")
    assert list(tmp_path.iterdir()) == []


def test_write_sample_gives_the_bytes_of_write_block(tmp_path: Path) -> None:
    data = _block(70)
    with _writer(tmp_path / "block.mcap") as writer:
        writer.write_block(np.arange(70) / 100, **data)
    with _writer(tmp_path / "sample.mcap") as writer:
        for i in range(70):
            writer.write_sample(
                i / 100, q=data["q"][i], qdot=data["qdot"][i], qddot=data["qddot"][i],
                u=data["u"][i], frames={"tool": (data["frame_positions"][i, 0],
                                                 data["frame_quaternions"][i, 0], "world")},
                s=data["s"][i], sdot=data["sdot"][i], sddot=data["sddot"][i],
                wrench6=data["wrench6"][i], lambda_A=data["lambda_A"][i],
                lambda_R=data["lambda_R"][i], desired={"s1": data["desired"][i, 0]},
                checks={"c": data["checks"][i, 0]})
    assert (tmp_path / "block.mcap").read_bytes() == (tmp_path / "sample.mcap").read_bytes()
    ros = decoded(tmp_path / "block.mcap")
    assert [m.position for _, m, _ in ros["/joint_states"][:2]] == [[0.0, 1.0], [1.0, 2.0]]
    assert ros["/joint_states/acceleration"][1][1].data == [3.0, 6.0]


def test_pymcap_doctor_accepts_the_ros2_log(logs: dict[str, Path]) -> None:
    doctor = shutil.which("pymcap-cli")
    if doctor is None:
        pytest.skip("pymcap-cli is not installed")
    run = subprocess.run([doctor, "doctor", str(logs["ros2"]), "--strict-message-order"],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "passed MCAP doctor checks" in " ".join(run.stdout.split()), run.stdout
