"""Property tests of the MCAP reader: arbitrary bytes and odd-but-valid bags.

Properties: the reader never hangs (each call is bounded by an alarm) and never raises
anything but a :class:`carfuse.logs.LogError`; on valid bags it agrees with a plain
``mcap_ros2`` decode, message for message.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import signal
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import Writer as Ros2Writer

from carfuse.logs import (
    LogError,
    bag_topics,
    default_topic_map,
    msgdef_text,
    read_metadata,
    read_signals,
    write_bag,
)

#: Wall-clock bound per reader call (s); a correct read of these small inputs takes ms,
#: so hitting it means a hang, not a slow machine.
BOUND_S = 20
#: ``CARFUSE_FUZZ_EXAMPLES=5000`` runs a long, randomised session (default: 150, derandomized).
_LONG = os.environ.get("CARFUSE_FUZZ_EXAMPLES")
FUZZ = settings(
    max_examples=int(_LONG) if _LONG else 150,
    deadline=None,  # the alarm below is the hard bound; a deadline would flake on 2 busy cores
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    derandomize=not _LONG,  # the default suite is deterministic
)
IMU_MAP = {
    "ax": {"topic": "/imu", "type": "sensor_msgs/msg/Imu", "field": "linear_acceleration.x"},
    "yaw": {
        "topic": "/imu",
        "type": "sensor_msgs/msg/Imu",
        "field": "orientation",
        "transform": "yaw",
    },
    "w": {
        "topic": "/js",
        "type": "sensor_msgs/msg/JointState",
        "field": "velocity[name=front_left_wheel]",
    },
}


@contextlib.contextmanager
def bounded(seconds: int = BOUND_S):
    def _timeout(signum, frame):
        raise TimeoutError(f"reader did not return within {seconds} s")

    old = signal.signal(signal.SIGALRM, _timeout)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def read_all_ways(path: Path, topic_map) -> dict | None:
    """Run every public reader on ``path``; only LogError may escape (returned as None)."""
    try:
        with bounded():
            bag_topics(path)
            read_metadata(path)
            return read_signals(path, topic_map)
    except LogError:
        return None


_VALID = None


def valid_bag_bytes() -> bytes:
    global _VALID
    if _VALID is None:
        rng = np.random.default_rng(5)
        t = np.arange(30) * 0.1
        sig = {
            n: pd.DataFrame({"t": t, "value": rng.normal(size=t.size)})
            for n in ("accel_x", "accel_y", "tachometer", "drive_voltage", "compass")
        }
        with tempfile.TemporaryDirectory() as d:
            p = write_bag(
                Path(d) / "v.mcap",
                sig,
                default_topic_map(),
                start_time_ns=10**18,
                chunk_size=2048,
                metadata={"m": {"k": "v"}},
            )
            _VALID = p.read_bytes()
    return _VALID


@FUZZ
@given(data=st.binary(max_size=4096), frame=st.booleans())
def test_random_bytes_raise_only_log_errors(tmp_path, data, frame):
    path = tmp_path / "r.mcap"
    magic = b"\x89MCAP0\r\n"
    path.write_bytes(magic + data + magic if frame else data)
    read_all_ways(path, default_topic_map())


@FUZZ
@given(
    edits=st.lists(
        st.tuples(st.floats(0, 1, exclude_max=True), st.integers(0, 255)), min_size=1, max_size=8
    ),
    cut=st.one_of(st.none(), st.floats(0, 1)),
)
@example(edits=[(0.7429431482821851, 48)], cut=None)  # once broke the Header in the schema
def test_mutated_valid_bag_raises_only_log_errors(tmp_path, edits, cut):
    data = bytearray(valid_bag_bytes())
    for where, byte in edits:
        data[int(where * len(data))] = byte
    if cut is not None:
        data = data[: int(cut * len(data))]
    path = tmp_path / "m.mcap"
    path.write_bytes(bytes(data))
    read_all_ways(path, default_topic_map())


odd_float = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.sampled_from([0.0, -0.0, math.nan, 1e308, -1e-308]),
)
imu_msg = st.fixed_dictionaries(
    {
        "sec": st.integers(-(2**31), 2**31 - 1),
        "nanosec": st.integers(0, 2**32 - 1),  # >= 1e9 is odd but encodable
        "frame": st.text(alphabet="abc_/é", max_size=6),
        "ax": odd_float,
        "q": st.tuples(odd_float, odd_float, odd_float, odd_float),
        "log": st.integers(0, 2**40),
    }
)
js_msg = st.fixed_dictionaries(
    {
        "sec": st.integers(0, 10),
        "names": st.lists(st.sampled_from(["front_left_wheel", "steering", "x"]), max_size=4),
        "vel": odd_float,
        "has_vel": st.booleans(),
        "log": st.integers(0, 2**40),
    }
)


def _stamp_ns(sec: int, nanosec: int) -> int:
    return sec * 1_000_000_000 + nanosec


def _yaw(q) -> float:
    x, y, z, w = (np.float64(c) for c in q)
    with np.errstate(all="ignore"):
        return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


@FUZZ
@given(
    imus=st.lists(imu_msg, max_size=40),
    joints=st.lists(js_msg, max_size=30),
    dup_log=st.booleans(),
    chunk=st.sampled_from([64, 1024, 1 << 20]),
)
def test_odd_valid_bags_match_reference_decoder(tmp_path, imus, joints, dup_log, chunk):
    path = tmp_path / "odd.mcap"
    buf = io.BytesIO()
    w = Ros2Writer(buf, chunk_size=chunk)
    s_imu = w.register_msgdef("sensor_msgs/msg/Imu", msgdef_text("sensor_msgs/msg/Imu"))
    s_js = w.register_msgdef(
        "sensor_msgs/msg/JointState", msgdef_text("sensor_msgs/msg/JointState")
    )
    for m in imus:
        log = 12345 if dup_log else m["log"]
        x, y, z, qw = m["q"]
        msg = {
            "header": {"stamp": {"sec": m["sec"], "nanosec": m["nanosec"]}, "frame_id": m["frame"]},
            "orientation": {"x": x, "y": y, "z": z, "w": qw},
            "linear_acceleration": {"x": m["ax"], "y": 0.0, "z": 0.0},
        }
        w.write_message("/imu", s_imu, msg, log_time=log, publish_time=log)
    for m in joints:
        n = len(m["names"])
        msg = {
            "header": {"stamp": {"sec": m["sec"], "nanosec": 0}, "frame_id": ""},
            "name": m["names"],
            "position": [0.0] * n,
            "velocity": [m["vel"]] * n if m["has_vel"] else [],
            "effort": [],
        }
        w.write_message("/js", s_js, msg, log_time=m["log"], publish_time=m["log"])
    w.finish()
    path.write_bytes(buf.getvalue())

    got = read_all_ways(path, IMU_MAP)
    assert got is not None, "a valid bag must read"
    # Reference: plain mcap + mcap_ros2, then the documented order (stable sort by stamp).
    ref: dict[str, list[tuple[int, float]]] = {"ax": [], "yaw": [], "w": []}
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, ch, _, msg in reader.iter_decoded_messages(log_time_order=True):
            ns = _stamp_ns(msg.header.stamp.sec, msg.header.stamp.nanosec)
            if ch.topic == "/imu":
                ref["ax"].append((ns, msg.linear_acceleration.x))
                o = msg.orientation
                ref["yaw"].append((ns, _yaw((o.x, o.y, o.z, o.w))))
            elif "front_left_wheel" in msg.name and len(msg.velocity) > 0:
                i = list(msg.name).index("front_left_wheel")
                ref["w"].append((ns, msg.velocity[i]))
    for name, pairs in ref.items():
        if not pairs:
            assert name not in got or len(got[name]) == 0
            continue
        df = got[name]
        stamps = np.array([p[0] for p in pairs], dtype=np.int64)
        values = np.array([p[1] for p in pairs])

        # Same multiset of (stamp, value) pairs (messages sharing a stamp may come in any
        # order), NaN compared as NaN.  Values are the same float64s (exact), except the yaw,
        # computed by numpy's arctan2 vectorised vs per scalar (allow 1 ulp of pi).
        def canon(st_, v_):
            v_ = np.where(np.isnan(v_), 7e300, v_)  # a stand-in no input uses
            order = np.lexsort((v_, st_))
            return np.asarray(st_)[order], v_[order]

        s_ref, v_ref = canon(stamps, values)
        s_got, v_got = canon(df["stamp_ns"].to_numpy(), df["value"].to_numpy())
        np.testing.assert_array_equal(s_got, s_ref, err_msg=name)
        if name == "yaw":
            np.testing.assert_allclose(v_got, v_ref, rtol=0, atol=1e-15, err_msg=name)
        else:
            np.testing.assert_array_equal(v_got, v_ref, err_msg=name)
        assert np.all(np.diff(df["stamp_ns"].to_numpy()) >= 0)


@pytest.mark.parametrize("seconds", [1])
def test_bounded_guard_fires(seconds):
    """The alarm guard really interrupts a stuck call (so the property tests are bounded)."""
    import time

    with pytest.raises(TimeoutError), bounded(seconds):
        time.sleep(5)
