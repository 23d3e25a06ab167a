"""Benchmark of the log profiles (foxglove, ros2) on a built-in task. A script, not a test.

For each profile, in one run:

- the log's cost per sample [µs]: the compiled blocks of the task (computed once) written by
  compile's own ``_write`` (the /tf poses included), open to close, best of ``--repeats``;
- compile per sample [µs] with the log written, in the steady state (between the first and
  the last progress callback), best of ``--repeats``; and without a log, for reference;
- the file's bytes per second of task time.

And the cost per sample of encoding the ros2 profile's messages with mcap_ros2's own
(per-message, Python) encoder, against the block packer's.

Usage::

    python benchmarks/bench_log_ros2.py [--task crank_free_knob] [--repeats 3] [--json]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from hybridtask.commands import compile as compiler
from hybridtask.model.system import build_system
from hybridtask.outputs import plan_output
from hybridtask.run.blocks import compile_blocks
from hybridtask.run.reference import task_profiles
from hybridtask.taskfile import load_task

TASKS = Path(__file__).resolve().parent.parent / "tasks"
PROFILES = ("foxglove", "ros2")


class _Clock:
    def __init__(self) -> None:
        self.first: tuple[float, int] | None = None
        self.last: tuple[float, int] | None = None

    def __call__(self, done: int, total: int) -> None:
        now = (time.perf_counter(), done)
        self.first = self.first or now
        self.last = now

    def per_sample(self) -> float:
        assert self.first is not None and self.last is not None
        return 1e6 * (self.last[0] - self.first[0]) / max(self.last[1] - self.first[1], 1)


def compile_us(task: Path, output: Path | None, profile: str, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        clock = _Clock()
        compiler.compile_task(task, output, progress=clock, log_profile=profile)
        best = min(best, clock.per_sample())
    return best


def log_us(task: Path, folder: Path, profile: str, repeats: int) -> tuple[float, int]:
    """Best time per sample [µs] of writing the task's compiled blocks, and the samples."""
    system = build_system(load_task(task))
    blocks = list(compile_blocks(system, task_profiles(system.task, system.environment)))
    samples = sum(len(b) for b in blocks)
    best = float("inf")
    for _ in range(repeats):
        output = plan_output(folder / f"write-{profile}.mcap", [task], force=True,
                             what="MCAP log")
        assert output is not None
        start = time.perf_counter()
        writer = compiler.open_log(output, system, tuple(blocks[0].checks),
                                   compiler.desired_names(system), profile)
        for block in blocks:
            compiler._write(writer, system, block)
        writer.close()
        best = min(best, time.perf_counter() - start)
    return 1e6 * best / samples, samples


def library_encoder_us(path: Path, samples: int) -> float:
    """Per sample [µs]: mcap_ros2's encoder on every message of the ros2 log."""
    from mcap_ros2._dynamic import serialize_dynamic
    from mcap_ros2.decoder import DecoderFactory

    with open(path, "rb") as f:
        rows = [(schema, msg) for schema, _, _, msg in make_reader(
            f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]
    encoders = {s.name: serialize_dynamic(s.name, s.data.decode())[s.name] for s, _ in rows}
    calls = [(encoders[s.name], m) for s, m in rows]
    start = time.perf_counter()
    for encode, msg in calls:
        encode(msg)
    return 1e6 * (time.perf_counter() - start) / samples


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="crank_free_knob")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    task = TASKS / f"{args.task}.yaml"
    duration = task_profiles(load_task(task), build_system(load_task(task)).environment).duration
    out: dict[str, Any] = {"task": args.task, "duration_s": duration,
                           "compile_no_log_us": compile_us(task, None, "foxglove", args.repeats)}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for profile in PROFILES:
            path = folder / f"{profile}.mcap"
            per_sample = compile_us(task, path, profile, args.repeats)
            write, samples = log_us(task, folder, profile, args.repeats)
            out[profile] = {"compile_us": per_sample, "log_us": write,
                            "bytes_per_task_second": path.stat().st_size / duration,
                            "samples": samples}
        out["ros2"]["mcap_ros2_encoder_us"] = library_encoder_us(folder / "ros2.mcap",
                                                                out["ros2"]["samples"])
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"{args.task}: {duration:g} s, compile without a log {out['compile_no_log_us']:.1f} "
          "µs/sample")
    for profile in PROFILES:
        r = out[profile]
        print(f"  {profile:8s} compile {r['compile_us']:7.1f} µs/sample, log {r['log_us']:6.1f} "
              f"µs/sample, {r['bytes_per_task_second'] / 1e3:7.1f} kB per task second")
    print(f"  mcap_ros2's own encoder: {out['ros2']['mcap_ros2_encoder_us']:.1f} µs/sample")


if __name__ == "__main__":
    main()
