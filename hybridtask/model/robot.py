"""The robot side of the contact (docs/model.md#the-robot): a URDF through Pinocchio.

:class:`RobotModel` loads a URDF, places its base in the world frame W, adds the contact frame
C (a URDF frame plus a fixed tool offset) and evaluates the terms of the robot dynamics (14a)

    B(q) q̈ + n(q, q̇) = u − Jᵀ(q) F,    n = Coriolis/centrifugal + gravity + D q̇,

with J the ``LOCAL_WORLD_ALIGNED`` frame Jacobian of C (linear rows first) and J̇q̇ the
*classical* acceleration of C at q̈ = 0. Its inverse kinematics k(q) = Γ(s₀) on the full 6-D
pose is :mod:`hybridtask.model.inverse_kinematics`.

Only revolute and prismatic joints (nq = nv = 1 each) are supported.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from hybridtask.errors import Location, RobotModelError, UnknownNameError
from hybridtask.inputs import read_input
from hybridtask.model.buffered import BufferedFunction
from hybridtask.model.frame_tree import FrameTree, frame_tree
from hybridtask.model.inverse_kinematics import (
    IKReport,
    IKResult,
    gauss_newton,
    levenberg_marquardt,
    multi_start,
    pose_error,
)
from hybridtask.model.locked import lock_joints
from hybridtask.model.robot_terms import (
    compiled_function,
    joint_transforms_function,
    placed_poses_function,
)
from hybridtask.taskfile.expressions import evaluate_constant
from hybridtask.taskfile.spec import RobotSpec, Transform

__all__ = [
    "CONTACT_FRAME",
    "MAX_PLACEMENT_M",
    "MAX_URDF_BYTES",
    "MAX_URDF_JOINTS",
    "IKReport",
    "IKResult",
    "RobotModel",
    "RobotTerms",
    "transform_to_se3",
]

MAX_URDF_BYTES = 8 << 20  # a robot description with inline geometry stays far below
# Real robots, humanoids with hands included, have fewer than 100 joints (a <transmission>
# names its joint once more); Pinocchio needs 2 GB for a chain of 3,000 and crashes at 5,000.
MAX_URDF_JOINTS = 256
# Largest distance of a joint, a frame or a centre of mass from its parent [m]: far beyond any
# robot, and small enough that products of lengths and masses keep their precision.
MAX_PLACEMENT_M = 1e3
# Smallest principal moment of a body accepted, relative to its largest: a negative one within
# rounding of the inertia's sums and rotations is zero, anything below is not an inertia.
_INERTIA_TOLERANCE = 1e-9
# Smallest eigenvalue of B(q) accepted, relative to its largest: arms are near 1e-5; a joint
# that moves nothing gives 0 to rounding (~1e-17), and every later solve with B would fail.
_MASS_MATRIX_TOLERANCE = 1e-12

_JOINT_TAG = re.compile(r"<joint[\s/>]")
_DOCTYPE = re.compile(r"<!(DOCTYPE|ENTITY)")
_INERTIAL = re.compile(r"<inertial\b.*?</inertial>", re.DOTALL)
_ATTRIBUTE = re.compile(r"([\w:]+)\s*=\s*([\"'])(.*?)\2", re.DOTALL)

CONTACT_FRAME = "hybridtask_contact"
"""Name of the operational frame added to the Pinocchio model for the contact frame C."""

_IDENTITY = Transform()
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_LOCAL = pin.ReferenceFrame.LOCAL

# Keys under which a task-file loader may record the location of each robot field.
_FIELD_KEYS: dict[str, tuple[str, ...]] = {
    "urdf": ("urdf",),
    "frame": ("frame",),
    "tool": ("tool",),
    "base": ("base",),
    "seed": ("seed",),
    "damping": ("damping",),
    "effort_limit": ("effort_limit", "limits.effort", "limits"),
    "velocity_limit": ("velocity_limit", "limits.velocity", "limits"),
    "position_lower": ("position_lower", "limits.position_lower", "limits.lower", "limits"),
    "position_upper": ("position_upper", "limits.position_upper", "limits.upper", "limits"),
}


def transform_to_se3(transform: Transform) -> pin.SE3:
    """The placement of a :class:`Transform`: translation [m], R = Rz(yaw) Ry(pitch) Rx(roll)."""
    rotation = pin.rpy.rpyToMatrix(*(float(a) for a in transform.rpy))
    return pin.SE3(rotation, np.array(transform.xyz, dtype=np.float64))


@dataclass(frozen=True, slots=True)
class RobotTerms:
    """The robot's dynamic and kinematic terms at one state (q, q̇), all in W.

    Attributes:
        B: mass matrix B(q), n×n symmetric positive definite [kg·m², kg].
        n: Coriolis/centrifugal + gravity + joint damping D q̇, length n [N·m, N].
        J: 6×n ``LOCAL_WORLD_ALIGNED`` Jacobian of C, linear rows first [m, 1].
        Jdot_qdot: J̇q̇ = classical acceleration (r̈, ω̇) of C at q̈ = 0 [m/s², rad/s²].
        pose: placement k(q) of C in W.
    """

    B: NDArray[np.float64]
    n: NDArray[np.float64]
    J: NDArray[np.float64]
    Jdot_qdot: NDArray[np.float64]
    pose: pin.SE3


def _readonly(array: NDArray[np.float64]) -> NDArray[np.float64]:
    array = np.array(array, dtype=np.float64)
    array.setflags(write=False)
    return array


def _check_urdf_text(text: str, path: Path, location: Location | None) -> None:
    """Refuse, before Pinocchio parses it, a URDF with a DTD or more than MAX_URDF_JOINTS joints.

    A URDF never needs a document type declaration; refusing it rules out entity expansion.
    The ``<joint`` tags are counted on the text (transmissions included), so a chain too long
    for Pinocchio never reaches it.
    """
    doctype = _DOCTYPE.search(text)
    if doctype is not None:
        line = text.count("\n", 0, doctype.start()) + 1
        raise RobotModelError(
            location, f"URDF file {path}, line {line}: a <!{doctype.group(1)} declaration is "
            "refused (a URDF needs no DTD, and entities could expand without bound): remove it")
    joints = sum(1 for _ in _JOINT_TAG.finditer(text))
    if joints > MAX_URDF_JOINTS:
        raise RobotModelError(
            location, f"URDF file {path} has {joints:,} <joint> elements; at most "
            f"{MAX_URDF_JOINTS} are accepted (robot arms have fewer than 100)")
    for block in _INERTIAL.finditer(text):
        for attribute in _ATTRIBUTE.finditer(block.group()):
            if not _finite_numbers(attribute.group(3)):
                line = text.count("\n", 0, block.start() + attribute.start()) + 1
                raise RobotModelError(
                    location, f"URDF file {path}, line {line}: <inertial> attribute "
                    f"{attribute.group(1)}={attribute.group(3)!r} is not a list of finite "
                    "numbers (the URDF parser would drop the link's inertial and make it "
                    "massless)")


def _finite_numbers(value: str) -> bool:
    """Whether ``value`` is one or more finite numbers separated by spaces."""
    try:
        numbers = [float(x) for x in value.split()]
    except ValueError:
        return False
    return bool(numbers) and all(math.isfinite(x) for x in numbers)


def _body_links(model: pin.Model, joint_id: int) -> str:
    """The URDF links whose inertias make up the body of ``joint_id`` (fixed joints fuse them)."""
    names = [f.name for f in model.frames
             if f.type == pin.FrameType.BODY and f.parentJoint == joint_id]
    what = "link" if len(names) == 1 else "links"
    body = "the base" if joint_id == 0 else f"joint '{model.names[joint_id]}'"
    return f"{what} {', '.join(repr(n) for n in names) or '(none)'} (moved by {body})"


def _placement_problem(placement: pin.SE3) -> str | None:
    """Why a URDF origin cannot be used: non-finite, or farther than MAX_PLACEMENT_M [m]."""
    if not np.all(np.isfinite(placement.homogeneous)):
        return f"origin xyz {placement.translation.tolist()} is not finite"
    distance = math.hypot(*placement.translation)
    if distance > MAX_PLACEMENT_M:
        return (f"origin xyz {placement.translation.tolist()} is {distance:.4g} m away; at most "
                f"{MAX_PLACEMENT_M:g} m is accepted")
    return None


def _inertia_problem(inertia: pin.Inertia) -> str | None:
    """Why a body's inertia is not physical: mass finite and >= 0 [kg], centre of mass within
    MAX_PLACEMENT_M [m], rotational inertia about it finite and positive semi-definite [kg·m²].
    """
    mass = float(inertia.mass)
    if not (math.isfinite(mass) and mass >= 0.0):
        return f"mass {mass:g} kg; expected a finite mass >= 0"
    lever = np.asarray(inertia.lever, dtype=np.float64)
    if not np.all(np.isfinite(lever)) or math.hypot(*lever) > MAX_PLACEMENT_M:
        return (f"centre of mass at {lever.tolist()}; expected finite and within "
                f"{MAX_PLACEMENT_M:g} m")
    rotational = np.asarray(inertia.inertia, dtype=np.float64)  # symmetric by construction
    if not np.all(np.isfinite(rotational)):
        return "inertia with non-finite entries"
    moments = np.linalg.eigvalsh(rotational)
    if moments[0] < -_INERTIA_TOLERANCE * max(abs(float(moments[-1])), abs(float(moments[0]))):
        return (f"inertia with principal moments {moments.tolist()} kg·m²; expected a positive "
                "semi-definite inertia (every principal moment >= 0)")
    return None


def _check_urdf_model(model: pin.Model, path: Path, location: Location | None) -> None:
    """Every origin, joint axis and body inertia Pinocchio read from the URDF is physical."""
    for joint_id in range(1, model.njoints):
        name = model.names[joint_id]
        problem = _placement_problem(model.jointPlacements[joint_id])
        if problem is not None:
            raise RobotModelError(location, f"joint '{name}' of URDF file {path}: {problem}")
        axis = getattr(model.joints[joint_id].extract(), "axis", None)  # unaligned joints
        if axis is not None and not abs(float(np.linalg.norm(axis)) - 1.0) < 1e-9:
            raise RobotModelError(
                location, f"joint '{name}' of URDF file {path}: axis "
                f"{np.asarray(axis).tolist()} is not a direction; expected a nonzero, finite "
                "axis xyz")
    for frame in model.frames:
        problem = _placement_problem(frame.placement)
        if problem is not None:
            raise RobotModelError(location, f"frame '{frame.name}' of URDF file {path}: {problem}")
    for joint_id in range(model.njoints):
        problem = _inertia_problem(model.inertias[joint_id])
        if problem is not None:
            raise RobotModelError(
                location, f"{_body_links(model, joint_id)} of URDF file {path}: {problem}")


def _check_mass_matrix(model: pin.Model, q: NDArray[np.float64], joint_names: tuple[str, ...],
                       path: Path, location: Location | None) -> None:
    """B(q) (14a), armature included, is finite and positive definite at the seed q [rad, m]."""
    M = pin.crba(model, model.createData(), q)
    B = np.triu(M) + np.triu(M, 1).T
    if not np.all(np.isfinite(B)):
        raise RobotModelError(location, f"the mass matrix B(q) of URDF file {path} is not "
                              "finite at the IK seed: check the links' masses and inertias")
    eigenvalues = np.linalg.eigvalsh(B)
    scale = _MASS_MATRIX_TOLERANCE * float(eigenvalues[-1])
    if eigenvalues[0] > scale:
        return
    idle = [joint_names[i] for i in np.flatnonzero(np.diag(B) <= scale)]
    which = (f"{'joint' if len(idle) == 1 else 'joints'} {', '.join(idle)} "
             f"{'moves' if len(idle) == 1 else 'move'} no mass or inertia" if idle
             else "the joints' motions are not independent")
    raise RobotModelError(
        location, f"the mass matrix B(q) of URDF file {path} is singular at the IK seed "
        f"(smallest eigenvalue {eigenvalues[0]:.3g}): {which}; give the links they move an "
        "<inertial>, or set robot.armature")


class RobotModel:
    """A robot arm from a URDF with its contact frame C, evaluated by Pinocchio.

    Build it with :meth:`from_spec` (from a task file's ``robot`` section) or
    :meth:`from_urdf`. The model keeps one ``pin.Data``; every method returns fresh arrays.
    Not thread-safe (share nothing between threads, or build one model per thread).
    """

    __slots__ = (
        "_base",
        "_damping",
        "_data",
        "_effort",
        "_frame_id",
        "_frame_name",
        "_joint_names",
        "_links",
        "_locked",
        "_lower",
        "_model",
        "_n",
        "_parent_frame_id",
        "_placement",
        "_pose_blocks",
        "_poses",
        "_seed",
        "_tool",
        "_transforms",
        "_tree",
        "_unplaced",
        "_upper",
        "_upper_mask",
        "_urdf_path",
        "_urdf_text",
        "_velocity",
        "_zeros",
    )

    _base: pin.SE3
    _damping: NDArray[np.float64]
    _data: pin.Data
    _effort: NDArray[np.float64]
    _frame_id: int
    _frame_name: str
    _joint_names: tuple[str, ...]
    _locked: dict[str, float]
    _lower: NDArray[np.float64]
    _model: pin.Model
    _n: int
    _parent_frame_id: int
    _placement: NDArray[np.float64]
    _pose_blocks: dict[tuple[str, int], BufferedFunction]
    _poses: ca.Function | None
    _transforms: ca.Function | None
    _tree: FrameTree
    _seed: NDArray[np.float64]
    _tool: pin.SE3
    _upper: NDArray[np.float64]
    _unplaced: pin.Model
    _upper_mask: NDArray[np.bool_]
    _urdf_path: Path
    _urdf_text: str
    _velocity: NDArray[np.float64]
    _zeros: NDArray[np.float64]
    _links: tuple[tuple[str, int], ...]

    def __init__(self) -> None:
        raise TypeError("use RobotModel.from_spec(...) or RobotModel.from_urdf(...)")

    # ------------------------------------------------------------------ construction

    @classmethod
    def from_spec(cls, spec: RobotSpec, parameters: Mapping[str, float] | None = None
                  ) -> RobotModel:
        """The robot a task file's ``robot`` section describes (paths as given in ``spec``);
        the values of ``locked_joints`` are expressions of the task's ``parameters``."""

        def where(name: str) -> Location | None:
            for key in _FIELD_KEYS.get(name, (name,)):
                if key in spec.field_locations:
                    return spec.field_locations[key]
            return spec.location

        return cls._build(
            Path(spec.urdf),
            spec.frame,
            tool=spec.tool,
            base=spec.base,
            damping=spec.damping,
            armature=spec.armature,
            effort_limit=spec.effort_limit,
            velocity_limit=spec.velocity_limit,
            position_lower=spec.position_lower,
            position_upper=spec.position_upper,
            seed=spec.seed,
            locked_joints={name: evaluate_constant(value, parameters or {})
                           for name, value in spec.locked_joints.items()},
            where=where,
        )

    @classmethod
    def from_urdf(
        cls,
        path: str | Path,
        frame: str,
        tool: Transform = _IDENTITY,
        base: Transform = _IDENTITY,
        damping: ArrayLike | float | None = None,
        armature: ArrayLike | float | None = None,
        effort_limit: ArrayLike | None = None,
        velocity_limit: ArrayLike | None = None,
        position_lower: ArrayLike | None = None,
        position_upper: ArrayLike | None = None,
        seed: ArrayLike | None = None,
        locked_joints: Mapping[str, float] | None = None,
    ) -> RobotModel:
        """Load ``path`` with contact frame C = ``frame`` · ``tool`` and the base at ``base``.

        Args:
            path: URDF file.
            frame: name of a URDF frame (link, joint or fixed frame) C is attached to.
            tool: fixed offset of C from ``frame`` [m, rad].
            base: placement of the robot's root in W [m, rad].
            damping: joint viscous damping D, one number or n [N·m·s/rad]; default: URDF's.
            armature: reflected rotor inertia added to B's diagonal, one number or n [kg·m²];
                default 0 (URDF has no such field).
            effort_limit: overrides of the URDF's effort limits, n [N·m, N].
            velocity_limit: overrides of the URDF's velocity limits, n [rad/s, m/s].
            position_lower: overrides of the URDF's lower position limits, n [rad, m].
            position_upper: overrides of the URDF's upper position limits, n [rad, m].
            seed: IK seed, n [rad, m]; default: the middle of the joint range.
            locked_joints: joints held at these values [rad, m]; n and every vector above
                count the other joints only (see :mod:`hybridtask.model.locked`).
        """
        return cls._build(
            Path(path),
            frame,
            tool=tool,
            base=base,
            damping=damping,
            armature=armature,
            effort_limit=effort_limit,
            velocity_limit=velocity_limit,
            position_lower=position_lower,
            position_upper=position_upper,
            seed=seed,
            locked_joints=locked_joints,
            where=lambda _name: None,
        )

    @classmethod
    def _build(
        cls,
        path: Path,
        frame: str,
        *,
        tool: Transform,
        base: Transform,
        damping: ArrayLike | float | None,
        armature: ArrayLike | float | None,
        effort_limit: ArrayLike | None,
        velocity_limit: ArrayLike | None,
        position_lower: ArrayLike | None,
        position_upper: ArrayLike | None,
        seed: ArrayLike | None,
        locked_joints: Mapping[str, float] | None,
        where: Callable[[str], Location | None],
    ) -> RobotModel:
        raw = read_input(path, what="URDF file", limit=MAX_URDF_BYTES, location=where("urdf"),
                         error=RobotModelError)
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as e:
            raise RobotModelError(where("urdf"), f"the URDF {path} is not valid UTF-8") from e
        _check_urdf_text(text, path, where("urdf"))
        try:
            model = pin.buildModelFromXML(text)
        except Exception as e:  # Pinocchio raises ValueError/RuntimeError/... on bad URDF
            raise RobotModelError(where("urdf"), f"cannot parse URDF file {path}: {e}") from e
        _check_urdf_model(model, path, where("urdf"))
        model, locked = lock_joints(model, text, locked_joints or {}, path, where)

        for joint_id in range(1, model.njoints):
            joint = model.joints[joint_id]
            if joint.nq != 1 or joint.nv != 1:
                raise RobotModelError(
                    where("urdf"),
                    f"joint '{model.names[joint_id]}' of {path} is a {joint.shortname()} joint "
                    f"(nq={joint.nq}, nv={joint.nv}); only revolute and prismatic joints "
                    '(nq = nv = 1) are supported: use type="revolute" with limits instead of '
                    '"continuous", and no floating base',
                )
        n = model.nv
        if n == 0:
            raise RobotModelError(where("urdf"), f"URDF file {path} has no movable joints")
        joint_names = tuple(model.names[1:])

        if not model.existFrame(frame):
            names = [f.name for f in model.frames if f.name != "universe"]
            raise UnknownNameError(where("frame"), "frame", frame, dict.fromkeys(names))
        parent_frame_id = model.getFrameId(frame)
        unplaced = pin.Model(model)  # as the URDF places it: the compiled terms' constants

        # Base placement: every joint and frame attached to the universe moves with it.
        base_se3 = transform_to_se3(base)
        for joint_id in range(1, model.njoints):
            if model.parents[joint_id] == 0:
                model.jointPlacements[joint_id] = base_se3 * model.jointPlacements[joint_id]
        for frame_id in range(1, len(model.frames)):
            f = model.frames[frame_id]
            if f.parentJoint == 0:
                f.placement = base_se3 * f.placement
                model.frames[frame_id] = f
        model.inertias[0] = model.inertias[0].se3Action(base_se3)

        # Contact frame C = frame · tool.
        parent = model.frames[parent_frame_id]
        tool_se3 = transform_to_se3(tool)
        contact = pin.Frame(
            CONTACT_FRAME,
            parent.parentJoint,
            parent_frame_id,
            parent.placement * tool_se3,
            pin.FrameType.OP_FRAME,
        )
        frame_id = model.addFrame(contact, False)

        def vector(name: str, value: ArrayLike | None, default: NDArray[np.float64]) -> NDArray:
            if value is None:
                return np.array(default, dtype=np.float64)
            array = np.asarray(value, dtype=np.float64)
            if name in ("damping", "armature") and (array.ndim == 0 or array.shape == (1,)):
                array = np.full(n, float(array.reshape(-1)[0]))
            if array.shape != (n,):
                held = f"; locked: {', '.join(locked)}" if locked else ""
                raise RobotModelError(
                    where(name),
                    f"{name} has {array.size} values, expected n = {n} "
                    f"(joints {', '.join(joint_names)}{held})",
                )
            if not np.all(np.isfinite(array)) and name not in ("position_lower", "position_upper"):
                raise RobotModelError(where(name), f"{name} must be finite, got {array.tolist()}")
            return array

        lower = vector("position_lower", position_lower, model.lowerPositionLimit)
        upper = vector("position_upper", position_upper, model.upperPositionLimit)
        velocity = vector("velocity_limit", velocity_limit, model.velocityLimit)
        effort = vector("effort_limit", effort_limit, model.effortLimit)
        damp = vector("damping", damping, model.damping)
        arm = vector("armature", armature, model.armature)
        for name, array in (("velocity_limit", velocity), ("effort_limit", effort)):
            bad = [joint_names[i] for i in np.flatnonzero(~(array > 0.0))]
            if bad:
                raise RobotModelError(
                    where(name), f"{name} must be positive; not so for joints {', '.join(bad)}"
                )
        for name, array in (("damping", damp), ("armature", arm)):
            bad = [joint_names[i] for i in np.flatnonzero(array < 0.0)]
            if bad:
                raise RobotModelError(
                    where(name), f"{name} must be >= 0; not so for joints {', '.join(bad)}"
                )
        bad = [joint_names[i] for i in np.flatnonzero(~(lower <= upper))]
        if bad:
            raise RobotModelError(
                where("position_lower"),
                f"lower position limit above the upper one for joints {', '.join(bad)}",
            )
        model.lowerPositionLimit = lower.copy()
        model.upperPositionLimit = upper.copy()
        model.velocityLimit = velocity.copy()
        model.effortLimit = effort.copy()
        model.damping = damp.copy()  # bookkeeping only: Pinocchio's algorithms ignore it
        model.armature = arm.copy()  # CRBA adds it to the mass matrix's diagonal

        mid = np.where(
            np.isfinite(lower) & np.isfinite(upper),
            0.5 * (lower + upper),
            np.clip(0.0, lower, upper),
        )
        q_seed = vector("seed", seed, mid)
        outside = [joint_names[i] for i in np.flatnonzero((q_seed < lower) | (q_seed > upper))]
        if outside:
            raise RobotModelError(
                where("seed"), f"seed is outside the joint limits for joints {', '.join(outside)}"
            )

        _check_mass_matrix(model, q_seed, joint_names, path, where("urdf"))

        self = object.__new__(cls)
        self._model = model
        self._data = model.createData()
        self._n = n
        self._joint_names = joint_names
        self._locked = locked
        self._frame_id = frame_id
        self._frame_name = frame
        self._tool = tool_se3
        self._base = base_se3
        unplaced.armature = np.zeros(n)
        self._unplaced = unplaced
        self._parent_frame_id = parent_frame_id
        self._placement = _readonly(np.concatenate(
            [np.asarray(x, dtype=np.float64) for x in (base.xyz, base.rpy, tool.xyz, tool.rpy)]
            + [damp, arm]))
        self._lower = _readonly(lower)
        self._upper = _readonly(upper)
        self._velocity = _readonly(velocity)
        self._effort = _readonly(effort)
        self._damping = _readonly(damp)
        self._seed = _readonly(q_seed)
        self._urdf_path = path
        self._urdf_text = text
        self._zeros = np.zeros(n)
        self._links = tuple((f.name, i) for i, f in enumerate(model.frames)
                            if f.type == pin.FrameType.BODY or i == frame_id)  # C last
        self._poses = None
        self._transforms = None
        try:
            self._tree = frame_tree(model, text, frame, frame_id)
        except ValueError as e:  # text Pinocchio reads but XML cannot: not even its root
            raise RobotModelError(where("urdf"), f"URDF file {path}: {e}; its joints (for "
                                  "/tf) cannot be read") from e
        self._pose_blocks = {}
        self._upper_mask = np.triu(np.ones((n, n), dtype=bool))
        return self

    # ------------------------------------------------------------------ properties

    @property
    def n(self) -> int:
        """Number of joints (nq = nv = n)."""
        return self._n

    @property
    def unplaced_model(self) -> pin.Model:
        """The model as the URDF places it (no base placement, no tool, no armature)."""
        return self._unplaced

    @property
    def parent_frame_id(self) -> int:
        """The index of C's parent frame (the task's ``robot.frame``) in the models."""
        return self._parent_frame_id

    @property
    def placement(self) -> NDArray[np.float64]:
        """The numbers of the robot in the task: base xyz [m], rpy [rad], tool xyz [m], rpy
        [rad], damping (n), armature (n): the input ``placement`` of
        :func:`hybridtask.model.robot_terms.placed_robot_function`."""
        return self._placement

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the joints, in the order of q."""
        return self._joint_names

    @property
    def locked_joints(self) -> dict[str, float]:
        """The joints held, with their values [rad, m]: those of ``robot.locked_joints`` and
        the ``<mimic>`` joints they place, in the URDF's order."""
        return dict(self._locked)

    @property
    def link_names(self) -> tuple[str, ...]:
        """Names of the links of :meth:`link_poses_block`, in its order: every body, then C."""
        return tuple(name for name, _ in self._links)

    @property
    def frame_tree(self) -> FrameTree:
        """The URDF's tree of links for /tf and /tf_static (:mod:`hybridtask.model.frame_tree`):
        its moving joints are those of :meth:`joint_transforms_block`."""
        return self._tree

    @property
    def lower(self) -> NDArray[np.float64]:
        """Lower joint position limits [rad, m]."""
        return self._lower

    @property
    def upper(self) -> NDArray[np.float64]:
        """Upper joint position limits [rad, m]."""
        return self._upper

    @property
    def velocity_limit(self) -> NDArray[np.float64]:
        """Joint velocity limits [rad/s, m/s]."""
        return self._velocity

    @property
    def effort_limit(self) -> NDArray[np.float64]:
        """Joint effort (torque/force) limits [N·m, N]."""
        return self._effort

    @property
    def damping(self) -> NDArray[np.float64]:
        """Joint viscous damping D (diagonal) [N·m·s/rad, N·s/m]."""
        return self._damping

    @property
    def seed(self) -> NDArray[np.float64]:
        """Default IK seed: the task's, else the middle of the joint range [rad, m]."""
        return self._seed

    @property
    def model(self) -> pin.Model:
        """The Pinocchio model (base placed, contact frame added). Do not modify."""
        return self._model

    @property
    def frame_id(self) -> int:
        """Pinocchio frame index of the contact frame C."""
        return self._frame_id

    @property
    def tool(self) -> pin.SE3:
        """Fixed placement of C relative to the URDF frame."""
        return self._tool.copy()

    @property
    def base(self) -> pin.SE3:
        """Placement of the robot's root in W."""
        return self._base.copy()

    @property
    def urdf_path(self) -> Path:
        """Path of the URDF file."""
        return self._urdf_path

    @property
    def urdf_text(self) -> str:
        """Text of the URDF file, as loaded."""
        return self._urdf_text

    def __repr__(self) -> str:
        return (
            f"RobotModel({str(self._urdf_path)!r}, frame={self._frame_name!r}, n={self._n}, "
            f"joints={self._joint_names})"
        )

    # ------------------------------------------------------------------ evaluation

    def _vec(self, x: ArrayLike, what: str) -> NDArray[np.float64]:
        array = np.asarray(x, dtype=np.float64)
        if array.shape != (self._n,):
            raise ValueError(f"{what} must have shape ({self._n},), got {array.shape}")
        return array

    def contact_pose(self, q: ArrayLike) -> pin.SE3:
        """k(q): placement of the contact frame C in W [m, rad]."""
        q = self._vec(q, "q")
        pin.forwardKinematics(self._model, self._data, q)
        return pin.updateFramePlacement(self._model, self._data, self._frame_id).copy()

    def terms(self, q: ArrayLike, qdot: ArrayLike) -> RobotTerms:
        """B, n (with D q̇), J, J̇q̇ and k(q) at (q [rad], q̇ [rad/s]); see :class:`RobotTerms`."""
        q = self._vec(q, "q")
        qdot = self._vec(qdot, "qdot")
        model, data, fid = self._model, self._data, self._frame_id
        pin.forwardKinematics(model, data, q, qdot, self._zeros)
        pin.computeJointJacobians(model, data)  # uses data.oMi from the pass above
        J = pin.getFrameJacobian(model, data, fid, _LWA).copy()
        jdot_qdot = pin.getFrameClassicalAcceleration(model, data, fid, _LWA).vector.copy()
        pose = pin.updateFramePlacement(model, data, fid).copy()
        M = pin.crba(model, data, q)  # upper triangle only
        B = np.where(self._upper_mask, M, M.T)  # a fresh symmetric copy
        nle = pin.nonLinearEffects(model, data, q, qdot) + self._damping * qdot
        return RobotTerms(B=B, n=nle, J=J, Jdot_qdot=jdot_qdot, pose=pose)

    def jacobian(self, q: ArrayLike) -> NDArray[np.float64]:
        """J(q): 6×n ``LOCAL_WORLD_ALIGNED`` Jacobian of C, linear rows first [m, 1]."""
        q = self._vec(q, "q")
        pin.computeJointJacobians(self._model, self._data, q)
        return pin.getFrameJacobian(self._model, self._data, self._frame_id, _LWA).copy()

    def mass_matrix(self, q: ArrayLike) -> NDArray[np.float64]:
        """B(q): symmetric n×n joint-space mass matrix [kg·m², kg]."""
        M = pin.crba(self._model, self._data, self._vec(q, "q"))
        return np.where(self._upper_mask, M, M.T)

    def gravity(self, q: ArrayLike) -> NDArray[np.float64]:
        """g(q): generalized gravity torques [N·m, N]."""
        q = self._vec(q, "q")
        return pin.computeGeneralizedGravity(self._model, self._data, q).copy()

    def kinetic_energy(self, q: ArrayLike, qdot: ArrayLike) -> float:
        """Kinetic energy ½ q̇ᵀB(q)q̇ of the robot [J]."""
        q = self._vec(q, "q")
        qdot = self._vec(qdot, "qdot")
        return float(pin.computeKineticEnergy(self._model, self._data, q, qdot))

    def potential_energy(self, q: ArrayLike) -> float:
        """Gravitational potential energy of the robot relative to W's origin [J]."""
        q = self._vec(q, "q")
        return float(pin.computePotentialEnergy(self._model, self._data, q))

    def singular_values(self, q: ArrayLike) -> NDArray[np.float64]:
        """Singular values of J(q), descending [mixed units]."""
        return np.asarray(np.linalg.svd(self.jacobian(q), compute_uv=False), dtype=np.float64)

    def velocity_from_contact(self, q: ArrayLike, v: ArrayLike) -> NDArray[np.float64]:
        """Least-norm q̇ [rad/s] with J(q) q̇ = v (v = (ṙ [m/s], ω [rad/s]) in W)."""
        v = np.asarray(v, dtype=np.float64)
        if v.shape != (6,):
            raise ValueError(f"v must have shape (6,), got {v.shape}")
        qdot, *_ = np.linalg.lstsq(self.jacobian(q), v, rcond=None)
        return np.asarray(qdot, dtype=np.float64)

    def link_poses(self, q: ArrayLike) -> list[tuple[str, list[float], list[float]]]:
        """(name, position [m], quaternion x, y, z, w) of every link and of C at q, for /tf:
        :meth:`link_poses_block` at one sample."""
        positions, quaternions = self.link_poses_block(self._vec(q, "q")[None])
        return [(name, p.tolist(), quat.tolist()) for name, p, quat
                in zip(self.link_names, positions[0], quaternions[0], strict=True)]

    def link_poses_block(self, q: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Positions (N, L, 3) [m] and quaternions (N, L, 4) (x, y, z, w, as
        ``pin.Quaternion(R).coeffs()``) in W of the L links :attr:`link_names` at each row of
        q (N, n) [rad, m], for /tf: one call of compiled code for the block
        (:func:`~hybridtask.model.robot_terms.placed_poses_function` mapped over N).

        Equal to Pinocchio's framesForwardKinematics to rounding (1e-15); where R is within
        rounding of a switch of Eigen's branches (trace 0, two equal largest diagonal entries),
        the quaternion may be Pinocchio's negated: the same rotation."""
        q = np.asarray(q, dtype=np.float64)
        if q.ndim != 2 or q.shape[1] != self._n:
            raise ValueError(f"q must have shape (N, {self._n}), got {q.shape}")
        N, L = len(q), len(self._links)
        if not N:
            return np.zeros((0, L, 3)), np.zeros((0, L, 4))
        out = self._pose_block("link_poses", N)(q.T, self._placement)
        return out[:3 * L * N].reshape(N, L, 3), out[3 * L * N:].reshape(N, L, 4)

    def joint_transforms_block(self, q: ArrayLike
                               ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Positions (N, K, 3) [m] and quaternions (N, K, 4) x, y, z, w of the child link in
        the parent link of the K moving joints (``frame_tree.moving``) at each row of q (N, n)
        [rad, m]: one call of compiled code for the block
        (:func:`~hybridtask.model.robot_terms.joint_transforms_function` mapped over N)."""
        q = np.asarray(q, dtype=np.float64)
        if q.ndim != 2 or q.shape[1] != self._n:
            raise ValueError(f"q must have shape (N, {self._n}), got {q.shape}")
        N, K = len(q), len(self._tree.moving)
        if not N:
            return np.zeros((0, K, 3)), np.zeros((0, K, 4))
        out = self._pose_block("joint_transforms", N)(q.T)
        return out[:3 * K * N].reshape(N, K, 3), out[3 * K * N:].reshape(N, K, 4)

    # Blocks of so many sizes are kept (a run uses one or two: its block and the last one).
    _POSE_BLOCK_SIZES = 4

    def _pose_block(self, kind: str, N: int) -> BufferedFunction:
        """The poses ``kind`` ("link_poses": (q (n×N) column-major, placement) → (positions
        3×L·N, quaternions 4×L·N); "joint_transforms": q → the same of the K moving joints)
        at N samples, the library compiled (or found in the cache) at the first call."""
        block = self._pose_blocks.get((kind, N))
        if block is not None:
            return block
        n, placement = self._n, self._placement.size
        if kind == "link_poses":
            if self._poses is None:
                self._poses = compiled_function(placed_poses_function(
                    self._unplaced, [i for _, i in self._links[:-1]], self._parent_frame_id))
            x = ca.MX.sym("x", n * N + placement)
            mapped = self._poses.map(f"{kind}_block", "serial", N, [1], [])  # placement shared
            position, quaternion = mapped(ca.reshape(x[:n * N], n, N), x[n * N:])
        else:
            if self._transforms is None:
                self._transforms = compiled_function(joint_transforms_function(
                    self._unplaced, self._tree.edges))
            x = ca.MX.sym("x", n * N)
            position, quaternion = self._transforms.map(f"{kind}_block", "serial", N, [], [])(
                ca.reshape(x, n, N))
        block = BufferedFunction(ca.Function(f"{kind}_block", [x], [ca.vertcat(
            ca.vec(position), ca.vec(quaternion))]))
        if len(self._pose_blocks) >= self._POSE_BLOCK_SIZES:
            del self._pose_blocks[next(iter(self._pose_blocks))]
        self._pose_blocks[kind, N] = block
        return block

    def project_to_pose(
        self, q: ArrayLike, target: pin.SE3, *, tol: float = 1e-13, max_iter: int = 6
    ) -> tuple[NDArray[np.float64], float]:
        """The configuration nearest to q with k(q) = target, by Gauss–Newton (least norm).

        Restores the coupling (11) after an integration step moved q slightly off it.
        Returns (q, residual ‖log₆(k(q)⁻¹ target)‖).
        """
        return gauss_newton(self._model, self._data, self._frame_id, self._vec(q, "q"), target,
                            tol=tol, max_iter=max_iter)

    def clip(self, q: ArrayLike) -> NDArray[np.float64]:
        """q clipped into [lower, upper] [rad, m]."""
        return np.clip(self._vec(q, "q"), self._lower, self._upper)

    # ------------------------------------------------------------------ inverse kinematics

    def pose_residual(self, q: ArrayLike, target: pin.SE3) -> float:
        """‖log₆(k(q)⁻¹ target)‖ [mixed: m and rad]."""
        error, _ = pose_error(self._model, self._data, self._frame_id, self._vec(q, "q"), target)
        return float(np.linalg.norm(error))

    def inverse_kinematics(
        self,
        target: pin.SE3,
        seed: ArrayLike | None = None,
        *,
        tol: float = 1e-12,
        max_iter: int = 500,
    ) -> IKResult:
        """Solve k(q) = target from one start by damped least squares on the log-SE(3) error
        (:func:`~hybridtask.model.inverse_kinematics.levenberg_marquardt`); every step is
        clipped into the joint limits. Never raises on an unreachable target: the result says
        ``converged=False`` and gives the residual.

        Args:
            target: desired placement of C in W.
            seed: initial guess [rad, m] (clipped into the limits); default :attr:`seed`.
            tol: residual at which to stop [mixed: m and rad].
            max_iter: maximum number of iterations (accepted or rejected steps).
        """
        q0 = self._vec(self._seed if seed is None else seed, "seed")
        return levenberg_marquardt(self._model, self._data, self._frame_id, target, q0, tol=tol,
                                   max_iter=max_iter)

    def initial_configuration(self, target: pin.SE3, seed: ArrayLike | None = None) -> IKReport:
        """q₀ with k(q₀) = target: the seed first, then other starts, revolute angles wrapped;
        or why the target is out of reach
        (:func:`~hybridtask.model.inverse_kinematics.multi_start`, docs/model.md#initial-state).

        Args:
            target: desired placement of C in W.
            seed: initial guess [rad, m] (clipped into the limits); default :attr:`seed`.
        """
        q0 = self._vec(self._seed if seed is None else seed, "seed")
        return multi_start(self._model, self._data, self._frame_id, target, q0)
