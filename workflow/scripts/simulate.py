"""Thin adapter: rule simulate → carfuse.stages.simulate.run_simulate."""

from carfuse.stages.simulate import run_simulate

run_simulate(
    snakemake.wildcards.scenario,
    snakemake.params.cfg,
    out_bag=snakemake.output.bag,
    out_metrics=snakemake.output.metrics,
    inputs=tuple(snakemake.input),
    log=snakemake.log[0],
)
