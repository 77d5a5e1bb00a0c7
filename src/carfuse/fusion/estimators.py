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

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields

import numpy as np
import pandas as pd
from scipy.stats import chi2

from carfuse.fusion.cdkf import (
    KFResult,
    discretize_error_model_sequence,
    rts_smooth,
    run_cdkf,
)
from carfuse.fusion.error_model import (
    A_PATTERN,
    IVX,
    IVY,
    N_STATES,
    a_matrix_values,
    dense_from_values,
    measurement_matrix,
)
from carfuse.fusion.errors import FusionConfigError, FusionInputError
from carfuse.fusion.navigation import NavSolution, align_signals, navigate, wrap_angle
from carfuse.fusion.noise_model import NoiseModel
from carfuse.fusion.observability import (
    analyse_observability,
    decomposition_basis,
    spec_null_space,
)
from carfuse.model.vehicle import VehicleParams

__all__ = [
    "ESTIMATORS",
    "FILTER_ESTIMATORS",
    "FusionConfig",
    "ErrorStateProblem",
    "build_error_problem",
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
    "ukf_noise_from",
    "run_estimators",
]

#: All estimator names (metric names).
ESTIMATORS = ("odometry", "accelerometer", "compass", "kf_full", "kf_observable", "rts", "ukf")
#: Estimators with a covariance of the error state (NEES).
FILTER_ESTIMATORS = ("kf_full", "kf_observable", "rts")
_DEFAULT_ESTIMATORS = ("odometry", "accelerometer", "compass", "kf_full", "kf_observable", "rts")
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


@dataclass(frozen=True)
class FusionConfig:
    """Settings of :func:`run_estimators` (config section ``fusion``).

    Attributes
    ----------
    estimators : tuple of str
        Subset of :data:`ESTIMATORS` (``ukf`` only when listed).
    nav_method : {"spline", "trapezoid", "euler"}
        Integration of the navigation equations.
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
    linearisation : {"midpoint", "navigation"}
        Where A(t) is evaluated. ``navigation``: along the navigation solution, as the
        paper. ``midpoint``: a first filter pass along the navigation, then
        ``relinearise_passes`` passes with A at the midpoint between the navigation and
        the previous pass's *filtered* estimate of the truth (causal: the estimate at
        t_k uses data up to t_k). All filters (kf_full, kf_observable, rts) use the
        final A. The estimates still never enter the mechanisation (feedforward); they
        only move the linearisation point. Measured on the paper scenario: the NEES
        inside its band 0.60 → 0.89 of the time (the odometry's δθ² term, ~v δθ²/2,
        is otherwise an unmodelled position-error rate).
    relinearise_passes : int
        Extra passes for ``midpoint`` (≥ 1).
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
    tach_model : {"ar1_linear", "continuous"}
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
    """

    estimators: tuple[str, ...] = _DEFAULT_ESTIMATORS
    nav_method: str = "spline"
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
    nees_confidence: float = 0.95
    nees_exclude: tuple[str, ...] | None = None
    metric_prefix: str = "fusion"
    tach_model: str = "continuous"

    def __post_init__(self) -> None:
        est = tuple(self.estimators)
        object.__setattr__(self, "estimators", est)
        bad = [e for e in est if e not in ESTIMATORS]
        if bad:
            raise FusionConfigError(
                f"fusion.estimators: unknown {bad}; expected a subset of {ESTIMATORS}"
            )
        if "rts" in est and "kf_full" not in est:
            raise FusionConfigError("fusion.estimators: 'rts' needs 'kf_full'")
        if self.nav_method not in ("spline", "trapezoid", "euler"):
            raise FusionConfigError(f"fusion.nav_method: got {self.nav_method!r}")
        for name in ("nav_substeps", "obs_window", "obs_stride", "obs_n_blocks"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise FusionConfigError(f"fusion.{name}: expected an integer >= 1, got {v!r}")
        if self.tach_model not in ("ar1_linear", "continuous"):
            raise FusionConfigError(
                f"fusion.tach_model: expected 'ar1_linear' or 'continuous', got {self.tach_model!r}"
            )
        if self.linearisation not in ("midpoint", "navigation"):
            raise FusionConfigError(
                "fusion.linearisation: expected 'midpoint' or 'navigation', "
                f"got {self.linearisation!r}"
            )
        if (
            isinstance(self.relinearise_passes, bool)
            or not isinstance(self.relinearise_passes, int)
            or self.relinearise_passes < 1
        ):
            raise FusionConfigError(
                "fusion.relinearise_passes: expected an integer >= 1, "
                f"got {self.relinearise_passes!r}"
            )
        if not 0.0 < self.nees_confidence < 1.0:
            raise FusionConfigError(
                f"fusion.nees_confidence must be in (0, 1), got {self.nees_confidence}"
            )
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
        for key in ("estimators", "nees_exclude", "initial_pose", "initial_velocity"):
            if d.get(key) is not None:
                d[key] = tuple(d[key])
        return cls(**d)

    def to_dict(self) -> dict:
        """Plain-dict form (JSON-able)."""
        d = asdict(self)
        d["estimators"] = list(self.estimators)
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
    a_values : ndarray, shape (N, 17)
        A(t_k) on :data:`carfuse.fusion.error_model.A_PATTERN`.
    S : ndarray, shape (11, 11)
        Continuous process noise Σ₁.
    qd_add : ndarray, shape (N−1, 11)
        Extra discrete process noise per interval (diagonal).
    C : ndarray, shape (3, 11)
    r_diag : ndarray, shape (3,)
    Y : ndarray, shape (N, 3)
        Measurements (46)–(48), NaN at gaps.
    x0 : ndarray, shape (11,)
    P0 : ndarray, shape (11, 11)
    odometry_model : {"continuous", "ar1_linear"}
        δω₁ model of the propagation (:func:`carfuse.fusion.cdkf.run_cdkf`).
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

    def dense_A(self) -> np.ndarray:
        """A(t_k), shape (N, 11, 11)."""
        return dense_from_values(self.a_values)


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
    r = 0.5 * (noise.accel_x.r_white + noise.accel_y.r_white)
    return np.maximum(0.0, e**2 - 5.0 * r) * (h**2)[:, None] / 12.0


def build_error_problem(
    nav: NavSolution,
    vehicle: VehicleParams,
    noise: NoiseModel,
    cfg: FusionConfig,
    dx_lin: np.ndarray | None = None,
) -> ErrorStateProblem:
    """Assemble A(t), Σ₁, C, R₂, y, x₀, P₀ of (49)–(50) along a navigation solution.

    Parameters
    ----------
    nav : NavSolution
    vehicle : VehicleParams
    noise : NoiseModel
    cfg : FusionConfig
    dx_lin : ndarray, shape (N, 11), optional
        An estimate of the error state. When given, A is evaluated at the midpoint
        ``nav − dx_lin/2`` between the navigation solution and the estimated truth
        (θ_o, ω₁, θ_c, a_x, a_y): the Jacobian at the midpoint is the secant of
        ``f(nav) − f(nav − δX)`` to second order, so the linearisation error of
        (40)–(41), (28)–(29) drops from O(δ²) to O(δ³). Without it, A is taken along
        the navigation solution itself (the paper).
    """
    if dx_lin is None:
        h = np.zeros((nav.t.size, N_STATES))
    else:
        h = 0.5 * np.asarray(dx_lin, float)
        if h.shape != (nav.t.size, N_STATES):
            raise FusionInputError(
                f"build_error_problem: dx_lin must have shape {(nav.t.size, N_STATES)}, "
                f"got {h.shape}"
            )
    vals = a_matrix_values(
        vehicle,
        nav.theta_o - h[:, 2],
        nav.omega_m - h[:, 3],
        nav.delta_m,
        nav.theta_c - h[:, 10],
        nav.ax_m - h[:, 8],
        nav.ay_m - h[:, 9],
        noise.betas,
    )
    N = nav.t.size
    qd = np.zeros((max(N - 1, 1), N_STATES))
    if cfg.accel_step_noise and N > 1:
        q = accel_step_noise(nav, noise)
        qd[:, IVX] = q[:, 0]
        qd[:, IVY] = q[:, 1]
    return ErrorStateProblem(
        t=nav.t,
        a_values=vals,
        S=noise.process_noise(),
        qd_add=qd,
        C=measurement_matrix(),
        r_diag=noise.measurement_noise_diag(),
        Y=nav.measurements(),
        x0=np.zeros(N_STATES),
        P0=noise.initial_covariance(),
        odometry_model="ar1_linear" if cfg.tach_model == "ar1_linear" else "continuous",
    )


def true_error_states(nav: NavSolution, signals: Mapping[str, pd.DataFrame]) -> np.ndarray | None:
    """The true error state δX (measured − true) on the navigation grid, shape (N, 11).

    Needs ``truth_x, truth_y, truth_theta, truth_omega1, truth_vx, truth_vy,
    truth_accel_x, truth_accel_y``; returns None when any is missing.
    """
    if any(k not in signals for k in _TRUTH_ERR):
        return None
    sig = dict(signals)
    sig["_grid"] = pd.DataFrame({"t": nav.t, "value": np.zeros_like(nav.t)})
    _, tr, _ = align_signals(sig, _TRUTH_ERR, "_grid", unwrap=("truth_theta",))
    th = tr["truth_theta"]
    c, s = np.cos(th), np.sin(th)
    vxn = c * tr["truth_vx"] - s * tr["truth_vy"]
    vyn = s * tr["truth_vx"] + c * tr["truth_vy"]
    return np.column_stack(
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


def run_full_filter(problem: ErrorStateProblem, cfg: FusionConfig, store: bool = True) -> KFResult:
    """The continuous–discrete filter on the full 11-state error model."""
    return run_cdkf(
        problem.t,
        problem.a_values,
        A_PATTERN,
        problem.S,
        problem.C,
        problem.r_diag,
        problem.Y,
        problem.x0,
        problem.P0,
        qd_add=problem.qd_add,
        store_cov=store,
        store_F=store,
        average=cfg.average_A,
        odometry_model=problem.odometry_model,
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


def _trapz_cum(t: np.ndarray, f: np.ndarray, f0) -> np.ndarray:
    h = np.diff(t)
    inc = 0.5 * h[:, None] * (f[1:] + f[:-1])
    return np.asarray(f0)[None, :] + np.concatenate([np.zeros((1, f.shape[1])), np.cumsum(inc, 0)])


def run_observable_filter(
    problem: ErrorStateProblem,
    null_basis: np.ndarray,
    cfg: FusionConfig,
) -> ObservableFilterResult:
    """The paper's observable-subsystem filter (54)–(65) with a constant T.

    Parameters
    ----------
    problem : ErrorStateProblem
    null_basis : ndarray, shape (11, u)
        Orthonormal basis of the (constant) unobservable subspace.
    cfg : FusionConfig
    """
    T = decomposition_basis(null_basis)
    n = N_STATES
    u = null_basis.shape[1]
    r = n - u
    O, Nb = T[:, :r], T[:, r:]
    A = problem.dense_A()
    A1 = np.einsum("ji,kjl,lm->kim", O, A, O)  # Oᵀ A O  (62)
    A12 = np.einsum("ji,kjl,lm->kim", O, A, Nb)
    A2 = np.einsum("ji,kjl,lm->kim", Nb, A, O)
    A3 = np.einsum("ji,kjl,lm->kim", Nb, A, Nb)
    pat = [(i, j) for i in range(r) for j in range(r) if np.any(A1[:, i, j] != 0.0)]
    vals = np.stack([A1[:, i, j] for i, j in pat], axis=1)
    S1 = O.T @ problem.S @ O
    qd1 = np.einsum("ji,kj,jm->kim", O, problem.qd_add, O)
    off = qd1 - np.einsum("kii->ki", qd1)[:, :, None] * np.eye(r)[None]
    if np.max(np.abs(off), initial=0.0) > 1e-12 * max(1e-300, float(np.max(np.abs(qd1)))):
        raise FusionInputError(
            "run_observable_filter: the extra process noise is not diagonal in the decomposed "
            "coordinates; this decomposition basis is not supported"
        )
    C1 = problem.C @ O  # (63)
    fq = None
    if problem.odometry_model != "continuous":
        # a discrete model: the reduced F₁ = Oᵀ F O, Q₁ = Oᵀ Q O (F maps the unobservable
        # span, the position sums, onto itself, so Oᵀ F N = 0 and this is exact)
        F, Q = discretize_error_model_sequence(
            problem.t,
            problem.a_values,
            problem.S,
            problem.qd_add,
            cfg.average_A,
            problem.odometry_model,
        )
        fq = (np.einsum("ji,kjl,lm->kim", O, F, O), np.einsum("ji,kjl,lm->kim", O, Q, O))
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
        qd_add=np.einsum("kii->ki", qd1),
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
        # (64) = (41): δẎ_o = A₂₃ δθ_o + A₂₄ δω₁ ;  (65): δẎ_a = δV_ya
        rate_o = A[:, 1, 2] * dx[:, 2] + A[:, 1, 3] * dx[:, 3]
        rate_a = dx[:, IVY]
        ys = _trapz_cum(problem.t, np.column_stack([rate_o, rate_a]), dx[0, [1, 5]])
        dx = dx.copy()
        dx[:, 1] = ys[:, 0]
        dx[:, 5] = ys[:, 1]
    return ObservableFilterResult(
        T=T,
        z1=z1,
        P1=kf.P_filt,
        z2=z2,
        dx=dx,
        a3_max=float(np.max(np.abs(A3))),
        a12_max=float(np.max(np.abs(A12))),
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


def nees_coordinates(exclude=()) -> np.ndarray:
    """Columns of T = [O, N] (SPEC §8's null space) for the NEES coordinates kept, shape (11, k).

    Column order follows :data:`NEES_COORDS` (a test checks that
    :func:`decomposition_basis` of SPEC's null space gives exactly these directions).
    """
    T = decomposition_basis(spec_null_space())
    return T[:, [i for i, c in enumerate(NEES_COORDS) if c not in exclude]]


def nees(err: np.ndarray, P: np.ndarray, rel_tol: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    """Normalised estimation error squared ``eᵀ P⁺ e`` per step, with its degrees of freedom.

    P may be singular (a state known exactly at the start): the NEES uses the
    pseudo-inverse on the correlation matrix's range and the dof is its rank.

    Parameters
    ----------
    err : ndarray, shape (N, n)
        Estimate minus truth.
    P : ndarray, shape (N, n, n)
    rel_tol : float
        Eigenvalues of the correlation matrix below this (relative) are the null part.

    Returns
    -------
    nees : ndarray, shape (N,)
    dof : ndarray of int, shape (N,)
    """
    err = np.asarray(err, float)
    P = np.asarray(P, float)
    d = np.sqrt(np.clip(np.einsum("kii->ki", P), 0.0, None))
    pos = d > 0
    ds = np.where(pos, d, 1.0)
    Pc = P / (ds[:, :, None] * ds[:, None, :])
    Pc = np.where(pos[:, :, None] & pos[:, None, :], Pc, 0.0)
    es = np.where(pos, err / ds, 0.0)
    w, V = np.linalg.eigh(Pc)
    keep = w > rel_tol * np.max(w, axis=1, keepdims=True)
    proj = np.einsum("kij,ki->kj", V, es)
    val = np.sum(np.where(keep, proj**2 / np.where(keep, w, 1.0), 0.0), axis=1)
    return val, keep.sum(axis=1)


def chi2_band(dof, confidence: float = 0.95, n_runs: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Two-sided χ² band of the (run-averaged) NEES/NIS with ``dof`` degrees of freedom.

    For the average over ``n_runs`` independent runs, ``n_runs·NEES`` is χ² with
    ``n_runs·dof`` degrees of freedom.
    """
    dof = np.asarray(dof, float)
    a = 0.5 * (1.0 - confidence)
    k = n_runs * dof
    with np.errstate(invalid="ignore"):
        lo = np.where(k > 0, chi2.ppf(a, np.maximum(k, 1)) / n_runs, np.nan)
        hi = np.where(k > 0, chi2.ppf(1.0 - a, np.maximum(k, 1)) / n_runs, np.nan)
    return lo, hi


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
    out: dict[str, float] = {}
    if "truth_x" not in df:
        return out
    for ax in ("x", "y"):
        e = (df[ax] - df[f"truth_{ax}"]).to_numpy(float)
        if np.all(np.isfinite(e)):
            out[f"{prefix}.{name}.pos_err_{ax}_max_m"] = float(np.max(np.abs(e)))
            out[f"{prefix}.{name}.pos_err_{ax}_rms_m"] = float(np.sqrt(np.mean(e**2)))
    e = wrap_angle((df["theta"] - df["truth_theta"]).to_numpy(float))
    if np.all(np.isfinite(e)):
        out[f"{prefix}.{name}.heading_err_max_rad"] = float(np.max(np.abs(e)))
        out[f"{prefix}.{name}.heading_err_rms_rad"] = float(np.sqrt(np.mean(e**2)))
    return out


def ukf_noise_from(
    noise: NoiseModel, model: Mapping[str, float], pot_white_var: float = 1e-8
) -> dict:
    """The noise mapping of :func:`carfuse.fusion.ukf.run_ukf` equivalent to a NoiseModel."""
    T = noise.sample_time_s
    tn = noise.tachometer
    a = math.exp(-tn.beta_per_s * T)
    var = tn.stationary_var
    out = {
        "tachometer": {"a": a, "k2": var * (1 - a * a), "T_s": T},
        "compass": {
            "beta_per_s": noise.compass.beta_per_s,
            "stationary_std": math.sqrt(noise.compass.stationary_var),
        },
        "potentiometer": {"white_var": pot_white_var},
        "model": dict(model),
    }
    if noise.compass.r_white > 0:
        out["compass"]["white_var"] = noise.compass.r_white
    for k in ("accel_x", "accel_y"):
        s = getattr(noise, k)
        out[k] = {
            "white_var": max(s.r_white, 1e-12),
            "bias_rw_var": s.q_continuous * T,
            "bias0_var": max(s.initial_var, 1e-12),
            "T_s": T,
        }
    return out


def _frame(t, x, y, theta, truth) -> pd.DataFrame:
    d = {"t": t, "x": x, "y": y, "theta": theta}
    if truth is not None:
        d.update(truth)
    return pd.DataFrame(d)


def _initial_conditions(signals, cfg: FusionConfig):
    pose0, vel0 = cfg.initial_pose, cfg.initial_velocity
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
        Contracts signals: the five sensors, and ``truth_*`` for scoring.
    vehicle : VehicleParams
    noise : NoiseModel
    cfg : FusionConfig or mapping, optional
    null_basis : ndarray, shape (11, u), optional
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
        ``series`` (per estimator: ``nees``, ``nees_dof``, ``nis``, ``nis_dof`` arrays),
        ``nav`` (the :class:`NavSolution`), ``problem`` (the
        :class:`ErrorStateProblem`), ``kf`` (the full filter's :class:`KFResult`),
        ``true_errors`` (ndarray or None).
    """
    if not isinstance(cfg, FusionConfig):
        cfg = FusionConfig.from_dict(cfg)
    if not isinstance(vehicle, VehicleParams):
        raise FusionInputError(f"vehicle must be a VehicleParams, got {type(vehicle).__name__}")
    if not isinstance(noise, NoiseModel):
        raise FusionInputError(f"noise must be a NoiseModel, got {type(noise).__name__}")
    pf = cfg.metric_prefix
    pose0, vel0 = _initial_conditions(signals, cfg)
    nav = navigate(
        signals,
        vehicle,
        pose0,
        vel0,
        _prefilter_fn(cfg),
        cfg.nav_method,
        cfg.nav_substeps,
        cfg.grid_signal,
        "linear" if cfg.tach_model == "ar1_linear" else "spline",
    )
    t = nav.t
    truth = None
    if all(k in signals for k in ("truth_x", "truth_y", "truth_theta")):
        sig = dict(signals)
        sig["_grid"] = pd.DataFrame({"t": t, "value": np.zeros_like(t)})
        _, tr, _ = align_signals(
            sig, ("truth_x", "truth_y", "truth_theta"), "_grid", unwrap=("truth_theta",)
        )
        truth = {
            "truth_x": tr["truth_x"],
            "truth_y": tr["truth_y"],
            "truth_theta": tr["truth_theta"],
        }
    nan = np.full_like(t, np.nan)
    est: dict[str, pd.DataFrame] = {}
    want = set(cfg.estimators)
    if "odometry" in want:
        est["odometry"] = _frame(t, nav.x_o, nav.y_o, nav.theta_o, truth)
    if "accelerometer" in want:
        est["accelerometer"] = _frame(t, nav.x_a, nav.y_a, nan, truth)
    if "compass" in want:
        est["compass"] = _frame(t, nan, nan, nav.theta_c, truth)

    problem = build_error_problem(nav, vehicle, noise, cfg)
    dx_true = true_error_states(nav, signals)
    series: dict[str, dict] = {}
    reports: dict = {"nav": nav, "problem": problem, "true_errors": dx_true}
    excl = cfg.nees_exclude
    if excl is None:
        white = noise.accel_x.r_white + noise.accel_y.r_white > 0
        # the unobservable position sums are left out too: every filter's NEES is on
        # the observable subspace, one dof convention (carfuse.fusion.montecarlo)
        excl = ("dX_o-dX_a", "dY_o-dY_a", "dX_o+dX_a", "dY_o+dY_a")
        if cfg.prefilter is None and white:
            excl += ("dax", "day")
        if noise.compass.r_white == 0.0:
            excl += ("dtheta_c",)
    M = nees_coordinates(excl)
    reports["nees_coordinates"] = [c for c in NEES_COORDS if c not in excl]

    def nees_full(dx_est, P):
        return nees((dx_est - dx_true) @ M, np.einsum("ji,kjl,lm->kim", M, P, M))

    kf = None
    need_kf = bool(want & {"kf_full", "rts"}) or cfg.observability
    if cfg.linearisation == "midpoint" and (need_kf or "kf_observable" in want):
        for _ in range(cfg.relinearise_passes):
            first = run_full_filter(problem, cfg, store=False)
            problem = build_error_problem(nav, vehicle, noise, cfg, dx_lin=first.x_filt)
        reports["problem"] = problem
    if need_kf:
        kf = run_full_filter(problem, cfg, store=True)
        reports["kf"] = kf
    if "kf_full" in want:
        dxh = kf.x_filt
        est["kf_full"] = _frame(
            t, nav.x_o - dxh[:, 0], nav.y_o - dxh[:, 1], nav.theta_o - dxh[:, 2], truth
        )
        s = {"nis": kf.nis, "nis_dof": kf.nis_dof}
        if dx_true is not None:
            s["nees"], s["nees_dof"] = nees_full(dxh, kf.P_filt)
        series["kf_full"] = s
    if "rts" in want:
        xs, Ps = rts_smooth(kf)
        est["rts"] = _frame(
            t, nav.x_o - xs[:, 0], nav.y_o - xs[:, 1], nav.theta_o - xs[:, 2], truth
        )
        s = {}
        if dx_true is not None:
            s["nees"], s["nees_dof"] = nees_full(xs, Ps)
        series["rts"] = s

    obs_rep = None
    if cfg.observability:
        A_seq = problem.dense_A()
        scale = np.sqrt(np.maximum(np.mean(np.einsum("kii->ki", kf.P_filt), axis=0), 1e-300))
        obs_rep = analyse_observability(
            t,
            A_seq,
            problem.C,
            kf.F,
            problem.r_diag,
            scale,
            cfg.obs_n_blocks,
            cfg.obs_rel_tol_recursion,
            cfg.obs_rel_tol_gramian,
            cfg.obs_window,
            cfg.obs_stride,
        )
        obs_rep["scale"] = scale.tolist()
        reports["observability"] = obs_rep
        rec = obs_rep["recursion"]
        metrics_obs = {
            f"{pf}.observability.rank_min": rec["rank_min"],
            f"{pf}.observability.rank_max": rec["rank_max"],
        }
        if "gramian" in obs_rep:
            metrics_obs[f"{pf}.observability.gramian_rank_min"] = obs_rep["gramian"]["rank_min"]
            metrics_obs[f"{pf}.observability.gramian_rank_max"] = obs_rep["gramian"]["rank_max"]
        if "null_space_angle_to_spec_rad" in rec:
            metrics_obs[f"{pf}.observability.null_space_angle_to_spec_rad"] = rec[
                "null_space_angle_to_spec_rad"
            ]
    else:
        metrics_obs = {}

    if "kf_observable" in want:
        nb_source = "argument"
        if null_basis is None:
            nb_source = "spec_structural"
            null_basis = spec_null_space()
            rec = (obs_rep or {}).get("recursion", {})
            if (
                rec.get("null_space_basis") is not None
                and len(rec["null_space_basis"]) == 2
                and rec.get("null_space_max_angle_over_time_rad", 1.0) < 1e-6
            ):
                null_basis = np.asarray(rec["null_space_basis"]).T
                nb_source = "observability_recursion"
        ores = run_observable_filter(problem, np.asarray(null_basis, float), cfg)
        dxh = ores.dx
        est["kf_observable"] = _frame(
            t, nav.x_o - dxh[:, 0], nav.y_o - dxh[:, 1], nav.theta_o - dxh[:, 2], truth
        )
        s = {"nis": ores.kf.nis, "nis_dof": ores.kf.nis_dof}
        if dx_true is not None:
            r = ores.z1.shape[1]
            O = ores.T[:, :r]
            # the NEES coordinates that lie in the observable space: Z_M = Mᵀ O Z₁
            Mo = M[:, np.all(np.abs(M.T @ ores.T[:, r:]) < 1e-9, axis=1)]
            G = Mo.T @ O
            s["nees"], s["nees_dof"] = nees(
                ores.z1 @ G.T - dx_true @ Mo, np.einsum("ij,kjl,ml->kim", G, ores.P1, G)
            )
        series["kf_observable"] = s
        reports["observable_filter"] = {
            "null_basis_source": nb_source,
            "T": ores.T.tolist(),
            "a3_max": ores.a3_max,
            "a12_max": ores.a12_max,
            "recompute_y": cfg.observable_recompute_y,
        }
        reports["observable_result"] = ores

    if "ukf" in want:
        from carfuse.fusion.ukf import run_ukf

        unoise = (
            cfg.ukf_noise if cfg.ukf_noise is not None else ukf_noise_from(noise, cfg.ukf_model)
        )
        udf = run_ukf(signals, vehicle, unoise)
        ut = udf["t"].to_numpy(float)
        uth = np.unwrap(udf["theta"].to_numpy(float))
        est["ukf"] = _frame(
            t,
            np.interp(t, ut, udf["x"].to_numpy(float)),
            np.interp(t, ut, udf["y"].to_numpy(float)),
            np.interp(t, ut, uth),
            truth,
        )
        if pose0 is not None:
            # the UKF starts at (0, 0) in its own frame; report it in the log's frame
            est["ukf"]["x"] += pose0[0]
            est["ukf"]["y"] += pose0[1]

    metrics: dict[str, float] = {}
    for name, df in est.items():
        metrics.update(trajectory_metrics(df, name, pf))
    metrics.update(metrics_obs)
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
        cons[name] = c
        for k, v in c.items():
            if k.endswith("fraction") or k in ("nees_mean", "nis_mean"):
                metrics[f"{pf}.{name}.{k}"] = v
    if "rts" in est and "kf_full" in est and truth is not None:
        worse = [
            k
            for k in ("pos_err_x_rms_m", "pos_err_y_rms_m", "heading_err_rms_rad")
            if metrics[f"{pf}.rts.{k}"] > metrics[f"{pf}.kf_full.{k}"]
        ]
        metrics[f"{pf}.checks.rts_rms_not_worse_than_kf_full"] = not worse
    reports["consistency"] = cons
    reports["series"] = series
    return est, metrics, reports
