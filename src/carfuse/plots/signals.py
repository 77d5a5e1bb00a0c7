"""Figures 5–10 of the paper: the simulated motor currents and sensor outputs.

Each function takes the in-memory log of the ``paper`` scenario (``dict`` of
signals as :func:`carfuse.logs.read_signals` returns it; docs/contracts.md,
"Signals") and returns a :class:`matplotlib.figure.Figure`. Call them inside
:func:`carfuse.plots.style.plot_style`.

Where the bag carries the truth (a simulated log), the sensor figures also show
the true quantity and, in a lower panel, the sensor error ``measured − truth``:
the error is what the noise models of section 6 describe.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from carfuse.plots.style import PlotInputError, line_kwargs, new_figure

__all__ = [
    "require_signals",
    "wrap_angle",
    "plot_motor_current",
    "plot_sensor",
    "plot_tachometer",
    "plot_accelerometer",
    "plot_compass",
]


def require_signals(
    signals: Mapping[str, pd.DataFrame], names: Sequence[str], source: str = "log"
) -> None:
    """Check that every signal in ``names`` is present with columns ``t`` and ``value``.

    Raises
    ------
    PlotInputError
        Naming the source (a bag path), the missing signal and the ones present.
    """
    for n in names:
        if n not in signals:
            raise PlotInputError(
                f"{source}: signal {n!r} missing (needed for this figure); "
                f"present: {sorted(signals)}"
            )
        df = signals[n]
        for col in ("t", "value"):
            if col not in df.columns:
                raise PlotInputError(f"{source}: signal {n!r} has no column {col!r}")
        if len(df) < 2:
            raise PlotInputError(f"{source}: signal {n!r} has {len(df)} samples, need >= 2")


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap angles to [−π, π) [rad]."""
    return (np.asarray(a, float) + np.pi) % (2.0 * np.pi) - np.pi


def _tv(signals: Mapping[str, pd.DataFrame], name: str) -> tuple[np.ndarray, np.ndarray]:
    df = signals[name]
    return df["t"].to_numpy(float), df["value"].to_numpy(float)


def plot_motor_current(
    signals: Mapping[str, pd.DataFrame],
    motor: str,
    title: str | None = None,
    source: str = "log",
) -> Figure:
    """Figure 5 (``motor="steer"``) or 6 (``motor="drive"``): armature voltage and current.

    Parameters
    ----------
    signals : mapping of str to DataFrame
        Needs ``<motor>_voltage`` [V] and ``<motor>_current`` [A].
    motor : {"drive", "steer"}
    title : str, optional
    source : str
        Named in error messages.

    Returns
    -------
    Figure
        Two panels sharing the time axis: applied voltage (the input of the
        simulation, a sawtooth for the drive motor) and measured current.
    """
    if motor not in ("drive", "steer"):
        raise PlotInputError(f"motor must be 'drive' or 'steer', got {motor!r}")
    v, i = f"{motor}_voltage", f"{motor}_current"
    require_signals(signals, [v, i], source)
    fig, (ax_v, ax_i) = new_figure(2, 1, sharex=True, height_ratios=[1, 2])
    t, val = _tv(signals, v)
    ax_v.plot(t, val, **line_kwargs(v))
    ax_v.set_ylabel("voltage [V]")
    ax_v.legend(loc="upper right")
    t, val = _tv(signals, i)
    ax_i.plot(t, val, **line_kwargs(i))
    ax_i.set_ylabel("current [A]")
    ax_i.set_xlabel("time t [s]")
    ax_i.legend(loc="upper right")
    name = "steering" if motor == "steer" else "drive"
    ax_v.set_title(title or f"{name}-motor current")
    return fig


def plot_sensor(
    signals: Mapping[str, pd.DataFrame],
    measured: str,
    truth: str | None,
    style: str,
    quantity: str,
    unit: str,
    title: str,
    angle: bool = False,
    source: str = "log",
) -> Figure:
    """A measured sensor signal, with the truth and the error panel when the truth is there.

    Parameters
    ----------
    signals : mapping of str to DataFrame
    measured : str
        Signal name of the sensor output.
    truth : str or None
        Signal name of the true quantity; ``None`` or absent from ``signals``: no
        truth line and no error panel (a recorded log).
    style : str
        Key of :data:`carfuse.plots.style.SIGNAL_STYLES` for the measured line.
    quantity, unit : str
        Axis label parts, e.g. ``"wheel rate ω₁"``, ``"rad/s"``.
    title : str
    angle : bool
        The error is wrapped to [−π, π) (headings).
    source : str
        Named in error messages.

    Returns
    -------
    Figure
    """
    require_signals(signals, [measured], source)
    have_truth = truth is not None and truth in signals
    if have_truth:
        require_signals(signals, [truth], source)
        fig, (ax, ax_e) = new_figure(2, 1, sharex=True, height_ratios=[2, 1])
    else:
        fig, ax = new_figure(1, 1)
        ax_e = None
    t, y = _tv(signals, measured)
    if angle:
        # headings come wrapped from the quaternion; unwrap them so a turn past ±π
        # draws as a continuous line
        y = np.unwrap(y)
    ax.plot(t, y, **line_kwargs(style))
    if have_truth:
        tt, yt = _tv(signals, truth)
        if angle:
            yt = np.unwrap(yt)
        # thinner and below the measurement, which would otherwise be hidden under it
        ax.plot(tt, yt, **line_kwargs("truth", linewidth=0.9, zorder=2.5))
        # the truth is sampled with the sensors in a simulated bag; interpolate anyway
        # so a truth at another rate still gives an error on the sensor's grid
        ref = np.interp(t, tt, yt)
        err = wrap_angle(y - ref) if angle else y - ref
        ax_e.plot(t, err, **line_kwargs("error"))
        ax_e.axhline(0.0, color="#000000", linewidth=0.6, zorder=1)
        ax_e.set_ylabel(f"error [{unit}]")
        ax_e.set_xlabel("time t [s]")
        ax_e.legend(loc="upper right")
    else:
        ax.set_xlabel("time t [s]")
    ax.set_ylabel(f"{quantity} [{unit}]")
    ax.legend(loc="best")
    ax.set_title(title)
    return fig


def plot_tachometer(signals: Mapping[str, pd.DataFrame], source: str = "log") -> Figure:
    """Figure 7: simulated tachometer output, front-left wheel rate ω₁ [rad/s]."""
    return plot_sensor(
        signals,
        "tachometer",
        "truth_omega1",
        "measured_tachometer",
        "wheel rate ω₁",
        "rad/s",
        "simulated tachometer output",
        source=source,
    )


def plot_accelerometer(
    signals: Mapping[str, pd.DataFrame], axis: str, source: str = "log"
) -> Figure:
    """Figures 8 (``axis="x"``) and 9 (``"y"``): simulated accelerometer output [m/s²].

    Body axes (x forward, y left), specific force at the reference point.
    """
    if axis not in ("x", "y"):
        raise PlotInputError(f"accelerometer axis must be 'x' or 'y', got {axis!r}")
    return plot_sensor(
        signals,
        f"accel_{axis}",
        f"truth_accel_{axis}",
        "measured_accelerometer",
        f"specific force a_{axis} (body {axis})",
        "m/s²",
        f"simulated accelerometer output, {axis.upper()} axis",
        source=source,
    )


def plot_compass(signals: Mapping[str, pd.DataFrame], source: str = "log") -> Figure:
    """Figure 10: simulated compass output, heading θ [rad] (ENU, counter-clockwise)."""
    return plot_sensor(
        signals,
        "compass",
        "truth_theta",
        "measured_compass",
        "heading θ",
        "rad",
        "simulated compass output",
        angle=True,
        source=source,
    )
