r"""The normalised estimation error squared, :math:`e^T P^+ e`, per step (one definition).

Definition (:func:`nees`): P may be singular (a state known exactly at the start), so
the NEES is taken on the correlation matrix :math:`P_c = D^{-1} P D^{-1}`,
:math:`D = \operatorname{diag}(\sqrt{P_{ii}})`, with the scaled error
:math:`e_s = D^{-1} e` (coordinates of zero variance dropped): the pseudo-inverse on
the eigenvectors of :math:`P_c` whose eigenvalues exceed ``rel_tol`` × the largest,
and the dof is their number (the rank).

Two evaluations of that one definition (issue 18: the eigendecomposition was most of
the Monte-Carlo shard's scoring):

* where :math:`P_c` is certified to have full rank and a bounded condition number,
  a compiled Cholesky solve, :math:`\lVert L^{-1} e_s \rVert^2` with
  :math:`P_c = L L^T`. Certificate: :math:`λ_{max} \le \operatorname{tr} P_c = n` and
  :math:`λ_{min} = 1/\lVert L^{-1}\rVert_2^2 \ge 1/\lVert L^{-1}\rVert_F^2 =: 1/s`, so
  ``1/s > 2 rel_tol n`` keeps every eigenvalue (the rank is n, as the eigenvalue
  test finds: its computed eigenvalues are off by ~1e-16 n, far inside the factor 2),
  and ``n s ≤ MAX_COND`` bounds :math:`\operatorname{cond}(P_c)`, hence the
  difference from the eigendecomposition (both backward stable: forward errors
  ≲ n cond ε) to ~1e-10 relative at worst, ~1e-14 measured on the paper scenario
  (conditions up to 5e3; ``tests/test_fusion_nees_kernel.py``);
  Coordinates of zero variance are dropped first (their rows of :math:`P_c` are
  zero: eigenvalues 0, never kept), so a step with r positive variances has dof r
  (0 and NEES 0 when none is positive, as the eigenvalue test gives);
* every other step (a failed or uncertified factorisation, NaN on P's diagonal):
  the eigendecomposition itself, exactly as before.
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["MAX_COND", "nees", "nees_eigh"]

#: Bound on n‖L⁻¹‖²_F (≥ cond(P_c)) of the Cholesky path; above it the eigendecomposition.
MAX_COND = 1e6


def nees(err: np.ndarray, P: np.ndarray, rel_tol: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    """Normalised estimation error squared ``eᵀ P⁺ e`` per step, with its degrees of freedom.

    P may be singular (a state known exactly at the start): the NEES uses the
    pseudo-inverse on the correlation matrix's range and the dof is its rank (module
    docstring; the Cholesky path where it is certified, else :func:`nees_eigh`).

    Parameters
    ----------
    err : ndarray, shape (N, n)
        Estimate minus truth.
    P : ndarray, shape (N, n, n)
    rel_tol : float
        Eigenvalues of the correlation matrix below this (relative) are the null part.

    Returns
    -------
    nees : ndarray, shape (N,)
    dof : ndarray of int, shape (N,)
    """
    err = np.ascontiguousarray(err, dtype=float)
    P = np.ascontiguousarray(P, dtype=float)
    if P.ndim != 3 or P.shape[1] == 0 or err.shape != P.shape[:2]:
        return nees_eigh(err, P, rel_tol)
    val, dof, ok = _nees_cholesky(err, P, float(rel_tol), MAX_COND)
    if not ok.all():
        bad = ~ok
        val[bad], dof[bad] = nees_eigh(err[bad], P[bad], rel_tol)
    return val, dof


def nees_eigh(
    err: np.ndarray, P: np.ndarray, rel_tol: float = 1e-10
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`nees` by the eigendecomposition of every step's correlation matrix (the
    definition as written; the fallback of the Cholesky path)."""
    err = np.asarray(err, float)
    P = np.asarray(P, float)
    d = np.sqrt(np.clip(np.einsum("kii->ki", P), 0.0, None))
    pos = d > 0
    ds = np.where(pos, d, 1.0)
    Pc = P / (ds[:, :, None] * ds[:, None, :])
    Pc = np.where(pos[:, :, None] & pos[:, None, :], Pc, 0.0)
    es = np.where(pos, err / ds, 0.0)
    w, V = np.linalg.eigh(Pc)
    keep = w > rel_tol * np.max(w, axis=1, keepdims=True)
    proj = np.einsum("kij,ki->kj", V, es)
    val = np.sum(np.where(keep, proj**2 / np.where(keep, w, 1.0), 0.0), axis=1)
    return val, keep.sum(axis=1)


@nb.njit(cache=True)
def cholesky_lower(A, L, r):
    """L (lower, column by column) with L Lᵀ = A[:r, :r], reading A's lower triangle;
    False (L left partial) where a pivot is not > 0. Shared with the RTS pass's
    certificate (:func:`carfuse.fusion.cdkf._rts_branch`)."""
    for j in range(r):
        s = A[j, j]
        for m in range(j):
            s -= L[j, m] * L[j, m]
        if not s > 0.0:
            return False
        L[j, j] = np.sqrt(s)
        for i in range(j + 1, r):
            s = A[i, j]
            for m in range(j):
                s -= L[i, m] * L[j, m]
            L[i, j] = s / L[j, j]
    return True


@nb.njit(cache=True)
def inv_lower_fro2(L, Li, r):
    """‖L⁻¹‖²_F of the lower-triangular L[:r, :r]; L⁻¹ by forward substitution, column
    by column, into Li's lower triangle."""
    fro = 0.0
    for c in range(r):
        for i in range(c, r):
            s = 1.0 if i == c else 0.0
            for m in range(c, i):
                s -= L[i, m] * Li[m, c]
            Li[i, c] = s / L[i, i]
            fro += Li[i, c] * Li[i, c]
    return fro


@nb.njit(cache=True)
def _nees_cholesky(err, P, rel_tol, max_cond):
    """Per step: ``‖L⁻¹ e_s‖²`` on the coordinates of positive variance, their number
    (the dof), and whether the certificate holds (module docstring); value and dof are
    meaningless where it does not."""
    N, n = err.shape
    val = np.zeros(N)
    dof = np.zeros(N, dtype=np.int64)
    ok = np.zeros(N, dtype=np.bool_)
    L = np.zeros((n, n))
    Li = np.zeros((n, n))
    Pc = np.zeros((n, n))
    d = np.zeros(n)
    z = np.zeros(n)
    idx = np.zeros(n, dtype=np.int64)
    for k in range(N):
        good = True
        r = 0  # the coordinates of positive variance (the others drop out: D⁺)
        for i in range(n):
            p = P[k, i, i]
            if p > 0.0:
                d[r] = np.sqrt(p)
                idx[r] = i
                r += 1
            elif not p <= 0.0:  # NaN
                good = False
        if not good:
            continue
        for j in range(r):  # P_c = D⁺ P D⁺ on those coordinates (lower triangle)
            for i in range(j, r):
                Pc[i, j] = P[k, idx[i], idx[j]] / (d[i] * d[j])
        if not cholesky_lower(Pc, L, r):
            continue
        fro = inv_lower_fro2(L, Li, r)
        if r > 0 and not (1.0 / fro > 2.0 * rel_tol * r and r * fro <= max_cond):
            continue
        acc = 0.0
        for i in range(r):  # z = L⁻¹ e_s
            s = err[k, idx[i]] / d[i]
            for m in range(i):
                s -= L[i, m] * z[m]
            z[i] = s / L[i, i]
            acc += z[i] * z[i]
        val[k] = acc
        dof[k] = r
        ok[k] = True
    return val, dof, ok
