"""The catalogue of checks (docs/model.md#checks): names, default tolerances, worst values
over a task.

A check is either an upper bound (the value must stay ≤ tolerance: residuals, mismatches,
cond(Q)) or a lower bound (the value must stay ≥ tolerance: σ_min, margins). Each check keeps
its worst value over the samples and the time of that worst value.
"""

from __future__ import annotations

import contextlib
import functools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybridtask.errors import Location, TaskFileError, UnknownNameError

if TYPE_CHECKING:
    from hybridtask.taskfile.spec import ChecksSpec

__all__ = [
    "CATALOGUE",
    "SPLIT_BY_UNIT",
    "CheckDefinition",
    "CheckResult",
    "CheckTracker",
    "check_tolerances",
    "checks_table",
    "conditioning",
    "conditioning_each",
    "coupling_residuals",
    "sigma_min_each",
]


@dataclass(frozen=True)
class CheckDefinition:
    """One check: ``bound`` is "max" (value ≤ tolerance) or "min" (value ≥ tolerance)."""

    name: str
    bound: str
    tolerance: float
    unit: str
    description: str


#: how a bound reads, in tables and in JSON: the value must stay ≤ (max) or ≥ (min) the tolerance
BOUND_SYMBOLS = {"max": "≤", "min": "≥"}


def _d(name: str, bound: str, tol: float, unit: str, text: str) -> tuple[str, CheckDefinition]:
    return name, CheckDefinition(name, bound, tol, unit, text)


CATALOGUE: dict[str, CheckDefinition] = dict([
    _d("ik_residual", "max", 1e-9, "m, rad",
       "‖log(k(q₀)⁻¹Γ(s₀))‖ of the initial inverse kinematics"),
    _d("initial_velocity_residual", "max", 1e-9, "m/s, rad/s", "‖J q̇₀ − T ṡ₀‖ (T ṡ₀ reachable)"),
    _d("coupling_residual", "max", 1e-9, "m, rad", "‖log(k(q)⁻¹Γ(s))‖ (11)"),
    _d("velocity_residual", "max", 1e-9, "m/s, rad/s", "‖J q̇ − T ṡ‖ (15)"),
    _d("reciprocity_T_YR", "max", 1e-9, "", "‖TᵀY_R‖ / (‖T‖‖Y_R‖), (9)"),
    _d("reciprocity_TK_YA", "max", 1e-9, "", "‖T_KᵀY_A‖ / (‖T_K‖‖Y_A‖), (19)"),
    _d("sigma_min_T", "min", 1e-6, "", "σ_min(T): Γ full rank (5)"),
    _d("sigma_min_YR", "min", 1e-6, "", "σ_min(Y_R): reaction basis full rank (8)"),
    _d("sigma_min_Y", "min", 1e-6, "", "σ_min of [Y_A Y_R] normalized: span Y_A ∩ span Y_R = {0}"),
    _d("sigma_min_TD_YA", "min", 1e-9, "", "σ_min(T_DᵀY_A): active forces do work (20)"),
    _d("BE_min_eigenvalue", "min", 1e-12, "kg or kg·m²", "smallest eigenvalue of B_E (10b)"),
    _d("environment_solvable", "min", 1.0, "", "(14b) solvable for the mix of modes (1 yes, 0 no)"),
    _d("damping_sample_ratio", "max", 0.5, "",
       "h·λ_max(B⁻¹D): the fastest joint-damping mode against the sample period (ZOH)"),
    _d("mode_mismatch", "max", 1e-6, "N or N·m", "|λ_A from (36) − λ_A profile| where both given"),
    _d("joint_limit_margin", "min", 1e-3, "rad or m",
       "distance to the nearest joint position limit (a solution clamped to a limit fails)"),
    _d("sigma_min_J", "min", 1e-3, "", "σ_min(J): the arm is not singular (33)"),
    _d("sigma_min_JtYR", "min", 1e-6, "", "σ_min(JᵀY_R): no jamming (Remark 7)"),
    _d("cond_Q", "max", 1e8, "", "condition number of Q (24b)"),
    _d("constraint", "min", -1e-9, "", "user contact constraint margin (≥ 0 satisfied)"),
    _d("compile_completed", "min", 1.0, "",
       "compile's loop reached the task's end (1) or stopped (0) (validate: at its path rate)"),
    _d("qp_solved", "min", 1.0, "", "the torque QP solved (1) or not (0), with its status"),
    _d("qp_equality_residual", "max", 1e-8, "m/s², rad/s²", "‖J B⁻¹ u − rhs‖ of (33)/(39)"),
    _d("torque_limit_ratio", "max", 1.0, "", "max |u_i| / effort limit_i"),
    _d("velocity_limit_ratio", "max", 1.0, "", "max |q̇_i| / velocity limit_i"),
    _d("s_tracking_rad", "max", 1e-6, "rad",
       "max |s − s_des| over the motion-driven coordinates in rad"),
    _d("s_tracking_m", "max", 1e-6, "m", "max |s − s_des| over the motion-driven coordinates in m"),
    _d("lambda_tracking_N", "max", 1e-6, "",
       "max |λ − λ_des| / max(1 N, max |λ_des|) over the driven λ in N (forces)"),
    _d("lambda_tracking_Nm", "max", 1e-6, "",
       "max |λ − λ_des| / max(1 N·m, max |λ_des|) over the driven λ in N·m (moments)"),
    _d("sim_s_tracking_rad", "max", 1e-3, "rad",
       "simulate: max |s − s_des| over the motion-driven coordinates in rad"),
    _d("sim_s_tracking_m", "max", 1e-3, "m",
       "simulate: max |s − s_des| over the motion-driven coordinates in m"),
    _d("sim_lambda_tracking_N", "max", 0.5, "N",
       "simulate: max |λ − λ_des| over the force-driven λ_A and the λ_R in N"),
    _d("sim_lambda_tracking_Nm", "max", 0.5, "N·m",
       "simulate: max |λ − λ_des| over the force-driven λ_A and the λ_R in N·m"),
    _d("energy_balance_robot", "max", 1e-6, "",
       "|∫uᵀq̇ − ΔE_robot − ∫q̇ᵀDq̇ − ∫vᵀF| / ∫|vᵀF| + ∫|uᵀq̇| (docs/model.md#energy-balance)"),
    _d("energy_balance_environment", "max", 1e-6, "",
       "|∫vᵀF − Δ(K_E + P_E) − ∫ṡ_Dᵀ(∂R_E/∂ṡ_D − extra)| / ∫|vᵀF| (docs/model.md#energy-balance)"),
])


def checks_table() -> str:
    """The catalogue as the Markdown table of docs/task-format.md#checks (a test keeps the
    document equal to it)."""
    rows = ["| check | bound | default tolerance | unit | what |", "|---|---|---|---|---|"]
    for name, c in CATALOGUE.items():
        shown = "constraint.NAME" if name == "constraint" else name
        text = c.description.replace("|", "\\|")
        unit = f"[{c.unit}]" if c.unit else "—"
        rows.append(f"| `{shown}` | {BOUND_SYMBOLS[c.bound]} | {c.tolerance:g} | "
                    f"{unit} | {text} |")
    return "\n".join(rows) + "\n"


@dataclass(frozen=True)
class CheckResult:
    """The outcome of one check over a task."""

    name: str
    bound: str
    value: float  # worst value over the samples
    tolerance: float
    passed: bool
    time: float | None  # time of the worst value [s] (None: not time-dependent)
    detail: str = ""
    first_failure: float | None = None  # first time the tolerance was violated [s]

    def to_dict(self) -> dict[str, object]:
        """JSON-ready (non-finite values as strings)."""
        def num(x: float | None) -> float | str | None:
            return x if x is None or math.isfinite(x) else str(x)
        return {"name": self.name, "bound": BOUND_SYMBOLS[self.bound], "value": num(self.value),
                "tolerance": num(self.tolerance), "passed": self.passed, "time": num(self.time),
                "first_failure": num(self.first_failure), "detail": self.detail}


#: checks split by unit (docs/task-format.md#units): the old name -> the new ones
SPLIT_BY_UNIT: dict[str, tuple[str, ...]] = {
    old: tuple(name for name in CATALOGUE if name.startswith(f"{old}_"))
    for old in ("s_tracking", "lambda_tracking", "sim_s_tracking", "sim_lambda_tracking")
}


def check_tolerances(
    overrides: Mapping[str, float], locations: Mapping[str, Location], constraint_names: list[str],
) -> dict[str, float]:
    """Default tolerances with the task file's overrides; unknown names are an error, and so
    are the names of the checks split by unit (:data:`SPLIT_BY_UNIT`)."""
    tolerances = {name: c.tolerance for name, c in CATALOGUE.items()}
    for name in constraint_names:
        tolerances[f"constraint.{name}"] = CATALOGUE["constraint"].tolerance
    for name, value in overrides.items():
        if name in SPLIT_BY_UNIT:
            raise TaskFileError(locations.get(name), f"the check '{name}' is split by unit: "
                                f"give the tolerance of {' or '.join(SPLIT_BY_UNIT[name])}")
        if name not in tolerances:
            raise UnknownNameError(locations.get(name), "check", name, tolerances)
        tolerances[name] = float(value)
    return tolerances


def task_tolerances(checks: ChecksSpec) -> dict[str, float]:
    """The tolerances of a task's checks section; ``torque_limits: false`` lifts the torque
    limit check."""
    tolerances = check_tolerances(checks.tolerances, checks.tolerance_locations,
                                  [c.name for c in checks.constraints])
    if not checks.torque_limits:
        tolerances["torque_limit_ratio"] = math.inf
    return tolerances


class CheckTracker:
    """Keeps the worst value (and its time) of each check over the samples."""

    def __init__(self, tolerances: Mapping[str, float]) -> None:
        self.tolerances = dict(tolerances)
        self._worst: dict[str, tuple[float, float | None, str]] = {}
        self._first_failure: dict[str, tuple[float | None, str]] = {}

    def _bound(self, name: str) -> str:
        return CATALOGUE[name.split(".")[0]].bound

    def _fails(self, name: str, value: float) -> bool:
        tol = self.tolerances[name]
        return math.isnan(value) or (value > tol if self._bound(name) == "max" else value < tol)

    def update(self, name: str, value: float, t: float | None = None,
               detail: str | Callable[[], str] = "") -> None:
        """Record ``value`` of check ``name`` at time ``t``; NaN counts as worst.

        ``detail`` may be a callable: it is only evaluated when the value is kept.
        """
        old = self._worst.get(name)
        worse = (old is None or math.isnan(value) or
                 (value > old[0] if self._bound(name) == "max" else value < old[0]))
        if old is not None and math.isnan(old[0]):
            worse = False
        first = name not in self._first_failure and self._fails(name, value)
        if (worse or first) and callable(detail):
            detail = detail()
        if worse:
            self._worst[name] = (float(value), t, str(detail))
        if first:
            self._first_failure[name] = (t, str(detail))

    def update_many(self, name: str, values: ArrayLike, times: ArrayLike,
                    detail: Callable[[int], str] | None = None) -> None:
        """:meth:`update` for a block of values in time order, in one pass: only the block's
        worst value and its first failure are recorded; ``detail(i)`` describes sample i."""
        self.update_columns((name,), np.asarray(values, dtype=float)[:, None], times,
                            None if detail is None else (detail,))

    def update_columns(self, names: Sequence[str], values: ArrayLike, times: ArrayLike,
                       details: Sequence[Callable[[int], str]] | None = None) -> None:
        """:meth:`update_many` of several checks at once: ``values`` (N, len(names)), one
        column a check, ``details[j](i)`` describes sample i of check j. A check is looked at
        sample by sample only where the block holds its new worst value or first failure."""
        v = np.asarray(values, dtype=float)
        if not v.size:
            return
        high = np.array([self._bound(name) == "max" for name in names])
        tol = np.array([self.tolerances[name] for name in names])
        worst = np.argmax(np.where(high, v, -v), axis=0).tolist()  # the first NaN, if any
        fails = np.isnan(v) | np.where(high, v > tol, v < tol)
        failing = fails.any(axis=0).tolist()
        first = np.argmax(fails, axis=0).tolist()
        extremes = v[worst, np.arange(len(names))].tolist()
        t = np.asarray(times, dtype=float)
        for j, name in enumerate(names):
            old = self._worst.get(name)
            if old is not None and (name in self._first_failure or not failing[j]):
                x, kept = extremes[j], old[0]
                if math.isnan(kept) or not (math.isnan(x) or (x > kept if high[j] else
                                                              x < kept)):
                    continue  # nothing of this block would be recorded
            picked = {worst[j]} | ({first[j]} if failing[j] else set())
            detail = None if details is None else details[j]
            for i in sorted(picked):
                self.update(name, float(v[i, j]), float(t[i]),
                            "" if detail is None else functools.partial(detail, i))

    def results(self) -> list[CheckResult]:
        """Every recorded check with pass/fail, in the order first recorded."""
        out = []
        for name, (value, t, detail) in self._worst.items():
            first, first_detail = self._first_failure.get(name, (None, ""))
            if first is not None and first_detail and first_detail != detail:
                detail = "; ".join(x for x in (detail, f"first at t = {first:.3f} s: "
                                                        f"{first_detail}") if x)
            out.append(CheckResult(name, self._bound(name), value, self.tolerances[name],
                                   name not in self._first_failure, t, detail, first))
        return out


# Below this rotation angle [rad], β of the log by its series (in (1 − α)/θ², 1 − α cancels).
_SERIES_ANGLE = 1e-3


def coupling_residuals(p_k: NDArray[np.float64], R_k: NDArray[np.float64],
                       p_G: NDArray[np.float64], R_G: NDArray[np.float64]
                       ) -> NDArray[np.float64]:
    """‖log₆(M_k⁻¹ M_G)‖ (11) for stacks of poses M = (p (N, 3) [m], R (N, 3, 3)), k = k(q)
    and G = Γ(s): ``np.linalg.norm(pin.log6(M_k.actInv(M_G)).vector)`` per sample.

    With (R, p) = M_k⁻¹ M_G, the angle θ = atan2(‖vee(R − Rᵀ)‖/2, (tr R − 1)/2) ∈ [0, π] and
    the rotation vector ω = θ a, log₆ = (v, ω) with v = α p − ½ ω × p + β (ω·p) ω,
    α = (θ/2) cot(θ/2), β = (1 − α)/θ² (series below 1e-3 rad). ω × p is orthogonal to p
    and ω, so ‖v‖² = α²‖p‖² + (2αβ + β²θ²)(ω·p)² + ¼(θ²‖p‖² − (ω·p)²) needs only (ω·p)²:
    from R − Rᵀ for θ < π/2, from pᵀRp = cos θ ‖p‖² + (1 − cos θ)(a·p)² beyond, so no axis
    (whose sign a half turn leaves undefined) is needed. Exact to rounding at every angle:
    within ~1e-15 (‖p‖ + θ) of the true norm (Pinocchio's acos loses up to ~1e-10).
    """
    R = np.swapaxes(R_k, 1, 2) @ R_G
    p = np.einsum("nji,nj->ni", R_k, p_G - p_k)
    w = np.stack((R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]),
                 axis=1)  # 2 sin θ a
    sin = 0.5 * np.sqrt(np.einsum("ni,ni->n", w, w))
    cos = 0.5 * (R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2] - 1.0)
    theta = np.arctan2(sin, cos)
    t2 = theta * theta
    pp = np.einsum("ni,ni->n", p, p)
    with np.errstate(divide="ignore", invalid="ignore"):  # in the branches not taken
        skew = 0.5 * np.where(sin > 0.0, theta / sin, 1.0) * np.einsum("ni,ni->n", w, p)
        symmetric = t2 * (np.einsum("ni,nij,nj->n", p, R, p) - cos * pp) / (1.0 - cos)
        wp2 = np.where(cos > 0.0, skew * skew, symmetric)  # (ω·p)²
        small = theta < _SERIES_ANGLE
        series = 1.0 / 12.0 + t2 * (1.0 / 720.0 + t2 / 30240.0)
        alpha = np.where(small, 1.0 - t2 * series, 0.5 * theta / np.tan(0.5 * theta))
        beta = np.where(small, series, (1.0 - alpha) / t2)
    v2 = (alpha * alpha * pp + (2.0 * alpha * beta + beta * beta * t2) * wp2
          + 0.25 * np.maximum(t2 * pp - wp2, 0.0))
    return np.asarray(np.sqrt(t2 + np.maximum(v2, 0.0)), dtype=float)


# Below this σ_min/σ_max the eigenvalues of the Gram matrix, whose rounding is ε σ_max², would
# lose more than ~1e-10 of σ_min: such matrices are decomposed by SVD instead.
_GRAM_RATIO = 1e-3


def _extreme_singular_values(A: NDArray[np.float64]
                             ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(σ_min, σ_max) of each matrix of a stack (N, r, c), r, c ≥ 1: the square roots of the
    extreme eigenvalues of the Gram matrix of the smaller side (AᵀA or AAᵀ); where
    σ_min < 1e-3 σ_max, by SVD. Relative error: ≲ ε (σ_max/σ_min)² ≤ ~2e-10 from the Gram
    matrix, ~ε σ_max/σ_min from the SVD (ε = 2.2e-16). A stack whose first matrix is that
    ill-conditioned is decomposed by SVD at once (consecutive samples are alike: the
    eigenvalues would be thrown away)."""
    At = np.swapaxes(A, 1, 2)
    gram = At @ A if A.shape[2] <= A.shape[1] else A @ At
    try:
        first = np.linalg.eigvalsh(gram[:1]) if len(A) > 1 else None
        if first is not None and not first[0, 0] >= _GRAM_RATIO**2 * first[0, -1]:
            return _svd_extremes(A)
        eigenvalues = np.linalg.eigvalsh(gram)
    except np.linalg.LinAlgError:  # LAPACK did not converge (entries ~1e300): all by SVD
        eigenvalues = np.full((len(A), 1), np.nan)
    low, high = eigenvalues[:, 0], eigenvalues[:, -1]
    smallest, largest = np.sqrt(np.maximum(low, 0.0)), np.sqrt(np.maximum(high, 0.0))
    redo = ~(low >= _GRAM_RATIO**2 * high)  # ill-conditioned, zero or not finite
    if redo.any():
        smallest[redo], largest[redo] = _svd_extremes(A[redo])
    return smallest, largest


def _svd_extremes(A: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(σ_min, σ_max) of each matrix by SVD; NaN for a matrix LAPACK cannot decompose (not
    finite, or too badly scaled to converge)."""
    try:
        sigma = np.asarray(np.linalg.svd(A, compute_uv=False), dtype=np.float64)
        return sigma[:, -1], sigma[:, 0]
    except np.linalg.LinAlgError:
        out = np.full((2, len(A)), np.nan)
        for i, a in enumerate(A):
            with contextlib.suppress(np.linalg.LinAlgError):
                sigma = np.linalg.svd(a, compute_uv=False)
                out[:, i] = sigma[-1], sigma[0]
        return out[0], out[1]


def sigma_min_each(A: NDArray[np.float64]) -> NDArray[np.float64]:
    """σ_min of each matrix of a stack (N, r, c) [inf for an empty one], to the accuracy of
    :func:`_extreme_singular_values`."""
    if not A.shape[1] or not A.shape[2]:
        return np.full(len(A), math.inf)
    return _extreme_singular_values(A)[0]


def conditioning_each(J: NDArray[np.float64], Q: NDArray[np.float64],
                      Y_R: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
    """σ_min(J), cond(Q) and σ_min(JᵀY_R) (Remark 7: jamming) of stacks of N samples, from
    the eigenvalues of Gram matrices (:func:`_extreme_singular_values`: relative error
    ≤ ~2e-10, by SVD where σ_min < 1e-3 σ_max, so cond(Q) to ~ε cond(Q)² up to 1e3 and
    ~ε cond(Q) beyond); cond(Q) is inf where Q is not finite (B or B_E singular) or
    singular; no σ_min(JᵀY_R) without reaction directions."""
    out = {"sigma_min_J": sigma_min_each(J)}
    if np.all(np.isfinite(Q)):
        low, high = _extreme_singular_values(Q)
        with np.errstate(divide="ignore", invalid="ignore"):
            out["cond_Q"] = np.where(low > 0, high / low, np.inf)
    else:
        out["cond_Q"] = np.full(len(Q), math.inf)
    if Y_R.shape[2]:
        out["sigma_min_JtYR"] = sigma_min_each(np.swapaxes(J, 1, 2) @ Y_R)
    return out


def conditioning(J: NDArray[np.float64], Q: NDArray[np.float64],
                 Y_R: NDArray[np.float64]) -> dict[str, float]:
    """:func:`conditioning_each` at one sample."""
    return {name: float(v[0]) for name, v in conditioning_each(J[None], Q[None],
                                                               Y_R[None]).items()}
