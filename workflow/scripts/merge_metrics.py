"""Thin adapter: rules *_metrics and metrics → carfuse.stages.metrics.run_merge_metrics."""

from pathlib import Path

from carfuse.stages.metrics import run_merge_metrics

out = Path(snakemake.output[0])
# A stage file results/<stage>/metrics.json holds only that stage's keys.
stage = out.parent.name if out.parent.name != "results" else None
run_merge_metrics(list(snakemake.input), out, stage=stage, log=snakemake.log[0])
