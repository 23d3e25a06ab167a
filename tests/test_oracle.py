"""hybridtask's coupled forward dynamics (25)–(29) against an independent full-coordinate oracle.

The oracle (tests/oracle.py) models the robot and the crank of the paper's V-A (free knob) and
V-B (fixed knob) as two Pinocchio models joined by a 6-D weld, and solves one KKT system for
(q̈, σ̈, F). It reads the task file with PyYAML only; hybridtask is built through its own
loader and ``build_system``. SPEC §15: q̈, s̈ and F must agree to 1e-8.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from coupled_oracle import forward_dynamics

from hybridtask.model.system import ContactSystem, build_system
from hybridtask.taskfile import load_task

try:
    from tests.oracle import CrankOracle, OracleState, energy_rates, random_states
except ModuleNotFoundError:  # tests/ on sys.path but not its parent (rootdir import mode)
    from oracle import CrankOracle, OracleState, energy_rates, random_states  # type: ignore

TASKS = Path(__file__).resolve().parents[1] / "tasks"
TASK_FILES = {"free_knob": TASKS / "crank_free_knob.yaml",
              "fixed_knob": TASKS / "crank_fixed_knob.yaml"}
# An elbow-up, wrist-clear IK branch at s = 0 for arm6 (σ_min(J) ≈ 0.22).
Q_SEED = np.array([-1.2, -0.46, -2.83, -2.25, 1.02, 0.88])
N_SAMPLES = 24
TOL = 1e-8


@dataclass
class Case:
    name: str
    system: ContactSystem
    oracle: CrankOracle
    states: list[OracleState]
    torques: list[np.ndarray]


@pytest.fixture(scope="module", params=sorted(TASK_FILES))
def case(request: pytest.FixtureRequest) -> Case:
    path = TASK_FILES[request.param]
    system = build_system(load_task(path))
    oracle = CrankOracle.from_task_file(path)
    rng = np.random.default_rng(20240611 + len(request.param))
    states = random_states(oracle, rng, N_SAMPLES, Q_SEED, sdot_scale=2.0)
    effort = oracle.effort
    # Random torques within ±50 % of the effort limits; every sixth sample has u = 0 so that
    # the velocity and gravity terms are not swamped by the torque terms (20 random of 24).
    torques = [np.zeros(effort.size) if i % 6 == 0
               else rng.uniform(-0.5, 0.5, effort.size) * effort for i in range(len(states))]
    return Case(request.param, system, oracle, states, torques)


def _rel_err(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """|a − b| / max(1, |b|), elementwise."""
    return np.abs(a - b) / np.maximum(1.0, np.abs(b))


def _where(case: Case, i: int) -> str:
    st = case.states[i]
    return (f"{case.name} sample {i}: s={np.round(st.s, 4).tolist()}, "
            f"sdot={np.round(st.sdot, 4).tolist()}, q={np.round(st.q, 4).tolist()}")


def agreement(case: Case) -> dict[str, tuple[float, float]]:
    """Max (absolute, relative) error of q̈, s̈ and F over the samples (for reports)."""
    out: dict[str, list[tuple[float, float]]] = {"qddot": [], "sddot": [], "F": []}
    for st, u in zip(case.states, case.torques, strict=True):
        ref = case.oracle.forward_dynamics(st.q, st.qdot, st.s, st.sdot, u)
        terms = case.system.terms(st.q, st.qdot, st.s, st.sdot)
        got = forward_dynamics(terms.robot, terms.env, case.system.k, u)
        for key in out:
            a, b = getattr(got, key), getattr(ref, key)
            out[key].append((float(np.max(np.abs(a - b))), float(np.max(_rel_err(a, b)))))
    return {k: (max(e[0] for e in v), max(e[1] for e in v)) for k, v in out.items()}


# --------------------------------------------------------------------------- set-up checks


def test_states_are_consistent(case: Case) -> None:
    """The oracle's states satisfy k(q) = Γ(s) and J q̇ = T ṡ, in the oracle's own models."""
    assert len(case.states) >= 20
    for i, st in enumerate(case.states):
        assert st.pose_residual <= 1e-11, f"{_where(case, i)}: IK residual {st.pose_residual:.3g}"
        assert st.velocity_residual <= 1e-11, (
            f"{_where(case, i)}: ‖J q̇ − T ṡ‖∞ = {st.velocity_residual:.3g}")
        assert st.sigma_min_J >= 0.05, f"{_where(case, i)}: σ_min(J) = {st.sigma_min_J:.3g}"


def test_oracle_and_hybridtask_describe_the_same_geometry(case: Case) -> None:
    """Γ(s), k(q), J and v = T ṡ agree between the oracle's models and hybridtask's."""
    sys_ = case.system
    assert sys_.environment.names == (("s_K", "s_D") if case.oracle.free_knob else ("s_D",))
    assert sys_.k == case.oracle.k
    np.testing.assert_allclose(sys_.robot.damping, case.oracle.D, rtol=0, atol=0)
    for i, st in enumerate(case.states):
        g_sys, g_or = sys_.environment_pose(st.s), case.oracle.gamma(st.s)
        np.testing.assert_allclose(g_sys.translation, g_or.translation, atol=1e-13,
                                   err_msg=f"{_where(case, i)}: Γ(s) position")
        np.testing.assert_allclose(g_sys.rotation, g_or.rotation, atol=1e-13,
                                   err_msg=f"{_where(case, i)}: Γ(s) rotation")
        terms = sys_.terms(st.q, st.qdot, st.s, st.sdot)
        k_or = case.oracle.robot_pose(st.q)
        np.testing.assert_allclose(terms.robot.pose.homogeneous, k_or.homogeneous, atol=1e-13,
                                   err_msg=f"{_where(case, i)}: k(q)")
        np.testing.assert_allclose(terms.robot.J, case.oracle.robot_jacobian(st.q), atol=1e-12,
                                   err_msg=f"{_where(case, i)}: J(q)")
        np.testing.assert_allclose(terms.env.T @ st.sdot, case.oracle.env_twist(st.s, st.sdot),
                                   atol=1e-12, err_msg=f"{_where(case, i)}: T ṡ")


def test_hybridtask_ik_reaches_the_oracle_targets(case: Case) -> None:
    """system.robot.inverse_kinematics converges to Γ(s) from a nearby seed (residual ≤ 1e-11)."""
    rng = np.random.default_rng(5)
    for i, st in enumerate(case.states[:6]):
        target = case.oracle.gamma(st.s)
        ik = case.system.robot.inverse_kinematics(target, st.q + 0.05 * rng.standard_normal(6))
        own = float(np.linalg.norm(pin.log6(case.oracle.robot_pose(ik.q).actInv(target)).vector))
        assert ik.converged and ik.residual <= 1e-11 and own <= 1e-11, (
            f"{_where(case, i)}: hybridtask IK residual {ik.residual:.3g} "
            f"(oracle's model: {own:.3g}), converged={ik.converged}")


# --------------------------------------------------------------------------- the oracle itself


def test_oracle_environment_is_the_papers_lagrangian(case: Case) -> None:
    """K = ½ I_c ṡ_D² (knob massless), P(s) − P(0) = g l_c m_c sin s_D (45, typo fixed)."""
    p, o = case.oracle.params, case.oracle
    rng = np.random.default_rng(11)
    zero = np.zeros(o.e)
    for _ in range(10):
        s, sd = rng.uniform(-np.pi, np.pi, o.e), rng.standard_normal(o.e)
        kin = o.env_energy(s, sd) - o.env_energy(s, zero)
        pot = o.env_energy(s, zero) - o.env_energy(zero, zero)
        assert kin == pytest.approx(0.5 * p.I_c * sd[-1] ** 2, abs=1e-14), f"K_E at s={s}"
        assert pot == pytest.approx(p.g * p.l_c * p.m_c * np.sin(s[-1]), abs=1e-13), f"P_E at {s}"


def test_oracle_kkt_is_well_posed(case: Case) -> None:
    for i, (st, u) in enumerate(zip(case.states, case.torques, strict=True)):
        ref = case.oracle.forward_dynamics(st.q, st.qdot, st.s, st.sdot, u)
        assert ref.kkt_residual <= 1e-15, f"{_where(case, i)}: KKT residual {ref.kkt_residual}"
        assert ref.kkt_cond <= 1e8, f"{_where(case, i)}: cond(KKT) = {ref.kkt_cond:.3g}"


def test_oracle_force_satisfies_the_environment_equation(case: Case) -> None:
    """(45): I_c s̈_D + D_c ṡ_D + g l_c m_c cos s_D = T_DᵀF, T_D of (43) / (47) by hand."""
    p = case.oracle.params
    for i, (st, u) in enumerate(zip(case.states, case.torques, strict=True)):
        ref = case.oracle.forward_dynamics(st.q, st.qdot, st.s, st.sdot, u)
        sD, sdD, sddD = st.s[-1], st.sdot[-1], ref.sddot[-1]
        T_D = np.array([0.0, -p.r * np.sin(sD), p.r * np.cos(sD),
                        0.0 if case.oracle.free_knob else 1.0, 0.0, 0.0])
        lhs = p.I_c * sddD + p.D_c * sdD + p.g * p.l_c * p.m_c * np.cos(sD)
        assert lhs == pytest.approx(T_D @ ref.F, abs=1e-9 * max(1.0, abs(lhs))), _where(case, i)


def test_free_knob_oracle_force_does_no_work_on_s_K(case: Case) -> None:
    """(14c) T_KᵀF = 0 with T_K = e₄ (ω_x = ṡ_K, §14): the free knob transmits no m_x."""
    if not case.oracle.free_knob:
        pytest.skip("fixed knob: k = 0")
    T_K = np.eye(6)[:, 3]
    for i, (st, u) in enumerate(zip(case.states, case.torques, strict=True)):
        ref = case.oracle.forward_dynamics(st.q, st.qdot, st.s, st.sdot, u)
        assert abs(T_K @ ref.F) <= 1e-9, f"{_where(case, i)}: T_KᵀF = {T_K @ ref.F:.3g}"
        terms = case.system.terms(st.q, st.qdot, st.s, st.sdot)
        np.testing.assert_allclose(terms.env.T[:, 0], T_K, atol=1e-15,
                                   err_msg=f"{_where(case, i)}: hybridtask's T_K")


def test_oracle_power_balance(case: Case) -> None:
    """dE_robot/dt = uᵀq̇ − q̇ᵀDq̇ − vᵀF and dE_env/dt = vᵀF − D_c ṡ_D²: F is by robot on env."""
    o = case.oracle
    for i, (st, u) in enumerate(zip(case.states[:8], case.torques[:8], strict=True)):
        ref = o.forward_dynamics(st.q, st.qdot, st.s, st.sdot, u)
        r = energy_rates(o, st, u, ref, h=1e-5)
        scale = max(1.0, abs(float(u @ st.qdot)), abs(r["power"]))
        assert abs(r["robot_dEdt"] - r["robot_rhs"]) <= 1e-7 * scale, f"{_where(case, i)}: {r}"
        assert abs(r["env_dEdt"] - r["env_rhs"]) <= 1e-7 * scale, f"{_where(case, i)}: {r}"
        assert abs(r["power"]) > 1e-3, f"{_where(case, i)}: vᵀF too small to test the sign"


# --------------------------------------------------------------------------- hybridtask vs oracle


@pytest.mark.parametrize("quantity", ["qddot", "sddot", "F"])
def test_forward_dynamics_matches_oracle(case: Case, quantity: str) -> None:
    """q̈, s̈ = (s̈_K, s̈_D) and F of (25)–(29) equal the oracle's to 1e-8 (rel. to max(1, |x|))."""
    worst, where, detail = 0.0, "", ""
    for i, (st, u) in enumerate(zip(case.states, case.torques, strict=True)):
        ref = case.oracle.forward_dynamics(st.q, st.qdot, st.s, st.sdot, u)
        terms = case.system.terms(st.q, st.qdot, st.s, st.sdot)
        got = forward_dynamics(terms.robot, terms.env, case.system.k, u)
        a, b = np.asarray(getattr(got, quantity)), getattr(ref, quantity)
        assert a.shape == b.shape, f"{_where(case, i)}: {quantity} shape {a.shape} != {b.shape}"
        err = float(np.max(_rel_err(a, b)))
        if err > worst:
            worst, where = err, _where(case, i)
            detail = f"hybridtask {np.array2string(a, precision=10)}, oracle " \
                     f"{np.array2string(b, precision=10)}, u={np.round(u, 3).tolist()}"
    assert worst <= TOL, f"{quantity}: max rel. error {worst:.3g} > {TOL} at {where}: {detail}"
