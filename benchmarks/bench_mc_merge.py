"""The Monte-Carlo merge's cost (issue 18), this checkout beside a baseline, same shards.

Runs :func:`carfuse.stages.fusion.run_fusion_mc_merge` (as the rule
``fusion_mc_merge`` does, the headline run's metrics included when present) on the
level-0 shards of a results directory (e.g. a campaign kept by
``bench_campaign.py --keep DIR``: ``DIR/local``) in fresh processes, alternating the
sources ``--repeat`` times, and prints each process's wall time, CPU time (imports
included) and peak memory, their medians, and whether the two sources' outputs (run
table, envelopes, consistency series, the metrics' data) are equal to the last bit.
The machine is shared and noisy: compare within one run, CPU time first.

Usage::

    .venv/bin/python benchmarks/bench_mc_merge.py --workdir DIR/local
        [--baseline-src /work/main/src] [--repeat 3]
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

_MERGE = r"""
import glob, json, os, resource, sys, time
t0, c0 = time.perf_counter(), time.process_time()
import yaml
from carfuse.stages.params import fusion_params
from carfuse.stages.fusion import run_fusion_mc_merge
p = fusion_params(yaml.safe_load(open("config/config.yaml")))
key = lambda s: int(s.rsplit("_", 1)[-1].split(".")[0])
sh = sorted(glob.glob("results/fusion/mc/level0/shard_*[0-9].json"), key=key)
single = "results/fusion/metrics/run_paper.json"
o = sys.argv[1]
run_fusion_mc_merge(sh, [s[:-5] + "_errors.npy" for s in sh], p, 0, o + "_t.parquet",
    o + "_e.parquet", o + "_m.json", single_metrics=single if os.path.exists(single) else None,
    out_consistency=o + "_c.parquet")
print(json.dumps({"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0,
    "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, "shards": len(sh)}))
"""


def merge_once(src: Path, workdir: Path, out: str) -> dict:
    env = dict(os.environ, PYTHONPATH=str(src), OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg")
    res = subprocess.run(
        [sys.executable, "-c", _MERGE, out], cwd=workdir, env=env, capture_output=True, text=True
    )
    if res.returncode != 0:
        sys.stderr.write(res.stderr[-3000:])
        raise SystemExit(f"the merge failed with {src}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def same_outputs(a: str, b: str) -> bool:
    """Whether two merges wrote the same tables and metrics (provenance aside)."""
    import pandas as pd

    for part in ("t", "e", "c"):
        x, y = pd.read_parquet(f"{a}_{part}.parquet"), pd.read_parquet(f"{b}_{part}.parquet")
        if not x.equals(y):
            return False
    m = [json.loads(Path(f"{p}_m.json").read_text())["data"] for p in (a, b)]
    return m[0] == m[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workdir", type=Path, required=True, help="a directory with results/")
    ap.add_argument("--baseline-src", type=Path, default=None)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    srcs = {"this": REPO / "src"}
    if a.baseline_src is not None:
        srcs["baseline"] = a.baseline_src
    runs: dict[str, list[dict]] = {k: [] for k in srcs}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(a.repeat):
            for k, src in srcs.items():
                runs[k].append(merge_once(src, a.workdir.resolve(), f"{tmp}/{k}"))
        for k, rs in runs.items():
            med = {f: statistics.median(r[f] for r in rs) for f in ("wall", "cpu", "rss_mb")}
            print(
                f"{k:>9}: merge of {rs[0]['shards']} shards: {med['wall']:.2f} s wall, "
                f"{med['cpu']:.2f} s CPU, peak {med['rss_mb']:.0f} MB (medians of {len(rs)}: "
                f"CPU {[round(r['cpu'], 2) for r in rs]})"
            )
        if len(srcs) == 2:
            same = same_outputs(f"{tmp}/this", f"{tmp}/baseline")
            print(f"  outputs equal to the baseline's: {same}")


if __name__ == "__main__":
    main()
