"""One point of a sweep, run where a worker runs it (a local process or a Dask worker).

The kernels are built once per worker and task structure (:mod:`hybridtask.run.kernel_cache`):
a point that changes numbers only builds and compiles nothing. A point that fails or raises
is a row with its error, never the sweep's end.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hybridtask.errors import TaskFileError

__all__ = ["OUTCOMES", "PointJob", "run_point"]

#: a point's outcomes: its checks pass, one fails, its task is refused (TaskFileError), or it
#: raised (a bug, or its worker died)
OUTCOMES = ("ok", "check failed", "invalid", "error")


@dataclass(frozen=True)
class PointJob:
    """What a worker needs for one point (picklable)."""

    index: int
    hash: str
    task: str  # the point's task file
    run: str
    controller: str | None
    keep: tuple[str, ...]
    log: str | None = None  # the point's MCAP log (--keep-logs), else none


def _num(x: float | None) -> float | None:
    return None if x is None else float(x)


def _checks(row: dict[str, Any], stage: str, checks: Sequence[Any], keep: tuple[str, ...]
            ) -> None:
    for c in checks:
        if "checks" in keep:
            row[f"{stage}.{c.name}.pass"] = bool(c.passed)
        if "worst" in keep:
            row[f"{stage}.{c.name}.worst"] = float(c.value)
            row[f"{stage}.{c.name}.time"] = _num(c.time)


def _torques(row: dict[str, Any], joints: tuple[str, ...], peaks: Any, limits: Any) -> None:
    ratios = [float(p) / float(lim) for p, lim in zip(peaks, limits, strict=True)]
    for name, peak, ratio in zip(joints, peaks, ratios, strict=True):
        row[f"peak_torque.{name}"] = float(peak)
        row[f"torque_ratio.{name}"] = ratio
    row["torque_ratio_max"] = max(ratios)


def _failed(checks: Sequence[Any]) -> list[str]:
    return [c.name for c in checks if not c.passed]


def _run(job: PointJob, row: dict[str, Any]) -> list[str]:
    """Run the point; its figures into ``row``; the names of the failed checks."""
    from hybridtask.taskfile import load_task

    task = load_task(Path(job.task))
    if job.run == "simulate":
        import numpy as np

        from hybridtask.commands.simulate import SimulationOptions, simulate_task

        sim = simulate_task(task, SimulationOptions(controller=job.controller), log=job.log,
                            force=True)
        _checks(row, "simulate", sim.checks, job.keep)
        if "peak_torque" in job.keep:
            _torques(row, sim.joint_names, np.max(np.abs(sim.u), axis=0), sim.effort_limit)
        if "tracking" in job.keep:
            for name, v in sim.tracking().items():
                row[f"tracking.{name}.max"] = v["max"]
                row[f"tracking.{name}.rms"] = v["rms"]
        return _failed(sim.checks)
    from hybridtask.commands.validate import validate_task

    report = validate_task(task)
    _checks(row, "validate", report.checks, job.keep)
    failed = _failed(report.checks)
    if job.run == "compile" and report.ik.converged:
        from hybridtask.commands.compile import compile_task

        result = compile_task(task, job.log, force=True)
        _checks(row, "compile", result.checks, job.keep)
        if "peak_torque" in job.keep:
            _torques(row, result.joint_names, result.peak_torque, result.effort_limit)
        failed += [name for name in _failed(result.checks) if name not in failed]
    elif "peak_torque" in job.keep:
        ratio = next((c.value for c in report.checks if c.name == "torque_limit_ratio"), None)
        row["torque_ratio_max"] = None if ratio is None or not math.isfinite(ratio) else ratio
    return failed


def run_point(job: PointJob) -> dict[str, Any]:
    """The point's row: ``outcome`` (ok | check failed | invalid | error), the failed checks,
    the error message, and the kept figures (no timings: the table is reproducible)."""
    row: dict[str, Any] = {"outcome": "ok", "failed": "", "error": ""}
    try:
        failed = _run(job, row)
        if failed:
            row.update(outcome="check failed", failed=",".join(failed))
    except TaskFileError as e:
        row.update(outcome="invalid", error=_relative(str(e), job))
    except Exception as e:  # contained: the point is recorded, the sweep goes on
        row.update(outcome="error", error=_relative(f"{type(e).__name__}: {e}", job))
    return row


def _relative(message: str, job: PointJob) -> str:
    """The message with the point's file as ``points/<hash>.yaml`` (the sweep folder's own
    path is no part of the table)."""
    return message.replace(job.task, f"points/{Path(job.task).name}")
