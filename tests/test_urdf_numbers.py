"""load_urdf reads numbers as the URDF specification writes them, within stated ranges.

Each case is one a looser reader got wrong: a number Python's ``float`` takes
but XML Schema's ``double`` does not, a value past the plausible range of a
robot (docs/robots.md, "Numbers in a URDF file"), a file in millimetres, a
joint that cannot drive, a keyword of the wrong type, a file too large to
derive, hostile XML.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from symbolic.robot import MAX_BODIES
from symbolic.urdf import load_urdf

FIXTURES = Path(__file__).parent / "fixtures" / "urdf"
PAPER = (FIXTURES / "paper.urdf").read_text()


def write(tmp_path, text: str, name: str = "robot.urdf") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def paper_with(tmp_path, old: str, new: str, name: str = "robot.urdf") -> Path:
    """The paper's fixture with one piece of text replaced (the text must be there)."""
    assert PAPER.count(old) >= 1, old
    return write(tmp_path, PAPER.replace(old, new), name)


def test_the_fixture_numbers_this_file_edits():
    """The replacements below edit these numbers of paper.urdf."""
    robot = load_urdf(FIXTURES / "paper.urdf")
    assert robot.total_mass() == pytest.approx(6.64)
    assert robot.right_wheel.radius == 0.08 and robot.half_track == 0.145
    assert '<mass value="6.14"/>' in PAPER and 'radius="0.08"' in PAPER


# -- numbers as XML Schema doubles -------------------------------------------------------------
@pytest.mark.parametrize(
    "text",
    ["1_0", "nan", "NaN", "inf", "-inf", "INF", "0x10", "1e999", "١٠", "１０", "10kg", "", "1,5"],
    ids=lambda text: ascii(text).strip("'") or "empty",
)
def test_only_decimal_numbers_are_read(tmp_path, text):
    """Python's float takes '1_0' (10), 'nan', 'inf' and non-ASCII digits; a URDF does not."""
    path = paper_with(tmp_path, '<mass value="6.14"/>', f'<mass value="{text}"/>')
    with pytest.raises(ValueError, match=r"link 'base_link' mass value = .* is invalid") as info:
        load_urdf(path)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    "text, mass",
    [
        ("6.14", 6.14),
        ("+6.14", 6.14),
        (".614e1", 6.14),
        ("614E-2", 6.14),
        ("  6.14 ", 6.14),
        ("6.", 6.0),
    ],
)
def test_decimal_spellings_are_read(tmp_path, text, mass):
    robot = load_urdf(paper_with(tmp_path, '<mass value="6.14"/>', f'<mass value="{text}"/>'))
    assert robot.platform.mass == mass


def test_underscore_in_a_coordinate(tmp_path):
    path = paper_with(tmp_path, 'xyz="0 -0.145 0"', 'xyz="0 -0.1_45 0"')
    with pytest.raises(ValueError, match=r"joint 'right_wheel_joint' origin xyz = '0 -0.1_45 0'"):
        load_urdf(path)


# -- plausible ranges -------------------------------------------------------------------------
@pytest.mark.parametrize("value", ["1e-320", "1e-10", "1e308", "2e5"], ids=str)
def test_masses_past_the_range(tmp_path, value):
    path = paper_with(tmp_path, '<mass value="6.14"/>', f'<mass value="{value}"/>')
    with pytest.raises(
        ValueError, match=r"link 'base_link': mass = .* must be in \[1e-09, 100000\] kg"
    ):
        load_urdf(path)


def test_masses_at_the_range_ends_are_read(tmp_path):
    """A Gazebo-style dummy link of 1e-5 kg is read; so is a 100 t base."""
    for value in ("1e-5", "1e5"):
        robot = load_urdf(paper_with(tmp_path, '<mass value="6.14"/>', f'<mass value="{value}"/>'))
        assert robot.platform.mass == float(value)


def test_inertia_past_the_range(tmp_path):
    path = paper_with(tmp_path, 'ixx="0.03"', 'ixx="1e300"')
    with pytest.raises(
        ValueError,
        match=r"link 'base_link' inertia ixx = '1e300' is invalid: must be in "
        r"\[-1e\+06, 1e\+06\] kg m\^2",
    ):
        load_urdf(path)


def test_lengths_past_the_range(tmp_path):
    path = paper_with(tmp_path, 'xyz="0 -0.145 0"', 'xyz="0 -145000 0"')
    with pytest.raises(
        ValueError,
        match=r"origin xyz = '0 -145000 0' is invalid: must be in \[-100, 100\] m; "
        "the file may be in millimetres",
    ):
        load_urdf(path)
    path = paper_with(tmp_path, 'size="0.36 0.22 0.1"', 'size="0.36 -0.22 0.1"', "box.urdf")
    with pytest.raises(
        ValueError,
        match=r"collision box size = '0.36 -0.22 0.1' is invalid: must be in \[0, 100\] m$",
    ):
        load_urdf(path)


def millimetres(tmp_path) -> Path:
    """A robot written in millimetres: wheel radius 80, track 145."""
    text = PAPER.replace('radius="0.08"', 'radius="80"').replace("0.145", "72.5")
    return write(tmp_path, text, "mm.urdf")


def test_a_file_in_millimetres_is_refused(tmp_path):
    with pytest.raises(ValueError) as info:
        load_urdf(millimetres(tmp_path))
    message = str(info.value)
    assert "radius = 80.0" in message and "(0, 2] m" in message
    assert "millimetres" in message and "\n" not in message
    # the radius given, the 290 m track is still refused
    with pytest.raises(
        ValueError, match=r"145 m apart: the track must be at most 20 m; .*millimetres"
    ):
        load_urdf(millimetres(tmp_path), wheel_radius=0.08)


# -- joints that cannot drive ------------------------------------------------------------------
def test_a_mimic_wheel_is_not_driven(tmp_path):
    path = paper_with(
        tmp_path,
        '<parent link="base_link"/><child link="left_wheel"/>',
        '<parent link="base_link"/><child link="left_wheel"/><mimic joint="right_wheel_joint"/>',
    )
    with pytest.raises(
        ValueError,
        match="no two coaxial driven wheels.*'left_wheel_joint' mimics joint 'right_wheel_joint'",
    ):
        load_urdf(path)
    with pytest.raises(
        ValueError, match="left_wheel = 'left_wheel_joint': joint 'left_wheel_joint' mimics"
    ):
        load_urdf(path, right_wheel="right_wheel_joint", left_wheel="left_wheel_joint")


@pytest.mark.parametrize(
    "limit",
    [
        '<limit effort="15" velocity="30"/>',  # lower and upper default to 0
        '<limit effort="15" velocity="30" lower="0" upper="0"/>',
        '<limit effort="15" velocity="30" lower="0.5" upper="0.5"/>',
    ],
    ids=["no-lower-upper", "zero-zero", "equal"],
)
def test_a_revolute_wheel_that_cannot_turn_is_not_driven(tmp_path, limit):
    text = PAPER.replace('type="continuous"', 'type="revolute"', 1)
    text = text.replace('<limit effort="15" velocity="30"/>', limit, 1)
    path = write(tmp_path, text)
    with pytest.raises(
        ValueError,
        match="no two coaxial driven wheels.*is revolute with limits lower = .* it cannot turn",
    ):
        load_urdf(path)


def test_a_revolute_wheel_that_turns_is_driven(tmp_path):
    text = PAPER.replace('type="continuous"', 'type="revolute"', 1).replace(
        '<limit effort="15" velocity="30"/>',
        '<limit effort="15" velocity="30" lower="-1e9" upper="1e9"/>',
        1,
    )
    assert load_urdf(write(tmp_path, text)).total_mass() == pytest.approx(6.64)
    bad = text.replace('lower="-1e9" upper="1e9"', 'lower="1" upper="-1"')
    with pytest.raises(ValueError, match=r"limit lower = 1.0 > upper = -1.0"):
        load_urdf(write(tmp_path, bad, "bad.urdf"))


# -- keyword arguments ------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs, error, message",
    [
        ({"wheel_radius": True}, TypeError, "wheel_radius = True is invalid: .* got bool"),
        ({"wheel_radius": "0.1"}, TypeError, "wheel_radius = '0.1' is invalid: .* got str"),
        ({"wheel_radius": (0.08,)}, ValueError, r"give one radius or two \(right, left\), not 1"),
        ({"wheel_radius": (0.08, 0.08, 0.08)}, ValueError, "not 3"),
        ({"wheel_radius": (0.08, "0.08")}, TypeError, "got str"),
        ({"wheel_radius": float("nan")}, ValueError, r"must be in \(0, 2\] m"),
        ({"wheel_radius": 80}, ValueError, r"must be in \(0, 2\] m"),
        (
            {"right_wheel": 3},
            TypeError,
            "right_wheel = 3 is invalid: must be a joint or child link name",
        ),
        ({"left_wheel": ""}, TypeError, "left_wheel = '' is invalid"),
        ({"left_wheel": True}, TypeError, "left_wheel = True is invalid"),
    ],
    ids=[
        "radius-bool",
        "radius-str",
        "radius-one-tuple",
        "radius-three-tuple",
        "radius-str-in-tuple",
        "radius-nan",
        "radius-80",
        "right-wheel-int",
        "left-wheel-empty",
        "left-wheel-bool",
    ],
)
def test_keyword_arguments_are_type_checked(kwargs, error, message):
    with pytest.raises(error, match=message):
        load_urdf(FIXTURES / "paper.urdf", **kwargs)


def test_radius_keyword_forms_that_are_read():
    import numpy as np

    for given, radii in (
        (0.1, (0.1, 0.1)),
        (np.float64(0.1), (0.1, 0.1)),
        ([0.08, 0.08], (0.08, 0.08)),
        (1, (1.0, 1.0)),
    ):
        robot = load_urdf(FIXTURES / "paper.urdf", wheel_radius=given)
        assert (robot.right_wheel.radius, robot.left_wheel.radius) == radii


@pytest.mark.parametrize(
    "path, error, message",
    [
        ("", ValueError, "path = '' is empty"),
        (b"paper.urdf", TypeError, "path = b'paper.urdf' is invalid"),
        (None, TypeError, "path = None is invalid"),
    ],
    ids=["empty", "bytes", "none"],
)
def test_bad_paths(path, error, message):
    with pytest.raises(error, match=message):
        load_urdf(path)


def test_not_a_regular_file(tmp_path):
    with pytest.raises(ValueError, match="is not a regular file"):
        load_urdf(tmp_path)


@pytest.mark.parametrize(
    "argv",
    [
        ["derive", "--urdf", ""],
        ["animate", "--urdf", "", "--out", "never.gif"],
        ["montecarlo", "--urdf", "", "--out", "never"],
    ],
    ids=lambda argv: argv[0],
)
def test_cli_refuses_an_empty_urdf(argv, capsys, tmp_path, monkeypatch):
    """`derive --urdf ''` derived the paper's robot; it is a one-line usage error."""
    from wmr_control.cli.main import main

    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "--urdf" in lines[0] and "is empty" in lines[0], captured.err
    assert captured.out == ""
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("case", ["millimetres", "20000-bodies", "underscore"])
def test_cli_derive_refuses_a_bad_urdf_in_one_line(case, capsys, tmp_path):
    from wmr_control.cli.main import main

    if case == "millimetres":
        path, needle = millimetres(tmp_path), "millimetres"
    elif case == "20000-bodies":
        path = write(tmp_path, PAPER.replace("</robot>", fixed_bodies(20_000) + "</robot>"))
        needle = f"at most {MAX_BODIES}"
    else:
        path, needle = (
            paper_with(tmp_path, '<mass value="6.14"/>', '<mass value="6_14"/>'),
            "'6_14'",
        )
    assert main(["derive", "--urdf", str(path)]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and str(path) in lines[0], captured.err
    assert captured.out == ""


# -- size ----------------------------------------------------------------------------------------
def fixed_bodies(count: int) -> str:
    return "".join(
        f'<joint name="f{i}" type="fixed"><parent link="base_link"/><child link="b{i}"/>'
        f'<origin xyz="{0.001 * i} 0 0.1"/></joint><link name="b{i}"><inertial>'
        '<mass value="0.01"/><inertia ixx="1e-5" iyy="1e-5" izz="1e-5"/></inertial></link>'
        for i in range(count)
    )


def test_too_many_links_are_refused_before_any_work(tmp_path):
    """20 000 fixed bodies: refused at once (derive had not finished after 240 s)."""
    path = write(tmp_path, PAPER.replace("</robot>", fixed_bodies(20_000) + "</robot>"))
    with pytest.raises(ValueError, match=rf"has 20004 <link>s: at most {MAX_BODIES}"):
        load_urdf(path)
    joints_only = PAPER.replace(
        "</robot>",
        "".join(f'<joint name="j{i}" type="fixed"/>' for i in range(MAX_BODIES + 1)) + "</robot>",
    )
    with pytest.raises(ValueError, match=rf"has {MAX_BODIES + 4} <joint>s: at most {MAX_BODIES}"):
        load_urdf(write(tmp_path, joints_only, "joints.urdf"))


def test_links_up_to_the_limit_are_read(tmp_path):
    count = MAX_BODIES - 4  # paper.urdf has 4 links
    robot = load_urdf(write(tmp_path, PAPER.replace("</robot>", fixed_bodies(count) + "</robot>")))
    assert len(robot.bodies) == count
    assert robot.total_mass() == pytest.approx(6.64 + 0.01 * count)


def test_a_python_description_with_too_many_bodies():
    from symbolic.robot import Body, paper_robot

    robot = paper_robot()
    extra = tuple(Body(f"b{i}", 0.01, (0.0, 0.0, 0.1)) for i in range(MAX_BODIES + 1))
    import dataclasses

    with pytest.raises(ValueError, match=rf"has {MAX_BODIES + 1} bodies and casters: at most"):
        dataclasses.replace(robot, bodies=extra)


def test_a_huge_file_is_not_read(tmp_path):
    path = tmp_path / "huge.urdf"
    with path.open("wb") as f:
        f.truncate(10_000_001)  # sparse: no 10 MB written
    with pytest.raises(ValueError, match="is 10000001 bytes: at most 10000000"):
        load_urdf(path)


# -- untrusted XML ------------------------------------------------------------------------------
def test_the_parser_is_defusedxml(monkeypatch, tmp_path):
    """The file goes through defusedxml's parser, not the standard library's."""
    import defusedxml.ElementTree as DET

    calls = []
    original = DET.fromstring
    monkeypatch.setattr(DET, "fromstring", lambda data, **kw: calls.append(1) or original(data))
    load_urdf(FIXTURES / "paper.urdf")
    assert calls == [1]


@pytest.mark.parametrize(
    "doctype",
    [
        # quadratic blow-up: one large entity used many times
        '<!DOCTYPE robot [<!ENTITY big "' + "x" * 10_000 + '">]>',
        # a local file read through an external entity
        '<!DOCTYPE robot [<!ENTITY x SYSTEM "file:///etc/passwd">]>',
        # a parameter entity
        '<!DOCTYPE robot [<!ENTITY % p SYSTEM "http://example.invalid/p.dtd"> %p;]>',
    ],
    ids=["quadratic-blowup", "external-file-entity", "parameter-entity"],
)
def test_entities_are_refused(tmp_path, doctype):
    use = "&big;" * 1000 if "big" in doctype else ("&x;" if "x SYSTEM" in doctype else "r")
    text = f'<?xml version="1.0"?>{doctype}<robot name="{use}"><link name="base"/></robot>'
    with pytest.raises(
        ValueError, match="refused: .*entity declarations and external references are not read"
    ):
        load_urdf(write(tmp_path, text))


def test_an_external_dtd_is_not_fetched(tmp_path):
    """A DOCTYPE naming a DTD elsewhere: nothing is fetched; the robot still reads."""
    text = PAPER.replace(
        '<robot name="paper">',
        '<!DOCTYPE robot SYSTEM "http://example.invalid/robot.dtd"><robot name="paper">',
    )
    assert text != PAPER
    assert load_urdf(write(tmp_path, text)).total_mass() == pytest.approx(6.64)
