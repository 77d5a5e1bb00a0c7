# Stage metrics: merge every stage's metrics.json into results/metrics.json.
# Included last, so STAGE_METRICS holds every stage.


rule metrics:
    input:
        STAGE_METRICS,
    output:
        "results/metrics.json",
    log:
        "results/logs/metrics.log",
    conda:
        "../envs/carfuse.yaml"
    script:
        "../scripts/merge_metrics.py"
