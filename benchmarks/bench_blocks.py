"""Benchmark of the per-sample /tf poses, coupling residual and conditioning, one at a time
(today's per-sample Pinocchio/SVD calls) against their block forms.

A script that prints figures (no asserts), in µs per sample, the best of ``--repeats`` runs
of ``--samples`` samples in blocks of ``--block``, wall and CPU time:

- poses: ``RobotModel.link_poses`` per sample (Pinocchio, then the compiled function at one
  sample) against ``RobotModel.link_poses_block``; Γ(s)'s quaternion by ``pin.Quaternion``
  against ``hybridtask.model.se3.quaternions``;
- coupling residual: ``pin.log6(pose.actInv(pin.SE3(R, p)))`` per sample against
  ``coupling_residuals``;
- conditioning: three stacked SVDs (the former ``conditioning_each``) against
  ``conditioning_each`` (Gram matrices' eigenvalues).

Usage::

    python benchmarks/bench_blocks.py [--samples 4096] [--block 64] [--repeats 5]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin

from hybridtask.model.robot import RobotModel
from hybridtask.model.se3 import quaternions
from hybridtask.run.checks import conditioning_each, coupling_residuals
from hybridtask.taskfile.spec import Transform

ROBOTS = Path(__file__).resolve().parents[1] / "tasks" / "robots"
TOOL = Transform(xyz=(0.0, 0.0, 0.05), rpy=(0.0, -1.5707963267948966, 0.0))
BASE = Transform(xyz=(0.4, -0.3, 0.2), rpy=(0.1, 0.2, -0.7))


def best(run: Callable[[], object], samples: int, repeats: int) -> str:
    """µs per sample of ``run`` (which handles ``samples`` samples), best of ``repeats``:
    wall time (perf_counter) and, in brackets, the process's CPU time (process_time, less
    sensitive to other processes on the machine)."""
    run()  # warm: compiled code loaded, caches filled
    wall, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        run()
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return f"{min(wall) / samples * 1e6:7.2f} ({min(cpu) / samples * 1e6:6.2f} CPU)"


def svd_conditioning(J: np.ndarray, Q: np.ndarray, Y_R: np.ndarray) -> list[np.ndarray]:
    """The former conditioning_each: three stacked SVDs."""
    sigma_Q = np.linalg.svd(Q, compute_uv=False)
    return [np.linalg.svd(J, compute_uv=False)[:, -1], sigma_Q[:, 0] / sigma_Q[:, -1],
            np.linalg.svd(np.swapaxes(J, 1, 2) @ Y_R, compute_uv=False)[:, -1]]


def bench_poses(robot: RobotModel, q: np.ndarray, blocks: list[slice], repeats: int) -> None:
    """Today's poses (Pinocchio per sample), link_poses per sample, link_poses_block."""
    N = len(q)
    model, data = robot.model, robot.model.createData()
    links = [(f.name, i) for i, f in enumerate(model.frames)
             if f.type == pin.FrameType.BODY or i == robot.frame_id]

    def pinocchio_poses() -> None:
        for x in q:
            pin.framesForwardKinematics(model, data, x)
            for _, i in links:
                M = data.oMf[i]
                M.translation.tolist(), pin.Quaternion(M.rotation).coeffs().tolist()

    print(f"{robot.urdf_path.stem} ({len(links)} links), µs per sample:")
    print(f"  poses, Pinocchio per sample:      {best(pinocchio_poses, N, repeats)}")
    print(f"  poses, link_poses per sample:     "
          f"{best(lambda: [robot.link_poses(x) for x in q], N, repeats)}")
    print(f"  poses, link_poses_block:          "
          f"{best(lambda: [robot.link_poses_block(q[b]) for b in blocks], N, repeats)}")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--samples", type=int, default=4096)
    parser.add_argument("--block", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    N, B, repeats = args.samples, args.block, args.repeats
    blocks = [slice(i, min(i + B, N)) for i in range(0, N, B)]
    rng = np.random.default_rng(0)

    for name in ("arm6", "arm7"):
        bench_poses(RobotModel.from_urdf(ROBOTS / f"{name}.urdf", "tool0", tool=TOOL, base=BASE),
                    rng.uniform(-2.0, 2.0, (N, 6 if name == "arm6" else 7)), blocks, repeats)

    R = np.array([pin.SE3.Random().rotation for _ in range(N)])
    print("Γ(s)'s quaternion, µs per sample:")
    print(f"  pin.Quaternion per sample:        "
          f"{best(lambda: [pin.Quaternion(r).coeffs().tolist() for r in R], N, repeats)}")
    print(f"  se3.quaternions:                  "
          f"{best(lambda: [quaternions(R[b]) for b in blocks], N, repeats)}")

    p_k, p_G = rng.uniform(-1.0, 1.0, (2, N, 3))
    R_k = np.array([pin.SE3.Random().rotation for _ in range(N)])
    R_G = np.array([pin.SE3.Random().rotation for _ in range(N)])

    def pinocchio_residuals() -> None:
        for i in range(N):
            pose = pin.SE3(R_k[i], p_k[i])
            float(np.linalg.norm(pin.log6(pose.actInv(pin.SE3(R_G[i], p_G[i]))).vector))

    print("coupling residual, µs per sample:")
    print(f"  pin.log6 per sample:              {best(pinocchio_residuals, N, repeats)}")
    blocked = best(lambda: [coupling_residuals(p_k[b], R_k[b], p_G[b], R_G[b])
                            for b in blocks], N, repeats)
    print(f"  coupling_residuals:               {blocked}")

    print("conditioning (J 6×n, Q 6×6, Y_R 6×2), µs per sample:")
    for n in (6, 7):
        J = rng.standard_normal((N, 6, n))
        Q = rng.standard_normal((N, 6, 6))
        Y_R = rng.standard_normal((N, 6, 2))
        for label, fn in (("stacked SVDs", svd_conditioning),
                          ("conditioning_each", conditioning_each)):
            figure = best(lambda fn=fn, J=J, Q=Q, Y_R=Y_R: [  # type: ignore[misc]
                fn(J[b], Q[b], Y_R[b]) for b in blocks], N, repeats)
            print(f"  n = {n}, {label + ':':26s}{figure}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
