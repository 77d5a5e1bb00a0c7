"""The plotting style: one fixed map estimator → colour/line/label, byte-reproducible saving."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from carfuse.artifacts import provenance
from carfuse.plots.style import (
    ESTIMATOR_STYLES,
    ESTIMATORS,
    SOFTWARE,
    PlotInputError,
    line_kwargs,
    new_figure,
    plot_style,
    save_figure,
)

REPO = Path(__file__).resolve().parents[1]


def test_every_estimator_of_the_contract_has_a_distinct_style():
    # docs/contracts.md lists these eight estimators for fusion/estimates.parquet
    assert set(ESTIMATORS) == {
        "truth",
        "odometry",
        "accelerometer",
        "compass",
        "kf_full",
        "kf_observable",
        "rts",
        "ukf",
    }
    assert set(ESTIMATOR_STYLES) == set(ESTIMATORS)
    colours = [s.color.lower() for s in ESTIMATOR_STYLES.values()]
    labels = [s.label for s in ESTIMATOR_STYLES.values()]
    assert len(set(colours)) == len(colours), "two estimators share a colour"
    assert len(set(labels)) == len(labels), "two estimators share a label"


def test_line_kwargs_are_the_map_and_unknown_names_are_refused():
    kw = line_kwargs("kf_observable")
    st = ESTIMATOR_STYLES["kf_observable"]
    assert (kw["color"], kw["label"], kw["linewidth"]) == (st.color, st.label, st.linewidth)
    assert line_kwargs("rts", label="x")["label"] == "x"
    with pytest.raises(PlotInputError, match="no plot style for 'kalman'"):
        line_kwargs("kalman")


def _draw_and_save(paths, prov):
    with plot_style():
        fig, ax = new_figure()
        t = np.linspace(0.0, 20.0, 300)
        for k, name in enumerate(ESTIMATORS):
            ax.plot(t, np.sin(t + k), **line_kwargs(name))
        ax.set_xlabel("time t [s]")
        ax.set_ylabel("X [m]")
        ax.legend()
        return save_figure(fig, paths, prov, title="test")


_SCRIPT = """
import sys
from pathlib import Path
sys.path.insert(0, {tests!r})
from test_plots_style import _draw_and_save
out = Path(sys.argv[1])
_draw_and_save([out / "f.png", out / "f.pdf", out / "f.svg"], {{"stage": "test", "seed": 1}})
"""


def test_two_renders_in_fresh_processes_are_byte_identical(tmp_path):
    """Same inputs → same bytes, across processes with different hash seeds.

    Creation dates, matplotlib's Software/Producer strings and SVG ids are what
    usually differ; save_figure pins all of them.
    """
    code = _SCRIPT.format(tests=str(REPO / "tests"))
    outs = []
    for k, seed in enumerate(("1", "2")):
        d = tmp_path / f"run{k}"
        d.mkdir()
        env = {**os.environ, "PYTHONHASHSEED": seed, "MPLBACKEND": "Agg"}
        subprocess.run([sys.executable, "-c", code, str(d)], check=True, env=env, timeout=120)
        outs.append(d)
    for name in ("f.png", "f.pdf", "f.svg", "f.pdf.meta.json"):
        a, b = (o / name for o in outs)
        assert a.read_bytes() == b.read_bytes(), f"{name} differs between two renders"


def test_png_carries_provenance_and_fixed_software_pdf_has_no_date(tmp_path):
    prov = provenance("figures", [], {"figure": "test"})
    png, pdf = _draw_and_save([tmp_path / "a.png", tmp_path / "a.pdf"], prov)
    with Image.open(png) as im:
        text = dict(im.text)
    assert text["Software"] == SOFTWARE
    assert json.loads(text["carfuse.provenance"]) == json.loads(json.dumps(prov))
    raw = pdf.read_bytes()
    assert raw.startswith(b"%PDF")
    assert b"CreationDate" not in raw and b"ModDate" not in raw
    side = json.loads((tmp_path / "a.pdf.meta.json").read_text())
    assert side["artifact"] == "a.pdf" and side["provenance"]["stage"] == "figures"


def test_unsupported_format_is_refused_and_leaves_nothing(tmp_path):
    with pytest.raises(PlotInputError, match=r"a\.jpg: figure format 'jpg' not supported"):
        _draw_and_save([tmp_path / "a.jpg"], None)
    assert list(tmp_path.iterdir()) == []
