"""Benchmark: Gibbs–Appell against Kane's method on the Whipple bicycle.

The model is SymPy's own test of the Meijaard et al. (2007) benchmark
bicycle (``sympy/physics/mechanics/tests/test_kane3.py``), ported as it is:
four rigid bodies, three independent and three dependent speeds, one
holonomic and three nonholonomic constraints. Each method forms the
equations of motion and linearises them about upright straight running at
speed ``v``; the lean/steer block of the state matrix is checked against the
benchmark's values to 1e-12 (the same check as SymPy's test).

Run with::

    python benchmarks/bench_gibbs_appell.py [--method kane|gibbs|both]

It prints the time of each method (forming the equations, linearising) and
the ratio; it asserts nothing about speed. Each method runs in its own
process, so the second does not profit from SymPy caches filled by the first.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import sympy as sm
import sympy.physics.mechanics as me

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

#: The benchmark's lean/steer state matrix (lean, steer, lean rate, steer rate)
#: as a function of the forward speed ``v``, from SymPy's test_kane3.py.
_V = sm.Symbol("v")
BENCHMARK_A = sm.Matrix(
    [
        [0, 0, 1.0, 0],
        [0, 0, 0, 1.0],
        [
            9.48977444677355,
            -0.891197738059089 * _V**2 - 0.571523173729245,
            -0.105522449805691 * _V,
            -0.330515398992311 * _V,
        ],
        [
            11.7194768719633,
            -1.97171508499972 * _V**2 + 30.9087533932407,
            3.67680523332152 * _V,
            -3.08486552743311 * _V,
        ],
    ]
)


def whipple_bicycle() -> dict:
    """Build the Whipple bicycle exactly as SymPy's test_kane3.py does.

    Returns
    -------
    dict
        ``frame``, ``q_ind``, ``q_dependent``, ``configuration_constraints``,
        ``u_ind``, ``u_dependent``, ``velocity_constraints``, ``kd_eqs``,
        ``bodies``, ``loads`` (keyword arguments of a method, plus the bodies
        and loads), and ``values`` (the benchmark's parameter values),
        ``op_point`` (upright straight running) and ``v`` (the speed symbol).
    """
    dot = me.dot
    q1, q2, q4, q5 = me.dynamicsymbols("q1 q2 q4 q5")
    q1d, q2d, q4d, q5d = me.dynamicsymbols("q1 q2 q4 q5", 1)
    u1, u2, u3, u4, u5, u6 = me.dynamicsymbols("u1 u2 u3 u4 u5 u6")

    WFrad, WRrad, htangle, forkoffset = sm.symbols("WFrad WRrad htangle forkoffset")
    forklength, framelength, forkcg1 = sm.symbols("forklength framelength forkcg1")
    forkcg3, framecg1, framecg3, Iwr11 = sm.symbols("forkcg3 framecg1 framecg3 Iwr11")
    Iwr22, Iwf11, Iwf22, Iframe11 = sm.symbols("Iwr22 Iwf11 Iwf22 Iframe11")
    Iframe22, Iframe33, Iframe31, Ifork11 = sm.symbols("Iframe22 Iframe33 Iframe31 Ifork11")
    Ifork22, Ifork33, Ifork31, g = sm.symbols("Ifork22 Ifork33 Ifork31 g")
    mframe, mfork, mwf, mwr = sm.symbols("mframe mfork mwf mwr")

    N = me.ReferenceFrame("N")
    Y = N.orientnew("Y", "Axis", [q1, N.z])
    R = Y.orientnew("R", "Axis", [q2, Y.x])
    Frame = R.orientnew("Frame", "Axis", [q4 + htangle, R.y])
    WR = me.ReferenceFrame("WR")
    TempFrame = Frame.orientnew("TempFrame", "Axis", [-htangle, Frame.y])
    Fork = Frame.orientnew("Fork", "Axis", [q5, Frame.x])
    TempFork = Fork.orientnew("TempFork", "Axis", [-htangle, Fork.y])
    WF = me.ReferenceFrame("WF")

    WR_cont = me.Point("WR_cont")
    WR_mc = WR_cont.locatenew("WR_mc", WRrad * R.z)
    Steer = WR_mc.locatenew("Steer", framelength * Frame.z)
    Frame_mc = WR_mc.locatenew("Frame_mc", -framecg1 * Frame.x + framecg3 * Frame.z)
    Fork_mc = Steer.locatenew("Fork_mc", -forkcg1 * Fork.x + forkcg3 * Fork.z)
    WF_mc = Steer.locatenew("WF_mc", forklength * Fork.x + forkoffset * Fork.z)
    WF_cont = WF_mc.locatenew("WF_cont", WFrad * (dot(Fork.y, Y.z) * Fork.y - Y.z).normalize())

    Y.set_ang_vel(N, u1 * Y.z)
    R.set_ang_vel(Y, u2 * R.x)
    WR.set_ang_vel(Frame, u3 * Frame.y)
    Frame.set_ang_vel(R, u4 * Frame.y)
    Fork.set_ang_vel(Frame, u5 * Fork.x)
    WF.set_ang_vel(Fork, u6 * Fork.y)

    WR_cont.set_vel(N, 0)
    WR_mc.v2pt_theory(WR_cont, N, WR)
    Steer.v2pt_theory(WR_mc, N, Frame)
    Frame_mc.v2pt_theory(WR_mc, N, Frame)
    Fork_mc.v2pt_theory(Steer, N, Fork)
    WF_mc.v2pt_theory(Steer, N, Fork)
    WF_cont.v2pt_theory(WF_mc, N, WF)

    Frame_I = (me.inertia(TempFrame, Iframe11, Iframe22, Iframe33, 0, 0, Iframe31), Frame_mc)
    Fork_I = (me.inertia(TempFork, Ifork11, Ifork22, Ifork33, 0, 0, Ifork31), Fork_mc)
    WR_I = (me.inertia(Frame, Iwr11, Iwr22, Iwr11), WR_mc)
    WF_I = (me.inertia(Fork, Iwf11, Iwf22, Iwf11), WF_mc)
    BodyFrame = me.RigidBody("BodyFrame", Frame_mc, Frame, mframe, Frame_I)
    BodyFork = me.RigidBody("BodyFork", Fork_mc, Fork, mfork, Fork_I)
    BodyWR = me.RigidBody("BodyWR", WR_mc, WR, mwr, WR_I)
    BodyWF = me.RigidBody("BodyWF", WF_mc, WF, mwf, WF_I)

    kd = [q1d - u1, q2d - u2, q4d - u4, q5d - u5]
    conlist_speed = [WF_cont.vel(N) & Y.x, WF_cont.vel(N) & Y.y, WF_cont.vel(N) & Y.z]
    conlist_coord = [WF_cont.pos_from(WR_cont) & Y.z]
    loads = [
        (Frame_mc, -mframe * g * Y.z),
        (Fork_mc, -mfork * g * Y.z),
        (WF_mc, -mwf * g * Y.z),
        (WR_mc, -mwr * g * Y.z),
    ]
    bodies = [BodyFrame, BodyFork, BodyWR, BodyWF]

    pi, sin, cos, sqrt, acos = sm.pi, sm.sin, sm.cos, sm.sqrt, sm.acos
    PaperRadRear = 0.3
    PaperRadFront = 0.35
    HTA = (pi / 2 - pi / 10).evalf()
    TrailPaper = 0.08
    rake = (-(TrailPaper * sin(HTA) - (PaperRadFront * cos(HTA)))).evalf()
    PaperWb = 1.02
    PaperFrameCgX = 0.3
    PaperFrameCgZ = 0.9
    PaperForkCgX = 0.9
    PaperForkCgZ = 0.7
    FrameLength = (PaperWb * sin(HTA) - (rake - (PaperRadFront - PaperRadRear) * cos(HTA))).evalf()
    FrameCGNorm = (
        (PaperFrameCgZ - PaperRadRear - (PaperFrameCgX / sin(HTA)) * cos(HTA)) * sin(HTA)
    ).evalf()
    FrameCGPar = (
        PaperFrameCgX / sin(HTA)
        + (PaperFrameCgZ - PaperRadRear - PaperFrameCgX / sin(HTA) * cos(HTA)) * cos(HTA)
    ).evalf()
    tempa = PaperForkCgZ - PaperRadFront
    tempb = PaperWb - PaperForkCgX
    tempc = (sqrt(tempa**2 + tempb**2)).evalf()
    PaperForkL = (PaperWb * cos(HTA) - (PaperRadFront - PaperRadRear) * sin(HTA)).evalf()
    ForkCGNorm = (rake + (tempc * sin(pi / 2 - HTA - acos(tempa / tempc)))).evalf()
    ForkCGPar = (tempc * cos((pi / 2 - HTA) - acos(tempa / tempc)) - PaperForkL).evalf()

    v = _V
    values = {
        WFrad: PaperRadFront,
        WRrad: PaperRadRear,
        htangle: HTA,
        forkoffset: rake,
        forklength: PaperForkL,
        framelength: FrameLength,
        forkcg1: ForkCGPar,
        forkcg3: ForkCGNorm,
        framecg1: FrameCGNorm,
        framecg3: FrameCGPar,
        Iwr11: 0.0603,
        Iwr22: 0.12,
        Iwf11: 0.1405,
        Iwf22: 0.28,
        Ifork11: 0.05892,
        Ifork22: 0.06,
        Ifork33: 0.00708,
        Ifork31: 0.00756,
        Iframe11: 9.2,
        Iframe22: 11,
        Iframe33: 2.8,
        Iframe31: -2.4,
        mfork: 4,
        mframe: 85,
        mwf: 3,
        mwr: 2,
        g: 9.81,
    }
    op_point = {
        **{x.diff(): 0 for x in (u1, u2, u3, u4, u5, u6)},
        u1: 0,
        u2: 0,
        u3: v / PaperRadRear,
        u4: 0,
        u5: 0,
        u6: v / PaperRadFront,
        q1: 0,
        q2: 0,
        q4: 0,
        q5: 0,
    }
    return {
        "frame": N,
        "q_ind": [q1, q2, q5],
        "q_dependent": [q4],
        "configuration_constraints": conlist_coord,
        "u_ind": [u2, u3, u5],
        "u_dependent": [u1, u4, u6],
        "velocity_constraints": conlist_speed,
        "kd_eqs": kd,
        "bodies": bodies,
        "loads": loads,
        "values": values,
        "op_point": op_point,
        "v": v,
    }


def lean_steer_matrix(method_name: str) -> tuple[sm.Matrix, dict]:
    """Form and linearise the bicycle with one method, as SymPy's test does.

    Parameters
    ----------
    method_name : {"kane", "gibbs"}
        ``KanesMethod`` or :class:`symbolic.gibbs_appell.GibbsAppellMethod`.

    Returns
    -------
    A : Matrix (4 x 4)
        The lean/steer block of the state matrix, a function of ``v``.
    times : dict
        ``form`` and ``linearize`` wall times and ``form_cpu``,
        ``linearize_cpu`` process (CPU) times, in seconds.
    """
    from symbolic.gibbs_appell import GibbsAppellMethod

    classes = {"kane": me.KanesMethod, "gibbs": GibbsAppellMethod}
    if method_name not in classes:
        raise ValueError(f"method_name must be one of {sorted(classes)}, got {method_name!r}")
    model = whipple_bicycle()
    keys = (
        "q_ind",
        "q_dependent",
        "configuration_constraints",
        "u_ind",
        "u_dependent",
        "velocity_constraints",
        "kd_eqs",
    )
    t0, c0 = time.perf_counter(), time.process_time()
    method = classes[method_name](
        model["frame"], **{k: model[k] for k in keys}, constraint_solver="CRAMER"
    )
    if method_name == "kane":
        method.kanes_equations(model["bodies"], model["loads"])
    else:
        method.form_equations(model["bodies"], model["loads"])
    t1, c1 = time.perf_counter(), time.process_time()
    A, _B, _r = method.linearize(A_and_B=True, op_point=model["op_point"], linear_solver="CRAMER")
    t2, c2 = time.perf_counter(), time.process_time()
    A = A.xreplace(model["values"]).evalf().extract([1, 2, 3, 5], [1, 2, 3, 5])
    times = {"form": t1 - t0, "linearize": t2 - t1, "form_cpu": c1 - c0, "linearize_cpu": c2 - c1}
    return A, times


def max_error(A: sm.Matrix, speeds=range(6)) -> float:
    """Largest entry of ``|BENCHMARK_A - A|`` at the given speeds ``v``."""
    return max(float(abs(x)) for s in speeds for x in (BENCHMARK_A.subs(_V, s) - A.subs(_V, s)))


def _run_one(method_name: str) -> dict:
    A, times = lean_steer_matrix(method_name)
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {**times, "max_error": max_error(A), "max_rss_mb": rss_mb}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--method", choices=["kane", "gibbs", "both"], default="both")
    parser.add_argument("--json", action="store_true", help="print one JSON line (one method)")
    args = parser.parse_args(argv)
    if args.json:
        print(json.dumps(_run_one(args.method)))
        return
    names = ["kane", "gibbs"] if args.method == "both" else [args.method]
    results = {}
    for name in names:
        out = subprocess.run(
            [sys.executable, __file__, "--method", name, "--json"],
            check=True,
            capture_output=True,
            text=True,
        )
        results[name] = json.loads(out.stdout.strip().splitlines()[-1])
        r = results[name]
        print(
            f"{name:6s} form {r['form']:6.1f} s  linearize {r['linearize']:7.1f} s  "
            f"total {r['form'] + r['linearize']:7.1f} s (CPU "
            f"{r['form_cpu'] + r['linearize_cpu']:7.1f} s)  max RSS {r['max_rss_mb']:5.0f} MB  "
            f"max |A - benchmark| {r['max_error']:.1e}"
        )
    if len(results) == 2:
        wall = {k: r["form"] + r["linearize"] for k, r in results.items()}
        cpu = {k: r["form_cpu"] + r["linearize_cpu"] for k, r in results.items()}
        print(
            f"ratio gibbs / kane: {wall['gibbs'] / wall['kane']:.2f} (wall), "
            f"{cpu['gibbs'] / cpu['kane']:.2f} (CPU)"
        )


if __name__ == "__main__":
    main()
