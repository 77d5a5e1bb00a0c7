"""One log policy for every reader (issue 19 items 2-5): jumps, gaps, ranges, truth, cut CSVs.

Each test builds its broken log in tmp_path and states the exact expected behaviour: a
counted repair or an error naming the file, the signal and what was expected.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from carfuse.logs import (
    CsvImportError,
    TimebaseError,
    clean_signals,
    import_csv_log,
    mark_gaps,
    read_clean_log,
    read_signals,
    write_bag,
)
from carfuse.logs.signals import PLAUSIBLE_RANGES

START = 1_700_000_000_000_000_000
T = 0.048  # [s] the paper's sample time


def frame(t, v) -> pd.DataFrame:
    t = np.asarray(t, float)
    return pd.DataFrame(
        {"t": t, "value": np.asarray(v, float), "stamp_ns": START + np.round(t * 1e9).astype(int)}
    )


# ------------------------------------------------------------------ stamp jumps


def test_one_row_an_hour_off_is_dropped_and_counted():
    t = np.arange(200) * T
    t[120] += 3600.0  # one row an hour off (the CSV case), the rest in place
    out, rep = clean_signals({"tachometer": frame(t, np.ones(200))}, source="run.csv")
    assert rep["stamp_outliers"] == 1 and rep["gaps"] == 0
    assert out["tachometer"]["t"].max() < 200 * T  # the log spans its ~9.6 s, not 3609 s


def test_rest_of_the_file_an_hour_later_is_a_clock_change():
    t = np.arange(200) * T
    t[120:] += 3600.0
    with pytest.raises(TimebaseError, match=r"run\.csv: signal 'tachometer': .*clock change"):
        clean_signals({"tachometer": frame(t, np.ones(200))}, source="run.csv")


def test_default_jump_threshold_keeps_a_slow_log():
    """A 0.5 Hz log (2 s intervals): the threshold is 20 median intervals, not 1 s."""
    t = np.arange(50) * 2.0
    out, rep = clean_signals({"compass": frame(t, np.zeros(50))})
    assert rep["stamp_outliers"] == 0 and len(out["compass"]) == 50


# ------------------------------------------------------------------ gaps


def test_gap_is_filled_with_nan_never_bridged():
    t = np.r_[np.arange(0, 5, T), np.arange(9, 12, T)]
    sig, rep = clean_signals({"tachometer": frame(t, np.ones(t.size))})
    assert rep["gaps"] == 1
    marked, gaps = mark_gaps(sig)
    df = marked["tachometer"]
    inside = (df["t"] > t[t < 5][-1]) & (df["t"] < 9.0)
    # ~4 s / 0.048 s points inside, every one missing, at the median interval, none
    # closer than half an interval to the sample that ends the gap
    assert abs(inside.sum() - (9.0 - t[t < 5][-1]) / T) <= 1.5
    assert df.loc[inside, "t"].max() < 9.0 - T / 2
    assert df.loc[inside, "value"].isna().all() and df.loc[~inside, "value"].eq(1.0).all()
    assert np.all(np.diff(df["t"]) > 0) and np.all(np.diff(df["stamp_ns"]) > 0)
    assert gaps == [("tachometer", pytest.approx(t[t < 5][-1]), pytest.approx(9.0))]


# ------------------------------------------------------------------ physical ranges


def test_sample_of_1e30_is_an_outlier_never_fed_on():
    v = np.zeros(100)
    v[40] = 1e30
    out, rep = clean_signals({"accel_x": frame(np.arange(100) * T, v)}, source="b.mcap")
    assert rep["outliers"] == 1 and out["accel_x"]["value"].abs().max() == 0.0
    with pytest.raises(TimebaseError, match=r"b\.mcap: signal 'accel_x': 1 sample\(s\) outside"):
        clean_signals(
            {"accel_x": frame(np.arange(100) * T, v)}, {"outliers": "error"}, source="b.mcap"
        )


def test_wheel_rate_limit_is_the_users_declaration():
    v = np.full(100, 300.0)  # rad/s
    sig = {"tachometer": frame(np.arange(100) * T, v)}
    assert clean_signals(sig)[1]["outliers"] == 0  # default 1000 rad/s
    assert clean_signals(sig, {"max_wheel_rate_rad_s": 200.0})[1]["outliers"] == 100
    assert PLAUSIBLE_RANGES["accel_x"] == (-50 * 9.80665, 50 * 9.80665)  # 50 g


# ------------------------------------------------------------------ truth absent, not zeros


def test_truth_field_not_written_is_absent_not_zero(tmp_path):
    """A pose-only truth (an imported real log): truth_vx is absent, not 1200 zeros."""
    t = np.arange(50) * T
    tm = {
        "truth_x": {
            "topic": "/gt",
            "type": "nav_msgs/msg/Odometry",
            "field": "pose.pose.position.x",
        },
        "truth_vx": {
            "topic": "/gt",
            "type": "nav_msgs/msg/Odometry",
            "field": "twist.twist.linear.x",
        },
    }
    path = tmp_path / "pose_only.mcap"
    write_bag(path, {"truth_x": pd.DataFrame({"t": t, "value": t})}, {"truth_x": tm["truth_x"]},
              start_time_ns=START)  # fmt: skip
    got = read_signals(path, tm)  # every mapped signal the bag has
    assert set(got) == {"truth_x"}
    sig, _ = read_clean_log(path, tm)
    assert "truth_vx" not in sig


# ------------------------------------------------------------------ CSV cut by a write


def _csv(tmp_path, text: str):
    (tmp_path / "r.csv").write_text(text)
    spec = {
        "files": {
            "r": {
                "path": "r.csv",
                "time": {"seconds": "t"},
                "signals": {"tachometer": {"column": "w"}, "accel_x": {"column": "ax"}},
            }
        }
    }
    tm = {
        "tachometer": {
            "topic": "/imu",
            "type": "sensor_msgs/msg/Imu",
            "field": "angular_velocity.z",
        },
        "accel_x": {
            "topic": "/imu",
            "type": "sensor_msgs/msg/Imu",
            "field": "linear_acceleration.x",
        },
    }
    return spec, tm


ROWS = "t,w,ax\n" + "".join(f"{1.0 + 0.048 * i:.6f},46.{i:06d},0.{i:06d}\n" for i in range(50))


@pytest.mark.parametrize(
    ("tail", "why"),
    [
        ("3.400000,46.5,", "fields"),  # cut after a separator: a field missing
        ("3.400000,46.5", "fields"),  # cut inside the w column: ax missing too
        ("3.400000,46.432100,0.3", "decimal"),  # cut inside the last number (an unused column)
    ],
)
def test_csv_cut_last_row_is_dropped_and_counted_or_refused(tmp_path, tail, why):
    spec, tm = _csv(tmp_path, ROWS + tail)
    res = import_csv_log(spec, tm, tmp_path / "o.mcap", data_dir=tmp_path)
    assert res.repairs["truncated"] == 1
    got = read_signals(tmp_path / "o.mcap", tm)
    assert len(got["tachometer"]) == 50 and got["tachometer"]["value"].iloc[-1] == 46.000049
    with pytest.raises(CsvImportError, match=rf"r\.csv: line 52 \(the last\) looks cut.*{why}"):
        import_csv_log(spec, tm, tmp_path / "o2.mcap", data_dir=tmp_path,
                       policy={"truncated_rows": "error"})  # fmt: skip


def test_csv_complete_last_line_is_kept(tmp_path):
    spec, tm = _csv(tmp_path, ROWS + "3.400000,46.5,0.3\n")  # ends with a newline: complete
    res = import_csv_log(spec, tm, tmp_path / "o.mcap", data_dir=tmp_path)
    assert res.repairs["truncated"] == 0
    assert read_signals(tmp_path / "o.mcap", tm)["tachometer"]["value"].iloc[-1] == 46.5


# ------------------------------------------------------------------ the floor: a 4 s hole


def test_four_second_hole_in_an_evaluation_bag(tmp_path, default_config):
    """Issue 19's floor: a 4 s tachometer hole (5-9 s) in the simulated paper run.

    ``fusion.repairs.gaps >= 1``; no update inside the hole, so the full filter's
    position covariance grows across it (P_xx at its end > 10x at its start: the
    prediction's growth, vs a steady state that an update would hold); and the
    ``kf_full`` position error over the stretch (hole + 1 s) no worse, in RMS, than
    the odometry's. Reference: on main the filter bridged the hole by interpolation
    and its max x error went 0.0033 -> 2.25 m (issue 19); measured here 0.72 m (the
    odometry: 1.71 m).
    """
    from carfuse.fusion.estimators import run_estimators
    from carfuse.fusion.noise_model import NoiseModel
    from carfuse.logs import read_metadata
    from carfuse.model.vehicle import VehicleParams
    from carfuse.stages import params as P
    from carfuse.stages.fusion import read_evaluation_log
    from carfuse.stages.simulate import run_simulate

    cfg = default_config
    full = tmp_path / "paper.mcap"
    run_simulate("paper", P.scenario_params(cfg, "paper"), out_bag=full,
                 out_metrics=tmp_path / "m.json", inputs=(), log=tmp_path / "sim.log")  # fmt: skip
    sig = read_signals(full, cfg["topic_map"])
    tach = sig["tachometer"]
    sig["tachometer"] = tach[~((tach["t"] > 5.0) & (tach["t"] < 9.0))].reset_index(drop=True)
    holed = tmp_path / "holed.mcap"
    write_bag(holed, {k: v[["t", "value"]] for k, v in sig.items()},
              {k: cfg["topic_map"][k] for k in sig}, start_time_ns=cfg["start_time_ns"],
              metadata={"carfuse.truth": read_metadata(full)["carfuse.truth"]})  # fmt: skip

    signals, repairs = read_evaluation_log(holed, P.fusion_params(cfg))
    assert repairs["fusion.repairs.gaps"] >= 1
    noise = NoiseModel.from_sim_sensors(cfg["sensors"], T, **cfg["fusion"]["noise_settings"])
    ecfg = {**cfg["fusion"]["estimators_config"], "observability": False}
    ecfg["estimators"] = ["odometry", "accelerometer", "compass", "kf_full"]
    est, _, rep = run_estimators(signals, VehicleParams.from_dict(cfg["vehicle"]), noise, ecfg)
    t = est["kf_full"]["t"].to_numpy()
    assert np.isnan(rep["nav"].measurements()[(t > 5.05) & (t < 8.95)]).all()  # no update
    pxx = rep["kf"].P_filt[:, 0, 0]
    assert pxx[np.searchsorted(t, 8.95)] > 10 * pxx[np.searchsorted(t, 5.0)]

    def rms(name):
        df = est[name]
        e = np.hypot(df["x"] - df["truth_x"], df["y"] - df["truth_y"]).to_numpy()
        s = (t >= 5.0) & (t <= 10.0)
        return float(np.sqrt(np.mean(e[s] ** 2)))

    assert rms("kf_full") <= rms("odometry")
    # the gap is marked in the estimates of every estimator that uses the tachometer
    inside, outside = (t > 5.05) & (t < 8.95), (t < 4.9) | (t > 9.1)
    for name in ("kf_full", "odometry"):
        gap = est[name]["gap"].to_numpy(bool)
        assert gap[inside].all() and not gap[outside].any(), name
    assert not est["accelerometer"]["gap"].any()  # it does not read the tachometer
