"""A plain, frozen description of a differential-drive robot.

A :class:`Robot` holds numbers only (tuples of floats and strings): it is
hashable, so it is the cache key of its derived model
(:func:`symbolic.wmr_model.wmr_model`). Build one in Python, take one of the
shipped descriptions (:func:`paper_robot`, :meth:`Robot.from_variant`) or read
one from a URDF file (:func:`symbolic.urdf.load_urdf`).

The robot frame
---------------
Every position, direction and inertia tensor is written in the **robot frame**
``B``: origin ``O`` at the midpoint of the two driven wheels' contact points
(on the ground), ``x`` forward, ``y`` to the left, ``z`` up. The ground is the
plane ``z = 0``; the right wheel's centre is at ``(x_R, -d, r_R)`` and the left
one's at ``(x_L, +d, r_L)`` with ``x_R = -x_L`` close to 0 (coaxial wheels).
Inertia tensors are 6-tuples ``(ixx, iyy, izz, ixy, ixz, iyz)`` (kg m^2) about
the body's centre of mass, in the robot frame's axes (the URDF order).

What a description can hold
---------------------------
- ``platform``: the chassis, a :class:`Body`;
- ``bodies``: any number of rigid bodies fixed to the platform (payload,
  sensors, battery), each a :class:`Body`;
- ``casters``: passive casters (and any other mechanism frozen in place), each
  lumped as a :class:`Body` at its position. Lumping neglects the swivel
  dynamics, the spin of the caster wheel and the caster's constraint forces
  (it is assumed to carry weight only and to roll freely in every direction);
- ``right_wheel``, ``left_wheel``: the driven wheels, each a :class:`Wheel`;
- ``loads``: wheel friction and a force at ``O`` (:class:`Loads`);
- ``torque_limit``: the largest wheel torque (N m), ``inf`` for none;
- ``footprint``: collision boxes of the base, for drawing only (:class:`Box`);
- ``symbols``: how the derived model names its parameters (:class:`Symbolic`);
  empty for readable names per body (``m_platform``, ``Izz_battery``,
  ``r_R`` …, see :func:`default_symbols`).

Examples
--------
>>> robot = paper_robot()
>>> robot.total_mass()
6.64
>>> hash(robot) == hash(paper_robot())
True
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace

import numpy as np

__all__ = [
    "WMRVariant",
    "Body",
    "Wheel",
    "Loads",
    "Box",
    "Symbolic",
    "Robot",
    "paper_robot",
    "default_symbols",
    "PAPER_TABLE_2",
    "VARIANT_DEFAULTS",
    "AXLE_TOLERANCE",
    "MAX_BODIES",
]

#: Largest angle (rad) between a driven wheel's axle and the robot's y axis,
#: and largest misalignment of the two wheel centres (as an angle seen along
#: the track) for the wheels to count as coaxial.
AXLE_TOLERANCE = 0.02
#: Most bodies and casters of a description: the derivation takes 0.2 s a
#: body and more as they grow (100: 23 s, 196: 2 min; docs/robots.md).
MAX_BODIES = 100

#: Names of the model's states, inputs and time: no parameter may take them.
RESERVED_NAMES = frozenset(
    "x y psi v psidot t v_O omega theta_R theta_L tau_R tau_L F_f tau_f U1 U2".split()
)

#: Table 2 of the paper (SI units).
PAPER_TABLE_2 = {
    "l": 0.065,
    "d": 0.145,
    "r": 0.08,
    "M": 6.64,
    "I": 0.06363,
    "I_w": 0.0008,
}

#: Numbers of the variants' extra quantities (those of the plant block).
VARIANT_DEFAULTS = {
    "I_wd": 0.0004,
    "m_p": 1.0,
    "p_x": 0.10,
    "p_y": 0.05,
    "m_c": 0.3,
    "c_x": -0.15,
    "c_y": 0.0,
    "r_R": 0.08,
    "r_L": 0.079,
}


def _vec(value, n: int, what: str) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{what} = {value!r} is invalid: must be {n} real numbers") from None
    if len(out) != n or not all(math.isfinite(v) for v in out):
        raise ValueError(f"{what} = {value!r} is invalid: must be {n} finite real numbers")
    return out


def inertia_matrix(inertia: tuple) -> np.ndarray:
    """The 3 x 3 matrix of a 6-tuple ``(ixx, iyy, izz, ixy, ixz, iyz)`` (kg m^2)."""
    ixx, iyy, izz, ixy, ixz, iyz = inertia
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]], dtype=float)


def inertia_tuple(matrix) -> tuple[float, ...]:
    """The 6-tuple ``(ixx, iyy, izz, ixy, ixz, iyz)`` of a symmetric 3 x 3 matrix."""
    m = np.asarray(matrix, dtype=float)
    m = 0.5 * (m + m.T)
    return (m[0, 0], m[1, 1], m[2, 2], m[0, 1], m[0, 2], m[1, 2])


def _set_vec(obj, attr: str, n: int, what: str) -> None:
    """Store ``obj.attr`` (a frozen dataclass's field) as ``n`` checked floats."""
    object.__setattr__(obj, attr, _vec(getattr(obj, attr), n, what))


def _set_number(obj, attr: str, what: str, *, positive: bool = False, unit: str = "") -> None:
    """Store ``obj.attr`` as a finite float ``>= 0`` (``> 0`` if ``positive``)."""
    value = float(getattr(obj, attr))
    if not (math.isfinite(value) and (value > 0 if positive else value >= 0)):
        bound = "> 0" if positive else ">= 0"
        raise ValueError(f"{what} = {value!r} is invalid: must be {bound}{unit}")
    object.__setattr__(obj, attr, value)


def principal_moments(inertia: tuple, what: str) -> np.ndarray:
    """The principal moments (kg m^2, ascending) of a 6-tuple inertia; a
    ``ValueError`` naming ``what`` if one is negative (beyond rounding)."""
    eig = np.linalg.eigvalsh(inertia_matrix(inertia))
    scale = max(abs(eig).max(), 1e-300)
    if eig.min() < -1e-9 * scale:
        raise ValueError(
            f"{what} = {inertia!r} is invalid: not positive semi-definite "
            f"(principal moments {eig.tolist()} kg m^2)"
        )
    return eig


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
class Body:
    """A rigid body fixed to the platform.

    Attributes
    ----------
    name : str
        Its name (a URDF link name, ``"payload"`` …).
    mass : float
        kg, ``>= 0``.
    com : tuple of 3 float
        Centre of mass in the robot frame (m).
    inertia : tuple of 6 float
        ``(ixx, iyy, izz, ixy, ixz, iyz)`` about the centre of mass, robot
        frame axes (kg m^2); positive semi-definite. Only ``izz`` enters the
        planar model (the platform only yaws).
    """

    name: str
    mass: float
    com: tuple = (0.0, 0.0, 0.0)
    inertia: tuple = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _set_vec(self, "com", 3, f"{self.name}.com")
        _set_vec(self, "inertia", 6, f"{self.name}.inertia")
        _set_number(self, "mass", f"{self.name}.mass", unit=" (kg)")
        principal_moments(self.inertia, f"{self.name}.inertia")

    @property
    def izz(self) -> float:
        """Yaw inertia about the centre of mass (kg m^2)."""
        return self.inertia[2]


@dataclass(frozen=True)
class Wheel:
    """A driven wheel.

    Attributes
    ----------
    name : str
        Its name (the URDF joint name, or ``"R"``/``"L"``).
    centre : tuple of 3 float
        Wheel centre (on its axle) in the robot frame (m); its centre of mass.
    axle : tuple of 3 float
        Unit vector of the spin axis in the robot frame, pointing to the left
        (``axle[1] > 0``): a positive spin rate drives the robot forward, for
        both wheels. It may tilt from ``y`` by up to :data:`AXLE_TOLERANCE`
        (e.g. a URDF's ``rpy = -1.57``); the model keeps it as given.
    radius : float
        m, ``> 0``.
    mass : float
        kg, ``>= 0``.
    inertia : tuple of 6 float
        About the centre, robot frame axes (kg m^2). The model uses its
        average over a turn of the wheel: the moment about the axle,
        :attr:`spin`, and about a diameter, :attr:`diametral` (exact for a
        wheel symmetric about its axle, the usual case).
    width : float
        m, for drawing only.
    com : tuple of 3 float, optional
        Its centre of mass (m), the centre by default. A part along the axle
        (a hub) is kept exactly; a part off the axle (an unbalanced wheel)
        is averaged over a turn: a ring of that radius about the axle.
    joint_sign : int
        ``+1`` if the joint's own axis points along :attr:`axle`, ``-1`` if
        it points the other way (a URDF ``axis="0 -1 0"``): the joint's rate
        and effort are ``joint_sign`` times the model's.
    """

    name: str
    centre: tuple
    radius: float
    axle: tuple = (0.0, 1.0, 0.0)
    mass: float = 0.0
    inertia: tuple = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    width: float = 0.0
    com: tuple | None = None
    joint_sign: int = 1

    def __post_init__(self) -> None:
        _set_vec(self, "centre", 3, f"{self.name}.centre")
        if self.com is None:
            object.__setattr__(self, "com", self.centre)
        _set_vec(self, "com", 3, f"{self.name}.com")
        axle = np.array(_vec(self.axle, 3, f"{self.name}.axle"))
        norm = float(np.linalg.norm(axle))
        if norm == 0:
            raise ValueError(f"{self.name}.axle = {self.axle!r} is invalid: zero vector")
        axle = axle / norm
        if axle[1] <= 0:
            raise ValueError(
                f"{self.name}.axle = {self.axle!r} is invalid: must point to the left "
                "(positive y component); set joint_sign=-1 for a joint axis along -y"
            )
        object.__setattr__(self, "axle", tuple(float(a) for a in axle))
        _set_vec(self, "inertia", 6, f"{self.name}.inertia")
        for attr in ("radius", "mass", "width"):
            _set_number(self, attr, f"{self.name}.{attr}", positive=attr == "radius")
        if self.joint_sign not in (1, -1):
            raise ValueError(f"{self.name}.joint_sign = {self.joint_sign!r}: must be +1 or -1")
        principal_moments(self.inertia, f"{self.name}.inertia")

    @property
    def axial_offset(self) -> float:
        """Distance (m) of the centre of mass from the centre along the axle."""
        return float((np.array(self.com) - np.array(self.centre)) @ np.array(self.axle))

    def _radial_sq(self) -> float:
        off = np.array(self.com) - np.array(self.centre)
        radial = off - self.axial_offset * np.array(self.axle)
        return float(radial @ radial)

    @property
    def spin(self) -> float:
        """Moment of inertia about the axle (kg m^2), averaged over a turn."""
        a = np.array(self.axle)
        return float(a @ inertia_matrix(self.inertia) @ a) + self.mass * self._radial_sq()

    @property
    def diametral(self) -> float:
        """Mean moment of inertia about a diameter through the centre of mass on
        the axle (kg m^2), averaged over a turn."""
        a = np.array(self.axle)
        own = float(np.trace(inertia_matrix(self.inertia))) - float(
            a @ inertia_matrix(self.inertia) @ a
        )
        return 0.5 * own + 0.5 * self.mass * self._radial_sq()

    @property
    def tilt(self) -> float:
        """Angle (rad) between the axle and the robot's y axis."""
        return float(math.atan2(math.hypot(self.axle[0], self.axle[2]), self.axle[1]))

    def averaged_inertia(self) -> np.ndarray:
        """The inertia averaged over a turn: ``spin a a' + diametral (1 - a a')``."""
        a = np.array(self.axle)
        return self.spin * np.outer(a, a) + self.diametral * (np.eye(3) - np.outer(a, a))


@dataclass(frozen=True)
class Loads:
    """Loads on the robot besides the wheel torques.

    Attributes
    ----------
    wheel_viscous : tuple of 2 float
        Viscous friction on the right and left wheel, ``b theta'`` (N m s/rad).
    wheel_coulomb : tuple of 2 float
        Coulomb friction on the right and left wheel, ``c sat(theta'/omega_eps)``
        (N m): ``sgn`` with a boundary layer.
    coulomb_speed : float
        ``omega_eps``, the boundary layer's width (rad/s).
    force_x : float
        A constant force at ``O`` along the robot's x axis (N); a lateral force
        at ``O`` does no work (the wheels do not slip) and is left out.
    """

    wheel_viscous: tuple = (0.0, 0.0)
    wheel_coulomb: tuple = (0.0, 0.0)
    coulomb_speed: float = 1e-3
    force_x: float = 0.0

    def __post_init__(self) -> None:
        for attr in ("wheel_viscous", "wheel_coulomb"):
            value = _vec(getattr(self, attr), 2, f"loads.{attr}")
            if min(value) < 0:
                raise ValueError(f"loads.{attr} = {value!r} is invalid: must be >= 0")
            object.__setattr__(self, attr, value)
        _set_number(self, "coulomb_speed", "loads.coulomb_speed", positive=True, unit=" (rad/s)")
        object.__setattr__(self, "force_x", float(self.force_x))


@dataclass(frozen=True)
class Box:
    """A collision box of the base, for drawing.

    Attributes
    ----------
    name : str
        The link it belongs to.
    centre : tuple of 3 float
        Box centre in the robot frame (m).
    rotation : tuple of 9 float
        Its axes in the robot frame, row-major 3 x 3 rotation matrix.
    size : tuple of 3 float
        Edge lengths along the box's own axes (m).
    """

    name: str
    centre: tuple
    size: tuple
    rotation: tuple = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)

    def __post_init__(self) -> None:
        for attr, n in (("centre", 3), ("size", 3), ("rotation", 9)):
            _set_vec(self, attr, n, f"box {self.name}.{attr}")

    def outline(self) -> np.ndarray:
        """The convex hull of the box's corners seen from above, ``(k, 2)`` (m)."""
        from scipy.spatial import ConvexHull

        rot = np.array(self.rotation).reshape(3, 3)
        half = 0.5 * np.array(self.size)
        signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)])
        corners = (np.array(self.centre) + (signs * half) @ rot.T)[:, :2]
        try:
            hull = ConvexHull(corners)
        except Exception:  # a box seen edge-on (flat): its extreme points
            return corners[[0, -1]]
        return corners[hull.vertices]


@dataclass(frozen=True)
class Symbolic:
    """One parameter symbol of the derived model.

    Attributes
    ----------
    key : str
        The quantity of the description it stands for: ``"<body>.mass"``,
        ``"<body>.com_x"``, ``"<body>.com_y"``, ``"<body>.izz"`` (``<body>`` is
        ``platform`` or a body's or caster's name), ``"half_track"``,
        ``"wheel_R.radius"``, ``"wheel_R.mass"``, ``"wheel_R.spin"``,
        ``"wheel_R.diametral"`` (likewise ``wheel_L``), ``"wheel_R.viscous"``,
        ``"wheel_R.coulomb"``, ``"loads.coulomb_speed"``, ``"loads.force_x"``.
    name : str
        The symbol's name; keys sharing a name share a symbol (and must share
        a value).
    assumption : str
        ``"positive"``, ``"nonnegative"`` or ``"real"``.
    unit, doc : str
        For :attr:`WMRModel.parameter_info`.
    mass_property : bool
        Scaled by a mass-property uncertainty event.

    A quantity of the description with no symbol enters the model as its number.
    """

    key: str
    name: str
    assumption: str = "real"
    unit: str = ""
    doc: str = ""
    mass_property: bool = False

    def __post_init__(self) -> None:
        if self.assumption not in ("positive", "nonnegative", "real"):
            raise ValueError(
                f"symbol {self.name}: assumption = {self.assumption!r} is invalid: "
                "must be 'positive', 'nonnegative' or 'real'"
            )
        if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", self.name):
            raise ValueError(f"symbol name {self.name!r} is invalid: must be an identifier")
        if self.name in RESERVED_NAMES:
            raise ValueError(
                f"symbol name {self.name!r} is invalid: taken by a state, input or time "
                f"({', '.join(sorted(RESERVED_NAMES))})"
            )


@dataclass(frozen=True)
class Robot:
    """A differential-drive robot: bodies, wheels, loads, all in the robot frame.

    Attributes
    ----------
    name : str
    platform : Body
    right_wheel, left_wheel : Wheel
        The right wheel is the one at negative ``y``.
    bodies : tuple of Body
        Rigid bodies fixed to the platform.
    casters : tuple of Body
        Passive casters, lumped (see the module documentation).
    loads : Loads
    torque_limit : float
        N m; ``inf`` for no limit.
    footprint : tuple of Box
        Collision boxes of the base (drawing only).
    symbols : tuple of Symbolic
        The parameter symbols of the derived model; empty for
        :func:`default_symbols`.

    The wheels must be coaxial and placed as the frame requires (module
    documentation); a ``ValueError`` names the wheel otherwise.
    """

    name: str
    platform: Body
    right_wheel: Wheel
    left_wheel: Wheel
    bodies: tuple = ()
    casters: tuple = ()
    loads: Loads = field(default_factory=Loads)
    torque_limit: float = math.inf
    footprint: tuple = ()
    symbols: tuple = ()

    def __post_init__(self) -> None:
        for attr in ("bodies", "casters", "footprint", "symbols"):
            object.__setattr__(self, attr, tuple(getattr(self, attr)))
        for attr, kind in (("platform", Body), ("right_wheel", Wheel), ("left_wheel", Wheel)):
            if not isinstance(getattr(self, attr), kind):
                raise TypeError(f"{attr} must be a {kind.__name__}, got {getattr(self, attr)!r}")
        for attr, kind in (("bodies", Body), ("casters", Body), ("footprint", Box)):
            for item in getattr(self, attr):
                if not isinstance(item, kind):
                    raise TypeError(f"{attr}: {item!r} is not a {kind.__name__}")
        count = len(self.bodies) + len(self.casters)
        if count > MAX_BODIES:
            raise ValueError(
                f"robot {self.name!r} has {count} bodies and casters: at most {MAX_BODIES} "
                "(the derivation takes 23 s for 100)"
            )
        names = [self.platform.name, *(b.name for b in self.bodies + self.casters)]
        if len(set(names)) != len(names):
            raise ValueError(f"body names must be unique, got {names}")
        for body in self.bodies + self.casters:
            if body.name in ("platform", "half_track", "loads") or body.name.startswith(
                ("wheel_R", "wheel_L")
            ):
                raise ValueError(
                    f"body name {body.name!r} is invalid: 'platform', 'half_track', 'loads' "
                    "and 'wheel_R'/'wheel_L' name the platform's, the wheels' and the loads' "
                    "quantities"
                )
        limit = float(self.torque_limit)
        if not limit > 0:
            raise ValueError(f"torque_limit = {limit!r} is invalid: must be > 0 (N m) or inf")
        object.__setattr__(self, "torque_limit", limit)
        self._check_wheels()
        self._check_symbols()

    def _check_wheels(self) -> None:
        right, left = self.right_wheel, self.left_wheel
        d = 0.5 * (left.centre[1] - right.centre[1])
        if d <= 0:
            raise ValueError(
                f"right_wheel {right.name!r} at y = {right.centre[1]} m must be to the right "
                f"of left_wheel {left.name!r} at y = {left.centre[1]} m"
            )
        scale = 1e-9 * max(1.0, d)
        if abs(right.centre[1] + left.centre[1]) > scale:
            raise ValueError(
                f"wheel centres at y = {right.centre[1]}, {left.centre[1]} m: O must be their "
                "midpoint (y_R = -y_L); translate the description"
            )
        for wheel in (right, left):
            if wheel.tilt > AXLE_TOLERANCE:
                raise ValueError(
                    f"wheel {wheel.name!r}: axle {wheel.axle} is {wheel.tilt:.4g} rad from the "
                    f"y axis (more than {AXLE_TOLERANCE} rad): not a differential drive"
                )
        dx = left.centre[0] - right.centre[0]
        if abs(dx) > AXLE_TOLERANCE * 2 * d:
            raise ValueError(
                f"wheels {right.name!r} and {left.name!r} are not coaxial: their centres "
                f"differ by {dx:.4g} m along x (track {2 * d:.4g} m)"
            )
        if abs(right.centre[0] + left.centre[0]) > scale:
            raise ValueError(
                f"wheel centres at x = {right.centre[0]}, {left.centre[0]} m: O must be their "
                "midpoint (x_R = -x_L); translate the description"
            )
        contact = [w.centre[2] - w.radius for w in (right, left)]
        if abs(contact[0] - contact[1]) > AXLE_TOLERANCE * 2 * d:
            raise ValueError(
                f"wheels {right.name!r} and {left.name!r}: contact points at heights "
                f"{contact} m differ, the platform would not be level"
            )
        if abs(contact[0] + contact[1]) > scale:
            raise ValueError(
                f"wheel contact points at z = {contact} m: the ground (z = 0) must be "
                "their mean; translate the description"
            )

    def _check_symbols(self) -> None:
        values = self.quantities()
        seen: dict = {}
        for s in self.symbols:
            if not isinstance(s, Symbolic):
                raise TypeError(f"symbols: {s!r} is not a Symbolic")
            if s.key not in values:
                raise ValueError(
                    f"symbol {s.name}: key {s.key!r} is not a quantity of robot {self.name!r}"
                )
            value = values[s.key]
            if s.name in seen and not math.isclose(seen[s.name], value, rel_tol=1e-12):
                raise ValueError(
                    f"symbol {s.name} stands for quantities of different values "
                    f"({seen[s.name]} and {value} for {s.key!r})"
                )
            seen[s.name] = value

    # -- derived quantities ---------------------------------------------------------
    @property
    def half_track(self) -> float:
        """``d``: half the distance between the wheel centres (m)."""
        return 0.5 * (self.left_wheel.centre[1] - self.right_wheel.centre[1])

    @property
    def wheels(self) -> tuple:
        """``(right_wheel, left_wheel)``."""
        return (self.right_wheel, self.left_wheel)

    def rigid_bodies(self) -> tuple:
        """The platform, the fixed bodies and the casters (everything that only yaws)."""
        return (self.platform, *self.bodies, *self.casters)

    def total_mass(self) -> float:
        """kg, wheels included."""
        return sum(b.mass for b in self.rigid_bodies()) + sum(w.mass for w in self.wheels)

    def quantities(self) -> dict:
        """Every quantity that enters the model, by :attr:`Symbolic.key` (SI units)."""
        out: dict = {}
        for body in self.rigid_bodies():
            key = "platform" if body is self.platform else body.name
            out[f"{key}.mass"] = body.mass
            out[f"{key}.com_x"] = body.com[0]
            out[f"{key}.com_y"] = body.com[1]
            out[f"{key}.izz"] = body.izz
        out["half_track"] = self.half_track
        for side, wheel in (("R", self.right_wheel), ("L", self.left_wheel)):
            i = 0 if side == "R" else 1
            out[f"wheel_{side}.radius"] = wheel.radius
            out[f"wheel_{side}.mass"] = wheel.mass
            out[f"wheel_{side}.spin"] = wheel.spin
            out[f"wheel_{side}.diametral"] = wheel.diametral
            out[f"wheel_{side}.viscous"] = self.loads.wheel_viscous[i]
            out[f"wheel_{side}.coulomb"] = self.loads.wheel_coulomb[i]
        out["loads.coulomb_speed"] = self.loads.coulomb_speed
        out["loads.force_x"] = self.loads.force_x
        return out

    def parameter_symbols(self) -> tuple:
        """:attr:`symbols`, or :func:`default_symbols` when it is empty."""
        return self.symbols or default_symbols(self)

    def translated(self, offset) -> Robot:
        """The same robot with every position moved by ``offset`` (m, robot frame)."""
        off = np.array(_vec(offset, 3, "offset"))

        def move(p):
            return tuple(float(v) for v in np.array(p) + off)

        def wheel(w):
            return replace(w, centre=move(w.centre), com=move(w.com))

        return replace(
            self,
            platform=replace(self.platform, com=move(self.platform.com)),
            bodies=tuple(replace(b, com=move(b.com)) for b in self.bodies),
            casters=tuple(replace(b, com=move(b.com)) for b in self.casters),
            right_wheel=wheel(self.right_wheel),
            left_wheel=wheel(self.left_wheel),
            footprint=tuple(replace(b, centre=move(b.centre)) for b in self.footprint),
        )

    def scaled(self, factor: float) -> Robot:
        """The same robot with every mass and inertia multiplied by ``factor``.

        Platform, bodies, casters and wheels alike (masses and inertia
        tensors); geometry, loads and symbols are kept. ``robot.scaled(1.2)``
        is a robot 20 % heavier, e.g. a controller's nominal model with a
        20 % model error (``closed_loop(..., nominal_robot=robot.scaled(1.2))``).

        Examples
        --------
        >>> round(paper_robot().scaled(1.2).total_mass(), 3)
        7.968
        """
        k = float(factor)
        if not (math.isfinite(k) and k > 0):
            raise ValueError(f"factor = {factor!r} is invalid: must be a finite number > 0")

        def body(b):
            return replace(b, mass=k * b.mass, inertia=tuple(k * i for i in b.inertia))

        return replace(
            self,
            platform=body(self.platform),
            bodies=tuple(body(b) for b in self.bodies),
            casters=tuple(body(b) for b in self.casters),
            right_wheel=body(self.right_wheel),
            left_wheel=body(self.left_wheel),
        )

    # -- shipped descriptions --------------------------------------------------------
    @classmethod
    def from_variant(cls, variant) -> Robot:
        """The paper's robot with the options of a :class:`WMRVariant`.

        The derived model has the symbols of ``wmr_model(variant)`` (``l, d,
        r, M, I, I_w`` and ``I_wd``, ``m_p, p_x, p_y``, ``m_c, c_x, c_y``,
        ``r_R, r_L``) with the plant block's numbers as defaults.

        Examples
        --------
        >>> from symbolic.robot import WMRVariant
        >>> robot = Robot.from_variant(WMRVariant(payload=True))
        >>> [b.name for b in robot.bodies], robot.bodies[0].mass
        (['payload'], 1.0)
        """

        if not isinstance(variant, WMRVariant):
            raise TypeError(f"variant must be a WMRVariant, got {variant!r}")
        return _paper_description(variant)


def paper_robot() -> Robot:
    """The paper's robot (Fig. 3, Table 2) as a description.

    The paper lumps *all* the mass, wheels included, as ``M`` at ``G`` a
    distance ``l`` ahead of ``O``, with yaw inertia ``I`` about ``G``; its
    wheels are massless with spin inertia ``I_w``. The description says the
    same: a platform of mass ``M`` at ``(l, 0, r)`` with ``izz = I`` (its
    ``ixx = iyy = I/2`` are placeholders of a flat plate; they do not enter
    the planar model), wheels of mass 0 with inertia ``I_w`` about the axle
    and none about a diameter. The paper's ``O`` is the axle midpoint, ours
    is the point on the ground below it; they move alike.
    """

    return _paper_description(WMRVariant())


def _paper_description(variant) -> Robot:
    p, v = PAPER_TABLE_2, VARIANT_DEFAULTS
    iw, iwd = p["I_w"], (v["I_wd"] if variant.wheel_diametral_inertia else 0.0)
    if variant.unequal_wheel_radii:
        r_r, r_l = v["r_R"], v["r_L"]
    else:
        r_r = r_l = p["r"]
    wheel_inertia = (iwd, iw, iwd, 0.0, 0.0, 0.0)
    right = Wheel("R", (0.0, -p["d"], r_r), r_r, mass=0.0, inertia=wheel_inertia)
    left = Wheel("L", (0.0, p["d"], r_l), r_l, mass=0.0, inertia=wheel_inertia)
    z = 0.5 * (r_r + r_l)
    # the ground is the mean of the contact heights: with unequal radii the
    # centres sit at r_R and r_L, both contacts at z = 0
    platform = Body("platform", p["M"], (p["l"], 0.0, z), (p["I"] / 2, p["I"] / 2, p["I"], 0, 0, 0))
    mass_doc = "total mass MTot, Table 2"
    symbols = [
        Symbolic("platform.com_x", "l", "positive", "m", "distance from O ahead to G, Table 2"),
        Symbolic("half_track", "d", "positive", "m", "half the distance between the wheels"),
        Symbolic("platform.mass", "M", "positive", "kg", mass_doc, True),
        Symbolic("platform.izz", "I", "positive", "kg m^2", "yaw inertia ITot about G", True),
    ]
    for side in "RL":
        doc = "wheel inertia about its axle"
        symbols.append(Symbolic(f"wheel_{side}.spin", "I_w", "positive", "kg m^2", doc, True))
    if variant.unequal_wheel_radii:
        symbols += [
            Symbolic("wheel_R.radius", "r_R", "positive", "m", "right wheel radius (variant)"),
            Symbolic("wheel_L.radius", "r_L", "positive", "m", "left wheel radius (variant)"),
        ]
    else:
        for side in "RL":
            symbols.append(
                Symbolic(f"wheel_{side}.radius", "r", "positive", "m", "wheel radius, Table 2")
            )
    if variant.wheel_diametral_inertia:
        doc = "each wheel's inertia about a diameter (variant)"
        for side in "RL":
            symbols.append(
                Symbolic(f"wheel_{side}.diametral", "I_wd", "nonnegative", "kg m^2", doc, True)
            )
    bodies, casters = [], []
    # a point mass each: m_p at (p_x, p_y) on the platform, m_c at (c_x, c_y)
    for what, on, height, group in (
        ("payload", variant.payload, z, bodies),
        ("caster", variant.caster, 0.0, casters),
    ):
        if not on:
            continue
        c = what[0]
        group.append(Body(what, v[f"m_{c}"], (v[f"{c}_x"], v[f"{c}_y"], height)))
        symbols += [
            Symbolic(f"{what}.mass", f"m_{c}", "nonnegative", "kg", f"{what} point mass (variant)"),
            Symbolic(f"{what}.com_x", f"{c}_x", "real", "m", f"{what} position ahead of O"),
            Symbolic(f"{what}.com_y", f"{c}_y", "real", "m", f"{what} position left of O"),
        ]
    options = [name for name, on in vars(variant).items() if on]
    name = "paper" + "".join(f"+{o}" for o in options)
    return Robot(
        name=name,
        platform=platform,
        right_wheel=right,
        left_wheel=left,
        bodies=tuple(bodies),
        casters=tuple(casters),
        symbols=tuple(symbols),
    )


def _identifier(name: str) -> str:
    out = re.sub(r"[^A-Za-z0-9_]", "_", name)
    return out if re.match(r"[A-Za-z]", out) else f"b_{out}"


def default_symbols(robot: Robot) -> tuple:
    """Readable parameter names for every quantity of a robot.

    Per rigid body (``platform`` for the platform, else the body's name made
    an identifier): ``m_<body>`` (kg), ``x_<body>``, ``y_<body>`` (m, its
    centre of mass), ``Izz_<body>`` (kg m^2, yaw inertia about it). The
    wheels: ``d`` (half track), ``r_R``, ``r_L`` (radii), ``m_wheel_R``,
    ``Ispin_R`` (about the axle), ``Idiam_R`` (about a diameter), likewise
    ``_L``. Loads, only where the description has them (non-zero):
    ``b_wheel_R`` (N m s/rad), ``c_wheel_R`` (N m), ``omega_eps`` (rad/s),
    ``F_x`` (N). Masses and inertias are mass properties.

    Examples
    --------
    >>> [s.name for s in default_symbols(paper_robot())][:4]
    ['m_platform', 'x_platform', 'y_platform', 'Izz_platform']
    """
    out: list[Symbolic] = []
    used: set = set()
    for body in robot.rigid_bodies():
        key = "platform" if body is robot.platform else body.name
        ident = _identifier(key)
        while f"m_{ident}" in used:
            ident += "_"
        used.add(f"m_{ident}")
        what = f"{body.name!r}" if key != "platform" else f"platform ({body.name!r})"
        rows = (
            ("mass", "m", "nonnegative", "kg", f"mass of {what}", True),
            ("com_x", "x", "real", "m", f"centre of mass of {what}, x", False),
            ("com_y", "y", "real", "m", f"centre of mass of {what}, y", False),
            ("izz", "Izz", "nonnegative", "kg m^2", f"yaw inertia of {what}", True),
        )
        out += [Symbolic(f"{key}.{q}", f"{n}_{ident}", *rest) for q, n, *rest in rows]
    out.append(Symbolic("half_track", "d", "positive", "m", "half the distance between wheels"))
    for side, label in (("R", "right"), ("L", "left")):
        rows = (
            ("radius", "r", "positive", "m", "radius", False),
            ("mass", "m_wheel", "nonnegative", "kg", "mass", True),
            ("spin", "Ispin", "nonnegative", "kg m^2", "inertia about its axle", True),
            ("diametral", "Idiam", "nonnegative", "kg m^2", "inertia about a diameter", True),
        )
        out += [
            Symbolic(f"wheel_{side}.{q}", f"{n}_{side}", kind, unit, f"{label} wheel {doc}", mp)
            for q, n, kind, unit, doc, mp in rows
        ]
    loads = robot.loads
    for i, side in enumerate("RL"):
        for q, n, values, unit, doc in (
            ("viscous", "b", loads.wheel_viscous, "N m s/rad", "viscous friction"),
            ("coulomb", "c", loads.wheel_coulomb, "N m", "Coulomb friction"),
        ):
            if values[i]:  # only the loads the description has
                out.append(
                    Symbolic(f"wheel_{side}.{q}", f"{n}_wheel_{side}", "nonnegative", unit, doc)
                )
    if any(loads.wheel_coulomb):
        out.append(
            Symbolic("loads.coulomb_speed", "omega_eps", "positive", "rad/s", "sgn boundary layer")
        )
    if loads.force_x:
        out.append(Symbolic("loads.force_x", "F_x", "real", "N", "constant force at O along x"))
    return tuple(out)
