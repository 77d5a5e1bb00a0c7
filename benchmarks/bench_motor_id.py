"""Benchmark of the motor identification (10): output error against ARX + logm.

For each default bench motor and each seed: a 2 s bench log at 10 kHz (the
``bench_excitation`` voltage, exact ZOH simulation, white current noise), fitted by

* ``fit_motor`` -- output error on the ZOH-exact model (the library's estimator), and
* ``arx_d2c_estimate`` -- ordinary least-squares ARX on the same estimation samples,
  converted to continuous time by the matrix logarithm (an independent estimator, the
  usual "discrete fit, then d2c" route).

Printed per motor: relative coefficient errors (median and worst), validation fit %,
the coverage of the 95 % intervals (per coefficient and joint) with the binomial
acceptance range, the spread of the standardised errors (should be about 1), the
residual tests, and the wall time per fit. Then the real F1TENTH log (if present).

Run::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_motor_id.py [--seeds 100]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from scipy import stats

from carfuse.ident.motor import (
    IdentificationError,
    arx_d2c_estimate,
    bench_excitation,
    fit_motor,
    nrmse_fit_percent,
    simulate_tf_zoh,
    truth_coefficients,
)
from carfuse.model.motor import MotorParams, simulate_bench_zoh

DT = 1e-4
N = 20000  # 2 s
VAL_FRACTION = 0.3
MOTORS = {
    # name: (params, amplitude [V], current noise std [A])
    "drive": (
        MotorParams(R=1.0, L=1.0e-3, K_m=0.01, K_b=0.01, J=1.0e-5, K_f=1.0e-5, gear_ratio=10),
        2.0,
        5e-3,
    ),
    "steer": (
        MotorParams(R=2.0, L=2.0e-3, K_m=0.02, K_b=0.02, J=2.0e-6, K_f=5.0e-6, gear_ratio=20),
        1.0,
        2e-3,
    ),
}
MIN_HOLD_S, MAX_HOLD_S = 5e-4, 0.2
DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def bench_log(p: MotorParams, amplitude: float, noise: float, seed: int):
    rng_v, rng_n = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
    v = bench_excitation(rng_v, N, DT, amplitude, MIN_HOLD_S, MAX_HOLD_S)
    i, _ = simulate_bench_zoh(p, v, DT)
    return v, i + noise * rng_n.standard_normal(N)


def run_motor(name: str, seeds: int) -> None:
    p, amp, noise = MOTORS[name]
    tc = truth_coefficients(p)
    keys = list(tc)
    n_est = N - int(round(VAL_FRACTION * N))
    rows = {"oe_err": [], "arx_err": [], "oe_fit": [], "arx_fit": [], "cover": [], "z": []}
    t_oe, t_arx, lb, xo = [], [], [], []
    arx_failed = 0
    for seed in range(seeds):
        v, y = bench_log(p, amp, noise, seed)
        t0 = time.perf_counter()
        f = fit_motor(v, y, DT, motor=name, validation_fraction=VAL_FRACTION)
        t_oe.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        a = arx_d2c_estimate(v[:n_est], y[:n_est], DT)
        t_arx.append(time.perf_counter() - t0)
        ci, se = f.ci95, f.standard_errors
        rows["oe_err"].append([abs(f.coefficients[k] - tc[k]) / tc[k] for k in keys])
        rows["cover"].append([ci[k][0] <= tc[k] <= ci[k][1] for k in keys])
        rows["z"].append([(f.coefficients[k] - tc[k]) / se[k] for k in keys])
        rows["oe_fit"].append(f.fit_percent_validation)
        lb.append(f.residuals["ljung_box_p"])
        xo.append(f.residuals["xcorr_fraction_outside_with_parameters"])
        if np.all(np.isfinite([a[k] for k in keys])) and a["a1"] > 0 and a["a0"] > 0:
            rows["arx_err"].append([abs(a[k] - tc[k]) / tc[k] for k in keys])
            # ARX model simulated from rest over the whole log, scored on the same tail
            yh = simulate_tf_zoh(a, v, DT)
            rows["arx_fit"].append(nrmse_fit_percent(y[n_est:], yh[n_est:]))
        else:
            arx_failed += 1
    oe_err, cover, z = np.array(rows["oe_err"]), np.array(rows["cover"]), np.array(rows["z"])
    lo, hi = stats.binom.ppf([0.025, 0.975], seeds, 0.95) / seeds
    print(f"\n== {name} motor: truth {', '.join(f'{k}={tc[k]:.6g}' for k in keys)}")
    print(
        f"   {seeds} seeds, {N} samples at {1 / DT:.0f} Hz, noise {noise * 1e3:.0f} mA, "
        f"amplitude {amp} V, holds {MIN_HOLD_S * 1e3:.1f} ms .. {MAX_HOLD_S:.2f} s"
    )
    print(f"   {'':24s}" + "".join(f"{k:>12s}" for k in keys))
    print(f"   {'OE   median rel err':24s}" + "".join(f"{x:12.2e}" for x in np.median(oe_err, 0)))
    print(f"   {'OE   max rel err':24s}" + "".join(f"{x:12.2e}" for x in np.max(oe_err, 0)))
    if rows["arx_err"]:
        arx_err = np.array(rows["arx_err"])
        print(
            f"   {'ARX  median rel err':24s}" + "".join(f"{x:12.2e}" for x in np.median(arx_err, 0))
        )
        print(f"   {'ARX  max rel err':24s}" + "".join(f"{x:12.2e}" for x in np.max(arx_err, 0)))
    print(f"   ARX+logm failed (unstable or no real log) on {arx_failed} of {seeds} seeds")
    print(
        f"   {'OE   95% CI coverage':24s}"
        + "".join(f"{x:12.2f}" for x in cover.mean(0))
        + f"   (binomial 95% range for {seeds} seeds: {lo:.2f}..{hi:.2f})"
    )
    print(f"   {'OE   std of z-scores':24s}" + "".join(f"{x:12.2f}" for x in z.std(0, ddof=1)))
    print(
        f"   OE joint coverage (all four intervals): {cover.all(1).mean():.2f}; "
        f"pooled per-coefficient {cover.mean():.3f}"
    )
    print(
        f"   validation fit %: OE min {min(rows['oe_fit']):.2f} "
        f"median {np.median(rows['oe_fit']):.2f}"
        + (
            f"; ARX min {min(rows['arx_fit']):.2f} median {np.median(rows['arx_fit']):.2f}"
            if rows["arx_fit"]
            else ""
        )
    )
    print(
        f"   residual tests: Ljung-Box p < 0.05 in {np.mean(np.array(lb) < 0.05):.2f} of seeds; "
        f"mean fraction of cross-correlation lags outside the band {np.mean(xo):.3f}"
    )
    print(
        f"   wall time per fit: OE median {np.median(t_oe) * 1e3:.0f} ms (max "
        f"{np.max(t_oe) * 1e3:.0f}), ARX+logm median {np.median(t_arx) * 1e3:.1f} ms"
    )


def noise_free() -> None:
    print("\n== noise-free logs (seed 0)")
    for name, (p, amp, _) in MOTORS.items():
        tc = truth_coefficients(p)
        v, _ = bench_log(p, amp, 0.0, 0)
        y, _ = simulate_bench_zoh(p, v, DT)
        f = fit_motor(v, y, DT)
        a = arx_d2c_estimate(v[:14000], y[:14000], DT)
        e_oe = max(abs(f.coefficients[k] - tc[k]) / tc[k] for k in tc)
        e_arx = max(abs(a[k] - tc[k]) / tc[k] for k in tc)
        print(f"   {name}: max rel err OE {e_oe:.1e}, ARX+logm {e_arx:.1e}")


def real_data() -> None:
    path = DATA / "f1tenth-frictionmaps" / "DS5" / "coreData.csv"
    if not path.exists():
        print(f"\n== real data: {path} absent, skipped")
        return
    import tempfile

    import yaml

    from carfuse.ident.motor import fit_motor_from_signals
    from carfuse.logs import import_csv_log, read_signals, uniform_segments

    # the F1TENTH profile's own import of the VESC telemetry, whole (gaps included)
    cfg = yaml.safe_load((Path(__file__).resolve().parents[1] / "config/f1tenth.yaml").read_text())
    spec = {"files": {"core": cfg["import"]["csv"]["ds5"]["files"]["core"]}}
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "core.mcap"
        import_csv_log(spec, cfg["topic_map"], bag, name="ds5_core", data_dir=path.parent)
        sig = read_signals(bag, cfg["topic_map"], ["drive_voltage", "drive_current"])
    segs = uniform_segments(sig, names=["drive_voltage", "drive_current"])
    est, val = segs[0], segs[1]
    dt = float(est["drive_voltage"]["t"].iloc[1])
    print(
        f"\n== real data {path.name} (F1TENTH VESC): {len(segs)} gap-free segments, resampled at "
        f"{1 / dt:.1f} Hz; estimation {len(est['drive_voltage'])} samples, validation "
        f"{len(val['drive_voltage'])}"
    )
    try:
        fit_motor_from_signals(
            est, "drive", source=path.name, validation_signals=val, fastest_time_constant_s=1e-3
        )
    except IdentificationError as exc:
        print(f"   second_order refused: {exc}")
    for d in (0, -1):
        t0 = time.perf_counter()
        f = fit_motor_from_signals(
            est,
            "drive",
            source=path.name,
            validation_signals=val,
            structure="first_order",
            input_delay_samples=d,
        )
        el = time.perf_counter() - t0
        c, se = f.coefficients, f.standard_errors
        print(
            f"   first_order, input delay {d:+d}: "
            + ", ".join(f"{k} = {c[k]:.4g} ± {se[k]:.2g}" for k in c)
            + f"; fit estimation {f.fit_percent_estimation:.1f} %, validation "
            f"{f.fit_percent_validation:.1f} %; "
            f"R = {f.model.physical['parameters']['R']['value']:.3g} ohm; "
            f"{len(f.warnings)} warnings; {el * 1e3:.0f} ms"
        )
        for w in f.warnings:
            print(f"      - {w}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=100)
    args = ap.parse_args()
    noise_free()
    for name in MOTORS:
        run_motor(name, args.seeds)
    real_data()


if __name__ == "__main__":
    main()
