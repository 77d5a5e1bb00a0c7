"""Adapters from third-party logs to the signal dict of the contracts (motor identification).

Only what the motor identification needs: the F1TENTH ``coreData.csv`` of the public
FrictionMaps data set (VESC motor controller telemetry), and splitting a jittery log
at its gaps before it is resampled onto a uniform grid.
"""

from __future__ import annotations

import os
from collections.abc import Mapping

import numpy as np
import pandas as pd

from carfuse.ident.motor import IdentificationError, resample_uniform

__all__ = ["load_f1tenth_core", "split_at_gaps", "uniform_segments"]

_CORE_COLUMNS = ("s", "ns", "cM", "DC", "VI")


def _frame(t: np.ndarray, value: np.ndarray, stamp_ns: np.ndarray | None = None) -> pd.DataFrame:
    df = pd.DataFrame({"t": np.asarray(t, float), "value": np.asarray(value, float)})
    if stamp_ns is not None:
        df.attrs["stamp_ns"] = np.asarray(stamp_ns, dtype=np.int64)
    return df


def load_f1tenth_core(path: str | os.PathLike, motor: str = "drive") -> dict[str, pd.DataFrame]:
    """Motor voltage and current of an F1TENTH VESC log (FrictionMaps ``coreData.csv``).

    The CSV has a pandas index column, the ROS stamp ``s`` [s] + ``ns`` [ns], and the
    VESC telemetry: ``cM`` average motor current [A], ``DC`` duty cycle [-1, 1] and
    ``VI`` input (battery) voltage [V]. Conversions:

    * voltage = ``DC * VI`` [V]: the average voltage the bridge applies to the motor;
    * current = ``cM * sign(DC)`` [A]: the VESC firmware reports the motor current
      *sign-corrected so that positive means drawing* (``SIGN(vq) * iq``, "the sign
      represents whether the motor is drawing or generating current"), so for a
      negative duty cycle (this car runs its motor backwards) the current in the
      voltage's sign convention is ``-cM``. At ``DC = 0`` the bridge is off and the
      current is taken as 0 where the sign is undefined.

    The samples stay on their (jittery, about 19 Hz) stamps; resample with
    :func:`uniform_segments` (which also splits at gaps) or
    :func:`carfuse.ident.motor.resample_uniform` before identification.

    Parameters
    ----------
    path : path-like
        ``coreData.csv``.
    motor : str
        Name of the signals (``<motor>_voltage``, ``<motor>_current``).

    Returns
    -------
    dict of DataFrame
        ``<motor>_voltage`` [V] and ``<motor>_current`` [A], columns ``t`` (seconds
        since the first sample) and ``value``; attribute ``stamp_ns`` (absolute ROS
        stamps).

    Raises
    ------
    IdentificationError
        Missing file or column, non-numeric or non-finite values, stamps not
        increasing.
    """
    src = os.fspath(path)
    if not os.path.exists(src):
        raise IdentificationError(f"{src}: file not found")
    try:
        df = pd.read_csv(src)
    except (pd.errors.ParserError, UnicodeDecodeError, ValueError) as exc:
        raise IdentificationError(f"{src}: not a readable CSV ({exc})") from None
    for col in _CORE_COLUMNS:
        if col not in df.columns:
            raise IdentificationError(
                f"{src}: column '{col}' is missing (have {list(df.columns)}); expected an F1TENTH "
                "coreData.csv with s, ns, cM, DC, VI"
            )
    cols = {}
    for col in _CORE_COLUMNS:
        x = pd.to_numeric(df[col], errors="coerce").to_numpy(dtype=float)
        bad = ~np.isfinite(x)
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise IdentificationError(
                f"{src}: column '{col}' has {int(bad.sum())} missing or non-numeric value(s) "
                f"(first at data row {row})"
            )
        cols[col] = x
    stamp = cols["s"].astype(np.int64) * 1_000_000_000 + cols["ns"].astype(np.int64)
    if np.any(np.diff(stamp) <= 0):
        row = int(np.flatnonzero(np.diff(stamp) <= 0)[0]) + 1
        raise IdentificationError(f"{src}: stamps (s, ns) not increasing at data row {row}")
    t = (stamp - stamp[0]) * 1e-9
    volt = cols["DC"] * cols["VI"]
    cur = cols["cM"] * np.sign(cols["DC"])
    return {
        f"{motor}_voltage": _frame(t, volt, stamp),
        f"{motor}_current": _frame(t, cur, stamp),
    }


def split_at_gaps(t: np.ndarray, max_gap_s: float) -> list[slice]:
    """Index ranges of ``t`` between intervals longer than ``max_gap_s``.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Increasing times [s].
    max_gap_s : float
        Longest interval kept inside a segment [s].

    Returns
    -------
    list of slice
        In time order, covering all samples.
    """
    t = np.asarray(t, float)
    cuts = np.flatnonzero(np.diff(t) > max_gap_s) + 1
    edges = np.concatenate([[0], cuts, [t.size]])
    return [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True)]


def uniform_segments(
    signals: Mapping[str, pd.DataFrame],
    motor: str,
    dt: float | None = None,
    max_gap_s: float | None = None,
    source: str = "<signals>",
) -> list[dict[str, pd.DataFrame]]:
    """Split a jittery motor log at its gaps and resample each piece uniformly.

    ``<motor>_voltage`` and ``<motor>_current`` must share their stamps (one VESC
    message carries both). Each gap-free piece is linearly interpolated onto
    ``t0 + k dt`` (:func:`carfuse.ident.motor.resample_uniform`); the voltage is
    therefore not a true zero-order hold on such logs (the identification's ZOH model
    is then an approximation, good when the voltage changes little within ``dt``).

    Parameters
    ----------
    signals : mapping of DataFrame
        Output of :func:`load_f1tenth_core` or another reader.
    motor : str
        Signal prefix.
    dt : float, optional
        Grid step [s]; default the median sample interval.
    max_gap_s : float, optional
        Longer intervals split the log; default ``5 dt``.
    source : str
        Named in error messages.

    Returns
    -------
    list of dict of DataFrame
        One signal dict per segment (``t`` restarting at 0), in time order.
    """
    vn, cn = f"{motor}_voltage", f"{motor}_current"
    for name in (vn, cn):
        if name not in signals:
            raise IdentificationError(
                f"{source}: signal '{name}' is missing (have {sorted(signals)})"
            )
    t = signals[vn]["t"].to_numpy(float)
    tc = signals[cn]["t"].to_numpy(float)
    if t.size != tc.size or np.max(np.abs(t - tc)) > 1e-9:
        raise IdentificationError(f"{source}: '{vn}' and '{cn}' do not share their time stamps")
    if t.size < 2:
        raise IdentificationError(f"{source}: signal '{vn}' has fewer than 2 samples")
    step = float(np.median(np.diff(t))) if dt is None else float(dt)
    gap = 5.0 * step if max_gap_s is None else float(max_gap_s)
    v = signals[vn]["value"].to_numpy(float)
    c = signals[cn]["value"].to_numpy(float)
    out = []
    for sl in split_at_gaps(t, gap):
        if sl.stop - sl.start < 2:
            continue
        grid, r = resample_uniform(
            t[sl], {"v": v[sl], "c": c[sl]}, step, max_gap_s=gap, source=source
        )
        tt = grid - grid[0]
        out.append({vn: _frame(tt, r["v"]), cn: _frame(tt, r["c"])})
    if not out:
        raise IdentificationError(f"{source}: no segment with at least 2 samples")
    return out
