"""Thin adapter: rules fig*/extra figures → carfuse.stages.figures.run_figure."""

from carfuse.stages.figures import run_figure

run_figure(
    snakemake.params.figure,
    dict(snakemake.input.items()),
    list(snakemake.output),
    params={k: v for k, v in snakemake.params.items() if k != "figure"},
    log=snakemake.log[0],
)
