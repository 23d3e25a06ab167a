"""Design studies: one task varied along axes, run per point (docs/sweep-format.md);
``hybridtask.sweep`` is :func:`sweep`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hybridtask.study.execute import SweepResult, run_sweep
from hybridtask.study.spec import SweepSpec, load_sweep

__all__ = ["SweepResult", "SweepSpec", "load_sweep", "run_sweep", "sweep"]


def sweep(file: str | Path, output: str | Path, *, jobs: int | None = None,
          scheduler: str | None = None, force: bool = False, keep_logs: bool = False,
          pandas: bool = False) -> Any:
    """Run the sweep file into the folder ``output``; the result table, one row per point
    (a ``pyarrow.Table``, or a pandas ``DataFrame`` with ``pandas=True``)."""
    table = run_sweep(file, output, jobs=jobs, scheduler=scheduler, force=force,
                      keep_logs=keep_logs).table
    return table.to_pandas() if pandas else table
