"""The shard's error series and the envelopes' selection (issue 18), exact.

References: the former code's formulas written out here (``np.column_stack`` of the
float64 differences cast with ``astype(float32)``, the runs stacked with ``np.stack``;
``np.quantile`` of each instant's finite values). Tolerance: none, every comparison is
bit for bit (the new code does the same IEEE operations: only the memory layout and the
number of copies changed).
"""

from __future__ import annotations

import numpy as np
import pytest

from carfuse.fusion.errors import FusionInputError
from carfuse.fusion.montecarlo import (
    ErrorArrays,
    RunOutput,
    _row_quantiles,
    _ShardErrors,
    error_rows,
)


def _poses(rng, n: int, names=("odometry", "accelerometer", "kf_full")) -> dict:
    out = {}
    for name in names:
        x, y, th = (rng.normal(size=n) for _ in range(3))
        if name == "accelerometer":
            th = np.full(n, np.nan)  # no heading
        out[name] = (x, y, th * 3.0)  # headings beyond ±π: the wrap is exercised
    return out


def _truth(rng, n: int) -> dict:
    return {k: rng.normal(size=n) for k in ("truth_x", "truth_y", "truth_theta")}


def _reference_rows(poses, truth) -> np.ndarray:
    tru = [truth[k] for k in ("truth_x", "truth_y", "truth_theta")]
    out = [
        np.column_stack([x - tru[0], y - tru[1], np.angle(np.exp(1j * (th - tru[2])))])
        for x, y, th in poses.values()
    ]
    return np.stack(out).astype(np.float32)


def test_error_rows_into_a_slot_equal_the_stacked_cast():
    rng = np.random.default_rng(5)
    poses, truth = _poses(rng, 9), _truth(rng, 9)
    ref = _reference_rows(poses, truth)
    names, got = error_rows(poses, truth)
    assert names == list(poses)
    np.testing.assert_array_equal(got, ref)
    slot = np.full((2, *ref.shape), -1.0, np.float32)
    error_rows(poses, truth, out=slot[1])
    np.testing.assert_array_equal(slot[1], ref)
    assert np.all(slot[0] == -1.0)  # only the given slot is written
    assert error_rows(poses, None)[1].shape == (0, 0, 3)


def test_shard_errors_equal_the_stacked_runs_and_check_their_shape():
    rng = np.random.default_rng(8)
    t = np.arange(6) * 0.05
    runs = [RunOutput(t, _poses(rng, 6), _truth(rng, 6), {}, {}) for _ in range(4)]
    acc = _ShardErrors(len(runs), s0=10)
    for i, run in enumerate(runs):
        acc.add(10 + i, run)
    arr = acc.arrays()
    assert arr.estimators == ("odometry", "accelerometer", "kf_full")
    np.testing.assert_array_equal(arr.t, t)
    ref = np.stack([_reference_rows(r.poses, r.truth) for r in runs])
    np.testing.assert_array_equal(arr.values, ref)
    other = RunOutput(t, _poses(rng, 6, names=("odometry",)), _truth(rng, 6), {}, {})
    bad = _ShardErrors(2, s0=10)
    bad.add(10, runs[0])
    with pytest.raises(FusionInputError, match="seed 14 has other estimates than seed 10"):
        bad.add(14, other)
    shorter = RunOutput(t[:5], _poses(rng, 5), _truth(rng, 5), {}, {})
    bad = _ShardErrors(2, s0=10)
    bad.add(10, runs[0])
    with pytest.raises(FusionInputError, match="other estimates"):
        bad.add(11, shorter)


def test_shard_errors_without_truth_or_runs():
    t = np.arange(4.0)
    acc = _ShardErrors(3, s0=0)
    for s in range(3):
        acc.add(s, RunOutput(t, _poses(np.random.default_rng(s), 4), None, {}, {}))
    assert acc.arrays().values.shape == (3, 0, 0, 3)  # as np.stack of the empty rows
    empty = _ShardErrors(0, s0=0).arrays()
    assert empty.values.shape == (0, 0, 0, 3) and empty.t.size == 0


def test_row_quantiles_equal_numpy_per_row_of_finite_values():
    rng = np.random.default_rng(2)
    v = np.abs(rng.normal(size=(7, 41)))
    q = (0.5, 0.95)
    full = _row_quantiles(v, q)
    for i in range(v.shape[0]):
        np.testing.assert_array_equal(full[:, i], np.quantile(v[i], q))
    v[2, 5] = np.nan  # one missing run at one instant
    v[4] = np.nan  # an instant without any value
    got = _row_quantiles(v, q)
    for i in range(v.shape[0]):
        fin = v[i][np.isfinite(v[i])]
        want = np.quantile(fin, q) if fin.size else np.full(2, np.nan)
        np.testing.assert_array_equal(got[:, i], want)


def test_block_of_every_component_from_the_file(tmp_path):
    v = np.random.default_rng(4).normal(size=(3, 2, 5, 3)).astype(np.float32)
    e = ErrorArrays(("a", "b"), np.arange(5.0), v)
    e.save(tmp_path / "e.npy")
    loaded = ErrorArrays.load(tmp_path / "e.npy", e.index())
    for src in (e, loaded):
        blk = src.block(1, 1, 4)
        assert blk.dtype == np.float64 and blk.shape == (3, 3, 3)
        np.testing.assert_array_equal(blk, v[:, 1, 1:4, :])
        np.testing.assert_array_equal(src.block(0, 0, 5, 2), v[:, 0, :, 2])
