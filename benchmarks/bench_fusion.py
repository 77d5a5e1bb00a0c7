"""Benchmark of the fusion stage: filter throughput against filterpy, Monte-Carlo wall time.

Prints
1. steps/s of the error-state filter (numba kernel; discretisation of A(t) by the
   Van Loan series and Joseph update included) on a 1-hour 100 Hz log, and of
   ``filterpy.kalman.KalmanFilter`` running the same model (same F_k, Q_k, C, R) in
   the same process — filterpy is given the F_k, Q_k precomputed (its timing excludes
   the discretisation, which favours it), on the first ``--filterpy-steps`` steps;
2. the wall time of ``--mc-runs`` Monte-Carlo runs of the paper scenario sharded
   over ``--workers`` processes, the MC statistics next to the paper's numbers, the
   NEES consistency and the RTS check.

Usage::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_fusion.py [--quick]

The paper scenario and sensors come from ``config/config.yaml`` unless
``--sensors-json`` overrides sensor keys (e.g. '{"accelerometer.white_std": 0.003}'),
and ``--fusion-json`` FusionConfig keys (e.g. '{"tach_model": "continuous"}').
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import yaml  # noqa: E402

from carfuse.fusion.cdkf import discretize, run_cdkf  # noqa: E402
from carfuse.fusion.error_model import A_PATTERN, dense_from_values  # noqa: E402
from carfuse.fusion.estimators import FusionConfig, build_error_problem  # noqa: E402
from carfuse.fusion.montecarlo import aggregate_mc, run_mc_shard  # noqa: E402
from carfuse.fusion.navigation import navigate  # noqa: E402
from carfuse.fusion.noise_model import NoiseModel  # noqa: E402
from carfuse.fusion.synthetic import KinematicProfile, kinematic_log  # noqa: E402
from carfuse.model.vehicle import VehicleParams  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PAPER = {
    "accelerometer.pos_err_x_max_m": 0.10,
    "accelerometer.pos_err_y_max_m": 0.15,
    "compass.heading_err_max_rad": 0.02,
    "odometry.heading_err_max_rad": 0.04,
    "kf_observable.pos_err_x_max_m": 0.04,
    "kf_observable.pos_err_y_max_m": 0.07,
    "kf_observable.heading_err_max_rad": 0.005,
}


def _config(sensors_json: str | None):
    cfg = yaml.safe_load((ROOT / "config" / "config.yaml").read_text())
    sens = copy.deepcopy(cfg["sensors"])
    for k, v in json.loads(sensors_json or "{}").items():
        sec, key = k.split(".")
        sens[sec][key] = v
    return cfg, sens


def bench_throughput(hours: float, dt: float, fp_steps: int, sens) -> None:
    vp = VehicleParams()
    t0 = time.perf_counter()
    log = kinematic_log(
        vp, KinematicProfile(P_w=20.0, P_d=30.0), hours * 3600.0, dt, sens, seed=1, fine_dt=dt / 4
    )
    nav = navigate(log, vp, pose0=(0.0, 0.0, 0.0), vel0=(0.0, 0.0))
    noise = NoiseModel.from_sim_sensors(sens, dt, accel_bias_init_std=0.01)
    pb = build_error_problem(nav, vp, noise, FusionConfig())
    N = pb.t.size
    print(
        f"log: {hours:g} h at {1 / dt:g} Hz = {N} steps (built in {time.perf_counter() - t0:.1f} s)"
    )
    # warm-up (compilation is cached, but the first call still loads it)
    run_cdkf(
        pb.t[:50],
        pb.a_values[:50],
        A_PATTERN,
        pb.S,
        pb.C,
        pb.r_diag,
        pb.Y[:50],
        pb.x0,
        pb.P0,
        qd_add=pb.qd_add[:49],
        store_cov=False,
        store_F=False,
    )
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        res = run_cdkf(
            pb.t,
            pb.a_values,
            A_PATTERN,
            pb.S,
            pb.C,
            pb.r_diag,
            pb.Y,
            pb.x0,
            pb.P0,
            qd_add=pb.qd_add,
            store_cov=False,
            store_F=False,
        )
        times.append(time.perf_counter() - t0)
    ours = N / min(times)
    print(
        f"error-state CD-KF (numba, propagation + Joseph update): {ours:,.0f} steps/s "
        f"(best of 3: {min(times):.2f} s for {N} steps)"
    )
    from filterpy.kalman import KalmanFilter

    n = min(fp_steps, N)
    A = dense_from_values(pb.a_values[:n])
    Fs, Qs = [], []
    for k in range(1, n):
        F, Q = discretize(0.5 * (A[k - 1] + A[k]), pb.S, pb.t[k] - pb.t[k - 1])
        Fs.append(F)
        Qs.append(Q + np.diag(pb.qd_add[k - 1]))
    kf = KalmanFilter(dim_x=11, dim_z=3)
    kf.x = pb.x0.reshape(11, 1).copy()
    kf.P = pb.P0.copy()
    R = np.diag(pb.r_diag)
    zs = pb.Y[:n, :, None]
    t0 = time.perf_counter()
    for k in range(n):
        if k > 0:
            kf.predict(F=Fs[k - 1], Q=Qs[k - 1])
        kf.update(zs[k], R=R, H=pb.C)
    tfp = time.perf_counter() - t0
    fp = n / tfp
    err = np.max(np.abs(kf.x.ravel() - res.x_filt[n - 1])) if n == N else None
    print(
        f"filterpy KalmanFilter, same F_k/Q_k/C/R precomputed (first {n} steps): {fp:,.0f} steps/s"
    )
    print(f"ratio ours / filterpy: {ours / fp:.1f}x  (target >= 5x)")
    if err is not None:
        print(f"  final-state difference ours vs filterpy: {err:.2e}")


def _shard(args):
    cfg, sens, fcfg, s0, s1, base_seed = args
    from carfuse.sim import simulate

    vp = VehicleParams.from_dict(cfg["vehicle"])
    sim = simulate(cfg["scenarios"]["paper"], vp, cfg["motors"], sens, int(cfg["seed"]), "paper")
    noise = NoiseModel.from_sim_sensors(sens, float(cfg["scenarios"]["paper"]["sample_time_s"]))
    return run_mc_shard(sim.signals, vp, noise, fcfg, sens, s0, s1, base_seed)


def bench_mc(cfg, sens, runs: int, workers: int, ukf: bool, fusion_json: str | None = None) -> None:
    est = ["odometry", "accelerometer", "compass", "kf_full", "kf_observable", "rts"]
    if ukf:
        est.append("ukf")
    fcfg = {"estimators": est, **json.loads(fusion_json or "{}")}
    over = {k: v for k, v in fcfg.items() if k != "estimators"}
    print(f"\nFusionConfig overrides: {json.dumps(over)}")
    edges = np.linspace(0, runs, workers + 1).astype(int)
    jobs = [
        (cfg, sens, fcfg, int(a), int(b), 20090101)
        for a, b in zip(edges[:-1], edges[1:], strict=True)
        if b > a
    ]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers) as ex:
        shards = list(ex.map(_shard, jobs))
    wall = time.perf_counter() - t0
    m, table = aggregate_mc(shards)
    print(
        f"\nMonte-Carlo: {runs} runs of the paper scenario on {workers} processes: {wall:.1f} s "
        f"wall (simulation of the truth and process start included; target < 60 s)"
    )
    print(
        f"{'metric (max over the 20 s run)':40s} {'median':>8s} {'p95':>8s} {'mean':>8s}"
        f" {'paper':>8s}"
    )
    for key in [
        "odometry.pos_err_x_max_m",
        "odometry.pos_err_y_max_m",
        "odometry.heading_err_max_rad",
        "accelerometer.pos_err_x_max_m",
        "accelerometer.pos_err_y_max_m",
        "compass.heading_err_max_rad",
        "kf_full.pos_err_x_max_m",
        "kf_full.pos_err_y_max_m",
        "kf_full.heading_err_max_rad",
        "kf_observable.pos_err_x_max_m",
        "kf_observable.pos_err_y_max_m",
        "kf_observable.heading_err_max_rad",
        "rts.pos_err_x_max_m",
        "rts.pos_err_y_max_m",
        "rts.heading_err_max_rad",
        "ukf.pos_err_x_max_m",
        "ukf.pos_err_y_max_m",
        "ukf.heading_err_max_rad",
    ]:
        if f"fusion.mc.{key}_median" not in m:
            continue
        p = PAPER.get(key)
        print(
            f"{key:40s} {m[f'fusion.mc.{key}_median']:8.4f} {m[f'fusion.mc.{key}_p95']:8.4f} "
            f"{m[f'fusion.mc.{key}_mean']:8.4f} {p if p is not None else '':>8}"
        )
    print("\nconsistency (95 % chi2 band):")
    for e in ("kf_full", "kf_observable", "rts"):
        print(
            f"  {e:14s} NEES in band, mean over runs: "
            f"{m[f'fusion.mc.{e}.nees_in_bounds_fraction_mean']:.3f} (floor 0.90); "
            f"run-averaged NEES in its band: {m[f'fusion.mc.{e}.anees_in_bounds_fraction']:.3f}"
        )
        if f"fusion.mc.{e}.nis_in_bounds_fraction_mean" in m:
            print(
                f"  {'':14s} NIS in band, mean over runs: "
                f"{m[f'fusion.mc.{e}.nis_in_bounds_fraction_mean']:.3f}"
            )
    rms = ("pos_err_x_rms_m", "pos_err_y_rms_m", "heading_err_rms_rad")
    print(
        f"RTS RMS <= kf_full RMS on all three: "
        f"{m['fusion.mc.checks.rts_rms_not_worse_than_kf_full_fraction']:.2f} of the runs; "
        f"on the means: {m['fusion.mc.checks.rts_mean_rms_not_worse']}"
    )
    for k in rms:
        print(
            f"  mean {k}: rts {table[f'rts.{k}'].mean():.4f}"
            f"  kf_full {table[f'kf_full.{k}'].mean():.4f}"
            f"  kf_observable {table[f'kf_observable.{k}'].mean():.4f}"
        )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--rate-hz", type=float, default=100.0)
    ap.add_argument("--filterpy-steps", type=int, default=36000)
    ap.add_argument("--mc-runs", type=int, default=100)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--ukf", action="store_true", help="include the UKF in the Monte-Carlo")
    ap.add_argument("--sensors-json", default=None)
    ap.add_argument(
        "--fusion-json",
        default=None,
        help='FusionConfig overrides, e.g. \'{"tach_model": "continuous"}\'',
    )
    ap.add_argument(
        "--sawtooth-fall-s",
        type=float,
        default=None,
        help="set fall_s [s] of the paper scenario's sawtooth (carfuse.sim.inputs; default 0)",
    )
    ap.add_argument("--skip-throughput", action="store_true")
    ap.add_argument("--quick", action="store_true", help="0.1 h log, 20 MC runs")
    a = ap.parse_args(argv)
    if a.quick:
        a.hours, a.mc_runs, a.filterpy_steps = 0.1, 20, 5000
    cfg, sens = _config(a.sensors_json)
    if a.sawtooth_fall_s is not None:
        for comp in cfg["scenarios"]["paper"]["inputs"]["drive_voltage"]:
            if comp.get("kind") == "sawtooth":
                comp["fall_s"] = a.sawtooth_fall_s
        print(f"paper scenario: sawtooth fall_s = {a.sawtooth_fall_s} s")
    if not a.skip_throughput:
        bench_throughput(a.hours, 1.0 / a.rate_hz, a.filterpy_steps, sens)
    if a.mc_runs > 0:
        bench_mc(cfg, sens, a.mc_runs, a.workers, a.ukf, a.fusion_json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
