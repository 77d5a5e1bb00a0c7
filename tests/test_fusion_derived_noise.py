"""The sampling term of the accelerometer's white noise (carfuse.fusion.derived_noise)."""

from __future__ import annotations

import numpy as np
import pytest

from carfuse.fusion.derived_noise import accel_white_position_var
from carfuse.fusion.errors import FusionConfigError
from carfuse.fusion.noise_model import NoiseModel


def test_position_jitter_of_trapezoid_integrated_white_samples():
    # Reference: the module's derivation. Integrate white samples w_k (variance r) twice
    # by the trapezoidal rule, and the random walk U of the model (increments T w_k) once
    # by the rectangle rule; X − X̃ must be (T²/4)(w_k − w_0) exactly, so its variance
    # over many independent runs is 2·r T⁴/16 (w_0 is a second, independent sample).
    # 4000 runs: the sample variance has relative std sqrt(2/4000) = 2.2 %; tolerance 10 %.
    rng = np.random.default_rng(17)
    T, r, n, runs = 0.048, 0.003**2, 200, 4000
    w = rng.normal(scale=np.sqrt(r), size=(runs, n))
    V = np.concatenate([np.zeros((runs, 1)), np.cumsum(0.5 * T * (w[:, 1:] + w[:, :-1]), 1)], 1)
    X = np.concatenate([np.zeros((runs, 1)), np.cumsum(0.5 * T * (V[:, 1:] + V[:, :-1]), 1)], 1)
    U = np.cumsum(np.concatenate([0.5 * T * w[:, :1], T * w[:, 1:]], 1), 1)  # V = U − T w/2
    np.testing.assert_allclose(V, U - 0.5 * T * w, atol=1e-15)
    Xt = np.concatenate([np.zeros((runs, 1)), np.cumsum(T * U[:, :-1], 1)], 1)
    jitter = X - Xt
    np.testing.assert_allclose(jitter, 0.25 * T**2 * (w - w[:, :1]), atol=1e-15)
    var = np.var(jitter[:, -1])
    assert var == pytest.approx(2 * accel_white_position_var(r, T), rel=0.10)


def test_value_errors_and_the_noise_model_uses_it():
    assert accel_white_position_var(1.0, 2.0) == 1.0  # 2⁴/16
    assert accel_white_position_var(0.0, 0.048) == 0.0
    for bad in ((-1.0, 0.048), (float("nan"), 0.048), (1.0, 0.0)):
        with pytest.raises(FusionConfigError, match="accel_white_position_var"):
            accel_white_position_var(*bad)
    sensors = {
        "accelerometer": {
            "white_std": 0.003,
            "bias_rw_density": 5e-5,
            "bias_init": {"x": 0.0, "y": 0.0},
        },
        "tachometer": {"a": 0.8, "k2": 0.0242, "reference_dt_s": 0.048},
        "compass": {"beta_per_s": 1.0, "stationary_std": 0.0065},
    }
    nm = NoiseModel.from_sim_sensors(sensors, 0.048, r_position_m=1e-7)
    assert nm.position_meas_var() == pytest.approx(1e-14 + 0.003**2 * 0.048**4 / 16, rel=1e-12)
