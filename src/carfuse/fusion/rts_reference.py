r"""A reference RTS smoother whose gain is solved scale-invariantly (issue 17).

:func:`carfuse.fusion.cdkf.rts_smooth` takes the pseudo-inverse of
:math:`P_{k+1|k}` wherever its computed eigenvalues have
:math:`λ_{min} ≤ 10^{-12} λ_{max}`. That test is not invariant to the states' units:
with ``accel_noise: sampled`` the covariance mixes the unobservable position sums
(variance ~1e-2 m² and growing) with the differences y₁, y₂ pin to ~1e-14 m², and on
the ``paper`` scenario it fires at *every* step (416 of 416, tach_model sampled or
continuous), so the smoother drops exactly the precisely known direction. On data
drawn from its own model (``tests/test_fusion_consistency_selfsim.py``, tach_model
sampled) it is then pessimistic there, z² 0.74 ± 0.02 against 0.97 ± 0.03 here.

Here the gain :math:`G_k = P_{k|k}F_k^T P_{k+1|k}^{-1}` is solved on the correlation
matrix :math:`C = D^{-1}P_{k+1|k}D^{-1}` (D its standard deviations):
:math:`G_k = (P_{k|k}F_k^T D^{-1}) C^{-1} D^{-1}`, the same matrix in exact
arithmetic, and the pseudo-inverse (threshold 1e-12 on C's eigenvalues, a
scale-free test) only where C itself is singular (a state with no variance, a
direction fixed exactly by the prior). Plain numpy, one step at a time: a reference
for tests and diagnostics (``benchmarks/diag_consistency.py``), not the pipeline's
smoother.
"""

from __future__ import annotations

import numpy as np

from carfuse.fusion.errors import FusionInputError

__all__ = ["rts_equilibrated"]

#: Relative eigenvalue threshold of the correlation matrix below which its
#: pseudo-inverse is used (the library's 1e-12, applied to C instead of P).
CORR_RCOND = 1e-12


def rts_equilibrated(kf) -> tuple[np.ndarray, np.ndarray]:
    """RTS smoothing of a stored filter run with the equilibrated gain (module docstring).

    Parameters
    ----------
    kf : KFResult
        A :func:`carfuse.fusion.cdkf.run_cdkf` run with stored covariances and F.

    Returns
    -------
    x_smooth : ndarray, shape (N, n)
    P_smooth : ndarray, shape (N, n, n)
    """
    N = kf.x_filt.shape[0]
    if kf.P_filt.shape[0] != N or (N > 1 and kf.F.shape[0] != N - 1):
        raise FusionInputError("rts_equilibrated: the filter run must store covariances and F")
    x, P = kf.x_filt.copy(), kf.P_filt.copy()
    for k in range(N - 2, -1, -1):
        Pp = kf.P_pred[k + 1]
        d = np.sqrt(np.clip(np.diag(Pp), 0.0, None))
        d = np.where(d > 0.0, d, 1.0)
        C = Pp / np.outer(d, d)
        B = (P[k] @ kf.F[k].T) / d[None, :]  # P_{k|k} F_kᵀ D⁻¹
        w, V = np.linalg.eigh(0.5 * (C + C.T))
        keep = w > CORR_RCOND * w[-1]
        Ci = (V[:, keep] / w[keep]) @ V[:, keep].T  # C⁻¹ (or its pseudo-inverse)
        G = (B @ Ci) / d[None, :]
        x[k] = x[k] + G @ (x[k + 1] - kf.x_pred[k + 1])
        P[k] = P[k] + G @ (P[k + 1] - Pp) @ G.T
    return x, P
