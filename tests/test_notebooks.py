"""Every notebook in notebooks/ runs top to bottom (its last cell asserts its claims)."""

from __future__ import annotations

import time
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


def test_there_are_notebooks():
    names = [nb.name for nb in NOTEBOOKS]
    assert {
        "01_block_diagram",
        "02_reproduce_paper",
        "03_variant_robot",
        "04_composite_control_general",
    } <= {n.removesuffix(".ipynb") for n in names}


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs(path: Path):
    nb = nbformat.read(path, as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), (
        f"{path.name} is committed with outputs"
    )
    client = NotebookClient(
        nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}
    )
    start = time.perf_counter()
    client.execute()
    elapsed = time.perf_counter() - start
    printed = "".join(
        out.get("text", "")
        for cell in nb.cells
        if cell.cell_type == "code"
        for out in cell.get("outputs", [])
        if out.get("name") == "stdout"
    )
    assert "all checks passed" in printed, f"{path.name}: its final checks did not report"
    print(f"{path.name}: {elapsed:.1f} s")
