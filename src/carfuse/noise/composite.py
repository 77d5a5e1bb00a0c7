r"""Composite sensor-error models fitted to the whole overlapping Allan variance (issue 15).

A real inertial sensor at rest shows, on its Allan deviation, white noise (slope −1/2,
IEEE 952 ``N``; a quantiser adds the white ``step²/12`` per sample), bias instability
(flat, ``B``), a bias random walk (+1/2, ``K``) and a rate ramp (+1, ``R``). The model
family here is :class:`~carfuse.model.sensor_error.SensorError`: white + quantiser,
0–3 Gauss–Markov components (the state-space approximation of bias instability, or a
short correlated error such as the paper's tachometer (43)), a random walk (34)–(35)
and a deterministic ramp. Its Allan variance is *linear* in the term variances once
the Gauss–Markov correlation times :math:`T_{c,j}` are fixed:

.. math:: σ^2_{model}(τ) = s^2 \frac{T}{τ} + \sum_j σ_j^2\, g(τ; T_{c,j}) + K^2 \frac{τ}{3}
          + R^2 \frac{τ^2}{2}

(exact sampled forms of :meth:`SensorError.allan_var`), so the fit is a variable
projection: non-negative least squares for the variances inside a Nelder–Mead search
over :math:`\log T_{c,j}`. The residuals are weighted by the equivalent degrees of
freedom ν of each Allan-variance estimate: :math:`\mathrm{var}(\hat σ^2) ≈ 2σ^4/ν`, so
the standardised residual is :math:`(\hat σ^2 - σ^2_{model})\sqrt{ν/2}/σ^2_{model}`
(iteratively reweighted with the model's own σ², which removes the bias toward small
values a data-weighted fit has). The number of Gauss–Markov components is the smallest
whose curve lies inside the measured curve's confidence band at every τ (else the one
that comes closest).

Examples
--------
>>> import numpy as np
>>> from carfuse.model.sensor_error import Component, SensorError
>>> truth = SensorError((Component("random_walk", 0.0, 1e-6),), 1e-4, 0.01)
>>> y = truth.simulate(200_000, 0.01, np.random.default_rng(1))
>>> from carfuse.noise.allan import allan_deviation
>>> ad = allan_deviation(y, 0.01)
>>> fit = fit_allan_variance(ad.tau, ad.adev**2, ad.edf, 0.01)
>>> round(fit.terms["N"] / 1e-3, 1)                  # sqrt(1e-4 * 0.01) = 1e-3
1.0
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize

from carfuse.model.sensor_error import (
    Component,
    SensorError,
    bias_instability,
    flicker_avar_factor,
)

__all__ = ["AllanFit", "fit_allan_variance", "flicker_range", "model_terms"]


@dataclass(frozen=True)
class AllanFit:
    """A composite model fitted to an Allan variance.

    Attributes
    ----------
    error : SensorError
        The fitted model (white part at ``T``, quantiser, components).
    model_avar : ndarray, shape (K,)
        Its Allan variance at the fitted ``tau`` [unit²].
    z : ndarray, shape (K,)
        Standardised residuals :math:`(\\hat σ^2 - σ^2_{model})\\sqrt{ν/2}/σ^2_{model}`.
    inside : ndarray of bool, shape (K,)
        The model's Allan deviation lies inside the measured confidence band.
    n_gm : int
        Number of Gauss–Markov components.
    terms : dict
        IEEE 952 coefficients of the model (:func:`model_terms`).
    candidates : list of dict
        ``n_gm``, ``chi2`` (sum of z²), ``inside_fraction`` of every size tried.
    """

    error: SensorError
    model_avar: np.ndarray
    z: np.ndarray
    inside: np.ndarray
    n_gm: int
    terms: dict
    candidates: list

    @property
    def inside_all(self) -> bool:
        """The model's Allan deviation is inside the band at every τ."""
        return bool(np.all(self.inside))


def _basis(tau: np.ndarray, T: float, tcs) -> np.ndarray:
    """Columns: white (per-sample variance 1), flicker (B = 1, the flat 2 ln2/π), random
    walk (q = 1), ramp (R = 1), free Gauss–Markov components (σ² = 1)."""
    cols = [
        T / tau,
        np.full(tau.size, flicker_avar_factor()),
        Component("random_walk", 0.0, 1.0).allan_var(tau, T),
        tau**2 / 2.0,
    ]
    for tc in tcs:
        cols.append(Component("gauss_markov", 1.0 / tc, 2.0 / tc).allan_var(tau, T))
    return np.column_stack(cols)


#: Index of the first free Gauss–Markov column of :func:`_basis`.
_GM0 = 4


def _solve(A: np.ndarray, avar: np.ndarray, edf: np.ndarray, fixed: np.ndarray, ref: np.ndarray):
    """Weighted NNLS of ``avar - fixed`` on ``A`` with weights ``sqrt(ν/2)/ref``."""
    w = np.sqrt(edf / 2.0) / ref
    c, _ = optimize.nnls(A * w[:, None], (avar - fixed) * w, maxiter=50 * A.shape[1])
    return c


def _fit_fixed(tau, avar, edf, T, tcs, fixed):
    """Amplitudes for fixed correlation times, 3 reweighting passes; (c, model, chi2)."""
    A = _basis(tau, T, tcs)
    ref = avar
    for _ in range(3):
        c = _solve(A, avar, edf, fixed, ref)
        model = fixed + A @ c
        ref = np.maximum(model, 1e-300)
    z = (avar - model) * np.sqrt(edf / 2.0) / ref
    return c, model, float(z @ z)


def _fit_n(tau, avar, edf, T, n, fixed):
    """Best correlation times for ``n`` free GM components (Nelder–Mead on log T_c)."""
    lo, hi = math.log(2.0 * T), math.log(10.0 * tau[-1])
    if n == 0:
        return (), _fit_fixed(tau, avar, edf, T, (), fixed)

    def f(x):
        tcs = np.exp(np.clip(np.sort(x), lo, hi))
        return _fit_fixed(tau, avar, edf, T, tcs, fixed)[2]

    best = None
    for x0 in _starts(tau, T, n):
        res = optimize.minimize(
            f, x0, method="Nelder-Mead", options={"xatol": 1e-3, "fatol": 1e-6, "maxiter": 400}
        )
        if best is None or res.fun < best.fun:
            best = res
    tcs = tuple(np.exp(np.clip(np.sort(best.x), lo, hi)))
    return tcs, _fit_fixed(tau, avar, edf, T, tcs, fixed)


def _starts(tau: np.ndarray, T: float, n: int) -> list[np.ndarray]:
    """Log-even spreads of ``n`` correlation times over the curve, a few offsets."""
    lo, hi = math.log(max(tau[0], 2.0 * T)), math.log(tau[-1])
    out = []
    for shift in (0.0, -0.25, 0.25):
        edges = np.linspace(lo, hi, n + 2)[1:-1]
        out.append(edges + shift * (hi - lo) / (n + 1) - math.log(1.89))
    return out


def flicker_range(N: float, B: float, T: float, tau_max: float) -> tuple[float, float, int]:
    """Averaging-time range [s] and number of the Gauss–Markov components of B.

    From where the flicker's share of the Allan variance falls below ~1 % of the white
    noise's (:math:`τ = 0.01 (N/0.664B)^2`: below it the measured curve's band, even at
    its largest degrees of freedom, cannot see the difference) to twice the longest τ of
    the log (so the filter's model keeps the wander a little beyond what was measured);
    one component per decade of that range (3 components hold the flat level within
    ±2.5 % over 2.4 decades and ±6 % over 3), at least 1. Real MEMS sensors need 3–5:
    the "1–3" of the usual approximation holds when white noise hides the flicker below
    τ ≈ 10 s.
    """
    hi = 2.0 * tau_max
    floor = math.sqrt(flicker_avar_factor()) * B
    lo = 0.01 * (N / floor) ** 2 if N > 0 else 2.0 * T
    lo = min(max(lo, 2.0 * T), hi / 2.0)
    return lo, hi, max(1, math.ceil(math.log10(hi / lo) - 0.2))


def model_terms(err: SensorError, tau: np.ndarray, T: float, B: float | None = None) -> dict:
    """IEEE 952 coefficients of a composite model.

    ``N`` = :math:`\\sqrt{s^2 T}` of the white part without the quantiser [unit·√s],
    ``N_total`` with it; ``quant_step`` and ``quant_var`` (= step²/12); ``B`` the fitted
    flicker coefficient when given, else the peak over ``tau`` of the Gauss–Markov
    components' summed Allan deviation divided by 0.664 [unit] (``B_tau_s`` where it
    peaks); ``K`` = √q of the random walk [unit/√s]; ``R`` the ramp's slope spread
    [unit/s]; ``gm`` the components' correlation times [s] and standard deviations [unit].
    """
    tau = np.asarray(tau, float)
    white = err.white_var * (err.sample_time_s or T) / T if err.white_var else 0.0
    gms = [c for c in err.components if c.kind == "gauss_markov"]
    gm_avar = sum((c.allan_var(tau, T) for c in gms), np.zeros(tau.size))
    k = int(np.argmax(gm_avar))
    rw = sum(c.q_continuous for c in err.components if c.kind == "random_walk")
    ramp = [c.slope_std_per_s for c in err.components if c.kind == "ramp"]
    return {
        "N": math.sqrt(white * T),
        "N_total": math.sqrt(err.white_var_at(T) * T),
        "quant_step": err.quant_step,
        "quant_var": err.quant_step**2 / 12.0,
        "B": B
        if B is not None
        else (math.sqrt(gm_avar[k] / flicker_avar_factor()) if gms else 0.0),
        "B_tau_s": float(tau[k]) if gms else None,
        "K": math.sqrt(rw),
        "R": float(math.sqrt(sum(r * r for r in ramp))),
        "gm": [
            {"correlation_time_s": 1.0 / c.beta_per_s, "std": math.sqrt(c.stationary_var)}
            for c in gms
        ],
    }


def _to_error(c, tcs, T, quant_step, unit, tau_max) -> tuple[SensorError, int]:
    """The fitted amplitudes as a SensorError (B as 1–3 GMs); also the number of B's GMs."""
    comps = [
        Component("gauss_markov", 1.0 / tc, 2.0 * v / tc)
        for tc, v in zip(tcs, c[_GM0:], strict=True)
        if v > 0.0
    ]
    n_b = 0
    if c[1] > 0.0:
        B = math.sqrt(float(c[1]))
        lo, hi, n_b = flicker_range(math.sqrt(float(c[0]) * T), B, T, tau_max)
        b_comps = bias_instability(B, lo, hi, n_b)
        comps += list(b_comps)
        n_b = len(b_comps)
    if c[2] > 0.0:
        comps.append(Component("random_walk", 0.0, float(c[2])))
    if c[3] > 0.0:
        comps.append(Component("ramp", slope_std_per_s=math.sqrt(float(c[3]))))
    return SensorError(tuple(comps), float(c[0]), T, quant_step, unit), n_b


def fit_allan_variance(
    tau,
    avar,
    edf,
    T: float,
    *,
    lo=None,
    hi=None,
    quant_step: float = 0.0,
    max_gm: int = 2,
    unit: str = "",
) -> AllanFit:
    """Fit the composite model to a measured overlapping Allan variance.

    Terms: white, flicker (bias instability B, flat), random walk, ramp, and 0..``max_gm``
    free Gauss–Markov components; the fewest free components whose model (B as 1–3
    Gauss–Markov components, :func:`flicker_range`) lies inside the band at every τ.

    Parameters
    ----------
    tau : array_like, shape (K,)
        Averaging times [s], increasing.
    avar : array_like, shape (K,)
        Measured Allan variance [unit²].
    edf : array_like, shape (K,)
        Equivalent degrees of freedom of each point (Greenhall's, or NIST Table 5).
    T : float
        Sample time [s].
    lo, hi : array_like, shape (K,), optional
        Confidence band of the Allan *deviation*; default the χ² band at 95 % on ``edf``.
    quant_step : float
        Detected quantiser step [unit]: its ``step²/12`` is a fixed part of the white
        level; the fitted white part is what remains (≥ 0).
    max_gm : int
        Most free Gauss–Markov components (0–2; B brings its own 1–3).
    unit : str
        Unit of the reading, carried into the model.

    Returns
    -------
    AllanFit
    """
    from scipy import stats

    tau, avar, edf = (np.asarray(v, float) for v in (tau, avar, edf))
    if lo is None or hi is None:
        lo = np.sqrt(avar * edf / stats.chi2.ppf(0.975, edf))
        hi = np.sqrt(avar * edf / stats.chi2.ppf(0.025, edf))
    fixed = np.full(tau.size, quant_step**2 / 12.0 * T) / tau
    cands = []
    for n in range(max_gm + 1):
        tcs, (c, _, chi2) = _fit_n(tau, avar, edf, T, n, fixed)
        err, n_b = _to_error(c, tcs, T, quant_step, unit, float(tau[-1]))
        model = err.allan_var(tau, T)
        adev = np.sqrt(model)
        inside = (adev >= np.asarray(lo) * (1 - 1e-9)) & (adev <= np.asarray(hi) * (1 + 1e-9))
        cands.append((n, err, c, model, chi2, inside, n_b))
        if np.all(inside) or (n > 0 and np.sum(c[_GM0:] > 0) < n):
            break  # inside everywhere, or a component came out empty: more would not help
    ok = [x for x in cands if np.all(x[5])]
    # The smallest model inside the band everywhere; else the closest to it.
    pick = ok[0] if ok else min(cands, key=lambda x: (-np.mean(x[5]), x[4]))
    n, err, c, model, chi2, inside, n_b = pick
    z = (avar - model) * np.sqrt(edf / 2.0) / model
    terms = model_terms(err, tau, T, B=math.sqrt(float(c[1])))
    terms["n_gm_bias_instability"] = n_b
    terms["n_gm_free"] = int(np.sum(c[_GM0:] > 0))
    return AllanFit(
        error=err,
        model_avar=model,
        z=z,
        inside=inside,
        n_gm=sum(1 for k in err.components if k.kind == "gauss_markov"),
        terms=terms,
        candidates=[
            {"n_gm_free": x[0], "chi2": x[4], "inside_fraction": float(np.mean(x[5]))}
            for x in cands
        ],
    )


def _kalman_kernel():
    """The numba-compiled Kalman innovations loop (compiled once, cached)."""
    import numba

    @numba.njit(cache=True)
    def run(y, Phi, Qd, h, r, x, P):  # pragma: no cover - compiled
        n, k = y.size, x.size
        e = np.empty(n)
        F = np.empty(n)
        Ph = np.empty(k)
        for i in range(n):
            for a in range(k):
                s = 0.0
                for b in range(k):
                    s += P[a, b] * h[b]
                Ph[a] = s
            f = r
            pred = 0.0
            for a in range(k):
                f += h[a] * Ph[a]
                pred += h[a] * x[a]
            ei = y[i] - pred
            e[i] = ei
            F[i] = f
            for a in range(k):  # update: x += K e, P -= K Ph'
                x[a] += Ph[a] / f * ei
            for a in range(k):
                for b in range(k):
                    P[a, b] -= Ph[a] * Ph[b] / f
            x = Phi @ x  # predict
            P = Phi @ P @ Phi.T + Qd
            for a in range(k):
                for b in range(a):
                    v = 0.5 * (P[a, b] + P[b, a])
                    P[a, b] = v
                    P[b, a] = v
        return e, F

    return run


def innovations(err: SensorError, d, T: float) -> np.ndarray:
    """Standardised one-step prediction errors of a zero-mean log under a composite model.

    A Kalman filter on :meth:`SensorError.at` ``(T)`` (exact Φ, Q_d, h, r); the levels of
    the random walks and ramps are unknown at the start (prior variance: the log's
    variance, slopes: the ramp's spread), the Gauss–Markov states start stationary.
    Loops compiled with numba (a 5-state filter over 2.6·10⁵ samples takes ~0.1 s).

    Parameters
    ----------
    err : SensorError
    d : array_like, shape (N,)
        The log with its mean removed [unit].
    T : float
        Sample time [s].

    Returns
    -------
    ndarray, shape (N - 1,)
        ``e_i / sqrt(F_i)`` for i = 1..N-1 (the first, from the prior, is dropped).
    """
    d = np.ascontiguousarray(d, dtype=float)
    D = err.at(T)
    P0 = D.P0.copy()
    i = 0
    for c in err.components:
        if c.kind in ("random_walk", "ramp", "rate_ramp"):
            P0[i, i] = max(P0[i, i], float(np.var(d)))
        i += c.n_states
    if D.Phi.shape[0] == 0:
        return d[1:] / math.sqrt(D.r)
    e, F = _kalman_kernel()(d, D.Phi, D.Qd, D.h, float(D.r), D.x0.copy(), P0)
    return e[1:] / np.sqrt(F[1:])
