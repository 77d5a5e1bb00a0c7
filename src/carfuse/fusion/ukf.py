r"""Direct nonlinear filters (UKF, EKF) on the vehicle state, fusing all four sensors.

This is the *direct* counterpart of the paper's indirect feedforward filter (SPEC §7):
one nonlinear filter whose state is the vehicle's own state and whose process model is
the kinematics (1)–(4), with every sensor as a measurement. The UKF runs by default in a
compiled kernel (numba, ``cache=True``: :func:`_ukf_run`, all sigma points and steps in
one loop, no Python per step); ``backend="filterpy"`` runs the same filter through
``filterpy.kalman.UnscentedKalmanFilter``, the reference the kernel is tested against
step by step (state and covariance within 1e-9 of their σ; measured ~1e-12). The EKF
uses filterpy's ``ExtendedKalmanFilter``.

Cost (``benchmarks/bench_fusion_ukf.py``, 2 shared cores, one BLAS thread, CPU time):
on a 100 Hz log with all five sensors at every step (one RK4 sub-step) the compiled
kernel takes 7.5–11 µs per step against 470–600 µs for the filterpy backend in the
same run (53–63×), i.e. 3–4 s per hour of 100 Hz log; at T = 0.048 s (two sub-steps)
about 15 µs per step.

State (11, in this order; :data:`STATE_NAMES`)
    ``x, y`` [m], ``theta`` [rad] — pose of the reference point (1)–(3);
    ``omega1`` [rad/s], ``omega1_dot`` [rad/s²] — front-left wheel rate and its rate;
    ``delta`` [rad], ``omega_delta`` [rad/s] — steering angle and rate (4);
    ``bias_x, bias_y`` [m/s²] — accelerometer biases (34)–(35);
    ``tach_err`` [rad/s] — tachometer Gauss–Markov error δω₁ (36), (43);
    ``compass_err`` [rad] — compass Gauss–Markov error δθ_c (44)–(45).

Process model
    Over a step Δt the wheel rate and steering angle follow the integrated random walks
    :math:`ω_1(s) = ω_1 + \dot ω_1 s`, :math:`δ(s) = δ + ω_δ s` (white noise on
    :math:`\ddot ω_1` and :math:`\dot ω_δ`, intensities ``omega1_dot_rw_psd`` and
    ``omega_delta_rw_psd``), and the pose is integrated through
    :func:`carfuse.model.vehicle.pose_rates` (1)–(3) by classical RK4 with sub-steps of at
    most ``max_substep_s``. The biases are random walks (34)–(35); the tachometer and
    compass errors are first-order Gauss–Markov processes (33), (43), (45), discretised
    exactly: :math:`d_{k+1} = e^{-βΔt} d_k + u_k`, :math:`\operatorname{Var} u_k =
    σ^2 (1 - e^{-2βΔt})` with σ² the stationary variance. The process noise is additive
    on the ω₁/ω̇₁, δ/ω_δ, bias and Gauss–Markov states (exact discrete covariances of
    those linear sub-models); the pose receives its uncertainty only through the sigma
    points (the direct noise on the pose within one step, of order :math:`r^2 q Δt^5`,
    is negligible).

Measurements (design choice: the accelerometer is a *measurement*, not a process input)
    :math:`z = [ω_1 + δω_1,\ δ,\ θ + δθ_c,\ f_x + b_x,\ f_y + b_y]` with the specific
    force :math:`(f_x, f_y)` = :func:`carfuse.model.vehicle.specific_force` of
    ``(delta, omega1, omega_delta, omega1_dot)`` — it is this nonlinear measurement
    (centripetal terms :math:`∝ ω_1^2`) that lets the filter separate the wheel rate from
    the tachometer's correlated error. Each sensor adds its white-noise variance
    (``white_var``) to ``R``. The raw (not pre-filtered) accelerometer is used: the
    pre-filters' output has coloured noise, which a Kalman measurement model would
    misrepresent. Sensors may have different time bases: the filter steps through the
    sorted union of all sample times and updates with whichever sensors have a sample
    at that instant (a measurement vector of varying length). Compass innovations are
    wrapped to (−π, π]; ``theta`` is kept continuous (unwrapped).

Noise description (``noise`` mapping, all keys listed in :func:`parse_noise`)::

    {"tachometer":    {"a": 0.8, "k2": 0.0242},             # AR(1) at T_s (32)-(33), (43)
     "compass":       {"beta_per_s": 1.0, "stationary_std": 0.01},   # (45)
     "potentiometer": {"white_var": 1e-6},
     "accel_x":       {"white_var": 4e-4, "bias_rw_var": 1e-6, "bias0_var": 0.01},
     "accel_y":       {"white_var": 4e-4, "bias_rw_var": 1e-6, "bias0_var": 0.01},
     "model":         {"omega1_dot_rw_psd": 10.0, "omega_delta_rw_psd": 1.0}}

The per-sample entries (``a``, ``k2``, ``bias_rw_var``) refer to the sensor's sample time
``T_s`` (key ``T_s``, default: the median sample interval of that sensor's signal).

Tuning of ``model``
    The defaults (10 and 1) allow a sawtooth drive's abrupt changes of ω̇₁. On a smooth
    trajectory they are conservative: in ``tests/test_fusion_ukf.py``'s scenario the
    innovations' NIS is about 0.55 per measurement (1 if matched), the pose NEES about
    2.8 of 3; lowering them to (1, 0.01) brings the NIS to about 0.9 and leaves the
    errors within a few per cent (``benchmarks/bench_fusion_ukf.py``). X and Y are never
    measured: the position error grows like that of dead reckoning with a better wheel
    rate and heading, and the process model's own discretisation (inputs extrapolated
    linearly over a step) costs about 5 mm in 20 s at T = 0.048 s.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numba as nb
import numpy as np
import pandas as pd
from filterpy.kalman import ExtendedKalmanFilter, MerweScaledSigmaPoints, UnscentedKalmanFilter

from carfuse.fusion.errors import FusionInputError
from carfuse.fusion.nees_kernel import cholesky_lower
from carfuse.model.sensor_error import ar1_k2, ar1_to_gm, gm_to_ar1, stationary_var_gm
from carfuse.model.vehicle import VehicleParams, pose_rates, specific_force

__all__ = [
    "FilterInputError",
    "GaussMarkov",
    "MEASUREMENT_NAMES",
    "STATE_NAMES",
    "VehicleFilterNoise",
    "VehicleFilterResult",
    "filter_vehicle",
    "measurement_model",
    "parse_noise",
    "process_model",
    "process_noise",
    "run_ekf",
    "run_ukf",
]

#: Names of the state components, in order (also the output column names).
STATE_NAMES: tuple[str, ...] = (
    "x",
    "y",
    "theta",
    "omega1",
    "omega1_dot",
    "delta",
    "omega_delta",
    "bias_x",
    "bias_y",
    "tach_err",
    "compass_err",
)
#: Sensors used as measurements, in the order of the measurement vector.
MEASUREMENT_NAMES: tuple[str, ...] = (
    "tachometer",
    "potentiometer",
    "compass",
    "accel_x",
    "accel_y",
)
_IX, _IY, _ITH, _IW, _IWD, _ID, _IDD, _IBX, _IBY, _IDT, _IDC = range(11)
_NX = len(STATE_NAMES)
_COMPASS_Z = MEASUREMENT_NAMES.index("compass")
# Smallest measurement variance used, so S stays invertible for error-free sensors
# (a potentiometer the paper takes as exact): 1e-12 is far below any sensor here.
_R_FLOOR = 1e-12


class FilterInputError(FusionInputError):
    """Bad signals, noise description or initial state for the vehicle filters."""


@dataclass(frozen=True)
class GaussMarkov:
    """First-order Gauss–Markov error (33): ``ḋ = −β d + w``, stationary variance ``var``.

    Attributes
    ----------
    beta_per_s : float
        Inverse correlation time β [1/s] (β = −ln(a)/T for an AR(1) pole ``a`` at T).
    var : float
        Stationary variance σ² [unit²] (``k2 / (1 − a²)`` for the AR(1) of (32)).
    """

    beta_per_s: float
    var: float

    def discrete(self, dt: float) -> tuple[float, float]:
        """Pole ``a = exp(−β dt)`` and driving variance ``σ² (1 − a²)`` over ``dt`` [s]."""
        return gm_to_ar1(self.beta_per_s, 2.0 * self.beta_per_s * self.var, dt)


@dataclass(frozen=True)
class VehicleFilterNoise:
    """Noise model of the vehicle filters (SI units; built by :func:`parse_noise`).

    Attributes
    ----------
    tach : GaussMarkov
        Tachometer error δω₁ [rad/s] (43).
    compass : GaussMarkov
        Compass error δθ_c [rad] (45).
    tach_white_var, compass_white_var, pot_white_var : float
        White measurement noise variances [(rad/s)², rad², rad²].
    accel_white_var : tuple of 2 float
        Accelerometer white noise variance per sample, x and y [(m/s²)²].
    accel_bias_rw_psd : tuple of 2 float
        Bias random-walk intensity (34)–(35), x and y [(m/s²)²/s].
    accel_bias0 : tuple of 2 float
        Prior bias mean [m/s²].
    accel_bias0_var : tuple of 2 float
        Prior bias variance [(m/s²)²].
    omega1_dot_rw_psd : float
        Intensity of the white noise driving ω̇₁ [(rad/s²)²/s].
    omega_delta_rw_psd : float
        Intensity of the white noise driving ω_δ [(rad/s)²/s].
    """

    tach: GaussMarkov
    compass: GaussMarkov
    tach_white_var: float
    compass_white_var: float
    pot_white_var: float
    accel_white_var: tuple[float, float]
    accel_bias_rw_psd: tuple[float, float]
    accel_bias0: tuple[float, float]
    accel_bias0_var: tuple[float, float]
    omega1_dot_rw_psd: float
    omega_delta_rw_psd: float

    def white_vars(self) -> np.ndarray:
        """White measurement variances in :data:`MEASUREMENT_NAMES` order, shape (5,)."""
        r = np.array(
            [
                self.tach_white_var,
                self.pot_white_var,
                self.compass_white_var,
                self.accel_white_var[0],
                self.accel_white_var[1],
            ]
        )
        return np.maximum(r, _R_FLOOR)


# Key aliases: the first name is the canonical one; the others are the names the noise
# stage and carfuse.fusion.noise_model use for the same quantity.
_ALIASES = {
    "white_var": ("white_var", "r_white"),
    "T_s": ("T_s", "sample_time_s"),
    "kind": ("kind", "model"),
}
_GM_KEYS = {
    "a",
    "k2",
    "beta_per_s",
    "stationary_std",
    "stationary_var",
    "q_continuous",
    "white_var",
    "r_white",
    "T_s",
    "sample_time_s",
    "kind",
    "model",
}
_ACCEL_KEYS = {
    "white_var",
    "r_white",
    "bias_rw_var",
    "k2",
    "q_continuous",
    "bias0",
    "bias0_var",
    "T_s",
    "sample_time_s",
    "a",
    "kind",
    "model",
}
_POT_KEYS = {"white_var", "r_white", "k2", "a", "kind", "model"}
_MODEL_KEYS = {"omega1_dot_rw_psd", "omega_delta_rw_psd"}
_MODEL_DEFAULTS = {"omega1_dot_rw_psd": 10.0, "omega_delta_rw_psd": 1.0}
_ACCEL_BIAS0_VAR_DEFAULT = 0.01
_KINDS = {
    "gauss_markov": ("gauss_markov", "gm", "ar1"),
    "random_walk": ("random_walk", "rw", "random_walk_plus_white"),
    "white": ("white", "none"),
}


def _num(where: str, key: str, v, lo: float = 0.0, strict: bool = False) -> float:
    if isinstance(v, bool):
        raise FilterInputError(f"noise[{where!r}][{key!r}] must be a number, got {v!r}")
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise FilterInputError(f"noise[{where!r}][{key!r}] must be a number, got {v!r}") from None
    if not math.isfinite(f) or f < lo or (strict and f == lo):
        rel = ">" if strict else ">="
        raise FilterInputError(
            f"noise[{where!r}][{key!r}] must be finite and {rel} {lo}, got {v!r}"
        )
    return f


def _one_of(name: str, d: dict, keys: tuple[str, ...]) -> tuple[str, object] | None:
    """The one entry of ``d`` among ``keys`` (aliases or alternatives), or None."""
    given = [k for k in keys if k in d]
    if len(given) > 1:
        raise FilterInputError(f"noise[{name!r}]: give only one of {list(keys)}, got {given}")
    return (given[0], d[given[0]]) if given else None


def _section(
    noise: Mapping, name: str, allowed: set[str], kind: str, required: bool, strict: bool
) -> dict:
    if name not in noise:
        if required:
            raise FilterInputError(f"noise has no entry {name!r}; it has {sorted(noise)}")
        return {}
    d = noise[name]
    if not isinstance(d, Mapping):
        raise FilterInputError(f"noise[{name!r}] must be a mapping, got {type(d).__name__}")
    unknown = sorted(set(d) - allowed)
    if unknown and strict:
        raise FilterInputError(
            f"noise[{name!r}] has unknown key(s) {unknown}; allowed: {sorted(allowed)}"
        )
    d = {k: v for k, v in d.items() if k in allowed}
    label = _one_of(name, d, _ALIASES["kind"])
    if label is not None and kind in _KINDS and str(label[1]) not in _KINDS[kind]:
        raise FilterInputError(
            f"noise[{name!r}][{label[0]!r}] = {label[1]!r}: this filter models {name} as "
            f"{kind} (one of {list(_KINDS[kind])})"
        )
    return d


def _white(name: str, d: dict, default: float) -> float:
    got = _one_of(name, d, _ALIASES["white_var"])
    return default if got is None else _num(name, got[0], got[1])


def _sample_time(name: str, d: dict, default: float) -> float:
    got = _one_of(name, d, _ALIASES["T_s"])
    return default if got is None else _num(name, got[0], got[1], strict=True)


def _gm_from(name: str, d: dict, T_s: float) -> GaussMarkov:
    T = _sample_time(name, d, T_s)
    pole = _one_of(name, d, ("a", "beta_per_s"))
    if pole is None:
        raise FilterInputError(f"noise[{name!r}] needs 'a' (AR(1) pole at T_s) or 'beta_per_s'")
    if pole[0] == "a":
        a = _num(name, "a", pole[1])
        if not 0.0 < a < 1.0:
            raise FilterInputError(
                f"noise[{name!r}]['a'] must be in (0, 1) for a Gauss-Markov error, got {pole[1]!r}"
            )
        beta = ar1_to_gm(a, 0.0, T)[0]  # exact: same lag-T correlation (33)
    else:
        beta = _num(name, "beta_per_s", pole[1], strict=True)
        a = gm_to_ar1(beta, 0.0, T)[0]  # the pole at T, exp(−βT)
    size = _one_of(name, d, ("k2", "stationary_std", "stationary_var", "q_continuous"))
    if size is None:
        raise FilterInputError(
            f"noise[{name!r}] needs exactly one of 'k2', 'stationary_std', 'stationary_var', "
            f"'q_continuous'"
        )
    k, raw = size
    v = _num(name, k, raw)
    if k == "k2":
        var = stationary_var_gm(*ar1_to_gm(a, v, T))  # k²/(1 − a²) of (32)
    elif k == "stationary_std":
        var = v * v
    elif k == "q_continuous":
        var = stationary_var_gm(beta, v)  # ḋ = −βd + w, E[ww] = q δ
    else:
        var = v
    return GaussMarkov(beta_per_s=beta, var=var)


def parse_noise(
    noise: Mapping, sample_times: Mapping[str, float] | None = None, strict: bool = True
) -> VehicleFilterNoise:
    """Validate and convert the ``noise`` mapping of :func:`run_ukf`.

    Parameters
    ----------
    noise : mapping
        Per-sensor mappings. Aliases (give one name only): ``white_var`` = ``r_white``,
        ``T_s`` = ``sample_time_s``, ``kind`` = ``model`` (a label, checked against the
        model this filter uses), as in :mod:`carfuse.fusion.noise_model`.

        ``tachometer``, ``compass`` (Gauss–Markov (32)–(33), (43), (45); required)
            the pole: ``a`` (AR(1) pole at ``T_s``, in (0, 1)) *or* ``beta_per_s``
            [1/s]; the size, exactly one of ``k2`` (AR(1) driving variance per sample
            at ``T_s``), ``stationary_std``, ``stationary_var``, ``q_continuous`` (PSD
            of the driving noise, unit²/s) [unit = rad/s or rad]; optional
            ``white_var`` (additional white noise, default 0), ``T_s`` [s].
        ``potentiometer`` (optional)
            ``white_var`` (alias ``k2``) [rad²], default ``1e-6``; ``a`` must be 0 if
            given (no correlated error).
        ``accel_x``, ``accel_y`` (required)
            ``white_var`` [(m/s²)²] (required); the bias random walk (34)–(35): one of
            ``bias_rw_var`` (alias ``k2``; variance of the bias increment per sample at
            ``T_s``) [(m/s²)²] or ``q_continuous`` [(m/s²)²/s], default 0; ``bias0``
            [m/s²], default 0; ``bias0_var`` [(m/s²)²], default 0.01; ``a`` must be 1
            if given; ``T_s``.
        ``model`` (optional, the filter's own process noise)
            ``omega1_dot_rw_psd`` [(rad/s²)²/s], default 10; ``omega_delta_rw_psd``
            [(rad/s)²/s], default 1.

        The ``error_truth`` dictionaries of :func:`carfuse.sim.sensors.apply_sensor_models`
        are accepted as they are.
    sample_times : mapping of str to float, optional
        Default ``T_s`` [s] per sensor (the signals' median sample intervals); 0.048 s
        where absent.
    strict : bool
        Refuse keys not listed above (default; catches typos). ``False`` ignores them,
        e.g. test statistics stored beside the model by the noise stage.

    Returns
    -------
    VehicleFilterNoise
    """
    if isinstance(noise, VehicleFilterNoise):
        return noise
    if not isinstance(noise, Mapping):
        raise FilterInputError(
            f"noise must be a mapping of per-sensor mappings, got {type(noise).__name__}"
        )
    known = {*MEASUREMENT_NAMES, "model"}
    unknown = sorted(set(noise) - known)
    if unknown and strict:
        raise FilterInputError(f"noise has unknown entr(y/ies) {unknown}; allowed: {sorted(known)}")
    ts = {name: 0.048 for name in MEASUREMENT_NAMES}
    ts.update(sample_times or {})
    tach_d = _section(noise, "tachometer", _GM_KEYS, "gauss_markov", True, strict)
    comp_d = _section(noise, "compass", _GM_KEYS, "gauss_markov", True, strict)
    tach = _gm_from("tachometer", tach_d, ts["tachometer"])
    comp = _gm_from("compass", comp_d, ts["compass"])
    pot_d = _section(noise, "potentiometer", _POT_KEYS, "white", False, strict)
    if "a" in pot_d and _num("potentiometer", "a", pot_d["a"]) != 0.0:
        raise FilterInputError(
            "noise['potentiometer']['a'] must be 0: the filter models it as white"
        )
    pot_got = _one_of("potentiometer", pot_d, ("white_var", "r_white", "k2"))
    pot_var = 1e-6 if pot_got is None else _num("potentiometer", pot_got[0], pot_got[1])
    acc = []
    for name in ("accel_x", "accel_y"):
        d = _section(noise, name, _ACCEL_KEYS, "random_walk", True, strict)
        if _one_of(name, d, _ALIASES["white_var"]) is None:
            raise FilterInputError(f"noise[{name!r}] needs 'white_var' [(m/s^2)^2]")
        if "a" in d and _num(name, "a", d["a"]) != 1.0:
            raise FilterInputError(
                f"noise[{name!r}]['a'] must be 1: the bias is a random walk (34)-(35)"
            )
        T = _sample_time(name, d, ts[name])
        rw = _one_of(name, d, ("bias_rw_var", "k2", "q_continuous"))
        if rw is None:
            psd = 0.0
        elif rw[0] == "q_continuous":
            psd = _num(name, rw[0], rw[1])
        else:
            psd = _num(name, rw[0], rw[1]) / T  # per-sample increment variance → PSD (34)–(35)
        acc.append(
            (
                _white(name, d, 0.0),
                psd,
                _num(name, "bias0", d.get("bias0", 0.0), lo=-math.inf),
                _num(name, "bias0_var", d.get("bias0_var", _ACCEL_BIAS0_VAR_DEFAULT), strict=True),
            )
        )
    model = {
        **_MODEL_DEFAULTS,
        **_section(noise, "model", _MODEL_KEYS, "", False, strict),
    }
    return VehicleFilterNoise(
        tach=tach,
        compass=comp,
        tach_white_var=_white("tachometer", tach_d, 0.0),
        compass_white_var=_white("compass", comp_d, 0.0),
        pot_white_var=pot_var,
        accel_white_var=(acc[0][0], acc[1][0]),
        accel_bias_rw_psd=(acc[0][1], acc[1][1]),
        accel_bias0=(acc[0][2], acc[1][2]),
        accel_bias0_var=(acc[0][3], acc[1][3]),
        omega1_dot_rw_psd=_num(
            "model", "omega1_dot_rw_psd", model["omega1_dot_rw_psd"], strict=True
        ),
        omega_delta_rw_psd=_num(
            "model", "omega_delta_rw_psd", model["omega_delta_rw_psd"], strict=True
        ),
    )


def process_model(
    x: np.ndarray,
    dt: float,
    p: VehicleParams,
    noise: VehicleFilterNoise,
    max_substep_s: float = 0.025,
) -> np.ndarray:
    """Propagate states over ``dt`` (noise-free part of the process model).

    Parameters
    ----------
    x : ndarray, shape (..., 11)
        States (any leading shape, e.g. all sigma points at once).
    dt : float
        Step [s], ≥ 0.
    p : VehicleParams
    noise : VehicleFilterNoise
        Gives the Gauss–Markov poles.
    max_substep_s : float
        Largest RK4 sub-step of the pose integration [s].

    Returns
    -------
    ndarray, shape (..., 11)
    """
    x = np.asarray(x, dtype=float)
    out = x.copy()
    if dt == 0.0:
        return out
    n_sub = max(1, math.ceil(dt / max_substep_s - 1e-9))
    h = dt / n_sub
    w0, wd = x[..., _IW], x[..., _IWD]
    d0, dd = x[..., _ID], x[..., _IDD]
    X, Y, th = x[..., _IX], x[..., _IY], x[..., _ITH]

    def rates(s, th_):
        return pose_rates(p, th_, d0 + dd * s, w0 + wd * s)  # (1)–(3)

    s = 0.0
    for _ in range(n_sub):  # classical RK4 on (X, Y, θ)
        k1 = rates(s, th)
        k2 = rates(s + h / 2, th + h / 2 * k1[2])
        k3 = rates(s + h / 2, th + h / 2 * k2[2])
        k4 = rates(s + h, th + h * k3[2])
        X = X + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        Y = Y + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        th = th + h / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
        s += h
    out[..., _IX], out[..., _IY], out[..., _ITH] = X, Y, th
    out[..., _IW] = w0 + wd * dt
    out[..., _ID] = d0 + dd * dt  # (4)
    out[..., _IDT] = x[..., _IDT] * noise.tach.discrete(dt)[0]  # (43)
    out[..., _IDC] = x[..., _IDC] * noise.compass.discrete(dt)[0]  # (45)
    return out


def process_noise(dt: float, noise: VehicleFilterNoise) -> np.ndarray:
    """Discrete process noise covariance over ``dt`` [s], shape (11, 11).

    Exact for the linear sub-models: the integrated random walks ω₁/ω̇₁ and δ/ω_δ
    (``q [[Δt³/3, Δt²/2], [Δt²/2, Δt]]``), the bias random walks (34)–(35) and the
    Gauss–Markov errors (43), (45).
    """
    Q = np.zeros((_NX, _NX))
    for (i, j), q in (
        ((_IW, _IWD), noise.omega1_dot_rw_psd),
        ((_ID, _IDD), noise.omega_delta_rw_psd),
    ):
        Q[i, i] = q * dt**3 / 3
        Q[i, j] = Q[j, i] = q * dt**2 / 2
        Q[j, j] = q * dt
    Q[_IBX, _IBX] = noise.accel_bias_rw_psd[0] * dt  # (34)
    Q[_IBY, _IBY] = noise.accel_bias_rw_psd[1] * dt  # (35)
    Q[_IDT, _IDT] = noise.tach.discrete(dt)[1]  # (43)
    Q[_IDC, _IDC] = noise.compass.discrete(dt)[1]  # (45)
    return Q


def measurement_model(x: np.ndarray, p: VehicleParams) -> np.ndarray:
    """Predicted measurements, :data:`MEASUREMENT_NAMES` order.

    Parameters
    ----------
    x : ndarray, shape (..., 11)
    p : VehicleParams

    Returns
    -------
    ndarray, shape (..., 5)
        ``[ω₁ + δω₁ (36), δ, θ + δθ_c (44), f_x + b_x (19), f_y + b_y (20)]``.
    """
    x = np.asarray(x, dtype=float)
    fx, fy = specific_force(p, x[..., _ID], x[..., _IW], x[..., _IDD], x[..., _IWD])
    return np.stack(
        [
            x[..., _IW] + x[..., _IDT],  # (36)
            x[..., _ID],
            x[..., _ITH] + x[..., _IDC],  # (44)
            fx + x[..., _IBX],  # (19)
            fy + x[..., _IBY],  # (20)
        ],
        axis=-1,
    )


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class VehicleFilterResult:
    """Everything a vehicle filter run produced.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Filter instants [s] (the sorted union of the sensors' sample times).
    x : ndarray, shape (N, 11)
        Posterior means, :data:`STATE_NAMES` order.
    P : ndarray, shape (N, 11, 11)
        Posterior covariances.
    nis : ndarray, shape (N,)
        Normalised innovation squared of each update (NaN where none).
    n_z : ndarray of int, shape (N,)
        Number of measurements used at each instant (its χ² degrees of freedom).
    """

    t: np.ndarray
    x: np.ndarray
    P: np.ndarray
    nis: np.ndarray
    n_z: np.ndarray

    def to_frame(self) -> pd.DataFrame:
        """DataFrame: ``t``, ``x, y, theta``, ``var_x, var_y, var_theta, cov_xy``, then the
        other states and their variances ``var_<name>``."""
        cols: dict[str, np.ndarray] = {"t": self.t}
        for i, name in enumerate(STATE_NAMES[:3]):
            cols[name] = self.x[:, i]
        for i, name in enumerate(STATE_NAMES[:3]):
            cols[f"var_{name}"] = self.P[:, i, i]
        cols["cov_xy"] = self.P[:, _IX, _IY]
        for i, name in enumerate(STATE_NAMES[3:], start=3):
            cols[name] = self.x[:, i]
            cols[f"var_{name}"] = self.P[:, i, i]
        return pd.DataFrame(cols)


def _check_signals(signals: Mapping) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    if not isinstance(signals, Mapping):
        raise FilterInputError(
            f"signals must be a mapping name -> DataFrame, got {type(signals).__name__}"
        )
    missing = [n for n in MEASUREMENT_NAMES if n not in signals]
    if missing:
        raise FilterInputError(
            f"signals lacks {missing}; the filter needs {list(MEASUREMENT_NAMES)}"
        )
    out = {}
    for name in MEASUREMENT_NAMES:
        df = signals[name]
        if not isinstance(df, pd.DataFrame) or not {"t", "value"} <= set(df.columns):
            raise FilterInputError(
                f"signals[{name!r}] must be a DataFrame with columns 't' and 'value'"
            )
        t = df["t"].to_numpy(dtype=float)
        v = df["value"].to_numpy(dtype=float)
        keep = ~np.isnan(v)  # a NaN sample is a missing one (a marked gap): no update
        t, v = t[keep], v[keep]
        if t.size < 2:
            raise FilterInputError(f"signals[{name!r}] needs at least 2 samples, got {t.size}")
        for col, a in (("t", t), ("value", v)):
            bad = ~np.isfinite(a)
            if bad.any():
                raise FilterInputError(
                    f"signals[{name!r}].{col} must be finite; first non-finite at row "
                    f"{int(np.flatnonzero(bad)[0])}"
                )
        if (np.diff(t) <= 0).any():
            i = int(np.flatnonzero(np.diff(t) <= 0)[0])
            raise FilterInputError(
                f"signals[{name!r}].t must be strictly increasing; row {i + 1} ({t[i + 1]!r}) "
                f"<= row {i} ({t[i]!r})"
            )
        out[name] = (t, v)
    return out


def _default_prior(
    first: dict[str, float], nz: VehicleFilterNoise
) -> tuple[np.ndarray, np.ndarray]:
    """Prior at the first instant, centred on the first readings and broad compared with
    the sensor errors, so the first update (which uses the same readings) is not
    double-counting in effect: e.g. θ has prior std 0.1 rad against a 0.01 rad compass."""
    x0 = np.zeros(_NX)
    x0[_ITH] = first.get("compass", 0.0)
    x0[_IW] = first.get("tachometer", 0.0)
    x0[_ID] = first.get("potentiometer", 0.0)
    x0[_IBX], x0[_IBY] = nz.accel_bias0
    sd = np.zeros(_NX)
    sd[_IX] = sd[_IY] = 1e-5  # the origin is the start: position known (10 µm, for Cholesky)
    sd[_ITH] = max(0.1, 10 * math.sqrt(nz.compass.var + nz.compass_white_var))
    sd[_IW] = max(2.0, 10 * math.sqrt(nz.tach.var + nz.tach_white_var))
    sd[_IWD] = 10.0  # rad/s²: a hard start reaches a few rad/s² at this scale
    sd[_ID] = max(0.05, 10 * math.sqrt(nz.pot_white_var))
    sd[_IDD] = 1.0  # rad/s
    P0 = np.diag(sd**2)
    P0[_IBX, _IBX], P0[_IBY, _IBY] = nz.accel_bias0_var
    P0[_IDT, _IDT] = nz.tach.var
    P0[_IDC, _IDC] = nz.compass.var
    return x0, P0


class _SigmaVectorisedUKF(UnscentedKalmanFilter):
    """filterpy's UKF with ``fx`` and ``hx`` applied to all sigma points in one call.

    Same arithmetic as the base class, which calls ``fx``/``hx`` once per sigma point
    (numpy overhead on 23 scalar evaluations per step was 3/4 of the run time); here
    ``fx`` and ``hx`` accept arrays of states of shape (n_sigma, n). ``update`` evaluates
    ``hx`` on all sigma points first and hands the base class a look-up by the sigma
    point's bytes, so it does not depend on the order the base class visits them.
    """

    def compute_process_sigmas(self, dt, fx=None, **fx_args):
        fx = self.fx if fx is None else fx
        sigmas = self.points_fn.sigma_points(self.x, self.P)
        self.sigmas_f = np.asarray(fx(sigmas, dt, **fx_args), dtype=float)

    def update(self, z, R=None, UT=None, hx=None, **hx_args):
        hx = self.hx if hx is None else hx
        sig = np.ascontiguousarray(self.sigmas_f)
        self.sigmas_f = sig
        hs = np.asarray(hx(sig, **hx_args), dtype=float)
        table = {s.tobytes(): h for s, h in zip(sig, hs, strict=True)}
        super().update(z, R=R, UT=UT, hx=lambda s: table[np.ascontiguousarray(s).tobytes()])


class _NonlinearEKF(ExtendedKalmanFilter):
    """filterpy's EKF with a nonlinear state prediction (the base predicts ``F x + B u``)."""

    def __init__(self, dim_x, dim_z, fx):
        super().__init__(dim_x, dim_z)
        self._fx = fx
        self._dt = 0.0

    def predict_x(self, u=0):
        self.x = self._fx(self.x, self._dt)


def _jacobian(f, x: np.ndarray, m: int) -> np.ndarray:
    """Central finite-difference Jacobian of a row-vectorised ``f`` at ``x`` (shape (m, n)).

    Steps ``1e-6 max(1, |x_i|)``: truncation error O(h²) ~ 1e-12 against round-off
    ~ 1e-10 relative for these smooth functions.
    """
    n = x.size
    h = 1e-6 * np.maximum(1.0, np.abs(x))
    E = np.diag(h)
    fx = f(np.vstack([x + E, x - E]))
    return ((fx[:n] - fx[n:]) / (2 * h)[:, None]).T.reshape(m, n)


def _check_options(vehicle, method: str, sigma_alpha: float, max_substep_s: float, backend) -> str:
    """:func:`filter_vehicle`'s scalar options, checked (:class:`FilterInputError`);
    returns the backend (``None`` resolved: compiled for the UKF, filterpy for the EKF)."""
    if not isinstance(vehicle, VehicleParams):
        raise FilterInputError(f"vehicle must be a VehicleParams, got {type(vehicle).__name__}")
    if method not in ("ukf", "ekf"):
        raise FilterInputError(f"method must be 'ukf' or 'ekf', got {method!r}")
    if not (math.isfinite(sigma_alpha) and sigma_alpha > 0):
        raise FilterInputError(f"sigma_alpha must be > 0, got {sigma_alpha!r}")
    if not (math.isfinite(max_substep_s) and max_substep_s > 0):
        raise FilterInputError(f"max_substep_s must be > 0, got {max_substep_s!r}")
    if backend is None:
        return "compiled" if method == "ukf" else "filterpy"
    if backend not in ("compiled", "filterpy") or (backend == "compiled" and method == "ekf"):
        raise FilterInputError(
            f"backend must be 'compiled' (UKF only) or 'filterpy', got {backend!r} for {method!r}"
        )
    return backend


def _measurement_grid(sig: Mapping) -> tuple[np.ndarray, np.ndarray]:
    """The filter's instants (union of the sensors' stamps) and the readings on them.

    Returns
    -------
    t_all : ndarray, shape (n_t,)
        Sorted unique sample instants [s].
    Z : ndarray, shape (n_t, len(MEASUREMENT_NAMES))
        ``Z[k, j]``: reading of sensor j at instant k (NaN: no sample then).
    """
    t_all = np.unique(np.concatenate([t for t, _ in sig.values()]))
    Z = np.full((t_all.size, len(MEASUREMENT_NAMES)), np.nan)
    for j, name in enumerate(MEASUREMENT_NAMES):
        t, v = sig[name]
        Z[np.searchsorted(t_all, t), j] = v
    return t_all, Z


def _checked_prior(x0, P0, sig: Mapping, nz: VehicleFilterNoise) -> tuple[np.ndarray, np.ndarray]:
    """``x0``, ``P0`` as given (checked: finite, shapes (11,), (11, 11), P0 SPD) or,
    where None, :func:`_default_prior`'s from the first readings."""
    first = {name: float(sig[name][1][0]) for name in MEASUREMENT_NAMES}
    dx0, dP0 = _default_prior(first, nz)
    x0 = dx0 if x0 is None else np.asarray(x0, dtype=float)
    P0 = dP0 if P0 is None else np.asarray(P0, dtype=float)
    if x0.shape != (_NX,) or not np.isfinite(x0).all():
        raise FilterInputError(f"x0 must be a finite array of shape ({_NX},), got shape {x0.shape}")
    if P0.shape != (_NX, _NX) or not np.isfinite(P0).all():
        raise FilterInputError(f"P0 must be a finite array of shape ({_NX}, {_NX}), got {P0.shape}")
    if not np.allclose(P0, P0.T) or np.linalg.eigvalsh(0.5 * (P0 + P0.T)).min() <= 0:
        raise FilterInputError("P0 must be symmetric positive definite")
    return x0, P0


def _new_filter(method: str, sigma_alpha: float, fx, hx):
    """filterpy's filter for ``method``: the sigma-vectorised UKF (Van der Merwe points,
    β = 2, κ = 0) or the EKF with the nonlinear prediction ``fx``."""
    if method == "ukf":
        pts = MerweScaledSigmaPoints(_NX, alpha=sigma_alpha, beta=2.0, kappa=0.0)
        return _SigmaVectorisedUKF(_NX, len(MEASUREMENT_NAMES), 0.0, hx, fx, pts)
    return _NonlinearEKF(_NX, len(MEASUREMENT_NAMES), fx)


def _predict(kf, method: str, dt: float, fx, nz: VehicleFilterNoise) -> None:
    """Propagate ``kf`` over ``dt`` [s] (the EKF through the Jacobian of ``fx``)."""
    kf.Q = process_noise(dt, nz)
    if method == "ukf":
        kf.predict(dt=dt)
    else:
        kf.F = _jacobian(lambda X, dt=dt: fx(X, dt), kf.x, _NX)
        kf._dt = dt
        kf.predict()


def _update(kf, method: str, z_all: np.ndarray, idx: np.ndarray, r_white, hx) -> float:
    """Update ``kf`` with the readings ``z_all[idx]`` (the compass wrapped to the
    prediction's branch); returns the normalised innovation squared."""
    z = z_all[idx].copy()
    R = np.diag(r_white[idx])
    # Wrap the compass innovation: bring the reading to the branch of the prediction.
    if _COMPASS_Z in idx:
        jc = int(np.flatnonzero(idx == _COMPASS_Z)[0])
        pred = kf.x[_ITH] + kf.x[_IDC]
        z[jc] = pred + _wrap(z[jc] - pred)

    def h_sub(x, idx=idx):
        return hx(x)[..., idx]

    if method == "ukf":
        kf.update(z, R=R, hx=h_sub)  # 1-D z: filterpy 2.0 UKF expects shape (dim_z,)
    else:
        kf.update(
            z,
            HJacobian=lambda x, idx=idx: _jacobian(h_sub, x, idx.size),
            Hx=h_sub,
            R=R,
        )
    kf.P = 0.5 * (kf.P + kf.P.T)  # the updates are not symmetric to round-off
    y = np.asarray(kf.y, dtype=float).reshape(-1)
    return float(y @ np.asarray(kf.SI) @ y)


# ---------------------------------------------------------------- compiled UKF
# The same filter as the filterpy path (``backend="filterpy"``, kept as the reference
# that tests/test_fusion_ukf.py checks it against step by step): Van der Merwe points
# from the lower Cholesky factor of (λ + n) P, the unscented transform of
# :func:`process_model` and :func:`measurement_model` written out per sigma point,
# filterpy 2.0's redraw of the points from the prior before the update, the additive
# ``Q`` of :func:`process_noise` and ``R = diag(white_vars)``. The formulas below are
# compiled copies of those functions (numba cannot call the numpy versions); the tests
# pin each one to its numpy original.
_ar1_k2 = nb.njit(cache=True)(ar1_k2)
_stationary_var_gm = nb.njit(cache=True)(stationary_var_gm)


@nb.njit(cache=True)
def _gm_discrete(beta, var, dt):
    # GaussMarkov.discrete (gm_to_ar1 with q = 2βσ²; β > 0 here)
    a = math.exp(-beta * dt)
    return a, _ar1_k2(a, _stationary_var_gm(beta, 2.0 * beta * var))


@nb.njit(cache=True)
def _q_into(Q, dt, qn):
    # process_noise(dt) into Q; qn = (q_ω̇₁, q_ωδ, q_bx, q_by, β_t, σ²_t, β_c, σ²_c)
    Q[:, :] = 0.0
    for i, j, q in ((_IW, _IWD, qn[0]), (_ID, _IDD, qn[1])):
        Q[i, i] = q * dt**3 / 3
        Q[i, j] = q * dt**2 / 2
        Q[j, i] = Q[i, j]
        Q[j, j] = q * dt
    Q[_IBX, _IBX] = qn[2] * dt  # (34)
    Q[_IBY, _IBY] = qn[3] * dt  # (35)
    Q[_IDT, _IDT] = _gm_discrete(qn[4], qn[5], dt)[1]  # (43)
    Q[_IDC, _IDC] = _gm_discrete(qn[6], qn[7], dt)[1]  # (45)


@nb.njit(cache=True)
def _rates(geo, th, d, w):
    # pose_rates (1)-(3); geo = (r, L, a, b)
    wb = geo[2] + geo[3]
    s, c = math.sin(d), math.cos(d)
    rw = geo[0] * w
    vx = rw * (c + geo[1] * s / (2 * wb))
    vy = rw * (geo[3] * s / wb)
    ct, st = math.cos(th), math.sin(th)
    return vx * ct - vy * st, vx * st + vy * ct, rw * (s / wb)


@nb.njit(cache=True)
def _fx_point(S, i, dt, h, n_sub, geo, pole_t, pole_c):
    # process_model on sigma point S[i] in place (dt > 0): RK4 on (X, Y, θ) over n_sub steps
    w0, wd, d0, dd = S[i, _IW], S[i, _IWD], S[i, _ID], S[i, _IDD]
    X, Y, th = S[i, _IX], S[i, _IY], S[i, _ITH]
    s = 0.0
    for _ in range(n_sub):
        x1, y1, t1 = _rates(geo, th, d0 + dd * s, w0 + wd * s)
        sm = s + h / 2
        x2, y2, t2 = _rates(geo, th + h / 2 * t1, d0 + dd * sm, w0 + wd * sm)
        x3, y3, t3 = _rates(geo, th + h / 2 * t2, d0 + dd * sm, w0 + wd * sm)
        x4, y4, t4 = _rates(geo, th + h * t3, d0 + dd * (s + h), w0 + wd * (s + h))
        X = X + h / 6 * (x1 + 2 * x2 + 2 * x3 + x4)
        Y = Y + h / 6 * (y1 + 2 * y2 + 2 * y3 + y4)
        th = th + h / 6 * (t1 + 2 * t2 + 2 * t3 + t4)
        s += h
    S[i, _IX], S[i, _IY], S[i, _ITH] = X, Y, th
    S[i, _IW] = w0 + wd * dt
    S[i, _ID] = d0 + dd * dt  # (4)
    S[i, _IDT] *= pole_t  # (43)
    S[i, _IDC] *= pole_c  # (45)


@nb.njit(cache=True)
def _hx_point(x, geo, out):
    # measurement_model of one state: [ω₁ + δω₁, δ, θ + δθ_c, f_x + b_x, f_y + b_y]
    wb = geo[2] + geo[3]
    d, w, wdd, wdot = x[_ID], x[_IW], x[_IDD], x[_IWD]
    s, c = math.sin(d), math.cos(d)
    g1, g2, hh = c + geo[1] * s / (2 * wb), geo[3] * s / wb, s / wb
    dg1, dg2 = -s + geo[1] * c / (2 * wb), geo[3] * c / wb
    r = geo[0]
    yaw, vx, vy = r * w * hh, r * w * g1, r * w * g2
    out[0] = w + x[_IDT]  # (36)
    out[1] = d
    out[2] = x[_ITH] + x[_IDC]  # (44)
    out[3] = r * (wdot * g1 + w * dg1 * wdd) - yaw * vy + x[_IBX]  # (19)
    out[4] = r * (wdot * g2 + w * dg2 * wdd) + yaw * vx + x[_IBY]  # (20)


@nb.njit(cache=True)
def _chol(A, L):
    # lower Cholesky factor of A into L (zero above); False if A is not positive definite
    L[:, :] = 0.0
    return cholesky_lower(A, L, A.shape[0])


@nb.njit(cache=True)
def _sigma_points(x, P, c, S, A, L):
    # Van der Merwe points: x, x ± columns of chol(c P) (c = λ + n); False if P is not PD
    n = x.size
    for i in range(n):
        for j in range(n):
            A[i, j] = c * P[i, j]
    if not _chol(A, L):
        return False
    for j in range(n):
        S[0, j] = x[j]
    for k in range(n):
        for j in range(n):
            S[1 + k, j] = x[j] + L[j, k]
            S[1 + n + k, j] = x[j] - L[j, k]
    return True


@nb.njit(cache=True)
def _ut_mean_cov(S, Wm, Wc, m, mean, cov):
    # unscented transform of the first m columns of S: weighted mean and covariance
    n_s = S.shape[0]
    for j in range(m):
        acc = 0.0
        for i in range(n_s):
            acc += Wm[i] * S[i, j]
        mean[j] = acc
    for a in range(m):
        for b in range(a, m):
            acc = 0.0
            for i in range(n_s):
                acc += Wc[i] * (S[i, a] - mean[a]) * (S[i, b] - mean[b])
            cov[a, b] = acc
            cov[b, a] = acc


@nb.njit(cache=True)
def _inv_spd(A, m, L, Ai):
    # inverse of the leading m×m block of the SPD matrix A (by its Cholesky factor)
    if not _chol(A[:m, :m], L[:m, :m]):
        return False
    for col in range(m):  # Y = L⁻¹ by forward substitution, into Ai's lower triangle
        for i in range(m):
            s = 1.0 if i == col else 0.0
            for k in range(col, i):
                s -= L[i, k] * Ai[k, col]
            Ai[i, col] = s / L[i, i] if i >= col else 0.0
    for a in range(m):  # A⁻¹ = Yᵀ Y, built in place from the bottom row up
        for b in range(a, m):
            s = 0.0
            for k in range(b, m):
                s += Ai[k, a] * Ai[k, b]
            L[a, b] = s
    for a in range(m):
        for b in range(a, m):
            Ai[a, b] = L[a, b]
            Ai[b, a] = L[a, b]
    return True


@nb.njit(cache=True)
def _ukf_update(S, x, P, zk, r_white, geo, Wm, Wc, w):
    # filterpy's UKF.update with the readings of zk that are not NaN; returns (m, NIS),
    # m = -1 if the innovation covariance is not positive definite
    n_s, n = S.shape
    H, hrow, zp, Sz, L, SI, y, Pxz, K = w
    idx = np.flatnonzero(~np.isnan(zk))
    m = idx.size
    if m == 0:
        return 0, np.nan
    for i in range(n_s):
        _hx_point(S[i], geo, hrow)
        for j in range(m):
            H[i, j] = hrow[idx[j]]
    _ut_mean_cov(H, Wm, Wc, m, zp, Sz)
    for j in range(m):
        Sz[j, j] += r_white[idx[j]]
        z = zk[idx[j]]
        if idx[j] == _COMPASS_Z:  # the reading on the prediction's branch
            pred = x[_ITH] + x[_IDC]
            z = pred + ((z - pred + np.pi) % (2 * np.pi) - np.pi)
        y[j] = z - zp[j]
    if not _inv_spd(Sz, m, L, SI):
        return -1, np.nan
    for a in range(n):  # cross-covariance Pxz and gain K = Pxz S⁻¹
        for j in range(m):
            acc = 0.0
            for i in range(n_s):
                acc += Wc[i] * (S[i, a] - x[a]) * (H[i, j] - zp[j])
            Pxz[a, j] = acc
    for a in range(n):
        for j in range(m):
            acc = 0.0
            for jj in range(m):
                acc += Pxz[a, jj] * SI[jj, j]
            K[a, j] = acc
    nis = 0.0
    for j in range(m):
        for jj in range(m):
            nis += y[j] * SI[j, jj] * y[jj]
    for a in range(n):
        for j in range(m):
            x[a] += K[a, j] * y[j]
    for a in range(n):  # P − K S Kᵀ = P − Pxz Kᵀ, symmetrised
        for b in range(a, n):
            acc = 0.0
            for j in range(m):
                acc += Pxz[a, j] * K[b, j] + Pxz[b, j] * K[a, j]
            v = 0.5 * (P[a, b] + P[b, a] - acc)
            P[a, b] = v
            P[b, a] = v
    return m, nis


@nb.njit(cache=True)
def _ukf_predict(S, x, P, dt, geo, qn, max_substep_s, Wm, Wc, c, A, L, Q):
    # filterpy's UKF.predict: points of (x, P) through process_model, mean and covariance
    # plus Q, then the points redrawn from the prior; False if P is not positive definite
    n_s = S.shape[0]
    if not _sigma_points(x, P, c, S, A, L):
        return False
    if dt != 0.0:  # process_model is the identity over dt = 0
        n_sub = max(1, math.ceil(dt / max_substep_s - 1e-9))
        h = dt / n_sub
        pole_t = _gm_discrete(qn[4], qn[5], dt)[0]
        pole_c = _gm_discrete(qn[6], qn[7], dt)[0]
        for i in range(n_s):
            _fx_point(S, i, dt, h, n_sub, geo, pole_t, pole_c)
    _ut_mean_cov(S, Wm, Wc, x.size, x, P)
    _q_into(Q, dt, qn)
    P += Q
    return _sigma_points(x, P, c, S, A, L)


@nb.njit(cache=True)
def _ukf_run(t, Z, x0, P0, r_white, geo, qn, max_substep_s, Wm, Wc, c, xs, Ps, nis, n_z):
    # the whole run; returns -1, or the instant at which a covariance lost definiteness
    n = x0.size
    nm = Z.shape[1]
    n_s = 2 * n + 1
    x, P = x0.copy(), P0.copy()
    S = np.empty((n_s, n))
    A, L, Q = np.empty((n, n)), np.empty((n, n)), np.empty((n, n))
    w = (
        np.empty((n_s, nm)),
        np.empty(nm),
        np.empty(nm),
        np.empty((nm, nm)),
        np.empty((nm, nm)),
        np.empty((nm, nm)),
        np.empty(nm),
        np.empty((n, nm)),
        np.empty((n, nm)),
    )
    t_prev = t[0]
    for k in range(t.size):
        dt = t[k] - t_prev
        t_prev = t[k]
        if not _ukf_predict(S, x, P, dt, geo, qn, max_substep_s, Wm, Wc, c, A, L, Q):
            return k
        m, v = _ukf_update(S, x, P, Z[k], r_white, geo, Wm, Wc, w)
        if m < 0:
            return k
        n_z[k] = m
        nis[k] = v
        xs[k] = x
        Ps[k] = P
    return -1


def filter_vehicle(
    signals: Mapping[str, pd.DataFrame],
    vehicle: VehicleParams,
    noise,
    x0=None,
    P0=None,
    *,
    method: str = "ukf",
    sigma_alpha: float = 1.0,
    max_substep_s: float = 0.025,
    strict_noise: bool = True,
    backend: str | None = None,
) -> VehicleFilterResult:
    """Run the UKF or EKF over the logs of the four sensors.

    Parameters
    ----------
    signals : mapping of str to DataFrame
        ``accel_x, accel_y`` [m/s²], ``tachometer`` [rad/s], ``potentiometer`` [rad],
        ``compass`` [rad], each with columns ``t`` [s] and ``value`` (contracts' names;
        other entries are ignored).
    vehicle : VehicleParams
        Geometry used by (1)–(3) and the specific force.
    noise : mapping or VehicleFilterNoise
        See :func:`parse_noise`.
    x0 : array_like, shape (11,), optional
        State at the first instant, :data:`STATE_NAMES` order. Default: pose (0, 0,
        first compass reading), first tachometer and potentiometer readings, zero rates,
        biases ``bias0``, zero Gauss–Markov errors.
    P0 : array_like, shape (11, 11), optional
        Its covariance; default diagonal, broad against the sensors' errors (see the
        source of ``_default_prior``).
    method : {"ukf", "ekf"}
    sigma_alpha : float
        Spread α of the Van der Merwe sigma points (β = 2, κ = 0). The default 1 gives
        non-negative covariance weights (W₀ᶜ = 2, the rest 1/(2n)), so the predicted
        covariance stays positive semi-definite; α ≪ 1 gives W₀ ≈ −1/α² ≈ −10⁶ here.
    max_substep_s : float
        Largest RK4 sub-step of the pose integration [s].
    strict_noise : bool
        Passed to :func:`parse_noise` as ``strict``.
    backend : {None, "compiled", "filterpy"}
        ``"compiled"`` (the UKF's default): the numba kernel :func:`_ukf_run`, the same
        filter as filterpy's step by step (``tests/test_fusion_ukf.py``: state and
        covariance within 1e-9 relative of it over the test scenario);
        ``"filterpy"``: ``filterpy.kalman.UnscentedKalmanFilter`` with the sigma points
        vectorised (the reference), and the only backend of the EKF (its default).

    Returns
    -------
    VehicleFilterResult
    """
    backend = _check_options(vehicle, method, sigma_alpha, max_substep_s, backend)
    sig = _check_signals(signals)
    nz = parse_noise(
        noise, {k: float(np.median(np.diff(t))) for k, (t, _) in sig.items()}, strict=strict_noise
    )
    t_all, Z = _measurement_grid(sig)
    x0, P0 = _checked_prior(x0, P0, sig, nz)
    run = _run_compiled if backend == "compiled" else _run_filterpy
    return run(t_all, Z, x0, P0, vehicle, nz, method, sigma_alpha, max_substep_s)


def _kernel_params(vehicle: VehicleParams, nz: VehicleFilterNoise):
    """The kernel's ``geo = (r, L, a, b)`` and ``qn = (q_ω̇₁, q_ωδ, q_bx, q_by, β_t, σ²_t,
    β_c, σ²_c)`` (see :func:`process_noise`)."""
    geo = np.array([vehicle.r, vehicle.L, vehicle.a, vehicle.b])
    qn = np.array(
        [
            nz.omega1_dot_rw_psd,
            nz.omega_delta_rw_psd,
            *nz.accel_bias_rw_psd,
            nz.tach.beta_per_s,
            nz.tach.var,
            nz.compass.beta_per_s,
            nz.compass.var,
        ]
    )
    return geo, qn


def _run_compiled(t_all, Z, x0, P0, vehicle, nz, method, sigma_alpha, max_substep_s):
    """:func:`filter_vehicle`'s UKF by the compiled kernel :func:`_ukf_run`."""
    pts = MerweScaledSigmaPoints(_NX, alpha=sigma_alpha, beta=2.0, kappa=0.0)
    c = sigma_alpha**2 * (_NX + 0.0)  # λ + n, λ = α²(n + κ) − n
    geo, qn = _kernel_params(vehicle, nz)
    n_t = t_all.size
    xs, Ps = np.empty((n_t, _NX)), np.empty((n_t, _NX, _NX))
    nis, n_z = np.full(n_t, np.nan), np.zeros(n_t, dtype=np.int64)
    k = _ukf_run(
        t_all, Z, x0, P0, nz.white_vars(), geo, qn, float(max_substep_s), pts.Wm, pts.Wc, c,
        xs, Ps, nis, n_z,
    )  # fmt: skip
    if k >= 0:
        raise FilterInputError(
            f"UKF covariance lost positive definiteness at t = {t_all[k]!r} s (instant {k}): "
            "check the noise settings, x0 and P0"
        )
    return VehicleFilterResult(t=t_all, x=xs, P=Ps, nis=nis, n_z=n_z)


def _run_filterpy(t_all, Z, x0, P0, vehicle, nz, method, sigma_alpha, max_substep_s):
    """:func:`filter_vehicle` by filterpy's filters (the UKF's reference; the EKF)."""
    n_t = t_all.size
    r_white = nz.white_vars()

    def fx(x, dt):
        return process_model(x, dt, vehicle, nz, max_substep_s)

    def hx(x):
        return measurement_model(x, vehicle)

    kf = _new_filter(method, sigma_alpha, fx, hx)
    kf.x = x0.copy()
    kf.P = P0.copy()
    xs = np.empty((n_t, _NX))
    Ps = np.empty((n_t, _NX, _NX))
    nis = np.full(n_t, np.nan)
    n_z = np.zeros(n_t, dtype=int)
    t_prev = t_all[0]
    for k in range(n_t):
        try:
            dt = float(t_all[k] - t_prev)
            t_prev = t_all[k]
            # At the first instant a zero-length, noise-free prediction (exact for the unscented
            # transform) draws the sigma points that filterpy's update needs.
            if k > 0 or method == "ukf":
                _predict(kf, method, dt, fx, nz)
            idx = np.flatnonzero(~np.isnan(Z[k]))
            if idx.size:
                nis[k] = _update(kf, method, Z[k], idx, r_white, hx)
                n_z[k] = idx.size
        except np.linalg.LinAlgError as e:
            raise FilterInputError(
                f"{method.upper()} covariance lost positive definiteness at t = {t_all[k]!r} s "
                f"(instant {k}): check the noise settings, x0 and P0 ({e})"
            ) from e
        xs[k] = kf.x
        Ps[k] = kf.P
    return VehicleFilterResult(t=t_all, x=xs, P=Ps, nis=nis, n_z=n_z)


def run_ukf(
    signals: Mapping[str, pd.DataFrame], vehicle: VehicleParams, noise, x0=None, P0=None, **kw
) -> pd.DataFrame:
    """Unscented Kalman filter on the vehicle state; see :func:`filter_vehicle`.

    Returns
    -------
    DataFrame
        Columns ``t`` [s], ``x, y`` [m], ``theta`` [rad], ``var_x, var_y`` [m²],
        ``var_theta`` [rad²], ``cov_xy`` [m²], then ``omega1, omega1_dot, delta,
        omega_delta, bias_x, bias_y, tach_err, compass_err`` each followed by its
        ``var_<name>``; one row per filter instant.
    """
    return filter_vehicle(signals, vehicle, noise, x0, P0, method="ukf", **kw).to_frame()


def run_ekf(
    signals: Mapping[str, pd.DataFrame], vehicle: VehicleParams, noise, x0=None, P0=None, **kw
) -> pd.DataFrame:
    """Extended Kalman filter (finite-difference Jacobians) on the same model as :func:`run_ukf`."""
    return filter_vehicle(signals, vehicle, noise, x0, P0, method="ekf", **kw).to_frame()
