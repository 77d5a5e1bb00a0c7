"""Stage noise: each channel on its own (issue 15 item 3).

A bag with two gyro axes, one still and one with a step of 20 Allan deviations: the
still one is characterised, the other gets a ``status: refused`` artifact with the
reason and the model-free Allan terms, and the stage does not fail.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd

from carfuse.logs.mcap_io import write_bag
from carfuse.model.sensor_error import SensorError
from carfuse.noise.synth import still_log
from carfuse.stages.noise import run_noise

T = 0.01
IMU = {"topic": "/imu/data_raw", "type": "sensor_msgs/msg/Imu"}
TOPIC_MAP = {
    "gyro_x": {**IMU, "field": "angular_velocity.x", "unit": "rad/s"},
    "gyro_y": {**IMU, "field": "angular_velocity.y", "unit": "rad/s"},
}


def test_one_refused_channel_does_not_stop_the_others(tmp_path):
    n = 30_000  # 5 minutes at 100 Hz
    t = np.arange(n) * T
    rng = np.random.SeedSequence(21).spawn(2)
    still = still_log(n, T, np.random.default_rng(rng[0]), N=0.005, B=0.002)
    stepped = still_log(n, T, np.random.default_rng(rng[1]), N=0.005, B=0.002)
    stepped[n // 2 :] += 20 * 0.005 / np.sqrt(0.1)  # 20x the Allan deviation at 0.1 s
    sig = {
        "gyro_x": pd.DataFrame({"t": t, "value": still}),
        "gyro_y": pd.DataFrame({"t": t, "value": stepped}),
    }
    bag = write_bag(tmp_path / "still.mcap", sig, TOPIC_MAP, start_time_ns=1_700_000_000 * 10**9)
    params = {"noise": {"channels": ["gyro_x", "gyro_y"], "options": {}}, "topic_map": TOPIC_MAP}
    models = {ch: tmp_path / f"{ch}.json" for ch in sig}
    figures = {ch: tmp_path / f"{ch}.png" for ch in sig}
    metrics = run_noise(bag, params, models, figures, tmp_path / "metrics.json")
    good = json.loads(models["gyro_x"].read_text())["data"]
    bad = json.loads(models["gyro_y"].read_text())["data"]
    assert good["accepted"] and SensorError.from_dict(good["sensor_error"]).n_states >= 1
    assert bad["status"] == "refused" and "t = 150.0" in bad["reason"]  # located
    assert bad["allan"]["ieee952"]["N"] is not None  # the model-free terms are kept
    assert metrics["noise.gyro_y.refused"] is True and metrics["noise.gyro_x.accepted"] is True
    assert all(p.exists() for p in figures.values())
