"""The in-memory log: a dict of signals, each a pandas DataFrame (docs/contracts.md).

A signal has columns ``t`` (float64, s since the log's start) and ``value`` (float64,
SI units), and, when it was read from a bag, ``stamp_ns`` (int64, the absolute stamps
the samples came with, ns).  ``stamp_ns`` is a column rather than a DataFrame attribute
because pandas compares attributes with ``==`` when concatenating, which fails for
arrays, and does not slice attributes along with the rows.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from carfuse.logs.errors import SignalError

__all__ = ["PLAUSIBLE_RANGES", "Signal", "check_signal", "make_signal", "plausible_range"]

#: Standard gravity [m/s^2] (the unit of the accelerometer limit).
_G = 9.80665

#: Physical range of each contracts signal (docs/contracts.md): a sample outside is
#: not a measurement of that quantity (a spike, a wrong scale, an uninitialised field)
#: and is an *outlier* to the log policy.  ``None`` bounds come from the policy (the
#: user's declaration about the robot).  Why each bound:
#: accelerometer: 50 g of specific force, beyond any car's (crash sensors aside);
#: compass: a heading, wrapped or unwrapped over ~1600 turns; potentiometer: a
#: steering angle past +-90 deg does not steer; tachometer: ``max_wheel_rate_rad_s``.
PLAUSIBLE_RANGES: dict[str, tuple[float, float] | None] = {
    "accel_x": (-50.0 * _G, 50.0 * _G),
    "accel_y": (-50.0 * _G, 50.0 * _G),
    "compass": (-1.0e4, 1.0e4),
    "potentiometer": (-np.pi / 2, np.pi / 2),
    "tachometer": None,
    # optional roles of the assembled error model: a gyro's full scale (2000 deg/s is
    # the largest MEMS range), a magnetometer's saturation (50 G), a local ENU fix
    # within half the Earth's circumference and a positive variance
    "gyro_z": (-35.0, 35.0),
    "mag_x": (-5.0e-3, 5.0e-3),
    "mag_y": (-5.0e-3, 5.0e-3),
    "gnss_x": (-2.0e7, 2.0e7),
    "gnss_y": (-2.0e7, 2.0e7),
    "gnss_var": (0.0, 1.0e10),
}


def plausible_range(name: str, max_wheel_rate_rad_s: float) -> tuple[float, float] | None:
    """The range of signal ``name`` [SI], or None when it has none (e.g. ``truth_*``).

    Examples
    --------
    >>> plausible_range("tachometer", 1000.0)
    (-1000.0, 1000.0)
    >>> plausible_range("truth_x", 1000.0) is None
    True
    """
    if name not in PLAUSIBLE_RANGES:
        return None
    rng = PLAUSIBLE_RANGES[name]
    return rng if rng is not None else (-float(max_wheel_rate_rad_s), float(max_wheel_rate_rad_s))


#: A signal is a DataFrame with columns ``t``, ``value`` and optionally ``stamp_ns``.
Signal = pd.DataFrame


def make_signal(t: np.ndarray, value: np.ndarray, stamp_ns: np.ndarray | None = None) -> Signal:
    """Build a signal DataFrame.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times (s since the log's start).
    value : array_like, shape (n,)
        Values (SI units).
    stamp_ns : array_like of int, shape (n,), optional
        Absolute stamps (ns).

    Returns
    -------
    Signal
        Columns ``t``, ``value`` (float64) and ``stamp_ns`` (int64) if given.

    Raises
    ------
    SignalError
        If the shapes differ.
    """
    t = np.asarray(t, dtype=np.float64).reshape(-1)
    value = np.asarray(value, dtype=np.float64).reshape(-1)
    if t.shape != value.shape:
        raise SignalError(f"signal: t has {t.size} samples but value has {value.size}")
    data: dict[str, np.ndarray] = {"t": t, "value": value}
    if stamp_ns is not None:
        stamp_ns = np.asarray(stamp_ns, dtype=np.int64).reshape(-1)
        if stamp_ns.shape != t.shape:
            raise SignalError(f"signal: t has {t.size} samples but stamp_ns has {stamp_ns.size}")
        data["stamp_ns"] = stamp_ns
    return pd.DataFrame(data)


def check_signal(name: str, signal: object) -> tuple[np.ndarray, np.ndarray]:
    """Validate a signal and return its ``t`` and ``value`` as float64 arrays.

    Parameters
    ----------
    name : str
        Signal name, for the error message.
    signal : pandas.DataFrame or mapping
        Must have ``t`` and ``value`` of equal length; ``t`` finite.

    Returns
    -------
    t, value : numpy.ndarray of float64, shape (n,)

    Raises
    ------
    SignalError
        Naming the signal and what is wrong.
    """
    if not isinstance(signal, pd.DataFrame | Mapping):
        raise SignalError(
            f"signal {name!r}: expected a DataFrame with columns t, value, "
            f"got {type(signal).__name__}"
        )
    for col in ("t", "value"):
        if col not in signal:
            raise SignalError(f"signal {name!r}: missing column {col!r}")
    try:
        t = np.asarray(signal["t"], dtype=np.float64).reshape(-1)
        value = np.asarray(signal["value"], dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise SignalError(f"signal {name!r}: t and value must be numeric ({exc})") from exc
    if t.shape != value.shape:
        raise SignalError(f"signal {name!r}: t has {t.size} samples but value has {value.size}")
    bad = ~np.isfinite(t)
    if bad.any():
        raise SignalError(
            f"signal {name!r}: t must be finite; sample {int(np.argmax(bad))} is {t[bad][0]!r}"
        )
    return t, value
