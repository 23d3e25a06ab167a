"""A long-lived ``hybridtask validate`` worker for the fuzz test (tests/test_fuzz_cli.py).

Reads one request per line on stdin, the arguments of one command as a JSON list (e.g.
``["validate", "--json", "task.yaml"]``), runs ``hybridtask ARGS`` in-process (typer's
CliRunner on ``hybridtask.cli.app``, so the package is imported once) and answers one JSON
line per request on the stdout it started with:

    {"code": exit code, "traceback": bool, "rss": peak resident memory [bytes], "output": text}

``rss`` is VmHWM of this process, reset before each request (``/proc/self/clear_refs``), so
it is the peak of that one input. While a request runs, file descriptors 1 and 2 point at a
capture file, so output written below Python (C extensions) is checked too and cannot
corrupt the answers. ``HYBRIDTASK_DEBUG`` must not be set: with it an internal error
escapes as an exception instead of showing up as exit code 3.
"""

from __future__ import annotations

import json
import os
import re
import sys
import tempfile
import traceback

from typer.testing import CliRunner

from hybridtask.cli import app

MAX_OUTPUT_CHARS = 4000  # the head and tail of a long output are enough to see what failed


def peak_rss() -> int:
    """VmHWM of this process [bytes]."""
    with open("/proc/self/status") as f:
        match = re.search(r"^VmHWM:\s+(\d+)\s+kB", f.read(), re.MULTILINE)
    return int(match.group(1)) * 1024 if match else -1


def reset_peak_rss() -> None:
    """Start VmHWM again from the current resident size (Linux >= 4.0)."""
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")


def clip(text: str) -> str:
    """``text``, its middle cut if it is longer than MAX_OUTPUT_CHARS."""
    if len(text) <= MAX_OUTPUT_CHARS:
        return text
    half = MAX_OUTPUT_CHARS // 2
    return f"{text[:half]}\n[... {len(text) - 2 * half} characters ...]\n{text[-half:]}"


def run(args: list[str], quiet: int, stderr: int) -> dict[str, object]:
    """Run ``hybridtask ARGS``; its exit code, output and peak memory.

    Afterwards fd 1 is ``quiet`` (stray output is dropped) and fd 2 is ``stderr`` (the
    worker's own errors reach the test).
    """
    with tempfile.TemporaryFile() as capture:
        os.dup2(capture.fileno(), 1)
        os.dup2(capture.fileno(), 2)
        reset_peak_rss()
        result = CliRunner().invoke(app, args)
        rss = peak_rss()
        os.dup2(quiet, 1)
        os.dup2(stderr, 2)
        capture.seek(0)
        low_level = capture.read().decode("utf-8", "replace")
    text = result.output + low_level  # output holds stdout and stderr, interleaved
    code = result.exit_code
    escaped = result.exception is not None and not isinstance(result.exception, SystemExit)
    if escaped and result.exc_info is not None:  # the real CLI would print this traceback
        text += "".join(traceback.format_exception(*result.exc_info))
    return {"code": code, "traceback": escaped or "Traceback" in text, "rss": rss,
            "output": clip(text)}


def main() -> None:
    """Serve requests until stdin closes."""
    os.environ.pop("HYBRIDTASK_DEBUG", None)
    answers = os.fdopen(os.dup(1), "w", encoding="utf-8")
    quiet, stderr = os.open(os.devnull, os.O_WRONLY), os.dup(2)
    os.dup2(quiet, 1)
    for line in sys.stdin:
        if line.strip():
            answers.write(json.dumps(run(json.loads(line), quiet, stderr)) + "\n")
            answers.flush()


if __name__ == "__main__":
    main()
