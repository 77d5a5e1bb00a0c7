r"""Closed-form discretisation of an error-state model given by its structure (13)–(14).

The error models of :mod:`carfuse.fusion.error_model` (the paper's 11 states (49) and
every assembled model) share one shape: each state is either a *source* — a sensor
error that is a Gauss–Markov process (43)–(45) (``A[j, j] = −β_j``) or a random walk /
constant (no diagonal entry) — or a pure *integrator* of other states (the navigation
errors (40)–(42), (28)–(31)): no diagonal entry, fed by sources or other integrators,
without cycles. Write :math:`A = D + N` with D the diagonal (non-zero only on sources)
and N the off-diagonal part. A source has no incoming edge, so row j of N is zero
where :math:`D_{jj} ≠ 0`, hence :math:`DN = 0` and N is nilpotent; every power of A is
a sum of :math:`N^a D^b` and

.. math::

    e^{A s}_{ij} = \sum_{L ≥ 0} (N^L)_{ij}\, φ_L(β_j, s),\qquad
    φ_L(β, s) = \int_0^s \frac{(s-r)^{L-1}}{(L-1)!} e^{-β r}\,dr
              = \sum_{b≥0} \frac{(-β)^b s^{L+b}}{(L+b)!}

(:math:`φ_0 = e^{-βs}`), where :math:`(N^L)_{ij}` is the sum over the paths of length L
from j to i of the products of A's entries along them. The structure — which entries
are sources, the paths and their edges — is found once from A's sparsity pattern
(:func:`closed_form_structure`); the values of A at each interval only fill it in.
For the paper's model this is the closed form of the module docstring of
:mod:`carfuse.fusion.cdkf`: ``F[θ,ω] = A₃₄ φ₁``, ``F[X,ω] = A₁₃A₃₄ φ₂ + A₁₄ φ₁``, …

Process noise :math:`Q = \int_0^h F(s) Σ_1 F(s)^T ds` (Σ₁ diagonal) by Gauss–Legendre
on [0, h] (the integrand is polynomials × exponentials; 6 points reach ~1e-12
relative for βh ≤ 1), each noise source j contributing on the states it reaches.

A source may instead be declared *AR(1) between samples* (the tachometer error as it
is sampled and integrated by the navigation with linear interpolation,
``odometry_model="ar1_linear"`` of :func:`carfuse.fusion.cdkf.run_cdkf`): the AR(1)
:math:`d_{k+1} = a d_k + w_k` (32), :math:`a = e^{-βh}` (1 for a random walk), linear
in between. An integrator at path length L from it then receives
:math:`d_k ψ^0_L + d_{k+1} ψ^1_L` with :math:`ψ^1_L = h^L/(L+1)!`,
:math:`ψ^0_L = L h^L/(L+1)!` (the iterated integrals of the two hat functions), so

.. math::

    F_{ij} = (N^L)_{ij} \frac{h^L (L + a)}{(L+1)!},\qquad F_{jj} = a,\qquad
    Q \mathrel{+}= k^2 g g^T,\ g_i = (N^L)_{ij} \frac{h^L}{(L+1)!},\ g_j = 1

with :math:`k^2` of the same stationary variance as the Gauss–Markov process
(:func:`carfuse.model.sensor_error.gm_to_ar1`; :math:`q h` for a random walk). For the
paper's odometry block this is ``F[θ,ω] = c h (1+a)/2``,
``F[X,ω] = p c h² (2+a)/6 + q h (1+a)/2`` of :mod:`carfuse.fusion.cdkf`.

The values φ_L(β_j, s) at s = h and at the quadrature points depend on (β_j, h) only:
the kernels keep them, in a small cache indexed by h (:data:`N_SLOTS`: a log's intervals
take a few values that differ in their last bits), while those repeat (constant β: the
exponentials are computed about once per distinct interval and run), with the same
numbers, so F and Q are bit-identical to a fresh computation.

Models outside this shape (a diagonal entry on a state with inputs, a cycle, paths
longer than :data:`MAX_PATH`, a non-diagonal Σ₁) get ``None`` from
:func:`closed_form_structure`, and the filter uses its Taylor series.

Examples
--------
>>> import numpy as np
>>> from carfuse.fusion.closed_form import closed_form_structure, discretize
>>> # a random-walk position fed by a Gauss–Markov velocity error: ẋ = v, v̇ = −βv + w
>>> st = closed_form_structure([(0, 1), (1, 1)], np.diag([0.0, 2.0]))
>>> F, Q = discretize(st, np.array([1.0, -0.5]), np.array([0.0, 2.0]), 0.1)
>>> bool(np.isclose(F[0, 1], (1 - np.exp(-0.05)) / 0.5)), bool(np.isclose(F[1, 1], np.exp(-0.05)))
(True, True)
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba as nb
import numpy as np

from carfuse.model.sensor_error import ar1_k2, stationary_var_gm

__all__ = ["MAX_PATH", "ClosedForm", "closed_form_structure", "discretize"]

#: Longest path (in edges) of the integrator chains the closed form takes; the error
#: models have 2 (X_o ← θ_o ← ω₁, X_a ← V_x ← a_x). Longer chains use the series.
MAX_PATH = 4

# Gauss–Legendre nodes/weights on [0, 1] for Q: 6 points integrate the integrand
# (polynomials × e^{−2βs}) to ~(2βh)^12/12!·… ≈ 1e-12 relative at βh = 1.
_GL_X, _GL_W = np.polynomial.legendre.leggauss(6)
_GL_X = 0.5 * (_GL_X + 1.0)
_GL_W = 0.5 * _GL_W
# carfuse.model.sensor_error's conversions compiled for the kernels (one definition)
_stationary_var_gm = nb.njit(cache=True)(stationary_var_gm)
_ar1_k2 = nb.njit(cache=True)(ar1_k2)


class ClosedForm(NamedTuple):
    """The structure of an error model for the closed form (arrays for the kernels).

    Attributes
    ----------
    dz : ndarray of int64, shape (n,)
        Index into A's values of ``A[j, j]`` (−β_j), −1 where the state has no diagonal.
    ti, tl : ndarray of int64, shape (T,)
        One term per path: its end state i and its length L ≥ 1; sorted by the start
        state j, the terms of j being ``tptr[j]:tptr[j+1]``.
    te : ndarray of int64, shape (T, MAX_PATH)
        The values' indices of the path's edges from j onwards (−1 after the L-th).
    ar1 : ndarray of int64, shape (n,)
        1 for a source that is an AR(1) between samples (see the module docstring).
    rptr, ridx : ndarray of int64, shapes (n + 1,), (R,)
        The states reachable from j (j included, ascending): ``ridx[rptr[j]:rptr[j+1]]``.
    diag_cont : ndarray of int64
        Values' indices of the diagonals of the continuous (not AR(1)) states: their
        largest β decides whether the quadrature is accurate (βh ≤ 1).
    lmax : ndarray of int64, shape (n,)
        The longest path from each state (the φ_L it needs).
    tptr : ndarray of int64, shape (n + 1,)
        Where each state's terms start.
    tpos : ndarray of int64, shape (T,)
        Where each term's end state is in ``ridx`` (within its start's range).
    jpos : ndarray of int64, shape (n,)
        Where each state itself is in ``ridx`` (within its own range).
    """

    dz: np.ndarray
    ti: np.ndarray
    tl: np.ndarray
    te: np.ndarray
    ar1: np.ndarray
    rptr: np.ndarray
    ridx: np.ndarray
    diag_cont: np.ndarray
    lmax: np.ndarray
    tptr: np.ndarray
    tpos: np.ndarray
    jpos: np.ndarray


def _paths(n: int, edges: dict[int, list[tuple[int, int]]]) -> list | None:
    """Every path (end i, start j, edge value indices) of length 1..MAX_PATH; None for
    a cycle or a longer path. ``edges[j]``: (i, z) with A[i, j] = values[z], i ≠ j."""
    out = []

    def walk(j0, node, zs):
        for i, z in edges.get(node, ()):
            # a cycle comes back to its start or, through another loop, grows too long
            if i == j0 or len(zs) == MAX_PATH:
                return False
            out.append((i, j0, [*zs, z]))
            if not walk(j0, i, [*zs, z]):
                return False
        return True

    for j in range(n):
        if not walk(j, j, []):
            return None
    return out


def closed_form_structure(pattern, S, ar1_states=()) -> ClosedForm | None:
    """The closed form's structure of (``pattern``, ``S``), or None outside its shape.

    Parameters
    ----------
    pattern : sequence of (row, col)
        Positions of A's structural non-zeros (the order of its values).
    S : array_like, shape (n, n)
        Σ₁; must be diagonal.
    ar1_states : sequence of int
        Sources modelled as AR(1) between samples (module docstring); each must be a
        source (no incoming edge).

    Returns
    -------
    ClosedForm or None
        None when S is not diagonal, a state with a diagonal entry has inputs, the
        off-diagonal graph has a cycle or a path longer than :data:`MAX_PATH`.
    """
    S = np.asarray(S, dtype=float)
    n = S.shape[0]
    if np.count_nonzero(S - np.diag(np.diag(S))):
        return None
    dz = -np.ones(n, dtype=np.int64)
    edges: dict[int, list[tuple[int, int]]] = {}
    fed = np.zeros(n, dtype=bool)
    for z, (i, j) in enumerate(pattern):
        i, j = int(i), int(j)
        if i == j:
            dz[i] = z
        else:
            edges.setdefault(j, []).append((i, z))
            fed[i] = True
    if np.any(fed & (dz >= 0)) or any(fed[j] for j in ar1_states):
        return None
    paths = _paths(n, edges)
    if paths is None:
        return None
    return _pack(n, dz, paths, ar1_states)


def _pack(n, dz, paths, ar1_states) -> ClosedForm:
    """The arrays of :class:`ClosedForm` from the paths."""
    paths = sorted(paths, key=lambda p: p[1])  # by start (stable: the walk's order within)
    te = -np.ones((len(paths), MAX_PATH), dtype=np.int64)
    for k, (_, _, zs) in enumerate(paths):
        te[k, : len(zs)] = zs
    reach = [{j} | {i for i, jj, _ in paths if jj == j} for j in range(n)]
    rptr = np.cumsum([0] + [len(r) for r in reach]).astype(np.int64)
    ridx = [i for r in reach for i in sorted(r)]
    tpos = [int(rptr[j]) + sorted(reach[j]).index(i) for i, j, _ in paths]
    jpos = [int(rptr[j]) + sorted(reach[j]).index(j) for j in range(n)]
    ar1 = np.zeros(n, dtype=np.int64)
    ar1[list(ar1_states)] = 1
    return ClosedForm(
        dz=dz,
        ti=np.array([p[0] for p in paths], dtype=np.int64),
        tl=np.array([len(p[2]) for p in paths], dtype=np.int64),
        te=te,
        ar1=ar1,
        rptr=rptr,
        ridx=np.array(ridx, dtype=np.int64),
        diag_cont=np.array([dz[j] for j in range(n) if dz[j] >= 0 and not ar1[j]], np.int64),
        lmax=np.array([max([len(p[2]) for p in paths if p[1] == j], default=0) for j in range(n)],
                      dtype=np.int64),
        tptr=np.searchsorted([p[1] for p in paths], np.arange(n + 1)).astype(np.int64),
        tpos=np.array(tpos, dtype=np.int64),
        jpos=np.array(jpos, dtype=np.int64),
    )  # fmt: skip


def empty_structure(n: int) -> ClosedForm:
    """A structure of the right types for the kernels when the closed form is not used."""
    z, zn, zn1 = (np.zeros(k, dtype=np.int64) for k in (0, n, n + 1))
    return ClosedForm(
        dz=-np.ones(n, np.int64), ti=z, tl=z, te=np.zeros((0, MAX_PATH), np.int64),
        ar1=zn, rptr=zn1, ridx=z, diag_cont=z, lmax=zn, tptr=zn1, tpos=z, jpos=zn,
    )  # fmt: skip


# 1/k! for the power series of φ_L (Horner, multiplications only)
_RFACT = np.array([1.0 / math.factorial(k) for k in range(MAX_PATH + 32)])


@nb.njit(cache=True)
def _phi12(beta, s):
    # φ₁(s) = ∫₀ˢ e^{−βr} dr, φ₂(s) = ∫₀ˢ φ₁, without cancellation for small βs
    x = beta * s
    if x == 0.0:
        return s, 0.5 * s * s
    phi1 = -math.expm1(-x) / beta
    if abs(x) < 0.1:
        acc = 0.0
        fact = 2.0
        term = 1.0
        for k in range(12):
            acc += term / fact
            term *= -x
            fact *= k + 3
        phi2 = s * s * acc
    else:
        phi2 = (s - phi1) / beta
    return phi1, phi2


@nb.njit(cache=True)
def _phi_next(L, beta, s, prev):
    # φ_L(β, s) (L ≥ 3) from φ_{L−1} = prev: the recursion φ_L = (s^{L−1}/(L−1)! −
    # φ_{L−1})/β loses ~L/(βs) per level to cancellation, so the power series
    # s^L Σ_k (−βs)^k/(L+k)! (Horner, 21 terms: remainder below 1e-19 relative) is
    # used for |βs| < 1
    x = beta * s
    if x == 0.0:
        return s**L * _RFACT[L]
    if abs(x) < 1.0:
        acc = _RFACT[L + 20]
        for k in range(19, -1, -1):
            acc = acc * (-x) + _RFACT[L + k]
        return acc * s**L
    return (s ** (L - 1) * _RFACT[L - 1] - prev) / beta


@nb.njit(cache=True)
def _phis(beta, s, lmax):
    # (φ₀, …, φ₄)(β, s) up to L = lmax, the rest 0 (module docstring); scalars, as an
    # array argument would cost more than the arithmetic
    x = beta * s
    f0 = 1.0 if x == 0.0 else math.exp(-x)
    if lmax == 0:
        return f0, 0.0, 0.0, 0.0, 0.0
    f1, f2 = _phi12(beta, s)
    f3 = _phi_next(3, beta, s, f2) if lmax >= 3 else 0.0
    f4 = _phi_next(4, beta, s, f3) if lmax >= 4 else 0.0
    return f0, f1, f2, f3, f4


@nb.njit(cache=True, inline="always")
def _ar1_column(st, v, pv, sdiag, h, F, Q, g, j):
    # an AR(1)-between-samples source j: its column of F and k² g gᵀ into Q (module
    # docstring); g: scratch (n,)
    z = st.dz[j]
    beta = -v[z] if z >= 0 else 0.0
    if beta > 0.0:
        # gm_to_ar1: the same stationary variance as the Gauss–Markov process
        a = math.exp(-beta * h)
        k2 = _ar1_k2(a, _stationary_var_gm(beta, sdiag[j]))
    else:
        a = 1.0
        k2 = sdiag[j] * h  # random walk
    F[j, j] = a
    ti, tl, ridx = st.ti, st.tl, st.ridx
    r0, r1 = st.rptr[j], st.rptr[j + 1]
    for r in range(r0, r1):
        g[ridx[r]] = 0.0
    g[j] = 1.0
    for t in range(st.tptr[j], st.tptr[j + 1]):
        F[ti[t], j] = 0.0
    for t in range(st.tptr[j], st.tptr[j + 1]):
        L = tl[t]
        x = pv[t]
        fact = 1.0
        for q in range(L):
            x = x * h
            fact *= q + 2
        F[ti[t], j] += x * (L + a) / fact
        g[ti[t]] += x / fact
    for r in range(r0, r1):
        ia = ridx[r]
        for r2 in range(r, r1):
            Q[ia, ridx[r2]] += k2 * g[ia] * g[ridx[r2]]


#: Slots of the kernels' cache of φ tables and Gram matrices (a power of 2): the
#: sampling intervals of a log, ``h = t[k] − t[k−1]``, take a handful of values that
#: differ in their last bits (the rounding of the time stamps: 17 distinct values over
#: the 36,000 steps of 0.1 h at 100 Hz, 10 over the paper's 417), so one table kept for
#: the last h missed at ~55 % of the steps and the exponentials took ~1 µs of the
#: ~1.8 µs of a discretisation; with the slots, a run recomputes each distinct (β, h)
#: about once (17 recomputations on that log). Slot by :func:`_slot`.
N_SLOTS = 64


@nb.njit(cache=True, inline="always")
def _slot(h):
    # the cache slot of an interval h > 0: Fibonacci hashing of its 53-bit mantissa
    # (the top 6 bits of M·⌊2⁶⁴/φ⌋ mod 2⁶⁴). The intervals of a log differ by multiples
    # of ulp(t), i.e. in the mantissa's middle bits with the low ones all zero, so its
    # low bits alone would put them all into one slot
    m, _ = math.frexp(h)
    mant = np.uint64(m * 9007199254740992.0)  # m ∈ [0.5, 1): M ∈ [2⁵², 2⁵³)
    return int((mant * np.uint64(0x9E3779B97F4A7C15)) >> np.uint64(58))


@nb.njit(cache=True, inline="always")
def _phi_table(st, v, sdiag, h, gx, gw, phi, key, G):
    # φ₀…φ₄(β_j, s) of every state j at s = h (row 0) and s = h·gx (rows 1…m, noise
    # sources only) into the table phi, and the noise sources' quadrature Gram matrices
    # G[j, L₁, L₂] = Σ_p gw_p φ_{L₁}(β_j, h·gx_p) φ_{L₂}(β_j, h·gx_p); recomputed only for
    # the j whose key (β_j, h) differs from what the table (one cache slot) holds (a
    # hit reuses the very numbers, so the result is bit-identical)
    dz, ar1, lmax = st.dz, st.ar1, st.lmax
    for j in range(dz.size):
        z = dz[j]
        beta = -v[z] if z >= 0 else 0.0
        if key[j, 0] == beta and key[j, 1] == h:
            continue
        key[j, 0] = beta
        key[j, 1] = h
        quad = sdiag[j] != 0.0 and ar1[j] == 0  # the quadrature needs its columns
        for p in range(gx.size + 1 if quad else 1):
            s = h if p == 0 else h * gx[p - 1]
            f0, f1, f2, f3, f4 = _phis(beta, s, lmax[j])
            phi[p, j, 0] = f0
            phi[p, j, 1] = f1
            phi[p, j, 2] = f2
            phi[p, j, 3] = f3
            phi[p, j, 4] = f4
        if quad:
            for a in range(5):
                for b in range(5):
                    acc = 0.0
                    for p in range(gx.size):
                        acc += gw[p] * phi[p + 1, j, a] * phi[p + 1, j, b]
                    G[j, a, b] = acc


@nb.njit(cache=True, inline="always")
def _discretize(st, v, sdiag, h, F, Q, gx, gw, work):
    # F = e^{Ā h} and Q over one interval (module docstring); work = _work(...).
    # F: e^{Ah} from the paths' products pv and φ_L(β_j, h). Q = ∫₀ʰ F(s) Σ₁ F(s)ᵀ ds by
    # Gauss–Legendre over the continuous noise sources j, each on the states it reaches
    # (upper triangle): the entry of e^{As} on a path t from j is pv_t φ_{L_t}(β_j, s)
    # (the source itself: φ₀), so the quadrature of a product of two is
    # pv_{t₁} pv_{t₂} h Σ_p gw_p φ_{L₁} φ_{L₂} = pv_{t₁} pv_{t₂} h G[j, L₁, L₂] (exact
    # algebra; G of _phi_table, kept while β_j and h repeat) — the sum over the m points
    # is done once per (β_j, h), not per interval and entry. The loops are written out
    # here, not in helpers: a numba call with many array arguments costs ~100 ns.
    g, phis, keys, Gs = work
    sl = _slot(h)  # this h's tables (β and h repeat over most runs)
    phi = phis[sl]
    G = Gs[sl]
    pv = g[F.shape[0] :]
    ti, tl, te, tptr, tpos, jpos = st.ti, st.tl, st.te, st.tptr, st.tpos, st.jpos
    ar1, ridx = st.ar1, st.ridx
    n = F.shape[0]
    for t in range(ti.size):  # the products of A's entries along each path
        prod = 1.0
        for e in range(tl[t]):
            prod *= v[te[t, e]]
        pv[t] = prod
    _phi_table(st, v, sdiag, h, gx, gw, phi, keys[sl], G)
    for a in range(n):
        for b in range(n):
            F[a, b] = 0.0
            Q[a, b] = 0.0
    for j in range(n):
        F[j, j] = phi[0, j, 0]
        for t in range(tptr[j], tptr[j + 1]):
            F[ti[t], j] += pv[t] * phi[0, j, tl[t]]
    for j in range(n):
        if ar1[j] != 0:
            _ar1_column(st, v, pv, sdiag, h, F, Q, g, j)
    for j in range(n):
        sj = sdiag[j]
        if sj == 0.0 or ar1[j] != 0:
            continue
        ws = h * sj
        t0, t1 = tptr[j], tptr[j + 1]
        for q1 in range(t0 - 1, t1):  # q = t0 − 1: the source itself (L = 0, factor 1)
            c1, l1, r1 = (1.0, 0, jpos[j]) if q1 < t0 else (pv[q1], tl[q1], tpos[q1])
            if c1 == 0.0:
                continue
            ia = ridx[r1]
            for q2 in range(t0 - 1, t1):
                c2, l2, r2 = (1.0, 0, jpos[j]) if q2 < t0 else (pv[q2], tl[q2], tpos[q2])
                # upper triangle (ridx ascending in j's range); two paths ending at the
                # same state: both orders, as the double sum has them
                if r2 >= r1:
                    Q[ia, ridx[r2]] += ws * (c1 * c2 * G[j, l1, l2])
    for a in range(n):
        for b in range(a + 1, n):
            Q[b, a] = Q[a, b]


@nb.njit(cache=True)
def _work(n, nterms):
    # scratch of _discretize: g (n) followed by the path values (nterms), and per cache
    # slot (N_SLOTS, see _slot) the φ table of _phi_table, its keys (β_j, h) per state
    # (NaN: not filled yet; the tables are only read once their key is set) and the
    # quadrature Gram matrices G (n, 5, 5)
    m1 = _GL_X.size + 1
    key = np.full((N_SLOTS, n, 2), np.nan)
    phi = np.empty((N_SLOTS, m1, n, 5))
    G = np.empty((N_SLOTS, n, 5, 5))
    return np.zeros(n + max(nterms, 1)), phi, key, G


@nb.njit(cache=True)
def _discretize_seq(st, v, sdiag, h, F, Q, gx, gw):
    # _discretize on every interval k (v[k], h[k]) into F[k], Q[k]
    work = _work(F.shape[1], st.ti.size)
    for k in range(h.size):
        _discretize(st, v[k], sdiag, h[k], F[k], Q[k], gx, gw, work)


def discretize(st: ClosedForm, a_values, s_diag, h):
    """F, Q of the closed form over intervals of length ``h``.

    Parameters
    ----------
    st : ClosedForm
        From :func:`closed_form_structure`.
    a_values : array_like, shape (nnz,) or (K, nnz)
        A on its pattern (one interval, or K intervals).
    s_diag : array_like, shape (n,)
        Diagonal of Σ₁.
    h : float or array_like, shape (K,)
        Interval lengths [s].

    Returns
    -------
    F, Q : ndarray, shapes (n, n) or (K, n, n)
    """
    v = np.ascontiguousarray(np.asarray(a_values, dtype=np.float64))
    sd = np.ascontiguousarray(np.asarray(s_diag, dtype=np.float64))
    n = st.dz.size
    one = v.ndim == 1
    v2 = v[None, :] if one else v
    hh = np.ascontiguousarray(np.broadcast_to(np.asarray(h, np.float64), (v2.shape[0],)))
    F = np.zeros((hh.size, n, n))
    Q = np.zeros((hh.size, n, n))
    _discretize_seq(st, v2, sd, hh, F, Q, _GL_X, _GL_W)
    return (F[0], Q[0]) if one else (F, Q)
