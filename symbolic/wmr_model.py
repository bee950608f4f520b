"""The differential-drive robot's equations of motion, from a description.

:func:`wmr_model` derives the robot of a :class:`symbolic.robot.Robot`
description (or of a :class:`WMRVariant` of the paper's robot, Fig. 3,
Tables 1–2) with :class:`symbolic.gibbs_appell.GibbsAppellMethod`:

- coordinates ``x, y, psi`` (pose of O, the midpoint of the driven wheels'
  contact points; for the paper's robot the point below the axle midpoint,
  which moves alike) and the wheel angles ``theta_R, theta_L``;
  quasi-velocities ``v_O`` (forward speed of O) and ``omega`` (yaw rate, the
  paper's psi-dot);
- the kinematic equations carry the constraints: no lateral slip of O and
  rolling without slip of each wheel, ``theta' = (v_O -/+ y_wheel omega)/r``
  (eq (33));
- every body fixed to the platform (platform, payload, sensors, lumped
  casters) is a rigid body at its centre of mass with its yaw inertia; each
  wheel is a rigid body at its centre spinning about its own axle, with its
  inertia averaged over a turn (exact for a wheel symmetric about its axle);
- loads: wheel torques ``tau_R, tau_L`` about the axles (with their reactions
  on the platform), a friction force ``F_f`` resisting the translation at O,
  resisting torques ``tau_f`` on each wheel (the two readings of the paper's
  eq (68)), and the description's own wheel friction and force at O.

The paper's robot is a platform of mass ``M`` (the paper's MTot: *all* the
mass, wheels included) at G, a distance ``l`` ahead of O, with yaw inertia
``I`` (ITot) about G, and massless wheels at ``∓d`` beside O with spin inertia
``I_w`` (and, as a variant, ``I_wd`` about a diameter). With every variant
option off, the equations are the paper's (43)–(46).

:func:`explicit_dynamics` is the general route for any other mechanism formed
with ``GibbsAppellMethod`` or ``KanesMethod`` (``docs/robots.md``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import cache

import sympy as sm
import sympy.physics.mechanics as me

from symbolic.gibbs_appell import GibbsAppellMethod
from symbolic.robot import Robot, WMRVariant

__all__ = [
    "WMRVariant",
    "WMRModel",
    "ExplicitDynamics",
    "wmr_model",
    "explicit_dynamics",
    "friction_law",
    "torque_allocation",
    "velocity_dynamics",
]


@dataclass(frozen=True)
class WMRModel:
    """The derived robot: the method, its results and the symbols it used.

    Attributes
    ----------
    method : GibbsAppellMethod
        The formed method (``mass_matrix``, ``forcing``, ``gibbs_function`` …).
    variant : WMRVariant or None
        The options the model was built with; ``None`` for a model derived
        from a :class:`~symbolic.robot.Robot` given directly.
    coordinates : tuple
        ``(x, y, psi, theta_R, theta_L)`` as dynamicsymbols.
    speeds : tuple
        ``(v_O, omega)`` as dynamicsymbols.
    inputs : dict
        Load symbols by name: ``tau_R``, ``tau_L`` (N m), ``F_f`` (N), ``tau_f`` (N m).
    parameters : dict
        Physical parameter symbols by name (``l, d, r, M, I, I_w`` and the
        variant's own ones; per body for a general robot, see
        :func:`symbolic.robot.default_symbols`).
    mass_matrix, forcing : Matrix
        ``mass_matrix * [v_O', omega'] = forcing``, simplified.
    bodies, loads : list
        What the method was given, for re-use with ``KanesMethod``.
    frame : ReferenceFrame
        The inertial frame ``N``; ``body_frame`` is the platform's ``B``.
    description : Robot
        The description the model was derived from (the cache key).
    parameter_defaults : dict
        Parameter name to its value in the description (SI units).
    parameter_info : dict
        Parameter name to ``(unit, doc)``.
    mass_properties : tuple of str
        The parameters a mass-property uncertainty event scales (masses and
        inertias; for the paper's robot and variants ``M, I, I_w, I_wd`` as
        the plant block has always done).
    """

    method: GibbsAppellMethod
    variant: WMRVariant | None
    coordinates: tuple
    speeds: tuple
    inputs: dict
    parameters: dict
    mass_matrix: sm.Matrix
    forcing: sm.Matrix
    bodies: list
    loads: list
    kd_eqs: list
    frame: me.ReferenceFrame
    body_frame: me.ReferenceFrame
    extra: dict = field(default_factory=dict)
    description: Robot | None = None
    parameter_defaults: dict = field(default_factory=dict)
    parameter_info: dict = field(default_factory=dict)
    mass_properties: tuple = ()

    @property
    def pose_rates(self) -> sm.Matrix:
        """``[x', y', psi']`` in terms of the pose and the speeds."""
        kd = self.method.kindiffdict()
        return sm.Matrix([kd[q.diff(me.dynamicsymbols._t)] for q in self.coordinates[:3]])

    @property
    def accelerations(self) -> sm.Matrix:
        """``[v_O', omega']`` solved from the equations of motion."""
        return _solve(self.mass_matrix, self.forcing)

    def state_symbols(self) -> tuple:
        """Plain symbols standing for ``(x, y, psi, v, psidot)`` in generated code."""
        return tuple(self.extra["plain_state"])

    def to_plain(self, expr):
        """Replace the time-dependent state by the plain symbols of :meth:`state_symbols`."""
        return me.msubs(expr, self.extra["plain_map"])


def _solve(mass: sm.Matrix, forcing: sm.Matrix) -> sm.Matrix:
    if mass.is_diagonal():
        return sm.Matrix([forcing[i] / mass[i, i] for i in range(mass.rows)])
    # Cramer's rule keeps the 2 x 2 solve compact; cse in code generation
    # removes the repeated determinant.
    return (mass.adjugate() * forcing) / mass.det()


def wmr_model(
    description: WMRVariant | Robot = WMRVariant(), *, variant: WMRVariant | None = None
) -> WMRModel:
    """Derive the robot's equations of motion by the Gibbs–Appell method.

    Parameters
    ----------
    description : WMRVariant or Robot, optional
        Physics options of the paper's robot (the default is the paper's
        robot, eqs (43)–(46)) or any differential-drive robot description.
    variant : WMRVariant, optional
        The older keyword for ``description``.

    Returns
    -------
    WMRModel
        Cached: the same description is derived once per process.

    Examples
    --------
    >>> m = wmr_model()
    >>> m.mass_matrix
    Matrix([
    [2*I_w/r**2 + M,                            0],
    [             0, I + 2*I_w*d**2/r**2 + M*l**2]])
    >>> from symbolic.robot import paper_robot
    >>> wmr_model(paper_robot()).parameter_defaults["M"]
    6.64
    """
    if variant is not None:
        if description != WMRVariant():
            raise TypeError("give the description once: positionally or as variant=")
        description = variant
    # Cache on the description itself: an lru_cache on wmr_model would key
    # wmr_model(), wmr_model(WMRVariant()) and wmr_model(variant=...) apart
    # and derive the same robot up to three times.
    if isinstance(description, WMRVariant):
        return _from_variant(description)
    if isinstance(description, Robot):
        return _derive(description)
    raise TypeError(f"description must be a WMRVariant or a Robot, got {description!r}")


@cache
def _from_variant(variant: WMRVariant) -> WMRModel:
    return replace(_derive(Robot.from_variant(variant)), variant=variant)


def _number(value: float) -> sm.Expr:
    """An exact integer where the float is one (0, 1 …), else the float itself."""
    if float(value).is_integer():
        return sm.Integer(int(value))
    return sm.Float(value)


def _axle_frame(B: me.ReferenceFrame, axle: tuple, side: str) -> me.ReferenceFrame:
    """``B`` itself for an axle along ``B.y``, else a frame fixed in ``B`` whose
    ``y`` is the axle (the numbers of the description, exactly)."""
    if tuple(axle) == (0.0, 1.0, 0.0):
        return B
    import numpy as np

    a = np.array(axle)
    e1 = np.array([1.0, 0.0, 0.0]) - a[0] * a
    e1 /= np.linalg.norm(e1)
    e3 = np.cross(e1, a)
    A = me.ReferenceFrame(f"A{side}")
    # rows: A's unit vectors in B
    A.orient_explicit(B, sm.Matrix([[_number(c) for c in row] for row in (e1, a, e3)]).T)
    A.set_ang_vel(B, 0)
    return A


@cache
def _derive(robot: Robot) -> WMRModel:
    t = me.dynamicsymbols._t
    x, y, psi, th_r, th_l = me.dynamicsymbols("x y psi theta_R theta_L")
    v, w = me.dynamicsymbols("v_O omega")
    tau_r, tau_l, f_f, tau_f = sm.symbols("tau_R tau_L F_f tau_f", real=True)

    values = robot.quantities()
    params: dict = {}
    by_key: dict = {}
    info: dict = {}
    defaults: dict = {}
    scaled: list = []
    for s in robot.parameter_symbols():
        if s.name not in params:
            params[s.name] = sm.Symbol(s.name, **{s.assumption: True})
            info[s.name] = (s.unit, s.doc)
            defaults[s.name] = float(values[s.key])
            if s.mass_property:
                scaled.append(s.name)
        by_key[s.key] = params[s.name]

    def q(key: str) -> sm.Expr:
        return by_key[key] if key in by_key else _number(values[key])

    N = me.ReferenceFrame("N")
    B = N.orientnew("B", "Axis", [psi, N.z])
    B.set_ang_vel(N, w * B.z)
    origin = me.Point("N_o")
    origin.set_vel(N, 0)
    O = origin.locatenew("O", x * N.x + y * N.y)
    O.set_vel(N, v * B.x)

    d = q("half_track")
    bodies: list = []
    for body in robot.rigid_bodies():
        key = "platform" if body is robot.platform else body.name
        mass, izz = q(f"{key}.mass"), q(f"{key}.izz")
        point = O.locatenew(f"G_{key}", q(f"{key}.com_x") * B.x + q(f"{key}.com_y") * B.y)
        point.v2pt_theory(O, N, B)
        if izz == 0:
            bodies.append(me.Particle(key, point, mass))
        else:
            bodies.append(me.RigidBody(key, point, B, mass, (me.inertia(B, 0, 0, izz), point)))

    wheel_frames, axles, rates = [], [], []
    kd_eqs = [x.diff(t) - v * sm.cos(psi), y.diff(t) - v * sm.sin(psi), psi.diff(t) - w]
    for side, angle, wheel, offset in (
        ("R", th_r, robot.right_wheel, -d),
        ("L", th_l, robot.left_wheel, d),
    ):
        # The axle frame A (fixed in B, A.y along the axle as described) and
        # the wheel frame W turning about A.y, however the axle tilts.
        axle_frame = _axle_frame(B, wheel.axle, side)
        a = axle_frame.y
        frame = axle_frame.orientnew(f"W{side}", "Axis", [angle, a])
        centre = O.locatenew(f"C{side}", _number(wheel.centre[0]) * B.x + offset * B.y)
        centre.v2pt_theory(O, N, B)
        spin, diam = q(f"wheel_{side}.spin"), q(f"wheel_{side}.diametral")
        # averaged over a turn, the inertia is symmetric about the axle: the
        # same dyadic in A and in W, and written in A no wheel angle appears
        inertia = me.inertia(axle_frame, diam, spin, diam)
        mass = q(f"wheel_{side}.mass")
        hub = centre
        if wheel.axial_offset != 0:  # a centre of mass off the wheel's plane, on its axle
            hub = centre.locatenew(f"H{side}", _number(wheel.axial_offset) * a)
            hub.v2pt_theory(O, N, B)
        bodies.append(me.RigidBody(f"wheel_{side}", hub, frame, mass, (inertia, hub)))
        # rolling without slip: the centre's forward speed is r theta'
        rate = (v - offset * w) / q(f"wheel_{side}.radius")
        kd_eqs.append(angle.diff(t) - rate)
        wheel_frames.append(frame)
        axles.append(a)
        rates.append(rate)

    loads: list = []
    for side, frame, a, tau, rate in zip("RL", wheel_frames, axles, (tau_r, tau_l), rates):
        resist = tau_f + q(f"wheel_{side}.viscous") * rate
        coulomb = q(f"wheel_{side}.coulomb")
        if coulomb != 0:
            from symbolic.functions import sat

            resist += coulomb * sat(rate, q("loads.coulomb_speed"))
        loads += [(frame, (tau - resist) * a), (B, -(tau - resist) * a)]
    loads.append((O, (q("loads.force_x") - f_f) * B.x))

    method = GibbsAppellMethod(N, [x, y, psi, th_r, th_l], [v, w], kd_eqs=kd_eqs)
    method.form_equations(bodies, loads)
    # Immutable: the model is cached and shared by every block built from it.
    # The shipped descriptions are simplified (the paper's forms, eqs (44),
    # (46)); a general one (per-body parameters, floats from a file) is only
    # expanded: simplify takes tens of seconds there and shortens nothing.
    tidy = sm.simplify if robot.symbols else sm.expand
    mass = sm.ImmutableMatrix(method.mass_matrix.applyfunc(tidy))
    forcing = sm.ImmutableMatrix(method.forcing.applyfunc(tidy))

    plain = sm.symbols("x y psi v psidot", real=True)
    plain_map = dict(zip((x, y, psi, v, w), plain))
    return WMRModel(
        method=method,
        variant=None,
        coordinates=(x, y, psi, th_r, th_l),
        speeds=(v, w),
        inputs={"tau_R": tau_r, "tau_L": tau_l, "F_f": f_f, "tau_f": tau_f},
        parameters=params,
        mass_matrix=mass,
        forcing=forcing,
        bodies=bodies,
        loads=loads,
        kd_eqs=kd_eqs,
        frame=N,
        body_frame=B,
        extra={"plain_state": plain, "plain_map": plain_map},
        description=robot,
        parameter_defaults=defaults,
        parameter_info=info,
        mass_properties=tuple(scaled),
    )


# -- the general route ------------------------------------------------------------
@dataclass(frozen=True)
class ExplicitDynamics:
    """Explicit first-order rates ``x' = rates(x, u; p)`` in plain symbols.

    Attributes
    ----------
    rates : ImmutableMatrix
        One rate per state, in the order of ``states``.
    states, inputs, parameters : tuple of Symbol
        Plain (time-free) symbols; ``parameters`` are the remaining free
        symbols, sorted by name.
    """

    rates: sm.ImmutableMatrix
    states: tuple
    inputs: tuple
    parameters: tuple

    def names(self) -> dict:
        """``{"states": [...], "inputs": [...], "parameters": [...]}`` as strings."""
        return {k: [s.name for s in getattr(self, k)] for k in ("states", "inputs", "parameters")}

    def lambdify(self):
        """A NumPy function ``f(x, u, p) -> x'`` (arrays in the orders of the symbols)."""
        fn = sm.lambdify([self.states, self.inputs, self.parameters], list(self.rates), "numpy")

        def rates(x, u, p):
            import numpy as np

            return np.array(fn(tuple(x), tuple(u), tuple(p)), dtype=float)

        return rates


def _named(items, what: str) -> dict:
    if items is None:
        return {}
    if isinstance(items, Mapping):
        return {str(k): v for k, v in items.items()}
    out = {}
    for item in items:
        name = item.func.__name__ if isinstance(item, sm.core.function.AppliedUndef) else None
        name = name or getattr(item, "name", None)
        if name is None:
            raise TypeError(f"{what}: {item!r} is neither a symbol nor a dynamicsymbol")
        out[name] = item
    return out


def explicit_dynamics(
    method,
    states: Sequence | Mapping | None = None,
    inputs: Sequence | Mapping = (),
    *,
    tidy=sm.cancel,
) -> ExplicitDynamics:
    """The explicit first-order rates of a formed ``GibbsAppellMethod`` or ``KanesMethod``.

    The coordinate rates come from the kinematic equations
    (``kindiffdict``), the speed rates from solving
    ``mass_matrix u' = forcing``; every time-dependent symbol is replaced by
    a plain one of the same name (or of the name given).

    Parameters
    ----------
    method : GibbsAppellMethod or KanesMethod
        With its equations formed (``form_equations`` / ``kanes_equations``).
    states : sequence or mapping, optional
        The coordinates and speeds to keep, in order (a mapping gives each
        its plain name); default all of ``method.q`` then ``method.u``. A
        coordinate the rates do not depend on (a wheel angle) may be left out.
    inputs : sequence or mapping, optional
        Input symbols or dynamicsymbols (forces, torques).
    tidy : callable, optional
        Applied to each rate (default ``sympy.cancel``; ``sympy.simplify``
        for small systems, ``lambda e: e`` for none).

    Returns
    -------
    ExplicitDynamics

    Raises
    ------
    ValueError
        A state that is neither a coordinate nor a speed of the method, or a
        rate that depends on a time-dependent symbol outside ``states`` and
        ``inputs`` (named in the message).

    Examples
    --------
    >>> import sympy as sm, sympy.physics.mechanics as me
    >>> q, u = me.dynamicsymbols('q u')
    >>> m, k = sm.symbols('m k', positive=True)
    >>> N = me.ReferenceFrame('N'); O = me.Point('O'); O.set_vel(N, 0)
    >>> P = O.locatenew('P', q * N.x); P.set_vel(N, u * N.x)
    >>> km = me.KanesMethod(N, [q], [u], kd_eqs=[q.diff() - u])
    >>> _ = km.kanes_equations([me.Particle('p', P, m)], [(P, -k * q * N.x)])
    >>> explicit_dynamics(km).rates.T
    Matrix([[u, -k*q/m]])
    """
    t = me.dynamicsymbols._t
    qs, us = list(method.q), list(method.u)
    kd = method.kindiffdict()
    chosen = _named(states, "states") or _named([*qs, *us], "states")
    ins = _named(inputs, "inputs")
    undef = sm.core.function.AppliedUndef
    plain = {name: sm.Symbol(name, real=True) for name in chosen}
    # a time-dependent input becomes a plain symbol; a plain one stays itself
    in_syms = {n: sm.Symbol(n, real=True) if isinstance(s, undef) else s for n, s in ins.items()}
    mass = sm.Matrix(method.mass_matrix)
    forcing = sm.Matrix(method.forcing).xreplace(kd)
    udot = _solve(mass, forcing) if mass.shape == (2, 2) else mass.LUsolve(forcing)
    by_u = dict(zip(us, udot))
    rates = []
    for name, s in chosen.items():
        if s.diff(t) in kd:
            rates.append(kd[s.diff(t)])
        elif s in by_u:
            rates.append(by_u[s])
        else:
            raise ValueError(f"states: {name} = {s!r} is neither a coordinate nor a speed")
    mapping = {s: plain[n] for n, s in chosen.items()}
    mapping.update({s: in_syms[n] for n, s in ins.items() if isinstance(s, undef)})
    out = me.msubs(sm.Matrix(rates), mapping)
    left = out.atoms(undef)
    if left:
        names = ", ".join(sorted(str(f) for f in left))
        raise ValueError(f"the rates depend on {names}, not among the states or inputs")
    out = out.applyfunc(tidy)
    used = set(plain.values()) | set(in_syms.values()) | {t}
    params = sorted(out.free_symbols - used, key=lambda s: s.name)
    return ExplicitDynamics(
        rates=sm.ImmutableMatrix(out),
        states=tuple(plain[n] for n in chosen),
        inputs=tuple(in_syms.values()),
        parameters=tuple(params),
    )


def friction_law() -> tuple[sm.Expr, dict]:
    """The translational friction of eq (68), ``d1 = F_C sgn(v_O) + B v_O``.

    ``sgn`` is regularised as ``sat(v_O / v_eps)``: below ``v_eps`` (m/s) the
    Coulomb part is linear in the speed, so the integrator never meets the
    jump of ``sgn`` at zero speed (a deliberate, documented boundary layer).

    Returns
    -------
    expr : Expr
        ``d1`` in N (as a force at O) or N m (as a torque on each wheel).
    symbols : dict
        ``v`` (m/s), ``F_C``, ``B``, ``v_eps``.
    """
    from symbolic.functions import sat

    v, f_c, b, v_eps = sm.symbols("v F_C B v_eps", real=True)
    return f_c * sat(v, v_eps) + b * v, {"v": v, "F_C": f_c, "B": b, "v_eps": v_eps}


def torque_allocation() -> tuple[sm.Matrix, tuple]:
    """The wheel torques from the paper's inputs ``U1 = tau_R + tau_L``,
    ``U2 = tau_R - tau_L`` (Section 3.2.2): ``[tau_R, tau_L] = A [U1, U2]``.

    Returns
    -------
    A : Matrix (2 x 2)
    symbols : tuple
        ``(U1, U2)``.
    """
    u1, u2 = sm.symbols("U1 U2", real=True)
    sums = sm.Matrix([[1, 1], [1, -1]])  # [U1, U2] = sums [tau_R, tau_L]
    return sums.inv(), (u1, u2)


def velocity_dynamics(model: WMRModel) -> tuple[sm.Matrix, sm.Matrix, tuple]:
    """The dynamic loop in the control-affine form (2), eqs (64)–(67).

    With ``x = (v, psidot)`` and the inputs ``U1 = tau_R + tau_L``,
    ``U2 = tau_R - tau_L``, the model's accelerations (friction set to zero:
    the controller's nominal model) are written ``x' = f(x) + h(x) U``. The
    description's own wheel friction and force at O stay in ``f``.
    Cached per description (immutable matrices). For a description with
    per-body parameters (no :attr:`~symbolic.robot.Robot.symbols`) ``f`` and
    ``h`` are left as ``adj(M) (...) / det(M)``, unsimplified.

    Returns
    -------
    f : Matrix (2)
    h : Matrix (2 x 2)
    x : tuple of Symbol
        ``(v, psidot)``, the plain symbols of :meth:`WMRModel.state_symbols`.
    """
    if not isinstance(model, WMRModel) or model.description is None:
        raise TypeError(f"model must be a WMRModel from wmr_model(), got {model!r}")
    return _velocity_dynamics(model.description)


@cache
def _velocity_dynamics(robot: Robot) -> tuple[sm.Matrix, sm.Matrix, tuple]:
    model = _derive(robot)
    allocation, (u1, u2) = torque_allocation()
    tau = model.inputs
    plain_x = tuple(model.state_symbols()[3:])
    if not robot.symbols:
        # A general description (per-body parameters, numbers from a file):
        # cancel on its rational functions takes minutes, so f and h are
        # written from the mass matrix's adjugate and determinant as they
        # stand (M^-1 = adj M / det M); cse in code generation shares det M.
        mass = model.to_plain(model.mass_matrix)
        forcing = model.to_plain(model.forcing).xreplace({tau["F_f"]: 0, tau["tau_f"]: 0})
        torques = [tau["tau_R"], tau["tau_L"]]
        b_tau = forcing.jacobian(torques)
        free = forcing.xreplace(dict.fromkeys(torques, 0))
        adj, det = mass.adjugate(), sm.factor_terms(mass.det())
        f = (adj * free) / det
        h = (adj * b_tau * allocation) / det
        return sm.ImmutableMatrix(f), sm.ImmutableMatrix(h), plain_x
    tau_r, tau_l = allocation * sm.Matrix([u1, u2])
    accel = model.to_plain(model.accelerations).xreplace(
        {tau["tau_R"]: tau_r, tau["tau_L"]: tau_l, tau["F_f"]: 0, tau["tau_f"]: 0}
    )
    # The paper's robot (diagonal mass matrix) simplifies to eqs (66)-(67) at
    # once; a variant's full simplify takes many seconds and buys nothing
    # (the generated code eliminates common subexpressions), so only its
    # rational functions are put over common denominators.
    tidy = sm.simplify if model.mass_matrix.is_diagonal() else sm.cancel
    accel = accel.applyfunc(tidy)
    h = accel.jacobian([u1, u2]).applyfunc(tidy)
    f = accel.xreplace({u1: 0, u2: 0}).applyfunc(tidy)
    return (
        sm.ImmutableMatrix(f),
        sm.ImmutableMatrix(h),
        plain_x,
    )
