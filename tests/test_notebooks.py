"""Every notebook executes top to bottom from a clean kernel (nbclient + ipykernel).

The notebooks carry their own checks (``assert`` cells on the numbers they show), so running
them tests more than "no exception". They are committed with outputs stripped; that is
checked too.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"
# The model notebook is quick (~15 s); the others run solvers and sweeps (about a minute).
QUICK = {"01_model.ipynb"}


def _params():
    for path in sorted(NOTEBOOKS.glob("*.ipynb")):
        marks = [] if path.name in QUICK else [pytest.mark.heavy]
        yield pytest.param(path, id=path.stem, marks=marks)


def test_notebooks_exist():
    names = {p.name for p in NOTEBOOKS.glob("*.ipynb")}
    assert "01_model.ipynb" in names


@pytest.mark.parametrize("path", list(_params()))
def test_notebook_is_stripped(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, path.name


@pytest.mark.parametrize("path", list(_params()))
def test_notebook_executes(path, tmp_path, monkeypatch):
    """Run in a fresh kernel; the notebook's own asserts check its numbers. Budget: 2 min."""
    # Headless plots in the kernel; generated files (sweep tables) go to a temporary folder.
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.setenv("ACROBOT_OCP_NOTEBOOK_OUT", str(tmp_path))
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(
        nb,
        timeout=300,
        kernel_name="python3",
        resources={"metadata": {"path": str(NOTEBOOKS)}},
    )
    start = time.perf_counter()
    client.execute()  # raises CellExecutionError naming the cell and the traceback
    elapsed = time.perf_counter() - start
    errors = [
        out
        for cell in nb.cells
        if cell.cell_type == "code"
        for out in cell.outputs
        if out.get("output_type") == "error"
    ]
    assert not errors
    print(f"{path.name}: {elapsed:.1f} s")
