"""Locked and mimic joints of a URDF (docs/task-format.md#locked-joints-and-mimic-joints).

:func:`lock_joints` holds the joints a task's ``robot.locked_joints`` names at their values
[rad, m] by Pinocchio's reduced model: their links become fixed frames of the joint before
them, so n, the joint names and limits, the dynamics (14a) and the link poses for /tf are those
of the unlocked joints only. A ``<mimic>`` joint (q_f = multiplier · q_m + offset) is not
modelled as a coupling: locking either of the pair places the other by that relation, and a
pair with neither locked is refused.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ElementTree
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from hybridtask.errors import Location, RobotModelError, UnknownNameError
from hybridtask.taskfile.spec import locked_name_key as name_key
from hybridtask.taskfile.spec import locked_value_key as value_key

__all__ = ["Mimic", "lock_joints", "mimic_joints"]

# A locked value and the one its <mimic> requires agree to this, relative to max(1, |value|).
_MIMIC_TOLERANCE = 1e-12

_MIMIC_TAG = re.compile(r"<mimic[\s/>]")

Where = Callable[[str], Location | None]


@dataclass(frozen=True, slots=True)
class Mimic:
    """A URDF ``<mimic>``: q_joint = multiplier · q_master + offset [rad, m]."""

    joint: str
    master: str
    multiplier: float
    offset: float

    def describe(self) -> str:
        return (f"{self.joint} (mimics {self.master}, multiplier {self.multiplier:g}, "
                f"offset {self.offset:g})")


def mimic_joints(text: str, path: Path, location: Location | None) -> tuple[Mimic, ...]:
    """The ``<mimic>`` tags of the URDF text (already checked: no DTD, so no entities).

    The URDF parser accepts some text that is not well-formed XML (junk after the root): that
    is fine without mimic tags, and an error with them (they could not be read reliably).
    """
    try:
        root = ElementTree.fromstring(text.lstrip())
    except ElementTree.ParseError as e:
        if _MIMIC_TAG.search(text) is None:
            return ()
        raise RobotModelError(
            location, f"URDF file {path} has <mimic> tags but is not well-formed XML ({e}): "
            "fix the XML so that they can be read") from e
    out = []
    for joint in root.findall("joint"):
        tag = joint.find("mimic")
        if tag is None:
            continue
        name, master = joint.get("name", ""), tag.get("joint", "")
        numbers = []
        for attribute, default in (("multiplier", "1"), ("offset", "0")):
            value = tag.get(attribute, default)
            try:
                number = float(value)
            except ValueError:
                number = math.nan
            if not math.isfinite(number):
                raise RobotModelError(
                    location, f"URDF file {path}: <mimic> of joint '{name}' has "
                    f"{attribute}={value!r}; expected a finite number")
            numbers.append(number)
        out.append(Mimic(name, master, numbers[0], numbers[1]))
    return tuple(out)


def _unit(model: pin.Model, joint_id: int) -> str:
    return "m" if str(model.joints[joint_id].shortname()).startswith("JointModelP") else "rad"


def _check_requested(model: pin.Model, locked: Mapping[str, float], where: Where) -> None:
    """Every locked name is a joint of the model with one coordinate."""
    names = list(model.names[1:])
    for name in locked:
        if name not in names:
            if model.existFrame(name) and model.frames[model.getFrameId(name)].type in (
                    pin.FrameType.FIXED_JOINT, pin.FrameType.BODY):
                raise RobotModelError(
                    where(name_key(name)), f"'{name}' is a fixed joint or a link of the URDF, "
                    f"nothing to lock; movable joints: {', '.join(names)}")
            raise UnknownNameError(where(name_key(name)), "joint", name, names)
        joint = model.joints[model.getJointId(name)]
        if joint.nq != 1 or joint.nv != 1:
            raise RobotModelError(
                where(name_key(name)), f"joint '{name}' is a {joint.shortname()} joint "
                f"(nq={joint.nq}, nv={joint.nv}); only revolute and prismatic joints (one "
                "coordinate each) can be locked")


def _mimic_values(model: pin.Model, locked: Mapping[str, float], mimics: tuple[Mimic, ...],
                  path: Path, where: Where) -> tuple[dict[str, float], dict[str, str]]:
    """The value of every joint held: the locked ones and those their ``<mimic>``s place,
    with, for each, the locked joint it follows from (for error locations)."""
    names = set(model.names[1:])
    for mimic in mimics:
        if mimic.master not in names or mimic.joint not in names:
            raise RobotModelError(
                where("urdf"), f"URDF file {path}: <mimic> of joint '{mimic.joint}' names "
                f"joint '{mimic.master}', which is not a movable joint of the URDF")
    values, source = dict(locked), {name: name for name in locked}
    changed = True
    while changed:
        changed = False
        for m in mimics:
            if m.joint not in values and m.multiplier == 0.0:
                values[m.joint], source[m.joint] = m.offset, m.joint
            elif m.joint not in values and m.master in values:
                values[m.joint] = m.multiplier * values[m.master] + m.offset
                source[m.joint] = source[m.master]
            elif m.master not in values and m.joint in values and m.multiplier != 0.0:
                values[m.master] = (values[m.joint] - m.offset) / m.multiplier
                source[m.master] = source[m.joint]
            else:
                continue
            changed = True
    for m in mimics:
        if m.joint not in values:
            continue
        required = m.multiplier * values[m.master] + m.offset
        if abs(values[m.joint] - required) > _MIMIC_TOLERANCE * max(1.0, abs(required)):
            unit = _unit(model, model.getJointId(m.joint))
            raise RobotModelError(
                where(value_key(source[m.joint])), f"joint '{m.joint}' is held at "
                f"{values[m.joint]!r} {unit}, but its <mimic> of '{m.master}' (held at "
                f"{values[m.master]!r}) requires {required!r} {unit}")
    return values, source


def _mimic_refusal(model: pin.Model, free: list[Mimic], path: Path) -> str:
    """Why unlocked mimic joints are refused, with a ``locked_joints`` that would do."""
    example: dict[str, float] = {}
    for m in free:
        master = model.getJointId(m.master)
        lower = float(model.lowerPositionLimit[model.joints[master].idx_q])
        upper = float(model.upperPositionLimit[model.joints[master].idx_q])
        middle = 0.5 * (lower + upper) if math.isfinite(lower + upper) else 0.0
        example.setdefault(m.master, middle)
        example[m.joint] = m.multiplier * example[m.master] + m.offset
    text = ", ".join(f"{name}: {value:.6g}" for name, value in example.items())
    return (f"URDF file {path} has <mimic> joints: {'; '.join(m.describe() for m in free)}. "
            "hybridtask's dynamics treat every joint as independent, so a mimic joint would "
            "move on its own and drift from its master: lock the pair (or the master; its mimic "
            f"joints follow), e.g. robot.locked_joints: {{{text}}}")


def lock_joints(model: pin.Model, text: str, locked: Mapping[str, float], path: Path,
                where: Where) -> tuple[pin.Model, dict[str, float]]:
    """The model with the locked joints held, and every joint held with its value [rad, m]
    (the locked ones and the ``<mimic>`` joints they place), in the URDF's order.

    ``where(key)`` locates a field: "urdf", "locked_joints", or a joint's name or value (keys
    :func:`~hybridtask.taskfile.spec.locked_name_key`, ``locked_value_key``). Without locked
    and mimic joints: ``model`` itself.
    """
    _check_requested(model, locked, where)
    mimics = mimic_joints(text, path, where("urdf"))
    values, source = _mimic_values(model, locked, mimics, path, where)
    free = [m for m in mimics if m.joint not in values]
    if free:
        raise RobotModelError(where("locked_joints") if locked else where("urdf"),
                              _mimic_refusal(model, free, path))
    if not values:
        return model, {}
    for name, value in values.items():
        joint_id = model.getJointId(name)
        joint = model.joints[joint_id]
        if joint.nq != 1 or joint.nv != 1:  # a mimic of a locked joint (those are checked)
            raise RobotModelError(
                where(value_key(source[name])), f"joint '{name}', placed by its <mimic> and "
                f"{source[name]}, is a {joint.shortname()} joint; only revolute and prismatic "
                "joints can be locked")
        idx = joint.idx_q
        lower, upper = float(model.lowerPositionLimit[idx]), float(model.upperPositionLimit[idx])
        if not lower <= value <= upper:
            unit = _unit(model, joint_id)
            how = "" if source[name] == name else f" (placed by its <mimic> and {source[name]})"
            raise RobotModelError(
                where(value_key(source[name])), f"locked joint '{name}' = {value:g} {unit}"
                f"{how} is outside its limits [{lower:g}, {upper:g}] {unit}")
    if len(values) == model.njoints - 1:
        raise RobotModelError(
            where("locked_joints"), f"every joint of URDF file {path} is locked "
            f"({', '.join(values)}): at least one must move")
    ids = sorted(model.getJointId(name) for name in values)
    q = pin.neutral(model)
    for joint_id in ids:
        q[model.joints[joint_id].idx_q] = values[model.names[joint_id]]
    reduced = pin.buildReducedModel(model, ids, np.asarray(q, dtype=np.float64))
    return reduced, {str(model.names[i]): values[str(model.names[i])] for i in ids}
