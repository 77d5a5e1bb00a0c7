r"""Observability of the time-varying error model (51)–(53) and its Kalman decomposition (54)–(63).

Two independent computations along a trajectory:

**Recursion** (51)–(53): :math:`Q_o^T(t) = [q_0, …, q_{p-1}]`, :math:`q_0 = C^T`,
:math:`q_{k+1} = A^T(t) q_k + \dot q_k`, with :math:`\dot q_k` by second-order finite
differences along the sampled trajectory (``numpy.gradient``). Each block
:math:`q_k^T` is normalised to unit Frobenius norm before the SVD (the blocks grow like
:math:`(1/T)^k` through the differences; normalising a row block does not change the
null space) and the columns are scaled by the state scale ``D``.

**Windowed discrete Gramian**: :math:`W(t_j) = \sum_{k=j}^{j+w} Φ_{k,j}^T C^T R^{-1} C Φ_{k,j}`
with the filter's own transition matrices :math:`Φ_{k,j} = F_{k-1}\cdots F_j`, in the
scaled coordinates :math:`D W D`.

In both, the rank is the number of singular values above ``rel_tol`` times the
largest; the null space is spanned by the right singular vectors of the others
(mapped back to unscaled coordinates and orthonormalised), and its time dependence is
the largest principal angle between the null spaces at different instants.

Structural fact (checked by the tests): column 0 and column 4 of A are zero and
C e₀ = −C e₄, so :math:`e(δX_o) + e(δX_a)` (and likewise :math:`e(δY_o) + e(δY_a)`) lies
in the null space of every :math:`q_k^T`: a position error common to both sources is
unobservable, whatever the trajectory.

Implementation (long logs): the recursion is compiled (:func:`_recursion_blocks`, the
weights of ``numpy.gradient``) and run in batches of instants with margins; the ranks,
singular values and null spaces of a batch come from LAPACK (for the recursion one
dgesvd per instant without the left vectors, :func:`_right_svd`; for the Gramians the
stacked eigh), the largest principal angles from a batched form of
``scipy.linalg.subspace_angles``'s algorithm, its SVDs only at the instants where the
maximum can be (:func:`_max_principal_angle`), and the Gramians from each block of one
stride once (Horner over a window's blocks). The tests hold each piece to the
per-instant computation it replaced (:func:`observability_matrix`,
:func:`rank_and_nullspace`, ``subspace_angles``, the window-by-window sum). Cost: 1.17–1.45×
less CPU than the stacked numpy SVDs before (two runs of
``benchmarks/bench_observability.py`` on a 0.1-hour 100 Hz log, 1.06–1.07 s against
1.25–1.54 s, other jobs on the machine), about half of it the recursion's dgesvd per
instant (``recursion_every`` thins it); 225 s per hour before the batching.

Decomposition: with an orthonormal basis :math:`N` of the unobservable space and
:math:`O` of its orthogonal complement, :math:`T = [O, N]`, :math:`Z = T^{-1} δX` and
:math:`\bar A = T^{-1} A T - T^{-1}\dot T = [[A_1, 0], [A_2, A_3]]`, :math:`\bar C = C T = [C_1, 0]`
(62)–(63). When the null space is constant, :math:`\dot T = 0`.
"""

from __future__ import annotations

import ctypes

import numba as nb
import numpy as np
from numba.extending import get_cython_function_address

from carfuse.fusion.error_model import N_STATES, STATE_NAMES
from carfuse.fusion.errors import FusionInputError

__all__ = [
    "observability_matrix",
    "windowed_gramians",
    "rank_and_nullspace",
    "describe_vector",
    "spec_null_space",
    "decomposition_basis",
    "transformed_system",
    "analyse_observability",
]


def observability_matrix(t, A_seq, C, n_blocks: int | None = None) -> np.ndarray:
    """Time-varying observability matrix (51)–(53) along a sampled trajectory.

    Parameters
    ----------
    t : array_like, shape (N,)
    A_seq : array_like, shape (N, n, n)
        A(t_k).
    C : array_like, shape (m, n)
    n_blocks : int, optional
        Number of blocks p (default n).

    Returns
    -------
    ndarray, shape (N, p, m, n)
        ``Qo[k, j] = q_jᵀ(t_k)`` (unnormalised).
    """
    t = np.asarray(t, float)
    A_seq = np.asarray(A_seq, float)
    C = np.asarray(C, float)
    N, n, _ = A_seq.shape
    p = n if n_blocks is None else int(n_blocks)
    if t.size != N or N < 3:
        raise FusionInputError("observability_matrix: need N >= 3 samples with t of length N")
    q = np.broadcast_to(C.T, (N, n, C.shape[0])).copy()  # q₀ = Cᵀ  (52)
    out = np.empty((N, p, C.shape[0], n))
    out[:, 0] = np.transpose(q, (0, 2, 1))
    AT = np.transpose(A_seq, (0, 2, 1))
    for j in range(1, p):
        qdot = np.gradient(q, t, axis=0, edge_order=2)
        q = AT @ q + qdot  # (53) q_{k+1} = Aᵀ q_k + q̇_k
        out[:, j] = np.transpose(q, (0, 2, 1))
    return out


@nb.njit(cache=True)
def _grad_coefs(t, k, dx):
    # np.gradient's second-order weights at sample k (edge_order=2 at the ends): its
    # uniform-spacing ones when dx > 0 (numpy's test: all steps equal), else the general
    N = t.size
    if dx > 0.0:
        if k == 0:
            return 0, -1.5 / dx, 2.0 / dx, -0.5 / dx
        if k == N - 1:
            return N - 3, 0.5 / dx, -2.0 / dx, 1.5 / dx
        return k - 1, -1.0, 0.0, 1.0  # (f[k+1] − f[k−1]) / (2 dx), scaled by the caller
    i = min(max(k, 1), N - 2)
    d1, d2 = t[i] - t[i - 1], t[i + 1] - t[i]
    if k == 0:
        return 0, -(2 * d1 + d2) / (d1 * (d1 + d2)), (d1 + d2) / (d1 * d2), -d1 / (d2 * (d1 + d2))
    if k == N - 1:
        return (
            N - 3,
            d2 / (d1 * (d1 + d2)),
            -(d2 + d1) / (d1 * d2),
            (2 * d2 + d1) / (d2 * (d1 + d2)),
        )
    return k - 1, -d2 / (d1 * (d1 + d2)), (d2 - d1) / (d1 * d2), d1 / (d2 * (d1 + d2))


@nb.njit(cache=True)
def _recursion_blocks(t, A, C, p, dx, out):
    # observability_matrix compiled: q₀ = Cᵀ, q_{j+1} = Aᵀ q_j + q̇_j (52)-(53), out[k, j] = q_jᵀ;
    # dx > 0: the run's uniform step (numpy.gradient's uniform formulas), else 0
    N, n, m = A.shape[0], A.shape[1], C.shape[0]
    q, qn = np.empty((N, n, m)), np.empty((N, n, m))
    for k in range(N):
        for a in range(n):
            for r in range(m):
                q[k, a, r] = C[r, a]
                out[k, 0, r, a] = C[r, a]
    for j in range(1, p):
        for k in range(N):
            i0, w0, w1, w2 = _grad_coefs(t, k, dx)
            central = dx > 0.0 and 0 < k < N - 1
            for a in range(n):
                for r in range(m):
                    if central:
                        g = (q[k + 1, a, r] - q[k - 1, a, r]) / (2.0 * dx)
                    else:
                        g = w0 * q[i0, a, r] + w1 * q[i0 + 1, a, r] + w2 * q[i0 + 2, a, r]
                    acc = 0.0
                    for c in range(n):
                        acc += A[k, c, a] * q[k, c, r]
                    qn[k, a, r] = acc + g
                    out[k, j, r, a] = acc + g
        q, qn = qn, q


def _uniform_step(t) -> float:
    """The step of ``t`` if all steps are equal (numpy.gradient's test), else 0."""
    d = np.diff(t)
    return float(d[0]) if d.size and (d == d[0]).all() else 0.0


def windowed_gramians(
    F_seq, C, r_diag, window: int, stride: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """Discrete observability Gramians over windows of ``window`` samples.

    Parameters
    ----------
    F_seq : array_like, shape (N−1, n, n)
        Transition matrices F_k (t_k → t_{k+1}).
    C : array_like, shape (m, n)
    r_diag : array_like, shape (m,)
        Measurement noise variances (weights R⁻¹).
    window : int
        Samples per window (≥ 2).
    stride : int
        Step between window starts.

    Returns
    -------
    starts : ndarray of int, shape (K,)
        Index of each window's first sample.
    W : ndarray, shape (K, n, n)
    """
    F_seq = np.ascontiguousarray(F_seq, dtype=float)
    C = np.ascontiguousarray(C, dtype=float)
    Ri = 1.0 / np.asarray(r_diag, float)
    N = F_seq.shape[0] + 1
    if window < 2 or window > N:
        raise FusionInputError(f"windowed_gramians: window must be in [2, {N}], got {window}")
    starts = np.arange(0, N - window + 1, max(1, int(stride)))
    W = np.empty((starts.size, F_seq.shape[1], F_seq.shape[1]))
    _gramians(F_seq, C, Ri, starts.size, int(window), max(1, int(stride)), W)
    return starts, W


@nb.njit(cache=True)
def _block(F, C, Ri, b0, n_terms, L, S_full, S_part, M):
    # over samples b0 … b0+n_terms−1 from Φ = I: S_full = Σ Φᵀ Cᵀ R⁻¹ C Φ (all terms),
    # S_part = the first L terms, M = the last Φ advanced once more (Φ_{b0+n_terms, b0},
    # when F has it); with G = C Φ each term is Gᵀ R⁻¹ G
    n, m = F.shape[1], C.shape[0]
    Phi, Pn, G = np.eye(n), np.empty((n, n)), C.copy()
    S_full[:, :] = 0.0
    for k in range(n_terms + 1):
        if k > 0:
            if b0 + k - 1 >= F.shape[0]:
                break
            Fk = F[b0 + k - 1]
            for a in range(n):  # Φ ← F Φ
                for b in range(n):
                    acc = 0.0
                    for c in range(n):
                        acc += Fk[a, c] * Phi[c, b]
                    Pn[a, b] = acc
            Phi[:, :] = Pn
        if k == n_terms:
            break
        if k > 0:
            for r in range(m):  # G = C Φ
                for b in range(n):
                    acc = 0.0
                    for c in range(n):
                        acc += C[r, c] * Phi[c, b]
                    G[r, b] = acc
        for a in range(n):
            for b in range(a, n):
                acc = 0.0
                for r in range(m):
                    acc += G[r, a] * Ri[r] * G[r, b]
                S_full[a, b] += acc
                S_full[b, a] = S_full[a, b]
        if k == L - 1:
            S_part[:, :] = S_full
    M[:, :] = Phi


@nb.njit(cache=True)
def _gramians(F, C, Ri, n_windows, window, stride, W):
    # W[i] for windows of `window` samples from i·stride: the window is q = ⌈window/stride⌉
    # blocks of `stride` samples, the last one of its first L; each block's Gramian S and
    # transition M once, then W = S₀ + M₀ᵀ(S₁ + M₁ᵀ(… S_{q−1}^{(L)} …)M₁)M₀ (Horner),
    # with the q blocks of the current window in a ring buffer
    n = F.shape[1]
    q = (window + stride - 1) // stride
    L = window - (q - 1) * stride
    S_full, S_part, M = np.empty((q, n, n)), np.empty((q, n, n)), np.empty((q, n, n))
    X, T = np.empty((n, n)), np.empty((n, n))
    for j in range(q - 1):
        _block(F, C, Ri, j * stride, stride, L, S_full[j], S_part[j], M[j])
    for i in range(n_windows):
        j = i + q - 1  # the window's last block enters the ring
        _block(F, C, Ri, j * stride, stride if q > 1 else L, L, S_full[j % q], S_part[j % q],
               M[j % q])  # fmt: skip
        X[:, :] = S_part[j % q]
        for jj in range(j - 1, i - 1, -1):
            Mj, Sj = M[jj % q], S_full[jj % q]
            for a in range(n):  # T = X M
                for b in range(n):
                    acc = 0.0
                    for c in range(n):
                        acc += X[a, c] * Mj[c, b]
                    T[a, b] = acc
            for a in range(n):  # X = S + Mᵀ T, symmetric
                for b in range(a, n):
                    acc = 0.0
                    for c in range(n):
                        acc += Mj[c, a] * T[c, b]
                    X[a, b] = Sj[a, b] + acc
                    X[b, a] = X[a, b]
        W[i] = X


def rank_and_nullspace(M, scale=None, rel_tol: float = 1e-9, gram: bool = False):
    """Rank, singular values and null space of an observability matrix or Gramian.

    Parameters
    ----------
    M : array_like, shape (r, n) or (n, n)
        The matrix (rows: observations) or, with ``gram=True``, a Gramian.
    scale : array_like, shape (n,), optional
        State scale D (typical error magnitudes); columns are multiplied by it.
    rel_tol : float
        A singular value counts when above ``rel_tol`` × the largest (for a Gramian
        the test is on the square roots of its eigenvalues).
    gram : bool

    Returns
    -------
    rank : int
    sv : ndarray, shape (n,)
        Singular values, descending (square roots of the eigenvalues for a Gramian).
    null : ndarray, shape (n, n − rank)
        Orthonormal basis of the null space in unscaled coordinates.
    """
    M = np.asarray(M, float)
    n = M.shape[1]
    D = np.ones(n) if scale is None else np.asarray(scale, float)
    if gram:
        Ms = D[:, None] * M * D[None, :]
        w, V = np.linalg.eigh(0.5 * (Ms + Ms.T))
        order = np.argsort(w)[::-1]
        sv = np.sqrt(np.clip(w[order], 0.0, None))
        V = V[:, order]
    else:
        Ms = M * D[None, :]
        _, sv, Vt = np.linalg.svd(Ms)
        sv = np.concatenate([sv, np.zeros(n - sv.size)]) if sv.size < n else sv
        V = Vt.T
    rank = int(np.sum(sv > rel_tol * sv[0])) if sv[0] > 0 else 0
    null_s = V[:, rank:]
    if null_s.shape[1] == 0:
        return rank, sv, np.zeros((n, 0))
    # a null vector v of M D maps to D v in the original coordinates
    Q, _ = np.linalg.qr(D[:, None] * null_s)
    return rank, sv, Q


def describe_vector(v, names=STATE_NAMES, tol: float = 1e-6) -> str:
    """A readable form of a direction, e.g. ``"0.707 e(dX_o) + 0.707 e(dX_a)"``."""
    v = np.asarray(v, float)
    k = int(np.argmax(np.abs(v)))
    v = v * np.sign(v[k])
    parts = [f"{c:+.3f} e({nm})" for c, nm in zip(v, names, strict=True) if abs(c) > tol]
    return " ".join(parts).lstrip("+")


def spec_null_space(n: int = N_STATES) -> np.ndarray:
    """SPEC §8's claimed null space: span{e(δX_o)+e(δX_a), e(δY_o)+e(δY_a)}, shape (n, 2).

    ``n`` > 11 for an assembled model with extra states (appended after the paper's 11,
    which no extra state makes observable without position aiding).
    """
    N = np.zeros((n, 2))
    N[[0, 4], 0] = 1 / np.sqrt(2)
    N[[1, 5], 1] = 1 / np.sqrt(2)
    return N


def decomposition_basis(null_basis) -> np.ndarray:
    """Orthogonal T = [O, N] (54)–(61) from an orthonormal null-space basis N.

    O is built by Gram–Schmidt on the unit vectors e₀, e₁, … projected on the
    complement of N, taking at each step the one with the largest remaining norm, so
    that it stays as close to the natural error coordinates as possible (for the
    SPEC §8 null space: (e(δX_o) − e(δX_a))/√2, (e(δY_o) − e(δY_a))/√2 and the other
    unit vectors).

    Returns
    -------
    T : ndarray, shape (n, n), orthogonal; the last ``N.shape[1]`` columns are N.
    """
    Nb = np.asarray(null_basis, float)
    n, u = Nb.shape
    basis = [Nb[:, j] for j in range(u)]
    obs = []
    cand = list(range(n))
    while len(obs) < n - u:
        best, best_norm, best_vec = None, -1.0, None
        for i in cand:
            v = np.zeros(n)
            v[i] = 1.0
            for b in basis + obs:
                v -= (b @ v) * b
            nv = np.linalg.norm(v)
            if nv > best_norm + 1e-12:
                best, best_norm, best_vec = i, nv, v
        if best_norm < 1e-9:
            raise FusionInputError("decomposition_basis: the null-space basis is degenerate")
        cand.remove(best)
        vec = best_vec / best_norm
        vec[np.abs(vec) < 1e-15] = 0.0
        obs.append(vec)
    # keep O in state order (by the index of each vector's largest entry) for readability
    obs.sort(key=lambda v: int(np.argmax(np.abs(v) > 1e-9)))
    return np.column_stack(obs + basis)


def transformed_system(t, T_seq, A_seq, C):
    """Ā = T⁻¹ A T − T⁻¹ Ṫ and C̄ = C T (62)–(63) along a trajectory.

    Parameters
    ----------
    t : array_like, shape (N,)
    T_seq : array_like, shape (n, n) (constant) or (N, n, n)
        T(t), invertible; Ṫ by finite differences when it varies.
    A_seq : array_like, shape (N, n, n)
    C : array_like, shape (m, n)

    Returns
    -------
    Abar : ndarray, shape (N, n, n)
    Cbar : ndarray, shape (N, m, n) or (m, n) for constant T
    """
    A_seq = np.asarray(A_seq, float)
    T_seq = np.asarray(T_seq, float)
    C = np.asarray(C, float)
    if T_seq.ndim == 2:
        Ti = np.linalg.inv(T_seq)
        return Ti @ A_seq @ T_seq, C @ T_seq
    Ti = np.linalg.inv(T_seq)
    Tdot = np.gradient(T_seq, np.asarray(t, float), axis=0, edge_order=2)
    return Ti @ A_seq @ T_seq - Ti @ Tdot, C @ T_seq


def _lapack_dgesvd():
    """LAPACK's dgesvd (scipy's cython_lapack) as a ctypes function, for
    :func:`_right_svd` (an argument there, so that numba caches the kernel)."""
    addr = get_cython_function_address("scipy.linalg.cython_lapack", "dgesvd")
    return ctypes.CFUNCTYPE(None, *([ctypes.c_void_p] * 14))(addr)


_DGESVD = _lapack_dgesvd()


@nb.njit(cache=True)
def _right_svd(gesvd, M, sv, V):
    # singular values and right singular vectors of each M[k] (r, n), r ≥ n, by dgesvd with
    # JOBU = 'N' (no left vectors; for r ≥ 1.6 n it works on R of M = QR itself):
    # sv[k] descending, V[k][:, i] the i-th right vector (columns of V = rows of Vᵀ)
    K, r, n = M.shape
    a = np.empty((n, r))  # column-major r × n
    s, u, vt = np.empty(n), np.empty(1), np.empty((n, n))
    info = np.zeros(1, np.int32)
    jobu, jobvt = np.array([ord("N")], np.int8), np.array([ord("A")], np.int8)
    dims = np.array([r, n, r, 1, n, -1], np.int32)  # m, n, lda, ldu, ldvt, lwork
    query = np.empty(1)
    gesvd(jobu.ctypes, jobvt.ctypes, dims[0:].ctypes, dims[1:].ctypes, a.ctypes,
          dims[2:].ctypes, s.ctypes, u.ctypes, dims[3:].ctypes, vt.ctypes, dims[4:].ctypes,
          query.ctypes, dims[5:].ctypes, info.ctypes)  # fmt: skip
    dims[5] = int(query[0])
    work = np.empty(dims[5])
    for k in range(K):
        for i in range(r):
            for j in range(n):
                a[j, i] = M[k, i, j]
        gesvd(jobu.ctypes, jobvt.ctypes, dims[0:].ctypes, dims[1:].ctypes, a.ctypes,
              dims[2:].ctypes, s.ctypes, u.ctypes, dims[3:].ctypes, vt.ctypes,
              dims[4:].ctypes, work.ctypes, dims[5:].ctypes, info.ctypes)  # fmt: skip
        if info[0] != 0:
            return k  # no convergence at M[k]
        for i in range(n):
            sv[k, i] = s[i]
            for j in range(n):
                V[k, i, j] = vt[i, j]  # column-major Vᵀ read row-major: V
    return -1


# Instants per batch of the analysis: bounds the memory of the stacked matrices (a chunk
# of the recursion holds ~ chunk · p · m · n floats, 6 MB for the paper's 11 states).
_CHUNK = 2048


def _right_singular(Ms):
    """Singular values (K, n) and right singular vectors (K, n, n) of a stack ``Ms``
    (K, r, n), r ≥ n, by :func:`_right_svd`."""
    if not np.isfinite(Ms).all():
        raise FusionInputError("analyse_observability: the observability matrix is not finite")
    K, _, n = Ms.shape
    sv, V = np.empty((K, n)), np.empty((K, n, n))
    bad = _right_svd(_DGESVD, np.ascontiguousarray(Ms), sv, V)
    if bad >= 0:
        raise FusionInputError(f"analyse_observability: the SVD did not converge (instant {bad})")
    return sv, V


def _batched_rank(M, scale, tol: float, gram: bool, stacked_svd: bool = False):
    """:func:`rank_and_nullspace` over a stack ``M`` of shape (K, r, n) (or (K, n, n)
    Gramians), in LAPACK's stacked calls.

    A matrix stack with r ≥ n takes one dgesvd call per matrix without the left vectors
    (:func:`_right_svd`), unless ``stacked_svd``: then numpy's stacked QR and SVD (gesdd,
    with the left vectors). Both give the same singular values here (to the last bit,
    measured on the 0.1-hour log's 36,000 instants) and right vectors equal to round-off
    (≤ 1e-15, their null spaces within 7e-16 rad); :func:`_right_svd` costs about 2/3.

    Returns
    -------
    ranks : ndarray of int, shape (K,)
    sv : ndarray, shape (K, n)
        Descending singular values (square roots of the eigenvalues for a Gramian).
    nulls : dict of int to ndarray
        Rank → (indices into the stack, orthonormal null-space bases, shape (k, n, n − rank)).
    """
    K, r, n = M.shape
    D = np.ones(n) if scale is None else np.asarray(scale, float)
    if gram:
        Ms = D[:, None] * M * D[None, :]
        w, V = np.linalg.eigh(0.5 * (Ms + np.swapaxes(Ms, 1, 2)))
        sv = np.sqrt(np.clip(w[:, ::-1], 0.0, None))
        V = V[:, :, ::-1]
    elif r >= n and not stacked_svd:
        sv, V = _right_singular(M * D)
    else:
        Ms = M * D
        if r > n:  # the same singular values and right vectors as those of R in Ms = QR
            Ms = np.linalg.qr(Ms, mode="r")
        _, sv, Vt = np.linalg.svd(Ms)
        if sv.shape[1] < n:
            sv = np.concatenate([sv, np.zeros((K, n - sv.shape[1]))], axis=1)
        V = np.swapaxes(Vt, 1, 2)
    top = sv[:, 0]
    ranks = np.where(top > 0, np.sum(sv > tol * top[:, None], axis=1), 0)
    nulls = {}
    for rk in np.unique(ranks):
        idx = np.flatnonzero(ranks == rk)
        if rk < n:  # a null vector v of M D maps to D v in the original coordinates
            nulls[int(rk)] = (idx, np.linalg.qr(D[:, None] * V[idx][:, :, rk:])[0])
    return ranks, sv, nulls


def _max_principal_angles(A, B):
    """Largest principal angle between span(A) and each span(B[k]) [rad], shape (K,).

    ``A`` (n, u) and ``B`` (K, n, u) have orthonormal columns. Same algorithm as
    ``scipy.linalg.subspace_angles`` (cosines from the singular values of AᵀB, small
    angles from the sines, the singular values of B − A AᵀB), batched.
    """
    return _angles_of(*_angle_products(A, B))


def _angle_products(A, B):
    """AᵀB[k], shape (K, u, u), and B[k] − A AᵀB[k], shape (K, n, u)."""
    AtB = A.T @ B  # stacked matmul: ~5× a 3-index einsum's loops on (2048, 11, 2)
    return AtB, B - A @ AtB


def _angles_of(AtB, Bp):
    """:func:`_max_principal_angles` from :func:`_angle_products`, shape (K,)."""
    sigma = np.linalg.svd(AtB, compute_uv=False)
    mu = np.arcsin(np.clip(np.linalg.svd(Bp, compute_uv=False), -1.0, 1.0))
    theta = np.where(sigma**2 >= 0.5, mu, np.arccos(np.clip(sigma[:, ::-1], -1.0, 1.0)))
    return theta.max(axis=1)


#: Relative margin of :func:`_max_principal_angle`'s selection, far above the rounding of
#: a Frobenius norm and of a singular value (a few ε = 2.2e-16 relative each).
_ANGLE_MARGIN = 1e-8


def _max_principal_angle(A, B) -> float:
    """``_max_principal_angles(A, B).max()``, the same value to the last bit, with the SVDs
    only at the instants where the maximum can be.

    With Bp = B − A AᵀB (orthonormal A, B of u columns), the sines of the angles are the
    singular values of Bp, so ‖Bp‖_F/√u ≤ sin θ_max = ‖Bp‖₂ ≤ ‖Bp‖_F. Where ‖Bp‖²_F ≤ 0.4
    every cosine σ² = 1 − sin² ≥ 0.6 (the sine branch of :func:`_angles_of`, θ_max =
    arcsin ‖Bp‖₂); such an instant cannot hold the maximum when its ‖Bp‖_F is below
    max_k ‖Bp_k‖_F / √u (less :data:`_ANGLE_MARGIN`, for the rounding of both sides).
    The others (the candidates, a few per batch where all angles are round-off, measured
    3 of 2048) take :func:`_angles_of` on the same products, matrix by matrix as before.
    """
    AtB, Bp = _angle_products(A, B)
    f = np.sqrt(np.einsum("kiv,kiv->k", Bp, Bp))
    thr = f.max() / np.sqrt(B.shape[2]) * (1.0 - _ANGLE_MARGIN)
    cand = ~(f < thr) | (f * f > 0.4)  # a NaN stays a candidate (the maximum is NaN)
    return float(_angles_of(AtB[cand], Bp[cand]).max())


class _NullTracker:
    """The null spaces along a run, batch by batch: their dimensions, the first one and
    the largest principal angles to it and to SPEC §8's span."""

    def __init__(self, spec):
        self.spec, self.ref, self.dims, self.seen = spec, None, set(), False
        self.angle_ref, self.angle_spec = 0.0, 0.0

    def add(self, nulls: dict, n_items: int) -> None:
        """One batch of :func:`_batched_rank`'s ``nulls`` (``n_items`` instants)."""
        if n_items > sum(idx.size for idx, _ in nulls.values()):
            self.dims.add(0)  # some instants of full rank
        self.dims.update(Q.shape[2] for _, Q in nulls.values())
        if not self.seen:  # the reference: the null space at the first instant
            self.ref = next((Q[0] for idx, Q in nulls.values() if idx[0] == 0), None)
            self.seen = True
        if self.ref is None or len(self.dims) > 1:
            return
        for _, Q in nulls.values():
            self.angle_ref = max(self.angle_ref, _max_principal_angle(self.ref, Q))
            if self.spec is not None and Q.shape[2] == self.spec.shape[1]:
                a = _max_principal_angle(self.spec, Q)
                self.angle_spec = max(self.angle_spec, a)


def _summarise(ranks, svs, tracker: _NullTracker, tol, extra, names) -> dict:
    """One section of :func:`analyse_observability`'s report from the per-instant ranks,
    singular values (arrays) and the null spaces' :class:`_NullTracker`."""
    ranks = np.asarray(ranks)
    sec = {
        "rel_tol": tol,
        "rank_min": int(ranks.min()),
        "rank_max": int(ranks.max()),
        "rank_mode": int(np.bincount(ranks).argmax()),
        "fraction_rank_mode": float(np.mean(ranks == np.bincount(ranks).argmax())),
        "singular_values_median": np.median(np.asarray(svs), axis=0).tolist(),
        "singular_values_min": np.min(np.asarray(svs), axis=0).tolist(),
        **extra,
    }
    ref = tracker.ref
    if len(tracker.dims) == 1 and ref is not None:
        sec["null_space_basis"] = ref.T.tolist()
        sec["null_space_readable"] = [describe_vector(v, names) for v in ref.T] if names else None
        sec["null_space_max_angle_over_time_rad"] = tracker.angle_ref
        spec = tracker.spec
        if spec is not None and ref.shape[1] == spec.shape[1]:
            sec["null_space_angle_to_spec_rad"] = tracker.angle_spec
    return sec


def _recursion_section(t, A_seq, C, n_blocks, scale, tol, names, spec, every: int = 1) -> dict:
    """The ``recursion`` section: rank of the block-normalised observability matrix
    (51)–(53) at every instant but the one-sided ends of the finite differences,
    batch by batch (each batch's recursion, compiled, with a margin of p samples each
    side, so its finite differences are those of the whole run; the same recursion as
    :func:`observability_matrix`, the reference the tests hold it to). The reported
    null-space basis, at the first instant, comes from numpy's SVD (``stacked_svd``), as
    before :func:`_right_svd` served the others."""
    n = A_seq.shape[1]
    p = n if n_blocks is None else int(n_blocks)
    # the ends of np.gradient are one-sided; skip the p outermost samples each side
    idx = np.arange(p, t.size - p) if t.size > 2 * p + 2 else np.arange(t.size)
    idx = idx[:: max(1, int(every))]
    ranks, svs, tracker = [], [], _NullTracker(spec)
    dx, Cc = _uniform_step(t), np.ascontiguousarray(C, dtype=float)
    for lo in range(0, idx.size, _CHUNK):
        part = idx[lo : lo + _CHUNK]
        a, b = max(0, part[0] - p - 1), min(t.size, part[-1] + p + 2)
        Qo = np.empty((b - a, p, C.shape[0], n))
        _recursion_blocks(t[a:b], np.ascontiguousarray(A_seq[a:b]), Cc, p, dx, Qo)
        Qo = Qo[part - a]
        # normalise each block: growth through the finite differences is not information
        norms = np.linalg.norm(Qo, axis=(2, 3), keepdims=True)
        Qn = (Qo / np.where(norms > 0, norms, 1.0)).reshape(part.size, -1, n)
        if lo == 0:  # the reported basis (the reference of the angles) by numpy's SVD
            tracker.add(_batched_rank(Qn[:1], scale, tol, False, stacked_svd=True)[2], 1)
        r, sv, nulls = _batched_rank(Qn, scale, tol, gram=False)
        ranks.append(r)
        svs.append(sv)
        tracker.add(nulls, part.size)
    extra = {"n_blocks": int(p), "n_instants": int(idx.size)}
    if every > 1:
        extra["every"] = int(every)
    return _summarise(np.concatenate(ranks), np.concatenate(svs), tracker, tol, extra, names)


def _gramian_section(t, F_seq, C, r_diag, scale, tol, window, stride, names, spec) -> dict:
    """The ``gramian`` section: rank of the windowed observability Gramians of the
    filter's transition matrices ``F_seq`` (weights 1/r_diag, default ones)."""
    rd = np.ones(C.shape[0]) if r_diag is None else np.asarray(r_diag, float)
    w = int(min(window, t.size))
    starts, W = windowed_gramians(F_seq, C, rd, w, stride)
    ranks, svs, tracker = [], [], _NullTracker(spec)
    for lo in range(0, starts.size, _CHUNK):
        r, sv, nulls = _batched_rank(W[lo : lo + _CHUNK], scale, tol, gram=True)
        ranks.append(r)
        svs.append(sv)
        tracker.add(nulls, r.size)
    extra = {
        "window_samples": w,
        "window_s": float(t[w - 1] - t[0]),
        "n_windows": int(starts.size),
    }
    return _summarise(np.concatenate(ranks), np.concatenate(svs), tracker, tol, extra, names)


def analyse_observability(
    t,
    A_seq,
    C,
    F_seq=None,
    r_diag=None,
    scale=None,
    n_blocks: int | None = None,
    rel_tol_recursion: float = 1e-8,
    rel_tol_gramian: float = 1e-7,
    window: int = 50,
    stride: int = 10,
    state_names=None,
    recursion_every: int = 1,
) -> dict:
    """Rank, singular values and unobservable directions of the error model along a run.

    Parameters
    ----------
    t : array_like, shape (N,)
    A_seq : array_like, shape (N, n, n)
    C : array_like, shape (m, n)
    F_seq : array_like, shape (N−1, n, n), optional
        The filter's transition matrices; enables the windowed Gramian.
    r_diag : array_like, shape (m,), optional
        Measurement variances for the Gramian's weights (default ones).
    scale : array_like, shape (n,), optional
        State scale D (typical error magnitudes, the units of the singular values).
    n_blocks : int, optional
        Blocks of the recursion (default n).
    rel_tol_recursion, rel_tol_gramian : float
        Relative rank tolerances (on singular values; for the Gramian on the square
        roots of its eigenvalues).
    window, stride : int
        Gramian window length and spacing [samples].
    state_names : sequence of str, optional
        Names of the n states (default: the paper's 11 when n = 11), for the readable
        unobservable directions.
    recursion_every : int
        Evaluate the recursion's rank at every ``recursion_every``-th instant (default
        every instant). Its SVD per instant is the analysis's main cost on long logs
        (one dgesvd, 24–28 µs each measured on this machine while other jobs ran: up to
        ~10 s per hour of a 100 Hz log); a rank drop shorter than ``recursion_every``
        samples can then be missed.

    Returns
    -------
    dict
        JSON-able report: ``recursion`` and ``gramian`` sections (rank min/max, the
        median singular values, the null space basis at the first instant and its
        readable form, the largest principal angle between null spaces over time and
        the one to SPEC §8's span) and ``structural_null_space_ok``.
    """
    t = np.asarray(t, float)
    A_seq = np.asarray(A_seq, float)
    C = np.asarray(C, float)
    n = A_seq.shape[1]
    names = tuple(state_names) if state_names is not None else None
    if names is None and n == N_STATES:
        names = STATE_NAMES
    paper_like = names is not None and names[:N_STATES] == STATE_NAMES
    spec = spec_null_space(n) if paper_like else None
    rep: dict = {"n_states": int(n), "state_names": list(names) if names else None}

    rep["recursion"] = _recursion_section(
        t, A_seq, C, n_blocks, scale, rel_tol_recursion, names, spec, recursion_every
    )
    if F_seq is not None:
        rep["gramian"] = _gramian_section(
            t, F_seq, C, r_diag, scale, rel_tol_gramian, window, stride, names, spec
        )
    if spec is not None:
        # exact structural check: A spec = 0 and C spec = 0 at every instant
        rep["structural_null_space_ok"] = bool(
            np.max(np.abs(A_seq @ spec)) == 0.0 and np.max(np.abs(C @ spec)) == 0.0
        )
    return rep
