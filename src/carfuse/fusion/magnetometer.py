r"""Magnetometer → heading: hard/soft-iron calibration from the log, declared declination.

A 2-axis magnetometer (``sensor_msgs/msg/MagneticField`` ``magnetic_field.x/y``, body
axes x forward, y left) measures :math:`m = S\,R(θ)^T m_n + b + w`: the horizontal
earth field :math:`m_n` rotated into the body, distorted by soft iron S (symmetric
2×2) and offset by hard iron b. The measured points lie on an ellipse

.. math:: (m - b)^T M (m - b) = 1,\qquad M = (S S^T)^{-1}/B^2,

fitted here by algebraic least squares of the conic
:math:`A x^2 + B xy + C y^2 + D x + E y = 1` (the origin is inside the ellipse, so the
normalisation is safe); the centre is b and :math:`W = M^{1/2}` maps the ellipse to the
unit circle, :math:`W(m - b) = R(θ)^T m_n/B` for a symmetric S (a rotation part of S
is not identifiable from the ellipse: it is a heading offset, taken up by the
declination or the compass error state). The heading in the ENU frame (θ from east):

.. math:: θ = φ - \operatorname{atan2}(u_y, u_x),\qquad u = W(m - b),\quad φ = π/2 - d,

with the declared declination d (east positive). The fit needs the log to turn: at
least :data:`MIN_SECTORS` of 16 heading sectors visited, else the calibration is refused
(a straight run cannot separate hard iron from the field). The residual
:math:`|W(m-b)| - 1` (RMS, relative) is reported.

Examples
--------
>>> import numpy as np
>>> th = np.linspace(0, 2 * np.pi, 200)
>>> mb = np.column_stack([np.cos(np.pi / 2 - th), np.sin(np.pi / 2 - th)]) * 5e-5
>>> m = mb @ np.array([[1.1, 0.05], [0.05, 0.9]]).T + [2e-5, -1e-5]
>>> cal = fit_hard_soft_iron(m[:, 0], m[:, 1])
>>> np.allclose(cal.center, [2e-5, -1e-5]), cal.residual_rms < 1e-9
(True, True)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import sqrtm

from carfuse.fusion.errors import FusionInputError

__all__ = [
    "MIN_SECTORS",
    "MagCalibration",
    "compass_from_magnetometer",
    "fit_hard_soft_iron",
    "magnetometer_heading",
]

#: Heading sectors (of 16) the log must visit for the ellipse fit (half a turn).
MIN_SECTORS = 8


@dataclass(frozen=True)
class MagCalibration:
    """Hard/soft-iron calibration of a 2-axis magnetometer.

    Attributes
    ----------
    center : ndarray, shape (2,)
        Hard-iron offset b [T].
    W : ndarray, shape (2, 2)
        Soft-iron correction (symmetric), W(m − b) on the unit circle [1/T].
    radius_T : float
        Mean field magnitude of the fitted ellipse, 1/√(det M)^(1/2) [T].
    residual_rms : float
        RMS of |W(m − b)| − 1 over the samples (relative).
    sectors : int
        Heading sectors (of 16) the samples cover.
    """

    center: np.ndarray
    W: np.ndarray
    radius_T: float
    residual_rms: float
    sectors: int

    def to_dict(self) -> dict:
        """JSON-able form (reported in the fusion's reports)."""
        return {
            "hard_iron_T": self.center.tolist(),
            "soft_iron_W": self.W.tolist(),
            "radius_T": self.radius_T,
            "residual_rms": self.residual_rms,
            "sectors": self.sectors,
        }


def fit_hard_soft_iron(mx, my) -> MagCalibration:
    """Fit the ellipse of the magnetometer samples (module docstring).

    Parameters
    ----------
    mx, my : array_like, shape (n,)
        Body-frame field samples [T]; NaN samples are left out.

    Raises
    ------
    FusionInputError
        Too few samples, a degenerate fit (not an ellipse), or the log does not turn
        through :data:`MIN_SECTORS` of 16 sectors.
    """
    x, y = np.asarray(mx, float), np.asarray(my, float)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if x.size < 10:
        raise FusionInputError(f"magnetometer: {x.size} valid samples; the fit needs >= 10")
    s = max(float(np.std(x) + np.std(y)), 1e-300)  # scale for conditioning
    xs, ys = x / s, y / s
    D = np.column_stack([xs * xs, xs * ys, ys * ys, xs, ys])
    p, *_ = np.linalg.lstsq(D, np.ones_like(xs), rcond=None)
    A, B, C, Dx, Ey = p
    Q = np.array([[A, B / 2.0], [B / 2.0, C]])
    if np.linalg.det(Q) <= 0 or A <= 0:
        raise FusionInputError("magnetometer: the samples do not lie on an ellipse")
    c = np.linalg.solve(2.0 * Q, [-Dx, -Ey])
    k = 1.0 + c @ Q @ c
    M = Q / k
    W = np.real(sqrtm(M)) / s
    center = c * s
    u = (np.column_stack([x, y]) - center) @ W.T
    ang = np.arctan2(u[:, 1], u[:, 0])
    sectors = int(np.unique(np.floor((ang + np.pi) / (2 * np.pi) * 16).astype(int) % 16).size)
    if sectors < MIN_SECTORS:
        raise FusionInputError(
            f"magnetometer: the log turns through {sectors} of 16 heading sectors; the "
            f"hard/soft-iron fit needs >= {MIN_SECTORS} (drive a half circle at least)"
        )
    resid = float(np.sqrt(np.mean((np.linalg.norm(u, axis=1) - 1.0) ** 2)))
    radius = float(1.0 / np.sqrt(np.sqrt(np.linalg.det(W @ W))))
    return MagCalibration(center, W, radius, resid, sectors)


def magnetometer_heading(mx, my, cal: MagCalibration, declination_rad: float = 0.0):
    """Heading θ [rad] (ENU, from east, unwrapped) from calibrated magnetometer samples.

    Parameters
    ----------
    mx, my : array_like, shape (n,)
    cal : MagCalibration
    declination_rad : float
        The declared declination d (east positive) [rad].
    """
    m = np.column_stack([np.asarray(mx, float), np.asarray(my, float)])
    u = (m - cal.center) @ cal.W.T
    th = 0.5 * np.pi - float(declination_rad) - np.arctan2(u[:, 1], u[:, 0])
    ok = np.isfinite(th)
    th[ok] = np.unwrap(th[ok])
    return th


def compass_from_magnetometer(signals, declination_rad: float = 0.0):
    """The ``compass`` role from ``mag_x``, ``mag_y``: calibrated on the log itself.

    Returns
    -------
    signals : dict
        ``signals`` with ``compass`` (heading, :func:`magnetometer_heading`, on the
        magnetometer's time base) added.
    calibration : MagCalibration
        Reported with its residual.
    """
    import pandas as pd

    for k in ("mag_x", "mag_y"):
        if k not in signals:
            raise FusionInputError(f"magnetometer: signal '{k}' missing; got {sorted(signals)}")
    t = signals["mag_x"]["t"].to_numpy(float)
    if not np.array_equal(t, signals["mag_y"]["t"].to_numpy(float)):
        raise FusionInputError("magnetometer: mag_x and mag_y must share their time stamps")
    mx, my = (signals[k]["value"].to_numpy(float) for k in ("mag_x", "mag_y"))
    cal = fit_hard_soft_iron(mx, my)
    out = dict(signals)
    out["compass"] = pd.DataFrame(
        {"t": t, "value": magnetometer_heading(mx, my, cal, declination_rad)}
    )
    return out, cal
