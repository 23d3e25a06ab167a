"""Early check of every expression of a task: valid syntax, and only the names allowed there.

Each expression is compiled once over dummy symbols, so a typo is reported by ``validate``
(exit code 2) before any robot or environment maths runs.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import casadi

from hybridtask.errors import ExpressionError, UnknownNameError
from hybridtask.taskfile.expressions import parse_expression
from hybridtask.taskfile.spec import EnvironmentSpec, Expr, Task

__all__ = ["check_expressions", "force_names"]


def force_names(env: EnvironmentSpec) -> tuple[list[str], list[str]]:
    """Names of the active and reaction force components (given, or the defaults)."""
    e = len(env.kinematic) + len(env.dynamic)
    active = (
        list(env.active) if env.active is not None else [f"lambda_{c.name}" for c in env.dynamic]
    )
    reaction = (
        list(env.reaction) if env.reaction is not None else [f"r{i + 1}" for i in range(6 - e)]
    )
    return active, reaction


class _Scope:
    """Every symbol of the task, each with what it is (for messages)."""

    def __init__(self, task: Task) -> None:
        env = task.environment
        self.kinds: dict[str, str] = {name: "a parameter" for name in task.parameters}
        for group, coordinates in (("kinematic", env.kinematic), ("dynamic", env.dynamic)):
            for c in coordinates:
                self.kinds[c.name] = f"a {group} coordinate"
                self.kinds[f"{c.name}_dot"] = f"the rate of a {group} coordinate"
        active, reaction = force_names(task.environment)
        self.kinds.update({name: "an active force component" for name in active})
        self.kinds.update({name: "a reaction force component" for name in reaction})
        self.symbols = {name: casadi.SX.sym(name) for name in self.kinds}

    def check(
        self, expr: Expr, allowed: Iterable[str], where: str, *, allow_comparison: bool = False
    ) -> None:
        names = set(allowed)
        symbols: Mapping[str, casadi.SX] = {n: s for n, s in self.symbols.items() if n in names}
        try:
            parse_expression(expr, symbols, allow_comparison=allow_comparison)
        except UnknownNameError as e:
            kind = self.kinds.get(e.name)
            if kind is None:
                raise
            listing = ", ".join(sorted(names)) or "(only numbers and pi)"
            raise ExpressionError(
                e.location,
                f"'{e.name}' is {kind} and cannot be used in {where}. Allowed names: {listing}",
            ) from e


def check_expressions(task: Task) -> None:
    """Compile every expression of ``task`` over the names allowed where it is written."""
    scope = _Scope(task)
    env = task.environment
    parameters = list(task.parameters)
    coordinates = [c.name for c in (*env.kinematic, *env.dynamic)]
    dynamic = [c.name for c in env.dynamic]
    rates = [f"{name}_dot" for name in coordinates]
    for value in task.robot.locked_joints.values():
        scope.check(value, parameters, "a locked joint's value")
    for c in (*env.kinematic, *env.dynamic):
        scope.check(c.initial, parameters, "an initial value")
        scope.check(c.velocity, parameters, "an initial velocity")
    geometric = [*parameters, *coordinates]
    for item in env.pose.position:
        scope.check(item, geometric, "the pose")
    for rotation in env.pose.rotation:
        scope.check(rotation.angle, geometric, "the pose")
    for weight in (env.weight_linear, env.weight_angular):
        if weight is not None:
            scope.check(weight, geometric, "the weights")
    for columns in (env.reaction or {}, env.active or {}):
        for column in columns.values():
            for item in column:
                scope.check(item, geometric, "a force direction")
    if env.urdf is not None:
        obj = env.urdf
        for value in (*obj.offset[0], *obj.offset[1], *obj.placement[0], *obj.placement[1]):
            scope.check(value, parameters, "the object's placement or offset")
        for value in (*obj.locked.values(), *obj.damping.values(), *obj.friction.values(),
                      obj.friction_velocity):
            scope.check(value, parameters, "a constant of the object's joints")
        both = [*parameters, *dynamic, *(f"{name}_dot" for name in dynamic)]
        for force in obj.force.values():
            scope.check(force, both, "a generalized force")
    if env.lagrangian is not None:
        lag = env.lagrangian
        dynamic_rates = [f"{name}_dot" for name in dynamic]
        both = [*parameters, *dynamic, *dynamic_rates]
        scope.check(lag.kinetic, both, "the kinetic energy")
        scope.check(lag.potential, [*parameters, *dynamic], "the potential energy")
        scope.check(lag.dissipation, both, "the dissipation")
        for force in lag.force.values():
            scope.check(force, both, "a generalized force")
    for profile in (*task.task.motion.values(), *task.task.force.values()):
        for waypoint in profile.waypoints or ():
            scope.check(waypoint, parameters, "a waypoint")
    active, reaction = force_names(task.environment)
    everything = [*parameters, *coordinates, *rates, *active, *reaction]
    for constraint in task.checks.constraints:
        scope.check(constraint.expression, everything, "a constraint", allow_comparison=True)
