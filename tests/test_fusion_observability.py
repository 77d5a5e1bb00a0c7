"""Tests of the observability analysis (51)–(53) and the Kalman decomposition (54)–(63)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import subspace_angles

from carfuse.fusion import observability as obs
from carfuse.fusion.cdkf import run_cdkf
from carfuse.fusion.error_model import A_PATTERN, a_matrix, measurement_matrix
from carfuse.fusion.observability import (
    analyse_observability,
    decomposition_basis,
    describe_vector,
    observability_matrix,
    rank_and_nullspace,
    spec_null_space,
    transformed_system,
    windowed_gramians,
)
from carfuse.fusion.synthetic import KinematicProfile, kinematic_truth
from carfuse.model.vehicle import VehicleParams

VP = VehicleParams()
BETAS = {"tachometer": 4.65, "accel_x": 0.0, "accel_y": 0.0, "compass": 1.0}
SCALE = np.array([0.02, 0.02, 0.005, 0.2, 0.02, 0.02, 0.005, 0.005, 0.005, 0.005, 0.005])


@pytest.fixture(scope="module")
def traj():
    tr = kinematic_truth(VP, KinematicProfile(), 12.0, 0.048)
    A = a_matrix(
        VP, tr["theta"], tr["omega1"], tr["delta"], tr["theta"], tr["accel_x"], tr["accel_y"], BETAS
    )
    return tr["t"], A


def test_recursion_rank_is_9_and_null_space_is_the_common_position_error(traj):
    t, A = traj
    rep = analyse_observability(t, A, measurement_matrix(), scale=SCALE)
    rec = rep["recursion"]
    assert rec["rank_min"] == rec["rank_max"] == 9
    # SPEC §8: span{e(δX_o)+e(δX_a), e(δY_o)+e(δY_a)}, constant in time (angles at rounding)
    assert rec["null_space_angle_to_spec_rad"] < 1e-8
    assert rec["null_space_max_angle_over_time_rad"] < 1e-8
    assert sorted(rec["null_space_readable"]) == [
        "0.707 e(dX_o) +0.707 e(dX_a)",
        "0.707 e(dY_o) +0.707 e(dY_a)",
    ]
    # a clear gap: the 9th singular value is ≫ 1e-8 × the first, the 10th is at rounding
    sv = np.array(rec["singular_values_min"])
    assert sv[8] > 1e-5 * sv[0] and sv[9] < 1e-12 * sv[0]
    assert rep["structural_null_space_ok"]


@pytest.fixture(scope="module")
def transitions(traj):
    """The filter's transition matrices F_k along ``traj`` (cdkf, no measurements)."""
    t, A = traj
    N = t.size
    res = run_cdkf(
        t,
        np.stack([A[:, r, c] for r, c in A_PATTERN], 1),
        A_PATTERN,
        np.zeros((11, 11)),
        measurement_matrix(),
        np.ones(3),
        np.full((N, 3), np.nan),
        np.zeros(11),
        np.eye(11),
        store_cov=False,
    )
    return res.F


def test_gramian_agrees(traj, transitions):
    t, A = traj
    rep = analyse_observability(
        t, A, measurement_matrix(), F_seq=transitions, scale=SCALE, window=50, stride=25
    )
    g = rep["gramian"]
    assert g["rank_min"] == g["rank_max"] == 9
    assert g["null_space_angle_to_spec_rad"] < 1e-6


def _reference_section(mats, gram, tol, spec):
    """The per-instant analysis the batched one replaces: rank_and_nullspace and
    scipy's subspace_angles one matrix at a time."""
    out = [rank_and_nullspace(M, SCALE, tol, gram=gram) for M in mats]
    nulls = [nb for _, _, nb in out]
    return {
        "ranks": np.array([r for r, _, _ in out]),
        "sv": np.array([sv for _, sv, _ in out]),
        "basis": nulls[0],
        "angle_time": max(np.max(subspace_angles(nulls[0], nb)) for nb in nulls),
        "angle_spec": max(np.max(subspace_angles(spec, nb)) for nb in nulls),
    }


def _reference_gramians(F, C, window, stride, r=None):
    """The windowed Gramians window by window, Φ forward, as they were computed."""
    CtRC = C.T @ (C / (np.ones(C.shape[0]) if r is None else r)[:, None])
    out = []
    for s0 in range(0, F.shape[0] + 1 - window + 1, stride):
        Phi, Wi = np.eye(F.shape[1]), CtRC.copy()
        for k in range(s0, s0 + window - 1):
            Phi = F[k] @ Phi
            Wi = Wi + Phi.T @ CtRC @ Phi
        out.append(0.5 * (Wi + Wi.T))
    return np.array(out)


@pytest.mark.parametrize(("window", "stride"), [(20, 3), (20, 20), (21, 5), (7, 10), (2, 1)])
def test_windowed_gramians_equal_the_window_by_window_sum(transitions, window, stride):
    """The block recursion (Gramian and transition of each block of ``stride`` samples
    once, then Horner over a window's blocks) against the direct sum over each window,
    with weights R⁻¹, when the window is a multiple of the stride, is not, or is shorter:
    within 1e-12 of the largest entry (the same products in another association)."""
    C = measurement_matrix()
    r = np.array([0.5, 2.0, 4.0])
    ref = _reference_gramians(transitions, C, window, stride, r)
    starts, W = windowed_gramians(transitions, C, r, window, stride)
    assert W.shape == ref.shape and starts[1] - starts[0] == stride
    assert np.max(np.abs(W - ref)) < 1e-12 * np.max(np.abs(ref))


def test_batched_analysis_equals_per_instant_reference(traj, transitions, monkeypatch):
    """analyse_observability (stacked LAPACK calls in batches, the recursion's singular
    values from R of Ms = QR, a compiled Gramian) against the per-instant computation it
    replaced, with batches of 64 instants so that the batch margins are exercised.

    Tolerances: ranks equal. Recursion: singular values within 1e-12 of the largest
    (backward-stable QR and SVD: round-off ~1e-15 of the norm), the null space within
    1e-10 rad of the reference's (a perturbation δ ~ 1e-15 tilts it by ~δ/σ₉, σ₉ ~ 1e-3
    of the largest here), the angles over time to 1e-12 rad (both ~1e-15). Gramian: its
    "singular values" are square roots of eigenvalues, whose round-off is ~1e-15 of the
    largest eigenvalue, so those of the null space are ~3e-8 of the largest in either
    computation: 1e-7 for them and for the angles, 1e-8 rad for the null space (tilt
    ~1e-15/σ₉² ~ 1e-10).
    """
    monkeypatch.setattr(obs, "_CHUNK", 64)
    t, A = traj
    C = measurement_matrix()
    rep = analyse_observability(t, A, C, F_seq=transitions, scale=SCALE, window=20, stride=3)
    p = 11
    Qo = observability_matrix(t, A, C)
    Qn = Qo / np.linalg.norm(Qo, axis=(2, 3), keepdims=True)
    idx = np.arange(p, t.size - p)
    spec = spec_null_space()
    ref_rec = _reference_section(Qn[idx].reshape(idx.size, -1, 11), False, 1e-8, spec)
    W_ref = _reference_gramians(transitions, C, 20, 3)
    _, W = windowed_gramians(transitions, C, np.ones(3), 20, 3)
    assert np.max(np.abs(W - W_ref)) < 1e-12 * np.max(np.abs(W_ref))
    ref_gram = _reference_section(W_ref, True, 1e-7, spec)
    cases = (("recursion", ref_rec, 1e-12, 1e-10, 1e-12), ("gramian", ref_gram, 1e-7, 1e-8, 1e-7))
    for sec, ref, sv_tol, basis_tol, ang in cases:
        got = rep[sec]
        assert got["rank_min"] == ref["ranks"].min() and got["rank_max"] == ref["ranks"].max()
        for key, fn in (("singular_values_median", np.median), ("singular_values_min", np.min)):
            np.testing.assert_allclose(
                got[key], fn(ref["sv"], axis=0), rtol=0, atol=sv_tol * ref["sv"].max()
            )
        basis = np.asarray(got["null_space_basis"]).T
        assert np.max(subspace_angles(basis, ref["basis"])) < basis_tol
        assert abs(got["null_space_max_angle_over_time_rad"] - ref["angle_time"]) < ang
        assert abs(got["null_space_angle_to_spec_rad"] - ref["angle_spec"]) < ang


@pytest.mark.parametrize("grid", ["sampled", "uniform", "jittered"])
def test_compiled_recursion_equals_observability_matrix(traj, grid):
    """The compiled recursion (52)-(53) of the analysis against observability_matrix
    (numpy.gradient) on the trajectory's grid (k·0.048 s: steps equal to round-off only,
    np.gradient's general weights), on an exactly uniform one (k·3/64 s: its uniform
    formulas) and on one jittered by up to ±20 % of a step: every block q_jᵀ(t_k) within
    1e-10 of its norm. Both evaluate the same differences in a different order of the
    sums; each differentiation of a slowly varying block cancels most of its digits, so
    the relative round-off grows along the blocks (measured up to 1.5e-11 at j = 10)."""
    t, A = traj
    if grid == "uniform":
        t = np.arange(t.size) * (3 / 64)
    elif grid == "jittered":
        t = t + 0.2 * 0.048 * np.random.default_rng(2).uniform(-1, 1, t.size)
    C = measurement_matrix()
    ref = observability_matrix(t, A, C)
    got = np.empty_like(ref)
    dx = obs._uniform_step(t)
    assert (dx > 0) == (grid == "uniform")
    obs._recursion_blocks(t, np.ascontiguousarray(A), np.ascontiguousarray(C), 11, dx, got)
    norms = np.linalg.norm(ref, axis=(2, 3), keepdims=True)
    assert np.max(np.abs(got - ref) / norms) < 1e-10


def test_recursion_every_kth_instant_is_the_subset(traj, monkeypatch):
    """``recursion_every=k`` evaluates the same instants' ranks as the full analysis,
    every k-th of them (batches of 16 instants: the margins of a strided batch)."""
    monkeypatch.setattr(obs, "_CHUNK", 16)
    t, A = traj
    C = measurement_matrix()
    full = analyse_observability(t, A, C, scale=SCALE)["recursion"]
    sub = analyse_observability(t, A, C, scale=SCALE, recursion_every=7)["recursion"]
    assert sub["n_instants"] == -(-full["n_instants"] // 7) and sub["every"] == 7
    assert sub["rank_min"] == sub["rank_max"] == 9
    assert np.all(np.array(sub["singular_values_min"]) >= np.array(full["singular_values_min"]))
    assert sub["null_space_angle_to_spec_rad"] <= full["null_space_angle_to_spec_rad"] + 1e-15


def test_max_principal_angles_equal_scipy():
    """The batched largest principal angle against scipy.linalg.subspace_angles, from
    1e-12 rad (the sine branch) to above 45° (the cosine branch), to 1e-14 rad."""
    rng = np.random.default_rng(4)
    A = np.linalg.qr(rng.normal(size=(11, 2)))[0]
    Bs = []
    for eps in (1e-12, 1e-6, 0.3, 1.2):
        B = np.linalg.qr(A + eps * rng.normal(size=(11, 2)))[0]
        Bs.append(B)
    Bs.append(np.linalg.qr(rng.normal(size=(11, 2)))[0])
    got = obs._max_principal_angles(A, np.array(Bs))
    want = [np.max(subspace_angles(A, B)) for B in Bs]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-14)
    assert want[0] < 1e-10 and want[3] > np.pi / 4


def test_at_rest_rank_depends_on_the_compass_dynamics():
    # Standing still (ω = 0, a = 0, δ = 0) the heading errors decouple from the positions.
    # δθ_o is then constant and δθ_c decays (β = 1): y₃ still separates them, rank 9.
    # With β_c = 0 both are constant and only their difference is seen: rank 8.
    n = 40
    t = np.arange(n) * 0.048
    z = np.zeros(n)
    C = measurement_matrix()
    A = a_matrix(VP, z, z, z, z, z, z, BETAS)
    assert analyse_observability(t, A, C, scale=SCALE)["recursion"]["rank_max"] == 9
    A0 = a_matrix(VP, z, z, z, z, z, z, {**BETAS, "compass": 0.0})
    rep = analyse_observability(t, A0, C, scale=SCALE)["recursion"]
    assert rep["rank_min"] == rep["rank_max"] == 8


def test_recursion_by_hand_for_a_constant_system():
    # For constant A the recursion is q_k = (Aᵀ)^k Cᵀ (q̇ = 0): the Kalman rank test.
    rng = np.random.default_rng(0)
    A = rng.normal(size=(4, 4))
    C = rng.normal(size=(1, 4))
    t = np.arange(10) * 0.1
    Qo = observability_matrix(t, np.broadcast_to(A, (10, 4, 4)), C)
    expected = np.vstack([C @ np.linalg.matrix_power(A, k) for k in range(4)])
    np.testing.assert_allclose(Qo[5].reshape(4, 4), expected, rtol=1e-10, atol=1e-12)
    r, sv, null = rank_and_nullspace(expected)
    assert r == 4 and null.shape == (4, 0)


def test_decomposition_is_block_triangular(traj):
    t, A = traj
    T = decomposition_basis(spec_null_space())
    np.testing.assert_allclose(T.T @ T, np.eye(11), atol=1e-15)
    Abar, Cbar = transformed_system(t, T, A, measurement_matrix())
    assert np.max(np.abs(Abar[:, :9, 9:])) == 0.0  # (62) upper-right block
    assert np.max(np.abs(Abar[:, 9:, 9:])) == 0.0  # A₃ = 0 exactly for this model
    assert np.max(np.abs(Cbar[:, 9:])) == 0.0  # (63)
    # the observable basis is the natural one: differences of positions, other unit vectors
    assert describe_vector(T[:, 0]) == "0.707 e(dX_o) -0.707 e(dX_a)"
    assert describe_vector(T[:, 2]) == "1.000 e(dtheta_o)"


def test_time_varying_T_term():
    # Ā = T⁻¹AT − T⁻¹Ṫ: for T(t) = rotation by t, A = 0, Ā = −T⁻¹Ṫ = −[[0,−1],[1,0]].
    t = np.linspace(0, 1, 201)
    T = np.array([[[np.cos(s), -np.sin(s)], [np.sin(s), np.cos(s)]] for s in t])
    Abar, _ = transformed_system(t, T, np.zeros((t.size, 2, 2)), np.eye(2))
    # second-order differences on a 5 ms grid: error ~ h²/6 ≈ 4e-6
    np.testing.assert_allclose(Abar[100], [[0.0, 1.0], [-1.0, 0.0]], atol=1e-5)
    assert subspace_angles(np.eye(2)[:, :1], np.eye(2)[:, :1])[0] == 0.0
