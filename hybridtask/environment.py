"""The environment: parameterization Γ(s) and its dynamics (paper §II–III, SPEC §2–3).

From the task's expressions, CasADi builds once, by automatic differentiation:

- T(s) = ∂v/∂ṡ (5), split [T_K T_D] (6), and Ṫṡ exactly (``jtimes``);
- Y_R(s), a basis of ker Tᵀ (8)–(9), named in the file or computed smoothly;
- Y_A(s), active directions (16)–(21), named or the D-columns of Tᵀ's W-pseudoinverse;
- B_E(s_D) and n_E(s_D, ṡ_D) of (14b) from K_E, P_E, R_E and extra forces.

All of it is one compiled function of (s, ṡ); :meth:`EnvironmentModel.terms` evaluates it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybridtask.buffered import BufferedFunction
from hybridtask.errors import TaskFileError
from hybridtask.taskfile.expressions import evaluate_constant, parse_expression
from hybridtask.taskfile.spec import EnvironmentSpec, Expr

__all__ = [
    "EnvironmentEnergy",
    "EnvironmentModel",
    "EnvironmentTerms",
    "SymbolicTerms",
    "elementary_rotation",
]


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


def _column(exprs: tuple[Expr, ...], symbols: Mapping[str, ca.SX]) -> ca.SX:
    return ca.vertcat(*[parse_expression(x, symbols) for x in exprs])


class EnvironmentModel:
    """The environment of a task, with every quantity of §II–III as a CasADi function.

    Args:
        spec: the environment section of the task.
        parameters: the task's parameters (numbers), substituted as constants.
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
        sym: dict[str, ca.SX] = {p: ca.SX(v) for p, v in self.parameters.items()}
        for i, name in enumerate(self.names):
            sym[name] = self._s[i]
            sym[f"{name}_dot"] = self._sd[i]
        self._symbols = sym
        self._build_kinematics()
        self._build_forces()
        self._build_dynamics()
        outputs = [self._T, self._Tdot_sdot, self._Y_R, self._Y_A, self._B_E, self._n_E,
                   self._position, self._rotation]
        self._shapes = [o.shape for o in outputs]
        flat = ca.densify(ca.vertcat(*[ca.vec(o) for o in outputs]))
        x = ca.vertcat(self._s, self._sd)
        self._terms_fn = ca.Function("environment_terms", [x], [flat])
        self._energy_fn = ca.Function(
            "environment_energy", [x],
            [ca.densify(ca.vertcat(self._K_E, self._P_E, self._dissipated_power))],
        )
        self._terms_eval = BufferedFunction(self._terms_fn)
        self._energy_eval = BufferedFunction(self._energy_fn)

    # -- construction -------------------------------------------------------------------------

    def _build_kinematics(self) -> None:
        pose = self.spec.pose
        s, sd = self._s, self._sd
        self._position = _column(pose.position, self._symbols)
        R = ca.SX.eye(3)
        for rot in pose.rotation:
            R = ca.mtimes(R, elementary_rotation(rot.axis, parse_expression(rot.angle,
                                                                             self._symbols)))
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
        w_lin = parse_expression(wl, self._symbols) if wl is not None else ca.SX(1.0)
        w_ang = parse_expression(wa, self._symbols) if wa is not None else ca.SX(1.0)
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
            cols = [_column(c, self._symbols) for c in spec.reaction.values()]
            self._Y_R = ca.horzcat(*cols) if cols else ca.SX(6, 0)
            self.reaction_selection: tuple[int, ...] | None = None
        else:
            n_r = 6 - self.e
            self.reaction_names = tuple(f"r{i + 1}" for i in range(n_r))
            P0 = np.array(
                ca.Function("P", [self._s, self._sd], [projector])(self.s0, self.sdot0)
            )
            from scipy.linalg import qr  # only here: a computed Y_R needs a pivoted QR

            _, _, piv = qr(P0, pivoting=True)
            self.reaction_selection = tuple(sorted(int(i) for i in piv[:n_r]))
            sel = list(self.reaction_selection)
            self._Y_R = projector[:, sel] if n_r else ca.SX(6, 0)
        if spec.active is not None:
            self.active_names = tuple(spec.active)
            cols = [_column(c, self._symbols) for c in spec.active.values()]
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
        if d == 0 or lag is None:
            self._B_E, self._n_E = ca.SX(0, 0), ca.SX(0, 1)
            self._K_E = self._P_E = self._dissipated_power = ca.SX(0.0)
            return
        K = parse_expression(lag.kinetic, self._symbols)
        P = parse_expression(lag.potential, self._symbols)
        R = parse_expression(lag.dissipation, self._symbols)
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
        probe = ca.Function("probe", [self._s], [lin])(self.s0)
        if np.max(np.abs(np.array(probe))) > 1e-12:
            raise TaskFileError(lag.kinetic.location, "the kinetic energy must be quadratic in the "
                                f"rates: it has a constant or linear term at {sd_zero}")
        extra = ca.SX.zeros(d)
        for name, e in lag.force.items():
            extra[self.names_D.index(name)] = parse_expression(e, self._symbols)
        dK_dsd = ca.gradient(K, sdD)
        c_E = ca.mtimes(ca.jacobian(dK_dsd, sD), sdD) - ca.gradient(K, sD)
        dR = ca.gradient(R, sdD)
        self._B_E = B
        self._n_E = c_E + ca.gradient(P, sD) + dR - extra
        self._K_E, self._P_E = K, P
        self._dissipated_power = ca.dot(sdD, dR - extra)

    # -- evaluation ---------------------------------------------------------------------------

    def terms(self, s: ArrayLike, sdot: ArrayLike) -> EnvironmentTerms:
        """T, Ṫṡ, Y_R, Y_A, B_E, n_E and Γ(s) at (s, ṡ) (5)–(6), (8), (14b), (16)."""
        flat = self._terms_eval(s, sdot)
        if not np.all(np.isfinite(flat)):
            self._raise_not_finite(flat, s, sdot)
        out = []
        i = 0
        for j, (rows, cols) in enumerate(self._shapes):
            block = flat[i:i + rows * cols]
            out.append(block if j in _VECTORS else block.reshape((rows, cols), order="F"))
            i += rows * cols
        return EnvironmentTerms(*out)

    def _raise_not_finite(self, flat: NDArray[np.float64], s: ArrayLike, sdot: ArrayLike) -> None:
        """Name the quantity that is NaN/inf, where it is declared, and the state."""
        spec = self.spec
        sources = [("T(s) = ∂v/∂ṡ", spec.pose.location), ("Ṫṡ", spec.pose.location),
                   ("Y_R", spec.location), ("Y_A", spec.location),
                   ("B_E (the kinetic energy's Hessian)", spec.lagrangian.location
                    if spec.lagrangian else spec.location),
                   ("n_E", spec.lagrangian.location if spec.lagrangian else spec.location),
                   ("pose position", spec.pose.location), ("pose rotation", spec.pose.location)]
        i, bad = 0, sources[0]
        for source, (rows, cols) in zip(sources, self._shapes, strict=True):
            if not np.all(np.isfinite(flat[i:i + rows * cols])):
                bad = source
                break
            i += rows * cols
        what, location = bad
        culprit = self._undefined_expression(s, sdot)
        if culprit is not None:
            location, what = culprit.location, f"'{culprit.text}' (or its derivative)"
        state = ", ".join(f"{n} = {v:.6g}" for n, v in zip(
            (*self.names, *(f"{n}_dot" for n in self.names)),
            np.concatenate((np.ravel(s), np.ravel(sdot))), strict=True))
        raise TaskFileError(location, f"{what} is not finite (NaN or inf) at {state}: an "
                            "expression is undefined there (a square root or logarithm of a "
                            "negative number, a division by zero, an overflow)")

    def _expressions(self) -> list[Expr]:
        """Every expression of the environment, in the order of the file."""
        spec = self.spec
        out = [*spec.pose.position, *(r.angle for r in spec.pose.rotation)]
        for columns in (spec.reaction, spec.active):
            for column in (columns or {}).values():
                out.extend(column)
        out.extend(x for x in (spec.weight_linear, spec.weight_angular) if x is not None)
        if spec.lagrangian is not None:
            lag = spec.lagrangian
            out.extend((lag.kinetic, lag.potential, lag.dissipation, *lag.force.values()))
        return out

    def _undefined_expression(self, s: ArrayLike, sdot: ArrayLike) -> Expr | None:
        """The first expression whose value or gradient is not finite at (s, ṡ)."""
        x = ca.vertcat(self._s, self._sd)
        point = np.concatenate((np.ravel(s), np.ravel(sdot)))
        for expr in self._expressions():
            value = parse_expression(expr, self._symbols)
            probe = ca.vertcat(value, ca.gradient(value, x), ca.vec(ca.hessian(value, x)[0]))
            fn = ca.Function("probe", [x], [ca.densify(probe)])
            if not np.all(np.isfinite(np.asarray(fn(point)))):
                return expr
        return None

    def energy(self, s: ArrayLike, sdot: ArrayLike) -> EnvironmentEnergy:
        """K_E, P_E [J] and the power dissipated by R_E and extra forces [W] (10b)."""
        k, p, w = self._energy_eval(s, sdot)
        return EnvironmentEnergy(float(k), float(p), float(w))

    def symbolic_terms(self) -> SymbolicTerms:
        """The expressions behind :meth:`terms`, in the symbols :attr:`s_symbol`, ṡ."""
        return SymbolicTerms(self._T, self._Tdot_sdot, self._Y_R, self._Y_A, self._B_E,
                             self._n_E, self._position, self._rotation, self._dissipated_power)

    @property
    def symbols(self) -> dict[str, ca.SX]:
        """Parameters (constants), coordinates and their ``_dot`` rates, by name."""
        return dict(self._symbols)

    @property
    def s_symbol(self) -> ca.SX:
        """The CasADi symbol of s."""
        return self._s

    @property
    def sdot_symbol(self) -> ca.SX:
        """The CasADi symbol of ṡ."""
        return self._sd
