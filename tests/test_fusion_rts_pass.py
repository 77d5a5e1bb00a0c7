"""The RTS pass of :func:`carfuse.fusion.cdkf.rts_smooth` (issue 18 speed-up).

References:

* the eigenvalue test the pass made at every step (``λ_min > 1e-12 λ_max`` of the
  computed eigenvalues of P_{k+1|k}: solve, else the pseudo-inverse): the Cholesky
  certificate (:data:`carfuse.fusion.cdkf.RTS_CERT`) must take the same branch on
  every matrix, exactly (a branch is a discrete decision: no tolerance);
* the pass written plainly (below): allocated products, the equilibration
  C = D⁻¹ P_{k+1|k} D⁻¹ by whole-array operations and the eigenvalue test at every
  step, its solve of a certified step (``_rts_branch == 2``) being the Cholesky solve
  ``_chol_solve`` (itself tested against LAPACK's LU solve below). The pass makes the
  same calls on the same operands, so the smoothed states and covariances are equal
  to the last bit;
* the independent numpy smoother :func:`carfuse.fusion.rts_reference.rts_equilibrated`
  (eigendecomposition of C at every step) on covariances whose states' scales span
  eight decades, where the former test on P itself took the pseudo-inverse.
"""

from __future__ import annotations

import numba as nb
import numpy as np
import pytest

from carfuse.fusion.cdkf import (
    RTS_CERT,
    KFResult,
    _chol_solve,
    _rts_branch,
    _rts_solvable,
    rts_smooth,
)
from carfuse.fusion.rts_reference import rts_equilibrated


@nb.njit(cache=True)  # compiling it takes ~10–40 s: cached, and the test marked slow
def _reference_rts_pass(F, P_filt, x_pred, P_pred, xs, Ps):
    # the pass written plainly: allocated products, the equilibration by whole-array
    # operations and the eigenvalue test at every step
    n = xs.shape[1]
    L, Li, Xc = np.zeros((n, n)), np.zeros((n, n)), np.empty((n, n))
    for k in range(xs.shape[0] - 2, -1, -1):
        Pp = P_pred[k + 1]
        v = np.diag(Pp).copy()
        sd = np.where(v > 0.0, np.sqrt(np.maximum(v, 0.0)), 1.0)
        C = Pp / np.outer(sd, sd)
        FP = (F[k] @ P_filt[k]) / sd.reshape(-1, 1)
        w = np.linalg.eigvalsh(C)
        if _rts_branch(C, L, Li) == 2:  # certified: the Cholesky solve
            _chol_solve(L, FP, Xc)
            X = Xc.copy()
        elif w[0] > 1e-12 * w[-1]:
            X = np.linalg.solve(C, FP)
        else:
            X = np.linalg.pinv(C, rcond=1e-12) @ FP
        G = np.ascontiguousarray((X / sd.reshape(-1, 1)).T)
        xs[k] = xs[k] + G @ (xs[k + 1] - x_pred[k + 1])
        Pk = Ps[k] + (G @ (Ps[k + 1] - P_pred[k + 1])) @ np.ascontiguousarray(G.T)
        Ps[k] = 0.5 * (Pk + Pk.T)


def _spd(rng, n, ratio, rank=None):
    """A symmetric PSD matrix with eigenvalues log-spaced from 1 down to ``ratio`` (the
    last ``n − rank`` set to 0), in a random orthonormal basis, scaled by a random
    magnitude; exactly symmetric (as the filter stores P)."""
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    w = np.logspace(0.0, np.log10(ratio), n)
    if rank is not None:
        w[rank:] = 0.0
    P = (Q * w) @ Q.T * 10.0 ** rng.uniform(-6, 3)
    return 0.5 * (P + P.T)


def test_certificate_takes_the_eigenvalue_tests_branch():
    """2,000 matrices, 11×11, condition numbers log-uniform over 1e6–1e16 (around the
    certificate's 1e11 and the test's 1e12) plus singular ones: the same branch."""
    rng = np.random.default_rng(18)
    n = 11
    L, Li = np.zeros((n, n)), np.zeros((n, n))
    certified = 0
    for i in range(2000):
        rank = int(rng.integers(1, n)) if i % 10 == 0 else None
        P = _spd(rng, n, 10.0 ** -rng.uniform(6, 16), rank)
        w = np.linalg.eigvalsh(P)
        assert _rts_solvable(P, L, Li) == (w[0] > 1e-12 * w[-1]), i
        try:
            c = np.linalg.cholesky(P)
            certified += np.trace(P) * np.sum(np.linalg.inv(c) ** 2) <= RTS_CERT
        except np.linalg.LinAlgError:
            pass
    assert certified > 500  # the certificate is exercised, not only the fallback


@pytest.mark.slow
@pytest.mark.parametrize("n_singular", [0, 6])
def test_rts_pass_equals_the_reference_pass_to_the_last_bit(n_singular):
    """A run of 60 steps, 11 states, the first ``n_singular`` predictions of rank 4
    (the pseudo-inverse branch), the others of condition 1e3–1e13 (both branches of
    the certificate and of the test)."""
    rng = np.random.default_rng(7 + n_singular)
    N, n = 60, 11
    Pp = np.stack(
        [_spd(rng, n, 10.0 ** -rng.uniform(3, 13), 4 if k < n_singular else None) for k in range(N)]
    )
    Pf = 0.8 * Pp
    F = np.eye(n) + 0.05 * rng.normal(size=(N - 1, n, n))
    res = KFResult(
        np.arange(N) * 0.05,
        rng.normal(size=(N, n)),
        rng.normal(size=(N, n)),
        Pf,
        Pp,
        F,
        np.zeros(N),
        np.zeros(N, int),
    )
    xs, Ps = rts_smooth(res)
    xr, Pr = res.x_filt.copy(), res.P_filt.copy()
    _reference_rts_pass(F, Pf, res.x_pred, Pp, xr, Pr)
    np.testing.assert_array_equal(xs, xr)
    np.testing.assert_array_equal(Ps, Pr)


def test_cholesky_solve_matches_lapack_within_its_conditioning():
    """``_chol_solve`` on 300 certified 11×11 SPD matrices (condition 1e0–1e11) against
    ``np.linalg.solve`` (LAPACK LU): both backward stable, so each differs from the
    exact X by ≲ c n ε κ ‖X‖; the bound taken is 4 n ε κ (n = 11) on the largest
    entry, relative to the largest |X|."""
    rng = np.random.default_rng(31)
    n = 11
    L, Li, X = np.zeros((n, n)), np.zeros((n, n)), np.empty((n, n))
    worst = 0.0
    for _ in range(300):
        P = _spd(rng, n, 10.0 ** -rng.uniform(0, 11))
        if _rts_branch(P, L, Li) != 2:
            continue
        B = rng.normal(size=(n, n)) * 10.0 ** rng.uniform(-3, 3)
        _chol_solve(L, B, X)
        ref = np.linalg.solve(P, B)
        w = np.linalg.eigvalsh(P)
        err = np.max(np.abs(X - ref)) / np.max(np.abs(ref))
        assert err <= 4 * n * np.finfo(float).eps * (w[-1] / w[0]), err
        worst = max(worst, err)
    assert worst > 0.0  # a different algorithm: some rounding differs (not the LU itself)


def test_mixed_scales_solve_like_the_equilibrated_reference():
    """A consistent run whose states' scales D span 1e-7–1e1 (the position rows'
    1e-14 m² beside the position sums' 1e-2 m²): P_{k|k} = D C_k D (C_k a correlation
    matrix of condition 1e1–1e3), F_k = D (I + 0.05 R_k) D⁻¹, P_{k+1|k} = F_k P_{k|k}
    F_kᵀ + D C'_k D / 10. P's own eigenvalue ratio is far below 1e-12, C's is not.
    Reference: ``rts_equilibrated``, the same gain by C's eigendecomposition; both
    backward stable on C, so they agree to ~n ε κ(C) per step (≲ 1e-12 relative); the
    bound 1e-9 in each state's own scale."""
    rng = np.random.default_rng(170)
    N, n = 30, 11
    d = 10.0 ** np.linspace(-7.0, 1.0, n)
    DD = np.outer(d, d)

    def corr():
        C = _spd(rng, n, 10.0 ** -rng.uniform(1, 3))
        s = np.sqrt(np.diag(C))
        return C / np.outer(s, s)

    Pf = np.stack([corr() * DD for _ in range(N)])
    Pf = 0.5 * (Pf + Pf.transpose(0, 2, 1))
    F = np.stack([(np.eye(n) + 0.05 * rng.normal(size=(n, n))) * DD / d**2 for _ in range(N - 1)])
    Pp = np.empty_like(Pf)
    Pp[0] = Pf[0] / 0.8
    for k in range(N - 1):
        P = F[k] @ Pf[k] @ F[k].T + 0.1 * corr() * DD
        Pp[k + 1] = 0.5 * (P + P.T)
    w = np.linalg.eigvalsh(Pp[1])
    assert w[0] < 1e-12 * w[-1]  # the case the former test sent to the pseudo-inverse
    res = KFResult(
        np.arange(N) * 0.05, rng.normal(size=(N, n)) * d, rng.normal(size=(N, n)) * d,
        Pf, Pp, F, np.zeros(N), np.zeros(N, int),
    )  # fmt: skip
    (xa, Pa), (xb, Pb) = rts_smooth(res), rts_equilibrated(res)
    assert np.max(np.abs(xa - xb) / d) <= 1e-9
    assert np.max(np.abs(Pa - Pb) / DD) <= 1e-9
