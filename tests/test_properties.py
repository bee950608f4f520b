"""Property tests (hypothesis) over random parameters and states in their
allowed ranges: energy conservation of the unforced robot, V' <= 0 under
Sontag's law, the identity (63) of the kinematic law, and no NaN in a
result without an error."""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest
import sympy as sm
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

FAST = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
SLOW = settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def real(lo, hi):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


# -- the plant conserves its kinetic energy without torques ----------------

PLANT_RANGES = {
    "M": real(1.0, 20.0),
    "I": real(0.01, 1.0),
    "I_w": real(1e-4, 1e-2),
    "l": real(0.0, 0.2),
    "d": real(0.05, 0.3),
    "r": real(0.03, 0.15),
}


@cache
def _kinetic_energy():
    from symbolic.wmr_model import wmr_model

    model = wmr_model()
    p = model.parameters
    names = ("M", "I", "I_w", "l", "d", "r")
    v, w = sm.symbols("v w")
    speeds = sm.Matrix([v, w])
    energy = (speeds.T * model.mass_matrix * speeds)[0, 0] / 2
    return sm.lambdify([*(p[n] for n in names), v, w], energy)


@FAST
@given(
    phys=st.fixed_dictionaries(PLANT_RANGES),
    psi=real(-math.pi, math.pi),
    v=real(-2.0, 2.0),
    w=real(-3.0, 3.0),
)
def test_unforced_plant_conserves_kinetic_energy(phys, psi, v, w):
    from scipy.integrate import solve_ivp

    from wmr_control.blocks.plant import wmr_plant

    plant = wmr_plant()
    params = {**plant.params, **{f"plant_{k}": val for k, val in phys.items()}}
    params["plant_friction_FC"] = params["plant_friction_B"] = 0.0

    def rhs(t, x):
        return plant.updfcn(t, x, [0.0, 0.0], params)

    sol = solve_ivp(rhs, (0.0, 1.0), [0.0, 0.0, psi, v, w], method="DOP853", rtol=1e-11, atol=1e-12)
    assert sol.success
    energy = _kinetic_energy()
    args = [phys[n] for n in ("M", "I", "I_w", "l", "d", "r")]
    e0 = energy(*args, v, w)
    e1 = energy(*args, sol.y[3, -1], sol.y[4, -1])
    assert abs(e1 - e0) <= 1e-7 * max(e0, 1e-6)


# -- Sontag's law gives V' <= 0 --------------------------------------------


@cache
def _sontag(m_inputs):
    from symbolic.lie import sontag_law

    a = sm.Symbol("a", real=True)
    n = sm.Matrix(sm.symbols(f"n0:{m_inputs}", real=True))
    r = sm.Symbol("r", nonnegative=True)
    rho = sm.symbols(f"rho0:{m_inputs}", positive=True)
    from symbolic.codegen import generate

    u = sontag_law(a, n.T, r, sm.diag(*rho))  # a general R: tests/test_lie.py
    vdot = a + (n.T * u)[0, 0]
    # As the blocks evaluate it: generated scalar code (math, cse).
    fn = generate(f"prop_sontag_{m_inputs}", [vdot], [a, *n, r, *rho])
    return lambda *values: fn.scalar(*values)[0]


@FAST
@given(m_inputs=st.integers(1, 3), data=st.data())
def test_sontag_law_gives_a_nonpositive_vdot(m_inputs, data):
    a = data.draw(real(-1e3, 1e3), label="L_f V")
    n = data.draw(st.lists(real(-1e3, 1e3), min_size=m_inputs, max_size=m_inputs), label="n")
    r = data.draw(real(0.0, 1e3), label="r")
    rho = data.draw(st.lists(real(0.01, 100), min_size=m_inputs, max_size=m_inputs), label="R")
    q = float(sum(ni * ni / ri for ni, ri in zip(n, rho)))
    if q == 0.0:
        # Where L_h V = 0 no input acts on V: a CLF has L_f V < 0 there (the
        # condition under which Sontag's formula is defined), so draw it so.
        a = -abs(a)
    vdot = float(_sontag(m_inputs)(a, *n, r, *rho))
    scale = abs(a) + math.sqrt(r * q) + 1.0
    assert vdot <= 1e-9 * scale
    if q > 1e-12:  # the stated value, eq (8)
        assert vdot == pytest.approx(-math.sqrt(a * a + r * q), rel=1e-6, abs=1e-9 * scale)


@cache
def _lie_system():
    from symbolic.lie import lie_derivatives, sontag_law

    x1, x2 = sm.symbols("x1 x2", real=True)
    c = sm.symbols("c0:4", real=True)
    f = [c[0] * x2 + c[1] * sm.sin(x1), c[2] * x1 * x2 - x2**3]
    h = [[1 + x1**2 / 4, 0], [c[3] * x1, 2 + sm.cos(x2)]]
    V = (x1**2 + x1 * x2 / 2 + x2**2) / 2
    LfV, LhV = lie_derivatives(f, h, V, [x1, x2])
    u = sontag_law(LfV, LhV, x1**2 + x2**2, sm.eye(2))
    vdot = LfV + (LhV * u)[0, 0]
    from symbolic.codegen import generate

    fn = generate("prop_lie", [vdot], [x1, x2, *c])
    return lambda *values: fn.scalar(*values)[0]


@FAST
@given(
    x=st.lists(real(-3, 3), min_size=2, max_size=2),
    c=st.lists(real(-2, 2), min_size=4, max_size=4),
)
def test_sontag_law_on_lie_derivatives_of_a_system_gives_a_nonpositive_vdot(x, c):
    assert _lie_system()(*x, *c) <= 1e-9


# -- eq (63): V' = -K1|s1| - K2|s2| outside the boundary layer -------------


@cache
def _kinematic(saturation):
    from symbolic.codegen import generate
    from symbolic.kinematic_smc import kinematic_law

    law = kinematic_law(saturation)
    fn = generate(f"prop_kin_{saturation}", [law["lyapunov_rate"], *law["surfaces"]], law["args"])
    return [s.name for s in law["args"]], fn


@FAST
@given(
    saturation=st.sampled_from(["smooth", "linear"]),
    s_target=st.tuples(real(0.06, 1.0), real(0.06, 1.0)),
    signs=st.tuples(st.sampled_from([-1, 1]), st.sampled_from([-1, 1])),
    q2=real(-0.5, 0.5),
    vr=real(0.1, 1.5),
    rates=st.lists(real(-1, 1), min_size=6, max_size=6),
    gains=st.tuples(real(0.8, 3.0), real(0.8, 3.0)),
)
def test_eq_63_identity(saturation, s_target, signs, q2, vr, rates, gains):
    names, fn = _kinematic(saturation)
    q1 = signs[0] * s_target[0]
    q3 = signs[1] * s_target[1] - math.atan(q2 * vr)
    assume(abs(q3) < 3.0 and abs(1 + vr * q1 / (1 + (q2 * vr) ** 2)) > 0.2)
    vals = {
        "q1": q1, "q2": q2, "q3": q3, "vr": vr,
        "vr_dot": rates[0], "psidot_r": rates[1], "vr_ddot": rates[2],
        "psidot_r_dot": rates[3], "v": rates[4], "psidot": rates[5],
        "K1": gains[0], "K2": gains[1], "phi": 0.05, "Xi": 0.5, "sigma": 0.8,
        "varsigma": 0.08, "width": 0.02, "band": 0.01,
    }  # fmt: skip
    vdot, s1, s2 = fn.scalar(*[vals[n] for n in names])
    assert abs(s1) > 0.05 and abs(s2) > 0.05
    assert vdot == pytest.approx(-gains[0] * abs(s1) - gains[1] * abs(s2), rel=1e-9)


# -- a result never holds a NaN without an error ----------------------------


@pytest.fixture(scope="module")
def loops():
    from wmr_control.loop.closed_loop import closed_loop

    return {c: closed_loop("sim1", controller=c) for c in ("oasmc", "asmc")}


@SLOW
@given(
    controller=st.sampled_from(["oasmc", "asmc"]),
    plant=st.fixed_dictionaries({"plant_M": real(2.0, 15.0), "plant_I": real(0.02, 0.3)}),
    gains=st.fixed_dictionaries({"kin_phi": real(0.01, 0.2), "kin_Xi": real(0.1, 2.0)}),
    pose=st.tuples(real(-1, 1), real(-1, 1), real(-math.pi, math.pi), real(-1, 2), real(-2, 2)),
)
def test_a_result_never_holds_a_nan_without_an_error(loops, controller, plant, gains, pose):
    from wmr_control.core.errors import SimulationError
    from wmr_control.loop.closed_loop import initial_state
    from wmr_control.loop.simulate import simulate

    loop = loops[controller]
    params = {**plant, **gains}
    try:
        res = simulate(loop, initial_state(loop, list(pose), params), 0.3, params=params)
    except SimulationError as exc:  # an error is fine: it names time and signal
        assert exc.time is not None and str(exc)
        return
    for name, values in res.signals.items():
        assert np.all(np.isfinite(values)), name
