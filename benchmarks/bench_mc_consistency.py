"""Run-averaged consistency of the fused filters per noise-model setting (issue 17).

On the ``paper`` scenario of ``config/config.yaml`` (simulated here with the config's
seed) and the noise stage's sensor models of a results directory (``--noise-dir``,
made by the pipeline), runs the Monte-Carlo shard (:func:`run_mc_shard`, batched,
base seed ``--base-seed``, default 1) for each setting (a JSON of ``FusionConfig``
fields over the config's ``estimators_config``) and prints, per setting: the fraction
of the instants whose ANEES (kf_full, rts; 4 dof) and ANIS (kf_full, 3 dof) lie in
their two-sided 95 % χ² band of ``--runs`` runs, the ANIS mean, the ANEES median over
k ≥ 10, and the in-band fractions of kf_observable's ANEES and ANIS (the issue's other floors).

Usage::

    .venv/bin/python benchmarks/bench_mc_consistency.py [--runs 100] [--base-seed 1]
        [--noise-dir results/noise] [--setting '{"accel_noise": "sampled"}' ...]

``wall_s`` is the setting's wall time for all runs (its cost per run: wall_s / runs).

Without ``--setting`` the settings of :mod:`carfuse.fusion.sampled_accel`'s table.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import time

import numpy as np
import yaml

_DEFAULT_SETTINGS = (
    {},
    {"tach_model": "continuous"},
    {"accel_noise": "sampled"},
    {"accel_noise": "sampled", "tach_model": "continuous"},
    {"accel_noise": "sampled", "tach_model": "continuous", "linearisation": "split"},
    {"accel_noise": "sampled", "tach_model": "sampled"},
    {"accel_noise": "sampled", "tach_model": "continuous", "relinearise_at": "smoothed"},
    {"accel_noise": "sampled", "tach_model": "continuous", "relinearise_at": "likelihood"},
    {"accel_noise": "sampled", "tach_model": "continuous", "linearisation": "navigation"},
    {"accel_noise": "sampled", "tach_model": "continuous", "average_A": False},
    {"relinearise_at": "smoothed"},
)


def _setup(noise_dir: str):
    from carfuse.fusion.noise_model import NoiseModel
    from carfuse.model.vehicle import VehicleParams
    from carfuse.sim import simulate
    from carfuse.stages.fusion import load_noise_dicts

    cfg = yaml.safe_load(open("config/config.yaml"))
    sc = cfg["scenarios"]["paper"]
    vp = VehicleParams.from_dict(cfg["vehicle"])
    sim = simulate(sc, vp, cfg["motors"], cfg["sensors"], int(cfg["seed"]), "paper")
    paths = {
        os.path.basename(p)[:-5]: p
        for p in glob.glob(os.path.join(noise_dir, "*.json"))
        if not p.endswith("metrics.json") and not p.endswith(".meta.json")
    }
    t = sim.signals["tachometer"]["t"].to_numpy(float)
    noise = NoiseModel.from_sensor_dicts(
        load_noise_dicts(paths),
        float(sc["sample_time_s"]),
        horizon_s=float(t[-1] - t[0]),
        **cfg["fusion"].get("noise_settings", {}),
    )
    return cfg, sim, vp, noise


def _row(cfg, sim, vp, noise, setting: dict, runs: int, base_seed: int = 1) -> str:
    from carfuse.fusion.montecarlo import aggregate_mc, consistency_series, run_mc_shard

    fc = {
        **cfg["fusion"]["estimators_config"],
        "estimators": ["kf_full", "kf_observable", "rts"],
        **setting,
    }
    t0 = time.perf_counter()
    sh = run_mc_shard(sim.signals, vp, noise, fc, cfg["sensors"], 0, runs, base_seed)
    m, _ = aggregate_mc([sh])
    cs = consistency_series([sh])
    med = {
        e: float(np.median(cs[cs.estimator == e].nees.to_numpy()[10:])) for e in ("kf_full", "rts")
    }
    p = "fusion.mc"
    return (
        f"{json.dumps(setting):70s} {m[f'{p}.kf_full.anees_in_bounds_fraction']:8.3f} "
        f"{m[f'{p}.rts.anees_in_bounds_fraction']:8.3f} "
        f"{m[f'{p}.kf_full.anis_in_bounds_fraction']:8.3f} {m[f'{p}.kf_full.anis_time_mean']:8.3f} "
        f"{med['kf_full']:7.2f} {med['rts']:7.2f} "
        f"{m.get(f'{p}.kf_observable.anees_in_bounds_fraction', np.nan):8.3f} "
        f"{m.get(f'{p}.kf_observable.anis_in_bounds_fraction', np.nan):8.3f} "
        f"{time.perf_counter() - t0:6.1f}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--base-seed", type=int, default=1, help="the shard's base seed")
    ap.add_argument("--noise-dir", default="results/noise")
    ap.add_argument("--setting", action="append", type=json.loads)
    a = ap.parse_args()
    cfg, sim, vp, noise = _setup(a.noise_dir)
    cols = ("ANEESkf", "ANEESrts", "ANIS_in", "ANIS_mu", "med_kf", "med_rts", "ANEESobs")
    head = " ".join(f"{c:>{7 if c.startswith('med') else 8}s}" for c in cols)
    print(f"{'setting':70s} {head} {'ANISobs':>8s} {'wall_s':>6s}")
    for s in a.setting or _DEFAULT_SETTINGS:
        print(_row(cfg, sim, vp, noise, s, a.runs, a.base_seed), flush=True)


if __name__ == "__main__":
    main()
