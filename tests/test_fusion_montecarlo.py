"""Tests of the sharded Monte-Carlo comparison."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from carfuse.fusion.errors import FusionInputError
from carfuse.fusion.estimators import FusionConfig
from carfuse.fusion.montecarlo import aggregate_mc, redraw_sensors, run_mc_shard, seed_for
from carfuse.fusion.noise_model import NoiseModel
from carfuse.fusion.synthetic import KinematicProfile, kinematic_log
from carfuse.model.vehicle import VehicleParams

T = 0.048
VP = VehicleParams()
SENSORS = {
    "accelerometer": {
        "white_std": 0.005,
        "bias_rw_density": 2e-4,
        "bias_init": {"x": 0.0, "y": 0.0},
    },
    "tachometer": {"a": 0.8, "k2": 0.0242, "reference_dt_s": 0.048},
    "compass": {"beta_per_s": 1.0, "stationary_std": 0.01},
    "potentiometer": {"white_std": 0.0},
}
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


def test_bad_shards(truth, noise):
    sh = run_mc_shard(truth, VP, noise, CFG, SENSORS, 0, 1, base_seed=9)
    with pytest.raises(FusionInputError, match="more than one shard"):
        aggregate_mc([sh, sh])
    with pytest.raises(FusionInputError, match="s0 < s1"):
        run_mc_shard(truth, VP, noise, CFG, SENSORS, 3, 3, base_seed=9)
    with pytest.raises(FusionInputError, match="truth_delta"):
        redraw_sensors({k: v for k, v in truth.items() if k != "truth_delta"}, SENSORS, 1)
