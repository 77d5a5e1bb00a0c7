"""What the workflow builds, declared once: stages, figures, tables and their report entries.

This module is pure data (no numpy, pandas or matplotlib import) so that the
Snakefile can read it at start-up without slowing every ``snakemake`` call. The
rule files generate their figure and table rules from it
(``workflow/rules/figures.smk``, ``tables.smk``), the default target is
:func:`final_outputs`, the merged metrics read :func:`stage_metrics_files`, the
drawing functions are attached by :mod:`carfuse.stages.figures`, and the README's
figure table and the report captions (``workflow/report/<id>.rst``) are tested
against it (``tests/test_registry.py``).

Examples
--------
>>> FIGURES["fig12_position_error_x"].number, FIGURES["fig12_position_error_x"].job
(12, 'fusion')
>>> figure_outputs("nees_nis")
['results/figures/nees_nis.png', 'results/figures/nees_nis.pdf']
>>> [t for t in TABLES]
['reproduction', 'parameters', 'estimators']
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "STAGES",
    "FigureInfo",
    "FIGURES",
    "FIGURE_SOURCES",
    "FIGURE_JOBS",
    "FIGURE_FORMATS",
    "TableInfo",
    "TABLES",
    "TABLE_FORMATS",
    "TABLE_CATEGORY",
    "figure_outputs",
    "figure_source_paths",
    "figures_of_job",
    "job_params",
    "table_outputs",
    "table_stage_artifacts",
    "NOISE_SENSORS",
    "TABLE_REPORT_FORMATS",
    "stage_metrics_files",
    "final_outputs",
]

#: The stages whose ``results/<stage>/metrics.json`` the rule ``metrics`` merges, in
#: pipeline order (a stage is merged when a rule of the workflow produces that file).
STAGES: tuple[str, ...] = ("simulate", "import", "motor_id", "noise", "vehicle_id", "fusion")

FIGURE_FORMATS: tuple[str, ...] = ("png", "pdf")

#: The sensors whose noise-stage artifacts (``results/noise/<sensor>.json``) the
#: fusion stage and the parameter table read.
NOISE_SENSORS: tuple[str, ...] = ("accel_x", "accel_y", "tachometer", "compass")

#: Figure source (the input name of its job, also ``snakemake.input.<source>`` in its
#: caption) → the artifact it reads; ``bag`` is the config's ``logs.evaluation``.
FIGURE_SOURCES: Mapping[str, str | None] = {
    "bag": None,
    "estimates": "results/fusion/estimates.parquet",
    "observability": "results/fusion/observability.json",
    "nees": "results/fusion/nees.parquet",
    "mc_envelopes": "results/fusion/mc_envelopes.parquet",
}

#: Figure job → the sources it reads. One job per producing stage: the figures of a
#: job are drawn in one process as soon as that stage's artifacts exist (a process
#: start-up costs ~2 s here; 17 of them were most of the figures' time).
FIGURE_JOBS: Mapping[str, tuple[str, ...]] = {
    "signals": ("bag",),
    "fusion": ("estimates", "observability", "nees"),
    "monte_carlo": ("mc_envelopes",),
}

_SIGNALS = "1. Simulated signals (paper figs. 5-10)"
_FUSION = "5. Fusion (paper figs. 11-16)"
_BEYOND = "6. Beyond the paper"


@dataclass(frozen=True)
class FigureInfo:
    """A figure of the workflow (its drawing function: :data:`carfuse.stages.figures.FIGURES`).

    Attributes
    ----------
    number : int or None
        The paper's figure number (None beyond the paper).
    title : str
        What it shows (PNG/PDF ``Title``).
    source : str
        Key of :data:`FIGURE_SOURCES`: the artifact it draws from.
    category, subcategory : str
        Where the report lists it; its caption is ``workflow/report/<id>.rst``.
    params : mapping
        Drawing parameters (e.g. ``sigma`` of the error bands); they go into the
        figure's provenance.
    """

    number: int | None
    title: str
    source: str
    category: str
    subcategory: str
    params: Mapping[str, Any] = field(default_factory=dict)

    @property
    def job(self) -> str:
        """The figure job (key of :data:`FIGURE_JOBS`) that draws it."""
        return next(j for j, srcs in FIGURE_JOBS.items() if self.source in srcs)


def _paper(n: int, title: str, source: str, sub: str, **params: Any) -> FigureInfo:
    return FigureInfo(n, title, source, _SIGNALS if n <= 10 else _FUSION, sub, params)


def _beyond(title: str, source: str, sub: str, **params: Any) -> FigureInfo:
    return FigureInfo(None, title, source, _BEYOND, sub, params)


# The error figures draw a ±2σ band of the filter's own covariance (the paper's figs.
# 12, 14, 16 show the error only; 2σ is the conventional ~95 % band of a Gaussian).
#: Every figure the workflow draws, by id (= output file stem).
FIGURES: Mapping[str, FigureInfo] = {
    "fig05_steer_current": _paper(5, "steering-motor current", "bag", "motor currents"),
    "fig06_drive_current": _paper(6, "drive-motor current", "bag", "motor currents"),
    "fig07_tachometer": _paper(7, "simulated tachometer output", "bag", "sensor outputs"),
    "fig08_accel_x": _paper(8, "simulated accelerometer output, X", "bag", "sensor outputs"),
    "fig09_accel_y": _paper(9, "simulated accelerometer output, Y", "bag", "sensor outputs"),
    "fig10_compass": _paper(10, "simulated compass output", "bag", "sensor outputs"),
    "fig11_position_x": _paper(
        11, "position X: truth, sensors alone, Kalman estimate", "estimates", "position"
    ),
    "fig12_position_error_x": _paper(
        12, "position error X: sensors alone vs Kalman", "estimates", "position", sigma=2.0
    ),
    "fig13_position_y": _paper(
        13, "position Y: truth, sensors alone, Kalman estimate", "estimates", "position"
    ),
    "fig14_position_error_y": _paper(
        14, "position error Y: sensors alone vs Kalman", "estimates", "position", sigma=2.0
    ),
    "fig15_heading": _paper(15, "heading: compass, tachometer, Kalman", "estimates", "heading"),
    "fig16_heading_error": _paper(
        16, "heading error: compass, tachometer, Kalman", "estimates", "heading", sigma=2.0
    ),
    "estimator_errors": _beyond("errors of every estimator, single run", "estimates", "single run"),
    "trajectory": _beyond("path of the reference point", "estimates", "single run"),
    "observability": _beyond(
        "observability rank and singular values along the run", "observability", "observability"
    ),
    "mc_envelopes": _beyond("Monte-Carlo error envelopes", "mc_envelopes", "Monte-Carlo"),
    # the 95 % chi-square band; NIS of the 3 measurements of each update (SPEC §7)
    "nees_nis": _beyond(
        "NEES and NIS with chi-square bands", "nees", "consistency", level=0.95, nis_dof=3
    ),
}

TABLE_FORMATS: tuple[str, ...] = ("csv", "md", "tex", "html")
#: The formats of a table that go into the report.
TABLE_REPORT_FORMATS: tuple[str, ...] = ("csv", "html")
TABLE_CATEGORY = "7. Tables"


@dataclass(frozen=True)
class TableInfo:
    """A table job: its output groups (each written in every :data:`TABLE_FORMATS`).

    Attributes
    ----------
    groups : mapping
        Output group (file stem under ``results/tables/``) → (title, caption id);
        the caption is ``workflow/report/<caption id>.rst``.
    subcategory : str
        Where the report lists it (category :data:`TABLE_CATEGORY`).
    stage_inputs : tuple of str
        Stages whose JSON artifacts (:func:`table_stage_artifacts`) it reads besides
        ``results/metrics.json``; the table is built when any of them is producible.
    needs : str or None
        An artifact that must be producible for the table to be built (its rows
        come from that stage); None: no such condition.
    """

    groups: Mapping[str, tuple[str, str]]
    subcategory: str
    stage_inputs: tuple[str, ...] = ()
    needs: str | None = None


#: Every table job, by name.
TABLES: Mapping[str, TableInfo] = {
    "reproduction": TableInfo(
        {"reproduction": ("Reproduction: the paper's numbers beside ours", "table_reproduction")},
        "reproduction",
    ),
    "parameters": TableInfo(
        {
            "parameters": (
                "Identified motor, vehicle and noise parameters (95 % intervals)",
                "table_parameters",
            ),
            "identification_quality": (
                "Quality of the identification and noise stages",
                "table_identification_quality",
            ),
        },
        "identified parameters",
        stage_inputs=("motor_id", "vehicle_id", "noise"),
    ),
    "estimators": TableInfo(
        {
            "estimators_single_run": ("Estimator comparison, single run", "table_estimators"),
            "estimators_monte_carlo": ("Estimator comparison, Monte-Carlo", "table_estimators"),
        },
        "estimators",
        needs="results/fusion/estimates.parquet",
    ),
}


def figure_outputs(figure: str) -> list[str]:
    """The files of one figure, ``results/figures/<id>.<format>``."""
    return [f"results/figures/{figure}.{ext}" for ext in FIGURE_FORMATS]


def primary_run(config: Mapping[str, Any]) -> tuple[str | None, str | None]:
    """Name and bag of the first run of ``logs.evaluation`` (``(None, None)``: none).

    The figures 5–16 and the Monte-Carlo campaign are of this run
    (:func:`carfuse.stages.fusion.evaluation_runs` reads the runs).
    """
    from carfuse.stages.fusion import evaluation_runs

    runs = evaluation_runs(config["logs"])
    name = next(iter(runs), None)
    return name, (runs[name] if name else None)


def figure_source_paths(config: Mapping[str, Any]) -> dict[str, str | None]:
    """:data:`FIGURE_SOURCES` with ``bag`` set to the primary evaluation run's bag, and
    ``nees`` to the Monte-Carlo ANEES/ANIS table when the campaign runs (else the single
    run's NEES/NIS)."""
    srcs = {**FIGURE_SOURCES, "bag": primary_run(config)[1]}
    if int(config["fusion"]["mc"]["n_runs"]) > 0:
        srcs["nees"] = "results/fusion/mc/level0/consistency.parquet"
    return srcs


def fusion_outputs(config: Mapping[str, Any]) -> list[str]:
    """The fusion stage's files beyond the figures' sources: the primary run's estimates
    bag, one TUM file per run and estimator (and the reference's), the floors table."""
    from carfuse.fusion.names import configured_estimators  # no numba at parse time
    from carfuse.stages.fusion import evaluation_runs

    estimators = configured_estimators(config["fusion"]["estimators_config"])
    runs = evaluation_runs(config["logs"])
    out = ["results/fusion/estimates.mcap"]
    out += [f"results/fusion/{r}/{e}.tum" for r in runs for e in (*estimators, "truth")]
    out += [f"results/tables/fusion_floors.{ext}" for ext in ("csv", "md", "html")]
    return out


def figures_of_job(job: str, config: Mapping[str, Any]) -> list[str]:
    """Figure ids of ``job`` that the config does not skip (``figures.skip``)."""
    skip = set((config.get("figures") or {}).get("skip", []))
    srcs = FIGURE_JOBS[job]
    return [f for f, info in FIGURES.items() if info.source in srcs and f not in skip]


def job_params(job: str, config: Mapping[str, Any]) -> dict[str, Any]:
    """The drawing parameters of the figures of ``job``, merged (for its rule's
    ``params``: the captions print them, and a change reruns the job).

    Raises
    ------
    ValueError
        When two figures of the job give one parameter different values (a caption
        could not say which).
    """
    out: dict[str, Any] = {}
    for f in figures_of_job(job, config):
        for k, v in FIGURES[f].params.items():
            if out.setdefault(k, v) != v:
                raise ValueError(f"figure job {job!r}: parameter {k!r} differs between figures")
    return out


def table_outputs(table: str) -> list[str]:
    """The files of table job ``table``, ``results/tables/<group>.<format>``."""
    return [f"results/tables/{g}.{ext}" for g in TABLES[table].groups for ext in TABLE_FORMATS]


def table_stage_artifacts(config: Mapping[str, Any]) -> dict[str, list[str]]:
    """The stages' JSON artifacts the ``parameters`` table may read, by stage.

    Which of them exist in a workflow depends on its rules (:func:`final_outputs`
    and the table rule keep the producible ones).
    """
    motors = (config.get("motor_id") or {}).get("motors", sorted(config["motors"]))
    return {
        "motor_id": [f"results/motor_id/{m}.json" for m in motors],
        "vehicle_id": ["results/vehicle_id/params.json"],
        "noise": [f"results/noise/{s}.json" for s in NOISE_SENSORS],
    }


def stage_metrics_files(can_produce: Callable[[str], bool]) -> list[str]:
    """``results/<stage>/metrics.json`` of every stage the workflow runs.

    ``can_produce(path)`` says whether a rule of the workflow makes ``path`` (in the
    Snakefile: any rule's ``is_producer``, asked after every rule file is read, so
    the include order does not matter).
    """
    return [p for s in STAGES if can_produce(p := f"results/{s}/metrics.json")]


def final_outputs(
    config: Mapping[str, Any],
    can_produce: Callable[[str], bool],
    exists: Callable[[str], bool] = os.path.exists,
) -> list[str]:
    """The default target: merged metrics, every drawable figure, every table.

    The reproduction table only when the primary evaluation run is named ``paper``.

    A figure job is built when each artifact it reads is producible (or, for a
    recorded evaluation bag, exists); a table when its ``needs`` is producible. The
    figures' artifacts are targets too (so a skipped figure still leaves its data).
    Every stage artifact is built on the way, as an input of the merged metrics.

    Parameters
    ----------
    config : mapping
        The workflow's config.
    can_produce : callable
        ``path -> bool``: a rule of the workflow produces ``path``.
    exists : callable
        ``path -> bool`` for files that are simply there (a recorded bag).

    Returns
    -------
    list of str
    """
    srcs = figure_source_paths(config)

    def ready(path: str | None) -> bool:
        return bool(path) and (can_produce(path) or exists(path))

    out = ["results/metrics.json"]
    out += [p for s, p in srcs.items() if s != "bag" and p and can_produce(p)]
    for job, sources in FIGURE_JOBS.items():
        if all(ready(srcs[s]) for s in sources):
            out += [p for f in figures_of_job(job, config) for p in figure_outputs(f)]
    out += [p for p in fusion_outputs(config) if can_produce(p)]
    arts = table_stage_artifacts(config)
    for table, info in TABLES.items():
        if table == "reproduction" and primary_run(config)[0] != "paper":
            continue  # the paper's numbers are those of the `paper` run
        staged = [p for s in info.stage_inputs for p in arts[s]]
        if staged and not any(can_produce(p) for p in staged):
            continue
        if info.needs is None or can_produce(info.needs):
            out += table_outputs(table)
    return out
