"""The library on real recorded logs through the two profiles (skipped without ../shared/data).

F1TENTH (config/f1tenth.yaml, CSV imported): the import is checked against the CSV
files themselves, the drive-motor signals against the VESC conversions written out
on the raw columns, then motor identification, still-segment detection + noise characterisation
and the estimators run on the imported bags. Husky (config/husky.yaml): the bag is read
through the topic map alone and its heading/odometry paths are scored against the IMU
orientation and GPS. The numbers asserted were measured with
``benchmarks/bench_realdata.py`` (which prints all of them); each bound says why.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
import yaml
from conftest import REPO, SHARED_DATA
from snakemake.utils import update_config

from carfuse.config import validate_config
from carfuse.logs import (
    bag_topics,
    clean_signals,
    find_still_segments,
    import_csv_log,
    read_signals,
    resample_signals,
    stamp_delays,
    table_to_signals,
)

pytestmark = pytest.mark.realdata

DATA = SHARED_DATA
F1 = DATA / "f1tenth-frictionmaps"
HUSKY = DATA / "husky-ros2-mcap" / "test1.mcap"
SCHEMA = REPO / "workflow" / "schemas" / "config.schema.yaml"


def merged(profile: str) -> dict:
    """config/config.yaml with the profile merged as Snakemake does (update_config)."""
    cfg = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    update_config(cfg, yaml.safe_load((REPO / "config" / profile).read_text()))
    return validate_config(cfg, SCHEMA, source=profile)


@pytest.fixture(scope="module")
def f1(tmp_path_factory):
    if not F1.is_dir():
        pytest.skip(f"{F1} is absent")
    cfg = merged("f1tenth.yaml")
    cfg["data_dir"] = str(F1)
    out = tmp_path_factory.mktemp("f1tenth")
    bags, results = {}, {}
    for name in ("ds4", "ds5", "ds5_motor", "ds2_still"):
        results[name] = import_csv_log(
            cfg["import"]["csv"][name],
            cfg["topic_map"],
            out / f"{name}.mcap",
            name=name,
            data_dir=cfg["data_dir"],
            vehicle=cfg["vehicle"],
            policy=cfg.get("log_policy"),
        )
        bags[name] = out / f"{name}.mcap"
    return cfg, bags, results


def csv(name: str) -> pd.DataFrame:
    return pd.read_csv(F1 / "DS5" / f"{name}.csv")


def test_f1tenth_import_is_the_csv_in_ros2_layout(f1):
    cfg, bags, res = f1
    topics = bag_topics(bags["ds5"])
    imu, core = csv("imuData"), csv("coreData")
    assert topics["/sensors/imu/raw"] == ("sensor_msgs/msg/Imu", len(imu))
    assert topics["/sensors/core"] == ("carfuse_msgs/msg/MotorState", len(core))
    assert topics["/pf/pose"][0] == "geometry_msgs/msg/PoseStamped"
    sig = read_signals(bags["ds5"], cfg["topic_map"])
    # Header stamps are the CSV's ROS stamps, to the nanosecond.
    np.testing.assert_array_equal(sig["accel_x"]["stamp_ns"], imu["s"] * 10**9 + imu["ns"])
    # Mounting and units: body forward = -ay [g], left = +ax [g]; yaw rate wz [deg/s].
    np.testing.assert_allclose(sig["accel_x"]["value"], -9.80665 * imu["ay"], rtol=1e-12)
    np.testing.assert_allclose(sig["accel_y"]["value"], 9.80665 * imu["ax"], rtol=1e-12)
    np.testing.assert_allclose(sig["gyro_z"]["value"], np.radians(imu["wz"]), rtol=1e-12)
    odom = csv("odomData")
    np.testing.assert_allclose(
        sig["tachometer"]["value"], odom["vx"] / cfg["vehicle"]["r"], rtol=1e-12
    )
    # No defect to repair in DS5 but sampling gaps (> 5 median intervals), counted.
    rep = res["ds5"].repairs
    assert rep["nonfinite"] == rep["duplicates"] == rep["non_monotonic"] == 0
    assert rep["gaps"] > 0


def test_f1tenth_motor_signals_match_the_vesc_conversions(f1):
    cfg, bags, _ = f1
    got = read_signals(bags["ds5"], cfg["topic_map"], ["drive_voltage", "drive_current"])
    core = csv("coreData")
    # Reference: the VESC telemetry's meaning, written out on the raw columns: the
    # bridge's average voltage DC * VI, and the motor current cM, which the firmware
    # reports as SIGN(vq) * iq ("positive = drawing"), back in the voltage's sign.
    ref = {
        "drive_voltage": core["DC"] * core["VI"],
        "drive_current": core["cM"] * np.sign(core["DC"]),
    }
    for name in ("drive_voltage", "drive_current"):
        np.testing.assert_allclose(got[name]["value"], ref[name], rtol=1e-15, atol=0)
        np.testing.assert_array_equal(got[name]["stamp_ns"], core["s"] * 10**9 + core["ns"])


def test_f1tenth_motor_identification(f1):
    """First-order (10) on DS5's VESC telemetry: it runs, and fits badly, for a reason.

    Measured (bench_realdata): estimation fit 0.2 %, validation -2.5 %, corr(V, I) =
    0.09. The current of a motor that drives a car through the VESC's speed loop is
    set by the load (car inertia, slip, drag) and the controller, not by (10)'s free
    rotor; an 18 Hz average of a PWM/brushless drive cannot show L/R either.
    """
    from carfuse.ident.motor import fit_motor_from_signals

    cfg, bags, _ = f1
    sig, rep = clean_signals(
        read_signals(bags["ds5_motor"], cfg["topic_map"], ["drive_voltage", "drive_current"])
    )
    mc = cfg["motor_id"]
    fit = fit_motor_from_signals(
        sig,
        "drive",
        source=str(bags["ds5_motor"]),
        resample_dt=mc["resample_dt"],
        max_gap_s=mc["max_gap_s"],
        structure=mc["structure"],
        validation_fraction=0.3,
    )
    coef = fit.model.coefficients
    assert set(coef) == {"b1", "b0", "a0"} and all(math.isfinite(v) for v in coef.values())
    # An output-error fit explains at least nothing (>= 0 % on its own data); on this log
    # it explains next to nothing: < 10 % (a bench log of (10) gives > 90 %).
    assert 0.0 <= fit.fit_percent_estimation < 10.0
    assert fit.fit_percent_validation < 10.0


def test_f1tenth_still_segments_and_noise(f1):
    """The longest still part of any run is 4.8 s (DS2's end); DS5 has none >= 3 s."""
    from carfuse.noise import characterise_signals
    from carfuse.noise.errors import NoiseError

    cfg, bags, res = f1
    tach = read_signals(bags["ds5"], cfg["topic_map"], ["tachometer"])["tachometer"]
    assert find_still_segments(tach, 0.01, 3.0) == []
    lo, hi = res["ds2_still"].crop_s
    assert hi - lo == pytest.approx(4.84, abs=0.01) and lo == pytest.approx(154.19, abs=0.01)
    sig, _ = clean_signals(read_signals(bags["ds2_still"], cfg["topic_map"]))
    assert sig["tachometer"]["value"].abs().max() <= 0.01
    dt = float(np.median(np.diff(sig["accel_x"]["t"])))
    uni = table_to_signals(
        resample_signals(sig, dt, names=["accel_x", "accel_y", "tachometer", "compass"])
    )
    from carfuse.model.sensor_error import SensorError

    for ch in ("accel_x", "accel_y"):
        r = characterise_signals(uni, [ch], source="ds2_still")[0][ch]
        # White std at rest: above the 12-bit IMU's resolution (~5e-3 m/s^2), far below
        # the vibration of the moving car (~1 m/s^2): measured 0.017 and 0.071.
        white = SensorError.from_dict(r["sensor_error"]).white_var_at(dt)
        assert 1e-3 < math.sqrt(white) < 0.2
    # The VESC clamps the speed to exactly 0 at rest: no tachometer noise to see.
    with pytest.raises(NoiseError, match="constant"):
        characterise_signals(uni, ["tachometer"], source="ds2_still")
    # The IMU's yaw drifts at rest (-7 mrad/s, its gyro bias integrated): a drift the
    # model explains is not a refusal (issue 15): a ramp whose slope spread is that rate
    # (measured 7.3e-3 rad/s; bound: within a factor 2).
    r = characterise_signals(uni, ["compass"], source="ds2_still")[0]["compass"]
    ramps = [c for c in SensorError.from_dict(r["sensor_error"]).components if c.kind == "ramp"]
    assert len(ramps) == 1 and 3.5e-3 < ramps[0].slope_std_per_s < 1.4e-2


def test_f1tenth_estimators_against_the_particle_filter(f1):
    """carfuse.fusion on DS4 (resampled at 25 Hz): measured heading RMS errors [rad]:
    compass (the aligned IMU yaw) 0.26, odometry 1.68 (the steering command, not the
    angle: the pose turns at 0.30-0.77 of what the command says), kf_full 1.34."""
    from carfuse.fusion.estimators import run_estimators
    from carfuse.fusion.noise_model import NoiseModel
    from carfuse.model.vehicle import VehicleParams

    cfg, bags, res = f1
    assert res["ds4"].aligned["compass"] == pytest.approx(-1.566, abs=1e-3)
    sig, _ = clean_signals(read_signals(bags["ds4"], cfg["topic_map"]))
    names = ["accel_x", "accel_y", "tachometer", "potentiometer", "compass"]
    names += ["truth_x", "truth_y", "truth_theta"]
    tab = resample_signals(sig, 0.04, names=names, angles=["compass", "truth_theta"], max_gap_s=2.0)
    assert not tab.isna().any().any()  # DS4 has no gap over 2 s
    noise = NoiseModel.from_sim_sensors(cfg["sensors"], 0.04)
    _, m, _ = run_estimators(
        table_to_signals(tab),
        VehicleParams.from_dict(cfg["vehicle"]),
        noise,
        {"observability": False},
    )
    h = {e: m[f"fusion.{e}.heading_err_rms_rad"] for e in ("compass", "odometry", "kf_full")}
    # The IMU yaw drifts ~0.6 rad over the 113 s after its start alignment: RMS < 0.35.
    assert h["compass"] < 0.35
    # Odometry from the command is far worse than the IMU (> 1 rad RMS), and the filter,
    # fed both, does better than the odometry it corrects.
    assert h["odometry"] > 1.0 and h["kf_full"] < h["odometry"]
    pos = {
        e: math.hypot(m[f"fusion.{e}.pos_err_x_rms_m"], m[f"fusion.{e}.pos_err_y_rms_m"])
        for e in ("odometry", "kf_full")
    }
    assert pos["kf_full"] < pos["odometry"]


def test_f1tenth_single_source_floors(f1):
    """The best single sources of issue 13 item 6 on DS4 (carfuse.fusion.scoring).

    Measured (benchmarks/bench_realdata.py --floors-only, the pipeline's grid): gyro yaw
    heading RMS 0.40 rad, speed + gyro dead reckoning 2-D RMS 17 m against 62 m of the
    speed + steering-command odometry (the command overstates the yaw rate 1.3-3x,
    config/README.md). Bounds: the gyro's yaw within 0.6 rad RMS (its bias drifts the
    heading ~0.5 rad over 113 s), speed + gyro at least 2x better than the odometry.
    """
    from carfuse.fusion.estimators import run_estimators
    from carfuse.fusion.noise_model import NoiseModel
    from carfuse.fusion.scoring import score_run
    from carfuse.model.vehicle import VehicleParams

    cfg, bags, _ = f1
    sig, _ = clean_signals(read_signals(bags["ds4"], cfg["topic_map"]))
    names = ["accel_x", "accel_y", "tachometer", "potentiometer", "compass", "gyro_z"]
    names += ["truth_x", "truth_y", "truth_theta"]
    tab = resample_signals(sig, 0.04, names=names, angles=["compass", "truth_theta"], max_gap_s=2.0)
    signals = table_to_signals(tab)
    veh = VehicleParams.from_dict(cfg["vehicle"])
    est, _, _ = run_estimators(
        signals,
        veh,
        NoiseModel.from_sim_sensors(cfg["sensors"], 0.04),
        {"observability": False, "estimators": ["odometry", "compass", "kf_full"]},
    )
    m = score_run(est, signals, veh.r, "fusion.ds4")
    k = "fusion.ds4"
    assert m[f"{k}.gyro_yaw.heading_err_rms_rad"] < 0.6
    assert m[f"{k}.speed_gyro.pos_err_2d_rms_m"] < 0.5 * m[f"{k}.odometry.pos_err_2d_rms_m"]
    assert m[f"{k}.floors.pos_2d_best_single"] == "speed_gyro"
    # the ratio is reported whatever it is (issue 13: fused / best single, per run)
    assert m[f"{k}.floors.heading_ratio"] > 0 and m[f"{k}.floors.pos_2d_ratio"] > 0
    assert m[f"{k}.speed_gyro.rpe_10m_pairs"] > 100  # ~300 m driven


@pytest.fixture(scope="module")
def husky():
    if not HUSKY.is_file():
        pytest.skip(f"{HUSKY} is absent")
    cfg = merged("husky.yaml")
    sig, rep = clean_signals(read_signals(HUSKY, cfg["topic_map"]), source=str(HUSKY))
    return cfg, sig, rep


def test_husky_read_through_the_topic_map_only(husky):
    cfg, sig, rep = husky
    assert set(sig) >= {"accel_x", "accel_y", "tachometer", "compass", "truth_x", "truth_y"}
    assert "potentiometer" not in sig  # skid-steer: no steering angle
    assert all(v == 0 for k, v in rep.items() if k != "gaps")
    # The profile's tachometer scale is 1 / vehicle.r (documented in config/husky.yaml).
    assert cfg["topic_map"]["tachometer"]["scale"] * cfg["vehicle"]["r"] == pytest.approx(
        1.0, rel=1e-12
    )
    rates = {k: 1 / np.median(np.diff(sig[k]["t"])) for k in ("accel_x", "tachometer", "truth_x")}
    assert rates == pytest.approx({"accel_x": 30.0, "tachometer": 10.1, "truth_x": 2.5}, rel=0.02)
    # Mounting: the IMU's y axis is up (9.79 m/s^2); mapped body axes carry no gravity
    # (|mean| < 0.3 m/s^2 = 3 % of g; a wrong axis would show +-9.8).
    for k in ("accel_x", "accel_y"):
        assert abs(sig[k]["value"].mean()) < 0.3
    # Header stamps vs log times: the IMU's messages are logged 25 ms after their stamps
    # (its latency), odometry and GPS within 1 ms: header stamps are the ones to use.
    d = stamp_delays(HUSKY, cfg["topic_map"])
    assert d["/imu/data"]["median_s"] == pytest.approx(0.0252, abs=0.002)
    assert abs(d["/husky_velocity_controller/odom"]["median_s"]) < 0.001
    # GPS in the local plane: starts at the origin (lat0, lon0 = the first fix, rounded
    # to 1e-6 deg = 0.1 m) and spans the ~150 m of the run.
    assert math.hypot(sig["truth_x"]["value"].iloc[0], sig["truth_y"]["value"].iloc[0]) < 0.2
    assert 100 < sig["truth_y"]["value"].max() < 200


def test_husky_heading_and_odometry_paths(husky):
    """Measured: heading from the odometry yaw rate stays within 0.86 rad of the IMU
    orientation over 395 s (RMS 0.33); dead reckoning (odometry speed, odometry
    heading, aligned on the first 5 m of GPS track) ends 17 m from GPS after 359 m."""
    cfg, sig, _ = husky
    names = ["tachometer", "odom_yaw_rate", "gyro_z", "compass", "truth_x", "truth_y"]
    tab = resample_signals(sig, 0.1, names=names, angles=["compass"]).dropna()
    t = tab["t"].to_numpy()

    def integ(x):
        return np.concatenate([[0.0], np.cumsum(0.5 * (x[1:] + x[:-1]) * np.diff(t))])

    ref = np.unwrap(tab["compass"].to_numpy())
    ref -= ref[0]
    for name in ("odom_yaw_rate", "gyro_z"):
        e = np.angle(np.exp(1j * (integ(tab[name].to_numpy()) - ref)))
        # A heading path that follows the IMU's turns (total -3.2 rad) to within 0.5 rad
        # RMS: the sign and axis of each rate are right (a wrong one gives ~2 rad).
        assert np.sqrt(np.mean(e**2)) < 0.5
    x, y = tab["truth_x"].to_numpy(), tab["truth_y"].to_numpy()
    v = cfg["vehicle"]["r"] * tab["tachometer"].to_numpy()
    dist = integ(v)[-1]
    assert dist == pytest.approx(359.0, rel=0.01)
    k = int(np.flatnonzero(np.hypot(x - x[0], y - y[0]) > 5.0)[0])
    heading = integ(tab["odom_yaw_rate"].to_numpy())
    th = math.atan2(y[k] - y[0], x[k] - x[0]) + heading - heading[k // 2]
    e = np.hypot(x[0] + integ(v * np.cos(th)) - x, y[0] + integ(v * np.sin(th)) - y)
    # Below 10 % of the distance (measured 4.8 %); a wrong wheel-radius scale or axis
    # would give tens of percent.
    assert e[-1] < 0.1 * dist
