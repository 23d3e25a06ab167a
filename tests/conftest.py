"""Shared fixtures: the built-in tasks, loaded once per session."""

from __future__ import annotations

from pathlib import Path

import pytest

from hybridtask.model.system import ContactSystem, build_system
from hybridtask.taskfile import load_task
from hybridtask.taskfile.spec import Task

ROOT = Path(__file__).resolve().parent.parent
TASKS = ROOT / "tasks"
BUILTIN_TASKS = sorted(TASKS.glob("*.yaml"))


def load_builtin(name: str) -> Task:
    """A built-in task by file stem, e.g. ``crank_free_knob``."""
    return load_task(TASKS / f"{name}.yaml")


@pytest.fixture(scope="session")
def crank_free() -> ContactSystem:
    return build_system(load_builtin("crank_free_knob"))


@pytest.fixture(scope="session")
def crank_fixed() -> ContactSystem:
    return build_system(load_builtin("crank_fixed_knob"))
