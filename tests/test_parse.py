"""Task file -> typed Task: the documented example, defaults, and every input error."""

from __future__ import annotations

import json
import re
from pathlib import Path

import jsonschema
import pytest

from hybridtask import taskfile
from hybridtask.errors import ExpressionError, TaskFileError, UnknownNameError
from hybridtask.taskfile import load_document, load_task
from hybridtask.taskfile.schema import load_schema
from hybridtask.taskfile.spec import Expr

DATA = Path(__file__).parent / "data"
ROOT = Path(__file__).parents[1]
EXAMPLE = DATA / "crank_full.yaml"

BASE = """\
hybridtask: 1
name: t
parameters: {r: 0.1, g: 9.81}
robot:
  urdf: robots/arm.urdf
  frame: tool0
environment:
  kinematic:
    s_K: {initial: 0}
  dynamic:
    s_D: {initial: 0.0}
  pose:
    position: ["0", "r*cos(s_D)", "r*sin(s_D)"]
    rotation: [{x: s_K}]
  lagrangian:
    kinetic: "0.5*s_D_dot^2"
task:
  motion:
    s_D: {waypoints: [0, 1]}
"""


def write(tmp_path: Path, text: str, name: str = "task.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def fail(tmp_path: Path, text: str, error: type[TaskFileError] = TaskFileError) -> TaskFileError:
    """Load ``text``, expect ``error``, check the message has file:line:column and a path."""
    path = write(tmp_path, text)
    with pytest.raises(error) as info:
        load_task(path)
    raised = info.value
    assert raised.location is not None
    assert re.match(rf"^{re.escape(raised.location.file)}:\d+:\d+: ", str(raised)), str(raised)
    if raised.location.path:
        assert f" {raised.location.path}: " in str(raised)
    return raised


def line_of(text: str, needle: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), 1) if needle in line)


# -- the documented example ------------------------------------------------------------------


def test_documented_example() -> None:
    task = load_task(EXAMPLE)
    assert task.source == EXAMPLE.read_text(encoding="utf-8")
    assert task.path == EXAMPLE
    assert task.name == "crank-free-knob"
    assert task.description.startswith("Robot turning a crank")
    assert task.parameters["r"] == 0.12 and task.parameters["g"] == 9.81
    assert task.parameter_locations["g"].line == 7
    robot = task.robot
    assert robot.urdf == (DATA / "robots" / "dummy.urdf").resolve() and robot.urdf.is_file()
    assert robot.frame == "tool0"
    assert robot.tool.xyz == (0.0, 0.0, 0.05) and robot.base.rpy == (0.0, 0.0, 0.0)
    assert robot.seed == (0.0, -1.2, 1.6, -0.4, 1.57, 0.0)
    assert robot.damping == (0.1,) * 6
    assert robot.effort_limit == (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)
    assert robot.velocity_limit == (3.1,) * 6
    assert robot.position_lower is None and robot.position_upper is None
    assert robot.field_locations["seed"].path == "robot.seed"
    assert robot.field_locations["effort_limit"].path == "robot.limits.effort"

    env = task.environment
    assert [c.name for c in env.kinematic] == ["s_K"]
    assert [c.name for c in env.dynamic] == ["s_D"]
    assert env.kinematic[0].initial.text == "0.0"
    assert env.kinematic[0].velocity.text == "0"
    assert env.dynamic[0].velocity.text == "0.0"
    position = env.pose.position
    assert [e.text for e in position] == ["0", "y_A + r*cos(s_D)", "z_A + r*sin(s_D)"]
    assert (position[1].location.line, position[1].location.column) == (31, 22)
    assert position[1].location.path == "environment.pose.position[1]"
    assert [(r.axis, r.angle.text) for r in env.pose.rotation] == [("x", "s_K")]
    lag = env.lagrangian
    assert lag is not None
    assert lag.kinetic.text == "0.5*I_c*s_D_dot^2"
    assert lag.potential.text == "g*l_c*m_c*sin(s_D)"
    assert lag.dissipation.text == "0.5*D_c*s_D_dot^2"
    assert {k: v.text for k, v in lag.force.items()} == {"s_D": "0"}
    assert env.weight_linear == Expr("1", env.weight_linear.location)  # type: ignore[union-attr]
    assert env.weight_angular is not None and env.weight_angular.text == "alpha^2"
    assert env.reaction is not None and list(env.reaction) == ["f_b", "f_c", "m_y0", "m_z0"]
    assert [e.text for e in env.reaction["f_c"]] == ["0", "cos(s_D)", "sin(s_D)", "0", "0", "0"]
    assert env.active is not None and list(env.active) == ["f_t"]

    section = task.task
    assert section.rate == 1000.0 and section.duration == 4.0
    assert section.kp == 400.0 and section.kd == 40.0
    motion = section.motion["s_D"]
    assert [w.text for w in motion.waypoints or ()] == ["0.0", "6.2832"]
    assert (motion.max_velocity, motion.max_acceleration, motion.max_jerk) == (3.0, 6.0, 60.0)
    assert motion.times is None and motion.samples is None
    assert section.force["f_b"].samples == ((0.0, 0.0), (1.0, 2.0), (2.0, 0.0))
    csv = section.force["f_c"]
    assert csv.csv == (DATA / "lambda.csv").resolve()
    assert csv.samples == ((0.0, 0.0), (0.5, 1.5), (1.0, 0.0))
    assert csv.field_locations["samples[1]"].file.endswith("lambda.csv")
    assert csv.field_locations["samples[1]"].line == 3
    red = section.redundancy
    assert red.objective == "min_torque" and red.posture == (0.0, -1.2, 1.6, -0.4, 1.57, 0.0)
    assert (red.posture_kp, red.posture_kd) == (50.0, 10.0)

    checks = task.checks
    assert checks.torque_limits is True
    assert checks.tolerances == {"coupling_residual": 1e-9}
    assert [(c.name, c.expression.text) for c in checks.constraints] == [
        ("pushing", "f_t >= 0"),
        ("inside_disk", "sqrt(m_y0^2 + m_z0^2) <= r*f_c"),
    ]


def test_defaults(tmp_path: Path) -> None:
    text = (
        BASE.replace('  lagrangian:\n    kinetic: "0.5*s_D_dot^2"\n', "")
        .replace("s_D)", "s_K)")
        .replace("  dynamic:\n    s_D: {initial: 0.0}\n", "")
        .replace("task:\n  motion:\n    s_D: {waypoints: [0, 1]}\n", "")
    )
    task = load_task(write(tmp_path, text))
    env = task.environment
    assert env.dynamic == () and env.lagrangian is None
    assert env.reaction is None and env.active is None
    assert env.weight_linear is None and env.weight_angular is None
    assert task.task.rate == 1000.0 and task.task.duration is None
    assert task.task.motion == {} and task.task.force == {}
    assert task.task.redundancy.objective == "min_torque"
    assert task.checks.torque_limits is True and task.checks.constraints == ()
    assert task.description == ""
    assert task.robot.urdf == (tmp_path / "robots" / "arm.urdf").resolve()


def test_default_force_names_and_damping_scalar(tmp_path: Path) -> None:
    text = BASE.replace("  frame: tool0\n", "  frame: tool0\n  damping: 0.5\n") + (
        "  force:\n    lambda_s_D: {samples: [[0, 1], [1, 1]]}\n    r4: {waypoints: [0, 2], "
        'times: [1.5]}\nchecks:\n  constraints:\n    - {name: c, expr: "r1 + lambda_s_D '
        '+ s_K_dot >= g"}\n'
    )
    task = load_task(write(tmp_path, text))
    assert task.robot.damping == (0.5,)
    assert set(task.task.force) == {"lambda_s_D", "r4"}
    assert task.task.force["r4"].times == (1.5,)


# -- errors ----------------------------------------------------------------------------------

# fmt: off
SUB = [  # (old, new, error class, words in the reason, field path, line needle)
    ("  frame: tool0\n", "  frame: tool0\n  masss: 1\n", TaskFileError,
     "unknown field 'masss'", "robot.masss", "masss"),
    ("  urdf: robots/arm.urdf\n", "", TaskFileError,
     "missing required field 'urdf'", "robot", "robot:"),
    ('"0", "r*cos', '"r*cos', TaskFileError,
     "expected 3 items, got 2", "environment.pose.position", "position"),
    ("{r: 0.1,", "{r: abc,", TaskFileError,
     "expected a number or a constant expression, got 'abc': unknown name 'abc'",
     "parameters.r", "parameters"),
    ("hybridtask: 1", "hybridtask: 2", TaskFileError,
     "expected 1", "hybridtask", "hybridtask"),
    ("{r: 0.1,", "{sin: 0.1,", TaskFileError,
     "reserved", "parameters.sin", "parameters"),
    ("{r: 0.1,", "{pi: 0.1, r: 0.1,", TaskFileError,
     "reserved", "parameters.pi", "parameters"),
    ("{r: 0.1,", "{lambda: 0.1, r: 0.1,", TaskFileError,
     "not a valid identifier", "parameters.lambda", "parameters"),
    ("    s_D: {initial: 0.0}", "    s_K: {initial: 0.0}", TaskFileError,
     "already used by the coordinate 's_K'", "environment.dynamic.s_K", "s_K: {initial: 0.0}"),
    ("    s_K: {initial: 0}", "    s_dot: {initial: 0}", TaskFileError,
     "must not end in '_dot'", "environment.kinematic.s_dot", "s_dot"),
    ("    s_K: {initial: 0}", "    g: {initial: 0}", TaskFileError,
     "already used by the parameter 'g'", "environment.kinematic.g", "g: {initial"),
    ("    s_K: {initial: 0}", "    {" + ", ".join(f"a{i}: {{initial: 0}}" for i in range(6)) + "}",
     TaskFileError, "e = k + d = 6 + 1 = 7, at most 6", "environment.dynamic", "s_D: {initial"),
    ('  lagrangian:\n    kinetic: "0.5*s_D_dot^2"\n', "", TaskFileError,
     "missing required field 'lagrangian'", "environment", "environment:"),
    ("  dynamic:\n    s_D: {initial: 0.0}\n", "", TaskFileError,
     "no dynamic coordinates", "environment.lagrangian", "lagrangian:"),
    ("  lagrangian:",
     "  active: {a1: [0, 0, 1, 0, 0, 0], a2: [0, 0, 1, 0, 0, 0]}\n  lagrangian:", TaskFileError,
     "expected 1 active column (one active column per dynamic", "environment.active", "active:"),
    ("  lagrangian:", "  reaction: {f1: [1, 0, 0, 0, 0, 0]}\n  lagrangian:", TaskFileError,
     "expected 4 reaction columns (6 - e reaction columns), got 1", "environment.reaction",
     "reaction:"),
    ("  lagrangian:", "  active: {a1: [0, 0, 1, 0, 0]}\n  lagrangian:", TaskFileError,
     "expected 6 items, got 5", "environment.active.a1", "active:"),
    ("    s_D: {waypoints", "    s_X: {waypoints", UnknownNameError,
     "unknown coordinate 's_X'. Available coordinates: s_D, s_K", "task.motion.s_X", "s_X"),
    ("task:\n", "task:\n  force:\n    f_n: {samples: [[0, 1], [1, 1]]}\n", UnknownNameError,
     "unknown force component 'f_n'. Available force components: lambda_s_D, r1, r2, r3, r4",
     "task.force.f_n", "f_n"),
    ('    kinetic: "0.5*s_D_dot^2"\n', '    kinetic: "0.5*s_D_dot^2"\n    force: {s_K: 0}\n',
     UnknownNameError, "unknown dynamic coordinate 's_K'", "environment.lagrangian.force.s_K",
     "force: {s_K"),
    ("[0, 1]}", "[0, 1, 2], times: [1]}", TaskFileError,
     "expected 2 times (one per waypoint after the first), got 1", "task.motion.s_D.times",
     "times"),
    ("[0, 1]}", "[0, 1, 2], times: [1, 1]}", TaskFileError,
     "strictly increasing", "task.motion.s_D.times[1]", "times"),
    ("[0, 1]}", "[0, 1], times: [0]}", TaskFileError,
     "strictly increasing", "task.motion.s_D.times[0]", "times"),
    ("{waypoints: [0, 1]}", "{samples: [[0.5, 0], [1, 1]]}", TaskFileError,
     "at t = 0", "task.motion.s_D.samples[0]", "samples"),
    ("{waypoints: [0, 1]}", "{samples: [[0, 0]]}", TaskFileError,
     "expected at least 2 items, got 1", "task.motion.s_D.samples", "samples"),
    ("{waypoints: [0, 1]}", "{samples: [[0, 0], [1, 1], [1, 2]]}", TaskFileError,
     "strictly increasing", "task.motion.s_D.samples[2]", "samples"),
    ("{waypoints: [0, 1]}", "{waypoints: [0, 1], samples: [[0, 1], [1, 1]]}", TaskFileError,
     "exactly one of the fields 'waypoints', 'samples', 'csv'", "task.motion.s_D", "samples"),
    ("{waypoints: [0, 1]}", "{csv: missing.csv}", TaskFileError,
     "CSV file not found", "task.motion.s_D.csv", "csv"),
    ("task:\n", "task:\n  rate: 0\n", TaskFileError,
     "expected a number > 0, got 0", "task.rate", "rate"),
    ("task:\n", "task:\n  redundancy: {objective: fast}\n", TaskFileError,
     "expected one of min_torque, min_acceleration, posture", "task.redundancy.objective",
     "objective"),
    ('"r*cos(s_D)"', '"q*cos(s_D)"', UnknownNameError,
     "unknown name 'q'", "environment.pose.position[1]", "position"),
    ('"0.5*s_D_dot^2"', '"0.5*s_K_dot^2"', ExpressionError,
     "'s_K_dot' is the rate of a kinematic coordinate and cannot be used in the kinetic energy",
     "environment.lagrangian.kinetic", "kinetic"),
    ("{initial: 0.0}", "{initial: s_K}", ExpressionError,
     "cannot be used in an initial value", "environment.dynamic.s_D.initial", "s_D: {initial"),
    ("[{x: s_K}]", "[{x: s_K, y: 1}]", TaskFileError,
     "exactly one of the fields x, y, z", "environment.pose.rotation[0]", "rotation"),
    ("[{x: s_K}]", "[{w: s_K}]", TaskFileError,
     "unknown field 'w'. Allowed fields: x, y, z", "environment.pose.rotation[0].w", "rotation"),
    ("{r: 0.1,", "{r1: 1, r: 0.1,", TaskFileError,
     "default reaction force name 'r1' is already used by the parameter 'r1'", "environment",
     "environment:"),
]
# fmt: on


@pytest.mark.parametrize(("old", "new", "kind", "words", "path", "needle"), SUB)
def test_input_errors(
    tmp_path: Path,
    old: str,
    new: str,
    kind: type[TaskFileError],
    words: str,
    path: str,
    needle: str,
) -> None:
    assert old in BASE
    text = BASE.replace(old, new, 1)
    error = fail(tmp_path, text, kind)
    assert words in error.reason
    assert error.location is not None
    assert error.location.path == path
    assert error.location.line == line_of(text, needle)
    assert error.location.file == str(tmp_path / "task.yaml")


def test_constraint_errors(tmp_path: Path) -> None:
    base = BASE + "checks:\n  constraints:\n"
    text = base + '    - {name: a, expr: "r1 >= lambda_s_D ^ 2 +"}\n'
    error = fail(tmp_path, text, ExpressionError)
    assert error.location is not None
    assert (error.location.line, error.location.column) == (22, 46)  # the dangling '+'
    assert error.location.path == "checks.constraints[0].expr"
    text = base + '    - {name: a, expr: "r1 >= 0"}\n    - {name: a, expr: "r2 >= 0"}\n'
    assert "duplicate constraint name 'a'" in fail(tmp_path, text).reason


def test_csv_profiles(tmp_path: Path) -> None:
    text = BASE.replace("{waypoints: [0, 1]}", "{csv: tables/p.csv}")
    (tmp_path / "tables").mkdir()
    table = tmp_path / "tables" / "p.csv"
    table.write_text("t, s_D\n0, 0\n\n0.5, 1\n1.0, 2\n")
    profile = load_task(write(tmp_path, text)).task.motion["s_D"]
    assert profile.samples == ((0.0, 0.0), (0.5, 1.0), (1.0, 2.0))
    assert profile.csv == table.resolve()
    table.write_text("t,value\n0,0\n0.5, abc\n")
    error = fail(tmp_path, text)
    assert error.location is not None
    assert error.location.file == str(tmp_path / "tables" / "p.csv")
    assert (error.location.line, error.location.column) == (3, 6)
    assert "expected a finite number, got 'abc'" in error.reason
    table.write_text("0,0\n1,2,3\n")
    error = fail(tmp_path, text)
    assert error.location is not None and error.location.line == 2
    assert "two columns" in error.reason
    table.write_text("0,0\n2,1\n1,0\n")
    error = fail(tmp_path, text)
    assert error.location is not None and error.location.line == 3
    assert "strictly increasing" in error.reason
    table.write_text("t,value\n0,1\n")
    assert "at least 2 rows" in fail(tmp_path, text).reason


def test_yaml_errors_are_task_file_errors(tmp_path: Path) -> None:
    error = fail(tmp_path, BASE.replace("  frame: tool0\n", "  frame: tool0\n  frame: x\n"))
    assert "duplicate key 'frame'" in error.reason
    assert fail(tmp_path, BASE + "extra: !!python/object:os.system x\n").location is not None
    with pytest.raises(TaskFileError, match="task file not found"):
        load_task(tmp_path / "absent.yaml")


# -- the schema ------------------------------------------------------------------------------


def test_schema_copies_are_identical() -> None:
    shipped = ROOT / "hybridtask" / "data" / "task.schema.json"
    committed = ROOT / "schemas" / "task.schema.json"
    assert shipped.read_bytes() == committed.read_bytes()


def test_schema_is_valid_and_accepts_example() -> None:
    schema = load_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema == json.loads((ROOT / "schemas" / "task.schema.json").read_text("utf-8"))
    jsonschema.validate(load_document(EXAMPLE).data, schema)


def test_public_api() -> None:
    assert taskfile.__all__ == sorted(taskfile.__all__)
    assert set(taskfile.__all__) == {
        "evaluate_constant",
        "load_document",
        "load_task",
        "parse_expression",
        "validate_schema",
    }


def test_schema_messages(tmp_path: Path) -> None:
    error = fail(tmp_path, BASE.replace("task:\n", "task:\n  redundency: {}\n"))
    assert "unknown field 'redundency'. Did you mean 'redundancy'?" in error.reason
    assert error.location is not None and error.location.path == "task.redundency"
    error = fail(tmp_path, "# empty\n")
    assert "expected a mapping of task fields" in error.reason
    error = fail(tmp_path, BASE.replace("  frame: tool0\n", "  frame: tool0\n  damping: [-1]\n"))
    assert error.location is not None and error.location.path == "robot.damping[0]"
    assert "expected a number >= 0, got -1" in error.reason


def test_every_check_is_documented() -> None:
    """docs/task-format.md lists every check of the catalogue (names users put in tolerances)."""
    from hybridtask.run.checks import CATALOGUE

    text = (Path(__file__).resolve().parents[1] / "docs" / "task-format.md").read_text()
    missing = [n for n in CATALOGUE if n != "constraint" and f"`{n}`" not in text]
    assert not missing, missing


def test_checks_table_is_the_catalogue() -> None:
    """docs/task-format.md#checks is the catalogue's own table (``checks_table``): adding or
    changing a check without regenerating the document fails here."""
    from hybridtask.run.checks import checks_table

    text = (Path(__file__).resolve().parents[1] / "docs" / "task-format.md").read_text()
    assert checks_table() in text
