"""The composite OASMC block (Section 2 on the robot's velocity loop, Sec. 3.2.2).

The robot's nominal f, h are written here from eqs (66)-(67) and every identity
(Sontag's V', the NTSMC surface (12), the second-order law (20) and the reaching
law it produces) is checked against them numerically, independently of the
generated code.
"""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest
import sympy as sm
from conftest import rename_symbols

from symbolic.composite_law import composite_law
from symbolic.wmr_model import velocity_dynamics, wmr_model
from wmr_control.blocks.composite import composite_controller, wmr_oasmc
from wmr_control.core.errors import SimulationError
from wmr_control.loop.closed_loop import closed_loop, initial_state
from wmr_control.loop.scenarios import SCENARIOS
from wmr_control.loop.simulate import run_scenario, simulate

TABLE2 = {"M": 6.64, "l": 0.065, "d": 0.145, "r": 0.08, "I": 0.06363, "I_w": 0.0008}
OUT = {
    n: i
    for i, n in enumerate(
        [
            "tau_R_cmd",
            "tau_L_cmd",
            "u1_U1",
            "u1_U2",
            "u2_U1",
            "u2_U2",
            "s_v",
            "s_psidot",
            "sdot_v",
            "sdot_psidot",
            "I_v",
            "I_psidot",
            "mu",
        ]
    )
}
DEFAULTS = {
    "alpha": 9,
    "beta": 7,
    "lambda": 0.5,
    "delta": 2.0,
    "Xi": 0.5,
    "sigma": 0.8,
    "varsigma": 0.08,
    "width": 0.02,
    "band": 0.01,
    "phi": 0.05,
}


def f_h(x, p=TABLE2):
    """Eqs (64)-(67): x' = f(x) + h U with U = (tau_R + tau_L, tau_R - tau_L)."""
    m, ell, d, r, inertia, iw = (p[k] for k in ("M", "l", "d", "r", "I", "I_w"))
    m1 = m + 2 * iw / r**2
    m2 = m * ell**2 + inertia + 2 * iw * d**2 / r**2
    f = np.array([m * ell * x[1] ** 2 / m1, -m * ell * x[0] * x[1] / m2])
    h = np.diag([1 / (r * m1), d / (r * m2)])
    return f, h


def _sig(x, p):
    return np.sign(x) * np.abs(x) ** p


def _sat(x):
    return np.clip(x, -1, 1)


def _spd(rng, n, scale=1.0):
    a = rng.normal(size=(n, n))
    return scale * (a @ a.T + 0.5 * np.eye(n))


@pytest.fixture(scope="module")
def oasmc():
    return wmr_oasmc()


@pytest.fixture(scope="module")
def oasmc_sontag():
    return wmr_oasmc(tracking="sontag")


def _random_inputs(rng):
    x = np.array([rng.uniform(-1.5, 1.5), rng.uniform(-2, 2)])
    xd = x + rng.normal(scale=0.3, size=2)
    xd_dot = rng.uniform(-2, 2, 2)
    xdot = rng.uniform(-3, 3, 2)
    return x, xd, xd_dot, xdot


# --------------------------------------------------------------------------- eqs (66)-(67)
def test_wmr_f_and_h_are_eqs_66_67():
    """velocity_dynamics of the Gibbs-Appell model is eqs (64)-(67), symbolically."""
    f, h, x = velocity_dynamics(wmr_model())
    m, ell, d, r, inertia, iw = sm.symbols("M l d r I I_w", positive=True)
    v, w = sm.symbols("v psidot", real=True)
    f = rename_symbols(f, [m, ell, d, r, inertia, iw, v, w])
    h = rename_symbols(h, [m, ell, d, r, inertia, iw, v, w])
    assert [s.name for s in x] == ["v", "psidot"]
    m1 = m + 2 * iw / r**2
    m2 = m * ell**2 + inertia + 2 * iw * d**2 / r**2
    f_paper = sm.Matrix([m * ell * w**2 / m1, -m * ell * v * w / m2])
    h_paper = sm.Matrix([[1 / (r * m1), 0], [0, d / (r * m2)]])
    assert sm.simplify(f - f_paper) == sm.zeros(2, 1)
    assert sm.simplify(h - h_paper) == sm.zeros(2, 2)


def test_oasmc_block_uses_the_table_2_nominal_model(oasmc):
    for k, v in TABLE2.items():
        assert oasmc.params[f"nominal_{k}"] == v
    assert oasmc.input_labels == [
        "v",
        "psidot",
        "v_d",
        "psidot_d",
        "v_d_dot",
        "psidot_d_dot",
        "v_dot",
        "psidot_dot",
    ]
    assert oasmc.state_labels == ["z_v", "z_psidot", "u2_U1", "u2_U2", "mu"]
    assert oasmc.output_labels == list(OUT)


# --------------------------------------------------------------------------- Sontag, eq (8)
def test_sontag_law_vdot_with_tracking_sontag(oasmc_sontag, rng):
    """tracking='sontag': with e = x - x_d, m = e.(f - x_d'), n = h^T e, r = e^T Q e,
    V' = m + n.u1 = -sqrt(m^2 + r n^T R^-1 n) (random SPD R, PSD Q)."""
    for _ in range(40):
        x, xd, xd_dot, xdot = _random_inputs(rng)
        R, Q = _spd(rng, 2, 5.0), _spd(rng, 2)
        params = {"oasmc_R": R, "oasmc_Q": Q}
        y = oasmc_sontag.output(0.0, [*x, 0.0, 0.0, 0.8], [*x, *xd, *xd_dot, *xdot], params=params)
        u1 = np.array([y[OUT["u1_U1"]], y[OUT["u1_U2"]]])
        f, h = f_h(x)
        e = x - xd
        m, n, r = e @ (f - xd_dot), h.T @ e, e @ Q @ e
        vdot = e @ (f + h @ u1 - xd_dot)
        want = -math.sqrt(m**2 + r * n @ np.linalg.solve(R, n))
        assert vdot == pytest.approx(want, rel=1e-9)
        assert vdot <= 0


def test_sontag_law_from_the_law_dict(rng):
    """The law dict's LfV, LhV, u1 with the WMR f, h: V' = LfV + LhV u1 = -sqrt(...)."""
    f, h, x = velocity_dynamics(wmr_model())
    law = composite_law(f, h, x, tracking="sontag")
    names = [s.name for s in law["args"]]
    R = sm.Matrix(2, 2, lambda i, j: sm.Symbol(f"R_{i}{j}", real=True))
    Rinv_n = R.inv() * law["LhV"].T
    exprs = [law["LfV"], *law["LhV"], *law["u1"], law["r"], (law["LhV"] * Rinv_n)[0, 0]]
    fn = sm.lambdify(law["args"], exprs, "math")
    for _ in range(25):
        xv, xd, xd_dot, xdot = _random_inputs(rng)
        Rv, Qv = _spd(rng, 2, 3.0), _spd(rng, 2)
        p = dict.fromkeys(names, 0.0)
        p.update(
            dict(
                zip(
                    ["v", "psidot", "xd_0", "xd_1", "xd_dot_0", "xd_dot_1"],
                    [*xv, *xd, *xd_dot],
                    strict=True,
                )
            )
        )
        p.update({f"R_{i}{j}": Rv[i, j] for i in range(2) for j in range(2)})
        p.update({f"Q_{i}{j}": Qv[i, j] for i in range(2) for j in range(2)})
        p.update(TABLE2)
        lfv, lhv0, lhv1, u10, u11, r, q = fn(*[p[n_] for n_ in names])
        # LfV, LhV against eqs (66)-(67)
        fv, hv = f_h(xv)
        e = xv - xd
        assert lfv == pytest.approx(e @ (fv - xd_dot), rel=1e-12)
        np.testing.assert_allclose([lhv0, lhv1], hv.T @ e, rtol=1e-12)
        vdot = lfv + lhv0 * u10 + lhv1 * u11
        assert vdot == pytest.approx(-math.sqrt(lfv**2 + r * q), rel=1e-10)


def test_sontag_u1_vanishes_at_zero_error(oasmc_sontag, rng):
    """e = 0 gives n = 0 and u1 = 0 by (8), whatever the drift."""
    for _ in range(10):
        x, _, xd_dot, xdot = _random_inputs(rng)
        y = oasmc_sontag.output(0.0, [*x, 0.0, 0.0, 0.8], [*x, *x, *xd_dot, *xdot])
        assert y[OUT["u1_U1"]] == 0.0 and y[OUT["u1_U2"]] == 0.0


def test_feedforward_nominal_error_dynamics(oasmc, rng):
    """tracking='feedforward': e' = f + h u1 - x_d' has V' = -sqrt(r n^T R^-1 n) <= 0,
    and u1 = h^-1 (x_d' - f) at e = 0."""
    for _ in range(40):
        x, xd, xd_dot, xdot = _random_inputs(rng)
        R, Q = _spd(rng, 2, 5.0), _spd(rng, 2)
        params = {"oasmc_R": R, "oasmc_Q": Q}
        y = oasmc.output(0.0, [*x, 0.0, 0.0, 0.8], [*x, *xd, *xd_dot, *xdot], params=params)
        u1 = np.array([y[OUT["u1_U1"]], y[OUT["u1_U2"]]])
        f, h = f_h(x)
        e = x - xd
        n, r = h.T @ e, e @ Q @ e
        vdot = e @ (f + h @ u1 - xd_dot)
        assert vdot == pytest.approx(-math.sqrt(r * n @ np.linalg.solve(R, n)), rel=1e-9)
        y0 = oasmc.output(0.0, [*x, 0.0, 0.0, 0.8], [*x, *x, *xd_dot, *xdot], params=params)
        np.testing.assert_allclose(y0[2:4], np.linalg.solve(h, xd_dot - f), rtol=1e-12)


def test_torque_allocation(oasmc, rng):
    """tau_R = (U1 + U2)/2, tau_L = (U1 - U2)/2 with U = u1 + u2."""
    for _ in range(10):
        x, xd, xd_dot, xdot = _random_inputs(rng)
        u2 = rng.normal(size=2)
        y = oasmc.output(0.0, [*x, *u2, 1.0], [*x, *xd, *xd_dot, *xdot])
        np.testing.assert_array_equal(y[4:6], u2)
        big_u = np.array(y[2:4]) + u2
        np.testing.assert_allclose(
            y[:2], [(big_u[0] + big_u[1]) / 2, (big_u[0] - big_u[1]) / 2], rtol=1e-13
        )


# --------------------------------------------------------------------------- NTSMC (9)-(21)
@pytest.mark.parametrize("alpha, beta", [(9, 7), (11, 9), (7, 5)])
def test_surface_and_second_order_law(alpha, beta, rng):
    """s = a(x - z), s' = a(x' - f - h u1), I = s + lambda sig(s')^(a/b) (12) real for
    s' < 0, and u2' = -(a h)^-1 [sig(s')^eps/kappa + mu sat(I/phi) + delta I] (20)
    (h is constant for the robot, so h' = 0), z' = f + h u1, mu' by (21)."""
    lam, delta, phi = 0.7, 1.5, 0.05
    a = np.array([[1.0, 0.3], [-0.2, 0.8]])
    blk = wmr_oasmc(
        {
            "oasmc_alpha": alpha,
            "oasmc_beta": beta,
            "oasmc_lambda": lam,
            "oasmc_delta": delta,
            "oasmc_a": a,
        }
    )
    ratio = alpha / beta
    kappa, eps = lam * ratio, 2 - ratio
    negatives = 0
    for _ in range(30):
        x, xd, xd_dot, xdot = _random_inputs(rng)
        z = x + rng.normal(scale=0.2, size=2)
        u2 = rng.normal(size=2)
        mu = rng.uniform(0.9, 3.0)
        state, inputs = [*z, *u2, mu], [*x, *xd, *xd_dot, *xdot]
        y = np.asarray(blk.output(0.0, state, inputs))
        rates = np.asarray(blk.dynamics(0.0, state, inputs))
        f, h = f_h(x)
        u1 = y[2:4]
        s = a @ (x - z)
        sdot = a @ (xdot - f - h @ u1)
        surface = s + lam * _sig(sdot, ratio)
        negatives += int(np.sum(sdot < 0))
        np.testing.assert_allclose(y[6:8], s, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(y[8:10], sdot, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(y[10:12], surface, rtol=1e-10, atol=1e-12)
        assert y[12] == mu
        np.testing.assert_allclose(rates[:2], f + h @ u1, rtol=1e-12)
        bracket = _sig(sdot, eps) / kappa + mu * _sat(surface / phi) + delta * surface
        np.testing.assert_allclose(rates[2:4], -np.linalg.solve(a @ h, bracket), rtol=1e-9)
        s_norm = np.linalg.norm(s)
        if abs(s_norm - DEFAULTS["varsigma"]) > DEFAULTS["width"]:
            assert rates[4] == pytest.approx(
                DEFAULTS["Xi"] * s_norm * np.sign(s_norm - DEFAULTS["varsigma"]), rel=1e-10
            )
    assert negatives > 10  # negative s' really exercised


def test_reaching_law_17_along_the_nominal_loop(rng):
    """On the nominal plant x' = f + h(u1 + u2) the law (20) gives
    I' = -kappa |s'|^phi (mu sat(I/phi) + delta I), the reaching law (17) scaled by
    kappa |s'|^phi >= 0, so I I' <= 0. I' by central differences along the flow."""
    a = np.array([[1.0, 0.2], [0.1, 1.0]])
    blk = wmr_oasmc({"oasmc_a": a})
    lam, delta, phi = DEFAULTS["lambda"], DEFAULTS["delta"], DEFAULTS["phi"]
    ratio = DEFAULTS["alpha"] / DEFAULTS["beta"]
    kappa = lam * ratio

    def evaluate(state, xd, xd_dot):
        x = state[:2]
        y0 = blk.output(0.0, state[2:], [*x, *xd, *xd_dot, 0.0, 0.0])
        f, h = f_h(x)
        xdot = f + h @ (np.array(y0[2:4]) + state[4:6])
        inputs = [*x, *xd, *xd_dot, *xdot]
        y = np.asarray(blk.output(0.0, state[2:], inputs))
        rates = np.asarray(blk.dynamics(0.0, state[2:], inputs))
        return y, np.concatenate([xdot, rates])

    hstep = 1e-6
    for _ in range(25):
        x = np.array([rng.uniform(0, 1.5), rng.uniform(-1.5, 1.5)])
        state = np.concatenate(
            [
                x,
                x + rng.normal(scale=0.1, size=2),
                rng.normal(scale=0.5, size=2),
                [rng.uniform(0.9, 2.0)],
            ]
        )
        xd = x + rng.normal(scale=0.2, size=2)
        xd_dot, xd_ddot = rng.normal(size=2), rng.normal(size=2)
        y, flow = evaluate(state, xd, xd_dot)
        _, h = f_h(x)
        sdot, surface = y[8:10], y[10:12]
        np.testing.assert_allclose(sdot, a @ h @ state[4:6], rtol=1e-9, atol=1e-12)
        up, _ = evaluate(state + hstep * flow, xd + hstep * xd_dot, xd_dot + hstep * xd_ddot)
        dn, _ = evaluate(state - hstep * flow, xd - hstep * xd_dot, xd_dot - hstep * xd_ddot)
        idot = (up[10:12] - dn[10:12]) / (2 * hstep)
        mu = state[6]
        want = -kappa * np.abs(sdot) ** (ratio - 1) * (mu * _sat(surface / phi) + delta * surface)
        np.testing.assert_allclose(idot, want, rtol=2e-5, atol=1e-6)
        assert np.all(surface * idot <= 1e-6)


def test_filter_mode_sdot(rng):
    """sdot='filter': s' = (s - w)/T_f, w' = (s - w)/T_f, no acceleration inputs."""
    blk = wmr_oasmc({"oasmc_T_f": 0.02}, sdot="filter")
    assert blk.input_labels == ["v", "psidot", "v_d", "psidot_d", "v_d_dot", "psidot_d_dot"]
    assert blk.state_labels[-2:] == ["w_v", "w_psidot"]
    assert not any("_dot" in i and "_d_" not in i for i in blk.input_labels)
    for _ in range(10):
        x, xd, xd_dot, _ = _random_inputs(rng)
        z, w = x + rng.normal(scale=0.2, size=2), rng.normal(scale=0.2, size=2)
        state = [*z, 0.1, -0.1, 1.0, *w]
        y = blk.output(0.0, state, [*x, *xd, *xd_dot])
        rates = blk.dynamics(0.0, state, [*x, *xd, *xd_dot])
        s = x - z
        np.testing.assert_allclose(y[6:8], s, rtol=1e-12)
        np.testing.assert_allclose(y[8:10], (s - w) / 0.02, rtol=1e-10)
        np.testing.assert_allclose(rates[-2:], (s - w) / 0.02, rtol=1e-10)


def test_actuator_outputs_do_not_depend_on_the_measured_acceleration(oasmc, rng):
    """What the declaration says: tau_*_cmd is independent of v_dot, psidot_dot
    (only s', I use them), so the loop evaluates the torques before the plant."""
    reads = oasmc.spec.default.feedthrough()
    assert not {"v_dot", "psidot_dot"} & set(reads["tau_R_cmd"] + reads["tau_L_cmd"])
    assert {"v_dot", "psidot_dot"} <= set(reads["sdot_v"] + reads["sdot_psidot"])
    x, xd, xd_dot, xdot = _random_inputs(rng)
    state = [*x, 0.3, -0.2, 1.0]
    a = oasmc.output(0.0, state, [*x, *xd, *xd_dot, *xdot])
    b = oasmc.output(0.0, state, [*x, *xd, *xd_dot, *(xdot + 5.0)])
    assert a[:6] == pytest.approx(b[:6], abs=0) and a[8] != b[8]


def test_generic_composite_controller_underactuated(rng):
    """composite_controller on x1' = x2, x2' = -c sin x1 + b u (m < n, feedforward):
    the residual drift (I - h h^+)(f - x_d') stays in Sontag's m and
    V' = e.(f + h u1 - x_d') = -sqrt(m^2 + r n^T R^-1 n)."""
    x1, x2 = sm.symbols("x1 x2", real=True)
    b, c = sm.symbols("b c", positive=True)
    blk = composite_controller(
        [x2, -c * sm.sin(x1)],
        [[0], [b]],
        [x1, x2],
        x_names=["x1", "x2"],
        u_names=["u"],
        nominal={b: 2.0, c: 3.0},
        params={"a": [[0.5, 1.0]], "R": [[4.0]]},
        prefix="ctl",
        nominal_prefix="nom",
        name="ctl",
    )
    assert blk.params["nom_b"] == 2.0 and blk.params["nom_c"] == 3.0
    for _ in range(20):
        x = rng.uniform(-1, 1, 2)
        xd, xd_dot = x + rng.normal(scale=0.3, size=2), rng.normal(size=2)
        y = blk.output(0.0, [*x, 0.0, 1.0], [*x, *xd, *xd_dot, 0.0, 0.0])
        u1 = y[1]
        f = np.array([x[1], -3.0 * math.sin(x[0])])
        h = np.array([0.0, 2.0])
        e = x - xd
        m = e[0] * (f[0] - xd_dot[0])
        n = h @ e
        vdot = e @ (f + h * u1 - xd_dot)
        assert vdot == pytest.approx(-math.sqrt(m**2 + (e @ e) * n**2 / 4.0), rel=1e-9)


# --------------------------------------------------------------------------- validation
BAD_DESIGN = [
    ({"oasmc_alpha": 8}, "oasmc_alpha"),
    ({"oasmc_beta": 6}, "oasmc_beta"),
    ({"oasmc_alpha": 9.5}, "oasmc_alpha"),
    ({"oasmc_alpha": 15, "oasmc_beta": 7}, "oasmc_alpha/oasmc_beta"),
    ({"oasmc_alpha": 7, "oasmc_beta": 7}, "oasmc_alpha/oasmc_beta"),
    ({"oasmc_alpha": 3, "oasmc_beta": 5}, "oasmc_alpha/oasmc_beta"),
    ({"oasmc_alpha": 3, "oasmc_beta": 2}, "oasmc_beta"),
    ({"oasmc_lambda": 0.0}, "oasmc_lambda"),
    ({"oasmc_lambda": -0.5}, "oasmc_lambda"),
    ({"oasmc_R": [[1.0, 2.0], [2.0, 1.0]]}, "oasmc_R"),
    ({"oasmc_R": [[1.0, 0.3], [0.0, 1.0]]}, "oasmc_R"),
    ({"oasmc_R": [[0.0, 0.0], [0.0, 1.0]]}, "oasmc_R"),
    ({"oasmc_Q": [[1.0, 0.5], [0.0, 1.0]]}, "oasmc_Q"),
    ({"oasmc_Q": [[-1.0, 0.0], [0.0, 1.0]]}, "oasmc_Q"),
    ({"oasmc_a": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]}, "oasmc_a"),
    ({"oasmc_a": [1.0, 0.0]}, "oasmc_a"),
    ({"oasmc_delta": float("nan")}, "oasmc_delta"),
    ({"oasmc_foo": 1.0}, "oasmc_foo"),
]


@pytest.mark.parametrize("params, key", BAD_DESIGN, ids=[str(p) for p, _ in BAD_DESIGN])
def test_bad_design_is_refused_at_construction(params, key):
    with pytest.raises(ValueError, match=key.replace("/", "/")):
        wmr_oasmc(params=params)
    with pytest.raises(ValueError, match=key):
        run_scenario("sim1", "oasmc", params=params, t_final=0.1)


@pytest.fixture(scope="module")
def loop():
    sys = closed_loop("sim1")
    return sys, initial_state(sys, SCENARIOS["sim1"].plant_state)


@pytest.mark.parametrize("params, key", BAD_DESIGN, ids=[str(p) for p, _ in BAD_DESIGN])
def test_bad_design_is_refused_at_simulation_time(loop, params, key):
    sys, x0 = loop
    with pytest.raises(ValueError, match=key):
        simulate(sys, x0, 0.05, params=params)


def test_bad_design_via_input_output_response(loop):
    sys, x0 = loop
    with pytest.raises(ValueError, match="oasmc_beta"):
        ct.input_output_response(sys, [0.0, 0.01], 0, x0, params={"oasmc_beta": 4})
    with pytest.raises(ValueError, match="nominal_M"):
        ct.input_output_response(sys, [0.0, 0.01], 0, x0, params={"nominal_M": -6.64})


def test_missing_nominal_value_and_bad_options():
    x1 = sm.Symbol("x1", real=True)
    b, c = sm.symbols("b c", positive=True)
    with pytest.raises(ValueError, match=r"nominal.*missing \['c'\]"):
        composite_controller(
            [-c * x1],
            [[b]],
            [x1],
            x_names=["x1"],
            u_names=["u"],
            nominal={b: 2.0},
            params={"R": [[1.0]]},
        )
    with pytest.raises(ValueError, match="x_names"):
        composite_controller(
            [-c * x1], [[b]], [x1], x_names=["x1", "x2"], u_names=["u"], nominal={b: 2.0, c: 1.0}
        )
    for kw, key in (({"tracking": "optimal"}, "tracking"), ({"sdot": "observer"}, "sdot")):
        with pytest.raises(ValueError, match=f"{key} = "):
            wmr_oasmc(**kw)
        with pytest.raises(ValueError, match=f"{key} = "):
            run_scenario("sim1", "oasmc", t_final=0.1, **kw)
        with pytest.raises(ValueError, match=f"{key} = "):
            composite_law([-c * x1], [[b]], [x1], **kw)


SINGULAR_A = [[1.0, 0.0], [1.0, 0.0]]  # a h has two equal rows for any h


def test_singular_a_h_is_refused_clearly():
    """At construction (h does not depend on the state): a ValueError naming oasmc_a."""
    with pytest.raises(ValueError, match=r"^oasmc_a = .*a h is singular"):
        wmr_oasmc(params={"oasmc_a": SINGULAR_A})


def test_singular_a_h_given_at_run_time_is_refused_before_evaluating():
    """An a given at run time (past the construction check) is refused, naming
    oasmc_a, before the law is evaluated: not ZeroDivisionError."""
    blk = wmr_oasmc()
    x, u = [0.5, 0.1, 0.0, 0.0, 0.8], [0.5, 0.1, 0.6, 0.2, 0.0, 0.0, 0.1, 0.1]
    assert np.all(np.isfinite(blk.output(1.0, x, u)))
    with pytest.raises(ValueError, match=r"^oasmc_a = .*a h is singular"):
        blk.output(1.0, x, u, params={"oasmc_a": SINGULAR_A})


def test_singular_a_h_in_a_simulation():
    with pytest.raises(ValueError, match=r"^oasmc_a = .*a h is singular"):
        run_scenario("sim1", "oasmc", params={"oasmc_a": SINGULAR_A}, t_final=0.1)
    # a loop built with the default a and simulated with the singular one
    sys = closed_loop("sim1")
    x0 = initial_state(sys, SCENARIOS["sim1"].plant_state)
    with pytest.raises(ValueError, match=r"^oasmc_a = .*a h is singular"):
        simulate(sys, x0, 0.1, params={"oasmc_a": SINGULAR_A})


def test_state_dependent_h_singular_at_run_time():
    """x' = -c x + b x u: a h = b x is singular at x = 0 only, so it is a run-time error."""
    x1 = sm.Symbol("x1", real=True)
    b, c = sm.symbols("b c", positive=True)
    blk = composite_controller(
        [-c * x1], [[b * x1]], [x1], x_names=["x1"], u_names=["u"], nominal={b: 2.0, c: 1.0}
    )
    states = [0.0] * blk.nstates
    assert np.all(np.isfinite(blk.output(0.3, states, [0.5, 0.0, 0.0, 0.0])))
    with pytest.raises(SimulationError, match="singular") as err:
        blk.output(0.3, states, [0.0, 0.0, 0.0, 0.0])
    assert err.value.time == 0.3


def test_nominal_override_at_construction(rng):
    """nominal_* keys set the controller's model: u1 = h^-1 (x_d' - f) at e = 0 with the
    overridden mass in f and h."""
    blk = wmr_oasmc(params={"nominal_M": 7.5, "oasmc_lambda": 0.6})
    assert blk.params["nominal_M"] == 7.5 and blk.params["oasmc_lambda"] == 0.6
    x, _, xd_dot, xdot = _random_inputs(rng)
    y = blk.output(0.0, [*x, 0.0, 0.0, 0.8], [*x, *x, *xd_dot, *xdot])
    f, h = f_h(x, {**TABLE2, "M": 7.5})
    np.testing.assert_allclose(y[2:4], np.linalg.solve(h, xd_dot - f), rtol=1e-12)
    with pytest.raises(ValueError, match="nominal_M"):
        wmr_oasmc(params={"nominal_M": -1.0})
    with pytest.raises(ValueError, match="nominal_foo"):
        wmr_oasmc(params={"nominal_foo": 1.0})


@pytest.mark.slow
def test_controller_for_a_variant_robot_builds_and_matches_its_model():
    """The OASMC of a robot with payload and caster (non-diagonal mass matrix)
    builds (about 40 s: symbolic inverses by adjugate) and its feedforward
    inverts that robot's nominal dynamics: with e = 0 and x_d' given, the
    nominal rate f + h u1 equals x_d'."""
    import numpy as np

    from symbolic.wmr_model import WMRVariant

    variant = WMRVariant(payload=True, caster=True)
    ctrl = wmr_oasmc(variant=variant)
    assert "nominal_m_p" in ctrl.params and "nominal_c_x" in ctrl.params
    x = [0.8, 0.3]
    xd_dot = [0.4, -0.2]
    state = [0.0, 0.0, 0.0, 0.0, 0.8]
    u = [*x, *x, *xd_dot, 0.0, 0.0]
    rates = ctrl.dynamics(0.0, state, u)
    np.testing.assert_allclose(rates[:2], xd_dot, rtol=1e-9, atol=1e-12)


def test_a_nominal_model_that_overflows_is_a_clear_error():
    # h(nominal_r = 1e300) overflows in floating point: a ValueError naming
    # the nominal parameters, never an OverflowError from inside the check
    from wmr_control.loop.sampled import controller_program

    dp = controller_program("oasmc")
    with pytest.raises(ValueError, match=r"cannot be evaluated at .*nominal_r = 1e\+300"):
        dp.defaults({"nominal_r": 1e300})
