"""The filter and the RTS smoother are consistent on data drawn from their own model.

Issue 17's smoother is over-confident on the ``paper`` Monte-Carlo (per-direction z²
up to 2.6 with ``accel_noise: sampled``, ``tach_model: continuous``; 8 with
``tach_model: sampled``). ``benchmarks/diag_consistency.py --mode selfsim`` shows that
this is not the numerics: on draws from the filter's own discrete model the smoother's
ANEES lies in its band (0.96 of the instants, 100 draws). This test pins that down on
a short kinematic log for the exact sampled model (accelerometer and tachometer kernels:
17 + 2 states, ``tach_model`` sampled) and the best setting's (``continuous``), so a
model error, not the smoother, is what the Monte-Carlo measures.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
from test_fusion_sampled_accel import PAPER_SENSORS, PAPER_T

from carfuse.fusion import estimators as E
from carfuse.fusion.cdkf import KFResult, rts_smooth
from carfuse.fusion.nees_kernel import nees
from carfuse.fusion.noise_model import NoiseModel
from carfuse.fusion.rts_reference import rts_equilibrated
from carfuse.fusion.synthetic import KinematicProfile, kinematic_log
from carfuse.model.vehicle import VehicleParams

T, SENSORS = PAPER_T, PAPER_SENSORS  # the paper's sample time and sensor noise


def _sqrt_psd(A):
    w, V = np.linalg.eigh(0.5 * (A + A.T))
    return V * np.sqrt(np.clip(w, 0.0, None))


@pytest.fixture(
    scope="module",
    params=["continuous", "sampled"],
)
def selfsim_nees(request):
    """``tach_model`` ``request.param``; per draw, the time-mean NEES (k ≥ 10) of kf_full
    and rts and the time-mean z² in the smoother's smallest-variance direction, shape
    (R,) each; the dof; the tachometer model."""
    vp = VehicleParams()
    log = kinematic_log(vp, KinematicProfile(), 8.0, T, SENSORS, seed=3)
    noise = NoiseModel.from_sim_sensors(SENSORS, T, r_position_m=1e-7)
    cfg = E.FusionConfig(
        estimators=("kf_full", "rts"), accel_noise="sampled", tach_model=request.param,
        initial_state="truth", observability=False,
    )  # fmt: skip
    model = E._model_for(log, noise, cfg)
    nav = E._navigate(log, vp, cfg, model)
    problem = E.build_error_problem(nav, vp, noise, cfg, None, model)
    undefined = np.zeros((1, model.n))
    undefined[:, 11:] = np.nan  # the kernel states: no log defines them (the pipeline's 4 dof)
    M = E.nees_coordinates(E._nees_exclusions(cfg, noise, model, undefined), model)
    F, Q = problem.discrete(cfg.average_A)
    LQ, L0 = np.array([_sqrt_psd(q) for q in Q]), _sqrt_psd(problem.P0)
    R = np.broadcast_to(problem.r_diag, problem.Y.shape)
    N, n = problem.Y.shape[0], problem.n
    rng = np.random.default_rng(20261220)
    out = {"kf": [], "rts": [], "rts_small": [], "rts_eq_small": []}
    for _ in range(40):
        x = np.empty((N, n))
        x[0] = problem.x0 + L0 @ rng.standard_normal(n)
        for k in range(N - 1):
            x[k + 1] = F[k] @ x[k] + LQ[k] @ rng.standard_normal(n)
        p = copy.copy(problem)
        p.Y = x @ problem.C.T + np.sqrt(R) * rng.standard_normal(R.shape)
        kf = E.run_full_filter(p, cfg, store=True)
        xs, Ps = rts_smooth(kf)
        for name, (xe, P) in (("kf", (kf.x_filt, kf.P_filt)), ("rts", (xs, Ps))):
            out[name].append(nees((xe - x) @ M, M.T @ P @ M)[0][10:].mean())
        for name, (xe, P) in (("rts_small", (xs, Ps)), ("rts_eq_small", rts_equilibrated(kf))):
            w, V = np.linalg.eigh((M.T @ P @ M)[10:])  # k = 0: P is singular there
            z = np.einsum("kj,kj->k", V[:, :, 0], ((xe - x) @ M)[10:])  # smallest variance
            out[name].append(np.mean(z * z / w[:, 0]))
    return {k: np.asarray(v) for k, v in out.items()}, M.shape[1], request.param


@pytest.mark.parametrize("name", ["kf", "rts"])
def test_own_model_nees_has_its_degrees_of_freedom(selfsim_nees, name):
    """Reference: E[NEES] = dof (4: δθ_o, δω₁, δV) on data from the model itself. The 40
    draws are independent, so their time-means have a standard error estimated from
    their own spread; bound 5 standard errors (the smoother's factor-2 over-confidence
    of the ``paper`` Monte-Carlo would be ~10 of them)."""
    v, dof = selfsim_nees[0][name], selfsim_nees[1]
    assert dof == 4
    se = v.std(ddof=1) / np.sqrt(v.size)
    assert abs(v.mean() - dof) < 5.0 * se, (v.mean(), se)


def test_equilibrated_smoother_smallest_direction_is_consistent(selfsim_nees):
    """Reference: z² = 1 in the smallest-variance direction, as below, for the smoother
    whose gain is solved on the correlation matrix (:mod:`carfuse.fusion.rts_reference`):
    it holds for both tachometer models (measured 0.97 ± 0.03 with ``sampled``, where
    the library smoother gives 0.74); bound 5 standard errors of the 40 draws."""
    v = selfsim_nees[0]["rts_eq_small"]
    se = v.std(ddof=1) / np.sqrt(v.size)
    assert abs(v.mean() - 1.0) < 5.0 * se, (v.mean(), se)


def test_equilibrated_smoother_is_the_rts_smoother_when_well_conditioned():
    """Reference: :func:`rts_smooth` itself on a well-conditioned 3-state model (a seeded
    random stable F, Q = I/10, one position-like row; its Cholesky-certified solve, no
    pseudo-inverse): the same gains in exact arithmetic, so x_s and P_s agree to
    rounding (bound 1e-10 relative to their size; the solves differ only in order)."""
    rng = np.random.default_rng(4)
    n, N = 3, 60
    F = np.tile(0.9 * np.eye(n) + 0.05 * rng.standard_normal((n, n)), (N - 1, 1, 1))
    Q, C, R = 0.1 * np.eye(n), np.array([[1.0, 0.0, 0.5]]), np.array([[0.04]])
    x, P = np.zeros(n), np.eye(n)
    xf, xp, Pf, Pp = (np.empty((N, n)), np.empty((N, n)), np.empty((N, n, n)), np.empty((N, n, n)))
    for k in range(N):
        if k:
            x, P = F[k - 1] @ x, F[k - 1] @ P @ F[k - 1].T + Q
        xp[k], Pp[k] = x, P
        K = P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
        x = x + K @ (rng.standard_normal(1) - C @ x)
        P = (np.eye(n) - K @ C) @ P
        P = 0.5 * (P + P.T)
        xf[k], Pf[k] = x, P
    kf = KFResult(np.arange(N) * 0.1, xf, xp, Pf, Pp, F, np.zeros(N), np.ones(N, int))
    (xa, Pa), (xb, Pb) = rts_smooth(kf), rts_equilibrated(kf)
    assert np.max(np.abs(xa - xb)) <= 1e-10 * np.max(np.abs(xa))
    assert np.max(np.abs(Pa - Pb)) <= 1e-10 * np.max(np.abs(Pa))


def test_own_model_smallest_direction_is_consistent(selfsim_nees):
    """Reference: z² = 1 in the smoother's smallest-variance direction (the one the
    position rows pin to 1e-7 m, over-confident by 2.6–8× on the ``paper`` runs); the
    bound, 5 standard errors of the 40 independent draws' time-means.

    With ``tach_model: sampled`` the smoother was *pessimistic* there on its own model
    (measured z² 0.74 ± 0.02, the filter 0.99 ± 0.02; with ``continuous`` 0.96 ± 0.02)
    while ``rts_smooth`` took the pseudo-inverse of P_{k+1|k} by an eigenvalue-ratio
    test on P itself, not scale-invariant, which fired at every step of this model and
    dropped the direction the position rows pin down. It now solves on the correlation
    matrix (as the equilibrated reference above). On the ``paper`` runs that loss had
    *hidden* part of the model error (the equilibrated smoother's z² there 13.4, the
    former library's 8.1; issue 17)."""
    v = selfsim_nees[0]["rts_small"]
    se = v.std(ddof=1) / np.sqrt(v.size)
    assert abs(v.mean() - 1.0) < 5.0 * se, (v.mean(), se)
