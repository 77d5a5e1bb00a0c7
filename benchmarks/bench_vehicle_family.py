"""Benchmark: the fusion on a family of virtual robots it was not tuned for (issue 13 item 3).

Draws ``--robots`` robots (default 20) of :mod:`carfuse.sim.family` from
``config/config.yaml`` (family seed ``--seed``), runs each through simulate → noise →
fusion with nothing but its config (:func:`carfuse.fusion.family.evaluate_robot`) and
prints per robot, worst first: ``kf_full`` and ``rts`` 2-D position RMS over the
odometry's (floor ≤ 0.5), heading RMS over the compass's (≤ 0.7), and the fraction of
instants at which the ``--mc``-run Monte-Carlo ANEES of ``kf_full`` is inside its 95 %
band (≥ 0.8); then how many robots meet each floor.

Usage::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_vehicle_family.py \
        [--robots 20] [--mc 20] [--still-s 1800] [--seed 1]

``--relinearise-at`` overrides the family's ``relinearise_at`` (``likelihood`` for a
log start; ``filtered`` is the config default, the linearisation before issue 13's
family work). ``--r-position`` sets ``fusion.noise_settings.r_position_m`` (a
number [m] or ``derived``). ``--still-s`` shortens the still log of the noise stage
(the config's is 1800 s);
``--start declared`` starts the navigations at the scenario's declared pose and speed
instead of the log's first compass/wheel samples.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import yaml  # noqa: E402

from carfuse.fusion.family import FLOORS, evaluate_robot, meets_floors  # noqa: E402
from carfuse.sim.family import describe_robot, draw_robot  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
_COLS = (
    "pos_ratio_kf_full",
    "pos_ratio_rts",
    "heading_ratio_kf_full",
    "heading_ratio_rts",
    "anees_in_band",
)


def _badness(s: dict) -> float:
    """Worst margin to the floors (> 1: some floor missed), for sorting worst first."""
    worst = 0.0
    for k, f in FLOORS.items():
        v = s.get(k, float("nan"))
        worst = max(worst, f / max(v, 1e-12) if k == "anees_in_band" else v / f)
    return worst


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robots", type=int, default=20)
    ap.add_argument("--mc", type=int, default=20)
    ap.add_argument("--still-s", type=float, default=None)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--start", choices=("log", "declared"), default="log")
    ap.add_argument("--relinearise-at", choices=("filtered", "smoothed", "likelihood"))
    ap.add_argument("--r-position", default=None, help="fusion.noise_settings.r_position_m")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=YAML",
        help="a FusionConfig field for every robot, e.g. accel_step_noise=true",
    )
    a = ap.parse_args(argv)
    base = yaml.safe_load((ROOT / "config" / "config.yaml").read_text())
    rows = []
    t0 = time.perf_counter()
    for i in range(a.robots):
        cfg = draw_robot(base, i, a.seed)
        if a.r_position is not None:
            rp = a.r_position if a.r_position == "derived" else float(a.r_position)
            cfg["fusion"]["noise_settings"]["r_position_m"] = rp
        d = describe_robot(base, i, a.seed)
        t1 = time.perf_counter()
        try:
            over = {k: yaml.safe_load(v) for k, v in (kv.split("=", 1) for kv in a.set)}
            if a.relinearise_at:
                over["relinearise_at"] = a.relinearise_at
            s = evaluate_robot(cfg, a.mc, a.still_s, a.start, over)
        except Exception as exc:  # a robot the pipeline refuses is a result, not a crash
            s = {"error": f"{type(exc).__name__}: {exc}"}
        s.update(index=i, rate_hz=d["rate_hz"], wall_s=time.perf_counter() - t1)
        rows.append(s)
        print(f"robot {i:2d} done in {s['wall_s']:.1f} s", file=sys.stderr, flush=True)
    rows.sort(key=lambda s: -_badness(s) if "error" not in s else -1e9)
    head = f"{'robot':>5} {'Hz':>6} " + " ".join(f"{c:>22}" for c in _COLS) + "  nis_rej"
    print(head)
    for s in rows:
        if "error" in s:
            print(f"{s['index']:>5} {s['rate_hz']:6.1f} ERROR {s['error']}")
            continue
        vals = " ".join(f"{s.get(c, float('nan')):22.3f}" for c in _COLS)
        print(f"{s['index']:>5} {s['rate_hz']:6.1f} {vals}  {s['nis_rejected']:7d}")
    ok = [meets_floors(s) for s in rows if "error" not in s]
    print(f"floors ({', '.join(f'{k} {v}' for k, v in FLOORS.items())}):")
    for k in FLOORS:
        print(f"  {k:24s} met by {sum(o[k] for o in ok)}/{len(rows)} robots")
    print(f"all floors met by {sum(all(o.values()) for o in ok)}/{len(rows)} robots")
    print(f"wall time {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
