"""The coupled system's state, and the work terms of a step (docs/model.md#energy-balance)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = ["State", "Work"]

Array = NDArray[np.float64]


class State(NamedTuple):
    """The coupled system's state."""

    q: Array
    qdot: Array
    s: Array
    sdot: Array


class Work(NamedTuple):
    """Work over one step [J] (docs/model.md#energy-balance)."""

    input: float  # ∫uᵀq̇ dt
    robot_damping: float  # ∫q̇ᵀDq̇ dt
    contact: float  # ∫vᵀF dt, into the environment
    environment_dissipation: float  # ∫ṡ_Dᵀ(∂R_E/∂ṡ_D − extra) dt
