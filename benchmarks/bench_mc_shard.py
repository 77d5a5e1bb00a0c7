"""Per-run cost of a Monte-Carlo shard (issue 18), this checkout beside a baseline.

Times :func:`carfuse.fusion.montecarlo.run_mc_shard` (errors kept, as the rule
``fusion_mc`` runs it) in fresh processes on the paper scenario of a results
directory (``results/simulate/paper.mcap`` and the noise models, made by the
pipeline), after one warm-up run (numba caches, imports), alternating the two
sources ``--repeat`` times; prints the median milliseconds per run of each
(wall-clock, and the process's CPU time, which the other jobs on a shared machine
disturb less) and their ratios. Within each process both paths of a source that has
them are timed on the same seeds: the per-run reference (``batched=False``:
``redraw_sensors`` + ``run_estimators`` per seed) and the run-batched shard
(:mod:`carfuse.fusion.mc_batch`), and their ratio printed. The machine is shared and
noisy: compare within one run.

``--identity``: instead of timing, one shard of ``--runs`` seeds in each source, its
outputs (the rows and series JSON, the error array) compared by SHA-256 digest, and
(with a baseline) the largest relative difference |a − b|/max(|a|, |b|) of the error
array and of each JSON output (its worst entry named): the size of a change that
moves rounding. Both paths: the run-batched shard, then the per-run reference
(``run_estimators`` per seed, the fusion stage's own function).

``--breakdown``: one more process of this checkout's batched shard with wall-clock
timers around the functions where a run's time goes (the filter kernels and their
Python wrappers, the smoother, the NEES, the navigation splines, the error problem,
the scoring), printed as ms per run (nested: a caller's time includes its callees').

Usage::

    .venv/bin/python benchmarks/bench_mc_shard.py [--runs 20] [--repeat 3]
        [--baseline-src /work/main/src] [--workdir .] [--breakdown] [--identity]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]

# The paper log, its noise model and the campaign's estimators, as both snippets read them.
_SETUP = r"""
p = fusion_params(yaml.safe_load(open("config/config.yaml")))
sig, _ = sf.read_evaluation_log("results/simulate/paper.mcap", p)
veh = sf.load_vehicle(p, None)
noise = sf._noise_model(p, {s: f"results/noise/{s}.json" for s in sf.NOISE_SENSORS}, sig)
ecfg = dict(p["fusion"]["estimators_config"])
ecfg["estimators"] = list(p["fusion"]["mc"]["estimators"])
n = int(sys.argv[1])
"""

_CODE = (
    r"""
import json, sys, time, yaml
from carfuse.stages.params import fusion_params
from carfuse.stages import fusion as sf
from carfuse.fusion.montecarlo import run_mc_shard
"""
    + _SETUP
    + r"""kw = {"batched": False} if "batched" in run_mc_shard.__code__.co_varnames else {}
out = {}
for path, batched in (("per_run", False), ("batched", True)):
    if batched and not kw:
        break  # a source without the batched path
    if kw:
        kw["batched"] = batched
    run_mc_shard(sig, veh, noise, ecfg, p["sensors"], 0, 1, 1, keep_errors=True, **kw)  # warm-up
    t0, c0 = time.perf_counter(), time.process_time()
    run_mc_shard(sig, veh, noise, ecfg, p["sensors"], 1, 1 + n, 1, keep_errors=True, **kw)
    out[path] = (time.perf_counter() - t0) / n
    out[path + " cpu"] = (time.process_time() - c0) / n
print(json.dumps(out))
"""
)

# (module, function) pairs timed by --breakdown; a name a module does not have is skipped.
_BREAKDOWN = (
    r"""
import collections, functools, importlib, json, sys, time, yaml
from carfuse.stages.params import fusion_params
from carfuse.stages import fusion as sf
from carfuse.fusion.montecarlo import run_mc_shard
T, C = collections.Counter(), collections.Counter()
def wrap(modname, name):
    mod = importlib.import_module(modname)
    f = getattr(mod, name, None)
    if f is None:
        return None
    @functools.wraps(f)
    def g(*a, **k):
        t0 = time.perf_counter()
        try:
            return f(*a, **k)
        finally:
            T[name] += time.perf_counter() - t0
            C[name] += 1
    for m in list(sys.modules.values()):  # every module that imported the name
        if getattr(m, "__name__", "").startswith("carfuse") and getattr(m, name, None) is f:
            setattr(m, name, g)
    return g
for spec in sys.argv[2].split(","):
    wrap(*spec.split(":"))
"""
    + _SETUP
    + r"""run_mc_shard(sig, veh, noise, ecfg, p["sensors"], 0, 1, 1, keep_errors=True)  # warm-up
T.clear()
C.clear()
t0 = time.perf_counter()
run_mc_shard(sig, veh, noise, ecfg, p["sensors"], 1, 1 + n, 1, keep_errors=True)
T["(the shard)"] = time.perf_counter() - t0
C["(the shard)"] = n
print(json.dumps({k: [v / n, C[k] / n] for k, v in T.items()}))
"""
)
_TIMED = (
    "carfuse.fusion.mc_batch:navigate_runs",
    "carfuse.sim.sensors:redraw_navigation_sensors",
    "carfuse.fusion.estimators:_full_filters",
    "carfuse.fusion.estimators:_relinearised",
    "carfuse.fusion.estimators:build_error_problem",
    "carfuse.fusion.estimators:run_full_filter",
    "carfuse.fusion.estimators:_observable_estimate",
    "carfuse.fusion.estimators:_reduced_fq",
    "carfuse.fusion.estimators:_refuted_rows",
    "carfuse.fusion.estimators:nees",
    "carfuse.fusion.estimators:trajectory_metrics_arrays",
    "carfuse.fusion.estimators:_consistency",
    "carfuse.fusion.cdkf:run_cdkf",
    "carfuse.fusion.cdkf:_cdkf_kernel",
    "carfuse.fusion.cdkf:rts_smooth",
    "carfuse.fusion.cdkf:_checked_arrays",
    "carfuse.fusion.navigation:cumulative_integral",
    "carfuse.fusion.cdkf:discretize_error_model_sequence",
    "carfuse.fusion.montecarlo:error_rows",
    "carfuse.fusion.montecarlo:_accumulate_series",
)


# --identity: one shard's outputs (JSON-able part sorted, error array bytes) as a digest.
_IDENTITY = (
    r"""
import hashlib, json, sys, yaml
from carfuse.stages.params import fusion_params
from carfuse.stages import fusion as sf
from carfuse.fusion.montecarlo import run_mc_shard
"""
    + _SETUP
    + r"""kw = {"batched": sys.argv[3] == "batched"} if len(sys.argv) > 3 else {}
res = run_mc_shard(sig, veh, noise, ecfg, p["sensors"], 0, n, 1, keep_errors=True, **kw)
err = res.pop("errors")
if len(sys.argv) > 2:  # the outputs themselves, for the relative differences
    import numpy as np
    np.savez(sys.argv[2], values=err.values, t=err.t, json=json.dumps(res, sort_keys=True))
print(json.dumps({
    "json": hashlib.sha256(json.dumps(res, sort_keys=True).encode()).hexdigest(),
    "errors": hashlib.sha256(err.values.tobytes() + err.t.tobytes()).hexdigest(),
    "shape": list(err.values.shape),
}))
"""
)


def identity(srcs: dict[str, Path], runs: int, workdir: Path) -> None:
    """Print whether the sources' shard outputs (seeds [0, runs)), of the batched and of
    the per-run path, are byte-identical and, with two sources, the largest relative
    difference of each output."""
    for path in ("batched", "per_run"):
        print(f"{path}:")
        _identity(srcs, runs, workdir, path)


def _identity(srcs: dict[str, Path], runs: int, workdir: Path, mode: str) -> None:
    out, saved = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for k, src in srcs.items():
            path = Path(tmp) / f"{k}.npz"
            res = subprocess.run(
                [sys.executable, "-c", _IDENTITY, str(runs), str(path), mode],
                cwd=workdir,
                env=_env(src, k),
                capture_output=True,
                text=True,
            )
            if res.returncode != 0:
                sys.stderr.write(res.stderr[-3000:])
                raise SystemExit(f"the shard failed with {src}")
            out[k] = json.loads(res.stdout.strip().splitlines()[-1])
            with np.load(path) as z:
                saved[k] = (z["values"], z["t"], json.loads(str(z["json"])))
            print(f"  {k}: shard digest json {out[k]['json'][:16]}, errors {out[k]['errors'][:16]}")
    if len(out) == 2:
        same = out["this"] == out["baseline"]
        print(f"  shard outputs ({runs} seeds) byte-identical to the baseline: {same}")
        _print_rel_diffs(saved["this"], saved["baseline"])


def _leaves(obj, prefix=""):
    # (path, number) of every numeric leaf of a JSON-able tree
    if isinstance(obj, dict):
        for k in sorted(obj):
            yield from _leaves(obj[k], f"{prefix}/{k}")
    elif isinstance(obj, list | tuple):
        for i, v in enumerate(obj):
            yield from _leaves(v, f"{prefix}[{i}]")
    elif isinstance(obj, bool | type(None) | str):
        return
    else:
        yield prefix, float(obj)


def _rel(a, b) -> np.ndarray:
    # |a − b| / max(|a|, |b|), 0 where both are equal (NaN = NaN included)
    a, b = np.asarray(a, float), np.asarray(b, float)
    with np.errstate(invalid="ignore", divide="ignore"):
        d = np.abs(a - b) / np.maximum(np.abs(a), np.abs(b))
    return np.where((a == b) | (np.isnan(a) & np.isnan(b)), 0.0, d)


def _print_rel_diffs(this, base) -> None:
    """The largest relative difference of the error array and of each JSON output (by
    its top-level key, its worst leaf named)."""
    e, eb = this[0], base[0]
    scale = np.nanmax(np.abs(eb).reshape(-1, eb.shape[-1]), axis=0)  # per error component
    print(f"  error array: max relative difference {np.max(_rel(e, eb)):.3g} per entry, "
          f"{np.nanmax(np.abs(e - eb) / scale):.3g} of its component's largest |value| "
          f"(times: {np.max(_rel(this[1], base[1])):.3g})")  # fmt: skip
    la, lb = dict(_leaves(this[2])), dict(_leaves(base[2]))
    if la.keys() != lb.keys():
        print(f"  JSON outputs differ in their keys: {sorted(la.keys() ^ lb.keys())[:5]}")
        return
    worst: dict[str, tuple[float, str]] = {}
    for k in la:
        top = k.split("/")[1].split("[")[0]
        r = float(_rel(la[k], lb[k]))
        if r >= worst.get(top, (-1.0, ""))[0]:
            worst[top] = (r, k)
    for top, (r, k) in sorted(worst.items()):
        print(f"  {top:>24}: max relative difference {r:.3g}  ({k})")


def _env(src: Path, tag: str) -> dict[str, str]:
    env = dict(os.environ, PYTHONPATH=str(src), OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg")
    env["NUMBA_CACHE_DIR"] = f"/tmp/numba-bench-mc-{tag}"
    return env


def breakdown(src: Path, runs: int, workdir: Path) -> None:
    """Print where a batched run's time goes (ms per run, calls per run)."""
    res = subprocess.run(
        [sys.executable, "-c", _BREAKDOWN, str(runs), ",".join(_TIMED)],
        cwd=workdir,
        env=_env(src, "this"),
        capture_output=True,
        text=True,
    )
    if res.returncode != 0:
        sys.stderr.write(res.stderr[-3000:])
        raise SystemExit(f"the breakdown failed with {src}")
    t = json.loads(res.stdout.strip().splitlines()[-1])
    print(f"\nbreakdown of the batched shard ({runs} runs, wall-clock timers, nested):")
    for k, (ms, calls) in sorted(t.items(), key=lambda kv: -kv[1][0]):
        print(f"  {k:34s} {1e3 * ms:7.2f} ms per run  ({calls:.2f} calls per run)")


def per_run(src: Path, runs: int, workdir: Path, tag: str) -> dict[str, float]:
    res = subprocess.run(
        [sys.executable, "-c", _CODE, str(runs)],
        cwd=workdir,
        env=_env(src, tag),
        capture_output=True,
        text=True,
    )
    if res.returncode != 0:
        sys.stderr.write(res.stderr[-3000:])
        raise SystemExit(f"the shard failed with {src}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--baseline-src", type=Path, default=None)
    ap.add_argument("--workdir", type=Path, default=REPO)
    ap.add_argument("--breakdown", action="store_true", help="also time the parts of a run")
    ap.add_argument(
        "--identity",
        action="store_true",
        help="only compare one shard's outputs (--runs seeds) with the baseline's, byte by byte",
    )
    a = ap.parse_args()
    srcs = {"this": REPO / "src"}
    if a.baseline_src is not None:
        srcs["baseline"] = a.baseline_src
    if a.identity:
        identity(srcs, a.runs, a.workdir)
        return
    times: dict[str, list[float]] = {}
    for _ in range(a.repeat):
        for k, src in srcs.items():
            for path, v in per_run(src, a.runs, a.workdir, k).items():
                times.setdefault(f"{k} {path}", []).append(v)
    med = {k: statistics.median(v) for k, v in times.items()}
    for k, v in times.items():
        print(
            f"{k:>22}: {1e3 * med[k]:7.1f} ms per run (median of {[round(1e3 * x, 1) for x in v]})"
        )
    for clock in ("", " cpu"):  # wall-clock, then CPU time (less sensitive to the load)
        name = "CPU time" if clock else "wall"
        if f"this batched{clock}" in med:
            r = med[f"this per_run{clock}"] / med[f"this batched{clock}"]
            print(f"  {name}: batched vs per-run, same processes: {r:.2f}x  ({a.runs} runs)")
        if f"baseline per_run{clock}" in med:
            best = med.get(f"this batched{clock}", med[f"this per_run{clock}"])
            print(
                f"  {name}: this vs baseline per-run: {med[f'baseline per_run{clock}'] / best:.2f}x"
            )
        if f"baseline batched{clock}" in med and f"this batched{clock}" in med:
            r = med[f"baseline batched{clock}"] / med[f"this batched{clock}"]
            print(f"  {name}: batched, this vs baseline: {r:.2f}x")
    if a.breakdown:
        breakdown(REPO / "src", a.runs, a.workdir)


if __name__ == "__main__":
    main()
