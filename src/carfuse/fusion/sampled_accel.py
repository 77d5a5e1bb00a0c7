r"""The accelerometer's white noise as it is *sampled* and integrated (issue 17).

Why. The mechanisation (21), (30)–(31) integrates the samples :math:`a_{m,k}` of the
specific force. The error model (49) of SPEC §7 lets the white part of
:math:`δa` drive δV as *continuous* white noise of PSD :math:`rT` (r: its variance per
sample, T the sample time), so over one step the model gives δV an increment of
variance :math:`rT^2` that is independent of every other step's. The trapezoid (and,
to first order, the spline: see *Scope*) instead puts each sample's noise
:math:`n_k` into two consecutive increments,

.. math::

    δV_{k+1} = δV_k + \tfrac{h}{2}(w_k + w_{k+1}) + …, \qquad
    δX_{a,k+1} = δX_{a,k} + h\,δV_k + \tfrac{h^2}{4}(w_k + w_{k+1}) + …        (S1)

with :math:`w_k = R(θ_{c,k})\,n_k` the sample's noise rotated to the navigation frame
by the heading of (21) (:math:`h = t_{k+1} − t_k`; "…" the deterministic parts of
(28)–(31): the bias and compass-error columns, unchanged). The velocity noise is a
moving average MA(1), not white: its one-step variance is :math:`rh^2/2`, half the
continuous model's, and consecutive increments are correlated (+½).

The exact discrete model. Carry the current sample's noise as two extra states
:math:`w = (w_x, w_y)` (``dw_xa``, ``dw_ya``: an AR(1) with a = 0 between samples, as
the tachometer's :math:`d_k` of ``tach_model: ar1_linear``). Over the interval
:math:`[t_k, t_{k+1}]` the fresh sample :math:`w_{k+1}` is the process noise and (S1)
becomes, on the accelerometer block (δX_a, δY_a; δV_x, δV_y; w_x, w_y):

.. math::

    F_k = F^{(14)}_k + \begin{bmatrix} 0 & 0 & \tfrac{h^2}{4} I \\ 0 & 0 & \tfrac{h}{2} I
          \\ 0 & 0 & -I \end{bmatrix}\ \text{(columns of } w\text{)}, \qquad
    Q_k = Q^{(14)}_k + g g^T ⊗ W_{k+1},\quad g = (\tfrac{h^2}{4}, \tfrac{h}{2}, 1)  (S2)

where :math:`F^{(14)}, Q^{(14)}` are the closed-form discretisation of (13)–(14)
(:mod:`carfuse.fusion.closed_form`) of the 13-state model with *no* continuous white
acceleration (Σ₁'s δV entries 0; the w states have no entry of A, so
:math:`F^{(14)}` is the identity on them and the −I makes :math:`F[w, w] = 0`), and
:math:`W_k = R(θ_{c,k})\,\mathrm{diag}(r_x, r_y)\,R(θ_{c,k})^T`. The prior of w is
:math:`W_0` (the first sample's noise, not yet integrated, independent of the rest).
The position rows (46)–(47) then see δX_a exactly: no sampling jitter term
(:func:`carfuse.fusion.derived_noise.accel_white_position_var`) belongs in their R₂,
which is the regulariser ``r_position_m``² alone.

Scope. (S1) is exact for ``accel_method: trapezoid``. The default spline
(:mod:`carfuse.fusion.navigation`) integrates the not-a-knot cubic spline through the
samples; in the interior its one-step weights on :math:`n_{k+j}` are (measured,
``tests/test_fusion_sampled_accel.py``) :math:`h(0.567, 0.567)` on :math:`j = 0, 1`
and :math:`−0.085 h` on :math:`j = −1, 2`, decaying by the factor −0.268 (the spline's
pole :math:`−2 + \sqrt3`): its frequency response is the trapezoid's times
:math:`(5 + \cos ω)/(4 + 2\cos ω)`, 1 at ω = 0 and larger above. (S2) is then the
second-order-accurate model of the spline's noise (exact at low frequency), not an
exact one.
"""

from __future__ import annotations

import numpy as np

from carfuse.fusion.errors import FusionInputError

__all__ = ["rotated_white", "sampled_accel_block", "sampled_prior"]


def rotated_white(theta_c, r_xy) -> np.ndarray:
    """Covariance :math:`W = R(θ)\\,\\mathrm{diag}(r_x, r_y)\\,R(θ)^T` per sample, (N, 2, 2).

    Parameters
    ----------
    theta_c : array_like, shape (N,)
        The heading the mechanisation (21) rotated by [rad].
    r_xy : (float, float)
        White variance per sample of the body x and y accelerometer [(m/s²)²].
    """
    th = np.atleast_1d(np.asarray(theta_c, float))
    rx, ry = (float(v) for v in r_xy)
    if not (np.isfinite(rx) and np.isfinite(ry) and rx >= 0.0 and ry >= 0.0):
        raise FusionInputError(f"sampled accelerometer noise: r_xy must be finite, >= 0: {r_xy!r}")
    c, s = np.cos(th), np.sin(th)
    W = np.empty((th.size, 2, 2))
    W[:, 0, 0] = c * c * rx + s * s * ry
    W[:, 1, 1] = s * s * rx + c * c * ry
    W[:, 0, 1] = W[:, 1, 0] = c * s * (rx - ry)
    return W


def sampled_accel_block(F, Q, t, theta_c, r_xy, ipos=(4, 5), ivel=(6, 7), iw=(11, 12)):
    """Write the sampled accelerometer noise (S2) into F, Q (in place; returned).

    Parameters
    ----------
    F, Q : ndarray, shape (N−1, n, n)
        The closed-form discretisation of the model with the w states and without the
        continuous white acceleration (module docstring).
    t : array_like, shape (N,)
        Sample times [s].
    theta_c : array_like, shape (N,)
        Heading of the mechanisation (21) [rad].
    r_xy : (float, float)
        White variance per sample of the two body axes [(m/s²)²].
    ipos, ivel, iw : pairs of int
        Indices of δX_a, δY_a; δV_x, δV_y; w_x, w_y.

    Returns
    -------
    F, Q
    """
    h = np.diff(np.asarray(t, float))
    if F.shape[0] != h.size or Q.shape != F.shape:
        raise FusionInputError(
            f"sampled accelerometer noise: F, Q must have {h.size} intervals, got "
            f"{F.shape[0]} and {Q.shape[0]}"
        )
    ip, iv, ww = list(ipos), list(ivel), list(iw)
    W = rotated_white(theta_c, r_xy)[1:]  # the fresh sample w_{k+1} of each interval
    F[:, ww, :] = 0.0  # w_{k+1} is new: nothing of the old state carries over
    for a, b in zip(iv, ww, strict=True):
        F[:, a, b] = 0.5 * h  # (S1) δV gets h/2 w_k
    for a, b in zip(ip, ww, strict=True):
        F[:, a, b] = 0.25 * h * h  # (S1) δX_a gets h²/4 w_k
    blk = ip + iv + ww
    g = np.stack([0.25 * h * h, 0.5 * h, np.ones_like(h)], axis=1)  # (N−1, 3)
    G = np.einsum("ka,kb->kab", g, g)  # g gᵀ per interval
    Q[np.ix_(np.arange(h.size), blk, blk)] += np.einsum("kab,kij->kaibj", G, W).reshape(
        h.size, 6, 6
    )
    return F, Q


def sampled_prior(P0: np.ndarray, theta_c0: float, r_xy, iw=(11, 12)) -> np.ndarray:
    """P₀ with the first sample's noise :math:`W_0` on the w states (a copy), (n, n)."""
    P = np.array(P0, dtype=float)
    ww = list(iw)
    P[ww, :] = 0.0
    P[:, ww] = 0.0
    P[np.ix_(ww, ww)] = rotated_white([theta_c0], r_xy)[0]
    return P
