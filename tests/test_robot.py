"""Tests of hybridtask.model.robot: URDF models, J, J̇q̇, B, n, IK, base placement, errors."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from hybridtask.errors import Location, RobotModelError, UnknownNameError
from hybridtask.model.robot import CONTACT_FRAME, IKResult, RobotModel, RobotTerms, transform_to_se3
from hybridtask.taskfile.spec import RobotSpec, Transform

ROBOTS = Path(__file__).resolve().parents[1] / "tasks" / "robots"
ARM6 = ROBOTS / "arm6.urdf"
ARM7 = ROBOTS / "arm7.urdf"
TOOL = Transform(xyz=(0.03, -0.02, 0.12), rpy=(0.3, -0.2, 0.5))
BASE = Transform(xyz=(0.4, -0.3, 0.2), rpy=(0.1, 0.2, -0.7))
URDFS = {"arm6": ARM6, "arm7": ARM7}


def vee(S: np.ndarray) -> np.ndarray:
    """Axial vector of the skew-symmetric part of a 3×3 matrix."""
    A = 0.5 * (S - S.T)
    return np.array([A[2, 1], A[0, 2], A[1, 0]])


def random_q(robot: RobotModel, rng: np.random.Generator, margin: float = 0.1) -> np.ndarray:
    lo = np.maximum(robot.lower, -3.0) + margin
    hi = np.minimum(robot.upper, 3.0) - margin
    return rng.uniform(lo, hi)


@pytest.fixture(scope="module", params=["arm6", "arm7"])
def robot(request: pytest.FixtureRequest) -> RobotModel:
    """Each arm with a non-trivial tool offset and base placement."""
    return RobotModel.from_urdf(URDFS[request.param], "tool0", tool=TOOL, base=BASE)


# ---------------------------------------------------------------------------- the models


def test_arm6_loads_with_urdf_limits() -> None:
    r = RobotModel.from_urdf(ARM6, "tool0")
    assert r.n == 6
    assert r.model.nq == r.model.nv == 6
    assert r.joint_names == (
        "shoulder_pan_joint",
        "shoulder_lift_joint",
        "elbow_joint",
        "wrist_1_joint",
        "wrist_2_joint",
        "wrist_3_joint",
    )
    np.testing.assert_allclose(r.effort_limit, [150, 150, 150, 28, 28, 28])
    np.testing.assert_allclose(r.velocity_limit, np.full(6, 3.15))
    np.testing.assert_allclose(r.lower, np.full(6, -2 * np.pi))
    np.testing.assert_allclose(r.upper, np.full(6, 2 * np.pi))
    np.testing.assert_allclose(r.damping, np.full(6, 0.5))
    masses = [r.model.inertias[i].mass for i in range(1, r.model.njoints)]
    np.testing.assert_allclose(masses, [3.7, 8.393, 2.275, 1.219, 1.219, 0.1879])
    # UR5-like geometry: at q = 0 the arm is stretched, flange at (a2 + a3, d4 + d6, d1 − d5)
    p = r.contact_pose(np.zeros(6)).translation
    np.testing.assert_allclose(p, [0.425 + 0.392, 0.1093 + 0.0825, 0.0892 - 0.09475], atol=1e-12)
    assert r.urdf_path == ARM6
    assert "UR5-like" in r.urdf_text
    assert r.model.frames[r.frame_id].name == CONTACT_FRAME


def test_arm7_loads_with_urdf_limits() -> None:
    r = RobotModel.from_urdf(ARM7, "tool0")
    assert r.n == 7
    assert r.joint_names == tuple(f"joint{i}" for i in range(1, 8))
    np.testing.assert_allclose(r.effort_limit, [87, 87, 87, 87, 12, 12, 12])
    np.testing.assert_allclose(r.velocity_limit, [2.175] * 4 + [2.61] * 3)
    np.testing.assert_allclose(
        r.lower, [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]
    )
    np.testing.assert_allclose(r.upper, [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
    np.testing.assert_allclose(r.damping, [0.5] * 4 + [0.2] * 3)
    # Panda-like geometry: at q = 0 the flange is at (0.088, 0, 0.333 + 0.316 + 0.384 − 0.107)
    pose = r.contact_pose(np.zeros(7))
    np.testing.assert_allclose(pose.translation, [0.088, 0.0, 0.926], atol=1e-12)
    # the seed defaults to the middle of the joint range
    np.testing.assert_allclose(r.seed, 0.5 * (r.lower + r.upper))


@pytest.mark.parametrize("name", ["arm6", "arm7"])
def test_link_inertias_physical(name: str) -> None:
    raw = pin.buildModelFromUrdf(str(URDFS[name]))  # plain Pinocchio loads it too
    assert raw.nq == raw.nv == {"arm6": 6, "arm7": 7}[name]
    r = RobotModel.from_urdf(URDFS[name], "tool0")
    for i in range(1, r.model.njoints):
        inertia = r.model.inertias[i]
        assert inertia.mass > 0.0
        I = inertia.inertia  # about the centre of mass
        np.testing.assert_allclose(I, I.T)
        eig = np.linalg.eigvalsh(I)
        assert eig.min() > 0.0
        a, b, c = eig
        assert a + b >= c  # triangle inequality of the principal moments
    total = sum(r.model.inertias[i].mass for i in range(1, r.model.njoints))
    assert 15.0 < total < 25.0


def test_property_arrays_are_read_only() -> None:
    r = RobotModel.from_urdf(ARM6, "tool0")
    with pytest.raises(ValueError):
        r.lower[0] = 0.0
    with pytest.raises(TypeError):
        RobotModel()


# ---------------------------------------------------------------------------- J and J̇q̇


def test_jacobian_equals_finite_differences(robot: RobotModel) -> None:
    rng = np.random.default_rng(1)
    h = 1e-6
    worst = 0.0
    for _ in range(10):
        q = random_q(robot, rng)
        J = robot.terms(q, np.zeros(robot.n)).J
        np.testing.assert_array_equal(J, robot.jacobian(q))
        for i in range(robot.n):
            dq = np.zeros(robot.n)
            dq[i] = h
            plus, minus = robot.contact_pose(q + dq), robot.contact_pose(q - dq)
            dp = (plus.translation - minus.translation) / (2 * h)
            dR = (plus.rotation - minus.rotation) / (2 * h)
            omega = vee(dR @ robot.contact_pose(q).rotation.T)
            worst = max(worst, np.abs(J[:3, i] - dp).max(), np.abs(J[3:, i] - omega).max())
    assert worst < 1e-6


def test_jdot_qdot_equals_finite_differences(robot: RobotModel) -> None:
    """J̇q̇ = d/dt (J(q + t q̇) q̇) at t = 0: the classical acceleration at q̈ = 0."""
    rng = np.random.default_rng(2)
    h = 1e-6
    worst = 0.0
    for _ in range(10):
        q = random_q(robot, rng)
        qdot = rng.uniform(-1.5, 1.5, robot.n)
        terms = robot.terms(q, qdot)
        fd = (robot.jacobian(q + h * qdot) @ qdot - robot.jacobian(q - h * qdot) @ qdot) / (2 * h)
        worst = max(worst, np.abs(terms.Jdot_qdot - fd).max())
        # Pinocchio's classical acceleration, computed independently
        model = robot.model
        data = model.createData()
        pin.forwardKinematics(model, data, q, qdot, np.zeros(robot.n))
        classical = pin.getFrameClassicalAcceleration(
            model, data, robot.frame_id, pin.LOCAL_WORLD_ALIGNED
        ).vector
        np.testing.assert_allclose(terms.Jdot_qdot, classical, atol=1e-12)
        # ... which is not the spatial one: they differ by ω × v in the linear part
        spatial = pin.getFrameAcceleration(
            model, data, robot.frame_id, pin.LOCAL_WORLD_ALIGNED
        ).vector
        v = terms.J @ qdot
        np.testing.assert_allclose(classical[:3], spatial[:3] + np.cross(v[3:], v[:3]), atol=1e-12)
        assert np.abs(np.cross(v[3:], v[:3])).max() > 1e-3
    assert worst < 1e-6


def test_terms_pose_and_copies(robot: RobotModel) -> None:
    rng = np.random.default_rng(3)
    q1, q2 = random_q(robot, rng), random_q(robot, rng)
    qdot = rng.uniform(-1, 1, robot.n)
    t1 = robot.terms(q1, qdot)
    assert isinstance(t1, RobotTerms)
    snapshot = (t1.B.copy(), t1.n.copy(), t1.J.copy(), t1.Jdot_qdot.copy(), t1.pose.copy())
    robot.terms(q2, -qdot)
    robot.inverse_kinematics(robot.contact_pose(q2), q2)
    np.testing.assert_array_equal(t1.B, snapshot[0])
    np.testing.assert_array_equal(t1.n, snapshot[1])
    np.testing.assert_array_equal(t1.J, snapshot[2])
    np.testing.assert_array_equal(t1.Jdot_qdot, snapshot[3])
    assert t1.pose.isApprox(snapshot[4], 0.0)
    assert t1.pose.isApprox(robot.contact_pose(q1), 1e-14)


# ---------------------------------------------------------------------------- B and n


def test_mass_matrix_and_nonlinear_terms(robot: RobotModel) -> None:
    rng = np.random.default_rng(4)
    model = robot.model
    data = model.createData()
    D = np.diag(robot.damping)
    for _ in range(10):
        q = random_q(robot, rng)
        qdot = rng.uniform(-2, 2, robot.n)
        qddot = rng.uniform(-3, 3, robot.n)
        t = robot.terms(q, qdot)
        np.testing.assert_array_equal(t.B, t.B.T)
        assert np.linalg.eigvalsh(t.B).min() > 0.0
        np.testing.assert_allclose(t.B, robot.mass_matrix(q), atol=0.0)
        rnea0 = pin.rnea(model, data, q, qdot, np.zeros(robot.n)).copy()
        np.testing.assert_allclose(t.n, rnea0 + D @ qdot, atol=1e-12)
        # B q̈ + n = RNEA(q, q̇, q̈) + D q̇: the full inverse dynamics
        rnea = pin.rnea(model, data, q, qdot, qddot).copy()
        np.testing.assert_allclose(t.B @ qddot + t.n, rnea + D @ qdot, atol=1e-10)
        zero = np.zeros(robot.n)
        gravity = pin.rnea(model, data, q, zero, zero)
        np.testing.assert_allclose(robot.gravity(q), gravity, atol=1e-12)
        np.testing.assert_allclose(robot.terms(q, zero).n, gravity, atol=1e-12)


def test_energies(robot: RobotModel) -> None:
    rng = np.random.default_rng(5)
    h = 1e-6
    for _ in range(5):
        q = random_q(robot, rng)
        qdot = rng.uniform(-2, 2, robot.n)
        B = robot.terms(q, qdot).B
        assert robot.kinetic_energy(q, qdot) == pytest.approx(0.5 * qdot @ B @ qdot, rel=1e-12)
        grad = np.array(
            [
                (robot.potential_energy(q + h * e) - robot.potential_energy(q - h * e)) / (2 * h)
                for e in np.eye(robot.n)
            ]
        )
        np.testing.assert_allclose(grad, robot.gravity(q), atol=1e-6)


def test_damping_override() -> None:
    scalar = RobotModel.from_urdf(ARM6, "tool0", damping=2.0)
    np.testing.assert_allclose(scalar.damping, np.full(6, 2.0))
    vector = RobotModel.from_urdf(ARM6, "tool0", damping=[0, 1, 2, 3, 4, 5])
    np.testing.assert_allclose(vector.damping, [0, 1, 2, 3, 4, 5])
    q, qdot = np.full(6, 0.3), np.linspace(-1, 1, 6)
    default = RobotModel.from_urdf(ARM6, "tool0")
    np.testing.assert_allclose(
        vector.terms(q, qdot).n - default.terms(q, qdot).n,
        (np.arange(6.0) - 0.5) * qdot,
        atol=1e-12,
    )


# ---------------------------------------------------------------------------- base and tool


@pytest.mark.parametrize("name", ["arm6", "arm7"])
def test_base_placement_moves_the_contact_pose(name: str) -> None:
    rng = np.random.default_rng(6)
    plain = RobotModel.from_urdf(URDFS[name], "tool0", tool=TOOL)
    moved = RobotModel.from_urdf(URDFS[name], "tool0", tool=TOOL, base=BASE)
    X = transform_to_se3(BASE)
    R6 = np.kron(np.eye(2), X.rotation)
    for _ in range(5):
        q = random_q(plain, rng)
        qdot = rng.uniform(-1, 1, plain.n)
        assert moved.contact_pose(q).isApprox(X * plain.contact_pose(q), 1e-12)
        a, b = plain.terms(q, qdot), moved.terms(q, qdot)
        np.testing.assert_allclose(b.J, R6 @ a.J, atol=1e-12)
        np.testing.assert_allclose(b.Jdot_qdot, R6 @ a.Jdot_qdot, atol=1e-12)
        np.testing.assert_allclose(b.B, a.B, atol=1e-12)  # inertia does not see the base


def test_tool_offset_and_rpy_convention() -> None:
    assert transform_to_se3(Transform(rpy=(0.3, -0.2, 0.5))).rotation == pytest.approx(
        pin.utils.rotate("z", 0.5) @ pin.utils.rotate("y", -0.2) @ pin.utils.rotate("x", 0.3)
    )
    plain = RobotModel.from_urdf(ARM7, "tool0")
    tooled = RobotModel.from_urdf(ARM7, "tool0", tool=TOOL)
    q = np.array([0.1, -0.4, 0.2, -1.8, 0.3, 1.5, 0.6])
    expected = plain.contact_pose(q) * transform_to_se3(TOOL)
    assert tooled.contact_pose(q).isApprox(expected, 1e-12)
    # a link frame and the fixed joint frame in front of it give the same contact frame
    by_link = RobotModel.from_urdf(ARM7, "link7", tool=Transform(xyz=(0, 0, 0.107)))
    assert by_link.contact_pose(q).isApprox(plain.contact_pose(q), 1e-12)


# ---------------------------------------------------------------------------- kinematics


def test_inverse_kinematics_reaches_reachable_poses(robot: RobotModel) -> None:
    rng = np.random.default_rng(7)
    residuals = []
    for _ in range(20):
        q_true = random_q(robot, rng, margin=0.3)
        target = robot.contact_pose(q_true)
        seed = np.clip(q_true + rng.uniform(-0.2, 0.2, robot.n), robot.lower, robot.upper)
        result = robot.inverse_kinematics(target, seed)
        assert isinstance(result, IKResult)
        assert result.converged
        assert result.residual <= 1e-10
        assert 0 < result.iterations < 100
        assert np.all(result.q >= robot.lower) and np.all(result.q <= robot.upper)
        assert robot.pose_residual(result.q, target) == pytest.approx(result.residual, abs=1e-15)
        assert robot.contact_pose(result.q).isApprox(target, 1e-9)
        residuals.append(result.residual)
    assert max(residuals) <= 1e-10


def test_inverse_kinematics_unreachable_pose(robot: RobotModel) -> None:
    target = pin.SE3(np.eye(3), np.array([5.0, 0.0, 0.5]))
    result = robot.inverse_kinematics(target, robot.seed, max_iter=200)
    assert not result.converged
    assert np.isfinite(result.residual)
    assert result.residual > 3.0  # the arm reaches about 1 m
    assert result.iterations <= 200
    assert np.all(result.q >= robot.lower) and np.all(result.q <= robot.upper)


def test_inverse_kinematics_respects_overridden_limits() -> None:
    lower = np.array([-1.0, -2.0, -0.5, -2.0, -1.0, -1.0])
    upper = np.array([1.0, 0.0, 2.5, 1.0, 2.5, 1.0])
    r = RobotModel.from_urdf(ARM6, "tool0", position_lower=lower, position_upper=upper)
    np.testing.assert_array_equal(r.lower, lower)
    np.testing.assert_array_equal(r.model.upperPositionLimit, upper)
    q_true = np.array([0.3, -1.0, 1.5, -0.5, 1.2, 0.3])
    target = r.contact_pose(q_true)
    result = r.inverse_kinematics(target, np.array([0.0, -1.3, 1.2, -0.8, 1.5, 0.0]))
    assert result.converged and result.residual <= 1e-10
    assert np.all(result.q >= lower) and np.all(result.q <= upper)
    # a pose that needs joint 1 beyond its limit is not reached, and q stays inside
    outside = r.contact_pose(np.array([2.0, -1.0, 1.5, -0.5, 1.2, 0.3]))
    result = r.inverse_kinematics(outside, np.array([0.9, -1.0, 1.5, -0.5, 1.2, 0.3]))
    assert not result.converged
    assert np.all(result.q >= lower) and np.all(result.q <= upper)


def test_velocity_from_contact_and_singular_values(robot: RobotModel) -> None:
    rng = np.random.default_rng(8)
    for _ in range(5):
        q = random_q(robot, rng, margin=0.3)
        v = rng.uniform(-0.5, 0.5, 6)
        J = robot.jacobian(q)
        sigma = robot.singular_values(q)
        np.testing.assert_allclose(sigma, np.linalg.svd(J, compute_uv=False))
        assert sigma.shape == (6,) and sigma.min() > 1e-3
        qdot = robot.velocity_from_contact(q, v)
        np.testing.assert_allclose(J @ qdot, v, atol=1e-12)
        np.testing.assert_allclose(qdot, np.linalg.pinv(J) @ v, atol=1e-10)  # least norm


# ---------------------------------------------------------------------------- errors


def test_missing_urdf(tmp_path: Path) -> None:
    missing = tmp_path / "nope.urdf"
    with pytest.raises(RobotModelError, match="URDF file not found") as info:
        RobotModel.from_urdf(missing, "tool0")
    assert str(missing) in str(info.value)
    assert info.value.location is None


def test_unparsable_urdf(tmp_path: Path) -> None:
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot")
    with pytest.raises(RobotModelError, match="cannot parse URDF") as info:
        RobotModel.from_urdf(bad, "a")
    assert info.value.__cause__ is not None


def test_unknown_frame_lists_frames() -> None:
    with pytest.raises(UnknownNameError) as info:
        RobotModel.from_urdf(ARM6, "flange")
    err = info.value
    assert err.kind == "frame" and err.name == "flange"
    assert "tool0" in err.available and "wrist_3_link" in err.available
    assert "tool0" in str(err)


def test_continuous_joint_is_rejected(tmp_path: Path) -> None:
    text = ARM6.read_text().replace(
        '<joint name="wrist_3_joint" type="revolute">',
        '<joint name="wrist_3_joint" type="continuous">',
    )
    path = tmp_path / "continuous.urdf"
    path.write_text(text)
    with pytest.raises(RobotModelError, match="wrist_3_joint"):
        RobotModel.from_urdf(path, "tool0")


def test_fewer_than_six_joints_load(tmp_path: Path) -> None:
    text = """<robot name="two">
      <link name="base"/><link name="l1"><inertial><mass value="1"/>
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
      <link name="l2"><inertial><origin xyz="0.5 0 0"/><mass value="1"/>
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
      <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
        <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="2"/></joint>
      <joint name="j2" type="prismatic"><parent link="l1"/><child link="l2"/>
        <axis xyz="1 0 0"/><limit lower="0" upper="0.5" effort="100" velocity="1"/></joint>
    </robot>"""
    path = tmp_path / "two.urdf"
    path.write_text(text)
    r = RobotModel.from_urdf(path, "l2")
    assert r.n == 2
    assert r.joint_names == ("j1", "j2")
    np.testing.assert_allclose(r.damping, [0.0, 0.0])
    assert r.terms([0.1, 0.2], [0.0, 0.0]).J.shape == (6, 2)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("damping", [0.1, 0.2, 0.3]),
        ("effort_limit", [1.0] * 5),
        ("velocity_limit", [1.0] * 7),
        ("position_lower", [-1.0]),
        ("seed", [0.0] * 4),
    ],
)
def test_wrong_length_vectors(field: str, value: list[float]) -> None:
    with pytest.raises(RobotModelError, match=r"expected n = 6") as info:
        RobotModel.from_urdf(ARM6, "tool0", **{field: value})
    assert "shoulder_pan_joint" in str(info.value)
    assert field in str(info.value)


def test_invalid_limit_values() -> None:
    with pytest.raises(RobotModelError, match="positive"):
        RobotModel.from_urdf(ARM6, "tool0", effort_limit=[150, 150, 0, 28, 28, 28])
    with pytest.raises(RobotModelError, match="lower position limit"):
        RobotModel.from_urdf(ARM6, "tool0", position_lower=[1.0] * 6, position_upper=[0.0] * 6)
    with pytest.raises(RobotModelError, match="outside the joint limits"):
        RobotModel.from_urdf(ARM7, "tool0", seed=np.zeros(7))  # joint4 < -0.0698


def test_from_spec_and_error_locations(tmp_path: Path) -> None:
    where = Location("task.yaml", 4, 3, "robot")
    damping_at = Location("task.yaml", 9, 12, "robot.damping")
    spec = RobotSpec(
        urdf=ARM6,
        frame="tool0",
        location=where,
        tool=TOOL,
        base=BASE,
        seed=(0.0, -1.2, 1.6, -0.4, 1.57, 0.0),
        damping=(0.1,) * 6,
    )
    r = RobotModel.from_spec(spec)
    direct = RobotModel.from_urdf(ARM6, "tool0", tool=TOOL, base=BASE, damping=0.1)
    q = np.array(spec.seed)
    np.testing.assert_array_equal(r.seed, q)
    np.testing.assert_allclose(r.damping, np.full(6, 0.1))
    assert r.contact_pose(q).isApprox(direct.contact_pose(q), 1e-14)

    with pytest.raises(RobotModelError) as info:
        RobotModel.from_spec(RobotSpec(urdf=tmp_path / "x.urdf", frame="tool0", location=where))
    assert info.value.location == where
    assert str(info.value).startswith("task.yaml:4:3:")
    with pytest.raises(UnknownNameError) as unknown:
        RobotModel.from_spec(RobotSpec(urdf=ARM6, frame="nope", location=where))
    assert unknown.value.location == where
    bad = RobotSpec(
        urdf=ARM6,
        frame="tool0",
        location=where,
        damping=(0.1, 0.2),
        field_locations={"damping": damping_at},
    )
    with pytest.raises(RobotModelError, match="expected n = 6") as info:
        RobotModel.from_spec(bad)
    assert info.value.location == damping_at


# ---------------------------------------------------------------------------- link poses (/tf)


def _pinocchio_link_poses(robot: RobotModel, q: np.ndarray) -> list[tuple[str, np.ndarray,
                                                                         np.ndarray]]:
    """Every body frame and C by Pinocchio: (name, position, pin.Quaternion(R).coeffs())."""
    model = robot.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    return [(f.name, data.oMf[i].translation.copy(),
             pin.Quaternion(data.oMf[i].rotation).coeffs().copy())
            for i, f in enumerate(model.frames)
            if f.type == pin.FrameType.BODY or f.name == CONTACT_FRAME]


@pytest.mark.parametrize("frame", ["tool0", "base_link"])  # C on the last joint, on the base
def test_link_poses_block_equals_pinocchio(frame: str) -> None:
    robot = RobotModel.from_urdf(ARM6, frame, tool=TOOL, base=BASE)
    rng = np.random.default_rng(7)
    q = np.vstack([random_q(robot, rng, margin=0.0) for _ in range(200)])
    positions, quaternions = robot.link_poses_block(q)
    L = len(robot.link_names)
    assert positions.shape == (200, L, 3) and quaternions.shape == (200, L, 4)
    for k in range(len(q)):
        expected = _pinocchio_link_poses(robot, q[k])
        assert robot.link_names == tuple(name for name, _, _ in expected)
        np.testing.assert_allclose(positions[k], [p for _, p, _ in expected], rtol=0, atol=1e-14)
        np.testing.assert_allclose(quaternions[k], [x for _, _, x in expected], rtol=0,
                                   atol=1e-14)
    assert robot.link_names[-1] == CONTACT_FRAME
    single = robot.link_poses(q[3])
    assert [name for name, _, _ in single] == list(robot.link_names)
    np.testing.assert_array_equal([p for _, p, _ in single], positions[3])
    np.testing.assert_array_equal([x for _, _, x in single], quaternions[3])
    # another block size gives the same numbers
    again, _ = robot.link_poses_block(q[:5])
    np.testing.assert_array_equal(again, positions[:5])
    empty = robot.link_poses_block(np.zeros((0, robot.n)))
    assert empty[0].shape == (0, L, 3) and empty[1].shape == (0, L, 4)
    with pytest.raises(ValueError, match="shape"):
        robot.link_poses_block(q[0])


def test_link_poses_block_of_each_arm(robot: RobotModel) -> None:
    rng = np.random.default_rng(8)
    q = np.vstack([random_q(robot, rng) for _ in range(50)])
    positions, quaternions = robot.link_poses_block(q)
    for k in range(len(q)):
        expected = _pinocchio_link_poses(robot, q[k])
        np.testing.assert_allclose(positions[k], [p for _, p, _ in expected], rtol=0, atol=1e-14)
        np.testing.assert_allclose(quaternions[k], [x for _, _, x in expected], rtol=0,
                                   atol=1e-14)


def test_quaternion_of_is_eigens_algorithm() -> None:
    """Bit for bit pin.Quaternion(R).coeffs(), in each of the four branches (trace > 0, else
    the largest diagonal entry 0, 1 or 2)."""
    import casadi as ca

    from hybridtask.model.robot_terms import quaternion_of

    R = ca.SX.sym("R", 3, 3)
    fn = ca.Function("quaternion", [R], [quaternion_of(R)])
    rng = np.random.default_rng(3)
    branches: set[int] = set()
    for k in range(4000):
        axis = rng.standard_normal(3)
        axis /= np.linalg.norm(axis)
        angle = (rng.uniform(0.0, np.pi) if k % 2 else np.pi - rng.uniform(0.0, 1e-6))
        rotation = pin.exp3(angle * axis)
        expected = pin.Quaternion(rotation).coeffs()
        np.testing.assert_array_equal(np.asarray(fn(rotation)).ravel(), expected)
        branches.add(-1 if np.trace(rotation) > 0 else int(np.argmax(np.diag(rotation))))
    np.testing.assert_array_equal(np.asarray(fn(np.diag([1.0, -1.0, -1.0]))).ravel(),
                                  [1.0, 0.0, 0.0, 0.0])  # a half turn: w = 0
    assert branches == {-1, 0, 1, 2}
    several = [pin.exp3(np.pi * (1.0 - 1e-3 * k) * np.eye(3)[k % 3]) for k in range(5)]
    side_by_side = ca.SX.sym("R", 3, 15)
    block = ca.Function("quaternions", [side_by_side], [quaternion_of(side_by_side)])
    np.testing.assert_array_equal(np.asarray(block(np.hstack(several))).T,
                                  [pin.Quaternion(x).coeffs() for x in several])


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not available")
def test_link_poses_placement_is_an_input(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Another base, tool, damping and armature reuse the compiled library: gcc runs once."""
    from hybridtask.model.robot_terms import build_phases

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    q = np.full((1, 6), 0.3)
    phases: list[str] = []
    with build_phases(phases.append):
        RobotModel.from_urdf(ARM6, "tool0").link_poses_block(q)
    assert "compiling with gcc" in phases
    other = RobotModel.from_urdf(ARM6, "tool0", tool=TOOL, base=BASE, damping=0.3, armature=0.1)
    phases.clear()
    with build_phases(phases.append):
        positions, quaternions = other.link_poses_block(q)
    assert phases == ["generating code"]
    expected = _pinocchio_link_poses(other, q[0])
    np.testing.assert_allclose(positions[0], [p for _, p, _ in expected], rtol=0, atol=1e-14)
    np.testing.assert_allclose(quaternions[0], [x for _, _, x in expected], rtol=0, atol=1e-14)


def test_quaternions_of_a_block_are_eigens_algorithm() -> None:
    """The quaternions of a stack (se3.quaternion_of evaluated on the block): bit for bit
    pin.Quaternion(R).coeffs(), every branch."""
    from hybridtask.model.se3 import quaternions

    rng = np.random.default_rng(4)
    axes = rng.standard_normal((4000, 3))
    axes /= np.linalg.norm(axes, axis=1)[:, None]
    angles = np.where(np.arange(4000) % 2, rng.uniform(0.0, np.pi, 4000),
                      np.pi - rng.uniform(0.0, 1e-6, 4000))
    R = np.array([pin.exp3(a * x) for a, x in zip(angles, axes, strict=True)])
    R[0] = np.diag([1.0, -1.0, -1.0])
    R[1] = np.eye(3)
    got = quaternions(R)
    np.testing.assert_array_equal(got, [pin.Quaternion(r).coeffs() for r in R])
    branches = {-1 if np.trace(r) > 0 else int(np.argmax(np.diag(r))) for r in R}
    assert branches == {-1, 0, 1, 2}
    assert quaternions(np.zeros((0, 3, 3))).shape == (0, 4)
