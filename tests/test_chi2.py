"""χ² quantiles and bands (carfuse.chi2) against scipy.stats.

Reference: :func:`scipy.stats.chi2.ppf`, which evaluates the same expression
2·gammaincinv(k/2, p): equality is exact (tolerance 0), so any change of the formula
or of its argument handling fails here.
"""

import numpy as np
import pytest
from scipy.stats import chi2 as sp_chi2

from carfuse.chi2 import chi2_band, chi2_ppf
from carfuse.plots import diagnostics


def test_chi2_ppf_equals_scipy_stats_bitwise():
    rng = np.random.default_rng(20261220)
    p = rng.uniform(0.0, 1.0, 5000)
    k = rng.uniform(0.05, 1e5, 5000)
    assert np.array_equal(chi2_ppf(p, k), sp_chi2.ppf(p, k))
    assert chi2_ppf(0.95, 1) == sp_chi2.ppf(0.95, 1)
    assert isinstance(chi2_ppf(0.5, 3), float)


@pytest.mark.parametrize("n_runs", [1, 7, 100])
def test_band_is_the_averaged_chi2_quantiles(n_runs):
    dof = np.array([[0, 1, 3], [4, 3, 0.5]])
    lo, hi = chi2_band(dof, 0.95, n_runs)
    k = n_runs * dof
    ok = dof > 0
    a = 0.5 * (1.0 - 0.95)  # the band's tail probability, as chi2_band computes it
    assert np.array_equal(lo[ok], sp_chi2.ppf(a, k[ok]) / n_runs)
    assert np.array_equal(hi[ok], sp_chi2.ppf(1.0 - a, k[ok]) / n_runs)
    assert np.all(np.isnan(lo[~ok])) and np.all(np.isnan(hi[~ok]))


def test_plot_band_is_the_same_definition():
    for dof, n in [(9, 1), (9, 50), (0.5, 3)]:
        assert diagnostics.chi2_band(dof, 0.9, n) == tuple(float(v) for v in chi2_band(dof, 0.9, n))
