"""The initial inverse kinematics (docs/model.md#initial-state): multi-start, wrapping, and
the report of an unreachable pose."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from helpers import cli_invoke, cli_output

from hybridtask.model.inverse_kinematics import (
    HALTON_STARTS,
    halton,
    revolute_joints,
    starts,
    wrap_revolute,
)
from hybridtask.model.system import ContactSystem, build_system
from hybridtask.taskfile import load_task

ROOT = Path(__file__).resolve().parent.parent
TASKS = sorted((ROOT / "tasks").glob("*.yaml"))
ARM7_TASK = ROOT / "tasks" / "crank_free_knob_arm7.yaml"
UNREACHABLE = ROOT / "tests" / "bad_tasks" / "infeasible_unreachable_pose.yaml"
BAD_SEED = [0.0, 0.0, 0.0, -1.5, 0.0, 1.8, 0.0]  # arm7: Levenberg–Marquardt stalls from here


def _system(path: Path) -> ContactSystem:
    return build_system(load_task(path))


def _with_seed(path: Path, seed: list[float], directory: Path) -> Path:
    """A copy of the task file ``path`` with robot.seed replaced (URDF path made absolute)."""
    lines = []
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.strip().startswith("seed:"):
            line = f"  seed: {seed}"
        elif line.strip().startswith("urdf:"):
            line = f"  urdf: {(path.parent / line.split(':', 1)[1].strip()).as_posix()}"
        lines.append(line)
    copy = directory / path.name
    copy.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return copy


def test_bad_seed_is_solved_from_another_start_and_reported() -> None:
    system = _system(ARM7_TASK)
    robot, target = system.robot, system.environment_pose(system.environment.s0)
    seed = np.array(BAD_SEED)
    assert not robot.inverse_kinematics(target, seed).converged  # the seed alone fails
    ik = robot.initial_configuration(target, seed)
    assert ik.converged and ik.start != "seed" and ik.attempts == HALTON_STARTS + 2
    assert robot.pose_residual(ik.q, target) <= 1e-12
    assert np.all(ik.q >= robot.lower) and np.all(ik.q <= robot.upper)
    assert dict(starts(robot.model))[ik.start].tolist() == ik.start_q.tolist()
    suggested = ik.suggested_seed
    assert suggested is not None and f"robot.seed: {suggested}" in ik.summary()
    assert str(BAD_SEED) in ik.summary()
    # the seed it suggests converges by itself, to (nearly) the same q₀
    again = robot.initial_configuration(target, np.array(suggested))
    assert again.converged and again.start == "seed" and again.suggested_seed is None
    np.testing.assert_allclose(again.q, ik.q, atol=1e-3)


def test_the_converged_solution_closest_to_the_seed_wins() -> None:
    system = _system(ARM7_TASK)
    robot, target = system.robot, system.environment_pose(system.environment.s0)
    seed = np.array(BAD_SEED)
    ik = robot.initial_configuration(target, seed)
    distance = float(np.linalg.norm(ik.q - seed))
    for name, q0 in starts(robot.model):
        other = robot.inverse_kinematics(target, q0, max_iter=60)
        if other.converged:
            q = wrap_revolute(other.q, robot.lower, robot.upper, revolute_joints(robot.model))
            assert distance <= float(np.linalg.norm(q - seed)) + 1e-9, name


def _toward(system: ContactSystem, distance: float) -> pin.SE3:
    """Γ(s₀) moved along the line from the shoulder (0, 0, 0.333) to it, ``distance`` from the
    shoulder [m]."""
    target = system.environment_pose(system.environment.s0)
    shoulder = np.array([0.0, 0.0, 0.333])
    u = (target.translation - shoulder) / np.linalg.norm(target.translation - shoulder)
    return pin.SE3(target.rotation, shoulder + distance * u)


def test_unreachable_pose_reports_the_distance_and_direction_back() -> None:
    system = _system(ARM7_TASK)
    robot = system.robot
    q = system.initial_state().q
    # the reach along the line, to 0.5 mm, by continuation from the task's q₀
    near, far = float(np.linalg.norm(system.environment_pose(system.environment.s0).translation
                                     - np.array([0.0, 0.0, 0.333]))), 2.0
    while far - near > 5e-4:
        middle = 0.5 * (near + far)
        ik = robot.inverse_kinematics(_toward(system, middle), q)
        if ik.converged:
            near, q = middle, ik.q
        else:
            far = middle
    target = _toward(system, near + 0.5)
    report = robot.initial_configuration(target, robot.seed)
    assert not report.converged and report.start == "closest"
    assert report.attempts == HALTON_STARTS + 2
    # at most 0.5 m (the point of the line within reach is 0.5 m away), a few mm less if a
    # point off the line is closer
    assert 0.49 <= report.position_error <= 0.5 + 1e-3
    assert report.orientation_error < 0.01
    back = -(target.translation - np.array([0.0, 0.0, 0.333]))
    back /= np.linalg.norm(back)
    assert float(report.error_direction @ back) > 0.95  # back toward the base
    pose = robot.contact_pose(report.q)
    assert pose.isApprox(report.pose, 1e-12)
    np.testing.assert_allclose(pose.translation - target.translation,
                               report.position_error * report.error_direction, atol=1e-12)
    assert report.residual == pytest.approx(robot.pose_residual(report.q, target), abs=1e-15)
    for joint in report.joints_at_limits:
        i = robot.joint_names.index(joint.name)
        bound = robot.lower[i] if joint.limit == "lower" else robot.upper[i]
        assert joint.value == report.q[i] and abs(joint.value - bound) <= 1e-9
    text = report.summary()
    assert f"move the environment about {report.position_error:.3g} m toward" in text
    assert "xyz" in text and "rpy" in text and "residual" in text
    # moving the environment as the hint says (and 2 mm more) makes the pose reachable
    moved = pin.SE3(target.rotation, target.translation
                    + (report.position_error + 2e-3) * report.error_direction)
    assert robot.initial_configuration(moved, robot.seed).converged


def test_revolute_angles_wrap_nearest_the_mid_range() -> None:
    lower = np.array([-2 * math.pi, -2 * math.pi, -4.0, -3.5, -1.0])
    upper = np.array([2 * math.pi, 2 * math.pi, 4.0, 3.0, 1.0])
    revolute = np.array([True, True, True, True, False])
    q = np.array([5.99, -4.71, -3.5, -3.3, -1.0])
    wrapped = wrap_revolute(q, lower, upper, revolute)
    np.testing.assert_allclose(wrapped, [5.99 - 2 * math.pi, -4.71 + 2 * math.pi,
                                         -3.5 + 2 * math.pi, -3.3, -1.0], atol=1e-15)
    # within ±π of the mid-range: untouched, bit for bit
    inside = np.array([3.1, -3.1, 0.0, -3.3 + 0.1, 0.5])
    assert wrap_revolute(inside, lower, upper, revolute).tolist() == inside.tolist()


def test_a_seed_a_turn_away_gives_the_wrapped_solution() -> None:
    system = _system(ROOT / "tasks" / "crank_free_knob.yaml")  # arm6: limits ±2π
    robot, target = system.robot, system.environment_pose(system.environment.s0)
    reference = system.initial_state().q
    turn = np.array([2 * math.pi, 0, 0, 0, 0, 2 * math.pi])  # 5.13 and 4.71 rad: within ±2π
    seed = np.asarray(system.task.robot.seed, dtype=float) + turn
    np.testing.assert_allclose(robot.inverse_kinematics(target, seed).q, reference + turn,
                               atol=1e-9)  # the seed's own solution is a turn away
    ik = robot.initial_configuration(target, seed)
    assert ik.converged and ik.start == "seed"
    np.testing.assert_allclose(ik.q, reference, atol=1e-9)


def test_same_input_same_q0() -> None:
    first = _system(ARM7_TASK)
    target = first.environment_pose(first.environment.s0)
    a = first.robot.initial_configuration(target, np.array(BAD_SEED))
    second = _system(ARM7_TASK)
    b = second.robot.initial_configuration(target, np.array(BAD_SEED))
    assert a.q.tolist() == b.q.tolist() and a.start == b.start
    assert a.iterations == b.iterations
    c = _system(UNREACHABLE).initial_state().ik
    d = _system(UNREACHABLE).initial_state().ik
    assert c.q.tolist() == d.q.tolist() and c.summary() == d.summary()


def test_halton_points() -> None:
    points = halton(4, 2)
    np.testing.assert_allclose(points, [[1 / 2, 1 / 3], [1 / 4, 2 / 3], [3 / 4, 1 / 9],
                                        [1 / 8, 4 / 9]], atol=1e-15)


@pytest.mark.parametrize("path", TASKS, ids=[p.stem for p in TASKS])
def test_built_in_tasks_keep_their_q0(path: Path) -> None:
    """q₀ = the seed's Levenberg–Marquardt solution polished by Gauss–Newton (the IK before
    multi-start), bit for bit; a revolute angle beyond ±π of its mid-range moved by 2π."""
    system = _system(path)
    robot, target = system.robot, system.environment_pose(system.environment.s0)
    ik = robot.inverse_kinematics(target, np.asarray(system.task.robot.seed, dtype=float))
    assert ik.converged
    q, residual = ik.q, ik.residual
    polished, polished_residual = robot.project_to_pose(q, target, tol=1e-15)
    if polished_residual < residual and np.all((polished >= robot.lower)
                                               & (polished <= robot.upper)):
        q = polished
    init = system.initial_state()
    assert init.converged and init.ik.start == "seed"
    mid = 0.5 * (robot.lower + robot.upper)
    turned = np.abs(q - mid) > math.pi
    assert init.q[~turned].tolist() == q[~turned].tolist()
    np.testing.assert_allclose(init.q[turned], q[turned] - 2 * math.pi * np.round(
        (q[turned] - mid[turned]) / (2 * math.pi)), atol=1e-15)
    assert np.all(np.abs(init.q - mid) <= math.pi)
    if path.stem == "mass_on_rail":  # the one built-in task whose q₀ turns: wrist_1
        assert [robot.joint_names[i] for i in np.flatnonzero(turned)] == ["wrist_1_joint"]
    else:
        assert not turned.any()


def test_validate_json_carries_the_ik_report() -> None:
    result = cli_invoke("validate", "--json", UNREACHABLE)
    assert result.exit_code == 1, cli_output(result)
    report = json.loads(result.stdout)
    ik = report["ik"]
    assert ik["converged"] is False and ik["start"] == "closest"
    assert ik["residual"] == report["ik_residual"] > 1.0
    assert 2.0 < ik["position_error_m"] < 3.0  # the crank axis is ~2.7 m beyond reach
    assert 0.0 <= ik["orientation_error_rad"] < 0.05
    assert len(ik["closest_pose"]["xyz"]) == 3 and len(ik["closest_pose"]["rpy"]) == 3
    assert ik["hint"].startswith("move the environment about")
    assert ik["seed"] == [-1.155, -2.148, -1.499, 0.506, 0.416, -1.571]
    assert len(ik["seed_used"]) == 6 and ik["suggested_seed"] is None
    assert isinstance(ik["joints_at_limits"], list)
    check = next(c for c in report["checks"] if c["name"] == "ik_residual")
    assert check["passed"] is False and ik["hint"] in check["detail"]


def test_validate_reports_the_seed_to_give(tmp_path: Path) -> None:
    path = _with_seed(ARM7_TASK, BAD_SEED, tmp_path)
    result = cli_invoke("validate", "--json", path)
    text = cli_output(result)
    assert result.exit_code in (0, 1), text
    ik = json.loads(result.stdout)["ik"]
    assert ik["converged"] is True and ik["start"].startswith("halton")
    assert ik["seed"] == BAD_SEED and ik["residual"] <= 1e-12
    assert ik["hint"] == f"give robot.seed: {ik['suggested_seed']}"
    human = cli_invoke("validate", path)
    assert "give robot.seed: [" in cli_output(human)


def test_compile_of_an_unreachable_pose_says_how_far(tmp_path: Path) -> None:
    result = cli_invoke("compile", UNREACHABLE, "-o", tmp_path / "out.mcap")
    text = " ".join(cli_output(result).split())
    assert result.exit_code == 2, text
    assert "move the environment about" in text and "closest reachable pose" in text
    assert not (tmp_path / "out.mcap").exists()
