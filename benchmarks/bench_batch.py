"""Fast path: per-RHS cost, one 20 s run, Monte Carlo throughput (prints; asserts nothing).

Run: ``python benchmarks/bench_batch.py [--quick]``. Simulation I, OASMC:

- µs per right-hand side at changing states (1000 different states, cycled,
  so no block's last-call cache can hit), through the public ``updfcn``: the
  block loop (``closed_loop(fused=False)``), the fused loop in Python
  (``compiled=False``) and as machine code (``compiled=True``), and the
  compiled fused loop inside the batch engine (wall time of a 200-run batch
  over its RHS calls, so it includes the integrator's own work);
- one 20 s run: the block loop and the fused loop (Python, machine code)
  through ``simulate`` (LSODA, the default), the fused loop through
  ``control.input_output_response`` (RK45), and one compiled batch run;
- Monte Carlo runs per second for 100, 1 000 and 10 000 runs with ±25 %
  random mass properties (``monte_carlo``), compilation (or loading from the
  disk cache) reported separately.
"""

from __future__ import annotations

import sys
import time
import timeit

import control as ct
import numpy as np

from wmr_control.loop.closed_loop import closed_loop, initial_state
from wmr_control.loop.scenarios import SCENARIOS
from wmr_control.loop.simulate import simulate
from wmr_control.studies.batch import compiled_batch_module, run_batch
from wmr_control.studies.montecarlo import monte_carlo


def per_rhs(system, x0, number=3000) -> float:
    rng = np.random.default_rng(0)
    states = [x0 + rng.normal(scale=0.05, size=x0.size) for _ in range(1000)]
    params = dict(system.params)
    empty = np.zeros(0)
    fn = system.updfcn
    it = iter(states * (number // 1000 + 2))
    fn(1.0, states[0], empty, params)
    return timeit.timeit(lambda: fn(1.0, next(it), empty, params), number=number) / number * 1e6


def cache_verification(module) -> None:
    """What verifying one cache entry costs when a process loads it: the
    owner and mode of the folder chain, the module's SHA-256 against its
    sidecar, and the owner and mode of numba's files of the entry."""
    from pathlib import Path

    from wmr_control.engine import cache

    file = Path(module.__file__)
    if not file.exists():
        print("code cache: not used (compiled in memory)")
        return
    folder, stem = file.parent, module.__name__
    n = 200
    start = time.perf_counter()
    for _ in range(n):
        cache.check_private_folder(folder)
        cache._read_verified(folder, stem)
        cache.numba_cache_allowed(folder, stem)
    per = (time.perf_counter() - start) / n * 1e3
    files = len(list(cache.numba_cache_folder(folder).glob(f"{stem}.*")))
    print(
        f"code cache: verifying one entry on load ({file.stat().st_size / 1e3:.0f} kB module, "
        f"{files} numba files): {per:.2f} ms"
    )


def main() -> None:
    quick = "--quick" in sys.argv
    state = SCENARIOS["sim1"].plant_state
    t0 = time.perf_counter()
    fused = closed_loop("sim1", controller="oasmc", fused=True, compiled=False)
    machine = closed_loop("sim1", controller="oasmc", fused=True, compiled=True)
    blocks = closed_loop("sim1", controller="oasmc", fused=False)
    x0 = initial_state(fused, state)
    print(f"build both loops: {time.perf_counter() - t0:.2f} s")
    t0 = time.perf_counter()
    compiled_batch_module(fused, fused.choices())
    run_batch(fused, x0, [{}], t_final=0.1)
    print(
        f"compile (or load from the disk cache) the batch engine: {time.perf_counter() - t0:.2f} s"
    )

    cache_verification(compiled_batch_module(fused, fused.choices()))

    block_us = per_rhs(blocks, x0, 1000)
    fused_us = per_rhs(fused, x0)
    machine_us = per_rhs(machine, x0)
    res = run_batch(fused, x0, [{}] * 200, t_final=20.0)  # warm
    start = time.perf_counter()
    res = run_batch(fused, x0, [{}] * 200, t_final=20.0)
    wall = time.perf_counter() - start
    compiled_us = wall / res.rhs_calls.sum() * 1e6 * 2  # 2 cores share the calls
    print("\nµs per right-hand side (changing states):")
    print(f"  block loop          {block_us:8.1f}")
    print(f"  fused, Python       {fused_us:8.1f}   (x{block_us / fused_us:.1f} faster)")
    print(
        f"  fused, machine code {machine_us:8.2f}   (x{block_us / machine_us:.0f} faster; "
        "called from Python through updfcn)"
    )
    print(
        f"  fused, compiled     {compiled_us:8.2f}   (x{block_us / compiled_us:.0f} faster; "
        "per core, integrator included)"
    )

    print("\none 20 s run of Simulation I:")
    for label, system in (
        ("block loop, simulate (LSODA)", blocks),
        ("fused Python, simulate (LSODA)", fused),
        ("fused machine code, simulate (LSODA)", machine),
    ):
        start = time.perf_counter()
        r = simulate(system, x0, 20.0)
        print(f"  {label:<44}{time.perf_counter() - start:7.3f} s  ({r.rhs_calls} RHS calls)")
    times = np.linspace(0, 20, 2001)
    for label, system in (("fused Python", fused), ("fused machine code", machine)):
        start = time.perf_counter()
        ct.input_output_response(
            system,
            times,
            0,
            x0,
            solve_ivp_method="RK45",
            solve_ivp_kwargs={"rtol": 1e-5, "atol": 1e-7},
        )
        wall = time.perf_counter() - start
        print(f"  {label + ', ct.input_output_response (RK45)':<44}{wall:7.3f} s")
    start = time.perf_counter()
    r = run_batch(fused, x0, [{}], t_final=20.0)
    print(
        f"  {'compiled batch, 1 run (RK45)':<44}{time.perf_counter() - start:7.3f} s  "
        f"({r.rhs_calls[0]} RHS calls)"
    )

    print("\nMonte Carlo, Simulation I, OASMC, ±25 % mass properties (RK45, rtol 1e-5):")
    for n in (100, 1000) if quick else (100, 1000, 10_000):
        start = time.perf_counter()
        table = monte_carlo("sim1", "oasmc", samples=n, seed=0, chunk_size=500)
        wall = time.perf_counter() - start
        ok = int((table["status"] == "ok").sum())
        print(f"  {n:>6} runs  {wall:7.2f} s  {n / wall:7.0f} runs/s  ({ok} ok)")


if __name__ == "__main__":
    main()
