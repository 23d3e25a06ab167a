"""The sweep file (docs/sweep-format.md): a task, axes over its numbers, what to run.

Read like a task file: the hardened YAML loader (locations of every node), the JSON Schema
``sweep.schema.json`` with the same friendly messages, numbers as constant expressions; every
error is a :class:`~hybridtask.errors.TaskFileError` at file:line:col (exit 2).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hybridtask.errors import Location, TaskFileError
from hybridtask.taskfile.loader import Document, FieldPath, load_document
from hybridtask.taskfile.numbers import NumberReader
from hybridtask.taskfile.schema import validate_schema

__all__ = ["DISTRIBUTIONS", "FIGURES", "Axis", "SweepSpec", "apply_value", "load_sweep",
           "target_path"]

GRIDS = ("values", "linspace")
DISTRIBUTIONS = ("uniform", "normal", "log_uniform")
FIGURES = ("checks", "worst", "peak_torque", "tracking")
_PLACEMENT = {"x": ("xyz", 0), "y": ("xyz", 1), "z": ("xyz", 2),
              "roll": ("rpy", 0), "pitch": ("rpy", 1), "yaw": ("rpy", 2)}
_PART = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)")


@dataclass(frozen=True)
class Axis:
    """One axis: its name (a column), target path, mode, unit, and grid or distribution."""

    name: str
    vary: str
    path: FieldPath  # into the task file's data
    mode: str  # set | scale | add
    unit: str
    kind: str  # values | linspace | uniform | normal | log_uniform
    values: tuple[float, ...]  # the grid's values, or the distribution's two numbers
    location: Location

    @property
    def random(self) -> bool:
        """A random axis (sampled), not a grid."""
        return self.kind in DISTRIBUTIONS


@dataclass(frozen=True)
class SweepSpec:
    """A sweep file, typed."""

    path: Path
    name: str
    description: str
    task: Path
    run: str  # validate | compile | simulate
    controller: str | None
    axes: tuple[Axis, ...]
    samples: int
    seed: int
    fixed: tuple[tuple[str, FieldPath, float], ...]  # (target, path, value)
    keep: tuple[str, ...]
    source: str


def target_path(target: str, location: Location) -> FieldPath:
    """The task-file field path of a target: ``robot.base.x`` -> robot.base.xyz[0]."""
    parts: list[str | int] = []
    for piece in target.split("."):
        m = _PART.fullmatch(piece)
        if m is None:
            parts = []
            break
        parts.append(m.group(1))
        parts.extend(int(i) for i in re.findall(r"\[(\d+)\]", m.group(2) or ""))
    if not parts:
        raise TaskFileError(location, f"invalid target '{target}': expected a field path such "
                            "as parameters.m_c, robot.base.x or task.motion.s_D.times[0]")
    if (len(parts) == 3 and parts[0] == "robot" and parts[1] in ("base", "tool")
            and parts[2] in _PLACEMENT):
        field, i = _PLACEMENT[str(parts[2])]
        return ("robot", parts[1], field, i)
    if parts[0] not in ("parameters", "robot", "task", "simulate", "checks"):
        raise TaskFileError(location, f"invalid target '{target}': a sweep varies parameters, "
                            "robot, task, simulate or checks fields (the environment's "
                            "expressions read the parameters)")
    return tuple(parts)


def _unit(path: FieldPath, mode: str) -> str:
    """The unit of a target for plots [m, rad, s, Hz, ×]."""
    if mode == "scale" or path[:2] == ("simulate", "scale") or path[-1] == "damping_scale":
        return "×"
    if path[:2] in (("robot", "base"), ("robot", "tool")):
        return "m" if path[2] == "xyz" else "rad"
    last = next((p for p in reversed(path) if isinstance(p, str)), "")
    return {"rate": "Hz", "duration": "s", "times": "s", "max_velocity": "unit/s",
            "max_acceleration": "unit/s²", "max_jerk": "unit/s³"}.get(last, "")


def _number(value: Any) -> float | None:
    if isinstance(value, bool):
        return None
    if isinstance(value, int | float):
        return float(value)
    if isinstance(value, str):
        from hybridtask.taskfile.expressions import as_expr, evaluate_constant

        try:
            return evaluate_constant(as_expr(value, Location("<nominal>", 1, 1)), {})
        except TaskFileError:
            return None
    return None


def apply_value(data: dict[str, Any], path: FieldPath, mode: str, value: float,
                where: Location) -> None:
    """Set the field at ``path`` of the task's data to ``value`` (``set``), its nominal × value
    (``scale``) or + value (``add``); a list is changed element by element. The nominal of
    ``simulate.set.NAME`` is the parameter NAME; of ``simulate.scale.NAME``, 1."""
    node: Any = data
    for i, part in enumerate(path[:-1]):
        nxt = path[i + 1]
        if isinstance(node, dict):
            if part not in node or node[part] is None:
                if mode != "set" and path[:1] != ("simulate",):
                    raise TaskFileError(where, f"the task has no {_text(path[:i + 1])} to "
                                        f"{mode}")
                node[part] = [0.0, 0.0, 0.0] if isinstance(nxt, int) else {}
            node = node[part]
        elif isinstance(node, list) and isinstance(part, int) and part < len(node):
            node = node[part]
        else:
            raise TaskFileError(where, f"the task has no field {_text(path[:i + 1])}")
    last = path[-1]
    if isinstance(node, list):
        if not isinstance(last, int) or last >= len(node):
            raise TaskFileError(where, f"the task has no field {_text(path)}")
    elif not isinstance(node, dict):
        raise TaskFileError(where, f"the task has no field {_text(path)}")
    current = node.get(last) if isinstance(node, dict) else node[int(last)]
    if current is None and path[:2] == ("simulate", "set"):
        current = data.get("parameters", {}).get(last)
    if current is None and path[:2] == ("simulate", "scale"):
        current = 1.0
    if mode == "set":
        node[last] = value  # type: ignore[index]
        return
    values = current if isinstance(current, list) else [current]
    nominal = [_number(v) for v in values]
    if not values or any(v is None for v in nominal):
        raise TaskFileError(where, f"cannot {mode} {_text(path)}: its nominal value "
                            f"{current!r} is not a number")
    out = [v * value if mode == "scale" else v + value for v in nominal]  # type: ignore[operator]
    node[last] = out if isinstance(current, list) else out[0]  # type: ignore[index]


def _text(path: FieldPath) -> str:
    from hybridtask.taskfile.loader import format_path

    return format_path(path)


def _axis(doc: Document, read: NumberReader, name: str, data: dict[str, Any]) -> Axis:
    where = doc.location(("axes", name))
    kinds = [k for k in (*GRIDS, *DISTRIBUTIONS) if k in data]
    if len(kinds) != 1:
        raise TaskFileError(where, f"axis '{name}': expected exactly one of "
                            f"{', '.join((*GRIDS, *DISTRIBUTIONS))}, got "
                            f"{', '.join(kinds) or 'none'}")
    kind = kinds[0]
    at: FieldPath = ("axes", name, kind)
    values: tuple[float, ...]
    if kind == "values":
        values = tuple(read((*at, i), v) for i, v in enumerate(data[kind]))
    elif kind == "linspace":
        a, b = read((*at, 0), data[kind][0]), read((*at, 1), data[kind][1])
        count = int(data[kind][2])
        values = tuple(a + (b - a) * i / (count - 1) for i in range(count)) if count > 1 else (a,)
    else:
        lo, hi = read((*at, 0), data[kind][0]), read((*at, 1), data[kind][1])
        if kind == "normal" and not hi >= 0:
            raise TaskFileError(doc.location((*at, 1)), f"axis '{name}': the standard "
                                f"deviation must be >= 0, got {hi:g}")
        if kind != "normal" and not hi >= lo:
            raise TaskFileError(doc.location((*at, 1)), f"axis '{name}': expected high >= "
                                f"low ({lo:g}), got {hi:g}")
        values = (lo, hi)
    mode = str(data.get("mode", "set"))
    path = target_path(str(data["vary"]), doc.location(("axes", name, "vary")))
    unit = str(data["unit"]) if "unit" in data else _unit(path, mode)
    return Axis(name, str(data["vary"]), path, mode, unit, kind, values, where)


def load_sweep(path: str | Path) -> SweepSpec:
    """Read, validate and type the sweep file at ``path``."""
    doc = load_document(path)
    validate_schema(doc, "sweep.schema.json", "sweep")
    data = doc.data
    read = NumberReader(doc, {})
    axes = tuple(_axis(doc, read, name, a) for name, a in data["axes"].items())
    random = [a for a in axes if a.random]
    if "samples" in data and not random:
        raise TaskFileError(doc.location(("samples",)), "samples is for random axes "
                            "(uniform, normal, log_uniform); this sweep has none")
    if random and "samples" not in data:
        raise TaskFileError(random[0].location, f"axis '{random[0].name}' is random: give "
                            "samples (how many random points per grid point)")
    targets: dict[FieldPath, str] = {}
    for a in axes:
        if a.path in targets:
            raise TaskFileError(a.location, f"axis '{a.name}' varies {a.vary}, as axis "
                                f"'{targets[a.path]}' does")
        targets[a.path] = a.name
    fixed = tuple((target, target_path(target, doc.key_location(("fixed", target))),
                   read(("fixed", target), value))
                  for target, value in (data.get("fixed") or {}).items())
    if data["run"] != "simulate" and "controller" in data:
        raise TaskFileError(doc.key_location(("controller",)), "controller is for run: "
                            f"simulate, not {data['run']}")
    task = (doc.path.parent / data["task"])
    if not task.is_file():
        raise TaskFileError(doc.location(("task",)), f"the task file {data['task']!r} does not "
                            f"exist (relative to {doc.path.parent})")
    return SweepSpec(path=doc.path, name=data["name"], description=data.get("description", ""),
                     task=task, run=data["run"], controller=data.get("controller"), axes=axes,
                     samples=int(data.get("samples", 1)), seed=int(data.get("seed", 0)),
                     fixed=fixed, keep=tuple(data.get("keep", FIGURES)), source=doc.text)

