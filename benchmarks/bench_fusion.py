"""Benchmark of the fusion stage: filter throughput against filterpy, Monte-Carlo wall time.

Prints
1. the time per filter step (µs, wall and CPU) in one process on the paper's 11-state,
   3-measurement model along a 1-hour 100 Hz kinematic log, with the same F_k, Q_k (the
   closed form run_cdkf propagates with, ``discretize_error_model_sequence``), C, R for
   all:
   (a) ``filterpy.kalman.KalmanFilter`` (Joseph form), (b) the dense compiled kernel
   :func:`carfuse.fusion.kf_kernels.run_kf_dense`, (c) the structure-aware kernel of
   :func:`carfuse.fusion.cdkf.run_cdkf` given the F_k, Q_k (``fq``), all three on the
   first ``--filterpy-steps`` steps; (d) ``run_cdkf`` on the whole log, its
   discretisation of A(t) included. Each with its ratio to (a), by wall and by CPU
   time (best of ``--repeats``; on a shared machine the wall time also counts the
   waits for a core, so the CPU ratio is the steadier one), and the difference of its
   last state from filterpy's; and whether (b) meets issue 18's floor (>= 20x filterpy
   by CPU time);
2. the wall time of ``--mc-runs`` Monte-Carlo runs of the paper scenario sharded
   over ``--workers`` processes, the MC statistics next to the paper's numbers, the
   NEES consistency and the RTS check.

Usage::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_fusion.py [--quick]
    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_fusion.py --quick --mc-runs 0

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

from carfuse.fusion.cdkf import discretize_error_model_sequence, run_cdkf  # noqa: E402
from carfuse.fusion.error_model import A_PATTERN  # noqa: E402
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


def _best(fns, repeats: int) -> list[tuple[tuple[float, float], object]]:
    """The shortest (wall, CPU) times [s] of ``repeats`` calls of each of ``fns``, with
    its last result; the calls interleaved (round after round: each function sees the
    same load, whatever the other jobs of the machine do meanwhile).

    CPU time (``time.process_time``) is what this process got: on a machine shared with
    other jobs the wall time also counts the time it waited for a core."""
    best = [[np.inf, np.inf, None] for _ in fns]
    for _ in range(repeats):
        for b, fn in zip(best, fns, strict=True):
            t0, c0 = time.perf_counter(), time.process_time()
            b[2] = fn()
            b[0] = min(b[0], time.perf_counter() - t0)
            b[1] = min(b[1], time.process_time() - c0)
    return [((w, c), out) for w, c, out in best]


def _filterpy(F, Q, C, r_diag, Y, x0, P0):
    """filterpy ``KalmanFilter`` (Joseph form) over the steps of Y, as a function
    returning the last state."""
    from filterpy.kalman import KalmanFilter

    R = np.diag(r_diag)
    zs = Y[:, :, None]  # column vectors (filterpy 2.0, see the measured-here notes)

    def run():
        kf = KalmanFilter(dim_x=x0.size, dim_z=Y.shape[1])
        kf.x = x0.reshape(-1, 1).copy()
        kf.P = P0.copy()
        for k in range(Y.shape[0]):
            if k > 0:
                kf.predict(F=F[k - 1], Q=Q[k - 1])
            kf.update(zs[k], R=R, H=C)
        return kf.x.ravel()

    return run


def bench_throughput(hours: float, dt: float, fp_steps: int, sens, repeats: int = 3) -> None:
    """Time per filter step in one run on one model: filterpy, the dense kernel, the
    structure-aware kernel (both on the same precomputed F_k, Q_k), the full kernel."""
    from carfuse.fusion.kf_kernels import run_kf_dense

    vp = VehicleParams()
    t0 = time.perf_counter()
    log = kinematic_log(
        vp, KinematicProfile(P_w=20.0, P_d=30.0), hours * 3600.0, dt, sens, seed=1, fine_dt=dt / 4
    )
    nav = navigate(log, vp, pose0=(0.0, 0.0, 0.0), vel0=(0.0, 0.0))
    noise = NoiseModel.from_sim_sensors(sens, dt, accel_bias_init_std=0.01)
    pb = build_error_problem(nav, vp, noise, FusionConfig())
    N = pb.t.size
    n = min(fp_steps, N)
    print(
        f"log: {hours:g} h at {1 / dt:g} Hz = {N} steps "
        f"(built in {time.perf_counter() - t0:.1f} s); model: {pb.x0.size} states, "
        f"{pb.C.shape[0]} measurements, FusionConfig() defaults"
    )
    # the F_k, Q_k run_cdkf propagates with (closed form, qd_add included), first n steps
    F, Q = discretize_error_model_sequence(pb.t[:n], pb.a_values[:n], pb.S, pb.qd_add[: n - 1])
    cd = (pb.t, pb.a_values, A_PATTERN, pb.S, pb.C, pb.r_diag, pb.Y, pb.x0, pb.P0)
    kw = {"qd_add": pb.qd_add, "store_cov": False, "store_F": False}
    first = (pb.t[:n], pb.a_values[:n], A_PATTERN, pb.S, pb.C, pb.r_diag, pb.Y[:n], pb.x0, pb.P0)
    kw_n = {**kw, "qd_add": pb.qd_add[: n - 1]}
    # warm-up: compilation is cached, the first call still loads it
    run_cdkf(*first, **kw_n)
    run_cdkf(*first, **kw_n, fq=(F, Q))
    run_kf_dense(F, Q, pb.C, pb.r_diag, pb.Y[:n], pb.x0, pb.P0)
    (t_fp, x_fp), (t_dense, (xd, _)), (t_pre, r_pre), (t_full, r_full) = _best(
        [
            _filterpy(F, Q, pb.C, pb.r_diag, pb.Y[:n], pb.x0, pb.P0),
            lambda: run_kf_dense(F, Q, pb.C, pb.r_diag, pb.Y[:n], pb.x0, pb.P0),
            lambda: run_cdkf(*first, **kw_n, fq=(F, Q)),
            lambda: run_cdkf(*cd, **kw),
        ],
        repeats,
    )
    print(f"filter throughput, best of {repeats} (interleaved), one process (ratios: same run)")
    print(
        f"{'':56s} {'wall us/step':>12s} {'x fp':>6s} {'CPU us/step':>11s} {'x fp':>6s} "
        f"{'|dx| vs fp':>10s}"
    )
    rows = [
        ("(a) filterpy KalmanFilter, F_k/Q_k precomputed", n, t_fp, x_fp),
        ("(b) dense kernel run_kf_dense, F_k/Q_k precomputed", n, t_dense, xd[-1]),
        ("(c) structure-aware run_cdkf(fq=...), F_k/Q_k given", n, t_pre, r_pre.x_filt[-1]),
        ("(d) run_cdkf, discretisation of A(t) included", N, t_full, r_full.x_filt[n - 1]),
    ]
    ratios = []
    for name, steps, (wall, cpu), xN in rows:
        rw, rc = t_fp[0] / n * steps / wall, t_fp[1] / n * steps / cpu
        ratios.append((name[:3], rw, rc))
        print(
            f"{name:56s} {1e6 * wall / steps:12.3f} {rw:5.1f}x {1e6 * cpu / steps:11.3f} "
            f"{rc:5.1f}x {np.max(np.abs(xN - x_fp)):10.1e}"
        )
    print(
        f"  (a)-(c) on the first {n} steps, (d) on all {N}; x fp: filterpy's time per step over "
        f"this one's\n  (wall, then CPU time); |dx|: max over the state of x_{{k|k}} minus "
        f"filterpy's at step {n - 1}"
    )
    print(
        "ratio to filterpy, same run (wall/CPU): "
        + ", ".join(f"{k} {rw:.1f}x/{rc:.1f}x" for k, rw, rc in ratios[1:])
    )
    rc_b = ratios[1][2]
    print(
        f"floor (issue 18): (b) >= 20x filterpy by CPU time: {rc_b:.1f}x, "
        f"{'met' if rc_b >= 20.0 else 'NOT met'}"
    )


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
    ap.add_argument("--hours", type=float, default=None, help="log length [h] (1; --quick 0.1)")
    ap.add_argument("--rate-hz", type=float, default=100.0)
    ap.add_argument(
        "--filterpy-steps",
        type=int,
        default=None,
        help="steps of filterpy and of the kernels on precomputed F_k, Q_k (36000; --quick 5000)",
    )
    ap.add_argument("--repeats", type=int, default=5, help="timings: best of this many")
    ap.add_argument("--mc-runs", type=int, default=None, help="Monte-Carlo runs (100; --quick 20)")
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
    ap.add_argument(
        "--quick", action="store_true", help="0.1 h log, 5000 filterpy steps, 20 MC runs"
    )
    a = ap.parse_args(argv)
    for key, full, quick in (
        ("hours", 1.0, 0.1),
        ("mc_runs", 100, 20),
        ("filterpy_steps", 36000, 5000),
    ):
        if getattr(a, key) is None:  # explicit values win over --quick
            setattr(a, key, quick if a.quick else full)
    cfg, sens = _config(a.sensors_json)
    if a.sawtooth_fall_s is not None:
        for comp in cfg["scenarios"]["paper"]["inputs"]["drive_voltage"]:
            if comp.get("kind") == "sawtooth":
                comp["fall_s"] = a.sawtooth_fall_s
        print(f"paper scenario: sawtooth fall_s = {a.sawtooth_fall_s} s")
    if not a.skip_throughput:
        bench_throughput(a.hours, 1.0 / a.rate_hz, a.filterpy_steps, sens, a.repeats)
    if a.mc_runs > 0:
        bench_mc(cfg, sens, a.mc_runs, a.workers, a.ukf, a.fusion_json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
