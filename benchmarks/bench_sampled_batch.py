"""The sampled-data loop at scale: one run and Monte Carlo throughput (prints; asserts nothing).

Run: ``python benchmarks/bench_sampled_batch.py [--quick]``. Simulation I, 20 s,
RK4 steps of at most 1 ms inside each sample:

- one run of the Python loop (``simulate``: the ``ct.nlsys`` controller and
  the generated continuous part), the same as machine code
  (``simulate(compiled=True)``) and as one batch run (``run_batch``), with
  the ratios;
- Monte Carlo runs per second (``monte_carlo(..., sample_time=...)``, ±25 %
  mass properties) at 200 Hz with ideal sensors and with a 1024-count
  encoder, and with the sample time drawn log-uniform on [2, 20] ms;
  compilation (or loading from the disk cache) reported separately.
"""

from __future__ import annotations

import sys
import time

from wmr_control.blocks.sensors import Sensors
from wmr_control.loop.closed_loop import closed_loop, initial_state
from wmr_control.loop.scenarios import SCENARIOS
from wmr_control.studies.batch import run_batch
from wmr_control.studies.montecarlo import monte_carlo


def _timed(fn):
    start = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - start


def main(quick: bool = False) -> None:
    sc = SCENARIOS["sim1"]
    t_final = 5.0 if quick else sc.t_final
    for controller in ("oasmc", "asmc"):
        loop = closed_loop("sim1", controller=controller, sample_time=0.005)
        x0 = initial_state(loop, sc.plant_state)
        _, first = _timed(lambda lp=loop, x=x0: run_batch(lp, x, [{}], t_final=0.01))
        loop.simulate(0.01, compiled=True)  # its own compile or load, not timed
        _, py = _timed(lambda lp=loop: lp.simulate(t_final, compiled=False))
        _, nb = _timed(lambda lp=loop: lp.simulate(t_final, compiled=True))
        _, one = _timed(lambda lp=loop, x=x0: run_batch(lp, x, [{}], t_final=t_final))
        print(
            f"{controller}, 200 Hz, {t_final:g} s: Python loop {py:.2f} s, machine code "
            f"{nb:.3f} s ({py / nb:.0f}x), one batch run {one:.3f} s; first batch call "
            f"(compile or load) {first:.1f} s"
        )
    counts = (100,) if quick else (100, 1000)
    cases = [
        ("200 Hz, ideal", {"sample_time": 0.005}),
        ("200 Hz, 1024 counts", {"sample_time": 0.005, "sensors": Sensors(encoder_counts=1024)}),
        (
            "Ts log-uniform 2-20 ms",
            {"sample_time": 0.005, "distributions": {"sample_time": ("loguniform", 0.002, 0.02)}},
        ),
    ]
    for label, kwargs in cases:
        monte_carlo("sim1", "oasmc", 2, t_final=0.01, **kwargs)  # compile or load
        for n in counts:
            table, wall = _timed(
                lambda n=n, kwargs=kwargs: monte_carlo(
                    "sim1", "oasmc", n, t_final=t_final, seed=1, **kwargs
                )
            )
            failed = int((table["status"] != "ok").sum())
            print(
                f"Monte Carlo OASMC, {label}, {n} runs of {t_final:g} s: {n / wall:.0f} runs/s "
                f"({wall:.1f} s, {failed} failed)"
            )


if __name__ == "__main__":
    main(quick="--quick" in sys.argv[1:])
