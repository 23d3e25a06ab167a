"""The checks computed at every sample, one object each (docs/model.md#checks).

A :class:`SampleCheck` (compile's) or a :class:`SimulationCheck` (simulate's) has a
definition in the catalogue (:data:`CATALOGUE`: name, bound, tolerance, unit, description),
the names it reports (some checks report one value per constraint, some apply only to some
tasks), and ``compute``: its values over a block of samples, as arrays. Adding a per-sample
check is one class here and one line in :data:`SAMPLE_CHECKS` or :data:`SIMULATION_CHECKS`
(and its catalogue entry). The tracking errors of both are :func:`s_tracking_errors` and
:func:`lambda_tracking_errors`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from hybridtask.model.constraints import ContactConstraints
from hybridtask.model.robot import RobotModel
from hybridtask.run.checks import CATALOGUE, CheckDefinition, conditioning_each, coupling_residuals

if TYPE_CHECKING:
    from hybridtask.model.system import ContactSystem
    from hybridtask.run.blocks import CompiledBlock
    from hybridtask.run.loop import PlantBlock
    from hybridtask.run.reference import TaskProfiles

__all__ = ["SAMPLE_CHECKS", "SIMULATION_CHECKS", "CheckContext", "SampleCheck",
           "SimulationCheck", "check_context", "lambda_tracking_errors", "s_tracking_errors",
           "sample_check_names", "torque_limit_ratios"]

Array = NDArray[np.float64]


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


def check_context(system: ContactSystem, profiles: TaskProfiles) -> CheckContext:
    """The checks' context for a system and its profiles."""
    env, mask = system.environment, profiles.motion_mask
    return CheckContext(system.robot, np.concatenate((np.ones(env.k, dtype=bool), mask)), ~mask,
                        tuple(j for j, m in enumerate(profiles.modes) if m == "both"),
                        ContactConstraints(system.task.checks.constraints, env), env.names_D,
                        6 - env.e)


def s_tracking_errors(s: Array, s_des: Array, context: CheckContext) -> Array:
    """max |s − s_des| over the motion-tracked coordinates, per row (N,) [m or rad]."""
    return np.max(np.abs(s - s_des)[:, context.tracked_s], axis=1, initial=0.0)


def lambda_tracking_errors(lam: Array, lambda_A: Array, lambda_R: Array,
                           context: CheckContext) -> Array:
    """max |λ − λ_des| over the force-driven λ_A and every λ_R, per row (N,) [N or N·m];
    ``lambda_A`` (N, d) is read only where force-driven."""
    d = len(context.force_driven)
    error = np.hstack(((lam[:, :d] - lambda_A)[:, context.force_driven], lam[:, d:] - lambda_R))
    return np.max(np.abs(error), axis=1, initial=0.0)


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

    def compute(self, block: CompiledBlock, context: CheckContext) -> dict[str, Array]:
        return {self.name: torque_limit_ratios(block.u, context)}

    def detail(self, block: CompiledBlock, context: CheckContext, i: int) -> str:
        return _torque_detail(block.u[i], context)


class VelocityLimitRatio(SampleCheck):
    name = "velocity_limit_ratio"

    def compute(self, block: CompiledBlock, context: CheckContext) -> dict[str, Array]:
        qd = block.start["qdot"]
        return {self.name: np.max(np.abs(qd) / context.robot.velocity_limit, axis=1)}

    def detail(self, block: CompiledBlock, context: CheckContext, i: int) -> str:
        robot = context.robot
        j = int(np.argmax(np.abs(block.start["qdot"][i]) / robot.velocity_limit))
        return f"joint {robot.joint_names[j]}"


class JointLimitMargin(SampleCheck):
    name = "joint_limit_margin"

    @staticmethod
    def _margins(q: Array, robot: RobotModel) -> Array:
        return np.asarray(np.minimum(q - robot.lower, robot.upper - q))

    def compute(self, block: CompiledBlock, context: CheckContext) -> dict[str, Array]:
        return {self.name: np.min(self._margins(block.start["q"], context.robot), axis=1)}

    def detail(self, block: CompiledBlock, context: CheckContext, i: int) -> str:
        robot = context.robot
        j = int(np.argmin(self._margins(block.start["q"][i], robot)))
        return f"joint {robot.joint_names[j]}"


class STracking(SampleCheck):
    name = "s_tracking"

    def compute(self, block: CompiledBlock, context: CheckContext) -> dict[str, Array]:
        return {self.name: s_tracking_errors(block.start["s"], block.reference.s, context)}


class LambdaTracking(SampleCheck):
    """|λ − λ_des| [N or N·m] of the driven λ (the tracker divides it by the force scale)."""

    name = "lambda_tracking"

    def compute(self, block: CompiledBlock, context: CheckContext) -> dict[str, Array]:
        return {self.name: lambda_tracking_errors(block.step["lambda"], block.lambda_profile,
                                                  block.reference.lambda_R, context)}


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
    TorqueLimitRatio(), VelocityLimitRatio(), JointLimitMargin(), STracking(),
    LambdaTracking(), Conditioning(), ModeMismatch(), ContactConstraintMargins(),
)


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
    """max |s − s_des| [m or rad] of the motion-driven s, max |λ − λ_des| [N or N·m] of the
    force-driven λ_A and every λ_R (:func:`s_tracking_errors`, :func:`lambda_tracking_errors`)."""

    name = "sim_s_tracking"

    def names(self, context: CheckContext) -> tuple[str, ...]:
        return ("sim_s_tracking", "sim_lambda_tracking")

    def compute(self, block: PlantBlock, context: CheckContext) -> dict[str, Array]:
        ref = block.reference
        return {"sim_s_tracking": s_tracking_errors(block.start["s"], ref.s, context),
                "sim_lambda_tracking": lambda_tracking_errors(
                    block.step["lambda"], ref.lambda_A_profile, ref.lambda_R, context)}


#: Every per-sample check of simulate, in the order they are tracked (and logged).
SIMULATION_CHECKS: tuple[SimulationCheck, ...] = (
    PlantCouplingResidual(), PlantVelocityResidual(), PlantTorqueLimitRatio(), SimTracking(),
)
