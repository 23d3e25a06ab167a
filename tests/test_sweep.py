"""``hybridtask sweep``: the sweep file's errors, the table, resume, contained failures, the
same table whatever the workers (local pool, Dask), and no code generated per point."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from helpers import cli_invoke, cli_output

import hybridtask
from hybridtask.errors import TaskFileError
from hybridtask.model import robot_terms
from hybridtask.run import kernel_cache
from hybridtask.study import run_sweep
from hybridtask.study import worker as worker_module
from hybridtask.study.spec import load_sweep

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "tests" / "data" / "sweeps"
TASK = "../../../tasks/crank_free_knob.yaml"


def _sweep(tmp_path: Path, body: str, name: str = "s.yaml") -> Path:
    """A sweep file in a copy of the test data's layout (its task path resolves)."""
    folder = tmp_path / "tests" / "data" / "sweeps"
    folder.mkdir(parents=True, exist_ok=True)
    tasks = tmp_path / "tasks"
    if not tasks.exists():
        shutil.copytree(ROOT / "tasks", tasks)
    path = folder / name
    path.write_text(body)
    return path


@pytest.mark.parametrize(("body", "line", "column", "words"), [
    ("hybridtask_sweep: 1\nname: a\ntask: T\nrun: compile\naxes:\n  x: {vary: robot.base.x, "
     "linspace: [0, 1]}\n", 6, 37, "expected 3 items"),
    ("hybridtask_sweep: 1\nname: a\ntask: T\nrun: compil\naxes:\n  x: {vary: robot.base.x, "
     "values: [0]}\n", 4, 6, "compil"),
    ("hybridtask_sweep: 1\nname: a\ntask: T\nrun: compile\naxes:\n  x: {vary: robot.base.x, "
     "values: [0], uniform: [0, 1]}\n", 6, 6, "exactly one of"),
    ("hybridtask_sweep: 1\nname: a\ntask: T\nrun: compile\naxes:\n  x: {vary: "
     "environment.pose, values: [0]}\n", 6, 13, "environment"),
    ("hybridtask_sweep: 1\nname: a\ntask: T\nrun: compile\naxes:\n  x: {vary: robot.base.x, "
     "uniform: [0, 1]}\n", 6, 6, "samples"),
    ("hybridtask_sweep: 1\nname: a\ntask: T\nrun: compile\naxes:\n  x: {vary: robot.base.x, "
     "values: [0, 'pi']}\n", 6, 40, "expected a number"),
])
def test_sweep_file_errors_name_line_and_column(tmp_path: Path, body: str, line: int,
                                                column: int, words: str) -> None:
    path = _sweep(tmp_path, body.replace("task: T", f"task: {TASK}"))
    with pytest.raises(TaskFileError) as info:
        load_sweep(path)
    loc = info.value.location
    assert loc is not None and (loc.line, loc.column) == (line, column), str(info.value)
    assert words in str(info.value)


def test_cli_exit_2_at_the_field(tmp_path: Path) -> None:
    path = _sweep(tmp_path, f"hybridtask_sweep: 1\nname: a\ntask: {TASK}\nrun: compile\n"
                  "axes:\n  x: {vary: robot.base.x, valuez: [0]}\n")
    out = subprocess.run([sys.executable, "-c", "from hybridtask.cli import main; main()",
                          "sweep", str(path), "-o", str(tmp_path / "out")],
                         capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 2
    assert f"{path}:6:" in out.stderr and "valuez" in out.stderr


@pytest.fixture(scope="module")
def door_table(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, bytes]:
    """The small door sweep, run in this process: its folder and CSV."""
    folder = tmp_path_factory.mktemp("door") / "out"
    result = run_sweep(DATA / "door_small.yaml", folder, jobs=1)
    assert result.ran == 3
    return folder, (folder / "results.csv").read_bytes()


def test_table_outcomes_and_report(door_table: tuple[Path, bytes]) -> None:
    folder, _ = door_table
    table = pq.read_table(folder / "results.parquet")
    rows = table.to_pylist()
    assert [r["point"] for r in rows] == [0, 1, 2]
    assert [r["time_scale"] for r in rows] == [0.3, 1.0, 1.2]
    assert rows[0]["outcome"] == "invalid" and "must take" in rows[0]["error"]
    # file:line:col of the point's task file, relative to the folder (no path in the table)
    assert rows[0]["error"].startswith(f"points/{rows[0]['hash']}.yaml:")
    for r in rows[1:]:
        assert r["outcome"] in ("ok", "check failed")
        assert 0 < r["torque_ratio_max"] < 1
        assert r["compile.torque_limit_ratio.worst"] == pytest.approx(r["torque_ratio_max"])
        assert isinstance(r["validate.sigma_min_JtYR.pass"], bool)
    page = (folder / "report.html").read_text()
    assert page.count("data:image/png;base64,") >= 1
    assert "hybridtask compile " + str(folder / "points") in page
    point = folder / "points" / f"{rows[1]['hash']}.yaml"
    assert "times:" in point.read_text()


def test_rerun_skips_finished_points_and_resumes_a_killed_sweep(
        tmp_path: Path, door_table: tuple[Path, bytes]) -> None:
    folder, csv = door_table
    copy = tmp_path / "out"
    shutil.copytree(folder, copy)
    lines = (copy / "points.jsonl").read_text().splitlines(keepends=True)
    # killed after the first point, in the middle of the second point's line
    (copy / "points.jsonl").write_text("".join(lines[:2]) + lines[2][:25])
    (copy / "results.csv").unlink()
    result = run_sweep(DATA / "door_small.yaml", copy, jobs=1)
    assert result.ran == 2
    assert (copy / "results.csv").read_bytes() == csv
    assert run_sweep(DATA / "door_small.yaml", copy, jobs=1, report=False).ran == 0


def test_a_point_that_raises_is_recorded(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                         ) -> None:
    real = worker_module._run

    def flaky(job: worker_module.PointJob, row: dict[str, object]) -> list[str]:
        if job.index == 1:
            raise ZeroDivisionError("boom")
        return real(job, row)

    monkeypatch.setattr(worker_module, "_run", flaky)
    rows = run_sweep(DATA / "door_small.yaml", tmp_path / "out", jobs=1,
                     report=False).table.to_pylist()
    assert rows[1]["outcome"] == "error" and rows[1]["error"] == "ZeroDivisionError: boom"
    assert rows[2]["outcome"] in ("ok", "check failed")


def test_same_table_with_two_workers(tmp_path: Path, door_table: tuple[Path, bytes]) -> None:
    _, csv = door_table
    run_sweep(DATA / "door_small.yaml", tmp_path / "out", jobs=2, report=False)
    assert (tmp_path / "out" / "results.csv").read_bytes() == csv


def test_same_table_on_a_dask_cluster(tmp_path: Path, door_table: tuple[Path, bytes]) -> None:
    distributed = pytest.importorskip("distributed")
    _, csv = door_table
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        run_sweep(DATA / "door_small.yaml", tmp_path / "out", scheduler=cluster.scheduler_address,
                  report=False)
    assert (tmp_path / "out" / "results.csv").read_bytes() == csv


def test_no_code_generated_per_point(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Points that change numbers only reuse the kernels: no CasADi code generated, no gcc."""
    kernel_cache.clear()
    generated: list[str] = []
    real = robot_terms._generate

    def counted(fn: object, folder: Path) -> object:
        generated.append(fn.name())  # type: ignore[attr-defined]
        return real(fn, folder)  # type: ignore[arg-type]

    monkeypatch.setattr(robot_terms, "_generate", counted)
    rows = run_sweep(DATA / "crank_small.yaml", tmp_path / "out", jobs=1,
                     report=False).table.to_pylist()
    reachable = [r for r in rows if r["base_y"] == 0.0]
    assert [r["outcome"] for r in reachable] == ["ok", "ok"]
    assert all(r["outcome"] == "check failed" and "ik_residual" in r["failed"]
               for r in rows if r["base_y"] == 5.0)
    assert reachable[0]["torque_ratio_max"] != reachable[1]["torque_ratio_max"]
    # each kernel once, for 4 points (two of which compile)
    assert sorted(generated) == ["hybrid_law_sample", "reference_block_mix", "zoh_rk4_step"]
    stats = kernel_cache.cache_stats()
    assert stats["builds"] == 3 and stats["hits"] >= 6  # sample, coupled, reference kernels


def test_python_api_returns_the_table(door_table: tuple[Path, bytes], tmp_path: Path) -> None:
    import hybridtask

    folder, _ = door_table
    copy = tmp_path / "out"
    shutil.copytree(folder, copy)
    table = hybridtask.sweep(DATA / "door_small.yaml", copy, jobs=1)
    assert table.num_rows == 3 and table.column("outcome").to_pylist()[0] == "invalid"
    assert json.loads((copy / "sweep.json").read_text())["points"] == 3


def test_random_axes_simulate_the_perturbed_plant(tmp_path: Path) -> None:
    """Seeded random axes over simulate's plant: the same draws each time, tracking kept,
    histograms and empirical CDFs in the report."""
    spec = load_sweep(DATA / "crank_robust_small.yaml")
    from hybridtask.study.points import axis_values

    values = axis_values(spec)
    assert values == axis_values(spec) and len(values) == 2
    assert all(1.0 <= v["mass"] <= 1.2 for v in values)
    rows = run_sweep(spec, tmp_path / "out", jobs=1).table.to_pylist()
    assert [r["outcome"] for r in rows] == ["ok", "ok"]
    assert all(0 < r["tracking.s_D.max"] < 1e-3 for r in rows)
    point_file = tmp_path / "out" / "points" / f"{rows[0]['hash']}.yaml"
    point = point_file.read_text()
    assert f"m_c: {values[0]['mass']!r}" in point and "y_A: " in point
    page = (tmp_path / "out" / "report.html").read_text()
    assert "empirical CDF" in page and page.count("data:image/png;base64,") == 3
    assert f"<code>hybridtask simulate {point_file}</code>" in page

    # the report's command alone reproduces the row: the plant and the hybrid controller
    alone = hybridtask.simulate(point_file)
    assert alone.controller == "hybrid"
    tracking = alone.tracking()
    assert tracking["s_D"]["max"] == rows[0]["tracking.s_D.max"]
    assert tracking["f_c"]["max"] == rows[0]["tracking.f_c.max"]


def _cli_sweep(sweep: Path, folder: Path, *options: str) -> subprocess.Popen[str]:
    """``hybridtask sweep`` in its own process group, as a terminal runs it."""
    return subprocess.Popen(
        [sys.executable, "-c", "from hybridtask.cli import main; main()", "sweep", str(sweep),
         "-o", str(folder), *options],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
        start_new_session=True)


def _ctrl_c_after_the_first_point(proc: subprocess.Popen[str], folder: Path) -> str:
    """SIGINT to the sweep's process group (what Ctrl-C does) once a point is in
    points.jsonl; its stderr. The timeouts guard against a hang, they time nothing."""
    journal = folder / "points.jsonl"
    try:
        deadline = time.monotonic() + 120
        while not journal.exists() or len(journal.read_text().splitlines()) < 2:
            assert proc.poll() is None, "the sweep ended before it could be interrupted"
            assert time.monotonic() < deadline, "no point finished in 120 s"
            time.sleep(0.01)
        os.killpg(proc.pid, signal.SIGINT)
        _stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    assert proc.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr, stderr
    return stderr


def _kept(folder: Path) -> list[dict[str, object]]:
    return [json.loads(line) for line in (folder / "points.jsonl").read_text().splitlines()[1:]]


def _no_table(folder: Path) -> bool:
    return not any((folder / name).exists()
                   for name in ("results.parquet", "results.csv", "report.html"))


def test_ctrl_c_keeps_the_finished_points_and_a_rerun_gives_the_same_table(
        tmp_path: Path, door_table: tuple[Path, bytes]) -> None:
    _, csv = door_table
    folder = tmp_path / "out"
    stderr = _ctrl_c_after_the_first_point(
        _cli_sweep(DATA / "door_small.yaml", folder, "--jobs", "2"), folder)
    kept = _kept(folder)
    assert 1 <= len(kept) < 3 and "points are kept in" in stderr
    assert _no_table(folder)  # no table or report of part of the points
    result = run_sweep(DATA / "door_small.yaml", folder, jobs=1, report=False)
    assert result.ran == 3 - len(kept)
    assert (folder / "results.csv").read_bytes() == csv


def test_ctrl_c_ends_the_running_points_instead_of_waiting_for_them(tmp_path: Path) -> None:
    """Points 1 and 2 take seconds each: interrupted once point 0 is in, the sweep ends its
    workers, so neither writes its log (nor leaves its temporary file)."""
    folder = tmp_path / "out"
    stderr = _ctrl_c_after_the_first_point(
        _cli_sweep(DATA / "door_rates.yaml", folder, "--jobs", "2", "--keep-logs"), folder)
    kept = _kept(folder)
    assert [entry["index"] for entry in kept] == [0], kept
    assert "1 of 3 points are kept in" in stderr
    assert sorted(p.name for p in (folder / "logs").iterdir()) == [f"{kept[0]['hash']}.mcap"]
    assert _no_table(folder)


def _outcomes(folder: Path) -> dict[str, int]:
    """Points by outcome, counted from the table."""
    outcomes = pq.read_table(folder / "results.parquet").column("outcome").to_pylist()
    return {name: outcomes.count(name) for name in ("ok", "check failed", "invalid", "error")}


def test_exit_code_0_when_every_point_ran_to_its_checks(tmp_path: Path) -> None:
    result = cli_invoke("sweep", DATA / "door_one.yaml", "-o", tmp_path / "out", "--jobs", "1",
                        "--json")
    summary = json.loads(result.stdout)
    assert result.exit_code == 0 and summary["exit_code"] == 0, cli_output(result)
    assert summary["outcomes"] == _outcomes(tmp_path / "out")
    assert summary["outcomes"]["ok"] + summary["outcomes"]["check failed"] == 1
    assert summary["points"] == summary["ran"] == 1


def test_exit_code_1_when_a_point_is_invalid(tmp_path: Path, door_table: tuple[Path, bytes]
                                             ) -> None:
    folder, _ = door_table
    copy = tmp_path / "out"
    shutil.copytree(folder, copy)
    result = cli_invoke("sweep", DATA / "door_small.yaml", "-o", copy, "--json")
    summary = json.loads(result.stdout)
    assert result.exit_code == 1 and summary["exit_code"] == 1, cli_output(result)
    assert summary["outcomes"] == _outcomes(copy) and summary["outcomes"]["invalid"] == 1
    assert summary["ran"] == 0  # every point was in points.jsonl


def test_exit_code_1_when_a_point_raises(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                         ) -> None:
    def raises(job: worker_module.PointJob, row: dict[str, object]) -> list[str]:
        raise ZeroDivisionError("boom")

    monkeypatch.setattr(worker_module, "_run", raises)
    result = cli_invoke("sweep", DATA / "door_one.yaml", "-o", tmp_path / "out", "--jobs", "1")
    assert result.exit_code == 1, cli_output(result)
    text = " ".join(cli_output(result).split())
    assert "error 1" in text and "1 points did not run to their checks" in text
    assert _outcomes(tmp_path / "out") == {"ok": 0, "check failed": 0, "invalid": 0, "error": 1}


def test_the_maps_colour_scale_spans_the_points_that_passed() -> None:
    """A failed QP's torque ratio of 10⁶ (as on the base map's edge) is drawn in the top
    colour, not made the top of the scale."""
    from hybridtask.study.report import colour_range

    ratios = np.array([0.2, 0.35, 2.8e6, np.nan, 0.05])
    ok = np.array([True, True, False, False, False])
    assert colour_range(ratios, ok) == (0.2, 0.35)
    assert colour_range(ratios, np.zeros(5, bool)) == (0.05, 2.8e6)  # none passed: all
