"""Inputs the fuzz test (tests/test_fuzz_cli.py) once found to crash validate, kept as cases.

Each is a built-in task with one line changed; each must now end in a failed check (exit 1)
or an input error (exit 2) that says what is wrong, never in an internal error.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import yaml
from helpers import cli_invoke, cli_output

TASKS = Path(__file__).resolve().parent.parent / "tasks"


def _variant(tmp_path: Path, name: str, old: str, new: str) -> Path:
    text = (TASKS / name).read_text(encoding="utf-8")
    assert old in text, old
    text = text.replace(old, new).replace("urdf: robots/", f"urdf: {TASKS / 'robots'}/")
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize(("name", "old", "new", "code", "words"), [
    ("valve_torque.yaml", 'f_t:  [0, "-sin(s_D)", "cos(s_D)", 0, 0, 0]',
     'f_t:  [0, "-sin(s_D)", 0, 0, 0, 0]', 1, ("sigma_min_TD_YA", "FAIL")),
    ("drawer_friction.yaml", 'position: ["x_0 - s_D", "y_0", "z_0"]',
     'position: ["x_0", "y_0", "z_0"]', 1, ("sigma_min_T", "FAIL")),
    ("mass_on_rail.yaml", "  m: 2.0 ", "  m: 0.0 ", 2,
     ("environment.lagrangian.kinetic", "B_E", "is singular")),
    ("mass_on_rail.yaml", 'kinetic: "0.5*m*s_D_dot^2"', 'kinetic: "0"', 2,
     ("environment.lagrangian.kinetic", "is singular")),
    ("impedance_body.yaml", "  I: 0.004 ", "  I: 1.0e+308 ", 2,
     ("environment.lagrangian.kinetic", "B_E", "span more than 12 decades")),
], ids=["zero_active_column", "pose_ignores_s_D", "massless", "no_kinetic_energy",
        "inertia_1e308"])
def test_singular_environments(name: str, old: str, new: str, code: int,
                               words: tuple[str, ...], tmp_path: Path) -> None:
    result = cli_invoke("validate", _variant(tmp_path, name, old, new))
    text = " ".join(cli_output(result).split())
    assert result.exit_code == code, text
    for word in words:
        assert word in text, text
    assert "internal error" not in text


def test_a_pose_that_ignores_a_coordinate_without_reaction_columns(tmp_path: Path) -> None:
    """Y_R is computed from T(s0) when not given: a rank-deficient T is an input error."""
    data = yaml.safe_load((TASKS / "impedance_body.yaml").read_text(encoding="utf-8"))
    del data["environment"]["pose"]["rotation"][1]  # coordinate a no longer moves C
    data["robot"]["urdf"] = str(TASKS / "robots" / "arm6.urdf")
    path = tmp_path / "impedance.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    result = cli_invoke("validate", path)
    text = " ".join(cli_output(result).split())
    assert result.exit_code == 2, text
    assert "T(s0) does not have full column rank" in text and "environment.reaction" in text


def test_a_urdf_path_that_is_a_symlink_loop(tmp_path: Path) -> None:
    os.symlink("loop", tmp_path / "loop")
    path = _variant(tmp_path, "table_slide.yaml", "urdf: robots/arm6.urdf", "urdf: loop")
    result = cli_invoke("validate", path)
    text = " ".join(cli_output(result).split())
    assert result.exit_code == 2, text
    assert "robot.urdf" in text and "loop of symbolic links" in text
