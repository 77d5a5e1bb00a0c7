# Stage motor_id: the DC motors' transfer functions (10) from bench logs (SPEC section 3).

# Motors to identify: those listed that have a bench log (a car may have none).
MOTORS = [
    m for m in config["motor_id"]["motors"] if config["logs"]["motor_bench"].get(m)
]


rule motor_id:
    input:
        bag=lambda wc: config["logs"]["motor_bench"][wc.motor],
    output:
        model="results/motor_id/{motor}.json",
        report="results/motor_id/{motor}_report.json",
        validation=report(
            "results/motor_id/{motor}_validation.png",
            caption="../report/motor_id_validation.rst",
            category="2. Motor identification",
            subcategory="{motor}",
        ),
        residuals=report(
            "results/motor_id/{motor}_residuals.png",
            caption="../report/motor_id_residuals.rst",
            category="2. Motor identification",
            subcategory="{motor}",
        ),
        bode=report(
            "results/motor_id/{motor}_bode.png",
            caption="../report/motor_id_bode.rst",
            category="2. Motor identification",
            subcategory="{motor}",
        ),
        metrics="results/motor_id/metrics/{motor}.json",
    log:
        "results/logs/motor_id/{motor}.log",
    wildcard_constraints:
        motor="drive|steer",
    priority: PRIORITY_UPSTREAM
    conda:
        "../envs/carfuse.yaml"
    resources:
        mem_mb=1000,
        runtime=10,
    params:
        cfg=lambda wc: P.stage_params(config, "motor_id"),
    script:
        "../scripts/motor_id.py"


rule motor_id_metrics:
    input:
        expand("results/motor_id/metrics/{motor}.json", motor=MOTORS),
    output:
        "results/motor_id/metrics.json",
    log:
        "results/logs/motor_id/metrics.log",
    conda:
        "../envs/carfuse.yaml"
    script:
        "../scripts/merge_metrics.py"
