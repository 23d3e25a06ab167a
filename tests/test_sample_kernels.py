"""The fused per-sample kernels equal the step-by-step path (Pinocchio + kernels + RK4)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import load_builtin
from helpers import consistent_state
from integration_oracle import kernel_evaluator, project, zoh_step

from hybridtask.model.system import build_system
from hybridtask.run.reference import task_profiles
from hybridtask.run.state import State
from hybridtask.run.step_kernels import SampleKernels

TASKS = ["crank_free_knob", "crank_free_knob_arm7", "mass_on_rail", "drawer_friction",
         "impedance_body", "table_slide"]


def _close(a: np.ndarray, b: np.ndarray, tol: float) -> float:
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    err = float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b)), initial=0.0))
    assert err <= tol, err
    return err


@pytest.mark.parametrize("name", TASKS)
@pytest.mark.parametrize("compile_c", [False, True])
def test_fused_kernels_equal_the_reference_path(name: str, compile_c: bool) -> None:
    task = load_builtin(name)
    system = build_system(task)
    env, robot = system.environment, system.robot
    profiles = task_profiles(task, env)
    fused = SampleKernels(system, profiles.motion_mask, task.task.redundancy.objective,
                          compile_c=compile_c)
    evaluate = kernel_evaluator(system, fused.coupled)
    rng = np.random.default_rng(5)
    for _ in range(5):
        if robot.n == 6:
            q, qd, s, sd = consistent_state(system, rng, spread=0.1)
        else:
            init = system.require_initial_state()
            q, qd, s, sd = init.q, init.qdot, init.s, init.sdot
        x = State(q, qd, s, sd)
        args = (s + 0.01, sd + 0.02, rng.normal(size=env.e), 2500.0, 100.0,
                rng.normal(size=env.d), rng.normal(size=6 - env.e))
        inputs = rng.normal(size=fused.coupled.objective.input_size(robot.n))
        reference = fused.coupled.control(robot.terms(q, qd), s, sd, *args, q, qd, inputs)
        ctl, at = fused.control(x, *args, inputs)
        for a, b in zip(ctl, reference, strict=True):
            _close(a, b, 1e-10)
        _close(at["J"], robot.jacobian(q), 1e-12)
        u = reference.u
        step = zoh_step(evaluate, x, u, 1e-3)
        expected = project(system, step.state)
        out = fused.step(x, u, 1e-3)
        for a, b in zip(out.state, expected, strict=True):
            _close(a, b, 1e-10)
        for a, b in zip(out.start, step.start, strict=True):
            _close(a, b, 1e-10)
        _close(np.array(out.work), np.array(step.work), 1e-12)
        _close(out.mean_sddot, (step.state.sdot - sd) / 1e-3, 1e-9)


@pytest.mark.parametrize("name", ["crank_free_knob", "drawer_friction", "table_slide"])
def test_repeated_steps_equal_single_steps(name: str) -> None:
    """``steps(x, u, h, m)`` (simulate's substeps in one call) is m calls of ``step``: the same
    state, the summed work, the last drift and velocity residual; its dynamics are the first
    step's at x under u."""
    system = build_system(load_builtin(name))
    profiles = task_profiles(system.task, system.environment)
    kernels = SampleKernels(system, profiles.motion_mask, "min_torque", with_control=False)
    init = system.require_initial_state()
    x = State(init.q, init.qdot, init.s, init.sdot)
    u = np.random.default_rng(1).standard_normal(system.robot.n)
    state, start, work, drift, velocity = kernels.steps(x, u, 2e-4, 3)
    y, total, first = x, np.zeros(4), None
    for _ in range(3):
        out = kernels.step(y, u, 2e-4)
        first = first or out
        y, total = out.state, total + np.array(out.work)
    assert first is not None
    for a, b in zip((*state, *start, work, [drift, velocity]),
                    (*y, *first.start, total, [out.drift, out.velocity_residual]), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13)
