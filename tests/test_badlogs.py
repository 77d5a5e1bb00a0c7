"""The bad-log corpus: broken inputs generated in tmp_path, each with its exact behaviour.

Either a clear error naming the file, the topic or column and what was expected, or a
documented repair that is counted (``clean_signals`` returns the counts; stages put them
in their metrics as ``<stage>.repairs.<what>``):

* truncated MCAP (a bag cut in half): ``LogFormatError`` naming the file, "missing
  closing magic (truncated ...)".
* corrupt chunk (compressed bytes flipped; the chunk's CRC field wrong):
  ``LogFormatError`` naming the file and the chunk's offset ("cannot decompress",
  "CRC mismatch").
* empty bag (valid MCAP, no channel): ``{}`` when reading "every signal of the map";
  ``TopicNotFoundError`` "... the bag has: no topics" for a named signal.
* missing topic: ``TopicNotFoundError`` naming file, signal, topic, listing the bag's
  topics and types.
* wrong message type: ``MessageTypeError`` naming file, signal, topic and both types.
* NaN/inf values: repair, dropped and counted as ``nonfinite``; with
  ``nonfinite: error`` a ``TimebaseError`` naming file and signal.
* duplicated and non-monotonic stamps: the reader sorts (stable) and records the
  out-of-order count (``n_unsorted``); repair, counted as ``non_monotonic`` and
  ``duplicates`` (the first sample of a repeated stamp is kept).
* a gap of several seconds: counted as ``gaps``; ``resample_signals`` puts NaN across
  it, never a bridged value; ``gaps: error`` raises.
* a stamp jump of years: two messages stamped 1970 are dropped, counted as
  ``stamp_outliers``; half the log moved by years (a clock change) is an error.
* CSV missing column: ``CsvImportError`` naming the file, the column, the file's columns.
* CSV bad units: text in a number cell ("3.2A"), a nanoseconds column holding more than
  1e9, a scale that does not convert the declared raw unit: ``CsvImportError`` naming
  file and column and line, or the key and the expected factor.
* CSV rows with NaN, repeats, out of order: repaired, counted in
  ``import.<name>.repairs.<what>``.
* a failing import job through snakemake (missing column): the job fails, its outputs
  do not exist afterwards, no temporary file is left, and its log names the column.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from mcap.reader import make_reader
from mcap.writer import Writer as McapWriter
from mcap_ros2.writer import Writer as Ros2Writer

from carfuse.logs import (
    CsvImportError,
    LogFormatError,
    MessageTypeError,
    TimebaseError,
    TopicNotFoundError,
    clean_signals,
    import_csv_log,
    msgdef_text,
    read_signals,
    resample_signals,
    write_bag,
)
from carfuse.stages.import_logs import import_params, run_import_csv

REPO = Path(__file__).resolve().parents[1]
START = 1_700_000_000_000_000_000
IMU = {"topic": "/imu", "type": "sensor_msgs/msg/Imu", "field": "linear_acceleration.x"}
MAP = {"ax": IMU}


@pytest.fixture()
def good_bag(tmp_path) -> Path:
    t = np.arange(500) * 0.01
    path = tmp_path / "good.mcap"
    write_bag(path, {"ax": pd.DataFrame({"t": t, "value": np.sin(t)})}, MAP, start_time_ns=START)
    return path


def test_truncated_mcap(good_bag, tmp_path):
    data = good_bag.read_bytes()
    bad = tmp_path / "truncated.mcap"
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(
        LogFormatError, match=r"truncated\.mcap: .*missing closing magic \(truncated"
    ):
        read_signals(bad, MAP)


def test_corrupt_chunk(good_bag, tmp_path):
    with open(good_bag, "rb") as fh:
        ci = make_reader(fh).get_summary().chunk_indexes[0]
    data = bytearray(good_bag.read_bytes())
    flipped = bytearray(data)
    flipped[ci.chunk_start_offset + ci.chunk_length - 10] ^= 0xFF  # inside the zstd frame
    (tmp_path / "flipped.mcap").write_bytes(flipped)
    with pytest.raises(
        LogFormatError, match=rf"flipped\.mcap: .*decompress the chunk at {ci.chunk_start_offset}"
    ):
        read_signals(tmp_path / "flipped.mcap", MAP)
    # Chunk record: opcode (1) + length (8) + start/end time (8 + 8) + size (8), then CRC.
    data[ci.chunk_start_offset + 33] ^= 0x01
    (tmp_path / "crc.mcap").write_bytes(data)
    with pytest.raises(
        LogFormatError, match=rf"crc\.mcap: .*CRC mismatch in the chunk at {ci.chunk_start_offset}"
    ):
        read_signals(tmp_path / "crc.mcap", MAP)


def test_empty_bag(tmp_path):
    path = tmp_path / "empty.mcap"
    with open(path, "wb") as fh:
        w = McapWriter(fh)
        w.start(profile="ros2", library="test")
        w.finish()
    assert read_signals(path, MAP) == {}
    with pytest.raises(
        TopicNotFoundError, match=r"empty\.mcap: signal 'ax' needs topic /imu.*no topics"
    ):
        read_signals(path, MAP, ["ax"])


def test_missing_topic(good_bag):
    tm = {
        "ax": IMU,
        "w": {"topic": "/wheel", "type": "sensor_msgs/msg/JointState", "field": "velocity[0]"},
    }
    with pytest.raises(
        TopicNotFoundError,
        match=r"good\.mcap: signal 'w' needs topic /wheel.*"
        r"the bag has: \{'/imu': 'sensor_msgs/msg/Imu'\}",
    ):
        read_signals(good_bag, tm, ["ax", "w"])
    assert set(read_signals(good_bag, tm)) == {"ax"}  # every signal whose topic is there


def test_wrong_message_type(good_bag):
    tm = {"ax": {"topic": "/imu", "type": "nav_msgs/msg/Odometry", "field": "twist.twist.linear.x"}}
    with pytest.raises(
        MessageTypeError,
        match=r"good\.mcap: signal 'ax' expects nav_msgs/msg/Odometry on /imu, "
        r"but .*sensor_msgs/msg/Imu",
    ):
        read_signals(good_bag, tm)


def imu_bag(path: Path, header_ns, values, log_ns=None) -> Path:
    """An Imu bag with arbitrary header stamps; log times increase in writing order."""
    log_ns = START + np.arange(len(header_ns)) * 10_000_000 if log_ns is None else log_ns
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
    return path


def test_nan_and_inf_values(tmp_path):
    n = 100
    v = np.arange(n, dtype=float)
    v[[5, 6]] = np.nan
    v[50] = np.inf
    v[70] = -np.inf
    hdr = START + np.arange(n, dtype=np.int64) * 10_000_000
    path = imu_bag(tmp_path / "nan.mcap", hdr, v)
    sig = read_signals(path, MAP)
    assert np.isnan(sig["ax"]["value"]).sum() == 2 and np.isinf(sig["ax"]["value"]).sum() == 2
    out, rep = clean_signals(sig, source=str(path))
    assert rep["nonfinite"] == 4 and len(out["ax"]) == n - 4
    assert np.isfinite(out["ax"]["value"]).all()
    with pytest.raises(TimebaseError, match=r"nan\.mcap: signal 'ax': 4 sample\(s\) with a NaN"):
        clean_signals(sig, {"nonfinite": "error"}, source=str(path))


def test_duplicated_and_non_monotonic_stamps(tmp_path):
    hdr = START + np.arange(10, dtype=np.int64) * 10_000_000
    hdr[3] = hdr[2]  # a repeated stamp
    hdr[[6, 7]] = hdr[[7, 6]]  # two messages out of order
    path = imu_bag(tmp_path / "order.mcap", hdr, np.arange(10.0))
    sig = read_signals(path, MAP)
    assert sig["ax"].attrs["n_unsorted"] == 1  # the reader sorted one sample back into place
    np.testing.assert_array_equal(sig["ax"]["value"], [0, 1, 2, 3, 4, 5, 7, 6, 8, 9])
    out, rep = clean_signals(sig, source=str(path))
    assert rep["non_monotonic"] == 1 and rep["duplicates"] == 1
    np.testing.assert_array_equal(out["ax"]["value"], [0, 1, 2, 4, 5, 7, 6, 8, 9])
    assert np.all(np.diff(out["ax"]["stamp_ns"]) > 0)
    with pytest.raises(
        TimebaseError, match=r"order\.mcap: signal 'ax': 1 sample\(s\) stamped earlier"
    ):
        clean_signals(sig, {"non_monotonic": "error"}, source=str(path))


def test_gap_of_several_seconds(tmp_path):
    k = np.arange(400, dtype=np.int64)
    hdr = START + k * 10_000_000 + np.where(k >= 200, 4_000_000_000, 0)  # 4 s without data
    path = imu_bag(tmp_path / "gap.mcap", hdr, np.ones(400), log_ns=hdr)
    sig = read_signals(path, MAP)
    out, rep = clean_signals(sig, source=str(path))
    assert rep["gaps"] == 1
    tab = resample_signals(out, 0.01)
    in_gap = (tab["t"] > 1.99) & (tab["t"] < 6.0)
    assert in_gap.sum() > 390 and tab.loc[in_gap, "ax"].isna().all()
    assert tab.loc[~in_gap, "ax"].eq(1.0).all()
    with pytest.raises(TimebaseError, match=r"gap\.mcap: signal 'ax': 1 gap\(s\) longer than"):
        clean_signals(sig, {"gaps": "error"}, source=str(path))


def test_stamp_jump_of_years(tmp_path):
    n = 300
    hdr = START + np.arange(n, dtype=np.int64) * 10_000_000
    rare = hdr.copy()
    rare[[100, 101]] = 5_000_000  # stamped 1970: an unset clock
    sig = read_signals(imu_bag(tmp_path / "jump.mcap", rare, np.ones(n)), MAP)
    out, rep = clean_signals(sig, source="jump.mcap")
    assert rep["stamp_outliers"] == 2 and len(out["ax"]) == n - 2
    assert out["ax"]["t"].min() >= 0  # the origin is the first log time, t of 1970 gone
    half = hdr.copy()
    half[n // 2 :] += 3 * 365 * 86400 * 10**9  # the clock moves 3 years mid-log
    sig = read_signals(imu_bag(tmp_path / "jump2.mcap", half, np.ones(n)), MAP)
    with pytest.raises(TimebaseError, match=r"jump2\.mcap: signal 'ax': 150 of 300 .*clock change"):
        clean_signals(sig, source="jump2.mcap")


CORE_MAP = {
    "drive_voltage": {"topic": "/core", "type": "carfuse_msgs/msg/MotorState", "field": "voltage"},
    "drive_current": {"topic": "/core", "type": "carfuse_msgs/msg/MotorState", "field": "current"},
}
CORE_SPEC = {
    "files": {
        "core": {
            "path": "core.csv",
            "time": {"sec": "s", "nsec": "ns"},
            "signals": {
                "drive_voltage": {"column": "DC", "multiply_by": "VI", "unit": "V"},
                "drive_current": {"column": "cM", "sign_of": "DC", "unit": "A"},
            },
        }
    }
}


def core_csv(path: Path, n: int = 50, drop: str | None = None) -> pd.DataFrame:
    ns = START + np.arange(n, dtype=np.int64) * 50_000_000
    df = pd.DataFrame(
        {"s": ns // 10**9, "ns": ns % 10**9, "cM": np.linspace(1, 5, n), "DC": -0.1, "VI": 12.0}
    )
    if drop:
        df = df.drop(columns=[drop])
    df.to_csv(path, index=False)
    return df


def test_csv_missing_column(tmp_path):
    core_csv(tmp_path / "core.csv", drop="VI")
    with pytest.raises(
        CsvImportError,
        match=r"core\.csv: column 'VI' \(signal 'drive_voltage'\) is missing; "
        r"the file has columns \['s', 'ns', 'cM', 'DC'\]",
    ):
        import_csv_log(CORE_SPEC, CORE_MAP, tmp_path / "out.mcap", data_dir=tmp_path)
    assert not (tmp_path / "out.mcap").exists()


def test_csv_bad_units(tmp_path):
    df = core_csv(tmp_path / "core.csv")
    df["cM"] = df["cM"].astype(str)
    df.loc[7, "cM"] = "3.2A"  # a unit typed into a number cell
    df.to_csv(tmp_path / "core.csv", index=False)
    with pytest.raises(
        CsvImportError, match=r"core\.csv: column 'cM', line 9: '3\.2A' is not a number"
    ):
        import_csv_log(CORE_SPEC, CORE_MAP, tmp_path / "out.mcap", data_dir=tmp_path)
    df = core_csv(tmp_path / "core.csv")
    df["ns"] = df["ns"] * 1000 // 1000 + 10**9  # nanoseconds column holding > 1e9
    df.to_csv(tmp_path / "core.csv", index=False)
    with pytest.raises(
        CsvImportError, match=r"column 'ns': values span .* expected nanoseconds in \[0, 1e9\)"
    ):
        import_csv_log(CORE_SPEC, CORE_MAP, tmp_path / "out.mcap", data_dir=tmp_path)
    spec = {
        "files": {
            "core": {
                "path": "core.csv",
                "time": {"sec": "s", "nsec": "ns"},
                "signals": {"drive_current": {"column": "cM", "raw_unit": "mA", "unit": "A"}},
            }
        }
    }
    with pytest.raises(
        CsvImportError,
        match=r"drive_current\.scale: 1\.0 does not convert mA to A \(expected \+-0\.001",
    ):
        import_csv_log(spec, CORE_MAP, tmp_path / "out.mcap", data_dir=tmp_path)
    assert not (tmp_path / "out.mcap").exists()


def test_csv_row_defects_are_repaired_and_counted(tmp_path):
    df = core_csv(tmp_path / "core.csv", n=60)
    df.loc[10, "cM"] = np.nan  # empty cell
    df.loc[11, "VI"] = np.inf
    df = pd.concat(
        [df.iloc[:30], df.iloc[[29]], df.iloc[31:35][::-1], df.iloc[35:]]
    )  # dup + reversed
    df.to_csv(tmp_path / "core.csv", index=False)
    cfg = {"import": {"csv": {"bad": CORE_SPEC}}, "topic_map": CORE_MAP, "data_dir": str(tmp_path)}
    m = run_import_csv(
        "bad", import_params(cfg, "bad"), tmp_path / "r" / "bad.mcap", tmp_path / "r" / "m.json"
    )
    # The row with an empty cell and the row with inf: 2; one repeated row; 3 out of order
    # (31..34 reversed: three samples earlier than their predecessor).
    assert m["import.bad.repairs.nonfinite"] == 2
    assert m["import.bad.repairs.duplicates"] == 1
    assert m["import.bad.repairs.non_monotonic"] == 3
    got = read_signals(tmp_path / "r" / "bad.mcap", CORE_MAP)
    assert len(got["drive_current"]) == 60 - 1 - 2 and np.all(
        np.diff(got["drive_current"]["t"]) > 0
    )


def test_failed_import_leaves_nothing_in_results(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    core_csv(data / "core.csv", drop="cM")
    work = tmp_path / "work"
    (work / "config").mkdir(parents=True)
    shutil.copy(REPO / "config" / "config.yaml", work / "config" / "config.yaml")
    profile = {
        "simulate": {"scenarios": []},
        "data_dir": str(data),
        "topic_map": CORE_MAP,
        "import": {"csv": {"broken": CORE_SPEC}},
    }
    (work / "profile.yaml").write_text(yaml.safe_dump(profile))
    cmd = [
        sys.executable, "-m", "snakemake", "-s", str(REPO / "Snakefile"), "-d", str(work),
        "--configfile", str(work / "profile.yaml"), "-j1", "results/import/broken.mcap",
    ]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    assert proc.returncode != 0
    out = work / "results" / "import"
    assert not (out / "broken.mcap").exists()
    assert not (out / "metrics" / "broken.json").exists()
    leftovers = [p for p in out.rglob("*") if p.is_file()] if out.exists() else []
    assert leftovers == []  # no temporary file either
    log = (work / "results" / "logs" / "import" / "broken.log").read_text()
    assert "column 'cM' (signal 'drive_current') is missing" in log
