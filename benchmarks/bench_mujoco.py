"""The MuJoCo plant: step rate, a 20 s Simulation I, a friction Monte Carlo (prints only).

Run: ``python benchmarks/bench_mujoco.py [--quick]`` (needs the ``physics`` extra).

- MuJoCo plant steps per second: ``MujocoPlant.step`` of one timestep (1 ms)
  with torques held, against MuJoCo's own ``mj_step`` on the same model
  (the difference is reading the signals in Python);
- the wall time of Simulation I's path (OASMC, Ts = 5 ms, 20 s, friction 1)
  in the sampled loop on the MuJoCo plant, beside the ideal (derived) plant;
- a 64-run friction Monte Carlo: the OASMC on sim1's path, floor friction
  log-uniform in [0.5, 5], each run 2 s, in worker processes
  (:func:`wmr_control.studies.slip.slip_study`, one process per CPU), with
  the runs per second. ``--quick``: 8 runs of 0.5 s, a 2 s Simulation I.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np


def plant_steps(n: int) -> tuple[float, float]:
    """Steps per second of ``MujocoPlant.step`` and of bare ``mj_step``."""
    import mujoco

    from wmr_control.physics import mujoco_plant

    plant = mujoco_plant(friction=1.0, timestep=1e-3)
    plant.reset({"x": 0.0, "y": 0.0, "psi": 0.0, "v": 0.5, "psidot": 0.0})
    start = time.perf_counter()
    for k in range(n):
        plant.step(1e-3, [0.2 * np.sin(k / 100), 0.1])
    wrapped = n / (time.perf_counter() - start)
    m, d = plant.model, plant.data
    start = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(m, d)
    bare = n / (time.perf_counter() - start)
    return wrapped, bare


def simulation_one(t_final: float) -> dict:
    """Wall time (s) of the OASMC on sim1's path, ideal plant and MuJoCo."""
    from wmr_control import closed_loop
    from wmr_control.blocks.reference import PATHS
    from wmr_control.loop.scenarios import SCENARIOS
    from wmr_control.physics import mujoco_plant

    path, start = PATHS["sim1"](), SCENARIOS["sim1"].plant_state
    times = {}
    closed_loop(path, sample_time=0.005).simulate(0.01, start)  # generation, caches
    for name in ("ideal", "mujoco"):
        plant = mujoco_plant(friction=1.0, timestep=1e-3) if name == "mujoco" else None
        loop = closed_loop(path, controller="oasmc", sample_time=0.005, plant=plant)
        begin = time.perf_counter()
        loop.simulate(t_final, start)
        times[name] = time.perf_counter() - begin
    return times


def friction_monte_carlo(runs: int, t_final: float) -> tuple[float, int, object]:
    """Wall time (s), workers and table of ``runs`` random frictions (module doc)."""
    from wmr_control.studies.slip import slip_study

    rng = np.random.default_rng(0)
    frictions = np.exp(rng.uniform(np.log(0.5), np.log(5.0), size=runs)).tolist()
    jobs = os.cpu_count() or 1
    begin = time.perf_counter()
    table = slip_study("sim1", ["oasmc"], frictions, t_final=t_final, jobs=jobs)
    return time.perf_counter() - begin, jobs, table


def main(argv: list[str]) -> None:
    quick = "--quick" in argv
    with open("/proc/loadavg") as fh:  # the machine's load: the numbers depend on it
        print(f"load average (1, 5, 15 min): {' '.join(fh.read().split()[:3])}")
    steps, bare = plant_steps(2000 if quick else 20000)
    print(f"MuJoCo plant: {steps:,.0f} steps/s (1 ms each; bare mj_step {bare:,.0f}/s)")
    t_final = 2.0 if quick else 20.0
    times = simulation_one(t_final)
    print(
        f"Simulation I path, OASMC, Ts 5 ms, {t_final:g} s: MuJoCo plant {times['mujoco']:.1f} s "
        f"wall, ideal plant {times['ideal']:.1f} s"
    )
    runs, horizon = (8, 0.5) if quick else (64, 2.0)
    wall, jobs, table = friction_monte_carlo(runs, horizon)
    mujoco = table[table["plant"] == "mujoco"]
    ok = int((mujoco["status"] == "ok").sum())
    print(
        f"friction Monte Carlo: {runs} runs of {horizon:g} s (+1 ideal) on {jobs} processes in "
        f"{wall:.1f} s ({runs / wall:.2f} runs/s); {ok} completed, "
        f"{int(mujoco['within'].sum())} within 10 % of the ideal plant"
    )


if __name__ == "__main__":
    main(sys.argv[1:])
