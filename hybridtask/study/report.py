"""``report.html`` of a sweep: self-contained (plots embedded as PNG), plots chosen by the
axes — a feasibility map over the first two grid axes, the figure along a single grid axis,
histograms and empirical CDFs over random axes — and the worst points, each with the command
that reproduces it as a single task."""

from __future__ import annotations

import base64
import html
import io
import math
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from hybridtask.outputs import GENERATOR

if TYPE_CHECKING:
    from hybridtask.study.execute import SweepResult

__all__ = ["colour_range", "feasibility_map", "key_figure", "sweep_report"]

_DPI = 100
_MARKERS = ("x", "s", "^", "v", "D", "P", "*", "<", ">", "h")
WORST = 10  # points listed


def key_figure(columns: list[str]) -> tuple[str, str] | None:
    """The figure the plots show, with its label: simulate's worst tracking error of s (what a
    robustness study asks), else the worst torque ratio, else the first tracking error, else
    None."""
    simulated = [c for c in columns
                 if c.startswith("simulate.sim_s_tracking_") and c.endswith(".worst")]
    if simulated:
        unit = simulated[0].removeprefix("simulate.sim_s_tracking_").removesuffix(".worst")
        return simulated[0], f"worst tracking error max |s − s_des| [{unit}]"
    if "torque_ratio_max" in columns:
        return "torque_ratio_max", "worst torque ratio max |u_i|/limit_i [-]"
    tracking = [c for c in columns if c.startswith("tracking.") and c.endswith(".max")]
    if tracking:
        return tracking[0], f"{tracking[0].removeprefix('tracking.')} |error| [coordinate unit]"
    return None


def _png(fig: plt.Figure) -> bytes:
    buffer = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buffer, format="png", dpi=_DPI, metadata={"Software": GENERATOR})
    plt.close(fig)
    return buffer.getvalue()


def _floats(values: list[Any]) -> np.ndarray:
    return np.array([math.nan if v is None else float(v) for v in values])


def colour_range(values: np.ndarray, ok: np.ndarray) -> tuple[float, float]:
    """The colour scale's range: the finite values of the points that passed (of all points
    if none did), so a failed point's figure (a failed QP's torque of 10⁶ N·m) does not
    flatten the scale; it is drawn in the top colour."""
    finite = np.isfinite(values)
    chosen = values[finite & ok] if np.any(finite & ok) else values[finite]
    if chosen.size == 0:
        return 0.0, 1.0
    return float(chosen.min()), float(chosen.max())


def _label(name: str, unit: str) -> str:
    return f"{name} [{unit or '-'}]"


def feasibility_map(r: SweepResult, x: str, y: str) -> bytes:
    """The PNG of the points over axes x and y, coloured by the key figure, failed ones marked
    by their first failing check."""
    return _map(r, x, y, key_figure(r.table.column_names))


def _map(r: SweepResult, x: str, y: str, figure: tuple[str, str] | None) -> bytes:
    """Two grid axes: points coloured by the figure, failed ones marked by the check."""
    t, units = r.table, {a.name: a.unit for a in r.spec.axes}
    X, Y = _floats(t.column(x).to_pylist()), _floats(t.column(y).to_pylist())
    outcome, failed = t.column("outcome").to_pylist(), t.column("failed").to_pylist()
    fig, ax = plt.subplots(figsize=(9, 7), dpi=_DPI)
    if figure is not None:
        V = _floats(t.column(figure[0]).to_pylist())
        low, high = colour_range(V, np.array([o == "ok" for o in outcome]))
        shown = np.isfinite(V)
        sc = ax.scatter(X[shown], Y[shown], c=V[shown], cmap="viridis", s=40, marker="o",
                        vmin=low, vmax=high)
        below, above = bool(np.any(V[shown] < low)), bool(np.any(V[shown] > high))
        fig.colorbar(sc, ax=ax, label=figure[1], extend={
            (False, False): "neither", (True, False): "min", (False, True): "max",
            (True, True): "both"}[below, above])
    first = [f.split(",")[0] if f else o for o, f in zip(outcome, failed, strict=True)]
    kinds = sorted({k for k, o in zip(first, outcome, strict=True) if o != "ok"})
    for marker, kind in zip(_MARKERS * 10, kinds, strict=False):
        sel = np.array([k == kind and o != "ok" for k, o in zip(first, outcome, strict=True)])
        if marker == "x":  # an unfilled marker: its colour is its face colour
            ax.scatter(X[sel], Y[sel], marker=marker, s=60, c="red", label=f"failed: {kind}")
        else:
            ax.scatter(X[sel], Y[sel], marker=marker, s=60, facecolors="none",
                       edgecolors="red", label=f"failed: {kind}")
    if kinds:
        ax.legend(loc="best", fontsize=8)
    ax.set_xlabel(_label(x, units[x]))
    ax.set_ylabel(_label(y, units[y]))
    ax.set_title(f"feasibility map: {x} × {y}")
    ax.grid(alpha=0.3)
    return _png(fig)


def _line(r: SweepResult, x: str, figure: tuple[str, str]) -> bytes:
    t, unit = r.table, next(a.unit for a in r.spec.axes if a.name == x)
    X, V = _floats(t.column(x).to_pylist()), _floats(t.column(figure[0]).to_pylist())
    ok = np.array([o == "ok" for o in t.column("outcome").to_pylist()])
    fig, ax = plt.subplots(figsize=(9, 5), dpi=_DPI)
    ax.plot(X, V, "-", color="0.6", lw=1)
    ax.plot(X[ok], V[ok], "o", label="ok")
    ax.plot(X[~ok], V[~ok], "x", color="red", label="failed or invalid")
    ax.set_xlabel(_label(x, unit))
    ax.set_ylabel(figure[1])
    ax.legend()
    ax.grid(alpha=0.3)
    return _png(fig)


def _distribution(r: SweepResult, figure: tuple[str, str]) -> bytes:
    V = _floats(r.table.column(figure[0]).to_pylist())
    V = np.sort(V[np.isfinite(V)])
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 5), dpi=_DPI)
    a1.hist(V, bins=max(5, min(40, len(V) // 5)))
    a1.set_xlabel(figure[1])
    a1.set_ylabel("points [-]")
    a1.set_title("histogram")
    a2.step(V, np.arange(1, len(V) + 1) / max(len(V), 1), where="post")
    a2.set_xlabel(figure[1])
    a2.set_ylabel("fraction of points ≤ value [-]")
    a2.set_title("empirical CDF")
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
    return _png(fig)


def _axis_plots(r: SweepResult, name: str, unit: str, figure: tuple[str, str] | None
                ) -> bytes:
    """A random axis: its samples' histogram (ok / failed) and the figure over it."""
    V = _floats(r.table.column(name).to_pylist())
    ok = np.array([o == "ok" for o in r.table.column("outcome").to_pylist()])
    fig, axes = plt.subplots(1, 1 if figure is None else 2, figsize=(6 if figure is None else 12,
                                                                    4), dpi=_DPI, squeeze=False)
    a1 = axes[0, 0]
    bins = np.histogram_bin_edges(V, bins=max(5, min(30, len(V) // 5))).tolist()
    a1.hist([V[ok], V[~ok]], bins=bins, stacked=True, label=["ok", "failed"],
            color=["tab:blue", "tab:red"])
    a1.set_xlabel(_label(name, unit))
    a1.set_ylabel("points [-]")
    a1.legend()
    if figure is not None:
        a2 = axes[0, 1]
        F = _floats(r.table.column(figure[0]).to_pylist())
        a2.plot(V[ok], F[ok], "o", ms=3, label="ok")
        a2.plot(V[~ok], F[~ok], "x", color="red", label="failed or invalid")
        a2.set_xlabel(_label(name, unit))
        a2.set_ylabel(figure[1])
        a2.legend()
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    return _png(fig)


def _worst(r: SweepResult, figure: tuple[str, str] | None) -> list[dict[str, Any]]:
    rows = r.table.to_pylist()
    def badness(row: dict[str, Any]) -> tuple[int, float]:
        value = row.get(figure[0]) if figure is not None else None
        return (0 if row["outcome"] != "ok" else 1,
                -(value if isinstance(value, float) and math.isfinite(value) else math.inf))
    return sorted(rows, key=badness)[:WORST]


def sweep_report(r: SweepResult) -> str:
    """The report page (HTML)."""
    from hybridtask import __version__

    esc = html.escape
    spec, t = r.spec, r.table
    figure = key_figure(t.column_names)
    grids = [a for a in spec.axes if not a.random]
    randoms = [a for a in spec.axes if a.random]
    images: list[tuple[str, bytes]] = []
    if len(grids) >= 2:
        images.append((f"feasibility map over {grids[0].name} and {grids[1].name}",
                       _map(r, grids[0].name, grids[1].name, figure)))
    elif len(grids) == 1 and figure is not None and not randoms:
        images.append((f"{figure[0]} along {grids[0].name}", _line(r, grids[0].name, figure)))
    if randoms:
        if figure is not None:
            images.append((f"{figure[0]}: histogram and empirical CDF", _distribution(r, figure)))
        for a in randoms:
            images.append((f"{a.name} ({a.kind}): histogram"
                           + (f", {figure[0]} over it" if figure else ""),
                           _axis_plots(r, a.name, a.unit, figure)))
    counts = ", ".join(f"{k}: {v}" for k, v in r.counts().items())
    command = {"validate": "validate", "compile": "compile", "simulate": "simulate"}[spec.run]
    worst = "".join(
        f"<tr><td>{row['point']}</td>"
        + "".join(f"<td>{row[a.name]:.6g}</td>" for a in spec.axes)
        + f"<td>{esc(row['outcome'])}</td><td>{esc(row['failed'] or '')}</td>"
        + (f"<td>{row.get(figure[0]) if row.get(figure[0]) is None else f'{row[figure[0]]:.4g}'}"
           "</td>" if figure else "")
        + f"<td><code>hybridtask {command} {esc(str(r.folder / 'points' / row['hash']))}.yaml"
        "</code></td></tr>" for row in _worst(r, figure))
    head = ("<tr><th>point</th>" + "".join(f"<th>{esc(_label(a.name, a.unit))}</th>"
                                           for a in spec.axes)
            + "<th>outcome</th><th>failed checks</th>"
            + (f"<th>{esc(figure[0])}</th>" if figure else "") + "<th>reproduce</th></tr>")
    axes = "".join(f"<li><b>{esc(a.name)}</b> [{esc(a.unit or '-')}]: {esc(a.vary)} "
                   f"({esc(a.mode)}), {esc(a.kind)} "
                   f"{esc(', '.join(f'{v:g}' for v in a.values[:8]))}"
                   f"{'…' if len(a.values) > 8 else ''}</li>" for a in spec.axes)
    pictures = "".join(f"<figure><img alt='{esc(name)}' src='data:image/png;base64,"
                       f"{base64.b64encode(data).decode()}'/>"
                       f"<figcaption>{esc(name)}</figcaption></figure>" for name, data in images)
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta name="generator" content="{GENERATOR} {__version__}">
<meta charset="utf-8"><title>{esc(spec.name)}: sweep</title>
<style>
body {{ font-family: system-ui, sans-serif; margin: 2em; max-width: 1250px; }}
table {{ border-collapse: collapse; margin: 1em 0; }}
td, th {{ border: 1px solid #ccc; padding: 3px 8px; font-size: 0.9em; }}
img {{ max-width: 100%; }}
</style></head><body>
<h1>{esc(spec.name)}: sweep of {esc(spec.task.name)} ({esc(spec.run)})</h1>
<p>{esc(spec.description)}</p>
<p>{len(r.points)} points ({esc(counts)}).</p>
<h2>Axes</h2><ul>{axes}</ul>
<h2>Plots</h2>{pictures}
<h2>Worst points</h2><table>{head}{worst}</table>
</body></html>
"""
