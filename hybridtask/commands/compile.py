"""``compile``: the task's joint-torque trajectory by the paper's inverse dynamics
(docs/model.md#the-two-loops-compile-and-simulate).

Compile is the ideal closed loop on the task's own model: at each sample the hybrid law
(:mod:`hybridtask.run.step_kernels`) computes u from the reference and the state, u is held
over the sample while the coupled dynamics are integrated, and the coupling k(q) = Γ(s),
Jq̇ = Tṡ is restored. Every sample is checked and streamed to the MCAP log, so memory does
not grow with the task's duration.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from hybridtask.commands.validate import DAMPING_HINT, damping_sample_ratio
from hybridtask.log import McapLogWriter
from hybridtask.log.ros2 import Ros2LogWriter, log_writer_class
from hybridtask.log.scene import scene_doubles, scene_geometry, scene_topic
from hybridtask.log.start import start_time_ns
from hybridtask.model import se3
from hybridtask.model.system import ContactSystem, build_system
from hybridtask.outputs import Output, make_folder, plan_output
from hybridtask.run.blocks import (
    CompiledBlock,
    CompiledSample,
    CompileStoppedError,
    compile_blocks,
    solve_torques,
)
from hybridtask.run.checks import CheckResult, CheckTracker, task_tolerances
from hybridtask.run.energy import EnergyAccount
from hybridtask.run.loop import Progress, run_blocks
from hybridtask.run.reference import (
    MAX_STEPS,
    ReferenceSample,
    TaskProfiles,
    require_work,
    retimed,
    task_profiles,
)
from hybridtask.run.sample_checks import SAMPLE_CHECKS, check_context, track_block
from hybridtask.run.state import State
from hybridtask.taskfile import load_task
from hybridtask.taskfile.spec import Task
from hybridtask.trajectory import Trajectory, TrajectoryRows, units

__all__ = [
    "CompileResult",
    "CompileStoppedError",
    "CompiledSample",
    "compile_samples",
    "compile_task",
    "desired_names",
    "desired_values",
    "environment_description",
    "frame_poses",
    "frames_of",
    "open_log",
    "plan_log",
    "solve_torques",
    "source_sha256",
]

Array = NDArray[np.float64]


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
    units: dict[str, tuple[str, ...]] = field(default_factory=dict)  # trajectory.units
    trajectory: Trajectory | None = None  # every sample's arrays (``arrays=True``)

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
            "units": {key: list(value) for key, value in self.units.items()},
            "checks": [c.to_dict() for c in self.checks],
        }


def compile_samples(system: ContactSystem, profiles: TaskProfiles, *,
                    objective: str | None = None) -> Iterator[CompiledSample]:
    """The compiled trajectory, sample by sample (a generator: memory stays flat)."""
    for block in compile_blocks(system, profiles, objective=objective):
        yield from block.samples()


class _CompileRun:
    """What compile accumulates over the samples: checks, peaks, energy, the log."""

    def __init__(self, system: ContactSystem, profiles: TaskProfiles, tracker: CheckTracker,
                 output: Output | None, log_profile: str, start_ns: int) -> None:
        self.system, self.profiles, self.tracker, self.output = system, profiles, tracker, output
        self.log_profile, self.start_ns = log_profile, start_ns
        n = system.robot.n
        self.peak, self.peak_t = np.zeros(n), np.zeros(n)
        self.energy: EnergyAccount | None = None
        self.writer: McapLogWriter | None = None
        self.last: State | None = None  # the state at the last sample
        self.samples = 0
        self.context = check_context(system, profiles)
        self.lam_scale = _force_scales(profiles, system.environment.force_names,
                                       self.context.tracking.lambda_units)

    def add(self, block: CompiledBlock) -> None:
        """Account for a block of samples (and stream it to the log)."""
        system = self.system
        if self.energy is None:
            self.energy = EnergyAccount(system, block.state(0))
        if self.writer is None and self.output is not None:
            self.writer = open_log(self.output, system, tuple(block.checks),
                                   desired_names(system), self.log_profile,
                                   start_ns=self.start_ns)
        u = np.abs(block.u)
        rows = np.argmax(u, axis=0)
        peaks = u[rows, np.arange(u.shape[1])]
        over = peaks > self.peak
        self.peak[over], self.peak_t[over] = peaks[over], block.t[rows[over]]
        track_block(self.tracker, SAMPLE_CHECKS, block, self.context, self.lam_scale)
        self.energy.add_many(block.works())
        if self.writer is not None:
            _write(self.writer, system, block)
        self.last = block.state(len(block) - 1)
        self.samples += len(block)

    def completed(self) -> None:
        """The energy balance of the whole task (docs/model.md#energy-balance)."""
        assert self.energy is not None and self.last is not None
        self.energy.track(self.tracker, self.last)
        self.tracker.update("compile_completed", 1.0, None)

    def stopped(self, stop: CompileStoppedError) -> None:
        for name, value in stop.checks.items():
            self.tracker.update(name, value, stop.t)
        self.tracker.update("compile_completed", 0.0, stop.t, stop.reason)


def compile_task(source: str | Path | Task, output: str | Path | None = None, *,
                 rate: float | None = None, objective: str | None = None,
                 force: bool = False, max_steps: int = MAX_STEPS,
                 progress: Progress | None = None, arrays: bool = False,
                 log_profile: str = "foxglove", start_time: str | int | None = None
                 ) -> CompileResult:
    """Compile a task file into torques; write the MCAP log to ``output`` if given, in the
    ``log_profile`` (``foxglove``, ``ros2``: :mod:`hybridtask.log.ros2`).

    ``output`` may replace only a regular file that is none of the task's inputs and that
    hybridtask wrote (any regular file that is no input with ``force``); ``/dev/null``
    writes nothing (see :mod:`hybridtask.outputs`). A run of more than ``max_steps``
    samples is refused before it starts. ``arrays``: the result also holds every sample's
    arrays (:class:`~hybridtask.trajectory.Trajectory`; memory grows with the task).
    ``start_time``: the log time of t = 0, ISO 8601, ``now`` or ns since the Unix epoch
    (default 0: the same input gives the same bytes; :func:`~hybridtask.log.start.start_time_ns`).
    """
    start = time.perf_counter()
    log_writer_class(log_profile)
    start_ns = start_time_ns(start_time)
    task = source if isinstance(source, Task) else load_task(source)
    system = build_system(task)
    scene_geometry(system.environment)  # its shapes refused before the run, log or none
    robot = system.robot
    profiles = retimed(task_profiles(task, system.environment), rate=rate)
    require_work(profiles, 1, max_steps, task.task.timing_location if rate is None else None)
    tolerances = task_tolerances(task.checks)
    target = None if output is None else plan_log(output, task.input_files, force)
    run = _CompileRun(system, profiles, CheckTracker(tolerances), target, log_profile, start_ns)
    init = system.require_initial_state()
    ratio = damping_sample_ratio(robot.mass_matrix(init.q), system, profiles.rate)
    run.tracker.update("damping_sample_ratio", ratio, 0.0, DAMPING_HINT if ratio > tolerances[
        "damping_sample_ratio"] else "")
    try:
        # non-finite values are detected and reported as failed checks, not warned about
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            try:
                kept = TrajectoryRows()
                run_blocks(compile_blocks(system, profiles, objective=objective),
                           [run, kept] if arrays else [run], profiles.samples, progress)
                run.completed()
            except CompileStoppedError as stop:
                run.stopped(stop)
        result = CompileResult(
            task=task.name, output=None if run.writer is None else str(output),
            samples=run.samples, duration=profiles.duration, rate=profiles.rate,
            joint_names=robot.joint_names, peak_torque=run.peak, peak_torque_time=run.peak_t,
            effort_limit=robot.effort_limit.copy(), checks=run.tracker.results(),
            elapsed=time.perf_counter() - start, units=units(system),
            trajectory=kept.trajectory(system) if arrays else None)
        if run.writer is not None:
            run.writer.close({**result.reproducible_dict(),
                              "input_sha256": source_sha256(task.source)})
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


def source_sha256(text: str) -> str:
    """The SHA-256 of a task file's text (hex), recorded as ``input_sha256`` in compile's
    log: ``simulate --torques`` refuses torques of another task."""
    return hashlib.sha256(text.encode()).hexdigest()


ENVIRONMENT_FRAME = "environment/contact"


def environment_description(task: Task) -> str:
    """The ``/environment/description`` text: JSON of the task file's ``environment`` section
    (as written), its coordinates and the frame of Γ(s) on /tf."""
    section = (yaml.safe_load(task.source) or {}).get("environment", {})
    return json.dumps({"task": task.name, "frame": ENVIRONMENT_FRAME, "parent_frame": "world",
                       "environment": section}, default=str, separators=(",", ":"))


def open_log(output: Output, system: ContactSystem, check_names: tuple[str, ...],
             desired_names: tuple[str, ...], profile: str = "foxglove", *, start_ns: int = 0
             ) -> McapLogWriter:
    """The MCAP writer for a system (§11 layout) in the log ``profile``: /tf the URDF's tree and
    Γ(s), /tf_static, /robot_description (and, in the foxglove profile,
    /environment/description); the task file and URDF attached."""
    task, env_model, robot = system.task, system.environment, system.robot
    cls = log_writer_class(profile)
    tree = robot.frame_tree
    moving = (*tree.moving, (ENVIRONMENT_FRAME, "world"))
    descriptions = [("/robot_description", robot.urdf_text),
                    ("/environment/description", environment_description(task))]
    extra: dict[str, Any] = ({"robot_description": robot.urdf_text} if cls is Ros2LogWriter
                             else {"descriptions": descriptions,
                                   "extra_topics": [scene_topic(env_model)]})
    writer = cls(
        output.path, guard=output.check, joint_names=robot.joint_names,
        coordinate_names=env_model.names,
        active_names=env_model.active_names, reaction_names=env_model.reaction_names,
        check_names=check_names, desired_names=desired_names,
        frame_names=[child for child, _ in moving], frame_parents=[p for _, p in moving],
        static_frames=[(f.parent, f.child, f.translation, f.rotation) for f in tree.fixed],
        start_ns=start_ns,
        attachments=[(task.path.name, "application/yaml", task.source.encode()),
                     (robot.urdf_path.name, "application/xml", robot.urdf_text.encode())],
        **extra)
    return writer.__enter__()


def _force_scales(profiles: TaskProfiles, names: tuple[str, ...], units: tuple[str, ...]
                  ) -> dict[str, float]:
    """max(1, max |λ_des|) over the force profiles of each unit [N, N·m]: the scale of λ
    tracking, by check name (``lambda_tracking_N``, ``lambda_tracking_Nm``)."""
    times = np.linspace(0.0, profiles.duration, min(profiles.samples, 2001))
    unit_of = dict(zip(names, units, strict=True))
    peaks = {name: float(np.max(np.abs(p.values(times)[:, 0])))
             for name, p in profiles.force.items()}
    return {f"lambda_tracking_{unit}": max([1.0, *(v for n, v in peaks.items()
                                                   if unit_of[n] == unit)])
            for unit in dict.fromkeys(units)}


def desired_names(system: ContactSystem) -> tuple[str, ...]:
    """The names of /task/desired: s and ṡ by coordinate, then λ_A and λ_R by component."""
    env = system.environment
    return (*(x for name in env.names for x in (name, f"{name}_dot")), *env.active_names,
            *env.reaction_names)


def desired_rows(s: Array, sdot: Array, lambda_A: Array, lambda_R: Array) -> Array:
    """The values of /task/desired, one row per sample (N, ·) in :func:`desired_names`'s
    order: s and ṡ of each coordinate, then λ_A and λ_R."""
    return np.hstack((np.stack((s, sdot), axis=2).reshape(len(s), -1), lambda_A, lambda_R))


def desired_values(system: ContactSystem, ref: ReferenceSample, lambda_A: Array
                   ) -> dict[str, float]:
    """The desired values logged on /task/desired at one sample, by name."""
    row = desired_rows(ref.s[None], ref.sdot[None], np.asarray(lambda_A)[None],
                       ref.lambda_R[None])[0]
    return dict(zip(desired_names(system), row.tolist(), strict=True))


def frame_poses(system: ContactSystem, q: Array, env_position: Array, env_rotation: Array
                ) -> tuple[Array, Array]:
    """The /tf poses at N samples: the child link in the parent link of every moving joint
    (``robot.frame_tree.moving``), then Γ(s) in ``world`` (``environment/contact``):
    positions (N, K + 1, 3) [m], quaternions (N, K + 1, 4) x, y, z, w."""
    positions, quaternions = system.robot.joint_transforms_block(q)
    return (np.concatenate((positions, env_position[:, None]), axis=1),
            np.concatenate((quaternions, se3.quaternions(env_rotation)[:, None]), axis=1))


def frames_of(system: ContactSystem, x: State) -> dict[str, tuple[list[float], list[float], str]]:
    """:func:`frame_poses` at one state, child frame -> (position, quaternion, parent) (for
    ``write_sample``)."""
    env = system.environment_pose(x.s)
    positions, quaternions = frame_poses(system, x.q[None], env.translation[None],
                                         env.rotation[None])
    moving = (*system.robot.frame_tree.moving, (ENVIRONMENT_FRAME, "world"))
    return {child: (p.tolist(), quat.tolist(), parent)
            for (child, parent), p, quat in zip(moving, positions[0], quaternions[0],
                                                strict=True)}


def _write(writer: McapLogWriter, system: ContactSystem, block: CompiledBlock) -> None:
    """A block of samples on every topic: the state, the torques, what they cause, the
    desired values, the checks; /tf: the moving joints and Γ(s) (:func:`frame_poses`)."""
    x, st, c, ref = block.start, block.step, block.control, block.reference
    positions, quaternions = frame_poses(system, x["q"], c["env_position"], c["env_rotation"])
    d = block.lambda_profile.shape[1]
    writer.write_block(
        block.t, q=x["q"], qdot=x["qdot"], qddot=st["qddot"], u=block.u,
        frame_positions=positions, frame_quaternions=quaternions,
        s=x["s"], sdot=x["sdot"], sddot=st["sddot"], wrench6=st["F"],
        lambda_A=st["lambda"][:, :d], lambda_R=st["lambda"][:, d:],
        desired=desired_rows(ref.s, ref.sdot, c["lambda_A"], ref.lambda_R),
        checks=np.column_stack(list(block.checks.values())),
        scene=scene_doubles(scene_geometry(system.environment), system.task.environment
                            .scene_scale, x["s"], c["env_position"], st["F"], c["F"]))
