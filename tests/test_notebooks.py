"""The notebooks run top to bottom against a small run, and are stored without outputs."""

from __future__ import annotations

import copy
import sys
from pathlib import Path

import nbformat
import pytest
import yaml
from test_plots_support import write_fusion_artifacts

from carfuse.stages.params import scenario_params
from carfuse.stages.simulate import run_simulate

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((REPO / "notebooks").glob("[0-9][0-9]-*.ipynb"))


def test_the_numbered_notebooks_are_there():
    assert [p.name for p in NOTEBOOKS] == ["01-explore-logs.ipynb", "02-fusion-walkthrough.ipynb"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_is_stored_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    for k, cell in enumerate(nb.cells):
        if cell.cell_type == "code":
            assert cell.outputs == [], f"{path.name}: cell {k} has outputs (strip them)"
            assert cell.execution_count is None, f"{path.name}: cell {k} has an execution count"


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    """results/ of a small run: a 3 s paper bag (real simulate stage) + fusion artifacts.

    The fusion artifacts are synthetic (tests/test_plots_support.py) until the fusion
    stage is in the workflow; they follow the same contract.
    """
    cfg = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    root = tmp_path_factory.mktemp("nb") / "results"
    params = copy.deepcopy(scenario_params(cfg, "paper"))
    params["scenario"]["duration_s"] = 3.0
    (root / "simulate").mkdir(parents=True)
    run_simulate("paper", params, root / "simulate" / "paper.mcap", root / "simulate" / "m.json")
    write_fusion_artifacts(root)
    return root


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_runs_top_to_bottom(path, small_run, monkeypatch):
    from nbclient import NotebookClient

    monkeypatch.setenv("CARFUSE_RESULTS", str(small_run))
    monkeypatch.setenv("CARFUSE_CONFIG", str(REPO / "config" / "config.yaml"))
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "1")
    nb = nbformat.read(path, as_version=4)
    # a last cell (in memory only) reports the kernel's environment (sys.prefix: the
    # venv's folder, where a resolved interpreter path would be the base Python's)
    nb.cells.append(nbformat.v4.new_code_cell("import sys; print(sys.prefix)"))
    # kernel "python3" is ipykernel's own spec: jupyter_client starts it with
    # sys.executable, i.e. the interpreter running the tests (the project's .venv)
    client = NotebookClient(
        nb, timeout=120, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}
    )
    client.execute()
    errors = [
        o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"
    ]
    assert not errors
    # the figures are displayed as images, not as "<Figure ...>" text
    pngs = [
        o
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.outputs
        if "image/png" in o.get("data", {})
    ]
    assert len(pngs) >= 2, f"{path.name}: {len(pngs)} figures displayed"
    kernel_prefix = nb.cells[-1].outputs[0]["text"].strip()
    assert kernel_prefix == sys.prefix, "the kernel does not run in the tests' environment"
