"""Time carfuse.logs on a 1-hour log: 20 Hz, every default signal (9 topics, 648 000 messages).

Run: ``OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_logs.py [--hours H] [--rate HZ]``.
Prints write time, read time, file size, and checks the round trip.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from carfuse.logs import bag_topics, default_topic_map, read_signals, write_bag


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--rate", type=float, default=20.0, help="Hz per topic")
    args = ap.parse_args()
    n = int(round(args.hours * 3600 * args.rate))
    rng = np.random.default_rng(0)
    t = np.arange(n) / args.rate
    tm = default_topic_map()
    signals = {k: pd.DataFrame({"t": t, "value": rng.normal(size=n)}) for k in tm}
    for k in ("compass", "truth_theta"):
        signals[k]["value"] = rng.uniform(-np.pi, np.pi, n)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "bench.mcap"
        t0 = time.perf_counter()
        write_bag(path, signals, tm, start_time_ns=1_700_000_000 * 10**9)
        t1 = time.perf_counter()
        got = read_signals(path, tm)
        t2 = time.perf_counter()
        topics = bag_topics(path)
        msgs = sum(c for _, c in topics.values())
        print(f"samples/topic={n} topics={len(topics)} messages={msgs}")
        print(f"write_bag    {t1 - t0:7.2f} s  ({(t1 - t0) / msgs * 1e6:.2f} us/message)")
        print(f"read_signals {t2 - t1:7.2f} s  ({(t2 - t1) / msgs * 1e6:.2f} us/message)")
        print(f"file size    {path.stat().st_size / 1e6:7.1f} MB")
        worst = max(
            float(np.max(np.abs(got[k]["value"].to_numpy() - signals[k]["value"].to_numpy())))
            for k in tm
            if k not in ("compass", "truth_theta")
        )
        print(f"round trip: max |value error| (non-heading) = {worst:g}")


if __name__ == "__main__":
    main()
