"""The Monte-Carlo fast paths against their plain references (issue 18).

Each test compares a restructured computation with the straightforward one it
replaces; the references are written out here, step by step.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy.stats import chi2

from carfuse.fusion import synthetic
from carfuse.fusion.cdkf import (
    KFResult,
    discretize_error_model,
    discretize_error_model_sequence,
    rts_smooth,
)
from carfuse.fusion.errors import FusionInputError
from carfuse.fusion.estimators import FusionConfig, chi2_band, run_estimators
from carfuse.fusion.montecarlo import (
    ErrorArrays,
    mc_envelopes,
    redraw_sensors,
    run_errors,
    run_mc_shard,
    seed_for,
)
from carfuse.fusion.noise_model import NoiseModel
from carfuse.fusion.synthetic import KinematicProfile, kinematic_log
from carfuse.model.vehicle import VehicleParams

T = 0.048
VP = VehicleParams()
SENSORS = synthetic.SENSORS
CFG = FusionConfig(
    estimators=("odometry", "accelerometer", "compass", "kf_full", "kf_observable", "rts"),
    tach_model="ar1_linear",
)


def test_shard_rows_equal_the_single_run_path():
    """Seeds 3 and 4 of a shard: every per-run metric and error series is exactly what
    redraw_sensors + run_estimators give for that seed alone (same computation: equal
    to the last bit)."""
    truth = kinematic_log(VP, KinematicProfile(), 6.0, T, SENSORS, seed=0)
    noise = NoiseModel.from_sim_sensors(SENSORS, T)
    sh = run_mc_shard(truth, VP, noise, CFG, SENSORS, 3, 5, base_seed=7, keep_errors=True)
    d = CFG.to_dict()
    d["observability"] = False
    d["estimators"] = tuple(d["estimators"])
    cfg = FusionConfig(**d)
    for i, s in enumerate((3, 4)):
        est, metrics, _ = run_estimators(
            redraw_sensors(truth, SENSORS, seed_for(7, s)), VP, noise, cfg
        )
        row = sh["rows"][i]
        assert row["seed"] == s
        single = {k[len("fusion.") :]: v for k, v in metrics.items() if k.startswith("fusion.")}
        assert set(row) - {"seed"} == set(single)
        for k, v in single.items():
            assert row[k] == v or (np.isnan(v) and np.isnan(row[k])), k
        names, arr = run_errors(est)
        assert tuple(names) == sh["errors"].estimators
        np.testing.assert_array_equal(sh["errors"].values[i], arr)
        # the error series themselves: estimate − truth, as float32
        kf = est["kf_full"]
        np.testing.assert_array_equal(
            arr[names.index("kf_full"), :, 0], (kf["x"] - kf["truth_x"]).to_numpy(np.float32)
        )


def _envelopes_reference(errs: list[ErrorArrays], quantiles) -> pd.DataFrame:
    """The long-table groupby of the envelopes before streaming (one group per estimator
    and instant, quantiles of the finite |errors|)."""
    frames = []
    seed = 0
    for e in errs:
        for r in range(e.values.shape[0]):
            for j, name in enumerate(e.estimators):
                frames.append(
                    pd.DataFrame(
                        {
                            "seed": seed,
                            "estimator": name,
                            "t": e.t,
                            **{f"err_{q}": e.values[r, j, :, c] for c, q in enumerate("xy")},
                            "err_theta": e.values[r, j, :, 2],
                        }
                    )
                )
            seed += 1
    long = pd.concat(frames, ignore_index=True)
    rows = []
    for (name, t), g in long.groupby(["estimator", "t"], sort=True):
        row = {"estimator": name, "t": float(t), "n_runs": int(g["seed"].nunique())}
        for q in ("x", "y", "theta"):
            v = np.abs(g[f"err_{q}"].to_numpy(float))
            v = v[np.isfinite(v)]
            for qq in quantiles:
                tag = "median" if qq == 0.5 else f"p{round(qq * 100)}"
                row[f"err_{q}_{tag}"] = float(np.quantile(v, qq)) if v.size else np.nan
        rows.append(row)
    return pd.DataFrame(rows)


def test_streamed_envelopes_equal_the_groupby(tmp_path):
    """Two shards (one saved and memory-mapped), blocks of a few instants, NaN columns
    (an estimator without heading) and scattered NaN: the same numbers exactly."""
    rng = np.random.default_rng(3)
    t = np.arange(7) * 0.1
    names = ("rts", "accelerometer", "kf_full")
    shards = []
    for n in (5, 4):
        v = rng.normal(size=(n, 3, t.size, 3)).astype(np.float32)
        v[:, 1, :, 2] = np.nan  # the accelerometer has no heading
        v[0, 2, 3, 0] = np.nan  # one missing sample
        shards.append(ErrorArrays(names, t, v))
    p = tmp_path / "shard_0_errors.npy"
    shards[0].save(p)
    loaded = ErrorArrays.load(p, shards[0].index())
    assert loaded.values is None and loaded.runs == 5  # read block by block
    np.testing.assert_array_equal(loaded.block(2, 1, 4, 0), shards[0].values[:, 2, 1:4, 0])
    got = mc_envelopes([loaded, shards[1]], (0.5, 0.95), max_block_bytes=8 * 9 * 2)
    ref = _envelopes_reference(shards, (0.5, 0.95))
    pd.testing.assert_frame_equal(got, ref, check_exact=True)


def test_error_array_index_is_checked(tmp_path):
    e = ErrorArrays(("a",), np.arange(3.0), np.zeros((2, 1, 3, 3), np.float32))
    e.save(tmp_path / "e.npy")
    with pytest.raises(FusionInputError, match="does not match its index"):
        ErrorArrays.load(tmp_path / "e.npy", {"estimators": ["a", "b"], "t": [0, 1, 2]})
    with pytest.raises(FusionInputError, match=r"must end with \.npy"):
        e.save(tmp_path / "e.bin")


def test_chi2_band_equals_scipy_elementwise():
    """The quantiles computed once per distinct dof and spread back: exactly the
    element-wise ``chi2.ppf`` (with the band's own tail probability a = (1 − 0.95)/2)."""
    dof = np.array([0, 3, 3, 4, 9, 3, 0, 9])
    lo, hi = chi2_band(dof, 0.95, n_runs=7)
    a = 0.5 * (1.0 - 0.95)
    for i, d in enumerate(dof):
        if d == 0:
            assert np.isnan(lo[i]) and np.isnan(hi[i])
        else:
            assert lo[i] == chi2.ppf(a, 7.0 * d) / 7 and hi[i] == chi2.ppf(1 - a, 7.0 * d) / 7


def test_discretised_sequence_equals_one_interval_at_a_time():
    rng = np.random.default_rng(1)
    N = 12
    t = np.cumsum(rng.uniform(0.04, 0.06, N))
    vals = rng.normal(scale=0.3, size=(N, 17))
    S = np.diag(rng.uniform(0.0, 1e-3, 11))
    for odo in ("continuous", "ar1_linear"):
        F, Q = discretize_error_model_sequence(t, vals, S, None, True, odo)
        for k in range(N - 1):
            Fk, Qk = discretize_error_model(0.5 * (vals[k] + vals[k + 1]), S, t[k + 1] - t[k], odo)
            np.testing.assert_array_equal(F[k], Fk)
            np.testing.assert_array_equal(Q[k], Qk)


def test_rts_smoother_equals_the_textbook_recursion():
    """Against the loop G = P_f Fᵀ P_p⁻¹ step by step (random SPD covariances, condition
    numbers below ~50): states and covariances to 1e-12 relative (the compiled pass
    solves with numba's LAPACK binding and sums the products in another order)."""
    rng = np.random.default_rng(2)
    N, n = 50, 11
    A = rng.normal(size=(N, n, n))
    Pf = A @ A.transpose(0, 2, 1) + np.eye(n)
    Pp = 1.2 * Pf
    F = 0.1 * rng.normal(size=(N - 1, n, n))
    res = KFResult(
        np.arange(N) * 0.1,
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
    for k in range(N - 2, -1, -1):
        G = np.linalg.solve(Pp[k + 1], F[k] @ Pf[k]).T
        xr[k] = res.x_filt[k] + G @ (xr[k + 1] - res.x_pred[k + 1])
        Pk = Pf[k] + G @ (Pr[k + 1] - Pp[k + 1]) @ G.T
        Pr[k] = 0.5 * (Pk + Pk.T)
    np.testing.assert_allclose(xs, xr, rtol=1e-12, atol=1e-12 * np.max(np.abs(xr)))
    np.testing.assert_allclose(Ps, Pr, rtol=1e-12, atol=1e-12 * np.max(np.abs(Pr)))
