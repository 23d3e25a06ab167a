"""An environment from an articulated object's URDF (docs/model.md#an-environment-from-a-urdf).

Pinocchio reads the object; :func:`hybridtask.model.robot_terms.placed_object_terms` gives, as
CasADi expressions of the dynamic coordinates s_D and their rates (the other movable joints
held at their locked values), the pose of the contact frame C in W, the joint-space inertia
and the nonlinear effects c + g, and the potential energy. From them (14b):

    B_E(s_D) = M_DD,     n_E = (c + g)_D + D ṡ_D + f ṡ_D/√(ṡ_D² + ε²) − φ

D the joints' viscous damping, f their Coulomb friction smoothed by ε, φ the task's extra
forces. The object's numbers (placement, offset of C, locked values, damping, friction, ε) are
entries of the parameter input p, never constants of the generated code.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from typing import NamedTuple

import casadi as ca
import numpy as np
import pinocchio as pin

from hybridtask.errors import TaskFileError
from hybridtask.inputs import read_input
from hybridtask.model.robot import _check_urdf_model, _check_urdf_text
from hybridtask.model.robot_terms import placed_object_terms
from hybridtask.taskfile.expressions import evaluate_constant
from hybridtask.taskfile.spec import Expr, ObjectSpec
from hybridtask.taskfile.urdf_object import MAX_OBJECT_BYTES

__all__ = ["ObjectModel", "ObjectTerms"]

_UNBOUNDED = "1e9"  # the limits given to a continuous joint, read as revolute (unused)


class ObjectTerms(NamedTuple):
    """The object's terms as CasADi expressions of (s_D, ṡ_D, numbers), in W."""

    position: ca.SX  # 3, C's origin [m]
    rotation: ca.SX  # 3×3, C's rotation (before the hand's free rotations)
    B_E: ca.SX  # d×d [kg·m², kg]
    n_E: ca.SX  # d, without the extra forces φ [N·m, N]
    kinetic: ca.SX  # K_E = ½ṡ_DᵀB_Eṡ_D [J]
    potential: ca.SX  # P_E [J]
    dissipated: ca.SX  # d, D ṡ_D + f ṡ_D/√(ṡ_D² + ε²): the generalized forces that dissipate
    J: ca.SX  # 6×d, Pinocchio's LOCAL_WORLD_ALIGNED Jacobian of C in s_D (for checks)


def _as_revolute(text: str) -> str:
    """The URDF with every continuous joint made revolute (Pinocchio reads a continuous joint
    as (cos, sin), nq = 2; the object's limits are never used)."""
    root = ET.fromstring(text)
    changed = False
    for joint in root.findall("joint"):
        if joint.get("type") == "continuous":
            joint.set("type", "revolute")
            for old in joint.findall("limit"):
                joint.remove(old)
            ET.SubElement(joint, "limit", effort="0", velocity="0", lower=f"-{_UNBOUNDED}",
                          upper=_UNBOUNDED)
            changed = True
    return ET.tostring(root, encoding="unicode") if changed else text


class ObjectModel:
    """The object of ``spec`` loaded by Pinocchio, with its numbers evaluated.

    Args:
        spec: the environment's object.
        names_D: the dynamic coordinates, in order (the keys of ``spec.joints``).
        parameters: the task's parameters (the numbers are expressions of them).
    """

    def __init__(self, spec: ObjectSpec, names_D: tuple[str, ...],
                 parameters: Mapping[str, float]) -> None:
        self.spec = spec
        where = spec.location
        text = read_input(spec.urdf, what="URDF file", limit=MAX_OBJECT_BYTES,
                          location=where).decode("utf-8")
        _check_urdf_text(text, spec.urdf, where)
        try:
            model = pin.buildModelFromXML(_as_revolute(text))
        except Exception as e:  # Pinocchio raises ValueError/RuntimeError/... on bad URDF
            raise TaskFileError(where, f"cannot parse URDF file {spec.urdf}: {e}") from e
        _check_urdf_model(model, spec.urdf, where)
        self.model = model
        self.frame_id = int(model.getFrameId(spec.frame))
        joint_index = {str(model.names[i]): i for i in range(1, model.njoints)}
        self.q_index = tuple(int(model.joints[joint_index[spec.joints[n]]].idx_q)
                             for n in names_D)
        self.locked_index = tuple(int(model.joints[joint_index[j]].idx_q) for j in spec.locked)
        labels: list[tuple[str, Expr]] = []
        for group, (xyz, rpy) in (("placement", spec.placement), ("offset", spec.offset)):
            labels += [(f"{group}.xyz[{i}]", x) for i, x in enumerate(xyz)]
            labels += [(f"{group}.rpy[{i}]", x) for i, x in enumerate(rpy)]
        labels += [(f"locked.{j}", x) for j, x in spec.locked.items()]
        zero = Expr("0", where)
        labels += [(f"dynamic.{n}.damping", spec.damping.get(n, zero)) for n in names_D]
        # friction only where there is some: its smoothing costs instructions
        self.friction_index = tuple(i for i, n in enumerate(names_D) if n in spec.friction)
        labels += [(f"dynamic.{names_D[i]}.friction", spec.friction[names_D[i]])
                   for i in self.friction_index]
        if self.friction_index:
            labels.append(("friction_velocity", spec.friction_velocity))
        values = []
        for label, expr in labels:
            value = evaluate_constant(expr, parameters)
            if not math.isfinite(value):
                raise TaskFileError(expr.location, f"environment.{label} is {value}: expected a "
                                    "finite number")
            if label.endswith(("damping", "friction")) and value < 0.0:
                raise TaskFileError(expr.location, f"environment.{label} is {value:g}: expected "
                                    "a number >= 0")
            if label == "friction_velocity" and not value > 0.0:
                raise TaskFileError(expr.location, f"environment.friction_velocity is "
                                    f"{value:g}: expected a number > 0 [rad/s, m/s]")
            values.append(value)
        self.number_labels = tuple(label for label, _ in labels)
        self.values = np.array(values, dtype=float)

    def terms(self, s_D: ca.SX, sdot_D: ca.SX, numbers: ca.SX) -> ObjectTerms:
        """The terms at s_D, ṡ_D; ``numbers`` (SX) stands for :attr:`values`."""
        d, nq = len(self.q_index), int(self.model.nq)
        L = len(self.locked_index)
        q = [ca.SX(0.0)] * nq
        qdot = [ca.SX(0.0)] * nq
        for i, at in enumerate(self.q_index):
            q[at], qdot[at] = s_D[i], sdot_D[i]
        for j, at in enumerate(self.locked_index):
            q[at] = numbers[12 + j]
        damping = numbers[12 + L:12 + L + d]
        dissipated = damping * sdot_D
        if self.friction_index:
            n_f = len(self.friction_index)
            friction, epsilon = numbers[12 + L + d:12 + L + d + n_f], numbers[12 + L + d + n_f]
            for k, i in enumerate(self.friction_index):
                dissipated[i] += friction[k] * sdot_D[i] / ca.sqrt(sdot_D[i] ** 2 + epsilon**2)
        terms, potential = placed_object_terms(self.model, self.frame_id, ca.vertcat(*q),
                                               ca.vertcat(*qdot), numbers[0:12])
        index = list(self.q_index)
        B = terms.B[index, index]
        return ObjectTerms(
            position=terms.position,
            rotation=terms.rotation,
            B_E=B,
            n_E=terms.n[index] + dissipated,
            kinetic=0.5 * ca.dot(sdot_D, ca.mtimes(B, sdot_D)),
            potential=potential,
            dissipated=dissipated,
            J=terms.J[:, index],
        )
