"""The motor identification on a real log: F1TENTH VESC telemetry (FrictionMaps DS5).

Skipped when ../shared/data is absent. The data set: ``coreData.csv`` at about 19 Hz
with jittery stamps and a 1.6 s gap; motor voltage ``DC * VI``, motor current ``cM``
(sign-corrected by the VESC to "positive = drawing"). At this rate the electrical pole
of (10) cannot be resolved, and the car's speed controller, its load and the coasting
phases (duty 0) are not in (10): the linear fit is poor, and the tests check that it is
reported honestly rather than that it is good.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import yaml
from conftest import REPO, SHARED_DATA

from carfuse.ident.motor import (
    IdentificationError,
    fit_motor_from_signals,
    nrmse_fit_percent,
    required_sample_rate_hz,
)
from carfuse.logs import import_csv_log, read_signals, uniform_segments

CORE = SHARED_DATA / "f1tenth-frictionmaps" / "DS5" / "coreData.csv"

pytestmark = pytest.mark.realdata


@pytest.fixture(scope="module")
def core(tmp_path_factory):
    """DS5's whole VESC telemetry, imported by the F1TENTH profile's own CSV spec."""
    if not CORE.exists():
        pytest.skip(f"{CORE} not available")
    cfg = yaml.safe_load((REPO / "config" / "f1tenth.yaml").read_text())
    spec = {"files": {"core": cfg["import"]["csv"]["ds5"]["files"]["core"]}}
    bag = tmp_path_factory.mktemp("ds5") / "core.mcap"
    import_csv_log(spec, cfg["topic_map"], bag, name="ds5_core", data_dir=CORE.parent)
    return read_signals(bag, cfg["topic_map"], ["drive_voltage", "drive_current"])


@pytest.fixture(scope="module")
def segments(core):
    return uniform_segments(core, names=["drive_voltage", "drive_current"])


def test_import_conversions(core):
    raw = pd.read_csv(CORE)
    v, c = core["drive_voltage"], core["drive_current"]
    assert len(v) == len(raw) == len(c)  # no row dropped: DS5's core log has no defect
    # voltage = DC * VI; current = cM * sign(DC) (the VESC reports SIGN(vq) * iq)
    np.testing.assert_array_equal(
        v["value"].to_numpy(), raw["DC"].to_numpy() * raw["VI"].to_numpy()
    )
    np.testing.assert_array_equal(c["value"].to_numpy(), raw["cM"].to_numpy() * np.sign(raw["DC"]))
    stamp = raw["s"].to_numpy(np.int64) * 1_000_000_000 + raw["ns"].to_numpy(np.int64)
    np.testing.assert_array_equal(v["stamp_ns"].to_numpy(), stamp)
    assert v["t"].iloc[0] == 0.0 and np.all(np.diff(v["t"]) > 0)
    # the sign convention is the one the armature equation V = R I + k rpm supports:
    # with the signed current the fitted R is positive, with the raw cM it is negative
    X = np.column_stack([c["value"], raw["RPM"]])
    R_signed = np.linalg.lstsq(X, v["value"], rcond=None)[0][0]
    R_raw = np.linalg.lstsq(np.column_stack([raw["cM"], raw["RPM"]]), v["value"], rcond=None)[0][0]
    assert R_signed > 0 > R_raw


def test_segments_split_at_the_gap(core, segments):
    t = core["drive_voltage"]["t"].to_numpy()
    dt = float(np.median(np.diff(t)))
    cuts = np.flatnonzero(np.diff(t) > 5 * dt) + 1
    # DS5 has a 0.28 s and a 1.6 s gap back to back around t = 56.5 s: three pieces, the
    # middle one a single sample, which cannot be resampled and is dropped
    assert np.diff(np.r_[0, cuts, t.size]).tolist() == [1094, 1, 1131]
    assert len(segments) == 2
    for seg in segments:
        tt = seg["drive_voltage"]["t"].to_numpy()
        np.testing.assert_allclose(np.diff(tt), dt, rtol=1e-9)  # uniform grid at the median step
        assert not seg["drive_current"]["value"].isna().any()  # nothing bridged, nothing lost


def test_sample_rate_refuses_the_electrical_pole(segments):
    est, val = segments
    # a small motor's L/R is below 1 ms: declaring that bound, (10) is refused with the
    # rate it would need
    need = required_sample_rate_hz(1e3)
    with pytest.raises(
        IdentificationError, match=rf"too slow.*at least {need:.4g} Hz.*first_order"
    ):
        fit_motor_from_signals(
            est, "drive", source="DS5", validation_signals=val, fastest_time_constant_s=1e-3
        )


def test_reduced_model_is_reported_honestly(segments):
    est, val = segments
    f = fit_motor_from_signals(
        est,
        "drive",
        source="DS5",
        validation_signals=val,
        structure="first_order",
        input_delay_samples=-1,
    )
    # the reported fit % is the NRMSE of the reported series (nothing massaged)
    assert f.fit_percent_validation == pytest.approx(
        nrmse_fit_percent(f.current_val, f.simulated_val), rel=1e-12
    )
    assert f.validation_kind == "separate_log"
    # L cannot be identified at 19 Hz and the statement says so
    assert "L" in f.model.physical["not_identifiable"]
    assert "L is not identifiable" in f.model.physical["statement"]
    # the residuals are not white: the warning must be there (the linear model misses
    # the speed controller and the load)
    assert any("not white" in w for w in f.warnings)
    # the VESC's averaged current pairs with the duty of the same interval: the
    # advanced alignment explains the validation log better than the bench convention,
    # and only it gives a positive resistance (measured 16.6 % vs -2.3 %)
    f0 = fit_motor_from_signals(
        est, "drive", source="DS5", validation_signals=val, structure="first_order"
    )
    assert f.fit_percent_validation > f0.fit_percent_validation
    assert f.model.physical["parameters"]["R"]["value"] > 0
    assert any("physically impossible" in w for w in f0.warnings)
    json.dumps(f.report(), allow_nan=False)
