"""Thin adapter: rule fusion_floors → carfuse.stages.fusion.run_fusion_floors."""

from carfuse.stages.fusion import run_fusion_floors

run_fusion_floors(
    list(snakemake.input),
    dict(snakemake.params.runs),
    [snakemake.output.csv, snakemake.output.md, snakemake.output.html],
    log=snakemake.log[0],
)
