"""``hybridtask compile`` and ``hybridtask inspect`` end to end (SPEC §8, §10–§12).

Every test goes through the typer app (``CliRunner``) or the console script and checks exit
codes, what is printed, and the MCAP file read back with the CRC-validating reader.

Runtime: the built-in tasks are compiled at ``--rate 250`` (a quarter of their samples).
At 250 Hz the discrete closed loop's O(h²) tracking error and energy-balance residual exceed
the tolerances tuned for 1 kHz (1e-6), so those copies relax ``s_tracking_*`` and the energy
balances (and only those); two tasks are also compiled unchanged at their own rate. The
other tests use the shortened tasks in ``tests/data/compile_cli/``.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
from mcap.reader import make_reader
from typer.testing import CliRunner

import hybridtask.commands.compile as compiler
from hybridtask.cli import app
from hybridtask.log import SUMMARY_METADATA, log_arrays, read_log
from hybridtask.model.environment import EnvironmentModel
from hybridtask.model.robot import RobotModel
from hybridtask.run.blocks import BLOCK
from hybridtask.run.reference import task_profiles
from hybridtask.taskfile import load_task

ROOT = Path(__file__).resolve().parent.parent
TASKS = ROOT / "tasks"
DATA = Path(__file__).resolve().parent / "data" / "compile_cli"
TOPICS = ("/joint_states", "/tf", "/environment/state", "/contact/wrench", "/contact/lambda",
          "/task/desired", "/checks", "/scene")
#: The topics of one message at t = 0.
ONCE_TOPICS = ("/tf_static", "/robot_description", "/environment/description")
#: Tolerances relaxed for the 250 Hz copies of the built-in tasks (see the module docstring).
RELAXED_AT_250_HZ = {"s_tracking_rad": 1e-4, "s_tracking_m": 1e-4,
                     "energy_balance_robot": 1e-5, "energy_balance_environment": 1e-5}
NS = 1_000_000_000


# -- helpers ---------------------------------------------------------------------------------


def invoke(*args: object, env: dict[str, str] | None = None) -> Any:
    """Run the CLI in-process; a Python traceback or an uncaught exception is a failure."""
    result = CliRunner().invoke(app, [str(a) for a in args], env=env)
    assert "Traceback" not in result.output, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), (
        f"{type(result.exception).__name__}: {result.exception}\n{result.output}")
    return result


def flat(text: str) -> str:
    """Output with whitespace runs collapsed (rich wraps long lines)."""
    return " ".join(text.split())


def leftovers(folder: Path) -> list[str]:
    """Temporary files of the atomic writer (hidden ``.x.mcap.*.mcap.tmp``) in ``folder``."""
    return sorted(n for n in os.listdir(folder) if n.endswith(".tmp")) if folder.exists() else []


def relaxed_copy(task_file: Path, folder: Path) -> Path:
    """``task_file`` copied into ``folder`` under the same name, with its URDF paths (the
    robot's, and an object's) made absolute and the tolerances of ``RELAXED_AT_250_HZ``;
    everything else byte for byte."""
    text = task_file.read_text(encoding="utf-8")
    assert "tolerances:" not in text, "merge the task's own tolerances here"

    def absolute(m: re.Match[str]) -> str:
        return m.group(1) + json.dumps(str((task_file.parent / m.group(2)).resolve()))

    text, count = re.subn(r"^(\s*urdf:\s*)(\S+)", absolute, text, flags=re.M)
    assert count == 1 + ("\n  urdf:" in text.split("\nenvironment:")[1])
    block = "  tolerances: {" + ", ".join(f"{k}: {v:g}" for k, v in RELAXED_AT_250_HZ.items())
    block += "}"
    if re.search(r"^checks:[ \t]*$", text, flags=re.M):
        text = re.sub(r"^checks:[ \t]*$", "checks:\n" + block, text, count=1, flags=re.M)
    else:
        assert not re.search(r"^checks:", text, flags=re.M)
        text = text.rstrip("\n") + "\nchecks:\n" + block + "\n"
    out = folder / task_file.name
    out.write_text(text, encoding="utf-8")
    return out


def expected_samples(task_file: Path, rate: float) -> int:
    """round(duration·rate) + 1, the duration from the task's own profiles."""
    task = load_task(task_file)
    duration = task_profiles(task, EnvironmentModel(task.environment, task.parameters)).duration
    return round(duration * rate) + 1


def urdf_of(task_file: Path) -> Path:
    m = re.search(r"^\s*urdf:\s*(\S+)", task_file.read_text(encoding="utf-8"), flags=re.M)
    assert m is not None
    return (task_file.parent / json.loads(m.group(1)) if m.group(1).startswith('"')
            else task_file.parent / m.group(1)).resolve()


def message_records(path: Path) -> list[tuple[str, int, int, int, bytes]]:
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        return [(ch.topic, m.log_time, m.publish_time, m.sequence, bytes(m.data))
                for _s, ch, m in reader.iter_messages(log_time_order=False)]


def checks_by_name(payload: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {c["name"]: c for c in payload["checks"]}


@pytest.fixture(scope="module")
def short_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """crank_short.yaml compiled once at its own rate (1 kHz, 1001 samples, all checks pass)."""
    out = tmp_path_factory.mktemp("short") / "crank_short.mcap"
    result = invoke("compile", DATA / "crank_short.yaml", "-o", out)
    assert result.exit_code == 0, result.output
    return out


# -- 1. every built-in task compiles to a complete log ---------------------------------------


#: the log's structure, message by message, for one task of each kind: the crank, force mode,
#: locked joints, an environment from a URDF with d = 2 (every built-in task's log is
#: checked by its topic counts in tests/test_builtin_tasks.py)
LOG_TASKS = [TASKS / f"{name}.yaml" for name in ("crank_free_knob", "drawer_friction",
                                                 "crank_gripper_arm7", "door_lever")]


@pytest.mark.parametrize("task_file", LOG_TASKS, ids=lambda p: p.stem)
def test_builtin_task_compiles_to_a_complete_log(task_file: Path, tmp_path: Path) -> None:
    rate = 250
    source = relaxed_copy(task_file, tmp_path)
    out = tmp_path / "out" / "x.mcap"  # the folder does not exist yet: created like mkdir -p
    result = invoke("compile", source, "-o", out, "--rate", rate)
    assert result.exit_code == 0, result.output
    assert "all checks pass" in result.stdout
    assert "x.mcap" in flat(result.stdout)
    assert leftovers(out.parent) == []

    n = expected_samples(source, rate)
    log = read_log(out)  # every CRC checked
    for topic in TOPICS:
        assert log.topics.get(topic) == n, (topic, log.topics)
    assert log.schema_names["/joint_states"] == "foxglove.JointStates"
    assert log.schema_names["/tf"] == "foxglove.FrameTransforms"
    assert "hybridtask" in log.metadata[SUMMARY_METADATA]["library"]  # the header: the SDK's

    times = np.array([round(i / rate * NS) for i in range(n)], dtype=np.int64)
    for topic in TOPICS:
        np.testing.assert_array_equal(log_arrays(log, topic, ["log_time"])["log_time"], times,
                                      err_msg=topic)
    assert log.start_time == 0 and log.end_time == times[-1]
    for (log_time, msg), expect in zip(log.messages("/tf"), times, strict=True):
        assert log_time == expect
        assert msg["transforms"], "no frames on /tf"
        for tf in msg["transforms"]:
            assert tf["timestamp"]["sec"] * NS + tf["timestamp"]["nsec"] == log_time
    stamps = log_arrays(log, "/joint_states", ["timestamp.sec", "timestamp.nsec"])
    np.testing.assert_array_equal(
        stamps["timestamp.sec"].astype(np.int64) * NS + stamps["timestamp.nsec"].astype(np.int64),
        times)

    urdf = urdf_of(source)
    assert log.attachments[source.name] == source.read_bytes()
    assert log.attachments[urdf.name] == urdf.read_bytes()
    assert log.media_types[source.name] == "application/yaml"
    assert log.media_types[urdf.name] == "application/xml"

    assert log.summary["passed"] is True
    assert log.summary["samples"] == n and log.summary["rate"] == rate
    flat_meta = log.metadata[SUMMARY_METADATA]
    assert flat_meta["passed"] == "true"
    verdicts = {k: v for k, v in flat_meta.items() if k.startswith("check.")}
    assert verdicts and set(verdicts.values()) == {"pass"}


def test_pymcap_doctor_accepts_the_log(short_log: Path) -> None:
    doctor = shutil.which("pymcap-cli")
    if doctor is None:
        pytest.skip("pymcap-cli is not installed")
    run = subprocess.run([doctor, "doctor", str(short_log), "--strict-message-order"],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "passed MCAP doctor checks" in flat(run.stdout), run.stdout


# -- 2. --json -------------------------------------------------------------------------------


def test_json_result_at_the_tasks_own_rate(tmp_path: Path) -> None:
    """The unchanged task at its own rate (1 kHz, 1 s of the crank, whose reactions make the
    jamming check sigma_min_JtYR): exit 0 and JSON only on stdout."""
    source = DATA / "crank_short.yaml"
    out = tmp_path / "crank_short.mcap"
    result = invoke("compile", source, "-o", out, "--json")
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)  # nothing else on stdout
    assert result.stdout.lstrip().startswith("{")
    n = expected_samples(source, 1000)
    assert payload["passed"] is True
    assert payload["samples"] == n and payload["rate"] == 1000
    assert payload["output"] == str(out)

    robot = RobotModel.from_spec(load_task(source).robot)
    joints = payload["joints"]
    assert [j["name"] for j in joints] == list(robot.joint_names)
    np.testing.assert_array_equal([j["limit"] for j in joints], robot.effort_limit)
    effort = np.abs(log_arrays(out, "/joint_states", ["joints.effort"])["joints.effort"])
    assert effort.shape == (n, robot.n)
    np.testing.assert_allclose([j["peak_torque"] for j in joints], effort.max(axis=0),
                               rtol=1e-12, atol=1e-12)
    for j in joints:
        assert 0 <= j["peak_torque"] <= j["limit"]

    checks = payload["checks"]
    assert checks
    for c in checks:
        assert {"name", "value", "tolerance", "passed", "time"} <= set(c), c
        assert c["passed"] is True, c
        assert c["time"] is None or 0.0 <= c["time"] <= (n - 1) / 1000
    names = {c["name"] for c in checks}
    assert {"torque_limit_ratio", "coupling_residual", "sigma_min_JtYR",
            "energy_balance_environment"} <= names


# -- 3. reproducible -------------------------------------------------------------------------


def _compile_twice(tmp_path: Path) -> tuple[Path, Path]:
    out = tmp_path / "x.mcap"
    first = tmp_path / "first.mcap"
    codes = []
    for _ in range(2):
        if out.exists():
            out.rename(first)
        codes.append(invoke("compile", DATA / "crank_short.yaml", "-o", out, "--rate", 250)
                     .exit_code)
    assert codes[0] == codes[1] and codes[0] in (0, 1), codes
    return first, out


def test_compile_twice_gives_the_same_messages_and_attachments(tmp_path: Path) -> None:
    first, second = _compile_twice(tmp_path)
    assert message_records(first) == message_records(second)
    a, b = read_log(first), read_log(second)
    assert a.attachments == b.attachments and a.library == b.library


def test_compile_twice_gives_byte_identical_files(tmp_path: Path) -> None:
    first, second = _compile_twice(tmp_path)
    a, b = read_log(first).summary, read_log(second).summary
    differ = sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))
    assert first.read_bytes() == second.read_bytes(), f"summary keys that differ: {differ}"


# -- 4. atomic output ------------------------------------------------------------------------


def test_invalid_input_leaves_no_file(tmp_path: Path) -> None:
    out = tmp_path / "out" / "x.mcap"
    result = invoke("compile", DATA / "invalid_unknown_name.yaml", "-o", out)
    assert result.exit_code == 2, result.output
    assert re.search(r"invalid_unknown_name\.yaml:\d+:\d+", result.output), result.output
    assert "y_B" in result.output
    assert not out.exists()
    assert not out.parent.exists() or os.listdir(out.parent) == []
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("case", ["invalid_task", "output_is_a_folder", "missing_task"])
def test_failing_input_leaves_a_previous_output_untouched(case: str, tmp_path: Path) -> None:
    out = tmp_path / "x.mcap"
    out.write_bytes(b"previous run")
    before = out.stat().st_mtime_ns
    if case == "invalid_task":
        args: tuple[object, ...] = (DATA / "invalid_unknown_name.yaml", "-o", out)
    elif case == "missing_task":
        args = (tmp_path / "no_such_task.yaml", "-o", out)
    else:
        (tmp_path / "folder").mkdir()
        args = (DATA / "crank_short.yaml", "-o", tmp_path / "folder")
    result = invoke("compile", *args)
    assert result.exit_code == 2, result.output
    if case == "missing_task":
        assert "no_such_task.yaml" in flat(result.output)
    assert out.read_bytes() == b"previous run" and out.stat().st_mtime_ns == before
    assert leftovers(tmp_path) == [] and leftovers(tmp_path / "folder") == []
    assert sorted(os.listdir(tmp_path)) == (["folder", "x.mcap"] if case == "output_is_a_folder"
                                            else ["x.mcap"])


def test_invalid_input_with_json_prints_one_error_object(tmp_path: Path) -> None:
    source = DATA / "invalid_unknown_name.yaml"
    result = invoke("compile", source, "-o", tmp_path / "x.mcap", "--json")
    assert result.exit_code == 2, result.output
    error = json.loads(result.stdout)["error"]
    assert error["kind"] == "invalid input" and error["exit_code"] == 2
    assert (error["file"], error["line"], error["column"]) == (str(source), 27, 22)
    assert error["field"] == "environment.pose.position[1]"
    assert "unknown name 'y_B'" in error["reason"] and error["reason"] in error["message"]
    assert "y_B" in result.stderr
    assert os.listdir(tmp_path) == []


def test_default_output_is_beside_the_task_file(tmp_path: Path) -> None:
    source = relaxed_copy(DATA / "crank_short.yaml", tmp_path)
    result = invoke("compile", source, "--rate", 250)
    assert result.exit_code in (0, 1), result.output
    assert sorted(os.listdir(tmp_path)) == ["crank_short.mcap", "crank_short.yaml"]
    assert read_log(tmp_path / "crank_short.mcap").topics["/checks"] == 251


def test_unwritable_output_folder_is_an_input_error(tmp_path: Path) -> None:
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    result = invoke("compile", DATA / "crank_short.yaml", "-o", blocker / "sub" / "x.mcap")
    assert result.exit_code == 2, result.output
    assert "a_file" in flat(result.output)
    assert sorted(os.listdir(tmp_path)) == ["a_file"]


class _Interrupt:
    """A progress callback (called once a block of samples) that raises ``exc`` at its call
    ``at`` (-1: at the last sample)."""

    def __init__(self, at: int, exc: type[BaseException]) -> None:
        self.at, self.exc, self.calls = at, exc, 0

    def __call__(self, done: int, total: int) -> None:
        self.calls += 1
        if (done == total) if self.at == -1 else self.calls == self.at:
            raise self.exc("interrupted by the test")


@pytest.mark.parametrize("at", [1, 2, -1], ids=["first", "middle", "last"])
@pytest.mark.parametrize("previous", [False, True], ids=["fresh", "previous"])
def test_keyboard_interrupt_leaves_no_file(at: int, previous: bool, tmp_path: Path) -> None:
    out = tmp_path / "x.mcap"
    if previous:
        out.write_bytes(b"previous run")
    interrupt = _Interrupt(at, KeyboardInterrupt)
    with pytest.raises(KeyboardInterrupt):
        compiler.compile_task(DATA / "crank_short.yaml", out, rate=250, force=True,
                              progress=interrupt)
    assert interrupt.calls == (-(-251 // BLOCK) if at == -1 else at)
    assert os.listdir(tmp_path) == (["x.mcap"] if previous else [])
    if previous:
        assert out.read_bytes() == b"previous run"


def test_exception_mid_compile_leaves_the_previous_output(tmp_path: Path) -> None:
    out = tmp_path / "x.mcap"
    out.write_bytes(b"previous run")
    with pytest.raises(RuntimeError, match="interrupted by the test"):
        compiler.compile_task(DATA / "crank_short.yaml", out, rate=250, force=True,
                              progress=_Interrupt(3, RuntimeError))
    assert os.listdir(tmp_path) == ["x.mcap"] and out.read_bytes() == b"previous run"


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP],
                         ids=["SIGINT", "SIGTERM", "SIGHUP"])
def test_a_signal_to_the_command_leaves_no_file(signum: int, tmp_path: Path) -> None:
    """A real signal to ``hybridtask compile`` while it writes: exit 128 + N, no file, no temp."""
    out = tmp_path / "x.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-c", "from hybridtask.cli import main; main()", "compile",
         str(DATA / "crank_short.yaml"), "-o", str(out), "--rate", "20000"],  # ~5 s of work
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 60
        while not leftovers(tmp_path):  # the temporary file appears with the first sample
            assert proc.poll() is None, "compile ended before it could be interrupted"
            assert time.monotonic() < deadline, "no temporary file after 60 s"
            time.sleep(0.01)
        proc.send_signal(signum)
        _stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 128 + signum, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    assert os.listdir(tmp_path) == []


# -- 5. torque limits ------------------------------------------------------------------------


def test_torque_limits_fail_with_the_joint_and_first_failure(tmp_path: Path) -> None:
    task = DATA / "crank_torque_limits.yaml"
    out = tmp_path / "x.mcap"
    human = invoke("compile", task, "-o", out, env={"COLUMNS": "250"})
    assert human.exit_code == 1, human.output
    text = flat(human.stdout)
    assert "torque_limit_ratio" in text and "FAIL" in text and "checks failed" in text

    # Independently from the log: the first sample above a limit and the joint there.
    log = read_log(out)
    assert log.summary["passed"] is False
    assert log.metadata[SUMMARY_METADATA]["passed"] == "false"
    assert log.metadata[SUMMARY_METADATA]["check.torque_limit_ratio"] == "fail"
    arrays = log_arrays(log, "/joint_states", ["t", "joints.effort"])
    names = [j["name"] for j in next(log.messages("/joint_states"))[1]["joints"]]
    ratio = np.abs(arrays["joints.effort"]) / 5.0
    over = np.flatnonzero(ratio.max(axis=1) > 1.0)
    assert over.size
    first = int(over[0])
    first_joint = names[int(np.argmax(ratio[first]))]
    worst = np.unravel_index(np.argmax(ratio), ratio.shape)
    assert f"first at t = {arrays['t'][first]:.3f} s: joint {first_joint}" in text
    assert f"joint {names[worst[1]]}" in text

    result = invoke("compile", task, "-o", tmp_path / "y.mcap", "--json")
    assert result.exit_code == 1
    payload = json.loads(result.stdout)
    assert payload["passed"] is False
    torque = checks_by_name(payload)["torque_limit_ratio"]
    assert torque["passed"] is False
    assert torque["value"] == pytest.approx(ratio.max(), rel=1e-12)
    assert torque["time"] == pytest.approx(arrays["t"][worst[0]], abs=1e-12)
    assert torque["first_failure"] == pytest.approx(arrays["t"][first], abs=1e-12)
    assert first_joint in torque["detail"] and names[worst[1]] in torque["detail"]
    assert [j["limit"] for j in payload["joints"]] == [5.0] * 6
    # the torques are not clipped silently: the logged u exceeds the limits
    assert max(j["peak_torque"] for j in payload["joints"]) > 5.0


# -- 6. over-specified dynamic coordinate ----------------------------------------------------


def test_motion_and_inconsistent_force_fail_mode_mismatch(tmp_path: Path) -> None:
    task = DATA / "crank_mode_mismatch.yaml"
    out = tmp_path / "x.mcap"
    result = invoke("compile", task, "-o", out, "--json")
    assert result.exit_code == 1, result.output
    payload = json.loads(result.stdout)
    mismatch = checks_by_name(payload)["mode_mismatch"]
    assert mismatch["passed"] is False and "s_D" in mismatch["detail"]

    # The worst value and its time are those of the logged per-sample values.
    series = log_arrays(out, "/checks", ["t", "values.mode_mismatch"])
    values = series["values.mode_mismatch"]
    i = int(np.argmax(values))
    assert mismatch["value"] == pytest.approx(values[i], rel=1e-12)
    assert mismatch["time"] == pytest.approx(series["t"][i], abs=1e-12)
    # The logged f_t obeys the crank's dynamics (14b): r f_t = I_c s̈ + D_c ṡ + g l_c m_c cos s
    # (T_DᵀY_A = r), and the mismatch is its distance to the force profile, which is 0 at
    # t = 0 (where f_t is about the force holding the crank against gravity, g l_c m_c / r)
    # and holds 5 N at the end.
    p = load_task(task).parameters
    lam = log_arrays(out, "/contact/lambda", ["active.f_t"])["active.f_t"]
    st = log_arrays(out, "/environment/state", ["s.s_D", "s_dot.s_D", "s_ddot.s_D"])
    s, sd, sdd = st["s.s_D"], st["s_dot.s_D"], st["s_ddot.s_D"]
    np.testing.assert_allclose(
        p["r"] * lam, p["I_c"] * sdd + p["D_c"] * sd + p["g"] * p["l_c"] * p["m_c"] * np.cos(s),
        rtol=0, atol=1e-9)
    assert values[0] == pytest.approx(lam[0], rel=1e-12)
    assert lam[0] == pytest.approx(p["g"] * p["l_c"] * p["m_c"] / p["r"], rel=1e-2)
    assert values[-1] == pytest.approx(abs(lam[-1] - 5.0), rel=1e-9)
    assert mismatch["value"] > values[0]

    human = invoke("compile", task, "-o", tmp_path / "y.mcap", env={"COLUMNS": "250"})
    assert human.exit_code == 1
    row = next(line for line in human.stdout.splitlines() if "mode_mismatch" in line)
    assert "FAIL" in row and "s_D" in row and f"{mismatch['time']:.3f}" in row, row


# -- 7. jamming ------------------------------------------------------------------------------

JAMMING = DATA / "jamming_wrist.yaml"
Q_SINGULAR = np.array([0.0, -1.0, 1.4, -0.4, 0.0, 0.3])


def test_jamming_task_is_built_at_a_wrist_singularity() -> None:
    """The task file's numbers: Γ(0) = k(q) and Jᵀ(0, 0, 0, 1, 0, 0) = 0 there."""
    task = load_task(JAMMING)
    robot = RobotModel.from_spec(task.robot)
    pose = robot.contact_pose(Q_SINGULAR)
    p = task.parameters
    np.testing.assert_allclose(pose.translation, [p["px"], p["py"], p["pz"]], atol=1e-15)
    np.testing.assert_allclose(pin.rpy.matrixToRpy(pose.rotation),
                               [p["roll0"], p["pitch0"], p["yaw0"]], atol=1e-15)
    J = robot.jacobian(Q_SINGULAR)
    assert np.linalg.norm(J.T @ np.array([0, 0, 0, 1.0, 0, 0])) < 1e-12
    env = EnvironmentModel(task.environment, task.parameters).terms(np.zeros(5), np.zeros(5))
    assert env.Y_R.shape == (6, 1)
    y = env.Y_R[:, 0] / np.linalg.norm(env.Y_R[:, 0])
    np.testing.assert_allclose(np.abs(y), [0, 0, 0, 1, 0, 0], atol=1e-12)


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
def test_jamming_compile_fails_cleanly(tmp_path: Path) -> None:
    result = invoke("compile", JAMMING, "-o", tmp_path / "x.mcap")
    assert result.exit_code == 1, result.output
    assert leftovers(tmp_path) == []


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
def test_jamming_compile_names_sigma_min_JtYR(tmp_path: Path) -> None:
    result = invoke("compile", JAMMING, "-o", tmp_path / "x.mcap", env={"COLUMNS": "250"})
    assert result.exit_code == 1, result.output
    row = next((line for line in result.output.splitlines() if "sigma_min_JtYR" in line), "")
    assert "FAIL" in row, result.output


# -- 8. inspect ------------------------------------------------------------------------------


def test_inspect_lists_topics_with_counts(short_log: Path) -> None:
    result = invoke("inspect", short_log)
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    for topic in TOPICS:
        row = next(line for line in lines if re.search(rf"\s{re.escape(topic)}\s", line))
        assert re.search(r"\b1001\b", row), row
    assert "foxglove.JointStates" in result.stdout
    assert "crank_short.yaml" in result.stdout and "arm6.urdf" in result.stdout
    assert "all pass" in result.stdout


def test_inspect_json(short_log: Path) -> None:
    result = invoke("inspect", short_log, "--json")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["samples"] == 1001 and summary["passed"] is True
    assert summary["duration"] == pytest.approx(1.0, abs=1e-12)
    assert {t: v["messages"] for t, v in summary["topics"].items()} == {
        **dict.fromkeys(TOPICS, 1001), **dict.fromkeys(ONCE_TOPICS, 1)}
    assert summary["topics"]["/tf"]["schema"] == "foxglove.FrameTransforms"
    assert summary["attachments"]["crank_short.yaml"]["size"] == (
        (DATA / "crank_short.yaml").stat().st_size)
    assert summary["attachments"]["arm6.urdf"]["size"] == (
        (TASKS / "robots" / "arm6.urdf").stat().st_size)
    assert set(summary["checks"].values()) == {"pass"}


def _corrupt(data: bytes, how: str, task_text: bytes) -> bytes:
    b = bytearray(data)
    if how == "flip_middle":
        b[len(b) // 2] ^= 0xFF
    elif how == "flip_attachment":  # attachments are stored uncompressed
        i = data.index(task_text[:200])
        b[i + 100] ^= 0x01
    elif how == "flip_summary":
        b[-200] ^= 0x01
    elif how == "truncated":
        del b[-100:]
    elif how == "empty":
        b = bytearray()
    elif how == "not_mcap":
        b = bytearray(task_text)
    return bytes(b)


@pytest.mark.parametrize("how", ["flip_middle", "flip_attachment", "flip_summary", "truncated",
                                 "empty", "not_mcap"])
def test_inspect_corrupted_log(how: str, short_log: Path, tmp_path: Path) -> None:
    bad = tmp_path / f"bad_{how}.mcap"
    bad.write_bytes(_corrupt(short_log.read_bytes(), how,
                             (DATA / "crank_short.yaml").read_bytes()))
    for args in ((), ("--json",)):
        result = invoke("inspect", bad, *args)
        assert result.exit_code == 2, (how, result.output)
        assert bad.name in flat(result.stderr), result.output
        if args:  # one error object on stdout, naming the file
            assert bad.name in json.loads(result.stdout)["error"]["message"]
        else:
            assert result.stdout == "", "nothing on stdout for an invalid file"


def test_inspect_missing_file(tmp_path: Path) -> None:
    result = invoke("inspect", tmp_path / "nothing_here.mcap")
    assert result.exit_code == 2, result.output
    assert "nothing_here.mcap" in flat(result.output)


# -- 9. --rate -------------------------------------------------------------------------------


@pytest.mark.parametrize("rate", ["0", "-5", "-0.001", "nan"])
def test_non_positive_rate_is_an_input_error(rate: str, tmp_path: Path) -> None:
    out = tmp_path / "x.mcap"
    result = invoke("compile", DATA / "crank_short.yaml", "-o", out, f"--rate={rate}")
    assert result.exit_code == 2, result.output
    assert "rate" in result.output
    assert os.listdir(tmp_path) == []


def test_infinite_rate_is_an_input_error(tmp_path: Path) -> None:
    result = invoke("compile", DATA / "crank_short.yaml", "-o", tmp_path / "x.mcap",
                    "--rate", "inf")
    assert result.exit_code == 2, result.output
    assert "rate" in result.output
