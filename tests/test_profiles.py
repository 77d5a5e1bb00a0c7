"""Every shipped profile through Snakemake (issue 13 item 7).

* Dry run (``-n``) of every ``config/*.yaml`` but ``config.yaml``, from a clean scratch
  working directory with ``-d``: the DAG builds (no ``InputFunctionException``, no
  missing rule), and the Snakefile finds ``config/config.yaml`` beside itself. When a
  profile's recorded data are absent, the CSV files its ``import.csv`` names are
  created empty in a scratch ``data_dir`` (building the DAG only checks that inputs
  exist), so the DAG is tested on every machine.
* Where the shared data are present, the F1TENTH profile runs end to end with the
  README's command (plus ``-d``, so nothing is written into the checkout) and writes
  per-run estimates, TUM files and the real-log table.
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from conftest import REPO, SHARED_DATA

SNAKEMAKE = Path(sys.executable).with_name("snakemake")
PROFILES = sorted(p.name for p in (REPO / "config").glob("*.yaml") if p.name != "config.yaml")
#: The README's command for the F1TENTH profile (README.md, "Run on your own robot").
README_F1TENTH = re.compile(r"snakemake --cores 2 --configfile config/f1tenth\.yaml --config (\S+)")


def _snakemake(workdir: Path, *args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(SNAKEMAKE), "-s", str(REPO / "Snakefile"), "-d", str(workdir), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=REPO,  # the README's commands run from the repository root
        env={
            "OPENBLAS_NUM_THREADS": "1",
            "MPLBACKEND": "Agg",
            "PATH": f"{SNAKEMAKE.parent}:/usr/bin:/bin",
            "HOME": str(workdir),
            "PYTHONPATH": os.environ.get("PYTHONPATH", ""),
        },
    )


def _placeholder_data(profile: dict, root: Path) -> Path:
    """Empty files at every CSV path of ``import.csv`` (for the DAG only)."""
    for entry in (profile.get("import") or {}).get("csv", {}).values():
        for f in entry["files"].values():
            p = root / entry["subdir"] / f["path"]
            p.parent.mkdir(parents=True, exist_ok=True)
            p.touch()
    return root


def _data_args(name: str, profile: dict, scratch: Path) -> list[str]:
    if "data_dir" not in profile:
        return []
    real = SHARED_DATA / Path(profile["data_dir"]).name
    data = real if real.is_dir() else _placeholder_data(profile, scratch / "data")
    return ["--config", f"data_dir={data}"]


@pytest.mark.parametrize("name", PROFILES)
def test_profile_dag_builds(name, tmp_path):
    """``snakemake -n`` of the profile from an empty working directory succeeds."""
    profile = yaml.safe_load((REPO / "config" / name).read_text())
    wd = tmp_path / "run"
    wd.mkdir()
    res = _snakemake(
        wd,
        "-n",
        "--cores",
        "1",
        "--configfile",
        f"config/{name}",
        *_data_args(name, profile, tmp_path),
    )
    out = res.stdout + res.stderr
    assert res.returncode == 0, out[-3000:]
    assert "Exception" not in out, out[-3000:]
    # the job table lists the final target: the whole DAG was built
    assert re.search(r"^all\s+1$", out, re.M), out[-3000:]


def test_shipped_profiles_found():
    """The parametrisation is not empty (a glob that matches nothing tests nothing)."""
    assert {"f1tenth.yaml", "husky.yaml"} <= set(PROFILES)


def test_readme_command_is_the_tested_one():
    """The README still shows the F1TENTH command the end-to-end test runs."""
    assert README_F1TENTH.search((REPO / "README.md").read_text())


@pytest.mark.slow
@pytest.mark.realdata
def test_f1tenth_end_to_end(tmp_path):
    """The README's F1TENTH command runs on the real logs and writes every run's outputs."""
    data = SHARED_DATA / "f1tenth-frictionmaps"
    if not data.is_dir():
        pytest.skip(f"{data} is absent")
    m = README_F1TENTH.search((REPO / "README.md").read_text())
    assert m, "README.md lost the F1TENTH command"
    # the README's data_dir is relative to the repository root (its working directory)
    key, value = m.group(1).split("=", 1)
    assert key == "data_dir"
    data_dir = (REPO / value).resolve() if (REPO / value).is_dir() else data
    wd = tmp_path / "run"
    wd.mkdir()
    res = _snakemake(
        wd,
        "--cores",
        "2",
        "--configfile",
        "config/f1tenth.yaml",
        "--config",
        f"data_dir={data_dir}",
        timeout=1800,
    )
    assert res.returncode == 0, (res.stdout + res.stderr)[-4000:]
    profile = yaml.safe_load((REPO / "config" / "f1tenth.yaml").read_text())
    runs = profile["logs"]["evaluation"]
    assert isinstance(runs, dict) and len(runs) >= 5
    for run in runs:
        d = wd / "results" / "fusion" / run
        assert (d / "estimates.parquet").is_file(), run
        tums = sorted(d.glob("*.tum"))
        assert tums, run
        first = tums[0].read_text().splitlines()[0].split()
        assert len(first) == 8  # timestamp x y z qx qy qz qw
    assert (wd / "results" / "tables" / "fusion_floors.csv").is_file()
    assert (wd / "results" / "metrics.json").is_file()


def test_config_readme_worked_example_is_a_valid_profile():
    """The recorded-log settings example of config/README.md validates and parses."""
    from snakemake.utils import update_config

    from carfuse.config import validate_config
    from carfuse.fusion.noise_model import NoiseModel
    from carfuse.stages.fusion import evaluation_runs

    text = (REPO / "config" / "README.md").read_text()
    block = text.split("Worked example (a car with a CAN", 1)[1].split("```yaml\n", 1)[1]
    example = yaml.safe_load(block.split("```", 1)[0])
    cfg = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    update_config(cfg, example)
    validate_config(cfg, REPO / "workflow" / "schemas" / "config.schema.yaml", source="example")
    assert list(evaluation_runs(cfg["logs"])) == ["morning", "evening"]
    noise = NoiseModel.from_sensor_dicts(example["noise"]["fallback"], 0.02)
    assert noise.white("compass") == pytest.approx(1e-4)
    # scale = 1 / steering ratio; offset = -(raw angle when straight) * scale
    pot = example["topic_map"]["potentiometer"]
    assert pot["scale"] == pytest.approx(1 / 15.3)
    assert pot["offset"] == pytest.approx(-0.8 * math.pi / 180 / 15.3, rel=1e-4)
