# Stage simulate: the virtual robot records one ROS 2 bag (MCAP) per scenario.


rule simulate:
    input:
        identified=lambda wc: (
            ["results/vehicle_id/params.json"]
            if config["simulate"]["use_identified"]
            and wc.scenario in config["simulate"]["identified_scenarios"]
            else []
        ),
    output:
        bag="results/simulate/{scenario}.mcap",
        metrics="results/simulate/metrics/{scenario}.json",
    log:
        "results/logs/simulate/{scenario}.log",
    wildcard_constraints:
        scenario="|".join(SCENARIOS),
    priority: lambda wc: SCENARIO_PRIORITY[wc.scenario]
    conda:
        "../envs/carfuse.yaml"
    resources:
        mem_mb=1000,
        runtime=10,
    params:
        cfg=lambda wc: P.scenario_params(config, wc.scenario),
    script:
        "../scripts/simulate.py"


rule simulate_metrics:
    input:
        expand("results/simulate/metrics/{scenario}.json", scenario=SCENARIOS),
    output:
        "results/simulate/metrics.json",
    log:
        "results/logs/simulate/metrics.log",
    conda:
        "../envs/carfuse.yaml"
    script:
        "../scripts/merge_metrics.py"
