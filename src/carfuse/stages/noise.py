"""Stage ``noise``: sensor error models from a stationary log (SPEC §6, (32)–(35), (43), (45)).

For each channel (accelerometer x/y, tachometer, compass) the inverse shaping filter
(32) and its alternatives are fitted and tested (:func:`carfuse.noise.characterise_signals`);
the stage writes one ``noise_model`` artifact per sensor (the fusion stage's Q and R),
one figure per sensor (ACF of the whitened residual with its band, histogram against
the normal density, Allan deviation with the model's prediction) and the metrics
``noise.<sensor>.*``. A simulated log's truth (metadata ``carfuse.truth``) scores the fit.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

from carfuse.artifacts import provenance, write_json_artifact
from carfuse.metrics import write_metrics
from carfuse.stages.common import stage_logging

__all__ = ["run_noise"]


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
    bag: str | os.PathLike,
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
    from carfuse.logs import read_signals
    from carfuse.noise import characterise_signals, whiten
    from carfuse.noise.plots import channel_figure
    from carfuse.plots.style import save_figure
    from carfuse.stages.motor_id import bag_truth

    with stage_logging(log, "noise") as logger:
        cfg = params["noise"]
        channels = list(out_models)
        signals = read_signals(bag, params["topic_map"], names=channels)
        truth_rec = bag_truth(bag)
        truth = truth_rec.get("sensor_errors") if truth_rec else None
        results, metrics = characterise_signals(
            signals,
            channels,
            truth=truth,
            options=cfg.get("options") or None,
            source=os.fspath(bag),
        )
        prov = provenance("noise", [bag], params)
        for ch in channels:
            res = results[ch]
            for msg in res.get("messages", []):
                logger.info("%s: %s", ch, msg)
            write_json_artifact(
                out_models[ch], "noise_model", {**res, "parameters": _parameters(res)}, prov
            )
            fig = channel_figure(whiten(signals[ch]["value"].to_numpy(float), res), res)
            png = os.fspath(out_figures[ch])
            save_figure(fig, [png, png[: -len(".png")] + ".pdf"], prov, title=f"noise model: {ch}")
            logger.info(
                "%s: model %s, a = %s, k2 = %s", ch, res["model"], res.get("a"), res.get("k2")
            )
        write_metrics(out_metrics, metrics, prov, stage="noise")
        return metrics
