"""Simulate's sources of blocks: the plant under the feedforward torques or under the hybrid
controller (docs/model.md#the-two-loops-compile-and-simulate).

The plant is integrated by RK4 at ``substeps`` steps per control period with the torques
held (zero-order hold), its coupling restored after every step unless drift control is off.
A block of BLOCK periods is one call of compiled code: :class:`PlantChain` under given
torques, :class:`HybridChain` for the hybrid controller (law on the nominal model at the
plant's state, PD on s, PI on the measured λ). Where the hybrid law's closed-form torques
leave the limits (or a value is not finite), from there to the block's end each period is
one call of the law (Pinocchio's terms), the torque QP (OSQP), the plant's steps and the
measurement, as :class:`HybridController` does.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator

import numpy as np
from numpy.typing import NDArray

from hybridtask.control.torque_qp import TorqueQP
from hybridtask.errors import TaskFileError
from hybridtask.model.system import ContactSystem
from hybridtask.run.blocks import BLOCK, solve_torques
from hybridtask.run.kernel_cache import coupled_kernels
from hybridtask.run.loop import PlantBlock
from hybridtask.run.reference import ReferenceBlock, TaskProfiles
from hybridtask.run.sample_checks import SIMULATION_CHECKS, CheckContext
from hybridtask.run.state import State
from hybridtask.run.step_kernels import HybridChain, PlantChain, PlantOutput, SampleKernels

__all__ = ["HybridController", "Plant", "TorqueRows", "feedforward_blocks", "hybrid_blocks"]

Array = NDArray[np.float64]
#: The torques of the next N control samples (N, n) [N·m].
TorqueRows = Callable[[int], Array]


class Plant:
    """The simulated system: its initial state and its compiled steps (``kernels``, of this
    system: with the law and the force measurement for :func:`hybrid_blocks`)."""

    def __init__(self, system: ContactSystem, kernels: SampleKernels, profiles: TaskProfiles,
                 *, substeps: int, changed: Iterable[str] = ()) -> None:
        self.system, self.kernels, self.substeps = system, kernels, substeps
        robot, env = system.robot, system.environment
        # The plant starts where the task starts: IK to Γ(s₀) (the same q₀ unless Γ's own
        # parameters were perturbed).
        init = system.require_initial_state()
        if env.d:
            eig = float(np.linalg.eigvalsh(env.terms(init.s, init.sdot).B_E).min())
            if not eig > 0:
                raise TaskFileError(None, f"the plant's environment inertia B_E is not "
                                    f"positive definite at s₀ (smallest eigenvalue {eig:.3g}) "
                                    f"after --set/--scale of {', '.join(changed) or 'nothing'}")
        self.x0 = State(init.q, init.qdot, init.s, init.sdot)
        self.velocity0 = system.velocity_residual(robot.terms(init.q, init.qdot),
                                                  env.terms(init.s, init.sdot), init.qdot,
                                                  init.sdot)
        self.coupled = coupled_kernels(env, robot.n, profiles.motion_mask, "min_torque")
        self.nx = 2 * robot.n + 2 * env.e

    def measured(self, model: ContactSystem, x: State, u: Array) -> Array:
        """The controller's force measurement: λ of the plant's wrench at x under u seen
        through the model's Y = [Y_A Y_R] at the measured s (least squares)."""
        fd, _ = self.coupled.forward(self.system.robot.terms(x.q, x.qdot), x.s, x.sdot, u)
        env = model.environment.terms(x.s, x.sdot)
        Y = np.column_stack((env.Y_A, env.Y_R))
        return np.asarray(np.linalg.lstsq(Y, fd.F, rcond=None)[0], dtype=float)


def _state(x: Array, n: int, e: int) -> State:
    return State(x[:n], x[n:2 * n], x[2 * n:2 * n + e], x[2 * n + e:2 * n + 2 * e])


def _padded(rows: Array, length: int) -> Array:
    """The rows padded with their last to ``length`` (one chain for every block)."""
    return np.vstack((rows, np.repeat(rows[-1:], length - len(rows), axis=0)))


def _head(out: PlantOutput, rows: int) -> PlantOutput:
    return PlantOutput(out.ends[:rows], {k: v[:rows] for k, v in out.start.items()},
                       out.work[:rows], out.drift[:rows], out.velocity_residual[:rows],
                       out.u[:rows])


def _joined(parts: list[PlantOutput]) -> PlantOutput:
    if len(parts) == 1:
        return parts[0]
    return PlantOutput(np.concatenate([p.ends for p in parts]),
                       {k: np.concatenate([p.start[k] for p in parts]) for k in parts[0].start},
                       *(np.concatenate([getattr(p, f) for p in parts]) for f in
                         ("work", "drift", "velocity_residual", "u")))


class _Blocks:
    """What passes from block to block: the state, the drift and residual (15) at it."""

    def __init__(self, plant: Plant, total: int, context: CheckContext) -> None:
        self.plant, self.total, self.context = plant, total, context
        self.x, self.coupling, self.velocity = plant.x0, 0.0, plant.velocity0
        self.done = 0

    def block(self, ref: ReferenceBlock, out: PlantOutput) -> PlantBlock:
        """The block of the periods ``out`` from the state before its first, checked."""
        plant, N = self.plant, len(ref.t)
        robot, env = plant.system.robot, plant.system.environment
        n, e = robot.n, env.e
        x0 = np.concatenate(tuple(self.x))
        starts = np.vstack((x0[None], out.ends[:N - 1, :plant.nx]))
        start = dict(zip(("q", "qdot", "s", "sdot"), np.split(starts, np.cumsum(
            [n, n, e])[:3], axis=1), strict=True))
        self.done += N
        last = self.done == self.total
        block = PlantBlock(ref, start, out.u, out.start, out.work[:N - 1] if last else out.work,
                           np.concatenate(([self.coupling], out.drift[:N - 1])),
                           np.concatenate(([self.velocity], out.velocity_residual[:N - 1])),
                           last, {})
        for check in SIMULATION_CHECKS:
            block.checks.update(check.compute(block, self.context))
        self.x = _state(out.ends[N - 1], n, e)
        self.coupling, self.velocity = float(out.drift[-1]), float(out.velocity_residual[-1])
        return block


def feedforward_blocks(plant: Plant, references: Iterable[ReferenceBlock],
                       torques: TorqueRows, total: int, h: float, context: CheckContext
                       ) -> Iterator[PlantBlock]:
    """The plant under given torques, a block of control periods of h [s] at a time."""
    chain = PlantChain(plant.kernels, plant.substeps, BLOCK)
    run = _Blocks(plant, total, context)
    for ref in references:
        N = len(ref.t)
        u = torques(N)
        out = chain(np.concatenate(tuple(run.x)), _padded(u, BLOCK), h)
        yield run.block(ref, _head(out, N) if N < BLOCK else out)


class HybridController:
    """(33)/(39) on the nominal model, PD on s, PI on measured λ, one sample at a time
    (docs/model.md#the-two-loops-compile-and-simulate): the path of the samples
    :class:`HybridChain` leaves to the torque QP."""

    def __init__(self, nominal: ContactSystem, profiles: TaskProfiles) -> None:
        task = nominal.task
        fb = task.task.feedback
        robot = nominal.robot
        self.nominal, self.fb = nominal, fb
        self.kernels = coupled_kernels(nominal.environment, robot.n, profiles.motion_mask,
                                      task.task.redundancy.objective)
        self.qp = TorqueQP(robot.n, -robot.effort_limit, robot.effort_limit)
        self.driven = np.concatenate((~profiles.motion_mask,
                                      np.ones(6 - nominal.environment.e, dtype=bool)))
        self.objective_inputs = self.kernels.objective.inputs(
            task.task.redundancy, nominal.require_initial_state().q)

    def __call__(self, x: State, ref: ReferenceBlock, i: int, integral: Array,
                 lam_meas: Array, h: float) -> tuple[Array, Array]:
        """The torques at sample i of ``ref`` from the state x, and the λ error's integral
        after it."""
        robot, fb = self.nominal.robot, self.fb
        d = self.nominal.environment.d
        lam_des = np.concatenate((np.nan_to_num(ref.lambda_A_profile[i]), ref.lambda_R[i]))
        error = np.where(self.driven, lam_des - lam_meas, 0.0)
        integral = integral + error * h
        lam_cmd = lam_des + fb.kp_force * error + fb.ki_force * integral
        rt = robot.terms(x.q, x.qdot)
        ctl = self.kernels.control(rt, x.s, x.sdot, ref.s[i], ref.sdot[i], ref.sddot_hold[i],
                                   fb.kp, fb.kd, lam_cmd[:d], lam_cmd[d:], x.q, x.qdot,
                                   self.objective_inputs)
        return solve_torques(self.qp, ctl).u, integral

    def constants(self, plant: Plant, h: float) -> Array:
        """The inputs of :class:`HybridChain` that stay over a run."""
        fb, nominal = self.fb, self.nominal
        p_env = nominal.environment.p_values
        return np.concatenate(([fb.kp, fb.kd, fb.kp_force, fb.ki_force],
                               self.driven.astype(float), [h, h / plant.substeps],
                               np.asarray(self.objective_inputs, dtype=float).ravel(),
                               p_env, nominal.robot.placement, plant.kernels._p, p_env))


def hybrid_blocks(plant: Plant, controller: HybridController,
                  references: Iterable[ReferenceBlock], total: int, h: float,
                  context: CheckContext) -> Iterator[PlantBlock]:
    """The plant under the hybrid controller, a block of control periods of h [s] at a
    time; the first measurement is λ_meas = 0."""
    chain = HybridChain(plant.kernels, plant.substeps, BLOCK)
    constants = controller.constants(plant, h)
    run = _Blocks(plant, total, context)
    m, nx = len(controller.driven), plant.nx
    carried = np.concatenate((*plant.x0, np.zeros(2 * m)))
    limit = plant.system.robot.effort_limit
    lo, hi = -limit - 1e-12 * limit, limit + 1e-12 * limit  # TorqueQP.solve_within_limits's
    for ref in references:
        N = len(ref.t)
        rows = np.hstack((ref.s, ref.sdot, ref.sddot_hold, np.nan_to_num(ref.lambda_A_profile),
                          ref.lambda_R))
        out = chain(carried, _padded(rows, BLOCK), constants)
        ok = np.all((out.u >= lo) & (out.u <= hi), axis=1)
        for v in (out.ends, out.u, out.work, *out.start.values()):
            ok &= np.isfinite(v).all(axis=1)
        ok &= np.isfinite(out.drift) & np.isfinite(out.velocity_residual)
        ok = ok[:N]
        good = N if ok.all() else int(np.argmin(ok))
        parts = [_head(out, good)] if good else []
        if good:
            carried = out.ends[good - 1]
        for i in range(good, N):
            x = _state(carried, plant.system.robot.n, plant.system.environment.e)
            u, integral = controller(x, ref, i, carried[nx:nx + m], carried[nx + m:], h)
            x_next, fd, work, drift, velocity = plant.kernels.steps(x, u, h / plant.substeps,
                                                                    plant.substeps)
            lam_meas = plant.measured(controller.nominal, x_next, u)
            carried = np.concatenate((*x_next, integral, lam_meas))
            parts.append(PlantOutput(carried[None], {
                "qddot": fd.qddot[None], "sddot": fd.sddot[None],
                "lambda": np.concatenate((fd.lambda_A, fd.lambda_R))[None], "F": fd.F[None]},
                work[None], np.array([drift]), np.array([velocity]), u[None]))
        yield run.block(ref, _joined(parts))
