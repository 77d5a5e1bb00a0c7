"""Relinearisation of log-started robots (issue 13 item 3): ``relinearise_at``.

Started from the log, the compass's first error is a common heading error of both
navigations that a filtered pass learns only seconds later. Measured on family seed 1
(benchmarks/bench_vehicle_family.py, --mc 20, r_position_m 1e-7 as in the paper run):
robot 2's kf_full/rts position RMS 1.70/1.71 × the odometry's with ``relinearise_at:
filtered`` (the filtered passes drift to a wrong fixed point), 0.136/0.141 with
``likelihood`` (it keeps the Gauss–Newton smoothed linearisation); robot 15 the other
way round: 0.08/0.05 filtered, 0.70/0.71 with the smoothed candidate alone, 0.08/0.05
with ``likelihood`` (it keeps the filtered one). With the family's derived y₁, y₂ noise
(:func:`carfuse.fusion.family._noise_model`) and ``likelihood``: robot 2 0.224/0.207,
robot 15 0.105/0.069. The floors asserted are the issue's
(:data:`carfuse.fusion.family.FLOORS`); the still log is shortened to 300 s to keep the
test lean (the noise stage then estimates with larger standard errors).
"""

from __future__ import annotations

import pytest

from carfuse.fusion.errors import FusionConfigError
from carfuse.fusion.estimators import FusionConfig
from carfuse.fusion.family import FLOORS, evaluate_robot
from carfuse.sim.family import draw_robot

_RATIOS = [k for k in FLOORS if k != "anees_in_band"]


def test_relinearise_at_is_checked():
    assert FusionConfig().relinearise_at == "filtered"  # the paper run's linearisation
    for ok in ("filtered", "smoothed", "likelihood"):
        assert FusionConfig(relinearise_at=ok).relinearise_at == ok
    with pytest.raises(FusionConfigError, match="relinearise_at"):
        FusionConfig(relinearise_at="truth")


@pytest.mark.slow
@pytest.mark.parametrize("index", [2, 15])
def test_log_started_robot_meets_the_ratio_floors(default_config, index):
    s = evaluate_robot(draw_robot(default_config, index, seed=1), n_mc=0, still_duration_s=300)
    bad = {k: (s[k], FLOORS[k]) for k in _RATIOS if not s[k] <= FLOORS[k]}
    assert not bad, bad
