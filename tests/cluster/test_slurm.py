"""A Monte-Carlo campaign through a real SLURM (issue 10), against the same campaign run locally.

Runs only with ``CARFUSE_CLUSTER_TEST=1`` and a SLURM that answers ``sinfo`` (``make
test-cluster`` starts a single-node one with ``.ci/slurm/start.sh`` and stops it
afterwards); the normal ``pytest`` run skips this module.

What it checks, each in its own temporary working directory (``snakemake -s
<repo>/Snakefile -d <dir>``, so nothing touches the checkout's ``results/``):

1. the campaign's jobs (shards and merges) went through SLURM: every one was
   submitted with a SLURM job id, has its SLURM log, and SLURM itself records the
   merge jobs as COMPLETED;
2. the merged metrics, run table and envelopes equal those of the same campaign run
   locally (``--cores 2``) bit for bit — the executor changes nothing in the numbers;
3. a shard cancelled with ``scancel`` while its script runs (``--retries 0``) fails
   the run, leaves none of its outputs and no merge output, while the other shards
   finish (``keep-going``) and equal the local ones;
4. the rerun does only the missing shard and the merge; that shard is cancelled once
   more and the profile's ``retries`` resubmit it, and the result again equals the
   local run.

The upstream stages (simulate, noise) run once, locally, and are copied with their
Snakemake metadata into each working directory, so that the budget (~5 min with the
install of SLURM on a fresh machine) goes to the campaign itself.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]
SNAKEMAKE = Path(sys.executable).with_name("snakemake")
PROFILE = REPO / "workflow" / "profiles" / "slurm"

pytestmark = [
    pytest.mark.cluster,
    pytest.mark.skipif(
        os.environ.get("CARFUSE_CLUSTER_TEST") != "1",
        reason="cluster test: set CARFUSE_CLUSTER_TEST=1 with a running SLURM (make test-cluster)",
    ),
]

# The campaign: 2 noise levels x 2 shards of 10 seeds. Ten seeds keep a shard's
# script running for a few seconds, long enough to be cancelled mid-run (test 3),
# and the job count small (the SLURM executor polls squeue every few seconds).
# headline: log keeps the headline run (an upstream target) independent of the campaign,
# so every campaign job (both levels' shards) runs in the tested step, not upstream.
CAMPAIGN = {
    "fusion": {
        "mc": {"n_runs": 20, "runs_per_shard": 10, "noise_scales": [1.0, 2.0], "headline": "log"}
    }
}
LEVELS = (0, 1)
SHARDS = (0, 1)
MERGE_OUTPUTS = {
    k: [
        f"results/fusion/metrics/mc_level{k}.json",
        f"results/fusion/mc/level{k}/runs.parquet",
        f"results/fusion/mc/level{k}/envelopes.parquet",
    ]
    for k in LEVELS
}
TARGETS = [p for k in LEVELS for p in MERGE_OUTPUTS[k]]
# The headline run's metrics too: the level-0 merge places it in the distribution.
UPSTREAM_TARGETS = ["results/simulate/paper.mcap", "results/fusion/metrics/run_paper.json"] + [
    f"results/noise/{s}.json" for s in ("accel_x", "accel_y", "tachometer", "compass")
]

SUBMITTED = re.compile(r"Job (\d+) has been submitted with SLURM jobid (\d+) \(log: (\S+?)\)\.")
# The SLURM executor's polling: first check after --seconds-between-status-checks,
# after a finished job --slurm-init-seconds-before-status-checks, +10 s per empty
# check. Short intervals keep the test short; a real site keeps the defaults.
FAST_POLL = [
    "--seconds-between-status-checks",
    "1",
    "--slurm-init-seconds-before-status-checks",
    "1",
]


def _shard_files(k: int, s: int) -> list[str]:
    return [
        f"results/fusion/mc/level{k}/shard_{s}.json",
        f"results/fusion/mc/level{k}/shard_{s}_errors.npy",
    ]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.update(
        OPENBLAS_NUM_THREADS="1",
        MPLBACKEND="Agg",
        PATH=f"{SNAKEMAKE.parent}:{env.get('PATH', '/usr/bin:/bin')}",
    )
    env.setdefault("NUMBA_CACHE_DIR", str(REPO / ".venv" / "numba-cache"))
    return env


def _cmd(workdir: Path, configs: list[Path], *args: str) -> list[str]:
    # --configfile takes several values: it goes last, after the targets and options.
    return [
        str(SNAKEMAKE),
        *TARGETS,
        "-s",
        str(REPO / "Snakefile"),
        "-d",
        str(workdir),
        *args,
        "--configfile",
        *map(str, configs),
    ]


def _run(workdir: Path, configs: list[Path], *args: str, timeout: float = 400):
    res = subprocess.run(
        _cmd(workdir, configs, *args), capture_output=True, text=True, env=_env(), timeout=timeout
    )
    return res.returncode, res.stdout + res.stderr


def _job_stats(output: str) -> Counter:
    """Snakemake's "Job stats" table (the jobs it is about to run), rule -> count."""
    m = re.search(r"Job stats:\n.*?\n-+\s+-+\n(.*?)\n\s*total\s+\d+", output, re.S)
    assert m, "no 'Job stats' table in snakemake's output:\n" + output[-3000:]
    return Counter({ln.split()[0]: int(ln.split()[1]) for ln in m.group(1).splitlines()})


def _submissions(output: str) -> list[tuple[str, int]]:
    """(rule, SLURM job id) of every "submitted with SLURM jobid" line, in order."""
    out = []
    for _jobid, slurm_id, log in SUBMITTED.findall(output):
        rule = re.search(r"/slurm_logs/rule_([A-Za-z0-9_]+?)/", log)
        assert rule, f"SLURM log path {log} does not name the rule"
        out.append((rule.group(1), int(slurm_id)))
    return out


def _squeue(workdir: Path) -> list[tuple[int, str, str]]:
    """(job id, state, comment) of the SLURM jobs whose working directory is ``workdir``."""
    res = subprocess.run(
        ["squeue", "--states=all", "--noheader", "--format=%i|%T|%k|%Z"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    rows = []
    for line in res.stdout.splitlines():
        jid, state, comment, wd = line.strip().split("|", 3)
        if Path(wd) == workdir:
            rows.append((int(jid), state, comment))
    return rows


def _copy_workdir(src: Path, dst: Path) -> Path:
    """A copy of a working directory with its results and Snakemake metadata (not locks, logs)."""
    shutil.copytree(
        src,
        dst,
        symlinks=True,
        copy_function=shutil.copy2,  # keep the mtimes: Snakemake compares them
        ignore=shutil.ignore_patterns("locks", "log", "slurm_logs", "incomplete"),
    )
    return dst


def _data(path: Path):
    return json.loads(path.read_text())["data"]


def _assert_same_outputs(a: Path, b: Path, rel: list[str]) -> None:
    """JSON artifacts: equal ``data``; parquet: equal bytes (both bit for bit)."""
    for r in rel:
        pa, pb = a / r, b / r
        assert pa.is_file() and pb.is_file(), f"{r}: missing in {a if not pa.is_file() else b}"
        if r.endswith(".json"):
            # JSON floats are written with repr, which round-trips exactly.
            assert _data(pa) == _data(pb), f"{r}: data differs between {a} and {b}"
        else:
            assert pa.read_bytes() == pb.read_bytes(), f"{r}: bytes differ between {a} and {b}"


def _cancel_running_shard(proc: subprocess.Popen, workdir: Path, level: int, timeout: float):
    """scancel the first fusion_mc job of ``level`` whose script has started; its shard."""
    deadline = time.monotonic() + timeout
    prefix = f"rule_fusion_mc_wildcards_{level}_"
    while time.monotonic() < deadline and proc.poll() is None:
        for jid, state, comment in _squeue(workdir):
            if state != "RUNNING" or not comment.startswith(prefix):
                continue
            shard = int(comment[len(prefix) :])
            # The rule's log is opened when the script enters the stage: cancel then,
            # so the job dies inside the computation, not while Snakemake starts up.
            if (workdir / f"results/logs/fusion/mc/level{level}_shard_{shard}.log").exists():
                subprocess.run(["scancel", str(jid)], check=True, timeout=30)
                return jid, shard
        time.sleep(0.1)
    return None, None


@pytest.fixture(scope="module")
def slurm_up() -> None:
    res = subprocess.run(["sinfo", "-h", "-o", "%P %T"], capture_output=True, text=True)
    # CARFUSE_CLUSTER_TEST=1 promises a SLURM: its absence is a failure, not a skip.
    assert res.returncode == 0 and re.search(r"\b(idle|mixed|allocated)\b", res.stdout), (
        f"CARFUSE_CLUSTER_TEST=1 but SLURM does not answer: sinfo -> {res.stdout}{res.stderr}"
        " (start it with .ci/slurm/start.sh)"
    )


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> tuple[Path, list[Path]]:
    """The upstream stages, run once locally; the campaign config files."""
    root = tmp_path_factory.mktemp("cluster")
    campaign = root / "campaign.yaml"
    campaign.write_text(yaml.safe_dump(CAMPAIGN))
    configs = [REPO / "config" / "ci.yaml", campaign]
    up = root / "upstream"
    (up / "config").mkdir(parents=True)
    shutil.copy(REPO / "config" / "config.yaml", up / "config" / "config.yaml")
    res = subprocess.run(
        [
            str(SNAKEMAKE),
            *UPSTREAM_TARGETS,
            "-s",
            str(REPO / "Snakefile"),
            "-d",
            str(up),
            "--cores",
            "2",
            "--configfile",
            *map(str, configs),
        ],
        capture_output=True,
        text=True,
        env=_env(),
        timeout=300,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    return up, configs


@pytest.fixture(scope="module")
def local(base) -> Path:
    up, configs = base
    wd = _copy_workdir(up, up.parent / "local")
    rc, out = _run(wd, configs, "--cores", "2")
    assert rc == 0, out[-3000:]
    # Only the campaign ran: the copied upstream outputs were up to date.
    assert _job_stats(out) == Counter(fusion_mc=4, fusion_mc_merge=2), out[-3000:]
    return wd


@pytest.fixture(scope="module")
def slurm(base, slurm_up) -> tuple[Path, str]:
    up, configs = base
    wd = _copy_workdir(up, up.parent / "slurm")
    rc, out = _run(wd, configs, "--profile", str(PROFILE), *FAST_POLL)
    assert rc == 0, out[-3000:]
    return wd, out


def test_campaign_jobs_went_through_slurm(slurm):
    wd, out = slurm
    assert _job_stats(out) == Counter(fusion_mc=4, fusion_mc_merge=2)
    subs = _submissions(out)
    assert Counter(rule for rule, _ in subs) == Counter(fusion_mc=4, fusion_mc_merge=2), out[-3000:]
    ids = [i for _, i in subs]
    assert len(set(ids)) == len(ids)
    # The profile keeps SLURM's per-job logs: one per job, named by its SLURM id.
    for rule, jid in subs:
        logs = list((wd / ".snakemake" / "slurm_logs" / f"rule_{rule}").rglob(f"{jid}.log"))
        assert len(logs) == 1, f"no SLURM log for job {jid} ({rule})"
        assert f"(Rule: {rule})" in logs[0].read_text()
    # SLURM's own record (kept MinJobAge = 300 s after the end): the merges, last to
    # finish, are COMPLETED jobs of this working directory.
    states = {jid: (state, comment) for jid, state, comment in _squeue(wd)}
    for rule, jid in subs:
        if rule == "fusion_mc_merge":
            assert states.get(jid, ("?", ""))[0] == "COMPLETED", (jid, states.get(jid))
            assert states[jid][1].startswith("rule_fusion_mc_merge_wildcards_")


def test_slurm_campaign_equals_local_bit_for_bit(slurm, local):
    wd, _ = slurm
    shards = [f for k in LEVELS for s in SHARDS for f in _shard_files(k, s)]
    _assert_same_outputs(local, wd, TARGETS + shards)
    m = _data(wd / "results/fusion/metrics/mc_level0.json")
    assert m["fusion.mc.n_runs"] == 20  # every seed of the level reached the merge


def test_cancelled_shard_never_reaches_merge_and_rerun_does_only_it(slurm, local, base):
    _, configs = base
    wd = _copy_workdir(slurm[0], slurm[0].parent / "failure")
    # Redo level 0 of the campaign: its shards, merge and logs go; level 1 stays done.
    for rel in [f for s in SHARDS for f in _shard_files(0, s)] + MERGE_OUTPUTS[0]:
        (wd / rel).unlink()
    for s in SHARDS:
        (wd / f"results/logs/fusion/mc/level0_shard_{s}.log").unlink(missing_ok=True)

    # --retries 0 overrides the profile: a cancelled job is reported, not resubmitted.
    cmd = _cmd(wd, configs, "--profile", str(PROFILE), *FAST_POLL, "--retries", "0")
    with subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=_env()
    ) as proc:
        jid, shard = _cancel_running_shard(proc, wd, level=0, timeout=240)
        out, _ = proc.communicate(timeout=400)
    assert jid is not None, "no running fusion_mc job to cancel:\n" + out[-3000:]
    assert proc.returncode != 0, "the run succeeded although a shard was cancelled"
    assert f"SLURM-job '{jid}' failed" in out and "CANCELLED" in out, out[-3000:]
    # Neither the cancelled shard's outputs nor any merge output of the level exist.
    for rel in _shard_files(0, shard) + MERGE_OUTPUTS[0]:
        assert not (wd / rel).exists(), f"{rel} exists after the shard was cancelled"
    # The other shard finished (keep-going) and equals the local run's.
    other = 1 - shard
    _assert_same_outputs(local, wd, _shard_files(0, other))

    # The rerun, with the profile's retries: only the missing shard and the merge run.
    # Its shard is cancelled once more while running: the profile resubmits it.
    (wd / f"results/logs/fusion/mc/level0_shard_{shard}.log").unlink(missing_ok=True)
    cmd = _cmd(wd, configs, "--profile", str(PROFILE), *FAST_POLL)
    with subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=_env()
    ) as proc:
        jid2, shard2 = _cancel_running_shard(proc, wd, level=0, timeout=240)
        out, _ = proc.communicate(timeout=400)
    assert proc.returncode == 0, out[-3000:]
    assert _job_stats(out) == Counter(fusion_mc=1, fusion_mc_merge=1), out[-3000:]
    assert (jid2, shard2) != (None, None), "the rerun's shard was not cancelled:\n" + out[-3000:]
    assert shard2 == shard
    # The cancelled attempt, its resubmission, the merge.
    assert [r for r, _ in _submissions(out)] == ["fusion_mc", "fusion_mc", "fusion_mc_merge"]
    assert "Trying to restart job" in out
    _assert_same_outputs(local, wd, TARGETS + [f for s in SHARDS for f in _shard_files(0, s)])
