"""``validate``: is the task well-formed, consistent with the environment, and feasible?

Loads and types the task, builds the robot and environment, solves the initial inverse
kinematics, shapes every profile, then checks the environment along the whole desired
trajectory (every sample) and the robot along it (inverse kinematics at a subset of samples).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from hybridtask.checks import CheckResult, CheckTracker, check_tolerances
from hybridtask.constraints import ContactConstraints
from hybridtask.coupled import coupled_terms, jamming, rank_J_T
from hybridtask.environment import EnvironmentTerms
from hybridtask.errors import SingularEnvironmentError
from hybridtask.reference import (
    MAX_STEPS,
    TaskProfiles,
    reference_trajectory,
    require_work,
    task_profiles,
)
from hybridtask.system import ContactSystem, build_system
from hybridtask.taskfile import load_task
from hybridtask.taskfile.spec import Task

__all__ = ["DAMPING_HINT", "ValidationReport", "damping_sample_ratio", "validate_task"]

Array = NDArray[np.float64]
ROBOT_PATH_POINTS = 100  # inverse kinematics along the task at about this many samples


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
            "ik_residual": self.ik_residual, "elapsed": self.elapsed,
            "checks": [c.to_dict() for c in self.checks], "warnings": self.warnings,
        }


DAMPING_HINT = "raise task.rate or give the rotor inertia (robot.armature)"


def damping_sample_ratio(B: Array, system: ContactSystem, rate: float) -> float:
    """h·λ_max(B⁻¹D): above ~1 the joint damping acts faster than a zero-order hold can."""
    rates = np.linalg.eigvals(np.linalg.solve(B, np.diag(system.robot.damping))).real
    return float(np.max(rates, initial=0.0)) / rate


def _sigma_min(A: Array) -> float:
    return float(np.linalg.svd(A, compute_uv=False).min()) if A.size else math.inf


def _rel(A: Array, *factors: Array) -> float:
    scale = math.prod(max(float(np.linalg.norm(f)), 1e-300) for f in factors)
    return float(np.linalg.norm(A)) / scale if A.size else 0.0


def environment_checks(tracker: CheckTracker, env: EnvironmentTerms, k: int, t: float) -> None:
    """Reciprocity (9), (19), ranks and B_E > 0 at one sample."""
    T_K, T_D = env.T[:, :k], env.T[:, k:]
    if env.Y_R.size:
        tracker.update("reciprocity_T_YR", _rel(env.T.T @ env.Y_R, env.T, env.Y_R), t)
        tracker.update("sigma_min_YR", _sigma_min(env.Y_R), t)
    if env.Y_A.size:
        if k:
            tracker.update("reciprocity_TK_YA", _rel(T_K.T @ env.Y_A, T_K, env.Y_A), t)
        tracker.update("sigma_min_TD_YA", _sigma_min(T_D.T @ env.Y_A), t)
        eig = float(np.linalg.eigvalsh(0.5 * (env.B_E + env.B_E.T)).min())
        tracker.update("BE_min_eigenvalue", eig, t)
        if env.Y_R.size:
            Y = np.column_stack((env.Y_A / np.linalg.norm(env.Y_A),
                                 env.Y_R / np.linalg.norm(env.Y_R)))
            tracker.update("sigma_min_Y", _sigma_min(Y), t)
    if env.T.size:
        tracker.update("sigma_min_T", _sigma_min(env.T), t)


def _check_along_task(system: ContactSystem, profiles: TaskProfiles, tracker: CheckTracker,
                      q0: Array) -> None:
    env_model = system.environment
    k = env_model.k
    constraints = ContactConstraints(system.task.checks.constraints, env_model)
    stride = max(1, profiles.samples // ROBOT_PATH_POINTS)
    q = q0.copy()
    robot = system.robot
    for i, ref in enumerate(reference_trajectory(profiles, env_model)):
        env = env_model.terms(ref.s, ref.sdot)
        environment_checks(tracker, env, k, ref.t)
        both = [j for j, m in enumerate(profiles.modes) if m == "both"]
        for j in both:
            mismatch = abs(ref.lambda_A[j] - ref.lambda_A_profile[j])
            tracker.update("mode_mismatch", mismatch, ref.t,
                           f"{env_model.names_D[j]} (λ from (36) {ref.lambda_A[j]:.6g}, "
                           f"profile {ref.lambda_A_profile[j]:.6g})")
        for name, margin in zip(constraints.names, constraints.margins(
                ref.s, ref.sdot, ref.lambda_A, ref.lambda_R), strict=True):
            tracker.update(name, float(margin), ref.t)
        if i % stride == 0 or i == profiles.samples - 1:
            ik = robot.inverse_kinematics(system.environment_pose(ref.s), q)
            q = ik.q
            tracker.update("path_ik_residual", ik.residual, ref.t)
            margins = np.minimum(q - robot.lower, robot.upper - q)
            worst = int(np.argmin(margins))
            tracker.update("joint_limit_margin", float(margins[worst]), ref.t,
                           f"joint {robot.joint_names[worst]}")
            rt = robot.terms(q, np.zeros(robot.n))
            tracker.update("sigma_min_J", _sigma_min(rt.J), ref.t)
            c = coupled_terms(rt, env, k)
            jam = jamming(rt, env, c)
            if env.Y_R.size:
                tracker.update("sigma_min_JtYR", jam.sigma_min_JtYR, ref.t)
            tracker.update("cond_Q", jam.cond_Q, ref.t)


def validate_task(source: str | Path | Task, *, max_steps: int = MAX_STEPS) -> ValidationReport:
    """Validate a task file (or an already loaded :class:`Task`); see the module docstring.

    A task of more than ``max_steps`` samples is refused (exit 2), as compile would.
    """
    start = time.perf_counter()
    task = source if isinstance(source, Task) else load_task(Path(source))
    system = build_system(task)
    env_model = system.environment
    profiles = task_profiles(task, env_model)
    require_work(profiles, 1, max_steps, task.task.timing_location)
    tolerances = check_tolerances(task.checks.tolerances, task.checks.tolerance_locations,
                                  [c.name for c in task.checks.constraints])
    tracker = CheckTracker(tolerances)
    init = system.initial_state()
    tracker.update("ik_residual", init.ik_residual, 0.0,
                   f"seed {np.round(init.seed, 4).tolist()}, {init.ik_iterations} iterations")
    terms = system.terms(init.q, init.qdot, init.s, init.sdot)
    rt, et = terms.robot, terms.env
    tracker.update("initial_velocity_residual", init.velocity_residual, 0.0)
    tracker.update("coupling_residual", system.coupling_residual(rt, et), 0.0)
    jam = jamming(rt, et, terms.coupled)
    environment_checks(tracker, et, env_model.k, 0.0)
    ratio = damping_sample_ratio(rt.B, system, profiles.rate)
    tracker.update("damping_sample_ratio", ratio, 0.0,
                   DAMPING_HINT if ratio > tracker.tolerances["damping_sample_ratio"] else "")
    try:
        if init.converged:
            _check_along_task(system, profiles, tracker, init.q)
        else:
            for ref in reference_trajectory(profiles, env_model):
                environment_checks(tracker, env_model.terms(ref.s, ref.sdot), env_model.k, ref.t)
        tracker.update("environment_solvable", 1.0, None)
    except SingularEnvironmentError as e:
        tracker.update("environment_solvable", 0.0, e.time, e.detail)
    return ValidationReport(
        task=task.name, path=str(task.path), n=system.robot.n, k=env_model.k, d=env_model.d,
        e=env_model.e, h=rank_J_T(rt, et), coordinates=env_model.names,
        active=env_model.active_names, reaction=env_model.reaction_names,
        modes=dict(zip(env_model.names_D, profiles.modes, strict=True)),
        duration=profiles.duration, rate=profiles.rate, samples=profiles.samples,
        q0=init.q, s0=init.s, T=et.T, Y_R=et.Y_R, Y_A=et.Y_A,
        singular_values_J=np.asarray(np.linalg.svd(rt.J, compute_uv=False), dtype=np.float64),
        sigma_min_JtYR=jam.sigma_min_JtYR, cond_Q=jam.cond_Q, ik_residual=init.ik_residual,
        checks=tracker.results(), elapsed=time.perf_counter() - start,
    )
