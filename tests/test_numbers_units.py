"""Constant expressions in every numeric field (docs/task-format.md#numbers) and the tracking
checks split by unit (docs/task-format.md#units)."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from conftest import TASKS, load_builtin

from hybridtask.commands.simulate import SimulationOptions, simulate_task
from hybridtask.errors import ExpressionError, TaskFileError
from hybridtask.model.environment import EnvironmentModel
from hybridtask.model.system import build_system
from hybridtask.run.blocks import compile_blocks
from hybridtask.run.checks import CATALOGUE, SPLIT_BY_UNIT, check_tolerances
from hybridtask.run.reference import retimed, task_profiles
from hybridtask.run.sample_checks import Tracking, check_context
from hybridtask.taskfile.loader import load_text
from hybridtask.taskfile.parse import parse_document
from hybridtask.taskfile.schema import validate_schema
from hybridtask.taskfile.spec import Task
from hybridtask.taskfile.units import coordinate_units, force_units

URDF = (TASKS / "robots" / "arm6.urdf").as_posix()
BASE = f"""hybridtask: 1
name: numbers
parameters: {{r: 0.12, y_A: 0.45}}
robot:
  urdf: {URDF}
  frame: tool0
  tool: {{xyz: [0, 0, 0.05], rpy: [0, 0, 0]}}
  base: {{xyz: [0, 0, 0], rpy: [0, 0, 0]}}
  seed: [0, 0, 0, 0, 0, 0]
  damping: [0, 0, 0, 0, 0, 0]
  armature: 0.1
  limits: {{effort: [150, 150, 150, 28, 28, 28], velocity: [3, 3, 3, 3, 3, 3],
           lower: [-6, -6, -6, -6, -6, -6], upper: [6, 6, 6, 6, 6, 6]}}
environment:
  kinematic:
    s_K: {{initial: 0.0}}
  dynamic:
    s_D: {{initial: 0.0}}
  pose:
    position: ["0", "y_A + r*cos(s_D)", "r*sin(s_D)"]
    rotation: [{{x: "s_K"}}]
  lagrangian:
    kinetic: "0.5*s_D_dot^2"
task:
  rate: 1000
  duration: 2.0
  motion:
    s_D: {{waypoints: [0, 1, 2], times: [1.0, 2.0], max_velocity: 3, max_acceleration: 6,
          max_jerk: 60}}
  force:
    r1: {{samples: [[0, 0], [1, 2]]}}
  gains: {{kp: 2500, kd: 100}}
  feedback: {{kp: 400, kd: 40, kp_force: 0.5, ki_force: 50}}
  redundancy: {{objective: posture, posture: [0, 0, 0, 0, 0, 0], kp: 50, kd: 10}}
checks:
  tolerances: {{coupling_residual: 1e-9}}
"""


def parse(text: str, tmp_path: Path) -> Task:
    doc = load_text(text, tmp_path / "task.yaml")
    validate_schema(doc)
    return parse_document(doc)


def fail(text: str, tmp_path: Path) -> TaskFileError:
    with pytest.raises(TaskFileError) as info:
        parse(text, tmp_path)
    return info.value


# (what the base file says, what it says instead, the value read, what it must be now)
FIELDS: list[tuple[str, str, Callable[[Task], object], object]] = [
    ("{r: 0.12,", '{r: "0.5/2",', lambda t: t.parameters["r"], 0.25),
    ("0.05], rpy: [0, 0, 0]}", '0.05], rpy: [0, "-pi/2", 0]}', lambda t: t.robot.tool.rpy[1],
     -math.pi / 2),
    ("xyz: [0, 0, 0.05]", 'xyz: [0, 0, "1/40"]', lambda t: t.robot.tool.xyz[2], 0.025),
    ("base: {xyz: [0, 0, 0]", 'base: {xyz: ["sqrt(2)", 0, 0]', lambda t: t.robot.base.xyz[0],
     math.sqrt(2)),
    ("rpy: [0, 0, 0]}\n  seed", 'rpy: [0, 0, "pi"]}\n  seed', lambda t: t.robot.base.rpy[2],
     math.pi),
    ("seed: [0,", 'seed: ["-pi/4",', lambda t: t.robot.seed[0], -math.pi / 4),  # type: ignore[index]
    ("damping: [0,", 'damping: ["0.1*3",', lambda t: t.robot.damping[0], 0.1 * 3),  # type: ignore[index]
    ("damping: [0, 0, 0, 0, 0, 0]", 'damping: "2^-3"', lambda t: t.robot.damping, (0.125,)),
    ("armature: 0.1", 'armature: "exp(0)/5"', lambda t: t.robot.armature, (0.2,)),
    ("effort: [150,", 'effort: ["100 + 100",', lambda t: t.robot.effort_limit[0], 200.0),  # type: ignore[index]
    ("velocity: [3,", 'velocity: ["pi",', lambda t: t.robot.velocity_limit[0], math.pi),  # type: ignore[index]
    ("lower: [-6,", 'lower: ["-2*pi",', lambda t: t.robot.position_lower[0], -2 * math.pi),  # type: ignore[index]
    ("upper: [6,", 'upper: ["2*pi",', lambda t: t.robot.position_upper[0], 2 * math.pi),  # type: ignore[index]
    ("rate: 1000", 'rate: "2*250"', lambda t: t.task.rate, 500.0),
    ("duration: 2.0", 'duration: "5/2"', lambda t: t.task.duration, 2.5),
    ("times: [1.0,", 'times: ["1/2",', lambda t: t.task.motion["s_D"].times[0], 0.5),  # type: ignore[index]
    ("max_velocity: 3,", 'max_velocity: "pi",', lambda t: t.task.motion["s_D"].max_velocity,
     math.pi),
    ("max_acceleration: 6,", 'max_acceleration: "2*pi",',
     lambda t: t.task.motion["s_D"].max_acceleration, 2 * math.pi),
    ("max_jerk: 60}", 'max_jerk: "60*pi"}', lambda t: t.task.motion["s_D"].max_jerk,
     60 * math.pi),
    ("[1, 2]]", '["1/2", 2]]', lambda t: t.task.force["r1"].samples[1][0], 0.5),  # type: ignore[index]
    ("[1, 2]]", '[1, "sqrt(2)"]]', lambda t: t.task.force["r1"].samples[1][1], math.sqrt(2)),  # type: ignore[index]
    ("kp: 2500,", 'kp: "40^2",', lambda t: t.task.kp, 1600.0),
    ("kd: 100}", 'kd: "2*40"}', lambda t: t.task.kd, 80.0),
    ("feedback: {kp: 400,", 'feedback: {kp: "30^2",', lambda t: t.task.feedback.kp, 900.0),
    ("kd: 40,", 'kd: "5*10",', lambda t: t.task.feedback.kd, 50.0),
    ("kp_force: 0.5,", 'kp_force: "1/4",', lambda t: t.task.feedback.kp_force, 0.25),
    ("ki_force: 50}", 'ki_force: "100/4"}', lambda t: t.task.feedback.ki_force, 25.0),
    ("posture: [0,", 'posture: ["pi/2",', lambda t: t.task.redundancy.posture[0], math.pi / 2),  # type: ignore[index]
    ("kp: 50,", 'kp: "6*10",', lambda t: t.task.redundancy.posture_kp, 60.0),
    ("kd: 10}", 'kd: "abs(-20)"}', lambda t: t.task.redundancy.posture_kd, 20.0),
    ("coupling_residual: 1e-9}", 'coupling_residual: "3e-9/2"}',
     lambda t: t.checks.tolerances["coupling_residual"], 1.5e-9),
]


@pytest.mark.parametrize(("old", "new", "value", "expected"), FIELDS,
                         ids=[new for _, new, _, _ in FIELDS])
def test_a_constant_expression_in_every_numeric_field(
        tmp_path: Path, old: str, new: str, value: Callable[[Task], object],
        expected: object) -> None:
    assert BASE.count(old) == 1, old
    assert value(parse(BASE, tmp_path)) != pytest.approx(expected)
    assert value(parse(BASE.replace(old, new), tmp_path)) == pytest.approx(expected, rel=1e-15)


def test_the_base_file_is_valid(tmp_path: Path) -> None:
    task = parse(BASE, tmp_path)
    assert task.robot.tool.rpy == (0.0, 0.0, 0.0)


# (replacement, the field named, words of the message, the text at the reported column)
ERRORS = [
    ('rpy: [0, "-pi/2 +", 0]}', "robot.tool.rpy[1]", "unexpected end of expression", '"'),
    ('max_velocity: "-2*pi",', "task.motion.s_D.max_velocity",
     "expected a number > 0, got '-2*pi' = -6.28319", "-2*pi"),
    ('damping: "-1/10"', "robot.damping", "expected a number >= 0, got '-1/10' = -0.1", "-1/10"),
    ('rate: "1e308*10"', "task.rate", "evaluates to inf", "1e308*10"),
    ('rate: "sqrt(-1)"', "task.rate", "evaluates to nan", "sqrt(-1)"),
    ('kp: "50^2 + s_D",', "task.gains.kp", "cannot use the coordinate 's_D'", "s_D"),
    ('seed: ["y_A",', "robot.seed[0]", "cannot use the parameter 'y_A'", "y_A"),
    ('{r: "y_A",', "parameters.r", "cannot use the parameter 'y_A'", "y_A"),
    ('{r: "q",', "parameters.r", "unknown name 'q'", "q"),
    ("seed: [true,", "robot.seed[0]", "expected a number or an expression (a string), got true",
     "true"),
    ("rate: null", "task.rate", "expected a number or an expression (a string), got nothing",
     "null"),
]
ERROR_OLD = {"rpy": "rpy: [0, 0, 0]}", "max_velocity": "max_velocity: 3,",
             "damping": "damping: [0, 0, 0, 0, 0, 0]", "rate": "rate: 1000",
             "kp: \"50": "kp: 2500,", "seed": "seed: [0,", "{r": "{r: 0.12,"}


@pytest.mark.parametrize(("new", "path", "words", "at"), ERRORS, ids=[e[0] for e in ERRORS])
def test_errors_point_into_the_expression(tmp_path: Path, new: str, path: str, words: str,
                                          at: str) -> None:
    old = next(v for k, v in ERROR_OLD.items() if new.startswith(k))
    text = BASE.replace(old, new, 1)
    error = fail(text, tmp_path)
    assert words in error.reason
    assert error.location is not None and error.location.path == path
    line = text.splitlines()[error.location.line - 1]
    assert line[error.location.column - 1:].startswith(at), (line, error.location)
    assert error.location.file == str(tmp_path / "task.yaml")


def test_parameters_stay_allowed_in_the_environment_and_the_waypoints(tmp_path: Path) -> None:
    text = BASE.replace("s_D: {initial: 0.0}", 's_D: {initial: "r - 0.12"}').replace(
        "waypoints: [0, 1, 2]", 'waypoints: ["r - 0.12", "r", 2]')
    task = parse(text, tmp_path)
    assert task.environment.dynamic[0].initial.text == "r - 0.12"
    error = fail(BASE.replace("times: [1.0,", 'times: ["r",'), tmp_path)
    assert isinstance(error, ExpressionError)
    assert "cannot use the parameter 'r'" in error.reason and "--set" in error.reason


# -- units ----------------------------------------------------------------------------------

BUILTIN_UNITS = {  # task: (units of s, units of λ = (λ_A, λ_R))
    "crank_free_knob": (("rad", "rad"), ("N", "N", "N", "Nm", "Nm")),
    "crank_fixed_knob": (("rad",), ("Nm", "N", "N", "N", "Nm", "Nm")),
    "door_closer": (("rad",), ("Nm", "N", "N", "N", "Nm", "Nm")),
    "drawer_friction": (("m",), ("N", "N", "N", "Nm", "Nm", "Nm")),
    "impedance_body": (("m", "m", "m", "rad", "rad", "rad"), ("N", "N", "N", "Nm", "Nm", "Nm")),
    "mass_on_rail": (("m", "m", "rad", "m"), ("N", "Nm", "Nm")),
    "table_slide": (("m", "m", "rad"), ("N", "Nm", "Nm")),
    "valve_torque": (("rad", "rad"), ("N", "N", "N", "Nm", "Nm")),
}


@pytest.mark.parametrize("name", sorted(BUILTIN_UNITS))
def test_units_of_the_builtin_tasks(name: str) -> None:
    task = load_builtin(name)
    env = EnvironmentModel(task.environment, task.parameters)
    s_units, lambda_units = BUILTIN_UNITS[name]
    assert coordinate_units(task.environment) == s_units
    assert force_units(task.environment, env.reaction_selection) == lambda_units
    assert len(lambda_units) == len(env.force_names)


def test_computed_reaction_columns_take_the_unit_of_their_wrench_axis() -> None:
    env = EnvironmentModel(load_builtin("door_closer").environment, {
        **load_builtin("door_closer").parameters})
    assert env.reaction_selection is not None
    assert force_units(env.spec, env.reaction_selection)[1:] == tuple(
        "N" if j < 3 else "Nm" for j in env.reaction_selection)


def test_given_units_override_the_inference(tmp_path: Path) -> None:
    text = BASE.replace("s_K: {initial: 0.0}", "s_K: {initial: 0.0, unit: m}").replace(
        "  lagrangian:", '  active:\n    f_t: {direction: [0, 1, 0, "r", 0, 0], unit: Nm}\n'
        "  lagrangian:")
    task = parse(text, tmp_path)
    assert coordinate_units(task.environment) == ("m", "rad")
    assert force_units(task.environment) == ("Nm",)
    assert task.environment.active is not None
    assert [x.text for x in task.environment.active["f_t"]] == ["0", "1", "0", "r", "0", "0"]
    line = text.splitlines().index('    f_t: {direction: [0, 1, 0, "r", 0, 0], unit: Nm}')
    assert task.environment.active["f_t"][3].location.line == line + 1


def test_a_mixed_column_needs_its_unit(tmp_path: Path) -> None:
    text = BASE.replace("  lagrangian:", '  active:\n    f_t: [0, 1, 0, "r", 0, 0]\n'
                        "  lagrangian:")
    error = fail(text, tmp_path)
    assert "force and moment entries" in error.reason and "unit: N" in error.reason
    assert error.location is not None and error.location.path == "environment.active.f_t"
    error = fail(BASE.replace("s_K: {initial: 0.0}", "s_K: {initial: 0.0, unit: deg}"),
                 tmp_path)
    assert "expected one of rad, m" in error.reason


@pytest.mark.parametrize("old", sorted(SPLIT_BY_UNIT))
def test_old_tracking_tolerances_are_refused(tmp_path: Path, old: str) -> None:
    task = parse(BASE.replace("coupling_residual: 1e-9", f"{old}: 1e-6"), tmp_path)
    with pytest.raises(TaskFileError) as info:
        check_tolerances(task.checks.tolerances, task.checks.tolerance_locations, [])
    assert f"'{old}' is split by unit" in info.value.reason
    for name in SPLIT_BY_UNIT[old]:
        assert name in info.value.reason and name in CATALOGUE
    assert info.value.location is not None and info.value.location.line == BASE.count(
        "\n", 0, BASE.index("coupling_residual")) + 1


def test_tracking_groups_columns_by_unit() -> None:
    tracking = Tracking(np.array([True, True, False, True]), ("m", "rad", "rad", "m"),
                        np.array([False, True, True]), ("N", "Nm", "N"))
    s_error = np.array([[1.0, -2.0, 50.0, -3.0], [0.5, 0.25, 50.0, 0.0]])
    lam_error = np.array([[9.0, 4.0, -5.0], [9.0, -1.0, 0.5]])
    assert tracking.names("sim_") == ("sim_s_tracking_rad", "sim_s_tracking_m",
                                      "sim_lambda_tracking_N", "sim_lambda_tracking_Nm")
    errors = tracking.errors(s_error, lam_error)
    np.testing.assert_array_equal(errors["s_tracking_rad"], [2.0, 0.25])  # s_2 untracked
    np.testing.assert_array_equal(errors["s_tracking_m"], [3.0, 0.5])
    np.testing.assert_array_equal(errors["lambda_tracking_N"], [5.0, 0.5])  # λ_1 not driven
    np.testing.assert_array_equal(errors["lambda_tracking_Nm"], [4.0, 1.0])
    none = Tracking(np.array([True]), ("m",), np.array([False]), ("N",))
    assert none.names() == ("s_tracking_m",)


def test_compile_checks_are_the_max_over_the_coordinates_of_each_unit() -> None:
    """table-slide tracks x, y [m] and θ [rad], and λ_R = (f_z [N], m_x, m_y [N·m])."""
    task = load_builtin("table_slide")
    system = build_system(task)
    profiles = retimed(task_profiles(task, system.environment), duration=0.3)
    block = next(iter(compile_blocks(system, profiles)))
    assert check_context(system, profiles).tracking.names() == (
        "s_tracking_rad", "s_tracking_m", "lambda_tracking_N", "lambda_tracking_Nm")
    s_error = np.abs(block.start["s"] - block.reference.s)
    lam_error = np.abs(block.step["lambda"] - block.reference.lambda_R)
    expected = {"s_tracking_m": s_error[:, :2].max(axis=1), "s_tracking_rad": s_error[:, 2],
                "lambda_tracking_N": lam_error[:, 0],
                "lambda_tracking_Nm": lam_error[:, 1:].max(axis=1)}
    for name, values in expected.items():
        np.testing.assert_array_equal(block.checks[name], values)
        assert np.any(values > 0), name
    assert not {"s_tracking", "lambda_tracking"} & set(block.checks)


def test_simulate_checks_are_the_max_over_the_components_of_each_unit() -> None:
    """crank-free-knob: s_K, s_D [rad]; λ_R = (f_b, f_c [N], m_y0, m_z0 [N·m])."""
    r = simulate_task(TASKS.parent / "tests" / "data" / "simulate" / "crank_free_short.yaml",
                      SimulationOptions(duration=0.05, scale={"I_c": 1.2}))
    by_name = {c.name: c for c in r.checks}
    assert {"sim_s_tracking_rad", "sim_lambda_tracking_N", "sim_lambda_tracking_Nm"} <= set(
        by_name)
    assert not {"sim_s_tracking_m", "sim_s_tracking", "sim_lambda_tracking"} & set(by_name)
    s_error = np.abs(r.s - r.s_des)[:, r.motion_driven]
    lam_error = np.abs(r.lam - np.nan_to_num(r.lam_des))
    assert r.force_names == ("f_t", "f_b", "f_c", "m_y0", "m_z0")
    assert list(r.force_driven) == [False, True, True, True, True]  # f_t: s_D is motion-driven
    assert by_name["sim_s_tracking_rad"].value == float(s_error.max())
    for name, columns in (("sim_lambda_tracking_N", [1, 2]), ("sim_lambda_tracking_Nm", [3, 4])):
        assert by_name[name].value == float(lam_error[:, columns].max())
        assert by_name[name].value > 0
