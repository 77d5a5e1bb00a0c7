"""Tests of carfuse.logs: ROS 2 MCAP writing/reading through the topic map."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import Writer as Ros2Writer

from carfuse.logs import (
    FieldNotFoundError,
    LogError,
    LogFormatError,
    MessageTypeError,
    SignalError,
    TopicMapError,
    TopicNotFoundError,
    bag_topics,
    default_topic_map,
    mcap_io,
    msgdef_text,
    parse_topic_map,
    read_metadata,
    read_signal_table,
    read_signals,
    write_bag,
)

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
HUSKY = DATA / "husky-ros2-mcap" / "test1.mcap"
START_NS = 1_700_000_000_123_456_789
HEADINGS = ("compass", "truth_theta")


def make_signals(n: int = 60, seed: int = 0, dt: float = 0.05) -> dict[str, pd.DataFrame]:
    """Random values for every default signal, all sampled on one time grid."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    out = {}
    for name in default_topic_map():
        v = rng.uniform(-np.pi, np.pi, n) if name in HEADINGS else rng.normal(0.0, 3.0, n)
        out[name] = pd.DataFrame({"t": t, "value": v})
    return out


def decode_plain(path: Path) -> dict[str, list]:
    """Decode a bag with plain mcap + mcap_ros2 (no carfuse): topic -> [(schema, msg)]."""
    out: dict[str, list] = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for schema, channel, message, msg in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append((schema.name, message, msg))
    return out


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> tuple[Path, dict[str, pd.DataFrame]]:
    signals = make_signals()
    path = tmp_path_factory.mktemp("bag") / "sim.mcap"
    write_bag(
        path,
        signals,
        default_topic_map(),
        start_time_ns=START_NS,
        metadata={"carfuse.provenance": {"stage": "test", "seed": "0"}},
    )
    return path, signals


# ----------------------------------------------------------------------------- round trip


def test_round_trip_every_default_signal(bag):
    path, signals = bag
    got = read_signals(path, default_topic_map())
    assert set(got) == set(default_topic_map())
    for name, sig in signals.items():
        df = got[name]
        assert list(df.columns) == ["t", "value", "stamp_ns"], name
        assert df["value"].dtype == np.float64 and df["stamp_ns"].dtype == np.int64
        # t goes through round(t * 1e9) ns stamps: quantisation <= 0.5 ns plus float64
        # rounding of ~1e-16 * 3 s, so 1e-9 s bounds it.
        np.testing.assert_allclose(df["t"], sig["t"], rtol=0, atol=1e-9, err_msg=name)
        np.testing.assert_array_equal(
            df["stamp_ns"], START_NS + np.rint(sig["t"] * 1e9).astype(np.int64)
        )
        if name in HEADINGS:
            # yaw -> (0, 0, sin(θ/2), cos(θ/2)) -> atan2(sin θ, cos θ): a few ulp of π.
            err = np.angle(np.exp(1j * (df["value"].to_numpy() - sig["value"].to_numpy())))
            assert np.max(np.abs(err)) < 1e-15, name
        else:
            # Scale 1 and offset 0: the float64 goes through CDR unchanged, bit for bit.
            np.testing.assert_array_equal(df["value"], sig["value"], err_msg=name)
        assert df.attrs["topic"] == default_topic_map()[name]["topic"]
        assert df.attrs["t0_ns"] == START_NS


def test_scale_offset_and_embedded_map(tmp_path):
    tm = {"v": {"topic": "/m", "type": "carfuse_msgs/msg/MotorState", "field": "voltage"}}
    tm["v"].update(scale=0.5, offset=2.0)
    sig = {"v": pd.DataFrame({"t": [0.0, 0.1, 0.2], "value": [1.0, -3.0, 7.5]})}
    path = write_bag(tmp_path / "s.mcap", sig, tm, start_time_ns=10**18)
    raw = [m.voltage for _, _, m in decode_plain(path)["/m"]]
    # Writer stores (value - offset) / scale; these are exact in binary.
    assert raw == [-2.0, -10.0, 11.0]
    for got in (read_signals(path, tm)["v"], read_signals(path, None)["v"]):  # None: embedded
        np.testing.assert_array_equal(got["value"], [1.0, -3.0, 7.5])


def test_plain_mcap_decodes_with_standard_schema_names(bag):
    path, signals = bag
    plain = decode_plain(path)
    want = {
        "/imu/data_raw": "sensor_msgs/msg/Imu",
        "/compass/heading": "sensor_msgs/msg/Imu",
        "/wheel/tachometer": "sensor_msgs/msg/JointState",
        "/steering/potentiometer": "sensor_msgs/msg/JointState",
        "/motor/drive": "carfuse_msgs/msg/MotorState",
        "/motor/steer": "carfuse_msgs/msg/MotorState",
        "/ground_truth/odom": "nav_msgs/msg/Odometry",
        "/ground_truth/joint_states": "sensor_msgs/msg/JointState",
        "/ground_truth/accel": "sensor_msgs/msg/Imu",
        "/ground_truth/motor": "carfuse_msgs/msg/MotorState",
    }
    assert {t: msgs[0][0] for t, msgs in plain.items()} == want
    n = len(signals["accel_x"])
    assert all(len(m) == n for m in plain.values())
    imu = [m for _, _, m in plain["/imu/data_raw"]]
    np.testing.assert_array_equal([m.linear_acceleration.x for m in imu], signals["accel_x"].value)
    first = imu[0]
    assert first.header.frame_id == "imu_link"
    assert first.header.stamp.sec * 10**9 + first.header.stamp.nanosec == START_NS
    # Log time, publish time and header stamp agree.
    _, rec, _ = plain["/imu/data_raw"][1]
    assert rec.log_time == rec.publish_time == START_NS + round(0.05e9)
    gt = [m for _, _, m in plain["/ground_truth/joint_states"]][3]
    assert list(gt.name) == ["front_left_wheel", "steering"]
    assert len(gt.position) == len(gt.velocity) == len(gt.effort) == 2
    assert gt.effort[1] == signals["truth_tau_s"].value[3]
    tach = [m for _, _, m in plain["/wheel/tachometer"]][0]
    assert list(tach.name) == ["front_left_wheel"]
    assert list(tach.position) == [0.0] and list(tach.effort) == [0.0]  # zeros where not given
    assert tach.velocity[0] == signals["tachometer"].value[0]
    odom = [m for _, _, m in plain["/ground_truth/odom"]][0]
    assert (odom.header.frame_id, odom.child_frame_id) == ("odom", "base_link")
    q = odom.pose.pose.orientation
    assert math.isclose(q.x**2 + q.y**2 + q.z**2 + q.w**2, 1.0, abs_tol=1e-15)
    assert odom.twist.twist.angular.z == signals["truth_yaw_rate"].value[0]
    motor = [m for _, _, m in plain["/motor/steer"]][0]
    assert motor.voltage == signals["steer_voltage"].value[0]
    assert math.isnan(motor.velocity)  # no shaft speed on /motor/steer: NaN (MotorState.msg)
    truth = [m for _, _, m in plain["/ground_truth/motor"]][0]
    assert truth.velocity == signals["truth_motor_speed"].value[0]
    assert truth.current == signals["truth_motor_current"].value[0]
    assert math.isnan(truth.voltage)  # not written: NaN, not a 0 V reading


def test_rep145_covariances(bag):
    path, _ = bag
    plain = decode_plain(path)
    accel = plain["/imu/data_raw"][0][2]
    assert accel.orientation_covariance[0] == -1.0
    assert accel.angular_velocity_covariance[0] == -1.0
    assert accel.linear_acceleration_covariance[0] == 0.0
    compass = plain["/compass/heading"][0][2]
    assert compass.linear_acceleration_covariance[0] == -1.0
    assert compass.angular_velocity_covariance[0] == -1.0
    assert compass.orientation_covariance[0] == 0.0


def test_motor_state_schema_is_embedded_with_header(bag):
    path, _ = bag
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    text = next(s for s in summary.schemas.values() if s.name.endswith("MotorState")).data.decode()
    assert "float64 voltage" in text and "MSG: std_msgs/Header" in text
    assert (
        "MSG: builtin_interfaces/Time" in text
        and text.encode() == msgdef_text("carfuse_msgs/msg/MotorState").encode()
    )
    shipped = Path(__file__).resolve().parents[1] / "src" / "carfuse" / "msg" / "MotorState.msg"
    assert text.startswith(shipped.read_text().rstrip("\n"))


def test_metadata_and_topics(bag):
    path, signals = bag
    meta = read_metadata(path)
    assert meta["carfuse.provenance"] == {"stage": "test", "seed": "0"}
    assert meta["carfuse.log"]["start_time_ns"] == str(START_NS)
    topics = bag_topics(path)
    assert topics["/ground_truth/odom"] == ("nav_msgs/msg/Odometry", len(signals["truth_x"]))
    assert len(topics) == 10


def test_signal_table_merges_one_topic(bag):
    path, signals = bag
    names = ["truth_x", "truth_y", "truth_theta"]
    table = read_signal_table(path, default_topic_map(), names)
    assert list(table.columns) == ["t", "stamp_ns", *names]
    np.testing.assert_array_equal(table["truth_x"], signals["truth_x"].value)
    with pytest.raises(TopicMapError, match="span topics"):
        read_signal_table(path, default_topic_map(), ["truth_x", "accel_x"])


def test_stamp_log_and_clock_offset(tmp_path):
    tm = {
        "a": {
            "topic": "/a",
            "type": "sensor_msgs/msg/Imu",
            "field": "linear_acceleration.x",
            "clock_offset_s": 0.25,
        }
    }
    t = np.array([0.0, 0.5, 1.0])
    path = write_bag(
        tmp_path / "c.mcap", {"a": pd.DataFrame({"t": t, "value": t})}, tm, start_time_ns=10**18
    )
    msgs = decode_plain(path)["/a"]
    # Stored stamps are sensor-clock stamps: t - clock_offset.
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, _, m in msgs]
    assert stamps == [10**18 - 250_000_000, 10**18 + 250_000_000, 10**18 + 750_000_000]
    for mode in (None, "log"):
        got = read_signals(path, tm, stamp=mode)["a"]
        np.testing.assert_allclose(got["t"], t, atol=1e-9)  # offset added back, ns rounding
    no_offset = {"a": {**tm["a"], "clock_offset_s": 0.0}}
    got = read_signals(path, no_offset)["a"]
    np.testing.assert_allclose(got["t"], t - 0.25, atol=1e-9)


def test_reader_sorts_by_stamp_and_keeps_duplicates(tmp_path):
    path = tmp_path / "odd.mcap"
    text = msgdef_text("sensor_msgs/msg/Imu")
    stamps = [5_000_000_000, 3_000_000_000, 3_000_000_000, 4_000_000_000]
    with open(path, "wb") as fh:
        w = Ros2Writer(fh)
        schema = w.register_msgdef("sensor_msgs/msg/Imu", text)
        for i, ns in enumerate(stamps):
            msg = {
                "header": {"stamp": {"sec": ns // 10**9, "nanosec": 0}, "frame_id": "i"},
                "linear_acceleration": {"x": float(i), "y": math.nan, "z": 0.0},
            }
            w.write_message("/imu", schema, msg, log_time=10**10 + i, publish_time=10**10 + i)
        w.finish()
    tm = {
        "ax": {"topic": "/imu", "type": "sensor_msgs/Imu", "field": "linear_acceleration.x"},
        "ay": {"topic": "/imu", "type": "sensor_msgs/msg/Imu", "field": "linear_acceleration.y"},
    }
    got = read_signals(path, tm)
    # t0 = first log time (no carfuse.log record); header stamps are earlier, so t < 0.
    np.testing.assert_array_equal(got["ax"]["stamp_ns"], sorted(stamps))
    np.testing.assert_array_equal(got["ax"]["value"], [1.0, 2.0, 3.0, 0.0])  # stable sort
    assert np.all(np.isnan(got["ay"]["value"]))
    np.testing.assert_allclose(got["ax"]["t"], (np.array(sorted(stamps)) - 10**10) / 1e9)
    got_log = read_signals(path, tm, stamp="log")["ax"]
    np.testing.assert_array_equal(got_log["value"], [0.0, 1.0, 2.0, 3.0])


def test_joint_selection_with_varying_layouts_matches_reference(tmp_path):
    """Messages with different joint sets/orders: fast path + fallback agree with mcap_ros2."""
    path = tmp_path / "js.mcap"
    rng = np.random.default_rng(3)
    joints = ["steering", "front_left_wheel", "rear_right_wheel"]
    want_vel, want_t = [], []
    with open(path, "wb") as fh:
        w = Ros2Writer(fh, chunk_size=512)
        schema = w.register_msgdef(
            "sensor_msgs/msg/JointState", msgdef_text("sensor_msgs/msg/JointState")
        )
        for i in range(200):
            names = list(rng.permutation(joints)[: rng.integers(0, 4)])
            vel = rng.normal(size=len(names)).tolist()
            if rng.random() < 0.2:
                vel = []  # a driver publishing positions only
            ns = 10**9 + i * 10**7
            frame = "f" * int(rng.integers(0, 3))
            msg = {
                "header": {"stamp": {"sec": 1, "nanosec": i * 10**7}, "frame_id": frame},
                "name": names,
                "position": [0.0] * len(names),
                "velocity": vel,
                "effort": [],
            }
            w.write_message("/js", schema, msg, log_time=ns, publish_time=ns)
            if "front_left_wheel" in names and vel:
                want_vel.append(vel[names.index("front_left_wheel")])
                want_t.append(i * 0.01)
        w.finish()
    tm = {
        "w": {
            "topic": "/js",
            "type": "sensor_msgs/msg/JointState",
            "field": "velocity[name=front_left_wheel]",
        }
    }
    got = read_signals(path, tm, ["w"])["w"]
    np.testing.assert_array_equal(got["value"], want_vel)
    np.testing.assert_allclose(got["t"], want_t, atol=1e-9)
    absent = {"w": {**tm["w"], "field": "velocity[name=nope]"}}
    with pytest.raises(FieldNotFoundError, match="velocity\\[name=nope\\]"):
        read_signals(path, absent, ["w"])


# ----------------------------------------------------------------------------- determinism


def test_identical_inputs_give_identical_bytes(tmp_path):
    sig = make_signals(n=40, seed=7)
    meta = {"carfuse.provenance": {"k": "v"}}
    a = write_bag(
        tmp_path / "a.mcap", sig, default_topic_map(), start_time_ns=START_NS, metadata=meta
    )
    b = write_bag(
        tmp_path / "b.mcap",
        make_signals(n=40, seed=7),
        default_topic_map(),
        start_time_ns=START_NS,
        metadata=dict(meta),
    )
    assert a.read_bytes() == b.read_bytes()
    c = write_bag(
        tmp_path / "c.mcap",
        make_signals(n=40, seed=8),
        default_topic_map(),
        start_time_ns=START_NS,
        metadata=meta,
    )
    assert a.read_bytes() != c.read_bytes()  # the check can fail


def test_messages_in_time_order_across_topics(tmp_path):
    tm = default_topic_map()
    sig = {
        "accel_x": pd.DataFrame({"t": np.arange(10) * 0.01, "value": np.zeros(10)}),
        "compass": pd.DataFrame({"t": np.arange(4) * 0.03 + 0.005, "value": np.zeros(4)}),
    }
    path = write_bag(tmp_path / "o.mcap", sig, tm, start_time_ns=START_NS)
    with open(path, "rb") as fh:
        times = [m.log_time for _, _, m in make_reader(fh).iter_messages(log_time_order=False)]
    assert times == sorted(times) and len(times) == 14


# ----------------------------------------------------------------------------- atomicity


def test_failed_write_leaves_previous_file_and_no_temp(tmp_path, monkeypatch):
    path = tmp_path / "keep.mcap"
    write_bag(path, make_signals(n=20), default_topic_map(), start_time_ns=START_NS)
    before = path.read_bytes()
    calls = {"n": 0}
    real = mcap_io.McapWriter.add_message

    def flaky(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 50:
            raise OSError("disk full (injected)")
        return real(self, *args, **kwargs)

    monkeypatch.setattr(mcap_io.McapWriter, "add_message", flaky)
    with pytest.raises(OSError, match="injected"):
        write_bag(path, make_signals(n=20, seed=1), default_topic_map(), start_time_ns=START_NS)
    assert calls["n"] == 50  # it failed mid-write, not before
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.mcap"]


def test_bad_signals_raise_before_any_file(tmp_path):
    tm = default_topic_map()
    good = pd.DataFrame({"t": [0.0, 1.0], "value": [1.0, 2.0]})
    cases = [
        ({"nope": good}, "not in the topic map"),
        ({"accel_x": good, "accel_y": good.iloc[:1]}, "different time vectors"),
        ({"accel_x": pd.DataFrame({"t": [0.0, np.nan], "value": [1.0, 2.0]})}, "finite"),
        ({"accel_x": pd.DataFrame({"time": [0.0]})}, "missing column 't'"),
    ]
    for signals, msg in cases:
        with pytest.raises(SignalError, match=msg):
            write_bag(tmp_path / "x.mcap", signals, tm, start_time_ns=START_NS)
    with pytest.raises(SignalError, match="builtin_interfaces/Time"):
        write_bag(tmp_path / "x.mcap", {"accel_x": good}, tm, start_time_ns=-(10**10))
    with pytest.raises(LogError, match="reserved"):
        write_bag(
            tmp_path / "x.mcap",
            {"accel_x": good},
            tm,
            start_time_ns=0,
            metadata={"carfuse.log": {}},
        )
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------- errors


def test_unknown_topic_lists_bag_topics(bag):
    path, _ = bag
    tm = {"x": {"topic": "/nope", "type": "sensor_msgs/msg/Imu", "field": "angular_velocity.z"}}
    with pytest.raises(TopicNotFoundError) as info:
        read_signals(path, tm, ["x"])
    msg = str(info.value)
    assert "/nope" in msg and str(path) in msg
    for topic in bag_topics(path):
        assert topic in msg
    assert read_signals(path, tm) == {}  # names=None skips absent topics


def test_wrong_type_names_both(bag):
    path, _ = bag
    tm = {"x": {"topic": "/imu/data_raw", "type": "nav_msgs/msg/Odometry", "field": "pose"}}
    with pytest.raises(MessageTypeError, match="nav_msgs/msg/Odometry.*sensor_msgs/msg/Imu"):
        read_signals(path, tm, ["x"])


def test_missing_field_names_type_and_path(bag):
    path, _ = bag
    for field in ("linear_acceleration.q", "linear_acceleration[0]", "covariance", "name[name=a]"):
        tm = {"x": {"topic": "/imu/data_raw", "type": "sensor_msgs/msg/Imu", "field": field}}
        with pytest.raises(FieldNotFoundError) as info:
            read_signals(path, tm, ["x"])
        assert "sensor_msgs/msg/Imu" in str(info.value) and field in str(info.value)
    tm = {"x": {"topic": "/imu/data_raw", "type": "sensor_msgs/msg/Imu", "field": "orientation"}}
    with pytest.raises(TopicMapError, match="transform: yaw"):
        read_signals(path, tm, ["x"])


@pytest.mark.parametrize(
    ("entry", "match"),
    [
        ({"topic": "/a", "type": "sensor_msgs/msg/Imu"}, "missing required key 'field'"),
        ({"topic": "/a", "type": "sensor_msgs/msg/Imu", "field": "x", "scal": 2}, "unknown key"),
        ({"topic": "a", "type": "sensor_msgs/msg/Imu", "field": "x"}, "topic"),
        ({"topic": "/a", "type": "Imu", "field": "x"}, "type"),
        ({"topic": "/a", "type": "sensor_msgs/msg/Imu", "field": "a..b"}, "bad segment"),
        ({"topic": "/a", "type": "sensor_msgs/msg/Imu", "field": "a[-1]"}, "bad selector"),
        ({"topic": "/a", "type": "sensor_msgs/msg/Imu", "field": "x", "scale": 0}, "non-zero"),
        ({"topic": "/a", "type": "sensor_msgs/msg/Imu", "field": "x", "scale": "2"}, "number"),
        ({"topic": "/a", "type": "sensor_msgs/msg/Imu", "field": "x", "stamp": "rx"}, "stamp"),
        ({"topic": "/a", "type": "sensor_msgs/msg/Imu", "field": "x", "transform": "r"}, "yaw"),
    ],
)
def test_topic_map_errors_name_signal_and_key(entry, match):
    with pytest.raises(TopicMapError, match=match) as info:
        parse_topic_map({"sig": entry})
    assert "sig" in str(info.value)


def test_topic_properties_must_agree():
    tm = default_topic_map()
    tm["accel_y"] = {**tm["accel_y"], "stamp": "log"}
    with pytest.raises(TopicMapError, match="accel_y.stamp.*accel_x"):
        parse_topic_map(tm)


def test_parse_field_paths():
    spec = parse_topic_map(
        {"s": {"topic": "/j", "type": "sensor_msgs/JointState", "field": "effort[name=a.b]"}}
    )["s"]
    assert spec.type == "sensor_msgs/msg/JointState"
    assert [(s.kind, s.name or s.key, s.value) for s in spec.path] == [
        ("attr", "effort", ""),
        ("select", "name", "a.b"),
    ]


def _cut_copy(src: Path, dst: Path, n: int) -> Path:
    dst.write_bytes(src.read_bytes()[:n])
    return dst


def test_truncated_random_and_corrupt_files_raise_log_format_error(bag, tmp_path):
    path, _ = bag
    data = path.read_bytes()
    rng = np.random.default_rng(11)
    victims = [
        _cut_copy(path, tmp_path / f"cut{n}.mcap", n)
        for n in (0, 8, 100, len(data) // 2, len(data) - 1)
    ]
    rnd = tmp_path / "random.mcap"
    rnd.write_bytes(rng.integers(0, 256, 5000, dtype=np.uint8).tobytes())
    victims.append(rnd)
    framed = tmp_path / "framed.mcap"  # random bytes between valid magics
    framed.write_bytes(data[:8] + rng.integers(0, 256, 5000, dtype=np.uint8).tobytes() + data[:8])
    victims.append(framed)
    flipped = bytearray(data)
    flipped[len(data) // 3 : len(data) // 3 + 16] = b"\xff" * 16  # inside a zstd chunk
    (tmp_path / "flipped.mcap").write_bytes(bytes(flipped))
    victims.append(tmp_path / "flipped.mcap")
    victims.append(tmp_path / "missing.mcap")
    for victim in victims:
        with pytest.raises(LogFormatError) as info:
            read_signals(victim, default_topic_map())
        assert str(victim) in str(info.value)
        if victim.name != "flipped.mcap":  # the summary of the flipped file is intact
            with pytest.raises(LogFormatError):
                bag_topics(victim)


# ----------------------------------------------------------------------------- real data


@pytest.mark.realdata
def test_husky_bag_through_topic_map():
    if not HUSKY.exists():
        pytest.skip(f"{HUSKY} absent")
    tm = {
        "imu_yaw": {
            "topic": "/imu/data",
            "type": "sensor_msgs/msg/Imu",
            "field": "orientation",
            "transform": "yaw",
        },
        "imu_wz": {
            "topic": "/imu/data",
            "type": "sensor_msgs/msg/Imu",
            "field": "angular_velocity.z",
        },
        "odom_vx": {
            "topic": "/husky_velocity_controller/odom",
            "type": "nav_msgs/msg/Odometry",
            "field": "twist.twist.linear.x",
        },
        "fix_cov": {
            "topic": "/fix",
            "type": "sensor_msgs/msg/NavSatFix",
            "field": "position_covariance[8]",
        },
    }
    got = read_signals(HUSKY, tm)
    assert len(got["imu_yaw"]) == len(got["imu_wz"]) == 11865
    assert len(got["odom_vx"]) == 3952 and len(got["fix_cov"]) == 989
    assert bag_topics(HUSKY)["/imu/data"] == ("sensor_msgs/msg/Imu", 11865)
    # Reference: plain mcap_ros2 decoding of the same bag, field by field.
    plain = decode_plain(HUSKY)
    ref_yaw, ref_st = [], []
    for _, _, m in plain["/imu/data"]:
        q = m.orientation
        ref_yaw.append(math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y**2 + q.z**2)))
        ref_st.append(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)
    order = np.argsort(ref_st, kind="stable")
    # Same formula on the same float64s: equal up to numpy vs math rounding (1 ulp of π).
    np.testing.assert_allclose(got["imu_yaw"]["value"], np.array(ref_yaw)[order], atol=1e-15)
    np.testing.assert_array_equal(got["imu_yaw"]["stamp_ns"], np.array(ref_st)[order])
    ref_vx = [m.twist.twist.linear.x for _, _, m in plain["/husky_velocity_controller/odom"]]
    assert sorted(got["odom_vx"]["value"].tolist()) == sorted(ref_vx)
    assert got["imu_yaw"].attrs["t0_ns"] == 1432235498025043042  # first message's log time


@pytest.mark.realdata
def test_husky_truncated_copy(tmp_path):
    if not HUSKY.exists():
        pytest.skip(f"{HUSKY} absent")
    cut = _cut_copy(HUSKY, tmp_path / "husky_cut.mcap", HUSKY.stat().st_size * 2 // 3)
    with pytest.raises(LogFormatError, match="husky_cut.mcap"):
        read_signals(
            cut,
            {
                "a": {
                    "topic": "/imu/data",
                    "type": "sensor_msgs/msg/Imu",
                    "field": "angular_velocity.z",
                }
            },
        )
    whole = tmp_path / "husky.mcap"
    shutil.copyfile(HUSKY, whole)
    assert bag_topics(whole)["/fix"] == ("sensor_msgs/msg/NavSatFix", 989)


WRITER_VARIANTS = [
    {"use_chunking": False},
    {"index_types": "NONE"},
    {"index_types": "CHUNK"},  # chunk index but no message index: linear chunk scan
    {"compression": "LZ4"},
    {"compression": "NONE", "use_statistics": False},
    {"use_summary_offsets": False, "repeat_channels": False, "repeat_schemas": False},
]


@pytest.mark.parametrize("variant", WRITER_VARIANTS, ids=lambda v: ",".join(map(str, v.items())))
def test_reader_handles_mcap_writer_variants(tmp_path, variant):
    """Bags without summary/indexes/compression take the slower paths but read the same."""
    from mcap.writer import CompressionType, IndexType
    from mcap.writer import Writer as McapWriter
    from mcap_ros2._dynamic import serialize_dynamic

    kw = dict(variant)
    if "index_types" in kw:
        kw["index_types"] = IndexType[kw["index_types"]]
    if "compression" in kw:
        kw["compression"] = CompressionType[kw["compression"]]
    imu = "sensor_msgs/msg/Imu"
    encode = serialize_dynamic(imu, msgdef_text(imu))[imu]
    path = tmp_path / "v.mcap"
    with open(path, "wb") as fh:
        w = McapWriter(fh, chunk_size=300, **kw)
        w.start(profile="ros2")
        cid = w.register_channel(
            "/imu", "cdr", w.register_schema(imu, "ros2msg", msgdef_text(imu).encode())
        )
        for i in range(25):
            msg = {
                "header": {"stamp": {"sec": 1, "nanosec": i}, "frame_id": "x" * (i % 3)},
                "linear_acceleration": {"x": float(i), "y": 0.0, "z": 0.0},
            }
            w.add_message(cid, log_time=10**9 + i, publish_time=10**9 + i, data=encode(msg))
        w.finish()
    tm = {"ax": {"topic": "/imu", "type": imu, "field": "linear_acceleration.x"}}
    got = read_signals(path, tm, ["ax"])["ax"]
    np.testing.assert_array_equal(got["value"], np.arange(25.0))
    np.testing.assert_array_equal(got["stamp_ns"], 10**9 + np.arange(25))
    assert bag_topics(path) == {"/imu": (imu, 25)}


def test_empty_signals_write_and_read(tmp_path):
    empty = pd.DataFrame({"t": np.zeros(0), "value": np.zeros(0)})
    path = write_bag(
        tmp_path / "e.mcap", {"accel_x": empty}, default_topic_map(), start_time_ns=START_NS
    )
    got = read_signals(path, default_topic_map(), ["accel_x"])["accel_x"]
    assert len(got) == 0 and list(got.columns) == ["t", "value", "stamp_ns"]
    assert bag_topics(path) == {"/imu/data_raw": ("sensor_msgs/msg/Imu", 0)}


def test_default_map_covers_the_contract_signals():
    """Every name of the Signals table in docs/contracts.md has a default topic."""
    import re

    contracts = Path(__file__).resolve().parents[1] / "docs" / "contracts.md"
    text = contracts.read_text().split("## Signals", 1)[1].split("\n## ", 1)[0]
    names, optional = set(), set()
    for line in text.splitlines():
        if line.startswith("| `"):
            found = re.findall(r"`([a-z0-9_]+)`", line.split("|")[1])
            # the optional roles of the assembled fusion model have no default topic
            (optional if "(optional" in line.split("|")[3] else names).update(found)
    assert len(names) == 25 and len(optional) == 6
    assert names == set(default_topic_map())
    parse_topic_map(default_topic_map())  # valid, and per-topic properties agree
