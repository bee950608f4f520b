"""Gibbs–Appell (Appell's) equations of motion on ``sympy.physics.mechanics``.

SymPy ships Kane's and Lagrange's methods but no Gibbs–Appell method. This
module adds one as a backend with the interface of
:class:`sympy.physics.mechanics.KanesMethod`: the same constructor arguments,
the same results (``mass_matrix``, ``forcing``, ``mass_matrix_full``,
``forcing_full``, ``rhs``, ``kindiffdict``), the same linearisation
(:meth:`GibbsAppellMethod.to_linearizer`, :meth:`GibbsAppellMethod.linearize`)
and a ``kanes_equations``-style call, so that a SymPy user can swap one for
the other and compare. :func:`form_eoms` does for a
:class:`sympy.physics.mechanics.System` what ``System.form_eoms`` does with
``KanesMethod``.

The method rests on the Gibbs function (the "energy of accelerations") of
every body, keeping every term that depends on the quasi-accelerations,

.. math::

    S = \\tfrac12 m\\, a_G\\cdot a_G
        + \\tfrac12 \\alpha\\cdot(I_G\\cdot\\alpha)
        + \\alpha\\cdot(\\omega\\times(I_G\\cdot\\omega)),

(a particle contributes only the first term), takes the generalized forces
from the power of the loads, :math:`Q_r = F\\cdot\\partial v/\\partial u_r`
(the coefficient of :math:`u_r` in the power, the loads held fixed), and
writes Appell's equations :math:`\\partial S/\\partial \\dot u_r = Q_r` for the
independent quasi-velocities :math:`u_r` (the paper's eqs (35)–(42)).

The gradient of :math:`S` is formed by the chain rule, body by body, from the
derivatives of the accelerations with respect to the quasi-accelerations,
:math:`\\partial S/\\partial\\dot u_r = m\\,a\\cdot\\partial a/\\partial\\dot u_r
+ \\partial\\alpha/\\partial\\dot u_r\\cdot(I\\cdot\\alpha + \\omega\\times I\\cdot\\omega)`,
and its Hessian (the mass matrix) as
:math:`m\\,\\partial a/\\partial\\dot u_r\\cdot\\partial a/\\partial\\dot u_s + \\dots`,
one triangle only (it is symmetric). :math:`S` itself is never expanded: it is
built only when :attr:`GibbsAppellMethod.gibbs_function` is asked for. With
dependent speeds :math:`u_d` (velocity constraints
:math:`u_d = A_{rs} u_i + c`), the function of the independent
accelerations is :math:`S = S\\left(\\dot u_i, \\dot u_d(\\dot u_i)\\right)`, so
:math:`\\partial S/\\partial\\dot u_i` is the partial derivative in
:math:`\\dot u_i` plus :math:`A_{rs}^T` times the one in :math:`\\dot u_d`;
the dependent speeds stay in the equations as symbols, closed by the
acceleration constraints (as ``KanesMethod`` keeps them), which keeps the
expressions as small as Kane's.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import sympy as sm
import sympy.physics.mechanics as me
from sympy.core.sorting import default_sort_key
from sympy.physics.mechanics.functions import find_dynamicsymbols, msubs
from sympy.physics.mechanics.linearize import Linearizer
from sympy.physics.mechanics.method import _Methods
from sympy.physics.vector import Dyadic, Vector
from sympy.utilities.iterables import iterable

__all__ = ["GibbsAppellMethod", "form_eoms"]

_t = me.dynamicsymbols._t

Solver = str | Callable


def _column(items, name: str) -> sm.Matrix:
    """A column Matrix of ``items`` (an empty one is 0 x 1)."""
    if items is None:
        return sm.zeros(0, 1)
    if not iterable(items):
        raise TypeError(f"{name} must be a sequence, got {items!r}")
    items = list(items)
    for item in items:
        if isinstance(item, str):  # never parsed: a string is refused
            raise TypeError(f"{name}: {item!r} is a string, not a SymPy expression")
    return sm.Matrix(items) if items else sm.zeros(0, 1)


def _solver(linear_solver: Solver, name: str) -> Callable:
    """``x = f(A, b)`` for a method name of ``Matrix.solve`` or a callable."""
    if callable(linear_solver):
        return linear_solver
    if not isinstance(linear_solver, str):
        raise TypeError(
            f"{name} must be a method name of Matrix.solve or a callable, got {linear_solver!r}"
        )
    return lambda A, b: sm.Matrix.solve(A, b, method=linear_solver)


def _as_load(load, name: str = "loads") -> me.Force | me.Torque:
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
        f"{name}: {load!r} must be a Force, a Torque or a (Point | ReferenceFrame, Vector) tuple"
    )


def _as_loads(loads, name: str) -> list | None:
    if loads is None:
        return None
    if not iterable(loads):
        raise TypeError(f"{name} must be a sequence of loads, got {loads!r}")
    return [_as_load(f, name) for f in loads]


def _as_bodies(bodies, name: str = "bodies") -> list:
    if not iterable(bodies):
        raise TypeError(f"{name} must be a sequence of RigidBody or Particle, got {bodies!r}")
    bodies = list(bodies)
    for body in bodies:
        if not isinstance(body, (me.RigidBody, me.Particle)):
            raise TypeError(f"{name}: {body!r} is neither a RigidBody nor a Particle")
    return bodies


def _vmsubs(vec, rule: dict):
    """``msubs`` on every measure number of a vector or a dyadic (a body's
    inertia that changes in its own frame: ``I'``)."""
    if not rule or vec == 0:
        return vec
    if isinstance(vec, Dyadic):
        return Dyadic([(msubs(m, rule), a, b) for m, a, b in vec.args])
    return Vector([(msubs(m, rule), f) for m, f in vec.args])


def _vxreplace(vec: Vector, rule: dict) -> Vector:
    if not rule or vec == 0:
        return vec
    return Vector([(m.xreplace(rule), f) for m, f in vec.args])


class GibbsAppellMethod(_Methods):
    """Equations of motion by the Gibbs–Appell method (a SymPy mechanics backend).

    The constructor takes the arguments of
    :class:`sympy.physics.mechanics.KanesMethod`, in its order, so that one
    class replaces the other.

    Parameters
    ----------
    frame : ReferenceFrame
        The inertial (Newtonian) reference frame.
    q_ind : sequence of dynamicsymbols
        Independent generalized coordinates.
    u_ind : sequence of dynamicsymbols
        Independent quasi-velocities (generalized speeds); at least one.
    kd_eqs : sequence of expressions
        Kinematic differential equations, one per coordinate, linear in the
        coordinate derivatives and in the speeds (``k_kqdot q' + k_ku u + f_k
        = 0``). With fewer speeds than coordinates they carry nonholonomic
        constraints, as in the paper's wheeled robot (eq (33)). Required (the
        keyword default is there only to keep ``KanesMethod``'s order).
    q_dependent : sequence of dynamicsymbols, optional
        Dependent coordinates (listed after ``q_ind`` in :attr:`q`).
    configuration_constraints : sequence of expressions, optional
        Holonomic constraints, one per dependent coordinate; used by the
        linearisation (the equations are written for the speeds).
    u_dependent : sequence of dynamicsymbols, optional
        Dependent speeds (listed after ``u_ind`` in :attr:`u`).
    velocity_constraints : sequence of expressions, optional
        Constraints linear in the speeds, one per dependent speed (the
        nonholonomic ones and the derivatives of the holonomic ones).
    acceleration_constraints : sequence of expressions, optional
        Constraints linear in the speeds' derivatives, one per dependent
        speed; by default the time derivatives of ``velocity_constraints``.
    u_auxiliary : sequence of dynamicsymbols, optional
        Auxiliary speeds, to bring non-contributing forces into evidence
        (:attr:`auxiliary_eqs`); the velocities must contain them, and they
        are set to zero everywhere else.
    bodies : sequence of RigidBody or Particle, optional
        May also be given to :meth:`form_equations`.
    forcelist : sequence of Force, Torque or tuples, optional
        ``(Point, Vector)`` forces and ``(ReferenceFrame, Vector)`` torques.
    explicit_kinematics : bool, optional
        ``True`` (default, as ``KanesMethod``): :attr:`mass_matrix_kin` is the
        identity and :attr:`forcing_kin` is solved for ``q'``; ``False``: the
        kinematic equations as given (``k_kqdot``, ``-(k_ku u + f_k)``).
    kd_eqs_solver, constraint_solver : str or callable, optional
        Solver of the kinematic equations for ``q'`` and of the velocity
        constraints for the dependent speeds: a method name of
        :meth:`sympy.Matrix.solve` (default ``'LU'``; ``'CRAMER'`` avoids
        divisions by entries that vanish at an operating point) or a callable
        ``x = f(A, b)``.
    loads : sequence, optional
        Keyword-only alias of ``forcelist`` (give one of the two).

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

    The ``KanesMethod`` calls work unchanged, linearisation included:

    >>> ga = GibbsAppellMethod(N, [q], [u], kd_eqs=[q.diff() - u],
    ...                        bodies=[me.Particle('p', P, m)],
    ...                        forcelist=[(P, -k * q * N.x)])
    >>> fr, frstar = ga.kanes_equations()
    >>> fr + frstar
    Matrix([[-k*q(t) - m*Derivative(u(t), t)]])
    >>> A, B, r = ga.linearize(A_and_B=True)
    >>> A
    Matrix([
    [   0, 1],
    [-k/m, 0]])
    """

    def __init__(
        self,
        frame: me.ReferenceFrame,
        q_ind: Sequence,
        u_ind: Sequence,
        kd_eqs: Sequence | None = None,
        q_dependent: Sequence | None = None,
        configuration_constraints: Sequence | None = None,
        u_dependent: Sequence | None = None,
        velocity_constraints: Sequence | None = None,
        acceleration_constraints: Sequence | None = None,
        u_auxiliary: Sequence | None = None,
        bodies: Sequence | None = None,
        forcelist: Sequence | None = None,
        explicit_kinematics: bool = True,
        kd_eqs_solver: Solver = "LU",
        constraint_solver: Solver = "LU",
        *,
        loads: Sequence | None = None,
    ) -> None:
        if not isinstance(frame, me.ReferenceFrame):
            raise TypeError(f"frame must be a ReferenceFrame, got {frame!r}")
        if forcelist is not None and loads is not None:
            raise TypeError("give the loads as forcelist= or as loads=, not both")
        if kd_eqs is None:
            raise ValueError(
                "kd_eqs: the Gibbs-Appell method needs the kinematic differential equations"
            )
        if not isinstance(explicit_kinematics, bool):
            raise TypeError(f"explicit_kinematics must be a bool, got {explicit_kinematics!r}")
        self._inertial = frame
        self.explicit_kinematics = explicit_kinematics
        self._q_ind = _column(q_ind, "q_ind")
        self._qdep = _column(q_dependent, "q_dependent")
        self._u_ind = _column(u_ind, "u_ind")
        self._udep = _column(u_dependent, "u_dependent")
        self._uaux = _column(u_auxiliary, "u_auxiliary")
        self._q = self._q_ind.col_join(self._qdep)
        self._u = self._u_ind.col_join(self._udep)
        self._qdot = self._q.diff(_t)
        self._udot = self._u.diff(_t)
        if len(self._u_ind) == 0:
            raise ValueError("u_ind must hold at least one quasi-velocity")
        for name, vec in (("q", self._q), ("u", self._u), ("u_auxiliary", self._uaux)):
            for x in vec:
                if not (isinstance(x, sm.core.function.AppliedUndef) and x.args == (_t,)):
                    raise TypeError(f"{name}: {x!r} is not a dynamicsymbol of t")
        everything = [*self._q, *self._u, *self._uaux]
        if len(set(everything)) != len(everything):
            raise ValueError(
                f"q_ind, q_dependent, u_ind, u_dependent, u_auxiliary: "
                f"a symbol is listed twice in {everything}"
            )
        self._kd_solver = _solver(kd_eqs_solver, "kd_eqs_solver")
        self._constraint_solver = _solver(constraint_solver, "constraint_solver")
        self._init_kinematics(kd_eqs)
        self._init_constraints(configuration_constraints, velocity_constraints,
                               acceleration_constraints)  # fmt: skip
        self._bodies = _as_bodies(bodies) if bodies is not None else None
        self._loads = _as_loads(forcelist if forcelist is not None else loads, "forcelist/loads")
        self._formed = False

    # -- set-up ------------------------------------------------------------------
    def _init_kinematics(self, kd_eqs) -> None:
        kd = _column(kd_eqs, "kd_eqs")
        if len(kd) != len(self._q):
            raise ValueError(
                f"kd_eqs: need one kinematic differential equation per coordinate "
                f"({len(self._q)}), got {len(kd)}"
            )
        speeds = self._u.col_join(self._uaux)
        k_ku = kd.jacobian(speeds)
        k_kqdot = kd.jacobian(self._qdot)
        f_k = kd.xreplace(dict.fromkeys([*speeds, *self._qdot], 0))
        found = find_dynamicsymbols(k_ku.row_join(k_kqdot).row_join(f_k))
        nonlinear = [x for x in [*speeds, *self._qdot] if x in found]
        if nonlinear:
            raise ValueError(
                f"kd_eqs must be linear in the coordinate derivatives and the speeds; "
                f"they are not in {nonlinear}"
            )
        # k_kqdot q' = rest(q, u): the right side keeps the grouping it was given in
        rest = -kd.xreplace(dict.fromkeys([*self._qdot, *self._uaux], 0))
        self._k_kqdot_implicit = k_kqdot
        self._rest_kin = rest
        if k_kqdot == sm.eye(len(self._q)):  # the common explicit form: nothing to solve
            self._qdot_rhs = rest
        else:  # as KanesMethod: q' = -(k_kqdot^-1 k_ku u + k_kqdot^-1 f_k)
            k_ku = k_ku[:, : len(self._u)]
            self._qdot_rhs = -(
                self._kd_solver(k_kqdot, k_ku) * self._u + self._kd_solver(k_kqdot, f_k)
            )
        self._qdot_u_map = dict(zip(self._qdot, self._qdot_rhs))

    def _init_constraints(self, configuration, velocity, acceleration) -> None:
        config = _column(configuration, "configuration_constraints")
        if len(config) != len(self._qdep):
            raise ValueError(
                f"configuration_constraints: need one per dependent coordinate "
                f"({len(self._qdep)}), got {len(config)}"
            )
        self._f_h = config
        vel = _column(velocity, "velocity_constraints")
        acc = _column(acceleration, "acceleration_constraints")
        m, o = len(self._udep), len(self._u)
        if len(vel) != m:
            raise ValueError(
                f"velocity_constraints: need one per dependent speed ({m}), got {len(vel)}"
            )
        if len(acc) and len(acc) != m:
            raise ValueError(
                f"acceleration_constraints: need one per dependent speed ({m}), got {len(acc)}"
            )
        if not m:
            self._k_nh = self._f_nh = self._k_dnh = self._f_dnh = sm.zeros(0, 1)
            self._Ars = sm.zeros(0, o)
            return
        vel = msubs(vel, self._qdot_u_map)
        self._k_nh, f_nh_neg = sm.linear_eq_to_matrix(vel, list(self._u))
        self._f_nh = -f_nh_neg
        if not len(acc):
            self._k_dnh = self._k_nh
            self._f_dnh = msubs(
                self._k_nh.diff(_t) * self._u + self._f_nh.diff(_t), self._qdot_u_map
            )
        else:
            acc = msubs(acc, self._qdot_u_map)
            self._k_dnh, f_dnh_neg = sm.linear_eq_to_matrix(acc, list(self._udot))
            self._f_dnh = -f_dnh_neg
        p = o - m
        # B u + C = 0 -> u_dep = Ars u_ind + ...; also d(u'_dep)/d(u'_ind) = Ars
        self._Ars = -self._constraint_solver(self._k_nh[:, p:], self._k_nh[:, :p])

    # -- the method ----------------------------------------------------------------
    def _speed_dummies(self):
        speeds = self._u.col_join(self._uaux)
        dots = speeds.diff(_t)
        dummies = [sm.Dummy(f"ud{i}") for i in range(len(dots))]
        return list(speeds), dict(zip(dots, dummies)), dummies

    def _body_terms(self, body, to_dummy: dict, dummies: list, aux_zero: dict) -> dict:
        """Acceleration terms of one body: ``a``, ``da/du'_r``, ``alpha`` ..."""
        N, kd = self._inertial, self._qdot_u_map
        zero_acc = dict.fromkeys(dummies, 0)
        terms: dict = {"body": body}

        def accel(vel: Vector):
            vel = _vmsubs(vel, kd)
            acc = _vxreplace(_vmsubs(vel.dt(N), kd), to_dummy)
            partials = [acc.diff(d, N, var_in_dcm=False) for d in dummies]
            partials = [_vxreplace(v, aux_zero) for v in partials]
            acc0 = _vxreplace(acc, {**zero_acc, **aux_zero})
            return _vxreplace(vel, aux_zero), _vxreplace(acc, aux_zero), acc0, partials

        mass = body.mass
        if mass != 0:
            vel, acc, acc0, partials = accel(body.masscenter.vel(N))
            # d(m v)/dt at u' = 0 (m' v vanishes for a constant mass)
            rate = mass * acc0 + mass.diff(_t) * vel
            terms.update(mass=mass, vel=vel, acc=acc, rate=rate, partials=partials)
        if isinstance(body, me.RigidBody):
            inertia = body.central_inertia
            if inertia != 0:
                omega, alpha, alpha0, ang = accel(body.frame.ang_vel_in(N))
                i_omega = inertia.dot(omega)
                # d(I.w)/dt at u' = 0: I.alpha0 + w x (I.w) (+ I' in the body's frame)
                moment = inertia.dot(alpha0) + omega.cross(i_omega)
                i_dot = inertia.dt(body.frame)
                if i_dot != 0:
                    moment += _vmsubs(i_dot, kd).dot(omega)
                terms.update(
                    inertia=inertia,
                    omega=omega,
                    alpha=alpha,
                    moment=moment,
                    i_dot=i_dot,
                    ang=ang,
                    i_ang=[inertia.dot(w) for w in ang],
                )
        return terms

    def _raw_equations(self, bodies: list, loads: list):
        """Hessian, gradient at u' = 0, and Q for every speed (auxiliary ones last)."""
        N, kd = self._inertial, self._qdot_u_map
        speeds, to_dummy, dummies = self._speed_dummies()
        n_all = len(speeds)
        aux_zero = dict.fromkeys(self._uaux, 0)
        hessian = sm.zeros(n_all, n_all)
        rest = sm.zeros(n_all, 1)
        self._terms = []
        for body in bodies:
            terms = self._body_terms(body, to_dummy, dummies, aux_zero)
            self._terms.append(terms)
            if "partials" in terms:
                m, part = terms["mass"], terms["partials"]
                for r in range(n_all):
                    if part[r] == 0:
                        continue
                    m_part = m * part[r]
                    for s in range(r, n_all):
                        if part[s] != 0:
                            hessian[r, s] += m_part.dot(part[s])
                    rest[r] += terms["rate"].dot(part[r])
            if "ang" in terms:
                ang, i_ang = terms["ang"], terms["i_ang"]
                for r in range(n_all):
                    if ang[r] == 0:
                        continue
                    for s in range(r, n_all):
                        if ang[s] != 0:
                            hessian[r, s] += ang[r].dot(i_ang[s])
                    rest[r] += ang[r].dot(terms["moment"])
        for r in range(n_all):
            for s in range(r):
                hessian[r, s] = hessian[s, r]
        forces = sm.zeros(n_all, 1)
        for load in loads:
            if isinstance(load, me.Force):
                vel = load.location.vel(N)
            else:
                vel = load.location.ang_vel_in(N)
            vel = _vmsubs(vel, kd)
            vec = _vmsubs(load.vector, kd)
            for r, u in enumerate(speeds):
                partial = vel.diff(u, N, var_in_dcm=False)
                if partial != 0:
                    forces[r] += vec.dot(_vxreplace(partial, aux_zero))
        forces = forces.xreplace(aux_zero)
        rest = rest.xreplace(aux_zero)
        return hessian, rest, forces, dummies

    def _project(self, mat: sm.Matrix) -> sm.Matrix:
        """Rows of the independent speeds plus ``Ars^T`` times the dependent rows."""
        p = len(self._u_ind)
        if not len(self._udep):
            return mat
        return mat[:p, :] + self._Ars.T * mat[p : len(self._u), :]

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
            The left-hand sides, one per independent quasi-velocity (then one
            per auxiliary speed, if any): ``mass_matrix[:p] u' - forcing[:p]``.
        """
        if bodies is not None:
            self._bodies = _as_bodies(bodies)
        if loads is not None:
            self._loads = _as_loads(loads, "loads")
        if not self._bodies:
            raise ValueError("bodies: give at least one RigidBody or Particle")
        if self._loads is None:
            self._loads = []
        o = len(self._u)
        hessian, rest, forces, dummies = self._raw_equations(self._bodies, self._loads)
        udot = sm.Matrix(self._udot)
        self._k_d = self._project(hessian[:o, :o])  # p x o
        self._inertia_rest = self._project(rest[:o, :])  # dS/du' at u' = 0
        self._generalized_forces = self._project(forces[:o, :])
        # The same sums projected as vectors (A_rs^T once per row, not once per
        # entry of the mass matrix): the forms handed to the linearizer.
        self._inertia_udot = self._project(hessian[:o, :o] * udot)  # k_d u'
        self._f_d = self._project(forces[:o, :] - rest[:o, :])
        self._appell = self._inertia_udot - self._f_d
        if len(self._uaux):
            # Kane's sign: Q_aux - dS/du'_aux = 0, at zero auxiliary speeds
            self._aux_fr = forces[o:, :]
            self._aux_eq = self._aux_fr - (hessian[o:, :o] * udot + rest[o:, :])
            self._appell = self._appell.col_join(-self._aux_eq)
        self._dummies = dummies
        self._formed = True
        self._gibbs = None
        return self._appell

    def kanes_equations(self, bodies: Sequence | None = None, loads: Sequence | None = None):
        """Form the equations and return them as ``KanesMethod.kanes_equations`` does.

        The generalized inertia forces of Kane's method are the negative
        gradient of the Gibbs function, ``Fr* = -dS/du'_r``, and the
        generalized active forces are the ``Q_r`` of Appell's equations, so
        ``Fr + Fr* = 0`` are Appell's equations with the sign reversed.

        Parameters
        ----------
        bodies : sequence of RigidBody or Particle, optional
            Overrides the bodies given at construction.
        loads : sequence of loads, optional
            Overrides the loads given at construction.

        Returns
        -------
        (Matrix, Matrix)
            ``(Fr, Fr*)``: ``Q`` and ``-dS/du'``, one row per independent speed
            (then one per auxiliary speed, if any).
        """
        self.form_equations(bodies, loads)
        fr = self._generalized_forces
        frstar = -(self._inertia_udot + self._inertia_rest)
        if len(self._uaux):
            fr = fr.col_join(self._aux_fr)
            frstar = frstar.col_join(self._aux_eq - self._aux_fr)
        return fr, frstar

    def _form_eoms(self) -> sm.Matrix:
        fr, frstar = self.kanes_equations(self.bodies, self.loads)
        return fr + frstar

    def _check_formed(self) -> None:
        if not self._formed:
            raise RuntimeError("call form_equations() (or kanes_equations()) first")

    # -- results (KanesMethod-style interface) -----------------------------------
    @property
    def gibbs_function(self) -> sm.Expr:
        """Gibbs function S of all bodies, in q, u and u' (built on demand).

        It keeps every term that depends on the quasi-accelerations (and some
        that do not); dependent speeds, if any, appear as symbols, auxiliary
        speeds are zero.
        """
        self._check_formed()
        if self._gibbs is None:
            s = sm.S.Zero
            for terms in self._terms:
                if "acc" in terms:
                    acc = terms["acc"]
                    s += sm.S.Half * terms["mass"] * acc.dot(acc)
                    if terms["mass"].diff(_t) != 0:
                        s += terms["mass"].diff(_t) * terms["vel"].dot(acc)
                if "alpha" in terms:
                    alpha, omega, inertia = terms["alpha"], terms["omega"], terms["inertia"]
                    s += sm.S.Half * alpha.dot(inertia.dot(alpha))
                    s += alpha.dot(omega.cross(inertia.dot(omega)))
                    if terms["i_dot"] != 0:
                        s += alpha.dot(_vmsubs(terms["i_dot"], self._qdot_u_map).dot(omega))
            back = dict(zip(self._dummies, [*self._udot, *self._uaux.diff(_t)]))
            self._gibbs = s.xreplace(back).xreplace(dict.fromkeys(self._uaux.diff(_t), 0))
        return self._gibbs

    @property
    def generalized_forces(self) -> sm.Matrix:
        """Generalized forces ``Q_r = F . dv/du_r`` (the power's coefficients of u_r)."""
        self._check_formed()
        return self._generalized_forces

    @property
    def auxiliary_eqs(self) -> sm.Matrix:
        """``Q_aux - dS/du'_aux = 0`` at zero auxiliary speeds (``KanesMethod``'s sign)."""
        self._check_formed()
        if not len(self._uaux):
            raise ValueError("u_auxiliary: no auxiliary speeds have been declared")
        return self._aux_eq

    @property
    def mass_matrix(self) -> sm.Matrix:
        """Mass matrix of ``mass_matrix * u' = forcing`` (all speeds).

        The Hessian ``d2S/du'_i du'`` (rows of the independent speeds),
        stacked on the acceleration constraints when there are dependent
        speeds, as ``KanesMethod.mass_matrix``.
        """
        self._check_formed()
        return self._k_d.col_join(self._k_dnh) if len(self._udep) else self._k_d

    @property
    def forcing(self) -> sm.Matrix:
        """Forcing vector: ``mass_matrix * u' = forcing``."""
        self._check_formed()
        return self._f_d.col_join(-self._f_dnh) if len(self._udep) else self._f_d

    def _reduction(self):
        """``u'_d = Aacc u'_i + bacc`` and ``u_d = Ars u_i + c`` from the constraints."""
        p = len(self._u_ind)
        solve = self._constraint_solver
        k_dep = self._k_dnh[:, p:]
        a_acc = -solve(k_dep, self._k_dnh[:, :p])
        b_acc = -solve(k_dep, self._f_dnh)
        c = solve(self._k_nh[:, p:], self._f_nh)
        u_dep = self._Ars * self._u_ind + c
        return a_acc, b_acc, dict(zip(self._udep, u_dep))

    @property
    def mass_matrix_independent(self) -> sm.Matrix:
        """Mass matrix of the independent speeds alone (dependent ones eliminated).

        ``mass_matrix_independent * u'_ind = forcing_independent``, in ``q``
        and ``u_ind`` only: the dependent accelerations are replaced through
        the acceleration constraints and the dependent speeds through the
        velocity constraints. Without dependent speeds it is :attr:`mass_matrix`.
        """
        self._check_formed()
        if not len(self._udep):
            return self._k_d
        p = len(self._u_ind)
        a_acc, _, u_dep = self._reduction()
        return (self._k_d[:, :p] + self._k_d[:, p:] * a_acc).xreplace(u_dep)

    @property
    def forcing_independent(self) -> sm.Matrix:
        """Forcing of :attr:`mass_matrix_independent`."""
        self._check_formed()
        if not len(self._udep):
            return self._f_d
        p = len(self._u_ind)
        _, b_acc, u_dep = self._reduction()
        return (self._f_d - self._k_d[:, p:] * b_acc).xreplace(u_dep)

    @property
    def mass_matrix_kin(self) -> sm.Matrix:
        """Coefficient of q' in the kinematic equations (identity if explicit)."""
        return sm.eye(len(self._q)) if self.explicit_kinematics else self._k_kqdot_implicit

    @property
    def forcing_kin(self) -> sm.Matrix:
        """Right side of the kinematic equations ``mass_matrix_kin q' = forcing_kin``."""
        return self._qdot_rhs if self.explicit_kinematics else self._rest_kin

    @property
    def mass_matrix_full(self) -> sm.Matrix:
        """Mass matrix of the first-order form in ``[q, u]``."""
        return sm.diag(self.mass_matrix_kin, self.mass_matrix)

    @property
    def forcing_full(self) -> sm.Matrix:
        """Forcing of the first-order form in ``[q, u]``."""
        return self.forcing_kin.col_join(self.forcing)

    def kindiffdict(self) -> dict:
        """Map each coordinate derivative q' to its expression in q and u."""
        return dict(self._qdot_u_map)

    def rhs(self, inv_method: str | None = None) -> sm.Matrix:
        """Explicit first-order form ``[q', u']``, as ``KanesMethod.rhs``.

        Parameters
        ----------
        inv_method : str, optional
            A method of :meth:`sympy.Matrix.inv`; by default the mass matrix
            is solved by LU decomposition.
        """
        kd = self._qdot_u_map
        top = sm.Matrix([kd[x] for x in self._qdot])
        if inv_method is None:
            bottom = self.mass_matrix.LUsolve(self.forcing)
        else:
            bottom = self.mass_matrix.inv(inv_method, try_block_diag=True) * self.forcing
        return top.col_join(bottom)

    # -- linearisation -------------------------------------------------------------
    def to_linearizer(self, linear_solver: Solver = "LU") -> Linearizer:
        """The equations in the general form of SymPy's ``Linearizer``.

        As ``KanesMethod.to_linearizer``: ``f_0 + f_1 = 0`` are the kinematic
        equations (``q' - f(q, u)``), ``f_2 + f_3 = 0`` the dynamic ones
        (``f_2 = -d2S/du'du' u'``, ``f_3 = Q - dS/du'|_{u'=0}``), ``f_c``,
        ``f_v``, ``f_a`` the configuration, velocity and acceleration
        constraints; ``r`` holds every other dynamicsymbol of the forcing
        (inputs), sorted.

        Parameters
        ----------
        linear_solver : str or callable, optional
            Solver of the linear systems met in the linearisation (see
            ``KanesMethod.to_linearizer``); default ``'LU'``.

        Returns
        -------
        Linearizer
            A :class:`sympy.physics.mechanics.linearize.Linearizer`.
        """
        self._check_formed()
        _solver(linear_solver, "linear_solver")  # refuse a bad one here, by name
        u, q = self._u, self._q
        udot, qdot = sm.Matrix(self._udot), sm.Matrix(self._qdot)
        f_0 = qdot
        f_1 = -self._qdot_rhs
        f_2 = -self._inertia_udot
        f_3 = self._f_d
        f_4 = sm.zeros(len(f_2), 1)
        f_c = self._f_h
        if len(self._udep):
            f_v = self._f_nh + self._k_nh * u
            f_a = self._f_dnh + self._k_dnh * udot
        else:
            f_v = f_a = sm.Matrix()
        known = set([*q, *qdot, *u, *udot])
        if any(
            find_dynamicsymbols(m, known)
            for m in (self._qdot_rhs, self._k_d, self._k_dnh, self._f_dnh)
        ):
            raise ValueError(
                "to_linearizer: only the forcing may hold dynamicsymbols other than q, u "
                "and their derivatives"
            )
        r = sorted(find_dynamicsymbols(self._f_d, known), key=default_sort_key)
        for x in r:
            if x.diff(_t) in r:
                raise ValueError(
                    f"to_linearizer: the forcing holds both {x} and its derivative; "
                    f"derivatives of specified quantities cannot be linearised"
                )
        p = len(self._u_ind)
        return Linearizer(
            f_0,
            f_1,
            f_2,
            f_3,
            f_4,
            f_c,
            f_v,
            f_a,
            q,
            u,
            q_i=self._q_ind,
            q_d=self._qdep,
            u_i=u[:p, :],
            u_d=self._udep,
            r=r,
            linear_solver=linear_solver,
        )

    def linearize(self, *, new_method=None, linear_solver: Solver = "LU", **kwargs):
        """Linearise the equations about an operating point, as ``KanesMethod.linearize``.

        Parameters
        ----------
        new_method : None
            Ignored (``KanesMethod`` keeps it for compatibility).
        linear_solver : str or callable, optional
            See :meth:`to_linearizer`.
        **kwargs
            Passed to ``Linearizer.linearize``: ``op_point``, ``A_and_B``,
            ``simplify``.

        Returns
        -------
        tuple
            ``(M, A, B, r)`` for ``M [q', u'] = A [q_ind, u_ind] + B r``, or
            with ``A_and_B=True`` ``(A, B, r)`` for
            ``[q_ind', u_ind'] = A [q_ind, u_ind] + B r``.
        """
        linearizer = self.to_linearizer(linear_solver=linear_solver)
        result = linearizer.linearize(**kwargs)
        return result + (linearizer.r,)

    # -- construction from a System ----------------------------------------------------
    @classmethod
    def from_system(cls, system: me.System, **kwargs) -> GibbsAppellMethod:
        """A method on a :class:`sympy.physics.mechanics.System`'s data.

        The frame, coordinates, speeds, kinematic equations, constraints,
        bodies and loads (actuators' loads included) are taken from the
        system as ``System.form_eoms`` takes them for ``KanesMethod``
        (``explicit_kinematics=False`` unless given).

        Parameters
        ----------
        system : System
            The system to describe.
        **kwargs
            Other constructor arguments (``explicit_kinematics``,
            ``kd_eqs_solver``, ``constraint_solver``,
            ``acceleration_constraints``); the ones taken from the system may
            not be given.

        Returns
        -------
        GibbsAppellMethod
            Not yet formed.
        """
        if not isinstance(system, me.System):
            raise TypeError(f"system must be a sympy.physics.mechanics.System, got {system!r}")
        loads = list(system.loads) + [
            load for actuator in system.actuators for load in actuator.to_loads()
        ]
        taken = {
            "frame": system.frame,
            "q_ind": system.q_ind,
            "u_ind": system.u_ind,
            "kd_eqs": system.kdes,
            "q_dependent": system.q_dep,
            "u_dependent": system.u_dep,
            "configuration_constraints": system.holonomic_constraints,
            "velocity_constraints": system.velocity_constraints,
            "u_auxiliary": system.u_aux,
            "forcelist": loads,
            "bodies": system.bodies,
        }
        clash = {*taken, "loads"}.intersection(kwargs)  # loads: forcelist's alias
        if clash:
            raise ValueError(f"from_system: {sorted(clash)} are taken from the system")
        return cls(**taken, **{"explicit_kinematics": False, **kwargs})

    # -- the abstract interface --------------------------------------------------------
    @property
    def q(self) -> sm.Matrix:
        """Coordinates, independent then dependent."""
        return self._q

    @property
    def u(self) -> sm.Matrix:
        """Speeds, independent then dependent."""
        return self._u

    @property
    def bodies(self) -> list:
        """The bodies (RigidBody and Particle)."""
        return list(self._bodies or [])

    @property
    def loads(self) -> list:
        """The loads, as ``Force`` and ``Torque`` objects."""
        return list(self._loads or [])

    @property
    def forcelist(self) -> list:
        """Alias of :attr:`loads` (``KanesMethod``'s name)."""
        return self.loads

    @property
    def bodylist(self) -> list:
        """Alias of :attr:`bodies` (``KanesMethod``'s name)."""
        return self.bodies


def form_eoms(system: me.System, **kwargs) -> sm.Matrix:
    """``System.form_eoms`` with the Gibbs–Appell method as the backend.

    ``System.form_eoms`` accepts only ``KanesMethod`` and ``LagrangesMethod``
    subclasses; this builds a :class:`GibbsAppellMethod` from the system
    (:meth:`GibbsAppellMethod.from_system`), forms the equations and installs
    the method as the system's ``eom_method``, so that ``system.rhs()``,
    ``system.mass_matrix_full`` … work as after ``system.form_eoms()``.

    Parameters
    ----------
    system : System
        The system.
    **kwargs
        Passed to :meth:`GibbsAppellMethod.from_system`.

    Returns
    -------
    Matrix
        ``Fr + Fr* = Q - dS/du'``, one row per independent speed (as
        ``System.form_eoms`` with ``KanesMethod``).

    Examples
    --------
    >>> import sympy as sm, sympy.physics.mechanics as me
    >>> q, u = me.dynamicsymbols('q u')
    >>> m, k = sm.symbols('m k')
    >>> wall = me.RigidBody('wall')
    >>> system = me.System.from_newtonian(wall)
    >>> bob = me.Particle('bob', mass=m)
    >>> system.add_joints(me.PrismaticJoint('J', wall, bob, q, u))
    >>> system.add_loads(me.Force(bob.masscenter, -k * q * wall.x))
    >>> form_eoms(system)
    Matrix([[-k*q(t) - m*Derivative(u(t), t)]])
    >>> system.rhs()
    Matrix([
    [     u(t)],
    [-k*q(t)/m]])
    """
    method = GibbsAppellMethod.from_system(system, **kwargs)
    eoms = method._form_eoms()
    system._eom_method = method  # the attribute System.form_eoms sets
    return eoms
