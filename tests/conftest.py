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
SHARED_DATA = REPO.parent / "shared" / "data"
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
SLOW_TESTS: tuple[str, ...] = ()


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
