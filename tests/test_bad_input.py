"""Bad input end to end: every file in ``tests/bad_tasks/`` through ``hybridtask validate``.

Each file breaks one thing of a valid task (its first line says what and what must be
reported). Through the CLI (typer's CliRunner on ``hybridtask.cli.app``) each must give the
expected exit code (2 invalid input, 1 well-formed but a check fails), never a traceback or an
internal error, and for exit 2 a message pointing into the file (``name:line:column``, the
field path, the reason); for exit 1 the failing checks are read from ``--json``.

Expectations live in :data:`EXPECT`, keyed by file name; a file without one fails
:func:`test_every_file_has_an_expectation`. Inputs that expose a bug of hybridtask are
``xfail(strict=True)`` with the bug in the reason, so the suite stays green and a fix shows
up as an XPASS to be turned into a plain expectation.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
from helpers import cli_invoke as _invoke
from helpers import cli_output as _output
from typer.testing import Result

ROOT = Path(__file__).resolve().parents[1]
BAD = Path(__file__).resolve().parent / "bad_tasks"
FILES = sorted(BAD.glob("*.yaml"))
MIN_FILES = 35

AnyOf = tuple[str, ...]


@dataclass(frozen=True)
class Expect:
    """What ``hybridtask validate FILE`` must do.

    code: the exit code (or the acceptable ones).
    contains: substrings that must all appear in the output; a tuple means any one of them.
    line: (exit 2) the output must contain ``<file name>:<line>:``.
    at: (exit 2) the file's text at the reported line:column starts with this.
    failed: (exit 1) checks that must fail in ``--json`` and show FAIL in the table.
    absent: substrings that must not appear.
    bug: a known bug of hybridtask: the test is xfail(strict=True) with this reason.
    nan_ok: the output may contain "nan" (otherwise no NaN may be printed).
    """

    code: int | tuple[int, ...]
    contains: tuple[str | AnyOf, ...] = ()
    line: int | None = None
    at: str | None = None
    failed: tuple[str, ...] = ()
    absent: tuple[str, ...] = ()
    bug: str | None = None
    nan_ok: bool = False  # the message may say NaN (the input itself is NaN somewhere)


def E2(line: int, *contains: str | AnyOf, at: str | None = None, bug: str | None = None,
       absent: tuple[str, ...] = ()) -> Expect:
    """Invalid input: exit 2 at ``line``."""
    return Expect(2, contains, line, at, (), absent, bug)


def E1(*failed: str, contains: tuple[str | AnyOf, ...] = (), bug: str | None = None) -> Expect:
    """Well-formed but infeasible: exit 1 with ``failed`` checks failing."""
    return Expect(1, contains, failed=failed, bug=bug)


EXPECT: dict[str, Expect] = {
    # -- YAML ------------------------------------------------------------------------------
    "yaml_unclosed_bracket.yaml": E2(17, "invalid YAML", "expected ',' or ']'",
                                     "started on line 16"),
    "yaml_bad_indentation.yaml": E2(7, "invalid YAML", "mapping values are not allowed"),
    "yaml_tab_indentation.yaml": E2(7, "invalid YAML", "'\\t'", at="\tframe"),
    "yaml_duplicate_key.yaml": E2(8, "robot.frame", "duplicate key 'frame'",
                                  "first on line 7, again on line 8", at="frame: link6"),
    "yaml_python_tag.yaml": E2(3, "YAML tags are not allowed",
                               "!!python/object/apply:os.system", at="!!python"),
    "yaml_alias_bomb.yaml": E2(2, "more than 100000 nodes", at='"lol", "lol"'),
    "yaml_empty_file.yaml": E2(1, "expected a mapping of task fields", "nothing (null)"),
    "yaml_top_level_list.yaml": E2(2, "expected a mapping of task fields", "a list of 2 items",
                                   at="- hybridtask"),
    "yaml_number_out_of_range.yaml": E2(4, "parameters.r", "1e999 is out of range", at="1e999"),
    # -- schema ------------------------------------------------------------------------------
    "schema_version_2.yaml": E2(2, "hybridtask:", "expected 1, got 2", at="2"),
    "schema_rate_string.yaml": E2(30, "task.rate",
                                  "expected a number or a constant expression, got 'fast'",
                                  "unknown name 'fast'", at="fast"),
    "schema_name_list.yaml": E2(3, "name:", "expected a string, got a list of 3 items",
                                at="[crank"),
    "schema_boolean_yes.yaml": E2(36, "checks.torque_limits", "expected true or false",
                                  "'yes'", at="yes"),
    "schema_missing_urdf.yaml": E2(5, "robot:", "missing required field 'urdf'", at="robot"),
    "schema_missing_pose.yaml": E2(10, "environment:", "missing required field 'pose'",
                                   at="environment"),
    "schema_unknown_field_masss.yaml": E2(14, "environment.dynamic.s_D.masss",
                                          "unknown field 'masss'",
                                          "Allowed fields: initial, velocity, unit",
                                          at="masss"),
    "schema_position_two_items.yaml": E2(16, "environment.pose.position", "expected 3 items",
                                         "got 2", at='["0"'),
    "schema_reaction_five_entries.yaml": E2(23, "environment.reaction.f_b", "expected 6 items",
                                            "got 5", at="[1, 0, 0, 0, 0]"),
    "schema_tool_xyz_two.yaml": E2(8, "robot.tool.xyz", "expected 3 items, got 2",
                                   at="[0, 0.05]"),
    "schema_rotation_two_axes.yaml": E2(17, "environment.pose.rotation[0]",
                                        "exactly one of the fields x, y, z", at="{x"),
    "schema_negative_max_velocity.yaml": E2(33, "task.motion.s_D.max_velocity",
                                            "expected a number > 0, got -3.0", at="-3.0"),
    "schema_name_with_space.yaml": E2(3, "name:", "expected text matching",
                                      "'crank free knob'", at="crank free knob"),
    # -- typed task: counts, names, profiles -------------------------------------------------
    "parse_seven_coordinates.yaml": E2(19, "environment.dynamic", "too many coordinates",
                                       "e = k + d = 6 + 1 = 7, at most 6"),
    "parse_wrong_reaction_count.yaml": E2(23, "environment.reaction",
                                          "expected 4 reaction columns", "got 3"),
    "parse_wrong_active_count.yaml": E2(28, "environment.active", "expected 1 active column",
                                        "got 2"),
    "parse_unknown_force_name.yaml": E2(35, "task.force.f_x",
                                        "unknown force component 'f_x'",
                                        "f_b, f_c, f_t, m_y0, m_z0", at="f_x"),
    "parse_unknown_motion_coordinate.yaml": E2(34, "task.motion.s_Q", "unknown coordinate 's_Q'",
                                               "Available coordinates: s_D, s_K", at="s_Q"),
    "parse_neither_mode.yaml": E2(29, "task:", "'s_D' is driven by neither motion nor force",
                                  "task.motion.s_D", "task.force.f_t", at="task"),
    "parse_unknown_check_tolerance.yaml": E2(37, "checks.tolerances.coupling_residul",
                                             "unknown check 'coupling_residul'",
                                             "Available checks:", "coupling_residual",
                                             "sigma_min_JtYR", at="coupling_residul"),
    "parse_non_increasing_samples.yaml": E2(35, "task.force.f_b.samples[2]",
                                            "strictly increasing",
                                            "t = 0.5 is not after t = 1.0", at="[0.5, 0]"),
    "parse_first_waypoint_mismatch.yaml": E2(33, "task.motion.s_D.waypoints[0]",
                                             "first waypoint of 's_D' is 0.5",
                                             "initial value is 0", at="0.5"),
    "parse_waypoint_time_too_short.yaml": E2(33, "task.motion.s_D.times[0]", "segment 1",
                                             "must take 0.5 s", "needs at least 2.69",
                                             at="0.5]"),
    "parse_csv_missing.yaml": E2(35, "task.force.f_b.csv", "CSV file not found",
                                 "no_such_table.csv", at="no_such_table.csv"),
    "parse_duplicate_constraint.yaml": E2(39, "checks.constraints[1].name",
                                          "duplicate constraint name 'pushing'",
                                          at="pushing"),
    "parse_old_tracking_tolerance.yaml": E2(37, "checks.tolerances.s_tracking",
                                            "'s_tracking' is split by unit",
                                            "s_tracking_rad or s_tracking_m", at="s_tracking"),
    "parse_parameter_in_tool_rpy.yaml": E2(8, "robot.tool.rpy[1]", "constant expression",
                                           "cannot use the parameter 'r'", "--set", at="r\""),
    "parse_mixed_column_no_unit.yaml": E2(24, "environment.reaction.f_c",
                                          "force and moment entries", "unit: N", at="f_c"),
    "parse_reserved_parameter.yaml": E2(4, "parameters.pi", "'pi' is reserved", at="pi: 3.0"),
    # -- robot -------------------------------------------------------------------------------
    "robot_unknown_frame.yaml": E2(7, "robot.frame", "unknown frame 'tool9'",
                                   "Available frames:", "tool0", at="tool9"),
    "robot_missing_urdf_file.yaml": E2(6, "robot.urdf", "URDF file not found", "arm9.urdf",
                                       at="../../tasks/robots/arm9.urdf"),
    "robot_seed_five_values.yaml": E2(9, "robot.seed", "seed has 5 values, expected n = 6",
                                      at="[-1.155"),
    "robot_negative_effort.yaml": E2(9, "robot.limits.effort", "must be positive",
                                     "elbow_joint", at="[150"),
    # -- expressions -------------------------------------------------------------------------
    "expr_unknown_name.yaml": E2(16, "environment.pose.position[1]", "unknown name 'rr'",
                                 "Available names:", at="rr*cos"),
    "expr_injection.yaml": E2(20, "environment.lagrangian.potential", "not allowed",
                              at=".system"),
    "expr_attribute.yaml": E2(20, "environment.lagrangian.potential",
                              "attribute access is not allowed", at=".real"),
    "expr_subscript.yaml": E2(16, "environment.pose.position[2]", "subscript is not allowed",
                              at="[0]"),
    "expr_lambda.yaml": E2(21, "environment.lagrangian.dissipation", "lambda is not allowed",
                           at="lambda"),
    "expr_huge_exponent_initial.yaml": E2(14, "environment.dynamic.s_D.initial",
                                          "'9^9^9^9' evaluates to inf", at="9^9^9^9"),
    "expr_string_literal.yaml": E2(19, "environment.lagrangian.kinetic",
                                   "string constant is not allowed", at="'abc'"),
    "expr_unknown_function.yaml": E2(16, "environment.pose.position[2]",
                                     "unknown function 'sinh'", "Available functions:",
                                     at="sinh("),
    "expr_syntax_error.yaml": E2(21, "environment.lagrangian.dissipation",
                                 "unexpected end of expression", at='"'),
    # -- environment dynamics ----------------------------------------------------------------
    "env_kinetic_not_quadratic.yaml": E2(19, "environment.lagrangian.kinetic",
                                         "must be quadratic in the rates", at="0.5*I_c"),
    "env_lagrangian_uses_sK.yaml": E2(20, "environment.lagrangian.potential",
                                      "'s_K' is a kinematic coordinate",
                                      "cannot be used in the potential energy", at="s_K"),
    # -- well-formed but infeasible ----------------------------------------------------------
    "infeasible_mode_mismatch.yaml": E1("mode_mismatch", contains=("s_D",)),
    "infeasible_reaction_not_reciprocal.yaml": E1("reciprocity_T_YR"),
    "infeasible_negative_inertia.yaml": E1("BE_min_eigenvalue"),
    # exit 1 with ik_residual failing, or exit 2 naming the residual and the seed
    "infeasible_unreachable_pose.yaml": Expect((1, 2), ("residual", "seed")),
    # -- found by this suite and fixed (the files keep their names) --------------------------
    "fixed_markup_closing_tag.yaml": E2(
        30, "task.rate", "expected a number", "'[/x]'", at="/x]"),
    "fixed_markup_swallowed.yaml": E2(
        30, "task.rate", "'[bold]fast'", at="fast"),
    "fixed_ruckig_extreme_limits.yaml": E2(
        33, "task.motion.s_D"),
    "fixed_active_no_work.yaml": Expect(
        (1, 2), (("sigma_min_TD_YA", "environment.active.f_t"),)),
    "fixed_nan_pose.yaml": Expect(
        (1, 2), ("environment.pose.position[2]",), nan_ok=True),
    "fixed_posture_length.yaml": E2(
        34, "task.redundancy.posture", "2 values"),
    "fixed_numpy_repr_in_message.yaml": E2(
        33, "task.motion.s_K", "first sample of 's_K' is 1", absent=("np.float64",)),
}




def _no_crash(result: Result, text: str, *, nan_ok: bool = False) -> None:
    assert result.exception is None or isinstance(result.exception, SystemExit), (
        f"exception escaped: {result.exception!r}\n{text}")
    assert "Traceback" not in text, text
    assert "internal error" not in text, text
    assert nan_ok or not re.search(r"\bnan\b", text, re.IGNORECASE), text


def _has(text: str, item: str | AnyOf) -> bool:
    return any(s in text for s in item) if isinstance(item, tuple) else item in text


def _check(name: str, expect: Expect) -> None:
    path = BAD / name
    result = _invoke("validate", str(path))
    text = _output(result)
    _no_crash(result, text, nan_ok=expect.nan_ok)
    codes = expect.code if isinstance(expect.code, tuple) else (expect.code,)
    assert result.exit_code in codes, f"exit {result.exit_code}, expected {codes}:\n{text}"
    for item in expect.contains:
        assert _has(text, item), f"{item!r} not in output:\n{text}"
    for item in expect.absent:
        assert item not in text, f"{item!r} in output:\n{text}"
    if result.exit_code == 2:
        assert result.stdout == "", "errors go to stderr; stdout stays clean"
        assert text.startswith("error: "), text
        match = re.search(rf"{re.escape(name)}:(\d+):(\d+):", text)
        assert match, f"no {name}:line:column in output:\n{text}"
        if expect.line is not None:
            assert int(match[1]) == expect.line, f"line {match[1]}, expected {expect.line}"
        if expect.at is not None:
            line = path.read_text(encoding="utf-8").splitlines()[int(match[1]) - 1]
            column = int(match[2])
            assert line[column - 1:].startswith(expect.at), (
                f"{name}:{match[1]}:{column} points at {line[column - 1:]!r}, "
                f"expected {expect.at!r}")
    if result.exit_code == 1:
        _check_failed(path, text, expect.failed)


def _check_failed(path: Path, text: str, failed: tuple[str, ...]) -> None:
    """The failing checks: FAIL in the table, passed false (finite value) in --json."""
    for check in failed:
        assert re.search(rf"│ {re.escape(check)}\s.*FAIL", text), f"{check} not FAIL:\n{text}"
    result = _invoke("validate", "--json", str(path))
    assert result.exit_code == 1
    report = json.loads(result.stdout)
    assert report["passed"] is False
    checks = {c["name"]: c for c in report["checks"]}
    assert any(not c["passed"] for c in checks.values())
    for check in failed:
        assert check in checks, f"{check} missing from --json: {sorted(checks)}"
        assert checks[check]["passed"] is False
        assert isinstance(checks[check]["value"], float)


def _cases() -> list[pytest.param]:
    out = []
    for path in FILES:
        expect = EXPECT.get(path.name)
        marks = ([pytest.mark.xfail(strict=True, reason=f"bug: {expect.bug}")]
                 if expect is not None and expect.bug else [])
        out.append(pytest.param(path.name, marks=marks, id=path.stem))
    return out


@pytest.mark.parametrize("name", _cases())
def test_bad_file(name: str) -> None:
    expect = EXPECT.get(name)
    assert expect is not None, f"no expectation for {name} in EXPECT"
    _check(name, expect)


def test_directory_has_enough_files() -> None:
    assert len(FILES) >= MIN_FILES, f"{len(FILES)} files in {BAD}, want >= {MIN_FILES}"


def test_every_file_has_an_expectation() -> None:
    names = {path.name for path in FILES}
    assert sorted(names - EXPECT.keys()) == [], "files without an expectation in EXPECT"
    assert sorted(EXPECT.keys() - names) == [], "expectations without a file"


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_file_says_what_is_wrong(path: Path) -> None:
    first = path.read_text(encoding="utf-8").splitlines()[0]
    assert re.match(r"# (BAD|INFEASIBLE): .+ -> .+", first), first


def test_unreachable_pose_reports_residual() -> None:
    """Exit 1 with ik_residual failing (finite, large), or exit 2 naming residual and seed."""
    path = BAD / "infeasible_unreachable_pose.yaml"
    result = _invoke("validate", "--json", str(path))
    text = _output(result)
    _no_crash(result, text)
    if result.exit_code == 2:
        assert re.search(r"residual \d", text) and "seed" in text, text
        return
    assert result.exit_code == 1, text
    checks = {c["name"]: c for c in json.loads(result.stdout)["checks"]}
    ik = checks["ik_residual"]
    assert ik["passed"] is False and ik["value"] > 1.0  # the axis is ~3 m out of reach
    assert "seed" in ik["detail"]


def test_mode_mismatch_names_coordinate_and_time() -> None:
    result = _invoke("validate", "--json", str(BAD / "infeasible_mode_mismatch.yaml"))
    assert result.exit_code == 1
    check = next(c for c in json.loads(result.stdout)["checks"] if c["name"] == "mode_mismatch")
    assert check["passed"] is False
    assert check["detail"].startswith("s_D")
    assert isinstance(check["time"], float) and 0.0 <= check["time"] <= 4.0
    # the crank's gravity torque alone is g l_c m_c = 0.589 N·m, i.e. 4.9 N at r = 0.12
    assert check["value"] > 4.0


def test_bad_input_with_json_prints_one_error_object() -> None:
    result = _invoke("validate", "--json", str(BAD / "schema_rate_string.yaml"))
    assert result.exit_code == 2
    error = json.loads(result.stdout)["error"]
    assert error["file"].endswith("schema_rate_string.yaml") and error["line"] == 30
    assert error["field"] == "task.rate" and error["exit_code"] == 2
    assert "schema_rate_string.yaml:30:" in result.stderr


def test_absurd_rate_does_not_hang(tmp_path: Path) -> None:
    text = (BAD / "schema_rate_string.yaml").read_text(encoding="utf-8")
    path = tmp_path / "rate.yaml"
    path.write_text(text.replace("  rate: fast\n", "  rate: 1e9\n").replace(
        "../../tasks/robots/", f"{ROOT / 'tasks' / 'robots'}/"), encoding="utf-8")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    try:
        done = subprocess.run(
            [sys.executable, "-c", "from hybridtask.cli import main; main()", "validate",
             str(path)], capture_output=True, text=True, timeout=60, env=env, cwd=tmp_path,
            check=False)
    except subprocess.TimeoutExpired:
        pytest.fail("validate did not finish within 60 s: a hang, not slowness")
    assert done.returncode in (1, 2), done.stderr
    assert "task.rate" in done.stdout + done.stderr
