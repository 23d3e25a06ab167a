"""The paper's closed forms (SPEC §14), typos corrected, at random s, to 1e-12."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import load_builtin
from helpers import with_environment, with_parameters

from hybridtask.model.environment import EnvironmentModel

TOL = 1e-12
N_SAMPLES = 25


def env_of(task) -> EnvironmentModel:
    return EnvironmentModel(task.environment, task.parameters)


def samples(env: EnvironmentModel, seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(N_SAMPLES):
        yield rng.uniform(-np.pi, np.pi, env.e), rng.uniform(-2, 2, env.e)


def test_crank_free_knob_43_44() -> None:
    task = load_builtin("crank_free_knob")
    p = task.parameters
    env = env_of(task)
    assert (env.k, env.d) == (1, 1)
    for s, sd in samples(env, 1):
        t = env.terms(s, sd)
        c, sn = np.cos(s[1]), np.sin(s[1])
        np.testing.assert_allclose(t.T[:, 0], [0, 0, 0, 1, 0, 0], atol=TOL)  # e4, not e3
        np.testing.assert_allclose(t.T[:, 1], [0, -p["r"] * sn, p["r"] * c, 0, 0, 0], atol=TOL)
        Y_R = np.array([[1, 0, 0, 0], [0, c, 0, 0], [0, sn, 0, 0], [0, 0, 0, 0],
                        [0, 0, 1, 0], [0, 0, 0, 1]])
        np.testing.assert_allclose(t.Y_R, Y_R, atol=TOL)
        np.testing.assert_allclose(t.Y_A[:, 0], [0, -sn, c, 0, 0, 0], atol=TOL)
        np.testing.assert_allclose(t.T[:, 1:].T @ t.Y_A, [[p["r"]]], atol=TOL)
        np.testing.assert_allclose(t.T.T @ t.Y_R, 0, atol=TOL)
        # (45) with g l_c m_c: I_c s̈ + D_c ṡ + g l_c m_c cos s_D = T_Dᵀ F
        np.testing.assert_allclose(t.B_E, [[p["I_c"]]], atol=TOL)
        np.testing.assert_allclose(
            t.n_E, [p["D_c"] * sd[1] + p["g"] * p["l_c"] * p["m_c"] * c], atol=TOL)


@pytest.mark.parametrize("alpha", [0.0, 0.05, 0.3, 2.0])
def test_crank_fixed_knob_47_49(alpha: float) -> None:
    task = with_parameters(load_builtin("crank_fixed_knob"), alpha=alpha, w_lin=1.0)
    r = task.parameters["r"]
    env = env_of(task)
    assert (env.k, env.d) == (0, 1)
    for s, sd in samples(env, 2):
        t = env.terms(s, sd)
        c, sn = np.cos(s[0]), np.sin(s[0])
        np.testing.assert_allclose(t.T[:, 0], [0, -r * sn, r * c, 1, 0, 0], atol=TOL)
        Y_R = np.array([[1, 0, 0, 0, 0], [0, -sn, c, 0, 0], [0, c, sn, 0, 0],
                        [0, -r, 0, 0, 0], [0, 0, 0, 1, 0], [0, 0, 0, 0, 1]])
        np.testing.assert_allclose(t.Y_R, Y_R, atol=TOL)
        q = r**2 + alpha**2
        np.testing.assert_allclose(
            t.Y_A[:, 0], [0, -r / q * sn, r / q * c, alpha**2 / q, 0, 0], atol=TOL)
        np.testing.assert_allclose(t.T.T @ t.Y_A, [[1.0]], atol=TOL)  # λ_A(α) is a torque
        np.testing.assert_allclose(t.T.T @ t.Y_R, 0, atol=TOL)


def test_crank_fixed_knob_Y_A2() -> None:
    """w_lin = 0: the pseudoinverse gives Y_A,2 = e4 of (49)."""
    env = env_of(with_parameters(load_builtin("crank_fixed_knob"), alpha=1.0, w_lin=0.0))
    for s, sd in samples(env, 3):
        np.testing.assert_allclose(env.terms(s, sd).Y_A[:, 0], [0, 0, 0, 1, 0, 0], atol=TOL)


def test_mass_on_rail_50_55() -> None:
    task = with_parameters(load_builtin("mass_on_rail"), c_E=0.0)
    p = task.parameters
    b = p["beta"]
    env = env_of(task)
    assert (env.k, env.d) == (3, 1)
    cb, sb = np.cos(b), np.sin(b)
    for s, sd in samples(env, 4):
        t = env.terms(s, sd)
        T_K = np.array([[1, 0, 0], [0, cb, 0], [0, sb, 0], [0, 0, 0], [0, 0, -sb], [0, 0, cb]])
        np.testing.assert_allclose(t.T[:, :3], T_K, atol=TOL)
        np.testing.assert_allclose(t.T[:, 3], [0, 1, 0, 0, 0, 0], atol=TOL)  # T_D = e2
        np.testing.assert_allclose(t.Y_R, [[0, 0], [0, 0], [0, 0], [1, 0], [0, cb], [0, sb]],
                                   atol=TOL)
        np.testing.assert_allclose(t.Y_A[:, 0], [0, sb, -cb, 0, 0, 0], atol=TOL)
        np.testing.assert_allclose(t.T[:, 3:].T @ t.Y_A, [[sb]], atol=TOL)
        # (55): m s̈_D + k_E s_D = λ_A sin β
        np.testing.assert_allclose(t.B_E, [[p["m"]]], atol=TOL)
        np.testing.assert_allclose(t.n_E, [p["k_E"] * s[3]], atol=TOL)
        np.testing.assert_allclose(t.T.T @ t.Y_R, 0, atol=TOL)
        np.testing.assert_allclose(t.T[:, :3].T @ t.Y_A, 0, atol=TOL)


@pytest.mark.parametrize("name", ["crank_free_knob", "crank_fixed_knob", "mass_on_rail"])
def test_computed_bases(name: str) -> None:
    """Without named Y_R / Y_A: reciprocity, rank, T_DᵀY_A = I, smooth along s."""
    task = with_environment(load_builtin(name), reaction=None, active=None)
    env = env_of(task)
    for s, sd in samples(env, 5):
        t = env.terms(s, sd)
        np.testing.assert_allclose(t.T.T @ t.Y_R, 0, atol=TOL)
        np.testing.assert_allclose(t.T[:, :env.k].T @ t.Y_A, 0, atol=TOL)
        np.testing.assert_allclose(t.T[:, env.k:].T @ t.Y_A, np.eye(env.d), atol=TOL)
        assert np.linalg.matrix_rank(np.column_stack((t.Y_A, t.Y_R)), tol=1e-9) == 6 - env.k
    # smooth: a small step in s moves the basis by O(step), unlike an SVD per sample
    s = env.s0
    step = 1e-6 * np.ones(env.e)
    jump = np.linalg.norm(env.terms(s + step, s * 0).Y_R - env.terms(s, s * 0).Y_R)
    assert jump < 1e-4
