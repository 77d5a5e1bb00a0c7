"""Thin adapter: rule fusion_mc → carfuse.stages.fusion.run_fusion_mc_shard."""

from carfuse.stages.fusion import NOISE_SENSORS, run_fusion_mc_shard

run_fusion_mc_shard(
    snakemake.input.bag,
    dict(zip(NOISE_SENSORS, snakemake.input.noise, strict=True)),
    snakemake.params.cfg,
    shard=int(snakemake.wildcards.shard),
    level=int(snakemake.wildcards.level),
    out_json=snakemake.output.shard,
    out_errors=snakemake.output.errors,
    vehicle_path=snakemake.input.vehicle[0] if snakemake.input.vehicle else None,
    log=snakemake.log[0],
)
