"""robot.locked_joints and <mimic> joints (docs/task-format.md#locked-joints-and-mimic-joints).

The 7-R arm with a gripper (tasks/robots/arm7_gripper.urdf: two prismatic fingers, the second a
<mimic> of the first) against the *full* Pinocchio model of the same URDF with the fingers at
their locked values: poses, link poses for /tf, the dynamics (Pinocchio's and the symbolic
terms), and compile's q̈ against a full-coordinate KKT solve with the fingers' accelerations
constrained to zero (tests/oracle.py's crank, one constraint row per finger). Every error of a
bad ``locked_joints`` exits 2 at its file:line:column through the CLI.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest
from helpers import cli_invoke, cli_output, with_parameters

from hybridtask.commands.compile import compile_samples
from hybridtask.errors import RobotModelError
from hybridtask.model.robot import CONTACT_FRAME, RobotModel, transform_to_se3
from hybridtask.model.robot_terms import placed_robot_function
from hybridtask.model.system import build_system
from hybridtask.run.reference import task_profiles
from hybridtask.taskfile import load_task
from hybridtask.taskfile.spec import Transform

try:
    from tests.oracle import CrankOracle
except ModuleNotFoundError:  # tests/ on sys.path but not its parent (rootdir import mode)
    from oracle import CrankOracle  # type: ignore[no-redef]

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = ROOT / "tasks" / "robots"
URDF = ROBOTS / "arm7_gripper.urdf"
TASK = ROOT / "tasks" / "crank_gripper_arm7.yaml"
TOOL = Transform((0.01, -0.02, 0.03), (0.1, -math.pi / 2, 0.2))
ARM = tuple(f"joint{i}" for i in range(1, 8))
FINGERS = ("finger1", "finger2")
TOL = 1e-12
KKT_TOL = 1e-8  # as tests/test_oracle.py: relative to max(1, |oracle|)


def _full_model() -> pin.Model:
    """The URDF as Pinocchio reads it without mimic joints: 9 independent joints."""
    model = pin.buildModelFromUrdf(str(URDF))
    assert model.nq == 9 and tuple(model.names[1:]) == (*ARM, *FINGERS)
    return model


def _random_q(robot: RobotModel, rng: np.random.Generator, count: int) -> np.ndarray:
    return rng.uniform(robot.lower, robot.upper, size=(count, robot.n))


def _full_poses(model: pin.Model, q_full: np.ndarray, names: tuple[str, ...]) -> list[pin.SE3]:
    data = model.createData()
    pin.framesForwardKinematics(model, data, q_full)
    return [data.oMf[model.getFrameId(name)].copy() for name in names]


@pytest.fixture(scope="module")
def gripper() -> RobotModel:
    """The fingers locked at 0.03 m (not mid-range, so the values must be honoured)."""
    return RobotModel.from_urdf(URDF, "tcp", tool=TOOL, locked_joints={"finger1": 0.03,
                                                                       "finger2": 0.03})


# ------------------------------------------------------------------ the reduced model


def test_reduced_model_has_the_unlocked_joints_only(gripper: RobotModel) -> None:
    assert gripper.n == 7 and gripper.model.nq == gripper.model.nv == 7
    assert gripper.joint_names == ARM
    assert gripper.locked_joints == {"finger1": 0.03, "finger2": 0.03}
    full = _full_model()
    for ours, theirs in ((gripper.lower, full.lowerPositionLimit),
                         (gripper.upper, full.upperPositionLimit),
                         (gripper.effort_limit, full.effortLimit),
                         (gripper.velocity_limit, full.velocityLimit),
                         (gripper.damping, full.damping)):
        np.testing.assert_array_equal(ours, np.asarray(theirs)[:7])
    assert gripper.seed.shape == (7,)
    # the links after the locked joints are still on /tf, and C last
    links = gripper.link_names
    assert {"hand", "finger1_link", "finger2_link", "tcp", "tool0", "link7"} <= set(links)
    assert links[-1] == CONTACT_FRAME and len(set(links)) == len(links)


def test_locked_values_place_the_contact_frame_and_every_link(gripper: RobotModel) -> None:
    """k(q) and the /tf poses of the reduced model at q equal the full model's at (q, 0.03,
    0.03) to 1e-12; finger2's link (a mimic) moved by 0.03 m along its own axis −y."""
    full = _full_model()
    rng = np.random.default_rng(9)
    Q = _random_q(gripper, rng, 12)
    positions, quaternions = gripper.link_poses_block(Q)
    tool = transform_to_se3(TOOL)
    names = gripper.link_names[:-1]
    for q, p_row, quat_row in zip(Q, positions, quaternions, strict=True):
        q_full = np.concatenate([q, [0.03, 0.03]])
        expected = _full_poses(full, q_full, (*names, "tcp"))
        contact = expected[-1] * tool
        np.testing.assert_allclose(gripper.contact_pose(q).homogeneous, contact.homogeneous,
                                   rtol=0, atol=TOL)
        for name, p, quat, pose in zip(gripper.link_names, p_row, quat_row,
                                       [*expected[:-1], contact], strict=True):
            np.testing.assert_allclose(p, pose.translation, rtol=0, atol=TOL, err_msg=name)
            R = pin.Quaternion(quat[3], *quat[:3]).toRotationMatrix()
            np.testing.assert_allclose(R, pose.rotation, rtol=0, atol=TOL, err_msg=name)
        hand, f1, f2 = _full_poses(full, q_full, ("hand", "finger1_link", "finger2_link"))
        np.testing.assert_allclose(hand.actInv(f1).translation, [0, 0.03, 0.0584], atol=TOL)
        np.testing.assert_allclose(hand.actInv(f2).translation, [0, -0.03, 0.0584], atol=TOL)


def test_dynamics_equal_the_full_model_with_the_fingers_held(gripper: RobotModel) -> None:
    """B, n, J, J̇q̇ of the reduced model = the full model's unlocked block at (q, 0.03, 0.03)
    with the fingers at rest; the symbolic terms (what compile uses) equal them too."""
    full = _full_model()
    frame = full.addFrame(pin.Frame("C", full.frames[full.getFrameId("tcp")].parentJoint,
                                    full.getFrameId("tcp"),
                                    full.frames[full.getFrameId("tcp")].placement
                                    * transform_to_se3(TOOL), pin.FrameType.OP_FRAME), False)
    data = full.createData()
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    symbolic = placed_robot_function(gripper.unplaced_model, gripper.parent_frame_id)
    rng = np.random.default_rng(11)
    for q in _random_q(gripper, rng, 8):
        qdot = rng.uniform(-1.0, 1.0, 7)
        q_full, v_full = np.concatenate([q, [0.03, 0.03]]), np.concatenate([qdot, [0.0, 0.0]])
        M = pin.crba(full, data, q_full)
        B = np.triu(M) + np.triu(M, 1).T
        nle = pin.nonLinearEffects(full, data, q_full, v_full)
        pin.forwardKinematics(full, data, q_full, v_full, np.zeros(9))
        pin.computeJointJacobians(full, data)
        J = pin.getFrameJacobian(full, data, frame, lwa)
        gamma = pin.getFrameClassicalAcceleration(full, data, frame, lwa).vector
        terms = gripper.terms(q, qdot)
        np.testing.assert_allclose(terms.B, B[:7, :7], rtol=0, atol=TOL)
        np.testing.assert_allclose(terms.n, nle[:7] + gripper.damping * qdot, rtol=0, atol=1e-11)
        np.testing.assert_allclose(terms.J, J[:, :7], rtol=0, atol=TOL)
        np.testing.assert_allclose(terms.Jdot_qdot, gamma, rtol=0, atol=1e-11)
        out = symbolic(q, qdot, gripper.placement)
        for got, want in zip(out[:4], (terms.B, terms.n, terms.J, terms.Jdot_qdot), strict=True):
            np.testing.assert_allclose(np.asarray(ca.DM(got)).reshape(want.shape), want,
                                       rtol=0, atol=1e-11)


def test_a_locked_revolute_joint_of_the_arm() -> None:
    """joint4 and the fingers locked: n = 6 and k(q) = the full model's at the values."""
    robot = RobotModel.from_urdf(URDF, "tcp", tool=TOOL, locked_joints={
        "joint4": -1.2, "finger1": 0.01, "finger2": 0.01})
    assert robot.joint_names == ("joint1", "joint2", "joint3", "joint5", "joint6", "joint7")
    full = _full_model()
    for q in _random_q(robot, np.random.default_rng(4), 6):
        q_full = np.concatenate([q[:3], [-1.2], q[3:], [0.01, 0.01]])
        (tcp,) = _full_poses(full, q_full, ("tcp",))
        np.testing.assert_allclose(robot.contact_pose(q).homogeneous,
                                   (tcp * transform_to_se3(TOOL)).homogeneous, rtol=0, atol=TOL)


# ------------------------------------------------------------------ mimic joints


def test_an_unlocked_mimic_joint_is_refused_with_its_master() -> None:
    with pytest.raises(RobotModelError) as info:
        RobotModel.from_urdf(URDF, "tcp")
    message = str(info.value)
    assert "finger2 (mimics finger1, multiplier 1, offset 0)" in message
    assert "robot.locked_joints: {finger1: 0.02, finger2: 0.02}" in message


@pytest.mark.parametrize("given", ["finger1", "finger2"])
def test_locking_one_of_a_mimic_pair_places_the_other(given: str) -> None:
    robot = RobotModel.from_urdf(URDF, "tcp", locked_joints={given: 0.015})
    assert robot.locked_joints == {"finger1": 0.015, "finger2": 0.015}
    q = robot.seed
    (f2,) = _full_poses(_full_model(), np.concatenate([q, [0.015, 0.015]]), ("finger2_link",))
    index = robot.link_names.index("finger2_link")
    np.testing.assert_allclose(robot.link_poses(q)[index][1], f2.translation, rtol=0, atol=TOL)


def _scaled_mimic(tmp_path: Path) -> Path:
    """arm7_gripper with finger2 = 2 finger1 + 0.005 [m]."""
    text = URDF.read_text(encoding="utf-8").replace(
        '<mimic joint="finger1" multiplier="1" offset="0"/>',
        '<mimic joint="finger1" multiplier="2" offset="0.005"/>')
    assert 'multiplier="2"' in text
    path = tmp_path / "scaled_mimic.urdf"
    path.write_text(text, encoding="utf-8")
    return path


def test_a_mimic_follows_multiplier_and_offset(tmp_path: Path) -> None:
    urdf = _scaled_mimic(tmp_path)
    robot = RobotModel.from_urdf(urdf, "tcp", locked_joints={"finger1": 0.01})
    assert robot.locked_joints == {"finger1": 0.01, "finger2": 0.025}
    robot = RobotModel.from_urdf(urdf, "tcp", locked_joints={"finger2": 0.025})
    assert robot.locked_joints["finger1"] == pytest.approx(0.01, abs=1e-15)
    with pytest.raises(RobotModelError, match=r"'finger2' = 0.045 m \(placed by its <mimic> "
                                              r"and finger1\) is outside its limits \[0, 0.04\]"):
        RobotModel.from_urdf(urdf, "tcp", locked_joints={"finger1": 0.02})
    with pytest.raises(RobotModelError, match=r"requires 0.025 m"):
        RobotModel.from_urdf(urdf, "tcp", locked_joints={"finger1": 0.01, "finger2": 0.02})


# ------------------------------------------------------------------ meshes


def test_missing_meshes_never_fail(tmp_path: Path) -> None:
    """The URDF names meshes that exist nowhere (here, nor next to a copy of it elsewhere)."""
    text = URDF.read_text(encoding="utf-8")
    assert "package://hybridtask_description/meshes/hand.stl" in text
    assert 'filename="meshes/finger.stl"' in text
    assert not (ROBOTS / "meshes").exists()
    copy = tmp_path / "arm7_gripper.urdf"
    copy.write_text(text, encoding="utf-8")
    robot = RobotModel.from_urdf(copy, "tcp", locked_joints={"finger1": 0.02})
    assert robot.n == 7
    result = cli_invoke("validate", TASK)
    assert result.exit_code == 0, cli_output(result)


# ------------------------------------------------------------------ the task, against a KKT


def test_compile_equals_the_full_model_with_the_fingers_constrained() -> None:
    """compile's q̈, s̈, F of crank_gripper_arm7 at 31 samples = the KKT solve of the full
    9-joint robot (tests/oracle.py, its own Pinocchio models) with E q̈ = 0 for the fingers
    at 0.02 m and at rest, the finger actuators' forces being the constraint's multipliers."""
    task = load_task(TASK)
    system = build_system(task)
    assert system.robot.locked_joints == {"finger1": 0.02, "finger2": 0.02}
    oracle = CrankOracle.from_task_file(TASK)
    assert oracle.n == 9 and oracle.free_knob
    checked = 0
    for i, sample in enumerate(compile_samples(system, task_profiles(task, system.environment))):
        if i % 100:
            continue
        st = sample.state
        q = np.concatenate([st.q, [0.02, 0.02]])
        qdot = np.concatenate([st.qdot, [0.0, 0.0]])
        u = np.concatenate([sample.control.u, [0.0, 0.0]])
        qdd, sdd, F = _held_fingers(oracle, q, qdot, st.s, st.sdot, u)
        got = sample.dynamics
        for name, a, b in (("qddot", got.qddot, qdd[:7]), ("sddot", got.sddot, sdd),
                           ("F", got.F, F)):
            err = np.abs(a - b) / np.maximum(1.0, np.abs(b))
            assert err.max() <= KKT_TOL, (name, sample.t, err.max())
        np.testing.assert_allclose(qdd[7:], 0.0, atol=1e-12)
        checked += 1
    assert checked == 31


def _held_fingers(oracle: CrankOracle, q: np.ndarray, qdot: np.ndarray, s: np.ndarray,
                  sdot: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, ...]:
    """(q̈, s̈, F) of the oracle's KKT system with two more rows q̈_finger = 0."""
    sig, sigd = oracle.sigma(s), oracle.sigma(sdot)
    Mr, br, Jr, gr = oracle._side(oracle.robot, oracle.robot_data, oracle.robot_fid, q, qdot)
    Me, be, Je, ge = oracle._side(oracle.env, oracle.env_data, oracle.env_fid, sig, sigd)
    n, m = oracle.n, oracle.env.nv
    E = np.zeros((2, n))
    E[0, 7] = E[1, 8] = 1.0
    size = n + m + 6 + 2
    K = np.zeros((size, size))
    K[:n, :n] = Mr
    K[:n, n + m:n + m + 6] = Jr.T
    K[:n, n + m + 6:] = E.T
    K[n:n + m, n:n + m] = Me
    K[n:n + m, n + m:n + m + 6] = -Je.T
    K[n + m:n + m + 6, :n] = Jr
    K[n + m:n + m + 6, n:n + m] = -Je
    K[n + m + 6:, :n] = E
    rhs = np.concatenate((u - br - oracle.D * qdot, -be - oracle.De * sigd, -(gr - ge),
                          np.zeros(2)))
    sol = np.linalg.solve(K, rhs)
    return sol[:n], oracle.s_from_sigma(sol[n:n + m]), sol[n + m:n + m + 6]


# ------------------------------------------------------------------ errors through the CLI


def _variant(tmp_path: Path, locked: str | None, *, urdf: Path = URDF, seed: str | None = None,
             parameters: str = "") -> Path:
    """The gripper task with another ``locked_joints`` line (None: none) and URDF."""
    text = TASK.read_text(encoding="utf-8")
    line = next(x for x in text.splitlines() if x.strip().startswith("locked_joints:"))
    text = text.replace(line, "" if locked is None else f"  locked_joints: {locked}")
    text = text.replace("urdf: robots/arm7_gripper.urdf", f"urdf: {urdf}")
    if seed is not None:
        text = re.sub(r"  seed: \[[^\]]*\]", f"  seed: {seed}", text)
    text = text.replace("parameters:\n", f"parameters:\n{parameters}")
    path = tmp_path / "gripper_variant.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def _continuous_joint7(tmp_path: Path) -> Path:
    text = URDF.read_text(encoding="utf-8").replace('<joint name="joint7" type="revolute">',
                                                    '<joint name="joint7" type="continuous">')
    path = tmp_path / "continuous.urdf"
    path.write_text(text, encoding="utf-8")
    return path


EVERY = ("{joint1: 0, joint2: 0, joint3: 0, joint4: -1, joint5: 0, joint6: 1, joint7: 0, "
         "finger1: 0.02}")
CASES = {
    # id: (locked_joints, extra, field, text at file:line:col, substrings of the reason)
    "unknown_joint": ("{finger9: 0.02, finger2: 0.02}", {}, "robot.locked_joints.finger9",
                      "finger9", ("unknown joint 'finger9'",
                                  "finger1, finger2, joint1, joint2, joint3, joint4")),
    "fixed_joint": ("{tcp_joint: 0, finger1: 0.02}", {}, "robot.locked_joints.tcp_joint",
                    "tcp_joint", ("is a fixed joint or a link", "nothing to lock")),
    "outside_limits": ("{finger1: 0.05, finger2: 0.05}", {}, "robot.locked_joints.finger1",
                       "0.05", ("'finger1' = 0.05 m", "outside its limits [0, 0.04] m")),
    "revolute_outside": ("{joint4: 0.5, finger1: 0.02}", {}, "robot.locked_joints.joint4",
                         "0.5", ("'joint4' = 0.5 rad", "[-3.0718, -0.0698] rad")),
    "every_joint": (EVERY, {}, "robot.locked_joints", "{joint1",
                    ("every joint of URDF file", "at least one must move")),
    "not_one_dof": ("{joint7: 0.5, finger1: 0.02}", {"urdf": "continuous"},
                    "robot.locked_joints.joint7", "joint7",
                    ("JointModelRUBZ joint (nq=2, nv=1)", "can be locked")),
    "seed_length": ("{finger1: 0.02, finger2: 0.02}",
                    {"seed": "[2.0, 0.4, 0.0, -1.9, -1.3, 1.3, -0.8, 0.02, 0.02]"},
                    "robot.seed", "[2.0", ("seed has 9 values, expected n = 7",
                                           "joint7; locked: finger1, finger2")),
    "mimic_unlocked": (None, {}, "robot.urdf", "/",
                       ("finger2 (mimics finger1, multiplier 1, offset 0)",
                        "robot.locked_joints: {finger1: 0.02, finger2: 0.02}")),
    "mimic_disagrees": ("{finger1: 0.02, finger2: 0.03}", {}, "robot.locked_joints.finger2",
                        "0.03", ("held at 0.03 m", "<mimic> of 'finger1'", "requires 0.02 m")),
    "expression_name": ('{finger1: "gapp/2"}', {}, "robot.locked_joints.finger1", "gapp/2",
                        ("unknown name 'gapp'",)),
    "expression_coordinate": ('{finger1: "0.02 + s_D"}', {}, "robot.locked_joints.finger1",
                              "s_D", ("'s_D' is a dynamic coordinate and cannot be used in "
                                      "a locked joint's value",)),
    "not_a_mapping": ("[finger1, finger2]", {}, "robot.locked_joints", "[finger1",
                      ("expected a mapping",)),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_locked_joints_exit_2_at_the_field(case: str, tmp_path: Path) -> None:
    locked, extra, field, at, reasons = CASES[case]
    urdf = _continuous_joint7(tmp_path) if extra.get("urdf") == "continuous" else URDF
    path = _variant(tmp_path, locked, urdf=urdf, seed=extra.get("seed"))
    result = cli_invoke("validate", "--json", path)
    text = cli_output(result)
    assert result.exit_code == 2, text
    assert "Traceback" not in text
    error = json.loads(result.stdout)["error"]
    assert error["field"] == field, error
    for reason in reasons:
        assert reason in error["reason"], (reason, error["reason"])
    line = path.read_text(encoding="utf-8").splitlines()[error["line"] - 1]
    assert line[error["column"] - 1:].startswith(at), (line, error)
    assert f"{path.name}:{error['line']}:{error['column']}:" in result.stderr


def test_locked_values_are_expressions_of_the_parameters(tmp_path: Path) -> None:
    """Evaluated with the task's parameters when the robot is built: a plant whose parameters
    are changed (simulate's --set, --scale) holds its joints where they say."""
    path = _variant(tmp_path, '{finger1: "gap/2", finger2: "gap/2"}',
                    parameters="  gap: 0.04   # finger opening [m]\n")
    task = load_task(path)
    assert RobotModel.from_spec(task.robot, task.parameters).locked_joints == {
        "finger1": 0.02, "finger2": 0.02}
    task = with_parameters(task, gap=0.07)
    assert RobotModel.from_spec(task.robot, task.parameters).locked_joints == {
        "finger1": 0.035, "finger2": 0.035}


def test_urdf_text_that_is_not_xml_is_read_unless_it_has_mimic_tags(tmp_path: Path) -> None:
    """Pinocchio's URDF parser takes junk after the root element; ElementTree does not."""
    plain = tmp_path / "junk.urdf"
    plain.write_text("\n  " + (ROBOTS / "arm7.urdf").read_text(encoding="utf-8") + "<junk/>",
                     encoding="utf-8")
    assert RobotModel.from_urdf(plain, "tool0").n == 7
    mimic = tmp_path / "junk_mimic.urdf"
    mimic.write_text(URDF.read_text(encoding="utf-8") + "<junk/>", encoding="utf-8")
    with pytest.raises(RobotModelError, match="has <mimic> tags but is not well-formed XML"):
        RobotModel.from_urdf(mimic, "tcp", locked_joints={"finger1": 0.02})
