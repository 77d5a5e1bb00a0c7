"""µs per step of :func:`carfuse.fusion.cdkf.run_cdkf`, this checkout beside a baseline.

The calls are those :func:`carfuse.fusion.estimators.run_estimators` makes (every
estimator of ``config/config.yaml``, initial state from the truth) on two synthetic
kinematic logs of the paper's vehicle and sensors: the *long* log (``--hours`` of
100 Hz, default 0.1 h = 36,000 steps) and the *paper* log (20 s at the paper's
T = 0.048 s, 417 steps). They are recorded once, in this process, and replayed in
fresh processes of each source (this checkout, and ``--baseline-src``), alternating
``--repeat`` times; each process warms up (numba caches) and keeps the shortest CPU time
of ``--inner`` replays. Printed: µs per filter step (the calls' steps summed) of each
source, the median over its processes, and the ratio.

``--parts``: one more process of this checkout splitting a step of the long log's first
call into the Python wrapper (the argument checks), the compiled kernel with and without
the stored P and F, the closed-form discretisation alone
(``discretize_error_model_sequence``'s compiled loop) and the kernel on those
precomputed F_k, Q_k (predict and update alone).

Usage::

    .venv/bin/python benchmarks/bench_cdkf_step.py [--hours 0.1] [--repeat 3]
        [--baseline-src /work/main/src] [--parts]
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

_RECORD = r"""
import pickle, sys, yaml
import carfuse.fusion.cdkf as cd
from carfuse.fusion.estimators import run_estimators
from carfuse.fusion.noise_model import NoiseModel
from carfuse.fusion.synthetic import KinematicProfile, kinematic_log
from carfuse.model.vehicle import VehicleParams

duration, T, out = float(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
cfg = yaml.safe_load(open("config/config.yaml"))
vehicle = VehicleParams.from_dict(cfg["vehicle"])
log = kinematic_log(vehicle, KinematicProfile(), duration, T, cfg["sensors"], seed=1, fine_dt=T / 4)
noise = NoiseModel.from_sim_sensors(cfg["sensors"], T, **cfg["fusion"]["noise_settings"])
ecfg = {**cfg["fusion"]["estimators_config"], "initial_state": "truth"}
calls, orig = [], cd.run_cdkf
def rec(*a, **k):
    calls.append((a, k))
    return orig(*a, **k)
for m in list(sys.modules.values()):  # every module that imported run_cdkf
    if getattr(m, "__name__", "").startswith("carfuse") and getattr(m, "run_cdkf", None) is orig:
        setattr(m, "run_cdkf", rec)
run_estimators(log, vehicle, noise, ecfg)
pickle.dump(calls, open(out, "wb"))
"""

_TIME = r"""
import json, pickle, sys, time
import numpy as np
from carfuse.fusion.cdkf import run_cdkf
calls = pickle.load(open(sys.argv[1], "rb"))
inner = int(sys.argv[2])
steps = sum(np.asarray(a[0]).size for a, _ in calls)
for a, k in calls:
    run_cdkf(*a, **k)  # warm-up
best = float("inf")
for _ in range(inner):
    c0 = time.process_time()
    for a, k in calls:
        run_cdkf(*a, **k)
    best = min(best, time.process_time() - c0)
print(json.dumps({"us_per_step": best / steps * 1e6, "steps": steps, "calls": len(calls)}))
"""

_PARTS = r"""
import json, pickle, sys, time
import numpy as np
import carfuse.fusion.cdkf as cd
from carfuse.fusion import closed_form as cf
calls = pickle.load(open(sys.argv[1], "rb"))
inner = int(sys.argv[2])
a, k = calls[0]
ar1 = k.get("odometry_model", "continuous") == "ar1_linear"
def best(fn):
    fn()
    b = float("inf")
    for _ in range(inner):
        c0 = time.process_time()
        fn()
        b = min(b, time.process_time() - c0)
    return b
def kernel_args(store, fq=None):
    t, rows, cols, vals, S, H, rd, Y, x0, P0, qd = cd._checked_arrays(*a[:9], k.get("qd_add"))
    n = x0.size
    Fpre, Qpre = cd._checked_fq(fq, t.size, n)
    blocks, st, fpat, kst = cd._run_structure(
        rows, cols, S, True, k.get("odometry_model", "continuous"), fq)
    pat = fpat if fq is None else cd._f_pattern(rows, cols, n, Fpre)
    return (t, rows, cols, vals, S, qd, H, rd, Y, x0, P0, store, store, True, blocks,
            st is not None, kst, fq is not None, Fpre, Qpre, np.inf, 0, *pat,
            cd._outputs(t.size, n, store, store), (0.0,) * (-(-n // 4)))
t = np.asarray(a[0], float)
N = t.size
out = {"steps": N}
out["run_cdkf"] = best(lambda: cd.run_cdkf(*a, **k))
out["argument checks"] = best(lambda: cd._checked_arrays(*a[:9], k.get("qd_add")))
ka = kernel_args(True)
out["kernel, P and F stored"] = best(lambda: cd._cdkf_kernel(*ka))
kn = kernel_args(False)
out["kernel, nothing stored"] = best(lambda: cd._cdkf_kernel(*kn))
S = np.asarray(a[3], float)
st = cd._odometry_structure(a[2], S, ar1)
vals = np.asarray(a[1], float)
v = np.ascontiguousarray(0.5 * (vals[1:] + vals[:-1]))
h = np.diff(t)
F = np.zeros((N - 1, S.shape[0], S.shape[0]))
Q = np.zeros_like(F)
sd = np.ascontiguousarray(np.diag(S))
gx, gw = cf._GL_X, cf._GL_W
out["discretisation alone"] = best(lambda: cf._discretize_seq(st, v, sd, h, F, Q, gx, gw))
qd = k.get("qd_add")
qd = np.zeros((N - 1, S.shape[0])) if qd is None else np.asarray(qd, float)
idx = np.arange(S.shape[0])
Q[:, idx, idx] += qd
kq = kernel_args(False, (F, Q))
out["kernel on given F, Q, nothing stored"] = best(lambda: cd._cdkf_kernel(*kq))
print(json.dumps(out))
"""


def _run(code: str, src: Path, *args: str) -> dict:
    env = dict(os.environ, PYTHONPATH=str(src), OPENBLAS_NUM_THREADS="1")
    # a numba cache of its own per source: the same file names, other code
    env["NUMBA_CACHE_DIR"] = str(Path(tempfile.gettempdir()) / f"numba-bench-{abs(hash(src))}")
    res = subprocess.run(
        [sys.executable, "-c", code, *args], cwd=REPO, env=env, capture_output=True, text=True
    )
    if res.returncode:
        sys.exit(f"{src}: failed\n{res.stderr[-3000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hours", type=float, default=0.1, help="length of the long log [h]")
    ap.add_argument("--repeat", type=int, default=3, help="processes per source")
    ap.add_argument("--inner", type=int, default=5, help="replays per process (best kept)")
    ap.add_argument("--baseline-src", type=Path, default=None)
    ap.add_argument("--parts", action="store_true", help="split a step (this checkout)")
    args = ap.parse_args()
    this = REPO / "src"
    srcs = {"this": this}
    if args.baseline_src is not None:
        srcs["baseline"] = args.baseline_src
    with tempfile.TemporaryDirectory() as tmp:
        logs = {"long": (3600.0 * args.hours, 0.01), "paper": (20.0, 0.048)}
        files = {}
        for name, (dur, T) in logs.items():
            files[name] = str(Path(tmp) / f"{name}.pkl")
            env = dict(os.environ, PYTHONPATH=str(this), OPENBLAS_NUM_THREADS="1")
            subprocess.run(
                [sys.executable, "-c", _RECORD, str(dur), str(T), files[name]],
                cwd=REPO, env=env, check=True,
            )  # fmt: skip
        for name, path in files.items():
            with open(path, "rb") as f:
                ncalls = len(pickle.load(f))
            times = {s: [] for s in srcs}
            for _ in range(args.repeat):
                for s, src in srcs.items():
                    times[s].append(_run(_TIME, src, path, str(args.inner))["us_per_step"])
            med = {s: statistics.median(v) for s, v in times.items()}
            print(
                f"{name} log ({ncalls} run_cdkf calls), µs per step "
                f"(CPU, median of {args.repeat} processes):"
            )
            for s, v in times.items():
                print(f"  {s:9s} {med[s]:6.2f}   ({', '.join(f'{x:.2f}' for x in v)})")
            if "baseline" in med:
                print(f"  baseline/this {med['baseline'] / med['this']:.2f}")
        if args.parts:
            p = _run(_PARTS, this, files["long"], str(args.inner))
            n = p.pop("steps")
            print(f"parts of the long log's first call (this checkout), µs per step of {n}:")
            for key, val in p.items():
                print(f"  {key:40s} {val / n * 1e6:6.3f}")


if __name__ == "__main__":
    main()
