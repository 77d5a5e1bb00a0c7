"""The per-structure invariants :func:`carfuse.fusion.cdkf.run_cdkf` keeps across calls
(issue 18): reference, the same quantities computed afresh (``_blocks``,
``_structure``, ``_f_pattern``); exact equality (integer index arrays, or None)."""

from __future__ import annotations

import numpy as np

from carfuse.fusion import cdkf
from carfuse.fusion.error_model import A_PATTERN, N_STATES


def _fresh(rows, cols, S, closed_form, odo):
    pattern = list(zip(rows.tolist(), cols.tolist(), strict=True))
    n = S.shape[0]
    return (
        cdkf._blocks(rows, cols, S, n),
        cdkf._structure(pattern, S, closed_form, odo, False),
        cdkf._f_pattern(rows, cols, n),
    )


def _same(a, b):
    if a is None or b is None:
        return a is b
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)
    return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))


def test_kept_structures_equal_fresh_ones_and_follow_the_key():
    """The paper's pattern with a diagonal S (closed form), the same S with other values
    (same key: the same entry), an off-diagonal S entry (no closed form: another key)
    and the AR(1) odometry model: each kept entry equals the fresh computation."""
    rows = np.array([p[0] for p in A_PATTERN], dtype=np.int64)
    cols = np.array([p[1] for p in A_PATTERN], dtype=np.int64)
    S_diag = np.diag(np.linspace(1.0, 2.0, N_STATES))
    S_other = 3.0 * S_diag
    S_coupled = S_diag.copy()
    S_coupled[4, 5] = S_coupled[5, 4] = 0.1
    cdkf._STRUCTURES.clear()
    for S, cf, odo in (
        (S_diag, True, "continuous"),
        (S_other, True, "continuous"),
        (S_coupled, True, "continuous"),
        (S_diag, False, "continuous"),
        (S_diag, True, "ar1_linear"),
    ):
        for _ in range(2):  # a miss, then a hit
            blocks, st, fpat, kst = cdkf._run_structure(rows, cols, S, cf, odo, None)
            ref = _fresh(rows, cols, S, cf, odo)
            assert _same(blocks, ref[0]) and _same(fpat, ref[2])
            assert (st is None) == (ref[1] is None)
            if st is not None:
                assert _same(tuple(st), tuple(ref[1])) and kst is st
    assert cdkf._run_structure(rows, cols, S_coupled, True, "continuous", None)[1] is None
    assert len(cdkf._STRUCTURES) == 4  # S_other shares S_diag's entry
