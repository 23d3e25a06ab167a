"""Test helpers: random consistent states of a contact system, task variants."""

from __future__ import annotations

import dataclasses

import numpy as np
from typer.testing import CliRunner, Result

from hybridtask.cli import app
from hybridtask.model.system import ContactSystem, build_system
from hybridtask.taskfile.spec import Task


def with_parameters(task: Task, **values: float) -> Task:
    """The task with some parameters changed."""
    return dataclasses.replace(task, parameters={**task.parameters, **values})


def with_environment(task: Task, **fields: object) -> Task:
    """The task with fields of its environment section replaced (e.g. reaction=None)."""
    return dataclasses.replace(task, environment=dataclasses.replace(task.environment, **fields))


def consistent_state(system: ContactSystem, rng: np.random.Generator, spread: float = 0.5):
    """A random (q, q̇, s, ṡ) satisfying k(q) = Γ(s) and J q̇ = T ṡ (n = 6)."""
    env = system.environment
    init = system.initial_state()
    for _ in range(50):
        s = env.s0 + rng.uniform(-spread, spread, env.e)
        sd = rng.uniform(-1.0, 1.0, env.e)
        ik = system.robot.inverse_kinematics(system.environment_pose(s), init.q)
        if not ik.converged:
            continue
        terms = env.terms(s, sd)
        qd = system.robot.velocity_from_contact(ik.q, terms.T @ sd)
        rt = system.robot.terms(ik.q, qd)
        if np.linalg.norm(rt.J @ qd - terms.T @ sd) < 1e-10:
            return ik.q, qd, s, sd
    raise AssertionError("no consistent state found")


def rebuild(task: Task) -> ContactSystem:
    return build_system(task)


def cli_invoke(*args: object) -> Result:
    """``hybridtask ARGS`` through typer's CliRunner."""
    return CliRunner().invoke(app, [str(a) for a in args])


def cli_output(result: Result) -> str:
    """stdout and stderr, whichever way this typer version captures them."""
    text = result.output
    try:
        stderr = result.stderr
    except ValueError:  # stderr not captured separately
        stderr = ""
    if stderr and stderr not in text:
        text += stderr
    return text
