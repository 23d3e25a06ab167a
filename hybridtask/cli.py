"""The ``hybridtask`` command line: parse arguments, call the library, render results.

Exit codes: 0 ok, 1 the task is well-formed but a check fails, 2 the input is invalid.
Only this module prints; progress and errors go to stderr so stdout stays clean for --json.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, TypeVar

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from hybridtask.errors import HybridTaskError, TaskFileError
from hybridtask.limits import MAX_STEPS
from hybridtask.outputs import interrupt

if TYPE_CHECKING:
    import numpy as np

    from hybridtask.commands.compile import CompileResult
    from hybridtask.commands.validate import ValidationReport

# The library (numpy, CasADi, Pinocchio, OSQP, SciPy, mcap) is imported inside the commands
# that use it, so that --help and --version answer without loading it.

__all__ = ["app", "main"]

app = typer.Typer(
    name="hybridtask",
    help="Hybrid force/motion tasks for robots in contact with a dynamic environment "
    "(De Luca & Manes, 1994).",
    no_args_is_help=True,
    add_completion=False,  # its options are the callback's own (False defaults, below)
    context_settings={"help_option_names": ["-h", "--help"]},
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)
T = TypeVar("T")


def _out() -> Console:
    return Console(highlight=False, soft_wrap=False, width=max(100, Console().width))


def _err() -> Console:
    return Console(stderr=True, highlight=False)


# Control characters (C0, DEL, C1) and invisible format characters (bidirectional overrides,
# zero-width joiners) from the input are shown escaped, never sent to the terminal.
_UNPRINTABLE = {c: f"\\x{c:02x}" for c in (*range(0x20), *range(0x7F, 0xA0)) if c != 0x0A}
_UNPRINTABLE.update({c: f"\\u{c:04x}" for c in (0x200B, 0x200C, 0x200D, 0x200E, 0x200F,
                                                 *range(0x202A, 0x202F), *range(0x2066, 0x206A),
                                                 0xFEFF)})


def _text(value: object) -> str:
    """``value`` as text safe for the terminal: control characters escaped, no markup."""
    return escape(str(value).translate(_UNPRINTABLE))


_KINDS = {2: "invalid input", 1: "failed", 3: "internal error"}


def _error_dict(code: int, e: BaseException | str) -> dict[str, dict[str, object]]:
    """The ``{"error": ...}`` object that ``--json`` prints when a command cannot finish."""
    location = e.location if isinstance(e, TaskFileError) else None
    reason = e.reason if isinstance(e, TaskFileError) else str(e)
    if isinstance(e, Exception) and code == 3:
        reason = f"{type(e).__name__}: {e}"
    return {"error": {
        "kind": _KINDS.get(code, "interrupted"), "exit_code": code,
        "message": str(e) if isinstance(e, HybridTaskError) else reason,
        "file": None if location is None else location.file,
        "line": None if location is None else location.line,
        "column": None if location is None else location.column,
        "field": None if location is None or not location.path else location.path,
        "reason": reason,
    }}


def _fail(code: int, e: BaseException | str, json_out: bool) -> typer.Exit:
    """Report an error (stderr, and stdout as JSON with ``--json``); the exit to raise."""
    label = {2: "error", 1: "failed"}.get(code, "internal error")
    error = _error_dict(code, e)
    hint = (" (set HYBRIDTASK_DEBUG=1 for the traceback and please report it)" if code == 3
            else "")
    _err().print(f"[bold red]{label}:[/] {_text(error['error']['message'])}{hint}",
                 soft_wrap=True)
    if json_out:
        print(json.dumps(error, indent=2, allow_nan=False, default=str))
    return typer.Exit(code)


def _run(fn: Callable[[], T], json_out: bool = False) -> T:
    """Call ``fn``; a hybridtask error becomes a one-line message and exit 2 (or 1)."""
    try:
        return fn()
    except TaskFileError as e:
        raise _fail(2, e, json_out) from None
    except HybridTaskError as e:
        raise _fail(1, e, json_out) from None
    except Exception as e:  # a bug of ours: say so, no traceback unless asked for
        if os.environ.get("HYBRIDTASK_DEBUG"):
            raise
        raise _fail(3, e, json_out) from None


def _version(value: bool) -> None:
    if value:
        from hybridtask import __version__

        print(f"hybridtask {__version__}")
        raise typer.Exit(0)


def _completion(install: bool) -> Callable[[typer.Context, typer.CallbackParam, bool], None]:
    """The callback of --install-completion (or --show-completion): typer's own."""
    def callback(ctx: typer.Context, param: typer.CallbackParam, value: bool) -> None:
        if value:
            from typer.completion import install_callback, show_callback

            (install_callback if install else show_callback)(ctx, param, value)
    return callback


def _help(ctx: typer.Context, value: bool) -> None:
    if value:
        print(ctx.get_help())
        raise typer.Exit(0)


# The group's own --help and completion options have the default False: typer's built-in
# ones default to None, which it coerces through pydantic (0.1 s of imports) before every
# subcommand, --help included.
@app.callback(add_help_option=False)
def _main(
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                          help="Print the version and exit.")] = False,
    _help_flag: Annotated[bool, typer.Option("--help", "-h", callback=_help, is_eager=True,
                                             help="Show this message and exit.")] = False,
    _install: Annotated[bool, typer.Option(
        "--install-completion", callback=_completion(install=True), is_eager=True,
        help="Install completion for the current shell.")] = False,
    _show: Annotated[bool, typer.Option(
        "--show-completion", callback=_completion(install=False), is_eager=True,
        help="Show completion for the current shell, to copy it or customize the "
        "installation.")] = False,
) -> None:
    """Hybrid force/motion tasks for robots in contact with a dynamic environment."""


def _fmt(x: float) -> str:
    return f"{x:.4g}" if math.isfinite(x) else str(x)


def _matrix(title: str, M: np.ndarray, names: tuple[str, ...]) -> Table:
    table = Table(title=title, title_justify="left", show_edge=False, pad_edge=False)
    table.add_column("")
    for name in names:
        table.add_column(name, justify="right")
    for label, row in zip(("vx", "vy", "vz", "wx", "wy", "wz") if title.startswith("T")
                          else ("fx", "fy", "fz", "mx", "my", "mz"), M, strict=True):
        table.add_row(label, *[f"{v:+.4f}" for v in row])
    return table


def render_checks(console: Console, checks: Sequence[Any]) -> None:
    """A table of every check: value, bound, tolerance, worst time, pass/fail."""
    from hybridtask.run.checks import BOUND_SYMBOLS

    table = Table(title="checks", title_justify="left")
    for col, justify in (("check", "left"), ("worst", "right"), ("bound", "center"),
                         ("tolerance", "right"), ("at t [s]", "right"), ("", "center"),
                         ("detail", "left")):
        table.add_column(col, justify=justify)  # type: ignore[arg-type]
    for c in checks:
        table.add_row(c.name, _fmt(c.value), BOUND_SYMBOLS[c.bound],
                      _fmt(c.tolerance), "" if c.time is None else f"{c.time:.3f}",
                      "[green]pass[/]" if c.passed else "[bold red]FAIL[/]", _text(c.detail))
    console.print(table)


def render_validation(report: ValidationReport) -> None:
    """The human summary of ``validate``."""
    import numpy as np

    out = _out()
    modes = ", ".join(f"{k}: {v}" for k, v in report.modes.items()) or "none (d = 0)"
    out.print(f"[bold]{_text(report.task)}[/]  ({_text(report.path)})")
    out.print(f"n = {report.n}  k = {report.k}  d = {report.d}  e = {report.e}  "
              f"h = rank[J T] = {report.h}  independent DOF n+e-h = {report.independent_dof}")
    out.print(f"coordinates: {', '.join(report.coordinates)}   dynamic modes: {modes}")
    out.print(_text(f"forces: active [{', '.join(report.active)}]  reaction "
                     f"[{', '.join(report.reaction)}]"))
    out.print(f"duration {report.duration:g} s at {report.rate:g} Hz ({report.samples} samples); "
              f"the robot's path by compile's loop at {report.path_rate:g} Hz")
    out.print(f"q0 = {np.array2string(report.q0, precision=4, separator=', ')} "
              f"(IK residual {report.ik_residual:.2e})")
    if not report.ik.converged or report.ik.start != "seed":
        out.print(_text(f"IK: {report.ik.summary()}"))
    out.print(f"σ(J) = {np.array2string(report.singular_values_J, precision=4, separator=', ')}"
              f"   σ_min(JᵀY_R) = {_fmt(report.sigma_min_JtYR)}   cond(Q) = "
              f"{_fmt(report.cond_Q)}")
    if report.T.size:
        out.print(_matrix("T(s0)", report.T, report.coordinates))
    else:
        out.print("T(s0): empty (e = 0)")
    if report.Y_R.size:
        out.print(_matrix("Y_R(s0)", report.Y_R, report.reaction))
    if report.Y_A.size:
        out.print(_matrix("Y_A(s0)", report.Y_A, report.active))
    render_checks(out, report.checks)
    verdict = "[green]valid[/]" if report.passed else "[bold red]checks failed[/]"
    out.print(f"{verdict} in {report.elapsed:.2f} s")


_MAX_STEPS_HELP = ("The most integration steps (samples × substeps) a run may take; a longer "
                   "run is refused before it starts.")
_PROFILE_HELP = ("The MCAP log's profile: foxglove (protobuf, Foxglove's schemas) or ros2 "
                 "(CDR, standard ROS 2 messages, for ros2 bag play).")
_START_HELP = ("The log time of t = 0: an ISO 8601 time (UTC without an offset), e.g. "
               "2024-05-01T12:00:00Z, or now (default: 0, the same input gives the same "
               "bytes).")
_FORCE_HELP = ("Replace an existing output that hybridtask did not write (never an input of "
               "the run, never a device or folder).")

# The options several commands share, with their metavars.
TaskFile = Annotated[Path, typer.Argument(metavar="FILE", help="The task file (YAML).")]
MaxSteps = Annotated[int, typer.Option("--max-steps", metavar="N", help=_MAX_STEPS_HELP)]
Force = Annotated[bool, typer.Option("--force", help=_FORCE_HELP)]
LogProfile = Annotated[str, typer.Option("--profile", metavar="foxglove|ros2",
                                        help=_PROFILE_HELP)]
StartTime = Annotated[str | None, typer.Option("--start-time", metavar="ISO8601|now",
                                               help=_START_HELP)]


@app.command()
def validate(
    file: TaskFile,
    max_steps: MaxSteps = MAX_STEPS,
    path_rate: Annotated[float | None, typer.Option(
        "--path-rate", metavar="HZ", help="Rate [Hz] of the robot's path check by compile's "
        "loop (default: the task's rate, coarser beyond 20,001 samples).")] = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """Check a task file: well-formed, consistent, reachable, free of jamming, and within the
    robot's limits along compile's own path."""
    from hybridtask.commands.validate import validate_task

    report = _run(lambda: validate_task(file, max_steps=max_steps, path_rate=path_rate),
                  json_out)
    if json_out:
        print(json.dumps(report.to_dict(), indent=2, allow_nan=False))
    else:
        render_validation(report)
    raise typer.Exit(0 if report.passed else 1)


class _Progress:
    """A rich progress bar on stderr (stdout stays clean for --json): what runs before the
    first sample (e.g. "compiling with gcc"), then the samples done."""

    def __init__(self, description: str, enabled: bool, samples: str | None = None,
                 unit: str = "samples", every: int = 50) -> None:
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        self.enabled = enabled
        self._samples = samples or description
        self._unit, self._every = unit, every
        self._started = False
        self._bar = Progress(TextColumn("{task.description}"), BarColumn(),
                             TextColumn("{task.fields[count]}"), TimeRemainingColumn(),
                             console=_err(), transient=True, disable=not enabled)
        self._task = self._bar.add_task(description, total=None, count="")

    def __enter__(self) -> _Progress:
        self._bar.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self._bar.__exit__(None, None, None)

    def phase(self, name: str) -> None:
        """Show the phase before the samples start."""
        if not self._started:
            self._bar.update(self._task, description=name)

    def __call__(self, done: int, total: int) -> None:
        if not self._started or done % self._every == 0 or done == total:
            self._started = True
            self._bar.update(self._task, description=self._samples, completed=done,
                             total=total, count=f"{done}/{total} {self._unit}")


def render_compile(result: CompileResult) -> None:
    """The human summary of ``compile``."""
    out = _out()
    out.print(f"[bold]{result.task}[/]: {result.samples} samples, {result.duration:g} s at "
              f"{result.rate:g} Hz, compiled in {result.elapsed:.2f} s "
              f"({result.samples / max(result.elapsed, 1e-9):.0f} samples/s)")
    if result.output:
        out.print(f"torques, states, wrenches and checks written to {_text(result.output)}")
    table = Table(title="peak torques", title_justify="left")
    for col in ("joint", "peak |u| [N·m]", "at t [s]", "limit [N·m]", "of limit"):
        table.add_column(col, justify="left" if col == "joint" else "right")
    for name, peak, t, lim in zip(result.joint_names, result.peak_torque,
                                  result.peak_torque_time, result.effort_limit, strict=True):
        ratio = peak / lim
        style = "bold red" if ratio > 1 else ""
        table.add_row(name, f"{peak:.3f}", f"{t:.3f}", f"{lim:g}",
                      f"[{style}]{100 * ratio:.1f} %[/]" if style else f"{100 * ratio:.1f} %")
    out.print(table)
    render_checks(out, result.checks)
    out.print("[green]all checks pass[/]" if result.passed else "[bold red]checks failed[/]")


@app.command(name="compile")
def compile_cmd(
    file: TaskFile,
    output: Annotated[Path | None, typer.Option(
        "-o", "--output", metavar="OUT.mcap", help="The MCAP file to write (default: the task "
        "file with .mcap instead of .yaml).")] = None,
    rate: Annotated[float | None, typer.Option(
        "--rate", metavar="HZ", help="Sample rate [Hz] (default: the task's).")] = None,
    force: Force = False,
    max_steps: MaxSteps = MAX_STEPS,
    profile: LogProfile = "foxglove",
    start_time: StartTime = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """Compile a task into joint torques by hybrid inverse dynamics; write them to MCAP.

    /dev/null as the output writes no file.
    """
    from hybridtask.commands.compile import compile_task
    from hybridtask.model.robot_terms import build_phases

    out = output if output is not None else file.with_suffix(".mcap")
    with (_Progress("building the model", enabled=not json_out, samples="compiling samples")
          as progress,
          build_phases(progress.phase)):
        result = _run(lambda: compile_task(file, out, rate=rate, force=force,
                                           max_steps=max_steps, progress=progress,
                                           log_profile=profile, start_time=start_time), json_out)
    if json_out:
        print(json.dumps(result.to_dict(), indent=2, allow_nan=False))
    else:
        render_compile(result)
    raise typer.Exit(0 if result.passed else 1)


@app.command()
def export(
    log: Annotated[Path, typer.Argument(metavar="LOG.mcap", help="A log written by "
                                        "hybridtask compile.")],
    fmt: Annotated[str, typer.Option("--format", metavar="npz|csv|parquet",
                                     help="The file format.")] = "npz",
    output: Annotated[Path | None, typer.Option(
        "-o", "--output", metavar="OUT", help="The file to write (default: the log with the "
        "format's extension).")] = None,
    force: Force = False,
    json_out: Annotated[bool, typer.Option("--json", help="Print the columns as JSON.")] = False,
) -> None:
    """Export a log's samples (t, q, q̇, q̈, u, s, ṡ, s̈, λ, F, checks) as columns named with
    their units."""
    from hybridtask.commands.export import export_log

    target = output if output is not None else log.with_suffix(f".{fmt}")
    trajectory = _run(lambda: export_log(log, target, fmt, force=force), json_out)
    columns = list(trajectory.columns())
    if json_out:
        print(json.dumps({"output": str(target), "samples": len(trajectory),
                          "columns": columns}, indent=2))
    else:
        _out().print(f"{len(trajectory)} samples × {len(columns)} columns written to "
                     f"{_text(target)}")


@app.command()
def schema(
    path: Annotated[bool, typer.Option("--path", help="Print the installed file's path, for "
                                       "an editor's yaml-language-server modeline.")] = False,
) -> None:
    """Print the task-file JSON Schema (or, with --path, where it is installed)."""
    from importlib import resources

    from hybridtask.taskfile.schema import SCHEMA_RESOURCE

    resource = resources.files("hybridtask").joinpath("data", SCHEMA_RESOURCE)
    if path:
        print(resource)
    else:
        sys.stdout.write(resource.read_text(encoding="utf-8"))


@app.command()
def inspect(
    file: Annotated[Path, typer.Argument(
        metavar="LOG.mcap", help="An MCAP file written by hybridtask.")],
    json_out: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
) -> None:
    """Summarize an MCAP log: topics, samples, attachments, checks (CRCs validated)."""
    from hybridtask.log import summarize_log

    summary = _run(lambda: summarize_log(file), json_out)
    if json_out:
        print(json.dumps(summary, indent=2, allow_nan=False, default=str))
        return
    out = _out()
    out.print(f"[bold]{_text(file)}[/]  ({_text(summary.get('library', ''))})")
    out.print(f"duration {summary.get('duration', 0):.3f} s")
    table = Table(title="topics", title_justify="left")
    table.add_column("topic")
    table.add_column("messages", justify="right")
    table.add_column("schema")
    for topic, info in summary.get("topics", {}).items():
        table.add_row(_text(topic), _text(info.get("messages", "")),
                      _text(info.get("schema", "")))
    out.print(table)
    attachments = summary.get("attachments", {})
    if attachments:
        out.print("attachments: " + ", ".join(_text(a) for a in attachments))
    checks = summary.get("checks", {})
    if checks:
        failed = [_text(k) for k, v in checks.items() if v != "pass"]
        out.print("checks: " + ("[green]all pass[/]" if not failed else
                                "[bold red]failed: " + ", ".join(failed) + "[/]"))



@app.command()
def layout(
    file: TaskFile,
    output: Annotated[Path | None, typer.Option(
        "-o", "--output", metavar="OUT.json", help="The layout file to write (default: the "
        "task file with .layout.json instead of .yaml).")] = None,
    force: Force = False,
) -> None:
    """Write a Foxglove layout for the task's logs: 3D scene (URDF, /scene), s, λ and u
    plots, checks table. Import it in Foxglove (Layouts > Import from file)."""
    from hybridtask.commands.layout import write_layout

    out = output if output is not None else file.with_suffix(".layout.json")
    written = _run(lambda: write_layout(file, out, force=force))
    if written is not None:
        _out().print(f"Foxglove layout written to {_text(written)}")

def _assignments(items: list[str], option: str, json_out: bool) -> dict[str, float]:
    """``K=V`` strings into a mapping; a malformed one is an input error (exit 2)."""
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            if not sep or not name.strip():
                raise ValueError
            out[name.strip()] = float(value)
        except ValueError:
            error = TaskFileError(None, f"{option} {item}: expected NAME=NUMBER, e.g. m_c=1.2")
            raise _fail(2, error, json_out) from None
    return out



@app.command()
def simulate(
    file: TaskFile,
    torques: Annotated[Path | None, typer.Option(
        "--torques", metavar="LOG.mcap", help="Compiled MCAP whose torques the feedforward "
        "controller applies (default: compile on the fly).")] = None,
    allow_other_task: Annotated[bool, typer.Option(
        "--allow-other-task", help="Apply --torques compiled from another task file (its "
        "input_sha256 differs from this task's): robustness studies.")] = False,
    controller: Annotated[str | None, typer.Option(
        "--controller", metavar="feedforward|hybrid", help="The controller (default: the "
        "task's simulate.controller, else feedforward).")] = None,
    set_: Annotated[list[str] | None, typer.Option(
        "--set", metavar="NAME=VALUE", help="Plant parameter = VALUE (repeatable; with the "
        "task's simulate.set).")] = None,
    scale: Annotated[list[str] | None, typer.Option(
        "--scale", metavar="NAME=FACTOR", help="Plant parameter × FACTOR (repeatable; with the "
        "task's simulate.scale).")] = None,
    damping_scale: Annotated[float | None, typer.Option(
        "--damping-scale", metavar="FACTOR", help="Plant joint damping = nominal × FACTOR "
        "(default: the task's, else 1).")] = None,
    duration: Annotated[float | None, typer.Option(
        "--duration", metavar="SECONDS", help="Simulated time [s] (default: the task's).")
                        ] = None,
    substeps: Annotated[int | None, typer.Option(
        "--substeps", metavar="N", help="RK4 steps per control period (default: the task's, "
        "else 5).")] = None,
    no_drift_control: Annotated[bool, typer.Option(
        "--no-drift-control", help="Do not restore the coupling after each step.")] = False,
    output: Annotated[Path | None, typer.Option(
        "-o", "--output", metavar="DIR", help="Report folder (default: <task name>-simulation/ "
        "beside the task; /dev/null: none).")] = None,
    force: Force = False,
    max_steps: MaxSteps = MAX_STEPS,
    profile: LogProfile = "foxglove",
    start_time: StartTime = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
) -> None:
    """Simulate the coupled system under a controller; write a report, a summary and MCAP."""
    from hybridtask.commands.report import plan_report, summary_of, write_report
    from hybridtask.commands.simulate import SimulationOptions, simulate_task
    from hybridtask.model.robot_terms import build_phases
    from hybridtask.taskfile import load_task

    options = SimulationOptions(
        controller=controller, torques=torques, allow_other_task=allow_other_task,
        set=_assignments(set_ or [], "--set", json_out),
        scale=_assignments(scale or [], "--scale", json_out), robot_damping_scale=damping_scale,
        substeps=substeps, drift_control=not no_drift_control, duration=duration,
        max_steps=max_steps, log_profile=profile, start_time=start_time)
    task = _run(lambda: load_task(file), json_out)
    folder = output if output is not None else file.parent / f"{file.stem}-simulation"
    inputs = (*task.input_files, *(() if torques is None else (torques,)))
    plan = _run(lambda: plan_report(folder, inputs, force=force), json_out)
    log = None if plan is None else folder / "simulation.mcap"
    created = not folder.exists()
    try:
        with (_Progress("building the model", enabled=not json_out, samples="simulating")
              as progress,
              build_phases(progress.phase)):
            result = _run(lambda: simulate_task(task, options, progress=progress, log=log,
                                                force=force), json_out)
        paths = {} if plan is None else _run(lambda: write_report(result, plan), json_out)
    except BaseException:
        if created:
            _remove_if_empty(folder)
        raise
    summary = summary_of(result)
    outputs = {name: str(path) for name, path in paths.items()}
    if log is not None:
        outputs["simulation.mcap"] = str(log)
    summary["outputs"] = outputs
    if json_out:
        print(json.dumps(summary, indent=2, allow_nan=False))
    else:
        out = _out()
        out.print(f"[bold]{result.task}[/]: {result.controller} controller, {len(result.t)} "
                  f"samples, {result.elapsed:.2f} s "
                  f"({len(result.t) * result.substeps / max(result.elapsed, 1e-9):.0f} "
                  "RK4 steps/s)")
        table = Table(title="tracking", title_justify="left")
        for col in ("coordinate / force", "unit", "max |error|", "RMS error"):
            table.add_column(col, justify="right" if "error" in col else "left")
        units = result.tracking_units()
        for name, v in result.tracking().items():
            table.add_row(name, units[name], f"{v['max']:.4g}", f"{v['rms']:.4g}")
        out.print(table)
        render_checks(out, result.checks)
        if "report.html" in paths:
            out.print(f"report: {_text(paths['report.html'])}")
        out.print("[green]all checks pass[/]" if result.passed else "[bold red]checks failed[/]")
    raise typer.Exit(0 if result.passed else 1)


@app.command()
def sweep(
    file: Annotated[Path, typer.Argument(help="The sweep file (YAML).")],
    output: Annotated[Path, typer.Option("-o", "--output", help="The results folder: "
                                         "results.parquet, results.csv, report.html, "
                                         "points.jsonl, points/.")],
    jobs: Annotated[int | None, typer.Option("--jobs", "-j", help="Local worker processes "
                                             "(default: every core; 1: in this process).")
                    ] = None,
    scheduler: Annotated[str | None, typer.Option(
        "--scheduler", help="Run on the Dask distributed cluster at this address "
        "(pip install \"hybridtask[cluster]\").")] = None,
    keep_logs: Annotated[bool, typer.Option("--keep-logs", help="Write each point's MCAP log "
                                            "to logs/<hash>.mcap.")] = False,
    force: Annotated[bool, typer.Option("--force", help=_FORCE_HELP)] = False,
    json_out: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
) -> None:
    """Run a design study: a task varied along axes, one validate, compile or simulate per
    point; a table and a report. A rerun skips the points already done.

    Exit 0 when every point ran to its checks (failed checks are the study's data), 1 when
    the table holds points that are invalid or raised (their rows have the error, no
    figures), 2 when the sweep file or an option is invalid (nothing ran)."""
    from hybridtask.study import run_sweep

    if jobs is not None and jobs < 1:
        raise _fail(2, TaskFileError(None, f"--jobs must be at least 1, got {jobs}"), json_out)
    finished = [0, 0]  # points in points.jsonl, of all

    try:
        with _Progress("sweeping", enabled=not json_out, unit="points", every=1) as bar:
            def progress(done: int, total: int) -> None:
                finished[:] = done, total
                bar(done, total)

            result = _run(lambda: run_sweep(file, output, jobs=jobs, scheduler=scheduler,
                                            force=force, keep_logs=keep_logs,
                                            progress=progress), json_out)
    except KeyboardInterrupt:
        if finished[1]:
            _err().print(f"{finished[0]} of {finished[1]} points are kept in "
                         f"{_text(output / 'points.jsonl')}: the same command resumes the "
                         "sweep", soft_wrap=True)
        raise
    counts = result.counts()
    code = 1 if counts["invalid"] or counts["error"] else 0
    if json_out:
        print(json.dumps({"sweep": result.spec.name, "points": len(result.points),
                          "ran": result.ran, "outcomes": counts, "exit_code": code,
                          "folder": str(result.folder)}, indent=2))
    else:
        out = _out()
        out.print(f"[bold]{_text(result.spec.name)}[/]: {len(result.points)} points "
                  f"({result.ran} run now): "
                  + ", ".join(f"{_text(k)} {v}" for k, v in counts.items()))
        out.print(f"table: {_text(result.folder / 'results.parquet')} (and .csv); report: "
                  f"{_text(result.folder / 'report.html')}")
        if code:
            out.print(f"[bold red]{counts['invalid'] + counts['error']} points did not run "
                      "to their checks[/] (invalid or error: see the table's error column)")
    raise typer.Exit(code)


def _remove_if_empty(folder: Path) -> None:
    """Remove a folder this run created, if nothing was written into it."""
    with contextlib.suppress(OSError):
        folder.rmdir()


_SIGNALS: dict[int, str] = {signal.SIGINT: "SIGINT", signal.SIGTERM: "SIGTERM",
                            signal.SIGHUP: "SIGHUP"}
_received: list[int] = []


def _interrupt(signum: int, _frame: object) -> None:
    """SIGINT, SIGTERM and SIGHUP unwind like Ctrl-C, so every temporary file is removed."""
    _received.append(signum)
    interrupt()  # now, or where the output allows it (outputs.signals_deferred)


# click's UsageError, whether typer vendors click or depends on it: BadParameter's base.
_UsageError: type[Exception] = next(c for c in typer.BadParameter.__mro__
                                    if c.__name__ == "UsageError")


def main() -> None:
    """Console-script entry point: exit 130 on Ctrl-C (128 + N on signal N), 2 on bad usage."""
    for sig in _SIGNALS:
        signal.signal(sig, _interrupt)
    json_out = "--json" in sys.argv[1:]
    if "_HYBRIDTASK_COMPLETE" in os.environ:  # the shell asks for completions
        from typer.completion import completion_init

        completion_init()
    try:
        code = app(standalone_mode=False)
    except _UsageError as e:  # bad options: the same message as click's
        if json_out:
            print(json.dumps(_error_dict(2, e.format_message()), indent=2))  # type: ignore[attr-defined]
        e.show()  # type: ignore[attr-defined]
        code = 2
    except (typer.Abort, KeyboardInterrupt):
        code = 130
    if _received or code == 130:
        signum = _received[0] if _received else int(signal.SIGINT)
        name = _SIGNALS.get(signum, str(signum))
        _err().print(f"[bold red]interrupted[/] ({name}): no partial output is left")
        if json_out:
            print(json.dumps(_error_dict(128 + signum, f"interrupted by {name}"), indent=2))
        code = 128 + signum
    sys.exit(code if isinstance(code, int) else 0)
