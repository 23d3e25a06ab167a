"""A readable Python implementation of the integration (a test oracle): RK4 of (26)–(29)
with the torques held, by the numpy model (tests/coupled_oracle.py) or by the compiled
forward dynamics with Pinocchio's terms, and the coupling restoration. The package runs the
same step compiled, in one call (hybridtask.run.step_kernels); tests compare the two.

A step holds u over [t, t + h] (zero-order hold, as a controller applies it) and integrates
(q, q̇, s, ṡ) by classical RK4. The work terms of the energy balance
(docs/model.md#energy-balance) are integrated over the step with the RK4 weights, so the
balance closes to the integrator's order. Integration drifts off the coupling k(q) = Γ(s),
Jq̇ = Tṡ (the paper says so after (29)); :func:`project` restores it, s being the master: q
is moved (least norm) onto Γ(s), q̇ onto T ṡ.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from coupled_oracle import forward_dynamics
from numpy.typing import NDArray

from hybridtask.model.coupled_kernels import CoupledKernels, ForwardDynamics
from hybridtask.model.system import ContactSystem
from hybridtask.run.state import State, Work

Array = NDArray[np.float64]
_WEIGHTS = (1 / 6, 1 / 3, 1 / 3, 1 / 6)  # classical RK4


class Step(NamedTuple):
    """A step's result: the new state, the dynamics at the step's start, the work done."""

    state: State
    start: ForwardDynamics  # q̈, s̈, λ, F at the start of the step under u
    work: Work


Power = tuple[float, float, float, float]  # uᵀq̇, q̇ᵀDq̇, vᵀF, environment dissipation [W]
Evaluator = Callable[[State, Array], tuple[ForwardDynamics, Power]]


def numpy_evaluator(system: ContactSystem) -> Evaluator:
    """Forward dynamics by the numpy model (tests/coupled_oracle.py)."""
    def evaluate(x: State, u: Array) -> tuple[ForwardDynamics, Power]:
        st = system.terms(*x)
        fd = forward_dynamics(st.robot, st.env, system.k, u)
        return fd, (float(u @ x.qdot), float(x.qdot @ (system.robot.damping * x.qdot)),
                    float((st.env.T @ x.sdot) @ fd.F),
                    system.environment.energy(x.s, x.sdot).dissipated_power)
    return evaluate


def kernel_evaluator(system: ContactSystem, kernels: CoupledKernels) -> Evaluator:
    """Forward dynamics by the compiled kernels (Pinocchio terms + one CasADi call)."""
    robot = system.robot
    damping = robot.damping

    def evaluate(x: State, u: Array) -> tuple[ForwardDynamics, Power]:
        fd, power = kernels.forward(robot.terms(x.q, x.qdot), x.s, x.sdot, u)
        return fd, (float(u @ x.qdot), float(x.qdot @ (damping * x.qdot)), float(power[0]),
                    float(power[1]))
    return evaluate


def _advance(x: State, h: float, f: ForwardDynamics, v: State) -> State:
    """x + h·(velocities of v, accelerations f)."""
    return State(x.q + h * v.qdot, x.qdot + h * f.qddot, x.s + h * v.sdot, x.sdot + h * f.sddot)


def zoh_step(evaluate: Evaluator, x: State, u: Array, h: float) -> Step:
    """Integrate one classical RK4 step of length h [s] with u [N·m] held."""
    f1, p1 = evaluate(x, u)
    x2 = _advance(x, h / 2, f1, x)
    f2, p2 = evaluate(x2, u)
    x3 = _advance(x, h / 2, f2, x2)
    f3, p3 = evaluate(x3, u)
    x4 = _advance(x, h, f3, x3)
    f4, p4 = evaluate(x4, u)
    stages = [(x, f1, p1), (x2, f2, p2), (x3, f3, p3), (x4, f4, p4)]
    w = _WEIGHTS
    new = State(
        x.q + h * sum(wi * xs.qdot for wi, (xs, _, _) in zip(w, stages, strict=True)),
        x.qdot + h * sum(wi * fs.qddot for wi, (_, fs, _) in zip(w, stages, strict=True)),
        x.s + h * sum(wi * xs.sdot for wi, (xs, _, _) in zip(w, stages, strict=True)),
        x.sdot + h * sum(wi * fs.sddot for wi, (_, fs, _) in zip(w, stages, strict=True)),
    )
    work = Work(*(h * sum(wi * ps[j] for wi, (_, _, ps) in zip(w, stages, strict=True))
                  for j in range(4)))
    return Step(new, f1, work)


def least_norm(J: Array, v: Array) -> Array:
    """The least-norm x with J x = v (J of full row rank) (docs/model.md#integration)."""
    if J.shape[0] == J.shape[1]:
        return np.asarray(np.linalg.solve(J, v), dtype=np.float64)
    return np.asarray(J.T @ np.linalg.solve(J @ J.T, v), dtype=np.float64)


def project(system: ContactSystem, x: State, J: Array | None = None) -> State:
    """Restore k(q) = Γ(s) (least-norm change of q) and J q̇ = T ṡ (least-norm change of q̇).

    One Gauss–Newton step on the pose error (it converges quadratically from the O(h³)
    error a step leaves), then the velocity correction. ``J`` is the Jacobian near x if
    known (e.g. from the step's last stage); otherwise it is computed at x.
    """
    env = system.environment.terms(x.s, x.sdot)
    target = pin.SE3(env.rotation, env.position)
    robot = system.robot
    pose = robot.contact_pose(x.q)
    error = pin.log6(pose.actInv(target))  # in C's own axes
    R = pose.rotation
    J = robot.jacobian(x.q) if J is None else J
    q = x.q + least_norm(J, np.concatenate((R @ error.linear, R @ error.angular)))
    J = robot.jacobian(q)  # the velocity constraint at the projected configuration
    qdot = x.qdot + least_norm(J, env.T @ x.sdot - J @ x.qdot)
    return State(q, qdot, x.s, x.sdot)
