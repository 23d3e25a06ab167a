"""A run's samples as named arrays: what ``compile`` returns and what its MCAP log holds.

:class:`Trajectory` has one row per sample: t, q, q̇, q̈, u, s, ṡ, s̈, λ_A, λ_R, F and every
per-sample check, with the names of the joints, coordinates and force components. Compile
(``compile_task(..., arrays=True)``) and simulate build it from their blocks, in one place
(:class:`TrajectoryRows`); :func:`read_trajectory` reads the same arrays back from a log, and
:meth:`Trajectory.columns` flattens them into named columns with their units for export.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from hybridtask.model.system import ContactSystem

__all__ = ["ARRAYS", "RunBlock", "Trajectory", "TrajectoryRows", "effort_unit", "json_ready",
           "read_trajectory", "units"]

Array = NDArray[np.float64]

#: the arrays of a :class:`Trajectory`, one row per sample (and its ``checks``)
ARRAYS = ("t", "q", "qdot", "qddot", "u", "s", "sdot", "sddot", "lambda_A", "lambda_R", "F")


@dataclass(frozen=True)
class Trajectory:
    """The samples of a run, one row each (docs/model.md for frames and signs)."""

    t: Array  # (N,) [s]
    q: Array  # (N, n) joint positions [rad or m]
    qdot: Array  # (N, n) [rad/s or m/s]
    qddot: Array  # (N, n) [rad/s² or m/s²]
    u: Array  # (N, n) joint torques [N·m or N]
    s: Array  # (N, e) environment coordinates (s_K, s_D) [rad or m]
    sdot: Array  # (N, e)
    sddot: Array  # (N, e)
    lambda_A: Array  # (N, d) active force components [N or N·m]
    lambda_R: Array  # (N, 6 − e) reaction force components [N or N·m]
    F: Array  # (N, 6) wrench on the environment at C, world axes: force [N], torque [N·m]
    checks: Mapping[str, Array]  # each per-sample check, (N,)
    joint_names: tuple[str, ...]
    joint_units: tuple[str, ...]  # "rad" or "m" per joint
    coordinate_names: tuple[str, ...]
    active_names: tuple[str, ...]
    reaction_names: tuple[str, ...]
    coordinate_units: tuple[str, ...] = ()  # "rad" or "m" per coordinate of s
    force_units: tuple[str, ...] = ()  # "N" or "N·m" per component, λ_A then λ_R

    def __len__(self) -> int:
        return len(self.t)

    @property
    def lam(self) -> Array:
        """(N, d + 6 − e) λ_A then λ_R [N or N·m], in the order of :attr:`force_names`."""
        return np.hstack((self.lambda_A, self.lambda_R))

    @property
    def force_names(self) -> tuple[str, ...]:
        """The names of the force components, λ_A then λ_R."""
        return (*self.active_names, *self.reaction_names)

    @classmethod
    def from_blocks(cls, blocks: Iterable[RunBlock], system: ContactSystem) -> Trajectory:
        """The trajectory of a run's blocks, in order (:class:`TrajectoryRows`)."""
        rows = TrajectoryRows()
        for block in blocks:
            rows.add(block)
        return rows.trajectory(system)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (also with ``allow_nan=False``): the arrays as nested lists, a
        non-finite number as its string ("nan", "inf", "-inf"), with the names."""
        out: dict[str, Any] = {}
        for name in ARRAYS:
            out[name] = json_ready(getattr(self, name))
        out["checks"] = {k: json_ready(v) for k, v in self.checks.items()}
        for name in ("joint_names", "joint_units", "coordinate_names", "coordinate_units",
                     "active_names", "reaction_names", "force_units"):
            out[name] = list(getattr(self, name))
        return out

    def columns(self) -> dict[str, Array]:
        """One named column per number, its unit in brackets: ``q.shoulder_pan_joint [rad]``,
        ``F.fx [N]``, ``check.cond_Q [1]``."""
        cols: dict[str, Array] = {"t [s]": self.t}
        for prefix, values, suffix in (("q", self.q, ""), ("qdot", self.qdot, "/s"),
                                       ("qddot", self.qddot, "/s²")):
            for j, (name, unit) in enumerate(zip(self.joint_names, self.joint_units,
                                                 strict=True)):
                cols[f"{prefix}.{name} [{unit}{suffix}]"] = values[:, j]
        for j, (name, unit) in enumerate(zip(self.joint_names, self.joint_units, strict=True)):
            cols[f"u.{name} [{effort_unit(unit)}]"] = self.u[:, j]
        s_units = self.coordinate_units or ("",) * len(self.coordinate_names)
        for prefix, values, suffix in (("s", self.s, ""), ("sdot", self.sdot, "/s"),
                                       ("sddot", self.sddot, "/s²")):
            for j, (name, unit) in enumerate(zip(self.coordinate_names, s_units, strict=True)):
                cols[f"{prefix}.{name}{f' [{unit}{suffix}]' if unit else ''}"] = values[:, j]
        d = len(self.active_names)
        f_units = self.force_units or ("",) * (d + len(self.reaction_names))
        for prefix, values, names, unit_of in (
                ("lambda_A", self.lambda_A, self.active_names, f_units[:d]),
                ("lambda_R", self.lambda_R, self.reaction_names, f_units[d:])):
            for j, (name, unit) in enumerate(zip(names, unit_of, strict=True)):
                cols[f"{prefix}.{name}{f' [{unit}]' if unit else ''}"] = values[:, j]
        for j, axis in enumerate(("fx", "fy", "fz", "mx", "my", "mz")):
            cols[f"F.{axis} [{'N' if j < 3 else 'N·m'}]"] = self.F[:, j]
        for name, values in self.checks.items():
            cols[f"check.{name}"] = values
        return cols


def effort_unit(joint_unit: str) -> str:
    """The unit of a joint's effort: "N·m" of a revolute joint ("rad"), "N" of a prismatic
    one ("m"), "" where the joint's unit is not known."""
    return {"rad": "N·m", "m": "N"}.get(joint_unit, "")


def units(system: ContactSystem) -> dict[str, tuple[str, ...]]:
    """The units of a system's joints ("rad" revolute, "m" prismatic), coordinates ("rad" or
    "m", docs/task-format.md#units) and force components ("N" or "N·m")."""
    from hybridtask.taskfile.units import coordinate_units, force_units

    joints = tuple("m" if "Prismatic" in joint.shortname() else "rad"
                   for joint in system.robot.model.joints[1:] if joint.nv)
    env = system.environment
    forces = force_units(system.task.environment, env.reaction_selection)
    return {"joint_units": joints,
            "coordinate_units": coordinate_units(system.task.environment),
            "force_units": tuple("N·m" if unit == "Nm" else unit for unit in forces)}


class RunBlock(Protocol):
    """A block of a run's samples, compile's or simulate's (one row per sample)."""

    @property
    def t(self) -> Array: ...
    start: dict[str, Array]  # q, qdot, s, sdot at each sample
    step: dict[str, Array]  # qddot, sddot, lambda (λ_A; λ_R), F at each sample
    u: Array
    checks: dict[str, Array]  # each per-sample check's value at each row


#: (the array's name, where a block has it) of every array of a :class:`Trajectory` but λ
_SOURCES = (("t", None), ("q", "start"), ("qdot", "start"), ("qddot", "step"), ("u", None),
            ("s", "start"), ("sdot", "start"), ("sddot", "step"), ("lambda", "step"),
            ("F", "step"))


class TrajectoryRows:
    """The rows of a run's blocks, kept for its :class:`Trajectory`: an observer of the run
    (compile's and simulate's). Keeps only the trajectory's arrays, not the blocks."""

    def __init__(self) -> None:
        self.parts: dict[str, list[Array]] = {name: [] for name, _ in _SOURCES}
        self.checks: dict[str, list[Array]] = {}

    def add(self, block: RunBlock) -> None:
        for name, where in _SOURCES:
            self.parts[name].append(getattr(block, name) if where is None
                                    else getattr(block, where)[name])
        for name, values in block.checks.items():
            self.checks.setdefault(name, []).append(values)

    def trajectory(self, system: ContactSystem) -> Trajectory:
        """The rows kept, as the trajectory of ``system``."""
        env, n = system.environment, system.robot.n
        widths = {"t": 0, "q": n, "qdot": n, "qddot": n, "u": n, "s": env.e, "sdot": env.e,
                  "sddot": env.e, "lambda": env.d + 6 - env.e, "F": 6}

        def stack(name: str) -> Array:
            parts = self.parts[name]
            if parts:
                return np.concatenate(parts)
            return np.zeros((0, widths[name]) if widths[name] else 0)

        lam = stack("lambda")
        return Trajectory(
            t=stack("t"), q=stack("q"), qdot=stack("qdot"), qddot=stack("qddot"), u=stack("u"),
            s=stack("s"), sdot=stack("sdot"), sddot=stack("sddot"), lambda_A=lam[:, :env.d],
            lambda_R=lam[:, env.d:], F=stack("F"),
            checks={name: np.concatenate(parts) for name, parts in self.checks.items()},
            joint_names=system.robot.joint_names, **units(system), coordinate_names=env.names,
            active_names=env.active_names, reaction_names=env.reaction_names)


def json_ready(value: Any) -> Any:
    """``value`` for :func:`json.dumps` with ``allow_nan=False``: arrays as nested lists,
    mappings (their keys as strings) and sequences item by item, a non-finite number as its
    string ("nan", "inf", "-inf"), numpy scalars as Python numbers."""
    if isinstance(value, np.ndarray):
        if value.dtype.kind == "f" and not np.isfinite(value).all():
            shown = value.astype(object)
            bad = ~np.isfinite(value)
            shown[bad] = [str(float(x)) for x in value[bad]]
            return shown.tolist()
        return value.tolist()
    if isinstance(value, Mapping):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value


def _names(message: Mapping[str, Any], key: str) -> tuple[str, ...]:
    value = message.get(key, {})
    return tuple(value) if isinstance(value, Mapping) else ()


def read_trajectory(path: str | os.PathLike[str]) -> Trajectory:
    """The arrays of a log written by ``hybridtask compile`` (every CRC checked)."""
    from hybridtask.log import log_arrays, read_log

    log = read_log(path)
    js = log_arrays(log, "/joint_states", ["t", "joints.position", "joints.velocity",
                                           "joints.acceleration", "joints.effort"])
    es = log_arrays(log, "/environment/state", ["s", "s_dot", "s_ddot"])
    wr = log_arrays(log, "/contact/wrench", ["wrench"])
    la = log_arrays(log, "/contact/lambda", ["active", "reaction"])
    first = {topic: next(iter(log.messages(topic)))[1]
             for topic in ("/joint_states", "/environment/state", "/contact/lambda", "/checks")
             if log.topics.get(topic)}
    check_names = _names(first.get("/checks", {}), "values")
    checks = log_arrays(log, "/checks", [f"values.{n}" for n in check_names]) if check_names \
        else {}
    joints = tuple(j["name"] for j in first["/joint_states"]["joints"])
    recorded = log.summary.get("units", {})
    units = {key: tuple(recorded.get(key, ())) for key in ("joint_units", "coordinate_units",
                                                            "force_units")}
    n = len(js["t"])

    def rows(values: Array, width: int) -> Array:
        return values.reshape(n, width) if values.size else np.zeros((n, width))

    active = _names(first["/contact/lambda"], "active")
    reaction = _names(first["/contact/lambda"], "reaction")
    coordinates = _names(first["/environment/state"], "s")
    return Trajectory(
        t=js["t"], q=rows(js["joints.position"], len(joints)),
        qdot=rows(js["joints.velocity"], len(joints)),
        qddot=rows(js["joints.acceleration"], len(joints)),
        u=rows(js["joints.effort"], len(joints)), s=rows(es["s"], len(coordinates)),
        sdot=rows(es["s_dot"], len(coordinates)), sddot=rows(es["s_ddot"], len(coordinates)),
        lambda_A=rows(la["active"], len(active)), lambda_R=rows(la["reaction"], len(reaction)),
        F=rows(wr["wrench"], 6), checks={n_: checks[f"values.{n_}"] for n_ in check_names},
        joint_names=joints, coordinate_names=coordinates, active_names=active,
        reaction_names=reaction, **units)
