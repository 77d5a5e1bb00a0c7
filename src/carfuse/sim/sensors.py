r"""Sensor error models of SPEC §6, applied to sampled ground truth.

Each sensor's error is a small linear stochastic process, drawn with its own
``numpy.random.Generator`` stream so that changing one sensor's settings does not
change the noise drawn for another.

Accelerometer (19)–(20), (34)–(35)
    :math:`a_m = a + b + w`, with a random-walk bias :math:`b_{k+1} = b_k + σ_b \sqrt{Δt}\, n_k`
    (``bias_rw_density`` :math:`σ_b` [m/s²/√s], initial ``bias_init`` [m/s²]) and white
    noise :math:`w` of standard deviation ``white_std`` [m/s²] per sample.
Tachometer (36), (43)
    :math:`ω_m = ω_1 + d`, first-order Gauss–Markov (AR(1)) error
    :math:`d_k = a\, d_{k-1} + k\, n_k` with ``a`` and ``k2`` = :math:`k^2` given at the
    reference sample time ``reference_dt_s``; for another sample time Δt the same
    continuous process is used: :math:`a_{Δt} = a^{Δt/T_{ref}}` and the stationary
    variance :math:`k^2/(1-a^2)` is kept. The first sample is drawn from the stationary
    distribution.
Compass (44)–(45)
    :math:`θ_m = θ + d_c`, Gauss–Markov with ``beta_per_s`` (:math:`β = 1` in (45)) and
    stationary standard deviation ``stationary_std`` [rad].
Potentiometer
    :math:`δ_m = δ + w`, ``white_std`` [rad] (the paper takes it as error-free: 0).
Motor current sensors
    white noise ``white_std`` [A]; voltages are the commanded (known) inputs.
"""

from __future__ import annotations

import zlib
from collections.abc import Mapping

import numpy as np

__all__ = [
    "stream",
    "gauss_markov",
    "random_walk",
    "gm_discrete",
    "apply_sensor_models",
]


def stream(seed: int, name: str) -> np.random.Generator:
    """An independent generator for the named noise stream of a seeded run.

    ``PCG64`` seeded by ``[seed, crc32(name)]``: deterministic, and independent of the
    order in which streams are created.
    """
    return np.random.default_rng([int(seed), zlib.crc32(name.encode())])


def gm_discrete(a_ref: float, k2_ref: float, dt_ref: float, dt: float) -> tuple[float, float]:
    """AR(1) coefficients at sample time ``dt`` of a GM process given at ``dt_ref``.

    Returns
    -------
    a, k2 : float
        Pole and driving-noise variance at ``dt`` with the same stationary variance.
    """
    if not 0.0 <= a_ref < 1.0:
        raise ValueError(f"Gauss-Markov pole a must be in [0, 1), got {a_ref}")
    var = k2_ref / (1.0 - a_ref**2)
    a = a_ref ** (dt / dt_ref) if a_ref > 0 else 0.0
    return a, var * (1.0 - a**2)


def gauss_markov(rng: np.random.Generator, n: int, a: float, k2: float) -> np.ndarray:
    """Stationary AR(1) series ``d_k = a d_{k-1} + k n_k`` (32), shape (n,)."""
    k = np.sqrt(k2)
    e = rng.standard_normal(n)
    d = np.empty(n)
    d[0] = e[0] * k / np.sqrt(1.0 - a * a)
    for i in range(1, n):
        d[i] = a * d[i - 1] + k * e[i]
    return d


def random_walk(rng: np.random.Generator, n: int, step_std: float, x0: float = 0.0) -> np.ndarray:
    """Random walk ``x_{k+1} = x_k + step_std n_k`` starting at ``x0``, shape (n,)."""
    steps = rng.standard_normal(n) * step_std
    steps[0] = 0.0
    return x0 + np.cumsum(steps)


def apply_sensor_models(
    truth: Mapping[str, np.ndarray], dt: float, sensors: Mapping, seed: int
) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
    """Draw the sensor outputs from sampled truth.

    Parameters
    ----------
    truth : mapping of ndarray, shape (N,)
        Must hold ``accel_x``, ``accel_y`` (true specific force) [m/s²], ``omega1``
        [rad/s], ``theta`` [rad], ``delta`` [rad]; optionally ``drive_current``,
        ``steer_current`` [A].
    dt : float
        Sample time [s].
    sensors : mapping
        The config section ``sensors`` (see ``config/config.yaml``).
    seed : int
        Seed of the run.

    Returns
    -------
    measured : dict of ndarray
        ``accel_x, accel_y, tachometer, compass, potentiometer`` and, where the truth
        has them, ``drive_current, steer_current``.
    error_truth : dict of dict
        The true error-model parameters at this sample time (for scoring the noise
        stage): ``{"tachometer": {"a", "k2"}, "compass": {"a", "k2"}, "accel_x": ...}``.
    """
    n = len(truth["omega1"])
    out: dict[str, np.ndarray] = {}
    etruth: dict[str, dict] = {}
    acc = sensors["accelerometer"]
    for ax in ("x", "y"):
        b = random_walk(
            stream(seed, f"accel_{ax}_bias"),
            n,
            float(acc["bias_rw_density"]) * np.sqrt(dt),
            float(acc["bias_init"][ax]),
        )
        w = stream(seed, f"accel_{ax}_white").standard_normal(n) * float(acc["white_std"])
        out[f"accel_{ax}"] = np.asarray(truth[f"accel_{ax}"]) + b + w  # (19)–(20), (34)–(35)
        etruth[f"accel_{ax}"] = {
            "model": "random_walk_plus_white",
            "a": 1.0,
            "k2": float(acc["bias_rw_density"]) ** 2 * dt,
            "white_var": float(acc["white_std"]) ** 2,
        }
    tach = sensors["tachometer"]
    a, k2 = gm_discrete(float(tach["a"]), float(tach["k2"]), float(tach["reference_dt_s"]), dt)
    out["tachometer"] = np.asarray(truth["omega1"]) + gauss_markov(
        stream(seed, "tachometer"), n, a, k2
    )  # (36), (43)
    etruth["tachometer"] = {"model": "gauss_markov", "a": a, "k2": k2}
    comp = sensors["compass"]
    ac = float(np.exp(-float(comp["beta_per_s"]) * dt))
    k2c = float(comp["stationary_std"]) ** 2 * (1.0 - ac**2)
    out["compass"] = np.asarray(truth["theta"]) + gauss_markov(
        stream(seed, "compass"), n, ac, k2c
    )  # (44)–(45)
    etruth["compass"] = {"model": "gauss_markov", "a": ac, "k2": k2c}
    pot_std = float(sensors["potentiometer"]["white_std"])
    out["potentiometer"] = np.asarray(truth["delta"]) + pot_std * stream(
        seed, "potentiometer"
    ).standard_normal(n)
    etruth["potentiometer"] = {"model": "white", "a": 0.0, "k2": pot_std**2}
    for motor in ("drive", "steer"):
        key = f"{motor}_current"
        if key in truth:
            std = float(sensors["current"][motor]["white_std"])
            out[key] = np.asarray(truth[key]) + std * stream(seed, key).standard_normal(
                len(truth[key])
            )
    return out, etruth
