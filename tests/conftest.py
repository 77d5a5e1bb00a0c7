"""Shared fixtures: the repository paths, the default config, the shared data folder."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import pytest
import yaml

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

REPO = Path(__file__).resolve().parents[1]
# ../shared/data beside the checkout; a git worktree one level deeper (wt/<name>) sees
# the same folder two levels up.
_CANDIDATES = (REPO.parent / "shared" / "data", REPO.parents[1] / "shared" / "data")
SHARED_DATA = next((p for p in _CANDIDATES if p.is_dir()), _CANDIDATES[0])
SCHEMA = REPO / "workflow" / "schemas" / "config.schema.yaml"


@pytest.fixture(scope="session")
def repo() -> Path:
    return REPO


@pytest.fixture(scope="session")
def schema_path() -> Path:
    return SCHEMA


@pytest.fixture()
def default_config() -> dict:
    """A fresh copy of config/config.yaml (tests may modify it)."""
    return yaml.safe_load((REPO / "config" / "config.yaml").read_text())


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """../shared/data beside the checkout; tests needing it skip when absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared data folder {SHARED_DATA} is absent")
    return SHARED_DATA


# Tests measured slow (> ~10 s each with `pytest --durations`, 2 shared cores) in files
# whose owners have not marked them yet: marked `slow` here so that `make test-fast`
# (-m "not slow") leaves them out while `make test` runs everything. Node ids; a
# parametrised test is matched with all its parameter sets. Move a mark into its file
# (`@pytest.mark.slow`) and drop it here.
# Measured at c499aeb under load ~12 (pytest -p <timer>, seconds of the call):
SLOW_TESTS: tuple[str, ...] = (
    # one CI pipeline run (module fixture, 2-9 min) and a rerun from it
    "tests/test_regression_ci.py::test_ci_run_matches_baseline",
    "tests/test_regression_ci.py::test_ci_profile_overrides_key_by_key",
    "tests/test_regression_ci.py::test_deliberate_regression_fails_with_table",
    "tests/test_notebooks.py::test_notebook_runs_top_to_bottom",  # 18 s, 31 s
    "tests/test_ident_motor.py::test_interval_calibration_over_seeds",  # 28 s
    "tests/test_ident_vehicle.py::test_standard_errors_are_honest_across_seeds",  # 27 s
    "tests/test_ident_vehicle.py::test_two_logs_shrink_the_standard_errors",  # 10 s
    "tests/test_ident_vehicle_simlog.py::test_generator_torques_satisfy_regressor_equation",  # 19 s
    "tests/test_noise_analysis.py::test_project_stationary_scenario_end_to_end",  # 17 s
    "tests/test_import_csv.py::test_import_rule_through_snakemake",  # 15 s
    "tests/test_badlogs.py::test_failed_import_leaves_nothing_in_results",  # 12 s
)


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """Add the ``slow`` mark to :data:`SLOW_TESTS` (before ``-m`` deselects)."""
    found = set()
    for item in items:
        base = item.nodeid.split("[", 1)[0]
        if base in SLOW_TESTS:
            item.add_marker(pytest.mark.slow)
            found.add(base)
    files = {item.nodeid.split("::", 1)[0] for item in items}
    stale = [t for t in SLOW_TESTS if t.split("::", 1)[0] in files and t not in found]
    if stale and len(items) > 1:
        warnings.warn(
            f"tests/conftest.py SLOW_TESTS names no collected test: {stale}", stacklevel=1
        )
