"""Tests of the fusion noise model (Q, R, P0) and its construction from sensor dicts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from carfuse.fusion.cdkf import discretize_van_loan
from carfuse.fusion.errors import FusionConfigError
from carfuse.fusion.noise_model import NoiseModel, SensorNoise

T = 0.048
SIM_SENSORS = {
    "accelerometer": {
        "white_std": 0.02,
        "bias_rw_density": 0.005,
        "bias_init": {"x": 0.01, "y": 0.0},
    },
    "tachometer": {"a": 0.8, "k2": 0.0242, "reference_dt_s": 0.048},
    "compass": {"beta_per_s": 1.0, "stationary_std": 0.01},
    "potentiometer": {"white_std": 0.0},
}


def test_ar1_exact_conversion_reproduces_the_discrete_process():
    # The continuous GM discretised over T must give back a and k² of (32) (to rounding).
    s = SensorNoise.from_ar1(0.8, 0.0242, T)
    F, Q = discretize_van_loan(np.array([[-s.beta_per_s]]), np.array([[s.q_continuous]]), T)
    assert F[0, 0] == pytest.approx(0.8, rel=1e-12)
    assert Q[0, 0] == pytest.approx(0.0242, rel=1e-12)
    assert s.stationary_var == pytest.approx(0.0242 / (1 - 0.64), rel=1e-12)


def test_ar1_paper_rule_is_equation_33():
    s = SensorNoise.from_ar1(0.8, 0.0242, T, rule="paper")
    assert s.beta_per_s == pytest.approx(0.2 / T)  # (43): −0.2/T
    assert s.q_continuous == pytest.approx(0.0242 / T)
    rw = SensorNoise.from_ar1(1.0, 1e-6, T)
    assert rw.kind == "random_walk" and rw.beta_per_s == 0.0


def test_from_sim_error_truth_matches_from_sim_sensors():
    from carfuse.sim.sensors import apply_sensor_models

    n = 5
    truth = {k: np.zeros(n) for k in ("accel_x", "accel_y", "omega1", "theta", "delta")}
    _, etruth = apply_sensor_models(truth, T, SIM_SENSORS, 1)
    a = NoiseModel.from_sensor_dicts(etruth, T)
    b = NoiseModel.from_sim_sensors(SIM_SENSORS, T)
    for name in ("tachometer", "accel_x", "accel_y", "compass"):
        sa, sb = getattr(a, name), getattr(b, name)
        assert sa.kind == sb.kind
        assert sa.beta_per_s == pytest.approx(sb.beta_per_s, rel=1e-12)
        assert sa.q_continuous == pytest.approx(sb.q_continuous, rel=1e-12)
        assert sa.r_white == pytest.approx(sb.r_white, rel=1e-12)
    np.testing.assert_allclose(a.process_noise(), b.process_noise(), rtol=1e-12)


def test_matrices():
    nm = NoiseModel.from_sim_sensors(SIM_SENSORS, T)
    S = nm.process_noise()
    assert S.shape == (11, 11) and np.all(S == np.diag(np.diag(S)))
    assert S[3, 3] == pytest.approx(nm.tachometer.q_continuous)
    assert S[8, 8] == pytest.approx(0.005**2)  # bias density² [(m/s²)²/s]
    assert S[6, 6] == pytest.approx(0.02**2 * T)  # white accel noise as δV process noise
    P0 = nm.initial_covariance()
    assert P0[8, 8] == pytest.approx(0.01**2) and P0[9, 9] == 0.0
    assert P0[10, 10] == pytest.approx(0.01**2)
    assert np.all(nm.measurement_noise_diag() > 0)
    assert nm.with_settings(accel_white_as_process=False).process_noise()[6, 6] == 0.0
    assert NoiseModel.from_dict(nm.to_dict()) == nm


@pytest.mark.parametrize(
    "d, match",
    [
        ({"beta_per_s": 1.0, "q_continuous": 1.0}, "kind"),
        ({"kind": "brownian"}, "unknown kind"),
        ({"kind": "gauss_markov", "a": 0.8}, "needs either"),
        ({"kind": "gauss_markov", "a": 0.8, "k2": 0.1}, "sample time"),
        ({"kind": "gauss_markov", "beta_per_s": -1.0, "q_continuous": 1.0}, "beta_per_s"),
        ({"kind": "gauss_markov", "beta_per_s": 1.0, "q_continuous": math.nan}, "finite"),
    ],
)
def test_bad_sensor_dicts_are_named(d, match):
    with pytest.raises(FusionConfigError, match=match):
        SensorNoise.from_dict(d, name="tachometer")


def test_missing_sensor_and_unknown_setting():
    with pytest.raises(FusionConfigError, match="compass"):
        NoiseModel.from_sensor_dicts({"tachometer": {}, "accel_x": {}, "accel_y": {}}, T)
    d = {
        k: {"kind": "gauss_markov", "beta_per_s": 1.0, "q_continuous": 1.0}
        for k in ("tachometer", "accel_x", "accel_y", "compass")
    }
    with pytest.raises(FusionConfigError, match="r_postion_m"):
        NoiseModel.from_sensor_dicts(d, T, r_postion_m=1e-3)
