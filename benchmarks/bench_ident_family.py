"""Vehicle identification on a family of virtual robots (issue 16, floor 2).

Each robot is drawn by :mod:`carfuse.sim.family` (every vehicle and motor parameter
scaled by a log-uniform factor in [0.3, 3], 10–100 Hz, sensor noise x[0.3, 3]); its
``ident`` scenario is simulated (:func:`carfuse.sim.simulate`) and identified by
:func:`carfuse.ident.vehicle.identify_vehicle` (equation error, then output error)
with, as the pipeline would have them, the motors' models (here the drawn truth, as
if from the bench: motor identification is benchmarked by bench_motor_id.py) and the
tachometer's Gauss–Markov std and correlation time (here the drawn truth, as the
noise stage would estimate them).

The ident scenario is the config's (``input_hold: zoh``: the voltages a digital
controller applies, held between samples, as the identification assumes).

Prints per robot, worst first (by the largest error of a parameter reported as
identified): every ρ and shape parameter's relative error, whether its 95 % interval
covers the truth, and whether it is reported identified; then the floor figures:

* share of (robot, parameter) cases reported identified that are within 10 % of the
  truth AND inside their interval (floor: >= 90 %);
* number of negative inertia / friction / drag estimates ever reported (floor: 0);
* the robots refused (identification raised): listed, never counted as successes.

Each row also prints ``z = (estimate − truth) / std_error``: a large ``|z|`` on a
parameter outside its interval is a bias (model error), a modest one with a small
error a too-narrow interval.

Optionally (``--eps-sensitivity``) the smooth-sign widths' sensitivity run of issue 16
item 2: the default robot identified with ``eps_d, eps_s`` x 1/3 and x 3 of the truth
(the simulator's), printing each identified parameter's change in units of its
standard error.

Run::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_ident_family.py --n 10 --seed 1

``--robots 3 5`` runs only those robots of the family (a diagnosis, not the floor).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from carfuse.ident.vehicle import identify_vehicle  # noqa: E402
from carfuse.model.vehicle import RHO_NAMES, VehicleParams  # noqa: E402
from carfuse.sim import sim_sensor_errors, simulate  # noqa: E402
from carfuse.sim.family import draw_robot  # noqa: E402

POSITIVE = ("m", "I_z", "J_d", "c_d", "Fk_d", "Fs_d", "Fv_d", "J_s", "k_c", "Fk_s", "Fs_s", "Fv_s")
SHAPES = ("Vs_d", "alpha_d", "Vs_s", "alpha_s")


def tachometer_noise(sensors: dict, dt: float) -> dict:
    """Stationary std [rad/s] and correlation time [s] of the tachometer error at ``dt``."""
    gm = sim_sensor_errors(sensors, dt)["tachometer"].components[0]  # the one GM model
    return {
        "noise_std_tachometer": math.sqrt(gm.stationary_var),
        "noise_corr_time_tachometer_s": 1.0 / gm.beta_per_s,
    }


def ident_scenarios(cfg: dict) -> list[str]:
    """The scenarios behind ``logs.ident`` (a bag ``results/simulate/<name>.mcap`` is
    scenario ``<name>``): the benchmark identifies what the pipeline would."""
    names = [Path(str(p)).stem for p in cfg["logs"]["ident"]]
    missing = [n for n in names if n not in cfg["scenarios"]]
    if missing:
        raise SystemExit(f"logs.ident names {missing}, which are not simulated scenarios")
    return names


def merge(base: dict, over: dict) -> dict:
    """``over`` merged into ``base`` as Snakemake merges a ``--configfile`` (mappings
    recursively, lists and scalars replaced)."""
    out = dict(base)
    for k, v in over.items():
        out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def identify_robot(cfg: dict, settings: dict | None = None, vehicle=None) -> dict:
    truth = VehicleParams.from_dict(cfg["vehicle"])
    # the ident scenario from the robot's seed (as before); another log from the seed
    # moved by the difference of the scenarios' offsets (independent noise and inputs)
    off0 = int(cfg["scenarios"]["ident"].get("seed_offset", 0))
    sims = []
    for n in ident_scenarios(cfg):
        sc = cfg["scenarios"][n]
        seed = cfg["seed"] + int(sc.get("seed_offset", 0)) - off0
        sims.append(simulate(sc, truth, cfg["motors"], cfg["sensors"], seed, n))
    motors = {m: dict(cfg["motors"][m]) for m in ("drive", "steer")}
    s = {
        **tachometer_noise(cfg["sensors"], float(cfg["scenarios"]["ident"]["sample_time_s"])),
        "on_unidentifiable": "warn",
        "output_error": True,
    }
    s.update(settings or {})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return identify_vehicle([x.signals for x in sims], motors, vehicle or truth, s)


def score(result: dict, truth: dict) -> list[dict]:
    rows = []
    for n in (*RHO_NAMES, *SHAPES):
        e = result["rho"].get(n) or result["shape"].get(n)
        est, ci, se = e["estimate"], e.get("ci95"), e.get("std_error")
        rows.append(
            {
                "name": n,
                "truth": truth[n],
                "estimate": est,
                "err": est / truth[n] - 1.0 if truth[n] else float("nan"),
                "covers": bool(ci is not None and ci[0] <= truth[n] <= ci[1]),
                "z": (est - truth[n]) / se if se else float("nan"),  # bias or covariance?
                "identified": bool(e.get("identified")),
                "negative": n in POSITIVE and est < 0,
            }
        )
    return rows


def run_family(robots, seed: int, base: dict) -> list[tuple[int, dict, list[dict], float]]:
    out = []
    for i in robots:
        cfg = draw_robot(base, i, seed)
        t0 = time.perf_counter()
        try:
            res = identify_robot(cfg)
            rows = score(res, cfg["vehicle"])
        except Exception as exc:  # a failed robot is reported, not hidden
            print(f"robot {i}: identification failed: {type(exc).__name__}: {exc}", flush=True)
            rows = []
        out.append((i, cfg, rows, time.perf_counter() - t0))
        print(f"robot {i} done in {out[-1][3]:.0f} s", flush=True)
        print_family(out[-1:], summary=False)  # as it comes (the sorted table follows)
    return out


def print_family(results, summary: bool = True) -> None:
    def worst(rows):
        errs = [abs(r["err"]) for r in rows if r["identified"]]
        return max(errs) if errs else 0.0

    cases = good = negatives = 0
    refused = [i for i, _, rows, _ in results if not rows]
    for i, cfg, rows, secs in sorted(results, key=lambda x: -worst(x[2]) if x[2] else -1e9):
        rate = 1.0 / cfg["scenarios"]["ident"]["sample_time_s"]
        print(
            f"\nrobot {i} ({rate:.0f} Hz, {secs:.0f} s): worst identified error {worst(rows):.2%}"
        )
        print(
            f"  {'param':8s} {'truth':>11s} {'estimate':>11s} {'error':>9s} {'z':>7s} cover ident"
        )
        for r in rows:
            print(
                f"  {r['name']:8s} {r['truth']:11.4g} {r['estimate']:11.4g} {r['err']:9.2%} "
                f"{r['z']:7.2f} "
                f"{'yes' if r['covers'] else 'NO ':5s} {'yes' if r['identified'] else '-'}"
            )
            if r["identified"]:
                cases += 1
                good += abs(r["err"]) <= 0.10 and r["covers"]
            negatives += r["negative"]
    if not summary:
        return
    share = good / cases if cases else float("nan")
    print(
        f"\nidentified cases within 10 % and inside their 95 % interval: {good}/{cases} "
        f"= {share:.1%} (floor >= 90 %)"
    )
    print(f"negative inertia/friction/drag estimates reported: {negatives} (floor 0)")
    # a refused robot reports nothing identified: it is neither a case nor a success
    print(f"robots refused (identification failed, no case counted): {len(refused)} {refused}")


def eps_sensitivity(base: dict) -> None:
    """Identify the default robot with the smooth-sign widths x1/3, x1, x3 of the truth."""
    ref = None
    for f in (1.0, 1 / 3, 3.0):
        v = VehicleParams.from_dict(base["vehicle"])
        assumed = dataclasses.replace(v, eps_d=v.eps_d * f, eps_s=v.eps_s * f)
        res = identify_robot(base, vehicle=assumed)
        est = {n: (res["rho"].get(n) or res["shape"].get(n)) for n in (*RHO_NAMES, *SHAPES)}
        if ref is None:
            ref = est
            continue
        print(f"\neps x {f:.3g}: change of each parameter identified at eps x 1, in its std errors")
        for n, e in ref.items():
            if e.get("identified") and e.get("std_error"):
                d = (est[n]["estimate"] - e["estimate"]) / e["std_error"]
                rel = est[n]["estimate"] / e["estimate"] - 1.0
                print(f"  {n:8s} {d:+8.2f} se  ({rel:+.3%})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--n", type=int, default=10, help="robots (>= 10 for the floor)")
    ap.add_argument("--seed", type=int, default=1, help="family seed")
    ap.add_argument(
        "--robots", type=int, nargs="+", help="only these robot indices (diagnosis; not the floor)"
    )
    ap.add_argument("--eps-sensitivity", action="store_true")
    ap.add_argument(
        "--overlay",
        nargs="+",
        metavar="YAML",
        help="config files merged into config/config.yaml as snakemake --configfile does",
    )
    args = ap.parse_args()
    base = yaml.safe_load((ROOT / "config" / "config.yaml").read_text())
    for path in args.overlay or []:
        base = merge(base, yaml.safe_load(Path(path).read_text()))
    if args.eps_sensitivity:
        eps_sensitivity(base)
        return
    print_family(run_family(args.robots or range(args.n), args.seed, base))


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
