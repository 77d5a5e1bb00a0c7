"""Figures 11–16 of the paper and the single-run estimator comparison.

All draw from ``fusion/estimates.parquet`` (docs/contracts.md, "Stage artifacts"):
long format with columns ``estimator``, ``t`` [s], ``x``, ``y`` [m], ``theta`` [rad]
and optionally ``var_x``, ``var_y`` [m²], ``var_theta`` [rad²]; ``estimator`` ∈
:data:`carfuse.plots.style.ESTIMATORS` and ``truth`` is one of them. The compass has
only a heading (``x``, ``y`` NaN).

Errors are ``estimate − truth`` on the estimator's own time grid (the truth is
interpolated linearly onto it; headings are unwrapped before interpolating and the
heading error is wrapped to [−π, π)).

The paper's "Kalman estimate" is the filter on the observable subsystem (section 8),
``kf_observable``; its "sensors alone" are odometry (tachometer + potentiometer,
(1)–(3)) and accelerometer dead reckoning ((21)–(25)) for position, compass and
odometry for heading.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from carfuse.plots.signals import wrap_angle
from carfuse.plots.style import ESTIMATORS, PlotInputError, band_kwargs, line_kwargs, new_figure

__all__ = [
    "ESTIMATE_COLUMNS",
    "PAPER_KALMAN",
    "POSITION_SENSORS",
    "HEADING_SENSORS",
    "check_estimates",
    "read_estimates",
    "estimate_errors",
    "plot_position",
    "plot_position_error",
    "plot_heading",
    "plot_heading_error",
    "plot_estimator_errors",
    "plot_trajectory",
]

#: Required columns of ``fusion/estimates.parquet``.
ESTIMATE_COLUMNS = ("estimator", "t", "x", "y", "theta")
#: The estimator the paper's figures call "Kalman".
PAPER_KALMAN = "kf_observable"
#: The single-sensor position and heading sources of figures 11–16.
POSITION_SENSORS = ("odometry", "accelerometer")
HEADING_SENSORS = ("compass", "odometry")

_AXIS = {"x": ("x", "position X"), "y": ("y", "position Y")}


def check_estimates(df: pd.DataFrame, source: str = "estimates") -> pd.DataFrame:
    """Validate an estimates table and return it sorted by (estimator order, t).

    Raises
    ------
    PlotInputError
        Naming ``source`` and the column or estimator that breaks the contract.
    """
    if not isinstance(df, pd.DataFrame):
        raise PlotInputError(f"{source}: expected a DataFrame, got {type(df).__name__}")
    missing = [c for c in ESTIMATE_COLUMNS if c not in df.columns]
    if missing:
        raise PlotInputError(
            f"{source}: column(s) {missing} missing; expected {list(ESTIMATE_COLUMNS)} "
            f"(+ optional var_x, var_y, var_theta), found {list(df.columns)}"
        )
    names = pd.unique(df["estimator"].astype(str))
    unknown = sorted(set(names) - set(ESTIMATORS))
    if unknown:
        raise PlotInputError(
            f"{source}: column 'estimator' has unknown value(s) {unknown}; "
            f"expected a subset of {list(ESTIMATORS)}"
        )
    if "truth" not in names:
        raise PlotInputError(f"{source}: column 'estimator' has no 'truth' rows")
    out = df.copy()
    out["estimator"] = out["estimator"].astype(str)
    order = {n: i for i, n in enumerate(ESTIMATORS)}
    out["_o"] = out["estimator"].map(order)
    out = out.sort_values(["_o", "t"], kind="stable").drop(columns="_o").reset_index(drop=True)
    for name, g in out.groupby("estimator", sort=False):
        t = g["t"].to_numpy(float)
        if t.size < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise PlotInputError(
                f"{source}: estimator {name!r}: column 't' must be finite and strictly "
                f"increasing with >= 2 samples"
            )
    return out


def read_estimates(path) -> pd.DataFrame:
    """Read and validate ``fusion/estimates.parquet``."""
    try:
        df = pd.read_parquet(path)
    except FileNotFoundError as exc:
        raise PlotInputError(f"{path}: estimates file not found") from exc
    except Exception as exc:  # pyarrow raises several types for a corrupt file
        raise PlotInputError(f"{path}: not a readable parquet file ({exc})") from exc
    return check_estimates(df, source=str(path))


def _get(df: pd.DataFrame, name: str, source: str) -> pd.DataFrame:
    g = df[df["estimator"] == name]
    if g.empty:
        present = list(pd.unique(df["estimator"]))
        raise PlotInputError(
            f"{source}: estimator {name!r} has no rows (needed for this figure); present: {present}"
        )
    return g


def estimate_errors(df: pd.DataFrame, source: str = "estimates") -> pd.DataFrame:
    """Errors of every non-truth estimator against the truth.

    Returns
    -------
    DataFrame
        Columns ``estimator``, ``t`` [s], ``err_x``, ``err_y`` [m], ``err_theta`` [rad]
        (wrapped), and ``sd_x``, ``sd_y`` [m], ``sd_theta`` [rad] (the estimator's own
        standard deviation, NaN where it gives none).
    """
    df = check_estimates(df, source)
    tr = _get(df, "truth", source)
    tt = tr["t"].to_numpy(float)
    tx, ty = tr["x"].to_numpy(float), tr["y"].to_numpy(float)
    tth = np.unwrap(tr["theta"].to_numpy(float))
    parts = []
    for name, g in df.groupby("estimator", sort=False):
        if name == "truth":
            continue
        t = g["t"].to_numpy(float)
        part = {
            "estimator": name,
            "t": t,
            "err_x": g["x"].to_numpy(float) - np.interp(t, tt, tx),
            "err_y": g["y"].to_numpy(float) - np.interp(t, tt, ty),
            "err_theta": wrap_angle(g["theta"].to_numpy(float) - np.interp(t, tt, tth)),
        }
        part["gap"] = g["gap"].to_numpy(bool) if "gap" in g.columns else np.zeros(t.size, bool)
        for q in ("x", "y", "theta"):
            col = f"var_{q}"
            part[f"sd_{q}"] = (
                np.sqrt(np.clip(g[col].to_numpy(float), 0.0, None))
                if col in g.columns
                else np.full(t.size, np.nan)
            )
        parts.append(pd.DataFrame(part))
    cols = ["estimator", "t", "err_x", "err_y", "err_theta", "gap", "sd_x", "sd_y", "sd_theta"]
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=cols)


def plot_position(
    df: pd.DataFrame,
    axis: str,
    estimators: Sequence[str] = ("truth", *POSITION_SENSORS, PAPER_KALMAN),
    source: str = "estimates",
) -> Figure:
    """Figures 11 (``axis="x"``) and 13 (``"y"``): position from truth, sensors and Kalman.

    Parameters
    ----------
    df : DataFrame
        Estimates table (see module docstring).
    axis : {"x", "y"}
    estimators : sequence of str
        Drawn in this order; each must have rows.
    source : str
        Named in error messages.
    """
    col, what = _axis(axis)
    df = check_estimates(df, source)
    fig, ax = new_figure()
    for name in estimators:
        g = _get(df, name, source)
        ax.plot(g["t"], g[col], **line_kwargs(name))
    ax.set_xlabel("time t [s]")
    ax.set_ylabel(f"{what} [m]")
    ax.set_title(f"{what}: truth, sensors alone, Kalman estimate")
    ax.legend(loc="best")
    return fig


def _axis(axis: str) -> tuple[str, str]:
    if axis not in _AXIS:
        raise PlotInputError(f"axis must be 'x' or 'y', got {axis!r}")
    return _AXIS[axis]


def _error_axes(ax, err: pd.DataFrame, q: str, estimators: Sequence[str], sigma: float, source):
    for name in estimators:
        g = err[err["estimator"] == name]
        if g.empty:
            present = list(pd.unique(err["estimator"]))
            raise PlotInputError(
                f"{source}: estimator {name!r} has no rows (needed for this figure); "
                f"present: {present}"
            )
        e = g[f"err_{q}"].to_numpy(float)
        if not np.any(np.isfinite(e)):
            raise PlotInputError(f"{source}: estimator {name!r} has no finite {q!r} values")
        ax.plot(g["t"], e, **line_kwargs(name))
        sd = g[f"sd_{q}"].to_numpy(float)
        if sigma > 0 and np.any(np.isfinite(sd)):
            ax.fill_between(
                g["t"].to_numpy(float),
                -sigma * sd,
                sigma * sd,
                **band_kwargs(name, label=f"±{sigma:g}σ of {line_kwargs(name)['label']}"),
            )
    ax.axhline(0.0, color="#000000", linewidth=0.6, zorder=1)
    _shade_gaps(ax, err[err["estimator"].isin(list(estimators))])


def _shade_gaps(ax, err: pd.DataFrame) -> None:
    """Grey spans where an estimator of the figure was inside a log gap (no update)."""
    if "gap" not in err.columns or not err["gap"].any():
        return
    g = err.groupby("t", sort=True)["gap"].any()
    t, m = g.index.to_numpy(float), g.to_numpy(bool)
    edges = np.flatnonzero(np.diff(np.r_[0, m.astype(int), 0]))
    for k, (i, j) in enumerate(zip(edges[::2], edges[1::2], strict=True)):
        label = "gap in the log (predicted, no update)" if k == 0 else None
        ax.axvspan(t[i], t[j - 1], color="0.85", zorder=0, label=label)


def plot_position_error(
    df: pd.DataFrame,
    axis: str,
    estimators: Sequence[str] = (*POSITION_SENSORS, PAPER_KALMAN),
    sigma: float = 2.0,
    source: str = "estimates",
) -> Figure:
    """Figures 12 (``axis="x"``) and 14 (``"y"``): position error, sensors alone vs Kalman.

    Parameters
    ----------
    sigma : float
        Half-width of the shaded band in standard deviations of each estimator that
        reports a variance (0: no band).
    """
    col, what = _axis(axis)
    err = estimate_errors(df, source)
    fig, ax = new_figure()
    _error_axes(ax, err, col, estimators, sigma, source)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel(f"error in {what} [m]")
    ax.set_title(f"error in {what}: sensors alone vs Kalman estimate")
    ax.legend(loc="best")
    return fig


def plot_heading(
    df: pd.DataFrame,
    estimators: Sequence[str] = ("truth", *HEADING_SENSORS, PAPER_KALMAN),
    source: str = "estimates",
) -> Figure:
    """Figure 15: heading θ [rad] from truth, compass, odometry (tachometer) and Kalman."""
    df = check_estimates(df, source)
    fig, ax = new_figure()
    for name in estimators:
        g = _get(df, name, source)
        ax.plot(g["t"], np.unwrap(g["theta"].to_numpy(float)), **line_kwargs(name))
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("heading θ [rad]")
    ax.set_title("heading: truth, compass, odometry, Kalman estimate")
    ax.legend(loc="best")
    return fig


def plot_heading_error(
    df: pd.DataFrame,
    estimators: Sequence[str] = (*HEADING_SENSORS, PAPER_KALMAN),
    sigma: float = 2.0,
    source: str = "estimates",
) -> Figure:
    """Figure 16: heading error [rad], compass and odometry vs Kalman."""
    err = estimate_errors(df, source)
    fig, ax = new_figure()
    _error_axes(ax, err, "theta", estimators, sigma, source)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("heading error [rad]")
    ax.set_title("heading error: compass, odometry vs Kalman estimate")
    ax.legend(loc="best")
    return fig


def plot_estimator_errors(df: pd.DataFrame, source: str = "estimates") -> Figure:
    """Beyond the paper: X, Y and heading errors of every estimator of the run.

    Sensor-only estimators are drawn too, so the scale shows how far below them the
    fused estimates are; the panels use a symmetric-log scale for that reason (linear
    within ±1 mm / ±1 mrad).
    """
    err = estimate_errors(df, source)
    present = [n for n in ESTIMATORS if n != "truth" and n in set(err["estimator"])]
    fig, axes = new_figure(3, 1, sharex=True, figsize=(7.0, 7.5))
    for ax, q, lab, unit, lin in zip(
        axes,
        ("x", "y", "theta"),
        ("error in X", "error in Y", "heading error"),
        ("m", "m", "rad"),
        (1e-3, 1e-3, 1e-3),
        strict=True,
    ):
        for name in present:
            g = err[err["estimator"] == name]
            e = g[f"err_{q}"].to_numpy(float)
            if np.any(np.isfinite(e)):
                ax.plot(g["t"], e, **line_kwargs(name))
        ax.axhline(0.0, color="#000000", linewidth=0.6, zorder=1)
        ax.set_yscale("symlog", linthresh=lin)
        ax.set_ylabel(f"{lab} [{unit}]")
    axes[-1].set_xlabel("time t [s]")
    axes[0].set_title("errors of every estimator, single run")
    handles, labels = axes[2].get_legend_handles_labels()
    h0, l0 = axes[0].get_legend_handles_labels()
    for h, lab in zip(h0, l0, strict=True):
        if lab not in labels:
            handles.append(h)
            labels.append(lab)
    fig.legend(handles, labels, loc="outside lower center", ncols=3)
    return fig


def plot_trajectory(
    df: pd.DataFrame,
    estimators: Sequence[str] = ("truth", *POSITION_SENSORS, PAPER_KALMAN),
    source: str = "estimates",
) -> Figure:
    """Beyond the paper: the path in the plane, Y against X [m], equal scales."""
    df = check_estimates(df, source)
    fig, ax = new_figure(figsize=(6.0, 5.5))
    for name in estimators:
        g = _get(df, name, source)
        ax.plot(g["x"], g["y"], **line_kwargs(name))
    tr = _get(df, "truth", source)
    ax.plot(tr["x"].iloc[:1], tr["y"].iloc[:1], "o", color="#000000", label="start", zorder=6)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.set_title("path of the reference point")
    ax.legend(loc="best")
    return fig
