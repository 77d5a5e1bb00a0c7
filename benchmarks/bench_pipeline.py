"""Wall time of the default pipeline from a warm environment (2 cores).

Runs the workflow in a fresh temporary working directory (so nothing is up to date)
twice: the simulate stage alone (target of the foundation issue: < 30 s), then the
whole default pipeline (``rule all``). Prints the figures; asserts nothing (the
machines are shared and noisy: read the numbers, compare ratios within one run).

Usage: ``.venv/bin/python benchmarks/bench_pipeline.py [--only-simulate]``
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SNAKEMAKE = Path(sys.executable).with_name("snakemake")


def run(workdir: Path, *targets: str) -> float:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg")
    t0 = time.perf_counter()
    res = subprocess.run(
        [
            str(SNAKEMAKE),
            "-s",
            str(REPO / "Snakefile"),
            "-d",
            str(workdir),
            "--cores",
            "2",
            *targets,
            "--quiet",
            "all",
        ],
        env=env,
        capture_output=True,
        text=True,
    )
    dt = time.perf_counter() - t0
    if res.returncode != 0:
        sys.stderr.write(res.stderr[-4000:])
        raise SystemExit(f"snakemake failed ({res.returncode})")
    return dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only-simulate", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        wd = Path(d)
        (wd / "config").mkdir()
        shutil.copy(REPO / "config" / "config.yaml", wd / "config" / "config.yaml")
        t_sim = run(wd, "results/simulate/metrics.json")
        print(f"simulate stage (all scenarios, 2 cores): {t_sim:6.1f} s   (target < 30 s)")
        if not args.only_simulate:
            t_all = run(wd)
            print(f"rest of the default pipeline (rule all):  {t_all:6.1f} s")
            print(f"whole default pipeline:                    {t_sim + t_all:6.1f} s")


if __name__ == "__main__":
    main()
