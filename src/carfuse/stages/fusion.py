"""Stage ``fusion``: the estimators of the paper (and beyond) on the evaluation log.

Evaluation runs. ``logs.evaluation`` is one bag (one run, named after the file's
stem: the default ``results/simulate/paper.mcap`` is the run ``paper``) or a mapping
run name → bag (``null`` drops a run); :func:`evaluation_runs` resolves it. Each run
(:func:`run_fusion`) writes, under ``results/fusion/<run>/``:

* ``estimates.parquet``: long table ``estimator, t, x, y, theta`` (``truth`` included);
* ``estimates.mcap``: a ROS 2 bag with one ``nav_msgs/msg/Odometry`` topic per
  estimator (``/estimates/<estimator>``) next to ``/ground_truth/odom`` (Foxglove);
  the filters' messages carry their pose covariance (x, y, yaw of ``pose.covariance``);
* ``<estimator>.tum`` and ``truth.tum``: TUM trajectories (``evo_ape tum truth.tum
  kf_full.tum --align``), absolute stamps of the log;
* ``observability.json`` (kind ``observability``): rank (51)–(53) along the run,
  singular values, null space, time dependence, compared with the paper's claim;
* ``nees.parquet``: ``estimator, t, nees, nees_dof, nis, nis_dof``;
* the metrics fragment ``fusion.<run>.*``: per estimator the errors of
  :func:`carfuse.fusion.estimators.run_estimators` and the trajectory scores of
  :func:`carfuse.fusion.scoring.score_run` (2-D error, ATE, RPE, single-source
  baselines, fused/single floors).

The first run is the *primary* one: the Monte-Carlo campaign redraws its noise, and
the figures read its artifacts (copied to ``results/fusion/`` by the rule
``fusion_primary``).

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
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from carfuse.artifacts import atomic_path, provenance, read_json_artifact, write_json_artifact
from carfuse.fusion.errors import FusionConfigError
from carfuse.logs.errors import LogError
from carfuse.metrics import read_metrics, write_metrics
from carfuse.stages.common import stage_logging
from carfuse.stages.registry import NOISE_SENSORS  # the sensors the filters need, declared once

__all__ = [
    "NOISE_SENSORS",
    "RESERVED_RUN_NAMES",
    "evaluation_runs",
    "parquet_source",
    "report_context",
    "floors_table",
    "run_fusion_floors",
    "load_noise_dicts",
    "load_vehicle",
    "read_evaluation_log",
    "run_fusion",
    "run_fusion_mc_shard",
    "run_fusion_mc_merge",
]

#: Fewest usable samples per sensor signal the fusion accepts: the observability
#: recursion needs N >= 3 and the cubic-spline navigation 4; 10 (0.5 s at the paper's
#: T) is the least that is a run rather than a few readings.
MIN_SAMPLES = 10

#: Sensors whose noise model the filters use when an artifact is given (their error
#: states join the assembled model, :mod:`carfuse.fusion.error_model`).
OPTIONAL_NOISE_SENSORS = ("gyro_z",)


#: Second parts of ``fusion.*`` metric keys that are not runs.
RESERVED_RUN_NAMES = ("mc", "checks", "observability", "floors", "metrics")
_RUN_NAME = re.compile(r"^[a-z][a-z0-9_]*$")


def evaluation_runs(logs: Mapping[str, Any]) -> dict[str, str]:
    """Run name → bag of the config's ``logs.evaluation`` (see the module docstring).

    Raises
    ------
    ConfigError
        A run name that is not a metric-key part (``[a-z][a-z0-9_]*``), is reserved
        (:data:`RESERVED_RUN_NAMES`, ``level<k>``) or an estimator's name.

    Examples
    --------
    >>> evaluation_runs({"evaluation": "results/simulate/paper.mcap"})
    {'paper': 'results/simulate/paper.mcap'}
    >>> evaluation_runs({"evaluation": {"ds1": "a/ds1.mcap", "old": None}})
    {'ds1': 'a/ds1.mcap'}
    >>> evaluation_runs({"evaluation": None})
    {}
    """
    from carfuse.config import ConfigError
    from carfuse.fusion.names import ESTIMATORS  # not .estimators: the parse needs no numba

    ev = logs.get("evaluation")
    if not ev:
        return {}
    if isinstance(ev, str):
        base = Path(ev.rstrip("/")).name  # a bag file or a folder of split bags
        base = base[: -len(".mcap")] if base.endswith(".mcap") else base
        name = re.sub(r"[^a-z0-9_]", "_", base.lower())
        runs = {name if _RUN_NAME.match(name) else f"run_{name}": ev}
    elif isinstance(ev, Mapping):
        runs = {str(k): str(v) for k, v in ev.items() if v}
    else:
        raise ConfigError(
            f"config: key 'logs.evaluation': expected a bag path or a mapping run -> bag, "
            f"got {type(ev).__name__}"
        )
    for name in runs:
        bad = (
            not _RUN_NAME.match(name)
            or name in RESERVED_RUN_NAMES
            or name in ESTIMATORS
            or re.fullmatch(r"level\d+", name)
        )
        if bad:
            raise ConfigError(
                f"config: key 'logs.evaluation.{name}': a run name must match "
                f"[a-z][a-z0-9_]* and not be one of {list(RESERVED_RUN_NAMES)}, "
                f"level<k> or an estimator {list(ESTIMATORS)}"
            )
    return runs


def _fmt_model(d: Mapping[str, Any]) -> str:
    keys = ", ".join(
        f"{k} = {v:g}" for k, v in d.items() if k != "model" and isinstance(v, float | int)
    )
    return f"{d.get('model', '?')} ({keys})" if keys else str(d.get("model", "?"))


def report_context(config: Mapping[str, Any]) -> dict[str, Any]:
    """What the report's captions say the results were made from (issue 13 item 8).

    Returns
    -------
    dict
        ``simulated`` (bool: the primary evaluation run is the simulated ``paper``
        scenario), ``run`` and ``bag`` (the primary run), ``runs`` (all, as text),
        ``source`` (one sentence naming the log: the scenario with its duration,
        sample time and seed, or the recorded bag with its description and reference
        topic), ``noise`` (one sentence: where the filters' noise models come from,
        the still log and the declared fallback models).

    Examples
    --------
    >>> cfg = {"logs": {"evaluation": "x/ds4.mcap", "stationary": None},
    ...        "simulate": {"scenarios": []}, "noise": {"fallback": {}}, "topic_map": {}}
    >>> ctx = report_context(cfg)
    >>> ctx["simulated"], ctx["source"]
    (False, 'Recorded log ``x/ds4.mcap`` (evaluation run ``ds4``).')
    """
    runs = evaluation_runs(config["logs"])
    run = next(iter(runs), None)
    bag = runs.get(run) if run else None
    scn = config.get("scenarios", {}).get("paper", {})
    simulated = run == "paper" and "paper" in config["simulate"]["scenarios"]
    if simulated:
        source = (
            f"Single run of the simulated ``paper`` scenario ({scn['duration_s']} s, "
            f"T = {scn['sample_time_s']} s, seed {config['seed']} + {scn.get('seed_offset', 0)})."
        )
    elif bag:
        desc = config.get("import", {}).get("csv", {}).get(Path(bag).stem, {}).get("description")
        ref = config.get("topic_map", {}).get("truth_x", {}).get("topic")
        source = f"Recorded log ``{bag}`` (evaluation run ``{run}``{': ' + desc if desc else ''})"
        source += f", scored against its reference ``{ref}``." if ref else "."
    else:
        source = "No evaluation log."
    still = config["logs"].get("stationary")
    fallback = dict(config.get("noise", {}).get("fallback") or {})
    noise = (
        f"Noise models: characterised on the still log ``{still}``"
        if still
        else "Noise models: no still log"
    )
    if fallback:
        models = "; ".join(f"{ch} {_fmt_model(m)}" for ch, m in sorted(fallback.items()))
        noise += (
            ", else the declared fallback (noise.fallback, not measured): " + models
            if still
            else "; the declared models (noise.fallback, not measured): " + models
        )
    noise += " (results/noise/<sensor>.json say which was used)."
    return {
        "simulated": bool(simulated),
        "run": run,
        "bag": bag,
        "runs": ", ".join(f"``{r}`` (``{b}``)" for r, b in runs.items()),
        "source": source,
        "noise": noise,
    }


def load_noise_dicts(paths: Mapping[str, str | os.PathLike]) -> dict[str, dict]:
    """Per-sensor noise dicts from the noise stage's artifacts (kind ``noise_model``).

    An artifact's ``sensor_error`` key (a :meth:`SensorError.to_dict`) is read by the
    fusion when present (:func:`carfuse.fusion.noise_model.sensor_error_from`), else
    the flat keys; an AR(p > 1) model is approximated by :func:`_first_order`.
    """
    out = {}
    for sensor in NOISE_SENSORS:
        if sensor not in paths:
            raise ValueError(f"fusion: no noise artifact given for sensor '{sensor}'")
    for sensor in (*NOISE_SENSORS, *OPTIONAL_NOISE_SENSORS):
        if sensor not in paths:
            continue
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
    from carfuse.model.sensor_error import ar1_k2

    d = {k: v for k, v in d.items() if k != "sensor_error"}  # the approximation replaces it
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
        "k2": ar1_k2(a, var),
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


def read_evaluation_log(
    bag: str | os.PathLike, params: Mapping, prefix: str = "fusion"
) -> tuple[dict[str, pd.DataFrame], dict[str, int]]:
    """All mapped signals present in ``bag`` under the log policy, and its repair counts.

    Headings are unwrapped (the reader wraps them). A gap is filled with NaN samples
    (:func:`carfuse.logs.mark_gaps`): the navigation marks the grid points there as
    gapped, so the filters take no measurement update across it (they predict, their
    covariance grows) instead of one built from values interpolated over the gap.

    Without a ``compass`` signal but with ``mag_x``, ``mag_y``, the compass role is the
    magnetometer's heading, hard/soft-iron calibrated on the log with the declared
    ``magnetometer.declination_rad`` (:func:`carfuse.fusion.magnetometer.compass_from_magnetometer`;
    the calibration and its residual are logged).
    """
    from carfuse.stages.common import read_stage_log

    signals, repairs = read_stage_log(bag, params, prefix=prefix, gaps_missing=True)
    if "compass" not in signals and "mag_x" in signals:
        from carfuse.fusion.magnetometer import compass_from_magnetometer

        mag = (params.get("fusion") or {}).get("magnetometer")
        decl = float((mag or {}).get("declination_rad", 0.0))
        signals, cal = compass_from_magnetometer(signals, decl)
        logging.getLogger("carfuse.fusion").info(
            "%s: compass from the magnetometer, calibration %s", bag, cal.to_dict()
        )
    for name in ("compass", "truth_theta"):
        if name in signals:
            df = signals[name].copy()
            v = df["value"].to_numpy(float, copy=True)
            ok = np.isfinite(v)
            v[ok] = np.unwrap(v[ok])
            df["value"] = v
            signals[name] = df
    sensors = ("accel_x", "accel_y", "tachometer", "potentiometer", "compass")
    missing = [s for s in sensors if s not in signals]
    if missing:
        raise LogError(
            f"{bag}: the evaluation log lacks the sensor signal(s) {missing} (topic map)"
        )
    for s in sensors:
        n = int(np.isfinite(signals[s]["value"].to_numpy(float)).sum())
        if n < MIN_SAMPLES:
            raise LogError(
                f"{bag}: signal {s!r} has {n} usable sample(s) after the log policy; "
                f"expected at least {MIN_SAMPLES} (a run to estimate a trajectory on)"
            )
    return signals, repairs


def _sample_time(signals: Mapping[str, pd.DataFrame]) -> float:
    return float(np.median(np.diff(signals["tachometer"]["t"].to_numpy(float))))


def _noise_model(params, noise_paths, signals):
    from carfuse.fusion.noise_model import NoiseModel

    dicts = load_noise_dicts(noise_paths)
    t = signals["tachometer"]["t"].to_numpy(float)
    return NoiseModel.from_sensor_dicts(
        dicts,
        _sample_time(signals),
        horizon_s=float(t[-1] - t[0]),  # composite errors: one state each over the log
        **params["fusion"].get("noise_settings", {}),
    )


#: ``pose.covariance`` (6×6 row-major over x, y, z, roll, pitch, yaw) index of each
#: pair of (x, y, θ) (REP 103 order; yaw is the 6th axis).
_POSE_COV_INDEX = {
    (i, j): 6 * a + b for i, a in enumerate((0, 1, 5)) for j, b in enumerate((0, 1, 5))
}


def _estimates_bag(
    path,
    estimates: Mapping[str, pd.DataFrame],
    start_time_ns: int,
    prov,
    covariances: Mapping[str, np.ndarray] | None = None,
) -> None:
    """Write one Odometry topic per estimator (x, y, heading) beside the truth.

    ``covariances[name]`` (shape (N, 3, 3), over x [m], y [m], θ [rad]) fills the
    x/y/yaw entries of ``pose.covariance``; an estimator without one leaves it zero.
    """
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
        t = df["t"].to_numpy(float)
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
            sigs[key] = pd.DataFrame({"t": t, "value": np.nan_to_num(v)})
        P = (covariances or {}).get(name)
        if P is not None:
            for (i, j), idx in _POSE_COV_INDEX.items():
                key = f"{name}_cov{i}{j}"
                tmap[key] = {
                    "topic": topic,
                    "type": "nav_msgs/msg/Odometry",
                    "field": f"pose.covariance[{idx}]",
                }
                sigs[key] = pd.DataFrame({"t": t, "value": np.asarray(P[:, i, j], float)})
    write_bag(
        path,
        sigs,
        tmap,
        start_time_ns=start_time_ns,
        metadata={"carfuse.provenance": {"json": dumps_canonical(prov)}},
    )


def _pose_covariances(estimates: Mapping[str, pd.DataFrame], reports: Mapping) -> dict:
    """Pose covariance (N, 3, 3) over (x, y, θ) of each estimator that has one.

    The corrected outputs are X_o − δX̂_o etc., so their error covariance is the error
    state's (δX_o, δY_o, δθ_o) block: states 0–2 of the full filter and of its RTS
    smoother. ``kf_observable`` has none (its unobservable part is integrated without
    a covariance, SPEC §8); the single-sensor navigations have none either.
    """
    from carfuse.fusion.cdkf import rts_smooth

    kf = reports.get("kf")
    n = len(next(iter(estimates.values())))
    out: dict[str, np.ndarray] = {}
    if kf is None or kf.P_filt.shape[0] != n:
        return out
    if "kf_full" in estimates:
        out["kf_full"] = kf.P_filt[:, :3, :3]
    if "rts" in estimates:
        out["rts"] = rts_smooth(kf)[1][:, :3, :3]
    return out


def _write_tums(
    paths: Sequence, estimates: Mapping[str, pd.DataFrame], t0_ns: int, run: str, bag
) -> None:
    """``<estimator>.tum`` for each path (the file stem names the estimator; ``truth``).

    A heading-only estimate is written at position 0 and a position-only one with the
    identity orientation, each said in a ``#`` comment (evo skips comments).
    """
    from carfuse.fusion.scoring import write_tum

    some = next(iter(estimates.values()))
    for p in paths:
        name = Path(p).stem
        note = [f"carfuse estimate '{name}', run '{run}', log {os.fspath(bag)}"]
        if name == "truth":
            cols = {"x": "truth_x", "y": "truth_y", "theta": "truth_theta"}
            has = "truth_x" in some
            df = pd.DataFrame({"t": some["t"], **{q: some[c] for q, c in cols.items() if has}})
            if not has:
                df = df.iloc[:0].assign(x=0.0, y=0.0, theta=0.0)
                note.append("this log has no reference (truth_*): no rows")
        elif name not in estimates:
            raise FusionConfigError(
                f"fusion: output {p} names estimator {name!r}, which did not run "
                f"(fusion.estimators_config.estimators: {list(estimates)})"
            )
        else:
            df = estimates[name].copy()
        if len(df) and not np.isfinite(df["theta"].to_numpy(float)).any():
            df["theta"] = 0.0
            note.append("orientation not estimated: identity quaternion")
        if len(df) and not np.isfinite(df["x"].to_numpy(float)).any():
            df["x"], df["y"] = 0.0, 0.0
            note.append("position not estimated: x = y = 0")
        stamps = int(t0_ns) * 1e-9 + df["t"].to_numpy(float)  # [s] (float64: ~0.2 µs)
        write_tum(p, stamps, df["x"], df["y"], df["theta"], "\n".join(note))


def _log_t0_ns(signals: Mapping[str, pd.DataFrame], default: int) -> int:
    """Absolute time [ns] of the log's t = 0 (reader attribute ``t0_ns``), else ``default``."""
    for df in signals.values():
        t0 = df.attrs.get("t0_ns")
        if t0 is not None:
            return int(t0)
    return int(default)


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
        for v in ("var_x", "var_y", "var_theta", "gap"):
            if v in df:
                cols[v] = df[v]
        frames.append(pd.DataFrame(cols))
    out = pd.concat(frames, ignore_index=True)
    out["estimator"] = out["estimator"].astype(str)
    if "gap" in out:  # inside a log gap: a prediction, no update (the truth has none)
        out["gap"] = out["gap"].astype("boolean").fillna(False).astype(bool)
    return out


#: Parquet schema-metadata key naming the run and log a table was made from.
SOURCE_METADATA_KEY = b"carfuse.source"


def _write_parquet(df: pd.DataFrame, path, source: Mapping[str, str] | None = None) -> None:
    """Write ``df`` atomically; ``source`` (run, log) goes into the schema metadata."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(df, preserve_index=False)
    if source:
        meta = dict(table.schema.metadata or {})
        meta[SOURCE_METADATA_KEY] = json.dumps(dict(source), sort_keys=True).encode()
        table = table.replace_schema_metadata(meta)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd")


def parquet_source(path: str | os.PathLike) -> dict[str, str]:
    """The ``run``/``log`` a fusion table was made from (empty when not recorded).

    Examples
    --------
    >>> import tempfile
    >>> p = os.path.join(tempfile.mkdtemp(), "e.parquet")
    >>> _write_parquet(pd.DataFrame({"t": [0.0]}), p, {"run": "ds4", "log": "ds4.mcap"})
    >>> parquet_source(p)
    {'log': 'ds4.mcap', 'run': 'ds4'}
    """
    import pyarrow.parquet as pq

    meta = pq.read_schema(path).metadata or {}
    raw = meta.get(SOURCE_METADATA_KEY)
    return json.loads(raw) if raw else {}


def run_fusion(
    bag: str | os.PathLike,
    noise_paths: Mapping[str, str | os.PathLike],
    params: Mapping[str, Any],
    outputs: Mapping[str, Any],
    vehicle_path: str | os.PathLike | None = None,
    log: str | os.PathLike | None = None,
    run: str = "paper",
    mc_shards: Sequence[str | os.PathLike] = (),
) -> dict[str, Any]:
    """Run every estimator on one evaluation run and write its artifacts.

    Parameters
    ----------
    bag : path-like
        The run's log (``logs.evaluation[run]``).
    noise_paths : mapping
        Sensor name → noise-stage artifact.
    params : mapping
        ``fusion`` (the config section), ``vehicle``, ``topic_map``, ``start_time_ns``.
    outputs : mapping
        ``estimates`` (.parquet), ``bag`` (.mcap), ``observability`` (.json), ``nees``
        (.parquet), ``metrics`` (.json); optional ``tum``: list of ``<estimator>.tum``
        paths (and ``truth.tum``).
    vehicle_path : path-like, optional
        Identified vehicle parameters (``vehicle_id/params.json``) to use instead of the
        config's.
    log : path-like, optional
    run : str
        Run name: the metrics are ``fusion.<run>.*``.
    mc_shards : sequence of path-like
        The nominal Monte-Carlo shards of this (primary, simulated) run: when given, the
        headline is the campaign's most central draw (``fusion.mc.headline: typical``,
        :mod:`carfuse.fusion.headline`), not the log's own.
    """
    from carfuse.fusion.estimators import run_estimators
    from carfuse.fusion.scoring import score_run

    with stage_logging(log, "fusion") as logger:
        fcfg = params["fusion"]
        prefix = f"fusion.{run}"
        signals, repairs = read_evaluation_log(bag, params, prefix)
        vehicle = load_vehicle(params, vehicle_path)
        noise = _noise_model(params, noise_paths, signals)
        headline, table = {}, None
        if mc_shards:
            signals, headline, table = _typical_draw(signals, mc_shards, params, prefix)
            logger.info("headline: Monte-Carlo run %d (centrality %.3f)", *headline.values())
        ecfg = {**fcfg["estimators_config"], "metric_prefix": prefix}
        est, metrics, reports = run_estimators(signals, vehicle, noise, ecfg)
        metrics.update(score_run(est, signals, vehicle.r, prefix))
        metrics.update(repairs)
        metrics.update(headline)
        if table is not None:  # where the headline falls in its campaign (here, not in the
            # merge, so that the merge need not wait for this run: issue 18)
            metrics.update(_headline_quantiles(metrics, table, fcfg["mc"], prefix))
        inputs = [bag, *noise_paths.values(), *mc_shards]
        inputs += [vehicle_path] if vehicle_path else []
        prov = provenance("fusion", inputs, {**params, "run": run})
        t0_ns = _log_t0_ns(signals, int(params["start_time_ns"]))
        source = {"run": run, "log": os.fspath(bag)}
        _write_parquet(_long_table(est), outputs["estimates"], source)
        _estimates_bag(outputs["bag"], est, t0_ns, prov, _pose_covariances(est, reports))
        _write_tums(outputs.get("tum") or [], est, t0_ns, run, bag)
        obs = reports.get("observability") or {}
        write_json_artifact(outputs["observability"], "observability", obs, prov)
        _write_parquet(_nees_table(est, reports), outputs["nees"], source)
        write_metrics(outputs["metrics"], metrics, prov, stage="fusion")
        _log_scores(logger, metrics, prefix, est)
        return metrics


def headline_columns() -> list[str]:
    """The Monte-Carlo columns (``<estimator>.<metric>``) of the reproduction table's
    §9 numbers: those the headline run must be typical in (one list, the table's)."""
    from carfuse.plots.tables import PAPER_NUMBERS, has_mc

    cols = [".".join(n.metric.split(".")[2:]) for n in PAPER_NUMBERS if has_mc(n.metric)]
    return list(dict.fromkeys(cols))


def nominal_level(mc: Mapping[str, Any]) -> int:
    """Index of the nominal noise (scale 1.0) in ``fusion.mc.noise_scales``.

    Raises
    ------
    FusionConfigError
        When the grid has no 1.0: the headline must be a draw of the nominal noise.
    """
    scales = [float(k) for k in mc["noise_scales"]]
    if 1.0 not in scales:
        raise FusionConfigError(
            "config: fusion.mc.headline 'typical' needs 1.0 in fusion.mc.noise_scales, "
            f"got {scales}"
        )
    return scales.index(1.0)


def _headline_quantiles(metrics, table: pd.DataFrame, mc, prefix: str) -> dict[str, float]:
    """``<level prefix>.mc.*_headline_quantile`` of the headline run's ``metrics`` in the
    nominal level's per-seed ``table`` (:func:`carfuse.fusion.montecarlo.headline_quantiles`;
    the level's prefix as the merge names it: ``fusion`` for level 0)."""
    from carfuse.fusion.montecarlo import headline_quantiles

    level = nominal_level(mc)
    mc_prefix = "fusion" if level == 0 else f"fusion.level{level}"
    return headline_quantiles(metrics, table, prefix=mc_prefix, single_prefix=prefix)


def _typical_draw(signals, mc_shards, params, prefix: str) -> tuple[dict, dict, pd.DataFrame]:
    """The primary run's log redrawn with the seed of the campaign's most central run, the
    headline metrics and the campaign's per-seed table (one row per run)."""
    from carfuse.fusion.headline import typical_run
    from carfuse.fusion.montecarlo import redraw_sensors, seed_for, shard_table

    rows = [shard_table(read_json_artifact(p, kind="mc_shard")["data"]) for p in mc_shards]
    table = pd.concat(rows, ignore_index=True)
    index, centrality = typical_run(table, headline_columns())
    mc = params["fusion"]["mc"]
    drawn = redraw_sensors(signals, params["sensors"], seed_for(int(mc["base_seed"]), index))
    return (
        drawn,
        {
            f"{prefix}.headline.mc_index": index,
            f"{prefix}.headline.centrality": centrality,
        },
        table,
    )


def _nees_table(est: Mapping[str, pd.DataFrame], reports: Mapping) -> pd.DataFrame:
    rows = []
    t = next(iter(est.values()))["t"].to_numpy(float)
    for name, s in reports.get("series", {}).items():
        row = {"estimator": name, "t": t}
        for key in ("nees", "nees_dof", "nis", "nis_dof"):
            row[key] = np.asarray(s[key], float) if key in s else np.full(t.size, np.nan)
        row["dof"] = row["nees_dof"]  # contract name (docs/contracts.md): the NEES dof
        rows.append(pd.DataFrame(row))
    return pd.concat(rows, ignore_index=True) if rows else pd.DataFrame(columns=["estimator", "t"])


def _log_scores(logger, metrics: Mapping, prefix: str, est) -> None:
    nan = float("nan")
    for name in est:
        k = f"{prefix}.{name}"
        if f"{k}.pos_err_2d_rms_m" in metrics or f"{k}.heading_err_rms_rad" in metrics:
            logger.info(
                "%-14s 2-D RMS %.4f m, ATE %.4f m, RPE(10 m) %.4f m, heading RMS %.4f rad",
                name,
                metrics.get(f"{k}.pos_err_2d_rms_m", nan),
                metrics.get(f"{k}.ate_rmse_m", nan),
                metrics.get(f"{k}.rpe_10m_trans_rmse_m", nan),
                metrics.get(f"{k}.heading_err_rms_rad", nan),
            )
    for what in ("heading", "pos_2d"):
        if f"{prefix}.floors.{what}_ratio" in metrics:
            logger.info(
                "floor %s: best fused %s / best single %s = %.3f",
                what,
                metrics[f"{prefix}.floors.{what}_best_fused"],
                metrics[f"{prefix}.floors.{what}_best_single"],
                metrics[f"{prefix}.floors.{what}_ratio"],
            )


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
        signals, _ = read_evaluation_log(bag, params)  # repairs: in the single run's metrics
        if "truth_x" not in signals:
            raise LogError(f"{bag}: Monte-Carlo needs a simulated log with truth_* signals")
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
        errors.save(out_errors)
        res["errors"] = errors.index()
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
    single_run: str = "paper",
) -> dict[str, Any]:
    """Merge the Monte-Carlo shards of one noise level into table, envelopes and metrics.

    Level 0 (the nominal noise) writes ``fusion.mc.*``; level k > 0 writes
    ``fusion.level<k>.mc.*``. With ``single_metrics`` (the headline run's metrics
    file, of the evaluation run ``single_run``) level 0 also writes where the headline
    run falls in the distribution
    (``*_headline_quantile``); ``out_consistency`` receives the per-instant ANEES/ANIS
    with their bands (:func:`carfuse.fusion.montecarlo.consistency_series`).
    """
    from carfuse.fusion.montecarlo import (
        ErrorArrays,
        aggregate_mc,
        consistency_series,
        headline_quantiles,
        mc_envelopes,
        shard_table,
    )

    with stage_logging(log, "fusion_mc_merge") as logger:
        shards, err = [], []
        for p, pe in zip(shard_jsons, shard_errors, strict=True):
            sh = read_json_artifact(p, kind="mc_shard")["data"]
            sh["rows"] = shard_table(sh)  # each shard's rows become a table as it is read
            if "errors" not in sh:
                raise LogError(f"{p}: a Monte-Carlo shard without its error index")
            err.append(ErrorArrays.load(pe, sh.pop("errors")))  # memory-mapped
            shards.append(sh)
        prefix = "fusion" if level == 0 else f"fusion.level{level}"
        conf = float(params["fusion"]["estimators_config"].get("nees_confidence", 0.95))
        metrics, table = aggregate_mc(shards, prefix=prefix, confidence=conf)
        metrics[f"{prefix}.mc.noise_scale"] = float(params["fusion"]["mc"]["noise_scales"][level])
        inputs = list(shard_jsons) + list(shard_errors)
        if single_metrics is not None and level == 0:
            single = read_metrics(single_metrics)
            metrics.update(headline_quantiles(single, table, single_prefix=f"fusion.{single_run}"))
            inputs.append(single_metrics)
        env = mc_envelopes(err)
        prov = provenance("fusion_mc", inputs, params)
        _write_parquet(table, out_table)
        _write_parquet(env, out_envelopes)
        if out_consistency is not None:
            _write_parquet(consistency_series(shards, conf), out_consistency)
        write_metrics(out_metrics, metrics, prov, stage="fusion")
        logger.info("merged %d shards, %d runs", len(shards), int(metrics[f"{prefix}.mc.n_runs"]))
        return metrics


#: Columns of the floors table: (what, metric part) for heading and 2-D position.
_FLOOR_WHATS = (("heading", "heading RMS [rad]"), ("pos_2d", "2-D position RMS [m]"))


def floors_table(metrics: Mapping[str, Any], runs: Mapping[str, str]) -> pd.DataFrame:
    """Per run: best fused and best single-source estimate, their RMS and the ratio.

    One row per run and quantity (heading RMS [rad], 2-D position RMS [m]), from the
    ``fusion.<run>.floors.*`` metrics of :func:`carfuse.fusion.scoring.floor_ratios`;
    ``meets_floor`` is ``yes`` when the ratio is ≤ 1 (the fused estimate is not worse
    than the best single source), a run without the metrics says ``missing``;
    ``noise_models`` names the filters' noise models (``noise.<sensor>.model`` of the
    metrics, when given, marked when the declared fallback was used).

    Examples
    --------
    >>> k = "fusion.ds1.floors.heading"
    >>> m = {f"{k}_ratio": 0.5, f"{k}_best_fused": "rts", f"{k}_best_fused_rms": 0.1,
    ...      f"{k}_best_single": "compass", f"{k}_best_single_rms": 0.2}
    >>> df = floors_table(m, {"ds1": "ds1.mcap"})
    >>> df[["run", "quantity", "ratio", "meets_floor"]].values.tolist()
    [['ds1', 'heading RMS [rad]', 0.5, 'yes'], ['ds1', '2-D position RMS [m]', nan, 'missing']]
    """
    rows = []
    noise = _noise_models_text(metrics)
    for run, bag in runs.items():
        for what, label in _FLOOR_WHATS:
            k = f"fusion.{run}.floors.{what}"
            ratio = metrics.get(f"{k}_ratio")
            rows.append(
                {
                    "run": run,
                    "log": os.fspath(bag),
                    "quantity": label,
                    "best_fused": metrics.get(f"{k}_best_fused"),
                    "best_fused_rms": metrics.get(f"{k}_best_fused_rms"),
                    "best_single": metrics.get(f"{k}_best_single"),
                    "best_single_rms": metrics.get(f"{k}_best_single_rms"),
                    "ratio": ratio,
                    "meets_floor": "missing"
                    if ratio is None
                    else ("yes" if ratio <= 1.0 else "no"),
                    "noise_models": noise,
                }
            )
    return pd.DataFrame(rows)


def _noise_models_text(metrics: Mapping[str, Any]) -> str:
    """The noise models the filters used, from the noise stage's metrics (``noise.*``)."""
    chans = sorted(
        {k.split(".")[1] for k in metrics if k.startswith("noise.") and k.endswith(".model")}
    )
    return ", ".join(
        f"{ch} {metrics[f'noise.{ch}.model']}"
        + (" (declared fallback)" if metrics.get(f"noise.{ch}.from_fallback") else "")
        for ch in chans
    )


def run_fusion_floors(
    metric_paths: Sequence[str | os.PathLike],
    runs: Mapping[str, str],
    outputs: Sequence[str | os.PathLike],
    log: str | os.PathLike | None = None,
) -> pd.DataFrame:
    """Write :func:`floors_table` of the metric fragments (``.csv``/``.md``/``.html``).

    ``metric_paths``: the runs' fragments and, to name the noise models, the noise
    stage's ``metrics.json``.
    """
    from carfuse.plots.tables import write_table

    with stage_logging(log, "fusion_floors") as logger:
        df = floors_table(merged_fusion_metrics(metric_paths), runs)
        prov = provenance("fusion", list(metric_paths), {"runs": dict(runs)})
        title = "Fused estimate against the best single source, per evaluation run"
        write_table(df, list(outputs), title, prov)
        for r in df.itertuples():
            logger.info("%s %s: ratio %s (%s)", r.run, r.quantity, r.ratio, r.meets_floor)
        return df


def merged_fusion_metrics(paths: Sequence[str | os.PathLike]) -> dict:
    """Union of fusion metric fragments (single run + Monte-Carlo)."""
    out: dict = {}
    for p in paths:
        out.update(read_metrics(p))
    return out
