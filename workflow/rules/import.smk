# Stage import: recordings in CSV files (config import.csv, files under data_dir)
# become ROS 2 bags results/import/<name>.mcap written through the topic map, so the
# stages read recorded logs as they read simulated ones (point config logs.* at
# them). Bags recorded as MCAP need no import: point logs.* at them directly.

from carfuse.stages import import_logs as IMP

IMPORTS = IMP.import_names(config)


rule import_csv:
    input:
        lambda wc: IMP.import_input_files(config, wc.name),
    output:
        bag="results/import/{name}.mcap",
        metrics="results/import/metrics/{name}.json",
    log:
        "results/logs/import/{name}.log",
    wildcard_constraints:
        name="|".join(IMPORTS) if IMPORTS else "(?!x)x",
    conda:
        "../envs/carfuse.yaml"
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        cfg=lambda wc: IMP.import_params(config, wc.name),
    script:
        "../scripts/import_csv.py"


rule import_metrics:
    input:
        expand("results/import/metrics/{name}.json", name=IMPORTS),
    output:
        "results/import/metrics.json",
    log:
        "results/logs/import/metrics.log",
    conda:
        "../envs/carfuse.yaml"
    script:
        "../scripts/merge_metrics.py"
