r"""The run-batched Monte-Carlo shard (issue 18): many seeds on one shared truth.

:func:`carfuse.fusion.montecarlo.run_mc_shard` redraws the sensors of every seed on the
same truth and runs :func:`carfuse.fusion.estimators.run_estimators` on each log; most
of a run's cost was then around the filters (DataFrames built and read per signal and
estimate, the truth re-aligned per run, the χ² quantiles recomputed). Here:

* what does not depend on the draw is computed once per shard: the truth's arrays and
  time base, the truth on the navigation grid, the sensor error models;
* the sensors of a block of runs are drawn at once
  (:func:`carfuse.sim.sensors.redraw_navigation_sensors`, each seed from its own
  streams, the runs stacked on a leading axis);
* each run's navigation, error problem, filters, smoother, NEES/NIS and scores are the
  same functions :func:`run_estimators` calls, on plain arrays (signals as
  ``{"t", "value"}`` mappings of ndarrays, estimates as ``(x, y, θ)`` tuples), with
  the compiled kernels (:func:`carfuse.fusion.cdkf.run_cdkf`, ``rts_smooth``).

Same computation, same order of floating-point operations: the rows, the NEES/NIS sums
and the error arrays equal the per-run path's to the last bit
(``tests/test_fusion_mc_batch.py``, ``tests/test_fusion_mc_speed.py``). Both paths share
what made a run cheaper in issue 18: the NEES by a certified Cholesky solve
(:mod:`carfuse.fusion.nees_kernel`), the relinearisation's converged pass reused as
the final full-filter run, the error problem's parts that do not depend on the
linearisation point built once per run (``_problem_builder``), the filter runs of the
Gauss–Newton passes and the final one written into one set of arrays
(``run_cdkf(out=...)``), the navigation's input splines compiled
(:func:`carfuse.fusion.spline_integral.spline_values`). The shard alone also has the
final full-filter run keep its Q_k, from which the observable filter takes its reduced
F, Q instead of discretising the model once more (``run_estimators`` does not: on a
long log that would hold 1 kB per step).

Where a batched run's time goes: ``benchmarks/bench_mc_shard.py --breakdown``.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping

import numpy as np
import pandas as pd

from carfuse.fusion.errors import FusionInputError
from carfuse.fusion.estimators import (
    FusionConfig,
    _consistency,
    _derive_settings,
    _full_filters,
    _model_for,
    _navigate,
    _nees_exclusions,
    _observable_estimate,
    _truth_on_grid,
    aligned_error_truth,
    nees_coordinates,
    rts_check,
    trajectory_metrics_arrays,
    true_error_states_aligned,
)
from carfuse.fusion.montecarlo import RunOutput, seed_for, truth_time_base
from carfuse.fusion.navigation import (
    NAV_SIGNALS,
    NavSolution,
    dead_reckon_odometry,
    mechanise_accelerometer,
)
from carfuse.fusion.noise_model import NoiseModel
from carfuse.model.vehicle import VehicleParams

__all__ = ["ShardTruth", "batched_runs", "navigate_runs"]

#: Runs whose sensors are drawn and navigated together. The splines then work on
#: (n_sub·N, runs) arrays: 16 runs (~0.4 MB per array on the paper scenario) measured ~30 %
#: faster per run than 64 (arrays beyond the caches), and bound the block's memory.
BLOCK_RUNS = 16
_SENSORS = ("accel_x", "accel_y", "tachometer", "potentiometer", "compass")


class ShardTruth:
    """The truth of a shard, read once: arrays, time base and grid quantities.

    Parameters
    ----------
    truth_signals : mapping of DataFrame
        A simulated log; :data:`carfuse.fusion.montecarlo.MC_TRUTH_SIGNALS` on one time
        base (checked by :func:`carfuse.fusion.montecarlo.truth_time_base`, as
        :func:`carfuse.fusion.montecarlo.redraw_sensors` does).

    Attributes
    ----------
    t : ndarray, shape (N,)
        The truth's (and the redrawn sensors') sample times [s].
    dt : float
        Median sample interval [s].
    nav_truth : dict of ndarray, shape (N,)
        ``accel_x, accel_y, omega1, theta, delta``: what the sensors measure.
    signals : dict
        Every ``truth_*`` signal as ``{"t": ndarray, "value": ndarray}``.
    grid_truth : dict of ndarray or None
        ``truth_x, truth_y, truth_theta`` on the navigation grid (the tachometer's
        samples, i.e. ``t``).
    error_truth : dict of ndarray or None
        The truth of the error states on that grid
        (:func:`carfuse.fusion.estimators.aligned_error_truth`).
    """

    def __init__(self, truth_signals: Mapping[str, pd.DataFrame]):
        t = truth_time_base(truth_signals)
        self.t = t
        self.dt = float(np.median(np.diff(t)))
        self.signals = {
            k: {"t": np.asarray(v["t"], float), "value": np.asarray(v["value"], float)}
            for k, v in truth_signals.items()
            if k.startswith("truth_")
        }
        self.nav_truth = {
            k: self.signals[f"truth_{k}"]["value"]
            for k in ("accel_x", "accel_y", "omega1", "theta", "delta")
        }
        self.grid_truth = _truth_on_grid(self.signals, t)
        self.error_truth = aligned_error_truth(self.signals, t)

    def run_signals(self, meas: Mapping[str, np.ndarray], i: int) -> dict:
        """Run ``i``'s log: the truth signals and row ``i`` of the drawn sensors."""
        sig = dict(self.signals)
        for k in _SENSORS:
            sig[k] = {"t": self.t, "value": meas[k][i]}
        return sig


def batched_runs(
    truth_signals: Mapping[str, pd.DataFrame],
    vehicle: VehicleParams,
    noise: NoiseModel,
    cfg: FusionConfig,
    sensors_cfg: Mapping,
    s0: int,
    s1: int,
    base_seed: int,
) -> Iterator[tuple[int, RunOutput]]:
    """The runs of seeds ``[s0, s1)``, yielded in order as ``(seed index, RunOutput)``.

    ``cfg`` must be one :func:`carfuse.fusion.montecarlo.batch_unsupported` accepts
    (the caller, :func:`carfuse.fusion.montecarlo.run_mc_shard`, checks).
    """
    from carfuse.sim.sensors import redraw_navigation_sensors

    shared = ShardTruth(truth_signals)
    model = _model_for({}, noise, cfg)
    for b0 in range(int(s0), int(s1), BLOCK_RUNS):
        idx = range(b0, min(b0 + BLOCK_RUNS, int(s1)))
        seeds = [seed_for(base_seed, s) for s in idx]
        meas = redraw_navigation_sensors(shared.nav_truth, shared.dt, sensors_cfg, seeds)
        navs = navigate_runs(shared.t, meas, vehicle, cfg) if not model.features else None
        for i, s in enumerate(idx):
            sig = shared.run_signals(meas, i)
            nav = _navigate(sig, vehicle, cfg, model) if navs is None else navs[i]
            yield s, _one_run(sig, nav, shared, vehicle, noise, cfg, model)


def navigate_runs(
    t: np.ndarray, meas: Mapping[str, np.ndarray], vehicle: VehicleParams, cfg: FusionConfig
) -> list[NavSolution] | None:
    """:func:`carfuse.fusion.navigation.navigate` of R runs sampled on one grid, at once.

    The splines of the odometry and of the mechanisation are built over the run axis
    (one banded solve with R right-hand sides, :func:`dead_reckon_odometry` and
    :func:`mechanise_accelerometer` on (N, R) arrays), which gives every run's solution
    to the last bit. Only where ``navigate`` would do exactly this: the spline method,
    no prefilter, a declared start, every sample finite (no gap); otherwise None.

    Parameters
    ----------
    t : ndarray, shape (N,)
        The grid (the sensors' sample times) [s].
    meas : mapping of ndarray, shape (R, N)
        The five navigation sensors of R runs.

    Returns
    -------
    list of NavSolution or None
    """
    accel_method = cfg.nav_method if cfg.accel_method is None else cfg.accel_method
    if cfg.nav_method != "spline" or accel_method != "spline" or cfg.prefilter is not None:
        return None
    if cfg.initial_state != "declared" or t.size < 4:
        return None
    v = {k: np.ascontiguousarray(np.asarray(meas[k], float).T) for k in _SENSORS}  # (N, R)
    if not all(np.isfinite(a).all() for a in v.values()):
        return None
    pose0 = cfg.initial_pose
    vel0 = (0.0, 0.0) if cfg.initial_velocity is None else cfg.initial_velocity
    theta_c = np.unwrap(v["compass"], axis=0)  # align_signals' unwrap of the compass
    theta_c = theta_c - 2 * np.pi * np.round((theta_c[0] - pose0[2]) / (2 * np.pi))
    interp = "linear" if cfg.tach_model == "ar1_linear" else "spline"
    odo = dead_reckon_odometry(
        t, v["tachometer"], v["potentiometer"], vehicle, pose0, "spline", cfg.nav_substeps, interp
    )
    acc = mechanise_accelerometer(
        t, v["accel_x"], v["accel_y"], theta_c, pose0[:2], vel0, "spline", cfg.nav_substeps
    )
    n = t.size
    out = []
    for j in range(theta_c.shape[1]):
        col = [np.ascontiguousarray(a[:, j]) for a in (*odo, *acc)]
        out.append(
            NavSolution(
                t=t,
                omega_m=v["tachometer"][:, j].copy(),
                delta_m=v["potentiometer"][:, j].copy(),
                ax_m=v["accel_x"][:, j].copy(),
                ay_m=v["accel_y"][:, j].copy(),
                theta_c=theta_c[:, j].copy(),
                x_o=col[0],
                y_o=col[1],
                theta_o=col[2],
                x_a=col[3],
                y_a=col[4],
                vx_a=col[5],
                vy_a=col[6],
                gaps={k: np.zeros(n, bool) for k in NAV_SIGNALS},
                meas_gap=np.zeros((n, 3), bool),
                accel_method="spline",
            )
        )
    return out


def _one_run(sig, nav, shared: ShardTruth, vehicle, noise, cfg: FusionConfig, model) -> RunOutput:
    """:func:`run_estimators` of one redrawn log and its navigation ``nav``, on arrays (no
    calibration, UKF or observability analysis: see ``batch_unsupported``)."""
    pf, truth = cfg.metric_prefix, shared.grid_truth
    if not np.array_equal(nav.t, shared.t):
        raise FusionInputError("mc_batch: the navigation grid is not the truth's time base")
    noise, derived = _derive_settings(sig, vehicle, cfg, noise, nav)
    want = set(cfg.estimators)
    poses = _single_sensor_poses(nav, want)
    dx_true = None
    if shared.error_truth is not None:
        dx_true = true_error_states_aligned(nav, shared.error_truth, model)
    excl = _nees_exclusions(cfg, noise, model, dx_true)
    M = nees_coordinates(excl, model)
    dxs: dict[str, np.ndarray] = {}
    obs = "kf_observable" in want  # its reduced model from the full run's F, Q (issue 18)
    problem, kf, series, metrics_cal = _full_filters(
        nav, vehicle, noise, cfg, model, (dx_true, M), {}, None, dxs, {}, _keep_dx, obs
    )
    for name, dx in dxs.items():  # kf_full, rts: X̂ = X_o − δX̂_o (as _error_frame)
        poses[name] = (nav.x_o - dx[:, 0], nav.y_o - dx[:, 1], nav.theta_o - dx[:, 2])
    if obs:
        ores, s, _ = _observable_estimate(problem, None, None, cfg, M, dx_true, kf)
        dx = ores.dx
        poses["kf_observable"] = (nav.x_o - dx[:, 0], nav.y_o - dx[:, 1], nav.theta_o - dx[:, 2])
        series["kf_observable"] = s
    metrics: dict = {}
    if truth is not None:
        for name, (x, y, th) in poses.items():
            est = {"x": x, "y": y, "theta": th}
            metrics.update(trajectory_metrics_arrays(est, truth, name, pf))
        if "rts" in poses and "kf_full" in poses:
            rts_check(metrics, pf)
    metrics.update(metrics_cal)
    metrics.update({f"{pf}.derived.{k}": v for k, v in derived.items()})
    metrics.update(_consistency(series, cfg, pf)[1])
    return RunOutput(nav.t, poses, truth, metrics, series)


def _keep_dx(t, nav, dx, truth) -> np.ndarray:
    """The ``frame`` of ``_full_filters`` that keeps the error-state estimate itself."""
    return dx


def _single_sensor_poses(nav, want: set) -> dict[str, tuple]:
    """The odometry, accelerometer and compass navigations as ``(x, y, θ)`` (as
    :func:`carfuse.fusion.estimators._single_sensor_frames`)."""
    nan = np.full_like(nav.t, np.nan)
    poses: dict[str, tuple] = {}
    if "odometry" in want:
        poses["odometry"] = (nav.x_o, nav.y_o, nav.theta_o)
    if "accelerometer" in want:
        poses["accelerometer"] = (nav.x_a, nav.y_a, nan)
    if "compass" in want:
        poses["compass"] = (nan, nan, nav.theta_c)
    return poses
