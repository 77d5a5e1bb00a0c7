"""Output-error refinement of the vehicle identification (carfuse.ident.output_error)."""

from __future__ import annotations

import copy
import warnings

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from carfuse.ident import output_error as oe
from carfuse.ident.vehicle import (
    RHO_NAMES,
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


def test_drive_dense_omega1_between_samples_matches_a_tight_ode_solution():
    """The drive kernel's dense ω₁ (values and rates at its RK4 substep points, the
    steering's ω₁ input) interpolated by cubic Hermite at mid-sample against solve_ivp
    (rtol 1e-11, dense output) of the same model: within 1e-6 rad/s, the RK4 error
    bound of the test above (measured 9e-8; the Hermite error h⁴|ω⁗|/384 at h =
    2.5 ms is far smaller). The chord between samples misses by 2.4e-3 rad/s here
    (bound 1e-4): the test can tell the two apart. The samples themselves equal the
    kernel's output exactly."""
    t, d, dd, tau = _inputs()
    th = np.array([getattr(P, n) for n in oe.OE_DRIVE])
    geom = np.array([P.r, P.L, P.a, P.b])
    st, sp = np.array([0], np.int64), np.array([t.size], np.int64)
    cur, q = np.zeros(t.size), np.full((t.size, 5, 2), np.nan)
    w0, mp, i0 = np.array([2.0]), np.zeros(5), np.zeros(1)
    y = oe.simulate_drive(th, P.eps_d, geom, tau, d, dd, DT, 4, st, sp, w0, mp, i0, cur, 1.0, q)
    assert np.array_equal(q[:-1, 0, 0], y[:-1]) and np.array_equal(q[:-1, 4, 0], y[1:])

    def rhs(s, w):
        args = (np.interp(s, t, d), w[0], np.interp(s, t, dd), np.interp(s, t, tau), 0.0)
        return [accelerations(P, *args)[0]]

    ref = solve_ivp(rhs, (0, t[-1]), [2.0], dense_output=True, rtol=1e-11, atol=1e-12,
                    max_step=DT / 4)  # fmt: skip
    k = np.arange(t.size - 1)
    mid = np.array([oe._hermite(q, int(i), 0.5, DT) for i in k])
    true = ref.sol(t[k] + DT / 2)[0]
    assert np.max(np.abs(mid - true)) < 1e-6
    assert np.max(np.abs(0.5 * (y[:-1] + y[1:]) - true)) > 1e-4


def test_omega1_linear_is_the_chord():
    """omega1_linear + _hermite reproduce np.interp between samples (to rounding)."""
    w = np.array([1.0, 3.0, 2.0, -1.0])
    q = oe.omega1_linear(w, 0.1)
    got = [oe._hermite(q, k, f, 0.1) for k in range(3) for f in (0.0, 0.3, 1.0)]
    ref = [np.interp(k + f, np.arange(4), w) for k in range(3) for f in (0.0, 0.3, 1.0)]
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)


def _steer_case():
    """A steering log in voltage mode: times, voltage, wheel rate, motor (R, L, K_b,
    K_m, n), the default robot's steering parameters, one segment."""
    t, _, _, _ = _inputs()
    u = np.where(t < 1.5, 0.8, -0.5) + 0.2 * np.sin(3 * t)
    w1 = 20 + 5 * np.sin(t)
    mp = np.array([2.0, 2e-3, 0.02, 0.02, 20.0])
    th = np.array([getattr(P, n) for n in oe.OE_STEER])
    return t, u, w1, mp, th, np.array([0], np.int64), np.array([t.size], np.int64)


def test_steer_kernel_with_armature_matches_a_tight_ode_solution():
    """simulate_steer in voltage mode (δ, ω_δ, I_s with (10)) against solve_ivp
    (Radau, rtol 1e-10). The armature pole R/L = 1000 1/s sets the RK4 step; with
    64 substeps (hλ = 0.16) the error is far below the 1e-6 rad tolerance."""
    t, u, w1, mp, th, st, sp = _steer_case()
    q1 = oe.omega1_linear(w1, DT)
    y = oe.simulate_steer(th, P.eps_s, u, q1, DT, 64, st, sp, np.array([0.05]),
                          np.array([0.0]), mp, np.array([0.1]))  # fmt: skip
    R, L, Kb, Km, n = mp

    def rhs(s, x):
        ui, wi = np.interp(s, t, u), np.interp(s, t, w1)
        wdd = accelerations(P, x[0], wi, x[1], 0.0, n * Km * x[2])[1]
        return [x[1], wdd, (ui - R * x[2] - Kb * n * x[1]) / L]

    ref = solve_ivp(rhs, (0, t[-1]), [0.05, 0.0, 0.1], method="Radau", t_eval=t,
                    rtol=1e-10, atol=1e-12, max_step=DT / 4)  # fmt: skip
    assert np.max(np.abs(y - ref.y[0])) < 1e-6


def test_steer_kernel_with_held_voltage_matches_a_tight_ode_solution():
    """simulate_steer with ``lin = 0`` (the voltage held from t_k to t_{k+1}, as a
    digital controller applies it) against Radau (rtol 1e-10) integrated interval by
    interval with the held voltage; as above, 64 substeps keep the RK4 error far
    below the 1e-6 rad tolerance. The linear kernel on the same log differs by far
    more (> 1e-4 rad here): the test can tell the two input models apart."""
    t, u, w1, mp, th, st, sp = _steer_case()
    x0 = (np.array([0.05]), np.array([0.0]), mp, np.array([0.1]))
    y = oe.simulate_steer(th, P.eps_s, u, oe.omega1_linear(w1, DT), DT, 64, st, sp, *x0, 0.0)
    y_lin = oe.simulate_steer(th, P.eps_s, u, oe.omega1_linear(w1, DT), DT, 64, st, sp, *x0, 1.0)
    R, L, Kb, Km, n = mp
    x, ref = np.array([0.05, 0.0, 0.1]), [0.05]
    for k in range(t.size - 1):

        def rhs(s, x, k=k):
            wdd = accelerations(P, x[0], np.interp(s, t, w1), x[1], 0.0, n * Km * x[2])[1]
            return [x[1], wdd, (u[k] - R * x[2] - Kb * n * x[1]) / L]

        x = solve_ivp(rhs, (t[k], t[k + 1]), x, method="Radau", rtol=1e-10, atol=1e-12).y[:, -1]
        ref.append(x[0])
    assert np.max(np.abs(y - np.array(ref))) < 1e-6
    assert np.max(np.abs(y_lin - np.array(ref))) > 1e-4


def test_unknown_input_hold_is_refused():
    lg = PreparedLog.__new__(PreparedLog)
    with pytest.raises(ValueError, match="input_hold"):
        oe._Problem("steer", [lg], [1.0] * 8, 0.01, [0.1] * 4, (1.0, 0.0), 10,
                    motor=None, input_hold="cubic")  # fmt: skip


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
    # Intervals against the known truth (exact motors here, so no motor-ID error). With
    # honest 95 % intervals the number of the 13 that miss is ~Binomial(13, 0.05):
    # P(>= 3 misses) = 0.025, so at most 2 may miss; and no |z| beyond 3.95 (two-sided
    # 1e-3 family-wise over 13, Bonferroni). An identified rho (rse <= 1/60) must be
    # within the floor's 5 % (the seeded run gave: 1 miss, J_s z = -2.9; max identified
    # error 0.7 %, J_d).
    z, miss = {}, []
    for n in RHO_NAMES:
        e, ref = res["rho"][n], getattr(truth, n)
        assert e["std_error"] is not None and e["std_error"] > 0, n
        z[n] = (e["estimate"] - ref) / e["std_error"]
        if not (e["ci95"][0] <= ref <= e["ci95"][1]):
            miss.append(n)
        if e["identified"]:
            assert abs(e["estimate"] / ref - 1) <= 0.05, n
    assert len(miss) <= 2, (miss, z)
    assert max(abs(v) for v in z.values()) <= 3.95, z
    # what is not identified is named by undetermined Fisher directions
    und = res["identifiability"]["undetermined_combinations"]
    named = {k for d in und for k in d["combination"]}
    assert set(res["identifiability"]["not_identified"]) & set(RHO_NAMES) <= named | set(
        res["identifiability"]["at_bound"]
    )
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


def _problems(cfg, signals, truth, seconds=8.0):
    """Drive and steering problems on the first ``seconds`` of the short run, voltage
    input with the config's (true) motors, at the truth."""
    from carfuse.ident.vehicle import motor_electrics

    n = int(seconds / DT)
    sig = {k: {kk: vv[:n] for kk, vv in v.items()} if isinstance(v, dict) else v
           for k, v in signals.items()}  # fmt: skip
    lg = _prepared(cfg, sig)
    nz = _noise(cfg)
    a = np.exp(-DT / nz["noise_corr_time_tachometer_s"])
    geom = [truth.r, truth.L, truth.a, truth.b]
    out = {}
    for side, names, eps, noise in (
        ("drive", oe.OE_DRIVE, truth.eps_d, (nz["noise_std_tachometer"], a)),
        ("steer", (*oe.OE_STEER, "eps_s"), truth.eps_s, (1e-4, 0.0)),
    ):
        th = np.array([getattr(truth, k) for k in names])
        mot = motor_electrics(cfg["motors"], side)
        prob = oe._Problem(side, [lg], th, eps, geom, noise, 300, mot, None, 10.0)
        out[side] = (prob, prob.pack(th, oe._initial_states(side, prob.logs, prob.segs)))
    return out


def test_sensitivity_jacobian_matches_finite_differences(short_run):
    """The forward-sensitivity Jacobian (exact derivative of the RK4 recursion) against
    central differences of the residual (step 1e-6 in the log-parameters / states:
    truncation ~1e-12 relative, rounding ~1e-16/1e-6 = 1e-10 relative to the residual
    scale, so 1e-4 of each column's largest entry is a wide margin for the smooth
    kernels; measured 3e-5 at most, the steering's eps_s column)."""
    cfg, truth, signals = short_run
    for side, (prob, z) in _problems(cfg, signals, truth).items():
        J = prob.jacobian(z)
        Jf = np.zeros_like(J)
        for i in range(z.size):
            h = 1e-6 * max(1.0, abs(z[i]))
            zp, zm = z.copy(), z.copy()
            zp[i] += h
            zm[i] -= h
            Jf[:, i] = (prob.residual(zp) - prob.residual(zm)) / (2 * h)
        scale = np.maximum(np.abs(Jf).max(axis=0), 1e-12)
        assert np.all(np.abs(J - Jf).max(axis=0) / scale < 1e-4), side


def test_substeps_keep_the_integration_error_far_below_the_noise(short_run):
    """The RK4 substeps chosen from the spectral radius (h rho <= 0.5) against 8x as
    many (error ~ (h rho)^4 smaller): the drive's omega1 error below 1e-4 of the
    tachometer std, the steering angle's rms error below 1e-6 rad (70x below the
    quantisation noise of a 12-bit potentiometer over +-0.5 rad, 2.4e-4/sqrt(12)
    rad). Measured on the default 60 s ident log: 1.0e-9 rad/s and 1.9e-7 rad rms."""
    cfg, truth, signals = short_run
    for side, (prob, z) in _problems(cfg, signals, truth).items():
        n = prob.n_sub
        assert n == oe._substeps(prob.stiffness(prob.theta(z)), DT)
        y = prob.simulate(z)[0]
        prob.n_sub = 8 * n
        ref = prob.simulate(z)[0]
        ok = np.isfinite(ref)
        err = y[ok] - ref[ok]
        if side == "drive":
            assert np.max(np.abs(err)) < 1e-4 * _noise(cfg)["noise_std_tachometer"]
        else:
            assert np.sqrt(np.mean(err**2)) < 1e-6


def test_motor_uncertainty_is_propagated_into_the_interval():
    """A linear stand-in of the fit: y = x theta + m w + noise, where the 'motor'
    coefficient m is not fitted but known only as m_hat ~ N(m, s_m^2). With the
    propagation (Jm = w, cov_m = s_m^2) the 95 % interval of theta covers in
    0.95 +- 3 sqrt(0.05 0.95 / 400) = [0.917, 0.983] of 400 seeded draws; without it
    (the motor error ~20x the noise-only se) far less (< 0.5)."""
    rng = np.random.default_rng(7)
    n, theta, m, s_m = 400, 1.0, 2.0, 0.05
    x = rng.standard_normal(n)
    w = 0.8 * x + 0.2 * rng.standard_normal(n)  # the motor's column, correlated with x
    groups = np.zeros(n, int)
    cover = {True: 0, False: 0}
    for _ in range(400):
        m_hat = m + s_m * rng.standard_normal()
        y = x * theta + w * m + 0.01 * rng.standard_normal(n)
        th = float(x @ (y - w * m_hat) / (x @ x))  # the fit with the motor fixed at m_hat
        e = (x * th + w * m_hat - y) / 0.01
        J = (x / 0.01)[:, None]
        for prop in (True, False):
            C, _, _ = oe._profile_cov(
                J, e, 1, groups, 5, (w / 0.01)[:, None] if prop else None,
                np.array([[s_m**2]]) if prop else None,
            )  # fmt: skip
            cover[prop] += abs(th - theta) <= 1.96 * np.sqrt(C[0, 0])
    assert 0.917 <= cover[True] / 400 <= 0.983
    assert cover[False] / 400 < 0.5


def test_motor_electrics_cov_reproduces_the_motor_id_standard_errors():
    """motor_electrics_cov from a motor-ID model's coefficients and covariance: its
    diagonal equals the standard errors carfuse.ident.motor.physical_parameters gives
    (the same delta method), with J declared and K_m = K_b."""
    from carfuse.ident.motor import physical_parameters

    coefs = {"b1": 500.0, "b0": 1250.0, "a1": 1002.5, "a0": 102500.0}
    rng = np.random.default_rng(3)
    A = rng.standard_normal((4, 4)) * np.array([0.3, 3.0, 0.6, 60.0])
    cov = A @ A.T
    known = {"J": 2e-6, "K_m_equals_K_b": True}
    phys = physical_parameters(coefs, cov, "second_order", known)
    model = {
        "coefficient_names": ["b1", "b0", "a1", "a0"],
        "coefficients": coefs,
        "covariance": cov.tolist(),
        "structure": "second_order",
        "physical": phys,
    }
    C = oe.motor_electrics_cov(model)
    se = [phys["parameters"][k]["se"] for k in ("R", "L", "K_b", "K_m")]
    assert np.sqrt(np.diag(C)) == pytest.approx(se, rel=1e-5)
    assert oe.motor_electrics_cov({"R": 1.0}) is None


def test_fisher_directions_report_a_null_direction_instead_of_failing():
    """Reference: a hand-made relative covariance. Parameters that _profile_cov gave an
    infinite variance (a null direction of the Fisher matrix) form one undetermined
    combination; the finite block is eigen-analysed as before (its eigenvalues 4e-4
    and 1e-6: standard errors 0.02 and 0.001 against rse_max 0.01)."""
    from carfuse.ident.output_error import _fisher_directions

    C = np.diag([4e-4, 1e-6, np.inf])  # as _profile_cov marks it: inf on the null block
    out = _fisher_directions(C, ["a", "b", "c"], 0.01)
    assert out[0] == {"rel_std_error": None, "combination": {"c": 1.0}, "determined": False}
    assert [d["combination"] for d in out[1:]] == [{"a": 1.0}, {"b": 1.0}]
    assert [d["determined"] for d in out[1:]] == [False, True]
    assert out[1]["rel_std_error"] == pytest.approx(0.02)


def test_inertia_start_is_never_below_the_reflected_rotor():
    """_inertia_floor: a start of J_s below n² J (the rotor through the gear, which the
    axis always carries) is raised to it, one above is kept, and without a motor J
    nothing changes; the same from a motor-ID model dict (physical.parameters)."""
    names = list(oe.OE_STEER)
    i = names.index("J_s")
    motor = {"J": 2e-6, "gear_ratio": 50.0}  # n² J = 5e-3
    for given, want in ((-1e-3, 5e-3), (8e-3, 8e-3)):
        start = [1.0] * len(names)
        start[i] = given
        oe._inertia_floor(start, names, "steer", {"steer": motor})
        assert start[i] == pytest.approx(want, rel=1e-12)
    model = {"gear_ratio": 50.0, "physical": {"parameters": {"J": {"value": 2e-6}}}}
    start = [1.0] * len(names)
    start[i] = -1.0
    oe._inertia_floor(start, names, "steer", {"steering": model})
    assert start[i] == pytest.approx(5e-3, rel=1e-12)
    start = [-1.0] * len(names)
    oe._inertia_floor(start, names, "steer", {"steer": {"gear_ratio": 50.0}})
    assert start == [-1.0] * len(names)


def test_dense_output_covers_each_segments_last_interval_and_leaves_the_outputs():
    """With dense output requested, simulate_drive and simulate_steer also integrate
    each segment's last interval (up to the next segment's start; the other row type's
    input there), leaving the sampled outputs bit-identical; only the log's last
    sample, never integrated, stays NaN."""
    t, d, dd, tau = _inputs()
    th = np.array([getattr(P, n) for n in oe.OE_DRIVE])
    geom = np.array([P.r, P.L, P.a, P.b])
    st, sp = np.array([0, 200], np.int64), np.array([200, t.size], np.int64)
    args = (th, P.eps_d, geom, tau, d, dd, DT, 4, st, sp, np.array([2.0, 2.5]))
    mp, i0 = np.zeros(5), np.zeros(2)
    y0 = oe.simulate_drive(*args, mp, i0, np.zeros(t.size))
    q = np.full((t.size, 5, 2), np.nan)
    y1 = oe.simulate_drive(*args, mp, i0, np.zeros(t.size), 1.0, q)
    assert np.array_equal(y0, y1)
    assert np.all(np.isfinite(q[:-1])) and np.all(np.isnan(q[-1]))
    _, u, w1, mps, ths, _, _ = _steer_case()
    x0 = (np.array([0.05, 0.04]), np.array([0.0, 0.1]), mps, np.array([0.1, 0.0]))
    q1 = oe.omega1_linear(w1, DT)
    s0 = oe.simulate_steer(ths, P.eps_s, u, q1, DT, 64, st, sp, *x0, 0.0)
    qs = np.full((u.size, 65, 4), np.nan)
    s1 = oe.simulate_steer(ths, P.eps_s, u, q1, DT, 64, st, sp, *x0, 0.0, qs)
    assert np.array_equal(s0, s1)
    assert np.all(np.isfinite(qs[:-1])) and np.all(np.isnan(qs[-1]))


def test_stribeck_hint_counts_the_time_below_three_stribeck_speeds():
    """A not-identified drive Stribeck peak gets a hint with the time spent below
    3 V_s, counted from the drive fit's simulated r ω₁ (the reconstruction outside the
    segments); an identified peak gets none. Reference by construction: ω₁ = 0.5 rad/s
    (r ω₁ = 0.025 m/s < 3 × 0.05 m/s) on exactly 250 of 1000 samples at 10 ms = 2.5 s,
    of which 100 are outside the segments (NaN simulated, reconstruction used)."""
    from types import SimpleNamespace

    n, dt = 1000, 0.01
    t = np.arange(n) * dt
    omega = np.full(n, 10.0)  # 0.5 m/s: far above 3 V_s
    omega[:250] = 0.5
    sim = omega.copy()
    sim[:100] = np.nan  # outside every segment: the reconstruction is used
    lg = SimpleNamespace(t=t, dt=dt, omega=omega, delta_dot=np.full(n, 1.0))
    fit = SimpleNamespace(simulated=[sim])

    def entries(identified):
        return {"identified": identified, "estimate": 0.05}

    result = {
        "geometry": {"r": 0.05},
        "rho": {"Fs_d": entries(False), "Fs_s": entries(True)},
        "shape": {n_: entries(True) for n_ in ("Vs_d", "alpha_d", "Vs_s", "alpha_s")},
    }
    hints = oe._stribeck_hints(result, [lg], fit)
    assert len(hints) == 1 and hints[0].startswith("the drive Stribeck peak")
    assert "2.5 s of 10.0 s below 3 V_s = 0.15 m/s" in hints[0]
    result["rho"]["Fs_d"]["identified"] = True
    assert oe._stribeck_hints(result, [lg], fit) == []


def test_a_peak_whose_shape_sits_at_a_bound_is_not_identified():
    """Fs of a row type whose V_s or alpha is at a bound is never called identified,
    whatever its interval (the optimum is no stationary point in the shape), and says
    which shape parameter it is conditional on; with the shape free it is identified
    by its relative standard error as before. Reference: the rule itself (the family
    robot that motivated it reported Fs_d identified at -21 %, z = -19.6)."""
    from types import SimpleNamespace

    names = ("Fk_d", "Fs_d", "Vs_d")
    fit = SimpleNamespace(
        names=names,
        estimate=np.array([0.02, 0.03, 1.0]),
        std_error=np.array([1e-5, 1e-5, np.inf]),
        ci95=np.array([[0.0199, 0.0201], [0.0299, 0.0301], [np.nan, np.nan]]),
        at_bound=["Vs_d"],
    )
    fs = oe._entry(fit, 1, "N m", 0.05)
    assert not fs["identified"] and fs["conditional_on_bound"] == ["Vs_d"]
    assert oe._entry(fit, 0, "N m", 0.05)["identified"]  # Fk is not the peak
    fit.at_bound = []
    assert oe._entry(fit, 1, "N m", 0.05)["identified"]


def _geometry_points(n_sub):
    """The RK4 stage fractions of one interval in :func:`oe.drive_geometry`'s order."""
    return [(j // 2 + 0.5) / n_sub if j % 2 else (j // 2) / n_sub for j in range(2 * n_sub + 1)]


@pytest.mark.parametrize("dense_delta", [False, True])
def test_drive_rates_from_the_precomputed_geometry_are_bit_identical(dense_delta):
    """The drive rate and its Jacobian from drive_geometry's rows against the in-place
    formulas (_drive_rate, _drive_jac) at every RK4 point of random intervals, with δ
    linear between samples and from a dense (Hermite) steering input. Reference: the
    in-place kernels; tolerance 0 (exact equality): the geometry path performs the
    same floating-point operations in the same order, which is what keeps the fit's
    results unchanged by the precomputation."""
    rng = np.random.default_rng(7)
    n, n_sub = 40, 5
    t, d, dd, _ = _inputs(n)
    qd = oe._NO_DENSE4
    if dense_delta:
        qd = np.ascontiguousarray(rng.normal(0.0, 0.2, (n, n_sub + 1, 4)))
    geom = np.array([P.r, P.L, P.a, P.b])
    geo = oe.drive_geometry(d, dd, qd, DT, n_sub, geom)
    th = np.array([getattr(P, k) for k in oe.OE_DRIVE])
    mp = np.array([1.0, 1e-3, 0.01, 0.02, 10.0])
    f0, A0, B0, g0 = np.zeros(2), np.zeros((2, 2)), np.zeros((2, 9)), np.zeros(6)
    f1, A1, B1, g1 = np.zeros(2), np.zeros((2, 2)), np.zeros((2, 9)), np.zeros(6)
    fr = _geometry_points(n_sub)
    for k in rng.integers(0, n - 1, 6):
        for j, f in enumerate(fr):
            w, tau, x = rng.normal(0, 5), rng.normal(0, 0.1), rng.normal(0, [5.0, 0.5])
            di, ei = oe._steer_in(d, dd, qd, int(k), f, DT)
            ref = oe._drive_rate(w, di, ei, tau, th, P.eps_d, *geom)
            assert oe._drive_rate_geo(w, geo[k, j], tau, th, P.eps_d, P.r) == ref
            oe._drive_jac(x, di, ei, tau, th, P.eps_d, geom, mp, True, f0, A0, B0, g0)
            gk = geo[k, j]
            oe._drive_jac_terms(x, gk[0], gk[4], gk[1], gk[5], gk[6], tau, th, P.eps_d,
                                P.r, mp, True, f1, A1, B1, g1)  # fmt: skip
            assert np.array_equal(f0, f1) and np.array_equal(A0, A1) and np.array_equal(B0, B1)


def test_drive_geometry_cache_follows_the_steering_input(short_run):
    """_Problem keeps one drive_geometry per log and recomputes it when ``delta_q`` is
    replaced (as _input_jacobian does): the residual with a new dense δ input equals
    that of a problem built with it (exactly: the same computation), differs from the
    one before, and the old input gives the old residual back."""
    cfg, truth, signals = short_run
    prob, z = _problems(cfg, signals, truth)["drive"]
    lg = prob.logs[0]
    r_before = prob.residual(z)
    empty = np.full((lg.t.size, prob.n_sub + 1, 4), np.nan)
    dq = oe._dense_or_linear(empty, [1.05 * lg.delta, lg.delta_dot], lg.dt)
    old = prob.delta_q
    prob.delta_q = [dq]
    r_new = prob.residual(z)
    fresh = oe._Problem("drive", [lg], prob.theta(z), prob.eps, prob.geom, prob.noise, 300,
                        prob.mp, None, 10.0, delta_dense=[dq])  # fmt: skip
    fresh.n_sub = prob.n_sub
    assert np.array_equal(r_new, fresh.residual(z))
    assert not np.array_equal(r_new, r_before)
    prob.delta_q = old
    assert np.array_equal(prob.residual(z), r_before)


def test_warm_continuation_is_bit_identical_and_saves_an_evaluation(short_run):
    """_solve continued from a previous result with ``warm`` (the multi-start's
    continuation) against the same continuation without it: identical x, cost and
    Jacobian (exact equality: the reused residual and Jacobian are the ones
    least_squares returned at that point), with one residual and one Jacobian
    evaluation fewer."""
    cfg, truth, signals = short_run
    prob, z = _problems(cfg, signals, truth, seconds=4.0)["drive"]
    lo, hi = oe._bounds(prob, z.size, None)
    z = np.clip(z, lo + 1e-9, hi - 1e-9)
    first = oe._solve(prob, z, lo, hi, 3)
    calls = {"residual": 0, "jacobian": 0}
    res, jac = prob.residual, prob.jacobian

    def counted(name, f):
        def g(x):
            calls[name] += 1
            return f(x)

        return g

    prob.residual, prob.jacobian = counted("residual", res), counted("jacobian", jac)
    cold = oe._solve(prob, first.x, lo, hi, 4)
    n_cold = dict(calls)
    calls.update(residual=0, jacobian=0)
    warm = oe._solve(prob, first.x, lo, hi, 4, warm=first)
    assert np.array_equal(cold.x, warm.x) and cold.cost == warm.cost
    assert np.array_equal(cold.jac, warm.jac)
    assert calls["residual"] == n_cold["residual"] - 1
    assert calls["jacobian"] == n_cold["jacobian"] - 1
