"""What the Monte-Carlo run reuses instead of recomputing (issue 18), against recomputing.

References, each the computation the reuse replaced, run afresh on the same inputs:

* ``problem_at(x)`` of a builder that already built a problem (its Σ₁, R₂, y, P₀ and
  extra noise kept, A's values new) against the first problem of a fresh builder at x;
* ``run_cdkf(..., out=earlier)`` (the earlier run's arrays overwritten) against a run
  into fresh arrays;
* the observable filter's reduced F, Q from the full filter's stored F_k, Q_k
  (``store_Q``) against discretising the problem once more.

Each is the same floating-point computation on the same inputs, so the tolerance is
none: equal to the last bit (``assert_array_equal``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from carfuse.fusion import synthetic
from carfuse.fusion.cdkf import discretize_error_model_sequence, run_cdkf
from carfuse.fusion.estimators import (
    FusionConfig,
    _model_for,
    _navigate,
    _problem_builder,
    run_full_filter,
    run_observable_filter,
)
from carfuse.fusion.noise_model import NoiseModel
from carfuse.fusion.observability import spec_null_space
from carfuse.fusion.synthetic import KinematicProfile, kinematic_log
from carfuse.model.vehicle import VehicleParams

T = 0.048
VP = VehicleParams()
CFG = FusionConfig(
    tach_model="ar1_linear",  # the default config's: a discrete reduced model (_reduced_fq)
    initial_state="declared",
    initial_pose=(0.0, 0.0, 0.0),
    initial_velocity=(0.0, 0.0),
    observability=False,
    linearisation="midpoint",
    relinearise_passes=10,
    relinearise_tol=0.1,
)


def _builder(seed=4):
    sig = kinematic_log(VP, KinematicProfile(), 6.0, T, synthetic.SENSORS, seed=seed)
    noise = NoiseModel.from_sim_sensors(synthetic.SENSORS, T)
    model = _model_for(sig, noise, CFG)
    nav = _navigate(sig, VP, CFG, model)
    return lambda: _problem_builder(nav, VP, noise, CFG, model, None)


def _assert_same_problem(a, b):
    for f in dataclasses.fields(a):
        va, vb = getattr(a, f.name), getattr(b, f.name)
        if isinstance(va, np.ndarray):
            np.testing.assert_array_equal(va, vb, err_msg=f.name)
        elif f.name != "model":
            assert va == vb, f.name


def test_later_problems_equal_a_fresh_build():
    make = _builder()
    first = make()
    base = first()
    x = run_full_filter(base, CFG).x_filt
    for dx in (x, 2.0 * x, None):
        _assert_same_problem(first(dx), make()(dx))  # a fresh builder builds it in full
        got = first.a_values_at(dx)
        np.testing.assert_array_equal(got, make()(dx).a_values)
    assert first(x).Y is base.Y  # the shared parts are shared, not copied


def _run(p, **kw):
    return run_cdkf(p.t, p.a_values, p.model.pattern, p.S, p.C, p.r_diag, p.Y, p.x0, p.P0,
                    qd_add=p.qd_add, odometry_model=p.odometry_model, **kw)  # fmt: skip


def test_a_run_into_earlier_arrays_equals_a_fresh_run():
    problem_at = _builder()()
    a = problem_at()
    b = problem_at(run_full_filter(a, CFG).x_filt)
    b.Y = b.Y.copy()
    b.Y[5:40:3] = np.nan  # steps without measurements: NIS NaN, dof 0 (reset, not kept)
    fresh = _run(b)
    earlier = _run(a)
    keep = earlier.x_filt
    got = _run(b, out=earlier)
    assert got.x_filt is keep  # written into the earlier run's arrays
    for f in ("x_filt", "x_pred", "P_filt", "P_pred", "F", "nis", "nis_dof", "rejected",
              "readmitted"):  # fmt: skip
        np.testing.assert_array_equal(getattr(got, f), getattr(fresh, f), err_msg=f)
    assert np.isnan(got.nis[5]) and got.nis_dof[5] == 0
    # arrays of other shapes (here: covariances not stored) are not used
    other = _run(b, store_cov=False, out=_run(a))
    assert other.P_pred.shape[0] == 1
    np.testing.assert_array_equal(other.x_filt, fresh.x_filt)


def test_stored_q_is_the_discretisation_and_feeds_the_reduced_model():
    p = _builder(seed=5)()()
    kf = run_full_filter(p, CFG, store_q=True)
    F, Q = discretize_error_model_sequence(
        p.t, p.a_values, p.S, p.qd_add, CFG.average_A, p.odometry_model, p.model.pattern
    )
    np.testing.assert_array_equal(kf.F, F)
    np.testing.assert_array_equal(kf.Q, Q)
    assert run_full_filter(p, CFG).Q is None  # only when asked
    nb = spec_null_space(p.n)
    ref = run_observable_filter(p, nb, CFG)
    got = run_observable_filter(p, nb, CFG, full_kf=kf)
    for f in ("z1", "P1", "z2", "dx"):
        np.testing.assert_array_equal(getattr(got, f), getattr(ref, f), err_msg=f)
    np.testing.assert_array_equal(got.kf.nis, ref.kf.nis)
