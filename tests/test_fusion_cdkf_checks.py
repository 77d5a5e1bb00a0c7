"""run_cdkf's input checks, made in one compiled pass (cdkf._value_fault): every value
fault still gives a FusionInputError naming its argument, and what is not used (R₂
where Y is NaN) is still not checked."""

from __future__ import annotations

import numpy as np
import pytest

from carfuse.fusion.cdkf import run_cdkf
from carfuse.fusion.errors import FusionInputError


def _args():
    # a 2-state integrator chain (x ← v), 20 steps, one measurement of x
    rng = np.random.default_rng(7)
    n_steps = 20
    t = np.arange(n_steps) * 0.1
    return dict(
        t=t,
        a_values=np.ones((n_steps, 1)),
        pattern=[(0, 1)],
        S=np.diag([0.0, 1e-2]),
        H=np.array([[1.0, 0.0]]),
        r_diag=np.array([0.01]),
        Y=rng.standard_normal((n_steps, 1)),
        x0=np.zeros(2),
        P0=np.eye(2),
        qd_add=np.zeros((n_steps - 1, 2)),
    )


def _with(name, idx, value):
    a = _args()
    arr = np.array(a[name], dtype=float)
    arr[idx] = value
    a[name] = arr
    return a


@pytest.mark.parametrize(
    ("name", "idx", "value", "match"),
    [
        ("t", 5, np.nan, "'t' must be finite"),
        ("t", 5, 0.3, "strictly increasing"),  # t[5] = t[3]: not increasing
        ("a_values", (4, 0), np.inf, "'a_values' has non-finite"),
        ("S", (1, 1), np.nan, "'S' has non-finite"),
        ("P0", (0, 1), np.inf, "'P0' has non-finite"),
        ("H", (0, 1), np.nan, "'H' has non-finite"),
        ("x0", 1, np.inf, "'x0' has non-finite"),
        ("qd_add", (3, 0), np.nan, "'qd_add' has non-finite"),
        ("r_diag", 0, -1.0, "'r_diag' must be finite and > 0"),
        ("r_diag", 0, np.nan, "'r_diag' must be finite and > 0"),
    ],
)
def test_each_value_fault_is_named(name, idx, value, match):
    with pytest.raises(FusionInputError, match=match):
        run_cdkf(**_with(name, idx, value))


def test_per_step_r_checked_only_where_used():
    a = _args()
    r = np.full((a["t"].size, 1), 0.01)
    r[6, 0] = np.nan  # not used: Y is missing there
    a["Y"][6, 0] = np.nan
    res = run_cdkf(**{**a, "r_diag": r})
    assert res.nis_dof[6] == 0 and np.all(res.nis_dof[np.arange(20) != 6] == 1)
    r[8, 0] = 0.0  # used: rejected
    with pytest.raises(FusionInputError, match="r_diag"):
        run_cdkf(**{**a, "r_diag": r})


def test_first_fault_in_the_documented_order():
    # a_values and x0 both bad: a_values is named (the order of the checks)
    a = _with("a_values", (2, 0), np.nan)
    a["x0"] = np.array([np.inf, 0.0])
    with pytest.raises(FusionInputError, match="'a_values'"):
        run_cdkf(**a)
