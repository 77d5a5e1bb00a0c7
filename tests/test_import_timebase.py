"""Tests of carfuse.logs.timebase: cleaning stamps, resampling jittery topics, merging events.

References are brute-force evaluations of the definitions in the module docstring, on
synthetic stamps with seeded jitter; tolerances are float64 round-off unless stated.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from mcap_ros2.writer import Writer as Ros2Writer

from carfuse.logs import (
    REPAIR_KEYS,
    CleanPolicy,
    TimebaseError,
    bag_files,
    clean_signals,
    common_span,
    find_gaps,
    find_still_segments,
    make_signal,
    merge_events,
    msgdef_text,
    read_log,
    read_signals,
    resample_signals,
    stamp_delays,
    table_to_signals,
    uniform_segments,
    write_bag,
)

START = 1_700_000_000_000_000_000
IMU = {"topic": "/imu", "type": "sensor_msgs/msg/Imu", "field": "linear_acceleration.x"}


def jittery(n: int, dt: float, jitter: float, seed: int, t0: float = 0.0) -> np.ndarray:
    """Stamps t0 + k dt + U(-jitter, jitter) dt, strictly increasing for jitter < 0.5."""
    rng = np.random.default_rng(seed)
    return t0 + dt * (np.arange(n) + rng.uniform(-jitter, jitter, n))


def brute(t, v, tau, method, thr):
    """The definition of resample_signals, one grid point at a time."""
    if tau < t[0] or tau > t[-1]:
        return math.nan
    hit = np.flatnonzero(t == tau)
    if hit.size:
        return v[hit[0]]
    k = int(np.flatnonzero(t <= tau)[-1])
    if t[k + 1] - t[k] > thr:
        return math.nan
    if method == "linear":
        return v[k] + (tau - t[k]) / (t[k + 1] - t[k]) * (v[k + 1] - v[k])
    if method == "zoh":
        return v[k]
    return v[k + 1] if (t[k + 1] - tau) < (tau - t[k]) else v[k]


@pytest.mark.parametrize("method", ["linear", "zoh", "nearest"])
def test_resample_matches_definition_on_jittery_stamps(method):
    # Two topics: 33 Hz +-40 % jitter, 19 Hz +-30 %, with a 2.5 s gap in the second.
    ta = jittery(400, 0.03, 0.4, seed=1)
    tb = jittery(250, 0.053, 0.3, seed=2, t0=0.01)
    tb = np.concatenate([tb[tb < 4.0], tb[tb > 6.5]])
    rng = np.random.default_rng(3)
    sig = {
        "a": make_signal(ta, rng.normal(size=ta.size)),
        "b": make_signal(tb, rng.normal(size=tb.size)),
    }
    dt = 0.02
    tab = resample_signals(sig, dt, method, max_gap_s=0.2)
    lo, hi = common_span(sig)
    assert tab["t"].iloc[0] == lo and tab["t"].iloc[-1] <= hi + 1e-12
    np.testing.assert_allclose(np.diff(tab["t"]), dt, rtol=0, atol=1e-12)
    for name, (t, v) in {
        "a": (ta, sig["a"]["value"].to_numpy()),
        "b": (tb, sig["b"]["value"].to_numpy()),
    }.items():
        ref = np.array([brute(t, v, x, method, 0.2) for x in tab["t"]])
        np.testing.assert_allclose(tab[name], ref, rtol=0, atol=1e-12, equal_nan=True)
    # Nothing is bridged across the gap of "b" (4.0 .. 6.5 s, minus the last/first sample).
    inside = (tab["t"] > tb[tb < 4.0][-1]) & (tab["t"] < tb[tb > 6.5][0])
    assert inside.sum() > 100 and tab.loc[inside, "b"].isna().all()
    assert tab.loc[~inside, "b"].notna().all() and tab["a"].notna().all()


def test_linear_resampling_of_a_line_is_exact():
    # A straight line is reproduced exactly by linear interpolation whatever the jitter.
    t = jittery(500, 0.05, 0.45, seed=4)
    sig = {"x": make_signal(t, 3.0 * t - 1.0)}
    tab = resample_signals(sig, 0.013, "linear", max_gap_s=1.0)
    np.testing.assert_allclose(tab["x"], 3.0 * tab["t"] - 1.0, rtol=0, atol=1e-12)


def test_no_extrapolation_and_explicit_span():
    sig = {"x": make_signal([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])}
    tab = resample_signals(sig, 0.5, "zoh", t0=0.0, t1=4.0, max_gap_s=5.0)
    np.testing.assert_array_equal(tab["t"], np.arange(9) * 0.5)
    np.testing.assert_array_equal(
        tab["x"], [np.nan, np.nan, 1.0, 1.0, 2.0, 2.0, 3.0, np.nan, np.nan]
    )


def test_default_gap_threshold_is_five_median_intervals():
    t = np.concatenate([np.arange(0, 1, 0.01), 1.0 + 0.049 + np.arange(0, 1, 0.01)])
    sig = {"x": make_signal(t, np.ones_like(t))}
    # A 0.059 s interval is 5.9 median intervals (> 5): flagged; 0.04 would not be.
    tab = resample_signals(sig, 0.005, "linear")
    gap = (tab["t"] > t[99]) & (tab["t"] < t[100])
    assert tab.loc[gap, "x"].isna().all() and tab.loc[~gap, "x"].notna().all()


def test_angles_interpolate_the_short_way_and_wrap():
    t = np.array([0.0, 1.0])
    sig = {"h": make_signal(t, [math.pi - 0.1, -math.pi + 0.1])}
    tab = resample_signals(sig, 0.5, "linear", angles=["h"], max_gap_s=2.0)
    # Half-way through a +0.2 rad turn across +-pi is +-pi (wrapped to +pi), not 0.
    np.testing.assert_allclose(tab["h"], [math.pi - 0.1, math.pi, -math.pi + 0.1], atol=1e-12)


def test_resample_refuses_bad_input():
    sig = {"x": make_signal([0.0, 1.0, 1.0], [0.0, 1.0, 2.0])}
    with pytest.raises(TimebaseError, match="not strictly increasing.*clean_signals"):
        resample_signals(sig, 0.1)
    with pytest.raises(TimebaseError, match="method"):
        resample_signals({"x": make_signal([0, 1], [0, 1])}, 0.1, "cubic")
    with pytest.raises(TimebaseError, match="dt"):
        resample_signals({"x": make_signal([0, 1], [0, 1])}, 0.0)
    with pytest.raises(TimebaseError, match="do not overlap"):
        resample_signals({"a": make_signal([0, 1], [0, 1]), "b": make_signal([2, 3], [0, 1])}, 0.1)


def test_merge_events_is_the_union_with_nan_where_no_sample():
    ta = jittery(50, 0.03, 0.3, seed=5)
    tb = jittery(30, 0.05, 0.3, seed=6)
    tb[7] = ta[10]  # one common instant
    sig = {"a": make_signal(ta, np.arange(50.0)), "b": make_signal(np.sort(tb), -np.arange(30.0))}
    ev = merge_events(sig)
    assert len(ev) == 50 + 30 - 1
    assert np.all(np.diff(ev["t"]) > 0)
    np.testing.assert_array_equal(ev["a"].notna(), np.isin(ev["t"], ta))
    np.testing.assert_array_equal(ev["b"].notna(), np.isin(ev["t"], tb))
    np.testing.assert_array_equal(ev.loc[ev["a"].notna(), "a"], np.arange(50.0))
    back = table_to_signals(ev, drop_nan=True)
    np.testing.assert_array_equal(back["b"]["t"], np.sort(tb))


def test_merge_events_keys_on_exact_stamps():
    # Two stamps 1 ns apart are two events even though their float t may round together.
    st_a = START + np.array([0, 1_000_000_000, 2_000_000_000], np.int64)
    st_b = st_a + np.array([1, 0, 0], np.int64)
    t = lambda s: (s - START) / 1e9  # noqa: E731
    sig = {
        "a": make_signal(t(st_a), [1.0, 2, 3], st_a),
        "b": make_signal(t(st_b), [4.0, 5, 6], st_b),
    }
    ev = merge_events(sig)
    np.testing.assert_array_equal(ev["stamp_ns"], [st_a[0], st_a[0] + 1, st_a[1], st_a[2]])
    np.testing.assert_array_equal(ev["a"], [1.0, np.nan, 2, 3])


def frame(t, v, stamps=None):
    return make_signal(np.asarray(t, float), np.asarray(v, float), stamps)


def test_clean_counts_and_repairs_each_defect():
    t = [0.0, 0.1, 0.1, 0.3, 0.2, 0.4, 0.5, 0.6]
    v = [0.0, 1.0, 9.0, 3.0, 2.0, np.nan, 5.0, np.inf]
    out, rep = clean_signals({"x": frame(t, v)}, source="log.mcap")
    assert set(rep) == set(REPAIR_KEYS)
    # 2 non-finite dropped, 1 out of order (0.2 after 0.3) sorted, 1 repeated stamp dropped
    # (the first of the two 0.1 s samples is kept).
    assert rep == {
        "nonfinite": 2,
        "duplicates": 1,
        "non_monotonic": 1,
        "stamp_outliers": 0,
        "gaps": 0,
        "outliers": 0,
    }
    np.testing.assert_array_equal(out["x"]["t"], [0.0, 0.1, 0.2, 0.3, 0.5])
    np.testing.assert_array_equal(out["x"]["value"], [0.0, 1.0, 2.0, 3.0, 5.0])


def test_clean_policy_errors_name_source_and_signal():
    sig = {"ax": frame([0.0, 0.1, 0.1], [0.0, 1.0, 2.0])}
    with pytest.raises(TimebaseError, match=r"log\.mcap: signal 'ax'.*repeat the previous stamp"):
        clean_signals(sig, {"duplicates": "error"}, source="log.mcap")
    with pytest.raises(TimebaseError, match=r"signal 'ax'.*earlier than their predecessor"):
        clean_signals({"ax": frame([0.0, 0.2, 0.1], [0, 1, 2])}, {"non_monotonic": "error"})
    with pytest.raises(TimebaseError, match="NaN or infinite"):
        clean_signals({"ax": frame([0.0, 0.1], [0, np.nan])}, {"nonfinite": "error"})
    with pytest.raises(TimebaseError, match="unknown key"):
        CleanPolicy.from_dict({"duplicate": "drop"})
    with pytest.raises(TimebaseError, match="nonfinite"):
        CleanPolicy.from_dict({"nonfinite": "ignore"})
    kept, rep = clean_signals(sig, {"duplicates": "keep"})
    assert len(kept["ax"]) == 3 and rep["duplicates"] == 0


def test_stamp_jump_of_years_dropped_when_rare_error_when_not():
    n = 400
    st = START + np.arange(n, dtype=np.int64) * 25_000_000
    st_bad = st.copy()
    st_bad[[50, 51]] = 0  # two messages stamped 1970 (an unset clock)
    sig = {"ax": frame((st_bad - START) / 1e9, np.ones(n), st_bad)}
    out, rep = clean_signals(sig)
    assert rep["stamp_outliers"] == 2 and len(out["ax"]) == n - 2
    # Half the log one year later (a clock change): not an outlier, refused.
    st_half = st.copy()
    st_half[n // 2 :] += 365 * 86400 * 10**9
    sig = {"ax": frame((st_half - START) / 1e9, np.ones(n), st_half)}
    with pytest.raises(TimebaseError, match=r"signal 'ax': 200 of 400 .*clock change"):
        clean_signals(sig)
    with pytest.raises(TimebaseError, match="log_policy.stamp_jumps: error"):
        clean_signals(
            {"ax": frame((st_bad - START) / 1e9, np.ones(n), st_bad)}, {"stamp_jumps": "error"}
        )


def test_gaps_counted_or_refused():
    t = np.concatenate([np.arange(0, 2, 0.02), 6.0 + np.arange(0, 2, 0.02)])
    sig = {"ax": frame(t, np.zeros_like(t))}
    _, rep = clean_signals(sig)
    assert rep["gaps"] == 1
    _, rep = clean_signals(sig, {"max_gap_s": 5.0})
    assert rep["gaps"] == 0
    with pytest.raises(TimebaseError, match=r"1 gap\(s\) longer than 0.1 s .*4.02 s after"):
        clean_signals(sig, {"gaps": "error"})
    np.testing.assert_allclose(find_gaps(t, 1.0), [[t[99], 6.0]])


def test_still_segments():
    t = np.arange(0, 30, 0.05)
    v = np.ones_like(t)
    v[(t > 5) & (t < 9)] = 0.0
    v[(t > 20) & (t < 27)] = 0.001
    segs = find_still_segments(frame(t, v), max_abs=0.01, min_duration_s=2.0)
    assert len(segs) == 2
    (a1, b1), (a2, b2) = segs  # longest first
    assert a1 == pytest.approx(20.05) and b1 == pytest.approx(26.95)
    assert a2 == pytest.approx(5.05) and b2 == pytest.approx(8.95)
    assert find_still_segments(frame(t, v), max_abs=0.01, min_duration_s=8.0) == []


def test_clock_offset_aligns_two_topics_on_the_grid(tmp_path):
    # Two sensors sample the same sine; the second's clock runs 0.2 s behind. With
    # clock_offset_s: 0.2 in the topic map the two agree on the common grid, to the
    # linear-interpolation error of each: |error| <= w^2 h^2 / 8 for sin(w t) and
    # intervals h <= 1.6 * 0.02 s (30 % jitter each side), so the difference stays
    # below 2 w^2 h^2 / 8 = 2.5e-3.
    w = 2 * math.pi * 0.5
    ta = jittery(500, 0.02, 0.3, seed=7)
    tb = jittery(500, 0.02, 0.3, seed=8)
    sig = {"a": frame(ta, np.sin(w * ta)), "b": frame(tb - 0.2, np.sin(w * tb))}
    tm = {"a": dict(IMU, topic="/a"), "b": dict(IMU, topic="/b")}
    path = tmp_path / "two.mcap"
    write_bag(path, sig, tm, start_time_ns=START)
    raw = read_signals(path, tm)
    tm_fixed = {"a": tm["a"], "b": dict(tm["b"], clock_offset_s=0.2)}
    fixed = read_signals(path, tm_fixed)
    diff_raw = resample_signals(raw, 0.01).eval("a - b").abs().max()
    tab = resample_signals(fixed, 0.01)
    assert diff_raw > 0.5  # 0.2 s at 0.5 Hz: |2 sin(w 0.1)| = 0.62
    bound = 2 * w**2 * (1.6 * 0.02) ** 2 / 8
    assert (tab["a"] - tab["b"]).abs().max() < bound


def write_imu_bag(path, header_ns, log_ns, values):
    with open(path, "wb") as fh:
        w = Ros2Writer(fh)
        schema = w.register_msgdef("sensor_msgs/msg/Imu", msgdef_text("sensor_msgs/msg/Imu"))
        for h, lg, v in zip(header_ns, log_ns, values, strict=True):
            msg = {
                "header": {"stamp": {"sec": int(h) // 10**9, "nanosec": int(h) % 10**9}},
                "linear_acceleration": {"x": float(v), "y": 0.0, "z": 0.0},
            }
            w.write_message("/imu", schema, msg, log_time=int(lg), publish_time=int(lg))
        w.finish()


def test_stamp_delays_measure_log_minus_header(tmp_path):
    n = 200
    hdr = START + np.arange(n, dtype=np.int64) * 10_000_000
    lat = 5_000_000 + (np.arange(n) % 3) * 1_000_000  # 5-7 ms transport latency
    path = tmp_path / "lat.mcap"
    write_imu_bag(path, hdr, hdr + lat, np.zeros(n))
    d = stamp_delays(path, {"ax": IMU})
    assert d["/imu"]["n"] == n
    assert d["/imu"]["median_s"] == pytest.approx(0.006, abs=1e-12)
    assert d["/imu"]["p05_s"] == pytest.approx(0.005, abs=1e-12)


def test_read_log_of_a_folder_of_split_bags(tmp_path):
    t = np.arange(300) * 0.01
    v = np.sin(t)
    tm = {"ax": IMU}
    folder = tmp_path / "rec"
    folder.mkdir()
    # rosbag2 names split files <name>_<i>.mcap; _10 sorts after _2 by number, not text.
    for i, sl in ((0, slice(0, 100)), (2, slice(100, 200)), (10, slice(200, 300))):
        write_bag(folder / f"rec_{i}.mcap", {"ax": frame(t[sl], v[sl])}, tm, start_time_ns=START)
    assert [p.name for p in bag_files(folder)] == ["rec_0.mcap", "rec_2.mcap", "rec_10.mcap"]
    got = read_log(folder, tm, ["ax"])["ax"]
    np.testing.assert_array_equal(got["stamp_ns"], START + np.rint(t * 1e9).astype(np.int64))
    np.testing.assert_array_equal(got["value"], v)
    assert got.attrs["n_unsorted"] == 0
    (tmp_path / "empty").mkdir()
    with pytest.raises(TimebaseError, match="no .mcap file"):
        bag_files(tmp_path / "empty")
    with pytest.raises(TimebaseError, match="no such bag or folder"):
        bag_files(tmp_path / "absent.mcap")


def test_clean_empty_and_single_sample_signals():
    out, rep = clean_signals({"e": frame([], []), "one": frame([1.0], [2.0])})
    assert len(out["e"]) == 0 and len(out["one"]) == 1 and not any(rep.values())
    out, rep = clean_signals({"nan": frame([0.0, 1.0], [np.nan, np.nan])})
    assert len(out["nan"]) == 0 and rep["nonfinite"] == 2


def test_uniform_segments_split_at_gaps_and_interpolate_linearly():
    # Reference: a signal linear in t is reproduced exactly (to rounding) by linear
    # interpolation, so each piece's values must equal the line on its grid; the gap of
    # 1 s (> 5 median steps of 0.02 s) splits the log, the lone sample after the second
    # gap is dropped (a piece of 1 sample has no interval to resample).
    rng = np.random.default_rng(3)
    t = np.r_[np.arange(0.0, 2.0, 0.02), np.arange(3.0, 4.0, 0.02), 5.0]
    t = t + rng.uniform(0.0, 0.004, t.size)  # jitter, below a fifth of a step
    sig = {
        "v": pd.DataFrame({"t": t, "value": 3.0 * t - 1.0}),
        "c": pd.DataFrame({"t": t, "value": -t}),
    }
    segs = uniform_segments(sig, dt=0.02)
    assert len(segs) == 2
    for seg, start in zip(segs, (t[0], t[100]), strict=True):
        tt = seg["v"]["t"].to_numpy()
        np.testing.assert_allclose(np.diff(tt), 0.02, rtol=1e-9)
        np.testing.assert_allclose(seg["v"]["value"], 3.0 * (start + tt) - 1.0, atol=1e-12)
        np.testing.assert_allclose(seg["c"]["value"], -(start + tt), atol=1e-12)
    shifted = {"v": sig["v"], "c": sig["c"].assign(t=t + 1e-3)}
    with pytest.raises(TimebaseError, match="do not share their time stamps"):
        uniform_segments(shifted)
    with pytest.raises(TimebaseError, match="no gap-free piece"):
        uniform_segments({"v": pd.DataFrame({"t": [0.0, 1.0, 2.0], "value": [0.0] * 3})}, dt=0.1)
