"""The fast filter kernels give the numbers of the kernel they replaced (issue 18).

References
----------
* ``tests/data/cdkf_reference.npz``: :func:`carfuse.fusion.cdkf.run_cdkf`'s outputs on
  main at 4c92ffa, before the kernel was rewritten for speed, with their inputs
  (``tests/data/make_cdkf_reference.py``): seven cases covering the closed form
  (continuous and AR(1) tachometer), the series (forced, and chosen per step when
  β h > 1), A frozen at the interval's start, precomputed F_k/Q_k, the χ² gate with
  re-admission, NaN gaps and per-step R₂. Tolerance 1e-12 relative (the brief of
  issue 18): for x per state, relative to its largest magnitude over the run; for P
  entrywise relative to :math:`\\sqrt{P_{ii}P_{jj}}` (the covariance's own scale); for F
  relative to 1 (its diagonal); NIS relative; counts exact. The rewrite keeps the
  order of every floating-point sum, so the differences are in practice 0 — except
  the closed form's Q, since computed by per-source Gram matrices (exact algebra,
  ~1e-16 relative rounding): the gated case with re-admission amplifies rounding of Q
  up to ~1e9-fold (random symmetric 1e-16 relative perturbations of Q, four draws, on
  the code before that change with precomputed F, Q: x_filt moved by up to 9.6e-10
  of the states' scale, P by up to 1.1e-8 of its own, the NIS by up to 9.2e-8
  relative), so that case is held to 1e-6, ~10× the largest (:data:`TOL_CASE`); its
  counts (rejected, re-admitted) stay exact.
* ``filterpy.kalman.KalmanFilter`` (Joseph form, joint update) step by step for
  :func:`carfuse.fusion.kf_kernels.run_kf_dense`: same F_k, Q_k, H, R, seeded random
  inputs; 1e-10 relative (the sequential scalar update equals the joint one for a
  diagonal R in exact arithmetic; the two differ by rounding, ~1e-15 per step).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from carfuse.fusion.cdkf import discretize_error_model_sequence, run_cdkf
from carfuse.fusion.error_model import A_PATTERN

REF = Path(__file__).parent / "data" / "cdkf_reference.npz"
CASES = {
    "continuous": {},
    "ar1": {"odometry_model": "ar1_linear"},
    "series": {"closed_form": False},
    "frozen_A": {"average": False},
    "gate_gaps_r": {"nis_gate": 0.99, "nis_readmit": 3},
    "fq": {},
    "long_h": {},
}
TOL = 1e-12
#: the gated case's tolerance: its measured sensitivity to rounding of Q (docstring)
TOL_CASE = {"gate_gaps_r": 1e-6}


@pytest.fixture(scope="module")
def ref():
    with np.load(REF) as d:
        return dict(d)


def _inputs(ref, name):
    a = {k[3:]: ref[k] for k in ref if k.startswith("in_")}
    kw = dict(CASES[name])
    if name == "gate_gaps_r":
        a["Y"], a["r_diag"] = a["Y_gate"], a["r_step"]
    if name == "long_h":
        a["t"] = a["t"] * 50.0
    if name == "fq":
        kw["fq"] = discretize_error_model_sequence(a["t"], a["a_values"], a["S"], a["qd_add"])
    return a, kw


def _keep(N):
    # the steps whose P and F the reference keeps (make_cdkf_reference.KEEP)
    return np.r_[np.arange(0, N, 25), N - 1]


def _rel_cov(P, Pref):
    d = np.sqrt(np.abs(np.einsum("...ii->...i", Pref)))
    scale = d[..., :, None] * d[..., None, :]
    return float(np.max(np.abs(P - Pref) / np.where(scale > 0, scale, 1.0)))


@pytest.mark.parametrize("name", list(CASES))
def test_run_cdkf_reproduces_the_frozen_reference(ref, name):
    a, kw = _inputs(ref, name)
    r = run_cdkf(
        a["t"], a["a_values"], A_PATTERN, a["S"], a["C"], a["r_diag"], a["Y"], a["x0"],
        a["P0"], qd_add=a["qd_add"], **kw,
    )  # fmt: skip
    keep = _keep(a["t"].size)
    tol = TOL_CASE.get(name, TOL)
    for f in ("x_filt", "x_pred"):
        want = ref[f"{name}__{f}"]
        scale = np.max(np.abs(want), axis=0)
        err = np.max(np.abs(getattr(r, f) - want) / np.where(scale > 0, scale, 1.0))
        assert err <= tol, (name, f, err)
    for f in ("P_filt", "P_pred"):
        err = _rel_cov(getattr(r, f)[keep], ref[f"{name}__{f}"])
        assert err <= tol, (name, f, err)
    assert np.max(np.abs(r.F[keep[:-1]] - ref[f"{name}__F"])) <= tol
    want = ref[f"{name}__nis"]
    np.testing.assert_array_equal(np.isnan(r.nis), np.isnan(want))
    ok = ~np.isnan(want)
    assert np.max(np.abs(r.nis[ok] - want[ok]) / np.maximum(np.abs(want[ok]), 1e-300)) <= tol
    for f in ("nis_dof", "rejected", "readmitted"):
        np.testing.assert_array_equal(getattr(r, f), ref[f"{name}__{f}"])


def test_the_reference_exercises_every_path(ref):
    # the gate case rejects and re-admits, the long-h case leaves the closed form
    assert ref["gate_gaps_r__rejected"].sum() > 0
    assert ref["gate_gaps_r__readmitted"].sum() > 0
    assert np.any(ref["gate_gaps_r__nis_dof"] == 0)
    h = np.diff(ref["in_t"]) * 50.0
    beta = -ref["in_a_values"][:, A_PATTERN.index((3, 3))]
    assert np.max(beta[1:] * h) > 1.0


def _random_model(rng, N=300, n=11, m=3):
    # a dense random model, F near the identity (the spread of its eigenvalues, ~0.05·√n,
    # held at n = 11's: else rounding grows with F's powers), Q, P0 symmetric positive
    # definite
    F = np.eye(n) + 0.05 * np.sqrt(11 / n) * rng.standard_normal((N - 1, n, n))
    G = rng.standard_normal((N - 1, n, n)) * 0.1
    Q = G @ np.swapaxes(G, 1, 2) + 1e-4 * np.eye(n)
    H = rng.standard_normal((m, n))
    r = rng.uniform(0.05, 0.5, m)
    Y = rng.standard_normal((N, m))
    x0 = rng.standard_normal(n)
    L = rng.standard_normal((n, n))
    return F, Q, H, r, Y, x0, L @ L.T + np.eye(n)


@pytest.mark.parametrize(("n", "m"), [(11, 3), (4, 2), pytest.param(17, 1, marks=pytest.mark.slow)])
def test_dense_kernel_matches_filterpy_step_by_step(n, m):
    # n = 11: the paper's model, rows padded to 12; n = 4: no padding; n = 17: five
    # vectors of 4 per row, 3 padding entries (the padded entries must stay out of it;
    # slow: ~5 s of compilation on a cold numba cache, each n/4 its own kernel)
    from filterpy.kalman import KalmanFilter

    from carfuse.fusion.kf_kernels import run_kf_dense

    F, Q, H, r, Y, x0, P0 = _random_model(np.random.default_rng(18), n=n, m=m)
    xf, Pf = run_kf_dense(F, Q, H, np.diag(r), Y, x0, P0, store_cov=True)
    kf = KalmanFilter(dim_x=n, dim_z=m)
    kf.x, kf.P, R = x0.reshape(n, 1).copy(), P0.copy(), np.diag(r)
    xs, Ps = [], []
    for k in range(Y.shape[0]):
        if k > 0:
            kf.predict(F=F[k - 1], Q=Q[k - 1])
        kf.update(Y[k][:, None], R=R, H=H)
        xs.append(kf.x.ravel().copy())
        Ps.append(kf.P.copy())
    xs, Ps = np.array(xs), np.array(Ps)
    assert np.max(np.abs(xf - xs)) <= 1e-10 * np.max(np.abs(xs))
    assert _rel_cov(Pf, Ps) <= 1e-10
    # the last covariance alone without store_cov
    x1, P1 = run_kf_dense(F, Q, H, r, Y, x0, P0)
    np.testing.assert_array_equal(x1, xf)
    np.testing.assert_array_equal(P1[0], Pf[-1])


def test_dense_kernel_skips_nan_components_like_run_cdkf(ref):
    # on the frozen paper inputs with F_k, Q_k given, the dense kernel and run_cdkf's
    # structure-aware one are the same filter: 1e-10 relative, as against filterpy (the
    # sums run in another order, and the states are strongly correlated, e.g. δX_o and
    # δX_a with nearly equal variances: the Joseph terms cancel, rounding of 1e-16 on
    # them reaches ~1e-11 of the result; measured 9e-12)
    from carfuse.fusion.kf_kernels import run_kf_dense

    a, kw = _inputs(ref, "fq")
    Y = a["Y"].copy()
    Y[np.random.default_rng(3).random(Y.shape) < 0.2] = np.nan
    r = run_cdkf(
        a["t"], a["a_values"], A_PATTERN, a["S"], a["C"], a["r_diag"], Y, a["x0"], a["P0"],
        **kw,
    )  # fmt: skip
    xf, Pf = run_kf_dense(*kw["fq"], a["C"], a["r_diag"], Y, a["x0"], a["P0"], store_cov=True)
    scale = np.max(np.abs(r.x_filt), axis=0)
    assert np.max(np.abs(xf - r.x_filt) / scale) <= 1e-10
    assert _rel_cov(Pf, r.P_filt) <= 1e-10


def test_dense_kernel_bad_inputs_are_named():
    from carfuse.errors import CarfuseError
    from carfuse.fusion.kf_kernels import run_kf_dense

    F, Q, H, r, Y, x0, P0 = _random_model(np.random.default_rng(1), N=5)
    with pytest.raises(CarfuseError, match="'R' must be diagonal"):
        run_kf_dense(F, Q, H, np.ones((3, 3)), Y, x0, P0)
    with pytest.raises(CarfuseError, match="'F' must have shape"):
        run_kf_dense(F[:-1], Q, H, r, Y, x0, P0)
    with pytest.raises(CarfuseError, match="'Q' has non-finite"):
        run_kf_dense(F, Q * np.nan, H, r, Y, x0, P0)
    # one entry, in the last interval (F, Q are checked in the kernel's pass over them)
    for name, A, v in (("F", F, np.inf), ("Q", Q, np.nan), ("F", F, -np.inf)):
        bad = A.copy()
        bad[-1, 2, 7] = v
        args = (bad, Q) if name == "F" else (F, bad)
        with pytest.raises(CarfuseError, match=f"'{name}' has non-finite"):
            run_kf_dense(*args, H, r, Y, x0, P0)
    with pytest.raises(CarfuseError, match="'P0' has non-finite"):
        run_kf_dense(F, Q, H, r, Y, x0, P0 * np.inf)
    with pytest.raises(CarfuseError, match="at least one state"):
        run_kf_dense(F[:, :0, :0], Q[:, :0, :0], H[:, :0], r, Y, x0[:0], P0[:0, :0])
    with pytest.raises(CarfuseError, match="entries > 0"):
        run_kf_dense(F, Q, H, -r, Y, x0, P0)


def test_phi_table_cache_follows_beta_and_h(ref):
    # the closed form keeps φ_L(β_j, ·) across intervals while (β_j, h) repeat: with β
    # and h changing from one interval to the next (and repeating), the sequence must
    # equal interval-by-interval calls, each with a fresh table (reference: bit-equal)
    from carfuse.fusion.cdkf import discretize_error_model

    rng = np.random.default_rng(7)
    a = {k[3:]: ref[k] for k in ref if k.startswith("in_")}
    K = 40
    h = rng.choice([0.01, 0.02, 0.013], K)
    t = np.r_[0.0, np.cumsum(h)]
    vals = a["a_values"][: K + 1].copy()
    for z in (A_PATTERN.index((3, 3)), A_PATTERN.index((10, 10))):
        vals[:, z] = -rng.choice([0.5, 2.0, 4.6], K + 1)  # β of the tachometer, compass
    for model in ("continuous", "ar1_linear"):
        F, Q = discretize_error_model_sequence(t, vals, a["S"], odometry_model=model)
        for k in range(K):
            v = 0.5 * (vals[k] + vals[k + 1])
            Fk, Qk = discretize_error_model(v, a["S"], t[k + 1] - t[k], odometry_model=model)
            np.testing.assert_array_equal(F[k], Fk)
            np.testing.assert_array_equal(Q[k], Qk)


def test_f_pattern_holds_every_non_zero_of_F(ref):
    # the kernel multiplies only F's entries on _f_pattern (the closure of A's pattern):
    # every F it propagates with (closed form, series with scaling and squaring) must be
    # exactly zero elsewhere; and the pattern is not everything (it does skip work)
    from carfuse.fusion.cdkf import _f_pattern

    rows, cols = (np.array(c, dtype=np.int64) for c in zip(*A_PATTERN, strict=True))
    fi, fc = _f_pattern(rows, cols, 11)
    on = np.zeros((11, 11), dtype=bool)
    on[fi, fc] = True
    assert 11 <= on.sum() < 121 and np.all(np.diag(on))
    for name in ("continuous", "ar1", "series", "long_h"):
        a, kw = _inputs(ref, name)
        r = run_cdkf(
            a["t"], a["a_values"], A_PATTERN, a["S"], a["C"], a["r_diag"], a["Y"], a["x0"],
            a["P0"], qd_add=a["qd_add"], **kw,
        )  # fmt: skip
        assert np.all(r.F[:, ~on] == 0.0), name
        assert np.all(np.any(r.F != 0.0, axis=0)[on]), name  # and nothing more


def test_vector_row_products_are_the_scalar_loops_bit_for_bit():
    # kf_kernels._sprowmac and _rank3 (run_cdkf's predict and Joseph update) against the
    # plain loops they replaced, on seeded random rows padded to W = 12 (n = 11):
    # exact equality — the same multiplies and adds in the same order, no fused
    # multiply-add, so no tolerance applies. Sparse rows with an empty row included.
    import numba as nb

    from carfuse.fusion.kf_kernels import _rank3, _sprowmac

    @nb.njit
    def vec(fv, fc, frs, B, init, K, u, w, rk, P, lanes):
        n, W = B.shape[0], B.shape[1]
        out = np.zeros((n, W))
        for i in range(n):
            _sprowmac(out, i * W, fv, frs[i], frs[i + 1], fc, B, init, i * W, lanes)
        _rank3(P, K, u, w, rk, n, lanes)
        return out

    @nb.njit
    def loops(fv, fc, frs, B, init, K, u, w, rk, P, n):
        out = np.zeros((n, n))
        for i in range(n):
            for b in range(n):
                out[i, b] = init[i, b]
            for z in range(frs[i], frs[i + 1]):
                for b in range(n):
                    out[i, b] += fv[z] * B[fc[z], b]
        for a in range(n):
            for b in range(n):
                P[a, b] = P[a, b] - K[a] * u[b] - w[a] * K[b] + rk[a] * K[b]
        return out

    rng = np.random.default_rng(11)
    n, W = 11, 12
    for _ in range(20):
        mask = rng.random((n, n)) < 0.35
        mask[3] = False  # an empty row
        fi, fc = np.nonzero(mask)
        frs = np.searchsorted(fi, np.arange(n + 1)).astype(np.int64)
        fv = rng.standard_normal(fi.size) * 10.0 ** rng.integers(-8, 3, fi.size)
        B, init, P = (np.zeros((n, W)) for _ in range(3))
        B[:, :n] = rng.standard_normal((n, n))
        init[:, :n] = rng.standard_normal((n, n)) * 1e-3
        P[:, :n] = rng.standard_normal((n, n))
        K, u, w, rk = (np.zeros(W) for _ in range(4))
        for a in (K, u, w, rk):
            a[:n] = rng.standard_normal(n)
        Pv, Pl = P.copy(), P[:, :n].copy()
        ov = vec(fv, fc.astype(np.int64), frs, B, init, K, u, w, rk, Pv, (0.0,) * 3)
        ol = loops(fv, fc.astype(np.int64), frs, B, init, K, u, w, rk, Pl, n)
        assert np.array_equal(ov[:, :n], ol) and np.array_equal(Pv[:, :n], Pl)
        assert not np.any(ov[:, n:]) and not np.any(Pv[:, n:])  # the padding stays 0
