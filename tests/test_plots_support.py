"""Synthetic stage artifacts for the figure, table, report and notebook tests.

The fusion, identification and noise stages write these artifacts in the workflow;
their layouts are the contracts of docs/contracts.md ("Stage artifacts") and of
carfuse.plots.diagnostics / carfuse.plots.tables. Building them here, from known
errors, lets the tests check the figures and tables against numbers they can
predict. The tests at the bottom check that the builders obey the contracts.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from carfuse.artifacts import provenance, read_json_artifact, write_json_artifact
from carfuse.metrics import read_metrics, validate_metrics, write_metrics
from carfuse.plots.diagnostics import observability_sections
from carfuse.plots.estimates import check_estimates
from carfuse.plots.style import ESTIMATORS

__all__ = [
    "T_SAMPLE",
    "OFFSETS",
    "make_estimates",
    "make_observability",
    "make_mc_envelopes",
    "make_nees",
    "make_metrics",
    "write_fusion_artifacts",
    "write_id_artifacts",
]

T_SAMPLE = 0.048  # s, the paper's sample time

#: Constant error (dx [m], dy [m], dtheta [rad]) added to the truth per estimator, so
#: the tests know every estimator's error exactly. Compass: heading only.
OFFSETS = {
    "odometry": (0.05, -0.03, 0.04),
    "accelerometer": (0.10, 0.15, 0.0),
    "compass": (np.nan, np.nan, -0.02),
    "kf_full": (0.02, -0.02, 0.006),
    "kf_observable": (0.01, 0.02, 0.003),
    "rts": (0.005, -0.01, 0.002),
    "ukf": (-0.015, 0.012, -0.004),
}


def make_estimates(duration_s: float = 4.0, variances: bool = True) -> pd.DataFrame:
    """Long-format estimates: truth on a curved path, each estimator = truth + OFFSETS."""
    t = np.arange(0.0, duration_s + 1e-9, T_SAMPLE)
    theta = 0.8 * np.sin(0.5 * t)
    v = 1.0 + 0.2 * t
    x = np.cumsum(v * np.cos(theta)) * T_SAMPLE
    y = np.cumsum(v * np.sin(theta)) * T_SAMPLE
    parts = [pd.DataFrame({"estimator": "truth", "t": t, "x": x, "y": y, "theta": theta})]
    for name, (dx, dy, dth) in OFFSETS.items():
        d = {"estimator": name, "t": t, "x": x + dx, "y": y + dy, "theta": theta + dth}
        if variances and name.startswith(("kf", "rts", "ukf")):
            d |= {
                "var_x": np.full(t.size, 1e-4),
                "var_y": np.full(t.size, 4e-4),
                "var_theta": np.full(t.size, 1e-5),
            }
        parts.append(pd.DataFrame(d))
    df = pd.concat(parts, ignore_index=True)
    for c in ("var_x", "var_y", "var_theta"):
        if c not in df.columns:
            df[c] = np.nan
    return df


def make_observability(along: bool = True, n: int = 11, rank: int = 9) -> dict:
    """An observability payload: rank ``rank`` of ``n`` (along the run or summarised)."""
    sv = np.concatenate([np.logspace(0, -3, rank), np.full(n - rank, 1e-14)])
    readable = ["e(dX_o) + e(dX_a)", "e(dY_o) + e(dY_a)"]
    if along:
        t = np.arange(0.0, 4.0, 0.2)
        sec = {
            "t": t.tolist(),
            "rank": [rank] * t.size,
            "singular_values": np.tile(sv, (t.size, 1)).tolist(),
            "rel_tol": 1e-8,
            "null_space_readable": readable,
        }
    else:
        sec = {
            "rank_min": rank,
            "rank_max": rank,
            "singular_values_median": sv.tolist(),
            "singular_values_min": (0.5 * sv).tolist(),
            "rel_tol": 1e-8,
            "null_space_readable": readable,
        }
    return {"n_states": n, "recursion": sec}


def make_mc_envelopes(duration_s: float = 4.0, lower: bool = False) -> pd.DataFrame:
    """Envelopes of |error| growing like sqrt(t) per estimator."""
    t = np.arange(0.0, duration_s + 1e-9, T_SAMPLE)
    rows = []
    for k, name in enumerate(n for n in ESTIMATORS if n != "truth"):
        s = 0.01 * (k + 1) * np.sqrt(t + 0.1)
        d = {"estimator": name, "t": t}
        for q in ("x", "y", "theta"):
            nan = name == "compass" and q != "theta"
            med = np.full(t.size, np.nan) if nan else s
            d[f"err_{q}_median"] = med
            d[f"err_{q}_p95"] = 2.5 * med
            if lower:
                d[f"err_{q}_p05"] = 0.2 * med
        rows.append(pd.DataFrame(d))
    return pd.concat(rows, ignore_index=True)


def make_nees(duration_s: float = 4.0, seed: int = 7) -> pd.DataFrame:
    """NEES χ²(9) and NIS χ²(3) draws for the three filters (a consistent filter)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration_s + 1e-9, T_SAMPLE)
    rows = []
    for name in ("kf_full", "kf_observable", "ukf"):
        dof = 11 if name == "kf_full" else 9
        rows.append(
            pd.DataFrame(
                {
                    "estimator": name,
                    "t": t,
                    "nees": stats.chi2.rvs(dof, size=t.size, random_state=rng),
                    "nis": stats.chi2.rvs(3, size=t.size, random_state=rng),
                    "dof": dof,
                }
            )
        )
    return pd.concat(rows, ignore_index=True)


def make_metrics() -> dict:
    """Flat metrics for every stage; the fusion errors are those of OFFSETS."""
    m = {
        "simulate.paper.duration_s": 19.968,
        "simulate.paper.sample_time_s": 0.048,
        "simulate.paper.n_samples": 417,
        "motor_id.drive.fit_percent_validation": 97.5,
        "motor_id.drive.coef_max_rel_error": 0.02,
        "motor_id.drive.ci95_covers_truth": True,
        "vehicle_id.param_max_rel_error": 0.05,
        "vehicle_id.condition_number": 1.2e3,
        "noise.tachometer.model": "gauss_markov",
        "noise.tachometer.a": 0.803,
        "noise.tachometer.k2": 0.0239,
        "noise.accel_x.model": "random_walk_plus_white",
        "noise.accel_x.k2": 1.2e-6,
        "noise.accel_y.model": "random_walk_plus_white",
        "noise.accel_y.k2": 1.1e-6,
        "fusion.paper.observability.rank_min": 9,
        "fusion.paper.observability.rank_max": 9,
    }
    for name, (dx, dy, dth) in OFFSETS.items():
        if not np.isnan(dx):
            m[f"fusion.paper.{name}.pos_err_x_max_m"] = abs(dx)
            m[f"fusion.paper.{name}.pos_err_y_max_m"] = abs(dy)
            m[f"fusion.mc.{name}.pos_err_x_max_m_median"] = 1.1 * abs(dx)
            m[f"fusion.mc.{name}.pos_err_x_max_m_p95"] = 2.0 * abs(dx)
        m[f"fusion.paper.{name}.heading_err_max_rad"] = abs(dth)
        m[f"fusion.mc.{name}.heading_err_max_rad_median"] = 1.1 * abs(dth)
    m["fusion.paper.kf_observable.nees_in_bounds_fraction"] = 0.95
    return m


def write_fusion_artifacts(root: Path) -> dict[str, Path]:
    """Write results/fusion/* and results/metrics.json under ``root``; return the paths."""
    fus = root / "fusion"
    fus.mkdir(parents=True, exist_ok=True)
    est = make_estimates()
    paths = {
        "estimates": fus / "estimates.parquet",
        "observability": fus / "observability.json",
        "mc_envelopes": fus / "mc_envelopes.parquet",
        "nees": fus / "nees.parquet",
        "metrics": root / "metrics.json",
    }
    est.to_parquet(paths["estimates"], index=False)
    make_mc_envelopes().to_parquet(paths["mc_envelopes"], index=False)
    make_nees().to_parquet(paths["nees"], index=False)
    prov = provenance("fusion", [], {"synthetic": True})
    write_json_artifact(paths["observability"], "observability", make_observability(), prov)
    # the merged file holds every stage's keys (as the rule `metrics` writes it)
    write_json_artifact(paths["metrics"], "metrics", validate_metrics(make_metrics()), prov)
    return paths


def write_id_artifacts(root: Path) -> dict[str, list[Path]]:
    """Identification and noise artifacts in the three accepted payload layouts."""
    prov = provenance("ident", [], {"synthetic": True})
    out: dict[str, list[Path]] = {"motor_id": [], "vehicle_id": [], "noise": []}
    for motor, scale in (("drive", 1.0), ("steer", 2.0)):
        p = root / "motor_id" / f"{motor}.json"
        data = {  # layout B: coefficients + covariance + truth
            "structure": "second_order",
            "coefficients": {"b1": 1000.0 * scale, "b0": 1.0 * scale, "a1": 1001.0, "a0": 110.0},
            "names": ["b1", "b0", "a1", "a0"],  # rows of the covariance
            "covariance": np.diag([25.0, 0.01, 4.0, 1.0]).tolist(),
            "units": {"b1": "1/H", "b0": "1/(H s)", "a1": "1/s", "a0": "1/s^2"},
            "truth": {"b1": 1000.0 * scale, "b0": 1.0 * scale, "a1": 1000.0, "a0": 111.0},
        }
        write_json_artifact(p, "motor_model", data, prov)
        out["motor_id"].append(p)
    p = root / "vehicle_id" / "params.json"
    write_json_artifact(
        p,
        "vehicle_params",
        {
            "parameters": {  # layout A
                "m": {"value": 5.1, "se": 0.1, "unit": "kg", "truth": 5.0},
                "I_z": {"value": 0.079, "ci95": [0.07, 0.09], "unit": "kg m^2", "truth": 0.08},
            }
        },
        prov,
    )
    out["vehicle_id"].append(p)
    for sensor, a in (("tachometer", 0.803), ("compass", 0.951)):
        p = root / "noise" / f"{sensor}.json"
        write_json_artifact(
            p,
            "noise_model",
            {  # layout C: scalars + se map
                "model": "gauss_markov",
                "a": a,
                "k2": 0.024,
                "n_samples": 37500,
                "se": {"a": 0.003, "k2": 0.0002},
            },
            prov,
        )
        out["noise"].append(p)
    return out


# -- the builders obey the contracts --------------------------------------------------


def test_synthetic_estimates_follow_the_contract():
    df = make_estimates()
    out = check_estimates(df, "synthetic")
    assert list(pd.unique(out["estimator"])) == list(ESTIMATORS)
    assert out.loc[out["estimator"] == "compass", "x"].isna().all()


def test_synthetic_observability_has_a_drawable_section():
    for along in (True, False):
        secs = observability_sections(make_observability(along), "synthetic")
        assert list(secs) == ["recursion"]


def test_synthetic_artifacts_round_trip(tmp_path):
    paths = write_fusion_artifacts(tmp_path)
    m = read_metrics(paths["metrics"])
    assert m["fusion.paper.observability.rank_min"] == 9
    doc = read_json_artifact(paths["observability"], kind="observability")
    assert doc["data"]["n_states"] == 11
    ids = write_id_artifacts(tmp_path)
    assert [p.stem for p in ids["motor_id"]] == ["drive", "steer"]
    # a stage metrics file written the ordinary way is readable the same way
    write_metrics(
        tmp_path / "s.json", {"simulate.paper.n_samples": 417}, provenance("s"), "simulate"
    )
    assert read_metrics(tmp_path / "s.json") == {"simulate.paper.n_samples": 417}
