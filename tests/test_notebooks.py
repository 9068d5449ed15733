"""The notebooks stay runnable: each is executed, and each .ipynb matches its py:percent script.

Every ``notebooks/NN_name.py`` (jupytext py:percent) is paired with
``notebooks/NN_name.ipynb``; the pair must hold the same cells, the committed
``.ipynb`` carries no outputs, and the notebook runs top to bottom in a fresh
``python3`` kernel with the notebooks folder as working directory.
"""

from __future__ import annotations

from pathlib import Path

import jupytext
import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"
SCRIPTS = sorted(NOTEBOOKS.glob("[0-9][0-9]_*.py"))
PAIRED = sorted(NOTEBOOKS.glob("[0-9][0-9]_*.ipynb"))

#: Seconds a single cell may take before the run counts as failed (a stuck
#: solver, not a slow machine: each notebook runs in well under a minute).
CELL_TIMEOUT_S = 600


def _cells(nb) -> list[tuple[str, str]]:
    return [(cell.cell_type, cell.source.strip()) for cell in nb.cells]


def test_every_script_has_its_notebook():
    assert SCRIPTS, f"no notebooks found in {NOTEBOOKS}"
    assert [p.stem for p in SCRIPTS] == [p.stem for p in PAIRED]


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.stem)
def test_notebook_matches_its_script(script):
    ipynb = script.with_suffix(".ipynb")
    from_script = jupytext.read(script)
    from_notebook = jupytext.read(ipynb)
    assert _cells(from_notebook) == _cells(from_script), (
        f"{ipynb.name} differs from {script.name}; run `jupytext --sync notebooks/{script.name}`"
    )
    assert from_notebook.metadata.get("kernelspec", {}).get("name") == "python3"


@pytest.mark.parametrize("ipynb", PAIRED, ids=lambda p: p.stem)
def test_notebook_is_committed_without_outputs(ipynb):
    nb = nbformat.read(ipynb, as_version=4)
    with_outputs = [k for k, cell in enumerate(nb.cells)
                    if cell.cell_type == "code" and (cell.outputs or cell.execution_count is not None)]
    assert with_outputs == [], f"{ipynb.name}: cells {with_outputs} carry outputs; strip them before committing"


@pytest.mark.parametrize("ipynb", PAIRED, ids=lambda p: p.stem)
def test_notebook_runs(ipynb):
    nb = nbformat.read(ipynb, as_version=4)
    client = NotebookClient(nb, timeout=CELL_TIMEOUT_S, kernel_name="python3",
                            resources={"metadata": {"path": str(NOTEBOOKS)}})
    client.execute()  # raises CellExecutionError, naming the cell, on any error
    ran = [cell for cell in nb.cells if cell.cell_type == "code"]
    assert ran and all(cell.execution_count is not None for cell in ran)
