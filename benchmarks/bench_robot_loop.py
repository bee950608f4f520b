"""Benchmark: a URDF robot's derivation plus its OASMC controller build,
cold and from the disk cache (prints only; asserts nothing).

Issue 14's targets: derivation + controller build <= 3 s cold and <= 0.5 s
from the disk cache. This script runs two fresh Python processes one after
the other on one new, empty ``WMR_CONTROL_CACHE`` folder:

1. **cold**: no SymPy or model cache in memory, nothing on disk;
2. **disk cache**: a new process again (nothing in memory), the folder as
   the first process left it.

Each process times ``load_urdf``, ``wmr_model`` (the Gibbs–Appell
derivation), ``wmr_oasmc(robot=...)`` (the controller block: the
control-affine form, the composite law, the generated code) and, with
``--fused``, the fused OASMC loop of Simulation I compiled with numba
(``closed_loop(..., fused=True, compiled=True)``). The package imports are
timed apart. The machine's load average is printed with the numbers: they
are wall-clock times.

Run with::

    python benchmarks/bench_robot_loop.py [FILE.urdf] [--fused] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ROOT / "tests" / "fixtures" / "urdf" / "mast_casters.urdf"


def measure(path: str, fused: bool) -> dict:
    """Time the steps on one file in this (fresh) process."""
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    t0 = time.perf_counter()
    from symbolic.urdf import load_urdf
    from symbolic.wmr_model import wmr_model
    from wmr_control.blocks.composite import wmr_oasmc

    row = {"file": Path(path).name, "import_s": time.perf_counter() - t0}
    t0 = time.perf_counter()
    robot = load_urdf(path)
    row["load_urdf_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    wmr_model(robot)
    row["wmr_model_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    wmr_oasmc(robot=robot)
    row["oasmc_s"] = time.perf_counter() - t0
    if fused:
        from wmr_control.loop.closed_loop import closed_loop

        t0 = time.perf_counter()
        loop = closed_loop("sim1", robot=robot, fused=True, compiled=True)
        row["fused_compiled_s"] = time.perf_counter() - t0
        from wmr_control.loop.closed_loop import initial_state
        from wmr_control.loop.scenarios import SCENARIOS

        x0 = initial_state(loop, SCENARIOS["sim1"].plant_state)
        t0 = time.perf_counter()
        loop.updfcn(0.0, x0, [], loop.params)  # numba compiles (or loads) on the first call
        row["first_rhs_s"] = time.perf_counter() - t0
    return row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("file", nargs="?", default=str(DEFAULT), help="a URDF file")
    parser.add_argument("--fused", action="store_true", help="also the compiled fused loop")
    parser.add_argument("--json", action="store_true", help="print JSON lines")
    parser.add_argument("--one", action="store_true", help=argparse.SUPPRESS)  # the worker
    args = parser.parse_args(argv)
    if args.one:
        print(json.dumps(measure(args.file, args.fused)))
        return 0
    rows = []
    with tempfile.TemporaryDirectory(prefix="wmr_bench_cache_") as cache:
        env = {**os.environ, "WMR_CONTROL_CACHE": cache}
        for label in ("cold", "disk cache"):
            load = os.getloadavg()
            cmd = [sys.executable, __file__, args.file, "--one"] + (
                ["--fused"] if args.fused else []
            )
            out = subprocess.run(cmd, capture_output=True, text=True, check=True, env=env)
            row = json.loads(out.stdout.strip().splitlines()[-1])
            row["run"], row["loadavg_1min"] = label, load[0]
            row["derive_plus_oasmc_s"] = row["wmr_model_s"] + row["oasmc_s"]
            rows.append(row)
    cpus = os.cpu_count()
    for row, target in zip(rows, (3.0, 0.5)):
        if args.json:
            print(json.dumps(row))
            continue
        fused = (
            f"   fused loop (numba) built {row['fused_compiled_s']:5.2f} s, first rhs "
            f"{row['first_rhs_s']:5.2f} s"
            if args.fused
            else ""
        )
        verdict = "meets" if row["derive_plus_oasmc_s"] <= target else "misses"
        print(
            f"{row['file']} {row['run']:<10}: load_urdf {1e3 * row['load_urdf_s']:5.1f} ms   "
            f"wmr_model {row['wmr_model_s']:5.2f} s   wmr_oasmc {row['oasmc_s']:5.2f} s   "
            f"derivation + OASMC {row['derive_plus_oasmc_s']:5.2f} s ({verdict} the target "
            f"<= {target} s){fused}   (imports {row['import_s']:.2f} s; load average "
            f"{row['loadavg_1min']:.2f} on {cpus} CPUs)"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
