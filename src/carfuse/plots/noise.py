"""Figures of the noise stage: ACF of the innovations ``n`` with its band, histogram of
``n`` against the normal density, Allan deviation with the fitted model's prediction.

Every function draws into a given :class:`matplotlib.axes.Axes` or, without one,
creates a :class:`matplotlib.figure.Figure` on the Agg canvas (no pyplot, no global
figure state), and returns the Figure. Nothing is written to disk here: the caller
saves (and attaches provenance). ``svg.hashsalt`` is fixed so SVG output is
byte-reproducible.
"""

from __future__ import annotations

import math

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from scipy import stats

from carfuse.noise import diagnostics as _diag
from carfuse.noise.allan import BIAS_INSTABILITY_FACTOR

__all__ = [
    "SVG_HASHSALT",
    "channel_figure",
    "plot_allan",
    "plot_innovation_acf",
    "plot_innovation_histogram",
]

#: Salt of the SVG element ids (reproducible SVG files).
SVG_HASHSALT = "carfuse"
if matplotlib.rcParams.get("svg.hashsalt") is None:
    matplotlib.rcParams["svg.hashsalt"] = SVG_HASHSALT


def _axes(ax, figsize=(5.0, 3.5)):
    if ax is not None:
        return ax, ax.figure
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig.add_subplot(1, 1, 1), fig


def plot_innovation_acf(n, nlags: int = 50, ax=None, *, title: str | None = None):
    """Autocorrelation of the innovations with the 95 % band ``+-1.96/sqrt(M)``.

    Parameters
    ----------
    n : array_like, shape (M,)
        Standardised innovations (e.g. :func:`carfuse.noise.whiten`).
    nlags : int
        Lags shown (samples).
    ax : matplotlib Axes, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    ax, fig = _axes(ax)
    n = np.asarray(n, dtype=float)
    nlags = int(min(nlags, n.size - 1))
    rho = _diag.acf(n, nlags)[1:]
    lags = np.arange(1, nlags + 1)
    band = float(stats.norm.ppf(0.975)) / math.sqrt(n.size)
    ax.vlines(lags, 0.0, rho, color="C0", lw=1.2)
    ax.plot(lags, rho, "o", color="C0", ms=3)
    ax.axhspan(-band, band, color="0.85", zorder=0, label=f"95 % band ±{band:.2g}")
    ax.axhline(0.0, color="0.3", lw=0.6)
    inside = float(np.mean(np.abs(rho) <= band))
    ax.set_xlabel("lag (samples)")
    ax.set_ylabel("autocorrelation of n")
    ax.set_title(title or f"ACF of the innovations ({100 * inside:.0f} % inside the band)")
    ax.legend(loc="upper right", fontsize="small")
    return fig


def plot_innovation_histogram(n, ax=None, *, bins: int | None = None, title: str | None = None):
    """Histogram of the innovations (density) against the standard normal pdf.

    Parameters
    ----------
    n : array_like, shape (M,)
    ax : matplotlib Axes, optional
    bins : int, optional
        Default: Freedman-Diaconis, at most 100.

    Returns
    -------
    matplotlib.figure.Figure
    """
    ax, fig = _axes(ax)
    n = np.asarray(n, dtype=float)
    if bins is None:
        edges = np.histogram_bin_edges(n, bins="fd")
        bins = int(min(max(edges.size - 1, 10), 100))
    ax.hist(n, bins=bins, density=True, color="C0", alpha=0.6, label="n")
    lim = max(4.0, float(np.max(np.abs(n))))
    x = np.linspace(-lim, lim, 400)
    ax.plot(x, stats.norm.pdf(x), color="C3", lw=1.5, label="N(0, 1)")
    ax.set_xlabel("standardised innovation n")
    ax.set_ylabel("density")
    p = stats.normaltest(n).pvalue
    ax.set_title(title or f"Innovations vs normal (D'Agostino p = {p:.2g})")
    ax.legend(loc="upper right", fontsize="small")
    return fig


def plot_allan(
    allan: dict, ax=None, *, unit: str = "", title: str | None = None, show_terms: bool = True
):
    """Allan deviation with its confidence band, the model's prediction and the
    IEEE 952 lines.

    Parameters
    ----------
    allan : dict
        ``result["allan"]`` of :func:`carfuse.noise.characterise_channel` (keys
        ``tau_s``, ``adev``, ``ci_lo``, ``ci_hi``, optional ``model_adev``, ``ieee952``).
    ax : matplotlib Axes, optional
    unit : str
        Unit of the signal, for the axis label.
    show_terms : bool
        Draw ``N/sqrt(tau)``, ``K sqrt(tau/3)`` and ``0.664 B``.

    Returns
    -------
    matplotlib.figure.Figure
    """
    ax, fig = _axes(ax)
    tau = np.asarray(allan["tau_s"], dtype=float)
    adev = np.asarray(allan["adev"], dtype=float)
    lo = np.asarray(allan["ci_lo"], dtype=float)
    hi = np.asarray(allan["ci_hi"], dtype=float)
    ci = allan.get("ci", 0.95)
    ax.fill_between(tau, lo, hi, color="C0", alpha=0.25, lw=0, label=f"{100 * ci:.0f} % interval")
    ax.loglog(tau, adev, "o-", color="C0", ms=3, lw=1, label="overlapping ADEV")
    if allan.get("model_adev") is not None:
        ax.loglog(tau, allan["model_adev"], "-", color="C3", lw=1.5, label="fitted model")
    if show_terms:
        _draw_terms(ax, tau, allan)
    ax.set_xlabel("averaging time τ (s)")
    ax.set_ylabel(f"Allan deviation ({unit})" if unit else "Allan deviation")
    ax.set_title(title or "Allan deviation")
    ax.grid(True, which="both", lw=0.3, color="0.8")
    ax.legend(loc="best", fontsize="x-small")
    return fig


def _draw_terms(ax, tau: np.ndarray, allan: dict) -> None:
    """Each term's asymptote: the fitted model's (``model_terms``) if present, else the
    IEEE 952 read-offs of the measured curve (``ieee952``)."""
    model = allan.get("model_terms")
    terms = model or allan.get("ieee952") or {}
    src = "model" if model else "read-off"
    N = terms.get("N_total", terms.get("N")) if model else terms.get("N")
    lines = [
        (N, lambda v: v / np.sqrt(tau), "C2", f"N ({src}) = {N or 0:.3g}"),
        (terms.get("K"), lambda v: v * np.sqrt(tau / 3.0), "C4", f"K = {terms.get('K') or 0:.3g}"),
        (
            terms.get("R"),
            lambda v: v * tau / math.sqrt(2.0),
            "C5",
            f"R = {terms.get('R') or 0:.3g}",
        ),
    ]
    for value, curve, color, label in lines:
        if value:
            ax.loglog(tau, curve(value), ":", color=color, lw=1, label=label)
    if terms.get("B"):
        flat = bool(model) or terms.get("B_flat")
        kind = "B" if flat else "B (upper bound)"
        level = terms["B"] * BIAS_INSTABILITY_FACTOR
        ax.axhline(level, color="C1", ls=":", lw=1, label=f"0.664 {kind} = {level:.3g}")
    if model and model.get("quant_step"):
        qn = math.sqrt(model["quant_var"] * tau[0]) if tau.size else 0.0
        ax.loglog(tau, qn / np.sqrt(tau), "--", color="0.5", lw=0.8, label="quantiser step²/12")


def channel_figure(n, result: dict, *, nlags: int = 50):
    """The three panels of one channel side by side.

    Parameters
    ----------
    n : array_like
        Innovations, :func:`carfuse.noise.whiten` ``(values, result)``.
    result : dict
        :func:`carfuse.noise.characterise_channel` result.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = Figure(figsize=(13.0, 3.8), layout="constrained")
    FigureCanvasAgg(fig)
    axs = fig.subplots(1, 3)
    plot_innovation_acf(n, nlags, axs[0])
    plot_innovation_histogram(n, axs[1])
    plot_allan(result["allan"], axs[2], unit=result.get("unit", ""))
    verdict = "accepted" if result.get("accepted") else "not accepted"
    if result.get("a") is not None and result.get("k2") is not None:
        what = f"a = {result['a']:.4g}, k² = {result['k2']:.3g} {result['units']['k2']}"
    else:
        n_states = result.get("discrete", {}).get("n_states")
        what = f"{n_states} filter states"
    fig.suptitle(f"{result['channel']}: {result['model']} ({verdict}), {what}")
    return fig
