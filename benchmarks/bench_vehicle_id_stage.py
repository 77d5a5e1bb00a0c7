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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--src", action="append", help="a checkout's src (repeatable)")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--profile", type=int, default=0)
    ap.add_argument("--out", help="output directory (one run, this process)")
    ap.add_argument("--compare", nargs=2, metavar=("A", "B"))
    a = ap.parse_args()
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
