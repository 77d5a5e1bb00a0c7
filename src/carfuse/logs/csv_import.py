"""Import logs recorded as CSV files into the project's ROS 2 MCAP layout.

One *import* (config ``import.csv.<name>``) turns one recording -- a set of CSV files,
one per sensor stream -- into one bag ``results/import/<name>.mcap`` written with
:func:`carfuse.logs.write_bag` through the profile's topic map, so every stage reads a
recorded log exactly as it reads a simulated one.  An import spec::

    subdir: DS5                        # under data_dir (optional)
    files:
      imu:
        path: imuData.csv              # relative to data_dir/subdir
        time: {sec: s, nsec: ns}       # or {seconds: t[, scale: 1e-3]} or {nanoseconds: t_ns}
        signals:
          accel_x: {column: ay, scale: -9.80665, raw_unit: g, unit: m/s^2}
          compass: {column: phi_y, scale: -0.017453292519943295, raw_unit: deg, unit: rad}
      core:
        path: coreData.csv
        time: {sec: s, nsec: ns}
        signals:
          drive_voltage: {column: DC, multiply_by: VI, unit: V}
          drive_current: {column: cM, sign_of: DC, unit: A}
      pose:
        path: pfPoseData.csv
        time: {sec: s, nsec: ns}
        signals:
          truth_theta: {quaternion: [q.x, q.y, q.z, q.w], unit: rad}
    crop_s: [10.0, 60.0]               # optional: keep [a, b] s after the first stamp
    still: {signal: tachometer, max_abs: 0.01, min_duration_s: 3.0}  # optional, or crop_s
    align_heading: {signal: compass, reference: truth_theta, window_s: 1.0}  # optional
    resample: {dt: 0.02, method: linear}  # optional: every topic on one uniform grid

Per signal, the value in SI units is::

    value = column * multiply_by * sign(sign_of) * scale / vehicle[divide_by_vehicle] + offset

(each factor optional; ``quaternion`` instead of ``column`` gives the heading
``atan2(2(wz + xy), 1 - 2(y^2 + z^2))`` of the normalised quaternion, then ``scale``
and ``offset``).  ``sign(0) = 0``.  ``unit`` is the unit after conversion and must be
the canonical unit of a canonical signal (docs/contracts.md) and agree with the topic
map's ``unit``; with ``raw_unit`` also given, a known conversion (g -> m/s^2, deg ->
rad, deg/s -> rad/s, mm -> m, ...) must match ``|scale|`` to 0.1 %, so a wrong or
missing factor is refused instead of silently scaling a signal by 57 or 1000.

Time: ``sec`` + ``nsec`` integer columns (a ROS stamp, exact), or ``seconds`` (float,
optionally scaled; epoch seconds in float64 resolve about 0.2 us), or
``nanoseconds`` (int64).  The bag keeps the absolute stamps as header stamps; its
``start_time_ns`` (``t = 0``) is the earliest stamp of the recording (or the crop
start).  A topic-map ``clock_offset_s`` is applied on reading, as for any bag: the bag
holds the stamps as recorded.

``still`` keeps only the longest segment where ``|signal| <= max_abs`` for at least
``min_duration_s`` (the vehicle at rest, for the noise stage), less ``margin_s`` at
each end.  ``align_heading`` adds one constant to a heading whose origin is arbitrary
(an AHRS yaw standing in for a compass) so that it starts on the reference heading:
the initial alignment a vehicle does from a known start pose; the offset is reported.
``resample`` puts every topic on the grid ``k dt`` from the log's start
(:func:`carfuse.logs.timebase.resample_signals`; grid points inside a gap are left out
and counted as ``unfilled_grid_points``), for consumers that need uniform sampling;
the bag then holds interpolated values, not the recorded samples.

Signals of one file share its rows; signals that the topic map puts on one topic
share one message per sample and must therefore come from one file.  Rows are cleaned
per (file, topic) under the log policy (:class:`carfuse.logs.timebase.CleanPolicy`:
non-finite values, duplicated, out-of-order and jumped stamps) and every repair is
counted.  Malformed input raises :class:`CsvImportError` naming the file, the column
or key and what was expected.
"""

from __future__ import annotations

import logging
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from carfuse.logs.errors import LogError
from carfuse.logs.mcap_io import write_bag
from carfuse.logs.signals import make_signal
from carfuse.logs.timebase import (
    REPAIR_KEYS,
    CleanPolicy,
    clean_rows,
    find_still_segments,
)
from carfuse.logs.topicmap import parse_topic_map

__all__ = [
    "CANONICAL_UNITS",
    "KNOWN_CONVERSIONS",
    "ColumnSpec",
    "CsvImportError",
    "CsvTable",
    "FileSpec",
    "ImportResult",
    "ImportSpec",
    "import_csv_log",
    "import_inputs",
    "parse_import_spec",
    "read_csv_file",
    "truncated_last_row",
]


class CsvImportError(LogError):
    """A CSV file or its import spec is unusable (names the file, column or key)."""


#: Units of the canonical signals (docs/contracts.md, "Signals").
CANONICAL_UNITS: dict[str, str] = {
    "accel_x": "m/s^2",
    "accel_y": "m/s^2",
    "tachometer": "rad/s",
    "potentiometer": "rad",
    "compass": "rad",
    "drive_voltage": "V",
    "drive_current": "A",
    "steer_voltage": "V",
    "steer_current": "A",
    "truth_x": "m",
    "truth_y": "m",
    "truth_theta": "rad",
    "truth_delta": "rad",
    "truth_omega1": "rad/s",
    "truth_omega_delta": "rad/s",
    "truth_wheel_angle": "rad",
    "truth_vx": "m/s",
    "truth_vy": "m/s",
    "truth_yaw_rate": "rad/s",
    "truth_tau_d": "N m",
    "truth_tau_s": "N m",
    "truth_accel_x": "m/s^2",
    "truth_accel_y": "m/s^2",
    "truth_motor_speed": "rad/s",
    "truth_motor_current": "A",
}

#: (raw unit, SI unit) -> factor: SI value = raw value * factor.
KNOWN_CONVERSIONS: dict[tuple[str, str], float] = {
    ("g", "m/s^2"): 9.80665,  # standard gravity
    ("deg", "rad"): math.pi / 180.0,
    ("deg/s", "rad/s"): math.pi / 180.0,
    ("rpm", "rad/s"): 2.0 * math.pi / 60.0,
    ("mm", "m"): 1e-3,
    ("cm", "m"): 1e-2,
    ("km/h", "m/s"): 1.0 / 3.6,
    ("mA", "A"): 1e-3,
    ("mV", "V"): 1e-3,
    ("mg", "m/s^2"): 9.80665e-3,
}
#: Relative tolerance of a declared scale against a known conversion: loose enough for
#: g = 9.81 or pi = 3.1416, tight enough to catch any real unit mistake (factors of
#: 57, 1000, 9.8, 3.6 away).
_CONVERSION_RTOL = 1e-3

_SIGNAL_KEYS = (
    "column",
    "quaternion",
    "multiply_by",
    "sign_of",
    "divide_by_vehicle",
    "scale",
    "offset",
    "unit",
    "raw_unit",
)
_FILE_KEYS = ("path", "time", "delimiter", "signals")
_IMPORT_KEYS = (
    "description",
    "subdir",
    "files",
    "crop_s",
    "still",
    "align_heading",
    "resample",
)
_RESAMPLE_KEYS = ("dt", "method", "max_gap_s")
_ALIGN_KEYS = ("signal", "reference", "window_s")
_TIME_KINDS = {
    "sec_nsec": ("sec", "nsec"),
    "seconds": ("seconds", "scale"),
    "nanoseconds": ("nanoseconds",),
}
_STILL_KEYS = ("signal", "max_abs", "min_duration_s", "margin_s")


def _norm_unit(u: str) -> str:
    return u.replace("²", "^2").replace(" ", "").replace("**", "^")


@dataclass(frozen=True)
class ColumnSpec:
    """How one signal is computed from the columns of its CSV file (see module docstring)."""

    name: str
    column: str | None = None
    quaternion: tuple[str, str, str, str] | None = None
    multiply_by: str | None = None
    sign_of: str | None = None
    divide_by_vehicle: str | None = None
    scale: float = 1.0
    offset: float = 0.0
    unit: str | None = None
    raw_unit: str | None = None

    def columns(self) -> list[str]:
        """The CSV columns this signal reads."""
        cols = list(self.quaternion) if self.quaternion else [self.column]
        cols += [c for c in (self.multiply_by, self.sign_of) if c]
        return [c for c in cols if c is not None]


@dataclass(frozen=True)
class FileSpec:
    """One CSV file of an import: its path, time columns and signals."""

    key: str
    path: str
    time_kind: str
    time: dict[str, Any]
    signals: dict[str, ColumnSpec]
    delimiter: str = ","


@dataclass(frozen=True)
class ImportSpec:
    """A validated import (config ``import.csv.<name>``)."""

    name: str
    files: dict[str, FileSpec]
    subdir: str = ""
    crop_s: tuple[float, float] | None = None
    still: dict[str, Any] | None = None
    align_heading: dict[str, Any] | None = None
    resample: dict[str, Any] | None = None
    description: str = ""


def _num(value: Any, where: str, *, positive: bool = False, nonzero: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise CsvImportError(f"{where}: expected a finite number, got {value!r}")
    if positive and value <= 0:
        raise CsvImportError(f"{where}: expected a number > 0, got {value!r}")
    if nonzero and value == 0:
        raise CsvImportError(f"{where}: must be non-zero")
    return float(value)


def _str(value: Any, where: str) -> str:
    if not isinstance(value, str) or not value:
        raise CsvImportError(f"{where}: expected a non-empty string, got {value!r}")
    return value


def _keys(d: Any, allowed: Sequence[str], where: str) -> Mapping[str, Any]:
    if not isinstance(d, Mapping):
        raise CsvImportError(f"{where}: expected a mapping, got {type(d).__name__}")
    unknown = sorted(set(d) - set(allowed))
    if unknown:
        raise CsvImportError(f"{where}: unknown key(s) {unknown}; allowed: {list(allowed)}")
    return d


def _parse_column(name: str, d: Any, where: str, topic_unit: str | None) -> ColumnSpec:
    d = _keys(d, _SIGNAL_KEYS, where)
    has_col, has_q = "column" in d, "quaternion" in d
    if has_col == has_q:
        raise CsvImportError(f"{where}: give exactly one of 'column' or 'quaternion'")
    quat = None
    if has_q:
        q = d["quaternion"]
        if not isinstance(q, Sequence) or isinstance(q, str) or len(q) != 4:
            raise CsvImportError(
                f"{where}.quaternion: expected 4 column names [x, y, z, w], got {q!r}"
            )
        quat = tuple(_str(c, f"{where}.quaternion") for c in q)
        for k in ("multiply_by", "sign_of", "divide_by_vehicle"):
            if k in d:
                raise CsvImportError(f"{where}.{k}: not allowed with 'quaternion'")
    spec = ColumnSpec(
        name=name,
        column=_str(d["column"], f"{where}.column") if has_col else None,
        quaternion=quat,  # type: ignore[arg-type]
        multiply_by=_str(d["multiply_by"], f"{where}.multiply_by") if "multiply_by" in d else None,
        sign_of=_str(d["sign_of"], f"{where}.sign_of") if "sign_of" in d else None,
        divide_by_vehicle=(
            _str(d["divide_by_vehicle"], f"{where}.divide_by_vehicle")
            if "divide_by_vehicle" in d
            else None
        ),
        scale=_num(d.get("scale", 1.0), f"{where}.scale", nonzero=True),
        offset=_num(d.get("offset", 0.0), f"{where}.offset"),
        unit=_str(d["unit"], f"{where}.unit") if "unit" in d else None,
        raw_unit=_str(d["raw_unit"], f"{where}.raw_unit") if "raw_unit" in d else None,
    )
    _check_units(spec, where, topic_unit)
    return spec


def _check_units(spec: ColumnSpec, where: str, topic_unit: str | None) -> None:
    unit = _norm_unit(spec.unit) if spec.unit else None
    canon = CANONICAL_UNITS.get(spec.name)
    if unit is not None and canon is not None and unit != _norm_unit(canon):
        raise CsvImportError(
            f"{where}.unit: signal {spec.name!r} is in {canon} (docs/contracts.md), got "
            f"{spec.unit!r}; convert with scale (and raw_unit for the check)"
        )
    if unit is not None and topic_unit is not None and unit != _norm_unit(topic_unit):
        raise CsvImportError(
            f"{where}.unit: {spec.unit!r} differs from the topic map's unit {topic_unit!r} "
            f"for signal {spec.name!r}"
        )
    if spec.raw_unit is None:
        return
    target = unit or (_norm_unit(canon) if canon else None)
    raw = _norm_unit(spec.raw_unit)
    if target is None:
        return
    plain = spec.multiply_by is None and spec.sign_of is None and spec.divide_by_vehicle is None
    factor = 1.0 if raw == target else KNOWN_CONVERSIONS.get((raw, target))
    if factor is None or not plain:
        return
    if abs(abs(spec.scale) - factor) > _CONVERSION_RTOL * factor:
        raise CsvImportError(
            f"{where}.scale: {spec.scale!r} does not convert {spec.raw_unit} to {target} "
            f"(expected +-{factor:.10g}, the sign may flip an axis)"
        )


def _parse_time(d: Any, where: str) -> tuple[str, dict[str, Any]]:
    if not isinstance(d, Mapping):
        raise CsvImportError(
            f"{where}: expected a mapping {{sec: <col>, nsec: <col>}}, {{seconds: <col>}} or "
            f"{{nanoseconds: <col>}}, got {d!r}"
        )
    for kind, keys in _TIME_KINDS.items():
        if keys[0] in d:
            _keys(d, keys, where)
            out: dict[str, Any] = {}
            for k in keys:
                if k == "scale":
                    out[k] = _num(d.get(k, 1.0), f"{where}.scale", positive=True)
                elif k in d:
                    out[k] = _str(d[k], f"{where}.{k}")
            if kind == "sec_nsec" and "nsec" not in out:
                raise CsvImportError(f"{where}: 'sec' needs 'nsec' (the nanoseconds column)")
            return kind, out
    raise CsvImportError(
        f"{where}: expected one of the keys 'sec' (+ 'nsec'), 'seconds' or 'nanoseconds', "
        f"got {sorted(d)}"
    )


def parse_import_spec(
    spec: Mapping[str, Any], name: str, topic_map: Mapping[str, Any] | None = None
) -> ImportSpec:
    """Validate an import spec (config ``import.csv.<name>``).

    Parameters
    ----------
    spec : mapping
        See the module docstring.
    name : str
        The import's name (output ``results/import/<name>.mcap``).
    topic_map : mapping, optional
        If given, every signal must be in it and its ``unit`` must agree.

    Returns
    -------
    ImportSpec

    Raises
    ------
    CsvImportError
        Naming the key (``import.csv.<name>.files.<file>.signals.<signal>.<key>``).
    """
    where = f"import.csv.{name}"
    spec = _keys(spec, _IMPORT_KEYS, where)
    specs = parse_topic_map(topic_map) if topic_map is not None else None
    files_d = spec.get("files")
    if not isinstance(files_d, Mapping) or not files_d:
        raise CsvImportError(f"{where}.files: expected a non-empty mapping of file specs")
    files: dict[str, FileSpec] = {}
    owner: dict[str, str] = {}
    for key, fd in files_d.items():
        files[str(key)] = _parse_file(key, fd, f"{where}.files.{key}", specs, owner)
    if specs is not None:
        _check_one_file_per_topic(files, specs, where)
    crop = _parse_crop(spec["crop_s"], f"{where}.crop_s") if "crop_s" in spec else None
    still = None
    if "still" in spec:
        still = _parse_still(spec["still"], f"{where}.still", owner)
        if crop is not None:
            raise CsvImportError(f"{where}: give 'crop_s' or 'still', not both")
    align = None
    if "align_heading" in spec:
        align = _parse_align(spec["align_heading"], f"{where}.align_heading", owner)
    resample = None
    if "resample" in spec:
        resample = _parse_resample(spec["resample"], f"{where}.resample")
    subdir = spec.get("subdir", "")
    if not isinstance(subdir, str):
        raise CsvImportError(f"{where}.subdir: expected a string, got {subdir!r}")
    return ImportSpec(
        name=name,
        files=files,
        subdir=subdir,
        crop_s=crop,
        still=still,
        align_heading=align,
        resample=resample,
        description=str(spec.get("description", "")),
    )


def _parse_file(key, fd: Any, fw: str, specs, owner: dict[str, str]) -> FileSpec:
    """One file's spec (``import.csv.<name>.files.<key>``, named ``fw`` in errors).

    ``specs``: the parsed topic map or None; ``owner``: signal -> file key of the
    files parsed so far (updated; a signal read from two files is refused).
    """
    fd = _keys(fd, _FILE_KEYS, fw)
    for req in ("path", "time", "signals"):
        if req not in fd:
            raise CsvImportError(f"{fw}: missing required key '{req}'")
    kind, tspec = _parse_time(fd["time"], f"{fw}.time")
    sigs_d = fd["signals"]
    if not isinstance(sigs_d, Mapping) or not sigs_d:
        raise CsvImportError(f"{fw}.signals: expected a non-empty mapping signal -> column")
    sigs: dict[str, ColumnSpec] = {}
    for sname, sd in sigs_d.items():
        sw = f"{fw}.signals.{sname}"
        if sname in owner:
            raise CsvImportError(
                f"{sw}: signal {sname!r} is already read from file {owner[sname]!r}"
            )
        owner[sname] = str(key)
        if specs is not None and sname not in specs:
            raise CsvImportError(
                f"{sw}: signal {sname!r} is not in the topic map (it says where the signal "
                f"goes in the bag); known: {sorted(specs)}"
            )
        topic_unit = specs[sname].unit if specs is not None else None
        sigs[str(sname)] = _parse_column(str(sname), sd, sw, topic_unit)
    delim = fd.get("delimiter", ",")
    if not isinstance(delim, str) or len(delim) != 1:
        raise CsvImportError(f"{fw}.delimiter: expected one character, got {delim!r}")
    return FileSpec(
        key=str(key),
        path=_str(fd["path"], f"{fw}.path"),
        time_kind=kind,
        time=tspec,
        signals=sigs,
        delimiter=delim,
    )


def _check_one_file_per_topic(files: Mapping[str, FileSpec], specs, where: str) -> None:
    """Refuse two files whose signals go to one topic (one message carries both)."""
    topic_file: dict[str, tuple[str, str]] = {}
    for f in files.values():
        for sname in f.signals:
            topic = specs[sname].topic
            prev = topic_file.setdefault(topic, (f.key, sname))
            if prev[0] != f.key:
                raise CsvImportError(
                    f"{where}: signals {prev[1]!r} (file {prev[0]!r}) and {sname!r} (file "
                    f"{f.key!r}) map to the same topic {topic}; one message per sample "
                    "carries both, so they must come from one CSV file (give one of them "
                    "another topic in the topic map)"
                )


def _parse_crop(c: Any, where: str) -> tuple[float, float]:
    """``crop_s``: ``[start, end]`` [s], ``0 <= start < end``."""
    if not isinstance(c, Sequence) or isinstance(c, str) or len(c) != 2:
        raise CsvImportError(f"{where}: expected [start, end] in s, got {c!r}")
    a, b = (_num(x, where) for x in c)
    if not 0 <= a < b:
        raise CsvImportError(f"{where}: expected 0 <= start < end, got {c!r}")
    return (a, b)


def _parse_still(d: Any, where: str, owner: Mapping[str, str]) -> dict[str, Any]:
    """``still``: crop to the still segments of one imported signal (module docstring)."""
    sd = _keys(d, _STILL_KEYS, where)
    if "signal" not in sd or sd["signal"] not in owner:
        raise CsvImportError(
            f"{where}.signal: expected one of the imported signals {sorted(owner)}, "
            f"got {sd.get('signal')!r}"
        )
    return {
        "signal": sd["signal"],
        "max_abs": _num(sd.get("max_abs"), f"{where}.max_abs", positive=True),
        "min_duration_s": _num(
            sd.get("min_duration_s", 2.0), f"{where}.min_duration_s", positive=True
        ),
        "margin_s": _num(sd.get("margin_s", 0.0), f"{where}.margin_s"),
    }


def _parse_align(d: Any, where: str, owner: Mapping[str, str]) -> dict[str, Any]:
    """``align_heading``: a heading signal aligned to a reference one (module docstring)."""
    ad = _keys(d, _ALIGN_KEYS, where)
    for k in ("signal", "reference"):
        if ad.get(k) not in owner:
            raise CsvImportError(
                f"{where}.{k}: expected one of the imported signals "
                f"{sorted(owner)}, got {ad.get(k)!r}"
            )
    return {
        "signal": ad["signal"],
        "reference": ad["reference"],
        "window_s": _num(ad.get("window_s", 1.0), f"{where}.window_s", positive=True),
    }


def _parse_resample(d: Any, where: str) -> dict[str, Any]:
    """``resample``: grid step ``dt`` [s], ``method`` and optional ``max_gap_s`` [s]."""
    rd = _keys(d, _RESAMPLE_KEYS, where)
    method = rd.get("method", "linear")
    if method not in ("linear", "zoh", "nearest"):
        raise CsvImportError(f"{where}.method: expected linear, zoh or nearest, got {method!r}")
    gap = rd.get("max_gap_s")
    return {
        "dt": _num(rd.get("dt"), f"{where}.dt", positive=True),
        "method": method,
        "max_gap_s": None if gap is None else _num(gap, f"{where}.max_gap_s", positive=True),
    }


def import_inputs(
    spec: Mapping[str, Any] | ImportSpec, name: str, data_dir: str | os.PathLike[str]
) -> list[str]:
    """The CSV paths an import reads: ``data_dir / subdir / path`` per file (spec order)."""
    s = spec if isinstance(spec, ImportSpec) else parse_import_spec(spec, name)
    base = Path(data_dir) / s.subdir if s.subdir else Path(data_dir)
    return [os.fspath(base / f.path) for f in s.files.values()]


@dataclass
class CsvTable:
    """The rows of one CSV file: absolute stamps and the signal values, before cleaning.

    Attributes
    ----------
    path : str
    stamp_ns : ndarray of int64, shape (n,)
        Absolute stamps [ns]; rows whose time cells are empty or non-finite hold 0 and
        are marked in ``time_ok``.
    time_ok : ndarray of bool, shape (n,)
    values : dict of str to ndarray, shape (n,)
        Signal values in SI units (NaN where a cell was empty, ``nan`` or derived from
        such a cell).
    truncated : int
        Rows dropped as a cut write (0 or 1: the file's last row, see
        :func:`truncated_last_row`).
    """

    path: str
    stamp_ns: np.ndarray
    time_ok: np.ndarray
    values: dict[str, np.ndarray]
    truncated: int = 0


_DECIMALS_RE = re.compile(r"^[-+]?[0-9]*\.([0-9]+)(?:[eE][-+]?[0-9]+)?$")


def truncated_last_row(text_ends_with_newline: bool, df: pd.DataFrame) -> str | None:
    """Why the last row of a CSV looks like a cut write, or None.

    A writer stopped mid-row leaves a file that does not end with a newline and whose
    last row has fewer fields than the others (its trailing cells empty where every
    earlier row has a value) or, in its last field, fewer decimals than every earlier
    row of that column (``2.3`` for ``2.321375``). A file ending with a newline ends
    with a complete line: never flagged.

    Parameters
    ----------
    text_ends_with_newline : bool
    df : DataFrame
        The file's cells as strings (``dtype=str``, empty cells as ``""``).

    Examples
    --------
    >>> df = pd.DataFrame({"t": ["0.1", "0.2", "0.3"], "v": ["2.321375", "2.301022", "2.3"]})
    >>> truncated_last_row(False, df)
    "column 'v' holds '2.3' (1 decimal(s)) where every earlier row has at least 6"
    >>> truncated_last_row(True, df) is None
    True
    """
    if text_ends_with_newline or len(df) < 2:
        return None
    last = [str(c).strip() for c in df.iloc[-1]]
    prev = df.iloc[:-1].tail(1000).astype(str)
    filled = [i for i, c in enumerate(last) if c]
    if not filled:
        return "the last row is empty"
    k = filled[-1]
    for i in range(k + 1, len(last)):
        if (prev.iloc[:, i].str.strip() != "").all():
            col = df.columns[i]
            return f"the last row has {k + 1} of {len(last)} fields (column {col!r} empty)"
    m = _DECIMALS_RE.match(last[k])
    others = [_DECIMALS_RE.match(x.strip()) for x in prev.iloc[:, k]]
    if m and all(others):
        least = min(len(o.group(1)) for o in others)  # type: ignore[union-attr]
        if len(m.group(1)) < least:
            return (
                f"column {df.columns[k]!r} holds {last[k]!r} ({len(m.group(1))} decimal(s)) "
                f"where every earlier row has at least {least}"
            )
    return None


def _read_frame(path: str, f: FileSpec) -> pd.DataFrame:
    if not os.path.isfile(path):
        raise CsvImportError(f"{path}: file not found (import file {f.key!r})")
    try:
        return pd.read_csv(
            path, sep=f.delimiter, dtype=str, keep_default_na=False, skipinitialspace=True
        )
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise CsvImportError(f"{path}: not a readable CSV file ({exc})") from None


def _column(df: pd.DataFrame, col: str, path: str, what: str) -> pd.Series:
    if col not in df.columns:
        raise CsvImportError(
            f"{path}: column {col!r} ({what}) is missing; the file has columns "
            f"{[c for c in df.columns]}"
        )
    return df[col]


def _bad_cell(s: pd.Series, mask: np.ndarray, path: str, col: str, expected: str):
    i = int(np.flatnonzero(mask)[0])
    return CsvImportError(
        f"{path}: column {col!r}, line {i + 2}: {s.iloc[i]!r} is not {expected} "
        f"({int(mask.sum())} such cell(s)); a unit or text inside a number cell is refused"
    )


def _floats(s: pd.Series, path: str, col: str) -> np.ndarray:
    """Numbers of a string column; empty -> NaN (a missing value); text -> error."""
    txt = s.astype(str).str.strip()
    empty = (txt == "").to_numpy()
    num = pd.to_numeric(txt.where(~empty, "nan"), errors="coerce").to_numpy(np.float64)
    low = txt.str.lower().to_numpy()
    literal = np.isin(low, ["nan", "+nan", "-nan", "inf", "+inf", "-inf", "infinity", "-infinity"])
    bad = np.isnan(num) & ~empty & ~literal
    if bad.any():
        raise _bad_cell(s, bad, path, col, "a number")
    return num


def _ints(s: pd.Series, path: str, col: str) -> tuple[np.ndarray, np.ndarray]:
    """Exact int64 of a string column of integers; returns (values, ok)."""
    txt = s.astype(str).str.strip()
    empty = (txt == "").to_numpy()
    num = _floats(s, path, col)
    ok = np.isfinite(num)
    out = np.zeros(txt.size, np.int64)
    if ok.any():
        sel = txt[ok]
        # Integers parse exactly from their text; "1.65e9" or "12.0" go through float.
        isint = sel.str.fullmatch(r"[+-]?\d+").to_numpy()
        vals = np.zeros(sel.size, np.int64)
        if isint.any():
            vals[isint] = sel[isint].astype(np.int64).to_numpy()
        if (~isint).any():
            f = num[ok][~isint]
            if np.any(f != np.rint(f)):
                bad = np.zeros(txt.size, bool)
                idx = np.flatnonzero(ok)[~isint][f != np.rint(f)]
                bad[idx] = True
                raise _bad_cell(s, bad, path, col, "an integer")
            vals[~isint] = np.rint(f).astype(np.int64)
        out[ok] = vals
    return out, ok & ~empty


def _stamps(df: pd.DataFrame, f: FileSpec, path: str) -> tuple[np.ndarray, np.ndarray]:
    tw = f"time column of import file {f.key!r}"
    if f.time_kind == "sec_nsec":
        sec, ok1 = _ints(_column(df, f.time["sec"], path, tw), path, f.time["sec"])
        nsec, ok2 = _ints(_column(df, f.time["nsec"], path, tw), path, f.time["nsec"])
        ok = ok1 & ok2
        if ok.any() and (nsec[ok].min() < 0 or nsec[ok].max() >= 1_000_000_000):
            raise CsvImportError(
                f"{path}: column {f.time['nsec']!r}: values span [{nsec[ok].min()}, "
                f"{nsec[ok].max()}], expected nanoseconds in [0, 1e9) (wrong unit?)"
            )
        if ok.any() and np.abs(sec[ok]).max() >= 9_000_000_000:
            raise CsvImportError(
                f"{path}: column {f.time['sec']!r}: |value| up to {np.abs(sec[ok]).max()}, "
                "expected seconds (since the epoch or the log's start) below 9e9"
            )
        return sec * 1_000_000_000 + nsec, ok
    if f.time_kind == "nanoseconds":
        return _ints(_column(df, f.time["nanoseconds"], path, tw), path, f.time["nanoseconds"])
    x = _floats(_column(df, f.time["seconds"], path, tw), path, f.time["seconds"])
    x = x * f.time.get("scale", 1.0)
    ok = np.isfinite(x) & (np.abs(x) < 9e9)
    out = np.zeros(x.size, np.int64)
    out[ok] = np.rint(x[ok] * 1e9).astype(np.int64)
    return out, ok


def _yaw(x: np.ndarray, y: np.ndarray, z: np.ndarray, w: np.ndarray) -> np.ndarray:
    n = np.sqrt(x * x + y * y + z * z + w * w)
    with np.errstate(invalid="ignore", divide="ignore"):
        x, y, z, w = x / n, y / n, z / n, w / n
        yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.where(n > 0, yaw, np.nan)


def read_csv_file(
    path: str | os.PathLike[str],
    file_spec: FileSpec,
    *,
    vehicle: Mapping[str, Any] | None = None,
    truncated: str = "drop",
) -> CsvTable:
    """Read one CSV file of an import: stamps and SI signal values, no cleaning yet.

    Parameters
    ----------
    path : path-like
        The CSV file (a header line with column names, then one row per sample).
    file_spec : FileSpec
        From :func:`parse_import_spec`.
    vehicle : mapping, optional
        Vehicle parameters (config ``vehicle``) for ``divide_by_vehicle``.
    truncated : {"drop", "error"}
        A last row cut by an interrupted write (:func:`truncated_last_row`): dropped
        and counted (``CsvTable.truncated``), or an error (``log_policy.truncated_rows``).

    Returns
    -------
    CsvTable

    Raises
    ------
    CsvImportError
        File missing/unreadable, a column missing (lists the file's columns), a cell
        that is not a number (names line and content), nanoseconds out of range, a
        vehicle parameter missing.
    """
    path = os.fspath(path)
    df = _read_frame(path, file_spec)
    if len(df) == 0:
        raise CsvImportError(
            f"{path}: no data row below the header (columns {list(df.columns)}); "
            "expected one row per sample"
        )
    with open(path, "rb") as fh:
        fh.seek(-1, os.SEEK_END)
        ends_nl = fh.read(1) in (b"\n", b"\r")
    cut = truncated_last_row(ends_nl, df)
    if cut is not None:
        if truncated == "error":
            raise CsvImportError(
                f"{path}: line {len(df) + 1} (the last) looks cut by an interrupted write: "
                f"{cut}; expected complete rows (log_policy.truncated_rows: error)"
            )
        logging.getLogger("carfuse.logs.csv_import").warning(
            "%s: dropped the last row (line %d), a cut write: %s", path, len(df) + 1, cut
        )
        df = df.iloc[:-1]
    stamp, ok = _stamps(df, file_spec, path)
    cache: dict[str, np.ndarray] = {}

    def col(c: str, sname: str) -> np.ndarray:
        if c not in cache:
            cache[c] = _floats(_column(df, c, path, f"signal {sname!r}"), path, c)
        return cache[c]

    values: dict[str, np.ndarray] = {}
    for s in file_spec.signals.values():
        if s.quaternion is not None:
            v = _yaw(*(col(c, s.name) for c in s.quaternion))
        else:
            v = col(s.column, s.name).copy()  # type: ignore[arg-type]
            if s.multiply_by:
                v = v * col(s.multiply_by, s.name)
            if s.sign_of:
                v = v * np.sign(col(s.sign_of, s.name))
        v = v * s.scale
        if s.divide_by_vehicle:
            key = s.divide_by_vehicle
            if vehicle is None or key not in vehicle:
                raise CsvImportError(
                    f"{path}: signal {s.name!r}: divide_by_vehicle {key!r} needs config "
                    f"vehicle.{key}; vehicle has {sorted(vehicle or {})}"
                )
            r = _num(vehicle[key], f"vehicle.{key}", nonzero=True)
            v = v / r
        if s.offset:
            v = v + s.offset
        values[s.name] = v
    return CsvTable(
        path=path, stamp_ns=stamp, time_ok=ok, values=values, truncated=int(cut is not None)
    )


@dataclass
class ImportResult:
    """What :func:`import_csv_log` wrote.

    Attributes
    ----------
    path : pathlib.Path
        The bag.
    start_time_ns : int
        Absolute time of ``t = 0`` [ns].
    duration_s : float
        Last sample time [s].
    signals : dict of str to DataFrame
        The signals written (``t``, ``value``, ``stamp_ns``).
    repairs : dict of str to int
        Total repairs (:data:`carfuse.logs.timebase.REPAIR_KEYS`), plus
        ``cropped`` (samples outside the crop) and ``truncated`` (last rows cut by an
        interrupted write, dropped).
    files : dict of str to dict
        Per file: ``path``, ``rows``, ``kept``, ``repairs``, ``median_rate_hz``.
    crop_s : tuple of float or None
        The kept interval [s after the first stamp of the recording].
    aligned : dict of str to float
        Heading signal -> the constant offset added by ``align_heading`` [rad].
    """

    path: Path
    start_time_ns: int
    duration_s: float
    signals: dict[str, pd.DataFrame]
    repairs: dict[str, int]
    files: dict[str, dict[str, Any]] = field(default_factory=dict)
    crop_s: tuple[float, float] | None = None
    aligned: dict[str, float] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """JSON-able summary (the bag's ``carfuse.import`` metadata record)."""
        return {
            "start_time_ns": int(self.start_time_ns),
            "duration_s": float(self.duration_s),
            "repairs": dict(self.repairs),
            "files": self.files,
            "crop_s": None if self.crop_s is None else list(self.crop_s),
            "aligned_offset_rad": dict(self.aligned),
            "signals": {k: int(len(v)) for k, v in self.signals.items()},
        }


def import_csv_log(
    spec: Mapping[str, Any] | ImportSpec,
    topic_map: Mapping[str, Any],
    out_path: str | os.PathLike[str],
    *,
    name: str = "log",
    data_dir: str | os.PathLike[str] = ".",
    vehicle: Mapping[str, Any] | None = None,
    policy: CleanPolicy | Mapping[str, Any] | None = None,
    metadata: Mapping[str, Mapping[str, str]] | None = None,
) -> ImportResult:
    """Import one recording of CSV files as a ROS 2 bag, atomically.

    Parameters
    ----------
    spec : mapping or ImportSpec
        The import (module docstring).
    topic_map : mapping
        Where each signal goes in the bag (the profile's ``topic_map``).
    out_path : path-like
        Output ``.mcap`` (its directory is created).  Written to a temporary file and
        renamed on success, so a failed import leaves nothing behind.
    name : str
        The import's name (error messages).
    data_dir : path-like
        Base folder of the CSV paths (config ``data_dir``).
    vehicle : mapping, optional
        Config ``vehicle`` (for ``divide_by_vehicle``).
    policy : CleanPolicy or mapping, optional
        Config ``log_policy``.
    metadata : mapping, optional
        Extra MCAP metadata records (e.g. ``carfuse.provenance``); the record
        ``carfuse.import`` (the :meth:`ImportResult.summary`) is added.

    Returns
    -------
    ImportResult

    Raises
    ------
    CsvImportError
        Malformed spec or CSV (names file, column, key).
    carfuse.logs.timebase.TimebaseError
        Stamps the policy refuses (names file and signals).
    carfuse.logs.LogError
        From the writer (e.g. a field the message type lacks).
    """
    import json

    s = spec if isinstance(spec, ImportSpec) else parse_import_spec(spec, name, topic_map)
    p = CleanPolicy.from_dict(policy)
    specs = parse_topic_map(topic_map)
    _check_in_topic_map(s, specs)
    paths = dict(zip(s.files, import_inputs(s, s.name, data_dir), strict=True))
    total = dict.fromkeys(REPAIR_KEYS, 0)
    n_truncated = 0
    files_info: dict[str, dict[str, Any]] = {}
    # Per (file, topic): the cleaned absolute stamps (+ clock offset) and values.
    groups: list[tuple[str, list[str], np.ndarray, dict[str, np.ndarray]]] = []
    for key, f in s.files.items():
        table = read_csv_file(paths[key], f, vehicle=vehicle, truncated=p.truncated_rows)
        n_truncated += table.truncated
        file_groups, frep, kept = _clean_file(table, f, specs, p)
        groups += file_groups
        for k, v in frep.items():
            total[k] += v
        files_info[key] = _file_info(table, paths[key], kept, frep)
    start = int(min(int(g[2][0]) for g in groups))
    crop = None
    if s.crop_s is not None:
        crop = s.crop_s
    elif s.still is not None:
        crop = _still_crop(s, groups, start)
    n_cropped = 0
    if crop is not None:
        groups, n_cropped, start = _crop_groups(s.name, groups, crop, start)
    aligned = {}
    if s.align_heading is not None:
        groups, aligned = _align_heading(s, groups)
    n_unfilled = 0
    if s.resample is not None:
        groups, n_unfilled = _resample_groups(s, groups, start, specs)
    signals: dict[str, pd.DataFrame] = {}
    for _topic, names, st, vals in groups:
        t = (st - np.int64(start)).astype(np.float64) / 1e9
        for n in names:
            signals[n] = make_signal(t, vals[n], st)
    repairs = {**total, "cropped": n_cropped, "truncated": n_truncated}
    if s.resample is not None:
        repairs["unfilled_grid_points"] = n_unfilled
    duration = max(float(df["t"].iloc[-1]) for df in signals.values())
    result = ImportResult(
        path=Path(out_path),
        start_time_ns=start,
        duration_s=duration,
        signals=signals,
        repairs=repairs,
        files=files_info,
        crop_s=crop,
        aligned=aligned,
    )
    meta = dict(metadata or {})
    meta["carfuse.import"] = {
        "json": json.dumps({"name": s.name, **result.summary()}, sort_keys=True)
    }
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_bag(
        out,
        {n: df[["t", "value"]] for n, df in signals.items()},
        {n: specs[n].as_dict() for n in signals},
        start_time_ns=start,
        metadata=meta,
    )
    return result


def _check_in_topic_map(s: ImportSpec, specs: Mapping[str, Any]) -> None:
    """Refuse a signal of the import that the topic map ``specs`` does not place."""
    for f in s.files.values():
        for sname in f.signals:
            if sname not in specs:
                raise CsvImportError(
                    f"import.csv.{s.name}.files.{f.key}.signals.{sname}: not in the topic map"
                )


def _clean_file(table: CsvTable, f: FileSpec, specs, p: CleanPolicy):
    """The cleaned rows of one CSV file, one group per topic its signals go to.

    Parameters
    ----------
    table : CsvTable
        The file as read.
    f : FileSpec
    specs : mapping
        The parsed topic map.
    p : CleanPolicy

    Returns
    -------
    groups : list of (topic, names, stamps_ns, values)
        Absolute stamps [ns] of the kept rows plus the topic's clock offset, and the
        signals' values at them.
    repairs : dict of int
        Repairs summed over the file's topics.
    kept : int
        Most rows kept for one topic.
    """
    by_topic: dict[str, list[str]] = {}
    for sname in f.signals:
        by_topic.setdefault(specs[sname].topic, []).append(sname)
    frep = dict.fromkeys(REPAIR_KEYS, 0)
    kept = 0
    groups = []
    for topic, names in by_topic.items():
        t_abs = np.where(table.time_ok, table.stamp_ns.astype(np.float64) / 1e9, np.nan)
        what = f"{table.path}: signals {names} (topic {topic})"
        idx, rep = clean_rows(
            t_abs,
            {n: table.values[n] for n in names},
            p,
            stamp_ns=np.where(table.time_ok, table.stamp_ns, 0),
            what=what,
        )
        for k, v in rep.items():
            frep[k] += v
        c_ns = np.int64(round(specs[names[0]].clock_offset_s * 1e9))
        groups.append(
            (topic, names, table.stamp_ns[idx] + c_ns, {n: table.values[n][idx] for n in names})
        )
        kept = max(kept, int(idx.size))
        if idx.size == 0:
            raise CsvImportError(
                f"{table.path}: no usable row left for signals {names} "
                f"({table.stamp_ns.size} rows read; repairs {rep})"
            )
    return groups, frep, kept


def _file_info(table: CsvTable, path, kept: int, repairs: Mapping[str, int]) -> dict[str, Any]:
    """The import summary's entry of one file: rows read and kept, repairs, median rate [Hz]."""
    st = table.stamp_ns[table.time_ok]
    d = np.diff(np.sort(st)) / 1e9 if st.size > 1 else np.zeros(0)
    d = d[d > 0]
    return {
        "path": os.fspath(path),
        "rows": int(table.stamp_ns.size),
        "kept": kept,
        "repairs": repairs,
        "median_rate_hz": float(1.0 / np.median(d)) if d.size else 0.0,
    }


def _crop_groups(name: str, groups, crop: tuple[float, float], start: int):
    """Keep the samples inside ``crop`` [s after ``start``, ns]; refuse a group left empty.

    Returns
    -------
    groups : list
        The cropped groups.
    n_cropped : int
        Samples dropped.
    start : int
        The new start [ns]: the crop's beginning.
    """
    lo = start + int(round(crop[0] * 1e9))
    hi = start + int(round(crop[1] * 1e9))
    n_cropped = 0
    new_groups = []
    for topic, names, st, vals in groups:
        keep = (st >= lo) & (st <= hi)
        n_cropped += int((~keep).sum())
        if not keep.any():
            raise CsvImportError(
                f"import.csv.{name}: the crop [{crop[0]:g}, {crop[1]:g}] s leaves no "
                f"sample of signals {names} (topic {topic})"
            )
        new_groups.append((topic, names, st[keep], {n: v[keep] for n, v in vals.items()}))
    return new_groups, n_cropped, lo


def _still_crop(
    s: ImportSpec,
    groups: list[tuple[str, list[str], np.ndarray, dict[str, np.ndarray]]],
    start: int,
) -> tuple[float, float]:
    st_spec = s.still or {}
    name = st_spec["signal"]
    for _topic, names, st, vals in groups:
        if name in names:
            sig = pd.DataFrame({"t": (st - np.int64(start)) / 1e9, "value": vals[name]})
            break
    else:  # pragma: no cover - parse_import_spec checked the name
        raise CsvImportError(f"import.csv.{s.name}.still.signal: {name!r} not imported")
    segs = find_still_segments(sig, st_spec["max_abs"], st_spec["min_duration_s"])
    if not segs:
        longest = find_still_segments(sig, st_spec["max_abs"], 0.0)
        best = f"{longest[0][1] - longest[0][0]:.3g} s" if longest else "none"
        raise CsvImportError(
            f"import.csv.{s.name}.still: no segment of at least {st_spec['min_duration_s']:g} s "
            f"where |{name}| <= {st_spec['max_abs']:g} (longest still run: {best}); the "
            "recording has no usable still part"
        )
    a, b = segs[0]
    m = st_spec["margin_s"]
    if b - a - 2 * m <= 0:
        raise CsvImportError(
            f"import.csv.{s.name}.still.margin_s: {m:g} s on each side leaves nothing of the "
            f"{b - a:.3g} s still segment"
        )
    return (a + m, b - m)


def _align_heading(s: ImportSpec, groups):
    """Add a constant to a heading so that it starts on its reference (initial alignment).

    An AHRS yaw (or a compass before its declination is known) measures heading from an
    arbitrary origin; a vehicle aligns it once from a known start heading. The offset is
    the circular mean of ``reference - signal`` over the first ``window_s`` seconds of
    the signal (the reference interpolated, unwrapped, at the signal's stamps); only
    the start is used, so the rest of the log still shows the heading's drift.
    """
    a = s.align_heading or {}
    sig_name, ref_name, window = a["signal"], a["reference"], a["window_s"]
    sig = ref = None
    for _topic, names, st, vals in groups:
        if sig_name in names:
            sig = (st, vals[sig_name])
        if ref_name in names:
            ref = (st, vals[ref_name])
    assert sig is not None and ref is not None  # parse_import_spec checked the names
    st, v = sig
    rst, rv = ref
    w = st <= st[0] + np.int64(round(window * 1e9))
    w &= (st >= rst[0]) & (st <= rst[-1])
    if not w.any():
        raise CsvImportError(
            f"import.csv.{s.name}.align_heading: no sample of {sig_name!r} in its first "
            f"{window:g} s lies within the span of {ref_name!r}"
        )
    t0 = min(int(st[0]), int(rst[0]))
    r_at = np.interp((st[w] - t0) / 1e9, (rst - t0) / 1e9, np.unwrap(rv))
    off = float(np.angle(np.mean(np.exp(1j * (r_at - v[w])))))
    out = []
    for topic, names, stt, vals in groups:
        if sig_name in names:
            vals = dict(vals)
            x = vals[sig_name] + off
            x = np.mod(x + np.pi, 2.0 * np.pi) - np.pi
            vals[sig_name] = np.where(x == -np.pi, np.pi, x)
        out.append((topic, names, stt, vals))
    return out, {sig_name: off}


def _resample_groups(s: ImportSpec, groups, start: int, specs):
    """Put every topic on one uniform grid ``k dt`` from the log's start (``resample``).

    For logs whose consumers need uniform sampling (e.g. the noise stage's AR fits).
    :func:`carfuse.logs.timebase.resample_signals` per topic (headings, i.e. signals
    the map writes with ``transform: yaw``, unwrapped first); a grid point where a
    signal of the topic has no value (a gap, outside its span) is left out of that
    topic and counted.
    """
    from carfuse.logs.timebase import resample_signals

    r = s.resample or {}
    dt = r["dt"]
    end = max(int(g[2][-1]) for g in groups)
    t1 = (end - start) / 1e9
    out, n_unfilled = [], 0
    for topic, names, st, vals in groups:
        t = (st - np.int64(start)).astype(np.float64) / 1e9
        sig = {n: make_signal(t, vals[n]) for n in names}
        angles = [n for n in names if specs[n].transform == "yaw"]
        tab = resample_signals(
            sig, dt, r["method"], t0=0.0, t1=t1, max_gap_s=r["max_gap_s"], angles=angles
        )
        ok = tab[names].notna().all(axis=1).to_numpy()
        n_unfilled += int((~ok).sum())
        if not ok.any():
            raise CsvImportError(
                f"import.csv.{s.name}.resample: no grid point of topic {topic} has a value "
                f"for all of {names}"
            )
        grid = tab["t"].to_numpy()[ok]
        new_st = np.int64(start) + np.rint(grid * 1e9).astype(np.int64)
        out.append((topic, names, new_st, {n: tab[n].to_numpy()[ok] for n in names}))
    return out, n_unfilled
