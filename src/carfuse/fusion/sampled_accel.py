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

The spline. The default mechanisation (:mod:`carfuse.fusion.navigation`) integrates
the not-a-knot cubic spline through the samples. In the interior (uniform h) the
spline's integral over a step is :math:`\tfrac{h}{2}(n_k + n_{k+1}) − \tfrac{h^3}{24}
(M_k + M_{k+1})` and its weighted integral :math:`∫(t_{k+1} − t)\,s\,dt = h^2(\tfrac{n_k}{3}
+ \tfrac{n_{k+1}}{6}) − \tfrac{h^4}{6}(\tfrac{2}{15} M_k + \tfrac{7}{60} M_{k+1})`, with the
spline's second derivatives :math:`M_{k−1} + 4M_k + M_{k+1} = \tfrac{6}{h^2}(n_{k−1} − 2n_k
+ n_{k+1})`: M depends on *future* samples (two-sided, ratio
:math:`ρ = \sqrt3 − 2`), so no causal model in :math:`n` exists. The frequency response
of the velocity step is the trapezoid's times :math:`(5 + \cos ω)/(4 + 2\cos ω)` (1 at
ω = 0, 2 at ω = π; one-step variance 0.658 r h² against the trapezoid's 0.5). But the
filter needs only the joint second-order statistics: with the causal all-pass
:math:`A(q) = (q − ρ)/(1 − ρq)` (q the delay) the pair :math:`(n, M) = (A, GA)\,ε`, ε white
of the same covariance, has exactly the distribution of the spline's, and
:math:`GA = c\,(1 − q)^2/(1 − ρq)^2`, :math:`c = 6|ρ|/h^2`, is causal. Hence the states
:math:`ω_k = (u_k, u_{k−1}, u_{k−2})` per axis with

.. math::

    u_{k+1} = 2ρ\,u_k − ρ^2 u_{k−1} + ε_{k+1},\qquad
    n_k = −ρ u_k + (1 + ρ^2) u_{k−1} − ρ u_{k−2},\qquad
    M_k = c\,(u_k − 2u_{k−1} + u_{k−2})                                      (S3)

and the step's δV and δX_a increments are the linear forms of :math:`(ω_k, ω_{k+1})`
above (:func:`kernel`); the prior of ω is its stationary covariance ⊗ W₀. It is exact
for the interior of a uniformly sampled log (the not-a-knot ends differ over the first
and last few samples, by 0.27 per sample; non-uniform steps use the step's own h);
:func:`kernel` with ``"trapezoid"`` is (S2) itself (one state per axis, :math:`u = n`).

What it gains, and why it is not the default (issue 17; the ``paper`` scenario, 100
Monte-Carlo runs of the batched shard, base seed 1, the noise stage's sensor models,
``estimators_config`` of ``config/config.yaml`` otherwise; per instant, k = 0…416,
against the two-sided 95 % band of χ²(100·n)/100; NEES on the 4 dof δθ_o, δω₁, δV):

=========================================  ========  ========  ========  =========
``accel_noise``, other settings            ANEES kf  ANEES rts ANIS in   ANIS mean
=========================================  ========  ========  ========  =========
continuous (default)                        0.180     0.077     0.739     2.675
continuous, ``tach_model: continuous``      0.151     0.014     0.585     2.581
sampled (spline kernel (S3))                0.127     0.005     0.813     3.205
sampled, ``tach_model: continuous``         0.799     0.089     0.916     2.874
sampled, tach continuous, ``split``         0.300     0.024     0.909     2.907
sampled, trapezoid, tach continuous         0.005     0.000     0.847     2.973
trapezoid kernel (S2) on the spline         0.002     0.000     0.000     18.72
sampled, ``tach_model: sampled`` (before)   0.156     0.000     0.700     3.316
sampled, ``tach_model: sampled`` (now)      0.655     0.038     0.945     3.022
… and ``relinearise_at: smoothed``          0.794     0.065     0.945     3.000
sampled, tach cont., ``relinearise_at:``
``smoothed`` (tol 0.1 or 0.01: the same)    0.875     0.276     0.904     2.844
… ``relinearise_at: likelihood``            0.871     0.249     0.902     2.841
… ``linearisation: navigation``             0.031     0.000     0.612     3.358
… ``average_A: false``                      0.005     0.000     0.118     4.441
continuous, ``relinearise_at: smoothed``    0.173     0.072     0.736     2.675
=========================================  ========  ========  ========  =========

(``benchmarks/bench_mc_consistency.py`` prints these rows.) Once the noise is modelled
exactly, the linearisation point is what decides: A along the navigation (the
paper's) leaves the ANEES median at 42, the midpoint at the filtered estimate 4.16,
at the smoothed one 3.93 (kf_full; rts 5.02 against the band [3.46, 4.57]). Its
per-direction z² (30 runs): kf_full [1.14, 1.02, 1.06, 0.65], rts [1.72, 1.06,
1.19, 0.57] (smallest variance first; 0.65/0.57 is δω₁).

``tach_model: sampled`` treats the tachometer the same way (:func:`sampled_tach_block`:
the AR(1) samples through the odometry's spline, exact against a brute-force
Monte-Carlo for constant coefficients). It was *worse* than the continuous model
(row "before") because the coefficients (40)–(42) are not constant over a step: the
odometry is linear in ω, so the tachometer error moves the heading by exactly
∫A₃₄(τ)S[d](τ)dτ, and with A₃₄ (the steering) and A₁₄ (the heading) varying within the
0.048 s step, the averaged forms Ā∫S[d] leave a per-step residual of 9e-7 rad and
1e-6 m (measured along the ``paper`` path in the linear regime), 10× the y₁, y₂
regulariser 1e-7 m: the filter trusted a propagation that was wrong in exactly the
combination y₁, y₂ pin down. :func:`tach_step_deviation` writes the missing weights of
(n_k, n_{k+1}, M_k, M_{k+1}) into the block (heading residual 8000× smaller, X/Y 10×;
the test ``test_tach_step_deviation_*``), which gives the rows "now": the innovations
are consistent (per-row z² 0.99, 1.00, 1.00; NIS mean 3.01, 10 runs), ANIS in band
0.945. What is left is over-confidence in the states (15 runs: kf_full diag z²
δθ_o 1.33, δω₁ 1.05, δV 1.23; rts per-direction [4.7, 1.1, 1.7, 1.2], ANEES median 15.7):
the smoother carries information through the dynamics in the direction y₁, y₂ pin
down to 1e-7 m, so every per-step model error above that size shows there first. One
is the closed form's Ā₁₃h on the heading column (:func:`heading_column_deviation`,
the rest of the X/Y residual, 10× smaller with it); written in it moved kf_full's
median 4.61 → 4.72 and rts 15.7 → 13.9 (15 runs), so it is not used; the product terms
δω₁·δθ_o of (40)–(41) (std ∂²Ẋ/∂ω∂θ·h·(P_ωω P_θθ + P_ωθ²)^½ at the filter's own P:
median 4.7e-8 m per step, p90 7e-8, one run; time-correlated) are the next
candidate. The redundant fourth tachometer state (δω₁ beside v_k, v_{k−1},
v_{k−2}) made P exactly singular; it is gone (:func:`_tach_basis`), which changed no
number (the smoother's pseudo-inverse had handled it).

The noise model is right: with the spline's kernel the smallest-variance NEES
direction (δθ_o with δV, the one y₁, y₂ pin down) goes from z² = 0.51 (the continuous
model 2× pessimistic) to 1.32, and the innovations become consistent, but only with
the tachometer spline-interpolated (``tach_model: continuous``): with ``ar1_linear``
the odometry's linear-interpolation integration error (≈4e-6 m per step, see
:mod:`carfuse.fusion.leapfrog`) is larger than what the now exact accelerometer side
leaves in y₁, y₂, so the NIS rises to 3.2. What remains (30 runs, sampled + tach
continuous): kf_full per-direction z² [1.32, 1.03, 1.12, 0.65] (smallest variance
first; 0.65 is δω₁, the continuous tachometer model pessimistic), rts [3.10, 1.04,
1.36, 0.56], ANEES median 4.1 (kf) and 6.1 (rts, over-confident throughout); the
same with every navigation's deterministic integration error (noise-free
navigation minus truth) removed: unchanged (4.12, 6.08), so it is not the
integration error of the mechanisation, nor (table, last row) the tachometer's
sampling. The floors (ANEES in band ≥ 0.9 for kf_full and rts) are not met:
``accel_noise`` stays ``continuous`` by default.

Within a step (``heading_column: exact``; session 7, measured with the filtered
relinearisation by Gauss–Newton, ``config/config.yaml``'s, 100 runs, base seed 1; the
default rows are unchanged by it: 0.177 / 0.072 / 0.739). The weights of
:func:`tach_step_deviation` and :func:`heading_column_deviation` depend on the path
(ω₁, θ_o) they are taken along. Along the navigation's, ω₁ is the *measured* rate,
whose spline carries the tachometer noise's curvature (M_k ~ 6|ρ|σ/h²); A₁₃ = −ω Ẏ/ω is
linear in ω, so the error dynamics' secant needs A₁₃ at the midpoint rate ω_m − δω₁/2,
and the navigation's path puts the product δω₁·δθ_o into the heading column at twice
the secant's weight: on a turning path with the paper's AR(1) error the forms leave
6e-6–8e-6 m per step along the measured path and 3e-8 m along the midpoint one
(``test_within_step_forms_along_the_secant_path_leave_third_order_only``). That is why
the heading column alone, along the navigation, made things worse (above). Along the
linearisation point's path, both written in:

=========================================================  ======  =======  =====  =====
setting (all ``accel_noise: sampled``), 100 runs            kf      rts      ANIS   s/run
=========================================================  ======  =======  =====  =====
tach continuous                                             0.847   0.101    0.911  0.77
tach continuous, smoothed                                   0.878   0.273    0.904  0.58
tach sampled, smoothed                                      0.794   0.065    0.945  1.07
tach sampled, smoothed, ``heading_column: exact``           0.918   0.204    0.942  0.90
… base seed 2                                               0.914   0.118    0.947  1.95
tach continuous, smoothed, ``heading_column: exact``        0.614   0.060    0.902  0.27
tach sampled, smoothed, exact, ``linearisation_noise:``
``derived``                                                 0.938   0.827    0.952  1.33
… base seed 2                                               0.945   0.748    0.947  1.10
… base seed 1, the unit-free RTS gain (below)               0.573   0.062    0.947  1.41
tach sampled, smoothed, ``derived`` (column averaged)       0.885   0.329    0.954  0.91
tach continuous, smoothed, ``derived``                      0.722   0.767    0.830  0.31
=========================================================  ======  =======  =====  =====

(kf_observable equals kf_full in every row; ``benchmarks/bench_mc_consistency.py
--base-seed N``; s/run is the row's wall time over 100 runs on a loaded 2-core machine,
so only a rough cost.) Every row but the one marked was measured while
:func:`carfuse.fusion.cdkf.rts_smooth` still made its singularity test on the raw P
(the pseudo-inverse at every step of these models, (i) below); with the gain solved on
the correlation matrix, as it is now, the ``derived`` row falls to 0.573 / 0.062 /
0.947: the former smoother's lost direction had hidden the over-confidence that the
derived term appeared to offset, and the smoother and the relinearisation at its
estimate both see it now. With the tachometer continuous the column is worse, since its
δω₁ enters without the within-step weights. Four of issue 17's five floors (ANEES of
kf_full and kf_observable, both ANIS) are met by the ``exact`` rows at both seeds; the
smoother's is not. ``linearisation_noise: derived`` (:mod:`carfuse.fusion.derived_noise`,
(D1)) is the next step of the diagnosis below: the final problem's secant at the
smoothed estimate has an error first order in the estimate's own error, whose variance
it adds to Q of δX_o, δY_o (white per step, from the smoother's covariance); the
smoother's in-band fraction goes 0.204 → 0.827 (0.118 → 0.748), still under 0.9:
treated as independent noise, an error correlated with the estimate's own error makes
the smallest direction pessimistic (z² 0.44, 30 runs; the end of the log 2.6 against
the band's 3.46). Diagnosis
(``benchmarks/diag_consistency.py``, 20–30 runs): (i) the smoother's numerics:
:func:`carfuse.fusion.cdkf.rts_smooth` takes the pseudo-inverse of P_{k+1|k} at all
416 steps (its test λ_min ≤ 1e-12 λ_max is on the raw, mixed-unit P) and hides part
of the over-confidence; with the gain solved on the correlation matrix
(:mod:`carfuse.fusion.rts_reference`) the smallest-direction z² of the fourth row is
5.4 (library 3.2). (ii) With A linearised at the midpoint of the navigation and the
*true* error state (an oracle), the same smoother gives z² 1.32 and ANEES in band 0.80
(library 0.91): what is left is the final problem's linearisation at the smoothed
estimate, whose error is first order in the estimate's error ε (−½H(δ̂)ε of the
secant: the midpoint path's tachometer curvature is that of the estimate, not of the
truth). A Gauss–Newton final pass with the deterministic input integrated by the
trapezoid (as :func:`carfuse.fusion.estimators._gauss_newton_shift`) is worse (z² 37):
its input misses the same within-step curvature. Neither the compass column's
within-step variation (the accelerometer side's twin, exact against the
mechanisation's finite difference: no change, 0.151 → 0.149) nor the compass, the
accelerometer bias or the product terms alone account for it; switching the
tachometer's noise down 10× makes the smoother pessimistic (z² 0.26).
"""

from __future__ import annotations

import numpy as np

from carfuse.fusion.errors import FusionInputError
from carfuse.model.sensor_error import gm_to_ar1

__all__ = [
    "KERNEL_STATES",
    "kernel",
    "rotated_white",
    "sampled_accel_block",
    "sampled_prior",
    "sampled_tach_block",
    "sampled_tach_prior",
    "tach_step_deviation",
    "heading_column_deviation",
]

#: States per axis of each mechanisation's noise kernel.
KERNEL_STATES = {"trapezoid": 1, "spline": 3}
_RHO = np.sqrt(3.0) - 2.0  # the cubic spline's pole


def kernel(kind: str, h: float, pole: float = 0.0):
    """The noise kernel of one step of length h [s] (module docstring).

    ``pole``: the sampled sequence is the AR(1) :math:`d_{k+1} = a\\,d_k + ε` (a = pole;
    0 for white samples) instead of white: its spline kernel (S3) has the AR part
    :math:`(1 − aq)(1 − ρq)^2` (the tachometer of :func:`sampled_tach_block`).

    Returns
    -------
    Fw : ndarray, shape (d, d)
        ω_{k+1} = Fw ω_k + e₁ ε_{k+1}.
    va, vb, xa, xb : ndarray, shape (d,)
        δV_{k+1} − δV_k = vaᵀω_k + vbᵀω_{k+1}; δX_{k+1} − δX_k − h δV_k = xaᵀω_k + xbᵀω_{k+1}
        (the noise parts; per axis).
    """
    if kind == "trapezoid":  # (S1): u = n, white
        one = np.ones(1)
        v, x = 0.5 * h * one, 0.25 * h * h * one
        return np.zeros((1, 1)), v, v.copy(), x, x.copy()
    if kind != "spline":
        raise FusionInputError(f"sampled accelerometer noise: no kernel for {kind!r}")
    r = _RHO
    a = np.array([-r, 1.0 + r * r, -r])  # n_k = aᵀ ω_k (S3)
    b = np.array([1.0, -2.0, 1.0]) * 6.0 * abs(r) / (h * h)  # M_k = bᵀ ω_k
    a1 = float(pole)  # (1 − a q)(1 − 2ρq + ρ²q²): the companion of the three roots
    c = (a1 + 2.0 * r, -(2.0 * a1 * r + r * r), a1 * r * r)
    Fw = np.array([list(c), [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    v = 0.5 * h * a - h**3 / 24.0 * b
    xa = h * h / 3.0 * a - h**4 / 6.0 * (2.0 / 15.0) * b
    xb = h * h / 6.0 * a - h**4 / 6.0 * (7.0 / 60.0) * b
    return Fw, v, v.copy(), xa, xb


def stationary_cov(Fw: np.ndarray) -> np.ndarray:
    """Stationary covariance Π = Fw Π Fwᵀ + e₁e₁ᵀ of the kernel's states (unit ε), (d, d)."""
    d = Fw.shape[0]
    e = np.zeros((d, d))
    e[0, 0] = 1.0
    vec = np.linalg.solve(np.eye(d * d) - np.kron(Fw, Fw), e.reshape(-1))
    return vec.reshape(d, d)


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


def sampled_accel_block(
    F, Q, t, theta_c, r_xy, ipos=(4, 5), ivel=(6, 7), iw=((11,), (12,)), kind="trapezoid"
):
    """Write the sampled accelerometer noise (S2)/(S3) into F, Q (in place; returned).

    Parameters
    ----------
    F, Q : ndarray, shape (N−1, n, n)
        The closed-form discretisation of the model with the kernel's states and without
        the continuous white acceleration (module docstring).
    t : array_like, shape (N,)
        Sample times [s].
    theta_c : array_like, shape (N,)
        Heading of the mechanisation (21) [rad].
    r_xy : (float, float)
        White variance per sample of the two body axes [(m/s²)²].
    ipos, ivel : pairs of int
        Indices of δX_a, δY_a and δV_x, δV_y.
    iw : pair of sequences of int
        The kernel's states of the x and the y axis (``KERNEL_STATES[kind]`` each).
    kind : {"trapezoid", "spline"}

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
    W = rotated_white(theta_c, r_xy)[1:]  # the fresh ε_{k+1} of each interval
    ws = [list(w) for w in iw]
    for k in range(h.size):
        Fw, va, vb, xa, xb = kernel(kind, float(h[k]))
        fv, fx = va + vb @ Fw, xa + xb @ Fw
        g = {}
        for ax in range(2):
            w = ws[ax]
            Fk = F[k]
            Fk[w, :] = 0.0
            Fk[np.ix_(w, w)] = Fw
            Fk[ivel[ax], w] = fv  # δV: vaᵀω_k + vbᵀ(Fw ω_k + e₁ε)
            Fk[ipos[ax], w] = fx
            g[ax] = {ipos[ax]: xb[0], ivel[ax]: vb[0], w[0]: 1.0}  # how ε_{k+1} enters
        for a in range(2):
            for b in range(2):
                for i, gi in g[a].items():
                    for j, gj in g[b].items():
                        Q[k, i, j] += gi * gj * W[k, a, b]
    return F, Q


def sampled_prior(P0: np.ndarray, theta_c0: float, r_xy, iw=((11,), (12,)), kind="trapezoid"):
    """P₀ with the kernel's stationary covariance ⊗ W₀ on its states (a copy), (n, n)."""
    P = np.array(P0, dtype=float)
    ws = [list(w) for w in iw]
    allw = ws[0] + ws[1]
    P[allw, :] = 0.0
    P[:, allw] = 0.0
    Pi = stationary_cov(kernel(kind, 1.0)[0])
    W0 = rotated_white([theta_c0], r_xy)[0]
    for a in range(2):
        for b in range(2):
            P[np.ix_(ws[a], ws[b])] = Pi * W0[a, b]
    return P


def _tach_forms(h, beta, q):
    """The tachometer's kernel over one step in the coordinates z = (δω₁, v_k, v_{k−1})
    (:func:`sampled_tach_block`): Fz, the forms of ∫S[d] and ∫(t_{k+1} − t)S[d] (each as
    (F-row on z, noise gain)), the noise gain g_z of z, and the forms of the step's spline
    values n_k, n_{k+1} and second derivatives M_k, M_{k+1} of d (same layout, under
    ``"n0", "n1", "M0", "M1"``), for its AR(1) at h."""
    a, k2 = gm_to_ar1(beta, q, h)
    k = np.sqrt(k2)
    Fw, va, vb, xa, xb = kernel("spline", h, pole=a)
    T = _tach_basis(k)
    Tinv = np.linalg.inv(T)  # v = T⁻¹ z
    r = _RHO
    an = k * np.array([-r, 1.0 + r * r, -r])  # d_k = aₙᵀ v_k (S3)
    bm = k * np.array([1.0, -2.0, 1.0]) * 6.0 * abs(r) / (h * h)  # M_k = bₘᵀ v_k
    zero = 0.0
    forms = {
        "int": (k * (va + vb @ Fw) @ Tinv, k * vb[0]),
        "int2": (k * (xa + xb @ Fw) @ Tinv, k * xb[0]),
        "n0": (an @ Tinv, zero),
        "n1": (an @ Fw @ Tinv, an[0]),
        "M0": (bm @ Tinv, zero),
        "M1": (bm @ Fw @ Tinv, bm[0]),
    }
    return T @ Fw @ Tinv, forms, T[:, 0]


def _tach_basis(k: float) -> np.ndarray:
    """T with z = T v: z = (d_k, v_k, v_{k−1}), d_k = k aᵀv_k of (S3), (3, 3); invertible
    (the coefficient of v_{k−2} in d_k is −kρ ≠ 0)."""
    r = _RHO
    return np.array([[-k * r, k * (1.0 + r * r), -k * r], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def sampled_tach_block(F, Q, t, coeffs, beta, q, iw_state, iv, rows, dev=None, dF_heading=None):
    """The tachometer's AR(1) samples through the spline (S3), written into F, Q.

    The odometry integrates the spline through the sampled wheel rate, whose error
    :math:`d_k` is the AR(1) (43) at the samples; its causal equivalent (S3) has three
    states v = (v_k, v_{k−1}, v_{k−2}) (:func:`kernel` with the AR(1)'s pole) and
    δω₁ = d_k = k aᵀv_k is their output. The filter carries them in the basis
    z = (δω₁, v_k, v_{k−1}) (:func:`_tach_basis`): δω₁ is itself a coordinate, so the
    covariance has no exactly singular direction (the four states (δω₁, v) would have
    one, δω₁ − k aᵀv ≡ 0, on which the smoother's gain P_{k+1|k}⁻¹ is undefined). With
    A averaged over the step, δθ_o gains :math:`A_{34}∫S[d]`, δX_o (δY_o)
    :math:`A_{14}∫S[d] + A_{13}A_{34}∫(t_{k+1} − t)S[d]` (the paths of (40)–(42)).

    Parameters
    ----------
    F, Q : ndarray, shape (N−1, n, n)
        The closed form with no tachometer noise (Σ₁ of δω₁ zero), in place.
    t : array_like, shape (N,)
    coeffs : ndarray, shape (N−1, 5)
        Per step (A₃₄, A₁₄, A₁₃, A₂₄, A₂₃) as the filter averages them.
    beta, q : float
        The tachometer's Gauss–Markov β [1/s] and PSD [(rad/s)²/s].
    iw_state : int
        Index of δω₁.
    iv : sequence of 2 int
        The kernel's states v_k, v_{k−1}.
    rows : (int, int, int)
        Indices of δX_o, δY_o, δθ_o.
    dev : ndarray, shape (N−1, 3, 4), optional
        The within-step variation of the coefficients (:func:`tach_step_deviation`):
        per step, for δθ_o, δX_o, δY_o, the weights of n_k, n_{k+1}, M_k, M_{k+1} that
        the averaged forms above miss (added to the rows exactly as they are).
    dF_heading : ndarray, shape (N−1, 2), optional
        Added to F[δX_o, δθ_o], F[δY_o, δθ_o] (:func:`heading_column_deviation`).
    """
    h = np.diff(np.asarray(t, float))
    ix, iy, ith = rows
    if dev is not None and np.shape(dev) != (h.size, 3, 4):
        raise FusionInputError(
            f"sampled tachometer: dev must have shape {(h.size, 3, 4)}, got {np.shape(dev)}"
        )
    iz = [int(iw_state), *(int(i) for i in iv)]
    if len(iz) != 3:
        raise FusionInputError(f"sampled tachometer: iv must name 2 states, got {iv!r}")
    for k in range(h.size):
        Fz, fm, gz = _tach_forms(float(h[k]), beta, q)
        a34, a14, a13, a24, a23 = coeffs[k]
        Fk = F[k]
        Fk[[ix, iy, ith], iw_state] = 0.0  # δω₁ enters through the kernel's forms
        Fk[iz, :] = 0.0
        Fk[np.ix_(iz, iz)] = Fz
        g = dict(zip(iz, gz, strict=True))
        for row, c1, c2 in ((ith, a34, 0.0), (ix, a14, a13 * a34), (iy, a24, a23 * a34)):
            Fk[row, iz] += c1 * fm["int"][0] + c2 * fm["int2"][0]
            g[row] = c1 * fm["int"][1] + c2 * fm["int2"][1]
        if dF_heading is not None:
            Fk[ix, ith] += dF_heading[k, 0]
            Fk[iy, ith] += dF_heading[k, 1]
        if dev is not None:
            for row, wk in zip((ith, ix, iy), dev[k], strict=True):
                for wj, key in zip(wk, ("n0", "n1", "M0", "M1"), strict=True):
                    Fk[row, iz] += wj * fm[key][0]
                    g[row] += wj * fm[key][1]
        for i, gi in g.items():
            for j, gj in g.items():
                Q[k, i, j] += gi * gj
    return F, Q


def sampled_tach_prior(P0, beta, q, h, iw_state, iv):
    """P₀ with the stationary z = (δω₁, v_k, v_{k−1}) of :func:`sampled_tach_block`
    (T Π Tᵀ, Π the kernel's stationary covariance; a copy), (n, n)."""
    a, k2 = gm_to_ar1(beta, q, h)
    Fw = kernel("spline", h, pole=a)[0]
    T = _tach_basis(np.sqrt(k2))
    iz = [int(iw_state), *(int(i) for i in iv)]
    P = np.array(P0, dtype=float)
    P[iz, :] = 0.0
    P[:, iz] = 0.0
    P[np.ix_(iz, iz)] = T @ stationary_cov(Fw) @ T.T  # P[δω₁, δω₁]: the AR(1)'s variance
    return P


def tach_step_deviation(t, omega, delta, theta, vehicle, average=True, m=32):
    r"""What the averaged coefficients of :func:`sampled_tach_block` miss within a step.

    The odometry (1)–(3) is linear in ω, so the tachometer error's spline S[d] moves
    the heading by exactly :math:`∫A_{34}(τ)S(τ)dτ` over a step and X_o by
    :math:`∫c_X(τ)S(τ)dτ`, :math:`c_X(τ) = A_{14}(τ) + A_{34}(τ)∫_τ^{t_{k+1}}A_{13}`
    (likewise Y_o with A₂₄, A₂₃), with :math:`A_{34} = ∂θ̇/∂ω`, :math:`A_{14} = ∂Ẋ/∂ω`,
    :math:`A_{13} = ∂Ẋ/∂θ = −Ẏ` along the navigation's path. The block takes them
    constant (Ā: the average of the step's end values, or the start value), i.e.
    :math:`c̄_X(τ) = Ā_{14} + Ā_{13}Ā_{34}(t_{k+1} − τ)`. On the step the spline is
    :math:`S = (1 − s)n_k + s\,n_{k+1} + \tfrac{h^2}{6}[((1 − s)^3 − (1 − s))M_k +
    (s^3 − s)M_{k+1}]`, s = (τ − t_k)/h, so the missed part is the four weights
    :math:`∫(c − c̄)\,b_j\,dτ` of (n_k, n_{k+1}, M_k, M_{k+1}) (Simpson on m
    sub-intervals; the inner integral by the trapezoid on the same grid).

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times [s].
    omega, delta, theta : array_like, shape (N,)
        Measured wheel rate [rad/s], steering angle [rad] and the odometry heading
        [rad] at the samples (spline-interpolated in between, as the navigation does).
    vehicle : VehicleParams
    average : bool
        Whether the block's coefficients are the step's end-value average.
    m : int
        Even number of sub-intervals per step.

    Returns
    -------
    ndarray, shape (N−1, 3, 4)
        Rows δθ_o, δX_o, δY_o; columns n_k, n_{k+1}, M_k, M_{k+1}.
    """
    h, s, simpson, (w, xd1, yd1, a34) = _odometry_subgrid(t, omega, delta, theta, vehicle, m)
    out = np.empty((h.size, 3, 4))
    basis = (1.0 - s, s, h * h / 6.0 * ((1.0 - s) ** 3 - (1.0 - s)), h * h / 6.0 * (s**3 - s))
    for r, (a_w, a_th) in enumerate(((None, None), (xd1, -w * yd1), (yd1, w * xd1))):
        if a_w is None:
            c, cbar = a34, _step_level(a34, average)
        else:
            seg = 0.5 * (a_th[:, 1:] + a_th[:, :-1]) * (h / m)
            inner = np.concatenate([np.cumsum(seg[:, ::-1], 1)[:, ::-1], 0 * seg[:, :1]], 1)
            c = a_w + a34 * inner
            cbar = (
                _step_level(a_w, average)
                + _step_level(a_th, average) * _step_level(a34, average) * (1.0 - s) * h
            )
        for j, b in enumerate(basis):
            out[:, r, j] = np.sum((c - cbar) * b * simpson, axis=1)
    return out


def heading_column_deviation(t, omega, delta, theta, vehicle, average=True, m=32):
    r"""What the closed form's F[δX_o, δθ_o] = Ā₁₃h (F[δY_o, δθ_o] = Ā₂₃h) misses.

    The closed form (13)–(14) with A constant over the step gives δX_o the increment
    Ā₁₃h δθ_o,k from the heading error at the step's start; the odometry integrates
    :math:`∫A_{13}(τ)dτ\,δθ_{o,k}`, A₁₃ = ∂Ẋ/∂θ = −Ẏ along its path (A₂₃ = Ẋ). The
    difference (the trapezoid's error on a turning path, ~h³Y⃛/12 per unit heading
    error) is a deterministic F entry; Simpson on m sub-intervals, the path as
    :func:`tach_step_deviation` interpolates it. Not written into the filter: measured
    (``tach_model: sampled``, 15 runs of ``paper``) it makes the kf_full ANEES median
    worse (4.61 → 4.72; δθ_o's z² 1.33 → 1.48) though the smoother's better (15.7 →
    13.9): some other unmodelled term of the heading path compensates it (issue 17).

    Returns
    -------
    ndarray, shape (N−1, 2)
        Per step, to add to F[δX_o, δθ_o] and F[δY_o, δθ_o] [m/rad].
    """
    h, _, simpson, (w, xd1, yd1, _) = _odometry_subgrid(t, omega, delta, theta, vehicle, m)
    out = np.empty((h.size, 2))
    for j, a in enumerate((-w * yd1, w * xd1)):
        out[:, j] = np.sum(a * simpson, axis=1) - _step_level(a, average)[:, 0] * h[:, 0]
    return out


def _odometry_subgrid(t, omega, delta, theta, vehicle, m):
    """h (N−1, 1), s (1, m+1), Simpson weights (N−1, m+1) [s] and, on the sub-grid,
    ω and the rates per unit ω: ∂Ẋ/∂ω, ∂Ẏ/∂ω, ∂θ̇/∂ω (the navigation's spline path)."""
    from scipy.interpolate import CubicSpline

    from carfuse.model.vehicle import pose_rates

    t = np.asarray(t, float)
    if t.size < 4 or m < 2 or m % 2:
        raise FusionInputError("the odometry sub-grid needs >= 4 samples and an even m >= 2")
    h = np.diff(t)[:, None]
    s = np.linspace(0.0, 1.0, m + 1)[None, :]
    tau = t[:-1, None] + s * h  # (N−1, m+1)
    w = CubicSpline(t, np.asarray(omega, float))(tau)
    xd1, yd1, thd1 = pose_rates(
        vehicle, CubicSpline(t, np.asarray(theta, float))(tau),
        CubicSpline(t, np.asarray(delta, float))(tau), 1.0,
    )  # fmt: skip
    simpson = np.ones(m + 1)
    simpson[1:-1:2], simpson[2:-1:2] = 4.0, 2.0
    simpson = simpson[None, :] * h / (3.0 * m)
    return h, s, simpson, (w, xd1, yd1, thd1 * np.ones_like(tau))


def _step_level(v: np.ndarray, average: bool) -> np.ndarray:
    """The block's constant coefficient of each step from its sub-grid values, (N−1, 1)."""
    return 0.5 * (v[:, :1] + v[:, -1:]) if average else v[:, :1]
