"""Rotations as quaternions: Eigen's algorithm written once, symbolically (CasADi), and
evaluated on numpy blocks (the quaternions of /tf and /scene)."""

from __future__ import annotations

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from hybridtask.model.buffered import MappedFunction

__all__ = ["quaternion_of", "quaternions"]


def quaternion_of(R: ca.SX) -> ca.SX:
    """(x, y, z, w) (4×L) of the rotation matrices R = [R₁ … R_L] (3×3L) by Eigen's
    algorithm, as ``pin.Quaternion(Rᵢ).coeffs()``: from the trace where it is > 0 (w > 0),
    else from the largest diagonal entry i (that component > 0)."""
    m = [[R[a, b::3] for b in range(3)] for a in range(3)]  # entry (a, b) of each, 1×L
    trace = m[0][0] + (m[1][1] + m[2][2])  # Eigen's order of the sum
    t = ca.sqrt(trace + 1.0)
    half = 0.5 / t
    from_trace = ca.vertcat((m[2][1] - m[1][2]) * half, (m[0][2] - m[2][0]) * half,
                            (m[1][0] - m[0][1]) * half, 0.5 * t)
    by_axis = []
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        ti = ca.sqrt(m[i][i] - m[j][j] - m[k][k] + 1.0)
        hi = 0.5 / ti
        xyz: list[ca.SX] = [ca.SX(0.0)] * 3
        xyz[i] = 0.5 * ti
        xyz[j] = (m[j][i] + m[i][j]) * hi
        xyz[k] = (m[k][i] + m[i][k]) * hi
        by_axis.append(ca.vertcat(*xyz, (m[k][j] - m[j][k]) * hi))
    first = m[1][1] > m[0][0]
    largest = ca.if_else(first, m[1][1], m[0][0])
    diagonal = ca.if_else(ca.repmat(m[2][2] > largest, 4, 1), by_axis[2],
                          ca.if_else(ca.repmat(first, 4, 1), by_axis[1], by_axis[0]))
    return ca.if_else(ca.repmat(trace > 0.0, 4, 1), from_trace, diagonal)


_R = ca.SX.sym("R", 3, 3)
_QUATERNIONS = MappedFunction(ca.Function("quaternion", [ca.vec(_R)], [quaternion_of(_R)]))


def quaternions(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """(x, y, z, w) (N, 4) of rotation matrices R (N, 3, 3): :func:`quaternion_of`, bit for
    bit ``pin.Quaternion(R).coeffs()``, one evaluation for the N."""
    R = np.asarray(R, dtype=np.float64)
    if not len(R):
        return np.zeros((0, 4))
    # a matrix a column, column-major
    return _QUATERNIONS(np.swapaxes(R, 1, 2).reshape(len(R), 9).T)
