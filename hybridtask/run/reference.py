"""The task's desired trajectory in (s, λ) (paper §IV, docs/model.md#desired-trajectories).

Each kinematic coordinate follows its motion profile (default: hold), each reaction
component its force profile (default 0). Each dynamic coordinate i is driven by motion (its
s_D profile) or by force (the profile of its active component λ_A,i); the environment's
dynamics (14b), T_DᵀY_A λ_A − B_E s̈_D = n_E, gives the d quantities left (35)–(36), so the
whole desired trajectory follows from the environment alone: force-driven coordinates are
integrated (RK4 at the task rate).

:func:`reference_blocks` computes it a block of samples at a time: the profiles on arrays,
the environment's terms, the mix (14b) and the RK4 in one compiled function per block;
:func:`reference_trajectory` hands it out a sample at a time.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import NamedTuple

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from hybridtask.errors import Location, SingularEnvironmentError, TaskFileError
from hybridtask.limits import MAX_STEPS
from hybridtask.model.buffered import BufferedFunction
from hybridtask.model.coupled_kernels import environment_mix
from hybridtask.model.environment import EnvironmentModel
from hybridtask.model.robot_terms import compiled_functions
from hybridtask.run.profiles import Profile, constant_profile, shape_profile
from hybridtask.taskfile.spec import Task

__all__ = [
    "MAX_STEPS",
    "ReferenceBlock",
    "ReferenceSample",
    "TaskProfiles",
    "reference_blocks",
    "reference_trajectory",
    "require_work",
    "retimed",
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


class ReferenceBlock(NamedTuple):
    """N consecutive samples of the desired trajectory: the fields of
    :class:`ReferenceSample`, one sample a row."""

    t: Array  # (N,) [s]
    s: Array  # (N, e)
    sdot: Array  # (N, e)
    sddot: Array  # (N, e)
    lambda_A: Array  # (N, d), NaN where not computed
    lambda_R: Array  # (N, 6−e)
    lambda_A_profile: Array  # (N, d), NaN where no force profile
    sddot_hold: Array  # (N, e)

    def sample(self, i: int) -> ReferenceSample:
        """The block's ``i``-th sample (views of its rows)."""
        return ReferenceSample(float(self.t[i]), self.s[i], self.sdot[i], self.sddot[i],
                               self.lambda_A[i], self.lambda_R[i], self.lambda_A_profile[i],
                               self.sddot_hold[i])


class _Prescribed(NamedTuple):
    """The profiles at M times: s, ṡ, s̈ of coordinates with a motion profile (0 elsewhere),
    λ_A where a force profile is given (NaN elsewhere), λ_R."""

    s: Array  # (M, e)
    sdot: Array
    sddot: Array
    lambda_A: Array  # (M, d)
    lambda_R: Array  # (M, 6−e)


def _prescribed(profiles: TaskProfiles, env: EnvironmentModel, times: Array) -> _Prescribed:
    """Every profile of the task at ``times`` [s]."""
    m = len(times)
    motion = np.zeros((3, m, env.e))
    for i, name in enumerate(env.names):
        if name in profiles.motion:
            motion[:, :, i] = profiles.motion[name].values(times).T
    lam_A = np.full((m, env.d), np.nan)
    for i, name in enumerate(env.active_names):
        if name in profiles.force:
            lam_A[:, i] = profiles.force[name].values(times)[:, 0]
    lam_R = np.zeros((m, len(env.reaction_names)))
    for i, name in enumerate(env.reaction_names):
        lam_R[:, i] = profiles.force[name].values(times)[:, 0]
    return _Prescribed(motion[0], motion[1], motion[2], lam_A, lam_R)


class _Stages(NamedTuple):
    """What the compiled block returns at each of N samples and each of its S evaluations
    of (14b) (S = 1, or the 4 stages of RK4): the state and the mix there."""

    s: Array  # (N, S, e)
    sdot: Array  # (N, S, e)
    lambda_A: Array  # (N, S, d)
    sddot_D: Array  # (N, S, d)
    lhs: Array  # (N, S, d, d), the matrix of the mix
    non_finite: Array  # (N, S), how many environment terms are NaN or inf


class _BlockKernel:
    """The desired trajectory's environment part over a block of N samples, compiled.

    One CasADi function evaluates the environment's terms and the mix (14b)
    (:func:`~hybridtask.model.coupled_kernels.environment_mix`, the law's) at every sample;
    with force-driven coordinates it also integrates them by RK4 (``mapaccum``) from the
    block's first state. h and the environment's parameters p are inputs: a task that
    differs in its numbers runs the same code.
    """

    def __init__(self, env: EnvironmentModel, motion_mask: NDArray[np.bool_], n: int) -> None:
        e, k, d = env.e, env.k, env.d
        self.e, self.d, self.n = e, d, n
        self.free = np.flatnonzero(np.concatenate((np.zeros(k, dtype=bool), ~motion_mask)))
        f = len(self.free)
        self.stages = 4 if f else 1
        sym = env.symbolic_terms()
        s, sd, p = env.s_symbol, env.sdot_symbol, env.p_symbol
        sdd_D, lam_in = ca.SX.sym("sddot_D", d), ca.SX.sym("lambda_A", d)
        T_D = sym.T[:, k:] if d else ca.SX(6, 0)
        lam, acc, lhs = environment_mix(T_D, sym.Y_A, sym.B_E, sym.n_E, motion_mask, sdd_D,
                                        lam_in)
        terms = [ca.vec(x) for x in sym[:8] if x.numel()]  # every field of EnvironmentTerms
        size = sum(int(x.numel()) for x in terms)
        non_finite = size - ca.sum1(ca.fabs(ca.vertcat(*terms)) < ca.inf)
        mix = ca.Function("reference_mix", [s, sd, sdd_D, lam_in, p],
                          [ca.vertcat(s, sd, lam, acc, ca.vec(lhs), non_finite)])
        per = 2 * e + 2 * d  # prescribed s, ṡ, s̈_D, λ_A at one time
        h = ca.SX.sym("h")
        if f:
            x, u = ca.SX.sym("x", 2 * f), ca.SX.sym("u", 3 * per)
            force_rows = [j for j in range(d) if not motion_mask[j]]

            def stage(j: int, xs: ca.SX, xv: ca.SX) -> tuple[ca.SX, ca.SX]:
                """(14b) at the j-th time (t, t + h/2, t + h) with s_free = xs, ṡ_free = xv."""
                v = u[j * per:(j + 1) * per]
                ss, ssd = ca.SX(v[:e]), ca.SX(v[e:2 * e])
                for i, c in enumerate(self.free):
                    ss[int(c)], ssd[int(c)] = xs[i], xv[i]
                out = mix(ss, ssd, v[2 * e:2 * e + d], v[2 * e + d:], p)
                a = out[2 * e + d:2 * e + 2 * d]
                return out, ca.vertcat(*[a[i] for i in force_rows])

            x0, v0 = x[:f], x[f:]
            o1, a1 = stage(0, x0, v0)
            o2, a2 = stage(1, x0 + h / 2 * v0, v0 + h / 2 * a1)
            v2 = v0 + h / 2 * a1
            o3, a3 = stage(1, x0 + h / 2 * v2, v0 + h / 2 * a2)
            v3 = v0 + h / 2 * a2
            v4 = v0 + h * a3
            o4, a4 = stage(2, x0 + h * v3, v4)
            x_new = ca.vertcat(x0 + h / 6 * (v0 + 2 * v2 + 2 * v3 + v4),
                               v0 + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4))
            step = ca.Function("reference_rk4", [x, u, h, p], [x_new, ca.vertcat(o1, o2, o3, o4)])
        # The profiles as _prescribed gives them, one time a row: at t, t + h/2, t + h (RK4)
        # or t, t + h (the mix at t only), n rows each.
        m = (3 if f else 2) * n
        X0, H, P = ca.MX.sym("x0", 2 * f), ca.MX.sym("h"), ca.MX.sym("p", int(p.numel()))
        given = [ca.MX.sym(name, m, size) for name, size in (("s", e), ("sdot", e),
                                                              ("sddot_D", d), ("lambda_A", d))]
        U = ca.vertcat(*[ca.vertcat(*[g[j * n:(j + 1) * n, :].T for g in given])
                         for j in range(3 if f else 1)])  # one sample a column
        if f:
            X, Y = step.mapaccum("reference_rk4_block", n)(X0, U, ca.repmat(H, 1, n),
                                                          ca.repmat(P, 1, n))
            outputs = [ca.vec(X), ca.vec(Y)]
        else:
            Y = mix.map(n)(U[:e, :], U[e:2 * e, :], U[2 * e:2 * e + d, :], U[2 * e + d:, :],
                           ca.repmat(P, 1, n))
            outputs = [ca.vec(Y)]
        inputs = [X0, *[ca.vec(g) for g in given], H, P]
        fn = ca.Function(f"reference_block_{'rk4' if f else 'mix'}", [ca.vertcat(*inputs)],
                         [ca.densify(ca.vertcat(*outputs))])
        self._call = BufferedFunction(compiled_functions([fn])[0])
        self._rows = 2 * e + 2 * d + d * d + 1  # one evaluation of the mix

    def __call__(self, x0: Array, at: _Prescribed, h: float, p: Array) -> tuple[Array, _Stages]:
        """The state after each sample (N, 2f) and every stage's evaluation.

        ``at``: the profiles at t, t + h/2 (with RK4 only) and t + h, N times each.
        """
        e, d, n, f = self.e, self.d, self.n, len(self.free)
        res = self._call(x0, at.s, at.sdot, at.sddot[:, e - d:], np.nan_to_num(at.lambda_A),
                         (h,), p)
        X = res[:n * 2 * f].reshape((n, 2 * f))
        Y = res[n * 2 * f:].reshape((n, self.stages, self._rows))
        cuts = np.cumsum([e, e, d, d, d * d])
        s, sd, lam, acc, lhs, bad = np.split(Y, cuts, axis=2)
        lhs = lhs.reshape((n, self.stages, d, d)).swapaxes(2, 3)  # each matrix column-major
        return X, _Stages(s, sd, lam, acc, lhs, bad[:, :, 0])


#: samples the reference computes at a time, at least (see :func:`reference_blocks`)
CHUNK = 256

def _kernel(env: EnvironmentModel, motion_mask: NDArray[np.bool_], n: int) -> _BlockKernel:
    """The compiled block of ``env``'s expressions (built once per process, mode mix and block
    size: the numbers are inputs; :mod:`hybridtask.run.kernel_cache`)."""
    from hybridtask.run.kernel_cache import cached, environment_key

    key = ("reference", environment_key(env), motion_mask.tobytes(), n)
    return cached(key, lambda: _BlockKernel(env, motion_mask, n))[0]


def _singular_values(lhs: Array) -> Array:
    """The singular values of each d×d matrix of (…, d, d), descending (|x| for d = 1)."""
    if lhs.shape[-1] == 1:
        return np.abs(lhs[..., 0])
    return np.asarray(np.linalg.svd(lhs, compute_uv=False), dtype=float)


#: the mix (14b) is singular where σ_min ≤ this × σ_max
_SINGULAR = 1e-12


def _regular(lhs: Array) -> NDArray[np.bool_]:
    """Whether each d×d matrix of (N, d, d) is regular: σ_min > :data:`_SINGULAR` σ_max (False where
    not finite). For d = 2 in closed form, σ_max = (‖(a + d, c − b)‖ + ‖(a − d, c + b)‖)/2
    and σ_min = |det|/σ_max (no cancellation, unlike the difference of the two norms): an SVD
    per 2×2 matrix, four a sample with RK4, would cost more than the rest of the reference."""
    if lhs.shape[-1] == 2:
        a, b, c, d = lhs[:, 0, 0], lhs[:, 0, 1], lhs[:, 1, 0], lhs[:, 1, 1]
        largest = 0.5 * (np.hypot(a + d, c - b) + np.hypot(a - d, c + b))
        return np.asarray(np.abs(a * d - b * c) > _SINGULAR * np.maximum(largest, 1e-300)
                          * largest)
    sv = _singular_values(lhs)
    return np.asarray(sv[:, -1] > _SINGULAR * np.maximum(sv[:, 0], 1e-300))


def _first_failure(stages: _Stages, valid: int) -> tuple[int, int] | None:
    """(sample, stage) of the first evaluation, in the order of evaluation, where the
    environment's terms are not finite or the mix (14b) is singular; None if none."""
    bad = stages.non_finite[:valid] > 0
    if stages.lhs.shape[-1]:
        ok = ~bad
        bad[ok] = ~_regular(stages.lhs[:valid][ok])
    where = np.flatnonzero(bad.ravel())
    if not where.size:
        return None
    return divmod(int(where[0]), bad.shape[1])


def _raise_failure(env: EnvironmentModel, stages: _Stages, i: int, j: int, t: float) -> None:
    """The error of evaluation (i, j): the expression that is NaN/inf (from
    :meth:`EnvironmentModel.terms` there) or the singular mix, at time ``t`` [s]."""
    s, sd = stages.s[i, j], stages.sdot[i, j]
    env.terms(s, sd)  # raises NonFiniteError, blamed on the expression, if a term is not finite
    sv = _singular_values(stages.lhs[i, j][None])[0] if stages.non_finite[i, j] == 0 else None
    if sv is None or not np.all(np.isfinite(sv)):
        raise SingularEnvironmentError("the environment's terms are not finite at "
                                       f"{env.state_text(s, sd)}", t)
    raise SingularEnvironmentError(
        f"[T_DᵀY_A (motion columns), −B_E (force columns)] is singular (σ = "
        f"{np.array2string(sv, precision=3)}): the active directions do no work on s_D "
        "(T_DᵀY_A singular) or B_E is not positive definite", t)


def reference_blocks(
    profiles: TaskProfiles, env: EnvironmentModel, *, rate: float | None = None,
    forces: bool = True, block: int = 256,
) -> Iterator[ReferenceBlock]:
    """The desired trajectory, ``block`` samples at a time (the last block shorter).

    Force-driven s_D are integrated by RK4 at the task rate (compiled: one call computes
    :data:`CHUNK` samples or more, handed out ``block`` at a time).
    With ``forces=False`` and no force-driven coordinate, λ_A of motion-driven coordinates
    (36) is not computed (NaN): the environment is then not evaluated at all. A singular
    mix or a non-finite term stops the blocks after the last sample evaluated before it
    (SingularEnvironmentError with its time, or NonFiniteError).
    """
    rate = profiles.rate if rate is None else rate
    h = 1.0 / rate
    n = round(profiles.duration * rate) + 1
    k = env.k
    M = profiles.motion_mask
    free = np.concatenate((np.zeros(k, dtype=bool), ~M))  # force-driven coordinates in s
    rk4 = bool(free.any())
    # computed CHUNK samples or more at a time (a multiple of block): the per-call costs of
    # the profiles and of the compiled function are small against the samples'
    chunk = block * -(-CHUNK // block)
    kernel = _kernel(env, M, chunk) if forces or rk4 else None
    offsets = (0.0, h / 2, h) if rk4 else (0.0, h)  # the profiles' times in a sample
    x = np.concatenate((env.s0[free], env.sdot0[free]))
    # With the torque held over [t, t + h] (zero-order hold), the acceleration to command is
    # the interval's mean (ṡ(t + h) − ṡ(t)) / h, not s̈(t): commanding s̈(t) lags by h/2 and
    # costs a tracking error ~ jerk·h / (2 kp).
    for start in range(0, n, chunk):
        valid = min(chunk, n - start)
        m = valid if kernel is None else chunk  # the compiled function takes `chunk` samples
        t = np.arange(start, start + m, dtype=float) * h
        at = _prescribed(profiles, env, np.concatenate([t + o for o in offsets]))
        now = _Prescribed(*(a[:m] for a in at))
        acc = now.sddot.copy()
        if kernel is None:
            s, sd, lam, failure = now.s, now.sdot, np.full((m, env.d), np.nan), None
        else:
            X, stages = kernel(x, at, h, env.p_values)
            failure = _first_failure(stages, valid)
            s, sd = stages.s[:, 0], stages.sdot[:, 0]
            lam = stages.lambda_A[:, 0]
            acc[:, k:] = stages.sddot_D[:, 0]
            if rk4:
                x = X[valid - 1]
        hold = np.where(free, acc, (at.sdot[-m:] - sd) / h)
        keep = valid if failure is None else failure[0] + (failure[1] > 0)
        rows = (t, s, sd, acc, lam, now.lambda_R, now.lambda_A, hold)
        for i in range(0, keep, block):
            yield ReferenceBlock(*(r[i:min(i + block, keep)] for r in rows))
        if failure is not None:
            i, j = failure
            _raise_failure(env, stages, i, j, float(t[i] + (0.0, h / 2, h / 2, h)[j]))


def reference_trajectory(
    profiles: TaskProfiles, env: EnvironmentModel, *, rate: float | None = None,
    forces: bool = True,
) -> Iterator[ReferenceSample]:
    """The desired trajectory at every sample: :func:`reference_blocks`, a sample at a time."""
    for chunk in reference_blocks(profiles, env, rate=rate, forces=forces):
        # as chunk.sample(i) for each i, with the rows taken by zip (in C)
        yield from map(ReferenceSample._make, zip(chunk.t.tolist(), *chunk[1:], strict=True))
