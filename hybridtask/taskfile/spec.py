"""The typed task: what a task file says, after parsing and schema validation (docs/task-format.md).

Expressions stay text here (with their location); :mod:`hybridtask.model.environment` and
:mod:`hybridtask.task` compile them to CasADi once the symbols are known.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from hybridtask.errors import Location

__all__ = [
    "ChecksSpec",
    "ConstraintSpec",
    "CoordinateSpec",
    "EnvironmentSpec",
    "Expr",
    "FeedbackSpec",
    "LagrangianSpec",
    "ObjectSpec",
    "PoseSpec",
    "ProfileSpec",
    "RedundancySpec",
    "RobotSpec",
    "Rotation",
    "ScenePrimitive",
    "SceneScale",
    "SimulateSpec",
    "Task",
    "TaskSection",
    "Transform",
    "locked_name_key",
    "locked_value_key",
]


def locked_name_key(name: str) -> str:
    """Key of the location of a locked joint's name in ``RobotSpec.field_locations``."""
    return f"locked_joints[{name}]"


def locked_value_key(name: str) -> str:
    """Key of the location of a locked joint's value in ``RobotSpec.field_locations``."""
    return f"locked_joints.{name}"


@dataclass(frozen=True)
class Expr:
    """An expression of the task language, as written, and where it was written.

    ``column_offset`` is the column of the expression's first character (a quoted scalar
    starts one column after its mark), so errors can point inside the expression.
    """

    text: str
    location: Location

    def at(self, column_in_text: int) -> Location:
        """Location of the character at ``column_in_text`` (0-based) of the expression."""
        return self.location.shifted(column_in_text)


@dataclass(frozen=True)
class Transform:
    """A fixed placement: translation [m] and roll-pitch-yaw [rad] (R = Rz(y) Ry(p) Rx(r))."""

    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class RobotSpec:
    """The robot: URDF, contact frame C (URDF frame + tool offset), base, IK seed, the joints
    held (``field_locations`` has each one's name and value under :func:`locked_name_key` and
    :func:`locked_value_key`)."""

    urdf: Path
    frame: str
    location: Location
    tool: Transform = Transform()
    base: Transform = Transform()
    seed: tuple[float, ...] | None = None
    damping: tuple[float, ...] | None = None  # joint viscous damping D [N·m·s/rad]
    armature: tuple[float, ...] | None = None  # reflected rotor inertia [kg·m²]
    effort_limit: tuple[float, ...] | None = None  # overrides of the URDF limits
    velocity_limit: tuple[float, ...] | None = None
    position_lower: tuple[float, ...] | None = None
    position_upper: tuple[float, ...] | None = None
    locked_joints: dict[str, Expr] = field(default_factory=dict)  # held joints [rad, m]
    field_locations: dict[str, Location] = field(default_factory=dict, compare=False)


@dataclass(frozen=True)
class CoordinateSpec:
    """One environment coordinate s_i, its initial value and rate, and its unit if given
    (``rad`` | ``m``; default: :func:`hybridtask.taskfile.units.coordinate_units`)."""

    name: str
    initial: Expr
    velocity: Expr
    location: Location
    unit: str | None = None


@dataclass(frozen=True)
class Rotation:
    """One elementary rotation of Γ(s)'s orientation: axis 'x' | 'y' | 'z' by an angle."""

    axis: str
    angle: Expr


@dataclass(frozen=True)
class PoseSpec:
    """Γ(s): position (three expressions) and rotation R = R₁R₂…
    (docs/model.md#pose-and-velocity)."""

    position: tuple[Expr, Expr, Expr]
    rotation: tuple[Rotation, ...]
    location: Location


@dataclass(frozen=True)
class ScenePrimitive:
    """A shape drawn with the environment on ``/scene``: its pose in ``world`` (expressions in s
    and the parameters), size [m] and colour (r, g, b, a in [0, 1])."""

    shape: str  # cylinder | cube | arrow
    position: tuple[Expr, Expr, Expr]
    rotation: tuple[Rotation, ...]
    size: tuple[float, float, float]
    color: tuple[float, float, float, float]
    location: Location


@dataclass(frozen=True)
class SceneScale:
    """Lengths of the ``/scene`` arrows: force [m/N], torque [m/(N·m)]."""

    force: float = 0.02
    torque: float = 0.05


@dataclass(frozen=True)
class LagrangianSpec:
    """K_E(s_D, ṡ_D), P_E(s_D), R_E(s_D, ṡ_D) and extra generalized forces by coordinate."""

    kinetic: Expr
    potential: Expr
    dissipation: Expr
    force: dict[str, Expr]  # dynamic coordinate name -> extra generalized force
    location: Location


@dataclass(frozen=True)
class ObjectSpec:
    """An articulated object from a URDF (docs/task-format.md#environment-from-a-urdf): its
    contact frame, placement, locked joints and the dynamic coordinates' joints and constants.

    Every number is an expression of the parameters (xyz [m], rpy [rad]); ``joints`` maps each
    dynamic coordinate (in the order of s_D) to its URDF joint; ``damping`` [N·m·s/rad, N·s/m]
    and ``friction`` [N·m, N] override the URDF's ``<dynamics>`` by coordinate.
    """

    urdf: Path
    frame: str
    offset: tuple[tuple[Expr, Expr, Expr], tuple[Expr, Expr, Expr]]  # (xyz, rpy) of C
    placement: tuple[tuple[Expr, Expr, Expr], tuple[Expr, Expr, Expr]]  # of the base in W
    joints: dict[str, str]  # dynamic coordinate -> URDF joint
    locked: dict[str, Expr]  # URDF joint -> held value [rad, m]
    damping: dict[str, Expr]  # dynamic coordinate -> viscous damping
    friction: dict[str, Expr]  # dynamic coordinate -> Coulomb friction (smoothed)
    friction_velocity: Expr  # ε of the smoothed friction f ṡ/√(ṡ² + ε²) [rad/s, m/s]
    force: dict[str, Expr]  # dynamic coordinate -> extra generalized force
    location: Location
    field_locations: dict[str, Location] = field(default_factory=dict, compare=False)


@dataclass(frozen=True)
class EnvironmentSpec:
    """The environment's parameterization s = (s_K, s_D), Γ(s), dynamics and force bases."""

    kinematic: tuple[CoordinateSpec, ...]
    dynamic: tuple[CoordinateSpec, ...]
    pose: PoseSpec
    lagrangian: LagrangianSpec | None  # None iff d = 0
    reaction: dict[str, tuple[Expr, ...]] | None  # named columns of Y_R (6 expressions)
    active: dict[str, tuple[Expr, ...]] | None  # named columns of Y_A
    weight_linear: Expr | None  # W = diag(w_lin I₃, w_ang I₃)
    weight_angular: Expr | None
    location: Location
    force_units: dict[str, str] = field(default_factory=dict)  # given units: N | Nm, by column
    column_locations: dict[str, Location] = field(default_factory=dict, compare=False)
    urdf: ObjectSpec | None = None  # an articulated object: Γ(s), B_E, n_E from its URDF
    scene: tuple[ScenePrimitive, ...] = ()  # shapes drawn on /scene
    scene_scale: SceneScale = SceneScale()


@dataclass(frozen=True)
class ProfileSpec:
    """A desired profile of one coordinate or force component (docs/model.md#profiles).

    Either waypoints (shaped by ruckig with the limits, optional times from the start) or a
    table of samples (t, value) given inline or in a CSV file.
    """

    name: str
    location: Location
    waypoints: tuple[Expr, ...] | None = None
    times: tuple[float, ...] | None = None
    max_velocity: float | None = None
    max_acceleration: float | None = None
    max_jerk: float | None = None
    samples: tuple[tuple[float, float], ...] | None = None
    csv: Path | None = None
    field_locations: dict[str, Location] = field(default_factory=dict, compare=False)


@dataclass(frozen=True)
class RedundancySpec:
    """How (JB⁻¹)* is chosen (docs/model.md#redundancy-the-torque-qp)."""

    objective: str = "min_torque"  # min_torque | min_acceleration | posture
    posture: tuple[float, ...] | None = None
    posture_kp: float = 50.0
    posture_kd: float = 10.0
    location: Location | None = None
    posture_location: Location | None = None


@dataclass(frozen=True)
class FeedbackSpec:
    """Gains of simulate's hybrid controller: PD on s errors, PI on λ errors
    (docs/model.md#the-two-loops-compile-and-simulate)."""

    kp: float = 400.0  # [1/s²]
    kd: float = 40.0  # [1/s]
    kp_force: float = 0.5  # [1]
    ki_force: float = 50.0  # [1/s]


@dataclass(frozen=True)
class TaskSection:
    """The desired (s, λ) profiles and how the task is executed."""

    rate: float
    duration: float | None
    motion: dict[str, ProfileSpec]
    force: dict[str, ProfileSpec]
    redundancy: RedundancySpec
    kp: float
    kd: float
    location: Location
    timing_location: Location  # of task.rate where given, else of the section
    feedback: FeedbackSpec = FeedbackSpec()


@dataclass(frozen=True)
class SimulateSpec:
    """simulate's defaults for the task; the command's options override them (None: the
    command's own default)."""

    controller: str | None = None  # feedforward | hybrid
    set: dict[str, float] = field(default_factory=dict)  # plant parameter = value
    scale: dict[str, float] = field(default_factory=dict)  # plant parameter *= factor
    damping_scale: float | None = None  # plant joint damping = nominal × this
    substeps: int | None = None  # RK4 steps per control period


@dataclass(frozen=True)
class ConstraintSpec:
    """A user contact constraint, an expression that must hold (``>= 0``) at every sample."""

    name: str
    expression: Expr
    location: Location


@dataclass(frozen=True)
class ChecksSpec:
    """Which checks run and their tolerances (overrides of the defaults by check name)."""

    tolerances: dict[str, float]
    tolerance_locations: dict[str, Location]
    torque_limits: bool
    constraints: tuple[ConstraintSpec, ...]


@dataclass(frozen=True)
class Task:
    """A whole task file, typed."""

    path: Path
    name: str
    description: str
    parameters: dict[str, float]
    parameter_locations: dict[str, Location]
    robot: RobotSpec
    environment: EnvironmentSpec
    task: TaskSection
    checks: ChecksSpec
    source: str  # the file's text, attached to outputs
    simulate: SimulateSpec = SimulateSpec()

    @property
    def input_files(self) -> tuple[Path, ...]:
        """Every file the task reads: itself, its URDF and its CSV profiles."""
        profiles = (*self.task.motion.values(), *self.task.force.values())
        urdf = self.environment.urdf
        objects = () if urdf is None else (urdf.urdf,)
        return (self.path, self.robot.urdf, *objects,
                *(p.csv for p in profiles if p.csv is not None))
