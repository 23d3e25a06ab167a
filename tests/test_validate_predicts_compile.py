"""Validate predicts compile: its robot path check is compile's own loop, so a task that
validates does not fail compile on a limit (issue 9's door with a 7-R arm; random crank
placements)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from conftest import load_builtin
from helpers import cli_invoke, with_parameters
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hybridtask.commands.compile import compile_task
from hybridtask.commands.validate import PATH_SAMPLES, default_path_rate, validate_task
from hybridtask.model.system import build_system
from hybridtask.run.reference import retimed, task_profiles
from hybridtask.run.sample_checks import SAMPLE_CHECKS
from hybridtask.taskfile import load_task

DATA = Path(__file__).resolve().parent / "data"
#: the robot's limits and conditioning: what validate's path check reports
LIMITS = ("qp_solved", "torque_limit_ratio", "velocity_limit_ratio", "joint_limit_margin",
          "compile_completed")


def _checks(result) -> dict:
    return {c.name: c for c in result.checks}


def test_path_checks_are_registered_on_the_check_objects() -> None:
    path = {c.name for c in SAMPLE_CHECKS if c.path}
    assert path == {"qp_solved", "torque_limit_ratio", "velocity_limit_ratio",
                    "joint_limit_margin", "sigma_min_J"}


@pytest.fixture(scope="module")
def door_arm7():
    task = load_task(DATA / "door_closer_arm7.yaml")
    return task, validate_task(task), compile_task(task)


def test_door_with_a_7r_arm_fails_validate_where_compile_fails(door_arm7) -> None:
    """Clamped path IK used to pass this task (joint_limit_margin 0 … pass) while compile
    ran into joint1's limit at 10× its velocity limit."""
    _, report, result = door_arm7
    v, c = _checks(report), _checks(result)
    assert not report.passed and not result.passed
    for name in ("velocity_limit_ratio", "joint_limit_margin", "torque_limit_ratio"):
        assert not c[name].passed, c[name]
        assert not v[name].passed, v[name]
    assert v["velocity_limit_ratio"].value > 5 and v["joint_limit_margin"].value < -1


def test_at_the_task_rate_validate_reports_compile_s_values(door_arm7) -> None:
    """The same loop at the same rate: the worst values and their times are compile's."""
    task, report, result = door_arm7
    assert report.path_rate == result.rate == task.task.rate
    v, c = _checks(report), _checks(result)
    for name in ("qp_solved", "torque_limit_ratio", "velocity_limit_ratio", "sigma_min_J",
                 "cond_Q", "sigma_min_JtYR", "compile_completed"):
        assert v[name].value == c[name].value, name
        assert v[name].time == c[name].time, name
    # joint_limit_margin also holds q₀'s own margin at t = 0, which compile's loop includes
    assert v["joint_limit_margin"].value == c["joint_limit_margin"].value


def test_a_q0_clamped_at_a_limit_fails_the_joint_limit_check() -> None:
    """The IK clamps to the limits: q₀ on a limit is within no margin, and the margin's
    default tolerance is positive."""
    task = load_builtin("crank_free_knob_arm7")
    q0 = validate_task(task, path_rate=50).q0
    limits = build_system(task).robot
    upper = limits.upper.copy()
    upper[3] = q0[3] - 0.05  # joint4 must sit on its (new) upper limit
    robot = dataclasses.replace(task.robot, position_upper=tuple(upper),
                                position_lower=tuple(limits.lower),
                                seed=tuple(np.minimum(q0, upper)))
    report = validate_task(dataclasses.replace(task, robot=robot), path_rate=50)
    check = _checks(report)["joint_limit_margin"]
    assert check.tolerance > 0 and not check.passed, check
    assert check.value <= 1e-12 and "at q₀" in check.detail  # a joint sits on a limit


def test_long_tasks_are_checked_at_a_coarser_path_rate() -> None:
    task = load_builtin("crank_free_knob")
    profiles = task_profiles(task, build_system(task).environment)
    assert default_path_rate(profiles) == profiles.rate
    hour = retimed(profiles, duration=3600.0)
    assert default_path_rate(hour) * 3600.0 + 1 == pytest.approx(PATH_SAMPLES)


def test_path_rate_option_and_json() -> None:
    result = cli_invoke("validate", "--json", "--path-rate", "100",
                        str(DATA.parent.parent / "tasks" / "crank_free_knob.yaml"))
    assert result.exit_code == 0, result.output
    import json

    report = json.loads(result.stdout)
    assert report["path_rate"] == 100.0
    names = {c["name"] for c in report["checks"]}
    assert {"torque_limit_ratio", "velocity_limit_ratio", "compile_completed"} <= names
    bad = cli_invoke("validate", "--path-rate", "0",
                     str(DATA.parent.parent / "tasks" / "crank_free_knob.yaml"))
    assert bad.exit_code == 2 and "--path-rate" in bad.output


#: random crank placements: axis position [m] and web length [m] around the built-in task's
PLACEMENTS = st.tuples(st.floats(0.25, 0.75), st.floats(0.0, 0.7), st.floats(0.06, 0.3))
PLACEMENT_EXAMPLES = 12
RATE = 250.0  # [Hz] both commands, so that an example costs ~0.5 s
seen: list[tuple[bool, bool]] = []


@settings(max_examples=PLACEMENT_EXAMPLES, derandomize=True, deadline=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(PLACEMENTS)
def test_random_crank_placements_never_validate_and_then_fail_compile_on_a_limit(
        placement: tuple[float, float, float]) -> None:
    y_A, z_A, r = placement
    task = with_parameters(load_builtin("crank_free_knob"), y_A=y_A, z_A=z_A, r=r)
    report = validate_task(task, path_rate=RATE)
    if not report.passed:
        seen.append((False, False))
        return
    result = compile_task(task, rate=RATE)
    limits = {n: c for n, c in _checks(result).items() if n in LIMITS}
    seen.append((True, all(c.passed for c in limits.values())))
    assert all(c.passed for c in limits.values()), (placement, limits)
