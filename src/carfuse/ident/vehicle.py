r"""Identification of the vehicle's dynamic parameters ρ of (9) and the Stribeck shapes.

Model: :mod:`carfuse.model.vehicle` (``τ = Y(δ, δ̇, δ̈, ω₁, ω̇₁) ρ`` (9), with the drive
row (7) and the steering row (8); the Stribeck velocities ``V_s`` and exponents ``α``
enter nonlinearly, the smooth-sign widths ``ε`` are known).

Pipeline (:func:`identify_vehicle`)
-----------------------------------
1. **Alignment.** Each log (the contracts' signal dict) is put on one uniform grid:
   the potentiometer's median interval unless ``settings.dt`` is given, over the span
   common to ``potentiometer``, ``tachometer``, ``drive_current``, ``steer_current``;
   signals on another time base are linearly interpolated; a signal sampled more
   coarsely than the grid, with gaps, non-increasing or non-finite times, or with
   ``t`` and ``value`` of different lengths is refused with a :class:`VehicleIdError`
   naming it.
2. **State reconstruction** (:mod:`carfuse.ident.differentiate`): Savitzky–Golay
   (zero phase) ``δ̂, δ̂̇, δ̂̈`` from the potentiometer (window chosen per log by an
   estimated-MSE rule unless ``delta_window_s`` is set) and ``ω̂₁, ω̂̇₁`` from the
   tachometer. ``δ̂̈`` and ``ω̂̇₁`` serve the unfiltered torque prediction only.
3. **Torques**: ``τ_d = n_d K_{m,d} I_d`` and ``τ_s = n_s K_{m,s} I_s`` from the motor-ID
   models (``gear_ratio``, ``K_m``).
4. **Filtered regressor.** Both sides of each row of (9) are filtered with the same
   zero-phase Gaussian kernel ``f`` (std ``σ_F`` per row). Every inertial column is
   rewritten so that the derivative falls on the kernel, which makes the filtered
   equation exact without pointwise second derivatives of noisy signals:

   .. math::

       f * [m\,r^2(G ω̇_1 + \tfrac12 G' δ̇ ω_1)] = m\,r^2\,[f' * (G ω_1) - f * (\tfrac12 G' δ̇ ω_1)],
       \qquad G = g_1^2 + g_2^2,

   likewise for ``I_z`` (``G → h²``), ``J_d``: ``f' * ω₁``, ``J_s``: ``f'' * δ``,
   ``k_c``: ``f * δ``; the friction, drag and self-aligning columns are ``f`` applied to
   the model's basis functions (:func:`carfuse.model.vehicle.stribeck_basis`) evaluated
   at the reconstructed states. Why: a Savitzky–Golay second derivative of a 100 Hz
   potentiometer smears the steering transients (a 26 ms mode) and biases ``J_s`` by
   percents even without noise; filtering both sides identically removes that bias
   (``tests/test_ident_vehicle.py`` checks the rewritten columns against
   :func:`carfuse.model.vehicle.regressor`).
5. **Input steps.** A voltage step moves the motor current within ``L/R`` (1–2 ms),
   far below the 10 ms sample interval; the sampled convolutions are then only
   first-order accurate (``J_s`` was 6 % off on the noise-free config scenario).
   Rows whose prefilter window contains a step of their own current (a first
   difference above ``step_threshold`` robust stds) are dropped; drive rows near a
   *steering* step (the coupling ``N6 ω₁ δ̇`` follows the steering's fast mode) are
   kept in their own variance classes, by distance to the step.
   **Weighted least squares** per row type (drive rows and steering rows have disjoint
   parameters, different units and noise): the weights are the inverse of a
   variance function of the row's (filtered) speed and class, estimated from the
   residuals in quantile bins and iterated (IRLS). Rows near zero speed, where the
   friction basis is most sensitive to velocity noise, get the weight their scatter
   earns.
6. **Stribeck shapes** by variable projection: for each side, ``(V_s, α)`` minimise
   the weighted residual with ρ solved inside — a bounded grid search followed by
   :func:`scipy.optimize.least_squares` (``trf``) from the best grid point.
   **Bias compensation**: sensor noise in the regressor (the tachometer's error in
   ``f' * ω₁`` above all) attenuates LS estimates (errors in variables; the drive
   inertia by 10–25 % on the config scenario); the noise Gram of the regressor,
   from extra draws of sensor noise at the given levels, is subtracted from the
   normal equations on the directions it does not dominate (bias-compensated LS).
   **Model reduction**: a row type whose Stribeck peak ``Fs − Fk`` is not
   significant (2σ) is refitted with Coulomb + viscous friction (``Fs = Fk``); its
   shape is then reported as not identified.
7. **Uncertainty.** The covariance of ``[ρ, V_{s,d}, α_d, V_{s,s}, α_s]`` is the
   sandwich ``B⁻¹ S B⁻¹`` with the Gauss–Newton Jacobian (shape derivatives by central
   differences) and a Newey–West (Bartlett) ``S``: the filtered residuals are
   autocorrelated, and the classical ``σ² (JᵀWJ)⁻¹`` would understate the errors.
8. **Identifiability.** (a) *Numerical*: singular values of the **column-scaled**
   (unit-norm columns) weighted regressor (13 columns of ρ at the fitted shapes,
   each row type divided by its residual rms); ``condition_number = s_max / s_min``
   of that matrix; the same SVD of the Jacobian of ``[ρ, shapes]`` per row type
   gives the directions with ``s_i < sv_rtol · s_max`` (default ``1e-6``): not
   identified at all. (b) *Collinearity* (Brun et al. 2001): a direction of that
   Jacobian with collinearity index ``1/s_i > collinearity_max`` (default 1000) can
   absorb a 0.1 % change of the fitted torque by an O(1) change of the combination,
   so sampling and model errors far below the noise decide it; parameters carrying
   ``|loading| ≥ 0.3`` of such a direction are not called identified. (c)
   *Excitation against sensor noise*: for each parameter, the part of its column
   that the other columns do not explain is compared with the change of that part
   under another draw of the sensor noise (Monte Carlo at the estimated or given
   noise levels); a ratio below ``excitation_min_ratio`` (default 30) means the
   parameter is largely fitted to noise, and its estimate is attenuated by about
   ``1/ratio`` (errors in variables) — the extreme case is a straight-line log, whose
   potentiometer carries noise only: its columns are not zero, only meaningless.
   (d) *Statistical*: a parameter is identified when its relative standard error is
   at most ``rse_max`` (default ``0.05 / 3``: its 3σ interval within ±5 %) and (b),
   (c) do not exclude it; the eigen-decomposition of the relative covariance
   ``D⁻¹ C D⁻¹`` (``D = diag|θ̂|``; eigenvalue = squared relative standard error of
   the combination) names the poorly and the well determined combinations.
   Numerical rank loss of a member of a required group, or a group whose
   best-excited combination has an excitation ratio below ``excitation_fail_ratio``
   (default 5; groups: the drive inertias, the steering's inertia and restoring
   moments) raises
   :class:`IdentifiabilityError` naming the parameters and the condition number;
   everything else not identified is listed, with its reason, in an
   :class:`IdentifiabilityWarning` and ``identified: false`` in the result.

Known limitation: with the tachometer's Gauss–Markov error (std ≈ 0.26 rad/s,
correlation time 0.24 s) the drive row's equation error is dominated by
``N5 · f' * (tachometer error)``; the drive friction and the split of ``m``, ``I_z``,
``J_d`` are then determined only as combinations (reported as such). An output-error
refinement (fitting the simulated ``ω₁`` to the tachometer) would not differentiate
that error; it is not implemented.

The result is a JSON-ready dict (:func:`identify_vehicle`); :func:`vehicle_params_from_result`
loads it back into :class:`~carfuse.model.vehicle.VehicleParams`;
:func:`validate_resimulation` re-simulates a held-out log through a ``simulate_fn``
callback (the simulator's ``carfuse.sim.resimulate``) and scores ``ω₁`` and ``δ`` by
fit % NRMSE; :func:`vehicle_id_metrics` gives the ``vehicle_id.*`` metrics.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np
from scipy.linalg import eigh
from scipy.optimize import least_squares

from carfuse.errors import CarfuseError
from carfuse.ident.differentiate import (
    filter_same,
    gaussian_kernels,
    savgol_derivatives,
    select_savgol_window,
    white_noise_std,
    window_samples,
)
from carfuse.model.sensor_error import ar1_k2
from carfuse.model.vehicle import (
    RHO_NAMES,
    RHO_UNITS,
    VehicleParams,
    kinematic_factors,
    regressor,
    stribeck_basis,
)

__all__ = [
    "VehicleIdError",
    "IdentifiabilityError",
    "IdentifiabilityWarning",
    "VehicleIdSettings",
    "REQUIRED_SIGNALS",
    "SHAPE_NAMES",
    "SHAPE_UNITS",
    "DRIVE_PARAMS",
    "STEER_PARAMS",
    "align_log",
    "prepare_log",
    "PreparedLog",
    "filtered_rows",
    "identify_vehicle",
    "vehicle_params_from_result",
    "predict_torques",
    "fit_percent",
    "validate_resimulation",
    "vehicle_id_metrics",
]

#: Signals every identification log must carry (docs/contracts.md names).
REQUIRED_SIGNALS: tuple[str, ...] = (
    "potentiometer",
    "tachometer",
    "drive_current",
    "steer_current",
)
#: Motor voltages: optional; with them (and the motors' R, L, K_b) the output-error
#: fit simulates the armature currents (10) instead of taking the sampled ones.
VOLTAGE_SIGNALS: tuple[str, ...] = ("drive_voltage", "steer_voltage")
#: The nonlinear friction-shape parameters, in covariance order after ρ.
SHAPE_NAMES: tuple[str, ...] = ("Vs_d", "alpha_d", "Vs_s", "alpha_s")
SHAPE_UNITS: dict[str, str] = {"Vs_d": "m/s", "alpha_d": "-", "Vs_s": "rad/s", "alpha_s": "-"}
#: ρ entries on the drive row (7) and on the steering row (8).
DRIVE_PARAMS: tuple[str, ...] = RHO_NAMES[:7]
STEER_PARAMS: tuple[str, ...] = RHO_NAMES[7:]
_SIDES = ("drive", "steer")
_SIDE_RHO = {"drive": slice(0, 7), "steer": slice(7, 13)}
_SIDE_SHAPE = {"drive": ("Vs_d", "alpha_d", "eps_d"), "steer": ("Vs_s", "alpha_s", "eps_s")}
_SIDE_FS = {"drive": "Fs_d", "steer": "Fs_s"}
_SIDE_FK = {"drive": "Fk_d", "steer": "Fk_s"}


class VehicleIdError(CarfuseError):
    """Unusable input for vehicle identification (names the log, the signal and the field)."""


class IdentifiabilityError(VehicleIdError):
    """The logs do not excite the parameters enough; names them and the condition number."""

    def __init__(self, message: str, parameters: Sequence[str] = (), condition_number=None):
        super().__init__(message)
        self.parameters = tuple(parameters)
        self.condition_number = condition_number


class IdentifiabilityWarning(UserWarning):
    """Some parameters (or combinations) are poorly determined by the logs."""


@dataclass(frozen=True)
class VehicleIdSettings:
    """Settings of :func:`identify_vehicle` (config section ``vehicle_id``).

    Attributes
    ----------
    dt : float or None
        Common grid interval [s]; ``None``: the potentiometer's median interval.
    sg_polyorder : int
        Savitzky–Golay polynomial degree.
    delta_window_s : float or None
        SG window for the potentiometer (δ, δ̇, δ̈) [s]; ``None``: per log, the
        candidate of ``delta_window_candidates_s`` minimising the estimated mean squared
        error of δ̇ (:func:`carfuse.ident.differentiate.select_savgol_window`).
    delta_window_candidates_s : tuple of float
        Candidate windows [s] for the automatic choice. Short on purpose: longer
        windows smear δ̇ across the steering transients, which biased ``J_s`` by
        1–3 % in the benchmark, more than the noise they remove (the prefilter removes
        most of that noise anyway).
    omega_window_s : float
        SG window for the tachometer (ω₁, ω̇₁) [s].
    prefilter_sigma_drive_s, prefilter_sigma_steer_s : float
        Std of the Gaussian prefilter of the drive / steering rows [s] (≥ 2 dt).
    step_threshold : float or None
        Rows whose prefilter window contains a step of the motor current (a first
        difference above this many robust stds of all first differences) are dropped
        (``None``: keep all). Why: 100 Hz samples cannot resolve the millisecond
        current transient after a voltage step.
    max_interp_ratio : float
        A signal whose median interval exceeds this × the grid interval is refused
        (interpolation would invent the samples the derivatives need).
    max_gap_ratio : float
        A gap longer than this × the signal's median interval is refused.
    variance_bins : int
        Quantile bins of the speed for the residual variance function (IRLS weights).
    irls_iterations : int
        Re-weighting passes after the unweighted fit.
    fit_shape : bool
        Estimate ``(V_s, α)`` per side; ``False`` keeps those of the ``vehicle`` argument.
    shape_bounds : dict
        ``name -> (low, high)`` for ``Vs_d`` [m/s], ``alpha_d``, ``Vs_s`` [rad/s], ``alpha_s``.
    shape_grid : int
        Points per axis of the coarse (V_s, α) grid (V_s log-spaced).
    sv_rtol : float
        Relative singular-value threshold of the numerical rank test.
    rse_max : float
        Largest relative standard error of a parameter called identified.
    required_groups : tuple of tuple of str
        Groups of ρ parameters of one row type that the logs must excite: numerical
        rank loss of a member, or a group excitation ratio (the best-excited
        combination of the group, see ``_excitation``) below ``excitation_fail_ratio``,
        raises. Default: the drive inertias ``(m, I_z, J_d)`` and the steering's inertia
        and restoring moments ``(J_s, k_c, c_sa)``, which set each axis' dynamics. Groups,
        not single parameters: with a realistic tachometer ``m`` and ``J_d`` are not
        separable (each alone sits at the noise level) while their sum is excited; the
        friction terms are reported but never required, because their columns can sit
        at the sensor-noise level in a sound log (the drive's viscous friction did in
        the benchmark).
    noise_std_potentiometer, noise_std_tachometer : float or None
        Sensor white-noise / Gauss–Markov stationary std [rad, rad/s] for the excitation
        test; ``None``: estimated per log as white noise
        (:func:`carfuse.ident.differentiate.white_noise_std`; underestimates a
        correlated tachometer error — pass the noise stage's value).
    noise_corr_time_tachometer_s : float
        Correlation time of the tachometer error [s] (0: white).
    excitation_min_ratio : float
        A parameter whose excitation ratio μ (see ``_excitation``) is below this is not
        called identified. Why 30: sensor noise in the part of a column that the other
        columns do not explain attenuates that parameter's estimate by up to about
        ``1/μ`` (errors in variables), so μ ≥ 30 keeps that bias near or below 3 %, inside
        the 5 % the identified parameters promise. It needs the right
        noise levels: pass the tachometer's (Gauss–Markov) error, which the white-noise
        estimate from the log understates several-fold.
    excitation_fail_ratio : float
        A required group whose excitation ratio (that of its best-excited combination)
        is below this raises. Pure sensor noise gives about 1 (0.9 for the steering
        group of a straight-line log in the tests); sound logs gave 300–700 (drive)
        and above 1e5 (steering) in the benchmark, so 5 separates them safely.
    collinearity_max : float
        Largest collinearity index ``1 / s_i`` (Brun et al. 2001: singular values
        ``s_i`` of the weighted Jacobian of ρ and the shapes with unit-norm columns) of
        a direction whose parameters are still called identified: above it, a 1/γ
        relative change of the fitted torque is absorbed by an O(1) relative change of
        the combination, so model or sampling errors far below the noise decide it.
    excitation_draws : int
        Noise draws of the excitation test.
    excitation_seed : int
        Seed of those draws (deterministic results).
    bias_compensation : bool
        Subtract the sensor-noise Gram from the normal equations (bias-compensated
        LS): removes the errors-in-variables attenuation, chiefly of the drive inertia
        by the tachometer error (10–25 % without it on the config scenario). Needs the
        right noise levels (``noise_std_tachometer`` …).
    bias_compensation_min_ratio : float
        Directions whose excitation ratio is below this are not compensated.
    reduce_unidentified_stribeck : bool
        When a row type's Stribeck peak ``Fs − Fk`` is not distinguishable from zero
        (2σ of the full model), refit that row type with Coulomb + viscous friction
        only (``Fs = Fk``; the shape then plays no part and is reported as such). Why: the
        Stribeck peak is seen only near zero speed, where the velocity noise
        dominates; left free, it traded against ``Fk``, ``Fv``, ``c_d`` (20x and sign
        flips in the benchmark) and wrecked the re-simulation.
    on_unidentifiable : {"raise", "warn"}
        What a failed identifiability test does.
    hac_max_lag_s : float
        Upper bound of the Newey–West lag [s].
    output_error : bool
        (Default off in the library, on in ``config/config.yaml``: measured 24 s CPU
        on the default 60 s, 100 Hz log with the shape multi-start, the drive's second
        fit and the simulated inputs' uncertainty, 6 s before them.) Refine the
        equation-error estimate by output error
        (simulated ``ω₁`` and ``δ`` against the sensors,
        :mod:`carfuse.ident.output_error`); its estimates, intervals and
        identifiability then replace the equation-error ones (which are kept under
        ``least_squares``).
    oe_segment_s : float
        Multiple-shooting segment length of the output-error fit [s]. Why 4 s: long
        against the steering (26 ms) and tachometer-error (0.24 s) time constants, so
        the segment's own initial state costs little information, short against the
        drive's ~30 s drift time with measured torque.
    oe_max_nfev : int
        Cap on the output-error iterations (Jacobian evaluations).
    oe_fit_eps_steer : bool
        Fit the steering's smooth-sign width ``eps_s`` in the output error (the
        ``vehicle`` argument's value is then only the start, bounded within x/÷ 30).
        Why (``bench_ident_family.py --eps-sensitivity``, default robot): with
        ``eps_s, eps_d`` set x3 / x1/3 off the truth, the drive parameters moved by at
        most 0.3 standard errors (``eps_d`` does not matter and stays as given), but
        ``Fs_s`` by +238 % / −12 % and ``Vs_s`` by −80 % / +39 %: the steering friction
        shape trades with ``eps_s``, which therefore has to be estimated.
    oe_input_hold : {"zoh", "linear"}
        The logged voltage between samples in the output-error model
        (:data:`carfuse.ident.output_error.INPUT_HOLDS`): ``zoh`` for a digitally
        commanded motor (held until the next sample, as logged), ``linear`` for a
        voltage that is itself a sampled continuous signal.
    oe_voltage_input_drive, oe_voltage_input_steer : bool
        Drive the output-error simulation of that row type by the motor voltage
        (armature current (10) simulated with the motor-ID model's R, L, K_b) instead of
        the sampled current; needs the logs' ``drive_voltage``/``steer_voltage`` (else
        the sampled current is used). On the drive the simulated current is then a
        second output: through the back-EMF it measures ``ω₁`` with the current
        sensor's white noise. Measured on the default ident log: steering with the
        sampled current as input left a 3.6 mrad model error (``J_s`` +4.6 %; its 26 ms
        mode is not resolved by 100 Hz current samples) against 0.3 mrad with the
        voltage; the drive with the current as a second output took the largest ρ
        error from 103 % (``I_z``, tachometer only) to 3 % (``c_d``), ``Fs_d`` aside.
    """

    dt: float | None = None
    sg_polyorder: int = 3
    delta_window_s: float | None = None
    delta_window_candidates_s: tuple = (0.05, 0.07)
    omega_window_s: float = 0.05
    prefilter_sigma_drive_s: float = 0.05
    prefilter_sigma_steer_s: float = 0.02
    step_threshold: float | None = 10.0
    max_interp_ratio: float = 1.5
    max_gap_ratio: float = 5.0
    variance_bins: int = 10
    irls_iterations: int = 2
    fit_shape: bool = True
    shape_bounds: dict = field(
        default_factory=lambda: {
            "Vs_d": (0.01, 1.0),
            "alpha_d": (0.5, 4.0),
            "Vs_s": (0.02, 2.0),
            "alpha_s": (0.5, 4.0),
        }
    )
    shape_grid: int = 7
    sv_rtol: float = 1e-6
    rse_max: float = 0.05 / 3.0
    required_groups: tuple = (("m", "I_z", "J_d"), ("J_s", "k_c", "c_sa"))
    noise_std_potentiometer: float | None = None
    noise_std_tachometer: float | None = None
    noise_corr_time_tachometer_s: float = 0.0
    excitation_min_ratio: float = 30.0
    excitation_fail_ratio: float = 5.0
    collinearity_max: float = 1000.0
    excitation_draws: int = 3
    bias_compensation: bool = True
    reduce_unidentified_stribeck: bool = True
    bias_compensation_min_ratio: float = 3.0
    excitation_seed: int = 0
    on_unidentifiable: str = "raise"
    hac_max_lag_s: float = 2.0
    output_error: bool = False
    oe_segment_s: float = 4.0
    oe_max_nfev: int = 60
    oe_voltage_input_drive: bool = True
    oe_fit_eps_steer: bool = True
    oe_voltage_input_steer: bool = True
    oe_input_hold: str = "zoh"

    def __post_init__(self) -> None:
        if self.on_unidentifiable not in ("raise", "warn"):
            raise VehicleIdError(
                "vehicle_id.on_unidentifiable must be 'raise' or 'warn', "
                f"got {self.on_unidentifiable!r}"
            )
        for name in SHAPE_NAMES:
            if name not in self.shape_bounds:
                raise VehicleIdError(f"vehicle_id.shape_bounds lacks {name!r}")
            lo, hi = self.shape_bounds[name]
            if not (0 < lo < hi and math.isfinite(hi)):
                raise VehicleIdError(
                    f"vehicle_id.shape_bounds[{name!r}] must be 0 < low < high, got {(lo, hi)!r}"
                )
        for grp in self.required_groups:
            unknown = set(grp) - set(RHO_NAMES)
            if unknown or not (set(grp) <= set(DRIVE_PARAMS) or set(grp) <= set(STEER_PARAMS)):
                raise VehicleIdError(
                    f"vehicle_id.required_groups: {list(grp)} must name ρ parameters of one row "
                    f"type (drive {list(DRIVE_PARAMS)} or steer {list(STEER_PARAMS)})"
                )
        if self.shape_grid < 2 or self.variance_bins < 1 or self.irls_iterations < 0:
            raise VehicleIdError(
                "vehicle_id.shape_grid >= 2, variance_bins >= 1, irls_iterations >= 0"
            )

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None) -> VehicleIdSettings:
        """Build from a config mapping; an unknown key raises naming it."""
        if d is None:
            return cls()
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise VehicleIdError(
                f"unknown vehicle_id setting(s) {unknown}; expected a subset of {sorted(known)}"
            )
        kw = dict(d)
        if "shape_bounds" in kw:
            base = cls().shape_bounds
            base.update({k: tuple(v) for k, v in kw["shape_bounds"].items()})
            kw["shape_bounds"] = base
        if "delta_window_candidates_s" in kw:
            kw["delta_window_candidates_s"] = tuple(kw["delta_window_candidates_s"])
        if "required_groups" in kw:
            kw["required_groups"] = tuple(tuple(g) for g in kw["required_groups"])
        return cls(**kw)

    def to_dict(self) -> dict:
        """JSON-ready form."""
        d = asdict(self)
        d["shape_bounds"] = {k: list(v) for k, v in self.shape_bounds.items()}
        d["required_groups"] = [list(g) for g in self.required_groups]
        d["delta_window_candidates_s"] = list(self.delta_window_candidates_s)
        return d


# --------------------------------------------------------------------------- input handling


def _where(source: str | None) -> str:
    return f"log {source!r}: " if source else ""


def _signal_arrays(log: Mapping, name: str, source: str | None) -> tuple[np.ndarray, np.ndarray]:
    """``(t, value)`` of one signal: a DataFrame with ``t``/``value`` or a mapping of arrays."""
    if name not in log:
        raise VehicleIdError(
            f"{_where(source)}signal {name!r} is missing; vehicle identification needs "
            f"{list(REQUIRED_SIGNALS)}, the log has {sorted(map(str, log))}"
        )
    sig = log[name]
    try:
        t = np.asarray(sig["t"], dtype=float)
        v = np.asarray(sig["value"], dtype=float)
    except (KeyError, TypeError, IndexError, ValueError) as exc:
        raise VehicleIdError(
            f"{_where(source)}signal {name!r} must have numeric columns 't' and 'value' ({exc})"
        ) from None
    if t.ndim != 1 or v.ndim != 1:
        raise VehicleIdError(f"{_where(source)}signal {name!r}: 't' and 'value' must be 1-D")
    if t.size != v.size:
        raise VehicleIdError(
            f"{_where(source)}signal {name!r}: 't' has {t.size} samples but 'value' has {v.size}"
        )
    if t.size < 2:
        raise VehicleIdError(f"{_where(source)}signal {name!r} has {t.size} sample(s)")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
        bad = int(np.count_nonzero(~(np.isfinite(t) & np.isfinite(v))))
        raise VehicleIdError(f"{_where(source)}signal {name!r} has {bad} non-finite sample(s)")
    dts = np.diff(t)
    if np.any(dts <= 0):
        k = int(np.argmax(dts <= 0))
        raise VehicleIdError(
            f"{_where(source)}signal {name!r}: times must increase strictly "
            f"(t[{k}] = {t[k]!r}, t[{k + 1}] = {t[k + 1]!r})"
        )
    return t, v


def align_log(
    log: Mapping,
    names: Sequence[str] = REQUIRED_SIGNALS,
    dt: float | None = None,
    *,
    source: str | None = None,
    max_interp_ratio: float = 1.5,
    max_gap_ratio: float = 5.0,
    min_duration_s: float = 1.0,
) -> tuple[np.ndarray, dict[str, np.ndarray], list[str]]:
    """Put the named signals of one log on a common uniform grid.

    Parameters
    ----------
    log : mapping
        Signal dict (``name -> DataFrame`` with ``t`` [s] and ``value``).
    names : sequence of str
        Signals to align; the first sets the grid when ``dt`` is None.
    dt : float, optional
        Grid interval [s].
    source : str, optional
        Log name for the error messages.

    Returns
    -------
    t : ndarray, shape (N,)
        Grid [s], starting at the latest start of the signals.
    values : dict of str to ndarray, shape (N,)
        Each signal on the grid.
    interpolated : list of str
        Signals whose own samples were not on the grid (linearly interpolated).
    """
    raw = {n: _signal_arrays(log, n, source) for n in names}
    med = {n: float(np.median(np.diff(t))) for n, (t, _) in raw.items()}
    grid_dt = float(dt) if dt is not None else med[names[0]]
    if not (math.isfinite(grid_dt) and grid_dt > 0):
        raise VehicleIdError(f"{_where(source)}grid interval dt must be > 0, got {grid_dt!r}")
    for n, (t, _) in raw.items():
        if med[n] > max_interp_ratio * grid_dt:
            raise VehicleIdError(
                f"{_where(source)}signal {n!r} is sampled every {med[n]:.6g} s, coarser than the "
                f"common grid ({grid_dt:.6g} s) by more than {max_interp_ratio}x: resample it "
                f"upstream or set vehicle_id.dt"
            )
        gaps = np.diff(t)
        if gaps.max() > max_gap_ratio * med[n]:
            k = int(np.argmax(gaps))
            raise VehicleIdError(
                f"{_where(source)}signal {n!r} has a gap of {gaps[k]:.6g} s at t = {t[k]:.6g} s "
                f"(its median interval is {med[n]:.6g} s)"
            )
    start = max(t[0] for t, _ in raw.values())
    stop = min(t[-1] for t, _ in raw.values())
    if stop - start < min_duration_s:
        spans = {n: (float(t[0]), float(t[-1])) for n, (t, _) in raw.items()}
        raise VehicleIdError(
            f"{_where(source)}the signals overlap for {max(stop - start, 0):.6g} s only "
            f"(need {min_duration_s} s); spans: {spans}"
        )
    # anchor the grid on the first signal's own samples, so that it is not interpolated
    t_ref = raw[names[0]][0]
    start = float(t_ref[np.searchsorted(t_ref, start - 1e-9 * grid_dt)])
    n_grid = int(math.floor((stop - start) / grid_dt + 1e-9)) + 1
    grid = start + grid_dt * np.arange(n_grid)
    values: dict[str, np.ndarray] = {}
    interpolated: list[str] = []
    for n, (t, v) in raw.items():
        i0 = int(np.searchsorted(t, start - 1e-9 * grid_dt))
        seg = t[i0 : i0 + n_grid]
        if seg.size == n_grid and np.allclose(seg, grid, rtol=0, atol=1e-6 * grid_dt):
            values[n] = v[i0 : i0 + n_grid].copy()
        else:
            values[n] = np.interp(grid, t, v)
            interpolated.append(n)
    return grid, values, interpolated


def motor_electrics(motors: Mapping, key: str) -> np.ndarray | None:
    """``(R, L, K_b, K_m, n)`` of motor ``key`` for the armature equation (10), or None.

    From a motor-ID model dict (``physical.parameters``, ``K_m``, ``gear_ratio``) or an
    object/mapping with those attributes; None when any is missing or not positive.
    """
    aliases = {"drive": ("drive",), "steer": ("steer", "steering")}[key]
    m = next((motors[a] for a in aliases if a in motors), None)
    if m is None:
        return None

    def get(k):
        if isinstance(m, Mapping):
            phys = ((m.get("physical") or {}).get("parameters") or {}).get(k)
            if isinstance(phys, Mapping):
                return phys.get("value")
            return m.get(k)
        return getattr(m, k, None)

    vals = [get(k) for k in ("R", "L", "K_b", "K_m", "gear_ratio")]
    if any(v is None or not np.isfinite(float(v)) or float(v) <= 0 for v in vals):
        return None
    return np.array([float(v) for v in vals])


def _motor_gain(motors: Mapping, key: str) -> float:
    """``gear_ratio · K_m`` [N m/A] of motor ``key`` (mapping or object with attributes)."""
    aliases = {"drive": ("drive",), "steer": ("steer", "steering")}[key]
    m = next((motors[a] for a in aliases if a in motors), None)
    if m is None:
        raise VehicleIdError(
            f"motors must give the {key!r} motor model ({{'gear_ratio': ..., 'K_m': ...}}); "
            f"got keys {sorted(map(str, motors))}"
        )
    out = []
    for attr in ("gear_ratio", "K_m"):
        val = m.get(attr) if isinstance(m, Mapping) else getattr(m, attr, None)
        if val is None or not np.isfinite(float(val)) or float(val) <= 0:
            raise VehicleIdError(
                f"motors[{key!r}][{attr!r}] must be a positive number, got {val!r}"
            )
        out.append(float(val))
    return out[0] * out[1]


@dataclass
class PreparedLog:
    """One aligned log with reconstructed states and torques (all shape (N,)).

    ``delta_raw``/``omega_raw`` are the sensor samples; ``delta``, ``delta_dot``,
    ``delta_ddot`` [rad, rad/s, rad/s²] and ``omega``, ``omega_dot`` [rad/s, rad/s²]
    the Savitzky–Golay reconstructions; ``tau_d``, ``tau_s`` [N m] the motor torques.
    """

    name: str
    t: np.ndarray
    dt: float
    delta_raw: np.ndarray
    omega_raw: np.ndarray
    delta: np.ndarray
    delta_dot: np.ndarray
    delta_ddot: np.ndarray
    omega: np.ndarray
    omega_dot: np.ndarray
    tau_d: np.ndarray
    tau_s: np.ndarray
    sg_half: int
    interpolated: list
    delta_window: int = 0
    omega_window: int = 0
    noise_std_pot: float = 0.0
    noise_std_tach: float = 0.0
    current_d: np.ndarray | None = None
    current_s: np.ndarray | None = None
    voltage_d: np.ndarray | None = None
    voltage_s: np.ndarray | None = None


def prepare_log(
    log: Mapping, motors: Mapping, settings: VehicleIdSettings | None = None, name: str = "log0"
) -> PreparedLog:
    """Align one log, reconstruct ``δ, δ̇, δ̈, ω₁, ω̇₁`` and convert currents to torques."""
    s = settings or VehicleIdSettings()
    optional = tuple(n for n in VOLTAGE_SIGNALS if n in log)
    t, v, interp = align_log(
        log,
        REQUIRED_SIGNALS + optional,
        s.dt,
        source=name,
        max_interp_ratio=s.max_interp_ratio,
        max_gap_ratio=s.max_gap_ratio,
    )
    dt = float(t[1] - t[0])
    if s.delta_window_s is None:
        wd, _ = select_savgol_window(
            v["potentiometer"], dt, s.sg_polyorder, 1, tuple(s.delta_window_candidates_s)
        )
    else:
        wd = window_samples(s.delta_window_s, dt, s.sg_polyorder)
    ww = window_samples(s.omega_window_s, dt, s.sg_polyorder)
    if t.size < 4 * max(wd, ww):
        raise VehicleIdError(f"{_where(name)}{t.size} samples are too few for the SG windows")
    lg = _reconstruct(
        name,
        t,
        v["potentiometer"],
        v["tachometer"],
        _motor_gain(motors, "drive") * v["drive_current"],
        _motor_gain(motors, "steer") * v["steer_current"],
        wd,
        ww,
        s.sg_polyorder,
        interp,
    )
    lg.current_d, lg.current_s = v["drive_current"], v["steer_current"]
    lg.voltage_d, lg.voltage_s = v.get("drive_voltage"), v.get("steer_voltage")
    lg.noise_std_pot = (
        float(s.noise_std_potentiometer)
        if s.noise_std_potentiometer is not None
        else white_noise_std(lg.delta_raw)
    )
    lg.noise_std_tach = (
        float(s.noise_std_tachometer)
        if s.noise_std_tachometer is not None
        else white_noise_std(lg.omega_raw)
    )
    return lg


def _reconstruct(name, t, pot, tach, tau_d, tau_s, wd, ww, polyorder, interp) -> PreparedLog:
    """Savitzky–Golay state reconstruction on an aligned grid (windows in samples)."""
    dt = float(t[1] - t[0])
    d0, d1, d2 = savgol_derivatives(pot, dt, wd, polyorder, (0, 1, 2))
    w0, w1 = savgol_derivatives(tach, dt, ww, polyorder, (0, 1))
    return PreparedLog(
        name=name,
        t=t,
        dt=dt,
        delta_raw=pot,
        omega_raw=tach,
        delta=d0,
        delta_dot=d1,
        delta_ddot=d2,
        omega=w0,
        omega_dot=w1,
        tau_d=tau_d,
        tau_s=tau_s,
        sg_half=max(wd, ww) // 2,
        interpolated=interp,
        delta_window=wd,
        omega_window=ww,
    )


# --------------------------------------------------------------------------- filtered rows


def _jumps(x: np.ndarray, threshold: float) -> np.ndarray:
    """First differences above ``threshold`` robust stds (1.4826 MAD), shape (N-1,)."""
    d = np.diff(x)
    med = float(np.median(d))
    scale = 1.4826 * float(np.median(np.abs(d - med)))
    scale = max(scale, 1e-12 * max(float(np.max(np.abs(x))), 1e-300))
    return np.abs(d - med) > threshold * scale


def step_positions(x: np.ndarray, threshold: float | None) -> np.ndarray:
    """Indices ``k`` of the steps of a sampled input between samples ``k`` and ``k+1``.

    A step is a first difference above ``threshold`` robust standard deviations of all
    first differences (:func:`_step_distance`); ``None`` gives no steps.
    """
    if threshold is None or x.size < 3:
        return np.zeros(0, dtype=np.int64)
    return np.nonzero(_jumps(np.asarray(x, float), threshold))[0].astype(np.int64)


def _step_distance(tau: np.ndarray, threshold: float) -> tuple[np.ndarray, int]:
    """Distance [samples] of every sample to the nearest step of the sampled torque.

    A step is a first difference larger than ``threshold`` robust standard deviations
    (1.4826 × MAD) of all first differences: the motor current follows a voltage step
    in ``L/R`` (milliseconds), far below the sample interval, so neither the sampled
    current nor the states resolve it and the sampled convolutions of the filtered
    equation are only first-order accurate across it.

    Returns
    -------
    distance : ndarray of float, shape (N,)
        ``inf`` where the log has no step.
    n_steps : int
        Number of steps (runs of consecutive large differences count once).
    """
    jump = _jumps(tau, threshold)
    n_steps = int(np.count_nonzero(jump & ~np.concatenate([[False], jump[:-1]])))
    pos = np.nonzero(jump)[0] + 0.5  # a step lies between samples k and k + 1
    if pos.size == 0:
        return np.full(tau.size, np.inf), 0
    k = np.arange(tau.size)
    i = (
        np.clip(np.searchsorted(pos, k), 1, pos.size - 1)
        if pos.size > 1
        else np.zeros(tau.size, int)
    )
    dist = np.abs(k - pos[i])
    if pos.size > 1:
        dist = np.minimum(dist, np.abs(k - pos[i - 1]))
    return dist, n_steps


class _SideRows:
    """Filtered regression rows of one side (drive or steer) for all logs.

    Holds the columns that do not depend on the friction shape; :meth:`matrix` adds
    the three filtered friction columns for a given ``(V_s, α)``.
    """

    def __init__(
        self,
        side: str,
        logs: list[PreparedLog],
        p: VehicleParams,
        sigma: float,
        step_threshold: float | None = None,
    ):
        self.side = side
        self.p = p
        self.fixed: list[np.ndarray] = []
        self.target: list[np.ndarray] = []
        self.covariate: list[np.ndarray] = []
        self.vel: list[np.ndarray] = []
        self.kernels: list[np.ndarray] = []
        self.valid: list[np.ndarray] = []
        self.group: list[np.ndarray] = []
        self.classes: list[np.ndarray] = []
        self.n_steps = 0
        self.reduced = False  # Coulomb + viscous only (Fs = Fk), see identify_vehicle
        self.step_threshold = step_threshold  # None: rows across the steps kept
        self.steps_kept = False  # rows across the input steps kept (_side_rows)
        self.weights: np.ndarray | None = None
        next_group = 0
        for lg in logs:
            half, k0, k1, k2 = gaussian_kernels(sigma, lg.dt)
            cut = half + lg.sg_half + 1
            if lg.t.size <= 2 * cut + 10:
                raise VehicleIdError(
                    f"{_where(lg.name)}{lg.t.size} samples are too few for a prefilter of "
                    f"sigma {sigma} s"
                )
            raw_tau = lg.tau_d if side == "drive" else lg.tau_s
            valid, row_class, n_steps = _valid_rows(lg, raw_tau, side, cut, step_threshold)
            self.n_steps += n_steps
            cols, vel = _fixed_columns(lg, side, p, k0, k1, k2)
            tau = filter_same(raw_tau, k0)
            self.fixed.append(np.column_stack(cols)[valid])
            self.target.append(tau[valid])
            self.covariate.append(filter_same(np.abs(vel), k0)[valid])
            self.classes.append(row_class[valid])
            self.vel.append(vel)
            self.kernels.append(k0)
            self.valid.append(valid)
            # contiguous runs of valid rows are the groups of the HAC covariance
            idx = np.nonzero(valid)[0]
            seg = np.concatenate([[0], np.cumsum(np.diff(idx) > 1)]) if idx.size else idx
            self.group.append(next_group + seg)
            next_group += int(seg[-1]) + 1 if idx.size else 0
        if sum(v.sum() for v in self.valid) < 50:
            raise IdentifiabilityError(
                f"only {sum(int(v.sum()) for v in self.valid)} {side} rows are left after removing "
                "the log ends and the input steps; the logs are too short or the steps too dense",
                DRIVE_PARAMS if side == "drive" else STEER_PARAMS,
            )
        self.A0 = np.vstack(self.fixed)
        self.b = np.concatenate(self.target)
        self.cov = np.concatenate(self.covariate)
        self.cls = np.concatenate(self.classes)
        self.groups = np.concatenate(self.group)
        self.eps = getattr(p, _SIDE_SHAPE[side][2])

    def friction_columns(self, Vs: float, alpha: float) -> np.ndarray:
        out = []
        for vel, k0, sl in zip(self.vel, self.kernels, self.valid, strict=True):
            basis = stribeck_basis(vel, Vs, alpha, self.eps)  # F_k, F_s, F_v columns
            if self.reduced:  # Fs = Fk: one Coulomb column sgn_ε(v), the Fs column zero
                basis = (basis[0] + basis[1], np.zeros_like(basis[1]), basis[2])
            out.append(np.column_stack([filter_same(b, k0)[sl] for b in basis]))  # sl: mask
        return np.vstack(out)

    def matrix(self, Vs: float, alpha: float) -> np.ndarray:
        return np.hstack([self.A0, self.friction_columns(Vs, alpha)])


def _valid_rows(lg: PreparedLog, raw_tau, side: str, cut: int, step_threshold):
    """Rows of one log kept for a side, their variance class, and the input steps found.

    Parameters
    ----------
    lg : PreparedLog
    raw_tau : ndarray, shape (N,)
        The side's input (drive or steering torque command).
    side : {"drive", "steer"}
    cut : int
        Samples dropped at each end (prefilter plus differentiator half-widths), and
        around each input step.
    step_threshold : float or None
        Input jump that counts as a step; None: no step handling.

    Returns
    -------
    valid : ndarray of bool, shape (N,)
    row_class : ndarray of int, shape (N,)
        0, or for drive rows near a steering step the distance class (1 to 4).
    n_steps : int
    """
    valid = np.zeros(lg.t.size, dtype=bool)
    valid[cut : lg.t.size - cut] = True
    row_class = np.zeros(lg.t.size, dtype=int)
    n_steps = 0
    if step_threshold is not None:
        dist, n_steps = _step_distance(raw_tau, step_threshold)
        valid &= dist > cut
        if side == "drive":
            # the drive row's coupling term N6 ω₁ δ̇ sees the steering steps too:
            # δ̇ then moves on the steering's fast mode (tens of ms, a few
            # samples), which the sampled convolutions resolve only roughly. Those
            # rows are kept, in variance classes by distance to the step, so the
            # IRLS weights give them what their scatter earns.
            dist_s, _ = _step_distance(lg.tau_s, step_threshold)
            quarter = max(cut / 4.0, 1.0)
            row_class = np.where(dist_s <= cut, np.ceil(dist_s / quarter), 0).astype(int)
    return valid, row_class, n_steps


def _fixed_columns(lg: PreparedLog, side: str, p: VehicleParams, k0, k1, k2):
    """The filtered regressor columns of (9) that do not depend on the friction shape.

    Parameters
    ----------
    lg : PreparedLog
    side : {"drive", "steer"}
    p : VehicleParams
        Geometry (wheel radius, kinematic factors).
    k0, k1, k2 : ndarray
        Gaussian prefilter kernel and its first and second derivatives.

    Returns
    -------
    cols : list of ndarray, shape (N,)
        Drive: m, I_z, J_d, c_d; steer: J_s, c_sa, k_c.
    vel : ndarray, shape (N,)
        The friction's argument: V = r ω₁ (drive) or δ̇ (steer).
    """
    w, d, dd = lg.omega, lg.delta, lg.delta_dot
    if side == "drive":
        r2 = p.r**2
        g1, g2, h, dg1, dg2, dh = kinematic_factors(p, d)
        G = g1**2 + g2**2
        Gh = g1 * dg1 + g2 * dg2  # ½ G'
        # (7) inertial columns, derivative moved onto the kernel (module docstring)
        cols = [
            r2 * (filter_same(G * w, k1) - filter_same(Gh * w * dd, k0)),  # m
            r2 * (filter_same(h**2 * w, k1) - filter_same(h * dh * w * dd, k0)),  # I_z
            filter_same(w, k1),  # J_d
            filter_same(w * np.abs(w), k0),  # c_d = N7
        ]
        return cols, p.r * w  # V = r ω₁, the drive friction's argument
    cols = [
        filter_same(lg.delta_raw, k2),  # J_s = N1 (f'' * δ)
        filter_same(np.sin(d) * np.cos(d) * w * np.abs(w), k0),  # c_sa (N4)
        filter_same(lg.delta_raw, k0),  # k_c
    ]
    return cols, dd  # δ̇, the steering friction's argument


def filtered_rows(
    logs: PreparedLog | Sequence[PreparedLog],
    vehicle: VehicleParams,
    side: str,
    sigma_s: float,
    step_threshold: float | None = None,
) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """The Gaussian-prefiltered regression rows of one row type of (9).

    Parameters
    ----------
    logs : PreparedLog or sequence of them
        From :func:`prepare_log`.
    vehicle : VehicleParams
        Geometry and friction shapes (``Vs``, ``alpha``, ``eps``) used for the columns.
    side : {"drive", "steer"}
        Row (7) or row (8).
    sigma_s : float
        Prefilter std [s].
    step_threshold : float, optional
        Drop rows near current steps (see :class:`VehicleIdSettings`).

    Returns
    -------
    A : ndarray, shape (M, 7) or (M, 6)
        Filtered columns of the side's parameters (:data:`DRIVE_PARAMS` /
        :data:`STEER_PARAMS`).
    b : ndarray, shape (M,)
        Filtered torque [N m].
    masks : list of ndarray of bool
        Per log, which samples the rows are.
    """
    if side not in _SIDES:
        raise VehicleIdError(f"side must be 'drive' or 'steer', got {side!r}")
    lst = [logs] if isinstance(logs, PreparedLog) else list(logs)
    rows = _SideRows(side, lst, vehicle, sigma_s, step_threshold)
    names = _SIDE_SHAPE[side][:2]
    return rows.matrix(getattr(vehicle, names[0]), getattr(vehicle, names[1])), rows.b, rows.valid


def _wls(A: np.ndarray, b: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted LS with column equilibration; returns (x, residual b − A x).

    Unconstrained on purpose: bounding ρ ≥ 0 moved the *identified* combinations
    (the drive's total inertia by 10–25 % in the benchmark) to make room for
    unidentified friction terms held at zero; a negative estimate of a parameter the
    logs do not identify is reported as such instead.
    """
    sw = np.sqrt(w)
    Aw = A * sw[:, None]
    norms = np.linalg.norm(Aw, axis=0)
    norms[norms == 0] = 1.0
    x, *_ = np.linalg.lstsq(Aw / norms, b * sw, rcond=None)
    x = x / norms
    return x, b - A @ x


def _variance_function(cov: np.ndarray, res: np.ndarray, bins: int, cls: np.ndarray) -> np.ndarray:
    """Residual variance per row: mean squared residual in quantile bins of the covariate.

    Bins are formed separately within each class of rows (``cls``: 0 away from the
    other row type's input steps, 1–4 by distance to one); each bin's variance is
    floored at 1e-6 of the overall mean square so that no row gets an unbounded weight.
    """
    out = np.empty(res.size)
    overall = float(np.mean(res**2))
    floor = 1e-6 * overall + 1e-300
    for c in np.unique(cls):
        m = cls == c
        cc, rr = cov[m], res[m]
        nb = max(1, min(bins, rr.size // 20))
        edges = np.quantile(cc, np.linspace(0.0, 1.0, nb + 1))
        idx = np.clip(np.searchsorted(edges, cc, side="right") - 1, 0, nb - 1)
        var = np.array(
            [np.mean(rr[idx == k] ** 2) if np.any(idx == k) else np.nan for k in range(nb)]
        )
        var = np.where(np.isfinite(var), var, float(np.mean(rr**2)))
        out[m] = np.maximum(var, floor)[idx]
    return out


def _shape_search(rows: _SideRows, w: np.ndarray, bounds, n_grid: int) -> tuple[float, float]:
    """Variable projection over (V_s, α): ρ solved inside, bounded grid + least_squares."""
    (vlo, vhi), (alo, ahi) = bounds
    sw = np.sqrt(w)

    def resid(z):
        A = rows.matrix(math.exp(z[0]), z[1])
        _, r = _wls(A, rows.b, w)
        return r * sw

    grid_v = np.linspace(math.log(vlo), math.log(vhi), n_grid)
    grid_a = np.linspace(alo, ahi, n_grid)
    best, z0 = np.inf, None
    for lv in grid_v:
        for al in grid_a:
            c = float(np.sum(resid((lv, al)) ** 2))
            if c < best:
                best, z0 = c, (lv, al)
    sol = least_squares(
        resid,
        np.array(z0),
        bounds=([math.log(vlo), alo], [math.log(vhi), ahi]),
        method="trf",
        x_scale=[0.3, 0.3],
        diff_step=1e-4,
        xtol=1e-10,
        ftol=1e-12,
        gtol=1e-10,
    )
    return float(math.exp(sol.x[0])), float(sol.x[1])


def _hac_meat(
    J: np.ndarray, e: np.ndarray, groups: np.ndarray, max_lag: int
) -> tuple[np.ndarray, int]:
    """Newey–West (Bartlett) long-run covariance of the scores ``J_t e_t``, per group.

    The lag is twice the first lag at which the residual autocorrelation drops below
    0.05, capped by ``max_lag`` (filtered residuals are correlated over about the
    kernel width).
    """
    acf_lag = 1
    for g in np.unique(groups):
        lag = 1  # a group too short for any lag keeps 1
        eg = e[groups == g]
        eg = eg - eg.mean()
        den = float(eg @ eg)
        if den <= 0:
            continue
        for lag in range(1, min(max_lag, eg.size // 4)):
            if float(eg[lag:] @ eg[:-lag]) / den < 0.05:
                break
        acf_lag = max(acf_lag, lag)
    L = int(min(max_lag, 2 * acf_lag))
    S = np.zeros((J.shape[1], J.shape[1]))
    for g in np.unique(groups):
        sc = J[groups == g] * e[groups == g][:, None]
        S += sc.T @ sc
        for lag in range(1, min(L, sc.shape[0] - 1) + 1):
            G = sc[lag:].T @ sc[:-lag]
            S += (1.0 - lag / (L + 1.0)) * (G + G.T)
    return S, L


# --------------------------------------------------------------------------- identification


def _as_log_list(logs) -> list[tuple[str, Mapping]]:
    if isinstance(logs, Mapping):
        return [("log0", logs)]
    if isinstance(logs, Sequence) and not isinstance(logs, (str, bytes)):
        if len(logs) == 0:
            raise VehicleIdError("no identification logs given")
        out = []
        for i, lg in enumerate(logs):
            if not isinstance(lg, Mapping):
                raise VehicleIdError(f"log {i} must be a signal dict, got {type(lg).__name__}")
            out.append((f"log{i}", lg))
        return out
    raise VehicleIdError(f"logs must be a signal dict or a list of them, got {type(logs).__name__}")


def _prefilter_sigmas(s: VehicleIdSettings, dt: float) -> dict[str, float]:
    """Prefilter std per row type [s]: the settings', raised to ``2 dt`` on a slower log.

    Why: the Gaussian kernel needs at least two samples per std
    (:func:`carfuse.ident.differentiate.gaussian_kernels`); the defaults are set for
    100 Hz, and a 10–30 Hz log would otherwise be refused outright.
    """
    return {
        "drive": max(s.prefilter_sigma_drive_s, 2.0 * dt * (1 + 1e-9)),
        "steer": max(s.prefilter_sigma_steer_s, 2.0 * dt * (1 + 1e-9)),
    }


def _fit_side(rows: _SideRows, shape: tuple[float, float], w: np.ndarray):
    A = rows.matrix(*shape)
    x, r = _wls(A, rows.b, w)
    return A, x, r


def identify_vehicle(
    logs,
    motors: Mapping,
    vehicle: VehicleParams,
    settings: VehicleIdSettings | Mapping | None = None,
    traces: list | None = None,
) -> dict:
    """Identify ρ of (9) and the Stribeck shapes from one or several logs.

    Parameters
    ----------
    logs : signal dict or list of signal dicts
        Each with ``potentiometer`` [rad], ``tachometer`` [rad/s], ``drive_current``
        and ``steer_current`` [A] (DataFrames with ``t`` [s] and ``value``).
    motors : mapping
        ``{"drive": {"gear_ratio": n, "K_m": K}, "steer": {...}}`` (motor-ID model
        dicts or :class:`~carfuse.model.motor.MotorParams`); torque = ``n K_m I``.
    vehicle : VehicleParams
        Supplies the known geometry ``r, L, a, b`` and smooth-sign widths ``eps_d,
        eps_s``, and the Stribeck shapes when ``settings.fit_shape`` is False. Its ρ
        values are **not** used.
    settings : VehicleIdSettings or mapping, optional
    traces : list, optional
        With the output-error refinement on, receives per log a dict of the measured
        and simulated ``omega1`` and ``delta`` (``t``, ``omega1_reference``,
        ``omega1_simulated``, ``delta_reference``, ``delta_simulated``,
        ``fit_percent_omega``, ``fit_percent_delta``) for the identification figures.

    Returns
    -------
    dict
        JSON-ready: ``rho`` (name → estimate, std_error, ci95, rel_std_error, unit,
        identified), ``shape`` (same for ``Vs_d, alpha_d, Vs_s, alpha_s``; ``eps_*``
        known), ``parameter_names``, ``covariance``, ``correlation``, ``geometry``,
        ``identifiability`` (condition number and how it is computed, singular values,
        numerical rank, numerically unidentified and collinear directions, excitation
        ratios, poorly and well determined combinations, lists of identified and not
        identified parameters, warnings), ``fit`` (per row type: rows, residual rms,
        R², Newey–West lag, steps excluded), ``noise`` (sensor noise levels used and
        where they came from), ``settings``, ``logs`` (samples, dt, duration,
        interpolated signals, SG windows). Infinite values are ``None``.

    Raises
    ------
    VehicleIdError
        Malformed input (names the log, signal, field).
    IdentifiabilityError
        The logs do not identify the required parameters (``settings.on_unidentifiable
        = "raise"``); names them and the condition number.
    """
    s = (
        settings
        if isinstance(settings, VehicleIdSettings)
        else VehicleIdSettings.from_dict(settings)
    )
    if not isinstance(vehicle, VehicleParams):
        raise VehicleIdError(f"vehicle must be a VehicleParams, got {type(vehicle).__name__}")
    if not isinstance(motors, Mapping):
        raise VehicleIdError(f"motors must be a mapping with 'drive' and 'steer', got {motors!r}")
    prepared = [prepare_log(lg, motors, s, name) for name, lg in _as_log_list(logs)]
    dts = {lg.dt for lg in prepared}
    if max(dts) - min(dts) > 1e-9 * max(dts):
        raise VehicleIdError(
            f"the logs have different sample intervals {sorted(dts)}; "
            "set vehicle_id.dt to align them"
        )
    sig = _prefilter_sigmas(s, prepared[0].dt)
    rows = {side: _side_rows(side, prepared, vehicle, sig[side], s) for side in _SIDES}
    shape = {
        "drive": (vehicle.Vs_d, vehicle.alpha_d),
        "steer": (vehicle.Vs_s, vehicle.alpha_s),
    }
    result = _equation_error(prepared, rows, shape, vehicle, s)
    if s.output_error:
        from carfuse.ident.output_error import refine_result

        refine_result(result, prepared, vehicle, s, motors, traces)
    _enforce(result, s)
    return result


def _side_rows(side, prepared, vehicle, sigma: float, s: VehicleIdSettings) -> _SideRows:
    """The side's equation-error rows; across the input steps when only a start is needed.

    The rows within the filter's support of an input step are dropped (the sampled
    convolutions are only first-order accurate across a step). On a slow log with
    dense steps that can leave too few rows (robot 6 of the seed-1 family,
    bench_ident_family.py: 14 Hz, steering steps held 0.3–2 s, a 12-sample cut either
    side of each step left 12 of 822 rows). With the output-error refinement on, the
    equation error is only its start: the output error restarts a shooting segment at
    every step, so the steps do not bias it, and the rows across the steps (biased, a
    start only) are used. Without it the log is refused as before.
    """
    try:
        return _SideRows(side, prepared, vehicle, sigma, s.step_threshold)
    except IdentifiabilityError:
        if not s.output_error or s.step_threshold is None:
            raise
    warnings.warn(
        IdentifiabilityWarning(
            f"too few {side} rows away from the input steps: the equation-error start uses "
            "the rows across the steps (biased); the output error refines it"
        ),
        stacklevel=3,
    )
    rows = _SideRows(side, prepared, vehicle, sigma, None)
    rows.steps_kept = True
    return rows


def _equation_error(prepared, rows, shape, vehicle, s: VehicleIdSettings) -> dict:
    """Weighted LS with the shape search; the Stribeck peak reduced where not significant."""
    _fit_loop(rows, shape, s)
    if not s.reduce_unidentified_stribeck:
        return _assemble(prepared, rows, shape, vehicle, s, enforce=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        first = _assemble(prepared, rows, shape, vehicle, s, enforce=False)
    reduce = [side for side in _SIDES if not _stribeck_peak_significant(first, side)]
    if not reduce:
        return first
    for side in reduce:
        rows[side].reduced = True
    _fit_loop(rows, shape, s, sides=reduce)
    return _assemble(prepared, rows, shape, vehicle, s, enforce=False)


def _stribeck_peak_significant(result: Mapping, side: str) -> bool:
    """Is the Stribeck peak ``Fs − Fk`` of a row type distinguishable from zero (2σ)?

    Uses the full model's covariance; an infinite or undefined variance counts as
    not significant. A real peak is kept even when its shape is poorly determined
    (reducing a model that has one would bias the identified parameters).
    """
    names = result["parameter_names"]
    i, j = names.index(_SIDE_FS[side]), names.index(_SIDE_FK[side])
    C = result["covariance"]
    vals = (C[i][i], C[j][j], C[i][j])
    if any(v is None for v in vals):
        return False
    var = vals[0] + vals[1] - 2.0 * vals[2]
    d = result["rho"][_SIDE_FS[side]]["estimate"] - result["rho"][_SIDE_FK[side]]["estimate"]
    return bool(var >= 0 and math.isfinite(var) and abs(d) > 2.0 * math.sqrt(var))


def _fit_loop(rows, shape, s: VehicleIdSettings, sides=_SIDES) -> None:
    """IRLS with the variable-projection shape search; sets ``rows[side].weights``."""
    for side in sides:
        rows[side].weights = np.ones(rows[side].b.size)
    for _ in range(s.irls_iterations + 1):
        for side in sides:
            names = _SIDE_SHAPE[side][:2]
            if s.fit_shape and not rows[side].reduced:
                shape[side] = _shape_search(
                    rows[side],
                    rows[side].weights,
                    [s.shape_bounds[n] for n in names],
                    s.shape_grid,
                )
            _, _, r = _fit_side(rows[side], shape[side], rows[side].weights)
            var = _variance_function(rows[side].cov, r, s.variance_bins, rows[side].cls)
            rows[side].weights = 1.0 / var


def _shape_jacobian(rows: _SideRows, shape, x) -> np.ndarray:
    """d(A(θ) x)/d(V_s, α) by central differences (relative step 1e-5)."""
    cols = []
    for i in range(2):
        h = 1e-5 * max(abs(shape[i]), 1e-3)
        up, dn = list(shape), list(shape)
        up[i] += h
        dn[i] -= h
        fu = rows.friction_columns(*up) @ x[-3:]
        fd = rows.friction_columns(*dn) @ x[-3:]
        cols.append((fu - fd) / (2 * h))
    return np.column_stack(cols)


def _gen_eig(M: np.ndarray, N: np.ndarray):
    """Generalised eigenpairs of ``(M, N + δ I)``: ``Wᵀ (N + δI) W = I``, ``Wᵀ M W = Λ``.

    ``δ = 1e-9 · trace(M)/k`` keeps the pencil definite where a column carries no
    sensor noise (the shape columns, or noise-free logs): there λ is huge and the
    compensation vanishes.
    """
    k = M.shape[0]
    delta = 1e-9 * max(float(np.trace(M)) / k, 1e-300)
    lam, W = eigh(M, N + delta * np.eye(k))
    return lam, W


def _hybrid_inverse(M, N, min_ratio, keep=None, vt=None) -> np.ndarray:
    """``(M − N)⁻¹`` on directions with excitation ratio λ ≥ ``min_ratio``, ``M⁻¹`` elsewhere.

    In the eigenbasis of :func:`_gen_eig`, ``M − N = W⁻ᵀ (Λ − I) W⁻¹``, so the
    bias-compensated inverse divides by ``λ − 1``; where λ is small the noise
    dominates and compensating would amplify it, so those directions keep ``1/λ``.
    Numerically null directions of ``M`` (``keep`` False in the SVD ``vt``) are
    projected out first.
    """
    if keep is not None and vt is not None and not np.all(keep):
        P = vt[keep].T  # basis of the numerically supported subspace
        Mr, Nr = P.T @ M @ P, P.T @ N @ P
        return P @ _hybrid_inverse(Mr, Nr, min_ratio) @ P.T if P.shape[1] else M * 0.0
    lam, W = _gen_eig(M, N)
    f = np.where(
        lam >= min_ratio, 1.0 / np.maximum(lam - 1.0, 1e-300), 1.0 / np.maximum(lam, 1e-300)
    )
    f = np.where(lam > 0, f, 0.0)
    return (W * f) @ W.T


def _compensated_ls(A, b, w, N, s: VehicleIdSettings) -> tuple[np.ndarray, dict]:
    """Bias-compensated weighted LS: ``x = (AᵀWA − N)⁻¹ AᵀW b`` on the excited directions.

    Sensor noise in the regressor (the tachometer's error in ``f' * ω₁`` above all)
    attenuates LS estimates by ``1/λ`` along a direction of excitation ratio λ
    (errors in variables); ``N`` is the noise Gram from extra noise draws, so
    subtracting it removes that attenuation to first order (bias-compensated least
    squares, Stoica & Söderström). Directions with ``λ < bias_compensation_min_ratio``
    are left uncompensated (and are not called identified anyway).
    """
    sw = np.sqrt(w)
    Aw = A * sw[:, None]
    d = np.linalg.norm(Aw, axis=0)
    d = np.where(d > 0, d, 1.0)
    As = Aw / d
    M, Ns = As.T @ As, N / np.outer(d, d)
    c = As.T @ (b * sw)
    H = _hybrid_inverse(M, Ns, s.bias_compensation_min_ratio)
    x = (H @ c) / d
    lam, _ = _gen_eig(M, Ns)
    info = {
        "direction_excitation_ratios": sorted(float(v) for v in lam),
        "compensated_directions": int(np.sum(lam >= s.bias_compensation_min_ratio)),
    }
    return x, info


def _at_bound(value: float, bounds) -> bool:
    lo, hi = bounds
    return bool(value <= lo * (1 + 1e-3) or value >= hi * (1 - 1e-3))


def _perturbed_logs(prepared, s: VehicleIdSettings, rng) -> list[PreparedLog]:
    """The logs with one more draw of sensor noise at the estimated (or given) levels."""
    out = []
    for lg in prepared:
        sd_p = lg.noise_std_pot
        sd_w = lg.noise_std_tach
        n = lg.t.size
        pot = lg.delta_raw + sd_p * rng.standard_normal(n)
        tc = s.noise_corr_time_tachometer_s
        if tc > 0:  # first-order Gauss–Markov (AR(1)) with stationary std sd_w
            a = math.exp(-lg.dt / tc)
            e = np.empty(n)
            z = rng.standard_normal(n)
            e[0] = sd_w * z[0]
            # innovation spread: sd_w times that of the unit-variance AR(1)
            q = sd_w * math.sqrt(ar1_k2(a, 1.0))
            for k in range(1, n):
                e[k] = a * e[k - 1] + q * z[k]
        else:
            e = sd_w * rng.standard_normal(n)
        p = _reconstruct(
            lg.name,
            lg.t,
            pot,
            lg.omega_raw + e,
            lg.tau_d,
            lg.tau_s,
            lg.delta_window,
            lg.omega_window,
            s.sg_polyorder,
            lg.interpolated,
        )
        p.noise_std_pot, p.noise_std_tach = sd_p, sd_w
        out.append(p)
    return out


def _noise_draws(prepared, rows, shape, weights, vehicle, s: VehicleIdSettings) -> dict:
    """Change of the weighted regressor under extra draws of sensor noise, per side.

    Returns ``{side: [dA_1, ..., dA_K]}`` with ``K = excitation_draws``; each ``dA`` has
    the shape of the side's regressor. For columns linear in the sensor signals,
    ``E[dAᵀ dA]`` is the noise part of ``AᵀA`` itself (used by the excitation test and
    the bias compensation).
    """
    rng = np.random.default_rng(s.excitation_seed)
    sig = _prefilter_sigmas(s, prepared[0].dt)
    out: dict[str, list[np.ndarray]] = {side: [] for side in _SIDES}
    base = {
        side: rows[side].matrix(*shape[side]) * np.sqrt(weights[side])[:, None] for side in _SIDES
    }
    for _ in range(s.excitation_draws):
        pert = _perturbed_logs(prepared, s, rng)
        for side in _SIDES:
            thr = rows[side].step_threshold  # the rows the fit used
            Ap = _SideRows(side, pert, vehicle, sig[side], thr).matrix(*shape[side])
            out[side].append(Ap * np.sqrt(weights[side])[:, None] - base[side])
    return out


def _excitation(rows, shape, weights, draws, s: VehicleIdSettings):
    """Excitation ratios against sensor noise, per parameter and per required group.

    For a set ``g`` of parameters of one row type, ``U`` is the part of their
    (weighted) columns that the other columns do not explain, and ``V`` the same
    projection of the change of those columns when the logs get another draw of
    sensor noise (potentiometer white, tachometer white or Gauss–Markov, at the levels
    in ``result["noise"]``). The ratio is the largest generalised eigenvalue of
    ``(UᵀU, mean VᵀV)``: for one parameter ``‖u‖² / mean ‖v‖²``. Because the logs
    already carry one such draw, it is ≈ 1 (or less) when the unique part is sensor
    noise only (the parameters are fitted to noise) and ``≫ 1`` when the logs excite
    them; for a group, when the logs excite *some* combination of it (the drive's
    total inertia, say, even if ``m`` and ``J_d`` are not separable).

    Returns
    -------
    per_parameter : dict of str to float
    per_group : dict of str to float
        Keyed ``"m+I_z+J_d"`` etc.
    """
    base = {
        side: rows[side].matrix(*shape[side]) * np.sqrt(weights[side])[:, None] for side in _SIDES
    }
    units: dict[str, list[tuple[str, list[int]]]] = {side: [] for side in _SIDES}
    for side in _SIDES:
        pnames = list(DRIVE_PARAMS if side == "drive" else STEER_PARAMS)
        units[side] += [(n, [j]) for j, n in enumerate(pnames)]
        for grp in s.required_groups:
            if all(n in pnames for n in grp):
                units[side].append(("+".join(grp), [pnames.index(n) for n in grp]))
    proj, noise = {}, {}
    for side in _SIDES:
        A = base[side]
        for key, idx in units[side]:
            others = np.delete(A, idx, axis=1)
            nrm = np.linalg.norm(others, axis=0)
            others = others[:, nrm > 0] / nrm[nrm > 0]  # zero columns span nothing
            q = np.linalg.qr(others)[0] if others.shape[1] else np.zeros((A.shape[0], 0))
            proj[(side, key)] = q
            noise[(side, key)] = np.zeros((len(idx), len(idx)))
    for side in _SIDES:
        for dA in draws[side]:
            for key, idx in units[side]:
                q = proj[(side, key)]
                v = dA[:, idx] - q @ (q.T @ dA[:, idx])
                noise[(side, key)] += (v.T @ v) / len(draws[side])
    per_param: dict[str, float] = {}
    per_group: dict[str, float] = {}
    for side in _SIDES:
        A = base[side]
        for key, idx in units[side]:
            q = proj[(side, key)]
            u = A[:, idx] - q @ (q.T @ A[:, idx])
            S_u, S_n = u.T @ u, noise[(side, key)]
            if len(idx) == 1:
                su, sn = float(S_u[0, 0]), float(S_n[0, 0])
                mu = su / sn if sn > 0 else (math.inf if su > 0 else 0.0)
            else:
                d = np.sqrt(np.maximum(np.diag(S_n), 1e-300))
                Sn = S_n / np.outer(d, d) + 1e-12 * np.eye(len(idx))
                Su = S_u / np.outer(d, d)
                mu = float(np.max(eigh(Su, Sn, eigvals_only=True)))
            (per_param if len(idx) == 1 else per_group)[key] = mu
    return per_param, per_group


def _assemble(
    prepared, rows, shape, vehicle: VehicleParams, s: VehicleIdSettings, enforce: bool = True
) -> dict:
    weights = {side: rows[side].weights for side in _SIDES}
    dt = prepared[0].dt
    max_lag = max(1, int(round(s.hac_max_lag_s / dt)))
    names = list(RHO_NAMES) + (list(SHAPE_NAMES) if s.fit_shape else [])
    n_par = len(names)
    acc = {
        "theta": np.zeros(n_par),
        "cov": np.zeros((n_par, n_par)),
        "fit": {},
        "scaled_blocks": [],
        "singular_dirs": [],
        "collinear": [],
        "at_bound": [],
        "reduced_params": [],
    }
    draws = _noise_draws(prepared, rows, shape, weights, vehicle, s)
    for side in _SIDES:
        _assemble_side(side, rows[side], shape[side], draws[side], s, max_lag, acc)
    theta, at_bound = acc["theta"], acc["at_bound"]
    with np.errstate(invalid="ignore"):
        cov = 0.5 * (acc["cov"] + acc["cov"].T)
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    for n in at_bound:  # a bound-limited estimate has no meaningful standard error
        se[names.index(n)] = np.inf
    excitation, group_excitation = _excitation(rows, shape, weights, draws, s)
    ident = _identifiability(
        acc["scaled_blocks"],
        acc["singular_dirs"],
        acc["collinear"],
        theta,
        cov,
        se,
        names,
        at_bound,
        excitation,
        s,
        acc["reduced_params"],
    )
    ident["group_excitation_ratio"] = {
        k: (float(v) if math.isfinite(v) else None) for k, v in group_excitation.items()
    }
    ident["excitation_fail_ratio"] = s.excitation_fail_ratio
    with np.errstate(divide="ignore", invalid="ignore"):
        corr = cov / np.outer(se, se)
    corr = np.where(np.isfinite(corr), corr, np.nan)
    np.fill_diagonal(corr, 1.0)
    rho_out, shape_out = _parameter_tables(
        theta, se, names, ident, rows, shape, vehicle, s, at_bound
    )
    result = {
        "model": "carfuse.model.vehicle regressor (9), Gaussian-prefiltered equation error",
        "rho": rho_out,
        "shape": shape_out,
        "parameter_names": names,
        "covariance": _nan_to_none(cov),
        "correlation": _nan_to_none(corr),
        "geometry": {k: getattr(vehicle, k) for k in ("r", "L", "a", "b")},
        "identifiability": ident,
        "fit": acc["fit"],
        "noise": _noise_section(prepared, s),
        "settings": s.to_dict(),
        "logs": [
            {
                "name": lg.name,
                "samples": int(lg.t.size),
                "dt": lg.dt,
                "duration_s": float(lg.t[-1] - lg.t[0]),
                "interpolated_signals": list(lg.interpolated),
                "delta_window_samples": int(lg.delta_window),
                "omega_window_samples": int(lg.omega_window),
            }
            for lg in prepared
        ],
    }
    if enforce:
        _enforce(result, s)
    return result


def _assemble_side(side, rows, shape, draws, s, max_lag, acc) -> None:
    """Fit one side (``drive`` or ``steer``) and add it to the accumulators ``acc``.

    Parameters
    ----------
    side : {"drive", "steer"}
    rows : _SideRows
        The side's equation-error rows.
    shape : ndarray, shape (2,)
        The side's Stribeck shape parameters.
    draws : list of ndarray
        Regressor-noise draws of the side (:func:`_noise_draws`).
    s : VehicleIdSettings
    max_lag : int
        HAC lag window [samples].
    acc : dict
        ``theta``, ``cov`` (filled at the side's indices), ``fit`` (the side's entry
        added), ``scaled_blocks``, ``singular_dirs``, ``collinear``, ``at_bound`` and
        ``reduced_params`` (appended to).
    """
    n_rho = len(RHO_NAMES)
    theta, w = acc["theta"], rows.weights
    A, x, r = _fit_side(rows, shape, w)
    N_rho = sum(dA.T @ dA for dA in draws) / max(len(draws), 1)
    compensation = None
    if s.bias_compensation:
        x, compensation = _compensated_ls(A, rows.b, w, N_rho, s)
        r = rows.b - A @ x
    rho_idx = list(range(n_rho))[_SIDE_RHO[side]]
    pnames = list(DRIVE_PARAMS if side == "drive" else STEER_PARAMS)
    theta[rho_idx] = x
    if rows.reduced:
        # Fs = Fk: drop the (zero) Fs column; its estimate and (co)variances are
        # Fk's, filled in below
        j_fs = pnames.index(_SIDE_FS[side])
        A = np.delete(A, j_fs, axis=1)
        x = np.delete(x, j_fs)
        N_rho = np.delete(np.delete(N_rho, j_fs, axis=0), j_fs, axis=1)
        rho_idx = [i for i in rho_idx if RHO_NAMES[i] != _SIDE_FS[side]]
        pnames = [n for n in pnames if n != _SIDE_FS[side]]
        theta[RHO_NAMES.index(_SIDE_FS[side])] = theta[RHO_NAMES.index(_SIDE_FK[side])]
        acc["reduced_params"] += [_SIDE_FS[side], *(_SIDE_SHAPE[side][:2] if s.fit_shape else ())]
    if s.fit_shape and not rows.reduced:
        sh_names = list(_SIDE_SHAPE[side][:2])
        sh_idx = [n_rho + SHAPE_NAMES.index(n) for n in sh_names]
        theta[sh_idx] = shape
        J = np.hstack([A, _shape_jacobian(rows, shape, x)])
        # (the shape Jacobian uses the last three entries of x: F_k, F_s, F_v)
        idx, jnames = rho_idx + sh_idx, pnames + sh_names
        acc["at_bound"] += [
            n for n, v in zip(sh_names, shape, strict=True) if _at_bound(v, s.shape_bounds[n])
        ]
    else:
        J, idx, jnames = A, rho_idx, pnames
        if s.fit_shape:  # reduced side: shapes play no part
            theta[[n_rho + SHAPE_NAMES.index(n) for n in _SIDE_SHAPE[side][:2]]] = shape
    sw = np.sqrt(w)
    ew = r * sw
    C, L = _side_covariance(
        side, J * sw[:, None], ew, A.shape[1], N_rho, rows, jnames, s, max_lag, acc
    )
    _fill_side_covariance(acc["cov"], C, idx, side, rows.reduced, s.fit_shape)
    sigma_w = float(np.sqrt(np.mean(ew**2)))
    acc["scaled_blocks"].append((side, pnames, (A * sw[:, None]) / max(sigma_w, 1e-300)))
    b = rows.b
    acc["fit"][side] = {
        "rows": int(b.size),
        "residual_rms": float(np.sqrt(np.mean(r**2))),
        "r2": float(1.0 - np.sum(r**2) / max(np.sum((b - b.mean()) ** 2), 1e-300)),
        "hac_lag_samples": int(L),
        "steps_excluded": 0 if rows.steps_kept else int(rows.n_steps),
        "bias_compensation": compensation,
    }


def _side_covariance(side, Jw, ew, n_rho_cols, N_rho, rows, jnames, s, max_lag, acc):
    """HAC sandwich covariance of one side's estimate, unidentified directions infinite.

    The sandwich :math:`B^{-1} S B^{-1}` is formed in column-scaled coordinates;
    directions of B below ``sv_rtol²`` (relative) are not identified and get infinite
    variance, not the zero variance a pseudo-inverse would give them. With bias
    compensation, :math:`(J^T W J - N)^{-1}` on the excited directions (noise Gram N
    on the ρ block).

    Parameters
    ----------
    side : str
    Jw : ndarray, shape (n, p)
        Weighted Jacobian (ρ columns first, ``n_rho_cols`` of them).
    ew : ndarray, shape (n,)
        Weighted residuals.
    n_rho_cols : int
    N_rho : ndarray, shape (n_rho_cols, n_rho_cols)
        Noise Gram matrix of the ρ columns.
    rows : _SideRows
    jnames : list of str
        Names of the columns of ``Jw``.
    s : VehicleIdSettings
    max_lag : int
    acc : dict
        ``singular_dirs`` and ``collinear`` are appended to.

    Returns
    -------
    C : ndarray, shape (p, p)
    L : int
        HAC lag used [samples].
    """
    cn = np.linalg.norm(Jw, axis=0)
    cn = np.where(cn > 0, cn, 1.0)
    Js = Jw / cn
    _, sv, vt = np.linalg.svd(Js, full_matrices=False)
    smax = float(sv.max())
    keep = sv >= s.sv_rtol * smax if smax > 0 else np.zeros(sv.size, dtype=bool)
    for k in np.nonzero(~keep)[0]:
        acc["singular_dirs"].append((side, jnames, float(sv[k] / smax) if smax > 0 else 0.0, vt[k]))
    for k in np.nonzero(keep & (sv < 1.0 / s.collinearity_max))[0]:
        acc["collinear"].append((side, jnames, float(1.0 / sv[k]), vt[k]))
    if s.bias_compensation:
        Ns = np.zeros((Jw.shape[1], Jw.shape[1]))
        k = n_rho_cols
        Ns[:k, :k] = N_rho / np.outer(cn[:k], cn[:k])
        Binv_s = _hybrid_inverse(Js.T @ Js, Ns, s.bias_compensation_min_ratio, keep, vt)
    else:
        Vk = vt[keep].T / sv[keep]  # B_s⁺ = V Σ⁻² Vᵀ, applied as (V Σ⁻¹)(V Σ⁻¹)ᵀ
        Binv_s = Vk @ Vk.T
    S, L = _hac_meat(Js, ew, rows.groups, max_lag)
    C = Binv_s @ S @ Binv_s / np.outer(cn, cn)
    for k in np.nonzero(~keep)[0]:
        bad = np.abs(vt[k]) >= 1e-3
        C[np.ix_(bad, bad)] = np.inf
    return C, L


def _fill_side_covariance(cov, C, idx, side, reduced, fit_shape) -> None:
    """Write one side's covariance ``C`` into ``cov`` at ``idx``; a reduced side's F_s copies F_k.

    On a reduced side (F_s = F_k) the shape parameters play no part: zero covariance
    with the rest and infinite variance.
    """
    cov[np.ix_(idx, idx)] = C
    if not reduced:
        return
    i_fs, i_fk = RHO_NAMES.index(_SIDE_FS[side]), RHO_NAMES.index(_SIDE_FK[side])
    cov[i_fs, :] = cov[i_fk, :]
    cov[:, i_fs] = cov[:, i_fk]
    cov[i_fs, i_fs] = cov[i_fk, i_fk]
    if fit_shape:
        n_rho = len(RHO_NAMES)
        for n in _SIDE_SHAPE[side][:2]:
            j = n_rho + SHAPE_NAMES.index(n)
            cov[j, :] = cov[:, j] = 0.0
            cov[j, j] = np.inf


def _parameter_tables(theta, se, names, ident, rows, shape, vehicle, s, at_bound):
    """The ``rho`` and ``shape`` tables of the result: estimate, std error, CI, units.

    Returns
    -------
    rho_out, shape_out : dict
        One entry per parameter (``estimate``, ``std_error``, ``ci95``,
        ``rel_std_error``, ``unit``, ``identified`` and, for shapes, whether fixed,
        at a bound or reduced; the known ``eps_d``, ``eps_s``).
    """

    def entry(j, unit):
        est, e = float(theta[j]), float(se[j])
        rse = e / abs(est) if est != 0 else math.inf
        return {
            "estimate": est,
            "std_error": e if math.isfinite(e) else None,
            "ci95": [est - 1.96 * e, est + 1.96 * e] if math.isfinite(e) else None,
            "rel_std_error": rse if math.isfinite(rse) else None,
            "unit": unit,
            "identified": bool(names[j] in ident["identified"]),
        }

    rho_out = {n: entry(j, RHO_UNITS[n]) for j, n in enumerate(RHO_NAMES)}
    for side in _SIDES:
        if rows[side].reduced:
            rho_out[_SIDE_FS[side]]["reduced_to"] = _SIDE_FK[side]
    shape_out: dict[str, Any] = {}
    for side in _SIDES:
        for k, n in enumerate(_SIDE_SHAPE[side][:2]):
            if s.fit_shape:
                shape_out[n] = entry(names.index(n), SHAPE_UNITS[n])
                shape_out[n]["at_bound"] = n in at_bound
                shape_out[n]["reduced"] = bool(rows[side].reduced)
                shape_out[n]["bounds"] = list(s.shape_bounds[n])
            else:
                shape_out[n] = {
                    "estimate": float(shape[side][k]),
                    "std_error": None,
                    "ci95": None,
                    "rel_std_error": None,
                    "unit": SHAPE_UNITS[n],
                    "identified": False,
                    "fixed": True,
                }
    shape_out["eps_d"] = {"estimate": vehicle.eps_d, "unit": "m/s", "known": True}
    shape_out["eps_s"] = {"estimate": vehicle.eps_s, "unit": "rad/s", "known": True}
    return rho_out, shape_out


def _noise_section(prepared, s: VehicleIdSettings) -> dict:
    """The result's ``noise`` entry: sensor noise levels per log and where they come from."""
    return {
        "potentiometer_std": [lg.noise_std_pot for lg in prepared],
        "tachometer_std": [lg.noise_std_tach for lg in prepared],
        "tachometer_corr_time_s": s.noise_corr_time_tachometer_s,
        "source": {
            "potentiometer": "settings"
            if s.noise_std_potentiometer is not None
            else "estimated (white)",
            "tachometer": "settings" if s.noise_std_tachometer is not None else "estimated (white)",
        },
    }


def _nan_to_none(a: np.ndarray) -> list:
    return [[(float(v) if np.isfinite(v) else None) for v in row] for row in np.asarray(a)]


def _combination(names, v, tol=0.1) -> dict[str, float]:
    v = np.asarray(v, dtype=float)
    v = v / max(float(np.linalg.norm(v)), 1e-300)
    return {names[i]: round(float(v[i]), 4) for i in np.argsort(-np.abs(v)) if abs(v[i]) >= tol}


def _identifiability(
    scaled_blocks,
    singular_dirs,
    collinear,
    theta,
    cov,
    se,
    names,
    at_bound,
    excitation,
    s: VehicleIdSettings,
    reduced_params=(),
) -> dict:
    # (a) numerical: SVD of the column-scaled weighted regressor (block diagonal by side)
    svals, cond = _scaled_singular_values(scaled_blocks)
    svals_a = np.array(svals)
    smax = float(svals_a.max()) if svals_a.size else 0.0
    unid_dirs, num_unid, coll_dirs, coll_par = _weak_directions(singular_dirs, collinear, names)
    not_excited = [n for n, mu in excitation.items() if mu < s.excitation_min_ratio]
    # (b) statistical: relative standard errors and the relative covariance's eigenvectors
    scale = np.abs(theta)
    with np.errstate(divide="ignore", invalid="ignore"):
        rse = np.where(scale > 0, se / scale, np.inf)
    for n in set(num_unid) | set(not_excited) | set(at_bound):
        rse[names.index(n)] = np.inf if n in num_unid or n in at_bound else rse[names.index(n)]
    identified = [
        n
        for j, n in enumerate(names)
        if rse[j] <= s.rse_max
        and n not in not_excited
        and n not in coll_par
        and n not in reduced_params
    ]
    weak = [n for n in names if n not in identified]
    poorly, well = _relative_combinations(cov, scale, names, weak, s.rse_max)
    why = {
        "numerically unidentifiable": num_unid,
        "not_excited": not_excited,
        "at a search bound": at_bound,
        "collinear": coll_par,
        "reduced": reduced_params,
    }
    warn = _weak_warnings(weak, names, rse, why, excitation, s)
    return {
        "condition_number": cond if math.isfinite(cond) else None,
        "condition_number_of": (
            "column-scaled (unit 2-norm columns) weighted regressor of the 13 rho "
            "parameters at the fitted shapes, each row type divided by its residual rms"
        ),
        "singular_values": sorted(svals, reverse=True),
        "sv_rtol": s.sv_rtol,
        "numerical_rank": int(np.sum(svals_a >= s.sv_rtol * smax)) if smax > 0 else 0,
        "numerically_unidentified": unid_dirs,
        "collinearity_max": s.collinearity_max,
        "collinear_combinations": coll_dirs,
        "collinear_parameters": coll_par,
        "excitation_ratio": {
            n: (float(v) if math.isfinite(v) else None) for n, v in excitation.items()
        },
        "excitation_min_ratio": s.excitation_min_ratio,
        "not_excited": not_excited,
        "at_bound": list(at_bound),
        "reduced_to_coulomb": sorted({side for side in _SIDES if _SIDE_FS[side] in reduced_params}),
        "rse_max": s.rse_max,
        "rel_std_errors": {
            n: (float(rse[j]) if np.isfinite(rse[j]) else None) for j, n in enumerate(names)
        },
        "identified": identified,
        "not_identified": weak,
        "poorly_determined_combinations": poorly,
        "well_determined_combinations": well,
        "warnings": warn,
    }


def _weak_directions(singular_dirs, collinear, names):
    """The unidentified and collinear directions as readable combinations.

    Parameters
    ----------
    singular_dirs, collinear : list of (side, names, value, ndarray)
        Directions below the singular-value threshold (value: the ratio to the
        largest) and above the collinearity index (value: the index).
    names : list of str
        All parameters, in the result's order.

    Returns
    -------
    unid_dirs : list of dict
    num_unid : list of str
        Parameters in an unidentified direction.
    coll_dirs : list of dict
    coll_par : list of str
        Parameters carrying a large share (|loading| >= 0.3) of a direction whose
        collinearity index exceeds ``collinearity_max``.
    """
    unid_dirs = [
        {"row_type": side, "singular_value_ratio": ratio, "combination": _combination(jn, v)}
        for side, jn, ratio, v in singular_dirs
    ]
    num_unid = sorted({n for d in unid_dirs for n in d["combination"]}, key=names.index)
    coll_dirs = [
        {"row_type": side, "collinearity_index": gamma, "combination": _combination(jn, v)}
        for side, jn, gamma, v in collinear
    ]
    coll_par = sorted(
        {n for d in coll_dirs for n, c in d["combination"].items() if abs(c) >= 0.3},
        key=names.index,
    )
    return unid_dirs, num_unid, coll_dirs, coll_par


def _scaled_singular_values(scaled_blocks) -> tuple[list[float], float]:
    """Singular values of the column-scaled weighted regressor blocks, and its condition number.

    Parameters
    ----------
    scaled_blocks : list of (side, names, ndarray (n, p))
        Each side's weighted regressor divided by its residual rms.

    Returns
    -------
    svals : list of float
        All blocks' singular values (block diagonal: the union).
    cond : float
        Largest over smallest (inf when the smallest is 0).
    """
    svals = []
    for _side, _pnames, Aw in scaled_blocks:
        cn = np.linalg.norm(Aw, axis=0)
        zero = cn <= 1e-300
        As = Aw / np.where(zero, 1.0, cn)
        As[:, zero] = 0.0
        svals += [float(v) for v in np.linalg.svd(As, compute_uv=False)]
    svals_a = np.array(svals)
    smax = float(svals_a.max()) if svals_a.size else 0.0
    smin = float(svals_a.min()) if svals_a.size else 0.0
    return svals, (smax / smin if smin > 0 else math.inf)


def _relative_combinations(cov, scale, names, weak, rse_max):
    """Poorly and well determined parameter combinations (eigenvectors of the relative covariance).

    Parameters
    ----------
    cov : ndarray, shape (p, p)
        Covariance of the estimates.
    scale : ndarray, shape (p,)
        ``|estimate|``; parameters at 0 or of non-finite covariance are left out.
    names : list of str
    weak : list of str
        Parameters not identified alone.
    rse_max : float
        Relative standard error limit.

    Returns
    -------
    poorly, well : list of dict
        ``{"rel_std_error", "combination"}``: eigen-directions above ``rse_max``, and
        those below it that combine at least two parameters of which one is weak.
    """
    finite = np.all(np.isfinite(cov), axis=0) & (scale > 0)
    fi = np.nonzero(finite)[0]
    poorly, well = [], []
    if fi.size:
        C_rel = cov[np.ix_(fi, fi)] / np.outer(scale[fi], scale[fi])
        lam, vec = np.linalg.eigh(0.5 * (C_rel + C_rel.T))
        fnames = [names[i] for i in fi]
        for k in range(lam.size):
            comb = _combination(fnames, vec[:, k])
            rel = float(np.sqrt(max(lam[k], 0.0)))
            item = {"rel_std_error": rel, "combination": comb}
            if rel > rse_max:
                poorly.append(item)
            elif len(comb) >= 2 and any(n in weak for n in comb):
                well.append(item)  # a determined combination of individually weak parameters
    return poorly, well


def _weak_warnings(weak, names, rse, why, excitation, s: VehicleIdSettings) -> list[str]:
    """The warning naming each parameter not identified and why (empty list if none).

    ``why`` maps the reasons (``numerically unidentifiable``, ``not_excited``, ``at a
    search bound``, ``collinear``, ``reduced``) to the parameters they apply to.
    """
    if not weak:
        return []
    parts = []
    for n in weak:
        j = names.index(n)
        reasons = []
        if n in why["numerically unidentifiable"]:
            reasons.append("numerically unidentifiable")
        if n in why["not_excited"]:
            reasons.append(f"excitation ratio {excitation[n]:.3g} < {s.excitation_min_ratio:g}")
        if n in why["at a search bound"]:
            reasons.append("at a search bound")
        if n in why["collinear"]:
            reasons.append(f"collinear (index > {s.collinearity_max:g})")
        if n in why["reduced"]:
            reasons = ["Stribeck peak not identified: model reduced to Fs = Fk"]
        if not reasons:
            reasons.append(f"relative standard error {rse[j]:.3g}")
        parts.append(f"{n} ({', '.join(reasons)})")
    return [f"not identified to a relative standard error <= {s.rse_max:.3g}: " + "; ".join(parts)]


def _fmt_cond(c) -> str:
    return "inf" if c is None else f"{c:.3g}"


def _enforce(result: dict, s: VehicleIdSettings) -> None:
    ident = result["identifiability"]
    order = list(RHO_NAMES + SHAPE_NAMES)
    required = sorted({n for g in s.required_groups for n in g}, key=order.index)
    numerically = [
        n for n in required if any(n in d["combination"] for d in ident["numerically_unidentified"])
    ]
    not_excited_groups = {
        k: v
        for k, v in ident["group_excitation_ratio"].items()
        if (v or 0.0) < s.excitation_fail_ratio
    }
    not_excited = sorted({n for k in not_excited_groups for n in k.split("+")}, key=order.index)
    if numerically or not_excited:
        bad = sorted(set(numerically) | set(not_excited), key=order.index)
        groups = ", ".join(f"{k} ({v:.3g})" for k, v in not_excited_groups.items()) or "none"
        msg = (
            "the identification logs do not identify "
            + ", ".join(bad)
            + f" (condition number {_fmt_cond(ident['condition_number'])} of the column-scaled "
            f"weighted regressor; numerically unidentifiable (singular value < {s.sv_rtol:g} "
            f"x largest): {numerically or 'none'}; groups whose best-excited combination is "
            f"at the sensor-noise level (excitation ratio < {s.excitation_fail_ratio:g}): "
            f"{groups}). Excite the vehicle more (steering sweeps, speed changes, reversals) "
            "or add logs."
        )
        if s.on_unidentifiable == "raise":
            raise IdentifiabilityError(msg, bad, ident["condition_number"])
        ident["warnings"].append(msg)
    if ident["warnings"]:
        warnings.warn(IdentifiabilityWarning("; ".join(ident["warnings"])), stacklevel=3)


# --------------------------------------------------------------------------- loading and use


#: Value given to an estimate of ``m``, ``I_z`` or ``J_s`` that came out <= 0.
_POSITIVE_FLOOR = 1e-12


def vehicle_params_from_result(
    result: Mapping,
    base: VehicleParams | None = None,
    *,
    unidentified: str = "estimate",
    stribeck: str = "coulomb_if_unidentified",
) -> VehicleParams:
    """Load an identification result back into :class:`VehicleParams`.

    Parameters
    ----------
    result : mapping
        The dict of :func:`identify_vehicle` (or its JSON round trip).
    base : VehicleParams, optional
        Supplies values the result lacks (and, with ``unidentified="base"``, replaces
        the estimates of the parameters the result marks as not identified).
    unidentified : {"estimate", "base"}
    stribeck : {"coulomb_if_unidentified", "estimate"}
        With the default, a side whose static friction ``Fs`` is not identified *and*
        whose Stribeck peak ``Fs − Fk`` is not significant (2σ) gets ``Fs = Fk``
        (Coulomb + viscous friction; ``V_s``, ``α`` then do not matter) — what the fit
        itself does with ``reduce_unidentified_stribeck``, applied here for results
        fitted without it. Why: an unidentified peak estimate can be many times the
        truth (20x in one benchmark seed) and makes a re-simulation stick at rest.
        ``"estimate"`` loads the estimates as they are.

    Returns
    -------
    VehicleParams
        Estimates of ``m``, ``I_z`` or ``J_s`` <= 0 (never identified ones) are set to
        1e-12, since VehicleParams needs them > 0.
    """
    if unidentified not in ("estimate", "base"):
        raise VehicleIdError(f"unidentified must be 'estimate' or 'base', got {unidentified!r}")
    if stribeck not in ("coulomb_if_unidentified", "estimate"):
        raise VehicleIdError(
            f"stribeck must be 'coulomb_if_unidentified' or 'estimate', got {stribeck!r}"
        )
    try:
        d = dict(base.to_dict()) if base is not None else {}
        d.update({k: float(v) for k, v in result["geometry"].items()})
        for n in RHO_NAMES:
            e = result["rho"][n]
            if unidentified == "base" and base is not None and not e.get("identified", True):
                continue
            d[n] = float(e["estimate"])
        for n in (*SHAPE_NAMES, "eps_d", "eps_s"):
            e = result["shape"][n]
            if (
                unidentified == "base"
                and base is not None
                and n in SHAPE_NAMES
                and not e.get("identified", True)
            ):
                continue
            d[n] = float(e["estimate"])
    except (KeyError, TypeError) as exc:
        raise VehicleIdError(f"not a vehicle identification result: missing field {exc}") from None
    if stribeck == "coulomb_if_unidentified":
        for side in _SIDES:
            fs, fk = _SIDE_FS[side], _SIDE_FK[side]
            if not result["rho"][fs].get("identified", True) and not _stribeck_peak_significant(
                result, side
            ):
                d[fs] = d[fk]
    for n in ("m", "I_z", "J_s"):
        # VehicleParams needs these > 0; an unidentified one may come out <= 0 (the fit
        # is unconstrained). Its limit 0+ is simulated instead: N5 and N1 stay > 0 as
        # long as the identified combinations do.
        if n in d and d[n] <= 0.0:
            d[n] = _POSITIVE_FLOOR
    return VehicleParams.from_dict(d)


def predict_torques(
    result: Mapping, log: Mapping, motors: Mapping, *, filtered: bool = True
) -> dict[str, np.ndarray]:
    """Measured and predicted torques of a log with the identified parameters.

    ``filtered=True`` gives both sides of the filtered equation used by the fit
    (rows in the interior only); ``False`` the raw motor torques against ``Y ρ`` of
    (9) built from the Savitzky–Golay states.

    Returns
    -------
    dict
        ``t`` [s] and ``tau_d_measured``, ``tau_d_predicted``, ``tau_s_measured``,
        ``tau_s_predicted`` [N m] (arrays of one length per side: ``t_d``, ``t_s``
        when filtered).
    """
    p = vehicle_params_from_result(result)
    s = VehicleIdSettings.from_dict(result["settings"])
    lg = prepare_log(log, motors, s, "prediction")
    rho = p.rho
    if not filtered:
        Y = regressor(p, lg.delta, lg.delta_dot, lg.delta_ddot, lg.omega, lg.omega_dot)
        pred = Y @ rho
        return {
            "t": lg.t,
            "tau_d_measured": lg.tau_d,
            "tau_d_predicted": pred[:, 0],
            "tau_s_measured": lg.tau_s,
            "tau_s_predicted": pred[:, 1],
        }
    out: dict[str, np.ndarray] = {}
    sig = _prefilter_sigmas(s, lg.dt)
    for side, key in (("drive", "d"), ("steer", "s")):
        rows = _SideRows(side, [lg], p, sig[side], s.step_threshold)
        names = _SIDE_SHAPE[side][:2]
        A = rows.matrix(getattr(p, names[0]), getattr(p, names[1]))
        out[f"t_{key}"] = lg.t[rows.valid[0]]
        out[f"tau_{key}_measured"] = rows.b
        out[f"tau_{key}_predicted"] = A @ rho[_SIDE_RHO[side]]
    return out


def fit_percent(y, y_hat) -> float:
    """Fit % NRMSE ``100 (1 − ‖y − ŷ‖ / ‖y − ȳ‖)`` (100 = perfect, can be negative)."""
    y = np.asarray(y, dtype=float)
    y_hat = np.asarray(y_hat, dtype=float)
    if y.shape != y_hat.shape:
        raise VehicleIdError(f"fit_percent: shapes differ, {y.shape} vs {y_hat.shape}")
    den = float(np.linalg.norm(y - y.mean()))
    if den == 0:
        raise VehicleIdError("fit_percent: the reference signal is constant")
    return 100.0 * (1.0 - float(np.linalg.norm(y - y_hat)) / den)


SimulateFn = Callable[[Mapping, VehicleParams, Any], Mapping]


def validate_resimulation(
    result_or_params: Mapping | VehicleParams,
    heldout: Mapping,
    motors: Any,
    simulate_fn: SimulateFn,
    *,
    reference: str = "measured",
    base: VehicleParams | None = None,
    unidentified: str = "estimate",
    stribeck: str = "coulomb_if_unidentified",
) -> dict:
    """Re-simulate a held-out log with the identified vehicle and score ``ω₁`` and ``δ``.

    Parameters
    ----------
    result_or_params : dict or VehicleParams
        An identification result (loaded with :func:`vehicle_params_from_result`) or
        parameters.
    heldout : signal dict
        A log not used in the fit, with the inputs ``simulate_fn`` needs (voltages)
        and ``tachometer``/``potentiometer`` (or ``truth_omega1``/``truth_delta`` with
        ``reference="truth"``).
    motors : any
        Passed through to ``simulate_fn``.
    simulate_fn : callable
        ``simulate_fn(heldout, vehicle, motors) -> signal dict`` with ``truth_omega1``
        [rad/s] and ``truth_delta`` [rad] (``carfuse.sim.resimulate``).
    reference : {"measured", "truth"}
    base, unidentified, stribeck
        Passed to :func:`vehicle_params_from_result`.

    Returns
    -------
    dict
        ``fit_percent_omega``, ``fit_percent_delta`` (floats) and the arrays ``t``,
        ``omega1_reference``, ``omega1_simulated``, ``delta_reference``,
        ``delta_simulated`` for the figure.
    """
    p = (
        result_or_params
        if isinstance(result_or_params, VehicleParams)
        else vehicle_params_from_result(
            result_or_params, base, unidentified=unidentified, stribeck=stribeck
        )
    )
    ref_names = {
        "measured": ("tachometer", "potentiometer"),
        "truth": ("truth_omega1", "truth_delta"),
    }
    if reference not in ref_names:
        raise VehicleIdError(f"reference must be 'measured' or 'truth', got {reference!r}")
    sim = simulate_fn(heldout, p, motors)
    if not isinstance(sim, Mapping):
        raise VehicleIdError(f"simulate_fn must return a signal dict, got {type(sim).__name__}")
    out: dict[str, Any] = {}
    for key, ref_name, sim_name in (
        ("omega", ref_names[reference][0], "truth_omega1"),
        ("delta", ref_names[reference][1], "truth_delta"),
    ):
        t_ref, y_ref = _signal_arrays(heldout, ref_name, "held-out")
        t_sim, y_sim = _signal_arrays(sim, sim_name, "simulated")
        lo, hi = max(t_ref[0], t_sim[0]), min(t_ref[-1], t_sim[-1])
        m = (t_ref >= lo) & (t_ref <= hi)
        y_hat = np.interp(t_ref[m], t_sim, y_sim)
        out[f"fit_percent_{key}"] = fit_percent(y_ref[m], y_hat)
        label = "omega1" if key == "omega" else "delta"
        out["t"] = t_ref[m]
        out[f"{label}_reference"] = y_ref[m]
        out[f"{label}_simulated"] = y_hat
    out["reference"] = reference
    return out


def _cond_metric(c):
    return "inf" if c is None else float(c)


def vehicle_id_metrics(
    result: Mapping, validation: Mapping | None = None, truth: VehicleParams | None = None
) -> dict[str, float]:
    """The stage's flat metrics (``vehicle_id.*``).

    ``vehicle_id.param_max_rel_error`` (only with ``truth``): the largest
    ``|estimate/truth − 1|`` over the parameters the result marks identified.
    """
    m: dict[str, float] = {
        "vehicle_id.condition_number": _cond_metric(result["identifiability"]["condition_number"]),
        "vehicle_id.n_identified": float(len(result["identifiability"]["identified"])),
    }
    if validation is not None:
        m["vehicle_id.fit_percent_validation_omega"] = float(validation["fit_percent_omega"])
        m["vehicle_id.fit_percent_validation_delta"] = float(validation["fit_percent_delta"])
    if truth is not None:
        errs = []
        for n in result["identifiability"]["identified"]:
            est = (
                result["rho"][n]["estimate"]
                if n in result["rho"]
                else result["shape"][n]["estimate"]
            )
            ref = getattr(truth, n)
            if ref != 0:
                errs.append(abs(est / ref - 1.0))
        m["vehicle_id.param_max_rel_error"] = float(max(errs)) if errs else float("nan")
        m.update(_truth_scores(result, truth))
    ident = result["identifiability"]
    if "undetermined_combinations" in ident:
        m["vehicle_id.n_undetermined_combinations"] = float(len(ident["undetermined_combinations"]))
    logs = result.get("logs") or []
    if logs and "output_error_fit_percent_omega" in logs[0]:
        m["vehicle_id.output_error_fit_percent_omega"] = float(
            logs[0]["output_error_fit_percent_omega"]
        )
        m["vehicle_id.output_error_fit_percent_delta"] = float(
            logs[0]["output_error_fit_percent_delta"]
        )
    return m


def _truth_scores(result: Mapping, truth: VehicleParams) -> dict[str, float]:
    """All 13 ρ against the truth: largest relative error and 95 % interval coverage."""
    errs, cover = [], []
    for n in RHO_NAMES:
        e, ref = result["rho"][n], getattr(truth, n)
        if ref != 0:
            errs.append(abs(e["estimate"] / ref - 1.0))
        ci = e.get("ci95")
        cover.append(bool(ci is not None and ci[0] <= ref <= ci[1]))
    return {
        "vehicle_id.rho_max_rel_error": float(max(errs)) if errs else float("nan"),
        "vehicle_id.rho_ci95_coverage": float(np.mean(cover)),
    }
