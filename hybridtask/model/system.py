"""The robot and its environment as one system: the coupling k(q) = Γ(s) (11), Jq̇ = Tṡ (15).

:func:`build_system` turns a typed task into the robot model, the environment model and the
consistent initial state (q₀ by inverse kinematics to Γ(s₀), q̇₀ least-norm from Jq̇ = Tṡ₀).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from hybridtask.errors import RobotModelError, TaskFileError
from hybridtask.model.environment import EnvironmentModel, EnvironmentTerms
from hybridtask.model.inverse_kinematics import IKReport
from hybridtask.model.robot import RobotModel, RobotTerms
from hybridtask.taskfile.spec import Task

__all__ = ["ContactSystem", "InitialState", "SystemTerms", "build_system"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class InitialState:
    """The consistent initial state and how it was found."""

    q: Array
    qdot: Array
    s: Array
    sdot: Array
    ik_residual: float  # ‖log(k(q₀)⁻¹Γ(s₀))‖
    ik_iterations: int
    velocity_residual: float  # ‖J q̇₀ − T ṡ₀‖ (nonzero if T ṡ₀ ∉ span J)
    converged: bool
    seed: Array
    ik: IKReport  # how q₀ was found (start, wrapping), or how far off the pose is


@dataclass(frozen=True)
class SystemTerms:
    """Robot and environment terms at one state."""

    robot: RobotTerms
    env: EnvironmentTerms


class ContactSystem:
    """A robot in contact with an environment, as the task file describes them."""

    def __init__(self, task: Task, robot: RobotModel, environment: EnvironmentModel) -> None:
        self.task = task
        self.robot = robot
        self.environment = environment

    @property
    def k(self) -> int:
        """Number of kinematic coordinates."""
        return self.environment.k

    def environment_pose(self, s: ArrayLike) -> pin.SE3:
        """Γ(s) as a placement in W."""
        env = self.environment.terms(s, np.zeros(self.environment.e))
        return pin.SE3(env.rotation, env.position)

    def terms(self, q: ArrayLike, qdot: ArrayLike, s: ArrayLike, sdot: ArrayLike) -> SystemTerms:
        """The robot's and the environment's terms at (q, q̇, s, ṡ)."""
        return SystemTerms(self.robot.terms(q, qdot), self.environment.terms(s, sdot))

    def coupling_residual(self, robot: RobotTerms, env: EnvironmentTerms) -> float:
        """‖log(k(q)⁻¹ Γ(s))‖ of (11) [m, rad mixed]."""
        target = pin.SE3(env.rotation, env.position)
        return float(np.linalg.norm(pin.log6(robot.pose.actInv(target)).vector))

    def energies(self, q: ArrayLike, qdot: ArrayLike, s: ArrayLike, sdot: ArrayLike
                 ) -> tuple[float, float]:
        """(robot, environment) total energies [J]: kinetic + potential of each
        (docs/model.md#energy-balance)."""
        robot = self.robot
        e = self.environment.energy(s, sdot)
        return (robot.kinetic_energy(q, qdot) + robot.potential_energy(q),
                e.kinetic + e.potential)

    def energies_each(self, q: NDArray[np.float64], qdot: NDArray[np.float64],
                      s: NDArray[np.float64], sdot: NDArray[np.float64]) -> NDArray[np.float64]:
        """:meth:`energies` at N states, one row each (N, 2) [J]."""
        robot = self.robot
        E = self.environment.energy_batch(s, sdot)
        out = np.empty((len(q), 2))
        out[:, 0] = [robot.kinetic_energy(a, b) + robot.potential_energy(a)
                     for a, b in zip(q, qdot, strict=True)]
        out[:, 1] = E[:, 0] + E[:, 1]
        return out

    def velocity_residual(self, robot: RobotTerms, env: EnvironmentTerms, qdot: ArrayLike,
                          sdot: ArrayLike) -> float:
        """‖J q̇ − T ṡ‖ of (15)."""
        return float(np.linalg.norm(robot.J @ np.asarray(qdot) - env.T @ np.asarray(sdot)))

    def initial_state(self) -> InitialState:
        """q₀ by IK to Γ(s₀) from the seed (then other starts), q̇₀ least-norm from
        J q̇ = T ṡ₀ (docs/model.md#initial-state).

        Check ``converged``: an unreachable pose is reported (``ik``), not raised.
        """
        env = self.environment
        s0, sd0 = env.s0, env.sdot0
        target = self.environment_pose(s0)
        seed = self.task.robot.seed
        mid = 0.5 * (self.robot.lower + self.robot.upper)
        q_seed = np.asarray(seed, dtype=float) if seed is not None else mid
        ik = self.robot.initial_configuration(target, q_seed)
        q = ik.q
        et = env.terms(s0, sd0)
        qd0 = self.robot.velocity_from_contact(q, et.T @ sd0)
        rt = self.robot.terms(q, qd0)
        return InitialState(q, qd0, s0.copy(), sd0.copy(), ik.residual, ik.iterations,
                            self.velocity_residual(rt, et, qd0, sd0), ik.converged, q_seed, ik)

    def require_initial_state(self) -> InitialState:
        """:meth:`initial_state`, or an error saying how far off the pose is and why."""
        init = self.initial_state()
        if not init.converged:
            raise RobotModelError(
                self.task.robot.field_locations.get("seed", self.task.robot.location),
                f"inverse kinematics to the initial pose Γ(s₀) did not converge: "
                f"{init.ik.summary()}",
            )
        return init


def build_system(task: Task) -> ContactSystem:
    """The robot (Pinocchio), the environment (CasADi) and their coupling for ``task``."""
    robot = RobotModel.from_spec(task.robot, task.parameters)
    red = task.task.redundancy
    if red.posture is not None and len(red.posture) != robot.n:
        raise TaskFileError(red.posture_location or red.location,
                            f"redundancy.posture has {len(red.posture)} values, expected "
                            f"n = {robot.n} (joints {', '.join(robot.joint_names)})")
    environment = EnvironmentModel(task.environment, task.parameters)
    return ContactSystem(task, robot, environment)
