"""Tests of the fusion noise tuning (Σ₁, R₂, P₀) read from the one SensorError model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from carfuse.fusion.cdkf import discretize_van_loan
from carfuse.fusion.error_model import build_model
from carfuse.fusion.errors import FusionConfigError
from carfuse.fusion.estimators import _covariances
from carfuse.fusion.noise_model import NoiseModel, sensor_error_from
from carfuse.model.sensor_error import SensorError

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


def test_tachometer_error_discretised_by_van_loan_gives_back_the_ar1():
    # The continuous GM the filter uses, discretised over T by Van Loan (independent of
    # the conversion), must give back a and k² of (32) to rounding (rel 1e-12).
    nm = NoiseModel.from_sim_sensors(SIM_SENSORS, T)
    F, Q = discretize_van_loan(
        np.array([[-nm.beta("tachometer")]]), np.array([[nm.q("tachometer")]]), T
    )
    assert F[0, 0] == pytest.approx(0.8, rel=1e-12)
    assert Q[0, 0] == pytest.approx(0.0242, rel=1e-12)


def test_from_sim_error_truth_matches_from_sim_sensors():
    from carfuse.sim.sensors import apply_sensor_models

    n = 5
    truth = {k: np.zeros(n) for k in ("accel_x", "accel_y", "omega1", "theta", "delta")}
    _, etruth = apply_sensor_models(truth, T, SIM_SENSORS, 1)
    # the flat legacy form and the sensor_error key give the same models
    flat = {k: {kk: vv for kk, vv in v.items() if kk != "sensor_error"} for k, v in etruth.items()}
    for dicts in (etruth, flat):
        a = NoiseModel.from_sensor_dicts(dicts, T)
        b = NoiseModel.from_sim_sensors(SIM_SENSORS, T)
        for name in ("tachometer", "accel_x", "accel_y", "compass"):
            assert a.beta(name) == pytest.approx(b.beta(name), rel=1e-12, abs=0)
            assert a.q(name) == pytest.approx(b.q(name), rel=1e-12)
            assert a.white(name) == pytest.approx(b.white(name), rel=1e-12)


def test_matrices_of_the_paper_model():
    nm = NoiseModel.from_sim_sensors(SIM_SENSORS, T)
    S, r, P0 = _covariances(nm, build_model())
    assert S.shape == (11, 11) and np.all(S == np.diag(np.diag(S)))
    assert S[3, 3] == pytest.approx(nm.q("tachometer"))
    assert S[8, 8] == pytest.approx(0.005**2)  # bias density² [(m/s²)²/s]
    assert S[6, 6] == pytest.approx(0.02**2 * T)  # white accel noise as δV process noise
    assert P0[8, 8] == pytest.approx(0.01**2) and P0[9, 9] == 0.0  # |bias_init| as prior
    assert P0[10, 10] == pytest.approx(0.01**2)  # the compass's stationary variance
    assert np.all(r > 0)
    S2, _, _ = _covariances(nm.with_settings(accel_white_as_process=False), build_model())
    assert S2[6, 6] == 0.0
    assert NoiseModel.from_dict(nm.to_dict()) == nm


def test_extra_states_need_a_declared_prior():
    nm = NoiseModel.from_sim_sensors(SIM_SENSORS, T)
    with pytest.raises(FusionConfigError, match="steer_offset_std_rad"):
        _covariances(nm, build_model(("steering_offset",)))
    _, _, P0 = _covariances(
        nm.with_settings(steer_offset_std_rad=0.05), build_model(("steering_offset",))
    )
    assert P0[11, 11] == pytest.approx(0.05**2)


@pytest.mark.parametrize(
    "d, match",
    [
        ({"beta_per_s": 1.0, "q_continuous": 1.0}, "kind"),
        ({"kind": "brownian"}, "kind"),
        ({"kind": "gauss_markov", "beta_per_s": -1.0, "q_continuous": 1.0}, "beta_per_s"),
        ({"kind": "gauss_markov", "beta_per_s": 1.0, "q_continuous": math.nan}, "finite"),
        ({"kind": "gauss_markov", "a": 1.5, "k2": 0.1}, "pole"),
    ],
)
def test_bad_sensor_dicts_are_named(d, match):
    with pytest.raises(FusionConfigError, match=f"noise.tachometer.*{match}|{match}.*"):
        sensor_error_from(d, "tachometer", T)


def test_sensor_error_passes_through_and_composites_are_refused():
    e = SensorError.from_ar1(0.8, 0.01, T)
    assert sensor_error_from(e, "x") is e
    d = {k: e for k in ("tachometer", "accel_x", "accel_y")}
    two = SensorError(e.components * 2)
    with pytest.raises(FusionConfigError, match="one first-order state"):
        NoiseModel.from_sensor_dicts({**d, "compass": two}, T)


def test_missing_sensor_and_unknown_setting():
    with pytest.raises(FusionConfigError, match="compass"):
        NoiseModel.from_sensor_dicts({"tachometer": {}, "accel_x": {}, "accel_y": {}}, T)
    d = {
        k: {"kind": "gauss_markov", "beta_per_s": 1.0, "q_continuous": 1.0}
        for k in ("tachometer", "accel_x", "accel_y", "compass")
    }
    with pytest.raises(FusionConfigError, match="r_postion_m"):
        NoiseModel.from_sensor_dicts(d, T, r_postion_m=1e-3)
