"""The workflow registry: one declaration of figures, tables and stages, and what uses it."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from carfuse.stages import registry as REG

REPO = Path(__file__).resolve().parents[1]
REPORT = REPO / "workflow" / "report"


def test_every_figure_and_table_has_its_caption_and_each_caption_names_its_figure():
    """Captions are workflow/report/<id>.rst; numbered ones open with the paper's number."""
    for fid, info in REG.FIGURES.items():
        text = (REPORT / f"{fid}.rst").read_text(encoding="utf-8")
        head = next(line for line in text.splitlines() if line.startswith("**"))
        if info.number is None:
            assert head.startswith("**Beyond the paper:"), fid
        else:
            assert head.startswith(f"**Paper figure {info.number}:"), fid
        for key in info.params:  # a parameter the caption prints is one the job passes
            assert key in REG.job_params(info.job, {"logs": {}}), (fid, key)
    for info in REG.TABLES.values():
        for _title, caption in info.groups.values():
            assert (REPORT / f"{caption}.rst").is_file(), caption


def test_readme_figure_table_lists_every_figure_with_its_job_rule():
    """Each figure id appears in the README's table row of its rule figures_<job>."""
    rows = [ln for ln in (REPO / "README.md").read_text().splitlines() if ln.startswith("| ")]
    for fid, info in REG.FIGURES.items():
        row = [r for r in rows if f"`{fid}`" in r]
        assert len(row) == 1, fid
        assert f"`figures_{info.job}`" in row[0], (fid, row[0])
    for table in REG.TABLES:
        assert any(f"`table_{table}`" in r for r in rows), table


def _producer(paths):
    pats = [re.compile(p.replace("{x}", "[^/]+") + "$") for p in paths]
    return lambda path: any(p.match(path) for p in pats)


EVERYTHING = [
    "results/{x}/metrics.json",
    "results/fusion/{x}.parquet",
    "results/fusion/observability.json",
    "results/fusion/mc/{x}/consistency.parquet",
    "results/motor_id/{x}.json",
    "results/vehicle_id/params.json",
    "results/noise/{x}.json",
    "results/simulate/{x}.mcap",
]


def test_final_outputs_are_every_figure_and_table_when_everything_is_produced(default_config):
    out = REG.final_outputs(default_config, _producer(EVERYTHING), lambda p: False)
    figs = {Path(p).name for p in out if p.startswith("results/figures/")}
    assert figs == {f"{f}.{e}" for f in REG.FIGURES for e in REG.FIGURE_FORMATS}
    tables = {Path(p).stem for p in out if p.startswith("results/tables/")}
    assert tables == {g for t in REG.TABLES.values() for g in t.groups}
    assert "results/metrics.json" in out and "results/fusion/mc_envelopes.parquet" in out
    assert len(out) == len(set(out))


def test_without_fusion_only_the_signal_figures_and_the_reproduction_table(default_config):
    made = _producer(["results/{x}/metrics.json", "results/simulate/{x}.mcap"])
    # nothing on disk counts (the checkout's own results/ must not decide the test)
    out = REG.final_outputs(
        default_config, lambda p: made(p) and "fusion" not in p, lambda p: False
    )
    figs = {Path(p).stem for p in out if p.startswith("results/figures/")}
    assert figs == set(REG.figures_of_job("signals", default_config))
    assert {Path(p).stem for p in out if p.startswith("results/tables/")} == {"reproduction"}


def test_a_recorded_evaluation_bag_counts_when_it_exists_and_skips_are_honoured(default_config):
    cfg = dict(default_config, logs={**default_config["logs"], "evaluation": "my/run.mcap"})
    cfg["figures"] = {"skip": ["fig05_steer_current", "fig06_drive_current"]}
    none = REG.final_outputs(cfg, lambda p: False, lambda p: False)
    assert not any(p.startswith("results/figures/") for p in none)
    there = REG.final_outputs(cfg, lambda p: False, lambda p: p == "my/run.mcap")
    figs = {Path(p).stem for p in there if p.startswith("results/figures/")}
    assert figs == {"fig07_tachometer", "fig08_accel_x", "fig09_accel_y", "fig10_compass"}


def test_stage_metrics_follow_the_registry_order():
    assert REG.stage_metrics_files(lambda p: "import" not in p) == [
        f"results/{s}/metrics.json" for s in REG.STAGES if s != "import"
    ]


def test_conflicting_parameters_in_one_job_are_refused(monkeypatch):
    f = dict(REG.FIGURES)
    f["fig11_position_x"] = REG.FigureInfo(11, "t", "estimates", "c", "s", {"sigma": 3.0})
    monkeypatch.setattr(REG, "FIGURES", f)
    with pytest.raises(ValueError, match="parameter 'sigma' differs"):
        REG.job_params("fusion", {"logs": {}})


def test_the_registry_is_light_to_import():
    """The Snakefile reads it at every start-up: no numerics may come with it."""
    code = (
        "import sys, carfuse.stages.registry; "
        "print([m for m in ('numpy', 'pandas', 'matplotlib', 'numba') if m in sys.modules])"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == "[]"
