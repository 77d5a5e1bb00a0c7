"""Thin adapter: rule fusion_mc_merge → carfuse.stages.fusion.run_fusion_mc_merge."""

from carfuse.stages.fusion import run_fusion_mc_merge

run_fusion_mc_merge(
    list(snakemake.input.shards),
    list(snakemake.input.errors),
    snakemake.params.cfg,
    level=int(snakemake.wildcards.level),
    out_table=snakemake.output.table,
    out_envelopes=snakemake.output.envelopes,
    out_metrics=snakemake.output.metrics,
    log=snakemake.log[0],
    single_metrics=snakemake.input.single[0] if snakemake.input.single else None,
    out_consistency=snakemake.output.consistency,
    single_run=snakemake.params.run,
)
