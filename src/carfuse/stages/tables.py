"""Stage ``tables``: the reproduction, parameter and estimator tables from the artifacts.

Each table is written in every format its outputs ask for (``.csv``, ``.md``,
``.tex``, ``.html``; see :func:`carfuse.plots.tables.write_table`).

==================  ===========================================  ==========================
table               reads                                        writes (``results/tables/``)
==================  ===========================================  ==========================
``reproduction``    ``metrics.json``                             ``reproduction.*``
``parameters``      ``motor_id/*.json``, ``vehicle_id/params``   ``parameters.*``
                    ``.json``, ``noise/*.json``, ``metrics``     ``identification_quality.*``
``estimators``      ``metrics.json``                             ``estimators_single_run.*``
                                                                 ``estimators_monte_carlo.*``
==================  ===========================================  ==========================
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from carfuse.artifacts import provenance, read_json_artifact
from carfuse.metrics import read_metrics
from carfuse.plots import tables as T
from carfuse.plots.style import PlotInputError
from carfuse.stages.common import stage_logging
from carfuse.stages.registry import TABLES as REGISTRY

__all__ = ["TABLES", "ARTIFACT_KINDS", "run_table"]

#: Table name → (output group → title), from :data:`carfuse.stages.registry.TABLES`.
TABLES: Mapping[str, Mapping[str, str]] = {
    t: {g: title for g, (title, _caption) in info.groups.items()} for t, info in REGISTRY.items()
}

#: Input name of the ``parameters`` table → JSON artifact kind (docs/contracts.md).
ARTIFACT_KINDS: Mapping[str, str] = {
    "motor_id": "motor_model",
    "vehicle_id": "vehicle_params",
    "noise": "noise_model",
}


def _paths(v: str | os.PathLike | Sequence[str | os.PathLike] | None) -> list[str]:
    if v is None:
        return []
    if isinstance(v, (str, os.PathLike)):
        return [os.fspath(v)]
    return [os.fspath(p) for p in v]


def run_table(
    table: str,
    inputs: Mapping[str, str | os.PathLike | Sequence[str | os.PathLike]],
    outputs: Mapping[str, Sequence[str | os.PathLike]],
    log: str | os.PathLike | None = None,
) -> dict[str, list[Path]]:
    """Build table ``table`` and write its output groups.

    Parameters
    ----------
    table : {"reproduction", "parameters", "estimators"}
    inputs : mapping
        ``metrics``: the merged metrics file; for ``parameters`` also any of
        ``motor_id``, ``vehicle_id``, ``noise``: lists of the stages' JSON artifacts
        (the file stem names the motor or sensor).
    outputs : mapping
        Output group (see :data:`TABLES`) → files, one per format.
    log : path-like, optional

    Returns
    -------
    dict
        Output group → written files.
    """
    with stage_logging(log, "tables") as logger:
        if table not in TABLES:
            raise PlotInputError(f"unknown table {table!r}; known: {sorted(TABLES)}")
        groups = TABLES[table]
        missing = sorted(set(groups) - set(outputs))
        if missing:
            raise PlotInputError(f"table {table!r}: outputs {missing} not given")
        if "metrics" not in inputs:
            raise PlotInputError(f"table {table!r} needs input 'metrics'")
        metrics_path = _paths(inputs["metrics"])[0]
        metrics = read_metrics(metrics_path)
        used = [metrics_path]
        if table == "reproduction":
            frames = {"reproduction": T.reproduction_table(metrics)}
        elif table == "estimators":
            frames = {
                "estimators_single_run": T.estimator_table(metrics),
                "estimators_monte_carlo": T.monte_carlo_table(metrics),
            }
        else:
            arts = []
            for stage, kind in ARTIFACT_KINDS.items():
                for p in sorted(_paths(inputs.get(stage))):
                    arts.append((stage, Path(p).stem, read_json_artifact(p, kind=kind)))
                    used.append(p)
            frames = {
                "parameters": T.parameters_table(arts),
                "identification_quality": T.quality_table(metrics),
            }
        prov = provenance("tables", used, {"table": table})
        written = {}
        for group, df in frames.items():
            written[group] = T.write_table(df, _paths(outputs[group]), groups[group], prov)
            logger.info("table %s: %d rows -> %s", group, len(df), written[group])
        if table == "reproduction":
            counts = frames["reproduction"]["reproduced"].value_counts().to_dict()
            logger.info("reproduced: %s", dict(sorted(counts.items())))
        return written
