"""The observability analysis on a long log, this checkout beside a baseline (issue 18).

In a fresh process per source (``PYTHONPATH`` set to it), the same kinematic log
(:func:`carfuse.fusion.synthetic.kinematic_log`, the config's sensors, ``--hours`` at
``--rate-hz``) goes through :func:`carfuse.fusion.estimators.run_estimators` with the
full filter and the observability analysis; the arguments of
:func:`carfuse.fusion.observability.analyse_observability` are kept and the analysis
timed ``--repeat`` more times on them (after the run's own call: numba caches loaded).
Sources alternate ``--rounds`` times. Prints each source's median seconds (wall and
CPU) and their ratio, then the reports compared: the ranks and the named unobservable
directions must be equal, every other number's largest relative difference
|a − b| / max(|a|, |b|) is printed with its key.

Run::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_observability.py \\
        --hours 0.1 --baseline-src /work/main/src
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

REPO = Path(__file__).resolve().parents[1]

_CODE = r"""
import json, sys, time, yaml
from carfuse.fusion import estimators as E
from carfuse.fusion.noise_model import NoiseModel
from carfuse.fusion.synthetic import KinematicProfile, kinematic_log
from carfuse.model.vehicle import VehicleParams
hours, rate, repeat, out = float(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
cfg = yaml.safe_load(open("config/config.yaml"))
T = 1.0 / rate
vehicle = VehicleParams.from_dict(cfg["vehicle"])
log = kinematic_log(vehicle, KinematicProfile(), 3600.0 * hours, T, cfg["sensors"], seed=1,
                    fine_dt=T / 4)
noise = NoiseModel.from_sim_sensors(cfg["sensors"], T, **cfg["fusion"]["noise_settings"])
ecfg = {**cfg["fusion"]["estimators_config"], "initial_state": "truth",
        "estimators": ["kf_full"], "observability": True}
cap = {}
orig = E.analyse_observability
def spy(*a, **k):
    cap["args"] = (a, k)
    return orig(*a, **k)
E.analyse_observability = spy
E.run_estimators(log, vehicle, noise, ecfg)
a, k = cap["args"]
wall, cpu = [], []
for _ in range(repeat):
    t0, c0 = time.perf_counter(), time.process_time()
    rep = orig(*a, **k)
    wall.append(time.perf_counter() - t0)
    cpu.append(time.process_time() - c0)
json.dump({"wall": wall, "cpu": cpu, "report": rep}, open(out, "w"))
"""


def _run(src: Path, args, out: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(src), "OPENBLAS_NUM_THREADS": "1"}
    cmd = [sys.executable, "-c", _CODE, str(args.hours), str(args.rate_hz), str(args.repeat)]
    res = subprocess.run([*cmd, str(out)], cwd=REPO, env=env, capture_output=True, text=True)
    if res.returncode != 0:
        sys.stderr.write(res.stderr[-3000:])
        raise SystemExit(f"the analysis failed with {src}")
    return json.loads(out.read_text())


def _leaves(obj, prefix=""):
    if isinstance(obj, dict):
        for key in sorted(obj):
            yield from _leaves(obj[key], f"{prefix}/{key}")
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _leaves(v, f"{prefix}[{i}]")
    else:
        yield prefix, obj


def compare(a: dict, b: dict) -> None:
    """Print whether ranks and readable directions agree, and the largest relative
    difference of the numbers (by report section)."""
    la, lb = dict(_leaves(a)), dict(_leaves(b))
    if la.keys() != lb.keys():
        print(f"  report keys differ: {sorted(la.keys() ^ lb.keys())[:10]}")
    exact = [k for k in la if "rank" in k or "readable" in k or "n_" in k]
    same = all(la[k] == lb.get(k) for k in exact)
    print(f"  ranks, counts and named directions equal: {same} ({len(exact)} entries)")
    worst: dict = {}
    for key, va in la.items():
        vb = lb.get(key)
        if isinstance(va, int | float) and isinstance(vb, int | float) and va != vb:
            d = abs(va - vb) / max(abs(va), abs(vb))
            sec = key.split("/")[1]
            if d > worst.get(sec, (0.0, ""))[0]:
                worst[sec] = (d, key, va, vb)
    n_diff = sum(la[k] != lb.get(k) for k in la)
    print(f"  entries that differ: {n_diff} of {len(la)}")
    for sec, (d, key, va, vb) in sorted(worst.items()):
        print(f"  largest relative difference in {sec}: {d:.2e} at {key} ({va!r} vs {vb!r})")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hours", type=float, default=0.1, help="log length [h]")
    ap.add_argument("--rate-hz", type=float, default=100.0, help="sample rate [Hz]")
    ap.add_argument("--repeat", type=int, default=3, help="timed analyses per process")
    ap.add_argument("--rounds", type=int, default=2, help="processes per source")
    ap.add_argument("--baseline-src", type=Path, default=None, help="another checkout's src")
    args = ap.parse_args(argv)
    srcs = {"this": REPO / "src"}
    if args.baseline_src is not None:
        srcs["baseline"] = args.baseline_src.resolve()
    times: dict = {k: {"wall": [], "cpu": []} for k in srcs}
    reports = {}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.rounds):
            for k, src in srcs.items():
                got = _run(src, args, Path(tmp) / f"{k}{i}.json")
                times[k]["wall"] += got["wall"]
                times[k]["cpu"] += got["cpu"]
                reports[k] = got["report"]
    print(f"analyse_observability on a {args.hours} h, {args.rate_hz:g} Hz log:")
    med = {k: {m: statistics.median(v[m]) for m in v} for k, v in times.items()}
    for k, m in med.items():
        print(f"  {k:>8}: {m['wall']:.3f} s wall, {m['cpu']:.3f} s CPU (median of "
              f"{len(times[k]['wall'])})")  # fmt: skip
    if "baseline" in med:
        for m in ("wall", "cpu"):
            print(f"  baseline / this ({m}): {med['baseline'][m] / med['this'][m]:.2f}x")
        compare(reports["baseline"], reports["this"])


if __name__ == "__main__":
    main()
