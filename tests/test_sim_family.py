"""The virtual-robot family (carfuse.sim.family): determinism, ranges, valid configs."""

from __future__ import annotations

import doctest
import math

import numpy as np
import pytest
from scipy import stats

from carfuse.config import validate_config
from carfuse.sim import family as fam

LO, HI = fam.FACTOR_RANGE


def test_same_seed_same_robot_and_index_independent_of_n(default_config):
    a = fam.draw_robot(default_config, 5, seed=11)
    b = fam.draw_robot(default_config, 5, seed=11)
    assert a == b
    # robot 5 is the same whether drawn alone or as the 6th of a family
    assert list(fam.family(default_config, 6, seed=11))[5][0] == a
    assert fam.draw_robot(default_config, 5, seed=12) != a
    assert fam.draw_robot(default_config, 4, seed=11) != a


def test_base_config_is_not_modified(default_config):
    import copy

    before = copy.deepcopy(default_config)
    fam.draw_robot(default_config, 0, seed=3)
    assert default_config == before


def test_configs_validate_and_respect_the_documented_ranges(default_config, schema_path):
    base_v, base_m = default_config["vehicle"], default_config["motors"]
    for cfg, d in fam.family(default_config, 20, seed=2):
        validate_config(cfg, schema_path, source=f"robot {d['index']}")
        for k, f in d["factors"].items():
            assert LO <= f <= HI, (k, f)
        v, m = cfg["vehicle"], cfg["motors"]
        # keys with a plain factor are exactly base * factor
        for k in ("m", "I_z", "r", "L", "a", "b", "c_d", "Fk_d", "k_c", "Vs_s", "eps_d"):
            assert v[k] == pytest.approx(base_v[k] * d["factors"][f"vehicle.{k}"], rel=1e-12)
        for name in ("drive", "steer"):
            ratio = base_m[name]["K_m"] / base_m[name]["K_b"]
            assert m[name]["K_m"] == pytest.approx(m[name]["K_b"] * ratio, rel=1e-12)
            assert cfg["motor_id"]["known"][name]["J"] == m[name]["J"]
            assert cfg["motor_id"]["known"][name]["gear_ratio"] == m[name]["gear_ratio"]
        # coupled parameters stay physical
        assert v["Fs_d"] >= v["Fk_d"] and v["Fs_s"] >= v["Fk_s"]
        assert v["J_d"] >= m["drive"]["J"] * m["drive"]["gear_ratio"] ** 2
        assert v["J_s"] >= m["steer"]["J"] * m["steer"]["gear_ratio"] ** 2
        assert 10.0 <= d["rate_hz"] <= 100.0 * (1 + 1e-4)
        for sc in cfg["scenarios"].values():
            if sc["kind"] != "vehicle":
                continue
            init = sc["initial"]
            assert sc["sample_time_s"] == d["sample_time_s"]
            assert abs(init["x"]) <= 2.0 and abs(init["y"]) <= 2.0
            assert -math.pi < init["theta"] <= math.pi
            v0 = init["omega1"] * v["r"]
            if sc.get("inputs"):
                assert 0.0 <= v0 <= fam.MAX_INITIAL_SPEED_MPS
            else:
                assert v0 == 0.0  # a still log stays still


def test_log_factors_are_uniform(default_config):
    """KS test of log(factor) against U(log 0.3, log 3) on 300 robots.

    ``vehicle.m`` and ``vehicle.I_z`` enter neither the coupling nor the drivability
    rejection, so they keep the plain log-uniform law. Level 1e-3 per test: a correct
    generator fails with probability 2e-3; a uniform (not log-uniform) law on [0.3, 3]
    gives D ~ 0.17 >> the 300-sample critical value ~0.11 and fails.
    """
    base = default_config
    logs = {"vehicle.m": [], "vehicle.I_z": []}
    for _, d in fam.family(base, 300, seed=99):
        for k in logs:
            logs[k].append(math.log(d["factors"][k]))
    for k, x in logs.items():
        p = stats.kstest(x, stats.uniform(math.log(LO), math.log(HI) - math.log(LO)).cdf).pvalue
        assert p > 1e-3, (k, p)


def test_moving_scenarios_are_drivable_in_simulation(default_config):
    """Robot 0 of family 1 on a shortened ident scenario moves and steers like the base.

    The inputs are rescaled to the base's no-load speed and static steering angle, so
    the peak forward speed and steering angle are within a factor 10 of the base's
    (the base reaches ~2.5 m/s and ~0.3 rad; the rest is friction and drag).
    """
    from carfuse.model.vehicle import VehicleParams
    from carfuse.sim import simulate

    cfg = fam.draw_robot(default_config, 0, seed=1)
    peaks = []
    for c in (default_config, cfg):
        sc = dict(c["scenarios"]["ident"], duration_s=8.0)
        r = simulate(sc, VehicleParams(**c["vehicle"]), c["motors"], c["sensors"], c["seed"])
        peaks.append(
            (
                np.abs(r.signals["truth_vx"]["value"]).max(),
                np.abs(r.signals["truth_delta"]["value"]).max(),
            )
        )
    (v0, d0), (v1, d1) = peaks
    assert 0.1 < v1 / v0 < 10.0 and 0.1 < d1 / d0 < 10.0


def test_doctests(monkeypatch, repo):
    monkeypatch.chdir(repo)
    res = doctest.testmod(fam)
    assert res.attempted >= 3 and res.failed == 0
