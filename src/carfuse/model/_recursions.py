"""Compiled first-order recursions of the sensor-error model (its own module so that
importing :mod:`carfuse.model.sensor_error`, which Snakemake's parse and light jobs do,
does not load numba).

Why not :func:`scipy.signal.lfilter`: importing :mod:`scipy.signal` costs a Monte-Carlo
shard job ~0.6 s of start-up (``python -X importtime``, issue 18) for one recursion.
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["ar1_filter"]


@nb.njit(cache=True)
def ar1_filter(a: float, drive: np.ndarray) -> np.ndarray:  # pragma: no cover (compiled)
    """``y_0 = u_0``, ``y_i = u_i + a·y_{i−1}`` for the drive ``u`` (shape (n,)); shape (n,).

    The same floating-point operations, in the same order, as
    ``scipy.signal.lfilter([1.0], [1.0, -a], u)`` (its direct form II transposed state
    is ``0·u_i + a·y_i``, exactly ``a·y_i``), so the result is bit-identical (tested).
    """
    n = drive.shape[0]
    y = np.empty(n)
    if n == 0:
        return y
    y[0] = drive[0]
    for i in range(1, n):
        y[i] = drive[i] + a * y[i - 1]
    return y
