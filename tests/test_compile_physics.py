"""Physics of ``hybridtask compile`` on the nominal model (SPEC §5–§8, §10; paper §IV–V).

Every test asserts numbers computed here, independently of the compile loop where that is
possible: desired values from the task's profiles evaluated by name, residuals and the
closed-form torques recomputed with Pinocchio at the logged state, energies from Pinocchio
and the full-coordinate KKT oracle of ``tests/oracle.py`` on the logged MCAP samples.

Each built-in task is compiled once per session by the ``builtin_run`` fixture
(``conftest.py``, ``builtin_runs.compile_recorded``): the samples it streams are recorded on the
way, so a task is compiled once for its checks, its energy balance, its samples and its MCAP
file, here and in every other test file.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from builtin_runs import Run, compile_recorded
from numpy.typing import NDArray

from hybridtask.commands.compile import compile_samples
from hybridtask.log import log_arrays, read_log
from hybridtask.model.environment import EnvironmentModel
from hybridtask.model.robot import RobotModel
from hybridtask.model.system import build_system
from hybridtask.run.reference import TaskProfiles, task_profiles
from hybridtask.taskfile import load_task
from hybridtask.taskfile.spec import Expr, ProfileSpec, Task

try:
    from tests.oracle import CrankOracle
except ModuleNotFoundError:  # tests/ on sys.path but not its parent (rootdir import mode)
    from oracle import CrankOracle  # type: ignore[no-redef]

Array = NDArray[np.float64]

TASKS = Path(__file__).resolve().parents[1] / "tasks"
TASK_NAMES = [p.stem for p in sorted(TASKS.glob("*.yaml"))]

TRACKING_TOL = 1e-6  # s [m or rad]; λ relative to max(1, max |λ_des|)
COUPLING_TOL = 1e-9  # ‖log(k(q)⁻¹Γ(s))‖, ‖J q̇ − T ṡ‖ [m/s]
EQUALITY_TOL = 1e-8  # ‖J B⁻¹ u − rhs‖ [m/s², rad/s²]
TORQUE_TOL = 1e-8  # closed form, Remark 8 [N·m, N]
MODE_TOL = 1e-5  # force mode vs motion mode
ENERGY_TOL = 1e-6  # the compile's energy-balance checks
ENERGY_TRAPEZOID_TOL = 1e-4  # the independent recomputation (second order in h)
ORACLE_TOL = 1e-8
BOLT_TOL = 1e-6  # [N·m]


# ---------------------------------------------------------------------------- compiling


def _logged(run: Run) -> dict[str, Array]:
    """The samples as the MCAP log holds them (one row per message)."""
    assert run.log is not None
    log = read_log(run.log)
    js = log_arrays(log, "/joint_states", ["t", "joints.position", "joints.velocity",
                                           "joints.acceleration", "joints.effort"])
    es = log_arrays(log, "/environment/state", ["t", "s", "s_dot", "s_ddot"])
    wr = log_arrays(log, "/contact/wrench", ["t", "wrench"])
    la = log_arrays(log, "/contact/lambda", ["t", "active", "reaction"])
    ch = log_arrays(log, "/checks", ["t", "values.coupling_residual",
                                     "values.velocity_residual"])
    for other in (es, wr, la, ch):
        np.testing.assert_array_equal(other["t"], js["t"])
    return {"t": js["t"], "q": js["joints.position"], "qdot": js["joints.velocity"],
            "qddot": js["joints.acceleration"], "u": js["joints.effort"], "s": es["s"],
            "sdot": es["s_dot"], "sddot": es["s_ddot"], "F": wr["wrench"],
            "lambda_A": la["active"], "lambda_R": la["reaction"],
            "coupling_residual": ch["values.coupling_residual"],
            "velocity_residual": ch["values.velocity_residual"]}


@pytest.fixture(scope="module")
def logs(builtin_run: Callable[[str], Run]) -> Callable[[str], dict[str, Array]]:
    cache: dict[str, dict[str, Array]] = {}

    def get(name: str) -> dict[str, Array]:
        if name not in cache:
            cache[name] = _logged(builtin_run(name))
        return cache[name]

    return get


def _profile_values(profiles: TaskProfiles, kind: str, name: str, t: Array) -> Array:
    table = profiles.motion if kind == "motion" else profiles.force
    return np.array([table[name].at(float(ti)).value for ti in t])


def _spread(count: int, total: int) -> Array:
    return np.unique(np.linspace(0, total - 1, count).round().astype(int))


# ---------------------------------------------------------------- 1. tracking (34), (40)


@pytest.mark.parametrize("name", TASK_NAMES)
def test_tracking_on_nominal_model(name: str, builtin_run: Callable[[str], Run],
                                   logs: Callable[[str], dict[str, Array]]) -> None:
    """λ = λ_des (force-driven λ_A, every λ_R), s = s_des (s_K, motion-mode s_D), coupling."""
    run = builtin_run(name)
    env, robot, profiles = run.system.environment, run.system.robot, run.profiles
    k = env.k
    assert len(run.t) == profiles.samples

    # s: every s_K and every motion-driven s_D against its profile, evaluated by name here.
    tracked = [*env.names[:k], *(n for n, m in zip(env.names_D, profiles.modes, strict=True)
                                 if m != "force")]
    s_err = {c: float(np.max(np.abs(run.s[:, env.names.index(c)]
                                    - _profile_values(profiles, "motion", c, run.t))))
             for c in tracked}
    # λ: force-driven active components and every reaction component.
    driven = {a: run.lambda_A[:, i] for i, (a, m) in
              enumerate(zip(env.active_names, profiles.modes, strict=True)) if m == "force"}
    driven.update({r: run.lambda_R[:, i] for i, r in enumerate(env.reaction_names)})
    desired = {c: _profile_values(profiles, "force", c, run.t) for c in driven}
    scale = max([1.0, *(float(np.max(np.abs(v))) for v in desired.values())])
    lam_err = {c: float(np.max(np.abs(driven[c] - desired[c]))) / scale for c in driven}

    # Coupling (11) and (15), recomputed at every sample with Pinocchio and Γ(s), T(s).
    coupling = np.empty(len(run.t))
    velocity = np.empty(len(run.t))
    for i in range(len(run.t)):
        pose = robot.contact_pose(run.q[i])
        terms = env.terms(run.s[i], run.sdot[i])
        target = pin.SE3(terms.rotation, terms.position)
        coupling[i] = np.linalg.norm(pin.log6(pose.actInv(target)).vector)
        velocity[i] = np.linalg.norm(robot.jacobian(run.q[i]) @ run.qdot[i]
                                     - terms.T @ run.sdot[i])
    worst = {"s": max(s_err.values(), default=0.0), "lambda": max(lam_err.values(), default=0.0),
             "coupling": float(coupling.max()), "velocity": float(velocity.max()),
             "coupling (compile's check)": float(run.checks["coupling_residual"].max()),
             "velocity (compile's check)": float(run.checks["velocity_residual"].max())}
    if run.log is not None:  # the values the MCAP's /checks carry, sample by sample
        logged = logs(name)
        worst["coupling (MCAP /checks)"] = float(logged["coupling_residual"].max())
        worst["velocity (MCAP /checks)"] = float(logged["velocity_residual"].max())
    report = f"{name}: s {s_err}, λ/scale {lam_err} (scale {scale:g}), worst {worst}"
    assert worst["s"] <= TRACKING_TOL, report
    assert worst["lambda"] <= TRACKING_TOL, report
    for key, value in worst.items():
        if key.startswith(("coupling", "velocity")):
            assert value <= COUPLING_TOL, f"{key} = {value:.3g}; {report}"


# ---------------------------------------------------------------------- 2. the QP (§7)


@pytest.mark.parametrize("name", TASK_NAMES)
def test_qp_equality_residual(name: str, builtin_run: Callable[[str], Run]) -> None:
    """‖J B⁻¹ u − rhs‖ ≤ 1e-8 at every sample (the compile's check) and, recomputed with a
    fresh RobotModel at the logged q, at 60 samples; the QP solved at every sample."""
    run = builtin_run(name)
    assert np.all(run.checks["qp_solved"] == 1.0), (
        f"QP not solved at t = {run.t[run.checks['qp_solved'] != 1.0][:5]}")
    worst_check = float(run.checks["qp_equality_residual"].max())
    robot = RobotModel.from_spec(run.task.robot)
    recomputed = []
    for i in _spread(60, len(run.t)):
        rt = robot.terms(run.q[i], run.qdot[i])
        A = rt.J @ np.linalg.solve(rt.B, np.eye(robot.n))
        recomputed.append(float(np.linalg.norm(A @ run.u[i] - run.rhs[i])))
    worst = max(recomputed)
    msg = f"{name}: compile's check {worst_check:.3g}, recomputed {worst:.3g}"
    assert worst_check <= EQUALITY_TOL, msg
    assert worst <= EQUALITY_TOL, msg


def test_posture_torques_are_the_weighted_least_norm_solution(
        builtin_run: Callable[[str], Run]) -> None:
    """7-R arm, posture objective: where no torque bound is active, u is the closed form

        u* = u_ref + W⁻¹Aᵀ(A W⁻¹ Aᵀ)⁻¹(rhs − A u_ref),  A = J B⁻¹,  W = B⁻¹,
        u_ref = B q̈_ref + n + JᵀF,  q̈_ref = kp (q_rest − q) − kd q̇ (q_rest = q₀),

    computed here in numpy (generic formula, explicit inverses) from B, n, J of a fresh
    RobotModel at the logged (q, q̇)."""
    run = builtin_run("crank_free_knob_arm7")
    red = run.task.task.redundancy
    assert red.objective == "posture"
    robot = RobotModel.from_spec(run.task.robot)
    n = robot.n
    assert n == 7
    rest = np.asarray(red.posture, dtype=float) if red.posture is not None else run.q[0]
    idx = _spread(120, len(run.t))
    errors: list[float] = []
    away_from_min_torque: list[float] = []
    skipped = 0
    for i in idx:
        q, qd, u = run.q[i], run.qdot[i], run.u[i]
        if np.max(np.abs(u) / robot.effort_limit) >= 1.0 - 1e-9:
            skipped += 1  # a torque bound is active: the QP's optimum is not the closed form
            continue
        rt = robot.terms(q, qd)
        B_inv = np.linalg.inv(rt.B)
        A = rt.J @ B_inv
        W = 0.5 * (B_inv + B_inv.T)
        W_inv = np.linalg.inv(W)
        qdd_ref = red.posture_kp * (rest - q) - red.posture_kd * qd
        u_ref = rt.B @ qdd_ref + rt.n + rt.J.T @ run.F[i]
        u_star = u_ref + W_inv @ A.T @ np.linalg.solve(A @ W_inv @ A.T, run.rhs[i] - A @ u_ref)
        errors.append(float(np.max(np.abs(u - u_star) / np.maximum(1.0, np.abs(u_star)))))
        u_min_norm = A.T @ np.linalg.solve(A @ A.T, run.rhs[i])  # the min_torque choice
        away_from_min_torque.append(float(np.max(np.abs(u_star - u_min_norm))))
    assert len(errors) >= 50, (
        f"only {len(errors)} samples without an active bound ({skipped} with one)")
    worst = max(errors)
    assert worst <= TORQUE_TOL, (
        f"max |u − u*| / max(1, |u*|) = {worst:.3g} over {len(errors)} samples")
    # The choice matters here: the posture solution is not the minimum-torque one.
    gap = max(away_from_min_torque)
    assert gap > 1e-3, f"posture and min-torque solutions differ by only {gap:.3g} N·m"


# ------------------------------------------------------------------ 3. Remark 8 on compile


REMARK8_DURATION = 1.0  # [s]; s_D: 0 -> 0.8 rad (the file's 0 -> π needs 2.2 s)


def _fixed_knob_variant(*, active: tuple[str, ...] | None = None,
                        **parameters: float) -> Task:
    base = load_task(TASKS / "crank_fixed_knob.yaml")
    loc = base.environment.location
    env = base.environment
    if active is not None:
        env = dataclasses.replace(env, active={"f_t": tuple(Expr(x, loc) for x in active)})
    s_D = dataclasses.replace(base.task.motion["s_D"], waypoints=(Expr("0", loc), Expr("0.8", loc)))
    return dataclasses.replace(
        base, parameters={**base.parameters, **parameters}, environment=env,
        task=dataclasses.replace(base.task, duration=REMARK8_DURATION, motion={"s_D": s_D}))


@pytest.fixture(scope="module")
def remark8_runs() -> dict[str, Run]:
    """crank_fixed_knob with the three Y_A of (49) (and Y_A(0) = Y_A,1 / r)."""
    variants = {
        "Y_A,1": _fixed_knob_variant(active=("0", "-sin(s_D)", "cos(s_D)", "0", "0", "0")),
        "Y_A,2": _fixed_knob_variant(w_lin=0.0, alpha=1.0),
        "Y_A(0.05)": _fixed_knob_variant(w_lin=1.0, alpha=0.05),
        "Y_A(0.5)": _fixed_knob_variant(w_lin=1.0, alpha=0.5),
        "Y_A(0)": _fixed_knob_variant(w_lin=1.0, alpha=0.0),
    }
    return {key: compile_recorded(task) for key, task in variants.items()}


def _remark8_differences(runs: dict[str, Run], keys: list[str]) -> dict[str, tuple[float, float]]:
    ref = runs[keys[0]]
    return {key: (float(np.max(np.abs(runs[key].u - ref.u))),
                  float(np.max(np.abs(runs[key].F - ref.F)))) for key in keys[1:]}


def _same_wrench_task(variant: Task, ref: Run) -> Task:
    """``variant`` asked for the reference run's physical wrench: λ_R,des(t) is F_ref(t)'s
    reaction part in the variant's own basis, F = [Y_A Y_R] λ (16), at the reference s(t)."""
    env = EnvironmentModel(variant.environment, variant.parameters)
    d = env.d
    lam_R = np.array([np.linalg.solve(np.column_stack((e.Y_A, e.Y_R)), F)[d:]
                      for e, F in ((env.terms(s, sd), F) for s, sd, F in
                                   zip(ref.s, ref.sdot, ref.F, strict=True))])
    loc = variant.environment.location
    force = {name: ProfileSpec(name, loc, samples=tuple(zip(ref.t.tolist(), lam_R[:, j].tolist(),
                                                            strict=True)))
             for j, name in enumerate(env.reaction_names)}
    return dataclasses.replace(variant, task=dataclasses.replace(variant.task, force=force))


def test_remark8_same_torques_and_wrench(remark8_runs: dict[str, Run]) -> None:
    """Remark 8: the torques and the physical wrench of a task do not depend on the Y_A used
    to express it (to 1e-8, every sample).

    The same *physical* task under another Y_A has other λ_R,des: the Y_A of (49) differ by
    multiples of Y_R's column g_bc, so "λ_R = 0" under Y_A,1 is a different wrench than
    under Y_A,2 (test_remark8_what_is_invariant shows what those runs share). Here each
    variant is given the reference wrench's own reaction coordinates.
    """
    ref = remark8_runs["Y_A(0.05)"]
    variants = {
        "Y_A,1": _fixed_knob_variant(active=("0", "-sin(s_D)", "cos(s_D)", "0", "0", "0")),
        "Y_A,2": _fixed_knob_variant(w_lin=0.0, alpha=1.0),
        "Y_A(0.5)": _fixed_knob_variant(w_lin=1.0, alpha=0.5),
    }
    for key, variant in variants.items():
        run = compile_recorded(_same_wrench_task(variant, ref))
        du = float(np.max(np.abs(run.u - ref.u)))
        dF = float(np.max(np.abs(run.F - ref.F)))
        assert du <= TORQUE_TOL and dF <= TORQUE_TOL, f"{key}: max|Δu| {du:.3g}, max|ΔF| {dF:.3g}"


def test_remark8_what_is_invariant(remark8_runs: dict[str, Run]) -> None:
    """What does agree across the Y_A of (49): the motion, λ_R = 0, the generalized force
    T_DᵀF on the crank, and F up to span Y_R (ΔF ∥ g_bc); and Y_A(0) = Y_A,1 / r (the
    same direction) gives the same u and F to 1e-8."""
    ref = remark8_runs["Y_A(0.05)"]
    env = ref.system.environment
    k = env.k
    gbc = env.reaction_names.index("g_bc")
    worst: dict[str, dict[str, float]] = {}
    tau_ref = np.array([env.terms(s, sd).T[:, k:].T @ F
                        for s, sd, F in zip(ref.s, ref.sdot, ref.F, strict=True)])
    for key, run in remark8_runs.items():
        tau = np.array([env.terms(s, sd).T[:, k:].T @ F
                        for s, sd, F in zip(run.s, run.sdot, run.F, strict=True)])
        off_gbc = []
        for s, sd, dF in zip(run.s, run.sdot, run.F - ref.F, strict=True):
            col = env.terms(s, sd).Y_R[:, gbc]
            off_gbc.append(np.linalg.norm(dF - col * (col @ dF) / (col @ col)))
        worst[key] = {"s": float(np.max(np.abs(run.s - ref.s))),
                      "T_D'F": float(np.max(np.abs(tau - tau_ref))),
                      "lambda_R": float(np.max(np.abs(run.lambda_R), initial=0.0)),
                      "dF off g_bc": float(max(off_gbc))}
    # The motion and λ_R agree to 1e-8. T_DᵀF = B_E s̈_D + n_E agrees to 1e-5 N·m only
    # (measured 1.5e-6 for Y_A,2, 2.6e-7 for Y_A,1): the zero-order-hold compensation feeds
    # back the mean acceleration over each sample under the held u, and u differs.
    tolerance = {"s": 1e-8, "lambda_R": 1e-8, "T_D'F": 1e-5, "dF off g_bc": 1e-5}
    for key, w in worst.items():
        assert all(w[c] <= tol for c, tol in tolerance.items()), (key, worst)
    (du, dF), = _remark8_differences(remark8_runs, ["Y_A,1", "Y_A(0)"]).values()
    assert du <= TORQUE_TOL and dF <= TORQUE_TOL, f"Y_A(0) vs Y_A,1: Δu {du:.3g}, ΔF {dF:.3g}"


# --------------------------------------------------------- 4. force mode vs motion mode


def test_force_mode_reproduces_motion_mode(builtin_run: Callable[[str], Run],
                                           logs: Callable[[str], dict[str, Array]]) -> None:
    """crank_free_knob in motion mode (39); its logged λ_A(t) = f_t as a `samples` force
    profile in force mode (33): the same s_D(t) and u(t) (max abs over the samples)."""
    motion_run = builtin_run("crank_free_knob")
    logged = logs("crank_free_knob")
    task = motion_run.task
    assert "s_D" in task.task.motion and not task.task.force
    samples = tuple(zip(logged["t"].tolist(), logged["lambda_A"][:, 0].tolist(), strict=True))
    profile = ProfileSpec("f_t", task.task.location, samples=samples)
    force_task = dataclasses.replace(task, task=dataclasses.replace(
        task.task, motion={k: v for k, v in task.task.motion.items() if k != "s_D"},
        force={"f_t": profile}))
    force_run = compile_recorded(force_task)
    assert force_run.profiles.modes == ("force",)
    assert len(force_run.t) == len(logged["t"])
    i_D = motion_run.system.environment.names.index("s_D")
    ds = float(np.max(np.abs(force_run.s[:, i_D] - logged["s"][:, i_D])))
    du = float(np.max(np.abs(force_run.u - logged["u"])))
    assert ds <= MODE_TOL and du <= MODE_TOL, f"max|Δs_D| = {ds:.3g} rad, max|Δu| = {du:.3g} N·m"


# ------------------------------------------------- 5. redundancy: posture vs min torque


def test_arm7_posture_bounds_joint_velocities(builtin_run: Callable[[str], Run]) -> None:
    """7-R arm on the crank, 10 s, posture objective: max |q̇_i|/limit_i ≤ 0.5, every check
    passes."""
    run = builtin_run("crank_free_knob_arm7")
    assert run.result.duration == pytest.approx(10.0)
    ratio = float(np.max(np.abs(run.qdot) / run.system.robot.velocity_limit))
    failed = [(c.name, c.value, c.tolerance) for c in run.result.checks if not c.passed]
    assert ratio <= 0.5, f"max |q̇|/limit = {ratio:.3f}"
    assert run.check("velocity_limit_ratio").value == pytest.approx(ratio, rel=1e-12)
    assert not failed, failed


ARM7_MIN_TORQUE_WINDOW = 1.5  # [s]: the ratio exceeds 2 at t ≈ 0.24 s


def test_arm7_min_torque_joint_velocities_unbounded() -> None:
    """The same task with objective = min_torque: the self-motion is not damped and the joint
    velocities exceed twice their limits (checked over the first 1.5 s of the 10 s task)."""
    task = load_task(TASKS / "crank_free_knob_arm7.yaml")
    system = build_system(task)
    profiles = task_profiles(task, system.environment)
    window = round(ARM7_MIN_TORQUE_WINDOW * profiles.rate) + 1
    ratios, times = [], []
    for sample in itertools.islice(compile_samples(system, profiles, objective="min_torque"),
                                   window):
        ratios.append(float(np.max(np.abs(sample.state.qdot) / system.robot.velocity_limit)))
        times.append(sample.t)
    worst = int(np.argmax(ratios))
    first = next((t for t, r in zip(times, ratios, strict=True) if r > 2.0), None)
    assert ratios[worst] > 2.0, (
        f"min_torque: max velocity_limit_ratio {ratios[worst]:.3f} at t = {times[worst]:.3f} s "
        f"over the first {ARM7_MIN_TORQUE_WINDOW} s")
    assert first is not None and first < ARM7_MIN_TORQUE_WINDOW, (ratios[worst], first)


# ------------------------------------------------------------------- 6. bolt fastening


def test_valve_torque_is_the_desired_moment(builtin_run: Callable[[str], Run],
                                            logs: Callable[[str], dict[str, Array]]) -> None:
    """valve_torque, force mode with λ_A,des = M/r: T_DᵀF (logged s, logged wrench) = r λ_A
    at every sample, and = M after the force ramp, to 1e-6 N·m."""
    run = builtin_run("valve_torque")
    logged = logs("valve_torque")
    task, env = run.task, run.system.environment
    M, r = task.parameters["M"], task.parameters["r"]
    assert run.profiles.modes == ("force",)
    ramp_end = run.profiles.force["f_t"].duration
    assert 0.0 < ramp_end < 0.5 * run.result.duration
    k = env.k
    tau = np.array([env.terms(s, sd).T[:, k:].T @ F
                    for s, sd, F in zip(logged["s"], logged["sdot"], logged["F"], strict=True)])
    tau = tau[:, 0]
    after = logged["t"] >= ramp_end
    err_M = float(np.max(np.abs(tau[after] - M)))
    err_r = float(np.max(np.abs(tau - r * logged["lambda_A"][:, 0])))
    msg = (f"ramp ends at {ramp_end:.4f} s; max|T_DᵀF − M| = {err_M:.3g} N·m after it over "
           f"{int(after.sum())} samples, max|T_DᵀF − r λ_A| = {err_r:.3g} N·m")
    assert err_M <= BOLT_TOL, msg
    assert err_r <= BOLT_TOL, msg


# --------------------------------------------------------------------- 7. energy balance


@pytest.mark.parametrize("name", TASK_NAMES)
def test_energy_balance_checks(name: str, builtin_run: Callable[[str], Run]) -> None:
    """energy_balance_robot and energy_balance_environment (d > 0) ≤ 1e-6."""
    run = builtin_run(name)
    robot = run.check("energy_balance_robot")
    assert robot.value <= ENERGY_TOL and robot.passed, robot
    if run.system.environment.d:
        env = run.check("energy_balance_environment")
        assert env.value <= ENERGY_TOL and env.passed, env


def test_energy_balance_recomputed_from_the_log(logs: Callable[[str], dict[str, Array]]) -> None:
    """crank_free_knob from its MCAP: ∫uᵀq̇ dt = ΔE_robot + ∫q̇ᵀDq̇ dt + ∫vᵀF dt, energies by
    Pinocchio (armature set), v = J q̇ of the oracle's own robot model.

    The trapezoid respects the zero-order hold: over [t_i, t_i+1] u = u_i, so
    ∫uᵀq̇ ≈ u_iᵀ(q̇_i + q̇_i+1) h/2, and F jumps with u at every sample, so the end-of-step
    wrench is F(x_i+1, u_i) (oracle). A plain trapezoid on the sampled products mixes u_i+1
    into step i and is only first order (measured 5.6e-4 relative here). Second order in h: the
    relative residual (to ∫|uᵀq̇| + ∫|vᵀF|) must be ≤ 1e-4."""
    logged = logs("crank_free_knob")
    oracle = CrankOracle.from_task_file(TASKS / "crank_free_knob.yaml")
    t, q, qd, u, s, sd, F = (logged[k] for k in ("t", "q", "qdot", "u", "s", "sdot", "F"))
    h = np.diff(t)
    energy = np.array([oracle.robot_energy(qi, qdi) for qi, qdi in zip(q, qd, strict=True)])
    v = np.array([oracle.robot_jacobian(qi) @ qdi for qi, qdi in zip(q, qd, strict=True)])
    F_end = np.array([oracle.forward_dynamics(q[i + 1], qd[i + 1], s[i + 1], sd[i + 1], u[i]).F
                      for i in range(len(t) - 1)])
    p_in_start = np.einsum("ij,ij->i", u[:-1], qd[:-1])
    p_in_end = np.einsum("ij,ij->i", u[:-1], qd[1:])
    p_damp = np.einsum("ij,ij->i", qd * oracle.D, qd)
    p_contact = np.einsum("ij,ij->i", v, F)
    p_contact_end = np.einsum("ij,ij->i", v[1:], F_end)
    w_in = float(np.sum(0.5 * h * (p_in_start + p_in_end)))
    w_damp = float(np.sum(0.5 * h * (p_damp[:-1] + p_damp[1:])))
    w_contact = float(np.sum(0.5 * h * (p_contact[:-1] + p_contact_end)))
    scale = float(np.sum(0.5 * h * (np.abs(p_in_start) + np.abs(p_in_end)))
                  + np.sum(0.5 * h * (np.abs(p_contact[:-1]) + np.abs(p_contact_end))))
    dE = float(energy[-1] - energy[0])
    residual = w_in - dE - w_damp - w_contact
    rel = abs(residual) / scale
    assert rel <= ENERGY_TRAPEZOID_TOL, (
        f"∫uᵀq̇ = {w_in:.9g} J, ΔE = {dE:.3g} J, ∫q̇ᵀDq̇ = {w_damp:.9g} J, "
        f"∫vᵀF = {w_contact:.9g} J: residual {residual:.3g} J, relative {rel:.3g}")


# -------------------------------------------------------------- 8. the independent oracle


@pytest.mark.parametrize("name", ["crank_free_knob", "crank_fixed_knob"])
def test_oracle_on_compiled_samples(name: str, logs: Callable[[str], dict[str, Array]]) -> None:
    """The KKT oracle of tests/oracle.py (own Pinocchio models, task armature) at 80 logged
    samples: q̈, s̈ and F agree with the log to 1e-8 relative to max(1, |value|)."""
    logged = logs(name)
    oracle = CrankOracle.from_task_file(TASKS / f"{name}.yaml")
    assert np.all(oracle.robot.armature > 0)  # the task's armature reached the oracle
    errors: dict[str, list[float]] = {"qddot": [], "sddot": [], "F": []}
    for i in _spread(80, len(logged["t"])):
        dyn = oracle.forward_dynamics(logged["q"][i], logged["qdot"][i], logged["s"][i],
                                      logged["sdot"][i], logged["u"][i])
        for key, value in (("qddot", dyn.qddot), ("sddot", dyn.sddot), ("F", dyn.F)):
            ref = logged[key][i]
            errors[key].append(float(np.max(np.abs(value - ref) / np.maximum(1.0, np.abs(ref)))))
    worst = {key: max(v) for key, v in errors.items()}
    assert len(errors["F"]) >= 50
    assert all(w <= ORACLE_TOL for w in worst.values()), f"{name}: {worst}"
