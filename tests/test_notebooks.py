"""Every notebook in notebooks/ runs headless without an error (executed with nbclient)."""

import os
import sys
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

from vhgrasp.paths import REPO_ROOT

NOTEBOOKS = sorted((REPO_ROOT / "notebooks").glob("*.ipynb"))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs_without_error(path: Path, monkeypatch):
    # The "python3" kernel must run on this interpreter (the venv with vhgrasp):
    # jupyter_client maps a kernel argv of "python" to sys.executable, and the
    # venv's bin goes first on PATH for any kernel spec that names python3.
    monkeypatch.setenv("PATH", os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", ""))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    notebook = nbformat.read(path, as_version=4)
    client = NotebookClient(
        notebook,
        kernel_name="python3",
        timeout=300,
        resources={"metadata": {"path": str(path.parent)}},
    )
    client.execute()  # raises CellExecutionError with the failing cell's traceback
    errors = [
        output
        for cell in notebook.cells
        if cell.cell_type == "code"
        for output in cell.get("outputs", [])
        if output.get("output_type") == "error"
    ]
    assert not errors
