"""The notebooks: each runs without a cell error in quick mode, and is committed without outputs."""

import os

import pytest

nbformat = pytest.importorskip("nbformat")

NOTEBOOKS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "notebooks")
CELL_TIMEOUT_S = 600
# Notebook -> modules it needs beyond the package and the test extras.
NEEDS = {
    "01_paper_examples.ipynb": ("matplotlib",),
    "02_explore.ipynb": ("matplotlib", "plotly"),
    "03_regions.ipynb": ("matplotlib",),
}


def _read(name):
    return nbformat.read(os.path.join(NOTEBOOKS, name), as_version=4)


def test_every_notebook_is_listed():
    assert sorted(f for f in os.listdir(NOTEBOOKS) if f.endswith(".ipynb")) == sorted(NEEDS)


@pytest.mark.parametrize("name", sorted(NEEDS))
def test_committed_without_outputs(name):
    nb = _read(name)
    nbformat.validate(nb)
    for i, cell in enumerate(nb.cells):
        if cell.cell_type == "code":
            assert cell.outputs == [], f"{name}: code cell {i} has outputs"
            assert cell.execution_count is None, f"{name}: code cell {i} has an execution count"


@pytest.mark.parametrize("name", sorted(NEEDS))
def test_runs_in_quick_mode(name, monkeypatch):
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    for module in NEEDS[name]:
        pytest.importorskip(module)
    monkeypatch.setenv("JAXGRASP_NOTEBOOK_QUICK", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = _read(name)
    client = nbclient.NotebookClient(
        nb,
        timeout=CELL_TIMEOUT_S,
        kernel_name="python3",
        resources={"metadata": {"path": NOTEBOOKS}},
    )
    try:
        client.execute()
    except nbclient.exceptions.CellExecutionError as err:
        pytest.fail(f"{name}: a cell failed:\n{err}")
    errors = [
        (i, out)
        for i, cell in enumerate(nb.cells)
        if cell.cell_type == "code"
        for out in cell.outputs
        if out.get("output_type") == "error"
    ]
    assert not errors, f"{name}: cell {errors[0][0]} raised {errors[0][1].get('ename')}"
    ran = [cell for cell in nb.cells if cell.cell_type == "code"]
    assert all(cell.execution_count is not None for cell in ran), f"{name}: a cell did not run"
