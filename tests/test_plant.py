"""Physics and parameter handling of the generated plant block ``wmr_plant``.

Every expected value is written here from first principles (kinetic energy,
power of the wheel torques, the paper's (64)–(68)), never taken from the code.
"""

from __future__ import annotations

import math
from dataclasses import fields

import control as ct
import numpy as np
import pytest

from symbolic.wmr_model import WMRVariant
from wmr_control.blocks.plant import wmr_plant

ALL = WMRVariant(**{f.name: True for f in fields(WMRVariant)})

#: Table 2 of the paper.
TABLE_2 = dict(l=0.065, d=0.145, r=0.08, M=6.64, I=0.06363, I_w=0.0008)

#: A variant robot with every option on, away from the defaults (p_y, c_y != 0:
#: the mass matrix is not diagonal).
VARIANT_PARAMS = dict(
    l=0.05, d=0.2, M=5.0, I=0.1, I_w=0.002, I_wd=0.001, r_R=0.09, r_L=0.085,
    m_p=1.5, p_x=0.12, p_y=-0.07, m_c=0.4, c_x=-0.2, c_y=0.03,
)  # fmt: skip

#: No friction and no mass change within any horizon used here.
CONSERVATIVE = dict(friction_mode="none", uncertainty_time=1e3, friction_time=1e3)

TIGHT = dict(solve_ivp_method="DOP853", solve_ivp_kwargs=dict(rtol=1e-11, atol=1e-12))

CASES = {
    "paper": (WMRVariant(), TABLE_2),
    "all_options": (ALL, VARIANT_PARAMS),
}


def wheel_rates(v, w, p):
    r_r = p.get("r_R", p.get("r"))
    r_l = p.get("r_L", p.get("r"))
    return (v + p["d"] * w) / r_r, (v - p["d"] * w) / r_l  # eq (33)


def kinetic_energy(v, w, p):
    """T of the platform (mass M at G, yaw inertia I), the wheels' spin (I_w) and
    yaw (I_wd about a diameter, each), and the point masses of the payload and caster."""
    th_r, th_l = wheel_rates(v, w, p)
    T = 0.5 * p["M"] * (v**2 + p["l"] ** 2 * w**2) + 0.5 * p["I"] * w**2
    T += 0.5 * p["I_w"] * (th_r**2 + th_l**2)
    T += p.get("I_wd", 0.0) * w**2
    for m, x, y in (("m_p", "p_x", "p_y"), ("m_c", "c_x", "c_y")):
        if m in p:  # velocity of a point (x, y) of the platform: (v - w y, w x)
            T += 0.5 * p[m] * ((v - w * p[y]) ** 2 + (w * p[x]) ** 2)
    return T


def power(v, w, tau_r, tau_l, p):
    th_r, th_l = wheel_rates(v, w, p)
    return tau_r * th_r + tau_l * th_l  # eq (38)


def energy_rate(v, w, v_dot, w_dot, p, h=1e-4):
    """dT/dt = dT/dv v' + dT/dw w' (central differences: exact for a quadratic T)."""
    dT_dv = (kinetic_energy(v + h, w, p) - kinetic_energy(v - h, w, p)) / (2 * h)
    dT_dw = (kinetic_energy(v, w + h, p) - kinetic_energy(v, w - h, p)) / (2 * h)
    return dT_dv * v_dot + dT_dw * w_dot


# -- the block -------------------------------------------------------------------------------
def test_signals_and_defaults():
    plant = wmr_plant()
    assert plant.state_labels == ["x", "y", "psi", "v", "psidot"]
    assert plant.input_labels == ["tau_R", "tau_L"]
    assert plant.output_labels == plant.state_labels
    for key, value in TABLE_2.items():
        assert plant.params[f"plant_{key}"] == value
    # No events by default: the plant is just the robot (the scenarios add them)
    assert plant.params["plant_uncertainty_time"] == math.inf
    assert plant.params["plant_friction_time"] == math.inf
    # ... with the paper's magnitudes once a time is set (Section 3.3)
    assert plant.params["plant_uncertainty_scale"] == 1.25
    assert plant.params["plant_friction_FC"] == 1.5
    assert plant.params["plant_friction_B"] == 0.8


def test_default_plant_has_no_events():
    """Same rates at t = 0 and at any later time: no mass change, no friction."""
    plant = wmr_plant()
    x, u = [0.1, -0.2, 0.4, 0.7, 0.3], [0.5, -0.2]
    at_0 = plant.dynamics(0.0, x, u)
    for t in (5.0, 8.0, 1e6):
        np.testing.assert_array_equal(plant.dynamics(t, x, u), at_0)
    # a velocity loop around the plant alone keeps moving after 8 s
    resp = ct.input_output_response(plant, np.linspace(0, 12, 121), 0, [0, 0, 0, 1.0, 0])
    assert resp.states[3][-1] == pytest.approx(1.0, rel=1e-9)


def test_scenarios_switch_the_papers_events_on():
    from wmr_control.loop.scenarios import SCENARIOS

    plant = wmr_plant()
    x, u = [0, 0, 0, 0.5, 0], [0.0, 0.0]
    for sc in SCENARIOS.values():
        p = sc.params
        assert p["plant_uncertainty_time"] == 5.0 and p["plant_uncertainty_scale"] == 1.25
        assert p["plant_friction_time"] == 8.0
        assert (p["plant_friction_FC"], p["plant_friction_B"]) == (1.5, 0.8)
        assert plant.dynamics(7.9, x, u, params=p)[3] == 0.0
        m1 = TABLE_2["M"] * 1.25 + 2 * TABLE_2["I_w"] * 1.25 / TABLE_2["r"] ** 2
        expected = -2 * d1(0.5, 1.5, 0.8) / TABLE_2["r"] / m1
        assert plant.dynamics(8.0, x, u, params=p)[3] == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("value", [-1.0, math.nan, "soon"])
@pytest.mark.parametrize("key", ["uncertainty_time", "friction_time"])
def test_bad_event_time_refused(key, value):
    with pytest.raises(ValueError, match=rf"plant_{key} = .* is invalid"):
        wmr_plant({key: value})


def test_bare_and_prefixed_overrides_agree():
    assert wmr_plant({"M": 3.0}).params["plant_M"] == 3.0
    assert wmr_plant({"plant_M": 3.0}).params["plant_M"] == 3.0


def test_variant_has_its_own_parameters():
    plant = wmr_plant(variant=ALL)
    for name in ("I_wd", "m_p", "p_x", "p_y", "m_c", "c_x", "c_y", "r_R", "r_L"):
        assert f"plant_{name}" in plant.params
    assert "plant_r" not in plant.params


def test_matches_paper_eqs_64_to_67(rng):
    """Before any scenario event the plant is x1' = f1 + b1 U1, x2' = f2 + b2 U2."""
    plant = wmr_plant(TABLE_2)
    M, I, Iw, r, d, l = (TABLE_2[k] for k in ("M", "I", "I_w", "r", "d", "l"))  # noqa: E741
    m1 = M + 2 * Iw / r**2
    m2 = M * l**2 + I + 2 * Iw * d**2 / r**2
    for _ in range(20):
        x = rng.uniform(-2, 2, 5)
        u = rng.uniform(-15, 15, 2)
        rates = plant.dynamics(1.0, x, u)
        v, w = x[3], x[4]
        U1, U2 = u[0] + u[1], u[0] - u[1]
        expected = [
            v * math.cos(x[2]),
            v * math.sin(x[2]),
            w,
            M * l * w**2 / m1 + U1 / (r * m1),
            -M * l * v * w / m2 + d * U2 / (r * m2),
        ]
        np.testing.assert_allclose(rates, expected, rtol=1e-12, atol=1e-12)


def test_acceleration_outputs():
    plant = wmr_plant(accelerations=True)
    assert plant.output_labels[-2:] == ["v_dot", "psidot_dot"]
    x, u = np.array([0.1, -0.2, 0.3, 0.8, -0.5]), np.array([1.0, -2.0])
    y = plant.output(0.0, x, u)
    rates = plant.dynamics(0.0, x, u)
    np.testing.assert_allclose(y, [*x, rates[3], rates[4]], rtol=1e-14)


# -- conservation and power -------------------------------------------------------------------
@pytest.mark.parametrize("case", list(CASES))
def test_energy_is_conserved_without_torque(case):
    variant, p = CASES[case]
    plant = wmr_plant({**p, **CONSERVATIVE}, variant=variant)
    T = np.linspace(0, 10, 401)
    x0 = [0.2, -0.1, 0.4, 0.8, 1.5]
    res = ct.input_output_response(plant, T, np.zeros((2, T.size)), x0, **TIGHT)
    assert res.success
    _, _, _, v, w = res.states
    energy = kinetic_energy(v, w, p)
    drift = np.max(np.abs(energy - energy[0])) / energy[0]
    assert drift < 1e-8
    # not a trivial motion: energy moves between translation and yaw
    assert abs(v[-1] - v[0]) > 0.01 and abs(w[-1] - w[0]) > 0.1


@pytest.mark.parametrize("case", list(CASES))
def test_energy_rate_is_the_torques_power(case, rng):
    """dT/dt from the plant's accelerations equals tau_R theta_R' + tau_L theta_L'."""
    variant, p = CASES[case]
    plant = wmr_plant({**p, **CONSERVATIVE}, variant=variant)
    for _ in range(20):
        x = rng.uniform(-2, 2, 5)
        u = rng.uniform(-15, 15, 2)
        rates = plant.dynamics(0.0, x, u)
        got = energy_rate(x[3], x[4], rates[3], rates[4], p)
        assert got == pytest.approx(power(x[3], x[4], *u, p), rel=1e-7, abs=1e-9)


@pytest.mark.parametrize("case", list(CASES))
def test_energy_balance_along_a_trajectory(case):
    """Sinusoidal torques: dT/dt = power at the samples of a simulated trajectory;
    constant torques: T(t) - T(0) equals the work done."""
    variant, p = CASES[case]
    plant = wmr_plant({**p, **CONSERVATIVE}, variant=variant)
    T = np.linspace(0, 4, 201)
    U = np.vstack([0.8 * np.sin(2.0 * T), 0.5 * np.cos(3.0 * T) - 0.2])
    res = ct.input_output_response(plant, T, U, [0, 0, 0, 0.3, -0.4], **TIGHT)
    for k in range(0, T.size, 10):
        x, u = res.states[:, k], U[:, k]
        rates = plant.dynamics(T[k], x, u)
        got = energy_rate(x[3], x[4], rates[3], rates[4], p)
        assert got == pytest.approx(power(x[3], x[4], *u, p), rel=1e-7, abs=1e-9)

    T = np.linspace(0, 2, 2001)
    tau = (0.6, -0.3)
    res = ct.input_output_response(
        plant, T, np.outer(tau, np.ones(T.size)), [0, 0, 0, 0.2, 0.1], **TIGHT
    )
    _, _, _, v, w = res.states
    from scipy.integrate import simpson

    work = simpson(power(v, w, *tau, p), x=T)
    gained = kinetic_energy(v[-1], w[-1], p) - kinetic_energy(v[0], w[0], p)
    assert gained == pytest.approx(work, rel=1e-8)
    assert abs(gained) > 0.05


@pytest.mark.parametrize("case", list(CASES))
def test_no_sideways_motion(case):
    variant, p = CASES[case]
    plant = wmr_plant({**p, **CONSERVATIVE}, variant=variant)
    T = np.linspace(0, 5, 251)
    U = np.vstack([np.sin(T), 0.7 * np.cos(1.3 * T)])
    res = ct.input_output_response(plant, T, U, [0.5, -0.3, 1.0, 0.4, 0.9], **TIGHT)
    assert np.ptp(res.states[2]) > 0.5  # it turns
    for k in range(T.size):
        x = res.states[:, k]
        xd, yd, psid, *_ = plant.dynamics(T[k], x, U[:, k])
        psi, v = x[2], x[3]
        assert abs(yd * math.cos(psi) - xd * math.sin(psi)) < 1e-12
        assert xd * math.cos(psi) + yd * math.sin(psi) == pytest.approx(v, abs=1e-12)
        assert psid == x[4]


def test_equal_torques_from_rest_drive_straight():
    psi0 = 0.7
    plant = wmr_plant({**TABLE_2, **CONSERVATIVE})
    T = np.linspace(0, 3, 61)
    res = ct.input_output_response(plant, T, np.ones((2, T.size)), [1.0, 2.0, psi0, 0, 0], **TIGHT)
    x, y, psi, v, w = res.states
    np.testing.assert_allclose(psi, psi0, atol=1e-12)
    np.testing.assert_allclose(w, 0, atol=1e-12)
    np.testing.assert_allclose(y - 2.0, math.tan(psi0) * (x - 1.0), atol=1e-10)
    # v' = (tau_R + tau_L) / r / (M + 2 I_w / r^2), eq (43)
    M, Iw, r = TABLE_2["M"], TABLE_2["I_w"], TABLE_2["r"]
    np.testing.assert_allclose(v, 2.0 / r / (M + 2 * Iw / r**2) * T, rtol=1e-9)


# -- friction (68) ----------------------------------------------------------------------------
def d1(v, FC=1.5, B=0.8, v_eps=1e-3):
    """Eq (68) with sgn regularised as sat(v / v_eps) (the documented boundary layer)."""
    return FC * max(-1.0, min(1.0, v / v_eps)) + B * v


@pytest.mark.parametrize("v", [0.7, -0.4, 2.0, 4e-4])
@pytest.mark.parametrize("mode", ["force", "wheel_torque"])
def test_friction_deceleration(mode, v):
    params = {**TABLE_2, "friction_mode": mode, "friction_time": 2.0, "uncertainty_time": 1e3}
    plant = wmr_plant(params)
    M, Iw, r = TABLE_2["M"], TABLE_2["I_w"], TABLE_2["r"]
    m1 = M + 2 * Iw / r**2
    x = [0, 0, 0.3, v, 0.0]
    before = plant.dynamics(1.99, x, [0, 0])
    assert before[3] == 0.0 and before[4] == 0.0
    after = plant.dynamics(2.0, x, [0, 0])
    expected = -d1(v) / m1 if mode == "force" else -2 * d1(v) / r / m1
    assert after[3] == pytest.approx(expected, rel=1e-12)
    assert after[4] == pytest.approx(0.0, abs=1e-14)  # symmetric: no yaw


def test_friction_mode_none_and_coefficients():
    base = {**TABLE_2, "friction_time": 0.0, "uncertainty_time": 1e3}
    x = [0, 0, 0, 0.5, 0]
    assert wmr_plant({**base, "friction_mode": "none"}).dynamics(1.0, x, [0, 0])[3] == 0.0
    plant = wmr_plant({**base, "friction_FC": 0.3, "friction_B": 2.0, "friction_mode": "force"})
    m1 = TABLE_2["M"] + 2 * TABLE_2["I_w"] / TABLE_2["r"] ** 2
    assert plant.dynamics(1.0, x, [0, 0])[3] == pytest.approx(-d1(0.5, 0.3, 2.0) / m1, rel=1e-12)


def test_default_friction_is_a_torque_on_each_wheel():
    """The documented default (docs/design.md section 6): d1 in N m on each wheel."""
    base = {**TABLE_2, "friction_time": 0.0, "uncertainty_time": 1e3}
    x = [0, 0, 0, 0.5, 0]
    m1 = TABLE_2["M"] + 2 * TABLE_2["I_w"] / TABLE_2["r"] ** 2
    expected = -2 * d1(0.5, 1.5, 0.8) / TABLE_2["r"] / m1
    assert wmr_plant(base).dynamics(1.0, x, [0, 0])[3] == pytest.approx(expected, rel=1e-12)


# -- the mass-property uncertainty of Section 3.3 -------------------------------------------------
@pytest.mark.parametrize("scale", [1.25, 0.75])
def test_uncertainty_scales_mass_properties(scale, rng):
    params = {
        **TABLE_2,
        "uncertainty_time": 3.0,
        "uncertainty_scale": scale,
        "friction_mode": "none",
    }
    plant = wmr_plant(params)

    def paper(p, x, u):  # eqs (64)-(67)
        m1 = p["M"] + 2 * p["I_w"] / p["r"] ** 2
        m2 = p["M"] * p["l"] ** 2 + p["I"] + 2 * p["I_w"] * p["d"] ** 2 / p["r"] ** 2
        v, w = x[3], x[4]
        return (
            (p["M"] * p["l"] * w**2 + (u[0] + u[1]) / p["r"]) / m1,
            (-p["M"] * p["l"] * v * w + p["d"] * (u[0] - u[1]) / p["r"]) / m2,
        )

    scaled = {**TABLE_2, **{k: scale * TABLE_2[k] for k in ("M", "I", "I_w")}}
    for _ in range(5):
        x = rng.uniform(-1, 1, 5)
        u = rng.uniform(-10, 10, 2)
        np.testing.assert_allclose(plant.dynamics(2.9, x, u)[3:], paper(TABLE_2, x, u), rtol=1e-12)
        np.testing.assert_allclose(plant.dynamics(3.0, x, u)[3:], paper(scaled, x, u), rtol=1e-12)
    # under a torque the scaled robot accelerates 1/scale as fast
    x = [0, 0, 0, 0, 0]
    a0 = plant.dynamics(0.0, x, [2.0, 2.0])[3]
    a1 = plant.dynamics(4.0, x, [2.0, 2.0])[3]
    assert a1 == pytest.approx(a0 / scale, rel=1e-12)


def test_uncertainty_scales_variant_wheel_diametral_inertia():
    """I_wd is a mass property too: at psi' = 0 and tau_R = -tau_L the yaw
    acceleration is d (tau_R - tau_L) / r over the scaled yaw inertia."""
    variant = WMRVariant(wheel_diametral_inertia=True)
    p = {**TABLE_2, "I_wd": 0.01}
    plant = wmr_plant({**p, "uncertainty_time": 1.0, "friction_mode": "none"}, variant=variant)
    u = [1.0, -1.0]
    for t, s in ((0.0, 1.0), (1.0, 1.25)):
        J = s * (
            p["M"] * p["l"] ** 2 + p["I"] + 2 * p["I_w"] * p["d"] ** 2 / p["r"] ** 2 + 2 * p["I_wd"]
        )
        w_dot = plant.dynamics(t, [0, 0, 0, 0, 0], u)[4]
        assert w_dot == pytest.approx(p["d"] * 2.0 / p["r"] / J, rel=1e-12)


# -- bad input ------------------------------------------------------------------------------------
POSITIVE = ["M", "I", "I_w", "r", "d"]


@pytest.mark.parametrize("value", [-1.0, 0.0])
@pytest.mark.parametrize("name", POSITIVE)
def test_non_positive_parameter_refused_at_construction(name, value):
    with pytest.raises(ValueError) as err:
        wmr_plant(params={name: value})
    assert f"plant_{name}" in str(err.value) and "> 0" in str(err.value)


@pytest.mark.parametrize("value", [-1.0, 0.0])
@pytest.mark.parametrize("name", POSITIVE)
def test_non_positive_parameter_refused_at_simulation(name, value):
    plant = wmr_plant()
    with pytest.raises(ValueError) as err:
        plant.dynamics(0.0, [0, 0, 0, 1, 0], [0, 0], params={f"plant_{name}": value})
    assert f"plant_{name}" in str(err.value) and "> 0" in str(err.value)


def test_bad_parameter_refused_by_input_output_response():
    plant = wmr_plant()
    T = np.linspace(0, 1, 11)
    with pytest.raises(ValueError, match=r"plant_M.*> 0"):
        ct.input_output_response(
            plant, T, np.zeros((2, 11)), np.zeros(5), params={"plant_M": -6.64}
        )


@pytest.mark.parametrize("name", ["r_R", "r_L"])
def test_variant_radii_must_be_positive(name):
    with pytest.raises(ValueError, match=rf"plant_{name}.*> 0"):
        wmr_plant(params={name: 0.0}, variant=ALL)


@pytest.mark.parametrize("name", ["m_p", "m_c", "I_wd"])
def test_variant_masses_must_be_nonnegative(name):
    with pytest.raises(ValueError, match=rf"plant_{name}.*>= 0"):
        wmr_plant(params={name: -0.1}, variant=ALL)
    assert wmr_plant(params={name: 0.0}, variant=ALL).params[f"plant_{name}"] == 0.0


@pytest.mark.parametrize("value", [math.nan, math.inf])
@pytest.mark.parametrize("name", ["M", "d", "friction_B"])
def test_non_finite_parameter_refused(name, value):
    with pytest.raises(ValueError, match=rf"plant_{name}.*finite"):
        wmr_plant(params={name: value})
    with pytest.raises(ValueError, match=rf"plant_{name}.*finite"):
        wmr_plant().dynamics(0.0, np.zeros(5), [0, 0], params={f"plant_{name}": value})


@pytest.mark.parametrize("x", [np.zeros(4), np.zeros(6), np.zeros(0)], ids=["4", "6", "0"])
def test_wrong_state_shape(x):
    with pytest.raises(ValueError) as err:
        wmr_plant().dynamics(0.0, x, [0, 0])
    assert "x" in str(err.value) and "5 entries" in str(err.value)
    assert f"{np.shape(x)}" in str(err.value)


def test_wrong_input_shape():
    with pytest.raises(ValueError, match=r"u: .*2 entries"):
        wmr_plant().dynamics(0.0, np.zeros(5), [0, 0, 0])


def test_bad_friction_mode_names_the_choices():
    for call in (
        lambda: wmr_plant({"friction_mode": "viscous"}),
        lambda: wmr_plant().dynamics(0.0, np.zeros(5), [0, 0], params={"plant_friction_mode": "x"}),
    ):
        with pytest.raises(ValueError) as err:
            call()
        message = str(err.value)
        assert "plant_friction_mode" in message
        assert all(choice in message for choice in ("force", "wheel_torque", "none"))


@pytest.mark.parametrize("key", ["mass", "plant_mass", "r_R"])
def test_unknown_parameter_refused(key):
    with pytest.raises(ValueError, match="unknown parameter"):
        wmr_plant({key: 1.0})  # r_R exists only for the unequal-radii variant


def test_variant_must_be_a_wmrvariant():
    with pytest.raises(TypeError):
        wmr_plant(variant="payload")


# -- known bugs in wmr_control/blocks/plant.py (reported; strict: they flip to failures once fixed)
def test_bare_name_at_simulation_time_is_not_ignored():
    with pytest.raises(ValueError, match="plant_M"):
        wmr_plant().dynamics(0.0, np.zeros(5), [0, 0], params={"M": -1.0})


def test_misspelt_prefixed_key_at_simulation_time_is_refused():
    with pytest.raises(ValueError, match="plant_foo"):
        wmr_plant().dynamics(0.0, np.zeros(5), [0, 0], params={"plant_foo": 3.0})


def test_nan_state_is_refused():
    with pytest.raises(ValueError, match="'v'"):
        wmr_plant().dynamics(0.0, [0, 0, 0, np.nan, 0], [1.0, 1.0])


def test_plant_declaration_cached_per_variant():
    from wmr_control.blocks.plant import plant_spec

    assert plant_spec() is plant_spec(WMRVariant())
    assert plant_spec().default is plant_spec(WMRVariant()).declaration({})
