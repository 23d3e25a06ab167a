"""The task's desired trajectory in (s, λ) (paper §IV, docs/model.md#desired-trajectories).

Each kinematic coordinate follows its motion profile (default: hold), each reaction
component its force profile (default 0). Each dynamic coordinate i is driven by motion (its
s_D profile) or by force (the profile of its active component λ_A,i); the environment's
dynamics (14b), T_DᵀY_A λ_A − B_E s̈_D = n_E, gives the d quantities left (35)–(36), so the
whole desired trajectory follows from the environment alone: force-driven coordinates are
integrated (RK4 at the task rate).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybridtask.errors import Location, SingularEnvironmentError, TaskFileError
from hybridtask.limits import MAX_STEPS
from hybridtask.model.environment import EnvironmentModel, EnvironmentTerms
from hybridtask.run.profiles import Profile, constant_profile, shape_profile
from hybridtask.taskfile.spec import Task

__all__ = [
    "MAX_STEPS",
    "ReferenceSample",
    "TaskProfiles",
    "reference_trajectory",
    "require_work",
    "retimed",
    "solve_environment_mix",
    "task_profiles",
]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class TaskProfiles:
    """Every profile of the task and the mode of each dynamic coordinate."""

    motion: dict[str, Profile]  # every coordinate with a motion profile (s_K always)
    force: dict[str, Profile]  # active components in force mode and every reaction component
    modes: tuple[str, ...]  # per dynamic coordinate: "motion" | "force" | "both"
    duration: float  # [s]
    rate: float  # [Hz]

    @property
    def motion_mask(self) -> NDArray[np.bool_]:
        """True for dynamic coordinates driven by motion (including "both")."""
        return np.array([m != "force" for m in self.modes], dtype=bool)

    @property
    def samples(self) -> int:
        """Number of samples of the task at its rate, t = 0 … duration."""
        return round(self.duration * self.rate) + 1


class ReferenceSample(NamedTuple):
    """The desired state and forces at one sample."""

    t: float
    s: Array
    sdot: Array
    sddot: Array
    lambda_A: Array  # from the profile (force mode) or from (36) (motion mode)
    lambda_R: Array
    lambda_A_profile: Array  # the force profile where given (NaN where not)
    sddot_hold: Array  # (ṡ(t + h) − ṡ(t)) / h: the acceleration to hold over [t, t + h]


def task_profiles(task: Task, env: EnvironmentModel) -> TaskProfiles:
    """Shape every profile and decide the mode of each dynamic coordinate
    (docs/model.md#desired-trajectories)."""
    section = task.task
    params = task.parameters
    motion: dict[str, Profile] = {}
    for i, name in enumerate(env.names):
        spec = section.motion.get(name)
        motion[name] = (constant_profile(name, float(env.s0[i])) if spec is None else
                        shape_profile(spec, params, smooth=True, initial=float(env.s0[i])))
    force: dict[str, Profile] = {}
    modes = []
    for name_D, name_A in zip(env.names_D, env.active_names, strict=True):
        has_motion, has_force = name_D in section.motion, name_A in section.force
        if not (has_motion or has_force):
            raise TaskFileError(section.location, f"dynamic coordinate '{name_D}' is driven by "
                                f"neither motion nor force: give task.motion.{name_D} or "
                                f"task.force.{name_A}")
        if not has_motion:
            del motion[name_D]
        modes.append("both" if has_motion and has_force else
                     "motion" if has_motion else "force")
        if has_force:
            force[name_A] = shape_profile(section.force[name_A], params, smooth=False)
    for name in env.reaction_names:
        spec = section.force.get(name)
        force[name] = (constant_profile(name, 0.0) if spec is None else
                       shape_profile(spec, params, smooth=False))
    longest = max([p.duration for p in (*motion.values(), *force.values())], default=0.0)
    duration = section.duration if section.duration is not None else longest
    if duration < longest - 1e-9:
        raise TaskFileError(section.location, f"task.duration is {duration:g} s but a profile "
                            f"lasts {longest:g} s")
    if duration <= 0:
        raise TaskFileError(section.location, "the task has zero duration: give task.duration "
                            "or a profile that moves")
    return TaskProfiles(motion, force, tuple(modes), float(duration), float(section.rate))


def retimed(profiles: TaskProfiles, *, rate: float | None = None,
            duration: float | None = None) -> TaskProfiles:
    """The profiles sampled at another ``rate`` [Hz] or over another ``duration`` [s]."""
    for option, value in (("--rate", rate), ("--duration", duration)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise TaskFileError(None, f"{option} must be a positive finite number, got {value}")
    return dataclasses.replace(profiles, rate=profiles.rate if rate is None else float(rate),
                               duration=profiles.duration if duration is None else
                               float(duration))


def require_work(profiles: TaskProfiles, substeps: int, max_steps: int,
                 location: Location | None) -> None:
    """Refuse a run of more than ``max_steps`` integration steps (samples × ``substeps``);
    ``location`` is the task's timing, or None where a command's option set it."""
    steps = (profiles.duration * profiles.rate + 1) * substeps
    if steps <= max_steps:
        return
    per = f" × {substeps} substeps" if substeps > 1 else ""
    raise TaskFileError(location, f"the run would take {steps:.4g} integration steps "
                        f"({profiles.duration:g} s at {profiles.rate:g} Hz{per}); the limit is "
                        f"{max_steps:,}: lower the rate, the duration or the substeps, or raise "
                        "the limit with --max-steps (max_steps= in Python)")


def solve_environment_mix(
    env: EnvironmentTerms, k: int, motion_mask: NDArray[np.bool_], sddot_D: ArrayLike,
    lambda_A: ArrayLike,
) -> tuple[Array, Array]:
    """Complete (λ_A, s̈_D) from (14b): known s̈_D where motion, known λ_A where force.

    Solves (T_DᵀY_A) λ_A − B_E s̈_D = n_E for the d unknowns; returns (λ_A, s̈_D).
    """
    lam = np.array(lambda_A, dtype=float)
    acc = np.array(sddot_D, dtype=float)
    d = len(motion_mask)
    if d == 0:
        return lam, acc
    A = env.T[:, k:].T @ env.Y_A
    M, F = motion_mask, ~motion_mask
    lhs = np.column_stack((A[:, M], -env.B_E[:, F]))
    rhs = env.n_E - A[:, F] @ lam[F] + env.B_E[:, M] @ acc[M]
    sv = np.linalg.svd(lhs, compute_uv=False)
    if not sv[-1] > 1e-12 * max(sv[0], 1e-300):
        raise SingularEnvironmentError(
            f"[T_DᵀY_A (motion columns), −B_E (force columns)] is singular (σ = "
            f"{np.array2string(sv, precision=3)}): the active directions do no work on s_D "
            "(T_DᵀY_A singular) or B_E is not positive definite")
    z = np.linalg.solve(lhs, rhs)
    n_m = int(M.sum())
    lam[M] = z[:n_m]
    acc[F] = z[n_m:]
    return lam, acc


def reference_trajectory(
    profiles: TaskProfiles, env: EnvironmentModel, *, rate: float | None = None,
    forces: bool = True,
) -> Iterator[ReferenceSample]:
    """The desired trajectory at every sample; force-driven s_D integrated by RK4.

    With ``forces=False`` and no force-driven coordinate, λ_A of motion-driven coordinates
    (36) is not computed (NaN): the environment is then not evaluated at all.
    """
    rate = profiles.rate if rate is None else rate
    h = 1.0 / rate
    n = round(profiles.duration * rate) + 1
    k, _d = env.k, env.d
    M = profiles.motion_mask
    free = np.concatenate((np.zeros(k, dtype=bool), ~M))  # force-driven coordinates in s
    s = env.s0.copy()
    sd = env.sdot0.copy()

    evaluate = forces or bool(free.any())
    motion_names = [(i, profiles.motion[name]) for i, name in enumerate(env.names)
                    if name in profiles.motion]

    def prescribed(t: float) -> tuple[Array, Array, Array, Array, Array]:
        ps, pv, pa = np.zeros(env.e), np.zeros(env.e), np.zeros(env.e)
        for i, profile in motion_names:
            x = profile.at(t)
            ps[i], pv[i], pa[i] = x.value, x.rate, x.acceleration
        lam_A = np.array([profiles.force[a].at(t).value if a in profiles.force else np.nan
                          for a in env.active_names])
        lam_R = np.array([profiles.force[r].at(t).value for r in env.reaction_names])
        return ps, pv, pa, lam_A, lam_R

    def velocities(t: float) -> Array:
        v = np.zeros(env.e)
        for i, profile in motion_names:
            v[i] = profile.at(t).rate
        return v

    def accelerations(t: float, s_free: Array, sd_free: Array) -> tuple[Array, ...]:
        ps, pv, pa, lam_A, lam_R = prescribed(t)
        ss, ssd = ps.copy(), pv.copy()
        ss[free], ssd[free] = s_free, sd_free
        if not evaluate:
            return ss, ssd, pa, np.full(env.d, np.nan), lam_R, lam_A
        terms = env.terms(ss, ssd)
        lam, acc_D = solve_environment_mix(terms, k, M, pa[k:], np.nan_to_num(lam_A))
        acc = pa.copy()
        acc[k:] = acc_D
        return ss, ssd, acc, lam, lam_R, lam_A

    # With the torque held over [t, t + h] (zero-order hold), the acceleration to command is
    # the interval's mean (ṡ(t + h) − ṡ(t)) / h, not s̈(t): commanding s̈(t) lags by h/2 and
    # costs a tracking error ~ jerk·h / (2 kp).
    for i in range(n):
        t = i * h
        try:
            ss, ssd, acc, lam, lam_R, lam_A = accelerations(t, s[free], sd[free])
        except SingularEnvironmentError as e:
            raise SingularEnvironmentError(e.detail, t) from None
        s, sd = ss, ssd
        hold = acc.copy()
        hold[~free] = (velocities(t + h)[~free] - ssd[~free]) / h
        yield ReferenceSample(t, s.copy(), sd.copy(), acc, lam, lam_R, lam_A, hold)
        if free.any():  # RK4 on the force-driven coordinates
            x0, v0 = s[free], sd[free]
            a1 = acc[free]
            a2 = accelerations(t + h / 2, x0 + h / 2 * v0, v0 + h / 2 * a1)[2][free]
            v2 = v0 + h / 2 * a1
            a3 = accelerations(t + h / 2, x0 + h / 2 * v2, v0 + h / 2 * a2)[2][free]
            v3 = v0 + h / 2 * a2
            v4 = v0 + h * a3
            a4 = accelerations(t + h, x0 + h * v3, v4)[2][free]
            s[free] = x0 + h / 6 * (v0 + 2 * v2 + 2 * v3 + v4)
            sd[free] = v0 + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
