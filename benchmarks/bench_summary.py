"""Every speed figure of issue 18's "Done when" in one run, each with its baseline beside it.

Measures, on this machine, in this run:

1. the default pipeline from nothing (a fresh working directory, the venv and the
   numba cache warm: what ``make reproduce`` after ``make clean`` does), the report
   build + check, and the no-op rerun;
2. the simulate stage: CPU of the six default scenarios in one process (the compiled
   Dormand–Prince integrator, and scipy's LSODA at rtol 1e-10 on the same scenarios
   in the same run for the ratio), the bag writing apart;
3. the report check's blank-image test, the packed-colour method against the former
   ``np.unique(axis=0)`` on one figure-sized image;
4. the filter against filterpy and a Monte-Carlo campaign, by running
   ``benchmarks/bench_fusion.py --quick`` (its throughput and Monte-Carlo lines are
   echoed).

The baselines are those of the issue (main at 4c2d693, 2 shared cores) unless the
line says "same run". ``make test`` (≤ 15 min) and the 10,000/100,000-run campaigns
are long: the last table prints the commands that measure them. The machine is
shared: the load average is printed with each figure; nothing is asserted.

Usage::

    .venv/bin/python benchmarks/bench_summary.py [--skip-pipeline] [--skip-fusion]
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
ENV = dict(os.environ, OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg")

# issue 18, "Why" (main at 4c2d693, 2 shared cores)
BASELINE = {
    "pipeline": "352 s (5 min 52 s, incl. ~135 s report)",
    "noop": "4.9 s",
    "report": "~135 s (build + check)",
    "simulate": "111 s wall (6 jobs)",
    "mc_10k": "~50 min (100 runs: 29.8 s on 2 processes)",
    "log_1h": "60 s log: 199 s (all estimators, 1 core)",
    "filterpy": "10.6x",
    "make_test": "33 min wall (14.6 min CPU)",
}
FLOOR = {
    "pipeline": "<= 90 s",
    "noop": "<= 3 s",
    "report": "seconds",
    "simulate": "<= 15 s CPU",
    "mc_10k": "<= 120 s",
    "log_1h": "<= 60 s",
    "filterpy": ">= 20x",
    "make_test": "<= 15 min",
}
ROWS: list[tuple[str, str, str]] = []  # (key, measured, note)


def load() -> str:
    return f"load {os.getloadavg()[0]:.1f}"


def children_cpu() -> float:
    """CPU seconds (user + system) of the finished child processes so far."""
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def snakemake(workdir: Path, *args: str) -> float:
    t0 = time.perf_counter()
    res = subprocess.run(
        [str(BIN / "snakemake"), "-s", str(REPO / "Snakefile"), "-d", str(workdir), *args],
        env=ENV,
        capture_output=True,
        text=True,
    )
    if res.returncode != 0:
        sys.stderr.write(res.stderr[-4000:])
        raise SystemExit(f"snakemake {' '.join(args)} failed ({res.returncode})")
    return time.perf_counter() - t0


def bench_pipeline() -> None:
    """Section 1: cold run, report build + check, no-op rerun, in a fresh directory."""
    with tempfile.TemporaryDirectory(prefix="carfuse-bench-") as d:
        wd = Path(d)
        (wd / "config").mkdir()
        shutil.copy(REPO / "config" / "config.yaml", wd / "config" / "config.yaml")
        prof = ["--profile", str(REPO / "workflow" / "profiles" / "default"), "--quiet", "all"]
        c0 = children_cpu()
        t_run = snakemake(wd, "--cores", "2", *prof)
        c_run = children_cpu() - c0
        ROWS.append(
            (
                "pipeline",
                f"{t_run:.0f} s (run, {load()}); {c_run:.0f} s CPU",
                f"on 2 idle cores >= {c_run / 2:.0f} s; main at 499bcad on this machine: "
                "227 s CPU (`time snakemake --cores 2`, load 1-4)",
            )
        )
        t0 = time.perf_counter()
        snakemake(wd, "--cores", "1", *prof, "--report", "results/report.html")
        t_build = time.perf_counter() - t0
        res = subprocess.run(
            [
                sys.executable,
                str(REPO / "workflow" / "scripts" / "check_report.py"),
                "results/report.html",
                "--expect-dir",
                "results/figures",
                "--expect-dir",
                "results/tables",
            ],
            cwd=wd,
            env=ENV,
            capture_output=True,
            text=True,
        )
        t_rep = time.perf_counter() - t0
        ok = "ok" if res.returncode == 0 else "CHECK FAILED: " + res.stdout[-300:]
        ROWS.append(("report", f"{t_rep:.1f} s (build {t_build:.1f} s, {load()})", ok))
        ROWS.append(("pipeline", f"{t_run + t_rep:.0f} s (run + report)", ""))
        t_noop = min(snakemake(wd, "--cores", "2", *prof) for _ in range(3))
        ROWS.append(("noop", f"{t_noop:.1f} s (best of 3, {load()})", ""))


def bench_simulate() -> None:
    """Section 2: CPU of the six default scenarios, compiled integrator vs LSODA."""
    from carfuse.logs import write_bag
    from carfuse.model.vehicle import VehicleParams
    from carfuse.sim import scenarios as S
    from carfuse.sim import vehicle_sim as V

    cfg = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    veh = VehicleParams.from_dict(cfg["vehicle"])
    names = cfg["simulate"]["scenarios"]

    def cpu(method: str, bags: bool) -> tuple[float, float]:
        orig = V.simulate_vehicle
        S.simulate_vehicle = lambda *a, **k: orig(*a, **k, method=method)
        try:
            t_sim = t_bag = 0.0
            for i, name in enumerate(names):
                t0 = time.process_time()
                res = S.simulate(cfg["scenarios"][name], veh, cfg["motors"], cfg["sensors"], i)
                t_sim += time.process_time() - t0
                if bags:
                    with tempfile.TemporaryDirectory() as d:
                        t0 = time.process_time()
                        write_bag(
                            Path(d) / "b.mcap",
                            res.signals,
                            cfg["topic_map"],
                            start_time_ns=int(cfg["start_time_ns"]),
                        )
                        t_bag += time.process_time() - t0
            return t_sim, t_bag
        finally:
            S.simulate_vehicle = orig

    cpu("dopri", False)  # compile or load the cached kernels outside the timing
    t_new, t_bag = cpu("dopri", True)
    t_old, _ = cpu("lsoda", False)
    ROWS.append(
        (
            "simulate",
            f"{t_new:.1f} s CPU integration + {t_bag:.1f} s CPU bag writing ({load()})",
            f"same run: LSODA rtol 1e-10 {t_old:.1f} s CPU, {t_old / t_new:.0f}x",
        )
    )


def bench_blank_check() -> None:
    """Section 3: the report check's blank-image test, old and new, on one image."""
    from carfuse.plots.report_check import image_is_blank

    rng = np.random.default_rng(0)
    img = np.full((900, 1500, 3), 255, dtype=np.uint8)
    img[rng.integers(0, 900, 60000), rng.integers(0, 1500, 60000)] = rng.integers(
        0, 255, (60000, 3)
    )
    t0 = time.perf_counter()
    image_is_blank(img)
    t_new = time.perf_counter() - t0
    t0 = time.perf_counter()
    np.unique(img.reshape(-1, 3).astype(np.int16), axis=0, return_counts=True)
    t_old = time.perf_counter() - t0
    ROWS.append(
        (
            "report",
            f"blank test {t_new * 1e3:.0f} ms per 1500x900 image",
            f"same run: np.unique(axis=0) {t_old * 1e3:.0f} ms ({t_old / t_new:.0f}x)",
        )
    )


def bench_fusion() -> None:
    """Section 4: bench_fusion.py --quick, its key lines echoed."""
    res = subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / "bench_fusion.py"), "--quick"],
        env=ENV,
        capture_output=True,
        text=True,
    )
    keys = ("floor (issue 18)", "ratio", "Monte-Carlo", "runs in", "wall")
    lines = [ln.strip() for ln in res.stdout.splitlines() if any(k in ln for k in keys)]
    note = f"bench_fusion.py --quick ({load()}, rc {res.returncode})"
    ROWS.append(("filterpy", " | ".join(lines[:6]) or res.stderr[-300:], note))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip-pipeline", action="store_true")
    ap.add_argument("--skip-fusion", action="store_true")
    args = ap.parse_args()
    print(f"machine: {os.cpu_count()} cores, {load()}, python {sys.version.split()[0]}")
    bench_simulate()
    bench_blank_check()
    if not args.skip_pipeline:
        bench_pipeline()
    if not args.skip_fusion:
        bench_fusion()
    print(f"\n{'figure':<10} {'floor':<12} {'baseline':<42} measured")
    for key, measured, note in ROWS:
        print(f"{key:<10} {FLOOR[key]:<12} {BASELINE[key]:<42} {measured}")
        if note:
            print(f"{'':<66}   {note}")
    print("\nnot run here (long):")
    print(f"  make test       {FLOOR['make_test']:<10} baseline {BASELINE['make_test']}:")
    print("                  time make test   (make test-fast: the edit-loop subset)")
    print(f"  10,000 MC runs  {FLOOR['mc_10k']:<10} baseline {BASELINE['mc_10k']}:")
    print("                  .venv/bin/python benchmarks/bench_campaign.py --runs 10000")
    print(f"  1-h 100 Hz log  {FLOOR['log_1h']:<10} baseline {BASELINE['log_1h']}:")
    print("                  .venv/bin/python benchmarks/bench_fusion.py --hours 1")


if __name__ == "__main__":
    main()
