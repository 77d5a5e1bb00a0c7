"""Tables: the reproduction table covers every SPEC §9 number; criteria; parameters; writers."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from test_plots_support import make_metrics, write_fusion_artifacts, write_id_artifacts

from carfuse.plots import tables as T
from carfuse.plots.style import PlotInputError
from carfuse.stages.tables import TABLES, run_table

SPEC = Path(__file__).resolve().parents[1].parent / "shared" / "paper" / "SPEC.md"

# The numbers of SPEC §9's table "Numbers stated in the text" (and T of §6, rank of §8).
SPEC_NUMBERS = [0.04, 0.07, 0.10, 0.12, 0.15, 0.005, 0.02, 0.04, 0.8, 0.0242, 0.0166]


def _num(id_):
    return next(n for n in T.PAPER_NUMBERS if n.id == id_)


def test_every_spec_section_9_number_has_a_row():
    values = [n.value for n in T.PAPER_NUMBERS if isinstance(n.value, float)]
    for v in SPEC_NUMBERS:
        assert any(np.isclose(v, w) for w in values), f"SPEC §9 number {v} has no row"
    assert {n.value for n in T.PAPER_NUMBERS if n.id.startswith("obs_rank")} == {9}
    assert len({n.id for n in T.PAPER_NUMBERS}) == len(T.PAPER_NUMBERS)


def test_the_rows_cover_the_numbers_in_the_spec_file_itself():
    """Read SPEC §9's table from /work/shared (skipped when absent): nothing left out."""
    if not SPEC.is_file():
        pytest.skip(f"{SPEC} absent")
    text = SPEC.read_text(encoding="utf-8")
    sec = text.split("Numbers stated in the text", 1)[1].split("## 10.", 1)[0]
    stated = set()
    for line in sec.splitlines():
        if line.startswith("|") and not line.startswith("|---"):
            paper = line.strip("|").split("|")[-1]
            stated |= {
                float(x)
                for x in re.findall(r"(?<![\w.])(\d+\.\d+|\d+)(?![\w.])", paper)
                if x not in ("20",)
            }  # "~20 s" is the run length row, checked apart
    values = {round(float(n.value), 6) for n in T.PAPER_NUMBERS if isinstance(n.value, float)}
    missing = {v for v in stated if round(v, 6) not in values and v not in (0.2,)}
    # 0.2 is "-0.2/T", the same statement as a = 0.8
    assert not missing, f"SPEC §9 numbers without a row: {sorted(missing)}"


@pytest.mark.parametrize(
    ("id_", "ours", "verdict"),
    [
        ("kf_err_x", 0.0399, "yes"),  # < 0.04
        ("kf_err_x", 0.04, "no"),  # strict
        ("acc_err_x", 0.13, "yes"),  # 0.10 ± 30 % = [0.07, 0.13]
        ("acc_err_x", 0.131, "no"),
        ("acc_err_x", 0.069, "no"),
        ("kf_err_theta", 0.0001, "yes"),  # ≤ 0.005 · 1.3 = 0.0065: smaller is fine
        ("kf_err_theta", 0.0066, "no"),
        ("tacho_a", 0.849, "yes"),  # 0.8 ± 0.05
        ("tacho_a", 0.851, "no"),
        ("obs_rank_min", 9, "yes"),
        ("obs_rank_min", 10, "no"),
        ("sample_time", 0.048, "yes"),
        ("accx_model", "random_walk_plus_white", "yes"),
        ("accx_model", "gauss_markov", "no"),
        ("accx_var", 1.2e-6, "n/a"),
        ("kf_err_y", None, "missing"),
    ],
)
def test_criteria(id_, ours, verdict):
    assert T.judge(_num(id_), ours) == verdict


def test_a_string_where_a_number_is_needed_is_an_error():
    with pytest.raises(PlotInputError, match="fusion.paper.kf_observable.pos_err_x_max_m"):
        T.judge(_num("kf_err_x"), "small")


def test_reproduction_table_puts_ours_beside_the_paper():
    m = make_metrics()
    df = T.reproduction_table(m)
    assert list(df["id"]) == [n.id for n in T.PAPER_NUMBERS]
    row = df.set_index("id").loc["kf_err_x"]
    assert row["ours"] == m["fusion.paper.kf_observable.pos_err_x_max_m"] == 0.01
    assert row["criterion"] == "< 0.04 m" and row["reproduced"] == "yes"
    assert row["ours_mc_median"] == pytest.approx(0.011) and row["reproduced_mc"] == "yes"
    assert df.set_index("id").loc["tacho_a", "reproduced_mc"] == "n/a"  # no MC counterpart
    # the synthetic errors are chosen inside every criterion: all judged rows say yes
    judged = df[~df["reproduced"].isin(["n/a"])]
    assert set(judged["reproduced"]) == {"yes"}, judged[["id", "ours", "reproduced"]]
    m2 = {k: v for k, v in m.items() if not k.startswith("fusion.")}
    m2["fusion.paper.kf_observable.pos_err_x_max_m"] = 0.05
    df2 = T.reproduction_table(m2).set_index("id")
    assert df2.loc["kf_err_x", "reproduced"] == "no"
    assert df2.loc["kf_err_y", "reproduced"] == "missing"
    assert df2.loc["kf_err_x", "reproduced_mc"] == "missing"


def test_parameters_from_the_three_layouts(tmp_path):
    from carfuse.artifacts import read_json_artifact

    ids = write_id_artifacts(tmp_path)
    arts = [(st, p.stem, read_json_artifact(p)) for st, ps in ids.items() for p in ps]
    df = T.parameters_table(arts)
    b1 = df[(df["subject"] == "drive") & (df["parameter"] == "b1")].iloc[0]
    # layout B: se from the covariance diagonal (25 → 5), interval value ± 1.96 se
    assert b1["se"] == pytest.approx(5.0)
    assert (b1["ci95_low"], b1["ci95_high"]) == pytest.approx(
        (1000 - 1.96 * 5, 1000 + 1.96 * 5), abs=0.01
    )
    assert b1["ci95_covers_truth"] and b1["rel_error"] == 0.0
    a1 = df[(df["subject"] == "drive") & (df["parameter"] == "a1")].iloc[0]
    assert a1["rel_error"] == pytest.approx(1e-3)  # 1001 vs 1000
    iz = df[df["parameter"] == "I_z"].iloc[0]  # layout A with an explicit interval
    assert (iz["ci95_low"], iz["ci95_high"], iz["unit"]) == (0.07, 0.09, "kg m^2")
    tach = df[df["subject"] == "tachometer"]  # layout C: only the fields with an se
    assert sorted(tach["parameter"]) == ["a", "k2"]
    with pytest.raises(PlotInputError, match="noise/x: no parameter estimates.*fields"):
        T.extract_parameters({"data": {"model": "white", "n": 3}}, "noise/x")
    unnamed = {"data": {"coefficients": {"a": 1.0, "b": 2.0}, "covariance": np.eye(2).tolist()}}
    with pytest.raises(PlotInputError, match="m/x: 'covariance' given without the list"):
        T.extract_parameters(unnamed, "m/x")


def test_estimator_tables_pivot_the_flat_metrics():
    m = make_metrics()
    single = T.estimator_table(m)
    assert list(single["estimator"]) == [
        "odometry",
        "accelerometer",
        "compass",
        "kf_full",
        "kf_observable",
        "rts",
        "ukf",
    ]
    assert list(single.columns[:5]) == [
        "run",
        "estimator",
        "pos_err_x_max_m",
        "pos_err_y_max_m",
        "heading_err_max_rad",
    ]
    kf = single.set_index("estimator").loc["kf_observable"]
    assert kf["nees_in_bounds_fraction"] == 0.95
    assert np.isnan(single.set_index("estimator").loc["compass", "pos_err_x_max_m"])
    assert set(single["run"]) == {"paper"}
    # a second run adds its rows after the first run's, the runs in key order
    m2 = {**m, "fusion.ds1.kf_full.pos_err_x_max_m": 3.0}
    two = T.estimator_table(m2)
    assert list(two["run"]) == ["paper"] * 7 + ["ds1"]
    assert two.iloc[-1]["pos_err_x_max_m"] == 3.0
    mc = T.monte_carlo_table(m)
    assert "pos_err_x_max_m_median" in mc.columns and "observability" not in set(mc["estimator"])


def test_writers_are_deterministic_and_the_csv_round_trips(tmp_path):
    df = T.reproduction_table(make_metrics())
    paths = [tmp_path / f"r.{e}" for e in ("csv", "md", "tex", "html")]
    T.write_table(df, paths, "Reproduction", {"stage": "tables"})
    first = [p.read_bytes() for p in paths]
    T.write_table(df, paths, "Reproduction", {"stage": "tables"})
    assert first == [p.read_bytes() for p in paths]
    back = pd.read_csv(paths[0], keep_default_na=False)
    assert list(back.columns) == list(df.columns)
    ours = pd.to_numeric(back["ours"].where(back["ours"] != ""), errors="coerce")
    num = df["ours"].map(lambda v: v if isinstance(v, (int, float)) else np.nan).astype(float)
    np.testing.assert_array_equal(ours.to_numpy()[:2], num.to_numpy()[:2])  # exact floats
    md = paths[1].read_text()
    assert md.count("\n| ") == len(df) + 1 and "\\|error\\|" in md  # '|' escaped in cells
    tex = paths[2].read_text()
    assert r"\toprule" in tex and r"30 \%" in tex and r"kf\_err\_x" in tex
    assert "<table>" in paths[3].read_text()
    assert (tmp_path / "r.csv.meta.json").is_file()
    assert not (tmp_path / "r.md.meta.json").exists()
    with pytest.raises(PlotInputError, match="table format '.xls'"):
        T.write_table(df, [tmp_path / "r.xls"], "x")


def test_run_table_writes_every_group_of_every_table(tmp_path):
    paths = write_fusion_artifacts(tmp_path)
    ids = write_id_artifacts(tmp_path)
    for table, groups in TABLES.items():
        outputs = {g: [tmp_path / "tables" / f"{g}.{e}" for e in ("csv", "md")] for g in groups}
        inputs = {"metrics": str(paths["metrics"])}
        if table == "parameters":
            inputs |= {k: [str(p) for p in v] for k, v in ids.items()}
        written = run_table(table, inputs, outputs, log=tmp_path / f"{table}.log")
        assert set(written) == set(groups)
        for files in written.values():
            assert all(f.is_file() and f.stat().st_size > 0 for f in files)
    rep = pd.read_csv(tmp_path / "tables" / "reproduction.csv")
    assert len(rep) == len(T.PAPER_NUMBERS)
    with pytest.raises(PlotInputError, match="outputs .*'reproduction'.* not given"):
        run_table("reproduction", {"metrics": str(paths["metrics"])}, {})


def test_reproduction_table_places_the_headline_run_in_the_mc_distribution():
    base = "fusion.mc.accelerometer.pos_err_x_max_m"
    m = {
        "fusion.paper.accelerometer.pos_err_x_max_m": 0.44,
        f"{base}_median": 0.10,
        f"{base}_p5": 0.03,
        f"{base}_p95": 0.35,
        f"{base}_headline_quantile": 0.98,
    }
    row = T.reproduction_table(m).set_index("id").loc["acc_err_x"]
    assert row["ours_mc"] == "0.1 [0.03, 0.35]"
    assert row["headline_quantile"] == 0.98 and row["headline_typical"] == "no"
    assert row["reproduced_mc"] == "yes" and row["reproduced"] == "no"
    # without a campaign: nothing to place
    row = T.reproduction_table({"fusion.paper.accelerometer.pos_err_x_max_m": 0.1}).iloc[4]
    assert row["ours_mc"] == "" and row["headline_typical"] == "n/a"
