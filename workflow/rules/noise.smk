# Stage noise: inverse shaping filter, whiteness tests and Allan deviation per sensor
# from the stationary log (SPEC section 6); writes the Q and R the fusion stage loads.

NOISE_CHANNELS = list(config["noise"]["channels"])


rule noise:
    input:
        bag=config["logs"]["stationary"],
    output:
        models=expand("results/noise/{sensor}.json", sensor=NOISE_CHANNELS),
        figures=report(
            expand("results/noise/{sensor}.png", sensor=NOISE_CHANNELS),
            caption="../report/noise.rst",
            category="4. Noise models",
        ),
        metrics="results/noise/metrics.json",
    log:
        "results/logs/noise/noise.log",
    conda:
        "../envs/carfuse.yaml"
    resources:
        mem_mb=2000,
        runtime=20,
    params:
        cfg=lambda wc: P.stage_params(config, "noise"),
    script:
        "../scripts/noise.py"


STAGE_METRICS.append("results/noise/metrics.json")
FINAL_OUTPUTS.extend(expand("results/noise/{sensor}.json", sensor=NOISE_CHANNELS))
