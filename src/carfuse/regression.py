"""Metric regression check: the CI configuration's metrics against a committed baseline.

The CI profile (``config/ci.yaml``) runs the whole chain small but real. Its merged
``results/metrics.json`` is compared with ``tests/regression/baseline_metrics.json``,
which holds, per metric, the accepted value, a *direction* and a *tolerance*:

direction
    ``lower`` (errors: lower is better), ``higher`` (fit percentages, coverage:
    higher is better), ``band`` (estimates and p-values: neither side is better,
    stay inside the band) or ``equal`` (config echoes, ranks, model names: must
    not change). Set from the metric's name by :data:`DIRECTION_RULES` (first
    match wins), never from a list of metric names.
tolerance
    For numbers ``{"abs": t}`` (or, edited by hand, ``{"rel": r}`` meaning
    ``r * |baseline|``); for strings and booleans ``{"allowed": [...]}``.
    :func:`derive_baseline` derives them from the spread over K Monte-Carlo master
    seeds (``t = max(k_sigma * std, max |x_seed - x_baseline|, abs_floor,
    rel_floor * |x_baseline|)``; every integer seed key of the config, see
    :func:`seed_keys`, is shifted per run), so the size of change that counts is
    measured, not guessed.

Every deviation beyond the tolerance fails, in either direction: a *regressed*
metric obviously, an *improved* one too (so that the baseline is updated on
purpose, with ``make regression-accept``), as well as a metric that disappeared
(*missing*) and one that is not in the baseline (*new*). Only the direction
decides the verdict's name. The failure report is a table of every metric.

Commands (``python -m carfuse.regression <command> --help``)::

    run                 run the CI configuration into a work directory
    check               run it (or take --metrics FILE) and compare with the baseline
    accept              write the current values into the baseline, keep tolerances
    derive-tolerances   run K master seeds, write values + seed-derived tolerances

The library never imports Snakemake: the workflow is run as a subprocess.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from carfuse import __version__
from carfuse.artifacts import (
    ArtifactError,
    atomic_write,
    config_sha256,
    dumps_canonical,
    git_state,
    package_versions,
    read_json_artifact,
    write_json_artifact,
)
from carfuse.config import load_yaml, merge_config
from carfuse.errors import CarfuseError
from carfuse.metrics import METRIC_KEY_RE, read_metrics

__all__ = [
    "BASELINE_KIND",
    "BASELINE_SCHEMA_VERSION",
    "DIRECTIONS",
    "DIRECTION_RULES",
    "RegressionError",
    "Row",
    "Report",
    "default_repo",
    "direction_for",
    "merge_config",
    "ci_config",
    "run_ci",
    "compare_metrics",
    "derive_baseline",
    "accept_baseline",
    "read_baseline",
    "write_baseline",
    "baseline_provenance",
    "seed_list",
    "seed_keys",
    "scale_config",
    "main",
]

#: ``kind`` of the baseline file's JSON envelope (see :mod:`carfuse.artifacts`).
BASELINE_KIND = "regression_baseline"
#: Layout version of the baseline's ``data``.
BASELINE_SCHEMA_VERSION = 1

#: Allowed directions.
DIRECTIONS = ("lower", "higher", "band", "equal")

#: Direction of a metric from its name: ``(pattern, direction, why)``; the pattern is
#: searched in the last dot-separated part of the key, first match wins. Metrics that
#: match nothing are ``equal`` when a string, boolean or integer, ``band`` otherwise.
DIRECTION_RULES: tuple[tuple[str, str, str], ...] = (
    (
        r"^(n|num)_|^(duration|sample_time|dt)(_[a-z]+)?$|^seed$",
        "equal",
        "config echo or count: must equal",
    ),
    (r"^rank(_|$)|^dof$", "equal", "rank / degrees of freedom: must equal"),
    (r"(^|_)(model|kind|method)$", "equal", "model choice: must equal"),
    (
        r"(^|_)p$|(^|_)p_?value$",
        "band",
        "p-value: not better when higher, must stay within the band",
    ),
    (
        r"(^|_)err(_|$)|error|(^|_)r?mse(_|$)|^condition_number$|(^|_)cond$",
        "lower",
        "error / condition number: lower is better",
    ),
    (
        r"fit_percent|in_bounds_fraction|covers_truth|covered|coverage",
        "higher",
        "fit / consistency / coverage: higher is better",
    ),
)

_RULES = tuple((re.compile(p), d, why) for p, d, why in DIRECTION_RULES)

#: Default tolerance rule (see :func:`derive_baseline`).
DEFAULT_K_SIGMA = 3.0
DEFAULT_ABS_FLOOR = 1e-12
DEFAULT_REL_FLOOR = 1e-6
#: Default step between the master seeds of :func:`seed_list`.
DEFAULT_SEED_STEP = 1000

_RULE_TEXT = (
    "numbers: tolerance_abs = max(k_sigma * std_seeds (ddof=1), max_i |x_i - x_baseline|, "
    "abs_floor, rel_floor * |x_baseline|) over the K master seeds (x_baseline is the run "
    "with the CI configuration's own seed, one of the K); strings and booleans: allowed = "
    "the values seen over the K seeds"
)


class RegressionError(CarfuseError):
    """A baseline or metrics file is malformed, or the CI run failed."""


# --------------------------------------------------------------------------- rules
def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _categorical(v: Any) -> bool:
    return isinstance(v, (str, bool))


def direction_for(key: str, value: Any) -> tuple[str, str]:
    """Direction of a metric from its name (and type).

    Parameters
    ----------
    key : str
        Metric key ``stage.part...``.
    value : number, bool or str
        A value of the metric (decides the fallback for unmatched names).

    Returns
    -------
    direction : str
        One of :data:`DIRECTIONS`.
    why : str
        The rule that decided it.
    """
    last = key.rsplit(".", 1)[-1]
    for rx, direction, why in _RULES:
        if rx.search(last):
            if direction in ("lower", "band") and isinstance(value, str):
                return "equal", "string value: must equal"
            return direction, why
    if isinstance(value, (str, bool)):
        return "equal", "string or boolean: must equal"
    if isinstance(value, int):
        return "equal", "integer without a direction rule: must equal"
    return "band", "estimate without a direction rule: stay within the band"


# ------------------------------------------------------------------ config and run
def default_repo() -> Path:
    """The carfuse checkout: the source tree's root (editable install), else the cwd."""
    here = Path(__file__).resolve().parents[2]
    if (here / "Snakefile").is_file():
        return here
    cwd = Path.cwd()
    for p in (cwd, *cwd.parents):
        if (p / "Snakefile").is_file():
            return p
    raise RegressionError(
        "cannot find the carfuse checkout (a directory with a Snakefile); pass --repo"
    )


def _load_yaml(path: Path) -> dict[str, Any]:
    # the workflow's own reader (carfuse.config): the same YAML 1.2 numbers, the same errors
    doc = load_yaml(path)
    if doc is None:
        return {}
    if not isinstance(doc, dict):
        raise RegressionError(f"{path}: expected a mapping at top level")
    return doc


def ci_config(
    repo: Path, configfiles: Sequence[str | os.PathLike] = (), overrides: Mapping[str, Any] = ()
) -> dict[str, Any]:
    """The configuration a CI run sees: config.yaml, then ci.yaml, then extras, then overrides.

    Parameters
    ----------
    repo : Path
        The checkout.
    configfiles : sequence of path-like
        Extra ``--configfile`` files after ``config/ci.yaml``.
    overrides : mapping
        ``--config`` values (top-level keys).
    """
    cfg = _load_yaml(repo / "config" / "config.yaml")
    for f in (repo / "config" / "ci.yaml", *map(Path, configfiles)):
        cfg = merge_config(cfg, _load_yaml(Path(f)))
    return merge_config(cfg, dict(overrides))


def seed_list(base_seed: int, k: int, step: int = DEFAULT_SEED_STEP) -> list[int]:
    """K master seeds ``base_seed + i * step``, i = 0..K-1 (the first is the CI seed).

    ``step`` must exceed every scenario's ``seed_offset``, so that no two runs share
    a scenario seed (``derive-tolerances`` checks this).
    """
    if k < 2:
        raise RegressionError(f"--seeds must be at least 2 to measure a spread, got {k}")
    if step < 1:
        raise RegressionError(f"--seed-step must be positive, got {step}")
    return [int(base_seed) + i * int(step) for i in range(k)]


#: A config key holding a seed: ``seed``, ``base_seed``, ``mc_seed``, ... (not ``seed_offset``).
SEED_KEY_RE = re.compile(r"(^|_)seed$")


def seed_keys(config: Mapping[str, Any], prefix: str = "") -> list[str]:
    """Dotted paths of every integer seed in ``config`` (keys matching ``(^|_)seed$``).

    ``derive-tolerances`` shifts all of them per run, so a stage seeded from its own
    config key (e.g. a Monte-Carlo's ``base_seed``) varies with the master seed.
    """
    out = []
    for k, v in config.items():
        path = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out += seed_keys(v, path + ".")
        elif SEED_KEY_RE.search(str(k)) and isinstance(v, int) and not isinstance(v, bool):
            out.append(path)
    return sorted(out)


def _seed_overlay(config: Mapping[str, Any], keys: Sequence[str], shift: int) -> dict[str, Any]:
    """A config fragment setting each seed key to its value + ``shift``."""
    overlay: dict[str, Any] = {}
    for path in keys:
        parts = path.split(".")
        src: Any = config
        dst = overlay
        for p in parts[:-1]:
            src = src[p]
            dst = dst.setdefault(p, {})
        dst[parts[-1]] = int(src[parts[-1]]) + int(shift)
    return overlay


def scale_config(config: Mapping[str, Any], factors: Mapping[str, Any]) -> dict[str, Any]:
    """A config fragment multiplying numbers of ``config`` by ``factors``.

    Parameters
    ----------
    config : mapping
        The configuration (e.g. :func:`ci_config`).
    factors : mapping
        Same nesting as ``config``, numbers at the leaves: the factor for that key.

    Returns
    -------
    dict
        ``factors`` with every leaf replaced by ``factor * config value``, ready to be
        written as a ``--configfile`` (a perturbation stays relative to the defaults).

    Raises
    ------
    RegressionError
        When a key is absent from ``config`` or its value is not a number.
    """
    out: dict[str, Any] = {}
    for k, f in factors.items():
        if not isinstance(config, Mapping) or k not in config:
            raise RegressionError(f"scale: key {k!r} is not in the configuration")
        if isinstance(f, Mapping):
            out[k] = scale_config(config[k], f)
        elif _is_number(f) and _is_number(config[k]):
            out[k] = float(f) * config[k]
        else:
            raise RegressionError(
                f"scale: key {k!r}: factor {f!r} and value {config[k]!r} must both be numbers"
            )
    return out


def _snakemake_exe() -> str:
    cand = Path(sys.executable).with_name("snakemake")
    if cand.is_file():
        return str(cand)
    found = shutil.which("snakemake")
    if found is None:
        raise RegressionError("snakemake executable not found beside Python nor on PATH")
    return found


def _format_override(key: str, value: Any) -> str:
    if not re.fullmatch(r"[A-Za-z_][\w-]*\w", key) or isinstance(value, Mapping):
        raise RegressionError(
            f"--config override {key!r}: only top-level scalar keys; put nested values in a "
            "--configfile (Snakemake parses nested --config values as strings)"
        )
    return f"{key}={value}"


#: Seconds a stopped run gets to shut down before it is killed: Snakemake catches
#: SIGTERM to finish its jobs and was seen to hang there for good once the scheduler's
#: solver (cbc) had died of the same signal.
STOP_GRACE_S = 10.0


def _stop_group(proc: subprocess.Popen) -> None:
    """SIGTERM to the run's process group, then SIGKILL after :data:`STOP_GRACE_S`."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout=STOP_GRACE_S)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def run_ci(
    workdir: str | os.PathLike,
    repo: str | os.PathLike | None = None,
    configfiles: Sequence[str | os.PathLike] = (),
    overrides: Mapping[str, Any] | None = None,
    cores: int = 2,
    timeout_s: float | None = 1800.0,
    targets: Sequence[str] = (),
) -> Path:
    """Run the CI configuration in ``workdir``; return the path of ``results/metrics.json``.

    Runs ``snakemake -s <repo>/Snakefile -d <workdir> --configfile <repo>/config/ci.yaml
    [configfiles...] [--config k=v...] --cores <cores>`` with the default target. The
    Snakefile's ``configfile: "config/config.yaml"`` is resolved against the work
    directory, so ``<repo>/config/config.yaml`` is copied there first. An existing
    work directory is reused: Snakemake reruns only what changed.

    Parameters
    ----------
    workdir : path-like
        Work directory (created if needed). The Snakemake output goes to
        ``<workdir>/ci_run.log``.
    repo : path-like, optional
        The checkout (default :func:`default_repo`).
    configfiles : sequence of path-like
        Extra profiles applied after ``config/ci.yaml`` (perturbations).
    overrides : mapping, optional
        Top-level ``--config`` values, e.g. ``{"seed": 7}``.
    cores : int
        ``--cores``.
    timeout_s : float, optional
        Wall-clock limit of the run [s].
    targets : sequence of str
        Snakemake targets; empty (default) = the default target, the whole chain
        (figures, tables and report included). ``["results/metrics.json"]`` runs
        only what the metrics need.

    Raises
    ------
    RegressionError
        When Snakemake fails (with the tail of its log) or writes no metrics.
    """
    repo = Path(repo) if repo is not None else default_repo()
    wd = Path(workdir).resolve()
    (wd / "config").mkdir(parents=True, exist_ok=True)
    # Always refresh the copy: a reused work directory must not run a stale default.
    shutil.copy(repo / "config" / "config.yaml", wd / "config" / "config.yaml")
    cmd = [
        _snakemake_exe(),
        "-s",
        str(repo / "Snakefile"),
        "-d",
        str(wd),
        "--cores",
        str(int(cores)),
        "--configfile",
        str(repo / "config" / "ci.yaml"),
        *(str(Path(f).resolve()) for f in configfiles),
    ]
    if overrides:
        cmd += ["--config", *(_format_override(k, v) for k, v in overrides.items())]
    if targets:
        cmd += ["--", *targets]
    env = dict(os.environ)
    # Small-matrix loops are slower with two BLAS threads on a shared 2-core machine.
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    env.setdefault("MPLBACKEND", "Agg")
    log = wd / "ci_run.log"
    with open(log, "w", encoding="utf-8") as fh:
        fh.write("$ " + " ".join(cmd) + "\n")
        fh.flush()
        # Own process group: on a timeout the whole run (Snakemake and its jobs) stops.
        proc = subprocess.Popen(
            cmd, stdout=fh, stderr=subprocess.STDOUT, env=env, start_new_session=True
        )
        try:
            returncode = proc.wait(timeout=timeout_s)
        except BaseException as exc:  # timeout or Ctrl-C
            _stop_group(proc)
            if isinstance(exc, subprocess.TimeoutExpired):
                raise RegressionError(
                    f"CI run in {wd} exceeded {timeout_s} s (log: {log})"
                ) from exc
            raise
    if returncode != 0:
        tail = log.read_text(encoding="utf-8", errors="replace")[-4000:]
        raise RegressionError(f"CI run failed (exit {returncode}); log {log}:\n{tail}")
    out = wd / "results" / "metrics.json"
    if not out.is_file():
        raise RegressionError(f"CI run in {wd} wrote no results/metrics.json (log: {log})")
    return out


# --------------------------------------------------------------------- comparison
@dataclasses.dataclass(frozen=True)
class Row:
    """One metric of the comparison.

    Attributes
    ----------
    metric : str
    baseline, now : number, bool, str or None
        ``None`` when absent on that side.
    tolerance : str
        Human-readable tolerance.
    direction : str
    verdict : str
        ``ok``, ``regressed``, ``improved``, ``changed``, ``type changed``,
        ``missing`` or ``new``.
    fails : bool
        Whether this row makes the check fail.
    """

    metric: str
    baseline: Any
    now: Any
    tolerance: str
    direction: str
    verdict: str
    fails: bool


@dataclasses.dataclass(frozen=True)
class Report:
    """Result of :func:`compare_metrics`: one :class:`Row` per metric (sorted)."""

    rows: tuple[Row, ...]

    @property
    def passed(self) -> bool:
        """True when no row fails."""
        return not any(r.fails for r in self.rows)

    def counts(self) -> dict[str, int]:
        """Number of rows per verdict."""
        out: dict[str, int] = {}
        for r in self.rows:
            out[r.verdict] = out.get(r.verdict, 0) + 1
        return dict(sorted(out.items()))

    def summary(self) -> str:
        """One line: counts per verdict and PASS/FAIL."""
        c = ", ".join(f"{n} {v}" for v, n in self.counts().items())
        return f"regression check: {len(self.rows)} metrics ({c}): " + (
            "PASS" if self.passed else "FAIL"
        )

    def table(self) -> str:
        """Every metric as a fixed-width text table (metric, baseline, now, tolerance, ...)."""
        head = ("metric", "baseline", "now", "tolerance", "direction", "verdict")
        body = [
            (
                r.metric,
                _fmt(r.baseline),
                _fmt(r.now),
                r.tolerance,
                r.direction,
                r.verdict + (" *" if r.fails else ""),
            )
            for r in self.rows
        ]
        widths = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]

        def line(cells: Sequence[str]) -> str:
            return "  ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)).rstrip()

        out = [line(head), line(["-" * w for w in widths]), *map(line, body)]
        return "\n".join(out) + "\n(* = fails the check)"


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def _tol_text(entry: Mapping[str, Any]) -> str:
    tol = entry["tolerance"]
    if "allowed" in tol:
        allowed = tol["allowed"]
        if len(allowed) == 1:
            return "exact"
        return "in {" + ", ".join(_fmt(a) for a in allowed) + "}"
    if "abs" in tol:
        return f"±{tol['abs']:.3g}" if tol["abs"] > 0 else "exact"
    return f"±{tol['rel']:.3g} rel"


def _same(a: Any, b: Any) -> bool:
    # JSON true == 1 in Python; a metric that changes type must not compare equal.
    return type(a) is type(b) and a == b


def _check_entry(key: str, entry: Any, where: str) -> None:
    if not isinstance(entry, Mapping):
        raise RegressionError(f"{where}: metric {key!r}: expected an object, got {entry!r}")
    for field in ("value", "direction", "tolerance"):
        if field not in entry:
            raise RegressionError(f"{where}: metric {key!r}: field '{field}' missing")
    if entry["direction"] not in DIRECTIONS:
        raise RegressionError(
            f"{where}: metric {key!r}: field 'direction' is {entry['direction']!r}, "
            f"expected one of {list(DIRECTIONS)}"
        )
    tol = entry["tolerance"]
    value = entry["value"]
    if not isinstance(tol, Mapping) or len(tol) != 1:
        raise RegressionError(
            f"{where}: metric {key!r}: field 'tolerance' must be one of "
            "{'abs': t}, {'rel': r}, {'allowed': [...]}"
        )
    if _categorical(value):
        if "allowed" not in tol or not isinstance(tol["allowed"], list):
            raise RegressionError(
                f"{where}: metric {key!r}: a string/boolean needs tolerance {{'allowed': [...]}}"
            )
    elif _is_number(value):
        kind = next(iter(tol))
        if kind not in ("abs", "rel") or not _is_number(tol[kind]) or tol[kind] < 0:
            raise RegressionError(
                f"{where}: metric {key!r}: a number needs tolerance {{'abs': t}} or "
                f"{{'rel': r}} with t, r >= 0, got {dict(tol)!r}"
            )
    else:
        raise RegressionError(
            f"{where}: metric {key!r}: field 'value' must be a number, bool or str, got {value!r}"
        )


def compare_metrics(
    baseline: Mapping[str, Any],
    now: Mapping[str, Any],
    allow_improvements: bool = False,
    source: str = "baseline",
) -> Report:
    """Compare current metrics with a baseline's metric entries.

    Parameters
    ----------
    baseline : mapping
        The baseline's ``data["metrics"]``: ``key -> {"value", "direction",
        "tolerance", ...}``.
    now : mapping
        Flat current metrics ``key -> number | bool | str``.
    allow_improvements : bool
        When True an *improved* metric is reported but does not fail.
    source : str
        Named in error messages.

    Returns
    -------
    Report
    """
    rows = []
    for key in sorted(set(baseline) | set(now)):
        if key not in baseline:
            d, _ = direction_for(key, now[key])
            rows.append(Row(key, None, now[key], "-", d, "new", True))
            continue
        entry = baseline[key]
        _check_entry(key, entry, source)
        b, d, tol = entry["value"], entry["direction"], entry["tolerance"]
        tol_txt = _tol_text(entry)
        if key not in now:
            rows.append(Row(key, b, None, tol_txt, d, "missing", True))
            continue
        x = now[key]
        if _categorical(b):
            if any(_same(x, a) for a in tol["allowed"]):
                verdict = "ok"
            elif type(x) is not type(b):
                verdict = "type changed"
            elif d == "higher" and isinstance(b, bool):
                verdict = "improved" if x else "regressed"
            else:
                verdict = "changed"
        elif not _is_number(x):
            verdict = "type changed"
        else:
            allowed = tol["abs"] if "abs" in tol else tol["rel"] * abs(b)
            delta = float(x) - float(b)
            if abs(delta) <= allowed:
                verdict = "ok"
            elif d == "lower":
                verdict = "regressed" if delta > 0 else "improved"
            elif d == "higher":
                verdict = "improved" if delta > 0 else "regressed"
            else:
                verdict = "changed"
        fails = verdict != "ok" and not (verdict == "improved" and allow_improvements)
        rows.append(Row(key, b, x, tol_txt, d, verdict, fails))
    return Report(tuple(rows))


# --------------------------------------------------------------- baseline building
def _like(v: Any, b: Any) -> bool:
    """Whether ``v`` is of the baseline value ``b``'s kind (same type, or both numbers)."""
    return type(v) is type(b) if _categorical(b) else _is_number(v)


def _jsonkey(v: Any) -> str:
    return _fmt(v) if not isinstance(v, str) else v


def derive_baseline(
    runs: Sequence[Mapping[str, Any]],
    seeds: Sequence[int],
    base_index: int = 0,
    k_sigma: float = DEFAULT_K_SIGMA,
    abs_floor: float = DEFAULT_ABS_FLOOR,
    rel_floor: float = DEFAULT_REL_FLOOR,
) -> dict[str, Any]:
    """Baseline values and seed-derived tolerances from K runs with different master seeds.

    Parameters
    ----------
    runs : sequence of mapping, length K >= 2
        Flat metrics of each run.
    seeds : sequence of int, length K
        The master seed of each run (recorded).
    base_index : int
        Which run is the baseline (the CI configuration's own seed).
    k_sigma : float
        Multiple of the seed standard deviation (ddof = 1) allowed.
    abs_floor, rel_floor : float
        Smallest tolerance, absolute and relative to ``|baseline|``: the room for
        numerically deterministic metrics (no seed spread), e.g. floating-point
        differences between BLAS builds.

    Returns
    -------
    dict
        The baseline's ``data``: ``tolerance_rule`` (K, seeds, the rule) and
        ``metrics`` (``key -> {"value", "direction", "why", "tolerance", "spread"}``).

    A metric that some seeds do not write, or write with another type, is derived
    from the seeds that write it like the baseline run does; a metric the baseline
    run does not write is left out. Both are listed in ``tolerance_rule["notes"]``:
    a seed-dependent metric set is a finding about the stage, not a reason to lose
    the derivation.

    Raises
    ------
    RegressionError
        When K < 2 or the seeds do not match the runs.
    """
    k = len(runs)
    if k < 2 or len(seeds) != k:
        raise RegressionError(
            f"need K >= 2 runs with one seed each, got {k} runs, {len(seeds)} seeds"
        )
    if not 0 <= base_index < k:
        raise RegressionError(f"base_index {base_index} outside 0..{k - 1}")
    base = runs[base_index]
    metrics: dict[str, Any] = {}
    notes: list[str] = []
    others = sorted({key for r in runs for key in r} - set(base))
    for key in others:
        by = [int(s) for s, r in zip(seeds, runs, strict=True) if key in r]
        notes.append(f"{key}: not written at the baseline seed, only at seeds {by}: left out")
    for key in sorted(base):
        b = base[key]
        absent = [int(s) for s, r in zip(seeds, runs, strict=True) if key not in r]
        other = [
            int(s) for s, r in zip(seeds, runs, strict=True) if key in r and not _like(r[key], b)
        ]
        vals = [r[key] for r in runs if key in r and _like(r[key], b)]
        if absent:
            notes.append(f"{key}: not written at seeds {absent}; spread from {len(vals)} seeds")
        if other:
            notes.append(f"{key}: another type at seeds {other}; spread from {len(vals)} seeds")
        direction, why = direction_for(key, b)
        if _categorical(b):
            metrics[key] = _categorical_entry(key, b, vals, direction, why, notes)
        else:
            floors = (k_sigma, abs_floor, rel_floor)
            metrics[key] = _numeric_entry(key, b, vals, direction, why, notes, floors)
    return {
        "tolerance_rule": {
            "n_seeds": k,
            "seeds": [int(s) for s in seeds],
            "baseline_seed": int(seeds[base_index]),
            "k_sigma": float(k_sigma),
            "abs_floor": float(abs_floor),
            "rel_floor": float(rel_floor),
            "rule": _RULE_TEXT,
            "notes": notes,
        },
        "metrics": metrics,
    }


def _categorical_entry(key, b, vals, direction, why, notes) -> dict[str, Any]:
    """Baseline entry of a string/boolean metric: the values seen over the seeds are allowed.

    ``b``: the baseline run's value; ``vals``: the value at every seed that writes it
    like the baseline; ``notes`` is appended to when an ``equal`` metric varies.
    """
    seen: list[Any] = []
    counts: dict[str, int] = {}
    for v in vals:
        if not any(_same(v, a) for a in seen):
            seen.append(v)
        counts[_jsonkey(v)] = counts.get(_jsonkey(v), 0) + 1
    if len(seen) > 1 and direction == "equal":
        notes.append(f"{key}: direction 'equal' but varies over seeds ({counts})")
    return {
        "value": b,
        "direction": direction,
        "why": why,
        "tolerance": {"allowed": sorted(seen, key=_jsonkey)},
        "spread": {"n": len(vals), "counts": dict(sorted(counts.items()))},
    }


def _numeric_entry(key, b, vals, direction, why, notes, floors) -> dict[str, Any]:
    """Baseline entry of a numeric metric: tolerance from the seed spread and the floors.

    ``floors``: ``(k_sigma, abs_floor, rel_floor)``; the tolerance is the largest of
    ``k_sigma`` seed standard deviations, the largest deviation from the baseline,
    ``abs_floor`` and ``rel_floor |b|``. ``notes`` is appended to when an ``equal``
    metric varies.
    """
    k_sigma, abs_floor, rel_floor = floors
    x = np.asarray(vals, dtype=float)
    std = float(np.std(x, ddof=1)) if x.size > 1 else 0.0
    max_dev = float(np.max(np.abs(x - float(b))))
    tol = max(k_sigma * std, max_dev, abs_floor, rel_floor * abs(float(b)))
    if k_sigma * std > max(abs_floor, rel_floor * abs(float(b))) and direction == "equal":
        notes.append(f"{key}: direction 'equal' but varies over seeds (std {std:.3g})")
    return {
        "value": b,
        "direction": direction,
        "why": why,
        "tolerance": {"abs": tol},
        "spread": {
            "n": int(x.size),
            "mean": float(np.mean(x)),
            "std": std,
            "min": float(np.min(x)),
            "max": float(np.max(x)),
            "max_dev_from_baseline": max_dev,
        },
    }


def accept_baseline(
    old: Mapping[str, Any] | None,
    now: Mapping[str, Any],
    abs_floor: float = DEFAULT_ABS_FLOOR,
    rel_floor: float = DEFAULT_REL_FLOOR,
) -> tuple[dict[str, Any], list[str]]:
    """New baseline data with the current values and the old tolerances.

    A metric already in ``old`` keeps its direction, tolerance and measured spread;
    a string/boolean whose new value was not allowed gets ``allowed = [new]``. A new
    metric gets the rule-derived direction and only the floor tolerance (its seed
    spread is unknown: run ``derive-tolerances``); a metric gone from ``now`` is
    dropped.

    Parameters
    ----------
    old : mapping or None
        The old baseline's ``data`` (None: no baseline yet).
    now : mapping
        Flat current metrics.
    abs_floor, rel_floor : float
        Floors for new metrics (and the minimum for kept absolute tolerances).

    Returns
    -------
    data : dict
        New baseline ``data``.
    notes : list of str
        What changed (new, dropped, tolerances without a measured spread).
    """
    old_metrics = dict(old["metrics"]) if old else {}
    rule = dict(old["tolerance_rule"]) if old and "tolerance_rule" in old else {}
    rule.setdefault("abs_floor", abs_floor)
    rule.setdefault("rel_floor", rel_floor)
    rule.setdefault("rule", _RULE_TEXT)
    abs_floor, rel_floor = float(rule["abs_floor"]), float(rule["rel_floor"])
    notes = []
    metrics = {}
    for key in sorted(now):
        x = now[key]
        if not METRIC_KEY_RE.match(key):
            raise RegressionError(f"metric key {key!r} is not of the form 'stage.name'")
        entry = old_metrics.get(key)
        if entry is not None and _categorical(entry["value"]) == _categorical(x):
            e = dict(entry)
            e["value"] = x
            if _categorical(x):
                if not any(_same(x, a) for a in e["tolerance"]["allowed"]):
                    e["tolerance"] = {"allowed": [x]}
                    e["spread"] = None
                    notes.append(f"{key}: new value {x!r} not seen over the seeds; spread unknown")
            elif "abs" in e["tolerance"]:
                e["tolerance"] = {
                    "abs": max(float(e["tolerance"]["abs"]), abs_floor, rel_floor * abs(x))
                }
            metrics[key] = e
            continue
        direction, why = direction_for(key, x)
        tol = {"allowed": [x]} if _categorical(x) else {"abs": max(abs_floor, rel_floor * abs(x))}
        metrics[key] = {
            "value": x,
            "direction": direction,
            "why": why,
            "tolerance": tol,
            "spread": None,
        }
        notes.append(f"{key}: new metric, floor tolerance only (run derive-tolerances)")
    for key in sorted(set(old_metrics) - set(now)):
        notes.append(f"{key}: dropped (no longer written)")
    rule["accept_notes"] = notes  # of the latest accept; the derivation's stay in "notes"
    return {"tolerance_rule": rule, "metrics": metrics}, notes


def baseline_provenance(
    repo: Path, ci_cfg: Mapping[str, Any], command: str, seed: int | None
) -> dict[str, Any]:
    """Provenance of a baseline: the carfuse commit it came from and the CI config hash."""
    return {
        "stage": "regression",
        "carfuse_version": __version__,
        **git_state(repo),
        "config_sha256": config_sha256(ci_cfg),
        "ci_configfile": "config/ci.yaml",
        "seed": None if seed is None else int(seed),
        "command": command,
        "packages": package_versions(),
    }


def write_baseline(path: str | os.PathLike, data: Mapping[str, Any], prov: Mapping[str, Any]):
    """Write the baseline file (a JSON artifact of kind ``regression_baseline``)."""
    for key, entry in data["metrics"].items():
        _check_entry(key, entry, os.fspath(path))
    return write_json_artifact(path, BASELINE_KIND, dict(data), prov, BASELINE_SCHEMA_VERSION)


def read_baseline(path: str | os.PathLike) -> dict[str, Any]:
    """Read and check a baseline file; return the whole document (``data`` holds metrics).

    Raises
    ------
    RegressionError
        Naming the file and the field that is wrong.
    """
    try:
        doc = read_json_artifact(path, kind=BASELINE_KIND, schema_version=BASELINE_SCHEMA_VERSION)
    except ArtifactError as exc:
        raise RegressionError(str(exc)) from exc
    data = doc["data"]
    if not isinstance(data, Mapping) or not isinstance(data.get("metrics"), Mapping):
        raise RegressionError(f"{path}: field 'data.metrics' missing or not an object")
    for key, entry in data["metrics"].items():
        _check_entry(key, entry, os.fspath(path))
    return doc


# ----------------------------------------------------------------------------- CLI
@contextlib.contextmanager
def _workdir(path: str | None, keep: bool, prefix: str) -> Iterator[Path]:
    if path is not None:
        p = Path(path)
        p.mkdir(parents=True, exist_ok=True)
        yield p
        return
    d = Path(tempfile.mkdtemp(prefix=prefix))
    try:
        yield d
    except BaseException:
        # A failed run's work directory holds the logs that say why: keep it.
        print(f"work directory kept for inspection: {d}", file=sys.stderr)
        raise
    if keep:
        print(f"work directory kept: {d}", file=sys.stderr)
    else:
        shutil.rmtree(d, ignore_errors=True)


def _overrides(items: Sequence[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise RegressionError(f"--config {item!r}: expected KEY=VALUE")
        k, v = item.split("=", 1)
        out[k] = yaml.safe_load(v)
    return out


def _add_run_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--repo", type=Path, default=None, help="carfuse checkout (default: this one)")
    p.add_argument("--workdir", default=None, help="work directory (default: a fresh temp dir)")
    p.add_argument("--keep", action="store_true", help="keep the temporary work directory")
    p.add_argument("--cores", type=int, default=2)
    p.add_argument(
        "--configfile",
        action="append",
        default=[],
        help="extra profile after config/ci.yaml (repeatable), e.g. a perturbation",
    )
    p.add_argument(
        "--config", action="append", default=[], help="top-level KEY=VALUE override (repeatable)"
    )


def _baseline_path(args, repo: Path) -> Path:
    return Path(args.baseline) if args.baseline else repo / "tests/regression/baseline_metrics.json"


def _cmd_run(args) -> int:
    repo = args.repo or default_repo()
    with _workdir(args.workdir, True, "carfuse-ci-") as wd:
        t0 = time.perf_counter()
        out = run_ci(wd, repo, args.configfile, _overrides(args.config), args.cores)
        print(f"{out}  ({time.perf_counter() - t0:.1f} s)")
    return 0


def _current_metrics(args, repo: Path, keep_default: bool) -> dict[str, Any]:
    if args.metrics:
        return read_metrics(args.metrics)
    with _workdir(args.workdir, args.keep or keep_default, "carfuse-ci-") as wd:
        t0 = time.perf_counter()
        out = run_ci(wd, repo, args.configfile, _overrides(args.config), args.cores)
        print(f"CI run: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
        return read_metrics(out)


def _cmd_check(args) -> int:
    repo = args.repo or default_repo()
    bpath = _baseline_path(args, repo)
    baseline = read_baseline(bpath)
    now = _current_metrics(args, repo, keep_default=False)
    report = compare_metrics(
        baseline["data"]["metrics"], now, args.allow_improvements, source=str(bpath)
    )
    if args.table or any(r.verdict != "ok" for r in report.rows):
        print(report.table())
    print(report.summary())
    if not args.metrics and not args.configfile and not args.config:
        sha = config_sha256(ci_config(repo))
        if sha != baseline["provenance"].get("config_sha256"):
            print("note: the CI configuration changed since the baseline was written")
    if not report.passed:
        print(
            f"baseline {bpath} (from commit {baseline['provenance'].get('git_commit')}"
            f"{', dirty' if baseline['provenance'].get('git_dirty') else ''}); if the change is "
            "intended: make regression-accept (see tests/regression/README.md)"
        )
        if any(r.verdict == "new" for r in report.rows):
            print(
                "new metrics have no measured seed spread: python -m carfuse.regression "
                "derive-tolerances --seeds 8"
            )
    return 0 if report.passed else 1


def _cmd_accept(args) -> int:
    repo = args.repo or default_repo()
    bpath = _baseline_path(args, repo)
    old = read_baseline(bpath)["data"] if bpath.exists() else None
    now = _current_metrics(args, repo, keep_default=False)
    cfg = ci_config(repo, args.configfile, _overrides(args.config))
    if args.configfile or args.config:
        print("warning: accepting a baseline from a modified CI configuration", file=sys.stderr)
    if old is not None:
        report = compare_metrics(old["metrics"], now, source=str(bpath))
        if any(r.verdict != "ok" for r in report.rows):
            print(report.table())
        print("before accepting: " + report.summary())
    data, notes = accept_baseline(old, now)
    prov = baseline_provenance(repo, cfg, "python -m carfuse.regression accept", cfg.get("seed"))
    write_baseline(bpath, data, prov)
    for n in notes:
        print("note: " + n)
    print(
        f"wrote {bpath}: {len(data['metrics'])} metrics, commit {prov['git_commit']}"
        f"{' (dirty)' if prov['git_dirty'] else ''}"
    )
    return 0


def _failure_reason(text: str) -> str:
    """The most telling line of a failed run's log: the last Python exception of a job
    (not Snakemake's own wrappers), else the last line."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    for ln in reversed(lines):
        if re.match(r"^[A-Za-z_][\w.]*(Error|Exception)\b.*:", ln) and not re.match(
            r"^(WorkflowError|CalledProcessError|RuleException)", ln
        ):
            return ln[:300]
    return lines[-1][:300] if lines else "unknown"


def _save_runs(path: Path | None, doc: Mapping[str, Any]) -> None:
    if path is not None:
        with atomic_write(path, "w") as fh:
            fh.write(dumps_canonical(doc))


def _load_runs(path: Path) -> dict[str, Any]:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise RegressionError(f"{path}: cannot read saved runs ({exc})") from exc
    for field in ("seeds", "runs", "failed_seeds"):
        if field not in doc:
            raise RegressionError(f"{path}: field '{field}' missing; not a --save-runs file")
    if len(doc["seeds"]) != len(doc["runs"]):
        raise RegressionError(f"{path}: 'seeds' and 'runs' differ in length")
    return doc


def _run_seeds(args, repo: Path, cfg: Mapping[str, Any], keys: list[str], extra: dict):
    """Run the CI configuration at K seeds; return (seeds, runs, failed)."""
    save = Path(args.save_runs) if args.save_runs else None
    git = git_state(repo)
    if save is not None:
        print(f"saving each seed's metrics to {save} (re-derive: --from-runs)", file=sys.stderr)
    base = int(cfg["seed"])
    seeds: list[int] = []
    runs: list[dict[str, Any]] = []
    failed: list[dict[str, Any]] = []
    root = Path(args.workdir) if args.workdir else None
    i = 0
    # Seeds in order until K runs succeeded; a seed whose run fails is recorded (it is
    # a finding about the pipeline) and replaced by the next, up to --max-failures.
    while len(runs) < args.seeds:
        s = base + i * args.seed_step
        i += 1
        t0 = time.perf_counter()
        wd_arg = str(root / f"seed_{s}") if root else None
        try:
            with _workdir(wd_arg, args.keep, f"carfuse-ci-seed{s}-") as wd:
                # Every seed key moves by the same shift (nested values need a configfile).
                overlay = wd / "seed_overlay.yaml"
                overlay.write_text(yaml.safe_dump(_seed_overlay(cfg, keys, s - base)))
                out = run_ci(
                    wd, repo, [*args.configfile, overlay], extra, args.cores, targets=args.target
                )
                metrics = read_metrics(out)
        except RegressionError as exc:
            if s == base:
                raise RegressionError(f"the CI configuration's own seed {s} fails: {exc}") from exc
            reason = _failure_reason(str(exc))
            failed.append({"seed": s, "error": reason})
            print(f"seed {s}: FAILED ({reason})", file=sys.stderr)
            if len(failed) > args.max_failures:
                raise RegressionError(
                    f"{len(failed)} seeds failed (more than --max-failures "
                    f"{args.max_failures}): {failed}"
                ) from exc
            _save_runs(
                save,
                {
                    "seeds": seeds,
                    "runs": runs,
                    "failed_seeds": failed,
                    "seed_keys": keys,
                    "git": git,
                },
            )
            continue
        seeds.append(s)
        runs.append(metrics)
        _save_runs(
            save,
            {"seeds": seeds, "runs": runs, "failed_seeds": failed, "seed_keys": keys, "git": git},
        )
        print(
            f"seed {s} ({len(runs)}/{args.seeds}): {len(metrics)} metrics, "
            f"{time.perf_counter() - t0:.1f} s",
            file=sys.stderr,
        )
    return seeds, runs, failed


def _cmd_derive(args) -> int:
    repo = args.repo or default_repo()
    bpath = _baseline_path(args, repo)
    extra = _overrides(args.config)
    if "seed" in extra:
        raise RegressionError("derive-tolerances sets the master seed itself; drop --config seed=")
    cfg = ci_config(repo, args.configfile, extra)
    offsets = [int(s.get("seed_offset", 0)) for s in cfg.get("scenarios", {}).values()]
    if offsets and args.seed_step <= max(offsets):
        raise RegressionError(
            f"--seed-step {args.seed_step} must exceed the largest scenario seed_offset "
            f"({max(offsets)}), or two runs would share a scenario seed"
        )
    keys = seed_keys(cfg)
    if "seed" not in keys:
        raise RegressionError("the CI configuration has no integer top-level 'seed'")
    seed_list(int(cfg["seed"]), args.seeds, args.seed_step)  # checks K and the step
    if args.target is None:
        args.target = ["results/metrics.json"]
    t_all = time.perf_counter()
    if args.from_runs:
        saved = _load_runs(Path(args.from_runs))
        seeds, runs, failed = saved["seeds"], saved["runs"], saved["failed_seeds"]
        keys = saved.get("seed_keys", keys)
        if not seeds or seeds[0] != int(cfg["seed"]):
            raise RegressionError(
                f"{args.from_runs}: first seed {seeds[:1]} is not the CI configuration's "
                f"seed {cfg['seed']}"
            )
    else:
        seeds, runs, failed = _run_seeds(args, repo, cfg, keys, extra)
        saved = {}
    data = derive_baseline(runs, seeds, 0, args.k_sigma, args.abs_floor, args.rel_floor)
    cmd = (
        f"python -m carfuse.regression derive-tolerances --seeds {args.seeds} "
        f"--seed-step {args.seed_step} --k-sigma {args.k_sigma:g} "
        f"--abs-floor {args.abs_floor:g} --rel-floor {args.rel_floor:g}"
    )
    prov = baseline_provenance(repo, cfg, cmd, seeds[0])
    prov.update(saved.get("git", {}))  # the commit the runs came from
    data["tolerance_rule"].update(
        seed_keys=keys,
        seed_shifts=[s - seeds[0] for s in seeds],
        failed_seeds=failed,
        git_commit=prov["git_commit"],
        git_dirty=prov["git_dirty"],
        command=cmd,
    )
    write_baseline(bpath, data, prov)
    for n in data["tolerance_rule"]["notes"]:
        print("note: " + n)
    for f in failed:
        print(f"WARNING: seed {f['seed']} failed and was replaced: {f['error']}")
    print(
        f"wrote {bpath}: {len(data['metrics'])} metrics from {len(seeds)} seeds "
        f"(seed keys {keys}) in {time.perf_counter() - t_all:.0f} s, commit "
        f"{prov['git_commit']}{' (dirty)' if prov['git_dirty'] else ''}"
    )
    return 0


def _sigterm(signum, frame):
    raise SystemExit(128 + signum)


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point (``python -m carfuse.regression``); returns the exit code."""
    ap = argparse.ArgumentParser(
        prog="python -m carfuse.regression",
        description="Metric regression check of the CI configuration against a baseline.",
    )
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("run", help="run the CI configuration, print the metrics path")
    _add_run_args(p)
    p.set_defaults(func=_cmd_run)

    for name, func, text in (
        ("check", _cmd_check, "compare the CI run's metrics with the baseline (exit 1 on failure)"),
        ("accept", _cmd_accept, "write the CI run's metrics as the baseline, keep tolerances"),
    ):
        p = sub.add_parser(name, help=text)
        _add_run_args(p)
        p.add_argument(
            "--baseline", default=None, help="baseline file (default: tests/regression/)"
        )
        p.add_argument("--metrics", default=None, help="use this metrics.json instead of a run")
        if name == "check":
            p.add_argument(
                "--allow-improvements",
                action="store_true",
                help="report improvements beyond the tolerance without failing",
            )
            p.add_argument("--table", action="store_true", help="print the table even on success")
        p.set_defaults(func=func)

    p = sub.add_parser(
        "derive-tolerances", help="run K master seeds; write values and seed-derived tolerances"
    )
    _add_run_args(p)
    p.add_argument("--baseline", default=None, help="output file (default: tests/regression/)")
    p.add_argument("--seeds", type=int, default=8, help="K, number of master seeds (>= 2)")
    p.add_argument("--seed-step", type=int, default=DEFAULT_SEED_STEP)
    p.add_argument(
        "--target",
        action="append",
        default=None,
        help="Snakemake target of each seed's run (repeatable; default: results/metrics.json, "
        "only what the metrics need, not the figures)",
    )
    p.add_argument(
        "--save-runs",
        default=os.path.join(tempfile.gettempdir(), "carfuse-derive-runs.json"),
        help="write each seed's metrics here as they come (default: %(default)s; '' = off)",
    )
    p.add_argument(
        "--from-runs", default=None, help="derive from a --save-runs file instead of running"
    )
    p.add_argument(
        "--max-failures",
        type=int,
        default=2,
        help="seeds whose run fails are recorded and replaced by the next, up to this many",
    )
    p.add_argument("--k-sigma", type=float, default=DEFAULT_K_SIGMA)
    p.add_argument("--abs-floor", type=float, default=DEFAULT_ABS_FLOOR)
    p.add_argument("--rel-floor", type=float, default=DEFAULT_REL_FLOOR)
    p.set_defaults(func=_cmd_derive)

    args = ap.parse_args(argv)
    # SIGTERM unwinds like Ctrl-C, so that run_ci stops the Snakemake run it started.
    signal.signal(signal.SIGTERM, _sigterm)
    try:
        return int(args.func(args))
    except (RegressionError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
