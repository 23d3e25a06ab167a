"""Rotations of a block of samples in numpy: the quaternions of /tf for Γ(s)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["quaternions"]


def quaternions(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """(x, y, z, w) (N, 4) of rotation matrices R (N, 3, 3), bit for bit
    ``pin.Quaternion(R).coeffs()`` (Eigen's algorithm, as
    :func:`hybridtask.model.robot_terms.quaternion_of`): from the trace where it is > 0
    (w > 0), else from the largest diagonal entry i (that component > 0). Every branch is
    computed for every sample, then one is picked."""
    R = np.asarray(R, dtype=np.float64)
    m = [[R[:, a, b] for b in range(3)] for a in range(3)]
    trace = m[0][0] + (m[1][1] + m[2][2])  # Eigen's order of the sum
    candidates = np.empty((4, len(R), 4))
    with np.errstate(divide="ignore", invalid="ignore"):  # in the branches not taken
        t = np.sqrt(trace + 1.0)
        half = 0.5 / t
        candidates[3] = np.stack(((m[2][1] - m[1][2]) * half, (m[0][2] - m[2][0]) * half,
                                  (m[1][0] - m[0][1]) * half, 0.5 * t), axis=1)
        for i in range(3):
            j, k = (i + 1) % 3, (i + 2) % 3
            t = np.sqrt(m[i][i] - m[j][j] - m[k][k] + 1.0)
            half = 0.5 / t
            candidates[i, :, i] = 0.5 * t
            candidates[i, :, j] = (m[j][i] + m[i][j]) * half
            candidates[i, :, k] = (m[k][i] + m[i][k]) * half
            candidates[i, :, 3] = (m[k][j] - m[j][k]) * half
    axis = np.where(m[1][1] > m[0][0], 1, 0)
    axis = np.where(m[2][2] > np.where(axis == 1, m[1][1], m[0][0]), 2, axis)
    branch = np.where(trace > 0.0, 3, axis)
    return candidates[branch, np.arange(len(R))]
