"""``simulate``: the coupled robot–environment system under a controller
(docs/model.md#the-two-loops-compile-and-simulate).

The plant is the task's model, optionally perturbed (``--set m_c=1.2``, ``--scale I_c=1.1``,
a different robot damping). It is integrated by RK4 at a multiple of the control rate with
the torques held over each control period (zero-order hold), and its coupling restored
after every step (drift control; the drift is a check). Controllers:

- ``feedforward``: the compiled torques (from an MCAP, or compiled on the fly);
- ``hybrid``: the inverse-dynamics law (33)/(39) on the *nominal* model, evaluated online
  from the plant's measured state, with PD on s errors and PI on measured λ errors.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from hybridtask.commands.compile import (
    desired_values,
    frames_of,
    open_log,
    plan_log,
    solve_torques,
)
from hybridtask.control.torque_qp import TorqueQP
from hybridtask.errors import TaskFileError, UnknownNameError
from hybridtask.log import McapLogWriter, read_log
from hybridtask.log.start import start_time_ns
from hybridtask.model.coupled_kernels import CoupledKernels, ForwardDynamics
from hybridtask.model.system import ContactSystem, build_system
from hybridtask.outputs import Output, raise_if_interrupted
from hybridtask.run.blocks import BLOCK, compile_blocks
from hybridtask.run.checks import CheckResult, CheckTracker, task_tolerances
from hybridtask.run.reference import (
    MAX_STEPS,
    ReferenceSample,
    TaskProfiles,
    reference_trajectory,
    require_work,
    retimed,
    task_profiles,
)
from hybridtask.run.sample_checks import tracking
from hybridtask.run.state import State
from hybridtask.run.step_kernels import SampleKernels
from hybridtask.taskfile import load_task
from hybridtask.taskfile.spec import Task

__all__ = [
    "CONTROLLERS",
    "SimulationOptions",
    "SimulationResult",
    "perturbed_task",
    "resolved_options",
    "simulate_task",
]

Array = NDArray[np.float64]
CONTROLLERS = ("feedforward", "hybrid")
Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class SimulationOptions:
    """How to simulate: controller, plant perturbation, integration.

    None (and names absent from ``set``/``scale``) take the task file's ``simulate:``
    defaults, else the defaults in the comments (:func:`resolved_options`).
    """

    controller: str | None = None  # "feedforward" (default) | "hybrid"
    torques: Path | None = None  # compiled MCAP for feedforward (None: compile on the fly)
    set: Mapping[str, float] = field(default_factory=dict)  # parameter = value
    scale: Mapping[str, float] = field(default_factory=dict)  # parameter *= factor
    robot_damping_scale: float | None = None  # plant joint damping = nominal × this (1)
    substeps: int | None = None  # RK4 steps per control period (5)
    drift_control: bool = True
    duration: float | None = None  # [s], default the task's
    max_steps: int = MAX_STEPS  # samples × substeps a run may take
    start_time: str | int | None = None  # log time of t = 0 (hybridtask.log.start), default 0


@dataclass
class SimulationResult:
    """Time series at the control rate, the checks and the summary of a simulation."""

    task: str
    controller: str
    t: Array
    s: Array  # (N, e)
    s_des: Array
    sdot: Array
    lam: Array  # (N, d + 6 − e): λ_A then λ_R of the plant's actual wrench
    lam_des: Array  # desired (profiles; λ_A of motion-driven coordinates: NaN)
    u: Array  # (N, n)
    q: Array
    qdot: Array
    F: Array  # (N, 6)
    coupling: Array  # (N,) coupling residual before drift control
    energy: Array  # (N, 4): cumulative input, robot damping, contact, environment dissipation
    energy_residual: Array  # (N, 2): robot, environment balance residuals [J]
    checks: list[CheckResult]
    coordinate_names: tuple[str, ...]
    force_names: tuple[str, ...]
    motion_driven: NDArray[np.bool_]  # per coordinate in s
    force_driven: NDArray[np.bool_]  # per λ component
    joint_names: tuple[str, ...]
    effort_limit: Array
    parameters: dict[str, float]
    nominal_parameters: dict[str, float]
    elapsed: float
    substeps: int
    rate: float
    extra: dict[str, object] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        """True iff every check passed."""
        return all(c.passed for c in self.checks)

    def tracking(self) -> dict[str, dict[str, float]]:
        """Max and RMS tracking error per driven coordinate and force component."""
        out: dict[str, dict[str, float]] = {}
        for j, name in enumerate(self.coordinate_names):
            if self.motion_driven[j]:
                err = self.s[:, j] - self.s_des[:, j]
                out[name] = {"max": float(np.max(np.abs(err))),
                             "rms": float(np.sqrt(np.mean(err**2)))}
        for j, name in enumerate(self.force_names):
            if self.force_driven[j]:
                err = self.lam[:, j] - self.lam_des[:, j]
                out[name] = {"max": float(np.max(np.abs(err))),
                             "rms": float(np.sqrt(np.mean(err**2)))}
        return out


def resolved_options(options: SimulationOptions, task: Task) -> SimulationOptions:
    """``options`` with the task's ``simulate:`` defaults where they leave a choice open; a
    parameter in both the task's and the options' ``set``/``scale`` takes the options'."""
    defaults = task.simulate
    return dataclasses.replace(
        options,
        controller=options.controller or defaults.controller or "feedforward",
        set={**defaults.set, **options.set}, scale={**defaults.scale, **options.scale},
        robot_damping_scale=next(x for x in (options.robot_damping_scale,
                                             defaults.damping_scale, 1.0) if x is not None),
        substeps=next(x for x in (options.substeps, defaults.substeps, 5) if x is not None))


def perturbed_task(task: Task, values: Mapping[str, float], scales: Mapping[str, float]) -> Task:
    """The task with parameters set or scaled; an unknown name lists the valid ones."""
    params = dict(task.parameters)
    for group, items in (("--set", values), ("--scale", scales)):
        for name, value in items.items():
            if name not in params:
                raise UnknownNameError(None, "parameter", name, params)
            if not math.isfinite(value):
                raise TaskFileError(None, f"{group} {name}: expected a finite number, got {value}")
            params[name] = float(value) if group == "--set" else params[name] * float(value)
    return dataclasses.replace(task, parameters=params)


def _torque_source(task: Task, options: SimulationOptions, profiles: TaskProfiles
                   ) -> Iterator[Array]:
    """The feedforward torques, one per control sample."""
    if options.torques is not None:
        u = _compiled_torques(options.torques, build_system(task), profiles)
        yield from u
        while True:  # past the compiled duration: hold the last torque
            yield np.asarray(u[-1], dtype=float)
    nominal = build_system(task)
    last = None
    for block in compile_blocks(nominal, profiles):
        yield from block.u
        last = block.u[-1]
    while last is not None:
        yield last


def _compiled_torques(path: Path, system: ContactSystem, profiles: TaskProfiles) -> Array:
    """The efforts of a compiled MCAP, checked against the task's joints and rate.

    Every ``/joint_states`` message must list the robot's joints in order, each with a finite
    number as effort [N·m, N], at log times strictly increasing and spaced at the task's rate.
    """
    names = list(system.robot.joint_names)
    log = read_log(path)
    if not log.topics.get("/joint_states"):
        raise TaskFileError(None, f"{path}: no /joint_states messages; expected the torques "
                            "`hybridtask compile` writes")
    rows: list[list[float]] = []
    times: list[int] = []
    for index, (log_time, msg) in enumerate(log.messages("/joint_states")):
        where = f"{path}: /joint_states message {index} (log time {log_time} ns)"
        if times and log_time <= times[-1]:
            raise TaskFileError(None, f"{where}: its log time is not after the previous "
                                f"message's ({times[-1]} ns); expected strictly increasing times")
        rows.append(_efforts(msg, names, where))
        times.append(log_time)
    if len(times) > 1:
        rate = 1e9 / float(np.median(np.diff(times)))
        if abs(rate - profiles.rate) > 1e-6 * profiles.rate:
            raise TaskFileError(None, f"{path}: its torques were compiled at {rate:.6g} Hz, the "
                                f"task runs at {profiles.rate:g} Hz: compile at the task's rate "
                                "(hybridtask compile without --rate)")
    return np.asarray(rows, dtype=float)


def _efforts(msg: object, names: list[str], where: str) -> list[float]:
    """The joint efforts of one ``/joint_states`` message [N·m, N], in the order of ``names``."""
    joints = msg.get("joints") if isinstance(msg, dict) else None
    if not isinstance(joints, list):
        raise TaskFileError(None, f"{where}: joints is {type(joints).__name__}; expected a list "
                            f"of the joints {names}")
    got = [j.get("name") if isinstance(j, dict) else None for j in joints]
    if got != names:
        raise TaskFileError(None, f"{where}: its torques are for the joints {got}, the task's "
                            f"robot has {names}")
    efforts = []
    for joint in joints:
        value = joint.get("effort")
        try:
            effort = float(value) if not isinstance(value, bool | str) else math.nan
        except (TypeError, OverflowError):
            effort = math.nan
        if not math.isfinite(effort):
            raise TaskFileError(None, f"{where}: joints[{joint['name']}].effort is {value!r}; "
                                "expected a finite number [N·m, N]")
        efforts.append(effort)
    return efforts


class _HybridController:
    """(33)/(39) on the nominal model, PD on s, PI on measured λ
    (docs/model.md#the-two-loops-compile-and-simulate)."""

    def __init__(self, nominal: ContactSystem, profiles: TaskProfiles) -> None:
        task = nominal.task
        fb = task.task.feedback
        robot = nominal.robot
        self.nominal, self.fb = nominal, fb
        self.kernels = CoupledKernels(nominal.environment, robot.n, profiles.motion_mask,
                                      task.task.redundancy.objective)
        self.qp = TorqueQP(robot.n, -robot.effort_limit, robot.effort_limit)
        self.driven = np.concatenate((~profiles.motion_mask,
                                      np.ones(6 - nominal.environment.e, dtype=bool)))
        self.integral = np.zeros(len(self.driven))
        self.objective_inputs = self.kernels.objective.inputs(
            task.task.redundancy, nominal.require_initial_state().q)

    def __call__(self, x: State, ref: ReferenceSample, lam_meas: Array, h: float) -> Array:
        robot, fb = self.nominal.robot, self.fb
        d = self.nominal.environment.d
        lam_des = np.concatenate((np.nan_to_num(ref.lambda_A_profile), ref.lambda_R))
        error = np.where(self.driven, lam_des - lam_meas, 0.0)
        self.integral += error * h
        lam_cmd = lam_des + fb.kp_force * error + fb.ki_force * self.integral
        rt = robot.terms(x.q, x.qdot)
        ctl = self.kernels.control(rt, x.s, x.sdot, ref.s, ref.sdot, ref.sddot_hold, fb.kp,
                                   fb.kd, lam_cmd[:d], lam_cmd[d:], x.q, x.qdot,
                                   self.objective_inputs)
        return solve_torques(self.qp, ctl).u


def _plant_task(nominal: Task, options: SimulationOptions) -> Task:
    """The plant: the nominal task with --set/--scale and the damping scale applied."""
    plant = perturbed_task(nominal, options.set, options.scale)
    if options.robot_damping_scale is not None and options.robot_damping_scale != 1.0:
        damping = build_system(nominal).robot.damping * options.robot_damping_scale
        plant = dataclasses.replace(plant, robot=dataclasses.replace(
            plant.robot, damping=tuple(float(x) for x in damping)))
    return plant


class _Plant:
    """The simulated system: its initial state, and RK4 steps with the torques held."""

    def __init__(self, system: ContactSystem, profiles: TaskProfiles,
                 options: SimulationOptions) -> None:
        self.system, self.options = system, options
        env = system.environment
        # The plant starts where the task starts: IK to Γ(s₀) (the same q₀ unless Γ's own
        # parameters were perturbed).
        init = system.require_initial_state()
        if env.d:
            eig = float(np.linalg.eigvalsh(env.terms(init.s, init.sdot).B_E).min())
            if not eig > 0:
                changed = sorted({*options.set, *options.scale})
                raise TaskFileError(None, f"the plant's environment inertia B_E is not "
                                    f"positive definite at s₀ (smallest eigenvalue {eig:.3g}) "
                                    f"after --set/--scale of {', '.join(changed) or 'nothing'}")
        self.x0 = State(init.q, init.qdot, init.s, init.sdot)
        self.kernels = CoupledKernels(env, system.robot.n, profiles.motion_mask, "min_torque")
        self.fused = SampleKernels(system, profiles.motion_mask, "min_torque",
                                   with_control=False, drift_control=options.drift_control)

    def evaluate(self, x: State, u: Array) -> tuple[ForwardDynamics, Array]:
        """The plant's forward dynamics (26)–(29) at x under u, and its powers [W]."""
        return self.kernels.forward(self.system.robot.terms(x.q, x.qdot), x.s, x.sdot, u)

    def advance(self, x: State, u: Array, h: float
                ) -> tuple[State, ForwardDynamics, Array, float, float]:
        """``substeps`` RK4 steps over h [s]: the new state, the dynamics at x under u, their
        work, the last drift and the velocity residual (15) at the new state."""
        substeps = self.options.substeps
        assert substeps is not None  # resolved_options
        return self.fused.steps(x, u, h / substeps, substeps)


class _Record:
    """The time series and checks of a simulation, and its MCAP log."""

    KEYS = ("t", "s", "s_des", "sdot", "lam", "lam_des", "u", "q", "qdot", "F", "coupling",
            "energy", "energy_residual")

    def __init__(self, plant: _Plant, nominal: ContactSystem, profiles: TaskProfiles,
                 tracker: CheckTracker, log: Output | None, start_ns: int = 0) -> None:
        self.plant, self.nominal, self.tracker, self.log = plant, nominal, tracker, log
        self.start_ns = start_ns
        env = plant.system.environment
        self.rows: dict[str, list[Array]] = {key: [] for key in self.KEYS}
        self.motion_driven = np.concatenate((np.ones(env.k, dtype=bool), profiles.motion_mask))
        self.force_driven = np.concatenate((~profiles.motion_mask,
                                            np.ones(6 - env.e, dtype=bool)))
        self.tracking = tracking(nominal, profiles.motion_mask)
        self.work = np.zeros(4)
        self.abs_contact = self.abs_input = 0.0
        self.E0 = plant.system.energies(*plant.x0)
        self.writer: McapLogWriter | None = None
        self.pending: list[tuple[float, dict[str, float]]] = []  # samples not yet tracked

    def add_work(self, work: Array) -> None:
        self.work += work
        self.abs_contact += abs(work[2])
        self.abs_input += abs(work[0])

    def sample(self, ref: ReferenceSample, x: State, u: Array, coupling: float,
               fd: ForwardDynamics, velocity: float | None) -> None:
        """Record the plant at a control sample, with its dynamics fd under the torque u and
        its velocity residual (15) (None: computed here)."""
        system = self.plant.system
        robot, env = system.robot, system.environment
        if velocity is None:
            velocity = system.velocity_residual(robot.terms(x.q, x.qdot), env.terms(x.s, x.sdot),
                                                x.qdot, x.sdot)
        lam = np.concatenate((fd.lambda_A, fd.lambda_R))
        lam_des = np.concatenate((ref.lambda_A_profile, ref.lambda_R))
        E = system.energies(*x)
        w = self.work
        residual = (w[0] - (E[0] - self.E0[0]) - w[1] - w[2], w[2] - (E[1] - self.E0[1]) - w[3])
        for key, value in (("t", ref.t), ("s", x.s), ("s_des", ref.s), ("sdot", x.sdot),
                           ("lam", lam), ("lam_des", lam_des), ("u", u), ("q", x.q),
                           ("qdot", x.qdot), ("F", fd.F), ("coupling", coupling),
                           ("energy", w.copy()), ("energy_residual", np.array(residual))):
            self.rows[key].append(np.asarray(value, dtype=float))
        checks = {
            "coupling_residual": coupling,
            "velocity_residual": velocity,
            "torque_limit_ratio": float(np.max(np.abs(u) / robot.effort_limit)),
            **{name: float(v[0]) for name, v in self.tracking.errors(
                (x.s - ref.s)[None], (lam - np.nan_to_num(lam_des))[None], "sim_").items()},
        }
        self.pending.append((ref.t, checks))
        if len(self.pending) >= BLOCK:
            self.track()
        if self.log is not None:
            checks = {k: v for k, v in checks.items() if k != "velocity_residual"}
            desired = desired_values(self.nominal, ref, ref.lambda_A)
            if self.writer is None:
                self.writer = open_log(self.log, system, tuple(checks), tuple(desired),
                                       start_ns=self.start_ns)
            self.writer.write_sample(
                ref.t, q=x.q, qdot=x.qdot, qddot=fd.qddot, u=u, frames=frames_of(system, x),
                s=x.s, sdot=x.sdot, sddot=fd.sddot, wrench6=fd.F, lambda_A=fd.lambda_A,
                lambda_R=fd.lambda_R, desired=desired, checks=checks)

    def track(self) -> None:
        """The checks of the samples recorded since the last call, one pass per check."""
        pending, self.pending = self.pending, []
        if not pending:
            return
        times = [t for t, _ in pending]
        for name in pending[0][1]:
            self.tracker.update_many(name, [c[name] for _, c in pending], times)

    def energy_checks(self) -> None:
        """The energy balance over the whole simulation (docs/model.md#energy-balance)."""
        res = self.rows["energy_residual"][-1]
        self.tracker.update("energy_balance_robot", abs(res[0]) / max(
            self.abs_contact + self.abs_input, 1e-12), None)
        if self.plant.system.environment.d:
            self.tracker.update("energy_balance_environment",
                                abs(res[1]) / max(self.abs_contact, 1e-12), None)


def simulate_task(source: str | Path | Task, options: SimulationOptions = SimulationOptions(),
                  *, progress: Progress | None = None, log: str | Path | None = None,
                  force: bool = False) -> SimulationResult:
    """Simulate a task; stream the simulation's MCAP to ``log`` if given.

    ``log`` is checked as compile's output is (:func:`hybridtask.commands.compile.compile_task`):
    never an input (the task's files, the torques log), never a file hybridtask did not
    write unless ``force``; ``/dev/null`` writes nothing.
    """
    start = time.perf_counter()
    start_ns = start_time_ns(options.start_time)
    nominal_task = source if isinstance(source, Task) else load_task(Path(source))
    options = resolved_options(options, nominal_task)
    assert options.substeps is not None and options.robot_damping_scale is not None
    if options.controller not in CONTROLLERS:
        raise TaskFileError(None, f"unknown controller '{options.controller}'. Available "
                            f"controllers: {', '.join(CONTROLLERS)}")
    if options.substeps < 1:  # too many are refused by the work limit, with the others
        raise TaskFileError(None, f"--substeps must be at least 1, got {options.substeps}")
    plant_task = _plant_task(nominal_task, options)
    nominal = build_system(nominal_task)
    profiles = retimed(task_profiles(nominal_task, nominal.environment),
                       duration=options.duration)
    require_work(profiles, options.substeps, options.max_steps,
                 nominal_task.task.timing_location if options.duration is None else None)
    plant = _Plant(build_system(plant_task), profiles, options)
    torques = (_torque_source(nominal_task, options, profiles)
               if options.controller == "feedforward" else None)
    hybrid = _HybridController(nominal, profiles) if options.controller == "hybrid" else None
    tracker = CheckTracker(task_tolerances(nominal_task.checks))
    inputs = (*nominal_task.input_files, *(() if options.torques is None else (options.torques,)))
    target = None if log is None else plan_log(log, inputs, force)
    record = _Record(plant, nominal, profiles, tracker, target, start_ns)
    h = 1.0 / profiles.rate
    x, coupling, velocity = plant.x0, 0.0, None
    lam_meas = np.zeros(6 - plant.system.environment.k)
    try:
        for i, ref in enumerate(reference_trajectory(profiles, nominal.environment,
                                                     forces=target is not None)):
            if i % BLOCK == 0:
                raise_if_interrupted()
            if hybrid is not None:
                u = hybrid(x, ref, lam_meas, h)
            else:
                assert torques is not None
                u = next(torques)
            if i == profiles.samples - 1:
                record.sample(ref, x, u, coupling, plant.evaluate(x, u)[0], velocity)
                break
            x_next, fd, work, coupling_next, velocity_next = plant.advance(x, u, h)
            record.sample(ref, x, u, coupling, fd, velocity)
            x, coupling, velocity = x_next, coupling_next, velocity_next
            record.add_work(work)
            if hybrid is not None:
                lam_meas = _measured_lambda(plant, nominal, x, u)
            if progress is not None:
                progress(i + 1, profiles.samples)
        record.track()
        if record.writer is not None:
            record.writer.close({"task": nominal_task.name, "controller": options.controller,
                                 "checks": [c.to_dict() for c in tracker.results()]})
    except BaseException:
        if record.writer is not None:
            record.writer.abort()
        raise
    record.energy_checks()
    arrays = {key: np.array(v) for key, v in record.rows.items()}
    env_p, robot_p = plant.system.environment, plant.system.robot
    return SimulationResult(
        task=nominal_task.name, controller=options.controller, **arrays,
        checks=tracker.results(), coordinate_names=env_p.names,
        force_names=env_p.force_names, motion_driven=record.motion_driven,
        force_driven=record.force_driven, joint_names=robot_p.joint_names,
        effort_limit=robot_p.effort_limit.copy(), parameters=dict(plant_task.parameters),
        nominal_parameters=dict(nominal_task.parameters),
        elapsed=time.perf_counter() - start, substeps=options.substeps, rate=profiles.rate,
        extra={"work": record.work.tolist(), "energy_scale": max(record.abs_contact, 1e-12),
               "robot_damping_scale": options.robot_damping_scale},
    )


def _measured_lambda(plant: _Plant, nominal: ContactSystem, x: State, u: Array) -> Array:
    """The controller's force measurement: λ of the plant's wrench (under the torque held)
    seen through the nominal model's Y = [Y_A Y_R] at the measured s."""
    fd, _ = plant.evaluate(x, u)
    env = nominal.environment.terms(x.s, x.sdot)
    Y = np.column_stack((env.Y_A, env.Y_R))
    return np.asarray(np.linalg.lstsq(Y, fd.F, rcond=None)[0], dtype=float)
