"""``compile``: the task's joint-torque trajectory by the paper's inverse dynamics
(docs/model.md#the-two-loops-compile-and-simulate).

Compile is the ideal closed loop on the task's own model: at each sample the hybrid law
(:mod:`hybridtask.run.step_kernels`) computes u from the reference and the state, u is held
over the sample while the coupled dynamics are integrated, and the coupling k(q) = Γ(s),
Jq̇ = Tṡ is restored. Every sample is checked and streamed to the MCAP log, so memory does
not grow with the task's duration.
"""

from __future__ import annotations

import functools
import hashlib
import math
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from hybridtask.commands.validate import DAMPING_HINT, damping_sample_ratio
from hybridtask.control.torque_qp import TorqueQP, TorqueSolution
from hybridtask.errors import HybridTaskError
from hybridtask.log import McapLogWriter
from hybridtask.model.constraints import ContactConstraints
from hybridtask.model.coupled_kernels import ControlKernelOutput, ForwardDynamics
from hybridtask.model.system import ContactSystem, build_system
from hybridtask.outputs import Output, make_folder, plan_output
from hybridtask.run.checks import (
    CheckResult,
    CheckTracker,
    check_tolerances,
    conditioning,
    conditioning_each,
)
from hybridtask.run.reference import (
    MAX_STEPS,
    ReferenceSample,
    TaskProfiles,
    reference_trajectory,
    require_work,
    retimed,
    task_profiles,
)
from hybridtask.run.state import State, Work
from hybridtask.run.step_kernels import SampleKernels
from hybridtask.taskfile import load_task
from hybridtask.taskfile.spec import Task

__all__ = [
    "CompileResult",
    "CompileStoppedError",
    "CompiledSample",
    "compile_samples",
    "compile_task",
    "desired_values",
    "frames_of",
    "open_log",
    "plan_log",
    "solve_torques",
]

Array = NDArray[np.float64]
Progress = Callable[[int, int], None]


class CompileStoppedError(HybridTaskError):
    """Compile could not go on at time ``t`` (the model is singular there)."""

    def __init__(self, t: float, checks: dict[str, float], reason: str) -> None:
        self.t, self.checks, self.reason = t, checks, reason
        super().__init__(f"compile stopped at t = {t:.4g} s: {reason}")


class ControlOutput(NamedTuple):
    """What the law commands at one sample."""

    u: Array  # joint torques [N·m]
    lambda_A: Array  # commanded active force components (profile or (36))
    lambda_R: Array
    sddot: Array  # commanded (s̈_K, s̈_D)
    rhs: Array  # Q [λ_A; λ_R; s̈_K] − m
    F: Array  # commanded wrench Y_A λ_A + Y_R λ_R
    solution: TorqueSolution


class CompiledSample(NamedTuple):
    """One sample of the compiled trajectory: the state, the torques and what they cause."""

    t: float
    state: State
    reference: ReferenceSample
    control: ControlOutput
    dynamics: ForwardDynamics  # q̈, s̈, λ, F at this sample under u
    checks: dict[str, float]
    work: Work | None  # over the step that follows (None at the last sample)


@dataclass(frozen=True)
class CompileResult:
    """What ``hybridtask compile`` produced; ``passed`` iff every check passed."""

    task: str
    output: str | None
    samples: int
    duration: float  # [s]
    rate: float  # [Hz]
    joint_names: tuple[str, ...]
    peak_torque: Array  # max |u_i| over the task [N·m]
    peak_torque_time: Array  # [s]
    effort_limit: Array
    checks: list[CheckResult]
    elapsed: float  # wall time [s]
    summary: dict[str, object] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        """True iff every check passed."""
        return all(c.passed for c in self.checks)

    def reproducible_dict(self) -> dict[str, object]:
        """:meth:`to_dict` without wall-clock figures or paths (for the MCAP's metadata)."""
        out = self.to_dict()
        for key in ("elapsed", "samples_per_second", "output"):
            out.pop(key)
        return out

    def to_dict(self) -> dict[str, object]:
        """JSON-ready result."""
        return {
            "task": self.task, "output": self.output, "passed": self.passed,
            "samples": self.samples, "duration": self.duration, "rate": self.rate,
            "elapsed": self.elapsed, "samples_per_second": self.samples / max(self.elapsed, 1e-9),
            "joints": [{"name": n, "peak_torque": float(p), "time": float(t), "limit": float(lim)}
                       for n, p, t, lim in zip(self.joint_names, self.peak_torque,
                                               self.peak_torque_time, self.effort_limit,
                                               strict=True)],
            "checks": [c.to_dict() for c in self.checks],
        }


def compile_samples(system: ContactSystem, profiles: TaskProfiles, *,
                    objective: str | None = None) -> Iterator[CompiledSample]:
    """The compiled trajectory, sample by sample (a generator: memory stays flat)."""
    task = system.task
    env_model, robot = system.environment, system.robot
    k = env_model.k
    init = system.require_initial_state()
    red = task.task.redundancy
    objective = objective or red.objective
    kernels = SampleKernels(system, profiles.motion_mask, objective)
    qp = TorqueQP(robot.n, -robot.effort_limit, robot.effort_limit)
    objective_inputs = kernels.coupled.objective.inputs(red, init.q)
    constraints = ContactConstraints(task.checks.constraints, env_model)
    kp, kd = task.task.kp, task.task.kd
    h = 1.0 / profiles.rate
    x = State(init.q, init.qdot, init.s, init.sdot)
    tracked_s = np.concatenate((np.ones(k, dtype=bool), profiles.motion_mask))
    force_driven = ~profiles.motion_mask
    both = [j for j, m in enumerate(profiles.modes) if m == "both"]
    samples = profiles.samples
    # Zero-order-hold compensation: with u held over a sample the mean acceleration differs
    # from the commanded one (the dynamics move under constant torque) by δ ≈ ȧ h / 2; the
    # loop measures δ on its own model and feeds it forward at the next sample.
    bias = np.zeros(env_model.e)
    pending = _Conditioning()
    for i, ref in enumerate(reference_trajectory(profiles, env_model, forces=False)):
        lam_profile = np.where(profiles.motion_mask, 0.0, ref.lambda_A_profile)
        ctl, at = kernels.control(x, ref.s, ref.sdot, ref.sddot_hold + bias, kp, kd,
                                  lam_profile, ref.lambda_R, objective_inputs)
        env = env_model.terms(x.s, x.sdot)
        finite_Q = bool(np.all(np.isfinite(ctl.Q)))
        J = at["J"]
        if not (finite_Q and np.all(np.isfinite(ctl.u)) and np.all(np.isfinite(ctl.rhs))):
            yield from pending.flush()
            raise CompileStoppedError(ref.t, conditioning(J, ctl.Q, env.Y_R), "the inverse "
                                      "dynamics is singular: Q (24b) is not invertible "
                                      "(jamming, Remark 7, or a singular arm)")
        solution = solve_torques(qp, ctl)
        last = i == samples - 1
        step = kernels.step(x, solution.u, h)
        if not step.finite:
            yield from pending.flush()
            raise CompileStoppedError(ref.t, conditioning(J, ctl.Q, env.Y_R), "the coupled "
                                      "dynamics (25) are singular over this sample (jamming, "
                                      "Remark 7, or a singular arm)")
        fd = step.start
        pose = pin.SE3(at["rotation"], at["position"])
        checks = {
            "coupling_residual": float(np.linalg.norm(
                pin.log6(pose.actInv(pin.SE3(env.rotation, env.position))).vector)),
            "velocity_residual": float(np.linalg.norm(J @ x.qdot - env.T @ x.sdot)),
            "qp_solved": 1.0 if solution.solved else 0.0,
            "qp_equality_residual": solution.equality_residual,
            "torque_limit_ratio": float(np.max(np.abs(solution.u) / robot.effort_limit)),
            "velocity_limit_ratio": float(np.max(np.abs(x.qdot) / robot.velocity_limit)),
            "joint_limit_margin": float(np.min(np.minimum(x.q - robot.lower, robot.upper - x.q))),
            "s_tracking": float(np.max(np.abs(x.s - ref.s)[tracked_s], initial=0.0)),
            "lambda_tracking": float(np.max(np.abs(np.concatenate((
                (fd.lambda_A - lam_profile)[force_driven], fd.lambda_R - ref.lambda_R))),
                initial=0.0)),
        }
        checks.update(dict.fromkeys(pending.names(env.Y_R), math.nan))  # filled by the block
        for j in both:
            checks["mode_mismatch"] = max(checks.get("mode_mismatch", 0.0),
                                          abs(fd.lambda_A[j] - ref.lambda_A_profile[j]))
        for name, margin in zip(constraints.names, constraints.margins(
                x.s, x.sdot, fd.lambda_A, fd.lambda_R), strict=True):
            checks[name] = float(margin)
        control = ControlOutput(solution.u, ctl.lambda_A, ctl.lambda_R, ctl.sddot, ctl.rhs,
                                ctl.F, solution)
        pending.add(CompiledSample(ref.t, x, ref, control, fd, checks,
                                   None if last else step.work), J, ctl.Q, env.Y_R)
        if pending.full or last:
            yield from pending.flush()
        if not last:
            bias = np.where(tracked_s, ctl.sddot - step.mean_sddot, 0.0)
            x = step.state


def solve_torques(qp: TorqueQP, ctl: ControlKernelOutput) -> TorqueSolution:
    """The law's torques: its closed form within the limits, else the QP's (OSQP)."""
    return qp.solve_within_limits(ctl.u, ctl.A, ctl.rhs, ctl.W, ctl.u_ref)


class _Conditioning:
    """Samples whose conditioning checks (three SVDs) are computed a block at a time."""

    BLOCK = 64  # samples; the log and the progress lag by at most this many

    def __init__(self) -> None:
        self.samples: list[CompiledSample] = []
        self.matrices: list[tuple[Array, Array, Array]] = []

    @staticmethod
    def names(Y_R: Array) -> tuple[str, ...]:
        """The checks it fills, in their order in a sample's checks."""
        return ("sigma_min_J", "cond_Q", *(("sigma_min_JtYR",) if Y_R.size else ()))

    @property
    def full(self) -> bool:
        return len(self.samples) >= self.BLOCK

    def add(self, sample: CompiledSample, J: Array, Q: Array, Y_R: Array) -> None:
        self.samples.append(sample)
        self.matrices.append((J, Q, Y_R))

    def flush(self) -> Iterator[CompiledSample]:
        """The samples added since the last flush, their conditioning checks filled in."""
        if not self.samples:
            return
        samples, matrices = self.samples, self.matrices
        self.samples, self.matrices = [], []
        J, Q, Y_R = (np.stack(m) for m in zip(*matrices, strict=True))
        values = conditioning_each(J, Q, Y_R)
        for i, sample in enumerate(samples):
            for name, v in values.items():
                sample.checks[name] = float(v[i])
        yield from samples


class _EnergyAccount:
    """Accumulates the energy balance (docs/model.md#energy-balance) over the samples."""

    def __init__(self, system: ContactSystem, x0: State) -> None:
        self.system = system
        self.E0 = self._energies(x0)
        self.work = np.zeros(4)
        self.abs_contact = 0.0
        self.abs_input = 0.0

    def _energies(self, x: State) -> tuple[float, float]:
        robot = self.system.robot
        e = self.system.environment.energy(x.s, x.sdot)
        return (robot.kinetic_energy(x.q, x.qdot) + robot.potential_energy(x.q),
                e.kinetic + e.potential)

    def add(self, w: Work) -> None:
        self.work += np.array(w)
        self.abs_contact += abs(w.contact)
        self.abs_input += abs(w.input)

    def residuals(self, x: State) -> tuple[float, float]:
        """(robot, environment) residuals relative to the work transferred."""
        E_robot, E_env = self._energies(x)
        w_in, w_damp, w_contact, w_diss = self.work
        robot = w_in - (E_robot - self.E0[0]) - w_damp - w_contact
        env = w_contact - (E_env - self.E0[1]) - w_diss
        scale_env = max(self.abs_contact, 1e-12)
        return abs(robot) / max(self.abs_contact + self.abs_input, 1e-12), abs(env) / scale_env


def frames_of(system: ContactSystem, x: State) -> dict[str, tuple[list[float], list[float], str]]:
    """Every robot link, C, and Γ(s) as ``environment_contact``, in ``world``, for /tf."""
    out = {name: (p, quat, "world") for name, p, quat in system.robot.link_poses(x.q)}
    env = system.environment_pose(x.s)
    out["environment_contact"] = (env.translation.tolist(),
                                  pin.Quaternion(env.rotation).coeffs().tolist(), "world")
    return out


class _CompileRun:
    """What compile accumulates over the samples: checks, peaks, energy, the log."""

    def __init__(self, system: ContactSystem, profiles: TaskProfiles, tracker: CheckTracker,
                 output: Output | None) -> None:
        self.system, self.profiles, self.tracker, self.output = system, profiles, tracker, output
        n = system.robot.n
        self.peak, self.peak_t = np.zeros(n), np.zeros(n)
        self.lam_scale = _force_scale(profiles)
        self.energy: _EnergyAccount | None = None
        self.writer: McapLogWriter | None = None
        self.last: CompiledSample | None = None
        self.samples = 0
        self.block: list[CompiledSample] = []  # samples whose checks are not yet tracked

    def add(self, sample: CompiledSample) -> None:
        """Account for one sample (and stream it to the log); its checks a block later."""
        system = self.system
        if self.energy is None:
            self.energy = _EnergyAccount(system, sample.state)
        if self.writer is None and self.output is not None:
            self.writer = _open_log(self.output, system, sample)
        t, u = sample.t, np.abs(sample.control.u)
        over = u > self.peak
        self.peak[over], self.peak_t[over] = u[over], t
        self.block.append(sample)
        if len(self.block) >= _Conditioning.BLOCK:
            self.track()
        if sample.work is not None:
            self.energy.add(sample.work)
        if self.writer is not None:
            _write(self.writer, system, sample)
        self.last = sample
        self.samples += 1

    def track(self) -> None:
        """The checks of the samples added since the last call, one pass per check."""
        block, self.block = self.block, []
        names = dict.fromkeys(name for sample in block for name in sample.checks)
        for name in names:
            rows = [i for i, sample in enumerate(block) if name in sample.checks]
            values = np.array([block[i].checks[name] for i in rows])
            if name == "lambda_tracking":
                values = values / self.lam_scale
            self.tracker.update_many(name, values, [block[i].t for i in rows], functools.partial(
                _detail_of_row, name, [block[i] for i in rows], self.system))

    def completed(self) -> None:
        """The energy balance of the whole task (docs/model.md#energy-balance)."""
        self.track()
        assert self.energy is not None and self.last is not None
        r_robot, r_env = self.energy.residuals(self.last.state)
        self.tracker.update("energy_balance_robot", r_robot, None)
        if self.system.environment.d:
            self.tracker.update("energy_balance_environment", r_env, None)
        self.tracker.update("compile_completed", 1.0, None)

    def stopped(self, stop: CompileStoppedError) -> None:
        self.track()
        for name, value in stop.checks.items():
            self.tracker.update(name, value, stop.t)
        self.tracker.update("compile_completed", 0.0, stop.t, stop.reason)


def compile_task(source: str | Path | Task, output: str | Path | None = None, *,
                 rate: float | None = None, objective: str | None = None,
                 force: bool = False, max_steps: int = MAX_STEPS,
                 progress: Progress | None = None) -> CompileResult:
    """Compile a task file into torques; write the MCAP log to ``output`` if given.

    ``output`` may replace only a regular file that is none of the task's inputs and that
    hybridtask wrote (any regular file that is no input with ``force``); ``/dev/null``
    writes nothing (see :mod:`hybridtask.outputs`). A run of more than ``max_steps``
    samples is refused before it starts.
    """
    start = time.perf_counter()
    task = source if isinstance(source, Task) else load_task(Path(source))
    system = build_system(task)
    robot = system.robot
    profiles = retimed(task_profiles(task, system.environment), rate=rate)
    require_work(profiles, 1, max_steps, task.task.timing_location if rate is None else None)
    tolerances = check_tolerances(task.checks.tolerances, task.checks.tolerance_locations,
                                  [c.name for c in task.checks.constraints])
    if not task.checks.torque_limits:
        tolerances["torque_limit_ratio"] = math.inf
    target = None if output is None else plan_log(output, task.input_files, force)
    run = _CompileRun(system, profiles, CheckTracker(tolerances), target)
    init = system.require_initial_state()
    ratio = damping_sample_ratio(robot.mass_matrix(init.q), system, profiles.rate)
    run.tracker.update("damping_sample_ratio", ratio, 0.0, DAMPING_HINT if ratio > tolerances[
        "damping_sample_ratio"] else "")
    try:
        # non-finite values are detected and reported as failed checks, not warned about
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            try:
                for sample in compile_samples(system, profiles,
                                              objective=objective):
                    run.add(sample)
                    if progress is not None:
                        progress(run.samples, profiles.samples)
                run.completed()
            except CompileStoppedError as stop:
                run.stopped(stop)
        result = CompileResult(
            task=task.name, output=None if run.writer is None else str(output),
            samples=run.samples, duration=profiles.duration, rate=profiles.rate,
            joint_names=robot.joint_names, peak_torque=run.peak, peak_torque_time=run.peak_t,
            effort_limit=robot.effort_limit.copy(), checks=run.tracker.results(),
            elapsed=time.perf_counter() - start)
        if run.writer is not None:
            run.writer.close({**result.reproducible_dict(), "input_sha256": _sha256(task.source)})
        return result
    except BaseException:
        if run.writer is not None:
            run.writer.abort()
        raise


def plan_log(path: str | Path, inputs: Iterable[str | Path], force: bool) -> Output | None:
    """The checked MCAP output (None for /dev/null), its folder created (``mkdir -p``)."""
    target = plan_output(path, inputs, force=force, what="MCAP log")
    if target is not None:
        make_folder(target.path.parent, "MCAP log")
    return target


def _sha256(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def _open_log(output: Output, system: ContactSystem, first: CompiledSample) -> McapLogWriter:
    return open_log(output, system, tuple(first.checks), tuple(_desired(system, first)))


def open_log(output: Output, system: ContactSystem, check_names: tuple[str, ...],
             desired_names: tuple[str, ...]) -> McapLogWriter:
    """The MCAP writer for a system (§11 layout), the task file and URDF attached."""
    task, env_model, robot = system.task, system.environment, system.robot
    writer = McapLogWriter(
        output.path, guard=output.check, joint_names=robot.joint_names,
        coordinate_names=env_model.names,
        active_names=env_model.active_names, reaction_names=env_model.reaction_names,
        check_names=check_names, desired_names=desired_names,
        attachments=[(task.path.name, "application/yaml", task.source.encode()),
                     (robot.urdf_path.name, "application/xml", robot.urdf_text.encode())])
    return writer.__enter__()


def _force_scale(profiles: TaskProfiles) -> float:
    """max(1, max |λ_des|) over the force profiles [N or N·m]: the scale of λ tracking."""
    times = np.linspace(0.0, profiles.duration, min(profiles.samples, 2001))
    peaks = [float(np.max(np.abs(p.values(times)[:, 0]))) for p in profiles.force.values()]
    return max([1.0, *peaks])


def _detail_of_row(name: str, samples: list[CompiledSample], system: ContactSystem,
                   i: int) -> str:
    """The detail of check ``name`` at ``samples[i]`` (computed only for the rows kept)."""
    return _detail(name, samples[i], system)


def _detail(name: str, sample: CompiledSample, system: ContactSystem) -> str:
    """A short explanation of a check's value at a sample (which joint, which status)."""
    robot = system.robot
    if name == "torque_limit_ratio":
        j = int(np.argmax(np.abs(sample.control.u) / robot.effort_limit))
        return f"joint {robot.joint_names[j]} ({sample.control.u[j]:.4g} N·m)"
    if name == "velocity_limit_ratio":
        j = int(np.argmax(np.abs(sample.state.qdot) / robot.velocity_limit))
        return f"joint {robot.joint_names[j]}"
    if name == "joint_limit_margin":
        q = sample.state.q
        j = int(np.argmin(np.minimum(q - robot.lower, robot.upper - q)))
        return f"joint {robot.joint_names[j]}"
    if name == "qp_solved":
        return sample.control.solution.status
    if name == "mode_mismatch":
        return ", ".join(system.environment.names_D)
    return ""


def _desired(system: ContactSystem, sample: CompiledSample) -> dict[str, float]:
    return desired_values(system, sample.reference, sample.control.lambda_A)


def desired_values(system: ContactSystem, ref: ReferenceSample, lambda_A: Array
                   ) -> dict[str, float]:
    """The desired values logged on /task/desired: s, ṡ by name, commanded λ by name."""
    env_model = system.environment
    desired: dict[str, float] = {}
    for i, name in enumerate(env_model.names):
        desired[name] = float(ref.s[i])
        desired[f"{name}_dot"] = float(ref.sdot[i])
    for i, name in enumerate(env_model.active_names):
        desired[name] = float(lambda_A[i])
    for i, name in enumerate(env_model.reaction_names):
        desired[name] = float(ref.lambda_R[i])
    return desired


def _write(writer: McapLogWriter, system: ContactSystem, sample: CompiledSample) -> None:
    x, fd = sample.state, sample.dynamics
    writer.write_sample(
        sample.t, q=x.q, qdot=x.qdot, qddot=fd.qddot, u=sample.control.u,
        frames=frames_of(system, x), s=x.s, sdot=x.sdot, sddot=fd.sddot, wrench6=fd.F,
        lambda_A=fd.lambda_A, lambda_R=fd.lambda_R, desired=_desired(system, sample),
        checks=sample.checks)
