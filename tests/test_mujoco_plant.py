"""The robot in MuJoCo (wmr_control.physics): its model against the
description, its motion against the derived Gibbs–Appell plant in the
no-slip limit, energy, a torque step, slip on ice, and the sampled loop."""

from __future__ import annotations

import math
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from symbolic.robot import PAPER_TABLE_2, Robot, WMRVariant, paper_robot
from wmr_control.core.errors import SimulationError
from wmr_control.physics.mjcf import STOP_CLEARANCE, Contact, robot_mjcf

STATE = ("x", "y", "psi", "v", "psidot")
P = PAPER_TABLE_2


def _mujoco():
    return pytest.importorskip("mujoco")


def _plant(**kwargs):
    _mujoco()
    from wmr_control.physics import mujoco_plant

    return mujoco_plant(**kwargs)


def _state(**given) -> dict:
    return {name: float(given.get(name, 0.0)) for name in STATE}


# -- the model, without MuJoCo ---------------------------------------------------------


def _geoms(xml: str) -> dict:
    return {g.get("name"): g.attrib for g in ET.fromstring(xml).iter("geom")}


def test_the_paper_robot_rests_on_sphere_wheels_a_support_and_a_stop():
    geoms = _geoms(robot_mjcf(paper_robot(), friction=0.7, timestep=1e-3))
    # The wheels: spheres of the wheel radius on their centres, sliding
    # friction only (condim 3: no torsional friction to scrub a turn).
    for side in "RL":
        wheel = geoms[f"wheel_{side}"]
        assert wheel["type"] == "sphere" and float(wheel["size"]) == P["r"]
        assert wheel["condim"] == "3" and wheel["friction"].split()[0] == "0.69999999999999996"
    assert geoms["floor"]["friction"].split()[0] == "0.69999999999999996"
    # No caster: the centre of mass is ahead (l > 0), so a frictionless support
    # ahead touching the floor and a stop behind clear of it, both at the track width.
    front, back = geoms["support_front"], geoms["stop_back"]
    for geom, x, z in ((front, 2 * P["d"], 0.01), (back, -2 * P["d"], 0.01 + STOP_CLEARANCE)):
        assert (geom["condim"], geom["priority"], geom["friction"]) == ("1", "1", "0 0 0")
        np.testing.assert_allclose([float(v) for v in geom["pos"].split()], [x, 0, z])
    assert not any(name.startswith("caster") for name in geoms)


def test_a_description_s_casters_are_its_supports():
    robot = Robot.from_variant(WMRVariant(caster=True))  # caster at c_x = -0.15 m, behind
    geoms = _geoms(robot_mjcf(robot, friction=1.0, timestep=1e-3))
    caster = geoms["caster_caster"]
    np.testing.assert_allclose([float(v) for v in caster["pos"].split()], [-0.15, 0.0, 0.01])
    assert caster["priority"] == "1" and caster["condim"] == "1"
    # Its centre of mass is ahead of the axle, the caster behind: it tips
    # forward onto a stop ahead (no support: four touching points would share
    # the weight by the contacts' compliance); nothing more behind.
    assert {n for n in geoms if n.startswith(("support", "stop"))} == {"stop_front"}
    plant = _plant(robot=robot)
    out = plant.named()
    weight = robot.total_mass() * 9.81
    com_x = sum(b.mass * b.com[0] for b in robot.rigid_bodies()) / robot.total_mass()
    # The stop 2 d ahead carries the moment of the weight about the axle.
    assert out["normal_R"] + out["normal_L"] == pytest.approx(
        weight * (1 - com_x / (2 * P["d"])), rel=5e-3
    )


def test_contact_parameters_are_checked_by_name():
    for kwargs, match in (
        (dict(timeconst=0.0), r"contact.timeconst = 0.0 is invalid: must be a finite number > 0"),
        (dict(dampratio=math.nan), r"contact.dampratio = nan is invalid"),
        (dict(impratio=0.5), r"contact.impratio = 0.5 is invalid: must be a finite number >= 1"),
        (dict(timeconst=True), r"contact.timeconst = True is invalid"),
    ):
        with pytest.raises(ValueError, match=match):
            Contact(**kwargs)


def test_without_mujoco_the_error_names_the_extra(monkeypatch):
    from wmr_control.core.extras import MissingExtra
    from wmr_control.physics import mujoco_plant

    monkeypatch.setitem(sys.modules, "mujoco", None)  # "import mujoco" fails
    with pytest.raises(MissingExtra, match=r'pip install "wmr-control\[physics\]"'):
        mujoco_plant()


# -- the model in MuJoCo ---------------------------------------------------------------


def test_arguments_out_of_range_are_named():
    _mujoco()
    from wmr_control.physics import mujoco_plant

    cases = [
        (dict(friction=0.0), r"friction = 0.0 is invalid: must be a finite number > 0 \(-\)"),
        (dict(friction=-1), r"friction = -1 is invalid"),
        (dict(friction="1"), r"friction = '1' is invalid"),
        (dict(friction=math.inf), r"friction = inf is invalid"),
        (dict(timestep=0.0), r"timestep = 0.0 is invalid: must be a finite number > 0"),
        (dict(timestep=3e-3), r"timestep = 0.003 is invalid: .* and <= 0.002 \(s\)"),
        (dict(support_reach=0.05), r"support_reach = 0.05 m is invalid: .* > 0.065 m from O"),
    ]
    for kwargs, match in cases:
        with pytest.raises(ValueError, match=match):
            mujoco_plant(**kwargs)
    with pytest.raises(TypeError, match="robot must be a Robot or a WMRVariant"):
        mujoco_plant("paper")
    with pytest.raises(TypeError, match="contact must be a Contact"):
        mujoco_plant(contact=(0.01, 1.0))


def test_mass_and_yaw_inertia_are_the_description_s():
    mujoco = _mujoco()
    m = _plant().model
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)  # the model's own pose: level, O at the origin
    assert mujoco.mj_getTotalmass(m) == pytest.approx(P["M"], abs=3e-6)  # + the wheels' 1e-6 kg
    # Yaw inertia about the vertical through O, from MuJoCo's bodies at rest:
    # Table 2's I about G plus M l^2 (the paper's wheels have no diametral
    # inertia; MuJoCo's have I_w/2, taken off the platform).
    yaw = 0.0
    for body in range(1, m.nbody):
        frame = d.ximat[body].reshape(3, 3)  # principal axes in the world
        inertia = frame @ np.diag(m.body_inertia[body]) @ frame.T
        r = d.xipos[body] - d.xpos[1]
        yaw += inertia[2, 2] + m.body_mass[body] * (r[0] ** 2 + r[1] ** 2)
    assert yaw == pytest.approx(P["I"] + P["M"] * P["l"] ** 2, rel=1e-5)


def test_reset_starts_rolling_without_slip_at_the_state():
    plant = _plant()
    psi, v, w = 2.0, 0.5, 0.3
    plant.reset(_state(x=1.0, y=2.0, psi=psi, v=v, psidot=w))
    out = plant.named()
    np.testing.assert_allclose([out[n] for n in STATE], [1.0, 2.0, psi, v, w], atol=1e-9)
    r, d = P["r"], P["d"]
    np.testing.assert_allclose([out["omega_R"], out["omega_L"]], [(v + d * w) / r, (v - d * w) / r])
    assert abs(out["slip_R"]) < 1e-9 and abs(out["slip_lat_R"]) < 1e-4
    # The wheels carry the weight the support does not: M g (1 - l / (2 d)).
    g = 9.81
    assert out["normal_R"] + out["normal_L"] == pytest.approx(
        P["M"] * g * (1 - P["l"] / (2 * d)), rel=2e-3
    )
    # The kinetic energy of the derived model at (v, psidot): the platform's
    # (G moves at v ahead and l psidot sideways) and the wheels' spin.
    spin = P["I_w"] * (((v + d * w) / r) ** 2 + ((v - d * w) / r) ** 2)
    kinetic = 0.5 * P["M"] * (v**2 + (P["l"] * w) ** 2) + 0.5 * P["I"] * w**2 + 0.5 * spin
    assert plant.data.energy[1] == pytest.approx(kinetic, rel=1e-5)
    x0, y0 = out["x"], out["y"]
    plant.step(1e-3, [0.0, 0.0])
    out = plant.named()
    np.testing.assert_allclose(
        [(out["x"] - x0) / 1e-3, (out["y"] - y0) / 1e-3],
        [v * math.cos(psi), v * math.sin(psi)],
        rtol=2e-3,
    )
    with pytest.raises(ValueError, match=r"state\['v'\] = nan is invalid"):
        plant.reset(_state(v=math.nan))


def test_psi_is_continuous_through_turns():
    plant = _plant()
    plant.reset(_state(psi=3.0, psidot=4.0))
    psi = []
    for _ in range(100):
        plant.step(0.005, [0.0, 0.0])
        psi.append(plant.named()["psi"])
    assert max(psi) > math.pi + 0.5 and np.all(np.diff(psi) > 0)  # no jump at pi


def test_a_torque_step_gives_the_derived_plant_s_acceleration():
    from wmr_control.blocks.plant import wmr_plant

    derived = wmr_plant()
    plant = _plant(timestep=2.5e-4, contact=Contact(timeconst=0.001))
    dt, n = 2.5e-4, 80
    for tau in ([1.0, 1.0], [1.0, -1.0], [0.5, 0.0]):
        expected = np.asarray(derived.dynamics(0.0, np.zeros(5), tau), dtype=float)[3:]
        plant.reset(_state())
        for _ in range(n):
            plant.step(dt, tau)
        out = plant.named()
        # From rest: the speeds after 20 ms over 20 ms (the contact settles
        # within a few of its 1 ms time constants).
        got = np.array([out["v"], out["psidot"]]) / (n * dt)
        np.testing.assert_allclose(got, expected, rtol=2e-3, atol=0.02)


def test_with_zero_torque_energy_only_decreases():
    plant = _plant(timestep=5e-4, contact=Contact(timeconst=0.002))
    plant.reset(_state(v=1.0, psidot=1.0))
    energy = [float(plant.data.energy.sum())]
    for _ in range(4000):  # 2 s
        plant.step(5e-4, [0.0, 0.0])
        energy.append(float(plant.data.energy.sum()))
    energy = np.array(energy)
    # MuJoCo's energy leaves out what the soft contacts' springs hold: a rise
    # of 1e-6 J in a step is that exchange (measured: 7e-8 J at most).
    assert np.diff(energy).max() < 1e-6
    # The derived plant conserves it (rolling without slip does no work);
    # the soft contacts dissipate a little (measured 1.9e-5 of it in 2 s).
    assert energy[-1] < energy[0] and 1 - energy[-1] / energy[0] < 2e-4


def test_runs_are_deterministic():
    runs = []
    for _ in range(2):
        plant = _plant()
        plant.reset(_state(v=0.5))
        for k in range(200):
            plant.step(1e-3, [0.3 * math.sin(k / 20), 0.1])
        runs.append(plant.output())
    assert runs[0] == runs[1]


def test_step_refuses_bad_input_and_reports_blow_up(tmp_path, monkeypatch, caplog):
    monkeypatch.chdir(tmp_path)
    plant = _plant()
    for dt in (0.0, -1e-3, math.nan):
        with pytest.raises(ValueError, match=r"dt = .* is invalid: must be a finite number > 0"):
            plant.step(dt, [0.0, 0.0])
    with pytest.raises(SimulationError, match=r"tau_L = nan is not finite"):
        plant.step(1e-3, [0.0, math.nan])
    with pytest.raises(SimulationError, match=r"(unstable|non-finite).*t = "):
        for _ in range(200):
            plant.step(1e-3, [1e9, -1e9])
    # MuJoCo's own warning goes to logging, not to a file in the working directory.
    assert "MuJoCo: " in caplog.text and not list(tmp_path.iterdir())


# -- the independent check: the no-slip limit ------------------------------------------


def _torque(t: float) -> list[float]:
    """An open-loop profile that turns both ways at up to 1 m/s (a paper path's speeds)."""
    return [0.25 * math.sin(2 * t) + 0.05, 0.25 * math.sin(2 * t + 1.0) + 0.05]


def _derived_path(t_final: float, hold: float) -> np.ndarray:
    """The derived plant under the torques held every ``hold`` s (rows: x, y, psi, v, psidot)."""
    from wmr_control.blocks.plant import wmr_plant

    plant = wmr_plant()
    x = np.zeros(5)
    rows = [x]

    def rates(tau):
        return lambda t, s: plant.dynamics(t, s, tau)

    for k in range(round(t_final / hold)):
        sol = solve_ivp(rates(_torque(k * hold)), (0, hold), x, rtol=1e-11, atol=1e-12)
        x = sol.y[:, -1]
        rows.append(x)
    return np.array(rows)


def _mujoco_error(reference, hold, **kwargs) -> np.ndarray:
    plant = _plant(friction=5.0, **kwargs)
    plant.reset(_state())
    rows = [plant.output()[:5]]
    for k in range(len(reference) - 1):
        plant.step(hold, _torque(k * hold))
        rows.append(plant.output()[:5])
    return np.abs(np.array(rows) - reference).max(axis=0)


#: Contact time constants (s) of the no-slip check, each half the last
#: (MuJoCo's timestep a quarter of it).
TIME_CONSTANTS = (0.004, 0.002, 0.001, 0.0005)

#: The largest differences (x, y m; psi rad; v m/s; psidot rad/s) over 3 s
#: at the stiffest contact (0.5 ms) may be: 1.5 times those measured
#: (1.5e-4, 7.9e-5, 2.9e-4, 1.3e-4, 5.0e-4).
NO_SLIP_BOUND = [2.2e-4, 1.2e-4, 4.3e-4, 2e-4, 7.5e-4]


def test_in_the_no_slip_limit_mujoco_moves_as_the_derived_plant():
    hold, t_final = 0.01, 3.0
    reference = _derived_path(t_final, hold)
    assert reference[:, 3].max() > 0.9 and np.ptp(reference[:, 4]) > 2.0  # it moves and turns
    errors = np.array(
        [
            _mujoco_error(reference, hold, timestep=tc / 4, contact=Contact(timeconst=tc))
            for tc in TIME_CONSTANTS
        ]
    )
    # A soft contact lets a rolling wheel creep at a speed proportional to its
    # time constant (the slip it reports), so the differences are first order
    # in it: each halving of the time constant halves them (measured ratios
    # 0.47 to 0.58; at the default 4 ms: 9.4e-4 m, 6.9e-4 m, 2.4e-3 rad,
    # 9.6e-4 m/s, 4.1e-3 rad/s).
    ratios = errors[1:] / errors[:-1]
    assert np.all((ratios > 0.4) & (ratios < 0.65)), ratios
    assert np.all(errors[-1] < NO_SLIP_BOUND), errors[-1]


# -- slip and the sampled loop ---------------------------------------------------------


def test_on_ice_a_hard_torque_makes_the_wheels_slip():
    slips = {}
    for friction in (1.0, 0.05):
        plant = _plant(friction=friction)
        plant.reset(_state())
        for _ in range(300):
            plant.step(1e-3, [0.5, 0.5])
        out = plant.named()
        slips[friction] = min(out["slip_R"], out["slip_L"])
    # 0.5 N m on a 0.08 m wheel asks 6.25 N of a floor that gives 0.05 x 25 N:
    # the wheels spin. On a dry floor (1 x 25 N) they roll.
    assert slips[0.05] > 1.0 and abs(slips[1.0]) < 5e-3, slips


def test_on_ice_a_turn_slides_sideways():
    lateral = {}
    for friction in (1.0, 0.05):
        plant = _plant(friction=friction)
        plant.reset(_state(v=1.0, psidot=2.0))
        worst = 0.0
        for _ in range(200):
            plant.step(1e-3, [0.0, 0.0])
            out = plant.named()
            worst = max(worst, abs(out["slip_lat_R"]), abs(out["slip_lat_L"]))
        lateral[friction] = worst
    # Turning at 1 m/s and 2 rad/s asks 2 m/s^2 sideways of the wheels; ice
    # gives 0.05 g: the robot slides (measured 0.25 m/s), a dry floor holds it
    # (measured 3.9 mm/s, the soft contact's creep).
    assert lateral[0.05] > 0.1 and lateral[1.0] < 0.01, lateral


#: How many times worse the paper's controllers track on ice (friction 0.05)
#: than on a floor where the wheels do not slip (friction 3) over sim1's
#: first 1.5 s, at least (measured: the sum of the three error integrals 8.7
#: times for the OASMC, 3.6 for the ASMC).
ICE_FACTOR = {"oasmc": 4.0, "asmc": 2.0}


@pytest.mark.parametrize("controller", ["oasmc", "asmc"])
def test_the_sampled_loop_runs_on_mujoco_and_tracks_worse_on_ice(controller):
    from wmr_control import closed_loop
    from wmr_control.blocks.metrics import METRIC_NAMES
    from wmr_control.blocks.reference import PATHS
    from wmr_control.loop.scenarios import SCENARIOS

    path, start, t_final = PATHS["sim1"](), SCENARIOS["sim1"].plant_state, 1.5
    derived = closed_loop(path, controller=controller, sample_time=0.01).simulate(t_final, start)
    runs = {}
    for friction in (3.0, 0.05):
        plant = _plant(friction=friction, timestep=1e-3)
        loop = closed_loop(path, controller=controller, sample_time=0.01, plant=plant)
        assert {"plant_slip_R", "plant_normal_L"} <= set(loop.state_labels)
        runs[friction] = loop.simulate(t_final, start)
    errors = ("int_q1_sq", "int_q2_sq", "int_q3_sq")
    grip, ice = runs[3.0].metrics, runs[0.05].metrics
    if controller == "oasmc":
        # Where the wheels keep their grip the loop is the derived one: Table
        # 3's integrals within 4 % (measured 0.4, 0.0, 0.1, 0.7, 1.8 %; the
        # ASMC's switching torques make its wheels slip even there).
        assert np.abs(runs[3.0]["slip_R"]).max() < 0.01
        for name in METRIC_NAMES:
            assert grip[name] == pytest.approx(derived.metrics[name], rel=0.04), name
    assert sum(ice[n] for n in errors) > ICE_FACTOR[controller] * sum(grip[n] for n in errors)
    assert np.abs(runs[0.05]["slip_R"]).max() > 1.0  # m/s: the wheels spun on the ice


def test_a_urdf_robot_rests_on_its_casters():
    from pathlib import Path

    from symbolic.urdf import load_urdf

    robot = load_urdf(Path(__file__).parent / "fixtures" / "urdf" / "mast_casters.urdf")
    plant = _plant(robot=robot)
    geoms = _geoms(plant.xml)
    # A caster ahead and one behind: no support or stop is added.
    assert sorted(n for n in geoms if n.startswith(("caster", "support", "stop"))) == [
        "caster_front_caster_swivel",
        "caster_rear_caster_swivel",
    ]
    mujoco = _mujoco()
    assert mujoco.mj_getTotalmass(plant.model) == pytest.approx(robot.total_mass(), rel=1e-9)
    plant.reset(_state(v=0.3))
    for _ in range(100):
        plant.step(1e-3, [0.0, 0.0])
    out = plant.named()
    # The casters carry the rest of the weight, without friction: only the
    # wheels' viscous friction b slows it, v' = -2 b v / (r^2 m), with m the
    # mass and the wheels' spin inertia seen at the axle.
    assert 0 < out["normal_R"] + out["normal_L"] < robot.total_mass() * 9.81
    wheel, b = robot.right_wheel, robot.loads.wheel_viscous[0]
    m = robot.total_mass() + 2 * wheel.spin / wheel.radius**2
    expected = 0.3 * math.exp(-2 * b / (wheel.radius**2 * m) * 0.1)
    assert expected < 0.29 and out["v"] == pytest.approx(expected, rel=2e-3)
    # Its centre of mass is 1 cm left of the centre line: slowing, it yaws a little.
    assert abs(out["psidot"]) < 0.02


def test_a_scenario_s_events_are_refused_for_an_external_plant():
    from wmr_control import closed_loop

    with pytest.raises(
        ValueError, match=r"path = 'sim1': the scenario's events \(plant_uncertainty"
    ):
        closed_loop("sim1", sample_time=0.01, plant=_plant())


def test_a_constant_force_at_o_pushes_as_the_description_says():
    from dataclasses import replace

    from symbolic.robot import Loads

    robot = replace(paper_robot(), loads=Loads(force_x=2.0))
    plant = _plant(robot=robot, timestep=5e-4, contact=Contact(timeconst=0.002))
    plant.reset(_state(psi=0.7))
    for _ in range(400):  # 0.2 s
        plant.step(5e-4, [0.0, 0.0])
    out = plant.named()
    # Straight ahead along the heading, F / (M + 2 I_w / r^2), the wheels' spin
    # inertia seen at the axle; no yaw (the force acts at O, on the axle).
    accel = 2.0 / (P["M"] + 2 * P["I_w"] / P["r"] ** 2)
    assert out["v"] / 0.2 == pytest.approx(accel, rel=2e-3)
    assert abs(out["psidot"]) < 1e-6 and out["psi"] == pytest.approx(0.7, abs=1e-6)


def test_a_base_of_point_masses_keeps_its_yaw_inertia():
    from symbolic.robot import Body

    # A platform of point masses only: no inertia about its own centre of
    # mass; the base's yaw inertia is the parallel-axis sum, as the derived
    # model's.
    robot = Robot(
        name="points",
        platform=Body("platform", 4.0, (0.05, 0.0, 0.08)),
        bodies=(Body("battery", 2.0, (-0.05, 0.0, 0.05)),),
        right_wheel=paper_robot().right_wheel,
        left_wheel=paper_robot().left_wheel,
    )
    inertial = next(ET.fromstring(robot_mjcf(robot, friction=1.0, timestep=1e-3)).iter("inertial"))
    ixx, iyy, izz = (float(v) for v in inertial.get("fullinertia").split()[:3])
    com_x = (4.0 * 0.05 - 2.0 * 0.05) / 6.0
    expected = 4.0 * (0.05 - com_x) ** 2 + 2.0 * (0.05 + com_x) ** 2 - 2 * P["I_w"] / 2
    assert izz == pytest.approx(expected, rel=1e-9)  # less the wheels' diametral I_w / 2
    assert ixx + iyy >= izz and iyy + izz >= ixx and min(ixx, iyy) > 0


def test_a_robot_that_cannot_stand_is_refused():
    from symbolic.robot import Body

    # Its centre of mass 0.4 m to the left of the wheels: it tips over sideways.
    robot = Robot(
        name="lopsided",
        platform=Body("platform", 5.0, (0.0, 0.4, 0.08), (0.02, 0.02, 0.04, 0, 0, 0)),
        right_wheel=paper_robot().right_wheel,
        left_wheel=paper_robot().left_wheel,
    )
    with pytest.raises(SimulationError, match=r"robot 'lopsided' does not come to rest"):
        _plant(robot=robot)
