"""The simulation report: PNG plots, a self-contained HTML page and a JSON summary
(docs/model.md#the-two-loops-compile-and-simulate).

Plots are drawn with matplotlib's Agg backend (no display needed) and embedded in
``report.html`` as base64 data, so the page opens from disk with no network.
``summary.json`` follows ``schemas/summary.schema.json``.
"""

from __future__ import annotations

import base64
import html
import json
import math
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from hybridtask import __version__
from hybridtask.commands.simulate import SimulationResult
from hybridtask.errors import TaskFileError
from hybridtask.inputs import reason_of
from hybridtask.outputs import (
    GENERATOR,
    Output,
    atomic_write_bytes,
    is_devnull,
    make_folder,
    plan_output,
)
from hybridtask.run.checks import BOUND_SYMBOLS, CATALOGUE

__all__ = [
    "PLOT_SIZE",
    "REPORT_FILES",
    "ReportPlan",
    "plan_report",
    "summary_of",
    "write_report",
]

PLOT_SIZE = (1200, 700)  # [px] of every PNG (width, height)
_DPI = 100


def _figure(rows: int) -> tuple[plt.Figure, list[plt.Axes]]:
    fig, axes = plt.subplots(rows, 1, figsize=(PLOT_SIZE[0] / _DPI, PLOT_SIZE[1] / _DPI),
                             dpi=_DPI, sharex=True, squeeze=False)
    return fig, list(axes[:, 0])


def _finish(fig: plt.Figure, axes: list[plt.Axes], title: str, path: Path) -> Path:
    """Grid, title and time axis of every plot; save it as PNG and close it."""
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
    axes[0].set_title(title)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=_DPI, metadata={"Software": f"{GENERATOR} {__version__}"})
    plt.close(fig)
    return path


def _plot_tracked(t: np.ndarray, actual: np.ndarray, desired: np.ndarray,
                  names: tuple[str, ...], driven: np.ndarray, undriven_label: str | None,
                  title: str, path: Path) -> Path:
    """One panel per component: actual, and desired where driven (dashed)."""
    fig, axes = _figure(len(names))
    for j, (ax, name) in enumerate(zip(axes, names, strict=True)):
        ax.plot(t, actual[:, j], label=name, lw=1.5)
        if driven[j] or undriven_label is not None:
            label = "desired" if driven[j] else undriven_label
            ax.plot(t, desired[:, j], "--", label=label, lw=1.0)
        ax.set_ylabel(name)
        ax.legend(loc="upper right", fontsize=8)
    return _finish(fig, axes, title, path)


def _plot_coordinates(r: SimulationResult, path: Path) -> Path:
    return _plot_tracked(r.t, r.s, r.s_des, r.coordinate_names, r.motion_driven,
                         "nominal (force-driven)",
                         f"{r.task}: environment coordinates s vs s_des ({r.controller})", path)


def _plot_forces(r: SimulationResult, path: Path) -> Path:
    return _plot_tracked(r.t, r.lam, r.lam_des, r.force_names, r.force_driven, None,
                         "contact force parameters λ vs λ_des (active, then reaction)", path)


def _plot_torques(r: SimulationResult, path: Path) -> Path:
    fig, axes = _figure(len(r.joint_names))
    for j, (ax, name) in enumerate(zip(axes, r.joint_names, strict=True)):
        lim = r.effort_limit[j]
        ax.plot(r.t, r.u[:, j], lw=1.2)
        ax.axhline(lim, color="r", lw=0.8, ls=":")
        ax.axhline(-lim, color="r", lw=0.8, ls=":")
        peak = float(np.max(np.abs(r.u[:, j]))) if len(r.u) else 0.0
        ax.set_ylim(-1.2 * max(peak, 1e-9), 1.2 * max(peak, 1e-9))
        ax.set_ylabel(name.replace("_joint", ""), fontsize=8)
        ax.text(0.99, 0.85, f"peak {peak:.3g} / limit {lim:g} N·m", transform=ax.transAxes,
                ha="right", fontsize=7)
    return _finish(fig, axes, "joint torques u [N·m] (dotted: limits)", path)


def _positive(x: np.ndarray) -> np.ndarray:
    return np.maximum(np.abs(x), 1e-18)


def _plot_checks(r: SimulationResult, path: Path) -> Path:
    fig, axes = _figure(3)
    axes[0].semilogy(r.t, _positive(r.coupling), lw=1.0)
    axes[0].set_ylabel("coupling residual")
    md = r.motion_driven
    if md.any():
        axes[1].semilogy(r.t, _positive(np.max(np.abs(r.s - r.s_des)[:, md], axis=1)), lw=1.0)
    axes[1].set_ylabel("max |s − s_des|")
    fd = r.force_driven
    if fd.any():
        err = np.abs(r.lam - np.nan_to_num(r.lam_des))[:, fd]
        axes[2].semilogy(r.t, _positive(np.max(err, axis=1)), lw=1.0)
    axes[2].set_ylabel("max |λ − λ_des|")
    return _finish(fig, axes, "checks over time (log scale)", path)


def _plot_energy(r: SimulationResult, path: Path) -> Path:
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
    axes[1].set_ylabel("residual [J]")
    axes[1].legend(fontsize=8)
    return _finish(fig, axes, "energy flows and balance", path)


PLOTS = {
    "coordinates.png": _plot_coordinates,
    "forces.png": _plot_forces,
    "torques.png": _plot_torques,
    "checks.png": _plot_checks,
    "energy.png": _plot_energy,
}


def _num(x: float) -> float | str:
    return x if math.isfinite(x) else str(x)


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
        "checks": [{k: (_num(v) if isinstance(v, float) else v) for k, v in c.to_dict().items()}
                   for c in r.checks],
    }


def _html(r: SimulationResult, summary: dict[str, object], pngs: dict[str, Path]) -> str:
    esc = html.escape
    rows = []
    for c in r.checks:
        ok = "pass" if c.passed else "FAIL"
        unit = CATALOGUE[c.name.split(".")[0]].unit
        rows.append(f"<tr class='{ok}'><td>{esc(c.name)}</td><td>{c.value:.4g}</td>"
                    f"<td>{BOUND_SYMBOLS[c.bound]} {c.tolerance:.3g}</td>"
                    f"<td>{esc(unit) or '—'}</td>"
                    f"<td>{'' if c.time is None else f'{c.time:.3f}'}</td><td>{ok}</td>"
                    f"<td>{esc(c.detail)}</td></tr>")
    track = "".join(f"<tr><td>{esc(k)}</td><td>{v['max']:.4g}</td><td>{v['rms']:.4g}</td></tr>"
                    for k, v in r.tracking().items())
    torques = "".join(
        f"<tr><td>{esc(t['joint'])}</td><td>{t['peak']:.4g}</td><td>{t['limit']:g}</td>"
        f"<td>{100 * t['ratio']:.1f} %</td></tr>"
        for t in summary["torques"])  # type: ignore[attr-defined]
    images = "".join(
        f"<figure><img alt='{esc(name)}' src='data:image/png;base64,"
        f"{base64.b64encode(path.read_bytes()).decode()}'/><figcaption>{esc(name)}"
        "</figcaption></figure>" for name, path in pngs.items())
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
<h2>Tracking</h2><table><tr><th>coordinate / force</th><th>max |error|</th><th>RMS</th></tr>
{track}</table>
<h2>Torques</h2><table><tr><th>joint</th><th>peak |u| [N·m]</th><th>limit</th><th>of limit</th>
</tr>{torques}</table>
<h2>Checks</h2><table><tr><th>check</th><th>worst</th><th>tolerance</th><th>unit</th>
<th>at t [s]</th>
<th></th><th>detail</th></tr>{''.join(rows)}</table>
<h2>Plots</h2>{images}
</body></html>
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
    """Write the PNGs, ``report.html`` and ``summary.json`` of ``plan``; return their paths."""
    folder = plan.folder
    make_folder(folder, "report")
    try:
        with tempfile.TemporaryDirectory(dir=folder, prefix=".plots.") as tmp:
            pngs = {name: fn(r, Path(tmp) / name) for name, fn in PLOTS.items()}
            for name, path in pngs.items():
                atomic_write_bytes(plan.files[name], path.read_bytes())
            summary = summary_of(r)
            atomic_write_bytes(plan.files["report.html"], _html(r, summary, pngs).encode())
    except OSError as e:  # the plots themselves could not be drawn to disk
        raise TaskFileError(None, f"cannot write the report in {folder}: {reason_of(e)}") from e
    atomic_write_bytes(plan.files["summary.json"],
                       (json.dumps(summary, indent=2, allow_nan=False) + "\n").encode())
    return {name: output.path for name, output in plan.files.items()}
