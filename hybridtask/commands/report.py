"""The simulation report: PNG figures, a self-contained HTML page and a JSON summary
(docs/model.md#the-two-loops-compile-and-simulate).

Each figure is built by a function of :data:`PLOTS`: a matplotlib figure and its caption
(:class:`ReportFigure`), or None when it would have nothing to show (no motion-driven
coordinate, no force-driven component). Every axis carries its unit; limits and tolerances
are drawn where they fall on the axes, else the panel says they are off scale. The figures
are drawn with matplotlib's Agg backend (no display needed), saved as PNG and embedded in
``report.html`` as base64 data, so the page opens from disk with no network.
``summary.json`` follows ``schemas/summary.schema.json``.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no display needed, whoever imports pyplot next
import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from hybridtask import __version__
from hybridtask.commands.simulate import SimulationResult
from hybridtask.errors import TaskFileError
from hybridtask.outputs import (
    GENERATOR,
    Output,
    atomic_write_bytes,
    is_devnull,
    make_folder,
    plan_output,
    remove_output,
)
from hybridtask.run.checks import BOUND_SYMBOLS, CATALOGUE
from hybridtask.trajectory import effort_unit

__all__ = [
    "PLOTS",
    "PLOT_SIZE",
    "REPORT_FILES",
    "ReportFigure",
    "ReportPlan",
    "plan_report",
    "png_bytes",
    "report_figures",
    "summary_of",
    "write_report",
]

PLOT_SIZE = (1200, 700)  # [px] of every PNG (width, height)
_DPI = 100
#: a limit or tolerance within this factor of the data's largest magnitude is drawn on the
#: axes (which then reach it); farther off, the panel says where it is instead
NEAR = 5.0
#: the same on a logarithmic axis, whose decades show far apart values together
NEAR_LOG = 1e8
BOUND_GID = "bound"  # the gid of a limit or tolerance line (the others are data)


@dataclass(frozen=True)
class ReportFigure:
    """A figure of the report: its file's name, the matplotlib figure and its caption."""

    name: str
    figure: Figure
    caption: str  # a sentence saying what is shown


def _figure(rows: int) -> tuple[Figure, list[Axes]]:
    """A figure of ``rows`` panels over a shared time axis (not pyplot's: nothing global
    keeps it alive)."""
    fig = Figure(figsize=(PLOT_SIZE[0] / _DPI, PLOT_SIZE[1] / _DPI), dpi=_DPI)
    FigureCanvasAgg(fig)  # laid out and drawn by Agg
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)
    return fig, list(axes[:, 0])


def _finish(fig: Figure, axes: list[Axes], title: str) -> Figure:
    """Grid, title and time axis of every figure."""
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
    axes[0].set_title(title)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    return fig


def _note(ax: Axes, text: str) -> None:
    """A remark on a panel, right-aligned above it (clear of the data)."""
    shown = ax.get_title(loc="right")
    ax.set_title(f"{shown}; {text}" if shown else text, loc="right", fontsize=7)


def _bounds(ax: Axes, values: np.ndarray, level: float, what: str, unit: str, *,
            symmetric: bool, log: bool = False) -> None:
    """A limit or tolerance ``level`` as dotted lines (± when ``symmetric``) where it falls
    on the axes, which reach it when it is within :data:`NEAR` (:data:`NEAR_LOG` on a
    logarithmic axis) of the data; else the panel says it is off scale."""
    shown = f"{what} {'±' if symmetric else ''}{level:.3g} {unit}".rstrip()
    if not math.isfinite(level):
        _note(ax, f"no {what}")
        return
    finite = np.abs(values[np.isfinite(values)])
    peak = float(np.max(finite)) if finite.size else 0.0
    if log:
        positive = finite[finite > 0]
        low = float(np.min(positive)) if positive.size else level
        high = float(np.max(positive)) if positive.size else level
        near = level > 0 and low / NEAR_LOG <= level <= high * NEAR_LOG
    else:
        near = peak == 0.0 or abs(level) <= NEAR * peak
    if not near:
        factor = abs(level) / peak if peak > 0 else math.inf
        _note(ax, f"{shown}: off scale ({factor:.2g}× the largest value)")
        return
    for y in ((level, -level) if symmetric else (level,)):
        ax.axhline(y, color="r", lw=0.8, ls=":", gid=BOUND_GID)
    if log:
        ax.set_ylim(min(low, level) / 3, max(high, level) * 3)
    else:
        reach = 1.15 * max(peak, abs(level))
        ax.set_ylim(-reach if symmetric or level < 0 or np.any(values < 0) else 0, reach)
    _note(ax, f"dotted: {shown}")


def _by_unit(unit: str) -> str:
    """A tracking check's name suffix for a unit: rad, m, N, Nm."""
    return "Nm" if unit == "N·m" else unit


def _unit(name: str) -> str:
    """The unit of a check in brackets ([1] for a dimensionless one)."""
    return f"[{CATALOGUE[name.split('.')[0]].unit or '1'}]"


def _coordinates(r: SimulationResult) -> ReportFigure | None:
    traj = r.trajectory
    if not len(r.t) or not traj.coordinate_names:
        return None
    fig, axes = _figure(len(traj.coordinate_names))
    for j, (ax, name, unit) in enumerate(zip(axes, traj.coordinate_names,
                                             traj.coordinate_units, strict=True)):
        ax.plot(r.t, r.s[:, j], label=name, lw=1.5)
        ax.plot(r.t, r.s_des[:, j], "--", lw=1.0,
                label="desired" if r.motion_driven[j] else "nominal (force-driven)")
        ax.set_ylabel(f"{name} [{unit}]")
        ax.legend(loc="upper left", fontsize=8)
    forced = not r.motion_driven.all()
    caption = ("The environment's coordinates s (solid) and their desired values (dashed), one "
               "panel per coordinate" + (", the force-driven ones against their nominal motion"
                                         if forced else "") +
               f", under the {r.controller} controller.")
    return ReportFigure("coordinates.png", _finish(
        fig, axes, f"{r.task}: environment coordinates s and s_des ({r.controller})"), caption)


def _forces(r: SimulationResult) -> ReportFigure | None:
    traj = r.trajectory
    if not len(r.t) or not traj.force_names:
        return None
    fig, axes = _figure(len(traj.force_names))
    lam = r.lam
    for j, (ax, name, unit) in enumerate(zip(axes, traj.force_names, traj.force_units,
                                             strict=True)):
        ax.plot(r.t, lam[:, j], label=name, lw=1.5)
        if r.force_driven[j]:
            ax.plot(r.t, r.lam_des[:, j], "--", label="desired", lw=1.0)
        ax.set_ylabel(f"{name} [{unit}]")
        ax.legend(loc="upper left", fontsize=8)
    d = len(traj.active_names)
    caption = (f"The contact force components λ of the plant (solid): {d} active, then "
               f"{len(traj.reaction_names)} reaction, each against its desired value (dashed) "
               "where it is driven by force, one panel per component.")
    return ReportFigure("forces.png", _finish(
        fig, axes, "contact force components λ and λ_des (active, then reaction)"), caption)


def _errors(r: SimulationResult, of_s: bool) -> ReportFigure | None:
    """s − s_des of each motion-driven coordinate, or λ − λ_des of each force-driven
    component, each in its unit, with its tracking check's tolerance."""
    traj = r.trajectory
    names, units_ = ((traj.coordinate_names, traj.coordinate_units) if of_s
                     else (traj.force_names, traj.force_units))
    errors, unit_of = r.tracking_errors(), dict(zip(names, units_, strict=True))
    shown = [name for name in names if name in errors]
    if not len(r.t) or not shown:
        return None
    checks = {c.name: c for c in r.checks}
    fig, axes = _figure(len(shown))
    symbol = "s − s_des" if of_s else "λ − λ_des"
    for ax, name in zip(axes, shown, strict=True):
        unit, err = unit_of[name], errors[name]
        ax.plot(r.t, err, lw=1.2)
        ax.set_ylabel(f"{name} error [{unit}]")
        check = checks.get(f"sim_{'s' if of_s else 'lambda'}_tracking_{_by_unit(unit)}")
        if check is not None:
            _bounds(ax, err, check.tolerance, "tolerance", unit, symmetric=True)
    what = ("motion-driven coordinate" if of_s else
            "force-driven component of λ (the force-driven λ_A and every λ_R)")
    caption = (f"The tracking error {symbol} of each {what}, each in its own panel and unit, "
               "with the tolerance of its tracking check as dotted lines where it falls on the "
               "axes (else noted above the panel as off scale).")
    return ReportFigure(f"{'s' if of_s else 'lambda'}_errors.png", _finish(
        fig, axes, f"tracking errors {symbol} ({r.controller})"), caption)


def _s_errors(r: SimulationResult) -> ReportFigure | None:
    return _errors(r, of_s=True)


def _lambda_errors(r: SimulationResult) -> ReportFigure | None:
    return _errors(r, of_s=False)


def _torques(r: SimulationResult) -> ReportFigure | None:
    traj = r.trajectory
    if not len(r.t) or not traj.joint_names:
        return None
    fig, axes = _figure(len(traj.joint_names))
    for j, (ax, name) in enumerate(zip(axes, traj.joint_names, strict=True)):
        unit = effort_unit(traj.joint_units[j])
        lim, u = float(r.effort_limit[j]), r.u[:, j]
        ax.plot(r.t, u, lw=1.2)
        ax.set_ylabel(f"{name.replace('_joint', '')} [{unit}]", fontsize=8)
        _note(ax, f"peak |u| {float(np.max(np.abs(u))):.3g} {unit}")
        _bounds(ax, u, lim, "limit", unit, symmetric=True)
    caption = ("The joint torques u applied to the plant (forces for prismatic joints), one "
               "panel per joint, with the effort limits as dotted lines where they fall on the "
               "axes (else noted above the panel as off scale).")
    return ReportFigure("torques.png", _finish(fig, axes, f"joint torques u ({r.controller})"),
                        caption)


def _checks(r: SimulationResult) -> ReportFigure | None:
    """The per-sample checks but tracking's (the error figures show those)."""
    names = [name for name in r.trajectory.checks if "_tracking_" not in name]
    if not len(r.t) or not names:
        return None
    tolerance = {c.name: c.tolerance for c in r.checks}
    fig, axes = _figure(len(names))
    for ax, name in zip(axes, names, strict=True):
        values, log = r.trajectory.checks[name], name.endswith("_residual")
        unit = _unit(name)
        if log:
            ax.semilogy(r.t, _positive(values), lw=1.0)
        else:
            ax.plot(r.t, values, lw=1.0)
        ax.set_ylabel(f"{name} {unit}", fontsize=8)
        if name in tolerance:
            _bounds(ax, values, tolerance[name], "tolerance",
                    CATALOGUE[name.split(".")[0]].unit, symmetric=False, log=log)
    caption = ("The plant's per-sample checks over time (" + ", ".join(names) + "; residuals "
               "on a log scale), each with its tolerance as a dotted line where it falls on the "
               "axes (else noted above the panel as off scale).")
    return ReportFigure("checks.png", _finish(fig, axes, "checks over time"), caption)


def _positive(x: np.ndarray) -> np.ndarray:
    return np.maximum(np.abs(x), 1e-18)


def _energy(r: SimulationResult) -> ReportFigure | None:
    if not len(r.t):
        return None
    fig, axes = _figure(2)
    labels = ("∫uᵀq̇ (input)", "∫q̇ᵀDq̇ (robot damping)", "∫vᵀF (into environment)",
              "∫ environment dissipation")
    for j, label in enumerate(labels):
        axes[0].plot(r.t, r.energy[:, j], label=label, lw=1.2)
    axes[0].set_ylabel("work [J]")
    axes[0].legend(fontsize=8)
    axes[1].semilogy(r.t, _positive(r.energy_residual[:, 0]), label="robot balance", lw=1.0)
    axes[1].semilogy(r.t, _positive(r.energy_residual[:, 1]), label="environment balance",
                     lw=1.0)
    axes[1].set_ylabel("|residual| [J]")
    axes[1].legend(fontsize=8)
    caption = ("The work done since t = 0 by the torques, the robot's damping, the robot on "
               "the environment and the environment's dissipation (top), and the residuals of "
               "the robot's and the environment's energy balance (bottom, log scale).")
    return ReportFigure("energy.png", _finish(fig, axes, "energy flows and balance"), caption)


#: every figure the report may have, by file name, in the page's order; a builder returns
#: None when its figure would have nothing to show
PLOTS: dict[str, Callable[[SimulationResult], ReportFigure | None]] = {
    "coordinates.png": _coordinates,
    "s_errors.png": _s_errors,
    "forces.png": _forces,
    "lambda_errors.png": _lambda_errors,
    "torques.png": _torques,
    "checks.png": _checks,
    "energy.png": _energy,
}


def report_figures(r: SimulationResult) -> list[ReportFigure]:
    """The report's figures for ``r`` (those with something to show), in the page's order."""
    figures = []
    for name, build in PLOTS.items():
        figure = build(r)
        if figure is not None:
            assert figure.name == name
            figures.append(figure)
    return figures


def png_bytes(figure: Figure) -> bytes:
    """The figure as PNG, drawn by Agg (no date in its metadata: the same figure, the same
    bytes)."""
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", metadata={"Software": f"{GENERATOR} {__version__}"})
    return buffer.getvalue()


def summary_of(r: SimulationResult) -> dict[str, object]:
    """The JSON summary (``schemas/summary.schema.json``)."""
    peaks = np.max(np.abs(r.u), axis=0) if len(r.u) else np.zeros(len(r.joint_names))
    changed: dict[str, float] = {k: v for k, v in r.parameters.items()
                                 if r.nominal_parameters.get(k) != v}
    if r.robot_damping_scale != 1.0:
        changed["robot_damping_scale"] = float(r.robot_damping_scale)
    return {
        "hybridtask": __version__, "task": r.task, "controller": r.controller,
        "passed": r.passed, "duration": float(r.t[-1]) if len(r.t) else 0.0,
        "rate": r.rate, "substeps": r.substeps, "samples": len(r.t),
        "elapsed": r.elapsed, "steps_per_second": len(r.t) * r.substeps / max(r.elapsed, 1e-9),
        "perturbation": changed,
        "tracking": r.tracking(),
        "torques": [{"joint": n, "peak": float(p), "limit": float(lim),
                     "ratio": float(p / lim)}
                    for n, p, lim in zip(r.joint_names, peaks, r.effort_limit, strict=True)],
        "drift": {"max_coupling_residual": float(np.max(r.coupling)) if len(r.t) else 0.0},
        "energy": {"work": [float(w) for w in r.energy[-1]] if len(r.t) else [],
                   "residual_robot": float(r.energy_residual[-1, 0]) if len(r.t) else 0.0,
                   "residual_environment": float(r.energy_residual[-1, 1]) if len(r.t)
                   else 0.0},
        "checks": [c.to_dict() for c in r.checks],  # non-finite numbers as strings
    }


def _html(r: SimulationResult, summary: dict[str, object], pngs: dict[str, tuple[str, bytes]]
          ) -> str:
    """The page; ``pngs``: file name -> (caption, PNG bytes), in order."""
    esc = html.escape
    rows = []
    for c in r.checks:
        ok = "pass" if c.passed else "FAIL"
        unit = _unit(c.name)
        rows.append(f"<tr class='{ok}'><td>{esc(c.name)}</td><td>{c.value:.4g} {esc(unit)}</td>"
                    f"<td>{BOUND_SYMBOLS[c.bound]} {c.tolerance:.3g} {esc(unit)}</td>"
                    f"<td>{'' if c.time is None else f'{c.time:.3f}'}</td><td>{ok}</td>"
                    f"<td>{esc(c.detail)}</td></tr>")
    units = r.tracking_units()
    track = "".join(f"<tr><td>{esc(k)}</td><td>{esc(units[k])}</td><td>{v['max']:.4g}</td>"
                    f"<td>{v['rms']:.4g}</td></tr>" for k, v in r.tracking().items())
    torques = "".join(
        f"<tr><td>{esc(t['joint'])}</td><td>{effort_unit(unit)}</td><td>{t['peak']:.4g}</td>"
        f"<td>{t['limit']:g}</td><td>{100 * t['ratio']:.1f}</td></tr>"
        for t, unit in zip(summary["torques"], r.trajectory.joint_units,  # type: ignore[call-overload]
                           strict=True))
    images = "".join(
        f"<figure id='{esc(Path(name).stem)}'><img alt='{esc(caption)}' "
        f"src='data:image/png;base64,{base64.b64encode(data).decode()}'/>"
        f"<figcaption>{esc(caption)}</figcaption></figure>\n"
        for name, (caption, data) in pngs.items())
    perturb = ", ".join(f"{k} = {v:g}" for k, v in summary["perturbation"].items()) or "none"  # type: ignore[attr-defined]
    verdict = "all checks pass" if r.passed else "checks failed"
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta name="generator" content="{GENERATOR} {__version__}">
<meta charset="utf-8"><title>{esc(r.task)}: simulation</title>
<style>
body {{ font-family: system-ui, sans-serif; margin: 2em; max-width: 1250px; }}
table {{ border-collapse: collapse; margin: 1em 0; }}
td, th {{ border: 1px solid #ccc; padding: 3px 8px; font-size: 0.9em; }}
tr.FAIL td {{ background: #fdd; }} img {{ max-width: 100%; }}
.verdict {{ font-weight: bold; color: {'#070' if r.passed else '#b00'}; }}
</style></head><body>
<h1>{esc(r.task)}: simulation with the {esc(r.controller)} controller</h1>
<p class="verdict">{verdict}</p>
<p>{len(r.t)} control samples at {r.rate:g} Hz, RK4 with {r.substeps} substeps per sample;
plant perturbation: {esc(perturb)}; simulated in {r.elapsed:.2f} s.</p>
<h2>Tracking</h2><table><tr><th>coordinate / force</th><th>unit</th><th>max |error|</th>
<th>RMS error</th></tr>
{track}</table>
<h2>Torques</h2><table><tr><th>joint</th><th>unit</th><th>peak |u|</th><th>limit</th>
<th>of limit [%]</th></tr>{torques}</table>
<h2>Checks</h2><table><tr><th>check</th><th>worst [unit]</th><th>tolerance [unit]</th>
<th>at t [s]</th>
<th></th><th>detail</th></tr>{''.join(rows)}</table>
<h2>Figures</h2>
{images}</body></html>
"""


REPORT_FILES = (*PLOTS, "report.html", "summary.json")


@dataclass(frozen=True)
class ReportPlan:
    """The checked files of a report folder (see :mod:`hybridtask.outputs`)."""

    folder: Path
    files: dict[str, Output]


def plan_report(folder: str | Path, inputs: Iterable[str | Path], *, force: bool = False
                ) -> ReportPlan | None:
    """Check every file of the report in ``folder`` before anything is simulated.

    Returns None for ``/dev/null`` (write nothing). Raises :class:`TaskFileError` if the
    folder is not a folder or a report file may not be replaced.
    """
    target = Path(folder)
    if is_devnull(target):
        return None
    if target.exists() and not target.is_dir():
        raise TaskFileError(None, f"the report folder {target} exists and is not a folder")
    inputs = tuple(inputs)
    files = {}
    for name in REPORT_FILES:
        output = plan_output(target / name, inputs, force=force, what="report file")
        assert output is not None  # only the folder can be /dev/null
        files[name] = output
    return ReportPlan(target, files)


def write_report(r: SimulationResult, plan: ReportPlan) -> dict[str, Path]:
    """Write the figures of ``r`` (:func:`report_figures`), ``report.html`` and
    ``summary.json`` of ``plan``; return the paths written. A figure of ``plan`` that ``r``
    does not have (nothing to show) is removed if an earlier report left it, so that no
    stale figure sits beside the page."""
    make_folder(plan.folder, "report")
    pngs = {f.name: (f.caption, png_bytes(f.figure)) for f in report_figures(r)}
    written = {}
    for name, (_, data) in pngs.items():
        atomic_write_bytes(plan.files[name], data)
        written[name] = plan.files[name].path
    for name in PLOTS:
        if name not in pngs:
            remove_output(plan.files[name])
    summary = summary_of(r)
    for name, data in (("report.html", _html(r, summary, pngs).encode()),
                       ("summary.json", (json.dumps(summary, indent=2, allow_nan=False) + "\n"
                                         ).encode())):
        atomic_write_bytes(plan.files[name], data)
        written[name] = plan.files[name].path
    return written
