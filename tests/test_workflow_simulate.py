"""The workflow end to end for the simulate stage: bags a plain ROS 2 reader opens."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

REPO = Path(__file__).resolve().parents[1]
SNAKEMAKE = Path(sys.executable).with_name("snakemake")


def _snakemake(workdir: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(SNAKEMAKE), "-s", str(REPO / "Snakefile"), "-d", str(workdir), "--cores", "2", *args],
        capture_output=True,
        text=True,
        timeout=600,
        env={
            "OPENBLAS_NUM_THREADS": "1",
            "PATH": f"{SNAKEMAKE.parent}:/usr/bin:/bin",
            "HOME": str(workdir),
            # a checkout's src over the venv's install, and the compiled-kernel cache
            **{k: os.environ[k] for k in ("PYTHONPATH", "NUMBA_CACHE_DIR") if k in os.environ},
        },
    )


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    wd = tmp_path_factory.mktemp("wf")
    (wd / "config").mkdir()
    shutil.copy(REPO / "config" / "config.yaml", wd / "config" / "config.yaml")
    res = _snakemake(wd, "results/simulate/paper.mcap", "results/simulate/motor_bench_drive.mcap")
    assert res.returncode == 0, res.stderr[-3000:]
    return wd


def test_paper_bag_decodes_without_carfuse(workdir):
    """Plain mcap + mcap-ros2-support (no carfuse import) read the standard types, 417 samples."""
    counts: Counter = Counter()
    schemas = {}
    with open(workdir / "results/simulate/paper.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for schema, channel, _msg, decoded in reader.iter_decoded_messages():
            counts[channel.topic] += 1
            schemas[channel.topic] = schema.name
            if channel.topic == "/imu/data_raw":
                assert (
                    decoded.orientation_covariance[0] == -1.0
                )  # REP 145: orientation not measured
    assert schemas["/imu/data_raw"] == "sensor_msgs/msg/Imu"
    assert schemas["/compass/heading"] == "sensor_msgs/msg/Imu"
    assert schemas["/wheel/tachometer"] == "sensor_msgs/msg/JointState"
    assert schemas["/steering/potentiometer"] == "sensor_msgs/msg/JointState"
    assert schemas["/ground_truth/odom"] == "nav_msgs/msg/Odometry"
    for topic in ("/imu/data_raw", "/compass/heading", "/wheel/tachometer", "/ground_truth/odom"):
        assert counts[topic] == 417  # 20 s at T = 0.048 s


def test_second_run_does_nothing(workdir):
    res = _snakemake(workdir, "-n", "results/simulate/paper.mcap")
    assert res.returncode == 0
    assert "Nothing to be done" in res.stdout + res.stderr


def test_bad_config_is_refused_before_any_job(workdir):
    res = _snakemake(workdir, "-n", "--config", "seed=-1")
    assert res.returncode != 0
    assert "key 'seed'" in res.stdout + res.stderr


def test_bag_carries_provenance(workdir):
    from carfuse.logs import read_metadata

    md = read_metadata(workdir / "results/simulate/paper.mcap")
    assert "carfuse.provenance" in md and "carfuse.truth" in md
    assert '"seed"' in md["carfuse.provenance"]["json"]
