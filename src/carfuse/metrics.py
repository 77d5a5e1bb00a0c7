"""The metrics contract: flat ``stage.name`` keys, one file per stage, one merged file.

Each stage writes ``results/<stage>/metrics.json`` (a JSON artifact of kind
``metrics`` whose ``data`` is a flat mapping); the rule ``metrics`` merges them into
``results/metrics.json``. Values are numbers, booleans or short strings.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from carfuse.artifacts import read_json_artifact, write_json_artifact
from carfuse.errors import CarfuseError

__all__ = [
    "METRIC_KEY_RE",
    "MetricsError",
    "validate_metrics",
    "write_metrics",
    "read_metrics",
    "merge_metrics",
]

#: A metric key: the stage name, then one or more dot-separated parts.
METRIC_KEY_RE = re.compile(r"^[a-z][a-z0-9_]*(\.[a-z0-9_]+)+$")
_MAX_STR = 64


class MetricsError(CarfuseError):
    """A metric key or value breaks the contract."""


def validate_metrics(
    metrics: Mapping[str, Any], stage: str | None = None, source: str = ""
) -> dict:
    """Check keys and values; return a plain dict with Python scalars.

    Parameters
    ----------
    metrics : mapping
        ``key -> number | bool | str``.
    stage : str, optional
        If given, every key must start with ``stage + "."``.
    source : str
        Named in error messages (a file or a stage).
    """
    out: dict[str, Any] = {}
    where = f"{source}: " if source else ""
    for key, value in metrics.items():
        if not isinstance(key, str) or not METRIC_KEY_RE.match(key):
            raise MetricsError(
                f"{where}metric key {key!r} is not of the form 'stage.name' "
                f"(lower case, digits, '_', dot-separated)"
            )
        if stage is not None and not key.startswith(stage + "."):
            raise MetricsError(f"{where}metric key {key!r} must start with '{stage}.'")
        if hasattr(value, "dtype") and hasattr(value, "item"):
            value = value.item()  # numpy scalar -> Python scalar
        if isinstance(value, bool):
            out[key] = value
        elif isinstance(value, int):
            out[key] = value
        elif isinstance(value, float):
            if not math.isfinite(value):
                raise MetricsError(f"{where}metric {key!r} is not finite ({value})")
            out[key] = value
        elif isinstance(value, str):
            if len(value) > _MAX_STR:
                raise MetricsError(f"{where}metric {key!r}: string longer than {_MAX_STR} chars")
            out[key] = value
        else:
            raise MetricsError(
                f"{where}metric {key!r} has a {type(value).__name__}; expected number, bool or str"
            )
    return out


def write_metrics(
    path: str | os.PathLike, metrics: Mapping[str, Any], prov: Mapping[str, Any], stage: str
) -> Path:
    """Validate and write a stage's ``metrics.json`` atomically."""
    clean = validate_metrics(metrics, stage=stage, source=os.fspath(path))
    return write_json_artifact(path, "metrics", dict(sorted(clean.items())), prov)


def read_metrics(path: str | os.PathLike) -> dict[str, Any]:
    """The flat metrics mapping of a stage file or of the merged file."""
    return dict(read_json_artifact(path, kind="metrics")["data"])


def merge_metrics(paths: Iterable[str | os.PathLike]) -> dict[str, Any]:
    """Merge stage metric files; a key written by two files is an error.

    Returns
    -------
    dict
        Sorted flat mapping of all metrics.
    """
    merged: dict[str, Any] = {}
    origin: dict[str, str] = {}
    for p in paths:
        for k, v in read_metrics(p).items():
            if k in merged:
                raise MetricsError(f"metric {k!r} is written by both {origin[k]} and {p}")
            merged[k] = v
            origin[k] = os.fspath(p)
    return dict(sorted(merged.items()))
