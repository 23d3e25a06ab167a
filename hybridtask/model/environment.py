"""The environment: parameterization Γ(s) and its dynamics (paper §II–III,
docs/model.md#environment-parameterization).

From the task's expressions, CasADi builds once, by automatic differentiation:

- T(s) = ∂v/∂ṡ (5), split [T_K T_D] (6), and Ṫṡ exactly (``jtimes``);
- Y_R(s), a basis of ker Tᵀ (8)–(9), named in the file or computed smoothly;
- Y_A(s), active directions (16)–(21), named or the D-columns of Tᵀ's W-pseudoinverse;
- B_E(s_D) and n_E(s_D, ṡ_D) of (14b) from K_E, P_E, R_E and extra forces, or, for an
  object from a URDF (``environment.urdf``), Γ(s), B_E and n_E from its Pinocchio model
  (:mod:`hybridtask.model.urdf_environment`).

All of it is one compiled function of (s, ṡ, p); :meth:`EnvironmentModel.terms` evaluates it.
The task's parameters p are an input of every function, never constants folded into them:
tasks that differ only in their numbers share the same functions (and compiled code).
Each expression of the task, with the derivatives of it the model takes, is also a function
of its own, so a NaN or inf is blamed on the expression that makes it: at s₀ when the model is
built, and along any states with :meth:`EnvironmentModel.first_non_finite`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybridtask.errors import NonFiniteError, TaskFileError
from hybridtask.model.buffered import BufferedFunction, MappedFunction
from hybridtask.model.urdf_environment import ObjectModel, ObjectTerms
from hybridtask.taskfile.expressions import evaluate_constant, parse_expression
from hybridtask.taskfile.spec import EnvironmentSpec, Expr

__all__ = [
    "MAX_CHECK_SAMPLES",
    "NON_FINITE_HINT",
    "EnvironmentEnergy",
    "EnvironmentModel",
    "EnvironmentTerms",
    "NonFinite",
    "SymbolicTerms",
    "elementary_rotation",
]

#: states per batched evaluation of :meth:`EnvironmentModel.first_non_finite`: enough to
#: make the per-call cost (~µs) negligible, while its buffers (2e + 1 floats a state) stay
#: under 0.5 MB and validate holds no more states than this before checking them
MAX_CHECK_SAMPLES = 4096
#: why a NaN or inf of an expression is refused (the end of each such message)
NON_FINITE_HINT = ("every expression of the environment, and each derivative of it that the "
                   "model takes, must be finite wherever the task goes (not a square root "
                   "or logarithm of a negative number, a division by zero, an overflow)")


class EnvironmentTerms(NamedTuple):
    """The environment's terms at one state (s, ṡ); matrices in W, linear part first."""

    T: NDArray[np.float64]  # 6×e, v = T ṡ (5)
    Tdot_sdot: NDArray[np.float64]  # 6, Ṫṡ [m/s², rad/s²]
    Y_R: NDArray[np.float64]  # 6×(6−e), reaction directions (8)
    Y_A: NDArray[np.float64]  # 6×d, active directions (16)
    B_E: NDArray[np.float64]  # d×d, environment inertia (10b)
    n_E: NDArray[np.float64]  # d, c_E + ∂P_E/∂s_D + ∂R_E/∂ṡ_D − extra (14b)
    position: NDArray[np.float64]  # 3, Γ(s)'s position [m]
    rotation: NDArray[np.float64]  # 3×3, Γ(s)'s rotation


_VECTORS = (1, 5, 6)  # fields of EnvironmentTerms that are vectors: Ṫṡ, n_E, position


class SymbolicTerms(NamedTuple):
    """The environment's terms as CasADi expressions of (s, ṡ) (for compiled kernels)."""

    T: ca.SX
    Tdot_sdot: ca.SX
    Y_R: ca.SX
    Y_A: ca.SX
    B_E: ca.SX
    n_E: ca.SX
    position: ca.SX
    rotation: ca.SX
    dissipated_power: ca.SX


class EnvironmentEnergy(NamedTuple):
    """Energies and dissipated power of the environment at (s, ṡ)."""

    kinetic: float  # K_E [J]
    potential: float  # P_E [J]
    dissipated_power: float  # ṡ_Dᵀ(∂R_E/∂ṡ_D − extra) [W]


def elementary_rotation(axis: str, angle: ca.SX) -> ca.SX:
    """Rotation matrix about the x, y or z axis by ``angle`` [rad]."""
    c, s = ca.cos(angle), ca.sin(angle)
    if axis == "x":
        return ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, c, -s), ca.horzcat(0, s, c))
    if axis == "y":
        return ca.vertcat(ca.horzcat(c, 0, s), ca.horzcat(0, 1, 0), ca.horzcat(-s, 0, c))
    if axis == "z":
        return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))
    raise ValueError(f"unknown rotation axis {axis!r}; expected x, y or z")


def _vee(omega_hat: ca.SX) -> ca.SX:
    """The vector of a (numerically) skew-symmetric 3×3 matrix."""
    skew = 0.5 * (omega_hat - omega_hat.T)
    return ca.vertcat(skew[2, 1], skew[0, 2], skew[1, 0])


class _Field(NamedTuple):
    """One expression of the task and the derivatives of it that the model uses."""

    expr: Expr
    parts: tuple[ca.SX, ca.SX, ca.SX]  # value, first and second derivatives (dense columns)
    labels: tuple[tuple[str, ...], tuple[str, ...]]  # names of the derivatives (1st, 2nd)


class NonFinite(NamedTuple):
    """The first NaN or inf of :meth:`EnvironmentModel.first_non_finite`."""

    expr: Expr
    sample: int  # index of the state among those checked
    what: str  # the expression, or which of its derivatives
    value: float  # nan, inf or -inf


def _derivatives(value: ca.SX, first: tuple[ca.SX, list[str]] | None,
                 second: tuple[ca.SX, list[str]] | None) -> tuple[ca.SX, ca.SX, list[str],
                                                                  list[str]]:
    """∂value/∂x (first) and ∂²value/∂x∂y (second), dense columns, with their names."""
    if first is None:
        return ca.SX(0, 1), ca.SX(0, 1), [], []
    x, x_names = first
    gradient = ca.densify(ca.gradient(value, x))
    first_labels = [f"∂/∂{n}" for n in x_names]
    if second is None:
        return gradient, ca.SX(0, 1), first_labels, []
    y, y_names = second
    hessian = ca.vec(ca.densify(ca.jacobian(gradient, y)))  # column-major: (i, j) at j·n + i
    second_labels = [f"∂²/∂{a}∂{b}" for b in y_names for a in x_names]
    return gradient, hessian, first_labels, second_labels


def _finite_count(part: ca.SX) -> ca.SX:
    """How many entries of ``part`` are finite (|x| < inf is false for NaN and ±inf)."""
    return ca.sum1(ca.fabs(part) < ca.inf) if part.numel() else ca.SX(0)


class EnvironmentModel:
    """The environment of a task, with every quantity of §II–III as a CasADi function.

    Args:
        spec: the environment section of the task.
        parameters: the task's parameters (numbers): the values of the symbol :attr:`p_symbol`.
    """

    def __init__(self, spec: EnvironmentSpec, parameters: Mapping[str, float]) -> None:
        self.spec = spec
        self.parameters = dict(parameters)
        self.names_K = tuple(c.name for c in spec.kinematic)
        self.names_D = tuple(c.name for c in spec.dynamic)
        self.names = self.names_K + self.names_D
        self.k, self.d = len(self.names_K), len(self.names_D)
        self.e = self.k + self.d
        if self.e > 6:
            raise TaskFileError(spec.location, f"e = k + d = {self.e} exceeds 6")
        self.s0 = np.array(
            [evaluate_constant(c.initial, parameters) for c in (*spec.kinematic, *spec.dynamic)]
        )
        self.sdot0 = np.array(
            [evaluate_constant(c.velocity, parameters) for c in (*spec.kinematic, *spec.dynamic)]
        )
        self._s = ca.SX.sym("s", self.e)
        self._sd = ca.SX.sym("sdot", self.e)
        self.parameter_names = tuple(self.parameters)
        # An object's numbers (placement, offsets, joint constants) follow the parameters in p.
        self.object = (None if spec.urdf is None else
                       ObjectModel(spec.urdf, self.names_D, self.parameters))
        numbers = np.zeros(0) if self.object is None else self.object.values
        self._p = ca.SX.sym("p", len(self.parameter_names) + len(numbers))
        self.p_values = np.concatenate(
            ([self.parameters[n] for n in self.parameter_names], numbers)).astype(float)
        sym: dict[str, ca.SX] = {n: self._p[i] for i, n in enumerate(self.parameter_names)}
        # The same names with the parameters as numbers: parsed once with these too, so that a
        # part of an expression made of parameters only is refused where it overflows (a
        # symbolic g*g times 0 would fold to 0 and hide it).
        self._numbers = {n: ca.SX(float(v)) for n, v in self.parameters.items()}
        for i, name in enumerate(self.names):
            sym[name] = self._s[i]
            sym[f"{name}_dot"] = self._sd[i]
        self._symbols = sym
        self._parsed: dict[Expr, ca.SX] = {}
        self._fields = self._build_fields()
        self._build_finite_check()
        initial = self.first_non_finite(self.s0, self.sdot0)
        if initial is not None:
            raise self.non_finite_error(initial, self.s0, self.sdot0, "at the initial state")
        self._build_kinematics()
        self._build_forces()
        self._build_dynamics()
        outputs = [self._T, self._Tdot_sdot, self._Y_R, self._Y_A, self._B_E, self._n_E,
                   self._position, self._rotation]
        self._shapes = [o.shape for o in outputs]
        flat = ca.densify(ca.vertcat(*[ca.vec(o) for o in outputs]))
        x = ca.vertcat(self._s, self._sd, self._p)
        self._terms_fn = ca.Function("environment_terms", [x], [flat])
        self._energy_fn = ca.Function(
            "environment_energy", [x],
            [ca.densify(ca.vertcat(self._K_E, self._P_E, self._dissipated_power))],
        )
        self._terms_eval = BufferedFunction(self._terms_fn)
        self._terms_batch = MappedFunction(self._terms_fn)
        self._energy_eval = BufferedFunction(self._energy_fn)
        self._energy_batch = MappedFunction(self._energy_fn)

    # -- construction -------------------------------------------------------------------------

    def _expr(self, expr: Expr) -> ca.SX:
        """``expr`` compiled over the model's symbols (once)."""
        if expr not in self._parsed:
            self._parsed[expr] = self.parse(expr)
        return self._parsed[expr]

    def parse(self, expr: Expr, extra: Mapping[str, ca.SX] | None = None, *,
              allow_comparison: bool = False) -> ca.SX:
        """``expr`` over the parameters, coordinates, rates (and ``extra`` symbols).

        A part made of parameters only that is NaN or inf is refused where it is written.
        """
        extra = extra or {}
        parse_expression(expr, {**self._symbols, **self._numbers, **extra},
                         allow_comparison=allow_comparison)
        return parse_expression(expr, {**self._symbols, **extra},
                                allow_comparison=allow_comparison)

    def _column(self, exprs: tuple[Expr, ...]) -> ca.SX:
        return ca.vertcat(*[self._expr(x) for x in exprs])

    def _build_fields(self) -> list[_Field]:
        """Every expression, in the order of the file, with the derivatives the model takes.

        Γ(s): ∂/∂s for T (5) and ∂²/∂s² for Ṫṡ; K_E: ∂/∂(s_D, ṡ_D) and ∂²/∂(s_D, ṡ_D)∂ṡ_D
        for B_E and c_E (10b); P_E: ∂/∂s_D; R_E: ∂/∂ṡ_D (14b); the rest by value.
        """
        spec, k = self.spec, self.k
        s_names = list(self.names)
        sd_names = [f"{n}_dot" for n in self.names]
        s = (self._s, s_names)
        s_D, sd_D = (self._s[k:], s_names[k:]), (self._sd[k:], sd_names[k:])
        both_D = (ca.vertcat(self._s[k:], self._sd[k:]), s_names[k:] + sd_names[k:])
        plan: list[tuple[Expr, tuple[ca.SX, list[str]] | None,
                         tuple[ca.SX, list[str]] | None]] = []
        plan += [(x, s, s) for x in (*spec.pose.position, *(r.angle for r in spec.pose.rotation))]
        for columns in (spec.reaction, spec.active):
            plan += [(x, None, None) for column in (columns or {}).values() for x in column]
        plan += [(x, None, None) for x in (spec.weight_linear, spec.weight_angular)
                 if x is not None]
        if spec.lagrangian is not None:
            lag = spec.lagrangian
            plan += [(lag.kinetic, both_D, sd_D), (lag.potential, s_D, None),
                     (lag.dissipation, sd_D, None)]
            plan += [(x, None, None) for x in lag.force.values()]
        if spec.urdf is not None:
            plan += [(x, None, None) for x in spec.urdf.force.values()]
        fields = []
        for expr, first, second in plan:
            value = self._expr(expr)
            d1, d2, l1, l2 = _derivatives(value, first, second)
            fields.append(_Field(expr, (ca.densify(value), d1, d2), (tuple(l1), tuple(l2))))
        return fields

    def _build_finite_check(self) -> None:
        """Functions of (s, ṡ, p) counting the finite entries of each part that is not constant.

        (A constant part is finite: the parser refuses NaN and inf constants.)
        """
        x = ca.vertcat(self._s, self._sd, self._p)
        self._checked = [(i, order) for i, field in enumerate(self._fields)
                         for order, part in enumerate(field.parts)
                         if part.numel() and ca.depends_on(part, x)]
        counts = [_finite_count(self._fields[i].parts[order]) for i, order in self._checked]
        self._expected = np.array([self._fields[i].parts[order].numel()
                                   for i, order in self._checked], dtype=float)
        self._counts_fn = ca.Function("environment_finite_parts", [x],
                                      [ca.vertcat(*counts) if counts else ca.SX(0, 1)])
        self._total_fn = ca.Function("environment_finite", [x], [ca.sum1(ca.vertcat(0, *counts))])
        self._total_batch = MappedFunction(self._total_fn)

    def _build_kinematics(self) -> None:
        pose = self.spec.pose
        s, sd = self._s, self._sd
        if self.object is not None:
            numbers = self._p[len(self.parameter_names):]
            self._object_terms: ObjectTerms = self.object.terms(s[self.k:], sd[self.k:],
                                                                numbers)
            self._position = self._object_terms.position
            R = self._object_terms.rotation
        else:
            self._position = self._column(pose.position)
            R = ca.SX.eye(3)
        for rot in pose.rotation:
            R = ca.mtimes(R, elementary_rotation(rot.axis, self._expr(rot.angle)))
        self._rotation = R
        for name, x in (("position", self._position), ("rotation", R)):
            if ca.depends_on(x, sd):
                raise TaskFileError(pose.location, f"the pose's {name} must not depend on rates")
        columns = []
        for i in range(self.e):
            dR = ca.jacobian(ca.vec(R), s[i]).reshape((3, 3))
            columns.append(ca.vertcat(ca.jacobian(self._position, s[i]), _vee(ca.mtimes(dR, R.T))))
        self._T = ca.horzcat(*columns) if columns else ca.SX(6, 0)
        self._Tdot_sdot = ca.jtimes(ca.mtimes(self._T, sd), s, sd) if self.e else ca.SX(6, 1)
        wl = self.spec.weight_linear
        wa = self.spec.weight_angular
        w_lin = self._expr(wl) if wl is not None else ca.SX(1.0)
        w_ang = self._expr(wa) if wa is not None else ca.SX(1.0)
        self._W = ca.diag(ca.vertcat(w_lin, w_lin, w_lin, w_ang, w_ang, w_ang))

    def _pseudo_terms(self) -> tuple[ca.SX, ca.SX]:
        """W T (TᵀWT)⁻¹ and the projector P = I − W T (TᵀWT)⁻¹ Tᵀ onto ker Tᵀ."""
        T, W = self._T, self._W
        if self.e == 0:
            return ca.SX(6, 0), ca.SX.eye(6)
        WT = ca.mtimes(W, T)
        pinv_t = ca.mtimes(WT, ca.solve(ca.mtimes(T.T, WT), ca.SX.eye(self.e)))
        return pinv_t, ca.SX.eye(6) - ca.mtimes(pinv_t, T.T)

    def _build_forces(self) -> None:
        spec = self.spec
        pinv_t, projector = self._pseudo_terms()
        if spec.reaction is not None:
            self.reaction_names = tuple(spec.reaction)
            cols = [self._column(c) for c in spec.reaction.values()]
            self._Y_R = ca.horzcat(*cols) if cols else ca.SX(6, 0)
            self.reaction_selection: tuple[int, ...] | None = None
        else:
            n_r = 6 - self.e
            self.reaction_names = tuple(f"r{i + 1}" for i in range(n_r))
            P0 = np.array(
                ca.Function("P", [self._s, self._sd, self._p], [projector])(
                    self.s0, self.sdot0, self.p_values)
            )
            if not np.all(np.isfinite(P0)):
                raise TaskFileError(spec.location, "the reaction directions Y_R cannot be "
                                    "computed at the initial state: T(s0) does not have full "
                                    "column rank (a coordinate does not move the contact pose, "
                                    "or two move it alike); fix environment.pose, or give "
                                    "environment.reaction explicitly")
            from scipy.linalg import qr  # only here: a computed Y_R needs a pivoted QR

            _, _, piv = qr(P0, pivoting=True)
            self.reaction_selection = tuple(sorted(int(i) for i in piv[:n_r]))
            sel = list(self.reaction_selection)
            self._Y_R = projector[:, sel] if n_r else ca.SX(6, 0)
        if spec.active is not None:
            self.active_names = tuple(spec.active)
            cols = [self._column(c) for c in spec.active.values()]
            self._Y_A = ca.horzcat(*cols) if cols else ca.SX(6, 0)
        else:
            self.active_names = tuple(f"lambda_{n}" for n in self.names_D)
            self._Y_A = pinv_t[:, self.k:] if self.d else ca.SX(6, 0)
        for name, Y in (("reaction", self._Y_R), ("active", self._Y_A)):
            if ca.depends_on(Y, self._sd):
                raise TaskFileError(spec.location,
                                    f"the {name} directions must not depend on rates")
        self.force_names = self.active_names + self.reaction_names

    def _build_dynamics(self) -> None:
        spec, d, k = self.spec, self.d, self.k
        sD, sdD = self._s[k:], self._sd[k:]
        lag = spec.lagrangian
        if self.object is not None and spec.urdf is not None:
            self._build_object_dynamics(spec.urdf.force)
            return
        if d == 0 or lag is None:
            self._B_E, self._n_E = ca.SX(0, 0), ca.SX(0, 1)
            self._K_E = self._P_E = self._dissipated_power = ca.SX(0.0)
            return
        K, P, R = (self._expr(x) for x in (lag.kinetic, lag.potential, lag.dissipation))
        s_K, sd_K = self._s[:k], self._sd[:k]
        for what, x, e in (("kinetic", K, lag.kinetic), ("potential", P, lag.potential),
                           ("dissipation", R, lag.dissipation)):
            if k and (ca.depends_on(x, s_K) or ca.depends_on(x, sd_K)):
                raise TaskFileError(e.location, f"the {what} energy must be a function of "
                                    f"{', '.join(self.names_D)} and their rates only, never of "
                                    f"the kinematic coordinates {', '.join(self.names_K)}")
        if ca.depends_on(P, sdD):
            raise TaskFileError(lag.potential.location, "the potential energy must not depend on "
                                "rates")
        B = ca.hessian(K, sdD)[0]
        if ca.depends_on(B, sdD):
            raise TaskFileError(lag.kinetic.location, "the kinetic energy must be quadratic in the "
                                "rates (its Hessian in the rates depends on the rates)")
        sd_zero = {f"{n}_dot": 0.0 for n in self.names_D}
        lin = ca.substitute(ca.vertcat(K, ca.gradient(K, sdD)), sdD, ca.SX.zeros(d))
        probe = ca.Function("probe", [self._s, self._p], [lin])(self.s0, self.p_values)
        if np.max(np.abs(np.array(probe))) > 1e-12:
            raise TaskFileError(lag.kinetic.location, "the kinetic energy must be quadratic in the "
                                f"rates: it has a constant or linear term at {sd_zero}")
        extra = ca.SX.zeros(d)
        for name, e in lag.force.items():
            extra[self.names_D.index(name)] = self._expr(e)
        dK_dsd = ca.gradient(K, sdD)
        c_E = ca.mtimes(ca.jacobian(dK_dsd, sD), sdD) - ca.gradient(K, sD)
        dR = ca.gradient(R, sdD)
        # A singular B_E leaves (14b) without a solution: refused here. An indefinite one is
        # a model that exists but is not physical: the check BE_min_eigenvalue reports it.
        B0 = np.array(ca.Function("B_E", [self._s, self._p], [B])(self.s0, self.p_values))
        if not np.all(np.isfinite(B0)):
            raise TaskFileError(lag.kinetic.location, "the environment's inertia B_E = "
                                "∂²K/∂ṡ_D² overflows at the initial state: the kinetic "
                                "energy's coefficients are too large")
        with np.errstate(over="ignore", invalid="ignore"):
            eig = np.abs(np.linalg.eigvalsh(0.5 * B0 + 0.5 * B0.T))  # no overflow at 1e308
        if not eig.min() > 1e-12 * max(1.0, float(eig.max())):
            raise TaskFileError(lag.kinetic.location, "the environment's inertia B_E = "
                                "∂²K/∂ṡ_D² is singular at the initial state, or its "
                                "eigenvalues span more than 12 decades (eigenvalues "
                                f"[{', '.join(f'{x:.6g}' for x in eig)}]): every dynamic "
                                "coordinate needs a mass or an inertia in the kinetic energy")
        self._B_E = B
        self._n_E = c_E + ca.gradient(P, sD) + dR - extra
        self._K_E, self._P_E = K, P
        self._dissipated_power = ca.dot(sdD, dR - extra)

    def _build_object_dynamics(self, force: Mapping[str, Expr]) -> None:
        """B_E, n_E (14b) and the energies from the object's URDF (urdf_environment)."""
        terms = self._object_terms
        extra = ca.SX.zeros(self.d)
        for name, e in force.items():
            extra[self.names_D.index(name)] = self._expr(e)
        B0 = np.array(ca.Function("B_E", [self._s, self._p], [terms.B_E])(self.s0,
                                                                          self.p_values))
        eig = np.linalg.eigvalsh(0.5 * (B0 + B0.T))
        if not eig.min() > 1e-12 * max(1.0, float(eig.max())):
            moving = ", ".join(self.names_D)
            raise TaskFileError(self.spec.urdf.location if self.spec.urdf else None,
                                "the object's inertia B_E is singular at the initial state "
                                f"(eigenvalues [{', '.join(f'{x:.6g}' for x in eig)}]): every "
                                f"dynamic joint ({moving}) must move a link with mass or "
                                "inertia (<inertial> in the URDF)")
        self._B_E = terms.B_E
        self._n_E = terms.n_E - extra
        self._K_E, self._P_E = terms.kinetic, terms.potential
        self._dissipated_power = ca.dot(self._sd[self.k:], terms.dissipated - extra)

    # -- evaluation ---------------------------------------------------------------------------

    def terms(self, s: ArrayLike, sdot: ArrayLike) -> EnvironmentTerms:
        """T, Ṫṡ, Y_R, Y_A, B_E, n_E and Γ(s) at (s, ṡ) (5)–(6), (8), (14b), (16)."""
        flat = self._terms_eval(s, sdot, self.p_values)
        if not np.all(np.isfinite(flat)):
            self._raise_not_finite(flat, s, sdot)
        out = []
        i = 0
        for j, (rows, cols) in enumerate(self._shapes):
            block = flat[i:i + rows * cols]
            out.append(block if j in _VECTORS else block.reshape((rows, cols), order="F"))
            i += rows * cols
        return EnvironmentTerms(*out)

    def terms_batch(self, s: ArrayLike, sdot: ArrayLike) -> EnvironmentTerms:
        """:meth:`terms` at N states at once: ``s``, ``sdot`` are (N, e); every field gets a
        leading axis of N (one evaluation of the compiled function over the N states)."""
        S = np.atleast_2d(np.asarray(s, dtype=float))
        n = len(S)
        x = np.vstack((S.T, np.atleast_2d(np.asarray(sdot, dtype=float)).T,
                       np.repeat(self.p_values[:, None], n, axis=1)))
        flat = self._terms_batch(x)  # one state a row
        bad = np.flatnonzero(~np.isfinite(flat).all(axis=1))
        if bad.size:
            i = int(bad[0])
            self._raise_not_finite(flat[i], S[i], x[self.e:2 * self.e, i])
        out, i = [], 0
        for j, (rows, cols) in enumerate(self._shapes):
            block = flat[:, i:i + rows * cols]
            out.append(block if j in _VECTORS else
                       block.reshape((n, cols, rows)).transpose(0, 2, 1))  # column-major
            i += rows * cols
        return EnvironmentTerms(*out)

    def first_non_finite(self, s: ArrayLike, sdot: ArrayLike) -> NonFinite | None:
        """The first expression (or derivative) that is NaN/inf over states ``s``, ``sdot``.

        ``s`` and ``sdot`` are (N, e), one state a row (or one state of e values). The states
        are taken in order, and at each the expressions in the order of the file; evaluated
        in batches of :data:`MAX_CHECK_SAMPLES` states.
        """
        states = np.column_stack((np.atleast_2d(np.asarray(s, dtype=float)),
                                  np.atleast_2d(np.asarray(sdot, dtype=float))))
        total = self._expected.sum()
        for start in range(0, len(states), MAX_CHECK_SAMPLES):
            chunk = states[start:start + MAX_CHECK_SAMPLES]
            n = len(chunk)
            p = np.repeat(self.p_values[:, None], n, axis=1)
            bad = np.flatnonzero(self._total_batch(np.vstack((chunk.T, p)))[:, 0] != total)
            if bad.size:
                return self._describe(start + int(bad[0]), chunk[bad[0]])
        return None

    def _describe(self, sample: int, state: NDArray[np.float64]) -> NonFinite:
        """The first part (value, 1st or 2nd derivatives of a field) not finite at ``state``."""
        x = np.concatenate((state, self.p_values))
        counts = np.asarray(self._counts_fn(x), dtype=float).ravel()
        i, order = self._checked[int(np.argmax(counts != self._expected))]
        field = self._fields[i]
        probe = ca.Function("probe", [ca.vertcat(self._s, self._sd, self._p)],
                            [field.parts[order]])
        values = np.asarray(probe(x), dtype=float).ravel()
        entry = int(np.argmax(~np.isfinite(values)))
        text = f"'{field.expr.text}'"
        what = text if order == 0 else f"the derivative {field.labels[order - 1][entry]} of {text}"
        return NonFinite(field.expr, sample, what, float(values[entry]))

    def state_text(self, s: ArrayLike, sdot: ArrayLike) -> str:
        """``s_D = 0.5, s_D_dot = 1`` for messages."""
        return ", ".join(f"{n} = {v:.6g}" for n, v in zip(
            (*self.names, *(f"{n}_dot" for n in self.names)),
            np.concatenate((np.ravel(s), np.ravel(sdot))), strict=True))

    def non_finite_error(self, finding: NonFinite, s: ArrayLike, sdot: ArrayLike,
                         when: str | None = None) -> NonFiniteError:
        """The error of ``finding`` at (s, ṡ), blamed on its expression; ``when``: 'at ...'."""
        state = self.state_text(s, sdot)
        where = f"at {state}" if when is None else f"{when} ({state})"
        return NonFiniteError(
            finding.expr.location, f"{finding.what} is {finding.value} {where}: {NON_FINITE_HINT}",
            tuple(float(x) for x in np.ravel(s)), tuple(float(x) for x in np.ravel(sdot)))

    def _raise_not_finite(self, flat: NDArray[np.float64], s: ArrayLike, sdot: ArrayLike) -> None:
        """Name the expression that is NaN/inf (else the quantity), where it is, and the state."""
        finding = self.first_non_finite(np.ravel(s), np.ravel(sdot))  # one state
        if finding is not None:
            raise self.non_finite_error(finding, s, sdot)
        spec = self.spec
        lag = spec.lagrangian.location if spec.lagrangian else spec.location
        sources = [("T(s) = ∂v/∂ṡ", spec.pose.location), ("Ṫṡ", spec.pose.location),
                   ("Y_R", spec.location), ("Y_A", spec.location),
                   ("B_E (the kinetic energy's Hessian)", lag), ("n_E", lag),
                   ("pose position", spec.pose.location), ("pose rotation", spec.pose.location)]
        i, bad = 0, sources[0]
        for source, (rows, cols) in zip(sources, self._shapes, strict=True):
            if not np.all(np.isfinite(flat[i:i + rows * cols])):
                bad = source
                break
            i += rows * cols
        what, location = bad
        raise NonFiniteError(
            location, f"{what} is not finite (NaN or inf) at {self.state_text(s, sdot)}, "
            "though every expression of the environment and its derivatives are finite "
            "there: a matrix to invert is singular (the weights, TᵀWT) or a sum overflows",
            tuple(float(x) for x in np.ravel(s)), tuple(float(x) for x in np.ravel(sdot)))

    def energy(self, s: ArrayLike, sdot: ArrayLike) -> EnvironmentEnergy:
        """K_E, P_E [J] and the power dissipated by R_E and extra forces [W] (10b).

        Raises:
            NonFiniteError: one is NaN or inf at a finite state (blamed on its expression).
        """
        values = self._energy_eval(s, sdot, self.p_values)
        if not np.all(np.isfinite(values)) and np.all(np.isfinite(np.concatenate(
                (np.ravel(s), np.ravel(sdot))))):
            finding = self.first_non_finite(np.ravel(s), np.ravel(sdot))  # one state
            if finding is not None:
                raise self.non_finite_error(finding, s, sdot)
        k, p, w = values
        return EnvironmentEnergy(float(k), float(p), float(w))

    def energy_batch(self, s: ArrayLike, sdot: ArrayLike) -> NDArray[np.float64]:
        """:meth:`energy` at N states (N, e) at once: (N, 3) K_E, P_E [J], dissipated power
        [W], one evaluation of the function over the N states."""
        S, Sd = np.atleast_2d(np.asarray(s, dtype=float)), np.atleast_2d(np.asarray(sdot,
                                                                                    dtype=float))
        n = len(S)
        x = np.vstack((S.T, Sd.T, np.repeat(self.p_values[:, None], n, axis=1)))
        values = self._energy_batch(x)  # one state a row
        for i in np.flatnonzero(~np.isfinite(values).all(axis=1)):
            self.energy(S[i], Sd[i])  # raises where the state is finite
        return values

    def symbolic_terms(self) -> SymbolicTerms:
        """The expressions behind :meth:`terms`, in the symbols :attr:`s_symbol`, ṡ and
        :attr:`p_symbol` (whose values are :attr:`p_values`)."""
        return SymbolicTerms(self._T, self._Tdot_sdot, self._Y_R, self._Y_A, self._B_E,
                             self._n_E, self._position, self._rotation, self._dissipated_power)

    @property
    def symbols(self) -> dict[str, ca.SX]:
        """Parameters (entries of :attr:`p_symbol`), coordinates and their rates, by name."""
        return dict(self._symbols)

    @property
    def s_symbol(self) -> ca.SX:
        """The CasADi symbol of s."""
        return self._s

    @property
    def sdot_symbol(self) -> ca.SX:
        """The CasADi symbol of ṡ."""
        return self._sd

    @property
    def p_symbol(self) -> ca.SX:
        """The CasADi symbol of the parameters, in the order of :attr:`parameter_names`."""
        return self._p
