"""Robot descriptions: the shipped ones give today's equations exactly, a
general one gives the textbook planar equations, and the general route
(explicit_dynamics) works for a mechanism that is not a differential drive."""

from __future__ import annotations

from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest
import sympy as sm
import sympy.physics.mechanics as me
from conftest import is_zero_matrix, rename_symbols

from symbolic.gibbs_appell import GibbsAppellMethod
from symbolic.robot import (
    Body,
    Box,
    Loads,
    Robot,
    Symbolic,
    Wheel,
    default_symbols,
    paper_robot,
)
from symbolic.wmr_model import (
    WMRVariant,
    _solve,
    explicit_dynamics,
    velocity_dynamics,
    wmr_model,
)

t = me.dynamicsymbols._t
FIXTURES = Path(__file__).parent / "fixtures" / "urdf"
VARIANTS = {
    "paper": WMRVariant(),
    "payload": WMRVariant(payload=True),
    "caster": WMRVariant(caster=True),
    "wheel_diametral_inertia": WMRVariant(wheel_diametral_inertia=True),
    "unequal_wheel_radii": WMRVariant(unequal_wheel_radii=True),
    "all": WMRVariant(**{f.name: True for f in fields(WMRVariant)}),
}


# -- the derivation of wmr_model before descriptions existed, kept verbatim ----------------
def legacy_model(variant: WMRVariant):
    """``(mass_matrix, forcing, parameters)`` as ``wmr_model`` derived them before."""
    x, y, psi, th_r, th_l = me.dynamicsymbols("x y psi theta_R theta_L")
    v, w = me.dynamicsymbols("v_O omega")
    l, d, M, I, Iw = sm.symbols("l d M I I_w", positive=True)
    params = {"l": l, "d": d, "M": M, "I": I, "I_w": Iw}
    if variant.unequal_wheel_radii:
        r_r, r_l = sm.symbols("r_R r_L", positive=True)
        params.update(r_R=r_r, r_L=r_l)
    else:
        r_r = r_l = sm.Symbol("r", positive=True)
        params["r"] = r_r
    tau_r, tau_l, f_f, tau_f = sm.symbols("tau_R tau_L F_f tau_f", real=True)
    N = me.ReferenceFrame("N")
    B = N.orientnew("B", "Axis", [psi, N.z])
    B.set_ang_vel(N, w * B.z)
    origin = me.Point("N_o")
    origin.set_vel(N, 0)
    O = origin.locatenew("O", x * N.x + y * N.y)  # noqa: E741
    O.set_vel(N, v * B.x)
    G = O.locatenew("G", l * B.x)
    G.v2pt_theory(O, N, B)
    kd_eqs = [
        x.diff(t) - v * sm.cos(psi),
        y.diff(t) - v * sm.sin(psi),
        psi.diff(t) - w,
        th_r.diff(t) - (v + d * w) / r_r,
        th_l.diff(t) - (v - d * w) / r_l,
    ]
    bodies: list = [me.RigidBody("platform", G, B, M, (me.inertia(B, 0, 0, I), G))]
    i_wd = sm.S.Zero
    if variant.wheel_diametral_inertia:
        i_wd = sm.Symbol("I_wd", nonnegative=True)
        params["I_wd"] = i_wd
    wheel_frames = []
    for side, angle, offset in (("R", th_r, -d), ("L", th_l, d)):
        frame = B.orientnew(f"W{side}", "Axis", [angle, B.y])
        frame.set_ang_vel(B, angle.diff(t) * B.y)
        centre = O.locatenew(f"C{side}", offset * B.y)
        centre.v2pt_theory(O, N, B)
        inertia = me.inertia(frame, i_wd, Iw, i_wd)
        bodies.append(me.RigidBody(f"wheel_{side}", centre, frame, 0, (inertia, centre)))
        wheel_frames.append(frame)
    for flag, mass_name, px_name, py_name, label in (
        (variant.payload, "m_p", "p_x", "p_y", "payload"),
        (variant.caster, "m_c", "c_x", "c_y", "caster"),
    ):
        if not flag:
            continue
        mass = sm.Symbol(mass_name, nonnegative=True)
        px, py = sm.symbols(f"{px_name} {py_name}", real=True)
        params.update({mass_name: mass, px_name: px, py_name: py})
        point = O.locatenew(label, px * B.x + py * B.y)
        point.v2pt_theory(O, N, B)
        bodies.append(me.Particle(label, point, mass))
    w_r, w_l = wheel_frames
    loads = [
        (w_r, (tau_r - tau_f) * B.y),
        (B, -(tau_r - tau_f) * B.y),
        (w_l, (tau_l - tau_f) * B.y),
        (B, -(tau_l - tau_f) * B.y),
        (O, -f_f * B.x),
    ]
    km = me.KanesMethod(N, [x, y, psi, th_r, th_l], [v, w], kd_eqs=kd_eqs)
    km.kanes_equations(bodies, loads)
    return sm.Matrix(km.mass_matrix), sm.Matrix(km.forcing), params


@pytest.mark.parametrize("name", list(VARIANTS))
def test_shipped_descriptions_give_todays_equations_exactly(name):
    variant = VARIANTS[name]
    mass, forcing, params = legacy_model(variant)
    for model in (wmr_model(variant), wmr_model(Robot.from_variant(variant))):
        # the same symbols, same names, same assumptions, same order
        assert model.parameters == params
        assert is_zero_matrix(model.mass_matrix - mass)
        assert is_zero_matrix(model.forcing - forcing)
        old = _solve(sm.simplify(mass), sm.simplify(forcing))
        assert all(sm.simplify(e) == 0 for e in model.accelerations - old)
        assert model.mass_properties == tuple(
            n for n in ("M", "I", "I_w", "I_wd") if n in model.parameters
        )
        assert set(model.parameter_defaults) == set(params)
        assert set(model.parameter_info) == set(params)


def test_shipped_numbers_are_table_2_and_the_plant_defaults():
    model = wmr_model(WMRVariant(**{f.name: True for f in fields(WMRVariant)}))
    assert model.parameter_defaults == {
        "l": 0.065,
        "d": 0.145,
        "M": 6.64,
        "I": 0.06363,
        "I_w": 0.0008,
        "r_R": 0.08,
        "r_L": 0.079,
        "I_wd": 0.0004,
        "m_p": 1.0,
        "p_x": 0.10,
        "p_y": 0.05,
        "m_c": 0.3,
        "c_x": -0.15,
        "c_y": 0.0,
    }
    assert wmr_model().parameter_defaults["r"] == 0.08
    assert model.parameter_info["M"][0] == "kg"
    assert model.parameter_info["I"][0] == "kg m^2"
    robot = paper_robot()
    assert robot.total_mass() == 6.64
    assert robot.right_wheel.spin == 0.0008 and robot.right_wheel.mass == 0.0


def test_descriptions_are_hashable_cache_keys():
    a, b = paper_robot(), paper_robot()
    assert a == b and hash(a) == hash(b) and a is not b
    assert {a: 1}[b] == 1
    assert wmr_model(a) is wmr_model(b)
    assert wmr_model() is wmr_model(WMRVariant()) is wmr_model(variant=WMRVariant())
    # the variant's model and the description's share one derivation
    assert wmr_model().method is wmr_model(paper_robot()).method
    assert wmr_model().variant == WMRVariant() and wmr_model(paper_robot()).variant is None
    assert wmr_model(paper_robot()).description == paper_robot()
    heavier = replace(a, platform=replace(a.platform, mass=7.0))
    assert heavier != a and wmr_model(heavier).parameter_defaults["M"] == 7.0
    with pytest.raises(TypeError, match="WMRVariant or a Robot"):
        wmr_model("paper")
    with pytest.raises(TypeError, match="once"):
        wmr_model(paper_robot(), variant=WMRVariant())
    assert all(
        isinstance(getattr(a, f.name), (tuple, str, float, Body, Wheel, Loads))
        for f in fields(Robot)
    )


def test_velocity_dynamics_for_a_description():
    robot = _general_robot()
    model = wmr_model(robot)
    f, h, x = velocity_dynamics(model)
    assert velocity_dynamics(wmr_model(_general_robot()))[0] is f  # cached per description
    # x' = f + h U with U1 = tau_R + tau_L, U2 = tau_R - tau_L is the model's accelerations
    vals = {model.parameters[k]: v for k, v in model.parameter_defaults.items()}
    st = model.state_symbols()
    point = {st[3]: 0.4, st[4]: -0.7}
    tau_r, tau_l = 1.3, -0.2
    u = sm.Matrix([tau_r + tau_l, tau_r - tau_l])
    got = (f + h * u).xreplace({**vals, **point})
    acc = model.to_plain(model.accelerations).xreplace(
        {
            **vals,
            **point,
            model.inputs["tau_R"]: tau_r,
            model.inputs["tau_L"]: tau_l,
            model.inputs["F_f"]: 0,
            model.inputs["tau_f"]: 0,
        }
    )
    assert np.allclose([float(e) for e in got], [float(e) for e in acc], rtol=1e-12)
    with pytest.raises(TypeError):
        velocity_dynamics(robot)


# -- a general robot against the planar equations written by hand -------------------------
def _general_robot(**loads) -> Robot:
    wheel_r = Wheel("R", (0.0, -0.2, 0.1), 0.1, mass=1.0, inertia=(0.003, 0.005, 0.003, 0, 0, 0))
    wheel_l = Wheel("L", (0.0, 0.2, 0.09), 0.09, mass=0.8, inertia=(0.002, 0.004, 0.002, 0, 0, 0))
    return Robot(
        name="general",
        platform=Body("chassis", 10.0, (0.05, -0.01, 0.15), (0.2, 0.3, 0.4, 0.01, 0.0, 0.02)),
        right_wheel=wheel_r,
        left_wheel=wheel_l,
        bodies=(Body("battery", 2.0, (-0.1, 0.03, 0.1), (0.01, 0.02, 0.025, 0, 0, 0)),),
        casters=(Body("caster", 0.3, (-0.25, 0.0, 0.03)),),
        loads=Loads(**loads),
        torque_limit=12.0,
        footprint=(Box("chassis", (0, 0, 0.15), (0.5, 0.4, 0.1)),),
    )


def test_general_robot_is_the_planar_textbook():
    robot = _general_robot()
    model = wmr_model(robot)
    p = model.parameters
    names = set(p)
    assert {"m_platform", "Izz_platform", "m_battery", "Izz_battery", "m_caster"} <= names
    assert {"d", "r_R", "r_L", "m_wheel_R", "Ispin_R", "Idiam_L"} <= names
    assert model.parameter_defaults["Izz_platform"] == 0.4
    assert model.parameter_defaults["d"] == 0.2
    assert model.parameter_info["m_battery"] == ("kg", "mass of 'battery'")
    assert set(model.mass_properties) == {
        n for n in names if n.startswith(("m_", "Izz_", "Ispin_", "Idiam_"))
    }
    d = p["d"]
    rigid = [("platform", None), ("battery", None), ("caster", None)]
    m = {k: p[f"m_{k}"] for k, _ in rigid}
    xs = {k: p[f"x_{k}"] for k, _ in rigid}
    ys = {k: p[f"y_{k}"] for k, _ in rigid}
    izz = {k: p[f"Izz_{k}"] for k, _ in rigid}
    mw = {s: p[f"m_wheel_{s}"] for s in "RL"}
    spin = {s: p[f"Ispin_{s}"] / p[f"r_{s}"] ** 2 for s in "RL"}
    wheel_y = {"R": -d, "L": d}
    m11 = sum(m.values()) + mw["R"] + mw["L"] + spin["R"] + spin["L"]
    m12 = -sum(m[k] * ys[k] for k in m) - sum(mw[s] * wheel_y[s] for s in "RL")
    m12 += d * (spin["R"] - spin["L"])
    m22 = sum(izz[k] + m[k] * (xs[k] ** 2 + ys[k] ** 2) for k in m)
    m22 += sum(p[f"Idiam_{s}"] + mw[s] * d**2 + d**2 * spin[s] for s in "RL")
    assert is_zero_matrix(model.mass_matrix - sm.Matrix([[m11, m12], [m12, m22]]))
    v, w = model.speeds
    first = sum(m[k] * xs[k] for k in m)  # the wheels sit at x = 0
    tau = model.inputs
    forcing = sm.Matrix(
        [
            first * w**2 + tau["tau_R"] / p["r_R"] + tau["tau_L"] / p["r_L"] - tau["F_f"],
            -first * w * v + d * (tau["tau_R"] / p["r_R"] - tau["tau_L"] / p["r_L"]),
        ]
    )
    tau_f = tau["tau_f"]
    forcing[0] -= tau_f * (1 / p["r_R"] + 1 / p["r_L"])
    forcing[1] -= tau_f * d * (1 / p["r_R"] - 1 / p["r_L"])
    assert is_zero_matrix(model.forcing - forcing)


def test_description_loads_enter_the_equations():
    robot = _general_robot(
        wheel_viscous=(0.1, 0.2), wheel_coulomb=(0.05, 0.0), coulomb_speed=0.01, force_x=3.0
    )
    model = wmr_model(robot)
    p = model.parameters
    assert {"b_wheel_R", "b_wheel_L", "c_wheel_R", "omega_eps", "F_x"} <= set(p)
    assert "c_wheel_L" not in p  # zero: no symbol
    assert model.forcing[0].diff(p["F_x"]) == 1
    v, w = model.speeds
    # viscous: - b theta' / r on the forward equation, theta' = (v + d w) / r
    assert (
        sm.simplify(model.forcing[0].diff(p["b_wheel_R"]) + (v + p["d"] * w) / p["r_R"] ** 2) == 0
    )
    assert model.forcing.has(sm.Function("Sat")) or any(
        type(a).__name__ == "Sat" for a in model.forcing.atoms(sm.Function)
    )


def test_kanes_method_on_a_general_models_bodies():
    """KanesMethod on the bodies and loads the URDF robot's model was given."""
    from symbolic.urdf import load_urdf

    model = wmr_model(load_urdf(FIXTURES / "unequal_wheels.urdf"))
    km = me.KanesMethod(
        model.frame, list(model.coordinates), list(model.speeds), kd_eqs=model.kd_eqs
    )
    km.kanes_equations(model.bodies, model.loads)
    vals = {model.parameters[k]: v for k, v in model.parameter_defaults.items()}
    vals.update({model.inputs[k]: 0.3 for k in model.inputs})
    vals.update(dict(zip(model.speeds, (0.7, -1.1))))
    for ours, kane in ((model.mass_matrix, km.mass_matrix), (model.forcing, km.forcing)):
        a = np.array(sm.Matrix(ours).xreplace(vals).evalf(), dtype=float)
        b = np.array(sm.simplify(sm.Matrix(kane).xreplace(vals)).evalf(), dtype=float)
        assert np.allclose(a, b, rtol=1e-12, atol=1e-14)


# -- validation -------------------------------------------------------------------------------
def test_descriptions_refuse_what_is_not_a_differential_drive():
    good = _general_robot()
    r, lw = good.right_wheel, good.left_wheel
    with pytest.raises(ValueError, match=r"battery\.mass = -1\.0"):
        Body("battery", -1.0)
    with pytest.raises(ValueError, match="battery.inertia .* not positive semi-definite"):
        Body("battery", 1.0, inertia=(1.0, 1.0, -0.5, 0, 0, 0))
    with pytest.raises(ValueError, match="R.axle .* point to the left"):
        Wheel("R", (0, -0.2, 0.1), 0.1, axle=(0, -1, 0))
    with pytest.raises(ValueError, match=r"R\.radius = 0\.0"):
        Wheel("R", (0, -0.2, 0.1), 0.0)
    with pytest.raises(ValueError, match="midpoint"):
        replace(good, right_wheel=replace(r, centre=(0, -0.25, 0.1)))
    with pytest.raises(ValueError, match="not coaxial"):
        replace(
            good,
            right_wheel=replace(r, centre=(0.05, -0.2, 0.1)),
            left_wheel=replace(lw, centre=(-0.05, 0.2, 0.09)),
        )
    with pytest.raises(ValueError, match="wheel 'R': axle .* rad from the y axis"):
        replace(good, right_wheel=replace(r, axle=(0.1, 1.0, 0.0)))
    with pytest.raises(ValueError, match="must be to the right"):
        replace(good, right_wheel=lw, left_wheel=r)
    with pytest.raises(ValueError, match="key 'nose.mass' is not a quantity"):
        replace(good, symbols=(Symbolic("nose.mass", "m_nose"),))
    with pytest.raises(ValueError, match="symbol m stands for quantities of different values"):
        replace(good, symbols=(Symbolic("platform.mass", "m"), Symbolic("battery.mass", "m")))
    with pytest.raises(ValueError, match="symbol name 'v' is invalid: taken by a state"):
        Symbolic("platform.mass", "v")
    with pytest.raises(ValueError, match="body name 'platform' is invalid"):
        replace(good, bodies=(Body("platform", 1.0),))
    with pytest.raises(ValueError, match="torque_limit = -1.0"):
        replace(good, torque_limit=-1)


def test_translation_and_footprint():
    robot = _general_robot()
    # the frame is enforced: any move takes O off the wheels' contact midpoint
    assert robot.translated((0.0, 0.0, 0.0)) == robot
    for offset in ((0.1, 0.0, 0.0), (0.0, 0.1, 0.0), (0.0, 0.0, 0.1)):
        with pytest.raises(ValueError, match="translate the description"):
            robot.translated(offset)
    outline = robot.footprint[0].outline()
    assert outline.shape == (4, 2)
    assert np.allclose(
        sorted(map(tuple, np.round(outline, 12))),
        [(-0.25, -0.2), (-0.25, 0.2), (0.25, -0.2), (0.25, 0.2)],
    )


def test_default_symbols_are_identifiers_per_body():
    robot = replace(_general_robot(), bodies=(Body("lidar-2", 0.5, (0, 0, 0.3)),))
    names = [s.name for s in default_symbols(robot)]
    assert "m_lidar_2" in names and "Izz_lidar_2" in names
    assert len(names) == len(set(names))


# -- the general route: any mechanism with named states and inputs --------------------------
def _spring_payload(method_class):
    """A cart (mass m1) driven by F, with a payload (m2) on a spring k and
    damper c along the cart: coordinates (x, s), speeds (v, w) with the
    payload's absolute speed v + w."""
    x, s, v, w = me.dynamicsymbols("x s v w")
    m1, m2, k, c = sm.symbols("m1 m2 k c", positive=True)
    F = me.dynamicsymbols("F")
    N = me.ReferenceFrame("N")
    O = me.Point("O")  # noqa: E741
    O.set_vel(N, 0)
    cart = O.locatenew("cart", x * N.x)
    cart.set_vel(N, v * N.x)
    load = cart.locatenew("payload", s * N.x)
    load.set_vel(N, (v + w) * N.x)
    spring = -(k * s + c * w)
    bodies = [me.Particle("cart", cart, m1), me.Particle("payload", load, m2)]
    loads = [(cart, (F - spring) * N.x), (load, spring * N.x)]
    method = method_class(N, [x, s], [v, w], kd_eqs=[x.diff(t) - v, s.diff(t) - w])
    if method_class is me.KanesMethod:
        method.kanes_equations(bodies, loads)
    else:
        method.form_equations(bodies, loads)
    return method, (x, s, v, w), F, (m1, m2, k, c)


@pytest.mark.parametrize("method_class", [GibbsAppellMethod, me.KanesMethod])
def test_explicit_dynamics_of_a_payload_on_a_spring(method_class):
    method, (x, s, v, w), F, (m1, m2, k, c) = _spring_payload(method_class)
    sysd = explicit_dynamics(method, states=[x, s, v, w], inputs=[F])
    assert sysd.names() == {
        "states": ["x", "s", "v", "w"],
        "inputs": ["F"],
        "parameters": ["c", "k", "m1", "m2"],
    }
    X, S, V, W = sysd.states
    (f,) = sysd.inputs
    spring = k * S + c * W
    cart_acc = (f + spring) / m1
    expected = sm.Matrix([V, W, cart_acc, -spring / m2 - cart_acc])
    targets = [*sysd.parameters]
    assert is_zero_matrix(rename_symbols(sysd.rates, targets) - expected)
    # numerically too, through lambdify
    rates = sysd.lambdify()([0.0, 0.1, 0.5, -0.2], [2.0], [0.3, 50.0, 4.0, 1.0])  # c, k, m1, m2
    spring_n = 50.0 * 0.1 + 0.3 * -0.2
    assert rates == pytest.approx([0.5, -0.2, (2 + spring_n) / 4, -spring_n - (2 + spring_n) / 4])


def test_explicit_dynamics_of_the_robot_is_its_accelerations():
    model = wmr_model()
    x, y, psi = model.coordinates[:3]
    v, w = model.speeds
    states = {"x": x, "y": y, "psi": psi, "v": v, "psidot": w}
    sysd = explicit_dynamics(model.method, states=states, inputs=model.inputs)
    assert [s.name for s in sysd.states] == ["x", "y", "psi", "v", "psidot"]
    assert tuple(sysd.inputs) == tuple(model.inputs.values())
    expected = model.to_plain(model.pose_rates.col_join(model.accelerations))
    targets = set(sysd.states) | set(sysd.parameters)
    assert is_zero_matrix(rename_symbols(expected, targets) - sysd.rates)
    assert {p.name for p in sysd.parameters} == set(model.parameters)
    with pytest.raises(ValueError, match="neither a coordinate nor a speed"):
        explicit_dynamics(model.method, states=[x, me.dynamicsymbols("zeta")])


def test_explicit_dynamics_names_a_missing_state():
    method, (x, s, v, w), F, _ = _spring_payload(GibbsAppellMethod)
    with pytest.raises(ValueError, match=r"s\(t\).*not among the states"):
        explicit_dynamics(method, states=[x, v, w], inputs=[F])


def test_docs_examples_run(tmp_path, monkeypatch):
    """The code blocks of docs/robots.md run as written (the URDF one on a fixture)."""
    import re
    import shutil

    text = (Path(__file__).parents[1] / "docs" / "robots.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) == 2
    shutil.copy(FIXTURES / "mast_casters.urdf", tmp_path / "my_robot.urdf")
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(blocks[0], scope)  # noqa: S102 - the project's own documentation
    assert "m_payload" in scope["model"].parameters
    scope = {}
    exec(blocks[1], scope)  # noqa: S102
    assert scope["sysd"].names()["parameters"] == ["c", "k", "m1", "m2"]
