"""Environments from an object's URDF (environment.urdf, docs/model.md#an-environment-from-a-urdf).

- the crank as a URDF object ≡ the crank as a Lagrangian (crank_free_knob.yaml), and the drawer
  (a prismatic joint with Coulomb friction) ≡ drawer_friction.yaml: the same T, Ṫṡ, B_E, n_E,
  torques and F, to 1e-10;
- the d = 2 door (door_lever.yaml) against an independent full-coordinate KKT oracle: the
  robot and the door each loaded by Pinocchio from their URDFs (the latch locked by
  ``buildReducedModel``), a 6-D weld between the hand's C and the door's grip: q̈, s̈ and F to
  1e-8 at random states; compile's energy balances to 1e-6;
- the object's numbers are inputs of the generated code;
- bad objects are refused with file:line:col.
"""

from __future__ import annotations

import dataclasses
import math
import textwrap
from collections.abc import Callable
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest
import yaml
from builtin_runs import Run
from conftest import ROOT, TASKS, load_builtin
from coupled_oracle import forward_dynamics
from numpy.typing import NDArray

from hybridtask.errors import TaskFileError
from hybridtask.model.environment import EnvironmentModel
from hybridtask.model.system import ContactSystem, build_system
from hybridtask.run.blocks import compile_blocks
from hybridtask.run.reference import task_profiles
from hybridtask.taskfile import load_task
from hybridtask.taskfile.spec import Task

Array = NDArray[np.float64]
CRANK_URDF_TASK = ROOT / "tests" / "data" / "crank_free_knob_urdf.yaml"
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
EQUAL = 1e-10
ORACLE = 1e-8


def _random_states(env: EnvironmentModel, rng: np.random.Generator, count: int
                   ) -> list[tuple[Array, Array]]:
    return [(env.s0 + rng.uniform(-3.0, 3.0, env.e), 2.0 * rng.standard_normal(env.e))
            for _ in range(count)]


def _compiled(task: Task, builtin_run: Callable[[str], Run]) -> dict[str, Array]:
    """The torques u, the wrench F and the states of compile's whole trajectory (a built-in
    task's from the session's compile)."""
    if task.path.parent == TASKS:
        run = builtin_run(task.path.stem)
        return {"u": run.u, "F": run.F, "s": run.s, "q": run.q}
    system = build_system(task)
    parts: dict[str, list[Array]] = {"u": [], "F": [], "s": [], "q": []}
    for block in compile_blocks(system, task_profiles(task, system.environment)):
        parts["u"].append(block.u)
        parts["F"].append(block.step["F"])
        parts["s"].append(block.start["s"])
        parts["q"].append(block.start["q"])
    return {k: np.concatenate(v) for k, v in parts.items()}


# --------------------------------------------------------------------------- equivalence


@pytest.fixture(scope="module", params=["crank", "drawer"])
def pair(request: pytest.FixtureRequest) -> tuple[Task, Task]:
    """(the Lagrangian task, the same task with the object from its URDF)."""
    if request.param == "crank":
        return load_builtin("crank_free_knob"), load_task(CRANK_URDF_TASK)
    return load_builtin("drawer_friction"), load_builtin("drawer_urdf")


def test_urdf_object_has_the_lagrangian_terms(pair: tuple[Task, Task]) -> None:
    """T, Ṫṡ, Y_R, Y_A, B_E, n_E, Γ(s) and the kinetic energy and dissipated power agree at
    random states; the potential energies differ by a constant only."""
    lagrangian, urdf = (build_system(t).environment for t in pair)
    assert urdf.names == lagrangian.names or urdf.e == lagrangian.e
    offset = None
    for s, sd in _random_states(lagrangian, np.random.default_rng(7), 40):
        a, b = urdf.terms(s, sd), lagrangian.terms(s, sd)
        for field in a._fields:
            np.testing.assert_allclose(getattr(a, field), getattr(b, field), rtol=0,
                                       atol=EQUAL, err_msg=f"{field} at s={s}, ṡ={sd}")
        ea, eb = urdf.energy(s, sd), lagrangian.energy(s, sd)
        assert ea.kinetic == pytest.approx(eb.kinetic, abs=EQUAL)
        assert ea.dissipated_power == pytest.approx(eb.dissipated_power, abs=EQUAL)
        offset = ea.potential - eb.potential if offset is None else offset
        assert ea.potential - eb.potential == pytest.approx(offset, abs=EQUAL)


def test_urdf_object_compiles_to_the_same_torques(pair: tuple[Task, Task],
                                                  builtin_run: Callable[[str], Run]) -> None:
    """compile's torques and contact wrenches along the whole task, sample for sample."""
    a, b = (_compiled(t, builtin_run) for t in pair)
    assert a["u"].shape == b["u"].shape and len(a["u"]) > 1000
    for key in ("u", "F", "s", "q"):
        scale = max(1.0, float(np.max(np.abs(b[key]))))
        err = float(np.max(np.abs(a[key] - b[key])))
        assert err <= EQUAL * scale, f"{key}: max difference {err:.3g}"


# --------------------------------------------------------------------------- the d = 2 oracle


def _rpy(values: list[float]) -> Array:
    r, p, y = (float(x) for x in values)
    return np.asarray(pin.rpy.rpyToMatrix(r, p, y))


class DoorOracle:
    """Robot and door from their URDFs (Pinocchio), welded at C; one KKT solve."""

    def __init__(self, path: Path) -> None:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
        par = {k: float(v) for k, v in doc["parameters"].items()}
        self.par = par
        rob, env = doc["robot"], doc["environment"]
        robot = pin.buildModelFromUrdf(str(path.parent / rob["urdf"]))
        tool = rob["tool"]
        parent = robot.frames[robot.getFrameId(rob["frame"])]
        self.robot_fid = robot.addFrame(pin.Frame(
            "oracle_C", parent.parentJoint, robot.getFrameId(rob["frame"]),
            parent.placement * pin.SE3(_rpy(tool["rpy"]), np.array(tool["xyz"], dtype=float)),
            pin.FrameType.OP_FRAME), False)
        robot.armature = np.full(robot.nv, float(rob["armature"]))
        self.robot, self.robot_data = robot, robot.createData()
        self.D = np.array(robot.damping, dtype=float)
        self.seed = np.array(rob["seed"], dtype=float)
        # The door: placed by rebuilding it under a fixed root placement, latch locked at 0.
        full = pin.buildModelFromUrdf(str(path.parent / env["urdf"]))
        latch = full.getJointId("latch")
        door = pin.buildReducedModel(full, [latch], pin.neutral(full))
        xyz = [par[x] for x in env["placement"]["xyz"]]
        base = pin.SE3(np.eye(3), np.array(xyz))
        for j in range(1, door.njoints):
            if door.parents[j] == 0:
                door.jointPlacements[j] = base * door.jointPlacements[j]
        grip = door.frames[door.getFrameId(env["frame"])]
        offset = pin.SE3(_rpy([0.0, math.pi / 2, 0.0]), np.zeros(3))
        self.door_fid = door.addFrame(pin.Frame("oracle_grip", grip.parentJoint,
                                                door.getFrameId(env["frame"]),
                                                grip.placement * offset,
                                                pin.FrameType.OP_FRAME), False)
        self.door, self.door_data = door, door.createData()
        assert [door.names[j] for j in (1, 2)] == ["hinge", "handle"]
        self.De = np.array(door.damping, dtype=float)  # URDF <dynamics damping>

    def extra(self, s: Array, sd: Array) -> Array:
        """The task's closer and handle spring, written out here."""
        p = self.par
        return np.array([-p["k_c"] * (s[0] - p["theta_0"]), -p["k_h"] * s[1] - p["tau_h"]])

    def gamma(self, s: Array) -> pin.SE3:
        pin.framesForwardKinematics(self.door, self.door_data, s)
        return self.door_data.oMf[self.door_fid].copy()

    def ik(self, target: pin.SE3, q: Array) -> tuple[Array, float]:
        err = math.inf
        for _ in range(100):
            pin.framesForwardKinematics(self.robot, self.robot_data, q)
            dM = self.robot_data.oMf[self.robot_fid].actInv(target)
            e = pin.log6(dM).vector
            err = float(np.linalg.norm(e))
            if err < 1e-13:
                break
            pin.computeJointJacobians(self.robot, self.robot_data, q)
            Jl = pin.getFrameJacobian(self.robot, self.robot_data, self.robot_fid,
                                      pin.ReferenceFrame.LOCAL)
            Jn = pin.Jlog6(dM.inverse()) @ Jl
            q = q + Jn.T @ np.linalg.solve(Jn @ Jn.T + 1e-10 * np.eye(6), e)
        return q, err

    @staticmethod
    def _side(model: pin.Model, data: pin.Data, fid: int, x: Array, xd: Array
              ) -> tuple[Array, Array, Array, Array]:
        nv = model.nv
        M = pin.crba(model, data, x)
        M = np.triu(M) + np.triu(M, 1).T
        b = np.array(pin.nonLinearEffects(model, data, x, xd)).reshape(nv)
        pin.computeJointJacobians(model, data, x)
        J = np.array(pin.getFrameJacobian(model, data, fid, _LWA)).reshape(6, nv)
        pin.forwardKinematics(model, data, x, xd, np.zeros(nv))
        gam = pin.getFrameClassicalAcceleration(model, data, fid, _LWA).vector.copy()
        return M, b, J, gam

    def state(self, s: Array, sd: Array, q_seed: Array) -> tuple[Array, Array, float]:
        q, err = self.ik(self.gamma(s), q_seed)
        pin.computeJointJacobians(self.robot, self.robot_data, q)
        J = pin.getFrameJacobian(self.robot, self.robot_data, self.robot_fid, _LWA)
        _, _, Je, _ = self._side(self.door, self.door_data, self.door_fid, s, sd)
        return q, np.linalg.lstsq(J, Je @ sd, rcond=None)[0], err

    def forward_dynamics(self, q: Array, qd: Array, s: Array, sd: Array, u: Array
                         ) -> tuple[Array, Array, Array]:
        Mr, br, Jr, gr = self._side(self.robot, self.robot_data, self.robot_fid, q, qd)
        Me, be, Je, ge = self._side(self.door, self.door_data, self.door_fid, s, sd)
        n, m = self.robot.nv, self.door.nv
        K = np.zeros((n + m + 6, n + m + 6))
        K[:n, :n], K[:n, n + m:] = Mr, Jr.T
        K[n:n + m, n:n + m], K[n:n + m, n + m:] = Me, -Je.T
        K[n + m:, :n], K[n + m:, n:n + m] = Jr, -Je
        rhs = np.concatenate((u - br - self.D * qd, -be - self.De * sd + self.extra(s, sd),
                              -(gr - ge)))
        x = np.linalg.solve(K, rhs)
        return x[:n], x[n:n + m], x[n + m:]


@pytest.fixture(scope="module")
def door() -> tuple[ContactSystem, DoorOracle, list[tuple[Array, Array, Array, Array, Array]]]:
    path = TASKS / "door_lever.yaml"
    system, oracle = build_system(load_task(path)), DoorOracle(path)
    rng = np.random.default_rng(20240612)
    q0, err = oracle.ik(oracle.gamma(np.zeros(2)), oracle.seed)
    assert err < 1e-12
    effort = np.array(oracle.robot.effortLimit, dtype=float)
    states = []
    while len(states) < 24:
        s = np.array([rng.uniform(-0.1, 0.8), rng.uniform(-0.7, 0.1)])
        sd = rng.standard_normal(2)
        q = q0
        for a in np.linspace(0.0, 1.0, 9)[1:]:
            q, _ = oracle.ik(oracle.gamma(a * s), q)
        q, qd, err = oracle.state(s, sd, q)
        if err < 1e-12:
            u = (np.zeros(6) if len(states) % 6 == 0
                 else rng.uniform(-0.3, 0.3, 6) * effort)
            states.append((q, qd, s, sd, u))
    return system, oracle, states


def test_door_geometry_matches_pinocchio(door) -> None:
    """Γ(s) and T are the door's grip pose and its LOCAL_WORLD_ALIGNED Jacobian."""
    system, oracle, states = door
    for q, _, s, sd, _ in states:
        pose = system.environment_pose(s)
        ref = oracle.gamma(s)
        np.testing.assert_allclose(pose.homogeneous, ref.homogeneous, atol=1e-13)
        _, _, Je, gam = oracle._side(oracle.door, oracle.door_data, oracle.door_fid, s, sd)
        env = system.environment.terms(s, sd)
        np.testing.assert_allclose(env.T, Je, atol=1e-13)
        np.testing.assert_allclose(env.Tdot_sdot, gam, atol=1e-12)
        np.testing.assert_allclose(system.robot.terms(q, np.zeros(6)).pose.homogeneous,
                                   ref.homogeneous, atol=1e-11)


@pytest.mark.parametrize("quantity", ["qddot", "sddot", "F"])
def test_door_forward_dynamics_matches_the_kkt_oracle(door, quantity: str) -> None:
    """q̈, s̈ and F of (25)–(29) equal the full-coordinate KKT's to 1e-8 (rel. max(1, |x|))."""
    system, oracle, states = door
    worst = 0.0
    for q, qd, s, sd, u in states:
        ref = dict(zip(("qddot", "sddot", "F"), oracle.forward_dynamics(q, qd, s, sd, u),
                       strict=True))
        terms = system.terms(q, qd, s, sd)
        got = forward_dynamics(terms.robot, terms.env, system.k, u)
        a, b = np.asarray(getattr(got, quantity)), ref[quantity]
        worst = max(worst, float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b)))))
    assert worst <= ORACLE, f"{quantity}: max rel. error {worst:.3g}"


def test_door_energy_balance(builtin_run: Callable[[str], Run]) -> None:
    """compile's energy balances of the d = 2 door close to 1e-6 (docs/model.md#energy-balance)."""
    run = builtin_run("door_lever")
    for name in ("energy_balance_robot", "energy_balance_environment"):
        check = run.check(name)
        assert check.passed and check.value <= 1e-6, (name, check.value)


# --------------------------------------------------------------------------- numbers are inputs


def _source(env: EnvironmentModel) -> str:
    generator = ca.CodeGenerator("environment_terms.c", {"with_header": False})
    generator.add(env._terms_fn)
    return str(generator.dump())


def test_object_numbers_are_inputs() -> None:
    """Another placement, offset, locked value and damping: the same generated code."""
    task = load_builtin("door_lever")
    obj = task.environment.urdf
    assert obj is not None
    expr = obj.placement[0][0]
    moved = dataclasses.replace(
        obj, placement=((dataclasses.replace(expr, text="x_d + 0.01"), *obj.placement[0][1:]),
                        obj.placement[1]),
        locked={"latch": dataclasses.replace(obj.locked["latch"], text="0.01")},
        damping={**obj.damping, "hinge": dataclasses.replace(expr, text="0.7")})
    other = dataclasses.replace(task, environment=dataclasses.replace(task.environment,
                                                                      urdf=moved))
    a, b = (EnvironmentModel(t.environment, t.parameters) for t in (task, other))
    assert not np.array_equal(a.p_values, b.p_values)
    assert _source(a) == _source(b)


# --------------------------------------------------------------------------- bad input

_OBJECT = """\
<?xml version="1.0"?>
<robot name="thing">
  <link name="base"/>
  <link name="arm"><inertial><mass value="1"/><origin xyz="0 0.1 0"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <link name="tip"/>
  <joint name="pivot" type="{kind}"><parent link="base"/><child link="arm"/>
    <axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="0" velocity="1"/></joint>
  <joint name="tip_mount" type="fixed"><parent link="arm"/><child link="tip"/>
    <origin xyz="0 0.2 0"/></joint>
{extra}</robot>
"""

_TASK = """\
hybridtask: 1
name: bad-object
robot:
  urdf: {robot}
  frame: tool0
environment:
  urdf: thing.urdf
  frame: {frame}
{fields}task:
  rate: 100
  duration: 0.1
"""


def _write(tmp_path: Path, *, kind: str = "revolute", extra: str = "", frame: str = "tip",
           fields: str = "") -> Path:
    (tmp_path / "thing.urdf").write_text(_OBJECT.format(kind=kind, extra=extra))
    path = tmp_path / "task.yaml"
    path.write_text(_TASK.format(robot=TASKS / "robots" / "arm6.urdf", frame=frame,
                                 fields=textwrap.indent(fields, "  ")))
    return path


@pytest.mark.parametrize("kind", ["floating", "planar"])
def test_floating_or_planar_joint_is_refused(tmp_path: Path, kind: str) -> None:
    with pytest.raises(TaskFileError) as info:
        load_task(_write(tmp_path, kind=kind))
    e = info.value
    assert e.location is not None and e.location.file.endswith("thing.urdf")
    assert e.location.line == 7 and "'pivot'" in e.reason and kind in e.reason


def test_unknown_locked_joint_is_refused(tmp_path: Path) -> None:
    with pytest.raises(TaskFileError) as info:
        load_task(_write(tmp_path, fields="locked: {elbow: 0}\n"))
    e = info.value
    assert e.location is not None and e.location.path == "environment.locked.elbow"
    assert "unknown movable joint 'elbow'" in e.reason and "pivot" in e.reason


def test_contact_frame_on_a_fixed_link_is_refused_with_a_hint(tmp_path: Path) -> None:
    with pytest.raises(TaskFileError) as info:
        load_task(_write(tmp_path, frame="base"))
    e = info.value
    assert e.location is not None and e.location.path == "environment.frame"
    assert "fixed to the world" in e.reason and "arm, tip" in e.reason


@pytest.mark.parametrize("extra", [
    '  <joint name="again" type="fixed"><parent link="base"/><child link="tip"/></joint>\n',
    '  <link name="a"/><link name="b"/>\n'
    '  <joint name="ab" type="fixed"><parent link="a"/><child link="b"/></joint>\n'
    '  <joint name="ba" type="fixed"><parent link="b"/><child link="a"/></joint>\n',
], ids=["two_parents", "cycle"])
def test_closed_loop_is_refused(tmp_path: Path, extra: str) -> None:
    with pytest.raises(TaskFileError) as info:
        load_task(_write(tmp_path, extra=extra))
    assert "loop" in info.value.reason


def test_pose_with_urdf_is_refused(tmp_path: Path) -> None:
    with pytest.raises(TaskFileError) as info:
        load_task(_write(tmp_path, fields='pose: {position: [0, 0, 0]}\n'))
    assert info.value.location is not None
    assert info.value.location.path == "environment.pose"
