"""Compiled kernels of the coupled model: one CasADi function call per evaluation.

``tests/coupled_oracle.py`` and ``tests/law_oracle.py`` are a readable implementation in
numpy, kept as test oracles; evaluated per sample they cost ~80 µs in small-array overheads.
Here the same formulas — environment terms, m and Q (24), the mix of (14b), the right
side of (33), the closed-form weighted least-norm torques
(docs/model.md#redundancy-the-torque-qp) and the forward dynamics (25)–(29) — are built
once as CasADi expressions of (B, n, J, J̇q̇, s, ṡ, …) and evaluated in place on numpy
buffers (~10 µs). ``tests/test_kernels.py`` asserts both agree to 1e-10.
"""

from __future__ import annotations

import copy
from typing import NamedTuple

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybridtask.control.objectives import RobotState, objective_named
from hybridtask.model.buffered import BufferedFunction
from hybridtask.model.environment import EnvironmentModel
from hybridtask.model.robot import RobotTerms

__all__ = ["ControlKernelOutput", "CoupledKernels", "ForwardDynamics", "environment_mix"]

Array = NDArray[np.float64]


class ForwardDynamics(NamedTuple):
    """Accelerations and contact force from (25)–(29) for given torques."""

    qddot: Array  # n [rad/s²]
    sddot: Array  # e, (s̈_K, s̈_D)
    lambda_A: Array  # d
    lambda_R: Array  # 6−e
    F: Array  # 6, wrench by the robot on the environment at C, in W [N, N·m]


class ControlKernelOutput(NamedTuple):
    """The hybrid law's commanded quantities and the closed-form torques."""

    u: Array  # closed-form weighted least-norm torques (bounds ignored) [N·m]
    A: Array  # J B⁻¹ (6×n)
    rhs: Array  # Q [λ_A; λ_R; s̈_K] − m
    W: Array  # the objective's weight W_u (n×n)
    u_ref: Array  # the objective's reference torques
    lambda_A: Array
    lambda_R: Array
    sddot: Array  # commanded (s̈_K, s̈_D)
    F: Array  # commanded wrench
    Q: Array  # Q (24b) at the state


def _rows(x: ca.SX, rows: range) -> ca.SX:
    """The rows of a column (an explicit 0×1 when empty: CasADi's x[a:b] of a 1×1 is not)."""
    return ca.vertcat(*[x[i] for i in rows]) if len(rows) else ca.SX(0, 1)


def environment_mix(T_D: ca.SX, Y_A: ca.SX, B_E: ca.SX, n_E: ca.SX,
                    motion_mask: NDArray[np.bool_], sdd_D: ca.SX, lam_A: ca.SX
                    ) -> tuple[ca.SX, ca.SX, ca.SX]:
    """(T_DᵀY_A) λ_A − B_E s̈_D = n_E (14b) solved for the d unknowns of the mix: known s̈_D
    where ``motion_mask``, known λ_A elsewhere (docs/model.md#desired-trajectories).

    Returns (λ_A, s̈_D, the d×d matrix [T_DᵀY_A (motion columns), −B_E (force columns)]).
    """
    d = int(motion_mask.size)
    if d == 0:
        return ca.SX(0, 1), ca.SX(0, 1), ca.SX(0, 0)
    M = [int(i) for i in np.flatnonzero(motion_mask)]
    Fm = [int(i) for i in np.flatnonzero(~motion_mask)]
    A = ca.mtimes(T_D.T, Y_A)
    lhs = ca.horzcat(*[A[:, i] for i in M], *[-B_E[:, i] for i in Fm])
    rhs = n_E
    for i in Fm:
        rhs = rhs - A[:, i] * lam_A[i]
    for i in M:
        rhs = rhs + B_E[:, i] * sdd_D[i]
    z = ca.solve(lhs, rhs)
    lam, acc = ca.SX(lam_A), ca.SX(sdd_D)
    for j, i in enumerate(M):
        lam[i] = z[j]
    for j, i in enumerate(Fm):
        acc[i] = z[len(M) + j]
    return lam, acc, lhs


class _Kernel:
    """A CasADi function of one dense vector, evaluated in place (not re-entrant)."""

    def __init__(self, name: str, inputs: list[ca.SX], outputs: list[ca.SX]) -> None:
        self.sizes = [int(o.numel()) for o in outputs]
        self.shapes = [o.shape for o in outputs]  # here every n×1 output is a vector
        fn = ca.Function(name, [ca.vertcat(*[ca.vec(i) for i in inputs])],
                         [ca.densify(ca.vertcat(*[ca.vec(o) for o in outputs]))])
        self.function = fn
        self._call = BufferedFunction(fn)

    def __call__(self, *inputs: ArrayLike) -> list[Array]:
        res = self._call(*inputs)  # one copy; the blocks below are views of it
        out, j = [], 0
        for size, shape in zip(self.sizes, self.shapes, strict=True):
            block = res[j:j + size]
            out.append(block.reshape(shape, order="F") if shape[1] > 1 else block)
            j += size
        return out


class CoupledKernels:
    """Forward dynamics and the hybrid law for one environment, robot size and mode mix.

    Args:
        env: the environment model (its symbolic terms are reused).
        n: number of robot joints.
        motion_mask: per dynamic coordinate, True where driven by motion.
        objective: the name of a redundancy objective (:data:`OBJECTIVES`).
    """

    def __init__(self, env: EnvironmentModel, n: int, motion_mask: ArrayLike,
                 objective: str) -> None:
        self.env, self.n = env, n
        self.objective = objective_named(objective)
        k, d, e = env.k, env.d, env.e
        self.motion_mask = np.asarray(motion_mask, dtype=bool)
        sym = env.symbolic_terms()
        s, sd, p = env.s_symbol, env.sdot_symbol, env.p_symbol
        B, nv = ca.SX.sym("B", n, n), ca.SX.sym("n", n)
        J, Jdq = ca.SX.sym("J", 6, n), ca.SX.sym("Jdq", 6)
        T, Y_A, Y_R, B_E, n_E = sym.T, sym.Y_A, sym.Y_R, sym.B_E, sym.n_E
        T_K = ca.horzcat(*[T[:, i] for i in range(k)]) if k else ca.SX(6, 0)
        T_D = ca.horzcat(*[T[:, i] for i in range(k, e)]) if d else ca.SX(6, 0)
        robot_in = [B, nv, J, Jdq, s, sd]

        def coupled(extra: ca.SX) -> tuple[ca.SX, ...]:
            """B⁻¹[Jᵀ n extra], Λ⁻¹ = J B⁻¹ Jᵀ, m (24a), Q (24b), B_E⁻¹."""
            X = ca.solve(B, ca.horzcat(J.T, nv, extra))
            BinvJt, Binv_n, Binv_x = X[:, :6], X[:, 6], X[:, 7:]
            Linv = ca.mtimes(J, BinvJt)
            BE_inv = ca.solve(B_E, ca.SX.eye(d)) if d else ca.SX(0, 0)
            TDB = ca.mtimes(T_D, BE_inv)
            m = Jdq - sym.Tdot_sdot - ca.mtimes(J, Binv_n)
            if d:
                m = m + ca.mtimes(TDB, n_E)
            active = ca.mtimes(ca.mtimes(TDB, T_D.T) + Linv, Y_A) if d else ca.SX(6, 0)
            Q = ca.horzcat(active, ca.mtimes(Linv, Y_R), T_K)
            return BinvJt, Binv_n, Binv_x, Linv, m, Q, BE_inv

        def dynamics(u: ca.SX) -> list[ca.SX]:
            """(26)–(29) under torques u."""
            BinvJt, Binv_n, Binv_u, _, m, Q, BE_inv = coupled(u)
            x = ca.solve(Q, m + ca.mtimes(J, Binv_u))
            lam_A, lam_R, sdd_K = (_rows(x, range(d)), _rows(x, range(d, 6 - k)),
                                   _rows(x, range(6 - k, 6)))
            F = ca.mtimes(Y_A, lam_A) + ca.mtimes(Y_R, lam_R)
            qdd = Binv_u - Binv_n - ca.mtimes(BinvJt, F)
            sdd_D = ca.mtimes(BE_inv, ca.mtimes(T_D.T, F) - n_E) if d else ca.SX(0, 1)
            power = ca.vertcat(ca.dot(ca.mtimes(T, sd), F), sym.dissipated_power)
            return [qdd, ca.vertcat(sdd_K, sdd_D), lam_A, lam_R, F, power]

        u = ca.SX.sym("u", n)
        self._forward = _Kernel("forward_dynamics", [*robot_in, u, p], dynamics(u))
        self._coupling = _Kernel("coupling_matrix", [*robot_in, p], [coupled(ca.SX(n, 0))[5]])

        # The hybrid law: commanded s̈ (PD + hold acceleration + bias), profiles of λ.
        s_ref, sd_ref, sdd_ref = ca.SX.sym("s_ref", e), ca.SX.sym("sd_ref", e), ca.SX.sym(
            "sdd_ref", e)
        gains = ca.SX.sym("gains", 2)  # kp, kd
        lam_A_in, lam_R_in = ca.SX.sym("lam_A", d), ca.SX.sym("lam_R", 6 - e)
        q, qdot = ca.SX.sym("q", n), ca.SX.sym("qdot", n)
        w = ca.SX.sym("objective_inputs", self.objective.input_size(n))
        sdd_cmd = sdd_ref + gains[1] * (sd_ref - sd) + gains[0] * (s_ref - s)
        sdd_K = _rows(sdd_cmd, range(k))
        lam_A, sdd_D, _ = environment_mix(T_D, Y_A, B_E, n_E, self.motion_mask,
                                          _rows(sdd_cmd, range(k, e)), lam_A_in)
        sdd_cmd = ca.vertcat(sdd_K, sdd_D)
        F = ca.mtimes(Y_A, lam_A) + ca.mtimes(Y_R, lam_R_in)
        BinvJt, _, _, _, m, Q, _ = coupled(ca.SX(n, 0))
        rhs = ca.mtimes(Q, ca.vertcat(lam_A, lam_R_in, sdd_K)) - m
        A = BinvJt.T
        W, W_inv, u_ref = self.objective.cost(RobotState(q, qdot, B, nv, J, F), w)
        # The weighted least-norm u of A u = rhs: u_ref + W⁻¹Aᵀ (A W⁻¹Aᵀ)⁻¹ (rhs − A u_ref).
        X = ca.mtimes(W_inv, A.T)
        u_cf = u_ref + ca.mtimes(X, ca.solve(ca.mtimes(A, X), rhs - ca.mtimes(A, u_ref)))
        self._control = _Kernel(
            "hybrid_law", [*robot_in, s_ref, sd_ref, sdd_ref, gains, lam_A_in, lam_R_in, q, qdot,
                           w, p],
            [u_cf, A, rhs, W, u_ref, lam_A, lam_R_in, sdd_cmd, F, Q])

    def rebound(self, env: EnvironmentModel) -> CoupledKernels:
        """These kernels for ``env``, an environment of the same expressions with other
        numbers (its parameters are inputs of the kernels): nothing is built."""
        new = copy.copy(self)
        new.env = env
        return new

    def forward(self, rt: RobotTerms, s: ArrayLike, sdot: ArrayLike, u: ArrayLike
                ) -> tuple[ForwardDynamics, Array]:
        """(26)–(29) under u, and the powers (vᵀF [W], dissipated by the environment [W])."""
        qdd, sdd, lam_A, lam_R, F, power = self._forward(rt.B, rt.n, rt.J, rt.Jdot_qdot, s,
                                                         sdot, u, self.env.p_values)
        return ForwardDynamics(qdd, sdd, lam_A, lam_R, F), power

    def coupling_matrix(self, rt: RobotTerms, s: ArrayLike, sdot: ArrayLike) -> Array:
        """Q (24b) at the state (NaN or inf where B or B_E is singular)."""
        return self._coupling(rt.B, rt.n, rt.J, rt.Jdot_qdot, s, sdot, self.env.p_values)[0]

    def control(self, rt: RobotTerms, s: ArrayLike, sdot: ArrayLike, s_ref: ArrayLike,
                sdot_ref: ArrayLike, sddot_ref: ArrayLike, kp: float, kd: float,
                lambda_A: ArrayLike, lambda_R: ArrayLike, q: ArrayLike, qdot: ArrayLike,
                objective_inputs: ArrayLike) -> ControlKernelOutput:
        """The hybrid law (33)/(39) with the closed-form right inverse of J B⁻¹ at (q, q̇)."""
        out = self._control(rt.B, rt.n, rt.J, rt.Jdot_qdot, s, sdot, s_ref, sdot_ref, sddot_ref,
                            (kp, kd), lambda_A, lambda_R, q, qdot, objective_inputs,
                            self.env.p_values)
        return ControlKernelOutput(*out)
