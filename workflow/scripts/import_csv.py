"""Thin adapter: rule import_csv → carfuse.stages.import_logs.run_import_csv."""

from carfuse.stages.import_logs import run_import_csv

run_import_csv(
    snakemake.wildcards.name,
    snakemake.params.cfg,
    out_bag=snakemake.output.bag,
    out_metrics=snakemake.output.metrics,
    inputs=tuple(snakemake.input),
    log=snakemake.log[0],
)
