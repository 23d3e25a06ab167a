"""Benchmark of ``hybridtask simulate`` against Pinocchio's constrained dynamics (issue 8).

A script, not a test. For the 6-R crank with a free knob (tasks/crank_free_knob.yaml, paper
V-A) it measures, in one run:

- hybridtask: RK4 steps per second of ``simulate_task`` (feedforward, no MCAP log written):
  samples × substeps / elapsed, (a) end to end with the torques compiled on the fly (the
  CLI's default), (b) end to end with the torques read from a compiled MCAP, (c) in the
  steady state of (b) (between the first and the last progress callback, one a block of
  64 samples: no set-up);
- Pinocchio: the same system as ONE Pinocchio model — the URDF robot with the crank joint
  (about x through A, the crank body as in tests/oracle.py) and the knob joint (about x at
  the crank pin) appended — with a 6-D weld (``pin.RigidConstraintModel(CONTACT_6D, …)``)
  between the robot's contact frame C and the knob frame, integrated by the same classical
  RK4 (4 ``pin.constraintDynamics`` evaluations per step) at the same step h/substeps with
  constant torques, the joint and crank viscous damping applied as torques (Pinocchio's
  algorithms ignore ``model.damping``).
- the ratio of the two.

The knob is massless in the paper; Pinocchio's contact Cholesky factorization needs a
positive pivot on every joint, so the knob joint gets an armature of 1e-12 kg·m² (its effect
on q̈ is ~1e-10 relative; the agreement with hybridtask's q̈ and F at states of the simulation
is printed). What each side does per step differs a little: hybridtask also restores the
coupling after every step (drift control) and evaluates its checks once per sample;
Pinocchio's loop is the bare integrator.

Usage::

    python benchmarks/bench_simulate.py [--rate 1000] [--duration 4] [--substeps 5] [--json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import yaml

from hybridtask import __version__
from hybridtask.commands.compile import compile_task
from hybridtask.commands.simulate import SimulationOptions, simulate_task
from hybridtask.model.coupled_kernels import CoupledKernels
from hybridtask.model.system import build_system
from hybridtask.run.reference import task_profiles
from hybridtask.taskfile import load_task

ROOT = Path(__file__).resolve().parent.parent
TASK = ROOT / "tasks" / "crank_free_knob.yaml"
KNOB_ARMATURE = 1e-12  # [kg·m²], see the module docstring
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def _rpy(rpy: list[float]) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (URDF convention)."""
    r, p, y = (float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


@dataclasses.dataclass
class PinocchioCrank:
    """Robot + crank + knob as one Pinocchio model with a 6-D weld at C."""

    model: pin.Model
    data: pin.Data
    constraints: pin.StdVec_RigidConstraintModel
    constraint_data: pin.StdVec_RigidConstraintData
    damping: np.ndarray  # (nv,) viscous damping applied as −D v
    n: int  # robot joints
    prox: pin.ProximalSettings

    @classmethod
    def from_task_file(cls, path: Path) -> PinocchioCrank:
        """Built from the task file read with PyYAML (the construction of tests/oracle.py)."""
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
        p = {k: float(v) for k, v in doc["parameters"].items()}
        rob = doc["robot"]
        model = pin.buildModelFromUrdf(str(path.parent / rob["urdf"]))
        model.gravity = pin.Motion(np.array([0.0, 0.0, -p["g"]]), np.zeros(3))
        n = model.nv
        robot_damping = np.array(model.damping, dtype=float)
        tool_doc = rob.get("tool") or {}
        tool = pin.SE3(_rpy(tool_doc.get("rpy", [0, 0, 0])),
                       np.array(tool_doc.get("xyz", [0, 0, 0]), dtype=float))
        flange = model.frames[model.getFrameId(rob["frame"])]
        # crank: about x through A = (0, y_A, z_A), angle from y0; mass m_c at l_c on the web,
        # inertia I_c about the axis
        crank = model.addJoint(0, pin.JointModelRX(),
                               pin.SE3(np.eye(3), np.array([0.0, p["y_A"], p["z_A"]])), "crank")
        I_com = np.diag([p["I_c"] - p["m_c"] * p["l_c"] ** 2, 1e-3, 1e-3])
        model.appendBodyToJoint(crank, pin.Inertia(p["m_c"], np.array([0.0, p["l_c"], 0.0]),
                                                   I_com), pin.SE3.Identity())
        # knob: about x at the crank pin (0, r, 0) of the web; (almost) massless
        knob = model.addJoint(crank, pin.JointModelRX(),
                              pin.SE3(np.eye(3), np.array([0.0, p["r"], 0.0])), "knob")
        armature = np.zeros(model.nv)
        armature[:n] = rob.get("armature", 0.0)
        armature[n + 1] = KNOB_ARMATURE
        model.armature = armature
        weld = pin.RigidConstraintModel(pin.ContactType.CONTACT_6D, model, flange.parentJoint,
                                        flange.placement * tool, knob, pin.SE3.Identity(),
                                        pin.ReferenceFrame.LOCAL)
        constraints = pin.StdVec_RigidConstraintModel()
        constraints.append(weld)
        constraint_data = pin.StdVec_RigidConstraintData()
        constraint_data.append(weld.createData())
        data = model.createData()
        pin.initConstraintDynamics(model, data, constraints, constraint_data)
        damping = np.concatenate((robot_damping, [p["D_c"], 0.0]))
        # exact KKT solve: no proximal regularization, one iteration
        return cls(model, data, constraints, constraint_data, damping, n,
                   pin.ProximalSettings(1e-12, 0.0, 1))

    @staticmethod
    def sigma(s: np.ndarray) -> np.ndarray:
        """Joint coordinates (θ, φ) of crank and knob from s = (s_K, s_D)."""
        return np.array([s[1], s[0] - s[1]])

    def acceleration(self, x: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return pin.constraintDynamics(self.model, self.data, x, v, tau - self.damping * v,
                                      self.constraints, self.constraint_data, self.prox)

    def wrench(self) -> np.ndarray:
        """The wrench by the robot on the environment at C, world axes (after a call)."""
        cd = self.constraint_data[0]
        f = cd.contact_force  # on joint 1's side (the robot), in C's local axes
        R = cd.oMc1.rotation
        return -np.concatenate((R @ f.linear, R @ f.angular))

    def rk4(self, x: np.ndarray, v: np.ndarray, tau: np.ndarray, h: float, steps: int
            ) -> tuple[np.ndarray, np.ndarray]:
        """``steps`` classical RK4 steps of length h with constant torques tau."""
        acc = self.acceleration
        for _ in range(steps):
            a1 = acc(x, v, tau)
            v2 = v + 0.5 * h * a1
            a2 = acc(x + 0.5 * h * v, v2, tau)
            v3 = v + 0.5 * h * a2
            a3 = acc(x + 0.5 * h * v2, v3, tau)
            v4 = v + h * a3
            a4 = acc(x + h * v3, v4, tau)
            x = x + h / 6 * (v + 2 * v2 + 2 * v3 + v4)
            v = v + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        return x, v


def _timed_simulation(task, options: SimulationOptions) -> dict[str, float]:
    marks: list[tuple[int, float]] = []

    def progress(done: int, total: int) -> None:
        marks.append((done, time.perf_counter()))

    start = time.perf_counter()
    r = simulate_task(task, options, progress=progress)
    wall = time.perf_counter() - start
    steps = len(r.t) * r.substeps
    (i0, t0), (i1, t1) = marks[0], marks[-1]
    return {"samples": len(r.t), "steps": steps, "elapsed": r.elapsed, "wall": wall,
            "steps_per_second": steps / r.elapsed,
            "steady_steps_per_second": (i1 - i0) * r.substeps / (t1 - t0),
            "result": r}  # type: ignore[dict-item]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, default=None, help="control rate [Hz] (task's)")
    ap.add_argument("--duration", type=float, default=None, help="simulated time [s] (task's)")
    ap.add_argument("--substeps", type=int, default=5)
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args(argv)

    task = load_task(TASK)
    if args.rate is not None:
        task = dataclasses.replace(task, task=dataclasses.replace(task.task, rate=args.rate))
    if args.duration is not None:
        task = dataclasses.replace(task, task=dataclasses.replace(task.task,
                                                                  duration=args.duration))
    out: dict[str, object] = {"task": task.name, "hybridtask": __version__,
                              "pinocchio_version": pin.__version__,
                              "python": platform.python_version(), "substeps": args.substeps}

    # hybridtask (a): torques compiled on the fly, as the CLI does by default
    options = SimulationOptions(substeps=args.substeps)
    a = _timed_simulation(task, options)
    # hybridtask (b), (c): torques from a compiled MCAP
    with tempfile.TemporaryDirectory() as tmp:
        compiled = Path(tmp) / "compiled.mcap"
        compile_task(task, compiled)
        b = _timed_simulation(task, dataclasses.replace(options, torques=compiled))
    r = b.pop("result")
    a.pop("result")
    h = 1.0 / r.rate / args.substeps
    out["rate"] = r.rate
    out["step"] = h
    out["hybridtask_on_the_fly_compile"] = a
    out["hybridtask_compiled_torques"] = b

    # Pinocchio: the same model; first its agreement with hybridtask at simulation states
    pc = PinocchioCrank.from_task_file(TASK)
    system = build_system(task)
    profiles = task_profiles(task, system.environment)
    kernels = CoupledKernels(system.environment, system.robot.n, profiles.motion_mask,
                             "min_torque")
    worst_qdd = worst_F = 0.0
    for j in np.linspace(0, len(r.t) - 1, 25).round().astype(int):
        x = np.concatenate((r.q[j], pc.sigma(r.s[j])))
        v = np.concatenate((r.qdot[j], pc.sigma(r.sdot[j])))
        tau = np.concatenate((r.u[j], [0.0, 0.0]))
        acc = pc.acceleration(x, v, tau)
        fd, _ = kernels.forward(system.robot.terms(r.q[j], r.qdot[j]), r.s[j], r.sdot[j],
                                r.u[j])
        worst_qdd = max(worst_qdd, float(np.max(np.abs(acc[:pc.n] - fd.qddot)
                                                / np.maximum(1.0, np.abs(fd.qddot)))))
        worst_F = max(worst_F, float(np.max(np.abs(pc.wrench() - fd.F)
                                            / np.maximum(1.0, np.abs(fd.F)))))
    out["pinocchio_agreement"] = {"qddot_rel": worst_qdd, "F_rel": worst_F, "states": 25}

    # Pinocchio timing: the same number of RK4 steps from the initial state, u(0) held
    x0 = np.concatenate((r.q[0], pc.sigma(r.s[0])))
    v0 = np.concatenate((r.qdot[0], pc.sigma(r.sdot[0])))
    tau0 = np.concatenate((r.u[0], [0.0, 0.0]))
    pc.rk4(x0, v0, tau0, h, 100)  # warm-up
    steps = int(b["steps"])
    start = time.perf_counter()
    pc.rk4(x0, v0, tau0, h, steps)
    elapsed = time.perf_counter() - start
    start = time.perf_counter()
    repeats = 4 * 2000
    for _ in range(repeats):
        pc.acceleration(x0, v0, tau0)
    per_call = (time.perf_counter() - start) / repeats
    out["pinocchio"] = {"steps": steps, "elapsed": elapsed, "steps_per_second": steps / elapsed,
                        "constraintDynamics_us": 1e6 * per_call}
    out["ratio_pinocchio_over_hybridtask"] = {
        "on_the_fly_compile": (steps / elapsed) / a["steps_per_second"],
        "compiled_torques": (steps / elapsed) / b["steps_per_second"],
        "steady_state": (steps / elapsed) / b["steady_steps_per_second"],
    }

    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"{task.name}: {r.rate:g} Hz × {args.substeps} substeps (h = {h:.3g} s), "
          f"{len(r.t)} samples, {b['steps']} RK4 steps; hybridtask {__version__}, "
          f"Pinocchio {pin.__version__}, Python {platform.python_version()}")
    print(f"  hybridtask simulate, torques compiled on the fly: {a['steps_per_second']:9.0f} "
          f"steps/s  ({a['elapsed']:.2f} s)")
    print(f"  hybridtask simulate, torques from MCAP:           {b['steps_per_second']:9.0f} "
          f"steps/s  ({b['elapsed']:.2f} s)")
    print(f"  hybridtask simulate, steady state:                "
          f"{b['steady_steps_per_second']:9.0f} steps/s")
    p = out["pinocchio"]
    print(f"  Pinocchio constraintDynamics RK4:                 {p['steps_per_second']:9.0f} "
          f"steps/s  ({p['elapsed']:.2f} s; {p['constraintDynamics_us']:.1f} µs per call)")
    ratio = out["ratio_pinocchio_over_hybridtask"]
    print(f"  ratio Pinocchio / hybridtask: {ratio['on_the_fly_compile']:.2f} (on-the-fly "
          f"compile), {ratio['compiled_torques']:.2f} (MCAP torques), "
          f"{ratio['steady_state']:.2f} (steady state)")
    ag = out["pinocchio_agreement"]
    print(f"  same system: max rel. difference q̈ {ag['qddot_rel']:.1e}, F {ag['F_rel']:.1e} "
          f"at {ag['states']} simulation states")
    return 0


if __name__ == "__main__":
    sys.exit(main())
