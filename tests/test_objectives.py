"""Redundancy objectives are objects: the law uses only their (W, W⁻¹, u_ref), so a new one is
one class and one registry line; the task schema offers exactly the registered ones."""

from __future__ import annotations

import json
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from conftest import load_builtin
from helpers import consistent_state

from hybridtask.control import objectives
from hybridtask.control.objectives import OBJECTIVES, Cost, Objective, RobotState
from hybridtask.model.coupled_kernels import CoupledKernels
from hybridtask.model.system import build_system
from hybridtask.run.reference import task_profiles

SCHEMA = Path(__file__).resolve().parent.parent / "schemas" / "task.schema.json"


class WeightedTorque(Objective):
    """½ uᵀ diag(w) u: an objective the package does not have."""

    name = "weighted_torque"

    def input_size(self, n: int) -> int:
        return n

    def cost(self, x: RobotState, w: ca.SX) -> Cost:
        n = x.B.shape[0]
        return Cost(ca.diag(w), ca.diag(1.0 / w), ca.SX.zeros(n))


def test_the_schema_offers_the_registered_objectives() -> None:
    schema = json.loads(SCHEMA.read_text(encoding="utf-8"))
    text = json.dumps(schema)
    for name in OBJECTIVES:
        assert f'"{name}"' in text
    enums = [node["enum"] for node in _nodes(schema) if isinstance(node.get("enum"), list)
             and "min_torque" in node["enum"]]
    assert [sorted(e) for e in enums] == [sorted(OBJECTIVES)]


def _nodes(node: object) -> list[dict]:
    if isinstance(node, dict):
        return [node, *(n for v in node.values() for n in _nodes(v))]
    if isinstance(node, list):
        return [n for v in node for n in _nodes(v)]
    return []


def test_a_new_objective_is_one_class(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(objectives.OBJECTIVES, WeightedTorque.name, WeightedTorque())
    task = load_builtin("crank_free_knob_arm7")  # 7 joints: one redundant degree of freedom
    system = build_system(task)
    env, robot = system.environment, system.robot
    kernels = CoupledKernels(env, robot.n, task_profiles(task, env).motion_mask,
                             "weighted_torque")
    rng = np.random.default_rng(4)
    weights = rng.uniform(0.5, 3.0, robot.n)
    init = system.require_initial_state()
    q, qd, s, sd = init.q, init.qdot, init.s, init.sdot
    if robot.n == 6:
        q, qd, s, sd = consistent_state(system, rng, spread=0.1)
    ctl = kernels.control(robot.terms(q, qd), s, sd, s + 0.01, sd, np.zeros(env.e), 400.0,
                          40.0, np.zeros(env.d), np.zeros(6 - env.e), q, qd, weights)
    # the weighted least-norm solution of A u = rhs, independently
    A, rhs = ctl.A, ctl.rhs
    Winv_At = A.T / weights[:, None]
    expected = Winv_At @ np.linalg.solve(A @ Winv_At, rhs)
    np.testing.assert_allclose(ctl.u, expected, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(ctl.W, np.diag(weights), rtol=0, atol=0)
    assert np.linalg.norm(A @ ctl.u - rhs) <= 1e-9 * max(1.0, float(np.linalg.norm(rhs)))


def test_an_unknown_objective_lists_the_valid_ones() -> None:
    with pytest.raises(ValueError, match="min_acceleration, min_torque, posture"):
        objectives.objective_named("fastest")
