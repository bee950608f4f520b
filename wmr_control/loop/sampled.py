"""The sampled-data loop: a continuous robot and a discrete controller.

::

    t_k = k Ts:   sensors ──► discrete controller ──► (delay) ──► hold ──┐
                   ▲  (encoders, gyro,   kinematic + OASMC/ASMC,           │ tau_R_cmd,
                   │   odometry)         forward Euler, Ts                 │ tau_L_cmd
                   │                                                       ▼
    continuous:  reference ── posture error ── actuator ── robot ── metrics, wheel angles
                 (integrated exactly between samples: the solver restarts at every
                  sample and at the plant's switching times)

The continuous part is made of the declared blocks (reference, posture
error, actuator, plant, Table 3's integrators, and the wheel angles the
encoders read), connected by :func:`wmr_control.engine.assemble.assemble`
with the held torque commands as its inputs. The controller is the discrete
block of :func:`discrete_controller` (python-control's ``ct.nlsys(...,
dt=Ts)``) or, with ``implementation="c"``, the C library of
:func:`export_c` compiled and called through ``ctypes`` (the same step).

:func:`sampled_loop` builds the loop and :meth:`SampledLoop.simulate` (or
:func:`simulate_sampled`) runs it, returning a
:class:`~wmr_control.output.response.SimulationResponse` with the Table 3
``metrics``. The continuous loop's :func:`wmr_control.loop.closed_loop.closed_loop`
hands over to it when given ``sample_time``.
"""

from __future__ import annotations

import hashlib
import math
import numbers
import threading
import time as _time
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import control as ct
import numpy as np
import sympy as sm

from symbolic.program import Program
from symbolic.wmr_model import WMRVariant
from wmr_control.blocks.sensors import Sensors, sensor_initial_state, sensor_system
from wmr_control.core.errors import SimulationError
from wmr_control.engine.assemble import assemble
from wmr_control.engine.cache import cache_dir, python_function
from wmr_control.engine.declaration import BlockSpec, Declaration, signal_symbols
from wmr_control.engine.discrete import (
    SAMPLE_TIME_KEY,
    DiscreteProgram,
    difference_spec,
    discrete_program,
    discrete_system,
)
from wmr_control.engine.generated import slot_values
from wmr_control.engine.status import status_error

__all__ = [
    "CONTROLLERS",
    "IMPLEMENTATIONS",
    "MEASUREMENTS",
    "REFERENCE",
    "SDOT_MODES",
    "SampledLoop",
    "c_controller",
    "controller_initial_state",
    "controller_program",
    "discrete_controller",
    "export_c",
    "export_reference_c",
    "reference_c_source",
    "sampled_loop",
    "simulate_sampled",
]

CONTROLLERS = ("oasmc", "asmc")
IMPLEMENTATIONS = ("python", "c")
#: How the OASMC gets s' on a board: the backward difference of the measured
#: velocities (default) or its own first-order filter of s (sdot="filter").
SDOT_MODES = ("difference", "filter")
#: What the controller reads of the robot at each sample.
MEASUREMENTS = ("x", "y", "psi", "v", "psidot")
#: The reference at the sample time.
REFERENCE = ("xr", "yr", "psir", "vr", "vr_dot", "psidot_r", "vr_ddot", "psidot_r_dot")
TORQUES = ("tau_R_cmd", "tau_L_cmd")

#: Meaning and unit of each controller state (C comments, docs/embedded.md).
STATE_DOCS = {
    "kinematic_K1": "m/s: adaptive gain K1 of (59), adapted by (21)",
    "kinematic_K2": "rad/s: adaptive gain K2 of (60), adapted by (21)",
    "oasmc_z_v": "m/s: integral of the nominal rate of v (9); s_v = v - z_v",
    "oasmc_z_psidot": "rad/s: integral of the nominal rate of psidot (9); s_psidot = psidot - z",
    "oasmc_u2_U1": "N m: robust part u2 of U1 = tau_R + tau_L, the state of (20)",
    "oasmc_u2_U2": "N m: robust part u2 of U2 = tau_R - tau_L, the state of (20)",
    "oasmc_mu": "-: adaptive gain mu of the reaching law (18), adapted by (21)",
    "oasmc_w_v": "m/s: filtered s_v (sdot = filter)",
    "oasmc_w_psidot": "rad/s: filtered s_psidot (sdot = filter)",
    "asmc_K_v": "m/s^2: adaptive gain K_v of the ASMC, adapted by (21)",
    "asmc_K_psidot": "rad/s^2: adaptive gain K_psidot of the ASMC, adapted by (21)",
    "diff_v_prev": "m/s: v at the previous sample (v_dot = (v - v_prev)/Ts)",
    "diff_psidot_prev": "rad/s: psidot at the previous sample (psidot_dot by difference)",
}
SIGNAL_DOCS = {
    "x": "m: position of O (axle midpoint), world frame",
    "y": "m: position of O, world frame",
    "psi": "rad: heading (continuous, not wrapped)",
    "v": "m/s: forward speed of O",
    "psidot": "rad/s: yaw rate",
    "xr": "m: reference x_r(t)",
    "yr": "m: reference y_r(t)",
    "psir": "rad: reference heading (continuous branch of atan2), eq (71)",
    "vr": "m/s: reference speed, eq (71)",
    "vr_dot": "m/s^2: its rate",
    "psidot_r": "rad/s: reference yaw rate, eq (71)",
    "vr_ddot": "m/s^3: second rate of vr",
    "psidot_r_dot": "rad/s^2: rate of psidot_r",
}


def _check_choice(name, value, allowed) -> None:
    if value not in allowed:
        raise ValueError(f"{name} = {value!r} is invalid: allowed values are {allowed}")


#: Shortest sample time (s): 1 MHz, far beyond any controller board (the
#: plant is integrated in steps of at most ``max_step`` inside each sample).
MIN_SAMPLE_TIME = 1e-6
#: Most samples of one run: recorded by ``simulate`` (every signal at every
#: sample is kept) and run by the batch engine (only the final state).
MAX_RECORDED_SAMPLES = 1_000_000
MAX_BATCH_SAMPLES = 20_000_000


def _check_sample_time(sample_time) -> float:
    if isinstance(sample_time, bool) or not (
        isinstance(sample_time, numbers.Real)
        and math.isfinite(sample_time)
        and sample_time >= MIN_SAMPLE_TIME
    ):
        raise ValueError(
            f"sample_time = {sample_time!r} is invalid: must be a finite number >= "
            f"{MIN_SAMPLE_TIME:g} s (1 MHz)"
        )
    return float(sample_time)


#: The sensors' seed as a parameter of the loop (a Monte Carlo study can draw
#: it per run: each run its own gyro noise).
SENSORS_SEED_KEY = "sensors_seed"


def _check_seed(value) -> int:
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)
    if not (ok and value >= 0 and float(value) == int(value)):
        raise ValueError(
            f"{SENSORS_SEED_KEY} = {value!r} is invalid: must be a whole number >= 0 (the seed "
            "of the gyro's noise)"
        )
    return int(value)


def check_samples(sample_time: float, t_final: float, limit: int) -> int:
    """The number of whole samples in ``t_final``; ValueError naming both
    when a run would take more than ``limit`` samples."""
    n = int(math.floor(t_final / sample_time + 1e-9))
    if n > limit:
        raise ValueError(
            f"sample_time = {sample_time!r} is invalid with t_final = {t_final!r}: {n} samples, "
            f"more than the {limit} one run may take (a larger sample time or a shorter run)"
        )
    return n


# -- the discrete controller -------------------------------------------------------------


@cache
def controller_program(
    controller: str = "oasmc",
    *,
    variant=WMRVariant(),
    tracking: str = "feedforward",
    sdot: str = "difference",
    switching: str = "sat",
    kin_saturation: str = "smooth",
    kin_derivative: str = "exact",
) -> DiscreteProgram:
    """The discrete controller of the robot: the kinematic law and the
    dynamic one connected, their states advanced by forward Euler.

    Parameters
    ----------
    controller : {"oasmc", "asmc"}
    variant : WMRVariant or Robot
        The robot the dynamic controller believes in.
    tracking : {"feedforward", "sontag"}
        OASMC option.
    sdot : {"difference", "filter"}
        How the OASMC gets ``s'``: ``"difference"`` feeds its measured-rate
        form (``sdot="measured"`` of the block) with the backward
        differences of the measured ``v, psidot`` (a board measures no
        acceleration); ``"filter"`` uses the block's first-order filter of
        ``s`` (time constant ``oasmc_T_f``; Euler needs ``Ts < 2 T_f``).
    switching : {"sat", "sgn"}
        ASMC option.
    kin_saturation, kin_derivative : str
        Options of the kinematic law.

    Returns
    -------
    DiscreteProgram
        Inputs :data:`REFERENCE` then :data:`MEASUREMENTS`.
    """
    from wmr_control.blocks.kinematic import kinematic_spec

    _check_choice("controller", controller, CONTROLLERS)
    _check_choice("sdot", sdot, SDOT_MODES)
    kin = kinematic_spec()
    blocks = [
        (
            "kinematic",
            kin,
            {"kin_saturation": kin_saturation, "kin_derivative": kin_derivative},
        )
    ]
    if controller == "oasmc":
        from wmr_control.blocks.composite import oasmc_spec

        mode = "measured" if sdot == "difference" else "filter"
        blocks.append(("oasmc", oasmc_spec(variant, tracking, mode), None))
        if sdot == "difference":
            blocks.append(("diff", difference_spec(("v", "psidot")), None))
    else:
        from wmr_control.blocks.asmc import asmc_spec

        blocks.append(("asmc", asmc_spec(variant, switching), None))
    return discrete_program(blocks, external=(*REFERENCE, *MEASUREMENTS), name=f"wmr_{controller}")


S0_MODES = ("zero", "paper")


def init_rules(dp: DiscreteProgram, s0: str = "zero") -> dict:
    """How each controller state starts: ``("param", key)``, ``("input",
    measurement)`` or ``("value", x)`` (the C ``init`` and
    :func:`controller_initial_state`): the adaptive gains at their floors
    ``sigma``, the integrals ``z`` at the measured velocities (``s(0) = 0``;
    ``s0="paper"``: at 0, so ``s(0) = x(0)``, eq (9) literally, as the
    continuous loop's ``initial_state(..., s0="paper")``), the previous
    samples at the first one, everything else at 0."""
    _check_choice("s0", s0, S0_MODES)
    rules = {}
    for label in dp.state_labels:
        block, name = label.split("_", 1)
        if label in dp.delays:
            rules[label] = ("input", dp.delays[label])
        elif block == "kinematic" and name in ("K1", "K2"):
            rules[label] = ("param", "kin_sigma")
        elif block == "oasmc" and name == "mu":
            rules[label] = ("param", "oasmc_sigma")
        elif block == "oasmc" and name in ("z_v", "z_psidot") and s0 == "zero":
            rules[label] = ("input", name[2:])
        elif block == "asmc" and name in ("K_v", "K_psidot"):
            rules[label] = ("param", "asmc_sigma")
        else:
            rules[label] = ("value", 0.0)
    return rules


def controller_initial_state(
    dp: DiscreteProgram,
    values: Mapping,
    measurements: Mapping,
    gain0: float | None = None,
    s0: str = "zero",
) -> np.ndarray:
    """The controller's state at the first sample (:func:`init_rules`).

    ``values``: parameters by full key; ``measurements``: the first
    sample's ``x, y, psi, v, psidot``; ``gain0``: every adaptive gain's
    initial value instead of its floor (> 0); ``s0``: ``"zero"`` or
    ``"paper"`` (:func:`init_rules`)."""
    if gain0 is not None and not (
        isinstance(gain0, numbers.Real) and not isinstance(gain0, bool) and math.isfinite(gain0)
        and gain0 > 0
    ):  # fmt: skip
        raise ValueError(f"gain0 = {gain0!r} is invalid: must be a finite number > 0")
    out = []
    for kind, what in init_rules(dp, s0).values():
        if kind == "param":
            out.append(float(gain0) if gain0 is not None else float(values[what]))
        elif kind == "input":
            out.append(float(measurements[what]))
        else:
            out.append(float(what))
    return np.array(out)


def discrete_controller(
    controller: str = "oasmc",
    *,
    sample_time: float,
    params: Mapping | None = None,
    variant=WMRVariant(),
    tracking: str = "feedforward",
    sdot: str = "difference",
    switching: str = "sat",
    name: str | None = None,
) -> ct.NonlinearIOSystem:
    """The robot's discrete controller as ``ct.nlsys(..., dt=sample_time)``.

    Parameters are those of :func:`controller_program`; ``params``
    overrides any of its parameters by full key (``kin_*``, ``oasmc_*``,
    ``asmc_*``, ``nominal_*``; options such as ``kin_saturation`` select the
    program). Inputs :data:`REFERENCE` + :data:`MEASUREMENTS`; outputs every
    output of the two laws (``tau_R_cmd, tau_L_cmd`` among them); states
    ``kinematic_K1 …`` (start them with :func:`controller_initial_state`).

    Examples
    --------
    On the reference with zero error, going straight at the reference speed,
    the laws ask the reference speed and no torque:

    >>> ctrl = discrete_controller("asmc", sample_time=0.01)
    >>> ctrl.dt
    0.01
    >>> ref = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]
    >>> y = ctrl.output(0.0, [0.8, 0.8, 0.8, 0.8], ref + [0.0, 0.0, 0.0, 1.0, 0.0])
    >>> out = dict(zip(ctrl.output_labels, y))
    >>> [round(float(out[k]), 6) + 0.0 for k in ("v_d", "psidot_d", "tau_R_cmd", "tau_L_cmd")]
    [1.0, 0.0, 0.0, 0.0]
    """
    params = dict(params or {})
    kin = {k: params.pop(k) for k in ("kin_saturation", "kin_derivative") if k in params}
    dp = controller_program(
        controller, variant=variant, tracking=tracking, sdot=sdot, switching=switching, **kin
    )
    params.update(kin)
    return discrete_system(dp, _check_sample_time(sample_time), params, name=name or "controller")


# -- the C library ------------------------------------------------------------------------


def c_source(
    controller: str = "oasmc",
    *,
    sample_time: float = 0.005,
    params: Mapping | None = None,
    **options,
) -> tuple[str, str, DiscreteProgram, str]:
    """``(header, source, program, prefix)`` of the C library of a controller."""
    from wmr_control.engine.ccode import c_library

    dp = controller_program(controller, **options)
    ts = _check_sample_time(sample_time)
    values = dp.defaults({**dict(params or {}), SAMPLE_TIME_KEY: ts})
    prefix = f"wmr_{controller}"
    opts = {
        **{k: v for k, v in options.items()},
        **{
            key: value
            for _, spec, choices in dp.blocks
            for key, value in zip(spec.option_keys, choices)
        },
    }
    name = {"oasmc": "OASMC", "asmc": "ASMC"}[controller]
    units = {**SIGNAL_DOCS, **STATE_DOCS}
    notes = [
        f"The kinematic adaptive sliding-mode controller (57)-(60) with (21) and the {name} "
        "of Shafei & Bahrami (2021) as run by wmr-control, one sample per call of "
        f"{prefix}_step. Generated for: "
        + ", ".join(f"{k} = {v}" for k, v in sorted(opts.items()))
        + ".",
        "States advance by forward Euler, x[k+1] = x[k] + Ts x'(x[k], u[k]), Ts = "
        "p->sample_time; the torques are meant to be held until the next sample (zero-order "
        "hold). "
        + (
            "The OASMC's s' uses v_dot = (v - v_prev)/Ts and psidot_dot likewise (backward "
            "differences of the measured velocities)."
            if "diff_v_prev" in dp.state_labels
            else ""
        ),
        "Call order: default_params once (then change any field), init at the first sample "
        "with its measurements, then step at every sample (the first included).",
    ]
    header, source = c_library(
        dp,
        prefix=prefix,
        measurements=MEASUREMENTS,
        reference=REFERENCE,
        torques=TORQUES,
        defaults=values,
        init=init_rules(dp),
        units=units,
        title=f"the {name} trajectory-tracking controller of a differential-drive robot",
        notes=notes,
    )
    return header, source, dp, prefix


def export_c(
    controller: str = "oasmc",
    out: str | Path = ".",
    *,
    sample_time: float = 0.005,
    params: Mapping | None = None,
    **options,
) -> tuple[Path, Path]:
    """Write ``wmr_<controller>.h`` and ``.c`` into ``out`` (atomically).

    ``sample_time`` (s) is the default of ``p->sample_time``; ``params``
    change other defaults (by full key); ``options`` are those of
    :func:`controller_program`. Returns the two paths.
    """
    from wmr_control.engine.ccode import write_c_library

    header, source, _, prefix = c_source(
        controller, sample_time=sample_time, params=params, **options
    )
    return write_c_library(out, prefix, header, source)


def reference_c_source(path="sim1", *, min_speed: float = 1e-6) -> tuple[str, str, str]:
    """``(header, source, prefix)`` of a C function giving the reference
    signals of a symbolic path at time ``t`` (eq (71), the fields of the
    controllers' reference struct, in the same order): ``int
    wmr_reference_<path>(double t, const wmr_reference_<path>_t *prev,
    wmr_reference_<path>_t *out)``; ``psir`` stays on the branch nearest
    ``prev->psir``; returns 1 when ``vr < min_speed`` (heading undefined)."""
    from symbolic.reference import reference_expressions
    from symbolic.reference import t as time
    from wmr_control.blocks.reference import PATHS
    from wmr_control.engine.ccode import c_time_functions

    if isinstance(path, str):
        if path not in PATHS:
            raise ValueError(f"path = {path!r} is invalid: built-in paths are {tuple(PATHS)}")
        xr, yr = PATHS[path]()
        prefix = f"wmr_reference_{path}"
    else:
        xr, yr = path
        prefix = "wmr_reference"
    exprs = reference_expressions(xr, yr)
    outputs = [(n, exprs[n], SIGNAL_DOCS[n]) for n in REFERENCE]
    vr = sm.Symbol("vr", real=True)
    header, source = c_time_functions(
        prefix,
        outputs,
        time,
        title=f"the reference signals of eq (71) for xr = {xr}, yr = {yr}",
        notes=[
            "Copy the fields into the controller's reference struct (same names, same "
            "order): wmr_<controller>_reference r = {o.xr, o.yr, o.psir, o.vr, o.vr_dot, "
            "o.psidot_r, o.vr_ddot, o.psidot_r_dot}."
        ],
        continuous={"psir": "psir"},
        guards=[("vr", vr - float(min_speed), f"vr < {min_speed:g} m/s: heading undefined")],
    )
    return header, source, prefix


def export_reference_c(path="sim1", out: str | Path = ".", **kwargs) -> tuple[Path, Path]:
    """Write the reference library of :func:`reference_c_source` into ``out``."""
    from wmr_control.engine.ccode import write_c_library

    header, source, prefix = reference_c_source(path, **kwargs)
    return write_c_library(out, prefix, header, source)


_C_LOCK = threading.Lock()


def c_controller(controller: str = "oasmc", *, sample_time: float = 0.005, params=None, **options):
    """The C library of a controller compiled (once per content, in the
    cache folder) and loaded: a :class:`wmr_control.engine.ccode.CController`."""
    from wmr_control.engine.ccode import CController, compile_library, write_c_library

    header, source, dp, prefix = c_source(
        controller, sample_time=sample_time, params=params, **options
    )
    digest = hashlib.sha256((header + source).encode()).hexdigest()[:20]
    folder = cache_dir() / "c" / f"{prefix}_{digest}"
    so = folder / f"lib{prefix}.so"
    with _C_LOCK:
        if not so.exists():
            _, c_path = write_c_library(folder, prefix, header, source)
            tmp = folder / f".lib{prefix}.{threading.get_ident()}.so"
            compile_library(c_path, tmp)
            tmp.replace(so)
    return CController(so, dp, prefix, MEASUREMENTS, REFERENCE)


# -- the continuous part -----------------------------------------------------------------


def _wheel_rates(description):
    """The wheel rates ``theta_R', theta_L'`` of the robot's rolling
    constraints (its kinematic differential equations, as the model derived
    them) in the plain ``v, psidot`` and the model's parameter symbols."""
    from symbolic.wmr_model import wmr_model

    model = wmr_model(description)
    kd = model.method.kindiffdict()
    rates = [model.to_plain(kd[q.diff(q.args[0])]) for q in model.coordinates[3:5]]
    plain = model.state_symbols()
    return model, rates, (plain[3], plain[4])


def _declare_wheels(description) -> Declaration:
    from wmr_control.blocks.plant import physical_parameters

    model, rates, (v, w) = _wheel_rates(description)
    pset = physical_parameters(description)
    s = signal_symbols(("v", "psidot", "theta_R", "theta_L"))
    bind = {sym: pset.symbol(name) for name, sym in model.parameters.items()}
    bind.update({v: s["v"], w: s["psidot"]})
    return Declaration(
        "wheels",
        inputs=("v", "psidot"),
        states=("theta_R", "theta_L"),
        outputs=("theta_R", "theta_L"),
        output_exprs=(s["theta_R"], s["theta_L"]),
        rate_exprs=tuple(e.xreplace(bind) for e in rates),
        symbols=s,
        params=pset,
        equations="(33)",
    )


@cache
def wheels_spec(description=WMRVariant()) -> BlockSpec:
    """The wheel angles (rad) the encoders read: the rolling constraints of
    the robot's model, eq (33) for the paper's."""
    from wmr_control.blocks.plant import physical_parameters

    return BlockSpec(
        "wheels",
        physical_parameters(description),
        lambda: _declare_wheels(description),
        key=("wheels", description),
    )


@cache
def _wheel_jacobian(description):
    """``(d theta'/d(v, psidot), the model's parameters by name, rates)`` of
    the rolling constraints, derived once per description."""
    model, rates, (v, w) = _wheel_rates(description)
    return sm.Matrix(rates).jacobian([v, w]), dict(model.parameters), rates


def odometry_geometry(description, values: Mapping, prefix: str = "nominal") -> tuple:
    """``(r_R, r_L, d)`` (m) of the robot the board believes in: its rolling
    constraints ``theta_R' = (v + d psidot)/r_R``, ``theta_L' = (v - d
    psidot)/r_L`` evaluated at ``values`` (by key ``<prefix>_<name>``); the
    encoders' velocities and odometry invert them."""
    jac, parameters, rates = _wheel_jacobian(description)
    num = {sym: float(values[f"{prefix}_{name}"]) for name, sym in parameters.items()
           if f"{prefix}_{name}" in values}  # fmt: skip
    jac = jac.xreplace(num)
    try:
        (a, b), (c, e) = [[float(jac[i, j]) for j in range(2)] for i in range(2)]
    except TypeError:
        raise ValueError(
            f"odometry: the wheel rates of {description!r} depend on more than v, psidot and "
            f"the {prefix}_* parameters"
        ) from None
    if not (a > 0 and c > 0 and b > 0 and e < 0):
        raise ValueError(
            f"odometry: wheel rates {[str(r) for r in rates]} are not of the form "
            "(v +/- d psidot)/r with r, d > 0"
        )
    return 1.0 / a, 1.0 / c, b / a


class _Continuous:
    """The continuous part of the sampled loop: one generated function
    ``rates + outputs`` of ``states + (tau_R_cmd, tau_L_cmd)``."""

    def __init__(self, path, plant_variant, params: Mapping) -> None:
        from wmr_control.blocks.actuator import actuator_spec
        from wmr_control.blocks.metrics import metrics_spec
        from wmr_control.blocks.plant import plant_spec
        from wmr_control.blocks.reference import PATHS, posture_error_spec, reference_spec

        if isinstance(path, str):
            if path not in PATHS:
                raise ValueError(f"path = {path!r} is invalid: built-in paths are {tuple(PATHS)}")
            xr, yr = PATHS[path]()
        else:
            xr, yr = path
        self.specs = [
            ("reference", reference_spec(xr, yr)),
            ("posture_error", posture_error_spec()),
            ("actuator", actuator_spec()),
            ("wmr", plant_spec(plant_variant, False)),
            ("metrics", metrics_spec()),
            ("wheels", wheels_spec(plant_variant)),
        ]
        self.keys = set()
        for _, spec in self.specs:
            self.keys |= set(spec.params.keys())
        self.values = self.defaults(params)
        decls = []
        self.switching_keys = []
        for bname, spec in self.specs:
            decl = spec.declaration(spec.choices(self.values))
            if decl.validate is not None:
                decl.validate(self.values)
            decls.append((bname, decl))
            self.switching_keys += list(decl.switching_times)
        asm = assemble(decls, external=TORQUES)
        self.asm = asm
        self.state_labels = list(asm.state_labels)
        self.output_labels = list(asm.output_labels)
        self.n_states = len(self.state_labels)
        program = Program(
            "continuous",
            sm.Symbol("t", real=True),
            tuple(asm.states) + tuple(asm.inputs),
            tuple(asm.parameters),
            asm.stages,
            tuple(asm.rates) + tuple(asm.outputs),
        )
        self.program = program
        self.fn = python_function(program, cache_dir())
        self.vector = slot_values(asm.slots, self.values)
        self.labels = [*(f"{s}'" for s in self.state_labels), *self.output_labels]
        self.arg_labels = [*self.state_labels, *TORQUES]
        self._module = type(
            "M",
            (),
            {
                "GUARDS": [(g.message, g.signal) for g in program.guards],
                "STAGES": [s.name for s in program.stages],
            },
        )

    def defaults(self, params: Mapping) -> dict:
        out: dict = {}
        for _, spec in self.specs:
            own = {k: v for k, v in params.items() if k in spec.params.keys()}
            values = spec.params.defaults(own)
            out.update({k: v for k, v in values.items() if k not in out or k in own})
        return out

    def switching_times(self, t_final: float) -> list[float]:
        times = {float(self.values[k]) for k in self.switching_keys}
        return sorted(t for t in times if 0.0 < t < t_final)

    def evaluate(self, t: float, x, u) -> list:
        out = [0.0] * len(self.labels)  # per call: one loop may run in many threads
        xs = [*x, *u]
        status = self.fn(t, xs, self.vector, out)
        if status:
            raise status_error(status, t, self._module, self.labels, self.arg_labels, xs)
        return out

    def rates(self, t, x, u) -> np.ndarray:
        return np.array(self.evaluate(t, x.tolist(), u)[: self.n_states])

    def outputs(self, t, x, u) -> list:
        return list(self.evaluate(t, list(x), u)[self.n_states :])


# -- the loop --------------------------------------------------------------------------------


@dataclass(frozen=True)
class RunValues:
    """One run's validated values (:meth:`SampledLoop.run_values`)."""

    sample_time: float
    cont_values: dict
    ctrl_values: dict
    cont_vector: list
    ctrl_vector: list
    switching: list
    sensors_seed: int = 0


class SampledLoop:
    """A sampled-data closed loop (module doc); made by :func:`sampled_loop`.

    Attributes
    ----------
    controller : str
    sample_time : float
    delay : int
    sensors : Sensors
    implementation : {"python", "c"}
    discrete : NonlinearIOSystem
        The discrete controller (``dt = sample_time``); with
        ``implementation="c"`` it is the reference the C step equals.
    sensor_block : NonlinearIOSystem or None
        The sensor models (``None`` for ideal sensors).
    program : DiscreteProgram
    params : dict
        Every parameter of the loop by full key.
    state_labels : list of str
        The continuous states, then ``controller_<state>``.
    """

    def __init__(
        self,
        path,
        *,
        controller,
        sample_time,
        delay,
        sensors,
        params,
        implementation,
        plant_variant,
        controller_variant,
        tracking,
        sdot,
        switching,
        scenario,
    ) -> None:
        self.path, self.scenario = path, scenario
        self.controller = controller
        self.sample_time = sample_time
        self.delay = delay
        self.sensors = Sensors() if sensors is None else sensors
        self.implementation = implementation
        self.compiled = False  # simulate's default (sampled_loop(compiled=...))
        params = dict(params or {})
        if SENSORS_SEED_KEY in params:  # the seed as a parameter: the sensors' own
            from dataclasses import replace

            seed = _check_seed(params.pop(SENSORS_SEED_KEY))
            self.sensors = sensors = replace(self.sensors, seed=seed)
        kin_opts = {k: params[k] for k in ("kin_saturation", "kin_derivative") if k in params}
        self.program = controller_program(
            controller,
            variant=controller_variant,
            tracking=tracking,
            sdot=sdot,
            switching=switching,
            **{k: v for k, v in kin_opts.items()},
        )
        ctrl_keys = set()
        for pset in self.program.param_sets():
            ctrl_keys |= set(pset.keys())
        self.continuous = _Continuous(path, plant_variant, params)
        other = _other_controller_keys(controller, controller_variant)
        self._ctrl_keys, self._other_keys = ctrl_keys, other
        self._check_keys(params)
        if SAMPLE_TIME_KEY in params and params[SAMPLE_TIME_KEY] != sample_time:
            raise ValueError(
                f"params[{SAMPLE_TIME_KEY!r}] = {params[SAMPLE_TIME_KEY]!r} differs from "
                f"sample_time = {sample_time!r}: give the sample time once"
            )
        self._given = dict(params)
        self._build = {
            "controller": controller,
            "delay": delay,
            "sensors": sensors,
            "implementation": implementation,
            "plant_variant": plant_variant,
            "controller_variant": controller_variant,
            "tracking": tracking,
            "sdot": sdot,
            "switching": switching,
        }
        ctrl_params = {k: v for k, v in params.items() if k in ctrl_keys}
        ctrl_params[SAMPLE_TIME_KEY] = sample_time
        self.discrete = discrete_system(self.program, sample_time, ctrl_params, name="controller")
        self.ctrl_values = dict(self.discrete.params)
        self.params = {
            **self.continuous.values,
            **self.ctrl_values,
            SENSORS_SEED_KEY: int(self.sensors.seed),
        }
        self.options = {"tracking": tracking, "sdot": sdot, "switching": switching}
        r_R, r_L, d = self.odometry(self.ctrl_values)
        self.sensor_block = (
            None
            if self.sensors.ideal
            else sensor_system(self.sensors, sample_time, wheel_radius=(r_R, r_L), half_track=d)
        )
        self._c = None
        if implementation == "c":
            self._c = c_controller(
                controller,
                sample_time=sample_time,
                params={k: v for k, v in ctrl_params.items()},
                variant=controller_variant,
                tracking=tracking,
                sdot=sdot,
                switching=switching,
                **{k: v for k, v in kin_opts.items()},
            )
            self._c_params = self._c.params(self.ctrl_values)
        self.state_labels = [
            *self.continuous.state_labels,
            *(f"controller_{s}" for s in self.program.state_labels),
        ]

    def __reduce__(self):
        # Rebuilt from what made it (the generated code is found again in the
        # cache), so a loop goes to Dask workers and process pools.
        return (_rebuild, (self.path, self.sample_time, self._given, self._build, self.scenario,
                           self.compiled))  # fmt: skip

    def __repr__(self) -> str:
        return (
            f"<SampledLoop {self.controller}, Ts = {self.sample_time:g} s, delay {self.delay}, "
            f"sensors {self.sensors.describe()}, {self.implementation}>"
        )

    def initial_state(self, plant_state) -> np.ndarray:
        """The continuous state at t = 0 from the robot's ``(x, y, psi, v, psidot)``."""
        plant_state = np.asarray(plant_state, dtype=float).reshape(-1)
        if plant_state.size != 5 or not np.all(np.isfinite(plant_state)):
            raise ValueError(
                "plant_state: need 5 finite values (x, y, psi, v, psidot), got "
                f"{plant_state.tolist()}"
            )
        labels = self.continuous.state_labels
        x0 = np.zeros(len(labels))
        index = {lbl: i for i, lbl in enumerate(labels)}
        for name, value in zip(MEASUREMENTS, plant_state):
            x0[index[f"wmr_{name}"]] = value
        x0[index["reference_psir_int"]] = self._initial_heading()
        return x0

    def _check_keys(self, params: Mapping) -> None:
        """Refuse a key no block of the loop has, naming the nearest one
        (the other built-in controller's keys are accepted, as in the
        continuous loop, so one params dict serves both)."""
        from wmr_control.core.parameters import unknown_keys_error

        known = self._ctrl_keys | self.continuous.keys | {SAMPLE_TIME_KEY, SENSORS_SEED_KEY}
        unknown = [k for k in params if k not in known and k not in self._other_keys]
        if unknown:
            raise unknown_keys_error(unknown, sorted(known), " for the sampled loop")

    def odometry(self, ctrl_values: Mapping) -> tuple[float, float, float]:
        """``(r_R, r_L, d)`` the encoders' velocities and odometry use: the
        controller's model of the robot (:func:`odometry_geometry`), or what
        :class:`Sensors` sets (``wheel_radius``, ``half_track``)."""
        r_R, r_L, d = odometry_geometry(self._build["controller_variant"], ctrl_values)
        if self.sensors.wheel_radius:
            r_R = r_L = float(self.sensors.wheel_radius)
        return r_R, r_L, float(self.sensors.half_track or d)

    def run_values(self, overrides: Mapping | None = None) -> RunValues:
        """The validated values of one run with ``overrides`` (by full key,
        ``sample_time`` among them) on top of the loop's: ValueError naming
        the key, the value and the allowed range; an option that would need
        another program (``kin_saturation``, ``plant_friction_mode`` …) is
        refused, naming the loop it needs."""
        overrides = dict(overrides or {})
        ts = _check_sample_time(overrides.pop(SAMPLE_TIME_KEY, self.sample_time))
        seed = _check_seed(overrides.pop(SENSORS_SEED_KEY, self.sensors.seed))
        cont = self.continuous
        self._check_keys(overrides)
        cont_values = cont.defaults({**cont.values, **overrides})
        for bname, spec in cont.specs:
            if spec.choices(cont_values) != spec.choices(cont.values):
                opts = dict(zip(spec.option_keys, spec.choices(cont.values)))
                raise ValueError(
                    f"params: {dict(zip(spec.option_keys, spec.choices(cont_values)))} differs "
                    f"from the options this loop was built with (block {bname!r}: {opts}); "
                    "build another loop with them"
                )
            decl = spec.declaration(spec.choices(cont_values))
            if decl.validate is not None:
                decl.validate(cont_values)
        ctrl_over = {k: v for k, v in overrides.items() if k in self._ctrl_keys}
        ctrl_values = self.program.defaults({**self.ctrl_values, **ctrl_over, SAMPLE_TIME_KEY: ts})
        return RunValues(
            ts,
            cont_values,
            ctrl_values,
            slot_values(cont.asm.slots, cont_values),
            self.program.vector(ctrl_values),
            sorted({float(cont_values[k]) for k in cont.switching_keys}),
            seed,
        )

    def loop_state(
        self, plant_state, params: Mapping | None = None, *, gain0=None, s0: str = "zero"
    ) -> np.ndarray:
        """The whole loop's state at t = 0, ordered as :attr:`state_labels`:
        the continuous state of :meth:`initial_state`, then the controller's
        at the first sample (:func:`controller_initial_state` of the sensors'
        first measurement, as a board starts from what it measures)."""
        values = self.run_values(params)
        xc = self.initial_state(plant_state)
        meas = _first_measurement(self, values, xc)
        xk = controller_initial_state(self.program, values.ctrl_values, meas, gain0, s0)
        return np.concatenate([xc, xk])

    def with_params(self, params: Mapping) -> SampledLoop:
        """The same loop with more parameter overrides (``sample_time``
        among them); the loop itself is left as it is."""
        params = dict(params)
        ts = params.pop(SAMPLE_TIME_KEY, self.sample_time)
        loop = SampledLoop(
            self.path,
            sample_time=_check_sample_time(ts),
            params={**self._given, **params},
            scenario=self.scenario,
            **self._build,
        )
        loop.compiled = self.compiled
        return loop

    def run_many(
        self, x0, overrides, *, t_final: float, max_step: float = 1e-3, method: str = "rk4"
    ) -> dict:
        """Run many samples of this loop as numba machine code, spread over
        the cores (the batch engine's form of the sampled loop; use
        :func:`wmr_control.studies.batch.run_batch`).

        ``x0``: rows of the whole loop state (:meth:`loop_state`);
        ``overrides``: one dict per row (``sample_time`` may differ per row:
        the plant runs on from the last sample to ``t_final`` with the last
        torques held, so ``t_final`` need not be a whole number of samples).
        Returns ``final`` (rows of the state at ``t_final``), ``status`` (0
        or the failure's code), ``t_stop`` and ``messages``."""
        check_machine_code(self, method, batch=True)
        values = [self.run_values(o) for o in overrides]
        x0 = np.array(np.atleast_2d(np.asarray(x0, dtype=float)))
        nc = self.continuous.n_states
        n_runs = len(values)
        if x0.shape != (n_runs, len(self.state_labels)):
            raise ValueError(
                f"x0: need {n_runs} row(s) of {len(self.state_labels)} states {self.state_labels} "
                f"(loop.loop_state), got shape {x0.shape}"
            )
        if not np.all(np.isfinite(x0)):
            raise ValueError("x0: initial states must be finite")
        module = compiled_module(self)
        cont, dp = self.continuous, self.program
        xc = np.ascontiguousarray(x0[:, :nc])
        xk = np.ascontiguousarray(x0[:, nc:])
        n_samples = np.array(
            [check_samples(v.sample_time, t_final, MAX_BATCH_SAMPLES) for v in values]
        )
        m = max(1, max(len(v.switching) for v in values))
        sw = np.zeros((n_runs, m))
        nsw = np.zeros(n_runs, dtype=np.int64)
        for r, v in enumerate(values):
            inside = [t for t in v.switching if 0.0 < t < t_final]
            sw[r, : len(inside)] = inside
            nsw[r] = len(inside)
        sensed, xs, cfg, noise = _sensor_inputs(self, values, xc, int(n_samples.max()))
        status = np.zeros(n_runs, dtype=np.int64)
        fail = np.zeros((n_runs, 3), dtype=np.int64)
        module.run_sampled_many(
            xc,
            xk,
            np.array([v.cont_vector for v in values], dtype=float).reshape(n_runs, -1),
            np.array([v.ctrl_vector for v in values], dtype=float).reshape(n_runs, -1),
            np.array([v.sample_time for v in values]),
            n_samples,
            float(t_final),
            float(max_step),
            sw,
            nsw,
            int(self.delay),
            sensed,
            xs,
            cfg,
            noise,
            *_driver_indices(self),
            len(cont.output_labels),
            dp.n_outputs,
            status,
            fail,
        )
        t_stop = np.full(n_runs, float(t_final))
        messages = []
        for r, v in enumerate(values):
            if status[r] == 0:
                messages.append("ok")
                continue
            t_stop[r] = min(float(fail[r, 1]) * v.sample_time, float(t_final))
            message, signal = _failure(self, int(status[r]), int(fail[r, 0]))
            where = f"t = {t_stop[r]:.6g} s" + (f", signal {signal!r}" if signal else "")
            messages.append(f"{message} ({where})")
        return {
            "final": np.concatenate([xc, xk], axis=1),
            "status": status,
            "t_stop": t_stop,
            "messages": messages,
        }

    def _initial_heading(self) -> float:
        """``psir(0)``: with ``psir_int = 0`` the reference picks the branch of
        atan2 nearest 0, the heading the continuous loop starts from."""
        cont = self.continuous
        out = cont.evaluate(0.0, [0.0] * cont.n_states, [0.0, 0.0])
        return float(out[cont.n_states + cont.output_labels.index("psir")])

    def simulate(
        self,
        t_final: float | None = None,
        plant_state=None,
        *,
        method: str = "rk4",
        max_step: float = 1e-3,
        rtol: float = 1e-8,
        atol: float = 1e-10,
        gain0: float | None = None,
        s0: str = "zero",
        compiled: bool | None = None,
        params: Mapping | None = None,
    ):
        """Run the loop from ``plant_state`` (default: the scenario's) over
        ``[0, t_final]`` (default: the scenario's, 20 s).

        Parameters
        ----------
        t_final : float
            A whole number of samples.
        plant_state : sequence of floats, optional
            The robot's ``(x, y, psi, v, psidot)``, a whole continuous
            state (``loop.initial_state(...)``, ordered as
            ``loop.continuous.state_labels``), or the whole loop's state
            (:meth:`loop_state`, ordered as :attr:`state_labels`: its
            controller part is then the controller's state at the first
            sample, and ``gain0``, ``s0`` are not used).
        method : str
            ``"rk4"``: classical Runge–Kutta with steps of at most
            ``max_step`` inside each sample (the torques are constant there,
            the right-hand side smooth); or a ``scipy.integrate.solve_ivp``
            method (``"LSODA"``, ``"DOP853"`` …) with ``rtol``, ``atol``,
            restarted at every sample.
        gain0 : float, optional
            Initial value of every adaptive gain (default: their floors).
        s0 : {"zero", "paper"}
            The OASMC's integral sliding variable at the first sample:
            ``s(0) = 0`` or eq (9) literally (:func:`init_rules`).
        compiled : bool, optional
            Run the whole loop as numba machine code (:func:`compiled_module`:
            the same programs, samples and RK4; tens of times faster, the
            first call compiles for a while). Needs ``method="rk4"``; runs
            every sensor model.
            Default: the loop's (``closed_loop(..., sample_time=Ts,
            fused=True)`` compiles).
        params : dict, optional
            Parameter overrides for this run (``sample_time`` among them),
            checked as the loop's (:meth:`with_params`).

        Returns
        -------
        SimulationResponse
            At the sample times: the continuous outputs (``q1 … int_tauL_sq``
            true values), the held torque commands ``tau_R_cmd, tau_L_cmd``,
            the measurements ``meas_*``, and the controller's outputs (those
            whose name the continuous part also has prefixed ``ctrl_``).
        """
        if params:
            loop = self.with_params(params)
            return loop.simulate(
                t_final, plant_state, method=method, max_step=max_step, rtol=rtol, atol=atol,
                gain0=gain0, s0=s0, compiled=compiled,
            )  # fmt: skip
        compiled = self.compiled if compiled is None else bool(compiled)
        return _run(self, t_final, plant_state, method, max_step, rtol, atol, gain0, compiled, s0)


def _rebuild(path, sample_time, given, build, scenario, compiled) -> SampledLoop:
    loop = SampledLoop(path, sample_time=sample_time, params=given, scenario=scenario, **build)
    loop.compiled = compiled
    return loop


def _other_controller_keys(controller, variant) -> set:
    """The other built-in controller's keys (accepted, as in closed_loop, so
    one params dict serves both)."""
    keys: set = set()
    try:
        if controller == "oasmc":
            from wmr_control.blocks.asmc import asmc_parameters

            keys |= set(asmc_parameters(variant).keys())
        else:
            from wmr_control.blocks.composite import oasmc_spec

            keys |= set(oasmc_spec(variant).params.keys())
    except Exception:  # noqa: BLE001 - only a convenience
        pass
    return keys


def _rk4(fun, t0, t1, x, max_step):
    n = max(1, int(math.ceil((t1 - t0) / max_step - 1e-9)))
    h = (t1 - t0) / n
    t = t0
    for i in range(n):
        k1 = fun(t, x)
        k2 = fun(t + h / 2, x + h / 2 * k1)
        k3 = fun(t + h / 2, x + h / 2 * k2)
        k4 = fun(t + h, x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t = t0 + (i + 1) * h
    return x


def _run(
    loop: SampledLoop, t_final, plant_state, method, max_step, rtol, atol, gain0, compiled, s0
):
    from scipy.integrate import solve_ivp

    from wmr_control.loop.scenarios import get_scenario

    sc = get_scenario(loop.scenario) if loop.scenario else None
    if t_final is None:
        if sc is None:
            raise ValueError("t_final: give it (the path is not a scenario)")
        t_final = sc.t_final
    if plant_state is None:
        if sc is None:
            raise ValueError("plant_state: give it (the path is not a scenario)")
        plant_state = sc.plant_state
    if isinstance(t_final, bool) or not (
        isinstance(t_final, numbers.Real) and math.isfinite(t_final) and t_final > 0
    ):
        raise ValueError(f"t_final = {t_final!r} is invalid: must be a finite number > 0 (s)")
    ts = loop.sample_time
    n_samples = t_final / ts
    if abs(n_samples - round(n_samples)) > 1e-6 * max(1.0, n_samples):
        raise ValueError(
            f"t_final = {t_final!r} is invalid: must be a whole number of samples of "
            f"sample_time = {ts!r} s"
        )
    n_samples = int(round(n_samples))
    check_samples(ts, float(t_final), MAX_RECORDED_SAMPLES)
    if not (isinstance(max_step, numbers.Real) and max_step > 0):
        raise ValueError(f"max_step = {max_step!r} is invalid: must be > 0 (s)")
    cont = loop.continuous
    labels_c = cont.state_labels
    ix = {lbl: i for i, lbl in enumerate(labels_c)}
    given = np.asarray(plant_state, dtype=float).reshape(-1)
    xk0 = None
    if given.size in (len(labels_c), len(loop.state_labels)):  # initial_state's, loop_state's
        if not np.all(np.isfinite(given)):
            raise ValueError(f"x0: non-finite values {given.tolist()}")
        xc = given[: len(labels_c)].copy()
        if given.size > len(labels_c):
            xk0 = given[len(labels_c) :].copy()
        plant_state = [float(xc[ix[f"wmr_{n}"]]) for n in MEASUREMENTS]
    else:
        xc = loop.initial_state(plant_state)
    plant_idx = [ix[f"wmr_{n}"] for n in MEASUREMENTS]
    wheel_idx = [ix["wheels_theta_R"], ix["wheels_theta_L"]]
    ref_out = [cont.output_labels.index(n) for n in REFERENCE]
    switching = cont.switching_times(float(t_final))
    dp = loop.program
    ctrl = loop.discrete
    params = loop.ctrl_values
    sensor = loop.sensor_block
    xs = None
    if sensor is not None:
        wheels = (float(xc[ix["wheels_theta_R"]]), float(xc[ix["wheels_theta_L"]]))
        xs = sensor_initial_state(plant_state, wheels, loop.sensors)

    times = ts * np.arange(n_samples + 1)
    if compiled:
        return _run_compiled(
            loop, xc, xk0, plant_state, times, n_samples, switching, max_step, gain0, t_final,
            method, s0,
        )  # fmt: skip
    records = _records(loop, n_samples + 1)
    rec_c, rec_x, rec_k, rec_kx, rec_m, rec_u = records
    pending = [0.0, 0.0]
    xk = xk0
    calls = [0]
    start = _time.perf_counter()
    tau_idx = [dp.output_labels.index(t) for t in TORQUES]
    for k in range(n_samples + 1):
        t = float(times[k])
        y = cont.outputs(t, xc, [0.0, 0.0])
        true = [float(xc[i]) for i in plant_idx]
        if sensor is not None:
            u_s = true + [float(xc[i]) for i in wheel_idx]
            meas = [float(v) for v in sensor.output(t, xs, u_s)]
            xs = np.asarray(sensor.dynamics(t, xs, u_s), dtype=float)
        else:
            meas = true
        u = [y[i] for i in ref_out] + meas
        if xk is None:
            xk = controller_initial_state(dp, params, dict(zip(MEASUREMENTS, meas)), gain0, s0)
        if loop._c is not None:
            status, out, nxt = loop._c.evaluate(loop._c_params, xk, u)
            if status:
                message, signal = _describe(dp, status)
                raise SimulationError(message, time=t, signal=signal)
        else:
            out = np.asarray(ctrl.output(t, xk, u), dtype=float)
            nxt = np.asarray(ctrl.dynamics(t, xk, u), dtype=float)
        torque = [float(out[i]) for i in tau_idx]
        if loop.delay == 0:
            cmd = torque
        else:
            cmd, pending = pending, torque
        y = cont.outputs(t, xc, cmd)
        rec_c[:, k] = y
        rec_x[:, k] = xc
        rec_k[:, k] = out
        rec_kx[:, k] = xk
        rec_m[:, k] = meas
        rec_u[:, k] = cmd
        if k == n_samples:
            break
        xk = nxt
        t_next = float(times[k + 1])
        edges = [t] + [s for s in switching if t < s < t_next] + [t_next]

        def fun(tt, x, cmd=cmd):
            calls[0] += 1
            return cont.rates(tt, x, cmd)

        for ta, tb in zip(edges[:-1], edges[1:]):
            if method == "rk4":
                xc = _rk4(fun, ta, tb, np.asarray(xc, dtype=float), max_step)
            else:
                sol = solve_ivp(fun, (ta, tb), xc, method=method, rtol=rtol, atol=atol)
                if sol.status != 0:
                    raise SimulationError(
                        f"solver {method} failed: {sol.message}", time=ta, signal=None
                    )
                xc = sol.y[:, -1]
        if not np.all(np.isfinite(xc)):
            bad = labels_c[int(np.argmax(~np.isfinite(xc)))]
            raise SimulationError("non-finite state", time=t_next, signal=bad)
    wall = _time.perf_counter() - start
    return _response(
        loop,
        times,
        records,
        calls[0],
        wall,
        method,
        max_step,
        rtol,
        atol,
        t_final,
        plant_state,
    )


DRIVER_SOURCE = """

def _cont_rates(t, xc, u0, u1, pc, arg, buf, n):
    for i in range(n):
        arg[i] = xc[i]
    arg[n] = u0
    arg[n + 1] = u1
    return continuous(t, arg, pc, buf)


def _rk4(t0, t1, xc, u0, u1, pc, arg, buf, n, max_step, stages, tmp):
    # classical RK4 in m equal steps of at most max_step; stages: 4 x n rates
    m = int(math.ceil((t1 - t0) / max_step - 1e-9))
    if m < 1:
        m = 1
    h = (t1 - t0) / m
    t = t0
    for j in range(m):
        for s in range(4):
            c = 0.0 if s == 0 else (1.0 if s == 3 else 0.5)  # the stage's node
            st = _cont_rates(t + c * h, xc if s == 0 else tmp, u0, u1, pc, arg, buf, n)
            if st != 0:
                return st
            a = 1.0 if s == 2 else 0.5  # the next stage's step
            for i in range(n):
                stages[s, i] = buf[i]
                if s < 3:
                    tmp[i] = xc[i] + a * h * stages[s, i]
        for i in range(n):
            xc[i] = xc[i] + h / 6 * (
                stages[0, i] + 2 * stages[1, i] + 2 * stages[2, i] + stages[3, i]
            )
        t = t0 + (j + 1) * h
    return 0


def run_sampled(xc, xk, pc, pk, ts, n_samples, t_end, max_step, sw, delay, sensed, xs, cfg,
                noise, i_plant, i_wheels, i_ref, i_tau, n_in_ref,
                rec_c, rec_x, rec_k, rec_kx, rec_m, rec_u, fail, record):
    # Samples t_k = k ts, k = 0 .. n_samples; after the last one the plant runs
    # on to t_end (>= n_samples ts) with the last torques held. record = 1:
    # column k of the rec_* arrays for sample k; 0: column 0, overwritten (the
    # batch engine keeps only the final state).
    n = xc.size
    nk = xk.size
    n_out_c = rec_c.shape[0]
    n_out_k = rec_k.shape[0]
    arg = np.empty(n + 2)
    buf = np.empty(n + n_out_c)
    karg = np.empty(nk + n_in_ref + 5)
    kbuf = np.empty(n_out_k + nk)
    stages = np.empty((4, n))
    tmp = np.empty(n)
    meas = np.empty(5)
    true = np.empty(7)
    xs_next = np.empty(xs.size)
    pend0 = 0.0
    pend1 = 0.0
    for k in range(n_samples + 1):
        t = ts * k
        col = k if record else 0
        st = _cont_rates(t, xc, 0.0, 0.0, pc, arg, buf, n)
        if st != 0:
            fail[0] = st
            fail[1] = k
            return 1
        for i in range(5):
            meas[i] = xc[i_plant[i]]
        if sensed:  # the sensor block's own equations (sensor_kernel.sensor_step)
            for i in range(5):
                true[i] = meas[i]
            true[5] = xc[i_wheels[0]]
            true[6] = xc[i_wheels[1]]
            sensor_step(xs, true, cfg, noise[k], meas, xs_next)
            for i in range(xs.size):
                xs[i] = xs_next[i]
        for i in range(nk):
            karg[i] = xk[i]
        for i in range(n_in_ref):
            karg[nk + i] = buf[n + i_ref[i]]
        for i in range(5):
            karg[nk + n_in_ref + i] = meas[i]
        st = ctrl(t, karg, pk, kbuf)
        if st != 0:
            fail[0] = st
            fail[1] = k
            fail[2] = 1
            return 2
        tr = kbuf[i_tau[0]]
        tl = kbuf[i_tau[1]]
        if delay == 0:
            c0 = tr
            c1 = tl
        else:
            c0 = pend0
            c1 = pend1
            pend0 = tr
            pend1 = tl
        st = _cont_rates(t, xc, c0, c1, pc, arg, buf, n)
        for i in range(n_out_c):
            rec_c[i, col] = buf[n + i]
        for i in range(n):
            rec_x[i, col] = xc[i]
        for i in range(n_out_k):
            rec_k[i, col] = kbuf[i]
        for i in range(nk):
            rec_kx[i, col] = xk[i]
        for i in range(5):
            rec_m[i, col] = meas[i]
        rec_u[0, col] = c0
        rec_u[1, col] = c1
        for i in range(nk):
            xk[i] = kbuf[n_out_k + i]
        t_next = ts * (k + 1)
        if k == n_samples:
            if t_end - t <= 1e-12 * ts:
                break
            t_next = t_end
        ta = t
        for s in sw:
            if t < s < t_next:
                st = _rk4(ta, s, xc, c0, c1, pc, arg, buf, n, max_step, stages, tmp)
                if st != 0:
                    fail[0] = st
                    fail[1] = k
                    return 1
                ta = s
        st = _rk4(ta, t_next, xc, c0, c1, pc, arg, buf, n, max_step, stages, tmp)
        if st != 0:
            fail[0] = st
            fail[1] = k
            return 1
        for i in range(n):
            if not math.isfinite(xc[i]):
                fail[0] = -1
                fail[1] = k + 1
                return 3
    return 0


def run_sampled_many(xc, xk, pc, pk, ts, n_samples, t_end, max_step, sw, nsw, delay,
                     sensed, xs, cfg, noise, i_plant, i_wheels, i_ref, i_tau, n_in_ref,
                     n_out_c, n_out_k, status, fail):
    # One run per row, spread over the cores; each row's state is advanced in
    # place to t_end (the controller's state to its value after the last sample).
    for r in _parallel_range(xc.shape[0]):
        n = xc.shape[1]
        nk = xk.shape[1]
        rec_c = np.empty((n_out_c, 1))
        rec_x = np.empty((n, 1))
        rec_k = np.empty((n_out_k, 1))
        rec_kx = np.empty((nk, 1))
        rec_m = np.empty((5, 1))
        rec_u = np.empty((2, 1))
        status[r] = run_sampled(
            xc[r], xk[r], pc[r], pk[r], ts[r], n_samples[r], t_end, max_step, sw[r, : nsw[r]],
            delay, sensed, xs[r], cfg[r], noise[r], i_plant, i_wheels, i_ref, i_tau, n_in_ref,
            rec_c, rec_x, rec_k, rec_kx, rec_m, rec_u, fail[r], 0,
        )


JITTED = ("encoder_angle", "sensor_step", "continuous", "ctrl", "_cont_rates", "_rk4",
          "run_sampled")
_parallel_range = range  # numba.prange once compiled


def jit(cache=True):
    g = globals()
    if g.get("JIT_DONE"):
        return
    import numba

    for name in JITTED:
        g[name] = numba.njit(cache=cache, error_model="numpy")(g[name])
    g["_parallel_range"] = numba.prange
    g["run_sampled_many"] = numba.njit(cache=cache, error_model="numpy", parallel=True)(
        g["run_sampled_many"]
    )
    g["JIT_DONE"] = True
"""


_COMPILED: dict = {}
_COMPILED_LOCK = threading.Lock()


@cache
def _sensor_kernel_source() -> str:
    """The sensor equations' source (:mod:`wmr_control.blocks.sensor_kernel`),
    compiled with the loop: the Python sensor block runs the same text."""
    from wmr_control.blocks import sensor_kernel

    return Path(sensor_kernel.__file__).read_text(encoding="utf-8")


def compiled_module(loop: SampledLoop):
    """The sampled loop as numba machine code: the continuous program, the
    discrete program (both printed by :func:`symbolic.program.program_source`
    for numba) and :data:`DRIVER_SOURCE` (samples, hold, delay, encoders,
    RK4 between samples) in one generated module, compiled once per content
    (numba's disk cache keeps it)."""
    from symbolic.program import program_source, source_digest
    from wmr_control.engine.cache import import_source

    cont_src = program_source(loop.continuous.program)
    ctrl_src = program_source(loop.program.program).split("import math\n", 1)[1]
    ctrl_src = ctrl_src.replace(f"def {loop.program.name}(", "def ctrl(", 1)
    source = (
        '"""Generated by wmr_control.loop.sampled (compiled sampled loop); do not edit."""\n'
        "import numpy as np\n"
        + cont_src.split('"""\n', 2)[-1]
        + "\n"
        + ctrl_src
        + "\n\n"
        + _sensor_kernel_source()
        + DRIVER_SOURCE
    )
    stem = f"wmr_sampled_{source_digest(source)}"
    with _COMPILED_LOCK:
        module = _COMPILED.get(stem)
        if module is None:
            module = import_source(source, stem, cache_dir())
            module.jit()
            _COMPILED[stem] = module
    return module


def check_machine_code(loop, method: str, batch: bool = False) -> None:
    """What the machine-code loop runs: RK4 and the Python step's program
    (the batch engine runs it for a C loop too: the C library equals it to
    rounding); every sensor model (the same equations as the Python block)."""
    where = "in the batch engine" if batch else "with compiled=True"
    if method != "rk4":
        raise ValueError(f"method = {method!r} is invalid {where}: only 'rk4'")
    if loop.implementation != "python" and not batch:
        raise ValueError(
            f"implementation = {loop.implementation!r} is invalid with compiled=True: the "
            "compiled loop runs its own (numba) step; build the loop with implementation='python'"
        )


def _first_measurement(loop, values: RunValues, xc) -> dict:
    """What the sensors report at the first sample (t = 0) of a run from
    the continuous state ``xc``: the controller starts from it."""
    from wmr_control.blocks.sensor_kernel import sensor_step

    sensed, xs, cfg, noise = _sensor_inputs(loop, [values], np.asarray(xc)[None, :], 0)
    ix = {lbl: i for i, lbl in enumerate(loop.continuous.state_labels)}
    true = [float(xc[ix[f"wmr_{n}"]]) for n in MEASUREMENTS]
    if not sensed:
        return dict(zip(MEASUREMENTS, true))
    true += [float(xc[ix["wheels_theta_R"]]), float(xc[ix["wheels_theta_L"]])]
    meas, nxt = np.empty(5), np.empty(xs.shape[1])
    sensor_step(xs[0], np.array(true), cfg[0], float(noise[0, 0]), meas, nxt)
    return dict(zip(MEASUREMENTS, meas.tolist()))


def _sensor_inputs(loop, values: list, xc, n_samples: int) -> tuple:
    """``(sensed, xs, cfg, noise)`` of the driver: whether the sensors are
    modelled, each run's sensor state before the first sample and its
    :func:`~wmr_control.blocks.sensors.sensor_config` (the controller's
    wheels, the run's sample time), and the gyro's standard normal numbers
    of samples ``0 .. n_samples`` (a function of the sensors' seed alone)."""
    from dataclasses import replace

    from wmr_control.blocks.sensors import gyro_noise, sensor_config, sensor_states

    sensors = loop.sensors
    n_runs = len(values)
    ix = {lbl: i for i, lbl in enumerate(loop.continuous.state_labels)}
    ns = len(sensor_states(sensors))
    xs = np.zeros((n_runs, ns))
    cfg = np.zeros((n_runs, 12))
    for r, v in enumerate(values):
        row = xc[r]
        plant = [float(row[ix[f"wmr_{n}"]]) for n in MEASUREMENTS]
        wheels = (float(row[ix["wheels_theta_R"]]), float(row[ix["wheels_theta_L"]]))
        xs[r] = sensor_initial_state(plant, wheels, sensors)
        r_R, r_L, d = odometry_geometry(loop._build["controller_variant"], v.ctrl_values)
        cfg[r] = sensor_config(sensors, v.sample_time, (r_R, r_L), d)
    noise = np.zeros((n_runs, n_samples + 1))
    if sensors.uses_gyro and sensors.gyro_noise > 0.0:
        drawn: dict = {}  # one draw per seed: runs that share a seed share it
        for r, v in enumerate(values):
            if v.sensors_seed not in drawn:
                own = replace(sensors, seed=v.sensors_seed)
                drawn[v.sensors_seed] = [gyro_noise(own, k) for k in range(n_samples + 1)]
            noise[r] = drawn[v.sensors_seed]
    return (0 if sensors.ideal else 1), xs, cfg, noise


def _driver_indices(loop) -> tuple:
    """Where the driver finds the plant state, the wheel angles, the
    reference and the torques (``i_plant, i_wheels, i_ref, i_tau,
    n_in_ref``)."""
    cont, dp = loop.continuous, loop.program
    ix = {lbl: i for i, lbl in enumerate(cont.state_labels)}
    return (
        np.array([ix[f"wmr_{n}"] for n in MEASUREMENTS], dtype=np.int64),
        np.array([ix["wheels_theta_R"], ix["wheels_theta_L"]], dtype=np.int64),
        np.array([cont.output_labels.index(n) for n in REFERENCE], dtype=np.int64),
        np.array([dp.output_labels.index(t) for t in TORQUES], dtype=np.int64),
        len(REFERENCE),
    )


def _failure(loop, status: int, code: int) -> tuple[str, str | None]:
    """``(message, signal)`` of the compiled driver's ``status`` (1: the
    continuous part, 2: the controller, 3: a non-finite state) and code."""
    if status == 2:
        return _describe(loop.program, code)
    if status == 3:
        return "non-finite state", None
    from wmr_control.engine.status import describe_status

    return describe_status(code, loop.continuous._module, loop.continuous.labels)


def _run_compiled(
    loop, xc, xk0, plant_state, times, n_samples, switching, max_step, gain0, t_final, method, s0
):
    check_machine_code(loop, method)
    module = compiled_module(loop)
    cont, dp = loop.continuous, loop.program
    values = loop.run_values()
    meas0 = _first_measurement(loop, values, xc)
    xk = (
        xk0 if xk0 is not None else controller_initial_state(dp, loop.ctrl_values, meas0, gain0, s0)
    )
    records = _records(loop, n_samples + 1)
    fail = np.zeros(3, dtype=np.int64)
    sensed, xs, cfg, noise = _sensor_inputs(loop, [values], xc[None, :], n_samples)
    start = _time.perf_counter()
    status = module.run_sampled(
        np.array(xc, dtype=float),
        np.array(xk, dtype=float),
        np.array(cont.vector, dtype=float),
        np.array(dp.vector(loop.ctrl_values), dtype=float),
        float(loop.sample_time),
        int(n_samples),
        float(loop.sample_time) * int(n_samples),
        float(max_step),
        np.array(switching, dtype=float),
        int(loop.delay),
        sensed,
        xs[0],
        cfg[0],
        noise[0],
        *_driver_indices(loop),
        *records,
        fail,
        1,
    )
    wall = _time.perf_counter() - start
    if status:
        t = float(times[min(int(fail[1]), n_samples)])
        message, signal = _failure(loop, int(status), int(fail[0]))
        raise SimulationError(message, time=t, signal=signal)
    return _response(
        loop,
        times,
        records,
        0,
        wall,
        "rk4",
        max_step,
        None,
        None,
        t_final,
        plant_state,
        compiled=True,
    )


def _records(loop, columns: int) -> tuple:
    """The recordings of a run, one column per sample: the continuous
    outputs, the continuous states, the controller's outputs and states, the
    measurements and the applied torques."""
    cont, dp = loop.continuous, loop.program
    rows = (len(cont.output_labels), cont.n_states, dp.n_outputs, len(dp.state_labels),
            len(MEASUREMENTS), len(TORQUES))  # fmt: skip
    return tuple(np.empty((n, columns)) for n in rows)


def _response(
    loop,
    times,
    records,
    calls,
    wall,
    method,
    max_step,
    rtol,
    atol,
    t_final,
    plant_state,
    compiled=False,
):
    from wmr_control.output.response import SimulationResponse

    cont, dp, ts = loop.continuous, loop.program, loop.sample_time
    rec_c, rec_x, rec_k, rec_kx, rec_m, rec_u = records
    labels_c = cont.state_labels
    signals = dict(zip(cont.output_labels, rec_c))
    signals["tau_R_cmd"], signals["tau_L_cmd"] = rec_u
    for name, row in zip(MEASUREMENTS, rec_m):
        signals[f"meas_{name}"] = row
    for name, row in zip(dp.output_labels, rec_k):
        key = f"ctrl_{name}" if name in signals else name
        signals[key] = row
    states = dict(zip(labels_c, rec_x))
    states.update((f"controller_{s}", row) for s, row in zip(dp.state_labels, rec_kx))
    settings = {
        "scenario": loop.scenario or "custom",
        "controller": loop.controller,
        "sample_time": ts,
        "delay": loop.delay,
        "sensors": loop.sensors.as_dict(),
        "implementation": "compiled" if compiled else loop.implementation,
        "method": method,
        "max_step": max_step if method == "rk4" else None,
        "rtol": rtol if method != "rk4" else None,
        "atol": atol if method != "rk4" else None,
        "t_final": float(t_final),
        "plant_state": [float(v) for v in plant_state],
        "params": {k: v for k, v in loop.params.items() if not isinstance(v, np.ndarray)},
        **loop.options,
        "discretisation": dp.method,
    }
    return SimulationResponse(times, signals, states, settings, calls, wall)


def _describe(dp: DiscreteProgram, status: int) -> tuple[str, str | None]:
    if 0 < status <= len(dp.guards):
        g = dp.guards[status - 1]
        # the guarded quantity's value is not known here: the message without it
        return g.message.replace(" = {value:.3g}", "").replace("{value:.3g}", "?"), g.signal
    labels = [*dp.output_labels, *dp.state_labels]
    i = -1 - status
    return "non-finite result", labels[i] if 0 <= i < len(labels) else None


def sampled_loop(
    path="sim1",
    *,
    controller: str = "oasmc",
    sample_time: float,
    delay: int = 0,
    sensors: Sensors | None = None,
    params: Mapping | None = None,
    implementation: str = "python",
    plant_variant=WMRVariant(),
    controller_variant=WMRVariant(),
    tracking: str = "feedforward",
    sdot: str = "difference",
    switching: str = "sat",
    compiled: bool = False,
) -> SampledLoop:
    """The sampled-data loop of a path (module doc).

    Parameters
    ----------
    path : str or pair
        ``"sim1"``, ``"sim2"`` (also switching on the scenario's events, as
        :func:`wmr_control.loop.closed_loop.closed_loop`) or ``(xr(t), yr(t))``
        as SymPy expressions in ``t``.
    controller : {"oasmc", "asmc"}
    sample_time : float
        ``Ts`` (s), > 0.
    delay : {0, 1}
        Samples between a measurement and the torque it gives (1: the
        torque computed at ``t_k`` acts from ``t_(k+1)``; zero torque over the
        first sample).
    sensors : Sensors, optional
        Default ideal (:class:`wmr_control.blocks.sensors.Sensors`).
    params : dict, optional
        Overrides by full key for any block (``plant_*``, ``kin_*``,
        ``oasmc_*``/``asmc_*``, ``nominal_*``, ``act_*``).
    implementation : {"python", "c"}
        The controller's step: the Python discrete block, or the generated C
        library (compiled with the system's compiler, called by ctypes).
    plant_variant, controller_variant : WMRVariant
    tracking, sdot, switching : str
        Controller options (:func:`controller_program`).
    compiled : bool
        :meth:`SampledLoop.simulate`'s default: the whole loop as numba
        machine code (``closed_loop(..., sample_time=Ts, fused=True)``).

    Returns
    -------
    SampledLoop
        ``loop.simulate(t_final=None, plant_state=None)`` runs it.
    """
    from wmr_control.loop.scenarios import SCENARIOS

    _check_choice("controller", controller, CONTROLLERS)
    _check_choice("implementation", implementation, IMPLEMENTATIONS)
    _check_choice("sdot", sdot, SDOT_MODES)
    if delay not in (0, 1) or isinstance(delay, bool):
        raise ValueError(f"delay = {delay!r} is invalid: allowed values are (0, 1) samples")
    if sensors is not None and not isinstance(sensors, Sensors):
        raise TypeError(f"sensors must be a Sensors or None, got {type(sensors).__name__}")
    ts = _check_sample_time(sample_time)
    params = dict(params or {})
    scenario = None
    if isinstance(path, str) and path in SCENARIOS:
        scenario = path
        params = {**SCENARIOS[path].params, **params}
    if compiled not in (True, False):
        raise ValueError(f"compiled = {compiled!r} is invalid: allowed values are (True, False)")
    loop = SampledLoop(
        path,
        controller=controller,
        sample_time=ts,
        delay=int(delay),
        sensors=sensors,
        params=params,
        implementation=implementation,
        plant_variant=plant_variant,
        controller_variant=controller_variant,
        tracking=tracking,
        sdot=sdot,
        switching=switching,
        scenario=scenario,
    )
    loop.compiled = bool(compiled)
    return loop


def simulate_sampled(loop: SampledLoop, t_final: float | None = None, plant_state=None, **kwargs):
    """:meth:`SampledLoop.simulate` as a function."""
    if not isinstance(loop, SampledLoop):
        raise TypeError(f"loop must be a SampledLoop (sampled_loop), got {type(loop).__name__}")
    return loop.simulate(t_final, plant_state, **kwargs)
