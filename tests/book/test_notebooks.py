"""Every narrative notebook is stored without outputs and runs top to bottom without error.

Notebooks end with an assertion cell of their claim's numerical check, so executing them tests the claims. They are
executed by :func:`orbitlib.tools.notebooks.execute_notebook` into ``book/notebooks/``, the copies the book renders:
``make test`` and ``make book`` share one execution, and a notebook whose inputs did not change is not run again.
"""

from pathlib import Path

import nbformat
import pytest

from orbitlib.tools.notebooks import execute_notebook, notebook_key

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
EXECUTED = ROOT / "book" / "notebooks"


def test_there_are_notebooks():
    assert NOTEBOOKS


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_stored_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, f"{path.name}: strip outputs before committing"


@pytest.mark.notebooks
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_executes(path):
    run = execute_notebook(path, EXECUTED)
    nb = nbformat.read(run.output, as_version=4)
    assert nb.metadata["orbit_companion"]["key"] == notebook_key(path)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert all(c.execution_count is not None for c in code if c.source.strip()), "a cell did not run"
    assert not [o for c in code for o in c.outputs if o.output_type == "error"]
