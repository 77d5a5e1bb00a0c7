r"""Sensor error models of SPEC §6 (and the optional sensors of issue 13), applied to truth.

Every sensor error is one :class:`carfuse.model.sensor_error.SensorError`
(:func:`sim_sensor_errors` builds them from the config section ``sensors``), drawn by
:meth:`SensorError.simulate` with its own ``numpy.random.Generator`` streams (one per
component and one for the white part) so that changing one sensor's settings does not
change the noise drawn for another.

Accelerometer (19)–(20), (34)–(35)
    :math:`a_m = a + b + w`, with a random-walk bias :math:`b_{k+1} = b_k + σ_b \sqrt{Δt}\, n_k`
    (``bias_rw_density`` :math:`σ_b` [m/s²/√s], initial ``bias_init`` [m/s²]) and white
    noise :math:`w` of standard deviation ``white_std`` [m/s²] per sample.
Tachometer (36), (43)
    :math:`ω_m = (1 + s)\,ω_1 + d`, first-order Gauss–Markov (AR(1)) error
    :math:`d_k = a\, d_{k-1} + k\, n_k` with ``a`` and ``k2`` = :math:`k^2` given at the
    reference sample time ``reference_dt_s`` (the same continuous process at any other
    sample time; the first sample from the stationary distribution); optional
    ``scale_error`` s [-] (a wheel-radius error: the wheel turns (1+s) times as fast
    as the nominal radius says; 0 in the paper).
Compass (44)–(45)
    :math:`θ_m = θ + d_c`, Gauss–Markov with ``beta_per_s`` (:math:`β = 1` in (45)) and
    stationary standard deviation ``stationary_std`` [rad].
Potentiometer
    :math:`δ_m = (1 + g)\,δ + o + w`: ``white_std`` [rad] (the paper takes it as
    error-free: 0), optional ``offset_rad`` o and ``gain_error`` g [-] (a mis-centred or
    mis-scaled steering sensor, a CAN angle or a command).
Gyroscope (optional section ``gyro``)
    :math:`ω_{z,m} = (1 + s_g)\,\dot θ + b_g + w`: random-walk bias (``bias_rw_density``
    [rad/s/√s], ``bias_init`` [rad/s]), white noise ``white_std`` [rad/s] and an optional
    ``scale_error`` :math:`s_g` [-] (a MEMS gyro's scale-factor error; 0 by default).
Magnetometer (optional section ``magnetometer``)
    The horizontal field ``field_T`` [T] points to magnetic north, which lies
    ``declination_rad`` east of the frame's north (+y; the frame is ENU, θ from east):
    :math:`m_n = B (\cos φ, \sin φ)`, :math:`φ = π/2 − d`; body frame
    :math:`m_b = R(θ)^T m_n`; measured :math:`m = S m_b + b + w` with the soft-iron
    matrix ``soft_iron`` S (2×2, symmetric), hard-iron ``hard_iron`` b [T] and white
    noise ``white_std`` [T] per axis (signals ``mag_x``, ``mag_y``).
GNSS (optional section ``gnss``)
    Position fixes at ``rate_hz`` (every round(1/(rate·dt))-th sample) with white
    noise ``std_m`` [m] per axis, already in the local east/north frame of the truth
    (signals ``gnss_x``, ``gnss_y``, ``gnss_var`` = std², NaN between fixes).
Motor current sensors
    white noise ``white_std`` [A]; voltages are the commanded (known) inputs.
"""

from __future__ import annotations

import zlib
from collections.abc import Mapping

import numpy as np

from carfuse.model.sensor_error import Component, SensorError

__all__ = [
    "stream",
    "sim_sensor_errors",
    "apply_sensor_models",
    "redraw_navigation_sensors",
    "OPTIONAL_SIGNALS",
    "NAV_SENSOR_STREAMS",
]

#: Sensor signals the simulator writes only when their config section asks for them.
OPTIONAL_SIGNALS = ("gyro_z", "mag_x", "mag_y", "gnss_x", "gnss_y", "gnss_var")


def stream(seed: int, name: str) -> np.random.Generator:
    """An independent generator for the named noise stream of a seeded run.

    ``PCG64`` seeded by ``[seed, crc32(name)]``: deterministic, and independent of the
    order in which streams are created.
    """
    return np.random.default_rng([int(seed), zlib.crc32(name.encode())])


def _rw_plus_white(sec: Mapping, b0: float, dt: float, unit: str) -> SensorError:
    """Random-walk bias of density σ_b starting at ``b0`` plus white noise, at ``dt``."""
    comp = Component("random_walk", 0.0, float(sec["bias_rw_density"]) ** 2, init_mean=b0)
    return SensorError((comp,), float(sec["white_std"]) ** 2, dt, unit=unit)


def sim_sensor_errors(sensors: Mapping, dt: float) -> dict[str, SensorError]:
    """The simulator's sensor errors at sample time ``dt`` [s], by signal role.

    Parameters
    ----------
    sensors : mapping
        The config section ``sensors``.
    dt : float

    Returns
    -------
    dict of SensorError
        ``accel_x``, ``accel_y``, ``tachometer``, ``compass``, ``potentiometer`` and,
        when configured, ``gyro_z``.

    Examples
    --------
    >>> errs = sim_sensor_errors({
    ...     "accelerometer": {"white_std": 0.003, "bias_rw_density": 5e-5,
    ...                       "bias_init": {"x": 0.0, "y": 0.0}},
    ...     "tachometer": {"a": 0.8, "k2": 0.12, "reference_dt_s": 0.048},
    ...     "compass": {"beta_per_s": 1.0, "stationary_std": 0.0065},
    ...     "potentiometer": {"white_std": 0.0}}, 0.048)
    >>> d = errs["tachometer"].at(0.048)
    >>> round(float(d.Phi[0, 0]), 12), round(float(d.Qd[0, 0]), 12)
    (0.8, 0.12)
    """
    acc = sensors["accelerometer"]
    out = {
        f"accel_{ax}": _rw_plus_white(acc, float(acc["bias_init"][ax]), dt, "m/s^2")
        for ax in ("x", "y")
    }
    tach = sensors["tachometer"]
    out["tachometer"] = SensorError.from_ar1(
        float(tach["a"]), float(tach["k2"]), float(tach["reference_dt_s"]), unit="rad/s"
    )
    comp = sensors["compass"]
    beta = float(comp["beta_per_s"])
    q = 2.0 * beta * float(comp["stationary_std"]) ** 2  # q/(2β) = σ²
    out["compass"] = SensorError((Component("gauss_markov", beta, q),), unit="rad")
    pot = sensors.get("potentiometer", {})
    out["potentiometer"] = SensorError((), float(pot.get("white_std", 0.0)) ** 2, dt, unit="rad")
    if sensors.get("gyro"):
        g = sensors["gyro"]
        out["gyro_z"] = _rw_plus_white(g, float(g.get("bias_init", 0.0)), dt, "rad/s")
    return out


def _legacy_truth(err: SensorError, dt: float) -> dict:
    """The flat ``error_truth`` entry (AR(1) at ``dt``) the noise stage is scored against."""
    d = err.at(dt)
    if not err.components:
        return {"model": "white", "a": 0.0, "k2": d.r}
    a, k2 = float(d.Phi[0, 0]), float(d.Qd[0, 0])
    if err.components[0].kind == "random_walk":
        return {"model": "random_walk_plus_white", "a": 1.0, "k2": k2, "white_var": d.r}
    return {"model": "gauss_markov", "a": a, "k2": k2}


def _draw(err: SensorError, n: int, dt: float, seed: int, names: tuple[str, ...]) -> np.ndarray:
    """``err`` drawn with the named streams (one per component, then the white part)."""
    return err.simulate(n, dt, [stream(seed, s) for s in names])


#: The noise streams of the five navigation sensors: per component, then the white part.
NAV_SENSOR_STREAMS = {
    "accel_x": ("accel_x_bias", "accel_x_white"),  # (19)–(20), (34)–(35)
    "accel_y": ("accel_y_bias", "accel_y_white"),
    "tachometer": ("tachometer", "tachometer_white"),  # (36), (43)
    "compass": ("compass", "compass_white"),  # (44)–(45)
    "potentiometer": ("potentiometer",),
}


def _nav_true_values(truth: Mapping[str, np.ndarray], sensors: Mapping) -> dict[str, np.ndarray]:
    """What the five navigation sensors measure without noise (their constant errors in)."""
    scale = float(sensors["tachometer"].get("scale_error", 0.0))
    pot = sensors.get("potentiometer", {})
    off, gain = float(pot.get("offset_rad", 0.0)), float(pot.get("gain_error", 0.0))
    return {
        "accel_x": np.asarray(truth["accel_x"], float),
        "accel_y": np.asarray(truth["accel_y"], float),
        "tachometer": (1.0 + scale) * np.asarray(truth["omega1"], float),
        "compass": np.asarray(truth["theta"], float),
        "potentiometer": (1.0 + gain) * np.asarray(truth["delta"], float) + off,
    }


def redraw_navigation_sensors(
    truth: Mapping[str, np.ndarray], dt: float, sensors: Mapping, seeds
) -> dict[str, np.ndarray]:
    """The five navigation sensors of :func:`apply_sensor_models` for many seeds at once.

    The truth is shared: the noise-free values and the sensor errors are built once,
    each seed's noise is drawn from its own streams (:func:`stream`, the same draws as
    :func:`apply_sensor_models` with that seed) and the runs are stacked.

    Parameters
    ----------
    truth : mapping of ndarray, shape (N,)
        ``accel_x``, ``accel_y`` [m/s²], ``omega1`` [rad/s], ``theta`` [rad],
        ``delta`` [rad].
    dt : float
        Sample time [s].
    sensors : mapping
        The config section ``sensors``.
    seeds : sequence of int, length R

    Returns
    -------
    dict of ndarray, shape (R, N)
        ``accel_x, accel_y, tachometer, compass, potentiometer``; row i equals
        ``apply_sensor_models(truth, dt, sensors, seeds[i])[0][role]`` to the last bit.
    """
    n = len(truth["omega1"])
    errs = sim_sensor_errors(sensors, dt)
    true_value = _nav_true_values(truth, sensors)
    out = {}
    for role, names in NAV_SENSOR_STREAMS.items():
        draws = np.stack([_draw(errs[role], n, dt, int(s), names) for s in seeds])
        out[role] = true_value[role][None, :] + draws
    return out


def apply_sensor_models(
    truth: Mapping[str, np.ndarray], dt: float, sensors: Mapping, seed: int
) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
    """Draw the sensor outputs from sampled truth.

    Parameters
    ----------
    truth : mapping of ndarray, shape (N,)
        Must hold ``accel_x``, ``accel_y`` (true specific force) [m/s²], ``omega1``
        [rad/s], ``theta`` [rad], ``delta`` [rad]; optionally ``drive_current``,
        ``steer_current`` [A] and ``yaw_rate`` [rad/s] (for the gyroscope).
    dt : float
        Sample time [s].
    sensors : mapping
        The config section ``sensors`` (see ``config/config.yaml``).
    seed : int
        Seed of the run.

    Returns
    -------
    measured : dict of ndarray
        ``accel_x, accel_y, tachometer, compass, potentiometer``, ``gyro_z`` when the
        section ``gyro`` is given, and, where the truth has them, ``drive_current,
        steer_current``.
    error_truth : dict of dict
        The true error models at this sample time: the flat AR(1) form (``model``,
        ``a``, ``k2``, …) the noise stage is scored against, plus ``sensor_error``
        (:meth:`SensorError.to_dict`) and the declared constant errors
        (``scale_error``, ``offset_rad``, ``gain_error``).
    """
    n = len(truth["omega1"])
    errs = sim_sensor_errors(sensors, dt)
    out: dict[str, np.ndarray] = {}
    streams = {**NAV_SENSOR_STREAMS, "gyro_z": ("gyro_z_bias", "gyro_z_white")}
    scale = float(sensors["tachometer"].get("scale_error", 0.0))
    pot = sensors.get("potentiometer", {})
    off, gain = float(pot.get("offset_rad", 0.0)), float(pot.get("gain_error", 0.0))
    true_value = _nav_true_values(truth, sensors)
    if "gyro_z" in errs:
        if "yaw_rate" not in truth:
            raise KeyError("apply_sensor_models: the gyro needs truth['yaw_rate']")
        s_g = float(sensors["gyro"].get("scale_error", 0.0))
        true_value["gyro_z"] = (1.0 + s_g) * np.asarray(truth["yaw_rate"], float)
    etruth: dict[str, dict] = {}
    for role, err in errs.items():
        out[role] = true_value[role] + _draw(err, n, dt, seed, streams[role])
        etruth[role] = {**_legacy_truth(err, dt), "sensor_error": err.to_dict()}
    etruth["tachometer"]["scale_error"] = scale
    if "gyro_z" in etruth:
        etruth["gyro_z"]["scale_error"] = float(sensors["gyro"].get("scale_error", 0.0))
    etruth["potentiometer"].update({"offset_rad": off, "gain_error": gain})
    if sensors.get("magnetometer"):
        out.update(_magnetometer(truth, sensors["magnetometer"], seed))
    if sensors.get("gnss"):
        out.update(_gnss(truth, dt, sensors["gnss"], seed))
    for motor in ("drive", "steer"):
        key = f"{motor}_current"
        if key in truth:
            std = float(sensors["current"][motor]["white_std"])
            out[key] = np.asarray(truth[key]) + std * stream(seed, key).standard_normal(
                len(truth[key])
            )
    return out, etruth


def _magnetometer(truth: Mapping, sec: Mapping, seed: int) -> dict[str, np.ndarray]:
    """``mag_x``, ``mag_y`` [T] of the module docstring's magnetometer."""
    th = np.asarray(truth["theta"], float)
    phi = 0.5 * np.pi - float(sec.get("declination_rad", 0.0))
    B = float(sec["field_T"])
    mb = np.column_stack([B * np.cos(phi - th), B * np.sin(phi - th)])  # R(θ)ᵀ m_n
    S = np.asarray(sec.get("soft_iron", [[1.0, 0.0], [0.0, 1.0]]), float)
    b = np.asarray(sec.get("hard_iron", [0.0, 0.0]), float)
    std = float(sec.get("white_std", 0.0))
    m = mb @ S.T + b
    for j, ax in enumerate(("x", "y")):
        m[:, j] += std * stream(seed, f"mag_{ax}").standard_normal(th.size)
    return {"mag_x": m[:, 0], "mag_y": m[:, 1]}


def _gnss(truth: Mapping, dt: float, sec: Mapping, seed: int) -> dict[str, np.ndarray]:
    """``gnss_x``, ``gnss_y`` [m], ``gnss_var`` [m²] of the module docstring's GNSS."""
    n = len(truth["x"])
    every = max(1, int(round(1.0 / (float(sec["rate_hz"]) * dt))))
    std = float(sec["std_m"])
    out = {}
    for ax in ("x", "y"):
        v = np.full(n, np.nan)
        e = std * stream(seed, f"gnss_{ax}").standard_normal(n)
        v[::every] = np.asarray(truth[ax], float)[::every] + e[::every]
        out[f"gnss_{ax}"] = v
    out["gnss_var"] = np.where(np.isfinite(out["gnss_x"]), std * std, np.nan)
    return out
