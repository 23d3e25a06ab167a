"""The ``hybridtask`` command line: parse arguments, call the library, render results.

Exit codes: 0 ok, 1 the task is well-formed but a check fails, 2 the input is invalid.
Only this module prints; progress and errors go to stderr so stdout stays clean for --json.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, TypeVar

import numpy as np
import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from hybridtask import __version__
from hybridtask.errors import HybridTaskError, TaskFileError
from hybridtask.validate_task import ValidationReport, validate_task

__all__ = ["app", "main"]

app = typer.Typer(
    name="hybridtask",
    help="Hybrid force/motion tasks for robots in contact with a dynamic environment "
    "(De Luca & Manes, 1994).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
T = TypeVar("T")


def _out() -> Console:
    return Console(highlight=False, soft_wrap=False, width=max(100, Console().width))


def _err() -> Console:
    return Console(stderr=True, highlight=False)


def _run(fn: Callable[[], T]) -> T:
    """Call ``fn``; a hybridtask error becomes a one-line message and exit 2 (or 1)."""
    try:
        return fn()
    except TaskFileError as e:
        _err().print(f"[bold red]error:[/] {e}", markup=True, soft_wrap=True)
        raise typer.Exit(2) from None
    except HybridTaskError as e:
        _err().print(f"[bold red]failed:[/] {e}", markup=True, soft_wrap=True)
        raise typer.Exit(1) from None
    except Exception as e:  # a bug of ours: say so, no traceback unless asked for
        if os.environ.get("HYBRIDTASK_DEBUG"):
            raise
        _err().print(f"[bold red]internal error:[/] {type(e).__name__}: {e} (set "
                     "HYBRIDTASK_DEBUG=1 for the traceback and please report it)", soft_wrap=True)
        raise typer.Exit(3) from None


def _version(value: bool) -> None:
    if value:
        print(f"hybridtask {__version__}")
        raise typer.Exit(0)


@app.callback()
def _main(
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                          help="Print the version and exit.")] = False,
) -> None:
    """Hybrid force/motion tasks for robots in contact with a dynamic environment."""


def _fmt(x: float) -> str:
    return f"{x:.4g}" if np.isfinite(x) else str(x)


def _matrix(title: str, M: np.ndarray, names: tuple[str, ...]) -> Table:
    table = Table(title=title, title_justify="left", show_edge=False, pad_edge=False)
    table.add_column("")
    for name in names:
        table.add_column(name, justify="right")
    for label, row in zip(("vx", "vy", "vz", "wx", "wy", "wz") if title.startswith("T")
                          else ("fx", "fy", "fz", "mx", "my", "mz"), M, strict=True):
        table.add_row(label, *[f"{v:+.4f}" for v in row])
    return table


def render_checks(console: Console, checks: list) -> None:
    """A table of every check: value, bound, tolerance, worst time, pass/fail."""
    table = Table(title="checks", title_justify="left")
    for col, justify in (("check", "left"), ("worst", "right"), ("bound", "center"),
                         ("tolerance", "right"), ("at t [s]", "right"), ("", "center"),
                         ("detail", "left")):
        table.add_column(col, justify=justify)  # type: ignore[arg-type]
    for c in checks:
        table.add_row(c.name, _fmt(c.value), "≤" if c.bound == "max" else "≥",
                      _fmt(c.tolerance), "" if c.time is None else f"{c.time:.3f}",
                      "[green]pass[/]" if c.passed else "[bold red]FAIL[/]", c.detail)
    console.print(table)


def render_validation(report: ValidationReport) -> None:
    """The human summary of ``validate``."""
    out = _out()
    modes = ", ".join(f"{k}: {v}" for k, v in report.modes.items()) or "none (d = 0)"
    out.print(f"[bold]{report.task}[/]  ({report.path})")
    out.print(f"n = {report.n}  k = {report.k}  d = {report.d}  e = {report.e}  "
              f"h = rank[J T] = {report.h}  independent DOF n+e-h = {report.independent_dof}")
    out.print(f"coordinates: {', '.join(report.coordinates)}   dynamic modes: {modes}")
    out.print(escape(f"forces: active [{', '.join(report.active)}]  reaction "
                     f"[{', '.join(report.reaction)}]"))
    out.print(f"duration {report.duration:g} s at {report.rate:g} Hz ({report.samples} samples)")
    out.print(f"q0 = {np.array2string(report.q0, precision=4, separator=', ')} "
              f"(IK residual {report.ik_residual:.2e})")
    out.print(f"σ(J) = {np.array2string(report.singular_values_J, precision=4, separator=', ')}"
              f"   σ_min(JᵀY_R) = {_fmt(report.sigma_min_JtYR)}   cond(Q) = "
              f"{_fmt(report.cond_Q)}")
    out.print(_matrix("T(s0)", report.T, report.coordinates))
    if report.Y_R.size:
        out.print(_matrix("Y_R(s0)", report.Y_R, report.reaction))
    if report.Y_A.size:
        out.print(_matrix("Y_A(s0)", report.Y_A, report.active))
    render_checks(out, report.checks)
    verdict = "[green]valid[/]" if report.passed else "[bold red]checks failed[/]"
    out.print(f"{verdict} in {report.elapsed:.2f} s")


@app.command()
def validate(
    file: Annotated[Path, typer.Argument(help="The task file (YAML).")],
    json_out: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """Check a task file: well-formed, consistent, reachable, free of jamming."""
    report = _run(lambda: validate_task(file))
    if json_out:
        print(json.dumps(report.to_dict(), indent=2, allow_nan=False))
    else:
        render_validation(report)
    raise typer.Exit(0 if report.passed else 1)


def main() -> None:
    """Console-script entry point."""
    try:
        app()
    except KeyboardInterrupt:
        sys.exit(130)
