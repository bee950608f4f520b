"""The README's Monte Carlo command runs after the core install (no pyarrow)."""

from __future__ import annotations

import importlib.util
import sys

import pytest

from wmr_control.cli.main import main


@pytest.mark.slow  # a Monte Carlo run: the batch engine compiles on a cold cache
def test_montecarlo_without_pyarrow_writes_csv_with_a_note(tmp_path, capsys, monkeypatch):
    # as if not installed, for the command's choice (pandas, once it has
    # imported pyarrow, keeps using it; hiding the module from it would fail
    # in pandas, not in the command)
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "pyarrow" else real(name, *a)
    )
    out = tmp_path / "mc"
    argv = ["montecarlo", "--scenario", "sim1", "--controller", "asmc", "--samples", "4"]
    assert main([*argv, "--seed", "0", "--t-final", "0.5", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "pyarrow is not installed: writing montecarlo.csv" in err
    assert (out / "montecarlo.csv").exists() and not (out / "montecarlo.parquet").exists()
    import pandas as pd

    table = pd.read_csv(out / "montecarlo.csv")
    assert len(table) == 4 and set(table["status"]) == {"ok"}


def test_an_explicit_parquet_without_pyarrow_is_still_one_line_exit_2(
    tmp_path, capsys, monkeypatch
):
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # as if not installed
    argv = ["montecarlo", "--samples", "4", "--format", "parquet", "--out", str(tmp_path / "mc")]
    assert main(argv) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "--format parquet" in lines[0] and "--format csv" in lines[0]
    assert not (tmp_path / "mc").exists()
