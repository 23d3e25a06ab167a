"""The desired trajectory sample by sample in numpy: the package's implementation before
:func:`hybridtask.run.reference.reference_blocks` (RK4 in Python, the mix (14b) by an SVD
and a solve), kept as the oracle of tests/test_reference_blocks.py and tests/law_oracle.py.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybridtask.errors import SingularEnvironmentError
from hybridtask.model.environment import EnvironmentModel, EnvironmentTerms
from hybridtask.run.reference import ReferenceSample, TaskProfiles

Array = NDArray[np.float64]


def solve_environment_mix(
    env: EnvironmentTerms, k: int, motion_mask: NDArray[np.bool_], sddot_D: ArrayLike,
    lambda_A: ArrayLike,
) -> tuple[Array, Array]:
    """Complete (λ_A, s̈_D) from (14b): known s̈_D where motion, known λ_A where force.

    Solves (T_DᵀY_A) λ_A − B_E s̈_D = n_E for the d unknowns; returns (λ_A, s̈_D).
    """
    lam = np.array(lambda_A, dtype=float)
    acc = np.array(sddot_D, dtype=float)
    d = len(motion_mask)
    if d == 0:
        return lam, acc
    A = env.T[:, k:].T @ env.Y_A
    M, F = motion_mask, ~motion_mask
    lhs = np.column_stack((A[:, M], -env.B_E[:, F]))
    rhs = env.n_E - A[:, F] @ lam[F] + env.B_E[:, M] @ acc[M]
    sv = np.linalg.svd(lhs, compute_uv=False)
    if not sv[-1] > 1e-12 * max(sv[0], 1e-300):
        raise SingularEnvironmentError(
            f"[T_DᵀY_A (motion columns), −B_E (force columns)] is singular (σ = "
            f"{np.array2string(sv, precision=3)}): the active directions do no work on s_D "
            "(T_DᵀY_A singular) or B_E is not positive definite")
    z = np.linalg.solve(lhs, rhs)
    n_m = int(M.sum())
    lam[M] = z[:n_m]
    acc[F] = z[n_m:]
    return lam, acc


def reference_trajectory(
    profiles: TaskProfiles, env: EnvironmentModel, *, rate: float | None = None,
    forces: bool = True,
) -> Iterator[ReferenceSample]:
    """The desired trajectory at every sample; force-driven s_D integrated by RK4.

    With ``forces=False`` and no force-driven coordinate, λ_A of motion-driven coordinates
    (36) is not computed (NaN): the environment is then not evaluated at all.
    """
    rate = profiles.rate if rate is None else rate
    h = 1.0 / rate
    n = round(profiles.duration * rate) + 1
    k, _d = env.k, env.d
    M = profiles.motion_mask
    free = np.concatenate((np.zeros(k, dtype=bool), ~M))  # force-driven coordinates in s
    s = env.s0.copy()
    sd = env.sdot0.copy()

    evaluate = forces or bool(free.any())
    motion_names = [(i, profiles.motion[name]) for i, name in enumerate(env.names)
                    if name in profiles.motion]

    def prescribed(t: float) -> tuple[Array, Array, Array, Array, Array]:
        ps, pv, pa = np.zeros(env.e), np.zeros(env.e), np.zeros(env.e)
        for i, profile in motion_names:
            x = profile.at(t)
            ps[i], pv[i], pa[i] = x.value, x.rate, x.acceleration
        lam_A = np.array([profiles.force[a].at(t).value if a in profiles.force else np.nan
                          for a in env.active_names])
        lam_R = np.array([profiles.force[r].at(t).value for r in env.reaction_names])
        return ps, pv, pa, lam_A, lam_R

    def velocities(t: float) -> Array:
        v = np.zeros(env.e)
        for i, profile in motion_names:
            v[i] = profile.at(t).rate
        return v

    def accelerations(t: float, s_free: Array, sd_free: Array) -> tuple[Array, ...]:
        ps, pv, pa, lam_A, lam_R = prescribed(t)
        ss, ssd = ps.copy(), pv.copy()
        ss[free], ssd[free] = s_free, sd_free
        if not evaluate:
            return ss, ssd, pa, np.full(env.d, np.nan), lam_R, lam_A
        terms = env.terms(ss, ssd)
        lam, acc_D = solve_environment_mix(terms, k, M, pa[k:], np.nan_to_num(lam_A))
        acc = pa.copy()
        acc[k:] = acc_D
        return ss, ssd, acc, lam, lam_R, lam_A

    # With the torque held over [t, t + h] (zero-order hold), the acceleration to command is
    # the interval's mean (ṡ(t + h) − ṡ(t)) / h, not s̈(t): commanding s̈(t) lags by h/2 and
    # costs a tracking error ~ jerk·h / (2 kp).
    for i in range(n):
        t = i * h
        try:
            ss, ssd, acc, lam, lam_R, lam_A = accelerations(t, s[free], sd[free])
        except SingularEnvironmentError as e:
            raise SingularEnvironmentError(e.detail, t) from None
        s, sd = ss, ssd
        hold = acc.copy()
        hold[~free] = (velocities(t + h)[~free] - ssd[~free]) / h
        yield ReferenceSample(t, s.copy(), sd.copy(), acc, lam, lam_R, lam_A, hold)
        if free.any():  # RK4 on the force-driven coordinates
            x0, v0 = s[free], sd[free]
            a1 = acc[free]
            a2 = accelerations(t + h / 2, x0 + h / 2 * v0, v0 + h / 2 * a1)[2][free]
            v2 = v0 + h / 2 * a1
            a3 = accelerations(t + h / 2, x0 + h / 2 * v2, v0 + h / 2 * a2)[2][free]
            v3 = v0 + h / 2 * a2
            v4 = v0 + h * a3
            a4 = accelerations(t + h, x0 + h * v3, v4)[2][free]
            s[free] = x0 + h / 6 * (v0 + 2 * v2 + 2 * v3 + v4)
            sd[free] = v0 + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
