"""The relinearisation's convergence test and its Gauss–Newton passes (issues 13, 18).

References:

* hand-built pass sequences with a known fixed point x*: a linearly converging one,
  x_p = x* + ρ^p d (the midpoint fixed point's behaviour), whose pass-to-pass change
  in each instant's own σ has the RMS ρ^{p−1} (1 − ρ) · rms(d/σ) exactly, so the first
  pass the test accepts is known in closed form; the test's statistic is compared to
  that closed form to 1e-12 (rounding of a mean of ≤ 10⁴ squares);
* length independence: a log of the same kind twice as long (kinematic runs, seeds
  1–3) needs the same number of passes (integers, exact);
* the recorded count: the metric equals the number of Gauss–Newton passes the
  iteration made (counted on ``_gauss_newton_shift``);
* the stopped point against the fixed point (the point after all passes, no
  tolerance): within the tolerance, as the test claims.
"""

from __future__ import annotations

import numpy as np
import pytest

from carfuse.fusion import estimators as E
from carfuse.fusion import synthetic
from carfuse.fusion.estimators import (
    FusionConfig,
    _model_for,
    _navigate,
    _problem_builder,
    _relinearise_converged,
    _relinearised,
    relinearise_moves,
)
from carfuse.fusion.noise_model import NoiseModel
from carfuse.fusion.synthetic import KinematicProfile, kinematic_log
from carfuse.model.vehicle import VehicleParams

T = 0.048  # the paper's sample time [s]
VP = VehicleParams()


def _cfg(**kw) -> FusionConfig:
    base = dict(tach_model="ar1_linear", initial_state="truth", observability=False,
                linearisation="midpoint", relinearise_passes=10, relinearise_tol=0.1)  # fmt: skip
    return FusionConfig(**{**base, **kw})


def _diag_cov(sd: np.ndarray) -> np.ndarray:
    """Covariances with the standard deviations ``sd`` (N, n) on the diagonal."""
    N, n = sd.shape
    P = np.zeros((N, n, n))
    P[:, np.arange(n), np.arange(n)] = sd**2
    return P


def test_moves_are_in_each_instants_own_sigma():
    """|Δ|/σ per instant; σ = 0 with no move counts 0, with a move ∞."""
    old = np.zeros((3, 2))
    new = np.array([[0.0, 0.2], [0.3, 0.0], [1e-20, 0.0]])
    sd = np.array([[0.0, 0.4], [0.6, 2.0], [0.0, 1.0]])
    r = relinearise_moves(new, old, _diag_cov(sd), [0, 1])
    np.testing.assert_array_equal(r, [[0.0, 0.5], [0.5, 0.0], [np.inf, 0.0]])


@pytest.mark.parametrize("rho", [0.5, 0.88])
def test_linear_convergence_stops_where_the_closed_form_says(rho):
    """x_p = x* + ρ^p d, σ varying over instants (a filter's σ shrinks along the log):
    the first accepted pass p is the least with ρ^{p−1}(1−ρ) rms(d/σ) ≤ tol."""
    rng = np.random.default_rng(7)
    N, n, idx = 2000, 3, [0, 2]
    sd = np.exp(rng.uniform(-3.0, 1.0, (N, n)))
    d = 40.0 * sd * rng.standard_normal((N, n))
    x_star = rng.standard_normal((N, n))
    rms = np.sqrt(np.mean((d[:, idx] / sd[:, idx]) ** 2, axis=0)).max()
    cfg = _cfg(relinearise_tol=0.1)
    got = None
    for p in range(1, 200):
        new, old = x_star + rho**p * d, x_star + rho ** (p - 1) * d
        r = relinearise_moves(new, old, _diag_cov(sd), idx)
        stat = np.sqrt(np.mean(r * r, axis=0)).max()
        np.testing.assert_allclose(stat, rho ** (p - 1) * (1 - rho) * rms, rtol=1e-12)
        if _relinearise_converged(new, old, _diag_cov(sd), idx, cfg):
            got = p
            break
    want = 1 + int(np.ceil(np.log(0.1 / ((1 - rho) * rms)) / np.log(rho)))
    assert got == want


def test_verdict_is_the_same_on_a_log_repeated_twice():
    """A log of the same kind repeated: the mean over instants is unchanged, so is the
    verdict (the former test's σ at the end and its maximum would not see this as the
    same log only by luck of the last instant)."""
    rng = np.random.default_rng(3)
    N, n, idx = 500, 2, [0, 1]
    sd = np.exp(rng.uniform(-2.0, 0.0, (N, n)))
    old = np.zeros((N, n))
    for scale, ok in ((0.09, True), (0.11, False)):
        new = scale * sd * np.sign(rng.standard_normal((N, n)))  # |Δ|/σ = scale exactly
        one = _relinearise_converged(new, old, _diag_cov(sd), idx, _cfg())
        two = _relinearise_converged(
            np.vstack([new, new]),
            np.vstack([old, old]),
            _diag_cov(np.vstack([sd, sd])),
            idx,
            _cfg(),
        )
        assert one is ok and two is ok


def _passes(duration: float, seed: int, cfg: FusionConfig) -> int:
    sig, noise = _setup(duration, seed, cfg)
    model = _model_for(sig, noise, cfg)
    pa = _problem_builder(_navigate(sig, VP, cfg, model), VP, noise, cfg, model, None)
    problem, _ = _relinearised(pa(), pa, cfg)
    return problem.relinearise_passes_used


@pytest.mark.parametrize(
    "kw", [{"relinearise_method": "gauss_newton"}, {"relinearise_at": "smoothed"}]
)
def test_same_passes_on_a_log_twice_as_long(kw):
    """Kinematic runs of 60 s and 120 s (seeds 1–3, the paper's sample time): the same
    number of passes each (measured: 2 Gauss–Newton filtered passes, 3 smoother runs)."""
    cfg = _cfg(**kw)
    for seed in (1, 2, 3):
        assert _passes(60.0, seed, cfg) == _passes(120.0, seed, cfg) < cfg.relinearise_passes


def _setup(duration: float, seed: int, cfg: FusionConfig):
    sig = kinematic_log(VP, KinematicProfile(), duration, T, synthetic.SENSORS, seed=seed)
    noise = NoiseModel.from_sim_sensors(synthetic.SENSORS, T)
    return sig, noise


def test_recorded_count_is_the_passes_made(monkeypatch):
    """``fusion.kf_full.relinearise_passes`` of :func:`run_estimators` is the number of
    Gauss–Newton passes made (each pass builds one deterministic input)."""
    calls = []
    orig = E._gauss_newton_shift
    monkeypatch.setattr(E, "_gauss_newton_shift", lambda *a: calls.append(1) or orig(*a))
    sig, noise = _setup(60.0, 1, _cfg())
    ecfg = dict(_cfg(relinearise_method="gauss_newton", estimators=("kf_full",)).to_dict())
    metrics = E.run_estimators(sig, VP, noise, ecfg)[1]
    used = metrics["fusion.kf_full.relinearise_passes"]
    assert used == len(calls) and 1 <= used < ecfg["relinearise_passes"]


def test_stopped_passes_are_within_tol_of_the_fixed_point():
    """Reference: the Gauss–Newton point after all 8 passes (no tolerance; measured on
    this log: pass 2 moves it by 2.1e-3 σ RMS, pass 3 by 2.7e-5 σ, the later ones by
    < 1e-6 σ). The point the test stopped at (pass 2) is within ``relinearise_tol`` of
    it, RMS over the instants in each instant's σ."""
    cfg = _cfg(relinearise_method="gauss_newton")
    sig, noise = _setup(60.0, 2, cfg)
    model = _model_for(sig, noise, cfg)
    pa = _problem_builder(_navigate(sig, VP, cfg, model), VP, noise, cfg, model, None)
    x_stop, used = E._gauss_newton_passes(pa, cfg, pa(), smooth=False)
    full = FusionConfig.from_dict({**cfg.to_dict(), "relinearise_tol": None,
                                   "relinearise_passes": 8})  # fmt: skip
    x_ref, n_ref = E._gauss_newton_passes(pa, full, pa(), smooth=False)
    assert n_ref == 8 and used < 8
    P = E.run_full_filter(pa(x_ref), cfg, store=True).P_filt
    r = relinearise_moves(x_stop, x_ref, P, E._lin_indices(pa()))
    assert np.all(np.sqrt(np.mean(r * r, axis=0)) <= cfg.relinearise_tol)


def test_relinearise_method_is_checked():
    """A method outside the two is refused with the field's name."""
    assert FusionConfig().relinearise_method == "fixed_point"
    assert FusionConfig(relinearise_method="gauss_newton").relinearise_method == "gauss_newton"
    with pytest.raises(E.FusionConfigError, match="relinearise_method"):
        FusionConfig(relinearise_method="newton")
