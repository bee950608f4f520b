"""Closed-loop speed: per-RHS cost, RHS calls and wall time (prints; asserts nothing).

Run: ``python benchmarks/bench_closed_loop.py``. Measures, for Simulation I
with the OASMC and the ASMC:

- the cost of one closed-loop right-hand-side call with python-control's stock
  ``InterconnectedSystem`` (repeated passes) and with the sorted evaluation of
  ``wmr_control.loop.interconnect`` (the default of ``closed_loop``), and their ratio;
- one 20 s simulation through ``control.input_output_response`` (the default
  solver, LSODA, and RK45; rtol 1e-5, atol 1e-7): median wall time of 5 runs
  and the RHS calls;
- the whole ``wmr-control reproduce`` (4 runs and the figures) in a fresh process.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
import timeit

import control as ct
import numpy as np

from wmr_control.loop.closed_loop import closed_loop, initial_state
from wmr_control.loop.scenarios import SCENARIOS
from wmr_control.loop.simulate import DEFAULT_SOLVER


def rhs_cost(system, x0, number: int = 3000) -> float:
    system._update_params({})
    empty = np.zeros(0)
    return timeit.timeit(lambda: system._rhs(1.0, x0, empty), number=number) / number * 1e6


def one_run(system, x0, t_final: float = 20.0, method: str = DEFAULT_SOLVER["method"]):
    calls = [0]
    rhs = system._rhs

    def counted(t, x, u):
        calls[0] += 1
        return rhs(t, x, u)

    system._rhs = counted
    try:
        start = time.perf_counter()
        ct.input_output_response(
            system,
            np.linspace(0, t_final, 1001),
            0,
            x0,
            solve_ivp_method=method,
            solve_ivp_kwargs={"rtol": DEFAULT_SOLVER["rtol"], "atol": DEFAULT_SOLVER["atol"]},
        )
        return time.perf_counter() - start, calls[0]
    finally:
        del system._rhs


def main() -> None:
    sc = SCENARIOS["sim1"]
    print(
        f"{'loop':<8}{'stock us/RHS':>14}{'sorted us/RHS':>15}{'ratio':>8}"
        f"{'solver':>8}{'RHS calls':>11}{'median s (5)':>14}"
    )
    for controller in ("oasmc", "asmc"):
        sorted_sys = closed_loop("sim1", controller=controller)
        stock_sys = closed_loop("sim1", controller=controller)
        stock_sys.__class__ = ct.InterconnectedSystem
        x0 = initial_state(sorted_sys, sc.plant_state)
        stock, fast = rhs_cost(stock_sys, x0), rhs_cost(sorted_sys, x0)
        for method in ("LSODA", "RK45"):
            runs = [one_run(sorted_sys, x0, method=method) for _ in range(5)]
            med = statistics.median(r[0] for r in runs)
            print(
                f"{controller:<8}{stock:>14.1f}{fast:>15.1f}{stock / fast:>8.2f}"
                f"{method:>8}{runs[0][1]:>11d}{med:>14.3f}"
            )
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        subprocess.run(
            [
                sys.executable,
                "-m",
                "wmr_control.cli.main",
                "reproduce",
                "--out",
                tmp,
                "--json",
                f"{tmp}/t3.json",
            ],
            check=True,
            capture_output=True,
        )
        print(
            f"\nwmr-control reproduce (fresh process, 4 runs + 8 figures): "
            f"{time.perf_counter() - start:.2f} s"
        )


if __name__ == "__main__":
    main()
