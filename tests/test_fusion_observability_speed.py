"""The observability analysis's faster pieces (issue 18) against the computations they
replaced: the largest principal angle of a batch from the SVDs of a few candidates, and
the singular values / right vectors by one dgesvd call per instant (no left vectors)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import subspace_angles

from carfuse.fusion import observability as obs
from carfuse.fusion.errors import FusionInputError


def _bases(rng, A, eps_list):
    """Orthonormal bases near span(A), one per perturbation size (rad-ish)."""
    return np.array([np.linalg.qr(A + e * rng.normal(size=A.shape))[0] for e in eps_list])


@pytest.mark.parametrize("u", [1, 2, 3])
def test_max_principal_angle_is_the_batch_maximum_to_the_last_bit(u):
    """The candidate selection only skips instants that cannot hold the maximum: the
    value equals the per-instant computation's maximum exactly (== on floats), for
    batches of round-off angles (the analysis's case), of small and of > 45° angles and
    a mix; and the per-instant angles still match scipy to 1e-14 rad (its round-off)."""
    rng = np.random.default_rng(11 + u)
    A = np.linalg.qr(rng.normal(size=(11, u)))[0]
    cases = {
        "round-off": rng.uniform(0, 1e-15, 500),
        "small": rng.uniform(0, 1e-6, 500),
        "mixed": np.concatenate([rng.uniform(0, 1e-9, 400), rng.uniform(0.1, 3.0, 100)]),
    }
    for eps in cases.values():
        B = _bases(rng, A, eps)
        per_instant = obs._max_principal_angles(A, B)
        assert obs._max_principal_angle(A, B) == per_instant.max()
        k = int(np.argmax(per_instant))
        assert abs(per_instant[k] - np.max(subspace_angles(A, B[k]))) < 1e-14


def test_max_principal_angle_of_identical_spans():
    """B = A at every instant: equal angles of round-off (AᵀA = I to ε), all candidates;
    the per-instant maximum to the last bit, below 1e-15 rad."""
    A = np.linalg.qr(np.random.default_rng(3).normal(size=(11, 2)))[0]
    B = np.broadcast_to(A, (7, 11, 2)).copy()
    got = obs._max_principal_angle(A, B)
    assert got == obs._max_principal_angles(A, B).max() and got < 1e-15


def test_max_principal_angle_does_not_skip_a_nan():
    """A non-finite basis is not dropped by the selection: it reaches the SVD, which
    refuses it as the per-instant computation does."""
    A = np.linalg.qr(np.random.default_rng(4).normal(size=(11, 2)))[0]
    B = np.broadcast_to(A, (5, 11, 2)).copy()
    B[3, 0, 0] = np.nan
    for fn in (obs._max_principal_angles, obs._max_principal_angle):
        with pytest.raises(np.linalg.LinAlgError):
            fn(A, B)


def test_right_singular_equals_numpy_qr_and_svd():
    """One dgesvd per instant against numpy's stacked QR + SVD (the former route), on
    rank-deficient 33 × 11 stacks (a column pair summing to zero: the structural null
    direction) of widely scaled columns: singular values within 1e-14 of the largest and
    null spaces within 1e-12 rad (both backward stable: errors ~ n ε ‖M‖ over the
    gap, here ≥ 1e-3 of the largest)."""
    rng = np.random.default_rng(5)
    M = rng.normal(size=(300, 33, 11)) * np.logspace(0, -3, 11)
    M[:, :, 4] = -M[:, :, 0]
    sv, V = obs._right_singular(M)
    _, sv0, Vt0 = np.linalg.svd(np.linalg.qr(M, mode="r"))
    assert np.max(np.abs(sv - sv0) / sv0[:, :1]) < 1e-14
    assert np.all(sv[:, -1] < 1e-14 * sv[:, 0])
    for k in range(0, 300, 37):
        assert np.max(subspace_angles(V[k][:, -1:], Vt0[k, -1:].T)) < 1e-12
        np.testing.assert_allclose(V[k].T @ V[k], np.eye(11), atol=1e-14)


def test_right_singular_rejects_non_finite_input():
    M = np.ones((3, 12, 4))
    M[1, 2, 3] = np.nan
    with pytest.raises(FusionInputError, match="not finite"):
        obs._right_singular(M)
