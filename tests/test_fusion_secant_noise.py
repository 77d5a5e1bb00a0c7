"""The odometry secant's error at an estimate, (D1) of :mod:`carfuse.fusion.derived_noise`
(``linearisation_noise: derived``, issue 17)."""

from __future__ import annotations

import numpy as np
import pytest

from carfuse.fusion.derived_noise import odometry_secant_residual_var
from carfuse.fusion.error_model import (
    A_PATTERN,
    ITH_O,
    IW,
    IX_O,
    IY_O,
    N_STATES,
    a_matrix_values,
    error_rates_nonlinear,
)
from carfuse.fusion.errors import FusionConfigError, FusionInputError
from carfuse.fusion.estimators import FusionConfig
from carfuse.model.vehicle import VehicleParams

BETAS = {"tachometer": 4.6, "accel_x": 0.0, "accel_y": 0.0, "compass": 1.0}


@pytest.mark.parametrize("theta", [0.3, 2.2])
def test_secant_residual_variance_matches_the_nonlinear_rates(theta):
    """Reference: a seeded Monte-Carlo of the exact error rate
    (:func:`error_rates_nonlinear`, (1)–(2)) minus the model's A at the midpoint of
    the navigation and an estimate δ̂ (δ̂θ = 0.02 rad, δ̂ω = 0.3 rad/s: the ``paper``
    run's sizes), for the estimate's error ε ~ N(0, P) (σ_θ 1e-3 rad, σ_ω 0.15 rad/s,
    correlation 0.4). Its variance per unit h² against (D1)'s; the terms (D1) leaves
    out (½H[ε, ε], O(δ³)) are ≤ 1e-3 of it at these sizes, so the bound is the
    estimate's sampling error: 5 standard errors, sqrt(2/K) relative (K = 40000)."""
    vp = VehicleParams()
    w_m, d_m, dth, dw = 20.0, 0.25, 0.02, 0.3
    sd = np.array([1e-3, 0.15])
    P2 = np.outer(sd, sd) * np.array([[1.0, 0.4], [0.4, 1.0]])
    a_mid = a_matrix_values(vp, theta - dth / 2, w_m - dw / 2, d_m, 0.0, 0.0, 0.0, BETAS)[0]
    col = {rc: j for j, rc in enumerate(A_PATTERN)}
    point = {"theta_o": theta, "omega_m": w_m, "delta_m": d_m,
             "theta_c": 0.0, "ax_m": 0.0, "ay_m": 0.0}  # fmt: skip
    rng = np.random.default_rng(1717)
    K = 40000
    eps = rng.multivariate_normal(np.zeros(2), P2, size=K)
    res = np.empty((K, 2))
    for k, (et, ew) in enumerate(eps):
        dx = np.zeros(N_STATES)
        dx[ITH_O], dx[IW] = dth + et, dw + ew
        exact = error_rates_nonlinear(vp, point, dx, BETAS)
        for j, row in enumerate((IX_O, IY_O)):
            model = a_mid[col[(row, ITH_O)]] * dx[ITH_O] + a_mid[col[(row, IW)]] * dx[IW]
            res[k, j] = exact[row] - model
    xhat = np.zeros((2, N_STATES))
    xhat[:, ITH_O], xhat[:, IW] = dth, dw
    P = np.zeros((2, N_STATES, N_STATES))
    P[:, ITH_O, ITH_O], P[:, ITH_O, IW] = P2[0, 0], P2[0, 1]
    P[:, IW, ITH_O], P[:, IW, IW] = P2[1, 0], P2[1, 1]
    A2 = np.vstack([a_mid, a_mid])
    q = odometry_secant_residual_var(A2, A_PATTERN, [0.0, 1.0], xhat, P, (IX_O, IY_O, ITH_O, IW))
    emp = res.var(axis=0)
    assert np.all(np.abs(emp / q[0] - 1.0) < 5.0 * np.sqrt(2.0 / K)), (emp, q[0])


def test_secant_residual_bad_input_and_config():
    """Shape errors name the shapes; the option's preconditions are refused."""
    A = np.zeros((3, len(A_PATTERN)))
    with pytest.raises(FusionInputError, match="3 samples"):
        odometry_secant_residual_var(A, A_PATTERN, [0.0, 1.0, 2.0], np.zeros((2, 11)),
                                     np.zeros((3, 11, 11)), (0, 1, 2, 3))  # fmt: skip
    cfg = FusionConfig(relinearise_at="smoothed", linearisation_noise="derived")
    assert cfg.linearisation_noise == "derived"
    assert FusionConfig().linearisation_noise == "none"
    with pytest.raises(FusionConfigError, match="linearisation_noise"):
        FusionConfig(linearisation_noise="derived")  # the filtered relinearisation
    with pytest.raises(FusionConfigError, match="linearisation_noise"):
        FusionConfig(relinearise_at="smoothed", linearisation_noise="derived",
                     linearisation="navigation")  # fmt: skip
    with pytest.raises(FusionConfigError, match="linearisation_noise"):
        FusionConfig(relinearise_at="smoothed", linearisation_noise="typed")
