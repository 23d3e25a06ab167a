"""The torque QP of SPEC §7 ((JB⁻¹)* as a QP, paper (33), (39)) against independent solves."""

from __future__ import annotations

import itertools

import numpy as np
import osqp
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from hybridtask.control.torque_qp import Formulation, TorqueQP, TorqueSolution
from hybridtask.errors import NumericalError

WIDE = 1e6  # [N·m], limits that never bind


def spd(rng: np.random.Generator, k: int, cond: float = 10.0) -> np.ndarray:
    """A random symmetric positive definite k×k matrix with condition number ``cond``."""
    Q, _ = np.linalg.qr(rng.standard_normal((k, k)))
    return Q @ np.diag(np.geomspace(1.0, cond, k)) @ Q.T


def problem(rng: np.random.Generator, n: int, m: int = 6):
    """A = J B⁻¹ from a random SPD B and a random J, with b, an SPD W and u_ref."""
    B = spd(rng, n, 20.0)
    J = rng.standard_normal((m, n))
    A = J @ np.linalg.inv(B)
    b = 5.0 * rng.standard_normal(m)
    W = spd(rng, n, 5.0)
    u_ref = rng.standard_normal(n)
    return A, b, W, u_ref


def kkt_solve(A, b, W, u_ref, fixed=(), values=()):
    """The equality-constrained QP with joints ``fixed`` at ``values``: full KKT system.

    Unknowns (u, λ, μ): W u + Aᵀλ + Eᵀμ = W u_ref, A u = b, E u = values.
    """
    m, n = A.shape
    f = len(fixed)
    E = np.zeros((f, n))
    for row, j in enumerate(fixed):
        E[row, j] = 1.0
    K = np.block(
        [
            [W, A.T, E.T],
            [A, np.zeros((m, m)), np.zeros((m, f))],
            [E, np.zeros((f, m)), np.zeros((f, f))],
        ]
    )
    rhs = np.concatenate((W @ u_ref, b, np.asarray(values, dtype=float)))
    sol = np.linalg.solve(K, rhs)
    sol = sol + np.linalg.solve(K, rhs - K @ sol)  # one step of iterative refinement
    return sol[:n], sol[n : n + m], sol[n + m :]


def enumerate_optimum(A, b, W, u_ref, lo, hi):
    """The exact optimum by enumerating every face (each joint free, at u_min or at u_max).

    Returns the feasible face solution of least objective and its bound multipliers.
    """
    m, n = A.shape
    best = None
    for choice in itertools.product((0, -1, 1), repeat=n):
        fixed = [j for j in range(n) if choice[j]]
        if n - len(fixed) < m:
            continue
        values = [hi[j] if choice[j] > 0 else lo[j] for j in fixed]
        try:
            u, _, mu = kkt_solve(A, b, W, u_ref, fixed, values)
        except np.linalg.LinAlgError:
            continue
        tol = 1e-9 * np.maximum(1.0, np.maximum(np.abs(lo), np.abs(hi)))
        if np.any(u > hi + tol) or np.any(u < lo - tol):
            continue
        cost = 0.5 * (u - u_ref) @ W @ (u - u_ref)
        if best is None or cost < best[0]:
            best = (
                cost,
                u,
                dict(zip(fixed, mu * np.sign([choice[j] for j in fixed]), strict=True)),
            )
    assert best is not None, "no feasible face"
    return best[1], best[2]


def assert_kkt(sol: TorqueSolution, A, b, W, u_ref, lo, hi, tol: float = 1e-8) -> None:
    """Independent optimality certificate: multipliers by least squares, then their signs."""
    u = sol.u
    n = u.size
    upper = [j for j in range(n) if abs(u[j] - hi[j]) <= 1e-9 * max(1.0, abs(hi[j]))]
    lower = [j for j in range(n) if abs(u[j] - lo[j]) <= 1e-9 * max(1.0, abs(lo[j]))]
    cols = [A.T] + [np.eye(n)[:, [j]] for j in upper] + [-np.eye(n)[:, [j]] for j in lower]
    G = np.hstack(cols)
    g = W @ (u - u_ref)
    mult, *_ = np.linalg.lstsq(G, -g, rcond=None)
    scale = max(1.0, np.abs(g).max())
    assert np.abs(G @ mult + g).max() <= tol * scale, "stationarity"
    assert np.all(mult[A.shape[0] :] >= -tol * scale), "bound multiplier sign"
    assert np.linalg.norm(A @ u - b) <= tol
    assert np.all(u <= hi + 1e-9) and np.all(u >= lo - 1e-9)


def cut_bounds(u_star: np.ndarray, joints, margin: float = 0.3):
    """Finite limits well clear of u*, except the given joints' limit ``margin`` inside u*."""
    hi = 2.0 * np.abs(u_star) + 50.0
    lo = -hi
    for j in joints:
        if u_star[j] >= 0:
            hi[j] = u_star[j] - margin
        else:
            lo[j] = u_star[j] + margin
    return lo, hi


# -- closed form -----------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(5))
def test_square_equals_linear_solve(seed: int) -> None:
    rng = np.random.default_rng(seed)
    A, b, W, u_ref = problem(rng, 6)
    sol = TorqueQP(6, np.full(6, -WIDE), np.full(6, WIDE)).solve(A, b, W, u_ref)
    expected = np.linalg.solve(A, b)
    assert sol.status == "solved_closed_form"
    assert sol.solved
    np.testing.assert_allclose(sol.u, expected, rtol=0, atol=1e-10)
    np.testing.assert_array_equal(sol.u, sol.unconstrained)
    assert sol.equality_residual <= 1e-10
    assert sol.iterations == 0
    assert sol.active_bounds == ()


@pytest.mark.parametrize("seed", range(5))
def test_redundant_closed_form_equals_kkt(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    A, b, W, u_ref = problem(rng, 7)
    sol = TorqueQP(7, np.full(7, -WIDE), np.full(7, WIDE)).solve(A, b, W, u_ref)
    u_kkt, _, _ = kkt_solve(A, b, W, u_ref)
    assert sol.status == "solved_closed_form"
    assert sol.solved
    np.testing.assert_allclose(sol.u, u_kkt, rtol=0, atol=1e-10)
    assert sol.equality_residual <= 1e-12 * max(1.0, float(np.linalg.norm(b)))
    assert sol.bound_violation == 0.0
    assert sol.iterations == 0


def test_objectives_of_spec() -> None:
    """Minimum torque (W = I, u_ref = 0) and minimum acceleration deviation (W = B⁻¹)."""
    rng = np.random.default_rng(7)
    n = 7
    B = spd(rng, n, 20.0)
    J = rng.standard_normal((6, n))
    Binv = np.linalg.inv(B)
    A = J @ Binv
    b = rng.standard_normal(6)
    qp = TorqueQP(n, np.full(n, -WIDE), np.full(n, WIDE))
    u_min_torque = qp.solve(A, b, np.eye(n), np.zeros(n)).u
    np.testing.assert_allclose(u_min_torque, np.linalg.pinv(A) @ b, atol=1e-10)
    u_min_acc = qp.solve(A, b, Binv, np.zeros(n)).u
    # minimum ‖u‖²_{B⁻¹} (the acceleration B⁻¹u closest to zero) subject to A u = b
    np.testing.assert_allclose(u_min_acc, kkt_solve(A, b, Binv, np.zeros(n))[0], atol=1e-10)


# -- bounds active: OSQP + refinement ----------------------------------------------------------


FORMULATIONS: tuple[Formulation, ...] = ("full", "nullspace")


@pytest.mark.parametrize("formulation", FORMULATIONS)
@pytest.mark.parametrize(
    ("seed", "n", "joints"),
    [(0, 7, 1), (1, 7, 1), (2, 7, 1), (5, 7, 1), (3, 8, 2), (4, 8, 2), (6, 9, 3)],
)
def test_cut_bound_matches_enumeration(
    seed: int, n: int, joints: int, formulation: Formulation
) -> None:
    rng = np.random.default_rng(200 + seed)
    A, b, W, u_ref = problem(rng, n)
    u_star = kkt_solve(A, b, W, u_ref)[0]
    order = np.argsort(-np.abs(u_star - u_ref))
    cut = sorted(int(j) for j in order[:joints])
    lo, hi = cut_bounds(u_star, cut)
    sol = TorqueQP(n, lo, hi, formulation=formulation).solve(A, b, W, u_ref)
    reference, multipliers = enumerate_optimum(A, b, W, u_ref, lo, hi)

    assert sol.status == "solved"
    assert sol.solved
    assert sol.iterations > 0
    assert sol.equality_residual <= 1e-8
    assert sol.bound_violation <= 1e-9
    np.testing.assert_allclose(sol.u, reference, rtol=0, atol=1e-7)
    assert set(sol.active_bounds) == set(multipliers)
    if joints == 1:
        assert sol.active_bounds == tuple(cut)
    assert all(mu >= -1e-9 for mu in multipliers.values())
    np.testing.assert_allclose(sol.unconstrained, u_star, atol=1e-10)
    assert_kkt(sol, A, b, W, u_ref, lo, hi)


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_cut_from_below_is_the_lower_bound(formulation: Formulation) -> None:
    rng = np.random.default_rng(31)
    n = 7
    A, b, W, u_ref = problem(rng, n)
    u_star = kkt_solve(A, b, W, u_ref)[0]
    j = int(np.argmin(u_star))
    assert u_star[j] < 0
    lo, hi = cut_bounds(u_star, [j])
    sol = TorqueQP(n, lo, hi, formulation=formulation).solve(A, b, W, u_ref)
    assert sol.status == "solved"
    assert sol.active_bounds == (j,)
    assert sol.u[j] == lo[j]
    np.testing.assert_allclose(sol.u, enumerate_optimum(A, b, W, u_ref, lo, hi)[0], atol=1e-7)


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_infinite_and_locked_limits(formulation: Formulation) -> None:
    """±inf means no limit; u_min = u_max locks a joint's torque."""
    rng = np.random.default_rng(41)
    n = 8
    A, b, W, u_ref = problem(rng, n)
    u_star = kkt_solve(A, b, W, u_ref)[0]
    j = int(np.argmax(np.abs(u_star)))
    k = (j + 3) % n
    lo = np.full(n, -np.inf)
    hi = np.full(n, np.inf)
    lo[k] = hi[k] = u_star[k] + 1.0  # locked
    if u_star[j] > 0:
        hi[j] = u_star[j] - 0.5
    else:
        lo[j] = u_star[j] + 0.5
    sol = TorqueQP(n, lo, hi, formulation=formulation).solve(A, b, W, u_ref)
    finite_lo = np.where(np.isfinite(lo), lo, -1e9)
    finite_hi = np.where(np.isfinite(hi), hi, 1e9)
    reference = enumerate_optimum(A, b, W, u_ref, finite_lo, finite_hi)[0]
    assert sol.status == "solved"
    assert sol.u[k] == lo[k]
    assert sol.equality_residual <= 1e-8
    np.testing.assert_allclose(sol.u, reference, rtol=0, atol=1e-7)
    assert k in sol.active_bounds


# -- infeasible --------------------------------------------------------------------------------


def test_square_infeasible_is_reported_not_clipped() -> None:
    rng = np.random.default_rng(11)
    A, b, W, u_ref = problem(rng, 6)
    u_star = np.linalg.solve(A, b)
    limit = 0.5 * np.abs(u_star)
    sol = TorqueQP(6, -limit, limit).solve(A, b, W, u_ref)
    assert not sol.solved
    assert sol.status == "infeasible"
    np.testing.assert_allclose(sol.u, u_star, atol=1e-10)
    np.testing.assert_array_equal(sol.u, sol.unconstrained)
    assert sol.bound_violation == pytest.approx(np.max(np.abs(u_star) - limit))
    assert sol.active_bounds == tuple(range(6))  # every joint beyond its limit


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_redundant_infeasible_detected_by_osqp(formulation: Formulation) -> None:
    rng = np.random.default_rng(12)
    n = 7
    A, b, W, u_ref = problem(rng, n)
    u_star = kkt_solve(A, b, W, u_ref)[0]
    limit = np.full(n, 1e-2)
    sol = TorqueQP(n, -limit, limit, formulation=formulation).solve(A, b, W, u_ref)
    assert not sol.solved
    assert sol.status == "infeasible"
    assert sol.iterations > 0
    np.testing.assert_allclose(sol.u, u_star, atol=1e-10)
    assert sol.bound_violation > 0
    assert not lp_feasible(A, b, -limit, limit)


# -- a trajectory: warm start --------------------------------------------------------------------


def trajectory(samples: int = 200, n: int = 7, seed: int = 5):
    """Slowly varying (A, b, W, u_ref) like a 1 kHz trajectory, and limits that bind sometimes.

    Joint 0's upper and joint 3's lower limit cut the unconstrained torque in part of the
    trajectory; the other limits are finite but clear of it.
    """
    rng = np.random.default_rng(seed)
    B0, dB = spd(rng, n, 20.0), 0.05 * spd(rng, n, 2.0)
    J0, dJ = rng.standard_normal((6, n)), 0.2 * rng.standard_normal((6, n))
    b0, db = 5.0 * rng.standard_normal(6), 3.0 * rng.standard_normal(6)
    W = spd(rng, n, 5.0)
    r0, dr = rng.standard_normal(n), 0.5 * rng.standard_normal(n)
    out = []
    for i in range(samples):
        t = i / samples
        s = np.sin(2.0 * np.pi * t)
        A = (J0 + s * dJ) @ np.linalg.inv(B0 + s * dB)
        out.append((A, b0 + np.sin(4.0 * np.pi * t) * db, W, r0 + s * dr))
    u_star = np.array([kkt_solve(*p)[0] for p in out])
    hi = 3.0 * np.abs(u_star).max(axis=0) + 50.0
    lo = -hi
    hi[0] = np.quantile(u_star[:, 0], 0.7)
    lo[3] = np.quantile(u_star[:, 3], 0.2)
    return out, lo, hi


@pytest.mark.parametrize("formulation", FORMULATIONS)
@pytest.mark.parametrize("seed", [5, 9, 11])
def test_trajectory_warm_start(seed: int, formulation: Formulation) -> None:
    problems, lo, hi = trajectory(seed=seed)
    qp = TorqueQP(7, lo, hi, formulation=formulation)
    warm_iters, cold_iters, statuses, cold_failures = [], [], [], []
    for A, b, W, u_ref in problems:
        sol = qp.solve(A, b, W, u_ref)
        statuses.append(sol.status)
        assert sol.solved, sol.status
        assert sol.equality_residual <= 1e-8
        assert sol.bound_violation <= 1e-9
        assert_kkt(sol, A, b, W, u_ref, lo, hi)
        if sol.status == "solved":
            warm_iters.append(sol.iterations)
            cold = TorqueQP(7, lo, hi, formulation=formulation).solve(A, b, W, u_ref)
            cold_iters.append(cold.iterations)
            if cold.status == "solved":
                np.testing.assert_allclose(sol.u, cold.u, rtol=0, atol=1e-9)
            else:
                cold_failures.append(cold.status)
    if formulation == "nullspace":
        assert cold_failures == []
        assert max(warm_iters) <= 1000
    osqp_samples = statuses.count("solved")
    assert 20 <= osqp_samples <= 180, "the limits should bind sometimes, not always"
    print(
        f"\n{formulation} seed {seed}: {osqp_samples}/{len(problems)} samples by OSQP; warm "
        f"iterations first {warm_iters[0]}, median {np.median(warm_iters):.0f}, "
        f"max {max(warm_iters)}, total {sum(warm_iters)}; cold (fresh TorqueQP) median "
        f"{np.median(cold_iters):.0f}, max {max(cold_iters)}, total {sum(cold_iters)}, "
        f"not solved {cold_failures}"
    )


def lp_feasible(A, b, lo, hi) -> bool:
    res = linprog(np.zeros(A.shape[1]), A_eq=A, b_eq=b, bounds=list(zip(lo, hi, strict=True)))
    return bool(res.status == 0)


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_trajectory_with_infeasible_samples(formulation: Formulation) -> None:
    """Samples where the limits cannot meet A u = b are certified; the others still solve."""
    problems, lo, hi = trajectory(seed=10)
    qp = TorqueQP(7, lo, hi, formulation=formulation)
    infeasible = 0
    for A, b, W, u_ref in problems:
        sol = qp.solve(A, b, W, u_ref)
        if sol.status == "infeasible":
            infeasible += 1
            assert not sol.solved
            assert not lp_feasible(A, b, lo, hi)
            np.testing.assert_array_equal(sol.u, sol.unconstrained)
        elif formulation == "nullspace" or sol.solved:
            assert sol.solved, sol.status
            assert sol.equality_residual <= 1e-8
            assert_kkt(sol, A, b, W, u_ref, lo, hi)
    assert infeasible >= 10


# -- KKT stationarity for random data ------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(6, 9),
    m=st.integers(1, 6),
    cond_W=st.floats(1.0, 1e4),
    scale_b=st.floats(1e-3, 1e3),
)
def test_stationarity_hypothesis(seed: int, n: int, m: int, cond_W: float, scale_b: float) -> None:
    rng = np.random.default_rng(seed)
    W = spd(rng, n, cond_W)
    A = rng.standard_normal((m, n)) @ np.linalg.inv(spd(rng, n, 10.0))
    b = scale_b * rng.standard_normal(m)
    u_ref = rng.standard_normal(n)
    sol = TorqueQP(n, np.full(n, -1e9), np.full(n, 1e9)).solve(A, b, W, u_ref)
    assert sol.status == "solved_closed_form"
    g = W @ (sol.u - u_ref)
    # the component of W(u − u_ref) orthogonal to range(Aᵀ) must vanish
    Q, _ = np.linalg.qr(A.T)
    off_range = g - Q @ (Q.T @ g)
    assert np.linalg.norm(off_range) <= 1e-8 * max(1.0, float(np.linalg.norm(g)))
    assert sol.equality_residual <= 1e-12 * max(1.0, float(np.linalg.norm(b)))


# -- reproducibility, silence, errors --------------------------------------------------------------


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_same_inputs_same_bits(formulation: Formulation) -> None:
    problems, lo, hi = trajectory(samples=40)
    runs = []
    for _ in range(2):
        qp = TorqueQP(7, lo, hi, formulation=formulation)
        runs.append([qp.solve(*p) for p in problems])
    for first, second in zip(*runs, strict=True):
        assert first.u.tobytes() == second.u.tobytes()
        assert first.status == second.status
        assert first.iterations == second.iterations
    assert any(s.status == "solved" for s in runs[0])


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_no_output(capfd: pytest.CaptureFixture[str], formulation: Formulation) -> None:
    problems, lo, hi = trajectory(samples=30)
    qp = TorqueQP(7, lo, hi, formulation=formulation)
    for p in problems:
        qp.solve(*p)
    TorqueQP(7, np.full(7, -1e-3), np.full(7, 1e-3), formulation=formulation).solve(*problems[0])
    out, err = capfd.readouterr()
    assert out == "" and err == ""


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_osqp_set_up_once(monkeypatch: pytest.MonkeyPatch, formulation: Formulation) -> None:
    calls = {"setup": 0, "update": 0}
    setup, update = osqp.OSQP.setup, osqp.OSQP.update

    def counting_setup(self, *args, **kwargs):
        calls["setup"] += 1
        return setup(self, *args, **kwargs)

    def counting_update(self, **kwargs):
        calls["update"] += 1
        return update(self, **kwargs)

    monkeypatch.setattr(osqp.OSQP, "setup", counting_setup)
    monkeypatch.setattr(osqp.OSQP, "update", counting_update)
    problems, lo, hi = trajectory(samples=60)
    qp = TorqueQP(7, lo, hi, formulation=formulation)
    statuses = [qp.solve(*p).status for p in problems]
    assert calls["setup"] == 1
    assert calls["update"] == statuses.count("solved") - (statuses[0] == "solved")


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_osqp_error_is_numerical_error(
    monkeypatch: pytest.MonkeyPatch, formulation: Formulation
) -> None:
    rng = np.random.default_rng(3)
    A, b, W, u_ref = problem(rng, 7)
    u_star = kkt_solve(A, b, W, u_ref)[0]
    lo, hi = cut_bounds(u_star, [int(np.argmax(np.abs(u_star)))])

    def broken(self, raise_error=None):
        raise RuntimeError("boom")

    monkeypatch.setattr(osqp.OSQP, "solve", broken)
    with pytest.raises(NumericalError) as info:
        TorqueQP(7, lo, hi, formulation=formulation).solve(A, b, W, u_ref)
    assert info.value.what == "torque QP"
    assert isinstance(info.value.__cause__, RuntimeError)

    def broken_setup(self, *args, **kwargs):
        raise ValueError("bad data")

    monkeypatch.setattr(osqp.OSQP, "setup", broken_setup)
    with pytest.raises(NumericalError, match="setup") as info:
        TorqueQP(7, lo, hi, formulation=formulation).solve(A, b, W, u_ref)
    assert isinstance(info.value.__cause__, ValueError)


def test_bad_data() -> None:
    rng = np.random.default_rng(4)
    A, b, W, u_ref = problem(rng, 7)
    qp = TorqueQP(7, np.full(7, -WIDE), np.full(7, WIDE))
    with pytest.raises(NumericalError, match="not positive definite"):
        qp.solve(A, b, -np.eye(7), u_ref)
    A_rank5 = A.copy()
    A_rank5[5] = A_rank5[4]
    with pytest.raises(NumericalError, match="full row rank"):
        qp.solve(A_rank5, b, W, u_ref)
    with pytest.raises(NumericalError, match="not finite"):
        qp.solve(A, np.full(6, np.nan), W, u_ref)
    with pytest.raises(ValueError, match="shape"):
        qp.solve(A[:, :6], b, W, u_ref)
    qp.solve(A, b, W, u_ref)
    with pytest.raises(ValueError, match="rows"):
        qp.solve(A[:5], b[:5], W, u_ref)
    with pytest.raises(ValueError, match="u_min > u_max"):
        TorqueQP(2, [1.0, 0.0], [0.0, 1.0])
    with pytest.raises(ValueError, match="shape"):
        TorqueQP(3, [0.0, 0.0], [1.0, 1.0])
