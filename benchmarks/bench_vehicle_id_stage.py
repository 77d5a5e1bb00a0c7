"""CPU time of the ``vehicle_id`` stage on the default config (issue 18, issue 16).

Runs :func:`carfuse.stages.vehicle_id.run_vehicle_id` on the inputs the default
pipeline gives it (``results/simulate/ident*.mcap``, ``results/motor_id/*.json``,
``results/noise/tachometer.json`` of *this* checkout: run the pipeline up to
``results/vehicle_id/params.json`` first), writing into a temporary directory, and
prints the process CPU time of each repeat. With ``--src DIR`` the stage runs from
another checkout's ``src`` (a subprocess with that ``PYTHONPATH``), so one run
compares two versions on the same inputs and the same load::

    OPENBLAS_NUM_THREADS=1 MPLBACKEND=Agg .venv/bin/python \
        benchmarks/bench_vehicle_id_stage.py --src /work/main/src --src src --repeats 2

The first repeat of a version includes numba's compilation when its cache is cold
(``NUMBA_CACHE_DIR``); the median of the later ones is the steady figure.
``--profile N`` prints the N largest cumulative entries of cProfile instead.
``--compare A B`` compares two ``params.json``/``metrics.json`` directories value by
value (largest relative change per key).

``--kernels OLD_SRC`` times the output-error kernels alone (more stable than the
whole stage on a shared machine): the arguments of the first call of each kernel in
one run of this checkout's stage are recorded, then both versions' kernels run on
them (median of 7 calls, process CPU) and their outputs are compared bit for bit::

    .venv/bin/python benchmarks/bench_vehicle_id_stage.py --kernels /work/main/src
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _inputs(root: Path) -> dict:
    """``run_vehicle_id``'s arguments for the default config, paths under ``root``."""
    from carfuse.config import workflow_config
    from carfuse.stages.params import vehicle_id_params

    config = workflow_config(root / "config" / "config.yaml")
    logs = config["logs"]
    return {
        "ident_bags": [str(root / p) for p in logs["ident"]],
        "holdout_bag": str(root / logs["ident_holdout"]),
        "motor_models": {
            m: str(root / "results" / "motor_id" / f"{m}.json") for m in ("drive", "steer")
        },
        "params": vehicle_id_params(config),
        "tachometer_noise": str(root / "results" / "noise" / "tachometer.json"),
    }


def run_stage(out: Path, profile: int = 0) -> float:
    """Run the stage once into ``out``; the process CPU seconds it took."""
    from carfuse.stages.vehicle_id import run_vehicle_id

    kw = _inputs(ROOT)
    out.mkdir(parents=True, exist_ok=True)
    figs = {k: str(out / f"{k}.png") for k in ("torques", "identifiability", "resimulation")}
    figs["output_error"] = str(out / "output_error.png")

    def go():
        run_vehicle_id(
            **kw,
            out_params=str(out / "params.json"),
            out_figures=figs,
            out_metrics=str(out / "metrics.json"),
            log=str(out / "vehicle_id.log"),
        )

    t0 = time.process_time()
    if profile:
        import cProfile
        import pstats

        pr = cProfile.Profile()
        pr.runcall(go)
        pstats.Stats(pr).sort_stats("cumulative").print_stats(profile)
    else:
        go()
    return time.process_time() - t0


def _flat(x, prefix=""):
    """Numbers of a JSON document as ``{dotted.key: float}``."""
    out = {}
    if isinstance(x, dict):
        for k, v in x.items():
            out.update(_flat(v, f"{prefix}{k}."))
    elif isinstance(x, list):
        for i, v in enumerate(x):
            out.update(_flat(v, f"{prefix}{i}."))
    elif isinstance(x, bool) or x is None or isinstance(x, str):
        out[prefix[:-1]] = x
    elif isinstance(x, (int, float)):
        out[prefix[:-1]] = float(x)
    return out


def compare(a: Path, b: Path) -> None:
    """Print, for params.json (``data``) and metrics.json, the largest relative change."""
    for name in ("params.json", "metrics.json"):
        da = json.loads((a / name).read_text())
        db = json.loads((b / name).read_text())
        da, db = da.get("data", da), db.get("data", db)
        fa, fb = _flat(da), _flat(db)
        keys = sorted(set(fa) | set(fb))
        worst, diff_other = [], []
        for k in keys:
            va, vb = fa.get(k, "<missing>"), fb.get(k, "<missing>")
            if isinstance(va, float) and isinstance(vb, float):
                rel = abs(va - vb) / max(abs(va), abs(vb), 1e-300)
                if rel > 0:
                    worst.append((rel, k, va, vb))
            elif va != vb:
                diff_other.append((k, va, vb))
        worst.sort(reverse=True)
        print(
            f"{name}: {len(keys)} values, {len(worst)} numbers differ, "
            f"{len(diff_other)} non-numbers differ"
        )
        for rel, k, va, vb in worst[:25]:
            print(f"  {rel:9.2e}  {k}: {va!r} -> {vb!r}")
        for k, va, vb in diff_other[:10]:
            print(f"  !=  {k}: {va!r} -> {vb!r}")


_KERNELS = ("simulate_drive", "simulate_steer", "sens0", "sens1")
#: Positional arguments of each kernel before this version's ``geo`` (the drive's
#: precomputed input geometry), so an older version can be called on the same inputs.
_N_ARGS = {"simulate_drive": 17, "simulate_steer": 14, "sens0": 18, "sens1": 18}


def capture_kernel_args(path: Path) -> None:
    """Run the stage once, pickling the arguments of each kernel's first call."""
    import pickle

    import carfuse.ident.output_error as oe

    cap: dict = {}
    for name in ("simulate_drive", "simulate_steer", "simulate_sens"):
        f = getattr(oe, name)

        def g(*a, _f=f, _n=name):
            key = f"sens{a[0]}" if _n == "simulate_sens" else _n
            cap.setdefault(key, pickle.dumps(a))
            return _f(*a)

        setattr(oe, name, g)
    run_stage(Path(tempfile.mkdtemp(prefix="bench_vid_")))
    path.write_bytes(pickle.dumps(cap))


def time_kernels(path: Path) -> None:
    """Print ``key ms sha`` per recorded kernel call for the ``carfuse`` on sys.path."""
    import hashlib
    import pickle

    import numpy as np

    import carfuse.ident.output_error as oe

    cap = pickle.loads(path.read_bytes())
    for key in _KERNELS:
        a = list(pickle.loads(cap[key]))
        name = key if key.startswith("simulate_") else "simulate_sens"
        fn = getattr(oe, name)
        n = _N_ARGS[key]
        has_geo = hasattr(oe, "drive_geometry") and key in ("simulate_drive", "sens0")
        a = a[:n]
        geo_ms = 0.0
        if has_geo:  # this version's drive geometry, computed once per fit: timed apart
            o = 0 if key == "simulate_drive" else 1  # simulate_sens has `side` first
            delta, ddelta, dt, n_sub, geom = a[4 + o], a[5 + o], a[6 + o], a[7 + o], a[2 + o]
            oe.drive_geometry(delta, ddelta, a[n - 1], dt, n_sub, geom)  # load from the cache
            t0 = time.process_time()
            geo = oe.drive_geometry(delta, ddelta, a[n - 1], dt, n_sub, geom)
            geo_ms = 1e3 * (time.process_time() - t0)
            a = [*a, geo]
        ts, out = [], None
        for _ in range(8):
            b = [x.copy() if isinstance(x, np.ndarray) else x for x in a]
            t0 = time.process_time()
            r = fn(*b)
            ts.append(time.process_time() - t0)
            out = [r, *[x for x in b[:n] if isinstance(x, np.ndarray)]]
        sha = hashlib.sha256(b"".join(np.ascontiguousarray(x).tobytes() for x in out))
        print(f"{key} {1e3 * float(np.median(ts[1:])):.1f} {geo_ms:.1f} {sha.hexdigest()[:16]}")


def compare_kernels(old_src: str) -> None:
    """Record the kernel inputs with this checkout, then time both versions on them."""
    path = Path(tempfile.mkdtemp(prefix="bench_vid_")) / "kernels.pkl"
    capture_kernel_args(path)
    rows = {}
    for label, src in (("old", os.path.abspath(old_src)), ("new", str(ROOT / "src"))):
        env = {**os.environ, "PYTHONPATH": src}
        r = subprocess.run([sys.executable, __file__, "--time-kernels", str(path)], env=env,
                           capture_output=True, text=True, check=True)  # fmt: skip
        rows[label] = {ln.split()[0]: ln.split()[1:] for ln in r.stdout.splitlines()}
    print(f"{'kernel':16s} {'old ms':>8s} {'new ms':>8s} {'ratio':>6s}  bit-identical")
    for key in _KERNELS:
        (t_old, _, h_old), (t_new, _, h_new) = rows["old"][key], rows["new"][key]
        print(f"{key:16s} {float(t_old):8.1f} {float(t_new):8.1f} "
              f"{float(t_old) / float(t_new):6.2f}  {h_old == h_new}")  # fmt: skip
    print(
        "new: drive_geometry once per fit (and per new dense delta input): "
        f"{rows['new']['simulate_drive'][1]} ms"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--src", action="append", help="a checkout's src (repeatable)")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--profile", type=int, default=0)
    ap.add_argument("--out", help="output directory (one run, this process)")
    ap.add_argument("--compare", nargs=2, metavar=("A", "B"))
    ap.add_argument("--kernels", metavar="OLD_SRC")
    ap.add_argument("--time-kernels", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.kernels:
        compare_kernels(a.kernels)
        return
    if a.time_kernels:
        time_kernels(Path(a.time_kernels))
        return
    if a.compare:
        compare(Path(a.compare[0]), Path(a.compare[1]))
        return
    if a.out or not a.src:
        out = Path(a.out or tempfile.mkdtemp(prefix="bench_vid_"))
        print(f"cpu_s {run_stage(out, a.profile):.2f} out {out}", flush=True)
        return
    times: dict[str, list[float]] = {s: [] for s in a.src}
    for rep in range(a.repeats):
        for src in a.src:  # interleaved: both versions see the same load
            out = Path(tempfile.mkdtemp(prefix="bench_vid_"))
            env = {**os.environ, "PYTHONPATH": os.path.abspath(src)}
            r = subprocess.run(
                [sys.executable, __file__, "--out", str(out)],
                env=env,
                capture_output=True,
                text=True,
                check=True,
            )
            cpu = float(r.stdout.split()[1])
            times[src].append(cpu)
            print(f"repeat {rep} src {src}: {cpu:.2f} s CPU (out {out})", flush=True)
    for src, ts in times.items():
        steady = sorted(ts[1:] or ts)[len(ts[1:] or ts) // 2]
        print(f"{src}: CPU s per repeat {[round(t, 2) for t in ts]}, steady median {steady:.2f}")


if __name__ == "__main__":
    main()
