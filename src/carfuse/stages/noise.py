"""Stage ``noise``: sensor error models from a stationary log (SPEC §6, (32)–(35), (43), (45)).

For each channel (accelerometer, gyroscope, tachometer, compass, potentiometer,
magnetometer axes) the inverse shaping filter (32) and its alternatives are fitted and
tested, then, if they do not explain the whole Allan variance, the composite model
(:func:`carfuse.noise.characterise_signals`); the stage writes one ``noise_model``
artifact per sensor (its ``sensor_error`` is the
:class:`~carfuse.model.sensor_error.SensorError` the fusion stage reads), one figure per
sensor and the metrics ``noise.<sensor>.*``. Each channel on its own: a channel that
cannot be characterised (refused as non-stationary, bad data) gets its fallback model
if the config has one, else an artifact with ``status: "refused"``, the reason and the
model-free Allan terms; the other channels go on. A simulated log's truth (metadata
``carfuse.truth``) scores the fit.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

from carfuse.artifacts import provenance, write_json_artifact
from carfuse.errors import CarfuseError
from carfuse.metrics import write_metrics
from carfuse.stages.common import bag_truth, read_stage_log, save_png_and_pdf, stage_logging

__all__ = ["run_noise"]


def _fallback_figure(sig, res):
    """The raw still-log channel, titled with why the fallback model was used."""
    from carfuse.plots.style import new_figure

    fig, ax = new_figure()
    ax.plot(sig["t"].to_numpy(float), sig["value"].to_numpy(float), lw=0.8)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel(f"{res['channel']} at rest [{res.get('unit', 'SI')}]")
    ax.set_title(
        f"{res['channel']}: fallback model ({res['model']}); not characterised", fontsize=9
    )
    return fig


def _write_fallback(channels, fallback, params, out_models, out_metrics, logger) -> dict:
    """Artifacts from the config's fallback models (no still log); no figures to draw."""
    prov = provenance("noise", [], params)
    metrics: dict[str, Any] = {}
    for ch in channels:
        res = {**fallback[ch], "channel": ch, "source": "config noise.fallback"}
        write_json_artifact(
            out_models[ch], "noise_model", {**res, "parameters": _parameters(res)}, prov
        )
        metrics[f"noise.{ch}.model"] = str(res["model"])
        metrics[f"noise.{ch}.from_fallback"] = True
        logger.warning("%s: no still log; using the configured fallback model %s", ch, res)
    write_metrics(out_metrics, metrics, prov, stage="noise")
    return metrics


def _refused(ch: str, exc: Exception, bag) -> dict:
    """The artifact of a channel that could not be characterised (no fallback model)."""
    partial = getattr(exc, "partial", None) or {}
    return {
        "channel": ch,
        "source": os.fspath(bag),
        "status": "refused",
        "model": None,
        "accepted": False,
        "reason": str(exc),
        "error_type": type(exc).__name__,
        "findings": getattr(exc, "findings", None),
        **partial,
    }


def _parameters(res: Mapping[str, Any]) -> dict[str, dict]:
    """The fitted parameters as ``{name: {value, se, ci95, unit}}`` (for the tables)."""
    unit = res.get("unit", "")
    out: dict[str, dict] = {}
    a, a_se = res.get("a"), res.get("a_se")
    if a is not None:
        ci = [a - 1.96 * a_se, a + 1.96 * a_se] if a_se is not None else None
        out["a"] = {"value": a, "se": a_se, "ci95": ci, "unit": "-"}
    if res.get("k2") is not None:
        out["k2"] = {
            "value": res["k2"],
            "se": res.get("k2_se"),
            "ci95": res.get("k2_ci95"),
            "unit": f"({unit})^2",
        }
    if res.get("r_white") is not None:
        out["r_white"] = {
            "value": res["r_white"],
            "se": res.get("r_white_se"),
            "ci95": None,
            "unit": f"({unit})^2",
        }
    if res.get("dc_bias") is not None:
        out["dc_bias"] = {"value": res["dc_bias"], "se": None, "ci95": None, "unit": unit}
    return out


def run_noise(
    bag: str | os.PathLike | None,
    params: Mapping[str, Any],
    out_models: Mapping[str, str | os.PathLike],
    out_figures: Mapping[str, str | os.PathLike],
    out_metrics: str | os.PathLike,
    log: str | os.PathLike | None = None,
) -> dict[str, Any]:
    """Characterise the noise of every channel in ``out_models`` from ``bag``.

    Parameters
    ----------
    bag : path-like
        Stationary log (ROS 2 MCAP).
    params : mapping
        ``noise`` (``channels``, ``options`` = :class:`carfuse.noise.NoiseOptions`
        fields) and ``topic_map``.
    out_models, out_figures : mapping
        Channel → JSON artifact path / PNG path (a PDF is written beside each PNG).
    out_metrics : path-like
    """
    from carfuse.noise import NoiseError, characterise_signals, whiten
    from carfuse.plots.noise import channel_figure

    with stage_logging(log, "noise") as logger:
        cfg = params["noise"]
        channels = list(out_models)
        fallback = dict(cfg.get("fallback") or {})
        if bag is None:
            missing = [ch for ch in channels if ch not in fallback]
            if missing:
                raise CarfuseError(
                    f"noise: no still log (logs.stationary is null) and no noise.fallback "
                    f"model for {missing}; give one per channel"
                )
            return _write_fallback(channels, fallback, params, out_models, out_metrics, logger)
        signals, repairs = read_stage_log(bag, params, channels, prefix="noise")
        truth_rec = bag_truth(bag)
        truth = truth_rec.get("sensor_errors") if truth_rec else None
        results: dict[str, dict] = {}
        metrics: dict[str, Any] = dict(repairs)
        for ch in channels:
            try:
                res, met = characterise_signals(
                    {ch: signals[ch]},
                    [ch],
                    truth=truth,
                    options=cfg.get("options") or None,
                    source=os.fspath(bag),
                )
            except NoiseError as exc:
                if ch not in fallback:
                    logger.error("%s: refused: %s", ch, exc)
                    results[ch] = _refused(ch, exc, bag)
                    metrics[f"noise.{ch}.refused"] = True
                    continue
                # A recorded still log may not fit any model (a sensor that reads exactly
                # 0 at rest, a drifting heading): use the declared model, say so.
                logger.warning("%s: %s; using the configured fallback model", ch, exc)
                results[ch] = {
                    **fallback[ch],
                    "channel": ch,
                    "source": "config noise.fallback",
                    "fallback_reason": str(exc),
                }
                metrics[f"noise.{ch}.model"] = str(fallback[ch]["model"])
                metrics[f"noise.{ch}.from_fallback"] = True
                continue
            results.update(res)
            metrics.update(met)
        prov = provenance("noise", [bag], params)
        for ch in channels:
            res = results[ch]
            for msg in res.get("messages", []):
                logger.info("%s: %s", ch, msg)
            write_json_artifact(
                out_models[ch], "noise_model", {**res, "parameters": _parameters(res)}, prov
            )
            if ch in out_figures:
                if "fallback_reason" in res or res.get("status") == "refused":
                    fig = _fallback_figure(signals[ch], res)
                else:
                    fig = channel_figure(whiten(signals[ch]["value"].to_numpy(float), res), res)
                save_png_and_pdf(fig, out_figures[ch], prov, f"noise model: {ch}")
            logger.info(
                "%s: model %s, accepted %s", ch, res.get("model"), res.get("accepted", False)
            )
        write_metrics(out_metrics, metrics, prov, stage="noise")
        return metrics
