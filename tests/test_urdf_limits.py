"""Hostile and physically invalid URDFs: exit 2 naming the file, link or joint, never a crash."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import cli_invoke, cli_output

from hybridtask.errors import RobotModelError
from hybridtask.model.robot import MAX_PLACEMENT_M, MAX_URDF_JOINTS, RobotModel

ROOT = Path(__file__).resolve().parents[1]
ARM6 = ROOT / "tasks" / "robots" / "arm6.urdf"
TASK = ROOT / "tasks" / "crank_free_knob.yaml"

UPPER_ARM_MASS = '<mass value="8.393"/>'
UPPER_ARM_INERTIA = 'ixx="0.0151074" ixy="0" ixz="0" iyy="0.133886"'
ELBOW_ORIGIN = '<origin xyz="0.425 -0.1197 0" rpy="0 0 0"/>'
UPPER_ARM_COM = '<origin xyz="0.2125 0 0" rpy="0 0 0"/>'


def _arm6(tmp_path: Path, old: str, new: str, count: int = 1) -> Path:
    text = ARM6.read_text()
    assert old in text
    path = tmp_path / "arm.urdf"
    path.write_text(text.replace(old, new, count))
    return path


def _task(tmp_path: Path, urdf: Path, *, armature: bool = True) -> Path:
    text = TASK.read_text().replace("robots/arm6.urdf", str(urdf))
    if not armature:
        text = re.sub(r"\n\s*armature:[^\n]*", "", text)
    path = tmp_path / "task.yaml"
    path.write_text(text)
    return path


def _validate_fails(tmp_path: Path, urdf: Path, *needles: str, armature: bool = True) -> str:
    result = cli_invoke("validate", _task(tmp_path, urdf, armature=armature))
    out = cli_output(result)
    assert result.exit_code == 2, out
    assert "internal error" not in out and "Traceback" not in out
    for needle in (str(urdf), *needles):
        assert needle in out, out
    return out


# ---------------------------------------------------------------------------- the two reports


def test_negative_mass_is_exit_2(tmp_path: Path) -> None:
    urdf = _arm6(tmp_path, UPPER_ARM_MASS, '<mass value="-8.393"/>')
    _validate_fails(tmp_path, urdf, "'upper_arm_link'", "shoulder_lift_joint", "mass -8.393 kg")


def test_absurd_origin_is_exit_2(tmp_path: Path) -> None:
    urdf = _arm6(tmp_path, ELBOW_ORIGIN, '<origin xyz="1e308 -0.1197 0" rpy="0 0 0"/>')
    _validate_fails(tmp_path, urdf, "joint 'elbow_joint'", f"at most {MAX_PLACEMENT_M:g} m")


# ---------------------------------------------------------------------------- physics


@pytest.mark.parametrize(
    ("old", "new", "needles"),
    [
        (UPPER_ARM_INERTIA, 'ixx="-5" ixy="0" ixz="0" iyy="0.133886"',
         ("'upper_arm_link'", "positive semi-definite")),
        (UPPER_ARM_INERTIA, 'ixx="0.0151074" ixy="1" ixz="0" iyy="0.133886"',
         ("'upper_arm_link'", "positive semi-definite")),
        (UPPER_ARM_MASS, '<mass value="inf"/>', ("line ", "value='inf'", "massless")),
        (UPPER_ARM_MASS, '<mass value="nan"/>', ("value='nan'",)),
        (UPPER_ARM_COM, '<origin xyz="1e200 0 0" rpy="0 0 0"/>',
         ("'upper_arm_link'", "centre of mass")),
        (ELBOW_ORIGIN, '<origin xyz="0.425 -1001 0" rpy="0 0 0"/>', ("joint 'elbow_joint'",)),
        ('<axis xyz="0 1 0"/>', '<axis xyz="0 0 0"/>',
         ("joint 'shoulder_lift_joint'", "axis [0.0, 0.0, 0.0]")),
        ('<axis xyz="0 1 0"/>', '<axis xyz="1e308 1e308 0"/>', ("joint 'shoulder_lift_joint'",)),
    ],
)
def test_unphysical_urdf_is_exit_2(
    tmp_path: Path, old: str, new: str, needles: tuple[str, ...]
) -> None:
    _validate_fails(tmp_path, _arm6(tmp_path, old, new), *needles)


def test_far_fixed_frame_is_named(tmp_path: Path) -> None:
    text = ARM6.read_text()
    fixed = re.search(r'<joint name="tool0_fixed_joint".*?<origin xyz="[^"]*"', text, re.DOTALL)
    assert fixed is not None
    head = fixed.group()[: fixed.group().rindex('xyz="')]
    path = tmp_path / "far.urdf"
    path.write_text(text.replace(fixed.group(), head + 'xyz="0 0 5000"'))
    with pytest.raises(RobotModelError, match=r"frame 'tool0_fixed_joint'.*5000 m away"):
        RobotModel.from_urdf(path, "tool0")


def test_joint_moving_nothing_is_exit_2(tmp_path: Path) -> None:
    text = ARM6.read_text().replace('<mass value="0.1879"/>', '<mass value="0"/>')
    text = re.sub(r'(<link name="wrist_3_link">.*?)<inertia [^/]*/>',
                  r'\1<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>', text,
                  count=1, flags=re.DOTALL)
    urdf = tmp_path / "massless_tail.urdf"
    urdf.write_text(text)
    _validate_fails(tmp_path, urdf, "singular", "joint wrist_3_joint moves no mass",
                    armature=False)
    # The armature makes B positive definite: the same URDF is then a valid robot.
    assert cli_invoke("validate", _task(tmp_path, urdf)).exit_code == 0


def test_urdf_limits_reversed(tmp_path: Path) -> None:
    urdf = _arm6(tmp_path, 'lower="-6.283185307179586" upper="6.283185307179586"',
                 'lower="1" upper="-1"')
    with pytest.raises(RobotModelError, match=r"lower position limit above.*shoulder_pan_joint"):
        RobotModel.from_urdf(urdf, "tool0")


# ---------------------------------------------------------------------------- text checks


@pytest.mark.parametrize("declaration", [
    '<!DOCTYPE robot [<!ENTITY a "aaaaaaaaaa">]>',
    '<!ENTITY a "aaaaaaaaaa">',
])
def test_dtd_is_refused(tmp_path: Path, declaration: str) -> None:
    text = ARM6.read_text().replace('<robot name="arm6">', declaration + '\n<robot name="arm6">')
    urdf = tmp_path / "dtd.urdf"
    urdf.write_text(text)
    _validate_fails(tmp_path, urdf, "a URDF needs no DTD", "line ")


def _chain(joints: int) -> str:
    """A URDF of ``joints`` revolute joints in a chain of unit-mass links."""
    link = ('<link name="l{i}"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" '
            'izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>')
    joint = ('<joint name="j{i}" type="revolute"><parent link="l{p}"/><child link="l{i}"/>'
             '<origin xyz="0 0 0.01"/><axis xyz="0 0 1"/>'
             '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>')
    parts = [link.format(i=0)]
    for i in range(1, joints + 1):
        parts += [link.format(i=i), joint.format(i=i, p=i - 1)]
    return '<robot name="chain">' + "".join(parts) + "</robot>"


def test_joint_cap_is_checked_before_pinocchio(tmp_path: Path) -> None:
    # 5,000 joints made Pinocchio crash (SIGSEGV): run in a child so a regression cannot kill
    # the test session.
    urdf = tmp_path / "chain.urdf"
    urdf.write_text(_chain(5_000))
    code = ("from hybridtask.model.robot import RobotModel\nfrom hybridtask.errors import "
            f"RobotModelError\ntry:\n    RobotModel.from_urdf({str(urdf)!r}, 'l1')\nexcept "
            "RobotModelError as e:\n    print(e)\n    raise SystemExit(2)\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, cwd=ROOT, check=False)
    assert run.returncode == 2, run.stdout + run.stderr
    assert f"5,000 <joint> elements; at most {MAX_URDF_JOINTS}" in run.stdout
    assert str(urdf) in run.stdout


def test_joint_cap_admits_a_long_chain(tmp_path: Path) -> None:
    urdf = tmp_path / "chain.urdf"
    urdf.write_text(_chain(MAX_URDF_JOINTS))
    assert RobotModel.from_urdf(urdf, "l1").n == MAX_URDF_JOINTS


def test_missing_mesh_is_never_opened(tmp_path: Path) -> None:
    mesh = ('<visual><geometry><mesh filename="{0}"/></geometry></visual>'
            '<collision><geometry><mesh filename="{0}"/></geometry></collision>')
    text = ARM6.read_text()
    text = text.replace("</link>", mesh.format(tmp_path / "missing" / "link.stl") + "</link>", 3)
    text = text.replace("</link>", mesh.format("package://no_such_package/meshes/x.dae")
                        + "</link>", 1)
    urdf = tmp_path / "meshes.urdf"
    urdf.write_text(text)
    assert text.count("<mesh ") == 8
    result = cli_invoke("validate", _task(tmp_path, urdf))
    assert result.exit_code == 0, cli_output(result)
