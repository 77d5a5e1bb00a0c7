"""Figures of the motor identification: they build, carry the data, write nothing."""

from __future__ import annotations

import io
import os

import numpy as np
import pytest

matplotlib = pytest.importorskip("matplotlib")

from matplotlib.figure import Figure  # noqa: E402

from carfuse.ident.motor import bench_excitation, fit_motor  # noqa: E402
from carfuse.model.motor import MotorParams, simulate_bench_zoh  # noqa: E402
from carfuse.plots.motor_id import plot_bode, plot_residual_tests, plot_validation  # noqa: E402

DRIVE = MotorParams(R=1.0, L=1.0e-3, K_m=0.01, K_b=0.01, J=1.0e-5, K_f=1.0e-5, gear_ratio=10)


@pytest.fixture(scope="module")
def fit():
    dt = 1e-4
    rng = np.random.default_rng(0)
    v = bench_excitation(rng, 8000, dt, 2.0, 5e-4, 0.2)
    i, _ = simulate_bench_zoh(DRIVE, v, dt)
    return fit_motor(v, i + 5e-3 * rng.standard_normal(i.size), dt, motor="drive", n_starts=1)


def test_figures(fit, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    figs = [plot_validation(fit), plot_residual_tests(fit), plot_bode(fit.model, n_samples=100)]
    for fig in figs:
        assert isinstance(fig, Figure)
        assert len(fig.axes) == 2
        buf = io.BytesIO()
        fig.savefig(buf, format="png")
        assert buf.getvalue()[:8] == b"\x89PNG\r\n\x1a\n"
    assert os.listdir(tmp_path) == []  # no file I/O
    # the validation figure draws the fit's own series
    line = figs[0].axes[0].lines[1]
    np.testing.assert_array_equal(line.get_ydata(), fit.simulated_val)
    # the Bode magnitude is 20 log10 |G(j w)| of the model
    w, db = figs[2].axes[0].lines[0].get_data()
    np.testing.assert_allclose(
        db, 20 * np.log10(np.abs(fit.model.frequency_response(w))), rtol=1e-12
    )
