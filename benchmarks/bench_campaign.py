"""Scale numbers of the Monte-Carlo campaign (issue 10): per-run cost, local wall time, SLURM.

Prints
1. the cost of one Monte-Carlo shard job's computation, measured in fresh processes
   (``carfuse.stages.fusion.run_fusion_mc_shard`` on the paper scenario, as the rule
   ``fusion_mc`` calls it) at two shard sizes: the fixed cost per job (imports, reading
   the bag, noise model) and the per-run cost (the slope), with the peak memory
   (``ru_maxrss``) against the rule's declared ``mem_mb``; and the merge of the
   campaign's shards (time, peak memory);
2. the wall time of a ``--runs`` campaign (default 1,000 runs, target < 10 min) through
   the same rules locally: ``snakemake --cores 2`` on the shards, merge, nominal copy
   and the figure ``results/figures/mc_envelopes.png``;
3. when a SLURM answers ``sinfo`` (or with ``--slurm``): a small campaign through
   ``--profile workflow/profiles/slurm``, and from it the cost per job through SLURM
   beyond the computation: ``wall x slots / jobs - runs per job x per-run cost - fixed``;
4. an ESTIMATE (not a measurement) of the campaign's wall time on N nodes from the
   measured per-run and per-job costs;
5. the merge's time and peak memory at ``--merge-runs`` runs (default 100,000) from
   synthetic shards of the real shape (the local campaign's repeated, seeds shifted).

The upstream stages (simulate, noise; default config) run once in a temporary
working directory, outside the timings. The machine is shared and noisy: read the
numbers, compare within one run; nothing is asserted.

Usage::

    .venv/bin/python benchmarks/bench_campaign.py [--runs 1000] [--runs-per-shard N]
        [--cores 2] [--slope-runs 200] [--slurm | --no-slurm] [--keep DIR]

``--runs-per-shard`` defaults to two shards per core (:func:`runs_per_shard_for`).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
SNAKEMAKE = Path(sys.executable).with_name("snakemake")
NOISE = ("accel_x", "accel_y", "tachometer", "compass")
UPSTREAM = ["results/simulate/paper.mcap"] + [f"results/noise/{s}.json" for s in NOISE]
CAMPAIGN_TARGETS = [
    "results/fusion/metrics/mc_level0.json",
    "results/fusion/mc_envelopes.parquet",
    "results/figures/mc_envelopes.png",
]

# One fresh process: run_fusion_mc_shard (or the merge) as the rule's script does,
# printing wall time and peak resident memory as JSON.
_SHARD = r"""
import json, resource, sys, time
cfg = json.loads(sys.argv[1])
t0 = time.perf_counter()
from carfuse.stages.fusion import NOISE_SENSORS, run_fusion_mc_shard
run_fusion_mc_shard("results/simulate/paper.mcap",
    {s: f"results/noise/{s}.json" for s in NOISE_SENSORS}, cfg, shard=0, level=0,
    out_json=sys.argv[2] + ".json", out_errors=sys.argv[2] + ".npy")
print(json.dumps({"wall": time.perf_counter() - t0,
                  "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""
_MERGE = r"""
import glob, json, resource, sys, time
cfg = json.loads(sys.argv[1])
t0 = time.perf_counter()
from carfuse.stages.fusion import run_fusion_mc_merge
key = lambda p: int(p.rsplit("_", 1)[-1].split(".")[0])
sh = sorted(glob.glob("results/fusion/mc/level0/shard_*[0-9].json"), key=key)
er = sorted(glob.glob("results/fusion/mc/level0/shard_*_errors.npy"),
            key=lambda p: int(p.split("shard_")[1].split("_")[0]))
run_fusion_mc_merge(sh, er, cfg, 0, sys.argv[2] + "_t.parquet", sys.argv[2] + "_e.parquet",
                    sys.argv[2] + "_m.json")
print(json.dumps({"wall": time.perf_counter() - t0, "shards": len(sh),
                  "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def _env() -> dict[str, str]:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg")
    env["PATH"] = f"{SNAKEMAKE.parent}:{env.get('PATH', '/usr/bin:/bin')}"
    env.setdefault("NUMBA_CACHE_DIR", str(REPO / ".venv" / "numba-cache"))
    return env


def runs_per_shard_for(runs: int, cores: int, waves: int = 2) -> int:
    """Runs per shard so that ``runs`` make ``waves`` shards per core (at least 1 run).

    A local shard job costs a fixed ~6 s (Snakemake, imports, the bag, the numba caches;
    measured, see 1.) beside its runs: fewer, longer jobs waste less, but with one wave
    a core that another job slows leaves the other idle at the end; two waves per core
    bound that tail to half a shard. The count depends on the run and core counts only,
    never on a timing (the results do not depend on the sharding at all: tested).
    """
    return max(1, math.ceil(runs / (waves * max(1, cores))))


#: CPU seconds (user + system) of the last :func:`snakemake` call and every process it
#: waited for (its jobs), from ``RUSAGE_CHILDREN``: on a shared machine the wall time
#: moves with the other jobs' load, the CPU time much less.
LAST_CPU_S = [0.0]


def _children_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def snakemake(workdir: Path, targets, configs, *args: str) -> tuple[float, str]:
    """Run snakemake in ``workdir``; (wall time [s], output). Exits on failure. Its CPU
    time (with its jobs') is left in :data:`LAST_CPU_S`."""
    cmd = [str(SNAKEMAKE), *targets, "-s", str(REPO / "Snakefile"), "-d", str(workdir), *args]
    cmd += ["--configfile", *map(str, configs)]
    t0, c0 = time.perf_counter(), _children_cpu()
    res = subprocess.run(cmd, capture_output=True, text=True, env=_env())
    dt = time.perf_counter() - t0
    LAST_CPU_S[0] = _children_cpu() - c0
    out = res.stdout + res.stderr
    if res.returncode != 0:
        sys.stderr.write(out[-4000:])
        raise SystemExit(f"snakemake failed ({res.returncode}) in {workdir}")
    return dt, out


def job_count(out: str) -> dict[str, int]:
    m = re.search(r"Job stats:\n.*?\n-+\s+-+\n(.*?)\n\s*total\s+\d+", out, re.S)
    return {ln.split()[0]: int(ln.split()[1]) for ln in m.group(1).splitlines()} if m else {}


_STAMP = re.compile(r"^\[(\w{3} \w{3} +\d+ \d\d:\d\d:\d\d \d{4})\]$")


def job_walls(out: str) -> list[dict]:
    """Each job of a Snakemake output: rule, wildcards, start and end [s] from the first
    stamp (Snakemake stamps to the second, so each figure is +- 1 s), in start order."""
    t0 = now = None
    jobs: dict[int, dict] = {}
    pending = None
    for line in out.splitlines():
        m = _STAMP.match(line.strip())
        if m:
            now = time.mktime(time.strptime(m.group(1), "%a %b %d %H:%M:%S %Y"))
            t0 = now if t0 is None else t0
            continue
        s = line.strip()
        if m := re.match(r"^(?:local)?rule (\w+):$", s):
            pending = {"rule": m.group(1), "wildcards": "", "start": now - t0}
        elif pending is not None and (m := re.match(r"^jobid: (\d+)$", s)):
            jobs[int(m.group(1))] = pending
        elif pending is not None and s.startswith("wildcards: "):
            pending["wildcards"] = s[len("wildcards: ") :]
        elif m := re.match(r"^Finished jobid: (\d+)", s):
            if int(m.group(1)) in jobs:
                jobs[int(m.group(1))]["end"] = now - t0
    return sorted((j for j in jobs.values() if "end" in j), key=lambda j: j["start"])


def print_job_walls(out: str) -> None:
    """The per-job wall breakdown of a campaign (from Snakemake's own stamps)."""
    rows = job_walls(out)
    if not rows:
        print("  (no job stamps in Snakemake's output)")
        return
    print("  per job (Snakemake's stamps, +-1 s; start/end from its first stamp):")
    for j in rows:
        print(
            f"    {j['rule']:22s} {j['wildcards'][:28]:28s} {j['start']:6.0f} -> {j['end']:6.0f} s"
            f"  {j['end'] - j['start']:6.0f} s"
        )
    by: dict[str, float] = {}
    for j in rows:
        by[j["rule"]] = by.get(j["rule"], 0.0) + j["end"] - j["start"]
    print("  job-seconds per rule: " + ", ".join(f"{r} {v:.0f} s" for r, v in by.items()))
    shard_end = max((j["end"] for j in rows if j["rule"] == "fusion_mc"), default=None)
    if shard_end is not None:
        end = max(j["end"] for j in rows)
        print(
            f"  shards done at {shard_end:.0f} s, the campaign at {end:.0f} s: a serial tail of "
            f"{end - shard_end:.0f} s after the last shard (the jobs that wait for every shard)"
        )


def requested(out: str, rule: str) -> tuple[str, str]:
    """(mem_mb, runtime) that Snakemake printed for the first job of ``rule``."""
    m = re.search(rf"\n(?:local)?rule {rule}:\n(?:.*\n)*?\s+resources: (.*)\n", out)
    res = dict(kv.split("=", 1) for kv in m.group(1).split(", ")) if m else {}
    return res.get("mem_mb", "?"), res.get("runtime", "?")


def fusion_params(workdir: Path, configs) -> dict:
    """The rule's params (carfuse.stages.params.fusion_params) of the merged config."""
    from snakemake.utils import update_config

    from carfuse.stages.params import fusion_params as fp

    cfg = yaml.safe_load((workdir / "config" / "config.yaml").read_text())
    for c in configs:
        update_config(cfg, yaml.safe_load(Path(c).read_text()))
    return fp(cfg)


def in_process(workdir: Path, code: str, params: dict, tag: str) -> dict:
    res = subprocess.run(
        [sys.executable, "-c", code, json.dumps(params), str(workdir / f"_bench_{tag}")],
        cwd=workdir,
        capture_output=True,
        text=True,
        env=_env(),
    )
    if res.returncode != 0:
        sys.stderr.write(res.stderr[-3000:])
        raise SystemExit("in-process measurement failed")
    return json.loads(res.stdout.strip().splitlines()[-1])


def campaign_config(path: Path, n_runs: int, per: int) -> Path:
    path.write_text(yaml.safe_dump({"fusion": {"mc": {"n_runs": n_runs, "runs_per_shard": per}}}))
    return path


def copy_upstream(src: Path, dst: Path) -> Path:
    shutil.copytree(
        src,
        dst,
        symlinks=True,
        copy_function=shutil.copy2,  # Snakemake compares mtimes
        ignore=shutil.ignore_patterns("locks", "log", "slurm_logs", "incomplete"),
    )
    return dst


def slurm_slots() -> int | None:
    """CPUs of the default partition's idle/mixed nodes, or None when SLURM does not answer."""
    if not shutil.which("sinfo"):
        return None
    res = subprocess.run(["sinfo", "-h", "-o", "%T %C"], capture_output=True, text=True)
    if res.returncode != 0:
        return None
    total = 0
    for line in res.stdout.splitlines():
        state, cpus = line.split()
        if state.rstrip("*") in ("idle", "mixed", "allocated"):
            total += int(cpus.split("/")[3])  # A/I/O/T: total
    return total or None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000, help="runs of the local campaign")
    ap.add_argument(
        "--runs-per-shard",
        type=int,
        default=None,
        help="default: two shards per core (shards_for_cores)",
    )
    ap.add_argument("--cores", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3, help="repeats of the in-process timing")
    ap.add_argument("--slurm-runs", type=int, default=40, help="runs of the SLURM campaign")
    ap.add_argument("--slurm-runs-per-shard", type=int, default=5)
    ap.add_argument("--cores-per-node", type=int, default=32, help="for the N-node estimate")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--slurm", action="store_true", help="require the SLURM part")
    g.add_argument("--no-slurm", action="store_true", help="skip the SLURM part")
    ap.add_argument("--keep", type=Path, help="work in this directory and keep it")
    ap.add_argument(
        "--slope-runs",
        type=int,
        default=200,
        help="seeds of the larger timed shard of 1. (the slope's second point; the "
        "per-run cost does not depend on the shard size, so a few hundred suffice)",
    )
    ap.add_argument(
        "--merge-runs",
        type=int,
        default=100_000,
        help="runs of the merge-memory measurement (0: skip; synthetic shards, see 5.)",
    )
    args = ap.parse_args()
    if args.runs_per_shard is None:
        args.runs_per_shard = runs_per_shard_for(args.runs, args.cores)

    root = args.keep or Path(tempfile.mkdtemp(prefix="carfuse-bench-campaign-"))
    root.mkdir(parents=True, exist_ok=True)
    try:
        run(args, root)
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)


def run(args, root: Path) -> None:
    up = root / "upstream"
    (up / "config").mkdir(parents=True, exist_ok=True)
    shutil.copy(REPO / "config" / "config.yaml", up / "config" / "config.yaml")
    big = campaign_config(root / "campaign.yaml", args.runs, args.runs_per_shard)
    t_up, _ = snakemake(up, UPSTREAM, [big], "--cores", str(args.cores))
    print(f"upstream (simulate + noise, default config, not in the figures below): {t_up:.1f} s")

    # 1. A shard job's computation, in fresh processes, at two sizes.
    params = fusion_params(up, [big])
    small_n, large_n = 5, max(6, args.slope_runs)
    walls: dict[int, list[float]] = {small_n: [], large_n: []}
    rss: dict[int, float] = {}
    for _ in range(args.repeats):
        for n in (small_n, large_n):
            p = json.loads(json.dumps(params))
            p["fusion"]["mc"].update(n_runs=n, runs_per_shard=n)
            r = in_process(up, _SHARD, p, f"shard{n}")
            walls[n].append(r["wall"])
            rss[n] = max(rss.get(n, 0.0), r["rss_mb"])
    w_small, w_large = (statistics.median(walls[n]) for n in (small_n, large_n))
    t_run = (w_large - w_small) / (large_n - small_n)
    t_fixed = w_small - small_n * t_run
    t_shard = t_fixed + args.runs_per_shard * t_run
    print(
        f"\nper-run cost (median of {args.repeats}, slope {small_n} -> {large_n} seeds, "
        f"estimators {params['fusion']['mc']['estimators']}): {t_run:.3f} s/run"
    )
    print(f"fixed cost of a shard job's script (imports, bag, noise model): {t_fixed:.2f} s")
    print(
        f"a shard of {args.runs_per_shard} runs: {t_shard:.1f} s of computation; peak memory "
        f"{rss[small_n]:.0f} MB ({small_n} runs), {rss[large_n]:.0f} MB ({large_n} runs)"
    )

    # 2. The campaign locally, through the rules.
    loc = copy_upstream(up, root / "local")
    t_loc, out = snakemake(loc, CAMPAIGN_TARGETS, [big], "--cores", str(args.cores))
    jobs = job_count(out)
    n_jobs = sum(jobs.values())
    req = {r: requested(out, r) for r in ("fusion_mc", "fusion_mc_merge")}
    print(
        f"\nlocal campaign, {args.runs} runs in {jobs.get('fusion_mc', 0)} shards of "
        f"{args.runs_per_shard}, --cores {args.cores}: {t_loc:.1f} s wall ({t_loc / 60:.1f} min; "
        f"target < 10 min), {n_jobs} jobs {dict(jobs)}"
    )
    print_job_walls(out)
    cpu = LAST_CPU_S[0]
    print(
        f"  CPU time of Snakemake and its jobs: {cpu:.0f} CPU-s ({1e3 * cpu / args.runs:.1f} ms "
        f"per run), i.e. {cpu / args.cores:.0f} s on {args.cores} otherwise idle cores "
        f"(load at the end: {os.getloadavg()[0]:.1f})"
    )
    compute = args.runs * t_run + jobs.get("fusion_mc", 0) * t_fixed
    print(
        f"  of which shard computation {compute:.0f} CPU-s, i.e. {compute / args.cores:.0f} s "
        f"on {args.cores} cores; Snakemake + script start-up per local job: "
        f"{(t_loc * args.cores - compute) / n_jobs:.2f} slot-s"
    )
    m = in_process(loc, _MERGE, params, "merge")
    print(f"  merge of {m['shards']} shards: {m['wall']:.1f} s, peak memory {m['rss_mb']:.0f} MB")
    for r, (mem, rt) in req.items():
        print(f"  rule {r} requests mem_mb={mem}, runtime={rt} min (first attempt)")
    fig = loc / "results" / "figures" / "mc_envelopes.png"
    print(f"  figure: {fig} ({fig.stat().st_size} bytes)" + (" [kept]" if args.keep else ""))

    # 5. The merge at --merge-runs runs (before SLURM: it needs only the local shards).
    if args.merge_runs > 0:
        merge_at_scale(loc, root / "merge_scale", args.merge_runs, params)

    # 3. Through SLURM, a small campaign.
    slots = None if args.no_slurm else slurm_slots()
    t_job_slurm = None
    if slots is None:
        if args.slurm:
            raise SystemExit("--slurm: no SLURM answers sinfo (start one: .ci/slurm/start.sh)")
        print("\nSLURM: no SLURM answers sinfo here; per-job overhead not measured")
    else:
        small = campaign_config(
            root / "campaign_small.yaml", args.slurm_runs, args.slurm_runs_per_shard
        )
        rows = {}
        for name, extra in (
            ("local", ["--cores", str(args.cores)]),
            ("slurm", ["--profile", str(REPO / "workflow/profiles/slurm")]),
            (
                "slurm_fast_poll",
                [
                    "--profile",
                    str(REPO / "workflow/profiles/slurm"),
                    "--seconds-between-status-checks",
                    "1",
                    "--slurm-init-seconds-before-status-checks",
                    "1",
                ],
            ),
        ):
            wd = copy_upstream(up, root / f"small_{name}")
            t, out = snakemake(wd, ["results/fusion/metrics/mc_level0.json"], [small], *extra)
            rows[name] = (t, sum(job_count(out).values()))
        n_sh = math.ceil(args.slurm_runs / args.slurm_runs_per_shard)
        compute = args.slurm_runs * t_run + n_sh * t_fixed
        par = min(slots, args.cores) if slots else args.cores
        print(
            f"\nsmall campaign ({args.slurm_runs} runs, {n_sh} shards + merge), "
            f"{slots} SLURM CPU slots:"
        )
        for name, (t, nj) in rows.items():
            per_job = (t * par - compute) / nj
            print(
                f"  {name:16s} {t:6.1f} s wall, {nj} jobs: {t / nj:5.1f} s/job; cost per job "
                f"beyond the computation {per_job:5.1f} slot-s"
            )
        t_job_slurm = (rows["slurm"][0] * par - compute) / rows["slurm"][1]
        print(
            "  (the profile's status polling waits 40 s after a job ends, +10 s per check "
            "that sees none end: with jobs of seconds it dominates; with jobs of minutes "
            "it is a few per cent)"
        )

    # 4. ESTIMATE on N nodes: waves of shard jobs, then the merge.
    c = args.cores_per_node
    overhead = t_job_slurm if t_job_slurm is not None else 30.0
    src = "measured above" if t_job_slurm is not None else "ASSUMED, not measured here"
    print(
        f"\nESTIMATE (not measured): campaign wall time on N nodes of {c} cores =\n"
        f"  ceil(shards / (N x {c})) x (overhead + {t_fixed:.1f} s + runs/shard x {t_run:.3f} s)"
        f" + merge,\n  per-job overhead {overhead:.0f} s ({src}); merge time scaled "
        f"linearly from {args.runs} runs; queue waits and file-system contention not included"
    )
    print(
        f"  {'runs':>8s} {'per shard':>9s} {'jobs':>6s} "
        + " ".join(f"{'N=' + str(n):>9s}" for n in (1, 4, 16, 64))
    )
    for runs, per in (
        (args.runs, args.runs_per_shard),
        (args.runs, 250),
        (10_000, 250),
        (100_000, 1000),
    ):
        shards = math.ceil(runs / per)
        t_sh = overhead + t_fixed + per * t_run
        t_merge = overhead + m["wall"] * runs / args.runs
        cells = [_fmt(math.ceil(shards / (n * c)) * t_sh + t_merge) for n in (1, 4, 16, 64)]
        print(f"  {runs:8d} {per:9d} {shards:6d} " + " ".join(f"{x:>9s}" for x in cells))


def merge_at_scale(loc: Path, dst: Path, n_runs: int, params: dict) -> None:
    """Peak memory and time of the merge of ``n_runs`` runs: the local campaign's shards
    repeated (JSON rows with shifted seeds, the error arrays linked) up to ``n_runs``,
    merged by the rule's function in a fresh process. SYNTHETIC shards of the real shape
    (same estimators, instants, metric columns): the numbers repeat, the sizes are real."""
    from carfuse.artifacts import read_json_artifact, write_json_artifact

    src = sorted((loc / "results/fusion/mc/level0").glob("shard_*[0-9].json"))
    shards = [read_json_artifact(p, kind="mc_shard") for p in src]
    per_copy = sum(len(sh["data"]["rows"]) for sh in shards)
    out = dst / "results/fusion/mc/level0"
    out.mkdir(parents=True, exist_ok=True)
    k, made = 0, 0
    while made < n_runs:
        for p, sh in zip(src, shards, strict=True):
            if made >= n_runs:
                break
            d = json.loads(json.dumps(sh["data"]))
            d["rows"] = [dict(r, seed=r["seed"] + k * per_copy) for r in d["rows"]]
            write_json_artifact(out / f"shard_{made}.json", "mc_shard", d, sh.get("provenance"))
            os.symlink(p.with_name(p.stem + "_errors.npy"), out / f"shard_{made}_errors.npy")
            made += len(d["rows"])
        k += 1
    m = in_process(dst, _MERGE, params, "merge_scale")
    print(
        f"\nmerge of {made:,} runs ({m['shards']} shards; SYNTHETIC: the local shards repeated "
        f"with shifted seeds): {m['wall']:.1f} s, peak memory {m['rss_mb']:.0f} MB "
        f"(floor: <= 2 GB at 100,000 runs)"
    )
    shutil.rmtree(dst, ignore_errors=True)


def _fmt(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 120 else f"{seconds / 60:.1f} min"


if __name__ == "__main__":
    main()
