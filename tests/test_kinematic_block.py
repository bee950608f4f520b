"""The kinematic adaptive SMC block, eqs (57)-(60) with (21).

The Lyapunov identity of Theorem 2 (eq (63)) is checked by finite differences
of the sliding variables along the kinematic error dynamics (54)-(56), written
here; the exact derivative outputs by finite differences along consistent rates.
Both replacements of sgn (Remark 1) are checked: the C1 saturation
z (3 - z^2)/2 (kin_saturation='smooth', the default) and the plain sat ('linear').
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from wmr_control.blocks.kinematic import KINEMATIC_PARAMS, kinematic_controller
from wmr_control.core.errors import SimulationError
from wmr_control.loop.scenarios import SCENARIOS
from wmr_control.loop.simulate import run_scenario

PHI = KINEMATIC_PARAMS.defaults()["kin_phi"]
OUT = {
    n: i
    for i, n in enumerate(
        ["q1", "q2", "q3", "v_d", "psidot_d", "v_d_dot", "psidot_d_dot", "s1", "s2", "K1", "K2"]
    )
}


SATURATIONS = ("smooth", "linear")


def _smooth_sat(z):
    """The C1 saturation, written here: z (3 - z^2)/2 for |z| < 1, sign(z) outside."""
    z = np.asarray(z, dtype=float)
    return np.where(np.abs(z) < 1, z * (3 - z**2) / 2, np.sign(z))


def _switch(saturation, z):
    """What replaces sgn(z) in (59)-(60)."""
    return _smooth_sat(z) if saturation == "smooth" else np.clip(z, -1.0, 1.0)


@pytest.fixture(scope="module")
def kin():
    return kinematic_controller()


@pytest.fixture(scope="module", params=SATURATIONS)
def kin_sat(request):
    """(saturation, block) for both replacements of sgn."""
    return request.param, kinematic_controller({"kin_saturation": request.param})


def _surfaces(q, vr):
    """Eq (57)."""
    return np.array([q[0], q[2] + math.atan(q[1] * vr)])


def _qdot(q, vr, psidot_r, v, psidot):
    """Eqs (54)-(56)."""
    q1, q2, q3 = q
    return np.array(
        [vr * math.cos(q3) - v + q2 * psidot, vr * math.sin(q3) - q1 * psidot, psidot_r - psidot]
    )


def _pose_inputs(rng, q, vr, vr_dot, psidot_r, v=0.0, psidot=0.0):
    """Block inputs with a random robot pose and the reference placed to give q."""
    x, y = rng.uniform(-2, 2, 2)
    psi = rng.uniform(-math.pi, math.pi)
    xr = x + math.cos(psi) * q[0] - math.sin(psi) * q[1]
    yr = y + math.sin(psi) * q[0] + math.cos(psi) * q[1]
    psir = psi + q[2]
    return [
        xr,
        yr,
        psir,
        vr,
        vr_dot,
        psidot_r,
        rng.uniform(-1, 1),
        rng.uniform(-1, 1),
        x,
        y,
        psi,
        v,
        psidot,
    ]


def _random_case(rng, s_low, s_high):
    """q, vr, vr_dot, psidot_r with s_low < |s_i| < s_high and a safe (60) denominator."""
    while True:
        vr, vr_dot, psidot_r = rng.uniform(0.1, 1.5), rng.uniform(-1, 1), rng.uniform(-1, 1)
        q2 = rng.uniform(-0.5, 0.5)
        s1, s2 = rng.choice([-1, 1], 2) * rng.uniform(s_low, s_high, 2)
        q = np.array([s1, q2, s2 - math.atan(q2 * vr)])
        if abs(q[2]) < 2.5 and 1 + vr * q[0] / (1 + (q2 * vr) ** 2) > 0.2:
            return q, vr, vr_dot, psidot_r


def _numeric_vdot(kin, u, gains, q, vr, vr_dot, psidot_r, h=1e-6):
    """u1, u2 from the block; s' by central differences along (54)-(56) driven by them."""
    y = kin.output(0.0, gains, u)
    u1, u2 = y[OUT["v_d"]], y[OUT["psidot_d"]]
    qd = _qdot(q, vr, psidot_r, u1, u2)
    sdot = (_surfaces(q + h * qd, vr + h * vr_dot) - _surfaces(q - h * qd, vr - h * vr_dot)) / (
        2 * h
    )
    s = _surfaces(q, vr)
    np.testing.assert_allclose([y[OUT["s1"]], y[OUT["s2"]]], s, atol=1e-12)
    np.testing.assert_allclose(y[:3], q, atol=1e-12)
    return s, sdot


def test_lyapunov_rate_63_outside_the_boundary_layer(kin_sat, rng):
    """|s_i| > phi (both saturations = sgn): s_i' = -K_i sgn(s_i), V' = -K1|s1| - K2|s2|."""
    _, kin = kin_sat
    for _ in range(40):
        q, vr, vr_dot, psidot_r = _random_case(rng, 1.5 * PHI, 1.0)
        gains = rng.uniform(0.8, 3.0, 2)
        u = _pose_inputs(rng, q, vr, vr_dot, psidot_r)
        s, sdot = _numeric_vdot(kin, u, gains, q, vr, vr_dot, psidot_r)
        np.testing.assert_allclose(sdot, -gains * np.sign(s), rtol=1e-6, atol=1e-7)
        vdot = s @ sdot
        assert vdot == pytest.approx(-gains @ np.abs(s), rel=1e-6)


def test_lyapunov_rate_inside_the_boundary_layer(kin_sat, rng):
    """|s_i| < phi: s_i' = -K_i sat_i with sat_i = s_i/phi ('linear', V' = -K1 s1^2/phi
    - K2 s2^2/phi) or sat_i = smooth_sat(s_i/phi) ('smooth', V' = -K1 s1 smooth_sat(s1/phi)
    - K2 s2 smooth_sat(s2/phi)); V' < 0 either way."""
    saturation, kin = kin_sat
    for _ in range(40):
        q, vr, vr_dot, psidot_r = _random_case(rng, 1e-3, 0.9 * PHI)
        gains = rng.uniform(0.8, 3.0, 2)
        u = _pose_inputs(rng, q, vr, vr_dot, psidot_r)
        s, sdot = _numeric_vdot(kin, u, gains, q, vr, vr_dot, psidot_r)
        z = s / PHI
        want = -gains * (z * (3 - z**2) / 2 if saturation == "smooth" else z)
        np.testing.assert_allclose(sdot, want, rtol=1e-6, atol=1e-8)
        assert s @ sdot == pytest.approx(s @ want, rel=1e-6)
        assert s @ sdot < 0


@pytest.mark.parametrize("saturation", SATURATIONS)
def test_lyapunov_rate_with_another_boundary_layer(rng, saturation):
    phi = 0.2
    kin = kinematic_controller({"kin_phi": phi, "kin_saturation": saturation})
    for _ in range(10):
        q, vr, vr_dot, psidot_r = _random_case(rng, 0.01, 0.19)
        gains = rng.uniform(0.8, 3.0, 2)
        s, sdot = _numeric_vdot(
            kin, _pose_inputs(rng, q, vr, vr_dot, psidot_r), gains, q, vr, vr_dot, psidot_r
        )
        np.testing.assert_allclose(
            sdot, -gains * _switch(saturation, s / phi), rtol=1e-6, atol=1e-8
        )


def test_smooth_saturation_is_the_default_and_validated(kin, rng):
    """kin_saturation defaults to 'smooth'; the two differ inside the layer only."""
    assert KINEMATIC_PARAMS.defaults()["kin_saturation"] == "smooth"
    smooth = kinematic_controller({"kin_saturation": "smooth"})
    linear = kinematic_controller({"kin_saturation": "linear"})
    for s_range, same in (((1e-3, 0.9 * PHI), False), ((1.5 * PHI, 1.0), True)):
        q, vr, vr_dot, psidot_r = _random_case(rng, *s_range)
        u = _pose_inputs(rng, q, vr, vr_dot, psidot_r, v=0.4, psidot=0.1)
        y = kin.output(0.0, [1.2, 1.7], u)
        np.testing.assert_array_equal(y, smooth.output(0.0, [1.2, 1.7], u))
        close = np.allclose(y[3:7], linear.output(0.0, [1.2, 1.7], u)[3:7], rtol=1e-12)
        assert close == same
    with pytest.raises(ValueError, match="kin_saturation"):
        kinematic_controller({"kin_saturation": "tanh"})


@pytest.mark.parametrize("saturation", SATURATIONS)
def test_feedforward_across_the_layer_edge(rng, saturation):
    """Across |s1| = phi, v_d is continuous for both saturations; v_d_dot (the exact
    derivative fed forward to the torque) is continuous with the C1 saturation and
    jumps by K1 s1'/phi with the plain sat (its slope jumps from 1/phi to 0)."""
    kin = kinematic_controller({"kin_saturation": saturation})
    gains = np.array([1.3, 1.1])
    checked = 0
    while checked < 10:
        q, vr, vr_dot, psidot_r = _random_case(rng, 0.1, 0.5)
        u0 = np.array(_pose_inputs(rng, q, vr, vr_dot, psidot_r, v=0.4, psidot=0.1))
        # s1' = q1' of (54) with the robot's velocities (inputs v, psidot)
        s1dot = vr * math.cos(q[2]) - u0[11] + q[1] * u0[12]
        if abs(s1dot) < 0.1:
            continue  # the sat jump K1 s1'/phi would be too small to tell apart
        checked += 1
        y = []
        for s1 in (PHI * (1 - 1e-9), PHI * (1 + 1e-9)):
            u = u0.copy()  # move the reference along the robot's heading: q1 = s1
            u[0] = u0[8] + math.cos(u0[10]) * s1 - math.sin(u0[10]) * q[1]
            u[1] = u0[9] + math.sin(u0[10]) * s1 + math.cos(u0[10]) * q[1]
            out = kin.output(0.0, gains, u)
            assert out[OUT["s1"]] == pytest.approx(s1, rel=1e-12)
            y.append(out)
        inside, outside = y
        assert inside[OUT["v_d"]] == pytest.approx(outside[OUT["v_d"]], abs=1e-6)
        jump = inside[OUT["v_d_dot"]] - outside[OUT["v_d_dot"]]
        if saturation == "smooth":
            assert jump == pytest.approx(0.0, abs=1e-6)
        else:
            assert jump == pytest.approx(gains[0] * s1dot / PHI, rel=1e-6)


def test_zero_error_gives_the_reference_velocities(kin, rng):
    """On the reference (q = 0): v_d = vr, psidot_d = psidot_r (eqs (59)-(60))."""
    for _ in range(10):
        vr, vr_dot, psidot_r = rng.uniform(0.1, 2), rng.uniform(-1, 1), rng.uniform(-1, 1)
        y = kin.output(0.0, [1.0, 1.0], _pose_inputs(rng, [0.0, 0.0, 0.0], vr, vr_dot, psidot_r))
        assert y[OUT["v_d"]] == pytest.approx(vr, abs=1e-12)
        assert y[OUT["psidot_d"]] == pytest.approx(psidot_r, abs=1e-12)


def _rates(u):
    """Rates of the 13 inputs consistent with a robot and a reference robot moving."""
    xr, yr, psir, vr, vr_dot, psidot_r, vr_ddot, psidot_r_dot, x, y, psi, v, psidot = u
    return np.array(
        [
            vr * math.cos(psir),
            vr * math.sin(psir),
            psidot_r,
            vr_dot,
            vr_ddot,
            psidot_r_dot,
            0.3,
            -0.2,  # third derivatives: v_d, psidot_d do not depend on vr_ddot, psidot_r_dot
            v * math.cos(psi),
            v * math.sin(psi),
            psidot,
            0.7,
            -0.4,
        ]
    )


@pytest.mark.parametrize("s_range", [(1e-3, 0.04), (0.1, 0.8)], ids=["inside", "outside"])
def test_exact_derivative_outputs(kin_sat, rng, s_range):
    """v_d_dot, psidot_d_dot equal d/dt of v_d, psidot_d along consistent rates of every
    input (reference robot and robot moving) and of the adaptive gains (block rates)."""
    _, kin = kin_sat
    h = 1e-6
    for _ in range(25):
        q, vr, vr_dot, psidot_r = _random_case(rng, *s_range)
        u = np.array(
            _pose_inputs(
                rng, q, vr, vr_dot, psidot_r, v=rng.uniform(-1, 1.5), psidot=rng.uniform(-1, 1)
            )
        )
        gains = rng.uniform(0.9, 3.0, 2)  # above the floor band of (21)
        du = _rates(u)
        dk = kin.dynamics(0.0, gains, u)
        up = kin.output(0.0, gains + h * dk, u + h * du)
        dn = kin.output(0.0, gains - h * dk, u - h * du)
        y = kin.output(0.0, gains, u)
        for sig, der in (("v_d", "v_d_dot"), ("psidot_d", "psidot_d_dot")):
            fd = (up[OUT[sig]] - dn[OUT[sig]]) / (2 * h)
            assert y[OUT[der]] == pytest.approx(fd, rel=1e-5, abs=1e-6), der


def test_derivative_none_zeroes_the_feedforward(rng):
    kin = kinematic_controller({"kin_derivative": "none"})
    q, vr, vr_dot, psidot_r = _random_case(rng, 0.1, 0.5)
    y = kin.output(0.0, [1.0, 1.0], _pose_inputs(rng, q, vr, vr_dot, psidot_r, 1.0, 0.5))
    assert y[OUT["v_d_dot"]] == 0.0 and y[OUT["psidot_d_dot"]] == 0.0
    with pytest.raises(ValueError, match="kin_derivative"):
        kinematic_controller({"kin_derivative": "numeric"})


def test_gain_rates_are_eq_21_of_the_surfaces(kin, rng):
    """K_i' = Xi |s_i| sgn(|s_i| - varsigma) off the regularisation, sigma at the floor."""
    p = KINEMATIC_PARAMS.defaults()
    xi, sigma, vs, width = p["kin_Xi"], p["kin_sigma"], p["kin_varsigma"], p["kin_width"]
    for _ in range(20):
        q, vr, vr_dot, psidot_r = _random_case(rng, 0.0, 0.6)
        u = _pose_inputs(rng, q, vr, vr_dot, psidot_r)
        s = np.abs(_surfaces(q, vr))
        rates = kin.dynamics(0.0, [2.0, 2.0], u)
        for si, ri in zip(s, rates, strict=True):
            if abs(si - vs) > width:
                assert ri == pytest.approx(xi * si * np.sign(si - vs), rel=1e-12)
        np.testing.assert_array_equal(kin.dynamics(0.0, [sigma, 0.5], u), [sigma, sigma])


# --------------------------------------------------------------------------- (60) denominator
def test_denominator_60_vanishing_raises_naming_time_and_signal(kin):
    """vr q1 = -(1 + (q2 vr)^2): the denominator of (60) is 0 -> SimulationError."""
    rng = np.random.default_rng(3)
    for vr, q2 in ((1.0, 0.0), (1.3, 0.4), (0.5, -0.8)):
        q1 = -(1 + (q2 * vr) ** 2) / vr
        for dq1 in (0.0, 1e-4 / vr, -1e-4 / vr):  # |D| = 1e-4 < kin_min_denominator
            u = _pose_inputs(rng, [q1 + dq1, q2, 0.1], vr, 0.0, 0.2)
            with pytest.raises(SimulationError, match=r"t = 3\.25 s.*'psidot_d'") as err:
                kin.output(3.25, [1.0, 1.0], u)
            assert err.value.time == 3.25 and err.value.signal == "psidot_d"
            assert "(60)" in str(err.value)
            with pytest.raises(SimulationError, match="psidot_d"):
                kin.dynamics(3.25, [1.0, 1.0], u)
        # a little further away it is accepted (D = 0.01)
        u = _pose_inputs(rng, [q1 + 0.01 / vr * (1 + (q2 * vr) ** 2), q2, 0.1], vr, 0.0, 0.2)
        assert all(map(math.isfinite, kin.output(3.25, [1.0, 1.0], u)))
    # the threshold is the parameter kin_min_denominator
    strict = kinematic_controller({"kin_min_denominator": 0.05})
    u = _pose_inputs(rng, [-1.0 + 0.03, 0.0, 0.1], 1.0, 0.0, 0.2)  # D = 0.03
    with pytest.raises(SimulationError, match=r"= 0.03 \(\|\.\| < kin_min_denominator\)"):
        strict.output(1.0, [1.0, 1.0], u)


def _ahead_of_sim1(gap):
    """The robot (1 - gap)/vr(0) ahead of the sim1 reference on its heading: D(0) = gap."""
    vr0 = math.hypot(0.6, 1.2)
    psi0 = math.atan2(1.2, 0.6)
    dist = (1 - gap) / vr0
    start = (math.cos(psi0) * dist, math.sin(psi0) * dist, psi0, 1.0, 0.0)
    return replace(SCENARIOS["sim1"], name="ahead", plant_state=start)


def test_denominator_60_in_a_simulation():
    with pytest.raises(SimulationError, match=r"t = 0 s.*'psidot_d'") as err:
        run_scenario(_ahead_of_sim1(1e-4), "oasmc", t_final=0.5)
    assert err.value.time == 0.0


def test_denominator_60_exactly_zero_raises_simulation_error(kin):
    # x = y = psi = 0, reference 1 m behind with vr = 1: q1 = -1, q2 = 0, D = 0 exactly
    u = [-1.0, 0.0, 0.0, 1.0, 0.0, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]
    with pytest.raises(SimulationError, match=r"\(60\).*t = 2 s.*'psidot_d'") as err:
        kin.output(2.0, [1.0, 1.0], u)
    assert err.value.time == 2.0 and err.value.signal == "psidot_d"


def test_denominator_60_exactly_zero_in_a_simulation():
    with pytest.raises(SimulationError, match=r"\(60\).*t = 0 s.*'psidot_d'") as err:
        run_scenario(_ahead_of_sim1(0.0), "oasmc", t_final=0.5)
    assert err.value.time == 0.0 and err.value.signal == "psidot_d"


def test_kinematic_block_signals_and_params(kin):
    assert kin.state_labels == ["K1", "K2"]
    assert kin.output_labels == list(OUT)
    assert kin.input_labels[:8] == [
        "xr",
        "yr",
        "psir",
        "vr",
        "vr_dot",
        "psidot_r",
        "vr_ddot",
        "psidot_r_dot",
    ]
    # the gain outputs are the states
    u = [0.1, 0.2, 0.3, 1.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]
    y = kin.output(0.0, [1.7, 2.3], u)
    assert y[OUT["K1"]] == 1.7 and y[OUT["K2"]] == 2.3
    with pytest.raises(ValueError, match="kin_foo"):
        kinematic_controller({"kin_foo": 1.0})
    with pytest.raises(ValueError, match="kin_phi"):
        kinematic_controller({"kin_phi": -0.1})
