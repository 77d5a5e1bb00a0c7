"""Thin adapter: rule noise → carfuse.stages.noise.run_noise."""

from carfuse.stages.noise import run_noise

channels = snakemake.params.cfg["noise"]["channels"]
run_noise(
    snakemake.input.bag,
    snakemake.params.cfg,
    out_models=dict(zip(channels, snakemake.output.models, strict=True)),
    out_figures=dict(zip(channels, snakemake.output.figures, strict=True)),
    out_metrics=snakemake.output.metrics,
    log=snakemake.log[0],
)
