"""Time handling of recorded logs: cleaning stamps, merging topics onto one time base.

A recorded log is a dict of signals (``t``, ``value``, optionally ``stamp_ns``; see
:mod:`carfuse.logs.signals`) whose topics run at different, jittery rates, with the
defects real loggers produce.  This module

* **cleans** each signal under a :class:`CleanPolicy` (:func:`clean_signals`): drops
  non-finite values, duplicated stamps and stamps that jumped far away (a clock reset,
  a message stamped 1970), sorts out-of-order samples, and *counts* every repair in a
  flat ``repairs`` dict (stages put the counts in their metrics as
  ``<stage>.repairs.<what>``).  What it cannot repair honestly -- a stamp jump that
  moves a large part of the log, or anything the policy says is an error -- raises a
  :class:`TimebaseError` naming the source, the signal and what was expected.
* **merges** the topics onto the filter's time base, in one of two ways:

  1. :func:`resample_signals` -- interpolation onto a uniform grid ``t0 + k dt``
     (``linear``, zero-order hold ``zoh`` or ``nearest``).  A grid point that falls
     inside an interval between two samples longer than ``max_gap_s`` gets NaN instead
     of a value bridged across the gap; there is no extrapolation beyond a signal's
     first and last samples.  Suits a fixed-step filter (the paper's ``T``).
  2. :func:`merge_events` -- the event-driven sequence: the sorted union of every
     signal's sample times, one row per distinct time, NaN where a signal has no
     sample at that instant.  Suits a continuous-discrete filter that propagates to
     each row's time and updates with the measurements present (no interpolation at
     all, so no smoothing of jitter into the data).

Which stamps: :func:`carfuse.logs.read_signals` takes the header stamps by default
(when the sensor took the sample) and the MCAP log time with the topic-map switch
``stamp: log`` (when the logger received it); :func:`stamp_delays` measures the
difference per topic so the choice can be made on evidence.  A constant offset
between the clocks of two topics is corrected with the topic map's
``clock_offset_s`` (added to that topic's stamps).  Several bags of one recording (a
rosbag2 folder of split files) are read as one log by :func:`read_log`.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pandas as pd

from carfuse.logs.errors import LogError
from carfuse.logs.signals import make_signal, plausible_range

__all__ = [
    "DEFAULT_POLICY",
    "REPAIR_KEYS",
    "CleanPolicy",
    "TimebaseError",
    "bag_files",
    "clean_rows",
    "clean_signals",
    "common_span",
    "find_gaps",
    "find_still_segments",
    "mark_gaps",
    "merge_events",
    "read_clean_log",
    "read_log",
    "resample_signals",
    "stamp_delays",
    "table_to_signals",
    "uniform_segments",
]

_log = logging.getLogger("carfuse.logs.timebase")

#: Keys of the ``repairs`` dict, always all present (so metric keys do not come and go).
REPAIR_KEYS = (
    "nonfinite",  # samples dropped: value (or time) NaN or infinite
    "duplicates",  # samples dropped: same stamp as the previous sample
    "non_monotonic",  # samples found earlier than their predecessor (then sorted)
    "stamp_outliers",  # samples dropped: stamp farther than max_jump_s from the median
    "gaps",  # intervals longer than the gap threshold (flagged, not filled)
    "outliers",  # samples dropped: value outside the signal's physical range
)


class TimebaseError(LogError):
    """A log's time stamps cannot be used or repaired under the policy (names the signal)."""


@dataclass(frozen=True)
class CleanPolicy:
    """What :func:`clean_signals` does with each defect.

    Attributes
    ----------
    nonfinite : {"drop", "error"}
        Samples whose value or time is NaN/inf.
    duplicates : {"drop", "keep", "error"}
        Samples with the same stamp as the previous one (after sorting); ``drop`` keeps
        the first of each run (the first message received).
    non_monotonic : {"sort", "error"}
        Samples stamped earlier than their predecessor in recording order; ``sort``
        reorders them (stable).  Bags read by :func:`carfuse.logs.read_signals` are
        already sorted; their count comes from the frame attribute ``n_unsorted``.
    stamp_jumps : {"drop", "error"}
        Samples cut off from the rest by stamp jumps (a clock reset, an uninitialised
        stamp, one row an hour off; see ``max_jump_s``).  ``drop`` removes them when
        they are at most ``max_drop_fraction`` of the signal; more than that is a
        clock change of a large part of the log, which no rule can undo: an error.
    max_jump_s : float or None
        Threshold of a stamp jump [s]: consecutive stamps (recording order) farther
        apart split the log into pieces; a piece of at most ``max_drop_fraction`` of
        the samples is dropped as outliers, a step back or a step forward longer than
        the data around it is a clock change (an error), a shorter step forward a gap.
        None (default): 1 s or 20 median sample intervals, whichever is longer (a
        logger's pause is a gap, not a jump; see ``gaps``).
    max_drop_fraction : float
        Largest fraction of a signal's samples ``stamp_jumps: drop`` may remove (at
        least one sample).
    gaps : {"flag", "error"}
        Intervals longer than the gap threshold: counted (and left for
        :func:`resample_signals` to flag as NaN), or an error.
    max_gap_s : float or None
        Gap threshold [s]; None: ``gap_factor`` times the signal's median interval.
    gap_factor : float
        See ``max_gap_s``.
    outliers : {"drop", "error"}
        Samples outside their signal's physical range
        (:data:`carfuse.logs.signals.PLAUSIBLE_RANGES`): dropped (never fed to a
        filter) or an error.
    max_wheel_rate_rad_s : float
        The tachometer's range [rad/s], the user's declaration about the robot.
        Default 1000 rad/s: a 5 cm wheel at 50 m/s.
    truncated_rows : {"drop", "error"}
        A CSV's last row cut by an interrupted write
        (:func:`carfuse.logs.csv_import.truncated_last_row`): dropped and counted as
        ``import.<name>.repairs.truncated``, or an error.
    """

    nonfinite: str = "drop"
    duplicates: str = "drop"
    non_monotonic: str = "sort"
    stamp_jumps: str = "drop"
    max_jump_s: float | None = None
    max_drop_fraction: float = 0.01
    gaps: str = "flag"
    max_gap_s: float | None = None
    gap_factor: float = 5.0
    outliers: str = "drop"
    max_wheel_rate_rad_s: float = 1000.0
    truncated_rows: str = "drop"

    _CHOICES: ClassVar[dict[str, tuple[str, ...]]] = {
        "nonfinite": ("drop", "error"),
        "duplicates": ("drop", "keep", "error"),
        "non_monotonic": ("sort", "error"),
        "stamp_jumps": ("drop", "error"),
        "gaps": ("flag", "error"),
        "outliers": ("drop", "error"),
        "truncated_rows": ("drop", "error"),
    }

    def __post_init__(self) -> None:
        for key, allowed in self._CHOICES.items():
            if getattr(self, key) not in allowed:
                raise TimebaseError(
                    f"log_policy.{key}: expected one of {list(allowed)}, got {getattr(self, key)!r}"
                )
        for key in ("max_jump_s", "gap_factor", "max_wheel_rate_rad_s"):
            v = getattr(self, key)
            if v is None and key == "max_jump_s":
                continue
            if (
                isinstance(v, bool)
                or not isinstance(v, int | float)
                or not (v > 0 and math.isfinite(v))
            ):
                raise TimebaseError(f"log_policy.{key}: expected a finite number > 0, got {v!r}")
        f = self.max_drop_fraction
        if isinstance(f, bool) or not isinstance(f, int | float) or not 0 <= f <= 1:
            raise TimebaseError(f"log_policy.max_drop_fraction: expected 0..1, got {f!r}")
        g = self.max_gap_s
        if g is not None and (isinstance(g, bool) or not isinstance(g, int | float) or g <= 0):
            raise TimebaseError(f"log_policy.max_gap_s: expected a number > 0 or null, got {g!r}")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | CleanPolicy | None) -> CleanPolicy:
        """Build from a config mapping (config key ``log_policy``); None gives the defaults."""
        if d is None:
            return cls()
        if isinstance(d, CleanPolicy):
            return d
        if not isinstance(d, Mapping):
            raise TimebaseError(f"log_policy: expected a mapping, got {type(d).__name__}")
        known = {f.name for f in fields(cls) if not f.name.startswith("_")}
        unknown = sorted(set(d) - known)
        if unknown:
            raise TimebaseError(f"log_policy: unknown key(s) {unknown}; allowed: {sorted(known)}")
        return cls(**dict(d))

    def as_dict(self) -> dict[str, Any]:
        """The policy as a plain mapping (for provenance)."""
        return {k: v for k, v in asdict(self).items() if not k.startswith("_")}


#: The policy used when none is given (see :class:`CleanPolicy` for each default).
DEFAULT_POLICY = CleanPolicy()


def _empty_repairs() -> dict[str, int]:
    return dict.fromkeys(REPAIR_KEYS, 0)


def clean_rows(
    t: np.ndarray,
    values: Mapping[str, np.ndarray],
    policy: CleanPolicy | Mapping[str, Any] | None = None,
    *,
    stamp_ns: np.ndarray | None = None,
    n_unsorted: int | None = None,
    what: str = "<signal>",
    valid_range: tuple[float, float] | None = None,
) -> tuple[np.ndarray, dict[str, int]]:
    """Clean the rows of one time series carrying one or several values per sample.

    The core of :func:`clean_signals`; the CSV importer uses it directly for the
    columns of one file that share one message (a row is dropped for all of them).

    Parameters
    ----------
    t : ndarray, shape (n,)
        Sample times [s] in recording order (relative or absolute).
    values : mapping of str to ndarray, shape (n,)
        The values of each row.
    policy : CleanPolicy or mapping, optional
        Default :data:`DEFAULT_POLICY`.
    stamp_ns : ndarray of int64, shape (n,), optional
        Absolute stamps [ns]; when given they decide order, duplicates and jumps
        exactly (a float ``t`` of epoch seconds resolves only ~0.2 us).
    n_unsorted : int, optional
        Out-of-order count already known (bags are sorted by the reader, which
        records the count); None: counted here.
    what : str
        Named in error messages (``file: signal``).
    valid_range : (float, float), optional
        Physical range of every value; finite values outside are ``outliers``.

    Returns
    -------
    keep : ndarray of int, shape (m,)
        Indices of the rows to keep, in the cleaned (sorted) order.
    repairs : dict of str to int
        Counts per :data:`REPAIR_KEYS`.

    Raises
    ------
    TimebaseError
        A defect whose policy is ``error``, or stamp jumps beyond ``max_drop_fraction``.
    """
    p = CleanPolicy.from_dict(policy)
    rep = _empty_repairs()
    t = np.asarray(t, dtype=np.float64).reshape(-1)
    n = t.size
    key = np.asarray(stamp_ns, dtype=np.int64).reshape(-1) if stamp_ns is not None else None
    if key is not None and key.size != n:
        raise TimebaseError(f"{what}: stamp_ns has {key.size} samples but t has {n}")
    # 1. Non-finite values or times.
    idx = _drop_nonfinite(t, values, p, what, rep)
    # 1b. Values outside the physical range (a spike of 1e30, a wrong scale).
    if valid_range is not None and idx.size:
        idx = _drop_outliers(idx, values, valid_range, p, what, rep)
    # 2. Stamp jumps: runs of samples cut off from the rest by a step beyond max_jump_s.
    if idx.size > 1:
        k = key[idx] if key is not None else t[idx]
        jump = _jump_threshold(k, p, key is not None)
        drop = _stamp_jumps(k, jump, p, what, idx, key is not None)
        if drop.any():
            rep["stamp_outliers"] = int(drop.sum())
            idx = idx[~drop]
    # 3. Order.
    idx, order_key = _sort_rows(
        idx, key[idx] if key is not None else t[idx], n_unsorted, p, what, rep
    )
    # 4. Duplicated stamps.
    idx = _drop_duplicates(idx, order_key, p, what, rep)
    # 5. Gaps (counted, never filled).
    if idx.size < 2:
        return idx, rep
    tt = t[idx] if key is None else (key[idx] - key[idx][0]).astype(np.float64) / 1e9
    _count_gaps(tt, p, what, rep)
    return idx, rep


def _drop_nonfinite(t, values, p: CleanPolicy, what: str, rep: dict[str, int]) -> np.ndarray:
    """Indices of the rows with finite time and values; ``rep["nonfinite"]`` counts the rest.

    Raises :class:`TimebaseError` on a column of the wrong length, or on a non-finite
    row when ``p.nonfinite`` is ``error``.
    """
    n = t.size
    idx = np.arange(n)
    ok = np.isfinite(t)
    for name, v in values.items():
        v = np.asarray(v, dtype=np.float64).reshape(-1)
        if v.size != n:
            raise TimebaseError(f"{what}: column {name!r} has {v.size} samples but t has {n}")
        ok &= np.isfinite(v)
    n_bad = int(n - ok.sum())
    if n_bad:
        if p.nonfinite == "error":
            first = int(np.flatnonzero(~ok)[0])
            raise TimebaseError(
                f"{what}: {n_bad} sample(s) with a NaN or infinite value or time (first at "
                f"sample {first}); expected finite numbers (log_policy.nonfinite: error)"
            )
        rep["nonfinite"] = n_bad
        idx = idx[ok]
    return idx


def _drop_outliers(idx, values, valid_range, p: CleanPolicy, what: str, rep) -> np.ndarray:
    """``idx`` without the rows with a value outside ``valid_range`` (``rep["outliers"]``)."""
    lo, hi = valid_range
    out = np.zeros(idx.size, dtype=bool)
    for v in values.values():
        vv = np.asarray(v, dtype=np.float64).reshape(-1)[idx]
        out |= (vv < lo) | (vv > hi)
    n_out = int(out.sum())
    if not n_out:
        return idx
    j = int(idx[np.flatnonzero(out)[0]])
    if p.outliers == "error":
        raise TimebaseError(
            f"{what}: {n_out} sample(s) outside the physical range [{lo:g}, {hi:g}] "
            f"(first at sample {j}); expected values in range (log_policy.outliers: "
            "error)"
        )
    rep["outliers"] = n_out
    return idx[~out]


def _sort_rows(idx, order_key, n_unsorted, p: CleanPolicy, what: str, rep):
    """``idx`` and ``order_key`` (stamps of the rows) sorted, stably, by stamp.

    Samples stamped earlier than their predecessor are counted (``n_unsorted`` when
    the reader already knows) in ``rep["non_monotonic"]``, or refused by the policy.
    """
    if n_unsorted is None:
        n_back = int(np.count_nonzero(np.diff(order_key) < 0))
    else:
        n_back = int(n_unsorted)
    if n_back:
        if p.non_monotonic == "error":
            j = int(np.flatnonzero(np.diff(order_key) < 0)[0]) if n_unsorted is None else -1
            at = f" (first at sample {int(idx[j + 1])})" if j >= 0 else ""
            raise TimebaseError(
                f"{what}: {n_back} sample(s) stamped earlier than their predecessor{at}; "
                "expected increasing stamps (log_policy.non_monotonic: error)"
            )
        rep["non_monotonic"] = n_back
    srt = np.argsort(order_key, kind="stable")
    return idx[srt], order_key[srt]


def _drop_duplicates(idx, order_key, p: CleanPolicy, what: str, rep) -> np.ndarray:
    """``idx`` (sorted by ``order_key``) without the rows that repeat the previous stamp.

    As the policy says: dropped and counted in ``rep["duplicates"]``, kept, or refused.
    """
    dup = np.concatenate([[False], np.diff(order_key) == 0]) if idx.size else np.zeros(0, bool)
    n_dup = int(dup.sum())
    if n_dup:
        if p.duplicates == "error":
            j = int(np.flatnonzero(dup)[0])
            raise TimebaseError(
                f"{what}: {n_dup} sample(s) repeat the previous stamp (first at sample "
                f"{int(idx[j])}); expected one sample per stamp (log_policy.duplicates: error)"
            )
        if p.duplicates == "drop":
            rep["duplicates"] = n_dup
            idx = idx[~dup]
    return idx


def _count_gaps(tt: np.ndarray, p: CleanPolicy, what: str, rep) -> None:
    """Count the intervals of ``tt`` [s] longer than the gap threshold (``rep["gaps"]``)."""
    d = np.diff(tt)
    if not d.size:
        return
    thr = _gap_threshold(d, p.max_gap_s, p.gap_factor)
    big = d > thr
    n_gap = int(big.sum())
    if n_gap:
        j = int(np.flatnonzero(big)[0])
        if p.gaps == "error":
            raise TimebaseError(
                f"{what}: {n_gap} gap(s) longer than {thr:.4g} s (first: {d[j]:.4g} s after "
                f"t = {tt[j]:.6g} s from the signal's first sample); expected continuous "
                "sampling (log_policy.gaps: error)"
            )
        rep["gaps"] = n_gap


#: A step forward longer than this many times the recorded data's own span is a clock
#: change, not a pause: a logger that recorded 10 s does not pause for 100 s, while an
#: hour's or a year's offset (a clock set mid-log) is far beyond it.
_CLOCK_FACTOR = 10.0


def _jump_threshold(k: np.ndarray, p: CleanPolicy, is_ns: bool) -> float:
    """``max_jump_s`` (in the units of ``k``); None: max(1 s, 20 median intervals)."""
    if p.max_jump_s is not None:
        thr = float(p.max_jump_s)
    else:
        d = np.abs(np.diff(k.astype(np.float64) / (1e9 if is_ns else 1.0)))
        pos = d[d > 0]
        thr = max(1.0, 20.0 * float(np.median(pos))) if pos.size else 1.0
    return thr * 1e9 if is_ns else thr


def _stamp_jumps(
    k: np.ndarray, thr: float, p: CleanPolicy, what: str, idx: np.ndarray, is_ns: bool
) -> np.ndarray:
    """Which samples (in recording order) a stamp jump cut off; raise for a clock change.

    The recording is split where consecutive stamps differ by more than ``thr``.  A
    piece of at most ``max_drop_fraction`` of the samples (at least one) is an outlier
    (a stamp from an unset clock, one row an hour off): dropped.  What remains must
    be one recording: a step back by more than ``thr`` (a clock reset), or a step
    forward longer than all the data around it (a clock change, not a pause of the
    logger), is an error; a shorter step forward is a gap (counted later).
    """
    n = k.size
    kf = k.astype(np.float64)
    cuts = np.flatnonzero(np.abs(np.diff(kf)) > thr) + 1
    drop = np.zeros(n, dtype=bool)
    if not cuts.size:
        return drop
    unit = 1e9 if is_ns else 1.0
    small = max(1, int(p.max_drop_fraction * n))
    bounds = np.concatenate([[0], cuts, [n]])
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        if b - a <= small:
            drop[a:b] = True
    n_drop = int(drop.sum())
    kept = kf[~drop]
    steps = np.diff(kept)
    span = float(np.sum(np.abs(steps[np.abs(steps) <= thr]))) if steps.size else 0.0
    bad = np.flatnonzero((steps < -thr) | (steps > max(thr, _CLOCK_FACTOR * span)))
    if p.stamp_jumps == "error" and n_drop:
        j = int(np.flatnonzero(drop)[0])
        raise TimebaseError(
            f"{what}: {n_drop} of {n} sample(s) cut off by stamp jumps of more than "
            f"{thr / unit:g} s (first: sample {int(idx[j])}); expected stamps of one "
            "recording (log_policy.stamp_jumps: error)"
        )
    if n_drop > small or bad.size or n_drop == n:
        if bad.size:
            j = int(bad[0])
            after = int(kept.size - j - 1)
            step = steps[j] / unit
            detail = f"{min(after, kept.size - after)} of {n} sample(s) lie across a stamp "
            detail += f"jump of {step:+.6g} s (after {j + 1} samples)"
        else:
            detail = f"{n_drop} of {n} sample(s) lie in pieces cut off by jumps > {thr / unit:g} s"
        raise TimebaseError(
            f"{what}: {detail}; expected stamps of one recording. That is a clock change, "
            "not an outlier or a pause of the logger: fix the clock (topic map "
            "clock_offset_s) or cut the log (log_policy.max_jump_s, import crop_s)"
        )
    return drop


def _gap_threshold(d: np.ndarray, max_gap_s: float | None, gap_factor: float) -> float:
    if max_gap_s is not None:
        return float(max_gap_s)
    pos = d[d > 0]
    return gap_factor * float(np.median(pos)) if pos.size else math.inf


def _add(total: dict[str, int], part: Mapping[str, int]) -> None:
    for k, v in part.items():
        total[k] = total.get(k, 0) + int(v)


def clean_signals(
    signals: Mapping[str, pd.DataFrame],
    policy: CleanPolicy | Mapping[str, Any] | None = None,
    *,
    source: str = "<signals>",
    detail: dict[str, dict[str, int]] | None = None,
) -> tuple[dict[str, pd.DataFrame], dict[str, int]]:
    """Repair the time stamps and values of each signal under ``policy``.

    In order, per signal: drop non-finite samples; drop values outside the signal's
    physical range (:data:`carfuse.logs.signals.PLAUSIBLE_RANGES`); drop pieces cut
    off by stamp jumps (bounded by ``max_drop_fraction``); sort (stable); drop
    repeated stamps (keeping the first); count gaps.  See
    :class:`CleanPolicy` for the choices and defaults.

    Parameters
    ----------
    signals : mapping of str to DataFrame
        Columns ``t`` [s], ``value``, optionally ``stamp_ns`` (used for ordering and
        duplicate detection when present: exact integers).  A frame attribute
        ``n_unsorted`` (set by :func:`carfuse.logs.read_signals`) gives the
        out-of-order count of a bag, whose rows the reader has already sorted.
    policy : CleanPolicy or mapping, optional
        Config key ``log_policy``; default :data:`DEFAULT_POLICY`.
    source : str
        The log (file) named in error messages.
    detail : dict, optional
        If given, filled with the repairs per signal (``name -> repairs``).

    Returns
    -------
    cleaned : dict of str to DataFrame
        Same columns and ``attrs``; a fresh index.
    repairs : dict of str to int
        Total count per repair over all signals; every key of :data:`REPAIR_KEYS`.

    Raises
    ------
    TimebaseError
        Naming ``source``, the signal, and what was expected.
    """
    p = CleanPolicy.from_dict(policy)
    total = _empty_repairs()
    out: dict[str, pd.DataFrame] = {}
    for name, df in signals.items():
        if not isinstance(df, pd.DataFrame) or "t" not in df or "value" not in df:
            raise TimebaseError(
                f"{source}: signal {name!r}: expected a DataFrame with columns t, value"
            )
        stamp = df["stamp_ns"].to_numpy(np.int64) if "stamp_ns" in df else None
        n_uns = df.attrs.get("n_unsorted")
        keep, rep = clean_rows(
            df["t"].to_numpy(np.float64),
            {"value": df["value"].to_numpy(np.float64)},
            p,
            stamp_ns=stamp,
            n_unsorted=n_uns,
            what=f"{source}: signal {name!r}",
            valid_range=plausible_range(name, p.max_wheel_rate_rad_s),
        )
        new = df.iloc[keep].reset_index(drop=True)
        new.attrs = dict(df.attrs)
        new.attrs["n_unsorted"] = 0
        out[name] = new
        _add(total, rep)
        if detail is not None:
            detail[name] = rep
        if any(rep.values()):
            _log.info("%s: signal %s: repairs %s", source, name, rep)
    return out, total


def mark_gaps(
    signals: Mapping[str, pd.DataFrame],
    policy: CleanPolicy | Mapping[str, Any] | None = None,
    *,
    source: str = "<signals>",
) -> tuple[dict[str, pd.DataFrame], list[tuple[str, float, float]]]:
    """Fill each gap of each (cleaned) signal with NaN samples, so nothing bridges it.

    A consumer that interpolates between samples (the navigation's alignment, a
    resampler) then finds NaN inside the gap -- a missing measurement -- instead of a
    value drawn across it.  The NaN samples sit on the signal's median interval
    inside the gap; the gap threshold is the policy's (``max_gap_s`` or ``gap_factor``
    median intervals).

    Returns
    -------
    marked : dict of str to DataFrame
        Columns ``t``, ``value`` (and ``stamp_ns`` when present); ``attrs`` kept.
    gaps : list of (signal, start, end)
        Each gap [s] (the samples on either side).
    """
    p = CleanPolicy.from_dict(policy)
    out: dict[str, pd.DataFrame] = {}
    found: list[tuple[str, float, float]] = []
    for name, df in signals.items():
        t = df["t"].to_numpy(np.float64)
        d = np.diff(t)
        if d.size == 0:
            out[name] = df
            continue
        thr = _gap_threshold(d, p.max_gap_s, p.gap_factor)
        step = float(np.median(d[d > 0])) if np.any(d > 0) else thr
        holes = np.flatnonzero(d > thr)
        if not holes.size:
            out[name] = df
            continue
        # strictly inside the gap, at least half a step from the sample that ends it
        fill_t = [t[j] + step * np.arange(1, int(np.floor(d[j] / step - 0.5)) + 1) for j in holes]
        fill = np.concatenate(fill_t) if fill_t else np.zeros(0)
        extra = pd.DataFrame({"t": fill, "value": np.full(fill.size, np.nan)})
        if "stamp_ns" in df:
            t0 = int(df["stamp_ns"].iloc[0]) - int(round(t[0] * 1e9))
            extra["stamp_ns"] = (t0 + np.round(fill * 1e9)).astype(np.int64)
        new = pd.concat([df[list(extra.columns)], extra], ignore_index=True)
        new = new.sort_values("t", kind="stable").reset_index(drop=True)
        new.attrs = dict(df.attrs)
        out[name] = new
        for j in holes:
            found.append((name, float(t[j]), float(t[j + 1])))
            _log.warning(
                "%s: signal %s: gap of %.3f s from t = %.3f s (marked missing, not bridged)",
                source,
                name,
                d[j],
                t[j],
            )
    return out, found


def read_clean_log(
    path: str | os.PathLike[str],
    topic_map: Mapping[str, Any] | None,
    names: Sequence[str] | None = None,
    *,
    policy: CleanPolicy | Mapping[str, Any] | None = None,
    stamp: str | None = None,
    gaps_missing: bool = False,
) -> tuple[dict[str, pd.DataFrame], dict[str, int]]:
    """Read a log (:func:`read_log`) and apply the log policy: the one reader of the stages.

    Parameters
    ----------
    path, topic_map, names, stamp
        As :func:`read_log`.
    policy : CleanPolicy or mapping, optional
        Config key ``log_policy`` (:func:`clean_signals`).
    gaps_missing : bool
        Fill gaps with NaN samples (:func:`mark_gaps`), for consumers that would
        otherwise interpolate across them.

    Returns
    -------
    signals : dict of str to DataFrame
        Cleaned signals.
    repairs : dict of str to int
        Counts per :data:`REPAIR_KEYS`; stages write them as ``<stage>.repairs.<what>``.

    Raises
    ------
    LogError
        From the reader (the file, topic or field) or the policy (:class:`TimebaseError`).

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> from carfuse.logs import write_bag
    >>> t = np.r_[np.arange(0, 5, 0.1), np.arange(9, 12, 0.1)]  # no data in 5-9 s
    >>> sig = {"truth_x": pd.DataFrame({"t": t, "value": t})}
    >>> tm = {"truth_x": {"topic": "/p", "type": "nav_msgs/msg/Odometry",
    ...                   "field": "pose.pose.position.x"}}
    >>> d = tempfile.mkdtemp()
    >>> _ = write_bag(os.path.join(d, "g.mcap"), sig, tm, start_time_ns=10**18)
    >>> out, rep = read_clean_log(os.path.join(d, "g.mcap"), tm, gaps_missing=True)
    >>> rep["gaps"], int(out["truth_x"]["value"].isna().sum())
    (1, 40)
    """
    raw = read_log(path, topic_map, names, stamp=stamp)
    cleaned, repairs = clean_signals(raw, policy, source=os.fspath(path))
    if gaps_missing:
        cleaned, _ = mark_gaps(cleaned, policy, source=os.fspath(path))
    return cleaned, repairs


def find_gaps(t: np.ndarray, max_gap_s: float) -> np.ndarray:
    """Intervals longer than ``max_gap_s``.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Increasing sample times [s].
    max_gap_s : float
        Threshold [s].

    Returns
    -------
    ndarray, shape (k, 2)
        ``[start, end]`` of each gap [s] (the samples on either side).
    """
    t = np.asarray(t, dtype=np.float64)
    j = np.flatnonzero(np.diff(t) > max_gap_s)
    return np.column_stack([t[j], t[j + 1]]) if j.size else np.zeros((0, 2))


def _arrays(signals: Mapping[str, pd.DataFrame], name: str) -> tuple[np.ndarray, np.ndarray]:
    if name not in signals:
        raise TimebaseError(f"signal {name!r} is missing (have {sorted(signals)})")
    df = signals[name]
    t = np.asarray(df["t"], dtype=np.float64)
    v = np.asarray(df["value"], dtype=np.float64)
    ok = np.isfinite(t) & np.isfinite(v)  # a NaN sample is a missing sample
    t, v = t[ok], v[ok]
    if t.size and np.any(np.diff(t) <= 0):
        j = int(np.flatnonzero(np.diff(t) <= 0)[0])
        raise TimebaseError(
            f"signal {name!r}: times not strictly increasing at sample {j + 1} "
            f"(t = {t[j + 1]!r} after {t[j]!r}); run clean_signals first"
        )
    return t, v


def common_span(signals: Mapping[str, pd.DataFrame], names: Sequence[str] | None = None):
    """The interval every signal covers: ``(max of first times, min of last times)`` [s].

    Raises
    ------
    TimebaseError
        If a signal is empty or the signals do not overlap.
    """
    names = list(signals) if names is None else list(names)
    lo, hi = -math.inf, math.inf
    for n in names:
        t, _ = _arrays(signals, n)
        if t.size == 0:
            raise TimebaseError(f"signal {n!r} has no finite sample")
        lo, hi = max(lo, t[0]), min(hi, t[-1])
    if not lo <= hi:
        raise TimebaseError(
            f"signals {names} do not overlap in time (latest start {lo:.6g} s after "
            f"earliest end {hi:.6g} s)"
        )
    return float(lo), float(hi)


_METHODS = ("linear", "zoh", "nearest")


def resample_signals(
    signals: Mapping[str, pd.DataFrame],
    dt: float,
    method: str = "linear",
    t0: float | None = None,
    t1: float | None = None,
    max_gap_s: float | Mapping[str, float] | None = None,
    *,
    names: Sequence[str] | None = None,
    angles: Sequence[str] = (),
    gap_factor: float = 5.0,
) -> pd.DataFrame:
    """Put signals of different, jittery rates on one uniform grid, gaps flagged as NaN.

    Grid: ``t0 + k dt`` for ``k = 0, 1, ...`` while ``<= t1`` (to 1e-9 of a step).
    At each grid time ``tau`` a signal's value comes from its samples around
    ``tau``:

    * ``linear``: straight line between the samples ``t_k <= tau <= t_k+1``;
    * ``zoh``: the last sample ``t_k <= tau`` (a held command, a sensor latched value);
    * ``nearest``: the closer of ``t_k`` and ``t_k+1`` (ties to the earlier).

    ``tau`` gets NaN when the interval ``[t_k, t_k+1]`` that contains it is longer
    than the signal's gap threshold (so nothing is interpolated or held across a gap),
    and when it lies before the first or after the last sample (no extrapolation).  A
    grid time equal to a sample time takes that sample in every method.  Samples with
    NaN values are missing samples.

    Parameters
    ----------
    signals : mapping of str to DataFrame
        Columns ``t`` [s] and ``value``; times strictly increasing after removing NaN
        samples (run :func:`clean_signals` first).
    dt : float
        Grid step [s].
    method : {"linear", "zoh", "nearest"}
    t0, t1 : float, optional
        Grid span [s]; default the span every selected signal covers
        (:func:`common_span`).
    max_gap_s : float or mapping of str to float, optional
        Gap threshold [s] (one for all, or per signal); default ``gap_factor`` times the
        signal's median sample interval.
    names : sequence of str, optional
        Signals to resample (default all).
    angles : sequence of str
        Angle signals [rad]: unwrapped before interpolation, wrapped to (-pi, pi] after,
        so a heading crossing +-pi is not interpolated the long way round.
    gap_factor : float
        See ``max_gap_s``.

    Returns
    -------
    DataFrame
        Column ``t`` (the grid, [s]) and one float64 column per signal, in the order
        of ``names``.

    Raises
    ------
    TimebaseError
        Bad ``dt``/``method``/span, a missing signal, or non-increasing times.
    """
    if method not in _METHODS:
        raise TimebaseError(f"resample method: expected one of {list(_METHODS)}, got {method!r}")
    if (
        isinstance(dt, bool)
        or not isinstance(dt, int | float)
        or not (dt > 0 and math.isfinite(dt))
    ):
        raise TimebaseError(f"resample dt: expected a finite number > 0 [s], got {dt!r}")
    names = list(signals) if names is None else list(names)
    if not names:
        raise TimebaseError("resample_signals: no signal to resample")
    if t0 is None or t1 is None:
        lo, hi = common_span(signals, names)
        t0 = lo if t0 is None else t0
        t1 = hi if t1 is None else t1
    if not (math.isfinite(t0) and math.isfinite(t1)) or t1 < t0:
        raise TimebaseError(f"resample span: expected finite t0 <= t1, got t0={t0!r}, t1={t1!r}")
    m = int(math.floor((t1 - t0) / dt + 1e-9)) + 1
    grid = t0 + dt * np.arange(m)
    out: dict[str, np.ndarray] = {"t": grid}
    for name in names:
        t, v = _arrays(signals, name)
        if isinstance(max_gap_s, Mapping):
            gap = max_gap_s.get(name)
        else:
            gap = max_gap_s
        thr = _gap_threshold(np.diff(t), gap, gap_factor) if t.size > 1 else math.inf
        is_angle = name in angles
        if is_angle and v.size:
            v = np.unwrap(v)
        out[name] = _resample_one(t, v, grid, method, thr)
        if is_angle:
            out[name] = _wrap(out[name])
    return pd.DataFrame(out)


def uniform_segments(
    signals: Mapping[str, pd.DataFrame],
    dt: float | None = None,
    max_gap_s: float | None = None,
    *,
    names: Sequence[str] | None = None,
    method: str = "linear",
) -> list[dict[str, pd.DataFrame]]:
    """Split signals sampled together at their gaps and put each piece on a uniform grid.

    For logs whose signals share their stamps (one message carries them all, as a
    motor controller's voltage and current): the stamps are cut at every interval
    longer than ``max_gap_s``, and each gap-free piece of at least 2 samples is
    resampled by :func:`resample_signals` onto ``t_first + k dt`` (so nothing is
    interpolated across a gap, and no piece gets a NaN).

    Parameters
    ----------
    signals : mapping of str to DataFrame
        Columns ``t`` [s] and ``value``, increasing times (run :func:`clean_signals`).
    dt : float, optional
        Grid step [s]; default the median sample interval.
    max_gap_s : float, optional
        Longer intervals split the log [s]; default ``5 dt``.
    names : sequence of str, optional
        Signals to take (default all); they must share their time stamps (to 1 ns).
    method : {"linear", "zoh", "nearest"}
        See :func:`resample_signals`.

    Returns
    -------
    list of dict of DataFrame
        One signal dict per piece (columns ``t``, restarting at 0, and ``value``), in
        time order.

    Raises
    ------
    TimebaseError
        A missing signal, signals on different stamps, fewer than 2 samples, or no
        piece of at least 2 samples.

    Examples
    --------
    >>> import numpy as np, pandas as pd
    >>> t = np.r_[0.0:1.0:0.1, 2.0:3.0:0.1]          # a 1.1 s gap at t = 0.9 s
    >>> sig = {"v": pd.DataFrame({"t": t, "value": 2.0 * t})}
    >>> segs = uniform_segments(sig)
    >>> [len(s["v"]) for s in segs], float(segs[1]["v"]["value"].iloc[0])
    ([10, 10], 4.0)
    """
    names = list(signals) if names is None else list(names)
    if not names:
        raise TimebaseError("uniform_segments: no signal")
    t, _ = _arrays(signals, names[0])
    for n in names[1:]:
        tn, _ = _arrays(signals, n)
        if tn.size != t.size or np.max(np.abs(tn - t)) > 1e-9:
            raise TimebaseError(f"signals {names[0]!r} and {n!r} do not share their time stamps")
    if t.size < 2:
        raise TimebaseError(f"signal {names[0]!r} has fewer than 2 samples")
    step = float(np.median(np.diff(t))) if dt is None else float(dt)
    gap = 5.0 * step if max_gap_s is None else float(max_gap_s)
    cuts = np.flatnonzero(np.diff(t) > gap) + 1
    edges = np.concatenate([[0], cuts, [t.size]])
    out = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        if b - a < 2:
            continue
        piece = {n: signals[n].iloc[a:b] for n in names}
        grid = resample_signals(
            piece, step, method, t0=t[a], t1=t[b - 1], max_gap_s=gap, names=names
        )
        tt = grid["t"].to_numpy() - grid["t"].iloc[0]
        out.append({n: pd.DataFrame({"t": tt, "value": grid[n].to_numpy()}) for n in names})
    if not out:
        raise TimebaseError(f"signals {names}: no gap-free piece of at least 2 samples")
    return out


def _wrap(a: np.ndarray) -> np.ndarray:
    w = np.mod(a + np.pi, 2.0 * np.pi) - np.pi  # [-pi, pi)
    return np.where(w == -np.pi, np.pi, w)  # (-pi, pi]


def _resample_one(t: np.ndarray, v: np.ndarray, grid: np.ndarray, method: str, thr: float):
    res = np.full(grid.shape, np.nan)
    if t.size == 0:
        return res
    if t.size == 1:
        res[grid == t[0]] = v[0]
        return res
    # Interval containing each grid point: t[k] <= tau < t[k+1] (k = n-1 at the last sample).
    k = np.searchsorted(t, grid, side="right") - 1
    inside = (k >= 0) & (grid <= t[-1])
    kk = np.clip(k, 0, t.size - 2)
    exact = inside & (t[np.clip(k, 0, t.size - 1)] == grid)
    width = t[kk + 1] - t[kk]
    ok = inside & (width <= thr)
    if method == "linear":
        frac = (grid - t[kk]) / width
        val = v[kk] + frac * (v[kk + 1] - v[kk])
    elif method == "zoh":
        val = v[np.clip(k, 0, t.size - 1)]
    else:  # nearest; ties go to the earlier sample
        later = (t[kk + 1] - grid) < (grid - t[kk])
        val = np.where(later, v[kk + 1], v[kk])
    res[ok] = val[ok]
    kx = np.clip(k, 0, t.size - 1)
    res[exact] = v[kx[exact]]
    return res


def merge_events(
    signals: Mapping[str, pd.DataFrame],
    names: Sequence[str] | None = None,
    t0: float | None = None,
    t1: float | None = None,
) -> pd.DataFrame:
    """The event-driven merged sequence: one row per distinct sample time of any signal.

    Parameters
    ----------
    signals : mapping of str to DataFrame
        Columns ``t`` [s] and ``value`` (strictly increasing ``t``; NaN samples are
        dropped).  When every selected signal has ``stamp_ns``, rows are keyed on the
        exact integer stamps; otherwise on ``t``.
    names : sequence of str, optional
        Signals to merge (default all).
    t0, t1 : float, optional
        Keep events with ``t0 <= t <= t1`` [s] (default: all).

    Returns
    -------
    DataFrame
        Column ``t`` [s] (sorted, unique), ``stamp_ns`` when keyed on stamps, and one
        float64 column per signal holding its sample at that time, NaN where it has
        none.  A filter propagates to each row's ``t`` and updates with the non-NaN
        entries.
    """
    names = list(signals) if names is None else list(names)
    if not names:
        raise TimebaseError("merge_events: no signal to merge")
    use_stamps = all("stamp_ns" in signals[n] for n in names if n in signals)
    keys, cols = [], {}
    for n in names:
        t, v = _arrays(signals, n)
        if use_stamps:
            df = signals[n]
            ok = np.isfinite(df["t"].to_numpy(np.float64)) & np.isfinite(
                df["value"].to_numpy(np.float64)
            )
            keys.append(df["stamp_ns"].to_numpy(np.int64)[ok])
            cols[n] = (keys[-1], v, t)
        else:
            keys.append(t)
            cols[n] = (t, v, t)
    allk = np.unique(np.concatenate(keys)) if keys else np.zeros(0)
    data: dict[str, np.ndarray] = {}
    tt = np.full(allk.shape, np.nan)
    for n in names:
        k, v, t = cols[n]
        pos = np.searchsorted(allk, k)
        col = np.full(allk.shape, np.nan)
        col[pos] = v
        tt[pos] = t
        data[n] = col
    out = pd.DataFrame({"t": tt})
    if use_stamps:
        out["stamp_ns"] = allk.astype(np.int64)
    for n in names:
        out[n] = data[n]
    sel = np.ones(len(out), bool)
    if t0 is not None:
        sel &= out["t"].to_numpy() >= t0
    if t1 is not None:
        sel &= out["t"].to_numpy() <= t1
    return out[sel].reset_index(drop=True)


def table_to_signals(table: pd.DataFrame, *, drop_nan: bool = False) -> dict[str, pd.DataFrame]:
    """Split a table from :func:`resample_signals`/:func:`merge_events` into signals.

    Parameters
    ----------
    table : DataFrame
        Column ``t`` and one column per signal (``stamp_ns`` is carried along).
    drop_nan : bool
        Drop the NaN rows of each signal (a missing sample), else keep them.

    Returns
    -------
    dict of str to DataFrame
        Contracts signals (``t``, ``value``, ``stamp_ns`` if the table has it).
    """
    t = table["t"].to_numpy(np.float64)
    st = table["stamp_ns"].to_numpy(np.int64) if "stamp_ns" in table else None
    out = {}
    for c in table.columns:
        if c in ("t", "stamp_ns"):
            continue
        v = table[c].to_numpy(np.float64)
        keep = np.isfinite(v) if drop_nan else np.ones(v.shape, bool)
        out[c] = make_signal(t[keep], v[keep], None if st is None else st[keep])
    return out


def find_still_segments(
    signal: pd.DataFrame,
    max_abs: float,
    min_duration_s: float,
    *,
    max_gap_s: float | None = None,
) -> list[tuple[float, float]]:
    """Intervals where a speed-like signal stays within ``+-max_abs`` (the vehicle at rest).

    Parameters
    ----------
    signal : DataFrame
        Columns ``t`` [s] and ``value`` (e.g. the tachometer [rad/s]); increasing ``t``.
    max_abs : float
        Largest ``|value|`` counted as still (same unit as the signal).
    min_duration_s : float
        Shortest segment reported [s].
    max_gap_s : float, optional
        A sampling gap longer than this ends a segment (nobody saw the vehicle then);
        default 5 times the median sample interval.

    Returns
    -------
    list of (float, float)
        ``(t_start, t_end)`` [s] of each segment (first and last still sample), longest
        first; empty when there is none.
    """
    t = signal["t"].to_numpy(np.float64)
    v = signal["value"].to_numpy(np.float64)
    if t.size < 2:
        return []
    thr = _gap_threshold(np.diff(t), max_gap_s, 5.0)
    still = np.isfinite(v) & (np.abs(v) <= max_abs)
    segs: list[tuple[float, float]] = []
    start = None
    for i in range(t.size):
        broken = i > 0 and (t[i] - t[i - 1]) > thr
        if start is not None and (not still[i] or broken):
            segs.append((t[start], t[i - 1]))
            start = None
        if still[i] and start is None:
            start = i
    if start is not None:
        segs.append((t[start], t[-1]))
    segs = [(float(a), float(b)) for a, b in segs if b - a >= min_duration_s]
    return sorted(segs, key=lambda s: (-(s[1] - s[0]), s[0]))


def bag_files(path: str | os.PathLike[str]) -> list[Path]:
    """The MCAP files of a log: the file itself, or a folder's ``*.mcap`` sorted by name.

    A rosbag2 folder (``metadata.yaml`` + split ``<name>_0.mcap``, ``_1``, ...) holds one
    recording in several files; sorted by name they are in recording order.

    Raises
    ------
    TimebaseError
        If the path does not exist or the folder has no ``.mcap`` file.
    """
    p = Path(path)
    if p.is_dir():
        files = sorted(p.glob("*.mcap"), key=lambda q: _split_index(q.name))
        if not files:
            raise TimebaseError(f"{p}: folder has no .mcap file (expected a rosbag2 folder)")
        return files
    if not p.exists():
        raise TimebaseError(f"{p}: no such bag or folder")
    return [p]


def _split_index(name: str) -> tuple[str, int]:
    stem = name[: -len(".mcap")]
    base, _, num = stem.rpartition("_")
    return (base, int(num)) if num.isdigit() and base else (stem, -1)


def read_log(
    path: str | os.PathLike[str],
    topic_map: Mapping[str, Any] | None,
    names: Sequence[str] | None = None,
    *,
    stamp: str | None = None,
) -> dict[str, pd.DataFrame]:
    """Read a bag, or a folder of split bags, as one log on one time base.

    The time origin is the first file's (``start_time_ns`` of a carfuse bag, else its
    first message's log time), so ``t`` runs on across the files.  With ``names``,
    each named signal must be found in at least one file.

    Parameters
    ----------
    path : path-like
        ``.mcap`` file or folder (see :func:`bag_files`).
    topic_map, names, stamp
        As :func:`carfuse.logs.read_signals`.

    Returns
    -------
    dict of str to DataFrame
        As :func:`carfuse.logs.read_signals`; rows of all files concatenated and
        sorted by ``t``; attribute ``n_unsorted`` counts the samples that were out of
        order (within and across files).
    """
    from carfuse.logs.errors import TopicNotFoundError
    from carfuse.logs.mcap_io import read_metadata, read_signals

    files = bag_files(path)
    if len(files) == 1:
        return read_signals(files[0], topic_map, names, stamp=stamp)
    first = read_signals(files[0], topic_map, None, stamp=stamp)
    t0 = next(iter(first.values())).attrs["t0_ns"] if first else None
    if t0 is None:
        rec = read_metadata(files[0]).get("carfuse.log", {})
        t0 = int(rec["start_time_ns"]) if "start_time_ns" in rec else None
    parts: dict[str, list[pd.DataFrame]] = {k: [v] for k, v in first.items()}
    for f in files[1:]:
        got = read_signals(f, topic_map, None, stamp=stamp, t0_ns=t0)
        for k, v in got.items():
            parts.setdefault(k, []).append(v)
    if names is not None:
        missing = [n for n in names if n not in parts]
        if missing:
            raise TopicNotFoundError(
                f"{path}: signals {missing} are in none of the {len(files)} bags of the folder"
            )
    out = {}
    for k, frames in parts.items():
        if names is not None and k not in names:
            continue
        df = pd.concat(frames, ignore_index=True)
        n_back = sum(int(fr.attrs.get("n_unsorted", 0)) for fr in frames)
        st = df["stamp_ns"].to_numpy(np.int64)
        n_back += int(np.count_nonzero(np.diff(st) < 0))
        df = df.iloc[np.argsort(st, kind="stable")].reset_index(drop=True)
        df.attrs = dict(frames[0].attrs)
        df.attrs["n_unsorted"] = n_back
        out[k] = df
    return out


def stamp_delays(
    path: str | os.PathLike[str], topic_map: Mapping[str, Any] | None
) -> dict[str, dict[str, float]]:
    """Per topic, the delay log time - header stamp of each message [s].

    A constant delay is transport latency (harmless: prefer the header stamps, the
    default); a delay that drifts or jumps says the two clocks disagree or the header
    stamps are not set (then use ``stamp: log`` for the topic).

    Parameters
    ----------
    path : path-like
        The ``.mcap`` file.
    topic_map : mapping or None
        The topics to measure are those of the map's signals present in the bag
        (None: the map embedded in a carfuse bag).  Topics whose type has no header
        are skipped.

    Returns
    -------
    dict of str to dict
        Topic -> ``median_s``, ``p05_s``, ``p95_s`` (5 % and 95 % quantiles), ``n``.
    """
    from carfuse.logs.mcap_io import _read
    from carfuse.logs.msgs import HEADER_TYPE, typestore
    from carfuse.logs.topicmap import topics_of

    specs, _, _ = _read(path, topic_map, None, "log", None)
    defs = typestore().fielddefs
    out: dict[str, dict[str, float]] = {}
    for topic, group in topics_of(specs).items():
        fdefs = defs.get(group[0].type)
        if fdefs is None or dict(fdefs[1]).get("header", (0, ""))[1] != HEADER_TYPE:
            continue
        one = {group[0].name: group[0].as_dict()}
        _, data, _ = _read(path, one, None, "header", None)
        td = data[topic][0]
        if td.header_ns is None or td.log_ns.size == 0:
            continue
        d = (td.log_ns - td.header_ns).astype(np.float64) / 1e9  # per message, same order
        out[topic] = {
            "median_s": float(np.median(d)),
            "p05_s": float(np.quantile(d, 0.05)),
            "p95_s": float(np.quantile(d, 0.95)),
            "n": int(d.size),
        }
    return out
