"""Gibbs–Appell (Appell's) equations of motion on ``sympy.physics.mechanics``.

SymPy ships Kane's and Lagrange's methods but no Gibbs–Appell method. This
module adds one with the interface of :class:`sympy.physics.mechanics.KanesMethod`
(and of the abstract ``_Methods``: ``q``, ``u``, ``bodies``, ``loads``,
``mass_matrix``, ``forcing``, ``mass_matrix_full``, ``forcing_full``, ``rhs``), so
that a SymPy user can swap one for the other and compare.

The method forms the Gibbs function (the "energy of accelerations") of every
body, keeping every term that depends on the quasi-accelerations,

.. math::

    S = \\tfrac12 m\\, a_G\\cdot a_G
        + \\tfrac12 \\alpha\\cdot(I_G\\cdot\\alpha)
        + \\alpha\\cdot(\\omega\\times(I_G\\cdot\\omega)),

(a particle contributes only the first term), takes the generalized forces from
the power of the loads, :math:`Q_r = \\partial P/\\partial u_r`, and writes
Appell's equations :math:`\\partial S/\\partial \\dot u_r = Q_r` for the
independent quasi-velocities :math:`u_r` (the paper's eqs (35)–(42)).
"""

from __future__ import annotations

from collections.abc import Sequence

import sympy as sm
import sympy.physics.mechanics as me
from sympy.physics.mechanics.method import _Methods
from sympy.physics.vector import Vector

__all__ = ["GibbsAppellMethod"]


def _column(items) -> sm.Matrix:
    """A column Matrix of ``items`` (an empty one is 0 x 1)."""
    items = list(items or [])
    return sm.Matrix(items) if items else sm.zeros(0, 1)


def _as_load(load) -> me.Force | me.Torque:
    """Return a SymPy load object from a ``Force``, ``Torque`` or 2-tuple."""
    if isinstance(load, (me.Force, me.Torque)):
        return load
    if isinstance(load, tuple) and len(load) == 2:
        location, vector = load
        if isinstance(location, me.Point):
            return me.Force(location, vector)
        if isinstance(location, me.ReferenceFrame):
            return me.Torque(location, vector)
    raise TypeError(
        f"load {load!r} must be a Force, a Torque or a (Point | ReferenceFrame, Vector) tuple"
    )


class GibbsAppellMethod(_Methods):
    """Equations of motion by the Gibbs–Appell method.

    Parameters
    ----------
    frame : ReferenceFrame
        The inertial (Newtonian) reference frame.
    q_ind : sequence of dynamicsymbols
        Independent generalized coordinates.
    u_ind : sequence of dynamicsymbols
        Independent quasi-velocities (generalized speeds).
    kd_eqs : sequence of expressions
        Kinematic differential equations, one per coordinate, linear in the
        coordinate derivatives (``q' - f(q, u) = 0``). With fewer speeds than
        coordinates they carry nonholonomic constraints, as in the paper's
        wheeled robot (eq (33)).
    q_dependent : sequence of dynamicsymbols, optional
        Dependent coordinates (listed after ``q_ind`` in :attr:`q`).
    configuration_constraints : sequence of expressions, optional
        Holonomic constraints among the coordinates; stored for reference,
        the equations are written for the independent speeds.
    u_dependent : sequence of dynamicsymbols, optional
        Dependent quasi-velocities, eliminated through ``velocity_constraints``.
    velocity_constraints : sequence of expressions, optional
        Nonholonomic constraints, linear in the speeds, one per dependent speed.
    bodies : sequence of RigidBody or Particle, optional
        May also be given to :meth:`form_equations`.
    loads : sequence of Force, Torque or tuples, optional
        ``(Point, Vector)`` forces and ``(ReferenceFrame, Vector)`` torques.

    Examples
    --------
    A particle on a line with a spring, ``m u' = -k q``:

    >>> import sympy as sm, sympy.physics.mechanics as me
    >>> q, u = me.dynamicsymbols('q u')
    >>> m, k = sm.symbols('m k', positive=True)
    >>> N = me.ReferenceFrame('N'); O = me.Point('O'); O.set_vel(N, 0)
    >>> P = O.locatenew('P', q * N.x); P.set_vel(N, u * N.x)
    >>> ga = GibbsAppellMethod(N, [q], [u], kd_eqs=[q.diff() - u])
    >>> _ = ga.form_equations([me.Particle('p', P, m)], [(P, -k * q * N.x)])
    >>> ga.mass_matrix, ga.forcing
    (Matrix([[m]]), Matrix([[-k*q(t)]]))
    """

    def __init__(
        self,
        frame: me.ReferenceFrame,
        q_ind: Sequence,
        u_ind: Sequence,
        kd_eqs: Sequence,
        q_dependent: Sequence | None = None,
        configuration_constraints: Sequence | None = None,
        u_dependent: Sequence | None = None,
        velocity_constraints: Sequence | None = None,
        bodies: Sequence | None = None,
        loads: Sequence | None = None,
    ) -> None:
        if not isinstance(frame, me.ReferenceFrame):
            raise TypeError(f"frame must be a ReferenceFrame, got {frame!r}")
        self._inertial = frame
        self._q_ind = _column(q_ind)
        self._q_dep = _column(q_dependent)
        self._u_ind = _column(u_ind)
        self._u_dep = _column(u_dependent)
        self._q = _column([*self._q_ind, *self._q_dep])
        self._u = _column([*self._u_ind, *self._u_dep])
        if len(self._u_ind) == 0:
            raise ValueError("u_ind must hold at least one quasi-velocity")
        self._config_constraints = sm.Matrix(list(configuration_constraints or []))
        self._init_kinematics(list(kd_eqs))
        self._init_velocity_constraints(list(velocity_constraints or []))
        self._bodies = list(bodies) if bodies is not None else None
        self._loads = [_as_load(f) for f in loads] if loads is not None else None
        self._gibbs = None

    # -- set-up ------------------------------------------------------------------
    def _init_kinematics(self, kd_eqs: list) -> None:
        if len(kd_eqs) != len(self._q):
            raise ValueError(
                f"kd_eqs: need one kinematic differential equation per coordinate "
                f"({len(self._q)}), got {len(kd_eqs)}"
            )
        qdot = self._q.diff(me.dynamicsymbols._t)
        kd = sm.Matrix(kd_eqs)
        k_kqdot = kd.jacobian(qdot)
        if k_kqdot.has(*qdot):
            raise ValueError("kd_eqs must be linear in the coordinate derivatives")
        f_k = kd.xreplace({qd: 0 for qd in qdot})
        self._k_kqdot = k_kqdot
        self._f_kin = -f_k  # k_kqdot q' = f_kin(q, u)
        solved = k_kqdot.LUsolve(-f_k)
        self._qdot_u_map = dict(zip(qdot, [sm.simplify(e) for e in solved]))

    def _init_velocity_constraints(self, constraints: list) -> None:
        if len(constraints) != len(self._u_dep):
            raise ValueError(
                f"velocity_constraints: need one per dependent speed "
                f"({len(self._u_dep)}), got {len(constraints)}"
            )
        self._udep_map: dict = {}
        self._udotdep_map: dict = {}
        if not constraints:
            return
        cons = sm.Matrix(constraints).xreplace(self._qdot_u_map)
        a_dep = cons.jacobian(self._u_dep)
        rest = cons.xreplace({ud: 0 for ud in self._u_dep})
        u_dep_expr = a_dep.LUsolve(-rest)
        self._udep_map = dict(zip(self._u_dep, [sm.simplify(e) for e in u_dep_expr]))
        t = me.dynamicsymbols._t
        udot_dep = [self._to_independent(e.diff(t)) for e in u_dep_expr]
        self._udotdep_map = dict(zip(self._u_dep.diff(t), udot_dep))

    def _to_independent(self, expr):
        """Express ``expr`` in q, independent u and u' (no q', no dependent u)."""
        qdot_ind = {k: v.xreplace(self._udep_map) for k, v in self._qdot_u_map.items()}
        expr = expr.xreplace(self._udotdep_map) if self._udotdep_map else expr
        expr = expr.xreplace(qdot_ind)
        return expr.xreplace(self._udep_map) if self._udep_map else expr

    def _vec_to_independent(self, vec: Vector) -> Vector:
        if vec == 0:
            return Vector(0)
        return Vector([(self._to_independent(m), f) for m, f in vec.args])

    # -- the method ----------------------------------------------------------------
    def _gibbs_function_of(self, body) -> sm.Expr:
        N = self._inertial
        vel = self._vec_to_independent(body.masscenter.vel(N))
        acc = self._vec_to_independent(vel.dt(N))
        s = sm.S.Half * body.mass * acc.dot(acc)
        if isinstance(body, me.RigidBody):
            inertia = body.central_inertia
            omega = self._vec_to_independent(body.frame.ang_vel_in(N))
            alpha = self._vec_to_independent(omega.dt(N))
            s += sm.S.Half * alpha.dot(inertia.dot(alpha))
            s += alpha.dot(omega.cross(inertia.dot(omega)))
        return s

    def _power_of_loads(self) -> sm.Expr:
        N = self._inertial
        power = sm.S.Zero
        for load in self._loads:
            if isinstance(load, me.Force):
                vel = load.location.vel(N)
            else:
                vel = load.location.ang_vel_in(N)
            power += self._to_independent(load.vector.dot(vel))
        return power

    def form_equations(self, bodies: Sequence | None = None, loads: Sequence | None = None):
        """Form Appell's equations ``dS/du'_r - Q_r = 0``.

        Parameters
        ----------
        bodies : sequence of RigidBody or Particle, optional
            Overrides the bodies given at construction.
        loads : sequence of loads, optional
            Overrides the loads given at construction.

        Returns
        -------
        Matrix
            The left-hand sides, one per independent quasi-velocity.
        """
        if bodies is not None:
            self._bodies = list(bodies)
        if loads is not None:
            self._loads = [_as_load(f) for f in loads]
        if not self._bodies:
            raise ValueError("bodies: give at least one RigidBody or Particle")
        if self._loads is None:
            self._loads = []
        t = me.dynamicsymbols._t
        udot = self._u_ind.diff(t)
        gibbs = sum((self._gibbs_function_of(b) for b in self._bodies), sm.S.Zero)
        power = self._power_of_loads()
        dummies = sm.Matrix([sm.Dummy(f"ud{i}") for i in range(len(udot))])
        gibbs_d = gibbs.xreplace(dict(zip(udot, dummies)))
        dS = sm.Matrix([gibbs_d.diff(d) for d in dummies])
        self._gibbs = gibbs
        self._generalized_forces = sm.Matrix([power.diff(u) for u in self._u_ind])
        self._mass_ind = dS.jacobian(dummies)
        self._forcing_ind = self._generalized_forces - dS.xreplace({d: 0 for d in dummies})
        self._appell = (dS - self._generalized_forces).xreplace(dict(zip(dummies, udot)))
        return self._appell

    def _check_formed(self) -> None:
        if self._gibbs is None:
            raise RuntimeError("call form_equations() first")

    # -- results (KanesMethod-style interface) -----------------------------------
    @property
    def gibbs_function(self) -> sm.Expr:
        """Gibbs function S of all bodies, in q, independent u and u'."""
        self._check_formed()
        return self._gibbs

    @property
    def generalized_forces(self) -> sm.Matrix:
        """Generalized forces ``Q_r = dP/du_r`` from the power of the loads."""
        self._check_formed()
        return self._generalized_forces

    @property
    def mass_matrix(self) -> sm.Matrix:
        """Mass matrix ``d2S/du'du'``; with dependent speeds, augmented by the
        differentiated velocity constraints (as ``KanesMethod.mass_matrix``)."""
        self._check_formed()
        if not self._udep_map:
            return self._mass_ind
        return self._augment()[0]

    @property
    def forcing(self) -> sm.Matrix:
        """Forcing vector: ``mass_matrix * u' = forcing``."""
        self._check_formed()
        if not self._udep_map:
            return self._forcing_ind
        return self._augment()[1]

    def _augment(self):
        t = me.dynamicsymbols._t
        n_ind, n_dep = len(self._u_ind), len(self._u_dep)
        udot_all = self._u.diff(t)
        # u'_dep = A u'_ind + b  ->  [-A, I] u' = b
        rows_m, rows_f = [], []
        for ud_dot in self._u_dep.diff(t):
            expr = self._udotdep_map[ud_dot]
            coeffs = [expr.diff(x) for x in self._u_ind.diff(t)]
            b = expr.xreplace({x: 0 for x in self._u_ind.diff(t)})
            row = [-c for c in coeffs] + [1 if y == ud_dot else 0 for y in udot_all[n_ind:]]
            rows_m.append(row)
            rows_f.append(b)
        mass = sm.Matrix.vstack(
            sm.Matrix.hstack(self._mass_ind, sm.zeros(n_ind, n_dep)), sm.Matrix(rows_m)
        )
        forcing = sm.Matrix.vstack(self._forcing_ind, sm.Matrix(rows_f))
        return mass, forcing

    @property
    def mass_matrix_kin(self) -> sm.Matrix:
        """Coefficient of q' in the kinematic differential equations."""
        return self._k_kqdot

    @property
    def forcing_kin(self) -> sm.Matrix:
        """Right side of the kinematic equations ``mass_matrix_kin q' = forcing_kin``."""
        return self._f_kin

    @property
    def mass_matrix_full(self) -> sm.Matrix:
        """Mass matrix of the first-order form in ``[q, u]``."""
        m_kin = self.mass_matrix_kin
        m_dyn = self.mass_matrix
        return sm.diag(m_kin, m_dyn)

    @property
    def forcing_full(self) -> sm.Matrix:
        """Forcing of the first-order form in ``[q, u]``."""
        return sm.Matrix.vstack(self._f_kin, self.forcing)

    def kindiffdict(self) -> dict:
        """Map each coordinate derivative q' to its expression in q and u."""
        return dict(self._qdot_u_map)

    def rhs(self, inv_method: str | None = None) -> sm.Matrix:
        """Explicit first-order form ``[q', u']`` (solved symbolically)."""
        if inv_method is None:
            return self.mass_matrix_full.LUsolve(self.forcing_full)
        return self.mass_matrix_full.inv(method=inv_method) * self.forcing_full

    @property
    def q(self) -> sm.Matrix:
        return self._q

    @property
    def u(self) -> sm.Matrix:
        return self._u

    @property
    def bodies(self) -> list:
        return list(self._bodies or [])

    @property
    def loads(self) -> list:
        return list(self._loads or [])

    @property
    def forcelist(self) -> list:
        return self.loads

    @property
    def bodylist(self) -> list:
        return self.bodies

    def _form_eoms(self):
        return self.form_equations()
