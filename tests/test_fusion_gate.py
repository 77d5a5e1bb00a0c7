"""The χ² (NIS) gate and its re-admission rule on simulated data (issue 13 item 2).

The paper's 20 s scenario (config.yaml, seed 7) with faults injected into the recorded
sensors, the filter's model left as it is:

* (a linear two-sensor model) outliers in one sensor, and a step in it while the other
  stays right: the gate rejects both; the re-admission rule does not fire (the rejected
  sensor is contradicted by the other);
* a step in the steering potentiometer (+0.02 rad from t = 8 s, not in the model): the
  odometry heading then drifts away (≈ 1 rad in 10 s, see test_fusion_extended), the
  compass is right. Without a re-admission rule the gate locks the compass out as soon
  as the drift exceeds the gate (the F1TENTH DS4 failure: heading 1.70 against 1.33 rad
  without gate); with the rule the compass is re-admitted and the heading stays near
  the gate-free filter's.

Bounds are ratios measured on seed 7 (stated at each assert) with a margin of 2x; the
quantities are deterministic for the seed.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from carfuse.fusion.cdkf import run_cdkf
from carfuse.fusion.errors import FusionInputError
from carfuse.fusion.estimators import FusionConfig, run_estimators
from carfuse.fusion.noise_model import NoiseModel
from carfuse.model.vehicle import VehicleParams
from carfuse.sim import simulate

T = 0.048
VP = VehicleParams()
BASE = {
    "observability": False,
    "estimators": ("odometry", "compass", "kf_full"),
    "initial_state": "declared",
    "initial_pose": (0.0, 0.0, 0.0),
    "initial_velocity": (0, 0),
    "model_check_alpha": 0.0,  # the faults are what the gate is tested on
}
GATE = 0.9999  # χ²₁ quantile 15.1: 1 in 10⁴ good samples rejected
READMIT = 5  # 5 rejections in a row: 0.24 s at T (longer than an outlier, here 1 sample)


@pytest.fixture(scope="module")
def paper_log(request):
    from carfuse.config import load_yaml

    cfg = load_yaml("config/config.yaml")
    sensors = copy.deepcopy(cfg["sensors"])
    log = simulate(cfg["scenarios"]["paper"], VP, cfg["motors"], sensors, seed=7).signals
    return log, NoiseModel.from_sim_sensors(sensors, T)


def _heading_rms(log, noise, **cfg):
    _, m, _ = run_estimators(log, VP, noise, FusionConfig(**{**BASE, **cfg}))
    return m["fusion.kf_full.heading_err_rms_rad"], m


def _with(log, name, f):
    out = dict(log)
    df = log[name].copy()
    df["value"] = f(df["t"].to_numpy(float), df["value"].to_numpy(float))
    out[name] = df
    return out


def _two_sensor_run(Y, x, q, **kw):
    """One random-walk state (PSD q) seen by two rows of std 0.1; RMS error of x̂."""
    N = Y.shape[0]
    t = np.arange(N) * 0.05
    r = run_cdkf(
        t,
        np.zeros((N, 0)),
        (),
        q * np.ones((1, 1)),
        np.ones((2, 1)),
        0.01 * np.ones(2),
        Y,
        np.zeros(1),
        0.01 * np.ones((1, 1)),
        store_cov=False,
        store_F=False,
        closed_form=False,
        **kw,
    )
    return float(np.sqrt(np.mean((r.x_filt[:, 0] - x) ** 2))), r


def test_gate_rejects_outliers_and_a_step_in_a_redundant_sensor():
    # Truth: a random walk (q = 0.01 /s, T = 0.05 s, 2000 steps), two sensors of std
    # 0.1 (seeded). (a) 20 outliers of +3 (30σ) in sensor 2; (b) from step 1000 sensor 2
    # is off by +1 (10σ), sensor 1 stays right. Measured RMS errors (seed 11):
    # (a) no gate 0.074, gate with re-admission 0.037 (20 rejected, none re-admitted);
    # (b) no gate 0.38, gate with re-admission 0.042 (sensor 2 is contradicted by
    # sensor 1 at every step, so its rejections never count towards re-admission).
    rng = np.random.default_rng(11)
    N, q = 2000, 0.01
    x = np.cumsum(rng.normal(0.0, np.sqrt(q * 0.05), N))
    Y = np.column_stack([x + rng.normal(0, 0.1, N), x + rng.normal(0, 0.1, N)])
    out = Y.copy()
    out[rng.choice(np.arange(10, N), 20, replace=False), 1] += 3.0
    e_off, _ = _two_sensor_run(out, x, q)
    e_on, r = _two_sensor_run(out, x, q, nis_gate=GATE, nis_readmit=READMIT)
    assert int(r.rejected.sum()) == 20 and int(r.readmitted.sum()) == 0
    assert e_on < 0.6 * e_off, (e_on, e_off)
    step = Y.copy()
    step[1000:, 1] += 1.0
    e_off, _ = _two_sensor_run(step, x, q)
    e_on, r = _two_sensor_run(step, x, q, nis_gate=GATE, nis_readmit=READMIT)
    assert int(r.readmitted.sum()) == 0 and int(r.rejected.sum()) >= 1000 - 10
    assert e_on < 0.2 * e_off, (e_on, e_off)


def test_readmission_keeps_the_compass_after_a_step_in_the_steering(paper_log):
    log, noise = paper_log
    bad = _with(log, "potentiometer", lambda t, v: v + 0.02 * (t >= t[0] + 8.0))
    h_free, _ = _heading_rms(bad, noise)
    h_lock, m_lock = _heading_rms(bad, noise, nis_gate=GATE)
    h_re, m_re = _heading_rms(bad, noise, nis_gate=GATE, nis_readmit_after=READMIT)
    # Measured (seed 7): heading RMS 0.226 rad without gate, 0.419 locked out (717
    # components rejected, the odometry's own 0.409), 0.196 with re-admission (16).
    # Without the rule the sensors are locked out: every row after the step rejected
    n_after = int(np.sum(bad["compass"]["t"].to_numpy() >= bad["compass"]["t"].iloc[0] + 8.0))
    assert m_lock["fusion.kf_full.nis_rejected"] > 2 * n_after
    assert h_lock > 1.5 * h_free, (h_lock, h_free)
    # with it they are re-admitted: the heading no worse than the gate-free filter's
    assert m_re["fusion.kf_full.nis_readmitted"] > 0
    assert h_re < 1.1 * h_free, (h_re, h_free, h_lock)


def test_readmission_inflates_along_the_row_to_the_gate():
    # One random-walk state, one row: x = 0, P = 1, r = 1; a sample at 10σ is rejected
    # (gate 0.99: χ²₁ 6.63) until the 3rd in a row, which is used with P inflated so
    # that ν²/s equals the gate: s' = ν²/6.63, the update x = ν (s' − r)/s'.
    from scipy.stats import chi2

    N = 4
    t = np.arange(N, dtype=float)
    y = np.array([[0.0], [10.0 * np.sqrt(2.0)], [10.0 * np.sqrt(2.0)], [10.0 * np.sqrt(2.0)]])
    kw = dict(store_cov=True, store_F=False, closed_form=False, nis_gate=0.99)

    def scalar_filter(readmit):  # x' = 0 (no dynamics), Q = 0, H = R = P0 = 1
        z = (np.zeros((N, 0)), (), np.zeros((1, 1)), np.ones((1, 1)), np.ones(1))
        return run_cdkf(t, *z, y, np.zeros(1), np.ones((1, 1)), nis_readmit=readmit, **kw)

    res = scalar_filter(3)
    assert list(res.rejected) == [0, 1, 1, 0] and list(res.readmitted) == [0, 0, 0, 1]
    g = chi2.ppf(0.99, 1)
    x1 = res.x_filt[0, 0]  # after the first (accepted) update of y = 0
    nu = y[3, 0] - x1
    s_new = nu * nu / g
    np.testing.assert_allclose(res.x_filt[3, 0], x1 + nu * (s_new - 1.0) / s_new, rtol=1e-12)
    np.testing.assert_allclose(res.nis[3], g, rtol=1e-12)
    with pytest.raises(FusionInputError, match="nis_readmit"):
        scalar_filter(-1)
