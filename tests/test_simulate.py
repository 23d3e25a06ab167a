"""``hybridtask simulate``: the plant under feedforward and hybrid control, its report and CLI.

What is shown (SPEC §9–§12, §15), each by numbers:

1. compile → simulate on the nominal plant reproduces compile's s(t), λ(t), with the error
   falling as h⁴ (two RK4 integrations of the same zero-order-hold ODE at h and h/5);
2. on a perturbed plant (I_c, m_c × 1.2) feedforward drifts, the hybrid law does not;
3. the plant's q̈ and F at sampled control steps agree with an independent Pinocchio KKT
   oracle built with the plant's parameters (both crank tasks, nominal and perturbed);
4. the energy balance closes to the integrator's order;
5. drift control keeps the coupling residual at round-off over 10 s, while without it the
   residual grows;
6. the report: one embedded PNG per plot of the right size, summary.json valid against
   schemas/summary.schema.json, an MCAP with one message per sample and topic, no display;
7. the CLI's exit codes and messages.

Runtime is kept low by short task variants in tests/data/simulate/ (1 rad of crank in 1 s),
lower rates and module-scoped fixtures that several tests share.
"""

from __future__ import annotations

import base64
import copy
import dataclasses
import itertools
import json
import re
import struct
import traceback
from dataclasses import dataclass
from pathlib import Path

import jsonschema
import matplotlib
import numpy as np
import pinocchio as pin
import pytest
import yaml
from integration_oracle import kernel_evaluator
from typer.testing import CliRunner

import hybridtask
from hybridtask.cli import app
from hybridtask.commands.compile import compile_samples, compile_task
from hybridtask.commands.report import PLOT_SIZE, PLOTS, plan_report, summary_of, write_report
from hybridtask.commands.simulate import (
    SimulationOptions,
    SimulationResult,
    perturbed_task,
    simulate_task,
)
from hybridtask.errors import TaskFileError
from hybridtask.log import log_arrays, read_log
from hybridtask.model.coupled_kernels import CoupledKernels
from hybridtask.model.system import build_system
from hybridtask.run.reference import task_profiles
from hybridtask.run.state import State
from hybridtask.taskfile import load_task
from hybridtask.taskfile.spec import Task
from hybridtask.trajectory import Trajectory

try:
    from tests.oracle import CrankOracle, CrankParameters, _rpy
except ModuleNotFoundError:  # tests/ on sys.path but not its parent (rootdir import mode)
    from oracle import CrankOracle, CrankParameters, _rpy  # type: ignore

ROOT = Path(__file__).resolve().parents[1]
TASKS = ROOT / "tasks"
DATA = Path(__file__).resolve().parent / "data" / "simulate"
FREE = TASKS / "crank_free_knob.yaml"  # profile 2.69 s, task 4 s at 1 kHz
FREE_SHORT = DATA / "crank_free_short.yaml"  # profile 0.92 s, task 1 s at 250 Hz
FIXED_SHORT = DATA / "crank_fixed_short.yaml"  # profile 1.10 s, task 1.2 s at 200 Hz
SCHEMA = ROOT / "schemas" / "summary.schema.json"
SCALE = {"I_c": 1.2, "m_c": 1.2}  # the perturbed plant of these tests
TOPICS = ("/joint_states", "/tf", "/environment/state", "/contact/wrench", "/contact/lambda",
          "/task/desired", "/checks")
ONCE_TOPICS = ("/tf_static", "/robot_description", "/environment/description")  # at t = 0

# Measured figures, printed at the end of the module (pytest -s) for the record.
MEASURED: dict[str, object] = {}


@pytest.fixture(scope="module", autouse=True)
def _print_measured():
    yield
    if MEASURED:
        print("\n[test_simulate] measured:")
        for key, value in MEASURED.items():
            print(f"  {key}: {value}")


def at_rate(task: Task, rate: float) -> Task:
    """The task at another control rate (same profiles)."""
    return dataclasses.replace(task, task=dataclasses.replace(task.task, rate=float(rate)))


def motion_error(r: SimulationResult) -> float:
    """‖s − s_des‖∞ over the motion-driven coordinates and the samples [rad]."""
    return float(np.max(np.abs(r.s - r.s_des)[:, r.motion_driven]))


def force_error(r: SimulationResult) -> float:
    """‖λ − λ_des‖∞ over the force-driven components (here every λ_R) [N, N·m]."""
    return float(np.max(np.abs(r.lam - r.lam_des)[:, r.force_driven]))


def check(r: SimulationResult | dict, name: str):
    checks = r.checks if isinstance(r, SimulationResult) else r["checks"]
    for c in checks:
        if (c.name if isinstance(r, SimulationResult) else c["name"]) == name:
            return c
    raise AssertionError(f"no check {name}")


# ---------------------------------------------------------------------------------------
# 1. Nominal plant, feedforward: simulate reproduces compile, with RK4's order.

CONVERGENCE_RATES = (250, 500, 1000)


@dataclass
class Convergence:
    s_error: dict[int, float]  # max |s_sim − s_compile| over samples and coordinates [rad]
    lam_error: dict[int, float]  # max |λ_sim − λ_compile| [N, N·m]
    torques_equal: dict[int, bool]
    results: dict[int, SimulationResult]


@pytest.fixture(scope="module")
def convergence() -> Convergence:
    base = load_task(FREE_SHORT)
    out = Convergence({}, {}, {}, {})
    for rate in CONVERGENCE_RATES:
        task = at_rate(base, rate)
        system = build_system(task)
        s, lam, u = [], [], []
        for sample in compile_samples(system, task_profiles(task, system.environment)):
            s.append(sample.state.s)
            lam.append(np.concatenate((sample.dynamics.lambda_A, sample.dynamics.lambda_R)))
            u.append(sample.control.u)
        r = simulate_task(task, SimulationOptions())  # feedforward, compiled on the fly
        out.torques_equal[rate] = r.u.shape == np.shape(u) and bool(np.array_equal(r.u, u))
        out.s_error[rate] = float(np.max(np.abs(r.s - np.array(s))))
        out.lam_error[rate] = float(np.max(np.abs(r.lam - np.array(lam))))
        out.results[rate] = r
    MEASURED["1. max|s_sim - s_compile| by rate [rad]"] = out.s_error
    MEASURED["1. max|lam_sim - lam_compile| by rate [N]"] = out.lam_error
    return out


def _orders(errors: dict[int, float]) -> list[float]:
    rates = sorted(errors)
    return [float(np.log2(errors[a] / errors[b])) for a, b in itertools.pairwise(rates)]


def test_feedforward_applies_exactly_the_compiled_torques(convergence: Convergence) -> None:
    # Same sequence bit for bit: the difference below is the integrators', nothing else.
    assert all(convergence.torques_equal.values()), convergence.torques_equal


def test_nominal_simulation_reproduces_compile_with_fourth_order(
        convergence: Convergence) -> None:
    # compile integrates the ZOH ODE by RK4 at h = 1/rate (global error C h⁴ + O(h⁵)),
    # simulate the same ODE with the same torques by RK4 at h/5 (C h⁴/625): their difference
    # is ≈ C h⁴ (1 − 5⁻⁴), so it falls by 2⁴ = 16 per halving of h. The observed order must
    # be ≥ 3.5 (4 minus room for the O(h⁵) terms); measured 3.99 and 3.97.
    # λ is an algebraic (smooth) function of (q, q̇, s, ṡ, u) by (25), so it inherits the order.
    e_s, e_lam = convergence.s_error, convergence.lam_error
    assert e_s[250] > 1e-12, "simulate must integrate on its own, not replay compile's states"
    orders_s, orders_lam = _orders(e_s), _orders(e_lam)
    MEASURED["1. observed order s (250→500, 500→1000)"] = orders_s
    MEASURED["1. observed order λ (250→500, 500→1000)"] = orders_lam
    assert min(orders_s) >= 3.5, (orders_s, e_s)
    assert min(orders_lam) >= 3.5, (orders_lam, e_lam)
    # At 1 kHz (the tasks' rate) the bound of the brief, 1e-6 rad (C ≈ 8.6 rad/s⁴ measured
    # gives 8.6e-12 rad); for λ the same 1e-6 in N (measured 2.3e-11 N).
    assert e_s[1000] <= 1e-6
    assert e_lam[1000] <= 1e-6


def test_nominal_simulation_tracks_the_desired_motion(convergence: Convergence) -> None:
    # compile tracks s_des to its s_tracking_rad tolerance 1e-6 rad (SPEC §10) and simulate
    # reproduces compile to ≤ 1e-6 rad (above): so |s − s_des| ≤ 2e-6 rad; λ_R (desired 0)
    # to 1e-6 N likewise; every simulate check passes.
    r = convergence.results[1000]
    assert motion_error(r) <= 2e-6
    assert force_error(r) <= 2e-6
    assert r.passed, [c for c in r.checks if not c.passed]


# ---------------------------------------------------------------------------------------
# 2. Perturbed plant: feedforward drifts, hybrid tracks.

PERTURBED_RATE = 250  # [Hz]: the hybrid law's errors below are rate-independent (1 kHz:
# 3.53e-3 rad, 0.16 N; 250 Hz: 3.55e-3 rad, 0.25 N), the run 4× cheaper.


@pytest.fixture(scope="module")
def perturbed() -> dict[str, SimulationResult]:
    task = at_rate(load_task(FREE), PERTURBED_RATE)
    return {controller: simulate_task(task, SimulationOptions(controller=controller,
                                                             scale=SCALE))
            for controller in ("feedforward", "hybrid")}


def test_perturbed_plant_has_the_scaled_parameters(perturbed) -> None:
    nominal = yaml.safe_load(FREE.read_text(encoding="utf-8"))["parameters"]
    for r in perturbed.values():
        assert r.parameters["I_c"] == pytest.approx(1.2 * nominal["I_c"], rel=1e-15)
        assert r.parameters["m_c"] == pytest.approx(1.2 * nominal["m_c"], rel=1e-15)
        assert r.nominal_parameters == {k: float(v) for k, v in nominal.items()}


def test_feedforward_drifts_on_a_perturbed_plant(perturbed) -> None:
    # The compiled torques are right for the nominal crank only: with 20 % more inertia and
    # gravity torque the open loop falls behind and never recovers. > 0.1 rad is the bound
    # of the brief ("drifts"); measured 6.98 rad (the crank falls back).
    ff = perturbed["feedforward"]
    MEASURED["2. feedforward ‖s − s_des‖∞ [rad]"] = motion_error(ff)
    MEASURED["2. feedforward ‖λ_R − λ_R,des‖∞ [N]"] = force_error(ff)
    assert motion_error(ff) > 0.1
    assert not check(ff, "sim_s_tracking_rad").passed


def test_hybrid_tracks_on_a_perturbed_plant(perturbed) -> None:
    # Hybrid: (39) on the nominal model plus PD (kp = 400 s⁻², kd = 40 s⁻¹). The model error
    # in the crank's generalized force is ΔI_c s̈ + Δ(g l_c m_c) cos s_D ≤ 0.006·6 + 0.118
    # = 0.15 N·m, over an effective inertia ≥ I_c = 0.036 kg·m²: an unmodelled acceleration
    # δ ≤ 4.3 rad/s², i.e. a PD error ≤ δ/kp ≈ 1.1e-2 rad: the 1e-2 rad bound (measured
    # 3.5e-3: the robot's exactly known inertia carries much of the load). λ_R: the PI
    # on λ rejects the force error to the simulate check's default 0.5 N (measured 0.25 N).
    hy, ff = perturbed["hybrid"], perturbed["feedforward"]
    MEASURED["2. hybrid ‖s − s_des‖∞ [rad]"] = motion_error(hy)
    MEASURED["2. hybrid ‖λ_R − λ_R,des‖∞ [N]"] = force_error(hy)
    MEASURED["2. feedforward / hybrid factor"] = motion_error(ff) / motion_error(hy)
    assert motion_error(hy) <= 1e-2
    assert force_error(hy) <= 0.5
    assert check(hy, "sim_lambda_tracking_N").passed
    assert check(hy, "sim_lambda_tracking_Nm").passed
    assert motion_error(ff) >= 100 * motion_error(hy)


# ---------------------------------------------------------------------------------------
# 3. The plant's q̈ and F against the independent oracle, with the plant's parameters.

ORACLE_SAMPLES = 34  # control steps per simulation (≥ 30)
ORACLE_TOL = 1e-8  # SPEC §15


def oracle_for(path: Path, parameters: dict[str, float]) -> CrankOracle:
    """CrankOracle of a crank task file (robot, tool read with PyYAML) with given parameters.

    This is CrankOracle.from_task_file with the parameters replaced (the plant's)."""
    doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    rob = doc["robot"]
    tool = rob.get("tool") or {}
    placement = pin.SE3(_rpy(tool.get("rpy", [0, 0, 0])),
                        np.array(tool.get("xyz", [0, 0, 0]), dtype=float))
    params = CrankParameters(**{f: float(parameters[f])
                                for f in CrankParameters.__dataclass_fields__})
    return CrankOracle(path.parent / rob["urdf"], rob["frame"], placement, params,
                       free_knob=bool(doc["environment"].get("kinematic")),
                       armature=rob.get("armature", 0.0))


@dataclass
class PlantSamples:
    """The plant's state, torque and dynamics at control steps (one row per step)."""

    path: Path
    parameters: dict[str, float]  # the plant's, computed here from the YAML and the scale
    perturbed: bool
    q: np.ndarray
    qdot: np.ndarray
    s: np.ndarray
    sdot: np.ndarray
    u: np.ndarray
    qddot: np.ndarray
    sddot: np.ndarray
    F: np.ndarray


def _plant_parameters(path: Path, scale: dict[str, float]) -> dict[str, float]:
    par = {k: float(v) for k, v in yaml.safe_load(path.read_text())["parameters"].items()}
    return {k: v * scale.get(k, 1.0) for k, v in par.items()}


def _pick(n: int) -> np.ndarray:
    return np.unique(np.linspace(0, n - 1, ORACLE_SAMPLES).round().astype(int))


def samples_from_mcap(path: Path, log: Path, scale: dict[str, float]) -> PlantSamples:
    """From the simulation's MCAP: the plant's acceleration and wrench at each sample."""
    c = read_log(log)
    js = log_arrays(c, "/joint_states", ["joints.position", "joints.velocity",
                                         "joints.acceleration", "joints.effort"])
    env = log_arrays(c, "/environment/state", ["s", "s_dot", "s_ddot"])
    w = log_arrays(c, "/contact/wrench", ["wrench"])["wrench"]
    i = _pick(len(w))
    return PlantSamples(path, _plant_parameters(path, scale), bool(scale),
                        js["joints.position"][i], js["joints.velocity"][i], env["s"][i],
                        env["s_dot"][i], js["joints.effort"][i], js["joints.acceleration"][i],
                        env["s_ddot"][i], w[i])


def samples_by_kernels(path: Path, task: Task, r: SimulationResult,
                       scale: dict[str, float]) -> PlantSamples:
    """Recomputed at the simulation's samples by hybridtask.model.coupled_kernels on the plant
    system."""
    plant = build_system(perturbed_task(task, {}, scale))
    profiles = task_profiles(task, plant.environment)
    evaluate = kernel_evaluator(plant, CoupledKernels(plant.environment, plant.robot.n,
                                                      profiles.motion_mask, "min_torque"))
    i = _pick(len(r.t))
    rows = [evaluate(State(r.q[j], r.qdot[j], r.s[j], r.sdot[j]), r.u[j])[0] for j in i]
    F = np.array([fd.F for fd in rows])
    # the recomputation is the plant's dynamics of the simulation (same F as recorded)
    np.testing.assert_allclose(F, r.F[i], rtol=0, atol=1e-12)
    return PlantSamples(path, _plant_parameters(path, scale), bool(scale), r.q[i], r.qdot[i],
                        r.s[i], r.sdot[i], r.u[i], np.array([fd.qddot for fd in rows]),
                        np.array([fd.sddot for fd in rows]), F)


@pytest.fixture(scope="module")
def free_logged(tmp_path_factory) -> tuple[SimulationResult, Path]:
    """The short free-knob task, nominal, feedforward, with its MCAP (250 Hz, 251 samples)."""
    log = tmp_path_factory.mktemp("free_logged") / "simulation.mcap"
    return simulate_task(FREE_SHORT, SimulationOptions(), log=log), log


@pytest.fixture(scope="module")
def fixed_logged(tmp_path_factory) -> dict[str, tuple[SimulationResult, Path]]:
    """The short fixed-knob task: nominal feedforward and perturbed hybrid, with MCAPs."""
    out = {}
    for name, options in (("nominal", SimulationOptions()),
                          ("perturbed", SimulationOptions(controller="hybrid", scale=SCALE))):
        log = tmp_path_factory.mktemp(f"fixed_{name}") / "simulation.mcap"
        out[name] = (simulate_task(FIXED_SHORT, options, log=log), log)
    return out


@pytest.fixture(params=["free_nominal", "free_perturbed", "fixed_nominal", "fixed_perturbed"])
def plant_samples(request) -> PlantSamples:
    if request.param == "free_nominal":
        return samples_from_mcap(FREE_SHORT, request.getfixturevalue("free_logged")[1], {})
    if request.param == "free_perturbed":
        r = request.getfixturevalue("perturbed")["hybrid"]
        return samples_by_kernels(FREE, at_rate(load_task(FREE), PERTURBED_RATE), r, SCALE)
    name = request.param.split("_")[1]
    log = request.getfixturevalue("fixed_logged")[name][1]
    return samples_from_mcap(FIXED_SHORT, log, SCALE if name == "perturbed" else {})


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    """max |a − b| / max(1, |b|): absolute for small values, relative for large."""
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b))))


def test_plant_dynamics_agree_with_the_oracle(plant_samples: PlantSamples, request) -> None:
    # SPEC §15: q̈ and F of §5 agree with the full-coordinate KKT solve to 1e-8 (measured
    # ≤ 6e-13). The oracle is built with the plant's parameters (I_c, m_c × 1.2 when
    # perturbed), derived here from the YAML, not taken from hybridtask.
    p = plant_samples
    assert len(p.q) >= 30
    oracle = oracle_for(p.path, p.parameters)
    worst = {"qddot": 0.0, "sddot": 0.0, "F": 0.0}
    for j in range(len(p.q)):
        ref = oracle.forward_dynamics(p.q[j], p.qdot[j], p.s[j], p.sdot[j], p.u[j])
        assert ref.kkt_residual < 1e-12
        worst["qddot"] = max(worst["qddot"], _rel(p.qddot[j], ref.qddot))
        worst["sddot"] = max(worst["sddot"], _rel(p.sddot[j], ref.sddot))
        worst["F"] = max(worst["F"], _rel(p.F[j], ref.F))
    MEASURED[f"3. oracle agreement {request.node.callspec.id}"] = worst
    assert max(worst.values()) <= ORACLE_TOL, worst
    if p.perturbed:
        # The comparison can tell the plants apart: the nominal oracle disagrees.
        nominal = oracle_for(p.path, _plant_parameters(p.path, {}))
        diff = max(_rel(p.F[j], nominal.forward_dynamics(p.q[j], p.qdot[j], p.s[j],
                                                          p.sdot[j], p.u[j]).F)
                   for j in range(len(p.q)))
        MEASURED[f"3. nominal oracle vs perturbed plant {request.node.callspec.id}"] = diff
        assert diff > 1e-3


# ---------------------------------------------------------------------------------------
# 4. Energy balance.


def test_energy_balance_nominal(convergence: Convergence) -> None:
    # SPEC §10. The work integrals are RK4 quadratures with the method's own weights over the
    # same stages as the state, so the balance closes to O(h⁴) (and drift control moves q, q̇
    # by O(h⁵) per step); the check's tolerance is 1e-6 relative; measured ~1e-13.
    r = convergence.results[1000]
    robot, env = check(r, "energy_balance_robot"), check(r, "energy_balance_environment")
    MEASURED["4. energy_balance_robot / _environment (1 kHz)"] = (robot.value, env.value)
    assert robot.passed and env.passed
    assert robot.value <= 1e-6 and env.value <= 1e-6
    # Independently: the energies from the oracle's own Pinocchio models (robot from the
    # URDF with armature, crank as a body), the work from the simulation's accounting.
    oracle = CrankOracle.from_task_file(FREE_SHORT)
    w_in, w_damp, w_contact, w_diss = r.energy[-1]
    dE_robot = (oracle.robot_energy(r.q[-1], r.qdot[-1])
                - oracle.robot_energy(r.q[0], r.qdot[0]))
    dE_env = oracle.env_energy(r.s[-1], r.sdot[-1]) - oracle.env_energy(r.s[0], r.sdot[0])
    assert abs(w_contact) > 0.1 and w_in > 1.0  # a non-trivial energy flow [J]
    robot_rel = abs(w_in - dE_robot - w_damp - w_contact) / (abs(w_in) + abs(w_contact))
    env_rel = abs(w_contact - dE_env - w_diss) / abs(w_contact)
    MEASURED["4. balance with the oracle's energies (robot, env)"] = (robot_rel, env_rel)
    assert robot_rel <= 1e-6 and env_rel <= 1e-6
    # The environment's residual falls with h (RK4 quadrature: order 4; measured 14× from
    # 250 to 500 Hz, order 3.8; at 1 kHz it reaches round-off). The robot's does not: with
    # drift control it sits at a rate-independent ~6e-12 J (8e-13 relative), the energy of
    # the first projection of the initial state, whose IK is exact to 6e-13 only.
    env_by_rate = {rate: check(res, "energy_balance_environment").value
                   for rate, res in convergence.results.items()}
    MEASURED["4. energy_balance_environment by rate"] = env_by_rate
    assert env_by_rate[250] >= 2**3 * env_by_rate[500]
    # The balance holds along the run, not only at its end.
    scale = r.energy_scale
    assert np.max(np.abs(r.energy_residual[:, 1])) / scale <= 1e-6
    assert np.max(np.abs(r.energy_residual[:, 0])) / (scale + abs(w_in)) <= 1e-6


# ---------------------------------------------------------------------------------------
# 5. Drift over 10 s.

DRIFT_RATE = 200  # [Hz], RK4 at 1 kHz; the full task at 1 kHz would cost ~30 s per run


@pytest.fixture(scope="module")
def drift(tmp_path_factory) -> dict[bool, SimulationResult]:
    task = at_rate(load_task(FREE), DRIFT_RATE)
    torques = tmp_path_factory.mktemp("drift") / "compiled.mcap"
    compile_task(task, torques)  # compiled once, applied to both runs (held after 4 s)
    return {dc: simulate_task(task, SimulationOptions(duration=10.0, drift_control=dc,
                                                      torques=torques))
            for dc in (True, False)}


def test_drift_control_keeps_the_coupling(drift) -> None:
    # With drift control the residual measured after each RK4 step, before the projection,
    # is one step's local error, O(h⁵) ≈ 1e-15 here: ≤ 1e-9 (the check's tolerance) always.
    on, off = drift[True], drift[False]
    assert on.t[-1] == pytest.approx(10.0)
    first, last = on.t <= 1.0, on.t >= on.t[-1] - 1.0
    MEASURED["5. with drift control: max coupling residual"] = float(np.max(on.coupling))
    MEASURED["5. without: final, first-second max, last-second max"] = (
        float(off.coupling[-1]), float(np.max(off.coupling[first])),
        float(np.max(off.coupling[last])))
    assert np.max(on.coupling) <= 1e-9
    assert check(on, "coupling_residual").passed
    # Without it the errors accumulate (nothing pulls the state back onto k(q) = Γ(s)).
    assert off.coupling[-1] > 10 * np.max(on.coupling)
    assert np.max(off.coupling[last]) > np.max(off.coupling[first])
    # The motion itself is unaffected at this level (both runs track to the same 1e-3).
    assert motion_error(on) <= 1e-3 and motion_error(off) <= 1e-3


# ---------------------------------------------------------------------------------------
# 6. The report.

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_size(data: bytes) -> tuple[int, int]:
    """(width, height) from a PNG's IHDR chunk (the first chunk, at byte 8)."""
    assert data[:8] == PNG_SIGNATURE
    length, kind = struct.unpack(">I4s", data[8:16])
    assert kind == b"IHDR" and length == 13
    return struct.unpack(">II", data[16:24])


@pytest.fixture(scope="module")
def schema() -> dict:
    doc = json.loads(SCHEMA.read_text(encoding="utf-8"))
    jsonschema.Draft202012Validator.check_schema(doc)
    return doc


def test_report_files_and_plots(free_logged, tmp_path, monkeypatch, schema) -> None:
    monkeypatch.delenv("MPLBACKEND", raising=False)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    result, _ = free_logged
    plan = plan_report(tmp_path, ())
    assert plan is not None
    paths = write_report(result, plan)
    assert matplotlib.get_backend().lower() == "agg"
    assert set(paths) == {*PLOTS, "report.html", "summary.json"}
    html = (tmp_path / "report.html").read_text(encoding="utf-8")
    images = re.findall(r"<figure id='([^']+)'><img alt='[^']+' "
                        r"src='data:image/png;base64,([A-Za-z0-9+/=]+)'", html)
    # this task has every figure: one <img> per plot, in order
    assert [f"{name}.png" for name, _ in images] == list(PLOTS)
    assert html.count("<img") == len(PLOTS)
    assert "http://" not in html and "https://" not in html  # self-contained
    for stem, data in images:
        name = f"{stem}.png"
        png = base64.b64decode(data, validate=True)
        assert png_size(png) == PLOT_SIZE, name
        file = tmp_path / name
        assert file.stat().st_size > 0
        assert file.read_bytes() == png  # the page embeds exactly the PNG files
        assert png_size(file.read_bytes()) == PLOT_SIZE
        image = matplotlib.image.imread(file)  # decodes; rows × columns = height × width
        assert image.shape[:2] == (PLOT_SIZE[1], PLOT_SIZE[0])
    summary = json.loads((tmp_path / "summary.json").read_text(encoding="utf-8"))
    jsonschema.validate(summary, schema, cls=jsonschema.Draft202012Validator)
    assert summary == json.loads(json.dumps(summary_of(result)))
    assert summary["samples"] == len(result.t) and summary["passed"] is result.passed
    assert set(summary["tracking"]) == {"s_K", "s_D", "f_b", "f_c", "m_y0", "m_z0"}
    # no leftover temporary files in the report folder
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(paths)


def test_simulation_mcap_reads_back(free_logged) -> None:
    result, log = free_logged
    contents = read_log(log)  # every CRC checked
    assert set(TOPICS) <= set(contents.topics)
    for topic, count in contents.topics.items():  # one message per control sample
        assert count == (1 if topic in ONCE_TOPICS else len(result.t)), topic
    assert contents.start_time == 0
    assert contents.end_time == round(result.t[-1] * 1e9)
    assert contents.summary["task"] == result.task
    assert contents.summary["controller"] == "feedforward"
    q = log_arrays(contents, "/joint_states", ["joints.position", "joints.effort"])
    np.testing.assert_array_equal(q["joints.position"], result.q)  # JSON floats round-trip
    np.testing.assert_array_equal(q["joints.effort"], result.u)
    w = log_arrays(contents, "/contact/wrench", ["wrench"])["wrench"]
    np.testing.assert_array_equal(w, result.F)


SIM_ARRAYS = {"t": (), "q": ("n",), "qdot": ("n",), "qddot": ("n",), "u": ("n",), "s": ("e",),
              "sdot": ("e",), "sddot": ("e",), "lambda_A": ("d",), "lambda_R": ("r",),
              "F": (6,)}


def test_simulation_result_holds_named_arrays_and_per_sample_checks(free_logged) -> None:
    r, _ = free_logged
    traj = r.trajectory
    assert isinstance(traj, Trajectory)  # the class compile and read_log return
    N, sizes = len(r.t), {"n": 6, "e": 2, "d": 1, "r": 4}
    assert N == 251  # 1 s at 250 Hz
    for name, shape in SIM_ARRAYS.items():
        assert getattr(traj, name).shape == (N, *(sizes.get(k, k) for k in shape)), name
    for name in ("t", "q", "qdot", "qddot", "u", "s", "sdot", "sddot", "F"):
        assert getattr(r, name) is getattr(traj, name), name  # the result's are the same
    np.testing.assert_array_equal(r.lam, np.hstack((traj.lambda_A, traj.lambda_R)))
    assert traj.coordinate_names == r.coordinate_names == ("s_K", "s_D")
    assert traj.force_names == r.force_names == ("f_t", "f_b", "f_c", "m_y0", "m_z0")
    assert traj.coordinate_units == ("rad", "rad")
    assert traj.force_units == ("N", "N", "N", "N·m", "N·m")
    assert traj.joint_units == ("rad",) * 6 and len(r.joint_names) == 6
    # Every per-sample check of simulate, (N,) each; its maximum is the worst value the
    # checks report (all are upper bounds), bit for bit. The energy balances are of the run
    # as a whole: no per-sample values.
    assert list(traj.checks) == ["coupling_residual", "velocity_residual", "torque_limit_ratio",
                                 "sim_s_tracking_rad", "sim_lambda_tracking_N",
                                 "sim_lambda_tracking_Nm"]
    worst = {c.name: c for c in r.checks}
    for name, values in traj.checks.items():
        assert values.shape == (N,), name
        assert worst[name].bound == "max"
        assert float(np.max(values)) == worst[name].value, name
        assert r.t[int(np.argmax(values))] == worst[name].time, name
    assert {"energy_balance_robot", "energy_balance_environment"} <= set(worst) - set(traj.checks)
    # ... and they are what they say: the s tracking check is max |s − s_des| per sample.
    np.testing.assert_array_equal(traj.checks["sim_s_tracking_rad"],
                                  np.max(np.abs(r.s - r.s_des), axis=1))
    assert r.coupling is traj.checks["coupling_residual"]


def test_simulation_result_accelerations_are_the_derivatives_of_its_velocities(
        convergence: Convergence) -> None:
    # (q̇_{k+1} − q̇_k)/h is the mean acceleration over the period after sample k, q̈_k its
    # value at the period's start: they differ by (h/2)·(the jerk) to first order, so the
    # difference must fall as h (observed order 1.00 between 250, 500 and 1000 Hz; a q̈ of
    # the period's end, or none, would not). For s, whose desired profile is jerk-limited
    # (60 rad/s³, which the nominal plant tracks to 1e-5 rad), the difference is at most
    # (h/2)·60 rad/s³ (measured 0.79 of it at each rate).
    errors: dict[str, dict[int, float]] = {"q": {}, "s": {}}
    for rate, r in convergence.results.items():
        h = 1.0 / r.rate
        for name, v, a in (("q", r.qdot, r.qddot), ("s", r.sdot, r.sddot)):
            errors[name][rate] = float(np.max(np.abs(np.diff(v, axis=0) / h - a[:-1])))
        assert errors["s"][rate] <= 0.5 * h * 60.0, (rate, errors)
        assert errors["q"][rate] <= 0.05 * float(np.max(np.abs(r.qddot)))
    MEASURED["A. max|Δq̇/h − q̈| by rate [rad/s²]"] = errors["q"]
    for name in ("q", "s"):
        assert min(_orders(errors[name])) >= 0.9, errors


def test_simulation_result_is_frozen_and_json_ready(free_logged) -> None:
    r, _ = free_logged
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.controller = "hybrid"  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.trajectory.u = r.u  # type: ignore[misc]
    with pytest.raises(AttributeError):  # the arrays are the trajectory's: no setter either
        r.u = r.u  # type: ignore[misc]
    text = json.dumps(r.to_dict(), allow_nan=False)
    doc = json.loads(text)
    assert doc["trajectory"]["u"] == r.u.tolist()  # floats round-trip through JSON exactly
    assert doc["trajectory"]["checks"]["coupling_residual"] == r.coupling.tolist()
    assert np.isnan(r.lam_des[:, 0]).all()  # f_t: motion-driven, no desired force ...
    assert {row[0] for row in doc["lambda_des"]} == {"nan"}  # ... as a string, not NaN
    assert doc["checks"] == [c.to_dict() for c in r.checks]
    assert doc["passed"] is r.passed and doc["tracking"] == r.tracking()
    assert doc["tracking_units"] == {"s_K": "rad", "s_D": "rad", "f_b": "N", "f_c": "N",
                                     "m_y0": "N·m", "m_z0": "N·m"}


def test_read_log_of_a_simulation_gives_the_result_s_arrays(free_logged) -> None:
    r, log = free_logged
    back, mine = hybridtask.read_log(log), r.trajectory
    np.testing.assert_allclose(back.t, mine.t, rtol=0, atol=0.5e-9)  # the log's times are [ns]
    for name in SIM_ARRAYS:
        if name != "t":
            np.testing.assert_array_equal(getattr(back, name), getattr(mine, name), name)
    logged = [name for name in mine.checks if name != "velocity_residual"]  # not on /checks
    assert list(back.checks) == logged
    for name in logged:
        np.testing.assert_array_equal(back.checks[name], mine.checks[name], name)
    for name in ("joint_names", "joint_units", "coordinate_names", "coordinate_units",
                 "active_names", "reaction_names", "force_units"):
        assert getattr(back, name) == getattr(mine, name), name


def test_summary_schema_is_strict(free_logged, schema) -> None:
    validator = jsonschema.Draft202012Validator(schema)
    good = json.loads(json.dumps(summary_of(free_logged[0])))
    assert validator.is_valid(good)
    nonfinite = copy.deepcopy(good)  # what summary_of writes for non-finite check values
    nonfinite["checks"][0].update(value="inf", time="nan", first_failure=0.5)
    assert validator.is_valid(nonfinite)
    bad = []
    extra = copy.deepcopy(good)
    extra["unexpected"] = 1
    bad.append(extra)
    missing = copy.deepcopy(good)
    del missing["tracking"]
    bad.append(missing)
    rms = copy.deepcopy(good)
    del rms["tracking"]["s_D"]["rms"]
    bad.append(rms)
    check_extra = copy.deepcopy(good)
    check_extra["checks"][0]["extra"] = True
    bad.append(check_extra)
    bound = copy.deepcopy(good)
    bound["checks"][0]["bound"] = "above"
    bad.append(bound)
    string_number = copy.deepcopy(good)
    string_number["checks"][0]["value"] = "1e-3"
    bad.append(string_number)
    torque = copy.deepcopy(good)
    torque["torques"][0]["peak"] = "inf"  # summary_of never writes these as strings
    bad.append(torque)
    for doc in bad:
        assert not validator.is_valid(doc)


# ---------------------------------------------------------------------------------------
# 7. The CLI.

runner = CliRunner()


def invoke(*args: str):
    return runner.invoke(app, ["simulate", *map(str, args)])


def _no_traceback(res) -> None:
    assert "Traceback" not in res.output
    assert res.exception is None or isinstance(res.exception, SystemExit), (
        "".join(traceback.format_exception(res.exception)))
    assert "internal error" not in res.output


def test_cli_unknown_parameter(tmp_path) -> None:
    res = invoke(FREE_SHORT, "--set", "unknown_param=1", "-o", tmp_path)
    assert res.exit_code == 2
    _no_traceback(res)
    assert "unknown_param" in res.output
    for name in ("I_c", "m_c", "l_c", "D_c"):  # the valid names are listed
        assert name in res.output


def test_cli_assignment_without_value(tmp_path) -> None:
    res = invoke(FREE_SHORT, "--set", "m_c", "-o", tmp_path)
    assert res.exit_code == 2
    _no_traceback(res)
    assert "m_c" in res.output


def test_cli_unknown_controller(tmp_path) -> None:
    res = invoke(FREE_SHORT, "--controller", "bogus", "-o", tmp_path)
    assert res.exit_code == 2
    _no_traceback(res)
    assert "bogus" in res.output
    assert "feedforward" in res.output and "hybrid" in res.output


def test_cli_json_run(tmp_path, schema) -> None:
    res = invoke(FREE_SHORT, "--json", "-o", tmp_path)
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)  # stdout holds the JSON only (progress is off/stderr)
    assert "tracking" in summary and "checks" in summary
    jsonschema.validate(summary, schema, cls=jsonschema.Draft202012Validator)
    assert summary["passed"] is True and summary["perturbation"] == {}
    # Nominal plant at 250 Hz: simulate reproduces compile to O(h⁴) (2e-9 rad, test 1), and
    # compile's own ZOH tracking error is O(h²) (3.4e-7, 1.3e-6, 5.4e-6 rad at 1000, 500,
    # 250 Hz): its 1e-6 rad tolerance at 1 kHz scaled by (1000/250)² gives 1.6e-5 rad.
    assert summary["tracking"]["s_D"]["max"] <= 1.6e-5
    for name in (*PLOTS, "report.html", "summary.json", "simulation.mcap"):
        assert Path(summary["outputs"][name]).stat().st_size > 0, name
    written = json.loads((tmp_path / "summary.json").read_text(encoding="utf-8"))
    jsonschema.validate(written, schema, cls=jsonschema.Draft202012Validator)


def test_cli_tracking_table_has_units(tmp_path) -> None:
    res = invoke(FREE_SHORT, "--duration", "0.2", "-o", tmp_path)
    assert res.exit_code == 0, res.output
    table = res.output[res.output.index("tracking"):res.output.index("checks")]
    header = next(line for line in table.splitlines() if "max |error|" in line)
    assert "unit" in header and "RMS error" in header
    rows = {line.split()[1]: line.split()[3] for line in table.splitlines()
            if len(line.split()) > 4 and line.split()[1] in ("s_K", "s_D", "f_b", "m_z0")}
    assert rows == {"s_K": "rad", "s_D": "rad", "f_b": "N", "m_z0": "N·m"}, table


def test_cli_perturbed_plant_fails_a_tracking_check(tmp_path) -> None:
    res = invoke(FREE_SHORT, "--scale", "I_c=1.2", "--scale", "m_c=1.2", "--json", "-o",
                 tmp_path)
    assert res.exit_code == 1, res.output  # well-formed, a check fails
    summary = json.loads(res.stdout)
    assert summary["passed"] is False
    assert summary["perturbation"] == pytest.approx({"I_c": 0.036, "m_c": 1.2})
    s_check = check(summary, "sim_s_tracking_rad")
    assert s_check["passed"] is False and s_check["value"] > s_check["tolerance"]
    assert (tmp_path / "report.html").exists()  # the report is written for a failed run too


def test_library_rejects_bad_options() -> None:
    with pytest.raises(TaskFileError, match="feedforward, hybrid"):
        simulate_task(FREE_SHORT, SimulationOptions(controller="bogus"))
    with pytest.raises(TaskFileError, match="substeps"):
        simulate_task(FREE_SHORT, SimulationOptions(substeps=0))
    with pytest.raises(TaskFileError, match="I_c"):
        simulate_task(FREE_SHORT, SimulationOptions(set={"nope": 1.0}))


# ---------------------------------------------------------------------------------------
# Regressions: bugs found while writing these tests (first written as strict xfails; fixed
# in hybridtask since, so they are plain tests now).


def test_torques_compiled_at_another_rate(tmp_path) -> None:
    # Was: simulate --torques applied a compiled MCAP's torques one per control sample,
    # ignoring their log times: torques compiled at 500 Hz, simulated at 250 Hz, were played
    # back at half speed (max|s − s_des| = 2.28 rad, silently).
    compiled = tmp_path / "compiled_500Hz.mcap"
    compile_task(FREE_SHORT, compiled, rate=500)
    try:
        r = simulate_task(FREE_SHORT, SimulationOptions(torques=compiled))  # 250 Hz
    except TaskFileError as e:  # refuse, naming both rates ...
        assert "500" in str(e) and "250" in str(e)
    else:  # ... or resample the torques by time (zero-order hold) and track
        assert motion_error(r) <= 1e-3
    res = invoke(FREE_SHORT, "--torques", compiled, "-o", tmp_path / "out")
    assert res.exit_code in (0, 2)  # an input error, or a passing run
    _no_traceback(res)


@pytest.fixture(scope="module")
def arm7_torques(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("arm7") / "arm7.mcap"
    compile_task(TASKS / "crank_free_knob_arm7.yaml", path, rate=100)
    return path


def test_torques_of_another_robot(tmp_path, arm7_torques) -> None:
    # Was: an MCAP of another robot (7 joints for a 6-joint task) ended in "internal error:
    # ValueError: Output array is the wrong shape", exit 3. Expected: exit 2 naming joints.
    res = invoke(FREE_SHORT, "--torques", arm7_torques, "-o", tmp_path)
    assert res.exit_code == 2
    _no_traceback(res)
    assert "joint" in res.output


def test_damping_perturbation_is_reported(schema) -> None:
    # Was: --damping-scale perturbed the plant but summary.json's "perturbation" was {} and
    # the report said "plant perturbation: none".
    task = at_rate(load_task(FREE_SHORT), 50)
    summary = json.loads(json.dumps(summary_of(simulate_task(
        task, SimulationOptions(robot_damping_scale=2.0)))))
    jsonschema.validate(summary, schema, cls=jsonschema.Draft202012Validator)
    assert summary["perturbation"] != {}
    assert any("damping" in k and v == 2.0 for k, v in summary["perturbation"].items())
