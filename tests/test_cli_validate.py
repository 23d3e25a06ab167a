"""``hybridtask validate`` through the CLI: the built-in tasks, --json, --version, jamming.

Runs typer's CliRunner on ``hybridtask.cli.app`` and compares what the CLI prints with the
:class:`~hybridtask.commands.validate.ValidationReport` of the library call it wraps.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from conftest import PATH_RATE
from helpers import cli_invoke as _invoke
from helpers import cli_output as _output
from typer.testing import Result

from hybridtask import __version__
from hybridtask.commands.validate import ValidationReport
from hybridtask.model.robot import RobotModel
from hybridtask.taskfile.spec import Transform

ROOT = Path(__file__).resolve().parents[1]
TASKS = sorted((ROOT / "tasks").glob("*.yaml"))
ARM6 = ROOT / "tasks" / "robots" / "arm6.urdf"




def _clean(result: Result) -> str:
    text = _output(result)
    assert result.exception is None or isinstance(result.exception, SystemExit), (
        f"exception escaped: {result.exception!r}\n{text}")
    assert "Traceback" not in text, text
    assert "internal error" not in text, text
    assert not re.search(r"\bnan\b", text, re.IGNORECASE), text
    return text


def _strict_json(text: str) -> dict:
    """json.loads that rejects NaN and Infinity (the CLI writes allow_nan=False)."""
    def reject(constant: str) -> None:
        raise AssertionError(f"non-finite number {constant} in --json output")
    data = json.loads(text, parse_constant=reject)
    assert isinstance(data, dict)
    return data


@pytest.fixture
def report_of(builtin_validation: Callable[[str], ValidationReport]
              ) -> Callable[[Path], ValidationReport]:
    """The library's report of a built-in task (shared by the session), its path checked at
    ``PATH_RATE``, as the CLI runs below are."""
    return lambda path: builtin_validation(path.stem)


def _approx(value: float) -> object:
    """The JSON form of ``value``: approximately, or its name if non-finite ("inf")."""
    return pytest.approx(value, rel=1e-9, abs=1e-12) if math.isfinite(value) else str(value)


@pytest.mark.parametrize("path", TASKS, ids=[p.stem for p in TASKS])
def test_builtin_task_validates(path: Path,
                                report_of: Callable[[Path], ValidationReport]) -> None:
    result = _invoke("validate", str(path), "--path-rate", PATH_RATE)
    text = _clean(result)
    assert result.exit_code == 0, text
    report = report_of(path)
    assert report.passed
    for symbol, value in (("n", report.n), ("k", report.k), ("d", report.d), ("e", report.e)):
        assert re.search(rf"\b{symbol} = {value}\b", text), f"{symbol} = {value} not shown"
    assert re.search(rf"\bh = (rank\[J T\] = )?{report.h}\b", text), f"h = {report.h} not shown"
    assert report.coordinates, "every built-in task has coordinates"
    for name in (*report.coordinates, *report.active, *report.reaction):
        assert re.search(rf"(?<![\w]){re.escape(name)}(?![\w])", text), f"{name} not shown"
    # the matrices are labelled by their columns
    assert re.search(r"T\(s0\)", text)
    if report.reaction:
        assert "Y_R" in text
    if report.active:
        assert "Y_A" in text
    assert re.search(r"\bvalid\b", text)


@pytest.mark.parametrize("path", TASKS, ids=[p.stem for p in TASKS])
def test_builtin_task_json_matches_library(path: Path,
                                          report_of: Callable[[Path], ValidationReport]) -> None:
    result = _invoke("validate", "--json", str(path), "--path-rate", PATH_RATE)
    _clean(result)
    assert result.exit_code == 0
    data = _strict_json(result.stdout)
    report = report_of(path)
    assert data["passed"] is True
    for key in ("task", "n", "k", "d", "e", "h", "independent_dof", "samples", "modes"):
        assert data[key] == getattr(report, key), key
    for key in ("coordinates", "active", "reaction"):
        assert data[key] == list(getattr(report, key)), key
    for key in ("duration", "rate", "sigma_min_JtYR", "cond_Q", "ik_residual"):
        assert data[key] == _approx(getattr(report, key)), key
    for key in ("q0", "s0", "T", "Y_R", "Y_A", "singular_values_J"):
        expected = np.asarray(getattr(report, key))
        got = np.asarray(data[key], dtype=float).reshape(expected.shape)
        np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-12, err_msg=key)
    assert data["independent_dof"] == data["n"] + data["e"] - data["h"]
    checks = data["checks"]
    assert checks, "no checks reported"
    assert [c["name"] for c in checks] == [c.name for c in report.checks]
    for got, want in zip(checks, report.checks, strict=True):
        assert {"name", "value", "tolerance", "passed"} <= got.keys()
        assert got["passed"] is True and want.passed
        assert isinstance(got["value"], int | float) and math.isfinite(got["value"])
        assert got["value"] == _approx(want.value), want.name
        assert got["tolerance"] == _approx(want.tolerance), want.name


def test_version() -> None:
    result = _invoke("--version")
    text = _clean(result)
    assert result.exit_code == 0
    assert __version__ in result.stdout
    assert text.strip() == f"hybridtask {__version__}"


def test_nonexistent_file(tmp_path: Path) -> None:
    missing = tmp_path / "no_such_task.yaml"
    result = _invoke("validate", str(missing))
    text = _clean(result)
    assert result.exit_code == 2, text
    assert "no_such_task.yaml" in text
    assert result.stdout == ""


def test_nonexistent_file_json(tmp_path: Path) -> None:
    result = _invoke("validate", "--json", str(tmp_path / "no_such_task.yaml"))
    _clean(result)
    assert result.exit_code == 2
    error = json.loads(result.stdout)["error"]  # one JSON object, even for an error
    assert "no_such_task.yaml" in error["message"] and error["kind"] == "invalid input"


# -- jamming ---------------------------------------------------------------------------------

Q_SING = [0.0, -1.0, 1.4, -0.4, 0.0, 0.3]  # q4 = -q2 - q3, q5 = 0: no joint axis along x
TOOL = Transform((0.0, 0.0, 0.05), (0.0, 0.0, 0.0))
M_X = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0])  # a moment about x, in W


def _jammed_task(tmp_path: Path) -> Path:
    """A kinematic contact (e = 5) whose only reaction is the moment about x, at q_sing.

    Γ(s) = (p0 + (x, y, z), Ry(a) Rz(b) R0): T's angular columns are e_y and e_z at s = 0, so
    Y_R is the moment about x, which no joint axis can exert at q_sing: Jᵀ Y_R = 0.
    """
    robot = RobotModel.from_urdf(ARM6, "tool0", tool=TOOL)
    q = np.array(Q_SING)
    torques = robot.jacobian(q).T @ M_X
    assert np.linalg.norm(torques) < 1e-12, f"Jᵀ m_x = {torques}: q_sing is not jammed"
    pose = robot.contact_pose(q)
    p0 = [float(v) for v in pose.translation]
    roll, pitch, yaw = (float(v) for v in pin.rpy.matrixToRpy(pose.rotation))
    R0 = pin.rpy.rpyToMatrix(roll, pitch, yaw)
    np.testing.assert_allclose(R0, pose.rotation, atol=1e-12)
    text = f"""\
hybridtask: 1
name: jammed-wrist
description: kinematic contact at a wrist singularity; the reaction moment about x jams
robot:
  urdf: {ARM6}
  frame: tool0
  tool: {{xyz: {list(TOOL.xyz)}, rpy: {list(TOOL.rpy)}}}
  seed: {Q_SING}
environment:
  kinematic:
    x: {{initial: 0}}
    y: {{initial: 0}}
    z: {{initial: 0}}
    a: {{initial: 0}}
    b: {{initial: 0}}
  dynamic: {{}}
  pose:
    position: ["{p0[0]!r} + x", "{p0[1]!r} + y", "{p0[2]!r} + z"]
    rotation: [{{y: a}}, {{z: b}}, {{z: "{yaw!r}"}}, {{y: "{pitch!r}"}}, {{x: "{roll!r}"}}]
task:
  duration: 0.5
"""
    path = tmp_path / "jammed.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def test_jamming_fails_sigma_min_JtYR(tmp_path: Path) -> None:
    path = _jammed_task(tmp_path)
    result = _invoke("validate", str(path))
    text = _clean(result)
    assert result.exit_code == 1, text
    row = re.search(r"│ sigma_min_JtYR\s+│\s*(\S+)\s*│[^\n]*\bFAIL\b", text)
    assert row, f"no failing sigma_min_JtYR row:\n{text}"
    value = float(row[1])
    assert math.isfinite(value) and 0.0 <= value <= 1e-6

    result = _invoke("validate", "--json", str(path))
    _clean(result)
    assert result.exit_code == 1
    data = _strict_json(result.stdout)
    assert data["passed"] is False
    assert (data["n"], data["k"], data["d"], data["e"]) == (6, 5, 0, 5)
    check = next(c for c in data["checks"] if c["name"] == "sigma_min_JtYR")
    assert check["passed"] is False
    assert isinstance(check["value"], float) and 0.0 <= check["value"] <= 1e-6
    assert check["tolerance"] == pytest.approx(1e-6)
    assert isinstance(data["sigma_min_JtYR"], float) and 0.0 <= data["sigma_min_JtYR"] <= 1e-6
    # the one reaction column is the moment about x
    Y_R = np.asarray(data["Y_R"], dtype=float)
    assert Y_R.shape == (6, 1)
    np.testing.assert_allclose(np.abs(Y_R[:, 0]) / np.linalg.norm(Y_R), M_X, atol=1e-9)
