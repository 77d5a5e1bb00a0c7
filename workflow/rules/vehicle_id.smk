# Stage vehicle_id: least-squares identification of the dynamic and friction
# parameters rho of (9) from manoeuvre logs (SPEC section 2).

VEHICLE_ID_ON = bool(config["vehicle_id"]["enabled"] and config["logs"]["ident"])
# The output-error figure exists when the output-error refinement runs.
_VID_OE = bool((config["vehicle_id"].get("settings") or {}).get("output_error"))
_VID_OE_FIGURE = (
    {
        "output_error": report(
            "results/vehicle_id/output_error.png",
            caption="../report/vehicle_id_output_error.rst",
            category="3. Vehicle identification",
        )
    }
    if _VID_OE
    else {}
)
# The torques of (9) need both motor models (MOTORS: motor_id.smk, included before).
_VID_NO_MOTOR = [m for m in ("drive", "steer") if m not in MOTORS]
if VEHICLE_ID_ON and _VID_NO_MOTOR:
    from carfuse.config import ConfigError

    raise ConfigError(
        f"config: key 'vehicle_id.enabled' is true but no motor model {_VID_NO_MOTOR} is "
        "identified (motor_id.motors, logs.motor_bench.<motor>): set vehicle_id.enabled: "
        "false, or give the motor's bench log"
    )


if VEHICLE_ID_ON:

    rule vehicle_id:
        input:
            ident=config["logs"]["ident"],
            holdout=(
                [config["logs"]["ident_holdout"]]
                if config["logs"]["ident_holdout"]
                else []
            ),
            motors=expand("results/motor_id/{motor}.json", motor=["drive", "steer"]),
            # the tachometer's error model (std and correlation time) from the noise stage
            tachometer_noise=["results/noise/tachometer.json"] if NOISE_ON else [],
        output:
            **_VID_OE_FIGURE,
            params="results/vehicle_id/params.json",
            torques=report(
                "results/vehicle_id/torques.png",
                caption="../report/vehicle_id_torques.rst",
                category="3. Vehicle identification",
            ),
            identifiability=report(
                "results/vehicle_id/identifiability.png",
                caption="../report/vehicle_id_identifiability.rst",
                category="3. Vehicle identification",
            ),
            resimulation=report(
                "results/vehicle_id/resimulation.png",
                caption="../report/vehicle_id_resimulation.rst",
                category="3. Vehicle identification",
            ),
            metrics="results/vehicle_id/metrics.json",
        log:
            "results/logs/vehicle_id/vehicle_id.log",
        priority: PRIORITY_UPSTREAM
        conda:
            "../envs/carfuse.yaml"
        resources:
            mem_mb=2000,
            runtime=20,
        params:
            cfg=lambda wc: P.vehicle_id_params(config),
        script:
            "../scripts/vehicle_id.py"
