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

Then the diagnosis of what limits those fits (``--diagnose``, on by default):

* per run, the *self-fit*: each model fitted on that run itself and scored there, the
  most its structure can explain of that run (a held-out fit cannot exceed it by
  calibration alone);
* per run, the share of the moving samples with a longitudinal acceleration
  ``|dv/dt| > 4 m/s²`` (the speed differentiated, Savitzky–Golay over 0.2 s) and
  their share of the self-fitted steering model's squared yaw-rate error: where the
  wheels spin or lock the VESC speed is not the ground speed and the load moves
  between the axles, which the kinematics (3) do not carry;
* the drive train of DS5 (the one run with the VESC's own telemetry) from the
  armature voltage ``DC · VI`` instead of the speed command, fitted on one half of
  the run and scored on the other, both ways: what the command path loses.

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
    refit_surface,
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


def _yaw_fit(model: dict, r: dict, w: np.ndarray, vehicle) -> float:
    """Fit % of the predicted yaw rate where the car moves (>= 0.3 m/s)."""
    g, _, yaw = predict_yaw_rate(model, r["t"], r["delta_cmd"], w, vehicle)
    ok = np.abs(np.interp(g, r["t"], r["vx"])) >= 0.3
    return fit_percent(np.interp(g, r["t"], r["yaw"])[ok], yaw[ok])


def _runs_of(mask: np.ndarray, t: np.ndarray, min_s: float) -> np.ndarray:
    """The samples of ``mask`` that lie in runs lasting at least ``min_s`` seconds."""
    out = np.zeros_like(mask)
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(int), 0]))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        if t[b - 1] - t[a] >= min_s:
            out[a:b] = True
    return out


def _unfollowed(r: dict) -> float:
    """Share of the run where the logged command visibly did not drive the motor."""
    t, V, v = r["t"], r["V"], np.abs(r["vx"])
    stalled = _runs_of((V > 1.0) & (v < 0.2), t, 0.5)
    capped = _runs_of((V > 1.5 * np.maximum(v, 0.1)) & (V > 1.0), t, 2.0)
    return float(np.mean(stalled | capped))


#: Longitudinal acceleration [m/s²] above which a sample counts as hard driving (wheel
#: spin or lock plausible on a 1:10 car; about 0.4 g).
HARD_ACCEL = 4.0


def _accel(t: np.ndarray, v: np.ndarray) -> np.ndarray:
    """dv/dt [m/s²] on the grid ``t`` (Savitzky–Golay, quadratic, 0.2 s window)."""
    from scipy.signal import savgol_filter

    dt = float(np.median(np.diff(t)))
    return savgol_filter(v, max(5, int(0.2 / dt) | 1), 2, deriv=1, delta=dt)


def _self_fits(name: str, r: dict, vehicle) -> str:
    """The run's own fits (drive order 1, steering friction-limited) and where the
    steering model's error sits (hard longitudinal acceleration or not)."""
    drive = fit_speed_loop(r["t"], r["V"], r["vx"], order=1)
    w = r["vx"] / vehicle.r
    m = fit_steering_actuator(r["t"], r["delta_cmd"], w, r["yaw"], vehicle, min_speed=0.3)
    g, _, yaw = predict_yaw_rate(m, r["t"], r["delta_cmd"], w, vehicle)
    y, v = np.interp(g, r["t"], r["yaw"]), np.interp(g, r["t"], r["vx"])
    moving = np.abs(v) >= 0.3
    hard = moving & (np.abs(_accel(g, v)) > HARD_ACCEL)
    e2 = (y - yaw) ** 2
    calm = moving & ~hard
    return (
        f"{name:5s} {drive['fit_percent']:11.1f} {m['fit_percent']:10.1f}"
        f" {hard.sum() / moving.sum():9.0%} {e2[hard].sum() / e2[moving].sum():10.0%}"
        f" {fit_percent(y[calm], yaw[calm]):10.1f}"
    )


def _duty_cycle_drive(folder: Path) -> list[str]:
    """DS5's drive from the armature voltage (``-DC·VI``: the motor runs backwards),
    fitted on one half and scored on the other, against the speed command's."""
    tc, core = _csv(folder / "coreData.csv")
    run = load_run(folder)
    out = []
    for label, t, u, v in (
        ("armature voltage", tc, -(core["DC"] * core["VI"]).to_numpy(float), None),
        ("speed command", run["t"], run["V"], run["vx"]),
    ):
        if v is None:
            to, odo = _csv(folder / "odomData.csv")
            keep = (t >= to[0]) & (t <= to[-1])
            t, u = t[keep], u[keep]
            v = np.interp(t, to, odo["vx"].to_numpy(float))
        first = t < t[0] + 0.5 * (t[-1] - t[0])
        fits = []
        for a, b in ((first, ~first), (~first, first)):
            mdl = fit_speed_loop(t[a], u[a], v[a], order=1)
            g, vs = predict_speed_loop({**mdl, "v0": v[b][0]}, t[b], u[b])
            fits.append(fit_percent(np.interp(g, t[b], v[b]), vs))
        out.append(f"  {label:17s}: held-out half {fits[0]:5.1f} % (2nd), {fits[1]:5.1f} % (1st)")
    return out


def diagnose(runs: dict, vehicle, data: Path) -> None:
    print(
        f"\nself-fits (each model fitted on the run itself) and the steering error at hard"
        f" acceleration (|dv/dt| > {HARD_ACCEL:g} m/s^2):"
    )
    print(
        f"{'run':5s} {'drive o1 %':>11s} {'yaw grip %':>10s} {'hard acc':>9s}"
        f" {'its err^2':>10s} {'calm yaw %':>10s}"
    )
    for name, r in runs.items():
        print(_self_fits(name, r, vehicle))
    if (data / "DS5" / "coreData.csv").exists():
        print("\nDS5 drive train, order 1, fitted on one half of the run, scored on the other:")
        print("\n".join(_duty_cycle_drive(data / "DS5")))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "f1tenth-frictionmaps"))
    ap.add_argument("--fit", default="DS1", help="run used for estimation")
    ap.add_argument("--json", default=None, help="write the actuator_models artifact data here")
    ap.add_argument(
        "--no-diagnose", dest="diagnose", action="store_false", help="skip the diagnosis"
    )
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
    steer = {
        tyre: fit_steering_actuator(
            est["t"], est["delta_cmd"], w1, est["yaw"], vehicle, min_speed=0.3, tyre=tyre
        )
        for tyre in ("kinematic", "friction_limited")
    }
    for tyre, m in steer.items():
        print(f"steering ({tyre}): yaw fit {m['fit_percent']:.1f} %  {_fmt(m['parameters'])}")
    print(
        f"\n{'run':5s} {'drive o1 %':>11s} {'drive o2 %':>11s} {'yaw kin %':>10s}"
        f" {'yaw grip %':>11s} {'+surface %':>11s} {'a_lat':>6s} {'unfollowed':>10s}"
    )
    for name, r in runs.items():
        fits = []
        for o in (1, 2):
            g, v = predict_speed_loop({**drives[o], "v0": r["vx"][0]}, r["t"], r["V"])
            fits.append(fit_percent(np.interp(g, r["t"], r["vx"]), v))
        w = r["vx"] / vehicle.r
        for m in steer.values():
            fits.append(_yaw_fit(m, r, w, vehicle))
        surf = refit_surface(
            steer["friction_limited"], r["t"], r["delta_cmd"], w, r["yaw"], vehicle, min_speed=0.3
        )
        fits.append(_yaw_fit(surf, r, w, vehicle))
        a_lat = surf["parameters"]["a_lat_max"]["value"]
        tag = " (estimation)" if name == args.fit else ""
        print(
            f"{name:5s} {fits[0]:11.1f} {fits[1]:11.1f} {fits[2]:10.1f} {fits[3]:11.1f}"
            f" {fits[4]:11.1f} {a_lat:6.2f} {_unfollowed(r):10.2f}{tag}"
        )
    print(
        "\nyaw grip: servo + understeer + friction limit fitted on the estimation run;"
        " +surface: the same servo, a_lat_max [m/s^2] and gyro bias refitted on each run"
        " (the grip is the surface's); unfollowed: share of time the command asks for"
        " > 1 m/s while the car does < 0.2 m/s for >= 0.5 s, or holds > 1.5x the speed"
        " for >= 2 s (a command that did not reach the motor: deadman switch, speed limit)"
    )
    if args.diagnose:
        diagnose(runs, vehicle, data)
    if args.json:
        art = actuator_artifact(
            steer["friction_limited"], drives[1], sources=[str(data / args.fit)]
        )
        Path(args.json).write_text(json.dumps(art, indent=2))


if __name__ == "__main__":
    main()
