"""Thin adapter: rule vehicle_id → carfuse.stages.vehicle_id.run_vehicle_id."""

from carfuse.stages.vehicle_id import run_vehicle_id

out = snakemake.output
run_vehicle_id(
    list(snakemake.input.ident),
    snakemake.input.holdout[0] if snakemake.input.holdout else None,
    dict(zip(["drive", "steer"], snakemake.input.motors, strict=True)),
    snakemake.params.cfg,
    out_params=out.params,
    out_figures={
        k: out[k]
        for k in ("torques", "identifiability", "resimulation", "output_error")
        if k in out.keys()  # output_error: only with the output-error refinement
    },
    out_metrics=out.metrics,
    tachometer_noise=(
        snakemake.input.tachometer_noise[0] if snakemake.input.tachometer_noise else None
    ),
    log=snakemake.log[0],
)
