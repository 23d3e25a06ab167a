"""AD quantities of the environment (T, Ṫṡ, B_E, n_E) against central finite differences."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import load_builtin

from hybridtask.model.environment import EnvironmentModel

H = 1e-6
TASKS = ["crank_free_knob", "crank_fixed_knob", "mass_on_rail", "door_closer",
         "drawer_friction", "impedance_body", "table_slide"]


def env_of(name: str) -> EnvironmentModel:
    task = load_builtin(name)
    return EnvironmentModel(task.environment, task.parameters)


def vee(W: np.ndarray) -> np.ndarray:
    return np.array([W[2, 1], W[0, 2], W[1, 0]])


def pose(env: EnvironmentModel, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t = env.terms(s, np.zeros(env.e))
    return t.position, t.rotation


def T_fd(env: EnvironmentModel, s: np.ndarray) -> np.ndarray:
    cols = []
    R = pose(env, s)[1]
    for i in range(env.e):
        ds = np.zeros(env.e)
        ds[i] = H
        (pp, Rp), (pm, Rm) = pose(env, s + ds), pose(env, s - ds)
        cols.append(np.concatenate(((pp - pm) / (2 * H), vee((Rp - Rm) / (2 * H) @ R.T))))
    return np.column_stack(cols)


@pytest.mark.parametrize("name", TASKS)
def test_T_and_Tdot_sdot(name: str) -> None:
    env = env_of(name)
    rng = np.random.default_rng(7)
    for _ in range(10):
        s = env.s0 + rng.uniform(-0.5, 0.5, env.e)
        sd = rng.uniform(-1, 1, env.e)
        t = env.terms(s, sd)
        np.testing.assert_allclose(t.T, T_fd(env, s), atol=1e-6)
        # Ṫṡ = d/dt (T(s + t ṡ) ṡ) at t = 0
        fd = (env.terms(s + H * sd, sd).T @ sd - env.terms(s - H * sd, sd).T @ sd) / (2 * H)
        np.testing.assert_allclose(t.Tdot_sdot, fd, atol=1e-6)


@pytest.mark.parametrize("name", ["crank_free_knob", "mass_on_rail", "door_closer",
                                  "impedance_body"])
def test_B_E_and_n_E_from_lagrange(name: str) -> None:
    """B_E = ∂²K/∂ṡ²; n_E − ∂R/∂ṡ = d/dt ∂K/∂ṡ|_{s̈=0} − ∂K/∂s + ∂P/∂s, all by differences."""
    env = env_of(name)
    k, d = env.k, env.d
    rng = np.random.default_rng(11)

    def K(s, sd):
        return env.energy(s, sd).kinetic

    def P(s):
        return env.energy(s, np.zeros(env.e)).potential

    def grad(f, x, idx):
        g = np.zeros(len(idx))
        for j, i in enumerate(idx):
            dx = np.zeros_like(x)
            dx[i] = 1e-5
            g[j] = (f(x + dx) - f(x - dx)) / 2e-5
        return g

    D = list(range(k, k + d))
    for _ in range(8):
        s = env.s0 + rng.uniform(-0.4, 0.4, env.e)
        sd = rng.uniform(-1, 1, env.e)
        t = env.terms(s, sd)
        # B_E: the kinetic energy is exactly ½ṡᵀB_Eṡ
        np.testing.assert_allclose(K(s, sd), 0.5 * sd[D] @ t.B_E @ sd[D], rtol=1e-12, atol=1e-14)
        B_fd = np.zeros((d, d))  # mixed central second differences (K is quadratic in ṡ)
        h2 = 1e-3
        for i in range(d):
            for j in range(d):
                ei, ej = np.zeros(env.e), np.zeros(env.e)
                ei[k + i], ej[k + j] = h2, h2
                B_fd[i, j] = (K(s, sd + ei + ej) - K(s, sd + ei - ej) - K(s, sd - ei + ej)
                              + K(s, sd - ei - ej)) / (4 * h2 * h2)
        np.testing.assert_allclose(t.B_E, B_fd, atol=1e-6)
        def momentum(x, rate=sd):  # ∂K/∂ṡ at (x, ṡ)
            return grad(lambda w: K(x, w), rate, D)
        ddt = (momentum(s + 1e-4 * sd) - momentum(s - 1e-4 * sd)) / 2e-4
        lagrange = ddt - grad(lambda x, rate=sd: K(x, rate), s, D) + grad(P, s, D)
        # what remains is ∂R/∂ṡ − extra: its power is the dissipated power
        rest = t.n_E - lagrange
        np.testing.assert_allclose(sd[D] @ rest, env.energy(s, sd).dissipated_power,
                                   rtol=1e-6, atol=1e-6)
        # and with ṡ = 0 (no dissipation for these tasks) n_E is the gravity/spring term
        t0 = env.terms(s, np.zeros(env.e))
        np.testing.assert_allclose(t0.n_E, grad(P, s, D), atol=1e-6)
