"""Figures of the vehicle identification (9): torque fit, held-out re-simulation, identifiability.

Each function returns a :class:`matplotlib.figure.Figure` built without pyplot (no
global state, no display, no file I/O); the caller saves it.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from matplotlib.figure import Figure

__all__ = ["plot_torque_fit", "plot_resimulation", "plot_output_error", "plot_identifiability"]


def _stride(n: int, max_points: int) -> int:
    return max(1, int(np.ceil(n / max_points)))


def plot_torque_fit(prediction: Mapping, max_points: int = 20000) -> Figure:
    """Measured against predicted drive and steering torques.

    Parameters
    ----------
    prediction : mapping
        The output of :func:`carfuse.ident.vehicle.predict_torques`: either filtered
        (``t_d``, ``t_s`` and the four torque arrays) or unfiltered (``t``).
    max_points : int
        At most this many points per curve (evenly strided).

    Returns
    -------
    Figure
        Two panels (drive row (7), steering row (8)): measured and predicted torque
        [N m] against time [s], titled with the residual rms.
    """
    fig = Figure(figsize=(8, 5.5), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    filtered = "t_d" in prediction
    for ax, key, title in zip(
        axes, ("d", "s"), ("drive torque τ_d (7)", "steering torque τ_s (8)"), strict=True
    ):
        t = np.asarray(prediction[f"t_{key}"] if filtered else prediction["t"], float)
        y = np.asarray(prediction[f"tau_{key}_measured"], float)
        yh = np.asarray(prediction[f"tau_{key}_predicted"], float)
        k = _stride(t.size, max_points)
        rms = float(np.sqrt(np.mean((y - yh) ** 2)))
        ax.plot(t[::k], y[::k], ".", ms=1.5, color="0.5", label="measured (motor current × n K_m)")
        ax.plot(t[::k], yh[::k], lw=0.9, color="C0", label="predicted Y ρ̂ (9)")
        ax.set_ylabel("N m")
        ax.set_title(f"{title}{', prefiltered' if filtered else ''}: residual rms {rms:.3g} N m")
        ax.legend(loc="upper right", fontsize="small")
    axes[-1].set_xlabel("t [s]")
    return fig


def plot_resimulation(
    validation: Mapping,
    max_points: int = 20000,
    title: str = "held-out log",
    label: str = "re-simulated",
) -> Figure:
    """Held-out log against its re-simulation with the identified parameters.

    Parameters
    ----------
    validation : mapping
        The output of :func:`carfuse.ident.vehicle.validate_resimulation` (or a trace of
        the output-error fit, same keys).
    title, label : str
        Panel title prefix and legend label of the simulated trace.

    Returns
    -------
    Figure
        ``ω₁`` [rad/s] and ``δ`` [rad] against time [s], reference and simulated,
        titled with the fit %.
    """
    fig = Figure(figsize=(8, 5.5), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    t = np.asarray(validation["t"], float)
    k = _stride(t.size, max_points)
    ref = validation.get("reference", "measured")
    for ax, label, fit_key, unit in (
        (axes[0], "omega1", "fit_percent_omega", "ω₁ [rad/s]"),
        (axes[1], "delta", "fit_percent_delta", "δ [rad]"),
    ):
        ax.plot(
            t[::k],
            np.asarray(validation[f"{label}_reference"])[::k],
            lw=0.8,
            color="0.5",
            label=ref,
        )
        ax.plot(
            t[::k],
            np.asarray(validation[f"{label}_simulated"])[::k],
            lw=1.0,
            color="C0",
            label=label,
        )
        ax.set_ylabel(unit)
        ax.set_title(f"{title}, {unit.split()[0]}: fit {validation[fit_key]:.2f} %")
        ax.legend(loc="upper right", fontsize="small")
    axes[-1].set_xlabel("t [s]")
    return fig


def plot_output_error(traces, max_points: int = 20000) -> Figure:
    """Per identification run, measured against simulated ``ω₁`` and ``δ``.

    Parameters
    ----------
    traces : sequence of mapping
        The ``traces`` of :func:`carfuse.ident.vehicle.identify_vehicle` (output-error
        fit: each multiple-shooting segment from its fitted initial state).

    Returns
    -------
    Figure
        Two panels per run (``ω₁`` [rad/s], ``δ`` [rad] against time [s]), titled with
        the run's name and fit %.
    """
    n = max(len(traces), 1)
    fig = Figure(figsize=(8, 3.2 * n), layout="constrained")
    axes = np.atleast_1d(fig.subplots(2 * n, 1))
    for q, tr in enumerate(traces):
        t = np.asarray(tr["t"], float)
        k = _stride(t.size, max_points)
        for ax, label, key, unit in (
            (axes[2 * q], "omega1", "fit_percent_omega", "ω₁ [rad/s]"),
            (axes[2 * q + 1], "delta", "fit_percent_delta", "δ [rad]"),
        ):
            ax.plot(t[::k], np.asarray(tr[f"{label}_reference"])[::k], lw=0.6, color="0.55",
                    label="measured")  # fmt: skip
            ax.plot(t[::k], np.asarray(tr[f"{label}_simulated"])[::k], lw=0.9, color="C0",
                    label="simulated (output error)")  # fmt: skip
            ax.set_ylabel(unit)
            ax.set_title(f"run {tr['name']}, {unit.split()[0]}: fit {tr[key]:.2f} %")
            ax.legend(loc="upper right", fontsize="small")
    axes[-1].set_xlabel("t [s]")
    return fig


def plot_identifiability(result: Mapping) -> Figure:
    """Singular values of the column-scaled weighted regressor and the correlation matrix.

    Parameters
    ----------
    result : mapping
        The dict of :func:`carfuse.ident.vehicle.identify_vehicle`.

    Returns
    -------
    Figure
        Left: singular values (log scale) with the numerical threshold
        ``sv_rtol · s_max``; right: the parameter correlation matrix (ρ and shapes),
        not-identified parameters marked with ``*``.
    """
    ident = result["identifiability"]
    sv = np.asarray(ident["singular_values"], float)
    names = list(result["parameter_names"])
    corr = np.array(
        [[np.nan if v is None else v for v in row] for row in result["correlation"]], float
    )
    fig = Figure(figsize=(10, 4.5), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2, width_ratios=(1, 1.4))
    pos = np.where(sv > 0, sv, np.nan)
    ax1.semilogy(np.arange(1, sv.size + 1), pos, "o-", color="C0")
    if sv.size and np.nanmax(pos) > 0:
        ax1.axhline(
            ident["sv_rtol"] * np.nanmax(pos), color="C3", ls="--", label="numerical threshold"
        )
        ax1.legend(loc="lower left", fontsize="small")
    ax1.set_xlabel("index")
    ax1.set_ylabel("singular value")
    ax1.set_title(f"column-scaled weighted regressor, cond {ident['condition_number']:.3g}")
    im = ax2.imshow(corr, vmin=-1, vmax=1, cmap="RdBu_r")
    weak = set(ident["not_identified"])
    labels = [f"{n}*" if n in weak else n for n in names]
    ax2.set_xticks(range(len(names)), labels, rotation=90, fontsize="small")
    ax2.set_yticks(range(len(names)), labels, fontsize="small")
    ax2.set_title("parameter correlation (* not identified)")
    fig.colorbar(im, ax=ax2, shrink=0.8)
    return fig
