"""Composite sensor-error models on long still logs (issue 15 items 1, 2, 4, 6).

References: IEEE Std 952-1997 (the Allan-variance terms N, B, K, R), Greenhall's
equivalent degrees of freedom (via allantools) for the 95 % bands; the synthetic logs of
:mod:`carfuse.noise.synth` draw bias instability as true flicker noise (spectral
shaping), not as the Gauss–Markov sum the model uses, so the fits are not circular.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from carfuse.model.sensor_error import SensorError, bias_instability
from carfuse.noise import NonStationaryError, characterise_channel
from carfuse.noise import diagnostics as D
from carfuse.noise.allan import allan_deviation, default_m
from carfuse.noise.composite import fit_allan_variance, innovations
from carfuse.noise.synth import DATASHEET_MEMS, flicker_noise, still_log

T = 0.01  # 100 Hz
N3H = int(3 * 3600 / T)  # 3 hours: 1.08 M samples
#: The synthetic composite sensor: white crosses the flicker floor at 9 s, the random
#: walk crosses it at 300 s; the ramp adds 4 % to the Allan variance at the longest tau
#: (a ramp and a random walk cannot be told apart within 10 % from one 3-hour log).
COMPOSITE = {"N": 0.01, "B": 0.005, "K": 3.3e-4, "R": 1e-6, "quant_step": 0.01}


def _fit(y, quant_step):
    m = default_m(y.size, 10, 0.25)
    ad = allan_deviation(y, T, m)
    fit = fit_allan_variance(ad.tau, ad.adev**2, ad.edf, T, quant_step=quant_step)
    # edf from the fitted model's own slope, as characterise_channel does
    from carfuse.noise.allan import _local_slope, noise_type_from_slope

    alpha = noise_type_from_slope(_local_slope(ad.tau, np.sqrt(fit.model_avar), 1))
    ad = allan_deviation(y, T, m, alpha=alpha)
    fit = fit_allan_variance(ad.tau, ad.adev**2, ad.edf, T, quant_step=quant_step)
    inside95 = (np.sqrt(fit.model_avar) >= ad.lo * (1 - 1e-9)) & (
        np.sqrt(fit.model_avar) <= ad.hi * (1 + 1e-9)
    )
    return fit, ad, inside95


def _composite_seeds(n_seeds: int):
    inside, errs = [], []
    for ss in np.random.SeedSequence(15).spawn(n_seeds):
        y = still_log(N3H, T, np.random.default_rng(ss), offset=0.0037, **COMPOSITE)
        fit, _, in95 = _fit(y, COMPOSITE["quant_step"])
        inside.append(bool(np.all(in95)))
        errs.append({k: fit.terms[k] / COMPOSITE[k] - 1.0 for k in ("N", "B", "K", "R")})
    return np.array(inside), errs


def _check_composite(n_seeds: int):
    inside, errs = _composite_seeds(n_seeds)
    # >= 90 % of seeds with the model inside the 95 % band at every tau: with n seeds the
    # count is binomial; require the floor itself (the observed rate is ~100 %).
    assert inside.mean() >= 0.9, inside
    # Terms: N is read from ~5 decades of tau with huge edf: within 10 % in every seed.
    # B, K: the bias (median error over seeds) within 10 %, tested at the 95 % level: the
    # median of n seeds has standard error 1.2533 s/sqrt(n) (s the seeds' spread). Single
    # seeds scatter by the Allan estimate's own error at the tau that fixes them; no
    # per-seed bound on B and K: the points at tau ~ 10-2700 s that fix them have ~4-300
    # edf each and the flicker, random-walk and ramp terms share them (the spread is
    # printed: pytest -s).
    assert all(abs(e["N"]) < 0.10 for e in errs)
    for k in ("B", "K", "R"):
        v = np.array([e[k] for e in errs])
        q = np.quantile(v, [0.05, 0.5, 0.95])
        print(f"{k}: relative error 5/50/95 % quantiles {q.round(3)} over {v.size} seeds")
        if k == "R":
            continue  # a 3-hour log cannot tell the ramp from the random walk
        se_med = 1.2533 * v.std(ddof=1) / math.sqrt(v.size)
        assert abs(np.median(v)) < 0.10 + 1.96 * se_med, (k, np.median(v), se_med)
    print(f"inside the 95 % band at every tau: {inside.mean():.0%} of {inside.size} seeds")
    return errs


def test_composite_process_fast():
    """10 seeds of the composite process (the 100-seed run is test_composite_process_slow)."""
    _check_composite(10)


@pytest.mark.slow
def test_composite_process_slow():
    """Issue 15 item 6: 100 seeds, 3 h at 100 Hz each."""
    _check_composite(100)


def test_flicker_synthesis_has_the_ieee_level():
    # Allan deviation of flicker noise B: 0.664 B (IEEE 952 C.5). Mid-range tau of one
    # 3 h log: the edf at tau <= 100 s is > 100, so 10 % holds with margin.
    y = flicker_noise(N3H, T, 0.01, np.random.default_rng(3))
    ad = allan_deviation(y, T, [100, 1000, 10_000])
    np.testing.assert_allclose(ad.adev, 0.664 * 0.01, rtol=0.10)


def test_bias_instability_components_are_flat():
    # 3 GM components over 2 decades hold the flat level within 3 % (measured +-2.5 %
    # over 2.4 decades); the sum is a SensorError the filters can use.
    err = SensorError(bias_instability(0.02, 1.0, 100.0, 3))
    tau = np.geomspace(1.0, 100.0, 30)
    r = np.sqrt(err.allan_var(tau, T)) / (0.664 * 0.02)
    assert np.all(np.abs(r - 1.0) < 0.03) and err.n_states == 3


@pytest.mark.parametrize("kind", ["gyro", "accel"])
def test_datasheet_mems_log_is_accepted(kind):
    """A 3 h still log synthesised from a MEMS datasheet: accepted, terms within 15 %."""
    p = {k: v for k, v in DATASHEET_MEMS[kind].items() if k != "unit"}
    n = N3H
    t = np.arange(n) * T
    y = still_log(n, T, np.random.default_rng(2009), offset=0.37 * p.get("quant_step", 0), **p)
    r = characterise_channel(t, y, f"{kind}_x")
    assert r["accepted"], r["messages"]
    terms = r["allan"]["model_terms"]
    assert terms["N"] == pytest.approx(p["N"], rel=0.15)
    assert terms["B"] == pytest.approx(p["B"], rel=0.15)
    assert r["quantisation"]["detected"] == ("quant_step" in p)
    if "quant_step" in p:
        assert r["quantisation"]["step"] == pytest.approx(p["quant_step"], rel=1e-9)
        assert r["sensor_error"]["quant_step"] == pytest.approx(p["quant_step"], rel=1e-9)
    # the artifact's model is the one sensor-error model, filter-ready
    err = SensorError.from_dict(r["sensor_error"])
    d = err.at(T)
    assert d.Phi.shape == (err.n_states, err.n_states) and r["discrete"]["n_states"] == err.n_states


def test_ar1_accepted_only_from_its_tests():
    # White + flicker: the paper's AR(1) may pass the whiteness tests on the short-tau
    # window but misses the bias instability on the Allan curve: never "accepted".
    p = {k: v for k, v in DATASHEET_MEMS["gyro"].items() if k != "unit"}
    n = 400_000
    y = still_log(n, T, np.random.default_rng(5), **p)
    r = characterise_channel(np.arange(n) * T, y, "gyro_z")
    assert r["model"] == "composite"
    assert r["ar1"]["accepted"] is False
    assert not any("(32) accepted" in m for m in r["messages"])


def test_quantisation_detected_and_dominant():
    # A quantiser much coarser than the noise: levels few, step exact, white = step^2/12.
    rng = np.random.default_rng(4)
    y = 0.05 * np.round((0.3 + 0.02 * rng.standard_normal(200_000)) / 0.05)
    q = D.quantisation(y)
    assert q["detected"] and q["step"] == pytest.approx(0.05) and q["n_levels"] < 10
    assert not D.quantisation(rng.standard_normal(10_000))["detected"]


def test_wander_is_not_a_refusal_but_a_step_is():
    # Bias instability + random walk (no refusal), then the same log with a step of
    # 20 x the Allan deviation at tau = 1 s at t = 2000 s: refused, with the time.
    n = 500_000
    t = np.arange(n) * T
    y = still_log(n, T, np.random.default_rng(6), N=0.01, B=0.005, K=3e-4)
    r = characterise_channel(t, y, "gyro_y")
    assert all(c["passed"] for c in r["stationarity"])
    y[200_000:] += 20 * 0.01
    with pytest.raises(NonStationaryError, match=r"step at t = 19\d\d|step at t = 20\d\d") as e:
        characterise_channel(t, y, "gyro_y")
    assert "vehicle" not in str(e.value) and "on_nonstationary='trim'" in str(e.value)
    assert e.value.partial["allan"]["ieee952"]["N"] is not None  # model-free terms kept
    with pytest.raises(NonStationaryError) as e:
        characterise_channel(t, y, "gyro_y", options={"on_nonstationary": "trim", "max_trims": 0})
    assert "set on_nonstationary='trim'" not in str(e.value)


def test_composite_innovations_are_white_under_the_model():
    # Draws of a composite SensorError through its own Kalman filter: unit variance, and
    # Ljung-Box does not reject (level 1 %).
    from carfuse.model.sensor_error import Component

    err = SensorError(
        (Component("gauss_markov", 1 / 20.0, 2 * 1e-4 / 20.0), Component("random_walk", 0.0, 1e-7)),
        1e-4,
        T,
    )
    d = err.simulate(100_000, T, np.random.default_rng(8))
    n = innovations(err, d - d.mean(), T)
    assert abs(n.var() - 1.0) < 4 * math.sqrt(2 / n.size) + 0.01
    assert min(p for _, p in D.ljung_box(n, [10, 50]).values()) > 0.01
    assert stats.normaltest(n).pvalue > 1e-4


def test_ramp_component_round_trip_and_allan():
    # IEEE 952 rate ramp: Allan variance R^2 tau^2 / 2 (exact for a linear drift); the
    # slope spread is a filter state's prior, and the dict form reads back exactly.
    from carfuse.model.sensor_error import Component

    err = SensorError((Component("ramp", slope_std_per_s=1e-3),), 1e-4, T)
    assert SensorError.from_dict(err.to_dict()) == err
    tau = np.array([1.0, 10.0, 100.0])
    np.testing.assert_allclose(err.allan_var(tau, T), 1e-4 * T / tau + 1e-6 * tau**2 / 2)
    d = err.at(T)
    assert d.P0[1, 1] == pytest.approx(1e-6) and np.all(d.Qd == 0.0)
    drift = SensorError((Component("ramp", slope_std_per_s=1e-3),)).simulate(
        1000, T, np.random.default_rng(1)
    )
    assert np.allclose(np.diff(drift, 2), 0.0, atol=1e-15)  # a straight line
