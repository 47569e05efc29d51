"""Shared steps of the notebook tests: read a notebook, check it is stored clean, run it."""

from __future__ import annotations

import pathlib

import nbformat
from nbclient import NotebookClient

ROOT = pathlib.Path(__file__).resolve().parents[1]


def read(name: str) -> nbformat.NotebookNode:
    """notebooks/<name> as stored."""
    return nbformat.read(ROOT / "notebooks" / name, as_version=4)


def assert_stored_without_outputs(name: str) -> None:
    """Every code cell of the stored notebook has no outputs and no execution count."""
    for cell in read(name).cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None


def execute(name: str) -> tuple[nbformat.NotebookNode, str]:
    """Run the notebook top to bottom from the repository root (the caller sets the
    environment); return it with its outputs and the text of all its stream outputs."""
    nb = read(name)
    NotebookClient(nb, kernel_name="python3", timeout=900,
                   resources={"metadata": {"path": str(ROOT)}}).execute()
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code"
                   for o in c.outputs)
    return nb, text
