"""End-to-end tests of the estimator pipeline on the simulated paper scenario."""

from __future__ import annotations

import re

import numpy as np
import pytest

from carfuse.fusion import synthetic
from carfuse.fusion.errors import FusionConfigError, FusionInputError
from carfuse.fusion.estimators import (
    NEES_COORDS,
    FusionConfig,
    chi2_band,
    in_band_fraction,
    nees,
    nees_coordinates,
    run_estimators,
)
from carfuse.fusion.montecarlo import redraw_sensors, seed_for
from carfuse.fusion.noise_model import NoiseModel
from carfuse.model.vehicle import VehicleParams

T = 0.048
VP = VehicleParams()
# The paper scenario and motors of config/config.yaml (copied so that the test pins them).
SCENARIO = {
    "kind": "vehicle",
    "duration_s": 20.0,
    "sample_time_s": T,
    "inputs": {
        "drive_voltage": [{"kind": "sawtooth", "low": 1.0, "high": 4.0, "period_s": 5.0}],
        "steer_voltage": [{"kind": "sine", "amplitude": 0.6, "period_s": 10.0}],
    },
}
MOTORS = {
    "drive": {
        "R": 1.0,
        "L": 1e-3,
        "K_m": 0.01,
        "K_b": 0.01,
        "J": 1e-5,
        "K_f": 1e-5,
        "gear_ratio": 10.0,
    },
    "steer": {
        "R": 2.0,
        "L": 2e-3,
        "K_m": 0.02,
        "K_b": 0.02,
        "J": 2e-6,
        "K_f": 5e-6,
        "gear_ratio": 20.0,
    },
}
SENSORS = {
    **synthetic.SENSORS,
    "current": {"drive": {"white_std": 0.005}, "steer": {"white_std": 0.002}},
}
KEY = re.compile(r"^[a-z][a-z0-9_]*(\.[a-z0-9_]+)+$")
# The paper's run starts at rest at the origin: the start is declared (config.yaml's
# fusion.estimators_config does the same), so these consistency figures are the paper's.
PAPER_START = {
    "initial_state": "declared",
    "initial_pose": (0.0, 0.0, 0.0),
    "initial_velocity": (0.0, 0.0),
}


@pytest.fixture(scope="module")
def log():
    from carfuse.sim import simulate

    return simulate(SCENARIO, VP, MOTORS, SENSORS, seed=7, name="paper").signals


@pytest.fixture(scope="module")
def noise():
    return NoiseModel.from_sim_sensors(SENSORS, T)


@pytest.fixture(scope="module")
def run(log, noise):
    return run_estimators(log, VP, noise, FusionConfig())


def test_outputs_and_metric_names(run):
    est, metrics, reports = run
    assert set(est) == {"odometry", "accelerometer", "compass", "kf_full", "kf_observable", "rts"}
    for df in est.values():
        assert list(df.columns[:4]) == ["t", "x", "y", "theta"]
        assert {"truth_x", "truth_y", "truth_theta"} <= set(df.columns)
    assert all(KEY.match(k) for k in metrics)
    for e in ("odometry", "kf_full", "kf_observable", "rts"):
        for k in ("pos_err_x_max_m", "pos_err_y_rms_m", "heading_err_max_rad"):
            assert f"fusion.{e}.{k}" in metrics
    assert "fusion.accelerometer.heading_err_max_rad" not in metrics
    assert "fusion.compass.pos_err_x_max_m" not in metrics
    assert metrics["fusion.observability.rank_min"] == metrics["fusion.observability.rank_max"] == 9
    assert metrics["fusion.observability.gramian_rank_min"] == 9
    assert metrics["fusion.observability.null_space_angle_to_spec_rad"] < 1e-8
    # the basis comes from the numerical null space (exact to rounding, ~1e-16)
    assert reports["observable_filter"]["null_basis_source"] == "observability_recursion"
    assert reports["observable_filter"]["a12_max"] < 1e-12
    assert reports["observable_filter"]["a3_max"] < 1e-12


def test_fused_errors_are_below_every_single_sensor(run):
    _, m, _ = run
    for e in ("kf_full", "kf_observable", "rts"):
        for ax in ("x", "y"):
            k = f"pos_err_{ax}_max_m"
            assert m[f"fusion.{e}.{k}"] < min(
                m[f"fusion.odometry.{k}"], m[f"fusion.accelerometer.{k}"]
            )
        k = "heading_err_max_rad"
        assert m[f"fusion.{e}.{k}"] < min(m[f"fusion.odometry.{k}"], m[f"fusion.compass.{k}"])


def test_observable_subsystem_filter_equals_the_full_filter_on_Z1(run):
    # Z₁ is autonomous and alone measured: the reduced filter is the full filter's
    # marginal. Equal to rounding accumulated over 417 steps (relative 1e-8).
    _, _, rep = run
    ores, kf = rep["observable_result"], rep["kf"]
    O = ores.T[:, :9]
    ref = kf.x_filt @ O
    scale = np.max(np.abs(ref), axis=0)
    assert np.max(np.abs(ores.z1 - ref) / scale) < 1e-8
    P_ref = np.einsum("ji,kjl,lm->kim", O, kf.P_filt, O)
    d = np.sqrt(np.einsum("kii->ki", P_ref))
    assert np.max(np.abs(ores.P1 - P_ref)[1:] / (d[1:, :, None] * d[1:, None, :])) < 1e-7


def test_feedforward_outputs(run):
    # X̂ = X_o − δX̂_o: the corrected output is the odometry minus the estimated error
    est, _, rep = run
    nav, kf = rep["nav"], rep["kf"]
    np.testing.assert_array_equal(est["kf_full"]["x"], nav.x_o - kf.x_filt[:, 0])
    np.testing.assert_array_equal(est["odometry"]["theta"], nav.theta_o)


def test_measurement_gaps(log, noise):
    sig = dict(log)
    c = sig["compass"].copy()
    c.loc[(c["t"] > 8.0) & (c["t"] < 9.0), "value"] = np.nan
    sig["compass"] = c
    est, m, rep = run_estimators(sig, VP, noise, FusionConfig(observability=False))
    gap = (rep["nav"].t > 8.0) & (rep["nav"].t < 9.0)
    assert np.all(rep["kf"].nis_dof[gap] == 0)  # the compass enters y₁, y₂ (mechanisation) and y₃
    assert np.all(np.isfinite(est["kf_full"][["x", "y", "theta"]].to_numpy()))
    # the filter predicts through the 1 s gap (5 % of the run) and recovers after it: its
    # RMS position error grows by at most a quarter of the gap-free run's (measured on
    # this seed: ×1.12; a filter that diverged or locked up after the gap would exceed
    # it); the maximum error stays within 25 % of the odometry's (measured 1.03)
    _, m0, _ = run_estimators(log, VP, noise, FusionConfig(observability=False))
    rms = "fusion.kf_full.pos_err_x_rms_m"
    assert m[rms] <= 1.25 * m0[rms], (m[rms], m0[rms])
    assert m["fusion.kf_full.pos_err_x_max_m"] < 1.25 * m["fusion.odometry.pos_err_x_max_m"]


def test_nees_helpers():
    # NEES of a known Gaussian sample: e ~ N(0, P) gives mean ≈ dof; a singular P counts
    # only its range.
    rng = np.random.default_rng(5)
    P = np.diag([4.0, 1.0, 0.0])
    e = rng.normal(size=(20000, 3)) * np.sqrt(np.diag(P))
    v, d = nees(e, np.broadcast_to(P, (20000, 3, 3)))
    assert np.all(d == 2)
    # mean of 20000 χ²₂ values: std 2/√20000 = 0.014 → 5σ bound 0.07
    assert abs(v.mean() - 2.0) < 0.07
    lo, hi = chi2_band(np.array([2]))
    assert in_band_fraction(v, d) == pytest.approx(0.95, abs=0.01)  # binomial σ = 0.0015
    assert lo[0] == pytest.approx(0.0506, rel=1e-3) and hi[0] == pytest.approx(7.378, rel=1e-3)
    M = nees_coordinates(("dax", "day"))
    assert M.shape == (11, len(NEES_COORDS) - 2)


def test_consistency_over_seeds(log, noise):
    # 20 noise draws on the same truth. For a consistent filter the per-run fraction of
    # steps inside the 95 % band is ≈ 0.95 (run-to-run std ≈ 0.05 measured); its mean
    # over 20 runs has std ≈ 0.012. The project floor is 0.90 (100 runs, benchmark);
    # here 0.85 (measured 0.92 on the first 5 seeds), which an inconsistent filter fails
    # by far: without the accelerometer's white noise in the model 0.13, without the
    # sampling-error term of the sawtooth's jumps 0.07 (measured, same 5 seeds, with the
    # unobservable position sums in the NEES; on the observable coordinates alone, the
    # convention since issue 17, the first 0.51 on seed 0: bound 0.6).
    cfg = FusionConfig(
        observability=False, estimators=("kf_full", "kf_observable", "rts"), **PAPER_START
    )
    fr = {e: [] for e in ("kf_full", "kf_observable", "rts")}
    for s in range(20):
        sig = redraw_sensors(log, SENSORS, seed_for(11, s))
        _, m, _ = run_estimators(sig, VP, noise, cfg)
        for e in fr:
            fr[e].append(m[f"fusion.{e}.nees_in_bounds_fraction"])
    for e, v in fr.items():
        assert np.mean(v) > 0.85, (e, np.mean(v))
    bad = noise.with_settings(accel_white_as_process=False)
    sig = redraw_sensors(log, SENSORS, seed_for(11, 0))
    _, m, _ = run_estimators(sig, VP, bad, cfg)
    assert m["fusion.kf_full.nees_in_bounds_fraction"] < 0.6
    nojump = FusionConfig(
        observability=False, estimators=("kf_full",), accel_step_noise=False, **PAPER_START
    )
    _, m, _ = run_estimators(sig, VP, noise, nojump)
    # measured 0.58 on seed 0 since the motor currents start at their equilibrium (the
    # switch-on current step had added its own unresolved jump); bound 0.7, well below
    # the consistent filter's 0.85
    assert m["fusion.kf_full.nees_in_bounds_fraction"] < 0.7


def test_bad_config_and_inputs(log, noise):
    with pytest.raises(FusionConfigError, match="estimatorz"):
        FusionConfig.from_dict({"estimatorz": ["kf_full"]})
    with pytest.raises(FusionConfigError, match="unknown"):
        FusionConfig(estimators=("kf_full", "magic"))
    with pytest.raises(FusionConfigError, match="rts"):
        FusionConfig(estimators=("rts",))
    sig = {k: v for k, v in log.items() if k != "potentiometer"}
    with pytest.raises(FusionInputError, match="potentiometer"):
        run_estimators(sig, VP, noise, {})
