"""Thin adapter: rule fusion → carfuse.stages.fusion.run_fusion."""

from carfuse.stages.fusion import NOISE_SENSORS, run_fusion

out = snakemake.output
run_fusion(
    snakemake.input.bag,
    dict(zip(NOISE_SENSORS, snakemake.input.noise, strict=True)),
    snakemake.params.cfg,
    outputs={k: out[k] for k in ("estimates", "bag", "observability", "nees", "metrics")},
    vehicle_path=snakemake.input.vehicle[0] if snakemake.input.vehicle else None,
    log=snakemake.log[0],
)
