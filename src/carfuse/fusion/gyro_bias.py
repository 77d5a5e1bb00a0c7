r"""The gyro's bias measured on the run's own still parts (zero-rate calibration).

A car-like robot whose wheels stand still does not turn: by (3)
:math:`\dot θ = r ω_1 \sin δ / (a + b) = 0` at :math:`ω_1 = 0`, so what a yaw-rate gyro
reads there is its bias plus noise. The run's still segments (the tachometer within a
declared ``max_wheel_rate`` for consecutive samples, :func:`carfuse.logs.find_still_segments`)
are therefore measurements of the bias, which the heading difference θ_o − θ_c cannot
give when the compass role is played by the IMU's own gyro-integrated yaw (the two share
the bias: only their difference is observed).

Each segment j with :math:`n_j \ge 3` gyro samples gives the mean :math:`m_j` and the
variance of that mean :math:`v_j = \max(s_j^2, r)/n_j` (:math:`s_j^2` the segment's sample
variance, r the gyro's white variance from the noise model, the floor of a segment that
happens to be quiet). The segments are pooled by the random-effects (DerSimonian–Laird)
estimate: the excess scatter of the means over their :math:`v_j`,
:math:`τ^2 = \max(0, (Q - (k-1)) / (Σw - Σw^2/Σw))` with :math:`w_j = 1/v_j` and Cochran's
Q, is the bias's own variation along the run, measured from the log. A segment whose
mean is off the others' pooled estimate by more than the ``gate`` quantile of χ²₁
(NIS :math:`(m_j - \hat b_{-j})^2 / (v_j + τ^2 + \operatorname{var}\hat b_{-j})`) is dropped
as not still (a car that slides or turns with its wheels stopped), worst first, one at a
time. The result, combined with the declared turn-on prior N(0, σ₀²), is the prior of
the filter's bias state ``dbg``: mean :math:`\hat b`, variance
:math:`\operatorname{var}\hat b + τ^2` (the pooled mean's uncertainty plus the variation
of the bias about it, since ``dbg`` has no random walk when the still log shows none).

The segments are taken from the whole run, so the filters that use this prior are, like
the calibration passes of :func:`carfuse.fusion.estimators._calibrate`, the filters
*given the log's gyro-bias calibration* (an offline identification of one constant).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pandas as pd

from carfuse.chi2 import chi2_ppf
from carfuse.fusion.errors import FusionConfigError
from carfuse.logs import find_still_segments

__all__ = ["StillBias", "still_gyro_bias"]

#: Fewest gyro samples of a segment that is used (two for a sample variance, one more
#: so that the variance has at least two degrees of freedom).
MIN_SEGMENT_SAMPLES = 3


@dataclass(frozen=True)
class StillBias:
    """The gyro bias from the still segments.

    Attributes
    ----------
    mean : float
        Prior mean of ``dbg`` [rad/s] (0 without a usable segment).
    var : float
        Prior variance of ``dbg`` [(rad/s)²] (the declared prior without a segment).
    tau2 : float
        Variation of the bias between segments (random-effects τ²) [(rad/s)²].
    used, rejected : int
        Segments pooled, and dropped by the gate.
    """

    mean: float
    var: float
    tau2: float
    used: int
    rejected: int

    def metrics(self, prefix: str) -> dict[str, float]:
        """``<prefix>.gyro_bias.{estimate_rad_s, std_rad_s, tau_rad_s, segments_used,
        segments_rejected}``."""
        p = f"{prefix}.gyro_bias"
        return {
            f"{p}.estimate_rad_s": self.mean,
            f"{p}.std_rad_s": float(np.sqrt(self.var)),
            f"{p}.tau_rad_s": float(np.sqrt(self.tau2)),
            f"{p}.segments_used": self.used,
            f"{p}.segments_rejected": self.rejected,
        }


def _segments(signals: Mapping[str, pd.DataFrame], max_wheel_rate: float, white: float):
    """Per still segment: gyro mean and the variance of that mean, arrays of shape (k,)."""
    tg = signals["gyro_z"]["t"].to_numpy(float)
    wz = signals["gyro_z"]["value"].to_numpy(float)
    means, varm = [], []
    for a, b in find_still_segments(signals["tachometer"], max_wheel_rate, 0.0):
        w = wz[(tg >= a) & (tg <= b) & np.isfinite(wz)]
        if w.size >= MIN_SEGMENT_SAMPLES:
            means.append(float(np.mean(w)))
            varm.append(max(float(np.var(w, ddof=1)), white) / w.size)
    return np.asarray(means), np.asarray(varm)


def _pool(m: np.ndarray, v: np.ndarray, prior_var: float) -> tuple[float, float, float]:
    """Random-effects pooled mean, its variance and τ², with the prior N(0, prior_var)."""
    w = 1.0 / v
    tau2 = 0.0
    if m.size > 1:
        mf = np.sum(w * m) / np.sum(w)
        q = float(np.sum(w * (m - mf) ** 2))
        tau2 = max(0.0, (q - (m.size - 1)) / (np.sum(w) - np.sum(w * w) / np.sum(w)))
    wr = 1.0 / (v + tau2)
    info = float(np.sum(wr)) + 1.0 / prior_var
    return float(np.sum(wr * m)) / info, 1.0 / info, tau2


def still_gyro_bias(
    signals: Mapping[str, pd.DataFrame],
    max_wheel_rate: float,
    white_var: float,
    prior_var: float,
    gate: float = 1.0,
) -> StillBias:
    """The gyro bias from the run's still segments (module docstring).

    Parameters
    ----------
    signals : mapping of DataFrame
        Needs ``gyro_z`` [rad/s] and ``tachometer`` [rad/s].
    max_wheel_rate : float
        Largest |ω₁| counted as standing still [rad/s] (the tachometer's resolution:
        a declaration about the sensor).
    white_var : float
        The gyro's white-noise variance per sample [(rad/s)²].
    prior_var : float
        Variance of the declared turn-on prior N(0, ·) [(rad/s)²], > 0.
    gate : float
        χ²₁ probability of the segment gate (1: no gate).

    Returns
    -------
    StillBias

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> t = np.arange(0.0, 20.0, 0.02)
    >>> still = (t < 2.0) | (t > 18.0)
    >>> sig = {"tachometer": pd.DataFrame({"t": t, "value": np.where(still, 0.0, 30.0)}),
    ...        "gyro_z": pd.DataFrame({"t": t, "value": -0.007 + 1e-3 * rng.standard_normal(t.size)
    ...                                + np.where(still, 0.0, 0.5)})}
    >>> b = still_gyro_bias(sig, 0.01, 1e-6, 0.05**2)
    >>> b.used, bool(abs(b.mean + 0.007) < 4 * np.sqrt(b.var))
    (2, True)
    """
    if max_wheel_rate < 0 or not np.isfinite(max_wheel_rate):
        raise FusionConfigError(
            f"fusion.still_wheel_rate_rad_s: expected a finite number >= 0, got {max_wheel_rate!r}"
        )
    if prior_var <= 0:
        raise FusionConfigError("fusion: the gyro bias prior needs a variance > 0")
    m, v = _segments(signals, max_wheel_rate, white_var)
    keep = np.ones(m.size, bool)
    thr = chi2_ppf(gate, 1) if gate < 1.0 else np.inf
    while keep.sum() > 1 and np.isfinite(thr):
        nis = np.full(m.size, -np.inf)
        for j in np.flatnonzero(keep):
            o = keep.copy()
            o[j] = False
            b, vb, t2 = _pool(m[o], v[o], prior_var)
            nis[j] = (m[j] - b) ** 2 / (v[j] + t2 + vb)
        worst = int(np.argmax(nis))
        if nis[worst] <= thr:
            break
        keep[worst] = False
    if not keep.any():
        return StillBias(0.0, prior_var, 0.0, 0, int(m.size))
    b, vb, t2 = _pool(m[keep], v[keep], prior_var)
    return StillBias(b, vb + t2, t2, int(keep.sum()), int(m.size - keep.sum()))
