"""The relinearisation's converged pass is the final full-filter run (issue 18).

Reference: ``run_full_filter(problem, cfg, store=True)`` on the problem the
relinearisation returns, run afresh (what ``_checked_problem`` did before the reuse).
The reused run is the same computation on the same inputs: equal to the last bit.
"""

from __future__ import annotations

import numpy as np

from carfuse.fusion import synthetic
from carfuse.fusion.estimators import (
    FusionConfig,
    _model_for,
    _navigate,
    _problem_builder,
    _relinearised,
    run_full_filter,
)
from carfuse.fusion.noise_model import NoiseModel
from carfuse.fusion.synthetic import KinematicProfile, kinematic_log
from carfuse.model.vehicle import VehicleParams

T = 0.048
VP = VehicleParams()
CFG = FusionConfig(
    tach_model="ar1_linear",
    initial_state="declared",
    initial_pose=(0.0, 0.0, 0.0),
    initial_velocity=(0.0, 0.0),
    observability=False,
    linearisation="midpoint",  # the default config's relinearisation (config/config.yaml)
    relinearise_passes=10,
    relinearise_tol=0.1,
)


def _setup(cfg):
    sig = kinematic_log(VP, KinematicProfile(), 6.0, T, synthetic.SENSORS, seed=4)
    noise = NoiseModel.from_sim_sensors(synthetic.SENSORS, T)
    model = _model_for(sig, noise, cfg)
    nav = _navigate(sig, VP, cfg, model)
    return _problem_builder(nav, VP, noise, cfg, model, None)


def test_converged_pass_equals_a_fresh_stored_run():
    problem_at = _setup(CFG)
    problem, kf = _relinearised(problem_at(), problem_at, CFG)
    assert kf is not None and problem.relinearise_passes_used >= 1
    ref = run_full_filter(problem, CFG, store=True)
    for f in ("x_filt", "x_pred", "P_filt", "P_pred", "F", "nis", "nis_dof", "rejected"):
        np.testing.assert_array_equal(getattr(kf, f), getattr(ref, f), err_msg=f)


def test_exhausted_passes_leave_the_final_run_to_the_caller():
    """Without a tolerance the passes never converge: the last rebuilt problem has not
    been filtered, so no run is returned."""
    d = CFG.to_dict()
    d.update(relinearise_tol=None, relinearise_passes=2)
    cfg = FusionConfig.from_dict(d)
    problem_at = _setup(cfg)
    problem, kf = _relinearised(problem_at(), problem_at, cfg)
    assert kf is None and problem.relinearise_passes_used == 2
