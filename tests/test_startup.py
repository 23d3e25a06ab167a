"""Start-up of the command line: --help and --version load none of the numerical libraries.

No wall time is asserted (``benchmarks/bench_startup.py`` measures it); the work is bounded
instead: which modules a fresh interpreter has imported when it is done.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

# The libraries the commands need and --help / --version must not load (pydantic: typer
# imports it to coerce an option whose value is not yet of its type).
HEAVY = ("casadi", "pinocchio", "osqp", "scipy", "matplotlib", "mcap", "numpy", "yaml",
         "jsonschema", "pydantic")

# Runs ``main()`` with the given arguments, then prints the top-level packages imported.
_PROBE = """
import json, sys
sys.argv = ["hybridtask", *sys.argv[1:]]
code = None
if sys.argv[1:] != ["--import-only"]:
    from hybridtask.cli import main
    try:
        main()
    except SystemExit as e:
        code = e.code
else:
    from hybridtask.cli import app
sys.stdout.flush()
print("\\nMODULES " + json.dumps({"code": code, "modules": sorted({m.split(".")[0]
                                                               for m in sys.modules})}))
"""


def _imported(*args: str) -> tuple[object, set[str], str]:
    """Exit code, the top-level modules imported, and stdout of ``hybridtask ARGS``."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": "100"}
    env.pop("HYBRIDTASK_DEBUG", None)
    run = subprocess.run([sys.executable, "-c", _PROBE, *args], capture_output=True,
                         text=True, env=env, cwd=ROOT, timeout=60)
    out, _, last = run.stdout.rpartition("\nMODULES ")
    assert last, run.stderr
    result = json.loads(last)
    return result["code"], set(result["modules"]), out


def test_importing_the_cli_loads_no_numerical_library() -> None:
    _, modules, _ = _imported("--import-only")
    assert not modules & set(HEAVY), sorted(modules & set(HEAVY))


@pytest.mark.parametrize("args", [("--version",), ("--help",), ("validate", "--help"),
                                  ("compile", "--help"), ("simulate", "--help"),
                                  ("inspect", "--help")])
def test_help_and_version_load_no_numerical_library(args: tuple[str, ...]) -> None:
    code, modules, out = _imported(*args)
    assert code == 0
    assert not modules & set(HEAVY), sorted(modules & set(HEAVY))
    if args == ("--version",):
        assert out.startswith("hybridtask ")
    else:
        assert "Usage:" in out and "--help" in out


def test_help_shows_the_default_step_limit_of_the_library() -> None:
    from hybridtask.run.reference import MAX_STEPS

    _, _, out = _imported("validate", "--help")
    assert f"[default: {MAX_STEPS}]" in " ".join(out.split())  # however the help wraps


def test_version_is_the_installed_one() -> None:
    from importlib.metadata import version

    import hybridtask

    _, _, out = _imported("--version")
    assert out.strip() == f"hybridtask {version('hybridtask')}" == \
        f"hybridtask {hybridtask.__version__}"
    with pytest.raises(AttributeError):
        _ = hybridtask.no_such_attribute  # type: ignore[attr-defined]


def test_a_command_still_loads_the_library_and_runs() -> None:
    code, modules, out = _imported("validate", "--json", str(ROOT / "tasks" / "door_closer.yaml"))
    assert code in (0, 1)
    assert {"numpy", "pinocchio", "casadi"} <= modules
    assert "checks" in json.loads(out)


# ---------------------------------------------------------------------------- the kernel cache

needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not available")


def _square(name: str, power: int = 2):
    import casadi as ca

    x = ca.SX.sym("x", 2)
    return ca.Function(name, [x], [x**power])


def _value(fn, x: list[float]) -> list[float]:
    import numpy as np

    return np.array(fn(np.array(x))).ravel().tolist()


def _fake_gcc(tmp_path: Path, body: str) -> str:
    """An executable standing in for gcc: ``body`` is shell; "$@" are gcc's arguments."""
    script = tmp_path / "fake-gcc"
    script.write_text(f"#!/bin/sh\n{body}\n")
    script.chmod(0o755)
    return str(script)


@needs_gcc
def test_functions_compile_in_parallel_into_the_cache_once(tmp_path: Path) -> None:
    from hybridtask.model.robot_terms import build_phases, compiled_functions

    fns = [_square("sq_a"), _square("sq_b", 3), _square("sq_c", 4)]
    phases: list[str] = []
    with build_phases(phases.append):
        compiled = compiled_functions(fns, cache_dir=tmp_path)
    assert phases == ["generating code", "compiling with gcc"]
    assert [_value(f, [2.0, 3.0]) for f in compiled] == [[4, 9], [8, 27], [16, 81]]
    assert all(f.is_a("External") for f in compiled)
    entries = sorted(p.name for p in tmp_path.iterdir())
    assert len(entries) == 3 and all(e.endswith(".so") for e in entries)  # no temporary left
    mtimes = [p.stat().st_mtime_ns for p in sorted(tmp_path.iterdir())]
    phases.clear()
    with build_phases(phases.append):
        again = compiled_functions(fns, cache_dir=tmp_path)
    assert phases == ["generating code"]  # all cached: gcc does not run
    assert [p.stat().st_mtime_ns for p in sorted(tmp_path.iterdir())] == mtimes
    assert [_value(f, [2.0, 3.0]) for f in again] == [[4, 9], [8, 27], [16, 81]]


@needs_gcc
def test_same_name_other_expression_gets_its_own_library(tmp_path: Path) -> None:
    from hybridtask.model.robot_terms import compiled_function

    square = compiled_function(_square("same_name"), cache_dir=tmp_path)
    cube = compiled_function(_square("same_name", 3), cache_dir=tmp_path)
    assert len(list(tmp_path.glob("same_name_*.so"))) == 2
    assert _value(square, [2.0, 3.0]) == [4, 9] and _value(cube, [2.0, 3.0]) == [8, 27]


@needs_gcc
def test_one_failing_build_falls_back_alone(tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    import hybridtask.model.robot_terms as rs

    gcc = shutil.which("gcc")
    fake = _fake_gcc(tmp_path, 'for a; do case $a in *.c) source=$a;; esac; done\n'
                               'if grep -q broken_fn "$source"; then echo "broken_fn: no" >&2; '
                               f'exit 1; fi\nexec {gcc} "$@"')
    monkeypatch.setattr(shutil, "which", lambda _name: fake)
    cache = tmp_path / "cache"
    with pytest.warns(RuntimeWarning, match=r"broken_fn: compiling with gcc failed: broken_fn"):
        good, bad = rs.compiled_functions([_square("good_fn"), _square("broken_fn")],
                                          cache_dir=cache)
    assert good.is_a("External") and not bad.is_a("External")
    assert _value(bad, [2.0, 3.0]) == [4, 9]  # CasADi's VM
    assert [p.name.split("_")[0] for p in cache.iterdir()] == ["good"]


def test_a_stuck_gcc_is_killed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import hybridtask.model.robot_terms as rs

    pid_file = tmp_path / "pid"
    fake = _fake_gcc(tmp_path, f'echo $$ > {pid_file}\nexec sleep 60')
    monkeypatch.setattr(shutil, "which", lambda _name: fake)
    monkeypatch.setattr(rs, "MAX_GCC_SECONDS", 0.5)
    fn = _square("stuck_fn")
    with pytest.warns(RuntimeWarning,
                      match=r"gcc took more than 0.5 s; evaluated by CasADi's virtual machine"):
        assert rs.compiled_function(fn, cache_dir=tmp_path / "cache") is fn
    with pytest.raises(ProcessLookupError):
        os.kill(int(pid_file.read_text()), 0)
    assert not any((tmp_path / "cache").iterdir())


def test_an_unwritable_cache_falls_back(tmp_path: Path) -> None:
    from hybridtask.model.robot_terms import compiled_function

    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    fn = _square("nowhere_fn")
    with pytest.warns(RuntimeWarning, match="nowhere_fn: compiling with gcc failed"):
        assert compiled_function(fn, cache_dir=blocker / "cache") is fn


@needs_gcc
def test_concurrent_processes_share_the_cache(tmp_path: Path) -> None:
    probe = ("import sys; sys.path.insert(0, sys.argv[2]); import casadi as ca;"
             "from hybridtask.model.robot_terms import compiled_function as c;"
             "x = ca.SX.sym('x', 2);"
             "f = c(ca.Function('shared_fn', [x], [ca.sin(x) * x]), cache_dir=sys.argv[1]);"
             "print(f.is_a('External'), float(f([1.0, 2.0])[1]))")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    runs = [subprocess.Popen([sys.executable, "-W", "error", "-c", probe, str(tmp_path),
                              str(ROOT)], stdout=subprocess.PIPE, text=True, env=env)
            for _ in range(3)]
    outputs = [r.communicate(timeout=120)[0].split() for r in runs]
    assert all(r.returncode == 0 for r in runs)
    assert all(o == ["True", repr(math.sin(2.0) * 2.0)] for o in outputs), outputs
    assert [p.suffix for p in tmp_path.iterdir()] == [".so"]


def test_sigterm_during_gcc_leaves_no_process_and_no_temporary(tmp_path: Path) -> None:
    import signal
    import time

    bin_dir, cache = tmp_path / "bin", tmp_path / "xdg"
    bin_dir.mkdir()
    pid_file = tmp_path / "pid"
    (bin_dir / "gcc").write_text(f"#!/bin/sh\necho $$ >> {pid_file}\nexec sleep 60\n")
    (bin_dir / "gcc").chmod(0o755)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "XDG_CACHE_HOME": str(cache),
           "PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}"}
    run = subprocess.Popen([sys.executable, "-c", "from hybridtask.cli import main; main()",
                            "compile", str(ROOT / "tasks" / "mass_on_rail.yaml"), "-o",
                            os.devnull], env=env, cwd=tmp_path, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    try:
        for _ in range(1200):  # until a gcc runs (at most 60 s)
            if pid_file.exists() or run.poll() is not None:
                break
            time.sleep(0.05)
        assert run.poll() is None, run.communicate()
        run.send_signal(signal.SIGTERM)
        _, err = run.communicate(timeout=60)
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode == 128 + signal.SIGTERM, err
    assert "interrupted (SIGTERM)" in err
    for pid in pid_file.read_text().split():
        with pytest.raises(ProcessLookupError):
            os.kill(int(pid), 0)
    assert list((cache / "hybridtask").iterdir()) == []


def test_the_steps_least_norm_solve_of_a_singular_matrix_is_inf_not_an_error() -> None:
    """The step's graph is MX, whose own solve raises on a singular matrix; it must not."""
    import casadi as ca
    import numpy as np

    from hybridtask.run.step_kernels import _least_norm

    for rows in (2, 1):  # square, and wide (J Jᵀ solved)
        J, v = ca.MX.sym("J", rows, 2), ca.MX.sym("v", rows)
        fn = ca.Function("f", [J, v], [_least_norm(J, v)])
        out = np.array(fn(np.zeros((rows, 2)), np.ones(rows))).ravel()
        assert not np.isfinite(out).all()
        good = np.array(fn(np.eye(rows, 2) * 2.0, np.ones(rows))).ravel()
        np.testing.assert_allclose(good, [0.5, 0.5][:rows] + [0.0] * (2 - rows))
