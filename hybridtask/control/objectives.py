"""Redundancy objectives: which of the torques that realize the law the torque QP picks.

Every torque u with J B⁻¹ u = Q [λ_A; λ_R; s̈_K] − m (33) realizes the law; with n > 6 − e
joints there are many (docs/model.md#redundancy-the-torque-qp). An objective is the cost
½ (u − u_ref)ᵀ W (u − u_ref): each returns its weight W, W⁻¹ and reference u_ref as CasADi
expressions of the robot's terms at the state and of its own inputs (numbers of the task, so
that another posture or gain never changes the compiled code). The law's closed form and the
QP use nothing else, so a new objective is one class here and one line in
:data:`OBJECTIVES`.
"""

from __future__ import annotations

from typing import ClassVar, NamedTuple

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from hybridtask.taskfile.spec import RedundancySpec

__all__ = ["OBJECTIVES", "Cost", "MinAcceleration", "MinTorque", "Objective", "Posture",
           "RobotState", "objective_named"]


class RobotState(NamedTuple):
    """What an objective may depend on, at one state (CasADi expressions)."""

    q: ca.SX  # joint positions [rad, m]
    qdot: ca.SX  # joint velocities [rad/s, m/s]
    B: ca.SX  # mass matrix
    n: ca.SX  # Coriolis, centrifugal, gravity and damping torques [N·m, N]
    J: ca.SX  # contact Jacobian (6×n)
    F: ca.SX  # the commanded contact wrench [N, N·m]


class Cost(NamedTuple):
    """½ (u − u_ref)ᵀ W (u − u_ref): W symmetric positive definite, and its inverse."""

    W: ca.SX
    W_inverse: ca.SX
    u_ref: ca.SX


class Objective:
    """A redundancy objective: a name, the inputs it takes from the task, and its cost."""

    name: ClassVar[str]

    def input_size(self, n: int) -> int:
        """Length of the objective's input vector for n joints."""
        return 0

    def inputs(self, spec: RedundancySpec, q0: NDArray[np.float64]) -> NDArray[np.float64]:
        """The input vector's values for a task (``q0``: its initial joint positions)."""
        return np.zeros(0)

    def cost(self, x: RobotState, w: ca.SX) -> Cost:
        """(W, W⁻¹, u_ref) at the state ``x``, with ``w`` the input vector's symbol."""
        raise NotImplementedError


def _kinetic_metric(x: RobotState, u_ref: ca.SX) -> Cost:
    """W = B⁻¹: a torque deviation weighed as the joint acceleration it causes."""
    n = x.B.shape[0]
    W = ca.solve(x.B, ca.SX.eye(n))
    return Cost(0.5 * (W + W.T), x.B, u_ref)


class MinTorque(Objective):
    """The smallest torques: W = I, u_ref = 0."""

    name = "min_torque"

    def cost(self, x: RobotState, w: ca.SX) -> Cost:
        n = x.B.shape[0]
        return Cost(ca.SX.eye(n), ca.SX.eye(n), ca.SX.zeros(n))


class MinAcceleration(Objective):
    """The smallest joint accelerations (in the kinetic-energy metric): the torque that gives
    q̈ = 0 under the commanded wrench, u_ref = n + JᵀF, with W = B⁻¹."""

    name = "min_acceleration"

    def cost(self, x: RobotState, w: ca.SX) -> Cost:
        return _kinetic_metric(x, x.n + ca.mtimes(x.J.T, x.F))


class Posture(Objective):
    """Joint motion toward a posture: u_ref = B q̈_ref + n + JᵀF with the PD acceleration
    q̈_ref = k_p (q_posture − q) − k_d q̇, W = B⁻¹. Inputs: q_posture (n), k_p [1/s²], k_d
    [1/s]; the posture defaults to the initial joint positions."""

    name = "posture"

    def input_size(self, n: int) -> int:
        return n + 2

    def inputs(self, spec: RedundancySpec, q0: NDArray[np.float64]) -> NDArray[np.float64]:
        posture = q0 if spec.posture is None else np.asarray(spec.posture, dtype=float)
        return np.concatenate((posture, [spec.posture_kp, spec.posture_kd]))

    def cost(self, x: RobotState, w: ca.SX) -> Cost:
        n = x.B.shape[0]
        posture, kp, kd = w[:n], w[n], w[n + 1]
        qddot_ref = kp * (posture - x.q) - kd * x.qdot
        return _kinetic_metric(x, ca.mtimes(x.B, qddot_ref) + x.n + ca.mtimes(x.J.T, x.F))


OBJECTIVES: dict[str, Objective] = {o.name: o for o in (MinTorque(), MinAcceleration(),
                                                        Posture())}
"""Every objective, by the name a task file gives in ``task.redundancy.objective``."""


def objective_named(name: str) -> Objective:
    """The objective called ``name``; an unknown name lists the valid ones."""
    try:
        return OBJECTIVES[name]
    except KeyError:
        raise ValueError(f"unknown objective {name!r}; expected one of "
                         f"{', '.join(sorted(OBJECTIVES))}") from None
