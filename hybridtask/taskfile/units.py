"""Units of the environment's coordinates and force components, for the tracking checks
(docs/task-format.md#units).

A coordinate is ``rad`` or ``m``: as its ``unit`` says, else ``rad`` if Γ(s) uses it as an
angle (in a rotation angle, or in an argument of sin, cos or tan of the pose), else ``m``.
A force component is ``N`` or ``Nm`` (N·m): as its column's ``unit`` says, else from the
column of Y that it multiplies (16): moment entries all 0 -> N, force entries all 0 -> Nm,
both -> the ``unit`` is required. Computed columns: λ_A,i is the generalized force on s_D,i
(T_DᵀY_A = I), N for a length and Nm for an angle; a computed reaction column is the
projection of the wrench axis it was picked from (docs/model.md#reaction-forces), N for a
force axis and Nm for a moment axis.
"""

from __future__ import annotations

import casadi

from hybridtask.errors import TaskFileError
from hybridtask.taskfile.expressions import (
    RESERVED_NAMES,
    argument_names,
    expression_names,
    parse_expression,
)
from hybridtask.taskfile.spec import EnvironmentSpec, Expr

__all__ = ["COORDINATE_UNITS", "FORCE_UNITS", "coordinate_units", "force_units"]

COORDINATE_UNITS = ("rad", "m")
FORCE_UNITS = ("N", "Nm")
_ANGLE_FUNCTIONS = frozenset({"sin", "cos", "tan"})


def coordinate_units(env: EnvironmentSpec) -> tuple[str, ...]:
    """The unit of each coordinate of s = (s_K, s_D): ``rad`` or ``m``."""
    pose = env.pose
    angles = set().union(*(expression_names(r.angle) for r in pose.rotation))
    for expr in (*pose.position, *(r.angle for r in pose.rotation)):
        angles |= argument_names(expr, _ANGLE_FUNCTIONS)
    return tuple(c.unit or ("rad" if c.name in angles else "m")
                 for c in (*env.kinematic, *env.dynamic))


def _is_zero(expr: Expr) -> bool:
    symbols = {n: casadi.SX.sym(n) for n in expression_names(expr) - RESERVED_NAMES}
    return bool(parse_expression(expr, symbols).is_zero())


def _column_unit(env: EnvironmentSpec, name: str, column: tuple[Expr, ...]) -> str:
    if name in env.force_units:
        return env.force_units[name]
    force = not all(_is_zero(x) for x in column[:3])
    moment = not all(_is_zero(x) for x in column[3:])
    if force and moment:
        raise TaskFileError(
            env.column_locations.get(name, env.location),
            f"the column '{name}' has force and moment entries, so the unit of its component "
            f"is not known: write it as {{direction: [...], unit: N}} (a force) or "
            f"{{direction: [...], unit: Nm}} (a moment)")
    return "Nm" if moment else "N"


def force_units(env: EnvironmentSpec, reaction_selection: tuple[int, ...] | None = None
                ) -> tuple[str, ...]:
    """The unit of each force component, λ_A then λ_R: ``N`` or ``Nm``.

    ``reaction_selection``: the wrench axes a computed Y_R's columns were picked from
    (:attr:`hybridtask.model.environment.EnvironmentModel.reaction_selection`); without it,
    computed reaction columns are left out.
    """
    k = len(env.kinematic)
    if env.active is not None:
        active = [_column_unit(env, n, c) for n, c in env.active.items()]
    else:
        active = ["N" if unit == "m" else "Nm" for unit in coordinate_units(env)[k:]]
    if env.reaction is not None:
        reaction = [_column_unit(env, n, c) for n, c in env.reaction.items()]
    else:
        reaction = ["N" if j < 3 else "Nm" for j in reaction_selection or ()]
    return (*active, *reaction)
