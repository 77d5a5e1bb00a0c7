"""Figures beyond the paper: observability along the run, Monte-Carlo envelopes, NEES/NIS.

Inputs (docs/contracts.md, "Stage artifacts"):

``fusion/observability.json`` (kind ``observability``)
    ``data`` holds one or more *sections* (``recursion``: the observability matrix
    (51)–(53); ``gramian``: windowed observability Gramians), each either
    *along the run* — ``t`` [s] (N,), ``rank`` (N,), ``singular_values`` (N, n) — or
    *summarised* — ``rank_min``, ``rank_max``, ``singular_values_median`` (n,) and
    optionally ``singular_values_min`` (n,); optional ``rel_tol`` (rank tolerance,
    relative to the largest singular value) and ``null_space_readable`` (list of
    str). ``data["n_states"]`` is the state dimension (11). A ``data`` that has
    ``rank`` itself is read as a single section.
``fusion/mc_envelopes.parquet``
    ``estimator``, ``t`` [s] and per quantity ``q`` ∈ {x, y, theta}:
    ``err_<q>_median`` and ``err_<q>_p95`` (the 95th percentile), optionally a lower
    edge ``err_<q>_p025`` or ``err_<q>_p05`` and an upper ``err_<q>_p975``. Without a
    lower edge the envelope is read as one of the *absolute* error, band [0, p95].
``fusion/nees.parquet``
    ``estimator``, ``t`` [s], ``nees``, ``nis``, ``dof`` (NEES degrees of freedom);
    optionally ``nis_dof`` (default 3, the measurements (46)–(48)) and ``n_runs``
    (NEES averaged over that many runs; default 1).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from carfuse import chi2
from carfuse.plots.style import ESTIMATORS, PlotInputError, band_kwargs, line_kwargs, new_figure

__all__ = [
    "observability_sections",
    "plot_observability",
    "envelope_columns",
    "plot_mc_envelopes",
    "chi2_band",
    "nees_in_band_fraction",
    "plot_nees",
]

_SECTION_LABEL = {
    "recursion": "observability matrix (51)–(53)",
    "gramian": "windowed observability Gramian",
}


def observability_sections(data: Mapping[str, Any], source: str = "observability") -> dict:
    """The sections of an observability payload that can be drawn, by name.

    Returns
    -------
    dict
        ``name -> section mapping``; each has either ``t``/``rank``/``singular_values``
        or ``rank_min``/``rank_max``/``singular_values_median``.

    Raises
    ------
    PlotInputError
        When no section has the fields listed in the module docstring.
    """
    if not isinstance(data, Mapping):
        raise PlotInputError(f"{source}: field 'data' must be a mapping")
    cands = {"run": data} if "rank" in data or "rank_min" in data else {}
    for k in sorted(data):
        v = data[k]
        if isinstance(v, Mapping) and ("rank" in v or "rank_min" in v):
            cands[k] = v
    out = {}
    for name, sec in cands.items():
        if "rank" in sec:
            for f in ("t", "singular_values"):
                if f not in sec:
                    raise PlotInputError(
                        f"{source}: section {name!r} has 'rank' but no field {f!r} "
                        f"(expected t (N,), rank (N,), singular_values (N, n))"
                    )
            t = np.asarray(sec["t"], float)
            r = np.asarray(sec["rank"], float)
            sv = np.asarray(sec["singular_values"], float)
            if t.ndim != 1 or r.shape != t.shape or sv.ndim != 2 or sv.shape[0] != t.size:
                raise PlotInputError(
                    f"{source}: section {name!r}: shapes t {t.shape}, rank {r.shape}, "
                    f"singular_values {sv.shape} do not agree (expected (N,), (N,), (N, n))"
                )
        else:
            for f in ("rank_max", "singular_values_median"):
                if f not in sec:
                    raise PlotInputError(f"{source}: section {name!r}: field {f!r} missing")
        out[name] = sec
    if not out:
        raise PlotInputError(
            f"{source}: no observability section found in 'data' (keys {sorted(data)}); "
            "expected a mapping with 'rank' (along the run) or 'rank_min' (summary)"
        )
    return out


def plot_observability(data: Mapping[str, Any], source: str = "observability") -> Figure:
    """Rank and singular values of the error model's observability along the run.

    Top panel: rank against time (or the range of ranks when only a summary is
    stored), with the state dimension for reference. Bottom: singular values
    relative to the largest, log scale, with the rank tolerance; along the run one
    line per singular value (colour by index), or the spectrum (median, minimum over
    the run) against the index.
    """
    secs = observability_sections(data, source)
    n = data.get("n_states")
    fig, (ax_r, ax_s) = new_figure(2, 1, figsize=(7.0, 6.5), height_ratios=[1, 2])
    along = any("rank" in s for s in secs.values())
    notes = []
    for k, (name, sec) in enumerate(secs.items()):
        lab = _SECTION_LABEL.get(name, name)
        col = ["#0072B2", "#D55E00", "#009E73"][k % 3]
        tol = sec.get("rel_tol")
        if "rank" in sec:
            _draw_rank_along(ax_r, ax_s, sec, name, k, col, lab)
        else:
            _draw_rank_summary(ax_r, ax_s, sec, name, k, col, lab)
        if tol is not None:
            ax_s.axhline(
                float(tol),
                color=col,
                linewidth=0.8,
                linestyle="--",
                label=f"rank tolerance ({name})",
            )
        for v in sec.get("null_space_readable") or []:
            notes.append(f"unobservable ({name}): {v}")
    _rank_axis(ax_r, along, n)
    ax_r.legend(loc="best")
    ax_r.set_title("observability of the 11-state error model")
    ax_s.set_ylabel("σᵢ / σ₁ [-]")
    ax_s.legend(loc="best", ncols=2)
    if notes:
        ax_s.text(
            0.01,
            0.01,
            "\n".join(notes[:4]),
            transform=ax_s.transAxes,
            fontsize=7,
            va="bottom",
            ha="left",
            bbox={"facecolor": "white", "alpha": 0.8, "linewidth": 0},
        )
    return fig


def _draw_rank_along(ax_r, ax_s, sec, name: str, k: int, col: str, lab: str) -> None:
    """One section stored along the run: rank against time, one line per singular value.

    ``k``: the section's index (its line style), ``col``/``lab``: its colour and label.
    """
    cmap = matplotlib.colormaps["viridis"]
    t = np.asarray(sec["t"], float)
    ax_r.step(t, np.asarray(sec["rank"], float), where="mid", color=col, label=lab)
    sv = np.asarray(sec["singular_values"], float)
    rel = sv / np.where(sv[:, :1] > 0, sv[:, :1], 1.0)
    m = rel.shape[1]
    for i in range(m):
        ax_s.semilogy(
            t,
            np.clip(rel[:, i], 1e-300, None),
            color=cmap(i / max(m - 1, 1)),
            linestyle="solid" if k == 0 else (0, (4, 2)),
            linewidth=1.0,
            label=f"σ{i + 1} ({name})" if i in (0, m - 1) else None,
        )
    ax_s.set_xlabel("time t [s]")


def _draw_rank_summary(ax_r, ax_s, sec, name: str, k: int, col: str, lab: str) -> None:
    """One section stored as a summary: the range of ranks, the spectrum against the index."""
    markers = {"recursion": "o", "gramian": "s", "run": "o"}
    lo, hi = int(sec.get("rank_min", sec["rank_max"])), int(sec["rank_max"])
    ax_r.barh(k, hi - lo + 0.2, left=lo - 0.1, color=col, height=0.5, label=lab)
    ax_r.text(hi + 0.25, k, f"rank {lo}" if lo == hi else f"rank {lo}–{hi}", va="center")
    for key, ls in (("singular_values_median", "solid"), ("singular_values_min", ":")):
        if key in sec:
            sv = np.asarray(sec[key], float)
            idx = np.arange(1, sv.size + 1)
            ax_s.semilogy(
                idx,
                np.clip(sv / sv[0], 1e-300, None),
                marker=markers.get(name, "o"),
                linestyle=ls,
                color=col,
                label=f"{key.removeprefix('singular_values_')} over the run ({name})",
            )
    ax_s.set_xlabel("index i of the singular value")


def _rank_axis(ax_r, along: bool, n) -> None:
    """Labels and the state-dimension line ``n`` of the rank panel (time or rank axis)."""
    if along:
        ax_r.set_xlabel("time t [s]")
        ax_r.set_ylabel("rank [-]")
        if n is not None:
            ax_r.axhline(
                int(n), color="#000000", linewidth=0.8, linestyle=":", label=f"n = {int(n)} states"
            )
            ax_r.set_ylim(-0.5, int(n) + 1.5)
        ax_r.yaxis.get_major_locator().set_params(integer=True)
    else:
        ax_r.set_yticks([])
        ax_r.set_xlabel("rank of the observability test [-]")
        if n is not None:
            ax_r.axvline(
                int(n), color="#000000", linewidth=0.8, linestyle=":", label=f"n = {int(n)} states"
            )
            ax_r.set_xlim(0, int(n) + 2)


def envelope_columns(df: pd.DataFrame, q: str) -> tuple[str, str | None, str] | None:
    """(median, lower or None, upper) column names of quantity ``q``, or None if absent."""
    med = f"err_{q}_median"
    if med not in df.columns:
        return None
    upper = next((c for c in (f"err_{q}_p975", f"err_{q}_p95") if c in df.columns), None)
    if upper is None:
        return None
    lower = next((c for c in (f"err_{q}_p025", f"err_{q}_p05") if c in df.columns), None)
    return med, lower, upper


def plot_mc_envelopes(df: pd.DataFrame, source: str = "mc_envelopes") -> Figure:
    """Monte-Carlo error envelopes per estimator: median line and shaded band.

    Raises
    ------
    PlotInputError
        If ``estimator``/``t`` are missing, an estimator is unknown, or no quantity
        has a median and a 95 % column.
    """
    for c in ("estimator", "t"):
        if c not in df.columns:
            raise PlotInputError(f"{source}: column {c!r} missing; found {list(df.columns)}")
    unknown = sorted(set(df["estimator"].astype(str)) - set(ESTIMATORS))
    if unknown:
        raise PlotInputError(
            f"{source}: unknown estimator(s) {unknown}; expected {list(ESTIMATORS)}"
        )
    qs = [(q, envelope_columns(df, q)) for q in ("x", "y", "theta")]
    qs = [(q, c) for q, c in qs if c is not None]
    if not qs:
        raise PlotInputError(
            f"{source}: no envelope columns; expected err_<q>_median and err_<q>_p95 "
            f"for q in x, y, theta; found {list(df.columns)}"
        )
    fig, axes = new_figure(
        len(qs), 1, sharex=True, figsize=(7.0, 2.4 * len(qs) + 1.0), squeeze=False
    )
    axes = axes[:, 0]
    names = [n for n in ESTIMATORS if n in set(df["estimator"].astype(str))]
    unit = {"x": "m", "y": "m", "theta": "rad"}
    what = {"x": "error in X", "y": "error in Y", "theta": "heading error"}
    for ax, (q, (med, lo, hi)) in zip(axes, qs, strict=True):
        absolute = lo is None
        for name in names:
            g = df[df["estimator"].astype(str) == name].sort_values("t", kind="stable")
            m = g[med].to_numpy(float)
            if not np.any(np.isfinite(m)):
                continue
            t = g["t"].to_numpy(float)
            lower = np.zeros_like(m) if absolute else g[lo].to_numpy(float)
            ax.fill_between(t, lower, g[hi].to_numpy(float), **band_kwargs(name))
            ax.plot(t, m, **line_kwargs(name))
        ax.set_ylabel(f"{'|' + what[q] + '|' if absolute else what[q]} [{unit[q]}]")
        if not absolute:
            ax.axhline(0.0, color="#000000", linewidth=0.6, zorder=1)
    band = "0 to 95th percentile" if qs[0][1][1] is None else "central 95 %"
    axes[0].set_title(f"Monte-Carlo error envelopes: median (line), {band} (band)")
    axes[-1].set_xlabel("time t [s]")
    h, lab = axes[-1].get_legend_handles_labels()
    for a in axes[:-1]:
        for hh, ll in zip(*a.get_legend_handles_labels(), strict=True):
            if ll not in lab:
                h.append(hh)
                lab.append(ll)
    fig.legend(h, lab, loc="outside lower center", ncols=3)
    return fig


def chi2_band(dof: float, level: float = 0.95, n_runs: int = 1) -> tuple[float, float]:
    """Two-sided ``level`` band of a χ² statistic with ``dof`` degrees of freedom.

    With ``n_runs`` > 1 the statistic is an average over that many independent runs,
    so ``n_runs · mean`` is χ² with ``n_runs · dof`` degrees of freedom (Bar-Shalom,
    Li & Kirubarajan 2001, §5.4).
    """
    if dof <= 0 or n_runs < 1 or not 0 < level < 1:
        raise PlotInputError(
            f"chi2_band: need dof > 0, n_runs >= 1, 0 < level < 1; got {dof}, {n_runs}, {level}"
        )
    lo, hi = chi2.chi2_band(dof, level, n_runs)  # the one definition of the band
    return float(lo), float(hi)


def nees_in_band_fraction(values: np.ndarray, band: tuple[float, float]) -> float:
    """Fraction of the finite ``values`` inside ``[band[0], band[1]]`` (NaN if none)."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return float("nan")
    return float(np.mean((v >= band[0]) & (v <= band[1])))


def _bands(dof: np.ndarray, level: float, n_runs: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-instant χ² band of a statistic with per-instant ``dof`` (NaN where dof ≤ 0)."""
    lo = np.full(dof.shape, np.nan)
    hi = np.full(dof.shape, np.nan)
    for d in np.unique(dof[np.isfinite(dof) & (dof > 0)]):
        sel = dof == d
        lo[sel], hi[sel] = chi2_band(float(d), level, n_runs)
    return lo, hi


def plot_nees(
    df: pd.DataFrame, level: float = 0.95, nis_dof: int = 3, source: str = "nees"
) -> Figure:
    """NEES and NIS of each estimator against time with their two-sided χ² bands.

    One convention (:mod:`carfuse.fusion.montecarlo`): the NEES is not divided by its
    degrees of freedom n (its expected value is n); with a column ``n_runs`` > 1 the
    values are averages over that many runs (ANEES, ANIS) and the band is
    χ²(n_runs·n)/n_runs. The band follows the per-instant dof (the first instants may
    have fewer); the legend gives the fraction of instants inside it and the most
    frequent n.

    Parameters
    ----------
    df : DataFrame
        See the module docstring.
    level : float
        Band probability.
    nis_dof : int
        NIS degrees of freedom when the table has no ``nis_dof`` column (3: the
        measurement differences (46)–(48)).
    """
    for c in ("estimator", "t", "nees", "nis", "dof"):
        if c not in df.columns:
            raise PlotInputError(
                f"{source}: column {c!r} missing; expected estimator, t, nees, nis, dof; "
                f"found {list(df.columns)}"
            )
    unknown = sorted(set(df["estimator"].astype(str)) - set(ESTIMATORS))
    if unknown:
        raise PlotInputError(
            f"{source}: unknown estimator(s) {unknown}; expected {list(ESTIMATORS)}"
        )
    names = [n for n in ESTIMATORS if n in set(df["estimator"].astype(str))]
    # A log without true error states (a recorded one) has no NEES: NIS panel alone.
    has_nees = bool(np.isfinite(df["nees"].to_numpy(float)).any())
    if has_nees:
        fig, (ax1, ax2) = new_figure(2, 1, sharex=True, figsize=(7.0, 6.0))
    else:
        fig, ax2 = new_figure(1, 1, figsize=(7.0, 3.5))
        ax1 = None
    runs = 1
    for name in names:
        g = df[df["estimator"].astype(str) == name].sort_values("t", kind="stable")
        t = g["t"].to_numpy(float)
        runs = int(g["n_runs"].iloc[0]) if "n_runs" in g.columns else 1
        nd = g["nis_dof"].to_numpy(float) if "nis_dof" in g.columns else np.full(t.size, nis_dof)
        panels = [(ax2, "nis", nd)]
        if has_nees:
            panels.insert(0, (ax1, "nees", g["dof"].to_numpy(float)))
        for ax, col, dof in panels:
            v = g[col].to_numpy(float)
            ok = np.isfinite(v) & np.isfinite(dof) & (dof > 0)
            if not np.any(ok):
                continue
            lo, hi = _bands(dof, level, runs)
            frac = float(np.mean((v[ok] >= lo[ok]) & (v[ok] <= hi[ok])))
            n_mode = float(pd.Series(dof[ok]).mode().iloc[0])
            ax.semilogy(
                t,
                np.clip(v, 1e-6, None),
                **line_kwargs(
                    name,
                    label=f"{line_kwargs(name)['label']} ({100 * frac:.0f} % in band, "
                    f"n = {n_mode:g})",
                ),
            )
            ax.fill_between(t, lo, hi, **band_kwargs(name, alpha=0.10))
            ax.plot(
                t,
                np.where(ok, dof, np.nan),
                color=line_kwargs(name)["color"],
                linewidth=0.6,
                linestyle=":",
            )
    avg = f"average over {runs} runs, " if runs > 1 else ""
    ax2.set_ylabel("ANIS [-]" if runs > 1 else "NIS [-]")
    ax2.set_xlabel("time t [s]")
    bands = f"{avg}{100 * level:g} % χ² bands (dotted: n, the expected value)"
    if has_nees:
        ax1.set_ylabel("ANEES [-]" if runs > 1 else "NEES [-]")
        ax1.set_title(f"consistency: {bands}")
        ax1.legend(loc="best")
    else:
        ax2.set_title(f"consistency: {bands}; no NEES: the log has no true error states")
    if ax2.lines:
        ax2.legend(loc="best")
    return fig
