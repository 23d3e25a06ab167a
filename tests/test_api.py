"""The Python API: the README's example as written, load_task from text and mappings, the
arrays of compile equal to its log's, and export."""

from __future__ import annotations

import csv
import json
import os
import re
from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers import cli_invoke

import hybridtask

ROOT = Path(__file__).resolve().parent.parent
SHORT = ROOT / "tests" / "data" / "compile_cli" / "crank_short.yaml"


def test_the_public_names_are_a_small_sorted_all() -> None:
    assert hybridtask.__all__ == sorted(hybridtask.__all__)
    assert dir(hybridtask) == sorted(hybridtask.__all__)
    for name in hybridtask.__all__:
        assert getattr(hybridtask, name) is not None
    with pytest.raises(AttributeError, match="its API: HybridTaskError"):
        _ = hybridtask.compile_task


def test_the_readme_example_runs_as_written(tmp_path: Path, monkeypatch) -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text[text.index("## Python API"):]
    code = re.search(r"```python\n(.*?)```", section, re.DOTALL)
    assert code is not None
    (tmp_path / "tasks").symlink_to(ROOT / "tasks")
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {}
    exec(compile(code.group(1), "README.md", "exec"), namespace)
    assert (tmp_path / "out" / "crank.mcap").is_file()
    assert namespace["u"].shape == (4001, 6)  # type: ignore[attr-defined]
    run = namespace["run"]
    assert namespace["errors"].shape == (1001,)  # type: ignore[attr-defined]
    json.dumps(namespace["doc"], allow_nan=False)
    # The table of the arrays names what a Trajectory and a SimulationResult have.
    table = section[section.index("| array |"):section.index("\n\n", section.index("| array |"))]
    names = re.findall(r"`(\w+)(?:\[name\])?`", table.split("\n", 2)[2])
    arrays = [n for n in names if not n.endswith("_units")]
    assert len(arrays) >= 12, names
    for name in arrays:
        assert hasattr(run.trajectory, name), name  # type: ignore[attr-defined]
    for name in (n for n in arrays if n not in ("lambda_A", "lambda_R", "checks")):
        assert getattr(run, name) is not None, name


@pytest.fixture(scope="module")
def short(tmp_path_factory: pytest.TempPathFactory):
    """crank_short compiled once, with its arrays and its log."""
    log = tmp_path_factory.mktemp("api") / "short.mcap"
    return hybridtask.compile(SHORT, log, arrays=True), log


def test_compile_s_arrays_equal_its_log_s(short) -> None:
    result, log = short
    mine, back = result.trajectory, hybridtask.read_log(log)
    assert len(mine) == result.samples == len(back)
    np.testing.assert_allclose(back.t, mine.t, rtol=0, atol=0.5e-9)  # the log's times are [ns]
    for name in ("q", "qdot", "qddot", "u", "s", "sdot", "sddot", "lambda_A", "lambda_R", "F"):
        np.testing.assert_array_equal(getattr(back, name), getattr(mine, name), err_msg=name)
    assert back.checks.keys() == mine.checks.keys()
    for name, values in mine.checks.items():
        np.testing.assert_array_equal(back.checks[name], values, err_msg=name)
    for name in ("joint_names", "joint_units", "coordinate_names", "coordinate_units",
                 "active_names", "reaction_names", "force_units"):
        assert getattr(back, name) == getattr(mine, name), name
    assert mine.coordinate_units == ("rad", "rad") and mine.force_units[0] == "N"
    # a compile without arrays keeps memory flat: no arrays
    assert hybridtask.compile(SHORT).trajectory is None


def test_load_task_from_text_and_from_a_mapping() -> None:
    text = SHORT.read_text(encoding="utf-8")
    base = SHORT.parent
    from_file = hybridtask.load_task(SHORT)
    from_text = hybridtask.load_task(text, base=base)
    from_mapping = hybridtask.load_task(yaml.safe_load(text), base=base)
    for task in (from_text, from_mapping):
        assert task.parameters == from_file.parameters
        assert task.robot.urdf == from_file.robot.urdf
    broken = text.replace("rate: 1000", "rate: fast")
    with pytest.raises(hybridtask.TaskFileError) as e:
        hybridtask.load_task(broken, base=base)
    assert e.value.location is not None and e.value.location.file.endswith("<string>")
    assert "task.rate" in str(e.value) and len(str(e.value)) < 400  # not the whole YAML


def test_validate_takes_yaml_text() -> None:
    text = SHORT.read_text(encoding="utf-8").replace("../../../tasks/", f"{ROOT}/tasks/")
    report = hybridtask.validate(text, path_rate=50)
    assert report.task == hybridtask.load_task(SHORT).name


@pytest.mark.parametrize("fmt", ["npz", "csv", "parquet"])
def test_export_gives_the_arrays_with_units_the_same_bytes_each_time(fmt, short,
                                                                     tmp_path: Path) -> None:
    result, log = short
    out = tmp_path / f"short.{fmt}"
    first = cli_invoke("export", log, "--format", fmt, "-o", out, "--json")
    assert first.exit_code == 0, first.output
    data = out.read_bytes()
    again = cli_invoke("export", log, "--format", fmt, "-o", out)  # its own file: replaced
    assert again.exit_code == 0, again.output
    assert out.read_bytes() == data
    trajectory = result.trajectory
    if fmt == "npz":
        columns = dict(np.load(out))
        assert "hybridtask" in str(columns.pop("generator"))
    elif fmt == "csv":
        with out.open(encoding="utf-8") as f:
            assert f.readline().startswith("# generated by hybridtask")
            rows = list(csv.reader(f))
        columns = {name: np.array([float(r[j]) for r in rows[1:]])
                   for j, name in enumerate(rows[0])}
    else:
        import pyarrow.parquet as pq

        columns = {k: np.asarray(v) for k, v in pq.read_table(out).to_pydict().items()}
    np.testing.assert_array_equal(columns["u.shoulder_pan_joint [N·m]"], trajectory.u[:, 0])
    np.testing.assert_array_equal(columns["F.fz [N]"], trajectory.F[:, 2])
    np.testing.assert_array_equal(columns["s.s_D [rad]"], trajectory.s[:, 1])
    assert "q.wrist_3_joint [rad]" in columns and "check.cond_Q" in columns


def test_export_never_replaces_a_file_it_did_not_write(short, tmp_path: Path) -> None:
    _, log = short
    mine = tmp_path / "notes.csv"
    mine.write_text("my notes\n", encoding="utf-8")
    result = cli_invoke("export", log, "--format", "csv", "-o", mine)
    assert result.exit_code == 2 and mine.read_text(encoding="utf-8") == "my notes\n"
    unknown = cli_invoke("export", log, "--format", "xlsx", "-o", tmp_path / "x.xlsx")
    assert unknown.exit_code == 2 and "npz, csv, parquet" in unknown.output
    assert not os.path.exists(tmp_path / "x.xlsx")


def test_a_lifted_torque_limit_is_json_ready(tmp_path: Path) -> None:
    # Was: `checks: {torque_limits: false}` makes torque_limit_ratio's tolerance inf, which
    # CheckResult.to_dict passed on as a float: `hybridtask compile --json` ended in a
    # traceback (ValueError: Out of range float values are not JSON compliant).
    text = SHORT.read_text(encoding="utf-8").replace("torque_limits: true", "torque_limits: false")
    task = hybridtask.load_task(text, base=SHORT.parent)
    result = hybridtask.compile(task, rate=100)
    doc = json.loads(json.dumps(result.to_dict(), allow_nan=False))
    ratio = next(c for c in doc["checks"] if c["name"] == "torque_limit_ratio")
    assert ratio["tolerance"] == "inf" and ratio["passed"] is True
    assert ratio["value"] == max(float(p / lim) for p, lim in zip(
        result.peak_torque, result.effort_limit, strict=True))
