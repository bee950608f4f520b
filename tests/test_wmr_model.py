"""The robot's equations: the paper's (35), (38), (43)–(46), and an independent
derivation with ``sympy.physics.mechanics.KanesMethod`` for every variant."""

from __future__ import annotations

from dataclasses import fields

import pytest
import sympy as sm
import sympy.physics.mechanics as me
from conftest import is_zero_matrix, rename_symbols

from symbolic.wmr_model import WMRVariant, friction_law, wmr_model

t = me.dynamicsymbols._t

# The paper's symbols (plain: the comparison goes by name).
l, d, r, M, I, Iw = sm.symbols("l d r M I I_w")  # noqa: E741 (the paper's names)
tau_R, tau_L, F_f, tau_f = sm.symbols("tau_R tau_L F_f tau_f")
vO, psid = me.dynamicsymbols("v_O omega")  # the library's names for v_O and psi'
PAPER = (l, d, r, M, I, Iw, tau_R, tau_L, F_f, tau_f)

VARIANTS = {
    "paper": WMRVariant(),
    "payload": WMRVariant(payload=True),
    "caster": WMRVariant(caster=True),
    "wheel_diametral_inertia": WMRVariant(wheel_diametral_inertia=True),
    "unequal_wheel_radii": WMRVariant(unequal_wheel_radii=True),
    "all": WMRVariant(**{f.name: True for f in fields(WMRVariant)}),
}


def _plain(expr, extra=()):
    """The library's expression with its symbols renamed to the test's."""
    return rename_symbols(sm.sympify(expr), [*PAPER, *extra])


def _no_friction(expr):
    return expr.xreplace({F_f: 0, tau_f: 0})


# -- the paper's equations (43)-(46) and (35) ---------------------------------------------
@pytest.fixture(scope="module")
def paper_model():
    return wmr_model()


def test_mass_matrix_is_eq_44(paper_model):
    I_theta = sm.diag(M + 2 * Iw / r**2, M * l**2 + I + 2 * Iw * d**2 / r**2)
    assert is_zero_matrix(_plain(paper_model.mass_matrix) - I_theta)
    # the method's own (unsimplified) mass matrix, too
    assert is_zero_matrix(_plain(paper_model.method.mass_matrix) - I_theta)


def test_forcing_is_eq_46(paper_model):
    T = sm.Matrix(
        [
            (tau_R + tau_L) / r + M * l * psid**2,
            d * (tau_R - tau_L) / r - M * l * vO * psid,
        ]
    )
    assert is_zero_matrix(_no_friction(_plain(paper_model.forcing)) - T)


def test_friction_enters_as_documented(paper_model):
    """F_f resists the translation at O; tau_f resists each wheel's spin."""
    F = _plain(paper_model.forcing)
    dF = sm.Matrix([F.diff(F_f), F.diff(tau_f)])
    assert is_zero_matrix(dF - sm.Matrix([-1, 0, -2 / r, 0]))


def _gibbs_35():
    vd, wd = vO.diff(t), psid.diff(t)
    th_r_dd = (vd + d * wd) / r  # eq (33) differentiated
    th_l_dd = (vd - d * wd) / r
    return (
        sm.Rational(1, 2) * M * ((vd - l * psid**2) ** 2 + (vO * psid + l * wd) ** 2)
        + sm.Rational(1, 2) * I * wd**2
        + sm.Rational(1, 2) * Iw * (th_r_dd**2 + th_l_dd**2)
    )


def test_gibbs_function_is_eq_35(paper_model):
    """S equals (35) up to terms free of the quasi-accelerations."""
    S = _plain(paper_model.method.gibbs_function)
    S35 = _gibbs_35()
    acc = [vO.diff(t), psid.diff(t)]
    # replace the derivatives by symbols to differentiate and expand safely
    a = sm.symbols("a_v a_w")
    diff = (S - S35).xreplace(dict(zip(acc, a, strict=True)))
    for ai in a:
        assert sm.simplify(diff.diff(ai)) == 0
        for aj in a:
            assert sm.simplify(diff.diff(ai, aj)) == 0
    assert not sm.expand(sm.simplify(diff)).has(*a)
    # and S itself does depend on both (a test that can fail)
    S_sym = S.xreplace(dict(zip(acc, a, strict=True)))
    assert all(sm.simplify(S_sym.diff(ai)) != 0 for ai in a)


def test_generalized_forces_are_eq_38(paper_model):
    """Q_r = dU/du_r with the torques' power U of eq (38)."""
    U = (vO + d * psid) * tau_R / r + (vO - d * psid) * tau_L / r
    Q = _no_friction(_plain(paper_model.method.generalized_forces))
    assert is_zero_matrix(Q - sm.Matrix([U.diff(vO), U.diff(psid)]))


def test_paper_derivation_41_42_gives_43_46():
    """Appell's equations (41)-(42) applied to (35), (38) give (44), (46): the
    restated equations are self-consistent, so the other tests compare with the right thing."""
    S35 = _gibbs_35()
    U = (vO + d * psid) * tau_R / r + (vO - d * psid) * tau_L / r
    a = sm.symbols("a_v a_w")
    S = S35.xreplace({vO.diff(t): a[0], psid.diff(t): a[1]})
    eqs = sm.Matrix([S.diff(a[0]) - U.diff(vO), S.diff(a[1]) - U.diff(psid)])
    mass = eqs.jacobian(a)
    forcing = -eqs.xreplace({a[0]: 0, a[1]: 0})
    assert is_zero_matrix(mass - sm.diag(M + 2 * Iw / r**2, M * l**2 + I + 2 * Iw * d**2 / r**2))
    T = sm.Matrix(
        [(tau_R + tau_L) / r + M * l * psid**2, d * (tau_R - tau_L) / r - M * l * vO * psid]
    )
    assert is_zero_matrix(forcing - T)


def test_pose_kinematics(paper_model):
    psi = me.dynamicsymbols("psi")
    expected = sm.Matrix([vO * sm.cos(psi), vO * sm.sin(psi), psid])
    assert is_zero_matrix(paper_model.pose_rates - expected)


def test_accelerations_solve_the_equations(paper_model):
    acc = paper_model.accelerations
    assert is_zero_matrix(paper_model.mass_matrix * acc - paper_model.forcing)
    plain = paper_model.to_plain(acc)
    assert not plain.atoms(sm.core.function.AppliedUndef)
    assert set(paper_model.state_symbols()[3:]) <= plain.free_symbols


def test_model_is_cached_per_variant():
    # one derivation per variant, however the variant is passed
    assert wmr_model() is wmr_model(WMRVariant())
    assert wmr_model(variant=WMRVariant()) is wmr_model()
    assert wmr_model(VARIANTS["payload"]) is not wmr_model()
    with pytest.raises(TypeError):
        wmr_model("payload")


def test_friction_law_is_eq_68():
    d1, sym = friction_law()
    v, fc, b, eps = (sym[k] for k in ("v", "F_C", "B", "v_eps"))
    vals = {fc: 1.5, b: 0.8, eps: 1e-3}
    for speed, expected in [(0.5, 1.5 + 0.4), (-0.5, -1.5 - 0.4), (5e-4, 0.75 + 4e-4), (0.0, 0.0)]:
        assert float(d1.subs({**vals, v: speed})) == pytest.approx(expected, rel=1e-12)


# -- independent derivation with KanesMethod -----------------------------------------------
def kane_wmr(variant: WMRVariant):
    """The robot built from scratch: positions in N, velocities by differentiation.

    Conventions (those of the library's documentation): right wheel at -d B.y,
    wheels spin about +B.y, tau_R - tau_f on the right wheel about +B.y with
    the reaction on the platform (likewise left), friction -F_f B.x at O.
    """
    x, y, psi, th_r, th_l = me.dynamicsymbols("x y psi theta_R theta_L")
    if variant.unequal_wheel_radii:
        r_r, r_l = sm.symbols("r_R r_L")
    else:
        r_r = r_l = r
    N = me.ReferenceFrame("N")
    B = me.ReferenceFrame("B")
    B.orient_axis(N, N.z, psi)
    WR = me.ReferenceFrame("WR")
    WR.orient_axis(B, B.y, th_r)
    WL = me.ReferenceFrame("WL")
    WL.orient_axis(B, B.y, th_l)
    origin = me.Point("origin")
    origin.set_vel(N, 0)

    def point(name, position):
        p = me.Point(name)
        p.set_pos(origin, position)
        p.set_vel(N, position.dt(N))  # in q'; KanesMethod substitutes the kd_eqs
        return p

    r_O = x * N.x + y * N.y
    O = point("O", r_O)  # noqa: E741
    G = point("G", r_O + l * B.x)
    C_R = point("C_R", r_O - d * B.y)
    C_L = point("C_L", r_O + d * B.y)
    i_wd = sm.Symbol("I_wd") if variant.wheel_diametral_inertia else 0
    bodies = [
        me.RigidBody("platform", G, B, M, (me.inertia(B, 0, 0, I), G)),
        me.RigidBody("wheel_R", C_R, WR, 0, (me.inertia(WR, i_wd, Iw, i_wd), C_R)),
        me.RigidBody("wheel_L", C_L, WL, 0, (me.inertia(WL, i_wd, Iw, i_wd), C_L)),
    ]
    for flag, names in ((variant.payload, "m_p p_x p_y"), (variant.caster, "m_c c_x c_y")):
        if flag:
            m, px, py = sm.symbols(names)
            bodies.append(me.Particle(names[:3], point(names[:3], r_O + px * B.x + py * B.y), m))
    loads = [
        (WR, (tau_R - tau_f) * B.y),
        (B, -(tau_R - tau_f) * B.y),
        (WL, (tau_L - tau_f) * B.y),
        (B, -(tau_L - tau_f) * B.y),
        (O, -F_f * B.x),
    ]
    kd = [
        x.diff(t) - vO * sm.cos(psi),
        y.diff(t) - vO * sm.sin(psi),
        psi.diff(t) - psid,
        r_r * th_r.diff(t) - (vO + d * psid),  # rolling, eq (33)
        r_l * th_l.diff(t) - (vO - d * psid),
    ]
    km = me.KanesMethod(N, [x, y, psi, th_r, th_l], [vO, psid], kd_eqs=kd)
    km.kanes_equations(bodies, loads)
    return km


@pytest.mark.parametrize("name", list(VARIANTS))
def test_matches_independent_kanes_method(name):
    variant = VARIANTS[name]
    model = wmr_model(variant)
    km = kane_wmr(variant)
    targets = km.mass_matrix.free_symbols | km.forcing.free_symbols
    assert is_zero_matrix(rename_symbols(model.mass_matrix, targets) - km.mass_matrix)
    assert is_zero_matrix(rename_symbols(model.forcing, targets) - km.forcing)
    # every variant option shows up in the equations
    names = {s.name for s in model.mass_matrix.free_symbols | model.forcing.free_symbols}
    extra = {
        "payload": {"m_p", "p_x", "p_y"},
        "caster": {"m_c", "c_x", "c_y"},
        "wheel_diametral_inertia": {"I_wd"},
        "unequal_wheel_radii": {"r_R", "r_L"},
    }
    for option, symbols in extra.items():
        assert (symbols <= names) == getattr(variant, option), option
    assert set(model.parameters) == names - {"t", "tau_R", "tau_L", "F_f", "tau_f"}


@pytest.mark.parametrize("name", ["paper", "all"])
def test_kanes_method_on_the_models_own_bodies(name):
    """The same bodies and loads through KanesMethod give the same equations."""
    model = wmr_model(VARIANTS[name])
    km = me.KanesMethod(
        model.frame, list(model.coordinates), list(model.speeds), kd_eqs=model.kd_eqs
    )
    km.kanes_equations(model.bodies, model.loads)
    assert is_zero_matrix(model.mass_matrix - km.mass_matrix)
    assert is_zero_matrix(model.forcing - km.forcing)


@pytest.mark.parametrize("name", ["paper", "all"])
def test_description_route_matches_independent_kanes_method(name):
    """wmr_model(Robot.from_variant(v)) against the from-scratch KanesMethod."""
    from symbolic.robot import Robot

    model = wmr_model(Robot.from_variant(VARIANTS[name]))
    assert model.variant is None and model.description == Robot.from_variant(VARIANTS[name])
    km = kane_wmr(VARIANTS[name])
    targets = km.mass_matrix.free_symbols | km.forcing.free_symbols
    assert is_zero_matrix(rename_symbols(model.mass_matrix, targets) - km.mass_matrix)
    assert is_zero_matrix(rename_symbols(model.forcing, targets) - km.forcing)
