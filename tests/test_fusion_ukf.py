"""Tests of the direct nonlinear vehicle filters, :mod:`carfuse.fusion.ukf`.

Synthetic scenario (the simulator's sensor defaults, SPEC §6, T = 0.048 s, 20 s): a smooth
wheel rate ω₁(t) = 20 + 3 sin(2πt/8) rad/s (≈ 1 m/s) and steering δ(t) = 0.25 sin(2πt/6 + 0.3)
rad; the pose integrated from (1)–(3) with ``pose_rates`` by DOP853 at rtol 1e-11 (error
~1e-10 m against RK4 at 1 ms); sensors: accelerometer = specific force + random-walk bias
(increment std 1e-3 m/s², initial bias (0.05, −0.03) m/s²) + white 0.02 m/s²;
tachometer = ω₁ + AR(1) error (a = 0.8, k² = 0.0242); compass = θ + Gauss–Markov error
(β = 1/s, std 0.01 rad); potentiometer = δ + white 1e-3 rad.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter
from scipy import stats
from scipy.integrate import solve_ivp

from carfuse.fusion.ukf import (
    STATE_NAMES,
    FilterInputError,
    filter_vehicle,
    parse_noise,
    process_model,
    run_ekf,
    run_ukf,
)
from carfuse.model.vehicle import VehicleParams, pose_rates, specific_force

T = 0.048
DURATION = 20.0
P = VehicleParams()
BIAS0 = (0.05, -0.03)
NOISE = {
    "tachometer": {"a": 0.8, "k2": 0.0242},
    "compass": {"beta_per_s": 1.0, "stationary_std": 0.01},
    "potentiometer": {"white_var": 1e-6},
    "accel_x": {"white_var": 4e-4, "bias_rw_var": 1e-6, "bias0_var": 0.01},
    "accel_y": {"white_var": 4e-4, "bias_rw_var": 1e-6, "bias0_var": 0.01},
}


def _profile(t):
    w = 20 + 3 * np.sin(2 * np.pi * t / 8)
    wdot = 3 * (2 * np.pi / 8) * np.cos(2 * np.pi * t / 8)
    d = 0.25 * np.sin(2 * np.pi * t / 6 + 0.3)
    dd = 0.25 * (2 * np.pi / 6) * np.cos(2 * np.pi * t / 6 + 0.3)
    return w, wdot, d, dd


def make_truth() -> dict:
    """Sample times, true pose (N, 3) and true inputs of the synthetic scenario."""
    ts = np.arange(int(round(DURATION / T)) + 1) * T

    def f(t, s):
        w, _, d, _ = _profile(t)
        return np.array(pose_rates(P, s[2], d, w))

    sol = solve_ivp(f, (0, ts[-1]), np.zeros(3), method="DOP853", rtol=1e-11, atol=1e-12, t_eval=ts)
    w, wdot, d, dd = _profile(ts)
    fx, fy = specific_force(P, d, w, dd, wdot)
    return {"t": ts, "pose": sol.y.T, "w": w, "wdot": wdot, "d": d, "dd": dd, "fx": fx, "fy": fy}


@pytest.fixture(scope="module")
def truth():
    return make_truth()


def _ar1(rng, n, a, k2):
    e = rng.standard_normal(n)
    out = np.empty(n)
    out[0] = e[0] * math.sqrt(k2 / (1 - a * a))  # stationary start
    for i in range(1, n):
        out[i] = a * out[i - 1] + math.sqrt(k2) * e[i]
    return out


def make_sensors(truth, seed=None):
    """Sensor signals; ``seed=None`` gives the noise-free readings (with the constant biases)."""
    ts, n = truth["t"], truth["t"].size
    meas = {
        "tachometer": truth["w"].copy(),
        "compass": truth["pose"][:, 2].copy(),
        "potentiometer": truth["d"].copy(),
        "accel_x": truth["fx"] + BIAS0[0],
        "accel_y": truth["fy"] + BIAS0[1],
    }
    if seed is not None:
        rng = np.random.default_rng(seed)
        ac = math.exp(-T)
        meas["tachometer"] += _ar1(rng, n, 0.8, 0.0242)
        meas["compass"] += _ar1(rng, n, ac, 1e-4 * (1 - ac * ac))
        meas["potentiometer"] += 1e-3 * rng.standard_normal(n)
        for k in ("accel_x", "accel_y"):
            walk = np.concatenate([[0.0], np.cumsum(1e-3 * rng.standard_normal(n - 1))])
            meas[k] += walk + 0.02 * rng.standard_normal(n)
    return {k: pd.DataFrame({"t": ts, "value": v}) for k, v in meas.items()}


def dead_reckoning(sig):
    """Odometry: (1)–(3) with the measured ω₁ and δ, trapezoidal, heading from compass[0]."""
    ts = sig["tachometer"]["t"].to_numpy()
    w = sig["tachometer"]["value"].to_numpy()
    d = sig["potentiometer"]["value"].to_numpy()
    s = np.array([0.0, 0.0, sig["compass"]["value"].iloc[0]])
    out = [s]
    for k in range(1, ts.size):
        h = ts[k] - ts[k - 1]
        f0 = np.array(pose_rates(P, s[2], d[k - 1], w[k - 1]))
        f1 = np.array(pose_rates(P, s[2] + h * f0[2], d[k], w[k]))
        s = s + h / 2 * (f0 + f1)
        out.append(s)
    return np.array(out)


@pytest.fixture(scope="module")
def monte_carlo(truth):
    """20 seeded runs of the UKF and of dead reckoning (about 6 s)."""
    runs = []
    for seed in range(20):
        sig = make_sensors(truth, seed=1000 + seed)
        res = filter_vehicle(sig, P, NOISE)
        runs.append({"res": res, "sig": sig, "dr": dead_reckoning(sig)})
    return runs


# ---------------------------------------------------------------- consistency


def test_ukf_pose_error_consistent_with_its_covariance(truth, monte_carlo):
    """Pose NEES over 20 independent runs at t = 5, 10, 15, 20 s.

    If the filter is consistent, Σ_runs NEES ~ χ²(3·20) at each instant; two-sided
    bounds at 1 − 1e-3 overall (Bonferroni over the 4 instants). Also |error| < 4σ for
    ≥ 99 % of all (run, sample) pairs in x and y (a 4σ excursion has probability 6e-5
    per sample for a Gaussian error).
    """
    M = len(monte_carlo)
    lo, hi = stats.chi2.ppf([1e-3 / 8, 1 - 1e-3 / 8], 3 * M)
    for tk in (5.0, 10.0, 15.0, 20.0):
        k = int(round(tk / T))
        nees = 0.0
        for run in monte_carlo:
            r = run["res"]
            e = r.x[k, :3] - truth["pose"][k]
            nees += e @ np.linalg.solve(r.P[k, :3, :3], e)
        assert lo < nees < hi, (tk, nees / M)
    inside = []
    for run in monte_carlo:
        r = run["res"]
        e = r.x[:, :2] - truth["pose"][:, :2]
        sd = np.sqrt(np.stack([r.P[:, 0, 0], r.P[:, 1, 1]], axis=1))
        inside.append(np.abs(e) < 4 * sd)
    assert np.mean(inside) >= 0.99


def test_ukf_beats_dead_reckoning(truth, monte_carlo):
    """Position RMS over the run: UKF below odometry in ≥ 15 of 20 seeds (if the two were
    equally good, P(≥ 15/20) = 2 %) and on average by at least half (measured ≈ 0.23).
    Heading RMS over all runs: below both odometry's and the raw compass's."""
    u, d, uth, dth, cth = [], [], [], [], []
    for run in monte_carlo:
        e = run["res"].x[:, :3] - truth["pose"]
        ed = run["dr"] - truth["pose"]
        u.append(np.sqrt(np.mean(np.sum(e[:, :2] ** 2, axis=1))))
        d.append(np.sqrt(np.mean(np.sum(ed[:, :2] ** 2, axis=1))))
        uth.append(np.mean(e[:, 2] ** 2))
        dth.append(np.mean(ed[:, 2] ** 2))
        cth.append(np.mean((run["sig"]["compass"]["value"].to_numpy() - truth["pose"][:, 2]) ** 2))
    u, d = np.array(u), np.array(d)
    assert np.sum(u < d) >= 15
    assert u.mean() < 0.5 * d.mean()
    assert np.mean(uth) < min(np.mean(dth), np.mean(cth))


# ---------------------------------------------------------------- noise-free convergence


@pytest.mark.parametrize("method", ["ukf", "ekf"])
def test_noise_free_run_converges(truth, method):
    """Exact readings (constant accelerometer biases only), initial ω₁ off by 1 rad/s and
    biases unknown (prior 0).

    Position/heading tolerance: the error of the filter's own process model fed the *exact*
    ω₁, ω̇₁, δ, ω_δ at every sample (``model_floor``, ≈ 5 mm / 0.8 mrad here): with perfect
    measurements the filter's only error source is that discretisation (inputs extrapolated
    linearly over a step), and the compass can only reduce the heading part of it.
    Wheel rate after 2 s (≈ 9 tachometer-error time constants 1/β = 0.21 s): below
    0.01 rad/s, 1 % of the initial error and 4 % of the tachometer error's std (0.26).
    Biases after 5 s: below 2e-3 m/s², 4 % of the initial 0.05 and 10 % of the per-sample
    white-noise std the filter assumes.
    """
    sig = make_sensors(truth, seed=None)
    nz = parse_noise(NOISE)
    x0 = np.zeros(len(STATE_NAMES))
    x0[2] = sig["compass"]["value"].iloc[0]
    x0[3] = sig["tachometer"]["value"].iloc[0] + 1.0
    x0[5] = sig["potentiometer"]["value"].iloc[0]
    P0 = np.diag(
        [1e-10, 1e-10, 0.01, 4.0, 100.0, 2.5e-3, 1.0, 0.01, 0.01, nz.tach.var, nz.compass.var]
    )
    r = filter_vehicle(sig, P, NOISE, x0=x0, P0=P0, method=method)
    ts = truth["t"]
    # the process model alone, restarted from the exact inputs at every sample
    x = np.zeros(len(STATE_NAMES))
    floor = [np.zeros(3)]
    for k in range(1, ts.size):
        x[3:7] = truth["w"][k - 1], truth["wdot"][k - 1], truth["d"][k - 1], truth["dd"][k - 1]
        x = process_model(x, ts[k] - ts[k - 1], P, nz)
        floor.append(x[:3] - truth["pose"][k])
    model_floor = np.abs(np.array(floor)).max(axis=0)
    e = r.x[:, :3] - truth["pose"]
    assert np.hypot(e[:, 0], e[:, 1]).max() <= np.hypot(model_floor[0], model_floor[1])
    assert np.abs(e[:, 2]).max() <= model_floor[2]
    assert np.abs(r.x[ts > 2, 3] - truth["w"][ts > 2]).max() < 0.01
    assert np.abs(r.x[ts > 5, 7:9] - np.array(BIAS0)).max() < 2e-3


# ---------------------------------------------------------------- determinism, EKF, formats


def test_deterministic_output(truth):
    a = run_ukf(make_sensors(truth, seed=7), P, NOISE)
    b = run_ukf(make_sensors(truth, seed=7), P, NOISE)
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    assert list(a.columns[:8]) == ["t", "x", "y", "theta", "var_x", "var_y", "var_theta", "cov_xy"]
    assert len(a) == truth["t"].size and np.isfinite(a.to_numpy()).all()


def test_ekf_agrees_with_ukf(truth):
    """Same model, mild nonlinearity: the two estimates differ by far less than their
    uncertainty (< 0.25 σ in x, y, θ at every instant; measured ≤ 0.016 σ)."""
    sig = make_sensors(truth, seed=3)
    u = run_ukf(sig, P, NOISE)
    e = run_ekf(sig, P, NOISE)
    for c in ("x", "y", "theta"):
        assert np.all(np.abs(u[c] - e[c]) < 0.25 * np.sqrt(u[f"var_{c}"]))


def test_sensors_on_different_time_bases(truth):
    """Compass at half rate and the accelerometer offset by 10 ms: the filter steps through
    the union of the instants with measurement vectors of varying length."""
    sig = _two_time_bases(truth, 5)
    r = filter_vehicle(sig, P, NOISE)
    assert r.t.size == truth["t"].size + truth["t"].size - 1
    # tachometer + potentiometer (+ compass at even samples), or the two accelerometer axes
    assert set(np.unique(r.n_z)) == {2, 3}
    k = np.searchsorted(r.t, truth["t"])
    e = r.x[k, :2] - truth["pose"][:, :2]
    assert np.all(np.abs(e) < 4 * np.sqrt(np.stack([r.P[k, 0, 0], r.P[k, 1, 1]], axis=1)))


def _two_time_bases(truth, seed):
    """Compass at half rate, the accelerometer offset by 10 ms (its own noise draw)."""
    sig = make_sensors(truth, seed=seed)
    sig["compass"] = sig["compass"].iloc[::2].reset_index(drop=True)
    acc_t = truth["t"][:-1] + 0.010
    rng = np.random.default_rng(seed + 50)
    w, wdot, d, dd = _profile(acc_t)
    for k, f in zip(("accel_x", "accel_y"), specific_force(P, d, w, dd, wdot), strict=True):
        b = BIAS0[k == "accel_y"]
        sig[k] = pd.DataFrame({"t": acc_t, "value": f + b + 0.02 * rng.standard_normal(acc_t.size)})
    return sig


@pytest.mark.parametrize("layout", ["one_time_base", "two_time_bases"])
def test_compiled_ukf_equals_filterpy_step_by_step(truth, layout):
    """The compiled kernel against filterpy's UnscentedKalmanFilter (the reference backend)
    on the same model: at every instant the state differs by < 1e-9 of its own σ, the
    covariance by < 1e-9 σ_i σ_j, the NIS by < 1e-9 of its scale n_z, the update sizes equal.

    The two compute the same floating-point operations up to their order (BLAS sums,
    LAPACK vs explicit Cholesky, P − K S Kᵀ vs P − Pxz Kᵀ), so they differ by round-off
    amplified along the run; measured ≤ 1e-12 here. ``two_time_bases`` exercises
    measurement vectors of 2 and 3 components, the compass wrap and steps of 10 and 38 ms
    (one and two RK4 sub-steps); both runs cross an initial transient of the wheel rate.
    """
    sig = make_sensors(truth, seed=3) if layout == "one_time_base" else _two_time_bases(truth, 5)
    a = filter_vehicle(sig, P, NOISE, backend="compiled")
    b = filter_vehicle(sig, P, NOISE, backend="filterpy")
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.n_z, b.n_z)
    sd = np.sqrt(np.einsum("kii->ki", b.P))
    assert np.max(np.abs(a.x - b.x) / sd) < 1e-9
    assert np.max(np.abs(a.P - b.P) / (sd[:, :, None] * sd[:, None, :])) < 1e-9
    ok = b.n_z > 0
    # NIS ~ χ²(n_z): its scale is n_z (at t = 0 it is ~1e-30, the prior centred on the data)
    assert np.all(np.abs(a.nis[ok] - b.nis[ok]) < 1e-9 * b.n_z[ok])
    assert np.isnan(a.nis[~ok]).all()


def test_compiled_model_pieces_equal_numpy_originals():
    """The kernel's compiled copies of process_noise, process_model and measurement_model
    against the numpy functions on random states (dt = 0.01 s, 0.048 s: one and two RK4
    sub-steps), to 1e-13 relative of each component's scale (round-off of a few terms)."""
    from carfuse.fusion import ukf as u

    nz = parse_noise(NOISE)
    geo, qn = u._kernel_params(P, nz)
    rng = np.random.default_rng(11)
    X = rng.normal(size=(23, 11)) * [1, 1, 3, 20, 5, 0.3, 1, 0.05, 0.05, 0.3, 0.01]
    for dt in (0.01, 0.048):
        Q = np.empty((11, 11))
        u._q_into(Q, dt, qn)
        np.testing.assert_allclose(Q, u.process_noise(dt, nz), rtol=1e-13, atol=0)
        S = X.copy()
        n_sub = max(1, math.ceil(dt / 0.025 - 1e-9))
        pole_t, pole_c = nz.tach.discrete(dt)[0], nz.compass.discrete(dt)[0]
        for i in range(S.shape[0]):
            u._fx_point(S, i, dt, dt / n_sub, n_sub, geo, pole_t, pole_c)
        ref = process_model(X, dt, P, nz)
        np.testing.assert_allclose(S, ref, rtol=0, atol=1e-13 * np.abs(ref).max())
    h = np.empty(5)
    Hk = np.array([(u._hx_point(x, geo, h), h.copy())[1] for x in X])
    ref = u.measurement_model(X, P)
    assert np.max(np.abs(Hk - ref) / np.abs(ref).max(axis=0)) < 1e-13


def test_filterpy_ukf_needs_1d_measurement():
    """filterpy 2.0.0: UKF.update takes z of shape (dim_z,); a column (dim_z, 1) broadcasts
    the residual to (dim_z, dim_z) and corrupts the state shape. ``filter_vehicle`` passes
    1-D vectors; this pins the behaviour it relies on."""

    def make():
        pts = MerweScaledSigmaPoints(2, alpha=1.0, beta=2.0, kappa=0.0)
        f = UnscentedKalmanFilter(2, 2, 0.1, lambda x: x, lambda x, dt: x, pts)
        f.predict()
        return f

    f = make()
    f.update(np.array([0.5, -0.5]))
    assert f.x.shape == (2,)
    # prior P = P0 + Q = 2I against R = I: gain 2/3 (the unscented transform is exact here)
    np.testing.assert_allclose(f.x, [1 / 3, -1 / 3], rtol=1e-12)
    g = make()
    g.update(np.array([[0.5], [-0.5]]))
    # the quirk: no error, a state of the wrong shape (if filterpy ever reshapes z itself
    # this fails, and the 1-D convention in filter_vehicle is merely no longer required)
    assert g.x.shape == (2, 2)


# ---------------------------------------------------------------- bad input


def test_bad_signals_raise_named_errors(truth):
    sig = make_sensors(truth, seed=1)
    with pytest.raises(FilterInputError, match=r"lacks \['compass'\]"):
        run_ukf({k: v for k, v in sig.items() if k != "compass"}, P, NOISE)
    bad = dict(sig)
    bad["tachometer"] = sig["tachometer"].assign(  # NaN is a missing sample; inf is wrong
        value=np.r_[np.inf, sig["tachometer"]["value"][1:]]
    )
    with pytest.raises(FilterInputError, match=r"signals\['tachometer'\]\.value must be finite"):
        run_ukf(bad, P, NOISE)
    bad = dict(sig)
    bad["compass"] = sig["compass"].iloc[::-1]
    with pytest.raises(
        FilterInputError, match=r"signals\['compass'\]\.t must be strictly increasing"
    ):
        run_ukf(bad, P, NOISE)
    bad = dict(sig)
    bad["accel_x"] = sig["accel_x"].rename(columns={"value": "v"})
    with pytest.raises(FilterInputError, match=r"signals\['accel_x'\] must be a DataFrame"):
        run_ukf(bad, P, NOISE)
    with pytest.raises(FilterInputError, match="x0 must be"):
        run_ukf(sig, P, NOISE, x0=np.zeros(9))
    with pytest.raises(FilterInputError, match="P0 must be symmetric positive definite"):
        run_ukf(sig, P, NOISE, P0=-np.eye(11))
    with pytest.raises(FilterInputError, match=r"backend must be .*'ekf'"):
        run_ekf(sig, P, NOISE, backend="compiled")


@pytest.mark.parametrize(
    ("noise", "match"),
    [
        ({**NOISE, "gyro": {}}, r"unknown entr.*'gyro'"),
        ({k: v for k, v in NOISE.items() if k != "tachometer"}, r"no entry 'tachometer'"),
        ({**NOISE, "tachometer": {"a": 1.2, "k2": 0.02}}, r"\['tachometer'\]\['a'\]"),
        ({**NOISE, "tachometer": {"a": 0.8}}, r"\['tachometer'\] needs exactly one of"),
        ({**NOISE, "compass": {"beta_per_s": 1.0, "std": 0.01}}, r"\['compass'\] has unknown key"),
        ({**NOISE, "accel_x": {"bias_rw_var": 1e-6}}, r"\['accel_x'\] needs 'white_var'"),
        ({**NOISE, "accel_y": {"white_var": -1.0}}, r"\['accel_y'\]\['white_var'\] must be finite"),
        ({**NOISE, "model": {"omega1_dot_rw_psd": 0.0}}, r"\['model'\]\['omega1_dot_rw_psd'\]"),
        ({**NOISE, "compass": {"kind": "white", "beta_per_s": 1.0, "k2": 1e-5}}, r"models compass"),
        ({**NOISE, "accel_x": {"white_var": 4e-4, "r_white": 4e-4}}, r"only one of"),
        ({**NOISE, "tachometer": {"a": 0.8, "beta_per_s": 4.6, "k2": 0.02}}, r"only one of"),
    ],
)
def test_bad_noise_raises_named_error(noise, match):
    with pytest.raises(FilterInputError, match=match):
        parse_noise(noise)


def test_noise_forms_agree():
    """(a, k2) at T, (beta, k2) at T and (beta, stationary_std) give the same process."""
    a = parse_noise(NOISE).compass
    ac = math.exp(-T)
    b = parse_noise({**NOISE, "compass": {"a": ac, "k2": 1e-4 * (1 - ac * ac), "T_s": T}}).compass
    c = parse_noise({**NOISE, "compass": {"beta_per_s": 1.0, "k2": 1e-4 * (1 - ac * ac)}}).compass
    for g in (b, c):
        assert g.beta_per_s == pytest.approx(a.beta_per_s, rel=1e-12)
        assert g.var == pytest.approx(a.var, rel=1e-12)
    # aliases of carfuse.fusion.noise_model; extra keys refused unless strict=False
    e = parse_noise(
        {
            **NOISE,
            "compass": {"kind": "gm", "beta_per_s": 1.0, "q_continuous": 2e-4, "r_white": 1e-6},
            "accel_x": {"r_white": 4e-4, "q_continuous": 2e-5, "sample_time_s": 0.01},
        }
    )
    assert e.compass.var == pytest.approx(1e-4) and e.compass_white_var == 1e-6
    assert e.accel_white_var[0] == 4e-4 and e.accel_bias_rw_psd[0] == 2e-5
    extra = {**NOISE, "compass": {**NOISE["compass"], "ljung_box_p": 0.3}}
    with pytest.raises(FilterInputError, match="ljung_box_p"):
        parse_noise(extra)
    assert parse_noise(extra, strict=False).compass == a
    # the simulator's error_truth dictionaries are accepted as they are
    sim_like = {
        "tachometer": {"model": "gauss_markov", "a": 0.8, "k2": 0.0242},
        "compass": {"model": "gauss_markov", "a": ac, "k2": 1e-4 * (1 - ac * ac)},
        "potentiometer": {"model": "white", "a": 0.0, "k2": 1e-6},
        "accel_x": {"model": "random_walk_plus_white", "a": 1.0, "k2": 1e-6, "white_var": 4e-4},
        "accel_y": {"model": "random_walk_plus_white", "a": 1.0, "k2": 1e-6, "white_var": 4e-4},
    }
    d = parse_noise(sim_like, {"compass": T, "accel_x": T, "accel_y": T})
    assert d.compass.var == pytest.approx(1e-4, rel=1e-12)
    assert d.accel_bias_rw_psd == pytest.approx((1e-6 / T, 1e-6 / T), rel=1e-12)
    assert d.pot_white_var == 1e-6
    tach = parse_noise(NOISE).tach
    assert tach.discrete(T)[0] == pytest.approx(0.8, rel=1e-12)
    assert tach.discrete(T)[1] == pytest.approx(0.0242, rel=1e-12)
