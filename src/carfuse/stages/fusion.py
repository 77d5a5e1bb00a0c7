"""Stage ``fusion``: the estimators of the paper (and beyond) on the evaluation log.

Single run (:func:`run_fusion`) writes, under ``results/fusion/``:

* ``estimates.parquet``: long table ``estimator, t, x, y, theta`` (``truth`` included);
* ``estimates.mcap``: a ROS 2 bag with one ``nav_msgs/msg/Odometry`` topic per
  estimator (``/estimates/<estimator>``) next to ``/ground_truth/odom`` (Foxglove);
* ``observability.json`` (kind ``observability``): rank (51)–(53) along the run,
  singular values, null space, time dependence, compared with the paper's claim;
* ``nees.parquet``: ``estimator, t, nees, nees_dof, nis, nis_dof``;
* the metrics fragment ``fusion.*``.

Monte-Carlo (:func:`run_fusion_mc_shard`, :func:`run_fusion_mc_merge`): the truth of
the evaluation log is kept and only the sensor noise is redrawn per seed (seeds are
independent of the sharding), so shards are separate Snakemake jobs that a cluster
executor spreads; the merge writes the per-run table, the error envelopes and the
``fusion.mc.*`` metrics.

The filters' noise model comes from the noise stage's artifacts (``noise/<sensor>.json``):
no covariance is typed by hand for the default scenario.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from carfuse.artifacts import atomic_path, provenance, read_json_artifact, write_json_artifact
from carfuse.metrics import read_metrics, write_metrics
from carfuse.stages.common import stage_logging

__all__ = [
    "NOISE_SENSORS",
    "load_noise_dicts",
    "load_vehicle",
    "read_evaluation_log",
    "run_fusion",
    "run_fusion_mc_shard",
    "run_fusion_mc_merge",
]

#: The sensors whose noise models the filters need (one artifact each).
NOISE_SENSORS = ("accel_x", "accel_y", "tachometer", "compass")


def load_noise_dicts(paths: Mapping[str, str | os.PathLike]) -> dict[str, dict]:
    """Per-sensor noise dicts from the noise stage's artifacts (kind ``noise_model``)."""
    out = {}
    for sensor in NOISE_SENSORS:
        if sensor not in paths:
            raise ValueError(f"fusion: no noise artifact given for sensor '{sensor}'")
        doc = read_json_artifact(paths[sensor], kind="noise_model")
        data = dict(doc["data"])
        out[sensor] = _first_order(data, sensor)
    return out


def _first_order(d: dict, sensor: str) -> dict:
    """An AR(p > 1) noise model as the Gauss-Markov process of the same variance and lag-1 pole.

    The 11-state error model carries one state per sensor error (SPEC §7), so a richer
    model chosen by the noise stage (recorded logs) enters the filter through its
    first-order approximation; the substitution is logged and recorded in the dict.
    """
    model = str(d.get("model", ""))
    if not (model.startswith("ar") and model[2:].isdigit()):
        return d
    a = float(np.clip(float(d.get("a") or 0.0), 0.0, 0.999))
    var = float(d["stationary_std"]) ** 2
    logging.getLogger("carfuse.fusion").warning(
        "%s: noise model %s approximated by a Gauss-Markov process (a = %.3f, same variance)",
        sensor,
        model,
        a,
    )
    return {
        "model": "gauss_markov",
        "a": a,
        "k2": var * (1.0 - a * a),
        "sample_time_s": d["sample_time_s"],
        "approximated_from": model,
    }


def load_vehicle(params: Mapping[str, Any], identified: str | os.PathLike | None):
    """Vehicle parameters: the identified ones when given, else the config's."""
    from carfuse.model.vehicle import VehicleParams

    if identified:
        from carfuse.ident.vehicle import vehicle_params_from_artifact

        return vehicle_params_from_artifact(
            identified, base=VehicleParams.from_dict(params["vehicle"])
        )
    return VehicleParams.from_dict(params["vehicle"])


def read_evaluation_log(bag: str | os.PathLike, topic_map: Mapping) -> dict[str, pd.DataFrame]:
    """All mapped signals present in ``bag``, headings unwrapped (the reader wraps them)."""
    from carfuse.logs import read_signals

    signals = read_signals(bag, topic_map)
    for name in ("compass", "truth_theta"):
        if name in signals:
            df = signals[name].copy()
            df["value"] = np.unwrap(df["value"].to_numpy(float))
            signals[name] = df
    missing = [
        s
        for s in ("accel_x", "accel_y", "tachometer", "potentiometer", "compass")
        if s not in signals
    ]
    if missing:
        raise ValueError(
            f"{bag}: the evaluation log lacks the sensor signal(s) {missing} (topic map)"
        )
    return signals


def _sample_time(signals: Mapping[str, pd.DataFrame]) -> float:
    return float(np.median(np.diff(signals["tachometer"]["t"].to_numpy(float))))


def _noise_model(params, noise_paths, signals):
    from carfuse.fusion.noise_model import NoiseModel

    dicts = load_noise_dicts(noise_paths)
    return NoiseModel.from_sensor_dicts(
        dicts, _sample_time(signals), **params["fusion"].get("noise_settings", {})
    )


def _estimates_bag(path, estimates: Mapping[str, pd.DataFrame], start_time_ns: int, prov) -> None:
    """Write one Odometry topic per estimator (x, y, heading) beside the truth."""
    from carfuse.artifacts import dumps_canonical
    from carfuse.logs import write_bag

    tmap: dict[str, dict] = {}
    sigs: dict[str, pd.DataFrame] = {}
    some = next(iter(estimates.values()))
    frames = dict(estimates)
    if "truth_x" in some:
        frames["truth"] = pd.DataFrame(
            {
                "t": some["t"],
                "x": some["truth_x"],
                "y": some["truth_y"],
                "theta": some["truth_theta"],
            }
        )
    for name, df in frames.items():
        topic = "/ground_truth/odom" if name == "truth" else f"/estimates/{name}"
        for q, field in (
            ("x", "pose.pose.position.x"),
            ("y", "pose.pose.position.y"),
            ("theta", "pose.pose.orientation"),
        ):
            v = df[q].to_numpy(float)
            if not np.isfinite(v).any():
                continue  # e.g. the compass estimates heading only
            key = f"{name}_{q}"
            entry = {"topic": topic, "type": "nav_msgs/msg/Odometry", "field": field}
            if q == "theta":
                entry["transform"] = "yaw"
            tmap[key] = entry
            sigs[key] = pd.DataFrame({"t": df["t"].to_numpy(float), "value": np.nan_to_num(v)})
    write_bag(
        path,
        sigs,
        tmap,
        start_time_ns=start_time_ns,
        metadata={"carfuse.provenance": {"json": dumps_canonical(prov)}},
    )


def _long_table(estimates: Mapping[str, pd.DataFrame]) -> pd.DataFrame:
    frames = []
    some = next(iter(estimates.values()))
    if "truth_x" in some:
        frames.append(
            pd.DataFrame(
                {
                    "estimator": "truth",
                    "t": some["t"],
                    "x": some["truth_x"],
                    "y": some["truth_y"],
                    "theta": some["truth_theta"],
                }
            )
        )
    for name, df in estimates.items():
        cols = {"estimator": name, "t": df["t"], "x": df["x"], "y": df["y"], "theta": df["theta"]}
        for v in ("var_x", "var_y", "var_theta"):
            if v in df:
                cols[v] = df[v]
        frames.append(pd.DataFrame(cols))
    out = pd.concat(frames, ignore_index=True)
    out["estimator"] = out["estimator"].astype(str)
    return out


def _write_parquet(df: pd.DataFrame, path) -> None:
    with atomic_path(path) as tmp:
        df.to_parquet(tmp, index=False, compression="zstd")


def run_fusion(
    bag: str | os.PathLike,
    noise_paths: Mapping[str, str | os.PathLike],
    params: Mapping[str, Any],
    outputs: Mapping[str, str | os.PathLike],
    vehicle_path: str | os.PathLike | None = None,
    log: str | os.PathLike | None = None,
) -> dict[str, Any]:
    """Run every estimator on the evaluation log and write the artifacts.

    Parameters
    ----------
    bag : path-like
        The evaluation log (``logs.evaluation``).
    noise_paths : mapping
        Sensor name → noise-stage artifact.
    params : mapping
        ``fusion`` (the config section), ``vehicle``, ``topic_map``, ``start_time_ns``.
    outputs : mapping
        ``estimates`` (.parquet), ``bag`` (.mcap), ``observability`` (.json), ``nees``
        (.parquet), ``metrics`` (.json).
    vehicle_path : path-like, optional
        Identified vehicle parameters (``vehicle_id/params.json``) to use instead of the
        config's.
    """
    from carfuse.fusion.estimators import run_estimators

    with stage_logging(log, "fusion") as logger:
        fcfg = params["fusion"]
        signals = read_evaluation_log(bag, params["topic_map"])
        vehicle = load_vehicle(params, vehicle_path)
        noise = _noise_model(params, noise_paths, signals)
        est, metrics, reports = run_estimators(signals, vehicle, noise, fcfg["estimators_config"])
        inputs = [bag, *noise_paths.values()] + ([vehicle_path] if vehicle_path else [])
        prov = provenance("fusion", inputs, params)
        _write_parquet(_long_table(est), outputs["estimates"])
        _estimates_bag(outputs["bag"], est, int(params["start_time_ns"]), prov)
        obs = reports.get("observability") or {}
        write_json_artifact(outputs["observability"], "observability", obs, prov)
        rows = []
        t = next(iter(est.values()))["t"].to_numpy(float)
        for name, s in reports.get("series", {}).items():
            row = {"estimator": name, "t": t}
            for key in ("nees", "nees_dof", "nis", "nis_dof"):
                row[key] = np.asarray(s[key], float) if key in s else np.full(t.size, np.nan)
            row["dof"] = row["nees_dof"]  # contract name (docs/contracts.md): the NEES dof
            rows.append(pd.DataFrame(row))
        nees = (
            pd.concat(rows, ignore_index=True) if rows else pd.DataFrame(columns=["estimator", "t"])
        )
        _write_parquet(nees, outputs["nees"])
        write_metrics(outputs["metrics"], metrics, prov, stage="fusion")
        for name in est:
            k = f"fusion.{name}.pos_err_x_max_m"
            if k in metrics:
                logger.info(
                    "%-14s max |err| x %.4f m, y %.4f m, heading %.4f rad",
                    name,
                    metrics[k],
                    metrics[f"fusion.{name}.pos_err_y_max_m"],
                    metrics.get(f"fusion.{name}.heading_err_max_rad", float("nan")),
                )
        return metrics


def run_fusion_mc_shard(
    bag: str | os.PathLike,
    noise_paths: Mapping[str, str | os.PathLike],
    params: Mapping[str, Any],
    shard: int,
    level: int,
    out_json: str | os.PathLike,
    out_errors: str | os.PathLike,
    vehicle_path: str | os.PathLike | None = None,
    log: str | os.PathLike | None = None,
) -> None:
    """Run the Monte-Carlo seeds of shard ``shard`` (``mc.runs_per_shard`` seeds each).

    ``params`` holds ``fusion`` (with ``mc``: ``n_runs``, ``runs_per_shard``,
    ``base_seed``, ``noise_scales``, ``estimators``), ``sensors`` (the simulator's
    sensor section, to redraw the noise), ``vehicle``, ``topic_map``. ``level`` indexes
    ``mc.noise_scales``: every sensor-noise standard deviation is multiplied by that
    factor while the filters keep the nominal noise model (a robustness grid).
    """
    from carfuse.fusion.montecarlo import run_mc_shard

    with stage_logging(log, "fusion_mc") as logger:
        mc = params["fusion"]["mc"]
        n, per = int(mc["n_runs"]), int(mc["runs_per_shard"])
        s0, s1 = shard * per, min((shard + 1) * per, n)
        if s0 >= s1:
            raise ValueError(
                f"fusion_mc: shard {shard} is empty for n_runs={n}, runs_per_shard={per}"
            )
        signals = read_evaluation_log(bag, params["topic_map"])
        if "truth_x" not in signals:
            raise ValueError(f"{bag}: Monte-Carlo needs a simulated log with truth_* signals")
        vehicle = load_vehicle(params, vehicle_path)
        noise = _noise_model(params, noise_paths, signals)
        sensors = _scaled_sensors(params["sensors"], float(mc["noise_scales"][level]))
        ecfg = dict(params["fusion"]["estimators_config"])
        if mc.get("estimators"):
            ecfg["estimators"] = list(mc["estimators"])  # e.g. without the (slow) UKF
        res = run_mc_shard(
            signals,
            vehicle,
            noise,
            ecfg,
            sensors,
            s0,
            s1,
            int(mc["base_seed"]),
            keep_errors=True,
        )
        errors = res.pop("errors")
        inputs = [bag, *noise_paths.values()] + ([vehicle_path] if vehicle_path else [])
        prov = provenance("fusion_mc", inputs, params, seed=int(mc["base_seed"]))
        _write_parquet(errors, out_errors)
        write_json_artifact(out_json, "mc_shard", res, prov)
        logger.info("level %d, shard %d: seeds [%d, %d) done", level, shard, s0, s1)


def _scaled_sensors(sensors: Mapping, k: float) -> dict:
    """The sensor section with every noise standard deviation multiplied by ``k``."""
    s = json.loads(json.dumps(sensors))
    if k == 1.0:
        return s
    s["accelerometer"]["white_std"] *= k
    s["accelerometer"]["bias_rw_density"] *= k
    s["tachometer"]["k2"] *= k * k
    s["compass"]["stationary_std"] *= k
    return s


def run_fusion_mc_merge(
    shard_jsons: Sequence[str | os.PathLike],
    shard_errors: Sequence[str | os.PathLike],
    params: Mapping[str, Any],
    level: int,
    out_table: str | os.PathLike,
    out_envelopes: str | os.PathLike,
    out_metrics: str | os.PathLike,
    log: str | os.PathLike | None = None,
    single_metrics: str | os.PathLike | None = None,
    out_consistency: str | os.PathLike | None = None,
) -> dict[str, Any]:
    """Merge the Monte-Carlo shards of one noise level into table, envelopes and metrics.

    Level 0 (the nominal noise) writes ``fusion.mc.*``; level k > 0 writes
    ``fusion.level<k>.mc.*``. With ``single_metrics`` (the headline run's metrics
    file) level 0 also writes where the headline run falls in the distribution
    (``*_headline_quantile``); ``out_consistency`` receives the per-instant ANEES/ANIS
    with their bands (:func:`carfuse.fusion.montecarlo.consistency_series`).
    """
    from carfuse.fusion.montecarlo import (
        aggregate_mc,
        consistency_series,
        headline_quantiles,
        mc_envelopes,
    )

    with stage_logging(log, "fusion_mc_merge") as logger:
        shards = [read_json_artifact(p, kind="mc_shard")["data"] for p in shard_jsons]
        prefix = "fusion" if level == 0 else f"fusion.level{level}"
        conf = float(params["fusion"]["estimators_config"].get("nees_confidence", 0.95))
        metrics, table = aggregate_mc(shards, prefix=prefix, confidence=conf)
        metrics[f"{prefix}.mc.noise_scale"] = float(params["fusion"]["mc"]["noise_scales"][level])
        inputs = list(shard_jsons) + list(shard_errors)
        if single_metrics is not None and level == 0:
            metrics.update(headline_quantiles(read_metrics(single_metrics), table))
            inputs.append(single_metrics)
        errors = pd.concat([pd.read_parquet(p) for p in shard_errors], ignore_index=True)
        env = mc_envelopes(errors)
        prov = provenance("fusion_mc", inputs, params)
        _write_parquet(table, out_table)
        _write_parquet(env, out_envelopes)
        if out_consistency is not None:
            _write_parquet(consistency_series(shards, conf), out_consistency)
        write_metrics(out_metrics, metrics, prov, stage="fusion")
        logger.info("merged %d shards, %d runs", len(shards), int(metrics[f"{prefix}.mc.n_runs"]))
        return metrics


def merged_fusion_metrics(paths: Sequence[str | os.PathLike]) -> dict:
    """Union of fusion metric fragments (single run + Monte-Carlo)."""
    out: dict = {}
    for p in paths:
        out.update(read_metrics(p))
    return out
