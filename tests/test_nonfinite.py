"""NaN and inf in task files: refused as invalid input (exit 2), blamed where they come from.

A constant part that overflows is refused by the parser at its column; an expression (or a
derivative the model takes of it) that is NaN/inf at s₀ is refused when the environment is
built (validate, compile, simulate); along the desired path by validate, blamed on the
sample of a table profile that leads there, else on the expression. Names are ASCII only.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from helpers import cli_invoke, cli_output

from hybridtask.errors import NonFiniteError, TaskFileError
from hybridtask.model.environment import EnvironmentModel
from hybridtask.taskfile import load_task

ROOT = Path(__file__).resolve().parents[1]
BASE = ROOT / "tasks" / "crank_free_knob.yaml"
POTENTIAL = 'potential: "g*l_c*m_c*sin(s_D)"'
MOTION = 's_D: {waypoints: [0.0, "2*pi"], max_velocity: 3.0, max_acceleration: 6.0, max_jerk: 60}'


def _task(tmp_path: Path, old: str, new: str, name: str = "task.yaml") -> Path:
    """A copy of the crank task (and its robots) in ``tmp_path`` with ``old`` -> ``new``."""
    if not (tmp_path / "robots").exists():
        shutil.copytree(ROOT / "tasks" / "robots", tmp_path / "robots")
    text = BASE.read_text(encoding="utf-8")
    assert text.count(old) == 1, old
    path = tmp_path / name
    path.write_text(text.replace(old, new), encoding="utf-8")
    return path


def _where(path: Path, text: str) -> tuple[int, int]:
    """1-based (line, column) of the first occurrence of ``text`` in ``path``."""
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        if text in line:
            return number, line.index(text) + 1
    raise AssertionError(f"{text!r} not in {path}")


def _refused(*args: object) -> str:
    """Run the CLI; it must exit 2 without a traceback; return its output."""
    result = cli_invoke(*args)
    text = cli_output(result)
    assert result.exit_code == 2, f"exit {result.exit_code}:\n{text}"
    assert "Traceback" not in text and "internal error" not in text, text
    return text


def _at(text: str, path: Path, line: int, column: int | None = None) -> None:
    where = f"{path.name}:{line}:" + ("" if column is None else f"{column}:")
    assert where in text, f"{where} not in:\n{text}"


# -- constant parts (the parser) ---------------------------------------------------------------


@pytest.mark.parametrize(
    ("old", "new", "part"),
    [
        (POTENTIAL, 'potential: "9^9^9"', "9^9^9"),
        ('position: ["0"', 'position: ["9^9^9-9^9^9"', "9^9^9"),  # folds to 0 in CasADi
        ('"z_A + r*sin(s_D)"', '"z_A + 0*exp(1000) + r*sin(s_D)"', "exp(1000)"),
    ],
)
def test_constant_overflow_is_refused_at_its_column(
    tmp_path: Path, old: str, new: str, part: str
) -> None:
    path = _task(tmp_path, old, new)
    text = _refused("validate", path)
    line, column = _where(path, part)
    _at(text, path, line, column)
    assert f"'{part}' evaluates to inf" in text


def test_parameters_that_overflow_together_are_refused(tmp_path: Path) -> None:
    path = _task(tmp_path, "  g: 9.81", "  g: 1e300")
    path.write_text(path.read_text().replace("g*l_c*m_c*sin(s_D)", "g*g*sin(s_D)"))
    text = _refused("validate", path)
    _at(text, path, *_where(path, "g*g*sin"))
    assert "environment.lagrangian.potential" in text and "'g*g' evaluates to inf" in text


# -- at s₀: where the environment is built -----------------------------------------------------


@pytest.mark.parametrize("command", ["validate", "compile", "simulate"])
def test_non_finite_at_the_initial_state_is_refused_by_every_command(
    tmp_path: Path, command: str
) -> None:
    path = _task(tmp_path, POTENTIAL, 'potential: "exp(1000*(s_D + 1))"')
    out = ["-o", tmp_path / ("out.mcap" if command == "compile" else "out")]
    text = _refused(command, path, *(out if command != "validate" else ()))
    _at(text, path, *_where(path, "exp(1000"))
    assert "environment.lagrangian.potential" in text
    assert "is inf at the initial state" in text and "s_D = 0" in text


def test_a_derivative_the_model_takes_is_checked(tmp_path: Path) -> None:
    path = _task(tmp_path, POTENTIAL, 'potential: "g*l_c*m_c*sqrt(s_D)"')
    text = _refused("validate", path)
    _at(text, path, *_where(path, "g*l_c*m_c*sqrt"))
    assert "the derivative ∂/∂s_D of 'g*l_c*m_c*sqrt(s_D)' is inf at the initial state" in text


def test_each_expression_is_blamed_by_its_own_location() -> None:
    task = load_task(BASE)
    env = EnvironmentModel(task.environment, task.parameters)
    s = np.array([[0.0, 0.0], [0.0, 1.0], [0.0, np.inf]])
    sdot = np.array([[0.0, 0.0], [0.0, np.inf], [0.0, 0.0]])
    finding = env.first_non_finite(s, sdot)
    assert finding is not None and finding.sample == 1
    assert finding.expr == task.environment.lagrangian.kinetic  # the first reading s_D_dot
    assert finding.what.startswith("'0.5*I_c*s_D_dot^2'")
    finding = env.first_non_finite(s[2:], sdot[2:])
    assert finding is not None and finding.expr == task.environment.pose.position[1]
    assert env.first_non_finite(s[:1], sdot[:1]) is None
    with pytest.raises(NonFiniteError) as info:
        env.terms(s[2], sdot[2])
    assert info.value.location == task.environment.pose.position[1].location


def test_many_states_are_checked_in_batches() -> None:
    task = load_task(BASE)
    env = EnvironmentModel(task.environment, task.parameters)
    n = 10_000  # more than one batch
    s = np.zeros((n, 2))
    s[:, 1] = np.linspace(0.0, 6.0, n)
    assert env.first_non_finite(s, np.ones((n, 2))) is None
    s[9_000, 1] = np.nan
    finding = env.first_non_finite(s, np.ones((n, 2)))
    assert finding is not None and finding.sample == 9_000


# -- along the desired path: validate ----------------------------------------------------------


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        (POTENTIAL, 'potential: "g*l_c*m_c*sqrt(1 - s_D)"', "environment.lagrangian.potential"),
        ('"z_A + r*sin(s_D)"', '"z_A + r*sin(s_D) + log(2 - s_D)"', "environment.pose.position[2]"),
        ('"0.5*D_c*s_D_dot^2"', '"0.5*D_c*s_D_dot^2*sqrt(3 - s_D)"',
         "environment.lagrangian.dissipation"),
    ],
)
def test_non_finite_along_the_path_names_the_expression_and_the_time(
    tmp_path: Path, old: str, new: str, field: str
) -> None:
    path = _task(tmp_path, old, new)
    text = _refused("validate", path)
    _at(text, path, _where(path, new.split('"')[1])[0])
    assert field in text
    match = re.search(r"at t = ([0-9.]+) s of the desired path \(s_K = 0, s_D = ([0-9.]+)", text)
    assert match, text
    assert 0 < float(match[1]) < 4


@pytest.mark.parametrize("command", ["compile", "simulate"])
def test_an_energy_that_is_not_finite_stops_compile_and_simulate(
    tmp_path: Path, command: str
) -> None:
    # NaN beyond s_D = 1, though its gradient (in n_E) stays finite: only the energy shows it
    path = _task(tmp_path, POTENTIAL, 'potential: "g*l_c*m_c*sin(s_D) + log(1 - s_D)"')
    out = tmp_path / ("out.mcap" if command == "compile" else "out")
    text = _refused(command, path, "-o", out)
    _at(text, path, *_where(path, "g*l_c*m_c*sin(s_D) + log"))
    assert "environment.lagrangian.potential" in text and "is nan at s_K = " in text


def test_a_constraint_that_is_not_finite_is_refused(tmp_path: Path) -> None:
    path = _task(tmp_path, "  torque_limits: true",
                 "  torque_limits: true\n  constraints:\n"
                 "    - {name: below_one, expr: \"sqrt(1 - s_D) >= 0\"}")
    text = _refused("validate", path)
    _at(text, path, *_where(path, "sqrt(1 - s_D) >= 0"))
    assert "checks.constraints[0].expr" in text and "constraint 'below_one'" in text


# -- table profiles: the sample is blamed -------------------------------------------------------


def _csv(tmp_path: Path, rows: list[str]) -> Path:
    (tmp_path / "profile.csv").write_text("t,s_D\n" + "\n".join(rows) + "\n")
    return _task(tmp_path, MOTION, "s_D: {csv: profile.csv}")


def test_a_csv_sample_that_makes_the_environment_inf_is_blamed(tmp_path: Path) -> None:
    path = _csv(tmp_path, ["0,0", "1,1", "2,1e200", "3,3", "4,4"])
    text = _refused("validate", path)
    assert "error: " + str(tmp_path / "profile.csv") + ":4:1: task.motion.s_D.csv:" in text
    assert "this sample (t = 2, s_D = 1e+200)" in text
    assert "environment.lagrangian.kinetic at " + f"{path}:" in text


def test_a_csv_sample_whose_rate_overflows_is_blamed(tmp_path: Path) -> None:
    path = _csv(tmp_path, ["0,0", "0.25,1", "0.5,1e308", "4,4"])
    text = _refused("validate", path)
    assert "profile.csv:4:1: task.motion.s_D.csv:" in text and "rate overflows" in text


def test_inline_samples_are_blamed_on_their_row(tmp_path: Path) -> None:
    path = _task(tmp_path, MOTION, "s_D: {samples: [[0, 0], [1, 1], [2, 1e200], [3, 3], [4, 4]]}")
    text = _refused("validate", path)
    _at(text, path, _where(path, "samples:")[0])
    assert "task.motion.s_D.samples[2]:" in text and "s_D = 1e+200" in text


def test_a_spline_that_overflows_is_invalid_input(tmp_path: Path) -> None:
    path = _task(tmp_path, MOTION, "s_D: {samples: [[0, 0], [1, 1], [2, 1e308], [3, 3], [4, 4]]}")
    text = _refused("validate", path)
    assert "task.motion.s_D.samples" in text and "cubic spline" in text


# -- names: ASCII only --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("old", "new", "offending", "reason"),
    [
        ('"y_A + r*cos(s_D)"', '"y_A + r*ｃｏｓ(s_D)"', "ｃ",
         "identifiers must be ASCII; 'ｃｏｓ' looks like 'cos'"),
        ('"y_A + r*cos(s_D)"', '"y_A + 𝐫*cos(s_D)"', "𝐫",
         "identifiers must be ASCII; '𝐫' looks like 'r'"),
        ("  r: 0.12", "  𝐫: 0.12", "𝐫", "invalid name '𝐫': identifiers must be ASCII"),
        ("    s_D: {initial: 0.0}", "    s_Ｄ: {initial: 0.0}", "Ｄ",
         "'s_Ｄ' looks like 's_D'"),
        ("    f_t:  [0,", "    f_ｔ:  [0,", "ｔ", "'f_ｔ' looks like 'f_t'"),
        ("  torque_limits: true",
         "  torque_limits: true\n  constraints: [{name: ｃ1, expr: \"s_D <= 10\"}]", "ｃ1",
         "'ｃ1' looks like 'c1'"),
    ],
)
def test_look_alike_names_are_refused_at_the_character(
    tmp_path: Path, old: str, new: str, offending: str, reason: str
) -> None:
    path = _task(tmp_path, old, new)
    text = _refused("validate", path)
    _at(text, path, *_where(path, offending))
    assert reason in text


def test_library_raises_task_file_errors(tmp_path: Path) -> None:
    path = _task(tmp_path, POTENTIAL, 'potential: "ｓｉｎ(s_D)"')
    with pytest.raises(TaskFileError, match="'ｓｉｎ' looks like 'sin'") as info:
        load_task(path)
    assert info.value.location is not None
    assert (info.value.location.line, info.value.location.column) == _where(path, "ｓｉｎ")


def test_a_task_without_coordinates_is_still_checked(tmp_path: Path) -> None:
    text = BASE.read_text(encoding="utf-8")
    start = text.index("environment:")
    fixed = "environment:\n  pose:\n    position: [\"0\", \"y_A\", \"z_A\"]\n"
    shutil.copytree(ROOT / "tasks" / "robots", tmp_path / "robots")
    path = tmp_path / "fixed.yaml"
    path.write_text(text[:start] + fixed + "task:\n  rate: 100\n  duration: 0.1\n")
    result = cli_invoke("validate", path)
    assert result.exit_code == 0, cli_output(result)
    task = load_task(path)
    env = EnvironmentModel(task.environment, task.parameters)
    assert env.e == 0 and env.first_non_finite(np.zeros((5, 0)), np.zeros((5, 0))) is None
