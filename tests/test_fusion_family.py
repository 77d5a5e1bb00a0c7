"""The fusion on virtual robots it was not tuned for (issue 13 item 3), a few robots.

Robots 0, 1, 2 of the family seed 1 (:mod:`carfuse.sim.family`, drawn from
config/config.yaml), each through simulate → noise → fusion with nothing but config
(:func:`carfuse.fusion.family.evaluate_robot`, 20 Monte-Carlo runs). The floors are
the issue's (:data:`carfuse.fusion.family.FLOORS`): position RMS ≤ 0.5 × odometry's,
heading RMS ≤ 0.7 × compass's, ANEES in its 95 % band at ≥ 80 % of the instants.
The full family (20 robots) is benchmarks/bench_vehicle_family.py. Measured there
(family seed 1, log start, --mc 20, the family's derived y₁, y₂ noise and
``relinearise_at: likelihood``, :mod:`carfuse.fusion.family`): all floors met by
robots 5 and 9 (2/20); the ANEES floor by 4/20 (robots 0, 1, 2: 0.60, 0.77, 0.70 of
the instants in the band), the position floors by 18/20 (kf_full) and 19/20 (rts),
the heading floors by 17/20 and 19/20.
They are strict xfails: the test turns red when one starts to pass, so that its mark
is removed. Issue 13 item 3 stays open until they pass.
"""

from __future__ import annotations

import pytest

from carfuse.fusion.family import FLOORS, evaluate_robot, meets_floors
from carfuse.sim.family import draw_robot

_ANEES_MISSED = pytest.mark.xfail(strict=True, reason="ANEES floor not met (issue 13 item 3)")


@pytest.mark.slow
@pytest.mark.parametrize("index", [pytest.param(i, marks=_ANEES_MISSED) for i in (0, 1, 2)])
def test_robot_meets_the_floors(default_config, index):
    scores = evaluate_robot(draw_robot(default_config, index, seed=1), n_mc=20)
    ok = meets_floors(scores)
    assert all(ok.values()), {k: (scores.get(k), FLOORS[k]) for k, v in ok.items() if not v}


def test_meets_floors_reads_the_directions():
    good = {k: (0.9 if k == "anees_in_band" else 0.1) for k in FLOORS}
    assert all(meets_floors(good).values())
    bad = {**good, "anees_in_band": 0.5, "pos_ratio_rts": 0.6}
    assert not meets_floors(bad)["anees_in_band"] and not meets_floors(bad)["pos_ratio_rts"]
    assert not meets_floors({})["pos_ratio_kf_full"]  # an absent score never passes
