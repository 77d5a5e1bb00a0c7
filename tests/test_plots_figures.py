"""Figures 5–16 and the figures beyond the paper, from a real short bag and synthetic artifacts."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from PIL import Image
from test_plots_support import (
    OFFSETS,
    make_estimates,
    make_mc_envelopes,
    make_nees,
    make_observability,
    write_fusion_artifacts,
)

from carfuse.artifacts import provenance, write_json_artifact
from carfuse.plots import diagnostics, estimates, signals
from carfuse.plots.report_check import image_is_blank
from carfuse.plots.style import ESTIMATOR_STYLES, PlotInputError, label, plot_style
from carfuse.stages.figures import FIGURES, draw_figure, load_figure_input, run_figure
from carfuse.stages.params import scenario_params
from carfuse.stages.simulate import run_simulate

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def artifacts(tmp_path_factory):
    """A 3 s ``paper`` bag from the real simulate stage, plus synthetic fusion artifacts."""
    cfg = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    root = tmp_path_factory.mktemp("results")
    params = copy.deepcopy(scenario_params(cfg, "paper"))
    params["scenario"]["duration_s"] = 3.0  # 63 samples at T = 0.048 s: enough to draw
    bag = root / "simulate" / "paper.mcap"
    bag.parent.mkdir(parents=True)
    run_simulate("paper", params, bag, root / "simulate" / "metrics" / "paper.json")
    paths = write_fusion_artifacts(root)
    return {"bag": bag, **paths, "topic_map": cfg["topic_map"], "root": root}


def _draw(name, art):
    spec = FIGURES[name]
    data = load_figure_input(spec.source, art[spec.source], {"topic_map": art["topic_map"]})
    return draw_figure(name, data, {}, source=str(art[spec.source]))


def test_registry_has_the_twelve_paper_figures_numbered_in_their_ids():
    numbered = {s.number: k for k, s in FIGURES.items() if s.number is not None}
    assert sorted(numbered) == list(range(5, 17))
    for n, k in numbered.items():
        assert k.startswith(f"fig{n:02d}_")
    assert all(not k.startswith("fig") for k, s in FIGURES.items() if s.number is None)


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_every_figure_has_labelled_axes_with_units_and_a_legend(name, artifacts):
    with plot_style():
        fig = _draw(name, artifacts)
        axes = [a for a in fig.axes if a.lines or a.patches]
        assert axes, f"{name}: nothing drawn"
        for ax in axes:
            ylab = ax.get_ylabel()
            assert "[" in ylab and "]" in ylab, f"{name}: y label {ylab!r} has no unit"
        # the bottom axes carries the x label with its unit
        xlab = axes[-1].get_xlabel()
        assert "[" in xlab and "]" in xlab, f"{name}: x label {xlab!r} has no unit"
        assert any(a.get_legend() is not None for a in fig.axes) or fig.legends
        if FIGURES[name].number is not None:
            assert fig.axes[0].get_title().startswith(f"Fig. {FIGURES[name].number}: ")


def test_the_same_estimator_has_the_same_colour_in_every_figure(artifacts):
    seen: dict[str, set] = {}
    with plot_style():
        for name, spec in FIGURES.items():
            if spec.source not in ("estimates", "mc_envelopes", "nees"):
                continue
            fig = _draw(name, artifacts)
            for ax in fig.axes:
                for line in ax.lines:
                    for est in ESTIMATOR_STYLES:
                        if line.get_label().startswith(label(est)):
                            seen.setdefault(est, set()).add(line.get_color().lower())
    assert set(seen) >= {"truth", "odometry", "accelerometer", "compass", "kf_observable"}
    for est, colours in seen.items():
        assert colours == {ESTIMATOR_STYLES[est].color.lower()}, est


def test_paper_error_figures_draw_exactly_the_known_errors(artifacts):
    """Each estimator is truth + a constant offset (OFFSETS): the drawn error is it."""
    with plot_style():
        for name, q, col in (
            ("fig12_position_error_x", "x", 0),
            ("fig14_position_error_y", "y", 1),
            ("fig16_heading_error", "theta", 2),
        ):
            fig = _draw(name, artifacts)
            drawn = {ln.get_label(): ln.get_ydata() for ln in fig.axes[0].lines}
            expect = ("compass", "odometry") if q == "theta" else ("odometry", "accelerometer")
            for est in (*expect, "kf_observable"):
                y = np.asarray(drawn[label(est)], float)
                # exact up to float rounding of (x + dx) − x at |x| ≤ 20 m
                np.testing.assert_allclose(y, OFFSETS[est][col], rtol=0, atol=1e-12)


def test_estimate_errors_interpolate_the_truth_and_wrap_headings():
    df = make_estimates(duration_s=2.0)
    tr = df[df["estimator"] == "truth"]
    t = tr["t"].to_numpy()
    # an estimator on a shifted grid, on a truth that is linear in t there: exact
    lin = pd.DataFrame({"estimator": "truth", "t": t, "x": 2.0 * t, "y": -t, "theta": 0.1 * t})
    tm = t[:-1] + 0.5 * np.diff(t)
    other = pd.DataFrame(
        {
            "estimator": "ukf",
            "t": tm,
            "x": 2.0 * tm + 0.3,
            "y": -tm,
            "theta": 0.1 * tm + 2.0 * np.pi + 0.01,
        }
    )
    err = estimates.estimate_errors(pd.concat([lin, other]), "t")
    np.testing.assert_allclose(err["err_x"], 0.3, atol=1e-12)
    np.testing.assert_allclose(err["err_y"], 0.0, atol=1e-12)
    np.testing.assert_allclose(err["err_theta"], 0.01, atol=1e-12)  # 2π removed


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda d: d.drop(columns="theta"), r"bad\.parquet: column\(s\) \['theta'\] missing"),
        (lambda d: d.replace({"estimator": {"rts": "smoother"}}), "unknown value.*'smoother'"),
        (lambda d: d[d["estimator"] != "truth"], "no 'truth' rows"),
        (lambda d: d.iloc[::-1], "strictly increasing"),
    ],
)
def test_bad_estimates_are_refused_naming_file_and_field(mutate, match):
    df = mutate(make_estimates(duration_s=1.0))
    if match == "strictly increasing":  # sorting is the checker's job; a repeated t is not
        df = pd.concat([df, df[df["estimator"] == "ukf"].iloc[:1]])
    with pytest.raises(PlotInputError, match=match):
        estimates.check_estimates(df, "bad.parquet")


def test_a_missing_signal_is_named_with_the_bag(artifacts):
    sig = load_figure_input("bag", artifacts["bag"], {"topic_map": artifacts["topic_map"]})
    del sig["steer_current"]
    with pytest.raises(PlotInputError, match=r"paper\.mcap: signal 'steer_current' missing"):
        signals.plot_motor_current(sig, "steer", source=str(artifacts["bag"]))
    with pytest.raises(PlotInputError, match="motor must be"):
        signals.plot_motor_current(sig, "rear")


def test_sensor_figure_without_truth_draws_only_the_measurement(artifacts):
    sig = load_figure_input("bag", artifacts["bag"], {"topic_map": artifacts["topic_map"]})
    recorded = {k: v for k, v in sig.items() if not k.startswith("truth_")}
    with plot_style():
        fig = signals.plot_compass(recorded)
    assert len(fig.axes) == 1 and len(fig.axes[0].lines) == 1


def test_observability_figure_reads_both_layouts_and_refuses_others():
    with plot_style():
        for along in (True, False):
            fig = diagnostics.plot_observability(make_observability(along))
            assert fig.axes[1].get_yscale() == "log"
    with pytest.raises(PlotInputError, match="no observability section"):
        diagnostics.observability_sections({"n_states": 11}, "obs.json")
    bad = make_observability(True)
    del bad["recursion"]["singular_values"]
    with pytest.raises(PlotInputError, match="obs.json: section 'recursion'.*'singular_values'"):
        diagnostics.observability_sections(bad, "obs.json")


def test_mc_envelope_band_is_absolute_without_a_lower_column():
    with plot_style():
        fig = diagnostics.plot_mc_envelopes(make_mc_envelopes(lower=False))
        assert fig.axes[0].get_ylabel().startswith("|")
        fig = diagnostics.plot_mc_envelopes(make_mc_envelopes(lower=True))
        assert not fig.axes[0].get_ylabel().startswith("|")
    with pytest.raises(PlotInputError, match="no envelope columns"):
        diagnostics.plot_mc_envelopes(pd.DataFrame({"estimator": ["ukf"], "t": [0.0]}))


def test_chi2_band_matches_tabulated_quantiles_and_shrinks_with_runs():
    # chi2(9): 2.5 % and 97.5 % quantiles 2.700 and 19.023 (standard tables)
    lo, hi = diagnostics.chi2_band(9, 0.95)
    assert lo == pytest.approx(2.700, abs=1e-3) and hi == pytest.approx(19.023, abs=1e-3)
    lo50, hi50 = diagnostics.chi2_band(9, 0.95, n_runs=50)
    assert lo < lo50 < 9 < hi50 < hi
    with pytest.raises(PlotInputError):
        diagnostics.chi2_band(0)


def test_nees_of_a_consistent_filter_is_in_band_95_percent_of_the_time():
    df = make_nees(duration_s=19.968, seed=3)  # 417 χ²(9) draws per filter
    v = df.loc[df["estimator"] == "kf_observable", "nees"].to_numpy()
    frac = diagnostics.nees_in_band_fraction(v, diagnostics.chi2_band(9, 0.95))
    # binomial(417, 0.95): sd = sqrt(0.95 · 0.05 / 417) = 0.0107; 4 sd either side
    assert abs(frac - 0.95) < 4 * np.sqrt(0.95 * 0.05 / v.size)
    assert np.isnan(diagnostics.nees_in_band_fraction(np.array([np.nan]), (1, 2)))


def test_run_figure_writes_png_and_pdf_byte_identically_twice(artifacts, tmp_path):
    for name in ("fig06_drive_current", "fig12_position_error_x", "observability"):
        spec = FIGURES[name]
        inputs = {spec.source: artifacts[spec.source]}
        runs = []
        for k in range(2):
            outs = [tmp_path / f"r{k}" / f"{name}.png", tmp_path / f"r{k}" / f"{name}.pdf"]
            run_figure(
                name,
                inputs,
                outs,
                {"topic_map": artifacts["topic_map"]},
                log=tmp_path / f"r{k}" / "log",
            )
            runs.append([p.read_bytes() for p in outs])
        assert runs[0] == runs[1], name
        with Image.open(tmp_path / "r0" / f"{name}.png") as im:
            arr = np.asarray(im.convert("RGB"))
        assert arr.shape[1] >= 900 and not image_is_blank(arr)


def test_run_figure_refuses_wrong_inputs_and_outputs(artifacts, tmp_path):
    with pytest.raises(PlotInputError, match="draws from input 'estimates'"):
        run_figure(
            "fig11_position_x", {"bag": artifacts["bag"]}, [tmp_path / "fig11_position_x.png"]
        )
    with pytest.raises(PlotInputError, match="stem must be the figure id"):
        run_figure("fig11_position_x", {"estimates": artifacts["estimates"]}, [tmp_path / "x.png"])
    with pytest.raises(PlotInputError, match="unknown figure 'fig99'"):
        run_figure("fig99", {}, [])
    obs = tmp_path / "obs.json"
    write_json_artifact(obs, "metrics", {}, provenance("x"))
    with pytest.raises(ValueError, match="field 'kind' is 'metrics', expected 'observability'"):
        run_figure("observability", {"observability": obs}, [tmp_path / "observability.png"])
