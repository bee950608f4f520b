"""load_urdf: what it reads, how it merges, and what it refuses (with names)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import sympy as sm

from symbolic.robot import inertia_matrix
from symbolic.urdf import load_urdf, rpy_matrix
from symbolic.wmr_model import wmr_model

FIXTURES = Path(__file__).parent / "fixtures" / "urdf"

WHEEL = """
  <joint name="{side}_joint" type="{kind}">
    <parent link="{parent}"/><child link="{side}_wheel"/>
    <origin xyz="{x} {y} 0" rpy="{rpy}"/><axis xyz="{axis}"/>
    <limit effort="{effort}" velocity="10"/>
  </joint>
  <link name="{side}_wheel">
    <inertial><mass value="0.5"/>
      <inertia ixx="0.001" iyy="0.002" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial>
    {collision}
  </link>"""
CYLINDER = (
    '<collision><origin rpy="1.5707963267948966 0 0"/>'
    '<geometry><cylinder radius="0.1" length="0.03"/></geometry></collision>'
)


def make(
    tmp_path,
    base_inertial='<inertial><mass value="5"/><inertia ixx="0.1" iyy="0.1" izz="0.15"/></inertial>',
    extra="",
    wheels=True,
    parent="base_link",
    kind="continuous",
    collision=CYLINDER,
    right_x=0.0,
    rpy="0 0 0",
    name="robot.urdf",
) -> Path:
    parts = [
        '<?xml version="1.0"?>',
        '<robot name="test">',
        '  <link name="base_footprint"/>',
        '  <joint name="base_joint" type="fixed"><parent link="base_footprint"/>'
        '<child link="base_link"/><origin xyz="0 0 0.1"/></joint>',
        f'  <link name="base_link">{base_inertial}'
        '<collision><geometry><box size="0.4 0.3 0.1"/></geometry></collision></link>',
        extra,
    ]
    if wheels:
        for side, x, y, effort in (("right", right_x, -0.15, 5), ("left", 0.0, 0.15, 7)):
            parts.append(
                WHEEL.format(
                    side=side,
                    kind=kind,
                    parent=parent,
                    x=x,
                    y=y,
                    rpy=rpy,
                    axis="0 1 0",
                    effort=effort,
                    collision=collision,
                )
            )
    parts.append("</robot>")
    path = tmp_path / name
    path.write_text("\n".join(parts))
    return path


# -- what it reads -------------------------------------------------------------------------
def test_paper_fixture_is_table_2():
    robot = load_urdf(FIXTURES / "paper.urdf")
    assert robot.name == "paper"
    assert robot.total_mass() == pytest.approx(6.64, rel=1e-15)
    assert robot.half_track == pytest.approx(0.145, rel=1e-15)
    assert [w.radius for w in robot.wheels] == [0.08, 0.08]
    assert [w.spin for w in robot.wheels] == pytest.approx([0.0008, 0.0008], rel=1e-15)
    assert robot.torque_limit == 15.0
    # the centre of mass of everything is l ahead of O, the yaw inertia about it I
    bodies = [*robot.rigid_bodies()]
    mass = robot.total_mass()
    xg = sum(b.mass * b.com[0] for b in bodies) + sum(w.mass * w.com[0] for w in robot.wheels)
    assert xg / mass == pytest.approx(0.065, rel=1e-13)
    izz = sum(b.izz + b.mass * ((b.com[0] - 0.065) ** 2 + b.com[1] ** 2) for b in bodies)
    izz += sum(w.diametral + w.mass * (0.065**2 + w.com[1] ** 2) for w in robot.wheels)
    assert izz == pytest.approx(0.06363, rel=1e-13)
    # O is on the ground below the axle midpoint: wheel centres at height r
    assert robot.right_wheel.centre == pytest.approx((0.0, -0.145, 0.08), abs=1e-15)
    (box,) = robot.footprint
    assert box.name == "base_link" and box.size == (0.36, 0.22, 0.1)
    assert box.centre == pytest.approx((0.02, 0.0, 0.13))


def test_paper_fixture_derives_the_papers_model_numerically():
    """Per-body parameters with the file's numbers give wmr_model()'s accelerations at Table 2."""
    ours, paper = wmr_model(load_urdf(FIXTURES / "paper.urdf")), wmr_model()
    rng = np.random.default_rng(3)
    for _ in range(20):
        v, w, tr, tl, ff, tf = rng.uniform(-2, 2, 6)
        values = []
        for model in (ours, paper):
            subs = {model.parameters[k]: x for k, x in model.parameter_defaults.items()}
            st = model.state_symbols()
            subs.update({st[3]: v, st[4]: w})
            subs.update(dict(zip(model.inputs.values(), (tr, tl, ff, tf))))
            values.append([float(e) for e in model.to_plain(model.accelerations).xreplace(subs)])
        assert values[0] == pytest.approx(values[1], rel=1e-12)


def test_mast_fixture_merges_fixed_joints_and_lumps_casters():
    robot = load_urdf(FIXTURES / "mast_casters.urdf")
    assert robot.platform.name == "base_link"
    assert [b.name for b in robot.bodies] == ["mast_link", "lidar_link", "payload"]
    assert [c.name for c in robot.casters] == ["front_caster_swivel", "rear_caster_swivel"]
    # every link's mass is somewhere
    assert robot.total_mass() == pytest.approx(12 + 1.5 + 0.8 + 3 + 2 * (0.2 + 0.1) + 2 * 1.2)
    # a caster is its swivel and its wheel, at zero: centre of mass by hand
    front = robot.casters[0]
    swivel = np.array([0.25, 0.1, 0.0]) + [-0.015, 0, -0.02]
    wheel = np.array([0.25, 0.1, 0.0]) + [-0.03, 0, -0.035]
    com = (0.2 * swivel + 0.1 * wheel) / 0.3
    origin = np.array([0.02, 0.0, 0.05 - 0.1])  # O in base_link: wheel centres 0.1 above it
    assert front.com == pytest.approx(tuple(com - origin), abs=1e-15)
    # the mast on its tilted mount: composed transform
    mast = robot.bodies[0]
    expected = np.array([0.1, 0, 0.15]) + rpy_matrix((0, 0.1, 0)) @ [0, 0, 0.3]
    assert mast.com == pytest.approx(tuple(expected - origin), abs=1e-15)
    # the payload's tensor: rotated by the mount and the inertial frame
    payload = robot.bodies[2]
    rot = rpy_matrix((0.2, -0.1, 0.7)) @ rpy_matrix((0.1, 0.2, 0.3))
    local = inertia_matrix((0.02, 0.03, 0.025, 0.002, -0.001, 0.0015))
    assert inertia_matrix(payload.inertia) == pytest.approx(rot @ local @ rot.T, abs=1e-15)
    # the right wheel's axis is written -y: a joint sign, the axle still to the left
    assert robot.right_wheel.joint_sign == -1 and robot.right_wheel.axle == (0.0, 1.0, 0.0)
    assert robot.left_wheel.joint_sign == 1
    assert robot.torque_limit == 20.0  # the smaller effort
    assert robot.loads.wheel_viscous == (0.05, 0.05)
    assert len(robot.footprint) == 3  # two boxes of base_link, one of the plate


def test_unequal_fixture_reads_rpy_exactly():
    robot = load_urdf(FIXTURES / "unequal_wheels.urdf")
    right, left = robot.wheels
    assert (right.radius, left.radius) == (0.1, 0.095)
    # rpy -1.57 is not -pi/2: the axle tilts by pi/2 - 1.57 about x
    assert left.tilt == pytest.approx(math.pi / 2 - 1.57, rel=1e-9)
    assert left.axle == pytest.approx((0.0, math.sin(1.57), math.cos(1.57)), abs=1e-16)
    assert right.tilt == pytest.approx(abs(math.atan2(0.8, 0.6) - 0.9273), rel=1e-6)
    # the wheels' own moments come out of the rotated tensors
    assert (right.spin, right.diametral) == pytest.approx((0.0045, 0.0025), rel=1e-12)
    assert (left.spin, left.diametral) == pytest.approx((0.0036, 0.002), rel=1e-12)
    assert right.axial_offset == pytest.approx(0.01, rel=1e-12)
    # the 2 mm stagger stays; O is the midpoint
    assert right.centre[0] == pytest.approx(0.001) and left.centre[0] == pytest.approx(-0.001)
    assert robot.loads.wheel_coulomb == (0.0, 0.02)
    assert robot.loads.wheel_viscous == (0.0, 0.01)
    model = wmr_model(robot)
    assert {"c_wheel_L", "b_wheel_L", "omega_eps", "m_battery", "Izz_battery"} <= set(
        model.parameters
    )


def test_parallel_axis_split_body_is_the_whole(tmp_path):
    """A box split into two halves on a fixed joint is the same body as the whole box."""
    m, a, b, c = 4.0, 0.4, 0.3, 0.2

    def box(mass, x, y, z):
        return (
            f'<inertial><mass value="{mass}"/>'
            f'<inertia ixx="{mass * (y * y + z * z) / 12}" iyy="{mass * (x * x + z * z) / 12}" '
            f'izz="{mass * (x * x + y * y) / 12}" ixy="0" ixz="0" iyz="0"/></inertial>'
        )

    whole = load_urdf(make(tmp_path, base_inertial=box(m, a, b, c), name="whole.urdf"))
    half = box(m / 2, a / 2, b, c).replace("<inertial>", '<inertial><origin xyz="-0.1 0 0"/>')
    other = box(m / 2, a / 2, b, c).replace("<inertial>", '<inertial><origin xyz="0.1 0 0"/>')
    extra = (
        '<joint name="half_mount" type="fixed"><parent link="base_link"/>'
        f'<child link="front_half"/><origin xyz="0 0 0" rpy="0 0 0"/></joint>'
        f'<link name="front_half">{other}</link>'
    )
    split = load_urdf(make(tmp_path, base_inertial=half, extra=extra, name="split.urdf"))
    assert split.total_mass() == whole.total_mass()
    bodies = [split.platform, *split.bodies]
    mass = sum(x.mass for x in bodies)
    com = sum(x.mass * np.array(x.com) for x in bodies) / mass
    inertia = sum(
        inertia_matrix(x.inertia)
        + x.mass
        * (
            np.dot(np.array(x.com) - com, np.array(x.com) - com) * np.eye(3)
            - np.outer(np.array(x.com) - com, np.array(x.com) - com)
        )
        for x in bodies
    )
    assert com == pytest.approx(np.array(whole.platform.com), abs=1e-15)
    assert inertia == pytest.approx(inertia_matrix(whole.platform.inertia), abs=1e-15)


def test_massless_footprint_root_and_links_without_inertial(tmp_path):
    extra = (
        '<joint name="cam_mount" type="fixed"><parent link="base_link"/><child link="camera"/>'
        '<origin xyz="0.2 0 0.1"/></joint><link name="camera"/>'
    )
    robot = load_urdf(make(tmp_path, extra=extra))
    assert robot.platform.name == "base_link" and robot.bodies == ()
    assert robot.total_mass() == pytest.approx(6.0)


def test_named_wheels_and_given_radius(tmp_path):
    path = make(tmp_path, collision="")
    with pytest.raises(ValueError, match="'right_wheel' has no collision cylinder.*wheel_radius="):
        load_urdf(path)
    robot = load_urdf(path, wheel_radius=(0.1, 0.102))
    assert (robot.right_wheel.radius, robot.left_wheel.radius) == (0.1, 0.102)
    # wheels of the same height with radii 0.1 and 0.11 m: the base would roll
    with pytest.raises(ValueError, match="contact points at heights .* not be level"):
        load_urdf(path, wheel_radius=(0.1, 0.11))
    by_link = load_urdf(
        make(tmp_path, name="b.urdf"), right_wheel="right_wheel", left_wheel="left_joint"
    )
    assert (by_link.right_wheel.name, by_link.left_wheel.name) == ("right_joint", "left_joint")
    assert by_link.torque_limit == 5.0
    with pytest.raises(ValueError, match="right_wheel = 'nope': no joint or child link"):
        load_urdf(make(tmp_path, name="c.urdf"), right_wheel="nope")
    with pytest.raises(ValueError, match="wheel_radius = -1"):
        load_urdf(path, wheel_radius=-1)


# -- what it refuses -----------------------------------------------------------------------
def test_file_not_found_and_not_xml(tmp_path):
    with pytest.raises(ValueError, match="not found"):
        load_urdf(tmp_path / "missing.urdf")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot><link name='a'></robot>")
    with pytest.raises(ValueError, match="is not XML"):
        load_urdf(bad)
    other = tmp_path / "other.urdf"
    other.write_text("<sdf/>")
    with pytest.raises(ValueError, match="not <robot>"):
        load_urdf(other)


def test_entities_are_not_expanded(tmp_path):
    """A billion-laughs file and an external entity are refused, not expanded or fetched."""
    laughs = tmp_path / "laughs.urdf"
    laughs.write_text(
        '<?xml version="1.0"?><!DOCTYPE r [<!ENTITY a "lol"><!ENTITY b "&a;&a;&a;&a;">]>'
        '<robot name="&b;"><link name="base"/></robot>'
    )
    with pytest.raises(ValueError, match="refused"):
        load_urdf(laughs)
    external = tmp_path / "external.urdf"
    external.write_text(
        '<?xml version="1.0"?><!DOCTYPE r [<!ENTITY x SYSTEM "http://example.invalid/x">]>'
        '<robot name="&x;"><link name="base"/></robot>'
    )
    with pytest.raises(ValueError, match="refused"):
        load_urdf(external)


def test_unexpanded_xacro(tmp_path):
    path = tmp_path / "x.urdf"
    path.write_text(
        '<robot name="r" xmlns:xacro="http://www.ros.org/wiki/xacro">'
        '<xacro:property name="w" value="0.1"/><link name="base"/></robot>'
    )
    with pytest.raises(ValueError, match="unexpanded xacro tag <xacro:property>"):
        load_urdf(path)
    undeclared = tmp_path / "y.urdf"
    undeclared.write_text('<robot name="r"><xacro:macro name="m"/><link name="base"/></robot>')
    with pytest.raises(ValueError, match="unexpanded xacro"):
        load_urdf(undeclared)
    with pytest.raises(
        ValueError, match=r"unexpanded xacro xyz='\$\{w\} -0.15 0' in joint 'right_joint'"
    ):
        load_urdf(make(tmp_path, right_x="${w}", name="z.urdf"))


def test_floating_and_planar_joints(tmp_path):
    for kind in ("floating", "planar"):
        extra = (
            f'<joint name="drift" type="{kind}"><parent link="base_link"/>'
            '<child link="thing"/></joint><link name="thing"/>'
        )
        with pytest.raises(ValueError, match=f"joint 'drift' is {kind}"):
            load_urdf(make(tmp_path, extra=extra, name=f"{kind}.urdf"))


@pytest.mark.parametrize(
    "inertial, message",
    [
        ('<mass value="0"/>', r"link 'base_link': mass = 0\.0 is invalid"),
        ('<mass value="-2"/>', r"link 'base_link': mass = -2\.0 is invalid"),
        (
            '<mass value="1"/><inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0.5"/>',
            r"link 'base_link': inertia = \(.*\) is invalid: not positive semi-definite",
        ),
        (
            '<mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.5"/>',
            "link 'base_link': inertia violates the triangle inequality",
        ),
        ('<mass value="nan"/>', "link 'base_link' mass value = 'nan' is invalid"),
    ],
)
def test_bad_mass_properties(tmp_path, inertial, message):
    path = make(tmp_path, base_inertial=f"<inertial>{inertial}</inertial>")
    with pytest.raises(ValueError, match=message):
        load_urdf(path)


def test_no_two_coaxial_driven_wheels(tmp_path):
    with pytest.raises(ValueError, match="no two coaxial driven wheels.*found: \\[\\]"):
        load_urdf(make(tmp_path, wheels=False))
    with pytest.raises(ValueError, match="no two coaxial driven wheels"):
        load_urdf(make(tmp_path, right_x=0.1, name="staggered.urdf"))
    # an axle along x (rpy turns it) is not a driven wheel
    with pytest.raises(ValueError, match="no two coaxial driven wheels"):
        load_urdf(make(tmp_path, rpy="0 0 1.5707963", name="turned.urdf"))
    # prismatic joints are not wheels
    with pytest.raises(ValueError, match="no two coaxial driven wheels"):
        load_urdf(make(tmp_path, kind="prismatic", name="prismatic.urdf"))
    with pytest.raises(ValueError, match="joint 'right_joint' is prismatic"):
        load_urdf(make(tmp_path, kind="prismatic", name="p2.urdf"), right_wheel="right_joint")


def test_ambiguous_wheels_must_be_named(tmp_path):
    extra = "".join(
        WHEEL.format(
            side=side,
            kind="continuous",
            parent="base_link",
            x=0.3,
            y=y,
            rpy="0 0 0",
            axis="0 1 0",
            effort=5,
            collision=CYLINDER,
        )
        for side, y in (("front_right", -0.15), ("front_left", 0.15))
    )
    path = make(tmp_path, extra=extra)
    with pytest.raises(ValueError, match="ambiguous.*right_wheel= and left_wheel="):
        load_urdf(path)
    robot = load_urdf(path, right_wheel="front_right_joint", left_wheel="front_left_joint")
    assert robot.right_wheel.name == "front_right_joint"
    # the rear pair is then frozen and lumped
    assert {c.name for c in robot.casters} == {"right_wheel", "left_wheel"}


def test_a_wheel_not_on_the_base(tmp_path):
    extra = (
        '<joint name="steer" type="continuous"><parent link="base_link"/>'
        '<child link="fork"/><axis xyz="0 0 1"/></joint><link name="fork"/>'
    )
    path = make(tmp_path, extra=extra, parent="fork")
    with pytest.raises(ValueError, match="hangs from link 'fork'.*must be on the base"):
        load_urdf(path, right_wheel="right_joint", left_wheel="left_joint")
    with pytest.raises(ValueError, match="no two coaxial driven wheels"):
        load_urdf(path)


def test_tree_errors(tmp_path):
    extra = '<link name="orphan"/>'
    with pytest.raises(ValueError, match="one root link"):
        load_urdf(make(tmp_path, extra=extra))
    extra = '<joint name="j" type="fixed"><parent link="base_link"/><child link="ghost"/></joint>'
    with pytest.raises(ValueError, match="joint 'j': child link 'ghost' is not defined"):
        load_urdf(make(tmp_path, extra=extra, name="ghost.urdf"))
    extra = '<joint name="j" type="screw"><parent link="base_link"/><child link="s"/></joint>'
    with pytest.raises(ValueError, match="joint 'j': type = 'screw' is invalid"):
        load_urdf(make(tmp_path, extra=extra + '<link name="s"/>', name="screw.urdf"))


def test_derived_model_of_a_loaded_robot_is_plain():
    model = wmr_model(load_urdf(FIXTURES / "mast_casters.urdf"))
    acc = model.to_plain(model.accelerations)
    assert not acc.atoms(sm.core.function.AppliedUndef)
    assert "m_front_caster_swivel" in model.parameters
    assert model.parameter_defaults["m_front_caster_swivel"] == pytest.approx(0.3)


def test_names_must_be_given_once(tmp_path):
    twice = '<link name="base_link"/>'
    with pytest.raises(ValueError, match="link 'base_link' is defined twice"):
        load_urdf(make(tmp_path, extra=twice))
    joint = (
        '<joint name="base_joint" type="fixed"><parent link="base_link"/><child link="x"/></joint>'
    )
    with pytest.raises(ValueError, match="joint 'base_joint' is defined twice"):
        load_urdf(make(tmp_path, extra=joint + '<link name="x"/>', name="j.urdf"))
    for tag in ("link", "joint"):
        with pytest.raises(ValueError, match=f"a <{tag}> has no name"):
            load_urdf(make(tmp_path, extra=f'<{tag} type="fixed"/>', name=f"{tag}.urdf"))
