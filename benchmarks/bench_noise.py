"""Statistical benchmark of the noise stage (issue 5): coverage of ``a`` and ``k2`` over
many seeds, classification of random walks, Allan deviation against allantools.

Run::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_noise.py            # 200 seeds
    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_noise.py --seeds 50
    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_noise.py --scale 8640000

``--scale N`` (issue 15 item 5) instead characterises one synthetic MEMS gyro still log of
``N`` samples at 100 Hz (8 640 000 = 24 h) and prints the peak memory of
:func:`carfuse.noise.characterise_channel` (tracemalloc: every numpy allocation) per
sample, the process's peak RSS (``resource.getrusage``) and the CPU seconds per million
samples, against the issue's ≤ 300 B/sample and ≤ 20 s per million.

Each scenario simulates a stationary log of the project's default length
(T = 0.048 s, 1800 s -> 37500 samples) with a known model and runs the full
:func:`carfuse.noise.characterise_channel`. Coverage counts are judged against the
binomial distribution of the nominal coverage: ``P(X <= count)`` is the probability of
a count this low or lower if the intervals had exactly their nominal coverage.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np
from scipy import stats

from carfuse.noise import NonStationaryError, characterise_channel
from carfuse.noise import models as M


def _binom_line(label: str, count: int, n: int, p_nom: float) -> str:
    p_low = stats.binom.cdf(count, n, p_nom)
    floor = "meets" if count >= 0.95 * n else "BELOW"
    return (
        f"  {label:<44s} {count:4d}/{n} = {100 * count / n:6.2f} %  (nominal "
        f"{100 * p_nom:.2f} %, P(X <= count) = {p_low:.3g}; {floor} the 95 % floor)"
    )


def _scenario(name, model, channel, seeds, n, T, base_seed):
    t = np.arange(n) * T
    rows = []
    refused = 0
    t0 = time.perf_counter()
    for ss in np.random.SeedSequence(base_seed).spawn(seeds):
        y = M.simulate(model, n, np.random.default_rng(ss))
        try:
            r = characterise_channel(t, y, channel)
        except NonStationaryError:
            refused += 1
            continue
        rows.append(r)
    dt = (time.perf_counter() - t0) / seeds
    print(f"\n{name}: {model}  ({seeds} seeds, N = {n}, {dt:.2f} s per log)")
    print(f"  refused as non-stationary: {refused}")
    models = {}
    for r in rows:
        models[r["model"]] = models.get(r["model"], 0) + 1
    print(f"  chosen models: {models}")
    return rows, refused


def scale(n: int, seed: int) -> int:
    """Memory and CPU of one channel of ``n`` samples (issue 15 item 5)."""
    import resource
    import tracemalloc

    from carfuse.noise.synth import DATASHEET_MEMS, still_log

    T = 0.01
    p = {k: v for k, v in DATASHEET_MEMS["gyro"].items() if k != "unit"}
    y = still_log(n, T, np.random.default_rng(seed), **p)
    t = np.arange(n) * T
    characterise_channel(t[:200_000], y[:200_000], "gyro_x")  # imports, numba compile
    tracemalloc.start()
    c0 = time.process_time()
    r = characterise_channel(t, y, "gyro_x")
    cpu = time.process_time() - c0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    mt = r["allan"]["model_terms"]
    print(f"scale: one gyro channel, N = {n} samples at 100 Hz ({n * T / 3600:.1f} h)")
    print(f"  model {r['model']} accepted {r['accepted']}; N = {mt['N']:.4g} (true {p['N']:.4g}),")
    print(f"  B = {mt['B']:.4g} (true {p['B']:.4g})")
    print(
        f"  peak traced memory of characterise_channel: {peak / 1e6:.0f} MB = "
        f"{peak / n:.0f} B per sample (floor <= 300)"
    )
    print(
        f"  peak RSS of the process (inputs t, y and the warm-up included): {rss / 1e9:.2f} GB"
        f" (floor <= 4 GB)"
    )
    print(f"  CPU: {cpu:.1f} s = {cpu / (n / 1e6):.2f} s per million samples (floor <= 20)")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scale", type=int, default=None, help="samples of one scale run")
    ap.add_argument("--seeds", type=int, default=200)
    ap.add_argument("--n", type=int, default=37500)
    ap.add_argument("--T", type=float, default=0.048)
    ap.add_argument("--seed", type=int, default=20240605, help="base seed")
    args = ap.parse_args(argv)
    if args.scale:
        return scale(args.scale, args.seed)
    S, N, T = args.seeds, args.n, args.T
    print(f"carfuse noise benchmark: {S} seeds, N = {N}, T = {T} s")

    # --- Gauss-Markov channels: tachometer (a = 0.8, paper (43)) and compass (beta = 1/s)
    gm_cases = [
        ("tachometer GM", M.NoiseModel("gauss_markov", T, a=0.8, k2=0.0242), "tachometer", 1),
        (
            "compass GM beta=1/s",
            M.NoiseModel("gauss_markov", T, a=math.exp(-T), k2=1e-4 * (1 - math.exp(-2 * T))),
            "compass",
            2,
        ),
    ]
    for name, model, ch, off in gm_cases:
        rows, refused = _scenario(name, model, ch, S, N, T, args.seed + off)
        a, k2 = model.a, model.k2
        se_theory = math.sqrt((1 - a * a) / N)
        gm = [r for r in rows if r["model"] == "gauss_markov"]
        # |a_hat - a| within 3 theory standard errors, whatever model was chosen (the
        # AR(1) fit is always reported in result["ar1"]).
        in3 = sum(abs(r["ar1"]["a"] - a) <= 3 * se_theory for r in rows)
        in3_rep = sum(abs(r["ar1"]["a"] - a) <= 3 * r["ar1"]["a_se"] for r in rows)
        kin = sum(r["ar1"]["k2_ci95"][0] <= k2 <= r["ar1"]["k2_ci95"][1] for r in rows)
        p3 = 2 * stats.norm.cdf(3) - 1
        n_ok = len(rows)
        errs = np.array([r["ar1"]["a"] - a for r in rows])
        ses = np.array([r["ar1"]["a_se"] for r in rows])
        print(
            f"  a: mean error {errs.mean():+.2e}, sd {errs.std(ddof=1):.3e}, "
            f"theory se {se_theory:.3e}, mean reported se {ses.mean():.3e}"
        )
        print(_binom_line("model == gauss_markov", len(gm), S, 1.0))
        print(_binom_line("|a_hat - a| <= 3 sqrt((1-a^2)/N)", in3, n_ok, p3))
        print(_binom_line("|a_hat - a| <= 3 a_se (reported)", in3_rep, n_ok, p3))
        print(_binom_line("k2 inside its 95 % interval", kin, n_ok, 0.95))
        lo99 = stats.binom.ppf(0.01, n_ok, 0.95)
        print(
            f"  (the 95 % interval has nominal coverage 95 %: a count >= {lo99:.0f} of "
            f"{n_ok} is consistent with it at the 1 % level)"
        )

    # --- accelerometer: random-walk bias + white noise
    acc = M.NoiseModel("random_walk_plus_white", T, a=1.0, k2=1e-6, r=4e-4)
    rows, refused = _scenario("accelerometer RW + white", acc, "accel_x", S, N, T, args.seed + 3)
    n_ok = len(rows)
    rw = [r for r in rows if r["model"] == "random_walk_plus_white"]
    exact_one = sum(r["a"] == 1.0 for r in rows)
    print(_binom_line("model == random_walk_plus_white", len(rw), S, 1.0))
    print(_binom_line("a reported exactly 1 (unit root detected)", exact_one, S, 1.0))
    kin = sum(r["k2_ci95"][0] <= acc.k2 <= r["k2_ci95"][1] for r in rw)
    print(_binom_line("increment variance q inside its 95 % interval", kin, len(rw), 0.95))
    rin = sum(abs(r["r_white"] - acc.r) <= 1.96 * r["r_white_se"] for r in rw)
    print(_binom_line("white variance r within 1.96 se", rin, len(rw), 0.95))
    ar1a = np.array([r["ar1"]["a"] for r in rows])
    print(f"  (an AR(1) fit would have given a = {ar1a.min():.4f} .. {ar1a.max():.4f})")

    # --- Allan deviation against allantools
    import allantools

    from carfuse.noise.allan import allan_deviation

    y = M.simulate(acc, N, np.random.default_rng(args.seed)) + 9.81
    ad = allan_deviation(y, T)
    _, dev, _, _ = allantools.oadev(y, rate=1.0 / T, data_type="freq", taus=ad.tau)
    print(
        f"\nADEV vs allantools.oadev: max relative difference "
        f"{np.max(np.abs(dev / ad.adev - 1.0)):.2e} over {ad.tau.size} taus"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
