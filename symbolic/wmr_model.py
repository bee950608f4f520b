"""The paper's differential-drive robot (Fig. 3, Tables 1–2) and its variants.

The robot is built with :class:`symbolic.gibbs_appell.GibbsAppellMethod`:

- coordinates ``x, y, psi`` (pose of O, the axle midpoint) and the wheel angles
  ``theta_R, theta_L``; quasi-velocities ``v_O`` (forward speed of O) and
  ``omega`` (yaw rate, the paper's psi-dot);
- the kinematic equations carry the constraints: no lateral slip of O and
  rolling without slip of each wheel, eq (33);
- the platform is a rigid body of mass ``M`` (the paper's MTot: *all* the mass,
  wheels included) at G, a distance ``l`` ahead of O, with yaw inertia ``I``
  (ITot) about G; each wheel is a massless disk at ``∓d`` beside O with spin
  inertia ``I_w`` about its axle (and, as a variant, ``I_wd`` about a diameter);
- loads: wheel torques ``tau_R, tau_L`` (with their reactions on the platform),
  a friction force ``F_f`` resisting the translation at O, and resisting
  torques ``tau_f`` on each wheel (the two readings of the paper's eq (68)).

With every variant option off, the equations are the paper's (43)–(46).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache

import sympy as sm
import sympy.physics.mechanics as me

from symbolic.gibbs_appell import GibbsAppellMethod

__all__ = [
    "WMRVariant",
    "WMRModel",
    "wmr_model",
    "friction_law",
    "torque_allocation",
    "velocity_dynamics",
]


@dataclass(frozen=True)
class WMRVariant:
    """Physics options of the robot; all off is the paper's robot.

    Attributes
    ----------
    payload : bool
        A point mass ``m_p`` (kg) fixed on the platform at ``(p_x, p_y)`` (m)
        from O in the robot frame (x forward, y to the left).
    caster : bool
        A passive caster, modelled as a point mass ``m_c`` (kg) at ``(c_x, c_y)``
        (m) from O; its swivel is massless and frictionless, so it adds inertia
        and no constraint.
    wheel_diametral_inertia : bool
        Each wheel's own inertia ``I_wd`` (kg m^2) about a diameter, which the
        paper leaves out; it adds to the yaw inertia.
    unequal_wheel_radii : bool
        Separate radii ``r_R`` and ``r_L`` (m) for the right and left wheels
        (the axle stays level; O moves in the plane).
    """

    payload: bool = False
    caster: bool = False
    wheel_diametral_inertia: bool = False
    unequal_wheel_radii: bool = False


@dataclass(frozen=True)
class WMRModel:
    """The derived robot: the method, its results and the symbols it used.

    Attributes
    ----------
    method : GibbsAppellMethod
        The formed method (``mass_matrix``, ``forcing``, ``gibbs_function`` …).
    variant : WMRVariant
        The options the model was built with.
    coordinates : tuple
        ``(x, y, psi, theta_R, theta_L)`` as dynamicsymbols.
    speeds : tuple
        ``(v_O, omega)`` as dynamicsymbols.
    inputs : dict
        Load symbols by name: ``tau_R``, ``tau_L`` (N m), ``F_f`` (N), ``tau_f`` (N m).
    parameters : dict
        Physical parameter symbols by name (``l, d, r, M, I, I_w`` and the
        variant's own ones).
    mass_matrix, forcing : Matrix
        ``mass_matrix * [v_O', omega'] = forcing``, simplified.
    bodies, loads : list
        What the method was given, for re-use with ``KanesMethod``.
    frame : ReferenceFrame
        The inertial frame ``N``; ``body_frame`` is the platform's ``B``.
    """

    method: GibbsAppellMethod
    variant: WMRVariant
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


def wmr_model(variant: WMRVariant = WMRVariant()) -> WMRModel:
    """Derive the robot's equations of motion by the Gibbs–Appell method.

    Parameters
    ----------
    variant : WMRVariant, optional
        Physics options; the default is the paper's robot, eqs (43)–(46).

    Returns
    -------
    WMRModel
        Cached: the same variant is derived once per process.

    Examples
    --------
    >>> m = wmr_model()
    >>> m.mass_matrix
    Matrix([
    [2*I_w/r**2 + M,                            0],
    [             0, I + 2*I_w*d**2/r**2 + M*l**2]])
    """
    if not isinstance(variant, WMRVariant):
        raise TypeError(f"variant must be a WMRVariant, got {variant!r}")
    # Cache on the variant itself: an lru_cache on wmr_model would key
    # wmr_model(), wmr_model(WMRVariant()) and wmr_model(variant=...) apart
    # and derive the same robot up to three times.
    return _derive(variant)


@cache
def _derive(variant: WMRVariant) -> WMRModel:
    t = me.dynamicsymbols._t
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
    O = origin.locatenew("O", x * N.x + y * N.y)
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
    method = GibbsAppellMethod(N, [x, y, psi, th_r, th_l], [v, w], kd_eqs=kd_eqs)
    method.form_equations(bodies, loads)
    # Immutable: the model is cached and shared by every block built from it.
    mass = sm.ImmutableMatrix(sm.simplify(method.mass_matrix))
    forcing = sm.ImmutableMatrix(sm.simplify(method.forcing))

    plain = sm.symbols("x y psi v psidot", real=True)
    plain_map = dict(zip((x, y, psi, v, w), plain))
    return WMRModel(
        method=method,
        variant=variant,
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
    the controller's nominal model) are written ``x' = f(x) + h(x) U``.
    Cached per variant (immutable matrices).

    Returns
    -------
    f : Matrix (2)
    h : Matrix (2 x 2)
    x : tuple of Symbol
        ``(v, psidot)``, the plain symbols of :meth:`WMRModel.state_symbols`.
    """
    return _velocity_dynamics(model.variant)


@cache
def _velocity_dynamics(variant: WMRVariant) -> tuple[sm.Matrix, sm.Matrix, tuple]:
    model = wmr_model(variant)
    allocation, (u1, u2) = torque_allocation()
    tau_r, tau_l = allocation * sm.Matrix([u1, u2])
    tau = model.inputs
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
        tuple(model.state_symbols()[3:]),
    )
