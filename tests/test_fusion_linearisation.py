"""``linearisation: split``: the odometry error rates exact to second order in an
unresolved tachometer error (issue 17)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from carfuse.fusion import synthetic
from carfuse.fusion.error_model import build_model
from carfuse.fusion.estimators import FusionConfig, _a_values_at
from carfuse.fusion.noise_model import NoiseModel
from carfuse.model.vehicle import VehicleParams, pose_rates

VP = VehicleParams()


def _residuals(linearisation: str):
    """|exact − linear| of the odometry rates (1)–(3) for a heading error the filter has
    resolved (δθ̂_o = δθ_o) and a tachometer error it has not (δω̂₁ = 0)."""
    rng = np.random.default_rng(11)
    n = 200
    th = rng.uniform(-np.pi, np.pi, n)
    w = rng.uniform(5.0, 30.0, n)  # [rad/s]
    d = rng.uniform(-0.3, 0.3, n)  # [rad], the potentiometer is exact (δδ = 0)
    dth = rng.normal(0.0, 0.05, n)  # δθ_o [rad]: a large odometry heading drift
    dw = rng.normal(0.0, 0.5, n)  # δω₁ [rad/s]: twice the tachometer's noise level
    nav = SimpleNamespace(
        t=np.arange(n) * 0.048,
        theta_o=th,
        omega_m=w,
        delta_m=d,
        theta_c=th,
        ax_m=np.zeros(n),
        ay_m=np.zeros(n),
    )
    model = build_model()
    est = np.zeros((n, model.n))
    est[:, 2] = dth  # resolved heading, unresolved wheel-rate error
    noise = NoiseModel.from_sim_sensors(synthetic.SENSORS, 0.048)
    cfg = FusionConfig(linearisation=linearisation)
    A = model.dense(_a_values_at(nav, model, VP, noise, cfg, est))
    dx = np.zeros((n, model.n))
    dx[:, 2], dx[:, 3] = dth, dw
    lin = np.einsum("kij,kj->ki", A[:, :3, :], dx)
    meas = np.column_stack(pose_rates(VP, th, d, w))
    true = np.column_stack(pose_rates(VP, th - dth, d, w - dw))
    return np.abs(meas - true - lin), dth, w


def test_split_leaves_only_third_order_in_the_heading():
    """Reference: the exact rates of (1)–(3) (``pose_rates``). With ``split`` the only
    residual is the heading secant's third-order term, |r ω₁ v δθ³|/24 with
    v = |(g₁, g₂)| ≤ 1.2 here: bounded by 2 × r ω₁ δθ³/24 × 1.2 (factor 2: margin for the
    kinematic factors' δ dependence, which does not enter since δδ = 0). The midpoint
    linearisation of ``midpoint`` leaves the second-order product ½ r δω₁ δθ_o, which
    is ~100 times larger at these values (ratio asserted > 20)."""
    res_split, dth, w = _residuals("split")
    res_mid, _, _ = _residuals("midpoint")
    bound = 2.0 * 1.2 * VP.r * w * np.abs(dth) ** 3 / 24.0
    assert np.all(res_split[:, :2] <= bound[:, None] + 1e-15)
    assert np.max(res_split[:, 2]) < 1e-15  # θ̇ is linear in ω₁ and δ is exact
    assert np.max(res_mid[:, :2]) > 20.0 * np.max(res_split[:, :2])


def test_split_is_refused_nowhere_and_listed():
    assert FusionConfig(linearisation="split").linearisation == "split"
    with pytest.raises(Exception, match="linearisation"):
        FusionConfig.from_dict({"linearisation": "mid"})
