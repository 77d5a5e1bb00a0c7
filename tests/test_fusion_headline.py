"""The headline run as the Monte-Carlo campaign's most central draw (issue 17, item 3)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from carfuse.artifacts import provenance, write_json_artifact
from carfuse.fusion import synthetic
from carfuse.fusion.errors import FusionConfigError, FusionInputError
from carfuse.fusion.estimators import FusionConfig, run_estimators
from carfuse.fusion.headline import midrank_quantiles, typical_run
from carfuse.fusion.montecarlo import headline_quantiles, run_mc_shard
from carfuse.fusion.noise_model import NoiseModel
from carfuse.fusion.synthetic import KinematicProfile, kinematic_log
from carfuse.model.vehicle import VehicleParams
from carfuse.stages.fusion import _typical_draw, headline_columns, nominal_level

T = 0.048
VP = VehicleParams()


def test_midrank_quantiles_match_the_headline_quantile_definition():
    """Reference: headline_quantiles' (#less + #equal/2)/N, the quantile the report prints,
    computed by hand for one value; equal to the last bit (same rational numbers)."""
    rng = np.random.default_rng(3)
    x = np.round(rng.normal(size=40), 1)  # rounded: ties occur
    q = midrank_quantiles(x)
    for i in (0, 7, 21):
        hand = (np.sum(x < x[i]) + 0.5 * np.sum(x == x[i])) / x.size
        assert q[i] == hand


def test_typical_run_is_the_minimax_central_run():
    """Hand-computed: 5 runs, two metrics. Quantiles (mid-rank, N = 5) of
    a = [1, 2, 3, 4, 5] are [.1 .3 .5 .7 .9]; of b = [5, 1, 4, 2, 3]: [.9 .1 .7 .3 .5].
    max |q − .5| per run: [.4, .4, .2, .2, .4] → runs 2 and 3 tie at 0.2, the lower
    index (2) wins."""
    tab = pd.DataFrame({"seed": [0, 1, 2, 3, 4], "a": [1.0, 2, 3, 4, 5], "b": [5.0, 1, 4, 2, 3]})
    s, c = typical_run(tab, ["a", "b"])
    assert (s, c) == (2, pytest.approx(0.2, abs=1e-15))
    # the seed column, not the row position, is reported
    s2, _ = typical_run(tab.assign(seed=[10, 11, 12, 13, 14]).iloc[::-1], ["a", "b"])
    assert s2 == 12


def test_typical_run_refuses_missing_columns_and_nans():
    tab = pd.DataFrame({"seed": [0, 1], "a": [1.0, np.nan]})
    with pytest.raises(FusionInputError, match=r"non-finite .*\['a'\]"):
        typical_run(tab, ["a"])
    with pytest.raises(FusionInputError, match=r"no column\(s\) \['b'\]"):
        typical_run(tab, ["b"])


def test_nominal_level_needs_the_nominal_noise():
    assert nominal_level({"noise_scales": [0.5, 1.0, 2.0]}) == 1
    with pytest.raises(FusionConfigError, match="noise_scales"):
        nominal_level({"noise_scales": [0.5, 2.0]})


def test_headline_columns_are_the_reproduction_tables_section9_numbers():
    cols = headline_columns()
    assert "kf_observable.pos_err_x_max_m" in cols
    assert "odometry.heading_err_max_rad" in cols
    assert len(cols) == len(set(cols)) >= 6


def test_the_typical_draw_is_the_campaign_member_it_names(tmp_path):
    """The headline log is the chosen run's own draw: filtered again, its metrics equal
    that run's campaign row (the estimators are deterministic given the signals, so
    1e-9 relative allows only for summation order), and so its quantiles in the campaign
    are all within the reported centrality of the median."""
    sensors = synthetic.SENSORS
    truth = kinematic_log(VP, KinematicProfile(), 6.0, T, sensors, seed=0)
    noise = NoiseModel.from_sim_sensors(sensors, T)
    est = ("odometry", "accelerometer", "compass", "kf_full", "kf_observable", "rts")
    cfg = FusionConfig(estimators=est, observability=False)
    shard = run_mc_shard(truth, VP, noise, cfg, sensors, 0, 12, base_seed=5)
    path = write_json_artifact(tmp_path / "shard_0.json", "mc_shard", shard, provenance("t"))
    params = {"fusion": {"mc": {"base_seed": 5}}, "sensors": sensors}
    drawn, head, _ = _typical_draw(truth, [path], params, "fusion.x")
    index, c = head["fusion.x.headline.mc_index"], head["fusion.x.headline.centrality"]
    row = next(r for r in shard["rows"] if r["seed"] == index)
    _, metrics, _ = run_estimators(drawn, VP, noise, cfg)
    for col in headline_columns():
        assert metrics[f"fusion.{col}"] == pytest.approx(row[col], rel=1e-9), col
    table = pd.DataFrame(shard["rows"])
    q = headline_quantiles(metrics, table)
    qs = [q[f"fusion.mc.{col}_headline_quantile"] for col in headline_columns()]
    assert max(abs(v - 0.5) for v in qs) == pytest.approx(c, abs=1e-12)
