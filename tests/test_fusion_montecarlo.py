"""Tests of the sharded Monte-Carlo comparison."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from carfuse.fusion import synthetic
from carfuse.fusion.errors import FusionInputError
from carfuse.fusion.estimators import FusionConfig
from carfuse.fusion.montecarlo import (
    aggregate_mc,
    consistency_series,
    headline_quantiles,
    redraw_sensors,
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
    estimators=("odometry", "accelerometer", "compass", "kf_full", "kf_observable", "rts")
)


@pytest.fixture(scope="module")
def truth():
    return kinematic_log(VP, KinematicProfile(), 8.0, T, SENSORS, seed=0)


@pytest.fixture(scope="module")
def noise():
    return NoiseModel.from_sim_sensors(SENSORS, T)


def test_seeds_are_deterministic_and_distinct():
    assert seed_for(3, 5) == seed_for(3, 5)
    assert len({seed_for(3, i) for i in range(1000)}) == 1000
    assert seed_for(3, 5) != seed_for(4, 5)


def test_redraw_changes_only_the_sensors(truth):
    a = redraw_sensors(truth, SENSORS, 1)
    b = redraw_sensors(truth, SENSORS, 2)
    np.testing.assert_array_equal(a["truth_x"]["value"], truth["truth_x"]["value"])
    assert not np.array_equal(a["tachometer"]["value"], b["tachometer"]["value"])
    np.testing.assert_array_equal(
        a["compass"]["value"], redraw_sensors(truth, SENSORS, 1)["compass"]["value"]
    )


def test_shards_merge_to_the_same_result(truth, noise):
    whole = run_mc_shard(truth, VP, noise, CFG, SENSORS, 0, 4, base_seed=9)
    parts = [
        run_mc_shard(truth, VP, noise, CFG, SENSORS, 2, 4, base_seed=9),
        run_mc_shard(truth, VP, noise, CFG, SENSORS, 0, 2, base_seed=9),
    ]
    m1, t1 = aggregate_mc([whole])
    m2, t2 = aggregate_mc(parts)
    pd.testing.assert_frame_equal(t1, t2)
    assert m1.keys() == m2.keys()
    for k in m1:
        assert m1[k] == pytest.approx(m2[k], rel=1e-12), k
    assert m1["fusion.mc.n_runs"] == 4
    for k in (
        "kf_observable.pos_err_x_max_m_median",
        "kf_full.nees_in_bounds_fraction_mean",
        "kf_full.anees_in_bounds_fraction",
        "checks.rts_rms_not_worse_than_kf_full_fraction",
    ):
        assert f"fusion.mc.{k}" in m1
    # statistics are what they say they are
    col = t1["kf_full.pos_err_x_max_m"].to_numpy()
    assert m1["fusion.mc.kf_full.pos_err_x_max_m_median"] == pytest.approx(np.median(col))
    assert m1["fusion.mc.kf_full.pos_err_x_max_m_p95"] == pytest.approx(np.percentile(col, 95))
    assert m1["fusion.mc.kf_full.pos_err_x_max_m_p5"] == pytest.approx(np.percentile(col, 5))
    # one dof convention: the full filter, the observable filter and the smoother are
    # judged on the same observable coordinates (4 here: dθ_o, dω₁, dV_x, dV_y)
    dofs = {f: m1[f"fusion.mc.{f}.anees_dof"] for f in ("kf_full", "kf_observable", "rts")}
    assert set(dofs.values()) == {4}, dofs
    assert m1["fusion.mc.kf_full.anis_dof"] == 3
    # the full and the observable filter have the same Ẑ₁, hence the same NEES
    assert m1["fusion.mc.kf_full.anees_time_mean"] == pytest.approx(
        m1["fusion.mc.kf_observable.anees_time_mean"], rel=1e-6
    )
    cs = consistency_series(parts)
    assert set(cs["estimator"]) == {"kf_full", "kf_observable", "rts"}
    assert (cs["n_runs"] == 4).all()
    g = cs[cs["estimator"] == "kf_full"]
    assert g["t"].is_monotonic_increasing and g["t"].iloc[0] == truth["tachometer"]["t"].iloc[0]
    assert np.nanmean(g["nees"]) == pytest.approx(m1["fusion.mc.kf_full.anees_time_mean"])
    assert np.isnan(cs.loc[cs["estimator"] == "rts", "nis"]).all()  # a smoother has no NIS


def test_bad_shards(truth, noise):
    sh = run_mc_shard(truth, VP, noise, CFG, SENSORS, 0, 1, base_seed=9)
    with pytest.raises(FusionInputError, match="more than one shard"):
        aggregate_mc([sh, sh])
    with pytest.raises(FusionInputError, match="s0 < s1"):
        run_mc_shard(truth, VP, noise, CFG, SENSORS, 3, 3, base_seed=9)
    with pytest.raises(FusionInputError, match="truth_delta"):
        redraw_sensors({k: v for k, v in truth.items() if k != "truth_delta"}, SENSORS, 1)


def _synthetic_shards(rng, n_runs, n_steps, dof, scale=1.0):
    """Shards whose per-run NEES/NIS are exact χ²(dof) draws times ``scale``."""
    nees = scale * rng.chisquare(dof, size=(n_runs, n_steps))
    nis = rng.chisquare(3, size=(n_runs, n_steps))
    return [
        {
            "s0": 0,
            "s1": n_runs,
            "rows": [{"seed": i, "kf_full.pos_err_x_max_m": float(i)} for i in range(n_runs)],
            "series": {
                "kf_full": {
                    "n": n_runs,
                    "t": (0.048 * np.arange(n_steps)).tolist(),
                    "nees_sum": nees.sum(0).tolist(),
                    "nees_dof": [dof] * n_steps,
                    "nis_sum": nis.sum(0).tolist(),
                    "nis_dof": [3] * n_steps,
                }
            },
        }
    ]


def test_anees_band_holds_for_a_consistent_filter_and_rejects_a_pessimistic_one():
    # Reference: for NEES ~ χ²(n) exactly, N·ANEES_k ~ χ²(N·n), so each instant is inside
    # the two-sided 95 % band with probability 0.95, independently over the 400
    # instants: the fraction has std sqrt(0.95·0.05/400) = 0.011; 4 std below gives
    # 0.906 (false-alarm rate ~3e-5). A filter whose NEES is 0.8× the truth's (the
    # pessimistic filter measured on the paper run) must fail: at N = 100, n = 4 the
    # band is ±14 % around n, so 0.8 n lies outside it at almost every instant.
    rng = np.random.default_rng(20090101)
    m, _ = aggregate_mc(_synthetic_shards(rng, 100, 400, 4))
    assert m["fusion.mc.kf_full.anees_in_bounds_fraction"] >= 0.95 - 4 * 0.011
    assert m["fusion.mc.kf_full.anis_in_bounds_fraction"] >= 0.95 - 4 * 0.011
    assert m["fusion.mc.kf_full.anees_dof"] == 4
    assert m["fusion.mc.kf_full.anees_time_mean"] == pytest.approx(4.0, abs=0.05)
    bad, _ = aggregate_mc(_synthetic_shards(rng, 100, 400, 4, scale=0.8))
    assert bad["fusion.mc.kf_full.anees_in_bounds_fraction"] < 0.2


def test_headline_quantile_places_a_run_in_the_distribution():
    rng = np.random.default_rng(1)
    _, table = aggregate_mc(_synthetic_shards(rng, 100, 10, 4))  # values 0 … 99
    q = headline_quantiles({"fusion.kf_full.pos_err_x_max_m": 4.5}, table)
    assert q == {"fusion.mc.kf_full.pos_err_x_max_m_headline_quantile": 0.05}
    q = headline_quantiles({"fusion.kf_full.pos_err_x_max_m": 99.0}, table)
    assert q["fusion.mc.kf_full.pos_err_x_max_m_headline_quantile"] == pytest.approx(0.995)
    # only trajectory errors that the table has are placed
    assert headline_quantiles({"fusion.kf_full.nees_mean": 1.0, "noise.a": 2.0}, table) == {}


def test_mc_with_the_headline_seed_reproduces_the_headline_run(default_config):
    """One set-up for the headline run and the Monte-Carlo (issue 17, item 3).

    The headline ``paper`` log is drawn by the simulator with the run's seed; a
    Monte-Carlo run redraws the sensors of that log's truth with its own seed through
    the same :func:`apply_sensor_models`. Given the headline's seed, the redraw must
    give the headline's sensor samples (reference: the simulator's own output; the
    tolerance 1e-12 of the signal's magnitude allows only for floating-point
    reassociation) and every estimator metric identically (the estimators are
    deterministic given the signals). A difference here would mean the headline is not
    a draw of the Monte-Carlo distribution. A short run (4 s) keeps the test fast; the
    full 20 s paper run was checked the same way (all metrics equal).
    """
    from carfuse.fusion.estimators import run_estimators
    from carfuse.sim import simulate

    cfg = default_config
    scn = dict(cfg["scenarios"]["paper"], duration_s=4.0)
    seed = int(cfg["seed"]) + int(scn.get("seed_offset", 0))
    vp = VehicleParams.from_dict(cfg["vehicle"])
    sim = simulate(scn, vp, cfg["motors"], cfg["sensors"], seed, "paper").signals
    again = redraw_sensors(sim, cfg["sensors"], seed)
    for k in ("accel_x", "accel_y", "tachometer", "potentiometer", "compass"):
        a, b = sim[k]["value"].to_numpy(float), again[k]["value"].to_numpy(float)
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12 * max(1.0, np.max(np.abs(a))))
    nm = NoiseModel.from_sim_sensors(cfg["sensors"], float(scn["sample_time_s"]))
    ecfg = {**cfg["fusion"]["estimators_config"], "observability": False}
    ecfg["estimators"] = list(cfg["fusion"]["mc"]["estimators"])
    _, m1, _ = run_estimators(sim, vp, nm, ecfg)
    _, m2, _ = run_estimators(again, vp, nm, ecfg)
    assert m1.keys() == m2.keys()
    for k in m1:
        # a NEES inverts its estimator's covariance, whose variances span ~12 decades
        # here (the position rows' ~1e-14 m² beside the position sums' ~1e-2 m²; the
        # smoother keeps that direction since its gain is solved unit-free), so the
        # redraw's 1e-12 reassociation moves it by up to ~κ·1e-12: measured 1.4e-8 on
        # rts.nees_mean, every other metric ≤ 2e-12
        rel = 1e-6 if ".nees" in k else 1e-9
        assert m2[k] == pytest.approx(m1[k], rel=rel, abs=1e-15), k
