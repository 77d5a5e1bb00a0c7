"""Simulator: sample grid, solver accuracy, determinism, sensor error statistics."""

from __future__ import annotations

import numpy as np
import pytest

from carfuse.model.vehicle import VehicleParams
from carfuse.sim import build_profile, sample_times, sim_sensor_errors, simulate, simulate_vehicle
from carfuse.sim.scenarios import _motors


def _paper(cfg):
    return cfg["scenarios"]["paper"]


def test_paper_scenario_has_417_samples_over_20_s(default_config):
    res = simulate(
        _paper(default_config),
        VehicleParams.from_dict(default_config["vehicle"]),
        default_config["motors"],
        default_config["sensors"],
        1,
        "paper",
    )
    assert res.info["n_samples"] == 417  # 0, 0.048, ..., 19.968 s
    for name in ("accel_x", "accel_y", "tachometer", "potentiometer", "compass", "truth_x"):
        assert len(res.signals[name]) == 417
    t = res.signals["compass"]["t"].to_numpy()
    np.testing.assert_allclose(np.diff(t), 0.048, rtol=0, atol=1e-12)


def _integrate_scenario(cfg, name, duration, **kw):
    sc = cfg["scenarios"][name]
    p = VehicleParams.from_dict(cfg["vehicle"])
    drive, steer = _motors(cfg["motors"])
    t = sample_times(duration, sc["sample_time_s"])
    rng = np.random.default_rng(7)
    vd = build_profile(sc["inputs"]["drive_voltage"], duration, rng)
    vs = build_profile(sc["inputs"]["steer_voltage"], duration, rng)
    bps = np.union1d(vd.breakpoints, vs.breakpoints)
    return simulate_vehicle(p, drive, steer, vd, vs, t, breakpoints=bps, **kw)


@pytest.mark.parametrize(("name", "duration"), [("paper", 20.0), ("ident", 15.0)])
def test_compiled_integrator_error_is_far_below_sensor_noise(default_config, name, duration):
    """The default (compiled Dormand–Prince, rtol 1e-9) against LSODA at rtol 1e-10.

    LSODA at 1e-10 is the simulator's former integrator, itself within 1e-6 m of a
    run at 1e-12 (below). The bounds are 1e-3 of the smallest noise that reaches
    each quantity in one sample: accelerometer white 3e-3 m/s² (→ accel 3e-6), the
    drive/steering current sensors 5e-3 / 2e-3 A (→ 2e-6 A), the tachometer error
    (k = √0.12 ≈ 0.35 rad/s; 1e-4 rad/s is below 1e-3 of it); position 1e-6 m and
    heading 1e-7 rad as in the LSODA self-check. ``ident`` has random steps and a
    chirp: many restarts.
    """
    a = _integrate_scenario(default_config, name, duration)
    b = _integrate_scenario(default_config, name, duration, method="lsoda")
    bound = {"x": 1e-6, "y": 1e-6, "theta": 1e-7, "omega1": 1e-4}
    bound |= {"drive_current": 2e-6, "steer_current": 2e-6}
    for k, tol in bound.items():
        assert np.abs(a.states[k] - b.states[k]).max() < tol, k
    for k in ("accel_x", "accel_y"):
        assert np.abs(a.derived[k] - b.derived[k]).max() < 3e-6, k
    assert np.ptp(a.states["x"]) > 1.0  # the run really goes somewhere


def test_solver_error_is_far_below_sensor_noise(default_config):
    """LSODA at rtol 1e-10 (the reference above) against rtol 1e-12: < 1e-6 m.

    The smallest sensor noise that reaches position (accelerometer, 0.02 m/s² per
    sample) moves the dead-reckoned position by millimetres within a second, so 1 µm
    is 'well below' by three orders of magnitude.
    """
    a = _integrate_scenario(default_config, "paper", 20.0, method="lsoda")
    b = _integrate_scenario(default_config, "paper", 20.0, method="lsoda", rtol=1e-12, atol=1e-14)
    for k in ("x", "y"):
        assert np.abs(a.states[k] - b.states[k]).max() < 1e-6
    assert np.abs(a.states["theta"] - b.states["theta"]).max() < 1e-7


def test_unknown_integrator_is_refused(default_config):
    with pytest.raises(ValueError, match="method must be one of"):
        _integrate_scenario(default_config, "paper", 1.0, method="euler")


def test_same_seed_same_data_other_seed_other_noise(default_config):
    cfg = default_config
    p = VehicleParams.from_dict(cfg["vehicle"])
    r1 = simulate(_paper(cfg), p, cfg["motors"], cfg["sensors"], 5, "paper")
    r2 = simulate(_paper(cfg), p, cfg["motors"], cfg["sensors"], 5, "paper")
    r3 = simulate(_paper(cfg), p, cfg["motors"], cfg["sensors"], 6, "paper")
    for k in r1.signals:
        np.testing.assert_array_equal(r1.signals[k].to_numpy(), r2.signals[k].to_numpy())
    assert not np.array_equal(r1.signals["tachometer"]["value"], r3.signals["tachometer"]["value"])
    # the truth does not depend on the noise seed (inputs here are deterministic)
    np.testing.assert_array_equal(r1.signals["truth_x"]["value"], r3.signals["truth_x"]["value"])


def test_tachometer_error_is_the_configured_gauss_markov(default_config):
    """Lag-1 autocorrelation of the tachometer error at rest equals a = 0.8.

    N = 37501 samples (the stationary scenario); the standard error of the lag-1
    sample autocorrelation of an AR(1) is √((1 − a²)/N) ≈ 0.0031; tolerance 4 s.e.
    The stationary variance k²/(1 − a²) is checked to 4 s.e. of a variance estimate
    of a correlated series, √(2(1 + a²)/((1 − a²)N)) relative ≈ 0.0137.
    """
    cfg = default_config
    sc = cfg["scenarios"]["stationary"]
    res = simulate(
        sc, VehicleParams.from_dict(cfg["vehicle"]), cfg["motors"], cfg["sensors"], 11, "stationary"
    )
    d = res.signals["tachometer"]["value"].to_numpy()  # truth is 0 at rest
    n = d.size
    a = cfg["sensors"]["tachometer"]["a"]
    r1 = np.dot(d[1:], d[:-1]) / np.dot(d, d)
    assert abs(r1 - a) < 4 * np.sqrt((1 - a * a) / n)
    var_true = cfg["sensors"]["tachometer"]["k2"] / (1 - a * a)
    rel_se = np.sqrt(2 * (1 + a * a) / ((1 - a * a) * n))
    assert abs(d.var() / var_true - 1) < 4 * rel_se
    assert res.error_truth["tachometer"]["a"] == pytest.approx(a)


def test_gm_conversion_keeps_the_continuous_process():
    """At another sample time the pole is a^(dt/T) and the stationary variance is kept."""
    sensors = {
        "accelerometer": {"white_std": 0.0, "bias_rw_density": 0.0, "bias_init": {"x": 0, "y": 0}},
        "tachometer": {"a": 0.8, "k2": 0.0242, "reference_dt_s": 0.048},
        "compass": {"beta_per_s": 1.0, "stationary_std": 0.01},
    }
    d = sim_sensor_errors(sensors, 0.01)["tachometer"].at(0.01)
    a, k2 = float(d.Phi[0, 0]), float(d.Qd[0, 0])
    assert a == pytest.approx(0.8 ** (0.01 / 0.048), rel=1e-14)
    assert k2 / (1 - a * a) == pytest.approx(0.0242 / (1 - 0.64), rel=1e-12)


def test_bench_scenario(default_config):
    cfg = default_config
    res = simulate(
        cfg["scenarios"]["motor_bench_drive"],
        VehicleParams(),
        cfg["motors"],
        cfg["sensors"],
        3,
        "b",
    )
    assert set(res.signals) >= {"drive_voltage", "drive_current", "truth_motor_speed"}
    assert res.info["n_samples"] == 20001
    v = res.signals["drive_voltage"]["value"].to_numpy()
    assert v.min() < -1.0 and v.max() > 1.0  # both signs: rich excitation


def test_bad_scenario_values_are_named(default_config):
    cfg = default_config
    sc = dict(_paper(cfg), kind="boat")
    with pytest.raises(ValueError, match="scenarios.paper.kind"):
        simulate(sc, VehicleParams(), cfg["motors"], cfg["sensors"], 1, "paper")
    sc = dict(_paper(cfg), inputs={"drive_voltage": [{"kind": "sawtooth", "low": 0}]})
    with pytest.raises(ValueError, match="needs key 'high'"):
        simulate(sc, VehicleParams(), cfg["motors"], cfg["sensors"], 1, "paper")


def test_fast_rhs_equals_the_model_rhs():
    """The scalar fast right-hand side agrees with the one built from carfuse.model.vehicle.

    Two independent codings of (1)–(10); tolerance 1e-12 relative (rounding only).
    """
    from carfuse.model.motor import MotorParams
    from carfuse.sim.vehicle_sim import _make_fast_rhs, vehicle_rhs

    p = VehicleParams()
    dm = MotorParams(R=1.0, L=1e-3, K_m=0.01, K_b=0.01, J=1e-5, K_f=1e-5, gear_ratio=10)
    sm = MotorParams(R=2.0, L=2e-3, K_m=0.02, K_b=0.02, J=2e-6, K_f=5e-6, gear_ratio=20)
    rng = np.random.default_rng(0)
    fast = _make_fast_rhs(p, dm, sm, lambda t: 3.0, lambda t: -0.5)
    for _ in range(50):
        x = rng.normal(size=9) * [1, 1, 2, 0.3, 20, 1, 1, 0.2, 5]
        ref = vehicle_rhs(0.1, x, p, dm, sm, lambda t: 3.0, lambda t: -0.5)
        np.testing.assert_allclose(fast(0.1, x), ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


def test_window_ramp_is_a_soft_start():
    # A window with ramp_s fades the input in linearly: continuous at t = 0 (the
    # paper scenario's soft start), exactly the input after the ramp; 0 keeps the
    # indicator.
    from carfuse.sim.inputs import build_profile

    t = np.linspace(0.0, 2.0, 2001)  # 1 ms grid
    saw = {"kind": "sawtooth", "low": 1.0, "high": 4.0, "period_s": 5.0}
    plain = build_profile([saw], 2.0)(t)
    p = build_profile([saw, {"kind": "window", "start_s": 0.0, "end_s": 1e6, "ramp_s": 0.5}], 2.0)
    u = p(t)
    assert u[0] == 0.0 and u[250] == pytest.approx(0.5 * plain[250])  # halfway up the fade
    np.testing.assert_array_equal(u[500:], plain[500:])
    # continuous: the largest 1 ms step is the fade's ≈ 1.3 V / 0.5 s × 1 ms plus the saw's
    assert np.max(np.abs(np.diff(u))) < 1.3 / 500 + 3.0 / 5000 + 1e-9
    assert np.allclose(p.breakpoints, [0.5])
    hard = build_profile([saw, {"kind": "window", "start_s": 0.0, "end_s": 1e6}], 2.0)(t)
    np.testing.assert_array_equal(hard, plain)
    with pytest.raises(ValueError, match="ramp_s"):
        build_profile([saw, {"kind": "window", "start_s": 0.0, "end_s": 1.0, "ramp_s": 0.6}], 2.0)


def test_sample_and_hold_is_the_profile_at_each_sample_held():
    """input_hold: zoh applies u(t_k) on [t_k, t_{k+1}) and jumps only at samples."""
    from carfuse.sim.scenarios import sample_and_hold

    t = np.arange(5) * 0.1
    u = build_profile([{"kind": "ramp", "start": 0.0, "end": 1.0}], 0.4)
    h = sample_and_hold(u, t)
    s = np.array([0.0, 0.05, 0.0999, 0.1, 0.25, 0.4])
    assert np.allclose(h(s), u(np.array([0.0, 0.0, 0.0, 0.1, 0.2, 0.4])), atol=1e-12)
    assert np.allclose(h.breakpoints, t[1:])


def test_unknown_input_hold_is_named(default_config):
    sc = dict(default_config["scenarios"]["ident"], input_hold="cubic", duration_s=0.5)
    v = VehicleParams.from_dict(default_config["vehicle"])
    with pytest.raises(ValueError, match="scenarios.ident.input_hold"):
        simulate(sc, v, default_config["motors"], default_config["sensors"], 0, "ident")


def test_resimulate_holds_the_logged_voltages_like_the_zoh_scenario(default_config):
    """A zoh-simulated log re-simulated from its own voltages: held, the steering
    angle agrees with the truth to the integrators' tolerance (< 1e-6 rad); linear
    (the continuous-input reading) it does not (> 1e-5 rad over 3 s of steps)."""
    from carfuse.sim.scenarios import resimulate

    cfg = default_config
    sc = dict(cfg["scenarios"]["ident"], duration_s=3.0, input_hold="zoh")
    v = VehicleParams.from_dict(cfg["vehicle"])
    log = simulate(sc, v, cfg["motors"], cfg["sensors"], 0, "ident")
    truth = log.signals["truth_delta"]["value"].to_numpy()
    x0 = {"delta": truth[0], "omega1": log.signals["truth_omega1"]["value"].iloc[0]}
    err = {}
    for hold in ("zoh", "linear"):
        re = resimulate(log.signals, v, cfg["motors"], x0=x0, input_hold=hold)
        err[hold] = np.max(np.abs(re["truth_delta"]["value"].to_numpy() - truth))
    assert err["zoh"] < 1e-6 < 1e-5 < err["linear"]


def test_gyro_scale_error_scales_the_true_rate_only():
    """ω_z,m = (1 + s_g) θ̇ + b + w: with the same seed the noise is the same draw, so two
    gyros differing only in ``scale_error`` differ by exactly s_g·θ̇ (reference: the
    definition; 1e-15 relative: one multiplication)."""
    from carfuse.fusion import synthetic
    from carfuse.sim.sensors import apply_sensor_models

    rng = np.random.default_rng(4)
    n = 300
    truth = {k: rng.normal(size=n) for k in ("accel_x", "accel_y", "omega1", "theta", "delta")}
    truth["yaw_rate"] = rng.normal(0.0, 0.5, n)
    gyro = {"white_std": 1e-3, "bias_rw_density": 1e-4, "bias_init": 0.01}
    base = {**synthetic.SENSORS, "gyro": gyro}
    scaled = {**synthetic.SENSORS, "gyro": {**gyro, "scale_error": 0.02}}
    m0, _ = apply_sensor_models(truth, 0.01, base, 3)
    m1, et = apply_sensor_models(truth, 0.01, scaled, 3)
    np.testing.assert_allclose(
        m1["gyro_z"] - m0["gyro_z"], 0.02 * truth["yaw_rate"], rtol=0, atol=1e-15
    )
    assert et["gyro_z"]["scale_error"] == 0.02
