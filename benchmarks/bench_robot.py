"""Benchmark: a robot from its URDF file to its equations of motion, cold.

For each fixture of ``tests/fixtures/urdf`` (or the files given), a fresh
Python process times

- ``load_urdf`` (parse, merge, checks),
- ``wmr_model`` (the Gibbs–Appell derivation and its simplification),
- ``velocity_dynamics`` (the control-affine form ``f + h U``),

and prints them with the number of model parameters. Each file runs in its
own process, so no SymPy cache or model cache is warm. It asserts nothing.

Run with::

    python benchmarks/bench_robot.py [FILE.urdf ...] [--json]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "fixtures" / "urdf"


def measure(path: str) -> dict:
    """Time the three steps on one file in this (fresh) process."""
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    t0 = time.perf_counter()
    from symbolic.urdf import load_urdf
    from symbolic.wmr_model import velocity_dynamics, wmr_model

    t_import = time.perf_counter() - t0
    t0 = time.perf_counter()
    robot = load_urdf(path)
    t_load = time.perf_counter() - t0
    t0 = time.perf_counter()
    model = wmr_model(robot)
    t_derive = time.perf_counter() - t0
    t0 = time.perf_counter()
    velocity_dynamics(model)
    t_affine = time.perf_counter() - t0
    return {
        "file": Path(path).name,
        "import_s": t_import,
        "load_urdf_s": t_load,
        "wmr_model_s": t_derive,
        "velocity_dynamics_s": t_affine,
        "parameters": len(model.parameters),
        "bodies": len(model.bodies),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="*", help="URDF files (default: the test fixtures)")
    parser.add_argument("--json", action="store_true", help="print JSON lines")
    parser.add_argument("--one", help=argparse.SUPPRESS)  # the worker's entry
    args = parser.parse_args(argv)
    if args.one:
        print(json.dumps(measure(args.one)))
        return 0
    files = args.files or sorted(str(p) for p in FIXTURES.glob("*.urdf"))
    rows = []
    for path in files:
        out = subprocess.run(
            [sys.executable, __file__, "--one", path], capture_output=True, text=True, check=True
        )
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
    for row in rows:
        if args.json:
            print(json.dumps(row))
        else:
            print(
                f"{row['file']:<22} load_urdf {1e3 * row['load_urdf_s']:7.1f} ms   "
                f"wmr_model {row['wmr_model_s']:6.2f} s   "
                f"velocity_dynamics {row['velocity_dynamics_s']:6.2f} s   "
                f"({row['parameters']} parameters, {row['bodies']} bodies; "
                f"imports {row['import_s']:.2f} s)"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
