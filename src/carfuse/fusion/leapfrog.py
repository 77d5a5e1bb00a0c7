r"""The accelerometer mechanisation by leapfrog, and its exact discrete error model.

Why (issue 17). The mechanisation (21) integrates *samples* of a noisy specific
force. Integrated by the trapezoid (or the spline, which treats noise almost the same
way), each sample's white noise :math:`n_k` enters two consecutive velocity
increments, :math:`δV_{k+1} − δV_k = \tfrac{T}{2}(n_k + n_{k+1})`: the process noise
of the velocity is a moving average, not white, and the error model (49) that drives
δV by continuous white noise of PSD :math:`rT` is pessimistic at every frequency but
zero (one-step residual 0.57 of what it assumes; the Monte-Carlo NEES below its χ²
band two thirds of the time). No one-state-per-axis continuous model reproduces a
moving average; a scheme in which each sample enters once does.

Leapfrog (Störmer–Verlet, second order like the trapezoid). The velocity lives at the
midpoints between samples:

.. math::

    V_{k+\frac12} = V_{k-\frac12} + τ_k\, R(θ_{c,k})\, a_{m,k}, \qquad
    X_{k+1} = X_k + T_k\, V_{k+\frac12}

with :math:`T_k = t_{k+1} − t_k`, :math:`τ_k = (T_{k−1} + T_k)/2`
(:math:`τ_0 = T_0/2`, :math:`V_{-\frac12} = V_0`). The error state δV at filter time
:math:`t_k` is :math:`δV_{k−\frac12}`, the velocity the next position step does *not*
yet use, so the sample noise of step k enters once, and the step is exactly linear:

.. math::

    δV_{k+\frac12} = δV_{k-\frac12} + τ_k (J_k\, δx_k + w_k), \qquad
    δX_{a,k+1} = δX_{a,k} + T_k\, δV_{k+\frac12}

where :math:`J_k` are the rows (28)–(29) of A at :math:`t_k` (the accelerometer error
states δa and the compass error δθ_c, rotated) and :math:`w_k = R(θ_{c,k}) n_k` has
covariance :math:`W_k = R\,\mathrm{diag}(r_x, r_y)\,R^T`. Hence the block of the
accelerometer's position and velocity in :math:`F_k` and :math:`Q_k`:

.. math::

    F_{V,\cdot} = e_V + τ_k J_k, \quad F_{X_a,\cdot} = e_{X_a} + T_k F_{V,\cdot}, \qquad
    Q = \begin{bmatrix} T_k^2 τ_k^2 & T_k τ_k^2 \\ T_k τ_k^2 & τ_k^2 \end{bmatrix} ⊗ W_k

and no cross-covariance with the other states (their noise during the step reaches
the accelerometer block only at the next sample). :func:`accel_block` writes this
block into the F, Q of the continuous model's discretisation; the rest is unchanged.
The position measurements (46)–(47) then see δX_a itself: no sampling jitter is added
to their R (:meth:`carfuse.fusion.noise_model.NoiseModel.position_meas_var`).

What it gains, and why it is not the default (``fusion.estimators_config.accel_method``;
measured on the ``paper`` scenario, 100 Monte-Carlo runs of kf_full, the default
settings otherwise; ``/tmp``-free: ``tests/test_fusion_leapfrog.py`` checks the model):

==========================  ============  ============
run-averaged, per instant    spline (def.)  leapfrog
==========================  ============  ============
ANIS mean (3 expected)       2.69          3.08
ANIS in its 95 % band        0.75          0.93
ANEES mean, k ≥ 10 (4)       3.37          149
ANEES in its 95 % band       0.32          0.00
==========================  ============  ============

The innovations become consistent: the noise model is now exact. The NEES does not,
because the truth is shared by the runs, so whatever the navigation gets wrong with
*no* noise is the same bias in every run, and the position differences y₁, y₂ are
known to the filter to ``r_position_m`` = 1e-7 m. With every sensor noise off the
per-step residual of the true error against ``F_k`` is, in the precisely known
combination δV_a − (odometry velocity error), 4.8e-6 m per step (4.2e-6 m of it the
odometry's linear tachometer interpolation, see :func:`dead_reckon_odometry`), and
4.3e-5 m/s per step in δV (92 % of its sum of squares in 5 % of the steps: the kinks of
the sawtooth's specific force, which no scheme on 48 ms samples integrates exactly:
the leapfrog's local error is :math:`T^3 \ddot a/12`). The spline's moving-average
noise and its R jitter term (rT⁴/16) happened to mask that bias. A consistent NEES needs
those deterministic errors far below the filter's σ in that combination (≈2e-6 m/s),
i.e. band-limited (Δv-integrating) accelerometer samples or a faster rate, not a
different noise model.
"""

from __future__ import annotations

import numpy as np

from carfuse.fusion.errors import FusionInputError

__all__ = ["leapfrog_weights", "leapfrog_mechanise", "accel_block"]


def leapfrog_weights(t) -> np.ndarray:
    """Velocity-step weights :math:`τ_k` of the leapfrog, shape (N,) [s].

    :math:`τ_0 = T_0/2`, :math:`τ_k = (T_{k−1} + T_k)/2`; the last entry (no step
    follows) is :math:`T_{N−2}/2`.

    Examples
    --------
    >>> leapfrog_weights([0.0, 0.1, 0.3, 0.4]).round(3).tolist()
    [0.05, 0.15, 0.15, 0.05]
    """
    t = np.asarray(t, float)
    if t.size < 2:
        raise FusionInputError(f"leapfrog: needs at least 2 samples, got {t.size}")
    h = np.diff(t)
    tau = np.empty(t.size)
    tau[0] = 0.5 * h[0]
    tau[1:-1] = 0.5 * (h[:-1] + h[1:])
    tau[-1] = 0.5 * h[-1]
    return tau


def leapfrog_mechanise(t, anx, any_, pos0, vel0):
    """Navigation-frame specific force → X_a, Y_a and the staggered velocity.

    Parameters
    ----------
    t : ndarray, shape (N,)
    anx, any_ : ndarray, shape (N,)
        :math:`R(θ_c) a_m` (21) at the samples [m/s²].
    pos0, vel0 : initial position [m] and velocity [m/s].

    Returns
    -------
    X_a, Y_a, V_xa, V_ya : ndarray, shape (N,)
        ``V[k]`` is :math:`V_{k−½}` (``V[0] = vel0``): the velocity over
        :math:`[t_{k−1}, t_k]` (module docstring).
    """
    h = np.diff(t)
    tau = leapfrog_weights(t)
    out = []
    for a, p0, v0 in ((anx, pos0[0], vel0[0]), (any_, pos0[1], vel0[1])):
        v = v0 + np.concatenate([[0.0], np.cumsum(tau[:-1] * a[:-1])])
        out.append((p0 + np.concatenate([[0.0], np.cumsum(h * v[1:])]), v))
    (x, vx), (y, vy) = out
    return x, y, vx, vy


def accel_block(F, Q, t, A, theta_c, r_xy, ipos=(4, 5), ivel=(6, 7)):
    """Write the leapfrog's exact accelerometer block into F, Q (in place; returned).

    Parameters
    ----------
    F, Q : ndarray, shape (N−1, n, n)
        The continuous model's discretisation
        (:func:`carfuse.fusion.cdkf.discretize_error_model_sequence`).
    t : ndarray, shape (N,)
    A : ndarray, shape (N, n, n)
        A(t_k) at the samples (its δV rows are the :math:`J_k` of the docstring).
    theta_c : ndarray, shape (N,)
        The heading the mechanisation rotated by [rad].
    r_xy : (float, float)
        White variance per sample of the body x and y accelerometer [(m/s²)²].
    ipos, ivel : indices of δX_a, δY_a and δV_xa, δV_ya.

    Returns
    -------
    F, Q
    """
    h = np.diff(np.asarray(t, float))
    tau = leapfrog_weights(t)[:-1]
    ip, iv = list(ipos), list(ivel)
    blk = ip + iv
    n = F.shape[1]
    eye = np.eye(n)
    FV = eye[iv][None] + tau[:, None, None] * A[:-1][:, iv, :]  # (N−1, 2, n)
    F[:, iv, :] = FV
    F[:, ip, :] = eye[ip][None] + h[:, None, None] * FV
    c, s = np.cos(theta_c[:-1]), np.sin(theta_c[:-1])
    rx, ry = float(r_xy[0]), float(r_xy[1])
    W = np.empty((h.size, 2, 2))
    W[:, 0, 0] = c * c * rx + s * s * ry
    W[:, 1, 1] = s * s * rx + c * c * ry
    W[:, 0, 1] = W[:, 1, 0] = c * s * (rx - ry)
    Q[:, blk, :] = 0.0
    Q[:, :, blk] = 0.0
    k = np.arange(h.size)
    gain = {"pos": (ip, h * tau), "vel": (iv, tau)}  # how w_k enters δX_a and δV
    for a, ga in gain.values():
        for b, gb in gain.values():
            Q[np.ix_(k, a, b)] = (ga * gb)[:, None, None] * W
    return F, Q
