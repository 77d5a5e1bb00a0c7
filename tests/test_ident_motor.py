"""Tests of the motor identification (10): carfuse.ident.motor.

References are the exact ZOH simulation of carfuse.model.motor (simulate_bench_zoh,
matrix exponential) and the monic coefficients of tf_coefficients; bench truths are
the simulator defaults of the issue. Every tolerance is justified where it is used.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from carfuse.ident import motor as M
from carfuse.ident.motor import (
    IdentificationError,
    arx_d2c_estimate,
    bench_excitation,
    excitation_order,
    fit_motor,
    fit_motor_from_signals,
    motor_metrics,
    motor_model_from_dict,
    nrmse_fit_percent,
    physical_parameters,
    required_sample_rate_hz,
    residual_analysis,
    simulate_tf_zoh,
    truth_coefficients,
    zoh_discretize,
)
from carfuse.metrics import validate_metrics
from carfuse.model.motor import MotorParams, simulate_bench_zoh

DT = 1e-4  # bench: 10 kHz
N = 20000  # 2 s
DRIVE = MotorParams(R=1.0, L=1.0e-3, K_m=0.01, K_b=0.01, J=1.0e-5, K_f=1.0e-5, gear_ratio=10)
STEER = MotorParams(R=2.0, L=2.0e-3, K_m=0.02, K_b=0.02, J=2.0e-6, K_f=5.0e-6, gear_ratio=20)
BENCH = {"drive": (DRIVE, 2.0, 5e-3), "steer": (STEER, 1.0, 2e-3)}  # params, amplitude V, noise A
HOLDS = (5e-4, 0.2)  # recommended min/max hold [s]


def bench_log(name: str, seed: int, noise: float | None = None, n: int = N):
    p, amp, sd = BENCH[name]
    sd = sd if noise is None else noise
    rng_v, rng_n = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
    v = bench_excitation(rng_v, n, DT, amp, *HOLDS)
    i, w = simulate_bench_zoh(p, v, DT)
    return v, i + sd * rng_n.standard_normal(n), i, w


def rel_err(est: dict, truth: dict) -> float:
    return max(abs(est[k] - truth[k]) / abs(truth[k]) for k in truth)


# --------------------------------------------------------------------------------------
# The exact ZOH model
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["drive", "steer"])
def test_simulation_matches_simulate_bench_zoh_including_initial_state(name):
    p = BENCH[name][0]
    v, _, i_ref, _ = bench_log(name, 1, n=5000)
    i = simulate_tf_zoh(truth_coefficients(p), v, DT)
    # both are exact ZOH discretisations of the same (10); only rounding differs
    assert np.max(np.abs(i - i_ref)) < 1e-12 * np.max(np.abs(i_ref))
    # a motor spinning and carrying current at t = 0: canonical x2 = (K_f/J) I - (K_b/L) w
    I0, w0 = 0.3, 50.0
    i_ref0, _ = simulate_bench_zoh(p, v, DT, x0=np.array([I0, w0]))
    x0 = [I0, p.K_f / p.J * I0 - p.K_b / p.L * w0]
    i0 = simulate_tf_zoh(truth_coefficients(p), v, DT, x0=x0)
    assert np.max(np.abs(i0 - i_ref0)) < 1e-11 * np.max(np.abs(i_ref0))


def test_first_order_structure_is_the_sampled_L_to_0_limit():
    # drive motor with a 1 us electrical time constant, sampled at 1 kHz: the fast mode
    # is gone within a sample (e^-1000) and shifts the slow pole by O(L a0 / R) ~ 1e-5,
    # so the first-order model must reproduce the exact simulation to ~1e-4 of the peak
    p = MotorParams(R=1.0, L=1e-6, K_m=0.01, K_b=0.01, J=1e-5, K_f=1e-5)
    dt = 1e-3
    v = bench_excitation(np.random.default_rng(0), 3000, dt, 2.0, dt, 0.3)
    i_ref, _ = simulate_bench_zoh(p, v, dt)
    i = simulate_tf_zoh(truth_coefficients(p, "first_order"), v, dt, "first_order")
    assert np.max(np.abs(i - i_ref)) < 1e-4 * np.max(np.abs(i_ref))


@pytest.mark.parametrize(
    "structure, theta",
    [
        ("second_order", [1000.0, 1000.0, 1001.0, 11000.0]),  # drive: real poles
        ("second_order", [500.0, 1250.0, 1002.5, 102500.0]),  # steer
        ("second_order", [800.0, -40.0, 300.0, 4.0e5]),  # complex poles, zero in the RHP
        ("first_order", [1.0, 1.0, 11.0]),
        ("first_order", [15.0, 23.0, 4.5]),
    ],
)
def test_d2c_inverts_the_zoh_map(structure, theta):
    num, den = zoh_discretize(theta, DT, structure)
    back = M._d2c(num, den, DT, structure)
    # logm inverts expm exactly for these eigenvalues; rounding is amplified by
    # 1/(1 - z) ~ 1e3 for the slow discrete poles near 1, hence 1e-9 relative
    np.testing.assert_allclose(back, theta, rtol=1e-9)


@pytest.mark.parametrize("structure", ["second_order", "first_order"])
def test_jacobian_is_exact(structure):
    theta = (
        np.array([1000.0, 1000.0, 1001.0, 11000.0])
        if structure == "second_order"
        else (np.array([1.0, 1.0, 11.0]))
    )
    dt = DT if structure == "second_order" else 1e-2
    v = bench_excitation(np.random.default_rng(2), 2000, dt, 2.0, dt, 0.2)
    c = np.array([0.02, -0.01])
    _, Jt, Jc = M._sensitivities(theta, c, v, dt, structure)
    J = np.hstack([Jt, Jc])
    x = np.concatenate([theta, c])

    def sim(x):
        num, den = zoh_discretize(x[: theta.size], dt, structure)
        return M._simulate(num, den, x[theta.size :], v)

    Jfd = np.empty_like(J)
    for j in range(x.size):
        h = 1e-4 * max(abs(x[j]), 1e-3)
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        Jfd[:, j] = (sim(xp) - sim(xm)) / (2 * h)
    # central differences at a 1e-4 relative step: truncation O(h^2) ~ 1e-8, rounding
    # ~ 1e-16/1e-4 times the conditioning (measured <= 3e-8 in all columns); the exact
    # (complex-step + filter) Jacobian must agree to 1e-6 of each column's scale
    scale = np.max(np.abs(J), axis=0)
    assert np.max(np.abs(J - Jfd) / scale) < 1e-6


# --------------------------------------------------------------------------------------
# Accuracy floors
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["drive", "steer"])
def test_noise_free_log_recovers_coefficients(name):
    p = BENCH[name][0]
    truth = truth_coefficients(p)
    v, _, i, _ = bench_log(name, 3, noise=0.0)
    f = fit_motor(v, i, DT, motor=name)
    # floor of the issue: 1e-6 relative (the exact ZOH model reaches ~1e-11)
    assert rel_err(f.coefficients, truth) < 1e-6
    assert f.fit_percent_validation > 99.9999
    # the output-error stage itself converges from a poor start (+-30 %)
    bad = {k: truth[k] * (1.3 if j % 2 else 0.7) for j, k in enumerate(truth)}
    f2 = fit_motor(v, i, DT, motor=name, initial_guess=bad)
    assert f2.optimizer["initial_guess_kind"] == "caller"
    assert rel_err(f2.coefficients, truth) < 1e-6


def test_first_order_noise_free_recovery_and_slow_rate():
    # data generated by the first-order model itself: exact recovery (1e-6 floor)
    theta = {"b1": 1.0, "b0": 1.0, "a0": 11.0}
    dt = 5e-3
    v = bench_excitation(np.random.default_rng(4), 3000, dt, 2.0, dt, 0.5)
    y = simulate_tf_zoh(theta, v, dt, "first_order")
    f = fit_motor(v, y, dt, structure="first_order")
    assert rel_err(f.coefficients, theta) < 1e-6
    # data from the full (10) at 200 Hz, where L/R = 1 ms is unresolvable: (10) is
    # refused, the first-order model matches the L -> 0 coefficients to the size of
    # the neglected electrical dynamics (measured 1.7 %; 3 % allowed)
    y2, _ = simulate_bench_zoh(DRIVE, v, dt)
    with pytest.raises(IdentificationError, match="faster than the sample rate"):
        fit_motor(v, y2, dt)
    f2 = fit_motor(v, y2, dt, structure="first_order")
    assert rel_err(f2.coefficients, truth_coefficients(DRIVE, "first_order")) < 0.03


@pytest.mark.parametrize("name", ["drive", "steer"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_default_noisy_bench_logs_meet_the_floors(name, seed):
    p = BENCH[name][0]
    v, y, _, _ = bench_log(name, seed)
    f = fit_motor(v, y, DT, motor=name, known={"K_m_equals_K_b": True, "J": p.J, "gear_ratio": 10})
    # floors of the issue: every coefficient within 2 %, validation fit >= 95 %
    # (the Cramer-Rao relative standard errors are <= 0.25 %, so 2 % is a wide margin)
    assert rel_err(f.coefficients, truth_coefficients(p)) < 0.02
    assert f.fit_percent_validation >= 95.0
    # the noise level is estimated: sigma_hat / sigma within 3 % (N = 14000 gives a
    # relative standard error of 1/sqrt(2 N) = 0.6 %)
    assert abs(f.model.noise_std / BENCH[name][2] - 1) < 0.03
    assert f.validation_kind == "continuation"
    assert f.optimizer["excitation_order"] == 4
    # K_m from the declared J and K_m = K_b: within 2 % (a 1 % coefficient error -> K_m
    # error of about half that, K_m = sqrt(kappa J))
    assert abs(f.model.K_m / p.K_m - 1) < 0.02


def test_interval_calibration_over_seeds():
    """95 % intervals: coverage and the spread of standardised errors over 24 seeds.

    Under correct calibration the number of covering intervals per coefficient is
    Binomial(24, 0.95) and the z-scores are standard normal. The bounds fail with
    probability <= 1e-3 each: coverage count >= binom.ppf(1e-3); the sample std of 24
    z-scores within 1 +- 3.3/sqrt(2*23) (its standard error is 1/sqrt(2 (n-1))).
    The delta-method standard errors of R and K_m are checked the same way.
    """
    n_seeds = 24
    k_min = int(stats.binom.ppf(1e-3, n_seeds, 0.95))
    z_lo, z_hi = 1 - 3.3 / math.sqrt(2 * (n_seeds - 1)), 1 + 3.3 / math.sqrt(2 * (n_seeds - 1))
    for name in ("drive", "steer"):
        p = BENCH[name][0]
        truth = truth_coefficients(p)
        cover, z, zphys = [], [], []
        for seed in range(100, 100 + n_seeds):
            v, y, _, _ = bench_log(name, seed)
            # one start suffices on bench logs (all starts reach the same optimum)
            f = fit_motor(v, y, DT, n_starts=1, known={"K_m_equals_K_b": True, "J": p.J})
            ci, se = f.ci95, f.standard_errors
            cover.append([ci[k][0] <= truth[k] <= ci[k][1] for k in truth])
            z.append([(f.coefficients[k] - truth[k]) / se[k] for k in truth])
            ph = f.model.physical["parameters"]
            zphys.append([(ph[q]["value"] - getattr(p, q)) / ph[q]["se"] for q in ("R", "K_m")])
        cover, z, zphys = np.array(cover), np.array(z), np.array(zphys)
        assert np.all(cover.sum(axis=0) >= k_min), (name, cover.sum(axis=0), k_min)
        sd = z.std(axis=0, ddof=1)
        assert np.all((sd > z_lo) & (sd < z_hi)), (name, sd)
        sdp = zphys.std(axis=0, ddof=1)
        assert np.all((sdp > z_lo) & (sdp < z_hi)), (name, sdp)


def test_arx_reference_exact_without_noise_and_biased_with_noise():
    v, y, i, _ = bench_log("drive", 5)
    truth = truth_coefficients(DRIVE)
    # noise-free: ARX is exact and logm inverts the ZOH exactly (1e-8 allows the
    # conditioning of the regression at 10 kHz)
    assert rel_err(arx_d2c_estimate(v[:14000], i[:14000], DT), truth) < 1e-8
    # 5 mA of white current noise biases equation error heavily (measured: b0 off by
    # a factor ~100); output error stays within 2 %: the reason the library uses OE
    a = arx_d2c_estimate(v[:14000], y[:14000], DT)
    assert rel_err(a, truth) > 0.5
    assert rel_err(fit_motor(v, y, DT).coefficients, truth) < 0.02


# --------------------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------------------


def test_nan_inf_lengths_and_too_few_samples_are_named():
    v, y, _, _ = bench_log("drive", 0, n=2000)
    bad = y.copy()
    bad[17] = np.nan
    with pytest.raises(IdentificationError, match=r"bench\.mcap.*'drive_current'.*NaN.*sample 17"):
        fit_motor(v, bad, DT, source="bench.mcap", current_field="drive_current")
    bad = v.copy()
    bad[3] = np.inf
    with pytest.raises(IdentificationError, match=r"log\.csv.*'voltage'.*NaN/inf"):
        fit_motor(bad, y, DT, source="log.csv")
    with pytest.raises(IdentificationError, match="differ in length"):
        fit_motor(v, y[:-1], DT)
    with pytest.raises(IdentificationError, match=r"too few samples.*50"):
        fit_motor(v[:50], y[:50], DT)
    with pytest.raises(IdentificationError, match="validation_fraction"):
        fit_motor(v, y, DT, validation_fraction=1.0)
    with pytest.raises(IdentificationError, match="dt must be > 0"):
        fit_motor(v, y, 0.0)
    with pytest.raises(IdentificationError, match="structure must be one of"):
        fit_motor(v, y, DT, structure="third_order")
    with pytest.raises(IdentificationError, match="motor name"):
        fit_motor(v, y, DT, motor="Drive Motor")
    with pytest.raises(IdentificationError, match=r"known\['Kt'\] is not a declarable fact"):
        fit_motor(v, y, DT, known={"Kt": 0.01})
    with pytest.raises(IdentificationError, match=r"known\['J'\] must be a positive"):
        fit_motor(v, y, DT, known={"J": -1.0})


def test_constant_voltage_is_not_persistently_exciting():
    v = np.full(5000, 1.5)
    y, _ = simulate_bench_zoh(DRIVE, v, DT)
    with pytest.raises(
        IdentificationError, match=r"rig-7.*'drive_voltage'.*constant.*persistently"
    ):
        fit_motor(v, y, DT, source="rig-7", voltage_field="drive_voltage")


def test_rank_deficient_jacobian_is_refused(monkeypatch):
    # the condition test itself: with the threshold at 1 every log is refused, and the
    # message names the source and the field (good logs give ~1e2, see the optimiser info)
    v, y, _, _ = bench_log("drive", 0, n=3000)
    assert fit_motor(v, y, DT).optimizer["jacobian_condition"] < 1e4
    monkeypatch.setattr(M, "MAX_JACOBIAN_CONDITION", 1.0)
    with pytest.raises(IdentificationError, match=r"bench\.mcap.*'voltage' is not persistently"):
        fit_motor(v, y, DT, source="bench.mcap")


def test_narrowband_input_is_flagged():
    t = np.arange(N) * DT
    v = 2 * np.sin(2 * np.pi * 5 * t)
    i, _ = simulate_bench_zoh(DRIVE, v, DT)
    f = fit_motor(v, i + 5e-3 * np.random.default_rng(0).standard_normal(N), DT)
    assert f.optimizer["excitation_order"] == 2
    assert any("persistently exciting of order 2" in w for w in f.warnings)
    # the calibration of excitation_order (its docstring): the bench excitation is of
    # full order, a step and a sine are not
    prbs = bench_excitation(np.random.default_rng(1), 14000, DT, 2.0, *HOLDS)
    wc = math.sqrt(11.1 * 990)
    assert excitation_order(prbs, DT, 4, wc) == 4
    assert excitation_order(np.where(t[:14000] > 0.1, 2.0, 0.0), DT, 4, wc) < 4
    assert excitation_order(v[:14000], DT, 4, wc) == 2


def test_sample_rate_too_slow_says_what_rate_is_needed():
    # a 50 Hz log of the drive motor (the voltage held for 20 ms)
    dt = 0.02
    v = bench_excitation(np.random.default_rng(0), 500, dt, 2.0, dt, 0.5)
    y, _ = simulate_bench_zoh(DRIVE, v, dt)
    need = required_sample_rate_hz(1 / 1e-3)
    assert need == pytest.approx(1000 / (2 * math.pi / 10))  # 10 samples per 2 pi tau
    # declared electrical time constant, checked before fitting
    with pytest.raises(
        IdentificationError, match=rf"too slow.*at least {need:.4g} Hz.*first_order"
    ):
        fit_motor(v, y, dt, fastest_time_constant_s=1e-3)
    # from declared L and R
    with pytest.raises(IdentificationError, match="too slow to resolve the electrical pole"):
        fit_motor(v, y, dt, known={"L": 1e-3, "R": 1.0})


# --------------------------------------------------------------------------------------
# Physical parameters
# --------------------------------------------------------------------------------------


def test_physical_parameters_from_declared_facts():
    truth = truth_coefficients(DRIVE)
    # exact coefficients: every derived value equals the truth to rounding (1e-12)
    out = physical_parameters(truth, known={"K_m_equals_K_b": True, "J": DRIVE.J})
    par = out["parameters"]
    for q in ("L", "R", "K_f", "K_m", "K_b"):
        assert par[q]["value"] == pytest.approx(getattr(DRIVE, q), rel=1e-12), q
    assert par["J"]["status"] == "declared"
    assert par["K_m"]["status"].startswith("derived")
    assert out["not_identifiable"] == []
    # R alone fixes no scale: J, K_f, K_m, K_b stay unidentifiable, R is checked
    out = physical_parameters(truth, known={"R": 1.0})
    assert {"J", "K_f", "K_m", "K_b"} <= set(out["not_identifiable"])
    assert "Not identifiable" in out["statement"] and "J" in out["statement"]
    assert out["consistency"][0]["quantity"] == "R"
    assert out["consistency"][0]["identified"] == pytest.approx(1.0, rel=1e-12)
    # K_m declared with K_m = K_b: J = K_m^2 / (K_m K_b / J)
    out = physical_parameters(truth, known={"K_m": 0.01, "K_m_equals_K_b": True})
    assert out["parameters"]["J"]["value"] == pytest.approx(DRIVE.J, rel=1e-12)
    assert out["parameters"]["J"]["status"] == "derived"
    # K_f declared: J = K_f / (K_f/J); without K_m = K_b only the product is known
    out = physical_parameters(truth, known={"K_f": DRIVE.K_f})
    assert out["parameters"]["J"]["value"] == pytest.approx(DRIVE.J, rel=1e-12)
    assert out["parameters"]["KmKb"]["value"] == pytest.approx(1e-4, rel=1e-12)
    assert out["parameters"]["K_m"]["value"] is None
    # first order: L is not identifiable
    out = physical_parameters(truth_coefficients(DRIVE, "first_order"), structure="first_order")
    assert "L" in out["not_identifiable"]
    assert out["parameters"]["R"]["value"] == pytest.approx(1.0, rel=1e-12)
    with pytest.raises(IdentificationError, match="K_m_equals_K_b but K_m"):
        physical_parameters(truth, known={"K_m": 0.01, "K_b": 0.02, "K_m_equals_K_b": True})


# --------------------------------------------------------------------------------------
# Model object: dict, python-control, torque
# --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def drive_fit():
    v, y, _, _ = bench_log("drive", 7)
    return fit_motor(
        v, y, DT, motor="drive", known={"K_m_equals_K_b": True, "J": DRIVE.J, "gear_ratio": 10}
    )


def test_model_dict_round_trip_and_torque(drive_fit, tmp_path):
    from carfuse.artifacts import provenance, read_json_artifact, write_json_artifact

    m = drive_fit.model
    d = m.to_dict()
    text = json.dumps(d, allow_nan=False)  # strict JSON: no numpy types, no NaN
    m2 = motor_model_from_dict(json.loads(text))
    assert m2.coefficients == m.coefficients
    np.testing.assert_array_equal(m2.covariance, m.covariance)
    assert m2.K_m == m.K_m and m2.gear_ratio == 10
    # torque = gear_ratio * K_m * current (drive (7)); K_m within 2 % of 0.01 N m/A
    assert m2.torque(2.0) == pytest.approx(10 * m.K_m * 2.0, rel=1e-15)
    assert m2.torque_per_amp() == pytest.approx(0.1, rel=0.02)
    v = bench_excitation(np.random.default_rng(0), 500, DT, 1.0, *HOLDS)
    np.testing.assert_array_equal(m2.simulate(v, DT), m.simulate(v, DT))
    # through the project's versioned artifacts
    path = tmp_path / "motor_drive.json"
    write_json_artifact(path, "motor_model", d, provenance("motor_id", [], {}))
    back = motor_model_from_dict(read_json_artifact(path, "motor_model")["data"], str(path))
    assert back.coefficients == m.coefficients
    with pytest.raises(IdentificationError, match=r"m\.json.*'format'"):
        motor_model_from_dict({**d, "format": "other"}, "m.json")
    with pytest.raises(IdentificationError, match=r"m\.json.*'covariance'"):
        motor_model_from_dict({**d, "covariance": [[1.0]]}, "m.json")


def test_torque_needs_declared_facts():
    v, y, _, _ = bench_log("drive", 8, n=4000)
    m = fit_motor(v, y, DT).model
    assert m.K_m is None
    with pytest.raises(IdentificationError, match="K_m is not identifiable"):
        m.torque(1.0)
    m = fit_motor(v, y, DT, known={"K_m": 0.01}).model
    with pytest.raises(IdentificationError, match="gear_ratio was not declared"):
        m.torque(1.0)


def test_python_control_export(drive_fit):
    control = pytest.importorskip("control")
    m = drive_fit.model
    tf = m.to_control()
    assert isinstance(tf, control.TransferFunction)
    # the same G(s): DC gain b0/a0 and the response at 100 rad/s, to rounding
    assert control.dcgain(tf) == pytest.approx(m.dc_gain(), rel=1e-12)
    g = complex(np.squeeze(tf(1j * 100.0)))
    assert g == pytest.approx(complex(m.frequency_response(np.array([100.0]))[0]), rel=1e-12)
    np.testing.assert_allclose(np.sort(np.real(tf.poles())), np.sort(np.real(m.poles())), rtol=1e-9)


def test_frequency_response_band_is_seeded_and_brackets_the_estimate(drive_fit):
    m = drive_fit.model
    w = np.geomspace(1, 1e4, 50)
    b1 = m.frequency_response_band(w, n_samples=200, seed=3)
    b2 = m.frequency_response_band(w, n_samples=200, seed=3)
    np.testing.assert_array_equal(b1["mag_lo"], b2["mag_lo"])
    assert np.all(b1["mag_lo"] <= b1["mag"]) and np.all(b1["mag"] <= b1["mag_hi"])
    # relative width ~ 2 x 1.96 x (relative se ~1e-4..1e-3): well below 1 %
    assert np.max((b1["mag_hi"] - b1["mag_lo"]) / b1["mag"]) < 0.01


def test_metrics_are_flat_and_valid(drive_fit):
    met = motor_metrics(drive_fit, truth=DRIVE)
    validate_metrics(met, stage="motor_id")
    assert met["motor_id.drive.fit_percent_validation"] == drive_fit.fit_percent_validation
    assert met["motor_id.drive.coef_max_rel_error"] < 0.02
    assert isinstance(met["motor_id.drive.ci95_covers_truth"], bool)
    assert "motor_id.drive.coef_max_rel_error" not in motor_metrics(drive_fit)


def test_report_is_deterministic_json(drive_fit):
    v, y, _, _ = bench_log("drive", 7)
    again = fit_motor(
        v, y, DT, motor="drive", known={"K_m_equals_K_b": True, "J": DRIVE.J, "gear_ratio": 10}
    )
    a = json.dumps(drive_fit.report(), sort_keys=True, allow_nan=False)
    assert a == json.dumps(again.report(), sort_keys=True, allow_nan=False)


# --------------------------------------------------------------------------------------
# Residual tests and fit %
# --------------------------------------------------------------------------------------


def test_nrmse_fit_percent():
    y = np.array([0.0, 1.0, 2.0, 3.0])
    assert nrmse_fit_percent(y, y) == 100.0
    assert nrmse_fit_percent(y, np.full(4, y.mean())) == pytest.approx(0.0)
    # one error of 0.5 over ||y - mean|| = sqrt(5): 100 (1 - 0.5/sqrt(5))
    assert nrmse_fit_percent(y, y + np.array([0, 0, 0.5, 0])) == pytest.approx(
        100 * (1 - 0.5 / math.sqrt(5))
    )


def test_residual_analysis_bands():
    rng = np.random.default_rng(11)
    n, lags = 6000, 25
    e = rng.standard_normal(n)
    u = bench_excitation(rng, n, DT, 1.0, *HOLDS)
    r = residual_analysis(e, u, lags)
    assert r["acf_band"] == pytest.approx(1.96 / math.sqrt(n), rel=1e-3)
    # white residual independent of the input: outside-band counts binomial(25, 0.05);
    # P(more than 6 of 25) < 1e-3
    assert np.sum(np.abs(r["acf"][1:]) > r["acf_band"]) <= 6
    assert r["ljung_box_p"] > 1e-3
    # AR(1) residual with coefficient 0.5: acf(1) ~ 0.5, Ljung-Box p essentially 0
    ar = np.empty(n)
    ar[0] = e[0]
    for k in range(1, n):
        ar[k] = 0.5 * ar[k - 1] + e[k]
    r2 = residual_analysis(ar, u, lags)
    assert r2["acf"][1] == pytest.approx(0.5, abs=0.05)  # sd of acf(1) ~ 1/sqrt(n) = 0.013
    assert r2["ljung_box_p"] < 1e-10
    # a residual that contains the input: cross-correlation far outside its band
    r3 = residual_analysis(e + 3 * (u - u.mean()), u, lags)
    assert r3["xcorr_fraction_outside"] == 1.0
    # the parameter-aware band is never narrower than the classical one
    S = np.column_stack([u, np.roll(u, 5)])
    r4 = residual_analysis(e, u, lags, 0.95, S, np.eye(2) * 1e-4)
    assert np.all(r4["xcorr_band_with_parameters"] >= r4["xcorr_band"])


def test_validation_log_separate(drive_fit):
    v1, y1, _, _ = bench_log("drive", 20, n=10000)
    v2, y2, _, _ = bench_log("drive", 21, n=6000)
    f = fit_motor(v1, y1, DT, validation=(v2, y2))
    assert f.validation_kind == "separate_log" and f.n_validation == 6000
    assert f.fit_percent_validation >= 95.0
    assert rel_err(f.coefficients, truth_coefficients(DRIVE)) < 0.02


# --------------------------------------------------------------------------------------
# Signal dict wrapper and resampling
# --------------------------------------------------------------------------------------


def _frame(t, x):
    return pd.DataFrame({"t": t, "value": x})


def test_signal_dict_wrapper_matches_arrays_and_checks_uniformity():
    v, y, _, _ = bench_log("steer", 9, n=8000)
    t = np.arange(v.size) * DT
    sig = {"steer_voltage": _frame(t, v), "steer_current": _frame(t, y)}
    f = fit_motor_from_signals(sig, "steer", source="bench_steer.mcap")
    g = fit_motor(v, y, DT, motor="steer")
    # dt from the stamps (median of diff(t)) differs from DT by rounding only; the
    # optimiser's stopping point moves by ~1e-10 relative for such a change
    assert f.coefficients == pytest.approx(g.coefficients, rel=1e-8)
    with pytest.raises(IdentificationError, match=r"bench_steer\.mcap.*'steer_current' is missing"):
        fit_motor_from_signals(
            {"steer_voltage": sig["steer_voltage"]}, "steer", source="bench_steer.mcap"
        )
    jitter = t + np.random.default_rng(0).uniform(0, 0.3 * DT, t.size)
    sig_j = {"steer_voltage": _frame(jitter, v), "steer_current": _frame(jitter, y)}
    with pytest.raises(
        IdentificationError, match=r"'steer_voltage' is not uniformly sampled.*resample_dt"
    ):
        fit_motor_from_signals(sig_j, "steer", source="j.csv")
    # resampled it still fits (linear interpolation of a held voltage smears the edges,
    # so only a loose 10 % agreement is expected here)
    fj = fit_motor_from_signals(sig_j, "steer", source="j.csv", resample_dt=DT)
    assert fj.coefficients["b1"] == pytest.approx(500.0, rel=0.1)
    gap = jitter.copy()
    gap[4000:] += 0.05
    sig_g = {"steer_voltage": _frame(gap, v), "steer_current": _frame(gap, y)}
    with pytest.raises(IdentificationError, match=r"g\.csv 'steer_voltage': gap of 0.05.*split"):
        fit_motor_from_signals(sig_g, "steer", source="g.csv", resample_dt=DT)


# --------------------------------------------------------------------------------------
# Excitation
# --------------------------------------------------------------------------------------


def test_bench_excitation_levels_holds_and_determinism():
    a = bench_excitation(np.random.default_rng(5), N, DT, 2.0, *HOLDS)
    b = bench_excitation(np.random.default_rng(5), N, DT, 2.0, *HOLDS)
    np.testing.assert_array_equal(a, b)
    assert set(np.unique(a)) == {-2.0, 2.0}
    edges = np.flatnonzero(np.diff(a)) + 1
    holds = np.diff(np.concatenate([[0], edges, [a.size]]))
    # every hold but the truncated last one lies in [min, max] samples (rounded)
    assert holds[:-1].min() >= round(HOLDS[0] / DT) and holds[:-1].max() <= round(HOLDS[1] / DT)
    assert np.all(a[edges] == -a[edges - 1])  # the sign alternates at every hold
    with pytest.raises(IdentificationError, match="shorter than one sample"):
        bench_excitation(np.random.default_rng(0), 10, DT, 1.0, DT / 2, 0.1)
    with pytest.raises(IdentificationError, match="max_hold_s"):
        bench_excitation(np.random.default_rng(0), 10, DT, 1.0, 0.01, 0.001)
    with pytest.raises(TypeError, match="Generator"):
        bench_excitation(0, 10, DT, 1.0, 0.01, 0.1)


def test_bench_excitation_power_is_spread_across_the_band():
    """Power per octave between 2/max_hold and 1/(2 min_hold) stays near flat.

    Averaged over 10 seeds of 20 s (so each octave's estimate has a small sampling
    error): every octave within a factor 4 of the median octave, the property that
    makes the excitation informative at both poles (measured range 0.35..2.1).
    """
    from scipy.signal import welch

    P = 0.0
    for s in range(10):
        v = bench_excitation(np.random.default_rng(s), 200000, DT, 1.0, *HOLDS)
        f, p = welch(v, fs=1 / DT, nperseg=2**16)
        P = P + p
    w = 2 * np.pi * f
    lo, hi = 2 / HOLDS[1], 1 / (2 * HOLDS[0])
    edges = lo * 2.0 ** np.arange(int(np.floor(np.log2(hi / lo))))
    po = np.array([P[(w >= e) & (w < 2 * e)].sum() for e in edges])
    po /= np.median(po)
    assert po.min() > 0.25 and po.max() < 4.0, po


def test_excitation_judged_by_the_achieved_uncertainty():
    """Random steps with 3-350 ms holds: "exciting of order 2" by the spectral rule,
    yet every coefficient is determined (issue 16 item 4) -> no warning; the same
    kind of input, short and noisy -> a warning that names the relative standard error."""
    rng = np.random.default_rng(5)
    n, holds = 20000, (0.003, 0.35)
    v = np.repeat(rng.uniform(-2, 2, 400), rng.integers(holds[0] / DT, holds[1] / DT, 400))[:n]
    i, _ = simulate_bench_zoh(DRIVE, v, DT)
    y = i + 5e-3 * rng.standard_normal(v.size)
    f = fit_motor(v, y, DT)
    assert not any("poorly determined" in w for w in f.warnings), f.warnings
    # steps every 40 ms over 0.2 s, measured with 40x the current noise: the same kind of
    # input, but the result is poor -> the warning, naming the achieved uncertainty
    vs = np.repeat([1.0, -1.0, 0.5, -0.5, 1.5], 400)
    i_s, _ = simulate_bench_zoh(DRIVE, vs, DT)
    short = fit_motor(vs, i_s + 0.2 * rng.standard_normal(vs.size), DT)
    assert any("relative standard error" in w for w in short.warnings)
