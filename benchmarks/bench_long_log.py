"""A long log through the fusion library: wall time and memory per estimator set (issue 18).

Floor: a 1-hour, 100 Hz log through the fusion stage with every default estimator in
<= 60 s. The log is :func:`carfuse.fusion.synthetic.kinematic_log` (a smooth kinematic
run with the config's sensors), fused by :func:`carfuse.fusion.estimators.run_estimators`
with the config's ``fusion.estimators_config`` (start from the truth), three times in
one process so the parts' costs are ratios of the same run:

* the filters without the UKF and without the observability analysis;
* plus the observability analysis (rank (51)-(53) and the windowed Gramian);
* plus the UKF (every default estimator: the floor's configuration).

Prints wall and CPU seconds (this process's, all threads: on a shared machine the wall
time also counts the waits for a core), seconds per hour of log and the process's peak
RSS after each.

Run::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_long_log.py --hours 1
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from carfuse.fusion.estimators import run_estimators  # noqa: E402
from carfuse.fusion.noise_model import NoiseModel  # noqa: E402
from carfuse.fusion.synthetic import KinematicProfile, kinematic_log  # noqa: E402
from carfuse.model.vehicle import VehicleParams  # noqa: E402


def _peak_gb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6  # kB on Linux


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--hours", type=float, default=1.0, help="log length [h]")
    ap.add_argument("--rate-hz", type=float, default=100.0, help="sample rate [Hz]")
    ap.add_argument("--parts", default="filters,observability,ukf",
                    help="comma list of the sets to time, cumulative")  # fmt: skip
    args = ap.parse_args()
    cfg = yaml.safe_load((ROOT / "config" / "config.yaml").read_text())
    sensors, T = cfg["sensors"], 1.0 / args.rate_hz
    vehicle = VehicleParams.from_dict(cfg["vehicle"])
    t0 = time.perf_counter()
    log = kinematic_log(vehicle, KinematicProfile(), 3600.0 * args.hours, T, sensors, seed=1,
                        fine_dt=T / 4)  # fmt: skip
    n = log["tachometer"].shape[0]
    print(f"log: {args.hours:g} h at {args.rate_hz:g} Hz, {n} samples, "
          f"made in {time.perf_counter() - t0:.1f} s")  # fmt: skip
    noise = NoiseModel.from_sim_sensors(sensors, T, **cfg["fusion"]["noise_settings"])
    base = {**cfg["fusion"]["estimators_config"], "initial_state": "truth"}
    default = list(base["estimators"])
    sets = {
        "filters": {"estimators": [e for e in default if e != "ukf"], "observability": False},
        "observability": {"estimators": [e for e in default if e != "ukf"]},
        "ukf": {"estimators": default},
    }
    for part in args.parts.split(","):
        ecfg = {**base, **sets[part]}
        t1, c1 = time.perf_counter(), time.process_time()
        run_estimators(log, vehicle, noise, ecfg)
        dt, dc = time.perf_counter() - t1, time.process_time() - c1
        print(f"{part:14s} {dt:8.1f} s wall, {dc:8.1f} s CPU  ({dt / args.hours:7.1f} s per hour; "
              f"observability {ecfg.get('observability', True)}, {ecfg['estimators']}); "
              f"peak RSS {_peak_gb():.2f} GB")  # fmt: skip
    print("floor: every default estimator (the 'ukf' line) <= 60 s for 1 h at 100 Hz")


if __name__ == "__main__":
    main()
