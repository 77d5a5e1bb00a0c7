r"""Continuous–discrete Kalman filter (11)–(18) and the Rauch–Tung–Striebel smoother.

Model: :math:`\dot x = A(t) x + v`, :math:`E[v v^T] = Σ_1 δ(t-s)` (11), measured at the
sample instants :math:`y_k = C x_k + e_k`, :math:`E[e e^T] = R_2` (12), R₂ diagonal.

Propagation (13)–(14) over each interval :math:`[t_k, t_{k+1}]` with A taken as the
average :math:`\bar A = (A(t_k) + A(t_{k+1}))/2` (``average=True``, the first Magnus term
for a linearly varying A; ``False`` freezes :math:`A(t_k)`):

.. math::

    F_k = e^{\bar A h},\qquad Q_k = \int_0^h e^{\bar A s} Σ_1 e^{\bar A^T s}\, ds

which is Van Loan's result, computed here by its Taylor series
:math:`Q_k = \sum_{j≥1} M_j h^j/j!`, :math:`M_1 = Σ_1`, :math:`M_{j+1} = \bar A M_j + M_j \bar A^T`
(the derivatives at 0 of the Lyapunov flow :math:`\dot P = \bar A P + P \bar A^T + Σ_1`),
with the number of terms fixed from :math:`x = \|\bar A h\|_∞` so that the remainder
is below 1e-16 (F) and 1e-12 (Q) relative, and scaling and squaring
(:math:`F(2h) = F(h)^2`, :math:`Q(2h) = Q(h) + F(h) Q(h) F(h)^T`) when
:math:`\|\bar A h\|_∞ > 1/2`. Tested against ``scipy.linalg.expm`` of Van Loan's block
matrix (agreement ~1e-15). The error of averaging A over the interval is measured
in ``tests/test_fusion_cdkf.py`` against a 64-sub-step product on the paper run.
An optional per-interval diagonal ``qd_add`` adds discrete process noise (used for the
sampling error of a specific force that jumps between samples, see
:mod:`carfuse.fusion.pipeline`).

Update (15)–(18) in Joseph form
:math:`P ← (I-KC)P(I-KC)^T + K R_2 K^T`, processed one measurement component at a time
(exact for a diagonal R₂: the sequential and the joint update give the same x and P),
skipping NaN components (gaps: predict through, no update). The normalised
innovation squared :math:`ν^T S^{-1} ν` is recorded (the sum of the sequential
:math:`ν_i^2/s_i`, equal to the joint value), with its number of degrees of freedom.
P is symmetrised after every step.

For the error models (the paper's 11 states and every model
:mod:`carfuse.fusion.error_model` assembles) the propagation has a closed form, used by
default, which takes the model's structure as data
(:mod:`carfuse.fusion.closed_form`: the sources, the paths of the integrator chains
and their edges, found once from A's pattern). For the paper's model it reads: with
:math:`φ_1(s) = \int_0^s e^{-βr}dr`, :math:`φ_2(s) = \int_0^s φ_1`, the odometry
block gives ``F[θ,ω] = A₃₄ φ₁``, ``F[X,ω] = A₁₃A₃₄ φ₂ + A₁₄ φ₁``, ``F[X,θ] = A₁₃ h``,
``F[ω,ω] = e^{-βh}`` (likewise for Y), and the accelerometer block
``F[V,a] = B φ₁``, ``F[X_a,a] = B φ₂``, ``F[X_a,V] = h`` with B the 2×3 matrix of
(28)–(29); then :math:`Q = \int_0^h F(s) Σ_1 F(s)^T ds` by 6-point Gauss–Legendre
(integrand: polynomials × exponentials; ≤ 1e-12 relative for βh ≤ 1, tested against
Van Loan). Models outside that shape (e.g. the reduced observable filter of a
continuous model, when its pattern mixes states) use the series.

Tachometer between samples (``odometry_model="ar1_linear"``). A tachometer log is the
AR(1) :math:`d_{k+1} = a d_k + w_k` (32) at its sample instants; the continuous
Gauss–Markov form (43) has the same samples but wanders between them. With the
odometry interpolating the tachometer linearly between samples
(:func:`carfuse.fusion.navigation.dead_reckon_odometry`, ``omega_interp="linear"``),
the exact discrete model of the odometry block over an interval h, A frozen at its
average (c = A₃₄, p = A₁₃, q = A₁₄, likewise u, w for Y), is
``F[ω,ω] = a``, ``F[θ,ω] = c h (1+a)/2``, ``F[X,ω] = p c h² (2+a)/6 + q h (1+a)/2``,
``F[X,θ] = p h`` and ``Q = k² g gᵀ`` with ``g = [p c h²/6 + q h/2, u c h²/6 + w h/2,
c h/2, 1]``, :math:`a = e^{-βh}`, :math:`k^2 = q_ω (1-a^2)/(2β)` (the same stationary
variance; ``k² = q_ω h`` for a random walk); the closed form's general rule for an
AR(1) source at any path length is in :mod:`carfuse.fusion.closed_form`. Q is of rank 1
on that block, so the predicted covariance can be singular in the first steps: the
smoother then uses the pseudo-inverse. Precomputed per-interval F, Q (``fq``) can
replace the discretisation (the reduced observable filter of a discrete model uses
Oᵀ F O, Oᵀ Q O).

The kernel is compiled with numba (``cache=True``; explicit loops that skip the
structural zeros of A, F and C). F's pattern is fixed once per run (the closure of A's
pattern, or the union of the given ``fq``'s non-zeros), F P Fᵀ + Q is computed on one
triangle, the sequential update works on P's upper triangle and mirrors it once per
step, the row products of both run as LLVM vector code on rows padded to
4⌈n/4⌉ (:func:`carfuse.fusion.kf_kernels._sprowmac`, ``_rank3``: each term one multiply
and one add, in the order of the scalar loops), the closed form keeps its φ_L(β_j, ·)
values per distinct (β_j, h) (:data:`carfuse.fusion.closed_form.N_SLOTS`), and the
outputs are allocated by numpy (huge pages for the stored P, F): every
floating-point sum runs in the order of the former per-step kernel, and the outputs
are bit-identical to it (``tests/test_fusion_kernel_speed.py``, a frozen reference
from main at 4c92ffa; the gated case amplifies a rounding change of 1e-16 in Q to
~1e-9 in x, so the order is kept on purpose). Measured speeds:
``benchmarks/bench_fusion.py``; :func:`carfuse.fusion.kf_kernels.run_kf_dense` is the
dense kernel on given F_k, Q_k it compares with filterpy.

A and Σ₁ of the error model have two decoupled blocks
(odometry: δX_o, δY_o, δθ_o, δω₁; accelerometer/compass: the other seven): only the
measurements couple them, so F and Q are block-diagonal and are computed block by
block (connected components of the pattern of A and Σ₁, found once per run).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numba as nb
import numpy as np
from scipy.linalg import expm

from carfuse.chi2 import chi2_ppf
from carfuse.fusion.closed_form import (
    _GL_W,
    _GL_X,
    _discretize,
    closed_form_structure,
    empty_structure,
)
from carfuse.fusion.closed_form import _work as _cf_work
from carfuse.fusion.closed_form import discretize as _cf_discretize
from carfuse.fusion.error_model import A_PATTERN, IW
from carfuse.fusion.errors import FusionInputError
from carfuse.fusion.kf_kernels import _rank3, _sprowmac
from carfuse.fusion.nees_kernel import cholesky_lower, inv_lower_fro2

__all__ = [
    "KFResult",
    "run_cdkf",
    "discretize",
    "discretize_error_model",
    "discretize_error_model_sequence",
    "discretize_van_loan",
    "rts_smooth",
]

_ODO_MODELS = ("continuous", "ar1_linear")


@nb.njit(cache=True)
def _n_terms(x, tol, growth):
    # smallest J with growth^(J-1) x^J / J! <= tol (x = ||A h||_inf <= 1/2)
    j = 1
    bound = x
    while bound > tol and j < 40:
        j += 1
        bound *= growth * x / j
    return j


@nb.njit(cache=True)
def _series_w(rows, cols, vals, S, m, h, F, Q, x, term, M, tmp):
    # allocation-free _series on the leading m×m block of the n×n work arrays
    nnz = rows.size
    jf = _n_terms(x, 1e-16, 1.0)
    jq = _n_terms(2.0 * x, 1e-12, 1.0)
    jm = max(jf, jq)
    for a in range(m):
        for b in range(m):
            term[a, b] = 0.0
            F[a, b] = 0.0
            M[a, b] = S[a, b]
            Q[a, b] = S[a, b] * h
        term[a, a] = 1.0
        F[a, a] = 1.0
    coef = h
    for j in range(1, jm + 1):
        if j <= jf:
            for a in range(m):
                for b in range(m):
                    tmp[a, b] = 0.0
            for z in range(nnz):
                r = rows[z]
                c = cols[z]
                v = vals[z] * h / j
                for b in range(m):
                    tmp[r, b] += v * term[c, b]
            for a in range(m):
                for b in range(m):
                    term[a, b] = tmp[a, b]
                    F[a, b] += tmp[a, b]
        if j < jq:
            for a in range(m):
                for b in range(m):
                    tmp[a, b] = 0.0
            for z in range(nnz):
                r = rows[z]
                c = cols[z]
                v = vals[z]
                for b in range(m):
                    tmp[r, b] += v * M[c, b]
            coef = coef * h / (j + 1)
            for a in range(m):
                for b in range(a, m):
                    mm = tmp[a, b] + tmp[b, a]
                    M[a, b] = mm
                    M[b, a] = mm
                    q = Q[a, b] + coef * mm
                    Q[a, b] = q
                    Q[b, a] = q


@nb.njit(cache=True)
def _work(n, nnz):
    # scratch arrays of _discretize_blocks (vb, rs, Sb, Fb, Qb, term, M, tmp, W1, W2)
    return (
        np.zeros(max(nnz, 1)),
        np.zeros(n),
        np.zeros((n, n)),
        np.zeros((n, n)),
        np.zeros((n, n)),
        np.zeros((n, n)),
        np.zeros((n, n)),
        np.zeros((n, n)),
        np.zeros((n, n)),
        np.zeros((n, n)),
    )


@nb.njit(cache=True)
def _discretize_blocks(perm, bstart, zorder, zstart, lrows, lcols, v, Sp, h, F, Q, work):
    # F, Q of a block-diagonal (A, S): each block on its own indices, no allocation
    n = perm.size
    vb, rs, Sb, Fb, Qb, term, M, tmp, W1, W2 = work
    for a in range(n):
        for b in range(n):
            F[a, b] = 0.0
            Q[a, b] = 0.0
    for blk in range(bstart.size - 1):
        s0 = bstart[blk]
        m = bstart[blk + 1] - s0
        z0 = zstart[blk]
        z1 = zstart[blk + 1]
        for i in range(m):
            rs[i] = 0.0
            for j in range(m):
                Sb[i, j] = Sp[s0 + i, s0 + j]
        for k in range(z0, z1):
            val = v[zorder[k]]
            vb[k - z0] = val
            rs[lrows[k]] += abs(val)
        norm = 0.0
        for i in range(m):
            if rs[i] > norm:
                norm = rs[i]
        sq = 0
        x = norm * h
        while x > 0.5:
            x *= 0.5
            sq += 1
        hh = h / (2.0**sq)
        _series_w(lrows[z0:z1], lcols[z0:z1], vb[: z1 - z0], Sb, m, hh, Fb, Qb, x, term, M, tmp)
        for _ in range(sq):
            # Q(2h) = Q(h) + F Q Fᵀ, F(2h) = F²
            for i in range(m):
                for j in range(m):
                    acc = 0.0
                    for k in range(m):
                        acc += Fb[i, k] * Qb[k, j]
                    W1[i, j] = acc
            for i in range(m):
                for j in range(m):
                    acc = 0.0
                    for k in range(m):
                        acc += W1[i, k] * Fb[j, k]
                    W2[i, j] = acc
            for i in range(m):
                for j in range(m):
                    Qb[i, j] += 0.5 * (W2[i, j] + W2[j, i])
            for i in range(m):
                for j in range(m):
                    acc = 0.0
                    for k in range(m):
                        acc += Fb[i, k] * Fb[k, j]
                    W1[i, j] = acc
            for i in range(m):
                for j in range(m):
                    Fb[i, j] = W1[i, j]
        for i in range(m):
            gi = perm[s0 + i]
            for j in range(m):
                gj = perm[s0 + j]
                F[gi, gj] = Fb[i, j]
                Q[gi, gj] = Qb[i, j]


@nb.njit(cache=True)
def _sparse_rows(H):
    # H by rows (CSR): the non-zeros of row i are hcol/hval[hstart[i]:hstart[i + 1]]
    m, n = H.shape
    hstart = np.zeros(m + 1, dtype=np.int64)
    hcol = np.zeros(m * n, dtype=np.int64)
    hval = np.zeros(m * n)
    nzh = 0
    for i in range(m):
        for c in range(n):
            if H[i, c] != 0.0:
                hcol[nzh] = c
                hval[nzh] = H[i, c]
                nzh += 1
        hstart[i + 1] = nzh
    return hstart, hcol, hval


@nb.njit(cache=True)
def _max_decay(vals, diag_z):
    # the largest decay rate β = −A[i, i] over the run: it decides whether the closed
    # form's quadrature is accurate (βh ≤ 1); diag_z: the diagonal entries of A
    bmax = 0.0
    for z in diag_z:
        for k in range(vals.shape[0]):
            if abs(vals[k, z]) > bmax:
                bmax = abs(vals[k, z])
    return bmax


@nb.njit(cache=True)
def _permuted(S, perm):
    # S[perm][:, perm]: Σ₁ in the block order of _discretize_blocks
    n = perm.size
    Sp = np.empty((n, n))
    for a in range(n):
        for b in range(n):
            Sp[a, b] = S[perm[a], perm[b]]
    return Sp


@nb.njit(cache=True, inline="always")
def _interval_fq(k, t, vals, qd_add, average, pre, em, series, v, F, Q):
    # F, Q of the interval [t_{k−1}, t_k] into F, Q (v: scratch for A on the pattern);
    # nothing with precomputed F, Q.
    # pre = (use_pre, Fpre, Qpre); em = (fast, st, bmax, sdiag, gx, gw, cfw): the
    # closed form of the model's structure st (carfuse.fusion.closed_form); series =
    # (blocks, Sp, work): the blocked series.
    use_pre = pre[0]
    fast, st, bmax, sdiag, gx, gw, cfw = em
    blocks, Sp, work = series
    n = F.shape[0]
    h = t[k] - t[k - 1]
    if average:
        for z in range(v.size):
            v[z] = 0.5 * (vals[k - 1, z] + vals[k, z])
    else:
        for z in range(v.size):
            v[z] = vals[k - 1, z]
    if use_pre:
        return  # _predict reads Fpre[k − 1], Qpre[k − 1] in place
    if fast and bmax * h <= 1.0:
        _discretize(st, v, sdiag, h, F, Q, gx, gw, cfw)
    else:
        perm, bstart, zorder, zstart, lrows, lcols = blocks
        _discretize_blocks(perm, bstart, zorder, zstart, lrows, lcols, v, Sp, h, F, Q, work)
    for a in range(n):
        Q[a, a] += qd_add[k - 1, a]


@nb.njit(cache=True, inline="always")
def _predict(F3, Q3, kk, x, P, fi, fc, frs, fv, xn, FP, Pn, Qt, Z, lanes):
    # x ← F x (13), P ← F P Fᵀ + Q (14), F = F3[kk], Q = Q3[kk] (the precomputed
    # sequence, or the interval's own in a (1, n, n) array: no copy, no view), on F's
    # structural non-zeros (fi, fc: fixed for the run, row-major, row i's at
    # frs[i]:frs[i+1]; see _f_pattern), P mirrored from its lower triangle. P, FP, Pn,
    # Qt: rows padded to W = 4·len(lanes) (zeros past n), the row products by the
    # vector intrinsic _sprowmac (each sum over the non-zeros alone, in their order, one
    # multiply and one add per term: the numbers of the former scalar loops, whose
    # structural zeros added ±0 to nothing)
    n = x.size
    W = P.shape[1]
    nf = fi.size
    for z in range(nf):
        fv[z] = F3[kk, fi[z], fc[z]]
    for i in range(n):
        xn[i] = 0.0
    for z in range(nf):
        xn[fi[z]] += fv[z] * x[fc[z]]
    for i in range(n):
        x[i] = xn[i]
    for i in range(n):  # FP = F P, row by row
        _sprowmac(FP, i * W, fv, frs[i], frs[i + 1], fc, P, Z, 0, lanes)
    # Pn[j, i] (i ≤ j, lower triangle: contiguous rows) = Q[i, j] + Σ_c FP[i, c] F[j, c]
    # over row j's non-zeros, with FP transposed into P (free until the end) and Q's
    # upper triangle as Qt's rows (the entries i > j are computed and not used)
    for i in range(n):
        for b in range(n):
            P[b, i] = FP[i, b]
    for j in range(n):
        for i in range(n):
            Qt[j, i] = Q3[kk, i, j]
    for j in range(n):
        _sprowmac(Pn, j * W, fv, frs[j], frs[j + 1], fc, P, Qt, j * W, lanes)
    for j in range(n):
        for i in range(j + 1):
            P[j, i] = Pn[j, i]
            P[i, j] = Pn[j, i]


@nb.njit(cache=True, inline="always")
def _innovation(x, P, hstart, hcol, hval, i, yi, ri, ph):
    # ph = P hᵀ, s = h P hᵀ + r (15) and ν = y − h x (16) of row i, on the non-zeros of h;
    # P read on its upper triangle only (the update keeps only that one current)
    h0 = hstart[i]
    h1 = hstart[i + 1]
    for a in range(x.size):
        acc = 0.0
        for z in range(h0, h1):
            c = hcol[z]
            acc += (P[a, c] if a <= c else P[c, a]) * hval[z]
        ph[a] = acc
    s = ri
    inn = yi
    for z in range(h0, h1):
        s += hval[z] * ph[hcol[z]]
        inn -= hval[z] * x[hcol[z]]  # (16)
    return s, inn


@nb.njit(cache=True, inline="always")
def _gate(i, inn, s, ri, gate, readmit, streak, accp, accn, P, ph):
    # χ² gate of row i: returns (status, s), status 0 (used), 1 (rejected: an outlier is
    # counted, not used) or 2 (re-admitted after `readmit` rejections in a row: P is
    # inflated along this row, P += λ (P hᵀ)(h P) / (h P hᵀ), so that ν²/s = gate; P hᵀ
    # and h P hᵀ then scale by (1 + λ)). P: upper triangle.
    if not inn * inn > gate * s:
        return 0, s
    n = P.shape[0]  # ph may be padded
    hp0 = s - ri
    other = 0  # other components accepted now or at the previous step
    for j in range(streak.size):
        if j != i:
            other += accn[j] + accp[j]
    if other == 0:
        streak[i] += 1  # uncontradicted rejection: towards re-admission
    if readmit == 0 or streak[i] < readmit or hp0 <= 0.0:
        return 1, s
    lam = (inn * inn / gate - ri) / hp0 - 1.0
    for a in range(n):
        for b in range(a, n):
            P[a, b] += lam * ph[a] * ph[b] / hp0
    for a in range(n):
        ph[a] *= 1.0 + lam
    return 2, ri + hp0 * (1.0 + lam)


@nb.njit(cache=True, inline="always")
def _joseph_update(x, P, ph, inn, s, ri, K, wh, rk, lanes):
    # K = P hᵀ/s, x ← x + K ν (17); Joseph form of (18): W = (I − K h) P,
    # P ← W (I − K h)ᵀ + r K Kᵀ, with W hᵀ = ph − K (h ph) = ph − K (s − r) (exact
    # algebra, no product needed): three rank-1 terms,
    # P[a, b] ← ((P[a, b] − K_a ph_b) − w_a K_b) + (r K_a) K_b, by rows of W entries
    # (_rank3; ph, K, rk padded with zeros). Only P's upper triangle is current (the
    # caller mirrors it once per step): the lower one is computed, not used
    n = x.size
    for a in range(n):
        K[a] = ph[a] / s
        x[a] += K[a] * inn  # (17)
    hp = s - ri
    for a in range(n):
        wh[a] = ph[a] - K[a] * hp
        rk[a] = ri * K[a]
    _rank3(P, K, ph, wh, rk, n, lanes)


@nb.njit(cache=True, inline="always")
def _update(
    k, x, P, Y, rdiag, hstart, hcol, hval, gate, readmit, istate, ph, K, wh, rk, lanes, rej, readm
):
    # the sequential update (15)–(18) of step k over the components of Y[k] (NaN:
    # skipped); H by rows (hstart, hcol, hval); istate = (streak, accp, accn) of the
    # gate, rows of one (3, m) int array; scratch ph, K, wh, rk (padded as P's rows,
    # lanes: see _joseph_update). P is worked on its upper
    # triangle and mirrored at the end. Returns the NIS and its degrees of freedom.
    # (Arrays passed one by one, not in tuples: each tuple of arrays cost ~100 ns.)
    streak = istate[0]
    accp = istate[1]
    accn = istate[2]
    m = Y.shape[1]
    nis_k = 0.0
    d = 0
    for i in range(m):
        accp[i] = accn[i]
        accn[i] = 0
    for i in range(m):
        yi = Y[k, i]
        if np.isnan(yi):
            continue
        ri = rdiag[k, i]
        s, inn = _innovation(x, P, hstart, hcol, hval, i, yi, ri, ph)
        status, s = _gate(i, inn, s, ri, gate, readmit, streak, accp, accn, P, ph)
        if status == 1:
            rej[k] += 1
            continue
        if status == 2:
            readm[k] += 1
        streak[i] = 0
        accn[i] = 1
        _joseph_update(x, P, ph, inn, s, ri, K, wh, rk, lanes)
        nis_k += inn * inn / s
        d += 1
    if d > 0:
        n = x.size
        for a in range(n):
            for b in range(a + 1, n):
                P[b, a] = P[a, b]
    return nis_k, d


@nb.njit(cache=True, inline="always")
def _store_vec(out, k, x):
    # out[k] = x (explicit loop: numba's slice assignment is the slower generic path)
    for a in range(x.size):
        out[k, a] = x[a]


@nb.njit(cache=True, inline="always")
def _store_mat(out, k, P):
    # out[k] = P[:n, :n] (explicit loop, as _store_vec; P may be padded)
    for a in range(out.shape[1]):
        for b in range(out.shape[2]):
            out[k, a, b] = P[a, b]


def _outputs(N: int, n: int, store_cov: bool, store_F: bool, store_Q: bool = False) -> tuple:
    """The kernel's outputs xf, xp, Pf, Pp, Fs, nis, dof, rej, readm, Qs (one P, one F when
    they are not stored; Qs of shape (N−1, n, n) when stored, else (0, n, n): the
    kernel stores Q_k when it has room), allocated here by numpy, not in the kernel: numpy asks the
    kernel for transparent huge pages on large arrays (``madvise``), so the first
    writes of a stored run (3 kB per step of the 11-state model, ~105 MB for 0.1 h of
    100 Hz log) fault 2 MB pages instead of 4 kB ones; measured here, filling 105 MB
    took ~16 ms so against ~70 ms from numba's allocator, ~1.5 µs per filter step.
    Arrays the kernel writes in full are not zeroed first (xf, xp, Pf and dof at
    every step; Pp, Fs when stored); the placeholders stay zeros."""
    nc = N if store_cov else 1
    nF = (N - 1 if N > 1 else 1) if store_F else 1
    Pp = np.empty((nc, n, n)) if store_cov else np.zeros((nc, n, n))
    Fs = np.empty((nF, n, n)) if store_F and N > 1 else np.zeros((nF, n, n))
    return (
        np.empty((N, n)),
        np.empty((N, n)),
        np.empty((nc, n, n)),
        Pp,
        Fs,
        np.full(N, np.nan),
        np.empty(N, dtype=np.int64),
        np.zeros(N, dtype=np.int64),
        np.zeros(N, dtype=np.int64),
        np.empty((N - 1 if store_Q else 0, n, n)),
    )


def _reused_outputs(out, N: int, n: int, store_cov: bool, store_F: bool, store_Q: bool):
    """The arrays of an earlier result ``out`` (:class:`KFResult`) as the kernel's outputs
    when they have exactly the shapes :func:`_outputs` would allocate (else None): the
    ones the kernel does not write in full reset (NIS NaN, counts zero; the placeholders
    of unstored P or F were never written), the rest overwritten by the run."""
    Q = out.Q if out.Q is not None else np.empty((0, n, n))
    arrs = (out.x_filt, out.x_pred, out.P_filt, out.P_pred, out.F, out.nis, out.nis_dof,
            out.rejected, out.readmitted, Q)  # fmt: skip
    nc = N if store_cov else 1
    nF = (N - 1 if N > 1 else 1) if store_F else 1
    shapes = ((N, n), (N, n), (nc, n, n), (nc, n, n), (nF, n, n), (N,), (N,), (N,), (N,),
              (N - 1 if store_Q else 0, n, n))  # fmt: skip
    for i, (a, shp) in enumerate(zip(arrs, shapes, strict=True)):
        dtype = np.int64 if i in (6, 7, 8) else np.float64
        if a is None or a.shape != shp or a.dtype != dtype:
            return None
        if not (a.flags.c_contiguous and a.flags.writeable):
            return None
    if not (store_F and N > 1) and np.any(out.F):
        return None  # a placeholder F is zeros
    if not store_cov and np.any(out.P_pred):
        return None
    out.nis.fill(np.nan)
    out.rejected.fill(0)
    out.readmitted.fill(0)
    return arrs


@nb.njit(cache=True)
def _cdkf_kernel(t, rows, cols, vals, S, qd_add, H, rdiag, Y, x0, P0, store_cov, store_F,
                 average, blocks, fast, st, use_pre, Fpre, Qpre, gate, readmit, fi, fc,
                 outs, lanes):  # fmt: skip
    # outs: the arrays of _outputs, filled here; lanes: ⌈n/4⌉ floats (their number
    # carries the padded row width W = 4·len(lanes) into the compiled code)
    N = t.size
    n = x0.size
    m = H.shape[0]
    nnz = rows.size
    xf, xp, Pf, Pp, Fs, nis, dof, rej, readm, Qs = outs
    store_Q = Qs.shape[0] > 0
    # per row: consecutive rejections, accepted at the previous step, at this step
    istate = np.zeros((3, m), dtype=np.int64)
    x = x0.copy()
    W = 4 * len(lanes)  # P and the row work arrays padded to W ≥ n (zeros past n)
    P = np.zeros((n, W))
    for a in range(n):
        for b in range(n):
            P[a, b] = P0[a, b]
    F3 = np.zeros((1, n, n))  # the interval's F, Q (when not precomputed)
    Q3 = np.zeros((1, n, n))
    F = F3[0]
    Q = Q3[0]
    v = np.zeros(nnz)
    fv = np.zeros(fi.size)
    frs = np.zeros(n + 1, dtype=np.int64)  # F's pattern by rows (fi row-major)
    for z in range(fi.size):
        frs[fi[z] + 1] += 1
    for i in range(n):
        frs[i + 1] += frs[i]
    xn = np.zeros(n)
    FP, Pn, Qt = np.zeros((n, W)), np.zeros((n, W)), np.zeros((n, W))
    Z = np.zeros(W)
    ph, K, wh, rk = np.zeros(W), np.zeros(W), np.zeros(W), np.zeros(W)
    hstart, hcol, hval = _sparse_rows(H)
    sdiag = np.zeros(n)
    for a in range(n):
        sdiag[a] = S[a, a]
    bmax = _max_decay(vals, st.diag_cont) if fast else 0.0
    em = (fast, st, bmax, sdiag, _GL_X, _GL_W, _cf_work(n, st.ti.size))
    series = (blocks, _permuted(S, blocks[0]), _work(n, nnz))
    pre = (use_pre, Fpre, Qpre)
    for k in range(N):
        if k > 0:
            _interval_fq(k, t, vals, qd_add, average, pre, em, series, v, F, Q)
            Fk, Qk, kk = (Fpre, Qpre, k - 1) if use_pre else (F3, Q3, 0)
            if store_F:
                _store_mat(Fs, k - 1, Fk[kk])
            if store_Q:
                _store_mat(Qs, k - 1, Qk[kk])
            _predict(Fk, Qk, kk, x, P, fi, fc, frs, fv, xn, FP, Pn, Qt, Z, lanes)
        ci = k if store_cov else 0
        _store_vec(xp, k, x)
        if store_cov:
            _store_mat(Pp, ci, P)
        nis_k, d = _update(k, x, P, Y, rdiag, hstart, hcol, hval, gate, readmit, istate,
                           ph, K, wh, rk, lanes, rej, readm)  # fmt: skip
        if d > 0:
            nis[k] = nis_k
        dof[k] = d
        _store_vec(xf, k, x)
        if store_cov:
            _store_mat(Pf, ci, P)
    if not store_cov:
        _store_mat(Pf, 0, P)


@dataclass
class KFResult:
    """Output of :func:`run_cdkf`.

    Attributes
    ----------
    t : ndarray, shape (N,)
    x_filt, x_pred : ndarray, shape (N, n)
        A-posteriori and a-priori state estimates.
    P_filt, P_pred : ndarray, shape (N, n, n) (or (1, n, n): the last one, when
        covariances were not stored)
    F : ndarray, shape (N−1, n, n) (or (1, n, n) when not stored)
        Transition matrices F_k from t_k to t_{k+1}.
    nis : ndarray, shape (N,)
        Normalised innovation squared (NaN where no measurement).
    nis_dof : ndarray of int, shape (N,)
        Number of measurement components used at each step.
    rejected : ndarray of int, shape (N,)
        Number of measurement components the χ² gate rejected at each step.
    readmitted : ndarray of int, shape (N,)
        Number of components re-admitted at each step (``nis_readmit``).
    Q : ndarray, shape (N−1, n, n), or None
        Process noise Q_k of each interval as propagated (``qd_add`` included), when
        ``store_Q``.
    """

    t: np.ndarray
    x_filt: np.ndarray
    x_pred: np.ndarray
    P_filt: np.ndarray
    P_pred: np.ndarray
    F: np.ndarray
    nis: np.ndarray
    nis_dof: np.ndarray
    rejected: np.ndarray | None = None
    readmitted: np.ndarray | None = None
    Q: np.ndarray | None = None


def _blocks(rows, cols, S, n):
    """Connected components of the graph of A's pattern and S (they never mix: F, Q are
    block-diagonal), as index arrays for :func:`_discretize_blocks`."""
    parent = list(range(n))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    edges = list(zip(rows.tolist(), cols.tolist(), strict=True))
    edges += [(int(i), int(j)) for i, j in zip(*np.nonzero(S), strict=True)]
    for i, j in edges:
        ri, rj = find(i), find(j)
        if ri != rj:
            parent[ri] = rj
    comp = np.array([find(i) for i in range(n)])
    labels = {c: k for k, c in enumerate(dict.fromkeys(comp.tolist()))}
    lab = np.array([labels[c] for c in comp])
    perm = np.argsort(lab, kind="stable").astype(np.int64)
    local = np.empty(n, dtype=np.int64)
    local[perm] = np.arange(n) - np.searchsorted(lab[perm], lab[perm])
    nb_ = len(labels)
    bstart = np.searchsorted(lab[perm], np.arange(nb_ + 1)).astype(np.int64)
    zlab = lab[rows] if rows.size else np.zeros(0, dtype=np.int64)
    zorder = np.argsort(zlab, kind="stable").astype(np.int64)
    zstart = np.searchsorted(zlab[zorder], np.arange(nb_ + 1)).astype(np.int64)
    lrows = local[rows[zorder]].astype(np.int64)
    lcols = local[cols[zorder]].astype(np.int64)
    return perm, bstart, zorder, zstart, lrows, lcols


def _f_pattern(rows, cols, n: int, Fpre=None) -> tuple[np.ndarray, np.ndarray]:
    """F's structural non-zeros (row, col), row-major, int64: every F_k of the run is zero
    elsewhere, exactly.

    Without ``Fpre``: the reflexive–transitive closure of A's pattern (the non-zeros of
    any :math:`e^{Ah}`, by the series, its squaring or the closed form: an entry (i, j)
    is zero unless a path leads from j to i). With ``Fpre`` (shape (K, n, n)): the
    union of the non-zeros of its matrices.
    """
    if Fpre is not None:
        nz = np.any(Fpre != 0.0, axis=0)
    else:
        adj = np.zeros((n, n), dtype=bool)
        adj[rows, cols] = True
        nz = np.eye(n, dtype=bool)
        while True:
            nxt = nz | ((adj.astype(np.int64) @ nz.astype(np.int64)) > 0)
            if np.array_equal(nxt, nz):
                break
            nz = nxt
    fi, fc = np.nonzero(nz)
    return fi.astype(np.int64), fc.astype(np.int64)


def _f64(a, shape, name):
    a = np.ascontiguousarray(np.asarray(a, dtype=np.float64))
    if shape is not None and a.shape != shape:
        raise FusionInputError(f"run_cdkf: '{name}' must have shape {shape}, got {a.shape}")
    return a


@nb.njit(cache=True)
def _not_finite(a):
    # whether a (any shape, C-contiguous) has a non-finite entry
    for v in a.ravel():
        if not math.isfinite(v):
            return True
    return False


@nb.njit(cache=True)
def _value_fault(t, Y, r, rd, vals, S, P0, H, x0, qd):
    # the value checks of _checked_arrays in one compiled pass (~100 numpy calls, ~60 µs
    # a run_cdkf call, were ~5 % of a Monte-Carlo run): rd ← r broadcast to Y's shape,
    # 1 where Y is NaN; returns 0 (all good), 1 (t not finite or not strictly
    # increasing), 2 (rd not finite or ≤ 0), 3 + i (the i-th of vals, S, P0, H, x0, qd
    # has a non-finite entry), the first fault in that order
    for k in range(t.size):
        if not math.isfinite(t[k]) or (k > 0 and not t[k] - t[k - 1] > 0.0):
            return 1
    N, m = Y.shape
    rf = r.ravel()
    per_step = r.ndim == 2
    bad = False
    for k in range(N):
        for i in range(m):
            ri = rf[k * m + i] if per_step else rf[i]
            v = 1.0 if np.isnan(Y[k, i]) else ri
            rd[k, i] = v
            bad |= not (math.isfinite(v) and v > 0.0)
    if bad:
        return 2
    for i, arr in enumerate((vals, S, P0, H)):
        if _not_finite(arr):
            return 3 + i
    if _not_finite(x0):
        return 7
    if _not_finite(qd):
        return 8
    return 0


def _checked_arrays(t, a_values, pattern, S, H, r_diag, Y, x0, P0, qd_add) -> tuple:
    """:func:`run_cdkf`'s arrays as contiguous float64 (int64 pattern), shapes checked.

    The shapes are checked here, the values in one compiled pass
    (:func:`_value_fault`).

    Returns
    -------
    tuple
        ``t, rows, cols, vals, S, H, r_diag, Y, x0, P0, qd``: ``r_diag`` broadcast to
        (N, m) with 1 where ``Y`` is NaN; ``qd`` of shape (max(N−1, 1), n), zeros when
        ``qd_add`` is None.

    Raises
    ------
    FusionInputError
        A shape, a non-finite entry, ``t`` not strictly increasing, a pattern index
        outside [0, n), or an ``r_diag`` entry ≤ 0.
    """
    t = _f64(t, None, "t").reshape(-1)
    N = t.size
    if N < 1:
        raise FusionInputError("run_cdkf: 't' must be finite and strictly increasing")
    rows = np.array([p[0] for p in pattern], dtype=np.int64)
    cols = np.array([p[1] for p in pattern], dtype=np.int64)
    x0 = _f64(x0, None, "x0").reshape(-1)
    n = x0.size
    if rows.size and (rows.max() >= n or cols.max() >= n or rows.min() < 0 or cols.min() < 0):
        raise FusionInputError(f"run_cdkf: pattern indices must lie in [0, {n})")
    vals = _f64(a_values, (N, rows.size), "a_values")
    S = _f64(S, (n, n), "S")
    P0 = _f64(P0, (n, n), "P0")
    H = _f64(H, None, "H")
    if H.ndim != 2 or H.shape[1] != n:
        raise FusionInputError(f"run_cdkf: 'H' must have shape (m, {n}), got {H.shape}")
    m = H.shape[0]
    Y = _f64(Y, (N, m), "Y")
    r_diag = _f64(r_diag, None, "r_diag")
    if r_diag.shape not in ((m,), (N, m)):
        raise FusionInputError(f"run_cdkf: 'r_diag' must have shape {(m,)} or {(N, m)}")
    qd = np.zeros((max(N - 1, 1), n)) if qd_add is None else _f64(qd_add, (N - 1, n), "qd_add")
    rd = np.empty((N, m))
    fault = _value_fault(t, Y, r_diag, rd, vals, S, P0, H, x0, qd)
    if fault == 1:
        raise FusionInputError("run_cdkf: 't' must be finite and strictly increasing")
    if fault == 2:
        raise FusionInputError("run_cdkf: 'r_diag' must be finite and > 0")
    if fault >= 3:
        name = ("a_values", "S", "P0", "H", "x0", "qd_add")[fault - 3]
        raise FusionInputError(f"run_cdkf: '{name}' has non-finite entries")
    return t, rows, cols, vals, S, H, rd, Y, x0, P0, qd


def _checked_ar1(where: str, odometry_model: str) -> bool:
    """Whether ``odometry_model`` is ``"ar1_linear"``; a clear error for another name."""
    if odometry_model not in _ODO_MODELS:
        raise FusionInputError(
            f"{where}: odometry_model must be one of {_ODO_MODELS}, got {odometry_model!r}"
        )
    return odometry_model == "ar1_linear"


def _odometry_structure(pattern, S, ar1: bool):
    """The closed form's structure of (``pattern``, ``S``), the tachometer error δω₁ an
    AR(1) between samples when ``ar1``, or None (not in the closed form's shape).

    It depends on the pattern, S's non-zero pattern and ``ar1`` only: kept for the last
    few (every run of a Monte-Carlo shard asks for the same; the kernels only read it).
    """
    if S.shape[0] <= IW:
        return None
    key = (tuple((int(i), int(j)) for i, j in pattern), S.shape, (S != 0.0).tobytes(), ar1)
    if key not in _CF_STRUCTURES:
        if len(_CF_STRUCTURES) >= 8:
            _CF_STRUCTURES.pop(next(iter(_CF_STRUCTURES)))
        _CF_STRUCTURES[key] = closed_form_structure(pattern, S, (IW,) if ar1 else ())
    return _CF_STRUCTURES[key]


_CF_STRUCTURES: dict = {}


def _structure(pattern, S, closed_form: bool, odometry_model: str, has_fq: bool):
    """The structure :func:`run_cdkf` propagates with (None: the series, or ``fq``)."""
    ar1 = _checked_ar1("run_cdkf", odometry_model)
    st = None if has_fq or not closed_form else _odometry_structure(pattern, S, ar1)
    if st is None and ar1 and not has_fq:
        raise FusionInputError(
            "run_cdkf: odometry_model='ar1_linear' needs an error model in the closed "
            "form's shape (carfuse.fusion.closed_form: δω₁ a source, integrator chains, "
            "diagonal S) and closed_form=True"
        )
    return st


def _run_structure(rows, cols, S, closed_form: bool, odometry_model: str, fq):
    """What :func:`run_cdkf` derives from the model's structure alone: the blocks
    (:func:`_blocks`), the closed form's structure (:func:`_structure`, or None), F's
    pattern without ``fq`` (:func:`_f_pattern`, else None) and the structure the kernel
    takes (the closed form's, or :func:`~carfuse.fusion.closed_form.empty_structure`).

    They depend only on A's pattern, S's non-zero pattern and the options, which every
    run of a Monte-Carlo shard shares (issue 18): kept for the last few structures,
    keyed on exactly those (the arrays are only read by the kernel).
    """
    _checked_ar1("run_cdkf", odometry_model)
    key = (
        rows.tobytes(),
        cols.tobytes(),
        S.shape[0],
        (S != 0.0).tobytes(),
        closed_form,
        odometry_model,
        fq is not None,
    )
    hit = _STRUCTURES.get(key)
    if hit is None:
        n = S.shape[0]
        pattern = list(zip(rows.tolist(), cols.tolist(), strict=True))
        st = _structure(pattern, S, closed_form, odometry_model, fq is not None)
        fpat = None if fq is not None else _f_pattern(rows, cols, n)
        if len(_STRUCTURES) >= 8:
            _STRUCTURES.pop(next(iter(_STRUCTURES)))
        kst = empty_structure(n) if st is None else st  # the kernel's argument
        hit = _STRUCTURES[key] = (_blocks(rows, cols, S, n), st, fpat, kst)
    return hit


_STRUCTURES: dict = {}


def _checked_fq(fq, N: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Precomputed (F, Q) per interval as float64, shapes (N−1, n, n); zero placeholders
    of shape (1, n, n) when ``fq`` is None."""
    if fq is None:
        Fpre = Qpre = np.zeros((1, n, n))
        return Fpre, Qpre
    shp = (max(N - 1, 1), n, n) if N > 1 else None
    Fpre = _f64(fq[0], shp, "fq[0]")
    Qpre = _f64(fq[1], shp, "fq[1]")
    if not (np.all(np.isfinite(Fpre)) and np.all(np.isfinite(Qpre))):
        raise FusionInputError("run_cdkf: 'fq' has non-finite entries")
    return Fpre, Qpre


@functools.lru_cache(maxsize=16)
def _chi2_1(p: float) -> float:
    """The χ²₁ quantile of ``p`` (remembered: every run of a shard asks for the same)."""
    return chi2_ppf(p, 1)


def _gate_threshold(nis_gate: float, nis_readmit: int) -> float:
    """The χ²₁ quantile of ``nis_gate`` on ν²/s (inf for 1: no gate); both options checked."""
    if not 0.0 < nis_gate <= 1.0:
        raise FusionInputError(f"run_cdkf: nis_gate must be in (0, 1], got {nis_gate!r}")
    gate = math.inf if nis_gate == 1.0 else _chi2_1(float(nis_gate))
    if isinstance(nis_readmit, bool) or not isinstance(nis_readmit, int) or nis_readmit < 0:
        raise FusionInputError(
            f"run_cdkf: nis_readmit must be an integer >= 0, got {nis_readmit!r}"
        )
    return gate


def run_cdkf(
    t,
    a_values,
    pattern,
    S,
    H,
    r_diag,
    Y,
    x0,
    P0,
    qd_add=None,
    store_cov: bool = True,
    store_F: bool = True,
    average: bool = True,
    closed_form: bool = True,
    odometry_model: str = "continuous",
    fq: tuple[np.ndarray, np.ndarray] | None = None,
    nis_gate: float = 1.0,
    nis_readmit: int = 0,
    store_Q: bool = False,
    out: KFResult | None = None,
) -> KFResult:
    """Run the continuous–discrete Kalman filter (13)–(18).

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample instants [s], strictly increasing.
    a_values : array_like, shape (N, nnz)
        Values of A(t_k) on ``pattern``.
    pattern : sequence of (row, col), length nnz
        Positions of the (possibly) non-zero entries of A.
    S : array_like, shape (n, n)
        Continuous process-noise matrix Σ₁ (11).
    H : array_like, shape (m, n)
        Measurement matrix C (12).
    r_diag : array_like, shape (m,) or (N, m)
        Diagonal of R₂, all > 0 (per step for a sensor that reports its own
        covariance, e.g. GNSS; entries where ``Y`` is NaN are not used).
    Y : array_like, shape (N, m)
        Measurements; NaN marks a missing component.
    x0, P0 : array_like, shapes (n,), (n, n)
        Estimate and covariance at t₀ before the first update.
    qd_add : array_like, shape (N−1, n), optional
        Extra diagonal discrete process noise per interval.
    store_cov, store_F : bool
        Keep every P (needed for the smoother and NEES) and every F (smoother).
    average : bool
        Average A over each interval (True) or freeze it at the interval's start.
    closed_form : bool
        For a model in the closed form's shape (:mod:`carfuse.fusion.closed_form`:
        every error model, diagonal S) use the closed-form F and Gauss–Legendre Q (see
        the module docstring) when β·h ≤ 1 for every continuous β; otherwise, or when
        False, the series.
    odometry_model : {"continuous", "ar1_linear"}
        Model of δω₁ in the error model. ``continuous``: the Gauss–Markov
        process (43) in continuous time. ``ar1_linear``: the AR(1) d_{k+1} = a d_k + w_k
        at the sample instants (a = e^{−βh}, Var w = q(1 − a²)/(2β)), linear in between,
        which is what the navigation integrates with ``omega_interp="linear"`` (the
        module docstring); needs the closed form (δω₁ = state
        :data:`~carfuse.fusion.error_model.IW`, a source) or ``fq``.
    fq : (F, Q), optional
        Precomputed transition and process-noise matrices per interval, shapes
        (N−1, n, n); when given, A, S and ``qd_add`` are not used for the propagation.
    nis_gate : float
        Probability of the χ²₁ gate on each scalar innovation (1: no gate): a component
        with :math:`ν^2/s` above the quantile is skipped (predict only) and counted in
        ``rejected``. Missing components (NaN in ``Y``, the per-step validity mask)
        are skipped before the gate.
    nis_readmit : int
        Re-admission rule of the gate (0: none): the ``nis_readmit``-th rejection in a
        row of one component is used after all, with the filter's covariance inflated
        along that component, :math:`P ← P + λ P h^T h P/(h P h^T)` with λ such that
        :math:`ν^2/s` equals the gate (the smallest inflation that makes the sample
        acceptable); counted in ``readmitted``. A rejection counts only when no other
        component was accepted at this step (so far) or at the previous one: a sensor
        contradicted by another that agrees with the filter stays rejected (a step in
        one of two redundant sensors), while a filter whose model has drifted away
        from every sensor (all rejected) is pulled back; isolated outliers (shorter
        runs) stay rejected.
    store_Q : bool
        Keep every Q_k too (``KFResult.Q``; 1 kB per step of an 11-state model).
    out : KFResult, optional
        An earlier result whose arrays this run may overwrite (used when their shapes
        and types are those of this run's outputs, else ignored; none of them may be
        an input of this run): the returned result then shares them and ``out``'s
        contents are gone. Repeated runs on one log (the Gauss–Newton passes) then
        write into arrays already mapped and in cache instead of fresh ones (issue
        18); the numbers are the same.

    Returns
    -------
    KFResult
    """
    t, rows, cols, vals, S, H, r_diag, Y, x0, P0, qd = _checked_arrays(
        t, a_values, pattern, S, H, r_diag, Y, x0, P0, qd_add
    )
    n = x0.size
    Fpre, Qpre = _checked_fq(fq, t.size, n)
    blocks, st, fpat, kst = _run_structure(rows, cols, S, bool(closed_form), odometry_model, fq)
    gate = _gate_threshold(nis_gate, nis_readmit)
    flags = (bool(store_cov), bool(store_F), bool(store_Q))
    outs = None if out is None else _reused_outputs(out, t.size, n, *flags)
    outs = _outputs(t.size, n, *flags) if outs is None else outs
    _cdkf_kernel(
        t,
        rows,
        cols,
        vals,
        S,
        qd,
        H,
        r_diag,
        Y,
        x0,
        P0,
        store_cov,
        store_F,
        average,
        blocks,
        st is not None,
        kst,
        fq is not None,
        Fpre,
        Qpre,
        gate,
        int(nis_readmit),
        *(fpat if fq is None else _f_pattern(rows, cols, n, Fpre)),
        outs,
        (0.0,) * max(1, -(-n // 4)),  # ⌈n/4⌉ vectors of 4 per padded row
    )
    *kept, Qs = outs
    return KFResult(t, *kept, Q=Qs if store_Q else None)


def discretize(A, S, h: float) -> tuple[np.ndarray, np.ndarray]:
    """``F = e^{A h}`` and ``Q = ∫₀ʰ e^{As} S e^{Aᵀs} ds`` by the filter's own series (numba).

    Parameters
    ----------
    A, S : array_like, shape (n, n)
    h : float
        Interval [s].
    """
    A = np.asarray(A, dtype=np.float64)
    S = np.ascontiguousarray(np.asarray(S, dtype=np.float64))
    rows, cols = (np.asarray(i, dtype=np.int64) for i in np.nonzero(A))
    n = A.shape[0]
    F = np.zeros((n, n))
    Q = np.zeros((n, n))
    perm, *rest = _blocks(rows, cols, S, n)
    Sp = np.ascontiguousarray(S[np.ix_(perm, perm)])
    _discretize_blocks(perm, *rest, A[rows, cols].copy(), Sp, float(h), F, Q, _work(n, rows.size))
    return F, Q


def _model_structure(where: str, pattern, S: np.ndarray, nnz: int, odometry_model: str):
    """The closed-form structure of an error model, or a clear error."""
    if S.ndim != 2 or S.shape[0] != S.shape[1] or nnz != len(pattern):
        raise FusionInputError(
            f"{where}: needs S (n, n) and a_values with one column per entry of the "
            f"pattern ({len(pattern)}), got S {S.shape} and {nnz} columns"
        )
    st = _odometry_structure(pattern, S, _checked_ar1(where, odometry_model))
    if st is None:
        raise FusionInputError(
            f"{where}: the model is not in the closed form's shape (carfuse.fusion."
            "closed_form: sources, integrator chains, diagonal S)"
        )
    return st


def discretize_error_model(
    a_values, S, h: float, odometry_model: str = "continuous", pattern=A_PATTERN
) -> tuple[np.ndarray, np.ndarray]:
    """F, Q of an error model by the filter's closed form (numba).

    Parameters
    ----------
    a_values : array_like, shape (nnz,)
        A on ``pattern``.
    S : array_like, shape (n, n)
        Diagonal Σ₁.
    h : float
        Interval [s].
    odometry_model : {"continuous", "ar1_linear"}
        See :func:`run_cdkf`.
    pattern : sequence of (row, col)
        A's structural non-zeros (the paper's :data:`A_PATTERN` by default, or an
        assembled model's :attr:`~carfuse.fusion.error_model.ErrorStateModel.pattern`).

    Returns
    -------
    F, Q : ndarray, shape (n, n)
    """
    v = np.asarray(a_values, dtype=np.float64).reshape(-1)
    S = np.asarray(S, dtype=np.float64)
    st = _model_structure("discretize_error_model", pattern, S, v.size, odometry_model)
    return _cf_discretize(st, v, np.diag(S), float(h))


def discretize_error_model_sequence(
    t,
    a_values,
    S,
    qd_add=None,
    average: bool = True,
    odometry_model: str = "continuous",
    pattern=A_PATTERN,
) -> tuple[np.ndarray, np.ndarray]:
    """F_k, Q_k of every interval, exactly as :func:`run_cdkf` propagates the error model.

    Parameters
    ----------
    t : array_like, shape (N,)
    a_values : array_like, shape (N, nnz)
    S : array_like, shape (n, n)
        Diagonal Σ₁.
    qd_add : array_like, shape (N−1, n), optional
        Added to the diagonal of Q_k.
    average, odometry_model : see :func:`run_cdkf`.
    pattern : see :func:`discretize_error_model`.

    Returns
    -------
    F, Q : ndarray, shape (N−1, n, n)
    """
    t = np.asarray(t, float).reshape(-1)
    vals = np.asarray(a_values, float)
    if vals.ndim != 2 or vals.shape[0] != t.size:
        raise FusionInputError(
            f"discretize_error_model_sequence: a_values must have shape ({t.size}, nnz), "
            f"got {vals.shape}"
        )
    S = np.asarray(S, dtype=np.float64)
    st = _model_structure(
        "discretize_error_model_sequence", pattern, S, vals.shape[1], odometry_model
    )
    v = 0.5 * (vals[1:] + vals[:-1]) if average else vals[:-1]
    # one compiled loop over the intervals, each exactly discretize_error_model's
    F, Q = _cf_discretize(st, v.reshape(-1, vals.shape[1]), np.diag(S), np.diff(t))
    if qd_add is not None:
        idx = np.arange(S.shape[0])
        Q[:, idx, idx] += np.asarray(qd_add, float)
    return F, Q


def discretize_van_loan(A, S, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Reference discretisation by Van Loan's block matrix exponential (``scipy.linalg.expm``).

    ``expm([[-A, S], [0, Aᵀ]] h) = [[·, F⁻¹Q], [0, Fᵀ]]``.
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = S
    M[n:, n:] = A.T
    E = expm(M * h)
    F = E[n:, n:].T
    Q = F @ E[:n, n:]
    return F, 0.5 * (Q + Q.T)


def rts_smooth(res: KFResult) -> tuple[np.ndarray, np.ndarray]:
    """Rauch–Tung–Striebel smoother of a :func:`run_cdkf` run (stored P and F needed).

    ``G_k = P_{k|k} F_kᵀ P_{k+1|k}⁻¹``, ``x_{k|N} = x_{k|k} + G_k (x_{k+1|N} − x_{k+1|k})``,
    ``P_{k|N} = P_{k|k} + G_k (P_{k+1|N} − P_{k+1|k}) G_kᵀ``. The gain is solved on
    the correlation matrix C = D⁻¹ P_{k+1|k} D⁻¹ (D the standard deviations; a state
    of zero variance keeps d = 1): G_k = P_{k|k} F_kᵀ D⁻¹ C⁻¹ D⁻¹, the same matrix in
    exact arithmetic. Why: the singularity test must not depend on the states' units.
    On P itself, λ_min ≤ 1e-12 λ_max fires wherever the covariance mixes the growing
    position sums (~1e-2 m²) with the differences the position rows pin to ~1e-14 m²
    (24 of 416 steps of ``paper``, all 416 with ``accel_noise: sampled``), and the
    pseudo-inverse then drops exactly the best-known direction: on data drawn from its
    own model the smoother was pessimistic there (z² 0.74 ± 0.02;
    ``tests/test_fusion_consistency_selfsim.py``, issue 17). A C singular in its own
    right (computed eigenvalues λ_min ≤ 1e-12 λ_max: a direction fixed exactly) takes
    the pseudo-inverse; the test is made by a Cholesky certificate where it holds
    (:data:`RTS_CERT`), and a certified step solves with that factor (forward and back
    substitution), the others by LU (LAPACK).

    Returns
    -------
    x_smooth : ndarray, shape (N, n)
    P_smooth : ndarray, shape (N, n, n)
    """
    N = res.x_filt.shape[0]
    if res.P_filt.shape[0] != N or (N > 1 and res.F.shape[0] != N - 1):
        raise FusionInputError("rts_smooth: the filter run must store covariances and F")
    xs = res.x_filt.copy()
    Ps = res.P_filt.copy()
    if N < 2:
        return xs, Ps
    _rts_pass(res.F, res.P_filt, res.x_pred, res.P_pred, xs, Ps)
    return xs, Ps


#: The RTS pass solves with P_{k+1|k} where its computed eigenvalues pass
#: ``w_min > 1e-12 w_max`` (else the pseudo-inverse). A Cholesky factor L certifies that
#: test without the eigendecomposition when ``tr(P) ‖L⁻¹‖²_F ≤ RTS_CERT``: tr P ≥ λ_max
#: and ‖L⁻¹‖²_F ≥ 1/λ_min(L Lᵀ), so λ_min/λ_max ≥ 1/RTS_CERT = 1e-11 for L Lᵀ; the
#: factorisation's backward error (≲ n² ε λ_max ≈ 1.3e-14 λ_max for n = 11) and the
#: eigensolver's (same order) move that ratio by ~3e-14, far from the 1e-12 threshold,
#: so the certified steps are exactly those the eigenvalue test sends to the solve.
#: Uncertified steps take the eigenvalue test itself. (P_{k+1|k} is exactly symmetric, as
#: :func:`run_cdkf` stores it: the factorisation reads its lower triangle.)
RTS_CERT = 1e11


@nb.njit(cache=True)
def _rts_solvable(Pp, L, Li):
    """Whether ``_rts_pass`` solves with the (equilibrated) matrix ``Pp`` (its eigenvalue
    test: λ_min > 1e-12 λ_max), by the Cholesky certificate (:data:`RTS_CERT`) when it
    holds, else the eigenvalues; L, Li: (n, n) scratch."""
    return _rts_branch(Pp, L, Li) > 0


@nb.njit(cache=True)
def _rts_branch(Pp, L, Li):
    """The branch of ``_rts_pass`` for ``Pp``: 2 certified (:data:`RTS_CERT`; L holds
    the Cholesky factor of Pp, the solve uses it), 1 the eigenvalue test passes
    (λ_min > 1e-12 λ_max: LU solve), 0 the pseudo-inverse; L, Li: (n, n) scratch."""
    n = Pp.shape[0]
    tr = 0.0
    for j in range(n):
        tr += Pp[j, j]
    if cholesky_lower(Pp, L, n) and tr * inv_lower_fro2(L, Li, n) <= RTS_CERT:
        return 2
    w = np.linalg.eigvalsh(Pp)
    return 1 if w[0] > 1e-12 * w[-1] else 0


@nb.njit(cache=True)
def _chol_solve(L, B, X):
    """X = (L Lᵀ)⁻¹ B by forward then back substitution, all columns at once (row
    operations on contiguous rows); L lower triangular (n, n), B and X (n, m)."""
    n, m = B.shape
    for i in range(n):  # L Y = B
        for c in range(m):
            X[i, c] = B[i, c]
        for q in range(i):
            lq = L[i, q]
            for c in range(m):
                X[i, c] -= lq * X[q, c]
        d = L[i, i]
        for c in range(m):
            X[i, c] /= d
    for i in range(n - 1, -1, -1):  # Lᵀ X = Y
        for q in range(i + 1, n):
            lq = L[q, i]
            for c in range(m):
                X[i, c] -= lq * X[q, c]
        d = L[i, i]
        for c in range(m):
            X[i, c] /= d


@nb.njit(cache=True)
def _equilibrate(Pp, FP, C, sd):  # pragma: no cover (compiled)
    """C = D⁻¹ Pp D⁻¹ and FP ← D⁻¹ FP in place, D = diag(sd), sd the standard deviations
    of Pp (1 where a variance is not positive); all (n, n) but sd (n,). C is exactly
    symmetric when Pp is (the product sd_a·sd_b commutes)."""
    n = Pp.shape[0]
    for a in range(n):
        v = Pp[a, a]
        sd[a] = math.sqrt(v) if v > 0.0 else 1.0
    for a in range(n):
        for b in range(n):
            C[a, b] = Pp[a, b] / (sd[a] * sd[b])
            FP[a, b] = FP[a, b] / sd[a]


@nb.njit(cache=True)
def _rts_pass(F, P_filt, x_pred, P_pred, xs, Ps):
    # the backward pass of rts_smooth on xs, Ps (holding the filtered values), in place,
    # each gain made at its step (no (N, n, n) arrays of gains: 0.7 GB per hour of
    # 100 Hz log): Gᵀ = P_{k+1|k}⁻¹ F_k P_{k|k}; a singular prediction (a discrete Q of
    # low rank, e.g. the AR(1) odometry model in its first steps) takes the
    # pseudo-inverse, the smoother on P's range; a certified step (_rts_branch == 2) solves
    # with the Cholesky factor the certificate made (~1 µs against ~4 µs for numba's LU
    # solve, n = 11). The products are numba's BLAS calls
    # written into buffers (np.dot with out: the same calls, no allocation per step)
    n = xs.shape[1]
    FP = np.empty((n, n))
    Gt = np.empty((n, n))
    D = np.empty((n, n))
    GD = np.empty((n, n))
    Pk = np.empty((n, n))
    L = np.zeros((n, n))
    Li = np.zeros((n, n))
    Xc = np.empty((n, n))
    dv = np.empty(n)
    gv = np.empty(n)
    C = np.empty((n, n))
    sd = np.empty(n)
    for k in range(xs.shape[0] - 2, -1, -1):
        np.dot(F[k], P_filt[k], FP)
        _equilibrate(P_pred[k + 1], FP, C, sd)  # C = D⁻¹ P D⁻¹, FP ← D⁻¹ F P
        branch = _rts_branch(C, L, Li)
        if branch == 2:  # certified: the Cholesky factor already made
            _chol_solve(L, FP, Xc)
            X = Xc
        elif branch == 1:
            X = np.linalg.solve(C, FP)
        else:
            X = np.linalg.pinv(C, rcond=1e-12) @ FP
        for a in range(n):  # X ← D⁻¹ X = P_{k+1|k}⁻¹ F P_{k|k}
            for b in range(n):
                X[a, b] = X[a, b] / sd[a]
        G = np.ascontiguousarray(X.T)
        for a in range(n):
            dv[a] = xs[k + 1, a] - x_pred[k + 1, a]
            for b in range(n):
                D[a, b] = Ps[k + 1, a, b] - P_pred[k + 1, a, b]
                Gt[a, b] = X[a, b]
        np.dot(G, dv, gv)
        np.dot(G, D, GD)
        np.dot(GD, Gt, Pk)
        for a in range(n):
            xs[k, a] = xs[k, a] + gv[a]
            for b in range(n):
                Pk[a, b] = Ps[k, a, b] + Pk[a, b]
        for a in range(n):
            for b in range(n):
                Ps[k, a, b] = 0.5 * (Pk[a, b] + Pk[b, a])
