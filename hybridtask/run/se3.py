"""SE(3) helpers on stacks of poses."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

__all__ = ["coupling_residuals"]

Array = NDArray[np.float64]


def coupling_residuals(p_k: Array, R_k: Array, p_G: Array, R_G: Array) -> Array:
    """‖log₆(k⁻¹ Γ)‖ for stacks of poses k = (p_k, R_k), Γ = (p_G, R_G): (N, 3), (N, 3, 3)."""
    return np.array([np.linalg.norm(pin.log6(pin.SE3(Rk, pk).actInv(pin.SE3(RG, pG))).vector)
                     for pk, Rk, pG, RG in zip(p_k, R_k, p_G, R_G, strict=True)])
