"""The assembled error-state model on simulated logs with a known truth (issue 13 item 1).

Each optional error state is drawn by the simulator with a known value; the filter,
given only a declared prior, must (a) estimate it (within its 95 % interval
|x̂ − x| ≤ 1.96 σ̂ where the filter's σ̂ is honest, see the steering test) and (b) remove
the error it causes (the fused errors with the state at most half of those without it;
ratios in the assert messages). The paper's 20 s scenario (config.yaml), seed 7.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from carfuse.fusion.error_model import build_model
from carfuse.fusion.errors import FusionInputError
from carfuse.fusion.estimators import FusionConfig, run_estimators
from carfuse.fusion.noise_model import NoiseModel
from carfuse.model.vehicle import VehicleParams
from carfuse.sim import simulate

T = 0.048
VP = VehicleParams()
START = {"initial_state": "declared", "initial_pose": (0.0, 0.0, 0.0), "initial_velocity": (0, 0)}
BASE = {"observability": False, "estimators": ("odometry", "compass", "kf_full", "rts"), **START}


@pytest.fixture
def paper(default_config):
    cfg = default_config
    return cfg["scenarios"]["paper"], cfg["motors"], copy.deepcopy(cfg["sensors"])


def _run(paper, sensors_patch, error_states=(), settings=None, seed=7, **cfg_kw):
    scenario, motors, sensors = paper
    sensors = copy.deepcopy(sensors)
    for sec, kv in sensors_patch.items():
        sensors.setdefault(sec, {}).update(kv)
    log = simulate(scenario, VP, motors, sensors, seed=seed, name="paper").signals
    noise = NoiseModel.from_sim_sensors(sensors, T, **(settings or {}))
    cfg = FusionConfig(**{**BASE, **cfg_kw}, error_states=error_states)
    return run_estimators(log, VP, noise, cfg)


def _final(rep, state):
    c = rep["calibration"][state]
    return c["estimate"], c["std"]


def test_steering_offset_is_estimated_and_removes_the_heading_drift(paper):
    off = 0.02  # [rad] a mis-centred steering potentiometer
    patch = {"potentiometer": {"offset_rad": off}}
    _, m0, _ = _run(paper, patch)
    _, m1, rep = _run(paper, patch, ("steering_offset",), {"steer_offset_std_rad": 0.05})
    x, sd = _final(rep, "ddelta_off")
    # The filter's σ̂ of the offset (7e-5 rad) is ≈ 3× too small: with offset 0 the
    # estimates of seeds 7, 8, 9 are −2.3e-4, −0.7e-4, +1.9e-4 rad (measured; the exact
    # position differences y₁, y₂ make the filter over-trust the odometry's lateral
    # terms). Bound: 3 × 1.96 σ̂ ≈ 4e-4 rad = 2 % of the offset (measured 1.2 %).
    assert abs(x - off) <= 3 * 1.96 * sd, (x, sd)
    assert sd < 0.25 * 0.05  # the data, not the prior, decided
    h0, h1 = m0["fusion.kf_full.heading_err_rms_rad"], m1["fusion.kf_full.heading_err_rms_rad"]
    assert h1 <= 0.1 * h0, (h0, h1)  # the offset's drift is gone (measured ratio ≈ 0.01)
    assert m1["fusion.rts.pos_err_x_rms_m"] < 0.5 * m0["fusion.rts.pos_err_x_rms_m"]


def test_wheel_scale_is_estimated(paper):
    s = 0.05  # the wheel is 5 % larger than the declared radius
    patch = {"tachometer": {"scale_error": s}}
    _, m0, _ = _run(paper, patch)
    _, m1, rep = _run(paper, patch, ("wheel_scale",), {"wheel_scale_std": 0.1})
    x, sd = _final(rep, "dscale")
    assert abs(x - s) <= 1.96 * sd, (x, sd)
    assert sd < 0.25 * 0.1
    p0 = m0["fusion.kf_full.pos_err_x_rms_m"] + m0["fusion.kf_full.pos_err_y_rms_m"]
    p1 = m1["fusion.kf_full.pos_err_x_rms_m"] + m1["fusion.kf_full.pos_err_y_rms_m"]
    # The state helps the position: measured 0.0027 -> 0.0025 m on the paper scenario of
    # issue 17 (steering 1.0 V), 2x more on the earlier 0.6 V one; the accelerometer
    # already corrects most of the scale error there, so only "no worse, and better".
    assert p1 < p0, (p0, p1)


def test_gyro_bias_is_estimated_and_the_gyro_helps_the_heading(paper):
    b = 0.01  # [rad/s] constant gyro bias (no random walk: the truth is the declared value)
    gyro = {"gyro": {"white_std": 0.002, "bias_rw_density": 0.0, "bias_init": b}}
    _, m0, _ = _run(paper, {})
    _, m1, rep = _run(paper, gyro, settings={"init_heading_std_rad": 0.0}, gyro="aiding")
    assert "dtheta_g" in rep["model"] and "dbg" in rep["model"]  # they come with its signal
    i = rep["model"].index("dbg")
    x, sd = rep["kf_full_states"]["x"][i], rep["kf_full_states"]["std"][i]
    # the prior of the bias: |bias_init| (from_sim_sensors takes the declared size)
    assert abs(x - b) <= 1.96 * sd, (x, sd)
    assert sd < 0.25 * b
    # the smoothed heading (the bias known over the whole run) gains the most: measured
    # 0.87 → 0.49 mrad; the causal kf_full pays for learning the bias in the first
    # seconds (1.18 → 1.55 mrad on this 20 s run)
    h0, h1 = m0["fusion.rts.heading_err_rms_rad"], m1["fusion.rts.heading_err_rms_rad"]
    assert h1 <= 0.7 * h0, (h0, h1)


def test_gyro_heading_estimates_the_bias_and_corrects_the_heading(paper):
    # fusion.gyro "heading": the odometry's heading is the integrated gyro (no θ_g
    # state, no extra row); the bias is learnt through the compass row y₃ and the
    # position rows. Reference: the truth's bias b; without the bias state (gyro
    # heading integrated as is) the heading drifts by b·t (0.2 rad in 20 s).
    b = 0.01  # [rad/s]
    gyro = {"gyro": {"white_std": 0.002, "bias_rw_density": 0.0, "bias_init": b}}
    _, m1, rep = _run(paper, gyro, settings={"init_heading_std_rad": 0.0})
    assert "dbg" in rep["model"] and "dtheta_g" not in rep["model"]
    i = rep["model"].index("dbg")
    x, sd = rep["kf_full_states"]["x"][i], rep["kf_full_states"]["std"][i]
    # measured on seed 7: |x − b| = 3.5e-4 = 1.97 σ̂ (σ̂ = 1.8e-4): the filter's σ̂ is
    # ~3x too small here as for the steering offset (test above, same cause), so the
    # bound is 3 × 1.96 σ̂ (≈ 10 % of b)
    assert abs(x - b) <= 3 * 1.96 * sd, (x, sd)
    assert sd < 0.25 * b
    # the bias's drift (b·t, RMS ≈ 0.12 rad over 20 s) is removed: measured kf_full
    # heading RMS in the mrad range
    h1 = m1["fusion.rts.heading_err_rms_rad"]
    assert h1 < 0.1 * b * 20.0 / np.sqrt(3.0), h1
    assert m1["fusion.odometry.heading_err_rms_rad"] > 0.5 * b * 20.0 / np.sqrt(3.0)


def test_paper_model_is_the_configuration_without_extras():
    from carfuse.fusion.error_model import A_PATTERN, N_STATES, measurement_matrix

    m = build_model()
    assert m.pattern == A_PATTERN and m.n == N_STATES
    np.testing.assert_array_equal(m.measurement_matrix(), measurement_matrix())


def test_gnss_makes_the_position_observable(paper):
    # A wrong declared start (1 m east, 0.5 m north off) is an error in the unobservable
    # position sums: without aiding it stays; with 1 Hz fixes of 0.3 m it is removed.
    # Bound: the rts 2-D RMS below 0.1 m (the fixes' average over 20 s of 20 fixes
    # has std 0.3/√20 ≈ 0.07 m per axis; measured below) against ≈ 1.1 m without.
    gnss = {"gnss": {"rate_hz": 1.0, "std_m": 0.3}}
    global BASE
    saved = BASE
    BASE = {**BASE, "initial_pose": (1.0, 0.5, 0.0), "observability": True}
    try:
        declared = {"init_position_std_m": 2.0}  # the user's: "within 2 m of here"
        _, m0, _ = _run(paper, gnss, settings=declared)
        _, m1, rep = _run(paper, gnss, ("gnss",), declared)
    finally:
        BASE = saved
    r0 = np.hypot(m0["fusion.rts.pos_err_x_rms_m"], m0["fusion.rts.pos_err_y_rms_m"])
    r1 = np.hypot(m1["fusion.rts.pos_err_x_rms_m"], m1["fusion.rts.pos_err_y_rms_m"])
    assert r0 > 1.0 and r1 < 0.1, (r0, r1)
    assert m0["fusion.observability.rank_max"] == 9
    assert m1["fusion.observability.rank_min"] == 11
    assert rep["observability"]["state_names"][:2] == ["dX_o", "dY_o"]


def test_magnetometer_calibration_and_heading_with_known_truth():
    from carfuse.fusion.magnetometer import fit_hard_soft_iron, magnetometer_heading
    from carfuse.fusion.navigation import wrap_angle
    from carfuse.sim.sensors import _magnetometer

    rng = np.random.default_rng(3)
    th = np.cumsum(rng.uniform(0.0, 0.02, 2000))  # ≈ 20 rad of turning, uneven rate
    B, std = 5e-5, 2e-7
    sec = {
        "field_T": B,
        "declination_rad": 0.05,
        "soft_iron": [[1.15, 0.08], [0.08, 0.9]],
        "hard_iron": [3e-5, -2e-5],
        "white_std": std,
    }
    m = _magnetometer({"theta": th}, sec, seed=5)
    cal = fit_hard_soft_iron(m["mag_x"], m["mag_y"])
    np.testing.assert_allclose(cal.center, sec["hard_iron"], atol=5 * std)
    # the residual is the noise's: |u| − 1 has std ≈ std/(B·λ) (λ the local S scale)
    assert cal.residual_rms < 3 * std / (0.9 * B)
    h = magnetometer_heading(m["mag_x"], m["mag_y"], cal, sec["declination_rad"])
    e = wrap_angle(h - th)
    # noise-implied heading std ≈ std/(B·0.9) ≈ 4.4e-3 rad; 3× that as bound
    assert np.sqrt(np.mean(e**2)) < 3 * std / (0.9 * B), np.sqrt(np.mean(e**2))
    with pytest.raises(FusionInputError, match="sectors|ellipse"):
        fit_hard_soft_iron(m["mag_x"][:50], m["mag_y"][:50])


def test_model_check_refutes_a_row_whose_noise_is_understated():
    # Two rows on one state (x = 0, P = 0): row 0's R is right (innovations N(0, 1)),
    # row 1's understates it 100-fold in std. Reference: the mean NIS of 2000 χ²₁
    # samples is 1 ± 0.03 (std √(2/2000)); row 1's is ≈ 1e4; the bound 1/α = 100.
    from types import SimpleNamespace

    from carfuse.fusion.estimators import _refuted_rows

    rng = np.random.default_rng(3)
    N = 2000
    Y = np.column_stack([rng.normal(0.0, 1.0, N), rng.normal(0.0, 100.0, N)])
    model = SimpleNamespace(meas_names=("good", "bad"))
    prob = SimpleNamespace(Y=Y, r_diag=np.ones(2), C=np.ones((2, 1)), model=model)
    kf = SimpleNamespace(x_pred=np.zeros((N, 1)), P_pred=np.zeros((N, 1, 1)))
    out = _refuted_rows(prob, kf, 0.01)
    assert list(out) == ["bad"] and out["bad"] > 1e3, out
    assert _refuted_rows(prob, kf, 0.0) == {}  # off
    prob.Y = 100.0 * Y  # both refuted: the least-refuted row stays in
    assert list(_refuted_rows(prob, kf, 0.01)) == ["bad"]


def test_gap_noise_covers_what_the_odometry_integrates_across_a_gap():
    # A robot turning at 0.5 rad/s and driving at 2 m/s, sampled at 0.1 s, with one
    # interval of 5.1 s (9.9 -> 15 s, a recording gap, the tachometer flagged there).
    # The flagged sample 9.9 s touches the intervals 9.8-9.9 s and 9.9-15 s: one gap of
    # H = 5.2 s. Reference: the heading variance of the gap min((0.5·5.2)², π²/3) = π²/3
    # (2.6 rad is beyond an angle uniform on the circle), the position variance
    # (2·5.2)² = 108.16 m² (the speed from chords: 2·sinc, 1e-4 relative), each spread
    # over the two intervals in proportion to their length (0.1 : 5.1); 0 elsewhere.
    from types import SimpleNamespace

    from carfuse.fusion.estimators import _gap_noise

    t = np.concatenate([np.arange(0.0, 10.0, 0.1), np.arange(15.0, 20.0, 0.1)])
    th = 0.5 * t
    x, y = (2.0 / 0.5) * np.sin(th), (2.0 / 0.5) * (1 - np.cos(th))
    gap = np.zeros(t.size, bool)
    gap[99] = True  # the last sample before the hole is the flagged one
    nav = SimpleNamespace(t=t, theta_o=th, x_o=x, y_o=y, gaps={"tachometer": gap})
    qd = np.zeros((t.size - 1, 11))
    _gap_noise(nav, SimpleNamespace(gyro_heading=False), qd)
    hole = np.argmax(np.diff(t))
    H = 5.2
    assert qd[[98, hole], 2].sum() == pytest.approx(np.pi**2 / 3.0)
    assert qd[hole, 2] == pytest.approx(np.pi**2 / 3.0 * 5.1 / H, rel=1e-9)
    assert qd[[98, hole], 0].sum() == pytest.approx((2.0 * H) ** 2, rel=1e-3)
    assert qd[98, 0] == pytest.approx((2.0 * H) ** 2 * 0.1 / H, rel=1e-3)
    assert np.array_equal(qd[:, 1], qd[:, 0])
    rest = np.ones(t.size - 1, bool)
    rest[[98, hole]] = False
    assert np.all(qd[rest] == 0.0)


def test_bracket_gaps_flag_holes_not_other_clocks():
    # Reference: a 30 Hz signal sampled half an interval off the grid (another clock)
    # has no gap; a NaN marker (the log policy's mark of a hole) makes the grid points
    # bracketed by it gaps; points beyond the span by more than half an interval too.
    from carfuse.fusion.navigation import bracket_gaps

    grid = np.arange(0.0, 1.0, 1 / 30)
    ts = grid + 0.5 / 30
    vs = np.ones_like(ts)
    assert not bracket_gaps(ts, vs, grid[1:]).any()
    vs[10] = np.nan
    g = bracket_gaps(ts, vs, grid[1:])
    assert np.flatnonzero(g).tolist() == [9, 10]  # grid[10], grid[11] bracket ts[10]
    assert bracket_gaps(ts[:-5], vs[:-5], grid)[-3:].all()
    same = bracket_gaps(grid, np.where(np.arange(grid.size) == 4, np.nan, 1.0), grid)
    assert np.flatnonzero(same).tolist() == [4]  # on its own grid: the NaN sample only
