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
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from carfuse.ident.adapters import load_f1tenth_core, split_at_gaps, uniform_segments
from carfuse.ident.motor import (
    IdentificationError,
    fit_motor_from_signals,
    nrmse_fit_percent,
    required_sample_rate_hz,
)

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
CORE = DATA / "f1tenth-frictionmaps" / "DS5" / "coreData.csv"

pytestmark = pytest.mark.realdata


@pytest.fixture(scope="module")
def core():
    if not CORE.exists():
        pytest.skip(f"{CORE} not available")
    return load_f1tenth_core(CORE)


@pytest.fixture(scope="module")
def segments(core):
    return uniform_segments(core, "drive", source=str(CORE))


def test_adapter_conversions(core):
    raw = pd.read_csv(CORE)
    v, c = core["drive_voltage"], core["drive_current"]
    assert len(v) == len(raw) == len(c)
    # voltage = DC * VI; current = cM * sign(DC) (the VESC reports SIGN(vq) * iq)
    np.testing.assert_array_equal(
        v["value"].to_numpy(), raw["DC"].to_numpy() * raw["VI"].to_numpy()
    )
    np.testing.assert_array_equal(c["value"].to_numpy(), raw["cM"].to_numpy() * np.sign(raw["DC"]))
    stamp = raw["s"].to_numpy(np.int64) * 1_000_000_000 + raw["ns"].to_numpy(np.int64)
    np.testing.assert_array_equal(v.attrs["stamp_ns"], stamp)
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
    parts = split_at_gaps(t, 5 * dt)
    # DS5 has a 0.28 s and a 1.6 s gap back to back around t = 56.5 s: three pieces, the
    # middle one a single sample, which cannot be resampled and is dropped
    assert [sl.stop - sl.start for sl in parts] == [1094, 1, 1131]
    assert len(segments) == 2
    for seg in segments:
        tt = seg["drive_voltage"]["t"].to_numpy()
        np.testing.assert_allclose(np.diff(tt), dt, rtol=1e-9)  # uniform grid at the median step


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


def test_adapter_errors(tmp_path):
    bad = tmp_path / "core.csv"
    bad.write_text(",s,ns,cM,DC\n0,1,0,1.0,0.1\n")
    with pytest.raises(IdentificationError, match=r"core\.csv.*column 'VI' is missing"):
        load_f1tenth_core(bad)
    bad.write_text(",s,ns,cM,DC,VI\n0,1,5,1.0,0.1,12\n0,1,5,1.0,0.1,12\n")
    with pytest.raises(IdentificationError, match="not increasing"):
        load_f1tenth_core(bad)
    bad.write_text(",s,ns,cM,DC,VI\n0,1,5,x,0.1,12\n")
    with pytest.raises(IdentificationError, match="column 'cM'"):
        load_f1tenth_core(bad)
    with pytest.raises(IdentificationError, match="file not found"):
        load_f1tenth_core(tmp_path / "missing.csv")
