"""Tests of the block forms of the per-sample checks: coupling residuals and conditioning."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from hybridtask.run.checks import (
    conditioning,
    conditioning_each,
    coupling_residuals,
    sigma_min_each,
)


def _stack(poses: list[pin.SE3]) -> tuple[np.ndarray, np.ndarray]:
    return np.array([M.translation for M in poses]), np.array([M.rotation for M in poses])


def _twists(rng: np.random.Generator, angles: np.ndarray, length: float) -> np.ndarray:
    """Twists (v, ω) with ‖ω‖ = angles [rad] and |vᵢ| ≤ length [m]."""
    axes = rng.standard_normal((len(angles), 3))
    axes /= np.linalg.norm(axes, axis=1)[:, None]
    return np.hstack([rng.uniform(-length, length, (len(angles), 3)), axes * angles[:, None]])


ANGLES = {  # name: (angles [rad], translation [m]) of log₆(M_k⁻¹ M_G)
    "random": (lambda rng, n: rng.uniform(0.0, np.pi, n), 1.0),
    "zero": (lambda rng, n: np.zeros(n), 0.0),
    "translation only": (lambda rng, n: np.zeros(n), 1.0),
    "tiny": (lambda rng, n: rng.uniform(0.0, 1e-9, n), 1e-9),
    "small": (lambda rng, n: rng.uniform(0.0, 1e-5, n), 1e-5),
    "series edge": (lambda rng, n: rng.uniform(0.5e-3, 2e-3, n), 1.0),
    "quarter turn": (lambda rng, n: np.full(n, np.pi / 2), 1.0),
    "near a half turn": (lambda rng, n: np.pi - rng.uniform(0.0, 1e-3, n), 1.0),
    "very near a half turn": (lambda rng, n: np.pi - rng.uniform(0.0, 1e-9, n), 1.0),
    "half turn": (lambda rng, n: np.full(n, np.pi), 1.0),
}


@pytest.mark.parametrize("case", list(ANGLES))
def test_coupling_residuals_equal_the_log_norm(case: str) -> None:
    """‖log₆(M_k⁻¹ M_G)‖ for M_G = M_k exp₆(ξ) is ‖ξ‖ (θ ≤ π): to 5e-15 of ‖ξ‖ and of
    Pinocchio's (whose acos loses up to ~1e-10 at some angles: compared to 1e-9 there)."""
    rng = np.random.default_rng(sorted(ANGLES).index(case))
    angles, length = ANGLES[case]
    xi = _twists(rng, angles(rng, 500), length)
    M_k = [pin.SE3.Random() for _ in range(len(xi))]
    M_G = [a * pin.exp6(pin.Motion(x)) for a, x in zip(M_k, xi, strict=True)]
    residuals = coupling_residuals(*_stack(M_k), *_stack(M_G))
    assert residuals.shape == (len(xi),)
    np.testing.assert_allclose(residuals, np.linalg.norm(xi, axis=1), rtol=0, atol=5e-15)
    pinocchio = [np.linalg.norm(pin.log6(a.actInv(b)).vector)
                 for a, b in zip(M_k, M_G, strict=True)]
    np.testing.assert_allclose(residuals, pinocchio, rtol=0,
                               atol=1e-9 if case in ("random", "series edge") else 5e-15)


def test_coupling_residual_is_zero_on_the_coupling_and_nan_when_not_finite() -> None:
    M = [pin.SE3.Random() for _ in range(3)]
    p, R = _stack(M)
    assert np.all(coupling_residuals(p, R, p, R) <= 5e-16)
    q = p.copy()
    q[1, 2] = np.nan
    residuals = coupling_residuals(p, R, q, R)
    assert math.isnan(residuals[1]) and np.all(np.isfinite(residuals[[0, 2]]))
    assert coupling_residuals(p[:0], R[:0], p[:0], R[:0]).shape == (0,)


def _with_singular_values(rng: np.random.Generator, sigma: np.ndarray, rows: int,
                          cols: int) -> np.ndarray:
    """Random matrices (N, rows, cols) with the given singular values (N, min(rows, cols))."""
    U = np.linalg.qr(rng.standard_normal((len(sigma), rows, rows)))[0]
    V = np.linalg.qr(rng.standard_normal((len(sigma), cols, cols)))[0]
    S = np.zeros((len(sigma), rows, cols))
    k = min(rows, cols)
    S[:, np.arange(k), np.arange(k)] = sigma
    return U @ S @ V


def _svd_smallest(A: np.ndarray) -> np.ndarray:
    return np.linalg.svd(A, compute_uv=False)[:, -1]


@pytest.mark.parametrize("n", [3, 6, 7, 9])
def test_sigma_min_equals_svd_at_every_conditioning(n: int) -> None:
    """Relative to the SVD's: 1e-9 down to σ_min = 1e-12 σ_max (the Gram matrix's eigenvalues
    alone would lose everything below ~1e-8 σ_max), 0 for a zero matrix."""
    rng = np.random.default_rng(n)
    N = 200
    k = min(6, n)
    sigma = rng.uniform(0.5, 2.0, (N, k))
    sigma[:, -1] = 0.4 * np.logspace(0, -12, N)
    A = _with_singular_values(rng, sigma, 6, n)
    A[0] = 0.0
    # a stack whose first matrix is singular is decomposed by SVD at once; reversed, its
    # first matrix is well conditioned: Gram matrices, the ill-conditioned ones by SVD
    for order in (slice(None), slice(None, None, -1)):
        got = sigma_min_each(A[order])[order]
        expected = _svd_smallest(A)
        assert got[0] == 0.0
        np.testing.assert_allclose(got[1:], expected[1:], rtol=1e-9, atol=0)
        np.testing.assert_allclose(got, sigma[:, -1] * (np.arange(N) > 0), rtol=1e-3, atol=0)
    assert np.all(np.isinf(sigma_min_each(np.zeros((4, 6, 0)))))


def test_conditioning_each_equals_svds() -> None:
    rng = np.random.default_rng(11)
    N = 120
    J = rng.standard_normal((N, 6, 7))
    sigma = rng.uniform(0.5, 2.0, (N, 6))
    sigma[:, -1] = 0.4 * np.logspace(0, -10, N)  # cond(Q) from ~1 to ~5e10
    Q = _with_singular_values(rng, sigma, 6, 6)
    Q[5] = 0.0
    Y_R = rng.standard_normal((N, 6, 2))
    values = conditioning_each(J, Q, Y_R)
    assert set(values) == {"sigma_min_J", "cond_Q", "sigma_min_JtYR"}
    np.testing.assert_allclose(values["sigma_min_J"], _svd_smallest(J), rtol=1e-9)
    s = np.linalg.svd(Q, compute_uv=False)
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = s[:, 0] / s[:, -1]
    assert values["cond_Q"][5] == math.inf
    finite = np.arange(N) != 5
    np.testing.assert_allclose(values["cond_Q"][finite], cond[finite], rtol=1e-6)
    well = finite & (cond < 1e3)
    np.testing.assert_allclose(values["cond_Q"][well], cond[well], rtol=1e-10)
    np.testing.assert_allclose(values["sigma_min_JtYR"],
                               _svd_smallest(np.swapaxes(J, 1, 2) @ Y_R), rtol=1e-9)
    one = conditioning(J[3], Q[3], Y_R[3])
    assert one == {name: float(v[3]) for name, v in values.items()}
    Q[7, 0, 0] = np.inf
    assert np.all(np.isinf(conditioning_each(J, Q, Y_R)["cond_Q"]))
    assert set(conditioning_each(J, Q, Y_R[:, :, :0])) == {"sigma_min_J", "cond_Q"}


def test_lapack_failures_give_nan_not_an_error(monkeypatch: pytest.MonkeyPatch) -> None:
    """Where LAPACK does not converge (entries near 1e300 in a fuzzed task), the Gram path
    falls back to the SVD, and a matrix the SVD cannot decompose gives NaN (a failed check),
    never an exception (exit 3)."""
    from hybridtask.run import checks

    A = np.random.default_rng(0).standard_normal((5, 6, 7))
    expected = np.linalg.svd(A, compute_uv=False)[:, -1]

    def fails(*args: object, **kwargs: object) -> None:
        raise np.linalg.LinAlgError("did not converge")

    monkeypatch.setattr(checks.np.linalg, "eigvalsh", fails)
    np.testing.assert_allclose(checks.sigma_min_each(A), expected, rtol=1e-12)
    monkeypatch.setattr(checks.np.linalg, "svd", fails)
    assert np.isnan(checks.sigma_min_each(A)).all()


def test_tracker_columns_record_what_sample_by_sample_updates_record() -> None:
    """CheckTracker.update_columns over blocks (NaN, ±inf and ties included) keeps the worst
    values, their times and details, the first failures and the verdicts that
    CheckTracker.update called at every sample keeps."""
    from hybridtask.run.checks import CATALOGUE, CheckTracker

    names = [n for n, c in CATALOGUE.items() if c.bound == "max"][:4] + [
        n for n, c in CATALOGUE.items() if c.bound == "min"][:3]
    rng = np.random.default_rng(11)

    def recorded(tracker: CheckTracker) -> list[tuple[object, ...]]:
        return sorted(((r.name, str(r.value), r.time, r.detail, r.passed, r.first_failure)
                       for r in tracker.results()), key=str)

    for _ in range(200):
        tolerances = {n: float(rng.normal()) for n in names}
        by_block, by_sample = CheckTracker(tolerances), CheckTracker(tolerances)
        t0 = 0.0
        for k in range(5):
            rows = int(rng.integers(1, 20))
            v = rng.normal(size=(rows, len(names)))
            for special in (np.nan, np.inf, -np.inf):
                v[rng.random(v.shape) < 0.05] = special
            if rng.random() < 0.3:
                v[:, 0] = v[0, 0]  # ties: the first is kept
            t = t0 + 0.01 * np.arange(rows)
            t0 = float(t[-1]) + 0.01
            details = [lambda i, j=j, k=k: f"{j}/{k}/{i}" for j in range(len(names))]
            by_block.update_columns(names, v, t, details)
            for j, name in enumerate(names):
                for i in range(rows):
                    by_sample.update(name, float(v[i, j]), float(t[i]), details[j](i))
        assert recorded(by_block) == recorded(by_sample)
