"""The closed-form discretisation from a model's structure (carfuse.fusion.closed_form).

References, each independent of the code under test:
- F, Q: scipy's ``expm`` of Van Loan's block matrix (exact to rounding);
- φ_L: its power series summed in exact rational arithmetic (``fractions``);
- the AR(1)-between-samples columns: the iterated integrals of the linear interpolant
  by ``scipy.integrate.quad``.
"""

from __future__ import annotations

import itertools
import math
from fractions import Fraction

import numpy as np
import pytest
from scipy.integrate import quad

from carfuse.fusion.cdkf import discretize_van_loan, run_cdkf
from carfuse.fusion.closed_form import (
    MAX_PATH,
    _phis,
    closed_form_structure,
    discretize,
)
from carfuse.fusion.error_model import FEATURES, GYRO_FEATURES, IW, build_model


def _dense(pattern, v, n):
    A = np.zeros((n, n))
    for z, (i, j) in enumerate(pattern):
        A[i, j] += v[z]
    return A


def _random_dag(rng, n):
    """A random model in the closed form's shape: the first third are sources (a
    Gauss–Markov diagonal or none), the rest integrators fed by earlier states."""
    ns = max(1, n // 3)
    pattern = [(j, j) for j in range(ns) if rng.random() < 0.7]
    depth = np.zeros(n, dtype=int)
    for i in range(ns, n):
        for j in rng.choice(i, size=min(i, 1 + rng.integers(2)), replace=False):
            if depth[j] < MAX_PATH - 1 or j < ns:
                pattern.append((i, int(j)))
                depth[i] = max(depth[i], depth[j] + 1)
    return pattern


def test_phi_matches_its_exact_series():
    # φ_L(β, s) = Σ_b (−β)^b s^{L+b}/(L+b)! summed exactly (Fraction, 80 terms: the
    # remainder is below 1e-40 for |βs| ≤ 4); bound 1e-14 relative (a few roundings)
    for beta, s in itertools.product((0.0, 1e-6, 0.03, 0.9, 4.0, -0.2), (0.01, 0.048, 1.0)):
        out = _phis(beta, s, MAX_PATH)
        fb, fs = Fraction(beta), Fraction(s)
        for L in range(MAX_PATH + 1):
            exact = sum((-fb) ** b * fs ** (L + b) / math.factorial(L + b) for b in range(80))
            assert abs(out[L] - float(exact)) <= 1e-14 * abs(float(exact)), (beta, s, L)


@pytest.mark.parametrize("seed", range(6))
def test_random_structures_match_van_loan(seed):
    # F exact to rounding (bound 1e-13 relative to max |F|); Q by 6-point Gauss–Legendre,
    # ≤ 1e-12 relative for βh ≤ 1 (module docstring): bound 1e-11 on each entry
    # relative to √(Q_aa Q_bb)
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 12))
    pattern = _random_dag(rng, n)
    sd = rng.random(n) * (rng.random(n) < 0.6)
    S = np.diag(sd)
    st = closed_form_structure(pattern, S)
    assert st is not None
    for h in (0.01, 0.2):
        v = rng.normal(size=len(pattern))
        for z, (i, j) in enumerate(pattern):
            if i == j:
                v[z] = -rng.uniform(0.0, 1.0 / h)  # β h ≤ 1
        F, Q = discretize(st, v, sd, h)
        Fr, Qr = discretize_van_loan(_dense(pattern, v, n), S, h)
        assert np.max(np.abs(F - Fr)) <= 1e-13 * np.max(np.abs(Fr))
        d = np.sqrt(np.outer(np.diag(Qr), np.diag(Qr))) + 1e-300
        assert np.max(np.abs(Q - Qr) / d) <= 1e-11


def _assembled_models():
    """Every model error_model assembles: all feature sets less the two it refuses
    (both gyro roles at once; a gyro scale without a gyro)."""
    for k in range(len(FEATURES) + 1):
        for feats in itertools.combinations(FEATURES, k):
            both = set(GYRO_FEATURES) <= set(feats)
            orphan = "gyro_scale" in feats and not set(GYRO_FEATURES) & set(feats)
            if not (both or orphan):
                yield build_model(feats)


def test_every_assembled_model_has_the_closed_form_and_it_is_exact():
    # every model error_model assembles (all feature sets less the refused ones) is in
    # the closed form's shape, also with δω₁ as an AR(1); F, Q against Van Loan as above
    rng = np.random.default_rng(1)
    h = 0.048
    for model in _assembled_models():
        S = np.diag(rng.random(model.n))
        st = closed_form_structure(model.pattern, S)
        assert st is not None, model.features
        assert closed_form_structure(model.pattern, S, (IW,)) is not None
        v = rng.normal(size=len(model.pattern))
        for z, (i, j) in enumerate(model.pattern):
            if i == j:
                v[z] = -rng.uniform(0.0, 1.0 / h)
        F, Q = discretize(st, v, np.diag(S), h)
        Fr, Qr = discretize_van_loan(model.dense(v[None, :])[0], S, h)
        assert np.max(np.abs(F - Fr)) <= 1e-13 * np.max(np.abs(Fr)), model.features
        d = np.sqrt(np.outer(np.diag(Qr), np.diag(Qr))) + 1e-300
        assert np.max(np.abs(Q - Qr) / d) <= 1e-11, model.features


@pytest.mark.parametrize("beta", [0.0, 2.0])
def test_ar1_source_columns_are_the_integrals_of_the_linear_interpolant(beta):
    # a chain 0 → 1 → 2 → 3 (unit edges times c) from an AR(1) source 0: the state at
    # path length L receives ∫₀ʰ (h−r)^{L−1}/(L−1)! d(r) dr of d(r) = d₀(1 − r/h) + d₁ r/h,
    # d₁ = a d₀ + w; reference scipy.integrate.quad (tolerance 1e-12 relative)
    c, h, q = 0.7, 0.1, 0.3
    pattern = [(1, 0), (2, 1), (3, 2)] + ([(0, 0)] if beta else [])
    v = np.array([c, c, c] + ([-beta] if beta else []))
    sd = np.array([q, 0.0, 0.0, 0.0])
    st = closed_form_structure(pattern, np.diag(sd), (0,))
    F, Q = discretize(st, v, sd, h)
    a = math.exp(-beta * h)
    g = np.zeros(4)
    for L in (1, 2, 3):
        ker = lambda r, L=L: (h - r) ** (L - 1) / math.factorial(L - 1)  # noqa: E731
        psi0 = quad(lambda r, k=ker: k(r) * (1 - r / h), 0, h, epsabs=0, epsrel=1e-13)[0]
        psi1 = quad(lambda r, k=ker: k(r) * r / h, 0, h, epsabs=0, epsrel=1e-13)[0]
        assert F[L, 0] == pytest.approx(c**L * (psi0 + a * psi1), rel=1e-12)
        g[L] = c**L * psi1
    g[0] = 1.0
    assert F[0, 0] == pytest.approx(a, rel=1e-15)
    k2 = q * (1 - a * a) / (2 * beta) if beta else q * h  # the stationary variance kept
    np.testing.assert_allclose(Q, k2 * np.outer(g, g), rtol=1e-12, atol=0)


def test_shapes_outside_the_closed_form_are_refused():
    eye = np.eye(3)
    assert closed_form_structure([(0, 1), (1, 0)], eye) is None  # a cycle
    assert closed_form_structure([(1, 0), (1, 1)], eye) is None  # decay on a fed state
    assert closed_form_structure([(1, 0)], np.ones((3, 3))) is None  # S not diagonal
    chain = [(i + 1, i) for i in range(MAX_PATH + 1)]
    assert closed_form_structure(chain, np.eye(MAX_PATH + 2)) is None  # too long
    assert closed_form_structure(chain[:-1], np.eye(MAX_PATH + 2)) is not None
    assert closed_form_structure([(1, 0)], eye, (1,)) is None  # AR(1) state with inputs


def test_run_cdkf_closed_form_agrees_with_its_series_on_an_assembled_model():
    # the filter on a 14-state assembled model, closed form against the Taylor series
    # (both exact to ~1e-12 per step; over 200 steps the estimates agree to 1e-9
    # relative of their scale)
    rng = np.random.default_rng(5)
    model = build_model(("wheel_scale", "steering_offset", "gyro_z"))
    N, h = 200, 0.048
    t = np.arange(N) * h
    vals = rng.normal(size=(N, len(model.pattern))) * 0.5
    for z, (i, j) in enumerate(model.pattern):
        if i == j:
            vals[:, z] = -0.3
    S = np.diag(rng.random(model.n) * 1e-3)
    C = model.measurement_matrix()
    Y = rng.normal(size=(N, C.shape[0])) * 0.01
    args = (t, vals, model.pattern, S, C, np.full(C.shape[0], 1e-4), Y)
    P0 = np.eye(model.n) * 0.01
    a = run_cdkf(*args, np.zeros(model.n), P0, closed_form=True)
    b = run_cdkf(*args, np.zeros(model.n), P0, closed_form=False)
    scale = np.max(np.abs(b.x_filt))
    assert np.max(np.abs(a.x_filt - b.x_filt)) <= 1e-9 * scale
    assert np.max(np.abs(a.P_filt - b.P_filt)) <= 1e-9 * np.max(np.abs(b.P_filt))


@pytest.mark.parametrize("ar1", [False, True])
def test_cached_tables_give_the_numbers_of_a_fresh_computation(ar1):
    # The sequence discretisation keeps the φ tables of each (β, h) in N_SLOTS slots
    # indexed by a hash of h. Reference: each interval discretised alone (a fresh
    # cache), exact equality required — a hit must reuse the very numbers. The
    # intervals revisit 100 values a few ulps apart (more than the slots: collisions
    # evict) in a random order, and β of the model's Gauss–Markov sources changes for
    # the last third (same h, other β: the key must miss).
    rng = np.random.default_rng(5)
    model = next(m for m in _assembled_models() if m.n >= 11)
    S = np.diag(rng.random(model.n))
    st = closed_form_structure(model.pattern, S, (IW,) if ar1 else ())
    hs = np.nextafter(0.01, 1.0) + np.arange(100) * 3 * np.spacing(0.01)
    h = hs[rng.integers(0, hs.size, size=600)]
    v = rng.normal(size=(h.size, len(model.pattern)))
    diag = [z for z, (i, j) in enumerate(model.pattern) if i == j]
    v[:, diag] = -0.7
    v[400:, diag] = -0.9
    F, Q = discretize(st, v, np.diag(S), h)
    for k in range(h.size):
        Fk, Qk = discretize(st, v[k], np.diag(S), h[k])
        assert np.array_equal(F[k], Fk) and np.array_equal(Q[k], Qk), k
