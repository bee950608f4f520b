"""GibbsAppellMethod as a SymPy mechanics backend, against KanesMethod.

Systems from SymPy's own documentation and tests: the rolling disc with
auxiliary speeds for the contact forces (SymPy's "rolling disc" example), the
Chaplygin sleigh (a nonholonomic constraint, a dependent speed), a double
pendulum and a four-bar linkage built with joints on a ``System`` (the
four-bar has holonomic constraints and dependent coordinates), SymPy's
nonminimal-coordinates pendulum (given acceleration constraints), a damped
oscillator, and, marked slow, the Whipple bicycle of SymPy's test_kane3.py
against the Meijaard et al. (2007) benchmark values.
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sm
import sympy.physics.mechanics as me
from conftest import is_zero_matrix

from symbolic.gibbs_appell import GibbsAppellMethod, form_eoms

t = me.dynamicsymbols._t


def _numeric(expr, args, values) -> np.ndarray:
    return np.array(sm.lambdify(args, expr, "numpy")(*values), dtype=float)


def _assert_close_at_random_points(a, b, args, rng, n=30, low=-1.5, high=1.5, rtol=1e-12):
    """``a`` and ``b`` agree at ``n`` random points to ``rtol`` (relative to their size)."""
    fa = sm.lambdify(args, a, "numpy")
    fb = sm.lambdify(args, b, "numpy")
    for _ in range(n):
        x = rng.uniform(low, high, len(args))
        va = np.array(fa(*x), dtype=float)
        vb = np.array(fb(*x), dtype=float)
        scale = max(1.0, float(np.abs(vb).max()))
        np.testing.assert_allclose(va, vb, rtol=0, atol=rtol * scale)


# -- 1. the rolling disc with auxiliary speeds (SymPy's rolling-disc example) ---------------
def _rolling_disc_aux(aux: bool = True):
    q1, q2, q3, u1, u2, u3 = me.dynamicsymbols("q1 q2 q3 u1 u2 u3")
    u4, u5, u6, f1, f2, f3 = me.dynamicsymbols("u4 u5 u6 f1 f2 f3")
    r, m, g = sm.symbols("r m g")
    N = me.ReferenceFrame("N")
    Y = N.orientnew("Y", "Axis", [q1, N.z])
    L = Y.orientnew("L", "Axis", [q2, Y.x])
    R = L.orientnew("R", "Axis", [q3, L.y])
    w_R_N_qd = R.ang_vel_in(N)
    R.set_ang_vel(N, u1 * L.x + u2 * L.y + u3 * L.z)
    C = me.Point("C")
    C.set_vel(N, u4 * L.x + u5 * me.cross(Y.z, L.x) + u6 * Y.z if aux else 0)
    Dmc = C.locatenew("Dmc", r * L.z)
    Dmc.v2pt_theory(C, N, R)
    inertia = me.inertia(L, m / 4 * r**2, m / 2 * r**2, m / 4 * r**2)
    kd = [me.dot(R.ang_vel_in(N) - w_R_N_qd, uv) for uv in L]
    loads = [(Dmc, -m * g * Y.z), (C, f1 * L.x + f2 * me.cross(Y.z, L.x) + f3 * Y.z)]
    disc = me.RigidBody("BodyD", Dmc, R, m, (inertia, Dmc))
    kwargs = dict(q_ind=[q1, q2, q3], u_ind=[u1, u2, u3], kd_eqs=kd)
    if aux:
        kwargs["u_auxiliary"] = [u4, u5, u6]
    else:
        loads = loads[:1]
    return N, kwargs, [disc], loads, (q1, q2, q3, u1, u2, u3, f1, f2, f3, r, m, g)


@pytest.fixture(scope="module")
def rolling_disc_aux():
    N, kwargs, bodies, loads, syms = _rolling_disc_aux()
    km = me.KanesMethod(N, **kwargs)
    km.kanes_equations(bodies, loads)
    ga = GibbsAppellMethod(N, **kwargs, bodies=bodies, forcelist=loads)
    fr, frstar = ga.kanes_equations()
    return km, ga, (fr, frstar), syms


def test_rolling_disc_rhs_equals_kanes_symbolically(rolling_disc_aux):
    km, ga, _, _ = rolling_disc_aux
    assert ga.mass_matrix.shape == km.mass_matrix.shape == (3, 3)
    assert is_zero_matrix(ga.mass_matrix - km.mass_matrix)
    assert is_zero_matrix(ga.forcing - km.forcing)
    assert is_zero_matrix(ga.rhs() - km.rhs())


def test_rolling_disc_auxiliary_equations_give_the_contact_forces(rolling_disc_aux):
    km, ga, (fr, frstar), syms = rolling_disc_aux
    q1, q2, q3, u1, u2, u3, f1, f2, f3, r, m, g = syms
    assert is_zero_matrix(ga.auxiliary_eqs - km.auxiliary_eqs)
    # (Fr, Fr*) as kanes_equations returns them: independent then auxiliary rows
    km_fr, km_frstar = km.kanes_equations()
    assert fr.shape == km_fr.shape == (6, 1)
    assert is_zero_matrix(fr + frstar - (km_fr + km_frstar))
    # upright, at rest: the contact holds the weight (f3 = m g), no friction
    rest = {q2: 0, u1: 0, u2: 0, u3: 0}
    rest.update({x.diff(t): 0 for x in (u1, u2, u3)})
    forces = sm.solve(list(ga.auxiliary_eqs.xreplace(rest)), [f1, f2, f3], dict=True)
    assert forces == [{f1: 0, f2: 0, f3: g * m}]


def test_rolling_disc_linearisation_equals_kanes(rolling_disc_aux):
    """Upright rolling at spin rate Omega (SymPy's rolling-disc linearisation).

    ``KanesMethod.linearize`` refuses auxiliary speeds, so Kane's method runs
    on the disc without them (contact point at rest); the Gibbs-Appell method
    gives the same matrices with and without them.
    """
    _, ga_aux, _, syms = rolling_disc_aux
    N, kwargs, bodies, loads, _ = _rolling_disc_aux(aux=False)
    km = me.KanesMethod(N, **kwargs)
    km.kanes_equations(bodies, loads)
    ga = GibbsAppellMethod(N, **kwargs)
    ga.form_equations(bodies, loads)
    q1, q2, q3, u1, u2, u3, f1, f2, f3, r, m, g = syms
    omega = sm.Symbol("Omega")
    op = {q1: 0, q2: 0, q3: 0, u1: 0, u2: omega, u3: 0}
    op.update({x.diff(t): 0 for x in (u1, u2, u3)})
    A_km, B_km, r_km = km.linearize(A_and_B=True, op_point=op)
    for method in (ga, ga_aux):
        A_ga, B_ga, r_ga = method.linearize(A_and_B=True, op_point=op)
        assert list(r_ga) == list(r_km) == []
        assert A_ga.shape == (6, 6) and B_ga.shape == B_km.shape
        assert is_zero_matrix(A_ga - A_km)
    # and a result that can fail: the lean equation has gravity in it
    assert A_ga.has(g)


# -- 2. the Chaplygin sleigh: one nonholonomic constraint, one dependent speed -------------
def _sleigh():
    x, y, th = me.dynamicsymbols("x y theta")
    ux, uy, w = me.dynamicsymbols("u_x u_y omega")
    F, T = me.dynamicsymbols("F T")
    m, a, izz, c = sm.symbols("m a I_zz c", positive=True)
    N = me.ReferenceFrame("N")
    B = N.orientnew("B", "Axis", [th, N.z])
    B.set_ang_vel(N, w * N.z)
    O = me.Point("O")  # noqa: E741
    O.set_vel(N, 0)
    P = O.locatenew("P", x * N.x + y * N.y)  # the blade's contact point
    P.set_vel(N, ux * B.x + uy * B.y)
    G = P.locatenew("G", a * B.x)
    G.v2pt_theory(P, N, B)
    kd = [
        x.diff(t) - (ux * sm.cos(th) - uy * sm.sin(th)),
        y.diff(t) - (ux * sm.sin(th) + uy * sm.cos(th)),
        th.diff(t) - w,
    ]
    sleigh = me.RigidBody("sleigh", G, B, m, (me.inertia(B, 0, 0, izz), G))
    # a push F along the blade at P, a yaw torque T, and a viscous yaw damping
    loads = [(P, F * B.x), (B, (T - c * w) * B.z)]
    kwargs = dict(
        q_ind=[x, y, th],
        u_ind=[ux, w],
        u_dependent=[uy],
        velocity_constraints=[P.vel(N).dot(B.y)],
        kd_eqs=kd,
    )
    return N, kwargs, [sleigh], loads, (x, y, th, ux, w, uy, F, T, m, a, izz, c)


@pytest.fixture(scope="module")
def sleigh():
    N, kwargs, bodies, loads, syms = _sleigh()
    km = me.KanesMethod(N, **kwargs)
    km.kanes_equations(bodies, loads)
    ga = GibbsAppellMethod(N, **kwargs)
    ga.form_equations(bodies, loads)
    return km, ga, syms


def test_sleigh_rhs_equals_kanes(sleigh, rng):
    km, ga, syms = sleigh
    x, y, th, ux, w, uy, F, T, m, a, izz, c = syms
    assert ga.mass_matrix.shape == (3, 3)
    # the explicit right-hand sides, at random states, inputs and parameters
    plain = sm.symbols("s0:12")
    sub = dict(zip((x, y, th, ux, w, uy, F, T), plain[:8]))
    args = [*plain[:8], m, a, izz, c]
    _assert_close_at_random_points(
        me.msubs(ga.rhs(), sub), me.msubs(km.rhs(), sub), args, rng, low=0.2, high=2.0
    )
    # on the constraint (u_y = 0): the known equations of the sleigh
    acc = ga.mass_matrix_independent.LUsolve(ga.forcing_independent)
    expected = sm.Matrix(
        [
            a * w**2 + F / m,
            (T - c * w - m * a * ux * w) / (izz + m * a**2),
        ]
    )
    assert is_zero_matrix(acc - expected)


def test_sleigh_linearisation_equals_kanes(sleigh):
    """About straight running at speed V (steady: u' = 0 with F = T = 0)."""
    km, ga, syms = sleigh
    x, y, th, ux, w, uy, F, T, m, a, izz, c = syms
    V = sm.Symbol("V", positive=True)
    op = {x: 0, y: 0, th: 0, ux: V, w: 0, uy: 0, F: 0, T: 0}
    op.update({s.diff(t): 0 for s in (ux, w, uy)})
    A_km, B_km, r_km = km.linearize(A_and_B=True, op_point=op, linear_solver="CRAMER")
    A_ga, B_ga, r_ga = ga.linearize(A_and_B=True, op_point=op, linear_solver="CRAMER")
    assert list(r_ga) == list(r_km) == [F, T]
    assert A_ga.shape == (5, 5) and B_ga.shape == (5, 2)
    assert is_zero_matrix(A_ga - A_km)
    assert is_zero_matrix(B_ga - B_km)
    # the yaw mode: omega' = -(c + m a V) / (I + m a^2) omega
    assert sm.simplify(A_ga[4, 4] + (c + m * a * V) / (izz + m * a**2)) == 0
    # M, A, B (A_and_B=False) agree too
    for m_ga, m_km in zip(
        ga.linearize(op_point=op)[:3], km.linearize(op_point=op)[:3], strict=True
    ):
        assert is_zero_matrix(m_ga - m_km)


# -- 3. a double pendulum on a System (PinJoints, joint torques) --------------------------
def _double_pendulum_system() -> tuple[me.System, tuple]:
    q1, q2, u1, u2 = me.dynamicsymbols("q1 q2 u1 u2")
    T1, T2 = me.dynamicsymbols("T1 T2")
    l1, l2, m1, m2, g = sm.symbols("l1 l2 m1 m2 g", positive=True)
    ceiling = me.RigidBody("ceiling")
    system = me.System.from_newtonian(ceiling)
    link1 = me.RigidBody("link1", mass=m1)
    link1.central_inertia = me.inertia(link1.frame, 0, 0, m1 * l1**2 / 12)
    link2 = me.RigidBody("link2", mass=m2)
    link2.central_inertia = me.inertia(link2.frame, 0, 0, m2 * l2**2 / 12)
    j1 = me.PinJoint(
        "J1", ceiling, link1, q1, u1, child_point=l1 / 2 * link1.x, joint_axis=ceiling.z
    )
    j2 = me.PinJoint(
        "J2",
        link1,
        link2,
        q2,
        u2,
        parent_point=-l1 / 2 * link1.x,
        child_point=l2 / 2 * link2.x,
        joint_axis=link1.z,
    )
    system.add_joints(j1, j2)
    system.apply_uniform_gravity(-g * ceiling.x)  # "down" is -x: hanging at q = 0
    system.add_actuators(
        me.TorqueActuator(T1, ceiling.z, link1, ceiling),
        me.TorqueActuator(T2, link1.z, link2, link1),
    )
    return system, (q1, q2, u1, u2, T1, T2, l1, l2, m1, m2, g)


def test_double_pendulum_form_eoms_on_a_system_equals_kanes(rng):
    sys_km, syms = _double_pendulum_system()
    sys_ga, syms_ga = _double_pendulum_system()
    assert syms == syms_ga  # same symbols: same names, same assumptions
    q1, q2, u1, u2, T1, T2, l1, l2, m1, m2, g = syms
    eom_km = sys_km.form_eoms()
    eom_ga = form_eoms(sys_ga)
    assert isinstance(sys_ga.eom_method, GibbsAppellMethod)
    assert is_zero_matrix(eom_ga - eom_km)
    # the System's own results now come from the Gibbs-Appell method
    assert is_zero_matrix(sys_ga.rhs() - sys_km.rhs())
    assert is_zero_matrix(sys_ga.mass_matrix_full - sys_km.mass_matrix_full)
    # linearised about hanging down, with the torques as inputs
    op = {q1: 0, q2: 0, u1: 0, u2: 0, u1.diff(t): 0, u2.diff(t): 0}
    A_km, B_km, r_km = sys_km.eom_method.linearize(A_and_B=True, op_point=op)
    A_ga, B_ga, r_ga = sys_ga.eom_method.linearize(A_and_B=True, op_point=op)
    assert list(r_ga) == list(r_km) == [T1, T2]
    assert is_zero_matrix(A_ga - A_km)
    assert is_zero_matrix(B_ga - B_km)
    # the linear model of a hanging pendulum is stable: A's lower-left block
    # is minus a positive definite matrix at sample values
    vals = {l1: 1.0, l2: 0.7, m1: 2.0, m2: 1.0, g: 9.81}
    K = -np.array(A_ga[2:, :2].xreplace(vals), dtype=float)
    assert np.all(np.linalg.eigvals(K).real > 0)


def test_from_system_keeps_the_system_as_given():
    system, _ = _double_pendulum_system()
    ga = GibbsAppellMethod.from_system(system, explicit_kinematics=True)
    assert list(ga.q) == list(system.q) and list(ga.u) == list(system.u)
    assert len(ga.bodies) == 3 and len(ga.loads) == len(system.loads) + 4
    with pytest.raises(ValueError, match="bodies"):
        GibbsAppellMethod.from_system(system, bodies=[])
    with pytest.raises(TypeError, match="system"):
        GibbsAppellMethod.from_system("not a system")


# -- 4. a four-bar linkage: holonomic constraints, dependent coordinates ------------------
def _four_bar_system(method_cls):
    q1, q2, q3, u1, u2, u3 = me.dynamicsymbols("q1:4 u1:4")
    l1, l2, l3, l4, rho, g = sm.symbols("l1:5 rho g", positive=True)
    N = me.ReferenceFrame("N")
    link1 = me.RigidBody("Link1", frame=N)
    bodies = [link1]
    for i, length in enumerate((l2, l3, l4), start=2):
        body = me.RigidBody(f"Link{i}", mass=rho * length)
        body.central_inertia = me.inertia(body.frame, 0, 0, rho * length**3 / 12)
        bodies.append(body)
    _, link2, link3, link4 = bodies
    j1 = me.PinJoint("J1", link1, link2, q1, u1, parent_point=-l1 / 2 * link1.x,
                     child_point=-l2 / 2 * link2.x, joint_axis=link1.z)  # fmt: skip
    j2 = me.PinJoint("J2", link2, link3, q2, u2, parent_point=l2 / 2 * link2.x,
                     child_point=-l3 / 2 * link3.x, joint_axis=link2.z)  # fmt: skip
    j3 = me.PinJoint("J3", link3, link4, q3, u3, parent_point=l3 / 2 * link3.x,
                     child_point=-l4 / 2 * link4.x, joint_axis=link3.z)  # fmt: skip
    loop = link4.masscenter.pos_from(link1.masscenter) + l4 / 2 * link4.x - l1 / 2 * link1.x
    system = me.System.from_newtonian(link1)
    system.add_bodies(link2, link3, link4)
    system.add_joints(j1, j2, j3)
    system.q_ind, system.q_dep = [q1], [q2, q3]
    system.u_ind, system.u_dep = [u1], [u2, u3]
    system.add_holonomic_constraints(loop.dot(N.x), loop.dot(N.y))
    system.apply_uniform_gravity(-g * N.y)
    if method_cls is me.KanesMethod:
        system.form_eoms(constraint_solver="CRAMER")
    else:
        form_eoms(system, constraint_solver="CRAMER")
    return system, (q1, q2, q3, u1, u2, u3, l1, l2, l3, l4, rho, g)


def test_four_bar_linkage_equals_kanes(rng):
    sys_km, syms = _four_bar_system(me.KanesMethod)
    sys_ga, _ = _four_bar_system(GibbsAppellMethod)
    km, ga = sys_km.eom_method, sys_ga.eom_method
    assert ga.mass_matrix_full.shape == (6, 6)
    plain = sm.symbols("s0:9")
    states = [*syms[:6], *(x.diff(t) for x in syms[3:6])]  # q, u, u'
    sub = dict(zip(states, plain))
    args = [*plain, *syms[6:]]
    _assert_close_at_random_points(
        me.msubs(ga.mass_matrix_full, sub), me.msubs(km.mass_matrix_full, sub), args, rng,
        low=0.3, high=2.0,
    )  # fmt: skip
    _assert_close_at_random_points(
        me.msubs(ga.forcing_full, sub), me.msubs(km.forcing_full, sub), args, rng,
        low=0.3, high=2.0,
    )  # fmt: skip
    # M, A, B of the linearisation about a general (symbolic) point agree
    lin_km = km.linearize()
    lin_ga = ga.linearize()
    assert lin_ga[0].shape == (6, 6) and lin_ga[1].shape == (6, 2)
    for m_ga, m_km in zip(lin_ga[:2], lin_km[:2], strict=True):
        _assert_close_at_random_points(
            me.msubs(m_ga, sub), me.msubs(m_km, sub), args, rng, n=10, low=0.3, high=2.0
        )


# -- 4b. the nonminimal-coordinates pendulum (SymPy's linearisation example) -------------
def test_nonminimal_pendulum_linearisation_equals_kanes():
    """Cartesian coordinates, a holonomic and a velocity constraint, given
    acceleration constraints; linearised about hanging at rest."""
    q1, q2, u1, u2 = me.dynamicsymbols("q1:3 u1:3")
    L, m, g = sm.symbols("L m g", positive=True)
    N = me.ReferenceFrame("N")
    pN = me.Point("N*")
    pN.set_vel(N, 0)
    A = N.orientnew("A", "axis", [sm.atan(q2 / q1), N.z])
    P = pN.locatenew("P1", q1 * N.x + q2 * N.y)
    kde = [q1.diff(t) - u1, q2.diff(t) - u2]
    P.set_vel(N, P.pos_from(pN).dt(N).xreplace({q1.diff(t): u1, q2.diff(t): u2}))
    f_c = [P.pos_from(pN).magnitude() - L]
    f_v = [sm.simplify(P.vel(N).express(A).dot(A.x))]
    f_a = [sm.simplify(f_v[0].diff(t))]
    kwargs = dict(q_ind=[q2], u_ind=[u2], q_dependent=[q1], u_dependent=[u1],
                  configuration_constraints=f_c, velocity_constraints=f_v,
                  acceleration_constraints=f_a, kd_eqs=kde)  # fmt: skip
    bodies, loads = [me.Particle("pP", P, m)], [(P, m * g * N.x)]
    km = me.KanesMethod(N, **kwargs)
    km.kanes_equations(bodies, loads)
    ga = GibbsAppellMethod(N, **kwargs)
    ga.kanes_equations(bodies, loads)
    op = [{q1: L, q2: 0}, {u1: 0, u2: 0}, {u1.diff(t): 0, u2.diff(t): 0}]
    A_km, B_km, _ = km.linearize(op_point=op, A_and_B=True, simplify=True)
    A_ga, B_ga, r_ga = ga.linearize(op_point=op, A_and_B=True, simplify=True)
    assert A_ga == A_km == sm.Matrix([[0, 1], [-g / L, 0]])
    assert len(r_ga) == 0 and B_ga.shape == B_km.shape
    assert is_zero_matrix(ga.mass_matrix_full - km.mass_matrix_full)
    assert is_zero_matrix(ga.forcing_full - km.forcing_full)


# -- 5. a velocity-dependent load: Q_r = F . dv/du_r, not dP/du_r ------------------------
def test_damped_oscillator_generalized_force():
    q, u = me.dynamicsymbols("q u")
    m, k, c = sm.symbols("m k c", positive=True)
    N = me.ReferenceFrame("N")
    P = me.Point("P")
    P.set_vel(N, u * N.x)
    loads = [(P, (-k * q - c * u) * N.x)]
    ga = GibbsAppellMethod(N, [q], [u], kd_eqs=[q.diff(t) - u])
    ga.form_equations([me.Particle("p", P, m)], loads)
    # the power (-k q - c u) u differentiated in u would give -k q - 2 c u
    assert is_zero_matrix(ga.generalized_forces - sm.Matrix([-k * q - c * u]))
    A, B, r = ga.linearize(A_and_B=True)
    assert A == sm.Matrix([[0, 1], [-k / m, -c / m]]) and len(r) == 0


# -- 6. the constructor's KanesMethod signature and its errors ------------------------------
def test_constructor_accepts_kanes_signature_and_loads_alias():
    q, u = me.dynamicsymbols("q u")
    m, k = sm.symbols("m k", positive=True)
    N = me.ReferenceFrame("N")
    P = me.Point("P")
    P.set_vel(N, u * N.x)
    bodies, loads = [me.Particle("p", P, m)], [(P, -k * q * N.x)]
    args = (N, [q], [u], [q.diff(t) - u])
    by_forcelist = GibbsAppellMethod(*args, bodies=bodies, forcelist=loads)
    by_loads = GibbsAppellMethod(*args, bodies=bodies, loads=loads)
    for ga in (by_forcelist, by_loads):
        ga.form_equations()
        assert ga.forcing == sm.Matrix([-k * q])
        assert ga.forcelist == ga.loads and ga.bodylist == bodies
    with pytest.raises(TypeError, match="not both"):
        GibbsAppellMethod(*args, forcelist=loads, loads=loads)


@pytest.mark.parametrize(
    "change, error, match",
    [
        ({"kd_eqs": None}, ValueError, "kd_eqs"),
        ({"q_ind": 3}, TypeError, "q_ind"),
        ({"u_ind": [sm.Symbol("w")]}, TypeError, "not a dynamicsymbol"),
        ({"u_ind": ["u"]}, TypeError, "u_ind"),
        ({"u_dependent": "dup"}, ValueError, "listed twice"),
        ({"acceleration_constraints": [sm.Symbol("a")]}, ValueError, "acceleration_constraints"),
        ({"configuration_constraints": [sm.Symbol("c")]}, ValueError, "configuration_constraints"),
        ({"bodies": [1]}, TypeError, "bodies"),
        ({"forcelist": [(1, "N.x")]}, TypeError, "forcelist"),
        ({"kd_eqs_solver": 3}, TypeError, "kd_eqs_solver"),
        ({"explicit_kinematics": "yes"}, TypeError, "explicit_kinematics"),
    ],
)
def test_bad_arguments_name_the_parameter(change, error, match):
    q, u = me.dynamicsymbols("q u")
    N = me.ReferenceFrame("N")
    args = dict(frame=N, q_ind=[q], u_ind=[u], kd_eqs=[q.diff(t) - u])
    if change.get("u_dependent") == "dup":
        change = {"u_dependent": [u], "velocity_constraints": [u]}
    args.update(change)
    with pytest.raises(error, match=match):
        GibbsAppellMethod(**args)


def test_linearizer_refuses_derivatives_of_inputs():
    q, u, f = me.dynamicsymbols("q u f")
    m = sm.Symbol("m", positive=True)
    N = me.ReferenceFrame("N")
    P = me.Point("P")
    P.set_vel(N, u * N.x)
    ga = GibbsAppellMethod(N, [q], [u], kd_eqs=[q.diff(t) - u])
    ga.form_equations([me.Particle("p", P, m)], [(P, (f + f.diff(t)) * N.x)])
    with pytest.raises(ValueError, match="derivative"):
        ga.to_linearizer()
    unformed = GibbsAppellMethod(N, [q], [u], kd_eqs=[q.diff(t) - u])
    with pytest.raises(RuntimeError, match="form_equations"):
        unformed.to_linearizer()


# -- 7. the Whipple bicycle (SymPy's test_kane3.py) --------------------------------------------
@pytest.mark.slow
def test_whipple_bicycle_linearisation_matches_the_benchmark():
    """The lean/steer state matrix equals Meijaard et al.'s to 1e-12 for v = 0..5."""
    from benchmarks.bench_gibbs_appell import BENCHMARK_A, lean_steer_matrix

    A, _times = lean_steer_matrix("gibbs")
    v = sm.Symbol("v")
    for speed in range(6):
        error = BENCHMARK_A.subs(v, speed) - A.subs(v, speed)
        assert all(abs(x) < 1e-12 for x in error)


def test_body_whose_inertia_changes_in_its_own_frame_matches_kane():
    """A telescoping arm, I = m s^2 about its axis in its own frame: the
    term I' of the Gibbs function is a dyadic (it used to fail to unpack)."""
    q, s, u, w = me.dynamicsymbols("q s u w")
    m, k = sm.symbols("m k", positive=True)
    N = me.ReferenceFrame("N")
    B = N.orientnew("B", "Axis", [q, N.z])
    B.set_ang_vel(N, u * N.z)
    O = me.Point("O")
    O.set_vel(N, 0)
    arm = me.RigidBody("arm", O, B, m, (me.inertia(B, 0, 0, m * s**2), O))
    P = O.locatenew("P", s * B.x)
    kd = [q.diff() - u, s.diff() - w]
    bodies, loads = [arm, me.Particle("p", P, m)], [(P, -k * s * B.x)]
    ga = GibbsAppellMethod(N, [q, s], [u, w], kd_eqs=kd)
    ga.form_equations(bodies, loads)
    km = me.KanesMethod(N, [q, s], [u, w], kd_eqs=kd)
    km.kanes_equations(bodies, loads)
    assert sm.simplify(ga.mass_matrix - km.mass_matrix) == sm.zeros(2, 2)
    assert sm.simplify(ga.forcing - km.forcing) == sm.zeros(2, 1)
