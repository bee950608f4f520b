"""The derived model against an independent rigid-body library, Pinocchio.

Each fixture URDF is loaded by Pinocchio on a planar root joint
(``JointModelPlanar``: x, y and the yaw of the root link). Its mass matrix
(CRBA) and non-linear effects (RNEA, gravity included) are reduced onto the
rolling constraints of a differential drive: with ``u = (v, psidot)`` the
speed of O and the yaw rate,

- the root's local velocity is that of a point of the platform: no lateral
  slip of O;
- each driven wheel's joint rate is ``s (v - psidot y_c) / r``, ``y_c`` the
  wheel centre's lateral position from O and ``s = ±1`` its joint axis'
  direction;
- every other joint (caster swivels and wheels) is at rest at zero.

``qdot = T u`` with a constant ``T``, so ``T' M T u' = T' (tau - nle)``. The
wheel centres, joint axes, damping and friction come from Pinocchio's own
reading of the file; only the wheel radii are taken from the description.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import sympy as sm

pin = pytest.importorskip(
    "pinocchio", reason="the Pinocchio check needs the 'pin' package (pip install pin)"
)

from symbolic.urdf import load_urdf  # noqa: E402
from symbolic.wmr_model import WMRVariant, wmr_model  # noqa: E402

FIXTURES = Path(__file__).parent / "fixtures" / "urdf"
NAMES = ["paper", "mast_casters", "unequal_wheels"]
SAMPLES = 200
TOLERANCE = 1e-9


def model_function(model):
    """``f(v, psidot, tau_R, tau_L, F_f, tau_f) -> (v', psidot')`` at the defaults."""
    acc = model.to_plain(model.accelerations)
    acc = acc.xreplace({model.parameters[k]: v for k, v in model.parameter_defaults.items()})
    st = model.state_symbols()
    args = [st[3], st[4], *(model.inputs[k] for k in ("tau_R", "tau_L", "F_f", "tau_f"))]
    assert acc.free_symbols <= set(args), acc.free_symbols - set(args)
    return sm.lambdify(args, list(acc), "numpy")


class PinocchioRobot:
    """A URDF in Pinocchio, reduced onto the rolling constraints."""

    def __init__(self, path: Path, radii: tuple, wheel_joints: tuple):
        self.model = pin.buildModelFromUrdf(str(path), pin.JointModelPlanar())
        self.data = self.model.createData()
        m = self.model
        self.root = m.joints[m.getJointId("root_joint")]
        q0 = pin.neutral(m)
        pin.forwardKinematics(m, self.data, q0)
        pin.computeJointJacobians(m, self.data, q0)
        self.wheels = []
        centres = []
        for name, r in zip(wheel_joints, radii):
            jid = m.getJointId(name)
            joint = m.joints[jid]
            centre = self.data.oMi[jid].translation.copy()
            jac = pin.getJointJacobian(m, self.data, jid, pin.ReferenceFrame.WORLD)
            axis = jac[3:, joint.idx_v]
            sign = 1.0 if axis[1] > 0 else -1.0
            self.wheels.append((joint, sign, r))
            centres.append(centre - np.array([0.0, 0.0, r]))
        self.origin = 0.5 * (centres[0] + centres[1])  # O in the root frame
        self.centres_y = [self.data.oMi[m.getJointId(n)].translation[1] for n in wheel_joints]
        # qdot = T u, constant
        T = np.zeros((m.nv, 2))
        p = -self.origin  # the root's origin from O
        i = self.root.idx_v
        T[i, :] = [1.0, -p[1]]
        T[i + 1, :] = [0.0, p[0]]
        T[i + 2, :] = [0.0, 1.0]
        for (joint, sign, r), yc in zip(self.wheels, self.centres_y):
            y_from_o = yc - self.origin[1]
            T[joint.idx_v, :] = [sign / r, -sign * y_from_o / r]
        self.T = T

    def accelerations(self, pose, u, tau, f_f, tau_f, wheel_angles, eps=1e-3):
        m, d = self.model, self.data
        q = pin.neutral(m)
        i = self.root.idx_q
        q[i : i + 4] = [pose[0], pose[1], np.cos(pose[2]), np.sin(pose[2])]
        for (joint, _, _), angle in zip(self.wheels, wheel_angles):
            if joint.nq == 2:
                q[joint.idx_q : joint.idx_q + 2] = [np.cos(angle), np.sin(angle)]
            else:
                q[joint.idx_q] = angle
        v = self.T @ np.asarray(u)
        mass = pin.crba(m, d, q)
        mass = np.triu(mass) + np.triu(mass, 1).T
        nle = pin.rnea(m, d, q, v, np.zeros(m.nv))
        gen = np.zeros(m.nv)
        for (joint, sign, _), t in zip(self.wheels, tau):
            k = joint.idx_v
            rate = v[k]
            friction = m.damping[k] * rate + m.friction[k] * np.clip(rate / eps, -1, 1)
            gen[k] = sign * (t - tau_f) - friction
        reduced_mass = self.T.T @ mass @ self.T
        reduced_force = self.T.T @ (gen - nle) + np.array([-f_f, 0.0])
        return np.linalg.solve(reduced_mass, reduced_force)


def _compare(pinocchio, function, limit, rng, samples=SAMPLES):
    worst = 0.0
    for _ in range(samples):
        pose = rng.uniform([-5, -5, -np.pi], [5, 5, np.pi])
        u = rng.uniform([-2.0, -3.0], [2.0, 3.0])
        tau = rng.uniform(-limit, limit, 2)
        f_f, tau_f = rng.uniform(-1, 1), rng.uniform(-0.2, 0.2)
        angles = rng.uniform(-np.pi, np.pi, 2)
        expected = pinocchio.accelerations(pose, u, tau, f_f, tau_f, angles)
        got = np.array(function(u[0], u[1], tau[0], tau[1], f_f, tau_f), dtype=float)
        worst = max(worst, float(np.max(np.abs(got - expected)) / np.max(np.abs(expected))))
    return worst


@pytest.fixture(scope="module")
def robots():
    return {name: load_urdf(FIXTURES / f"{name}.urdf") for name in NAMES}


@pytest.mark.parametrize("name", NAMES)
def test_accelerations_equal_pinocchio(name, robots, rng):
    robot = robots[name]
    model = wmr_model(robot)
    pinocchio = PinocchioRobot(
        FIXTURES / f"{name}.urdf",
        (robot.right_wheel.radius, robot.left_wheel.radius),
        (robot.right_wheel.name, robot.left_wheel.name),
    )
    # the two readings of the file agree on where O is: the description's
    # wheel centres are Pinocchio's, moved to O
    for wheel, yc in zip(robot.wheels, pinocchio.centres_y):
        assert wheel.centre[1] == pytest.approx(yc - pinocchio.origin[1], abs=1e-12)
    limit = robot.torque_limit if np.isfinite(robot.torque_limit) else 10.0
    worst = _compare(pinocchio, model_function(model), limit, rng)
    print(f"{name}: max relative error {worst:.3g} over {SAMPLES} states")
    assert worst < TOLERANCE


def test_the_paper_urdf_is_the_papers_model(rng):
    """The paper's fixture in Pinocchio against wmr_model() at Table 2."""
    model = wmr_model(WMRVariant())
    pinocchio = PinocchioRobot(
        FIXTURES / "paper.urdf", (0.08, 0.08), ("right_wheel_joint", "left_wheel_joint")
    )
    worst = _compare(pinocchio, model_function(model), 15.0, rng)
    print(f"paper vs wmr_model(): max relative error {worst:.3g}")
    assert worst < TOLERANCE


def _projected(wheel):
    """The wheel with its axle projected onto y, its moments and hub offset kept."""
    s, dm = wheel.spin, wheel.diametral
    x, y, z = wheel.centre
    com = (x, y + wheel.axial_offset, z)
    return replace(wheel, axle=(0.0, 1.0, 0.0), inertia=(dm, s, dm, 0, 0, 0), com=com)


def test_projecting_the_tilted_axles_would_cost(robots, rng):
    """The tilt decision, measured: the unequal-wheel robot (axles tilted by
    4.8e-6 and 8.0e-4 rad as written) with its axles projected onto y is off
    Pinocchio by about the tilt, 1e5 times the tolerance; kept exactly
    (test above) it agrees to rounding."""
    robot = robots["unequal_wheels"]
    flat = replace(
        robot, right_wheel=_projected(robot.right_wheel), left_wheel=_projected(robot.left_wheel)
    )
    pinocchio = PinocchioRobot(
        FIXTURES / "unequal_wheels.urdf", (0.1, 0.095), ("wheel_R_joint", "wheel_L_joint")
    )
    worst = _compare(pinocchio, model_function(wmr_model(flat)), 10.0, rng, samples=50)
    print(f"unequal_wheels with projected axles: max relative error {worst:.3g}")
    assert 1e-6 < worst < 1e-2


def test_casters_are_lumped_not_dropped(robots, rng):
    """The comparison can fail: the mast robot without its lumped casters is
    far from Pinocchio (which has them, at rest at zero)."""
    robot = robots["mast_casters"]
    assert [c.name for c in robot.casters] == ["front_caster_swivel", "rear_caster_swivel"]
    pinocchio = PinocchioRobot(
        FIXTURES / "mast_casters.urdf", (0.1, 0.1), ("right_wheel_joint", "left_wheel_joint")
    )
    without = replace(robot, casters=())
    worst = _compare(pinocchio, model_function(wmr_model(without)), 20.0, rng, samples=20)
    assert worst > 1e-3
