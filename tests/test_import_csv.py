"""Tests of the CSV importer (carfuse.logs.csv_import) and the import stage.

The CSV files are generated in tmp_path. References: the conversion formulas of the
module docstring evaluated with numpy, scipy's Rotation for the quaternion heading,
and the motor helper's independent F1TENTH core reader for the derived columns.
Values pass through the bag as float64, scaled by the topic map on writing and back
on reading, so they agree to a few ulp (rtol 1e-12); stamps are integers and exact.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from carfuse.artifacts import sha256_file
from carfuse.logs import (
    CsvImportError,
    bag_topics,
    import_csv_log,
    parse_import_spec,
    read_metadata,
    read_signals,
)
from carfuse.metrics import METRIC_KEY_RE, read_metrics
from carfuse.stages.import_logs import import_params, run_import_csv

REPO = Path(__file__).resolve().parents[1]
START_S = 1_651_608_966
IMU_T = "sensor_msgs/msg/Imu"
TOPIC_MAP = {
    "accel_x": {"topic": "/imu", "type": IMU_T, "field": "linear_acceleration.x", "unit": "m/s^2"},
    "accel_y": {"topic": "/imu", "type": IMU_T, "field": "linear_acceleration.y"},
    "compass": {"topic": "/imu", "type": IMU_T, "field": "orientation", "transform": "yaw"},
    "gyro_z": {"topic": "/imu", "type": IMU_T, "field": "angular_velocity.z", "scale": 2.0},
    "drive_voltage": {"topic": "/core", "type": "carfuse_msgs/msg/MotorState", "field": "voltage"},
    "drive_current": {"topic": "/core", "type": "carfuse_msgs/msg/MotorState", "field": "current"},
    "tachometer": {
        "topic": "/wheel",
        "type": "sensor_msgs/msg/JointState",
        "field": "velocity[name=front_left_wheel]",
    },
    "truth_theta": {
        "topic": "/pose",
        "type": "geometry_msgs/msg/PoseStamped",
        "field": "pose.orientation",
        "transform": "yaw",
    },
    "truth_x": {
        "topic": "/pose",
        "type": "geometry_msgs/msg/PoseStamped",
        "field": "pose.position.x",
    },
}


def stamps(n: int, dt: float, seed: int, jitter: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """(s, ns) columns of jittery increasing ROS stamps."""
    rng = np.random.default_rng(seed)
    ns = START_S * 10**9 + np.rint(1e9 * dt * (np.arange(n) + rng.uniform(-jitter, jitter, n)))
    ns = ns.astype(np.int64)
    return ns // 10**9, ns % 10**9


def write_csv(path: Path, cols: dict, index: bool = True) -> Path:
    df = pd.DataFrame(cols)
    if index:  # the F1TENTH files start with an unnamed pandas index column
        df.insert(0, "", 0)
    df.to_csv(path, index=False)
    return path


def imu_csv(path: Path, n: int = 200, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    s, ns = stamps(n, 0.03, seed)
    q = rng.normal(size=(n, 4))
    cols = {
        "s": s,
        "ns": ns,
        "ax": rng.normal(0, 0.2, n),
        "ay": rng.normal(0, 0.2, n),
        "phi_y": rng.uniform(-180, 180, n),
        "wz": rng.normal(0, 30, n),
        "q.x": q[:, 0],
        "q.y": q[:, 1],
        "q.z": q[:, 2],
        "q.w": q[:, 3],
    }
    write_csv(path, cols)
    return cols


IMU_FILE = {
    "path": "imu.csv",
    "time": {"sec": "s", "nsec": "ns"},
    "signals": {
        "accel_x": {"column": "ay", "scale": -9.80665, "raw_unit": "g", "unit": "m/s^2"},
        "accel_y": {"column": "ax", "scale": 9.80665, "raw_unit": "g"},
        "compass": {"column": "phi_y", "scale": -math.pi / 180, "raw_unit": "deg", "unit": "rad"},
        "gyro_z": {"column": "wz", "scale": math.pi / 180, "raw_unit": "deg/s", "unit": "rad/s"},
    },
}


def test_round_trip_values_and_exact_stamps(tmp_path):
    cols = imu_csv(tmp_path / "imu.csv")
    spec = {"files": {"imu": IMU_FILE}}
    res = import_csv_log(spec, TOPIC_MAP, tmp_path / "out.mcap", name="t", data_dir=tmp_path)
    got = read_signals(tmp_path / "out.mcap", TOPIC_MAP)
    st_ns = cols["s"] * 10**9 + cols["ns"]
    assert set(got) == {"accel_x", "accel_y", "compass", "gyro_z"}
    for name in got:
        np.testing.assert_array_equal(got[name]["stamp_ns"], st_ns)  # header stamps as recorded
        np.testing.assert_allclose(got[name]["t"], (st_ns - st_ns[0]) / 1e9, rtol=0, atol=1e-15)
    np.testing.assert_allclose(got["accel_x"]["value"], -9.80665 * cols["ay"], rtol=1e-12)
    np.testing.assert_allclose(got["accel_y"]["value"], 9.80665 * cols["ax"], rtol=1e-12)
    np.testing.assert_allclose(got["gyro_z"]["value"], np.radians(cols["wz"]), rtol=1e-12)
    # The compass goes through a heading-only quaternion: compare wrapped angles.
    d = np.angle(np.exp(1j * (got["compass"]["value"] - (-np.radians(cols["phi_y"])))))
    assert np.abs(d).max() < 1e-12
    assert res.start_time_ns == st_ns[0] and res.repairs["nonfinite"] == 0
    rec = json.loads(read_metadata(tmp_path / "out.mcap")["carfuse.import"]["json"])
    assert rec["files"]["imu"]["rows"] == 200 and rec["signals"]["accel_x"] == 200


def test_quaternion_heading_matches_scipy(tmp_path):
    cols = imu_csv(tmp_path / "imu.csv", seed=1)
    spec = {
        "files": {
            "pose": {
                "path": "imu.csv",
                "time": {"sec": "s", "nsec": "ns"},
                "signals": {"truth_theta": {"quaternion": ["q.x", "q.y", "q.z", "q.w"]}},
            }
        }
    }
    import_csv_log(spec, TOPIC_MAP, tmp_path / "q.mcap", data_dir=tmp_path)
    got = read_signals(tmp_path / "q.mcap", TOPIC_MAP)["truth_theta"]["value"].to_numpy()
    q = np.column_stack([cols[k] for k in ("q.x", "q.y", "q.z", "q.w")])
    ref = Rotation.from_quat(q).as_euler("ZYX")[:, 0]  # scipy normalises; (x, y, z, w) order
    assert np.abs(np.angle(np.exp(1j * (got - ref)))).max() < 1e-9  # float32-free path: ~1e-15


def test_derived_columns_match_the_f1tenth_core_conversions(tmp_path):
    rng = np.random.default_rng(2)
    n = 150
    s, ns = stamps(n, 0.054, seed=2)
    dc = rng.uniform(-0.3, 0.3, n)
    dc[[3, 40]] = 0.0  # sign(0) = 0 in both readers
    cols = {"s": s, "ns": ns, "cM": rng.uniform(0, 20, n), "DC": dc, "VI": rng.uniform(11, 12.5, n)}
    write_csv(tmp_path / "coreData.csv", cols)
    spec = {
        "files": {
            "core": {
                "path": "coreData.csv",
                "time": {"sec": "s", "nsec": "ns"},
                "signals": {
                    "drive_voltage": {"column": "DC", "multiply_by": "VI", "unit": "V"},
                    "drive_current": {"column": "cM", "sign_of": "DC", "unit": "A"},
                },
            }
        }
    }
    import_csv_log(spec, TOPIC_MAP, tmp_path / "c.mcap", data_dir=tmp_path)
    got = read_signals(tmp_path / "c.mcap", TOPIC_MAP)
    # Reference: the VESC conversions written out here (voltage = DC * VI, current =
    # cM * sign(DC), t from the first stamp); exact in float64 but the bag's float64 t.
    st = s.astype(np.int64) * 10**9 + ns.astype(np.int64)
    ref = {"drive_voltage": cols["DC"] * cols["VI"], "drive_current": cols["cM"] * np.sign(dc)}
    for name in ("drive_voltage", "drive_current"):
        np.testing.assert_allclose(got[name]["value"], ref[name], rtol=1e-15, atol=0)
        np.testing.assert_allclose(got[name]["t"], (st - st[0]) * 1e-9, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(got[name]["stamp_ns"], st)


def test_divide_by_vehicle_seconds_time_and_crop(tmp_path):
    t = np.arange(0.0, 10.0, 0.05)
    write_csv(tmp_path / "odom.csv", {"t_ms": t * 1000.0, "vx": 0.5 + 0 * t}, index=False)
    spec = {
        "files": {
            "odom": {
                "path": "odom.csv",
                "time": {"seconds": "t_ms", "scale": 1e-3},
                "signals": {"tachometer": {"column": "vx", "divide_by_vehicle": "r"}},
            }
        },
        "crop_s": [2.0, 4.0],
    }
    res = import_csv_log(
        spec, TOPIC_MAP, tmp_path / "o.mcap", data_dir=tmp_path, vehicle={"r": 0.05}
    )
    got = read_signals(tmp_path / "o.mcap", TOPIC_MAP)["tachometer"]
    np.testing.assert_allclose(got["value"], 10.0, rtol=1e-15)  # 0.5 m/s / 0.05 m
    # The crop [2, 4] s keeps 41 samples (both ends) and re-bases t to the crop start.
    assert len(got) == 41 and res.repairs["cropped"] == 200 - 41
    np.testing.assert_allclose(got["t"], np.arange(41) * 0.05, atol=1e-9)
    assert res.start_time_ns == 2_000_000_000
    with pytest.raises(CsvImportError, match=r"divide_by_vehicle 'r' needs config vehicle\.r"):
        import_csv_log(spec, TOPIC_MAP, tmp_path / "x.mcap", data_dir=tmp_path)


def test_still_segment_and_heading_alignment(tmp_path):
    t = np.arange(0.0, 30.0, 0.05)
    v = np.where((t >= 12.0) & (t <= 19.0), 0.0, 1.0)
    st_ns = START_S * 10**9 + np.rint(t * 1e9).astype(np.int64)
    s, ns = st_ns // 10**9, st_ns % 10**9
    heading_true = 0.3 * np.sin(0.2 * t)
    # An IMU yaw: clockwise, from an origin 1.2 rad off (compass = heading - 1.2 rad).
    yaw_deg = -np.degrees(heading_true - 1.2)
    q = Rotation.from_euler("z", heading_true[:, None]).as_quat()
    cols = {"s": s, "ns": ns, "vx": v, "phi_y": yaw_deg, "ay": 0 * t, "ax": 0 * t, "wz": 0 * t}
    cols.update({k: q[:, i] for i, k in enumerate(("q.x", "q.y", "q.z", "q.w"))})
    write_csv(tmp_path / "all.csv", cols)
    files = {
        "imu": {**IMU_FILE, "path": "all.csv"},
        "odom": {
            "path": "all.csv",
            "time": {"sec": "s", "nsec": "ns"},
            "signals": {"tachometer": {"column": "vx"}},
        },
        "pose": {
            "path": "all.csv",
            "time": {"sec": "s", "nsec": "ns"},
            "signals": {"truth_theta": {"quaternion": ["q.x", "q.y", "q.z", "q.w"]}},
        },
    }
    spec = {"files": files, "align_heading": {"signal": "compass", "reference": "truth_theta"}}
    res = import_csv_log(spec, TOPIC_MAP, tmp_path / "a.mcap", data_dir=tmp_path)
    assert res.aligned["compass"] == pytest.approx(1.2, abs=1e-9)
    got = read_signals(tmp_path / "a.mcap", TOPIC_MAP)
    err = np.angle(np.exp(1j * (got["compass"]["value"] - got["truth_theta"]["value"])))
    assert np.abs(err).max() < 1e-9
    spec = {
        "files": files,
        "still": {"signal": "tachometer", "max_abs": 0.01, "min_duration_s": 3.0},
    }
    res = import_csv_log(spec, TOPIC_MAP, tmp_path / "s.mcap", data_dir=tmp_path)
    assert res.crop_s == pytest.approx((12.0, 19.0), abs=1e-6)
    assert read_signals(tmp_path / "s.mcap", TOPIC_MAP)["tachometer"]["value"].abs().max() == 0
    spec["still"]["min_duration_s"] = 8.0
    with pytest.raises(
        CsvImportError, match=r"no segment of at least 8 s .*longest still run: 7 s"
    ):
        import_csv_log(spec, TOPIC_MAP, tmp_path / "s2.mcap", data_dir=tmp_path)


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda s: s["files"]["imu"].update(rate=5), r"files\.imu: unknown key\(s\) \['rate'\]"),
        (
            lambda s: s["files"]["imu"]["signals"]["accel_x"].update(
                quaternion=["a", "b", "c", "d"]
            ),
            "exactly one of 'column' or 'quaternion'",
        ),
        (
            lambda s: s["files"]["imu"].update(time={"stamp": "s"}),
            "'sec' .*'seconds' or 'nanoseconds'",
        ),
        (lambda s: s["files"]["imu"].update(time={"sec": "s"}), "'sec' needs 'nsec'"),
        (
            lambda s: s["files"]["imu"]["signals"].update(speed={"column": "vx"}),
            "signal 'speed' is not in the topic map",
        ),
        (
            lambda s: s["files"].update(
                imu2={**IMU_FILE, "signals": {"accel_x": {"column": "ay"}}}
            ),
            "'accel_x' is already read from file 'imu'",
        ),
        (
            lambda s: s["files"].update(
                imu2={**IMU_FILE, "signals": {"gyro_z_2": {"column": "wz"}}}
            ),
            "not in the topic map",
        ),
        (lambda s: s.update(crop_s=[5.0, 1.0]), r"crop_s: expected 0 <= start < end"),
        (
            lambda s: s.update(still={"signal": "nope", "max_abs": 1.0}),
            r"still\.signal: expected one of the imported signals",
        ),
    ],
)
def test_spec_errors_name_the_key(mutate, match):
    spec = {"files": {"imu": json.loads(json.dumps(IMU_FILE))}}
    mutate(spec)
    with pytest.raises(CsvImportError, match=match):
        parse_import_spec(spec, "run1", TOPIC_MAP)


def test_two_files_on_one_topic_is_refused():
    tm = dict(
        TOPIC_MAP,
        truth_x=dict(TOPIC_MAP["truth_x"], topic="/imu", type=IMU_T, field="linear_acceleration.z"),
    )
    spec = {
        "files": {
            "imu": IMU_FILE,
            "pose": {
                "path": "p.csv",
                "time": {"sec": "s", "nsec": "ns"},
                "signals": {"truth_x": {"column": "x"}},
            },
        }
    }
    with pytest.raises(
        CsvImportError,
        match=r"'accel_x' \(file 'imu'\) and 'truth_x' \(file 'pose'\) map to the same topic /imu",
    ):
        parse_import_spec(spec, "r", tm)


@pytest.mark.parametrize(
    ("signal", "entry", "match"),
    [
        ("accel_x", {"column": "ay", "unit": "g"}, r"accel_x.*is in m/s\^2.*got 'g'"),
        (
            "accel_x",
            {"column": "ay", "raw_unit": "g"},
            r"scale: 1.0 does not convert g to m/s\^2 \(expected \+-9.80665",
        ),
        (
            "compass",
            {"column": "phi_y", "scale": 0.0175, "raw_unit": "deg", "unit": "rad"},
            "does not convert deg to rad",
        ),
        (
            "gyro_z",
            {"column": "wz", "scale": 57.3, "raw_unit": "deg/s", "unit": "rad/s"},
            "does not convert deg/s",
        ),
        (
            "accel_y",
            {"column": "ax", "scale": 9.8, "raw_unit": "m/s^2"},
            r"does not convert m/s\^2 to m/s\^2 \(expected \+-1",
        ),
        ("accel_x", {"column": "ay", "unit": "m/s^2", "scale": 1.0}, None),
        ("accel_x", {"column": "ay", "scale": -9.81, "raw_unit": "g"}, None),  # 0.03 %: accepted
        ("accel_x", {"column": "ay", "scale": 9.80665, "raw_unit": "g", "unit": "m/s²"}, None),
    ],
)
def test_unit_checks(signal, entry, match):
    spec = {
        "files": {
            "imu": {
                "path": "imu.csv",
                "time": {"sec": "s", "nsec": "ns"},
                "signals": {signal: entry},
            }
        }
    }
    if match is None:
        parse_import_spec(spec, "r", TOPIC_MAP)
    else:
        with pytest.raises(CsvImportError, match=match):
            parse_import_spec(spec, "r", TOPIC_MAP)


def test_topic_map_unit_must_agree():
    tm = dict(TOPIC_MAP, gyro_z=dict(TOPIC_MAP["gyro_z"], unit="deg/s"))
    spec = {"files": {"imu": {**IMU_FILE, "signals": {"gyro_z": IMU_FILE["signals"]["gyro_z"]}}}}
    with pytest.raises(CsvImportError, match="differs from the topic map's unit 'deg/s'"):
        parse_import_spec(spec, "r", tm)


def make_config(tmp_path: Path) -> dict:
    (tmp_path / "data" / "run").mkdir(parents=True)
    imu_csv(tmp_path / "data" / "run" / "imu.csv")
    return {
        "data_dir": str(tmp_path / "data"),
        "vehicle": {"r": 0.05},
        "topic_map": TOPIC_MAP,
        "import": {"csv": {"run1": {"subdir": "run", "files": {"imu": IMU_FILE}}}},
    }


def test_stage_metrics_provenance_and_determinism(tmp_path):
    cfg = make_config(tmp_path)
    params = import_params(cfg, "run1")
    assert set(params["topic_map"]) == {"accel_x", "accel_y", "compass", "gyro_z"}
    out = tmp_path / "results" / "import"
    m = run_import_csv("run1", params, out / "run1.mcap", out / "metrics" / "run1.json")
    assert all(METRIC_KEY_RE.match(k) and k.startswith("import.run1.") for k in m)
    assert m["import.run1.repairs.duplicates"] == 0 and m["import.run1.n_signals"] == 4
    assert m["import.run1.rate_hz.imu"] == pytest.approx(1 / 0.03, rel=0.05)  # jittered median
    assert read_metrics(out / "metrics" / "run1.json") == m
    prov = json.loads(read_metadata(out / "run1.mcap")["carfuse.provenance"]["json"])
    csv = str(tmp_path / "data" / "run" / "imu.csv")
    assert prov["stage"] == "import" and prov["inputs"] == {csv: sha256_file(csv)}
    first = sha256_file(out / "run1.mcap")
    run_import_csv("run1", params, out / "again.mcap", out / "metrics" / "again.json")
    assert sha256_file(out / "again.mcap") == first  # no timestamp in the artifact


def test_import_rule_through_snakemake(tmp_path):
    """The rule import_csv wires config → params → script → bag + merged metrics."""
    cfg = make_config(tmp_path)
    work = tmp_path / "work"
    (work / "config").mkdir(parents=True)
    (work / "config" / "config.yaml").write_text((REPO / "config" / "config.yaml").read_text())
    profile = {
        "simulate": {"scenarios": []},
        "data_dir": cfg["data_dir"],
        "topic_map": {k: v for k, v in TOPIC_MAP.items() if k in IMU_FILE["signals"]},
        "import": cfg["import"],
    }
    (work / "profile.yaml").write_text(yaml.safe_dump(profile))
    cmd = [
        sys.executable, "-m", "snakemake", "-s", str(REPO / "Snakefile"), "-d", str(work),
        "--configfile", str(work / "profile.yaml"), "-j1",
        "results/import/run1.mcap", "results/import/metrics.json",
    ]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert set(bag_topics(work / "results" / "import" / "run1.mcap")) == {"/imu"}
    merged = read_metrics(work / "results" / "import" / "metrics.json")
    assert merged["import.run1.n_samples"] == 4 * 200


CSV_SETTINGS = settings(
    max_examples=30,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


@CSV_SETTINGS
@given(
    n=st.integers(1, 40),
    data=st.data(),
    scale=st.sampled_from([1.0, -1.0, 9.80665, 1e-3, 0.5]),
    offset=st.floats(-1e3, 1e3),
)
def test_property_any_table_round_trips(tmp_path, n, data, scale, offset):
    """Any finite table with distinct stamps comes back value for value, stamp for stamp."""
    ns = data.draw(
        st.lists(st.integers(0, 10**12), min_size=n, max_size=n, unique=True).map(sorted)
    )
    vals = data.draw(
        st.lists(st.floats(-1e6, 1e6, allow_nan=False, width=64), min_size=n, max_size=n)
    )
    stamp = START_S * 10**9 + np.array(ns, np.int64)
    sub = Path(tempfile.mkdtemp(dir=tmp_path))  # one folder per example
    # repr() round-trips float64 exactly through the text file.
    lines = ["s,ns,v"] + [
        f"{a // 10**9},{a % 10**9},{v!r}" for a, v in zip(stamp, vals, strict=True)
    ]
    (sub / "f.csv").write_text("\n".join(lines) + "\n")
    spec = {
        "files": {
            "f": {
                "path": "f.csv",
                "time": {"sec": "s", "nsec": "ns"},
                "signals": {"truth_x": {"column": "v", "scale": scale, "offset": offset}},
            }
        }
    }
    # Stamps are drawn anywhere in 1000 s: a jump threshold beyond that keeps every row
    # (the default would cut off a lone stamp far from the others as an outlier).
    import_csv_log(spec, TOPIC_MAP, sub / "o.mcap", data_dir=sub, policy={"max_jump_s": 2000.0})
    got = read_signals(sub / "o.mcap", TOPIC_MAP)["truth_x"]
    np.testing.assert_array_equal(got["stamp_ns"], stamp)
    ref = np.array(vals) * scale + offset
    # write divides by the map's scale (1 here) only: exact up to the one rounding of
    # value * scale + offset, done identically by both sides.
    np.testing.assert_array_equal(got["value"].to_numpy(), ref)


def test_resample_puts_every_topic_on_one_uniform_grid(tmp_path):
    cols = imu_csv(tmp_path / "imu.csv", n=300, seed=3)
    spec = {"files": {"imu": IMU_FILE}, "resample": {"dt": 0.025}}
    res = import_csv_log(spec, TOPIC_MAP, tmp_path / "r.mcap", data_dir=tmp_path)
    got = read_signals(tmp_path / "r.mcap", TOPIC_MAP)
    st = cols["s"] * 10**9 + cols["ns"]
    t_raw = (st - st[0]) / 1e9
    for name in ("accel_x", "compass"):
        t = got[name]["t"].to_numpy()
        np.testing.assert_allclose(np.diff(t), 0.025, atol=1e-9)  # uniform, to the ns
        assert t[0] == 0.0 and t[-1] <= t_raw[-1]
    # Linear interpolation of the raw samples (reference: numpy.interp on the raw data).
    ref = np.interp(got["accel_x"]["t"], t_raw, -9.80665 * cols["ay"])
    np.testing.assert_allclose(got["accel_x"]["value"], ref, rtol=1e-9, atol=1e-12)
    # Headings are interpolated unwrapped (the short way), then wrapped.
    heading = np.unwrap(-np.radians(cols["phi_y"]))
    d = np.angle(
        np.exp(1j * (got["compass"]["value"] - np.interp(got["compass"]["t"], t_raw, heading)))
    )
    assert np.abs(d).max() < 1e-9
    assert res.repairs["unfilled_grid_points"] == 0


@CSV_SETTINGS
@given(
    body=st.one_of(
        st.binary(max_size=300),
        st.lists(
            st.lists(
                st.one_of(
                    st.integers(-(10**12), 10**19).map(str),
                    st.floats(allow_nan=True, allow_infinity=True).map(repr),
                    st.sampled_from(["", "nan", "inf", "1e400", "3.2A", "x", '"', ",", "-"]),
                ),
                min_size=1,
                max_size=5,
            ),
            max_size=12,
        ).map(lambda rows: "s,ns,v\n" + "\n".join(",".join(r) for r in rows)),
    )
)
@example(body="s,ns,v\n")  # header only: found by this test (an IndexError, now an error)
@example(body=b"")
def test_property_any_file_imports_or_raises_a_log_error(tmp_path, body):
    """Arbitrary bytes or broken tables: either a bag or a LogError (never anything else)."""
    from carfuse.logs import LogError

    sub = Path(tempfile.mkdtemp(dir=tmp_path))
    data = body if isinstance(body, bytes) else body.encode()
    (sub / "f.csv").write_bytes(data)
    spec = {
        "files": {
            "f": {
                "path": "f.csv",
                "time": {"sec": "s", "nsec": "ns"},
                "signals": {"truth_x": {"column": "v"}},
            }
        }
    }
    try:
        import_csv_log(spec, TOPIC_MAP, sub / "o.mcap", data_dir=sub)
    except LogError:
        assert not (sub / "o.mcap").exists()
    else:
        assert len(read_signals(sub / "o.mcap", TOPIC_MAP)["truth_x"]) >= 1
