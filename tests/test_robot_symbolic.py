"""Tests of hybridtask.model.robot_terms: the robot's terms as CasADi SX vs Pinocchio."""

from __future__ import annotations

import shutil
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from hybridtask.model.robot import RobotModel
from hybridtask.model.robot_terms import (
    SymbolicRobotTerms,
    compiled_function,
    symbolic_robot_function,
    symbolic_robot_terms,
)
from hybridtask.taskfile.spec import Transform

ROBOTS = Path(__file__).resolve().parents[1] / "tasks" / "robots"
URDFS = {"arm6": ROBOTS / "arm6.urdf", "arm7": ROBOTS / "arm7.urdf"}
TOOL = Transform(xyz=(0.03, -0.02, 0.12), rpy=(0.3, -0.2, 0.5))
BASE = Transform(xyz=(0.4, -0.3, 0.2), rpy=(0.1, 0.2, -0.7))
TOL = 1e-10
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
FIELDS = SymbolicRobotTerms._fields


def relative_error(value: np.ndarray, reference: np.ndarray) -> float:
    """max |value − reference| / max(1, |reference|), elementwise."""
    value = np.asarray(value, dtype=np.float64).reshape(np.shape(reference))
    return float(np.max(np.abs(value - reference) / np.maximum(1.0, np.abs(reference))))


def evaluate(fn: ca.Function, q: np.ndarray, qdot: np.ndarray) -> dict[str, np.ndarray]:
    return {k: np.array(v) for k, v in fn.call({"q": q, "qdot": qdot}).items()}


def random_state(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    return rng.uniform(-np.pi, np.pi, n), rng.uniform(-3.0, 3.0, n)


@pytest.fixture(scope="module", params=sorted(URDFS))
def robot(request: pytest.FixtureRequest) -> RobotModel:
    """Each arm with a non-trivial base placement and tool offset, armature 0.1, URDF damping."""
    return RobotModel.from_urdf(URDFS[request.param], "tool0", tool=TOOL, base=BASE, armature=0.1)


@pytest.fixture(scope="module")
def robot_fn(robot: RobotModel) -> ca.Function:
    return symbolic_robot_function(robot.model, robot.frame_id, robot.damping)


# ---------------------------------------------------------------------------- the arms


def test_arms_match_robot_model_terms(robot: RobotModel, robot_fn: ca.Function) -> None:
    assert np.all(robot.damping > 0.0)  # from the URDF, so D q̇ is exercised
    assert np.allclose(robot.model.armature, 0.1)
    rng = np.random.default_rng(1234)
    worst = dict.fromkeys(FIELDS, 0.0)
    for _ in range(25):
        q, qdot = random_state(robot.n, rng)
        ref = robot.terms(q, qdot)
        got = evaluate(robot_fn, q, qdot)
        expected = {
            "B": ref.B,
            "n": ref.n,
            "J": ref.J,
            "Jdot_qdot": ref.Jdot_qdot,
            "position": ref.pose.translation,
            "rotation": ref.pose.rotation,
        }
        for name in FIELDS:
            worst[name] = max(worst[name], relative_error(got[name], expected[name]))
    assert max(worst.values()) < TOL, worst


def test_output_shapes(robot: RobotModel) -> None:
    n = robot.n
    q, qdot = ca.SX.sym("q", n), ca.SX.sym("qdot", n)
    terms = symbolic_robot_terms(robot.model, robot.frame_id, robot.damping, q, qdot)
    shapes = {k: getattr(terms, k).shape for k in FIELDS}
    assert shapes == {
        "B": (n, n),
        "n": (n, 1),
        "J": (6, n),
        "Jdot_qdot": (6, 1),
        "position": (3, 1),
        "rotation": (3, 3),
    }
    assert not ca.depends_on(terms.B, qdot)
    assert not ca.depends_on(terms.J, qdot)
    assert ca.depends_on(terms.n, qdot)
    assert ca.depends_on(terms.Jdot_qdot, qdot)


def test_mass_matrix_by_rnea_equals_crba(robot: RobotModel) -> None:
    n = robot.n
    q, qdot = ca.SX.sym("q", n), ca.SX.sym("qdot", n)
    crba = symbolic_robot_terms(robot.model, robot.frame_id, robot.damping, q, qdot).B
    rnea = symbolic_robot_terms(
        robot.model, robot.frame_id, robot.damping, q, qdot, mass_matrix="rnea"
    ).B
    fn = ca.Function("B", [q], [crba, rnea])
    rng = np.random.default_rng(7)
    for _ in range(10):
        a, b = (np.array(x) for x in fn(random_state(n, rng)[0]))
        assert relative_error(b, a) < 1e-12


def test_jdot_qdot_equals_jtimes_of_j_qdot(robot: RobotModel) -> None:
    """J̇q̇ (spatial algebra) = ∂(J q̇)/∂q · q̇ (CasADi AD)."""
    n = robot.n
    q, qdot = ca.SX.sym("q", n), ca.SX.sym("qdot", n)
    terms = symbolic_robot_terms(robot.model, robot.frame_id, robot.damping, q, qdot)
    jtimes = ca.jtimes(ca.mtimes(terms.J, qdot), q, qdot)
    fn = ca.Function("jdq", [q, qdot], [terms.Jdot_qdot, jtimes])
    rng = np.random.default_rng(8)
    for _ in range(10):
        a, b = (np.array(x) for x in fn(*random_state(n, rng)))
        assert relative_error(b, a) < 1e-12


def test_scalar_damping_is_broadcast(robot: RobotModel) -> None:
    n = robot.n
    fn = symbolic_robot_function(robot.model, robot.frame_id, 0.0)
    fd = symbolic_robot_function(robot.model, robot.frame_id, 0.7)
    q, qdot = random_state(n, np.random.default_rng(3))
    n0 = evaluate(fn, q, qdot)["n"].ravel()
    n1 = evaluate(fd, q, qdot)["n"].ravel()
    np.testing.assert_allclose(n1 - n0, 0.7 * qdot, rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------- other joints


def hand_built_model() -> tuple[pin.Model, int]:
    """A branched tree with revolute-unaligned, prismatic and aligned revolute joints.

    universe ─ RU (axis (0, .6, .8)) ─ PY ─ RX ─ PU (axis ∝ (1, −2, .5)) ─ RY → contact frame
                                      └ RZ (a side branch, not on the frame's support)
    """
    rng = np.random.default_rng(42)
    model = pin.Model()
    model.gravity = pin.Motion(np.array([0.3, -0.5, -9.81]), np.zeros(3))

    def placement() -> pin.SE3:
        rotation = pin.rpy.rpyToMatrix(*rng.uniform(-np.pi, np.pi, 3))
        return pin.SE3(rotation, rng.uniform(-0.3, 0.3, 3))

    def body(joint_id: int) -> None:
        mass = float(rng.uniform(0.5, 3.0))
        com = rng.uniform(-0.2, 0.2, 3)
        A = rng.normal(size=(3, 3))
        inertia = A @ A.T * 0.01 + 0.005 * np.eye(3)
        model.appendBodyToJoint(joint_id, pin.Inertia(mass, com, inertia), pin.SE3.Identity())

    ru = model.addJoint(
        0, pin.JointModelRevoluteUnaligned(np.array([0.0, 0.6, 0.8])), placement(), "ru"
    )
    body(ru)
    py = model.addJoint(ru, pin.JointModelPY(), placement(), "py")
    body(py)
    side = model.addJoint(py, pin.JointModelRZ(), placement(), "side_rz")
    body(side)
    rx = model.addJoint(py, pin.JointModelRX(), placement(), "rx")
    body(rx)
    axis = np.array([1.0, -2.0, 0.5])
    pu = model.addJoint(
        rx, pin.JointModelPrismaticUnaligned(axis / np.linalg.norm(axis)), placement(), "pu"
    )
    body(pu)
    ry = model.addJoint(pu, pin.JointModelRY(), placement(), "ry")
    body(ry)
    model.armature = np.array([0.1, 0.2, 0.05, 0.0, 0.3, 0.1])
    frame_id = model.addFrame(pin.Frame("contact", ry, placement(), pin.FrameType.OP_FRAME))
    return model, frame_id


def test_hand_built_model_matches_pinocchio_algorithms() -> None:
    model, frame_id = hand_built_model()
    names = [model.joints[i].shortname() for i in range(1, model.njoints)]
    assert "JointModelRevoluteUnaligned" in names and "JointModelPY" in names
    assert "JointModelPrismaticUnaligned" in names
    data = model.createData()
    damping = np.array([0.5, 1.0, 0.2, 0.3, 0.4, 0.6])
    fn = symbolic_robot_function(model, frame_id, damping)
    rng = np.random.default_rng(5)
    upper = np.triu(np.ones((model.nv, model.nv), dtype=bool))
    worst = dict.fromkeys(FIELDS, 0.0)
    for _ in range(25):
        q, qdot = random_state(model.nq, rng)
        M = pin.crba(model, data, q)
        expected = {
            "B": np.where(upper, M, M.T),
            "n": pin.nonLinearEffects(model, data, q, qdot) + damping * qdot,
        }
        pin.forwardKinematics(model, data, q, qdot, np.zeros(model.nv))
        pin.computeJointJacobians(model, data)
        pose = pin.updateFramePlacement(model, data, frame_id)
        expected["J"] = pin.getFrameJacobian(model, data, frame_id, LWA)
        expected["Jdot_qdot"] = pin.getFrameClassicalAcceleration(model, data, frame_id, LWA).vector
        expected["position"] = pose.translation
        expected["rotation"] = pose.rotation
        got = evaluate(fn, q, qdot)
        for name in FIELDS:
            worst[name] = max(worst[name], relative_error(got[name], expected[name]))
    assert max(worst.values()) < TOL, worst


def test_side_branch_does_not_couple() -> None:
    """B has structural zeros between the side branch and the joints below the branch point."""
    model, frame_id = hand_built_model()
    q, qdot = ca.SX.sym("q", model.nq), ca.SX.sym("qdot", model.nv)
    terms = symbolic_robot_terms(model, frame_id, 0.0, q, qdot)
    side = model.getJointId("side_rz") - 1
    for other in ("rx", "pu", "ry"):
        k = model.getJointId(other) - 1
        assert ca.SX(terms.B[side, k]).is_zero()
        assert ca.SX(terms.B[k, side]).is_zero()
    assert ca.SX(terms.J[:, side]).is_zero()


def test_frame_on_the_universe_is_constant() -> None:
    model, _ = hand_built_model()
    placement = pin.SE3(pin.rpy.rpyToMatrix(0.1, 0.2, 0.3), np.array([1.0, 2.0, 3.0]))
    fid = model.addFrame(pin.Frame("fixed", 0, placement, pin.FrameType.OP_FRAME))
    fn = symbolic_robot_function(model, fid, 0.0)
    got = evaluate(fn, np.full(model.nq, 0.3), np.full(model.nv, -0.2))
    np.testing.assert_array_equal(got["J"], np.zeros((6, model.nv)))
    np.testing.assert_array_equal(got["Jdot_qdot"].ravel(), np.zeros(6))
    np.testing.assert_allclose(got["position"].ravel(), placement.translation, atol=1e-15)
    np.testing.assert_allclose(got["rotation"], placement.rotation, atol=1e-15)


# ---------------------------------------------------------------------------- errors


@pytest.mark.parametrize(
    ("joint", "shortname"),
    [
        (pin.JointModelFreeFlyer(), "JointModelFreeFlyer"),
        (pin.JointModelSpherical(), "JointModelSpherical"),
        (pin.JointModelRUBZ(), "JointModelRUBZ"),
    ],
)
def test_unsupported_joint_is_named(joint: object, shortname: str) -> None:
    model = pin.Model()
    a = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "fine_joint")
    model.appendBodyToJoint(a, pin.Inertia.Random(), pin.SE3.Identity())
    b = model.addJoint(a, joint, pin.SE3.Random(), "odd_joint")
    model.appendBodyToJoint(b, pin.Inertia.Random(), pin.SE3.Identity())
    fid = model.addFrame(pin.Frame("c", b, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    q, qdot = ca.SX.sym("q", model.nq), ca.SX.sym("qdot", model.nv)
    with pytest.raises(ValueError, match=rf"'odd_joint'.*{shortname}"):
        symbolic_robot_terms(model, fid, 0.0, q, qdot)


def test_bad_arguments_raise(robot: RobotModel) -> None:
    n = robot.n
    q, qdot = ca.SX.sym("q", n), ca.SX.sym("qdot", n)
    model, fid = robot.model, robot.frame_id
    with pytest.raises(ValueError, match="damping"):
        symbolic_robot_terms(model, fid, np.ones(n + 1), q, qdot)
    with pytest.raises(ValueError, match="q must be"):
        symbolic_robot_terms(model, fid, 0.0, ca.SX.sym("q", n + 1), qdot)
    with pytest.raises(ValueError, match="frame index"):
        symbolic_robot_terms(model, len(model.frames), 0.0, q, qdot)


# ---------------------------------------------------------------------------- C code


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not available")
def test_compiled_function_matches_vm_and_is_cached(tmp_path: Path) -> None:
    fns = {}
    for name, urdf in URDFS.items():
        robot = RobotModel.from_urdf(urdf, "tool0", tool=TOOL, base=BASE, armature=0.1)
        fns[name] = (robot, symbolic_robot_function(robot.model, robot.frame_id, robot.damping))
    compiled = {name: compiled_function(fn, cache_dir=tmp_path) for name, (_, fn) in fns.items()}
    libraries = sorted(tmp_path.glob("*.so"))
    assert len(libraries) == 2  # one per model, both loaded side by side
    rng = np.random.default_rng(11)
    for name, (robot, fn) in fns.items():
        assert compiled[name] is not fn
        for _ in range(5):
            q, qdot = random_state(robot.n, rng)
            vm, c = evaluate(fn, q, qdot), evaluate(compiled[name], q, qdot)
            for field in FIELDS:
                assert relative_error(c[field], vm[field]) < 1e-13
    mtimes = [p.stat().st_mtime_ns for p in libraries]
    again = compiled_function(fns["arm6"][1], cache_dir=tmp_path)  # from the cache
    assert [p.stat().st_mtime_ns for p in sorted(tmp_path.glob("*.so"))] == mtimes
    q, qdot = random_state(6, rng)
    np.testing.assert_array_equal(
        evaluate(again, q, qdot)["B"], evaluate(compiled["arm6"], q, qdot)["B"]
    )


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not available")
def test_damaged_cache_entry_is_rebuilt(tmp_path: Path) -> None:
    x = ca.SX.sym("x", 2)
    fn = ca.Function("tiny_square", [x], [x * x])
    compiled_function(fn, cache_dir=tmp_path)
    (library,) = tmp_path.glob("*.so")
    library.write_bytes(b"not a shared library")
    rebuilt = compiled_function(fn, cache_dir=tmp_path)
    np.testing.assert_array_equal(np.array(rebuilt(np.array([2.0, 3.0]))).ravel(), [4.0, 9.0])


def test_without_gcc_the_vm_is_used(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setattr(shutil, "which", lambda _name: None)
    x = ca.SX.sym("x")
    fn = ca.Function("f", [x], [2 * x])
    assert compiled_function(fn, cache_dir=tmp_path) is fn
    assert not any(tmp_path.iterdir())


def test_buffer_api_evaluation(robot: RobotModel, robot_fn: ca.Function) -> None:
    """The in-place buffer interface (as in environment._BufferedFunction) gives the same B."""
    q = np.linspace(-1.0, 1.0, robot.n)
    qdot = np.linspace(0.5, -0.5, robot.n)
    args = [q.copy(), qdot.copy()]
    res = [np.zeros(robot_fn.nnz_out(k)) for k in range(robot_fn.n_out())]
    buffer, call = robot_fn.buffer()
    for k, a in enumerate(args):
        buffer.set_arg(k, memoryview(a))  # type: ignore[call-arg, arg-type]  # SWIG: (buffer, size)
    for k, r in enumerate(res):
        buffer.set_res(k, memoryview(r))  # type: ignore[call-arg, arg-type]  # SWIG: (buffer, size)
    call()
    B = res[0].reshape(robot.n, robot.n, order="F")  # CasADi is column-major
    assert relative_error(B, robot.terms(q, qdot).B) < TOL
