"""The bad-input corpus through the workflow (issue 19 item 7).

Each case is generated here, run through Snakemake (``-d`` a scratch directory, the CI
profile ``config/ci.yaml`` plus a small profile of the case) on only the stage under
test, and checked for: the exit status, the message (naming the file or key and what
was expected), no Python traceback, and no artifact of that stage left behind. A
repaired case (a gap, a cut CSV row) must succeed *and* say so in its metrics.

One simulated paper bag is shared by every data case (module fixture); the noise
stage is skipped by declared fallback models (``logs.stationary: null``), derived from
the simulator's sensor section of config/config.yaml, so a fusion run takes seconds.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from carfuse.metrics import read_metrics

REPO = Path(__file__).resolve().parents[1]
SNAKEMAKE = Path(sys.executable).with_name("snakemake")
T = 0.048  # [s] sample time of the paper scenario (config/config.yaml)

# Fallback noise models = the simulator's errors (config/config.yaml `sensors`):
# accelerometer: white 0.005 m/s^2 (r_white = 0.005^2) plus a bias random walk of density
# 2e-4 m/s^2/sqrt(s) (k2 = density^2 T); tachometer: its AR(1) a = 0.8, k2 = 0.0242;
# compass: Gauss-Markov beta = 1/s, std 0.01 rad -> a = exp(-beta T), k2 = std^2 (1 - a^2).
_A_C = math.exp(-1.0 * T)
FALLBACK = {
    "accel_x": {"model": "random_walk_plus_white", "a": 1.0, "k2": (2e-4) ** 2 * T,
                "r_white": 0.005**2, "sample_time_s": T},
    "accel_y": {"model": "random_walk_plus_white", "a": 1.0, "k2": (2e-4) ** 2 * T,
                "r_white": 0.005**2, "sample_time_s": T},
    "tachometer": {"model": "gauss_markov", "a": 0.8, "k2": 0.0242, "sample_time_s": T},
    "compass": {"model": "gauss_markov", "a": _A_C, "k2": 1e-4 * (1 - _A_C**2),
                "sample_time_s": T},
}  # fmt: skip
FAST = {
    "logs": {"stationary": None},
    "noise": {"fallback": FALLBACK},
    "fusion": {
        "estimators_config": {
            "estimators": ["odometry", "accelerometer", "compass", "kf_full", "rts"],
            "observability": False,
        },
        "mc": {"n_runs": 0},
    },
}


class Run:
    """A finished Snakemake run: exit status and everything it printed (stdout + stderr:
    Snakemake prints its errors on stdout, a job's stderr passes through)."""

    def __init__(self, proc: subprocess.CompletedProcess):
        self.returncode = proc.returncode
        self.stderr = proc.stdout + proc.stderr


def snakemake(workdir: Path, *args: str, snakefile: Path = REPO / "Snakefile") -> Run:
    env = {
        "OPENBLAS_NUM_THREADS": "1",
        "PATH": f"{SNAKEMAKE.parent}:/usr/bin:/bin",
        "HOME": str(workdir),
        "NUMBA_CACHE_DIR": os.environ.get("NUMBA_CACHE_DIR", str(workdir / ".numba")),
    }
    if "PYTHONPATH" in os.environ:
        env["PYTHONPATH"] = os.environ["PYTHONPATH"]
    proc = subprocess.run(
        [str(SNAKEMAKE), "-s", str(snakefile), "-d", str(workdir), "--cores", "1", *args],
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )
    return Run(proc)


def profile(path: Path, doc: dict | str) -> Path:
    path.write_text(doc if isinstance(doc, str) else yaml.safe_dump(doc))
    return path


def no_traceback(res) -> None:
    assert "Traceback (most recent call last)" not in res.stderr, res.stderr[-3000:]


@pytest.fixture(scope="module")
def paper_bag(tmp_path_factory) -> Path:
    """The simulated paper run (CI profile), once for the module."""
    wd = tmp_path_factory.mktemp("base")
    res = snakemake(wd, "results/simulate/paper.mcap", "--configfile", str(REPO / "config/ci.yaml"))
    assert res.returncode == 0, res.stderr[-3000:]
    return wd / "results/simulate/paper.mcap"


# ------------------------------------------------------------------ config values


CONFIG_CASES = [
    ("sensors:\n  accelerometer:\n    white_std: .nan\n",
     "key 'sensors.accelerometer.white_std': nan is not a finite number"),
    ("scenarios:\n  paper:\n    duration_s: .inf\n", "key 'scenarios.paper.duration_s': inf"),
    ("scenarios:\n  paper:\n    duration_s: 1.0e+12\n",
     "keys 'scenarios.paper.duration_s' / 'scenarios.paper.sample_time_s'"),
    ("scenarios:\n  paper:\n    sample_time_s: 1.0e-300\n", "expected at most limits.max_samples"),
    ("start_time_ns: 100000000000000000000000\n", "key 'start_time_ns'"),
    ("fusion:\n  mc:\n    n_runs: 1e12\n", "key 'fusion.mc.n_runs'"),
]  # fmt: skip


@pytest.mark.parametrize(("text", "message"), CONFIG_CASES)
def test_bad_config_value_refused_before_any_job(tmp_path, text, message):
    res = snakemake(tmp_path, "-n", "--configfile", str(profile(tmp_path / "p.yaml", text)))
    assert res.returncode != 0
    assert message in res.stderr, res.stderr[-3000:]
    assert "p.yaml" in res.stderr  # the file is named
    no_traceback(res)
    assert not (tmp_path / "results").exists()


def test_yaml_1_2_numbers_accepted_and_no_config_copy_needed(tmp_path):
    """`2.0e1`, `48e-3` are numbers; the workdir has no config/ (found beside the Snakefile)."""
    text = "scenarios:\n  paper:\n    duration_s: 2.0e1\n    sample_time_s: 48e-3\n"
    res = snakemake(tmp_path, "-n", "results/simulate/paper.mcap", "--configfile",
                    str(profile(tmp_path / "p.yaml", text)))  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]


@pytest.fixture()
def repo_copy(tmp_path) -> Path:
    """The workflow with its own config/config.yaml to break (Snakefile, workflow, config)."""
    dst = tmp_path / "repo"
    dst.mkdir()
    shutil.copy(REPO / "Snakefile", dst / "Snakefile")
    shutil.copytree(REPO / "workflow", dst / "workflow")
    shutil.copytree(REPO / "config", dst / "config")
    return dst


def _drop_section(text: str, key: str) -> str:
    lines = text.splitlines(keepends=True)
    start = next(i for i, ln in enumerate(lines) if ln.startswith(f"{key}:"))
    end = next(
        (i for i in range(start + 1, len(lines)) if lines[i][:1] not in (" ", "\n", "#")),
        len(lines),
    )
    return "".join(lines[:start] + lines[end:])


@pytest.mark.parametrize("section", ["fusion", "noise"])
def test_deleted_section_is_a_sentence(repo_copy, tmp_path, section):
    cfg = repo_copy / "config" / "config.yaml"
    cfg.write_text(_drop_section(cfg.read_text(), section))
    assert f"\n{section}:" not in cfg.read_text()
    res = snakemake(tmp_path / "wd", "-n", snakefile=repo_copy / "Snakefile")
    assert res.returncode != 0
    assert f"key '{section}': missing; this key is required" in res.stderr, res.stderr[-3000:]
    no_traceback(res)


def test_yaml_syntax_error_names_line_and_column(repo_copy, tmp_path):
    cfg = repo_copy / "config" / "config.yaml"
    lines = cfg.read_text().splitlines(keepends=True)
    n = next(i for i, ln in enumerate(lines) if ln.startswith("seed:"))
    lines[n] = "seed: [20090101\n"
    cfg.write_text("".join(lines))
    res = snakemake(tmp_path / "wd", "-n", snakefile=repo_copy / "Snakefile")
    assert res.returncode != 0
    # PyYAML notices the unclosed [ at the next key: a line at or after the broken one
    m = re.search(rf"{re.escape(str(cfg))}: line (\d+), column \d+: not valid YAML", res.stderr)
    assert m and int(m.group(1)) >= n + 1, res.stderr[-3000:]
    no_traceback(res)


# ------------------------------------------------------------------ data through the stages


def _bag_variant(paper_bag: Path, out: Path, edit) -> Path:
    """A copy of the paper bag with its signals edited by ``edit(signals)`` (truth kept)."""
    from carfuse.logs import read_metadata, read_signals, write_bag

    cfg = yaml.safe_load((REPO / "config/config.yaml").read_text())
    sig = read_signals(paper_bag, cfg["topic_map"])
    sig = {k: v[["t", "value"]].copy() for k, v in sig.items()}
    edit(sig)
    write_bag(out, sig, {k: cfg["topic_map"][k] for k in sig}, start_time_ns=cfg["start_time_ns"],
              metadata={"carfuse.truth": read_metadata(paper_bag)["carfuse.truth"]})  # fmt: skip
    return out


def _run_fusion(wd: Path, bag: Path, extra: dict | None = None):
    doc = json.loads(json.dumps(FAST))
    doc["logs"]["evaluation"] = str(bag)
    for k, v in (extra or {}).items():
        doc[k] = v
    p = profile(wd / "p.yaml", doc)
    # the run is named after the bag's stem (carfuse.stages.fusion.evaluation_runs)
    return snakemake(wd, f"results/fusion/metrics/run_{bag.stem}.json", "--configfile",
                     str(REPO / "config/ci.yaml"), str(p))  # fmt: skip


@pytest.mark.slow
def test_hole_spike_and_nan_are_counted_and_never_fed_on(paper_bag, tmp_path):
    """A 4 s hole in every sensor topic, a spike of 1e30 and a NaN: the run succeeds,
    every repair is in the metrics and the log, nothing bridged or fed to a filter."""

    def spoil(sig):
        for k, df in sig.items():
            if not k.startswith("truth"):
                sig[k] = df[~((df["t"] > 5.0) & (df["t"] < 9.0))].reset_index(drop=True)
        sig["accel_x"].loc[300, "value"] = 1e30  # a spike: outside 50 g
        sig["tachometer"].loc[50, "value"] = np.nan

    bag = _bag_variant(paper_bag, tmp_path / "spoilt.mcap", spoil)
    res = _run_fusion(tmp_path, bag)
    assert res.returncode == 0, res.stderr[-3000:]
    m = read_metrics(tmp_path / "results/fusion/metrics/run_spoilt.json")
    assert m["fusion.spoilt.repairs.gaps"] >= 5  # one per sensor topic
    assert m["fusion.spoilt.repairs.outliers"] == 1
    assert m["fusion.spoilt.repairs.nonfinite"] == 1
    log = (tmp_path / "results/logs/fusion/run_spoilt.log").read_text()
    assert "gap of 4.0" in log and "marked missing, not bridged" in log
    # every position error is finite: no 1e30 reached the navigation or a filter
    assert np.isfinite(m["fusion.spoilt.kf_full.pos_err_x_max_m"])
    assert m["fusion.spoilt.kf_full.pos_err_x_max_m"] < 10.0


@pytest.mark.slow
def test_two_sample_log_refused_with_a_sentence(paper_bag, tmp_path):
    def short(sig):
        for k in list(sig):
            sig[k] = sig[k].iloc[:2].reset_index(drop=True)

    bag = _bag_variant(paper_bag, tmp_path / "short.mcap", short)
    res = _run_fusion(tmp_path, bag)
    assert res.returncode != 0
    assert f"carfuse: {bag}: signal 'accel_x' has 2 usable sample(s)" in res.stderr
    no_traceback(res)
    assert not list((tmp_path / "results/fusion").rglob("*.json"))
    assert not list((tmp_path / "results/fusion").rglob("*.parquet"))


@pytest.mark.slow
def test_clock_change_in_every_topic_refused(paper_bag, tmp_path):
    def jump(sig):
        for df in sig.values():
            df.loc[df["t"] > 10.0, "t"] += 3600.0  # the rest of the log an hour later

    bag = _bag_variant(paper_bag, tmp_path / "jump.mcap", jump)
    res = _run_fusion(tmp_path, bag)
    assert res.returncode != 0
    assert f"carfuse: {bag}: signal " in res.stderr and "clock change" in res.stderr
    no_traceback(res)
    assert not (tmp_path / "results/fusion/estimates.parquet").exists()


# ------------------------------------------------------------------ CSV through import


def _csv_case(tmp_path: Path, text: str, policy: dict | None = None):
    data = tmp_path / "data"
    data.mkdir()
    (data / "run.csv").write_text(text)
    doc = {
        "simulate": {"scenarios": []},
        "data_dir": str(data),
        "import": {"csv": {"run": {"files": {"run": {
            "path": "run.csv", "time": {"seconds": "t"},
            "signals": {"tachometer": {"column": "w"}}}}}}},
    }  # fmt: skip
    if policy:
        doc["log_policy"] = policy
    p = profile(tmp_path / "p.yaml", doc)
    return snakemake(tmp_path, "results/import/run.mcap", "--configfile", str(p))


ROWS = "t,w\n" + "".join(f"{0.06 + 0.05 * i:.6f},{46.0 + i * 1e-3:.6f}\n" for i in range(60))


def test_csv_cut_inside_its_last_number_dropped_and_counted(tmp_path):
    res = _csv_case(tmp_path, ROWS + "3.060000,46.4")
    assert res.returncode == 0, res.stderr[-3000:]
    m = read_metrics(tmp_path / "results/import/metrics/run.json")
    assert m["import.run.repairs.truncated"] == 1 and m["import.run.n_samples"] == 60


def test_csv_cut_refused_by_policy(tmp_path):
    res = _csv_case(tmp_path, ROWS + "3.060000,46.4", {"truncated_rows": "error"})
    assert res.returncode != 0
    assert "run.csv: line 62 (the last) looks cut" in res.stderr, res.stderr[-3000:]
    no_traceback(res)
    assert not (tmp_path / "results/import/run.mcap").exists()


def test_csv_hour_jump_of_the_rest_refused(tmp_path):
    rows = ROWS.splitlines()
    body = [r if i < 40 else f"{float(r.split(',')[0]) + 3600:.6f},{r.split(',')[1]}"
            for i, r in enumerate(rows[1:])]  # fmt: skip
    res = _csv_case(tmp_path, "\n".join([rows[0], *body]) + "\n")
    assert res.returncode != 0
    assert "run.csv: signals ['tachometer']" in res.stderr and "clock change" in res.stderr
    no_traceback(res)
    assert not (tmp_path / "results/import/run.mcap").exists()


def test_csv_one_row_an_hour_off_dropped(tmp_path):
    rows = ROWS.splitlines()
    t, w = rows[30].split(",")
    rows[30] = f"{float(t) + 3600:.6f},{w}"
    res = _csv_case(tmp_path, "\n".join(rows) + "\n")
    assert res.returncode == 0, res.stderr[-3000:]
    m = read_metrics(tmp_path / "results/import/metrics/run.json")
    assert m["import.run.repairs.stamp_outliers"] == 1
    assert pd.isna(m.get("import.run.repairs.gaps")) or m["import.run.repairs.gaps"] == 0
