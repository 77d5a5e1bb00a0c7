# Stage fusion: every estimator on each evaluation run, and the Monte-Carlo campaign
# (SPEC sections 4-9). Shards are separate jobs, so a cluster executor spreads them.

# the names only: carfuse.fusion.estimators loads numba and scipy.stats (~2 s of parse)
from carfuse.fusion.names import configured_estimators
from carfuse.stages.fusion import (
    OPTIONAL_NOISE_SENSORS,
    evaluation_runs,
    nominal_level,
    report_context,
)

# logs.evaluation: one bag (a run named after its stem: `paper` by default) or a
# mapping run -> bag. The first run is the primary one: the Monte-Carlo campaign
# redraws its noise and the figures read its artifacts (rule fusion_primary).
EVAL_RUNS = evaluation_runs(config["logs"])
PRIMARY_RUN = next(iter(EVAL_RUNS), None)
EVALUATION_BAG = EVAL_RUNS[PRIMARY_RUN] if PRIMARY_RUN else None
# What the report's captions say the results were made from (the log, the noise
# models): derived from the config once, read by workflow/report/*.rst (after the
# validation, so the schema does not see it).
config["_report"] = report_context(config)
FUSION_ON = bool(config["fusion"]["enabled"] and EVAL_RUNS)
if FUSION_ON and not NOISE_ON:
    raise ValueError(
        "config: key 'fusion.enabled' is true but the filters have no noise models: "
        "set logs.stationary (a still log) or noise.fallback, or fusion.enabled: false"
    )
# One TUM file per estimator of the config, and the reference's.
FUSION_TUM = list(configured_estimators(config["fusion"]["estimators_config"])) + [
    "truth"
]
# Artifacts of the primary run that the figures read from results/fusion/.
FUSION_PRIMARY = [
    "estimates.parquet",
    "estimates.mcap",
    "observability.json",
    "nees.parquet",
]
MC = config["fusion"]["mc"]
MC_LEVELS = list(range(len(MC["noise_scales"])))
MC_SHARDS = list(range(-(-int(MC["n_runs"]) // int(MC["runs_per_shard"]))))
# The headline (primary) run as the campaign's most central draw (carfuse.fusion.headline):
# its rule reads the nominal level's shards, so it runs after the campaign.
HEADLINE_SHARDS = (
    expand(
        "results/fusion/mc/level{level}/shard_{shard}.json",
        level=nominal_level(MC),
        shard=MC_SHARDS,
    )
    if MC.get("headline", "log") == "typical" and MC_SHARDS
    else []
)
# Cluster requests of one shard / one merge job (doubled on each retry, so a job
# killed for memory or time gets more). Measured by benchmarks/bench_campaign.py: a
# shard 2.3 s fixed + 0.1 s per run without the UKF, peak 305-380 MB for 5-100 runs;
# so ~2x that memory and 1 s per run (room for the UKF, ~10x slower). The merge keeps
# the per-run scalar table and streams the error arrays (memory-mapped): peak 348 MB
# for 200 runs, 1394 MB for 100,000 (bench_campaign.py --merge-runs, 2026-12-19).
MC_SHARD_MEM_MB = 800 + int(MC["runs_per_shard"])  # [MB]
MC_SHARD_RUNTIME_MIN = 5 + -(-int(MC["runs_per_shard"]) // 60)  # [min]
MC_MERGE_MEM_MB = 1000 + int(MC["n_runs"]) // 100  # [MB]
MC_MERGE_RUNTIME_MIN = 10 + int(MC["n_runs"]) // 1000  # [min]
# Optional sensors (the gyro) whose noise artifact the noise stage writes (noise.channels):
# the filters then carry their error states.
FUSION_NOISE_OPT = [s for s in OPTIONAL_NOISE_SENSORS if s in NOISE_CHANNELS]
FUSION_VEHICLE = (
    ["results/vehicle_id/params.json"] if config["fusion"]["use_identified"] else []
)


if FUSION_ON:

    rule fusion:
        input:
            bag=lambda wc: EVAL_RUNS[wc.run],
            noise=expand("results/noise/{sensor}.json", sensor=P.NOISE_SENSORS),
            noise_opt=expand("results/noise/{sensor}.json", sensor=FUSION_NOISE_OPT),
            vehicle=FUSION_VEHICLE,
            mc=lambda wc: HEADLINE_SHARDS if wc.run == PRIMARY_RUN else [],
        output:
            estimates="results/fusion/{run}/estimates.parquet",
            bag="results/fusion/{run}/estimates.mcap",
            observability="results/fusion/{run}/observability.json",
            nees="results/fusion/{run}/nees.parquet",
            tum=expand("results/fusion/{{run}}/{estimator}.tum", estimator=FUSION_TUM),
            metrics="results/fusion/metrics/run_{run}.json",
        log:
            "results/logs/fusion/run_{run}.log",
        wildcard_constraints:
            run="|".join(EVAL_RUNS),
        conda:
            "../envs/carfuse.yaml"
        resources:
            mem_mb=2000,
            runtime=20,
        params:
            cfg=lambda wc: P.fusion_params(config),
            noise_opt=FUSION_NOISE_OPT,
        script:
            "../scripts/fusion.py"

    rule fusion_primary:
        input:
            expand("results/fusion/{run}/{name}", run=PRIMARY_RUN, name=FUSION_PRIMARY),
        output:
            expand("results/fusion/{name}", name=FUSION_PRIMARY),
        log:
            "results/logs/fusion/primary.log",
        conda:
            "../envs/carfuse.yaml"
        shell:
            "(for f in {input}; do cp $f results/fusion/; done) > {log} 2>&1"

    rule fusion_floors:
        input:
            expand("results/fusion/metrics/run_{run}.json", run=list(EVAL_RUNS)),
            "results/noise/metrics.json",
        output:
            # the CSV (full precision) and the HTML go into the report, as every table's
            csv=report(
                "results/tables/fusion_floors.csv",
                caption="../report/table_fusion_floors.rst",
                category="7. Tables",
                subcategory="estimators",
            ),
            md="results/tables/fusion_floors.md",
            html=report(
                "results/tables/fusion_floors.html",
                caption="../report/table_fusion_floors.rst",
                category="7. Tables",
                subcategory="estimators",
            ),
        log:
            "results/logs/fusion/floors.log",
        conda:
            "../envs/carfuse.yaml"
        params:
            runs=EVAL_RUNS,
        script:
            "../scripts/fusion_floors.py"

    rule fusion_metrics:
        input:
            expand("results/fusion/metrics/run_{run}.json", run=list(EVAL_RUNS)),
            expand("results/fusion/metrics/mc_level{level}.json", level=MC_LEVELS)
            if int(MC["n_runs"]) > 0
            else [],
        output:
            "results/fusion/metrics.json",
        log:
            "results/logs/fusion/metrics.log",
        conda:
            "../envs/carfuse.yaml"
        script:
            "../scripts/merge_metrics.py"


if FUSION_ON and int(MC["n_runs"]) > 0:

    rule fusion_mc:
        input:
            bag=EVALUATION_BAG,
            noise=expand("results/noise/{sensor}.json", sensor=P.NOISE_SENSORS),
            vehicle=FUSION_VEHICLE,
        output:
            shard="results/fusion/mc/level{level}/shard_{shard}.json",
            errors="results/fusion/mc/level{level}/shard_{shard}_errors.npy",
        log:
            "results/logs/fusion/mc/level{level}_shard_{shard}.log",
        wildcard_constraints:
            level=r"\d+",
            shard=r"\d+",
        conda:
            "../envs/carfuse.yaml"
        resources:
            mem_mb=lambda wc, attempt: attempt * MC_SHARD_MEM_MB,
            runtime=lambda wc, attempt: attempt * MC_SHARD_RUNTIME_MIN,
        params:
            cfg=lambda wc: P.fusion_params(config),
        script:
            "../scripts/fusion_mc.py"

    rule fusion_mc_merge:
        input:
            shards=expand(
                "results/fusion/mc/level{{level}}/shard_{shard}.json", shard=MC_SHARDS
            ),
            errors=expand(
                "results/fusion/mc/level{{level}}/shard_{shard}_errors.npy",
                shard=MC_SHARDS,
            ),
            # the headline run, placed in the distribution (level 0 only). A typical
            # headline (a draw of this campaign) places itself, in rule fusion: the merge
            # then runs beside it instead of after it (issue 18).
            single=lambda wc: (
                [f"results/fusion/metrics/run_{PRIMARY_RUN}.json"]
                if int(wc.level) == 0 and not HEADLINE_SHARDS
                else []
            ),
        output:
            table="results/fusion/mc/level{level}/runs.parquet",
            envelopes="results/fusion/mc/level{level}/envelopes.parquet",
            consistency="results/fusion/mc/level{level}/consistency.parquet",
            metrics="results/fusion/metrics/mc_level{level}.json",
        log:
            "results/logs/fusion/mc/level{level}_merge.log",
        wildcard_constraints:
            level=r"\d+",
        conda:
            "../envs/carfuse.yaml"
        resources:
            mem_mb=lambda wc, attempt: attempt * MC_MERGE_MEM_MB,
            runtime=lambda wc, attempt: attempt * MC_MERGE_RUNTIME_MIN,
        params:
            cfg=lambda wc: P.fusion_params(config),
            run=PRIMARY_RUN,
        script:
            "../scripts/fusion_mc_merge.py"

    rule fusion_mc_nominal:
        input:
            table="results/fusion/mc/level0/runs.parquet",
            envelopes="results/fusion/mc/level0/envelopes.parquet",
        output:
            table="results/fusion/mc.parquet",
            envelopes="results/fusion/mc_envelopes.parquet",
        log:
            "results/logs/fusion/mc/nominal.log",
        conda:
            "../envs/carfuse.yaml"
        shell:
            "(cp {input.table} {output.table} && cp {input.envelopes} {output.envelopes}) > {log} 2>&1"
