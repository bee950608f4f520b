"""Closed-loop speed: per-RHS cost of every evaluation path, and command times
(prints; asserts nothing).

Run: ``python benchmarks/bench_closed_loop.py [--commands]``. Measures, for
Simulation I with the OASMC and the ASMC:

- one closed-loop right-hand side (µs) through python-control's own
  ``InterconnectedSystem`` (repeated passes over every block), through
  :class:`wmr_control.loop.evaluate.BlockLoop` (what ``simulate`` uses for a
  block loop: sorted, explicit parameters), through the fused loop's
  generated Python, and through its numba machine code (when compiled);
- one 20 s ``simulate`` (LSODA) of the block loop and of the fused loop;
- with ``--commands``: ``wmr-control --version``, ``--help`` and
  ``reproduce`` in a fresh process (warm cache), each the median of 3.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
import timeit

import numpy as np

from wmr_control.loop.closed_loop import closed_loop, initial_state
from wmr_control.loop.evaluate import BlockLoop
from wmr_control.loop.scenarios import SCENARIOS
from wmr_control.loop.simulate import simulate


def per_call(fn, number: int = 2000) -> float:
    fn()
    return timeit.timeit(fn, number=number) / number * 1e6


def main() -> None:
    sc = SCENARIOS["sim1"]
    print(
        f"{'loop':<7}{'python-control':>15}{'BlockLoop':>11}{'fused py':>10}{'fused nb':>10}"
        f"{'sim blocks s':>14}{'sim fused s':>13}   (µs per RHS; 20 s LSODA)"
    )
    for controller in ("oasmc", "asmc"):
        measure(controller, sc)
    if "--commands" in sys.argv:
        commands()


def measure(controller: str, sc) -> None:
    blocks = closed_loop("sim1", controller=controller)
    fused = closed_loop("sim1", controller=controller, fused=True, compiled=False)
    x0 = initial_state(blocks, sc.plant_state)
    empty = np.zeros(0)
    stock = per_call(lambda b=blocks: b.dynamics(1.0, x0, empty), 500)
    rhs, _ = BlockLoop(blocks).functions({})
    ours = per_call(lambda: rhs(1.0, x0))
    params = dict(fused.params)
    fpy = per_call(lambda: fused.updfcn(1.0, x0, empty, params))
    try:
        machine = closed_loop("sim1", controller=controller, fused=True, compiled=True)
        mp = dict(machine.params)
        fnb = per_call(lambda: machine.updfcn(1.0, x0, empty, mp), 5000)
    except Exception as exc:  # noqa: BLE001 - numba missing or failing: say so
        print(f"  (machine code unavailable: {exc})")
        fnb = float("nan")
    t0 = time.perf_counter()
    simulate(blocks, x0, 20.0)
    t1 = time.perf_counter()
    simulate(fused, x0, 20.0)
    t2 = time.perf_counter()
    print(
        f"{controller:<7}{stock:>15.1f}{ours:>11.1f}{fpy:>10.1f}{fnb:>10.2f}"
        f"{t1 - t0:>14.2f}{t2 - t1:>13.2f}"
    )
    print(f"{'':<7}ratio python-control / BlockLoop = {stock / ours:.2f}")


def _median_time(cmd: list[str], runs: int = 3) -> float:
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def commands() -> None:
    import shutil

    exe = [shutil.which("wmr-control") or "wmr-control"]
    print(f"wmr-control --version: {_median_time(exe + ['--version']):.2f} s")
    print(f"wmr-control --help:    {_median_time(exe + ['--help']):.2f} s")
    with tempfile.TemporaryDirectory() as out:
        t = _median_time(exe + ["reproduce", "--out", out], runs=3)
    print(f"wmr-control reproduce (fresh process, warm cache): {t:.2f} s")


if __name__ == "__main__":
    main()
