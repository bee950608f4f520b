"""Shared helpers for the test suite."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import sympy as sm

# Let `pytest` run from a checkout without installing the package.
ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator, so that a failure can be reproduced."""
    return np.random.default_rng(20210418)


def rename_symbols(expr, targets):
    """Replace each free ``Symbol`` of ``expr`` by the one of ``targets`` with its name.

    The library creates its symbols with assumptions (``positive=True`` …) and
    the tests create their own; SymPy treats two symbols with the same name but
    different assumptions as different, so compare by name.
    """
    by_name = {s.name: s for s in targets}
    mapping = {
        s: by_name[s.name]
        for s in expr.free_symbols
        if isinstance(s, sm.Symbol) and s.name in by_name and by_name[s.name] != s
    }
    return expr.xreplace(mapping)


def is_zero_matrix(m) -> bool:
    """``simplify`` every entry; True if all are 0."""
    return all(sm.simplify(e) == 0 for e in sm.Matrix(m))


@pytest.fixture
def cli(capsys):
    """``cli(argv) -> (status, stdout, stderr)``: ``wmr-control`` run in-process."""
    from wmr_control.cli.main import main

    def run(argv):
        status = main(argv)
        out = capsys.readouterr()
        return status, out.out, out.err

    return run
