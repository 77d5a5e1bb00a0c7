r"""The estimator pipeline: single sensors, the fused filters, the smoother, metrics.

:func:`run_estimators` takes one log (contracts signals), runs the three single-sensor
navigations (:mod:`carfuse.fusion.navigation`), the indirect feedforward filter on the
full 11-state error model (``kf_full``), the paper's observable-subsystem filter
(``kf_observable``, (54)–(65)), the RTS smoother of the full model (``rts``) and,
when asked, the direct nonlinear filter of :mod:`carfuse.fusion.ukf` (``ukf``), and
scores them against the truth when the log has it.

Feedforward structure (figure 3 of the paper). The navigation solutions are computed
once from the sensors; the filter estimates their errors from the differences
y = [X_o − X_a, Y_o − Y_a, θ_o − θ_c] (46)–(48), and the outputs are corrected outside
the navigation: :math:`\hat X = X_o - δ\hat X_o`, :math:`\hat Y = Y_o - δ\hat Y_o`,
:math:`\hat θ = θ_o - δ\hatθ_o`. Nothing is fed back into the mechanisation.

Sampling error of a jumping specific force. A specific force that jumps between two
samples (the paper's sawtooth drive voltage does, at every reset) is integrated as if
it were smooth; the velocity error is :math:`J (τ - h/2)` for a jump J at an unknown
instant τ of the interval h. Taking τ uniform gives a zero-mean velocity error of
variance :math:`J^2 h^2/12`, which ``accel_step_noise`` adds to the discrete process
noise of δV_xa, δV_ya on that interval (per navigation axis). J is estimated by the
part of the change of the navigation-frame specific force over the interval that
the neighbouring intervals' changes do not explain,
:math:`e_k = Δ_k - (Δ_{k-1} + Δ_{k+1})/2`, less its white-noise share
(:math:`E e_k^2 = 5 r_{white}` for white noise of variance r_white), kept only where
:math:`|e_k|` is a local maximum (a jump J also leaves :math:`-J/2` in both neighbours):
:math:`q_k = \max(0, e_k^2 - 5 r_{white})\, h^2/12`. For a smooth specific force e_k is
:math:`O(h^3)` and the term vanishes. Without it the NEES on the paper scenario is
inconsistent (the notes' lesson): inside its 95 % band 0.07 of the time instead of
0.92 (measured in ``tests/test_fusion_estimators.py``).

The paper's observable-subsystem filter (SPEC §8) and what it loses. With the
constant T = [O, N] of :func:`carfuse.fusion.observability.decomposition_basis`, the
filter on Z₁ = Oᵀ δX is exact (Z₁ is autonomous and alone is measured), so its Ẑ₁
equals the full filter's Oᵀ δX̂ (a test checks this). The unobservable part is
recovered as the paper does: Ż₂ = A₂ Ẑ₁ integrated (A₃ taken as zero; here A₃ is
zero exactly, since the columns of δX_o, δY_o, δX_a, δY_a of A are zero), X = T Z, and
δY_o, δY_a are recomputed by integrating (64) = (41) and (65) δẎ_a = δV̂_ya from the
filtered estimates. Both integrations use the *filtered* Ẑ₁ of each past instant,
not the estimate conditioned on all data so far, and (64)–(65) discard the measured
difference y₂; the full 11-state filter, which is the conditional mean of every state
under the same model (observable or not), is the obvious better estimator and is
reported beside it (``kf_full``). ``observable_recompute_y=False`` skips (64)–(65).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace

import numba as nb
import numpy as np
import pandas as pd

from carfuse.chi2 import chi2_band  # re-exported: the one definition of the band
from carfuse.fusion.cdkf import (
    KFResult,
    discretize_error_model_sequence,
    rts_smooth,
    run_cdkf,
)
from carfuse.fusion.derived_noise import odometry_secant_residual_var
from carfuse.fusion.error_model import (
    FEATURES,
    ITH_O,
    IVX,
    IVY,
    IW,
    IX_A,
    IX_O,
    IY_A,
    IY_O,
    N_STATES,
    ErrorStateModel,
    build_model,
)
from carfuse.fusion.errors import FusionConfigError, FusionInputError
from carfuse.fusion.leapfrog import accel_block
from carfuse.fusion.names import (  # noqa: F401  (re-exported)
    DEFAULT_ESTIMATORS,
    ESTIMATORS,
    FILTER_ESTIMATORS,
    check_estimators,
)
from carfuse.fusion.navigation import (
    ACCEL_METHODS,
    NavSolution,
    align_signals,
    navigate,
    signal_arrays,
    wrap_angle,
)
from carfuse.fusion.nees_kernel import nees  # noqa: F401  (the NEES, one definition; re-exported)
from carfuse.fusion.noise_model import NoiseModel
from carfuse.fusion.observability import (
    analyse_observability,
    decomposition_basis,
    spec_null_space,
)
from carfuse.fusion.sampled_accel import (
    heading_column_deviation,
    sampled_accel_block,
    sampled_prior,
    sampled_tach_block,
    sampled_tach_prior,
    tach_step_deviation,
)
from carfuse.model.vehicle import VehicleParams

__all__ = [
    "ESTIMATORS",
    "FILTER_ESTIMATORS",
    "FusionConfig",
    "ErrorStateProblem",
    "build_error_problem",
    "split_linearisation_points",
    "accel_step_noise",
    "true_error_states",
    "run_full_filter",
    "ObservableFilterResult",
    "run_observable_filter",
    "NEES_COORDS",
    "nees_coordinates",
    "nees",
    "chi2_band",
    "in_band_fraction",
    "trajectory_metrics",
    "trajectory_metrics_arrays",
    "ukf_noise_from",
    "run_estimators",
]

_DEFAULT_ESTIMATORS = DEFAULT_ESTIMATORS
_TRUTH_ERR = (
    "truth_x",
    "truth_y",
    "truth_theta",
    "truth_omega1",
    "truth_vx",
    "truth_vy",
    "truth_accel_x",
    "truth_accel_y",
)


#: FusionConfig settings with a fixed set of values.
_CHOICES = {
    "gyro": ("heading", "aiding"),
    "initial_state": ("log", "truth", "declared"),
    "start_position": ("declared", "reference"),
    "nav_method": ("spline", "trapezoid", "euler"),
    "tach_model": ("ar1_linear", "continuous", "sampled"),
    "linearisation": ("split", "midpoint", "navigation"),
    "relinearise_at": ("filtered", "smoothed", "likelihood"),
    "relinearise_method": ("fixed_point", "gauss_newton"),
    "accel_noise": ("continuous", "sampled"),
    "heading_column": ("averaged", "exact"),
    "linearisation_noise": ("none", "derived"),
}
#: FusionConfig integer settings and their least value.
_MIN_INT = {
    "nis_readmit_after": 0,
    "calibration_passes": 0,
    "relinearise_passes": 1,
    "nav_substeps": 1,
    "obs_window": 1,
    "obs_stride": 1,
    "obs_n_blocks": 1,
}
#: FusionConfig probabilities: which ends of [0, 1] they may take.
_UNIT_RANGES = {"model_check_alpha": "[)", "nis_gate": "(]", "nees_confidence": "()"}


@dataclass(frozen=True)
class FusionConfig:
    """Settings of :func:`run_estimators` (config section ``fusion``).

    Attributes
    ----------
    estimators : tuple of str
        Subset of :data:`ESTIMATORS` (``ukf`` only when listed).
    nav_method : {"spline", "trapezoid", "euler"}
        Integration of the navigation equations.
    accel_method : {None, "leapfrog", "spline", "trapezoid", "euler"}
        Scheme of the accelerometer mechanisation; ``None`` (default): ``nav_method``.
        The ``leapfrog`` puts each sample's noise into the velocity once, so the
        filters propagate the accelerometer's position and velocity errors by its
        exact discrete model (:mod:`carfuse.fusion.leapfrog`, which says what it
        gains and why it is not the default); the others integrate the noise as a
        moving average that the continuous model (49) approximates.
    accel_noise : {"continuous", "sampled"}
        How the filters model the accelerometer's white noise. ``continuous`` (the
        default): a white acceleration of PSD r·T on δV (49), plus the position jitter
        r T⁴/16 in R₂ of y₁, y₂ (:mod:`carfuse.fusion.derived_noise`). ``sampled``: the
        current sample's noise is carried by two extra states and the velocity's
        moving-average noise of the trapezoid is modelled exactly
        (:mod:`carfuse.fusion.sampled_accel`, (S1)–(S2); exact for ``accel_method:
        trapezoid``, second order for the spline). Not with the ``leapfrog``, which
        has its own exact model.
    nav_substeps : int
        Sub-steps per sample interval of the spline integration.
    grid_signal : str
        Signal whose sample times are the filter's instants.
    average_A : bool
        Average A over each interval (True) or freeze it at the start.
    accel_step_noise : bool
        Model the sampling error of a jumping specific force (module docstring).
    prefilter : dict or None
        :class:`carfuse.fusion.prefilter.PrefilterConfig` fields; None integrates the
        raw accelerometer.
    initial_pose : (X₀ [m], Y₀ [m], θ₀ [rad]) or None
        None: the truth's first sample when the log has truth, else (0, 0, compass₀).
    initial_velocity : (V_x0, V_y0) [m/s] or None
        None: the truth's when available, else (0, 0).
    observability : bool
        Run the observability analysis (report and metrics).
    obs_window : int
        Gramian window [samples].
    obs_stride : int
        Gramian window spacing [samples].
    obs_n_blocks : int
        Blocks of the recursion (51)–(53).
    obs_rel_tol_recursion, obs_rel_tol_gramian : float
        Relative rank tolerances.
    observable_recompute_y : bool
        The paper's recomputation of δY_o, δY_a by (64)–(65).
    ukf_noise : dict or None
        Noise mapping of :func:`carfuse.fusion.ukf.run_ukf`; None derives it from the
        :class:`NoiseModel` with ``ukf_model``.
    ukf_model : dict
        Process-model intensities of the UKF (``omega1_dot_rw_psd``, ``omega_delta_rw_psd``).
    linearisation : {"split", "midpoint", "navigation"}
        Where A(t) is evaluated. ``navigation``: along the navigation solution, as the
        paper. ``split`` (:func:`split_linearisation_points`): as ``midpoint``, but each
        column of A at the point that makes the error dynamics exact to second order
        whatever the filter knows of the sensor errors: the heading columns (δθ_o, δθ_c)
        with the *measured* wheel rate and specific force at the midpoint heading, the
        sensor-error columns (δω₁, δa, calibration states) at the estimated *true*
        heading (measured: on 100 Monte-Carlo runs of ``paper`` the ANEES inside its band
        0.18 → 0.47 for kf_full, 0.08 → 0.68 for rts; on the robot family worse for 4 of
        20 robots, whose heading estimate early in the passes is poor: not the default).
        ``midpoint``: a first filter pass along the navigation, then
        ``relinearise_passes`` passes with A at the midpoint between the navigation and
        the previous pass's *filtered* estimate of the truth (causal: the estimate at
        t_k uses data up to t_k). All filters (kf_full, kf_observable, rts) use the
        final A. The estimates still never enter the mechanisation (feedforward); they
        only move the linearisation point. Measured on the paper scenario: the NEES
        inside its band 0.60 → 0.89 of the time (the odometry's δθ² term, ~v δθ²/2,
        is otherwise an unmodelled position-error rate).
    relinearise_passes : int
        Extra passes for ``midpoint`` (≥ 1): exactly this many, or, with
        ``relinearise_tol``, at most this many.
    relinearise_tol : float or None
        Stop relinearising once a pass moves the linearisation point by at most
        ``relinearise_tol`` in each instant's own standard deviations of the estimate
        (the filter's σ_{k|k}, the smoother's σ_{k|N}), root mean square over the log's
        instants, on every state A depends on (δθ_o, δω₁, δa_x, δa_y, δθ_c and the
        calibration states): stopping then adds at most tol² to the estimate's mean
        squared error, and the verdict does not depend on the log's length
        (:func:`_relinearise_converged`). None: ``relinearise_passes`` passes. A robot
        whose odometry drifts far (large heading errors) needs more passes than the
        paper's run: its position errors' δθ² terms are then not small.
    relinearise_method : {"fixed_point", "gauss_newton"}
        How ``relinearise_at: filtered`` iterates (``likelihood``'s filtered candidate is
        always the fixed point: :func:`_relinearised_likelier` says why).
        ``fixed_point`` (this class's default): each pass runs the filter with A at the
        midpoint of the navigation and the previous pass's filtered estimate;
        its error contracts only linearly (measured on a kinematic 100 Hz log: RMS
        change per pass ×0.6–0.9 on the common heading δθ_o + δθ_c, which the compass
        does not see; ×0.04 on the 20 s paper run), so a long log exhausts
        ``relinearise_passes``. ``gauss_newton`` (``config/config.yaml``'s): each pass
        linearises at the previous filtered estimate with the Jacobian and the
        deterministic input of the expansion (:func:`_gauss_newton_passes`, the iterated
        filter, still causal), whose error contracts superlinearly; the filters then run
        once at the midpoint of the navigation and its estimate. Measured on the 0.1 h
        log (``benchmarks/bench_relinearise.py --accuracy``): kf_full position RMS
        0.039/0.045 m in 4 passes, against 0.47/0.52 m after the 10-pass cap and
        0.081/0.092 m at the fixed point's own convergence (27 passes).
        ``smoothed`` always iterates by Gauss–Newton. ``relinearise_passes_used``
        counts the Gauss–Newton passes (the fixed point: the rebuilds).
    relinearise_at : {"filtered", "smoothed", "likelihood"}
        The estimate ``midpoint`` relinearises at. ``filtered`` (default): the previous
        pass's filtered estimate (above). ``smoothed``: the whole log's estimate, by
        Gauss–Newton passes of the smoother (:func:`_relinearised_smoothed`); the
        filters then run once at the midpoint between the navigation and that
        estimate. For a run whose start is taken from the log (``initial_state: log``)
        the compass's first error is a common heading error of both navigations that
        the filtered estimate learns only seconds later; until then the δω₁·δθ and
        δθ² terms it leaves out are position-difference errors far above y₁, y₂'s
        noise, and the filtered passes drift to a wrong fixed point (measured on the
        family robot 2 of seed 1, :mod:`carfuse.fusion.family`: position RMS 1.7 × the
        odometry's with ``filtered``). The kf_full of ``smoothed`` is the filter
        *given the log's linearisation*: it uses the log twice, as the calibration
        passes do.
    nees_confidence : float
        Two-sided probability of the χ² band (0.95).
    nees_exclude : tuple of str or None
        NEES coordinates (:data:`NEES_COORDS`) left out. The NEES is evaluated in the
        decomposed coordinates Z = Tᵀ δX of SPEC §8's T (a marginal of a consistent
        Gaussian is consistent). None means: always leave out the unobservable
        ``dX_o+dX_a``, ``dY_o+dY_a`` (the NEES is tested on the observable subspace);
        ``dX_o-dX_a``, ``dY_o-dY_a``, which y₁, y₂ measure without error by
        construction (y − C δX ≡ 0:
        both are differences of the same navigation outputs), so their error is ≈ 0
        whatever R₂ says; and leave out ``dax``, ``day`` when the raw accelerometer with
        white noise is integrated, because the model's δa is the bias alone (the white
        part drives δV) while the log's a_m − a holds bias plus white noise, so the
        truth of that state is not defined by the log; and leave out ``dtheta_c`` when
        the compass has no white noise: y₃ = θ_o − θ_c is then also exact, so the
        direction δθ_o − δθ_c of the (δθ_o, δθ_c) pair has an error ≈ 0 against a
        variance ≈ R₂'s regulariser and would count one degree of freedom that
        contributes nothing (measured: mean NEES 4.8 for 7 dof, 8 % of the steps
        below the band). δθ_c = δθ_o − y₃ is then known from δθ_o, which stays in.
    metric_prefix : str
        First part of every metric key.
    error_states : tuple of str
        Optional error states of the assembled model
        (:data:`carfuse.fusion.error_model.FEATURES`: ``wheel_scale``,
        ``steering_offset``, ``steering_gain``; the gyro's feature is added by itself
        when the log has ``gyro_z`` and the noise model its error, see ``gyro``).
        Their priors are the user's declarations in ``noise_settings``
        (``wheel_scale_std``, …).
    gyro : {"heading", "aiding"}
        How a yaw-rate gyro enters (when present): ``heading`` (default) propagates
        the odometry's heading with it (feature ``gyro_heading``: speed from the
        wheels, heading from the gyro, the steering only in the velocity direction);
        ``aiding`` keeps (3) and adds the gyro heading as a fourth source (feature
        ``gyro_z``). With a steering *command* (no measured angle) or wheel slip, (3)
        is the weak link, which ``heading`` removes.
    nis_gate : float
        χ² gate of every scalar innovation: a measurement component whose
        :math:`ν^2/s` exceeds the ``nis_gate`` quantile of χ²₁ is not used (predict
        only) and counted (metric ``<estimator>.nis_rejected``). 1 (the default) turns
        the gate off; 0.9999 (χ²₁ = 15.1) rejects 1 in 10⁴ good samples of a consistent
        filter. Off by default because a gate without a re-admission rule locks out the
        right sensor when the model is wrong: on the F1TENTH DS4 log (steering command
        for angle) 0.9999 rejects the IMU yaw and kf_full's heading RMS goes from 1.33
        to 1.70 rad, worse than the odometry's 1.68 (tests/test_realdata.py).
    gap_noise : bool
        Across gaps of the odometry's inputs, add the process noise of
        :func:`_gap_noise` (the robot may have turned and moved in any way). Off by
        default: it is conservative by design, and on the ``paper`` scenario with a
        4 s tachometer hole it made kf_full worse than odometry over the hole (2-D RMS
        0.51 against 0.44 m, tests/test_logs_policy.py) where without it kf_full is
        the better; the F1TENTH profile turns it on (DS2's 26 s hole: position ratio
        1.19 → 0.79).
    nis_readmit_after : int
        The gate's re-admission rule (0: none; :func:`carfuse.fusion.cdkf.run_cdkf`'s
        ``nis_readmit``): after that many uncontradicted rejections in a row a
        component is used with the covariance inflated along it (counted in
        ``kf_full.nis_readmitted`` when the gate is on). tests/test_fusion_gate.py.
    initial_state : {"log", "truth", "declared"}
        Where the navigations start. ``log`` (default): heading from the compass's first
        sample, speed from the wheels' (through (1)–(2)), position ``initial_pose[:2]``
        if declared else the log frame's origin; the prior of δθ_o, δV is then the
        compass's and the tachometer's first error (correlated with δθ_c, δω₁).
        ``truth``: the truth's first sample (simulated logs; comparisons only).
        ``declared``: ``initial_pose``, ``initial_velocity``.
    start_position : {"declared", "reference"}
        The start position of ``log``: ``declared`` (``initial_pose[:2]`` or the
        origin) or ``reference``: the reference's first sample (``truth_x``,
        ``truth_y``), i.e. the known start on the map a recorded log is scored in (as
        a car starting from a surveyed spot); only the position, at t₀.
    model_check_alpha : float
        False-alarm probability of the check that a measurement row's error model holds
        on the log (:func:`_refuted_rows`); 0 turns it off.
    still_wheel_rate_rad_s : float or None
        Turns on the gyro-bias prior from the run's still parts
        (:func:`carfuse.fusion.gyro_bias.still_gyro_bias`): the largest |ω₁| [rad/s]
        counted as standing still (a declaration about the tachometer: its resolution).
        The prior of ``dbg`` is then the still segments' pooled gyro mean and its
        variance (metrics ``<prefix>.gyro_bias.*``) instead of N(0, declared turn-on
        bias²), so that the heading difference θ_o − θ_c, which cannot separate a bias
        the compass shares with the gyro (an IMU's own gyro-integrated yaw), is not read
        as the gyro's bias. None (default): off.
    gyro_scale_std : float or None
        Turns on the gyro's scale-factor error state ``dsg`` (feature ``gyro_scale`` of
        :class:`carfuse.fusion.error_model.ErrorStateModel`) when the model has the
        gyro: its prior std [-], a random constant (a declaration about the sensor, e.g.
        a MEMS gyro's sensitivity tolerance from its datasheet). None (default): off.
    compass_scale_std : float or None
        Turns on the compass's scale-factor error (feature ``compass_scale``: states
        ``dtheta_cs``, ``dsc``) for a compass role played by a rate-integrating heading
        (an IMU's yaw output): the prior std [-] of s_c. None (default): off.
    calibration_passes : int
        Passes that estimate the constant calibration states (wheel scale, steering
        offset/gain) over the whole log and apply them to the inputs before the final
        filters (see :func:`_calibrate`); 0: the filters alone.
    tach_model : {"ar1_linear", "continuous", "sampled"}
        The filter's model of the tachometer error δω₁ (43) and, with it, how the
        odometry integrates the tachometer. ``continuous``: the Gauss–Markov process in
        continuous time, odometry through the spline of the samples. ``ar1_linear``:
        the AR(1) at the sample instants (what a tachometer log is, and what the
        simulator draws), linear in between, and the odometry interpolates the
        tachometer linearly (``omega_interp="linear"``), so that the filter's model of
        the heading and position errors it induces is exact. Measured on the paper
        scenario (benchmarks/bench_fusion.py, 100 runs): NEES in band 0.918 / 0.941 /
        0.926 (kf_full / kf_observable / rts) against 0.921 / 0.944 / 0.921 with
        ``continuous``; the normalised squared error of δω₁ stays ≈ 0.7 with either
        (its cause is the regulariser ``r_position_m`` of R₂, not the tachometer
        model: y₁, y₂ are exact, the filter believes them to 1e-4 m); the
        kf_observable Y RMS error 0.0084 → 0.0096 m. Hence the default stays
        ``continuous``. With the compass error made negligible ``ar1_linear`` pins
        δω₁ 4× better (MSE 0.024 → 0.005 (rad/s)²), which is why it is kept.
        ``sampled`` (with ``accel_noise: sampled``): the AR(1) samples through the
        odometry's spline, exactly (δω₁ and two kernel states, with the
        coefficients' variation within a step,
        :func:`carfuse.fusion.sampled_accel.sampled_tach_block`); 100 runs of
        ``paper``: ANIS in band 0.945 (``continuous`` 0.916), kf_full ANEES 0.655
        (0.799), rts 0.038 (0.089) (:mod:`carfuse.fusion.sampled_accel`).
    heading_column : {"averaged", "exact"}
        With ``accel_noise: sampled`` only. ``averaged`` (default): the odometry's
        heading column F[δX_o, δθ_o] = Ā₁₃h of the closed form, and the tachometer's
        within-step weights (``tach_model: sampled``) along the navigation's path.
        ``exact``: the column's within-step variation
        (:func:`carfuse.fusion.sampled_accel.heading_column_deviation`) written in, and
        both it and the tachometer's weights evaluated along the *linearisation
        point's* path (θ_o, ω₁, δ of :func:`_linearisation_point`, as A itself): the
        measured wheel rate's spline carries the tachometer noise's curvature, so the
        navigation's path puts the product δω₁·δθ_o into the column at twice the
        secant's weight (:mod:`carfuse.fusion.sampled_accel`, "Within a step").
        Measured (100 runs of ``paper``, base seeds 1 and 2, with ``tach_model:
        sampled``, ``relinearise_at: smoothed``): ANEES in band kf_full 0.918 / 0.914
        (averaged: 0.794), rts 0.204 / 0.118, ANIS 0.942 / 0.947.
    linearisation_noise : {"none", "derived"}
        With ``relinearise_at: smoothed`` (or ``likelihood``'s smoothed candidate).
        ``derived``: the final problem's Q of δX_o, δY_o gets the variance of the
        odometry secant's error at the smoothed estimate, first order in the
        estimate's own error, from the smoother's covariance
        (:func:`carfuse.fusion.derived_noise.odometry_secant_residual_var`, (D1)); one
        more filter and smoother run. ``none`` (default): no such term. Measured with
        ``heading_column: exact`` as above, with the former smoother (its
        singularity test on the raw P): rts 0.204 → 0.827 (seed 2: 0.118 → 0.748),
        kf_full 0.938 / 0.945, ANIS 0.952 / 0.947; with the smoother's gain on the
        correlation matrix (:func:`carfuse.fusion.cdkf.rts_smooth`, as now) 0.573 /
        0.062 / 0.947 (seed 1): the former's lost direction had hidden the
        over-confidence (:mod:`carfuse.fusion.sampled_accel`).
    """

    estimators: tuple[str, ...] = _DEFAULT_ESTIMATORS
    nav_method: str = "spline"
    accel_method: str | None = None
    accel_noise: str = "continuous"
    nav_substeps: int = 8
    grid_signal: str = "tachometer"
    average_A: bool = True
    accel_step_noise: bool = True
    prefilter: dict | None = None
    initial_pose: tuple[float, float, float] | None = None
    initial_velocity: tuple[float, float] | None = None
    observability: bool = True
    obs_window: int = 50
    obs_stride: int = 10
    obs_n_blocks: int = 11
    obs_rel_tol_recursion: float = 1e-8
    obs_rel_tol_gramian: float = 1e-7
    observable_recompute_y: bool = True
    ukf_noise: dict | None = None
    ukf_model: dict = field(
        default_factory=lambda: {"omega1_dot_rw_psd": 10.0, "omega_delta_rw_psd": 1.0}
    )
    linearisation: str = "midpoint"
    relinearise_passes: int = 1
    relinearise_tol: float | None = None
    relinearise_at: str = "filtered"
    relinearise_method: str = "fixed_point"
    nees_confidence: float = 0.95
    nees_exclude: tuple[str, ...] | None = None
    metric_prefix: str = "fusion"
    tach_model: str = "continuous"
    heading_column: str = "averaged"
    linearisation_noise: str = "none"
    error_states: tuple[str, ...] = ()
    gyro: str = "heading"
    nis_gate: float = 1.0
    nis_readmit_after: int = 0
    gap_noise: bool = False
    initial_state: str = "log"
    start_position: str = "declared"
    model_check_alpha: float = 0.01
    calibration_passes: int = 2
    still_wheel_rate_rad_s: float | None = None
    gyro_scale_std: float | None = None
    compass_scale_std: float | None = None

    def __post_init__(self) -> None:
        ex = tuple(self.error_states)
        bad = [e for e in ex if e not in FEATURES]
        if bad:
            raise FusionConfigError(f"fusion.error_states: unknown {bad}; expected {FEATURES}")
        object.__setattr__(self, "error_states", ex)
        for name, choices in _CHOICES.items():
            if getattr(self, name) not in choices:
                raise FusionConfigError(
                    f"fusion.{name}: expected one of {choices}, got {getattr(self, name)!r}"
                )
        if self.accel_method is not None and self.accel_method not in ACCEL_METHODS:
            raise FusionConfigError(
                f"fusion.accel_method: expected one of {ACCEL_METHODS}, got {self.accel_method!r}"
            )
        _check_accel_noise(self)
        for name, low in _MIN_INT.items():
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise FusionConfigError(f"fusion.{name}: expected an integer >= {low}, got {v!r}")
        for name, ends in _UNIT_RANGES.items():
            v = getattr(self, name)
            low_ok = v >= 0.0 if ends[0] == "[" else v > 0.0
            high_ok = v <= 1.0 if ends[1] == "]" else v < 1.0
            if not (low_ok and high_ok):
                raise FusionConfigError(
                    f"fusion.{name} must be in {ends[0]}0, 1{ends[1]}, got {v!r}"
                )
        v = self.still_wheel_rate_rad_s
        if v is not None and (isinstance(v, bool) or not math.isfinite(float(v)) or v < 0):
            raise FusionConfigError(
                f"fusion.still_wheel_rate_rad_s: expected null or a finite number >= 0, got {v!r}"
            )
        for name in ("gyro_scale_std", "compass_scale_std"):
            g = getattr(self, name)
            if g is not None and (isinstance(g, bool) or not math.isfinite(float(g)) or g <= 0):
                raise FusionConfigError(
                    f"fusion.{name}: expected null or a finite number > 0, got {g!r}"
                )
        if self.initial_state == "declared" and self.initial_pose is None:
            raise FusionConfigError("fusion.initial_state 'declared' needs initial_pose")
        tol = self.relinearise_tol
        if tol is not None and (isinstance(tol, bool) or not (float(tol) > 0.0)
                                or not math.isfinite(float(tol))):  # fmt: skip
            raise FusionConfigError(
                f"fusion.relinearise_tol: expected a finite number > 0 or null, got {tol!r}"
            )
        object.__setattr__(self, "estimators", check_estimators(self.estimators))
        self._check_tuples()

    def _check_tuples(self) -> None:
        """``nees_exclude``, ``initial_pose``, ``initial_velocity``: known, finite, tuples."""
        if self.nees_exclude is not None:
            ex = tuple(self.nees_exclude)
            bad = [e for e in ex if e not in NEES_COORDS]
            if bad:
                raise FusionConfigError(
                    f"fusion.nees_exclude: unknown coordinates {bad}; expected {NEES_COORDS}"
                )
            object.__setattr__(self, "nees_exclude", ex)
        for name, k in (("initial_pose", 3), ("initial_velocity", 2)):
            v = getattr(self, name)
            if v is not None:
                if len(v) != k or not all(math.isfinite(float(x)) for x in v):
                    raise FusionConfigError(
                        f"fusion.{name}: expected {k} finite numbers, got {v!r}"
                    )
                object.__setattr__(self, name, tuple(float(x) for x in v))

    @classmethod
    def from_dict(cls, d: Mapping | None) -> FusionConfig:
        """Build from a mapping; unknown keys raise naming them."""
        d = dict(d or {})
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise FusionConfigError(
                f"fusion: unknown setting(s) {unknown}; expected a subset of {sorted(known)}"
            )
        for key in (
            "estimators",
            "nees_exclude",
            "initial_pose",
            "initial_velocity",
            "error_states",
        ):
            if d.get(key) is not None:
                d[key] = tuple(d[key])
        return cls(**d)

    def to_dict(self) -> dict:
        """Plain-dict form (JSON-able)."""
        d = asdict(self)
        d["estimators"] = list(self.estimators)
        d["error_states"] = list(self.error_states)
        for key in ("nees_exclude", "initial_pose", "initial_velocity"):
            if d[key] is not None:
                d[key] = list(d[key])
        return d


@dataclass
class ErrorStateProblem:
    """Everything the error-state filter needs, on the navigation grid.

    Attributes
    ----------
    t : ndarray, shape (N,)
    a_values : ndarray, shape (N, nnz)
        A(t_k) on ``model.pattern`` (:data:`carfuse.fusion.error_model.A_PATTERN` for
        the paper's model).
    S : ndarray, shape (n, n)
        Continuous process noise Σ₁.
    qd_add : ndarray, shape (N−1, n)
        Extra discrete process noise per interval (diagonal).
    C : ndarray, shape (m, n)
    r_diag : ndarray, shape (m,) or (N, m)
    Y : ndarray, shape (N, m)
        Measurements (46)–(48) (and the optional rows), NaN at gaps.
    x0 : ndarray, shape (n,)
    P0 : ndarray, shape (n, n)
    odometry_model : {"continuous", "ar1_linear"}
        δω₁ model of the propagation (:func:`carfuse.fusion.cdkf.run_cdkf`).
    model : ErrorStateModel
        States, A's pattern and measurement names.
    leapfrog : (theta_c, (r_x, r_y)) or None
        Set when the accelerometer was mechanised by the leapfrog: the heading it
        rotated by [rad], shape (N,), and the white variances per sample of its two
        axes [(m/s²)²]; the filters then propagate by :meth:`discrete`.
    sampled_accel : (theta_c, (r_x, r_y), tach, heading_path) or None
        Set with ``accel_noise: sampled`` (the model's ``accel_sampled`` states): as
        ``leapfrog``, for :func:`carfuse.fusion.sampled_accel.sampled_accel_block`;
        ``tach`` (β, q, path) with ``tach_model: sampled``, ``heading_path`` (ω₁, δ,
        θ_o, vehicle) with ``heading_column: exact`` (else None).
    relinearise_passes_used : int
        How many times A(t) was relinearised (``FusionConfig.relinearise_tol``).
    """

    t: np.ndarray
    a_values: np.ndarray
    S: np.ndarray
    qd_add: np.ndarray
    C: np.ndarray
    r_diag: np.ndarray
    Y: np.ndarray
    x0: np.ndarray
    P0: np.ndarray
    odometry_model: str = "continuous"
    model: ErrorStateModel = field(default_factory=build_model)
    leapfrog: tuple | None = None
    sampled_accel: tuple | None = None
    relinearise_passes_used: int = 0

    @property
    def n(self) -> int:
        """Number of error states."""
        return self.model.n

    def dense_A(self) -> np.ndarray:
        """A(t_k), shape (N, n, n)."""
        return self.model.dense(self.a_values)

    def discrete(self, average: bool = True) -> tuple[np.ndarray, np.ndarray] | None:
        """F_k, Q_k, shape (N−1, n, n), of a leapfrog-mechanised problem (else None).

        The continuous model's discretisation (the closed form of
        :func:`carfuse.fusion.cdkf.discretize_error_model_sequence`, which takes every
        model :mod:`carfuse.fusion.error_model` assembles), its accelerometer block
        replaced by the leapfrog's exact one (:func:`carfuse.fusion.leapfrog.accel_block`),
        then ``qd_add`` on the diagonal.
        """
        if self.sampled_accel is not None:
            return _sampled_discrete(self, average)
        if self.leapfrog is None:
            return None
        A = self.dense_A()
        F, Q = discretize_error_model_sequence(
            self.t, self.a_values, self.S, None, average, self.odometry_model, self.model.pattern
        )
        theta_c, r_xy = self.leapfrog
        accel_block(F, Q, self.t, A, theta_c, r_xy, (IX_A, IY_A), (IVX, IVY))
        idx = np.arange(self.model.n)
        Q[:, idx, idx] += self.qd_add
        return F, Q


def accel_step_noise(nav: NavSolution, noise: NoiseModel) -> np.ndarray:
    """Per-interval velocity-error variance of a jumping specific force, shape (N−1, 2).

    See the module docstring: :math:`q_k = \\max(0, e_k^2 - 5 r)\\,h_k^2/12` on each
    navigation axis with :math:`e_k = Δ_k − (Δ_{k−1} + Δ_{k+1})/2`.
    """
    c, s = np.cos(nav.theta_c), np.sin(nav.theta_c)
    an = np.column_stack([c * nav.ax_m - s * nav.ay_m, s * nav.ax_m + c * nav.ay_m])  # (21)
    d = np.diff(an, axis=0)
    h = np.diff(nav.t)
    if d.shape[0] < 3:
        return np.zeros_like(d)
    nb = np.empty_like(d)
    nb[1:-1] = 0.5 * (d[:-2] + d[2:])
    nb[0] = d[1]
    nb[-1] = d[-2]
    e = d - nb
    # a jump J in interval k also gives e = −J/2 in its neighbours: keep local maxima only
    a = np.abs(e)
    left = np.vstack([np.zeros((1, 2)), a[:-1]])
    right = np.vstack([a[1:], np.zeros((1, 2))])
    e = np.where((a >= left) & (a >= right), e, 0.0)
    r = noise.accel_white
    return np.maximum(0.0, e**2 - 5.0 * r) * (h**2)[:, None] / 12.0


#: Columns of A evaluated at the midpoint heading by ``linearisation: split``: the
#: navigation headings (the other columns are sensor errors, or constant).
_HEADING_STATES = ("dtheta_o", "dtheta_c")


def split_linearisation_points(nav: NavSolution, model: ErrorStateModel, dx_lin) -> tuple:
    r"""The two linearisation points of ``linearisation: split``: (heading columns, others).

    Each rate of (40)–(41), (28)–(29) is :math:`f(u, θ)` of a measured input u (ω₁, δ,
    a) and a heading θ (θ_o, θ_c); its error, measured minus true, splits exactly as

    .. math::

        f(u_m, θ_m) - f(u, θ) = [f(u_m, θ_m) - f(u_m, θ)] + [f(u_m, θ) - f(u, θ)].

    The first bracket is the secant in θ at the *measured* input, i.e.
    :math:`∂f/∂θ` at :math:`(u_m, θ_m - δθ/2)` to third order; the second is linear in
    the sensor error for ω₁ and a (exact at the *true* heading :math:`θ_m - δθ`), and
    its secant at the midpoint input for δ. With the midpoint point of ``midpoint``
    instead, an error δω₁ that the filter has not resolved leaves the product
    :math:`\tfrac12 r \sin θ\, (δω_1 - δ\hat ω_1)\, δθ_o` in the position rates
    (second order, of a sensor error the filter cannot know well: the tachometer's
    AR(1) noise); here the residual is :math:`r \sin θ\, δω_1 (δθ_o - δ\hat θ_o)`, of
    the well-determined heading. ``dx_lin`` is the previous pass's estimate, shape
    (N, n); the points are dicts as :func:`_linearisation_point`'s.
    """
    x = np.asarray(dx_lin, float)
    mid = _linearisation_point(nav, model, dx_lin)
    heading = {**mid, "omega_m": nav.omega_m, "delta_m": nav.delta_m,
               "ax_m": nav.ax_m, "ay_m": nav.ay_m}  # fmt: skip
    sensor = {**mid, "theta_o": nav.theta_o - x[:, 2], "theta_c": nav.theta_c - x[:, 10],
              "omega_m": nav.omega_m, "ax_m": nav.ax_m, "ay_m": nav.ay_m}  # fmt: skip
    return heading, sensor


def _a_values_at(nav, model, vehicle, noise, cfg: FusionConfig, dx_lin) -> np.ndarray:
    """A(t)'s values on ``model.pattern`` at the linearisation of ``cfg``, shape (N, nnz)."""
    if cfg.linearisation != "split" or dx_lin is None:
        return model.a_values(vehicle, _linearisation_point(nav, model, dx_lin), noise.betas)
    heading, sensor = split_linearisation_points(nav, model, dx_lin)
    cols = {model.index[s] for s in _HEADING_STATES if s in model.index}
    at_heading = np.array([c in cols for _, c in model.pattern])
    return np.where(
        at_heading[None, :],
        model.a_values(vehicle, heading, noise.betas),
        model.a_values(vehicle, sensor, noise.betas),
    )


def _linearisation_point(nav: NavSolution, model: ErrorStateModel, dx_lin) -> dict:
    """Where A is evaluated: the navigation, or the midpoint ``nav − δX̂/2`` (see below)."""
    N = nav.t.size
    if dx_lin is None:
        h = np.zeros((N, model.n))
    else:
        h = 0.5 * np.asarray(dx_lin, float)
        if h.shape != (N, model.n):
            raise FusionInputError(
                f"build_error_problem: dx_lin must have shape {(N, model.n)}, got {h.shape}"
            )
    ix = model.index
    omega = nav.omega_m - h[:, 3]
    delta = nav.delta_m
    if "dscale" in ix:
        omega = omega - h[:, ix["dscale"]] * nav.omega_m
    if "ddelta_off" in ix:
        delta = delta - h[:, ix["ddelta_off"]]
    if "ddelta_gain" in ix:
        delta = delta - h[:, ix["ddelta_gain"]] * nav.delta_m
    extra = {}
    if "dsg" in ix:  # the gyro's rate, the derivative of the heading it integrates
        wz = np.gradient(nav.theta_g, nav.t) if nav.t.size > 1 else np.zeros(N)
        extra["omega_z"] = wz - h[:, ix["dbg"]] - h[:, ix["dsg"]] * wz
    if "dsc" in ix:  # the compass heading's rate
        wc = np.gradient(nav.theta_c, nav.t) if nav.t.size > 1 else np.zeros(N)
        extra["omega_c"] = wc - h[:, ix["dsc"]] * wc
    return extra | {
        "theta_o": nav.theta_o - h[:, 2],
        "omega_m": omega,
        "delta_m": delta,
        "theta_c": nav.theta_c - h[:, 10],
        "ax_m": nav.ax_m - h[:, 8],
        "ay_m": nav.ay_m - h[:, 9],
    }


def _covariances(noise: NoiseModel, model: ErrorStateModel):
    """Σ₁ (11), the diagonal of R₂ (12) and P₀ of the assembled model.

    Paper states: q of δω₁ (43), δa_x, δa_y (34)–(35), δθ_c (45) and the accelerometer's
    white noise as a white acceleration on δV (see :class:`NoiseModel`); R₂ of y₁, y₂
    the regulariser ``r_position_m²`` plus the sampled-noise jitter
    (:meth:`NoiseModel.position_meas_var`), of y₃ the compass's white part plus
    ``r_heading_rad²``. P₀: δX_o and δX_a start equal (both sources start from the same
    known or assumed pose), so their prior is fully correlated: the prior of a wrong
    initial position lies in the unobservable direction e(δX_o) + e(δX_a). Extra
    states: their declared priors and drifts (``NoiseModel.extra_*``); the gyro heading
    θ_g carries the gyro's white part (PSD = white variance · T) and its bias's random
    walk; its row y = θ_o − θ_g has the regulariser ``r_heading_rad²``.
    """
    n, ix = model.n, model.index
    S = np.zeros((n, n))
    for role, i in (("tachometer", 3), ("accel_x", 8), ("accel_y", 9), ("compass", 10)):
        S[i, i] = noise.q(role)
    S[IVX, IVX] = S[IVY, IVY] = noise.velocity_white_psd()
    P = np.zeros((n, n))
    p2 = noise.init_position_std_m**2
    for i, j in ((0, 4), (1, 5)):
        P[i, i] = P[j, j] = P[i, j] = P[j, i] = p2
    P[2, 2] = noise.init_heading_std_rad**2
    P[IVX, IVX] = P[IVY, IVY] = noise.init_velocity_std_mps**2
    for role, i in (("tachometer", 3), ("accel_x", 8), ("accel_y", 9), ("compass", 10)):
        P[i, i] = noise.initial_var(role)
    r = [noise.position_meas_var(), noise.position_meas_var(), noise.heading_meas_var()]
    for name in ("dscale", "ddelta_off", "ddelta_gain"):
        if name in ix:
            std, psd = noise.extra_prior(name)
            P[ix[name], ix[name]], S[ix[name], ix[name]] = std * std, psd
    if "gyro_z" in model.features:
        if "gyro_z" not in noise.errors:
            raise FusionConfigError("fusion.error_states: gyro_z needs the gyro's noise model")
        ig, ib = ix["dtheta_g"], ix["dbg"]
        S[ig, ig] = noise.white("gyro_z") * noise.sample_time_s
        S[ib, ib] = noise.q("gyro_z")
        P[ig, ig] = noise.init_heading_std_rad**2
        P[ib, ib] = noise.initial_var("gyro_z")
        r.append(noise.r_heading_rad**2)
    return S, np.asarray(r), noise.initial_cov_check(P)


def build_error_problem(
    nav: NavSolution,
    vehicle: VehicleParams,
    noise: NoiseModel,
    cfg: FusionConfig,
    dx_lin: np.ndarray | None = None,
    model: ErrorStateModel | None = None,
) -> ErrorStateProblem:
    """Assemble A(t), Σ₁, C, R₂, y, x₀, P₀ of (49)–(50) along a navigation solution.

    Parameters
    ----------
    nav : NavSolution
    vehicle : VehicleParams
    noise : NoiseModel
    cfg : FusionConfig
    dx_lin : ndarray, shape (N, n), optional
        An estimate of the error state. When given, A is evaluated at the midpoint
        ``nav − dx_lin/2`` between the navigation solution and the estimated truth
        (θ_o, ω₁, δ, θ_c, a_x, a_y): the Jacobian at the midpoint is the secant of
        ``f(nav) − f(nav − δX)`` to second order, so the linearisation error of
        (40)–(41), (28)–(29) drops from O(δ²) to O(δ³). Without it, A is taken along
        the navigation solution itself (the paper).
    model : ErrorStateModel, optional
        The assembled model (default: the paper's 11 states).
    """
    model = build_model() if model is None else model
    vals = _a_values_at(nav, model, vehicle, noise, cfg, dx_lin)
    N = nav.t.size
    qd = np.zeros((max(N - 1, 1), model.n))
    if cfg.accel_step_noise and N > 1:
        q = accel_step_noise(nav, noise)
        qd[:, IVX] = q[:, 0]
        qd[:, IVY] = q[:, 1]
    S, r_diag, P0 = _covariances(noise, model)
    _gyro_covariances(S, P0, noise, model)
    for state, std in (("dsg", cfg.gyro_scale_std), ("dsc", cfg.compass_scale_std)):
        if state in model.index:  # random constants with their declared priors
            if std is None:
                key = "gyro_scale_std" if state == "dsg" else "compass_scale_std"
                raise FusionConfigError(f"fusion.error_states: {state} needs {key}")
            P0[model.index[state], model.index[state]] = float(std) ** 2
    if cfg.gap_noise:
        _gap_noise(nav, model, qd)
    Y = nav.measurements()
    if "gyro_z" in model.features:
        if nav.theta_g is None:
            raise FusionInputError("fusion.error_states: gyro_z needs the 'gyro_z' signal")
        y4 = wrap_angle(nav.theta_o - nav.theta_g)
        Y = np.column_stack([Y, np.where(nav.gaps.get("gyro_z", False), np.nan, y4)])
    if "gnss" in model.features:
        if nav.gnss is None:
            raise FusionInputError("fusion.error_states: gnss needs 'gnss_x', 'gnss_y' signals")
        gx, gy, gv = nav.gnss
        Y = np.column_stack([Y, nav.x_o - gx, nav.y_o - gy])
        r_diag = np.column_stack([np.broadcast_to(r_diag, (N, r_diag.size)), gv, gv])
    leap = None
    if nav.accel_method == "leapfrog":
        # the leapfrog's block replaces the continuous white acceleration, and the
        # position rows see δX_a itself: R₂ of y₁, y₂ is the regulariser alone
        leap = (nav.theta_c, (noise.white("accel_x"), noise.white("accel_y")))
        S[IVX, IVX] = S[IVY, IVY] = 0.0
        r_diag = np.array(r_diag, float)
        r_diag[..., :2] = noise.r_position_m**2
    sampled = None
    odometry_model = cfg.tach_model
    if set(_SAMPLED_FEATURE.values()) & set(model.features):
        sampled = _sampled_accel_setup(nav, noise, model, S, r_diag)
        r_diag = sampled[2]
        P0 = sampled_prior(P0, nav.theta_c[0], sampled[1], *_sampled_states(model))
        tach = None
        if "tach_spline" in model.features:  # δω₁ is the tachometer kernel's output
            path = _step_path(nav, model, vehicle, cfg, dx_lin)
            tach = (noise.beta("tachometer"), noise.q("tachometer"), path)
            S[IW, IW] = 0.0
            h0 = float(nav.t[1] - nav.t[0]) if nav.t.size > 1 else noise.sample_time_s
            P0 = sampled_tach_prior(P0, *tach[:2], h0, IW, _tach_states(model))
            odometry_model = "continuous"  # the closed form's part; the kernel is F, Q
        hc = _step_path(nav, model, vehicle, cfg, dx_lin) if cfg.heading_column == "exact" else None
        sampled = (*sampled[:2], tach, hc)
    return ErrorStateProblem(
        leapfrog=leap,
        sampled_accel=sampled,
        t=nav.t,
        a_values=vals,
        S=S,
        qd_add=qd,
        C=model.measurement_matrix(),
        r_diag=r_diag,
        Y=Y,
        x0=np.zeros(model.n),
        P0=P0,
        odometry_model=odometry_model,
        model=model,
    )


def _step_path(nav: NavSolution, model: ErrorStateModel, vehicle, cfg: FusionConfig, dx_lin):
    """``(ω₁, δ, θ_o, vehicle)`` at the samples, the path along which the within-step
    variation of the odometry's coefficients is taken: the navigation's, or with
    ``heading_column: exact`` the linearisation point's (FusionConfig)."""
    if cfg.heading_column != "exact":
        return nav.omega_m, nav.delta_m, nav.theta_o, vehicle
    pt = _linearisation_point(nav, model, dx_lin)
    return pt["omega_m"], pt["delta_m"], pt["theta_o"], vehicle


def _gap_noise(nav: NavSolution, model: ErrorStateModel, qd: np.ndarray) -> None:
    r"""Discrete process noise of the odometry across gaps of its inputs, in place.

    Across a gap the navigation integrates the inputs interpolated over it
    (:mod:`carfuse.fusion.navigation`), which the error model (a continuous-time
    process of the sensors' noise) does not describe: the robot may have turned and
    moved in any way. A gap is a run of consecutive intervals that touch a gapped sample
    of the heading's inputs (the gyro with ``gyro_heading``, else the tachometer or the
    potentiometer), of total duration H; over it δθ_o gets the variance
    :math:`\min((\bar ω H)^2, π^2/3)` (:math:`\bar ω` the RMS heading rate of the
    odometry over the ungapped intervals: a turn at that rate for the whole gap; π²/3
    that of an angle uniform on the circle), spread over the gap's intervals in
    proportion to their :math:`h_k` (the grid holds samples inside a gap, and a
    per-interval :math:`(\bar ω h_k)^2` would shrink the gap's variance by the number of
    its intervals: DS2's 26 s hole, 1100 intervals, got a heading std of 0.4 rad where
    θ_o − θ_c jumped by 2.4 rad). Likewise δX_o and δY_o get :math:`(\bar v H)^2` over a
    gap of the tachometer (:math:`\bar v` the RMS odometry speed). Nothing is added
    without gaps (simulated logs).
    """
    if not nav.gaps or nav.t.size < 2:
        return
    h = np.diff(nav.t)

    def gapped(*names):
        out = np.zeros(h.size, bool)
        for n in names:
            g = nav.gaps.get(n)
            if g is not None:
                out |= g[:-1] | g[1:]
        return out

    head = gapped("gyro_z") if model.gyro_heading else gapped("tachometer", "potentiometer")
    tach = gapped("tachometer")
    ok = ~(head | tach)
    if not (head.any() or tach.any()) or not ok.any():
        return
    w = np.diff(nav.theta_o)[ok] / h[ok]
    v = np.hypot(np.diff(nav.x_o)[ok], np.diff(nav.y_o)[ok]) / h[ok]
    w_rms, v_rms = float(np.sqrt(np.mean(w * w))), float(np.sqrt(np.mean(v * v)))
    qd[head, ITH_O] += _spread_over_gaps(
        head, h, lambda H: np.minimum((w_rms * H) ** 2, np.pi**2 / 3.0)
    )
    q_pos = _spread_over_gaps(tach, h, lambda H: (v_rms * H) ** 2)
    qd[tach, IX_O] += q_pos
    qd[tach, IY_O] += q_pos


def _spread_over_gaps(mask: np.ndarray, h: np.ndarray, total) -> np.ndarray:
    """Per masked interval, ``total(H)·h_k/H`` of the run of masked intervals it is in
    (H the run's duration), shape (mask.sum(),)."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return np.zeros(0)
    run = np.concatenate([[0], np.cumsum(np.diff(idx) > 1)])  # run number of each interval
    H = np.bincount(run, weights=h[idx])
    return total(H)[run] * h[idx] / H[run]


def _gyro_covariances(S: np.ndarray, P0: np.ndarray, noise: NoiseModel, model) -> None:
    """Σ₁ and P₀ entries of the gyro heading (``gyro_heading``), in place.

    δθ̇_o = δb_g + w_g: the gyro's white part drives δθ_o (PSD = per-sample variance · T,
    as for θ_g of ``gyro_z``), the bias δb_g is its error model's correlated part (a
    random walk: q) with the prior :meth:`NoiseModel.gyro_bias_var` (declared turn-on
    bias, else the model's). The same prior is used by ``gyro_z``.
    """
    if not set(model.features) & {"gyro_z", "gyro_heading"}:
        return
    if "gyro_z" not in noise.errors:
        raise FusionConfigError("fusion: the gyro's error states need the gyro's noise model")
    ib = model.index["dbg"]
    P0[ib, :] = P0[:, ib] = 0.0
    P0[ib, ib] = noise.gyro_bias_var()
    if model.gyro_heading:
        S[ITH_O, ITH_O] = noise.white("gyro_z") * noise.sample_time_s
        S[ib, ib] = noise.q("gyro_z")


def true_error_states(
    nav: NavSolution, signals: Mapping[str, pd.DataFrame], model: ErrorStateModel | None = None
) -> np.ndarray | None:
    """The true error state δX (measured − true) on the navigation grid, shape (N, n).

    Needs ``truth_x, truth_y, truth_theta, truth_omega1, truth_vx, truth_vy,
    truth_accel_x, truth_accel_y``; returns None when any is missing. States whose truth
    a log does not define (the wheel scale and steering errors, the gyro bias: they
    are split out of the sensors' total errors only by the model) are NaN, and δω₁
    too when the wheel scale is modelled (it is then the total minus the scale's part).
    """
    tr = aligned_error_truth(signals, nav.t)
    return None if tr is None else true_error_states_aligned(nav, tr, model)


def aligned_error_truth(signals: Mapping[str, pd.DataFrame], t: np.ndarray) -> dict | None:
    """The truth signals :func:`true_error_states` needs, on the grid ``t`` (heading
    unwrapped), or None when one is missing; dict of ndarray, shape (N,)."""
    if any(k not in signals for k in _TRUTH_ERR):
        return None
    sig = dict(signals)
    sig["_grid"] = pd.DataFrame({"t": t, "value": np.zeros_like(t)})
    return align_signals(sig, _TRUTH_ERR, "_grid", unwrap=("truth_theta",))[1]


def true_error_states_aligned(
    nav: NavSolution, tr: Mapping[str, np.ndarray], model: ErrorStateModel | None = None
) -> np.ndarray:
    """:func:`true_error_states` from the truth on ``nav``'s grid (:func:`aligned_error_truth`:
    the same for every run of a Monte-Carlo shard), shape (N, n)."""
    model = build_model() if model is None else model
    th = tr["truth_theta"]
    c, s = np.cos(th), np.sin(th)
    vxn = c * tr["truth_vx"] - s * tr["truth_vy"]
    vyn = s * tr["truth_vx"] + c * tr["truth_vy"]
    if nav.accel_method == "leapfrog" and nav.t.size > 1:
        # the leapfrog's δV_{k-1/2} is the error of the velocity that moved X_a from
        # t_{k-1} to t_k: its truth is the true position's secant over that step
        h = np.diff(nav.t)
        vxn = np.concatenate([vxn[:1], np.diff(tr["truth_x"]) / h])
        vyn = np.concatenate([vyn[:1], np.diff(tr["truth_y"]) / h])
    out = np.full((nav.t.size, model.n), np.nan)
    out[:, :N_STATES] = np.column_stack(
        [
            nav.x_o - tr["truth_x"],
            nav.y_o - tr["truth_y"],
            wrap_angle(nav.theta_o - th),
            nav.omega_m - tr["truth_omega1"],
            nav.x_a - tr["truth_x"],
            nav.y_a - tr["truth_y"],
            nav.vx_a - vxn,
            nav.vy_a - vyn,
            nav.ax_m - tr["truth_accel_x"],
            nav.ay_m - tr["truth_accel_y"],
            wrap_angle(nav.theta_c - th),
        ]
    )
    if "dscale" in model.index:
        out[:, 3] = np.nan
    if "dtheta_cs" in model.index:  # the log defines only the sum δθ_c + δθ_cs
        out[:, 10] = np.nan
    if "dtheta_g" in model.index and nav.theta_g is not None:
        out[:, model.index["dtheta_g"]] = wrap_angle(nav.theta_g - th)
    return out


def run_full_filter(
    problem: ErrorStateProblem,
    cfg: FusionConfig,
    store: bool = True,
    store_q: bool = False,
    out: KFResult | None = None,
) -> KFResult:
    """The continuous–discrete filter on the full error model, every measurement NIS-gated.

    ``store``: keep every P and F (the smoother, the NEES); ``store_q``: every Q_k too
    (``KFResult.Q``, for :func:`run_observable_filter` on the same problem: 1 kB per
    step of the 11-state model, asked by the Monte-Carlo shard only); ``out``: an
    earlier run whose arrays this one overwrites (:func:`carfuse.fusion.cdkf.run_cdkf`).
    """
    return run_cdkf(
        problem.t,
        problem.a_values,
        problem.model.pattern,
        problem.S,
        problem.C,
        problem.r_diag,
        problem.Y,
        problem.x0,
        problem.P0,
        qd_add=problem.qd_add,
        store_cov=store,
        store_F=store,
        store_Q=store_q,
        average=cfg.average_A,
        odometry_model=problem.odometry_model,
        fq=problem.discrete(cfg.average_A),
        nis_gate=cfg.nis_gate,
        nis_readmit=cfg.nis_readmit_after,
        out=out,
    )


@dataclass
class ObservableFilterResult:
    """Output of :func:`run_observable_filter`.

    Attributes
    ----------
    T : ndarray, shape (11, 11)
        Orthogonal decomposition basis [O, N].
    z1 : ndarray, shape (N, r)
        Filtered observable coordinates Ẑ₁.
    P1 : ndarray, shape (N, r, r)
        Their covariance.
    z2 : ndarray, shape (N, 11 − r)
        Integrated unobservable coordinates Ẑ₂ (A₃ = 0).
    dx : ndarray, shape (N, 11)
        δX̂ = T Z, with δY_o, δY_a recomputed by (64)–(65) if asked.
    a3_max : float
        Largest |A₃| entry along the run (taken as zero by the method).
    a12_max : float
        Largest |Ā₁₂| entry (zero for a valid decomposition).
    kf : KFResult
        The reduced filter's run (NIS).
    """

    T: np.ndarray
    z1: np.ndarray
    P1: np.ndarray
    z2: np.ndarray
    dx: np.ndarray
    a3_max: float
    a12_max: float
    kf: KFResult


def _decomposition(null_basis: np.ndarray) -> np.ndarray:
    """:func:`decomposition_basis` of ``null_basis``, remembered for the last few bases
    (a Monte-Carlo shard asks for the same one every run); a fresh copy."""
    key = (null_basis.shape, null_basis.tobytes())
    T = _DECOMPOSITIONS.get(key)
    if T is None:
        if len(_DECOMPOSITIONS) >= 8:
            _DECOMPOSITIONS.pop(next(iter(_DECOMPOSITIONS)))
        T = _DECOMPOSITIONS[key] = decomposition_basis(null_basis)
    return T.copy()


_DECOMPOSITIONS: dict = {}


def _trapz_cum(t: np.ndarray, f: np.ndarray, f0) -> np.ndarray:
    h = np.diff(t)
    inc = 0.5 * h[:, None] * (f[1:] + f[:-1])
    return np.asarray(f0)[None, :] + np.concatenate([np.zeros((1, f.shape[1])), np.cumsum(inc, 0)])


def _reduced_fq(problem: ErrorStateProblem, O: np.ndarray, cfg: FusionConfig, full_kf=None):
    """F₁ = Oᵀ F O, Q₁ = Oᵀ Q O per interval for a discrete model (leapfrog, or the
    tachometer's AR(1) between samples), else None (the reduced continuous model). F
    maps the unobservable span, the position sums, onto itself, so Oᵀ F N = 0 and this
    is exact.

    ``full_kf``: the full filter's run on this very problem (:func:`run_full_filter`)
    with its F_k and Q_k stored, taken instead of discretising once more (issue 18);
    otherwise, or when it stored no Q, discretised here. They are the same numbers
    (the filter's closed form of the same A, Σ₁ and extra noise, or ``discrete``'s),
    except on an interval where a decay rate β of the model has β h > 1: the filter
    then propagates by the series (:func:`carfuse.fusion.cdkf.run_cdkf`), and the
    reduced model follows the full filter's propagation instead of the closed form's.
    """
    discrete = problem.leapfrog is not None or problem.sampled_accel is not None
    if not discrete and problem.odometry_model == "continuous":
        return None
    N = problem.t.size
    Q = None if full_kf is None else full_kf.Q
    if Q is not None and N > 1 and Q.shape[0] == N - 1 and full_kf.F.shape[0] == N - 1:
        F = full_kf.F
    elif discrete:
        F, Q = problem.discrete(cfg.average_A)
    else:
        F, Q = discretize_error_model_sequence(
            problem.t,
            problem.a_values,
            problem.S,
            problem.qd_add,
            cfg.average_A,
            problem.odometry_model,
            problem.model.pattern,
        )
    return O.T @ F @ O, O.T @ Q @ O


def _recomputed_y(t: np.ndarray, dx: np.ndarray, a_y: np.ndarray) -> np.ndarray:
    """δY_o, δY_a recomputed by (64) = (41), δẎ_o = A₂₃ δθ_o + A₂₄ δω₁ (plus the extra
    states' terms), and (65), δẎ_a = δV_ya; ``a_y`` is A's row of δY_o, shape (N, n)."""
    rate_o = a_y[:, 2] * dx[:, 2] + a_y[:, 3] * dx[:, 3]
    if dx.shape[1] > N_STATES:  # the extra states' terms of (41) (wheel scale, steering)
        rate_o = rate_o + np.einsum("kj,kj->k", a_y[:, N_STATES:], dx[:, N_STATES:])
    ys = _trapz_cum(t, np.column_stack([rate_o, dx[:, IVY]]), dx[0, [1, 5]])
    dx = dx.copy()
    dx[:, 1] = ys[:, 0]
    dx[:, 5] = ys[:, 1]
    return dx


def _reduced_qd(qd_add: np.ndarray, O: np.ndarray) -> np.ndarray:
    """The diagonal of Oᵀ diag(q_k) O per interval, shape (N−1, r), for the extra
    process noise ``qd_add`` (N−1, n); raises if that matrix is not diagonal. All zero
    (the usual case): zero, without the (N−1, r, n) products."""
    if not np.any(qd_add):
        return np.zeros((qd_add.shape[0], O.shape[1]))
    qd1 = (O.T[None, :, :] * qd_add[:, None, :]) @ O  # Oᵀ diag(q_k) O
    r = O.shape[1]
    off = np.max(np.abs(qd1 - np.einsum("kii->ki", qd1)[:, :, None] * np.eye(r)[None]), initial=0.0)
    if off > 1e-12 * max(1e-300, float(np.max(np.abs(qd1)))):
        raise FusionInputError(
            "run_observable_filter: the extra process noise is not diagonal in the decomposed "
            "coordinates; this decomposition basis is not supported"
        )
    return np.einsum("kii->ki", qd1).copy()


def run_observable_filter(
    problem: ErrorStateProblem,
    null_basis: np.ndarray,
    cfg: FusionConfig,
    full_kf: KFResult | None = None,
) -> ObservableFilterResult:
    """The paper's observable-subsystem filter (54)–(65) with a constant T.

    Parameters
    ----------
    problem : ErrorStateProblem
    null_basis : ndarray, shape (11, u)
        Orthonormal basis of the (constant) unobservable subspace.
    cfg : FusionConfig
    full_kf : KFResult, optional
        The full filter's run on ``problem`` with its F_k, Q_k stored
        (:func:`run_full_filter` with ``store_q``): the reduced model's discretisation
        is taken from it (:func:`_reduced_fq`); the same numbers as without it.
    """
    T = _decomposition(np.asarray(null_basis, float))
    n = problem.n
    u = null_basis.shape[1]
    r = n - u
    O, Nb = T[:, :r], T[:, r:]
    A = problem.dense_A()
    # Tᵀ A T per step by two matmuls (a 3-operand einsum loops over all n⁴ products)
    AT = A @ T
    A1 = O.T @ AT[:, :, :r]  # Oᵀ A O  (62)
    a12_max = float(np.max(np.abs(O.T @ AT[:, :, r:])))
    A2 = Nb.T @ AT[:, :, :r]
    a3_max = float(np.max(np.abs(Nb.T @ AT[:, :, r:])))
    a_y = A[:, 1, :].copy()  # the row of (41) that (64) needs; A itself is freed below
    del A, AT  # (N, n, n) each: not held through the filter run (peak memory)
    # A₁'s structural non-zeros in row-major order (one pass over A1, not one per entry)
    pi, pj = np.nonzero(np.any(A1 != 0.0, axis=0))
    pat = list(zip(pi.tolist(), pj.tolist(), strict=True))
    vals = np.ascontiguousarray(A1[:, pi, pj])
    del A1
    S1 = O.T @ problem.S @ O
    qd1 = _reduced_qd(problem.qd_add, O)
    C1 = problem.C @ O  # (63)
    fq = _reduced_fq(problem, O, cfg, full_kf)
    kf = run_cdkf(
        problem.t,
        vals,
        pat,
        S1,
        C1,
        problem.r_diag,
        problem.Y,
        O.T @ problem.x0,
        O.T @ problem.P0 @ O,
        qd_add=qd1,
        store_cov=True,
        store_F=False,
        average=cfg.average_A,
        fq=fq,
    )
    z1 = kf.x_filt
    # Ż₂ = A₂ Ẑ₁ + A₃ Z₂ with A₃ taken as zero (the paper), integrated by the trapezoid
    z2 = _trapz_cum(problem.t, np.einsum("kij,kj->ki", A2, z1), Nb.T @ problem.x0)
    dx = z1 @ O.T + z2 @ Nb.T  # X = T Z
    if cfg.observable_recompute_y:
        dx = _recomputed_y(problem.t, dx, a_y)
    return ObservableFilterResult(
        T=T,
        z1=z1,
        P1=kf.P_filt,
        z2=z2,
        dx=dx,
        a3_max=a3_max,
        a12_max=a12_max,
        kf=kf,
    )


#: Coordinates of the NEES: Z = Tᵀ δX with SPEC §8's T (observable part, then the sums).
NEES_COORDS: tuple[str, ...] = (
    "dX_o-dX_a",
    "dY_o-dY_a",
    "dtheta_o",
    "domega1",
    "dVx_a",
    "dVy_a",
    "dax",
    "day",
    "dtheta_c",
    "dX_o+dX_a",
    "dY_o+dY_a",
)


@functools.lru_cache(maxsize=1)
def _spec_basis() -> np.ndarray:
    T = decomposition_basis(spec_null_space())
    T.setflags(write=False)
    return T


def _spec_decomposition() -> np.ndarray:
    """decomposition_basis(spec_null_space()), computed once (a copy)."""
    return _spec_basis().copy()


def nees_coordinates(exclude=(), model: ErrorStateModel | None = None) -> np.ndarray:
    """Columns of T = [O, N] (SPEC §8's null space) for the NEES coordinates kept, shape (n, k).

    Column order follows :data:`NEES_COORDS` (a test checks that
    :func:`decomposition_basis` of SPEC's null space gives exactly these directions),
    then the extra states of ``model`` (unit vectors, named by state).
    """
    model = build_model() if model is None else model
    T = np.zeros((model.n, model.n))
    T[:N_STATES, :N_STATES] = _spec_decomposition()
    T[N_STATES:, N_STATES:] = np.eye(model.n - N_STATES)
    names = nees_coordinate_names(model)
    return T[:, [i for i, c in enumerate(names) if c not in exclude]]


def nees_coordinate_names(model: ErrorStateModel | None = None) -> tuple[str, ...]:
    """Names of the NEES coordinates of ``model``: :data:`NEES_COORDS`, then its extra states."""
    model = build_model() if model is None else model
    return NEES_COORDS + model.states[N_STATES:]


def in_band_fraction(values, dof, confidence: float = 0.95, n_runs: int = 1) -> float:
    """Fraction of the steps with dof > 0 whose value lies inside the χ² band."""
    values = np.asarray(values, float)
    dof = np.asarray(dof)
    ok = (dof > 0) & np.isfinite(values)
    if not ok.any():
        return float("nan")
    lo, hi = chi2_band(dof[ok], confidence, n_runs)
    v = values[ok]
    return float(np.mean((v >= lo) & (v <= hi)))


def trajectory_metrics(df: pd.DataFrame, name: str, prefix: str = "fusion") -> dict[str, float]:
    """Max and RMS position and heading errors of one estimate against the truth.

    Position metrics when ``x`` is finite, heading metrics when ``theta`` is; keys
    ``<prefix>.<name>.pos_err_{x,y}_{max,rms}_m`` and ``.heading_err_{max,rms}_rad``.
    """
    if "truth_x" not in df:
        return {}
    est = {k: df[k].to_numpy(float) for k in ("x", "y", "theta")}
    truth = {k: df[f"truth_{k}"].to_numpy(float) for k in ("x", "y", "theta")}
    return trajectory_metrics_arrays(est, truth, name, prefix)


def trajectory_metrics_arrays(
    est: Mapping[str, np.ndarray], truth: Mapping[str, np.ndarray], name: str, prefix: str
) -> dict[str, float]:
    """:func:`trajectory_metrics` of arrays: ``est`` has ``x, y, theta``, ``truth`` has
    ``x, y, theta`` (or ``truth_x, …``), all shape (N,) [m, m, rad]. Samples without a
    reference (NaN truth: inside a gap of the reference) are not scored."""
    out: dict[str, float] = {}

    def tru(k):
        return truth[k] if k in truth else truth[f"truth_{k}"]

    ref = np.logical_and.reduce([np.isfinite(tru(c)) for c in ("x", "y", "theta")])
    for ax in ("x", "y"):
        e = (est[ax] - tru(ax))[ref]
        if e.size and np.all(np.isfinite(e)):
            out[f"{prefix}.{name}.pos_err_{ax}_max_m"] = float(np.max(np.abs(e)))
            out[f"{prefix}.{name}.pos_err_{ax}_rms_m"] = float(np.sqrt(np.mean(e**2)))
    e = wrap_angle(est["theta"] - tru("theta"))[ref]
    if e.size and np.all(np.isfinite(e)):
        out[f"{prefix}.{name}.heading_err_max_rad"] = float(np.max(np.abs(e)))
        out[f"{prefix}.{name}.heading_err_rms_rad"] = float(np.sqrt(np.mean(e**2)))
    return out


def ukf_noise_from(
    noise: NoiseModel, model: Mapping[str, float], pot_white_var: float = 1e-8
) -> dict:
    """The noise mapping of :func:`carfuse.fusion.ukf.run_ukf` read from the SensorErrors.

    Continuous parameters are passed as they are (β, q): no AR(1) round trip.
    """
    out = {
        "tachometer": {
            "beta_per_s": noise.beta("tachometer"),
            "q_continuous": noise.q("tachometer"),
        },
        "compass": {"beta_per_s": noise.beta("compass"), "q_continuous": noise.q("compass")},
        "potentiometer": {"white_var": pot_white_var},
        "model": dict(model),
    }
    if noise.white("compass") > 0:
        out["compass"]["white_var"] = noise.white("compass")
    for k in ("accel_x", "accel_y"):
        out[k] = {
            "white_var": max(noise.white(k), 1e-12),
            "q_continuous": noise.q(k),
            "bias0_var": max(noise.initial_var(k), 1e-12),
            "T_s": noise.sample_time_s,
        }
    return out


#: The signals each estimator integrates: its estimate inside a gap of one of them is
#: a prediction (navigation through interpolated inputs, no filter update).
GAP_SIGNALS = {
    "odometry": ("tachometer", "potentiometer"),
    "accelerometer": ("accel_x", "accel_y", "compass"),
    "compass": ("compass",),
}


def _mark_gaps(est: dict[str, pd.DataFrame], nav: NavSolution) -> None:
    """Add a boolean column ``gap`` to every estimate: True at the grid points inside a
    gap of a signal the estimator uses (:data:`GAP_SIGNALS`; the filters use all)."""
    n = len(nav.t)
    every = tuple(nav.gaps)
    for name, df in est.items():
        used = GAP_SIGNALS.get(name, every)
        mask = np.zeros(n, bool)
        for sig in used:
            if sig in nav.gaps and len(nav.gaps[sig]) == n:
                mask |= np.asarray(nav.gaps[sig], bool)
        if len(df) == n:
            df["gap"] = mask


def _frame(t, x, y, theta, truth) -> pd.DataFrame:
    d = {"t": t, "x": x, "y": y, "theta": theta}
    if truth is not None:
        d.update(truth)
    return pd.DataFrame(d)


def _initial_conditions(signals, cfg: FusionConfig):
    """Initial pose and velocity of the navigations (``initial_state``; see FusionConfig).

    ``log``: the declared position (``initial_pose[:2]``, else the origin of the log's
    frame), the compass's first heading, the wheels' first speed along that heading
    (through (1)–(2) with the first steering sample); ``truth``: the truth's first
    sample (simulated logs only, for comparisons); ``declared``: ``initial_pose`` and
    ``initial_velocity`` as given.
    """
    pose0, vel0 = cfg.initial_pose, cfg.initial_velocity
    if cfg.initial_state == "declared":
        return pose0, vel0
    if cfg.initial_state == "log":
        return None, None  # resolved by _navigate from the sensors
    has = all(k in signals for k in ("truth_x", "truth_y", "truth_theta"))
    if pose0 is None and has:
        pose0 = tuple(
            float(signals[k]["value"].iloc[0]) for k in ("truth_x", "truth_y", "truth_theta")
        )
    if vel0 is None and has and all(k in signals for k in ("truth_vx", "truth_vy")):
        th = float(signals["truth_theta"]["value"].iloc[0])
        vx = float(signals["truth_vx"]["value"].iloc[0])
        vy = float(signals["truth_vy"]["value"].iloc[0])
        vel0 = (math.cos(th) * vx - math.sin(th) * vy, math.sin(th) * vx + math.cos(th) * vy)
    return pose0, vel0


def _prefilter_fn(cfg: FusionConfig):
    if cfg.prefilter is None:
        return None
    from carfuse.fusion.prefilter import PrefilterConfig, prefilter_accel

    pcfg = PrefilterConfig.from_dict(cfg.prefilter)
    return lambda t, ax, ay: prefilter_accel(t, ax, ay, pcfg)


def _log_initial_state(signals, vehicle: VehicleParams, cfg: FusionConfig):
    """Pose and velocity at t₀ from the sensors (``initial_state="log"``)."""
    from carfuse.model.vehicle import body_velocity

    sig0 = {k: float(signal_arrays(signals, k)[1][0]) for k in ("compass", "tachometer")}
    d0 = float(signal_arrays(signals, "potentiometer")[1][0])
    xy = (0.0, 0.0) if cfg.initial_pose is None else cfg.initial_pose[:2]
    if cfg.start_position == "reference":
        if not all(k in signals for k in ("truth_x", "truth_y")):
            raise FusionInputError(
                "fusion.start_position 'reference': the log has no truth_x, truth_y (topic map)"
            )
        xy = tuple(float(signal_arrays(signals, k)[1][0]) for k in ("truth_x", "truth_y"))
    th = sig0["compass"]
    vx, vy, _ = (float(v) for v in body_velocity(vehicle, d0, sig0["tachometer"]))
    c, s = math.cos(th), math.sin(th)
    return (xy[0], xy[1], th), (c * vx - s * vy, s * vx + c * vy)


def _log_prior_coupling(P0: np.ndarray, nav: NavSolution, vehicle: VehicleParams) -> np.ndarray:
    """P₀ when θ₀ is the compass's and V₀ the wheels' first sample: δθ_o(0) = δθ_c(0), and
    δV(0) = R(θ) r [g₁, g₂] δω₁(0) + R'(θ) v_b δθ_c(0) (the linearised (1)–(2)).

    The errors start as linear functions L of independent ones: P₀ ← L P₀ Lᵀ.
    """
    from carfuse.model.vehicle import kinematic_factors

    n = P0.shape[0]
    L = np.eye(n)
    th, w = float(nav.theta_c[0]), float(nav.omega_m[0])
    g1, g2, *_ = (float(v) for v in kinematic_factors(vehicle, float(nav.delta_m[0])))
    c, s, r = math.cos(th), math.sin(th), vehicle.r
    L[2, 2], L[2, 10] = 0.0, 1.0  # δθ_o(0) = δθ_c(0)
    L[IVX, 3], L[IVY, 3] = r * (c * g1 - s * g2), r * (s * g1 + c * g2)
    L[IVX, 10], L[IVY, 10] = -r * w * (s * g1 + c * g2), r * w * (c * g1 - s * g2)
    L[IVX, IVX] = L[IVY, IVY] = 0.0
    P = L @ P0 @ L.T
    return 0.5 * (P + P.T)


def _navigate(signals, vehicle: VehicleParams, cfg: FusionConfig, model=None) -> NavSolution:
    """The single-sensor navigations; with ``gyro_heading`` the odometry's heading is
    the gyro's (:func:`carfuse.fusion.gyro_odometry.gyro_odometry`)."""
    pose0, vel0 = _initial_conditions(signals, cfg)
    if cfg.initial_state == "log":
        pose0, vel0 = _log_initial_state(signals, vehicle, cfg)
    interp = "linear" if cfg.tach_model == "ar1_linear" else "spline"
    nav = navigate(
        signals,
        vehicle,
        pose0,
        vel0,
        _prefilter_fn(cfg),
        cfg.nav_method,
        cfg.nav_substeps,
        cfg.grid_signal,
        interp,
        cfg.accel_method,
    )
    from carfuse.fusion.gyro_odometry import gyro_odometry

    if model is not None and model.gyro_heading:
        nav = gyro_odometry(
            nav, signals, vehicle, cfg.nav_method, cfg.nav_substeps, cfg.grid_signal, interp
        )
    return nav


#: Constant calibration states and the prior-std setting of NoiseModel they read.
_CALIBRATION = {
    "dscale": "wheel_scale_std",
    "ddelta_off": "steer_offset_std_rad",
    "ddelta_gain": "steer_gain_std",
}


def _corrected_inputs(signals, applied: Mapping[str, float]) -> dict:
    """The tachometer and steering signals with the calibration applied:
    ω = ω_m/(1 + s), δ = (δ_m − o)/(1 + g) (the inverse of the sensor models)."""
    out = dict(signals)
    s = applied.get("dscale", 0.0)
    o, g = applied.get("ddelta_off", 0.0), applied.get("ddelta_gain", 0.0)
    for name, f in (
        ("tachometer", lambda v: v / (1.0 + s)),
        ("potentiometer", lambda v: (v - o) / (1.0 + g)),
    ):
        df = signals[name].copy()
        df["value"] = f(df["value"].to_numpy(float))
        out[name] = df
    return out


def _calibrate(
    signals, vehicle, noise: NoiseModel, cfg: FusionConfig, model: ErrorStateModel, bias=None
):
    """Calibration passes for the constant states (wheel scale, steering offset/gain).

    A constant error of the inputs makes the navigation errors large (0.02 rad of
    steering offset turns the paper car's odometry heading by ≈ 1.3 rad in 20 s), so far
    from the linearised model (40)–(42). ``cfg.calibration_passes`` times: run the filter
    and the smoother, take the smoothed constant (the whole log's estimate), apply it to
    the inputs (:func:`_corrected_inputs`) and restart with the residual's prior (the
    smoother's std). The final filters then estimate the (small) residual. This uses
    the log twice (as an offline identification would): the kf_full of such a model is
    the filter *given the log's calibration*, which the report says.

    ``bias``: the gyro-bias prior (:func:`_gyro_bias_prior`) or None.

    Returns
    -------
    signals, noise, calib : the corrected signals, the noise model with the residual
        priors, and per state ``{"applied": value}`` (the estimate is completed by the
        caller with the final filter's residual).
    """
    names = [n for n in _CALIBRATION if n in model.index]
    applied = {n: 0.0 for n in names}
    if not names or cfg.calibration_passes == 0:
        return signals, noise, {}
    sig = signals
    for _ in range(cfg.calibration_passes):
        nav = _navigate(sig, vehicle, cfg, model)
        problem_at = _problem_builder(nav, vehicle, noise, cfg, model, bias)
        problem = problem_at()
        kf = None
        if cfg.linearisation != "navigation":
            problem, kf = _relinearised(problem, problem_at, cfg)
        xs, _ = rts_smooth(run_full_filter(problem, cfg, store=True) if kf is None else kf)
        for n in names:
            applied[n] += float(xs[0, model.index[n]])
        sig = _corrected_inputs(signals, applied)
    return sig, noise, {n: {"applied": v} for n, v in applied.items()}


def derived_measurement_noise(signals, vehicle, cfg: FusionConfig, nav: NavSolution) -> dict:
    """The discretisation error of y₁, y₂ (46)–(47) and of θ_o in (48) at the log's rate.

    The sensor noise is integrated essentially by the trapezoid rule (the spline's
    integral is the trapezoid's plus end corrections, :mod:`carfuse.fusion.navigation`),
    while the smooth part of the motion is integrated to O(T⁴) by the spline: the
    per-sample difference of the increments of the two integrations is the part of each
    step the error model (a continuous-time process) does not carry. Its RMS is taken
    as the standard deviation of e₁, e₂ (positions, mean of the two axes) and of the
    regulariser of e₃ (heading).

    Returns
    -------
    dict
        ``r_position_m``, ``r_heading_rad``.
    """
    trap = navigate(
        signals,
        vehicle,
        (float(nav.x_o[0]), float(nav.y_o[0]), float(nav.theta_o[0])),
        (float(nav.vx_a[0]), float(nav.vy_a[0])),
        _prefilter_fn(cfg),
        "trapezoid",
        1,
        cfg.grid_signal,
    )

    def rms_step(a, b):
        d = np.diff(a) - np.diff(b)
        return float(np.sqrt(np.mean(d[np.isfinite(d)] ** 2)))

    rx = rms_step(nav.x_o - nav.x_a, trap.x_o - trap.x_a)
    ry = rms_step(nav.y_o - nav.y_a, trap.y_o - trap.y_a)
    return {
        "r_position_m": math.sqrt(0.5 * (rx * rx + ry * ry)),
        "r_heading_rad": rms_step(nav.theta_o, trap.theta_o),
    }


def _derive_settings(signals, vehicle, cfg, noise: NoiseModel, nav: NavSolution):
    """``noise`` with its ``"derived"`` settings replaced by the log's values."""
    if not noise.derived:
        return noise, {}
    if cfg.nav_method != "spline":
        raise FusionConfigError(
            "fusion.noise_settings: 'derived' measurement noise needs nav_method 'spline'"
        )
    d = derived_measurement_noise(signals, vehicle, cfg, nav)
    if _needs_start_remainder(cfg) and "r_position_m" in noise.derived:
        d["r_position_m"] = math.hypot(d["r_position_m"], _start_remainder(nav, noise))
    d = {k: max(v, 1e-12) for k, v in d.items() if k in noise.derived}
    return noise.with_settings(**d), d


def _needs_start_remainder(cfg: FusionConfig) -> bool:
    """Whether y₁, y₂ carry :func:`_start_remainder`: a log start relinearised at the
    filtered estimate only. Relinearised at the smoothed one (``relinearise_at``
    ``smoothed`` or ``likelihood``), A is evaluated at the midpoint between the
    navigation and an estimate that knows the start error, where the δθ² remainder is
    O(δ³) (:func:`build_error_problem`). Measured on family robot 5 (seed 1, 10
    Monte-Carlo runs, ``r_position_m: derived``, ``likelihood``): the ANEES inside its
    band 0.74 of the time with the bound (ANEES/dof 0.72, below the band 26 %), 0.91
    without it (0.95). On the whole family (seed 1, --mc 20) the two are even: all
    floors met by 3/20 robots with the bound, 2/20 without; the ANEES floor by 4/20
    either way (robot 2's kf_full position ratio 0.64 → 0.22 without it, robot 3's
    ANEES 0.64 → 0.001: at 68 Hz its derived discretisation error is 1.8e-6 m and the
    bound, 8.9e-5 m, was covering an error the model does not carry).
    """
    return cfg.initial_state == "log" and cfg.relinearise_at == "filtered"


def _start_remainder(nav: NavSolution, noise: NoiseModel) -> float:
    r"""Bound of the second-order remainder of (40)–(41) left by a start heading error [m].

    Started from the compass, δθ_o carries the compass's first error (variance σ² =
    its initial variance); the linearised position-error rate drops
    :math:`v(1 - \cos δθ) ≈ v δθ^2/2`, which over the run of duration D adds up to
    :math:`\bar v σ^2 D/2` (``\bar v`` the RMS odometry speed). y₁, y₂ carry it as an
    error the model does not have; it is added to their regulariser. Measured on a
    family robot (index 2, seed 1): the derived discretisation error alone (2e-5 m)
    left the NEES in its band 1 % of the time, 1e-3 m 97 %; this bound gives ≈ 1e-3 m.
    """
    v = np.hypot(np.gradient(nav.x_o, nav.t), np.gradient(nav.y_o, nav.t))
    dur = float(nav.t[-1] - nav.t[0])
    return float(np.sqrt(np.mean(v**2))) * noise.initial_var("compass") * dur / 2.0


def _truth_on_grid(signals, t: np.ndarray) -> dict | None:
    if not all(k in signals for k in ("truth_x", "truth_y", "truth_theta")):
        return None
    sig = dict(signals)
    sig["_grid"] = pd.DataFrame({"t": t, "value": np.zeros_like(t)})
    keys = ("truth_x", "truth_y", "truth_theta")
    _, tr, gaps = align_signals(sig, keys, "_grid", unwrap=("truth_theta",))
    # no reference inside its own gaps (bracket_gaps): interpolating the reference over
    # a hole would score every estimate against a straight line (F1TENTH DS2: 27.8 s)
    return {k: np.where(gaps[k], np.nan, tr[k]) for k in keys}


def _model_for(signals, noise: NoiseModel, cfg: FusionConfig) -> ErrorStateModel:
    """The error-state model of the sensors present: the declared features, plus the gyro
    (``gyro_heading`` or ``gyro_z`` by ``cfg.gyro``) when the log has ``gyro_z`` and the
    noise model has its error."""
    feats = set(cfg.error_states)
    if "gyro_z" in signals and "gyro_z" in noise.errors and not feats & {"gyro_z", "gyro_heading"}:
        feats.add("gyro_heading" if cfg.gyro == "heading" else "gyro_z")
    if cfg.gyro_scale_std is not None and feats & {"gyro_z", "gyro_heading"}:
        feats.add("gyro_scale")  # the gyro's scale factor, with its declared prior
    if cfg.compass_scale_std is not None:
        feats.add("compass_scale")
    if cfg.accel_noise == "sampled":  # the sampled noise's kernel as states (sampled_accel)
        feats.add(_SAMPLED_FEATURE[cfg.accel_method or cfg.nav_method])
    if cfg.tach_model == "sampled":
        feats.add("tach_spline")
    return build_model(tuple(feats))


def _nees_exclusions(cfg, noise, model, dx_true) -> tuple[str, ...]:
    excl = cfg.nees_exclude
    if excl is None:
        white = noise.white("accel_x") + noise.white("accel_y") > 0
        # the unobservable position sums are left out too: every filter's NEES is on
        # the observable subspace, one dof convention (carfuse.fusion.montecarlo)
        excl = ("dX_o-dX_a", "dY_o-dY_a", "dX_o+dX_a", "dY_o+dY_a")
        if cfg.prefilter is None and white:
            excl += ("dax", "day")
        if noise.white("compass") == 0.0:
            excl += ("dtheta_c",)
    if dx_true is not None:  # coordinates whose truth the log does not define
        names = nees_coordinate_names(model)
        M = nees_coordinates((), model)
        bad = np.any(~np.isfinite(dx_true), axis=0)
        excl = tuple(excl) + tuple(
            c for j, c in enumerate(names) if np.any(np.abs(M[bad, j]) > 0) and c not in excl
        )
    return tuple(excl)


def _error_frame(t, nav: NavSolution, dx: np.ndarray, truth) -> pd.DataFrame:
    """The corrected output X̂ = X_o − δX̂_o (feedforward, figure 3)."""
    return _frame(t, nav.x_o - dx[:, 0], nav.y_o - dx[:, 1], nav.theta_o - dx[:, 2], truth)


def _observability(problem: ErrorStateProblem, kf: KFResult, cfg: FusionConfig, pf: str):
    """Rank (51)–(53) and Gramian of the configured model, with its unobservable
    directions named by state; returns (report, metrics)."""
    scale = np.sqrt(np.maximum(np.mean(np.einsum("kii->ki", kf.P_filt), axis=0), 1e-300))
    rep = analyse_observability(
        problem.t,
        problem.dense_A(),
        problem.C,
        kf.F,
        _typical_r(problem),
        scale,
        cfg.obs_n_blocks,
        cfg.obs_rel_tol_recursion,
        cfg.obs_rel_tol_gramian,
        cfg.obs_window,
        cfg.obs_stride,
        state_names=problem.model.states,
    )
    rep["scale"] = scale.tolist()
    rec = rep["recursion"]
    m = {
        f"{pf}.observability.rank_min": rec["rank_min"],
        f"{pf}.observability.rank_max": rec["rank_max"],
    }
    if not problem.model.is_paper:
        m[f"{pf}.observability.n_states"] = problem.n
    if "gramian" in rep:
        m[f"{pf}.observability.gramian_rank_min"] = rep["gramian"]["rank_min"]
        m[f"{pf}.observability.gramian_rank_max"] = rep["gramian"]["rank_max"]
    if "null_space_angle_to_spec_rad" in rec:
        m[f"{pf}.observability.null_space_angle_to_spec_rad"] = rec["null_space_angle_to_spec_rad"]
    return rep, m


def _typical_r(problem: ErrorStateProblem) -> np.ndarray:
    """R₂'s diagonal for the Gramian weights: per-step R (GNSS) by its median over the
    fixes (the rank is computed as if every row were available at every instant)."""
    r = np.asarray(problem.r_diag, float)
    if r.ndim == 1:
        return r
    return np.nanmedian(np.where(np.isnan(problem.Y), np.nan, r), axis=0)


def _observable_estimate(problem, obs_rep, null_basis, cfg, M, dx_true, full_kf=None):
    """``kf_observable``: (54)–(65) on the structural (or found) null space; ``full_kf``:
    see :func:`run_observable_filter`."""
    n = problem.n
    nb_source = "argument"
    if null_basis is None:
        nb_source = "spec_structural"
        null_basis = spec_null_space(n)
        rec = (obs_rep or {}).get("recursion", {})
        if (
            rec.get("null_space_basis") is not None
            and len(rec["null_space_basis"]) == 2
            and rec.get("null_space_max_angle_over_time_rad", 1.0) < 1e-6
        ):
            null_basis = np.asarray(rec["null_space_basis"]).T
            nb_source = "observability_recursion"
    ores = run_observable_filter(problem, np.asarray(null_basis, float), cfg, full_kf)
    s = {"nis": ores.kf.nis, "nis_dof": ores.kf.nis_dof, "nis_rejected": ores.kf.rejected}
    if dx_true is not None:
        r = ores.z1.shape[1]
        O = ores.T[:, :r]
        # the NEES coordinates that lie in the observable space: Z_M = Mᵀ O Z₁
        Mo = M[:, np.all(np.abs(M.T @ ores.T[:, r:]) < 1e-9, axis=1)]
        G = Mo.T @ O
        s["nees"], s["nees_dof"] = nees(
            ores.z1 @ G.T - np.nan_to_num(dx_true) @ Mo, G @ ores.P1 @ G.T
        )
    report = {
        "null_basis_source": nb_source,
        "T": ores.T.tolist(),
        "a3_max": ores.a3_max,
        "a12_max": ores.a12_max,
        "recompute_y": cfg.observable_recompute_y,
    }
    return ores, s, report


def _ukf_estimate(signals, vehicle, noise, cfg, t, pose0, truth) -> pd.DataFrame:
    from carfuse.fusion.ukf import run_ukf

    unoise = cfg.ukf_noise if cfg.ukf_noise is not None else ukf_noise_from(noise, cfg.ukf_model)
    udf = run_ukf(signals, vehicle, unoise)
    ut = udf["t"].to_numpy(float)
    uth = np.unwrap(udf["theta"].to_numpy(float))
    df = _frame(
        t,
        np.interp(t, ut, udf["x"].to_numpy(float)),
        np.interp(t, ut, udf["y"].to_numpy(float)),
        np.interp(t, ut, uth),
        truth,
    )
    # the UKF starts at (0, 0) in its own frame; report it in the log's frame
    df["x"] += pose0[0]
    df["y"] += pose0[1]
    return df


def _consistency(series: dict, cfg: FusionConfig, pf: str):
    """NEES/NIS band fractions and means per filter, and the NIS gate's rejections."""
    metrics: dict[str, float] = {}
    cons: dict = {}
    for name, s in series.items():
        c = {}
        if "nees" in s:
            c["nees_in_bounds_fraction"] = in_band_fraction(
                s["nees"], s["nees_dof"], cfg.nees_confidence
            )
            ok = s["nees_dof"] > 0
            c["nees_mean"] = float(np.mean(s["nees"][ok]))
            c["nees_dof_mean"] = float(np.mean(s["nees_dof"][ok]))
        if "nis" in s:
            c["nis_in_bounds_fraction"] = in_band_fraction(
                s["nis"], s["nis_dof"], cfg.nees_confidence
            )
            ok = s["nis_dof"] > 0
            c["nis_mean"] = float(np.mean(s["nis"][ok]))
        if "nis_rejected" in s:
            c["nis_rejected"] = int(np.sum(s["nis_rejected"]))
        cons[name] = c
        for k, v in c.items():
            if k.endswith("fraction") or k in ("nees_mean", "nis_mean", "nis_rejected"):
                metrics[f"{pf}.{name}.{k}"] = v
    return cons, metrics


def _single_sensor_frames(nav: NavSolution, want: set, truth) -> dict[str, pd.DataFrame]:
    """The odometry, accelerometer and compass navigations as estimates."""
    t = nav.t
    nan = np.full_like(t, np.nan)
    est: dict[str, pd.DataFrame] = {}
    if "odometry" in want:
        est["odometry"] = _frame(t, nav.x_o, nav.y_o, nav.theta_o, truth)
    if "accelerometer" in want:
        est["accelerometer"] = _frame(t, nav.x_a, nav.y_a, nan, truth)
    if "compass" in want:
        est["compass"] = _frame(t, nan, nan, nav.theta_c, truth)
    return est


def _refuted_rows(problem: ErrorStateProblem, kf: KFResult, alpha: float) -> dict:
    r"""Measurement rows whose error model the log refutes: name → mean NIS.

    Per row i, the innovation of the predicted state :math:`ν_k = y_{k,i} - C_i x_k^-`
    and its predicted variance :math:`s_k = C_i P_k^- C_i^T + r_i`. For a filter whose
    model holds, :math:`E[ν_k^2/s_k] = 1` at every k, so the mean over the run has
    expectation 1 and, by Markov's inequality, exceeds 1/α with probability at most α
    *whatever the correlation of the innovations*. A row above 1/α is refuted (the
    sensors' error models measured at rest do not hold in motion, e.g. the F1TENTH
    accelerometer: mean NIS ≈ 1.5e3 of X_o − X_a on DS4). When every row is refuted the
    one with the smallest mean NIS is kept (a filter needs a measurement).
    """
    if alpha <= 0.0:
        return {}
    Y = problem.Y
    r = np.broadcast_to(np.asarray(problem.r_diag, float), Y.shape)
    out = {}
    for i, name in enumerate(problem.model.meas_names):
        c = problem.C[i]
        inn = Y[:, i] - kf.x_pred @ c
        s = np.einsum("j,kjl,l->k", c, kf.P_pred, c) + r[:, i]
        ok = np.isfinite(inn) & (s > 0)
        if ok.any():
            m = float(np.mean(inn[ok] ** 2 / s[ok]))
            if m > 1.0 / alpha:
                out[name] = m
    if len(out) == len(problem.model.meas_names):  # every row refuted: the least stays
        out.pop(min(out, key=out.get))
    return out


#: The error states the linearisation point of A(t) depends on (_linearisation_point).
_LIN_STATES = ("dtheta_o", "domega1", "dax", "day", "dtheta_c", "dscale", "ddelta_off",
               "ddelta_gain", "dsg", "dsc")  # fmt: skip


def _relinearised(
    problem: ErrorStateProblem, rebuild, cfg: FusionConfig, keep_q: bool = False
) -> tuple[ErrorStateProblem, KFResult | None]:
    """The problem relinearised at the filtered estimate (``relinearise_at="filtered"``,
    ``relinearise_method``, ``relinearise_passes``, ``relinearise_tol``); ``rebuild(x)``
    is the problem at ``x``. ``relinearise_at="smoothed"``:
    :func:`_relinearised_smoothed` instead, ``"likelihood"``:
    :func:`_relinearised_likelier`. The number of relinearisations is recorded on the
    result as ``relinearise_passes_used``.

    Returns ``(problem, kf)``: ``kf`` is the full filter's stored run on the returned
    problem when the passes made it (so the caller need not run it again: issue 18),
    else None; ``keep_q``: that run stores its Q_k (:func:`run_full_filter`).
    """
    if cfg.relinearise_at == "smoothed":
        return _relinearised_smoothed(rebuild, cfg, problem), None
    if cfg.relinearise_at == "likelihood":
        return _relinearised_likelier(problem, rebuild, cfg), None
    if cfg.relinearise_method == "gauss_newton":
        x, used, last = _gauss_newton_run(rebuild, cfg, problem, False, keep_q)
        problem = rebuild(x)
        problem.relinearise_passes_used = used
        # into the last pass's arrays (nothing reads them any more)
        return problem, run_full_filter(problem, cfg, store=True, store_q=keep_q, out=last)
    idx = _lin_indices(problem)
    prev, used, kf = None, 0, None
    for _ in range(cfg.relinearise_passes):
        kf = run_full_filter(problem, cfg, store=True, store_q=keep_q)
        x = kf.x_filt
        if prev is not None and _relinearise_converged(x, prev, kf.P_filt, idx, cfg):
            break
        problem, prev, used, kf = rebuild(x), x, used + 1, None
    problem.relinearise_passes_used = used
    return problem, kf


def _lin_indices(problem: ErrorStateProblem) -> list[int]:
    """Indices of :data:`_LIN_STATES` in the problem's model."""
    return [problem.model.index[s] for s in _LIN_STATES if s in problem.model.index]


def relinearise_moves(new: np.ndarray, old: np.ndarray, P: np.ndarray, idx) -> np.ndarray:
    r"""A pass's change of the linearisation point in each instant's own standard
    deviations, :math:`|x^{new}_{k,i} - x^{old}_{k,i}| / σ_{k,i}`, shape (N, len(idx)).

    ``new``, ``old``: the estimates of two consecutive passes, shape (N, n); ``P``: the
    covariances of ``new``, shape (N, n, n) (the filter's P_{k|k} or the smoother's
    P_{k|N}); ``idx``: the states A depends on (:data:`_LIN_STATES`). A state known
    exactly at an instant (σ = 0, e.g. a zero prior at the first instant) that did not
    move counts 0; one that moved counts ∞.
    """
    moved = np.abs(new[:, idx] - old[:, idx])
    sd = np.sqrt(np.maximum(np.einsum("kii->ki", P)[:, idx], 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        r = moved / sd
    return np.where(moved == 0.0, 0.0, r)


def _relinearise_converged(new, old, P, idx, cfg: FusionConfig) -> bool:
    r"""The convergence test of the relinearisation passes (``relinearise_tol``).

    Converged when, on every state A depends on, the root mean square over the log's
    instants of the pass's change in that instant's own standard deviations
    (:func:`relinearise_moves`: the filter's σ_{k|k} or the smoother's σ_{k|N}) is at
    most ``relinearise_tol``:

    .. math:: \Big(\tfrac1N \sum_k (Δ_{k,i}/σ_{k,i})^2\Big)^{1/2} ≤ \mathrm{tol}.

    Why: stopping one pass early leaves the estimate off by about the pass's change
    Δ_k (at the passes' superlinear rate, less), and a bias Δ_k adds Δ_k² to the
    estimate's mean squared error σ_k²: the test bounds the mean relative increase, the
    NEES inflation per state, by tol² (1 % at 0.1). It is intensive: a longer log of
    the same kind adds instants of the same kind to the mean (the former test divided
    the largest change anywhere by the filter's σ at the log's *end*, which shrinks as
    the log grows, and a maximum over instants grows with their number where a few
    instants sit on the iteration's floor: measured, the Gauss–Newton smoother's δω₁
    on a 0.1 h kinematic log keeps ~2 % of its instants moving by 0.1–0.4 σ from pass
    3 on while the median move is 1e-4 σ). ``relinearise_tol=None``: never converged.
    """
    if cfg.relinearise_tol is None:
        return False
    r = relinearise_moves(new, old, P, idx)
    return bool(np.all(np.sqrt(np.mean(r * r, axis=0)) <= cfg.relinearise_tol))


def _gauss_newton_shift(
    mid: ErrorStateProblem, jac: ErrorStateProblem, xhat, cfg, F=None
) -> np.ndarray:
    r"""The deterministic part ``s`` of the error states linearised at ``xhat``, shape (N, n).

    The error dynamics are δẊ = φ(δX) = f(nav) − f(nav − δX). Their first-order
    expansion about the estimate x̂ is φ(x̂) + J (δX − x̂), J = A at the estimated truth
    nav − x̂ (``jac``, the problem built at 2x̂), and φ(x̂) = A(nav − x̂/2) x̂ to O(x̂³)
    (the midpoint secant, ``mid``). So δẊ = J δX + u with the known input
    u = (A(nav − x̂/2) − J) x̂. Its response s (s₀ = 0, s_{k+1} = F_k s_k + ∫ Φ u by the
    trapezoid rule, F_k the filter's own transition of ``jac``) leaves z = δX − s with
    the input-free model of ``jac`` and measurements Y − C s (C is linear and exact).
    ``F``, shape (N−1, n, n): transitions to use instead of ``jac``'s own (computed
    when None). ``mid`` may be given as its ``a_values`` alone, shape (N, nnz).
    """
    d = (mid if isinstance(mid, np.ndarray) else mid.a_values) - jac.a_values
    rc = np.array(jac.model.pattern, dtype=np.int64).reshape(-1, 2)
    u = _pattern_product(rc[:, 0].copy(), rc[:, 1].copy(), d, np.asarray(xhat, float))
    if F is None:
        fq = jac.discrete(cfg.average_A)
        if fq is None:
            fq = discretize_error_model_sequence(
                jac.t, jac.a_values, jac.S, None, cfg.average_A, jac.odometry_model,
                jac.model.pattern,
            )  # fmt: skip
        F = fq[0]
    return _forced_response(np.ascontiguousarray(F), np.diff(jac.t), u)


@nb.njit(cache=True)
def _pattern_product(rows, cols, d, x):  # pragma: no cover (compiled)
    """u_k = D_k x_k for D_k given on a pattern (entry j at (rows[j], cols[j]): d[k, j]),
    summed in the pattern's order from zero; d (N, nnz), x (N, n); returns u (N, n).
    (The loop ``u[:, r] += d[:, j] * x[:, c]`` over the pattern, one pass.)"""
    N, n = x.shape
    u = np.zeros((N, n))
    for k in range(N):
        for j in range(rows.size):
            u[k, rows[j]] += d[k, j] * x[k, cols[j]]
    return u


@nb.njit(cache=True)
def _forced_response(F, h, u):  # pragma: no cover (compiled)
    """s₀ = 0, s_{k+1} = F_k (s_k + h_k u_k/2) + h_k u_{k+1}/2 (the trapezoid rule of
    :func:`_gauss_newton_shift`); F (N−1, n, n), h (N−1,) [s], u (N, n); returns s (N, n)."""
    N, n = u.shape
    s = np.zeros((N, n))
    w = np.empty(n)
    for k in range(N - 1):
        for i in range(n):
            w[i] = s[k, i] + 0.5 * h[k] * u[k, i]
        for i in range(n):
            acc = 0.5 * h[k] * u[k + 1, i]
            for j in range(n):
                acc += F[k, i, j] * w[j]
            s[k + 1, i] = acc
    return s


def _gauss_newton_passes(rebuild, cfg: FusionConfig, start, smooth: bool):
    r"""Gauss–Newton passes of the filter (``smooth=False``) or the smoother: the
    linearisation point x̂ and the number of passes made.

    Each pass linearises the error dynamics at the previous pass's estimate x̂ (the
    Jacobian at the estimated truth plus the deterministic input of
    :func:`_gauss_newton_shift`) and estimates again: the iterated filter (its x̂_k
    uses the data up to t_k only) or the iterated (Gauss–Newton) RTS smoother, whose
    fixed point solves the nonlinear estimation problem to the O(δ³) of the secant.
    Unlike the plain fixed point of :func:`_relinearised` (A at the midpoint of the
    previous estimate), whose change of the linearisation point feeds back with half the
    secant's gain (measured: a linear rate of ~0.8–0.9 per pass on the poorly observed
    common heading δθ_o + δθ_c, on any log length), the passes' error contracts
    superlinearly. Stops by :func:`_relinearise_converged` (each instant's own σ) or
    after ``relinearise_passes`` passes. ``start``: the problem whose estimate the passes
    start from (the navigation's).

    The deterministic part is propagated with the transitions F_k of the previous
    filter run (the first pass: ``start``'s) instead of discretising each pass's
    Jacobian model once more (as costly as a filter run): they differ from the pass's
    own by O(change of x̂), so the fixed point is the same and the decomposition exact
    there (measured: the same passes and, to 4 digits, the same kf_full/rts RMS on a
    0.1 h kinematic log and on 100 Monte-Carlo runs of ``paper``).
    """
    return _gauss_newton_run(rebuild, cfg, start, smooth)[:2]


def _gauss_newton_run(rebuild, cfg: FusionConfig, start, smooth: bool, keep_q: bool = False):
    """:func:`_gauss_newton_passes`, and its last filter run (whose arrays nothing reads
    any more: a next run may write into them, ``run_full_filter(out=...)``); the runs
    store their Q_k with ``keep_q`` (the shapes of the caller's final run).

    Returns ``(x̂, passes, kf)``.
    """
    idx = _lin_indices(start)
    kf = run_full_filter(start, cfg, store=True, store_q=keep_q)
    # a copy: each pass's filter run overwrites the previous one's arrays (below)
    xs, used = rts_smooth(kf)[0] if smooth else kf.x_filt.copy(), 0
    mid_at = getattr(rebuild, "a_values_at", None)  # A alone (the midpoint needs no more)
    for _ in range(cfg.relinearise_passes):
        jac = rebuild(2.0 * xs)
        mid = rebuild(xs) if mid_at is None else mid_at(xs)
        shift = _gauss_newton_shift(mid, jac, xs, cfg, kf.F)
        jac.Y = jac.Y - shift @ jac.C.T
        # into the previous run's arrays (read for the last time by the shift above:
        # the same numbers, arrays already mapped and in cache; issue 18)
        kf = run_full_filter(jac, cfg, store=True, store_q=keep_q, out=kf)
        zs, Ps = rts_smooth(kf) if smooth else (kf.x_filt, kf.P_filt)
        new, used = zs + shift, used + 1
        done = _relinearise_converged(new, xs, Ps, idx, cfg)
        xs = new
        if done:
            break
    return xs, used, kf


def _relinearised_smoothed(rebuild, cfg: FusionConfig, start=None) -> ErrorStateProblem:
    """The problem at the midpoint of the navigation and the Gauss–Newton smoothed
    estimate (``relinearise_at="smoothed"``, see :class:`FusionConfig`;
    :func:`_gauss_newton_passes` with the smoother). ``start``: the problem whose
    smoothed estimate the passes start from (default: the navigation's).
    ``relinearise_passes_used`` counts the smoother's runs (the first one included).
    """
    start = rebuild(None) if start is None else start
    xs, used = _gauss_newton_passes(rebuild, cfg, start, smooth=True)
    problem = rebuild(xs)
    if cfg.linearisation_noise == "derived":
        _add_secant_noise(problem, xs, cfg)
        used += 1
    problem.relinearise_passes_used = used + 1
    return problem


def _add_secant_noise(problem: ErrorStateProblem, xs: np.ndarray, cfg: FusionConfig) -> None:
    """``linearisation_noise: derived``: Q of δX_o, δY_o plus (D1) of
    :mod:`carfuse.fusion.derived_noise` at the estimate ``xs`` the problem is
    linearised at, with the covariance of its own smoother (in place)."""
    Ps = rts_smooth(run_full_filter(problem, cfg, store=True))[1]
    q = odometry_secant_residual_var(
        problem.a_values, problem.model.pattern, problem.t, xs, Ps, (IX_O, IY_O, ITH_O, IW)
    )
    problem.qd_add = problem.qd_add.copy()
    problem.qd_add[:, IX_O] += q[:, 0]
    problem.qd_add[:, IY_O] += q[:, 1]


def _neg2_log_likelihood(problem: ErrorStateProblem, cfg: FusionConfig) -> float:
    r"""−2 log-likelihood of the log's measurements under the problem's linear model,
    :math:`\sum_k ν_kᵀ S_k^{-1} ν_k + \log\det S_k` (the prediction-error decomposition;
    ν_k = y_k − C x̂_k⁻, S_k = C P_k⁻ Cᵀ + R₂, missing components left out), up to a
    constant that is the same for every linearisation of one log.
    """
    kf = run_full_filter(problem, cfg, store=True)
    C, Y = problem.C, problem.Y
    m = C.shape[0]
    R = np.broadcast_to(problem.r_diag, (Y.shape[0], m))
    ok = np.isfinite(Y)
    nu = np.where(ok, Y - kf.x_pred @ C.T, 0.0)
    S = np.einsum("ij,kjl,ml->kim", C, kf.P_pred, C) + R[:, :, None] * np.eye(m)
    both = ok[:, :, None] & ok[:, None, :]
    S = np.where(both, S, 0.0) + np.where(ok, 0.0, 1.0)[:, :, None] * np.eye(m)
    q = np.einsum("ki,ki->k", nu, np.linalg.solve(S, nu[..., None])[..., 0])
    return float(np.sum(q + np.linalg.slogdet(S)[1]))


def _relinearised_likelier(problem, rebuild, cfg: FusionConfig) -> ErrorStateProblem:
    """Of the filtered and the smoothed relinearisations (:func:`_relinearised`,
    :func:`_relinearised_smoothed`), the one under which the log is the more likely
    (``relinearise_at="likelihood"``); ``relinearise_passes_used`` counts both. The
    filtered candidate is the fixed point whatever ``relinearise_method`` says: on a
    log start its Gauss–Newton filtered point can be the less likely one where the fixed
    point is the more likely (measured: family robot 15 of seed 1, 300 s still log, the
    pick then falls to the smoothed point, kf_full position ratio 0.63 against 0.083)."""
    filt_cfg = replace(cfg, relinearise_at="filtered", relinearise_method="fixed_point")
    filt, _ = _relinearised(problem, rebuild, filt_cfg)
    smooth = _relinearised_smoothed(rebuild, cfg)
    best = min((filt, smooth), key=lambda p: _neg2_log_likelihood(p, cfg))
    best.relinearise_passes_used = filt.relinearise_passes_used + smooth.relinearise_passes_used
    return best


def _checked_problem(problem_at, cfg: FusionConfig, need: bool, keep_q: bool = False):
    """The (relinearised) problem and its full filter, without the refuted rows.

    The filter runs on every row; rows :func:`_refuted_rows` refutes are set missing
    and the problem is rebuilt (and relinearised) once without them. ``keep_q``: the
    returned filter run stores its Q_k (:func:`run_full_filter`).
    Returns ``(problem, kf, refuted)``.
    """
    drop: dict[str, float] = {}
    for _ in range(2):
        problem = problem_at()
        cols = [problem.model.meas_names.index(n) for n in drop]

        def without(p, cols=cols):
            if cols:
                p.Y = p.Y.copy()
                p.Y[:, cols] = np.nan
            return p

        def rebuild(x, without=without):
            return without(problem_at(x))

        rebuild.a_values_at = getattr(problem_at, "a_values_at", None)  # rows change Y only
        problem, kf = without(problem), None
        if cfg.linearisation != "navigation" and need:
            problem, kf = _relinearised(problem, rebuild, cfg, keep_q)
        if not need:
            return problem, None, drop
        if kf is None:
            kf = run_full_filter(problem, cfg, store=True, store_q=keep_q)
        new = {} if drop else _refuted_rows(problem, kf, cfg.model_check_alpha)
        if not new:
            return problem, kf, drop
        drop = new
    return problem, kf, drop


def _gyro_bias_prior(signals, noise: NoiseModel, cfg: FusionConfig, model: ErrorStateModel):
    """The still segments' gyro-bias prior (``still_wheel_rate_rad_s``), or None."""
    if cfg.still_wheel_rate_rad_s is None or "dbg" not in model.index:
        return None
    from carfuse.fusion.gyro_bias import still_gyro_bias

    return still_gyro_bias(
        signals,
        float(cfg.still_wheel_rate_rad_s),
        noise.white("gyro_z"),
        noise.gyro_bias_var(),
        cfg.nis_gate,
    )


def _problem_builder(nav, vehicle, noise, cfg, model, bias):
    """``problem_at(dx_lin=None)``: the error problem, its start prior coupled to the log
    start (``initial_state="log"``) and the gyro bias's prior from the still parts.

    Only A(t) depends on the linearisation point (:func:`build_error_problem` passes
    ``dx_lin`` to :func:`_a_values_at` alone): the rest (Σ₁, R₂, y, P₀, the extra
    noise) is assembled at the first call and every later problem is that one with its
    own ``a_values`` (issue 18: 6 problems per Monte-Carlo run). The problems share
    those arrays, which nothing writes in place (a caller that changes one rebinds
    it, as :func:`_checked_problem` does ``Y``); ``problem_at.a_values_at(dx_lin)`` is
    A's values alone, shape (N, nnz).
    """
    base: list[ErrorStateProblem] = []
    mdl = build_model() if model is None else model

    def a_values_at(dx_lin):
        return _a_values_at(nav, mdl, vehicle, noise, cfg, dx_lin)

    def problem_at(dx_lin=None):
        if base:
            return replace(base[0], a_values=a_values_at(dx_lin), relinearise_passes_used=0)
        p = build_error_problem(nav, vehicle, noise, cfg, dx_lin, mdl)
        if cfg.initial_state == "log":
            p.P0 = _log_prior_coupling(p.P0, nav, vehicle)
        if bias is not None:
            i = mdl.index["dbg"]
            p.x0 = p.x0.copy()
            p.x0[i] = bias.mean  # δb_g = measured − true rate = the bias
            p.P0 = p.P0.copy()
            p.P0[i, :] = p.P0[:, i] = 0.0
            p.P0[i, i] = bias.var
        base.append(replace(p))
        return p

    problem_at.a_values_at = a_values_at
    return problem_at


def _full_filters(nav, vehicle, noise, cfg, model, nees_of, calib, truth, est, reports, frame=None,
                  keep_q=False):  # fmt: skip
    """kf_full and rts on the assembled model (relinearised), their NEES/NIS series and
    the calibration estimates; fills ``est`` and ``reports``. ``frame(t, nav, dx, truth)``
    makes an estimate of the error-state estimate ``dx`` (default :func:`_error_frame`;
    the Monte-Carlo shard keeps the arrays). ``keep_q``: the returned filter run stores
    its Q_k, for :func:`run_observable_filter` (``full_kf``) on the returned problem.

    Returns ``(problem, kf, series, metrics)``.
    """
    dx_true, M = nees_of
    want, pf, t = set(cfg.estimators), cfg.metric_prefix, nav.t
    frame = _error_frame if frame is None else frame
    problem_at = _problem_builder(nav, vehicle, noise, cfg, model, reports.get("gyro_bias"))

    dx_true0 = None if dx_true is None else np.nan_to_num(dx_true)  # once for both

    def nees_full(dx_est, P):
        return nees((dx_est - dx_true0) @ M, M.T @ P @ M)

    kf, series, metrics = None, {}, {}
    need_kf = bool(want & {"kf_full", "rts"}) or cfg.observability
    need = need_kf or "kf_observable" in want
    problem, kf, refuted = _checked_problem(problem_at, cfg, need, keep_q)
    for name, v in refuted.items():  # "X_o-X_a" -> "x_o_minus_x_a"
        key = name.replace("-", "_minus_").lower()
        metrics[f"{pf}.model_check.{key}.mean_nis"] = v
    reports["refuted_rows"] = refuted
    reports["problem"] = problem
    if cfg.relinearise_tol is not None and cfg.linearisation != "navigation":
        metrics[f"{pf}.kf_full.relinearise_passes"] = problem.relinearise_passes_used
    if need_kf:
        reports["kf"] = kf
    if "kf_full" in want:
        est["kf_full"] = frame(t, nav, kf.x_filt, truth)
        s = {"nis": kf.nis, "nis_dof": kf.nis_dof, "nis_rejected": kf.rejected}
        if cfg.nis_gate < 1.0:  # only with the gate on (the default run has no such key)
            metrics[f"{pf}.kf_full.nis_readmitted"] = int(np.sum(kf.readmitted))
        if dx_true is not None:
            s["nees"], s["nees_dof"] = nees_full(kf.x_filt, kf.P_filt)
        series["kf_full"] = s
        reports["kf_full_states"] = {
            "x": kf.x_filt[-1].tolist(),
            "std": np.sqrt(np.diag(kf.P_filt[-1])).tolist(),
        }
        for name, c in calib.items():  # the calibrated value plus the last residual
            i = model.index[name]
            c["estimate"] = c["applied"] + float(kf.x_filt[-1, i])
            c["std"] = float(np.sqrt(kf.P_filt[-1, i, i]))
            metrics[f"{pf}.calibration.{name}"] = c["estimate"]
            metrics[f"{pf}.calibration.{name}_std"] = c["std"]
        reports["calibration"] = calib
    if "rts" in want:
        xs, Ps = rts_smooth(kf)
        est["rts"] = frame(t, nav, xs, truth)
        series["rts"] = {}
        if dx_true is not None:
            series["rts"]["nees"], series["rts"]["nees_dof"] = nees_full(xs, Ps)
        reports["rts_states"] = {"x": xs[0].tolist(), "std": np.sqrt(np.diag(Ps[0])).tolist()}
    return problem, kf, series, metrics


def _scores(est, series, cfg: FusionConfig, truth) -> dict:
    """Trajectory metrics of every estimate and the rts-not-worse check."""
    pf = cfg.metric_prefix
    metrics: dict[str, float] = {}
    for name, df in est.items():
        metrics.update(trajectory_metrics(df, name, pf))
    if "rts" in est and "kf_full" in est and truth is not None:
        rts_check(metrics, pf)
    return metrics


def rts_check(metrics: dict, pf: str) -> None:
    """``<pf>.checks.rts_rms_not_worse_than_kf_full``: the smoother's three RMS errors
    are all ≤ the filter's (in place; both estimators' metrics must be in ``metrics``)."""
    worse = [
        k
        for k in ("pos_err_x_rms_m", "pos_err_y_rms_m", "heading_err_rms_rad")
        if metrics[f"{pf}.rts.{k}"] > metrics[f"{pf}.kf_full.{k}"]
    ]
    metrics[f"{pf}.checks.rts_rms_not_worse_than_kf_full"] = not worse


def run_estimators(
    signals: Mapping[str, pd.DataFrame],
    vehicle: VehicleParams,
    noise: NoiseModel,
    cfg: FusionConfig | Mapping | None = None,
    null_basis: np.ndarray | None = None,
) -> tuple[dict[str, pd.DataFrame], dict[str, float], dict]:
    """Run every estimator on one log and score it.

    Parameters
    ----------
    signals : mapping of DataFrame
        Contracts signals: the five sensors (``gyro_z`` too when present), and
        ``truth_*`` for scoring.
    vehicle : VehicleParams
    noise : NoiseModel
    cfg : FusionConfig or mapping, optional
    null_basis : ndarray, shape (n, u), optional
        Unobservable subspace for ``kf_observable``; default: the one the
        observability analysis finds when it is 2-dimensional and constant along the
        run, otherwise SPEC §8's (which is structural, see
        :mod:`carfuse.fusion.observability`).

    Returns
    -------
    estimates : dict of DataFrame
        Per estimator: ``t, x, y, theta`` (NaN where the estimator has no such
        output) and ``truth_x, truth_y, truth_theta`` when the log has truth.
    metrics : dict
        Flat ``fusion.*`` metrics (see the module docstring of
        :mod:`carfuse.fusion`).
    reports : dict
        ``observability`` (JSON-able), ``consistency`` (JSON-able summary),
        ``series`` (per estimator: ``nees``, ``nees_dof``, ``nis``, ``nis_dof``,
        ``nis_rejected`` arrays), ``nav`` (the :class:`NavSolution`), ``problem`` (the
        :class:`ErrorStateProblem`), ``kf`` (the full filter's :class:`KFResult`),
        ``true_errors`` (ndarray or None), ``model`` (the state names).
    """
    if not isinstance(cfg, FusionConfig):
        cfg = FusionConfig.from_dict(cfg)
    if not isinstance(vehicle, VehicleParams):
        raise FusionInputError(f"vehicle must be a VehicleParams, got {type(vehicle).__name__}")
    if not isinstance(noise, NoiseModel):
        raise FusionInputError(f"noise must be a NoiseModel, got {type(noise).__name__}")
    pf = cfg.metric_prefix
    model = _model_for(signals, noise, cfg)
    bias = _gyro_bias_prior(signals, noise, cfg, model)
    signals, noise, calib = _calibrate(signals, vehicle, noise, cfg, model, bias)
    nav = _navigate(signals, vehicle, cfg, model)
    noise, derived = _derive_settings(signals, vehicle, cfg, noise, nav)
    t = nav.t
    truth = _truth_on_grid(signals, t)
    want = set(cfg.estimators)
    est = _single_sensor_frames(nav, want, truth)
    dx_true = true_error_states(nav, signals, model)
    reports: dict = {"nav": nav, "true_errors": dx_true, "model": list(model.states)}
    reports["gyro_bias"] = bias
    excl = _nees_exclusions(cfg, noise, model, dx_true)
    M = nees_coordinates(excl, model)
    reports["nees_coordinates"] = [c for c in nees_coordinate_names(model) if c not in excl]
    problem, kf, series, metrics_cal = _full_filters(
        nav, vehicle, noise, cfg, model, (dx_true, M), calib, truth, est, reports
    )
    obs_rep, metrics_obs = None, {}
    if cfg.observability:
        obs_rep, metrics_obs = _observability(problem, kf, cfg, pf)
        reports["observability"] = obs_rep
    if "kf_observable" in want:
        ores, s, rep = _observable_estimate(problem, obs_rep, null_basis, cfg, M, dx_true)
        est["kf_observable"] = _error_frame(t, nav, ores.dx, truth)
        series["kf_observable"] = s
        reports["observable_filter"] = rep
        reports["observable_result"] = ores
    if "ukf" in want:
        pose0 = (float(nav.x_o[0]), float(nav.y_o[0]))
        est["ukf"] = _ukf_estimate(signals, vehicle, noise, cfg, t, pose0, truth)

    _mark_gaps(est, nav)
    metrics = _scores(est, series, cfg, truth)
    metrics.update(metrics_obs)
    metrics.update(metrics_cal)
    metrics.update({f"{pf}.derived.{k}": v for k, v in derived.items()})
    if bias is not None:
        metrics.update(bias.metrics(pf))
    cons, m_cons = _consistency(series, cfg, pf)
    metrics.update(m_cons)
    reports["consistency"] = cons
    reports["series"] = series
    return est, metrics, reports


# ---------------------------------------------------------------------------------------
# accel_noise: sampled — the accelerometer's white noise as sampled (issue 17)
# ---------------------------------------------------------------------------------------


#: The model feature of ``accel_noise: sampled`` for each accelerometer mechanisation.
_SAMPLED_FEATURE = {"trapezoid": "accel_sampled", "spline": "accel_spline"}


def _check_accel_noise(cfg: FusionConfig) -> None:
    """``accel_noise`` against the mechanisation and ``error_states``."""
    method = cfg.accel_method or cfg.nav_method
    if cfg.accel_noise == "sampled" and method not in _SAMPLED_FEATURE:
        raise FusionConfigError(
            f"fusion.accel_noise 'sampled' models the {' or '.join(_SAMPLED_FEATURE)} "
            f"mechanisation, not {method!r} (the leapfrog carries its own exact model)"
        )
    if cfg.tach_model == "sampled" and cfg.accel_noise != "sampled":
        raise FusionConfigError(
            "fusion.tach_model 'sampled' (the tachometer's spline kernel) needs "
            "accel_noise: sampled (both are written into the filter's discrete F, Q)"
        )
    if cfg.linearisation_noise == "derived" and (
        cfg.relinearise_at == "filtered" or cfg.linearisation == "navigation"
    ):
        raise FusionConfigError(
            "fusion.linearisation_noise 'derived' needs relinearise_at: smoothed or "
            "likelihood and a relinearised linearisation (the smoother's covariance at "
            "the linearisation point)"
        )
    if cfg.heading_column == "exact" and cfg.accel_noise != "sampled":
        raise FusionConfigError(
            "fusion.heading_column 'exact' needs accel_noise: sampled (it is written "
            "into the filter's discrete F)"
        )
    if cfg.tach_model == "sampled" and cfg.nav_method != "spline":
        raise FusionConfigError("fusion.tach_model 'sampled' models the spline odometry")
    listed = ({*_SAMPLED_FEATURE.values(), "tach_spline"}) & set(cfg.error_states)
    if listed:
        raise FusionConfigError(
            f"fusion.error_states: {sorted(listed)} are set by accel_noise: sampled, not listed"
        )


def _sampled_states(model: ErrorStateModel):
    """``(iw, kind)`` of the model's sampled-noise states (sampled_accel_block's)."""
    ix = model.index
    if "accel_spline" in model.features:
        iw = tuple(tuple(ix[f"du{j}_{a}a"] for j in range(3)) for a in "xy")
        return iw, "spline"
    return ((ix["dw_xa"],), (ix["dw_ya"],)), "trapezoid"


def _sampled_accel_setup(nav: NavSolution, noise: NoiseModel, model: ErrorStateModel, S, r_diag):
    """Σ₁ without the continuous white acceleration (in place), and
    ``(theta_c, r_xy, r_diag)``: R₂ of y₁, y₂ the regulariser alone (δX_a is now
    modelled exactly: no sampling jitter, :mod:`carfuse.fusion.sampled_accel`)."""
    if nav.accel_method == "leapfrog":
        raise FusionConfigError("fusion.accel_noise 'sampled' does not apply to the leapfrog")
    S[IVX, IVX] = S[IVY, IVY] = 0.0
    r_diag = np.array(r_diag, float)
    r_diag[..., :2] = noise.r_position_m**2
    r_xy = (noise.white("accel_x"), noise.white("accel_y"))
    return nav.theta_c, r_xy, r_diag


def _tach_states(model: ErrorStateModel) -> tuple[int, int]:
    """Indices of the tachometer kernel's states ``dv0_w, dv1_w`` (with δω₁ its basis z)."""
    return tuple(model.index[f"dv{j}_w"] for j in range(2))


def _sampled_discrete(problem: ErrorStateProblem, average: bool):
    """F_k, Q_k of a problem with the ``accel_sampled`` states: the closed form of the
    model (no continuous white acceleration), (S2) written in, then ``qd_add``."""
    F, Q = discretize_error_model_sequence(
        problem.t,
        problem.a_values,
        problem.S,
        None,
        average,
        problem.odometry_model,
        problem.model.pattern,
    )
    theta_c, r_xy, tach, hc_path = problem.sampled_accel
    iw, kind = _sampled_states(problem.model)
    sampled_accel_block(F, Q, problem.t, theta_c, r_xy, (IX_A, IY_A), (IVX, IVY), iw, kind)
    dfh = None  # heading_column: exact
    if hc_path is not None:
        dfh = heading_column_deviation(problem.t, *hc_path, average=average)
    if tach is None and dfh is not None:
        F[:, IX_O, ITH_O] += dfh[:, 0]
        F[:, IY_O, ITH_O] += dfh[:, 1]
    if tach is not None:
        pat = problem.model.pattern
        cols = [pat.index(rc) for rc in ((ITH_O, IW), (IX_O, IW), (IX_O, ITH_O), (IY_O, IW),
                                         (IY_O, ITH_O))]  # fmt: skip
        v = problem.a_values[:, cols]
        v = 0.5 * (v[1:] + v[:-1]) if average else v[:-1]
        rows = (IX_O, IY_O, ITH_O)
        dev = tach_step_deviation(problem.t, *tach[2], average=average)
        iv = _tach_states(problem.model)
        sampled_tach_block(F, Q, problem.t, v, *tach[:2], IW, iv, rows, dev, dfh)
    idx = np.arange(problem.model.n)
    Q[:, idx, idx] += problem.qd_add
    return F, Q
