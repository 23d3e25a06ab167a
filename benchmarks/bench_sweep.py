"""Benchmark of ``hybridtask sweep`` (the targets of issue 11). A script, not a test.

In one run, on a base-placement sweep of the crank (validate + compile of the 4 s task per
point, the base on a grid of ±0.1 m in x and y):

- a worker's per-point overhead beyond the work itself (task loading, system build, reuse of
  the kernels, the row's figures): ``run_point`` of each point (which loads its task file)
  against ``validate_task`` + ``compile_task`` of the same task loaded beforehand, timed in
  pairs one right after the other (kernels warm, in this process), so that a slower spell of
  a shared machine falls on both halves of a pair; the median of the pairs' ratios over
  ``--rounds`` passes of 3 × ``--overhead`` points, plus the sweep's own expansion of the
  points (``sweep_points``) per point, as a fraction of the work (target ≤ 10 %);
- throughput [points/s] with 1 and 2 local processes and a 2-worker Dask ``LocalCluster``
  (when dask is installed), as ratios to 1 process (each from a fresh folder; the workers'
  start and first kernel build included, the cluster's own start not);
- with ``--points N`` (default 1000): the whole N-point sweep on every core, wall time
  (target 1,000 points ≤ 10 min on the 2-core machine); ``--points 0`` skips it.

Usage::

    python benchmarks/bench_sweep.py [--points 1000] [--subset 48] [--overhead 8] [--rounds 2]
                                     [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _sweep_file(folder: Path, points: int) -> Path:
    side = max(1, math.isqrt(points))
    other = max(1, math.ceil(points / side))
    path = folder / f"crank_{points}.yaml"
    path.write_text(f"""hybridtask_sweep: 1
name: crank-bench-{points}
task: {ROOT / 'tasks' / 'crank_free_knob.yaml'}
run: compile
axes:
  base_x: {{vary: robot.base.x, linspace: [-0.1, 0.1, {side}]}}
  base_y: {{vary: robot.base.y, linspace: [-0.1, 0.1, {other}]}}
""")
    return path


def _timed(fn: object) -> float:
    start = time.perf_counter()
    fn()  # type: ignore[operator]
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--points", type=int, default=1000)
    parser.add_argument("--subset", type=int, default=48, help="points of the throughput runs")
    parser.add_argument("--overhead", type=int, default=8, help="points of the overhead run")
    parser.add_argument("--rounds", type=int, default=2, help="passes of the overhead pairs")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    from hybridtask.commands.compile import compile_task
    from hybridtask.commands.validate import validate_task
    from hybridtask.study import run_sweep
    from hybridtask.study.points import sweep_points
    from hybridtask.study.spec import load_sweep
    from hybridtask.study.worker import PointJob, run_point
    from hybridtask.taskfile import load_task

    out: dict[str, object] = {"cores": os.cpu_count()}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        # a worker's per-point overhead, in this process with warm kernels, in pairs
        many = _sweep_file(folder, 3 * args.overhead)
        spec = load_sweep(many)
        start = time.perf_counter()
        points = sweep_points(spec)
        expand = time.perf_counter() - start
        jobs, tasks = [], []
        for p in points:
            point_file = folder / f"{p.hash}.yaml"
            point_file.write_text(p.text)
            jobs.append(PointJob(p.index, p.hash, str(point_file), spec.run, spec.controller,
                                 spec.keep))
            tasks.append(load_task(point_file))
        run_point(jobs[0])  # builds the kernels once
        bare, ratios = [], []
        for _ in range(args.rounds):
            for job, task in zip(jobs, tasks, strict=True):
                work = _timed(lambda t=task: (validate_task(t), compile_task(t)))
                ratios.append(_timed(lambda j=job: run_point(j)) / work)
                bare.append(work)
        work_s = statistics.median(bare)
        worker = statistics.median(ratios) - 1.0
        out["overhead"] = {"pairs": len(ratios), "work_s_per_point": work_s,
                           "worker_fraction": worker,
                           "points_s_per_point": expand / len(points),
                           "overhead_fraction": worker + expand / len(points) / work_s}
        # throughput: 1 and 2 local processes, a 2-worker Dask LocalCluster
        subset = _sweep_file(folder, args.subset)
        n = len(sweep_points(load_sweep(subset)))
        rates: dict[str, float] = {}
        for workers in (1, 2):
            rates[f"local_{workers}"] = n / _timed(lambda j=workers: run_sweep(
                subset, folder / f"local{j}", jobs=j, report=False))
        try:
            from distributed import LocalCluster

            with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                              dashboard_address=None) as cluster:
                rates["dask_2"] = n / _timed(lambda: run_sweep(
                    subset, folder / "dask", scheduler=cluster.scheduler_address,
                    report=False))
        except ImportError:
            pass
        out["throughput_points_per_s"] = rates
        out["throughput_ratio_to_1"] = {k: v / rates["local_1"] for k, v in rates.items()}
        if args.points:
            full = _sweep_file(folder, args.points)
            total = len(sweep_points(load_sweep(full)))
            wall = _timed(lambda: run_sweep(full, folder / "full"))
            out["full"] = {"points": total, "wall_s": wall, "s_per_point": wall / total}
    if args.json:
        print(json.dumps(out, indent=2))
        return
    o = out["overhead"]
    print(f"per point, {o['pairs']} pairs in this process: validate + compile "  # type: ignore[index]
          f"{o['work_s_per_point'] * 1e3:.1f} ms (median); a worker's point "  # type: ignore[index]
          f"{100 * o['worker_fraction']:+.1f} % (median ratio), the sweep's expansion of the "  # type: ignore[index]
          f"points {o['points_s_per_point'] * 1e3:.1f} ms a point: overhead "  # type: ignore[index]
          f"{100 * o['overhead_fraction']:+.1f} % (target ≤ 10 %)")  # type: ignore[index]
    for k, v in rates.items():
        print(f"throughput {k}: {v:.3f} points/s ({out['throughput_ratio_to_1'][k]:.2f} × "  # type: ignore[index]
              "1 process)")
    if "full" in out:
        f = out["full"]
        print(f"{f['points']} points on {os.cpu_count()} cores: {f['wall_s']:.0f} s "  # type: ignore[index]
              f"({f['s_per_point']:.2f} s a point; target 1,000 points ≤ 600 s)")  # type: ignore[index]


if __name__ == "__main__":
    main()
