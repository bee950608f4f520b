"""The robot in MuJoCo: a physics-engine plant for the sampled loop.

:func:`mujoco_plant` builds the MuJoCo model of a robot description
(:func:`wmr_control.physics.mjcf.robot_mjcf`) and wraps it as an
:class:`~wmr_control.loop.external.ExternalPlant`: named inputs
``tau_R, tau_L`` (N m), a ``step(dt, inputs)``, and the outputs of
:func:`wmr_control.blocks.plant.wmr_plant` (``x, y`` m, ``psi`` rad, ``v``
m/s, ``psidot`` rad/s) plus what only a physics engine has (:data:`OUTPUTS`).
Where the derived plant *assumes* the wheels roll without slipping,
MuJoCo computes contact forces with friction, so the wheels may slip.

Why no ``nlsys`` face: MuJoCo's forward dynamics does give accelerations
for a state and torques, but its contacts make that right-hand side stiff
(a spring-damper of a few ms per contact) and non-smooth (contacts open and
close, friction sticks and slides): ``solve_ivp`` would crawl through it,
and what it integrated would not be MuJoCo's simulation, whose fixed-step
implicit integrator is part of the model (MuJoCo clamps a contact's time
constant to twice the timestep). The plant's place is the sampled loop,
which steps it as MuJoCo is meant to be stepped.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence

import numpy as np

from symbolic.robot import Robot, WMRVariant, paper_robot
from wmr_control.blocks.plant import STATE_NAMES
from wmr_control.core.errors import SimulationError
from wmr_control.core.extras import require
from wmr_control.loop.external import ExternalPlant
from wmr_control.physics.mjcf import Contact, robot_mjcf

__all__ = ["MujocoPlant", "mujoco_plant", "OUTPUTS", "STATE_NAMES"]

#: Every output, in order: the derived plant's, then per wheel (``_R``, ``_L``)
#: its angle ``theta`` (rad) and speed ``omega`` (rad/s) about the axle, its
#: longitudinal slip ``slip`` (m/s: ``r omega`` minus the centre's forward
#: speed, > 0 when it spins faster than it rolls), its lateral slip
#: ``slip_lat`` (m/s: the centre's speed to the left) and the floor's normal
#: force on it ``normal`` (N).
OUTPUTS = (
    *STATE_NAMES,
    *(f"{q}_{side}" for q in ("theta", "omega", "slip", "slip_lat", "normal") for side in "RL"),
)

#: Simulated time (s) the robot rests on the floor before its first reset,
#: at least, so that it starts on settled contacts (also 50 contact time
#: constants).
SETTLE_TIME = 0.3

#: Largest speed (m/s, rad/s) of any of its coordinates for a robot to count
#: as at rest after :data:`SETTLE_TIME` (the paper's: 1e-10).
REST_SPEED = 1e-4


def _log_warning(text: str) -> None:
    """MuJoCo's warnings to Python's logging: without a handler MuJoCo prints
    them and appends them to ``MUJOCO_LOG.TXT`` in the working directory."""
    logging.getLogger(__name__).warning("MuJoCo: %s", str(text).strip())


def _positive(name: str, value, unit: str, upper: float = math.inf) -> float:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not (ok and math.isfinite(value) and 0 < value <= upper):
        allowed = "a finite number > 0" + (f" and <= {upper:.6g}" if upper < math.inf else "")
        raise ValueError(f"{name} = {value!r} is invalid: must be {allowed} ({unit})")
    return float(value)


class MujocoPlant(ExternalPlant):
    """A robot description simulated by MuJoCo (build it with :func:`mujoco_plant`).

    Attributes
    ----------
    inputs : tuple of str
        ``("tau_R", "tau_L")``: the wheel torques (N m), held over a step.
    outputs : tuple of str
        :data:`OUTPUTS`.
    timestep : float
        MuJoCo's timestep (s); :meth:`step` takes steps no longer.
    robot : symbolic.robot.Robot
    friction : float
        The floor's sliding friction coefficient (-).
    contact : Contact
    xml : str
        The MJCF model.
    model, data : mujoco.MjModel, mujoco.MjData
        MuJoCo's own objects, for inspection (``data.energy`` holds the
        potential and kinetic energy, J).
    """

    inputs = ("tau_R", "tau_L")
    outputs = OUTPUTS

    def __init__(
        self,
        robot: Robot,
        friction: float,
        timestep: float,
        contact: Contact,
        support_reach: float | None = None,
    ):
        mujoco = require("mujoco", "physics", "the MuJoCo plant")
        self._mj = mujoco
        if mujoco.get_mju_user_warning() is None:  # a handler of your own stays
            mujoco.set_mju_user_warning(_log_warning)
        self.robot, self.friction, self.timestep, self.contact = robot, friction, timestep, contact
        options = dict(friction=friction, timestep=timestep, contact=contact)
        self.xml = robot_mjcf(robot, support_reach=support_reach, **options)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._base = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "base")
        joint = mujoco.mjtObj.mjOBJ_JOINT
        self._wheel_dofs = [
            (int(m.jnt_dofadr[mujoco.mj_name2id(m, joint, f"wheel_{side}")]), wheel)
            for side, wheel in zip("RL", robot.wheels)
        ]
        self._radii = [w.radius for w in robot.wheels]
        warn = mujoco.mjtWarning
        # views of MuJoCo's counters of the states it found bad and reset
        self._unstable = [
            self.data.warning[w]
            for w in (warn.mjWARN_BADQPOS, warn.mjWARN_BADQVEL, warn.mjWARN_BADQACC)
        ]
        self._ctrl = self.data.ctrl
        self._force_x = robot.loads.force_x
        self._rest = self._settle()
        self.reset(dict.fromkeys(STATE_NAMES, 0.0))

    # -- state ---------------------------------------------------------------------
    def _settle(self) -> np.ndarray:
        """The free joint's position after resting on the floor (module doc)."""
        mj, m, d = self._mj, self.model, self.data
        mj.mj_resetData(m, d)
        n = math.ceil(max(SETTLE_TIME, 50 * self.contact.timeconst) / self.timestep)
        for _ in range(n):
            mj.mj_step(m, d)
        moving = not np.all(np.abs(d.qvel) < REST_SPEED)  # it tips over, or bounces on
        if moving or not np.all(np.isfinite(d.qpos)) or any(w.number for w in self._unstable):
            raise SimulationError(
                f"robot {self.robot.name!r} does not come to rest on the floor "
                f"(timestep {self.timestep:g} s, contact {self.contact})",
                time=float(d.time),
                signal="qpos",
            )
        return d.qpos[:7].copy()

    def reset(self, state: Mapping[str, float]) -> None:
        """Start from the robot's ``x, y`` (m), ``psi`` (rad), ``v`` (m/s) and
        ``psidot`` (rad/s) on settled contacts, the wheels rolling without
        slip, their angles 0, at time 0."""
        values = {}
        for name in STATE_NAMES:
            value = state[name]
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise ValueError(f"state[{name!r}] = {value!r} is invalid: must be a finite number")
            values[name] = float(value)
        mj, m, d = self._mj, self.model, self.data
        mj.mj_resetData(m, d)
        psi, v, w = values["psi"], values["v"], values["psidot"]
        yaw = np.array([math.cos(psi / 2), 0.0, 0.0, math.sin(psi / 2)])
        quat = np.zeros(4)
        mj.mju_mulQuat(quat, yaw, self._rest[3:7])
        d.qpos[:7] = [values["x"], values["y"], self._rest[2], *quat]
        heading = np.array([math.cos(psi), math.sin(psi), 0.0])
        d.qvel[0:3] = v * heading  # the free joint's linear velocity: world frame
        rot = np.zeros(9)
        mj.mju_quat2Mat(rot, quat)
        d.qvel[3:6] = rot.reshape(3, 3).T @ np.array([0.0, 0.0, w])  # body frame
        for dof, wheel in self._wheel_dofs:
            d.qvel[dof] = (v - w * wheel.centre[1]) / wheel.radius
        mj.mj_forward(m, d)
        self._psi = psi
        self._output = self._read()

    def step(self, dt: float, inputs: Sequence[float]) -> None:
        """Advance by ``dt`` (s, ``0 < dt``) with the torques ``inputs``
        (``tau_R, tau_L``, N m) held, in equal steps of at most :attr:`timestep`.

        Raises
        ------
        SimulationError
            MuJoCo's state became non-finite or its accelerations blew up
            (the time and the signal named).
        """
        mj, m, d = self._mj, self.model, self.data
        if not (isinstance(dt, (int, float)) and 0 < dt < math.inf):
            raise ValueError(f"dt = {dt!r} is invalid: must be a finite number > 0 (s)")
        tau_r, tau_l = inputs  # a ValueError if not two
        for name, u in (("tau_R", tau_r), ("tau_L", tau_l)):
            if not math.isfinite(u):
                raise SimulationError(f"{name} = {u!r} is not finite", time=d.time, signal=name)
        self._ctrl[:] = (tau_r, tau_l)
        n = 1 if dt <= self.timestep * (1 + 1e-9) else math.ceil(dt / self.timestep - 1e-9)
        h = dt / n
        resize = abs(h - self.timestep) > 1e-12 * self.timestep
        if resize:  # a shorter last step (the loop's sample time not a multiple)
            m.opt.timestep = h
        start = float(d.time)
        try:
            for k in range(n):
                # step2 then step1: the positions, velocities and sensors are
                # those of the new state when step returns (mj_step leaves them
                # one step behind); the contact forces are the last solve's.
                if self._force_x:
                    self._apply_loads()
                mj.mj_step2(m, d)
                mj.mj_step1(m, d)
                if any(w.number for w in self._unstable):
                    raise SimulationError(
                        "MuJoCo found unstable accelerations and reset its state (shorten "
                        "the timestep or soften the contact)",
                        time=start + k * h,
                        signal="qacc",
                    )
        finally:
            if resize:
                m.opt.timestep = self.timestep
        self._output = self._read()

    def output(self) -> list[float]:
        """The current outputs, ordered as :data:`OUTPUTS`."""
        return list(self._output)

    def named(self) -> dict:
        """The current outputs by name."""
        return dict(zip(self.outputs, self._output))

    # -- internals -----------------------------------------------------------------
    def _apply_loads(self) -> None:
        """The description's constant force at O along the robot's x axis."""
        fx, d = self._force_x, self.data
        rot = d.xmat[self._base].reshape(3, 3)
        force = fx * rot[:, 0]
        lever = d.xpos[self._base] - d.xipos[self._base]  # from the centre of mass to O
        d.xfrc_applied[self._base, :3] = force
        d.xfrc_applied[self._base, 3:] = np.cross(lever, force)

    def _check(self, values) -> None:
        """A SimulationError if an output is not finite."""
        d = self.data
        for name, value in zip(self.outputs, values):
            if not math.isfinite(value):
                raise SimulationError(
                    f"MuJoCo's state became non-finite (timestep {self.timestep:g} s too long "
                    "for the contact, or torques too large)",
                    time=float(d.time),
                    signal=name,
                )

    def _read(self) -> tuple[float, ...]:
        """The outputs from the sensors (``mjcf.SENSORS``)."""
        s = self.data.sensordata.tolist()
        fx, fy = s[3], s[4]
        norm = math.hypot(fx, fy)
        fx, fy = fx / norm, fy / norm  # the heading, level
        yaw = math.atan2(fy, fx)
        self._psi += math.remainder(yaw - self._psi, 2 * math.pi)  # continuous, as the model's
        out = [s[0], s[1], self._psi, s[6] * fx + s[7] * fy, s[11]]
        speeds = [(s[16 + 3 * k] * fx + s[17 + 3 * k] * fy, s[17 + 3 * k] * fx - s[16 + 3 * k] * fy)
                  for k in range(2)]  # fmt: skip
        out += s[12:16]  # theta_R, theta_L, omega_R, omega_L
        out += [r * s[14 + k] - speeds[k][0] for k, r in enumerate(self._radii)]
        out += [speeds[k][1] for k in range(2)]
        out += [abs(s[24]), abs(s[27])]  # the floor's vertical force on each wheel
        self._check(out)
        return tuple(out)


def mujoco_plant(
    robot=None,
    *,
    friction: float = 1.0,
    timestep: float = 1e-3,
    contact: Contact | None = None,
    support_reach: float | None = None,
) -> MujocoPlant:
    """The robot simulated by MuJoCo, as a plant for the sampled loop.

    Parameters
    ----------
    robot : symbolic.robot.Robot or WMRVariant, optional
        The robot description (Python, :func:`symbolic.robot.paper_robot`,
        a variant of the paper's, or one read by ``load_urdf``); the paper's
        robot by default.
    friction : float, optional
        Sliding friction coefficient of the wheels on the floor (-), finite
        and ``> 0``; 1 is rubber on concrete, 0.05 is ice.
    timestep : float, optional
        MuJoCo's timestep (s): ``> 0`` and at most half
        ``contact.timeconst`` (a shorter contact is not simulated, MuJoCo
        would soften it).
    contact : Contact, optional
        The soft contacts' stiffness (:class:`~wmr_control.physics.mjcf.Contact`;
        default ``Contact()``).
    support_reach : float, optional
        For a robot without casters (the paper's): how far ahead of ``O``
        (m) its frictionless support is, on the side of its centre of mass;
        the track width ``2 d`` by default. The closer, the more of the weight
        it carries away from the wheels, and the sooner braking lifts them.

    Returns
    -------
    MujocoPlant
        Inputs ``tau_R, tau_L`` (N m), outputs :data:`OUTPUTS`; give it to
        ``closed_loop(..., sample_time=..., plant=...)``.

    Raises
    ------
    wmr_control.core.extras.MissingExtra
        MuJoCo is not installed (``pip install "wmr-control[physics]"``).
    ValueError
        A parameter out of its range (named, with the allowed range).

    Examples
    --------
    >>> plant = mujoco_plant(friction=1.0)  # doctest: +SKIP
    >>> plant.reset({"x": 0, "y": 0, "psi": 0, "v": 0.5, "psidot": 0})  # doctest: +SKIP
    >>> plant.step(0.01, [0.0, 0.0])  # doctest: +SKIP
    >>> round(plant.named()["x"], 6)  # 10 ms at 0.5 m/s  # doctest: +SKIP
    0.005
    """
    if robot is None:
        robot = paper_robot()
    elif isinstance(robot, WMRVariant):
        robot = Robot.from_variant(robot)
    elif not isinstance(robot, Robot):
        raise TypeError(f"robot must be a Robot or a WMRVariant, got {robot!r}")
    contact = Contact() if contact is None else contact
    if not isinstance(contact, Contact):
        raise TypeError(f"contact must be a Contact, got {contact!r}")
    friction = _positive("friction", friction, "-")
    timestep = _positive("timestep", timestep, "s", contact.timeconst / 2)
    if support_reach is not None:
        support_reach = _positive("support_reach", support_reach, "m")
    return MujocoPlant(robot, friction, timestep, contact, support_reach)
