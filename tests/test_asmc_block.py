"""The ASMC baseline block: equivalent control + adaptive reaching law, eq (21).

Checked against the nominal model of eqs (66)-(67) written here: on it the law
gives s' = -k s - K sw(s), so V = |s|^2/2 decreases as -k|s|^2 - sum K_i |s_i|.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sm

from symbolic.asmc_law import asmc_law
from symbolic.functions import Sat
from symbolic.wmr_model import velocity_dynamics, wmr_model
from wmr_control.blocks.asmc import ASMC_PARAMS, wmr_asmc
from wmr_control.loop.closed_loop import closed_loop, initial_state
from wmr_control.loop.scenarios import SCENARIOS
from wmr_control.loop.simulate import run_scenario, simulate

TABLE2 = {"M": 6.64, "l": 0.065, "d": 0.145, "r": 0.08, "I": 0.06363, "I_w": 0.0008}
P = ASMC_PARAMS.defaults()
K_LIN, PHI = P["asmc_k"], P["asmc_phi"]


def f_h(x, p=TABLE2):
    """Eqs (64)-(67): x' = f(x) + h U with U = (tau_R + tau_L, tau_R - tau_L)."""
    m, ell, d, r, inertia, iw = (p[k] for k in ("M", "l", "d", "r", "I", "I_w"))
    m1 = m + 2 * iw / r**2
    m2 = m * ell**2 + inertia + 2 * iw * d**2 / r**2
    f = np.array([m * ell * x[1] ** 2 / m1, -m * ell * x[0] * x[1] / m2])
    return f, np.diag([1 / (r * m1), d / (r * m2)])


@pytest.fixture(scope="module")
def asmc():
    return wmr_asmc()


@pytest.fixture(scope="module")
def asmc_sgn():
    return wmr_asmc(switching="sgn")


def _case(rng, s_low, s_high):
    x = np.array([rng.uniform(-1.5, 1.5), rng.uniform(-2, 2)])
    s = rng.choice([-1, 1], 2) * rng.uniform(s_low, s_high, 2)
    return x, x - s, rng.uniform(-2, 2, 2), rng.uniform(0.8, 4.0, 2)


def _sdot(blk, x, xd, xd_dot, gains):
    """s' = x' - x_d' on the nominal plant driven by the block's U."""
    y = blk.output(0.0, gains, [*x, *xd, *xd_dot])
    f, h = f_h(x)
    big_u = np.array(y[2:4])
    np.testing.assert_allclose(
        y[:2], [(big_u[0] + big_u[1]) / 2, (big_u[0] - big_u[1]) / 2], rtol=1e-13
    )
    np.testing.assert_allclose(y[4:6], x - xd, rtol=1e-13)
    np.testing.assert_array_equal(y[6:8], gains)
    return f + h @ big_u - xd_dot, x - xd


@pytest.mark.parametrize("s_range", [(1.2 * PHI, 1.0), (1e-3, 0.9 * PHI)], ids=["out", "in"])
def test_nominal_sliding_dynamics_sat(asmc, rng, s_range):
    """s' = -k s - K sat(s/phi), V' = -k|s|^2 - K.|s| outside, -k|s|^2 - K.s^2/phi inside."""
    for _ in range(30):
        x, xd, xd_dot, gains = _case(rng, *s_range)
        sdot, s = _sdot(asmc, x, xd, xd_dot, gains)
        np.testing.assert_allclose(sdot, -K_LIN * s - gains * np.clip(s / PHI, -1, 1), rtol=1e-9)
        vdot = s @ sdot
        inside = s_range[1] < PHI
        want = -K_LIN * s @ s - (gains @ (s**2) / PHI if inside else gains @ np.abs(s))
        assert vdot == pytest.approx(want, rel=1e-9)


def test_nominal_sliding_dynamics_sgn(asmc_sgn, rng):
    """switching='sgn': s' = -k s - K sgn(s) even inside the boundary layer."""
    for _ in range(30):
        x, xd, xd_dot, gains = _case(rng, 1e-4, 0.5)
        sdot, s = _sdot(asmc_sgn, x, xd, xd_dot, gains)
        np.testing.assert_allclose(sdot, -K_LIN * s - gains * np.sign(s), rtol=1e-9)


def test_zero_error_is_the_nominal_inverse(asmc, rng):
    for _ in range(10):
        x, _, xd_dot, gains = _case(rng, 0.1, 0.2)
        y = asmc.output(0.0, gains, [*x, *x, *xd_dot])
        f, h = f_h(x)
        np.testing.assert_allclose(y[2:4], np.linalg.solve(h, xd_dot - f), rtol=1e-12)


def test_gain_rates_are_eq_21_per_channel(asmc, rng):
    xi, sigma, vs, width = P["asmc_Xi"], P["asmc_sigma"], P["asmc_varsigma"], P["asmc_width"]
    for _ in range(30):
        x, xd, xd_dot, gains = _case(rng, 0.0, 0.5)
        gains = gains + 0.1  # above the blend band
        rates = asmc.dynamics(0.0, gains, [*x, *xd, *xd_dot])
        for si, ri in zip(np.abs(x - xd), rates, strict=True):
            if abs(si - vs) > width:
                assert ri == pytest.approx(xi * si * np.sign(si - vs), rel=1e-12)
        assert list(asmc.dynamics(0.0, [sigma, sigma - 0.3], [*x, *xd, *xd_dot])) == [sigma] * 2


def test_asmc_law_symbolically():
    """f + h u - x_d' = -k s - K sat(s/phi), for the robot's f and h, symbolically."""
    f, h, x = velocity_dynamics(wmr_model())
    law = asmc_law(f, h, x)
    by = {s.name: s for s in law["args"]}
    u = law["outputs"][:2, 0]
    s = sm.Matrix([x[0] - by["xd_0"], x[1] - by["xd_1"]])
    closed = f + h * u - sm.Matrix([by["xd_dot_0"], by["xd_dot_1"]])
    want = -by["k"] * s - sm.Matrix([by[f"K_{i}"] * Sat(s[i] / by["phi"]) for i in range(2)])
    assert sm.simplify(closed - want) == sm.zeros(2, 1)


def test_asmc_block_signals_and_validation(asmc):
    assert asmc.input_labels == ["v", "psidot", "v_d", "psidot_d", "v_d_dot", "psidot_d_dot"]
    assert asmc.state_labels == ["K_v", "K_psidot"]
    assert asmc.output_labels == [
        "tau_R_cmd",
        "tau_L_cmd",
        "U1",
        "U2",
        "s_v",
        "s_psidot",
        "K_v",
        "K_psidot",
    ]
    with pytest.raises(ValueError, match="switching = 'tanh'"):
        wmr_asmc(switching="tanh")
    with pytest.raises(ValueError, match="switching = 'tanh'"):
        run_scenario("sim1", "asmc", switching="tanh", t_final=0.1)
    for bad, key in (
        ({"asmc_k": 0.0}, "asmc_k"),
        ({"asmc_phi": -1.0}, "asmc_phi"),
        ({"asmc_foo": 1.0}, "asmc_foo"),
    ):
        with pytest.raises(ValueError, match=key):
            wmr_asmc(bad)


def test_asmc_params_at_simulation_time():
    sys = closed_loop("sim1", controller="asmc")
    x0 = initial_state(sys, SCENARIOS["sim1"].plant_state)
    for bad, key in (
        ({"asmc_k": -1.0}, "asmc_k"),
        ({"asmc_sigma": math.inf}, "asmc_sigma"),
        ({"asmc_foo": 1.0}, "asmc_foo"),
        ({"nominal_r": 0.0}, "nominal_r"),
    ):
        with pytest.raises(ValueError, match=key):
            simulate(sys, x0, 0.05, params=bad)
    # a valid override at simulation time changes the result
    base = simulate(sys, x0, 0.3)
    harder = simulate(sys, x0, 0.3, params={"asmc_k": 6.0})
    assert abs(base["tau_R"][-1] - harder["tau_R"][-1]) > 1e-6


def test_nominal_override_at_construction(rng):
    blk = wmr_asmc({"nominal_M": 7.5, "asmc_k": 3.0})
    assert blk.params["nominal_M"] == 7.5 and blk.params["asmc_k"] == 3.0
    x, _, xd_dot, gains = _case(rng, 0.1, 0.2)
    y = blk.output(0.0, gains, [*x, *x, *xd_dot])
    f, h = f_h(x, {**TABLE2, "M": 7.5})
    np.testing.assert_allclose(y[2:4], np.linalg.solve(h, xd_dot - f), rtol=1e-12)


def test_nominal_override_through_run_scenario():
    """The same nominal_* key reaches whichever controller runs, and changes it."""
    for controller in ("oasmc", "asmc"):
        base = run_scenario("sim1", controller, t_final=0.3)
        heavier = run_scenario("sim1", controller, t_final=0.3, params={"nominal_M": 8.0})
        assert heavier.settings["params"]["nominal_M"] == 8.0
        assert abs(heavier["tau_R"][-1] - base["tau_R"][-1]) > 1e-4
