"""The task's numbers are inputs of the compiled functions, never constants folded into them —
the environment's parameters, the robot's base placement, tool offset, damping and armature:
tasks that differ only in their numbers share the generated code, and gcc runs once."""

from __future__ import annotations

import dataclasses
import tempfile

import casadi as ca
import numpy as np
import pytest
from conftest import load_builtin
from coupled_oracle import forward_dynamics
from helpers import with_parameters

from hybridtask.model import robot_terms
from hybridtask.model.system import build_system
from hybridtask.run.reference import task_profiles
from hybridtask.run.state import State
from hybridtask.run.step_kernels import SampleKernels
from hybridtask.taskfile.spec import Task, Transform

CHANGED = {"I_c": 0.045, "m_c": 1.6, "D_c": 0.2, "l_c": 0.08, "g": 9.79}


def _changed(task: Task) -> Task:
    """Other parameters, and the robot moved, turned and given another tool and joints."""
    robot = dataclasses.replace(
        task.robot, base=Transform((0.02, -0.03, 0.01), (0.01, -0.02, 0.05)),
        tool=Transform((0.0, 0.01, 0.055), (0.0, -1.5707963267948966, 0.02)),
        damping=tuple(0.3 + 0.1 * i for i in range(6)), armature=(0.12,))
    return dataclasses.replace(with_parameters(task, **CHANGED), robot=robot)


def _kernels(task: object, compile_c: bool) -> tuple[SampleKernels, object]:
    system = build_system(task)  # type: ignore[arg-type]
    profiles = task_profiles(task, system.environment)  # type: ignore[arg-type]
    return SampleKernels(system, profiles.motion_mask, "min_torque", compile_c=compile_c), system


def _source(fn: ca.Function) -> str:
    generator = ca.CodeGenerator(f"{fn.name()}.c", {"with_header": False})
    generator.add(fn)
    return str(generator.dump())


def test_other_numbers_generate_the_same_code() -> None:
    task = load_builtin("crank_free_knob")
    nominal, _ = _kernels(task, compile_c=False)
    changed, _ = _kernels(_changed(task), compile_c=False)
    for a, b in ((nominal._control.fn, changed._control.fn),
                 (nominal._step.fn, changed._step.fn)):
        assert _source(a) == _source(b)


def test_other_numbers_run_no_compiler(monkeypatch: pytest.MonkeyPatch) -> None:
    task = load_builtin("crank_free_knob")
    _kernels(task, compile_c=True)  # builds (or finds) the libraries once
    calls: list[object] = []
    for name in ("run", "Popen"):  # gcc is started with Popen; run for any other tool
        real = getattr(robot_terms.subprocess, name)

        def counted(*args: object, _real: object = real, **kwargs: object) -> object:
            calls.append(args)
            return _real(*args, **kwargs)  # type: ignore[operator]

        monkeypatch.setattr(robot_terms.subprocess, name, counted)
    _kernels(_changed(task), compile_c=True)
    assert calls == []
    with tempfile.TemporaryDirectory() as empty:  # the watch sees gcc where it runs
        monkeypatch.setenv("XDG_CACHE_HOME", empty)
        _kernels(_changed(task), compile_c=True)
    assert calls


def test_the_numbers_given_are_the_numbers_used() -> None:
    """The changed task's compiled dynamics equal the numpy model (Pinocchio) at its own
    numbers."""
    task = load_builtin("crank_free_knob")
    fused, system = _kernels(_changed(task), compile_c=True)
    nominal, _ = _kernels(task, compile_c=True)
    init = system.require_initial_state()  # type: ignore[attr-defined]
    x = State(init.q, init.qdot, init.s, init.sdot)
    u = np.linspace(-3.0, 3.0, system.robot.n)  # type: ignore[attr-defined]
    st = system.terms(*x)  # type: ignore[attr-defined]
    expected = forward_dynamics(st.robot, st.env, system.k, u)  # type: ignore[attr-defined]
    got = fused.step(x, u, 1e-3).start
    for a, b in zip(got, expected, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10)
    other = nominal.step(x, u, 1e-3).start
    assert np.max(np.abs(other.sddot - got.sddot)) > 1e-3  # the parameters do act
