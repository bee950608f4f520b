"""A robot description as a MuJoCo model (MJCF text), without MuJoCo itself.

The model is the robot of :class:`symbolic.robot.Robot` on a floor:

- ``base``: one free body in the robot frame (its origin ``O`` on the
  ground, midway between the wheel contacts), carrying the platform, the
  fixed bodies and the casters' masses, lumped as the description lumps
  them (one mass, centre of mass and inertia tensor, parallel-axis sums);
- ``wheel_R``, ``wheel_L``: the driven wheels, each on a hinge along its
  axle with a torque motor (``tau_R``, ``tau_L``, N m, gear 1), the
  description's viscous friction as joint damping and its Coulomb friction
  as joint friction loss;
- casters: a frictionless sphere per caster, touching the floor below the
  caster's centre of mass (``condim`` 1 and ``priority`` 1, so the floor's
  friction does not apply to it: MuJoCo takes the larger friction and condim
  of a pair unless a priority says otherwise). The derived model never lets
  the platform pitch; in MuJoCo something has to carry it. A side of the
  axle (ahead, behind) without a caster gets a massless sphere like it
  ``support_reach`` from ``O`` (the track width by default): a *stop*
  (``stop_back``) :data:`STOP_CLEARANCE` above the floor, which touches only
  if the robot tips, or, for a robot without casters (the paper's), a
  *support* (``support_front``) touching it on the side of the centre of
  mass. A support is never added to casters: two wheels and two touching
  casters or supports share the weight by the soft contacts' compliance
  (statically indeterminate), which would take load off the wheels;
- ``floor``: a plane with the sliding friction coefficient ``friction``.

Why a wheel touches the floor as a sphere
-----------------------------------------
A cylinder on a plane touches it at both rims: two contacts a wheel width
apart, which scrub (resist yaw) when the robot turns, and share the load
unevenly when it rolls. The derived model's wheel is a disc rolling on one
point below its centre with no resistance to turning about the vertical. A
sphere of the wheel's radius centred on the wheel touches the plane at that
one point, rolls with the same radius and, with ``condim`` 3 (sliding
friction only, no torsional or rolling friction), turns on it freely: the
contact the derived model assumes. Its inertia is the description's, not
the sphere's (the geoms carry no mass).

Inertias MuJoCo accepts
-----------------------
MuJoCo refuses a moving body whose principal moments break the triangle
inequality or whose mass is 0. The paper's wheel is massless with an
inertia about its axle only (a spin about the axle and nothing about a
diameter). Such a wheel gets a diametral moment of half its spin (a thin
disc, the least the triangle inequality allows) and a mass of
:data:`WHEEL_MASS_FLOOR`; the diametral moment added is taken off the base's
yaw inertia, which it duplicates exactly for planar motion (both only yaw
with the platform), so the robot's yaw inertia about ``O`` is unchanged;
the base's own moments about ``x`` and ``y`` (pitch and roll, which the
planar model never sees) are raised to the triangle inequality if needed,
and every moment is at least :data:`INERTIA_FLOOR`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from xml.sax.saxutils import quoteattr

import numpy as np

from symbolic.robot import Robot, inertia_matrix

__all__ = [
    "Contact",
    "robot_mjcf",
    "INERTIA_FLOOR",
    "SENSORS",
    "STOP_CLEARANCE",
    "SUPPORT_RADIUS",
    "WHEEL_MASS_FLOOR",
]

#: The mass (kg) a massless wheel gets (MuJoCo needs mass on a moving body):
#: two of 1e-6 kg add 4e-8 kg m^2 to the paper robot's yaw inertia about O
#: (5e-7 of it).
WHEEL_MASS_FLOOR = 1e-6

#: The base's sensors (``O``'s position, the robot's x axis, ``O``'s velocity
#: and the base's angular velocity, world frame), then the wheels' angles and
#: speeds (``R``, ``L``), their centres' velocities (world frame) and the
#: net contact force between each wheel and the floor (world frame, from the
#: last contact solve): ``sensordata`` in this order.
SENSORS = ("framepos", "framexaxis", "framelinvel", "frameangvel")

#: The least moment of inertia (kg m^2) of the base about an axis (MuJoCo
#: needs one on a moving body; a base of point masses has none about some).
INERTIA_FLOOR = 1e-9

#: Radius (m) of a caster's, a support's and a stop's sphere.
SUPPORT_RADIUS = 0.01

#: Height (m) of a stop above the floor: it touches only when the robot
#: pitches by more than about ``STOP_CLEARANCE / reach`` (0.4 degree for the
#: paper robot's stop 0.29 m behind O), as when it accelerates hard.
STOP_CLEARANCE = 0.002


@dataclass(frozen=True)
class Contact:
    """MuJoCo's soft-contact parameters of the wheels' and casters' contacts.

    MuJoCo's contacts are springs and dampers in constraint space: a contact
    that should not move (a wheel's contact point that should roll without
    slipping) creeps at a speed proportional to its time constant: the
    stiffer the contact (smaller ``timeconst``), the closer the wheels come
    to rolling without slip (``docs/physics.md`` has the measured numbers;
    a larger ``impratio`` changed them little).

    Attributes
    ----------
    timeconst : float
        Time constant (s) of the contact's spring-damper (``solref[0]``);
        must be at least twice the timestep (MuJoCo would silently raise it).
    dampratio : float
        Damping ratio (``solref[1]``), 1 is critical; ``> 0``.
    impratio : float
        Ratio of friction to normal impedance (MuJoCo's ``impratio``, with an
        elliptic friction cone); ``>= 1`` makes sticking stiffer.
    """

    timeconst: float = 0.004
    dampratio: float = 1.0
    impratio: float = 10.0

    def __post_init__(self) -> None:
        for name, low, strict in (("timeconst", 0.0, True), ("dampratio", 0.0, True),
                                  ("impratio", 1.0, False)):  # fmt: skip
            value = getattr(self, name)
            ok = isinstance(value, (int, float)) and not isinstance(value, bool)
            ok = ok and math.isfinite(value) and (value > low if strict else value >= low)
            if not ok:
                bound = f"> {low:g}" if strict else f">= {low:g}"
                raise ValueError(
                    f"contact.{name} = {value!r} is invalid: must be a finite number {bound}"
                )
            object.__setattr__(self, name, float(value))


def _lumped(bodies) -> tuple[float, np.ndarray, np.ndarray]:
    """``(mass, centre of mass, inertia about it)`` of rigid bodies fixed together."""
    mass = sum(b.mass for b in bodies)
    if mass <= 0:
        raise ValueError("robot: the platform, bodies and casters have no mass (kg)")
    com = sum(b.mass * np.array(b.com) for b in bodies) / mass
    inertia = np.zeros((3, 3))
    for b in bodies:
        r = np.array(b.com) - com
        inertia += inertia_matrix(b.inertia) + b.mass * (r @ r * np.eye(3) - np.outer(r, r))
    return mass, com, inertia


def _balanced(inertia: np.ndarray, name: str) -> np.ndarray:
    """The base's inertia as MuJoCo accepts it: its moments about ``x`` and
    ``y`` (pitch, roll) raised as far as the triangle inequality needs, every
    moment at least :data:`INERTIA_FLOOR`; the yaw moment ``izz``, the one
    the planar model sees, is otherwise kept."""
    out = np.array(inertia, dtype=float)
    for i in range(3):
        out[i, i] = max(out[i, i], INERTIA_FLOOR)
    ixx, iyy, izz = np.diag(out)
    dx = dy = max(0.0, 0.5 * (izz - ixx - iyy))
    dy += max(0.0, (ixx + dx) - (iyy + dy) - izz)
    dx += max(0.0, (iyy + dy) - (ixx + dx) - izz)
    out[0, 0] += dx
    out[1, 1] += dy
    moments = np.linalg.eigvalsh(out)
    if moments[0] <= 0 or moments[2] > (moments[0] + moments[1]) * (1 + 1e-9):
        raise ValueError(
            f"robot {name!r}: its base's principal moments of inertia {moments.tolist()} "
            "kg m^2 are not ones MuJoCo accepts (positive, meeting the triangle inequality)"
        )
    return out


def _vec(values) -> str:
    return " ".join(f"{float(v):.17g}" for v in values)


def _full(matrix: np.ndarray) -> str:
    """MJCF ``fullinertia``: ``ixx iyy izz ixy ixz iyz``."""
    m = matrix
    return _vec((m[0, 0], m[1, 1], m[2, 2], m[0, 1], m[0, 2], m[1, 2]))


def _wheel_inertia(wheel) -> tuple[float, np.ndarray, float]:
    """``(mass, inertia about its centre of mass, yaw inertia added)`` of a wheel
    as MuJoCo gets it (module doc: a massless, flat wheel made a thin disc)."""
    a = np.array(wheel.axle)
    diametral = max(wheel.diametral, 0.5 * wheel.spin)
    inertia = wheel.spin * np.outer(a, a) + diametral * (np.eye(3) - np.outer(a, a))
    added = (diametral - wheel.diametral) * (1.0 - a[2] ** 2)
    return max(wheel.mass, WHEEL_MASS_FLOOR), inertia, added


def _supports(robot: Robot, com_x: float, reach: float) -> list[tuple[str, float, float, float]]:
    """``(name, x, y, clearance)`` of the frictionless spheres the base rests on
    (module doc): the casters, then on each side of the axle without one a
    stop :data:`STOP_CLEARANCE` above the floor ``reach`` from ``O``, or, for
    a robot without casters, a support touching the floor on the side of its
    centre of mass."""
    out = [(f"caster_{c.name}", c.com[0], c.com[1], 0.0) for c in robot.casters]
    for sign, side in ((1.0, "front"), (-1.0, "back")):
        if not any(sign * x > 0 for _, x, _, _ in out):
            carries = sign * com_x > 0 and not robot.casters
            name, lift = (f"support_{side}", 0.0) if carries else (f"stop_{side}", STOP_CLEARANCE)
            out.append((name, sign * reach, 0.0, lift))
    return out


def robot_mjcf(
    robot: Robot,
    *,
    friction: float,
    timestep: float,
    contact: Contact = Contact(),
    support_reach: float | None = None,
) -> str:
    """The MJCF text of ``robot`` on a floor (module doc).

    Parameters
    ----------
    robot : symbolic.robot.Robot
    friction : float
        Sliding friction coefficient of the wheels on the floor (-).
    timestep : float
        MuJoCo's timestep (s).
    contact : Contact
        Soft-contact parameters.
    support_reach : float, optional
        Distance (m) from ``O`` along ``x`` of the supports and stops of a
        robot without casters; the track width ``2 d`` by default.

    Returns
    -------
    str
        The model, with bodies ``base``, ``wheel_R``, ``wheel_L``, joints
        ``wheel_R``, ``wheel_L``, actuators ``tau_R``, ``tau_L`` and geoms
        ``floor``, ``wheel_R``, ``wheel_L`` and one per caster or support.
    """
    wheels = [(side, w, *_wheel_inertia(w)) for side, w in zip("RL", robot.wheels)]
    mass, com, inertia = _lumped(robot.rigid_bodies())
    yaw = inertia[2, 2]
    inertia[2, 2] -= sum(added for *_, added in wheels)
    if inertia[2, 2] < 0:
        raise ValueError(
            f"robot {robot.name!r}: its platform's yaw inertia {yaw:.4g} kg m^2 cannot hold "
            "the diametral inertia MuJoCo's wheels need; give the wheels their inertia "
            "about a diameter"
        )
    inertia = _balanced(inertia, robot.name)
    solref = f"{contact.timeconst:.17g} {contact.dampratio:.17g}"
    geom = 'contype="2" conaffinity="1" solref=' + quoteattr(solref)
    lines = [
        f"<mujoco model={quoteattr(robot.name)}>",
        '  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>',
        f'  <option timestep="{timestep:.17g}" integrator="implicitfast" cone="elliptic" '
        f'impratio="{contact.impratio:.17g}">',
        '    <flag energy="enable"/>',
        "  </option>",
        "  <worldbody>",
        f'    <geom name="floor" type="plane" size="0 0 1" contype="1" conaffinity="2" '
        f'condim="3" friction="{friction:.17g} 0 0" solref={quoteattr(solref)}/>',
        '    <body name="base" pos="0 0 0">',
        '      <freejoint name="base"/>',
        f'      <inertial pos="{_vec(com)}" mass="{mass:.17g}" fullinertia="{_full(inertia)}"/>',
    ]
    reach = 2.0 * robot.half_track if support_reach is None else support_reach
    if reach <= abs(com[0]):
        raise ValueError(
            f"support_reach = {reach!r} m is invalid: must be beyond the centre of mass, "
            f"> {abs(com[0]):.4g} m from O"
        )
    for name, x, y, clearance in _supports(robot, com[0], reach):
        lines.append(
            f'      <geom name={quoteattr(name)} type="sphere" size="{SUPPORT_RADIUS:.17g}" '
            f'pos="{_vec((x, y, SUPPORT_RADIUS + clearance))}" {geom} '
            'condim="1" priority="1" friction="0 0 0"/>'
        )
    for side, wheel, w_mass, w_inertia, _ in wheels:
        offset = wheel.axial_offset * np.array(wheel.axle)
        lines += [
            f'      <body name="wheel_{side}" pos="{_vec(wheel.centre)}">',
            f'        <joint name="wheel_{side}" type="hinge" axis="{_vec(wheel.axle)}" '
            f'damping="{robot.loads.wheel_viscous["RL".index(side)]:.17g}" '
            f'frictionloss="{robot.loads.wheel_coulomb["RL".index(side)]:.17g}"/>',
            f'        <inertial pos="{_vec(offset)}" mass="{w_mass:.17g}" '
            f'fullinertia="{_full(w_inertia)}"/>',
            f'        <geom name="wheel_{side}" type="sphere" size="{wheel.radius:.17g}" {geom} '
            f'condim="3" friction="{friction:.17g} 0 0"/>',
            "      </body>",
        ]
    limit = robot.torque_limit
    ctrl = f' ctrlrange="{-limit:.17g} {limit:.17g}"' if math.isfinite(limit) else ""
    lines += [
        "    </body>",
        "  </worldbody>",
        "  <actuator>",
        *(f'    <motor name="tau_{side}" joint="wheel_{side}" gear="1"{ctrl}/>' for side in "RL"),
        "  </actuator>",
        "  <sensor>",
        *(f'    <{kind} name="base_{kind}" objtype="xbody" objname="base"/>' for kind in SENSORS),
        *(
            f'    <{kind} name="{kind}_{side}" joint="wheel_{side}"/>'
            for kind in ("jointpos", "jointvel")
            for side in "RL"
        ),
        *(
            f'    <framelinvel name="framelinvel_{side}" objtype="xbody" objname="wheel_{side}"/>'
            for side in "RL"
        ),
        *(
            f'    <contact name="contact_{side}" geom1="wheel_{side}" geom2="floor" data="force" '
            'reduce="netforce" num="1"/>'
            for side in "RL"
        ),
        "  </sensor>",
        "</mujoco>",
    ]
    return "\n".join(lines) + "\n"
