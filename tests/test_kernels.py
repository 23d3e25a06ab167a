"""The compiled kernels equal the readable numpy implementation (coupled.py, hybrid_control.py,
integration.numpy_evaluator) to rounding."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import load_builtin
from coupled_oracle import forward_dynamics
from helpers import consistent_state
from integration_oracle import kernel_evaluator, numpy_evaluator, zoh_step
from law_oracle import Gains, HybridInverseDynamics

from hybridtask.model.coupled_kernels import CoupledKernels
from hybridtask.model.system import build_system
from hybridtask.run.reference import ReferenceSample, task_profiles
from hybridtask.run.state import State

TASKS = ["crank_free_knob", "crank_fixed_knob", "mass_on_rail", "drawer_friction",
         "impedance_body", "table_slide", "door_closer"]


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b)), initial=0.0))


@pytest.mark.parametrize("objective", ["min_torque", "min_acceleration", "posture"])
@pytest.mark.parametrize("name", TASKS)
def test_kernels_equal_numpy(name: str, objective: str) -> None:
    task = load_builtin(name)
    system = build_system(task)
    env, robot = system.environment, system.robot
    profiles = task_profiles(task, env)
    kernels = CoupledKernels(env, robot.n, profiles.motion_mask, objective)
    posture = np.zeros(robot.n)
    law = HybridInverseDynamics(system, profiles.motion_mask, Gains(400.0, 40.0), objective,
                                posture, Gains(25.0, 10.0))
    rng = np.random.default_rng(2)
    for _ in range(4):
        q, qd, s, sd = consistent_state(system, rng, spread=0.1)
        terms = system.terms(q, qd, s, sd)
        u = rng.uniform(-0.2, 0.2, robot.n) * robot.effort_limit
        fd, power = kernels.forward(terms.robot, s, sd, u)
        expected = forward_dynamics(terms.robot, terms.env, system.k, u)
        for a, b in zip(fd, expected, strict=True):
            assert _rel(a, b) <= 1e-10
        v_F = (terms.env.T @ sd) @ expected.F  # (20): power into the environment
        assert abs(power[0] - v_F) <= 1e-10 * max(1.0, abs(v_F))
        assert abs(power[1] - env.energy(s, sd).dissipated_power) <= 1e-12
        # the hybrid law: same reference, same gains, same objective
        ref = ReferenceSample(0.0, s + 0.01, sd - 0.02, rng.normal(size=env.e),
                              np.full(env.d, np.nan), np.zeros(6 - env.e),
                              np.where(profiles.motion_mask, np.nan, rng.normal(size=env.d)),
                              rng.normal(size=env.e))
        numpy_out = law(q, qd, s, sd, terms, ref)
        inputs = np.concatenate((posture, [25.0, 10.0]))[:kernels.objective.input_size(robot.n)]
        ctl = kernels.control(terms.robot, s, sd, ref.s, ref.sdot, ref.sddot_hold, 400.0, 40.0,
                              np.nan_to_num(ref.lambda_A_profile), ref.lambda_R, q, qd, inputs)
        assert _rel(ctl.rhs, numpy_out.rhs) <= 1e-10
        assert _rel(ctl.lambda_A, numpy_out.lambda_A) <= 1e-10
        assert _rel(ctl.sddot, numpy_out.sddot) <= 1e-10
        assert _rel(ctl.u, numpy_out.solution.unconstrained) <= 1e-8
        # one RK4 step by either evaluator
        x = State(q, qd, s, sd)
        a = zoh_step(kernel_evaluator(system, kernels), x, u, 1e-3)
        b = zoh_step(numpy_evaluator(system), x, u, 1e-3)
        for p, r in zip(a.state, b.state, strict=True):
            assert _rel(p, r) <= 1e-12
        assert _rel(np.array(a.work), np.array(b.work)) <= 1e-12
