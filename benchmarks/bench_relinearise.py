"""Relinearisation passes: per-pass moves, pass counts, accuracy and cost (issues 13, 18).

For each log (``--hours`` of the kinematic 100 Hz run of ``bench_long_log.py``, and
``--paper`` for the paper scenario simulated with the config's seed, fused with the
sensors' declared noise models) and each
iteration (``fixed_point``: the filtered midpoint fixed point; ``gauss_newton``: the
iterated filter; ``smoothed``: the Gauss–Newton RTS smoother), prints per pass the
change of A's linearisation point on each state A depends on, in each instant's own
σ: its RMS over the instants (the convergence test,
:func:`carfuse.fusion.estimators._relinearise_converged`), its maximum, and the
former test's statistic (the maximum over instants divided by σ at the log's end);
then the passes the test takes at ``relinearise_tol`` and, with ``--accuracy``, the
kf_full/rts position and heading RMS and the CPU seconds of ``run_estimators``
(odometry, kf_full, rts; no observability) under each setting.

Run::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_relinearise.py \
        --hours 0.02 0.1 --passes 8 [--paper] [--accuracy]
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from carfuse.fusion import estimators as E  # noqa: E402
from carfuse.fusion.noise_model import NoiseModel  # noqa: E402
from carfuse.fusion.synthetic import KinematicProfile, kinematic_log  # noqa: E402
from carfuse.model.vehicle import VehicleParams  # noqa: E402

_SETTINGS = {
    "fixed_point": {"relinearise_at": "filtered", "relinearise_method": "fixed_point"},
    "gauss_newton": {"relinearise_at": "filtered", "relinearise_method": "gauss_newton"},
    "smoothed": {"relinearise_at": "smoothed"},
}


def _kinematic(cfg: dict, hours: float):
    sensors, T = cfg["sensors"], 0.01
    vehicle = VehicleParams.from_dict(cfg["vehicle"])
    log = kinematic_log(vehicle, KinematicProfile(), 3600.0 * hours, T, sensors, seed=1,
                        fine_dt=T / 4)  # fmt: skip
    noise = NoiseModel.from_sim_sensors(sensors, T, **cfg["fusion"]["noise_settings"])
    ecfg = {**cfg["fusion"]["estimators_config"], "initial_state": "truth"}
    return f"kinematic {hours:g} h", log, vehicle, noise, ecfg


def _paper(cfg: dict):
    """The paper scenario (config seed), fused with the sensors' declared noise models."""
    from carfuse.sim import simulate

    sc = cfg["scenarios"]["paper"]
    vehicle = VehicleParams.from_dict(cfg["vehicle"])
    sim = simulate(sc, vehicle, cfg["motors"], cfg["sensors"], int(cfg["seed"]), "paper")
    T = float(sc["sample_time_s"])
    noise = NoiseModel.from_sim_sensors(cfg["sensors"], T, **cfg["fusion"]["noise_settings"])
    return "paper", sim.signals, vehicle, noise, dict(cfg["fusion"]["estimators_config"])


def _captured(log, vehicle, noise, ecfg):
    """The navigation-linearised problem, its ``rebuild`` and the FusionConfig."""
    cap = {}

    def spy(problem, rebuild, c):
        cap.update(p=problem, rb=rebuild, cfg=c)
        raise _Stop

    orig, E._relinearised = E._relinearised, spy
    try:
        E.run_estimators(log, vehicle, noise, {**ecfg, "estimators": ["kf_full"],
                                               "observability": False})  # fmt: skip
    except _Stop:
        pass
    finally:
        E._relinearised = orig
    return cap["p"], cap["rb"], cap["cfg"]


class _Stop(Exception):
    pass


def _passes(problem, rebuild, cfg, name: str, n: int):
    """Per-pass (rms, max, former) statistics of one iteration, n passes."""
    idx, smooth = E._lin_indices(problem), name == "smoothed"
    kf = E.run_full_filter(problem, cfg, store=True)
    x = E.rts_smooth(kf)[0] if smooth else kf.x_filt
    rows = []
    for _ in range(n):  # the passes of E._relinearised / E._gauss_newton_passes
        if name == "fixed_point":
            new, P = E._estimate(rebuild(x), cfg, False)
        else:
            jac = rebuild(2.0 * x)
            shift = E._gauss_newton_shift(rebuild(x), jac, x, cfg, kf.F)
            jac.Y = jac.Y - shift @ jac.C.T
            kf = E.run_full_filter(jac, cfg, store=True)
            z, P = E.rts_smooth(kf) if smooth else (kf.x_filt, kf.P_filt)
            new = z + shift
        r = E.relinearise_moves(new, x, P, idx)
        sd_end = np.sqrt(np.maximum(np.diag(P[-1])[idx], 0.0))
        former = np.max(np.abs(new[:, idx] - x[:, idx]), axis=0) / sd_end
        rows.append((np.sqrt(np.mean(r * r, axis=0)), r.max(axis=0), former))
        x = new
    return rows


def _report(label, log, vehicle, noise, ecfg, n, tol, accuracy):
    problem, rebuild, cfg = _captured(log, vehicle, noise, ecfg)
    names = [s for s in E._LIN_STATES if s in problem.model.index]
    print(f"== {label}: N = {problem.t.size}, states {names}")
    for name in _SETTINGS:
        c = replace(cfg, **_SETTINGS[name])
        t0 = time.process_time()
        rows = _passes(problem, rebuild, c, name, n)
        dt = time.process_time() - t0
        took = next((p + 1 for p, r in enumerate(rows) if np.all(r[0] <= tol)), None)
        print(f"-- {name}: {n} passes in {dt:.1f} s CPU; the test (RMS <= {tol:g}) "
              f"accepts pass {took if took else f'> {n}'}")  # fmt: skip
        for p, (rms, mx, former) in enumerate(rows, 1):
            print(f"  pass {p:2d} rms {np.round(rms, 4)} max {np.round(mx, 3)} "
                  f"former {np.round(former, 3)}")  # fmt: skip
    if accuracy:
        base = {**ecfg, "estimators": ["odometry", "kf_full", "rts"], "observability": False}
        for name, over in _SETTINGS.items():
            t0 = time.process_time()
            m = E.run_estimators(log, vehicle, noise, {**base, **over})[1]
            dt = time.process_time() - t0
            keys = sorted(k for k in m if k.endswith(("_rms_m", "_rms_rad")) or "passes" in k)
            short = {k.split(".", 1)[1]: round(float(m[k]), 4) for k in keys}
            print(f"-- {name}: run_estimators {dt:.1f} s CPU {short}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--hours", type=float, nargs="*", default=[0.02, 0.1])
    ap.add_argument("--passes", type=int, default=8)
    ap.add_argument("--paper", action="store_true", help="also the paper scenario")
    ap.add_argument("--accuracy", action="store_true", help="also accuracy and cost")
    args = ap.parse_args()
    cfg = yaml.safe_load((ROOT / "config" / "config.yaml").read_text())
    tol = cfg["fusion"]["estimators_config"].get("relinearise_tol") or 0.1
    logs = [_kinematic(cfg, h) for h in args.hours]
    if args.paper:
        logs.append(_paper(cfg))
    for label, log, vehicle, noise, ecfg in logs:
        _report(label, log, vehicle, noise, ecfg, args.passes, tol, args.accuracy)


if __name__ == "__main__":
    main()
