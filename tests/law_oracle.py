"""A readable numpy implementation of the hybrid law (33)/(39) and its objectives: a test
oracle, written independently of the package's compiled law (hybridtask.model.coupled_kernels,
hybridtask.control.objectives), which tests/test_kernels.py compares with it.

At a state, the desired kinematic and motion-driven dynamic accelerations get a PD on the
state error; force-driven active components and the reaction components take their
profiles. The environment's dynamics (14b) completes (λ_A, s̈_D), and u solves
J B⁻¹ u = Q [λ_A; λ_R; s̈_K] − m (33) through the package's torque QP.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from coupled_oracle import coupled_terms
from numpy.typing import NDArray
from reference_oracle import solve_environment_mix

from hybridtask.control.torque_qp import TorqueQP
from hybridtask.model.system import ContactSystem, SystemTerms
from hybridtask.run.blocks import ControlOutput
from hybridtask.run.reference import ReferenceSample

Array = NDArray[np.float64]
OBJECTIVES = ("min_acceleration", "min_torque", "posture")


@dataclass(frozen=True)
class Gains:
    """PD gains on the environment coordinates' errors [1/s², 1/s]."""

    kp: float
    kd: float


class HybridInverseDynamics:
    """u(state, reference) by (33)/(39) with a QP right inverse of J B⁻¹."""

    def __init__(self, system: ContactSystem, motion_mask: NDArray[np.bool_], gains: Gains,
                 objective: str, posture: Array, posture_gains: Gains) -> None:
        if objective not in OBJECTIVES:
            raise ValueError(f"unknown objective {objective!r}; expected one of {OBJECTIVES}")
        self.system = system
        self.k = system.environment.k
        self.motion_mask = np.asarray(motion_mask, dtype=bool)
        self.gains = gains
        self.objective = objective
        self.posture = np.asarray(posture, dtype=float)
        self.posture_gains = posture_gains
        robot = system.robot
        self.qp = TorqueQP(robot.n, -robot.effort_limit, robot.effort_limit)
        self._identity = np.eye(robot.n)

    def __call__(self, q: Array, qdot: Array, s: Array, sdot: Array, terms: SystemTerms,
                 ref: ReferenceSample, force_correction: Array | None = None,
                 acceleration_bias: Array | None = None) -> ControlOutput:
        """Torques at (q, q̇, s, ṡ) for the reference sample ``ref``.

        ``force_correction`` is added to the driven λ (λ_A where force-driven, and λ_R);
        ``acceleration_bias`` to the commanded s̈ (where motion-driven).
        """
        k, g = self.k, self.gains
        sddot = ref.sddot_hold + g.kd * (ref.sdot - sdot) + g.kp * (ref.s - s)
        if acceleration_bias is not None:
            sddot = sddot + acceleration_bias
        lam_A = np.nan_to_num(ref.lambda_A_profile)
        lam_R = ref.lambda_R.copy()
        if force_correction is not None:
            d = len(lam_A)
            lam_A = lam_A + force_correction[:d] * ~self.motion_mask
            lam_R = lam_R + force_correction[d:]
        lam_A, sddot_D = solve_environment_mix(terms.env, k, self.motion_mask, sddot[k:], lam_A)
        sddot = np.concatenate((sddot[:k], sddot_D))
        c = coupled_terms(terms.robot, terms.env, k)
        rhs = c.Q @ np.concatenate((lam_A, lam_R, sddot[:k])) - c.m
        F = terms.env.Y_A @ lam_A + terms.env.Y_R @ lam_R
        W, u_ref = self._objective(q, qdot, terms, F)
        solution = self.qp.solve(c.JBinv, rhs, W, u_ref)
        return ControlOutput(solution.u, lam_A, lam_R, sddot, rhs, F, solution)

    def _objective(self, q: Array, qdot: Array, terms: SystemTerms, F: Array
                   ) -> tuple[Array, Array]:
        """(W_u, u_ref) of ½(u − u_ref)ᵀW_u(u − u_ref) for the selected objective
        (docs/model.md#redundancy-the-torque-qp)."""
        r = terms.robot
        if self.objective == "min_torque":
            return self._identity, np.zeros(len(q))
        # u that gives q̈ = q̈_ref under the commanded contact force; W_u = B⁻¹ weighs the
        # deviation as an acceleration error in the kinetic-energy metric.
        W = np.linalg.inv(r.B)
        qddot_ref = np.zeros(len(q))
        if self.objective == "posture":
            pg = self.posture_gains
            qddot_ref = pg.kp * (self.posture - q) - pg.kd * qdot
        return 0.5 * (W + W.T), r.B @ qddot_ref + r.n + r.J.T @ F
