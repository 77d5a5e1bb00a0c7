"""Tests of the 11-state error model (40)–(50): A(t) against finite differences, C, signs."""

from __future__ import annotations

import numpy as np
import pytest

from carfuse.fusion.error_model import (
    A_PATTERN,
    IAX,
    ITH_C,
    IVX,
    IVY,
    N_STATES,
    a_matrix,
    a_matrix_values,
    dense_from_values,
    error_rates_nonlinear,
    measurement_matrix,
)
from carfuse.fusion.observability import spec_null_space
from carfuse.model.vehicle import VehicleParams

VP = VehicleParams()
BETAS = {"tachometer": 0.2 / 0.048, "accel_x": 0.0, "accel_y": 0.1, "compass": 1.0}


def _nav_points(n, seed):
    rng = np.random.default_rng(seed)
    return [
        {
            "theta_o": rng.uniform(-np.pi, np.pi),
            "omega_m": rng.uniform(-30, 30),
            "delta_m": rng.uniform(-0.4, 0.4),
            "theta_c": rng.uniform(-np.pi, np.pi),
            "ax_m": rng.uniform(-2, 2),
            "ay_m": rng.uniform(-2, 2),
        }
        for _ in range(n)
    ]


def _A(p):
    return a_matrix(
        VP, p["theta_o"], p["omega_m"], p["delta_m"], p["theta_c"], p["ax_m"], p["ay_m"], BETAS
    )[0]


def _fd_jacobian(p, h=1e-6):
    J = np.zeros((N_STATES, N_STATES))
    for j in range(N_STATES):
        e = np.zeros(N_STATES)
        e[j] = h
        J[:, j] = (
            error_rates_nonlinear(VP, p, e, BETAS) - error_rates_nonlinear(VP, p, -e, BETAS)
        ) / (2 * h)
    return J


@pytest.mark.parametrize("p", _nav_points(20, 1))
def test_A_matches_finite_differences_of_the_navigation_equations(p):
    # Reference: central differences of f(nav) − f(nav − δX) (exact nonlinear error rate).
    # Truncation h²/6·|f'''| ≤ 1e-12·30·2 and rounding ~1e-16·30/1e-6 ≈ 3e-9: tolerance 1e-7.
    np.testing.assert_allclose(_A(p), _fd_jacobian(p), rtol=0, atol=1e-7)


def test_sign_of_the_heading_terms_28_29_is_spec_not_ocr():
    # (28)–(29): d(δV̇)/d(δθ) = R'(θ) a, i.e. −(sin θ a_x + cos θ a_y) and
    # (cos θ a_x − sin θ a_y). The OCR's opposite signs would differ from the finite
    # difference by twice the entry; check that the difference is resolved (≫ 1e-7).
    p = {"theta_o": 0.3, "omega_m": 10.0, "delta_m": 0.1, "theta_c": 0.7, "ax_m": 1.2, "ay_m": -0.5}
    A, J = _A(p), _fd_jacobian(p)
    th, ax, ay = p["theta_c"], p["ax_m"], p["ay_m"]
    assert A[IVX, ITH_C] == pytest.approx(-(np.sin(th) * ax + np.cos(th) * ay), abs=1e-15)
    assert A[IVY, ITH_C] == pytest.approx(np.cos(th) * ax - np.sin(th) * ay, abs=1e-15)
    for row in (IVX, IVY):
        assert abs(-A[row, ITH_C] - J[row, ITH_C]) > 0.1  # OCR sign is wrong by ≥ 0.1 here
        assert abs(A[row, ITH_C] - J[row, ITH_C]) < 1e-7


def test_pattern_values_and_dense_form_agree():
    pts = _nav_points(5, 2)
    keys = ("theta_o", "omega_m", "delta_m", "theta_c", "ax_m", "ay_m")
    arr = {k: np.array([p[k] for p in pts]) for k in keys}
    vals = a_matrix_values(VP, *(arr[k] for k in keys), BETAS)
    assert vals.shape == (5, len(A_PATTERN))
    A = dense_from_values(vals)
    mask = np.zeros((N_STATES, N_STATES), bool)
    for r, c in A_PATTERN:
        mask[r, c] = True
    assert np.all(A[:, ~mask] == 0.0)  # nothing outside the structural pattern
    assert A[0, 10, 10] == -BETAS["compass"]  # (45)
    assert A[0, IAX, IAX] == -BETAS["accel_x"]  # (34)
    np.testing.assert_array_equal(A[0], _A(pts[0]))


def test_C_and_the_structural_null_space():
    C = measurement_matrix()
    expected = np.zeros((3, 11))
    expected[0, [0, 4]] = [1, -1]
    expected[1, [1, 5]] = [1, -1]
    expected[2, [2, 10]] = [1, -1]
    np.testing.assert_array_equal(C, expected)
    N = spec_null_space()
    # exact zeros: columns 0, 1, 4, 5 of A vanish and C e₀ = −C e₄
    for p in _nav_points(10, 3):
        assert np.max(np.abs(_A(p) @ N)) == 0.0
    assert np.max(np.abs(C @ N)) == 0.0
