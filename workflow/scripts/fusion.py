"""Thin adapter: rule fusion → carfuse.stages.fusion.run_fusion (one evaluation run)."""

from carfuse.stages.fusion import NOISE_SENSORS, run_fusion

out = snakemake.output
outputs = {k: out[k] for k in ("estimates", "bag", "observability", "nees", "metrics")}
outputs["tum"] = list(out.tum)
run_fusion(
    snakemake.input.bag,
    {
        **dict(zip(NOISE_SENSORS, snakemake.input.noise, strict=True)),
        **dict(zip(snakemake.params.noise_opt, snakemake.input.noise_opt, strict=True)),
    },
    snakemake.params.cfg,
    outputs=outputs,
    vehicle_path=snakemake.input.vehicle[0] if snakemake.input.vehicle else None,
    log=snakemake.log[0],
    run=snakemake.wildcards.run,
    mc_shards=list(snakemake.input.mc),
)
