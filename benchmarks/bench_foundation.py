"""Benchmark of the foundation: import, derivation, code generation, plant calls.

Each measurement runs in a fresh Python process (``subprocess``), so the
first-use numbers are cold: nothing derived or generated before. Run with::

    python benchmarks/bench_foundation.py

It prints a table; it asserts nothing (the target "derivation + generation
< 2 s on first use" is printed next to the measured value).
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

PRELUDE = f"""
import json, sys, time
sys.path.insert(0, {str(ROOT)!r})
"""

SNIPPETS = {
    "import_sympy": """
t0 = time.perf_counter()
import sympy
out = {"import sympy": time.perf_counter() - t0}
""",
    "derive": """
import sympy, sympy.physics.mechanics
from symbolic.wmr_model import wmr_model, WMRVariant
t0 = time.perf_counter()
wmr_model()
t1 = time.perf_counter()
wmr_model(WMRVariant(True, True, True, True))
t2 = time.perf_counter()
out = {"derive wmr_model() (paper)": t1 - t0,
       "derive wmr_model(all options)": t2 - t1}
""",
    "generate": """
t_start = time.perf_counter()
import sympy, sympy.physics.mechanics, control
from wmr_control.blocks.plant import plant_functions
t0 = time.perf_counter()
plant_functions()
t1 = time.perf_counter()
plant_functions()
t2 = time.perf_counter()
out = {"import sympy, control, wmr_control.blocks.plant": t0 - t_start,
       "plant_functions() first use (derive + generate)": t1 - t0,
       "plant_functions() second call (cached)": t2 - t1}
""",
    "first_plant": """
t0 = time.perf_counter()
from wmr_control.blocks.plant import wmr_plant
wmr_plant()
out = {"cold start: import + first wmr_plant()": time.perf_counter() - t0}
""",
    "calls": """
import timeit
import numpy as np
from wmr_control.blocks.plant import plant_functions, wmr_plant
plant = wmr_plant()
x = np.array([0.1, -0.2, 0.3, 0.8, 0.4]); u = np.array([1.0, -0.5])
plant._update_params({})
n = 20000
rhs = min(timeit.repeat(lambda: plant._rhs(1.0, x, u), number=n, repeat=5)) / n
dyn = min(timeit.repeat(lambda: plant.dynamics(1.0, x, u), number=n // 4, repeat=5)) / (n // 4)
fns = plant_functions()
names = fns.parameter_names
p = [plant.params["plant_" + k] for k in names]
xs = x.tolist()
gen = min(timeit.repeat(lambda: fns.rhs.scalar(*xs, 1.0, -0.5, 0.0, 0.0, *p),
                        number=n, repeat=5)) / n
rng = np.random.default_rng(0)
batch = 10000
X = rng.uniform(-1, 1, (5, batch)); U = rng.uniform(-5, 5, (2, batch))
z = np.zeros(batch)
fns.rhs.vectorized(*X, *U, z, z, *p)  # warm up
vec = min(timeit.repeat(lambda: fns.rhs.vectorized(*X, *U, z, z, *p),
                        number=20, repeat=5)) / 20
out = {"generated rhs, scalar form (one call)": gen,
       "plant._rhs after plant._update_params({})": rhs,
       "plant.dynamics (one call)": dyn,
       "vectorized rhs, batch of 10000 (per state)": vec / batch}
""",
}

UNITS = {
    "import sympy": "s",
    "derive wmr_model() (paper)": "s",
    "derive wmr_model(all options)": "s",
    "import sympy, control, wmr_control.blocks.plant": "s",
    "plant_functions() first use (derive + generate)": "s",
    "cold start: import + first wmr_plant()": "s",
    "plant_functions() second call (cached)": "us",
}


def run(snippet: str) -> dict:
    code = PRELUDE + textwrap.dedent(snippet) + "\nprint(json.dumps(out))\n"
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    results: dict = {}
    for snippet in SNIPPETS.values():
        results.update(run(snippet))
    print(f"wmr-control foundation benchmark (Python {sys.version.split()[0]}, fresh process each)")
    width = max(map(len, results)) + 2
    print(f"{'measurement':<{width}}{'value':>14}")
    print("-" * (width + 14))
    for key, seconds in results.items():
        unit = UNITS.get(key, "us")
        value = seconds if unit == "s" else seconds * 1e6
        text = f"{value:.3f} s" if unit == "s" else f"{value:.2f} us"
        note = ""
        if key.startswith("plant_functions() first use"):
            note = "   (target < 2 s: " + ("met" if seconds < 2.0 else "NOT met") + ")"
        print(f"{key:<{width}}{text:>14}{note}")


if __name__ == "__main__":
    main()
