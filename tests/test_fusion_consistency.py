"""Consistency of the fused filters: the discrete AR(1) tachometer model, the NEES
coordinates, and a short Monte-Carlo of the paper scenario (SPEC §7–§9)."""

from __future__ import annotations

import numpy as np
import pytest

from carfuse.fusion.cdkf import (
    discretize_error_model,
    discretize_error_model_sequence,
    run_cdkf,
)
from carfuse.fusion.error_model import A_PATTERN, ITH_C, ITH_O, IW, N_STATES
from carfuse.fusion.errors import FusionConfigError, FusionInputError
from carfuse.fusion.estimators import FusionConfig, build_error_problem, run_estimators
from carfuse.fusion.montecarlo import redraw_sensors, seed_for
from carfuse.fusion.navigation import dead_reckon_odometry, navigate
from carfuse.fusion.noise_model import NoiseModel
from carfuse.model.sensor_error import Component, SensorError
from carfuse.model.vehicle import VehicleParams

T = 0.048
VP = VehicleParams()
# The sensors of config/config.yaml (tuned to the paper's drifts), pinned here.
SENSORS = {
    "accelerometer": {
        "white_std": 0.003,
        "bias_rw_density": 5e-5,
        "bias_init": {"x": 0.0, "y": 0.0},
    },
    "tachometer": {"a": 0.8, "k2": 0.12, "reference_dt_s": 0.048},
    "compass": {"beta_per_s": 1.0, "stationary_std": 0.0065},
    "potentiometer": {"white_std": 0.0},
    "current": {"drive": {"white_std": 0.005}, "steer": {"white_std": 0.002}},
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
# The paper scenario of config/config.yaml, shortened to 10 s (one sawtooth reset at 5 s).
SHORT = {
    "kind": "vehicle",
    "duration_s": 10.0,
    "sample_time_s": T,
    "inputs": {
        "drive_voltage": [{"kind": "sawtooth", "low": 1.0, "high": 4.0, "period_s": 5.0}],
        "steer_voltage": [{"kind": "sine", "amplitude": 0.6, "period_s": 10.0}],
    },
}
FILTERS = ("kf_full", "kf_observable", "rts")
# The paper's run starts at rest at the origin: the start is declared (config.yaml's
# fusion.estimators_config does the same), so these consistency figures are the paper's.
PAPER_START = {
    "initial_state": "declared",
    "initial_pose": (0.0, 0.0, 0.0),
    "initial_velocity": (0.0, 0.0),
}


@pytest.fixture(scope="module")
def short_log():
    from carfuse.sim import simulate

    return simulate(SHORT, VP, MOTORS, SENSORS, seed=20090101, name="paper").signals


@pytest.fixture(scope="module")
def noise():
    return NoiseModel.from_sim_sensors(SENSORS, T)


def _odometry_block_by_quadrature(v, beta, q_w, h, n=20000):
    # Reference for the AR(1)-linear odometry block: integrate (40)–(42) with A frozen at
    # v, for δω₁ linear between d_k and d_{k+1} = a d_k + w, on a fine trapezoid grid
    # (error O((h/n)²) relative, ~1e-9 here). Columns: response to d_k = 1 and to w = 1.
    p, qq, u, ww, c = v[0], v[1], v[2], v[3], v[4]
    a = np.exp(-beta * h)
    s = np.linspace(0.0, h, n + 1)
    out = []
    for dk, w in ((1.0, 0.0), (0.0, 1.0)):
        d = dk + (s / h) * (a * dk + w - dk)
        th = np.concatenate([[0.0], np.cumsum(0.5 * np.diff(s) * (c * d[1:] + c * d[:-1]))])
        xr, yr = p * th + qq * d, u * th + ww * d
        x = np.sum(0.5 * np.diff(s) * (xr[1:] + xr[:-1]))
        y = np.sum(0.5 * np.diff(s) * (yr[1:] + yr[:-1]))
        out.append(np.array([x, y, th[-1], a * dk + w]))
    k2 = q_w / (2 * beta) * (1 - a * a)
    return out[0], out[1], k2


def test_ar1_linear_odometry_block_matches_quadrature():
    rng = np.random.default_rng(5)
    v = rng.normal(size=len(A_PATTERN))
    beta = -np.log(0.8) / T
    v[5] = -beta
    for j in (14, 15, 16):
        v[j] = -abs(v[j])
    q_w = 2 * beta * 0.12 / (1 - 0.64)  # the config's tachometer, q = 2βk²/(1 − a²)
    S = np.diag(np.r_[0, 0, 0, q_w, 0, 0, 1e-6, 1e-6, 2.5e-9, 2.5e-9, 8e-5])
    for h in (T, 0.01):
        F, Q = discretize_error_model(v, S, h, odometry_model="ar1_linear")
        col_d, g, k2 = _odometry_block_by_quadrature(v, beta, q_w, h)
        # tolerance: the reference's own O((h/n)²) error, ≤ 1e-8 of the entries here
        assert np.allclose(F[:4, IW], col_d, rtol=1e-7, atol=1e-12)
        assert np.allclose(Q[:4, :4], k2 * np.outer(g, g), rtol=1e-7, atol=1e-14)
        # the accelerometer/compass block is the continuous model's, unchanged
        Fc, Qc = discretize_error_model(v, S, h)
        assert np.array_equal(F[4:, 4:], Fc[4:, 4:]) and np.array_equal(Q[4:, 4:], Qc[4:, 4:])
        assert np.array_equal(F[:4, :3], Fc[:4, :3])
        # the AR(1) at the samples: F_ωω = a, Q_ωω = k² (the simulator's d_k = a d_{k−1} + k n_k)
        assert F[IW, IW] == pytest.approx(np.exp(-beta * h), rel=1e-15)
        assert Q[IW, IW] == pytest.approx(k2, rel=1e-14)


def test_filter_is_consistent_on_its_own_discrete_model(short_log, noise):
    # Draw the error state from the filter's own F_k, Q_k (ar1_linear) along the paper
    # run and measure it with y = C x + e: the filter must be exactly consistent. δω₁'s
    # filtered error decorrelates within a step, so 30 runs × 200 steps give ~6000
    # nearly independent χ²₁ values: the mean NSE has std ≈ √(2/6000) = 0.018; bound
    # ±0.1 (5.5σ). The real-log NSE of δω₁ is ≈ 0.7 (see FusionConfig.tach_model).
    cfg = FusionConfig(observability=False, estimators=("kf_full",), tach_model="ar1_linear")
    nav = navigate(short_log, VP, (0.0, 0.0, 0.0), (0.0, 0.0), omega_interp="linear")
    pb = build_error_problem(nav, VP, noise, cfg)
    F, Q = discretize_error_model_sequence(
        pb.t, pb.a_values, pb.S, pb.qd_add, True, pb.odometry_model
    )
    rng = np.random.default_rng(7)
    N = pb.t.size
    nse = []
    for _ in range(30):
        x = np.zeros((N, N_STATES))
        w0, V0 = np.linalg.eigh(pb.P0)
        x[0] = V0 @ (np.sqrt(np.clip(w0, 0, None)) * rng.standard_normal(N_STATES))
        for k in range(1, N):
            w, V = np.linalg.eigh(Q[k - 1])
            x[k] = F[k - 1] @ x[k - 1] + V @ (
                np.sqrt(np.clip(w, 0, None)) * rng.standard_normal(11)
            )
        Y = x @ pb.C.T + rng.standard_normal((N, 3)) * np.sqrt(pb.r_diag)
        res = run_cdkf(
            pb.t,
            pb.a_values,
            A_PATTERN,
            pb.S,
            pb.C,
            pb.r_diag,
            Y,
            pb.x0,
            pb.P0,
            qd_add=pb.qd_add,
            odometry_model="ar1_linear",
        )
        e = res.x_filt[:, IW] - x[:, IW]
        nse.append(e[-200:] ** 2 / res.P_filt[-200:, IW, IW])
    assert np.mean(nse) == pytest.approx(1.0, abs=0.1)


def test_exactly_measured_heading_difference_carries_no_nees(short_log, noise):
    # y₃ = θ_o − θ_c is exact (the compass has no white noise): the error of δθ_o − δθ_c
    # is ~1e-5 of its filter variance (measured 2.5e-5), so that direction is left out
    # of the NEES by default; δθ_o + δθ_c stays and is χ²₁-like. Bound 1e-3: 40× the
    # measured value, 1000× below a consistent direction's 1.
    sig = redraw_sensors(short_log, SENSORS, seed_for(3, 0))
    cfg = FusionConfig(observability=False, estimators=("kf_full",))
    _, _, rep = run_estimators(sig, VP, noise, cfg)
    assert "dtheta_c" not in rep["nees_coordinates"]
    kf, dxt = rep["kf"], rep["true_errors"]
    u = np.zeros(N_STATES)
    u[ITH_O], u[ITH_C] = 1.0, -1.0
    e = (kf.x_filt - dxt) @ u
    var = np.einsum("i,kij,j->k", u, kf.P_filt, u)
    assert np.mean(e[20:] ** 2 / var[20:]) < 1e-3
    # with white compass noise y₃ is not exact and the coordinate stays in
    noisy = noise.with_errors(compass=SensorError((Component("gauss_markov", 1.0, 8e-5),), 1e-6, T))
    _, _, rep2 = run_estimators(sig, VP, noisy, cfg)
    assert "dtheta_c" in rep2["nees_coordinates"]


@pytest.fixture(scope="module")
def mc_fractions(short_log, noise):
    cfg = FusionConfig(observability=False, estimators=FILTERS, **PAPER_START)
    old = FusionConfig(
        observability=False,
        estimators=FILTERS,
        **PAPER_START,
        nees_exclude=("dX_o-dX_a", "dY_o-dY_a", "dax", "day"),
    )
    fr = {e: [] for e in FILTERS}
    fr_old = []
    for s in range(20):
        sig = redraw_sensors(short_log, SENSORS, seed_for(20090101, s))
        _, m, _ = run_estimators(sig, VP, noise, cfg)
        for e in FILTERS:
            fr[e].append(m[f"fusion.{e}.nees_in_bounds_fraction"])
        if s < 5:
            _, m, _ = run_estimators(sig, VP, noise, old)
            fr_old.append(m["fusion.kf_full.nees_in_bounds_fraction"])
    return {e: np.asarray(v) for e, v in fr.items()}, np.asarray(fr_old)


def test_nees_in_band_over_20_runs_meets_the_floor(mc_fractions):
    # Project floor: the NEES inside its 95 % χ² band ≥ 90 % of the time, averaged over
    # the runs. With 20 runs the mean has std s/√20 (s: the run-to-run std, measured in
    # the test); the bound is the floor less 3 such std (a 0.13 % false-alarm rate for
    # a filter exactly at the floor). Measured on this 10 s scenario: 0.90 / 0.95 / 0.88
    # (kf_full / kf_observable / rts; bounds 0.86 / 0.87 / 0.85): the start-up transient
    # (the voltage switched on at t = 0+) weighs twice what it does in the 20 s run.
    fr, _ = mc_fractions
    for e, v in fr.items():
        bound = 0.90 - 3.0 * v.std(ddof=1) / np.sqrt(v.size)
        assert v.mean() >= bound, (e, v.mean(), bound)


def test_nees_with_the_exact_heading_direction_counted_is_low(mc_fractions):
    # The previous coordinates (δθ_c in, an always-≈0 direction counted as a dof) put
    # many steps below the band: 0.889 on the 20 s paper run (100 runs), here 0.84 against
    # 0.90 on the same 5 seeds. This checks the exclusion is what moves the fraction.
    fr, fr_old = mc_fractions
    assert fr["kf_full"][:5].mean() > fr_old.mean()


def test_tach_model_options_and_errors(short_log, noise):
    with pytest.raises(FusionConfigError, match="tach_model"):
        FusionConfig(tach_model="spline")
    t = short_log["tachometer"]["t"].to_numpy()
    w = short_log["tachometer"]["value"].to_numpy()
    d = short_log["potentiometer"]["value"].to_numpy()
    with pytest.raises(FusionInputError, match="omega_interp"):
        dead_reckon_odometry(t, w, d, VP, omega_interp="cubic")
    pb = build_error_problem(
        navigate(short_log, VP, (0.0, 0.0, 0.0), (0.0, 0.0)), VP, noise, FusionConfig()
    )
    args = (pb.t, pb.a_values, A_PATTERN, pb.S, pb.C, pb.r_diag, pb.Y, pb.x0, pb.P0)
    with pytest.raises(FusionInputError, match="odometry_model"):
        run_cdkf(*args, odometry_model="held")
    with pytest.raises(FusionInputError, match="closed_form"):
        run_cdkf(*args, odometry_model="ar1_linear", closed_form=False)
    with pytest.raises(FusionInputError, match="fq"):
        run_cdkf(*args, fq=(np.zeros((3, 11, 11)), np.zeros((3, 11, 11))))


def test_ar1_linear_observable_filter_is_the_full_filters_marginal(short_log, noise):
    # With a discrete model the reduced filter propagates with Oᵀ F O, Oᵀ Q O (fq path):
    # still the full filter's marginal on Z₁, equal to rounding (relative 1e-8, as the
    # continuous model's test in test_fusion_estimators.py); the smoother stays finite
    # although P_pred is singular in the first steps (rank-1 Q of the odometry block).
    sig = redraw_sensors(short_log, SENSORS, seed_for(3, 1))
    cfg = FusionConfig(observability=False, estimators=FILTERS, tach_model="ar1_linear")
    est, m, rep = run_estimators(sig, VP, noise, cfg)
    ores, kf = rep["observable_result"], rep["kf"]
    O = ores.T[:, :9]
    ref = kf.x_filt @ O
    scale = np.max(np.abs(ref), axis=0)
    assert np.max(np.abs(ores.z1 - ref) / scale) < 1e-8
    assert np.all(np.isfinite(est["rts"][["x", "y", "theta"]].to_numpy()))
    assert np.isfinite(m["fusion.rts.nees_in_bounds_fraction"])


def test_sawtooth_fall_option():
    from carfuse.sim.inputs import build_profile

    t = np.linspace(0.0, 12.0, 12001)
    base = {"kind": "sawtooth", "low": 1.0, "high": 4.0, "period_s": 5.0}
    p0 = build_profile([base], 12.0)
    # default (fall_s absent or 0): the instantaneous drop, exactly the original formula
    assert np.array_equal(p0(t), 1.0 + 3.0 * np.mod(t, 5.0) / 5.0)
    assert np.array_equal(build_profile([{**base, "fall_s": 0.0}], 12.0)(t), p0(t))
    assert np.allclose(p0.breakpoints, [5.0, 10.0])
    p = build_profile([{**base, "fall_s": 0.25}], 12.0)
    u = p(t)
    # continuous: the largest step on a 1 ms grid is the ramp's 3 V/0.25 s × 1 ms = 0.012 V
    assert np.max(np.abs(np.diff(u))) < 0.0121
    assert u[4750] == pytest.approx(4.0) and u[5000] == pytest.approx(1.0)  # t = 4.75, 5.0
    assert u[4875] == pytest.approx(2.5)  # halfway down the drop
    assert np.allclose(p.breakpoints, [4.75, 5.0, 9.75, 10.0])
    for bad in (-0.1, 5.0, float("nan")):
        with pytest.raises(ValueError, match="fall_s"):
            build_profile([{**base, "fall_s": bad}], 12.0, where="scenarios.paper")
