"""Fuzz ``hybridtask validate``: no input may crash it, hang it or blow up its memory.

Random bytes, random YAML-like text and random structural mutations of every built-in task
(``tasks/*.yaml`` loaded with PyYAML, the tree mutated, dumped back) go through ``hybridtask
validate``. For each the exit code must be 0, 1 or 2 (3 is "internal error", a bug of ours),
no "Traceback" may be printed, one input may take at most :data:`MAX_SECONDS` and at most
:data:`MAX_RSS_BYTES` of resident memory.

The CLI runs in one long-lived worker process (``tests/fuzz_worker.py``, started once per
module) so the package is imported once; this module enforces the time and memory bounds
from outside it, killing and restarting the worker when one is exceeded. Mutated tasks are
written into a copy of ``tasks/`` (their robots resolve) that also holds the odd files a
reference may be pointed at: a directory, a FIFO, a huge sparse file, a symbolic-link loop,
broken URDFs and CSVs, ``/dev/zero``.

The examples are derandomized (CI sees the same inputs every run) and their number is fixed
per strategy; a failing input is shrunk by hypothesis, saved, and shown in the message.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import os
import select
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[1]
WORKER = Path(__file__).resolve().parent / "fuzz_worker.py"
BUILTIN_TASKS = sorted((ROOT / "tasks").glob("*.yaml"))

MAX_SECONDS = 120.0  # a valid built-in task validates in 0.3-3 s; a mutated one 200 s long
# (waypoint 228 m) in ~60 s of bounded work on a loaded machine; 120 s is a hang
MAX_RSS_BYTES = 1 << 30  # a validate needs about 200 MB; a GiB is an explosion
POLL_SECONDS = 0.05  # how often the worker's memory is looked at while it runs
STARTUP_SECONDS = 120.0  # importing hybridtask (pinocchio, casadi) on a loaded machine
MAX_SHOWN_CHARS = 3000  # of the offending input, in a failure message

# Examples per strategy. Invalid inputs are rejected in milliseconds; a mutated task that
# stays valid costs a full validate (up to 2 s), hence fewer of those per built-in task.
BYTES_EXAMPLES = 100
YAMLISH_EXAMPLES = 120
MUTATION_BUDGET = 130  # mutated built-in tasks in all, shared among the tasks



def fuzz(examples: int) -> settings:
    """Deterministic settings with a fixed number of examples and no deadline."""
    return settings(max_examples=examples, deadline=None, derandomize=True, database=None,
                    print_blob=False,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


# -- the worker ---------------------------------------------------------------------------

@dataclass
class Worker:
    """``tests/fuzz_worker.py`` as a subprocess, (re)started on demand."""

    failures: Path
    process: subprocess.Popen[str] | None = field(default=None, init=False)
    peak_rss: int = field(default=0, init=False)  # the largest seen over the session [bytes]

    def start(self) -> subprocess.Popen[str]:
        """The running worker; a new one if there is none."""
        if self.process is None or self.process.poll() is not None:
            env = {k: v for k, v in os.environ.items() if k != "HYBRIDTASK_DEBUG"}
            env["PYTHONPATH"] = os.pathsep.join(
                [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])
            self.process = subprocess.Popen(
                [sys.executable, str(WORKER)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                text=True, encoding="utf-8", env=env, cwd=ROOT)
        return self.process

    def stop(self) -> None:
        """Kill the worker (it is restarted by the next request)."""
        if self.process is not None:
            self.process.kill()
            self.process.wait()
            self.process = None

    def close(self) -> None:
        """End the worker by closing its input."""
        if self.process is not None and self.process.stdin is not None:
            self.process.stdin.close()
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.stop()
        self.process = None

    def validate(self, args: list[str], shown: str) -> dict[str, Any]:
        """The worker's answer for ``hybridtask ARGS``; fails on a hang, memory or a crash."""
        first = self.process is None or self.process.poll() is not None
        process = self.start()
        assert process.stdin is not None and process.stdout is not None
        process.stdin.write(json.dumps(args) + "\n")
        process.stdin.flush()
        limit = MAX_SECONDS + (STARTUP_SECONDS if first else 0.0)
        start = time.monotonic()
        while True:
            ready, _, _ = select.select([process.stdout], [], [], POLL_SECONDS)
            if ready:
                break
            rss = resident_bytes(process.pid)
            self.peak_rss = max(self.peak_rss, rss)
            elapsed = time.monotonic() - start
            if rss > MAX_RSS_BYTES:
                self.stop()
                raise AssertionError(f"memory: {rss / 2**20:.0f} MiB resident after "
                                     f"{elapsed:.1f} s (at most {MAX_RSS_BYTES / 2**20:.0f})"
                                     f"\n{shown}")
            if elapsed > limit:
                self.stop()
                raise AssertionError(f"hang: no answer after {elapsed:.0f} s\n{shown}")
        line = process.stdout.readline()
        if not line:
            code = process.wait()
            self.process = None
            raise AssertionError(f"the worker died (exit status {code}) on\n{shown}")
        answer: dict[str, Any] = json.loads(line)
        self.peak_rss = max(self.peak_rss, answer["rss"])
        return answer


def resident_bytes(pid: int) -> int:
    """VmRSS of process ``pid`` [bytes]; 0 if it is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


# -- the sandbox: a copy of tasks/ and odd files to point references at -------------------

FILE_REFS = (
    "robots/arm6.urdf", "robots/arm7.urdf", "robots", "missing.urdf", "/dev/zero",
    "/dev/null", "fifo", "huge.bin", "loop", "empty.txt", "garbage.bin", "crank_free_knob.yaml",
    "truncated.urdf", "nojoints.urdf", "continuous.urdf", "heavy.urdf", "nan_mass.urdf",
    "negative_mass.urdf", "laughs.urdf", "profile.csv", "bad.csv", "nan.csv", "one_row.csv",
    "", ".", "/", "robots/../robots/arm6.urdf", "dir/",
)
"""Names a file reference (``robot.urdf``, a profile's ``csv``) is set to, relative to the
task file; each is made in the sandbox by :func:`make_sandbox` unless it is missing on
purpose."""

HUGE_FILE_BYTES = 4 << 30  # sparse: above every size cap, costs no disk


def urdf_variants(arm6: str) -> dict[str, str]:
    """Broken robot descriptions derived from ``arm6.urdf``."""
    laughs = "".join(f'<!ENTITY l{i} "&l{i - 1};&l{i - 1};&l{i - 1};&l{i - 1};">'
                     for i in range(1, 12))
    return {
        "truncated.urdf": arm6[: len(arm6) // 2],
        "nojoints.urdf": '<robot name="r"><link name="base_link"/><link name="tool0"/></robot>',
        "continuous.urdf": arm6.replace('type="revolute"', 'type="continuous"', 1),
        "heavy.urdf": arm6.replace('<mass value="', '<mass value="1e308', 1),
        "nan_mass.urdf": arm6.replace('<mass value="4"', '<mass value="nan"', 1),
        "negative_mass.urdf": arm6.replace('<mass value="4"', '<mass value="-4"', 1),
        "laughs.urdf": f'<?xml version="1.0"?><!DOCTYPE robot [<!ENTITY l0 "lol">{laughs}]>'
                       f'<robot name="&l11;"><link name="tool0"/></robot>',
    }


def make_sandbox(folder: Path) -> Path:
    """A copy of ``tasks/`` in ``folder`` with the odd files of :data:`FILE_REFS`."""
    tasks = folder / "tasks"
    shutil.copytree(ROOT / "tasks", tasks)
    for name, text in urdf_variants((tasks / "robots" / "arm6.urdf").read_text()).items():
        (tasks / name).write_text(text)
    (tasks / "profile.csv").write_text("t,value\n0,0\n0.5,1.5\n1.0,0\n")
    (tasks / "bad.csv").write_bytes(b"t,value,extra\n0,0,0\n\xff\xfe,1\n")
    (tasks / "nan.csv").write_text("0,nan\n1,inf\n")
    (tasks / "one_row.csv").write_text("0,0\n")
    (tasks / "empty.txt").write_bytes(b"")
    (tasks / "garbage.bin").write_bytes(bytes(range(256)) * 16)
    (tasks / "dir").mkdir()
    os.mkfifo(tasks / "fifo")
    with open(tasks / "huge.bin", "wb") as f:
        f.truncate(HUGE_FILE_BYTES)
    os.symlink("loop", tasks / "loop")
    return tasks


@pytest.fixture(scope="module")
def sandbox(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_sandbox(tmp_path_factory.mktemp("fuzz"))


@pytest.fixture(scope="module")
def worker(sandbox: Path):
    failures = sandbox.parent / "failures"
    failures.mkdir()
    w = Worker(failures)
    yield w
    w.close()
    print(f"\nfuzz worker: peak resident memory {w.peak_rss / 2**20:.0f} MiB")


# -- checking one input -------------------------------------------------------------------

def shown(data: bytes, saved: Path) -> str:
    """The input as a failure message shows it: its saved path and its text."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        text = repr(data)
    if len(text) > MAX_SHOWN_CHARS:
        text = text[:MAX_SHOWN_CHARS] + f"\n[... {len(text) - MAX_SHOWN_CHARS} more]"
    return f"input saved as {saved}:\n----\n{text}\n----"


def check(worker: Worker, sandbox: Path, data: bytes, json_out: bool = False) -> None:
    """``hybridtask validate`` on ``data`` (written into the sandbox) behaves."""
    target = sandbox / "fuzz_input.yaml"
    target.write_bytes(data)
    saved = worker.failures / f"{hashlib.sha1(data).hexdigest()[:12]}.yaml"
    about = shown(data, saved)
    # the robot's path by compile's loop at a coarse rate, and at most 20,000 samples (a task
    # stretched to minutes by a mutated waypoint is refused at once): the inputs are fuzzed,
    # not the loop's length
    args = ["validate", *(["--json"] if json_out else []), "--path-rate", "20",
            "--max-steps", "20000", str(target)]
    try:
        answer = worker.validate(args, about)
    except AssertionError:
        saved.write_bytes(data)
        raise
    code, output = answer["code"], answer["output"]
    failed = code not in (0, 1, 2) or answer["traceback"] or answer["rss"] > MAX_RSS_BYTES
    if failed:
        saved.write_bytes(data)
    assert code != 3, f"internal error (exit 3):\n{output}\n{about}"
    assert not answer["traceback"], f"traceback (exit {code}):\n{output}\n{about}"
    assert code in (0, 1, 2), f"exit code {code}:\n{output}\n{about}"
    assert answer["rss"] <= MAX_RSS_BYTES, (
        f"memory: peak {answer['rss'] / 2**20:.0f} MiB resident\n{output}\n{about}")


# -- random bytes and YAML-like text ------------------------------------------------------

YAML_TOKENS = (
    ":", ": ", "- ", "-", "\n", "  ", "    ", "\t", "[", "]", "{", "}", ",", "? ", "#", "|",
    ">", "&a ", "*a", "&b ", "*b", "<<: *a", "!!str ", "!!int ", "!!float ", "!!binary ",
    "!!python/object:os.system ", "!!set ", "!!omap ", "!custom ", "---\n", "...\n",
    "%YAML 1.1\n", "%TAG ! tag:x,2000:\n", "'", '"', "\\", "\\x00", "\\u0000", "~", "null",
    "true", "yes", "no", "on", ".inf", "-.inf", ".nan", "0", "1", "-1", "1e308", "1e400",
    "0x1F", "0o17", "1_000", "2001-12-14", "1:30", "9^9^9", "1/0", "s_D", "s_K", "s_D_dot",
    "pi", "sqrt(", ")", "*", "^", "x" * 300, "é", "\u00a0", "\u2028", "\ufeff", "\U0001f600",
    "hybridtask", "name", "robot", "urdf", "robots/arm6.urdf", "frame", "tool0",
    "environment", "kinematic", "dynamic", "initial", "pose", "position", "rotation",
    "lagrangian", "kinetic", "potential", "dissipation", "reaction", "active", "task", "rate",
    "duration", "motion", "force", "waypoints", "samples", "csv", "profile.csv", "checks",
    "constraints", "expr", "parameters", "redundancy", "objective", "min_torque", "posture",
)
PREFIXES = ("", "hybridtask: 1\n", "hybridtask: 1\nname: fuzz\n")


@st.composite
def yamlish(draw: st.DrawFn) -> bytes:
    """Random tokens of YAML's alphabet and of the task language, after a plausible start."""
    tokens = draw(st.lists(st.sampled_from(YAML_TOKENS), max_size=80))
    return (draw(st.sampled_from(PREFIXES)) + "".join(tokens)).encode("utf-8", "surrogatepass")


@fuzz(BYTES_EXAMPLES)
@given(data=st.binary(max_size=2000))
def test_random_bytes(worker: Worker, sandbox: Path, data: bytes) -> None:
    check(worker, sandbox, data)


@fuzz(YAMLISH_EXAMPLES)
@given(data=yamlish())
def test_yamlish_text(worker: Worker, sandbox: Path, data: bytes) -> None:
    check(worker, sandbox, data)


# -- structural mutations of the built-in tasks -------------------------------------------

LOOKALIKES = ("ѕ_D", "s_Ｄ", "s_D\u200b", "s\u2010D", "１", "٣", "𝟏", "ı", "ＰＩ", "Ο")
WEIRD_SCALARS: tuple[Any, ...] = (
    None, True, False, 0, -1, 1, 0.5, -0.0, 1e308, -1e308, 5e-324, math.inf, -math.inf,
    math.nan, 10**400, -(10**400), 2**63, "10**400", "1e400", "-1e308", "9^9^9", "9**9**9",
    "9^99", "1/0", "0/0", "0^-1", "log(0)", "sqrt(-1)", "exp(1000)", "atan2(0, 0)", "",
    " ", "\t", "nan", "inf", ".inf", "null", "~", "yes", "0x10", "2*pi", "pi", "s_D", "s_K",
    "s_D_dot", "f_t", "lambda_s_D", "x" * 5000, "(" * 200 + "1" + ")" * 200, "1+" * 2000 + "1",
    "__import__('os').system('true')", "s_D.real", "[1, 2][0]", "lambda: 0", "'a'", "1 if 1 else 0",
    "%", "\x00", "\ud800", *LOOKALIKES,
)
KNOWN_KEYS = (
    "hybridtask", "name", "description", "parameters", "robot", "urdf", "frame", "tool", "base",
    "seed", "damping", "armature", "limits", "effort", "velocity", "lower", "upper",
    "environment", "kinematic", "dynamic", "initial", "pose", "position", "rotation", "x", "y",
    "z", "lagrangian", "kinetic", "potential", "dissipation", "weights", "linear", "angular",
    "reaction", "active", "task", "rate", "duration", "motion", "force", "waypoints", "times",
    "max_velocity", "max_acceleration", "max_jerk", "samples", "csv", "gains", "kp", "kd",
    "feedback", "kp_force", "ki_force", "redundancy", "objective", "posture", "checks",
    "torque_limits", "tolerances", "constraints", "expr", "s_D", "s_K", "f_t", "pi", "xyz",
    "rpy",
)
FACTORS = (0.0, -1.0, 1e-9, 1e-3, 0.5, 2.0, 10.0, 1e3, 1e6, 1e12)
EXTREMES: tuple[Any, ...] = (0, -0.0, -1, 1e-308, 5e-324, 1e308, -1e308, math.inf, -math.inf,
                             math.nan, 10**400, -(10**400), 2**64, 1e-12, 1e12)
EXPR_TOKENS = ("+", "-", "*", "/", "^", "**", "(", ")", ",", "1e308", "1e-308", "0", "/0",
               "*0", "^9^9^9", "^-1", "pi", "s_D", "s_K", "s_D_dot", "unknown", "sqrt(", "log(",
               "acos(2)", "atan2(0,0)", "max(", "min(", ">=", "<=", "==", "<", "%", "[", "]",
               ".", "'", "lambda", " ", "nan", "inf", *LOOKALIKES)

# The mutations, the ones that tend to keep a task well-formed (so reach the numerics) twice.
OPERATIONS = ("delete", "replace", "wrap", "list", "key", "graft", *("scale", "extreme", "splice",
                                                                     "file") * 2)

Tree = Any
Path_ = tuple[Any, ...]


def load_tree(path: Path) -> Tree:
    with open(path, encoding="utf-8") as f:
        return yaml.safe_load(f)


TREES = {path.stem: load_tree(path) for path in BUILTIN_TASKS}


def nodes(tree: Tree, path: Path_ = ()) -> list[Path_]:
    """Every node's path, the root first, depth-first."""
    out = [path]
    if isinstance(tree, dict):
        for key, value in tree.items():
            out += nodes(value, (*path, key))
    elif isinstance(tree, list):
        for i, value in enumerate(tree):
            out += nodes(value, (*path, i))
    return out


def get(tree: Tree, path: Path_) -> Tree:
    for key in path:
        tree = tree[key]
    return tree


def put(tree: Tree, path: Path_, value: Tree) -> Tree:
    """``tree`` with the node at ``path`` replaced (the new root if ``path`` is empty)."""
    if not path:
        return value
    get(tree, path[:-1])[path[-1]] = value
    return tree


def weird_values() -> st.SearchStrategy[Any]:
    """Replacement scalars: other types, extremes, broken expressions, look-alikes."""
    return st.one_of(
        st.sampled_from(WEIRD_SCALARS),
        st.text(max_size=20),
        st.integers(min_value=-(10**30), max_value=10**30),
        st.floats(),
        st.sampled_from(([], {}, [[[]]], {"": None}, [None] * 7, [0] * 6, ["s_D"] * 6))
        .map(copy.deepcopy),
    )


def mutate(tree: Tree, draw: st.DrawFn) -> Tree:
    """``tree`` after one random structural mutation (may replace the root)."""
    paths = nodes(tree)
    path = draw(st.sampled_from(paths))
    node = get(tree, path)
    op = draw(st.sampled_from(OPERATIONS))
    if op == "delete" and path:
        del get(tree, path[:-1])[path[-1]]
        return tree
    if op == "wrap":
        wrapper = draw(st.sampled_from(("list", "mapping", "key")))
        if wrapper == "list":
            return put(tree, path, [node])
        if wrapper == "mapping":
            return put(tree, path, {draw(st.sampled_from(KNOWN_KEYS)): node})
        if not isinstance(node, (dict, list)):  # the scalar as a key of itself
            return put(tree, path, {node: node})
    if op == "list" and isinstance(node, list) and node:
        how = draw(st.sampled_from(("double", "truncate", "repeat", "reverse", "extend")))
        if how == "double":
            return put(tree, path, node + copy.deepcopy(node))
        if how == "truncate":
            return put(tree, path, node[: draw(st.integers(0, len(node) - 1))])
        if how == "repeat":
            item = node[draw(st.integers(0, len(node) - 1))]
            return put(tree, path, [copy.deepcopy(item) for _ in range(draw(st.integers(2, 60)))])
        if how == "reverse":
            return put(tree, path, node[::-1])
        return put(tree, path, [*node, draw(weird_values())])
    if op == "key" and isinstance(node, dict):
        how = draw(st.sampled_from(("add", "rename")))
        new = draw(st.one_of(st.sampled_from(KNOWN_KEYS + LOOKALIKES), st.text(max_size=10),
                             st.integers(-5, 5)))
        if how == "add":
            node[new] = draw(weird_values())
        elif node:
            old = draw(st.sampled_from(list(node)))
            node[new] = node.pop(old)
        return tree
    if op == "graft":
        source = get(tree, draw(st.sampled_from(paths)))
        return put(tree, path, copy.deepcopy(source))
    if op == "scale" and isinstance(node, (int, float)) and not isinstance(node, bool):
        factor = draw(st.sampled_from(FACTORS))
        return put(tree, path, node * factor if abs(node) < 1e300 else -node)
    if op == "extreme" and isinstance(node, (int, float, str)) and not isinstance(node, bool):
        return put(tree, path, draw(st.sampled_from(EXTREMES)))
    if op == "splice" and isinstance(node, str):
        at = draw(st.integers(0, len(node)))
        cut = draw(st.integers(0, len(node) - at))
        return put(tree, path, node[:at] + draw(st.sampled_from(EXPR_TOKENS)) + node[at + cut:])
    if op == "file":
        return point_file(tree, draw)
    return put(tree, path, draw(weird_values()))


def point_file(tree: Tree, draw: st.DrawFn) -> Tree:
    """``robot.urdf`` or a profile's ``csv`` set to one of :data:`FILE_REFS`."""
    target = draw(st.sampled_from(FILE_REFS))
    if not isinstance(tree, dict):
        return tree
    section = tree.get("task")
    profiles = [(kind, name) for kind in ("motion", "force")
                if isinstance(section, dict) and isinstance(section.get(kind), dict)
                for name in section[kind]]
    if profiles and draw(st.booleans()):
        kind, name = draw(st.sampled_from(profiles))
        section[kind][name] = {"csv": target}
    elif isinstance(tree.get("robot"), dict):
        tree["robot"]["urdf"] = target
    return tree


def dump(tree: Tree) -> bytes:
    """``tree`` as YAML text (PyYAML's safe dumper)."""
    return yaml.safe_dump(tree, sort_keys=False, allow_unicode=True, width=1000).encode(
        "utf-8", "surrogatepass")


@pytest.mark.parametrize("task", sorted(TREES))
@fuzz(max(10, MUTATION_BUDGET // len(TREES)))
@given(data=st.data())
def test_mutated_builtin_task(worker: Worker, sandbox: Path, task: str,
                              data: st.DataObject) -> None:
    tree = copy.deepcopy(TREES[task])
    for _ in range(data.draw(st.integers(1, 3), label="mutations")):
        tree = mutate(tree, data.draw)
    check(worker, sandbox, dump(tree), json_out=data.draw(st.booleans(), label="--json"))
