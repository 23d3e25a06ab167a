"""Simulate's block loop (:mod:`hybridtask.run.simulation`) against the per-sample loop of
``tests/simulate_oracle.py``.

Feedforward, the plant's block is the same compiled steps chained: equal to rounding. Hybrid,
the block's law is the compiled law (the robot's terms as CasADi expressions, the
measurement's least squares by QR) where the oracle's is Pinocchio's and numpy's SVD: equal
to the rounding that the closed loop carries, also where torque limits bind from the middle
of a block (those samples go through OSQP) and across a padded last block.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from helpers import cli_invoke, cli_output
from mcap.reader import make_reader
from mcap.writer import Writer
from simulate_oracle import simulate_per_sample

from hybridtask.commands.compile import compile_task
from hybridtask.commands.simulate import SimulationOptions, perturbed_task, simulate_task
from hybridtask.errors import TaskFileError
from hybridtask.log import read_log
from hybridtask.model.system import build_system
from hybridtask.run.blocks import BLOCK
from hybridtask.run.reference import task_profiles
from hybridtask.run.state import State
from hybridtask.run.step_kernels import SampleKernels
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
    for prefix in ("sim_s_tracking", "sim_lambda_tracking"):  # the worst over the units
        worst[prefix] = max((v for n, v in worst.items() if n.startswith(f"{prefix}_")),
                            default=0.0)
    for name, key in (("sim_s_tracking", "sim_s_tracking"),
                      ("sim_lambda_tracking", "sim_lambda_tracking"),
                      ("velocity_residual", "velocity"), ("coupling_residual", "coupling")):
        want = float(np.max(expected[key]))
        assert abs(worst[name] - want) <= tol_force * max(1.0, want), name


# ---------------------------------------------------------------------------- --torques


@pytest.fixture(scope="module")
def compiled_short(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("torques") / "compiled.mcap"
    compile_task(FREE_SHORT, path)
    return path


def _copy(tmp_path: Path, header: str) -> Path:
    """FREE_SHORT's text after ``header`` (its robot found from tmp_path)."""
    text = FREE_SHORT.read_text(encoding="utf-8").replace(
        "urdf: ../../../tasks/robots/", f"urdf: {TASKS}/robots/")
    path = tmp_path / "task.yaml"
    path.write_text(header + text, encoding="utf-8")
    return path


def test_torques_of_another_task_are_refused(tmp_path: Path, compiled_short: Path) -> None:
    other = _copy(tmp_path, "# another task file: the same torques, another text\n")
    logged = read_log(compiled_short).summary["input_sha256"]
    ours = hashlib.sha256(other.read_text(encoding="utf-8").encode()).hexdigest()
    assert logged != ours
    args = ("simulate", other, "--torques", compiled_short, "-o", tmp_path / "out")
    refused = cli_invoke(*args)
    out = cli_output(refused)
    assert refused.exit_code == 2, out
    assert logged in out and ours in out and "--allow-other-task" in out
    assert not (tmp_path / "out").exists()
    allowed = cli_invoke(*args, "--allow-other-task", "--json")
    assert allowed.exit_code == 0, cli_output(allowed)
    assert json.loads(allowed.stdout)["passed"] is True


def test_a_perturbed_plant_is_not_another_task(tmp_path: Path, compiled_short: Path) -> None:
    # --set/--scale perturb the plant, not the task the torques were compiled for
    result = cli_invoke("simulate", FREE_SHORT, "--torques", compiled_short, "--scale",
                        "I_c=1.2", "--set", "m_c=1.1", "-o", "/dev/null", "--json")
    assert result.exit_code in (0, 1), cli_output(result)  # 1: a tracking check fails
    assert "input_sha256" not in cli_output(result)
    r = simulate_task(FREE_SHORT, SimulationOptions(torques=compiled_short, scale={"I_c": 1.2}))
    assert r.parameters["I_c"] == 1.2 * r.nominal_parameters["I_c"]


def test_torques_without_a_task_hash_are_refused(tmp_path: Path, compiled_short: Path
                                                 ) -> None:
    # a log that records no input_sha256 (not compile's) is refused unless allowed
    bare = tmp_path / "bare.mcap"
    with compiled_short.open("rb") as f, bare.open("wb") as out:
        reader, writer = make_reader(f), Writer(out)
        writer.start()
        channels: dict[int, int] = {}
        for schema, channel, message in reader.iter_messages(topics=["/joint_states"]):
            if channel.id not in channels:
                sid = writer.register_schema(schema.name, schema.encoding, schema.data)
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, sid)
            writer.add_message(channels[channel.id], log_time=message.log_time,
                               data=message.data, publish_time=message.publish_time)
        writer.finish()
    with pytest.raises(TaskFileError, match="record no input_sha256"):
        simulate_task(FREE_SHORT, SimulationOptions(torques=bare))
    r = simulate_task(FREE_SHORT, SimulationOptions(torques=bare, allow_other_task=True))
    assert r.passed


# ------------------------------------------------------------ the numbers are inputs


def test_one_build_serves_a_perturbed_plant() -> None:
    # the on-the-fly compile's functions, given the plant's numbers, are the plant's
    task = load_task(FREE_SHORT)
    plant_task = perturbed_task(task, {"D_c": 0.3}, {"I_c": 1.2, "m_c": 0.9})
    plant_task = dataclasses.replace(plant_task, robot=dataclasses.replace(
        plant_task.robot, damping=tuple(0.2 + 0.1 * i for i in range(6))))
    nominal, plant = build_system(task), build_system(plant_task)
    mask = task_profiles(task, nominal.environment).motion_mask
    shared = SampleKernels(nominal, mask, "min_torque").rebound(plant)
    own = SampleKernels(plant, mask, "min_torque", with_control=False)
    init = plant.require_initial_state()
    x = State(init.q, init.qdot, init.s, init.sdot)
    u = np.linspace(-5.0, 5.0, 6)

    def flat(kernels: SampleKernels) -> np.ndarray:
        """Every output of 3 steps from x under u."""
        out = kernels.steps(x, u, 1e-3, 3)
        return np.concatenate([np.ravel(v) for part in out
                               for v in (part if isinstance(part, tuple) else (part,))])

    assert not np.array_equal(flat(shared), flat(SampleKernels(nominal, mask, "min_torque")))
    np.testing.assert_array_equal(flat(shared), flat(own))  # the plant's numbers, exactly


def test_the_measurement_is_the_same_code_for_other_numbers() -> None:
    task = load_task(TASKS / "drawer_friction.yaml")
    other = dataclasses.replace(task, parameters={k: 1.1 * v for k, v in
                                                  task.parameters.items()})
    sources = []
    for t in (task, other):
        system = build_system(t)
        mask = task_profiles(t, system.environment).motion_mask
        kernels = SampleKernels(system, mask, "min_torque", compile_c=False,
                                with_measurement=True)
        generator = ca.CodeGenerator("m.c", {"with_header": False})
        generator.add(kernels._measurement)
        sources.append(str(generator.dump()))
    assert sources[0] == sources[1]
