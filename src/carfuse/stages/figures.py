"""Stage ``figures``: draw one figure from the artifacts and save it byte-reproducibly.

:data:`FIGURES` maps a figure id (the output file's stem, e.g.
``fig05_steer_current``) to what it draws from (declared in
:data:`carfuse.stages.registry.FIGURES`, with its report entry) and how. The paper's figures keep
their number (``figNN_``, figures 5–16); figures beyond the paper have none.
Figures are drawn from artifacts only (docs/contracts.md, "Stage artifacts"), never
by re-running a stage.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from carfuse.artifacts import provenance, read_json_artifact
from carfuse.plots import diagnostics, estimates, signals
from carfuse.plots.style import PlotInputError, plot_style, save_figure
from carfuse.stages.common import stage_logging
from carfuse.stages.registry import FIGURES as REGISTRY
from carfuse.stages.registry import FigureInfo

__all__ = [
    "FigureSpec",
    "FIGURES",
    "load_figure_input",
    "draw_figure",
    "run_figure",
    "run_figures",
]


@dataclass(frozen=True)
class FigureSpec:
    """A figure: its registry entry and how to draw it.

    The registry entry's fields (``number``, ``title``, ``source``, ``params``, ...;
    :class:`~carfuse.stages.registry.FigureInfo`) read as attributes of the spec.

    Attributes
    ----------
    info : FigureInfo
        The entry of :data:`carfuse.stages.registry.FIGURES`.
    draw : callable
        ``draw(data, params, source_name) -> Figure``.
    """

    info: FigureInfo
    draw: Callable[[Any, Mapping[str, Any], str], Any]

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__") or name == "info":  # copy/pickle probe before init
            raise AttributeError(name)
        return getattr(self.info, name)


def _est(params: Mapping[str, Any], key: str, default: Sequence[str]) -> tuple[str, ...]:
    return tuple(params.get("estimators", {}).get(key, default))


_K = estimates.PAPER_KALMAN
_POS = ("truth", *estimates.POSITION_SENSORS, _K)
_POS_ERR = (*estimates.POSITION_SENSORS, _K)

#: How each figure of :data:`carfuse.stages.registry.FIGURES` is drawn, by id.
_DRAW: Mapping[str, Callable[[Any, Mapping[str, Any], str], Any]] = {
    "fig05_steer_current": lambda d, p, s: signals.plot_motor_current(d, "steer", source=s),
    "fig06_drive_current": lambda d, p, s: signals.plot_motor_current(d, "drive", source=s),
    "fig07_tachometer": lambda d, p, s: signals.plot_tachometer(d, source=s),
    "fig08_accel_x": lambda d, p, s: signals.plot_accelerometer(d, "x", source=s),
    "fig09_accel_y": lambda d, p, s: signals.plot_accelerometer(d, "y", source=s),
    "fig10_compass": lambda d, p, s: signals.plot_compass(d, source=s),
    "fig11_position_x": lambda d, p, s: estimates.plot_position(
        d, "x", _est(p, "position", _POS), source=s
    ),
    "fig12_position_error_x": lambda d, p, s: estimates.plot_position_error(
        d, "x", _est(p, "position_error", _POS_ERR), sigma=float(p["sigma"]), source=s
    ),
    "fig13_position_y": lambda d, p, s: estimates.plot_position(
        d, "y", _est(p, "position", _POS), source=s
    ),
    "fig14_position_error_y": lambda d, p, s: estimates.plot_position_error(
        d, "y", _est(p, "position_error", _POS_ERR), sigma=float(p["sigma"]), source=s
    ),
    "fig15_heading": lambda d, p, s: estimates.plot_heading(
        d, _est(p, "heading", ("truth", *estimates.HEADING_SENSORS, _K)), source=s
    ),
    "fig16_heading_error": lambda d, p, s: estimates.plot_heading_error(
        d,
        _est(p, "heading_error", (*estimates.HEADING_SENSORS, _K)),
        sigma=float(p["sigma"]),
        source=s,
    ),
    "estimator_errors": lambda d, p, s: estimates.plot_estimator_errors(d, source=s),
    "trajectory": lambda d, p, s: estimates.plot_trajectory(
        d, _est(p, "trajectory", _POS), source=s
    ),
    "observability": lambda d, p, s: diagnostics.plot_observability(d, source=s),
    "mc_envelopes": lambda d, p, s: diagnostics.plot_mc_envelopes(d, source=s),
    "nees_nis": lambda d, p, s: diagnostics.plot_nees(
        d, level=float(p["level"]), nis_dof=int(p["nis_dof"]), source=s
    ),
}
if set(_DRAW) != set(REGISTRY):  # pragma: no cover - a registry edit without its drawing
    raise ImportError(f"figures without a drawing: {sorted(set(REGISTRY) ^ set(_DRAW))}")

#: Every figure the workflow draws, by id (= output file stem), in registry order.
FIGURES: Mapping[str, FigureSpec] = {k: FigureSpec(i, _DRAW[k]) for k, i in REGISTRY.items()}


def load_figure_input(source: str, path: str | os.PathLike, params: Mapping[str, Any]) -> Any:
    """Read the artifact a figure draws from.

    Parameters
    ----------
    source : str
        :attr:`FigureSpec.source`.
    path : path-like
    params : mapping
        ``topic_map`` for a bag.

    Raises
    ------
    PlotInputError, carfuse.artifacts.ArtifactError, carfuse.logs.LogError
        Naming the file.
    """
    if source == "bag":
        from carfuse.logs import read_signals  # heavy import, only for bag figures

        if "topic_map" not in params:
            raise PlotInputError(f"{path}: a bag figure needs params['topic_map']")
        return read_signals(path, params["topic_map"])
    if source == "estimates":
        return estimates.read_estimates(path)
    if source == "observability":
        return read_json_artifact(path, kind="observability")["data"]
    if source in ("mc_envelopes", "nees"):
        try:
            return pd.read_parquet(path)
        except FileNotFoundError as exc:
            raise PlotInputError(f"{path}: file not found") from exc
        except Exception as exc:  # pyarrow raises several types for a corrupt file
            raise PlotInputError(f"{path}: not a readable parquet file ({exc})") from exc
    raise PlotInputError(f"unknown figure source {source!r}")


def draw_figure(figure: str, data: Any, params: Mapping[str, Any] | None = None, source: str = ""):
    """Draw registry figure ``figure`` from already loaded ``data`` (inside ``plot_style``).

    Numbered figures get the paper's number in front of their first title.
    """
    spec = _spec(figure)
    fig = spec.draw(data, {**spec.params, **(params or {})}, source or spec.source)
    if spec.number is not None and fig.axes:
        ax = fig.axes[0]
        ax.set_title(f"Fig. {spec.number}: {ax.get_title()}")
    return fig


def _data_footer(fig, path: str | os.PathLike) -> None:
    """Name the data a figure was drawn from at its lower right (issue 13 item 8).

    A fusion table carries its run and log (:func:`carfuse.stages.fusion.parquet_source`);
    any other input is named by its path.
    """
    label = os.fspath(path)
    if label.endswith(".parquet"):
        from carfuse.stages.fusion import parquet_source

        src = parquet_source(path)
        if src:
            label = f"run {src['run']}, log {src['log']}"
    fig.text(0.995, 0.002, f"data: {label}", ha="right", va="bottom", fontsize=6, color="0.35")


def _spec(figure: str) -> FigureSpec:
    if figure not in FIGURES:
        raise PlotInputError(f"unknown figure {figure!r}; known: {sorted(FIGURES)}")
    return FIGURES[figure]


def _check_outputs(figure: str, outputs: Sequence[str | os.PathLike]) -> None:
    for o in outputs:
        if Path(o).stem != figure:
            raise PlotInputError(f"{o}: output file stem must be the figure id {figure!r}")


def _draw_and_save(
    figure: str, data: Any, path: str | os.PathLike, params: Mapping[str, Any], outputs
) -> list[Path]:
    """Draw one figure from loaded ``data`` and write its files (PNG/PDF metadata included)."""
    spec = _spec(figure)
    params = {**spec.params, **params}
    prov = provenance("figures", [path], {"figure": figure, **params})
    title = (f"Fig. {spec.number}: " if spec.number else "") + spec.title
    with plot_style():
        fig = draw_figure(figure, data, params, source=os.fspath(path))
        _data_footer(fig, path)
        return save_figure(fig, outputs, prov, title=title)


def run_figure(
    figure: str,
    inputs: Mapping[str, str | os.PathLike],
    outputs: Sequence[str | os.PathLike],
    params: Mapping[str, Any] | None = None,
    log: str | os.PathLike | None = None,
) -> list[Path]:
    """Draw ``figure`` from its input artifact and write every output file.

    Parameters
    ----------
    figure : str
        Key of :data:`FIGURES` (the outputs' stem).
    inputs : mapping
        Must hold the figure's :attr:`FigureSpec.source` (e.g. ``{"bag": ...}``).
    outputs : sequence of path-like
        ``.png`` / ``.pdf`` / ``.svg`` files; each file's stem must be ``figure``.
    params : mapping, optional
        ``topic_map`` (bag figures), ``estimators`` (per-figure estimator lists),
        ``sigma``, ``level``, ``nis_dof`` (over the registry's); all go into the
        provenance.
    log : path-like, optional

    Returns
    -------
    list of Path
    """
    return run_figures({figure: outputs}, inputs, params, log)[figure]


def run_figures(
    outputs: Mapping[str, Sequence[str | os.PathLike]],
    inputs: Mapping[str, str | os.PathLike],
    params: Mapping[str, Any] | None = None,
    log: str | os.PathLike | None = None,
) -> dict[str, list[Path]]:
    """Draw several figures in one process, reading each input artifact once.

    Parameters
    ----------
    outputs : mapping
        Figure id (key of :data:`FIGURES`) → its files (stem = the id).
    inputs : mapping
        Source name → artifact; must hold the source of every figure.
    params : mapping, optional
        As :func:`run_figure`; ``topic_map`` goes to the bag figures only.
    log : path-like, optional

    Returns
    -------
    dict
        Figure id → written files.

    Examples
    --------
    >>> try:
    ...     run_figures({"fig99": []}, {})
    ... except PlotInputError as exc:
    ...     print(str(exc).split(";")[0])
    unknown figure 'fig99'
    """
    params = dict(params or {})
    shared = {k: v for k, v in params.items() if k != "topic_map"}
    written: dict[str, list[Path]] = {}
    with stage_logging(log, "figures") as logger:
        for figure, outs in outputs.items():
            spec = _spec(figure)
            if spec.source not in inputs:
                raise PlotInputError(
                    f"figure {figure!r} draws from input {spec.source!r}; "
                    f"got inputs {sorted(inputs)}"
                )
            _check_outputs(figure, outs)
        loaded: dict[str, Any] = {}
        for figure, outs in outputs.items():
            spec = FIGURES[figure]
            path = inputs[spec.source]
            if spec.source not in loaded:
                loaded[spec.source] = load_figure_input(spec.source, path, params)
            fparams = params if spec.source == "bag" else shared
            written[figure] = _draw_and_save(figure, loaded[spec.source], path, fparams, outs)
            logger.info(
                "figure %s from %s -> %s", figure, path, ", ".join(map(str, written[figure]))
            )
    return written
