"""Tables of the reproduction: the paper's numbers beside ours, identified parameters, estimators.

Everything is read from artifacts: the merged flat metrics (``results/metrics.json``,
keys listed in docs/contracts.md) and the stages' JSON artifacts. Every table is a
:class:`pandas.DataFrame` of plain values, written by :func:`write_table` as CSV
(full precision), Markdown, LaTeX (booktabs) and a small standalone HTML page (what
the Snakemake report shows), with deterministic bytes.

The reproduction table has one row per number the paper states (SPEC §9, plus the
rank of §8 and the run set-up). Each row names the metric it is compared with and
the criterion, and says ``yes``/``no`` (criterion met or not), ``n/a`` (reported,
not judged, with the reason in ``note``) or ``missing`` (the metric is not in the
metrics file: its stage has not run).
"""

from __future__ import annotations

import html
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from carfuse.artifacts import atomic_write, write_sidecar
from carfuse.plots.style import ESTIMATORS, PlotInputError

__all__ = [
    "PaperNumber",
    "PAPER_NUMBERS",
    "MC_STATS",
    "judge",
    "has_mc",
    "mc_value",
    "PAPER_RUN",
    "evaluation_run_names",
    "reproduction_table",
    "quality_table",
    "extract_parameters",
    "parameters_table",
    "estimator_table",
    "monte_carlo_table",
    "format_value",
    "to_csv_text",
    "to_markdown",
    "to_latex",
    "to_html",
    "write_table",
]


@dataclass(frozen=True)
class PaperNumber:
    """One number stated by the paper and how ours is compared with it.

    Attributes
    ----------
    id : str
        Short row id.
    where : str
        Where the paper states it (SPEC section).
    quantity : str
    paper : str
        The paper's statement, as SPEC §9 restates it.
    value : float or str or None
        The paper's value in ``unit`` (a string for a model kind).
    unit : str
    metric : str
        Flat metric key of ours.
    kind : {"lt", "rel", "le_rel", "abs", "eq", "contains", "info"}
        ``lt``: ours < value; ``rel``: |ours − value| ≤ tol·|value|; ``le_rel``:
        ours ≤ value·(1 + tol); ``abs``: |ours − value| ≤ tol; ``eq``: ours equals
        value (to 1e-9 relative, for a float read back from JSON);
        ``contains``: the string value occurs in ours; ``info``: not judged.
    tol : float
        Tolerance of ``rel``, ``le_rel``, ``abs``.
    note : str
        Why this criterion (or why not judged).
    """

    id: str
    where: str
    quantity: str
    paper: str
    value: float | str | None
    unit: str
    metric: str
    kind: str
    tol: float = 0.0
    note: str = ""

    @property
    def criterion(self) -> str:
        """The criterion in words, e.g. ``"< 0.04 m"`` or ``"≈ 0.1 m ± 30 %"``."""
        v, u = self.value, f" {self.unit}" if self.unit else ""
        if self.kind == "lt":
            return f"< {v:g}{u}"
        if self.kind == "rel":
            return f"≈ {v:g}{u} ± {100 * self.tol:g} %"
        if self.kind == "le_rel":
            return f"≤ {v:g}{u} + {100 * self.tol:g} %"
        if self.kind == "abs":
            return f"{v:g} ± {self.tol:g}{u}"
        if self.kind == "eq":
            return f"= {v:g}{u}" if isinstance(v, (int, float)) else f"= {v}"
        if self.kind == "contains":
            return f"model is '{v}'"
        return "not judged"


_DRIFT = (
    "sensor-only drift, judged on the Monte-Carlo median (ours_mc; the headline run is "
    "one draw, the campaign's most central with fusion.mc.headline: typical, placed by "
    "headline_quantile): the tachometer has the paper's a, k² and "
    "the manoeuvre's steering amplitude sets the odometry drift; the accelerometer's "
    "and compass's noise, which the paper gives without units, are set so these grow "
    "like the paper's, within about ±30 % (SPEC §9)"
)

#: Every number of SPEC §9 (and the rank of §8, the run set-up of §5), in paper order.
PAPER_NUMBERS: tuple[PaperNumber, ...] = (
    PaperNumber(
        "run_length",
        "§9",
        "length of the simulated run",
        "about 20 s",
        20.0,
        "s",
        "simulate.paper.duration_s",
        "rel",
        0.05,
        "the paper's run is 'about 20 s'; 5 % allows the last partial sample",
    ),
    PaperNumber(
        "sample_time",
        "§6, §9",
        "sample time T",
        "0.048 (printed 'ms', read as s)",
        0.048,
        "s",
        "simulate.paper.sample_time_s",
        "eq",
        0.0,
        "SPEC §6 reads the OCR's '0.048 ms' as 0.048 s",
    ),
    PaperNumber(
        "kf_err_x",
        "§9",
        "Kalman position error, X",
        "< 0.04 m",
        0.04,
        "m",
        "fusion.paper.kf_observable.pos_err_x_max_m",
        "lt",
        0.0,
        "max |error| over the run of the observable-subsystem filter (the paper's)",
    ),
    PaperNumber(
        "kf_err_y",
        "§9",
        "Kalman position error, Y",
        "< 0.07 m",
        0.07,
        "m",
        "fusion.paper.kf_observable.pos_err_y_max_m",
        "lt",
        0.0,
        "max |error| over the run of the observable-subsystem filter (the paper's)",
    ),
    PaperNumber(
        "acc_err_x",
        "§9",
        "accelerometer-only position error after ~20 s, X",
        "≈ 0.10 m, growing",
        0.10,
        "m",
        "fusion.paper.accelerometer.pos_err_x_max_m",
        "rel",
        0.30,
        _DRIFT + "; max |error| equals the final one for a growing drift",
    ),
    PaperNumber(
        "acc_err_x_alt",
        "§9",
        "accelerometer-only position error, X (second statement)",
        "≈ 0.12 m (source unclear)",
        0.12,
        "m",
        "fusion.paper.accelerometer.pos_err_x_max_m",
        "rel",
        0.30,
        "the paper states a second value for X; judged the same way",
    ),
    PaperNumber(
        "acc_err_y",
        "§9",
        "accelerometer-only position error after ~20 s, Y",
        "≈ 0.15 m, growing",
        0.15,
        "m",
        "fusion.paper.accelerometer.pos_err_y_max_m",
        "rel",
        0.30,
        _DRIFT,
    ),
    PaperNumber(
        "kf_err_theta",
        "§9",
        "Kalman heading error",
        "≈ 0.005 rad",
        0.005,
        "rad",
        "fusion.paper.kf_observable.heading_err_max_rad",
        "le_rel",
        0.30,
        "a fused result: smaller is as good, larger by more than 30 % is not",
    ),
    PaperNumber(
        "compass_err_theta",
        "§9",
        "compass heading error",
        "growing, ≈ 0.02 rad",
        0.02,
        "rad",
        "fusion.paper.compass.heading_err_max_rad",
        "rel",
        0.30,
        _DRIFT,
    ),
    PaperNumber(
        "odo_err_theta",
        "§9",
        "tachometer (odometry) heading error after ~20 s",
        "growing, ≈ 0.04 rad",
        0.04,
        "rad",
        "fusion.paper.odometry.heading_err_max_rad",
        "rel",
        0.30,
        _DRIFT,
    ),
    PaperNumber(
        "tacho_a",
        "§6 (43), §9",
        "tachometer error model, pole a",
        "a = 0.8 (−0.2/T)",
        0.8,
        "",
        "noise.tachometer.a",
        "abs",
        0.05,
        "estimated from the stationary log; 0.05 is > 10 standard errors "
        "(sqrt((1 − a²)/N) ≈ 0.003 for N = 37 500 samples)",
    ),
    PaperNumber(
        "tacho_k2",
        "§6 (43), §9",
        "tachometer error model, driving-noise variance k²",
        "variance 0.0242",
        0.0242,
        "(rad/s)²",
        "noise.tachometer.k2",
        "rel",
        0.10,
        "the paper's 'variance 0.0242' read as k² in (rad/s)² at T, the value the "
        "config's sensors.tachometer.k2 simulates; judged on the noise stage's estimate: "
        "10 % is > 10 standard errors (sqrt(2/N) ≈ 0.7 %)",
    ),
    PaperNumber(
        "accx_model",
        "§6 (34), §9",
        "accelerometer error model, X",
        "random walk",
        "random_walk",
        "",
        "noise.accel_x.model",
        "contains",
        0.0,
        "the selected model kind must contain a random walk",
    ),
    PaperNumber(
        "accy_model",
        "§6 (35), §9",
        "accelerometer error model, Y",
        "random walk",
        "random_walk",
        "",
        "noise.accel_y.model",
        "contains",
        0.0,
        "the selected model kind must contain a random walk",
    ),
    PaperNumber(
        "accx_var",
        "§6 (34), §9",
        "accelerometer random-walk variance, X",
        "variance 0.0166 (no unit)",
        0.0166,
        "",
        "noise.accel_x.k2",
        "info",
        0.0,
        "not judged: the paper gives no unit; read as (m/s²)² per sample the random "
        "walk would drift ~240 m in 20 s. Our accelerometer-only drift comes mostly "
        "from the compass's heading error rotating the specific force (the config seed's draw: "
        "0.325 → 0.063 m in X without compass error, 0.330 without the bias random "
        "walk), so the drift is matched by the compass and white-noise levels, which "
        "the paper does not give either (SPEC §9)",
    ),
    PaperNumber(
        "accy_var",
        "§6 (35), §9",
        "accelerometer random-walk variance, Y",
        "variance 0.0166 (no unit)",
        0.0166,
        "",
        "noise.accel_y.k2",
        "info",
        0.0,
        "not judged: as for X (no unit; the drift is matched by the compass and "
        "white-noise levels, SPEC §9)",
    ),
    PaperNumber(
        "obs_rank_min",
        "§8 (51)–(53)",
        "rank of the observability matrix, minimum along the run",
        "9 of 11 at every instant",
        9,
        "",
        "fusion.paper.observability.rank_min",
        "eq",
        0.0,
        "two unobservable states (SPEC §8)",
    ),
    PaperNumber(
        "obs_rank_max",
        "§8 (51)–(53)",
        "rank of the observability matrix, maximum along the run",
        "9 of 11 at every instant",
        9,
        "",
        "fusion.paper.observability.rank_max",
        "eq",
        0.0,
        "two unobservable states (SPEC §8)",
    ),
)

#: Statistics of the Monte-Carlo summary looked up for each ``fusion.<est>.<name>``.
MC_STATS = ("median", "p5", "p95", "headline_quantile")


def judge(num: PaperNumber, ours: Any) -> str:
    """``yes``/``no`` by the criterion, ``n/a`` when not judged, ``missing`` without a value."""
    if ours is None or (isinstance(ours, float) and not math.isfinite(ours)):
        return "missing"
    if num.kind == "info":
        return "n/a"
    if num.kind == "contains":
        return "yes" if str(num.value) in str(ours) else "no"
    if isinstance(ours, (bool, str)):
        raise PlotInputError(
            f"metric {num.metric!r} is {ours!r}; a number is needed for criterion {num.criterion!r}"
        )
    x, v = float(ours), float(num.value)
    ok = {
        "lt": lambda: x < v,
        "rel": lambda: abs(x - v) <= num.tol * abs(v),
        "le_rel": lambda: x <= v * (1.0 + num.tol),
        "abs": lambda: abs(x - v) <= num.tol,
        "eq": lambda: math.isclose(x, v, rel_tol=1e-9, abs_tol=0.0),
    }.get(num.kind)
    if ok is None:
        raise PlotInputError(f"paper number {num.id!r}: unknown criterion kind {num.kind!r}")
    return "yes" if ok() else "no"


#: The evaluation run the paper's numbers are compared on (the default config's).
PAPER_RUN = "paper"


def has_mc(metric: str) -> bool:
    """Whether a metric has a Monte-Carlo counterpart: ``fusion.paper.<estimator>.<name>``.

    The Monte-Carlo campaign redraws the noise of the primary run (``paper`` in the
    default config), so only that run's estimator metrics have one.
    """
    parts = metric.split(".")
    return (
        len(parts) == 4
        and parts[0] == "fusion"
        and parts[1] == PAPER_RUN
        and parts[2] in ESTIMATORS
    )


def mc_value(metrics: Mapping[str, Any], metric: str, stat: str) -> Any:
    """The Monte-Carlo ``stat`` of a single-run fusion metric, or None.

    ``fusion.paper.<est>.<name>`` is looked up as ``fusion.mc.<est>.<name>_<stat>`` or
    ``fusion.mc.<est>.<name>.<stat>``.
    """
    if not has_mc(metric):
        return None
    parts = metric.split(".")
    base = f"fusion.mc.{parts[2]}.{parts[3]}"
    for key in (f"{base}_{stat}", f"{base}.{stat}"):
        if key in metrics:
            return metrics[key]
    return None


def reproduction_table(
    metrics: Mapping[str, Any], numbers: Sequence[PaperNumber] = PAPER_NUMBERS
) -> pd.DataFrame:
    """The paper's numbers beside ours: the headline run and the Monte-Carlo distribution.

    Returns
    -------
    DataFrame
        Columns ``id, where, quantity, paper, paper_value, unit, criterion, metric,
        ours, ours_mc_median, ours_mc_p5, ours_mc_p95, ours_mc, headline_quantile,
        headline_typical, reproduced, reproduced_mc, note``. ``ours`` is the headline
        (``paper``) run; ``ours_mc`` reads "median [p5, p95]" over the Monte-Carlo
        runs; ``headline_quantile`` is where the headline run falls in that
        distribution (mid-rank empirical CDF) and ``headline_typical`` says whether it
        lies in [p5, p95] (``yes``/``no``); ``reproduced_mc`` judges the Monte-Carlo
        median (``n/a`` for a number that has no Monte-Carlo counterpart: the run
        set-up, the noise models, the rank).

    Examples
    --------
    >>> m = {"fusion.odometry.heading_err_max_rad": 0.035,
    ...      "fusion.mc.odometry.heading_err_max_rad_median": 0.04,
    ...      "fusion.mc.odometry.heading_err_max_rad_p5": 0.02,
    ...      "fusion.mc.odometry.heading_err_max_rad_p95": 0.08,
    ...      "fusion.mc.odometry.heading_err_max_rad_headline_quantile": 0.41}
    >>> row = reproduction_table(m).set_index("id").loc["odo_err_theta"]
    >>> row["ours_mc"], row["headline_typical"], row["reproduced_mc"]
    ('0.04 [0.02, 0.08]', 'yes', 'yes')
    """
    rows = []
    for num in numbers:
        ours = metrics.get(num.metric)
        med, p5, p95, q = (mc_value(metrics, num.metric, st) for st in MC_STATS)
        rows.append(
            {
                "id": num.id,
                "where": num.where,
                "quantity": num.quantity,
                "paper": num.paper,
                "paper_value": num.value,
                "unit": num.unit,
                "criterion": num.criterion,
                "metric": num.metric,
                "ours": ours,
                "ours_mc_median": med,
                "ours_mc_p5": p5,
                "ours_mc_p95": p95,
                "ours_mc": _mc_interval(med, p5, p95),
                "headline_quantile": q,
                "headline_typical": _typical(q),
                "reproduced": judge(num, ours),
                "reproduced_mc": judge(num, med) if has_mc(num.metric) else "n/a",
                "note": num.note,
            }
        )
    return pd.DataFrame(rows)


def _mc_interval(med: Any, p5: Any, p95: Any) -> str:
    """ "median [p5, p95]" with 3 significant digits ("" without a Monte-Carlo median)."""
    if med is None:
        return ""
    if p5 is None or p95 is None:
        return f"{med:.3g}"
    return f"{med:.3g} [{p5:.3g}, {p95:.3g}]"


def _typical(q: Any) -> str:
    """Whether a headline quantile lies in the central 90 % ([p5, p95]); n/a without one."""
    if q is None or not math.isfinite(float(q)):
        return "n/a"
    return "yes" if 0.05 <= float(q) <= 0.95 else "no"


def quality_table(
    metrics: Mapping[str, Any], stages: Sequence[str] = ("motor_id", "vehicle_id", "noise")
) -> pd.DataFrame:
    """Every metric of the identification and noise stages, one row each.

    Returns
    -------
    DataFrame
        Columns ``stage``, ``subject`` (motor or sensor; empty for the vehicle),
        ``metric``, ``value``; sorted by key.
    """
    rows = []
    for key in sorted(metrics):
        parts = key.split(".")
        if parts[0] not in stages:
            continue
        subject = ".".join(parts[1:-1])
        rows.append(
            {"stage": parts[0], "subject": subject, "metric": parts[-1], "value": metrics[key]}
        )
    return pd.DataFrame(rows, columns=["stage", "subject", "metric", "value"])


# -- identified parameters -------------------------------------------------------------

_VALUE_MAPS = ("coefficients", "rho", "values", "estimates")
_SE_MAPS = ("standard_errors", "se", "std_errors")
_CI_MAPS = ("ci95", "confidence_intervals", "intervals")
_NAME_LISTS = ("names", "coefficient_names", "rho_names", "parameter_names")
_Z95 = 1.959963984540054  # two-sided 95 % normal quantile


def _num(v: Any) -> float | None:
    if isinstance(v, bool) or v is None:
        return None
    if isinstance(v, (int, float, np.integer, np.floating)):
        return float(v)
    if isinstance(v, str) and v in ("nan", "inf", "-inf"):
        return float(v)
    return None


def _ci(v: Any) -> tuple[float | None, float | None]:
    if isinstance(v, Mapping):
        lo, hi = v.get("low", v.get("lo")), v.get("high", v.get("hi"))
    elif isinstance(v, (list, tuple)) and len(v) == 2:
        lo, hi = v
    else:
        return None, None
    return _num(lo), _num(hi)


def _rows_layout_a(block: Mapping[str, Any]) -> list[dict] | None:
    """``{name: {value, se?, ci95?, unit?, truth?, status?}}``."""
    if not block or not all(isinstance(v, Mapping) and "value" in v for v in block.values()):
        return None
    rows = []
    for name, p in block.items():
        lo, hi = _ci(p.get("ci95", p.get("ci")))
        v, s = _num(p.get("value")), _num(p.get("se"))
        if lo is None and s is not None and v is not None and s > 0:
            lo, hi = v - _Z95 * s, v + _Z95 * s
        rows.append(
            {
                "parameter": str(name),
                "unit": str(p.get("unit", "") or ""),
                "value": v,
                "se": s,
                "ci95_low": lo,
                "ci95_high": hi,
                "truth": _num(p.get("truth")),
                "note": str(p.get("status", "") or ""),
            }
        )
    return rows


def _rows_layout_b(d: Mapping[str, Any]) -> list[dict] | None:
    """Parallel maps: values under one of :data:`_VALUE_MAPS`, uncertainty beside them."""
    key = next(
        (
            k
            for k in _VALUE_MAPS
            if isinstance(d.get(k), Mapping)
            and d[k]
            and all(_num(v) is not None for v in d[k].values())
        ),
        None,
    )
    if key is None:
        return None
    values = d[key]
    names = list(values)
    se: dict[str, float | None] = {}
    for k in _SE_MAPS:
        if isinstance(d.get(k), Mapping):
            se = {n: _num(d[k].get(n)) for n in names}
            break
    if not se and d.get("covariance") is not None:
        order = next((list(d[k]) for k in _NAME_LISTS if isinstance(d.get(k), list)), None)
        if order is None:
            # JSON artifacts are written with sorted keys, so the order of the value map
            # says nothing about the covariance's rows
            raise PlotInputError(
                f"'covariance' given without the list of its row names (one of "
                f"{list(_NAME_LISTS)}); the order of '{key}' is not the covariance's"
            )
        cov = np.asarray(d["covariance"], float)
        if cov.shape != (len(order), len(order)):
            raise PlotInputError(
                f"'covariance' has shape {cov.shape}, expected {(len(order), len(order))} "
                f"for the names {order}"
            )
        diag = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        se = {n: float(s) for n, s in zip(order, diag, strict=True)}
    ci: dict[str, tuple] = {}
    for k in _CI_MAPS:
        if isinstance(d.get(k), Mapping):
            ci = {n: _ci(d[k].get(n)) for n in names}
            break
    units = next(
        (
            d[k]
            for k in ("units", "coefficient_units", "rho_units")
            if isinstance(d.get(k), Mapping)
        ),
        {},
    )
    truth = d.get("truth") if isinstance(d.get("truth"), Mapping) else {}
    rows = []
    for n in names:
        v, s = _num(values[n]), se.get(n)
        lo, hi = ci.get(n, (None, None))
        if lo is None and s is not None and v is not None:
            lo, hi = v - _Z95 * s, v + _Z95 * s
        rows.append(
            {
                "parameter": str(n),
                "unit": str(units.get(n, "") or ""),
                "value": v,
                "se": s,
                "ci95_low": lo,
                "ci95_high": hi,
                "truth": _num(truth.get(n)),
                "note": "",
            }
        )
    return rows


def _rows_layout_c(d: Mapping[str, Any]) -> list[dict] | None:
    """Scalars at the top with an ``se`` map naming which of them are estimates."""
    se_map = next((d[k] for k in _SE_MAPS if isinstance(d.get(k), Mapping)), None)
    if not se_map:
        return None
    names = [n for n in se_map if _num(d.get(n)) is not None]
    if not names:
        return None
    d2 = {"values": {n: d[n] for n in names}, "se": se_map}
    for k in ("units", "coefficient_units", "truth", *_CI_MAPS):
        if k in d:
            d2[k] = d[k]
    return _rows_layout_b(d2)


def extract_parameters(doc: Mapping[str, Any], source: str) -> list[dict]:
    """Parameter rows of an identification or noise artifact.

    Accepted payload layouts, looked for in ``doc["data"]`` and in each of its mapping
    fields (sorted; the field's name becomes the row's ``group``, e.g. ``physical``
    for derived physical parameters beside the coefficients):

    A. ``parameters: {name: {value, se?, ci95?: [lo, hi], unit?, truth?}}``;
    B. values ``coefficients | rho | values | estimates: {name: number}`` with
       optional ``standard_errors | se``, ``ci95 | confidence_intervals``,
       ``covariance`` (rows named by a list ``names``/``coefficient_names``/
       ``rho_names``/``parameter_names``: JSON artifacts sort mapping keys, so the
       map's order cannot say), ``units``, ``truth`` maps;
    C. numeric fields at the top and an ``se`` map naming those that are estimates.

    A 95 % interval missing but a standard error present gives ``value ± 1.96 se``.

    Returns
    -------
    list of dict
        ``group, parameter, unit, value, se, ci95_low, ci95_high, truth, note`` (note:
        a layout-A ``status``, e.g. "declared" or "derived").

    Raises
    ------
    PlotInputError
        Naming ``source`` and the fields found when no layout matches.
    """
    data = doc.get("data") if isinstance(doc, Mapping) else None
    if not isinstance(data, Mapping):
        raise PlotInputError(f"{source}: field 'data' missing or not a mapping")
    blocks: list[tuple[str, Mapping[str, Any]]] = [("", data)]
    blocks += [(k, data[k]) for k in sorted(data) if isinstance(data[k], Mapping)]
    out: list[dict] = []
    for group, b in blocks:
        found = None
        if isinstance(b.get("parameters"), Mapping):
            found = _rows_layout_a(b["parameters"])
        for f in (_rows_layout_b, _rows_layout_c):
            if found:
                break
            try:
                found = f(b)
            except PlotInputError as exc:
                raise PlotInputError(f"{source}: {exc}") from exc
        for r in found or []:
            out.append({"group": group, **r})
    if not out:
        raise PlotInputError(
            f"{source}: no parameter estimates found in 'data' (fields {sorted(data)}); "
            "expected 'parameters' {name: {value, se, ci95, unit}}, or "
            "'coefficients'/'rho'/'values' with 'se'/'ci95'/'covariance' beside them"
        )
    return out


def parameters_table(artifacts: Sequence[tuple[str, str, Mapping[str, Any]]]) -> pd.DataFrame:
    """Identified motor, vehicle and noise parameters with their 95 % intervals.

    Parameters
    ----------
    artifacts : sequence of (stage, subject, document)
        E.g. ``("motor_id", "drive", read_json_artifact(...))``.

    Returns
    -------
    DataFrame
        ``stage, subject, group, parameter, unit, value, se, ci95_low, ci95_high, truth,
        rel_error, ci95_covers_truth, note`` (``rel_error`` and ``ci95_covers_truth``
        only where the artifact gives a truth).
    """
    rows = []
    for stage, subject, doc in artifacts:
        for r in extract_parameters(doc, f"{stage}/{subject}"):
            v, tr, lo, hi = r["value"], r["truth"], r["ci95_low"], r["ci95_high"]
            rel = abs(v - tr) / abs(tr) if v is not None and tr not in (None, 0.0) else None
            cov = lo <= tr <= hi if None not in (tr, lo, hi) else None
            rows.append(
                {
                    "stage": stage,
                    "subject": subject,
                    **r,
                    "rel_error": rel,
                    "ci95_covers_truth": cov,
                }
            )
    cols = [
        "stage",
        "subject",
        "group",
        "parameter",
        "unit",
        "value",
        "se",
        "ci95_low",
        "ci95_high",
        "truth",
        "rel_error",
        "ci95_covers_truth",
        "note",
    ]
    return pd.DataFrame(rows, columns=cols)


# -- estimators ------------------------------------------------------------------------

_SINGLE_RUN = (
    "pos_err_x_max_m",
    "pos_err_x_rms_m",
    "pos_err_y_max_m",
    "pos_err_y_rms_m",
    "pos_err_2d_max_m",
    "pos_err_2d_rms_m",
    "ate_rmse_m",
    "rpe_10m_trans_rmse_m",
    "rpe_100m_trans_rmse_m",
    "heading_err_max_rad",
    "heading_err_rms_rad",
    "nees_in_bounds_fraction",
)


def _pivot(metrics: Mapping[str, Any], prefix: str, order: Sequence[str]) -> pd.DataFrame:
    cells: dict[str, dict[str, Any]] = {}
    for key, v in metrics.items():
        if not key.startswith(prefix):
            continue
        rest = key[len(prefix) :].split(".", 1)
        if len(rest) != 2 or rest[0] not in ESTIMATORS:
            continue
        cells.setdefault(rest[0], {})[rest[1]] = v
    stats_found = set().union(*cells.values()) if cells else set()
    cols = [c for c in order if c in stats_found] + sorted(stats_found - set(order))
    rows = [
        {"estimator": e, **{c: cells[e].get(c) for c in cols}} for e in ESTIMATORS if e in cells
    ]
    return pd.DataFrame(rows, columns=["estimator", *cols])


def evaluation_run_names(metrics: Mapping[str, Any]) -> list[str]:
    """Runs with estimator metrics ``fusion.<run>.<estimator>.<metric>``, in key order."""
    runs: dict[str, None] = {}
    for key in metrics:
        parts = key.split(".")
        if len(parts) == 4 and parts[0] == "fusion" and parts[2] in ESTIMATORS:
            if parts[1] != "mc":
                runs.setdefault(parts[1])
    return list(runs)


def estimator_table(metrics: Mapping[str, Any]) -> pd.DataFrame:
    """Errors of every estimator on every evaluation run, one row per (run, estimator).

    From ``fusion.<run>.<estimator>.<metric>``; columns ``run, estimator`` then the
    metrics (the per-axis and 2-D errors, ATE, RPE, heading, NEES), runs in key order.
    """
    frames = [
        _pivot(metrics, f"fusion.{run}.", _SINGLE_RUN).assign(run=run)
        for run in evaluation_run_names(metrics)
    ]
    if not frames:
        return pd.DataFrame(columns=["run", "estimator"])
    df = pd.concat(frames, ignore_index=True)
    return df[["run", *[c for c in df.columns if c != "run"]]]


def monte_carlo_table(metrics: Mapping[str, Any]) -> pd.DataFrame:
    """Monte-Carlo statistics of every estimator (``fusion.mc.<estimator>.<stat>``)."""
    order = [f"{m}_{s}" for m in _SINGLE_RUN for s in ("mean", "median", "p95", "max")]
    return _pivot(metrics, "fusion.mc.", order)


# -- writing ---------------------------------------------------------------------------


def format_value(v: Any, digits: int | None = 4) -> str:
    """A cell as text: ``digits`` significant digits for floats, '' for None/NaN.

    ``digits=None``: the float's shortest round-trip text (``repr``), as in the CSV.
    """
    if v is None:
        return ""
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (float, np.floating)):
        x = float(v)
        if math.isnan(x):
            return ""
        return repr(x) if digits is None else f"{x:.{digits}g}"
    return str(v)


def _csv_cell(v: Any) -> str:
    """A CSV cell: :func:`format_value` at full precision, quoted where CSV needs it."""
    s = format_value(v, None)
    if any(c in s for c in ',"\n\r'):
        s = '"' + s.replace('"', '""') + '"'
    return s


def to_csv_text(df: pd.DataFrame) -> str:
    """CSV with full-precision floats (shortest round-trip repr), LF line ends."""
    lines = [",".join(_csv_cell(c) for c in df.columns)]
    for row in df.itertuples(index=False):
        lines.append(",".join(_csv_cell(v) for v in row))
    return "\n".join(lines) + "\n"


def to_markdown(df: pd.DataFrame, title: str | None = None) -> str:
    """A GitHub-flavoured Markdown pipe table."""

    def cell(v: Any) -> str:
        return format_value(v).replace("|", "\\|").replace("\n", " ")

    out = [f"# {title}", ""] if title else []
    out.append("| " + " | ".join(cell(c) for c in df.columns) + " |")
    out.append("|" + "|".join("---" for _ in df.columns) + "|")
    for row in df.itertuples(index=False):
        out.append("| " + " | ".join(cell(v) for v in row) + " |")
    return "\n".join(out) + "\n"


_TEX = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
    "≈": r"$\approx$",
    "±": r"$\pm$",
    "≤": r"$\le$",
    "≥": r"$\ge$",
    "<": r"$<$",
    ">": r"$>$",
    "−": r"$-$",
    "–": "--",
    "—": "---",
    "²": r"$^2$",
    "θ": r"$\theta$",
    "δ": r"$\delta$",
    "ω": r"$\omega$",
    "σ": r"$\sigma$",
    "χ": r"$\chi$",
    "§": r"\S{}",
    "₁": r"$_1$",
    "’": "'",
    "×": r"$\times$",
    "µ": r"$\mu$",
}


def _tex(s: str) -> str:
    return "".join(_TEX.get(ch, ch) for ch in s)


def to_latex(df: pd.DataFrame, caption: str | None = None) -> str:
    """A booktabs ``tabular`` (in a ``table`` float when a caption is given)."""
    cols = "l" * len(df.columns)
    out = []
    if caption:
        out += [r"\begin{table}[htbp]", r"\centering", rf"\caption{{{_tex(caption)}}}"]
    out += [rf"\begin{{tabular}}{{{cols}}}", r"\toprule"]
    out.append(" & ".join(_tex(str(c)) for c in df.columns) + r" \\")
    out.append(r"\midrule")
    for row in df.itertuples(index=False):
        out.append(" & ".join(_tex(format_value(v)) for v in row) + r" \\")
    out += [r"\bottomrule", r"\end{tabular}"]
    if caption:
        out.append(r"\end{table}")
    return "\n".join(out) + "\n"


def to_html(df: pd.DataFrame, title: str) -> str:
    """A standalone HTML page with the table (what the Snakemake report displays)."""
    esc = html.escape
    head = "".join(f"<th>{esc(str(c))}</th>" for c in df.columns)
    body = []
    for row in df.itertuples(index=False):
        cells = []
        for c, v in zip(df.columns, row, strict=True):
            cls = f' class="r-{esc(str(v))}"' if c.startswith("reproduced") else ""
            cells.append(f"<td{cls}>{esc(format_value(v))}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    style = (
        "body{font-family:DejaVu Sans,Arial,sans-serif;font-size:13px;margin:12px}"
        "table{border-collapse:collapse}th,td{border:1px solid #ccc;padding:3px 6px;"
        "text-align:left;vertical-align:top}th{background:#f0f0f0}"
        ".r-yes{background:#d9f2d9}.r-no{background:#f7d4d4}.r-missing{color:#888}"
    )
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{esc(title)}</title><style>{style}</style></head><body>\n"
        f"<h1>{esc(title)}</h1>\n<table><thead><tr>{head}</tr></thead><tbody>\n"
        + "\n".join(body)
        + "\n</tbody></table>\n</body></html>\n"
    )


def write_table(
    df: pd.DataFrame,
    paths: Sequence[str | os.PathLike],
    title: str,
    provenance: Mapping[str, Any] | None = None,
) -> list[Path]:
    """Write ``df`` to each path by suffix (``.csv``, ``.md``, ``.tex``, ``.html``), atomically.

    When ``provenance`` is given, a ``<file>.meta.json`` sidecar (docs/contracts.md,
    "Artifacts") is written beside the CSV file, the table's data; the Markdown,
    LaTeX and HTML files are renderings of the same rows.
    """
    render = {
        ".csv": to_csv_text,
        ".md": lambda d: to_markdown(d, title),
        ".tex": lambda d: to_latex(d, title),
        ".html": lambda d: to_html(d, title),
    }
    out = []
    for p in paths:
        path = Path(p)
        fn = render.get(path.suffix.lower())
        if fn is None:
            raise PlotInputError(
                f"{path}: table format {path.suffix!r} not supported; use one of {sorted(render)}"
            )
        text = fn(df)
        with atomic_write(path, "w") as fh:
            fh.write(text)
        if provenance is not None and path.suffix.lower() == ".csv":
            write_sidecar(path, provenance)
        out.append(path)
    return out
