"""Stage ``vehicle_id``: least-squares identification of ρ of (9) from manoeuvre logs.

Reads the identification logs and the held-out log through the topic map, turns the
motor currents into torques with the identified motor models (``motor_id/<motor>.json``:
torque = gear_ratio · K_m · current), solves (9) by weighted least squares with the
Stribeck shapes by separable least squares (:func:`carfuse.ident.vehicle.identify_vehicle`),
re-simulates the held-out log with the identified parameters
(:func:`carfuse.sim.resimulate`) and writes

* ``params.json`` (kind ``vehicle_params``): ρ with covariance, shapes, identifiability;
* figures: measured vs predicted torques, held-out re-simulation, identifiability;
* the metrics ``vehicle_id.*`` (scored against the simulator's truth when the logs carry it).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

from carfuse.artifacts import provenance, read_json_artifact, write_json_artifact
from carfuse.metrics import write_metrics
from carfuse.stages.common import bag_truth, read_stage_log, save_png_and_pdf, stage_logging

__all__ = [
    "IDENT_SIGNALS",
    "motor_params_for_simulation",
    "load_identified_vehicle",
    "run_vehicle_id",
]

#: Signals the identification reads from each log.
IDENT_SIGNALS = (
    "potentiometer",
    "tachometer",
    "drive_current",
    "steer_current",
    "drive_voltage",
    "steer_voltage",
)


def motor_params_for_simulation(models: Mapping[str, Mapping], config_motors: Mapping) -> dict:
    """Motor parameters for re-simulation: identified R, L, K_m, K_b where known.

    The rotor's J and K_f do not enter the vehicle simulation (they are part of the
    vehicle's J_d, F_v), so the config's values fill them.
    """
    out = {}
    for m, cfg in config_motors.items():
        d = dict(cfg)
        phys = (models.get(m) or {}).get("physical", {}).get("parameters", {})
        for k in ("R", "L", "K_m", "K_b"):
            if k in phys and phys[k].get("value") is not None:
                d[k] = float(phys[k]["value"])
        if m in models and models[m].get("gear_ratio"):
            d["gear_ratio"] = float(models[m]["gear_ratio"])
        out[m] = d
    return out


def _table(result: Mapping) -> dict[str, dict]:
    """ρ and the Stribeck shapes as ``{name: {value, se, ci95, unit, identified}}`` (tables)."""
    out = {}
    for group in ("rho", "shape"):
        for name, e in result.get(group, {}).items():
            if not isinstance(e, Mapping) or "estimate" not in e:
                continue
            out[name] = {
                "value": e["estimate"],
                "se": e.get("std_error"),
                "ci95": e.get("ci95"),
                "unit": e.get("unit", ""),
                "identified": e.get("identified", True),
                "rel_std_error": e.get("rel_std_error"),
                "at_bound": bool(e.get("at_bound", False)),
                "method": e.get("method", "least_squares"),
            }
    return out


def _not_identifiable(result: Mapping) -> dict:
    """What the logs do not determine: parameters and the undetermined combinations."""
    ident = result.get("identifiability", {})
    return {
        "parameters": list(ident.get("not_identified", [])),
        "undetermined_combinations": list(ident.get("undetermined_combinations", [])),
        "determined_combinations": list(ident.get("determined_combinations", [])),
    }


def load_identified_vehicle(path: str | os.PathLike, base: Mapping):
    """:class:`~carfuse.model.vehicle.VehicleParams` from a ``vehicle_params`` artifact."""
    from carfuse.ident.vehicle import vehicle_params_from_result
    from carfuse.model.vehicle import VehicleParams

    doc = read_json_artifact(path, kind="vehicle_params")
    return vehicle_params_from_result(doc["data"], base=VehicleParams.from_dict(base))


def run_vehicle_id(
    ident_bags: Sequence[str | os.PathLike],
    holdout_bag: str | os.PathLike | None,
    motor_models: Mapping[str, str | os.PathLike],
    params: Mapping[str, Any],
    out_params: str | os.PathLike,
    out_figures: Mapping[str, str | os.PathLike],
    out_metrics: str | os.PathLike,
    tachometer_noise: str | os.PathLike | None = None,
    log: str | os.PathLike | None = None,
) -> dict[str, Any]:
    """Identify the vehicle and validate on the held-out log.

    Parameters
    ----------
    ident_bags : sequence of path-like
        Identification logs (``logs.ident``).
    holdout_bag : path-like or None
        Held-out log (``logs.ident_holdout``) for the re-simulation check.
    motor_models : mapping
        ``drive``/``steer`` → ``motor_model`` artifact.
    params : mapping
        ``vehicle_id`` (settings), ``vehicle`` (geometry and, for a simulated log, the
        base values), ``motors`` (config; J/K_f for re-simulation), ``topic_map``.
    out_figures : mapping
        ``torques``, ``resimulation``, ``identifiability``, ``output_error`` (per
        identification run, measured vs output-error-simulated ω₁ and δ) → PNG paths.
    tachometer_noise : path-like, optional
        The noise stage's tachometer model: its stationary std and correlation time
        set ``noise_std_tachometer``/``noise_corr_time_tachometer_s`` unless the
        settings give them (the identifier's own white-noise estimate understates a
        Gauss–Markov error about tenfold, which would defeat its bias compensation).
    """
    from carfuse.ident.vehicle import (
        identify_vehicle,
        validate_resimulation,
        vehicle_id_metrics,
        vehicle_params_from_result,
    )
    from carfuse.model.vehicle import VehicleParams
    from carfuse.sim import resimulate

    with stage_logging(log, "vehicle_id") as logger:
        repairs: dict[str, int] = {}

        def read(bag):
            sig, rep = read_stage_log(bag, params, list(IDENT_SIGNALS), prefix="vehicle_id")
            for k, v in rep.items():
                repairs[k] = repairs.get(k, 0) + v  # summed over the stage's logs
            return sig

        logs = [(os.fspath(b), read(b)) for b in ident_bags]
        models = {
            m: read_json_artifact(p, kind="motor_model")["data"] for m, p in motor_models.items()
        }
        base = VehicleParams.from_dict(params["vehicle"])
        settings = _settings(params, tachometer_noise, logger)
        traces: list = []
        result = identify_vehicle(
            [sig for _, sig in logs], models, base, settings or None, traces=traces
        )
        for (name, _), tr in zip(logs, traces, strict=False):
            tr["name"] = os.path.basename(name)
        ident = result["identifiability"]
        logger.info(
            "identified %s; condition number %s",
            ident.get("identified"),
            ident.get("condition_number"),
        )
        validation = None
        inputs = [*ident_bags, *motor_models.values()] + (
            [tachometer_noise] if tachometer_noise else []
        )
        sim_motors = motor_params_for_simulation(models, params["motors"])
        if holdout_bag:
            inputs.append(holdout_bag)
            heldout = read(holdout_bag)
            validation = validate_resimulation(
                result, heldout, sim_motors, lambda h, p, m: resimulate(h, p, m)
            )
            logger.info(
                "held-out re-simulation: fit %.2f %% (omega1), %.2f %% (delta)",
                validation["fit_percent_omega"],
                validation["fit_percent_delta"],
            )
        truth_rec = bag_truth(ident_bags[0])
        truth = (
            VehicleParams.from_dict(truth_rec["vehicle"])
            if truth_rec and "vehicle" in truth_rec
            else None
        )
        prov = provenance("vehicle_id", inputs, params)
        write_json_artifact(
            out_params,
            "vehicle_params",
            {**result, "parameters": _table(result), "not_identifiable": _not_identifiable(result)},
            prov,
        )
        _figures(result, logs[0][1], models, validation, traces, out_figures, prov)
        metrics = {**vehicle_id_metrics(result, validation, truth), **repairs}
        write_metrics(out_metrics, metrics, prov, stage="vehicle_id")
        # The identified parameters load back (what simulate/fusion will do).
        vehicle_params_from_result(result, base=base)
        return metrics


def _settings(params: Mapping[str, Any], tachometer_noise, logger) -> dict[str, Any]:
    """The identification settings: the config's, completed by the tachometer noise model.

    The noise stage's stationary std and correlation time set
    ``noise_std_tachometer`` / ``noise_corr_time_tachometer_s`` unless the settings
    give them.
    """
    settings = dict(params["vehicle_id"].get("settings") or {})
    if tachometer_noise is not None:
        tn = read_json_artifact(tachometer_noise, kind="noise_model")["data"]
        if tn.get("stationary_std") is not None:
            settings.setdefault("noise_std_tachometer", float(tn["stationary_std"]))
        if tn.get("correlation_time_s") is not None:
            settings.setdefault("noise_corr_time_tachometer_s", float(tn["correlation_time_s"]))
        logger.info(
            "tachometer noise from %s: std %s rad/s, correlation time %s s",
            tachometer_noise,
            settings.get("noise_std_tachometer"),
            settings.get("noise_corr_time_tachometer_s"),
        )
    return settings


#: At most this many points per curve of the stage's time-series figures (evenly
#: strided). Why 5000: the figures are 8-10 in wide at 150 dpi (carfuse.plots.style),
#: about 1100 pixel columns per axis, so 5000 points still put more than four in each
#: column (a 60 s log at 100 Hz, 6001 samples, is drawn with every second sample);
#: drawing and embedding the points is what the figures' CPU time grows with.
FIGURE_MAX_POINTS = 5000


def _figures(result, first_log, models, validation, traces, out_figures, prov) -> None:
    """Draw and save the stage's figures (those named in ``out_figures``).

    Torque fit on the first identification log, identifiability, the held-out
    re-simulation (when ``validation``) and the output-error traces (when any).
    """
    from carfuse.ident.vehicle import predict_torques
    from carfuse.plots.style import plot_style
    from carfuse.plots.vehicle_id import (
        plot_identifiability,
        plot_output_error,
        plot_resimulation,
        plot_torque_fit,
    )

    n = FIGURE_MAX_POINTS
    with plot_style():
        figs = {
            "torques": plot_torque_fit(predict_torques(result, first_log, models), max_points=n),
            "identifiability": plot_identifiability(result),
        }
        if validation is not None:
            figs["resimulation"] = plot_resimulation(validation, max_points=n)
        if traces:
            figs["output_error"] = plot_output_error(traces, max_points=n)
        for key, fig in figs.items():
            if key in out_figures:
                save_png_and_pdf(fig, out_figures[key], prov, f"vehicle id: {key}")
