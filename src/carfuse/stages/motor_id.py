"""Stage ``motor_id``: fit the DC motor's transfer function (10) from a bench log.

Reads ``<motor>_voltage`` and ``<motor>_current`` through the topic map, fits (10) by
output error (:func:`carfuse.ident.motor.fit_motor_from_signals`), and writes

* ``<motor>.json`` (kind ``motor_model``): the model (coefficients, covariance,
  physical parameters, ``gear_ratio``, ``K_m``) that later stages load to turn
  current into torque;
* ``<motor>_report.json`` (kind ``motor_fit_report``): fit %, residual tests, warnings;
* figures: validation (measured vs simulated current), residual tests, Bode with
  uncertainty band;
* the metrics fragment ``motor_id.<motor>.*``. When the bag carries the simulator's
  truth (metadata record ``carfuse.truth``), the coefficients are scored against it.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

from carfuse.artifacts import provenance, write_json_artifact
from carfuse.metrics import write_metrics
from carfuse.stages.common import bag_truth, read_stage_log, save_png_and_pdf, stage_logging

__all__ = ["bag_truth", "run_motor_id"]


def run_motor_id(
    motor: str,
    bag: str | os.PathLike,
    params: Mapping[str, Any],
    out_model: str | os.PathLike,
    out_report: str | os.PathLike,
    out_figures: Mapping[str, str | os.PathLike],
    out_metrics: str | os.PathLike,
    log: str | os.PathLike | None = None,
) -> dict[str, Any]:
    """Identify ``motor`` from ``bag``.

    Parameters
    ----------
    motor : {"drive", "steer"}
    bag : path-like
        Bench log (ROS 2 MCAP).
    params : mapping
        ``topic_map`` and the config section ``motor_id`` (``structure``,
        ``validation_fraction``, ``n_starts``, ``max_lag``, ``input_delay_samples``,
        ``fastest_time_constant_s``, ``resample_dt``, ``known`` per motor).
    out_model, out_report, out_metrics : path-like
    out_figures : mapping
        ``validation``, ``residuals``, ``bode`` → PNG path (a PDF is written beside each).
    """
    from carfuse.ident.motor import fit_motor_from_signals, motor_metrics
    from carfuse.model.motor import MotorParams
    from carfuse.plots.motor_id import plot_bode, plot_residual_tests, plot_validation
    from carfuse.plots.style import plot_style

    with stage_logging(log, "motor_id") as logger:
        cfg = params["motor_id"]
        names = [f"{motor}_voltage", f"{motor}_current"]
        signals, repairs = read_stage_log(bag, params, names, prefix=f"motor_id.{motor}")
        known = dict(cfg.get("known", {}).get(motor, {}))
        fit = fit_motor_from_signals(
            signals,
            motor,
            source=os.fspath(bag),
            resample_dt=cfg.get("resample_dt"),
            max_gap_s=cfg.get("max_gap_s"),
            structure=cfg["structure"],
            validation_fraction=cfg["validation_fraction"],
            known=known or None,
            fastest_time_constant_s=cfg.get("fastest_time_constant_s"),
            n_starts=cfg["n_starts"],
            max_lag=cfg["max_lag"],
            input_delay_samples=cfg.get("input_delay_samples", 0),
        )
        for w in fit.warnings:
            logger.warning("%s: %s", motor, w)
        truth_rec = bag_truth(bag)
        truth = None
        if truth_rec is not None and motor in truth_rec.get("motors", {}):
            truth = MotorParams.from_dict(truth_rec["motors"][motor])
        prov = provenance("motor_id", [bag], {"motor": motor, **params}, seed=None)
        write_json_artifact(out_model, "motor_model", fit.model.to_dict(), prov)
        write_json_artifact(out_report, "motor_fit_report", fit.report(), prov)
        with plot_style():
            figs = {
                "validation": plot_validation(fit),
                "residuals": plot_residual_tests(fit),
                "bode": plot_bode(fit.model),
            }
            for key, fig in figs.items():
                save_png_and_pdf(fig, out_figures[key], prov, f"{motor} motor: {key}")
        metrics = {**motor_metrics(fit, motor=motor, truth=truth), **repairs}
        write_metrics(out_metrics, metrics, prov, stage="motor_id")
        logger.info(
            "%s: validation fit %.2f %%, coefficients %s",
            motor,
            fit.fit_percent_validation,
            fit.model.coefficients,
        )
        return metrics
