"""python-control's own interconnection tests, run with our sorted
interconnection in place of ``control.interconnect``."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import control
import pytest

SUITES = ("interconnect_test.py", "iosys_test.py", "nlsys_test.py", "bdalg_test.py")


@pytest.mark.slow
def test_python_control_suites_pass_with_sorted_interconnect():
    folder = Path(control.__file__).parent / "tests"
    files = [str(folder / name) for name in SUITES if (folder / name).exists()]
    if len(files) != len(SUITES):
        pytest.skip("python-control's tests are not installed with the package")
    env = {
        **os.environ,
        "PYTHONPATH": str(Path(__file__).parent) + os.pathsep + str(Path(__file__).parents[1]),
    }
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-p",
            "python_control_plugin",
            "-p",
            "no:cacheprovider",
            "-W",
            "ignore",
            "--rootdir",
            str(folder),
            *files,
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=folder,
        timeout=600,
    )
    tail = proc.stdout[-3000:]
    assert proc.returncode == 0, tail
    assert re.search(r"\b\d+ passed", tail) and not re.search(r"\b\d+ failed", tail), tail
