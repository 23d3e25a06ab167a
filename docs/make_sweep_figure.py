"""Regenerate the README's placement map: ``python docs/make_sweep_figure.py [DIR]``.

Runs the built-in sweep ``sweeps/crank_base_map.yaml`` (441 points, validate + compile of the
crank's 4 s task each; resumable) into DIR (default ``out/crank-base-map``) and writes its
feasibility map over base x and y to ``docs/crank_base_map.png``.
"""

from __future__ import annotations

import sys
from pathlib import Path

from hybridtask.outputs import atomic_write_bytes, plan_output
from hybridtask.study import run_sweep
from hybridtask.study.report import feasibility_map

HERE = Path(__file__).resolve().parent
SWEEP = HERE.parent / "sweeps" / "crank_base_map.yaml"


def main() -> None:
    folder = Path(sys.argv[1]) if len(sys.argv) > 1 else HERE.parent / "out" / "crank-base-map"
    result = run_sweep(SWEEP, folder)
    target = plan_output(HERE / "crank_base_map.png", (SWEEP,), what="figure")
    assert target is not None
    atomic_write_bytes(target, feasibility_map(result, "base_x", "base_y"))
    print(f"{target.path}: {result.counts()}")


if __name__ == "__main__":
    main()
