"""The compiled trajectory, a block of samples at a time
(docs/model.md#the-two-loops-compile-and-simulate).

At each sample the hybrid law computes u from the reference and the state, u is held over
the sample while the coupled dynamics are integrated, and the coupling is restored. A block
of samples is one call of the compiled chain (:class:`hybridtask.run.step_kernels.Chain`)
as long as the law's closed-form torques are within the limits; from the first sample
where they are not (or where a value is not finite) to the block's end, each sample is one
call of the law, the torque QP (OSQP) and one of the step. The checks of
:mod:`hybridtask.run.sample_checks` are then computed on the block's arrays.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from hybridtask.control.torque_qp import TorqueQP, TorqueSolution
from hybridtask.errors import HybridTaskError
from hybridtask.model.coupled_kernels import ControlKernelOutput, ForwardDynamics
from hybridtask.model.system import ContactSystem
from hybridtask.run.checks import conditioning
from hybridtask.run.kernel_cache import sample_kernels
from hybridtask.run.reference import (
    ReferenceBlock,
    ReferenceSample,
    TaskProfiles,
    reference_blocks,
)
from hybridtask.run.sample_checks import SAMPLE_CHECKS, CheckContext, check_context
from hybridtask.run.state import State, Work
from hybridtask.run.step_kernels import ChainOutput, SampleKernels

__all__ = ["BLOCK", "CompileStoppedError", "CompiledBlock", "CompiledSample", "ControlOutput",
           "compile_blocks", "solve_torques"]

Array = NDArray[np.float64]

#: Samples per block: the log and the progress lag the computation by at most this many.
BLOCK = 64


class CompileStoppedError(HybridTaskError):
    """Compile could not go on at time ``t`` (the model is singular there)."""

    def __init__(self, t: float, checks: dict[str, float], reason: str) -> None:
        self.t, self.checks, self.reason = t, checks, reason
        super().__init__(f"compile stopped at t = {t:.4g} s: {reason}")


class ControlOutput(NamedTuple):
    """What the law commands at one sample."""

    u: Array  # joint torques [N·m]
    lambda_A: Array  # commanded active force components (profile or (36))
    lambda_R: Array
    sddot: Array  # commanded (s̈_K, s̈_D)
    rhs: Array  # Q [λ_A; λ_R; s̈_K] − m
    F: Array  # commanded wrench Y_A λ_A + Y_R λ_R
    solution: TorqueSolution


class CompiledSample(NamedTuple):
    """One sample of the compiled trajectory: the state, the torques and what they cause."""

    t: float
    state: State
    reference: ReferenceSample
    control: ControlOutput
    dynamics: ForwardDynamics  # q̈, s̈, λ, F at this sample under u
    checks: dict[str, float]
    work: Work | None  # over the step that follows (None at the last sample)


@dataclass
class CompiledBlock:
    """Consecutive samples of the compiled trajectory, one row per sample."""

    reference: ReferenceBlock
    lambda_profile: Array  # (N, d) the λ_A profile given to the law (0 where motion-driven)
    start: dict[str, Array]  # the state at each sample: q, qdot, s, sdot
    control: dict[str, Array]  # the law's outputs and the checks' inputs (ChainOutput)
    step: dict[str, Array]  # q̈, s̈, λ, F at the sample under u; the step's work, mean s̈
    u: Array  # (N, n) the torques applied [N·m]
    solutions: dict[int, TorqueSolution]  # the rows where the QP was solved
    last: bool  # the task's last sample is the block's last row (no step follows it)
    checks: dict[str, Array]  # each per-sample check's value at each row

    def __len__(self) -> int:
        return len(self.u)

    @property
    def t(self) -> Array:
        return self.reference.t

    def works(self) -> Array:
        """(rows, 4) work over the step after each sample that has one [J]."""
        work = self.step["work"]
        return work[:-1] if self.last else work

    def state(self, i: int) -> State:
        """The state at row i."""
        x = self.start
        return State(x["q"][i], x["qdot"][i], x["s"][i], x["sdot"][i])

    def sample(self, i: int) -> CompiledSample:
        """Row i as a :class:`CompiledSample`."""
        c, st = self.control, self.step
        d = self.lambda_profile.shape[1]
        u = self.u[i]
        solution = self.solutions.get(i) or TorqueSolution(
            u, "solved_closed_form", True, float(self.checks["qp_equality_residual"][i]), 0.0,
            (), 0, u)
        lam = st["lambda"][i]
        last = self.last and i == len(self) - 1
        return CompiledSample(
            float(self.t[i]), self.state(i), self.reference.sample(i),
            ControlOutput(u, c["lambda_A"][i], c["lambda_R"][i], c["sddot"][i], c["rhs"][i],
                          c["F"][i], solution),
            ForwardDynamics(st["qddot"][i], st["sddot"][i], lam[:d], lam[d:], st["F"][i]),
            {name: float(v[i]) for name, v in self.checks.items()},
            None if last else Work(*st["work"][i].tolist()))

    def samples(self) -> Iterator[CompiledSample]:
        return (self.sample(i) for i in range(len(self)))


def solve_torques(qp: TorqueQP, ctl: ControlKernelOutput) -> TorqueSolution:
    """The law's torques: its closed form within the limits, else the QP's (OSQP)."""
    return qp.solve_within_limits(ctl.u, ctl.A, ctl.rhs, ctl.W, ctl.u_ref)


class _Run:
    """The state carried from sample to sample, and the per-sample path (QP)."""

    def __init__(self, system: ContactSystem, profiles: TaskProfiles, objective: str,
                 kernels: SampleKernels | None = None) -> None:
        task, robot, env = system.task, system.robot, system.environment
        init = system.require_initial_state()
        self.kernels = kernels or sample_kernels(system, profiles.motion_mask, objective)
        self.qp = TorqueQP(robot.n, -robot.effort_limit, robot.effort_limit)
        self.objective_inputs = self.kernels.coupled.objective.inputs(task.task.redundancy,
                                                                      init.q)
        self.kp, self.kd = task.task.kp, task.task.kd
        self.h = 1.0 / profiles.rate
        self.motion_mask = profiles.motion_mask
        self.tracked = np.concatenate((np.ones(env.k, dtype=bool), profiles.motion_mask))
        # the state (q, q̇, s, ṡ) and the zero-order-hold bias: with u held over a sample the
        # mean acceleration differs from the commanded one by δ ≈ ȧ h / 2; the loop measures
        # δ on its own model and feeds it forward at the next sample.
        self.x = np.concatenate((init.q, init.qdot, init.s, init.sdot, np.zeros(env.e)))
        slack = 1e-12 * robot.effort_limit
        self.lo, self.hi = -robot.effort_limit - slack, robot.effort_limit + slack
        self.n, self.e = robot.n, env.e

    def chain(self, inputs: Array) -> ChainOutput:
        return self.kernels.chain(len(inputs))(self.x, inputs, self.kp, self.kd,
                                               self.objective_inputs, self.h,
                                               self.tracked.astype(float))

    def usable(self, out: ChainOutput) -> int:
        """How many leading rows of a chain's output stand: torques within the limits, every
        value finite."""
        u = out.control["u"]
        ok = np.all((u >= self.lo) & (u <= self.hi), axis=1) & out.finite
        return len(ok) if ok.all() else int(np.argmin(ok))

    def one(self, t: float, inputs: Array) -> tuple[ChainOutput, TorqueSolution]:
        """One sample by the law, the QP and the step; raises where the model is singular."""
        n, e = self.n, self.e
        x = State(*np.split(self.x[:2 * n + 2 * e], np.cumsum([n, n, e])[:3]))
        bias = self.x[2 * n + 2 * e:]
        ref = np.split(inputs, np.cumsum([e, e, e, len(self.motion_mask)]))
        ctl, at = self.kernels.control(x, ref[0], ref[1], ref[2] + bias, self.kp, self.kd,
                                       ref[3], ref[4], self.objective_inputs)
        if not (np.all(np.isfinite(ctl.Q)) and np.all(np.isfinite(ctl.u))
                and np.all(np.isfinite(ctl.rhs))):
            raise CompileStoppedError(t, conditioning(at["J"], ctl.Q, at["Y_R"]), "the inverse "
                                      "dynamics is singular: Q (24b) is not invertible "
                                      "(jamming, Remark 7, or a singular arm)")
        solution = solve_torques(self.qp, ctl)
        step = self.kernels.step(x, solution.u, self.h)
        if not step.finite:
            raise CompileStoppedError(t, conditioning(at["J"], ctl.Q, at["Y_R"]), "the coupled "
                                      "dynamics (25) are singular over this sample (jamming, "
                                      "Remark 7, or a singular arm)")
        fd = step.start
        control = {**ctl._asdict(), **at}
        steps = {"qddot": fd.qddot, "sddot": fd.sddot,
                 "lambda": np.concatenate((fd.lambda_A, fd.lambda_R)), "F": fd.F,
                 "work": np.array(step.work), "mean": step.mean_sddot,
                 "drift": np.array([step.drift]),
                 "velocity_residual": np.array([step.velocity_residual])}
        start = dict(zip(("q", "qdot", "s", "sdot"), x, strict=True))
        bias_next = np.where(self.tracked, ctl.sddot - step.mean_sddot, 0.0)
        end = np.concatenate((*step.state, bias_next))[None]
        return ChainOutput({k: v[None] for k, v in start.items()},
                           {k: np.asarray(v)[None] for k, v in control.items()},
                           {k: v[None] for k, v in steps.items()}, end,
                           np.ones(1, dtype=bool)), solution


def _law_inputs(ref: ReferenceBlock, motion_mask: NDArray[np.bool_]) -> tuple[Array, Array]:
    """The chain's reference rows (s, ṡ, s̈_hold, λ_A profile, λ_R) and the λ_A profile."""
    lam = np.where(motion_mask, 0.0, ref.lambda_A_profile)
    return np.hstack((ref.s, ref.sdot, ref.sddot_hold, lam, ref.lambda_R)), lam


def _stacked(parts: list[ChainOutput]) -> tuple[dict[str, Array], ...]:
    return tuple({k: np.concatenate([getattr(p, field)[k] for p in parts]) for k in
                  getattr(parts[0], field)} for field in ("start", "control", "step"))


def compile_blocks(system: ContactSystem, profiles: TaskProfiles, *,
                   objective: str | None = None, kernels: SampleKernels | None = None,
                   checks: bool = True) -> Iterator[CompiledBlock]:
    """The compiled trajectory, a block of samples at a time (memory stays flat).

    ``kernels``: the system's :class:`SampleKernels` with the law (built here if None);
    ``checks``: compute the per-sample checks (else the blocks' ``checks`` are empty).
    Raises :class:`CompileStoppedError` where the model is singular, after the block of the
    samples before it.
    """
    task, env = system.task, system.environment
    run = _Run(system, profiles, objective or task.task.redundancy.objective, kernels)
    context = check_context(system, profiles) if checks else None
    done, total = 0, profiles.samples
    for ref in reference_blocks(profiles, env, forces=False, block=BLOCK):
        inputs, lam = _law_inputs(ref, profiles.motion_mask)
        N = len(inputs)
        # a short block (the task's last) is padded with its last row: one chain for every
        # block (building a chain of another length costs ~20 ms), the padding discarded
        out = run.chain(np.vstack((inputs, np.repeat(inputs[-1:], BLOCK - N, axis=0))))
        if N < BLOCK:
            out = out.head(N)
        good = run.usable(out)
        parts = [out.head(good)] if good else []
        solutions: dict[int, TorqueSolution] = {}
        if good:
            run.x = out.ends[good - 1]
        if good < N:
            for i in range(good, N):
                try:
                    one, solutions[i] = run.one(float(ref.t[i]), inputs[i])
                except CompileStoppedError:
                    if i:
                        yield _block(ref, lam, parts, solutions, i, False, context)
                    raise
                parts.append(one)
                run.x = one.ends[0]
        done += N
        yield _block(ref, lam, parts, solutions, N, done == total, context)


def _block(ref: ReferenceBlock, lam: Array, parts: list[ChainOutput],
           solutions: dict[int, TorqueSolution], rows: int, last: bool,
           context: CheckContext | None) -> CompiledBlock:
    """The first ``rows`` rows of a block, its checks computed (unless no context)."""
    start, control, step = _stacked(parts) if len(parts) > 1 else (
        parts[0].start, parts[0].control, parts[0].step)
    if rows < len(ref.t):
        ref = ReferenceBlock(*(v[:rows] for v in ref))
        lam = lam[:rows]
    u = control["u"].copy()
    for i, solution in solutions.items():
        if i < rows:
            u[i] = solution.u
    block = CompiledBlock(ref, lam, start, control, step, u,
                          {i: s for i, s in solutions.items() if i < rows}, last, {})
    if context is not None:
        for check in SAMPLE_CHECKS:
            if check.names(context):
                block.checks.update(check.compute(block, context))
    return block
