"""Inverse kinematics k(q) = target of the contact frame C (docs/model.md#initial-state).

Pinocchio-style functions of ``(model, data, frame_id)``, the joint limits read from the
model's ``lowerPositionLimit``/``upperPositionLimit``:

- :func:`levenberg_marquardt`: damped least squares on the log-SE(3) error within the limits,
  from one start (the local solver).
- :func:`gauss_newton`: undamped least-norm steps, to polish a solution.
- :func:`multi_start`: the initial configuration q₀: the seed first, then (only if it fails)
  the mid-range and :data:`HALTON_STARTS` Halton points; the converged solution closest to the
  seed wins; revolute angles wrapped by 2π nearest the mid-range. When nothing converges,
  :class:`IKReport` says how far off the closest reachable pose is and which joints sit on
  their limits.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

__all__ = [
    "CLOSEST_ITERATIONS",
    "HALTON_STARTS",
    "START_ITERATIONS",
    "IKReport",
    "IKResult",
    "JointAtLimit",
    "gauss_newton",
    "halton",
    "levenberg_marquardt",
    "multi_start",
    "pose_error",
    "revolute_joints",
    "starts",
    "wrap_revolute",
]

Array = NDArray[np.float64]

HALTON_STARTS = 16
"""Halton points tried after the seed and the mid-range, when the seed does not converge."""
START_ITERATIONS = 60
"""Iterations allowed from each start after the seed (nine in ten converging starts of the
built-in arms need fewer than 25; the seed is allowed 500)."""
CLOSEST_ITERATIONS = 200
"""Iterations of the search for the closest reachable pose."""
# Weight of the position error against the orientation error [rad/m] in the search for the
# closest reachable pose: the orientation first, so the environment moved by the position
# error is reached (1 m of position weighs as 0.1 rad).
_POSITION_WEIGHT = 0.1
_AT_LIMIT = 1e-9  # a joint this close to a limit sits on it [rad, m]
_LOCAL = pin.ReferenceFrame.LOCAL
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True, slots=True)
class IKResult:
    """Outcome of :func:`levenberg_marquardt` from one start.

    Attributes:
        q: final configuration, within the joint limits [rad, m].
        residual: ‖log₆(k(q)⁻¹ target)‖ at ``q`` [mixed: m and rad].
        iterations: damped least-squares iterations performed.
        converged: whether ``residual`` reached the tolerance.
    """

    q: Array
    residual: float
    iterations: int
    converged: bool


@dataclass(frozen=True, slots=True)
class JointAtLimit:
    """A joint of the reported configuration that sits on a position limit."""

    name: str
    value: float  # [rad, m]
    limit: str  # "lower" or "upper"

    def to_dict(self) -> dict[str, object]:
        """JSON-ready."""
        return {"name": self.name, "value": self.value, "limit": self.limit}

    def __str__(self) -> str:
        return f"{self.name} = {self.value:.4f} ({self.limit} limit)"


@dataclass(frozen=True)
class IKReport:
    """The initial configuration :func:`multi_start` found, and how.

    Attributes:
        q: the solution, or the closest reachable configuration if none converged [rad, m].
        residual: ‖log₆(k(q)⁻¹ target)‖ at ``q`` [mixed: m and rad].
        iterations: Levenberg–Marquardt iterations over every start.
        converged: whether a start reached the target.
        seed: the user's seed, clipped into the limits [rad, m].
        start: the start that gave ``q``: "seed", "mid-range" or "halton k"; "closest"
            when none converged.
        start_q: that start [rad, m].
        attempts: starts tried.
        position_error: ‖p(q) − p_target‖ [m].
        orientation_error: angle of R(q)ᵀ R_target [rad].
        error_direction: unit vector from the target's position toward p(q), in W.
        joints_at_limits: the joints of ``q`` on a limit.
        pose: k(q), the closest reachable pose when none converged.
    """

    q: Array
    residual: float
    iterations: int
    converged: bool
    seed: Array
    start: str
    start_q: Array
    attempts: int
    position_error: float
    orientation_error: float
    error_direction: Array
    joints_at_limits: tuple[JointAtLimit, ...]
    pose: pin.SE3

    @property
    def suggested_seed(self) -> list[float] | None:
        """``q`` rounded for ``robot.seed`` when a start other than the seed solved it."""
        if not self.converged or self.start == "seed":
            return None
        return [round(float(x), 4) for x in self.q]

    @property
    def hint(self) -> str:
        """What to change: the robot.seed to give, or where to move the environment."""
        if self.converged:
            seed = self.suggested_seed
            return "" if seed is None else f"give robot.seed: {seed}"
        if self.position_error > 1e-4:
            u = ", ".join(f"{x:.3f}" for x in self.error_direction)
            return (f"move the environment about {self.position_error:.3g} m toward [{u}] "
                    "(or the robot base as far the opposite way)")
        return (f"the position is reached but not the orientation "
                f"({self.orientation_error:.3g} rad off): rotate the environment's pose, or "
                "change robot.tool or robot.base")

    def summary(self) -> str:
        """One paragraph: how q₀ was found, or why not (validate's and the errors' text)."""
        seed = _round(self.seed)
        if self.converged and self.start == "seed":
            return f"converged from the seed {seed} in {self.iterations} iterations"
        if self.converged:
            return (f"the seed {seed} did not converge; {self.start} of {self.attempts - 1} "
                    f"other starts did ({self.iterations} iterations in all): {self.hint}")
        xyz = _round(self.pose.translation)
        rpy = _round(pin.rpy.matrixToRpy(self.pose.rotation))
        limits = ", ".join(str(j) for j in self.joints_at_limits) or "none"
        return (f"no start reached the pose (the seed {seed}, then {self.attempts - 1} "
                f"others): residual {self.residual:.3g}; the closest reachable pose is "
                f"{self.position_error:.4g} m and {self.orientation_error:.3g} rad off, at xyz "
                f"{xyz} m, rpy {rpy} rad (world frame); joints at their limits: {limits}; "
                f"{self.hint}")

    def to_dict(self) -> dict[str, object]:
        """JSON-ready (validate's ``ik``)."""
        return {
            "residual": self.residual, "converged": self.converged,
            "iterations": self.iterations, "attempts": self.attempts,
            "position_error_m": self.position_error,
            "orientation_error_rad": self.orientation_error,
            "joints_at_limits": [j.to_dict() for j in self.joints_at_limits],
            "closest_pose": {"xyz": self.pose.translation.tolist(),
                             "rpy": pin.rpy.matrixToRpy(self.pose.rotation).tolist()},
            "hint": self.hint, "start": self.start, "seed": self.seed.tolist(),
            "seed_used": self.start_q.tolist(), "suggested_seed": self.suggested_seed,
        }


def _round(x: Array) -> list[float]:
    return [round(float(v), 4) for v in x]


# ---------------------------------------------------------------------------- local solvers


def pose_error(model: pin.Model, data: pin.Data, frame_id: int, q: Array,
               target: pin.SE3) -> tuple[Array, pin.SE3]:
    """(log₆(k(q)⁻¹ target) in C's local frame, k(q)⁻¹ target)."""
    pin.forwardKinematics(model, data, q)
    current = pin.updateFramePlacement(model, data, frame_id)
    error_pose = current.actInv(target)  # k(q)⁻¹ target
    return pin.log6(error_pose).vector, error_pose


def _dls_step(Je: Array, JJt: Array, error: Array, lam: float, at_lower: NDArray[np.bool_],
              at_upper: NDArray[np.bool_], eye6: Array) -> Array | None:
    """Damped least-squares step, with joints that sit on a limit and would leave it frozen
    (``JJt`` = Je Jeᵀ, the same for every damping tried)."""
    free = np.ones(Je.shape[1], dtype=bool)
    limited = bool(at_lower.any() or at_upper.any())
    step = np.zeros(Je.shape[1])
    Jf, A = Je, JJt
    for _ in range(Je.shape[1]):
        scale = max(float(A.trace()) / 6.0, 1e-12)
        try:
            step = -Jf.T @ np.linalg.solve(A + (lam * scale) * eye6, error)
        except np.linalg.LinAlgError:
            return None
        if not np.isfinite(step).all():
            return None
        if not limited:
            break
        blocked = free & ((at_lower & (step < 0.0)) | (at_upper & (step > 0.0)))
        if not blocked.any():
            break
        free &= ~blocked
        Jf = Je * free
        A = Jf @ Jf.T
    return step


# An error function: q → (e(q), what its Jacobian needs); a Jacobian: (q, that) → de/dq.
_Error = Callable[[Array], tuple[Array, pin.SE3]]
_Jacobian = Callable[[Array, pin.SE3], Array]


def _minimize(model: pin.Model, q: Array, error_of: _Error, jacobian_of: _Jacobian,
              tol: float, max_iter: int) -> IKResult:
    """Levenberg–Marquardt on ‖e(q)‖, adaptive damping, steps clipped into the limits and
    accepted only if they reduce ‖e‖."""
    lower, upper = model.lowerPositionLimit, model.upperPositionLimit
    error, aux = error_of(q)
    residual = float(np.linalg.norm(error))
    eye6 = np.eye(6)
    lam = 1e-3
    iterations = 0
    while residual > tol and iterations < max_iter:
        Je = jacobian_of(q, aux)
        JJt = Je @ Je.T
        at_lower = q <= lower
        at_upper = q >= upper
        improved = False
        while iterations < max_iter:
            iterations += 1
            step = _dls_step(Je, JJt, error, lam, at_lower, at_upper, eye6)
            if step is not None:
                q_new = np.clip(q + step, lower, upper)
                error_new, aux_new = error_of(q_new)
                residual_new = float(np.linalg.norm(error_new))
                if residual_new < residual:
                    q, error, aux, residual = q_new, error_new, aux_new, residual_new
                    lam = max(lam / 10.0, 1e-14)
                    improved = True
                    break
            lam *= 10.0
            if lam > 1e8:
                break
        if not improved:
            break  # stalled: the target is out of reach (or a strict local minimum)
    return IKResult(q=q.copy(), residual=residual, iterations=iterations,
                    converged=bool(residual <= tol) and math.isfinite(residual))


def levenberg_marquardt(model: pin.Model, data: pin.Data, frame_id: int, target: pin.SE3,
                        q0: Array, *, tol: float = 1e-12, max_iter: int = 500) -> IKResult:
    """Solve k(q) = target from ``q0`` (clipped into the limits) by damped least squares.

    e(q) = log₆(k(q)⁻¹ target) (in C's local frame), de/dq = −Jlog₆(e⁻¹) J_local. Never raises
    on an unreachable target: the result says ``converged=False`` and gives the residual.
    """
    def error_of(q: Array) -> tuple[Array, pin.SE3]:
        return pose_error(model, data, frame_id, q, target)

    def jacobian_of(q: Array, error_pose: pin.SE3) -> Array:
        pin.computeJointJacobians(model, data, q)
        J_local = pin.getFrameJacobian(model, data, frame_id, _LOCAL)
        return -pin.Jlog6(error_pose.inverse()) @ J_local  # de/dq

    q = np.clip(q0, model.lowerPositionLimit, model.upperPositionLimit)
    return _minimize(model, q, error_of, jacobian_of, tol, max_iter)


def _closest_reachable(model: pin.Model, data: pin.Data, frame_id: int, target: pin.SE3,
                       q0: Array, max_iter: int) -> Array:
    """The configuration nearest ``target`` from ``q0``, the orientation first: minimizes
    ‖(w (p(q) − p_target), log₃(R(q)ᵀ R_target))‖ with w = _POSITION_WEIGHT [rad/m]."""
    def error_of(q: Array) -> tuple[Array, pin.SE3]:
        pin.forwardKinematics(model, data, q)
        current = pin.updateFramePlacement(model, data, frame_id)
        rotation = current.rotation.T @ target.rotation
        return np.concatenate((
            _POSITION_WEIGHT * (current.translation - target.translation),
            pin.log3(rotation))), pin.SE3(rotation, np.zeros(3))

    def jacobian_of(q: Array, error: pin.SE3) -> Array:
        pin.computeJointJacobians(model, data, q)
        J_world = pin.getFrameJacobian(model, data, frame_id, _LWA)
        J_local = pin.getFrameJacobian(model, data, frame_id, _LOCAL)
        return np.vstack((_POSITION_WEIGHT * J_world[:3],
                          -pin.Jlog3(error.rotation.T) @ J_local[3:]))

    return _minimize(model, q0.copy(), error_of, jacobian_of, 0.0, max_iter).q


def gauss_newton(model: pin.Model, data: pin.Data, frame_id: int, q: Array, target: pin.SE3,
                 *, tol: float = 1e-13, max_iter: int = 6) -> tuple[Array, float]:
    """The configuration nearest to q with k(q) = target, by Gauss–Newton (least norm).

    Returns (q, residual ‖log₆(k(q)⁻¹ target)‖); the limits are not enforced.
    """
    q = q.copy()
    error, error_pose = pose_error(model, data, frame_id, q, target)
    residual = float(np.linalg.norm(error))
    for _ in range(max_iter):
        if residual <= tol:
            break
        pin.computeJointJacobians(model, data, q)
        Je = -pin.Jlog6(error_pose.inverse()) @ pin.getFrameJacobian(model, data, frame_id,
                                                                     _LOCAL)
        step, *_ = np.linalg.lstsq(Je, -error, rcond=None)
        q += step
        error, error_pose = pose_error(model, data, frame_id, q, target)
        residual = float(np.linalg.norm(error))
    return q, residual


# ---------------------------------------------------------------------------- multi-start


def revolute_joints(model: pin.Model) -> NDArray[np.bool_]:
    """Which joints (in the order of q) are revolute (angles defined modulo 2π)."""
    return np.array([j.shortname().startswith(("JointModelR", "JointModelRevolute"))
                     for j in model.joints[1:]], dtype=bool)


def _mid_range(lower: Array, upper: Array) -> Array:
    """The middle of each joint's range; 0 clipped into it where a limit is infinite."""
    finite = np.isfinite(lower) & np.isfinite(upper)
    return np.where(finite, 0.5 * (np.where(finite, lower, 0.0) + np.where(finite, upper, 0.0)),
                    np.clip(0.0, lower, upper))


def wrap_revolute(q: Array, lower: Array, upper: Array, revolute: NDArray[np.bool_]) -> Array:
    """q with each revolute angle moved by a multiple of 2π to the value nearest the middle of
    its range that the limits allow (unchanged if within ±π of it) [rad, m]."""
    mid = _mid_range(lower, upper)
    turns = np.where(revolute, np.round((mid - q) / (2.0 * math.pi)), 0.0)
    wrapped = q + 2.0 * math.pi * turns
    inside = (wrapped >= lower) & (wrapped <= upper) & (np.abs(q - mid) > math.pi)
    return np.where(inside, wrapped, q)


def _primes(count: int) -> list[int]:
    """The first ``count`` primes."""
    primes: list[int] = []
    candidate = 2
    while len(primes) < count:
        if all(candidate % p for p in primes if p * p <= candidate):
            primes.append(candidate)
        candidate += 1
    return primes


def halton(count: int, dim: int) -> Array:
    """The first ``count`` points (from index 1) of the Halton sequence in [0, 1)^dim, one
    prime base per dimension."""
    points = np.zeros((count, dim))
    for j, base in enumerate(_primes(dim)):
        for i in range(count):
            k, f, x = i + 1, 1.0, 0.0
            while k:
                f /= base
                x += f * (k % base)
                k //= base
            points[i, j] = x
    return points


def starts(model: pin.Model, count: int = HALTON_STARTS) -> list[tuple[str, Array]]:
    """The starts after the seed: the mid-range, then ``count`` Halton points over the joint
    ranges (a revolute joint's within ±π of its mid-range, an infinite prismatic one's within
    ±1 m of it)."""
    lower, upper = model.lowerPositionLimit, model.upperPositionLimit
    mid = _mid_range(lower, upper)
    half = np.where(revolute_joints(model), math.pi, 1.0)
    lo = np.maximum(lower, mid - half)
    hi = np.minimum(upper, mid + half)
    points = lo + halton(count, len(mid)) * (hi - lo)
    return [("mid-range", mid)] + [(f"halton {k + 1}", p) for k, p in enumerate(points)]


def _polished(model: pin.Model, data: pin.Data, frame_id: int, target: pin.SE3,
              ik: IKResult) -> tuple[Array, float]:
    """A converged solution polished by Gauss–Newton, if that lowers the residual within the
    limits."""
    q, residual = ik.q, ik.residual
    polished, polished_residual = gauss_newton(model, data, frame_id, q, target, tol=1e-15)
    inside = np.all((polished >= model.lowerPositionLimit)
                    & (polished <= model.upperPositionLimit))
    if polished_residual < residual and inside:
        return polished, polished_residual
    return q, residual


def multi_start(model: pin.Model, data: pin.Data, frame_id: int, target: pin.SE3,
                seed: Array, *, count: int = HALTON_STARTS) -> IKReport:
    """q₀ with k(q₀) = target (docs/model.md#initial-state).

    Levenberg–Marquardt from the seed; only if it fails, from every one of :func:`starts`.
    Of the converged solutions (polished by Gauss–Newton, revolute angles wrapped) the one
    closest to the seed wins, the earlier start on a tie. If none converges, the report
    gives the closest reachable configuration from the best attempt (orientation first).
    Deterministic: the same input gives the same q₀.
    """
    lower, upper = model.lowerPositionLimit, model.upperPositionLimit
    revolute = revolute_joints(model)
    seed = np.clip(np.asarray(seed, dtype=np.float64), lower, upper)
    tried: list[tuple[str, Array, IKResult]] = [("seed", seed, levenberg_marquardt(
        model, data, frame_id, target, seed))]
    if not tried[0][2].converged:
        tried += [(name, q0, levenberg_marquardt(model, data, frame_id, target, q0,
                                                 max_iter=START_ITERATIONS))
                  for name, q0 in starts(model, count)]
    iterations = sum(ik.iterations for _, _, ik in tried)
    best: tuple[float, str, Array, Array, float] | None = None
    for name, q0, ik in tried:
        if not ik.converged:
            continue
        q, residual = _polished(model, data, frame_id, target, ik)
        q = wrap_revolute(q, lower, upper, revolute)
        distance = float(np.linalg.norm(q - seed))
        if best is None or distance < best[0]:
            best = (distance, name, q0, q, residual)
    if best is not None:
        _, start, start_q, q, residual = best
        converged = True
    else:
        closest = min(tried, key=lambda t: t[2].residual)
        q = wrap_revolute(_closest_reachable(model, data, frame_id, target, closest[2].q,
                                                 CLOSEST_ITERATIONS),
                          lower, upper, revolute)
        residual = float(np.linalg.norm(pose_error(model, data, frame_id, q, target)[0]))
        start, start_q, converged = "closest", closest[1], False
    pin.forwardKinematics(model, data, q)
    pose = pin.updateFramePlacement(model, data, frame_id).copy()
    offset = pose.translation - target.translation
    distance = float(np.linalg.norm(offset))
    names = list(model.names)[1:]
    at_limits = tuple(
        JointAtLimit(names[i], float(q[i]), "lower" if q[i] - lower[i] <= _AT_LIMIT else "upper")
        for i in np.flatnonzero((q - lower <= _AT_LIMIT) | (upper - q <= _AT_LIMIT)))
    return IKReport(
        q=q, residual=residual, iterations=iterations, converged=converged, seed=seed,
        start=start, start_q=np.array(start_q, dtype=np.float64), attempts=len(tried),
        position_error=distance,
        orientation_error=float(np.linalg.norm(pin.log3(pose.rotation.T @ target.rotation))),
        error_direction=offset / distance if distance > 0.0 else np.zeros(3),
        joints_at_limits=at_limits, pose=pose)
