"""Output-error refinement of the vehicle identification (carfuse.ident.output_error)."""

from __future__ import annotations

import copy
import warnings

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from carfuse.ident import output_error as oe
from carfuse.ident.vehicle import (
    PreparedLog,
    VehicleIdSettings,
    identify_vehicle,
    prepare_log,
    vehicle_id_metrics,
)
from carfuse.model.vehicle import VehicleParams, accelerations
from carfuse.sim import simulate

P = VehicleParams()
DT = 0.01


def _inputs(n=400):
    t = np.arange(n) * DT
    delta = 0.2 * np.sin(0.9 * t)
    ddelta = 0.18 * np.cos(0.9 * t)
    tau = 0.05 + 0.04 * np.sin(2.1 * t) - 0.03 * (t > 2.0)
    return t, delta, ddelta, tau


def test_drive_kernel_matches_a_tight_ode_solution():
    """simulate_drive (RK4, torque input) against solve_ivp (rtol 1e-11) of (5), (7)
    from carfuse.model.vehicle.accelerations with the same linearly interpolated
    inputs. RK4 at h = 2.5 ms on rates of ~10 1/s: error ~ (hλ)^4 ~ 1e-7 of the
    state; the tolerance 1e-6 rad/s is 1e-7 of the ~10 rad/s reached."""
    t, d, dd, tau = _inputs()
    th = np.array([getattr(P, n) for n in oe.OE_DRIVE])
    geom = np.array([P.r, P.L, P.a, P.b])
    st, sp = np.array([0], np.int64), np.array([t.size], np.int64)
    cur = np.zeros(t.size)
    w0, mp, i0 = np.array([2.0]), np.zeros(5), np.zeros(1)
    y = oe.simulate_drive(th, P.eps_d, geom, tau, d, dd, DT, 4, st, sp, w0, mp, i0, cur)

    def rhs(s, w):
        args = (np.interp(s, t, d), w[0], np.interp(s, t, dd), np.interp(s, t, tau), 0.0)
        return [accelerations(P, *args)[0]]

    ref = solve_ivp(rhs, (0, t[-1]), [2.0], t_eval=t, rtol=1e-11, atol=1e-12, max_step=DT / 4)
    assert np.max(np.abs(y - ref.y[0])) < 1e-6


def test_steer_kernel_with_armature_matches_a_tight_ode_solution():
    """simulate_steer in voltage mode (δ, ω_δ, I_s with (10)) against solve_ivp
    (Radau, rtol 1e-10). The armature pole R/L = 1000 1/s sets the RK4 step; with
    64 substeps (hλ = 0.16) the error is far below the 1e-6 rad tolerance."""
    t, _, _, _ = _inputs()
    u = np.where(t < 1.5, 0.8, -0.5) + 0.2 * np.sin(3 * t)
    w1 = 20 + 5 * np.sin(t)
    mp = np.array([2.0, 2e-3, 0.02, 0.02, 20.0])
    th = np.array([getattr(P, n) for n in oe.OE_STEER])
    st, sp = np.array([0], np.int64), np.array([t.size], np.int64)
    y = oe.simulate_steer(th, P.eps_s, u, w1, DT, 64, st, sp, np.array([0.05]),
                          np.array([0.0]), mp, np.array([0.1]))  # fmt: skip
    R, L, Kb, Km, n = mp

    def rhs(s, x):
        ui, wi = np.interp(s, t, u), np.interp(s, t, w1)
        wdd = accelerations(P, x[0], wi, x[1], 0.0, n * Km * x[2])[1]
        return [x[1], wdd, (ui - R * x[2] - Kb * n * x[1]) / L]

    ref = solve_ivp(rhs, (0, t[-1]), [0.05, 0.0, 0.1], method="Radau", t_eval=t,
                    rtol=1e-10, atol=1e-12, max_step=DT / 4)  # fmt: skip
    assert np.max(np.abs(y - ref.y[0])) < 1e-6


def test_segments_start_at_every_step_and_drop_short_ones():
    st, sp = oe._segments(100, 40, steps=[9, 11, 60])
    # nodes 0, 40, 80 and after the steps 10, 12, 61; [10, 12) is shorter than 5: dropped
    assert st.tolist() == [0, 12, 40, 61, 80]
    assert sp.tolist() == [10, 40, 61, 80, 100]


@pytest.fixture(scope="module")
def short_run(default_config_module):
    """20 s of the config's ident manoeuvre with the config's sensors (seeded)."""
    cfg = default_config_module
    sc = dict(cfg["scenarios"]["ident"], duration_s=20.0)
    truth = VehicleParams.from_dict(cfg["vehicle"])
    sim = simulate(sc, truth, cfg["motors"], cfg["sensors"], cfg["seed"] + 4, "ident")
    return cfg, truth, sim.signals


@pytest.fixture(scope="module")
def default_config_module(repo):
    import yaml

    return yaml.safe_load((repo / "config" / "config.yaml").read_text())


def _noise(cfg):
    from carfuse.sim import sim_sensor_errors

    gm = sim_sensor_errors(cfg["sensors"], DT)["tachometer"].components[0]
    return {
        "noise_std_tachometer": gm.stationary_var**0.5,
        "noise_corr_time_tachometer_s": 1 / gm.beta_per_s,
    }


def test_output_error_on_a_short_run_steering_and_signs(short_run):
    """Steering row on 20 s of the config manoeuvre: J_s, k_c and the friction levels
    within 3 % of the truth (the full 60 s log gave < 1 %, see bench_ident_family.py;
    a third of the data gives ~sqrt(3) larger errors); no positive parameter comes out
    negative on either row; a parameter flagged identified has a finite interval."""
    cfg, truth, signals = short_run
    motors = copy.deepcopy(cfg["motors"])
    traces: list = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = identify_vehicle(
            signals, motors, truth,
            {**_noise(cfg), "output_error": True, "on_unidentifiable": "warn"}, traces=traces,
        )  # fmt: skip
    for n in ("J_s", "k_c", "Fk_s", "Fs_s", "Fv_s"):
        assert res["rho"][n]["estimate"] == pytest.approx(getattr(truth, n), rel=0.03), n
    for n, e in res["rho"].items():
        if n != "c_sa":
            assert e["estimate"] > 0, n
        if e["identified"]:
            assert e["ci95"] is not None and e["ci95"][0] > 0 or n == "c_sa"
    assert res["identifiability"]["method"].startswith("output_error")
    assert "least_squares" in res and set(res["least_squares"]["rho"]) == set(res["rho"])
    (tr,) = traces
    assert tr["fit_percent_delta"] > 95.0 and tr["fit_percent_omega"] > 50.0
    m = vehicle_id_metrics(res, None, truth)
    assert {"vehicle_id.rho_ci95_coverage", "vehicle_id.output_error_fit_percent_delta"} <= set(m)


def _prepared(cfg, signals) -> PreparedLog:
    return prepare_log(signals, cfg["motors"], VehicleIdSettings(), "short")


def test_a_negative_start_never_gives_a_negative_estimate(short_run):
    """Started from an LS-like estimate with J_d and Fv_d negative (what the issue saw
    on a second robot), the drive fit returns positive values with positive intervals."""
    cfg, truth, signals = short_run
    lg = _prepared(cfg, signals)
    th0 = [getattr(truth, n) for n in oe.OE_DRIVE]
    th0[2], th0[6] = -2.3 * truth.J_d, -2.1 * truth.Fv_d
    fit = oe.fit_output_error(
        "drive", [lg], th0, truth.eps_d, {k: getattr(truth, k) for k in "rLab"},
        noise_std=_noise(cfg)["noise_std_tachometer"],
        noise_corr_time_s=_noise(cfg)["noise_corr_time_tachometer_s"], max_nfev=30,
        shape_bounds=VehicleIdSettings().shape_bounds,
    )  # fmt: skip
    assert np.all(fit.estimate > 0)
    finite = np.isfinite(fit.std_error)
    assert np.all(fit.ci95[finite, 0] > 0)


def test_uninformed_direction_has_infinite_variance():
    """A parameter whose Jacobian column is zero gets an infinite, not a zero, variance."""
    rng = np.random.default_rng(0)
    J = np.column_stack([rng.standard_normal(200), np.zeros(200)])
    e = rng.standard_normal(200)
    C, _, _ = oe._profile_cov(J, e, 2, np.zeros(200, int), 5)
    assert np.isfinite(C[0, 0]) and C[0, 0] > 0 and np.isinf(C[1, 1])
