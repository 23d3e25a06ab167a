"""The coupled robot–environment model in readable numpy (a test oracle; paper §III,
docs/model.md#the-coupled-model). The package computes the same compiled
(hybridtask.model.coupled_kernels); tests compare the two.

Given the robot's terms (B, n, J, J̇q̇) and the environment's (T, Ṫṡ, Y_R, Y_A, B_E, n_E) at
one state, this module forms m and Q of (24), solves the forward dynamics (25)–(29), forms
the motion form Q̂, m̂ of (37)–(38), and measures jamming (Remark 7) and h = rank[J T] (30).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybridtask.model.coupled_kernels import ForwardDynamics
from hybridtask.model.environment import EnvironmentTerms
from hybridtask.model.robot import RobotTerms

Array = NDArray[np.float64]


class CoupledTerms(NamedTuple):
    """Q (24b), m (24a) and the products they share, at one state."""

    Q: Array  # 6×6
    m: Array  # 6
    JBinv: Array  # 6×n, J B⁻¹
    Lambda_inv: Array  # 6×6, J B⁻¹ Jᵀ
    BE_inv: Array  # d×d
    Binv_n: Array  # n, B⁻¹ n


class Jamming(NamedTuple):
    """Remark 7: Q is nonsingular iff JᵀY_R has full column rank."""

    sigma_min_JtYR: float  # σ_min(JᵀY_R) (inf when Y_R is empty)
    cond_Q: float


def coupled_terms(robot: RobotTerms, env: EnvironmentTerms, k: int) -> CoupledTerms:
    """m (24a) = J̇q̇ − Ṫṡ + T_D B_E⁻¹ n_E − J B⁻¹ n and Q (24b)."""
    chol = np.linalg.cholesky(robot.B)
    # B⁻¹ [Jᵀ n] by one Cholesky factorization.
    rhs = np.column_stack((robot.J.T, robot.n))
    sol = np.linalg.solve(chol.T, np.linalg.solve(chol, rhs))
    JBinv = sol[:, :6].T  # (B⁻¹Jᵀ)ᵀ = J B⁻¹ since B is symmetric
    Binv_n = sol[:, 6]
    Lambda_inv = robot.J @ sol[:, :6]
    T_K, T_D = env.T[:, :k], env.T[:, k:]
    d = T_D.shape[1]
    if d:
        BE_inv = np.asarray(np.linalg.inv(env.B_E), dtype=np.float64)
        TD_BEinv = T_D @ BE_inv
        m = robot.Jdot_qdot - env.Tdot_sdot + TD_BEinv @ env.n_E - robot.J @ Binv_n
        active = (TD_BEinv @ T_D.T + Lambda_inv) @ env.Y_A
    else:
        BE_inv = np.zeros((0, 0))
        m = robot.Jdot_qdot - env.Tdot_sdot - robot.J @ Binv_n
        active = np.zeros((6, 0))
    Q = np.column_stack((active, Lambda_inv @ env.Y_R, T_K))
    return CoupledTerms(Q, m, JBinv, Lambda_inv, BE_inv, Binv_n)


def contact_wrench(env: EnvironmentTerms, lambda_A: ArrayLike, lambda_R: ArrayLike) -> Array:
    """F = Y_A λ_A + Y_R λ_R (16) [N, N·m]."""
    return np.asarray(env.Y_A @ np.asarray(lambda_A) + env.Y_R @ np.asarray(lambda_R))


def forward_dynamics(
    robot: RobotTerms, env: EnvironmentTerms, k: int, u: ArrayLike,
    coupled: CoupledTerms | None = None,
) -> ForwardDynamics:
    """Solve (25) for λ and s̈_K (26), then q̈ from (14a) and s̈_D from (14b)."""
    c = coupled if coupled is not None else coupled_terms(robot, env, k)
    u = np.asarray(u, dtype=float)
    x = np.linalg.solve(c.Q, c.m + c.JBinv @ u)
    d = env.Y_A.shape[1]
    r = env.Y_R.shape[1]
    lambda_A, lambda_R, sddot_K = x[:d], x[d:d + r], x[d + r:]
    F = contact_wrench(env, lambda_A, lambda_R)
    qddot = c.JBinv.T @ (-F) + np.linalg.solve(robot.B, u) - c.Binv_n
    T_D = env.T[:, k:]
    sddot_D = c.BE_inv @ (T_D.T @ F - env.n_E) if d else np.zeros(0)
    return ForwardDynamics(qddot, np.concatenate((sddot_K, sddot_D)), lambda_A, lambda_R, F)


def motion_form(
    robot: RobotTerms, env: EnvironmentTerms, k: int, coupled: CoupledTerms | None = None,
) -> tuple[Array, Array]:
    """Q̂ (37b) and m̂ (37a): Q̂ [s̈_D; λ_R; s̈_K] = m̂ + J B⁻¹ u (38)."""
    c = coupled if coupled is not None else coupled_terms(robot, env, k)
    T_K, T_D = env.T[:, :k], env.T[:, k:]
    d = T_D.shape[1]
    m_hat = robot.Jdot_qdot - env.Tdot_sdot - robot.J @ c.Binv_n
    if d:
        G = c.Lambda_inv @ env.Y_A @ np.linalg.inv(T_D.T @ env.Y_A)
        m_hat = m_hat - G @ env.n_E
        first = T_D + G @ env.B_E
    else:
        first = np.zeros((6, 0))
    Q_hat = np.column_stack((first, c.Lambda_inv @ env.Y_R, T_K))
    return Q_hat, m_hat


def jamming(robot: RobotTerms, env: EnvironmentTerms, coupled: CoupledTerms) -> Jamming:
    """σ_min(JᵀY_R) and cond(Q): small σ_min means reaction forces are not unique."""
    JtYR = robot.J.T @ env.Y_R
    sigma = float(np.linalg.svd(JtYR, compute_uv=False).min()) if JtYR.size else float("inf")
    return Jamming(sigma, float(np.linalg.cond(coupled.Q)))


def rank_J_T(robot: RobotTerms, env: EnvironmentTerms, tol: float = 1e-9) -> int:
    """h = rank [J T] (30)."""
    return int(np.linalg.matrix_rank(np.column_stack((robot.J, env.T)), tol=tol))
