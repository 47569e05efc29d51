"""notebooks/02_monte_carlo.ipynb runs on a tiny batch and is stored without outputs."""

import pathlib
import re

import nbformat
from nbclient import NotebookClient

ROOT = pathlib.Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "notebooks" / "02_monte_carlo.ipynb"


def test_notebook_is_stored_without_outputs():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None


def test_notebook_runs_on_a_small_batch(monkeypatch):
    monkeypatch.setenv("PYTHONPATH", str(ROOT))
    monkeypatch.setenv("FASJAX_NB_SAMPLES", "4")
    monkeypatch.setenv("FASJAX_NB_HORIZON", "0.2")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    NotebookClient(nb, kernel_name="python3", timeout=300,
                   resources={"metadata": {"path": str(ROOT)}}).execute()
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code"
                   for o in c.outputs)
    assert "6 cells x 4 draws = 24 scenarios" in text
    assert "True 6 chunks computed; 48 rollouts" in text
    assert "second call computed 0 chunks" in text
    stored, again = re.search(r"stored max\|e_x\| (\S+)  simulated again (\S+)", text).groups()
    assert abs(float(stored) - float(again)) <= 1e-4 * float(stored)  # the same trajectory
    images = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
              if "image/png" in o.get("data", {})]
    assert len(images) >= 3
