"""Monte-Carlo figures of the direct vehicle filters (UKF, EKF) against dead reckoning.

Uses the synthetic scenario of ``tests/test_fusion_ukf.py`` (20 s, T = 0.048 s, the
simulator's sensor defaults) and prints, over ``--runs`` seeds: the median and 95th
percentile of the maximum |error| in x, y, θ; the time-averaged NEES of the pose (3
dof) and of the 2-D position; the time-averaged NIS per measurement; the run time and
the cost per filter step (µs), for the compiled UKF, the same UKF through filterpy (the
reference backend) and the EKF, in the same run.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_fusion_ukf.py --runs 50

``--log-seconds S`` (default 180, 0 to skip) also times the UKF per step (CPU) on a
100 Hz :func:`carfuse.fusion.synthetic.kinematic_log` of S seconds with the config's
sensors and the pipeline's noise mapping (one RK4 sub-step per step), compiled against
filterpy in the same run.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import test_fusion_ukf as scen  # noqa: E402

from carfuse.fusion.ukf import filter_vehicle  # noqa: E402


def _per_step_on_log(seconds: float) -> None:
    """Compiled and filterpy UKF on a 100 Hz kinematic log: CPU µs per step."""
    import yaml

    from carfuse.fusion.estimators import FusionConfig, ukf_noise_from
    from carfuse.fusion.noise_model import NoiseModel
    from carfuse.fusion.synthetic import KinematicProfile, kinematic_log
    from carfuse.model.vehicle import VehicleParams

    cfg = yaml.safe_load(
        (Path(__file__).resolve().parents[1] / "config" / "config.yaml").read_text()
    )
    sensors, T = cfg["sensors"], 0.01
    vehicle = VehicleParams.from_dict(cfg["vehicle"])
    log = kinematic_log(vehicle, KinematicProfile(), seconds, T, sensors, seed=1, fine_dt=T / 4)
    noise = NoiseModel.from_sim_sensors(sensors, T, **cfg["fusion"]["noise_settings"])
    un = ukf_noise_from(noise, FusionConfig.from_dict(cfg["fusion"]["estimators_config"]).ukf_model)
    us = {}
    for backend, reps in (("compiled", 5), ("filterpy", 1)):
        best = float("inf")
        for _ in range(reps):
            c = time.process_time()
            r = filter_vehicle(log, vehicle, un, backend=backend)
            best = min(best, time.process_time() - c)
        us[backend] = best / r.t.size * 1e6
    print(
        f"100 Hz log, {r.t.size} steps: UKF compiled {us['compiled']:.1f} us/step, filterpy "
        f"{us['filterpy']:.1f} us/step (CPU; {us['filterpy'] / us['compiled']:.0f}x)"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--seed0", type=int, default=5000)
    ap.add_argument("--log-seconds", type=float, default=180.0)
    args = ap.parse_args()
    truth = scen.make_truth()
    pose = truth["pose"]
    runs = {"ukf": ("ukf", "compiled"), "ukf_filterpy": ("ukf", "filterpy"), "ekf": ("ekf", None)}
    rows: dict[str, dict[str, list]] = {
        m: {"maxerr": [], "nees3": [], "nees2": [], "nis": [], "sec": []} for m in runs
    }
    filter_vehicle(scen.make_sensors(truth, seed=args.seed0), scen.P, scen.NOISE)  # compile
    dr_max = []
    for i in range(args.runs):
        sig = scen.make_sensors(truth, seed=args.seed0 + i)
        dr_max.append(np.abs(scen.dead_reckoning(sig) - pose).max(axis=0))
        for m, acc in rows.items():
            t0 = time.perf_counter()
            method, backend = runs[m]
            r = filter_vehicle(sig, scen.P, scen.NOISE, method=method, backend=backend)
            acc["sec"].append(time.perf_counter() - t0)
            e = r.x[:, :3] - pose
            acc["maxerr"].append(np.abs(e).max(axis=0))
            acc["nees3"].append(
                np.mean(
                    np.einsum("ki,ki->k", e, np.linalg.solve(r.P[:, :3, :3], e[..., None])[..., 0])
                )
            )
            e2 = e[:, :2]
            acc["nees2"].append(
                np.mean(
                    np.einsum(
                        "ki,ki->k", e2, np.linalg.solve(r.P[:, :2, :2], e2[..., None])[..., 0]
                    )
                )
            )
            ok = r.n_z > 0
            acc["nis"].append(np.sum(r.nis[ok]) / np.sum(r.n_z[ok]))
    np.set_printoptions(precision=4, suppress=True)
    print(f"{args.runs} runs, seeds {args.seed0}..{args.seed0 + args.runs - 1}")
    dr = np.array(dr_max)
    print(
        f"dead reckoning  max|err| x,y [m], theta [rad]: median {np.median(dr, 0)}, "
        f"p95 {np.percentile(dr, 95, 0)}"
    )
    for m, acc in rows.items():
        me = np.array(acc["maxerr"])
        print(
            f"{m.upper()}  max|err| median {np.median(me, 0)}, p95 {np.percentile(me, 95, 0)}; "
            f"NEES pose {np.mean(acc['nees3']):.2f} (3), position {np.mean(acc['nees2']):.2f} (2); "
            f"NIS/dim {np.mean(acc['nis']):.2f} (1); {np.median(acc['sec']):.3f} s/run, "
            f"{np.median(acc['sec']) / pose.shape[0] * 1e6:.1f} us/step"
        )

    if args.log_seconds > 0:
        _per_step_on_log(args.log_seconds)


if __name__ == "__main__":
    main()
