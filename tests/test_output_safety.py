"""A user's files are sacred: what compile and simulate may write over, and what they refuse.

Every case runs the command line on a small workspace (a task file, its URDF and a CSV
profile) and checks the exit code, that the message names the file and the reason, and
that every file of the workspace is byte-identical afterwards.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import stat
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from helpers import cli_invoke, cli_output

from hybridtask.errors import TaskFileError
from hybridtask.log import read_log
from hybridtask.outputs import plan_output, written_by_hybridtask

ROOT = Path(__file__).resolve().parent.parent
SHORT = ROOT / "tests" / "data" / "compile_cli" / "crank_short.yaml"
URDF = ROOT / "tasks" / "robots" / "arm6.urdf"
RATE = ("--rate", "100")  # 101 samples: the cheapest run that writes a complete log
RAN = (0, 1)  # the run finished and wrote its outputs (some checks fail at such low rates)


def _task_text() -> str:
    text = SHORT.read_text(encoding="utf-8")
    text = text.replace("urdf: ../../../tasks/robots/arm6.urdf", "urdf: robots/arm6.urdf")
    return text.replace("  redundancy: {objective: min_torque}\n",
                        "  force: {f_b: {csv: zero.csv}}\n  redundancy: {objective: min_torque}\n")


@pytest.fixture
def ws(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A workspace: ``t.yaml``, ``robots/arm6.urdf`` and ``zero.csv``; the current folder."""
    (tmp_path / "robots").mkdir()
    shutil.copy(URDF, tmp_path / "robots" / "arm6.urdf")
    (tmp_path / "zero.csv").write_text("t,value\n0,0\n1,0\n", encoding="utf-8")
    (tmp_path / "t.yaml").write_text(_task_text(), encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _digests(folder: Path) -> dict[str, str]:
    """Every regular file below ``folder`` and its SHA-256."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and not p.is_symlink()}


def _refused(result: object, *words: str) -> None:
    text = " ".join(cli_output(result).split())  # type: ignore[arg-type]
    assert result.exit_code == 2, text  # type: ignore[attr-defined]
    for word in words:
        assert word in text, text
    assert "Traceback" not in text


@pytest.mark.parametrize(("output", "names"), [
    ("t.yaml", "t.yaml"),
    ("{ws}/t.yaml", "t.yaml"),
    ("robots/../t.yaml", "t.yaml"),
    ("robots/arm6.urdf", "arm6.urdf"),
    ("zero.csv", "zero.csv"),
    ("link.mcap", "link.mcap"),  # a symbolic link to the task file
    ("hard.mcap", "hard.mcap"),  # a hard link to the URDF
], ids=["task", "task_absolute", "task_other_spelling", "urdf", "csv", "symlink", "hardlink"])
def test_compile_never_writes_over_an_input(output: str, names: str, ws: Path) -> None:
    os.symlink("t.yaml", ws / "link.mcap")
    os.link(ws / "robots" / "arm6.urdf", ws / "hard.mcap")
    before = _digests(ws)
    result = cli_invoke("compile", "t.yaml", "-o", output.format(ws=ws), *RATE)
    _refused(result, names, "is an input of this run")
    assert _digests(ws) == before
    assert (ws / "link.mcap").is_symlink()


def test_compile_of_a_task_named_mcap_keeps_it(ws: Path) -> None:
    """The default output is the input's name with .mcap: here the input itself."""
    (ws / "t.yaml").rename(ws / "t.mcap")
    before = _digests(ws)
    _refused(cli_invoke("compile", "t.mcap", *RATE), "t.mcap", "is an input of this run")
    assert _digests(ws) == before


def test_simulate_never_writes_over_its_torques(ws: Path) -> None:
    assert cli_invoke("compile", "t.yaml", "-o", "D/simulation.mcap").exit_code in RAN
    before = _digests(ws)
    result = cli_invoke("simulate", "t.yaml", "--torques", "D/simulation.mcap", "-o", "D")
    _refused(result, "simulation.mcap", "is an input of this run")
    assert _digests(ws) == before


def test_a_file_hybridtask_did_not_write_needs_force(ws: Path) -> None:
    (ws / "notes.mcap").write_bytes(b"my notes")
    before = _digests(ws)
    _refused(cli_invoke("compile", "t.yaml", "-o", "notes.mcap", *RATE), "notes.mcap",
             "was not written by hybridtask", "--force")
    assert _digests(ws) == before
    assert cli_invoke("compile", "t.yaml", "-o", "notes.mcap", "--force", *RATE).exit_code in RAN
    assert read_log(ws / "notes.mcap").topics["/checks"] == 101


def test_force_never_replaces_an_input(ws: Path) -> None:
    before = _digests(ws)
    _refused(cli_invoke("compile", "t.yaml", "-o", "t.yaml", "--force", *RATE), "input")
    assert _digests(ws) == before


def test_a_previous_hybridtask_output_is_replaced(ws: Path) -> None:
    assert cli_invoke("compile", "t.yaml", "-o", "x.mcap", *RATE).exit_code in RAN
    assert written_by_hybridtask(ws / "x.mcap")
    assert cli_invoke("compile", "t.yaml", "-o", "x.mcap", "--rate", "50").exit_code in RAN
    assert read_log(ws / "x.mcap").topics["/checks"] == 51


def test_a_previous_report_is_replaced_and_a_foreign_one_refused(ws: Path) -> None:
    args = ("simulate", "t.yaml", "--duration", "0.2", "-o", "R")
    assert cli_invoke(*args).exit_code in RAN
    report = sorted(os.listdir(ws / "R"))
    assert all(written_by_hybridtask(ws / "R" / name) for name in report), report
    assert cli_invoke(*args).exit_code in RAN
    (ws / "R" / "report.html").write_text("<html>my page</html>", encoding="utf-8")
    before = _digests(ws)
    _refused(cli_invoke(*args), "report.html", "was not written by hybridtask")
    assert _digests(ws) == before


@pytest.mark.parametrize("kind", ["fifo", "folder", "char_device"])
def test_special_files_are_never_replaced(kind: str, ws: Path) -> None:
    if kind == "fifo":
        os.mkfifo(ws / "out.mcap")
        target, words = ws / "out.mcap", ("FIFO",)
    elif kind == "folder":
        (ws / "out.mcap").mkdir()
        target, words = ws / "out.mcap", ("directory",)
    else:
        target, words = Path("/dev/zero"), ("character device",)
    mode = os.stat(target).st_mode
    _refused(cli_invoke("compile", "t.yaml", "-o", target, "--force", *RATE), str(target),
             *words, "replaces only a regular file")
    assert os.stat(target).st_mode == mode


def test_summary_json_that_is_a_folder_is_refused(ws: Path) -> None:
    (ws / "R" / "summary.json").mkdir(parents=True)
    _refused(cli_invoke("simulate", "t.yaml", "--duration", "0.2", "-o", "R"),
             "summary.json", "directory")
    assert os.listdir(ws / "R") == ["summary.json"]


def test_dev_null_writes_nothing(ws: Path) -> None:
    before = _digests(ws)
    assert cli_invoke("compile", "t.yaml", "-o", os.devnull, *RATE).exit_code in RAN
    assert cli_invoke("simulate", "t.yaml", "--duration", "0.2", "-o", os.devnull
                      ).exit_code in RAN
    assert _digests(ws) == before
    assert stat.S_ISCHR(os.stat(os.devnull).st_mode)


def test_long_names(ws: Path) -> None:
    long_ok = "a" * 245 + ".mcap"  # its temporary file's name must not exceed 255 bytes
    assert cli_invoke("compile", "t.yaml", "-o", long_ok, *RATE).exit_code in RAN
    assert (ws / long_ok).is_file()
    _refused(cli_invoke("compile", "t.yaml", "-o", "b" * 300 + ".mcap", *RATE), "too long")
    assert sorted(os.listdir(ws)) == sorted([long_ok, "robots", "t.yaml", "zero.csv"])


def test_unusable_output_paths(ws: Path) -> None:
    os.symlink("loop_b", ws / "loop_a")
    os.symlink("loop_a", ws / "loop_b")
    _refused(cli_invoke("compile", "t.yaml", "-o", "loop_a", *RATE), "loop_a",
             "loop of symbolic links")
    for bad, why in (("x\0.mcap", "NUL"), ("x\udcff.mcap", "surrogate")):
        with pytest.raises(TaskFileError, match=why):
            plan_output(bad, ())


@pytest.fixture
def tiny_disk(tmp_path: Path) -> Iterator[Path]:
    """A 192 KiB tmpfs (root only): too small for a compiled log."""
    if os.geteuid() != 0 or not shutil.which("mount"):
        pytest.skip("mounting a tmpfs needs root")
    disk = tmp_path / "disk"
    disk.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=192k", "tmpfs", str(disk)],
                          capture_output=True, check=False)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.decode(errors='replace')}")
    try:
        yield disk
    finally:
        subprocess.run(["umount", str(disk)], check=False)


def test_disk_full_is_an_input_error_and_leaves_nothing(ws: Path, tiny_disk: Path) -> None:
    _refused(cli_invoke("compile", "t.yaml", "-o", tiny_disk / "x.mcap"), "x.mcap",
             "No space left on device")
    _refused(cli_invoke("simulate", "t.yaml", "--duration", "0.5", "-o", tiny_disk / "R"),
             "No space left on device")
    leftovers = [str(p.relative_to(tiny_disk)) for p in tiny_disk.rglob("*") if p.is_file()]
    assert leftovers == []


def test_simulate_interrupted_leaves_no_folder(ws: Path) -> None:
    """SIGTERM while the simulation log is written: exit 143, no file, no empty folder."""
    proc = subprocess.Popen(
        [sys.executable, "-c", "from hybridtask.cli import main; main()", "simulate", "t.yaml",
         "--duration", "30", "-o", "R"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, cwd=ws)
    try:
        deadline = time.monotonic() + 90
        while not (ws / "R").is_dir() or not any(n.endswith(".tmp") for n in
                                                 os.listdir(ws / "R")):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no temporary file after 90 s"
            time.sleep(0.02)
        proc.send_signal(signal.SIGTERM)
        _out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert "interrupted (SIGTERM)" in err and "Traceback" not in err
    assert not (ws / "R").exists()


def test_an_interrupt_is_held_back_in_a_deferred_block_and_never_lost(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The signal handler's interrupt inside ``signals_deferred`` (delivered through another
    thread, run inside an SDK callback) is raised when the block ends; one a library
    swallowed is raised again at the loops' next checkpoint."""
    from hybridtask import outputs

    monkeypatch.setattr(outputs, "_held", {"depth": 0, "pending": 0, "received": 0})
    outputs.raise_if_interrupted()  # nothing received: no effect
    ran = []
    with pytest.raises(KeyboardInterrupt), outputs.signals_deferred():
        with outputs.signals_deferred():
            outputs.interrupt()  # held back until the outermost block ends
            ran.append("inner")
        ran.append("outer")
    assert ran == ["inner", "outer"]
    with pytest.raises(KeyboardInterrupt):
        outputs.raise_if_interrupted()
