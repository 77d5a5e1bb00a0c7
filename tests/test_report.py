"""The Snakemake report: built after a small run, every figure embedded and rendered."""

from __future__ import annotations

import base64
import io
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

from carfuse.plots.report_check import (
    browser_check,
    check_report_html,
    decode_data_uri,
    find_chromium,
    image_is_blank,
)
from carfuse.stages import registry as REG

REPO = Path(__file__).resolve().parents[1]
# The figures 5–10 (one job, from the simulated bag alone) keep the end-to-end test
# short; `workflow/scripts/check_report.py` checks every figure after `make reproduce`.
REPORT_FIGURES = REG.figures_of_job("signals", {"logs": {}})


def _png_uri(arr: np.ndarray) -> str:
    buf = io.BytesIO()
    Image.fromarray(arr.astype(np.uint8)).save(buf, format="PNG")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


def _fake_report(path: Path, results: dict, extra_markup: str = "") -> Path:
    """A page with the report's data blocks (the layout of snakemake 9's template)."""
    cats = {"1. Figures": {"all": sorted(results)}}
    path.write_text(
        '<!doctype html><html><body><div id="app"></div>'
        + extra_markup
        + f'<script id="workflow-desc">\n var workflow_desc = {json.dumps("<p>d</p>")};\n</script>'
        + f'<script id="results">\n    var results = {json.dumps(results)};\n    </script>'
        + f'<script id="categories">\n    var categories = {json.dumps(cats)};\n    </script>'
        + "</body></html>",
        encoding="utf-8",
    )
    return path


def _figure_like() -> np.ndarray:
    a = np.full((60, 80, 3), 255)
    a[10:50, 20] = 0  # an axis
    a[30, 20:70] = 0
    a[15:45, 40:42] = [0, 114, 178]
    return a


def test_check_passes_a_good_report_and_names_each_broken_result(tmp_path):
    good = {"name": "a.png", "mime_type": "image/png", "data_uri": _png_uri(_figure_like())}
    ok = _fake_report(tmp_path / "ok.html", {"results/figures/a.png": good})
    chk = check_report_html(ok, expected=["a.png"])
    assert chk.ok, chk.problems
    assert chk.results["results/figures/a.png"]["width"] == 80

    blank = {
        "name": "b.png",
        "mime_type": "image/png",
        "data_uri": _png_uri(np.full((60, 80, 3), 255)),
    }
    broken = {
        "name": "c.png",
        "mime_type": "image/png",
        "data_uri": "data:image/png;base64," + base64.b64encode(b"\x89PNG garbage").decode(),
    }
    linked = {"name": "d.png", "mime_type": "image/png", "data_uri": "results/figures/d.png"}
    bad = _fake_report(
        tmp_path / "bad.html",
        {"r/a.png": good, "r/b.png": blank, "r/c.png": broken, "r/d.png": linked},
        extra_markup='<img src="results/figures/e.png">',
    )
    problems = "\n".join(check_report_html(bad, expected=["a.png", "z.png"]).problems)
    assert "r/b.png: image is blank" in problems
    assert "r/c.png: image does not decode" in problems
    assert "r/d.png: not embedded" in problems
    assert "expected result 'z.png' is not in the report" in problems
    assert "external file 'results/figures/e.png'" in problems


def test_blank_detection_threshold():
    a = np.full((100, 100, 3), 255)
    assert image_is_blank(a)
    a[:1, :40] = 0  # 0.4 % ink: below the 0.5 % a figure always exceeds
    assert image_is_blank(a)
    a[:2, :40] = 0  # 0.8 %
    assert not image_is_blank(a)
    assert decode_data_uri("data:text/csv,a%2Cb") == ("text/csv", b"a,b")


@pytest.mark.slow
def test_report_after_a_small_run_embeds_and_renders_every_figure(tmp_path):
    """Draw figures 5–10 from a 3 s paper run, build the report, check it (≈ 30 s)."""
    work = tmp_path / "work"
    (work / "config").mkdir(parents=True)
    shutil.copy(REPO / "config" / "config.yaml", work / "config" / "config.yaml")
    small = {"simulate": {"scenarios": ["paper"]}, "scenarios": {"paper": {"duration_s": 3.0}}}
    (work / "small.yaml").write_text(yaml.safe_dump(small))
    targets = [f"results/figures/{f}.{e}" for f in REPORT_FIGURES for e in ("png", "pdf")]
    base = [
        sys.executable,
        "-m",
        "snakemake",
        "-s",
        str(REPO / "Snakefile"),
        "-d",
        str(work),
        "--configfile",
        str(work / "small.yaml"),
    ]
    run = subprocess.run(
        [*base, "--cores", "2", *targets], capture_output=True, text=True, timeout=300
    )
    assert run.returncode == 0, run.stderr[-3000:]
    rep = subprocess.run(
        [*base, "--cores", "1", "--report", "results/report.html", *targets],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert rep.returncode == 0, rep.stderr[-3000:]
    report = work / "results" / "report.html"
    chk = check_report_html(report, expected=[f"{f}.png" for f in REPORT_FIGURES])
    assert chk.ok, chk.problems
    # the captions were rendered with the run's parameters (Jinja in workflow/report/*.rst)
    results = json.loads(
        report.read_text()
        .split('<script id="results">')[1]
        .split("var results = ", 1)[1]
        .split(";\n", 1)[0]
    )
    cap = results["results/figures/fig06_drive_current.png"]["caption"]
    assert "3.0 s sampled every" in cap and "{{" not in cap
    assert "1. Simulated signals" in next(iter(chk.categories))
    if find_chromium() is None:
        pytest.skip("chromium absent: HTML checks passed, browser checks skipped")
    browser_check(chk, screenshot_dir=tmp_path / "shots")
    assert chk.ok, chk.problems
    assert chk.browser["rendered"] == {f"results/figures/{f}.png": True for f in REPORT_FIGURES}
