r"""A dense discrete Kalman filter kernel on precomputed F_k, Q_k (issue 18).

:func:`run_kf_dense` is the filter of :func:`carfuse.fusion.cdkf.run_cdkf` with its
propagation given: the discrete model

.. math::

    x_{k+1} = F_k x_k + w_k,\quad E[w_k w_k^T] = Q_k,\qquad
    y_k = H x_k + e_k,\quad E[e_k e_k^T] = R = \mathrm{diag}(r)

(the discretisation (13)–(14) of SPEC §4, e.g. from
:func:`carfuse.fusion.cdkf.discretize_error_model_sequence`). It exists to compare a
compiled step with ``filterpy.kalman.KalmanFilter`` on the same numbers
(``benchmarks/bench_fusion.py``): nothing of the model's structure is used — every
entry of F, Q, H takes part in the products (no structural zero is skipped, unlike
``run_cdkf``), and every product is computed in full (both triangles of P, like
filterpy; P stays symmetric to rounding).

Per step k (k = 0: the update only):

* predict (13)–(14): :math:`x ← F_{k-1} x`, :math:`P ← F_{k-1} P F_{k-1}^T + Q_{k-1}`;
* update (15)–(18), one measurement component at a time (exact for a diagonal R: the
  sequential and the joint update give the same x and P), a NaN component skipped:
  :math:`p = P h_i^T`, :math:`s = h_i p + r_i`, :math:`K = p/s`,
  :math:`x ← x + K (y_i - h_i x)`, and P in Joseph form
  :math:`P ← (I - K h_i) P (I - K h_i)^T + r_i K K^T`, written as the rank-1 terms
  :math:`P - K p^T - w K^T + r_i K K^T = P - K u^T - w K^T`,
  :math:`w = (I - K h_i) P h_i^T = p - K (s - r_i)`, :math:`u = p - r_i K` (exact
  algebra of the product, for any gain K, as in ``run_cdkf``).

Tested against filterpy step by step (``tests/test_fusion_kernel_speed.py``).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from carfuse.fusion.errors import FusionInputError

__all__ = ["run_kf_dense"]


@nb.njit(cache=True, inline="always")
def _rows_times(A, k, B, C, i0, i1, init, C0, kc):
    # C[i, :] = init·C0[kc, i, :] + Σ_c A[k, i, c] B[c, :] for rows i0 ≤ i < i1 (≤ 2 rows
    # at once: each B[c, :] loaded once for both; the axpy loops of fixed length vectorise)
    n = B.shape[1]
    for i in range(i0, i1):
        for b in range(n):
            C[i, b] = C0[kc, i, b] if init else 0.0
    if i1 - i0 == 2:
        for c in range(B.shape[0]):
            a0 = A[k, i0, c]
            a1 = A[k, i0 + 1, c]
            for b in range(n):
                bb = B[c, b]
                C[i0, b] += a0 * bb
                C[i0 + 1, b] += a1 * bb
    else:
        for c in range(B.shape[0]):
            a0 = A[k, i0, c]
            for b in range(n):
                C[i0, b] += a0 * B[c, b]


@nb.njit(cache=True)
def _dense_predict(F, Q, k, x, P, xn, FP, FP3, Ft):
    # x ← F x (13), P ← F P Fᵀ + Q (14) with F = F[k], Q = Q[k], dense: both products
    # in full, by pairs of rows (the triangle alone was slower here); FP3: FP as
    # FP3[0] (a (1, n, n) array, for _rows_times' indexing)
    n = x.size
    for i in range(n):
        xn[i] = 0.0
        for c in range(n):
            Ft[c, i] = F[k, i, c]
    for c in range(n):
        xc = x[c]
        for i in range(n):
            xn[i] += Ft[c, i] * xc
    for i in range(n):
        x[i] = xn[i]
    for i in range(0, n, 2):
        _rows_times(F, k, P, FP, i, min(i + 2, n), False, Q, k)
    for i in range(0, n, 2):
        _rows_times(FP3, 0, Ft, P, i, min(i + 2, n), True, Q, k)


@nb.njit(cache=True)
def _dense_update(H, r, yk, x, P, ph, K, wh, u):
    # the sequential Joseph update (15)–(18) of one step (module docstring), dense h,
    # both triangles of P (two rank-1 terms; no mirroring)
    n = x.size
    for i in range(H.shape[0]):
        yi = yk[i]
        if np.isnan(yi):
            continue
        for a in range(n):
            ph[a] = 0.0
        for c in range(n):
            hc = H[i, c]
            for a in range(n):
                ph[a] += hc * P[c, a]  # P hᵀ (P symmetric)
        s = r[i]
        inn = yi
        for c in range(n):
            s += H[i, c] * ph[c]
            inn -= H[i, c] * x[c]
        hp = s - r[i]
        for a in range(n):
            K[a] = ph[a] / s
            x[a] += K[a] * inn
            wh[a] = ph[a] - K[a] * hp
            u[a] = ph[a] - r[i] * K[a]
        for a in range(n):  # P − K pᵀ + r K Kᵀ − w Kᵀ = P − K uᵀ − w Kᵀ, u = p − r K
            ka = K[a]
            wa = wh[a]
            for b in range(n):
                P[a, b] = P[a, b] - ka * u[b] - wa * K[b]


@nb.njit(cache=True)
def _dense_kernel(F, Q, H, r, Y, x0, P0, store_cov):
    N, n = Y.shape[0], x0.size
    xf = np.zeros((N, n))
    Pf = np.zeros((N if store_cov else 1, n, n))
    x = x0.copy()
    P = P0.copy()
    xn, ph, K, wh, u = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    FP3, Ft = np.zeros((1, n, n)), np.zeros((n, n))
    FP = FP3[0]
    for k in range(N):
        if k > 0:
            _dense_predict(F, Q, k - 1, x, P, xn, FP, FP3, Ft)
        _dense_update(H, r, Y[k], x, P, ph, K, wh, u)
        for a in range(n):
            xf[k, a] = x[a]
        if store_cov or k == N - 1:
            ci = k if store_cov else 0
            for a in range(n):
                for b in range(n):
                    Pf[ci, a, b] = P[a, b]
    return xf, Pf


def _as(a, shape, name):
    a = np.ascontiguousarray(np.asarray(a, dtype=np.float64))
    if shape is not None and a.shape != shape:
        raise FusionInputError(f"run_kf_dense: '{name}' must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a) | (name == "Y")):
        raise FusionInputError(f"run_kf_dense: '{name}' has non-finite entries")
    return a


def run_kf_dense(F, Q, H, R, Y, x0, P0, store_cov: bool = False):
    """Run the dense Kalman filter of the module docstring (numba).

    Parameters
    ----------
    F, Q : array_like, shape (N−1, n, n)
        Transition and process-noise matrices of the intervals [t_k, t_{k+1}] (Q
        symmetric).
    H : array_like, shape (m, n)
        Measurement matrix (C of (12)).
    R : array_like, shape (m,) or (m, m)
        Measurement-noise variances (the diagonal of R₂), all > 0; a matrix must be
        diagonal.
    Y : array_like, shape (N, m)
        Measurements; NaN marks a missing component (not used).
    x0, P0 : array_like, shapes (n,), (n, n)
        Estimate and (symmetric) covariance at t₀ before the first update.
    store_cov : bool
        Keep every P_{k|k} (else only the last one).

    Returns
    -------
    x_filt : ndarray, shape (N, n)
        A-posteriori estimates x_{k|k}.
    P_filt : ndarray, shape (N, n, n) or (1, n, n)
        A-posteriori covariances (every step, or the last one).

    Raises
    ------
    FusionInputError
        A shape, a non-finite entry (NaN allowed in ``Y`` only), a non-diagonal R or
        a variance ≤ 0.
    """
    x0 = _as(x0, None, "x0").reshape(-1)
    n = x0.size
    H = _as(H, None, "H")
    if H.ndim != 2 or H.shape[1] != n:
        raise FusionInputError(f"run_kf_dense: 'H' must have shape (m, {n}), got {H.shape}")
    m = H.shape[0]
    Y = _as(Y, None, "Y")
    if Y.ndim != 2 or Y.shape[1] != m or Y.shape[0] < 1:
        raise FusionInputError(f"run_kf_dense: 'Y' must have shape (N, {m}), got {Y.shape}")
    N = Y.shape[0]
    R = _as(R, None, "R")
    if R.shape == (m, m):
        if np.count_nonzero(R - np.diag(np.diag(R))):
            raise FusionInputError("run_kf_dense: 'R' must be diagonal")
        R = np.ascontiguousarray(np.diag(R))
    if R.shape != (m,) or np.any(R <= 0):
        raise FusionInputError(f"run_kf_dense: 'R' must be ({m},) or ({m}, {m}) with entries > 0")
    F = _as(F, (N - 1, n, n), "F")
    Q = _as(Q, (N - 1, n, n), "Q")
    return _dense_kernel(F, Q, H, R, Y, x0, _as(P0, (n, n), "P0"), bool(store_cov))
