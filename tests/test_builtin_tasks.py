"""Every built-in task passes as documented: ``validate``, ``compile`` and its default
``simulate`` (the task file's own simulate defaults) exit 0, every check passing.

Each task is compiled once, at its own rate, with its MCAP log; simulate's feedforward reads
its torques from that log (the torques it would compile on the fly, bit for bit). Validate's
path check at the task's rate is compile's own loop (tests/test_validate_predicts_compile.py
shows its values equal compile's), so here it runs at a coarser ``--path-rate``.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import BUILTIN_TASKS

from hybridtask.commands.compile import compile_task
from hybridtask.commands.simulate import SimulationOptions, resolved_options, simulate_task
from hybridtask.commands.validate import validate_task
from hybridtask.log import read_log
from hybridtask.taskfile import load_task

PATH_RATE = 200.0  # [Hz]
ONCE = ("/tf_static", "/robot_description", "/environment/description")  # at t = 0


def _failed(checks) -> list[str]:
    return [f"{c.name} {c.value:.3g} (tolerance {c.tolerance:g}, t = {c.time})"
            for c in checks if not c.passed]


@pytest.mark.parametrize("path", BUILTIN_TASKS, ids=lambda p: p.stem)
def test_builtin_task_validates_compiles_and_simulates(path: Path, tmp_path: Path) -> None:
    task = load_task(path)
    report = validate_task(task, path_rate=PATH_RATE)
    assert report.passed, _failed(report.checks)
    log = tmp_path / f"{path.stem}.mcap"
    result = compile_task(task, log)
    assert result.passed, _failed(result.checks)
    contents = read_log(log)  # every CRC checked; one message per sample on each topic
    assert {t: n for t, n in contents.topics.items() if t not in ONCE} == {
        t: result.samples for t in contents.topics if t not in ONCE}
    assert all(contents.topics[t] == 1 for t in ONCE)
    assert {path.name, task.robot.urdf.name} <= set(contents.attachments)
    simulation = simulate_task(task, SimulationOptions(torques=log))  # hybrid ignores torques
    assert simulation.passed, (simulation.controller, _failed(simulation.checks))
    assert simulation.controller == resolved_options(SimulationOptions(), task).controller
