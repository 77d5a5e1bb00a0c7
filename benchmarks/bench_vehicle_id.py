"""Monte-Carlo benchmark of the vehicle identification (issue 4 floors).

Prints, per scenario, for every parameter of ρ and the Stribeck shapes: the RMS
relative error over the seeds, the median reported relative standard error, the
fraction of seeds in which it is *identified* (and, of those, the largest error),
the coverage of the 95 % interval, the held-out re-simulation fit %, and timings.

Scenarios
    ``generator``   tests/test_ident_vehicle_simlog.py (smooth voltage steps; tachometer
                    GM error a = exp(-0.2/0.048 dt), stationary var 0.0242/(1-0.64);
                    potentiometer 1e-3 rad; currents 5/2 mA), held out: another seed.
    ``config``      the config's ``ident`` scenario through carfuse.sim.simulate (sharp
                    random voltage steps, the config's sensors), held out: the config's
                    ``ident_holdout`` re-simulated with carfuse.sim.resimulate; run with
                    the config's potentiometer noise and with 1e-3 rad.
    ``noise-free``  the config scenario with every sensor error off (the 0.5 % floor).
    ``straight``    straight driving (steering voltage 0): must raise IdentifiabilityError.

Run::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_vehicle_id.py --seeds 6
"""

from __future__ import annotations

import argparse
import copy
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from test_ident_vehicle_simlog import (  # noqa: E402
    TACH_BETA,
    TACH_STD,
    motor_models,
    simulate_log,
    voltage_resimulate,
)

from carfuse.ident.vehicle import (  # noqa: E402
    IdentifiabilityError,
    IdentifiabilityWarning,
    identify_vehicle,
    validate_resimulation,
)
from carfuse.model.vehicle import RHO_NAMES, VehicleParams  # noqa: E402
from carfuse.sim import resimulate, simulate  # noqa: E402

NAMES = [*RHO_NAMES, "Vs_d", "alpha_d", "Vs_s", "alpha_s"]


def _entries(res):
    return [(res["rho"] if n in res["rho"] else res["shape"])[n] for n in NAMES]


def _run(make_log, make_val, truth: VehicleParams, motors, seeds, settings=None):
    rows = {"err": [], "rse": [], "ident": [], "cov": [], "fit_w": [], "fit_d": [], "t_id": []}
    for sd in seeds:
        log = make_log(sd)
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", IdentifiabilityWarning)
            res = identify_vehicle(log, motors, truth, settings)
        rows["t_id"].append(time.perf_counter() - t0)
        ent = _entries(res)
        est = np.array([e["estimate"] for e in ent])
        ref = np.array([getattr(truth, n) for n in NAMES])
        se = np.array([e["std_error"] if e["std_error"] is not None else np.inf for e in ent])
        rows["err"].append(est / ref - 1)
        rows["rse"].append(se / np.abs(est))
        rows["ident"].append([e["identified"] for e in ent])
        rows["cov"].append(np.abs(est - ref) <= 1.96 * se)
        if make_val is not None:
            val = make_val(res, sd)
            rows["fit_w"].append(val["fit_percent_omega"])
            rows["fit_d"].append(val["fit_percent_delta"])
    return {k: np.array(v) for k, v in rows.items()}


def _report(title, r):
    err, rse, ident, cov = r["err"], r["rse"], r["ident"].astype(bool), r["cov"]
    n = err.shape[0]
    print(f"\n== {title}  ({n} seeds)")
    head = ("param", "rms err%", "med rse%", "ident", "max|err|% id", "cov95")
    print(f"{head[0]:8s} {head[1]:>9s} {head[2]:>9s} {head[3]:>6s} {head[4]:>13s} {head[5]:>6s}")
    for j, name in enumerate(NAMES):
        e_id = np.abs(err[ident[:, j], j])
        mx = f"{100 * e_id.max():.2f}" if e_id.size else "-"
        print(
            f"{name:8s} {100 * np.sqrt(np.mean(err[:, j] ** 2)):9.2f} "
            f"{100 * np.median(rse[:, j]):9.2f} {ident[:, j].mean():6.2f} {mx:>13s} "
            f"{cov[:, j].mean():6.2f}"
        )
    worst = [100 * np.max(np.abs(err[i][ident[i]])) if ident[i].any() else 0 for i in range(n)]
    print(f"max |error| of the identified parameters, per seed [%]: {np.round(worst, 2).tolist()}")
    if r["fit_w"].size:
        print(
            f"held-out fit %: omega1 min {r['fit_w'].min():.2f} "
            f"median {np.median(r['fit_w']):.2f}; "
            f"delta min {r['fit_d'].min():.2f} median {np.median(r['fit_d']):.2f}"
        )
    print(f"identify_vehicle wall time: median {np.median(r['t_id']):.2f} s")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--skip-config", action="store_true")
    args = ap.parse_args(argv)
    seeds = list(range(args.seeds))
    truth = VehicleParams()
    motors = motor_models()

    r = _run(
        lambda sd: simulate_log(truth, duration=60.0, seed=100 + sd, noise=True),
        lambda res, sd: validate_resimulation(
            res, simulate_log(truth, duration=30.0, seed=500 + sd), None, voltage_resimulate
        ),
        truth,
        motors,
        seeds,
        {"noise_std_tachometer": TACH_STD, "noise_corr_time_tachometer_s": 1.0 / TACH_BETA},
    )
    _report("generator, noisy (pot 1e-3 rad), tachometer GM error passed", r)

    if args.skip_config:
        return 0
    cfg = yaml.safe_load((ROOT / "config" / "config.yaml").read_text())
    p = VehicleParams.from_dict(cfg["vehicle"])

    def noise_settings(sensors):
        """What the pipeline passes from the noise stage: the tachometer's GM error."""
        tach = sensors["tachometer"]
        a, k2, T = float(tach["a"]), float(tach["k2"]), float(tach["reference_dt_s"])
        if k2 == 0:
            return {}
        return {
            "noise_std_tachometer": float(np.sqrt(k2 / (1 - a * a))),
            "noise_corr_time_tachometer_s": float(-T / np.log(a)),
        }

    def config_case(sensors, title, n_seeds):
        def make_log(sd):
            return simulate(
                cfg["scenarios"]["ident"], p, cfg["motors"], sensors, cfg["seed"] + 4 + 1000 * sd
            ).signals

        def make_val(res, sd):
            hold = simulate(
                cfg["scenarios"]["ident_holdout"],
                p,
                cfg["motors"],
                sensors,
                cfg["seed"] + 5 + 1000 * sd,
            ).signals
            return validate_resimulation(res, hold, cfg["motors"], resimulate)

        st = noise_settings(sensors)
        _report(title, _run(make_log, make_val, p, cfg["motors"], list(range(n_seeds)), st))

    clean = copy.deepcopy(cfg["sensors"])
    clean["tachometer"]["k2"] = 0.0
    clean["potentiometer"]["white_std"] = 0.0
    clean["current"]["drive"]["white_std"] = 0.0
    clean["current"]["steer"]["white_std"] = 0.0
    config_case(clean, "config ident scenario, noise-free", 1)
    pot0 = cfg["sensors"]["potentiometer"]["white_std"]
    config_case(cfg["sensors"], f"config ident scenario, config sensors (pot {pot0})", args.seeds)
    pot = copy.deepcopy(cfg["sensors"])
    pot["potentiometer"]["white_std"] = 1e-3
    config_case(pot, "config ident scenario, pot 1e-3 rad", args.seeds)

    straight = copy.deepcopy(cfg["scenarios"]["ident"])
    straight["inputs"]["steer_voltage"] = []
    log = simulate(straight, p, cfg["motors"], pot, cfg["seed"] + 4).signals
    try:
        identify_vehicle(log, cfg["motors"], p, noise_settings(pot))
        print("\n== straight line: NOT detected")
    except IdentifiabilityError as exc:
        print(f"\n== straight line: IdentifiabilityError on {list(exc.parameters)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
