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
from typing import Any

import numpy as np
from google.protobuf import message_factory
from mcap.records import Channel, Schema
from numpy.typing import NDArray

from hybridtask.commands.compile import (
    desired_names,
    desired_rows,
    frame_poses,
    open_log,
    plan_log,
    source_sha256,
)
from hybridtask.errors import TaskFileError, UnknownNameError
from hybridtask.log import read_topic
from hybridtask.log.decode import decoder, message_type
from hybridtask.log.ros2 import log_writer_class
from hybridtask.log.scene import desired_wrench, scene_doubles, scene_geometry
from hybridtask.log.start import start_time_ns
from hybridtask.model.system import ContactSystem, build_system
from hybridtask.outputs import Output
from hybridtask.run.blocks import BLOCK, compile_blocks
from hybridtask.run.checks import CheckResult, CheckTracker, task_tolerances
from hybridtask.run.energy import EnergyAccount
from hybridtask.run.kernel_cache import sample_kernels
from hybridtask.run.loop import Observer, PlantBlock, Progress, run_blocks
from hybridtask.run.reference import (
    MAX_STEPS,
    TaskProfiles,
    reference_blocks,
    require_work,
    retimed,
    task_profiles,
)
from hybridtask.run.sample_checks import (
    SIMULATION_CHECKS,
    CheckContext,
    check_context,
    track_block,
)
from hybridtask.run.simulation import (
    HybridController,
    Plant,
    TorqueRows,
    feedforward_blocks,
    hybrid_blocks,
)
from hybridtask.run.state import State
from hybridtask.run.step_kernels import SampleKernels
from hybridtask.taskfile import load_task
from hybridtask.taskfile.spec import Task
from hybridtask.trajectory import Trajectory, TrajectoryRows, json_ready, units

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


@dataclass(frozen=True)
class SimulationOptions:
    """How to simulate: controller, plant perturbation, integration.

    None (and names absent from ``set``/``scale``) take the task file's ``simulate:``
    defaults, else the defaults in the comments (:func:`resolved_options`).
    """

    controller: str | None = None  # "feedforward" (default) | "hybrid"
    torques: Path | None = None  # compiled MCAP for feedforward (None: compile on the fly)
    allow_other_task: bool = False  # apply torques compiled from another task file
    set: Mapping[str, float] = field(default_factory=dict)  # parameter = value
    scale: Mapping[str, float] = field(default_factory=dict)  # parameter *= factor
    robot_damping_scale: float | None = None  # plant joint damping = nominal × this (1)
    substeps: int | None = None  # RK4 steps per control period (5)
    log_profile: str = "foxglove"  # the MCAP log's: "foxglove" | "ros2" (hybridtask.log.ros2)
    start_time: str | int | None = None  # the log time of t = 0 (hybridtask.log.start)
    drift_control: bool = True
    duration: float | None = None  # [s], default the task's
    max_steps: int = MAX_STEPS  # samples × substeps a run may take


@dataclass(frozen=True)
class SimulationResult:
    """The plant's samples at the control rate, the checks and the summary of a simulation.

    :attr:`trajectory` holds the named arrays (the same class as compile's and
    :func:`hybridtask.read_log`'s): t, q, qdot, qddot, u, s, sdot, sddot, lambda_A,
    lambda_R, F and every per-sample check (``trajectory.checks[name]``, (N,)), whose worst
    values are :attr:`checks`. The arrays are also attributes here (``result.u``);
    ``result.lam`` is λ_A then λ_R.
    """

    task: str
    controller: str
    trajectory: Trajectory
    s_des: Array  # (N, e) desired s [rad or m]
    lam_des: Array  # (N, d + 6 − e) desired λ_A, λ_R (λ_A of motion-driven coordinates: NaN)
    energy: Array  # (N, 4) cumulative input, robot damping, contact, environment dissipation [J]
    energy_residual: Array  # (N, 2) robot, environment balance residuals [J]
    energy_scale: float  # ∫|vᵀF| [J] (at least 1e-12): the environment balance's scale
    checks: tuple[CheckResult, ...]
    motion_driven: NDArray[np.bool_]  # per coordinate of s
    force_driven: NDArray[np.bool_]  # per λ component
    effort_limit: Array  # per joint [N·m or N]
    parameters: dict[str, float]  # the plant's
    nominal_parameters: dict[str, float]  # the task's (the controller's model)
    robot_damping_scale: float  # plant joint damping = nominal × this
    elapsed: float  # wall time [s]
    substeps: int
    rate: float  # [Hz]

    @property
    def t(self) -> Array:
        """(N,) [s]"""
        return self.trajectory.t

    @property
    def q(self) -> Array:
        """(N, n) joint positions [rad or m]"""
        return self.trajectory.q

    @property
    def qdot(self) -> Array:
        """(N, n) [rad/s or m/s]"""
        return self.trajectory.qdot

    @property
    def qddot(self) -> Array:
        """(N, n) [rad/s² or m/s²]"""
        return self.trajectory.qddot

    @property
    def u(self) -> Array:
        """(N, n) joint torques held over the period after each sample [N·m or N]"""
        return self.trajectory.u

    @property
    def s(self) -> Array:
        """(N, e) environment coordinates (s_K, s_D) [rad or m]"""
        return self.trajectory.s

    @property
    def sdot(self) -> Array:
        """(N, e) [rad/s or m/s]"""
        return self.trajectory.sdot

    @property
    def sddot(self) -> Array:
        """(N, e) [rad/s² or m/s²]"""
        return self.trajectory.sddot

    @property
    def lam(self) -> Array:
        """(N, d + 6 − e) λ_A then λ_R of the plant's actual wrench [N or N·m]"""
        return self.trajectory.lam

    @property
    def F(self) -> Array:
        """(N, 6) wrench on the environment: force [N], torque [N·m]"""
        return self.trajectory.F

    @property
    def coupling(self) -> Array:
        """(N,) coupling residual each step left, before drift control [m, rad]"""
        return self.trajectory.checks["coupling_residual"]

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.trajectory.joint_names

    @property
    def coordinate_names(self) -> tuple[str, ...]:
        return self.trajectory.coordinate_names

    @property
    def force_names(self) -> tuple[str, ...]:
        """λ_A then λ_R"""
        return self.trajectory.force_names

    @property
    def passed(self) -> bool:
        """True iff every check passed."""
        return all(c.passed for c in self.checks)

    def tracking(self) -> dict[str, dict[str, float]]:
        """Max and RMS tracking error per driven coordinate and force component, in its unit
        (:meth:`tracking_units`)."""
        out: dict[str, dict[str, float]] = {}
        for name, err in self.tracking_errors().items():
            out[name] = {"max": float(np.max(np.abs(err))) if len(err) else 0.0,
                         "rms": float(np.sqrt(np.mean(err**2))) if len(err) else 0.0}
        return out

    def tracking_errors(self) -> dict[str, Array]:
        """s − s_des of every motion-driven coordinate and λ − λ_des of every force-driven
        component, (N,) each, by name."""
        out: dict[str, Array] = {}
        for j, name in enumerate(self.coordinate_names):
            if self.motion_driven[j]:
                out[name] = self.s[:, j] - self.s_des[:, j]
        lam = self.lam
        for j, name in enumerate(self.force_names):
            if self.force_driven[j]:
                out[name] = lam[:, j] - self.lam_des[:, j]
        return out

    def tracking_units(self) -> dict[str, str]:
        """The unit of each tracking error ("rad", "m", "N", "N·m"), by name."""
        traj = self.trajectory
        units = dict(zip(traj.coordinate_names, traj.coordinate_units, strict=True))
        units.update(zip(traj.force_names, traj.force_units, strict=True))
        return {name: units[name] for name in self.tracking_errors()}

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (also with ``allow_nan=False``: a non-finite number as its string):
        the figures, the checks, the tracking errors and every array."""
        return json_ready({
            "task": self.task, "controller": self.controller, "passed": self.passed,
            "rate": self.rate, "substeps": self.substeps, "elapsed": self.elapsed,
            "parameters": self.parameters, "nominal_parameters": self.nominal_parameters,
            "robot_damping_scale": self.robot_damping_scale, "energy_scale": self.energy_scale,
            "effort_limit": self.effort_limit, "motion_driven": self.motion_driven,
            "force_driven": self.force_driven, "checks": [c.to_dict() for c in self.checks],
            "tracking": self.tracking(), "tracking_units": self.tracking_units(),
            "trajectory": self.trajectory.to_dict(), "s_des": self.s_des,
            "lambda_des": self.lam_des, "energy": self.energy,
            "energy_residual": self.energy_residual})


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


class _TorqueFeed:
    """The feedforward torques, N control samples at a time (:data:`TorqueRows`); past the
    compiled duration the last torque is held."""

    def __init__(self, blocks: Iterator[Array]) -> None:
        self.blocks = blocks
        self.pending: list[Array] = []  # rows handed out by no call yet
        self.last: Array | None = None  # the last row (1, n)

    def __call__(self, N: int) -> Array:
        parts, have = self.pending, sum(len(p) for p in self.pending)
        while have < N:
            block = next(self.blocks, None)
            if block is None:
                assert self.last is not None
                parts.append(np.repeat(self.last, N - have, axis=0))
                break
            parts.append(block)
            self.last, have = block[-1:], have + len(block)
        rows = parts[0] if len(parts) == 1 else np.concatenate(parts)
        self.pending = [rows[N:]] if len(rows) > N else []
        return rows[:N]


def _torque_source(nominal: ContactSystem, options: SimulationOptions, profiles: TaskProfiles,
                   kernels: SampleKernels | None) -> TorqueRows:
    """The feedforward torques: from the compiled MCAP, else compiled on the fly (by the
    nominal system's ``kernels``, without compile's checks)."""
    if options.torques is not None:
        u, summary = _compiled_log(options.torques, nominal, profiles)
        if not options.allow_other_task:
            _require_same_task(options.torques, summary, nominal.task)
        return _TorqueFeed(iter([u]))
    return _TorqueFeed(block.u for block in compile_blocks(nominal, profiles, kernels=kernels,
                                                           checks=False))


def _kernels(nominal: ContactSystem, plant: ContactSystem, profiles: TaskProfiles,
             options: SimulationOptions) -> tuple[SampleKernels, SampleKernels | None]:
    """The plant's compiled functions, and the nominal system's for compiling its torques
    on the fly (None: not needed). One build serves both where it can: the numbers of a task
    are the functions' inputs."""
    mask, objective = profiles.motion_mask, nominal.task.task.redundancy.objective
    if options.controller == "hybrid":
        return sample_kernels(plant, mask, objective, drift_control=options.drift_control,
                              with_measurement=True), None
    if options.torques is not None:
        return sample_kernels(plant, mask, "min_torque", with_control=False,
                              drift_control=options.drift_control), None
    law = sample_kernels(nominal, mask, objective)
    if options.drift_control:
        return law.rebound(plant), law
    return sample_kernels(plant, mask, "min_torque", with_control=False,
                          drift_control=False), law


def _require_same_task(path: Path, summary: Mapping[str, object], task: Task) -> None:
    """Refuse torques compiled from another task file (its text's SHA-256, which the
    compiled log records as ``input_sha256``)."""
    logged, ours = summary.get("input_sha256"), source_sha256(task.source)
    if logged == ours:
        return
    what = (f"were compiled from another task (the log's input_sha256 {logged}, the task's "
            f"{ours})" if isinstance(logged, str) else
            f"record no input_sha256 (the task's is {ours}): not written by hybridtask compile")
    raise TaskFileError(None, f"{path}: its torques {what}; compile this task, or pass "
                        "--allow-other-task to apply them anyway")


def _compiled_torques(path: Path, system: ContactSystem, profiles: TaskProfiles) -> Array:
    """The efforts of a compiled MCAP (:func:`_compiled_log`)."""
    return _compiled_log(path, system, profiles)[0]


def _compiled_log(path: Path, system: ContactSystem, profiles: TaskProfiles
                  ) -> tuple[Array, dict[str, Any]]:
    """The efforts of a compiled MCAP, checked against the task's joints and rate, and the
    log's summary.

    Every ``/joint_states`` message must list the robot's joints in order, each with a finite
    number as effort [N·m, N], at log times strictly increasing and spaced at the task's rate.
    """
    names = list(system.robot.joint_names)
    log, messages = read_topic(path, "/joint_states", _joint_efforts)
    if not messages:
        raise TaskFileError(None, f"{path}: no /joint_states messages; expected the torques "
                            "`hybridtask compile` writes")
    rows: list[list[float]] = []
    times: list[int] = []
    for index, (log_time, msg) in enumerate(messages):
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
    return np.asarray(rows, dtype=float), log.summary


def _joint_efforts(channel: Channel, schema: Schema | None) -> Callable[[bytes], Any]:
    """The decoder of ``/joint_states`` messages for :func:`_efforts`: of a protobuf
    ``JointStates`` (joints with a name and an effort), the joints' names and efforts only
    (~4 µs a message, not ~30 µs for every field); of any other, every field."""
    if (channel.message_encoding == "protobuf" and schema is not None
            and schema.encoding == "protobuf"):
        descriptor = message_type(schema)
        joints = descriptor.fields_by_name.get("joints")
        fields = {} if joints is None or joints.message_type is None else (
            joints.message_type.fields_by_name)
        if (joints is not None and joints.is_repeated and "name" in fields
                and "effort" in fields):
            parse = message_factory.GetMessageClass(descriptor).FromString

            def decode(data: bytes) -> dict[str, list[dict[str, Any]]]:
                return {"joints": [{"name": j.name, "effort": j.effort}
                                   for j in parse(data).joints]}

            return decode
    return decoder(channel, schema)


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


def _plant_task(nominal: Task, options: SimulationOptions) -> Task:
    """The plant: the nominal task with --set/--scale and the damping scale applied."""
    plant = perturbed_task(nominal, options.set, options.scale)
    if options.robot_damping_scale is not None and options.robot_damping_scale != 1.0:
        damping = build_system(nominal).robot.damping * options.robot_damping_scale
        plant = dataclasses.replace(plant, robot=dataclasses.replace(
            plant.robot, damping=tuple(float(x) for x in damping)))
    return plant


class _Series:
    """The time series of a simulation (:class:`SimulationResult`'s arrays), its checks and
    its energy account: an observer of the run's blocks."""

    KEYS = ("s_des", "lam_des", "energy", "energy_residual")

    def __init__(self, plant: Plant, tracker: CheckTracker, context: CheckContext) -> None:
        self.plant, self.tracker, self.context = plant, tracker, context
        self.energy = EnergyAccount(plant.system, plant.x0)
        self.trajectory = TrajectoryRows()
        self.rows: dict[str, list[Array]] = {key: [] for key in self.KEYS}
        self.last = plant.x0

    def add(self, block: PlantBlock) -> None:
        ref, x = block.reference, block.start
        self.trajectory.add(block)
        work, residual = self.energy.add_rows(x, block.works)
        lam_des = np.hstack((ref.lambda_A_profile, ref.lambda_R))
        for key, value in (("s_des", ref.s), ("lam_des", lam_des), ("energy", work),
                           ("energy_residual", residual)):
            self.rows[key].append(value)
        track_block(self.tracker, SIMULATION_CHECKS, block, self.context)
        i = len(block) - 1
        self.last = State(x["q"][i], x["qdot"][i], x["s"][i], x["sdot"][i])

    def arrays(self) -> dict[str, Array]:
        return {key: np.concatenate(v) for key, v in self.rows.items()}


class _Log:
    """The simulation's MCAP log, a block at a time: an observer of the run's blocks."""

    def __init__(self, output: Output, plant: ContactSystem, nominal: ContactSystem,
                 context: CheckContext, profile: str, start_ns: int) -> None:
        self.system = plant
        self.names = tuple(name for c in SIMULATION_CHECKS if c.logged
                           for name in c.names(context))
        self.writer = open_log(output, plant, self.names, desired_names(nominal), profile,
                               start_ns=start_ns)

    def add(self, block: PlantBlock) -> None:
        x, st, ref = block.start, block.step, block.reference
        env = self.system.environment.terms_batch(x["s"], np.zeros_like(x["s"]))
        positions, quaternions = frame_poses(self.system, x["q"], env.position, env.rotation)
        d = self.system.environment.d
        self.writer.write_block(
            block.t, q=x["q"], qdot=x["qdot"], qddot=st["qddot"], u=block.u,
            frame_positions=positions, frame_quaternions=quaternions,
            s=x["s"], sdot=x["sdot"], sddot=st["sddot"], wrench6=st["F"],
            lambda_A=st["lambda"][:, :d], lambda_R=st["lambda"][:, d:],
            desired=desired_rows(ref.s, ref.sdot, ref.lambda_A, ref.lambda_R),
            checks=np.column_stack([block.checks[name] for name in self.names]),
            scene=scene_doubles(scene_geometry(self.system.environment),
                                self.system.task.environment.scene_scale, x["s"], env.position,
                                st["F"], desired_wrench(env.Y_A, env.Y_R, ref.lambda_A,
                                                        ref.lambda_R)))


def simulate_task(source: str | Path | Task, options: SimulationOptions = SimulationOptions(),
                  *, progress: Progress | None = None, log: str | Path | None = None,
                  force: bool = False) -> SimulationResult:
    """Simulate a task; stream the simulation's MCAP to ``log`` if given.

    ``log`` is checked as compile's output is (:func:`hybridtask.commands.compile.compile_task`):
    never an input (the task's files, the torques log), never a file hybridtask did not
    write unless ``force``; ``/dev/null`` writes nothing.
    """
    start = time.perf_counter()
    nominal_task = source if isinstance(source, Task) else load_task(source)
    options = resolved_options(options, nominal_task)
    assert options.substeps is not None and options.robot_damping_scale is not None
    log_writer_class(options.log_profile)  # an unknown profile is refused before the run
    start_ns = start_time_ns(options.start_time)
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
    hybrid = options.controller == "hybrid"
    plant_system = build_system(plant_task)
    kernels, law = _kernels(nominal, plant_system, profiles, options)
    plant = Plant(plant_system, kernels, profiles, substeps=options.substeps,
                  changed=sorted({*options.set, *options.scale}))
    torques = None if hybrid else _torque_source(nominal, options, profiles, law)
    tracker = CheckTracker(task_tolerances(nominal_task.checks))
    inputs = (*nominal_task.input_files, *(() if options.torques is None else (options.torques,)))
    target = None if log is None else plan_log(log, inputs, force)
    context = check_context(plant.system, profiles)
    series = _Series(plant, tracker, context)
    h = 1.0 / profiles.rate
    references = reference_blocks(profiles, nominal.environment, forces=target is not None,
                                  block=BLOCK)
    if torques is not None:
        blocks = feedforward_blocks(plant, references, torques, profiles.samples, h, context)
    else:
        blocks = hybrid_blocks(plant, HybridController(nominal, profiles), references,
                               profiles.samples, h, context)
    writer: _Log | None = None
    try:
        observers: list[Observer[PlantBlock]] = [series]
        if target is not None:
            writer = _Log(target, plant.system, nominal, context, options.log_profile,
                          start_ns)
            observers.append(writer)
        run_blocks(blocks, observers, profiles.samples, progress)
        if writer is not None:
            writer.writer.close({"task": nominal_task.name, "controller": options.controller,
                                 "units": {k: list(v) for k, v in units(plant.system).items()},
                                 "checks": [c.to_dict() for c in tracker.results()]})
    except BaseException:
        if writer is not None:
            writer.writer.abort()
        raise
    series.energy.track(tracker, series.last)
    return SimulationResult(
        task=nominal_task.name, controller=options.controller,
        trajectory=series.trajectory.trajectory(plant.system), **series.arrays(),
        energy_scale=max(series.energy.abs_contact, 1e-12), checks=tuple(tracker.results()),
        motion_driven=context.tracked_s.copy(),
        force_driven=np.concatenate((context.force_driven, np.ones(context.reactions,
                                                                   dtype=bool))),
        effort_limit=plant.system.robot.effort_limit.copy(),
        parameters=dict(plant_task.parameters), nominal_parameters=dict(nominal_task.parameters),
        robot_damping_scale=options.robot_damping_scale,
        elapsed=time.perf_counter() - start, substeps=options.substeps, rate=profiles.rate)
