"""The gyro's and the compass's scale-factor error states (features ``gyro_scale``,
``compass_scale`` of :class:`carfuse.fusion.error_model.ErrorStateModel`) on simulated
logs with a known truth, and their structure.

The scale error is injected into the simulated gyro (``sim/sensors.py`` records a gyro
with bias and white noise, no scale): ``gyro_z ← (1 + s)·gyro_z``, i.e.
``ω_m = (1 + s)(ω + b + w)``, a scale error s on the rate (the bias scaled with it).
The paper's 20 s scenario (config.yaml), seed 7, whose compass is an absolute heading
(Gauss–Markov error, no scale): the gyro's scale is observable against it through the
turns.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from carfuse.fusion.closed_form import closed_form_structure
from carfuse.fusion.error_model import ITH_C, ITH_O, IVX, IVY, build_model
from carfuse.fusion.errors import FusionConfigError
from carfuse.fusion.estimators import FusionConfig, run_estimators
from carfuse.fusion.noise_model import NoiseModel
from carfuse.model.vehicle import VehicleParams
from carfuse.sim import simulate

T = 0.048
VP = VehicleParams()
START = {"initial_state": "declared", "initial_pose": (0.0, 0.0, 0.0), "initial_velocity": (0, 0)}
BASE = {"observability": False, "estimators": ("odometry", "compass", "kf_full", "rts"), **START}
GYRO = {"gyro": {"white_std": 0.002, "bias_rw_density": 0.0, "bias_init": 0.01}}


@pytest.fixture
def paper(default_config):
    cfg = default_config
    return cfg["scenarios"]["paper"], cfg["motors"], copy.deepcopy(cfg["sensors"])


def _scaled_gyro_log(paper, scale, seed=7):
    scenario, motors, sensors = paper
    sensors.update(copy.deepcopy(GYRO))
    log = dict(simulate(scenario, VP, motors, sensors, seed=seed, name="paper").signals)
    g = log["gyro_z"].copy()
    g["value"] = (1.0 + scale) * g["value"].to_numpy(float)
    log["gyro_z"] = g
    return log, NoiseModel.from_sim_sensors(sensors, T, init_heading_std_rad=0.0)


def test_structure_of_the_scale_states():
    m = build_model(("gyro_heading", "gyro_scale", "compass_scale"))
    assert m.states[11:] == ("dbg", "dsg", "dtheta_cs", "dsc")
    ix = m.index
    # δθ̇_o = δb_g + s_g ω_z; δθ̇_cs = s_c θ̇_c; (28)-(29) see θ_cs as they see θ_c
    for edge in ((ITH_O, ix["dbg"]), (ITH_O, ix["dsg"]), (ix["dtheta_cs"], ix["dsc"])):
        assert edge in m.pattern
    assert (IVX, ix["dtheta_cs"]) in m.pattern and (IVY, ix["dtheta_cs"]) in m.pattern
    C = m.measurement_matrix()
    assert C[2, ITH_O] == 1.0 and C[2, ITH_C] == -1.0 and C[2, ix["dtheta_cs"]] == -1.0
    # the closed-form propagation takes the model (sources + integrator chains)
    S = np.eye(m.n)
    assert closed_form_structure(m.pattern, S) is not None
    n = 200
    lin = {
        k: np.linspace(0.1, 1.0, n)
        for k in ("theta_o", "omega_m", "delta_m", "theta_c", "ax_m", "ay_m")
    }
    lin["omega_z"], lin["omega_c"] = np.full(n, 0.3), np.full(n, 0.32)
    A = m.dense(m.a_values(VP, lin, {"tachometer": 1.0, "accel_x": 0, "accel_y": 0, "compass": 0}))
    assert np.allclose(A[:, ITH_O, ix["dsg"]], 0.3) and np.allclose(A[:, ITH_O, ix["dbg"]], 1)
    assert np.allclose(A[:, ix["dtheta_cs"], ix["dsc"]], 0.32)
    assert np.array_equal(A[:, IVX, ix["dtheta_cs"]], A[:, IVX, ITH_C])
    assert np.array_equal(A[:, IVY, ix["dtheta_cs"]], A[:, IVY, ITH_C])
    assert not A[:, ITH_O, 3].any()  # the gyro's heading does not see the wheels


def test_gyro_scale_needs_the_gyro_and_a_prior():
    with pytest.raises(FusionConfigError, match="gyro_scale"):
        build_model(("gyro_scale",))
    with pytest.raises(FusionConfigError, match="gyro_scale_std"):
        FusionConfig(gyro_scale_std=-0.01)
    with pytest.raises(FusionConfigError, match="compass_scale_std"):
        FusionConfig(compass_scale_std=float("nan"))


def test_gyro_scale_is_estimated_and_removes_the_heading_drift(paper):
    s = 0.02  # a 2 % gyro scale factor (twice a MEMS gyro's typical tolerance)
    log, noise = _scaled_gyro_log(paper, s)
    _, m0, _ = run_estimators(log, VP, noise, BASE)
    _, m1, rep = run_estimators(log, VP, noise, {**BASE, "gyro_scale_std": 0.03})
    i = rep["model"].index("dsg")
    x, sd = rep["rts_states"]["x"][i], rep["rts_states"]["std"][i]
    # The model's s is that of δθ̇ = s ω_m, i.e. s/(1 + s) = 0.01961 of the injected one.
    # The filter's σ̂ (6.6e-4) is ≈ 1.4× too small: over seeds 7-12 the estimates
    # 0.02149, 0.01873, 0.01913, 0.01924, 0.01933, 0.01948 scatter with std 9.4e-4
    # (measured), the same over-trust as the steering offset's in test_fusion_extended.
    # Bound: the 95 % interval of σ̂ inflated by 1.5 (seed 7: 1.9e-3 against 2.0e-3).
    assert abs(x - s / (1.0 + s)) <= 1.96 * 1.5 * sd, (x, sd)
    assert sd < 0.05 * 0.03, sd  # the data, not the prior, decided
    # the drift the scale causes (2 % of the turns: odometry heading RMS 0.13 rad) is
    # removed: measured rts 4.5e-3 rad with the state
    h0, h1 = m0["fusion.rts.heading_err_rms_rad"], m1["fusion.rts.heading_err_rms_rad"]
    assert h1 <= 0.5 * h0, (h0, h1)
    assert h1 <= 0.1 * m1["fusion.odometry.heading_err_rms_rad"]


def test_compass_scale_is_estimated_and_no_longer_drags_the_heading(paper):
    # A compass role played by a rate-integrating heading with a 5 % scale error: the
    # simulated compass plus (k − 1)(θ − θ₀), so its error is the simulator's
    # Gauss–Markov (as modelled) plus (k − 1)Δθ. With θ̇_c ≈ k θ̇ the model's
    # δθ̇_cs = s_c θ̇_c holds with s_c = (k − 1)/k. Without the state y₃ = θ_o − θ_c
    # pulls the fused heading onto the compass's scale drift.
    k = 1.05
    log, noise = _scaled_gyro_log(paper, 0.0)
    th = log["truth_theta"]
    c = log["compass"].copy()
    tc = c["t"].to_numpy(float)
    dth = np.interp(tc, th["t"].to_numpy(float), np.unwrap(th["value"].to_numpy(float)))
    c["value"] = c["value"].to_numpy(float) + (k - 1.0) * (dth - dth[0])
    log["compass"] = c
    _, m0, _ = run_estimators(log, VP, noise, BASE)
    _, m1, rep = run_estimators(log, VP, noise, {**BASE, "compass_scale_std": 0.1})
    i = rep["model"].index("dsc")
    x, sd = rep["rts_states"]["x"][i], rep["rts_states"]["std"][i]
    # measured: 0.04834 ± 0.00114 against 0.04762 (0.6 σ̂)
    assert abs(x - (k - 1.0) / k) <= 1.96 * sd, (x, sd)
    # measured rts heading RMS 0.0227 -> 0.0060 rad (the compass alone 0.081, the
    # odometry with the gyro's heading 0.115)
    h0, h1 = m0["fusion.rts.heading_err_rms_rad"], m1["fusion.rts.heading_err_rms_rad"]
    assert h1 <= 0.5 * h0, (h0, h1)
