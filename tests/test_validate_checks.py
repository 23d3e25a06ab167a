"""Checks of validate that need a task variant to fail."""

from __future__ import annotations

import dataclasses

from conftest import load_builtin

from hybridtask.commands.validate import validate_task


def _check(report, name):
    return next(c for c in report.checks if c.name == name)


def test_fast_damped_wrist_is_reported() -> None:
    """Without rotor inertia the wrist's damping/inertia mode (~3.9 kHz) beats 1 kHz ZOH."""
    task = load_builtin("crank_free_knob")
    assert _check(validate_task(task), "damping_sample_ratio").passed
    bare = dataclasses.replace(task, robot=dataclasses.replace(task.robot, armature=None))
    check = _check(validate_task(bare), "damping_sample_ratio")
    assert not check.passed and check.value > 3.0, check
