"""``validate``: is the task well-formed, consistent with the environment, and feasible?

Loads and types the task, builds the robot and environment, solves the initial inverse
kinematics, shapes every profile, then checks the environment along the whole desired
trajectory (every sample) and the robot along it by compile's own loop
(:func:`hybridtask.run.blocks.compile_blocks`: the same law, redundancy objective, posture and
gains), at the task's rate or, for a long task, at a coarser path rate: where validate passes
the robot's limits, compile meets them too (docs/model.md#the-two-loops-compile-and-simulate).
An expression that is NaN or inf somewhere on the trajectory is invalid input: it is blamed
on the sample of a table profile that leads there, else on the expression itself.
"""

from __future__ import annotations

import bisect
import functools
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from hybridtask.errors import Location, NonFiniteError, SingularEnvironmentError, TaskFileError
from hybridtask.log.scene import scene_geometry
from hybridtask.model.constraints import ContactConstraints
from hybridtask.model.environment import (
    MAX_CHECK_SAMPLES,
    NON_FINITE_HINT,
    EnvironmentModel,
    EnvironmentTerms,
)
from hybridtask.model.inverse_kinematics import IKReport
from hybridtask.model.system import ContactSystem, build_system
from hybridtask.outputs import raise_if_interrupted
from hybridtask.run.blocks import CompileStoppedError, compile_blocks
from hybridtask.run.checks import (
    CheckResult,
    CheckTracker,
    conditioning,
    sigma_min_each,
    task_tolerances,
)
from hybridtask.run.kernel_cache import coupled_kernels
from hybridtask.run.reference import (
    MAX_STEPS,
    ReferenceSample,
    TaskProfiles,
    reference_trajectory,
    require_work,
    retimed,
    task_profiles,
)
from hybridtask.run.sample_checks import SAMPLE_CHECKS, check_context
from hybridtask.taskfile import load_task
from hybridtask.taskfile.expressions import expression_names
from hybridtask.taskfile.spec import ConstraintSpec, Expr, Task

__all__ = ["DAMPING_HINT", "PATH_SAMPLES", "ValidationReport", "damping_sample_ratio",
           "default_path_rate", "validate_task"]

Array = NDArray[np.float64]
#: the robot's path check runs compile's loop at the task's rate up to this many samples,
#: at a coarser rate beyond (a 1-hour task at 1 kHz: 5.6 Hz)
PATH_SAMPLES = 20_001
_SPLINE_DECAY = 2.0 - math.sqrt(3.0)  # how fast a cubic spline forgets a sample, per interval


@dataclass(frozen=True)
class ValidationReport:
    """What ``hybridtask validate`` found; ``passed`` iff every check passed."""

    task: str
    path: str
    n: int
    k: int
    d: int
    e: int
    h: int  # rank [J T] (30) at the initial state
    coordinates: tuple[str, ...]
    active: tuple[str, ...]
    reaction: tuple[str, ...]
    modes: dict[str, str]
    duration: float
    rate: float
    samples: int
    q0: Array
    s0: Array
    T: Array  # at s₀
    Y_R: Array
    Y_A: Array
    singular_values_J: Array
    sigma_min_JtYR: float
    cond_Q: float
    ik_residual: float
    path_rate: float  # [Hz] of the robot's path check (compile's loop)
    ik: IKReport  # how q₀ was found, or how far off an unreachable Γ(s₀) is
    checks: list[CheckResult]
    elapsed: float  # [s]
    warnings: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        """True iff every check passed."""
        return all(c.passed for c in self.checks)

    @property
    def independent_dof(self) -> int:
        """n + e − h independent second-order equations (§III)."""
        return self.n + self.e - self.h

    def to_dict(self) -> dict[str, object]:
        """JSON-ready summary (arrays as nested lists; non-finite numbers as strings)."""
        def num(x: float) -> float | str:
            return x if math.isfinite(x) else str(x)
        return {
            "task": self.task, "path": self.path, "passed": self.passed,
            "n": self.n, "k": self.k, "d": self.d, "e": self.e, "h": self.h,
            "independent_dof": self.independent_dof, "coordinates": list(self.coordinates),
            "active": list(self.active), "reaction": list(self.reaction), "modes": self.modes,
            "duration": self.duration, "rate": self.rate, "samples": self.samples,
            "q0": self.q0.tolist(), "s0": self.s0.tolist(), "T": self.T.tolist(),
            "Y_R": self.Y_R.tolist(), "Y_A": self.Y_A.tolist(),
            "singular_values_J": self.singular_values_J.tolist(),
            "sigma_min_JtYR": num(self.sigma_min_JtYR), "cond_Q": num(self.cond_Q),
            "ik_residual": self.ik_residual, "ik": self.ik.to_dict(),
            "path_rate": self.path_rate, "elapsed": self.elapsed,
            "checks": [c.to_dict() for c in self.checks], "warnings": self.warnings,
        }


DAMPING_HINT = "raise task.rate or give the rotor inertia (robot.armature)"


def damping_sample_ratio(B: Array, system: ContactSystem, rate: float) -> float:
    """h·λ_max(B⁻¹D): above ~1 the joint damping acts faster than a zero-order hold can."""
    rates = np.linalg.eigvals(np.linalg.solve(B, np.diag(system.robot.damping))).real
    return float(np.max(rates, initial=0.0)) / rate


def _norms(A: Array) -> Array:
    return np.asarray(np.linalg.norm(A, axis=(1, 2)), dtype=float)


def _rel_each(A: Array, *factors: Array) -> Array:
    """‖A‖ / Π‖fᵢ‖ of each matrix of a stack (Frobenius norms)."""
    if not A.shape[1] or not A.shape[2]:
        return np.zeros(len(A))
    scale = np.prod([np.maximum(_norms(f), 1e-300) for f in factors], axis=0)
    return _norms(A) / scale


def _unit_each(A: Array) -> Array:
    """Each matrix of a stack scaled to unit norm (a zero matrix stays zero: its σ_min is 0)."""
    norms = _norms(A)[:, None, None]
    return np.divide(A, norms, out=np.zeros_like(A), where=norms > 0)


def environment_checks(tracker: CheckTracker, env: EnvironmentTerms, k: int,
                       times: Array) -> None:
    """Reciprocity (9), (19), ranks and B_E > 0 at a block of samples: ``env`` holds the terms
    of N states (:meth:`~hybridtask.model.environment.EnvironmentModel.terms_batch`)."""
    T, Y_R, Y_A = env.T, env.Y_R, env.Y_A
    Tt = np.swapaxes(T, 1, 2)
    T_K, T_D = T[:, :, :k], T[:, :, k:]
    if Y_R.shape[2]:
        tracker.update_many("reciprocity_T_YR", _rel_each(Tt @ Y_R, T, Y_R), times)
        tracker.update_many("sigma_min_YR", sigma_min_each(Y_R), times)
    if Y_A.shape[2]:
        if k:
            tracker.update_many("reciprocity_TK_YA", _rel_each(
                np.swapaxes(T_K, 1, 2) @ Y_A, T_K, Y_A), times)
        tracker.update_many("sigma_min_TD_YA", sigma_min_each(np.swapaxes(T_D, 1, 2) @ Y_A),
                            times)
        B = env.B_E
        tracker.update_many("BE_min_eigenvalue", np.linalg.eigvalsh(
            0.5 * B + 0.5 * np.swapaxes(B, 1, 2))[:, 0], times)
        if Y_R.shape[2]:
            Y = np.concatenate((_unit_each(Y_A), _unit_each(Y_R)), axis=2)
            tracker.update_many("sigma_min_Y", sigma_min_each(Y), times)
    if T.shape[2]:
        tracker.update_many("sigma_min_T", sigma_min_each(T), times)


class _PathCheck:
    """The desired trajectory's states, checked in batches for a NaN or inf expression."""

    def __init__(self, task: Task, env: EnvironmentModel, rate: float) -> None:
        self.task, self.env, self.h = task, env, 1.0 / rate
        self.times: list[float] = []
        self.s: list[Array] = []
        self.sdot: list[Array] = []
        self.last = -self.h  # time of the last state added [s]

    def add(self, t: float, s: Array, sdot: Array) -> None:
        """One state of the trajectory (checked with the next batch)."""
        self.times.append(t)
        self.s.append(s)
        self.sdot.append(sdot)
        self.last = t
        if len(self.times) >= MAX_CHECK_SAMPLES:
            self.flush()

    def flush(self) -> None:
        """Check the states added so far; raise for the first NaN or inf expression."""
        times, s, sdot = self.times, self.s, self.sdot
        self.times, self.s, self.sdot = [], [], []
        finding = self.env.first_non_finite(np.array(s), np.array(sdot)) if times else None
        if finding is not None:
            i = finding.sample
            raise self.error(finding.expr, finding.what, finding.value, times[i], s[i], sdot[i])

    def walked_into(self, error: NonFiniteError) -> None:
        """Blame a NaN/inf met by the walk after the last state added; else let it be."""
        self.flush()
        self.add(self.last + self.h, np.asarray(error.s), np.asarray(error.sdot))
        self.flush()

    def error(self, expr: Expr, what: str, value: float, t: float, s: Array,
              sdot: Array) -> TaskFileError:
        """``what`` (of ``expr``) is ``value`` at time t: blame a table sample, else ``expr``."""
        when = f"at t = {t:.6g} s of the desired path ({self.env.state_text(s, sdot)})"
        row = self._table_sample(expr, t)
        if row is None:
            return TaskFileError(expr.location, f"{what} is {value} {when}: {NON_FINITE_HINT}")
        location, sample = row
        return TaskFileError(location, f"{sample} makes {what} ({expr.location.path} at "
                             f"{expr.location}) {value} {when}: {NON_FINITE_HINT}")

    def _table_sample(self, expr: Expr, t: float) -> tuple[Location, str] | None:
        """The sample of the table profiles that ``expr`` reads with most weight at ``t``."""
        section, names = self.task.task, self.env.names
        best: tuple[float, Location, str] | None = None
        for name in sorted(expression_names(expr)):
            base = name.removesuffix("_dot") if name.removesuffix("_dot") in names else name
            spec = section.motion.get(base) or section.force.get(base)
            if spec is None or spec.samples is None:
                continue
            spline = base in section.motion and len(spec.samples) > 2
            for i, weight in _sample_weights([row[0] for row in spec.samples], t, spline):
                t_i, v_i = spec.samples[i]
                score = weight * abs(v_i)
                if best is None or score > best[0]:
                    location = spec.field_locations.get(f"samples[{i}]", spec.location)
                    best = (score, location, f"this sample (t = {t_i:g}, {base} = {v_i:g})")
        return None if best is None else best[1:]


def _sample_weights(times: list[float], t: float, spline: bool) -> list[tuple[int, float]]:
    """(row, weight) of each table sample in the profile's value around ``t``.

    Linear interpolation reads the two samples around t; a cubic spline reads all of them,
    the influence of one dying out by a factor 2 − √3 per interval away from t's interval.
    """
    j = min(max(bisect.bisect_right(times, t) - 1, 0), len(times) - 2)
    if not spline:
        return [(j, 1.0), (j + 1, 1.0)]
    return [(i, _SPLINE_DECAY ** max(j - i, i - j - 1, 0)) for i in range(len(times))]


def _check_constraints(path: _PathCheck, specs: tuple[ConstraintSpec, ...],
                       margins: Array, t: float, s: Array, sdot: Array) -> None:
    """A constraint's margin must be a number: NaN or inf is its expression's fault."""
    for spec, margin in zip(specs, margins, strict=True):
        if not math.isfinite(margin):
            raise path.error(spec.expression, f"the margin of constraint '{spec.name}' "
                             f"('{spec.expression.text}')", float(margin), t, s, sdot)


def _mismatch_detail(name: str, lam: Array, profile: Array, i: int) -> str:
    return f"{name} (λ from (36) {lam[i]:.6g}, profile {profile[i]:.6g})"


_BLOCK = 1024  # samples of the desired trajectory whose checks are computed together


class _Walk:
    """The desired trajectory, sample by sample: its checks are computed a block at a time."""

    def __init__(self, system: ContactSystem, profiles: TaskProfiles, tracker: CheckTracker,
                 path: _PathCheck) -> None:
        self.system, self.tracker, self.path = system, tracker, path
        self.constraints = ContactConstraints(system.task.checks.constraints,
                                              system.environment)
        self.both = [j for j, m in enumerate(profiles.modes) if m == "both"]
        self.block: list[ReferenceSample] = []

    def add(self, ref: ReferenceSample) -> None:
        """The next sample of the trajectory."""
        self.path.add(ref.t, ref.s, ref.sdot)
        self.block.append(ref)
        if len(self.block) == _BLOCK:
            self.flush()

    def flush(self) -> None:
        """The checks of the samples added since the last flush."""
        if not self.block:
            return
        raise_if_interrupted()
        refs, self.block = self.block, []
        env_model, tracker = self.system.environment, self.tracker
        times = np.array([ref.t for ref in refs])
        terms = env_model.terms_batch(np.array([r.s for r in refs]),
                                      np.array([r.sdot for r in refs]))
        environment_checks(tracker, terms, env_model.k, times)
        for j in self.both:
            lam = np.array([r.lambda_A[j] for r in refs])
            profile = np.array([r.lambda_A_profile[j] for r in refs])
            tracker.update_many("mode_mismatch", np.abs(lam - profile), times,
                                functools.partial(_mismatch_detail, env_model.names_D[j], lam,
                                                  profile))
        specs = self.system.task.checks.constraints
        for ref in refs if specs else ():
            margins = self.constraints.margins(ref.s, ref.sdot, ref.lambda_A, ref.lambda_R)
            _check_constraints(self.path, specs, margins, ref.t, ref.s, ref.sdot)
            for name, margin in zip(self.constraints.names, margins, strict=True):
                tracker.update(name, float(margin), ref.t)


def default_path_rate(profiles: TaskProfiles) -> float:
    """The rate [Hz] of the robot's path check: the task's, up to :data:`PATH_SAMPLES`."""
    return min(profiles.rate, (PATH_SAMPLES - 1) / profiles.duration)


def _robot_path(system: ContactSystem, profiles: TaskProfiles, tracker: CheckTracker) -> None:
    """The robot's limits and conditioning along the task, where compile's loop takes it
    (the checks marked ``path`` in :data:`~hybridtask.run.sample_checks.SAMPLE_CHECKS`);
    a stop of that loop (a singular model) fails ``compile_completed``."""
    context = check_context(system, profiles)
    checks = [(check, name) for check in SAMPLE_CHECKS if check.path
              for name in check.names(context)]
    try:
        # non-finite values are detected and reported as failed checks, not warned about
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            for block in compile_blocks(system, profiles):
                raise_if_interrupted()
                for check, name in checks:
                    tracker.update_many(name, block.checks[name], block.t,
                                        functools.partial(check.detail, block, context))
        tracker.update("compile_completed", 1.0, None)
    except CompileStoppedError as stop:
        for name, value in stop.checks.items():
            tracker.update(name, value, stop.t)
        tracker.update("compile_completed", 0.0, stop.t, stop.reason)


def validate_task(source: str | Path | Task, *, max_steps: int = MAX_STEPS,
                  path_rate: float | None = None) -> ValidationReport:
    """Validate a task file (or an already loaded :class:`Task`); see the module docstring.

    ``path_rate`` [Hz]: the rate of the robot's path check (compile's loop); default
    :func:`default_path_rate`. A task of more than ``max_steps`` samples is refused (exit 2),
    as compile would.
    """
    start = time.perf_counter()
    task = source if isinstance(source, Task) else load_task(source)
    system = build_system(task)
    env_model = system.environment
    scene_geometry(env_model)  # the /scene shapes, refused as compile would
    profiles = task_profiles(task, env_model)
    require_work(profiles, 1, max_steps, task.task.timing_location)
    if path_rate is not None and not (math.isfinite(path_rate) and path_rate > 0):
        raise TaskFileError(None, f"--path-rate must be a positive finite number [Hz], got "
                            f"{path_rate}")
    robot_profiles = retimed(profiles, rate=default_path_rate(profiles) if path_rate is None
                             else path_rate)
    require_work(robot_profiles, 1, max_steps, None)
    tracker = CheckTracker(task_tolerances(task.checks))
    init = system.initial_state()
    tracker.update("ik_residual", init.ik_residual, 0.0, init.ik.summary())
    robot = system.robot
    margins = np.minimum(init.q - robot.lower, robot.upper - init.q)
    worst = int(np.argmin(margins))  # the IK clamps to the limits: a clamped q₀ fails here
    tracker.update("joint_limit_margin", float(margins[worst]), 0.0,
                   f"joint {robot.joint_names[worst]} at q₀ = {init.q[worst]:.6g}")
    terms = system.terms(init.q, init.qdot, init.s, init.sdot)
    rt, et = terms.robot, terms.env
    tracker.update("initial_velocity_residual", init.velocity_residual, 0.0)
    tracker.update("coupling_residual", system.coupling_residual(rt, et), 0.0)
    environment_checks(tracker, env_model.terms_batch(init.s[None], init.sdot[None]),
                       env_model.k, np.zeros(1))
    ratio = damping_sample_ratio(rt.B, system, profiles.rate)
    tracker.update("damping_sample_ratio", ratio, 0.0,
                   DAMPING_HINT if ratio > tracker.tolerances["damping_sample_ratio"] else "")
    kernels = coupled_kernels(env_model, system.robot.n, profiles.motion_mask, "min_torque")
    at_s0 = conditioning(rt.J, kernels.coupling_matrix(rt, init.s, init.sdot), et.Y_R)
    path = _PathCheck(task, env_model, profiles.rate)
    walk = _Walk(system, profiles, tracker, path)
    solvable = False
    try:
        for ref in reference_trajectory(profiles, env_model):
            walk.add(ref)
        walk.flush()
        path.flush()
        tracker.update("environment_solvable", 1.0, None)
        solvable = True
    except SingularEnvironmentError as e:
        walk.flush()
        path.flush()
        tracker.update("environment_solvable", 0.0, e.time, e.detail)
    except NonFiniteError as e:
        path.walked_into(e)
        raise
    if solvable and init.converged:
        _robot_path(system, robot_profiles, tracker)
    return ValidationReport(
        task=task.name, path=str(task.path), n=system.robot.n, k=env_model.k, d=env_model.d,
        e=env_model.e, h=int(np.linalg.matrix_rank(np.column_stack((rt.J, et.T)), tol=1e-9)),
        coordinates=env_model.names,
        active=env_model.active_names, reaction=env_model.reaction_names,
        modes=dict(zip(env_model.names_D, profiles.modes, strict=True)),
        duration=profiles.duration, rate=profiles.rate, samples=profiles.samples,
        q0=init.q, s0=init.s, T=et.T, Y_R=et.Y_R, Y_A=et.Y_A,
        singular_values_J=np.asarray(np.linalg.svd(rt.J, compute_uv=False), dtype=np.float64),
        sigma_min_JtYR=at_s0.get("sigma_min_JtYR", math.inf), cond_Q=at_s0["cond_Q"],
        ik_residual=init.ik_residual, path_rate=robot_profiles.rate, ik=init.ik,
        checks=tracker.results(), elapsed=time.perf_counter() - start,
    )
