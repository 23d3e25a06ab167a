"""Every input is a regular file within its stated size, every run within its work limit,
and every refusal is exit 2 with a message that names the file and the reason.

Cases that would hang on a regression (FIFOs) run in a subprocess with a timeout, so that
they fail instead of blocking the suite.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import cli_invoke, cli_output

from hybridtask.errors import TaskFileError
from hybridtask.model.robot import MAX_URDF_BYTES
from hybridtask.run.reference import MAX_STEPS
from hybridtask.taskfile import load_task
from hybridtask.taskfile.loader import MAX_FILE_BYTES
from hybridtask.taskfile.profiles import MAX_CSV_BYTES

ROOT = Path(__file__).resolve().parent.parent
SHORT = ROOT / "tests" / "data" / "compile_cli" / "crank_short.yaml"
URDF = ROOT / "tasks" / "robots" / "arm6.urdf"
HANG_TIMEOUT = 60  # [s] a command that blocks on a FIFO fails the test after this


@pytest.fixture
def ws(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """``t.yaml`` with its URDF in ``robots/`` and a CSV profile ``zero.csv``."""
    (tmp_path / "robots").mkdir()
    shutil.copy(URDF, tmp_path / "robots" / "arm6.urdf")
    (tmp_path / "zero.csv").write_text("t,value\n0,0\n1,0\n", encoding="utf-8")
    text = SHORT.read_text(encoding="utf-8").replace(
        "urdf: ../../../tasks/robots/arm6.urdf", "urdf: robots/arm6.urdf").replace(
        "  redundancy: {objective: min_torque}\n",
        "  force: {f_b: {csv: zero.csv}}\n  redundancy: {objective: min_torque}\n")
    (tmp_path / "t.yaml").write_text(text, encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _retarget(ws: Path, old: str, new: str, name: str = "u.yaml") -> Path:
    path = ws / name
    text = (ws / "t.yaml").read_text(encoding="utf-8")
    assert old in text
    path.write_text(text.replace(old, new), encoding="utf-8")
    return path


def _command(ws: Path, *args: object) -> subprocess.CompletedProcess[str]:
    """``hybridtask ARGS`` in a subprocess; a hang past HANG_TIMEOUT fails the test."""
    try:
        return subprocess.run(
            [sys.executable, "-c", "from hybridtask.cli import main; main()",
             *map(str, args)], capture_output=True, text=True, cwd=ws, check=False,
            timeout=HANG_TIMEOUT, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        pytest.fail(f"hybridtask {' '.join(map(str, args))} still ran after {HANG_TIMEOUT} s")


def _refused(result: object, *words: str) -> str:
    if isinstance(result, subprocess.CompletedProcess):
        code, text = result.returncode, result.stdout + result.stderr
    else:
        code, text = result.exit_code, cli_output(result)  # type: ignore[attr-defined]
    text = " ".join(text.split())
    assert code == 2, text
    for word in words:
        assert word in text, text
    assert "Traceback" not in text and "internal error" not in text
    return text


# -- special files ---------------------------------------------------------------------------


#: runs each command of argv[1] (a JSON list of argument lists) through the CLI in one process
#: and prints a JSON list of [exit code, output]: one interpreter start for every FIFO case
_FIFO_DRIVER = """
import json, sys
from typer.testing import CliRunner
from hybridtask.cli import app
def text(r):
    try:
        return r.output + r.stderr
    except ValueError:  # stderr not captured separately
        return r.output
runs = [CliRunner().invoke(app, args) for args in json.loads(sys.argv[1])]
print(json.dumps([[r.exit_code, text(r)] for r in runs]))
"""


def test_fifos_are_refused_without_blocking(ws: Path) -> None:
    """Every input path that is a FIFO is refused without opening it (which would block): the
    commands run in one subprocess, so that a hang fails the test after HANG_TIMEOUT."""
    os.mkfifo(ws / "pipe")
    cases = [
        (("validate", "pipe"), "task file pipe"),
        (("validate", _retarget(ws, "urdf: robots/arm6.urdf", "urdf: pipe")), "URDF file"),
        (("validate", _retarget(ws, "csv: zero.csv", "csv: pipe", "v.yaml")), "CSV file"),
        (("inspect", "pipe"), "MCAP log pipe"),
        (("simulate", "t.yaml", "--torques", "pipe", "-o", "R"), "MCAP log pipe"),
    ]
    argv = json.dumps([[str(a) for a in args] for args, _ in cases])
    try:
        done = subprocess.run([sys.executable, "-c", _FIFO_DRIVER, argv], capture_output=True,
                              text=True, cwd=ws, check=False, timeout=HANG_TIMEOUT,
                              stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        pytest.fail(f"a command on a FIFO still ran after {HANG_TIMEOUT} s: {argv}")
    assert done.returncode == 0, done.stdout + done.stderr
    results = json.loads(done.stdout)
    assert len(results) == len(cases)
    for (code, output), (args, what) in zip(results, cases, strict=True):
        text = " ".join(output.split())
        assert code == 2, (args, text)
        assert what in text and "is a FIFO (named pipe), not a regular file" in text, (args, text)
        assert "Traceback" not in text and "internal error" not in text, (args, text)


@pytest.mark.parametrize(("path", "what"), [
    ("/dev/zero", "is a character device, not a regular file"),
    (".", "is a directory, not a regular file"),
    ("missing.yaml", "task file not found: missing.yaml"),
])
def test_special_task_paths_are_named_for_what_they_are(path: str, what: str, ws: Path
                                                        ) -> None:
    _refused(cli_invoke("validate", path), what)


def test_a_urdf_that_is_a_directory_is_not_reported_missing(ws: Path) -> None:
    (ws / "robots" / "folder.urdf").mkdir()
    task = _retarget(ws, "arm6.urdf", "folder.urdf")
    text = _refused(cli_invoke("validate", task), "URDF file", "is a directory")
    assert "not found" not in text


def test_unusable_input_paths(ws: Path) -> None:
    os.symlink("loop_b", ws / "loop_a")
    os.symlink("loop_a", ws / "loop_b")
    _refused(cli_invoke("validate", "loop_a"), "loop_a", "loop of symbolic links")
    _refused(cli_invoke("inspect", "loop_a"), "loop_a", "loop of symbolic links")
    for bad, why in (("t\0.yaml", "NUL byte"), ("t\udcff.yaml", "lone surrogate")):
        with pytest.raises(TaskFileError, match=why):
            load_task(bad)
    task = _retarget(ws, "csv: zero.csv", 'csv: "bad\\0.csv"')
    _refused(cli_invoke("validate", task), "task.force.f_b.csv", "NUL byte")


# -- size caps -------------------------------------------------------------------------------


@pytest.mark.parametrize(("what", "limit"), [
    ("task", MAX_FILE_BYTES), ("urdf", MAX_URDF_BYTES), ("csv", MAX_CSV_BYTES)])
def test_size_caps_refuse_before_reading(what: str, limit: int, ws: Path) -> None:
    """A sparse file 1 GiB long is refused from its size alone (nothing is read)."""
    big = ws / "big"
    with open(big, "wb") as f:
        f.truncate(1 << 30)
    if what == "task":
        task = Path("big")
    elif what == "urdf":
        task = _retarget(ws, "urdf: robots/arm6.urdf", "urdf: big")
    else:
        task = _retarget(ws, "csv: zero.csv", "csv: big")
    _refused(cli_invoke("validate", task), "big", "1,073,741,824 bytes", f"at most {limit:,}")


# -- work limit ------------------------------------------------------------------------------


@pytest.mark.parametrize("args", [
    ("compile", "t.yaml", "--rate", "1e9", "-o", "x.mcap"),
    ("simulate", "t.yaml", "--duration", "1e9", "-o", "R"),
    ("simulate", "t.yaml", "--rate", "1000", "--substeps", "5000000", "-o", "R"),
], ids=["compile_rate", "simulate_duration", "simulate_substeps"])
def test_overrides_are_held_to_the_work_limit(args: tuple[str, ...], ws: Path) -> None:
    if "--rate" in args and args[0] == "simulate":
        args = tuple(a for a in args if a not in ("--rate", "1000"))
    _refused(cli_invoke(*args), f"{MAX_STEPS:,}", "--max-steps")
    assert sorted(os.listdir(ws)) == ["robots", "t.yaml", "zero.csv"]


def test_non_finite_overrides_are_refused(ws: Path) -> None:
    _refused(cli_invoke("simulate", "t.yaml", "--duration", "inf"), "--duration",
             "positive finite")
    _refused(cli_invoke("compile", "t.yaml", "--rate", "nan"), "--rate", "positive finite")


def test_the_task_itself_is_held_to_the_work_limit(ws: Path) -> None:
    task = _retarget(ws, "  rate: 1000\n", "  rate: 5.0e6\n")
    for command in ("validate", "compile"):
        text = _refused(cli_invoke(command, task), "u.yaml:", "task.rate", f"{MAX_STEPS:,}")
        assert "5e+06 Hz" in text
    # The limit is an option: the same task is refused under a limit one step too low.
    text = _refused(cli_invoke("validate", "t.yaml", "--max-steps", "1000"), "1,000",
                    "1001 integration steps")
    assert "task.rate" in text


# -- what reaches the terminal ---------------------------------------------------------------


def test_escape_sequences_from_the_input_are_escaped(ws: Path) -> None:
    text = (ws / "t.yaml").read_text(encoding="utf-8")
    (ws / "e.yaml").write_text(text + '"bad\\e[31mkey": 1\n', encoding="utf-8")
    result = cli_invoke("validate", "e.yaml")
    out = _refused(result, "bad\\x1b[31mkey")
    assert "\x1b" not in out
    weird = ws / "na\x1b]0;title\x07me.yaml"
    _refused(cli_invoke("validate", weird), "na\\x1b]0;title\\x07me.yaml")


# -- --json: always one JSON object ----------------------------------------------------------


@pytest.mark.parametrize("args", [
    ("validate", "missing.yaml"),
    ("compile", "missing.yaml"),
    ("simulate", "missing.yaml"),
    ("inspect", "t.yaml"),
    ("compile", "t.yaml", "--rate", "fast"),  # a usage error, reported by the parser
    ("simulate", "t.yaml", "--set", "m_c"),
], ids=["validate", "compile", "simulate", "inspect", "usage", "assignment"])
def test_json_errors_are_one_object(args: tuple[str, ...], ws: Path) -> None:
    done = _command(ws, *args, "--json")
    assert done.returncode == 2, done.stderr
    error = json.loads(done.stdout)["error"]
    assert error["kind"] == "invalid input" and error["exit_code"] == 2
    assert set(error) == {"kind", "exit_code", "message", "file", "line", "column", "field",
                          "reason"}
    assert error["message"] and error["reason"] in error["message"]


def test_json_error_with_a_location(ws: Path) -> None:
    task = _retarget(ws, "  rate: 1000\n", "  rate: fast\n")
    result = cli_invoke("validate", task, "--json")
    assert result.exit_code == 2
    error = json.loads(result.stdout)["error"]
    assert (error["file"], error["field"]) == (str(task), "task.rate")
    assert error["line"] == 49 and error["column"] == 9
