"""The points of a sweep: the axes expanded (grids crossed, random axes sampled), each point
a complete task file, named by a hash of its full input."""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from hybridtask.study.spec import Axis, SweepSpec, apply_value
from hybridtask.taskfile.loader import load_document

__all__ = ["Point", "axis_values", "sweep_points"]


@dataclass(frozen=True)
class Point:
    """One point: its index, axis values, hash of its full input and task file text."""

    index: int
    values: dict[str, float]
    hash: str
    text: str


def _sample(axis: Axis, rng: np.random.Generator, count: int) -> np.ndarray:
    a, b = axis.values
    if axis.kind == "uniform":
        return rng.uniform(a, b, count)
    if axis.kind == "normal":
        return rng.normal(a, b, count)
    return np.exp(rng.uniform(np.log(a), np.log(b), count))


def axis_values(spec: SweepSpec) -> list[dict[str, float]]:
    """Every point's axis values, in point order: the grids' product (the first axis slowest),
    each grid point with ``samples`` random draws of the random axes (seeded, drawn axis by
    axis in the file's order)."""
    grids = [a for a in spec.axes if not a.random]
    randoms = [a for a in spec.axes if a.random]
    cells = list(itertools.product(*(a.values for a in grids)))
    count = len(cells) * (spec.samples if randoms else 1)
    rng = np.random.default_rng(spec.seed)
    draws = {a.name: _sample(a, rng, count) for a in randoms}
    out = []
    for i in range(count):
        cell = cells[i // spec.samples] if randoms else cells[i]
        values = dict(zip((a.name for a in grids), cell, strict=True))
        values.update({name: float(v[i]) for name, v in draws.items()})
        out.append({a.name: float(values[a.name]) for a in spec.axes})
    return out


def _absolute_inputs(data: dict[str, Any], folder: Path) -> list[Path]:
    """Make the URDF and CSV paths absolute (the point's file lives elsewhere); the files."""
    files = []
    robot = data.get("robot")
    if isinstance(robot, dict) and isinstance(robot.get("urdf"), str):
        robot["urdf"] = str((folder / robot["urdf"]).resolve())
        files.append(Path(robot["urdf"]))
    section: dict[str, Any] = data["task"] if isinstance(data.get("task"), dict) else {}
    for kind in ("motion", "force"):
        for profile in (section.get(kind) or {}).values():
            if isinstance(profile, dict) and isinstance(profile.get("csv"), str):
                profile["csv"] = str((folder / profile["csv"]).resolve())
                files.append(Path(profile["csv"]))
    return files


def _digest(path: Path) -> str:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return "missing"


def sweep_points(spec: SweepSpec) -> list[Point]:
    """The sweep's points with their task files (YAML text): the task with the sweep's
    fixed values, the point's axis values and simulate's controller, so that each file
    alone reproduces its point."""
    doc = load_document(spec.task)
    base = copy.deepcopy(doc.data) if isinstance(doc.data, dict) else {}
    inputs = _absolute_inputs(base, spec.task.parent)
    digests = {str(p): _digest(p) for p in inputs}
    for _, path, value in spec.fixed:
        apply_value(base, path, "set", value, doc.location(()))
    if spec.run == "simulate" and spec.controller is not None:
        # the point's file alone reproduces it: `hybridtask simulate points/<hash>.yaml`
        simulate = base.setdefault("simulate", {})
        if isinstance(simulate, dict):
            simulate["controller"] = spec.controller
    points = []
    for index, values in enumerate(axis_values(spec)):
        data = copy.deepcopy(base)
        for axis in spec.axes:
            apply_value(data, axis.path, axis.mode, values[axis.name], axis.location)
        text = (f"# hybridtask sweep {spec.name}, point {index}: "
                + ", ".join(f"{k} = {v!r}" for k, v in values.items())
                + f"\n# from {spec.task.resolve()}\n"
                + yaml.safe_dump(data, sort_keys=False, allow_unicode=True, width=100))
        full = json.dumps({"task": data, "run": spec.run, "controller": spec.controller,
                           "keep": list(spec.keep), "inputs": digests}, sort_keys=True)
        points.append(Point(index, values, hashlib.sha256(full.encode()).hexdigest()[:16],
                            text))
    return points
