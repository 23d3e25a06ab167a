"""The checks computed at every sample, one object each (docs/model.md#checks).

A :class:`SampleCheck` (compile's) or a :class:`SimulationCheck` (simulate's) has a
definition in the catalogue (:data:`CATALOGUE`: name, bound, tolerance, unit, description),
the names it reports (some checks report one value per constraint, some apply only to some
tasks), and ``compute``: its values over a block of samples, as arrays. Adding a per-sample
check is one class here and one line in :data:`SAMPLE_CHECKS` or :data:`SIMULATION_CHECKS`
(and its catalogue entry). Both commands' tracking checks, by unit, are :class:`Tracking`'s.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, TypeVar

import numpy as np
from numpy.typing import NDArray

from hybridtask.model.constraints import ContactConstraints
from hybridtask.model.robot import RobotModel
from hybridtask.run.checks import (
    CATALOGUE,
    CheckDefinition,
    CheckTracker,
    conditioning_each,
    coupling_residuals,
)
from hybridtask.taskfile.units import COORDINATE_UNITS, FORCE_UNITS, coordinate_units, force_units

if TYPE_CHECKING:
    from hybridtask.model.system import ContactSystem
    from hybridtask.run.blocks import CompiledBlock
    from hybridtask.run.loop import PlantBlock
    from hybridtask.run.reference import TaskProfiles

__all__ = ["SAMPLE_CHECKS", "SIMULATION_CHECKS", "CheckContext", "SampleCheck",
           "SimulationCheck", "Tracking", "check_context", "sample_check_names",
           "torque_limit_ratios", "track_block", "tracking"]

Array = NDArray[np.float64]
_B = TypeVar("_B", bound="CompiledBlock | PlantBlock", contravariant=True)


@dataclass(frozen=True)
class Tracking:
    """What the tracking checks compare, and the unit of each (docs/task-format.md#units):
    the coordinates of s tracked by motion (s_K and the motion-driven s_D), the λ
    components driven (the force-driven λ_A and every λ_R)."""

    s_mask: NDArray[np.bool_]  # (e,)
    s_units: tuple[str, ...]  # rad | m, of every coordinate
    lambda_mask: NDArray[np.bool_]  # (d + 6 − e,)
    lambda_units: tuple[str, ...]  # N | Nm, of every λ component

    @functools.cached_property
    def _columns(self) -> tuple[tuple[str, bool, NDArray[np.intp]], ...]:
        """(name without prefix, of s (else of λ), tracked columns) of each check, in the
        order of the units, only the units present."""
        out = []
        for is_s, mask, units, order in ((True, self.s_mask, self.s_units, COORDINATE_UNITS),
                                         (False, self.lambda_mask, self.lambda_units,
                                          FORCE_UNITS)):
            for unit in order:
                columns = [j for j, u in enumerate(units) if u == unit and mask[j]]
                if columns:
                    out.append((f"{'s' if is_s else 'lambda'}_tracking_{unit}", is_s,
                                np.array(columns, dtype=np.intp)))
        return tuple(out)

    def names(self, prefix: str = "") -> tuple[str, ...]:
        """The names of the tracking checks, e.g. ``s_tracking_rad``, ``lambda_tracking_N``."""
        return tuple(prefix + name for name, _, _ in self._columns)

    def errors(self, s_error: Array, lambda_error: Array, prefix: str = ""
               ) -> dict[str, Array]:
        """max |error| over the tracked columns of each unit, by check name, of N samples:
        ``s_error`` (N, e) [rad, m], ``lambda_error`` (N, d + 6 − e) [N, N·m]."""
        s_abs, lambda_abs = np.abs(s_error), np.abs(lambda_error)
        return {prefix + name: (s_abs if is_s else lambda_abs)[:, columns].max(axis=1)
                for name, is_s, columns in self._columns}


def tracking(system: ContactSystem, motion_mask: NDArray[np.bool_]) -> Tracking:
    """The tracking checks' columns and units for a system driven by ``motion_mask``."""
    env = system.environment
    spec = system.task.environment
    return Tracking(np.concatenate((np.ones(env.k, dtype=bool), motion_mask)),
                    coordinate_units(spec),
                    np.concatenate((~motion_mask, np.ones(6 - env.e, dtype=bool))),
                    force_units(spec, env.reaction_selection))


@dataclass(frozen=True)
class CheckContext:
    """What the checks need to know of the task besides a block's samples."""

    robot: RobotModel
    tracked_s: NDArray[np.bool_]  # coordinates of s tracked by motion (s_K and motion s_D)
    force_driven: NDArray[np.bool_]  # dynamic coordinates driven by force
    both: tuple[int, ...]  # dynamic coordinates with a motion and a force profile
    constraints: ContactConstraints
    names_D: tuple[str, ...]
    reactions: int  # 6 − e
    tracking: Tracking


def check_context(system: ContactSystem, profiles: TaskProfiles) -> CheckContext:
    """The checks' context for a system and its profiles."""
    env, mask = system.environment, profiles.motion_mask
    return CheckContext(system.robot, np.concatenate((np.ones(env.k, dtype=bool), mask)), ~mask,
                        tuple(j for j, m in enumerate(profiles.modes) if m == "both"),
                        ContactConstraints(system.task.checks.constraints, env), env.names_D,
                        6 - env.e, tracking(system, mask))


def _lambda_error(lam: Array, lambda_A: Array, lambda_R: Array) -> Array:
    """λ − λ_des (N, d + 6 − e) [N, N·m]; ``lambda_A`` (N, d) counts only where force-driven
    (:class:`Tracking` reads the driven columns; NaN elsewhere is read as 0)."""
    d = lambda_A.shape[1]
    return np.hstack((lam[:, :d] - np.nan_to_num(lambda_A), lam[:, d:] - lambda_R))


def torque_limit_ratios(u: Array, context: CheckContext) -> Array:
    """max |u_i| / effort limit_i per row (N,)."""
    return np.max(np.abs(u) / context.robot.effort_limit, axis=1)


def _torque_detail(u: Array, context: CheckContext) -> str:
    robot = context.robot
    j = int(np.argmax(np.abs(u) / robot.effort_limit))
    return f"joint {robot.joint_names[j]} ({u[j]:.4g} N·m)"


class SampleCheck:
    """One check evaluated at every sample."""

    name: str
    #: validate's path check reports it too: the robot's limits and conditioning along the
    #: task, where compile would meet them (the tracking and residual checks measure how
    #: closely compile integrates, which validate's coarser rate does not predict)
    path: bool = False

    @property
    def definition(self) -> CheckDefinition:
        return CATALOGUE[self.name]

    def names(self, context: CheckContext) -> tuple[str, ...]:
        """The names this check reports for the task (none if it does not apply)."""
        return (self.name,)

    def compute(self, block: CompiledBlock, context: CheckContext) -> dict[str, Array]:
        """Its value at each sample of the block, by name."""
        raise NotImplementedError

    def detail(self, block: CompiledBlock, context: CheckContext, i: int) -> str:
        """A short explanation of its value at sample i of the block."""
        return ""


class CouplingResidual(SampleCheck):
    name = "coupling_residual"

    def compute(self, block: CompiledBlock, context: CheckContext) -> dict[str, Array]:
        c = block.control
        return {self.name: coupling_residuals(c["position"], c["rotation"], c["env_position"],
                                              c["env_rotation"])}


class VelocityResidual(SampleCheck):
    name = "velocity_residual"

    def compute(self, block: CompiledBlock, context: CheckContext) -> dict[str, Array]:
        c, x = block.control, block.start
        v = (np.einsum("nij,nj->ni", c["J"], x["qdot"])
             - np.einsum("nij,nj->ni", c["T"], x["sdot"]))
        return {self.name: np.linalg.norm(v, axis=1)}


class QPSolved(SampleCheck):
    name = "qp_solved"
    path = True

    def compute(self, block: CompiledBlock, context: CheckContext) -> dict[str, Array]:
        v = np.ones(len(block))
        for i, solution in block.solutions.items():
            v[i] = 1.0 if solution.solved else 0.0
        return {self.name: v}

    def detail(self, block: CompiledBlock, context: CheckContext, i: int) -> str:
        solution = block.solutions.get(i)
        return "solved_closed_form" if solution is None else solution.status


class QPEqualityResidual(SampleCheck):
    name = "qp_equality_residual"

    def compute(self, block: CompiledBlock, context: CheckContext) -> dict[str, Array]:
        c = block.control
        r = np.einsum("nij,nj->ni", c["A"], block.u) - c["rhs"]
        return {self.name: np.linalg.norm(r, axis=1)}


class TorqueLimitRatio(SampleCheck):
    name = "torque_limit_ratio"
    path = True

    def compute(self, block: CompiledBlock, context: CheckContext) -> dict[str, Array]:
        return {self.name: torque_limit_ratios(block.u, context)}

    def detail(self, block: CompiledBlock, context: CheckContext, i: int) -> str:
        return _torque_detail(block.u[i], context)


class VelocityLimitRatio(SampleCheck):
    name = "velocity_limit_ratio"
    path = True

    def compute(self, block: CompiledBlock, context: CheckContext) -> dict[str, Array]:
        qd = block.start["qdot"]
        return {self.name: np.max(np.abs(qd) / context.robot.velocity_limit, axis=1)}

    def detail(self, block: CompiledBlock, context: CheckContext, i: int) -> str:
        robot = context.robot
        j = int(np.argmax(np.abs(block.start["qdot"][i]) / robot.velocity_limit))
        return f"joint {robot.joint_names[j]}"


class JointLimitMargin(SampleCheck):
    name = "joint_limit_margin"
    path = True

    @staticmethod
    def _margins(q: Array, robot: RobotModel) -> Array:
        return np.asarray(np.minimum(q - robot.lower, robot.upper - q))

    def compute(self, block: CompiledBlock, context: CheckContext) -> dict[str, Array]:
        return {self.name: np.min(self._margins(block.start["q"], context.robot), axis=1)}

    def detail(self, block: CompiledBlock, context: CheckContext, i: int) -> str:
        robot = context.robot
        j = int(np.argmin(self._margins(block.start["q"][i], robot)))
        return f"joint {robot.joint_names[j]}"


class TrackingErrors(SampleCheck):
    """max |s − s_des| [rad, m] of the tracked coordinates and |λ − λ_des| [N, N·m] of the
    driven λ, by unit (:class:`Tracking`; the tracker divides λ's by the force scale)."""

    name = "s_tracking_rad"

    def names(self, context: CheckContext) -> tuple[str, ...]:
        return context.tracking.names()

    def compute(self, block: CompiledBlock, context: CheckContext) -> dict[str, Array]:
        return context.tracking.errors(block.start["s"] - block.reference.s, _lambda_error(
            block.step["lambda"], block.lambda_profile, block.reference.lambda_R))


class ModeMismatch(SampleCheck):
    name = "mode_mismatch"

    def names(self, context: CheckContext) -> tuple[str, ...]:
        return (self.name,) if context.both else ()

    def compute(self, block: CompiledBlock, context: CheckContext) -> dict[str, Array]:
        both = list(context.both)
        lam_A = block.step["lambda"][:, both]
        return {self.name: np.max(np.abs(lam_A - block.reference.lambda_A_profile[:, both]),
                                  axis=1)}

    def detail(self, block: CompiledBlock, context: CheckContext, i: int) -> str:
        return ", ".join(context.names_D)


class Conditioning(SampleCheck):
    """σ_min(J), cond(Q) and σ_min(JᵀY_R) (:func:`conditioning_each`)."""

    name = "sigma_min_J"
    path = True

    def names(self, context: CheckContext) -> tuple[str, ...]:
        return ("sigma_min_J", "cond_Q", *(("sigma_min_JtYR",) if context.reactions else ()))

    def compute(self, block: CompiledBlock, context: CheckContext) -> dict[str, Array]:
        c = block.control
        return conditioning_each(c["J"], c["Q"], c["Y_R"])


class ContactConstraintMargins(SampleCheck):
    """The margin of each of the task's contact constraints (≥ 0: satisfied)."""

    name = "constraint"

    def names(self, context: CheckContext) -> tuple[str, ...]:
        return context.constraints.names

    def compute(self, block: CompiledBlock, context: CheckContext) -> dict[str, Array]:
        names = context.constraints.names
        x, lam = block.start, block.step["lambda"]
        d = len(context.force_driven)
        rows = context.constraints.margins_each(x["s"], x["sdot"], lam[:, :d], lam[:, d:])
        return {name: rows[:, j] for j, name in enumerate(names)}


#: Every per-sample check, in the order they are logged on /checks.
SAMPLE_CHECKS: tuple[SampleCheck, ...] = (
    CouplingResidual(), VelocityResidual(), QPSolved(), QPEqualityResidual(),
    TorqueLimitRatio(), VelocityLimitRatio(), JointLimitMargin(), TrackingErrors(),
    Conditioning(), ModeMismatch(), ContactConstraintMargins(),
)


class _BlockCheck(Protocol[_B]):
    def names(self, context: CheckContext) -> tuple[str, ...]: ...

    def detail(self, block: _B, context: CheckContext, i: int) -> str: ...


def track_block(tracker: CheckTracker, checks: Sequence[_BlockCheck[_B]], block: _B,
                context: CheckContext, scales: Mapping[str, float] | None = None) -> None:
    """The values of ``checks`` over a block into ``tracker``, all at once
    (:meth:`CheckTracker.update_columns`); a value of a name in ``scales`` is divided by its
    scale (compile's λ tracking, relative to the profile's scale)."""
    names: list[str] = []
    columns: list[Array] = []
    details: list[Callable[[int], str]] = []
    for check in checks:
        for name in check.names(context):
            values = block.checks[name]
            if scales and name in scales:
                values = values / scales[name]
            names.append(name)
            columns.append(values)
            details.append(functools.partial(check.detail, block, context))
    if names:
        tracker.update_columns(names, np.column_stack(columns), block.t, details)


def sample_check_names(context: CheckContext) -> tuple[str, ...]:
    """The names of the per-sample checks of a task, in their logged order."""
    return tuple(name for check in SAMPLE_CHECKS for name in check.names(context))


class SimulationCheck:
    """One check of simulate evaluated at every control sample of the plant."""

    name: str
    logged = True  # on /checks of the simulation's log

    @property
    def definition(self) -> CheckDefinition:
        return CATALOGUE[self.name]

    def names(self, context: CheckContext) -> tuple[str, ...]:
        """The names this check reports for the task."""
        return (self.name,)

    def compute(self, block: PlantBlock, context: CheckContext) -> dict[str, Array]:
        """Its value at each sample of the block, by name."""
        raise NotImplementedError

    def detail(self, block: PlantBlock, context: CheckContext, i: int) -> str:
        """A short explanation of its value at sample i of the block."""
        return ""


class PlantCouplingResidual(SimulationCheck):
    """The coupling error each step left before its restoration (drift control)."""

    name = "coupling_residual"

    def compute(self, block: PlantBlock, context: CheckContext) -> dict[str, Array]:
        return {self.name: block.coupling}


class PlantVelocityResidual(SimulationCheck):
    name = "velocity_residual"
    logged = False

    def compute(self, block: PlantBlock, context: CheckContext) -> dict[str, Array]:
        return {self.name: block.velocity_residual}


class PlantTorqueLimitRatio(SimulationCheck):
    name = "torque_limit_ratio"

    def compute(self, block: PlantBlock, context: CheckContext) -> dict[str, Array]:
        return {self.name: torque_limit_ratios(block.u, context)}

    def detail(self, block: PlantBlock, context: CheckContext, i: int) -> str:
        return _torque_detail(block.u[i], context)


class SimTracking(SimulationCheck):
    """max |s − s_des| [rad, m] of the motion-driven s and max |λ − λ_des| [N, N·m] of the
    force-driven λ_A and every λ_R, by unit (:class:`Tracking`, names ``sim_…``)."""

    name = "sim_s_tracking_rad"

    def names(self, context: CheckContext) -> tuple[str, ...]:
        return context.tracking.names("sim_")

    def compute(self, block: PlantBlock, context: CheckContext) -> dict[str, Array]:
        ref = block.reference
        return context.tracking.errors(block.start["s"] - ref.s, _lambda_error(
            block.step["lambda"], ref.lambda_A_profile, ref.lambda_R), "sim_")


#: Every per-sample check of simulate, in the order they are tracked (and logged).
SIMULATION_CHECKS: tuple[SimulationCheck, ...] = (
    PlantCouplingResidual(), PlantVelocityResidual(), PlantTorqueLimitRatio(), SimTracking(),
)
