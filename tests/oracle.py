"""An independent full-coordinate oracle for the crank tasks of the paper (V-A, V-B).

Nothing here uses hybridtask's maths (no ``coupled``, ``environment``, ``robot`` or task-file
code): the robot is loaded from its URDF by Pinocchio directly, the contact frame C is added
from the task file's ``robot.tool`` read with PyYAML, and the crank is a second Pinocchio model
built by hand. The coupled dynamics are one KKT (Lagrange-multiplier) solve on full
coordinates x = (q, σ), with a 6-D weld between the robot's C and the crank's contact frame.

Environment model (full coordinates σ):

- fixed knob (V-B): σ = (θ), the crank angle measured from y0 about the x axis through
  A = (0, y_A, z_A); the contact frame sits on the crank at the pin (0, r, 0) of the crank
  body, so its pose is ((0, y_A + r cos θ, z_A + r sin θ), Rx(θ)). Then s = (s_D) = (θ).
- free knob (V-A): σ = (θ, φ), a second revolute joint about x at the crank pin carrying a
  *massless* knob, φ the knob angle relative to the crank web. The contact frame's orientation
  is Rx(θ)Rx(φ) = Rx(θ + φ); the paper's s_K is the *absolute* angle of z_n from z_0, so
  s = (s_K, s_D) = (θ + φ, θ) and σ = (s_D, s_K − s_D), with the same map for rates and
  accelerations (it is linear).

The crank body has mass m_c with its centre of mass on the web at distance l_c from the axis
and rotational inertia about its centre of mass diag(I_c − m_c l_c², ε, ε), so that its
inertia about the crank axis is I_c: K = ½ I_c θ̇², and with gravity (0, 0, −g) its potential
energy is m_c g (z_A + l_c sin θ) = g l_c m_c sin θ + const. The crank's viscous friction
D_c θ̇ is added to the nonlinear effects by hand (Pinocchio ignores ``model.damping``); the
free knob turns without friction.

KKT system. Let F = (f, m) be the wrench exerted BY THE ROBOT ON THE ENVIRONMENT at C (force
at C's origin, moment about C's origin, world axes). With v = (ṙ_C, ω) the
``LOCAL_WORLD_ALIGNED`` twist of C, the power of F on the environment is vᵀF, so by virtual
power its generalized force on σ is J_eᵀF (v = J_e σ̇), and the reaction −F on the robot gives
−J_rᵀF (v = J_r q̇). Hence

    M_r q̈ + b_r + D q̇ = u − J_rᵀ F                         (robot, 14a)
    M_e σ̈ + b_e + D_e σ̇ = J_eᵀ F                           (environment, 14b in σ)

and the weld k(q) = Γ(σ) differentiated twice (both frames' origins are the same physical point
and their orientations are equal, so their LWA twists agree and so do their classical
accelerations (r̈, ω̇)): J_r q̈ + γ_r = J_e σ̈ + γ_e, γ = classical acceleration at zero
joint acceleration. (The classical and spatial accelerations of a frame differ by a term in
its own twist, (ω × ṙ, 0), which is the same on both sides of the weld: γ_r − γ_e is the same
with either, so the oracle does not depend on that convention, while hybridtask's (24a) does,
since its J̇q̇ must match its Ṫṡ = d(Tṡ)/dt.) As one linear system:

    [ M_r   0     J_rᵀ ] [ q̈ ]   [ u − b_r − D q̇   ]
    [ 0     M_e  −J_eᵀ ] [ σ̈ ] = [ −b_e − D_e σ̇    ]
    [ J_r  −J_e   0    ] [ F  ]   [ −(γ_r − γ_e)    ]

Energy check of the signs: premultiplying the first block row by q̇ᵀ gives
dE_robot/dt = uᵀq̇ − q̇ᵀDq̇ − vᵀF, the second by σ̇ᵀ gives dE_env/dt = vᵀF − D_c θ̇²: the
robot loses and the environment gains vᵀF, as it must for a wrench by the robot on the
environment. :func:`energy_rates` measures both sides numerically.

With the knob massless, M_e is singular (its φ row is zero) but the KKT matrix is not: the φ
row says J_φᵀF = m_x = 0, which is the paper's (14c) T_KᵀF = 0, and φ̈ is fixed by the weld.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
import yaml
from numpy.typing import NDArray

__all__ = [
    "CrankOracle",
    "CrankParameters",
    "OracleDynamics",
    "OracleState",
    "energy_rates",
    "random_states",
]

Array = NDArray[np.float64]
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_LOCAL = pin.ReferenceFrame.LOCAL
ROBOT_CONTACT = "oracle_robot_contact"
ENV_CONTACT = "oracle_env_contact"


@dataclass(frozen=True)
class CrankParameters:
    """The crank's parameters (SI)."""

    r: float
    y_A: float
    z_A: float
    I_c: float
    m_c: float
    l_c: float
    D_c: float
    g: float


@dataclass(frozen=True)
class OracleDynamics:
    """The oracle's solution, in hybridtask's coordinates s = (s_K, s_D)."""

    qddot: Array
    sddot: Array
    F: Array  # wrench by the robot on the environment at C, world axes, linear first
    sigma_ddot: Array  # the oracle's own environment coordinates
    kkt_cond: float
    kkt_residual: float  # ‖K x − rhs‖∞ / (‖K‖∞‖x‖∞ + ‖rhs‖∞), backward error


@dataclass(frozen=True)
class OracleState:
    """A consistent state: k(q) = Γ(s), J q̇ = T ṡ."""

    q: Array
    qdot: Array
    s: Array
    sdot: Array
    pose_residual: float  # ‖log6(k(q)⁻¹ Γ(s))‖
    velocity_residual: float  # ‖J q̇ − v_env‖∞
    sigma_min_J: float


def _sym(M: Array) -> Array:
    """Full symmetric matrix from Pinocchio's upper-triangular CRBA output."""
    return np.triu(M) + np.triu(M, 1).T


def _rpy(rpy: list[float]) -> Array:
    """R = Rz(yaw) Ry(pitch) Rx(roll), written out here (not taken from hybridtask)."""
    r, p, y = (float(a) for a in rpy)

    def rx(a: float) -> Array:
        c, s = np.cos(a), np.sin(a)
        return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])

    def ry(a: float) -> Array:
        c, s = np.cos(a), np.sin(a)
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])

    def rz(a: float) -> Array:
        c, s = np.cos(a), np.sin(a)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    return rz(y) @ ry(p) @ rx(r)


class CrankOracle:
    """Robot (own Pinocchio model from the URDF) + crank (own Pinocchio model) + weld."""

    def __init__(
        self,
        urdf: Path,
        frame: str,
        tool: pin.SE3,
        params: CrankParameters,
        *,
        free_knob: bool,
        armature: float | list[float] = 0.0,
    ) -> None:
        self.params = params
        self.free_knob = free_knob
        self.k = 1 if free_knob else 0
        self.e = 2 if free_knob else 1
        gravity = pin.Motion(np.array([0.0, 0.0, -params.g]), np.zeros(3))

        # Robot: the URDF as Pinocchio reads it, C = frame · tool.
        robot = pin.buildModelFromUrdf(str(urdf))
        robot.gravity = gravity
        parent = robot.frames[robot.getFrameId(frame)]
        self.robot_fid = robot.addFrame(
            pin.Frame(ROBOT_CONTACT, parent.parentJoint, robot.getFrameId(frame),
                      parent.placement * tool, pin.FrameType.OP_FRAME),
            False,
        )
        self.robot = robot
        self.robot_data = robot.createData()
        self.n = robot.nv
        self.D = np.array(robot.damping, dtype=float)  # URDF <dynamics damping>
        robot.armature = np.broadcast_to(np.asarray(armature, dtype=float), (robot.nv,)).copy()
        self.robot_data = robot.createData()
        self.effort = np.array(robot.effortLimit, dtype=float)
        self.lower = np.array(robot.lowerPositionLimit, dtype=float)
        self.upper = np.array(robot.upperPositionLimit, dtype=float)

        # Environment: crank about x through A, angle from y0; optional free knob at the pin.
        p = params
        env = pin.Model()
        env.gravity = gravity
        crank = env.addJoint(0, pin.JointModelRX(),
                             pin.SE3(np.eye(3), np.array([0.0, p.y_A, p.z_A])), "crank")
        I_com = np.diag([p.I_c - p.m_c * p.l_c**2, 1e-3, 1e-3])
        if I_com[0, 0] <= 0.0:
            raise ValueError("I_c must exceed m_c l_c² (inertia about the centre of mass)")
        env.appendBodyToJoint(crank, pin.Inertia(p.m_c, np.array([0.0, p.l_c, 0.0]), I_com),
                              pin.SE3.Identity())
        pin_placement = pin.SE3(np.eye(3), np.array([0.0, p.r, 0.0]))
        if free_knob:
            knob = env.addJoint(crank, pin.JointModelRX(), pin_placement, "knob")  # massless
            self.env_fid = env.addFrame(
                pin.Frame(ENV_CONTACT, knob, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME),
                False)
            self.De = np.array([p.D_c, 0.0])
        else:
            self.env_fid = env.addFrame(
                pin.Frame(ENV_CONTACT, crank, 0, pin_placement, pin.FrameType.OP_FRAME), False)
            self.De = np.array([p.D_c])
        self.env = env
        self.env_data = env.createData()

    # ------------------------------------------------------------------ construction

    @classmethod
    def from_task_file(cls, path: Path | str) -> CrankOracle:
        """Read a crank task file with PyYAML (not hybridtask's loader)."""
        path = Path(path)
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
        par = {k: float(v) for k, v in doc["parameters"].items()}
        params = CrankParameters(**{f: par[f] for f in CrankParameters.__dataclass_fields__})
        rob = doc["robot"]
        tool_doc = rob.get("tool") or {}
        tool = pin.SE3(_rpy(tool_doc.get("rpy", [0, 0, 0])),
                       np.array(tool_doc.get("xyz", [0, 0, 0]), dtype=float))
        if rob.get("base"):
            raise NotImplementedError("the oracle assumes the robot base at W's origin")
        free = bool(doc["environment"].get("kinematic"))
        return cls(path.parent / rob["urdf"], rob["frame"], tool, params, free_knob=free,
                   armature=rob.get("armature", 0.0))

    # ------------------------------------------------------------------ coordinates

    def sigma(self, s: Array) -> Array:
        """σ from s = (s_K, s_D): (s_D, s_K − s_D) for the free knob, (s_D) for the fixed."""
        s = np.asarray(s, dtype=float)
        return np.array([s[1], s[0] - s[1]]) if self.free_knob else s.copy()

    def s_from_sigma(self, sigma: Array) -> Array:
        """s = (θ + φ, θ) for the free knob, (θ) for the fixed (linear, so also for rates)."""
        sigma = np.asarray(sigma, dtype=float)
        return np.array([sigma[0] + sigma[1], sigma[0]]) if self.free_knob else sigma.copy()

    # ------------------------------------------------------------------ kinematics

    def gamma(self, s: Array) -> pin.SE3:
        """Γ(s) from the environment model's contact frame."""
        pin.framesForwardKinematics(self.env, self.env_data, self.sigma(s))
        return self.env_data.oMf[self.env_fid].copy()

    def robot_pose(self, q: Array) -> pin.SE3:
        """k(q) of the oracle's own robot model."""
        pin.framesForwardKinematics(self.robot, self.robot_data, np.asarray(q, dtype=float))
        return self.robot_data.oMf[self.robot_fid].copy()

    def robot_jacobian(self, q: Array) -> Array:
        pin.computeJointJacobians(self.robot, self.robot_data, np.asarray(q, dtype=float))
        return pin.getFrameJacobian(self.robot, self.robot_data, self.robot_fid, _LWA).copy()

    def env_twist(self, s: Array, sdot: Array) -> Array:
        """v = (ṙ, ω) of the environment's contact frame, LWA, for (s, ṡ)."""
        sig = self.sigma(s)
        pin.computeJointJacobians(self.env, self.env_data, sig)
        Je = pin.getFrameJacobian(self.env, self.env_data, self.env_fid, _LWA)
        return Je.reshape(6, self.env.nv) @ self.sigma(sdot)

    def inverse_kinematics(self, target: pin.SE3, seed: Array, *, tol: float = 1e-13,
                           max_iter: int = 200) -> tuple[Array, float]:
        """Own damped Newton on log6(k(q)⁻¹ target), in C's local frame."""
        q = np.array(seed, dtype=float)
        err = np.inf
        for _ in range(max_iter):
            pin.framesForwardKinematics(self.robot, self.robot_data, q)
            dM = self.robot_data.oMf[self.robot_fid].actInv(target)
            e = pin.log6(dM).vector
            err = float(np.linalg.norm(e))
            if err < tol:
                break
            pin.computeJointJacobians(self.robot, self.robot_data, q)
            Jl = pin.getFrameJacobian(self.robot, self.robot_data, self.robot_fid, _LOCAL)
            # e = log6(dM) = −log6(dM⁻¹) and d(dM⁻¹)/dt = dM⁻¹ ν̂ (ν = J_local q̇), so
            # de/dq = −Jlog6(dM⁻¹) J_local; the Newton step solves (−de/dq) Δq = e.
            Jn = pin.Jlog6(dM.inverse()) @ Jl
            lam = 1e-10 if err < 1e-3 else 1e-4
            q = q + Jn.T @ np.linalg.solve(Jn @ Jn.T + lam * np.eye(6), e)
        # Revolute joints: wrap into [−π, π) (same pose; the arm's limits are ±2π).
        return np.mod(q + np.pi, 2 * np.pi) - np.pi, err

    def consistent_state(self, s: Array, sdot: Array, seed: Array) -> OracleState:
        """q by IK to Γ(s) from ``seed`` and q̇ by least squares from J q̇ = v_env(s, ṡ)."""
        s = np.asarray(s, dtype=float)
        sdot = np.asarray(sdot, dtype=float)
        target = self.gamma(s)
        q, _ = self.inverse_kinematics(target, seed)
        residual = float(np.linalg.norm(pin.log6(self.robot_pose(q).actInv(target)).vector))
        J = self.robot_jacobian(q)
        v = self.env_twist(s, sdot)
        qdot = np.linalg.lstsq(J, v, rcond=None)[0]
        return OracleState(q, qdot, s, sdot, residual,
                           float(np.max(np.abs(J @ qdot - v))),
                           float(np.linalg.svd(J, compute_uv=False).min()))

    # ------------------------------------------------------------------ dynamics

    def _side(self, model: pin.Model, data: pin.Data, fid: int, x: Array,
              xd: Array) -> tuple[Array, Array, Array, Array]:
        """M, b (Coriolis/centrifugal + gravity), J (LWA) and γ (classical accel at ẍ = 0)."""
        # (eigenpy returns 6×1 and 1×1 matrices squeezed: reshape explicitly)
        nv = model.nv
        M = _sym(np.array(pin.crba(model, data, x)).reshape(nv, nv))
        b = np.array(pin.nonLinearEffects(model, data, x, xd)).reshape(nv)
        pin.forwardKinematics(model, data, x, xd, np.zeros(nv))
        pin.computeJointJacobians(model, data, x)
        J = np.array(pin.getFrameJacobian(model, data, fid, _LWA)).reshape(6, nv)
        # computeJointJacobians redid the placements only; velocities are still those of x, ẋ.
        pin.forwardKinematics(model, data, x, xd, np.zeros(nv))
        gam = pin.getFrameClassicalAcceleration(model, data, fid, _LWA).vector.copy()
        return M, b, J, gam

    def forward_dynamics(self, q: Array, qdot: Array, s: Array, sdot: Array,
                         u: Array) -> OracleDynamics:
        """Solve the KKT system of the module docstring; return (q̈, s̈, F)."""
        q, qdot, u = (np.asarray(a, dtype=float) for a in (q, qdot, u))
        sig, sigd = self.sigma(s), self.sigma(sdot)
        Mr, br, Jr, gr = self._side(self.robot, self.robot_data, self.robot_fid, q, qdot)
        Me, be, Je, ge = self._side(self.env, self.env_data, self.env_fid, sig, sigd)
        n, m = self.n, self.env.nv
        K = np.zeros((n + m + 6, n + m + 6))
        K[:n, :n] = Mr
        K[:n, n + m:] = Jr.T
        K[n:n + m, n:n + m] = Me
        K[n:n + m, n + m:] = -Je.T
        K[n + m:, :n] = Jr
        K[n + m:, n:n + m] = -Je
        rhs = np.concatenate((u - br - self.D * qdot, -be - self.De * sigd, -(gr - ge)))
        sol = np.linalg.solve(K, rhs)
        scale = np.linalg.norm(K, np.inf) * np.max(np.abs(sol)) + np.max(np.abs(rhs))
        res = float(np.max(np.abs(K @ sol - rhs)) / scale)
        qdd, sigdd, F = sol[:n], sol[n:n + m], sol[n + m:]
        return OracleDynamics(qdd, self.s_from_sigma(sigdd), F, sigdd,
                              float(np.linalg.cond(K)), res)

    # ------------------------------------------------------------------ energies

    def robot_energy(self, q: Array, qdot: Array) -> float:
        """Kinetic + gravitational potential energy of the robot [J]."""
        q, qdot = np.asarray(q, dtype=float), np.asarray(qdot, dtype=float)
        return float(pin.computeKineticEnergy(self.robot, self.robot_data, q, qdot)
                     + pin.computePotentialEnergy(self.robot, self.robot_data, q))

    def env_energy_sigma(self, sig: Array, sigd: Array) -> float:
        """Kinetic + potential energy of the crank (and knob) in σ coordinates [J]."""
        return float(pin.computeKineticEnergy(self.env, self.env_data, sig, sigd)
                     + pin.computePotentialEnergy(self.env, self.env_data, sig))

    def env_energy(self, s: Array, sdot: Array) -> float:
        return self.env_energy_sigma(self.sigma(s), self.sigma(sdot))


def energy_rates(oracle: CrankOracle, state: OracleState, u: Array, dyn: OracleDynamics,
                 h: float = 1e-4) -> dict[str, float]:
    """Both sides of the two power balances at a state, dE/dt by central differences.

    dE/dt is taken along the Taylor path x(t) = x + t ẋ + ½t² ẍ, ẋ(t) = ẋ + t ẍ, whose first
    derivative at t = 0 is exactly that of the true motion (error O(h²)).
    """
    q, qd, qdd = state.q, state.qdot, dyn.qddot
    sig, sigd, sigdd = oracle.sigma(state.s), oracle.sigma(state.sdot), dyn.sigma_ddot

    def robot(t: float) -> float:
        return oracle.robot_energy(q + t * qd + 0.5 * t * t * qdd, qd + t * qdd)

    def env(t: float) -> float:
        return oracle.env_energy_sigma(sig + t * sigd + 0.5 * t * t * sigdd, sigd + t * sigdd)

    v = oracle.robot_jacobian(q) @ qd
    power = float(v @ dyn.F)
    return {
        "robot_dEdt": (robot(h) - robot(-h)) / (2 * h),
        "robot_rhs": float(u @ qd - qd @ (oracle.D * qd)) - power,
        "env_dEdt": (env(h) - env(-h)) / (2 * h),
        "env_rhs": power - float(sigd @ (oracle.De * sigd)),
        "power": power,
    }


def random_states(
    oracle: CrankOracle,
    rng: np.random.Generator,
    count: int,
    q_seed: Array,
    *,
    s_K_range: float = 0.7,
    sdot_scale: float = 1.0,
    min_sigma: float = 0.05,
    steps: int = 12,
    tol: float = 1e-11,
) -> list[OracleState]:
    """``count`` consistent states at random s (s_D ∈ [−π, π), |s_K| ≤ s_K_range), ṡ ~ N(0, σ²).

    q is found by the oracle's own IK, continued along the straight segment in s from s = 0
    (solved from ``q_seed``) so that all states stay on one arm branch; a state is kept only
    if its pose residual is ≤ ``tol`` and σ_min(J) ≥ ``min_sigma`` (away from singularities,
    where q̇ from J q̇ = T ṡ is exact and well conditioned).
    """
    s_ref = np.zeros(oracle.e)
    q_ref, err = oracle.inverse_kinematics(oracle.gamma(s_ref), q_seed)
    if err > tol:
        raise RuntimeError(f"oracle IK at s = 0 failed from {q_seed}: residual {err:.3g}")
    states: list[OracleState] = []
    tries = 0
    while len(states) < count:
        tries += 1
        if tries > 20 * count:
            raise RuntimeError(f"only {len(states)} of {count} acceptable states found")
        s = np.empty(oracle.e)
        s[-1] = rng.uniform(-np.pi, np.pi)
        if oracle.free_knob:
            s[0] = rng.uniform(-s_K_range, s_K_range)
        sdot = sdot_scale * rng.standard_normal(oracle.e)
        q = q_ref
        for a in np.linspace(0.0, 1.0, steps + 1)[1:]:
            q, _ = oracle.inverse_kinematics(oracle.gamma(a * s), q, max_iter=50)
        state = oracle.consistent_state(s, sdot, q)
        if (state.pose_residual <= tol and state.sigma_min_J >= min_sigma
                and np.all(state.q >= oracle.lower) and np.all(state.q <= oracle.upper)):
            states.append(state)
    return states
