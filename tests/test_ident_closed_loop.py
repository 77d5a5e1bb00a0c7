"""Closed-loop actuator models (carfuse.ident.closed_loop) on synthetic logs with a truth."""

from __future__ import annotations

import doctest

import numpy as np
import pytest

from carfuse.ident import closed_loop as cl
from carfuse.ident.vehicle import fit_percent
from carfuse.model.vehicle import VehicleParams, body_velocity, grip_limited_yaw_rate

P = VehicleParams(a=0.15875, b=0.17145)


def _servo_log(rng, n=3000, dt=0.02, noise=0.02, grip=None, speed=(2.0, 1.0)):
    """A rate-limited first-order servo (gain 0.6, offset 0.02 rad, tau 0.06 s, 2 rad/s,
    delay 0.05 s) driven by random steps, seen through (3) by a gyro with bias 0.01 rad/s
    and white noise ``noise`` rad/s, at a speed ``speed[0] ± speed[1]`` m/s (a sine);
    ``grip = (v_char, a_lat_max)`` turns the car by the friction-limited yaw rate."""
    t = np.arange(n) * dt
    u = np.repeat(rng.uniform(-0.34, 0.34, n // 40 + 1), 40)[:n]
    truth = {"gain": 0.6, "offset_rad": 0.02, "tau_s": 0.06, "rate_limit_rad_s": 2.0,
             "delay_s": 0.05, "gyro_bias": 0.01}  # fmt: skip
    ud = cl._delayed(u, dt, truth["delay_s"])
    g, o = truth["gain"], truth["offset_rad"]
    d = cl._sim_servo(ud, dt, g * ud[0] + o, g, o, truth["tau_s"], truth["rate_limit_rad_s"], 50)
    w1 = (speed[0] + speed[1] * np.sin(0.3 * t)) / P.r
    rate = body_velocity(P, d, w1)[2]
    if grip is not None:
        rate = grip_limited_yaw_rate(rate, P.r * w1, *grip)
        truth.update(v_char_mps=grip[0], a_lat_max=grip[1])
    yaw = rate + truth["gyro_bias"] + noise * rng.standard_normal(n)
    return t, u, w1, yaw, truth


def test_servo_recovered_from_yaw_rate_with_covering_intervals():
    """Reference: the simulated truth. Tolerance: each 95 % interval covers the truth
    and the relative error is below 5 % (gain, lag, rate limit, delay) on 60 s at 50 Hz
    with 0.02 rad/s gyro noise; the held-out yaw-rate fit (another seed) is >= 95 %."""
    t, u, w1, yaw, truth = _servo_log(np.random.default_rng(3))
    m = cl.fit_steering_actuator(t, u, w1, yaw, P, min_speed=0.3, tyre="kinematic")
    for k, v in truth.items():
        e = m["parameters"][k]
        assert e["ci95"][0] <= v <= e["ci95"][1], (k, e, v)
        if k in ("gain", "tau_s", "rate_limit_rad_s", "delay_s"):
            assert e["value"] == pytest.approx(v, rel=0.05), k
    t2, u2, w2, yaw2, _ = _servo_log(np.random.default_rng(4), noise=0.0)
    g, _, pred = cl.predict_yaw_rate(m, t2, u2, w2, P)
    assert fit_percent(np.interp(g, t2, yaw2), pred) > 95.0
    art = cl.actuator_artifact(m, None, sources=["synthetic"])
    assert set(art["steering"]["parameters"]) == set(cl.STEER_PARAMS)


def test_friction_limited_yaw_recovers_servo_and_grip_and_refits_the_surface():
    """Reference: the simulated truth, a car at 3 +- 2 m/s with characteristic speed
    6 m/s and a 5 m/s^2 grip limit (lateral accelerations reach ~2x the limit's
    linear range). Tolerances: servo gain, lag, rate limit, delay and a_lat_max
    within 5 % and inside their 95 % intervals (60 s at 50 Hz, 0.02 rad/s gyro noise);
    the kinematic yaw model on the same log misreads the gain by > 10 % (the reason
    the grip model exists); on a second log on another surface (a_lat_max 3 m/s^2,
    gyro bias -0.02 rad/s) refit_surface finds the new limit within 5 %, the bias within
    5e-3 rad/s, and predicts
    that log's yaw rate with fit >= 95 % (noise-free)."""
    t, u, w1, yaw, truth = _servo_log(np.random.default_rng(5), grip=(6.0, 5.0), speed=(3, 2))
    m = cl.fit_steering_actuator(t, u, w1, yaw, P, min_speed=0.3)
    for k in ("gain", "tau_s", "rate_limit_rad_s", "delay_s", "a_lat_max"):
        e = m["parameters"][k]
        assert e["value"] == pytest.approx(truth[k], rel=0.05), (k, e)
        assert e["ci95"][0] <= truth[k] <= e["ci95"][1], (k, e)
    assert not m["parameters"]["a_lat_max"]["at_bound"]
    kin = cl.fit_steering_actuator(t, u, w1, yaw, P, min_speed=0.3, tyre="kinematic")
    assert abs(kin["parameters"]["gain"]["value"] / truth["gain"] - 1) > 0.10
    t2, u2, w2, yaw2, _ = _servo_log(np.random.default_rng(6), noise=0.0, grip=(6.0, 3.0),
                                     speed=(3, 2))  # fmt: skip
    yaw2 = yaw2 - 0.03  # the second day's gyro bias: 0.01 - 0.03 = -0.02 rad/s
    r = cl.refit_surface(m, t2, u2, w2, yaw2, P, min_speed=0.3)
    assert r["parameters"]["a_lat_max"]["value"] == pytest.approx(3.0, rel=0.05)
    # the kept servo carries log 1's estimation error (its offset maps into a bias of
    # ~v/L x its error): 5e-3 rad/s, a sixth of the bias step, not the refit's own CI
    assert r["parameters"]["gyro_bias"]["value"] == pytest.approx(-0.02, abs=5e-3)
    assert r["parameters"]["gain"] == m["parameters"]["gain"]  # the servo is kept
    g, _, pred = cl.predict_yaw_rate(r, t2, u2, w2, P)
    assert fit_percent(np.interp(g, t2, yaw2), pred) > 95.0
    with pytest.raises(cl.ActuatorIdError, match="tyre"):
        cl.fit_steering_actuator(t, u, w1, yaw, P, tyre="pacejka")


def test_speed_loop_second_order_with_delay():
    """Second-order loop (omega_n 8 rad/s, zeta 0.7, K 0.95, dead time 0.06 s) with
    0.01 m/s speed noise: K within 1 %, omega_n, zeta and delay within 5 % and inside
    their intervals."""
    rng = np.random.default_rng(7)
    dt, n = 0.01, 4000
    u = np.repeat(rng.uniform(0.0, 3.0, n // 150 + 1), 150)[:n]
    ud = cl._delayed(u, dt, 0.06)
    v = cl._sim_speed(ud, dt, 0.0, 0.95, 8.0, 0.7, 2) + 0.01 * rng.standard_normal(n)
    m = cl.fit_speed_loop(np.arange(n) * dt, u, v, order=2)
    p = m["parameters"]
    assert p["K"]["value"] == pytest.approx(0.95, rel=0.01)
    for k, ref in (("omega_n", 8.0), ("zeta", 0.7), ("delay_s", 0.06)):
        assert p[k]["value"] == pytest.approx(ref, rel=0.05), k
        assert p[k]["ci95"][0] <= ref <= p[k]["ci95"][1], k
    assert m["fit_percent"] > 95.0


def test_bad_input_is_refused_naming_the_log():
    with pytest.raises(cl.ActuatorIdError, match="run-3"):
        cl.fit_speed_loop(np.arange(5.0), np.ones(5), np.ones(5), where="run-3")
    with pytest.raises(cl.ActuatorIdError, match="order"):
        cl.fit_speed_loop(np.arange(50.0), np.ones(50), np.ones(50), order=3)


def test_doctests():
    assert doctest.testmod(cl).failed == 0
