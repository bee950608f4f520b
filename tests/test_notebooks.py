"""Every notebook in notebooks/ runs top to bottom (its last cell asserts its claims).

The notebooks take their simulated horizon from ``$WMR_NOTEBOOK_T_FINAL``
(each its own default, the paper's 20 s, when it is not set): the fast step
runs every notebook at :data:`SHORT` seconds, where each asserts what holds
at any horizon (the library's numbers for that horizon, the limits); the slow
step (``-m slow``) runs them in full, with the claims that need 20 s.
"""

from __future__ import annotations

import time
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
IDS = [p.stem for p in NOTEBOOKS]
#: The fast step's horizon (s): before the Section 3.3 events (5 s, 8 s), and
#: long enough for the posture errors to settle (|q| < 0.05 from about 3 s).
SHORT = 3.0


def test_there_are_notebooks():
    names = [nb.name for nb in NOTEBOOKS]
    assert {
        "01_block_diagram",
        "02_reproduce_paper",
        "03_variant_robot",
        "04_composite_control_general",
    } <= {n.removesuffix(".ipynb") for n in names}


def test_every_notebook_takes_its_horizon_from_the_variable():
    for path in NOTEBOOKS:
        text = path.read_text(encoding="utf-8")
        assert "WMR_NOTEBOOK_T_FINAL" in text, f"{path.name} has a fixed horizon"


def _run(path: Path, monkeypatch, t_final: float | None) -> None:
    nb = nbformat.read(path, as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), (
        f"{path.name} is committed with outputs"
    )
    # the kernel inherits the environment: the horizon and the session's cache
    if t_final is None:
        monkeypatch.delenv("WMR_NOTEBOOK_T_FINAL", raising=False)
    else:
        monkeypatch.setenv("WMR_NOTEBOOK_T_FINAL", repr(float(t_final)))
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
    print(f"{path.name} ({'full' if t_final is None else f'{t_final:g} s'}): {elapsed:.1f} s")


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_notebook_runs_short(path: Path, monkeypatch):
    _run(path, monkeypatch, SHORT)


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_notebook_runs_in_full(path: Path, monkeypatch):
    _run(path, monkeypatch, None)
