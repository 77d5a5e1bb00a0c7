"""Vehicle identification of the default robot over several seeds (issue 16, floor 1).

The default pipeline's floor is "all 13 ρ of (9) within 5 %, each 95 % interval
covering the truth". One seed is one draw of the manoeuvre and the sensor noise; this
benchmark repeats the identification over seeds ``seed0, seed0 + 1, ...`` of the
default configuration (each scenario's seed is the master seed plus its
``seed_offset``, as the simulate stage draws it) and prints, per seed, every ρ's
relative error, ``z = (estimate − truth) / std_error`` and whether its 95 % interval
covers the truth; then per parameter the share of seeds covered (a calibrated
interval covers in 95 % of the seeds) and the number of seeds meeting the floor.

The identification sees what the pipeline gives it: the logs ``logs.ident`` (the
scenarios of those bag names), the tachometer's Gauss–Markov std and correlation time
(here the simulator's truth, as the noise stage estimates them), and the motor
models. By default the motors are identified as the motor_id stage does, on the
simulated bench logs of the same seed; ``--true-motors`` uses the simulator's motors
instead, and ``--motor-check`` runs both and prints, per ρ, the change the motor-ID
error makes (in % and in standard errors) — the measurement of how the motor
identification's error propagates into the vehicle parameters.

Run::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_ident_seeds.py --n 3
    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_ident_seeds.py --n 1 --motor-check

``--overlay FILE.yaml`` merges config files into config/config.yaml as
``snakemake --configfile`` does (e.g. another set of identification logs).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_ident_family import ident_scenarios, merge, tachometer_noise  # noqa: E402

from carfuse.ident.motor import fit_motor_from_signals  # noqa: E402
from carfuse.ident.vehicle import identify_vehicle  # noqa: E402
from carfuse.model.vehicle import RHO_NAMES, VehicleParams  # noqa: E402
from carfuse.sim import simulate  # noqa: E402
from carfuse.stages.simulate import scenario_seed  # noqa: E402

#: The floor's tolerance on every ρ (issue 16).
FLOOR_REL_ERROR = 0.05


def identified_motors(cfg: dict, seed: int) -> dict:
    """Motor-ID model dicts from the config's bench scenarios at this master seed."""
    out = {}
    mcfg = cfg["motor_id"]
    for motor in ("drive", "steer"):
        name = Path(str(cfg["logs"]["motor_bench"][motor])).stem
        sc = cfg["scenarios"][name]
        truth = VehicleParams.from_dict(cfg["vehicle"])  # a bench log does not use it
        sim = simulate(sc, truth, cfg["motors"], cfg["sensors"], scenario_seed(seed, sc), name)
        fit = fit_motor_from_signals(
            sim.signals,
            motor,
            source=name,
            structure=mcfg["structure"],
            validation_fraction=mcfg["validation_fraction"],
            known=dict(mcfg.get("known", {}).get(motor, {})) or None,
            n_starts=mcfg["n_starts"],
            max_lag=mcfg["max_lag"],
            input_delay_samples=mcfg.get("input_delay_samples", 0),
        )
        out[motor] = fit.model.to_dict()
    return out


def identify(cfg: dict, seed: int, motors: dict) -> dict:
    """Identify the vehicle from the ``logs.ident`` scenarios at master seed ``seed``."""
    truth = VehicleParams.from_dict(cfg["vehicle"])
    sigs = []
    for n in ident_scenarios(cfg):
        sc = cfg["scenarios"][n]
        sim = simulate(sc, truth, cfg["motors"], cfg["sensors"], scenario_seed(seed, sc), n)
        sigs.append(sim.signals)
    dt = float(cfg["scenarios"]["ident"]["sample_time_s"])
    s = {
        **dict(cfg["vehicle_id"].get("settings") or {}),
        **tachometer_noise(cfg["sensors"], dt),
        "on_unidentifiable": "warn",
    }
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return identify_vehicle(sigs, motors, truth, s)


def score(result: dict, truth: dict) -> dict[str, dict]:
    out = {}
    for n in RHO_NAMES:
        e = result["rho"][n]
        est, ci, se = e["estimate"], e.get("ci95"), e.get("std_error")
        out[n] = {
            "err": est / truth[n] - 1.0,
            "z": (est - truth[n]) / se if se else math.nan,
            "covers": bool(ci is not None and ci[0] <= truth[n] <= ci[1]),
            "identified": bool(e.get("identified")),
            "estimate": est,
            "se": se,
        }
    return out


def print_seed(seed: int, rows: dict, secs: float) -> bool:
    ok = all(abs(r["err"]) <= FLOOR_REL_ERROR and r["covers"] for r in rows.values())
    print(f"\nseed {seed} ({secs:.0f} s): floor {'met' if ok else 'NOT met'}")
    print(f"  {'param':6s} {'error':>9s} {'z':>7s} cover ident")
    for n, r in rows.items():
        print(
            f"  {n:6s} {r['err']:9.3%} {r['z']:7.2f} {'yes' if r['covers'] else 'NO ':5s}"
            f" {'yes' if r['identified'] else '-'}"
        )
    return ok


def motor_effect(seed: int, ident: dict, true: dict) -> None:
    """Per ρ: the change the motor-ID error makes (identified minus true motors)."""
    print(f"\nseed {seed}: identified motors minus true motors (the motor-ID error's effect)")
    for n in RHO_NAMES:
        a, b = ident[n], true[n]
        d = a["estimate"] / b["estimate"] - 1.0
        z = (a["estimate"] - b["estimate"]) / b["se"] if b["se"] else math.nan
        print(f"  {n:6s} {d:+9.3%} ({z:+6.2f} se)   error with true motors {b['err']:+8.3%}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--n", type=int, default=3, help="seeds")
    ap.add_argument("--seed0", type=int, default=None, help="first master seed (config's)")
    ap.add_argument("--overlay", nargs="+", metavar="YAML", help="config files merged in")
    ap.add_argument("--true-motors", action="store_true", help="the simulator's motors")
    ap.add_argument("--motor-check", action="store_true", help="both, and their difference")
    args = ap.parse_args()
    cfg = yaml.safe_load((ROOT / "config" / "config.yaml").read_text())
    for path in args.overlay or []:
        cfg = merge(cfg, yaml.safe_load(Path(path).read_text()))
    seed0 = cfg["seed"] if args.seed0 is None else args.seed0
    print(f"identification logs: {ident_scenarios(cfg)}")
    met, cover = 0, {n: 0 for n in RHO_NAMES}
    for seed in range(seed0, seed0 + args.n):
        t0 = time.perf_counter()
        true_m = {m: dict(cfg["motors"][m]) for m in ("drive", "steer")}
        motors = true_m if args.true_motors else identified_motors(cfg, seed)
        rows = score(identify(cfg, seed, motors), cfg["vehicle"])
        met += print_seed(seed, rows, time.perf_counter() - t0)
        for n, r in rows.items():
            cover[n] += r["covers"]
        if args.motor_check and not args.true_motors:
            motor_effect(seed, rows, score(identify(cfg, seed, true_m), cfg["vehicle"]))
    print(f"\nseeds meeting the floor (all 13 within 5 % and covered): {met}/{args.n}")
    print("95 % interval coverage per parameter over the seeds:")
    print("  " + ", ".join(f"{n} {c}/{args.n}" for n, c in cover.items()))
    total = sum(cover.values())
    print(f"  all: {total}/{len(RHO_NAMES) * args.n} = {total / (len(RHO_NAMES) * args.n):.1%}")


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
