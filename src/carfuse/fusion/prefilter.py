r"""Accelerometer pre-filters of SPEC §5: bias removal, then noise removal.

The accelerometer reads :math:`a_m = a + b + w` (19)–(20): the true specific force
:math:`a`, a slowly drifting random bias :math:`b` (34)–(35) and white noise :math:`w` of
variance :math:`r`. Before the fusion the paper removes the bias with an *indirect*
Kalman filter and the noise with a *direct* one; the output is the "pre-filtered
measured" acceleration :math:`a_{mf}` of (19)–(20). Each axis is filtered on its own.

Indirect filter (bias)
    The state is the sensor's *error* :math:`b`, not the signal (hence "indirect"). Its
    model is the paper's non-random one, :math:`\dot b = 0` (a constant), optionally
    widened to a random walk of intensity ``bias_rw_psd`` (0 by default). Its
    measurement is the difference between the accelerometer and a reference for the
    true specific force: while the vehicle is **at rest** the true specific force in
    the sensor's x–y plane is zero, so :math:`z_k = a_{m,k} - 0 = b + w_k`. With a
    constant model this filter is recursive least squares: after :math:`N` still
    samples and a diffuse prior, :math:`\hat b = \bar z` with variance :math:`r/N`.

    *Assumption.* The vehicle is at rest during the still samples: by default the
    first ``still_s`` seconds of the log (the robot starts from standstill), or any
    mask the caller passes (e.g. from zero wheel speed). Outside them the bias
    estimate is held (its variance grows by ``bias_rw_psd`` Δt). *Without* any still
    sample (``still_s = 0`` and no mask) nothing measures the bias: the estimate stays
    at its prior ``bias0`` (0 by default, i.e. no correction) with variance ``bias0_var``;
    a moving vehicle's specific force cannot be told apart from a bias by the
    accelerometer alone (that separation is the job of the fusion filter).

Direct filter (noise)
    The state is the (bias-corrected) specific force itself, modelled as a random walk
    (local level model): :math:`a_{k+1} = a_k + u_k`, :math:`\operatorname{Var} u_k = q_k
    = q_c Δt_k` with ``accel_rw_psd`` :math:`q_c`, measured as
    :math:`z_k = a_k + w_k`, :math:`\operatorname{Var} w_k = r` (``white_var``). At a
    constant step the gain converges to the root of :math:`K^2/(1-K) = q/r`,

    .. math:: K = \frac{-q + \sqrt{q^2 + 4 q r}}{2 r},\quad
              P^- = \frac{K r}{1-K},\quad P^+ = K r,

    so the filtered noise variance is :math:`K r` (a factor :math:`K` below the raw
    one) when the signal is a random walk of that intensity; the RTS smoother's
    steady-state variance is :math:`K r/(2-K)` (see :func:`steady_state_local_level`).

Modes
    ``causal``: forward filters only, usable on-line (the bias estimate at sample
    ``k`` uses samples up to ``k``). ``offline``: both filters are followed by a
    Rauch–Tung–Striebel smoother (for the constant bias model the smoothed bias is
    the final still-window estimate applied everywhere).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from carfuse.fusion.errors import FusionError

__all__ = [
    "PrefilterConfig",
    "PrefilterError",
    "PrefilterResult",
    "bias_filter",
    "local_level_filter",
    "local_level_smoother",
    "prefilter_accel",
    "prefilter_axis",
    "steady_state_local_level",
]

_MODES = ("causal", "offline")


class PrefilterError(FusionError):
    """Bad input or configuration of the accelerometer pre-filters (names the field)."""


@dataclass(frozen=True)
class PrefilterConfig:
    r"""Settings of the accelerometer pre-filters (one set for both axes).

    Attributes
    ----------
    white_var : float
        Variance of the accelerometer's white noise per sample, :math:`r`
        [(m/s²)²]. Default ``4e-4`` (0.02 m/s² standard deviation, the simulator's).
    accel_rw_psd : float
        Intensity :math:`q_c` of the random walk that models the true specific force
        in the direct filter [(m/s²)²/s]; the step variance is ``accel_rw_psd * Δt``.
        It sets the trade-off between noise removal and lag: choose it from the
        expected rate of change of the specific force (jerk). Default ``0.01``: at
        Δt = 0.048 s, :math:`q/r = 1.2`, :math:`K ≈ 0.65`, a lag of about
        :math:`(1-K)/K\,Δt ≈ 0.026` s.
    still_s : float
        Length of the standstill at the start of the log [s]; samples with
        ``t - t[0] < still_s`` are taken as at rest (true specific force zero) and
        measure the bias. Default ``0.0``: no still window, no bias measured.
    bias0 : float
        Prior bias [m/s²], used as is when no still sample exists. Default 0.
    bias0_var : float
        Prior variance of the bias [(m/s²)²]. Default ``1.0`` (diffuse compared with
        the white noise, so the still-window estimate is, to ``r/(N bias0_var)``
        relative, the window's mean).
    bias_rw_psd : float
        Random-walk intensity of the bias in the indirect filter [(m/s²)²/s]. Default
        ``0.0``: the paper's non-random (constant) bias model.
    mode : {"causal", "offline"}
        Forward filters only, or forward filters followed by RTS smoothers.
    """

    white_var: float = 4e-4
    accel_rw_psd: float = 0.01
    still_s: float = 0.0
    bias0: float = 0.0
    bias0_var: float = 1.0
    bias_rw_psd: float = 0.0
    mode: str = "causal"

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "mode":
                continue
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise PrefilterError(f"PrefilterConfig.{f.name} must be a finite number, got {v!r}")
        for name in ("white_var", "accel_rw_psd", "bias0_var"):
            if getattr(self, name) <= 0:
                raise PrefilterError(
                    f"PrefilterConfig.{name} must be > 0, got {getattr(self, name)!r}"
                )
        for name in ("still_s", "bias_rw_psd"):
            if getattr(self, name) < 0:
                raise PrefilterError(
                    f"PrefilterConfig.{name} must be >= 0, got {getattr(self, name)!r}"
                )
        if self.mode not in _MODES:
            raise PrefilterError(f"PrefilterConfig.mode must be one of {_MODES}, got {self.mode!r}")

    @classmethod
    def from_dict(cls, d: dict) -> PrefilterConfig:
        """Build from a mapping (config section); unknown keys raise naming them."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise PrefilterError(
                f"unknown prefilter setting(s) {unknown}; expected a subset of {sorted(known)}"
            )
        return cls(**dict(d))


@dataclass(frozen=True)
class PrefilterResult:
    """Output of :func:`prefilter_axis` for one axis; all arrays shape (N,).

    Attributes
    ----------
    filtered : ndarray
        Pre-filtered specific force :math:`a_{mf}` [m/s²] (bias and noise removed).
    bias : ndarray
        Bias estimate used at each sample [m/s²].
    bias_var : ndarray
        Its variance [(m/s²)²].
    var : ndarray
        Variance of the direct filter's estimate of the specific force [(m/s²)²],
        excluding the bias uncertainty (which is common to all samples).
    n_still : int
        Number of samples taken as at rest.
    """

    filtered: np.ndarray
    bias: np.ndarray
    bias_var: np.ndarray
    var: np.ndarray
    n_still: int


def steady_state_local_level(q: float, r: float) -> tuple[float, float, float, float]:
    """Closed-form steady state of the local level (random walk + white noise) filter.

    Parameters
    ----------
    q : float
        Step variance of the random walk [unit²] (``accel_rw_psd * Δt``).
    r : float
        Measurement noise variance [unit²].

    Returns
    -------
    K : float
        Steady-state Kalman gain, the root in (0, 1) of ``K**2 / (1 - K) = q / r``.
    P_prior, P_post : float
        Prior ``K r / (1 - K)`` and posterior ``K r`` variances [unit²].
    P_smooth : float
        Steady-state RTS-smoothed variance ``K r / (2 - K)`` [unit²].
    """
    if not (q > 0 and r > 0):
        raise PrefilterError(f"steady_state_local_level needs q > 0 and r > 0, got q={q}, r={r}")
    # K solves r K² + q K − q = 0; this form avoids cancellation when q ≪ r.
    K = 2.0 * q / (q + math.sqrt(q * q + 4.0 * q * r))
    return K, K * r / (1.0 - K), K * r, K * r / (2.0 - K)


def _as_series(name: str, x, n: int | None = None) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as e:
        raise PrefilterError(f"{name} must be a numeric array: {e}") from None
    if a.ndim != 1:
        raise PrefilterError(f"{name} must be 1-D, got shape {a.shape}")
    if n is not None and a.size != n:
        raise PrefilterError(f"{name} has {a.size} samples but t has {n}; lengths must match")
    bad = ~np.isfinite(a)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise PrefilterError(
            f"{name} must be finite; {int(bad.sum())} non-finite value(s), first at index {i}"
        )
    return a


def _check_time(t) -> np.ndarray:
    t = _as_series("t", t)
    if t.size < 2:
        raise PrefilterError(f"t must have at least 2 samples, got {t.size}")
    dt = np.diff(t)
    if (dt <= 0).any():
        i = int(np.flatnonzero(dt <= 0)[0])
        raise PrefilterError(
            f"t must be strictly increasing; t[{i + 1}] = {t[i + 1]!r} <= t[{i}] = {t[i]!r}"
        )
    return t


def _still_mask(t: np.ndarray, cfg: PrefilterConfig, still) -> np.ndarray:
    if still is None:
        return (t - t[0]) < cfg.still_s
    m = np.asarray(still)
    if m.dtype != bool or m.shape != t.shape:
        raise PrefilterError(
            f"still must be a boolean array of the shape of t {t.shape}, "
            f"got dtype {m.dtype} shape {m.shape}"
        )
    return m


def bias_filter(
    t: np.ndarray,
    z: np.ndarray,
    still: np.ndarray,
    r: float,
    b0: float,
    P0: float,
    q_psd: float = 0.0,
    smooth: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    r"""Indirect Kalman filter of a sensor bias measured during standstill.

    Model: :math:`b_{k+1} = b_k + u_k`, :math:`\operatorname{Var} u_k = q_{psd} Δt_k`
    (0: the non-random bias of SPEC §5); measurement at still samples only:
    :math:`z_k = b_k + w_k` (the true specific force is zero there), variance ``r``.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample times [s], strictly increasing.
    z : ndarray, shape (N,)
        Accelerometer samples [m/s²].
    still : ndarray of bool, shape (N,)
        Samples at rest.
    r : float
        White noise variance [(m/s²)²].
    b0, P0 : float
        Prior mean [m/s²] and variance [(m/s²)²] of the bias at ``t[0]``.
    q_psd : float
        Bias random-walk intensity [(m/s²)²/s].
    smooth : bool
        Follow the filter by an RTS smoother.

    Returns
    -------
    b, P : ndarray, shape (N,)
        Bias estimate [m/s²] and variance [(m/s²)²] at each sample (filtered, or
        smoothed when ``smooth``).
    """
    n = t.size
    b = np.empty(n)
    P = np.empty(n)
    Pp = np.empty(n)  # prior variances, for the smoother
    dt = np.diff(t, prepend=t[0])
    zl, sl, dtl = z.tolist(), still.tolist(), dt.tolist()
    bk, Pk = float(b0), float(P0)
    for k in range(n):
        Pk += q_psd * dtl[k]  # propagation: ḃ = 0 (+ random walk)
        Pp[k] = Pk
        if sl[k]:
            K = Pk / (Pk + r)  # (15) with C = 1
            bk += K * (zl[k] - bk)  # (16)–(17)
            Pk = (1.0 - K) * Pk  # (18)
        b[k] = bk
        P[k] = Pk
    if smooth:
        _rts_scalar(b, P, Pp)
    return b, P


def _rts_scalar(x: np.ndarray, P: np.ndarray, Pp: np.ndarray) -> None:
    """In-place RTS smoother for a scalar random walk (F = 1): filtered x, P; priors Pp."""
    xs, Ps = x[-1], P[-1]
    for k in range(x.size - 2, -1, -1):
        C = P[k] / Pp[k + 1] if Pp[k + 1] > 0 else 1.0
        xs = x[k] + C * (xs - x[k])  # prior mean at k+1 is x[k] (F = 1)
        Ps = P[k] + C * C * (Ps - Pp[k + 1])
        x[k], P[k] = xs, Ps


def local_level_filter(
    t: np.ndarray, z: np.ndarray, q_psd: float, r: float, x0: float | None = None, P0=None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Direct Kalman filter of a random-walk signal in white noise (local level model).

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample times [s], strictly increasing.
    z : ndarray, shape (N,)
        Measurements [unit].
    q_psd : float
        Random-walk intensity [unit²/s]; step variance ``q_psd * Δt``.
    r : float
        Measurement noise variance [unit²].
    x0, P0 : float, optional
        Prior at ``t[0]``; default: diffuse, i.e. the first measurement with variance
        ``r`` (``x0 = z[0]``, ``P0 = r`` after the first update).

    Returns
    -------
    x, P : ndarray, shape (N,)
        Filtered estimates [unit] and variances [unit²].
    K : ndarray, shape (N,)
        Gains used at each sample.
    P_prior : ndarray, shape (N,)
        Prior variances (before each update).
    """
    n = t.size
    x = np.empty(n)
    P = np.empty(n)
    K = np.empty(n)
    Pp = np.empty(n)
    dtl = np.diff(t, prepend=t[0]).tolist()
    zl = z.tolist()
    if x0 is None:
        xk, Pk = zl[0], math.inf
    else:
        xk, Pk = float(x0), float(P0)
    for k in range(n):
        Pk += q_psd * dtl[k]  # random-walk propagation
        Pp[k] = Pk
        Kk = 1.0 if math.isinf(Pk) else Pk / (Pk + r)  # (15)
        xk += Kk * (zl[k] - xk)  # (16)–(17)
        Pk = r if math.isinf(Pk) else (1.0 - Kk) * Pk  # (18)
        x[k], P[k], K[k] = xk, Pk, Kk
    return x, P, K, Pp


def local_level_smoother(
    x: np.ndarray, P: np.ndarray, P_prior: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """RTS smoother for the output of :func:`local_level_filter` (returns copies)."""
    xs, Ps = x.copy(), P.copy()
    _rts_scalar(xs, Ps, P_prior)
    return xs, Ps


def prefilter_axis(t, a, cfg: PrefilterConfig, still=None, name: str = "a") -> PrefilterResult:
    """Bias removal (indirect KF) then noise removal (direct KF) on one accelerometer axis.

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times [s], finite and strictly increasing.
    a : array_like, shape (N,)
        Measured specific force [m/s²].
    cfg : PrefilterConfig
    still : array_like of bool, shape (N,), optional
        Samples at rest; default ``t - t[0] < cfg.still_s``.
    name : str
        Name of ``a`` in error messages.

    Returns
    -------
    PrefilterResult
    """
    if not isinstance(cfg, PrefilterConfig):
        raise PrefilterError(f"cfg must be a PrefilterConfig, got {type(cfg).__name__}")
    t = _check_time(t)
    a = _as_series(name, a, t.size)
    mask = _still_mask(t, cfg, still)
    smooth = cfg.mode == "offline"
    b, bP = bias_filter(
        t, a, mask, cfg.white_var, cfg.bias0, cfg.bias0_var, cfg.bias_rw_psd, smooth=smooth
    )
    x, P, _, Pp = local_level_filter(t, a - b, cfg.accel_rw_psd, cfg.white_var)
    if smooth:
        x, P = local_level_smoother(x, P, Pp)
    return PrefilterResult(filtered=x, bias=b, bias_var=bP, var=P, n_still=int(mask.sum()))


def prefilter_accel(t, ax, ay, cfg: PrefilterConfig, still=None) -> tuple[np.ndarray, np.ndarray]:
    """Pre-filter both accelerometer axes (SPEC §5): the values ``a_{x,mf}, a_{y,mf}`` of (19)–(20).

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times [s], finite and strictly increasing.
    ax, ay : array_like, shape (N,)
        Measured body-frame specific force, forward and leftward [m/s²].
    cfg : PrefilterConfig
    still : array_like of bool, shape (N,), optional
        Samples at rest (true specific force zero); default the first ``cfg.still_s``
        seconds.

    Returns
    -------
    ax_f, ay_f : ndarray, shape (N,)
        Bias- and noise-filtered specific force [m/s²].

    Raises
    ------
    PrefilterError
        Non-finite values, non-monotonic ``t``, mismatched lengths (the message names
        ``t``, ``ax`` or ``ay``), or a malformed ``still`` mask.
    """
    t = _check_time(t)
    rx = prefilter_axis(t, ax, cfg, still, name="ax")
    ry = prefilter_axis(t, ay, cfg, still, name="ay")
    return rx.filtered, ry.filtered
