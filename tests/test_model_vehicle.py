"""Vehicle model (1)–(9): kinematics, energy consistency, the regressor (9)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from carfuse.model.motor import MotorParams
from carfuse.model.vehicle import (
    RHO_NAMES,
    VehicleParams,
    friction,
    kinetic_energy,
    mass_matrix_terms,
    pose_rates,
    regressor,
    turning_radius,
)
from carfuse.sim import build_profile, sample_times, simulate_vehicle

P = VehicleParams()
DRIVE = MotorParams(R=1.0, L=1e-3, K_m=0.01, K_b=0.01, J=1e-5, K_f=1e-5, gear_ratio=10)
STEER = MotorParams(R=2.0, L=2e-3, K_m=0.02, K_b=0.02, J=2e-6, K_f=5e-6, gear_ratio=20)


@pytest.mark.parametrize("delta", [0.05, 0.2, -0.35])
def test_constant_inputs_give_the_predicted_circle(delta):
    """Constant δ, ω₁: the reference point runs on a circle of the predicted radius.

    Reference: the instantaneous centre of rotation lies on the rear-axle line, at
    ρ = L/2 + (a+b)/tan δ from the centre line (the front-left wheel's normal passes
    through it); the reference point is b ahead of the rear axle, so R = √(ρ² + b²).
    This geometric construction is independent of the factors g₁, g₂, h.
    Tolerance 1e-8 m: integration at rtol 1e-12 over two laps.
    """
    omega1 = 20.0

    def rhs(t, s):
        xd, yd, thd = pose_rates(P, s[2], delta, omega1)
        return [xd, yd, thd]

    R_geo = np.hypot(P.L / 2 + (P.a + P.b) / np.tan(delta), P.b)
    assert turning_radius(P, delta) == pytest.approx(R_geo, rel=1e-12)
    period = 2 * np.pi / abs(P.r * omega1 * np.sin(delta) / (P.a + P.b))
    t = np.linspace(0, 2 * period, 400)
    sol = solve_ivp(rhs, (0, t[-1]), [0.0, 0.0, 0.0], t_eval=t, rtol=1e-12, atol=1e-12)
    x, y = sol.y[0], sol.y[1]
    # centre: perpendicular (to the left for δ > 0) to the initial velocity direction
    vx0, vy0, _ = pose_rates(P, 0.0, delta, omega1)
    n = np.array([-vy0, vx0]) / np.hypot(vx0, vy0) * np.sign(delta)
    centre = n * R_geo
    dist = np.hypot(x - centre[0], y - centre[1])
    np.testing.assert_allclose(dist, R_geo, atol=1e-8)


def test_regressor_times_rho_equals_simulated_torques():
    """Y ρ = [τ_d, τ_s] along a simulated run (the simulator and identifier share (9)).

    Tolerance 1e-12 relative to the torque scale: both sides are evaluated from the
    same sampled state, so only rounding separates them.
    """
    t = sample_times(5.0, 0.01)
    vd = build_profile([{"kind": "sawtooth", "low": 0.5, "high": 4.0, "period_s": 2.0}], 5.0)
    vs = build_profile([{"kind": "sine", "amplitude": 0.8, "period_s": 3.0}], 5.0)
    tr = simulate_vehicle(
        P, DRIVE, STEER, vd, vs, t, breakpoints=np.union1d(vd.breakpoints, vs.breakpoints)
    )
    st, de = tr.states, tr.derived
    Y = regressor(
        P, st["delta"], st["omega_delta"], de["omega_delta_dot"], st["omega1"], de["omega1_dot"]
    )
    tau = Y @ P.rho
    scale = np.abs(de["tau_d"]).max()
    np.testing.assert_allclose(tau[:, 0], de["tau_d"], atol=1e-12 * scale, rtol=0)
    np.testing.assert_allclose(
        tau[:, 1], de["tau_s"], atol=1e-12 * np.abs(de["tau_s"]).max(), rtol=0
    )
    assert Y.shape == (t.size, 2, len(RHO_NAMES))


def test_energy_balance_along_a_run():
    """Input power = d(stored energy)/dt + losses, integrated along a simulated run.

    Stored: kinetic ½N₅ω₁² + ½J_sω_δ², spring ½k_cδ², magnetic ½L I² of both motors.
    In: V_d I_d + V_s I_s. Out: R I², friction × velocity, drag c_d|ω₁|³ and the work
    of the self-aligning moment. With K_m = K_b the electromechanical conversion is
    lossless, so the balance closes if and only if N₆ = ½M′ (the Kane derivation).
    Compared as integrals (trapezoid at 1 kHz samples, smooth inputs): the residual
    must be below 1e-4 of the energy that went in (trapezoid error is O(dt²)).
    """
    dur = 6.0
    t = sample_times(dur, 1e-3)
    vd = build_profile([{"kind": "sine", "amplitude": 2.0, "period_s": 3.0, "offset": 2.0}], dur)
    vs = build_profile([{"kind": "sine", "amplitude": 0.8, "period_s": 2.0}], dur)
    tr = simulate_vehicle(P, DRIVE, STEER, vd, vs, t)
    st, de = tr.states, tr.derived
    d, w, wd = st["delta"], st["omega1"], st["omega_delta"]
    Id, Is = st["drive_current"], st["steer_current"]
    E = (
        kinetic_energy(P, d, w, wd)
        + 0.5 * P.k_c * d**2
        + 0.5 * DRIVE.L * Id**2
        + 0.5 * STEER.L * Is**2
    )
    p_in = de["drive_voltage"] * Id + de["steer_voltage"] * Is
    f_d = friction(P.r * w, P.Fk_d, P.Fs_d, P.Fv_d, P.Vs_d, P.alpha_d, P.eps_d)
    f_s = friction(wd, P.Fk_s, P.Fs_s, P.Fv_s, P.Vs_s, P.alpha_s, P.eps_s)
    p_out = (
        DRIVE.R * Id**2
        + STEER.R * Is**2
        + f_d * w
        + f_s * wd
        + P.c_d * np.abs(w) ** 3
        + P.c_sa * np.sin(d) * np.cos(d) * w * np.abs(w) * wd
    )
    w_in = np.trapezoid(p_in, t)
    resid = (E[-1] - E[0]) - np.trapezoid(p_in - p_out, t)
    assert w_in > 1.0  # the run really moves: joules went in
    assert abs(resid) < 1e-4 * w_in


def test_energy_balance_detects_a_wrong_coriolis_term():
    """The energy check has teeth: with N₆ = M′ (the holonomic-Lagrange mistake) it fails."""
    d = np.linspace(-0.4, 0.4, 9)
    n5, n6 = mass_matrix_terms(P, d)
    h = 1e-6
    dM = (mass_matrix_terms(P, d + h)[0] - mass_matrix_terms(P, d - h)[0]) / (2 * h)
    # Reference: central difference of N₅, error O(h²) ~ 1e-12 relative.
    np.testing.assert_allclose(n6, 0.5 * dM, rtol=1e-7, atol=1e-12)
    assert not np.allclose(n6, dM, rtol=1e-3)


def test_params_validation_names_the_field():
    with pytest.raises(ValueError, match="VehicleParams.r"):
        VehicleParams(r=-1.0)
    with pytest.raises(ValueError, match="unknown vehicle parameter"):
        VehicleParams.from_dict({"rr": 1.0})
