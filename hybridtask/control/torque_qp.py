"""Torque redundancy resolution: the right inverse (JB⁻¹)* of (33), (39) as a QP
(docs/model.md#redundancy-the-torque-qp).

At one sample, choose the joint torques u [N·m] that

    minimize ½ (u − u_ref)ᵀ W (u − u_ref)   subject to   A u = b,   u_min ≤ u ≤ u_max,

with A = J B⁻¹ (m×n, full row rank, m ≤ n) and W symmetric positive definite. Where no
bound is active the optimum is the closed-form weighted least-norm solution; otherwise
OSQP (set up once, values updated, warm-started) finds the active set and an exact KKT
solve on that set gives the answer to machine precision. Infeasible limits are reported,
never clipped.

By default OSQP sees the QP reduced to ker A (u = u* + N z, see :class:`TorqueQP`), which
converges in a bounded number of ADMM iterations; ``formulation="full"`` gives it u with
the rows [A; I] instead.
"""

from __future__ import annotations

from typing import Any, Literal, NamedTuple

import numpy as np
import osqp
import scipy.linalg.lapack
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from hybridtask.errors import NumericalError

__all__ = ["Formulation", "TorqueQP", "TorqueSolution"]

Array = NDArray[np.float64]
Formulation = Literal["full", "nullspace"]

_WHAT = "torque QP"
# Cholesky factor / solve straight from LAPACK: (c, info) = potrf(a); (x, info) = potrs(c, b).
_potrf = scipy.linalg.lapack.dpotrf
_potrs = scipy.linalg.lapack.dpotrs
_BOUND_RTOL = 1e-12  # closed form / free joints count as inside the bounds within this
_ACTIVE_RTOL = 1e-9  # a joint this close to a bound is reported as at the bound
_GUESS_RTOL = 1e-7  # OSQP iterate this close to a bound: guessed active
_DUAL_RTOL = 1e-9  # tolerance on the sign of the bound multipliers
_RESIDUAL_RTOL = 1e-10  # accepted equality residual of the refined solution (relative)
_FARKAS_RTOL = 1e-9  # margin an infeasibility certificate must clear (relative)
_RANK_RTOL = 1e-13  # A is taken as rank deficient below this (see _closed_form)

_STATUS_NAMES: dict[int, str] = {
    int(osqp.SolverStatus.OSQP_SOLVED): "solved",
    int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE): "solved_inaccurate",
    int(osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE): "infeasible",
    int(osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE): "infeasible_inaccurate",
    int(osqp.SolverStatus.OSQP_DUAL_INFEASIBLE): "dual_infeasible",
    int(osqp.SolverStatus.OSQP_DUAL_INFEASIBLE_INACCURATE): "dual_infeasible_inaccurate",
    int(osqp.SolverStatus.OSQP_MAX_ITER_REACHED): "max_iter",
    int(osqp.SolverStatus.OSQP_TIME_LIMIT_REACHED): "time_limit",
    int(osqp.SolverStatus.OSQP_NON_CVX): "non_convex",
    int(osqp.SolverStatus.OSQP_SIGINT): "interrupted",
    int(osqp.SolverStatus.OSQP_UNSOLVED): "unsolved",
}
# Statuses after which OSQP's iterate is refined on its active set (the KKT check decides).
_REFINABLE = frozenset({"solved", "solved_inaccurate", "max_iter", "time_limit"})
_INFEASIBLE = frozenset({"infeasible", "infeasible_inaccurate"})


class TorqueSolution(NamedTuple):
    """The torques of one sample and how well they satisfy the QP of
    docs/model.md#redundancy-the-torque-qp.

    ``status``: ``"solved_closed_form"`` (no limit active, OSQP not called); ``"solved"``
    (the optimum, KKT-verified on OSQP's active set; should that verification fail while
    OSQP itself converged, OSQP's iterate under OSQP's "solved"); ``"infeasible"`` (the
    limits cannot meet A u = b, proven by a Farkas certificate or, for square A, exactly;
    ``u`` is then ``unconstrained``); ``"infeasible_inaccurate"`` (OSQP claimed it, not
    proven; ``u`` is ``unconstrained``); else OSQP's status (``"max_iter"``, ...) with its
    iterate. ``solved`` is True only for the two "solved" statuses; the residual and the
    bound violation are always those of the returned ``u``.
    """

    u: Array  # n [N·m]
    status: str
    solved: bool
    equality_residual: float  # ‖A u − b‖₂
    bound_violation: float  # max(0, u − u_max, u_min − u) [N·m]
    active_bounds: tuple[int, ...]  # joints at (or, if infeasible, beyond) a limit
    iterations: int  # OSQP iterations (0 when OSQP was not called)
    unconstrained: Array  # n, closed-form weighted least-norm u ignoring the limits [N·m]


class _Exact(NamedTuple):
    """A KKT-verified solution: W(u − u_ref) + Aᵀλ + μ = 0, μ ≥ 0 at u_max, ≤ 0 at u_min."""

    u: Array
    lam: Array
    mu: Array


class _OSQPResult(NamedTuple):
    u: Array  # OSQP's iterate mapped to u [N·m]
    y_bound: Array  # multipliers of the limits u_min ≤ u ≤ u_max
    status: str
    iterations: int
    farkas: Array | None  # w of a claimed infeasibility (see _certifies_infeasible)


class _QPData(NamedTuple):
    Px: Array
    Ax: Array
    q: Array
    l: Array
    u: Array
    N: Array | None  # W-orthonormal null-space basis of A ("nullspace" only)


class TorqueQP:
    """(JB⁻¹)* as a QP, paper (33), (39): one OSQP workspace reused sample after sample.

    Args:
        n: number of joints.
        u_min, u_max: torque limits [N·m], shape (n,); ±inf for none.
        eps: OSQP's eps_abs and eps_rel.
        max_iter: OSQP's iteration limit.
        formulation: what OSQP is given. ``"nullspace"`` (default): u = u* + N z with N a
            W-orthonormal basis of ker A, so P = I, q = 0 and the constraints are
            u_min − u* ≤ N z ≤ u_max − u* (the equality holds by construction).
            ``"full"``: variables u, P = W (upper triangle, n×n), constraints [A; I] u
            within [b; u_min], [b; u_max]. Both have fixed dense sparsity and the same exact
            refinement; with an ill-conditioned A = J B⁻¹ the full form needs many more
            ADMM iterations (up to max_iter) and OSQP may wrongly claim infeasibility.
    """

    def __init__(
        self,
        n: int,
        u_min: ArrayLike,
        u_max: ArrayLike,
        *,
        eps: float = 1e-10,
        max_iter: int = 20000,
        formulation: Formulation = "nullspace",
    ) -> None:
        if int(n) != n or n < 1:
            raise ValueError(f"n must be a positive integer, got {n!r}")
        self._n = int(n)
        lo = np.array(u_min, dtype=np.float64).reshape(-1)
        hi = np.array(u_max, dtype=np.float64).reshape(-1)
        for name, v in (("u_min", lo), ("u_max", hi)):
            if v.shape != (self._n,):
                raise ValueError(f"{name} must have shape ({self._n},), got {v.shape}")
            if np.isnan(v).any():
                raise ValueError(f"{name} contains NaN")
        if (lo > hi).any():
            bad = np.flatnonzero(lo > hi).tolist()
            raise ValueError(f"u_min > u_max at joints {bad}")
        if not eps > 0:
            raise ValueError(f"eps must be positive, got {eps!r}")
        if int(max_iter) != max_iter or max_iter < 1:
            raise ValueError(f"max_iter must be a positive integer, got {max_iter!r}")
        if formulation not in ("full", "nullspace"):
            raise ValueError(f"formulation must be 'full' or 'nullspace', got {formulation!r}")
        self._lo = lo
        self._hi = hi
        self._locked = lo == hi
        # Tolerances are relative to each limit's magnitude (at least 1 N·m).
        self._hi_scale = np.where(np.isfinite(hi), np.maximum(1.0, np.abs(hi)), 1.0)
        self._lo_scale = np.where(np.isfinite(lo), np.maximum(1.0, np.abs(lo)), 1.0)
        self._eps = float(eps)
        self._max_iter = int(max_iter)
        self._formulation: Formulation = formulation
        self._m: int | None = None
        self._solver: Any = None
        self._warm: _Exact | None = None  # last exact solution, OSQP's next starting point

    @property
    def n(self) -> int:
        """Number of joints."""
        return self._n

    @property
    def u_min(self) -> Array:
        """Lower torque limits [N·m] (a copy)."""
        return self._lo.copy()

    @property
    def u_max(self) -> Array:
        """Upper torque limits [N·m] (a copy)."""
        return self._hi.copy()

    @property
    def formulation(self) -> Formulation:
        """What OSQP is given: ``"full"`` or ``"nullspace"``."""
        return self._formulation

    def solve_within_limits(self, u: ArrayLike, A: ArrayLike, b: ArrayLike, W: ArrayLike,
                            u_ref: ArrayLike) -> TorqueSolution:
        """``u``, the closed-form optimum without bounds, where it is within the limits (it
        is then the QP's optimum too); else the QP's solution."""
        u = np.asarray(u, dtype=np.float64)
        slack = 1e-12 * np.maximum(np.abs(self.u_min), np.abs(self.u_max))
        if np.all((u >= self.u_min - slack) & (u <= self.u_max + slack)):
            residual = float(np.linalg.norm(np.asarray(A) @ u - np.asarray(b)))
            return TorqueSolution(u, "solved_closed_form", True, residual, 0.0, (), 0, u)
        return self.solve(A, b, W, u_ref)

    def solve(self, A: ArrayLike, b: ArrayLike, W: ArrayLike, u_ref: ArrayLike) -> TorqueSolution:
        """The torques u [N·m] minimizing ½(u − u_ref)ᵀW(u − u_ref) with A u = b in the limits.

        Raises:
            ValueError: wrong shapes, or a row count differing from the first call's.
            NumericalError: non-finite data, W not positive definite, A rank deficient,
                or an OSQP error.
        """
        A_, b_, W_, r_ = self._validated(A, b, W, u_ref)
        m = A_.shape[0]
        self._m = m
        u_free, lam = _closed_form(A_, b_, W_, r_)
        data: _QPData | None = None
        loaded = False
        if self._solver is None and m < self._n:  # set up once, on the first call
            data = self._qp_data(A_, b_, W_, r_, u_free)
            self._setup(data)
            loaded = True
        if self._inside(u_free, _BOUND_RTOL):
            self._warm = _Exact(u_free, lam, np.zeros(self._n))
            return self._solution(A_, b_, u_free, "solved_closed_form", True, 0, u_free)
        if m == self._n:
            # Square A: the equality alone fixes u, and that u violates the limits.
            return self._solution(A_, b_, u_free, "infeasible", False, 0, u_free)
        if data is None:
            data = self._qp_data(A_, b_, W_, r_, u_free)
        if not loaded:
            self._update(data)
        res = self._run_osqp(A_, data, W_, u_free)
        x, status, iterations = res.u, res.status, res.iterations
        certified = status in _INFEASIBLE and self._certifies_infeasible(A_, b_, res.farkas)
        if certified:
            return self._solution(A_, b_, u_free, "infeasible", False, iterations, u_free)
        if (
            np.isfinite(x).all()
            and np.isfinite(res.y_bound).all()
            and (status in _REFINABLE or status in _INFEASIBLE)
        ):
            # The KKT check on the refined point is a certificate of its own: it also
            # overrules an infeasibility claim whose Farkas certificate did not hold.
            exact = self._refine(A_, b_, W_, r_, x, res.y_bound)
            if exact is not None:
                self._warm = exact
                return self._solution(A_, b_, exact.u, "solved", True, iterations, u_free)
        if status in _INFEASIBLE:  # claimed by OSQP, not certified: not "infeasible"
            return self._solution(
                A_, b_, u_free, "infeasible_inaccurate", False, iterations, u_free
            )
        u = x if np.isfinite(x).all() else u_free
        return self._solution(A_, b_, u, status, status == "solved", iterations, u_free)

    # -- data -------------------------------------------------------------------------------

    def _validated(
        self, A: ArrayLike, b: ArrayLike, W: ArrayLike, u_ref: ArrayLike
    ) -> tuple[Array, Array, Array, Array]:
        n = self._n
        A_ = np.array(A, dtype=np.float64, ndmin=2)
        b_ = np.array(b, dtype=np.float64).reshape(-1)
        W_ = np.array(W, dtype=np.float64)
        r_ = np.array(u_ref, dtype=np.float64).reshape(-1)
        m = A_.shape[0]
        if A_.ndim != 2 or A_.shape[1] != n or not 1 <= m <= n:
            raise ValueError(f"A must have shape (m, {n}) with 1 ≤ m ≤ {n}, got {A_.shape}")
        if self._m is not None and m != self._m:
            raise ValueError(f"A has {m} rows; this TorqueQP was set up with {self._m}")
        if b_.shape != (m,):
            raise ValueError(f"b must have shape ({m},), got {b_.shape}")
        if W_.shape != (n, n):
            raise ValueError(f"W must have shape ({n}, {n}), got {W_.shape}")
        if r_.shape != (n,):
            raise ValueError(f"u_ref must have shape ({n},), got {r_.shape}")
        for name, v in (("A", A_), ("b", b_), ("W", W_), ("u_ref", r_)):
            if not np.isfinite(v).all():
                raise NumericalError(_WHAT, f"{name} is not finite")
        W_ = 0.5 * (W_ + W_.T)  # P and the KKT solves see the same symmetric W
        return A_, b_, W_, r_

    def _inside(self, u: Array, rtol: float) -> bool:
        return bool(
            np.all(u <= self._hi + rtol * self._hi_scale)
            and np.all(u >= self._lo - rtol * self._lo_scale)
        )

    def _solution(
        self,
        A: Array,
        b: Array,
        u: Array,
        status: str,
        solved: bool,
        iterations: int,
        u_free: Array,
    ) -> TorqueSolution:
        violation = max(0.0, float(np.max(u - self._hi)), float(np.max(self._lo - u)))
        at = (u >= self._hi - _ACTIVE_RTOL * self._hi_scale) | (
            u <= self._lo + _ACTIVE_RTOL * self._lo_scale
        )
        return TorqueSolution(
            u=u,
            status=status,
            solved=solved,
            equality_residual=float(np.linalg.norm(A @ u - b)),
            bound_violation=violation,
            active_bounds=tuple(int(i) for i in np.flatnonzero(at)),
            iterations=int(iterations),
            unconstrained=u_free,
        )

    # -- OSQP -------------------------------------------------------------------------------

    def _qp_data(self, A: Array, b: Array, W: Array, u_ref: Array, u_free: Array) -> _QPData:
        n = self._n
        m = A.shape[0]
        if self._formulation == "full":
            Aq = np.vstack((A, np.eye(n)))  # every entry structural, identity zeros included
            return _QPData(
                Px=W[_triu(n)],
                Ax=Aq.ravel(order="F"),
                q=-(W @ u_ref),
                l=np.concatenate((b, self._lo)),
                u=np.concatenate((b, self._hi)),
                N=None,
            )
        Q, _ = np.linalg.qr(A.T, mode="complete")
        N0 = Q[:, m:]  # orthonormal basis of ker A
        try:
            C = np.linalg.cholesky(N0.T @ W @ N0)
        except np.linalg.LinAlgError as e:
            raise NumericalError(_WHAT, "W is not positive definite on ker A") from e
        N = np.linalg.solve(C, N0.T).T  # N0 C⁻ᵀ, so Nᵀ W N = I (C is tiny: (n−m)×(n−m))
        k = n - m
        return _QPData(
            Px=np.eye(k)[_triu(k)],
            Ax=N.ravel(order="F"),
            q=np.zeros(k),
            l=self._lo - u_free,
            u=self._hi - u_free,
            N=N,
        )

    def _setup(self, data: _QPData) -> None:
        nv = data.q.size
        mq = data.l.size
        P = sp.csc_matrix(
            (
                data.Px,
                _triu(nv)[0].astype(np.int64),
                np.concatenate(([0], np.cumsum(np.arange(1, nv + 1)))).astype(np.int64),
            ),
            shape=(nv, nv),
        )
        Aqp = sp.csc_matrix(
            (
                data.Ax,
                np.tile(np.arange(mq, dtype=np.int64), nv),
                np.arange(0, mq * nv + 1, mq, dtype=np.int64),
            ),
            shape=(mq, nv),
        )
        solver = osqp.OSQP()
        try:
            solver.setup(
                P,
                data.q,
                Aqp,
                data.l,
                data.u,
                verbose=False,
                polishing=False,
                eps_abs=self._eps,
                eps_rel=self._eps,
                max_iter=self._max_iter,
                warm_starting=True,
                adaptive_rho=1,  # iteration-based: reproducible (the time-based one is not)
                adaptive_rho_interval=50,
            )
        except Exception as e:
            raise NumericalError(_WHAT, f"OSQP setup failed: {e}") from e
        self._solver = solver

    def _update(self, data: _QPData) -> None:
        try:
            if self._formulation == "full":
                self._solver.update(Px=data.Px, Ax=data.Ax, q=data.q, l=data.l, u=data.u)
            else:  # P = I and q = 0 do not change
                self._solver.update(Ax=data.Ax, l=data.l, u=data.u)
        except Exception as e:
            raise NumericalError(_WHAT, f"OSQP update failed: {e}") from e

    def _run_osqp(self, A: Array, data: _QPData, W: Array, u_free: Array) -> _OSQPResult:
        """Warm-start from the last exact solution and solve; the result in u-space."""
        warm = self._warm
        try:
            if warm is not None:
                if data.N is None:
                    self._solver.warm_start(x=warm.u, y=np.concatenate((warm.lam, warm.mu)))
                else:  # the W-projection of the last u onto this sample's u* + ker A
                    z = data.N.T @ (W @ (warm.u - u_free))
                    self._solver.warm_start(x=z, y=warm.mu)
            result = self._solver.solve(raise_error=False)
        except Exception as e:
            raise NumericalError(_WHAT, f"OSQP solve failed: {e}") from e
        status_val = int(result.info.status_val)
        status = _STATUS_NAMES.get(status_val, f"osqp_status_{status_val}")
        x = np.array(result.x, dtype=np.float64)
        y = np.array(result.y, dtype=np.float64)
        farkas: Array | None = None
        if status in _INFEASIBLE and result.prim_inf_cert is not None:
            cert = np.array(result.prim_inf_cert, dtype=np.float64)
            m = A.shape[0]
            # full: w is the equality rows' part; nullspace: δy on the rows N z is Aᵀw
            farkas = cert[:m] if data.N is None else _f64(np.linalg.lstsq(A.T, cert, rcond=None)[0])
        if data.N is None:
            u = x
            y_bound = y[y.size - self._n :]
        else:
            u = u_free + data.N @ x
            y_bound = y
        return _OSQPResult(u, y_bound, status, int(result.info.iter), farkas)

    def _certifies_infeasible(self, A: Array, b: Array, w: Array | None) -> bool:
        """Farkas: no u in the box has A u = b if (Aᵀw)ᵀu < wᵀb (or >) over the whole box."""
        if w is None or not np.isfinite(w).all():
            return False
        c = A.T @ w
        with np.errstate(invalid="ignore"):
            top = float(
                np.sum(np.where(c > 0, c * self._hi, 0.0) + np.where(c < 0, c * self._lo, 0.0))
            )
            bottom = float(
                np.sum(np.where(c > 0, c * self._lo, 0.0) + np.where(c < 0, c * self._hi, 0.0))
            )
        wb = float(w @ b)
        size = np.maximum(self._hi_scale, self._lo_scale)
        tol = _FARKAS_RTOL * (abs(wb) + float(np.abs(c) @ size))
        return top < wb - tol or bottom > wb + tol

    # -- exact refinement on OSQP's active set ----------------------------------------------

    def _refine(
        self, A: Array, b: Array, W: Array, u_ref: Array, x: Array, y_bound: Array
    ) -> _Exact | None:
        """Exact KKT solve on OSQP's active set, corrected by a few active-set steps.

        ``x`` is OSQP's u and ``y_bound`` its bound multipliers. If that start leads nowhere,
        the same steps are tried once from no active bound. Returns None when no active set
        passes the KKT check (limits, multiplier signs, equality residual).
        """
        y_scale = max(1.0, float(np.max(np.abs(y_bound))))
        near_hi = x >= self._hi - _GUESS_RTOL * self._hi_scale
        near_lo = x <= self._lo + _GUESS_RTOL * self._lo_scale
        upper = self._locked | near_hi | (y_bound > _DUAL_RTOL * y_scale)
        lower = ~upper & (near_lo | (y_bound < -_DUAL_RTOL * y_scale))
        exact = self._active_set_steps(A, b, W, u_ref, upper, lower)
        if exact is None and (upper & ~self._locked | lower).any():
            none = np.zeros(self._n, dtype=bool)
            exact = self._active_set_steps(A, b, W, u_ref, self._locked.copy(), none)
        return exact

    def _active_set_steps(
        self,
        A: Array,
        b: Array,
        W: Array,
        u_ref: Array,
        upper: NDArray[np.bool_],
        lower: NDArray[np.bool_],
    ) -> _Exact | None:
        """From joints fixed at u_max (``upper``) / u_min (``lower``): solve, fix the worst
        violating free joint or release the worst wrong-signed multiplier, repeat."""
        seen: set[bytes] = set()
        for _ in range(2 * self._n + 2):
            key = upper.tobytes() + lower.tobytes()
            if key in seen:
                return None
            seen.add(key)
            solved = _kkt_on_active_set(A, b, W, u_ref, upper | lower, self._hi, self._lo, upper)
            if solved is None:
                return None
            u, lam, mu = solved
            free = ~(upper | lower)
            over = (u - self._hi) / self._hi_scale
            under = (self._lo - u) / self._lo_scale
            excess = np.where(free, np.maximum(over, under), -np.inf)
            if np.max(excess) > _BOUND_RTOL:  # fix the most violated free joint at its limit
                worst = int(np.argmax(excess))
                upper = upper.copy()
                lower = lower.copy()
                if u[worst] > self._hi[worst]:
                    upper[worst] = True
                else:
                    lower[worst] = True
                continue
            grad = W @ (u - u_ref)
            dtol = _DUAL_RTOL * max(1.0, float(np.max(np.abs(grad))), float(np.max(np.abs(mu))))
            wrong = np.where(upper & ~self._locked, -mu, 0.0) + np.where(lower, mu, 0.0)
            if np.max(wrong) > dtol:  # release the joint whose multiplier has the wrong sign
                worst = int(np.argmax(wrong))
                upper = upper.copy()
                lower = lower.copy()
                upper[worst] = lower[worst] = False
                continue
            residual = float(np.linalg.norm(A @ u - b))
            size = max(1.0, float(np.linalg.norm(b)), float(np.linalg.norm(A) * np.linalg.norm(u)))
            if residual > _RESIDUAL_RTOL * size:
                return None
            return _Exact(u, lam, mu)
        return None


def _triu(k: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """(rows, cols) of the upper triangle of a k×k matrix in column-major (CSC) order."""
    cols = np.repeat(np.arange(k), np.arange(1, k + 1))
    rows = np.concatenate([np.arange(j + 1) for j in range(k)]) if k else np.zeros(0, np.intp)
    return rows, cols


def _closed_form(A: Array, b: Array, W: Array, u_ref: Array) -> tuple[Array, Array]:
    """u* = u_ref + W⁻¹Aᵀ(AW⁻¹Aᵀ)⁻¹(b − A u_ref) and its multiplier λ (W(u*−u_ref) + Aᵀλ = 0).

    By Cholesky factorizations and one step of iterative refinement on A u = b; for a
    square A simply u* = A⁻¹b (W then only enters λ).
    """
    m, n = A.shape
    cW, info = _potrf(W)
    if info != 0:
        raise NumericalError(_WHAT, "W is not positive definite")
    X = _potrs(cW, A.T)[0]  # W⁻¹Aᵀ
    M = A @ X
    M = 0.5 * (M + M.T)
    cM, info = _potrf(M)
    # R_ii² / M_ii: the part of row i of A (W⁻¹-norm) outside the span of the rows before it.
    # Invariant to row scaling, so force and moment rows in their own units are fine.
    if info != 0 or np.min(np.diag(cM) ** 2 / np.diag(M)) < _RANK_RTOL:
        raise _rank_error(A)
    if m == n:
        try:
            u = np.linalg.solve(A, b)
        except np.linalg.LinAlgError as e:
            raise _rank_error(A) from e
        return _f64(u), -_f64(_potrs(cM, A @ (u - u_ref))[0])
    nu = _potrs(cM, b - A @ u_ref)[0]
    u = u_ref + X @ nu
    dnu = _potrs(cM, b - A @ u)[0]
    u = u + X @ dnu
    return u, -(nu + dnu)


def _kkt_on_active_set(
    A: Array,
    b: Array,
    W: Array,
    u_ref: Array,
    fixed: NDArray[np.bool_],
    hi: Array,
    lo: Array,
    upper: NDArray[np.bool_],
) -> tuple[Array, Array, Array] | None:
    """The equality-constrained QP with the ``fixed`` joints at their bound, solved exactly.

    Returns (u, λ, μ) with W(u − u_ref) + Aᵀλ + μ = 0 (μ zero on the free joints), or None
    when the reduced KKT matrix is singular or there are fewer free joints than rows of A.
    """
    m = A.shape[0]
    free = ~fixed
    k = int(free.sum())
    if k < m:
        return None
    u = np.where(upper, hi, lo)
    u = np.where(fixed, u, 0.0)
    if not np.isfinite(u).all():
        return None
    W_ff = W[np.ix_(free, free)]
    A_f = A[:, free]
    K = np.zeros((k + m, k + m))
    K[:k, :k] = W_ff
    K[:k, k:] = A_f.T
    K[k:, :k] = A_f
    rhs = np.concatenate(((W @ u_ref)[free] - W[np.ix_(free, fixed)] @ u[fixed], b - A @ u))
    try:
        sol = np.linalg.solve(K, rhs)
        sol = sol + np.linalg.solve(K, rhs - K @ sol)  # one step of iterative refinement
    except np.linalg.LinAlgError:
        return None
    if not np.isfinite(sol).all():
        return None
    u = u.copy()
    u[free] = sol[:k]
    lam = sol[k:]
    mu = -(W @ (u - u_ref) + A.T @ lam)
    mu[free] = 0.0
    return _f64(u), _f64(lam), _f64(mu)


def _f64(a: ArrayLike) -> Array:
    return np.asarray(a, dtype=np.float64)


def _rank_error(A: Array) -> NumericalError:
    sv = np.linalg.svd(A, compute_uv=False)
    listing = ", ".join(f"{s:.3g}" for s in sv)
    return NumericalError(
        _WHAT, f"A = J B⁻¹ does not have full row rank (singular values {listing})"
    )
