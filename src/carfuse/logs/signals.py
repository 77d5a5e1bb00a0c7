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

__all__ = ["Signal", "check_signal", "make_signal"]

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
