r"""Monte-Carlo comparison of the estimators over many noise seeds, in shards.

The trajectory (the truth) is simulated once; for each seed only the sensor noise is
redrawn (:func:`carfuse.sim.sensors.apply_sensor_models` on the fixed truth), all
estimators run (:func:`carfuse.fusion.estimators.run_estimators`) and one row of
scalar metrics is kept. Seeds are independent of the sharding: seed ``s`` of a run
with base seed ``b`` always draws its sensor noise from
``SeedSequence(b, spawn_key=(s,))``, so ``run_mc_shard(…, 0, 50)`` and
``run_mc_shard(…, 50, 100)`` merged by :func:`aggregate_mc` equal one shard
``[0, 100)``.

Two paths, one result. The reference runs :func:`redraw_sensors` and
:func:`run_estimators` per seed; the default, run-batched path
(:mod:`carfuse.fusion.mc_batch`, issue 18) reads the truth once per shard, draws the
sensors of many seeds at once, integrates their navigations over a run axis and runs
the same estimator functions on arrays; its rows, NEES/NIS sums and error arrays equal
the reference's to the last bit (``tests/test_fusion_mc_batch.py``). A configuration it
does not cover (:func:`batch_unsupported`: calibration passes, the UKF, …) takes the
reference path.

A shard also returns, per filter, the per-instant sums of the NEES (and NIS) over
its runs, so that the run-averaged NEES can be tested against the χ² band of
``n_runs · dof`` degrees of freedom after merging.

Consistency, one convention (Bar-Shalom, Li & Kirubarajan 2001, §5.4.2). At each
instant k the average NEES over the N runs, :math:`\bar ε_k = N^{-1} \sum_i ε_{i,k}`,
is compared with the two-sided band :math:`[χ^2_{Nn}(α/2), χ^2_{Nn}(1-α/2)]/N`,
where n is the NEES's degrees of freedom: the NEES is *not* divided by n (its
expected value is n), and n is the number of NEES coordinates of
:func:`carfuse.fusion.estimators.run_estimators` that lie in the observable subspace
(the unobservable position sums carry no information the data can test; for the
full filter and the smoother the same coordinates are used, so the three filters are
judged on the same n). The ANIS is the same test with n = the number of measurement
components (3: (46)–(48)). ``fusion.mc.<filter>.anees_dof`` and ``anis_dof`` state n;
``anees_in_bounds_fraction`` is the fraction of instants inside the band and
``anees_time_mean`` the time average of :math:`\bar ε_k` (compare with n).

What the default campaign shows (issue 17, measured on the ``paper`` scenario, 100
runs, ``tach_model: ar1_linear``). The per-instant ANEES of kf_full is 1.1e4 at the
first step after the start, 676, 273 at the next two, 95 at the fifth and 4.0 at the
tenth; afterwards its median is 3.34 against the band [3.46, 4.57] of n = 4 (66 % of
the instants below the band, 2 % above): ``anees_time_mean`` (32) is the start-up,
``anees_in_bounds_fraction`` (0.32) mostly the steady pessimism. Start-up: the run
starts at rest with the pose declared, so δθ_o's standard deviation after one step is
6e-10 rad (its rate r δω₁ sin δ/(a+b) vanishes with δ); the first intervals' transition
takes A at the interval's average while sin δ grows from 0 inside the interval (the
odometry block of :mod:`carfuse.fusion.cdkf` is exact for a frozen A only), an error of
~5e-8 rad, 100 σ. Steady state: the accelerometer's white noise enters δV as a
continuous white acceleration, but the navigation integrates the samples (spline ≈
trapezoid), whose second differences of position have the spectrum r T⁴ cos⁴(ω/2)
against the model's r T⁴ (2 + cos ω)/3: the same at ω = 0, smaller above, so the filter
is pessimistic on δV (one-step residual 0.57 of Q). Diagnostic only (a factor on a
PSD is tuning, not derivation, and is not applied): 0.75 × the PSD gives a steady ANEES
of 4.13 (in band 0.97 of the instants over 30 runs), 0.5 × gives 5.67. Pure
integration error (all sensor noise off) is 0.1–0.25 σ
(:mod:`carfuse.fusion.navigation`).

One distribution. The headline log is drawn by the simulator through the same
:func:`carfuse.sim.sensors.apply_sensor_models` as :func:`redraw_sensors`; redrawn with
the headline's own seed, the bag's truth gives its sensor samples to 4e-15 and every
metric of the headline run identically (tested). A headline quantile outside
[0.05, 0.95] (kf_full's heading, 0.00–0.02 on the default seed) is then a property of
that draw, not of a different set-up: 20 runs on the neighbouring seeds
``seed + 100 + i`` give kf_full's median NEES 17 and heading error 1.5e-3 rad, as the
campaign's seeds (18, 1.9e-3) do, where the headline has 2.6 and 8.0e-4.

Statistics: ``mean``, ``median``, ``p5`` and ``p95`` (5th/95th percentile, linear
interpolation) of every per-seed metric, as ``fusion.mc.<estimator>.<metric>_<stat>``;
:func:`headline_quantiles` places one run (the headline ``paper`` run) in that
distribution.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from carfuse.fusion.errors import FusionInputError
from carfuse.fusion.estimators import FusionConfig, in_band_fraction, run_estimators
from carfuse.fusion.noise_model import NoiseModel
from carfuse.model.vehicle import VehicleParams

__all__ = [
    "MC_TRUTH_SIGNALS",
    "RunOutput",
    "batch_unsupported",
    "error_rows",
    "seed_for",
    "redraw_sensors",
    "run_mc_shard",
    "aggregate_mc",
    "consistency_series",
    "headline_quantiles",
    "mc_envelopes",
    "ErrorArrays",
    "run_errors",
]

#: Truth signals a Monte-Carlo run needs (the sensors are redrawn from them).
MC_TRUTH_SIGNALS = ("truth_accel_x", "truth_accel_y", "truth_omega1", "truth_theta", "truth_delta")
_STATS = ("mean", "median", "p5", "p95")


def seed_for(base_seed: int, index: int) -> int:
    """The sensor-noise seed of Monte-Carlo run ``index`` (a 32-bit integer)."""
    ss = np.random.SeedSequence(int(base_seed), spawn_key=(int(index),))
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def truth_time_base(truth_signals) -> np.ndarray:
    """The shared time base [s] of the truth signals :data:`MC_TRUTH_SIGNALS`, shape (N,),
    N ≥ 2; a clear error when one is missing or on another time base."""
    missing = [k for k in MC_TRUTH_SIGNALS if k not in truth_signals]
    if missing:
        raise FusionInputError(f"redraw_sensors: truth signals {missing} are required")
    t = np.asarray(truth_signals["truth_omega1"]["t"], float)
    for k in MC_TRUTH_SIGNALS:
        if not np.array_equal(np.asarray(truth_signals[k]["t"], float), t):
            raise FusionInputError(f"redraw_sensors: '{k}' is not on the time base of truth_omega1")
    if t.size < 2:
        raise FusionInputError("redraw_sensors: need at least 2 samples")
    return t


def redraw_sensors(
    truth_signals: Mapping[str, pd.DataFrame], sensors_cfg: Mapping, seed: int
) -> dict[str, pd.DataFrame]:
    """A new log on the same truth: the five sensors redrawn with ``seed``.

    Parameters
    ----------
    truth_signals : mapping of DataFrame
        Needs :data:`MC_TRUTH_SIGNALS` on one time base; every ``truth_*`` entry is
        passed through.
    sensors_cfg : mapping
        The config section ``sensors``.
    seed : int

    Returns
    -------
    dict of DataFrame
    """
    from carfuse.sim.sensors import apply_sensor_models

    t = truth_time_base(truth_signals)
    dt = float(np.median(np.diff(t)))
    truth = {
        "accel_x": truth_signals["truth_accel_x"]["value"].to_numpy(float),
        "accel_y": truth_signals["truth_accel_y"]["value"].to_numpy(float),
        "omega1": truth_signals["truth_omega1"]["value"].to_numpy(float),
        "theta": truth_signals["truth_theta"]["value"].to_numpy(float),
        "delta": truth_signals["truth_delta"]["value"].to_numpy(float),
    }
    meas, _ = apply_sensor_models(truth, dt, sensors_cfg, int(seed))
    out = {k: v for k, v in truth_signals.items() if k.startswith("truth_")}
    for k in ("accel_x", "accel_y", "tachometer", "potentiometer", "compass"):
        out[k] = pd.DataFrame({"t": t, "value": meas[k]})
    return out


def run_mc_shard(
    truth_signals: Mapping[str, pd.DataFrame],
    vehicle: VehicleParams,
    noise: NoiseModel,
    cfg: FusionConfig | Mapping | None,
    sensors_cfg: Mapping,
    s0: int,
    s1: int,
    base_seed: int,
    redraw: Callable[[Mapping, Mapping, int], Mapping] | None = None,
    keep_errors: bool = False,
    batched: bool = True,
) -> dict:
    """Run Monte-Carlo seeds ``[s0, s1)``.

    With ``batched`` (and no custom ``redraw``, on a configuration
    :func:`batch_unsupported` accepts) the runs go through the run-batched path of
    :mod:`carfuse.fusion.mc_batch` (shared truth, sensors redrawn for many seeds at
    once, no DataFrame per run); its rows, series and errors equal the per-run path's
    (:func:`redraw_sensors` + :func:`run_estimators` per seed) to the last bit (tested).

    Parameters
    ----------
    truth_signals : mapping of DataFrame
        A simulated log (its ``truth_*`` signals are used).
    vehicle : VehicleParams
    noise : NoiseModel
        The filters' noise model.
    cfg : FusionConfig or mapping
        The observability analysis is switched off per seed (it does not depend on
        the noise draw beyond the linearisation point).
    sensors_cfg : mapping
        The config section ``sensors`` used to redraw the sensors.
    s0, s1 : int
        Seed indices, ``0 <= s0 < s1``.
    base_seed : int
    redraw : callable, optional
        ``redraw(truth_signals, sensors_cfg, seed) -> signals``; default
        :func:`redraw_sensors`.
    keep_errors : bool
        Also return every run's error time series (for the Monte-Carlo envelopes):
        key ``"errors"``, an :class:`ErrorArrays` (runs × estimators × instants × 3,
        float32; not JSON-able, the caller stores it with :meth:`ErrorArrays.save`).
    batched : bool
        False: always the per-run reference path.

    Returns
    -------
    dict
        ``{"s0", "s1", "rows": [per-seed metric dicts with "seed"], "series": {filter:
        {"nees_sum", "nees_dof", "nis_sum", "nis_dof", "n"}}}`` (JSON-able).
    """
    if not (0 <= int(s0) < int(s1)):
        raise FusionInputError(f"run_mc_shard: need 0 <= s0 < s1, got s0={s0}, s1={s1}")
    if not isinstance(cfg, FusionConfig):
        cfg = FusionConfig.from_dict(cfg)
    d = cfg.to_dict()
    d["observability"] = False
    d["estimators"] = tuple(d["estimators"])
    cfg = FusionConfig(**d)
    pf = cfg.metric_prefix + "."
    if batched and redraw is None and batch_unsupported(cfg, noise) is None:
        from carfuse.fusion.mc_batch import batched_runs

        runs = batched_runs(truth_signals, vehicle, noise, cfg, sensors_cfg, s0, s1, base_seed)
    else:
        runs = _single_runs(
            truth_signals, vehicle, noise, cfg, sensors_cfg, s0, s1, base_seed, redraw
        )
    rows: list[dict] = []
    series: dict[str, dict] = {}
    errors = _ShardErrors(int(s1) - int(s0), int(s0)) if keep_errors else None
    for s, run in runs:
        if errors is not None:
            errors.add(s, run)
        row = {"seed": s}
        row.update({k[len(pf) :]: v for k, v in run.metrics.items() if k.startswith(pf)})
        rows.append(row)
        _accumulate_series(series, run.series, run.t)
    for acc in series.values():
        for k in list(acc):
            if isinstance(acc[k], np.ndarray):
                acc[k] = acc[k].tolist()
    out = {"s0": int(s0), "s1": int(s1), "rows": rows, "series": series}
    if errors is not None:
        out["errors"] = errors.arrays()
    return out


class _ShardErrors:
    """The error series of a shard's runs (:func:`error_rows`), written run by run into
    one preallocated float32 array of shape (runs, estimators, N, 3) (no per-run array
    and no stacking copy of the shard's errors)."""

    def __init__(self, n_runs: int, s0: int):
        self.n_runs, self.s0, self.k = n_runs, s0, 0
        self.names: list[str] | None = None
        self.t = np.zeros(0)
        self.values = np.zeros((0, 0, 0, 3), np.float32)

    def add(self, s: int, run: RunOutput) -> None:
        names = list(run.poses) if run.truth is not None else []
        n = len(next(iter(run.poses.values()))[0]) if names else 0
        if self.names is None:
            self.names, self.t = names, run.t
            self.values = np.empty((self.n_runs, len(names), n, 3), np.float32)
        elif names != self.names or n != self.values.shape[2]:
            raise FusionInputError(
                f"run_mc_shard: seed {s} has other estimates than seed {self.s0}"
            )
        if names:
            error_rows(run.poses, run.truth, out=self.values[self.k])
        self.k += 1

    def arrays(self) -> ErrorArrays:
        if self.k == 0:
            return ErrorArrays((), np.zeros(0), np.zeros((0, 0, 0, 3), np.float32))
        return ErrorArrays(tuple(self.names or ()), self.t, self.values[: self.k])


@dataclass
class RunOutput:
    """What a shard keeps of one run.

    Attributes
    ----------
    t : ndarray, shape (N,)
        The navigation grid [s].
    poses : dict of (x, y, theta)
        Per estimate, in :func:`run_estimators`' order: arrays of shape (N,) [m, m, rad]
        (NaN where the estimator has no such output).
    truth : dict of ndarray or None
        ``truth_x, truth_y, truth_theta`` on the grid.
    metrics : dict
        The run's flat metrics (:func:`run_estimators`).
    series : dict
        Per filter: ``nees``, ``nees_dof``, ``nis``, ``nis_dof``, … arrays.
    """

    t: np.ndarray
    poses: dict
    truth: dict | None
    metrics: dict
    series: dict


def batch_unsupported(cfg: FusionConfig, noise: NoiseModel) -> str | None:
    """Why the run-batched shard (:mod:`carfuse.fusion.mc_batch`) cannot run ``cfg``, or
    None: it needs the shared truth (the grid one of the redrawn sensors) and no per-run
    calibration, UKF, observability analysis or truth-started pose."""
    from carfuse.fusion.estimators import _CALIBRATION, _model_for

    model = _model_for({}, noise, cfg)
    if cfg.calibration_passes > 0 and any(n in model.index for n in _CALIBRATION):
        return "calibration passes"
    if "ukf" in cfg.estimators:
        return "the UKF"
    if cfg.initial_state == "truth":
        return "initial_state 'truth'"
    if cfg.observability:
        return "the observability analysis"
    if cfg.still_wheel_rate_rad_s is not None and "dbg" in model.index:
        return "the gyro-bias prior from the run's still parts"
    if cfg.grid_signal not in ("accel_x", "accel_y", "tachometer", "potentiometer", "compass"):
        return f"grid_signal '{cfg.grid_signal}' (not a redrawn sensor on the truth's time base)"
    return None


def _single_runs(truth_signals, vehicle, noise, cfg, sensors_cfg, s0, s1, base_seed, redraw):
    """One :func:`run_estimators` per seed on :func:`redraw_sensors`' log (the reference)."""
    redraw = redraw_sensors if redraw is None else redraw
    for s in range(int(s0), int(s1)):
        sig = redraw(truth_signals, sensors_cfg, seed_for(base_seed, s))
        est, metrics, rep = run_estimators(sig, vehicle, noise, cfg)
        first = est[next(iter(est))]
        truth = None
        if "truth_x" in first:
            truth = {k: first[k].to_numpy(float) for k in ("truth_x", "truth_y", "truth_theta")}
        poses = {
            n: tuple(df[k].to_numpy(float) for k in ("x", "y", "theta"))
            for n, df in est.items()
            if n != "truth"
        }
        yield s, RunOutput(first["t"].to_numpy(float), poses, truth, metrics, rep["series"])


def _accumulate_series(series: dict, run_series: Mapping, t: np.ndarray) -> None:
    """Add one run's NEES/NIS series to the shard's per-instant sums (in place)."""
    for name, ser in run_series.items():
        acc = series.setdefault(name, {"n": 0})
        if "t" not in acc:
            acc["t"] = np.asarray(t, float)
        for key in ("nees", "nis"):
            if key not in ser:
                continue
            v = np.nan_to_num(np.asarray(ser[key], float), nan=0.0)
            dof = np.asarray(ser[f"{key}_dof"], int)
            if f"{key}_sum" not in acc:
                acc[f"{key}_sum"] = np.zeros_like(v)
                acc[f"{key}_dof"] = dof.copy()
            elif not np.array_equal(acc[f"{key}_dof"], dof):
                # dof differ between runs (e.g. a gap): keep the smallest, mark it
                acc[f"{key}_dof"] = np.minimum(acc[f"{key}_dof"], dof)
            if acc[f"{key}_sum"].shape != v.shape:
                raise FusionInputError(f"run_mc_shard: {name}.{key} changes length between runs")
            np.add(acc[f"{key}_sum"], v, out=acc[f"{key}_sum"])  # the same sums, in place
        acc["n"] += 1


#: The error components of :class:`ErrorArrays`, in the order of its last axis.
ERROR_COMPONENTS = ("x", "y", "theta")


@dataclass
class ErrorArrays:
    """Every run's error series of a shard (the Monte-Carlo envelopes' input).

    Attributes
    ----------
    estimators : tuple of str
        Estimator names, in the order of ``values``' axis 1.
    t : ndarray, shape (N,)
        The instants [s] (the navigation grid, shared by the runs).
    values : ndarray of float32, shape (runs, estimators, N, 3), or None
        Estimate minus truth: x [m], y [m], heading [rad] wrapped to (−π, π]
        (NaN where an estimator has no such output); None when the arrays stay in the
        file ``path`` (:meth:`load`: read block by block, no map or file kept open, so a
        merge of thousands of shards holds no file descriptor per shard).
    path : str, optional
        The ``.npy`` file of the values.
    runs : int
        Number of runs (``values.shape[0]``).
    """

    estimators: tuple[str, ...]
    t: np.ndarray
    values: np.ndarray | None
    path: str | None = None
    runs: int = -1

    def __post_init__(self) -> None:
        if self.values is not None:
            self.runs = int(self.values.shape[0])
        elif self.path is None or self.runs < 0:
            raise FusionInputError("ErrorArrays: needs values, or a path and the run count")

    def block(self, j: int, a: int, b: int, c: int | None = None) -> np.ndarray:
        """``values[:, j, a:b, c]`` as float64 (runs × instants), or with ``c`` None every
        component, ``values[:, j, a:b, :]`` (runs × instants × 3: one contiguous slab
        per run); from the file through a fresh map when the values are not in memory
        (the pages read do not stay resident after the block)."""
        key = (slice(None), j, slice(a, b)) + (() if c is None else (c,))
        if self.values is not None:
            return np.asarray(self.values[key], float)
        m = np.load(self.path, mmap_mode="r")
        try:
            return np.array(m[key], dtype=float)
        finally:
            m._mmap.close()

    def index(self) -> dict:
        """The JSON-able index of ``values``: ``{"estimators": [...], "t": [...]}``."""
        return {"estimators": list(self.estimators), "t": np.asarray(self.t, float).tolist()}

    def save(self, path) -> None:
        """``values`` as one ``.npy`` file (read back memory-mapped by :meth:`load`);
        the index (:meth:`index`) is stored by the caller (in the shard's JSON)."""
        import os

        path = os.fspath(path)
        if not path.endswith(".npy"):
            raise FusionInputError(f"ErrorArrays.save: '{path}' must end with .npy")
        np.save(path, np.ascontiguousarray(self.values, np.float32))

    @classmethod
    def load(cls, path, index: Mapping, lazy: bool = True) -> ErrorArrays:
        """A shard's arrays saved by :meth:`save` with their ``index``; ``lazy``: only
        the header is read now (the values block by block later, :meth:`block`)."""
        import os

        path = os.fspath(path)
        try:
            names, t = tuple(index["estimators"]), np.asarray(index["t"], float)
            with open(path, "rb") as f:
                fmt = np.lib.format
                version = fmt.read_magic(f)
                if version not in ((1, 0), (2, 0)):
                    raise ValueError(f".npy format version {version}")
                read = fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0
                shape, _, _ = read(f)
            vals = None if lazy else np.load(path)
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise FusionInputError(f"{path}: not a Monte-Carlo error array ({e})") from e
        if len(shape) != 4 or tuple(shape[1:]) != (len(names), t.size, 3):
            raise FusionInputError(
                f"{path}: error array of shape {shape} does not match its index "
                f"({len(names)} estimators, {t.size} instants, 3 components)"
            )
        return cls(names, t, vals, path, int(shape[0]))


def run_errors(estimates: Mapping[str, pd.DataFrame]) -> tuple[list[str], np.ndarray]:
    """Per-estimator error series of one run (heading error wrapped to (−π, π]).

    Returns
    -------
    names : list of str
        The estimates scored against the truth (``truth_x`` present), in order.
    errors : ndarray of float32, shape (len(names), N, 3)
        x, y, heading errors (:data:`ERROR_COMPONENTS`).
    """
    poses, truth = {}, None
    for name, df in estimates.items():
        if name == "truth" or "truth_x" not in df:
            continue
        poses[name] = tuple(df[k].to_numpy(float) for k in ("x", "y", "theta"))
        if truth is None:
            truth = {k: df[k].to_numpy(float) for k in ("truth_x", "truth_y", "truth_theta")}
    return error_rows(poses, truth)


def error_rows(
    poses: Mapping[str, tuple], truth: Mapping | None, out: np.ndarray | None = None
) -> tuple[list[str], np.ndarray]:
    """:func:`run_errors` of arrays: ``poses`` name → (x, y, theta), ``truth`` with
    ``truth_x, truth_y, truth_theta`` (None: nothing is scored); ``out``, optional, a
    float32 array of shape (len(poses), N, 3) to write into (the float64 differences
    rounded to float32 on assignment, as ``astype`` rounds them)."""
    if truth is None or not poses:
        return [], np.zeros((0, 0, 3), np.float32)
    tru = [truth[k] for k in ("truth_x", "truth_y", "truth_theta")]
    names = list(poses)
    if out is None:
        n = len(next(iter(poses.values()))[0])
        out = np.empty((len(names), n, 3), np.float32)
    for k, (x, y, th) in enumerate(poses.values()):
        out[k, :, 0] = x - tru[0]
        out[k, :, 1] = y - tru[1]
        out[k, :, 2] = np.angle(np.exp(1j * (th - tru[2])))
    return names, out


def _quantile_tags(quantiles) -> list[str]:
    return ["median" if qq == 0.5 else f"p{round(qq * 100)}" for qq in quantiles]


def mc_envelopes(
    errors: Sequence[ErrorArrays], quantiles=(0.5, 0.95), max_block_bytes: int = 256 << 20
) -> pd.DataFrame:
    """Median and 95 % envelopes of the absolute errors over the runs, per estimator and instant.

    Exact quantiles (linear interpolation, as :func:`numpy.quantile`) of ``|error|``
    over every run with a finite value. Streams: the shards' arrays may be
    memory-mapped (:meth:`ErrorArrays.load`); one block of instants of one estimator
    (its three components) over all runs (at most ``max_block_bytes`` in float64) is in
    memory at a time, each shard's slab of it read once, the runs of an instant
    contiguous for the selection.

    Parameters
    ----------
    errors : sequence of ErrorArrays
        The shards' error arrays (same estimators and instants).

    Returns
    -------
    DataFrame
        ``estimator, t, n_runs, err_x_median, err_x_p95, err_y_median, ...``, sorted by
        estimator and t.
    """
    errors = [e for e in errors if e.runs > 0]
    if not errors:
        raise FusionInputError("mc_envelopes: no error series")
    names, t = errors[0].estimators, np.asarray(errors[0].t, float)
    for e in errors[1:]:
        if e.estimators != names or not np.array_equal(np.asarray(e.t, float), t):
            raise FusionInputError("mc_envelopes: shards disagree on the estimators or instants")
    n_runs = sum(e.runs for e in errors)
    tags = _quantile_tags(quantiles)
    n_c = len(ERROR_COMPONENTS)
    step = max(1, int(max_block_bytes // (8 * n_runs * n_c)))
    frames = []
    for j in np.argsort(np.asarray(names, dtype=object), kind="stable"):
        res = np.full((n_c, len(quantiles), t.size), np.nan)
        for a in range(0, t.size, step):
            b = min(a + step, t.size)
            v = _abs_block(errors, j, a, b, n_runs)
            for c in range(n_c):
                res[c][:, a:b] = _row_quantiles(v[c], quantiles)
        row: dict = {"estimator": names[j], "t": t, "n_runs": np.full(t.size, n_runs)}
        for c, q in enumerate(ERROR_COMPONENTS):
            for tag, r in zip(tags, res[c], strict=True):
                row[f"err_{q}_{tag}"] = r
        frames.append(pd.DataFrame(row))
    return pd.concat(frames, ignore_index=True)


def _abs_block(errors: Sequence[ErrorArrays], j: int, a: int, b: int, n_runs: int) -> np.ndarray:
    """``|error|`` of estimator ``j`` at instants ``[a, b)`` over every shard's runs, as
    one C-contiguous float64 array of shape (components, b − a, runs): each instant's
    runs side by side for the selection, each shard's slab read once."""
    v = np.empty((len(ERROR_COMPONENTS), b - a, n_runs))
    r0 = 0
    for e in errors:
        v[:, :, r0 : r0 + e.runs] = e.block(j, a, b).transpose(2, 1, 0)
        r0 += e.runs
    return np.abs(v, out=v)


def _row_quantiles(v: np.ndarray, quantiles) -> np.ndarray:
    """Quantiles of each row of ``v`` (instants × runs) over its finite values, NaN for
    a row without any; shape (len(quantiles), rows). The same numbers as
    :func:`numpy.quantile` of each row's finite values (linear interpolation between
    the same order statistics, whatever the layout)."""
    fin = np.isfinite(v)
    out = np.full((len(quantiles), v.shape[0]), np.nan)
    full = fin.all(axis=1)
    if full.all():
        out[:] = np.quantile(v, quantiles, axis=1)
        return out
    if full.any():
        out[:, full] = np.quantile(v[full], quantiles, axis=1)
    for i in np.flatnonzero(~full & fin.any(axis=1)):
        out[:, i] = np.quantile(v[i, fin[i]], quantiles)
    return out


def _merge_series(shards: Sequence[Mapping]) -> dict[str, dict]:
    """Per filter: NEES/NIS sums over every run of every shard, the smallest dof, ``n``."""
    merged: dict[str, dict] = {}
    for sh in shards:
        for name, acc in sh["series"].items():
            m = merged.setdefault(name, {"n": 0})
            m["n"] += acc["n"]
            if "t" in acc and "t" not in m:
                m["t"] = np.asarray(acc["t"], float)
            for key in ("nees", "nis"):
                if f"{key}_sum" not in acc:
                    continue
                s = np.asarray(acc[f"{key}_sum"], float)
                dof = np.asarray(acc[f"{key}_dof"], int)
                if f"{key}_sum" in m:
                    if m[f"{key}_sum"].shape != s.shape:
                        raise FusionInputError(
                            f"aggregate_mc: shards disagree on the length of {name}.{key}"
                        )
                    m[f"{key}_sum"] = m[f"{key}_sum"] + s
                    m[f"{key}_dof"] = np.minimum(m[f"{key}_dof"], dof)
                else:
                    m[f"{key}_sum"], m[f"{key}_dof"] = s, dof
    return merged


def consistency_series(shards: Sequence[Mapping], confidence: float = 0.95) -> pd.DataFrame:
    """Per-instant ANEES and ANIS of every filter with their χ² bands (the NEES figure's data).

    Parameters
    ----------
    shards : sequence of dict
        Outputs of :func:`run_mc_shard`.
    confidence : float
        Two-sided probability of the bands.

    Returns
    -------
    DataFrame
        ``estimator, t, nees, dof, nees_lo, nees_hi, nis, nis_dof, nis_lo, nis_hi,
        n_runs``: ``nees`` is the average NEES over the runs (not divided by ``dof``;
        its expected value is ``dof``), the bands are χ²(n_runs·dof)/n_runs; NaN where
        a filter has no such statistic. The columns of ``plot_nees``'s input.

    Examples
    --------
    >>> sh = {"s0": 0, "s1": 2, "rows": [{"seed": 0}, {"seed": 1}], "series": {"kf_full":
    ...       {"n": 2, "t": [0.0, 0.1], "nees_sum": [8.0, 9.0], "nees_dof": [4, 4],
    ...        "nis_sum": [6.0, 5.0], "nis_dof": [3, 3]}}}
    >>> df = consistency_series([sh])
    >>> df[["t", "nees", "dof", "nis", "n_runs"]].to_numpy().tolist()
    [[0.0, 4.0, 4.0, 3.0, 2.0], [0.1, 4.5, 4.0, 2.5, 2.0]]
    """
    from carfuse.chi2 import chi2_band

    frames = []
    for name, m in sorted(_merge_series(shards).items()):
        n_pts = next((len(m[k]) for k in ("nees_sum", "nis_sum") if k in m), 0)
        if n_pts == 0:
            continue
        t = m.get("t", np.arange(n_pts, dtype=float))
        row: dict = {"estimator": name, "t": np.asarray(t, float)}
        for key, dcol in (("nees", "dof"), ("nis", "nis_dof")):
            if f"{key}_sum" in m:
                avg = np.asarray(m[f"{key}_sum"], float) / m["n"]
                dof = np.asarray(m[f"{key}_dof"], float)
                lo, hi = chi2_band(dof, confidence, m["n"])
            else:
                avg = dof = lo = hi = np.full(n_pts, np.nan)
            row.update({key: avg, dcol: dof, f"{key}_lo": lo, f"{key}_hi": hi})
        row["n_runs"] = int(m["n"])
        frames.append(pd.DataFrame(row))
    if not frames:
        raise FusionInputError("consistency_series: no NEES/NIS series in the shards")
    return pd.concat(frames, ignore_index=True)


def headline_quantiles(
    single: Mapping[str, float],
    table: pd.DataFrame,
    prefix: str = "fusion",
    single_prefix: str | None = None,
) -> dict[str, float]:
    r"""Where one run's error metrics fall in the Monte-Carlo distribution.

    For every trajectory-error metric (``pos_err_*``, ``heading_err_*``) of the
    single-run metrics ``single`` (keys ``<single_prefix>.<estimator>.<metric>``,
    ``single_prefix`` defaulting to ``prefix``; ``fusion.<run>`` for a stage's run) that the
    per-seed ``table`` of :func:`aggregate_mc` also has, the mid-rank empirical CDF
    :math:`(\#\{x_i < v\} + \#\{x_i = v\}/2)/N`: 0.5 is the median run, a
    value outside [0.05, 0.95] lies outside the [p5, p95] interval.

    Returns
    -------
    dict
        ``<prefix>.mc.<estimator>.<metric>_headline_quantile``.

    Examples
    --------
    >>> tab = pd.DataFrame({"seed": [0, 1, 2, 3], "odometry.heading_err_max_rad": [1.0, 2, 3, 4]})
    >>> headline_quantiles({"fusion.odometry.heading_err_max_rad": 2.5}, tab)
    {'fusion.mc.odometry.heading_err_max_rad_headline_quantile': 0.5}
    """
    out: dict[str, float] = {}
    pf = (single_prefix or prefix) + "."
    for key in sorted(single):
        if not key.startswith(pf):
            continue
        col = key[len(pf) :]
        metric = col.split(".")[-1]
        if col not in table or not metric.startswith(("pos_err_", "heading_err_")):
            continue
        v = float(single[key])
        x = table[col].to_numpy(float)
        x = x[np.isfinite(x)]
        if x.size == 0 or not np.isfinite(v):
            continue
        q = (np.sum(x < v) + 0.5 * np.sum(x == v)) / x.size
        out[f"{prefix}.mc.{col}_headline_quantile"] = float(q)
    return out


def shard_table(shard: Mapping) -> pd.DataFrame:
    """A shard's per-seed rows as a DataFrame (``rows`` may already be one: a merge
    converts each shard as it reads it, so only the scalar table is held)."""
    rows = shard["rows"]
    return rows if isinstance(rows, pd.DataFrame) else pd.DataFrame(list(rows))


def aggregate_mc(
    shards: Sequence[Mapping], prefix: str = "fusion", confidence: float = 0.95
) -> tuple[dict[str, float], pd.DataFrame]:
    """Merge shards and compute the Monte-Carlo statistics.

    Parameters
    ----------
    shards : sequence of dict
        Outputs of :func:`run_mc_shard` (any order; seed ranges must not overlap).
    prefix : str
        Metric prefix.
    confidence : float
        Two-sided probability of the χ² bands.

    Returns
    -------
    metrics : dict
        ``<prefix>.mc.n_runs``; ``<prefix>.mc.<estimator>.<metric>_{mean,median,p5,p95}``
        for every per-seed metric; ``<prefix>.mc.<filter>.anees_in_bounds_fraction``
        (run-averaged NEES against the χ² band of n·dof, module docstring), its
        ``anees_dof`` (n) and ``anees_time_mean``, and likewise ``anis``;
        ``<prefix>.mc.checks.rts_rms_not_worse_fraction`` (share of seeds where the
        smoother's RMS errors are all ≤ the filter's) and
        ``<prefix>.mc.checks.rts_mean_rms_not_worse`` (on the means).
    table : DataFrame
        One row per seed, sorted by seed.
    """
    parts = [shard_table(sh) for sh in shards]
    parts = [p for p in parts if len(p)]
    if not parts:
        raise FusionInputError("aggregate_mc: no rows in the shards")
    table = pd.concat(parts, ignore_index=True).sort_values("seed").reset_index(drop=True)
    if table["seed"].duplicated().any():
        dup = sorted(set(table.loc[table["seed"].duplicated(), "seed"]))
        raise FusionInputError(f"aggregate_mc: seeds {dup[:5]} appear in more than one shard")
    out: dict[str, float] = {f"{prefix}.mc.n_runs": int(len(table))}
    for col in table.columns:
        if col == "seed":
            continue
        v = table[col]
        if v.dtype == bool:
            out[f"{prefix}.mc.{col}_fraction"] = float(v.mean())
            continue
        x = v.to_numpy(float)
        x = x[np.isfinite(x)]
        if x.size == 0:
            continue
        out[f"{prefix}.mc.{col}_mean"] = float(np.mean(x))
        out[f"{prefix}.mc.{col}_median"] = float(np.median(x))
        out[f"{prefix}.mc.{col}_p5"] = float(np.percentile(x, 5))
        out[f"{prefix}.mc.{col}_p95"] = float(np.percentile(x, 95))
    merged = _merge_series(shards)
    for name, m in merged.items():
        for key in ("nees", "nis"):
            if f"{key}_sum" not in m:
                continue
            avg = m[f"{key}_sum"] / m["n"]
            dof = m[f"{key}_dof"]
            ok = (dof > 0) & np.isfinite(avg)
            base = f"{prefix}.mc.{name}.a{key}"
            out[f"{base}_in_bounds_fraction"] = in_band_fraction(
                avg, dof, confidence, n_runs=m["n"]
            )
            if ok.any():
                out[f"{base}_dof"] = int(np.bincount(dof[ok]).argmax())  # the n of the band
                out[f"{base}_time_mean"] = float(np.mean(avg[ok]))
    rms = ("pos_err_x_rms_m", "pos_err_y_rms_m", "heading_err_rms_rad")
    if all(f"rts.{k}" in table and f"kf_full.{k}" in table for k in rms):
        ok_means = all(table[f"rts.{k}"].mean() <= table[f"kf_full.{k}"].mean() for k in rms)
        out[f"{prefix}.mc.checks.rts_mean_rms_not_worse"] = bool(ok_means)
    return out, table
