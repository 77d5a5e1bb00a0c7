# Stage metrics: merge every stage's metrics.json into results/metrics.json. The
# stages are carfuse.stages.registry.STAGES; those a rule of this workflow produces
# are merged (asked when the DAG is built, so the include order does not matter).


rule metrics:
    input:
        get_stage_metrics,
    output:
        "results/metrics.json",
    log:
        "results/logs/metrics.log",
    conda:
        "../envs/carfuse.yaml"
    script:
        "../scripts/merge_metrics.py"
