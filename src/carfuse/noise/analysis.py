"""Per-channel noise characterisation of a stationary log (sensor at rest), SPEC §6.

:func:`characterise_channel` runs, for one channel:

1. checks of the input (uniform sampling, finite values, length);
2. removal of the mean (``dc_bias``);
3. unit-root tests (ADF and KPSS, :mod:`carfuse.noise.diagnostics`) that decide
   between a stationary error (Gauss-Markov, (32)-(33), (43), (45)) and an integrated
   one (random walk, (34)-(35)) -- so a random walk is reported as ``a = 1``, not as
   ``a = 0.9999``;
4. maximum-likelihood fits of the candidate models of that class
   (:mod:`carfuse.noise.models`), whiteness tests of their innovations ``n`` (Ljung-Box
   at several lags, ACF band, zero mean; normality reported), and the choice of the
   model with the smallest information criterion among those whose ``n`` is white;
5. checks that the log really is stationary (steps, bursts, trends, drift) -- refused
   with :class:`~carfuse.noise.errors.NonStationaryError` or trimmed;
6. the continuous-time model (33) and the ``Q``/``R`` entries of the fusion filter;
7. the overlapping Allan deviation, the IEEE 952 terms and the model's predicted ADEV.

:func:`characterise_signals` does it for the channels of a signal dict and returns the
flat metrics of the stage.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from carfuse.model.sensor_error import SensorError
from carfuse.noise import allan as _allan
from carfuse.noise import composite as _composite_mod
from carfuse.noise import diagnostics as _diag
from carfuse.noise import models as _models
from carfuse.noise.errors import LogTooShortError, NoiseError, NonStationaryError

__all__ = [
    "ANGULAR_CHANNELS",
    "CHANNEL_UNITS",
    "DEFAULT_CHANNELS",
    "NoiseOptions",
    "characterise_channel",
    "characterise_signals",
    "model_from_result",
    "noise_metrics",
    "whiten",
]

#: Channels analysed by default (the potentiometer is optional: pass it explicitly).
DEFAULT_CHANNELS = ("accel_x", "accel_y", "tachometer", "compass")

#: SI units of the channels the noise stage characterises (docs/contracts.md).
CHANNEL_UNITS = {
    "accel_x": "m/s^2",
    "accel_y": "m/s^2",
    "accel_z": "m/s^2",
    "gyro_x": "rad/s",
    "gyro_y": "rad/s",
    "gyro_z": "rad/s",
    "tachometer": "rad/s",
    "compass": "rad",
    "potentiometer": "rad",
    "mag_x": "T",
    "mag_y": "T",
    "mag_z": "T",
}

#: Angle channels, unwrapped before the analysis (a heading near +-pi must not jump).
ANGULAR_CHANNELS = frozenset({"compass", "potentiometer"})

#: Samples dropped either side of a cut in ``on_nonstationary="trim"`` mode.
_TRIM_GUARD = 20

_STATIONARY_CLASS = "stationary"
_INTEGRATED_CLASS = "integrated"


@dataclass(frozen=True)
class NoiseOptions:
    """Settings of the noise characterisation (config section ``noise``).

    Attributes
    ----------
    criterion : {"bic", "aic"}
        Information criterion of the model choice.
    ar1_method : {"mle", "ols", "yule_walker"}
        Estimator of the Gauss-Markov (32) fit.
    max_ar_order : int
        Highest AR(p) order tried (``>= 1``; ``1`` tries no AR(p) beyond (32)).
    ljung_box_lags : tuple of int
        Ljung-Box lags (samples); the ACF band is checked up to the largest.
    alpha_whiteness : float
        Family-wise level of the whiteness decision (Bonferroni over the Ljung-Box lags
        and the ACF band) and level of the normality test.
    alpha_unit_root : float
        Level of the ADF and KPSS tests.
    alpha_stationarity : float
        Level of each of the ~5 non-stationarity checks (small: a false refusal stops
        the workflow, ~5e-5 per channel at 1e-5; a vehicle that moves gives p-values
        below 1e-10).
    on_nonstationary : {"raise", "trim"}
        Refuse a non-stationary log, or cut it at the change and keep the longer part.
    max_trims : int
        Most cuts in ``"trim"`` mode before giving up.
    min_samples : int
        Shortest log analysed at all.
    target_a_se : float or None
        Required standard error of ``a``; a log too short for it raises
        :class:`LogTooShortError` saying how long it must be.
    target_k2_rel_se : float or None
        Required relative standard error of ``k2``.
    max_dt_jitter : float
        Largest allowed ``|dt/T - 1|`` of the sample times (uniform sampling assumed).
    allan_per_decade : int
        Averaging times per decade of the Allan deviation.
    allan_max_fraction : float
        Largest averaging factor as a fraction of the log length.
    allan_ci : float
        Confidence level of the Allan-deviation intervals.
    time_domain_max_samples : int
        Longest leading part of the log the time-domain fits, unit-root and whiteness
        tests run on (their cost grows with N; 2^16 samples pin the short-τ parameters
        far better than the Allan variance does); the Allan variance, the composite fit
        and the step/burst checks always use the whole log.
    """

    criterion: str = "bic"
    ar1_method: str = "mle"
    max_ar_order: int = 5
    ljung_box_lags: tuple[int, ...] = (5, 10, 20, 50)
    alpha_whiteness: float = 0.01
    alpha_unit_root: float = 0.05
    alpha_stationarity: float = 1e-5
    on_nonstationary: str = "raise"
    max_trims: int = 3
    min_samples: int = 200
    target_a_se: float | None = None
    target_k2_rel_se: float | None = None
    max_dt_jitter: float = 0.05
    allan_per_decade: int = 10
    allan_max_fraction: float = 0.25
    allan_ci: float = 0.95
    time_domain_max_samples: int = 1 << 16

    def __post_init__(self):
        def bad(key, expected):
            raise NoiseError(f"noise option {key!r} = {getattr(self, key)!r}: expected {expected}")

        if self.criterion not in ("bic", "aic"):
            bad("criterion", "'bic' or 'aic'")
        if self.ar1_method not in ("mle", "ols", "yule_walker"):
            bad("ar1_method", "'mle', 'ols' or 'yule_walker'")
        if self.on_nonstationary not in ("raise", "trim"):
            bad("on_nonstationary", "'raise' or 'trim'")
        if not (isinstance(self.max_ar_order, int) and 1 <= self.max_ar_order <= 20):
            bad("max_ar_order", "an integer in [1, 20]")
        lags = tuple(self.ljung_box_lags)
        if not lags or any((not isinstance(h, int)) or h < 1 for h in lags):
            bad("ljung_box_lags", "a non-empty list of positive integers")
        object.__setattr__(self, "ljung_box_lags", tuple(sorted(set(lags))))
        for key in ("alpha_whiteness", "alpha_unit_root", "alpha_stationarity", "allan_ci"):
            if not 0.0 < getattr(self, key) < 1.0:
                bad(key, "a number in (0, 1)")
        for key in ("target_a_se", "target_k2_rel_se"):
            v = getattr(self, key)
            if v is not None and not v > 0:
                bad(key, "null or a number > 0")
        if not self.min_samples >= 50:
            bad("min_samples", "an integer >= 50")
        if not 0.0 < self.allan_max_fraction <= 0.5:
            bad("allan_max_fraction", "a number in (0, 0.5]")
        if not self.max_dt_jitter > 0:
            bad("max_dt_jitter", "a number > 0")
        if not (
            isinstance(self.time_domain_max_samples, int) and self.time_domain_max_samples >= 1000
        ):
            bad("time_domain_max_samples", "an integer >= 1000")

    @classmethod
    def from_mapping(cls, mapping: dict | None, where: str = "noise") -> NoiseOptions:
        """Build from a config mapping, refusing unknown keys by name."""
        mapping = dict(mapping or {})
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(mapping) - known)
        if unknown:
            raise NoiseError(
                f"{where}: unknown option(s) {unknown}; known options are {sorted(known)}"
            )
        if "ljung_box_lags" in mapping:
            mapping["ljung_box_lags"] = tuple(mapping["ljung_box_lags"])
        return cls(**mapping)


# ------------------------------------------------------------------------- helpers


def _clean(x):
    """JSON-ready copy: numpy scalars to Python, non-finite floats to None."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return [_clean(v) for v in x.tolist()]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    return x


def _validate(t, values, channel: str, opts: NoiseOptions, source: str | None):
    where = f"{source}: " if source else ""
    t = np.asarray(t, dtype=float)
    y = np.asarray(values, dtype=float)
    if t.ndim != 1 or y.ndim != 1 or t.size != y.size:
        raise NoiseError(
            f"{where}channel {channel!r}: 't' and 'value' must be 1-D of equal length, got "
            f"shapes {t.shape} and {y.shape}"
        )
    for name, arr in (("t", t), ("value", y)):
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            raise NoiseError(
                f"{where}channel {channel!r}: field {name!r} has {bad.size} non-finite "
                f"value(s), first at index {int(bad[0])}; expected finite numbers"
            )
    if y.size < opts.min_samples:
        raise LogTooShortError(
            channel,
            y.size,
            opts.min_samples,
            "any analysis (min_samples)",
            float(np.median(np.diff(t))) if t.size > 1 else float("nan"),
        )
    dt = np.diff(t)
    if np.any(dt <= 0):
        i = int(np.flatnonzero(dt <= 0)[0])
        raise NoiseError(
            f"{where}channel {channel!r}: field 't' is not strictly increasing at index "
            f"{i + 1} (t = {t[i + 1]!r} s after {t[i]!r} s)"
        )
    T = float(np.median(dt))
    dev = np.abs(dt / T - 1.0)
    if dev.max() > opts.max_dt_jitter:
        i = int(np.argmax(dev))
        raise NoiseError(
            f"{where}channel {channel!r}: field 't' is not uniformly sampled: step "
            f"{dt[i]:.6g} s at t = {t[i]:.6g} s against the median T = {T:.6g} s "
            f"(|dt/T - 1| = {dev[i]:.3g} > max_dt_jitter = {opts.max_dt_jitter}); "
            f"resample the log to a uniform grid first"
        )
    if not np.any(y != y[0]):
        raise NoiseError(f"{where}channel {channel!r}: field 'value' is constant ({y[0]!r})")
    return t, y, T


def _candidates(d: np.ndarray, T: float, cls: str, opts: NoiseOptions) -> list:
    if cls == _STATIONARY_CLASS:
        out = [_models.fit_white(d, T), _models.fit_ar1(d, T, opts.ar1_method)]
        out.append(_models.fit_gauss_markov_plus_white(d, T))
        out += [_models.fit_ar(d, T, p) for p in range(2, opts.max_ar_order + 1)]
        return out
    return [_models.fit_random_walk(d, T), _models.fit_random_walk_plus_white(d, T)]


def _assess(fit, cls: str, opts: NoiseOptions) -> dict:
    w = _diag.whiteness_tests(
        fit.innovations, opts.ljung_box_lags, fit.arma_df, opts.alpha_whiteness
    )
    extra = 1 if cls == _STATIONARY_CLASS else 0  # the removed mean
    ic = fit.information_criterion(opts.criterion, extra)
    return {"fit": fit, "class": cls, "whiteness": w, "ic": ic}


def _summary(c: dict) -> dict:
    f = c["fit"]
    return {
        "model": f.model.name,
        "a": f.model.a,
        "k2": f.model.k2,
        "r_white": f.model.r,
        "loglik": f.loglik,
        "n_params": f.n_params + (1 if c["class"] == _STATIONARY_CLASS else 0),
        "ic": c["ic"] if math.isfinite(c["ic"]) else None,
        "white": c["whiteness"]["white"],
        "ljung_box_min_p": c["whiteness"]["ljung_box_min_p"],
    }


def _pick(cands: list[dict]) -> tuple[dict, bool]:
    finite = [c for c in cands if math.isfinite(c["ic"])]
    white = [c for c in finite if c["whiteness"]["white"]]
    pool = white or finite
    return min(pool, key=lambda c: c["ic"]), bool(white)


# ---------------------------------------------------------------------- analysis


def _time_domain(d, T, opts: NoiseOptions, msgs: list) -> dict:
    """Unit-root class and the time-domain candidates; the paper's (32) always reported."""
    ur = _diag.unit_root_tests(d, opts.alpha_unit_root, "c")
    classes = {"stationary": [_STATIONARY_CLASS], "integrated": [_INTEGRATED_CLASS]}.get(
        ur["decision"], [_STATIONARY_CLASS, _INTEGRATED_CLASS]
    )
    cands = []
    for cls in classes:
        cands += [_assess(f, cls, opts) for f in _candidates(d, T, cls, opts)]
    if ur["decision"] == "inconclusive":
        chosen_class = _pick(cands)[0]["class"]
        class_how = (
            f"unit-root tests inconclusive ({ur['reason']}); class {chosen_class!r} chosen "
            f"by {opts.criterion.upper()} over both classes"
        )
        msgs.append(class_how)
    else:
        chosen_class = classes[0]
        class_how = f"unit-root tests: {ur['reason']} -> {chosen_class}"
    in_class = [c for c in cands if c["class"] == chosen_class]
    sel, any_white = _pick(in_class)
    ar1 = next((c for c in cands if c["fit"].model.name == "gauss_markov"), None)
    if ar1 is None:
        ar1 = _assess(_models.fit_ar1(d, T, opts.ar1_method), _STATIONARY_CLASS, opts)
    return {
        "ur": ur,
        "cands": cands,
        "in_class": in_class,
        "class": chosen_class,
        "class_how": class_how,
        "sel": sel,
        "any_white": any_white,
        "ar1": ar1,
        "criterion": opts.criterion,
    }


def _ar1_message(td: dict, opts: NoiseOptions, accepted: bool) -> str:
    """What became of the paper's inverse shaping filter (32), from its tests."""
    ar1, model, sel = td["ar1"], td["sel"]["fit"].model, td["sel"]
    w = ar1["whiteness"]
    if accepted:
        return (
            f"AR(1) inverse shaping filter (32) accepted: a = {model.a:.6g} +- "
            f"{sel['fit'].se['a']:.2g}, innovations white (min Ljung-Box p = "
            f"{w['ljung_box_min_p']:.3g}) and its Allan deviation inside the measured band"
        )
    if td["class"] == _INTEGRATED_CLASS:
        return (
            f"AR(1) rejected: unit root ({td['ur']['reason']}; the AR(1) fit would give "
            f"a = {ar1['fit'].model.a:.6g}); modelled as {model.name} (34)-(35)"
        )
    if not w["white"]:
        return (
            f"AR(1) rejected: its innovations are not white (min Ljung-Box p = "
            f"{w['ljung_box_min_p']:.2g}, ACF band p = {w['acf_band_p']:.2g})"
        )
    if model.name != "gauss_markov":
        return (
            f"AR(1) passes the whiteness tests but {opts.criterion.upper()} prefers "
            f"{model.name} (by {ar1['ic'] - sel['ic']:.1f})"
        )
    return "AR(1) passes the whiteness tests but its Allan deviation leaves the measured band"


#: Time-domain models with an exact SensorError form (AR(p), p >= 2, has none).
_SENSOR_ERROR_MODELS = frozenset(
    {"white", "gauss_markov", "gauss_markov_plus_white", "random_walk", "random_walk_plus_white"}
)


def _td_error(model: _models.NoiseModel, quant: dict, unit: str) -> SensorError:
    """The time-domain model as the one sensor-error model (white part net of a quantiser)."""
    q = quant["step"] if quant["detected"] else 0.0
    qv = q * q / 12.0
    if model.name == "white":
        return SensorError((), max(model.k2 - qv, 0.0), model.T, q, unit)
    return SensorError.from_ar1(
        model.a, model.k2, model.T, max(model.r - qv, 0.0), quant_step=q, unit=unit
    )


def _allan_first(y, T, model, opts: NoiseOptions):
    """Model-free Allan deviation (noise types from the time-domain model's slope)."""
    m = _allan.default_m(y.size, opts.allan_per_decade, opts.allan_max_fraction)
    pred = _allan.predicted_adev(model, m)
    alpha = _allan.noise_type_from_slope(_allan._local_slope(m * T, pred, 1))
    ad = _allan.allan_deviation(y, T, m, ci=opts.allan_ci, alpha=alpha)
    return ad, pred


def _familywise_band(ad) -> tuple[np.ndarray, np.ndarray]:
    """The Allan-deviation band at family-wise level ``ci`` over all τ (Bonferroni).

    Each τ's χ² interval at level ``1 - (1 - ci)/K``: a true model leaves the per-τ 95 %
    band somewhere on a 40-point curve in about half of the logs, so a per-τ band would
    refuse correct models; Bonferroni is conservative here (neighbouring τ are
    correlated).
    """
    from scipy import stats

    q = (1.0 - ad.ci) / ad.tau.size
    lo = ad.adev * np.sqrt(ad.edf / stats.chi2.ppf(1.0 - q / 2.0, ad.edf))
    hi = ad.adev * np.sqrt(ad.edf / stats.chi2.ppf(q / 2.0, ad.edf))
    return lo, hi


def _inside(ad, model_adev, familywise: bool = True) -> np.ndarray:
    lo, hi = _familywise_band(ad) if familywise else (ad.lo, ad.hi)
    return (model_adev >= lo * (1 - 1e-9)) & (model_adev <= hi * (1 + 1e-9))


def _td_consistent(ad, fit) -> np.ndarray:
    """Per τ: does the time-domain model's Allan deviation, within ±2 standard errors of
    each of its parameters, meet the family-wise band? (Its k² is known to a few per cent
    only from a short log; the long-τ Allan points are that precise too.)"""
    from dataclasses import replace

    model = fit.model
    lo, hi = _familywise_band(ad)
    curves = [_allan.predicted_adev(model, ad.m)]
    for key, attr in (("k2", "k2"), ("r", "r"), ("a", "a")):
        se = fit.se.get(key)
        if not se or model.name == "white" and key != "k2":
            continue
        for sgn in (-2.0, 2.0):
            v = getattr(model, attr) + sgn * se
            if attr in ("k2", "r") and v <= 0 or attr == "a" and not 0.0 < v < 1.0:
                continue
            kw = {attr: v, **({"ar": (v,)} if attr == "a" else {})}
            curves.append(_allan.predicted_adev(replace(model, **kw), ad.m))
    env_lo, env_hi = np.min(curves, axis=0), np.max(curves, axis=0)
    return (env_hi >= lo * (1 - 1e-9)) & (env_lo <= hi * (1 + 1e-9))


def _composite(y, d_td, T, ad, quant, opts: NoiseOptions, unit: str) -> dict:
    """Composite model on the whole Allan variance, edf refreshed from its own slope."""
    step = quant["step"] if quant["detected"] else 0.0
    lo, hi = _familywise_band(ad)
    fit = _composite_mod.fit_allan_variance(
        ad.tau, ad.adev**2, ad.edf, T, lo=lo, hi=hi, quant_step=step, unit=unit
    )
    alpha = _allan.noise_type_from_slope(_allan._local_slope(ad.tau, np.sqrt(fit.model_avar), 1))
    ad = _allan.allan_deviation(y, T, ad.m, ci=opts.allan_ci, alpha=alpha)
    lo, hi = _familywise_band(ad)
    fit = _composite_mod.fit_allan_variance(
        ad.tau, ad.adev**2, ad.edf, T, lo=lo, hi=hi, quant_step=step, unit=unit
    )
    n = _composite_mod.innovations(fit.error, d_td, T)
    w = _diag.whiteness_tests(n, opts.ljung_box_lags, 0, opts.alpha_whiteness)
    return {"fit": fit, "ad": ad, "innovations": n, "whiteness": w}


def _td_checks(d, td, t0, T, opts: NoiseOptions) -> list:
    """The time-domain model's stationarity checks (unchanged from the paper's path)."""
    fit = td["sel"]["fit"]
    model = fit.model
    checks = _diag.stationarity_checks(
        d,
        fit.innovations,
        T,
        integrated=model.integrated,
        long_run_var=None if model.integrated else _models.long_run_variance(model),
        q=model.k2,
        r=model.r,
        alpha=opts.alpha_stationarity,
        t0=t0,
    )
    td["ur_ct"] = None
    if model.integrated:
        ur_ct = td["ur_ct"] = _diag.unit_root_tests(d, opts.alpha_unit_root, "ct")
        if ur_ct["decision"] == "stationary":
            checks.append(
                {
                    "test": "trend_stationary",
                    "statistic": ur_ct["adf"]["statistic"],
                    "p": ur_ct["kpss"]["p"],
                    "index": None,
                    "t_s": None,
                    "passed": False,
                    "description": "stationary around a linear trend, not around a constant "
                    f"(around a line: {ur_ct['reason']})",
                }
            )
    return checks


def _precision_needs(td, N, opts: NoiseOptions, msgs: list) -> list:
    """Samples the log would need for the requested precision of the time-domain fit."""
    fit, ar1 = td["sel"]["fit"], td["ar1"]
    model = fit.model
    need = []
    if opts.target_a_se is not None:
        a_se = fit.se.get("a") if model.name != "white" else ar1["fit"].se["a"]
        if model.integrated:
            msgs.append("target_a_se does not apply: a = 1 is fixed by the unit-root tests")
        elif a_se is not None and a_se > opts.target_a_se:
            a_ref = model.a if model.name != "white" else ar1["fit"].model.a
            n_req = (
                _models.required_samples(a_ref, opts.target_a_se)
                if model.name == "gauss_markov" and abs(a_ref) < 1
                else math.ceil(N * (a_se / opts.target_a_se) ** 2)
            )
            need.append(
                (
                    max(n_req, N + 1),
                    f"se(a) = {opts.target_a_se:g} (it is {a_se:.3g}; "
                    f"N = (1 - a^2)/se^2 for AR(1))",
                )
            )
    if opts.target_k2_rel_se is not None and fit.se.get("k2"):
        rel = fit.se["k2"] / model.k2
        if rel > opts.target_k2_rel_se:
            need.append(
                (
                    max(math.ceil(N * (rel / opts.target_k2_rel_se) ** 2), N + 1),
                    f"relative se(k2) = {opts.target_k2_rel_se:g} (it is {rel:.3g})",
                )
            )
    return need


def _analyse(t, y, T, channel, unit, opts, source):
    msgs: list[str] = []
    N = y.size
    dc = float(np.mean(y))
    d = y - dc
    quant = _diag.quantisation(y)
    n_td = min(N, opts.time_domain_max_samples)
    if n_td < N:
        msgs.append(
            f"time-domain fits and tests on the first {n_td} of {N} samples "
            f"(time_domain_max_samples); the Allan variance on all of them"
        )
    td = _time_domain(d[:n_td], T, opts, msgs)
    model = td["sel"]["fit"].model
    ad, td_pred = _allan_first(y, T, model, opts)
    td_inside = _td_consistent(ad, td["sel"]["fit"])
    td_ok = td["any_white"] and bool(np.all(td_inside)) and model.name in _SENSOR_ERROR_MODELS
    comp = None
    if td_ok:
        err = _td_error(model, quant, unit)
        checks = _td_checks(d[:n_td], td, float(t[0]), T, opts)
        accepted, family = True, "time_domain"
        w = td["sel"]["whiteness"]
        model_adev = td_pred
    else:
        comp = _composite(y, d[:n_td], T, ad, quant, opts, unit)
        ad, err, w = comp["ad"], comp["fit"].error, comp["whiteness"]
        model_adev = np.sqrt(comp["fit"].model_avar)
        checks = _diag.model_change_checks(
            y, T, lambda tau: err.allan_var(tau, T), opts.alpha_stationarity, float(t[0])
        )
        td["ur_ct"] = None
        accepted, family = bool(comp["fit"].inside_all and w["white"]), "composite"
        msgs.append(_composite_message(td, comp, td_inside, accepted))
    ar1_accepted = td_ok and model.name == "gauss_markov"
    msgs.append(_ar1_message(td, opts, ar1_accepted))
    if quant["detected"]:
        msgs.append(_quant_message(quant, err, T))
    need = _precision_needs(td, N, opts, msgs)
    result = _result(channel, source, unit, T, N, dc, td, comp, err, w, ad, model_adev, quant, msgs)
    result.update(accepted=accepted, model_family=family, time_domain_samples=n_td)
    result["ar1"]["accepted"] = ar1_accepted
    result["ar1"]["allan_inside_fraction"] = float(np.mean(td_inside))
    result["allan"]["familywise_lo"], result["allan"]["familywise_hi"] = _familywise_band(ad)
    result["stationarity"] = checks
    return result, [c for c in checks if not c["passed"]], need


def _composite_message(td, comp, td_inside, accepted) -> str:
    fit, w = comp["fit"], comp["whiteness"]
    why = (
        "no time-domain model whitens the innovations"
        if not td["any_white"]
        else f"the time-domain model {td['sel']['fit'].model.name} leaves the measured Allan "
        f"band at {int(np.sum(~td_inside))} of {td_inside.size} averaging times"
    )
    t = fit.terms
    verdict = "accepted" if accepted else "NOT accepted"
    return (
        f"{why}: composite model fitted to the whole Allan variance ({verdict}: inside the "
        f"family-wise band at {int(np.sum(fit.inside))} of {fit.inside.size} averaging times, "
        f"innovations "
        f"white = {w['white']} (min Ljung-Box p = {w['ljung_box_min_p']:.3g})); "
        f"N = {t['N']:.4g}, B = {t['B']:.4g} ({t['n_gm_bias_instability']} Gauss-Markov "
        f"states), K = {t['K']:.4g}, R = {t['R']:.4g}, {t['n_gm_free']} free Gauss-Markov"
    )


def _quant_message(quant, err: SensorError, T: float) -> str:
    white = err.white_var * (err.sample_time_s or T) / T
    share = quant["var"] / (quant["var"] + white) if quant["var"] + white > 0 else 1.0
    dom = "dominates" if share >= 0.5 else "does not dominate"
    return (
        f"quantised: {quant['n_levels']} distinct levels on a step of {quant['step']:.6g}; "
        f"its step^2/12 = {quant['var']:.3g} is {100 * share:.0f} % of the white noise "
        f"({dom}) and is modelled as such"
    )


def _ar1_summary(ar1: dict) -> dict:
    """The paper's AR(1) fit (32), always reported."""
    return {
        "a": ar1["fit"].model.a,
        "a_se": ar1["fit"].se["a"],
        "k2": ar1["fit"].model.k2,
        "k2_ci95": list(ar1["fit"].k2_ci95),
        "method": ar1["fit"].method,
        "white": ar1["whiteness"]["white"],
        "ljung_box_min_p": ar1["whiteness"]["ljung_box_min_p"],
    }


def _units(unit: str, ct: dict) -> dict:
    """Units of the result's entries."""
    u, u2 = unit, f"({unit})^2"
    return {
        "value": u,
        "dc_bias": u,
        "a": "1",
        "k2": u2,
        "r_white": u2,
        "sample_time_s": "s",
        "duration_s": "s",
        "acf_band": "1",
        "allan.tau_s": "s",
        "allan.adev": u,
        "ieee952.N": f"{u}*s^0.5",
        "ieee952.B": u,
        "ieee952.K": f"{u}/s^0.5",
        "ieee952.R": f"{u}/s",
        **ct["units"],
    }


def _discrete_dict(D, T: float) -> dict:
    """The filter-ready form of the error at ``T`` [s]: Φ, Qd, h, r, x0, P0 (a DiscreteError)."""
    return {"T": T, "Phi": D.Phi, "Qd": D.Qd, "h": D.h, "r": D.r, "x0": D.x0, "P0": D.P0}


def _time_domain_dict(td: dict) -> dict:
    """The ``unit_root`` and ``selection`` entries of a channel result (time-domain fit ``td``)."""
    return {
        "unit_root": {
            "level": td["ur"],
            "trend": td.get("ur_ct"),
            "class": td["class"],
            "how": td["class_how"],
        },
        "selection": {
            "criterion": td["criterion"],
            "chosen_by": "smallest criterion among candidates with white innovations"
            if td["any_white"]
            else "smallest criterion (no candidate passed the whiteness tests)",
            "candidates": [_summary(c) for c in td["cands"]],
        },
    }


def _result(channel, source, unit, T, N, dc, td, comp, err, w, ad, model_adev, quant, msgs):
    """The JSON-ready channel result (the old keys, plus the one sensor-error model)."""
    fit, ar1 = td["sel"]["fit"], td["ar1"]
    model = fit.model
    composite = comp is not None
    ct = _models.continuous_time(model, unit)
    D = err.at(T)
    out = {
        "channel": channel,
        "source": source,
        "unit": unit,
        "model": "composite" if composite else model.name,
        "sensor_error": err.to_dict(),
        "discrete": {**_discrete_dict(D, T), "n_states": err.n_states},
        "sample_time_s": T,
        "n_samples": N,
        "duration_s": N * T,
        "dc_bias": dc,
        "quantisation": quant,
        "ljung_box_p": w["ljung_box_p"],
        "ljung_box_min_p": w["ljung_box_min_p"],
        "normality_p": w["normality_p"],
        "normality_test": w["normality_test"],
        "acf_band": w["acf_band"],
        "acf_fraction_inside": w["acf_fraction_inside"],
        "whiteness": w,
        "whiteness_passed": w["white"],
        "gaussian_passed": w["gaussian"],
        "ar1": _ar1_summary(ar1),
        **_time_domain_dict(td),
        "allan": {
            **ad.to_dict(),
            "model_adev": np.asarray(model_adev).tolist(),
            "ieee952": _allan.ieee952_terms(ad.tau, ad.adev, ad.edf),
            "model_terms": comp["fit"].terms
            if composite
            else _composite_mod.model_terms(err, ad.tau, T),
        },
        "fit_notes": list(fit.notes),
        "messages": msgs,
        "units": _units(unit, ct),
    }
    if composite:
        out["composite"] = {
            "candidates": comp["fit"].candidates,
            "inside": comp["fit"].inside,
            "z": comp["fit"].z,
            "time_domain_model": model.name,
        }
        out.update({k: None for k in ("a", "a_se", "ar", "k2", "k2_se")})
        out.update(k2_ci95=[None, None], r_white=D.r, r_white_se=None, state=True)
        out.update(state_dim=err.n_states, q_discrete=None, stationary_std=None)
        return out
    out.update(
        a=model.a,
        a_se=fit.se.get("a"),
        ar=list(model.ar) if model.name.startswith("ar") else None,
        k2=model.k2,
        k2_se=fit.se.get("k2"),
        k2_ci95=list(fit.k2_ci95),
        r_white_se=fit.se.get("r"),
        **{k: ct[k] for k in ct if k != "units"},
    )
    return out


def characterise_channel(
    t,
    values,
    channel: str,
    *,
    unit: str | None = None,
    options: NoiseOptions | dict | None = None,
    source: str | None = None,
) -> dict:
    """Characterise the error of one sensor channel from a log recorded at rest.

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times, s (uniform within ``options.max_dt_jitter``).
    values : array_like, shape (N,)
        Readings, SI unit of the channel.
    channel : str
        Signal name (``accel_x``, ``tachometer``, ...); angle channels
        (:data:`ANGULAR_CHANNELS`) are unwrapped first.
    unit : str, optional
        Unit of ``values``; default from :data:`CHANNEL_UNITS` (``"unknown"`` otherwise).
    options : NoiseOptions or dict, optional
    source : str, optional
        File the log came from, for messages.

    Returns
    -------
    dict
        JSON-ready. Main keys (units in ``result["units"]``):

        ``model``
            ``white | gauss_markov | gauss_markov_plus_white | ar<p> | random_walk |
            random_walk_plus_white``.
        ``a``, ``a_se``
            Lag-one coefficient of (32) and its standard error (``a = 1`` for the random
            walks, ``0`` for white, ``phi_1`` for ``ar<p>`` with all of them in ``ar``;
            ``a_se`` is ``None`` where ``a`` is fixed).
        ``k2``, ``k2_se``, ``k2_ci95``
            Driving-noise variance per sample (``q`` of a random walk), its standard
            error and 95 % interval.
        ``r_white``
            White measurement-noise variance (the whole variance for ``white``).
        ``dc_bias``
            Mean of the log (the sensor bias only if the true value is zero).
        ``sample_time_s``
            ``T``, the median sample interval.
        ``beta_per_s``, ``q_continuous``
            Continuous model ``d' = -beta d + w`` that reproduces (32) exactly when
            discretised over ``T``: ``-ln(a)/T`` and ``2 beta k2 / (1 - a^2)`` (random
            walks: ``0`` and ``k2/T``). What the fusion filter loads.
        ``beta_paper_per_s``, ``q_continuous_paper``
            The paper's (33), ``(1 - a)/T`` and ``k2/T`` (Euler), for comparison.
        ``q_discrete``
            Per-step process-noise variance (``0`` for white); ``state`` and
            ``state_dim`` say whether the error needs a filter state.
        ``ljung_box_p``, ``ljung_box_min_p``, ``normality_p``, ``acf_band``,
        ``whiteness_passed``, ``gaussian_passed``, ``whiteness``
            Tests of the chosen model's innovations.
        ``ar1``
            The paper's AR(1) fit, always, with ``accepted``.
        ``unit_root``, ``selection``, ``stationarity``
            The evidence behind the choices.
        ``allan``
            ``tau_s``, ``adev``, ``ci_lo``, ``ci_hi``, ``edf``, ``model_adev``,
            ``ieee952`` (``N``, ``B``, ``B_flat``, ``K``).
        ``segment``
            Analysed part of the log (after any trimming).
        ``messages``
            What was decided and why, in words.

    Raises
    ------
    NoiseError
        Bad input (non-uniform sampling, non-finite values, ...).
    LogTooShortError
        Fewer than ``min_samples`` samples, or too short for ``target_a_se`` /
        ``target_k2_rel_se``.
    NonStationaryError
        The log has a step, trend, burst or drift (``on_nonstationary="raise"``, or
        still after ``max_trims`` cuts).
    """
    opts = options if isinstance(options, NoiseOptions) else NoiseOptions.from_mapping(options)
    if unit is None:
        unit = CHANNEL_UNITS.get(channel, "unknown")
    t, y, T = _validate(t, values, channel, opts, source)
    if channel in ANGULAR_CHANNELS:
        y = np.unwrap(y)
    lo, hi = 0, y.size
    trims: list[str] = []
    while True:
        result, failed, need = _analyse(t[lo:hi], y[lo:hi], T, channel, unit, opts, source)
        if not failed:
            break
        cuttable = [f for f in failed if f["index"] is not None]
        if opts.on_nonstationary != "trim" or not cuttable or len(trims) >= opts.max_trims:
            raise _refusal(channel, failed, source, opts, trims, result)
        order = {"outlier": 0, "burst": 0, "level_shift": 1, "step": 1, "variance_change": 2}
        f = min(cuttable, key=lambda f: order.get(f["test"], 9))
        # Cut at the change and leave a guard band either side: the innovations of a
        # step stay large for a few samples while the filter catches up.
        k = lo + f["index"] + (0 if f["test"] == "outlier" else 1)
        g = _TRIM_GUARD
        new = (lo, max(lo, k - g)) if k - lo >= hi - k else (min(hi, k + g), hi)
        if new[1] - new[0] < opts.min_samples:
            raise _refusal(channel, failed, source, opts, trims, result)
        trims.append(f"trimmed to t = {t[new[0]]:.2f}..{t[new[1] - 1]:.2f} s: {f['description']}")
        lo, hi = new
    if need:
        n_req, what = max(need)
        raise LogTooShortError(channel, hi - lo, n_req, what, T)
    result["segment"] = {
        "start_index": lo,
        "stop_index": hi,
        "start_s": float(t[lo]),
        "stop_s": float(t[hi - 1]),
        "trimmed": bool(trims),
    }
    result["messages"] = trims + result["messages"]
    return _clean(result)


def _refusal(channel, failed, source, opts, trims, result) -> NonStationaryError:
    """The refusal, carrying the model-free Allan terms of the last segment analysed."""
    exc = NonStationaryError(channel, failed, source, opts.on_nonstationary, len(trims))
    exc.partial = _clean(
        {
            "allan": {k: v for k, v in result["allan"].items() if k != "model_terms"},
            "quantisation": result["quantisation"],
            "trims": trims,
            "sample_time_s": result["sample_time_s"],
            "n_samples": result["n_samples"],
            "unit": result["unit"],
        }
    )
    return exc


def model_from_result(result: dict) -> _models.NoiseModel:
    """The :class:`~carfuse.noise.models.NoiseModel` described by a channel result."""
    name = result["model"]
    r = 0.0 if name == "white" else float(result["r_white"] or 0.0)
    ar = tuple(result["ar"]) if result.get("ar") else (float(result["a"]),)
    if name == "white":
        ar = ()
    return _models.NoiseModel(
        name,
        float(result["sample_time_s"]),
        a=float(result["a"]),
        k2=float(result["k2"]),
        r=r,
        ar=ar,
    )


def whiten(values, result: dict) -> np.ndarray:
    """Standardised innovations ``n`` of a channel under its fitted model (for plots).

    Parameters
    ----------
    values : array_like, shape (N,)
        The same readings that were passed to :func:`characterise_channel`.
    result : dict
        Its result.

    Returns
    -------
    ndarray
        ``n(i)`` over the analysed segment.
    """
    y = np.asarray(values, dtype=float)
    if result["channel"] in ANGULAR_CHANNELS:
        y = np.unwrap(y)
    seg = result["segment"]
    if y.size < seg["stop_index"]:
        raise NoiseError(
            f"whiten: channel {result['channel']!r} has {y.size} values but the result "
            f"was computed on samples {seg['start_index']}..{seg['stop_index'] - 1}"
        )
    d = y[seg["start_index"] : seg["stop_index"]] - result["dc_bias"]
    if result["model"] == "composite":
        d = d[: result.get("time_domain_samples", d.size)]
        err = SensorError.from_dict(result["sensor_error"])
        return _composite_mod.innovations(err, d, float(result["sample_time_s"]))
    return _models.standardized_innovations(model_from_result(result), d)


# ------------------------------------------------------------------------ signals


def _signal_arrays(signals, name: str, source: str | None):
    sig = signals[name]
    cols = getattr(sig, "columns", None)
    if cols is None or "t" not in cols or "value" not in cols:
        where = f"{source}: " if source else ""
        raise NoiseError(
            f"{where}signal {name!r}: expected a DataFrame with columns 't' and 'value', "
            f"got {type(sig).__name__} with columns {list(cols) if cols is not None else None}"
        )
    return sig["t"].to_numpy(dtype=float), sig["value"].to_numpy(dtype=float)


def characterise_signals(
    signals: dict,
    channels=DEFAULT_CHANNELS,
    *,
    truth: dict | None = None,
    options: NoiseOptions | dict | None = None,
    units: dict | None = None,
    source: str | None = None,
) -> tuple[dict, dict]:
    """Characterise several channels of a stationary log.

    Parameters
    ----------
    signals : dict of str to DataFrame
        The in-memory log (``t`` s, ``value`` SI), docs/contracts.md.
    channels : iterable of str
        Channels to analyse (default :data:`DEFAULT_CHANNELS`).
    truth : dict, optional
        ``{channel: {"a": ..., "k2": ..., "r_white": ..., "model": ...}}`` (any subset
        of keys; ``white_var`` is accepted for ``r_white``, as in the simulator's
        ``error_truth``) for scoring simulated logs.
    options : NoiseOptions or dict, optional
    units : dict, optional
        Units overriding :data:`CHANNEL_UNITS`.
    source : str, optional
        File the log came from, for messages.

    Returns
    -------
    results : dict
        ``{channel: characterise_channel(...) result}``.
    metrics : dict
        Flat metrics of the stage, :func:`noise_metrics`.
    """
    opts = options if isinstance(options, NoiseOptions) else NoiseOptions.from_mapping(options)
    channels = list(channels)
    missing = [c for c in channels if c not in signals]
    if missing:
        where = f"{source}: " if source else ""
        raise NoiseError(f"{where}signal(s) {missing} not in the log; it has {sorted(signals)}")
    results = {}
    for ch in channels:
        t, v = _signal_arrays(signals, ch, source)
        unit = (units or {}).get(ch)
        results[ch] = characterise_channel(t, v, ch, unit=unit, options=opts, source=source)
    return results, noise_metrics(results, truth)


def noise_metrics(results: dict, truth: dict | None = None) -> dict:
    """Flat ``noise.<channel>.<name>`` metrics of channel results.

    Always: ``model``, ``a``, ``k2``, ``r_white``, ``dc_bias``, ``ljung_box_p`` (the
    smallest over the tested lags), ``normality_p``, ``whiteness_passed``,
    ``n_samples``, and where they exist ``a_se``, ``adev_n``, ``adev_b``, ``adev_k``
    (IEEE 952 ``N``, ``B``, ``K``). With ``truth[channel]``: ``a_abs_error``
    (``|a - a_true|``), ``a_error_se`` (that in standard errors), ``k2_rel_error``,
    ``k2_in_ci95``, ``r_white_rel_error``, ``model_correct``.
    """
    out: dict = {}
    for ch, r in results.items():
        key = ch.lower()
        p = f"noise.{key}."

        def put(name, value, p=p):
            if value is not None and not (isinstance(value, float) and not math.isfinite(value)):
                out[p + name] = value

        put("model", r["model"])
        put("a", r["a"])
        put("a_se", r["a_se"])
        put("k2", r["k2"])
        put("r_white", r["r_white"])
        put("dc_bias", r["dc_bias"])
        put("ljung_box_p", r["ljung_box_min_p"])
        put("normality_p", r["normality_p"])
        put("whiteness_passed", bool(r["whiteness_passed"]))
        put("n_samples", int(r["n_samples"]))
        terms = r["allan"]["ieee952"]
        put("adev_n", terms["N"])
        put("adev_b", terms["B"])
        put("adev_k", terms["K"])
        put("accepted", bool(r["accepted"]))
        put("model_family", r["model_family"])
        put("quantised", bool(r["quantisation"]["detected"]))
        put("quant_step", r["quantisation"]["step"])
        put("n_states", int(r["discrete"]["n_states"]))
        mt = r["allan"]["model_terms"]
        for k in ("N", "B", "K", "R"):
            put(f"model_{k.lower()}", mt[k])
        inside = np.asarray(r["allan"]["model_adev"]) >= np.asarray(r["allan"]["ci_lo"]) * (
            1 - 1e-9
        )
        inside &= np.asarray(r["allan"]["model_adev"]) <= np.asarray(r["allan"]["ci_hi"]) * (
            1 + 1e-9
        )
        put("allan_inside_fraction", float(np.mean(inside)))
        tr = (truth or {}).get(ch)
        if tr:
            if tr.get("a") is not None and r["a"] is not None:
                err = abs(r["a"] - float(tr["a"]))
                put("a_abs_error", err)
                if r["a_se"]:
                    put("a_error_se", err / r["a_se"])
            if tr.get("k2") is not None and float(tr["k2"]) > 0 and r["k2"] is not None:
                k2t = float(tr["k2"])
                put("k2_rel_error", abs(r["k2"] - k2t) / k2t)
                lo, hi = r["k2_ci95"]
                if lo is not None and hi is not None:
                    put("k2_in_ci95", bool(lo <= k2t <= hi))
            rt = tr.get("r_white", tr.get("white_var"))  # the simulator says white_var
            if rt is not None and float(rt) > 0:
                rt = float(rt)
                put("r_white_rel_error", abs(r["r_white"] - rt) / rt)
            if tr.get("model") is not None:
                put("model_correct", r["model"] == tr["model"])
    return out
