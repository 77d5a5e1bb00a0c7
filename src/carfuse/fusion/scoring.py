r"""Trajectory scoring as the SLAM/odometry community scores, and the single-source floors.

Per estimate against the reference (``truth_*``):

* **2-D position error** :math:`e_k = \lVert p_k - q_k \rVert` (Euclidean, besides the
  per-axis errors of :func:`carfuse.fusion.estimators.trajectory_metrics`);
* **ATE** (absolute trajectory error): RMSE of :math:`e_k` after the SE(2) alignment
  :math:`(R(\varphi), t)` of the *whole run* that minimises
  :math:`\sum_k \lVert q_k - R p_k - t \rVert^2` — the closed form of Horn (1987) /
  Umeyama (1991) without scale, in 2-D: with centred points :math:`p', q'`,
  :math:`\varphi = \operatorname{atan2}(\sum p'_x q'_y - p'_y q'_x,\ \sum p'_x q'_x +
  p'_y q'_y)`, :math:`t = \bar q - R \bar p` (``evo_ape tum ref est --align``);
* **RPE** (relative pose error) per distance Δ (10 m, 100 m), as ``evo_rpe --delta Δ
  --delta_unit m --all_pairs``: for every start sample i, j is the first sample whose
  reference path length from i is ≥ Δ; the relative-pose error
  :math:`E_{ij} = (Q_i^{-1} Q_j)^{-1} (P_i^{-1} P_j)` gives the translation error
  :math:`\lVert \operatorname{trans} E_{ij} \rVert` (= ‖Δp − Δq‖ rotated, the same
  norm) and the rotation error :math:`|\operatorname{wrap}(Δθ_p - Δθ_q)|`; reported as
  RMSE over the pairs and their count (no pair when the run is shorter than Δ: the key
  is then absent and ``rpe_<Δ>m_pairs`` is 0);
* **heading error** :math:`\operatorname{wrap}(θ_k - θ^{ref}_k)` (RMS and max).

Samples where the estimate or the reference is not finite are left out and counted
(``scored_samples``); an estimate without heading (accelerometer) gets no heading or
RPE metrics, one without position (compass) no position metrics.

Single-source floors (issue 13 item 6): what a user gets from one sensor with no
filter — the gyro integrated from the initial heading, the IMU's own yaw (the
``compass`` estimator), dead reckoning from the speed and the gyro, and from the
speed and the steering (the ``odometry`` estimator) — and, per run, the ratios best
fused / best single source of the heading RMS and the 2-D position RMS.

TUM files: ``timestamp x y z qx qy qz qw`` (s, m, unit quaternion of the yaw), the
format ``evo_ape tum`` reads.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping, Sequence

import numpy as np
import pandas as pd
from scipy.integrate import cumulative_trapezoid

from carfuse.artifacts import atomic_write
from carfuse.fusion.errors import FusionInputError
from carfuse.fusion.navigation import wrap_angle

__all__ = [
    "RPE_DELTAS_M",
    "SINGLE_SOURCES",
    "align_se2",
    "ate",
    "rpe",
    "score_estimate",
    "single_source_baselines",
    "floor_ratios",
    "score_run",
    "tum_text",
    "write_tum",
]

#: Distances of the RPE [m].
RPE_DELTAS_M = (10.0, 100.0)
#: Estimators that use one sensor (or the speed with one sensor) and no filter.
SINGLE_SOURCES = ("odometry", "accelerometer", "compass", "gyro_yaw", "speed_gyro")


def align_se2(est_xy: np.ndarray, ref_xy: np.ndarray) -> tuple[float, np.ndarray]:
    """SE(2) alignment (no scale) of ``est_xy`` onto ``ref_xy`` by least squares.

    Parameters
    ----------
    est_xy, ref_xy : ndarray, shape (N, 2)
        Positions [m], matched sample by sample (N ≥ 2, finite).

    Returns
    -------
    phi : float
        Rotation [rad].
    t : ndarray, shape (2,)
        Translation [m]: ``ref ≈ R(phi) @ est + t``.

    Examples
    --------
    >>> p = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0]])
    >>> c, s = np.cos(0.3), np.sin(0.3)
    >>> q = p @ np.array([[c, -s], [s, c]]).T + [5.0, -1.0]
    >>> phi, t = align_se2(p, q)
    >>> round(phi, 12), np.round(t, 12).tolist()
    (0.3, [5.0, -1.0])
    """
    p, q = np.asarray(est_xy, float), np.asarray(ref_xy, float)
    if p.shape != q.shape or p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 2:
        raise FusionInputError(f"align_se2: need two (N >= 2, 2) arrays, got {p.shape}, {q.shape}")
    pm, qm = p.mean(axis=0), q.mean(axis=0)
    pc, qc = p - pm, q - qm
    phi = math.atan2(
        float(np.sum(pc[:, 0] * qc[:, 1] - pc[:, 1] * qc[:, 0])),
        float(np.sum(pc[:, 0] * qc[:, 0] + pc[:, 1] * qc[:, 1])),
    )
    return phi, qm - _rot(phi) @ pm


def _rot(phi: float) -> np.ndarray:
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, -s], [s, c]])


def ate(est_xy: np.ndarray, ref_xy: np.ndarray) -> dict[str, float]:
    """Absolute trajectory error after the whole-run SE(2) alignment (module docstring).

    Returns
    -------
    dict
        ``rmse_m``, ``max_m`` (aligned 2-D errors), ``align_rotation_rad``,
        ``align_translation_m`` (norm of t).

    Examples
    --------
    >>> p = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 1.0]])
    >>> round(ate(p, p + [3.0, 4.0])["rmse_m"], 12), ate(p, p + [3.0, 4.0])["align_translation_m"]
    (0.0, 5.0)
    """
    phi, t = align_se2(est_xy, ref_xy)
    aligned = np.asarray(est_xy, float) @ _rot(phi).T + t
    e = np.hypot(*(aligned - np.asarray(ref_xy, float)).T)
    return {
        "rmse_m": float(np.sqrt(np.mean(e**2))),
        "max_m": float(np.max(e)),
        "align_rotation_rad": float(phi),
        "align_translation_m": float(np.hypot(*t)),
    }


def _pairs_by_distance(ref_xy: np.ndarray, delta_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j): j the first sample with reference path length from i ≥ Δ."""
    steps = np.hypot(*np.diff(ref_xy, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(steps)])
    # ≥ Δ up to rounding: a path summed from 0.1 m steps must reach exactly 10 m
    j = np.searchsorted(s, s + delta_m * (1.0 - 1e-9), side="left")
    i = np.arange(s.size)
    ok = j < s.size
    return i[ok], j[ok]


def rpe(est: np.ndarray, ref: np.ndarray, delta_m: float) -> dict[str, float]:
    """Relative pose error over reference path length ``delta_m`` (module docstring).

    Parameters
    ----------
    est, ref : ndarray, shape (N, 3)
        Poses ``x [m], y [m], θ [rad]`` matched sample by sample.
    delta_m : float
        Path length Δ [m] of the reference between the two poses of a pair.

    Returns
    -------
    dict
        ``pairs`` (count); with at least one pair also ``trans_rmse_m``,
        ``trans_max_m``, ``rot_rmse_rad``, ``trans_rmse_per_m`` (= trans_rmse / Δ,
        the drift rate).

    Examples
    --------
    A 5 % odometry scale error on a straight 20 m line: each 10 m pair is 0.5 m off
    (a rigid rotation of the whole estimate would give 0: RPE ignores global frames).

    >>> x = np.linspace(0.0, 20.0, 201)
    >>> ref = np.c_[x, 0 * x, 0 * x]
    >>> r = rpe(np.c_[1.05 * x, 0 * x, 0 * x], ref, 10.0)
    >>> r["pairs"], round(r["trans_rmse_m"], 9), r["rot_rmse_rad"]
    (101, 0.5, 0.0)
    """
    est, ref = np.asarray(est, float), np.asarray(ref, float)
    i, j = _pairs_by_distance(ref[:, :2], float(delta_m))
    out: dict[str, float] = {"pairs": int(i.size)}
    if not i.size:
        return out
    dp = _relative(est, i, j)
    dq = _relative(ref, i, j)
    # trans(E) = R(-dθ_q) (dp_t - dq_t): the rotation keeps the norm
    et = np.hypot(dp[:, 0] - dq[:, 0], dp[:, 1] - dq[:, 1])
    er = wrap_angle(dp[:, 2] - dq[:, 2])
    out["trans_rmse_m"] = float(np.sqrt(np.mean(et**2)))
    out["trans_max_m"] = float(np.max(et))
    out["rot_rmse_rad"] = float(np.sqrt(np.mean(er**2)))
    out["trans_rmse_per_m"] = out["trans_rmse_m"] / float(delta_m)
    return out


def _relative(pose: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """P_i⁻¹ P_j in SE(2): body-frame displacement of j seen from i, and Δθ."""
    d = pose[j, :2] - pose[i, :2]
    c, s = np.cos(pose[i, 2]), np.sin(pose[i, 2])
    return np.c_[c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], pose[j, 2] - pose[i, 2]]


def score_estimate(
    df: pd.DataFrame, name: str, prefix: str, deltas_m: Sequence[float] = RPE_DELTAS_M
) -> dict[str, float]:
    """Trajectory metrics of one estimate: 2-D error, ATE, RPE, heading error.

    Parameters
    ----------
    df : DataFrame
        ``x, y, theta`` and ``truth_x, truth_y, truth_theta`` (one estimator's frame of
        :func:`carfuse.fusion.estimators.run_estimators`).
    name : str
        Estimator name.
    prefix : str
        Metric prefix, e.g. ``fusion.paper``.

    Returns
    -------
    dict
        ``<prefix>.<name>.{pos_err_2d_max_m, pos_err_2d_rms_m, ate_rmse_m, ate_max_m,
        ate_align_rotation_rad, ate_align_translation_m, heading_err_rms_rad,
        heading_err_max_rad, rpe_<Δ>m_pairs, rpe_<Δ>m_trans_rmse_m, ...,
        scored_samples}``; empty without truth.

    Examples
    --------
    >>> t = np.arange(5.0)
    >>> df = pd.DataFrame({"x": t, "y": 0 * t + 0.3, "theta": 0 * t, "truth_x": t,
    ...                    "truth_y": 0 * t, "truth_theta": 0 * t})
    >>> m = score_estimate(df, "odometry", "fusion.paper")
    >>> round(m["fusion.paper.odometry.pos_err_2d_rms_m"], 12)
    0.3
    >>> m["fusion.paper.odometry.ate_rmse_m"] < 1e-12  # a translated copy aligns exactly
    True
    """
    if not {"truth_x", "truth_y", "truth_theta"} <= set(df.columns):
        return {}
    key = f"{prefix}.{name}"
    g = {c: df[c].to_numpy(float) for c in ("x", "y", "theta", "truth_x", "truth_y", "truth_theta")}
    has_pos = bool(np.isfinite(g["x"]).any() and np.isfinite(g["y"]).any())
    has_head = bool(np.isfinite(g["theta"]).any())
    need = [c for c in g if c.startswith("truth")] + (["x", "y"] if has_pos else [])
    need += ["theta"] if has_head else []
    ok = np.logical_and.reduce([np.isfinite(g[c]) for c in need])
    out: dict[str, float] = {f"{key}.scored_samples": int(ok.sum())}
    if ok.sum() < 2:
        return out
    g = {c: v[ok] for c, v in g.items()}
    ref = np.c_[g["truth_x"], g["truth_y"], g["truth_theta"]]
    if has_pos:
        e2 = np.hypot(g["x"] - g["truth_x"], g["y"] - g["truth_y"])
        out[f"{key}.pos_err_2d_max_m"] = float(np.max(e2))
        out[f"{key}.pos_err_2d_rms_m"] = float(np.sqrt(np.mean(e2**2)))
        a = ate(np.c_[g["x"], g["y"]], ref[:, :2])
        out.update({f"{key}.ate_{k}": v for k, v in a.items()})
    if has_head:
        eh = wrap_angle(g["theta"] - g["truth_theta"])
        out[f"{key}.heading_err_rms_rad"] = float(np.sqrt(np.mean(eh**2)))
        out[f"{key}.heading_err_max_rad"] = float(np.max(np.abs(eh)))
    if has_pos and has_head:
        est = np.c_[g["x"], g["y"], g["theta"]]
        for d in deltas_m:
            r = rpe(est, ref, d)
            out.update({f"{key}.rpe_{d:g}m_{k}": v for k, v in r.items()})
    return out


def single_source_baselines(
    signals: Mapping[str, pd.DataFrame],
    t: np.ndarray,
    wheel_radius_m: float,
    pose0: tuple[float, float, float],
) -> dict[str, pd.DataFrame]:
    """Estimates from one sensor without a filter, on the filter's grid ``t``.

    ``gyro_yaw``: θ₀ + ∫ gyro_z dt (heading only); ``speed_gyro``: dead reckoning with
    the speed v = r ω₁ (tachometer) and that heading, ẋ = v cos θ, ẏ = v sin θ. Both
    are integrated by the trapezoidal rule on the gyro's own samples (the faster
    signal on the robots here), the speed linearly interpolated onto them, then
    interpolated onto ``t``. Needs ``gyro_z`` (and ``tachometer`` for ``speed_gyro``);
    returns ``{}`` without a gyro.

    Parameters
    ----------
    signals : mapping of DataFrame
        Contracts signals (``t``, ``value``).
    t : ndarray, shape (N,)
        Output times [s].
    wheel_radius_m : float
        r of ω₁ → v [m].
    pose0 : (x₀ [m], y₀ [m], θ₀ [rad])
        Start pose at ``t[0]`` (the filters' own initial pose, for a fair comparison).

    Returns
    -------
    dict of DataFrame
        Name → ``t, x, y, theta``.

    Examples
    --------
    >>> tg = np.linspace(0.0, 10.0, 1001)
    >>> sig = {"gyro_z": pd.DataFrame({"t": tg, "value": 0 * tg + 0.1}),
    ...        "tachometer": pd.DataFrame({"t": tg, "value": 0 * tg + 20.0})}
    >>> b = single_source_baselines(sig, tg, 0.05, (0.0, 0.0, 0.0))
    >>> round(float(b["gyro_yaw"]["theta"].iloc[-1]), 9)   # 0.1 rad/s for 10 s
    1.0
    >>> bool(abs(b["speed_gyro"]["x"].iloc[-1] - 10 * np.sin(1.0)) < 1e-5)  # (v/ω) sin θ
    True
    """
    if "gyro_z" not in signals:
        return {}
    t = np.asarray(t, float)
    tg = signals["gyro_z"]["t"].to_numpy(float)
    wz = signals["gyro_z"]["value"].to_numpy(float)
    keep = (tg >= t[0]) & (tg <= t[-1]) & np.isfinite(wz)
    tg, wz = np.concatenate([[t[0]], tg[keep], [t[-1]]]), wz[keep]
    if wz.size == 0:
        raise FusionInputError("gyro_z: no finite sample inside the evaluation run")
    wz = np.interp(tg, tg[1:-1], wz)  # hold the end values out to the grid's ends
    x0, y0, th0 = (float(v) for v in pose0)
    th = th0 + cumulative_trapezoid(wz, tg, initial=0.0)
    nan = np.full_like(t, np.nan)
    out = {"gyro_yaw": pd.DataFrame({"t": t, "x": nan, "y": nan, "theta": np.interp(t, tg, th)})}
    if "tachometer" in signals:
        ts = signals["tachometer"]["t"].to_numpy(float)
        v = wheel_radius_m * np.interp(tg, ts, signals["tachometer"]["value"].to_numpy(float))
        x = x0 + cumulative_trapezoid(v * np.cos(th), tg, initial=0.0)
        y = y0 + cumulative_trapezoid(v * np.sin(th), tg, initial=0.0)
        out["speed_gyro"] = pd.DataFrame(
            {
                "t": t,
                "x": np.interp(t, tg, x),
                "y": np.interp(t, tg, y),
                "theta": out["gyro_yaw"]["theta"],
            }
        )
    return out


def floor_ratios(
    metrics: Mapping[str, float], prefix: str, estimators: Iterable[str]
) -> dict[str, float | str]:
    """Best fused / best single source in heading RMS and 2-D position RMS.

    Fused: every estimator not in :data:`SINGLE_SOURCES`. Each best is the smallest
    ``heading_err_rms_rad`` / ``pos_err_2d_rms_m`` among those that have it.

    Returns
    -------
    dict
        ``<prefix>.floors.{heading,pos_2d}_{ratio, best_fused, best_single,
        best_fused_rms, best_single_rms}``; a quantity with no fused or no single
        estimate has no entry.

    Examples
    --------
    >>> m = {"f.odometry.pos_err_2d_rms_m": 2.0, "f.kf_full.pos_err_2d_rms_m": 1.0}
    >>> floor_ratios(m, "f", ["odometry", "kf_full"])["f.floors.pos_2d_ratio"]
    0.5
    """
    out: dict[str, float | str] = {}
    names = list(estimators)
    for what, key in (("heading", "heading_err_rms_rad"), ("pos_2d", "pos_err_2d_rms_m")):
        have = {
            n: float(metrics[f"{prefix}.{n}.{key}"])
            for n in names
            if f"{prefix}.{n}.{key}" in metrics
        }
        fused = {n: v for n, v in have.items() if n not in SINGLE_SOURCES}
        single = {n: v for n, v in have.items() if n in SINGLE_SOURCES}
        if not fused or not single:
            continue
        bf, bs = min(fused, key=fused.get), min(single, key=single.get)
        out[f"{prefix}.floors.{what}_best_fused"] = bf
        out[f"{prefix}.floors.{what}_best_single"] = bs
        out[f"{prefix}.floors.{what}_best_fused_rms"] = fused[bf]
        out[f"{prefix}.floors.{what}_best_single_rms"] = single[bs]
        if single[bs] > 0:  # a perfect single source has no finite ratio: none reported
            out[f"{prefix}.floors.{what}_ratio"] = fused[bf] / single[bs]
    return out


def score_run(
    estimates: Mapping[str, pd.DataFrame],
    signals: Mapping[str, pd.DataFrame],
    wheel_radius_m: float,
    prefix: str,
) -> dict[str, float | str]:
    """Every scoring metric of one evaluation run: estimates, baselines, floors.

    Parameters
    ----------
    estimates : mapping of DataFrame
        :func:`carfuse.fusion.estimators.run_estimators`' frames (``t, x, y, theta``,
        ``truth_*``), all on one grid.
    signals : mapping of DataFrame
        The run's signals (for the baselines: ``gyro_z``, ``tachometer``).
    wheel_radius_m : float
        r [m] (speed v = r ω₁).
    prefix : str
        ``fusion.<run>``.

    Returns
    -------
    dict
        :func:`score_estimate` of every estimate and of :func:`single_source_baselines`
        (started at the odometry's initial pose, which is the filters' own, else the
        reference's), then :func:`floor_ratios`; only the per-estimate counts without a
        reference.

    Examples
    --------
    >>> t = np.linspace(0.0, 10.0, 101)
    >>> tr = {"truth_x": t, "truth_y": 0 * t, "truth_theta": 0 * t}
    >>> def frame(x):
    ...     return pd.DataFrame({"t": t, "x": x, "y": 0 * t, "theta": 0 * t, **tr})
    >>> est = {"odometry": frame(1.1 * t), "kf_full": frame(t + 0.1)}
    >>> m = score_run(est, {}, 0.05, "fusion.r")
    >>> # 0.1 / (0.1 sqrt(mean t²)) = 1 / sqrt(33.5) over t = 0, 0.1, ..., 10 s
    >>> m["fusion.r.floors.pos_2d_best_fused"], round(m["fusion.r.floors.pos_2d_ratio"], 3)
    ('kf_full', 0.173)
    """
    out: dict[str, float | str] = {}
    for name, df in estimates.items():
        out.update(score_estimate(df, name, prefix))
    some = next(iter(estimates.values()), None)
    if some is None or "truth_x" not in some:
        return out
    t = some["t"].to_numpy(float)
    odo = estimates.get("odometry")
    pose0 = tuple(float(odo[c].iloc[0]) for c in ("x", "y", "theta")) if odo is not None else ()
    if len(pose0) != 3 or not np.all(np.isfinite(pose0)):
        pose0 = tuple(float(some[c].iloc[0]) for c in ("truth_x", "truth_y", "truth_theta"))
    truth = some[["truth_x", "truth_y", "truth_theta"]].reset_index(drop=True)
    base = single_source_baselines(signals, t, wheel_radius_m, pose0)
    for name, df in base.items():
        out.update(score_estimate(pd.concat([df, truth], axis=1), name, prefix))
    out.update(floor_ratios(out, prefix, [*estimates, *base]))
    return out


def tum_text(
    t_s: np.ndarray, x: np.ndarray, y: np.ndarray, theta: np.ndarray, comment: str = ""
) -> str:
    """TUM trajectory text: ``timestamp x y z qx qy qz qw`` per line (z = 0, yaw quaternion).

    ``timestamp`` is in seconds (absolute, 9 decimals: ns); rows with a non-finite
    value are left out. ``comment`` lines are prefixed with ``#`` (evo skips them).

    Examples
    --------
    >>> one = lambda v: np.array([v])
    >>> print(tum_text(one(1.5), one(1.0), one(2.0), one(np.pi)), end="")
    1.500000000 1.000000000 2.000000000 0 0 0 1.000000000 0.000000000
    """
    t_s, x, y, theta = (np.asarray(v, float) for v in (t_s, x, y, theta))
    ok = np.isfinite(t_s) & np.isfinite(x) & np.isfinite(y) & np.isfinite(theta)
    lines = [f"# {c}" for c in comment.splitlines() if c]
    qz, qw = np.sin(theta[ok] / 2.0), np.cos(theta[ok] / 2.0)
    for row in zip(t_s[ok], x[ok], y[ok], qz, qw, strict=True):
        lines.append("{:.9f} {:.9f} {:.9f} 0 0 0 {:.9f} {:.9f}".format(*row))
    return "\n".join(lines) + "\n"


def write_tum(
    path: str | os.PathLike,
    t_s: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    theta: np.ndarray,
    comment: str = "",
) -> None:
    """Write :func:`tum_text` atomically to ``path``."""
    with atomic_write(path, "w") as fh:
        fh.write(tum_text(t_s, x, y, theta, comment))
