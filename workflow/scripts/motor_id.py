"""Thin adapter: rule motor_id → carfuse.stages.motor_id.run_motor_id."""

from carfuse.stages.motor_id import run_motor_id

out = snakemake.output
run_motor_id(
    snakemake.wildcards.motor,
    snakemake.input.bag,
    snakemake.params.cfg,
    out_model=out.model,
    out_report=out.report,
    out_figures={"validation": out.validation, "residuals": out.residuals, "bode": out.bode},
    out_metrics=out.metrics,
    log=snakemake.log[0],
)
