"""The Gibbs–Appell engine on textbook systems with known equations of motion.

Every expected result is written here from the textbook (Euler's equations, the
pendulum, a particle in polar coordinates) or derived independently with
``sympy.physics.mechanics.KanesMethod`` (the rolling disc).
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sm
import sympy.physics.mechanics as me
from conftest import is_zero_matrix

from symbolic.gibbs_appell import GibbsAppellMethod

t = me.dynamicsymbols._t


# -- a pendulum -----------------------------------------------------------------------
def _pendulum():
    q, u = me.dynamicsymbols("q u")
    m, g, L = sm.symbols("m g L", positive=True)
    N = me.ReferenceFrame("N")
    O = me.Point("O")  # noqa: E741 (the textbook name)
    O.set_vel(N, 0)
    P = O.locatenew("P", L * sm.sin(q) * N.x - L * sm.cos(q) * N.y)
    P.set_vel(N, P.pos_from(O).dt(N))  # in q', replaced through the kd_eqs
    bob = me.Particle("bob", P, m)
    loads = [(P, -m * g * N.y)]
    return N, (q, u), (m, g, L), [bob], loads, [q.diff(t) - u]


def test_pendulum_closed_form():
    N, (q, u), (m, g, L), bodies, loads, kd = _pendulum()
    ga = GibbsAppellMethod(N, [q], [u], kd_eqs=kd)
    eqs = ga.form_equations(bodies, loads)
    assert is_zero_matrix(ga.mass_matrix - sm.Matrix([[m * L**2]]))
    assert is_zero_matrix(ga.forcing - sm.Matrix([-m * g * L * sm.sin(q)]))
    # the returned equations are dS/du' - Q = m L^2 u' + m g L sin q
    assert sm.simplify(eqs[0] - (m * L**2 * u.diff(t) + m * g * L * sm.sin(q))) == 0
    # the full first-order form: q' = u, u' = -g/L sin q
    assert is_zero_matrix(ga.rhs() - sm.Matrix([u, -g / L * sm.sin(q)]))
    assert ga.kindiffdict() == {q.diff(t): u}
    # S = 1/2 m a.a keeps the u'-dependent part m L^2 u'^2 / 2 (+ terms free of u')
    S = ga.gibbs_function
    assert sm.simplify(S.diff(u.diff(t), 2) - m * L**2) == 0


@pytest.mark.parametrize("load_form", ["tuple", "object"])
def test_loads_as_tuples_or_objects(load_form):
    N, (q, u), (m, g, L), bodies, loads, kd = _pendulum()
    if load_form == "object":
        loads = [me.Force(point, vec) for point, vec in loads]
    ga = GibbsAppellMethod(N, [q], [u], kd_eqs=kd, bodies=bodies, loads=loads)
    ga.form_equations()
    assert is_zero_matrix(ga.forcing - sm.Matrix([-m * g * L * sm.sin(q)]))
    assert all(isinstance(f, me.Force) for f in ga.loads)
    assert ga.bodies == bodies


def test_pendulum_matches_kanes_method():
    N, (q, u), _, bodies, loads, kd = _pendulum()
    ga = GibbsAppellMethod(N, [q], [u], kd_eqs=kd)
    ga.form_equations(bodies, loads)
    km = me.KanesMethod(N, [q], [u], kd_eqs=kd)
    km.kanes_equations(bodies, loads)
    assert is_zero_matrix(ga.mass_matrix_full - km.mass_matrix_full)
    assert is_zero_matrix(ga.forcing_full - km.forcing_full)


# -- a particle in polar coordinates with a spring ---------------------------------------
def test_particle_polar_spring_closed_form():
    rho, th, ur, uth = me.dynamicsymbols("rho theta u_r u_theta")
    m, k, L0 = sm.symbols("m k L0", positive=True)
    N = me.ReferenceFrame("N")
    A = N.orientnew("A", "Axis", [th, N.z])  # radial frame
    A.set_ang_vel(N, uth * N.z)
    O = me.Point("O")  # noqa: E741 (the textbook name)
    O.set_vel(N, 0)
    P = O.locatenew("P", rho * A.x)
    P.set_vel(N, ur * A.x + rho * uth * A.y)
    loads = [(P, -k * (rho - L0) * A.x)]
    ga = GibbsAppellMethod(N, [rho, th], [ur, uth], kd_eqs=[rho.diff(t) - ur, th.diff(t) - uth])
    ga.form_equations([me.Particle("p", P, m)], loads)
    # m (r'' - r th'^2) = -k (r - L0);  m r^2 th'' + 2 m r r' th' = 0
    assert is_zero_matrix(ga.mass_matrix - sm.diag(m, m * rho**2))
    expected = sm.Matrix([m * rho * uth**2 - k * (rho - L0), -2 * m * rho * ur * uth])
    assert is_zero_matrix(ga.forcing - expected)
    # angular momentum m r^2 th' is conserved: d/dt = m r (r th'' + 2 r' th') = 0
    acc = ga.mass_matrix.LUsolve(ga.forcing)
    dH = sm.diff(m * rho**2 * uth, t).xreplace(
        {ur.diff(t): acc[0], uth.diff(t): acc[1], rho.diff(t): ur}
    )
    assert sm.simplify(dH) == 0


# -- a rigid body in free rotation: Euler's equations ------------------------------------
def _free_body(with_torque: bool):
    q = me.dynamicsymbols("q1:4")
    w = me.dynamicsymbols("w1:4")
    I1, I2, I3, m = sm.symbols("I1 I2 I3 m", positive=True)
    T = sm.symbols("T1:4", real=True)
    N = me.ReferenceFrame("N")
    B = N.orientnew("B", "Body", q, "123")
    w_qdot = B.ang_vel_in(N)  # in q'
    B.set_ang_vel(N, w[0] * B.x + w[1] * B.y + w[2] * B.z)  # body-fixed speeds
    kd = [(B.ang_vel_in(N) - w_qdot).dot(e) for e in (B.x, B.y, B.z)]
    G = me.Point("G")
    G.set_vel(N, 0)
    body = me.RigidBody("body", G, B, m, (me.inertia(B, I1, I2, I3), G))
    loads = [(B, T[0] * B.x + T[1] * B.y + T[2] * B.z)] if with_torque else []
    return N, q, w, (I1, I2, I3), T, kd, body, loads


@pytest.mark.parametrize("with_torque", [False, True], ids=["free", "torque"])
def test_rigid_body_euler_equations(with_torque):
    N, q, w, (I1, I2, I3), T, kd, body, loads = _free_body(with_torque)
    ga = GibbsAppellMethod(N, q, w, kd_eqs=kd)
    ga.form_equations([body], loads)
    w1, w2, w3 = w
    tq = T if with_torque else (0, 0, 0)
    # I1 w1' = (I2 - I3) w2 w3 + T1, and cyclically
    assert is_zero_matrix(ga.mass_matrix - sm.diag(I1, I2, I3))
    expected = sm.Matrix(
        [
            (I2 - I3) * w2 * w3 + tq[0],
            (I3 - I1) * w3 * w1 + tq[1],
            (I1 - I2) * w1 * w2 + tq[2],
        ]
    )
    assert is_zero_matrix(ga.forcing - expected)
    # the generalized forces are the torque's body components
    assert is_zero_matrix(ga.generalized_forces - sm.Matrix(tq))
    # the solved kinematics q' = f(q, w) satisfy the 123 kinematic equations
    qd_map = ga.kindiffdict()
    assert set(qd_map) == {x.diff(t) for x in q}
    for eq in kd:
        assert sm.simplify(eq.xreplace(qd_map)) == 0


def test_rigid_body_gibbs_function_derivatives():
    """dS/dw' = I w' + w x (I w), the rotational Gibbs function's gradient."""
    N, q, w, (I1, I2, I3), _, kd, body, _ = _free_body(False)
    ga = GibbsAppellMethod(N, q, w, kd_eqs=kd)
    ga.form_equations([body])
    S = ga.gibbs_function
    wd = [x.diff(t) for x in w]
    Iw = sm.Matrix([I1 * w[0], I2 * w[1], I3 * w[2]])
    grad = sm.Matrix([I1 * wd[0], I2 * wd[1], I3 * wd[2]]) + sm.Matrix(w).cross(Iw)
    assert is_zero_matrix(sm.Matrix([S.diff(x) for x in wd]) - grad)


def test_rigid_body_energy_is_conserved_numerically(rng):
    """Integrate the engine's Euler equations: kinetic energy and |H| stay constant."""
    from scipy.integrate import solve_ivp

    N, q, w, inertias, _, kd, body, _ = _free_body(False)
    ga = GibbsAppellMethod(N, q, w, kd_eqs=kd)
    ga.form_equations([body])
    acc = ga.mass_matrix.LUsolve(ga.forcing)
    ws = sm.symbols("a b c")
    vals = dict(zip(inertias, (1.0, 2.0, 3.5), strict=True))
    f = sm.lambdify([ws], list(acc.xreplace(dict(zip(w, ws, strict=True))).xreplace(vals)))
    w0 = rng.uniform(-1, 1, 3)
    sol = solve_ivp(lambda _t, y: f(y), (0, 5), w0, rtol=1e-11, atol=1e-12)
    Ivec = np.array([1.0, 2.0, 3.5])
    energy = 0.5 * (Ivec * sol.y.T**2).sum(axis=1)
    momentum = np.linalg.norm(Ivec * sol.y.T, axis=1)
    assert np.ptp(energy) < 1e-8 * energy[0]
    assert np.ptp(momentum) < 1e-8 * momentum[0]
    assert np.ptp(sol.y[0]) > 1e-3  # it did move


# -- the rolling disc, with dependent speeds ----------------------------------------------
def _rolling_disc():
    q = me.dynamicsymbols("q1:6")  # yaw, lean, spin, contact point x, y
    u = me.dynamicsymbols("u1:6")  # u1..u3: w_R in L; u4, u5: contact point velocity
    r, m, g = sm.symbols("r m g", positive=True)
    N = me.ReferenceFrame("N")
    Y = N.orientnew("Y", "Axis", [q[0], N.z])
    L = Y.orientnew("L", "Axis", [q[1], Y.x])
    R = L.orientnew("R", "Axis", [q[2], L.y])
    w_qd = R.ang_vel_in(N)
    R.set_ang_vel(N, u[0] * L.x + u[1] * L.y + u[2] * L.z)
    kd = [(R.ang_vel_in(N) - w_qd).dot(e) for e in L] + [
        q[3].diff(t) - u[3],
        q[4].diff(t) - u[4],
    ]
    origin = me.Point("o")
    origin.set_vel(N, 0)
    C = origin.locatenew("C", q[3] * N.x + q[4] * N.y)
    C.set_vel(N, u[3] * N.x + u[4] * N.y)
    D = C.locatenew("D", r * L.z)
    D.set_vel(N, C.vel(N) + (r * L.z).dt(N))
    # rolling: the disc's material point at C has zero velocity
    v_contact = D.vel(N) + R.ang_vel_in(N).cross(-r * L.z)
    constraints = [v_contact.dot(N.x), v_contact.dot(N.y)]
    disc = me.RigidBody(
        "disc", D, R, m, (me.inertia(L, m * r**2 / 4, m * r**2 / 2, m * r**2 / 4), D)
    )
    loads = [(D, -m * g * N.z)]
    return N, q, u, (r, m, g), kd, constraints, [disc], loads


def _rolling_disc_fixed_contact():
    """The classic textbook form: contact point at rest, three speeds, no constraints."""
    q = me.dynamicsymbols("q1:4")
    u = me.dynamicsymbols("u1:4")
    r, m, g = sm.symbols("r m g", positive=True)
    N = me.ReferenceFrame("N")
    Y = N.orientnew("Y", "Axis", [q[0], N.z])
    L = Y.orientnew("L", "Axis", [q[1], Y.x])
    R = L.orientnew("R", "Axis", [q[2], L.y])
    w_qd = R.ang_vel_in(N)
    R.set_ang_vel(N, u[0] * L.x + u[1] * L.y + u[2] * L.z)
    kd = [(R.ang_vel_in(N) - w_qd).dot(e) for e in L]
    C = me.Point("C")
    C.set_vel(N, 0)
    D = C.locatenew("D", r * L.z)
    D.v2pt_theory(C, N, R)
    disc = me.RigidBody(
        "disc", D, R, m, (me.inertia(L, m * r**2 / 4, m * r**2 / 2, m * r**2 / 4), D)
    )
    km = me.KanesMethod(N, q, u, kd_eqs=kd)
    km.kanes_equations([disc], [(D, -m * g * N.z)])
    return q, u, (r, m, g), km


@pytest.fixture(scope="module")
def rolling_disc():
    N, q, u, consts, kd, cons, bodies, loads = _rolling_disc()
    ga = GibbsAppellMethod(N, q, u[:3], kd_eqs=kd, u_dependent=u[3:], velocity_constraints=cons)
    ga.form_equations(bodies, loads)
    km = me.KanesMethod(N, q, u[:3], kd_eqs=kd, u_dependent=u[3:], velocity_constraints=cons)
    km.kanes_equations(bodies, loads)
    return ga, km, q, u, consts, kd, cons


def _numeric(expr, args, values):
    return np.array(sm.lambdify(args, expr)(*values), dtype=float)


def test_rolling_disc_matches_kanes_method(rolling_disc, rng):
    ga, km, q, u, (r, m, g), kd, cons = rolling_disc
    assert ga.mass_matrix.shape == (5, 5)
    # the independent equations are in q and the independent speeds only
    assert not ga.mass_matrix_independent.has(*u[3:])
    assert not ga.forcing_independent.has(*u[3:])
    qd_map = km.kindiffdict()
    cons_u = sm.Matrix([me.msubs(c, qd_map) for c in cons])
    args = [*q, *u, r, m, g]
    for _ in range(5):
        qv = rng.uniform(-1.2, 1.2, 5)
        uv = rng.uniform(-2, 2, 3)
        consts = [rng.uniform(0.2, 1.5), rng.uniform(0.5, 3), 9.81]
        # dependent speeds from the constraints (linear in u4, u5)
        A = _numeric(cons_u.jacobian(u[3:]), args, [*qv, *uv, 0, 0, *consts])
        b = _numeric(cons_u.xreplace({u[3]: 0, u[4]: 0}), args, [*qv, *uv, 0, 0, *consts])
        udep = np.linalg.solve(A, -b.ravel())
        vals = [*qv, *uv, *udep, *consts]
        a_km = np.linalg.solve(
            _numeric(km.mass_matrix_full, args, vals), _numeric(km.forcing_full, args, vals)
        ).ravel()
        a_ga = np.linalg.solve(
            _numeric(ga.mass_matrix_full, args, vals), _numeric(ga.forcing_full, args, vals)
        ).ravel()
        np.testing.assert_allclose(a_ga, a_km, rtol=1e-9, atol=1e-10)


def test_rolling_disc_matches_fixed_contact_textbook_form(rolling_disc, rng):
    """Independent speeds' accelerations equal those of the fixed-contact formulation."""
    ga, _, q, u, (r, m, g), _, _ = rolling_disc
    q3, u3, (r3, m3, g3), km3 = _rolling_disc_fixed_contact()
    acc_ga = ga.mass_matrix_independent.LUsolve(ga.forcing_independent)
    acc_km3 = km3.mass_matrix.LUsolve(km3.forcing)
    for _ in range(5):
        qv = rng.uniform(-1.2, 1.2, 5)
        uv = rng.uniform(-2, 2, 3)
        consts = [rng.uniform(0.2, 1.5), rng.uniform(0.5, 3), 9.81]
        got = _numeric(acc_ga, [*q, *u[:3], r, m, g], [*qv, *uv, *consts]).ravel()
        want = _numeric(acc_km3, [*q3, *u3, r3, m3, g3], [*qv[:3], *uv, *consts]).ravel()
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-10)


def test_rolling_disc_steady_upright_rolling(rolling_disc):
    """Upright (lean 0), rolling straight at constant spin: an equilibrium motion."""
    ga, _, q, u, consts, _, _ = rolling_disc
    acc = ga.mass_matrix_independent.LUsolve(ga.forcing_independent)
    sub = {q[1]: 0, u[0]: 0, u[2]: 0}
    assert is_zero_matrix(acc.xreplace(sub))


# -- the API -----------------------------------------------------------------------------
def test_dependent_coordinates_are_listed_after_independent_ones():
    N, (q, u), _, bodies, loads, kd = _pendulum()
    z = me.dynamicsymbols("z")
    ga = GibbsAppellMethod(
        N,
        [q],
        [u],
        kd_eqs=[*kd, z.diff(t) - u],
        q_dependent=[z],
        configuration_constraints=[z - q],
    )
    ga.form_equations(bodies, loads)
    assert list(ga.q) == [q, z]
    assert list(ga.u) == [u]
    assert ga.mass_matrix_full.shape == (3, 3)


def _bad_arguments(case, N, q, u, kd):
    args = dict(frame=N, q_ind=[q], u_ind=[u], kd_eqs=kd)
    if case == "kd_count":  # one kinematic equation per coordinate
        args["kd_eqs"] = []
    elif case == "kd_nonlinear":  # not linear in q'
        args["kd_eqs"] = [q.diff(t) ** 2 - u]
    elif case == "no_speed":
        args["u_ind"] = []
    elif case == "constraint_count":  # a velocity constraint but no dependent speed
        args["velocity_constraints"] = [u]
    elif case == "frame":
        args["frame"] = "N"
    elif case == "load":  # neither a Force, a Torque nor a (Point | Frame, Vector)
        args["loads"] = [(1, N.x)]
    return args


@pytest.mark.parametrize(
    "case, error",
    [
        ("kd_count", ValueError),
        ("kd_nonlinear", ValueError),
        ("no_speed", ValueError),
        ("constraint_count", ValueError),
        ("frame", TypeError),
        ("load", TypeError),
    ],
)
def test_bad_arguments_are_refused(case, error):
    N, (q, u), _, _, _, kd = _pendulum()
    with pytest.raises(error):
        GibbsAppellMethod(**_bad_arguments(case, N, q, u, kd))


def test_results_need_form_equations_and_bodies():
    N, (q, u), _, bodies, loads, kd = _pendulum()
    ga = GibbsAppellMethod(N, [q], [u], kd_eqs=kd)
    with pytest.raises(RuntimeError, match="form_equations"):
        _ = ga.mass_matrix
    with pytest.raises(ValueError, match="bodies"):
        ga.form_equations([], loads)
