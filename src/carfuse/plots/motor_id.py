"""Figures of the motor identification (10): validation, residual tests, Bode with band.

Each function returns a :class:`matplotlib.figure.Figure` built without pyplot (no
global state, no display, no file I/O); the caller saves it.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from carfuse.ident.motor import MotorFit, MotorModel

__all__ = ["plot_validation", "plot_residual_tests", "plot_bode"]


def plot_validation(fit: MotorFit, max_points: int = 20000) -> Figure:
    """Measured against simulated current on the validation data, and the residual.

    Parameters
    ----------
    fit : MotorFit
    max_points : int
        At most this many points are drawn (evenly strided) to keep files small.

    Returns
    -------
    Figure
        Top: measured and simulated current [A] against time [s], with the fit %;
        bottom: residual [A].
    """
    t, y, yh = fit.t_val, fit.current_val, fit.simulated_val
    step = max(1, int(np.ceil(t.size / max_points)))
    fig = Figure(figsize=(8, 5), layout="constrained")
    ax1, ax2 = fig.subplots(2, 1, sharex=True, height_ratios=(3, 1))
    ax1.plot(t[::step], y[::step], lw=0.8, color="0.5", label="measured")
    ax1.plot(t[::step], yh[::step], lw=1.0, color="C0", label="simulated (10)")
    which = "validation" if fit.n_validation else "estimation"
    pct = fit.fit_percent_validation if fit.n_validation else fit.fit_percent_estimation
    ax1.set_title(f"{fit.model.motor} motor, {which} data: fit {pct:.2f} %")
    ax1.set_ylabel("current [A]")
    ax1.legend(loc="upper right")
    ax2.plot(t[::step], (y - yh)[::step], lw=0.6, color="C3")
    ax2.set_ylabel("residual [A]")
    ax2.set_xlabel("time [s]")
    return fig


def plot_residual_tests(fit: MotorFit) -> Figure:
    """Residual autocorrelation and residual-input cross-correlation with their bands.

    Returns
    -------
    Figure
        Top: normalised autocorrelation of the residual at lags 0..L with the
        ``±z/sqrt(N)`` band and the Ljung-Box p-value; bottom: cross-correlation with
        the input at lags -L..L with the classical band and the band that also carries
        the parameter uncertainty.
    """
    r = fit.residuals
    fig = Figure(figsize=(8, 5), layout="constrained")
    ax1, ax2 = fig.subplots(2, 1)
    lags, acf = r["acf_lags"], r["acf"]
    ax1.vlines(lags[1:], 0, acf[1:], color="C0")
    ax1.plot(lags[1:], acf[1:], "o", ms=3, color="C0")
    ax1.axhspan(-r["acf_band"], r["acf_band"], color="C0", alpha=0.15, lw=0)
    ax1.axhline(0, color="k", lw=0.5)
    lvl = int(round(100 * r["level"]))
    ax1.set_title(f"residual autocorrelation ({lvl} % band), Ljung-Box p = {r['ljung_box_p']:.3g}")
    ax1.set_xlabel("lag [samples]")
    xl, xc = r["xcorr_lags"], r["xcorr"]
    ax2.vlines(xl, 0, xc, color="C1")
    ax2.plot(xl, xc, "o", ms=3, color="C1")
    ax2.axhspan(
        -r["xcorr_band"],
        r["xcorr_band"],
        color="C1",
        alpha=0.15,
        lw=0,
        label="independent of the input",
    )
    ax2.plot(
        xl,
        r["xcorr_band_with_parameters"],
        "--",
        color="C1",
        lw=0.8,
        label="+ parameter uncertainty",
    )
    ax2.plot(xl, -r["xcorr_band_with_parameters"], "--", color="C1", lw=0.8)
    ax2.axhline(0, color="k", lw=0.5)
    ax2.set_title(f"residual-input cross-correlation ({lvl} % bands)")
    ax2.set_xlabel("lag [samples] (residual after input)")
    ax2.legend(loc="upper right", fontsize="small")
    return fig


def plot_bode(
    model: MotorModel,
    omega: np.ndarray | None = None,
    n_samples: int = 400,
    seed: int = 0,
    level: float = 0.95,
) -> Figure:
    """Bode magnitude and phase of ``I(s)/V(s)`` with its uncertainty band.

    The band is pointwise, from ``n_samples`` coefficient vectors drawn from the
    estimated covariance with ``np.random.default_rng(seed)``
    (:meth:`MotorModel.frequency_response_band`). The model's extra input delay, if
    any, is not part of ``G(s)`` and is not drawn.

    Parameters
    ----------
    model : MotorModel
    omega : ndarray, optional
        Frequencies [rad/s]; default 400 log-spaced points two decades around the
        poles and zero, capped at the Nyquist frequency of the estimation data.
    n_samples, seed, level
        Band construction.

    Returns
    -------
    Figure
    """
    if omega is None:
        marks = np.abs(np.concatenate([model.poles(), [model.zero()]]))
        marks = marks[marks > 0]
        lo = 0.1 * marks.min() if marks.size else 1.0
        hi = min(10.0 * marks.max() if marks.size else 1e3, np.pi / model.sample_time_s)
        omega = np.geomspace(lo, max(hi, 10 * lo), 400)
    b = model.frequency_response_band(omega, n_samples=n_samples, seed=seed, level=level)
    fig = Figure(figsize=(7, 6), layout="constrained")
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    db = 20 * np.log10(b["mag"])
    ax1.fill_between(
        omega,
        20 * np.log10(b["mag_lo"]),
        20 * np.log10(b["mag_hi"]),
        color="C0",
        alpha=0.25,
        lw=0,
        label=f"{int(100 * level)} % band",
    )
    ax1.semilogx(omega, db, color="C0", label="estimate")
    ax1.set_ylabel("|I/V| [dB re 1 A/V]")
    ax1.set_title(f"{model.motor} motor: identified (10), {model.structure}")
    ax1.legend(loc="best", fontsize="small")
    ax2.fill_between(omega, b["phase_lo_deg"], b["phase_hi_deg"], color="C0", alpha=0.25, lw=0)
    ax2.semilogx(omega, b["phase_deg"], color="C0")
    ax2.set_ylabel("phase [deg]")
    ax2.set_xlabel("frequency [rad/s]")
    for ax in (ax1, ax2):
        ax.grid(True, which="both", lw=0.3)
    return fig
