"""The CI regression check end to end: config/ci.yaml against the committed baseline.

One CI run (the module fixture) is compared with tests/regression/baseline_metrics.json;
deliberate regressions (tests/regression/perturbations/*.yaml, applied after
config/ci.yaml) rerun only what they change in a copy of that work directory and
must make the check fail with the table. ``make regression`` runs the same check
from the command line.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest
import yaml

from carfuse.metrics import read_metrics
from carfuse.regression import (
    RegressionError,
    ci_config,
    compare_metrics,
    main,
    read_baseline,
    run_ci,
    scale_config,
)

REPO = Path(__file__).resolve().parents[1]
BASELINE = REPO / "tests" / "regression" / "baseline_metrics.json"
PERTURBATIONS = REPO / "tests" / "regression" / "perturbations"

pytestmark = pytest.mark.skipif(
    not Path(sys.executable).with_name("snakemake").is_file(),
    reason="snakemake is not installed beside this Python",
)


@pytest.fixture(scope="module")
def baseline() -> dict:
    # The baseline is committed: its absence is a failure, not a skip.
    return read_baseline(BASELINE)


@pytest.fixture(scope="module")
def ci_run(tmp_path_factory) -> Path:
    """Work directory of one run of the CI configuration."""
    wd = tmp_path_factory.mktemp("ci") / "wd"
    run_ci(wd, REPO, cores=2)
    return wd


def test_ci_run_matches_baseline(ci_run, baseline):
    now = read_metrics(ci_run / "results" / "metrics.json")
    report = compare_metrics(baseline["data"]["metrics"], now, source=str(BASELINE))
    assert report.passed, (
        f"\n{report.table()}\n{report.summary()}\nIf intended: make regression-accept "
        "(tests/regression/README.md)"
    )


def test_ci_profile_overrides_key_by_key(ci_run):
    """Snakemake merged ci.yaml into config.yaml recursively: the stationary log has
    ci.yaml's duration (900 s) at config.yaml's T = 0.048 s, not the default 1800 s."""
    now = read_metrics(ci_run / "results" / "metrics.json")
    cfg = ci_config(REPO)["scenarios"]["stationary"]
    assert now["simulate.stationary.duration_s"] == pytest.approx(cfg["duration_s"], abs=1e-9)
    assert now["simulate.stationary.sample_time_s"] == pytest.approx(cfg["sample_time_s"])
    assert cfg["duration_s"] < 1800.0


# (perturbation file, metric prefixes of which at least one must fail). A
# perturbation whose prefixes no baseline metric has is skipped with the reason
# (e.g. a profile without the fusion stage cannot see a filter gain).
CASES = [
    pytest.param(
        "filter_gain_r_position_x100.yaml",
        ("fusion.",),
        id="filter_gain_r_position_x100",  # reruns only the fusion stage and what follows
    ),
    pytest.param(
        "tachometer_noise_x2.yaml",
        ("noise.tachometer.", "fusion."),
        id="tachometer_noise_x2",
        marks=pytest.mark.slow,  # reruns every vehicle scenario and what depends on it
    ),
]


@pytest.mark.parametrize(("perturbation", "prefixes"), CASES)
def test_deliberate_regression_fails_with_table(
    perturbation, prefixes, ci_run, baseline, tmp_path, capsys
):
    keys = baseline["data"]["metrics"]
    if not any(k.startswith(prefixes) for k in keys):
        pytest.skip(f"no baseline metric starts with {prefixes}: nothing can detect {perturbation}")
    wd = tmp_path / "wd"
    # A copy of the unperturbed run (mtimes and .snakemake metadata kept): Snakemake
    # reruns only the jobs whose params the perturbation changes, and what follows.
    shutil.copytree(ci_run, wd, symlinks=True)
    # The file holds factors on the CI configuration's values (it follows the defaults).
    factors = yaml.safe_load((PERTURBATIONS / perturbation).read_text())
    overlay = tmp_path / "perturbation.yaml"
    overlay.write_text(yaml.safe_dump(scale_config(ci_config(REPO), factors)))
    # Only what the metrics need: the figures of a perturbed run are not compared.
    out = run_ci(wd, REPO, configfiles=[overlay], cores=2, targets=["results/metrics.json"])
    report = compare_metrics(keys, read_metrics(out), source=str(BASELINE))
    failing = [r.metric for r in report.rows if r.fails]
    assert not report.passed, f"{perturbation} went unnoticed:\n{report.table()}"
    assert any(m.startswith(prefixes) for m in failing), report.table()
    # The command-line check exits 1 and prints the table naming every metric.
    capsys.readouterr()
    assert main(["check", "--metrics", str(out), "--baseline", str(BASELINE)]) == 1
    printed = capsys.readouterr().out
    assert printed.splitlines()[0].split()[:5] == [
        "metric",
        "baseline",
        "now",
        "tolerance",
        "direction",
    ]
    for key in keys:
        assert key in printed
    assert "FAIL" in printed


def test_failed_run_raises_with_the_log(tmp_path):
    """A config the schema refuses stops the run before any job; the error says why."""
    with pytest.raises(RegressionError, match="key 'seed'"):
        run_ci(tmp_path / "wd", REPO, overrides={"seed": -1}, cores=1)
    assert (tmp_path / "wd" / "ci_run.log").is_file()
    assert not (tmp_path / "wd" / "results" / "metrics.json").exists()


def test_run_past_its_time_limit_is_stopped(tmp_path):
    # 3 s: Snakemake's own start-up (~1 s dry run here) plus a first job cannot finish
    # the chain, which takes tens of seconds.
    with pytest.raises(RegressionError, match="exceeded 3"):
        run_ci(tmp_path / "wd", REPO, cores=1, timeout_s=3.0)
