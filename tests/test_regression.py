"""The regression machinery on synthetic metric files (fast; no workflow run).

The end-to-end check of the CI configuration against the committed baseline is in
tests/test_regression_ci.py.
"""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
import yaml

from carfuse.artifacts import provenance
from carfuse.config import validate_config
from carfuse.metrics import write_metrics
from carfuse.regression import (
    RegressionError,
    accept_baseline,
    baseline_provenance,
    ci_config,
    compare_metrics,
    derive_baseline,
    direction_for,
    main,
    merge_config,
    read_baseline,
    seed_keys,
    seed_list,
    write_baseline,
)


# --------------------------------------------------------------------------- rules
@pytest.mark.parametrize(
    ("key", "value", "expected"),
    [
        # The metric names of the issues (docs/contracts.md "Metrics").
        ("motor_id.drive.fit_percent_validation", 97.5, "higher"),
        ("motor_id.drive.coef_max_rel_error", 0.01, "lower"),
        ("motor_id.drive.ci95_covers_truth", True, "higher"),
        ("motor_id.drive.ci95_covered_count", 4, "higher"),
        ("vehicle_id.param_max_rel_error", 0.05, "lower"),
        ("vehicle_id.fit_percent_validation_omega", 90.0, "higher"),
        ("vehicle_id.fit_percent_validation_delta", 90.0, "higher"),
        ("vehicle_id.condition_number", 1e3, "lower"),
        ("noise.tachometer.model", "gauss_markov", "equal"),
        ("noise.tachometer.a", 0.8, "band"),
        ("noise.tachometer.k2", 0.0242, "band"),
        ("noise.tachometer.ljung_box_p", 0.4, "band"),  # a p-value is not "better" higher
        ("noise.tachometer.a_abs_error", 0.01, "lower"),
        ("fusion.kf_full.pos_err_x_max_m", 0.01, "lower"),
        ("fusion.kf_full.pos_err_y_rms_m", 0.01, "lower"),
        ("fusion.ukf.heading_err_max_rad", 0.005, "lower"),
        ("fusion.observability.rank_min", 9, "equal"),
        ("fusion.observability.rank_max", 9, "equal"),
        ("fusion.mc.kf_full.pos_err_x_max_m_p95", 0.02, "lower"),
        ("fusion.kf_full.nees_in_bounds_fraction", 0.93, "higher"),
        ("simulate.paper.duration_s", 19.968, "equal"),
        ("simulate.paper.sample_time_s", 0.048, "equal"),
        ("simulate.paper.n_samples", 417, "equal"),
        ("fusion.mc.n_seeds", 24, "equal"),
        ("fusion.kf_full.nees_mean", 9.3, "band"),  # unmatched float: an estimate
        ("fusion.some.flag", False, "equal"),  # unmatched bool
        ("fusion.some.count", 3, "equal"),  # unmatched int
    ],
)
def test_direction_from_name(key, value, expected):
    assert direction_for(key, value)[0] == expected


# --------------------------------------------------------------------- comparison
def _num(value, tol, direction):
    return {"value": value, "direction": direction, "tolerance": {"abs": tol}}


def _cat(value, allowed, direction="equal"):
    return {"value": value, "direction": direction, "tolerance": {"allowed": allowed}}


BASE = {
    "a.err_m": _num(1.0, 0.1, "lower"),
    "a.fit_percent": _num(90.0, 1.0, "higher"),
    "a.k2": _num(0.02, 0.001, "band"),
    "a.n_samples": _num(417, 0.0, "equal"),
    "a.model": _cat("ar1", ["ar1"]),
    "a.covers_truth": _cat(True, [True], "higher"),
}
NOW = {
    "a.err_m": 1.05,
    "a.fit_percent": 90.5,
    "a.k2": 0.0205,
    "a.n_samples": 417,
    "a.model": "ar1",
    "a.covers_truth": True,
}


def _verdicts(report):
    return {r.metric: r.verdict for r in report.rows}


def test_within_tolerance_passes():
    rep = compare_metrics(BASE, NOW)
    assert rep.passed, rep.table()
    assert set(_verdicts(rep).values()) == {"ok"}


@pytest.mark.parametrize(
    ("key", "value", "verdict"),
    [
        ("a.err_m", 1.2, "regressed"),  # error up by 0.2 > 0.1
        ("a.err_m", 0.8, "improved"),  # error down by 0.2 > 0.1: fails too
        ("a.fit_percent", 88.0, "regressed"),
        ("a.fit_percent", 92.0, "improved"),
        ("a.k2", 0.022, "changed"),  # band: either side is a change
        ("a.n_samples", 418, "changed"),  # equal: exact
        ("a.model", "white", "changed"),
        ("a.covers_truth", False, "regressed"),
        ("a.err_m", "1.0", "type changed"),
        ("a.n_samples", True, "type changed"),  # JSON true is not the number 1
        ("a.model", 1, "type changed"),
    ],
)
def test_beyond_tolerance_fails(key, value, verdict):
    rep = compare_metrics(BASE, {**NOW, key: value})
    assert not rep.passed
    assert _verdicts(rep)[key] == verdict
    assert [r.metric for r in rep.rows if r.fails] == [key]


def test_improvement_can_be_reported_without_failing():
    rep = compare_metrics(BASE, {**NOW, "a.err_m": 0.5}, allow_improvements=True)
    assert rep.passed and _verdicts(rep)["a.err_m"] == "improved"
    assert "improved" in rep.table()


def test_missing_and_new_metrics_fail():
    now = dict(NOW)
    del now["a.k2"]
    now["b.new_err_m"] = 3.0
    rep = compare_metrics(BASE, now)
    v = _verdicts(rep)
    assert v["a.k2"] == "missing" and v["b.new_err_m"] == "new"
    assert {r.metric for r in rep.rows if r.fails} == {"a.k2", "b.new_err_m"}


def test_relative_tolerance():
    base = {"a.x": {"value": 200.0, "direction": "band", "tolerance": {"rel": 0.01}}}
    assert compare_metrics(base, {"a.x": 201.9}).passed  # |d| = 1.9 <= 0.01*200
    assert not compare_metrics(base, {"a.x": 202.1}).passed


def test_table_names_every_metric_with_its_columns():
    rep = compare_metrics(BASE, {**NOW, "a.err_m": 2.0, "z.extra": 1})
    table = rep.table()
    header = table.splitlines()[0].split()
    assert header == ["metric", "baseline", "now", "tolerance", "direction", "verdict"]
    for key in [*BASE, "z.extra"]:
        assert key in table
    assert "regressed *" in table
    assert rep.summary().endswith("FAIL")


@pytest.mark.parametrize(
    ("entry", "field"),
    [
        ({"direction": "lower", "tolerance": {"abs": 1}}, "value"),
        ({"value": 1.0, "direction": "up", "tolerance": {"abs": 1}}, "direction"),
        ({"value": 1.0, "direction": "lower", "tolerance": {"abs": -1}}, "tolerance"),
        ({"value": "x", "direction": "equal", "tolerance": {"abs": 1}}, "allowed"),
    ],
)
def test_malformed_baseline_entry_names_the_field(entry, field):
    with pytest.raises(RegressionError, match=rf"a\.b.*{field}"):
        compare_metrics({"a.b": entry}, {"a.b": 1.0}, source="base.json")


# --------------------------------------------------------------- derivation
def test_tolerance_rule_from_seed_spread():
    """tol = max(3 std, max |x_i - x_0|, floors), exactly as documented."""
    rng = np.random.default_rng(9)
    k = 8
    noisy = 5.0 + 0.1 * rng.standard_normal(k)
    runs = [
        {
            "s.err_m": float(noisy[i]),
            "s.duration_s": 20.0,
            "s.n_samples": 417,
            "s.model": "ar1" if i != 3 else "ar2",
            "s.covers_truth": True,
        }
        for i in range(k)
    ]
    seeds = seed_list(100, k)
    data = derive_baseline(runs, seeds, k_sigma=3.0, abs_floor=1e-12, rel_floor=1e-6)
    m = data["metrics"]
    expected = max(3 * np.std(noisy, ddof=1), np.max(np.abs(noisy - noisy[0])))
    assert m["s.err_m"]["tolerance"]["abs"] == pytest.approx(expected, rel=1e-12)
    assert m["s.err_m"]["value"] == noisy[0] and m["s.err_m"]["direction"] == "lower"
    assert m["s.err_m"]["spread"]["n"] == k
    # No seed spread: the floors (1e-6 relative of 20 s) are the tolerance.
    assert m["s.duration_s"]["tolerance"]["abs"] == pytest.approx(20e-6)
    assert m["s.model"]["tolerance"]["allowed"] == ["ar1", "ar2"]
    assert m["s.covers_truth"]["tolerance"]["allowed"] == [True]
    assert data["tolerance_rule"]["n_seeds"] == k and data["tolerance_rule"]["seeds"] == seeds
    assert any("s.model" in n for n in data["tolerance_rule"]["notes"])
    # Every seed used for the derivation passes against the baseline (max-deviation term).
    for r in runs:
        assert compare_metrics(m, r).passed


def test_derived_tolerance_catches_a_shift_and_tolerates_fresh_seeds():
    """Fresh draws from the same distribution mostly pass; a 10-sigma shift fails.

    K = 8 draws of N(0, 1), baseline = the first. A fresh draw differs from the
    baseline draw with std sqrt(2) while the tolerance is 3 s (s with 7 degrees of
    freedom) or the largest seed deviation: measured over 200 such derivations
    (rng seeds 0..199, 4000 fresh draws each) the per-metric false-flag fraction is
    5 % on average, 2 % median, 14 % at the 90th percentile. Bound 0.15 is that
    90th percentile (this rng seed gives 0.75 %); a 10-sigma shift fails always.
    """
    rng = np.random.default_rng(20090101)
    runs = [{"s.err_m": float(x)} for x in rng.standard_normal(8)]
    m = derive_baseline(runs, seed_list(1, 8))["metrics"]
    fresh = rng.standard_normal(400)
    fail = np.mean([not compare_metrics(m, {"s.err_m": float(x)}).passed for x in fresh])
    assert fail < 0.15
    assert not compare_metrics(m, {"s.err_m": runs[0]["s.err_m"] + 10.0}).passed


def test_derive_notes_seed_dependent_metric_sets_and_types():
    runs = [
        {"s.a_err": 1.0, "s.b": 2.0, "s.m": "x"},
        {"s.a_err": 1.1, "s.m": "y", "s.extra": 1.0},
        {"s.a_err": 0.9, "s.b": "oops", "s.m": 3},
    ]
    data = derive_baseline(runs, [1, 2, 3])
    m, notes = data["metrics"], "\n".join(data["tolerance_rule"]["notes"])
    assert set(m) == {"s.a_err", "s.b", "s.m"}  # s.extra: not at the baseline seed
    assert m["s.a_err"]["spread"]["n"] == 3
    assert m["s.b"]["spread"]["n"] == 1 and m["s.b"]["tolerance"]["abs"] == pytest.approx(2e-6)
    assert m["s.m"]["tolerance"]["allowed"] == ["x", "y"]
    assert "s.extra: not written at the baseline seed, only at seeds [2]" in notes
    assert "s.b: not written at seeds [2]" in notes and "s.b: another type at seeds [3]" in notes
    assert "s.m: another type at seeds [3]" in notes


def test_derive_needs_two_runs():
    with pytest.raises(RegressionError, match="K >= 2"):
        derive_baseline([{"s.a": 1.0}], [1])
    with pytest.raises(RegressionError, match="at least 2"):
        seed_list(1, 1)


def test_accept_keeps_tolerances_and_reports_changes():
    old = derive_baseline(
        [{"s.err_m": 1.0, "s.model": "ar1"}, {"s.err_m": 1.2, "s.model": "ar1"}], [1, 2]
    )
    data, notes = accept_baseline(old, {"s.err_m": 1.1, "s.model": "ar2", "s.new_err_m": 4.0})
    m = data["metrics"]
    assert m["s.err_m"]["value"] == 1.1
    assert m["s.err_m"]["tolerance"] == old["metrics"]["s.err_m"]["tolerance"]
    assert m["s.model"]["tolerance"] == {"allowed": ["ar2"]}  # old value no longer allowed
    assert m["s.new_err_m"]["spread"] is None and m["s.new_err_m"]["direction"] == "lower"
    assert any("s.new_err_m" in n for n in notes)


# --------------------------------------------------------------------- config
def test_merge_config_is_snakemake_update_config():
    """Mappings merge key by key, lists and scalars are replaced (snakemake.utils)."""
    base = {"a": {"b": 1, "c": [1, 2], "d": {"e": 1}}, "f": 1}
    over = {"a": {"c": [3], "d": {"g": 2}}, "f": {"x": 1}}
    assert merge_config(base, over) == {
        "a": {"b": 1, "c": [3], "d": {"e": 1, "g": 2}},
        "f": {"x": 1},
    }
    assert base["a"]["c"] == [1, 2]  # not modified
    from snakemake.utils import update_config  # the reference implementation

    ref = json.loads(json.dumps(base))
    update_config(ref, over)
    assert ref == merge_config(base, over)


def test_ci_profile_is_valid_and_shorter(repo, schema_path):
    cfg = ci_config(repo)
    validate_config(cfg, schema_path, source="config/ci.yaml")
    default = yaml.safe_load((repo / "config" / "config.yaml").read_text())
    for name, sc in cfg["scenarios"].items():
        assert sc["duration_s"] <= default["scenarios"][name]["duration_s"], name


# ------------------------------------------------------------------------- CLI
@pytest.fixture()
def files(tmp_path):
    metrics = tmp_path / "metrics.json"
    write_metrics(metrics, NOW, provenance("test"), stage="a")
    base = tmp_path / "baseline.json"
    return metrics, base


def test_cli_accept_then_check(files, repo, capsys):
    metrics, base = files
    assert main(["accept", "--metrics", str(metrics), "--baseline", str(base)]) == 0
    doc = read_baseline(base)
    head = subprocess.run(
        ["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    if head:  # inside a git checkout: the commit and dirty flag are recorded
        assert doc["provenance"]["git_commit"] == head
        assert isinstance(doc["provenance"]["git_dirty"], bool)
    assert set(doc["data"]["metrics"]) == set(NOW)
    capsys.readouterr()
    assert main(["check", "--metrics", str(metrics), "--baseline", str(base)]) == 0
    assert "PASS" in capsys.readouterr().out


def test_cli_check_prints_table_and_fails(files, capsys, tmp_path):
    metrics, base = files
    data = {"tolerance_rule": {}, "metrics": BASE}
    write_baseline(base, data, baseline_provenance(tmp_path, {}, "test", None))
    worse = tmp_path / "worse.json"
    write_metrics(worse, {**NOW, "a.err_m": 9.0}, provenance("test"), stage="a")
    assert main(["check", "--metrics", str(worse), "--baseline", str(base)]) == 1
    out = capsys.readouterr().out
    assert "metric" in out and "tolerance" in out and "regressed *" in out
    for key in BASE:
        assert key in out
    assert "FAIL" in out


def test_cli_bad_baseline_names_the_file(tmp_path, files, capsys):
    metrics, _ = files
    bad = tmp_path / "bad.json"
    bad.write_text('{"kind": "metrics", "schema_version": 1, "provenance": {}, "data": {}}')
    assert main(["check", "--metrics", str(metrics), "--baseline", str(bad)]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "kind" in err


def test_nested_config_override_is_refused_with_advice(tmp_path):
    from carfuse.regression import run_ci

    with pytest.raises(RegressionError, match="--configfile"):
        run_ci(tmp_path, overrides={"sensors": {"tachometer": {"k2": 1.0}}})


def test_every_integer_seed_key_is_shifted():
    from carfuse.regression import _seed_overlay

    cfg = {"seed": 5, "scenarios": {"a": {"seed_offset": 1}}, "f": {"mc": {"base_seed": 1}}}
    keys = seed_keys(cfg)
    assert keys == ["f.mc.base_seed", "seed"]  # seed_offset is an offset, not a seed
    assert _seed_overlay(cfg, keys, 1000) == {"seed": 1005, "f": {"mc": {"base_seed": 1001}}}


def test_failed_seed_reason_is_the_jobs_exception():
    from carfuse.regression import _failure_reason

    log = (
        "Traceback (most recent call last):\n  File 'x.py', line 1\n"
        "carfuse.noise.errors.NonStationaryError: channel 'accel_x' is not stationary\n"
        "RuleException:\nCalledProcessError in file 'noise.smk', line 32:\n"
        "WorkflowError:\nAt least one job did not complete successfully.\n"
    )
    assert _failure_reason(log).startswith("carfuse.noise.errors.NonStationaryError: channel")
    assert _failure_reason("no exception here\nlast line") == "last line"


def test_cli_derive_from_saved_runs(tmp_path, repo, capsys):
    """derive-tolerances end to end without running: K = 3 saved runs -> baseline file."""
    base_seed = ci_config(repo)["seed"]
    runs = [{"s.err_m": v, "s.model": "ar1"} for v in (1.0, 1.1, 0.95)]
    saved = tmp_path / "runs.json"
    saved.write_text(
        json.dumps(
            {
                "seeds": [base_seed, base_seed + 1000, base_seed + 2000],
                "runs": runs,
                "failed_seeds": [{"seed": base_seed + 3000, "error": "XError: boom"}],
                "seed_keys": ["seed"],
                "git": {"git_commit": "abc", "git_dirty": False},
            }
        )
    )
    out = tmp_path / "baseline.json"
    argv = ["derive-tolerances", "--seeds", "3", "--from-runs", str(saved), "--baseline", str(out)]
    assert main(argv) == 0
    doc = read_baseline(out)
    assert doc["provenance"]["git_commit"] == "abc"  # the commit the runs came from
    rule = doc["data"]["tolerance_rule"]
    assert rule["n_seeds"] == 3 and rule["failed_seeds"][0]["seed"] == base_seed + 3000
    # tol = max(3 * std(1.0, 1.1, 0.95), max dev 0.1) = 3 * 0.0764 = 0.229
    assert doc["data"]["metrics"]["s.err_m"]["tolerance"]["abs"] == pytest.approx(
        3 * np.std([1.0, 1.1, 0.95], ddof=1)
    )
    assert "WARNING: seed" in capsys.readouterr().out
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"seeds": [1], "runs": [{}]}))
    assert main(["derive-tolerances", "--from-runs", str(bad), "--baseline", str(out)]) == 2
    assert "failed_seeds" in capsys.readouterr().err


def test_scale_config_multiplies_the_named_values():
    from carfuse.regression import scale_config

    cfg = {"sensors": {"tachometer": {"k2": 0.12, "a": 0.8}}, "name": "x"}
    assert scale_config(cfg, {"sensors": {"tachometer": {"k2": 4.0}}}) == {
        "sensors": {"tachometer": {"k2": pytest.approx(0.48)}}
    }
    with pytest.raises(RegressionError, match="'k3' is not in"):
        scale_config(cfg, {"sensors": {"tachometer": {"k3": 2.0}}})
    with pytest.raises(RegressionError, match="'name'"):
        scale_config(cfg, {"name": 2.0})
