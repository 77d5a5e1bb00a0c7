"""Thin adapter: rules noise / noise_fallback → carfuse.stages.noise.run_noise."""

from carfuse.stages.noise import run_noise

channels = snakemake.params.cfg["noise"]["channels"]
figures = getattr(snakemake.output, "figures", None)
run_noise(
    snakemake.input.bag if "bag" in snakemake.input.keys() else None,
    snakemake.params.cfg,
    out_models=dict(zip(channels, snakemake.output.models, strict=True)),
    out_figures=dict(zip(channels, figures, strict=True)) if figures else {},
    out_metrics=snakemake.output.metrics,
    log=snakemake.log[0],
)
