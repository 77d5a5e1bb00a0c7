"""The pipeline's library on real recorded logs: F1TENTH (CSV, imported) and a Husky bag.

Run: ``OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_realdata.py``
(reads ../shared/data beside the repo; writes nothing outside a temporary folder).
``--floors-only [--workdir DIR]``: only the real-log floors (below), reusing DIR's
results if it holds an earlier run of the profile (Snakemake redoes what changed).

Real-log floors (issue 13 item 6): the F1TENTH profile through Snakemake, exactly the
README's command (in a scratch working directory), then per run the table
``results/tables/fusion_floors.csv``: best fused estimate / best single source
(gyro-integrated yaw, IMU yaw, speed + gyro and speed + steering dead reckoning,
accelerometer) in heading RMS and 2-D position RMS, and every estimator's 2-D RMS,
ATE and RPE per 10 m.

Prints, for the F1TENTH FrictionMaps runs (config/f1tenth.yaml): the import (rows,
rates, repairs), the still segments, noise characterisation of the longest one, the
drive-motor identification on DS5, the steering command's effective gain against the
particle-filter pose, and the estimators of carfuse.fusion on every run (raw command
and command with the gain calibrated on another run); for the Husky bag
(config/husky.yaml): the heading paths (odometry yaw rate, gyro) against the IMU
orientation and odometry dead reckoning against GPS.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml
from snakemake.utils import update_config

from carfuse.logs import (
    clean_signals,
    find_still_segments,
    import_csv_log,
    read_signals,
    resample_signals,
    table_to_signals,
)

REPO = Path(__file__).resolve().parents[1]
# ../shared/data beside the checkout (or two levels up from a git worktree wt/<name>)
DATA = next(
    (
        p
        for p in (REPO.parent / "shared" / "data", REPO.parents[1] / "shared" / "data")
        if p.is_dir()
    ),
    REPO.parent / "shared" / "data",
)
NAV = ["accel_x", "accel_y", "tachometer", "potentiometer", "compass"]
TRUTH = ["truth_x", "truth_y", "truth_theta"]


def profile(name: str) -> dict:
    cfg = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    update_config(cfg, yaml.safe_load((REPO / "config" / f"{name}.yaml").read_text()))
    return cfg


def wrap(a):
    return np.angle(np.exp(1j * np.asarray(a)))


def steering_gain(sig: dict, vehicle: dict, dt: float = 0.05) -> float:
    """k in  theta_dot(pose) = k * v * sin(delta_cmd) / (a + b), least squares.

    1 would mean the command is the actual front-left wheel angle of (3).
    """
    tab = resample_signals(
        sig,
        dt,
        names=["tachometer", "potentiometer", "truth_theta"],
        angles=["truth_theta"],
        max_gap_s=0.5,
    ).dropna()
    th = np.unwrap(tab["truth_theta"].to_numpy())
    rate = np.gradient(th, tab["t"].to_numpy())
    x = (
        vehicle["r"]
        * tab["tachometer"].to_numpy()
        * np.sin(tab["potentiometer"].to_numpy())
        / (vehicle["a"] + vehicle["b"])
    )
    return float(np.dot(x, rate) / np.dot(x, x))


def f1tenth(tmp: Path) -> None:
    cfg = profile("f1tenth")
    cfg["data_dir"] = str(DATA / "f1tenth-frictionmaps")
    print("== F1TENTH (config/f1tenth.yaml)")
    bags = {}
    for name, spec in cfg["import"]["csv"].items():
        t0 = time.perf_counter()
        res = import_csv_log(
            spec,
            cfg["topic_map"],
            tmp / f"{name}.mcap",
            name=name,
            data_dir=cfg["data_dir"],
            vehicle=cfg["vehicle"],
            policy=cfg.get("log_policy"),
        )
        bags[name] = tmp / f"{name}.mcap"
        rates = {k: round(v["median_rate_hz"], 1) for k, v in res.files.items()}
        rep = {k: v for k, v in res.repairs.items() if v}
        print(
            f"import {name}: {res.duration_s:.1f} s, {time.perf_counter() - t0:.2f} s wall, "
            f"rates {rates} Hz, repairs {rep}, aligned {res.aligned}"
        )
    print("-- still segments (|tachometer| <= 0.01 rad/s, >= 1 s)")
    for name in ("ds1", "ds2", "ds3", "ds4", "ds5"):
        s = read_signals(bags[name], cfg["topic_map"], ["tachometer"])
        segs = find_still_segments(s["tachometer"], 0.01, 1.0)
        print(
            f"{name}: "
            + (", ".join(f"{a:.1f}-{b:.1f} s ({b - a:.1f} s)" for a, b in segs[:3]) or "none")
        )
    print("-- noise characterisation on ds2_still")
    from carfuse.noise import characterise_signals

    s, rep = clean_signals(read_signals(bags["ds2_still"], cfg["topic_map"]))
    dt = float(np.median(np.diff(s["accel_x"]["t"])))
    sig = table_to_signals(
        resample_signals(
            s, dt, names=["accel_x", "accel_y", "tachometer", "compass"], angles=["compass"]
        )
    )
    print(f"ds2_still: {len(sig['accel_x'])} samples at T = {dt:.4f} s, repairs {rep}")
    for ch in ("accel_x", "accel_y", "tachometer", "compass"):
        try:
            r = characterise_signals(sig, [ch], source="ds2_still")[0][ch]
            print(
                f"  {ch}: model {r['model']}, a = {r['a']:.3f}, k2 = {r['k2']:.3g}, "
                f"bias {r['dc_bias']:.3f}"
            )
        except ValueError as exc:
            print(f"  {ch}: {type(exc).__name__}: {str(exc)[:160]}")
    print("-- drive motor identification on ds5 (first_order (10), longest gap-free segment)")
    from carfuse.ident.motor import fit_motor, motor_metrics

    s, _ = clean_signals(
        read_signals(bags["ds5"], cfg["topic_map"], ["drive_voltage", "drive_current"])
    )
    dtm = float(np.median(np.diff(s["drive_voltage"]["t"])))
    tab = resample_signals(s, dtm, max_gap_s=0.2)
    ok = tab.notna().all(axis=1).to_numpy()
    edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(int), [0]])))
    a, b = max(zip(edges[::2], edges[1::2], strict=True), key=lambda r: r[1] - r[0])
    v, c = tab["drive_voltage"].to_numpy()[a:b], tab["drive_current"].to_numpy()[a:b]
    fit = fit_motor(v, c, dtm, motor="drive", source="ds5", structure="first_order")
    m = motor_metrics(fit)
    print(f"segment {b - a} samples at {dtm:.4f} s; corr(V, I) = {np.corrcoef(v, c)[0, 1]:.3f}")
    print({k.split(".")[-1]: round(x, 4) for k, x in m.items()})
    print("-- steering command vs the pose's yaw rate: theta_dot = k v sin(delta_cmd)/(a+b)")
    gains = {}
    for name in ("ds1", "ds2", "ds3", "ds4", "ds5"):
        gains[name] = steering_gain(read_signals(bags[name], cfg["topic_map"]), cfg["vehicle"])
    print({k: round(v, 3) for k, v in gains.items()})
    print("-- carfuse.fusion.run_estimators (noise: the config's sensor model; T = 0.04 s)")
    from carfuse.fusion.estimators import run_estimators
    from carfuse.fusion.noise_model import NoiseModel
    from carfuse.model.vehicle import VehicleParams

    veh = VehicleParams.from_dict(cfg["vehicle"])
    for name in ("ds1", "ds3", "ds4", "ds5"):
        s, _ = clean_signals(read_signals(bags[name], cfg["topic_map"]))
        calib = np.mean([g for k, g in gains.items() if k != name])  # the other runs' gain
        for label, k in (("command", 1.0), (f"command x {calib:.2f}", calib)):
            s2 = dict(s)
            s2["potentiometer"] = s["potentiometer"].assign(
                value=np.arcsin(np.clip(k * np.sin(s["potentiometer"]["value"]), -1, 1))
            )
            tab = resample_signals(
                s2, 0.04, names=NAV + TRUTH, angles=["compass", "truth_theta"], max_gap_s=2.0
            ).dropna()
            noise = NoiseModel.from_sim_sensors(cfg["sensors"], 0.04)
            t0 = time.perf_counter()
            _, met, _ = run_estimators(table_to_signals(tab), veh, noise, {"observability": False})
            want = ("odometry", "compass", "accelerometer", "kf_full", "rts")
            row = {}
            for e in want:
                h = met.get(f"fusion.{e}.heading_err_rms_rad")
                px = met.get(f"fusion.{e}.pos_err_x_rms_m")
                py = met.get(f"fusion.{e}.pos_err_y_rms_m")
                row[e] = (
                    None if h is None else round(h, 3),
                    None if px is None else round(math.hypot(px, py), 2),
                )
            print(
                f"{name} [{label}] {time.perf_counter() - t0:.1f} s: "
                f"(heading rms rad, position rms m) {row}"
            )


def husky() -> None:
    cfg = profile("husky")
    path = DATA / "husky-ros2-mcap" / "test1.mcap"
    print("== Husky (config/husky.yaml)")
    s, rep = clean_signals(read_signals(path, cfg["topic_map"]), source=str(path))
    print("signals", {k: len(v) for k, v in s.items()}, "repairs", rep)
    from carfuse.logs import stamp_delays

    for topic, d in stamp_delays(path, cfg["topic_map"]).items():
        print(f"log time - header stamp on {topic}: median {d['median_s'] * 1e3:.1f} ms")
    print(
        "accel means (gravity must not leak into the body axes):",
        {k: round(float(s[k]["value"].mean()), 3) for k in ("accel_x", "accel_y")},
    )
    tab = resample_signals(
        s,
        0.1,
        names=["tachometer", "odom_yaw_rate", "gyro_z", "compass", "truth_x", "truth_y"],
        angles=["compass"],
    ).dropna()
    t = tab["t"].to_numpy()
    ref = np.unwrap(tab["compass"].to_numpy())
    ref = ref - ref[0]

    def integ(x):
        return np.concatenate([[0.0], np.cumsum(0.5 * (x[1:] + x[:-1]) * np.diff(t))])

    for name in ("odom_yaw_rate", "gyro_z"):
        e = wrap(integ(tab[name].to_numpy()) - ref)
        print(
            f"heading from {name} vs IMU orientation over {t[-1] - t[0]:.0f} s: "
            f"final {e[-1]:+.3f} rad, max |e| {np.abs(e).max():.3f}, "
            f"rms {np.sqrt(np.mean(e**2)):.3f}"
        )
    x, y = tab["truth_x"].to_numpy(), tab["truth_y"].to_numpy()
    v = cfg["vehicle"]["r"] * tab["tachometer"].to_numpy()
    moving = np.flatnonzero(np.hypot(x - x[0], y - y[0]) > 5.0)[0]
    h0 = math.atan2(y[moving] - y[0], x[moving] - x[0])  # initial alignment: first 5 m of GPS track
    for name, heading in (
        ("IMU orientation", ref),
        ("odometry yaw rate", integ(tab["odom_yaw_rate"].to_numpy())),
    ):
        # The track's direction over the first 5 m is the heading half-way along it.
        th = h0 + heading - heading[moving // 2]
        px = x[0] + integ(v * np.cos(th))
        py = y[0] + integ(v * np.sin(th))
        e = np.hypot(px - x, py - y)
        print(
            f"dead reckoning with {name} vs GPS: final {e[-1]:.1f} m, max {e.max():.1f} m, "
            f"rms {np.sqrt(np.mean(e**2)):.1f} m over {integ(v)[-1]:.0f} m"
        )


def floors(workdir: Path) -> None:
    """The F1TENTH profile through Snakemake; print the per-run floors and scores."""
    from bench_pipeline import run as snakemake_run  # the benchmarks' one invocation

    from carfuse.metrics import read_metrics

    print("== real-log floors: F1TENTH profile through Snakemake (README command, -d)")
    dt = snakemake_run(
        workdir,
        "--configfile",
        str(REPO / "config" / "f1tenth.yaml"),
        "--config",
        f"data_dir={DATA / 'f1tenth-frictionmaps'}",
    )
    print(f"snakemake: {dt:.0f} s wall")
    print((workdir / "results" / "tables" / "fusion_floors.md").read_text())
    m = read_metrics(workdir / "results" / "metrics.json")
    runs = profile("f1tenth")["logs"]["evaluation"]
    names = ("odometry", "compass", "gyro_yaw", "speed_gyro", "kf_full", "kf_observable", "rts")
    print("per run: estimator (heading RMS rad, 2-D RMS m, ATE m, RPE 10 m m)")
    for run in runs:
        row = {}
        for e in names:
            k = f"fusion.{run}.{e}"
            row[e] = tuple(
                round(m[f"{k}.{q}"], 3) if f"{k}.{q}" in m else None
                for q in (
                    "heading_err_rms_rad",
                    "pos_err_2d_rms_m",
                    "ate_rmse_m",
                    "rpe_10m_trans_rmse_m",
                )
            )
        print(run, row)
        gb = {
            q: m[f"fusion.{run}.gyro_bias.{q}"]
            for q in ("estimate_rad_s", "std_rad_s", "segments_used", "segments_rejected")
            if f"fusion.{run}.gyro_bias.{q}" in m
        }
        if gb:
            print(f"  {run} gyro bias from the still parts: {gb}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--floors-only", action="store_true", help="only the real-log floors")
    ap.add_argument("--workdir", type=Path, help="Snakemake working directory to (re)use")
    args = ap.parse_args()
    if not DATA.is_dir():
        raise SystemExit(f"{DATA} is absent")
    if not args.floors_only:
        with tempfile.TemporaryDirectory() as d:
            f1tenth(Path(d))
        husky()
    if args.workdir:
        args.workdir.mkdir(parents=True, exist_ok=True)
        floors(args.workdir)
    else:
        with tempfile.TemporaryDirectory() as d:
            floors(Path(d))


if __name__ == "__main__":
    main()
