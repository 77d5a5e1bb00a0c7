"""Stage ``metrics``: merge metric files (per job → per stage → ``results/metrics.json``)."""

from __future__ import annotations

import os
from collections.abc import Sequence

from carfuse.artifacts import provenance, write_json_artifact
from carfuse.metrics import merge_metrics, validate_metrics, write_metrics
from carfuse.stages.common import stage_logging

__all__ = ["run_merge_metrics"]


def run_merge_metrics(
    inputs: Sequence[str | os.PathLike],
    output: str | os.PathLike,
    stage: str | None = None,
    log: str | os.PathLike | None = None,
) -> dict:
    """Merge metric files into ``output``.

    Parameters
    ----------
    inputs : sequence of path-like
        Metric files (JSON artifacts of kind ``metrics``).
    output : path-like
        Merged file.
    stage : str, optional
        When given, every key must belong to this stage (a stage's ``metrics.json``);
        otherwise (the top-level ``results/metrics.json``) any stage is accepted.
    """
    with stage_logging(log, "metrics") as logger:
        merged = merge_metrics(inputs)
        prov = provenance("metrics", inputs, {"stage": stage})
        if stage is not None:
            write_metrics(output, merged, prov, stage=stage)
        else:
            write_json_artifact(
                output, "metrics", validate_metrics(merged, source=os.fspath(output)), prov
            )
        logger.info("merged %d metrics from %d files into %s", len(merged), len(inputs), output)
        return merged
