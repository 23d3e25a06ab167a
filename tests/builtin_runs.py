"""Built-in tasks compiled once per test session, with every sample recorded.

:func:`compile_recorded` runs :func:`compile_task` (the library entry point behind ``hybridtask
compile``) and records the samples it streams on the way (it wraps
``hybridtask.commands.compile.compile_blocks`` for the duration of the call). The
``builtin_run`` fixture of ``conftest.py`` compiles each built-in task this way once per session
(per xdist worker), at its own rate and with its MCAP log, for every test that needs it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

import hybridtask.commands.compile as compiler_module
from hybridtask.commands.compile import CompiledSample, CompileResult, compile_task
from hybridtask.model.system import ContactSystem
from hybridtask.run.blocks import CompiledBlock
from hybridtask.run.reference import TaskProfiles
from hybridtask.taskfile.spec import Task

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Run:
    """One compile: its result, its system and profiles, and every sample as arrays."""

    task: Task
    result: CompileResult
    system: ContactSystem
    profiles: TaskProfiles
    t: Array  # (N,)
    q: Array  # (N, n)
    qdot: Array
    qddot: Array
    u: Array
    s: Array  # (N, e)
    sdot: Array
    sddot: Array
    lambda_A: Array  # (N, d), caused by u (forward dynamics at the sample)
    lambda_R: Array  # (N, 6 − e)
    F: Array  # (N, 6), wrench by the robot on the environment
    rhs: Array  # (N, 6), Q [λ_A; λ_R; s̈_K] − m of the sample's law
    checks: dict[str, Array]  # per-sample check values
    log: Path | None

    def check(self, name: str) -> Any:
        """The compile's result for check ``name``."""
        by_name = {c.name: c for c in self.result.checks}
        assert name in by_name, f"check {name} missing; have {sorted(by_name)}"
        return by_name[name]


def stack_samples(samples: list[CompiledSample]) -> dict[str, Any]:
    def rows(get: Callable[[CompiledSample], Any]) -> Array:
        return np.array([np.asarray(get(x), dtype=float) for x in samples])

    names = list(samples[0].checks)
    return {
        "t": rows(lambda x: x.t), "q": rows(lambda x: x.state.q),
        "qdot": rows(lambda x: x.state.qdot), "qddot": rows(lambda x: x.dynamics.qddot),
        "u": rows(lambda x: x.control.u), "s": rows(lambda x: x.state.s),
        "sdot": rows(lambda x: x.state.sdot), "sddot": rows(lambda x: x.dynamics.sddot),
        "lambda_A": rows(lambda x: x.dynamics.lambda_A),
        "lambda_R": rows(lambda x: x.dynamics.lambda_R), "F": rows(lambda x: x.dynamics.F),
        "rhs": rows(lambda x: x.control.rhs),
        "checks": {c: np.array([x.checks.get(c, np.nan) for x in samples]) for c in names},
    }


def compile_recorded(task: Task, output: Path | None = None,
                     objective: str | None = None) -> Run:
    """``compile_task`` on ``task``, recording the samples it streams."""
    recorded: list[CompiledSample] = []
    seen: dict[str, Any] = {}
    original = compiler_module.compile_blocks

    def recording(system: ContactSystem, profiles: TaskProfiles,
                  **kwargs: Any) -> Iterator[CompiledBlock]:
        seen["system"], seen["profiles"] = system, profiles
        for block in original(system, profiles, **kwargs):
            recorded.extend(block.samples())
            yield block

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(compiler_module, "compile_blocks", recording)
        result = compile_task(task, output, objective=objective)
    assert recorded and len(recorded) == result.samples, (
        f"recorded {len(recorded)} of {result.samples} samples: compile_task no longer "
        "streams through hybridtask.commands.compile.compile_blocks; update compile_recorded")
    return Run(task=task, result=result, system=seen["system"], profiles=seen["profiles"],
               log=output, **stack_samples(recorded))
