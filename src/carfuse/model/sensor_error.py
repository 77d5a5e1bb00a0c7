r"""The one sensor-error model: a sum of small linear stochastic processes plus white noise.

Every sensor error of the project — the paper's tachometer (43) and compass (45)
Gauss–Markov errors, the accelerometer's random-walk bias (34)–(35), a gyroscope's bias
instability, a quantiser — is one :class:`SensorError`: a sum of independent
:class:`Component` processes (each a few filter states) plus white noise per sample:

.. math::

    e(t_i) = \sum_j h_j^T x_j(t_i) + v_i,\qquad
    \dot x_j = F_j x_j + w_j,\quad E[w_j(t) w_j(s)^T] = q_j\, G_j G_j^T\, δ(t-s),

with :math:`v_i` white of variance ``white_var`` (at the sample time ``sample_time_s``
it was stated for; a white noise of constant density scales as :math:`1/T`) plus the
quantisation noise ``quant_step² / 12`` (per sample, whatever the rate).

Component kinds (continuous parameters: ``beta_per_s`` β [1/s], ``q_continuous`` q, the
power spectral density of the driving noise [unit²/s for first-order kinds]):

``gauss_markov``
    :math:`\dot d = -β d + w` (33), β > 0; stationary variance :math:`q/(2β)`.
``random_walk``
    :math:`\dot d = w` (34)–(35), β = 0; a bias random walk (rate random walk for a
    gyroscope, velocity random walk's integral for an accelerometer's bias).
``rate_ramp``
    :math:`\ddot d = w`: an integrated random walk (two states ``[d, \dot d]``); q in
    unit²/s³.
``ramp``
    :math:`\ddot d = 0`: IEEE 952's rate ramp, a drift :math:`d = d_0 + R t` whose slope
    R is a random constant of spread ``slope_std_per_s`` [unit/s] (two states
    ``[d, \dot d]``, no driving noise); Allan variance :math:`R^2 τ^2 / 2`.

Bias instability (flicker noise, Allan deviation flat at :math:`0.664 B`) has no
finite-state form; :func:`bias_instability` approximates it by 1–3 Gauss–Markov
components, the usual state-space approximation.

This module is where the AR(1) ↔ Gauss–Markov conversion (32) ↔ (33) and the stationary
variance :math:`k^2/(1-a^2) = q/(2β)` live, once: the simulator draws from a
:class:`SensorError`, the noise stage writes one, the fusion filters read one.

AR(1) ↔ Gauss–Markov, *exact* (same lag-T correlation and stationary variance):
:math:`a = e^{-βT}`, :math:`k^2 = \frac{q}{2β}(1-a^2)`; conversely
:math:`β = -\ln a / T`, :math:`q = 2β k^2/(1-a^2)`. For :math:`a = 1` (random walk)
:math:`q = k^2/T`; for :math:`a = 0` the error is white with variance :math:`k^2`.

Examples
--------
The paper's tachometer error (43), a = 0.8 and k² = 0.0242 at T = 0.048 s:

>>> from carfuse.model.sensor_error import SensorError
>>> tach = SensorError.from_ar1(0.8, 0.0242, 0.048)
>>> round(tach.components[0].beta_per_s, 4)           # -ln(0.8)/T
4.6488
>>> round(tach.stationary_var, 5)                     # k²/(1-a²)
0.06722
>>> d = tach.at(0.048)                                # back at T: a and k² again
>>> round(float(d.Phi[0, 0]), 6), round(float(d.Qd[0, 0]), 6)
(0.8, 0.0242)
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from carfuse.errors import CarfuseError

__all__ = [
    "KINDS",
    "Component",
    "DiscreteError",
    "SensorError",
    "SensorErrorConfigError",
    "ar1_k2",
    "ar1_to_gm",
    "bias_instability",
    "flicker_avar_factor",
    "gm_to_ar1",
    "stationary_var_ar1",
    "stationary_var_gm",
]

#: Component kinds and their number of filter states.
KINDS = {"gauss_markov": 1, "random_walk": 1, "rate_ramp": 2, "ramp": 2}

#: Names accepted for a kind, in config files and artifacts (the one alias table).
KIND_ALIASES = {
    "gauss_markov": "gauss_markov",
    "gm": "gauss_markov",
    "ar1": "gauss_markov",
    "gauss_markov_plus_white": "gauss_markov",
    "random_walk": "random_walk",
    "rw": "random_walk",
    "random_walk_plus_white": "random_walk",
    "rate_ramp": "rate_ramp",
    "ramp": "ramp",
    "drift": "ramp",
    "white": "white",
    "none": "none",
}


class SensorErrorConfigError(CarfuseError):
    """A sensor-error description is malformed; the message names the key and the range."""


def _finite(value: Any, where: str, *, lo: float = 0.0, lo_open: bool = False) -> float:
    """``value`` as a float, refusing NaN, ±inf, booleans and values below ``lo``."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise SensorErrorConfigError(f"{where}: expected a finite number, got {value!r}")
    v = float(value)
    if v < lo or (lo_open and v == lo):
        rel = ">" if lo_open else ">="
        raise SensorErrorConfigError(f"{where}: expected a number {rel} {lo}, got {v!r}")
    return v


def stationary_var_gm(beta_per_s: float, q_continuous: float) -> float:
    r"""Stationary variance :math:`q/(2β)` of :math:`\dot d = -βd + w` [unit²]; inf at β = 0."""
    return math.inf if beta_per_s == 0.0 else q_continuous / (2.0 * beta_per_s)


def stationary_var_ar1(a, k2):
    r"""Stationary variance :math:`σ^2 = k^2/(1-a^2)` of the AR(1) error (32) [unit²].

    ``a`` in (-1, 1), ``k2`` the driving variance per sample; scalars or arrays
    (broadcast). The inverse is :func:`ar1_k2`.

    Examples
    --------
    >>> round(stationary_var_ar1(0.8, 0.0242), 5)
    0.06722
    """
    return k2 / (1.0 - a * a)


def ar1_k2(a, stationary_var):
    r"""Driving variance :math:`k^2 = σ^2 (1-a^2)` of the AR(1) error (32) of variance σ².

    Inverse of :func:`stationary_var_ar1`; scalars or arrays (broadcast). Its square
    root is the innovation spread that whitens an AR(1) residual,
    :math:`(r_i - a r_{i-1})/k`.

    Examples
    --------
    >>> round(ar1_k2(0.8, 0.0672222222), 6)
    0.0242
    """
    return stationary_var * (1.0 - a * a)


def ar1_to_gm(a: float, k2: float, T: float) -> tuple[float, float]:
    r"""Exact continuous equivalent (β [1/s], q [unit²/s]) of the AR(1) error (32).

    ``a`` in (0, 1]: :math:`β = -\ln a/T`, :math:`q = 2βk^2/(1-a^2)`; for a = 1 (random
    walk) β = 0 and :math:`q = k^2/T`.

    Examples
    --------
    >>> beta, q = ar1_to_gm(0.8, 0.0242, 0.048)
    >>> round(beta, 4), round(q, 4)
    (4.6488, 0.625)
    """
    a = _finite(a, "a", lo=0.0, lo_open=True)
    if a > 1.0:
        raise SensorErrorConfigError(f"a: expected a pole in (0, 1], got {a!r}")
    k2 = _finite(k2, "k2")
    T = _finite(T, "sample_time_s", lo_open=True)
    if a == 1.0:
        return 0.0, k2 / T
    beta = -math.log(a) / T
    return beta, 2.0 * beta * stationary_var_ar1(a, k2)  # q = 2β σ² (43)


def gm_to_ar1(beta_per_s: float, q_continuous: float, T: float) -> tuple[float, float]:
    """AR(1) pole ``a`` and driving variance ``k²`` of a Gauss–Markov error sampled at ``T``.

    Inverse of :func:`ar1_to_gm`: ``a = exp(-βT)``, ``k² = q(1 - a²)/(2β)`` (``qT`` at β = 0).

    Examples
    --------
    >>> a, k2 = gm_to_ar1(*ar1_to_gm(0.8, 0.0242, 0.048), 0.048)
    >>> round(a, 12), round(k2, 12)
    (0.8, 0.0242)
    """
    a = math.exp(-beta_per_s * T)
    if beta_per_s == 0.0:
        return 1.0, q_continuous * T
    return a, ar1_k2(a, stationary_var_gm(beta_per_s, q_continuous))


@dataclass(frozen=True)
class Component:
    """One correlated error process (see the module docstring for the kinds).

    Parameters
    ----------
    kind : {"gauss_markov", "random_walk", "rate_ramp"}
    beta_per_s : float
        β [1/s]: > 0 for ``gauss_markov``, 0 otherwise.
    q_continuous : float
        Driving-noise power spectral density q (≥ 0).
    init_mean : float
        Value of the error at the first sample [unit] (e.g. a known initial bias).
    init_std : float or None
        Standard deviation of the error at the first sample [unit]; ``None``: the
        stationary one for ``gauss_markov``, 0 otherwise.
    slope_std_per_s : float
        ``ramp`` only: spread (RMS) of the drift rate R [unit/s]; 0 for the other kinds.
    """

    kind: str
    beta_per_s: float = 0.0
    q_continuous: float = 0.0
    init_mean: float = 0.0
    init_std: float | None = None
    slope_std_per_s: float = 0.0

    def __post_init__(self) -> None:
        where = f"component {self.kind!r}"
        if self.kind not in KINDS:
            raise SensorErrorConfigError(
                f"{where}: kind must be one of {sorted(KINDS)}, got {self.kind!r}"
            )
        beta = _finite(self.beta_per_s, f"{where}.beta_per_s")
        _finite(self.q_continuous, f"{where}.q_continuous")
        if not math.isfinite(self.init_mean):
            raise SensorErrorConfigError(f"{where}.init_mean: expected a finite number")
        if self.init_std is not None:
            _finite(self.init_std, f"{where}.init_std")
        slope = _finite(self.slope_std_per_s, f"{where}.slope_std_per_s")
        if slope > 0.0 and self.kind != "ramp":
            raise SensorErrorConfigError(f"{where}.slope_std_per_s: only a ramp has a slope")
        if self.kind == "ramp" and self.q_continuous != 0.0:
            raise SensorErrorConfigError(f"{where}.q_continuous: a ramp has no driving noise")
        if (self.kind == "gauss_markov") != (beta > 0.0):
            raise SensorErrorConfigError(
                f"{where}.beta_per_s: must be > 0 for gauss_markov and 0 for {self.kind}, "
                f"got {beta!r}"
            )

    @property
    def n_states(self) -> int:
        """Number of filter states (1, or 2 for ``rate_ramp`` and ``ramp``)."""
        return KINDS[self.kind]

    @property
    def stationary_var(self) -> float:
        """Stationary variance [unit²] (inf for the integrated kinds)."""
        return stationary_var_gm(self.beta_per_s, self.q_continuous)

    def continuous(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``F`` (n, n) [1/s], ``Qc`` (n, n) driving PSD matrix, ``h`` (n,) output row."""
        if self.kind in ("rate_ramp", "ramp"):
            F = np.array([[0.0, 1.0], [0.0, 0.0]])
            Qc = np.array([[0.0, 0.0], [0.0, self.q_continuous]])
            return F, Qc, np.array([1.0, 0.0])
        return np.array([[-self.beta_per_s]]), np.array([[self.q_continuous]]), np.ones(1)

    def discrete(self, T: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact discretisation over ``T`` [s]: transition Φ and process covariance Qd."""
        q, beta = self.q_continuous, self.beta_per_s
        if self.kind in ("rate_ramp", "ramp"):
            Phi = np.array([[1.0, T], [0.0, 1.0]])
            Qd = q * np.array([[T**3 / 3.0, T**2 / 2.0], [T**2 / 2.0, T]])
            return Phi, Qd
        a, k2 = gm_to_ar1(beta, q, T)
        return np.array([[a]]), np.array([[k2]])

    def initial_cov(self) -> np.ndarray:
        """Covariance of the states at the first sample, (n, n)."""
        n = self.n_states
        if self.init_std is not None:
            std = self.init_std
        elif self.kind == "gauss_markov":
            std = math.sqrt(self.stationary_var)
        else:
            std = 0.0
        P = np.zeros((n, n))
        P[0, 0] = std * std
        if self.kind == "ramp":
            P[1, 1] = self.slope_std_per_s**2
        return P

    def allan_var(self, tau: np.ndarray, T: float) -> np.ndarray:
        r"""Allan variance of the component sampled at ``T`` [s], at cluster times ``tau`` [s].

        Exact for the sampled process (cluster of :math:`m = τ/T` samples), from the AR(1)
        form :math:`(a, k^2)` at ``T``: Gauss–Markov, with :math:`σ^2 = k^2/(1-a^2)`,

        .. math:: \frac{σ^2}{m^2}\left[\frac{m(1+a)}{1-a} - \frac{2a(1-a^m)}{(1-a)^2}
                  - \frac{a(1-a^m)^2}{(1-a)^2}\right]

        (:math:`σ^2(1-a)` at m = 1; the IEEE 952 continuous form
        :math:`\frac{qT_c^2}{τ}[1 - \frac{T_c}{2τ}(3 - 4e^{-τ/T_c} + e^{-2τ/T_c})]` for
        τ ≫ T); random walk :math:`k^2 (2m^2 + 1)/(6m)` (→ :math:`qτ/3`); rate ramp
        (integrated random walk), the continuous :math:`qτ^3/20`; ramp :math:`R^2τ^2/2`.
        Where :math:`1 - a < 10^{-5}` the discrete form loses its digits to cancellation
        and the continuous form (series for small :math:`τ/T_c`) is used: they differ by
        :math:`O(βT)`.
        """
        tau = np.asarray(tau, float)
        m = tau / T
        a, k2 = gm_to_ar1(self.beta_per_s, self.q_continuous, T)
        if self.kind == "rate_ramp":
            return self.q_continuous * tau**3 / 20.0
        if self.kind == "ramp":
            return self.slope_std_per_s**2 * tau**2 / 2.0
        if self.kind == "gauss_markov" and -math.expm1(-self.beta_per_s * T) < 1e-5:
            return _gm_allan_continuous(self.stationary_var, self.beta_per_s * tau)
        if self.kind == "random_walk":
            return k2 * (2.0 * m * m + 1.0) / (6.0 * m)
        var, am, om = stationary_var_ar1(a, k2), a**m, 1.0 - a
        inner = m * (1.0 + a) / om - 2.0 * a * (1.0 - am) / om**2 - a * (1.0 - am) ** 2 / om**2
        return var * inner / (m * m)


@dataclass(frozen=True)
class DiscreteError:
    """A :class:`SensorError` at one sample time: filter-ready state-space form.

    ``x_{i+1} = Phi x_i + w_i`` (``w_i`` of covariance ``Qd``), ``e_i = h·x_i + v_i``
    (``v_i`` of variance ``r``). Shapes: ``Phi``, ``Qd``, ``P0`` (n, n); ``h``, ``x0`` (n,).
    """

    T: float
    Phi: np.ndarray
    Qd: np.ndarray
    h: np.ndarray
    r: float
    x0: np.ndarray
    P0: np.ndarray


@dataclass(frozen=True)
class SensorError:
    """One sensor's error: correlated components + white noise + quantisation.

    Parameters
    ----------
    components : tuple of Component
        The correlated processes, summed (empty for a purely white error).
    white_var : float
        Variance per sample of the white part [unit²], at ``sample_time_s``.
    sample_time_s : float or None
        Sample time at which ``white_var`` holds [s]; ``None`` when ``white_var`` is 0.
    quant_step : float
        Quantiser step [unit]; adds ``quant_step²/12`` per sample (0: none).
    unit : str
        Unit of the error, for reports.
    """

    components: tuple[Component, ...] = ()
    white_var: float = 0.0
    sample_time_s: float | None = None
    quant_step: float = 0.0
    unit: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "components", tuple(self.components))
        _finite(self.white_var, "white_var")
        _finite(self.quant_step, "quant_step")
        if self.sample_time_s is not None:
            _finite(self.sample_time_s, "sample_time_s", lo_open=True)
        elif self.white_var > 0.0:
            raise SensorErrorConfigError("sample_time_s: required when white_var > 0")

    # -- constructors -------------------------------------------------------------------
    @classmethod
    def from_ar1(
        cls, a: float, k2: float, T: float, white_var: float = 0.0, **kw: Any
    ) -> SensorError:
        """The error of the inverse shaping filter (32): AR(1) ``(a, k²)`` at ``T`` [s].

        ``a = 0`` gives a white error of variance ``k²``; ``a = 1`` a random walk.
        """
        a = _finite(a, "a")
        if a == 0.0:
            return cls((), white_var + _finite(k2, "k2"), T, **kw)
        beta, q = ar1_to_gm(a, k2, T)
        kind = "random_walk" if beta == 0.0 else "gauss_markov"
        return cls((Component(kind, beta, q),), white_var, T, **kw)

    # -- properties ---------------------------------------------------------------------
    @property
    def n_states(self) -> int:
        """Number of filter states of all components."""
        return sum(c.n_states for c in self.components)

    @property
    def stationary_var(self) -> float:
        """Variance of the correlated part [unit²] (inf if any component is integrated)."""
        return float(sum(c.stationary_var for c in self.components))

    def white_var_at(self, T: float) -> float:
        """Per-sample variance of the white part and the quantiser at sample time ``T``."""
        white = 0.0 if self.white_var == 0.0 else self.white_var * self.sample_time_s / T
        return white + self.quant_step**2 / 12.0

    # -- state-space forms ----------------------------------------------------------------
    def continuous(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Block-diagonal ``F`` (n, n), ``Qc`` (n, n) and output row ``h`` (n,)."""
        n = self.n_states
        F, Qc, h = np.zeros((n, n)), np.zeros((n, n)), np.zeros(n)
        i = 0
        for c in self.components:
            Fi, Qi, hi = c.continuous()
            s = slice(i, i + c.n_states)
            F[s, s], Qc[s, s], h[s] = Fi, Qi, hi
            i += c.n_states
        return F, Qc, h

    def at(self, T: float) -> DiscreteError:
        """The exact discrete form at sample time ``T`` [s] (issue 15's filter-ready form)."""
        T = _finite(T, "T", lo_open=True)
        n = self.n_states
        Phi, Qd, P0, x0 = np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, n)), np.zeros(n)
        i = 0
        for c in self.components:
            s = slice(i, i + c.n_states)
            Phi[s, s], Qd[s, s] = c.discrete(T)
            P0[s, s] = c.initial_cov()
            x0[i] = c.init_mean
            i += c.n_states
        return DiscreteError(T, Phi, Qd, self.continuous()[2], self.white_var_at(T), x0, P0)

    def allan_var(self, tau: np.ndarray, T: float) -> np.ndarray:
        """Theoretical Allan variance of the error sampled at ``T`` [s], at cluster times ``tau``.

        White and quantisation parts: :math:`σ^2 T/τ` (per-sample variance σ² at ``T``);
        the components' forms are in :meth:`Component.allan_var`.
        """
        tau = np.asarray(tau, float)
        total = self.white_var_at(T) * T / tau
        for c in self.components:
            total = total + c.allan_var(tau, T)
        return total

    def simulate(
        self, n: int, T: float, rng: np.random.Generator | Sequence[np.random.Generator]
    ) -> np.ndarray:
        """Draw ``n`` samples of the error at sample time ``T`` [s], shape (n,).

        Components are propagated exactly (:meth:`at`). Each first-order component takes
        ``n`` standard normals ``e``: the first sample is ``init_mean + init_std·e_0``, then
        ``d_i = a d_{i-1} + k e_i`` (32); the white part takes ``n`` more. ``rng`` is one
        generator for all, or one per component plus one for the white part (so that
        changing one part does not change the draws of another).
        """
        gens = [rng] * (len(self.components) + 1) if isinstance(rng, np.random.Generator) else rng
        if len(gens) != len(self.components) + 1:
            raise SensorErrorConfigError(
                f"simulate: expected {len(self.components) + 1} generators, got {len(gens)}"
            )
        out = np.zeros(n)
        for c, g in zip(self.components, gens, strict=False):
            Phi, Qd = c.discrete(T)
            std0 = math.sqrt(c.initial_cov()[0, 0])
            if c.n_states == 1:
                out += _ar1_series(float(Phi[0, 0]), float(Qd[0, 0]), c.init_mean, std0, g, n)
            elif c.kind == "ramp":
                e = g.standard_normal(2)
                slope = c.slope_std_per_s * e[1]
                out += c.init_mean + std0 * e[0] + slope * T * np.arange(n)
            else:
                out += _ramp_series(Phi, Qd, c.init_mean, std0, n, g)
        r = self.white_var_at(T)
        if r > 0.0:
            out += math.sqrt(r) * gens[-1].standard_normal(n)
        return out

    def first_order(self, horizon_s: float) -> tuple[SensorError, str]:
        r"""The one-state approximation a filter with one error state per sensor uses.

        Gauss–Markov components are merged by moments: the stationary variance
        :math:`σ^2 = \sum σ_i^2` and the correlation integral
        :math:`\sum σ_i^2/β_i` (the error's spectral density at zero frequency) are
        kept, so :math:`β = σ^2 / \sum(σ_i^2/β_i)`. Integrated components become one
        random walk whose variance at ``horizon_s`` (the log's length) is theirs:
        :math:`q = q_{rw} + σ_{slope}^2 H + q_{rr} H^2/3` (ramp with slope spread
        :math:`σ_{slope}`, rate ramp). When both kinds are present the one with the larger
        variance at the horizon is kept. The white part is unchanged.

        Returns
        -------
        SensorError, str
            The approximation (``self`` when it is already one first-order component)
            and a sentence saying what was merged or dropped ("" when nothing).

        Examples
        --------
        >>> fast, slow = Component("gauss_markov", 1.0, 2.0), Component("gauss_markov", 0.1, 0.2)
        >>> two = SensorError((fast, slow))
        >>> one, note = two.first_order(100.0)
        >>> round(one.components[0].beta_per_s, 4), round(one.stationary_var, 4)
        (0.1818, 2.0)
        """
        comps = self.components
        if not comps or (len(comps) == 1 and comps[0].kind in ("gauss_markov", "random_walk")):
            return self, ""
        H = _finite(horizon_s, "horizon_s", lo_open=True)
        gms = [c for c in comps if c.kind == "gauss_markov"]
        var = sum(c.stationary_var for c in gms)
        q_int = sum(c.q_continuous for c in comps if c.kind == "random_walk")
        q_int += sum(c.slope_std_per_s**2 * H for c in comps if c.kind == "ramp")
        q_int += sum(c.q_continuous * H * H / 3.0 for c in comps if c.kind == "rate_ramp")
        init_var = sum(float(c.initial_cov()[0, 0]) for c in comps)
        mean = sum(c.init_mean for c in comps)
        kinds = [c.kind for c in comps]
        if q_int * H >= var:
            one = Component("random_walk", 0.0, q_int, mean, math.sqrt(init_var))
            dropped = f"; the Gauss-Markov variance {var:.3g} is dropped" if gms else ""
        else:
            beta = var / sum(c.stationary_var / c.beta_per_s for c in gms)
            one = Component("gauss_markov", beta, 2.0 * beta * var, mean, math.sqrt(init_var))
            dropped = (
                f"; the integrated part (variance {q_int * H:.3g} at {H:g} s) is dropped"
                if q_int > 0
                else ""
            )
        note = f"{kinds} approximated by one {one.kind} state over {H:g} s{dropped}"
        return SensorError(
            (one,), self.white_var, self.sample_time_s, self.quant_step, self.unit
        ), note

    # -- serialisation --------------------------------------------------------------------
    def to_dict(self) -> dict:
        """A JSON-ready dict that :meth:`from_dict` reads back exactly."""
        return {
            "components": [
                {
                    "kind": c.kind,
                    "beta_per_s": c.beta_per_s,
                    "q_continuous": c.q_continuous,
                    "init_mean": c.init_mean,
                    "init_std": c.init_std,
                    **({"slope_std_per_s": c.slope_std_per_s} if c.kind == "ramp" else {}),
                }
                for c in self.components
            ],
            "white_var": self.white_var,
            "sample_time_s": self.sample_time_s,
            "quant_step": self.quant_step,
            "unit": self.unit,
        }

    @classmethod
    def from_dict(cls, d: Mapping, where: str = "sensor_error") -> SensorError:
        """Read :meth:`to_dict` output, or the flat single-process form.

        The flat form (the fallback noise of a profile, older artifacts) has ``kind`` (or
        ``model``: any name of :data:`KIND_ALIASES`) and either ``a``, ``k2``,
        ``sample_time_s`` (the AR(1) of (32)) or ``beta_per_s``, ``q_continuous``; plus
        optional ``r_white`` (white variance per sample at ``sample_time_s``),
        ``init_std``, ``init_mean``, ``quant_step``, ``unit``.
        """
        if not isinstance(d, Mapping):
            raise SensorErrorConfigError(f"{where}: expected a mapping, got {type(d).__name__}")
        try:
            if "components" in d:
                return cls._from_components(d, where)
            return cls._from_flat(d, where)
        except SensorErrorConfigError as exc:
            msg = str(exc)
            msg = msg if msg.startswith(where) else f"{where}: {msg}"
            raise SensorErrorConfigError(msg) from None

    @classmethod
    def _from_components(cls, d: Mapping, where: str) -> SensorError:
        comps = []
        for j, c in enumerate(d["components"]):
            kind = KIND_ALIASES.get(str(c.get("kind")))
            if kind not in KINDS:
                raise SensorErrorConfigError(
                    f"{where}.components[{j}].kind: expected one of {sorted(KINDS)}, "
                    f"got {c.get('kind')!r}"
                )
            comps.append(
                Component(
                    kind,
                    float(c.get("beta_per_s", 0.0)),
                    float(c.get("q_continuous", 0.0)),
                    float(c.get("init_mean", 0.0)),
                    None if c.get("init_std") is None else float(c["init_std"]),
                    float(c.get("slope_std_per_s", 0.0)),
                )
            )
        return cls(
            tuple(comps),
            float(d.get("white_var", 0.0)),
            None if d.get("sample_time_s") is None else float(d["sample_time_s"]),
            float(d.get("quant_step", 0.0)),
            str(d.get("unit", "")),
        )

    @classmethod
    def _from_flat(cls, d: Mapping, where: str) -> SensorError:
        name = d.get("kind", d.get("model"))
        kind = KIND_ALIASES.get(str(name))
        if kind is None:
            raise SensorErrorConfigError(
                f"{where}.kind: expected one of {sorted(KIND_ALIASES)}, got {name!r}"
            )
        T = d.get("sample_time_s")
        T = None if T is None else _finite(T, f"{where}.sample_time_s", lo_open=True)
        extra = {
            "white_var": _finite(d.get("r_white", 0.0), f"{where}.r_white"),
            "sample_time_s": T,
            "quant_step": _finite(d.get("quant_step", 0.0), f"{where}.quant_step"),
            "unit": str(d.get("unit", "")),
        }
        init = {"init_mean": float(d.get("init_mean", 0.0)), "init_std": d.get("init_std")}
        if kind == "none":
            return cls((), **extra)
        if kind == "white":
            var = _finite(d.get("k2", 0.0), f"{where}.k2")
            if var > 0.0 and T is None:
                raise SensorErrorConfigError(f"{where}.sample_time_s: required for a white error")
            return cls((), extra.pop("white_var") + var, **extra)
        if "a" in d:
            if T is None:
                raise SensorErrorConfigError(f"{where}.sample_time_s: required with a and k2")
            beta, q = ar1_to_gm(d["a"], d.get("k2", 0.0), T)
        else:
            beta = _finite(d.get("beta_per_s", 0.0), f"{where}.beta_per_s")
            q = _finite(d.get("q_continuous", 0.0), f"{where}.q_continuous")
        if kind == "gauss_markov" and beta == 0.0:
            kind = "random_walk"  # a = 1: the unit root makes it a random walk
        return cls((Component(kind, beta, q, **init),), **extra)


def flicker_avar_factor() -> float:
    r""":math:`2\ln 2/π`: Allan variance of flicker noise of coefficient B is this times B²."""
    return 2.0 * math.log(2.0) / math.pi


def _gm_allan_continuous(var: float, u: np.ndarray) -> np.ndarray:
    r"""IEEE 952 Allan variance of a Gauss–Markov process, :math:`u = τ/T_c` (stable).

    :math:`σ^2 f(u)/u^2`, :math:`f(u) = 2u - 3 + 4e^{-u} - e^{-2u}`; below u = 0.1 the
    series :math:`f = \sum_{k\ge 3} (-1)^k (4 - 2^k) u^k / k!` (the closed form cancels).
    """
    u = np.asarray(u, float)
    small = u < 0.1
    us = np.where(small, u, 0.0)
    series = np.zeros_like(u)
    for k in range(3, 14):
        series += (-1) ** k * (4.0 - 2.0**k) / math.factorial(k) * us**k
    ul = np.where(small, 1.0, u)
    closed = 2.0 * ul - 3.0 + 4.0 * np.exp(-ul) - np.exp(-2.0 * ul)
    f = np.where(small, series, closed)
    return var * f / (np.where(small, np.maximum(us, 1e-300), ul) ** 2)


def bias_instability(
    B: float, tau_min_s: float, tau_max_s: float, n_gm: int = 3
) -> tuple[Component, ...]:
    r"""Gauss–Markov components whose summed Allan deviation is ≈ ``0.664 B`` on a τ range.

    Flicker noise (IEEE 952 bias instability B, Allan deviation
    :math:`B\sqrt{2\ln 2/π}`) has no finite state space; ``n_gm`` first-order
    Gauss–Markov processes with correlation times spread log-evenly over
    [``tau_min_s``, ``tau_max_s``] approximate it there, each of stationary variance
    chosen so that the sum's Allan variance matches the flicker level at the component's
    own peak (solved as a small non-negative least-squares problem on a τ grid).

    Parameters
    ----------
    B : float
        Bias-instability coefficient [unit].
    tau_min_s, tau_max_s : float
        Averaging times between which the Allan deviation should be flat [s].
    n_gm : int
        Number of components, 1–6 (about one per decade of the range holds the flat
        level within a few per cent; 1–3 is the usual approximation).

    Returns
    -------
    tuple of Component

    Examples
    --------
    >>> import numpy as np
    >>> comps = bias_instability(0.01, 10.0, 1000.0, 3)
    >>> err = SensorError(comps)
    >>> tau = np.logspace(1, 3, 9)
    >>> adev = np.sqrt(err.allan_var(tau, 0.01))
    >>> bool(np.all(np.abs(adev / (0.664 * 0.01) - 1) < 0.15))
    True
    """
    from scipy.optimize import nnls

    B = _finite(B, "B")
    if not (isinstance(n_gm, int) and 1 <= n_gm <= 6):
        raise SensorErrorConfigError(f"n_gm: expected an integer in 1..6, got {n_gm!r}")
    if not 0.0 < tau_min_s < tau_max_s:
        raise SensorErrorConfigError(
            f"bias_instability: need 0 < tau_min_s < tau_max_s, got {tau_min_s!r}, {tau_max_s!r}"
        )
    # A GM's Allan deviation peaks at τ ≈ 1.89 T_c: place the peaks across the range.
    peaks = (
        np.geomspace(tau_min_s, tau_max_s, n_gm)
        if n_gm > 1
        else np.array([math.sqrt(tau_min_s * tau_max_s)])
    )
    tcs = peaks / 1.89
    grid = np.geomspace(tau_min_s, tau_max_s, 25)
    A = np.column_stack([_gm_allan_continuous(1.0, grid / tc) for tc in tcs])
    target = flicker_avar_factor() * B * B
    var, _ = nnls(A / target, np.ones(grid.size))
    return tuple(
        Component("gauss_markov", 1.0 / tc, 2.0 * v / tc)
        for tc, v in zip(tcs, var, strict=True)
        if v > 0.0
    )


def _ar1_series(
    a: float, k2: float, mean: float, std: float, rng: np.random.Generator, n: int
) -> np.ndarray:
    """``d_0 = mean + std·e_0``, ``d_i = a d_{i-1} + k e_i`` (32), shape (n,)."""
    from carfuse.model._recursions import ar1_filter  # numba, loaded on first use

    e = rng.standard_normal(n)
    drive = math.sqrt(k2) * e
    drive[0] = mean + std * e[0]
    return ar1_filter(float(a), drive)


def _ramp_series(
    Phi: np.ndarray, Qd: np.ndarray, mean: float, std: float, n: int, rng: np.random.Generator
) -> np.ndarray:
    """First state of the exactly discretised integrated random walk, shape (n,)."""
    L = np.linalg.cholesky(Qd + 1e-300 * np.eye(2))
    x = np.array([mean + std * rng.standard_normal(), 0.0])
    w = rng.standard_normal((n, 2)) @ L.T
    out = np.empty(n)
    for i in range(n):
        out[i] = x[0]
        x = Phi @ x + w[i]
    return out
