"""The robot's dynamic terms (docs/model.md#the-robot) as CasADi SX expressions of (q, q̇).

:func:`symbolic_robot_terms` rebuilds what :meth:`hybridtask.model.robot.RobotModel.terms` gets from
Pinocchio's algorithms — B(q) (CRBA, armature on the diagonal), n(q, q̇) = RNEA(q, q̇, 0) + D q̇,
the ``LOCAL_WORLD_ALIGNED`` Jacobian J of the contact frame C (linear rows first), J̇q̇ = the
*classical* acceleration of C at q̈ = 0, and C's pose — from the *data* of a ``pin.Model`` only
(joint types and axes, joint placements, parents, inertias, gravity, armature and the frame's
placement). No Pinocchio algorithm runs at evaluation time, so the terms can join the rest of a
per-sample computation in one CasADi function (one call, no Python in between).

Everything is computed with 6-D spatial algebra in the world frame W (motion vectors
(v_O, ω) and force vectors (f, m_O) about W's origin, linear part first):

- forward kinematics ⁰Mᵢ = ⁰M_λ(i) · Xtreeᵢ · Xⱼ(qᵢ), with the joint rotation applied
  column-wise so that only the columns it changes cost anything;
- joint motion subspaces in W: revolute Sᵢ = (pᵢ × ωᵢ, ωᵢ), prismatic Sᵢ = (aᵢ, 0);
- B by the composite-rigid-body algorithm in W: Icᵢ = Σ_subtree Iₖ (no transforms, inertias
  are added in W), B_jᵢ = Sⱼᵀ Icᵢ Sᵢ for j on i's support;
- n by the recursive Newton–Euler algorithm in W (vᵢ = v_λ + Sᵢq̇ᵢ, aᵢ = a_λ + v_λ × Sᵢq̇ᵢ,
  fᵢ = Iᵢ(aᵢ − g) + vᵢ ×* Iᵢvᵢ, f_λ += fᵢ, τᵢ = Sᵢᵀfᵢ);
- J column i: revolute (ωᵢ × (p_C − pᵢ), ωᵢ), prismatic (aᵢ, 0);
- J̇q̇ = (a_O + ω̇ × p_C + ω × v_C, ω̇) from the spatial acceleration (a_O, ω̇) at q̈ = 0.

Scalars are built by hand (Python floats for constants, SX only where q or q̇ enter), so the
zeros and ones of the model's structure cost no instructions. Entries of the model's rotation
matrices and axes within 1e-15 of 0 or ±1 (e.g. cos(π/2) from a URDF ``rpy``) are snapped to
0 or ±1, and inertia-tensor entries below 1e-15 of the tensor's largest one to 0; that changes
nothing beyond the rounding of Pinocchio's own arithmetic.

:func:`placed_poses_function` gives the poses in W of the links for /tf, with the quaternions
of Eigen's algorithm (:func:`hybridtask.model.se3.quaternion_of`), the task's placement
numbers as inputs too.

:func:`compiled_functions` optionally turns CasADi functions into C, compiles them with gcc
(in parallel) into shared libraries cached under ``~/.cache/hybridtask/`` and loads them with
``ca.external``.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, NamedTuple

import casadi as ca
import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from hybridtask.model.se3 import quaternion_of
from hybridtask.outputs import signals_deferred

__all__ = [
    "SUPPORTED_JOINTS",
    "SymbolicRobotTerms",
    "build_phases",
    "compiled_function",
    "compiled_functions",
    "placed_object_terms",
    "placed_poses_function",
    "placed_robot_function",
    "placement_size",
    "symbolic_robot_function",
    "symbolic_robot_terms",
]

SUPPORTED_JOINTS = (
    "JointModelRX",
    "JointModelRY",
    "JointModelRZ",
    "JointModelRevoluteUnaligned",
    "JointModelPX",
    "JointModelPY",
    "JointModelPZ",
    "JointModelPrismaticUnaligned",
)
"""Pinocchio joint types (``joint.shortname()``) :func:`symbolic_robot_terms` supports."""

_ALIGNED = {"X": 0, "Y": 1, "Z": 2}
_SNAP = 1e-15

# A scalar is a Python float (a constant of the model) or a 1×1 ca.SX (depends on q, q̇).
Scalar = float | ca.SX
Vec3 = tuple[Scalar, Scalar, Scalar]
Mat3 = tuple[Vec3, Vec3, Vec3]  # rows
Spatial = tuple[Vec3, Vec3]  # (linear, angular): a motion or a force vector in W


class SymbolicRobotTerms(NamedTuple):
    """The robot's terms as CasADi expressions of (q, q̇); matrices in W, linear part first."""

    B: ca.SX  # n×n mass matrix (CRBA + armature) [kg·m², kg]
    n: ca.SX  # n, Coriolis/centrifugal + gravity + D q̇ [N·m, N]
    J: ca.SX  # 6×n LOCAL_WORLD_ALIGNED Jacobian of C [m, 1]
    Jdot_qdot: ca.SX  # 6, classical acceleration (r̈, ω̇) of C at q̈ = 0 [m/s², rad/s²]
    position: ca.SX  # 3, position of C in W [m]
    rotation: ca.SX  # 3×3, rotation of C in W


# ----------------------------------------------------------------------------- scalar algebra


def _is(x: Scalar, value: float) -> bool:
    return isinstance(x, float) and x == value


def _mul(a: Scalar, b: Scalar) -> Scalar:
    if _is(a, 0.0) or _is(b, 0.0):
        return 0.0
    if _is(a, 1.0):
        return b
    if _is(b, 1.0):
        return a
    if _is(a, -1.0):
        return -b
    if _is(b, -1.0):
        return -a
    return a * b


def _add(a: Scalar, b: Scalar) -> Scalar:
    if _is(a, 0.0):
        return b
    if _is(b, 0.0):
        return a
    return a + b


def _sub(a: Scalar, b: Scalar) -> Scalar:
    if _is(b, 0.0):
        return a
    if _is(a, 0.0):
        return -b
    return a - b


def _dot(u: Sequence[Scalar], v: Sequence[Scalar]) -> Scalar:
    total: Scalar = 0.0
    for x, y in zip(u, v, strict=True):
        total = _add(total, _mul(x, y))
    return total


def _vadd(u: Vec3, v: Vec3) -> Vec3:
    return (_add(u[0], v[0]), _add(u[1], v[1]), _add(u[2], v[2]))


def _vsub(u: Vec3, v: Vec3) -> Vec3:
    return (_sub(u[0], v[0]), _sub(u[1], v[1]), _sub(u[2], v[2]))


def _vscale(u: Vec3, k: Scalar) -> Vec3:
    return (_mul(u[0], k), _mul(u[1], k), _mul(u[2], k))


def _cross(u: Vec3, v: Vec3) -> Vec3:
    return (
        _sub(_mul(u[1], v[2]), _mul(u[2], v[1])),
        _sub(_mul(u[2], v[0]), _mul(u[0], v[2])),
        _sub(_mul(u[0], v[1]), _mul(u[1], v[0])),
    )


def _matvec(R: Mat3, v: Vec3) -> Vec3:
    return (_dot(R[0], v), _dot(R[1], v), _dot(R[2], v))


def _columns(R: Mat3) -> Mat3:
    return ((R[0][0], R[1][0], R[2][0]), (R[0][1], R[1][1], R[2][1]), (R[0][2], R[1][2], R[2][2]))


def _matmul(A: Mat3, B: Mat3) -> Mat3:
    Bc = _columns(B)
    return (
        (_dot(A[0], Bc[0]), _dot(A[0], Bc[1]), _dot(A[0], Bc[2])),
        (_dot(A[1], Bc[0]), _dot(A[1], Bc[1]), _dot(A[1], Bc[2])),
        (_dot(A[2], Bc[0]), _dot(A[2], Bc[1]), _dot(A[2], Bc[2])),
    )


def _sadd(u: Spatial, v: Spatial) -> Spatial:
    return (_vadd(u[0], v[0]), _vadd(u[1], v[1]))


def _sscale(u: Spatial, k: Scalar) -> Spatial:
    return (_vscale(u[0], k), _vscale(u[1], k))


def _sdot(u: Spatial, f: Spatial) -> Scalar:
    return _add(_dot(u[0], f[0]), _dot(u[1], f[1]))


def _motion_cross(v: Spatial, u: Spatial) -> Spatial:
    """v × u for motion vectors: (ω × u_lin + v_lin × u_ang, ω × u_ang)."""
    return (_vadd(_cross(v[1], u[0]), _cross(v[0], u[1])), _cross(v[1], u[1]))


def _force_cross(v: Spatial, f: Spatial) -> Spatial:
    """v ×* f for a motion v and a force f: (ω × f_lin, ω × f_ang + v_lin × f_lin)."""
    return (_cross(v[1], f[0]), _vadd(_cross(v[1], f[1]), _cross(v[0], f[0])))


_ZERO3: Vec3 = (0.0, 0.0, 0.0)
_ZERO6: Spatial = (_ZERO3, _ZERO3)
_EYE3: Mat3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


@dataclass(frozen=True, slots=True)
class _Inertia:
    """A spatial inertia about W's origin: mass, first moment h = m c, rotational inertia Ī_O."""

    mass: float
    h: Vec3
    I: Mat3  # symmetric (the same objects above and below the diagonal)

    def __add__(self, other: _Inertia) -> _Inertia:
        I = tuple(
            tuple(_add(a, b) for a, b in zip(ra, rb, strict=True))
            for ra, rb in zip(self.I, other.I, strict=True)
        )
        return _Inertia(self.mass + other.mass, _vadd(self.h, other.h), I)  # type: ignore[arg-type]

    def apply(self, v: Spatial) -> Spatial:
        """The momentum I v = (m v_O − h × ω, Ī_O ω + h × v_O) of the motion v = (v_O, ω)."""
        lin = _vsub(_vscale(v[0], self.mass), _cross(self.h, v[1]))
        ang = _vadd(_matvec(self.I, v[1]), _cross(self.h, v[0]))
        return (lin, ang)


# ----------------------------------------------------------------------------- the model's data


def _snap(x: float) -> float:
    x = float(x)
    for target in (0.0, 1.0, -1.0):
        if abs(x - target) <= _SNAP:
            return target
    return x


def _vec3(x: ArrayLike, snap: bool = False) -> Vec3:
    a = np.asarray(x, dtype=np.float64).reshape(3)
    f = _snap if snap else float
    return (f(a[0]), f(a[1]), f(a[2]))


def _mat3(x: ArrayLike, snap: bool = False) -> Mat3:
    a = np.asarray(x, dtype=np.float64).reshape(3, 3)
    return (_vec3(a[0], snap), _vec3(a[1], snap), _vec3(a[2], snap))


@dataclass(frozen=True, slots=True)
class _Joint:
    name: str
    kind: Literal["R", "P"]
    aligned: int | None  # 0, 1, 2 for an x, y, z axis; None for an unaligned one
    axis: Vec3  # in the joint's frame
    parent: int
    idx_q: int
    idx_v: int
    rotation: Mat3  # placement of the joint in its parent joint's frame
    translation: Vec3
    mass: float
    com: Vec3  # in the joint's frame [m]
    inertia: Mat3  # about the centre of mass, in the joint's frame [kg·m²]


def _joint_axis(joint: object, name: str) -> Vec3:
    concrete = joint.extract() if hasattr(joint, "extract") else joint  # type: ignore[attr-defined]
    axis = getattr(concrete, "axis", None)
    if axis is None:
        raise ValueError(f"joint '{name}': cannot read the axis of {joint.shortname()}")  # type: ignore[attr-defined]
    a = np.asarray(axis, dtype=np.float64).reshape(3)
    norm = float(np.linalg.norm(a))
    if not norm > 0.0 or not np.isfinite(norm):
        raise ValueError(f"joint '{name}' has a degenerate axis {a.tolist()}")
    return _vec3(a / norm if abs(norm - 1.0) > 1e-15 else a, snap=True)


def _joints(model: pin.Model) -> list[_Joint]:
    """The data of the model's joints 1..njoints−1 (entry k of the result is joint k + 1)."""
    out: list[_Joint] = []
    for i in range(1, model.njoints):
        joint = model.joints[i]
        name = str(model.names[i])
        kind_name = str(joint.shortname())
        if kind_name not in SUPPORTED_JOINTS or joint.nq != 1 or joint.nv != 1:
            raise ValueError(
                f"joint '{name}' is a {kind_name} joint; supported: {', '.join(SUPPORTED_JOINTS)}"
            )
        kind: Literal["R", "P"] = "P" if kind_name.startswith("JointModelP") else "R"
        suffix = kind_name[-1]
        if kind_name.endswith("Unaligned"):
            aligned = None
            axis = _joint_axis(joint, name)
        else:
            aligned = _ALIGNED[suffix]
            axis = tuple(1.0 if k == aligned else 0.0 for k in range(3))  # type: ignore[assignment]
        placement = model.jointPlacements[i]
        inertia = model.inertias[i]
        I = np.asarray(inertia.inertia, dtype=np.float64)
        scale = float(np.max(np.abs(I))) if I.size else 0.0
        I = np.where(np.abs(I) <= _SNAP * scale, 0.0, I)
        I = 0.5 * (I + I.T)
        out.append(
            _Joint(
                name=name,
                kind=kind,
                aligned=aligned,
                axis=axis,
                parent=int(model.parents[i]),
                idx_q=int(joint.idx_q),
                idx_v=int(joint.idx_v),
                rotation=_mat3(placement.rotation, snap=True),
                translation=_vec3(placement.translation),
                mass=float(inertia.mass),
                com=_vec3(inertia.lever),
                inertia=_mat3(I),
            )
        )
    return out


# ----------------------------------------------------------------------------- kinematics


def _rotate_by_joint(A: Mat3, joint: _Joint, c: ca.SX, s: ca.SX) -> Mat3:
    """A · R(axis, q) for R the joint's rotation (c = cos q, s = sin q)."""
    if joint.aligned is not None:
        k = joint.aligned
        i, j = (k + 1) % 3, (k + 2) % 3
        cols = list(_columns(A))
        Ai, Aj = cols[i], cols[j]
        cols[i] = _vadd(_vscale(Ai, c), _vscale(Aj, s))
        cols[j] = _vsub(_vscale(Aj, c), _vscale(Ai, s))
        return _columns((cols[0], cols[1], cols[2]))
    # Rodrigues: R = c I + s [a]× + (1 − c) a aᵀ, then A R.
    x, y, z = joint.axis
    t = 1.0 - c
    skew: Mat3 = ((0.0, -z, y), (z, 0.0, -x), (-y, x, 0.0))
    R = tuple(
        tuple(
            _add(
                _add(c if r == col else 0.0, _mul(s, skew[r][col])),
                _mul(t, joint.axis[r] * joint.axis[col]),
            )
            for col in range(3)
        )
        for r in range(3)
    )
    return _matmul(A, R)  # type: ignore[arg-type]


@dataclass(frozen=True, slots=True)
class _Kinematics:
    rotation: list[Mat3]  # ⁰Rᵢ, index 0 = universe
    position: list[Vec3]  # ⁰pᵢ (joint origin)
    S: list[Spatial]  # motion subspace of joint i in W (index 0 unused)


def _kinematics(joints: list[_Joint], q: ca.SX) -> _Kinematics:
    rotation: list[Mat3] = [_EYE3]
    position: list[Vec3] = [_ZERO3]
    S: list[Spatial] = [_ZERO6]
    for joint in joints:
        Rp, pp = rotation[joint.parent], position[joint.parent]
        A = _matmul(Rp, joint.rotation)  # ⁰R_λ · Xtree's rotation
        origin = _vadd(_matvec(Rp, joint.translation), pp)
        axis = _matvec(A, joint.axis)  # the axis in W (the joint's own rotation keeps it)
        qi = q[joint.idx_q]
        if joint.kind == "R":
            R = _rotate_by_joint(A, joint, ca.cos(qi), ca.sin(qi))
            p = origin
            Si: Spatial = (_cross(origin, axis), axis)
        else:
            R = A
            p = _vadd(origin, _vscale(axis, qi))
            Si = (axis, _ZERO3)
        rotation.append(R)
        position.append(p)
        S.append(Si)
    return _Kinematics(rotation, position, S)


def _body_inertias(joints: list[_Joint], kin: _Kinematics) -> list[_Inertia]:
    """Each body's spatial inertia about W's origin, in W (index 0: the universe, unused)."""
    out = [_Inertia(0.0, _ZERO3, ((0.0,) * 3,) * 3)]  # type: ignore[arg-type]
    for i, joint in enumerate(joints, start=1):
        R, p, m = kin.rotation[i], kin.position[i], joint.mass
        RI = _matmul(R, joint.inertia)
        # ⁰I_c = R I_c Rᵀ, symmetric: the upper triangle once (row b of R = column b of Rᵀ).
        Ic: list[list[Scalar]] = [
            [_dot(RI[a], R[b]) if a <= b else 0.0 for b in range(3)] for a in range(3)
        ]
        if m != 0.0:
            c = _vadd(_matvec(R, joint.com), p)
            h = _vscale(c, m)
            # Ī_O = ⁰I_c + m(|c|² 1 − c cᵀ), with h = m c.
            for a in range(3):
                others = [k for k in range(3) if k != a]
                Ic[a][a] = _add(Ic[a][a], _dot([h[k] for k in others], [c[k] for k in others]))
                for b in range(a + 1, 3):
                    Ic[a][b] = _sub(Ic[a][b], _mul(h[a], c[b]))
        else:
            h = _ZERO3
        for a in range(3):
            for b in range(a):
                Ic[a][b] = Ic[b][a]
        I: Mat3 = tuple(tuple(row) for row in Ic)  # type: ignore[assignment]
        out.append(_Inertia(m, h, I))
    return out


def _velocities_accelerations(
    joints: list[_Joint], kin: _Kinematics, qdot: Sequence[Scalar], qddot: Sequence[Scalar]
) -> tuple[list[Spatial], list[Spatial]]:
    """Spatial velocities vᵢ and accelerations aᵢ (no gravity) of every body, in W."""
    v: list[Spatial] = [_ZERO6]
    a: list[Spatial] = [_ZERO6]
    for i, joint in enumerate(joints, start=1):
        vp, ap = v[joint.parent], a[joint.parent]
        Sq = _sscale(kin.S[i], qdot[joint.idx_v])
        v.append(_sadd(vp, Sq))
        a.append(_sadd(_sadd(ap, _sscale(kin.S[i], qddot[joint.idx_v])), _motion_cross(vp, Sq)))
    return v, a


def _rnea_torques(
    joints: list[_Joint],
    kin: _Kinematics,
    inertias: list[_Inertia],
    v: list[Spatial],
    a: list[Spatial],
    a_gravity: Spatial,
) -> list[Scalar]:
    """τ of the Newton–Euler backward pass with body accelerations aᵢ + a_gravity."""
    f: list[Spatial] = [_ZERO6]
    for i in range(1, len(joints) + 1):
        ai = _sadd(a[i], a_gravity)
        fi = _sadd(inertias[i].apply(ai), _force_cross(v[i], inertias[i].apply(v[i])))
        f.append(fi)
    tau: list[Scalar] = [0.0] * len(joints)
    for i in range(len(joints), 0, -1):
        joint = joints[i - 1]
        tau[joint.idx_v] = _sdot(kin.S[i], f[i])
        if joint.parent > 0:
            f[joint.parent] = _sadd(f[joint.parent], f[i])
    return tau


def _support(joints: list[_Joint], i: int) -> list[int]:
    """Joint i and its ancestors (1-based joint ids), from i to the root."""
    out = []
    while i > 0:
        out.append(i)
        i = joints[i - 1].parent
    return out


def _mass_matrix_crba(
    joints: list[_Joint], kin: _Kinematics, inertias: list[_Inertia], nv: int
) -> list[list[Scalar]]:
    composite = list(inertias)
    for i in range(len(joints), 0, -1):
        parent = joints[i - 1].parent
        if parent > 0:
            composite[parent] = composite[parent] + composite[i]
    B: list[list[Scalar]] = [[0.0] * nv for _ in range(nv)]
    for i in range(1, len(joints) + 1):
        F = composite[i].apply(kin.S[i])
        vi = joints[i - 1].idx_v
        for j in _support(joints, i):
            vj = joints[j - 1].idx_v
            B[vi][vj] = B[vj][vi] = _sdot(kin.S[j], F)
    return B


def _mass_matrix_rnea(
    joints: list[_Joint], kin: _Kinematics, inertias: list[_Inertia], nv: int
) -> list[list[Scalar]]:
    B: list[list[Scalar]] = []
    zeros = [0.0] * nv
    for k in range(nv):
        unit = [1.0 if j == k else 0.0 for j in range(nv)]
        v, a = _velocities_accelerations(joints, kin, zeros, unit)
        B.append(_rnea_torques(joints, kin, inertias, v, a, _ZERO6))  # column k (B symmetric)
    return [[B[j][i] for j in range(nv)] for i in range(nv)]


def _sx_matrix(rows: Sequence[Sequence[Scalar]]) -> ca.SX:
    return ca.vertcat(*[ca.horzcat(*[ca.SX(x) for x in row]) for row in rows])


def _sx_vector(values: Sequence[Scalar]) -> ca.SX:
    return ca.vertcat(*[ca.SX(x) for x in values])


# ----------------------------------------------------------------------------- public API


def symbolic_robot_terms(
    model: pin.Model,
    frame_id: int,
    damping: ArrayLike,
    q: ca.SX,
    qdot: ca.SX,
    *,
    mass_matrix: Literal["crba", "rnea"] = "crba",
    gravity: Vec3 | None = None,
    tool: tuple[Mat3, Vec3] | None = None,
) -> SymbolicRobotTerms:
    """B, n, J, J̇q̇ and the pose of frame ``frame_id`` as SX expressions of (q, q̇).

    Equal (to rounding) to :meth:`hybridtask.model.robot.RobotModel.terms` for the same model:
    B = CRBA + ``model.armature`` on the diagonal, n = nonLinearEffects (with
    ``model.gravity``) + D q̇, J the ``LOCAL_WORLD_ALIGNED`` frame Jacobian (linear rows first),
    J̇q̇ the classical acceleration of the frame at q̈ = 0 in W.

    Args:
        model: a Pinocchio model whose joints are all revolute or prismatic
            (:data:`SUPPORTED_JOINTS`); only its data is read.
        frame_id: index of the contact frame in ``model.frames``.
        damping: joint viscous damping D, one number or nv [N·m·s/rad, N·s/m].
        q: nq×1 SX of joint positions [rad, m].
        qdot: nv×1 SX of joint velocities [rad/s, m/s].
        mass_matrix: ``"crba"`` (composite rigid bodies, the default and the smaller
            expression) or ``"rnea"`` (nv Newton–Euler passes with q̇ = 0, q̈ = eₖ, no gravity).
        gravity: the gravity vector [m/s²] instead of ``model.gravity`` (e.g. symbolic).
        tool: (rotation, translation) of a further offset of the frame (e.g. symbolic).

    Raises:
        ValueError: an unsupported joint (named), a bad frame index or wrong sizes.
    """
    joints = _joints(model)
    nq, nv = int(model.nq), int(model.nv)
    if q.shape != (nq, 1) or qdot.shape != (nv, 1):
        raise ValueError(f"q must be {nq}×1 and qdot {nv}×1, got {q.shape} and {qdot.shape}")
    if not 0 <= frame_id < len(model.frames):
        raise ValueError(f"frame index {frame_id} out of range (model has {len(model.frames)})")
    D = np.asarray(damping, dtype=np.float64).reshape(-1)
    if D.size == 1:
        D = np.full(nv, float(D[0]))
    if D.shape != (nv,):
        raise ValueError(f"damping must have 1 or nv = {nv} values, got {D.size}")
    armature = np.asarray(model.armature, dtype=np.float64).reshape(-1)
    if armature.shape != (nv,):
        raise ValueError(f"model.armature must have nv = {nv} values, got {armature.size}")
    if mass_matrix not in ("crba", "rnea"):
        raise ValueError(f"mass_matrix must be 'crba' or 'rnea', got {mass_matrix!r}")

    kin = _kinematics(joints, q)
    inertias = _body_inertias(joints, kin)
    qd: list[Scalar] = [qdot[k] for k in range(nv)]

    # B
    build = _mass_matrix_crba if mass_matrix == "crba" else _mass_matrix_rnea
    B = build(joints, kin, inertias, nv)
    for k in range(nv):
        B[k][k] = _add(B[k][k], float(armature[k]))

    # n = RNEA(q, q̇, 0) + D q̇
    v, a = _velocities_accelerations(joints, kin, qd, [0.0] * nv)
    g = _vec3(model.gravity.linear) if gravity is None else gravity
    a_gravity: Spatial = (_vscale(g, -1.0), _vscale(_vec3(model.gravity.angular), -1.0))
    tau = _rnea_torques(joints, kin, inertias, v, a, a_gravity)
    n_terms = [_add(tau[k], _mul(float(D[k]), qd[k])) for k in range(nv)]

    # Contact frame: pose, J, J̇q̇
    frame = model.frames[frame_id]
    j = int(frame.parentJoint)
    Rj, pj = kin.rotation[j], kin.position[j]
    R_f, p_f = _mat3(frame.placement.rotation, snap=True), _vec3(frame.placement.translation)
    if tool is not None:
        p_f = _vadd(p_f, _matvec(R_f, tool[1]))
        R_f = _matmul(R_f, tool[0])
    R_C = _matmul(Rj, R_f)
    p_C = _vadd(_matvec(Rj, p_f), pj)
    columns: list[Spatial] = [_ZERO6] * nv
    for i in _support(joints, j):
        lin, ang = kin.S[i]
        if joints[i - 1].kind == "R":
            columns[joints[i - 1].idx_v] = (_cross(ang, _vsub(p_C, kin.position[i])), ang)
        else:
            columns[joints[i - 1].idx_v] = (lin, ang)
    J_rows = [[columns[k][r // 3][r % 3] for k in range(nv)] for r in range(6)]
    (v_O, w), (a_O, w_dot) = v[j], a[j]
    v_C = _vadd(v_O, _cross(w, p_C))
    r_ddot = _vadd(_vadd(a_O, _cross(w_dot, p_C)), _cross(w, v_C))

    return SymbolicRobotTerms(
        B=_sx_matrix(B),
        n=_sx_vector(n_terms),
        J=_sx_matrix(J_rows),
        Jdot_qdot=_sx_vector([*r_ddot, *w_dot]),
        position=_sx_vector(p_C),
        rotation=_sx_matrix(R_C),
    )


def symbolic_robot_function(
    model: pin.Model,
    frame_id: int,
    damping: ArrayLike,
    *,
    name: str = "robot_terms",
    cse: bool = True,
) -> ca.Function:
    """A CasADi function (q, qdot) → (B, n, J, Jdot_qdot, position, rotation).

    ``cse`` asks CasADi to merge common subexpressions when it builds the function.
    """
    q = ca.SX.sym("q", int(model.nq))
    qdot = ca.SX.sym("qdot", int(model.nv))
    terms = symbolic_robot_terms(model, frame_id, damping, q, qdot)
    return ca.Function(
        name,
        [q, qdot],
        list(terms),
        ["q", "qdot"],
        list(SymbolicRobotTerms._fields),
        {"cse": cse},
    )


def _rpy(r: ca.SX) -> Mat3:
    """R = Rz(yaw) Ry(pitch) Rx(roll) of r = (roll, pitch, yaw) [rad], as Pinocchio's rpy."""
    cr, sr, cp, sp, cy, sy = (ca.cos(r[0]), ca.sin(r[0]), ca.cos(r[1]), ca.sin(r[1]),
                              ca.cos(r[2]), ca.sin(r[2]))
    return ((cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
            (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
            (-sp, cp * sr, cp * cr))


def placement_size(nv: int) -> int:
    """Entries of the placement input of :func:`placed_robot_function` for nv joints."""
    return 12 + 2 * nv


def placed_robot_function(model: pin.Model, frame_id: int, *, name: str = "robot_terms",
                          cse: bool = True) -> ca.Function:
    """(q, q̇, r) → (B, n, J, J̇q̇, position, rotation), the numbers of a task as inputs.

    r = (base xyz [m], base rpy [rad], tool xyz [m], tool rpy [rad], damping D (nv)
    [N·m·s/rad], armature (nv) [kg·m²]): the robot's base placement in W, the offset of the
    contact frame from ``frame_id``, and the joint constants. ``model`` is the robot as its
    URDF places it (base at the origin, no tool, no armature): its structure and inertias are
    the only constants, so robots that differ in those numbers share one function (and its
    compiled code). The terms are computed in the base frame, with gravity rotated into it,
    then rotated and moved into W.
    """
    nv = int(model.nv)
    if np.any(np.asarray(model.armature) != 0.0):
        raise ValueError("the model's armature must be 0: it is an input here")
    q, qdot = ca.SX.sym("q", int(model.nq)), ca.SX.sym("qdot", nv)
    r = ca.SX.sym("placement", placement_size(nv))
    R_b = _rpy(r[3:6])
    g_W = _vec3(model.gravity.linear)
    g_B: Vec3 = _matvec(_columns(R_b), g_W)  # R_bᵀ g: the rows of R_bᵀ are R_b's columns
    tool = (_rpy(r[9:12]), (r[6], r[7], r[8]))
    local = symbolic_robot_terms(model, frame_id, 0.0, q, qdot, gravity=g_B, tool=tool)
    D, armature = r[12:12 + nv], r[12 + nv:12 + 2 * nv]
    R = _sx_matrix(R_b)
    R6 = ca.diagcat(R, R)
    outputs = [local.B + ca.diag(armature), local.n + D * qdot, ca.mtimes(R6, local.J),
               ca.mtimes(R6, local.Jdot_qdot), r[0:3] + ca.mtimes(R, local.position),
               ca.mtimes(R, local.rotation)]
    return ca.Function(name, [q, qdot, r], outputs, ["q", "qdot", "placement"],
                       list(SymbolicRobotTerms._fields), {"cse": cse})


def placed_object_terms(model: pin.Model, frame_id: int, q: ca.SX, qdot: ca.SX,
                        placement: ca.SX) -> tuple[SymbolicRobotTerms, ca.SX]:
    """The terms of :func:`symbolic_robot_terms` (no damping) of a model placed in W, and its
    potential energy P(q) = −Σᵢ mᵢ g·cᵢ [J] in W (Pinocchio's ``computePotentialEnergy``).

    ``placement`` = (base xyz [m], base rpy [rad], tool xyz [m], tool rpy [rad]), 12 entries
    (SX, e.g. inputs): as in :func:`placed_robot_function`, the terms are computed in the base
    frame with gravity rotated into it, then rotated and moved into W.
    """
    R_b = _rpy(placement[3:6])
    g_W = _vec3(model.gravity.linear)
    g_B: Vec3 = _matvec(_columns(R_b), g_W)  # R_bᵀ g
    tool = (_rpy(placement[9:12]), (placement[6], placement[7], placement[8]))
    local = symbolic_robot_terms(model, frame_id, 0.0, q, qdot, gravity=g_B, tool=tool)
    joints = _joints(model)
    kin = _kinematics(joints, q)
    potential: Scalar = 0.0
    mass = 0.0
    for i, joint in enumerate(joints, start=1):
        if joint.mass != 0.0:
            c = _vadd(_matvec(kin.rotation[i], joint.com), kin.position[i])
            potential = _sub(potential, _mul(joint.mass, _dot(g_B, c)))
            mass += joint.mass
    p_b = (placement[0], placement[1], placement[2])
    potential = _sub(potential, _mul(mass, _dot(g_W, p_b)))  # the base's height
    R = _sx_matrix(R_b)
    R6 = ca.diagcat(R, R)
    terms = SymbolicRobotTerms(local.B, local.n, ca.mtimes(R6, local.J),
                               ca.mtimes(R6, local.Jdot_qdot),
                               placement[0:3] + ca.mtimes(R, local.position),
                               ca.mtimes(R, local.rotation))
    return terms, ca.SX(potential)


def placed_poses_function(model: pin.Model, frame_ids: Sequence[int], frame_id: int, *,
                          name: str = "link_poses", cse: bool = True) -> ca.Function:
    """(q [rad, m], r) → (position 3×L [m], quaternion 4×L (x, y, z, w)) in W of the frames
    ``frame_ids`` of ``model`` and, last, of the contact frame C = frame ``frame_id`` · tool.

    r is the input ``placement`` of :func:`placed_robot_function` (base and tool placement;
    damping and armature are not used) and ``model`` the robot as its URDF places it: as
    there, the numbers of a task are inputs, never constants. The quaternions are those of
    :func:`quaternion_of`.
    """
    nv = int(model.nv)
    frames = [*frame_ids, frame_id]
    if not all(0 <= f < len(model.frames) for f in frames):
        raise ValueError(f"frame indices {frames} out of range (model has {len(model.frames)})")
    q = ca.SX.sym("q", int(model.nq))
    r = ca.SX.sym("placement", placement_size(nv))
    kin = _kinematics(_joints(model), q)
    R_b, p_b = _sx_matrix(_rpy(r[3:6])), r[0:3]
    tool = (_rpy(r[9:12]), (r[6], r[7], r[8]))
    # Each frame in its joint's frame, then in W: [R p] = [R_b p_b] [R_j p_j] [R_f p_f].
    R_j, p_j, R_f, p_f = [], [], [], []
    for index, f in enumerate(frames):
        frame = model.frames[f]
        j = int(frame.parentJoint)
        R, p = _mat3(frame.placement.rotation, snap=True), _vec3(frame.placement.translation)
        if index == len(frames) - 1:  # C: the tool offset from its frame
            p = _vadd(p, _matvec(R, tool[1]))
            R = _matmul(R, tool[0])
        R_j.append(_sx_matrix(kin.rotation[j]))
        p_j.append(_sx_vector(kin.position[j]))
        R_f.append(_sx_matrix(R))
        p_f.append(_sx_vector(p))
    R_jf = ca.horzcat(*[ca.mtimes(a, b) for a, b in zip(R_j, R_f, strict=True)])
    rotations = ca.mtimes(R_b, R_jf)  # 3×3L
    local = ca.horzcat(*[ca.mtimes(a, b) + c for a, b, c in zip(R_j, p_f, p_j, strict=True)])
    positions = ca.repmat(p_b, 1, len(frames)) + ca.mtimes(R_b, local)
    return ca.Function(name, [q, r], [positions, quaternion_of(rotations)],
                       ["q", "placement"], ["position", "quaternion"], {"cse": cse})


def joint_transforms_function(model: pin.Model, edges: Sequence[tuple[int, int, int]], *,
                              name: str = "joint_transforms", cse: bool = True) -> ca.Function:
    """q [rad, m] → (position 3×K [m], quaternion 4×K (x, y, z, w)) of the child link in the
    parent link of each edge ``(joint id, parent frame id, child frame id)`` of ``model``:
    f_P⁻¹ · X_j · M_j(q_j) · f_C, the joint's placement X_j and motion M_j between the links'
    placements f_P, f_C in their joints' frames (the /tf tree,
    :mod:`hybridtask.model.frame_tree`). The quaternions are those of :func:`quaternion_of`.
    """
    q = ca.SX.sym("q", int(model.nq))
    joints = _joints(model)
    rotations, positions = [], []
    for j, parent, child in edges:
        joint = joints[j - 1]
        f_P, f_C = model.frames[parent].placement, model.frames[child].placement
        R_Pt = _columns(_mat3(f_P.rotation, snap=True))  # f_P's rotation transposed
        A = _matmul(R_Pt, joint.rotation)
        p = _matvec(R_Pt, _vsub(joint.translation, _vec3(f_P.translation)))
        qi = q[joint.idx_q]
        if joint.kind == "R":
            R = _rotate_by_joint(A, joint, ca.cos(qi), ca.sin(qi))
        else:
            R = A
            p = _vadd(p, _vscale(_matvec(A, joint.axis), qi))
        rotations.append(_sx_matrix(_matmul(R, _mat3(f_C.rotation, snap=True))))
        positions.append(_sx_vector(_vadd(_matvec(R, _vec3(f_C.translation)), p)))
    return ca.Function(name, [q], [ca.horzcat(*positions), quaternion_of(ca.horzcat(*rotations))],
                       ["q"], ["position", "quaternion"], {"cse": cse})


# ----------------------------------------------------------------------------- C code generation

# -O1, not -O2: gcc spends most of its time allocating registers in the long straight-line
# code CasADi writes; -O1 builds the fused sample kernels of the built-in tasks in 25 % less
# CPU time and they run as fast (benchmarks/bench_startup.py --cold measures both).
_CFLAGS = ("-O1", "-shared", "-fPIC")
# A gcc run longer than this is stuck, not slow: the largest kernel of the built-in tasks
# (crank_free_knob_arm7's RK4 step) compiles in a few seconds.
MAX_GCC_SECONDS = 600.0

Phase = Callable[[str], None]
_phase: ContextVar[Phase | None] = ContextVar("hybridtask_build_phase", default=None)


@contextmanager
def build_phases(callback: Phase) -> Iterator[None]:
    """In the block, :func:`compiled_functions` tells ``callback`` what it is doing:
    ``"generating code"``, then ``"compiling with gcc"`` when a library is not cached."""
    token = _phase.set(callback)
    try:
        yield
    finally:
        _phase.reset(token)


def _report(phase: str) -> None:
    callback = _phase.get()
    if callback is not None:
        callback(phase)


def _cache_dir() -> Path:
    root = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(root) / "hybridtask"


def _jobs() -> int:
    """How many gcc may run at once: one per core this process may use."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


@dataclass(frozen=True, slots=True)
class _Build:
    """A function, its generated C source and the cache entry that source names."""

    fn: ca.Function
    source: str
    library: Path


def _generate(fn: ca.Function, folder: Path) -> _Build:
    """C source of ``fn``; the library is named by a SHA-256 of the source, the compiler
    flags and CasADi's version, so a different model never finds a wrong binary."""
    name = fn.name()
    generator = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    generator.add(fn)
    source = generator.dump()
    key = hashlib.sha256(
        "\0".join((source, " ".join(_CFLAGS), ca.CasadiMeta.version())).encode("utf-8")
    ).hexdigest()[:24]
    return _Build(fn, source, folder / f"{name}_{key}.so")


def _gcc_all(gcc: str, builds: Sequence[_Build], folder: Path) -> dict[Path, str]:
    """Compile the builds, :func:`_jobs` at a time, each library renamed into ``folder`` when
    it is complete (atomic: concurrent builders agree on the content); why each failed."""
    folder.mkdir(parents=True, exist_ok=True)
    failed: dict[Path, str] = {}
    running: list[tuple[subprocess.Popen[bytes], _Build, Path, Path]] = []
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        try:
            for i, build in enumerate(builds):
                c_file, so_file, log = (Path(tmp) / f"{i}.{ext}" for ext in ("c", "so", "log"))
                c_file.write_text(build.source, encoding="utf-8")
                # a gcc and its entry in `running` come into being together: an interrupt
                # cannot leave a gcc that the cleanup below does not know
                with log.open("wb") as stderr, signals_deferred():  # a file: gcc never blocks
                    process = subprocess.Popen([gcc, *_CFLAGS, str(c_file), "-o", str(so_file)],
                                               stdin=subprocess.DEVNULL,
                                               stdout=subprocess.DEVNULL, stderr=stderr)
                    running.append((process, build, so_file, log))
                if len(running) >= _jobs():
                    _wait_first(running, folder, failed)
            while running:
                _wait_first(running, folder, failed)
        finally:
            for process, *_ in running:  # interrupted: no gcc outlives the call
                process.kill()
                process.wait()
    return failed


def _wait_first(running: list[tuple[subprocess.Popen[bytes], _Build, Path, Path]],
                folder: Path, failed: dict[Path, str]) -> None:
    """Wait for the oldest gcc still running; install its library or record why it failed."""
    process, build, so_file, log = running[0]
    try:
        code = process.wait(timeout=MAX_GCC_SECONDS)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
        failed[build.library] = f"gcc took more than {MAX_GCC_SECONDS:g} s"
    else:
        if code == 0:
            os.replace(so_file, build.library)
        else:
            failed[build.library] = log.read_text(errors="replace") or f"gcc exit code {code}"
    running.pop(0)


def compiled_function(fn: ca.Function, *, cache_dir: str | Path | None = None) -> ca.Function:
    """``fn`` as compiled C, loaded with ``ca.external``: see :func:`compiled_functions`."""
    return compiled_functions([fn], cache_dir=cache_dir)[0]


def compiled_functions(fns: Sequence[ca.Function], *, cache_dir: str | Path | None = None
                       ) -> list[ca.Function]:
    """Each function as compiled C (gcc ``-O1 -shared -fPIC``), loaded with ``ca.external``.

    The generated C source fully determines the library, so the library is cached under
    ``~/.cache/hybridtask/`` (or ``cache_dir``) by a SHA-256 of the source, the compiler flags and
    CasADi's version: the same model compiles once. The libraries not cached are compiled in
    parallel, one gcc per core. Without gcc, or for a function whose compiling fails (with a
    warning), the function itself is returned (CasADi's virtual machine evaluates it).
    """
    gcc = shutil.which("gcc")
    if gcc is None:
        return list(fns)
    folder = Path(cache_dir) if cache_dir is not None else _cache_dir()
    _report("generating code")
    builds = [_generate(fn, folder) for fn in fns]
    failed = _compile_missing(gcc, [b for b in builds if not b.library.is_file()], folder)
    out = []
    for build in builds:
        if build.library in failed:
            out.append(_fallback(build, f"compiling with gcc failed: {failed[build.library]}"))
            continue
        try:
            out.append(ca.external(build.fn.name(), str(build.library)))
        except RuntimeError:  # e.g. a damaged cache entry: rebuild it once
            out.append(_rebuilt(gcc, build, folder))
    return out


def _compile_missing(gcc: str, builds: list[_Build], folder: Path) -> dict[Path, str]:
    """:func:`_gcc_all` for the builds not cached; a cache folder that cannot be written is a
    failure of every build, not an error."""
    if not builds:
        return {}
    _report("compiling with gcc")
    try:
        return _gcc_all(gcc, builds, folder)
    except OSError as e:
        return {b.library: str(e) for b in builds}


def _rebuilt(gcc: str, build: _Build, folder: Path) -> ca.Function:
    """The function from a fresh build of its library, which failed to load."""
    try:
        build.library.unlink(missing_ok=True)
    except OSError as e:
        return _fallback(build, f"loading {build.library} failed and it cannot be removed: {e}")
    failed = _compile_missing(gcc, [build], folder)
    if build.library in failed:
        return _fallback(build, f"compiling with gcc failed: {failed[build.library]}")
    try:
        return ca.external(build.fn.name(), str(build.library))
    except RuntimeError as e:
        return _fallback(build, f"loading {build.library} failed: {e}")


def _fallback(build: _Build, why: str) -> ca.Function:
    """The uncompiled function, with a warning saying why."""
    warnings.warn(f"{build.fn.name()}: {why}; evaluated by CasADi's virtual machine instead",
                  RuntimeWarning, stacklevel=3)
    return build.fn
