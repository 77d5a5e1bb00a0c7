r"""The filter's noise tuning: one :class:`~carfuse.model.sensor_error.SensorError` per role.

Every sensor error the fused filters know is a
:class:`carfuse.model.sensor_error.SensorError` (the project's one sensor-error model:
components + white noise + quantiser). :class:`NoiseModel` only *collects* them, by
signal role, together with the filter's own settings (the regularisers of R₂, the
priors of the navigation states), and answers the questions the error-state model
(:mod:`carfuse.fusion.error_model`) asks:

* tachometer: first-order Gauss–Markov (43), ``β = 0.2/T`` in the paper;
* accelerometer axes: random-walk bias (34)–(35), ``β = 0``; the white part of the
  accelerometer enters the velocity errors :math:`δV` as a white acceleration of
  power spectral density ``r_white · T`` (the sampled white noise, integrated);
* compass: first-order Gauss–Markov (45), ``β = 1 s⁻¹``; its white part is
  measurement noise of :math:`y_3` (48);
* optional roles of the assembled model (:func:`carfuse.fusion.error_model.build_model`):
  ``gyro_z`` (bias + white: the heading source θ_g), ``potentiometer`` (white part:
  R of nothing — the steering error states carry its offset and gain), ``gnss``.

The AR(1) ↔ Gauss–Markov conversion and the stationary variance are those of
:mod:`carfuse.model.sensor_error` (exact: same lag-T correlation and variance); they are
not written again here.

Examples
--------
>>> from carfuse.fusion.noise_model import NoiseModel
>>> sensors = {
...     "accelerometer": {"white_std": 0.003, "bias_rw_density": 5e-5,
...                       "bias_init": {"x": 0.0, "y": 0.0}},
...     "tachometer": {"a": 0.8, "k2": 0.12, "reference_dt_s": 0.048},
...     "compass": {"beta_per_s": 1.0, "stationary_std": 0.0065},
... }
>>> nm = NoiseModel.from_sim_sensors(sensors, 0.048)
>>> round(nm.betas["tachometer"], 4), nm.betas["compass"]
(4.6488, 1.0)
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from types import MappingProxyType

import numpy as np

from carfuse.fusion.derived_noise import accel_white_position_var
from carfuse.fusion.errors import FusionConfigError
from carfuse.model.sensor_error import Component, SensorError, SensorErrorConfigError

__all__ = ["NoiseModel", "PAPER_ROLES", "sensor_error_from"]

#: The four sensor errors of the paper's 11-state model (49).
PAPER_ROLES = ("tachometer", "accel_x", "accel_y", "compass")
_FIRST_ORDER = ("gauss_markov", "random_walk")
#: Extra error states → (setting prefix, unit of the std).
_EXTRA = {
    "dscale": ("wheel_scale", "-"),
    "ddelta_off": ("steer_offset", "rad"),
    "ddelta_gain": ("steer_gain", "-"),
}


def sensor_error_from(d, name: str, sample_time_s: float | None = None) -> SensorError:
    """A :class:`SensorError` from a noise-stage dict, a simulator ``error_truth`` or itself.

    Reads the artifact's ``sensor_error`` key (:meth:`SensorError.to_dict`) when present,
    else the flat form of :meth:`SensorError.from_dict`; ``white_var`` is an alias of
    ``r_white`` and ``sample_time_s`` defaults to the argument (the log's T). A flat
    random walk keeps its unit root (``a`` is 1 whatever the fitted value).

    Raises
    ------
    FusionConfigError
        Naming ``noise.<name>`` and the bad key.
    """
    if isinstance(d, SensorError):
        return d
    if not isinstance(d, Mapping):
        raise FusionConfigError(f"noise.{name}: expected a mapping, got {type(d).__name__}")
    if isinstance(d.get("sensor_error"), Mapping):
        d = d["sensor_error"]
    d = dict(d)
    if "components" not in d:
        if d.get("r_white") is None and d.get("white_var") is not None:
            d["r_white"] = d.pop("white_var")
        d = {k: v for k, v in d.items() if v is not None}
        if sample_time_s is not None:
            d.setdefault("sample_time_s", float(sample_time_s))
        kind = str(d.get("kind", d.get("model", "")))
        if kind.startswith("random_walk") and "a" in d:
            d["a"] = 1.0
        if "beta_per_s" in d and "q_continuous" in d:
            d.pop("a", None)
    try:
        return SensorError.from_dict(d, where=f"noise.{name}")
    except SensorErrorConfigError as exc:
        raise FusionConfigError(str(exc)) from None


def _first(err: SensorError) -> Component | None:
    return err.components[0] if err.components else None


@dataclass(frozen=True)
class NoiseModel:
    """The sensor errors the filters use, by role, and the filter's own settings.

    Attributes
    ----------
    errors : mapping of str to SensorError
        Must hold :data:`PAPER_ROLES`; optional roles (``gyro_z``, ``potentiometer``,
        ``gnss``) are used by the assembled model when it has them.
    sample_time_s : float
        T [s] of the filter grid: the white parts are taken per sample at this T.
    r_position_m : float or "derived"
        Standard deviation of the measurement noise e₁, e₂ of (46)–(47) [m]. y₁, y₂
        are differences of two computed positions: what they carry besides the modelled
        errors is the integration's discretisation error at the log's own rate.
        ``"derived"``: that error, measured on the log as the RMS per-sample difference
        of the increments of y₁, y₂ between the spline and the trapezoid integration
        (:func:`carfuse.fusion.estimators.derived_measurement_noise`; the sensor noise
        is integrated essentially as by the trapezoid, see
        :mod:`carfuse.fusion.navigation`): 9.5e-5 m on the paper run, where 1e-4 had
        been found by hand (1e-3 made the position innovations 6× too small). With a
        compass-started heading (``initial_state: log``) the second-order remainder of
        that start is added (:func:`carfuse.fusion.estimators._start_remainder`).
    r_heading_rad : float or "derived"
        Standard deviation added to e₃ of (48) besides the compass's white noise [rad];
        ``"derived"`` as for ``r_position_m`` on θ_o's increments.
    accel_white_as_process : bool
        Whether the accelerometer's white noise drives δV (True, the truth when the
        raw accelerometer is integrated) or is left out (the paper's (49)).
    init_position_std_m, init_heading_std_rad, init_velocity_std_mps : float
        Prior standard deviations of δX_o = δX_a, δθ_o and δV at the first sample
        (0: the initial pose and velocity are known).
    wheel_scale_std, steer_offset_std_rad, steer_gain_std : float
        The user's declaration of how well the wheel radius (relative, [-]), the
        steering sensor's zero [rad] and its gain ([-]) are known: the prior standard
        deviations of the states ``dscale``, ``ddelta_off``, ``ddelta_gain``.
    wheel_scale_rw_psd, steer_offset_rw_psd, steer_gain_rw_psd : float
        Their drift as random walks [unit²/s] (0: constant over the log).
    gyro_bias_std_rad_s : float
        The user's declaration of the gyro's turn-on bias [rad/s] (a MEMS gyro's
        zero-rate offset changes from one power-up to the next, which a still log of
        another run does not measure): the prior std of ``dbg``; 0 keeps the gyro
        error model's own initial variance (:meth:`gyro_bias_var`).
    """

    errors: Mapping[str, SensorError]
    sample_time_s: float = 0.048
    r_position_m: float | str = 1e-4
    r_heading_rad: float | str = 1e-5
    accel_white_as_process: bool = True
    init_position_std_m: float = 0.0
    init_heading_std_rad: float = 0.0
    init_velocity_std_mps: float = 0.0
    wheel_scale_std: float = 0.0
    steer_offset_std_rad: float = 0.0
    steer_gain_std: float = 0.0
    wheel_scale_rw_psd: float = 0.0
    steer_offset_rw_psd: float = 0.0
    steer_gain_rw_psd: float = 0.0
    gyro_bias_std_rad_s: float = 0.0

    def __post_init__(self) -> None:
        errs = dict(self.errors)
        missing = [k for k in PAPER_ROLES if k not in errs]
        if missing:
            raise FusionConfigError(f"noise: missing sensor entr(y/ies) {missing}")
        for k, v in errs.items():
            if not isinstance(v, SensorError):
                raise FusionConfigError(f"NoiseModel.errors[{k!r}] must be a SensorError")
        for k in PAPER_ROLES:
            comps = errs[k].components
            if len(comps) > 1 or (comps and comps[0].kind not in _FIRST_ORDER):
                raise FusionConfigError(
                    f"noise.{k}: the error model carries one first-order state per sensor "
                    f"(SPEC §7); got components {[c.kind for c in comps]}"
                )
        object.__setattr__(self, "errors", MappingProxyType(errs))
        for name in (
            "sample_time_s",
            *(n for n in ("r_position_m", "r_heading_rad") if getattr(self, n) != "derived"),
            "init_position_std_m",
            "init_heading_std_rad",
            "init_velocity_std_mps",
            "wheel_scale_std",
            "steer_offset_std_rad",
            "steer_gain_std",
            "wheel_scale_rw_psd",
            "steer_offset_rw_psd",
            "steer_gain_rw_psd",
            "gyro_bias_std_rad_s",
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not math.isfinite(v) or v < 0:
                raise FusionConfigError(f"NoiseModel.{name} must be finite and >= 0, got {v!r}")
        if self.sample_time_s <= 0:
            raise FusionConfigError("NoiseModel.sample_time_s must be > 0")

    # -- per-role quantities -------------------------------------------------------------
    def beta(self, role: str) -> float:
        """β [1/s] of the role's correlated error (0 for a random walk or none)."""
        c = _first(self.errors[role])
        return 0.0 if c is None else c.beta_per_s

    def q(self, role: str) -> float:
        """Driving-noise PSD q of the role's correlated error [unit²/s] (0 if none)."""
        c = _first(self.errors[role])
        return 0.0 if c is None else c.q_continuous

    def white(self, role: str) -> float:
        """Per-sample variance of the role's white part at the filter's T [unit²]."""
        return self.errors[role].white_var_at(self.sample_time_s)

    def initial_var(self, role: str) -> float:
        """Variance of the role's correlated error at the first sample [unit²]."""
        c = _first(self.errors[role])
        return 0.0 if c is None else float(c.initial_cov()[0, 0])

    def initial_mean(self, role: str) -> float:
        """Mean of the role's correlated error at the first sample [unit]."""
        c = _first(self.errors[role])
        return 0.0 if c is None else c.init_mean

    def gyro_bias_var(self) -> float:
        """Prior variance of the gyro bias ``dbg`` [(rad/s)²]: the declared
        ``gyro_bias_std_rad_s`` squared, else the gyro error model's initial variance."""
        if self.gyro_bias_std_rad_s > 0.0:
            return self.gyro_bias_std_rad_s**2
        return self.initial_var("gyro_z")

    def extra_prior(self, state: str) -> tuple[float, float]:
        """Prior std and random-walk PSD of an extra error state (``dscale``, ``ddelta_*``).

        Raises
        ------
        FusionConfigError
            When the state is modelled but its prior std is 0 (nothing to estimate:
            the user must declare how well the quantity is known).
        """
        pre = _EXTRA[state][0]
        name = f"{pre}_std_rad" if pre == "steer_offset" else f"{pre}_std"
        std, psd = getattr(self, name), getattr(self, f"{pre}_rw_psd")
        if std == 0.0 and psd == 0.0:
            raise FusionConfigError(
                f"fusion.noise_settings.{name}: the error state {state} is modelled, so its "
                "prior std must be declared (> 0)"
            )
        return std, psd

    @property
    def betas(self) -> dict[str, float]:
        """β [1/s] of δω₁, δa_x, δa_y, δθ_c (the diagonal entries −β of A)."""
        return {k: self.beta(k) for k in PAPER_ROLES}

    @property
    def accel_white(self) -> float:
        """Mean white variance per sample of the two accelerometer axes [(m/s²)²]."""
        return 0.5 * (self.white("accel_x") + self.white("accel_y"))

    def velocity_white_psd(self) -> float:
        """PSD of the accelerometer's white noise as it drives δV [(m/s²)²·s].

        The white noise enters δV̇ rotated by R(θ); its PSD is rotation-invariant only
        when both axes are equal, so the mean of the two is used on both (exact for the
        simulator's equal axes). 0 without ``accel_white_as_process``.
        """
        return self.accel_white * self.sample_time_s if self.accel_white_as_process else 0.0

    @property
    def derived(self) -> tuple[str, ...]:
        """Settings to be derived from the log (``"derived"``)."""
        return tuple(n for n in ("r_position_m", "r_heading_rad") if getattr(self, n) == "derived")

    def heading_meas_var(self) -> float:
        """R₂ of y₃ (48): the compass's white part plus the regulariser [rad²]."""
        return self.r_heading_rad**2 + self.white("compass")

    def position_meas_var(self) -> float:
        """R₂ of y₁, y₂ (46)–(47): the regulariser ``r_position_m``² plus the position
        jitter that the sampled white accelerometer noise leaves in X_a, Y_a
        (:func:`carfuse.fusion.derived_noise.accel_white_position_var`) [m²]."""
        return self.r_position_m**2 + accel_white_position_var(self.accel_white, self.sample_time_s)

    # -- construction ------------------------------------------------------------------
    @classmethod
    def from_sensor_dicts(
        cls,
        dicts: Mapping[str, Mapping],
        sample_time_s: float,
        horizon_s: float | None = None,
        **settings,
    ) -> NoiseModel:
        """Build from per-role dicts (noise-stage artifacts, ``error_truth``) or SensorErrors.

        Parameters
        ----------
        dicts : mapping
            Must hold :data:`PAPER_ROLES` (see :func:`sensor_error_from`); other roles
            the model knows (``gyro_z``, ``potentiometer``, ``gnss``) are kept, others
            (currents) are ignored.
        sample_time_s : float
            T [s].
        horizon_s : float, optional
            Length of the log [s]. A paper role whose error has several components (the
            noise stage's composite model of a real sensor) is then reduced to the one
            state the paper's model has (:meth:`SensorError.first_order`), and the
            reduction is logged; without it such an error is refused.
        **settings
            Any other :class:`NoiseModel` field (``r_position_m``, ``init_*``, …).
        """
        missing = [k for k in PAPER_ROLES if k not in dicts]
        if missing:
            raise FusionConfigError(f"noise: missing sensor entr(y/ies) {missing}")
        roles = (*PAPER_ROLES, "gyro_z", "potentiometer", "gnss")
        errs = {k: sensor_error_from(dicts[k], k, sample_time_s) for k in roles if k in dicts}
        if horizon_s is not None:
            for k in PAPER_ROLES:
                errs[k], note = errs[k].first_order(horizon_s)
                if note:
                    logging.getLogger("carfuse.fusion").warning("noise.%s: %s", k, note)
        known = {f.name for f in fields(cls)} - {"errors", "sample_time_s"}
        unknown = sorted(set(settings) - known)
        if unknown:
            raise FusionConfigError(
                f"noise: unknown setting(s) {unknown}; expected {sorted(known)}"
            )
        return cls(errs, sample_time_s=float(sample_time_s), **settings)

    @classmethod
    def from_sim_sensors(cls, sensors: Mapping, sample_time_s: float, **settings) -> NoiseModel:
        """The noise model that matches the simulator's ``sensors`` config section exactly.

        The errors are those :func:`carfuse.sim.sensors.sim_sensor_errors` draws from,
        except the biases' initial values (the simulator's truth): the filter's prior of
        each bias (accelerometer axes, gyro) is zero-mean with the declared bias's size
        |bias_init| as its std; ``accel_bias_init_std`` in ``settings`` overrides it for
        the accelerometer.
        """
        from carfuse.sim.sensors import sim_sensor_errors

        b0_std = settings.pop("accel_bias_init_std", None)
        try:
            errs = sim_sensor_errors(sensors, float(sample_time_s))
        except (KeyError, TypeError) as exc:
            raise FusionConfigError(f"sensors: missing or malformed key {exc}") from exc
        for ax in ("accel_x", "accel_y", "gyro_z"):
            if ax not in errs:
                continue
            c = errs[ax].components[0]
            std = abs(c.init_mean) if b0_std is None or ax == "gyro_z" else float(b0_std)
            # the filter's prior is zero-mean with the bias's size as its spread
            errs[ax] = replace(errs[ax], components=(replace(c, init_mean=0.0, init_std=std),))
        return cls(errs, sample_time_s=float(sample_time_s), **settings)

    def with_settings(self, **kw) -> NoiseModel:
        """A copy with some fields replaced."""
        return replace(self, **kw)

    def with_errors(self, **errors: SensorError) -> NoiseModel:
        """A copy with some roles' sensor errors replaced (or added)."""
        return replace(self, errors={**self.errors, **errors})

    def to_dict(self) -> dict:
        """Plain-dict form (JSON-able): ``errors`` as :meth:`SensorError.to_dict`."""
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "errors"}
        d["errors"] = {k: v.to_dict() for k, v in self.errors.items()}
        return d

    @classmethod
    def from_dict(cls, d: Mapping) -> NoiseModel:
        """Inverse of :meth:`to_dict`."""
        d = dict(d)
        if "errors" not in d:
            raise FusionConfigError("NoiseModel.from_dict: missing 'errors'")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise FusionConfigError(f"NoiseModel.from_dict: unknown key(s) {unknown}")
        d["errors"] = {
            k: sensor_error_from(v, k, d.get("sample_time_s")) for k, v in d["errors"].items()
        }
        return cls(**d)

    # -- matrices of the paper's 11-state model ------------------------------------------
    def initial_cov_check(self, P: np.ndarray) -> np.ndarray:
        """``P`` unchanged, or an error naming the random walk without a finite prior."""
        if not np.all(np.isfinite(P)):
            raise FusionConfigError(
                "NoiseModel: a random-walk sensor needs a finite init_std for P0 (got an infinite "
                "stationary variance)"
            )
        return P
