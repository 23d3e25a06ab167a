"""Benchmark of ``hybridtask sweep`` (the targets of issue 11). A script, not a test.

In one run, on a base-placement sweep of the crank (validate + compile of the 4 s task per
point, the base on a grid of ±0.1 m in x and y):

- the per-point overhead beyond the work itself: the marginal cost of a point in a sweep in
  this process (``jobs=1``, kernels warm: a sweep of 3 × ``--overhead`` points minus one of
  ``--overhead`` points, over the 2 × ``--overhead`` points between them) against
  ``validate_task`` + ``compile_task`` of the same points' tasks, loaded beforehand, as a
  fraction of the latter (target ≤ 10 %); the sweep's fixed cost (points, folders, table) is
  printed apart. Best of ``--rounds`` rounds, interleaved, so that a slower spell of a shared
  machine falls on both alike;
- throughput [points/s] with 1 and 2 local processes and a 2-worker Dask ``LocalCluster``
  (when dask is installed), as ratios to 1 process (each from a fresh folder; the workers'
  start and first kernel build included, the cluster's own start not);
- with ``--points N`` (default 1000): the whole N-point sweep on every core, wall time
  (target 1,000 points ≤ 10 min on the 2-core machine); ``--points 0`` skips it.

Usage::

    python benchmarks/bench_sweep.py [--points 1000] [--subset 48] [--overhead 8] [--rounds 3]
                                     [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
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
    parser.add_argument("--rounds", type=int, default=3, help="rounds of the overhead run")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    from hybridtask.commands.compile import compile_task
    from hybridtask.commands.validate import validate_task
    from hybridtask.study import run_sweep
    from hybridtask.study.points import sweep_points
    from hybridtask.study.spec import load_sweep
    from hybridtask.taskfile import load_task

    out: dict[str, object] = {"cores": os.cpu_count()}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        # per-point overhead, in this process with warm kernels: a sweep's marginal point
        few, many = _sweep_file(folder, args.overhead), _sweep_file(folder, 3 * args.overhead)
        n_few, n_many = (len(sweep_points(load_sweep(f))) for f in (few, many))
        run_sweep(few, folder / "warm", jobs=1, report=False)  # builds the kernels once
        tasks = []
        for p in sweep_points(load_sweep(many)):
            point_file = folder / f"{p.hash}.yaml"
            point_file.write_text(p.text)
            tasks.append(load_task(point_file))
        bare, small, large = [], [], []
        for r in range(args.rounds):
            bare.append(sum(_timed(lambda t=t: (validate_task(t), compile_task(t)))
                            for t in tasks) / len(tasks))
            small.append(_timed(lambda r=r: run_sweep(few, folder / f"few{r}", jobs=1,
                                                      report=False)))
            large.append(_timed(lambda r=r: run_sweep(many, folder / f"many{r}", jobs=1,
                                                      report=False)))
        marginal = (min(large) - min(small)) / (n_many - n_few)
        out["overhead"] = {"points": n_many - n_few, "bare_s_per_point": min(bare),
                           "sweep_s_per_point": marginal,
                           "fixed_s_per_sweep": min(small) - n_few * marginal,
                           "overhead_fraction": marginal / min(bare) - 1.0}
        # throughput: 1 and 2 local processes, a 2-worker Dask LocalCluster
        subset = _sweep_file(folder, args.subset)
        n = len(sweep_points(load_sweep(subset)))
        rates: dict[str, float] = {}
        for jobs in (1, 2):
            rates[f"local_{jobs}"] = n / _timed(lambda j=jobs: run_sweep(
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
    print(f"per point, {o['points']} marginal points in this process: validate + compile "  # type: ignore[index]
          f"{o['bare_s_per_point'] * 1e3:.1f} ms, through the sweep "  # type: ignore[index]
          f"{o['sweep_s_per_point'] * 1e3:.1f} ms: overhead "  # type: ignore[index]
          f"{100 * o['overhead_fraction']:+.1f} % (target ≤ 10 %); the sweep's fixed cost "  # type: ignore[index]
          f"{o['fixed_s_per_sweep'] * 1e3:.0f} ms")  # type: ignore[index]
    for k, v in rates.items():
        print(f"throughput {k}: {v:.3f} points/s ({out['throughput_ratio_to_1'][k]:.2f} × "  # type: ignore[index]
              "1 process)")
    if "full" in out:
        f = out["full"]
        print(f"{f['points']} points on {os.cpu_count()} cores: {f['wall_s']:.0f} s "  # type: ignore[index]
              f"({f['s_per_point']:.2f} s a point; target 1,000 points ≤ 600 s)")  # type: ignore[index]


if __name__ == "__main__":
    main()
