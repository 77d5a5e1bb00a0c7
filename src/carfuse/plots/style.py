"""The one plotting style of carfuse: fixed colours per estimator, fixed rc, byte-stable saving.

Every figure of the project is drawn through this module, so

* the same estimator has the same colour, line style and label in every figure
  (:data:`ESTIMATOR_STYLES`; the palette is Okabe & Ito's colour-blind-safe one, and
  the line styles differ too, so the figures also read in grey scale);
* the rc parameters are fixed here (:data:`RC_PARAMS`), not taken from the user's
  ``matplotlibrc``, so a figure looks the same on every machine;
* saving is deterministic (:func:`save_figure`): no creation date, a fixed
  ``Software``/``Producer`` string, a fixed SVG hash salt, so the same inputs give
  byte-identical PNG and PDF files. PNG files carry the artifact's provenance in a
  text chunk (``carfuse.provenance``); PDF files get a ``<file>.meta.json`` sidecar
  (docs/contracts.md, "Artifacts").

Figures are built with :class:`matplotlib.figure.Figure` directly, never through
``pyplot``, so no global figure state and no GUI backend is involved.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib
from matplotlib.figure import Figure

from carfuse import __version__
from carfuse.artifacts import atomic_path, dumps_canonical, write_sidecar
from carfuse.errors import CarfuseError

__all__ = [
    "ESTIMATORS",
    "ESTIMATOR_STYLES",
    "SIGNAL_STYLES",
    "RC_PARAMS",
    "SOFTWARE",
    "PNG_DPI",
    "FIGSIZE",
    "LineStyle",
    "PlotInputError",
    "line_kwargs",
    "band_kwargs",
    "label",
    "plot_style",
    "new_figure",
    "save_figure",
]


class PlotInputError(CarfuseError):
    """A figure or table got input it cannot draw (names the file and the field)."""


@dataclass(frozen=True)
class LineStyle:
    """How one estimator or signal is drawn.

    Attributes
    ----------
    color : str
        Hex colour.
    linestyle : str or tuple
        Matplotlib dash pattern.
    linewidth : float
        Points.
    label : str
        Legend text.
    zorder : float
        Drawing order (truth on top of the crowd, the Kalman estimate above sensors).
    """

    color: str
    linestyle: str | tuple
    linewidth: float
    label: str
    zorder: float = 2.0


#: The estimators of ``fusion/estimates.parquet`` (docs/contracts.md), in legend order.
ESTIMATORS: tuple[str, ...] = (
    "truth",
    "odometry",
    "accelerometer",
    "compass",
    "kf_full",
    "kf_observable",
    "rts",
    "ukf",
)

# Okabe & Ito (2008) palette; yellow (#F0E442) is too faint on white for a thin line,
# so the UKF gets a dark brown instead.
ESTIMATOR_STYLES: Mapping[str, LineStyle] = {
    "truth": LineStyle("#000000", "solid", 1.6, "truth", 5.0),
    "odometry": LineStyle("#E69F00", (0, (6, 2)), 1.3, "odometry (tachometer)", 3.0),
    "accelerometer": LineStyle("#56B4E9", (0, (6, 2, 1, 2)), 1.3, "accelerometer", 3.0),
    "compass": LineStyle("#009E73", (0, (1, 1.5)), 1.5, "compass", 3.0),
    "kf_full": LineStyle("#D55E00", (0, (3, 1.5)), 1.3, "Kalman filter, all 11 states", 4.0),
    "kf_observable": LineStyle("#0072B2", "solid", 1.4, "Kalman filter, observable subsystem", 4.5),
    "rts": LineStyle("#CC79A7", (0, (8, 2, 2, 2)), 1.3, "RTS smoother", 4.0),
    "ukf": LineStyle("#7F4F24", (0, (2, 1, 2, 3)), 1.3, "unscented Kalman filter", 4.0),
}

#: Raw signals of the simulated bag (figures 5–10). A sensor's measured signal takes
#: the colour of the estimator built from it, so "tachometer" in fig. 7 and
#: "odometry" in figs. 11–16 look alike.
SIGNAL_STYLES: Mapping[str, LineStyle] = {
    "measured_tachometer": LineStyle("#E69F00", "solid", 1.0, "tachometer (measured)", 3.0),
    "measured_accelerometer": LineStyle("#56B4E9", "solid", 1.0, "accelerometer (measured)", 3.0),
    "measured_compass": LineStyle("#009E73", "solid", 1.0, "compass (measured)", 3.0),
    "drive_voltage": LineStyle("#444444", "solid", 1.2, "drive voltage (applied)", 3.0),
    "drive_current": LineStyle("#882255", "solid", 1.0, "drive current (measured)", 3.0),
    "steer_voltage": LineStyle("#444444", "solid", 1.2, "steering voltage (applied)", 3.0),
    "steer_current": LineStyle("#117733", "solid", 1.0, "steering current (measured)", 3.0),
    "error": LineStyle("#555555", "solid", 0.9, "measured − truth", 3.0),
}

#: PNG resolution [dots per inch] and the default figure size [inch].
PNG_DPI = 150
FIGSIZE = (7.0, 4.2)

#: Written as PNG ``Software`` and PDF ``Creator``: fixed per version, never a date.
SOFTWARE = f"carfuse {__version__} (matplotlib {matplotlib.__version__})"

#: rc parameters of every figure. DejaVu Sans ships with matplotlib, so text renders
#: the same everywhere; the SVG hash salt makes SVG ids reproducible.
RC_PARAMS: Mapping[str, Any] = {
    "font.family": "DejaVu Sans",
    "font.size": 9.0,
    "axes.titlesize": 10.0,
    "axes.labelsize": 9.0,
    "legend.fontsize": 7.5,
    "xtick.labelsize": 8.0,
    "ytick.labelsize": 8.0,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.6,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "legend.frameon": True,
    "legend.framealpha": 0.85,
    "figure.dpi": PNG_DPI,
    "savefig.dpi": PNG_DPI,
    "figure.constrained_layout.use": True,
    "pdf.fonttype": 42,
    "ps.fonttype": 42,
    "svg.hashsalt": "carfuse",
    "svg.fonttype": "path",
    "path.simplify": True,
    "axes.formatter.useoffset": False,
    "image.cmap": "viridis",
}


def line_kwargs(name: str, **override: Any) -> dict[str, Any]:
    """``Axes.plot`` keyword arguments of an estimator or signal.

    Parameters
    ----------
    name : str
        A key of :data:`ESTIMATOR_STYLES` or :data:`SIGNAL_STYLES` (estimators win).
    **override
        Replaces individual keywords (e.g. ``label=...``).

    Raises
    ------
    PlotInputError
        For a name without a style.
    """
    st = ESTIMATOR_STYLES.get(name) or SIGNAL_STYLES.get(name)
    if st is None:
        known = sorted(set(ESTIMATOR_STYLES) | set(SIGNAL_STYLES))
        raise PlotInputError(f"no plot style for {name!r}; known: {known}")
    kw: dict[str, Any] = {
        "color": st.color,
        "linestyle": st.linestyle,
        "linewidth": st.linewidth,
        "label": st.label,
        "zorder": st.zorder,
    }
    kw.update(override)
    return kw


def band_kwargs(name: str, alpha: float = 0.18, **override: Any) -> dict[str, Any]:
    """``Axes.fill_between`` keyword arguments (same colour as the line, translucent)."""
    kw = {"color": line_kwargs(name)["color"], "alpha": alpha, "linewidth": 0.0}
    kw.update(override)
    return kw


def label(name: str) -> str:
    """Legend label of an estimator or signal."""
    return str(line_kwargs(name)["label"])


@contextlib.contextmanager
def plot_style() -> Iterator[None]:
    """Apply :data:`RC_PARAMS` (on top of matplotlib's defaults) for the block.

    Artists read rc parameters when they are created and when the figure is saved,
    so both drawing and :func:`save_figure` happen inside this context.
    """
    with matplotlib.rc_context():
        matplotlib.rcdefaults()
        matplotlib.rcParams.update(RC_PARAMS)
        yield


def new_figure(
    nrows: int = 1, ncols: int = 1, figsize: Sequence[float] = FIGSIZE, **subplot_kw: Any
) -> tuple[Figure, Any]:
    """A figure and its axes (call inside :func:`plot_style`).

    Returns
    -------
    fig : matplotlib.figure.Figure
    axes : Axes or ndarray of Axes
        As :meth:`Figure.subplots` returns them (``squeeze=True``).
    """
    fig = Figure(figsize=tuple(figsize))
    axes = fig.subplots(nrows, ncols, **subplot_kw)
    return fig, axes


def _fmt(path: Path) -> str:
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in {"png", "pdf", "svg"}:
        raise PlotInputError(f"{path}: figure format {fmt!r} not supported; use .png, .pdf or .svg")
    return fmt


def save_figure(
    fig: Figure,
    paths: Sequence[str | os.PathLike],
    provenance: Mapping[str, Any] | None = None,
    title: str | None = None,
) -> list[Path]:
    """Save ``fig`` to every path (format from the suffix), byte-reproducibly and atomically.

    Parameters
    ----------
    fig : Figure
    paths : sequence of path-like
        ``.png``, ``.pdf`` or ``.svg`` files.
    provenance : mapping, optional
        From :func:`carfuse.artifacts.provenance`. Stored in the PNG text chunk
        ``carfuse.provenance`` and in ``<file>.meta.json`` beside PDF/SVG files.
    title : str, optional
        Document title (PNG ``Title``, PDF ``Title``).

    Returns
    -------
    list of Path
        The written files (sidecars not included).

    Notes
    -----
    What would make two renders differ, and how it is pinned:
    PNG ``Software`` (matplotlib writes its version) → :data:`SOFTWARE`; PDF
    ``CreationDate`` (the current time) → ``None``; PDF ``Producer`` → fixed; SVG
    ``Date`` → ``None`` and ids from ``svg.hashsalt``. The drawing itself is
    deterministic for a fixed matplotlib/FreeType build.
    """
    written = []
    prov_text = dumps_canonical(provenance) if provenance is not None else None
    with plot_style():
        for p in paths:
            path = Path(p)
            fmt = _fmt(path)
            if fmt == "png":
                md: dict[str, Any] = {"Software": SOFTWARE}
                if title:
                    md["Title"] = title
                if prov_text is not None:
                    md["carfuse.provenance"] = prov_text
            elif fmt == "pdf":
                md = {
                    "Creator": SOFTWARE,
                    "Producer": SOFTWARE,
                    "CreationDate": None,
                    "ModDate": None,
                }
                if title:
                    md["Title"] = title
            else:
                md = {"Creator": SOFTWARE, "Date": None}
                if title:
                    md["Title"] = title
            with atomic_path(path) as tmp:
                fig.savefig(tmp, format=fmt, dpi=PNG_DPI, metadata=md)
            # the first render placed the axes (constrained layout); the other formats
            # reuse that placement instead of solving the layout again (it was ~40 %
            # of a figure's drawing time, measured with cProfile on the fusion figures)
            fig.set_layout_engine("none")
            if fmt != "png" and provenance is not None:
                write_sidecar(path, provenance)
            written.append(path)
    return written
