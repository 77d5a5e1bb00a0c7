"""The observable filter's reduced extra process noise (``estimators._reduced_qd``)."""

from __future__ import annotations

import numpy as np
import pytest

from carfuse.fusion.errors import FusionInputError
from carfuse.fusion.estimators import _reduced_qd


def _basis(rng, n, r, mix):
    # r orthonormal columns: unit vectors (Oᵀ diag(q) O diagonal for any q) or, with
    # mix, rotated within the first two states (diagonal only when q₀ = q₁)
    O = np.eye(n)[:, :r].copy()
    if mix:
        c, s = np.cos(0.3), np.sin(0.3)
        O[:2, :2] = [[c, -s], [s, c]]
    return O[:, rng.permutation(r)]


def test_reduced_qd_is_the_diagonal_of_the_projected_noise():
    # reference: Oᵀ diag(q_k) O formed explicitly per interval; exact up to the
    # rounding of an n-term sum (1e-15 relative)
    rng = np.random.default_rng(3)
    O = _basis(rng, 6, 4, mix=True)
    q = rng.random((5, 6))
    q[:, 1] = q[:, 0]  # the rotated pair shares its variance: the projection is diagonal
    ref = np.stack([np.diag(O.T @ np.diag(qk) @ O) for qk in q])
    np.testing.assert_allclose(_reduced_qd(q, O), ref, rtol=1e-15, atol=1e-17)


def test_reduced_qd_zero_and_refusal():
    rng = np.random.default_rng(4)
    O = _basis(rng, 6, 4, mix=True)
    z = _reduced_qd(np.zeros((7, 6)), O)
    assert z.shape == (7, 4) and not np.any(z)
    q = np.ones((3, 6))
    q[2, 0] = 2.0  # the rotated pair with unequal variances: off-diagonal terms
    with pytest.raises(FusionInputError, match="not diagonal in the decomposed"):
        _reduced_qd(q, O)
