"""Scenarios: one config entry → one simulated log (signals of the contracts).

Two kinds of scenario:

``vehicle``
    The vehicle with its motors, driven by ``inputs.drive_voltage`` and
    ``inputs.steer_voltage`` (input profiles, :mod:`carfuse.sim.inputs`), sampled every
    ``sample_time_s`` for ``duration_s``; all sensors of SPEC §6, motor voltages and
    currents, and the ground truth. A run with zero inputs is the ``stationary`` log.
``bench``
    One motor (``motor: drive|steer``) on the bench with its rotor load only, driven
    by ``inputs.voltage`` held between samples (a DAC); voltage, measured current and
    the true shaft speed. Simulated exactly (matrix exponential, no integration
    error), sampled fast enough for ``L/R``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from carfuse.model.motor import MotorParams, simulate_bench_zoh
from carfuse.model.vehicle import VehicleParams
from carfuse.sim.inputs import InputProfile, build_profile
from carfuse.sim.sensors import OPTIONAL_SIGNALS, apply_sensor_models, stream
from carfuse.sim.vehicle_sim import simulate_vehicle

__all__ = ["SimResult", "simulate", "sample_times", "signal_frame", "resimulate"]


@dataclass
class SimResult:
    """A simulated log.

    Attributes
    ----------
    signals : dict of DataFrame
        Signal name (contracts) → DataFrame with columns ``t`` [s] and ``value``.
    error_truth : dict
        True sensor-error parameters at the log's sample time (for scoring).
    info : dict
        Scenario facts (kind, duration, sample time, number of samples).
    """

    signals: dict[str, pd.DataFrame]
    error_truth: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)


def sample_times(duration: float, dt: float) -> np.ndarray:
    """Sample instants ``k dt`` for ``k = 0 .. floor(duration/dt)`` [s].

    ``duration / dt`` is rounded to 1e-9 before the floor so that e.g. 20 s at
    0.048 s gives 417 samples (0 … 19.968 s) without floating-point surprises.
    """
    n = int(np.floor(round(duration / dt, 9))) + 1
    return np.arange(n) * dt


def signal_frame(t: np.ndarray, value: np.ndarray) -> pd.DataFrame:
    """A contracts ``Signal``: DataFrame with float64 columns ``t`` and ``value``."""
    return pd.DataFrame({"t": np.asarray(t, dtype=float), "value": np.asarray(value, dtype=float)})


def _motors(motors: Mapping) -> tuple[MotorParams, MotorParams]:
    return MotorParams.from_dict(motors["drive"]), MotorParams.from_dict(motors["steer"])


def sample_and_hold(profile: InputProfile, t: np.ndarray) -> InputProfile:
    """The input a digital controller applies: ``profile`` at each ``t[k]``, held on
    ``[t[k], t[k+1])`` (a zero-order hold at the log's sample instants).

    Why: a robot's motor command is computed and logged once per sample and held by
    the driver until the next; a continuous profile (a chirp, steps at arbitrary
    instants) differs from what the log records between samples, and on the
    identification family that difference, not the sensor noise, dominated the
    estimates' errors (``bench_ident_family.py``). Breakpoints at every sample instant.
    """
    vals = np.asarray(profile(t), dtype=float)

    def held(s):
        k = np.searchsorted(t, np.asarray(s, dtype=float), side="right") - 1
        return vals[np.clip(k, 0, vals.size - 1)]

    return InputProfile(held, np.asarray(t[1:], dtype=float))


def _electrical_equilibrium(initial, drive, steer, vd, vs, t0: float) -> dict:
    r"""The initial state with each motor current not given at its electrical equilibrium.

    The armature (10), :math:`L\,\dot\imath = V - R i - K_b n ω`, settles within
    :math:`L/R` (about a millisecond), far below a sample time, so a robot that is
    already moving at the log's start carries :math:`i_0 = (V(t_0) - K_b n ω_0)/R`.
    Starting it at 0 A instead steps the torque, hence the specific force, within the
    first sample: a jump the sampled accelerometer cannot resolve, which left the
    accelerometer navigation of moving family robots with a constant velocity error
    (measured: −0.17 m/s, 3.1 m in 19 s, with noise-free sensors, on a robot starting at
    0.82 m/s). At rest with no voltage (the paper's run) the current stays 0.
    """
    x0 = dict(initial)
    for key, m, u, speed in (
        ("drive_current", drive, vd, "omega1"),
        ("steer_current", steer, vs, "omega_delta"),
    ):
        if key not in x0:
            v = float(np.asarray(u(np.asarray([t0])), float).reshape(-1)[0])
            x0[key] = (v - m.K_b * m.gear_ratio * float(x0.get(speed, 0.0))) / m.R
    return x0


def simulate(
    scenario: Mapping,
    vehicle: VehicleParams,
    motors: Mapping,
    sensors: Mapping,
    seed: int,
    name: str = "scenario",
) -> SimResult:
    """Simulate one scenario.

    Parameters
    ----------
    scenario : mapping
        One entry of the config's ``scenarios``.
    vehicle : VehicleParams
    motors : mapping
        Config ``motors`` (``drive`` and ``steer`` parameter mappings).
    sensors : mapping
        Config ``sensors``.
    seed : int
        Seed of the run; every random stream derives from it by name.
    name : str
        Scenario name, for messages.
    """
    kind = scenario.get("kind", "vehicle")
    dt = float(scenario["sample_time_s"])
    duration = float(scenario["duration_s"])
    t = sample_times(duration, dt)
    if kind == "bench":
        return _simulate_bench(scenario, motors, sensors, seed, name, t, dt, duration)
    if kind != "vehicle":
        raise ValueError(f"scenarios.{name}.kind: expected 'vehicle' or 'bench', got {kind!r}")
    drive, steer = _motors(motors)
    inputs = scenario.get("inputs", {})
    vd = build_profile(
        inputs.get("drive_voltage", []),
        duration,
        stream(seed, "drive_input"),
        where=f"scenarios.{name}.inputs.drive_voltage",
    )
    vs = build_profile(
        inputs.get("steer_voltage", []),
        duration,
        stream(seed, "steer_input"),
        where=f"scenarios.{name}.inputs.steer_voltage",
    )
    hold = scenario.get("input_hold", "continuous")
    if hold == "zoh":
        vd, vs = sample_and_hold(vd, t), sample_and_hold(vs, t)
    elif hold != "continuous":
        raise ValueError(
            f"scenarios.{name}.input_hold: expected 'continuous' or 'zoh', got {hold!r}"
        )
    bps = np.union1d(vd.breakpoints, vs.breakpoints)
    x0 = _electrical_equilibrium(scenario.get("initial", {}), drive, steer, vd, vs, float(t[0]))
    traj = simulate_vehicle(vehicle, drive, steer, vd, vs, t, x0=x0, breakpoints=bps)
    st, de = traj.states, traj.derived
    truth_for_sensors = {
        "accel_x": de["accel_x"],
        "accel_y": de["accel_y"],
        "omega1": st["omega1"],
        "theta": st["theta"],
        "delta": st["delta"],
        "drive_current": st["drive_current"],
        "steer_current": st["steer_current"],
        "yaw_rate": de["yaw_rate"],
        "x": st["x"],
        "y": st["y"],
    }
    meas, etruth = apply_sensor_models(truth_for_sensors, dt, sensors, seed)
    sig = _vehicle_signals(meas, st, de)
    sig.update({k: meas[k] for k in OPTIONAL_SIGNALS if k in meas})
    signals = {k: signal_frame(t, v) for k, v in sig.items()}
    info = {
        "kind": "vehicle",
        "duration_s": float(t[-1] - t[0]),
        "sample_time_s": dt,
        "n_samples": int(t.size),
    }
    return SimResult(signals=signals, error_truth=etruth, info=info)


def _vehicle_signals(meas, st, de) -> dict[str, np.ndarray]:
    """The log's signals of a vehicle run: the measurements, the inputs and the truth.

    ``meas``: sensor readings; ``st`` / ``de``: the trajectory's states and derived
    quantities (:func:`carfuse.sim.vehicle_sim.simulate_vehicle`).
    """
    return {
        "accel_x": meas["accel_x"],
        "accel_y": meas["accel_y"],
        "tachometer": meas["tachometer"],
        "potentiometer": meas["potentiometer"],
        "compass": meas["compass"],
        "drive_voltage": de["drive_voltage"],
        "drive_current": meas["drive_current"],
        "steer_voltage": de["steer_voltage"],
        "steer_current": meas["steer_current"],
        "truth_x": st["x"],
        "truth_y": st["y"],
        "truth_theta": st["theta"],
        "truth_delta": st["delta"],
        "truth_omega1": st["omega1"],
        "truth_omega_delta": st["omega_delta"],
        "truth_wheel_angle": st["wheel_angle"],
        "truth_vx": de["vx"],
        "truth_vy": de["vy"],
        "truth_yaw_rate": de["yaw_rate"],
        "truth_tau_d": de["tau_d"],
        "truth_tau_s": de["tau_s"],
        "truth_accel_x": de["accel_x"],
        "truth_accel_y": de["accel_y"],
    }


def _simulate_bench(scenario, motors, sensors, seed, name, t, dt, duration) -> SimResult:
    motor = scenario.get("motor")
    if motor not in ("drive", "steer"):
        raise ValueError(f"scenarios.{name}.motor: expected 'drive' or 'steer', got {motor!r}")
    mp = MotorParams.from_dict(motors[motor])
    comps = scenario.get("inputs", {}).get("voltage")
    if not comps:
        raise ValueError(
            f"scenarios.{name}.inputs.voltage: a bench scenario needs a voltage profile"
        )
    prof = build_profile(
        comps,
        duration,
        stream(seed, f"{motor}_bench_input"),
        where=f"scenarios.{name}.inputs.voltage",
    )
    v = prof(t)  # held between samples (ZOH), as a DAC does
    current, speed = simulate_bench_zoh(mp, v, dt)
    std = float(sensors["current"][motor]["white_std"])
    meas = current + std * stream(seed, f"{motor}_current").standard_normal(t.size)
    signals = {
        f"{motor}_voltage": signal_frame(t, v),
        f"{motor}_current": signal_frame(t, meas),
        "truth_motor_speed": signal_frame(t, speed),
        "truth_motor_current": signal_frame(t, current),
    }
    info = {
        "kind": "bench",
        "motor": motor,
        "duration_s": float(t[-1]),
        "sample_time_s": dt,
        "n_samples": int(t.size),
    }
    return SimResult(
        signals=signals, error_truth={f"{motor}_current": {"white_std": std}}, info=info
    )


def resimulate(
    signals: Mapping[str, pd.DataFrame],
    vehicle: VehicleParams,
    motors: Mapping,
    x0: Mapping[str, float] | None = None,
    input_hold: str = "zoh",
) -> dict[str, pd.DataFrame]:
    """Re-simulate a logged run from its logged motor voltages (for validation).

    The voltages are held from one sample to the next (``input_hold="zoh"``, a
    digital controller's command, :func:`sample_and_hold`) or interpolated linearly
    (``"linear"``); the initial state is taken from ``x0`` or, where the log has
    them, from the first potentiometer and tachometer samples (and zero currents).

    Parameters
    ----------
    signals : mapping of DataFrame
        Must hold ``drive_voltage`` and ``steer_voltage`` (columns ``t``, ``value``).
    vehicle : VehicleParams
    motors : mapping
        ``drive`` and ``steer`` motor parameter mappings.
    x0 : mapping, optional
        Initial state by :data:`carfuse.sim.vehicle_sim.STATE_NAMES`.
    input_hold : {"zoh", "linear"}
        The voltages between their samples (as the identification's
        ``oe_input_hold``).

    Returns
    -------
    dict of DataFrame
        ``truth_*``-named signals of the re-simulated run on the voltages' time base.
    """
    for k in ("drive_voltage", "steer_voltage"):
        if k not in signals:
            raise ValueError(f"resimulate: signal '{k}' is required (logged motor voltage)")
    t = signals["drive_voltage"]["t"].to_numpy(dtype=float)
    vdv = signals["drive_voltage"]["value"].to_numpy(dtype=float)
    tsv = signals["steer_voltage"]["t"].to_numpy(dtype=float)
    vsv = signals["steer_voltage"]["value"].to_numpy(dtype=float)
    drive, steer = _motors(motors)
    fd, fs = (lambda s: np.interp(s, t, vdv)), (lambda s: np.interp(s, tsv, vsv))
    bps = None
    if input_hold == "zoh":
        fd = sample_and_hold(InputProfile(fd, np.zeros(0)), t)
        fs = sample_and_hold(InputProfile(fs, np.zeros(0)), t)
        bps = t[1:]
    elif input_hold != "linear":
        raise ValueError(f"resimulate: input_hold must be 'zoh' or 'linear', got {input_hold!r}")
    if x0 is None:
        x0 = {}
        if "potentiometer" in signals:
            x0["delta"] = float(signals["potentiometer"]["value"].iloc[0])
        if "tachometer" in signals:
            x0["omega1"] = float(signals["tachometer"]["value"].iloc[0])
    traj = simulate_vehicle(
        vehicle,
        drive,
        steer,
        fd,
        fs,
        t,
        x0=_electrical_equilibrium(x0, drive, steer, fd, fs, float(t[0])),
        breakpoints=bps,
        rtol=1e-8,
        atol=1e-10,
    )
    out = {f"truth_{k}": signal_frame(t, v) for k, v in traj.states.items()}
    out["truth_tau_d"] = signal_frame(t, traj.derived["tau_d"])
    out["truth_tau_s"] = signal_frame(t, traj.derived["tau_s"])
    return out
