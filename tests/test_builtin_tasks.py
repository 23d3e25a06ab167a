"""Every built-in task passes as documented: ``validate``, ``compile`` and its default
``simulate`` (the task file's own simulate defaults) exit 0, every check passing.

Each task is compiled once per session, at its own rate, with its MCAP log (the ``builtin_run``
fixture); simulate's feedforward reads its torques from that log (the torques it would compile
on the fly, bit for bit). Validate's path check at the task's rate is compile's own loop
(tests/test_validate_predicts_compile.py shows its values equal compile's), so the shared
report (``builtin_validation``) checks it at a coarser ``--path-rate``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from builtin_runs import Run
from conftest import BUILTIN_TASKS

from hybridtask.commands.simulate import SimulationOptions, resolved_options, simulate_task
from hybridtask.commands.validate import ValidationReport
from hybridtask.log import read_log

ONCE = ("/tf_static", "/robot_description", "/environment/description")  # at t = 0


def _failed(checks) -> list[str]:
    return [f"{c.name} {c.value:.3g} (tolerance {c.tolerance:g}, t = {c.time})"
            for c in checks if not c.passed]


@pytest.mark.parametrize("path", BUILTIN_TASKS, ids=lambda p: p.stem)
def test_builtin_task_validates_compiles_and_simulates(
        path: Path, builtin_run: Callable[[str], Run],
        builtin_validation: Callable[[str], ValidationReport]) -> None:
    report = builtin_validation(path.stem)
    assert report.passed, _failed(report.checks)
    run = builtin_run(path.stem)
    task, result, log = run.task, run.result, run.log
    assert log is not None
    assert result.passed, _failed(result.checks)
    contents = read_log(log)  # every CRC checked; one message per sample on each topic
    assert {t: n for t, n in contents.topics.items() if t not in ONCE} == {
        t: result.samples for t in contents.topics if t not in ONCE}
    assert all(contents.topics[t] == 1 for t in ONCE)
    assert {path.name, task.robot.urdf.name} <= set(contents.attachments)
    simulation = simulate_task(task, SimulationOptions(torques=log))  # hybrid ignores torques
    assert simulation.passed, (simulation.controller, _failed(simulation.checks))
    assert simulation.controller == resolved_options(SimulationOptions(), task).controller
