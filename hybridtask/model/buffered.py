"""A CasADi function evaluated in place on numpy buffers, at one sample or at N at once.

CasADi's own numpy conversion costs ~20 µs a call; its buffer interface ~1 µs. Every
compiled function of hybridtask (environment terms, kernels, the fused sample kernels) is
called through :class:`BufferedFunction`.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["BufferedFunction", "MappedFunction"]


class BufferedFunction:
    """A CasADi function of one dense input and one dense output (not re-entrant)."""

    def __init__(self, fn: ca.Function) -> None:
        self.fn = fn
        self.arg = np.zeros(fn.nnz_in(0))
        self.res = np.zeros(fn.nnz_out(0))
        self._buffer, self._eval = fn.buffer()
        # SWIG merges (buffer, size) into one argument: the stubs do not know it
        self._buffer.set_arg(0, memoryview(self.arg))  # type: ignore[call-arg, arg-type]
        self._buffer.set_res(0, memoryview(self.res))  # type: ignore[call-arg, arg-type]

    def __call__(self, *inputs: ArrayLike) -> NDArray[np.float64]:
        """The output for the inputs concatenated (matrices column-major); a fresh copy."""
        np.concatenate([np.ravel(x, order="F") for x in inputs], out=self.arg)
        self._eval()
        return self.res.copy()


class MappedFunction:
    """A CasADi function of one dense input and one dense output, evaluated at N samples in
    one call (``fn.map(N)``, buffered, built at the first call of each N). The last
    :attr:`SIZES` sizes are kept: a run uses one or two, its block and its last one."""

    SIZES = 8

    def __init__(self, fn: ca.Function) -> None:
        self.fn = fn
        self._maps: dict[int, BufferedFunction] = {}

    def __call__(self, columns: ArrayLike) -> NDArray[np.float64]:
        """The outputs (N, outputs) of the inputs ``columns`` (inputs, N), a sample a column
        (a fresh array)."""
        x = np.asarray(columns, dtype=np.float64)
        n = x.shape[1]
        mapped = self._maps.get(n)
        if mapped is None:
            if len(self._maps) >= self.SIZES:
                del self._maps[next(iter(self._maps))]
            mapped = self._maps[n] = BufferedFunction(self.fn.map(n))
        return mapped(x).reshape(n, -1)
