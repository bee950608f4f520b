"""What a robot's controller measures at each sample: encoders, gyro, pose.

The continuous loop hands the controller the exact robot state. On a board
the controller reads, once per sample ``t_k = k Ts``:

- **wheel encoders** with ``N`` counts per revolution: the count of each
  wheel is ``floor(theta N / (2 pi))`` (``theta`` the wheel's angle, rad).
  Velocities come from differencing counts over the last sample,

      v      = r (dR + dL) / (2 Ts),   psidot = r (dR - dL) / (2 d Ts),
      dR, dL = 2 pi (n[k] - n[k-1]) / N       (wheel angle increments, rad)

  (eq (33) inverted, with the board's ``r`` and ``d``); ``N = None`` is an
  ideal encoder: the exact angles, so the differences have no quantisation
  but still average over the sample;
- a **gyro**: ``psidot + bias + w[k]`` with ``w[k]`` white noise of density
  ``gyro_noise`` (rad/s/sqrt(Hz)), i.e. a standard deviation of
  ``gyro_noise / sqrt(Ts)`` per sample, drawn from a generator seeded by
  ``(seed, k)`` (the same run gives the same noise, whatever calls
  python-control makes);
- the **pose** ``x, y, psi`` from ground truth (``pose="truth"``), from
  odometry on the counts (``"odometry"``: heading from the count difference,
  position along the mean heading of the sample), or odometry with the
  heading integrated from the gyro (``"odometry_gyro"``, trapezoidal);
- the **yaw rate** ``psidot`` from the encoders or from the gyro
  (``yaw_rate``).

``Sensors()`` (the default) is ideal: the controller gets the exact state at
the sample times (the continuous loop's signals, sampled). Odometry starts at
the true initial pose; the first sample's velocities are the true ones (as if
the robot had moved at them before ``t = 0``).

:func:`sensor_system` is the block, a python-control discrete system
``ct.nlsys(..., dt=Ts)``: inputs the true ``x, y, psi, v, psidot`` and the
wheel angles ``theta_R, theta_L``; outputs the measured ``x, y, psi, v,
psidot`` (named ``meas_<signal>``). The one-sample computation delay is a
property of the loop (:func:`wmr_control.loop.sampled.sampled_loop`,
``delay=1``).

:func:`sensors_spec` is the one definition of these equations: a discrete
declaration (``discrete=True``, :mod:`wmr_control.engine.declaration`) in
SymPy that the block above, the sampled loop, its machine code and the
batch engine all run, one declaration per structure (:func:`sensor_structure`: the pose and yaw-rate
sources, the velocity window, quantised or exact encoders, the gyro and its
noise), the numbers (encoder step, the board's wheels, the gyro's bias and
noise density) as parameters ``sensors_*`` (:func:`sensor_params`), and an
input ``noise_gyro`` that the loop fills with :func:`gyro_noise`.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, fields

import control as ct
import numpy as np
import sympy as sm

from wmr_control.core.parameters import Param, ParamSet
from wmr_control.engine.declaration import (
    TS,
    BlockSpec,
    Declaration,
    cached_factory,
    signal_symbols,
)

__all__ = [
    "EncoderAngle",
    "MAX_ENCODER_COUNTS",
    "NOISE_INPUT",
    "POSE_SOURCES",
    "YAW_RATE_SOURCES",
    "TRUE_SIGNALS",
    "MEASURED_SIGNALS",
    "Sensors",
    "gyro_noise",
    "sensor_system",
    "sensor_initial_state",
    "sensor_params",
    "sensor_states",
    "sensor_structure",
    "sensors_spec",
]

POSE_SOURCES = ("truth", "odometry", "odometry_gyro")
YAW_RATE_SOURCES = ("encoder", "gyro")
#: Inputs of the sensor block: the robot's true state and wheel angles (rad).
TRUE_SIGNALS = ("x", "y", "psi", "v", "psidot", "theta_R", "theta_L")
#: What the controller gets (outputs ``meas_<name>``).
MEASURED_SIGNALS = ("x", "y", "psi", "v", "psidot")
#: States of the sensor block.
SENSOR_STATES = (
    "started",
    "theta_R_prev",
    "theta_L_prev",
    "x_odo",
    "y_odo",
    "psi_odo",
    "gyro_prev",
)


#: The most encoder counts per revolution accepted: beyond any encoder made,
#: and a count ``N theta / 2 pi`` stays an exact double (below 2^53) for
#: 2^21 wheel revolutions (a 0.1 m wheel: 1 300 km).
MAX_ENCODER_COUNTS = 2**32


def _positive(name, value, *, integer=False, allow_none=False, most=None):
    if value is None and allow_none:
        return None
    if integer:
        ok = isinstance(value, numbers.Integral) and not isinstance(value, bool) and value > 0
        if ok and most is not None and value > most:
            shown = value if value < 10**30 else f"about 10^{len(str(value)) - 1}"
            raise ValueError(
                f"Sensors.{name} = {shown} is invalid: must be at most {most} (2^32) counts "
                "per revolution"
            )
        if not ok:
            raise ValueError(f"Sensors.{name} = {value!r} is invalid: must be a positive integer")
        return int(value)
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"Sensors.{name} = {value!r} is invalid: must be a finite number")
    return float(value)


@dataclass(frozen=True)
class Sensors:
    """The sensor models of a sampled loop (module doc); default ideal.

    Attributes
    ----------
    encoder_counts : int or None
        Counts per wheel revolution (``N``, 1 to :data:`MAX_ENCODER_COUNTS`
        = 2^32); ``None``: ideal encoders.
        Used for the velocities, and for the pose when it is odometry.
        With ``encoder_counts=None``, ``pose="truth"`` and ``yaw_rate="encoder"``
        the velocities are the exact samples (no differencing).
    gyro_noise : float
        White-noise density of the gyro (rad/s/sqrt(Hz)), >= 0.
    gyro_bias : float
        Constant bias of the gyro (rad/s).
    pose : {"truth", "odometry", "odometry_gyro"}
    yaw_rate : {"encoder", "gyro"}
    seed : int
        Seed of the gyro's noise.
    wheel_radius, half_track : float, optional
        The board's ``r`` and ``d`` (m) for the odometry (default: the
        controller's nominal values, Table 2).
    velocity_window : int
        Velocities from the count differences over the last ``M`` samples
        divided by ``M Ts`` (default 1: the last sample): ``M`` times finer
        resolution, ``(M - 1) Ts / 2`` more lag.
    """

    encoder_counts: int | None = None
    gyro_noise: float = 0.0
    gyro_bias: float = 0.0
    pose: str = "truth"
    yaw_rate: str = "encoder"
    seed: int = 0
    wheel_radius: float | None = None
    half_track: float | None = None
    velocity_window: int = 1

    def __post_init__(self) -> None:
        _positive(
            "encoder_counts",
            self.encoder_counts,
            integer=True,
            allow_none=True,
            most=MAX_ENCODER_COUNTS,
        )
        if _positive("gyro_noise", self.gyro_noise) < 0:
            raise ValueError(f"Sensors.gyro_noise = {self.gyro_noise!r} is invalid: must be >= 0")
        _positive("gyro_bias", self.gyro_bias)
        if self.pose not in POSE_SOURCES:
            raise ValueError(
                f"Sensors.pose = {self.pose!r} is invalid: allowed values are {POSE_SOURCES}"
            )
        if self.yaw_rate not in YAW_RATE_SOURCES:
            raise ValueError(
                f"Sensors.yaw_rate = {self.yaw_rate!r} is invalid: allowed values are "
                f"{YAW_RATE_SOURCES}"
            )
        if not (
            isinstance(self.seed, numbers.Integral)
            and not isinstance(self.seed, bool)
            and self.seed >= 0
        ):
            raise ValueError(f"Sensors.seed = {self.seed!r} is invalid: must be an integer >= 0")
        _positive("velocity_window", self.velocity_window, integer=True)
        for name in ("wheel_radius", "half_track"):
            value = getattr(self, name)
            if value is not None and not _positive(name, value) > 0:
                raise ValueError(f"Sensors.{name} = {value!r} is invalid: must be > 0 (m)")

    @property
    def ideal(self) -> bool:
        """True when the controller gets the exact samples of the state."""
        return (
            self.encoder_counts is None
            and self.pose == "truth"
            and self.yaw_rate == "encoder"
            and self.gyro_noise == 0.0
            and self.gyro_bias == 0.0
        )

    @property
    def uses_gyro(self) -> bool:
        return self.pose == "odometry_gyro" or self.yaw_rate == "gyro"

    def describe(self) -> str:
        """A short label (``"ideal"``, ``"1024 counts"``, ``"1024 counts, odometry_gyro"``)."""
        if self.ideal:
            return "ideal"
        parts = [f"{self.encoder_counts} counts" if self.encoder_counts else "exact encoders"]
        if self.velocity_window > 1:
            parts.append(f"velocities over {self.velocity_window} samples")
        if self.pose != "truth":
            parts.append(f"pose {self.pose}")
        if self.uses_gyro:
            parts.append(f"gyro {self.gyro_noise:g} rad/s/rtHz, bias {self.gyro_bias:g} rad/s")
        return ", ".join(parts)

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def _board_wheels(sensors: Sensors, r, d: float) -> tuple[float, float, float]:
    """``(r_R, r_L, d)`` of the board: ``r`` one wheel radius or the right and
    left wheels' ``(r_R, r_L)``, ``d`` the half-track (m), unless ``sensors``
    sets them."""
    r_R, r_L = (r, r) if isinstance(r, numbers.Real) else (float(r[0]), float(r[1]))
    if sensors.wheel_radius:
        r_R = r_L = sensors.wheel_radius
    return float(r_R), float(r_L), float(sensors.half_track or d)


def gyro_noise(sensors: Sensors, k: int) -> float:
    """The gyro's standard normal number at sample ``k``: a function of
    ``(sensors.seed, k)`` alone (the Python block and the machine-code loop
    draw the same numbers; a sampled loop's parameter ``sensors_seed`` sets
    the seed per run)."""
    if not (sensors.uses_gyro and sensors.gyro_noise > 0.0):
        return 0.0
    return float(np.random.default_rng([int(sensors.seed), int(k)]).standard_normal())


def sensor_states(sensors: Sensors | None = None) -> list[str]:
    """The state labels of the sensor block (a history of the wheel angles
    when ``velocity_window > 1``)."""
    window = 1 if sensors is None else sensors.velocity_window
    if window == 1:
        return list(SENSOR_STATES)
    return [
        *SENSOR_STATES,
        "seen",
        *(f"theta_R_{j}" for j in range(1, window + 1)),
        *(f"theta_L_{j}" for j in range(1, window + 1)),
    ]


def sensor_initial_state(plant_state, wheel_angles=(0.0, 0.0), sensors=None) -> np.ndarray:
    """The sensor block's state before the first sample (nothing read yet)."""
    x, y, psi = (float(v) for v in list(plant_state)[:3])
    base = [0.0, float(wheel_angles[0]), float(wheel_angles[1]), x, y, psi, 0.0]
    window = 1 if sensors is None else sensors.velocity_window
    if window > 1:
        base += [0.0] + [float(wheel_angles[0])] * window + [float(wheel_angles[1])] * window
    return np.array(base)


def sensor_system(
    sensors: Sensors | None,
    sample_time: float,
    *,
    wheel_radius: float | tuple[float, float] = 0.08,
    half_track: float = 0.145,
    name: str = "sensors",
) -> ct.NonlinearIOSystem:
    """The sensors as a python-control discrete block (module doc).

    Parameters
    ----------
    sensors : Sensors or None
        ``None``: ideal.
    sample_time : float
        ``Ts`` (s), > 0: the block's ``dt``.
    wheel_radius : float or (float, float)
        The board's wheel radius ``r`` (m), or the right and left wheels'
        ``(r_R, r_L)``, unless ``sensors`` sets it.
    half_track : float
        The board's ``d`` (m) unless ``sensors`` sets it.
    name : str

    Returns
    -------
    NonlinearIOSystem
        Inputs :data:`TRUE_SIGNALS`; outputs ``meas_x, meas_y, meas_psi,
        meas_v, meas_psidot``; states :func:`sensor_states` (start them with
        :func:`sensor_initial_state`); ``sys.sensors`` the model.

    Examples
    --------
    Both wheels of a 1024-count encoder turn 1 rad in 10 ms: 162 counts
    (0.994 rad) are seen, and odometry moves the robot r * 0.994 rad:

    >>> blk = sensor_system(Sensors(encoder_counts=1024, pose="odometry"), 0.01)
    >>> x0 = sensor_initial_state([0.0, 0.0, 0.0])
    >>> x1 = blk.dynamics(0.0, x0, [0, 0, 0, 8.0, 0, 0.0, 0.0])
    >>> y = blk.output(0.01, x1, [0, 0, 0, 8.0, 0, 1.0, 1.0])
    >>> [round(float(y[0]), 5), round(float(y[3]), 4)]  # x (m), v = 0.08 * 162 * 2 pi / 1024 / 0.01
    [0.07952, 7.9522]
    """
    sensors = Sensors() if sensors is None else sensors
    if not isinstance(sensors, Sensors):
        raise TypeError(f"sensors must be a Sensors or None, got {type(sensors).__name__}")
    if isinstance(sample_time, bool) or not (
        isinstance(sample_time, numbers.Real) and math.isfinite(sample_time) and sample_time > 0
    ):
        raise ValueError(
            f"sample_time = {sample_time!r} is invalid: must be a finite number > 0 (s)"
        )
    from wmr_control.engine.discrete import discrete_program, python_step
    from wmr_control.engine.evaluator import ProgramCall
    from wmr_control.engine.status import program_view

    ts = float(sample_time)
    spec = sensors_spec(sensors)
    decl = spec.default
    dp = discrete_program([("sensors", spec, None)], external=list(decl.inputs))
    values = dp.defaults({**sensor_params(sensors, wheel_radius, half_track), "sample_time": ts})
    vector, step = dp.vector(values), python_step(dp)
    noisy = NOISE_INPUT in decl.inputs
    labels = [*dp.output_labels, *dp.state_labels]
    call = ProgramCall(program_view(dp.program), labels, [*dp.state_labels, *dp.input_labels])

    def evaluate(t, x, u):
        # the gyro's number of this sample: a function of (seed, k) alone
        noise = [gyro_noise(sensors, int(round(t / ts)))] if noisy else []
        return call(step, t, [float(v) for v in (*x, *u)] + noise, vector)

    def output(t, x, u, params):
        return evaluate(t, x, u)[: dp.n_outputs]

    def update(t, x, u, params):
        return evaluate(t, x, u)[dp.n_outputs :]

    sys = ct.nlsys(
        update,
        output,
        inputs=list(TRUE_SIGNALS),
        outputs=[f"meas_{n}" for n in MEASURED_SIGNALS],
        states=sensor_states(sensors),
        dt=float(sample_time),
        name=name,
    )
    sys.sensors = sensors
    sys.program = dp
    return sys


# --------------------------------------------------------------------------
# The sensors as a declaration (a discrete block like every other block)
# --------------------------------------------------------------------------

#: The input of the gyro's standard normal number of sample ``k`` (present
#: when the gyro is used with noise): the loop fills it with
#: ``gyro_noise(sensors, k)`` (the seed is the loop's, not the declaration's).
NOISE_INPUT = "noise_gyro"
#: The board's wheels when neither the loop nor the ``Sensors`` set them
#: (the controller's nominal values, Table 2; as :func:`sensor_system`).
DEFAULT_WHEEL_RADIUS = 0.08
DEFAULT_HALF_TRACK = 0.145

_STATE_UNITS = {
    "started": "-",
    "theta_R_prev": "rad",
    "theta_L_prev": "rad",
    "x_odo": "m",
    "y_odo": "m",
    "psi_odo": "rad",
    "gyro_prev": "rad/s",
    "seen": "samples",
}
_SIGNAL_UNITS = {
    "x": "m",
    "y": "m",
    "psi": "rad",
    "v": "m/s",
    "psidot": "rad/s",
    "theta_R": "rad",
    "theta_L": "rad",
    NOISE_INPUT: "-",
}


class EncoderAngle(sm.Function):
    """``EncoderAngle(theta, step) = floor(theta / step) step``: the angle an
    encoder reports, a whole number of counts (rad).

    It is ``sympy.floor`` (``.rewrite(sm.floor)``; numbers evaluate to it)
    printed as one division, ``math.floor(theta / step) * step`` (Python,
    numba, lambdify), ``numpy.floor(...)`` and ``floor(theta / step) * step``
    (C): written as ``sm.floor(theta / step) * step`` the quotient is
    ``theta * step**-1``, and common-subexpression elimination computes
    ``theta * (1 / step)``, whose floor differs from ``floor(theta / step)``
    by one count for about 7.5 % of the angles that are exactly on a count
    (a wheel at rest on a count: the previous sample's reported angle).
    """

    nargs = 2
    is_real = True

    @classmethod
    def eval(cls, theta, step):
        if theta.is_Number and step.is_Number:
            return sm.floor(theta / step) * step
        return None

    def fdiff(self, argindex=1):
        return sm.S.Zero  # piecewise constant (the jumps are not differentiated)

    def _eval_rewrite_as_floor(self, theta, step, **kwargs):
        return sm.floor(theta / step) * step

    def _code(self, printer, floor: str) -> str:
        theta, step = (printer._print(a) for a in self.args)
        return f"({floor}(({theta}) / ({step})) * ({step}))"

    def _pythoncode(self, printer):
        return self._code(printer, printer._module_format("math.floor"))

    _lambdacode = _pythoncode

    def _numpycode(self, printer):
        return self._code(printer, printer._module_format("numpy.floor"))

    def _ccode(self, printer):
        return self._code(printer, "floor")


def sensor_structure(sensors: Sensors) -> tuple:
    """What selects the sensors' declaration (its code), as a tuple:
    ``(pose, yaw_rate, velocity_window, quantised, uses_gyro, noisy,
    exact)``. ``quantised``: finite encoder counts; ``noisy``: the gyro is
    used with a noise density > 0 (the declaration then has the input
    ``noise_gyro``); ``exact``: exact encoders and the pose from truth, so
    ``v, psidot`` are the exact samples. Numbers (counts, wheels, bias,
    noise density) are parameters, not structure."""
    quantised = sensors.encoder_counts is not None
    noisy = sensors.uses_gyro and sensors.gyro_noise > 0.0
    exact = not quantised and sensors.pose == "truth"
    return (
        sensors.pose,
        sensors.yaw_rate,
        int(sensors.velocity_window),
        quantised,
        sensors.uses_gyro,
        noisy,
        exact,
    )


def _sensor_paramset(sensors: Sensors, structure: tuple) -> ParamSet:
    _, _, _, quantised, uses_gyro, noisy, _ = structure
    params = []
    if quantised:
        params.append(
            Param(
                "encoder_step",
                2.0 * math.pi / sensors.encoder_counts,
                "rad",
                "one encoder count, 2 pi / N (N counts per wheel revolution): "
                "reported angle floor(theta / step) step",
            )
        )
    params += [
        Param(
            "r_R",
            float(sensors.wheel_radius or DEFAULT_WHEEL_RADIUS),
            "m",
            "right wheel radius the board's odometry and velocities use",
        ),
        Param(
            "r_L",
            float(sensors.wheel_radius or DEFAULT_WHEEL_RADIUS),
            "m",
            "left wheel radius the board's odometry and velocities use",
        ),
        Param(
            "d",
            float(sensors.half_track or DEFAULT_HALF_TRACK),
            "m",
            "half-track the board's odometry and yaw rate use (eq (33))",
        ),
    ]
    if uses_gyro:
        params.append(
            Param("gyro_bias", float(sensors.gyro_bias), "rad/s", "constant gyro bias", "real")
        )
    if noisy:
        params.append(
            Param(
                "gyro_noise",
                float(sensors.gyro_noise),
                "rad/s/sqrt(Hz)",
                "gyro white-noise density; per sample sigma = gyro_noise / sqrt(Ts)",
                "nonnegative",
            )
        )
    return ParamSet("sensors", params)


def _declare_sensors(structure: tuple, pset: ParamSet) -> Declaration:
    """The equations of the board's sensor equations (module doc)
    for one structure (:func:`sensor_structure`), as a discrete declaration."""
    pose, yaw_rate, window, quantised, uses_gyro, noisy, exact = structure
    inputs = (*TRUE_SIGNALS, *((NOISE_INPUT,) if noisy else ()))
    states = tuple(sensor_states(Sensors(velocity_window=window)))
    s = signal_symbols((*inputs, *states))
    P = pset.symbol
    r_R, r_L, d = P("r_R"), P("r_L"), P("d")
    x, y, psi, v, psidot = (s[n] for n in TRUE_SIGNALS[:5])
    started = s["started"]

    def sym(name):
        return sm.Symbol(name, real=True)

    internals = []

    def let(name, expr):
        symbol = sym(name)
        internals.append((symbol, expr))
        return symbol

    # Encoders: a whole number of counts (rad), or the exact angle.
    if quantised:
        step = P("encoder_step")
        a_r = let("a_R", EncoderAngle(s["theta_R"], step))
        a_l = let("a_L", EncoderAngle(s["theta_L"], step))
    else:
        a_r, a_l = s["theta_R"], s["theta_L"]
    # Gyro: psidot + bias + sigma w[k], sigma = density / sqrt(Ts).
    g = sm.S.Zero
    if uses_gyro:
        g = psidot + P("gyro_bias")
        if noisy:
            g = g + P("gyro_noise") / sm.sqrt(TS) * s[NOISE_INPUT]
        g = let("gyro", g)
    # Differences over the last sample (odometry) ...
    d_r, d_l = a_r - s["theta_R_prev"], a_l - s["theta_L_prev"]
    ds = let("ds", (r_R * d_r + r_L * d_l) / 2)
    dpsi_enc = let("dpsi_enc", (r_R * d_r - r_L * d_l) / (2 * d))
    # ... and over the last j = min(seen, M) samples (the velocities).
    if window == 1:
        v_diff, w_diff = ds / TS, dpsi_enc / TS
    else:
        v_pieces, w_pieces = [], []
        for j in range(1, window + 1):
            w_r = a_r - s[f"theta_R_{j}"]
            w_l = a_l - s[f"theta_L_{j}"]
            cond = sm.true if j == window else s["seen"] <= j
            v_pieces.append(((r_R * w_r + r_L * w_l) / (2 * j * TS), cond))
            w_pieces.append(((r_R * w_r - r_L * w_l) / (2 * d * j * TS), cond))
        v_diff, w_diff = sm.Piecewise(*v_pieces), sm.Piecewise(*w_pieces)
    if pose == "odometry_gyro":  # heading: the trapezoid of the gyro
        dpsi = TS * (s["gyro_prev"] + g) / 2
    else:
        dpsi = dpsi_enc
    heading = s["psi_odo"] + dpsi / 2
    on = sm.Ne(started, 0)  # the first sample (started = 0): the truth

    def after_first(later, first):
        return sm.Piecewise((later, on), (first, True))

    x_n = let("x_next", after_first(s["x_odo"] + ds * sm.cos(heading), x))
    y_n = let("y_next", after_first(s["y_odo"] + ds * sm.sin(heading), y))
    psi_n = let("psi_next", after_first(s["psi_odo"] + dpsi, psi))
    if exact:  # exact samples, no differencing
        v_enc, psidot_enc = v, psidot
    else:
        v_enc = let("v_enc", after_first(v_diff, v))
        psidot_enc = let("psidot_enc", after_first(w_diff, psidot))
    meas_pose = (x, y, psi) if pose == "truth" else (x_n, y_n, psi_n)
    outputs = (*meas_pose, v_enc, g if yaw_rate == "gyro" else psidot_enc)

    nxt = [sm.S.One, a_r, a_l, x_n, y_n, psi_n, g]
    initial = [sm.S.Zero, s["theta_R"], s["theta_L"], x, y, psi, sm.S.Zero]
    if window > 1:
        nxt.append(sm.Min(s["seen"] + 1, window))
        nxt += [a_r, *(s[f"theta_R_{j}"] for j in range(1, window))]
        nxt += [a_l, *(s[f"theta_L_{j}"] for j in range(1, window))]
        initial += [sm.S.Zero, *([s["theta_R"]] * window), *([s["theta_L"]] * window)]
    units = {n: _SIGNAL_UNITS[n] for n in inputs}
    units.update({f"meas_{n}": _SIGNAL_UNITS[n] for n in MEASURED_SIGNALS})
    for name in states:
        units[name] = _STATE_UNITS.get(name, "rad")
    return Declaration(
        "sensors",
        inputs=inputs,
        states=states,
        outputs=tuple(f"meas_{n}" for n in MEASURED_SIGNALS),
        output_exprs=outputs,
        rate_exprs=tuple(nxt),
        symbols=s,
        params=pset,
        internals=tuple(internals),
        discrete=True,
        initial_exprs=tuple(initial),
        units=units,
        equations="encoders, gyro, odometry",
    )


def sensors_spec(sensors: Sensors | None = None) -> BlockSpec:
    """The sensors as a discrete declaration (``discrete=True``): the
    equations of the board's sensor equations (module doc).

    Parameters
    ----------
    sensors : Sensors or None
        ``None``: ideal.

    Returns
    -------
    BlockSpec
        Name ``"sensors"``; key ``("sensors", sensor_structure(sensors))``
        (the code is the same for every ``Sensors`` of one structure); no
        options. Its declaration has

        - inputs :data:`TRUE_SIGNALS` (the true ``x, y, psi, v, psidot``
          and the wheel angles ``theta_R, theta_L``), then ``noise_gyro``
          when the gyro is used with noise: the standard normal number of
          sample ``k``, :func:`gyro_noise` ``(sensors, k)``;
        - outputs ``meas_x, meas_y, meas_psi, meas_v, meas_psidot``;
        - states :func:`sensor_states` (the next values ``x[k+1]``), their
          initial values those of :func:`sensor_initial_state` from the
          inputs at the first sample (``started = 0``);
        - parameters (prefix ``sensors``, defaults from ``sensors``):
          ``sensors_encoder_step`` (rad, ``2 pi / N``, with finite counts),
          ``sensors_r_R``, ``sensors_r_L``, ``sensors_d`` (m, the board's
          wheels: set them with :func:`sensor_params`),
          ``sensors_gyro_bias`` (rad/s, when the gyro is used),
          ``sensors_gyro_noise`` (rad/s/sqrt(Hz), when it is used with
          noise), and the sample time ``sample_time``.

        Ideal sensors (``Sensors()``) give a full declaration whose outputs
        are the inputs (bit for bit); a loop may omit the block for them,
        as the sampled loop does.

    Examples
    --------
    >>> spec = sensors_spec(Sensors(encoder_counts=1024, pose="odometry"))
    >>> spec.key
    ('sensors', ('odometry', 'encoder', 1, True, False, False, False))
    >>> spec.params.keys()
    ('sensors_encoder_step', 'sensors_r_R', 'sensors_r_L', 'sensors_d')
    """
    sensors = Sensors() if sensors is None else sensors
    if not isinstance(sensors, Sensors):
        raise TypeError(f"sensors must be a Sensors or None, got {type(sensors).__name__}")
    return _sensors_spec(sensors)


@cached_factory
def _sensors_spec(sensors: Sensors) -> BlockSpec:
    structure = sensor_structure(sensors)
    pset = _sensor_paramset(sensors, structure)
    return BlockSpec(
        "sensors",
        pset,
        lambda: _declare_sensors(structure, pset),
        key=("sensors", structure),
        doc=f"sensors: {sensors.describe()}",
    )


def sensor_params(sensors: Sensors | None, wheel_radius=DEFAULT_WHEEL_RADIUS, half_track=None):
    """The values of :func:`sensors_spec` ``(sensors)``'s parameters by full
    key, as :func:`sensor_config` chooses them: ``wheel_radius`` one radius
    or the right and left wheels' ``(r_R, r_L)`` and ``half_track`` the
    board's ``d`` (m; the controller's model), unless ``sensors`` sets
    them."""
    sensors = Sensors() if sensors is None else sensors
    r = DEFAULT_WHEEL_RADIUS if wheel_radius is None else wheel_radius
    d = DEFAULT_HALF_TRACK if half_track is None else half_track
    r_R, r_L, d = _board_wheels(sensors, r, d)
    spec = sensors_spec(sensors)
    n = sensors.encoder_counts
    step = 0.0 if n is None else 2.0 * math.pi / n
    values = {"encoder_step": step, "r_R": r_R, "r_L": r_L, "d": d}
    values["gyro_bias"], values["gyro_noise"] = float(sensors.gyro_bias), float(sensors.gyro_noise)
    keys = spec.params.keys()
    return {spec.params.key(n): v for n, v in values.items() if spec.params.key(n) in keys}
