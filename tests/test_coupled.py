"""The coupled model (25)–(29), the motion form (37)–(38), Remark 8 and jamming."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import load_builtin
from coupled_oracle import coupled_terms, forward_dynamics, jamming, motion_form
from helpers import consistent_state, with_environment, with_parameters

from hybridtask.model.system import build_system


@pytest.mark.parametrize("name", ["crank_free_knob", "crank_fixed_knob", "mass_on_rail",
                                  "door_closer", "impedance_body", "table_slide"])
def test_forward_dynamics_satisfies_the_model(name: str) -> None:
    """(14a), (14b), (14c) and the differentiated coupling (22) hold for (26)–(29)."""
    system = build_system(load_builtin(name))
    rng = np.random.default_rng(3)
    k = system.k
    for _ in range(10):
        q, qd, s, sd = consistent_state(system, rng, spread=0.2)
        u = rng.uniform(-0.5, 0.5, system.robot.n) * system.robot.effort_limit
        st = system.terms(q, qd, s, sd)
        fd = forward_dynamics(st.robot, st.env, k, u)
        r, e = st.robot, st.env
        np.testing.assert_allclose(r.B @ fd.qddot + r.n, u - r.J.T @ fd.F, atol=1e-8)
        if e.B_E.size:
            np.testing.assert_allclose(e.B_E @ fd.sddot[k:] + e.n_E, e.T[:, k:].T @ fd.F,
                                       atol=1e-8)
        np.testing.assert_allclose(e.T[:, :k].T @ fd.F, 0, atol=1e-8)
        np.testing.assert_allclose(r.J @ fd.qddot + r.Jdot_qdot, e.T @ fd.sddot + e.Tdot_sdot,
                                   atol=1e-8)
        # (38): Q̂ [s̈_D; λ_R; s̈_K] = m̂ + J B⁻¹ u agrees with (25) + (36)
        Q_hat, m_hat = motion_form(r, e, k)
        x = np.concatenate((fd.sddot[k:], fd.lambda_R, fd.sddot[:k]))
        np.testing.assert_allclose(Q_hat @ x, m_hat + coupled_terms(r, e, k).JBinv @ u, atol=1e-8)


def test_remark_8_wrench_does_not_depend_on_Y_A() -> None:
    """Fixed knob: F (28) is the same for Y_A,1, Y_A,2 and Y_A(α) for several α, to 1e-9."""
    base = load_builtin("crank_fixed_knob")
    explicit = with_environment(base, active={"f_t": _Y_A1(base)})
    variants = [build_system(explicit)] + [
        build_system(with_parameters(base, w_lin=w, alpha=a))
        for w, a in [(0.0, 1.0), (1.0, 0.0), (1.0, 0.05), (1.0, 0.5), (1.0, 3.0)]]
    rng = np.random.default_rng(8)
    for _ in range(10):
        q, qd, s, sd = consistent_state(variants[0], rng)
        u = rng.uniform(-0.3, 0.3, 6) * variants[0].robot.effort_limit
        wrenches, accs = [], []
        for system in variants:
            st = system.terms(q, qd, s, sd)
            fd = forward_dynamics(st.robot, st.env, 0, u)
            wrenches.append(fd.F)
            accs.append(fd.qddot)
        for F, a in zip(wrenches[1:], accs[1:], strict=True):
            np.testing.assert_allclose(F, wrenches[0], atol=1e-9 * max(1, abs(wrenches[0]).max()))
            np.testing.assert_allclose(a, accs[0], atol=1e-9)


def _Y_A1(task):
    """Y_A,1 = (0, −sin s_D, cos s_D, 0, 0, 0) of (49), as task-file expressions."""
    from hybridtask.taskfile.spec import Expr
    loc = task.environment.location
    return tuple(Expr(x, loc) for x in ("0", "-sin(s_D)", "cos(s_D)", "0", "0", "0"))


def test_jamming_is_measured_not_raised() -> None:
    """σ_min(JᵀY_R) and cond(Q) are finite numbers at a singular configuration."""
    system = build_system(load_builtin("table_slide"))
    q = np.zeros(6)  # stretched arm: J is singular
    st = system.terms(q, np.zeros(6), system.environment.s0, np.zeros(3))
    jam = jamming(st.robot, st.env, coupled_terms(st.robot, st.env, system.k))
    assert np.isfinite(jam.sigma_min_JtYR)
    assert not np.isnan(jam.cond_Q)
