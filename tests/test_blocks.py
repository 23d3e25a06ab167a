"""Compile's block loop (:mod:`hybridtask.run.blocks`) against the sample-by-sample path.

The chain of a block and the path of one law call, one torque QP and one step per sample
must give the same trajectory, also where torque limits are active in the middle of a
block (those samples go through OSQP) and across a padded last block.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hybridtask.model.system import build_system
from hybridtask.run.blocks import BLOCK, _law_inputs, _Run, compile_blocks
from hybridtask.run.reference import reference_blocks, retimed, task_profiles
from hybridtask.taskfile import load_task

TASKS = Path(__file__).resolve().parents[1] / "tasks"


def _limited(tmp_path: Path, limit: float) -> Path:
    """The 7-R arm's crank task with joint2's effort limit at ``limit`` [N·m] (it needs
    37.9 N·m at t = 0.22 s; the arm is redundant, so the QP moves the torque to the others)."""
    text = (TASKS / "crank_free_knob_arm7.yaml").read_text(encoding="utf-8")
    text = text.replace("urdf: robots/", f"urdf: {TASKS}/robots/")
    efforts = f"[87, {limit:g}, 87, 87, 12, 12, 12]"
    text = text.replace("  frame: tool0\n", f"  frame: tool0\n  limits: {{effort: {efforts}}}\n")
    path = tmp_path / "limited.yaml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize("limit", [36.0, 87.0], ids=["active", "inactive"])
def test_blocks_equal_the_sample_by_sample_path(limit: float, tmp_path: Path) -> None:
    task = load_task(_limited(tmp_path, limit))
    system = build_system(task)
    profiles = retimed(task_profiles(task, system.environment), duration=0.6)
    blocks = list(compile_blocks(system, profiles))
    assert sum(len(b) for b in blocks) == profiles.samples
    assert profiles.samples % BLOCK  # a padded last block
    starts = np.cumsum([0, *(len(b) for b in blocks)])
    qp = [int(start) + i for b, start in zip(blocks, starts, strict=False)
          for i, s in b.solutions.items() if s.status == "solved"]  # sample indices
    if limit < 40:  # the limit binds over part of the task, in the middle of blocks
        assert 0 < len(qp) < profiles.samples // 2 and min(qp) % BLOCK
    else:
        assert not qp
    run = _Run(system, profiles, task.task.redundancy.objective)
    refs = reference_blocks(profiles, system.environment, forces=False, block=BLOCK)
    for block, ref in zip(blocks, refs, strict=True):
        inputs, _ = _law_inputs(ref, profiles.motion_mask)
        for i in range(len(block)):
            one, solution = run.one(float(ref.t[i]), inputs[i])
            run.x = one.ends[0]
            np.testing.assert_allclose(block.u[i], solution.u, rtol=1e-12, atol=1e-12)
            for key, value in one.start.items():
                np.testing.assert_allclose(block.start[key][i], value[0], rtol=1e-12,
                                           atol=1e-12, err_msg=key)
            for key, value in one.step.items():
                np.testing.assert_allclose(block.step[key][i], value[0], rtol=1e-12,
                                           atol=1e-12, err_msg=key)
            if i not in block.solutions:  # a chain's row: the closed form held
                assert solution.status == "solved_closed_form"
