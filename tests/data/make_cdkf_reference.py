"""Freeze :func:`carfuse.fusion.cdkf.run_cdkf`'s outputs as a reference (issue 18).

Written once, on main at 4c92ffa (before the kernel was rewritten for speed), by::

    PYTHONPATH=src .venv/bin/python tests/data/make_cdkf_reference.py

The inputs are stored with the outputs, so the reference does not depend on the
simulation, navigation or noise code: a 250-step, 100 Hz stretch of the benchmark's
kinematic log (``benchmarks/bench_fusion.py``) through the paper's error model, with
seeded outliers and NaN gaps added to its measurements. P_filt and P_pred are kept at
the steps :data:`KEEP`, F at ``KEEP[:-1]`` (size); the ``fq`` case's F_k, Q_k are
recomputed by the test with ``discretize_error_model_sequence`` (not stored: 0.5 MB).
``tests/test_fusion_kernel_speed.py``
runs the current kernel on every case and compares.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import yaml

from carfuse.fusion.cdkf import discretize_error_model_sequence, run_cdkf
from carfuse.fusion.error_model import A_PATTERN
from carfuse.fusion.estimators import FusionConfig, build_error_problem
from carfuse.fusion.navigation import navigate
from carfuse.fusion.noise_model import NoiseModel
from carfuse.fusion.synthetic import KinematicProfile, kinematic_log
from carfuse.model.vehicle import VehicleParams

ROOT = Path(__file__).resolve().parents[2]
OUT = Path(__file__).with_name("cdkf_reference.npz")
N = 250
#: the steps whose P_filt, P_pred and F are kept (x, NIS and counts: every step)
KEEP = np.r_[np.arange(0, N, 25), N - 1]
#: run_cdkf keyword arguments of each case (the inputs' variants are in _inputs)
CASES = {
    "continuous": {},
    "ar1": {"odometry_model": "ar1_linear"},
    "series": {"closed_form": False},
    "frozen_A": {"average": False},
    "gate_gaps_r": {"nis_gate": 0.99, "nis_readmit": 3, "gaps": True, "per_step_r": True},
    "fq": {"fq": True},
    "long_h": {"long_h": True},
}


def _problem():
    cfg = yaml.safe_load((ROOT / "config" / "config.yaml").read_text())
    sens = copy.deepcopy(cfg["sensors"])
    vp = VehicleParams()
    dt = 0.01
    log = kinematic_log(
        vp, KinematicProfile(P_w=20.0, P_d=30.0), 30.0, dt, sens, seed=1, fine_dt=dt / 4
    )
    nav = navigate(log, vp, pose0=(0.0, 0.0, 0.0), vel0=(0.0, 0.0))
    noise = NoiseModel.from_sim_sensors(sens, dt, accel_bias_init_std=0.01)
    return build_error_problem(nav, vp, noise, FusionConfig())


def main() -> None:
    pb = _problem()
    sl = slice(1000, 1000 + N)  # moving, steering
    rng = np.random.default_rng(20261219)
    base = {
        "t": pb.t[sl] - pb.t[sl][0],
        "a_values": pb.a_values[sl],
        "S": pb.S,
        "C": pb.C,
        "r_diag": pb.r_diag,
        "Y": pb.Y[sl],
        "x0": pb.x0,
        "P0": pb.P0,
        "qd_add": pb.qd_add[sl][: N - 1],
    }
    out = {f"in_{k}": np.asarray(v) for k, v in base.items()}
    Y_out = base["Y"].copy()
    idx = rng.choice(N, size=12, replace=False)
    Y_out[idx, rng.integers(0, 3, 12)] += rng.choice([-1.0, 1.0], 12) * 0.5
    Y_out[150:160, 0] += 0.3  # a step: rejections in a row, re-admitted
    Y_out[rng.random((N, 3)) < 0.15] = np.nan
    Y_out[200:215] = np.nan
    r_step = base["r_diag"] * rng.uniform(0.5, 2.0, (N, 3))
    out.update(in_Y_gate=Y_out, in_r_step=r_step)
    for name, kw in CASES.items():
        kw = dict(kw)
        a = dict(base)
        if kw.pop("gaps", False):
            a["Y"] = Y_out  # outliers, a step and NaN gaps
        if kw.pop("per_step_r", False):
            a["r_diag"] = r_step
        if kw.pop("long_h", False):
            a["t"] = base["t"] * 50.0  # h = 0.5 s: β h > 1 for the tachometer → series
        if kw.pop("fq", False):
            kw["fq"] = discretize_error_model_sequence(a["t"], a["a_values"], a["S"], a["qd_add"])
        r = run_cdkf(
            a["t"], a["a_values"], A_PATTERN, a["S"], a["C"], a["r_diag"], a["Y"],
            a["x0"], a["P0"], qd_add=a["qd_add"], **kw,
        )  # fmt: skip
        for f in ("x_filt", "x_pred", "nis", "nis_dof", "rejected", "readmitted"):
            out[f"{name}__{f}"] = np.asarray(getattr(r, f))
        for f in ("P_filt", "P_pred"):
            out[f"{name}__{f}"] = getattr(r, f)[KEEP]
        out[f"{name}__F"] = r.F[KEEP[:-1]]
    np.savez_compressed(OUT, **out)
    print(f"wrote {OUT} ({OUT.stat().st_size / 1e6:.2f} MB)")


if __name__ == "__main__":
    main()
