"""The energy balance of a run, accumulated a block of samples at a time
(docs/model.md#energy-balance)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from hybridtask.model.system import ContactSystem
from hybridtask.run.checks import CheckTracker
from hybridtask.run.state import State

__all__ = ["EnergyAccount"]

Array = NDArray[np.float64]


class EnergyAccount:
    """The work over the steps of a run (:class:`~hybridtask.run.state.Work`'s order) [J]
    and the balance of the robot and of the environment against their energies."""

    def __init__(self, system: ContactSystem, x0: State) -> None:
        self.system = system
        self.E0 = system.energies(*x0)
        self.work = np.zeros(4)
        self.abs_contact = 0.0  # ∫|vᵀF| [J]
        self.abs_input = 0.0  # ∫|uᵀq̇| [J]

    def add_many(self, works: Array) -> None:
        """The work over steps, one row each."""
        self.work += works.sum(axis=0)
        self.abs_contact += float(np.abs(works[:, 2]).sum())
        self.abs_input += float(np.abs(works[:, 0]).sum())

    def add_rows(self, start: dict[str, Array], works: Array) -> tuple[Array, Array]:
        """:meth:`add_many`, summing one step after the other; returns, at each sample of
        the block (states ``start``: q, qdot, s, sdot), the work done before it (N, 4) and
        the (robot, environment) balance residuals (N, 2) [J]. ``works`` are the block's
        steps: N rows, or N − 1 when the block ends the run (no step after its last
        sample)."""
        N = len(start["q"])
        work = np.cumsum(np.vstack((self.work, works)), axis=0)
        E = self.system.energies_each(start["q"], start["qdot"], start["s"], start["sdot"])
        self.work = work[-1].copy()
        self.abs_contact += float(np.abs(works[:, 2]).sum())
        self.abs_input += float(np.abs(works[:, 0]).sum())
        work = work[:N]
        robot = work[:, 0] - (E[:, 0] - self.E0[0]) - work[:, 1] - work[:, 2]
        env = work[:, 2] - (E[:, 1] - self.E0[1]) - work[:, 3]
        return work, np.column_stack((robot, env))

    def residuals(self, x: State) -> tuple[float, float]:
        """(robot, environment) residuals at x relative to the work transferred."""
        E_robot, E_env = self.system.energies(*x)
        w_in, w_damp, w_contact, w_diss = self.work
        robot = w_in - (E_robot - self.E0[0]) - w_damp - w_contact
        env = w_contact - (E_env - self.E0[1]) - w_diss
        scale_env = max(self.abs_contact, 1e-12)
        return abs(robot) / max(self.abs_contact + self.abs_input, 1e-12), abs(env) / scale_env

    def track(self, tracker: CheckTracker, x: State) -> None:
        """The energy balance checks of the whole run, ending at x."""
        r_robot, r_env = self.residuals(x)
        tracker.update("energy_balance_robot", r_robot, None)
        if self.system.environment.d:
            tracker.update("energy_balance_environment", r_env, None)
