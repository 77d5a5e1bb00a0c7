# Stage noise: inverse shaping filter, whiteness tests and Allan deviation per sensor
# from the stationary log (SPEC section 6); writes the Q and R the fusion stage loads.
# Without a still log (logs.stationary: null) the artifacts come from the config's
# noise.fallback models, flagged as such in the artifacts and the metrics.

NOISE_CHANNELS = list(config["noise"]["channels"])


if config["logs"]["stationary"]:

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
        priority: PRIORITY_NOISE
        conda:
            "../envs/carfuse.yaml"
        resources:
            # Follows the log: the characterisation needs 40-70 B per sample and
            # channel (benchmarks/bench_noise.py --scale); measured 674 MB peak RSS for a
            # 56 MB MCAP of 6 channels x 1.08 M samples: 1 GB + 15x the bag's size.
            mem_mb=lambda wc, input: int(1000 + 15 * input.size_mb),
            runtime=20,
        params:
            cfg=lambda wc: P.stage_params(config, "noise"),
        script:
            "../scripts/noise.py"

elif config["noise"].get("fallback"):

    rule noise_fallback:
        output:
            models=expand("results/noise/{sensor}.json", sensor=NOISE_CHANNELS),
            metrics="results/noise/metrics.json",
        log:
            "results/logs/noise/noise.log",
        conda:
            "../envs/carfuse.yaml"
        params:
            cfg=lambda wc: P.stage_params(config, "noise"),
        script:
            "../scripts/noise.py"


NOISE_ON = bool(config["logs"]["stationary"] or config["noise"].get("fallback"))
