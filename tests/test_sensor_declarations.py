"""The sensors as a discrete declaration (:func:`sensors_spec`) against the
hand-written sensor kernel's equations.

The oracle (:func:`_oracle_step`, :func:`_oracle_config`,
:func:`_oracle_initial`) is an independent copy of
``wmr_control/blocks/sensor_kernel.py: sensor_step`` and of
``sensors.sensor_config`` / ``sensor_initial_state`` as they were when the
declaration was written. It is kept here on purpose: the kernel is to be
deleted once the sensors run as declarations, and the declaration must still
be checked against the equations it replaced (while the kernel exists,
:func:`test_the_oracle_is_the_kernel` checks the copy is faithful).

The declaration is evaluated through the project's own generated Python:

- outputs through :func:`wmr_control.engine.discrete.discrete_program` and
  :func:`~wmr_control.engine.discrete.python_step`;
- next states through the same assembly and printer
  (:func:`wmr_control.engine.assemble.assemble`,
  :func:`symbolic.program.program_source` via the cache's
  ``python_function``) with the declaration's ``rate_exprs`` as results:
  ``discrete_program`` does not yet honour ``discrete=True`` (it writes
  ``x + Ts * rate``, forward Euler), see
  :func:`test_discrete_program_honours_discrete_declarations`;
- and, independently of the assembly, by ``sympy.lambdify`` of the
  declaration's expressions.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sm

from symbolic.program import Program, program_source
from wmr_control.blocks.sensors import (
    NOISE_INPUT,
    Sensors,
    gyro_noise,
    sensor_initial_state,
    sensor_params,
    sensor_states,
    sensor_structure,
    sensors_spec,
)
from wmr_control.engine.assemble import assemble
from wmr_control.engine.cache import cache_dir, python_function
from wmr_control.engine.declaration import SAMPLE_TIME_KEY, TIME, TS
from wmr_control.engine.discrete import discrete_program, python_step
from wmr_control.engine.generated import slot_values

TOL = 1e-12
N_CASES = 300

# ---------------------------------------------------------------------------
# The oracle: an independent copy of sensor_kernel.sensor_step (see the
# module docstring); do not "simplify" it into the declaration.
# ---------------------------------------------------------------------------

_POSES = ("truth", "odometry", "odometry_gyro")
_YAW = ("encoder", "gyro")


def _oracle_config(sensors, ts, r, d):
    """sensors.sensor_config as it was: the 12 numbers of the kernel."""
    r_R, r_L = (r, r) if isinstance(r, (int, float)) else (float(r[0]), float(r[1]))
    if sensors.wheel_radius:
        r_R = r_L = sensors.wheel_radius
    n = sensors.encoder_counts
    uses_gyro = sensors.pose == "odometry_gyro" or sensors.yaw_rate == "gyro"
    return [
        0.0 if n is None else 2.0 * math.pi / n,
        float(r_R),
        float(r_L),
        float(sensors.half_track or d),
        float(ts),
        float(_POSES.index(sensors.pose)),
        float(_YAW.index(sensors.yaw_rate)),
        1.0 if uses_gyro else 0.0,
        float(sensors.gyro_bias),
        float(sensors.gyro_noise) / math.sqrt(ts),
        float(sensors.velocity_window),
        1.0 if (n is None and sensors.pose == "truth") else 0.0,
    ]


def _oracle_initial(plant, wheels, window):
    x, y, psi = (float(v) for v in plant[:3])
    base = [0.0, float(wheels[0]), float(wheels[1]), x, y, psi, 0.0]
    if window > 1:
        base += [0.0] + [float(wheels[0])] * window + [float(wheels[1])] * window
    return np.array(base)


def _oracle_angle(theta, step):
    if step <= 0.0:
        return theta
    return math.floor(theta / step) * step


def _oracle_step(state, true, cfg, noise, meas, nxt):
    step = cfg[0]
    r_R = cfg[1]
    r_L = cfg[2]
    d = cfg[3]
    ts = cfg[4]
    pose = int(cfg[5])
    yaw_gyro = int(cfg[6])
    uses_gyro = int(cfg[7])
    window = int(cfg[10])
    exact = int(cfg[11])
    x = true[0]
    y = true[1]
    psi = true[2]
    v = true[3]
    psidot = true[4]
    a_r = _oracle_angle(true[5], step)
    a_l = _oracle_angle(true[6], step)
    g = 0.0
    if uses_gyro:
        g = psidot + cfg[8] + cfg[9] * noise
    seen = 0
    if window > 1:
        seen = int(state[7])
    if state[0] != 0.0:
        d_r = a_r - state[1]
        d_l = a_l - state[2]
        ds = (r_R * d_r + r_L * d_l) / 2.0
        dpsi_enc = (r_R * d_r - r_L * d_l) / (2.0 * d)
        v_enc = ds / ts
        psidot_enc = dpsi_enc / ts
        if window > 1:
            j = min(seen, window)
            w_r = a_r - state[8 + j - 1]
            w_l = a_l - state[8 + window + j - 1]
            v_enc = (r_R * w_r + r_L * w_l) / 2.0 / (j * ts)
            psidot_enc = (r_R * w_r - r_L * w_l) / (2.0 * d) / (j * ts)
        dpsi = dpsi_enc
        if pose == 2:
            dpsi = ts * (state[6] + g) / 2.0
        heading = state[5] + dpsi / 2.0
        x_n = state[3] + ds * math.cos(heading)
        y_n = state[4] + ds * math.sin(heading)
        psi_n = state[5] + dpsi
    else:
        v_enc = v
        psidot_enc = psidot
        x_n = x
        y_n = y
        psi_n = psi
    if exact:
        v_enc = v
        psidot_enc = psidot
    if pose == 0:
        meas[0] = x
        meas[1] = y
        meas[2] = psi
    else:
        meas[0] = x_n
        meas[1] = y_n
        meas[2] = psi_n
    meas[3] = v_enc
    meas[4] = g if yaw_gyro else psidot_enc
    nxt[0] = 1.0
    nxt[1] = a_r
    nxt[2] = a_l
    nxt[3] = x_n
    nxt[4] = y_n
    nxt[5] = psi_n
    nxt[6] = g
    if window > 1:
        nxt[7] = float(min(seen + 1, window))
        for i in range(window - 1, 0, -1):
            nxt[8 + i] = state[8 + i - 1]
            nxt[8 + window + i] = state[8 + window + i - 1]
        nxt[8] = a_r
        nxt[8 + window] = a_l


def _oracle(state, true, cfg, noise):
    meas, nxt = np.empty(5), np.empty(len(state))
    _oracle_step(np.asarray(state, float), np.asarray(true, float), cfg, noise, meas, nxt)
    return meas, nxt


# ---------------------------------------------------------------------------
# Configurations: (id, Sensors, wheel radius or (r_R, r_L), half-track, Ts)
# ---------------------------------------------------------------------------

R, D = 0.08, 0.145
CONFIGS = [
    ("ideal", Sensors(), R, D, 0.005),
    ("1024-counts", Sensors(encoder_counts=1024), R, D, 0.005),
    ("4096-odometry", Sensors(encoder_counts=4096, pose="odometry"), R, D, 0.01),
    (
        "odometry-gyro-noise-bias",
        Sensors(encoder_counts=2048, pose="odometry_gyro", gyro_noise=0.02, gyro_bias=0.05, seed=3),
        R,
        D,
        0.005,
    ),
    (
        "yaw-gyro",
        Sensors(encoder_counts=1024, yaw_rate="gyro", gyro_noise=0.01, gyro_bias=-0.03, seed=7),
        R,
        D,
        0.002,
    ),
    ("yaw-gyro-exact-bias", Sensors(yaw_rate="gyro", gyro_bias=0.1), R, D, 0.005),
    ("window-1", Sensors(encoder_counts=512, velocity_window=1), R, D, 0.005),
    ("window-4", Sensors(encoder_counts=1024, velocity_window=4), R, D, 0.002),
    (
        "window-4-odometry-gyro",
        Sensors(
            encoder_counts=1024,
            pose="odometry_gyro",
            yaw_rate="gyro",
            gyro_noise=0.005,
            gyro_bias=0.01,
            velocity_window=4,
            seed=11,
        ),
        R,
        D,
        0.005,
    ),
    ("exact-odometry", Sensors(pose="odometry"), R, D, 0.005),
    ("exact-odometry-window-2", Sensors(pose="odometry", velocity_window=2), R, D, 0.005),
    ("unequal-wheels", Sensors(encoder_counts=1024, pose="odometry"), (0.08, 0.0812), 0.15, 0.005),
    (
        "board-wheels-in-sensors",
        Sensors(encoder_counts=512, pose="odometry", wheel_radius=0.075, half_track=0.16),
        (0.08, 0.0812),
        0.15,
        0.005,
    ),
]
IDS = [c[0] for c in CONFIGS]


class Evaluated:
    """One configuration's declaration, its generated functions and values."""

    def __init__(self, sensors, r, d, ts):
        self.sensors, self.ts = sensors, ts
        self.spec = sensors_spec(sensors)
        self.decl = self.spec.default
        self.window = sensors.velocity_window
        self.cfg = _oracle_config(sensors, ts, r, d)
        self.values = {**sensor_params(sensors, r, d), SAMPLE_TIME_KEY: ts}
        self.noisy = NOISE_INPUT in self.decl.inputs
        # (1) the project's discrete program (outputs; next states Euler today)
        self.dp = discrete_program([("sensors", self.spec, None)], external=self.decl.inputs)
        self.dp_fn = python_step(self.dp)
        self.dp_p = self.dp.vector(self.dp.defaults(self.values))
        # (2) the same assembly and printer with the next states as results
        asm = assemble([("sensors", self.decl)], external=self.decl.inputs)
        params, slots = list(asm.parameters), list(asm.slots)
        if TS not in params:
            params.append(TS)
            slots.append((SAMPLE_TIME_KEY, None))
        self.program = Program(
            "sensors_next",
            TIME,
            tuple(asm.states) + tuple(asm.inputs),
            tuple(params),
            asm.stages,
            tuple(asm.outputs) + tuple(asm.rates),
        )
        self.fn = python_function(self.program, cache_dir())
        full = self.spec.params.defaults(
            {k: v for k, v in self.values.items() if k != "sample_time"}
        )
        self.p = slot_values(slots, {**full, SAMPLE_TIME_KEY: ts})
        # (3) sympy.lambdify of the declaration's own expressions
        self.lam = _lambdified(self.decl)
        self.lam_values = dict(full)
        self.lam_values[SAMPLE_TIME_KEY] = ts

    def true_inputs(self, true, noise):
        return [*true, noise] if self.noisy else list(true)

    def generated(self, state, true, noise):
        out = [0.0] * (5 + len(state))
        status = self.fn(0.0, [*state, *self.true_inputs(true, noise)], self.p, out)
        assert status == 0
        return np.array(out[:5]), np.array(out[5:])

    def discrete(self, state, true, noise):
        out = [0.0] * (5 + len(state))
        status = self.dp_fn(0.0, [*state, *self.true_inputs(true, noise)], self.dp_p, out)
        assert status == 0
        return np.array(out[:5]), np.array(out[5:])

    def lambdified(self, state, true, noise):
        return self.lam(state, self.true_inputs(true, noise), self.lam_values)

    def initial(self, true):
        return self.lam.initial(self.true_inputs(true, 0.0), self.lam_values)


def _lambdified(decl):
    """``f(state, inputs, values) -> (outputs, next state)`` by lambdify."""
    args = [decl.symbols[n] for n in (*decl.states, *decl.inputs)]
    pars = decl.params.all_symbols() + [TS]
    keys = [slot[0] for slot in decl.params.slots()] + [SAMPLE_TIME_KEY]
    internals = []
    known = list(args) + list(pars)
    for sym, expr in decl.internals:
        internals.append(sm.lambdify(known, expr, modules="math"))
        known.append(sym)
    outs = sm.lambdify(known, list(decl.output_exprs), modules="math")
    nxt = sm.lambdify(known, list(decl.rate_exprs), modules="math")
    start_args = [decl.symbols[n] for n in decl.inputs] + pars
    init = sm.lambdify(start_args, list(decl.initial_exprs), modules="math")

    def f(state, inputs, values):
        vals = [*map(float, state), *map(float, inputs), *(float(values[k]) for k in keys)]
        for fn in internals:
            vals.append(fn(*vals))
        return np.array(outs(*vals), dtype=float), np.array(nxt(*vals), dtype=float)

    f.initial = lambda inputs, values: np.array(
        init(*map(float, inputs), *(float(values[k]) for k in keys)), dtype=float
    )
    return f


_EVALUATED: dict = {}


def _evaluated(config_id) -> Evaluated:
    if config_id not in _EVALUATED:
        _, sensors, r, d, ts = CONFIGS[IDS.index(config_id)]
        _EVALUATED[config_id] = Evaluated(sensors, r, d, ts)
    return _EVALUATED[config_id]


def _quantise(theta, ev):
    return _oracle_angle(theta, ev.cfg[0])


def _random_cases(ev, rng, n=N_CASES):
    """(state, true, noise) triples: a quarter first samples from the
    declared start, a quarter first samples from any state (started = 0),
    the rest later samples (started = 1, seen in 1..M)."""
    window = ev.window
    cases = []
    for i in range(n):
        true = [
            rng.uniform(-5, 5),
            rng.uniform(-5, 5),
            rng.uniform(-4, 4),
            rng.uniform(-1.5, 1.5),
            rng.uniform(-3, 3),
            rng.uniform(-40, 40),
            rng.uniform(-40, 40),
        ]
        if ev.cfg[0] > 0.0 and i % 3 == 0:  # wheels exactly on a count (fl(k step))
            true[5] = int(rng.integers(-6000, 6000)) * ev.cfg[0]
            true[6] = int(rng.integers(-6000, 6000)) * ev.cfg[0]
        noise = float(rng.standard_normal())
        if i % 4 == 0:
            state = _oracle_initial(true[:3], true[5:7], window)
        else:
            started = 0.0 if i % 4 == 1 else 1.0
            step = [rng.uniform(-0.05, 0.4) for _ in range(2)]
            state = [
                started,
                _quantise(true[5] - step[0], ev),
                _quantise(true[6] - step[1], ev),
                rng.uniform(-5, 5),
                rng.uniform(-5, 5),
                rng.uniform(-4, 4),
                rng.uniform(-3, 3),
            ]
            if window > 1:
                seen = int(rng.integers(0 if started == 0.0 else 1, window + 1))
                state.append(float(seen))
                for w in (0, 1):
                    state += [
                        _quantise(true[5 + w] - j * step[w], ev) for j in range(1, window + 1)
                    ]
            state = np.array(state)
        cases.append((np.asarray(state, float), true, noise))
    return cases


def _moving_robot(ts, n):
    """The true x, y, psi, v, psidot, theta_R, theta_L of a robot that
    speeds up and turns both ways (explicit Euler of the unicycle: any
    smooth motion will do)."""
    x = y = 0.3
    psi = 0.4
    th_r, th_l = 1.3, -0.7
    out = []
    for k in range(n):
        t = k * ts
        v = 0.8 + 0.4 * math.sin(1.3 * t)
        w = 1.5 * math.cos(0.9 * t)
        out.append([x, y, psi, v, w, th_r, th_l])
        x += ts * v * math.cos(psi)
        y += ts * v * math.sin(psi)
        psi += ts * w
        th_r += ts * (v + D * w) / R
        th_l += ts * (v - D * w) / R
    return out


# ---------------------------------------------------------------------------
# Tests
# ---------------------------------------------------------------------------


def test_the_oracle_is_the_kernel():
    """While the kernel exists, the copy above is its equations, bit for bit."""
    kernel = pytest.importorskip("wmr_control.blocks.sensor_kernel")
    from wmr_control.blocks import sensors as mod

    rng = np.random.default_rng(0)
    for config_id, sensors, r, d, ts in CONFIGS:
        ev = _evaluated(config_id)
        if hasattr(mod, "sensor_config"):
            assert mod.sensor_config(sensors, ts, r, d) == ev.cfg
        for state, true, noise in _random_cases(ev, rng, 60):
            meas, nxt = np.empty(5), np.empty(state.size)
            kernel.sensor_step(state, np.array(true), np.array(ev.cfg), noise, meas, nxt)
            m2, n2 = _oracle(state, true, ev.cfg, noise)
            np.testing.assert_array_equal(meas, m2)
            np.testing.assert_array_equal(nxt, n2)


@pytest.mark.parametrize("config_id", IDS)
def test_declaration_equals_the_sensor_equations(config_id):
    ev = _evaluated(config_id)
    rng = np.random.default_rng(IDS.index(config_id) + 100)
    worst = {"outputs": 0.0, "next": 0.0, "dp_outputs": 0.0, "lambdify": 0.0}
    for state, true, noise in _random_cases(ev, rng):
        want_m, want_n = _oracle(state, true, ev.cfg, noise)
        got_m, got_n = ev.generated(state, true, noise)
        dp_m, _ = ev.discrete(state, true, noise)
        lam_m, lam_n = ev.lambdified(state, true, noise)
        worst["outputs"] = max(worst["outputs"], np.abs(got_m - want_m).max())
        worst["next"] = max(worst["next"], np.abs(got_n - want_n).max())
        worst["dp_outputs"] = max(worst["dp_outputs"], np.abs(dp_m - want_m).max())
        worst["lambdify"] = max(
            worst["lambdify"], np.abs(lam_m - want_m).max(), np.abs(lam_n - want_n).max()
        )
    print(config_id, {k: float(v) for k, v in worst.items()})
    assert max(worst.values()) <= TOL, worst
    if sensor_structure(ev.sensors)[-1] and ev.sensors.yaw_rate == "encoder":
        assert worst["outputs"] == 0.0  # exact sensors: the measurements are the truth


@pytest.mark.parametrize("config_id", IDS)
def test_initial_values_are_sensor_initial_state(config_id):
    ev = _evaluated(config_id)
    rng = np.random.default_rng(IDS.index(config_id) + 200)
    for _ in range(50):
        true = list(rng.uniform(-30, 30, 7))
        want = sensor_initial_state(true[:3], true[5:7], ev.sensors)
        np.testing.assert_array_equal(ev.initial(true), want)
        np.testing.assert_array_equal(want, _oracle_initial(true[:3], true[5:7], ev.window))


@pytest.mark.parametrize("config_id", IDS)
def test_a_run_of_200_samples_equals_iterating_the_sensor_equations(config_id):
    ev = _evaluated(config_id)
    truth = _moving_robot(ev.ts, 200)
    state = ev.initial(truth[0])
    want_state = _oracle_initial(truth[0][:3], truth[0][5:7], ev.window)
    worst = 0.0
    for k, true in enumerate(truth):
        noise = gyro_noise(ev.sensors, k)
        got_m, state = ev.generated(state, true, noise)
        want_m, want_state = _oracle(want_state, true, ev.cfg, noise)
        worst = max(worst, np.abs(got_m - want_m).max(), np.abs(state - want_state).max())
    print(config_id, "200 samples", worst)
    assert worst <= TOL
    assert state[0] == 1.0


def test_discrete_program_honours_discrete_declarations():
    ev = _evaluated("window-4-odometry-gyro")
    rng = np.random.default_rng(5)
    for state, true, noise in _random_cases(ev, rng, 40):
        _, got = ev.discrete(state, true, noise)
        _, want = _oracle(state, true, ev.cfg, noise)
        np.testing.assert_allclose(got, want, rtol=0, atol=TOL)


@pytest.mark.parametrize("config_id", ["odometry-gyro-noise-bias", "window-4", "exact-odometry"])
def test_numba_compiles_the_generated_source(config_id):
    numba = pytest.importorskip("numba")
    ev = _evaluated(config_id)
    namespace: dict = {}
    exec(program_source(ev.program), namespace)  # generated from SymPy here, not user text
    fn = numba.njit(namespace[ev.program.name])
    rng = np.random.default_rng(9)
    p = np.array(ev.p)
    worst = 0.0
    for state, true, noise in _random_cases(ev, rng, 100):
        out = np.zeros(5 + state.size)
        assert fn(0.0, np.array([*state, *ev.true_inputs(true, noise)]), p, out) == 0
        want_m, want_n = _oracle(state, true, ev.cfg, noise)
        worst = max(worst, np.abs(out[:5] - want_m).max(), np.abs(out[5:] - want_n).max())
    assert worst <= TOL


def test_floor_is_printed_for_python_and_c():
    from wmr_control.engine.ccode import _Printer as CPrinter

    ev = _evaluated("1024-counts")
    source = program_source(ev.program)
    assert "math.floor(" in source
    decl = ev.decl
    c_names = {s: s.name for e in (*decl.output_exprs, *decl.rate_exprs) for s in e.free_symbols}
    c_names.update({sym: sym.name for sym, _ in decl.internals})
    for _, expr in decl.internals:
        c_names.update({s: s.name for s in expr.free_symbols})
    printer = CPrinter(c_names)
    text = " ".join(printer.doprint(e) for _, e in decl.internals)
    assert "floor(" in text and "math." not in text
    printer.doprint(decl.output_exprs[3])  # the Piecewise of the first sample prints


def test_spec_api():
    s = Sensors(
        encoder_counts=2048,
        pose="odometry_gyro",
        gyro_noise=0.02,
        gyro_bias=0.05,
        velocity_window=3,
    )
    spec = sensors_spec(s)
    decl = spec.default
    assert decl.discrete and spec.name == "sensors" and spec.options == ()
    assert decl.inputs == ("x", "y", "psi", "v", "psidot", "theta_R", "theta_L", "noise_gyro")
    assert decl.outputs == ("meas_x", "meas_y", "meas_psi", "meas_v", "meas_psidot")
    assert list(decl.states) == sensor_states(s)
    assert spec.key == ("sensors", ("odometry_gyro", "encoder", 3, True, True, True, False))
    assert spec.params.keys() == (
        "sensors_encoder_step",
        "sensors_r_R",
        "sensors_r_L",
        "sensors_d",
        "sensors_gyro_bias",
        "sensors_gyro_noise",
    )
    defaults = spec.params.defaults()
    assert defaults["sensors_encoder_step"] == 2 * math.pi / 2048
    assert defaults["sensors_r_R"] == defaults["sensors_r_L"] == R
    assert defaults["sensors_d"] == D
    assert (defaults["sensors_gyro_bias"], defaults["sensors_gyro_noise"]) == (0.05, 0.02)
    units = {p.name: p.unit for p in spec.params.params}
    assert units["encoder_step"] == "rad" and units["gyro_noise"] == "rad/s/sqrt(Hz)"
    # The numbers are parameters: the same structure is the same code.
    other = sensors_spec(
        Sensors(encoder_counts=512, pose="odometry_gyro", gyro_noise=0.5, velocity_window=3)
    )
    assert other.key == spec.key and other is not spec
    assert sensors_spec(s) is spec and sensors_spec(None) is sensors_spec(Sensors())
    # Without noise there is no noise input (nor its parameter); without a gyro no bias.
    quiet = sensors_spec(Sensors(yaw_rate="gyro", gyro_bias=0.1)).default
    assert NOISE_INPUT not in quiet.inputs and "sensors_gyro_noise" not in quiet.params.keys()
    plain = sensors_spec(Sensors(encoder_counts=1024)).default
    assert "sensors_gyro_bias" not in plain.params.keys()
    # Ranges refuse nonsense.
    with pytest.raises(ValueError, match="sensors_r_R"):
        spec.params.defaults({"sensors_r_R": 0.0})
    with pytest.raises(ValueError, match="sensors_gyro_noise"):
        spec.params.defaults({"sensors_gyro_noise": -1.0})
    with pytest.raises(TypeError):
        sensors_spec("ideal")


def test_sensor_params_follow_sensor_config():
    s = Sensors(encoder_counts=1024, pose="odometry")
    assert sensor_params(s, (0.08, 0.0812), 0.15) == {
        "sensors_encoder_step": 2 * math.pi / 1024,
        "sensors_r_R": 0.08,
        "sensors_r_L": 0.0812,
        "sensors_d": 0.15,
    }
    own = Sensors(pose="odometry", wheel_radius=0.07, half_track=0.2)
    assert sensor_params(own, (0.08, 0.0812), 0.15) == {
        "sensors_r_R": 0.07,
        "sensors_r_L": 0.07,
        "sensors_d": 0.2,
    }


@pytest.mark.parametrize("config_id", ["window-4-odometry-gyro", "1024-counts", "unequal-wheels"])
def test_the_c_library_gives_the_same_measurements(config_id, tmp_path):
    """The C printer (:mod:`wmr_control.engine.ccode`) of the same program:
    its outputs and next states equal the oracle's and the Python program's."""
    from wmr_control.engine import ccode

    if ccode.c_compiler() is None:
        pytest.skip("no C compiler")
    ev = _evaluated(config_id)
    inputs = list(ev.decl.inputs)
    # c_library needs a non-empty reference struct: the last input goes there.
    header, source = ccode.c_library(
        ev.dp,
        prefix="wmr_sensors",
        measurements=inputs[:-1],
        reference=inputs[-1:],
        torques=("meas_v", "meas_psidot"),
    )
    assert "floor(" in source
    (tmp_path / "wmr_sensors.h").write_text(header)
    (tmp_path / "wmr_sensors.c").write_text(source)
    lib = ccode.compile_library(tmp_path / "wmr_sensors.c", tmp_path / "libwmr_sensors.so")
    ctrl = ccode.CController(lib, ev.dp, "wmr_sensors", inputs[:-1], inputs[-1:])
    params = ctrl.params(ev.dp.defaults(ev.values))
    rng = np.random.default_rng(21)
    worst_out = worst_next = 0.0
    for state, true, noise in _random_cases(ev, rng, 200):
        status, out, nxt = ctrl.evaluate(params, state, ev.true_inputs(true, noise))
        assert status == 0
        want_m, want_n = _oracle(state, true, ev.cfg, noise)
        _, py_next = ev.discrete(state, true, noise)
        worst_out = max(worst_out, np.abs(out[:5] - want_m).max())
        worst_next = max(worst_next, np.abs(nxt - py_next).max(), np.abs(nxt - want_n).max())
    print(config_id, "C", worst_out, worst_next)
    assert worst_out <= TOL and worst_next <= TOL
