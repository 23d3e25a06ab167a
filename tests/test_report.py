"""The simulation report's figures and page: units on every axis and column, tracking errors
as errors with their tolerances, limit lines on the axes or said to be off scale, no empty
panel or figure (and no stale one left from an earlier report), captions that are sentences,
nothing cited that users do not have, the same bytes for the same result.

One short simulation (0.5 s of the short crank task at 250 Hz) and synthetic variants of its
result (:func:`dataclasses.replace`) cover the cases.
"""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import pytest

from hybridtask.commands.report import (
    BOUND_GID,
    NEAR,
    PLOTS,
    ReportFigure,
    plan_report,
    report_figures,
    write_report,
)
from hybridtask.commands.simulate import SimulationOptions, SimulationResult, simulate_task
from hybridtask.errors import TaskFileError

ROOT = Path(__file__).resolve().parents[1]
FREE_SHORT = ROOT / "tests" / "data" / "simulate" / "crank_free_short.yaml"
UNIT = re.compile(r"\[[^\]]+\]")  # a unit in brackets


@pytest.fixture(scope="module")
def nominal() -> SimulationResult:
    """Feedforward on the nominal plant: tracking errors far below their tolerances."""
    return simulate_task(FREE_SHORT, SimulationOptions(duration=0.5))


def near_tolerance(r: SimulationResult) -> SimulationResult:
    """``r`` with its desired s and λ moved so that every tracking error reaches 0.6 of its
    check's tolerance (the tolerances then fall on the error axes)."""
    tol = {c.name: c.tolerance for c in r.checks}
    wave = np.sin(np.linspace(0.0, 3.0, len(r.t)))
    s_des = r.s.copy()
    for j, unit in enumerate(r.trajectory.coordinate_units):
        s_des[:, j] -= 0.6 * tol[f"sim_s_tracking_{unit}"] * wave
    lam_des = r.lam_des.copy()
    for j, unit in enumerate(r.trajectory.force_units):
        if r.force_driven[j]:
            lam_des[:, j] = r.lam[:, j] - 0.6 * tol[f"sim_lambda_tracking_{unit.replace('·', '')}"
                                                    ] * wave
    return dataclasses.replace(r, s_des=s_des, lam_des=lam_des)


def untracked(r: SimulationResult) -> SimulationResult:
    """``r`` as if no coordinate were driven by motion and no component by force."""
    return dataclasses.replace(r, motion_driven=np.zeros_like(r.motion_driven),
                               force_driven=np.zeros_like(r.force_driven))


@pytest.fixture(scope="module")
def variants(nominal) -> dict[str, SimulationResult]:
    return {"nominal": nominal, "near": near_tolerance(nominal), "untracked": untracked(nominal)}


@pytest.fixture(scope="module")
def figures(variants) -> dict[str, dict[str, ReportFigure]]:
    """The figures of each variant, by file name (built once: the tests only look)."""
    return {variant: {f.name: f for f in report_figures(r)} for variant, r in variants.items()}


@pytest.fixture(scope="module")
def written(nominal, tmp_path_factory) -> dict[str, Path]:
    """The nominal run's report, written once."""
    plan = plan_report(tmp_path_factory.mktemp("report"), ())
    assert plan is not None
    return write_report(nominal, plan)


def _data_lines(ax) -> list:
    return [line for line in ax.get_lines()
            if line.get_gid() != BOUND_GID and len(line.get_xdata())]


def test_every_axis_has_its_unit_and_data(figures) -> None:
    for variant, built in figures.items():
        for name, f in built.items():
            axes = f.figure.axes
            bottom = axes[-1]
            assert bottom.get_xlabel() == "t [s]", (variant, name)
            for ax in axes:
                where = (variant, name, ax.get_ylabel())
                assert UNIT.search(ax.get_ylabel()), where  # "s_D [rad]", "work [J]"
                assert ax is bottom or ax.get_shared_x_axes().joined(ax, bottom), where
                assert _data_lines(ax), where  # no empty panel
                for line in _data_lines(ax):
                    assert np.isfinite(np.asarray(line.get_ydata(), dtype=float)).any(), where


def test_tracking_errors_are_plotted_per_component_in_its_unit(nominal, figures) -> None:
    built = figures["nominal"]
    s_axes, lam_axes = built["s_errors.png"].figure.axes, built["lambda_errors.png"].figure.axes
    errors = nominal.tracking_errors()
    assert [ax.get_ylabel() for ax in s_axes] == ["s_K error [rad]", "s_D error [rad]"]
    assert [ax.get_ylabel() for ax in lam_axes] == ["f_b error [N]", "f_c error [N]",
                                                    "m_y0 error [N·m]", "m_z0 error [N·m]"]
    for ax in (*s_axes, *lam_axes):
        name = ax.get_ylabel().split()[0]
        (line,) = _data_lines(ax)
        np.testing.assert_array_equal(line.get_ydata(), errors[name])  # the signed error
    np.testing.assert_array_equal(errors["s_D"], nominal.s[:, 1] - nominal.s_des[:, 1])


def _bound_lines(ax) -> list[float]:
    return sorted(float(line.get_ydata()[0]) for line in ax.get_lines()
                  if line.get_gid() == BOUND_GID)


def test_limits_and_tolerances_fall_on_the_axes_or_are_said_off_scale(variants,
                                                                     figures) -> None:
    drawn = off = 0
    for built in figures.values():
        for f in built.values():
            for ax in f.figure.axes:
                low, high = ax.get_ylim()
                for y in _bound_lines(ax):
                    assert low <= y <= high, (f.name, ax.get_ylabel(), y, (low, high))
                    drawn += 1
                off += "off scale" in ax.get_title(loc="right")
    assert drawn and off  # both cases occur
    # Torques: ±limit drawn where it is within NEAR of the peak, else said off scale.
    r = variants["nominal"]
    axes = figures["nominal"]["torques.png"].figure.axes
    cases = set()
    for j, ax in enumerate(axes):
        limit, peak = float(r.effort_limit[j]), float(np.max(np.abs(r.u[:, j])))
        if limit <= NEAR * peak:
            assert _bound_lines(ax) == [-limit, limit]
        else:
            assert _bound_lines(ax) == []
            assert f"limit ±{limit:.3g} N·m: off scale" in ax.get_title(loc="right")
        cases.add(limit <= NEAR * peak)
    assert cases == {True, False}  # shoulder_lift's 150 N·m drawn, the others' off scale
    # Tracking: in the nominal run far off scale; near the tolerance drawn, in its unit.
    for variant, expect in (("nominal", False), ("near", True)):
        r = variants[variant]
        tolerance = {c.name: c.tolerance for c in r.checks}
        for ax in figures[variant]["s_errors.png"].figure.axes:
            tol = tolerance["sim_s_tracking_rad"]
            assert _bound_lines(ax) == ([-tol, tol] if expect else []), (variant, ax)
            assert ("off scale" in ax.get_title(loc="right")) is not expect
        for ax in figures[variant]["lambda_errors.png"].figure.axes:
            unit = "N·m" if "N·m" in ax.get_ylabel() else "N"
            tol = tolerance[f"sim_lambda_tracking_{unit.replace('·', '')}"]
            assert _bound_lines(ax) == ([-tol, tol] if expect else []), (variant, ax)
            assert f"tolerance ±{tol:.3g} {unit}" in ax.get_title(loc="right")


def test_captions_are_sentences_and_nothing_cites_what_users_lack(figures, written) -> None:
    for built in figures.values():
        for f in built.values():
            assert re.fullmatch(r"[A-Z].{30,}\.", f.caption), f.caption
            assert ".png" not in f.caption and f.name not in f.caption
            texts = [f.figure.axes[0].get_title(), f.caption,
                     *(ax.get_ylabel() for ax in f.figure.axes)]
            assert not any("SPEC" in t or "docs/" in t for t in texts), texts
    page = written["report.html"].read_text(encoding="utf-8")
    captions = re.findall(r"<figcaption>(.*?)</figcaption>", page)
    assert len(captions) == len(PLOTS) and all(c.endswith(".") for c in captions)
    for name in ("report.html", "summary.json"):
        text = written[name].read_text(encoding="utf-8")
        for cited in ("SPEC", "docs/", "schemas/", "tests/", "tasks/", ".md"):
            assert cited not in text, (name, cited)


def test_tables_carry_units(nominal, written) -> None:
    page = written["report.html"].read_text(encoding="utf-8")
    tracking = page[page.index("<h2>Tracking"):page.index("<h2>Torques")]
    assert "<th>unit</th>" in tracking
    for name, unit in nominal.tracking_units().items():
        assert f"<tr><td>{name}</td><td>{unit}</td>" in tracking
    torques = page[page.index("<h2>Torques"):page.index("<h2>Checks")]
    assert "<th>unit</th>" in torques and torques.count("<td>N·m</td>") == 6
    checks = page[page.index("<h2>Checks"):page.index("<h2>Figures")]
    rows = re.findall(r"<tr class='(?:pass|FAIL)'><td>([^<]+)</td><td>([^<]+)</td>"
                      r"<td>([^<]+)</td>", checks)
    assert len(rows) == len(nominal.checks)
    for name, worst, tolerance in rows:  # "6.4e-16 [m, rad]", "≤ 1e-09 [m, rad]", "[1]"
        assert UNIT.search(worst) and UNIT.search(tolerance), (name, worst, tolerance)
    assert "[1]" in dict((n, w) for n, w, _ in rows)["torque_limit_ratio"]


def test_a_figure_with_nothing_to_show_is_not_written_nor_left_stale(variants, figures,
                                                                     tmp_path) -> None:
    plan = plan_report(tmp_path, ())
    assert plan is not None
    full = write_report(variants["nominal"], plan)
    assert set(full) == {*PLOTS, "report.html", "summary.json"}
    assert set(figures["untracked"]) == set(PLOTS) - {"s_errors.png",
                                                                  "lambda_errors.png"}
    # The same folder again, for a run without tracked components: the two error figures
    # of the earlier report are removed, not left beside the new page looking current.
    plan = plan_report(tmp_path, ())
    assert plan is not None
    paths = write_report(variants["untracked"], plan)
    assert set(paths) == set(full) - {"s_errors.png", "lambda_errors.png"}
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(paths)
    page = paths["report.html"].read_text(encoding="utf-8")
    assert page.count("<img") == len(PLOTS) - 2
    assert "s_errors" not in page and "lambda_errors" not in page
    assert json.loads(paths["summary.json"].read_text(encoding="utf-8"))["tracking"] == {}
    # A file of that name that hybridtask did not write is refused before the run, as any
    # report file is.
    (tmp_path / "s_errors.png").write_bytes(b"my picture")
    with pytest.raises(TaskFileError, match=r"s_errors\.png.*not written by hybridtask"):
        plan_report(tmp_path, ())
    assert (tmp_path / "s_errors.png").read_bytes() == b"my picture"


def test_the_same_result_gives_the_same_bytes(nominal, written, tmp_path) -> None:
    plan = plan_report(tmp_path, ())
    assert plan is not None
    again = write_report(nominal, plan)
    assert {name: path.read_bytes() for name, path in again.items()} == {
        name: path.read_bytes() for name, path in written.items()}
