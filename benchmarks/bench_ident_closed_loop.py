"""Closed-loop actuator models on the F1TENTH runs DS1-DS5 (issue 16, floor 3).

For each run used for estimation in turn (default: DS1), fits

* the drive train from the VESC speed command ``V`` [m/s] to the measured speed
  ``vx`` (odomData.csv) — first and second order with dead time
  (:func:`carfuse.ident.closed_loop.fit_speed_loop`);
* the steering servo from the steering command ``delta`` (commandData.csv) through
  the kinematics (3) to the IMU yaw rate ``wz`` [deg/s] (imuData.csv), with the
  measured speed as ``r ω₁`` (:func:`carfuse.ident.closed_loop.fit_steering_actuator`),

and prints the parameters with 95 % intervals and the fit % NRMSE on every other run
(floors: yaw rate >= 80 %, drive >= 80 % on a held-out run). The CSV columns are
those named in config/f1tenth.yaml; signals are put on the command's time base.

Run::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_ident_closed_loop.py \
        --data /work/shared/data/f1tenth-frictionmaps --fit DS1
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from carfuse.ident.closed_loop import (  # noqa: E402
    actuator_artifact,
    fit_speed_loop,
    fit_steering_actuator,
    predict_speed_loop,
    predict_yaw_rate,
)
from carfuse.ident.vehicle import fit_percent  # noqa: E402
from carfuse.model.vehicle import VehicleParams  # noqa: E402


def _csv(path: Path) -> tuple[np.ndarray, pd.DataFrame]:
    df = pd.read_csv(path)
    t = df["s"].to_numpy(float) + 1e-9 * df["ns"].to_numpy(float)
    order = np.argsort(t, kind="stable")
    t, df = t[order], df.iloc[order].reset_index(drop=True)
    keep = np.concatenate([[True], np.diff(t) > 0])
    return t[keep], df[keep].reset_index(drop=True)


def load_run(folder: Path) -> dict:
    tc, cmd = _csv(folder / "commandData.csv")
    to, odo = _csv(folder / "odomData.csv")
    ti, imu = _csv(folder / "imuData.csv")
    lo, hi = max(tc[0], to[0], ti[0]), min(tc[-1], to[-1], ti[-1])
    m = (tc >= lo) & (tc <= hi)
    t = tc[m]
    return {
        "t": t - t[0],
        "V": cmd["V"].to_numpy(float)[m],
        "delta_cmd": cmd["delta"].to_numpy(float)[m],
        "vx": np.interp(t, to, odo["vx"].to_numpy(float)),
        "yaw": np.interp(t, ti, np.deg2rad(imu["wz"].to_numpy(float))),
    }


def _fmt(params: dict) -> str:
    return ", ".join(
        f"{k} {v['value']:.4g} [{v['ci95'][0]:.4g}, {v['ci95'][1]:.4g}]" for k, v in params.items()
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "f1tenth-frictionmaps"))
    ap.add_argument("--fit", default="DS1", help="run used for estimation")
    ap.add_argument("--json", default=None, help="write the actuator_models artifact data here")
    args = ap.parse_args()
    data = Path(args.data)
    runs = {p.name: load_run(p) for p in sorted(data.glob("DS*")) if p.is_dir()}
    cfg = yaml.safe_load((ROOT / "config" / "f1tenth.yaml").read_text())
    base = yaml.safe_load((ROOT / "config" / "config.yaml").read_text())["vehicle"]
    vehicle = VehicleParams.from_dict({**base, **cfg.get("vehicle", {})})
    est = runs[args.fit]
    print(
        f"estimation run {args.fit}: {est['t'][-1]:.1f} s, dt {np.median(np.diff(est['t'])):.4f} s"
    )
    drives = {o: fit_speed_loop(est["t"], est["V"], est["vx"], order=o) for o in (1, 2)}
    for o, d in drives.items():
        print(f"drive order {o}: fit {d['fit_percent']:.1f} %  {_fmt(d['parameters'])}")
    w1 = est["vx"] / vehicle.r
    steer = fit_steering_actuator(
        est["t"], est["delta_cmd"], w1, est["yaw"], vehicle, min_speed=0.3
    )
    print(f"steering: yaw fit {steer['fit_percent']:.1f} %  {_fmt(steer['parameters'])}")
    print(f"\n{'run':5s} {'drive o1 %':>11s} {'drive o2 %':>11s} {'yaw %':>8s}")
    for name, r in runs.items():
        fits = []
        for o in (1, 2):
            g, v = predict_speed_loop({**drives[o], "v0": r["vx"][0]}, r["t"], r["V"])
            fits.append(fit_percent(np.interp(g, r["t"], r["vx"]), v))
        g, _, yaw = predict_yaw_rate(steer, r["t"], r["delta_cmd"], r["vx"] / vehicle.r, vehicle)
        ok = np.abs(np.interp(g, r["t"], r["vx"])) >= 0.3
        fy = fit_percent(np.interp(g, r["t"], r["yaw"])[ok], yaw[ok])
        tag = " (estimation)" if name == args.fit else ""
        print(f"{name:5s} {fits[0]:11.1f} {fits[1]:11.1f} {fy:8.1f}{tag}")
    if args.json:
        art = actuator_artifact(steer, drives[1], sources=[str(data / args.fit)])
        Path(args.json).write_text(json.dumps(art, indent=2))


if __name__ == "__main__":
    main()
