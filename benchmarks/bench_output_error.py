"""Cost and honesty of the output-error refinement (carfuse.ident.output_error, issue 16).

Prints, on the config's ``ident`` scenario (simulated through carfuse.sim.simulate
with the config's sensors; the config's motors as the motor model, so no motor-ID
error enters):

1. per row type (drive, steering): the CPU time of one Jacobian by forward
   sensitivities (:meth:`_Problem.jacobian`) against one by forward differences
   (:meth:`_Problem.jacobian_fd`, the former method) and their ratio, with the largest
   column-relative difference; the RK4 substeps chosen (``h ρ ≤ 0.5``) and the
   integration error against 8x as many substeps, next to the tachometer std;
2. per seed: the CPU time of :func:`carfuse.ident.vehicle.identify_vehicle` with and
   without the output error, and for every ρ of (9) its error, z-score against the
   reported standard error and whether the 95 % interval covers; at the end the
   coverage over all seeds and ρ, with its binomial 3σ band around 0.95.

The machine is shared and noisy: compare within one run; nothing is asserted.

Run::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_output_error.py --seeds 3
"""

from __future__ import annotations

import argparse
import copy
import math
import time
import warnings
from pathlib import Path

import numpy as np
import yaml

from carfuse.ident import output_error as oe
from carfuse.ident.vehicle import (
    RHO_NAMES,
    VehicleIdSettings,
    identify_vehicle,
    motor_electrics,
    prepare_log,
)
from carfuse.model.vehicle import VehicleParams
from carfuse.sim import sim_sensor_errors, simulate

REPO = Path(__file__).resolve().parents[1]


def _setup(seed_offset: int):
    cfg = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    truth = VehicleParams.from_dict(cfg["vehicle"])
    sc = cfg["scenarios"]["ident"]
    sig = simulate(sc, truth, cfg["motors"], cfg["sensors"], cfg["seed"] + seed_offset, "ident")
    dt = float(sc["sample_time_s"])
    gm = sim_sensor_errors(cfg["sensors"], dt)["tachometer"].components[0]
    noise = {
        "noise_std_tachometer": gm.stationary_var**0.5,
        "noise_corr_time_tachometer_s": 1.0 / gm.beta_per_s,
    }
    return cfg, truth, sig.signals, noise, dt


def _cpu(fn):
    t0 = time.process_time()
    out = fn()
    return out, time.process_time() - t0


def jacobians(seed_offset: int) -> None:
    cfg, truth, signals, noise, dt = _setup(seed_offset)
    lg = prepare_log(signals, cfg["motors"], VehicleIdSettings(), "ident")
    geom = [truth.r, truth.L, truth.a, truth.b]
    a = math.exp(-dt / noise["noise_corr_time_tachometer_s"])
    print("1. Jacobian and integration (at the truth, 60 s log)")
    for side, names, eps, nz in (
        ("drive", oe.OE_DRIVE, truth.eps_d, (noise["noise_std_tachometer"], a)),
        ("steer", (*oe.OE_STEER, "eps_s"), truth.eps_s, (1e-4, 0.0)),
    ):
        th = np.array([getattr(truth, n) for n in names])
        seg = int(round(VehicleIdSettings().oe_segment_s / dt))
        mot = motor_electrics(cfg["motors"], side)
        prob = oe._Problem(side, [lg], th, eps, geom, nz, seg, mot, None, 10.0)
        z = prob.pack(th, oe._initial_states(side, prob.logs, prob.segs))
        prob.jacobian(z)  # compile
        J, t_a = _cpu(lambda: prob.jacobian(z))  # noqa: B023
        Jf, t_f = _cpu(lambda: prob.jacobian_fd(z, 1e-7))  # noqa: B023
        rel = np.abs(J - Jf).max(axis=0) / np.maximum(np.abs(Jf).max(axis=0), 1e-12)
        y = prob.simulate(z)[0]
        n = prob.n_sub
        prob.n_sub = 8 * n
        ref = prob.simulate(z)[0]
        ok = np.isfinite(ref)
        err = y[ok] - ref[ok]
        print(
            f"  {side:5s} J {J.shape}: sensitivities {t_a:.3f} s, forward differences "
            f"{t_f:.3f} s, ratio {t_f / t_a:.1f}x; max column-relative difference "
            f"{rel.max():.1e}; substeps {n} (stiffness {prob.stiffness(th):.0f} 1/s), "
            f"integration error max {np.max(np.abs(err)):.1e} rms "
            f"{np.sqrt(np.mean(err**2)):.1e} (tachometer std {noise['noise_std_tachometer']:.3f})"
        )


def seeds(offsets) -> None:
    print("2. identify_vehicle per seed (errors [%], z = error / reported std error)")
    covered, total = 0, 0
    for off in offsets:
        cfg, truth, signals, noise, _ = _setup(off)
        motors = copy.deepcopy(cfg["motors"])
        base = {**noise, "on_unidentifiable": "warn"}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            identify_vehicle(signals, motors, truth, base)  # imports and compiles
            _, t_ls = _cpu(lambda: identify_vehicle(signals, motors, truth, base))  # noqa: B023
            res, t_oe = _cpu(
                lambda: identify_vehicle(signals, motors, truth, {**base, "output_error": True})  # noqa: B023
            )
        row = []
        for n in RHO_NAMES:
            e, ref = res["rho"][n], getattr(truth, n)
            ci = e["ci95"]
            cov = ci is not None and ci[0] <= ref <= ci[1]
            covered += cov
            total += 1
            z = (e["estimate"] - ref) / e["std_error"] if e["std_error"] else float("nan")
            row.append(
                f"{n} {100 * (e['estimate'] / ref - 1):+.2f} z{z:+.1f}{'' if cov else '!'}"
                f"{'' if e['identified'] else '(n.i.)'}"
            )
        print(f"  seed +{off}: CPU {t_ls:.1f} s LS only, {t_oe:.1f} s with output error")
        print("    " + "; ".join(row))
    band = 3 * math.sqrt(0.05 * 0.95 / total)
    print(
        f"  coverage of the 95 % intervals: {covered}/{total} = {covered / total:.3f} "
        f"(0.95 +- {band:.3f} at 3 sigma; '!' = not covered, n.i. = not identified)"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--seeds", type=int, default=3, help="seeded ident logs (seed offsets 4, 21, ...)"
    )
    args = ap.parse_args()
    jacobians(4)
    seeds([4, *range(21, 20 + args.seeds)][: args.seeds])


if __name__ == "__main__":
    main()
