"""The compiled NEES (Cholesky where certified) against its definition by eigendecomposition.

Reference: :func:`carfuse.fusion.nees_kernel.nees_eigh`, the pseudo-inverse on the
eigenvectors of the correlation matrix (the definition as written). Both evaluations
are backward stable, so on a step of condition number κ they agree to about n κ ε
relative: the tolerance is 10 n κ ε per step. Steps the Cholesky path does not certify
(rank deficient, ill-conditioned, NaN) go to the reference itself: equal to the last bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from carfuse.fusion.nees_kernel import MAX_COND, nees, nees_eigh

EPS = np.finfo(float).eps


def _spd(rng, N, n, log10_cond):
    """N random covariances of size n with condition numbers up to 10**log10_cond and
    random scales per coordinate (so the correlation matrix is not the covariance)."""
    out = np.empty((N, n, n))
    for k in range(N):
        Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
        w = 10.0 ** rng.uniform(-log10_cond, 0.0, n)
        s = 10.0 ** rng.uniform(-4, 2, n)
        out[k] = s[:, None] * (Q * w) @ Q.T * s[None, :]
    return 0.5 * (out + out.transpose(0, 2, 1))


def _corr_cond(P):
    d = np.sqrt(np.einsum("kii->ki", P))
    w = np.linalg.eigvalsh(P / (d[:, :, None] * d[:, None, :]))
    return w[:, -1] / w[:, 0]


@pytest.mark.parametrize("n", [1, 4, 9, 11])
def test_cholesky_path_agrees_with_the_eigendecomposition(n):
    rng = np.random.default_rng(n)
    P = _spd(rng, 300, n, 4.0)
    err = rng.standard_normal((300, n)) * np.sqrt(np.einsum("kii->ki", P))
    a, da = nees(err, P)
    b, db = nees_eigh(err, P)
    np.testing.assert_array_equal(da, db)
    assert da.dtype == db.dtype
    tol = 10 * n * _corr_cond(P) * EPS
    assert np.all(np.abs(a - b) <= tol * np.abs(b))


def test_diagonal_covariance_gives_the_sum_of_squares():
    """Analytic reference: P = diag(p) gives Σ e²/p, every coordinate kept."""
    rng = np.random.default_rng(1)
    p = 10.0 ** rng.uniform(-6, 3, (50, 5))
    err = rng.standard_normal((50, 5))
    P = np.einsum("ki,ij->kij", p, np.eye(5))
    v, dof = nees(err, P)
    np.testing.assert_allclose(v, np.sum(err**2 / p, axis=1), rtol=4 * EPS)
    assert np.all(dof == 5)


def test_zero_variances_drop_out():
    """A coordinate known exactly (zero row and column) is left out: dof = the others,
    and no variance at all gives NEES 0 with dof 0, as the eigenvalue test does."""
    rng = np.random.default_rng(2)
    P = _spd(rng, 40, 4, 2.0)
    P[:20, 1, :] = P[:20, :, 1] = 0.0
    P[0] = 0.0
    err = rng.standard_normal((40, 4))
    a, da = nees(err, P)
    b, db = nees_eigh(err, P)
    np.testing.assert_array_equal(da, db)
    assert da[0] == 0 and a[0] == 0.0 and np.all(da[1:20] == 3) and np.all(da[20:] == 4)
    tol = 10 * 4 * 1e2 * EPS  # condition ≤ 1e2 by construction (any principal block too)
    np.testing.assert_allclose(a, b, rtol=tol, atol=0)


def test_uncertified_steps_are_the_reference_to_the_last_bit():
    """Rank-deficient (an exact null direction), ill-conditioned beyond MAX_COND, NaN:
    the eigendecomposition's own numbers."""
    rng = np.random.default_rng(3)
    n = 5
    P = _spd(rng, 30, n, 1.0)
    for k in range(10):  # rank n−1 with no zero diagonal
        Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
        P[k] = (Q[:, 1:] * rng.uniform(0.5, 2.0, n - 1)) @ Q[:, 1:].T
    for k in range(10, 20):  # condition ~10 × MAX_COND
        Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
        P[k] = (Q * np.array([1.0, 0.5, 0.3, 0.2, 0.1 / MAX_COND])) @ Q.T
    P[20, 2, 2] = np.nan
    err = rng.standard_normal((30, n))
    a, da = nees(err, P)
    b, db = nees_eigh(err, P)
    np.testing.assert_array_equal(da[:21], db[:21])
    np.testing.assert_array_equal(a[:21], b[:21])
    assert np.all(da[:10] == n - 1)
    assert db[20] == n - 1  # the reference leaves a NaN variance out like a zero one
