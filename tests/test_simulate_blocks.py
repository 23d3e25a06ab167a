"""Simulate's block loop (:mod:`hybridtask.run.simulation`) against the per-sample loop of
``tests/simulate_oracle.py``.

Feedforward, the plant's block is the same compiled steps chained: equal to rounding. Hybrid,
the block's law is the compiled law (the robot's terms as CasADi expressions, the
measurement's least squares by QR) where the oracle's is Pinocchio's and numpy's SVD: equal
to the rounding that the closed loop carries, also where torque limits bind from the middle
of a block (those samples go through OSQP) and across a padded last block.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from simulate_oracle import simulate_per_sample

from hybridtask.commands.simulate import SimulationOptions, simulate_task
from hybridtask.run.blocks import BLOCK
from hybridtask.taskfile import load_task

ROOT = Path(__file__).resolve().parents[1]
TASKS = ROOT / "tasks"
FREE_SHORT = Path(__file__).resolve().parent / "data" / "simulate" / "crank_free_short.yaml"


def _limited(tmp_path: Path) -> Path:
    """The 7-R arm's crank task with joint2's effort limit at 36 N·m (it needs 37.9 N·m at
    t = 0.22 s: the QP moves the torque to the other joints)."""
    text = (TASKS / "crank_free_knob_arm7.yaml").read_text(encoding="utf-8")
    text = text.replace("urdf: robots/", f"urdf: {TASKS}/robots/")
    text = text.replace("  frame: tool0\n",
                        "  frame: tool0\n  limits: {effort: [87, 36, 87, 87, 12, 12, 12]}\n")
    path = tmp_path / "limited.yaml"
    path.write_text(text, encoding="utf-8")
    return path


# (task, options, relative tolerance of u and the state, of λ and F): a tolerance is relative
# to the largest |value| of the series (at least 1)
CASES = {
    "feedforward": (FREE_SHORT, SimulationOptions(), 1e-12, 1e-12),
    "hybrid-perturbed": (FREE_SHORT, SimulationOptions(controller="hybrid",
                                                       scale={"I_c": 1.2}), 1e-12, 1e-11),
    "hybrid-force-mode": (TASKS / "drawer_friction.yaml",
                          SimulationOptions(controller="hybrid", duration=0.7), 1e-12, 1e-11),
    "feedforward-limited": (None, SimulationOptions(duration=0.6), 1e-12, 1e-12),
    "hybrid-limited": (None, SimulationOptions(controller="hybrid", duration=0.6,
                                               scale={"I_c": 1.2}), 1e-12, 1e-11),
}


@pytest.mark.parametrize("case", list(CASES))
def test_blocks_equal_the_per_sample_loop(case: str, tmp_path: Path) -> None:
    path, options, tol, tol_force = CASES[case]
    task = load_task(path if path is not None else _limited(tmp_path))
    r = simulate_task(task, options)
    expected = simulate_per_sample(task, options)
    assert len(r.t) == len(expected["t"]) and len(r.t) % BLOCK  # a padded last block
    if path is None:  # the limit binds from the middle of a block on
        saturated = np.flatnonzero(np.isclose(np.abs(r.u[:, 1]), 36.0, rtol=1e-9))
        assert 0 < len(saturated) < len(r.t) // 2 and saturated[0] % BLOCK
    for key in ("t", "s", "sdot", "q", "qdot", "u", "lam", "F", "coupling", "energy"):
        want = expected[key]
        scale = max(1.0, float(np.max(np.abs(want))))
        bound = tol_force if key in ("lam", "F") else tol
        np.testing.assert_allclose(getattr(r, key), want, rtol=0, atol=bound * scale,
                                   err_msg=key)
    # the energy balance's residuals are round-off [J]: equal to it
    np.testing.assert_allclose(r.energy_residual, expected["energy_residual"], rtol=0,
                               atol=1e-12 * max(1.0, float(np.max(np.abs(r.energy)))))
    worst = {c.name: c.value for c in r.checks}
    for name, key in (("sim_s_tracking", "sim_s_tracking"),
                      ("sim_lambda_tracking", "sim_lambda_tracking"),
                      ("velocity_residual", "velocity"), ("coupling_residual", "coupling")):
        want = float(np.max(expected[key]))
        assert abs(worst[name] - want) <= tol_force * max(1.0, want), name
