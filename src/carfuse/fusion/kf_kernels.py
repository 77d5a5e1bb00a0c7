r"""A dense discrete Kalman filter kernel on precomputed F_k, Q_k (issue 18).

:func:`run_kf_dense` is the filter of :func:`carfuse.fusion.cdkf.run_cdkf` with its
propagation given: the discrete model

.. math::

    x_{k+1} = F_k x_k + w_k,\quad E[w_k w_k^T] = Q_k,\qquad
    y_k = H x_k + e_k,\quad E[e_k e_k^T] = R = \mathrm{diag}(r)

(the discretisation (13)–(14) of SPEC §4, e.g. from
:func:`carfuse.fusion.cdkf.discretize_error_model_sequence`). It exists to compare a
compiled step with ``filterpy.kalman.KalmanFilter`` on the same numbers
(``benchmarks/bench_fusion.py``): nothing of the model's structure is used — every
entry of F, Q, H takes part in the products (no structural zero is skipped, unlike
``run_cdkf``), and every product is computed in full (both triangles of P, like
filterpy; P stays symmetric to rounding).

Per step k (k = 0: the update only):

* predict (13)–(14): :math:`x ← F_{k-1} x`, :math:`P ← F_{k-1} P F_{k-1}^T + Q_{k-1}`;
* update (15)–(18), one measurement component at a time (exact for a diagonal R: the
  sequential and the joint update give the same x and P), a NaN component skipped:
  :math:`p = P h_i^T`, :math:`s = h_i p + r_i`, :math:`K = p/s`,
  :math:`x ← x + K (y_i - h_i x)`, and P in Joseph form
  :math:`P ← (I - K h_i) P (I - K h_i)^T + r_i K K^T`, written as the rank-1 terms
  :math:`P - K p^T - w K^T + r_i K K^T = P - K u^T - w K^T`,
  :math:`w = (I - K h_i) P h_i^T = p - K (s - r_i)`, :math:`u = p - r_i K` (exact
  algebra of the product, for any gain K, as in ``run_cdkf``).

How it is computed: x, P and the work rows are padded to W = 4⌈n/4⌉ entries (12 for
the paper's n = 11), the padding zero throughout; the row products
:math:`C_{i,:} = C^0_{i,:} + \sum_c A_{ic} B_{c,:}` (FP = F P, P = Q + (FP) Fᵀ, F x,
P hᵀ) and the rank-2 Joseph term run as LLVM vector code over the W entries of a row
(:func:`_rowmac`, :func:`_rank2`), each sum in the order of c, each term a multiply and
an add rounded separately (no fused multiply-add, no reassociation): the same
floating-point operations in the same order as plain loops (measured bit-equal on the
paper model to the loop version it replaced); an 11×11 product took ~115 ns so
against ~515 ns as loops (numba 0.68, AMD EPYC Zen 4).

Tested against filterpy step by step (``tests/test_fusion_kernel_speed.py``).
"""

from __future__ import annotations

import numba as nb
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from carfuse.fusion.errors import FusionInputError

__all__ = ["run_kf_dense"]

# The products run on rows padded to W = 4·nv ≥ n entries (nv = ⌈n/4⌉ vectors of 4
# doubles, one AVX register each), written as LLVM vector code: numba's loop vectoriser
# leaves loops of 11 iterations scalar (the vector body needs ≥ 16–32), its SLP
# vectoriser is off by default, and an 11×11 product in plain loops took 500–760 ns
# here against ~115 ns as below. The padding entries are zero and stay zero (they only
# ever meet zeros), so every entry of the n×n products is computed exactly as written;
# ``lanes`` is a tuple of nv floats whose length carries nv into the compiled code.
_V4 = ir.VectorType(ir.DoubleType(), 4)


def _c_arrays(*tys):
    return all(
        isinstance(t, types.Array) and t.dtype == types.float64 and t.layout == "C" for t in tys
    )


def _at(context, builder, aty, aval, idx):
    # pointer to the flat element idx of a C-contiguous float64 array, and as <4 x double>*
    p = builder.gep(context.make_array(aty)(context, builder, aval).data, [idx], inbounds=True)
    return p, builder.bitcast(p, _V4.as_pointer())


def _muladd(builder, a, b, c):
    # a·b + c rounded twice, as the plain loops do: a fused multiply-add (one rounding)
    # was faster by < 10 % but moved the paper model's states 30× farther from a
    # long-double run of the same filter than filterpy's (7.6e-10 vs 2.4e-11 relative)
    return builder.fadd(builder.fmul(a, b), c)


def _splat(builder, s):
    v = builder.insert_element(ir.Constant(_V4, ir.Undefined), s, ir.Constant(ir.IntType(32), 0))
    mask = ir.Constant(ir.VectorType(ir.IntType(32), 4), [0] * 4)
    return builder.shuffle_vector(v, ir.Constant(_V4, ir.Undefined), mask)


@intrinsic
def _rowmac(typingctx, out, o, a, ao, b, init, io, n, lanes):
    """out[o : o+W] = init[io : io+W] + Σ_{c<n} a[ao+c] · b[c·W : c·W+W] (flat indices,
    W = 4·len(lanes)); the W sums accumulate in nv vector registers, c in order, each
    term one multiply and one add (:func:`_muladd`)."""
    if not (_c_arrays(out, a, b, init) and isinstance(lanes, types.UniTuple)):
        return None
    nv = lanes.count
    sig = types.void(out, o, a, ao, b, init, io, n, lanes)

    def codegen(context, builder, sig, args):
        ty = sig.args
        out_, o_, a_, ao_, b_, init_, io_, n_ = (
            context.cast(builder, v, t, types.intp) if isinstance(t, types.Integer) else v
            for v, t in zip(args[:8], ty[:8], strict=True)
        )
        acc = _acc_init(context, builder, ty[5], init_, io_, nv)
        with cgutils.for_range(builder, n_) as loop:
            c = loop.index
            s = builder.load(_at(context, builder, ty[2], a_, builder.add(ao_, c))[0])
            s = _splat(builder, s)
            row = builder.mul(c, _ip(4 * nv))
            for j in range(nv):
                bv = builder.load(
                    _at(context, builder, ty[4], b_, builder.add(row, _ip(4 * j)))[1], align=8
                )
                builder.store(_muladd(builder, s, bv, builder.load(acc[j])), acc[j])
        _acc_store(context, builder, ty[0], out_, o_, acc, nv)
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _rank2(typingctx, P, K, u, w, n, lanes):
    """P[a·W : a·W+W] ← (P[a·W : a·W+W] − K[a] u[0:W]) − w[a] K[0:W] for a < n (flat
    indices, W = 4·len(lanes)), each term one multiply and one add."""
    if not (_c_arrays(P, K, u, w) and isinstance(lanes, types.UniTuple)):
        return None
    nv = lanes.count
    sig = types.void(P, K, u, w, n, lanes)

    def codegen(context, builder, sig, args):
        ty = sig.args
        P_, K_, u_, w_ = args[:4]
        n_ = context.cast(builder, args[4], ty[4], types.intp)
        kv = _vectors(context, builder, ty[1], K_, nv)
        uv = _vectors(context, builder, ty[2], u_, nv)
        with cgutils.for_range(builder, n_) as loop:
            a = loop.index
            ka = _splat(builder, builder.fneg(builder.load(_at(context, builder, ty[1], K_, a)[0])))
            wa = _splat(builder, builder.fneg(builder.load(_at(context, builder, ty[3], w_, a)[0])))
            row = builder.mul(a, _ip(4 * nv))
            for j in range(nv):
                p = _at(context, builder, ty[0], P_, builder.add(row, _ip(4 * j)))[1]
                v = _muladd(builder, ka, uv[j], builder.load(p, align=8))
                builder.store(_muladd(builder, wa, kv[j], v), p, align=8)
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _sprowmac(typingctx, out, o, fv, z0, z1, fc, b, init, io, lanes):
    """out[o : o+W] = init[io : io+W] + Σ_{z0≤z<z1} fv[z] · b[fc[z]·W : fc[z]·W+W]
    (flat indices, W = 4·len(lanes)): :func:`_rowmac` over the structural non-zeros
    (fv, fc) of one row of a sparse matrix, z in order, each term one multiply and one
    add — the sum of the non-zeros alone, in their order (``cdkf._predict``)."""
    ok = _c_arrays(out, fv, b, init) and isinstance(lanes, types.UniTuple)
    if not (ok and isinstance(fc, types.Array) and isinstance(fc.dtype, types.Integer)):
        return None
    nv = lanes.count
    sig = types.void(out, o, fv, z0, z1, fc, b, init, io, lanes)

    def codegen(context, builder, sig, args):
        ty = sig.args
        out_, o_, fv_, z0_, z1_, fc_, b_, init_, io_ = (
            context.cast(builder, v, t, types.intp) if isinstance(t, types.Integer) else v
            for v, t in zip(args[:9], ty[:9], strict=True)
        )
        fca = context.make_array(ty[5])(context, builder, fc_)
        acc = _acc_init(context, builder, ty[7], init_, io_, nv)
        with cgutils.for_range_slice(builder, z0_, z1_, _ip(1), inc=True) as (z, _):
            s = _splat(builder, builder.load(_at(context, builder, ty[2], fv_, z)[0]))
            c = builder.load(builder.gep(fca.data, [z], inbounds=True))
            c = context.cast(builder, c, ty[5].dtype, types.intp)
            row = builder.mul(c, _ip(4 * nv))
            for j in range(nv):
                bv = builder.load(
                    _at(context, builder, ty[6], b_, builder.add(row, _ip(4 * j)))[1], align=8
                )
                builder.store(_muladd(builder, s, bv, builder.load(acc[j])), acc[j])
        _acc_store(context, builder, ty[0], out_, o_, acc, nv)
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _rank3(typingctx, P, K, u, w, rk, n, lanes):
    """P[a·W : a·W+W] ← ((P[a·W : a·W+W] − K[a] u[0:W]) − w[a] K[0:W]) + rk[a] K[0:W]
    for a < n (flat indices, W = 4·len(lanes)), each term one multiply and one add: the
    Joseph update of ``cdkf._joseph_update`` row by row, in its order."""
    if not (_c_arrays(P, K, u, w, rk) and isinstance(lanes, types.UniTuple)):
        return None
    nv = lanes.count
    sig = types.void(P, K, u, w, rk, n, lanes)

    def codegen(context, builder, sig, args):
        ty = sig.args
        P_, K_, u_, w_, rk_ = args[:5]
        n_ = context.cast(builder, args[5], ty[5], types.intp)
        kv = _vectors(context, builder, ty[1], K_, nv)
        uv = _vectors(context, builder, ty[2], u_, nv)
        with cgutils.for_range(builder, n_) as loop:
            a = loop.index
            ka = _splat(builder, builder.fneg(builder.load(_at(context, builder, ty[1], K_, a)[0])))
            wa = _splat(builder, builder.fneg(builder.load(_at(context, builder, ty[3], w_, a)[0])))
            ra = _splat(builder, builder.load(_at(context, builder, ty[4], rk_, a)[0]))
            row = builder.mul(a, _ip(4 * nv))
            for j in range(nv):
                p = _at(context, builder, ty[0], P_, builder.add(row, _ip(4 * j)))[1]
                v = _muladd(builder, ka, uv[j], builder.load(p, align=8))
                v = _muladd(builder, wa, kv[j], v)
                builder.store(_muladd(builder, ra, kv[j], v), p, align=8)
        return context.get_dummy_value()

    return sig, codegen


def _ip(k):
    return ir.Constant(ir.IntType(64), k)


def _acc_init(context, builder, ty, init, io, nv):
    """Codegen: nv stack accumulators holding the vectors init[io + 4j : io + 4j + 4]."""
    acc = []
    for j in range(nv):
        v = builder.load(_at(context, builder, ty, init, builder.add(io, _ip(4 * j)))[1], align=8)
        acc.append(cgutils.alloca_once_value(builder, v))
    return acc


def _acc_store(context, builder, ty, out, o, acc, nv):
    """Codegen: out[o + 4j : o + 4j + 4] ← the accumulators of :func:`_acc_init`."""
    for j in range(nv):
        p = _at(context, builder, ty, out, builder.add(o, _ip(4 * j)))[1]
        builder.store(builder.load(acc[j]), p, align=8)


def _vectors(context, builder, ty, arr, nv):
    """Codegen: the nv vectors arr[4j : 4j + 4], loaded."""
    return [builder.load(_at(context, builder, ty, arr, _ip(4 * j))[1], align=8) for j in range(nv)]


@nb.njit(cache=True)
def _dense_predict(F, Q, k, x, P, xn, FP, Ft, Qp, Z, lanes):
    # x ← F x (13), P ← F P Fᵀ + Q (14) with F = F[k], Q = Q[k], dense, both products
    # in full: FP = F P row by row, then P = Q + (FP) Fᵀ row by row (Fᵀ and Q copied
    # into the padded Ft, Qp first); all rows W = Ft.shape[1] wide. Returns
    # (Σ 0·F[k]_ic, Σ 0·Q[k]_ic): 0, or NaN if an entry is not finite (the input check,
    # riding on the copy that reads every entry anyway)
    n, W = F.shape[1], Ft.shape[1]
    zf = zq = 0.0
    for i in range(n):
        for c in range(n):
            f, q = F[k, i, c], Q[k, i, c]
            Ft[c, i] = f
            Qp[i, c] = q
            zf += 0.0 * f
            zq += 0.0 * q
    _rowmac(xn, 0, x, 0, Ft, Z, 0, n, lanes)
    for i in range(W):
        x[i] = xn[i]
    for i in range(n):
        _rowmac(FP, i * W, F, (k * n + i) * n, P, Z, 0, n, lanes)
    for i in range(n):
        _rowmac(P, i * W, FP, i * W, Ft, Qp, i * W, n, lanes)
    return zf, zq


@nb.njit(cache=True)
def _dense_update(H, r, yk, x, P, ph, K, wh, u, Z, lanes):
    # the sequential Joseph update (15)–(18) of one step (module docstring), dense h,
    # both triangles of P (two rank-1 terms; no mirroring)
    n = H.shape[1]
    for i in range(H.shape[0]):
        yi = yk[i]
        if np.isnan(yi):
            continue
        _rowmac(ph, 0, H, i * n, P, Z, 0, n, lanes)  # p = P hᵀ (P symmetric)
        s = r[i]
        inn = yi
        for c in range(n):
            s += H[i, c] * ph[c]
            inn -= H[i, c] * x[c]
        hp = s - r[i]
        for a in range(n):
            K[a] = ph[a] / s
            x[a] += K[a] * inn
            wh[a] = ph[a] - K[a] * hp
            u[a] = ph[a] - r[i] * K[a]
        _rank2(P, K, u, wh, n, lanes)  # P − K pᵀ + r K Kᵀ − w Kᵀ = P − K uᵀ − w Kᵀ


@nb.njit(cache=True)
def _dense_kernel(F, Q, H, r, Y, x0, P0, store_cov, lanes):
    N, n, W = Y.shape[0], x0.size, 4 * len(lanes)
    xf = np.zeros((N, n))
    Pf = np.zeros((N if store_cov else 1, n, n))
    x, P = np.zeros(W), np.zeros((n, W))  # padded: the entries ≥ n stay 0
    x[:n] = x0
    P[:, :n] = P0
    xn, ph, K, wh, u, Z = (
        np.zeros(W),
        np.zeros(W),
        np.zeros(W),
        np.zeros(W),
        np.zeros(W),
        np.zeros(W),
    )
    FP, Ft, Qp = np.zeros((n, W)), np.zeros((n, W)), np.zeros((n, W))
    zf = zq = 0.0
    for k in range(N):
        if k > 0:
            df, dq = _dense_predict(F, Q, k - 1, x, P, xn, FP, Ft, Qp, Z, lanes)
            zf += df
            zq += dq
        _dense_update(H, r, Y[k], x, P, ph, K, wh, u, Z, lanes)
        for a in range(n):
            xf[k, a] = x[a]
        if store_cov or k == N - 1:
            ci = k if store_cov else 0
            for a in range(n):
                for b in range(n):
                    Pf[ci, a, b] = P[a, b]
    return xf, Pf, zf == 0.0, zq == 0.0  # F, Q finite


def _as(a, shape, name, finite=True):
    a = np.ascontiguousarray(np.asarray(a, dtype=np.float64))
    if shape is not None and a.shape != shape:
        raise FusionInputError(f"run_kf_dense: '{name}' must have shape {shape}, got {a.shape}")
    if finite and not np.all(np.isfinite(a)):
        _nonfinite(name)
    return a


def _nonfinite(name):
    raise FusionInputError(f"run_kf_dense: '{name}' has non-finite entries")


def run_kf_dense(F, Q, H, R, Y, x0, P0, store_cov: bool = False):
    """Run the dense Kalman filter of the module docstring (numba).

    Parameters
    ----------
    F, Q : array_like, shape (N−1, n, n)
        Transition and process-noise matrices of the intervals [t_k, t_{k+1}] (Q
        symmetric).
    H : array_like, shape (m, n)
        Measurement matrix (C of (12)).
    R : array_like, shape (m,) or (m, m)
        Measurement-noise variances (the diagonal of R₂), all > 0; a matrix must be
        diagonal.
    Y : array_like, shape (N, m)
        Measurements; NaN marks a missing component (not used).
    x0, P0 : array_like, shapes (n,), (n, n)
        Estimate and (symmetric) covariance at t₀ before the first update.
    store_cov : bool
        Keep every P_{k|k} (else only the last one).

    Returns
    -------
    x_filt : ndarray, shape (N, n)
        A-posteriori estimates x_{k|k}.
    P_filt : ndarray, shape (N, n, n) or (1, n, n)
        A-posteriori covariances (every step, or the last one).

    Raises
    ------
    FusionInputError
        A shape, a non-finite entry (NaN allowed in ``Y`` only), a non-diagonal R or
        a variance ≤ 0.
    """
    x0 = _as(x0, None, "x0").reshape(-1)
    n = x0.size
    if n < 1:
        raise FusionInputError("run_kf_dense: 'x0' must have at least one state")
    H = _as(H, None, "H")
    if H.ndim != 2 or H.shape[1] != n:
        raise FusionInputError(f"run_kf_dense: 'H' must have shape (m, {n}), got {H.shape}")
    m = H.shape[0]
    Y = _as(Y, None, "Y", finite=False)
    if Y.ndim != 2 or Y.shape[1] != m or Y.shape[0] < 1:
        raise FusionInputError(f"run_kf_dense: 'Y' must have shape (N, {m}), got {Y.shape}")
    N = Y.shape[0]
    R = _as(R, None, "R")
    if R.shape == (m, m):
        if np.count_nonzero(R - np.diag(np.diag(R))):
            raise FusionInputError("run_kf_dense: 'R' must be diagonal")
        R = np.ascontiguousarray(np.diag(R))
    if R.shape != (m,) or np.any(R <= 0):
        raise FusionInputError(f"run_kf_dense: 'R' must be ({m},) or ({m}, {m}) with entries > 0")
    # F, Q: their finiteness checked in the kernel's pass over them (a separate np.isfinite
    # pass over (N−1)·n² entries cost as much as the filter)
    F = _as(F, (N - 1, n, n), "F", finite=False)
    Q = _as(Q, (N - 1, n, n), "Q", finite=False)
    lanes = (0.0,) * (-(-n // 4))  # nv = ⌈n/4⌉ vectors of 4 per padded row
    P0 = _as(P0, (n, n), "P0")
    xf, Pf, f_ok, q_ok = _dense_kernel(F, Q, H, R, Y, x0, P0, bool(store_cov), lanes)
    for name, ok in (("F", f_ok), ("Q", q_ok)):
        if not ok:
            _nonfinite(name)
    return xf, Pf
