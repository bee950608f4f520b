"""The C controllers' cost: ns per step and code size (prints; asserts nothing).

Run: ``python benchmarks/bench_ccode.py [--quick]``. For the OASMC and the
ASMC of ``wmr-control export-c`` (Ts = 5 ms):

- ns per ``wmr_<c>_step`` call, timed in C (a driver compiled with the
  library, ``cc -std=c99 -O2``, no ctypes in the loop) over the (state,
  measurement, reference) samples of a 20 s Simulation I run, cycled, so
  the inputs change at every call as on a robot;
- ns per ``wmr_<c>_check_params`` call (what ``init`` adds, and what a step
  that re-checked its parameters would add), timed the same way on the
  default parameters with one field changed at every call (so that the
  compiler cannot hoist the check out of the loop);
- the same step through ``ctypes`` and the Python discrete block (µs), for
  comparison;
- code size: ``text`` of the library's object file at ``-O2`` and ``-Os``
  (the flash a microcontroller spends on it; the host's instruction set),
  and the generated source's lines and bytes.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from wmr_control.engine.ccode import CFLAGS, c_compiler
from wmr_control.loop.sampled import MEASUREMENTS, REFERENCE, export_c, sampled_loop

DRIVER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>
#include "PREFIX.h"

#include "samples.inc"

int main(void)
{
    PREFIX_params p;
    PREFIX_state s;
    double tau[2];
    double sink = 0.0;
    long calls = 0;
    int failed = 0;
    struct timespec a, b;
    PREFIX_default_params(&p);
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (int rep = 0; rep < REPS; ++rep) {
        for (int i = 0; i < N_SAMPLES; ++i) {
            s = STATES[i];
            failed += PREFIX_step(&p, &s, &MEAS[i], &REFS[i], tau) != 0;
            sink += tau[0] + tau[1] + s.kinematic_K1;
            ++calls;
        }
    }
    clock_gettime(CLOCK_MONOTONIC, &b);
    double ns = (b.tv_sec - a.tv_sec) * 1e9 + (b.tv_nsec - a.tv_nsec);
    /* check_params, on parameters that change at every call */
    long checks = 0;
    int refused = 0;
    const double ts = p.sample_time;
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (int rep = 0; rep < REPS; ++rep) {
        for (int i = 0; i < N_SAMPLES; ++i) {
            p.sample_time = ts * (1.0 + 1e-9 * (double)(i & 7));
            refused += PREFIX_check_params(&p) != 0;
            ++checks;
        }
    }
    clock_gettime(CLOCK_MONOTONIC, &b);
    double ns_check = (b.tv_sec - a.tv_sec) * 1e9 + (b.tv_nsec - a.tv_nsec);
    printf("%.3f %ld %d %g %.3f %d\n", ns / calls, calls, failed, sink, ns_check / checks, refused);
    return 0;
}
"""


def samples(controller: str, t_final: float):
    """(controller states, inputs) at every sample of a Simulation I run."""
    res = sampled_loop("sim1", controller=controller, sample_time=0.005).simulate(t_final)
    loop_states = [lbl for lbl in res.state_labels if lbl.startswith("controller_")]
    x = np.array([res[lbl] for lbl in loop_states]).T
    u = np.array([res[n] for n in REFERENCE] + [res[f"meas_{n}"] for n in MEASUREMENTS]).T
    return x, u


def c_literal(rows) -> str:
    return ",\n".join("{" + ", ".join(repr(float(v)) for v in row) + "}" for row in rows)


def bench(controller: str, folder: Path, t_final: float, reps: int) -> dict:
    cc = c_compiler()
    h, c = export_c(controller, folder, sample_time=0.005)
    prefix = c.stem
    x, u = samples(controller, t_final)
    meas, ref = u[:, len(REFERENCE) :], u[:, : len(REFERENCE)]
    inc = (
        f"#define N_SAMPLES {len(x)}\n#define REPS {reps}\n"
        f"static const {prefix}_state STATES[] = {{\n{c_literal(x)}\n}};\n"
        f"static const {prefix}_measurements MEAS[] = {{\n{c_literal(meas)}\n}};\n"
        f"static const {prefix}_reference REFS[] = {{\n{c_literal(ref)}\n}};\n"
    )
    (folder / "samples.inc").write_text(inc)
    (folder / "driver.c").write_text(DRIVER.replace("PREFIX", prefix))
    exe = folder / "bench"
    subprocess.run(
        [cc, "-std=c99", "-O2", "-o", str(exe), str(folder / "driver.c"), str(c), "-lm"],
        check=True,
        cwd=folder,
    )
    out = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.split()
    ns, calls, failed = float(out[0]), int(out[1]), int(out[2])
    ns_check, refused = float(out[4]), int(out[5])
    sizes = {}
    for opt in ("-O2", "-Os"):
        obj = folder / f"{prefix}{opt}.o"
        subprocess.run(
            [cc, *CFLAGS[:1], opt, *CFLAGS[2:], "-c", "-o", str(obj), str(c)], check=True
        )
        text = subprocess.run(["size", str(obj)], capture_output=True, text=True, check=True)
        sizes[opt] = int(text.stdout.splitlines()[1].split()[0])
    # ctypes and Python, for comparison.
    from wmr_control.loop.sampled import c_controller, discrete_controller

    lib = c_controller(controller, sample_time=0.005)
    params = lib.params(discrete_controller(controller, sample_time=0.005).params)
    n = min(len(x), 2000)
    t0 = time.perf_counter()
    for i in range(n):
        lib.evaluate(params, x[i], u[i])
    ctypes_us = (time.perf_counter() - t0) / n * 1e6
    py = discrete_controller(controller, sample_time=0.005)
    t0 = time.perf_counter()
    for i in range(n):
        py.output(0.0, x[i], u[i])
        py.dynamics(0.0, x[i], u[i])
    python_us = (time.perf_counter() - t0) / n * 1e6
    return {
        "controller": controller,
        "ns_per_step": ns,
        "ns_per_check": ns_check,
        "refused": refused,
        "calls": calls,
        "failed": failed,
        "text_O2": sizes["-O2"],
        "text_Os": sizes["-Os"],
        "source_lines": len(c.read_text().splitlines()) + len(h.read_text().splitlines()),
        "source_bytes": c.stat().st_size + h.stat().st_size,
        "ctypes_us": ctypes_us,
        "python_us": python_us,
    }


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    quick = "--quick" in argv
    if c_compiler() is None:
        print("no C compiler: nothing to measure")
        return 0
    os.environ.setdefault("WMR_CONTROL_CACHE", tempfile.mkdtemp(prefix="wmr-bench-"))
    t_final, reps = (2.0, 200) if quick else (20.0, 250)
    print(f"C step of wmr-control export-c (Ts = 5 ms), {os.uname().machine}, {c_compiler()}")
    for controller in ("oasmc", "asmc"):
        with tempfile.TemporaryDirectory() as tmp:
            r = bench(controller, Path(tmp), t_final, reps)
        print(
            f"{controller.upper():6s} {r['ns_per_step']:8.1f} ns/step in C "
            f"({r['calls']} calls, {r['failed']} failed); "
            f"check_params {r['ns_per_check']:.1f} ns ({r['refused']} refused); "
            f"ctypes {r['ctypes_us']:.1f} us, Python block {r['python_us']:.1f} us; "
            f"code: text {r['text_O2']} B at -O2, {r['text_Os']} B at -Os; "
            f"source {r['source_lines']} lines, {r['source_bytes']} B"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
