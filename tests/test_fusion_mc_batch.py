"""The run-batched Monte-Carlo shard against the per-run path (issue 18).

Reference: the per-run path, ``redraw_sensors`` + ``run_estimators`` for each seed
(``run_mc_shard(..., batched=False)``). The batched shard does the same floating-point
operations in the same order (splines over a run axis solve one banded system with R
right-hand sides, elementwise work on contiguous arrays), so the comparisons are exact:
tolerance 0, any difference is a bug.
"""

from __future__ import annotations

import numpy as np
import pytest

from carfuse.fusion import synthetic
from carfuse.fusion.estimators import FusionConfig
from carfuse.fusion.mc_batch import ShardTruth, navigate_runs
from carfuse.fusion.montecarlo import (
    batch_unsupported,
    redraw_sensors,
    run_mc_shard,
    seed_for,
)
from carfuse.fusion.navigation import navigate
from carfuse.fusion.noise_model import NoiseModel
from carfuse.fusion.synthetic import KinematicProfile, kinematic_log
from carfuse.model.vehicle import VehicleParams
from carfuse.sim.sensors import apply_sensor_models, redraw_navigation_sensors

T = 0.048
VP = VehicleParams()
SENSORS = synthetic.SENSORS
EST = ("odometry", "accelerometer", "compass", "kf_full", "kf_observable", "rts")
DECLARED = FusionConfig(
    estimators=EST,
    tach_model="ar1_linear",
    initial_state="declared",
    initial_pose=(0.0, 0.0, 0.0),
    initial_velocity=(0.0, 0.0),
    observability=False,
)


@pytest.fixture(scope="module")
def truth():
    return kinematic_log(VP, KinematicProfile(), 6.0, T, SENSORS, seed=0)


def test_redraw_of_many_seeds_equals_one_seed_at_a_time(truth):
    sh = ShardTruth(truth)
    seeds = [seed_for(3, s) for s in range(4)]
    many = redraw_navigation_sensors(sh.nav_truth, sh.dt, SENSORS, seeds)
    for i, seed in enumerate(seeds):
        one, _ = apply_sensor_models(sh.nav_truth, sh.dt, SENSORS, seed)
        for role, rows in many.items():
            np.testing.assert_array_equal(rows[i], one[role], err_msg=role)
            # and the log redraw_sensors builds for that seed
            np.testing.assert_array_equal(
                rows[i], redraw_sensors(truth, SENSORS, seed)[role]["value"].to_numpy()
            )


def test_navigation_of_many_runs_equals_navigate(truth):
    sh = ShardTruth(truth)
    seeds = [seed_for(5, s) for s in range(3)]
    meas = redraw_navigation_sensors(sh.nav_truth, sh.dt, SENSORS, seeds)
    navs = navigate_runs(sh.t, meas, VP, DECLARED)
    assert navs is not None and len(navs) == 3
    for i, seed in enumerate(seeds):
        ref = navigate(
            redraw_sensors(truth, SENSORS, seed),
            VP,
            DECLARED.initial_pose,
            DECLARED.initial_velocity,
            None,
            "spline",
            DECLARED.nav_substeps,
            "tachometer",
            "linear",
            None,
        )
        for f in ("t", "omega_m", "delta_m", "ax_m", "ay_m", "theta_c", "x_o", "y_o"):
            np.testing.assert_array_equal(getattr(navs[i], f), getattr(ref, f), err_msg=f)
        for f in ("theta_o", "x_a", "y_a", "vx_a", "vy_a", "meas_gap"):
            np.testing.assert_array_equal(getattr(navs[i], f), getattr(ref, f), err_msg=f)
        assert navs[i].gaps.keys() == ref.gaps.keys()
        for k in ref.gaps:
            np.testing.assert_array_equal(navs[i].gaps[k], ref.gaps[k])


def test_navigation_of_many_runs_declines_what_it_does_not_do(truth):
    sh = ShardTruth(truth)
    meas = redraw_navigation_sensors(sh.nav_truth, sh.dt, SENSORS, [1, 2])
    d = DECLARED.to_dict()
    for change in ({"nav_method": "trapezoid"}, {"initial_state": "log"}):
        assert navigate_runs(sh.t, meas, VP, FusionConfig.from_dict({**d, **change})) is None
    meas["compass"][1, 7] = np.nan  # a gap: navigate's own gap rules apply
    assert navigate_runs(sh.t, meas, VP, DECLARED) is None


@pytest.mark.parametrize("initial_state", ["declared", "log"])
def test_batched_shard_equals_the_per_run_path(truth, initial_state):
    """Rows, NEES/NIS sums and error arrays: identical (declared: batched navigation;
    log: the per-run navigation inside the batched shard)."""
    d = DECLARED.to_dict()
    d["initial_state"] = initial_state
    cfg = FusionConfig.from_dict(d)
    noise = NoiseModel.from_sim_sensors(SENSORS, T)
    assert batch_unsupported(cfg, noise) is None
    kw = dict(base_seed=11, keep_errors=True)
    a = run_mc_shard(truth, VP, noise, cfg, SENSORS, 2, 5, batched=True, **kw)
    b = run_mc_shard(truth, VP, noise, cfg, SENSORS, 2, 5, batched=False, **kw)
    assert [list(r) for r in a["rows"]] == [list(r) for r in b["rows"]]  # keys, in order
    for ra, rb in zip(a["rows"], b["rows"], strict=True):
        for k in rb:
            assert ra[k] == rb[k] or (np.isnan(ra[k]) and np.isnan(rb[k])), k
    assert a["series"] == b["series"]
    assert a["errors"].estimators == b["errors"].estimators
    np.testing.assert_array_equal(a["errors"].t, b["errors"].t)
    np.testing.assert_array_equal(a["errors"].values, b["errors"].values)


def test_unsupported_configurations_are_named():
    noise = NoiseModel.from_sim_sensors(SENSORS, T)
    d = DECLARED.to_dict()
    for change, word in (
        ({"estimators": [*EST, "ukf"]}, "UKF"),
        ({"initial_state": "truth"}, "truth"),
        ({"observability": True}, "observability"),
        ({"error_states": ["wheel_scale"]}, "calibration"),
        ({"grid_signal": "truth_x"}, "grid_signal"),
    ):
        assert word in batch_unsupported(FusionConfig.from_dict({**d, **change}), noise)
