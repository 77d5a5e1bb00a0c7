"""The fusion stage's run structure and outputs (issue 13 items 4, 5, 8).

One short simulated ``paper`` run (4 s) through :func:`carfuse.stages.fusion.run_fusion`:
metric keys ``fusion.<run>.<estimator>.*``, TUM files that match the estimates table,
the estimates bag's pose covariance, the run-name rules, the report's data-source
sentences, and the NEES panel that a log without true error states leaves out.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import yaml
from conftest import REPO
from snakemake.utils import update_config

import carfuse.stages.fusion as F
from carfuse.config import ConfigError
from carfuse.fusion.noise_model import NoiseModel
from carfuse.logs import read_signals
from carfuse.stages.params import fusion_params, scenario_params
from carfuse.stages.simulate import run_simulate

ESTIMATORS = ["odometry", "accelerometer", "compass", "kf_full", "rts"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    cfg = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    cfg["scenarios"]["paper"]["duration_s"] = 4.0
    cfg["fusion"]["estimators_config"]["estimators"] = ESTIMATORS
    d = tmp_path_factory.mktemp("fusion_run")
    bag = d / "paper.mcap"
    run_simulate("paper", scenario_params(cfg, "paper"), bag, d / "sim.json")
    out = d / "paper"
    outputs = {
        "estimates": out / "estimates.parquet",
        "bag": out / "estimates.mcap",
        "observability": out / "observability.json",
        "nees": out / "nees.parquet",
        "metrics": d / "run_paper.json",
        "tum": [out / f"{e}.tum" for e in [*ESTIMATORS, "truth"]],
    }
    # The noise models from the simulator's own sensor section (the noise stage's
    # artifacts are not what is tested here).
    mp = pytest.MonkeyPatch()
    mp.setattr(
        F,
        "_noise_model",
        lambda params, paths, signals: NoiseModel.from_sim_sensors(
            params["sensors"], F._sample_time(signals)
        ),
    )
    try:
        metrics = F.run_fusion(bag, {}, fusion_params(cfg), outputs, run="paper")
    finally:
        mp.undo()
    return cfg, bag, outputs, metrics


def test_metric_keys_carry_the_run(run):
    _, _, _, m = run
    assert all(k.startswith("fusion.paper.") for k in m), [
        k for k in m if not k.startswith("fusion.paper.")
    ]
    for key in (
        "fusion.paper.kf_full.pos_err_x_max_m",  # run_estimators' errors, renamed by run
        "fusion.paper.kf_full.pos_err_2d_rms_m",
        "fusion.paper.kf_full.ate_rmse_m",
        "fusion.paper.kf_full.rpe_10m_pairs",
        "fusion.paper.rts.heading_err_rms_rad",
        "fusion.paper.observability.rank_min",
        "fusion.paper.floors.pos_2d_ratio",
        "fusion.paper.floors.heading_ratio",
    ):
        assert key in m, key
    # the 2-D RMS is the root of the sum of the per-axis mean squares
    k = "fusion.paper.odometry"
    assert m[f"{k}.pos_err_2d_rms_m"] == pytest.approx(
        np.hypot(m[f"{k}.pos_err_x_rms_m"], m[f"{k}.pos_err_y_rms_m"]), rel=1e-12
    )
    # ATE aligns: never above the unaligned 2-D RMS
    assert m[f"{k}.ate_rmse_m"] <= m[f"{k}.pos_err_2d_rms_m"] + 1e-12


def test_tum_files_are_the_estimates(run):
    cfg, _, outputs, _ = run
    est = pd.read_parquet(outputs["estimates"])
    for path in outputs["tum"]:
        name = path.stem
        a = np.loadtxt(path, comments="#", ndmin=2)
        g = est[est["estimator"] == name]
        assert a.shape == (len(g), 8), name
        t_abs = cfg["start_time_ns"] * 1e-9 + g["t"].to_numpy()
        np.testing.assert_allclose(a[:, 0], t_abs, rtol=0, atol=1e-6)
        np.testing.assert_allclose(np.linalg.norm(a[:, 4:], axis=1), 1.0, atol=1e-8)
        if name != "compass":
            np.testing.assert_allclose(a[:, 1], g["x"], atol=1e-8)
            np.testing.assert_allclose(a[:, 2], g["y"], atol=1e-8)
        if name != "accelerometer":
            yaw = 2 * np.arctan2(a[:, 6], a[:, 7])
            d = np.angle(np.exp(1j * (yaw - g["theta"].to_numpy())))
            np.testing.assert_allclose(d, 0.0, atol=1e-8)
    assert "position not estimated" in (outputs["tum"][2]).read_text()  # compass
    assert "orientation not estimated" in (outputs["tum"][1]).read_text()  # accelerometer


def test_estimates_bag_carries_the_filters_pose_covariance(run):
    _, _, outputs, _ = run
    idx = {"xx": 0, "xy": 1, "xth": 5, "yy": 7, "yth": 11, "thth": 35}
    tmap = {
        f"{e}_{k}": {
            "topic": f"/estimates/{e}",
            "type": "nav_msgs/msg/Odometry",
            "field": f"pose.covariance[{i}]",
        }
        for e in ("kf_full", "rts", "odometry")
        for k, i in idx.items()
    }
    s = read_signals(outputs["estimates"].with_suffix(".mcap"), tmap)
    for e in ("kf_full", "rts"):
        v = {k: s[f"{e}_{k}"]["value"].to_numpy() for k in idx}
        P = np.array(
            [
                [v["xx"], v["xy"], v["xth"]],
                [v["xy"], v["yy"], v["yth"]],
                [v["xth"], v["yth"], v["thth"]],
            ]
        ).transpose(2, 0, 1)
        # zero at t0 (the initial pose is given), growing once the filter propagates
        assert np.all(v["xx"] >= 0) and np.all(v["xx"][1:] > 0) and np.all(v["thth"][1:] > 0)
        assert np.linalg.eigvalsh(P).min() > -1e-15  # positive semi-definite
    # no covariance: carfuse did not write the field, so it reads as absent, never zeros
    assert not any(f"odometry_{k}" in s for k in idx)


def test_evaluation_runs_names_and_refusals():
    assert F.evaluation_runs({"evaluation": "results/simulate/paper.mcap"}) == {
        "paper": "results/simulate/paper.mcap"
    }
    assert F.evaluation_runs({"evaluation": "../data/My-Run.2/"}) == {
        "my_run_2": "../data/My-Run.2/"
    }
    assert F.evaluation_runs({"evaluation": {"b": "b.mcap", "a": "a.mcap", "x": None}}) == {
        "b": "b.mcap",
        "a": "a.mcap",
    }
    for bad in ("mc", "kf_full", "level2", "Ds1", "metrics"):
        with pytest.raises(ConfigError, match=f"logs.evaluation.{bad}"):
            F.evaluation_runs({"evaluation": {bad: "x.mcap"}})


def _merged(profile: str) -> dict:
    cfg = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    if profile:
        update_config(cfg, yaml.safe_load((REPO / "config" / profile).read_text()))
    return cfg


def test_report_context_names_the_log_and_the_noise_models():
    d = F.report_context(_merged(""))
    assert d["simulated"] and d["run"] == "paper"
    assert "simulated ``paper`` scenario (20.0 s, T = 0.048 s" in d["source"]
    f = F.report_context(_merged("f1tenth.yaml"))
    assert not f["simulated"] and f["run"] == "ds4"
    assert "``results/import/ds4.mcap``" in f["source"] and "FrictionMaps DS4" in f["source"]
    assert "/pf/pose" in f["source"]
    assert "ds2_still.mcap" in f["noise"]
    assert "tachometer gauss_markov (a = 0.8, k2 = 0.12" in f["noise"]
    assert "not measured" in f["noise"]
    assert f["runs"].count("``ds") == 5


def test_nees_panel_left_out_without_true_error_states():
    from carfuse.plots.diagnostics import plot_nees

    t = np.arange(0.0, 2.0, 0.05)
    rng = np.random.default_rng(5)
    base = pd.DataFrame(
        {"estimator": "kf_full", "t": t, "nis": rng.chisquare(3, t.size), "dof": 9.0}
    )
    with_nees = plot_nees(base.assign(nees=rng.chisquare(9, t.size)))
    without = plot_nees(base.assign(nees=np.nan, dof=np.nan))
    assert len(with_nees.axes) == 2
    assert len(without.axes) == 1
    assert "no NEES" in without.axes[0].get_title()
    assert without.axes[0].get_ylabel() == "NIS [-]"


def test_tables_and_figures_name_their_log(run):
    """The estimates table records run and log; a figure drawn from it names them."""
    import matplotlib.pyplot as plt

    from carfuse.stages.figures import _data_footer

    _, bag, outputs, _ = run
    src = F.parquet_source(outputs["estimates"])
    assert src == {"run": "paper", "log": str(bag)}
    assert F.parquet_source(outputs["nees"]) == src
    fig = plt.figure()
    _data_footer(fig, outputs["estimates"])
    assert [t.get_text() for t in fig.texts] == [f"data: run paper, log {bag}"]
    plt.close(fig)
