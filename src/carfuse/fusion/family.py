r"""One virtual robot through simulate → noise → fusion, with nothing but its config.

Issue 13 item 3: a robot of :mod:`carfuse.sim.family` (its ``vehicle``, ``motors``,
``sensors``, scenarios and sample rate drawn) is simulated twice — the still log
(``scenarios.stationary``) and the evaluation run (``scenarios.paper``) — the noise
stage's library characterises the still log (:func:`carfuse.noise.characterise_signals`,
the config's ``noise.options``), and the fusion runs on the evaluation log with the
config's ``fusion`` section, started from the log (``initial_state: log``: heading from
the compass, speed from the wheels, position where the scenario declares the robot
starts). Nothing is taken from the truth but the scores. Two settings differ from the
paper run's, both for every robot: y₁, y₂'s noise is derived from the robot's own log
(:func:`_noise_model`), and the filters relinearise at the more likely of the
filtered and the smoothed estimate (:func:`_fusion_config`).

Scores (the floors of issue 13 item 3):

* ``pos_ratio_<est>``: 2-D position RMS of ``kf_full``/``rts`` over the odometry's
  (floor ≤ 0.5), the 2-D RMS being :math:`\sqrt{\mathrm{rms}_x^2 + \mathrm{rms}_y^2}`;
* ``heading_ratio_<est>``: heading RMS over the compass's (floor ≤ 0.7);
* ``anees_in_band``: fraction of the instants at which the ANEES of ``kf_full`` over
  ``n_mc`` Monte-Carlo runs (truth kept, sensors redrawn, :mod:`carfuse.fusion.montecarlo`)
  lies in its two-sided 95 % band (``n_mc · ANEES`` ~ χ² with ``n_mc · dof`` degrees of
  freedom; floor ≥ 0.8).

Examples
--------
>>> from carfuse.fusion.family import FLOORS
>>> FLOORS["pos_ratio_kf_full"], FLOORS["heading_ratio_rts"], FLOORS["anees_in_band"]
(0.5, 0.7, 0.8)
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["FLOORS", "evaluate_robot", "meets_floors"]

#: Floors of issue 13 item 3: ratios at most, the ANEES fraction at least.
FLOORS = {
    "pos_ratio_kf_full": 0.5,
    "pos_ratio_rts": 0.5,
    "heading_ratio_kf_full": 0.7,
    "heading_ratio_rts": 0.7,
    "anees_in_band": 0.8,
}
_CHANNELS = ("accel_x", "accel_y", "tachometer", "compass")


def _rms2d(m: Mapping, est: str) -> float:
    return math.hypot(m[f"fusion.{est}.pos_err_x_rms_m"], m[f"fusion.{est}.pos_err_y_rms_m"])


def _noise_model(cfg: Mapping, still, T: float):
    """The filter's noise model from the still log, as the noise and fusion stages build it.

    y₁, y₂'s noise is the discretisation error of the robot's own log
    (``r_position_m: derived``, :func:`carfuse.fusion.estimators.derived_measurement_noise`;
    issue 13 item 2: derived at the log's rate, not typed): the config's 1e-7 m was
    measured on the paper run, and a robot sampled at 14–20 Hz or with sharper
    acceleration kinks integrates its accelerometer with errors of millimetres
    (family robot 5, noise-free sensors: 5–6 mm RMS in X_a, Y_a), which a 1e-7 m
    position difference turns into heading information it does not have. Measured on
    family seed 1 (--mc 20, ``relinearise_at: likelihood``): the ANEES floor met by
    1/20 robots with 1e-7 m, 4/20 derived; robot 5: ANEES inside its band 0.002 → 0.83
    of the instants (the heading's filter std 6e-4 rad against an error of 5e-3 rad
    with 1e-7 m; without y₁, y₂ the heading NEES is in its band 98 % of the time)."""
    from carfuse.fusion.noise_model import NoiseModel
    from carfuse.noise import characterise_signals
    from carfuse.stages.fusion import _first_order

    results, _ = characterise_signals(
        still, _CHANNELS, options=(cfg.get("noise") or {}).get("options") or None
    )
    dicts = {ch: _first_order(dict(results[ch]), ch) for ch in _CHANNELS}
    settings = {**cfg["fusion"].get("noise_settings", {}), "r_position_m": "derived"}
    return NoiseModel.from_sensor_dicts(dicts, T, **settings)


def _fusion_config(cfg: Mapping, start: str = "log", overrides: Mapping | None = None) -> dict:
    """The config's estimators section, started from the log at the declared position
    (``start="log"``) or at the scenario's declared pose and speed (``"declared"``:
    the user knows how the robot starts; for a simulated robot that is its truth).

    Started from the log, the filters relinearise at the more likely of the filtered
    and the whole log's (Gauss–Newton smoothed) estimate (``relinearise_at:
    likelihood``): the compass's first error is then a common heading error of both
    navigations that a filtered pass learns only seconds later, and the filtered
    relinearisation can drift to a wrong fixed point
    (:class:`carfuse.fusion.estimators.FusionConfig` says what was measured)."""
    ec = dict(cfg["fusion"]["estimators_config"])
    ini = cfg["scenarios"]["paper"].get("initial", {})
    x, y, th = (float(ini.get(k, 0.0)) for k in ("x", "y", "theta"))
    ec.update(
        estimators=["odometry", "compass", "kf_full", "rts"],
        initial_state=start,
        initial_pose=[x, y, th],
        initial_velocity=None,
        observability=False,
        relinearise_at="likelihood" if start == "log" else ec.get("relinearise_at", "filtered"),
    )
    ec.update(overrides or {})
    if start == "declared":
        from carfuse.model.vehicle import VehicleParams, body_velocity

        vp = VehicleParams.from_dict(cfg["vehicle"])
        vx, vy, _ = (
            float(v)
            for v in body_velocity(vp, float(ini.get("delta", 0.0)), float(ini.get("omega1", 0.0)))
        )
        c, s = math.cos(th), math.sin(th)
        ec["initial_velocity"] = [c * vx - s * vy, s * vx + c * vy]
    return ec


def evaluate_robot(
    cfg: Mapping[str, Any],
    n_mc: int = 20,
    still_duration_s: float | None = None,
    start: str = "log",
    fusion_overrides: Mapping[str, Any] | None = None,
) -> dict:
    """Scores of one robot (module docstring).

    Parameters
    ----------
    cfg : mapping
        A full configuration (e.g. :func:`carfuse.sim.family.draw_robot`).
    n_mc : int
        Monte-Carlo runs of the ANEES (0: none).
    still_duration_s : float, optional
        Shorter still log than the config's (benchmarks on a small machine); the noise
        stage then estimates with the larger standard errors it reports.
    start : {"log", "declared"}
        Where the navigations start (:func:`_fusion_config`).
    fusion_overrides : mapping, optional
        ``FusionConfig`` fields set after the family's (comparisons, e.g.
        ``{"relinearise_at": "filtered"}``).

    Returns
    -------
    dict
        ``pos_ratio_*``, ``heading_ratio_*``, ``anees_in_band`` and the raw RMS values.
    """
    from carfuse.fusion.estimators import chi2_band, run_estimators
    from carfuse.fusion.montecarlo import redraw_sensors, seed_for
    from carfuse.model.vehicle import VehicleParams
    from carfuse.sim import simulate

    vp = VehicleParams.from_dict(cfg["vehicle"])
    seed = int(cfg.get("seed", 0))
    st = copy.deepcopy(dict(cfg["scenarios"]["stationary"]))
    if still_duration_s is not None:
        st["duration_s"] = float(still_duration_s)
    ev = cfg["scenarios"]["paper"]
    still = simulate(st, vp, cfg["motors"], cfg["sensors"], seed + int(st.get("seed_offset", 1)))
    log = simulate(ev, vp, cfg["motors"], cfg["sensors"], seed + int(ev.get("seed_offset", 0)))
    noise = _noise_model(cfg, still.signals, float(ev["sample_time_s"]))
    ec = _fusion_config(cfg, start, fusion_overrides)
    _, m, _ = run_estimators(log.signals, vp, noise, ec)
    out = {
        "odometry_pos_rms_m": _rms2d(m, "odometry"),
        "compass_heading_rms_rad": m["fusion.compass.heading_err_rms_rad"],
    }
    for est in ("kf_full", "rts"):
        out[f"{est}_pos_rms_m"] = _rms2d(m, est)
        out[f"pos_ratio_{est}"] = out[f"{est}_pos_rms_m"] / out["odometry_pos_rms_m"]
        h = m[f"fusion.{est}.heading_err_rms_rad"]
        out[f"heading_ratio_{est}"] = h / out["compass_heading_rms_rad"]
    out["nis_rejected"] = m.get("fusion.kf_full.nis_rejected", 0)
    if n_mc > 0:
        ec_mc = {**ec, "estimators": ["kf_full"]}
        runs = []
        for i in range(n_mc):
            sig = redraw_sensors(log.signals, cfg["sensors"], seed_for(seed, i))
            _, _, rep = run_estimators(sig, vp, noise, ec_mc)
            runs.append(rep["series"]["kf_full"])
        nees = np.mean([r["nees"] for r in runs], axis=0)
        dof = runs[0]["nees_dof"]
        lo, hi = chi2_band(dof, 0.95, n_mc)
        ok = dof > 0
        out["anees_in_band"] = float(np.mean((nees[ok] >= lo[ok]) & (nees[ok] <= hi[ok])))
    return out


def meets_floors(scores: Mapping[str, float]) -> dict[str, bool]:
    """Per floor of :data:`FLOORS`: whether ``scores`` meets it (absent scores: False)."""
    out = {}
    for k, f in FLOORS.items():
        v = scores.get(k)
        out[k] = v is not None and (v >= f if k == "anees_in_band" else v <= f)
    return out
