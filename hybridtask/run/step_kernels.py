"""One compiled function per stage of a sample: the hybrid law, and a whole integration step.

:mod:`hybridtask.model.coupled_kernels` takes the robot's terms from Pinocchio (called from
Python) and costs several Python round trips per sample. Here the robot's terms are CasADi
expressions too (:mod:`hybridtask.model.robot_terms`), so

- :meth:`SampleKernels.control` is the hybrid law (33)/(39) at a state: robot terms,
  environment terms, m, Q, the mix of (14b), the right side and the closed-form torques;
- :meth:`SampleKernels.step` is one zero-order-hold RK4 step of (26)–(29) with its work
  terms and the restoration of the coupling (one Gauss–Newton step on Γ(s) − k(q), then
  J q̇ = T ṡ, unless drift control is off), ending at the next sample's state;

each a single call into CasADi (compiled to C when gcc is there). Tests assert they equal
the step-by-step path (Pinocchio + :mod:`hybridtask.model.coupled_kernels` + the RK4 of
``tests/integration_oracle.py``).
"""

from __future__ import annotations

import copy
import itertools
from collections.abc import Callable, Sequence
from typing import NamedTuple, TypeVar

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybridtask.model.buffered import BufferedFunction
from hybridtask.model.coupled_kernels import ControlKernelOutput, CoupledKernels, ForwardDynamics
from hybridtask.model.robot_terms import (
    compiled_functions,
    placed_robot_function,
    placement_size,
)
from hybridtask.model.system import ContactSystem
from hybridtask.run.state import State, Work

__all__ = ["Chain", "ChainOutput", "HybridChain", "PlantChain", "SampleKernels", "StepOutput"]

Array = NDArray[np.float64]
Sym = TypeVar("Sym", ca.SX, ca.MX)


class StepOutput(NamedTuple):
    """One step: the next sample's state (coupling restored) and what the step did."""

    state: State
    start: ForwardDynamics  # at the step's start, under u
    work: Work
    mean_sddot: Array  # (ṡ(t + h) − ṡ(t)) / h, the step's mean acceleration
    drift: float  # ‖(Γ(s) − k(q))‖ (position; rotation vector) left by the step, restored
    velocity_residual: float  # ‖J q̇ − T ṡ‖ (15) at the step's end
    finite: bool  # every output finite (else the model is singular over the step)


def _least_norm(J: Sym, v: Sym) -> Sym:
    if isinstance(J, ca.MX):  # solved in SX: a singular J gives inf or NaN, not an error
        Js, vs = ca.SX.sym("J", *J.shape), ca.SX.sym("v", *v.shape)
        return ca.Function("least_norm", [Js, vs], [_least_norm(Js, vs)])(J, v)
    if J.shape[0] == J.shape[1]:
        return ca.solve(J, v)
    return ca.mtimes(J.T, ca.solve(ca.mtimes(J, J.T), v))


def _vee(W: Sym) -> Sym:
    S = 0.5 * (W - W.T)
    return ca.vertcat(S[2, 1], S[0, 2], S[1, 0])


class _Call:
    """A buffered CasADi function whose output is split into blocks (views of one copy)."""

    def __init__(self, fn: ca.Function, sizes: list[int]) -> None:
        self.fn = fn
        self._call = BufferedFunction(fn)
        bounds = np.cumsum([0, *sizes]).tolist()
        self.slices = [slice(a, b) for a, b in itertools.pairwise(bounds)]
        self.finite = True

    def __call__(self, *inputs: ArrayLike) -> list[Array]:
        res = self._call(*inputs)  # one copy; the blocks are views of it
        self.finite = bool(np.isfinite(res).all())
        return [res[sl] for sl in self.slices]


class SampleKernels:
    """The fused per-sample functions for one system, mode mix and objective."""

    def __init__(self, system: ContactSystem, motion_mask: ArrayLike, objective: str, *,
                 compile_c: bool = True, with_control: bool = True,
                 drift_control: bool = True, with_measurement: bool = False) -> None:
        """``drift_control``: each step ends on the coupling (else it only measures its
        drift); ``with_control``: also the hybrid law's function; ``with_measurement``: also
        the force measurement of :class:`HybridChain`."""
        robot, env = system.robot, system.environment
        n, e, k, d = robot.n, env.e, env.k, env.d
        self.n, self.e, self.k, self.d = n, e, k, d
        self.coupled = CoupledKernels(env, n, motion_mask, objective)
        rob = placed_robot_function(robot.unplaced_model, robot.parent_frame_id)
        sym = env.symbolic_terms()
        # The task's numbers are inputs, never constants in the code: the environment's
        # parameters p, the robot's base, tool, damping and armature r.
        p, r = env.p_symbol, ca.SX.sym("placement", placement_size(n))
        self._n_p = int(p.numel())
        self._p = np.concatenate((env.p_values, robot.placement))
        env_fn = ca.Function("env", [env.s_symbol, env.sdot_symbol, p],
                             [sym.T, sym.position, sym.rotation])
        # Γ(s), T and Y_R at the sample, for the checks (11), (15) and Remark 7
        self._env_terms = ca.Function("env_checks", [env.s_symbol, env.sdot_symbol, p],
                                      [sym.T, sym.position, sym.rotation, sym.Y_R])
        control_fn = self.coupled._control.function
        forward_fn = self.coupled._forward.function

        def robot_in(q: Sym, qd: Sym, s: Sym, sd: Sym, r: Sym) -> list[Sym]:
            B, nv, J, Jdq, _, _ = rob(q, qd, r)
            return [ca.vec(B), nv, ca.vec(J), Jdq, s, sd]

        def pose(q: Sym, r: Sym) -> tuple[Sym, Sym, Sym]:
            """J and the pose (position, rotation) of C at q."""
            _, _, J, _, position, rotation = rob(q, ca.DM.zeros(n), r)
            return J, position, rotation

        # The step's graph (MX) calls the robot's and the forward dynamics' functions instead of
        # inlining them 6 and 4 times (SX): for crank_free_knob, a third of the C code, a
        # quarter of gcc's time, 8 % faster. The step first: the longer to compile, it starts
        # first.
        fns = [self._build_step(pose, env_fn, forward_fn, robot_in, drift_control)]
        if with_control:
            fns.append(self._build_control(pose, control_fn, robot_in, p, r))
        if with_measurement:
            Y = ca.Function("Y", [env.s_symbol, env.sdot_symbol, p],
                            [ca.horzcat(sym.Y_A, sym.Y_R)])
            fns.append(self._build_measurement(forward_fn, robot_in, Y, p, r))
        compiled = compiled_functions(fns) if compile_c else fns
        self._step = _Call(compiled[0], self._step_sizes)
        self._chains: dict[int, Chain] = {}
        self._repeats: dict[int, tuple[BufferedFunction, int]] = {}
        if with_control:
            self._control = _Call(compiled[1], self._control_sizes)
        if with_measurement:
            self._measurement: ca.Function = compiled[-1]

    def rebound(self, system: ContactSystem) -> SampleKernels:
        """These kernels with the numbers of ``system``, a system of the same structure
        (:func:`hybridtask.run.kernel_cache.structure_key`): nothing is built or compiled."""
        new = copy.copy(self)
        new._p = np.concatenate((system.environment.p_values, system.robot.placement))
        new.coupled = self.coupled.rebound(system.environment)
        new._chains = {n: chain.rebound(new._p) for n, chain in self._chains.items()}
        return new

    def _build_control(self, pose: Callable[..., tuple[ca.SX, ca.SX, ca.SX]],
                       control_fn: ca.Function, robot_in: Callable[..., list[ca.SX]],
                       p: ca.SX, r: ca.SX) -> ca.Function:
        """The hybrid law at (q, q̇, s, ṡ), plus J and k(q) for the checks."""
        n, e, d = self.n, self.e, self.d
        q, qd = ca.SX.sym("q", n), ca.SX.sym("qd", n)
        s, sd = ca.SX.sym("s", e), ca.SX.sym("sd", e)
        extra = [ca.SX.sym("s_ref", e), ca.SX.sym("sd_ref", e), ca.SX.sym("sdd_ref", e),
                 ca.SX.sym("gains", 2), ca.SX.sym("lam_A", d), ca.SX.sym("lam_R", 6 - e)]
        w = ca.SX.sym("objective_inputs", self.coupled.objective.input_size(n))
        ctl = control_fn(ca.vertcat(*robot_in(q, qd, s, sd, r), *extra, q, qd, w, p))
        J0, p0, R0 = pose(q, r)
        env = self._env_terms(s, sd, p)
        outs = [ctl, ca.vec(J0), p0, ca.vec(R0), *(ca.vec(x) for x in env)]
        self._control_sizes = [int(o.numel()) for o in outs]
        self._ctl_layout = [(o if o[1] > 1 else (o[0],))
                            for o in self.coupled._control.shapes]
        return ca.Function("hybrid_law_sample", [ca.vertcat(q, qd, s, sd, *extra, w, p, r)],
                           [ca.densify(ca.vertcat(*outs))], {"cse": True})

    def _build_measurement(self, forward_fn: ca.Function, robot_in: Callable[..., list[ca.SX]],
                           Y: ca.Function, p: ca.SX, r: ca.SX) -> ca.Function:
        """The hybrid controller's force measurement: the wrench F (25) at (q, q̇, s, ṡ) under
        u, seen through another model's Y = [Y_A Y_R] at s (least squares, by QR)."""
        n, e, k = self.n, self.e, self.k
        q, qd = ca.SX.sym("q", n), ca.SX.sym("qd", n)
        s, sd, u = ca.SX.sym("s", e), ca.SX.sym("sd", e), ca.SX.sym("u", n)
        p_model = ca.SX.sym("p_model", self._n_p)
        out = forward_fn(ca.vertcat(*robot_in(q, qd, s, sd, r), u, p))
        F = out[n + e + 6 - k:n + e + 12 - k]
        if k == 6:
            lam = ca.SX(0, 1)
        else:
            Qy, Ry = ca.qr(Y(s, sd, p_model))
            lam = ca.solve(Ry, ca.mtimes(Qy.T, F))
        return ca.Function("measured_lambda", [ca.vertcat(q, qd, s, sd, u, p, r, p_model)],
                           [ca.densify(lam)], {"cse": True})

    def _build_step(self, pose: Callable[..., tuple[ca.MX, ca.MX, ca.MX]],
                    env_fn: ca.Function, forward_fn: ca.Function,
                    robot_in: Callable[..., list[ca.MX]], restore: bool) -> ca.Function:
        """One RK4 step with u held, its work terms, the coupling restored if ``restore``."""
        n, e, k = self.n, self.e, self.k
        q, qd = ca.MX.sym("q", n), ca.MX.sym("qd", n)
        s, sd = ca.MX.sym("s", e), ca.MX.sym("sd", e)
        u, h = ca.MX.sym("u", n), ca.MX.sym("h")
        p, r = ca.MX.sym("p", self._n_p), ca.MX.sym("placement", placement_size(n))
        D = r[12:12 + n]  # the joints' viscous damping (placed_robot_function's layout)

        def stage(xq: ca.MX, xqd: ca.MX, xs: ca.MX, xsd: ca.MX) -> tuple[ca.MX, ...]:
            out = forward_fn(ca.vertcat(*robot_in(xq, xqd, xs, xsd, r), u, p))
            qdd, sdd = out[:n], out[n:n + e]
            lam = out[n + e:n + e + 6 - k]
            F = out[n + e + 6 - k:n + e + 12 - k]
            power = ca.vertcat(ca.dot(u, xqd), ca.dot(xqd, D * xqd), out[-2], out[-1])
            return qdd, sdd, lam, F, power

        a1, b1, lam1, F1, p1 = stage(q, qd, s, sd)
        q2, qd2, s2, sd2 = q + h / 2 * qd, qd + h / 2 * a1, s + h / 2 * sd, sd + h / 2 * b1
        a2, b2, _, _, p2 = stage(q2, qd2, s2, sd2)
        q3, qd3, s3, sd3 = q + h / 2 * qd2, qd + h / 2 * a2, s + h / 2 * sd2, sd + h / 2 * b2
        a3, b3, _, _, p3 = stage(q3, qd3, s3, sd3)
        q4, qd4, s4, sd4 = q + h * qd3, qd + h * a3, s + h * sd3, sd + h * b3
        a4, b4, _, _, p4 = stage(q4, qd4, s4, sd4)
        q_new = q + h / 6 * (qd + 2 * qd2 + 2 * qd3 + qd4)
        qd_new = qd + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        s_new = s + h / 6 * (sd + 2 * sd2 + 2 * sd3 + sd4)
        sd_new = sd + h / 6 * (b1 + 2 * b2 + 2 * b3 + b4)
        work = h / 6 * (p1 + 2 * p2 + 2 * p3 + p4)
        # restore k(q) = Γ(s): one Gauss–Newton step on the world-frame pose error
        J_new, p_k, R_k = pose(q_new, r)
        T_new, p_G, R_G = env_fn(s_new, sd_new, p)
        error = ca.vertcat(p_G - p_k, _vee(ca.mtimes(R_G, R_k.T)))
        drift = ca.norm_2(error)  # the coupling error the step left, before its restoration
        J_end = J_new
        if restore:
            q_new = q_new + _least_norm(J_new, error)
            J_end, _, _ = pose(q_new, r)
            qd_new = qd_new + _least_norm(J_end, ca.mtimes(T_new, sd_new)
                                          - ca.mtimes(J_end, qd_new))
        # ‖J q̇ − T ṡ‖ (15) at the step's end (T at the end's s: restoration keeps s)
        velocity = ca.norm_2(ca.mtimes(J_end, qd_new) - ca.mtimes(T_new, sd_new))
        outs = [q_new, qd_new, s_new, sd_new, a1, b1, lam1, F1, work, (sd_new - sd) / h, drift,
                velocity]
        self._step_sizes = [int(o.numel()) for o in outs]
        name = "zoh_rk4_step" if restore else "zoh_rk4_step_free"
        return ca.Function(name, [ca.vertcat(q, qd, s, sd, u, h, p, r)],
                           [ca.densify(ca.vertcat(*outs))], {"cse": True})

    def control(self, x: State, s_ref: ArrayLike, sdot_ref: ArrayLike, sddot_ref: ArrayLike,
                kp: float, kd: float, lambda_A: ArrayLike, lambda_R: ArrayLike,
                objective_inputs: ArrayLike) -> tuple[ControlKernelOutput, dict[str, Array]]:
        """The hybrid law at x; also J, k(q), T, Γ(s) and Y_R there (for the checks)."""
        ctl, J, p, R, T, p_G, R_G, Y_R = self._control(
            x.q, x.qdot, x.s, x.sdot, s_ref, sdot_ref, sddot_ref, np.array([kp, kd]), lambda_A,
            lambda_R, objective_inputs, self._p)
        parts, j = [], 0
        for shape, size in zip(self._ctl_layout, self.coupled._control.sizes, strict=True):
            block = ctl[j:j + size]
            parts.append(block.reshape(shape, order="F") if len(shape) == 2 else block)
            j += size
        n, e = self.n, self.e
        return ControlKernelOutput(*parts), {
            "J": J.reshape((6, n), order="F"), "position": p,
            "rotation": R.reshape((3, 3), order="F"), "T": T.reshape((6, e), order="F"),
            "env_position": p_G, "env_rotation": R_G.reshape((3, 3), order="F"),
            "Y_R": Y_R.reshape((6, 6 - e), order="F")}

    def steps(self, x: State, u: ArrayLike, h: float, count: int
              ) -> tuple[State, ForwardDynamics, Array, float, float]:
        """``count`` RK4 steps of h [s] with u [N·m] held, one call: the state after them,
        the dynamics at x under u, their work (summed, :class:`Work`'s order) [J], the last
        step's drift and ‖J q̇ − T ṡ‖ (15) after it."""
        if count not in self._repeats:
            nx = 2 * self.n + 2 * self.e
            many = self.substeps(count)
            v = ca.MX.sym("v", self._step.fn.nnz_in(0))
            X_, Y_ = many(v[:nx], v[nx:])
            self._repeats[count] = (BufferedFunction(ca.Function(
                "steps_buffered", [v], [ca.vertcat(X_[:, -1], ca.vec(Y_))])), nx)
        call, nx = self._repeats[count]
        res = call(x.q, x.qdot, x.s, x.sdot, u, [h], self._p)
        Y = res[nx:].reshape((count, -1))
        n, e, d = self.n, self.e, self.d
        at = sum(self._step_sizes[4:8])
        state = State(res[:n], res[n:2 * n], res[2 * n:2 * n + e], res[2 * n + e:nx])
        y, a = Y[0], n + e + d  # q̈, s̈, λ_A, λ_R (6 − e), F (6)
        first = ForwardDynamics(y[:n], y[n:n + e], y[n + e:a], y[a:a + 6 - e],
                                y[a + 6 - e:a + 12 - e])
        return (state, first, Y[:, at:at + 4].sum(axis=0), float(Y[-1, -2]),
                float(Y[-1, -1]))

    def substeps(self, count: int) -> ca.Function:
        """``count`` RK4 steps: (x = (q, q̇, s, ṡ), c = (u, h, p, r)) ↦ (the state after each
        step, each step's other outputs), one column per step (a mapaccum of the step)."""
        nx = 2 * self.n + 2 * self.e
        xs = ca.MX.sym("x", nx)
        c = ca.MX.sym("c", self._step.fn.nnz_in(0) - nx)
        out = self._step.fn(ca.vertcat(xs, c))
        return ca.Function("step", [xs, c], [out[:nx], out[nx:]]).mapaccum("steps", count)

    def chain(self, samples: int) -> Chain:
        """The law, the torques and the step for ``samples`` consecutive samples, one call."""
        if samples not in self._chains:
            self._chains[samples] = Chain(self, samples)
        return self._chains[samples]

    def step(self, x: State, u: ArrayLike, h: float) -> StepOutput:
        """One RK4 step of length h [s] with u [N·m] held, coupling restored at its end."""
        q, qd, s, sd, qdd, sdd, lam, F, work, mean, drift, velocity = self._step(
            x.q, x.qdot, x.s, x.sdot, u, np.array([h]), self._p)
        d = self.d
        return StepOutput(State(q, qd, s, sd), ForwardDynamics(qdd, sdd, lam[:d], lam[d:], F),
                          Work(*work.tolist()), mean, float(drift[0]), float(velocity[0]),
                          self._step.finite)


class ChainOutput(NamedTuple):
    """``samples`` consecutive samples of :class:`Chain`, one row per sample."""

    start: dict[str, Array]  # the state at each sample: q, qdot, s, sdot
    control: dict[str, Array]  # the law's outputs (ControlKernelOutput's fields) and the
    # checks' inputs at the sample: J, position, rotation (k(q)), T, env_position, env_rotation
    # (Γ(s)), Y_R
    step: dict[str, Array]  # the step's: qddot, sddot, lambda (λ_A; λ_R), F, work, mean, drift
    ends: Array  # after each sample's step: the state and the next ZOH bias (q, q̇, s, ṡ, b)
    finite: NDArray[np.bool_]  # (N,) every value of ``control`` and ``step`` is finite

    def head(self, rows: int) -> ChainOutput:
        """The first ``rows`` samples."""
        start, control, step = ({k: v[:rows] for k, v in part.items()} for part in
                                 (self.start, self.control, self.step))
        return ChainOutput(start, control, step, self.ends[:rows], self.finite[:rows])


_CONTROL_EXTRA = ("J", "position", "rotation", "T", "env_position", "env_rotation", "Y_R")
_STEP_NAMES = ("qddot", "sddot", "lambda", "F", "work", "mean", "drift", "velocity_residual")


class Chain:
    """The hybrid law, its closed-form torques and the RK4 step, chained over N samples.

    One call evaluates, for each sample in turn, :meth:`SampleKernels.control` at the state
    (with the zero-order-hold bias added to the held acceleration), the closed-form torques
    and :meth:`SampleKernels.step` under them, the next bias b = (s̈_cmd − mean s̈) on the
    tracked coordinates, and passes the state on (``Function.mapaccum`` of the two compiled
    functions: no code is generated for it). Torques outside the limits need the QP, which
    the chain does not solve: the caller keeps the samples before the first such sample.
    """

    def __init__(self, kernels: SampleKernels, samples: int) -> None:
        n, e, d = kernels.n, kernels.e, kernels.d
        self.samples = samples
        nx, n_ref = 2 * n + 3 * e, 3 * e + d + 6 - e
        n_w = kernels.coupled.objective.input_size(n)
        n_c = 2 + n_w + kernels._p.size + 1 + e
        xa, ref, c = ca.MX.sym("x", nx), ca.MX.sym("ref", n_ref), ca.MX.sym("const", n_c)
        state, bias = xa[:2 * n + 2 * e], xa[2 * n + 2 * e:]
        gains, w = c[:2], c[2:2 + n_w]
        pr = c[2 + n_w:2 + n_w + kernels._p.size]
        h, tracked = c[n_c - 1 - e], c[n_c - e:]
        ctl = kernels._control.fn(ca.vertcat(state, ref[:2 * e], ref[2 * e:3 * e] + bias, gains,
                                             ref[3 * e:], w, pr))
        step = kernels._step.fn(ca.vertcat(state, ctl[:n], h, pr))
        names = (*ControlKernelOutput._fields, *_CONTROL_EXTRA)
        shapes = [*kernels._ctl_layout, (6, n), (3,), (3, 3), (6, e), (3,), (3, 3), (6, 6 - e)]
        self._control_layout = _layout(names, shapes)
        s_sizes = kernels._step_sizes[4:]
        self._step_layout = _layout(_STEP_NAMES, [(m,) for m in s_sizes])
        at = dict(self._control_layout)["sddot"][0]
        mean_at = 2 * n + 2 * e + sum(s_sizes[:5])
        x_next = ca.vertcat(step[:2 * n + 2 * e], tracked * (ctl[at:at + e]
                                                             - step[mean_at:mean_at + e]))
        one = ca.Function("sample", [xa, ref, c], [x_next, ca.vertcat(ctl, step[2 * n + 2 * e:])])
        many = one.mapaccum("chain", samples)
        v = ca.MX.sym("v", nx + n_ref * samples + n_c)
        X, Y = many(v[:nx], ca.reshape(v[nx:nx + n_ref * samples], n_ref, samples),
                    v[nx + n_ref * samples:])
        self._nx, self._ny = nx, int(ctl.numel() + step.numel()) - 2 * n - 2 * e
        self._call = BufferedFunction(ca.Function("chain_buffered", [v], [ca.vertcat(
            ca.vec(X), ca.vec(Y))]))
        self._n, self._e = n, e
        self._constants = kernels._p

    def rebound(self, constants: Array) -> Chain:
        """This chain with other numbers (:meth:`SampleKernels.rebound`)."""
        new = copy.copy(self)
        new._constants = constants
        return new

    def __call__(self, x: Array, references: Array, kp: float, kd: float,
                 objective_inputs: ArrayLike, h: float, tracked: Array) -> ChainOutput:
        """Run the chain from ``x`` = (q, q̇, s, ṡ, bias) over ``references`` (N rows of
        s_ref, ṡ_ref, s̈_hold, λ_A profile, λ_R)."""
        N, n, e = self.samples, self._n, self._e
        res = self._call(x, references.T, [kp, kd], objective_inputs, self._constants, [h],
                         tracked)
        X = res[:self._nx * N].reshape((N, self._nx))
        Y = res[self._nx * N:].reshape((N, self._ny))
        starts = np.vstack((x[None, :2 * n + 2 * e], X[:-1, :2 * n + 2 * e]))
        start = dict(zip(("q", "qdot", "s", "sdot"), np.split(starts, np.cumsum(
            [n, n, e])[:3], axis=1), strict=True))
        c_size = self._control_layout[-1][1][0] + self._control_layout[-1][1][1]
        return ChainOutput(start, _unpack(Y[:, :c_size], self._control_layout),
                           _unpack(Y[:, c_size:], self._step_layout), X,
                           np.asarray(np.isfinite(Y).all(axis=1)))


def _layout(names: tuple[str, ...], shapes: Sequence[tuple[int, ...]]
            ) -> list[tuple[str, tuple[int, int, tuple[int, ...]]]]:
    """(name, (offset, size, shape)) of outputs laid end to end (column-major)."""
    out, at = [], 0
    for name, shape in zip(names, shapes, strict=True):
        size = int(np.prod(shape))
        out.append((name, (at, size, tuple(shape))))
        at += size
    return out


def _unpack(Y: Array, layout: list[tuple[str, tuple[int, int, tuple[int, ...]]]]
            ) -> dict[str, Array]:
    """The rows of ``Y`` split by ``layout``: (N, *shape) each, matrices column-major."""
    out = {}
    for name, (at, size, shape) in layout:
        block = Y[:, at:at + size]
        out[name] = (block.reshape((len(Y), shape[1], shape[0])).swapaxes(1, 2)
                     if len(shape) == 2 else block)
    return out


class PlantOutput(NamedTuple):
    """Consecutive control periods of the plant, one row each."""

    ends: Array  # (N, ·) the state after the period: q, q̇, s, ṡ (then the chain's extra)
    start: dict[str, Array]  # at the period's start under its u: qddot, sddot, lambda, F
    work: Array  # (N, 4) over the period (:class:`Work`'s order) [J]
    drift: Array  # (N,) the coupling error the period's last step left, before restoration
    velocity_residual: Array  # (N,) ‖J q̇ − T ṡ‖ (15) after the period
    u: Array  # (N, n) the torques held over each period [N·m]


def _plant_rows(kernels: SampleKernels, count: int, Y: Array, ends: Array, u: Array
                ) -> PlantOutput:
    """The outputs of :meth:`SampleKernels.substeps` of N periods, Y (N, count, ·), as rows:
    the dynamics at the period's start, the summed work, the last drift and residual (15)."""
    n, e, d = kernels.n, kernels.e, kernels.d
    first, a = Y[:, 0], n + e + d
    at = sum(kernels._step_sizes[4:8])
    start = {"qddot": first[:, :n], "sddot": first[:, n:n + e],
             "lambda": first[:, n + e:a + 6 - e], "F": first[:, a + 6 - e:a + 12 - e]}
    # the work summed as SampleKernels.steps sums it (one step after the other)
    return PlantOutput(ends, start, Y[:, :, at:at + 4].sum(axis=1), Y[:, -1, -2].copy(),
                       Y[:, -1, -1].copy(), u)


class PlantChain:
    """The plant over N control periods under given torques, one call: each period
    ``count`` RK4 steps of h/count with its u held (:meth:`SampleKernels.steps`, chained by
    ``Function.mapaccum``: no code is generated for it)."""

    def __init__(self, kernels: SampleKernels, count: int, samples: int) -> None:
        n, nx = kernels.n, 2 * kernels.n + 2 * kernels.e
        self.kernels, self.count, self.samples, self._nx = kernels, count, samples, nx
        many = kernels.substeps(count)
        x, u = ca.MX.sym("x", nx), ca.MX.sym("u", n)
        c = ca.MX.sym("c", 1 + kernels._p.size)  # h/count, p, r
        X, Y = many(x, ca.vertcat(u, c))
        chain = ca.Function("period", [x, u, c], [X[:, -1], ca.vec(Y)]).mapaccum(
            "plant", samples)
        v = ca.MX.sym("v", nx + n * samples + c.numel())
        Xs, Ys = chain(v[:nx], ca.reshape(v[nx:nx + n * samples], n, samples),
                       v[nx + n * samples:])
        self._call = BufferedFunction(ca.Function("plant_buffered", [v], [ca.vertcat(
            ca.vec(Xs), ca.vec(Ys))]))

    def __call__(self, x: Array, u: Array, h: float) -> PlantOutput:
        """From x = (q, q̇, s, ṡ), the N periods of h [s] under the torques u (N, n)."""
        N, nx = self.samples, self._nx
        res = self._call(x, u.T, [h / self.count], self.kernels._p)
        return _plant_rows(self.kernels, self.count, res[nx * N:].reshape((N, self.count, -1)),
                           res[:nx * N].reshape((N, nx)), u)


class HybridChain:
    """Simulate's hybrid controller and the plant, chained over N control periods.

    Each period in turn (docs/model.md#the-two-loops-compile-and-simulate): the PI update
    on the λ error e = λ_des − λ_meas of the driven components (∫e += e h; λ_cmd = λ_des +
    k_p,f e + k_i,f ∫e), the law (33)/(39) on the *model* (the model's parameters as inputs
    of the law's function) at the plant's state with the feedback gains, its closed-form
    torques held over ``count`` RK4 steps of the plant, and the next measurement λ_meas:
    the plant's wrench at its new state under the same torques, seen through the model's
    Y = [Y_A Y_R] at the measured s. The carried state is (q, q̇, s, ṡ, ∫e, λ_meas).
    Torques outside the limits need the QP, which the chain does not solve: the caller
    keeps the periods before the first such period.
    """

    def __init__(self, kernels: SampleKernels, count: int, samples: int) -> None:
        n, e, d = kernels.n, kernels.e, kernels.d
        m = 6 - kernels.k
        self.kernels, self.count, self.samples = kernels, count, samples
        nx = 2 * n + 2 * e
        self._nx, self._na = nx, nx + 2 * m
        n_w = kernels.coupled.objective.input_size(n)
        n_p = kernels._p.size
        n_c = 4 + m + 2 + n_w + n_p + n_p + kernels._n_p
        xa, ref, c = (ca.MX.sym("x", nx + 2 * m), ca.MX.sym("ref", 3 * e + m),
                      ca.MX.sym("const", n_c))
        state, integral, measured = xa[:nx], xa[nx:nx + m], xa[nx + m:]
        gains, kp_force, ki_force, driven = c[:2], c[2], c[3], c[4:4 + m]
        h, h_step = c[4 + m], c[5 + m]
        at = 6 + m
        w, p_model, p_plant = (c[at:at + n_w], c[at + n_w:at + n_w + n_p],
                               c[at + n_w + n_p:at + n_w + 2 * n_p])
        p_model_env = c[at + n_w + 2 * n_p:]
        lam_des = ref[3 * e:]
        error = driven * (lam_des - measured)
        integral_next = integral + error * h
        lam_cmd = lam_des + kp_force * error + ki_force * integral_next
        ctl = kernels._control.fn(ca.vertcat(state, ref[:3 * e], gains, lam_cmd[:d],
                                             lam_cmd[d:], w, p_model))
        u = ctl[:n]
        X, Y = kernels.substeps(count)(state, ca.vertcat(u, h_step, p_plant))
        end = X[:, -1]
        measured_next = kernels._measurement(ca.vertcat(end, u, p_plant, p_model_env))
        one = ca.Function("period", [xa, ref, c], [ca.vertcat(end, integral_next,
                                                             measured_next),
                                                  ca.vertcat(u, ca.vec(Y))])
        chain = one.mapaccum("hybrid", samples)
        n_ref = 3 * e + m
        v = ca.MX.sym("v", self._na + n_ref * samples + n_c)
        Xs, Ys = chain(v[:self._na], ca.reshape(v[self._na:self._na + n_ref * samples], n_ref,
                                                 samples), v[self._na + n_ref * samples:])
        self._call = BufferedFunction(ca.Function("hybrid_buffered", [v], [ca.vertcat(
            ca.vec(Xs), ca.vec(Ys))]))

    def __call__(self, x: Array, references: Array, constants: Array) -> PlantOutput:
        """From x = (q, q̇, s, ṡ, ∫e, λ_meas) over ``references`` (N rows of s_ref, ṡ_ref,
        s̈_hold, λ_des) with ``constants`` (kp, kd, k_p,f, k_i,f, driven mask, h, h/count,
        the objective's inputs, the model's p and r, the plant's p and r, the model's p)."""
        N, na, n = self.samples, self._na, self.kernels.n
        res = self._call(x, references.T, constants)
        Y = res[na * N:].reshape((N, -1))
        return _plant_rows(self.kernels, self.count, Y[:, n:].reshape((N, self.count, -1)),
                           res[:na * N].reshape((N, na)), Y[:, :n])
