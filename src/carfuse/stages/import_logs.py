"""Stage ``import``: a recording in CSV files → one ROS 2 bag ``results/import/<name>.mcap``.

The bag is written through the profile's topic map (:func:`carfuse.logs.import_csv_log`),
so the stages downstream read it as they read a simulated bag; it carries the MCAP
metadata records

``carfuse.provenance``
    ``{"json": <provenance JSON>}`` (inputs: the CSV files with their sha256).
``carfuse.import``
    ``{"json": <files, rows kept, repairs, crop, time origin>}``.

Metrics (``results/import/metrics/<name>.json``, merged into
``results/import/metrics.json``): ``import.<name>.duration_s``, ``.n_signals``,
``.n_samples``, ``.rate_hz.<file>`` (median sample rate of each CSV file) and
``.repairs.<what>`` for every repair of :data:`carfuse.logs.REPAIR_KEYS` plus
``cropped``, and ``.aligned.<signal>_offset_rad`` for an ``align_heading``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

from carfuse.artifacts import dumps_canonical, provenance
from carfuse.metrics import write_metrics
from carfuse.stages.common import stage_logging

__all__ = [
    "import_input_files",
    "import_metrics",
    "import_names",
    "import_params",
    "run_import_csv",
]


def import_names(config: Mapping[str, Any]) -> list[str]:
    """The imports the config defines (``import.csv`` keys), sorted."""
    return sorted((config.get("import") or {}).get("csv") or {})


def import_params(config: Mapping[str, Any], name: str) -> dict[str, Any]:
    """Everything that determines the imported bag ``name`` (the rule's params).

    The topic map is reduced to the entries of the imported signals, so that editing
    an unrelated entry does not rerun the import.
    """
    spec = config["import"]["csv"][name]
    signals = {s for f in spec.get("files", {}).values() for s in f.get("signals", {})}
    tmap = config["topic_map"]
    return {
        "name": name,
        "spec": spec,
        "topic_map": {k: tmap[k] for k in tmap if k in signals},
        "vehicle": config.get("vehicle"),
        "data_dir": config.get("data_dir", "."),
        "log_policy": config.get("log_policy"),
    }


def import_input_files(config: Mapping[str, Any], name: str) -> list[str]:
    """The CSV files the import ``name`` reads (the rule's input)."""
    from carfuse.logs import import_inputs

    return import_inputs(config["import"]["csv"][name], name, config.get("data_dir", "."))


def import_metrics(name: str, result: Any) -> dict[str, Any]:
    """Flat ``import.<name>.*`` metrics of an :class:`carfuse.logs.ImportResult`."""
    pre = f"import.{name}."
    out: dict[str, Any] = {
        pre + "duration_s": float(result.duration_s),
        pre + "n_signals": len(result.signals),
        pre + "n_samples": int(sum(len(v) for v in result.signals.values())),
    }
    for key, info in result.files.items():
        out[pre + f"rate_hz.{key}"] = float(info["median_rate_hz"])
    for what, n in result.repairs.items():
        out[pre + f"repairs.{what}"] = int(n)
    for sig, off in result.aligned.items():
        out[pre + f"aligned.{sig}_offset_rad"] = float(off)
    return out


def run_import_csv(
    name: str,
    params: Mapping[str, Any],
    out_bag: str | os.PathLike,
    out_metrics: str | os.PathLike,
    inputs: tuple[str, ...] = (),
    log: str | os.PathLike | None = None,
) -> dict[str, Any]:
    """Import the CSV recording ``name`` and write its bag and metrics fragment.

    Parameters
    ----------
    name : str
        Import name (key of ``import.csv``).
    params : mapping
        :func:`import_params`.
    out_bag, out_metrics : path-like
        Output bag (``.mcap``) and metrics fragment (JSON); both written atomically.
    inputs : tuple of str
        The CSV files (hashed into the provenance); default :func:`import_input_files`.
    log : path-like, optional
        Log file.

    Returns
    -------
    dict
        The metrics written.
    """
    from carfuse.logs import import_csv_log, import_inputs

    with stage_logging(log, "import") as logger:
        files = tuple(inputs) or tuple(import_inputs(params["spec"], name, params["data_dir"]))
        prov = provenance("import", files, params)
        result = import_csv_log(
            params["spec"],
            params["topic_map"],
            out_bag,
            name=name,
            data_dir=params["data_dir"],
            vehicle=params.get("vehicle"),
            policy=params.get("log_policy"),
            metadata={"carfuse.provenance": {"json": dumps_canonical(prov)}},
        )
        for info in result.files.values():
            logger.info(
                "%s: %s: %d rows, %d kept, %.1f Hz, repairs %s",
                name,
                info["path"],
                info["rows"],
                info["kept"],
                info["median_rate_hz"],
                info["repairs"],
            )
        logger.info(
            "wrote %s: %d signals, %.3f s, repairs %s",
            out_bag,
            len(result.signals),
            result.duration_s,
            result.repairs,
        )
        metrics = import_metrics(name, result)
        write_metrics(out_metrics, metrics, prov, stage="import")
        return metrics
