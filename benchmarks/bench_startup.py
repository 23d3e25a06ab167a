"""Benchmark of the command line's start-up and of a first compile with an empty cache.

A script, not a test. By default it times, in fresh interpreters, ``hybridtask --version``,
``--help`` and ``validate --help`` (median and fastest of ``--runs`` runs each).

With ``--cold`` it times instead the first ``compile`` of a task (default
``tasks/crank_free_knob.yaml``, no output file) with an empty kernel cache (a new
``XDG_CACHE_HOME``), each run in a fresh interpreter, split into

- code generation: CasADi writing the C source of the fused kernels [s];
- gcc: compiling the libraries not cached [s, wall], and the CPU time of the gcc processes
  (the work; it does not depend on what else runs on the machine);
- the rest: loading the task, building the symbolic functions, the samples [s];

then the warm compile (the same cache again) and each kernel's time per call [µs] (its
evaluation at the last state of the run, through the buffer interface, fastest of 7 × 2000).
Each configuration of gcc flags and parallel jobs runs ``--repeats`` times, interleaved;
the default pair is the former one (``-O2``, one gcc at a time) and the current one (``-O1``,
one gcc per core).

Usage::

    python benchmarks/bench_startup.py [--runs 15]
    python benchmarks/bench_startup.py --cold [--task tasks/crank_free_knob.yaml]
        [--repeats 3] [--config=-O2:1 --config=-O1:0 ...]

A configuration is ``FLAGS:JOBS`` (JOBS 0: one gcc per core).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CLI = "from hybridtask.cli import main; main()"
DEFAULT_CONFIGS = ("-O2:1", "-O1:0")

# One cold compile then one warm compile in a fresh interpreter; prints one JSON line.
_COLD_CHILD = r"""
import json, resource, sys, time
flags, jobs, task = sys.argv[1].split(), int(sys.argv[2]), sys.argv[3]
import hybridtask.model.buffered as buffered
import hybridtask.model.robot_terms as rs
from hybridtask.commands.compile import compile_task

rs._CFLAGS = (*flags, "-shared", "-fPIC")
if jobs:
    rs._jobs = lambda: jobs
spent = {"generation": 0.0, "gcc": 0.0, "gcc_cpu": 0.0}
def children_cpu():
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime
def timed(key, fn):
    def wrapper(*args, **kwargs):
        start, cpu = time.perf_counter(), children_cpu()
        try:
            return fn(*args, **kwargs)
        finally:
            spent[key] += time.perf_counter() - start
            if key == "gcc":
                spent["gcc_cpu"] += children_cpu() - cpu
    return wrapper
rs._generate = timed("generation", rs._generate)
rs._compile_missing = timed("gcc", rs._compile_missing)
calls = []
init = buffered.BufferedFunction.__init__
def keep(self, fn):
    init(self, fn)
    calls.append(self)
buffered.BufferedFunction.__init__ = keep

start = time.perf_counter()
result = compile_task(task)
cold = time.perf_counter() - start
first = dict(spent)
start = time.perf_counter()
compile_task(task)
warm = time.perf_counter() - start
kernels = {}
for call in calls:
    name = call.fn.name()
    if name in ("zoh_rk4_step", "hybrid_law_sample") and call.fn.is_a("External"):
        best = float("inf")
        for _ in range(7):
            start = time.perf_counter()
            for _ in range(2000):
                call._eval()
            best = min(best, (time.perf_counter() - start) / 2000)
        kernels[name] = min(kernels.get(name, best), best) * 1e6
print(json.dumps({"cold": cold, "warm": warm, "generation": first["generation"],
                  "gcc": first["gcc"], "gcc_cpu": first["gcc_cpu"], "samples": result.samples,
                  "kernels_us": kernels}))
"""


def _environment(**extra: str) -> dict[str, str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT), **extra}
    env.pop("HYBRIDTASK_DEBUG", None)
    return env


def startup(runs: int) -> None:
    """Median and fastest wall time of --version, --help and validate --help."""
    env = _environment(COLUMNS="100")
    print(f"start-up, {runs} runs each (fresh interpreter, {sys.executable})")
    for args in (["--version"], ["--help"], ["validate", "--help"]):
        times = []
        for _ in range(runs):
            start = time.perf_counter()
            subprocess.run([sys.executable, "-c", CLI, *args], env=env, cwd=ROOT, check=True,
                           capture_output=True, timeout=60)
            times.append(time.perf_counter() - start)
        print(f"  hybridtask {' '.join(args):16s} median {statistics.median(times):.3f} s  "
              f"fastest {min(times):.3f} s")


def cold(task: Path, configs: list[str], repeats: int) -> None:
    """The first compile of ``task`` with an empty cache, per configuration of gcc."""
    runs: dict[str, list[dict]] = {c: [] for c in configs}
    for _ in range(repeats):
        for config in configs:
            flags, _, jobs = config.rpartition(":")
            with tempfile.TemporaryDirectory(prefix="bench_startup_") as cache:
                out = subprocess.run([sys.executable, "-c", _COLD_CHILD, flags, jobs or "0",
                                      str(task)], env=_environment(XDG_CACHE_HOME=cache),
                                     cwd=ROOT, check=True, capture_output=True, text=True,
                                     timeout=1800)
            runs[config].append(json.loads(out.stdout.strip().splitlines()[-1]))
    print(f"cold cache: first compile of {task.name} ({runs[configs[0]][0]['samples']} samples),"
          f" median of {repeats} runs; {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}")
    for config in configs:
        r = runs[config]

        def med(key: str, r: list[dict] = r) -> float:
            return statistics.median(x[key] for x in r)

        rest = statistics.median(x["cold"] - x["generation"] - x["gcc"] for x in r)
        names = sorted({k for x in r for k in x["kernels_us"]})
        kernels = "  ".join(f"{n} {min(x['kernels_us'][n] for x in r):.2f} µs" for n in names)
        flags, _, jobs = config.rpartition(":")
        print(f"  gcc {flags} jobs {jobs if jobs not in ('', '0') else 'per core'}: "
              f"cold {med('cold'):.2f} s = generation {med('generation'):.2f} s + gcc "
              f"{med('gcc'):.2f} s (gcc CPU {med('gcc_cpu'):.2f} s) + rest {rest:.2f} s; warm "
              f"{med('warm'):.2f} s; {kernels}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=15)
    parser.add_argument("--cold", action="store_true")
    parser.add_argument("--task", type=Path, default=ROOT / "tasks" / "crank_free_knob.yaml")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--config", action="append", help="FLAGS:JOBS, e.g. '-O2:1'")
    args = parser.parse_args()
    if args.cold:
        cold(args.task.resolve(), args.config or list(DEFAULT_CONFIGS), args.repeats)
    else:
        startup(args.runs)


if __name__ == "__main__":
    main()
