"""Shared fixtures: the built-in tasks, loaded, validated and compiled once per session.

With pytest-xdist a session is a worker's: each worker compiles a built-in task at most once,
the first time one of its tests asks for it.

Hypothesis runs derandomized (profile ``ci``): every run draws the same examples, so that CI
passes or fails on the code, not on the draw. ``HYPOTHESIS_PROFILE=explore`` draws new ones.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import pytest
from builtin_runs import Run, compile_recorded
from hypothesis import settings

from hybridtask.commands.validate import ValidationReport, validate_task
from hybridtask.model.system import ContactSystem, build_system
from hybridtask.taskfile import load_task
from hybridtask.taskfile.spec import Task

ROOT = Path(__file__).resolve().parent.parent
TASKS = ROOT / "tasks"
BUILTIN_TASKS = sorted(TASKS.glob("*.yaml"))
settings.register_profile("ci", derandomize=True, database=None)
settings.register_profile("explore")
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

PATH_RATE = 200.0  # [Hz]: the validate path check of the shared reports (compile's own loop)


def load_builtin(name: str) -> Task:
    """A built-in task by file stem, e.g. ``crank_free_knob``."""
    return load_task(TASKS / f"{name}.yaml")


@pytest.fixture(scope="session")
def crank_free() -> ContactSystem:
    return build_system(load_builtin("crank_free_knob"))


@pytest.fixture(scope="session")
def crank_fixed() -> ContactSystem:
    return build_system(load_builtin("crank_fixed_knob"))


@pytest.fixture(scope="session")
def builtin_run(tmp_path_factory: pytest.TempPathFactory) -> Callable[[str], Run]:
    """``builtin_run(stem)``: that built-in task compiled once per session, at its own rate,
    its MCAP log written and every sample recorded (``builtin_runs.Run``). Read-only."""
    folder = tmp_path_factory.mktemp("builtin")
    runs: dict[str, Run] = {}

    def get(name: str) -> Run:
        if name not in runs:
            runs[name] = compile_recorded(load_builtin(name), folder / f"{name}.mcap")
        return runs[name]

    return get


@pytest.fixture(scope="session")
def builtin_validation() -> Callable[[str], ValidationReport]:
    """``builtin_validation(stem)``: ``validate_task`` of that built-in task once per session,
    its path checked at :data:`PATH_RATE` (``--path-rate``)."""
    reports: dict[str, ValidationReport] = {}

    def get(name: str) -> ValidationReport:
        if name not in reports:
            reports[name] = validate_task(TASKS / f"{name}.yaml", path_rate=PATH_RATE)
        return reports[name]

    return get
