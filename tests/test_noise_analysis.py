"""Tests of carfuse.noise.analysis: the per-channel pipeline, signals, metrics, errors."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from carfuse.noise import (
    LogTooShortError,
    NoiseError,
    NoiseOptions,
    NonStationaryError,
    characterise_channel,
    characterise_signals,
    whiten,
)
from carfuse.noise import models as M

T = 0.048
N = 37500  # default stationary log: 1800 s at T = 0.048 s
t = np.arange(N) * T

# The simulator's default sensor truth (issue 5); the code does not depend on it.
TACH = M.NoiseModel("gauss_markov", T, a=0.8, k2=0.0242)
COMPASS = M.NoiseModel("gauss_markov", T, a=math.exp(-T), k2=0.01**2 * (1 - math.exp(-2 * T)))
ACCEL = M.NoiseModel("random_walk_plus_white", T, a=1.0, k2=1e-6, r=0.02**2)

METRIC_KEY = re.compile(r"^[a-z][a-z0-9_]*(\.[a-z0-9_]+)+$")


def _sim(model, seed, n=N):
    return M.simulate(model, n, np.random.default_rng(seed))


def test_random_walk_plus_white_is_a_random_walk():
    # Floor: a random-walk bias + white noise is classified as a random walk, a = 1
    # exactly (the AR(1) fit alone would say ~0.95..0.999), with both variances.
    r = characterise_channel(t, 9.81 * 0.01 + _sim(ACCEL, 1), "accel_x")
    assert r["model"] == "random_walk_plus_white"
    assert r["a"] == 1.0 and r["a_se"] is None
    assert r["ar1"]["a"] < 1.0 and not r["ar1"]["accepted"]
    assert r["unit_root"]["class"] == "integrated"
    # Increment variance and white variance within 4 of their standard errors.
    assert abs(r["k2"] - ACCEL.k2) < 4 * r["k2_se"]
    assert abs(r["r_white"] - ACCEL.r) < 4 * r["r_white_se"]
    assert r["beta_per_s"] == 0.0
    assert r["q_continuous"] == pytest.approx(r["k2"] / T)
    assert any("AR(1) rejected: unit root" in m for m in r["messages"])


def test_gauss_markov_tachometer_and_compass():
    # Floor: GM with a = 0.8 -> gauss_markov with a_hat within 4 se (one seed, false
    # failure 6e-5); compass GM (beta = 1/s) likewise; beta of (33).
    for model, ch, seed in ((TACH, "tachometer", 2), (COMPASS, "compass", 3)):
        r = characterise_channel(t, _sim(model, seed) + (1.0 if ch == "compass" else 0), ch)
        assert r["model"] == "gauss_markov", r["messages"]
        se = math.sqrt((1 - model.a**2) / N)
        assert abs(r["a"] - model.a) < 4 * se
        assert r["a_se"] == pytest.approx(se, rel=0.05)
        assert r["k2_ci95"][0] < r["k2"] < r["k2_ci95"][1]
        assert r["beta_paper_per_s"] == pytest.approx((1 - r["a"]) / T)  # (33)
        assert r["beta_per_s"] == pytest.approx(-math.log(r["a"]) / T)  # exact
        assert r["ar1"]["accepted"] and r["whiteness_passed"]
        assert r["unit_root"]["class"] == "stationary"
        assert set(r["ljung_box_p"]) == {"5", "10", "20", "50"}
        assert r["units"]["k2"] == f"({r['unit']})^2"


def test_rejected_ar1_goes_to_next_model():
    # AR(2) data and GM + white data: AR(1) rejected (innovations not white), and the
    # information criterion picks the generating model.
    ar2 = M.NoiseModel("ar2", T, a=0.5, k2=1.0, ar=(0.5, 0.3))
    r = characterise_channel(t, _sim(ar2, 4), "tachometer")
    # AR(2) has no SensorError form: the time-domain choice is reported, and the filter's
    # model is the composite fitted to the Allan variance.
    assert r["model"] == "composite" and r["composite"]["time_domain_model"] == "ar2"
    ar2_fit = next(c for c in r["selection"]["candidates"] if c["model"] == "ar2")
    assert ar2_fit["white"] and ar2_fit["a"] == pytest.approx(0.5, abs=0.03)
    assert any("AR(1) rejected" in m for m in r["messages"]) and not r["ar1"]["accepted"]
    gmw = M.NoiseModel("gauss_markov_plus_white", T, a=0.95, k2=1e-4, r=1e-3)
    r = characterise_channel(t, _sim(gmw, 5), "tachometer")
    assert r["model"] == "gauss_markov_plus_white"
    assert abs(r["r_white"] - gmw.r) < 4 * r["r_white_se"]
    white = M.NoiseModel("white", T, k2=0.01)
    r = characterise_channel(t, _sim(white, 6), "tachometer")
    assert r["model"] == "white" and r["state"] is False
    assert r["r_white"] == pytest.approx(0.01, rel=4 * math.sqrt(2 / N))


def test_signals_and_metrics():
    ss = np.random.SeedSequence(7).spawn(4)
    models = {"accel_x": ACCEL, "accel_y": ACCEL, "tachometer": TACH, "compass": COMPASS}
    signals = {
        ch: pd.DataFrame({"t": t, "value": M.simulate(m, N, np.random.default_rng(s))})
        for (ch, m), s in zip(models.items(), ss, strict=True)
    }
    signals["truth_x"] = pd.DataFrame({"t": t, "value": np.zeros(N)})  # ignored
    # truth in the simulator's error_truth layout (white part as "white_var")
    truth = {ch: {"a": m.a, "k2": m.k2, "model": m.name} for ch, m in models.items()}
    truth["accel_x"]["white_var"] = ACCEL.r
    results, metrics = characterise_signals(signals, truth=truth)
    assert set(results) == set(models)
    for ch in models:
        for key in ("model", "a", "k2", "ljung_box_p", "a_abs_error", "model_correct"):
            assert f"noise.{ch}.{key}" in metrics
        assert metrics[f"noise.{ch}.ljung_box_p"] == min(results[ch]["ljung_box_p"].values())
        assert metrics[f"noise.{ch}.model_correct"] is True
    for k, v in metrics.items():
        assert METRIC_KEY.match(k), k
        assert isinstance(v, (int, float, bool, str)) and not (isinstance(v, str) and len(v) > 40)
    assert metrics["noise.accel_x.a_abs_error"] == 0.0
    assert (
        metrics["noise.accel_x.r_white_rel_error"] < 4 * results["accel_x"]["r_white_se"] / ACCEL.r
    )
    # JSON-ready and deterministic: same inputs, same bytes.
    sig = signals["tachometer"]
    again = characterise_channel(sig["t"].to_numpy(), sig["value"].to_numpy(), "tachometer")
    assert json.dumps(results["tachometer"], sort_keys=True) == json.dumps(again, sort_keys=True)
    with pytest.raises(NoiseError, match=r"\['potentiometer'\] not in the log"):
        characterise_signals(signals, ["potentiometer"])
    with pytest.raises(NoiseError, match="columns 't' and 'value'"):
        characterise_signals({"compass": pd.DataFrame({"time": t})}, ["compass"])


def test_moving_vehicle_step_and_trend_are_refused():
    y = _sim(TACH, 8)
    y[15000:16250] += 5.0  # the wheel turns at 5 rad/s for 60 s
    with pytest.raises(NonStationaryError, match="'tachometer'") as exc:
        characterise_channel(t, y, "tachometer", source="bag.mcap")
    assert "bag.mcap" in str(exc.value) and exc.value.findings
    # trimmed: the longest still part is kept and reported
    r = characterise_channel(t, y, "tachometer", options={"on_nonstationary": "trim"})
    seg = r["segment"]
    assert seg["trimmed"] and seg["start_index"] >= 16250 and seg["stop_index"] == N
    assert r["model"] == "gauss_markov" and r["messages"][0].startswith("trimmed")
    n = whiten(y, r)  # the plots' innovations follow the trimmed segment
    assert n.size == seg["stop_index"] - seg["start_index"] - 1
    # accelerometer: a step of 0.2 m/s^2 (10x the white noise) and vibration bursts
    acc = _sim(ACCEL, 9)
    acc[20000:] += 0.2
    with pytest.raises(NonStationaryError, match="jump/outlier"):
        characterise_channel(t, acc, "accel_x")
    acc = _sim(ACCEL, 10)
    acc[20000:21000] += 0.5 * np.sin(2 * np.pi * 0.5 * t[:1000])
    with pytest.raises(NonStationaryError, match="noise level changes|noise burst"):
        characterise_channel(t, acc, "accel_x")
    # trend on a Gauss-Markov channel (0.3 rad/s over the log): beyond the time-domain
    # model, but a rate ramp (IEEE 952 R) of the composite model explains it, and the
    # ramp's slope spread is of the order of the slope 0.3/1800 rad/s^2 (one log, so a
    # factor-of-3 bound: the longest-tau Allan points have ~4 degrees of freedom)
    r = characterise_channel(t, _sim(TACH, 11) + 0.3 * t / t[-1], "tachometer")
    assert r["model"] == "composite" and not r["ar1"]["accepted"]
    R = r["allan"]["model_terms"]["R"]
    assert 0.3 / t[-1] / 3 < R < 3 * 0.3 / t[-1]


def test_too_short_for_requested_precision():
    # se(a) = 1e-3 at a = 0.8 needs (1 - a^2)/se^2 = 360000 samples; the log has 37500.
    with pytest.raises(LogTooShortError, match="needs about") as exc:
        characterise_channel(t, _sim(TACH, 12), "tachometer", options={"target_a_se": 1e-3})
    # a_hat differs from 0.8 by a few 1e-3: the formula at a_hat is within 3 %.
    assert exc.value.n_required == pytest.approx(360000, rel=0.03)
    assert exc.value.n_samples == N
    r = characterise_channel(t, _sim(TACH, 12), "tachometer", options={"target_a_se": 0.01})
    assert r["a_se"] < 0.01
    with pytest.raises(LogTooShortError, match="min_samples"):
        characterise_channel(t[:100], _sim(TACH, 12)[:100], "tachometer")


def test_input_checks():
    y = _sim(TACH, 13, 1000)
    tt = t[:1000].copy()
    tt[500:] += 0.5  # a gap of half a second
    with pytest.raises(NoiseError, match="not uniformly sampled"):
        characterise_channel(tt, y, "tachometer")
    y2 = y.copy()
    y2[10] = np.inf
    with pytest.raises(NoiseError, match="'value' has 1 non-finite"):
        characterise_channel(t[:1000], y2, "tachometer", source="log.csv")
    with pytest.raises(NoiseError, match="strictly increasing"):
        characterise_channel(t[:1000][::-1], y, "tachometer")
    with pytest.raises(NoiseError, match="unknown option"):
        NoiseOptions.from_mapping({"criterion": "bic", "alhpa_whiteness": 0.1})
    with pytest.raises(NoiseError, match="'criterion'"):
        NoiseOptions(criterion="hqic")


def test_compass_near_pi_is_unwrapped():
    # A heading of pi - 0.003 rad with 0.01 rad noise wraps around +-pi; the analysis
    # must see the unwrapped GM, not jumps of 2 pi.
    y = np.angle(np.exp(1j * (math.pi - 0.003 + _sim(COMPASS, 14))))
    assert np.ptp(y) > 6.0
    r = characterise_channel(t, y, "compass")
    assert r["model"] == "gauss_markov"
    assert abs(abs(r["dc_bias"]) - (math.pi - 0.003)) < 0.01


def test_whiten_reproduces_the_tested_innovations():
    y = _sim(TACH, 15)
    r = characterise_channel(t, y, "tachometer")
    n = whiten(y, r)
    from carfuse.noise.diagnostics import ljung_box

    p = ljung_box(n, [20], model_df=1)[20][1]
    assert p == pytest.approx(r["ljung_box_p"]["20"], rel=1e-9)


@pytest.mark.realdata
def test_real_moving_husky_imu_is_refused():
    # A real IMU log of a driving robot (../shared/data, skipped when absent): the
    # accelerometer is not at rest, so the analysis must refuse it, naming the channel.
    data = Path(__file__).resolve().parents[1].parent / "shared" / "data"
    bag = data / "husky-ros2-mcap" / "test1.mcap"
    if not bag.exists():
        pytest.skip(f"{bag} not present")
    pytest.importorskip("mcap_ros2")
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    ts, ax = [], []
    with open(bag, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, _, _, msg in reader.iter_decoded_messages(topics=["/imu/data"]):
            ts.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
            ax.append(msg.linear_acceleration.x)
    assert len(ts) > 10000  # 11865 messages at 30 Hz
    tt = np.asarray(ts) - ts[0]
    with pytest.raises(NonStationaryError, match="'accel_x'.*not stationary"):
        characterise_channel(tt, np.asarray(ax), "accel_x", source=str(bag))


def test_project_stationary_scenario_end_to_end():
    # The simulator's own stationary scenario (config/config.yaml, its error_truth):
    # every channel gets its true model; a within 4 standard errors (one seed).
    yaml = pytest.importorskip("yaml")
    scen = pytest.importorskip("carfuse.sim.scenarios")
    from carfuse.model.vehicle import VehicleParams

    cfg_path = Path(__file__).resolve().parents[1] / "config" / "config.yaml"
    cfg = yaml.safe_load(cfg_path.read_text())
    sim = scen.simulate(
        cfg["scenarios"]["stationary"],
        VehicleParams.from_dict(cfg["vehicle"]),
        cfg["motors"],
        cfg["sensors"],
        int(cfg["seed"]),
        "stationary",
    )
    results, metrics = characterise_signals(sim.signals, truth=sim.error_truth)
    for ch in ("accel_x", "accel_y", "tachometer", "compass"):
        assert metrics[f"noise.{ch}.model_correct"], (ch, results[ch]["messages"])
        assert metrics.get(f"noise.{ch}.a_error_se", 0.0) < 4.0
        assert metrics[f"noise.{ch}.k2_rel_error"] < 4 * results[ch]["k2_se"] / results[ch]["k2"]
