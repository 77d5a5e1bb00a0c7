"""Where the smoother's over-confidence comes from (issue 17): three diagnostics.

On the ``paper`` scenario and the noise stage's models (as
``benchmarks/bench_mc_consistency.py``), for one ``--setting`` (FusionConfig fields
over ``estimators_config``), per Monte-Carlo run of base seed ``--base-seed``:

``--mode oracle`` (default)
    The setting's own final (relinearised) problem, and the same problem linearised at
    the midpoint of the navigation and the *true* error state (the simulator's truth:
    A's secant exact to O(δ³), i.e. no linearisation error left). Prints, for kf_full
    and rts of both, the fraction of instants whose ANEES lies in the two-sided 95 %
    band of χ²(runs·dof)/runs, the ANEES median over k ≥ 10, the mean z² in the
    eigen-directions of the estimate's covariance (smallest variance first; 1 if
    consistent) and the ANEES median in 12 time segments. If the oracle rows are
    consistent, the linearisation (the product terms δω₁·δθ_o) is the model error.
    ``rts_eq``: the smoother with its gain solved on the correlation matrix
    (:func:`carfuse.fusion.rts_reference.rts_equilibrated`), not the library's
    pseudo-inverse of P itself.
``--mode selfsim``
    The data drawn from the filter's *own* linear model (F_k, Q_k, C, R₂, x₀, P₀ of
    run 0's final problem, ``--runs`` draws, seeded): any inconsistency left is the
    filter's or the smoother's numerics.
``--sensors JSON``
    Overrides of the ``sensors`` config (e.g. ``'{"tachometer": {"k2": 2.42e-6}}'``);
    the filters then use the simulator's exact noise model of the modified sensors
    (:meth:`NoiseModel.from_sim_sensors`): switching one error source off at a time.

Usage::

    .venv/bin/python benchmarks/diag_consistency.py --runs 30 \\
        --setting '{"accel_noise": "sampled", "tach_model": "continuous",
                    "relinearise_at": "smoothed"}' [--mode selfsim] [--sensors '{...}']
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_mc_consistency import _setup  # noqa: E402


def _runs(cfg, sim, vp, noise, fc, runs: int, base_seed: int):
    """Per run: (final problem, its kf, problem builder, true error states, NEES basis M)."""
    from carfuse.fusion import estimators as E
    from carfuse.fusion.mc_batch import ShardTruth
    from carfuse.fusion.montecarlo import seed_for
    from carfuse.sim.sensors import redraw_navigation_sensors

    shared = ShardTruth(sim.signals)
    model = E._model_for({}, noise, fc)
    seeds = [seed_for(base_seed, s) for s in range(runs)]
    meas = redraw_navigation_sensors(shared.nav_truth, shared.dt, cfg["sensors"], seeds)
    for i in range(runs):
        sig = shared.run_signals(meas, i)
        nav = E._navigate(sig, vp, fc, model)
        nz, _ = E._derive_settings(sig, vp, fc, noise, nav)
        dxt = E.true_error_states_aligned(nav, shared.error_truth, model)
        M = E.nees_coordinates(E._nees_exclusions(fc, nz, model, dxt), model)
        problem_at = E._problem_builder(nav, vp, nz, fc, model, None)
        problem, kf, _ = E._checked_problem(problem_at, fc, True)
        yield problem, kf, problem_at, dxt, M


def _pinv_steps(kf) -> int:
    """Steps where rts_smooth's test (λ_min ≤ 1e-12 λ_max of P_{k+1|k}) takes the
    pseudo-inverse."""
    lam = np.linalg.eigvalsh(kf.P_pred[1:])
    return int(np.sum(lam[:, 0] <= 1e-12 * lam[:, -1]))


def _nees_z2(x, P, truth, M):
    """NEES (N,) and the z² per eigen-direction of P in M's coordinates (N, d)."""
    from carfuse.fusion.nees_kernel import nees

    e = (x - np.nan_to_num(truth)) @ M
    Pm = M.T @ P @ M
    w, V = np.linalg.eigh(Pm)
    z2 = np.einsum("kji,kj->ki", V, e) ** 2 / np.where(w > 0, w, np.nan)
    return nees(e, Pm)[0], z2


def _summary(name: str, nees_runs, z2_runs, dof: int) -> str:
    from carfuse.fusion.estimators import in_band_fraction

    a = np.mean(nees_runs, axis=0)
    runs = len(nees_runs)
    frac = in_band_fraction(a, np.full(a.size, dof), 0.95, runs)
    z = np.nanmean(np.asarray(z2_runs)[:, 10:], axis=(0, 1))
    seg = [float(np.median(a[s])) for s in np.array_split(np.arange(a.size), 12)]
    return (
        f"{name:11s} in band {frac:.3f}  median {np.median(a[10:]):6.2f}  "
        f"z2 {np.array2string(z, precision=2)}  segments {np.round(seg, 1).tolist()}"
    )


def oracle(cfg, sim, vp, noise, fc, runs: int, base_seed: int) -> None:
    """``--mode oracle`` (module docstring)."""
    from carfuse.fusion.cdkf import rts_smooth
    from carfuse.fusion.estimators import run_full_filter
    from carfuse.fusion.rts_reference import rts_equilibrated

    out: dict[str, tuple[list, list]] = {}
    dof, pinv = 0, []
    for _, kf, problem_at, dxt, M in _runs(cfg, sim, vp, noise, fc, runs, base_seed):
        kfo = run_full_filter(problem_at(np.nan_to_num(dxt)), fc, store=True)
        pinv.append(_pinv_steps(kf))
        ests = {
            "kf": (kf.x_filt, kf.P_filt),
            "rts": rts_smooth(kf),
            "rts_eq": rts_equilibrated(kf),
            "kf_oracle": (kfo.x_filt, kfo.P_filt),
            "rts_oracle": rts_smooth(kfo),
            "rts_eq_orac": rts_equilibrated(kfo),
        }
        for name, (x, P) in ests.items():
            v, z2 = _nees_z2(x, P, dxt, M)
            out.setdefault(name, ([], []))[0].append(v)
            out[name][1].append(z2)
        dof = M.shape[1]
    steps = kf.F.shape[0]
    print(f"rts_smooth's pseudo-inverse steps per run: median {np.median(pinv):.0f} of {steps}")
    for name, (v, z2) in out.items():
        print(_summary(name, v, z2, dof), flush=True)


def selfsim(cfg, sim, vp, noise, fc, runs: int, base_seed: int) -> None:
    """``--mode selfsim`` (module docstring)."""
    from carfuse.fusion.cdkf import rts_smooth
    from carfuse.fusion.estimators import run_full_filter
    from carfuse.fusion.rts_reference import rts_equilibrated

    problem, _, _, dxt, M = next(_runs(cfg, sim, vp, noise, fc, 1, base_seed))
    F, Q = problem.discrete(fc.average_A)
    N, n = problem.Y.shape[0], problem.n
    LQ = np.array([_sqrt_psd(q) for q in Q])
    L0 = _sqrt_psd(problem.P0)
    R = np.broadcast_to(problem.r_diag, problem.Y.shape)
    rng = np.random.default_rng(base_seed)
    out: dict[str, tuple[list, list]] = {"kf": ([], []), "rts": ([], []), "rts_eq": ([], [])}
    for _ in range(runs):
        x = np.empty((N, n))
        x[0] = problem.x0 + L0 @ rng.standard_normal(n)
        for k in range(N - 1):
            x[k + 1] = F[k] @ x[k] + LQ[k] @ rng.standard_normal(n)
        p = copy.copy(problem)
        y = x @ problem.C.T + np.sqrt(R) * rng.standard_normal(R.shape)
        p.Y = np.where(np.isfinite(problem.Y), y, np.nan)
        kf = run_full_filter(p, fc, store=True)
        ests = {"kf": (kf.x_filt, kf.P_filt), "rts": rts_smooth(kf), "rts_eq": rts_equilibrated(kf)}
        for name, (xe, P) in ests.items():
            v, z2 = _nees_z2(xe, P, x, M)
            out[name][0].append(v)
            out[name][1].append(z2)
    for name, (v, z2) in out.items():
        print(_summary(f"self {name}", v, z2, M.shape[1]), flush=True)


def _sqrt_psd(A: np.ndarray) -> np.ndarray:
    """L with L Lᵀ = A for a symmetric positive semi-definite A (eigenvalues clipped at 0)."""
    w, V = np.linalg.eigh(0.5 * (A + A.T))
    return V * np.sqrt(np.clip(w, 0.0, None))


def main() -> None:
    from carfuse.fusion.estimators import FusionConfig
    from carfuse.fusion.noise_model import NoiseModel

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--base-seed", type=int, default=1)
    ap.add_argument("--noise-dir", default="results/noise")
    ap.add_argument("--setting", type=json.loads, default={})
    ap.add_argument("--mode", choices=("oracle", "selfsim"), default="oracle")
    ap.add_argument("--sensors", type=json.loads, default=None)
    a = ap.parse_args()
    cfg, sim, vp, noise = _setup(a.noise_dir)
    if a.sensors:
        for key, val in a.sensors.items():
            cfg["sensors"][key].update(val)
        dt = float(cfg["scenarios"]["paper"]["sample_time_s"])
        settings = cfg["fusion"].get("noise_settings", {})
        noise = NoiseModel.from_sim_sensors(cfg["sensors"], dt, **settings)
    fields = {**cfg["fusion"]["estimators_config"], "estimators": ["kf_full", "rts"]}
    fc = FusionConfig.from_dict({**fields, **a.setting})
    t0 = time.perf_counter()
    print(f"setting {json.dumps(a.setting)} sensors {json.dumps(a.sensors)} runs {a.runs}")
    (oracle if a.mode == "oracle" else selfsim)(cfg, sim, vp, noise, fc, a.runs, a.base_seed)
    print(f"wall {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
