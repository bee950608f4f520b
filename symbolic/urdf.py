"""Read a differential-drive robot from a URDF file into a :class:`~symbolic.robot.Robot`.

The file is parsed with ``defusedxml`` (an untrusted file cannot declare
entities, expand them or make the parser reach the network) and nothing in it
is evaluated. Conventions (those of ROS REP 103 and the URDF specification):

- the root link's axes are the robot's (x forward, y left, z up); the root
  may be a massless footprint;
- joint origins ``xyz`` (m) and ``rpy`` (rad, ``R = Rz(yaw) Ry(pitch) Rx(roll)``)
  are read exactly as written: ``rpy = -1.57`` is not ``-pi/2``;
- every joint is taken at its zero position; fixed joints are merged (masses
  added, centres of mass composed, inertia tensors rotated into the robot's
  axes and moved with the parallel-axis theorem);
- the driven wheels are the two ``continuous``/``revolute`` joints on the
  base (the root and what is fixed to it) whose axes lie along ±y, or the
  ones named (by joint or child link name); each wheel is its child link and
  everything fixed below it; a ``<mimic>`` joint and a ``revolute`` one whose
  limits leave no range (``lower`` and ``upper`` default to 0) are not;
- numbers are XML Schema decimal doubles (no ``1_0``, ``nan``, ``inf``, hex)
  within the ranges of a wheeled robot: masses, lengths, inertias, the
  wheel radius and the track, the counts of links and joints (the constants
  below; docs/robots.md, "Numbers in a URDF file"); a file in millimetres
  is refused;
- the platform is the first link with mass reached from the root through
  fixed joints; every other link with mass on the base is a fixed body of
  the description, under its link name;
- every other movable joint is frozen at zero and its subtree lumped into one
  body of the description's ``casters`` (a passive caster's swivel and wheel,
  a pan-tilt head …): their own motion is neglected;
- a wheel's radius is its collision cylinder's (unless given), its torque
  limit ``<limit effort>`` and its friction ``<dynamics damping friction>``;
- links without ``<inertial>`` are massless; collision boxes of the base are
  kept for drawing.

The origin of the description is then moved to ``O``, the midpoint of the
wheels' contact points (each straight below its wheel centre by its radius).
An axle tilted by an ``rpy`` written to a few digits is kept exactly as
written (``docs/robots.md``).
"""

from __future__ import annotations

import math
import numbers
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from symbolic.robot import (
    AXLE_TOLERANCE,
    MAX_BODIES,
    Body,
    Box,
    Loads,
    Robot,
    Wheel,
    inertia_tuple,
    principal_moments,
)

__all__ = ["load_urdf", "rpy_matrix"]

# The numbers a URDF file may hold (docs/robots.md, "Numbers in a URDF file"):
# past these a file is in other units, damaged or hostile, not a robot.
MAX_FILE_BYTES = 10_000_000  # a URDF names its meshes, it does not hold them
MAX_ELEMENTS = MAX_BODIES  # <link>s, and <joint>s: each link is a body to derive
MASS_RANGE = (1e-9, 1e5)  # kg: below a microgram, above 100 t
MAX_LENGTH = 100.0  # m: every coordinate and size
MAX_INERTIA = 1e6  # kg m^2: 100 t at 3 m
MAX_WHEEL_RADIUS = 2.0  # m: the largest tyres (mining trucks) are about 4 m across
MAX_HALF_TRACK = 10.0  # m
# XML Schema's decimal double without INF/NaN: ASCII digits, no '_', no hex
_DECIMAL = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_UNITS = "the file may be in millimetres or centimetres (URDF lengths are metres)"

_XACRO_NS = "{http://www.ros.org/wiki/xacro}"
_MOVABLE = ("continuous", "revolute", "prismatic")
_KNOWN = ("fixed", "continuous", "revolute", "prismatic", "floating", "planar")


def rpy_matrix(rpy) -> np.ndarray:
    """The rotation ``Rz(yaw) Ry(pitch) Rx(roll)`` of URDF's ``rpy`` (rad)."""
    r, p, y = (float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


@dataclass
class _Link:
    name: str
    mass: float = 0.0
    com: np.ndarray = field(default_factory=lambda: np.zeros(3))  # link frame
    inertia: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))  # link axes, about com
    collisions: list = field(default_factory=list)  # (rotation, position, kind, dims)


@dataclass
class _Joint:
    name: str
    type: str
    parent: str
    child: str
    rotation: np.ndarray
    position: np.ndarray
    axis: np.ndarray
    effort: float | None = None
    damping: float = 0.0
    friction: float = 0.0
    lower: float = 0.0  # rad (m): the URDF spec's defaults
    upper: float = 0.0
    mimic: str | None = None  # the joint it follows


def _floats(
    text: str | None, n: int, where: str, default=None, bounds=None, unit: str = ""
) -> np.ndarray:
    """``n`` decimal numbers of an attribute, each within ``bounds`` (lo, hi) if given."""
    if text is None:
        if default is None:
            raise ValueError(f"{where}: missing (need {n} numbers)")
        return np.array(default, dtype=float)
    parts = text.split()
    if len(parts) != n or not all(_DECIMAL.fullmatch(p) for p in parts):
        raise ValueError(
            f"{where} = {text!r} is invalid: need {n} decimal numbers "
            "(digits, a point, an exponent; no '_', nan, inf or hex)"
        )
    values = np.array([float(p) for p in parts])
    if not np.isfinite(values).all():  # 1e999 overflows
        raise ValueError(f"{where} = {text!r} is invalid: need {n} finite numbers")
    if bounds is not None:
        lo, hi = bounds
        bad = [v for v in values if not lo <= v <= hi]
        if bad:
            hint = f"; {_UNITS}" if unit == "m" and max(abs(v) for v in bad) > hi else ""
            raise ValueError(
                f"{where} = {text!r} is invalid: must be in [{lo:g}, {hi:g}] {unit}{hint}"
            )
    return values


def _float(element, attr: str, where: str, default=None, bounds=None, unit: str = "") -> float:
    text = element.get(attr) if element is not None else None
    if text is None:
        if default is None:
            raise ValueError(f"{where}: attribute {attr!r} missing")
        return float(default)
    return float(_floats(text, 1, f"{where} {attr}", bounds=bounds, unit=unit)[0])


def _length(element, attr: str, where: str, default=None) -> float:
    """A size (m): 0 to MAX_LENGTH."""
    return _float(element, attr, where, default, (0.0, MAX_LENGTH), "m")


def _origin(element, where: str) -> tuple[np.ndarray, np.ndarray]:
    origin = element.find("origin") if element is not None else None
    if origin is None:
        return np.eye(3), np.zeros(3)
    xyz = _floats(
        origin.get("xyz"), 3, f"{where} origin xyz", (0, 0, 0), (-MAX_LENGTH, MAX_LENGTH), "m"
    )
    rpy = _floats(origin.get("rpy"), 3, f"{where} origin rpy", (0, 0, 0))
    return rpy_matrix(rpy), xyz


def _parse(path: Path):
    from xml.etree.ElementTree import ParseError

    import defusedxml
    import defusedxml.ElementTree as DET

    try:
        if not path.is_file():  # a directory, a FIFO or /dev/zero is no URDF
            if not path.exists():
                raise FileNotFoundError
            raise ValueError(f"URDF file {str(path)!r} is not a regular file")
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ValueError(
                f"URDF file {str(path)!r} is {size} bytes: at most {MAX_FILE_BYTES} are read "
                "(a URDF names its meshes, it does not hold them)"
            )
        data = path.read_bytes()
    except FileNotFoundError:
        raise ValueError(f"URDF file {str(path)!r} not found") from None
    except OSError as exc:
        raise ValueError(f"URDF file {str(path)!r} cannot be read: {exc}") from None
    try:
        return DET.fromstring(data)
    except defusedxml.DefusedXmlException as exc:
        raise ValueError(
            f"URDF file {str(path)!r} refused: {exc} (entity declarations and external "
            "references are not read)"
        ) from None
    except ParseError as exc:
        if b"xacro" in data and "prefix" in str(exc):
            raise ValueError(
                f"URDF file {str(path)!r} holds unexpanded xacro (xacro: tags); "
                "run xacro on it first"
            ) from None
        raise ValueError(f"URDF file {str(path)!r} is not XML: {exc}") from None


def _context(element, parents: dict) -> str:
    while element is not None:
        if element.tag in ("link", "joint") and element.get("name"):
            return f"{element.tag} {element.get('name')!r}"
        element = parents.get(element)
    return "the robot"


def _check_xacro(root, path: Path) -> None:
    parents = {child: parent for parent in root.iter() for child in parent}
    for element in root.iter():
        tag = element.tag if isinstance(element.tag, str) else ""
        if tag.startswith(_XACRO_NS) or tag.startswith("xacro:"):
            raise ValueError(
                f"URDF file {str(path)!r}: unexpanded xacro tag "
                f"<{tag.replace(_XACRO_NS, 'xacro:')}> in {_context(element, parents)}; "
                "run xacro on it first"
            )
        for attr, value in element.attrib.items():
            if "${" in value or "$(" in value or attr.startswith(_XACRO_NS):
                raise ValueError(
                    f"URDF file {str(path)!r}: unexpanded xacro {attr}={value!r} in "
                    f"{_context(element, parents)}; run xacro on it first"
                )
        if element.text and "${" in element.text:
            raise ValueError(
                f"URDF file {str(path)!r}: unexpanded xacro text {element.text.strip()!r} in "
                f"{_context(element, parents)}; run xacro on it first"
            )


def _check_size(root, path: Path) -> None:
    """Refuse a file with more links or joints than can be derived, before any work."""
    for tag in ("link", "joint"):
        count = len(root.findall(tag))
        if count > MAX_ELEMENTS:
            raise ValueError(
                f"URDF file {str(path)!r} has {count} <{tag}>s: at most {MAX_ELEMENTS} "
                "(the derivation takes 23 s for 100 bodies)"
            )


def _check_inertia(mass: float, inertia: np.ndarray, where: str) -> None:
    lo, hi = MASS_RANGE
    if not (math.isfinite(mass) and lo <= mass <= hi):
        raise ValueError(f"{where}: mass = {mass!r} is invalid: must be in [{lo:g}, {hi:g}] kg")
    eig = principal_moments(inertia_tuple(inertia), f"{where}: inertia")
    scale = max(float(np.abs(eig).sum()), 1e-300)
    a, b, c = eig
    if c > a + b + 1e-6 * scale:
        raise ValueError(
            f"{where}: inertia violates the triangle inequality: principal moments "
            f"{[a, b, c]} kg m^2 ({c} > {a} + {b}), no rigid body has it"
        )


def _named(root, tag: str):
    """``(name, element)`` of every ``<tag>``: each must have a name, and only one."""
    seen: set = set()
    for el in root.findall(tag):
        name = el.get("name")
        if not name:
            raise ValueError(f"a <{tag}> has no name")
        if name in seen:
            raise ValueError(f"{tag} {name!r} is defined twice")
        seen.add(name)
        yield name, el


def _read_links(root) -> dict:
    links: dict = {}
    for name, el in _named(root, "link"):
        link = _Link(name)
        inertial = el.find("inertial")
        where = f"link {name!r}"
        if inertial is not None:
            mass_el = inertial.find("mass")
            if mass_el is None:
                raise ValueError(f"{where}: <inertial> has no <mass>")
            mass = _float(mass_el, "value", f"{where} mass")
            rot, xyz = _origin(inertial, f"{where} inertial")
            inertia_el = inertial.find("inertia")
            names = ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")
            bounds = (-MAX_INERTIA, MAX_INERTIA)
            comps = [
                _float(inertia_el, k, f"{where} inertia", 0.0, bounds, "kg m^2") for k in names
            ]
            local = np.array(
                [
                    [comps[0], comps[3], comps[4]],
                    [comps[3], comps[1], comps[5]],
                    [comps[4], comps[5], comps[2]],
                ]
            )
            _check_inertia(mass, local, where)
            link.mass, link.com, link.inertia = mass, xyz, rot @ local @ rot.T
        for col in el.findall("collision"):
            rot, xyz = _origin(col, f"{where} collision")
            geometry = col.find("geometry")
            if geometry is None:
                continue
            for shape in geometry:
                if shape.tag == "cylinder":
                    dims = (
                        _length(shape, "radius", f"{where} collision cylinder"),
                        _length(shape, "length", f"{where} collision cylinder", 0.0),
                    )
                elif shape.tag == "box":
                    size = shape.get("size")
                    bounds = (0.0, MAX_LENGTH)
                    dims = tuple(_floats(size, 3, f"{where} collision box size", None, bounds, "m"))
                else:
                    continue
                link.collisions.append((rot, xyz, shape.tag, dims))
        links[name] = link
    return links


def _read_joints(root, links: dict) -> dict:
    joints: dict = {}
    for name, el in _named(root, "joint"):
        kind = el.get("type")
        where = f"joint {name!r}"
        if kind in ("floating", "planar"):
            raise ValueError(
                f"{where} is {kind}: a differential drive's base moves by its wheels, "
                "a URDF for it has no floating or planar joint"
            )
        if kind not in _KNOWN:
            raise ValueError(f"{where}: type = {kind!r} is invalid: must be one of {_KNOWN}")
        parent_el, child_el = el.find("parent"), el.find("child")
        parent = parent_el.get("link") if parent_el is not None else None
        child = child_el.get("link") if child_el is not None else None
        for role, link in (("parent", parent), ("child", child)):
            if link not in links:
                raise ValueError(f"{where}: {role} link {link!r} is not defined")
        rot, xyz = _origin(el, where)
        axis = _floats(
            el.find("axis").get("xyz") if el.find("axis") is not None else None,
            3,
            f"{where} axis",
            (1, 0, 0),
        )
        if kind != "fixed" and np.linalg.norm(axis) == 0:
            raise ValueError(f"{where}: axis = {axis.tolist()} is the zero vector")
        joint = _Joint(name, kind, parent, child, rot, xyz, axis)
        limit = el.find("limit")
        if limit is not None and limit.get("effort") is not None:
            effort = _float(limit, "effort", f"{where} limit")
            if effort < 0:
                raise ValueError(f"{where}: limit effort = {effort} is invalid: must be >= 0")
            joint.effort = effort if effort > 0 else None  # 0: not given
        if limit is not None:
            joint.lower = _float(limit, "lower", f"{where} limit", 0.0)
            joint.upper = _float(limit, "upper", f"{where} limit", 0.0)
            if kind in ("revolute", "prismatic") and joint.lower > joint.upper:
                raise ValueError(
                    f"{where}: limit lower = {joint.lower} > upper = {joint.upper}: "
                    "must be lower <= upper"
                )
        mimic = el.find("mimic")
        if mimic is not None:
            joint.mimic = mimic.get("joint") or "?"
        dynamics = el.find("dynamics")
        if dynamics is not None:
            joint.damping = _float(dynamics, "damping", f"{where} dynamics", 0.0)
            joint.friction = _float(dynamics, "friction", f"{where} dynamics", 0.0)
            for attr in ("damping", "friction"):
                if getattr(joint, attr) < 0:
                    raise ValueError(
                        f"{where}: dynamics {attr} = {getattr(joint, attr)} must be >= 0"
                    )
        joints[name] = joint
    return joints


def _tree(links: dict, joints: dict):
    by_child: dict = {}
    for joint in joints.values():
        if joint.child in by_child:
            raise ValueError(
                f"link {joint.child!r} has two parent joints "
                f"({by_child[joint.child].name!r}, {joint.name!r})"
            )
        by_child[joint.child] = joint
    roots = [name for name in links if name not in by_child]
    if len(roots) != 1:
        raise ValueError(f"the URDF must have one root link, found {roots or 'none (a loop)'}")
    children: dict = {name: [] for name in links}
    for joint in joints.values():
        children[joint.parent].append(joint)
    # poses at zero joint positions, in the root frame
    pose = {roots[0]: (np.eye(3), np.zeros(3))}
    order = [roots[0]]
    for name in order:
        rot, pos = pose[name]
        for joint in children[name]:
            pose[joint.child] = (rot @ joint.rotation, pos + rot @ joint.position)
            order.append(joint.child)
    missing = sorted(set(links) - set(pose))
    if missing:
        raise ValueError(f"links {missing} are not connected to the root (a loop of joints)")
    return roots[0], children, by_child, pose, order


def _subtree(start: str, children: dict) -> list:
    out = [start]
    for name in out:
        out.extend(j.child for j in children[name])
    return out


def _merge(names, links: dict, pose: dict) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass (kg), centre of mass (root frame, m) and inertia about it (root axes)."""
    parts = []
    for name in names:
        link = links[name]
        if link.mass == 0:
            continue
        rot, pos = pose[name]
        parts.append((link.mass, pos + rot @ link.com, rot @ link.inertia @ rot.T))
    mass = sum(p[0] for p in parts)
    if mass == 0:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    com = sum(p[0] * p[1] for p in parts) / mass
    inertia = np.zeros((3, 3))
    for m, c, i in parts:
        r = c - com
        inertia += i + m * (r @ r * np.eye(3) - np.outer(r, r))
    return mass, com, inertia


def _not_driven(joint: _Joint) -> str | None:
    """Why a joint cannot be a driven wheel's (None if it can)."""
    if joint.type not in ("continuous", "revolute"):
        return f"is {joint.type}, a driven wheel's joint must be continuous or revolute"
    if joint.mimic is not None:
        return f"mimics joint {joint.mimic!r}: a driven wheel turns by its own torque"
    if joint.type == "revolute" and joint.upper <= joint.lower:
        return (
            f"is revolute with limits lower = {joint.lower:g}, upper = {joint.upper:g} rad "
            "(0 when not written): it cannot turn"
        )
    return None


def _find_wheel(name: str, joints: dict, role: str) -> _Joint:
    joint = joints.get(name)
    if joint is None:
        joint = next((j for j in joints.values() if j.child == name), None)
    if joint is None:
        raise ValueError(f"{role} = {name!r}: no joint or child link of that name")
    reason = _not_driven(joint)
    if reason:
        raise ValueError(f"{role} = {name!r}: joint {joint.name!r} {reason}")
    return joint


def _axis_in_root(joint: _Joint, pose: dict) -> np.ndarray:
    rot = pose[joint.parent][0] @ joint.rotation
    axis = rot @ joint.axis
    return axis / np.linalg.norm(axis)


def _wheel_position(joint: _Joint, pose: dict) -> np.ndarray:
    rot, pos = pose[joint.parent]
    return pos + rot @ joint.position


def _choose_wheels(joints, base, pose, right_name, left_name):
    on_base = [j for j in joints.values() if j.type in ("continuous", "revolute")]
    candidates = []
    for joint in on_base:
        if joint.parent not in base or _not_driven(joint):
            continue
        axis = _axis_in_root(joint, pose)
        if math.acos(min(1.0, abs(axis[1]))) <= AXLE_TOLERANCE:
            candidates.append(joint)
    chosen = {}
    for role, name in (("right_wheel", right_name), ("left_wheel", left_name)):
        if name is None:
            continue
        joint = _find_wheel(name, joints, role)
        if joint.parent not in base:
            raise ValueError(
                f"{role} = {name!r}: joint {joint.name!r} hangs from link {joint.parent!r}, "
                "which moves relative to the base (the root and the links fixed to it): "
                "a driven wheel must be on the base"
            )
        chosen[role] = joint
    if len(chosen) == 2:
        return chosen["right_wheel"], chosen["left_wheel"]
    right = [j for j in candidates if _wheel_position(j, pose)[1] < 0]
    left = [j for j in candidates if _wheel_position(j, pose)[1] > 0]
    if "right_wheel" in chosen:
        right = [chosen["right_wheel"]]
    if "left_wheel" in chosen:
        left = [chosen["left_wheel"]]
    pairs = []
    for r in right:
        for lj in left:
            pr, pl = _wheel_position(r, pose), _wheel_position(lj, pose)
            if abs(pr[0] - pl[0]) <= AXLE_TOLERANCE * abs(pl[1] - pr[1]):
                pairs.append((r, lj))
    names = [j.name for j in on_base]
    if not pairs:
        excluded = "".join(
            f"; joint {j.name!r} {_not_driven(j)}" for j in on_base if _not_driven(j)
        )
        raise ValueError(
            "no two coaxial driven wheels: need a continuous or revolute joint on the base "
            "on each side with its axis along y and the wheel centres on one axle; "
            f"continuous/revolute joints found: {names}{excluded}"
        )
    if len(pairs) > 1:
        listed = [(r.name, lj.name) for r, lj in pairs]
        raise ValueError(
            f"driven wheels are ambiguous, candidate pairs {listed}: name them with "
            "right_wheel= and left_wheel="
        )
    return pairs[0]


def _check_name(value, role: str) -> None:
    if value is not None and not (isinstance(value, str) and value):
        raise TypeError(
            f"{role} = {value!r} is invalid: must be a joint or child link name "
            "(a non-empty str) or None"
        )


def _given_radii(given) -> tuple | None:
    """``wheel_radius=`` as (right, left) in metres, or None."""
    if given is None:
        return None
    values = given if isinstance(given, (tuple, list)) else (given, given)
    if len(values) != 2:
        raise ValueError(
            f"wheel_radius = {given!r} is invalid: give one radius or two (right, left), "
            f"not {len(values)}"
        )
    for value in values:
        # bool is an int and "0.1" converts: neither is a radius
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise TypeError(
                f"wheel_radius = {given!r} is invalid: must be a number (m) or two numbers "
                f"(right, left), got {type(value).__name__}"
            )
        if not 0 < value <= MAX_WHEEL_RADIUS:
            raise ValueError(
                f"wheel_radius = {given!r} is invalid: must be in (0, {MAX_WHEEL_RADIUS:g}] m"
            )
    return tuple(float(v) for v in values)


def _radius(joint: _Joint, wheel_links: list, links: dict, given: float | None):
    """The wheel's radius (``given`` or its collision cylinder's) and width (m)."""
    for name in wheel_links:
        for _, _, kind, dims in links[name].collisions:
            if kind == "cylinder":
                if given is not None:
                    return given, dims[1]
                if not 0 < dims[0] <= MAX_WHEEL_RADIUS:
                    raise ValueError(
                        f"link {name!r}: collision cylinder radius = {dims[0]} is invalid as "
                        f"a wheel's: must be in (0, {MAX_WHEEL_RADIUS:g}] m"
                        + (f"; {_UNITS}" if dims[0] > MAX_WHEEL_RADIUS else "")
                    )
                return dims[0], dims[1]
    if given is not None:
        return given, 0.0
    raise ValueError(
        f"wheel joint {joint.name!r}: link {joint.child!r} has no collision cylinder "
        "to give its radius; pass wheel_radius="
    )


def load_urdf(
    path,
    *,
    right_wheel: str | None = None,
    left_wheel: str | None = None,
    wheel_radius: float | tuple[float, float] | None = None,
) -> Robot:
    """Read a differential-drive robot from a URDF file.

    Parameters
    ----------
    path : str or Path
        The URDF file (plain URDF: expand xacro first).
    right_wheel, left_wheel : str, optional
        The driven wheels' joint names or child link names; by default the
        two continuous/revolute joints on the base with axes along ±y.
    wheel_radius : float or (float, float), optional
        The wheel radius (m, in (0, 2]), or the right and left ones; by
        default each wheel link's collision cylinder radius.

    Returns
    -------
    Robot
        In the robot frame (origin at the midpoint of the contact points).
        The derived model's parameters are named per body
        (:func:`symbolic.robot.default_symbols`).

    Raises
    ------
    TypeError
        For a keyword argument of the wrong type: a wheel name that is not a
        non-empty str, a ``wheel_radius`` that is a bool or a str.
    ValueError
        For anything that cannot be a differential drive, naming the link or
        joint: an empty path, a missing file, not a regular file, over
        10 MB or not XML, more than 100 links or joints, a number that is
        not decimal or past its range (a file in millimetres), unexpanded
        xacro, a floating or planar joint, an inertia that is not positive
        semi-definite or breaks the triangle inequality, no two coaxial
        driven wheels (or an ambiguous choice), a named wheel that is not on
        the base, mimics a joint or cannot turn, a missing wheel radius, a
        ``wheel_radius`` of other than one or two numbers.

    Examples
    --------
    >>> from pathlib import Path
    >>> fixtures = Path(__file__).parents[1] / "tests" / "fixtures" / "urdf"
    >>> robot = load_urdf(fixtures / "paper.urdf")
    >>> round(robot.total_mass(), 6), round(robot.half_track, 6)
    (6.64, 0.145)
    """
    if isinstance(path, bytes) or not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path = {path!r} is invalid: must be a str or a path")
    if not os.fspath(path):
        raise ValueError("path = '' is empty: give a URDF file")
    _check_name(right_wheel, "right_wheel")
    _check_name(left_wheel, "left_wheel")
    radii = _given_radii(wheel_radius)
    path = Path(path)
    root_el = _parse(path)
    _check_size(root_el, path)
    _check_xacro(root_el, path)
    if root_el.tag != "robot":
        raise ValueError(f"URDF file {str(path)!r}: root element <{root_el.tag}>, not <robot>")
    links = _read_links(root_el)
    if not links:
        raise ValueError(f"URDF file {str(path)!r} has no links")
    joints = _read_joints(root_el, links)
    root, children, by_child, pose, order = _tree(links, joints)

    base = [root]
    for name in base:
        base.extend(j.child for j in children[name] if j.type == "fixed")
    base_set = set(base)
    right_j, left_j = _choose_wheels(joints, base_set, pose, right_wheel, left_wheel)

    wheels = []
    for side, joint in enumerate((right_j, left_j)):
        members = _subtree(joint.child, children)
        mass, com, inertia = _merge(members, links, pose)
        centre = _wheel_position(joint, pose)
        axis = _axis_in_root(joint, pose)
        sign = 1 if axis[1] > 0 else -1
        radius, width = _radius(joint, members, links, None if radii is None else radii[side])
        wheels.append(
            dict(
                name=joint.name,
                centre=centre,
                axle=tuple(sign * axis),
                radius=radius,
                mass=mass,
                com=com if mass > 0 else centre,
                inertia=inertia_tuple(inertia),
                width=width,
                joint_sign=sign,
            )
        )
    if wheels[0]["centre"][1] > wheels[1]["centre"][1]:
        raise ValueError(
            f"right_wheel {right_j.name!r} is at y = {wheels[0]['centre'][1]} m, left of "
            f"left_wheel {left_j.name!r} at y = {wheels[1]['centre'][1]} m"
        )
    half_track = 0.5 * abs(wheels[1]["centre"][1] - wheels[0]["centre"][1])
    if half_track > MAX_HALF_TRACK:
        raise ValueError(
            f"URDF file {str(path)!r}: wheels {right_j.name!r} and {left_j.name!r} are "
            f"{2 * half_track:g} m apart: the track must be at most {2 * MAX_HALF_TRACK:g} m; "
            f"{_UNITS}"
        )

    # O: the midpoint of the contact points, each below its wheel centre
    contacts = [w["centre"] - np.array([0.0, 0.0, w["radius"]]) for w in wheels]
    origin = 0.5 * (contacts[0] + contacts[1])

    def at_o(point) -> tuple:
        return tuple(float(c) for c in np.asarray(point) - origin)

    wheel_links = set(_subtree(right_j.child, children)) | set(_subtree(left_j.child, children))
    bodies, casters = [], []
    for name in base:
        if links[name].mass > 0:
            mass, com, inertia = _merge([name], links, pose)
            bodies.append(Body(name, mass, at_o(com), inertia_tuple(inertia)))
    for name in base:
        for joint in children[name]:
            if joint.type == "fixed" or joint.child in wheel_links:
                continue
            mass, com, inertia = _merge(_subtree(joint.child, children), links, pose)
            if mass > 0:
                casters.append(Body(joint.child, mass, at_o(com), inertia_tuple(inertia)))
    if bodies:
        platform, bodies = bodies[0], bodies[1:]
    else:
        platform = Body(root, 0.0, at_o(np.zeros(3)))

    footprint = []
    for name in base:
        rot_l, pos_l = pose[name]
        for rot, xyz, kind, dims in links[name].collisions:
            if kind == "box":
                rotation = rot_l @ rot
                footprint.append(
                    Box(name, at_o(pos_l + rot_l @ xyz), dims, tuple(rotation.ravel()))
                )

    right, left = (
        Wheel(
            w["name"],
            at_o(w["centre"]),
            w["radius"],
            axle=w["axle"],
            mass=w["mass"],
            com=at_o(w["com"]),
            inertia=w["inertia"],
            width=w["width"],
            joint_sign=w["joint_sign"],
        )
        for w in wheels
    )
    efforts = [j.effort for j in (right_j, left_j) if j.effort is not None]
    return Robot(
        name=root_el.get("name") or path.stem,
        platform=platform,
        right_wheel=right,
        left_wheel=left,
        bodies=tuple(bodies),
        casters=tuple(casters),
        loads=Loads(
            wheel_viscous=(right_j.damping, left_j.damping),
            wheel_coulomb=(right_j.friction, left_j.friction),
        ),
        torque_limit=min(efforts) if efforts else math.inf,
        footprint=tuple(footprint),
    )
