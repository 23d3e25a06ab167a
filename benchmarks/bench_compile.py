"""Benchmark of ``hybridtask compile`` (the targets of issue 8). A script, not a test.

For each task it measures, in one run:

- compile throughput [samples/s], in ``--rounds`` rounds over all tasks in turn:
  ``compile_task`` without output and with the MCAP log
  written to a temporary folder, end to end (setup included) and per sample in the steady
  state (between the first and the last progress callback);
- the Python-call floor per sample, timed just before the task's compiles in every round:
  5 × (one ``RobotModel.terms(q, q̇)`` — Pinocchio's computeAllTerms, frame Jacobian and
  classical J̇q̇ — and one 6×6 ``np.linalg.solve``), the law's evaluation and the four of
  an RK4 step, timed with ``time.perf_counter`` over ≥ 2000 repetitions at states of the
  compiled trajectory (read back from its MCAP log);
- the ratio of the steady-state time per sample to that floor, within each round; the
  medians of the rounds are reported (and the range of the crank's ratio with its log);
- with ``--hour``: the crank task held for one hour at its rate (3.6 M samples at 1 kHz)
  compiled with the MCAP log in a fresh process: wall time, peak RSS, MCAP bytes;
- peak memory (maxrss growth over the compile, each in a fresh ``python -c`` subprocess) for
  the task and for the same task ``--long-factor`` times longer (profiles hold their last
  values), both written to MCAP: it must stay flat.

Usage::

    python benchmarks/bench_compile.py [--tasks crank_free_knob door_closer ...]
        [--long-factor 10] [--memory-rate 250] [--repeats 2000] [--json]

The memory runs use ``--memory-rate`` (default 250 Hz; 0: the task's own rate) so that the
10× runs stay short: what is measured is memory against the number of samples.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from hybridtask import __version__
from hybridtask.commands.compile import compile_task
from hybridtask.log import log_arrays, read_log
from hybridtask.model.system import build_system
from hybridtask.run.reference import task_profiles
from hybridtask.taskfile import load_task

ROOT = Path(__file__).resolve().parent.parent
TASKS = ROOT / "tasks"

# Run in a fresh interpreter: maxrss is then this compile's, not the benchmark's.
_MEMORY_PROBE = textwrap.dedent("""
    import dataclasses, json, resource, sys, tempfile, time, tracemalloc
    from pathlib import Path
    from hybridtask.commands.compile import compile_task
    from hybridtask.model.environment import EnvironmentModel
    from hybridtask.run.reference import task_profiles
    from hybridtask.taskfile import load_task

    def status(key):  # VmRSS / VmHWM [KiB] (Linux), else maxrss
        try:
            with open("/proc/self/status") as f:
                for line in f:
                    if line.startswith(key + ":"):
                        return int(line.split()[1])
        except OSError:
            pass
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss

    def reset_peak():  # VmHWM := VmRSS (Linux >= 4.0); False if not possible
        try:
            with open("/proc/self/clear_refs", "w") as f:
                f.write("5")
            return True
        except OSError:
            return False

    path, factor, rate, trace = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
    task = load_task(Path(path))
    env = EnvironmentModel(task.environment, task.parameters)
    duration = task_profiles(task, env).duration * factor
    task = dataclasses.replace(task, task=dataclasses.replace(task.task, duration=duration))
    rate = rate if rate > 0 else task.task.rate
    del env
    exact = reset_peak()
    before = status("VmRSS") if exact else status("VmHWM")
    if trace == "1":
        tracemalloc.start()
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "long.mcap"
        start = time.perf_counter()
        result = compile_task(task, out, rate=rate)
        elapsed = time.perf_counter() - start
        size = out.stat().st_size
    traced = tracemalloc.get_traced_memory()[1] if trace == "1" else None
    peak = status("VmHWM")
    print(json.dumps({"samples": result.samples, "duration": duration, "rate": rate,
                      "rss_before_kib": before, "rss_peak_kib": peak,
                      "growth_kib": peak - before, "peak_reset": exact,
                      "tracemalloc_peak_kib": None if traced is None else traced / 1024,
                      "mcap_bytes": size, "elapsed": elapsed}))
""")


def task_files(names: Sequence[str] | None) -> list[Path]:
    """The built-in tasks, or those named (file stem or path)."""
    if not names:
        return sorted(TASKS.glob("*.yaml"))
    out = []
    for name in names:
        p = Path(name)
        if not p.suffix:
            p = TASKS / f"{name}.yaml"
        if not p.is_file():
            raise SystemExit(f"no task file {p}")
        out.append(p)
    return out


class _Clock:
    """A progress callback (once a block) that timestamps the first and the last block."""

    def __init__(self) -> None:
        self.first = self.last = 0.0
        self.done_first = self.done_last = 0

    def __call__(self, done: int, total: int) -> None:
        now = time.perf_counter()
        if not self.done_first:
            self.first, self.done_first = now, done
        self.last, self.done_last = now, done


def time_compile(path: Path, output: Path | None) -> dict[str, Any]:
    """One compile: end-to-end and steady-state rates."""
    clock = _Clock()
    start = time.perf_counter()
    result = compile_task(path, output, progress=clock)
    total = time.perf_counter() - start
    per_sample = (clock.last - clock.first) / max(clock.done_last - clock.done_first, 1)
    out = {"samples": result.samples, "rate": result.rate, "seconds": total,
           "samples_per_second": result.samples / total,
           "setup_seconds": clock.first - start,
           "steady_us_per_sample": 1e6 * per_sample,
           "steady_samples_per_second": 1.0 / per_sample if per_sample > 0 else float("inf"),
           "passed": result.passed}
    if output is not None:
        out["mcap_bytes"] = output.stat().st_size
    return out


def _states(log_path: Path, count: int) -> tuple[np.ndarray, ...]:
    """Up to ``count`` states (q, q̇, s, ṡ) evenly spaced along the compiled trajectory."""
    log = read_log(log_path)
    js = log_arrays(log, "/joint_states", ["joints.position", "joints.velocity"])
    env = log_arrays(log, "/environment/state", ["s", "s_dot"])
    n = len(js["joints.position"])
    idx = np.unique(np.linspace(0, n - 1, min(count, n)).round().astype(int))
    return (js["joints.position"][idx], js["joints.velocity"][idx], env["s"][idx],
            env["s_dot"][idx])


class Floor:
    """The Python-call floor of a task at its own states: built once, timed in every round."""

    def __init__(self, path: Path, log_path: Path) -> None:
        system = build_system(load_task(path))
        self.robot, self.env = system.robot, system.environment
        self.q, self.qd, self.s, self.sd = _states(log_path, 200)
        rng = np.random.default_rng(0)
        # A 6×6 system like (25)'s Q: J B⁻¹ Jᵀ at the state, made well conditioned.
        self.mats, self.rhs = [], []
        for q, qd in zip(self.q, self.qd, strict=True):
            rt = self.robot.terms(q, qd)
            self.mats.append(rt.J @ np.linalg.solve(rt.B, rt.J.T) + np.eye(6))
            self.rhs.append(rng.standard_normal(6))

    def measure(self, repeats: int) -> dict[str, float]:
        """Per-sample time of the unavoidable calls [µs], ``repeats`` times each."""
        robot, env, q, qd, s, sd = self.robot, self.env, self.q, self.qd, self.s, self.sd
        mats, rhs = self.mats, self.rhs
        order = [i % len(q) for i in range(repeats)]

        def run(fn: Any) -> float:
            for i in order[: min(200, repeats)]:  # warm up
                fn(i)
            start = time.perf_counter()
            for i in order:
                fn(i)
            return 1e6 * (time.perf_counter() - start) / repeats

        def five_evaluations(i: int) -> None:
            for _ in range(5):  # the law's evaluation and the RK4 step's four
                robot.terms(q[i], qd[i])
                np.linalg.solve(mats[i], rhs[i])

        return {
            "repeats": repeats,
            "states": len(q),
            "robot_terms_us": run(lambda i: robot.terms(q[i], qd[i])),
            "environment_terms_us": run(lambda i: env.terms(s[i], sd[i])),
            "solve_6x6_us": run(lambda i: np.linalg.solve(mats[i], rhs[i])),
            "floor_us": run(five_evaluations),
        }


def memory(path: Path, factor: float, rate: float, trace: bool) -> dict[str, Any]:
    """Peak-RSS growth (and optionally the tracemalloc peak) of one compile with MCAP output,
    in a fresh interpreter."""
    run = subprocess.run([sys.executable, "-c", _MEMORY_PROBE, str(path), str(factor),
                          str(rate), "1" if trace else "0"], capture_output=True, text=True,
                         check=False)
    if run.returncode != 0:
        return {"error": (run.stderr.strip().splitlines() or ["failed"])[-1]}
    return dict(json.loads(run.stdout.strip().splitlines()[-1]))


def _medians(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The median of every number of a task's rounds (the other values of the first)."""
    out = dict(runs[0])
    for key, value in out.items():
        if isinstance(value, int | float) and not isinstance(value, bool):
            out[key] = statistics.median(r[key] for r in runs)
    return out


def bench_tasks(files: Sequence[Path], repeats: int, rounds: int) -> list[dict[str, Any]]:
    """Every task's rates and its floor, timed back to back in each of ``rounds`` rounds over
    all tasks in turn. A ratio is taken within a round (the task against its floor, against
    the crank) and its median over the rounds is reported: a slower spell of the shared
    machine then falls on both sides of a ratio alike."""
    first = {}
    runs: dict[Path, dict[str, list[dict[str, Any]]]] = {
        f: {"floor": [], "no_output": [], "mcap": []} for f in files}
    with tempfile.TemporaryDirectory() as folder:
        floors = {}
        for f in files:  # the first compile: kernels built (or read from gcc's disk cache)
            log = Path(folder) / f"{f.stem}.mcap"
            start = time.perf_counter()
            compile_task(f, log)
            first[f] = time.perf_counter() - start
            floors[f] = Floor(f, log)
        for k in range(rounds):
            print(f"round {k + 1}/{rounds} …", file=sys.stderr, flush=True)
            for f in files:
                runs[f]["floor"].append(floors[f].measure(repeats))
                runs[f]["no_output"].append(time_compile(f, None))
                runs[f]["mcap"].append(time_compile(f, Path(folder) / f"{f.stem}.mcap"))
    crank = next((f for f in files if f.stem == CRANK), None)
    out = []
    for f in files:
        r = runs[f]
        ratios = {kind: [run["steady_us_per_sample"] / fl["floor_us"]
                         for run, fl in zip(r[kind], r["floor"], strict=True)]
                  for kind in ("no_output", "mcap")}
        to_crank = [float("nan")] * 2 if crank is None else [statistics.median(
            run["steady_us_per_sample"] / c["steady_us_per_sample"]
            for run, c in zip(r[kind], runs[crank][kind], strict=True))
            for kind in ("no_output", "mcap")]
        out.append({"task": f.stem, "first_compile_seconds": first[f],
                    **{kind: _medians(r[kind]) for kind in r},
                    "ratio_no_output": statistics.median(ratios["no_output"]),
                    "ratio_mcap": statistics.median(ratios["mcap"]),
                    "ratio_mcap_range": [min(ratios["mcap"]), max(ratios["mcap"])],
                    # µs per sample over the crank's, within a round (no output, MCAP): the
                    # medians of the rounds; NaN without the crank
                    "to_crank": to_crank})
    return out


def _table(head: Sequence[str], sub: Sequence[str], rows: list[Sequence[str]]) -> list[str]:
    widths = [max(len(x[i]) for x in (head, sub, *rows)) for i in range(len(head))]

    def fmt(row: Sequence[str]) -> str:
        return "  ".join(c.ljust(w) if i == 0 else c.rjust(w)
                         for i, (c, w) in enumerate(zip(row, widths, strict=True))).rstrip()

    return [fmt(head), fmt(sub), "  ".join("-" * w for w in widths), *map(fmt, rows)]


CRANK = "crank_free_knob"


def targets(results: list[dict[str, Any]], hour: dict[str, Any] | None) -> list[str]:
    """Issue 8's targets, each with its figure from this run and a verdict."""
    crank = next((c for c in results if c["task"] == CRANK), None)
    rows: list[tuple[str, str, bool]] = []
    if crank is not None:
        mcap, no = crank["mcap"], crank["no_output"]
        rows += [
            (f"{CRANK} with the MCAP log ≥ 20,000 samples/s",
             f"{mcap['steady_samples_per_second']:,.0f}", mcap["steady_samples_per_second"]
             >= 20_000),
            (f"{CRANK} without the log ≥ 40,000 samples/s",
             f"{no['steady_samples_per_second']:,.0f}", no["steady_samples_per_second"]
             >= 40_000),
            (f"{CRANK} with the log ≤ 1.0 × the Python-call floor",
             f"{crank['ratio_mcap']:.2f} (rounds {crank['ratio_mcap_range'][0]:.2f}–"
             f"{crank['ratio_mcap_range'][1]:.2f})", crank["ratio_mcap"] <= 1.0)]
        worst = max(results, key=lambda r: max(r["to_crank"]))
        ratio = max(worst["to_crank"])
        rows.append(("every built-in task ≤ 1.5 × the crank's µs/sample",
                     f"{ratio:.2f} ({worst['task']})", ratio <= 1.5))
    if hour is not None and "error" not in hour:
        rows += [("one hour at 1 kHz with the log ≤ 240 s", f"{hour['elapsed']:.0f} s",
                  hour["elapsed"] <= 240),
                 ("its peak RSS ≤ 300 MiB", f"{hour['rss_peak_kib'] / 1024:.0f} MiB",
                  hour["rss_peak_kib"] / 1024 <= 300)]
    if not rows:
        return []
    width = max(len(r[0]) for r in rows)
    return ["", "targets (this run):"] + [
        f"  {'met' if ok else 'MISSED':6s} {name.ljust(width)}  {figure}" for name, figure, ok
        in rows]


def _mib(kib: float | None) -> str:
    return "-" if kib is None else f"{kib / 1024:.1f}"


def render(results: list[dict[str, Any]], meta: dict[str, Any]) -> str:
    """The human tables: throughput against the floor, then memory."""
    lines = [f"hybridtask {meta['hybridtask']} compile benchmark — Python {meta['python']}, "
             f"numpy {meta['numpy']}, pinocchio {meta['pinocchio']}, {meta['cpus']} CPUs", ""]
    rows: list[Sequence[str]] = []
    for r in results:
        fl, no, mc = r["floor"], r["no_output"], r["mcap"]
        rows.append((r["task"], str(no["samples"]), f"{no['rate']:g}",
                     f"{no['samples_per_second']:.0f}", f"{mc['samples_per_second']:.0f}",
                     f"{no['steady_us_per_sample']:.0f}", f"{mc['steady_us_per_sample']:.0f}",
                     f"{fl['floor_us']:.1f}", f"{fl['robot_terms_us']:.1f}",
                     f"{fl['environment_terms_us']:.1f}", f"{fl['solve_6x6_us']:.1f}",
                     f"{r['ratio_no_output']:.1f}", f"{r['ratio_mcap']:.1f}",
                     *(f"{x:.2f}" for x in r["to_crank"])))
    lines += _table(
        ("task", "samples", "rate", "samples/s", "samples/s", "µs/sample", "µs/sample",
         "floor", "robot", "env", "solve", "ratio", "ratio", "× crank", "× crank"),
        ("", "", "[Hz]", "no output", "MCAP", "no output", "MCAP", "[µs]", "[µs]", "[µs]",
         "[µs]", "no output", "MCAP", "no output", "MCAP"), rows)
    lines += ["", "samples/s: end to end (setup included). µs/sample: steady state, between "
              "the first and the last sample.",
              "floor: 5 × (RobotModel.terms — Pinocchio's computeAllTerms, frame Jacobian "
              "and classical J̇q̇ — + one 6×6 np.linalg.solve), the law's evaluation and the "
              f"RK4 step's four, called from Python ({meta['repeats']} repetitions at states "
              "of the task); ratio = µs/sample / floor. robot, env, solve: one call each.",
              f"× crank: µs/sample / crank_free_knob's. {meta['rounds']} rounds over all "
              "tasks in turn, each task's floor timed just before its compiles: the medians of "
              "the rounds (ratios within a round)."]
    mem_rows: list[Sequence[str]] = []
    for r in results:
        m = r.get("memory")
        if not m:
            continue
        base, long = m["base"], m["long"]
        if "error" in base or "error" in long:
            mem_rows.append((r["task"], base.get("error", "") or long.get("error", ""),
                             *[""] * 8))
            continue
        mem_rows.append((
            r["task"], str(base["samples"]), str(long["samples"]), _mib(base["rss_before_kib"]),
            _mib(base["growth_kib"]), _mib(long["growth_kib"]),
            _mib(long["growth_kib"] - base["growth_kib"]),
            f"{_mib(base['tracemalloc_peak_kib'])} / {_mib(long['tracemalloc_peak_kib'])}",
            f"{base['mcap_bytes'] / 1e6:.1f} / {long['mcap_bytes'] / 1e6:.1f}",
            f"{base['elapsed']:.1f} / {long['elapsed']:.1f}"))
    if mem_rows:
        lines += ["", f"memory: compile with MCAP output in a fresh process each, at "
                  f"{meta['memory_rate']}, the task and its duration × {meta['long_factor']:g}"]
        lines += _table(
            ("task", "samples", "samples", "RSS before", "peak RSS +", "peak RSS +",
             "long − base", "tracemalloc peak", "MCAP", "time"),
            ("", "base", "long", "[MiB]", "base [MiB]", "long [MiB]", "[MiB]",
             "base / long [MiB]", "[MB]", "[s]"), mem_rows)
        lines += ["", "peak RSS +: peak resident memory during the compile minus the resident "
                  "memory before it (VmHWM reset by /proc/self/clear_refs); flat memory: "
                  "long − base ≈ 0."]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", nargs="+", help="task stems in tasks/ or paths (default all)")
    parser.add_argument("--long-factor", type=float, default=10.0,
                        help="duration factor of the long memory run (default 10)")
    parser.add_argument("--memory-rate", type=float, default=250.0,
                        help="rate of the memory runs [Hz] (default 250; 0: the task's)")
    parser.add_argument("--repeats", type=int, default=2000,
                        help="repetitions of the floor timing (default 2000, at least 2000)")
    parser.add_argument("--rounds", type=int, default=5,
                        help="timing rounds over all tasks in turn; medians are reported (5)")
    parser.add_argument("--jobs", type=int, default=2,
                        help="memory subprocesses run in parallel (default 2)")
    parser.add_argument("--no-memory", action="store_true", help="skip the memory runs")
    parser.add_argument("--tracemalloc", action="store_true",
                        help="also record the tracemalloc peak in the memory runs (slower)")
    parser.add_argument("--hour", action="store_true",
                        help="also compile crank_free_knob held for one hour at its rate, with "
                        "the MCAP log, in a fresh process")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = parser.parse_args(argv)
    repeats = max(args.repeats, 2000)
    files = task_files(args.tasks)
    for f in files:  # fail early on a bad task file, not after minutes of timing
        load_task(f)

    results = bench_tasks(files, repeats, max(args.rounds, 1))
    if not args.no_memory:
        print(f"memory runs ({len(files) * 2} subprocesses, {args.jobs} at a time) …",
              file=sys.stderr, flush=True)
        jobs = [(i, kind, factor) for i in range(len(files))
                for kind, factor in (("long", args.long_factor), ("base", 1.0))]
        with ThreadPoolExecutor(max_workers=max(args.jobs, 1)) as pool:
            futures = {job: pool.submit(memory, files[job[0]], job[2], args.memory_rate,
                                         args.tracemalloc)
                       for job in jobs}
        for (i, kind, _factor), fut in futures.items():
            results[i].setdefault("memory", {})[kind] = fut.result()
    hour = None
    if args.hour:
        print("one-hour compile …", file=sys.stderr, flush=True)
        crank = TASKS / "crank_free_knob.yaml"
        task = load_task(crank)
        duration = task_profiles(task, build_system(task).environment).duration
        hour = memory(crank, 3600.0 / duration, 0.0, False)
    import pinocchio

    meta = {"hybridtask": __version__, "python": platform.python_version(),
            "numpy": np.__version__, "pinocchio": pinocchio.__version__,
            "cpus": os.cpu_count(), "repeats": repeats, "long_factor": args.long_factor,
            "rounds": max(args.rounds, 1),
            "memory_rate": (f"{args.memory_rate:g} Hz" if args.memory_rate > 0
                            else "the task's rate")}
    if args.json:
        print(json.dumps({"meta": meta, "tasks": results, "hour": hour}, indent=2))
    else:
        print(render(results, meta))
        if hour is not None:
            print("" if "error" in hour else (
                f"\none hour of crank_free_knob at {hour['rate']:g} Hz with the MCAP log: "
                f"{hour['samples']:,} samples in {hour['elapsed']:.0f} s "
                f"({1e6 * hour['elapsed'] / hour['samples']:.1f} µs/sample), peak RSS "
                f"{hour['rss_peak_kib'] / 1024:.0f} MiB (+{hour['growth_kib'] / 1024:.0f} MiB), "
                f"MCAP {hour['mcap_bytes'] / 1e9:.2f} GB "
                f"({hour['mcap_bytes'] / 3600 / 1e3:.0f} kB per task second)"))
            if "error" in hour:
                print(f"\none-hour compile failed: {hour['error']}")
        print("\n".join(targets(results, hour)))
    return 0


if __name__ == "__main__":
    sys.exit(main())

