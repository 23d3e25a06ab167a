"""User contact constraints, e.g. (53) λ_A ≥ 0 and (54) ‖λ_R‖ ≤ r λ_A
(docs/model.md#contact-constraints).

Each constraint is an expression with one comparison over the parameters, the coordinates,
their rates and the force components by name; its margin (≥ 0 when satisfied) is checked at
every sample.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybridtask.model.buffered import BufferedFunction, MappedFunction
from hybridtask.model.environment import EnvironmentModel
from hybridtask.taskfile.spec import ConstraintSpec

__all__ = ["ContactConstraints"]


class ContactConstraints:
    """The task's contact constraints as one CasADi function of (s, ṡ, λ_A, λ_R)."""

    def __init__(self, constraints: tuple[ConstraintSpec, ...], env: EnvironmentModel) -> None:
        self.names = tuple(f"constraint.{c.name}" for c in constraints)
        lam_A = ca.SX.sym("lambda_A", env.d)
        lam_R = ca.SX.sym("lambda_R", 6 - env.e)
        forces = {name: lam_A[i] for i, name in enumerate(env.active_names)}
        forces.update({name: lam_R[i] for i, name in enumerate(env.reaction_names)})
        margins = [env.parse(c.expression, forces, allow_comparison=True) for c in constraints]
        fn = ca.Function("contact_constraints",
                         [ca.vertcat(env.s_symbol, env.sdot_symbol, lam_A, lam_R, env.p_symbol)],
                         [ca.densify(ca.vertcat(*margins)) if margins else ca.SX(0, 1)])
        self._eval = BufferedFunction(fn)
        self._each = MappedFunction(fn)
        self._p = env.p_values

    def margins(self, s: ArrayLike, sdot: ArrayLike, lambda_A: ArrayLike,
                lambda_R: ArrayLike) -> NDArray[np.float64]:
        """The margin of each constraint (≥ 0: satisfied), in the order of the task file."""
        if not self.names:
            return np.zeros(0)
        return self._eval(s, sdot, lambda_A, lambda_R, self._p)

    def margins_each(self, s: ArrayLike, sdot: ArrayLike, lambda_A: ArrayLike,
                     lambda_R: ArrayLike) -> NDArray[np.float64]:
        """:meth:`margins` at N samples (rows of each argument): (N, constraints), one call
        of the function mapped over N."""
        s = np.atleast_2d(s)
        N = len(s)
        if not self.names:
            return np.zeros((N, 0))
        rows = np.hstack((s, np.atleast_2d(sdot), np.atleast_2d(lambda_A),
                          np.atleast_2d(lambda_R)))
        return self._each(np.vstack((rows.T, np.repeat(self._p[:, None], N, axis=1))))
