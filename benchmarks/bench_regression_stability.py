"""Does the regression check pass N times in a row on the unmodified tree?

Each repetition runs the CI configuration (config/ci.yaml) in a fresh temporary work
directory (nothing up to date, so every stage really runs) and compares its
results/metrics.json with tests/regression/baseline_metrics.json. Prints the wall
time of each run and the pass/fail counts; exits 1 if any run failed (with its
table). A flapping check would show up here as a mix of passes and failures.

Usage: ``.venv/bin/python benchmarks/bench_regression_stability.py [--runs 10]``
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from carfuse.metrics import read_metrics
from carfuse.regression import compare_metrics, read_baseline, run_ci

REPO = Path(__file__).resolve().parents[1]
BASELINE = REPO / "tests" / "regression" / "baseline_metrics.json"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--cores", type=int, default=2)
    args = ap.parse_args()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    base = read_baseline(BASELINE)["data"]["metrics"]
    passed = failed = 0
    times = []
    for i in range(args.runs):
        wd = Path(tempfile.mkdtemp(prefix="carfuse-stability-"))
        try:
            t0 = time.perf_counter()
            out = run_ci(wd, REPO, cores=args.cores)
            times.append(time.perf_counter() - t0)
            report = compare_metrics(base, read_metrics(out), source=str(BASELINE))
        finally:
            shutil.rmtree(wd, ignore_errors=True)
        if report.passed:
            passed += 1
        else:
            failed += 1
            print(report.table())
        print(f"run {i + 1}/{args.runs}: {times[-1]:.1f} s, {report.summary()}", flush=True)
    print(
        f"{passed} passed, {failed} failed of {args.runs} runs; "
        f"CI run wall time median {statistics.median(times):.1f} s, max {max(times):.1f} s "
        f"({len(base)} baseline metrics)"
    )
    return 0 if failed == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
