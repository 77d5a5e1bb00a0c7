r"""Noise intensities of the fused error model (49)–(50): Q, R and the initial P.

Each sensor error of SPEC §6 is one small linear stochastic process,

.. math:: \dot d = -β\, d + w,\qquad E[w(t)w(s)] = q\,δ(t-s),

plus, optionally, white noise of variance ``r_white`` per sample on top of it:

* tachometer: first-order Gauss–Markov (43), ``β = 0.2/T`` in the paper;
* accelerometer axes: random-walk bias (34)–(35), ``β = 0``; the white part of the
  accelerometer enters the velocity errors :math:`δV` as a white acceleration of
  power spectral density ``r_white · T`` (the sampled white noise, integrated);
* compass: first-order Gauss–Markov (45), ``β = 1 s⁻¹``; its white part is
  measurement noise of :math:`y_3` (48).

A :class:`SensorNoise` is built from the per-sensor dicts the noise stage writes
(``kind``/``model``, ``a``, ``k2``, ``beta_per_s``, ``q_continuous``, ``r_white``, …,
see :meth:`SensorNoise.from_dict`) or from the simulator's ``error_truth``; a
:class:`NoiseModel` collects the four and the filter's own settings and produces the
continuous process-noise matrix :math:`Σ_1 = G Q_c G^T` (11), the measurement noise
:math:`R_2` (12) and the initial covariance :math:`P_0`.

Conversion from an AR(1) error :math:`d_i = a d_{i-1} + k n_i` (32) at sample time ``T``:
``exact`` (default) keeps the lag-T correlation and the stationary variance,
:math:`β = -\ln a / T`, :math:`q = 2β k^2/(1-a^2)`; ``paper`` uses (33),
:math:`β = (1-a)/T`, :math:`q = k^2/T`. For :math:`a = 1` (random walk) both give
:math:`β = 0`, :math:`q = k^2/T`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from carfuse.fusion.derived_noise import accel_white_position_var
from carfuse.fusion.error_model import (
    IAX,
    IAY,
    ITH_C,
    ITH_O,
    IVX,
    IVY,
    IW,
    IX_A,
    IX_O,
    IY_A,
    IY_O,
    N_MEAS,
    N_STATES,
)
from carfuse.fusion.errors import FusionConfigError

__all__ = ["SensorNoise", "NoiseModel", "KINDS"]

#: Error-model kinds a sensor can have.
KINDS = ("gauss_markov", "random_walk", "white", "none")

_KIND_ALIASES = {
    "gauss_markov": "gauss_markov",
    "gm": "gauss_markov",
    "ar1": "gauss_markov",
    "random_walk": "random_walk",
    "rw": "random_walk",
    "random_walk_plus_white": "random_walk",
    "gauss_markov_plus_white": "gauss_markov",  # r_white is read separately
    "white": "white",
    "none": "none",
}


def _num(d: Mapping, key: str, where: str) -> float:
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise FusionConfigError(f"{where}.{key}: expected a finite number, got {v!r}")
    return float(v)


@dataclass(frozen=True)
class SensorNoise:
    """One sensor's error process :math:`\\dot d = -β d + w` (+ white noise).

    Attributes
    ----------
    kind : {"gauss_markov", "random_walk", "white", "none"}
    beta_per_s : float
        β [1/s], ≥ 0 (0 for a random walk; > 0 for Gauss–Markov).
    q_continuous : float
        Power spectral density q of the driving noise w [unit²/s], ≥ 0.
    r_white : float
        Variance of additive white noise per sample [unit²], ≥ 0.
    init_std : float or None
        Standard deviation of the error at the first sample [unit]; ``None`` means
        the stationary one for Gauss–Markov and 0 otherwise.
    """

    kind: str
    beta_per_s: float = 0.0
    q_continuous: float = 0.0
    r_white: float = 0.0
    init_std: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise FusionConfigError(f"SensorNoise.kind must be one of {KINDS}, got {self.kind!r}")
        for name in ("beta_per_s", "q_continuous", "r_white"):
            v = getattr(self, name)
            if not math.isfinite(v) or v < 0:
                raise FusionConfigError(f"SensorNoise.{name} must be finite and >= 0, got {v!r}")
        if self.kind == "gauss_markov" and self.beta_per_s <= 0:
            raise FusionConfigError(
                "SensorNoise.beta_per_s must be > 0 for a Gauss-Markov error, "
                f"got {self.beta_per_s}"
            )
        if self.kind == "random_walk" and self.beta_per_s != 0:
            raise FusionConfigError(
                f"SensorNoise.beta_per_s must be 0 for a random walk, got {self.beta_per_s}"
            )
        if self.init_std is not None and (not math.isfinite(self.init_std) or self.init_std < 0):
            raise FusionConfigError(f"SensorNoise.init_std must be >= 0, got {self.init_std!r}")

    @property
    def stationary_var(self) -> float:
        """Stationary variance q/(2β) of a Gauss–Markov error [unit²] (inf for a random walk)."""
        if self.kind == "gauss_markov":
            return self.q_continuous / (2.0 * self.beta_per_s)
        if self.kind == "random_walk" and self.q_continuous > 0:
            return math.inf
        return 0.0

    @property
    def initial_var(self) -> float:
        """Variance of the error at the first sample [unit²]."""
        if self.init_std is not None:
            return self.init_std**2
        return self.stationary_var if self.kind == "gauss_markov" else 0.0

    @classmethod
    def from_ar1(
        cls,
        a: float,
        k2: float,
        sample_time_s: float,
        r_white: float = 0.0,
        rule: str = "exact",
        init_std: float | None = None,
    ) -> SensorNoise:
        """Continuous model of the AR(1) error ``d_i = a d_{i-1} + k n_i`` (32)–(33).

        Parameters
        ----------
        a : float
            Pole in (0, 1] (1: random walk).
        k2 : float
            Driving-noise variance k² per sample [unit²].
        sample_time_s : float
            T [s] at which ``a`` and ``k2`` hold.
        r_white : float
            White-noise variance per sample [unit²].
        rule : {"exact", "paper"}
            ``exact``: β = −ln(a)/T, q = 2βk²/(1−a²) (same lag-T correlation and
            stationary variance); ``paper``: β = (1−a)/T, q = k²/T as in (33).
        """
        if not (0.0 < a <= 1.0):
            raise FusionConfigError(f"AR(1) pole a must be in (0, 1], got {a!r}")
        if k2 < 0 or sample_time_s <= 0:
            raise FusionConfigError(
                f"AR(1) needs k2 >= 0 and sample_time_s > 0, got k2={k2!r}, T={sample_time_s!r}"
            )
        if a == 1.0:
            return cls("random_walk", 0.0, k2 / sample_time_s, r_white, init_std)
        if rule == "exact":
            beta = -math.log(a) / sample_time_s
            q = 2.0 * beta * k2 / (1.0 - a * a)
        elif rule == "paper":
            beta = (1.0 - a) / sample_time_s  # (33): (a − 1)/T on d
            q = k2 / sample_time_s  # (33): (k n)/T, n unit white at T
        else:
            raise FusionConfigError(f"AR(1) rule must be 'exact' or 'paper', got {rule!r}")
        return cls("gauss_markov", beta, q, r_white, init_std)

    @classmethod
    def from_dict(
        cls,
        d: Mapping,
        sample_time_s: float | None = None,
        name: str = "sensor",
        rule: str = "exact",
    ) -> SensorNoise:
        """Build from a noise-stage (or simulator ``error_truth``) dict.

        Recognised keys (others, e.g. test statistics, are ignored): ``kind`` or
        ``model`` (``gauss_markov``, ``random_walk``, ``random_walk_plus_white``,
        ``white``, ``none``), ``beta_per_s`` and ``q_continuous`` (used as given when
        both are present), otherwise ``a`` and ``k2`` with ``sample_time_s`` (key or
        argument) converted by :meth:`from_ar1`; ``r_white`` or ``white_var`` [unit²];
        ``init_std`` [unit].

        Raises
        ------
        FusionConfigError
            Naming ``name`` and the missing or bad key.
        """
        if not isinstance(d, Mapping):
            raise FusionConfigError(f"noise.{name}: expected a mapping, got {type(d).__name__}")
        raw_kind = d.get("kind", d.get("model"))
        if raw_kind is None:
            raise FusionConfigError(f"noise.{name}: needs 'kind' (or 'model'), one of {KINDS}")
        kind = _KIND_ALIASES.get(str(raw_kind))
        if kind is None:
            raise FusionConfigError(
                f"noise.{name}.kind: unknown kind {raw_kind!r}; "
                f"expected one of {sorted(_KIND_ALIASES)}"
            )
        where = f"noise.{name}"
        r_white = 0.0
        for key in ("r_white", "white_var"):
            if key in d and d[key] is not None:
                r_white = _num(d, key, where)
                break
        init_std = _num(d, "init_std", where) if d.get("init_std") is not None else None
        if kind in ("white", "none"):
            return cls(kind, 0.0, 0.0, r_white, init_std)
        if "beta_per_s" in d and "q_continuous" in d:
            beta = _num(d, "beta_per_s", where)
            q = _num(d, "q_continuous", where)
            if kind == "random_walk":
                beta = 0.0
            return cls(kind, beta, q, r_white, init_std)
        if "a" in d and "k2" in d:
            T = d.get("sample_time_s", sample_time_s)
            if T is None:
                raise FusionConfigError(
                    f"{where}: 'a' and 'k2' need the sample time ('sample_time_s' key or argument)"
                )
            a = 1.0 if kind == "random_walk" else _num(d, "a", where)
            return cls.from_ar1(a, _num(d, "k2", where), float(T), r_white, rule, init_std)
        raise FusionConfigError(
            f"{where}: needs either 'beta_per_s' and 'q_continuous', or 'a' and 'k2' "
            f"(got keys {sorted(d)})"
        )

    def to_dict(self) -> dict:
        """Plain-dict form (JSON)."""
        return asdict(self)


@dataclass(frozen=True)
class NoiseModel:
    """Process, measurement and initial covariances of the 11-state error model.

    Attributes
    ----------
    tachometer, accel_x, accel_y, compass : SensorNoise
        Error processes of δω₁ (43), δa_x, δa_y (34)–(35) and δθ_c (45).
    sample_time_s : float
        T [s]; converts the accelerometer's white variance to a PSD (r_white · T).
    r_position_m : float
        Standard deviation of the measurement noise e₁, e₂ of (46)–(47) [m]. y₁, y₂
        are differences of two computed positions, so e₁ = e₂ = 0 by construction (the
        sources' own errors, integration included, are process errors); a small value
        keeps R₂ regular. 1e-3 made the position innovations 6× smaller than their
        predicted variance on the paper run, 1e-4 2× (measured).
    r_heading_rad : float
        Standard deviation added to e₃ of (48) besides the compass's white noise [rad]
        (as for e₁, e₂: a small regulariser).
    accel_white_as_process : bool
        Whether the accelerometer's white noise drives δV (True, the truth when the
        raw accelerometer is integrated) or is left out (the paper's (49)).
    init_position_std_m, init_heading_std_rad, init_velocity_std_mps : float
        Prior standard deviations of δX_o = δX_a, δθ_o and δV at the first sample
        (0: the initial pose and velocity are known).
    """

    tachometer: SensorNoise
    accel_x: SensorNoise
    accel_y: SensorNoise
    compass: SensorNoise
    sample_time_s: float = 0.048
    r_position_m: float = 1e-4
    r_heading_rad: float = 1e-5
    accel_white_as_process: bool = True
    init_position_std_m: float = 0.0
    init_heading_std_rad: float = 0.0
    init_velocity_std_mps: float = 0.0

    def __post_init__(self) -> None:
        for name in ("tachometer", "accel_x", "accel_y", "compass"):
            if not isinstance(getattr(self, name), SensorNoise):
                raise FusionConfigError(f"NoiseModel.{name} must be a SensorNoise")
        if self.tachometer.kind not in ("gauss_markov", "random_walk", "none"):
            raise FusionConfigError(
                f"NoiseModel.tachometer.kind {self.tachometer.kind!r}: (43) needs a Gauss-Markov "
                "or random-walk error"
            )
        for name in (
            "sample_time_s",
            "r_position_m",
            "r_heading_rad",
            "init_position_std_m",
            "init_heading_std_rad",
            "init_velocity_std_mps",
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not math.isfinite(v) or v < 0:
                raise FusionConfigError(f"NoiseModel.{name} must be finite and >= 0, got {v!r}")
        if self.sample_time_s <= 0:
            raise FusionConfigError("NoiseModel.sample_time_s must be > 0")

    # -- matrices --------------------------------------------------------------------
    @property
    def betas(self) -> dict[str, float]:
        """β [1/s] of δω₁, δa_x, δa_y, δθ_c (the diagonal entries −β of A)."""
        return {
            "tachometer": self.tachometer.beta_per_s,
            "accel_x": self.accel_x.beta_per_s,
            "accel_y": self.accel_y.beta_per_s,
            "compass": self.compass.beta_per_s,
        }

    def process_noise(self) -> np.ndarray:
        """Continuous process-noise matrix Σ₁ = G Q_c Gᵀ of (11)/(49), shape (11, 11).

        Diagonal: q of δω₁ (43), δa_x, δa_y (34)–(35), δθ_c (45) and, with
        ``accel_white_as_process``, r_white·T on δV_xa, δV_ya. The accelerometer's
        white noise enters δV̇ rotated by R(θ); its PSD is rotation-invariant only when
        both axes are equal, so the mean of the two is used on both (exact for the
        simulator's equal axes).
        """
        S = np.zeros((N_STATES, N_STATES))
        S[IW, IW] = self.tachometer.q_continuous  # ω_o of (43)
        S[IAX, IAX] = self.accel_x.q_continuous  # ω_ax of (34)
        S[IAY, IAY] = self.accel_y.q_continuous  # ω_ay of (35)
        S[ITH_C, ITH_C] = self.compass.q_continuous  # (ω_c) of (45)
        if self.accel_white_as_process:
            qv = 0.5 * (self.accel_x.r_white + self.accel_y.r_white) * self.sample_time_s
            S[IVX, IVX] = qv
            S[IVY, IVY] = qv
        return S

    def measurement_noise_diag(self) -> np.ndarray:
        """Diagonal of R₂ (12) for y₁, y₂, y₃ of (46)–(48), shape (3,) [m², m², rad²].

        y₁, y₂: the regulariser ``r_position_m``² plus the position jitter that the
        sampled white accelerometer noise leaves in X_a, Y_a
        (:func:`carfuse.fusion.derived_noise.accel_white_position_var`).
        """
        r = np.empty(N_MEAS)
        r_acc = 0.5 * (self.accel_x.r_white + self.accel_y.r_white)
        r[0] = r[1] = self.r_position_m**2 + accel_white_position_var(r_acc, self.sample_time_s)
        r[2] = self.r_heading_rad**2 + self.compass.r_white
        return r

    def initial_covariance(self) -> np.ndarray:
        """P₀, shape (11, 11): the initial errors are independent.

        δX_o and δX_a start equal (both sources start from the same known or assumed
        pose), so their prior is fully correlated: the prior of a wrong initial position
        lies in the unobservable direction e(δX_o) + e(δX_a).
        """
        P = np.zeros((N_STATES, N_STATES))
        p2 = self.init_position_std_m**2
        for i, j in ((IX_O, IX_A), (IY_O, IY_A)):
            P[i, i] = P[j, j] = P[i, j] = P[j, i] = p2
        P[ITH_O, ITH_O] = self.init_heading_std_rad**2
        P[IW, IW] = self.tachometer.initial_var
        P[IVX, IVX] = P[IVY, IVY] = self.init_velocity_std_mps**2
        P[IAX, IAX] = self.accel_x.initial_var
        P[IAY, IAY] = self.accel_y.initial_var
        P[ITH_C, ITH_C] = self.compass.initial_var
        if not np.all(np.isfinite(P)):
            raise FusionConfigError(
                "NoiseModel: a random-walk sensor needs a finite init_std for P0 (got an infinite "
                "stationary variance)"
            )
        return P

    # -- construction ------------------------------------------------------------------
    @classmethod
    def from_sensor_dicts(
        cls, dicts: Mapping[str, Mapping], sample_time_s: float, rule: str = "exact", **settings
    ) -> NoiseModel:
        """Build from per-sensor dicts (noise-stage artifacts or the simulator's ``error_truth``).

        Parameters
        ----------
        dicts : mapping
            Must hold ``tachometer``, ``accel_x``, ``accel_y``, ``compass`` (see
            :meth:`SensorNoise.from_dict`); other entries (``potentiometer``, currents)
            are ignored: the potentiometer is taken as error-free (SPEC §6).
        sample_time_s : float
            T [s].
        rule : {"exact", "paper"}
            AR(1) → continuous conversion when a dict gives ``a``, ``k2``.
        **settings
            Any other :class:`NoiseModel` field (``r_position_m``, ``init_*``, …).
        """
        missing = [k for k in ("tachometer", "accel_x", "accel_y", "compass") if k not in dicts]
        if missing:
            raise FusionConfigError(f"noise: missing sensor entr(y/ies) {missing}")
        sens = {
            k: SensorNoise.from_dict(dicts[k], sample_time_s, name=k, rule=rule)
            for k in ("tachometer", "accel_x", "accel_y", "compass")
        }
        known = {f.name for f in fields(cls)} - set(sens) - {"sample_time_s"}
        unknown = sorted(set(settings) - known)
        if unknown:
            raise FusionConfigError(
                f"noise: unknown setting(s) {unknown}; expected {sorted(known)}"
            )
        return cls(**sens, sample_time_s=float(sample_time_s), **settings)

    @classmethod
    def from_sim_sensors(
        cls, sensors: Mapping, sample_time_s: float, rule: str = "exact", **settings
    ) -> NoiseModel:
        """The noise model that matches the simulator's ``sensors`` config section exactly.

        ``accelerometer``: ``bias_rw_density`` σ_b [m/s²/√s] → q = σ_b², ``white_std``,
        ``bias_init`` (the prior std of δa is |bias_init| per axis unless
        ``accel_bias_init_std`` is given in ``settings``); ``tachometer``: ``a``, ``k2``,
        ``reference_dt_s``; ``compass``: ``beta_per_s``, ``stationary_std``.
        """
        try:
            acc = sensors["accelerometer"]
            tach = sensors["tachometer"]
            comp = sensors["compass"]
            dens = float(acc["bias_rw_density"])
            white = float(acc["white_std"])
            b0 = acc.get("bias_init", {"x": 0.0, "y": 0.0})
        except (KeyError, TypeError) as exc:
            raise FusionConfigError(f"sensors: missing or malformed key {exc}") from exc
        b0_std = settings.pop("accel_bias_init_std", None)
        ax = SensorNoise(
            "random_walk",
            0.0,
            dens**2,
            white**2,
            abs(float(b0["x"])) if b0_std is None else float(b0_std),
        )
        ay = SensorNoise(
            "random_walk",
            0.0,
            dens**2,
            white**2,
            abs(float(b0["y"])) if b0_std is None else float(b0_std),
        )
        t_ref = float(tach.get("reference_dt_s", sample_time_s))
        # same continuous process at the log's sample time as the simulator draws
        a_ref, k2_ref = float(tach["a"]), float(tach["k2"])
        var = k2_ref / (1.0 - a_ref**2)
        a_t = a_ref ** (sample_time_s / t_ref)
        tn = SensorNoise.from_ar1(a_t, var * (1 - a_t**2), sample_time_s, rule=rule)
        beta_c = float(comp["beta_per_s"])
        sc = float(comp["stationary_std"])
        cn = SensorNoise("gauss_markov", beta_c, 2.0 * beta_c * sc**2, 0.0)
        return cls(tn, ax, ay, cn, sample_time_s=float(sample_time_s), **settings)

    def with_settings(self, **kw) -> NoiseModel:
        """A copy with some fields replaced."""
        return replace(self, **kw)

    def to_dict(self) -> dict:
        """Plain-dict form (JSON-able)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping) -> NoiseModel:
        """Inverse of :meth:`to_dict`."""
        d = dict(d)
        for k in ("tachometer", "accel_x", "accel_y", "compass"):
            if k not in d:
                raise FusionConfigError(f"NoiseModel.from_dict: missing '{k}'")
            v = d[k]
            d[k] = v if isinstance(v, SensorNoise) else SensorNoise(**v)
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise FusionConfigError(f"NoiseModel.from_dict: unknown key(s) {unknown}")
        return cls(**d)
