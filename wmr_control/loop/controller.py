"""The robot's controller as it runs on a board: its parts, its discrete program, its C library.

A controller is declared blocks: the paper's kinematic law with the OASMC
or the ASMC, or a block of your own (declared with :class:`wmr_control.Block`
or a :class:`~wmr_control.engine.declaration.BlockSpec`). :func:`controller_parts`
chooses them: the kinematic law when the dynamic block reads its outputs
(``v_d`` …), and the backward difference of the measured velocities when it
reads accelerations (``v_dot``: a board measures none). Every part is
discretised (:func:`~wmr_control.engine.discrete.discretize`, forward
Euler) and the same parts are

- the discrete blocks of the sampled loop (:mod:`wmr_control.loop.sampled`);
- one :class:`~wmr_control.engine.discrete.DiscreteProgram`
  (:func:`controller_program`), python-control's ``ct.nlsys(..., dt=Ts)``
  (:func:`discrete_controller`) and the C99 library (:func:`export_c`).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from pathlib import Path

import control as ct
import sympy as sm

from symbolic.wmr_model import WMRVariant
from wmr_control.core.names import current_choice
from wmr_control.engine.declaration import SAMPLE_TIME_KEY, BlockSpec
from wmr_control.engine.discrete import (
    DiscreteProgram,
    difference_spec,
    discrete_program,
    discrete_spec,
    discrete_system,
)

__all__ = [
    "CONTROLLERS",
    "MEASUREMENTS",
    "REFERENCE",
    "SDOT_MODES",
    "TORQUES",
    "c_controller",
    "c_source",
    "check_sample_time",
    "controller_parts",
    "controller_program",
    "discrete_controller",
    "dynamic_part",
    "export_c",
    "export_reference_c",
    "reference_c_source",
]

#: The built-in dynamic controllers (a declared block of your own works too).
CONTROLLERS = ("oasmc", "asmc")
#: How a board gets the OASMC's s': the backward difference of the measured
#: velocities (default) or the law's own first-order filter of s.
SDOT_MODES = ("measured", "filter")
#: What the controller reads of the robot at each sample.
MEASUREMENTS = ("x", "y", "psi", "v", "psidot")
#: The reference at the sample time.
REFERENCE = ("xr", "yr", "psir", "vr", "vr_dot", "psidot_r", "vr_ddot", "psidot_r_dot")
TORQUES = ("tau_R_cmd", "tau_L_cmd")
ACCELERATIONS = ("v_dot", "psidot_dot")

#: Meaning and unit of the paper's signals (C comments).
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


#: Shortest sample time (s): 1 MHz, far beyond any controller board.
MIN_SAMPLE_TIME = 1e-6


def check_sample_time(sample_time) -> float:
    """``sample_time`` as a float, or ValueError naming it and the range."""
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


def _check_choice(name, value, allowed) -> None:
    if value not in allowed:
        raise ValueError(f"{name} = {value!r} is invalid: allowed values are {allowed}")


def dynamic_part(
    controller="oasmc",
    *,
    variant=WMRVariant(),
    tracking: str = "feedforward",
    sdot: str = "measured",
    switching: str = "sat",
) -> tuple[str, BlockSpec]:
    """``(block name, spec)`` of the dynamic controller: ``"oasmc"`` (its
    ``s'`` from the measured accelerations, here their backward difference,
    or by its filter, ``sdot``), ``"asmc"``, a ``BlockSpec`` or a declared
    block (``.spec``)."""
    sdot = current_choice("sdot", sdot)
    _check_choice("sdot", sdot, SDOT_MODES)
    if isinstance(controller, str):
        _check_choice("controller", controller, CONTROLLERS)
        if controller == "oasmc":
            from wmr_control.blocks.composite import oasmc_spec

            return "oasmc", oasmc_spec(variant, tracking, sdot)
        from wmr_control.blocks.asmc import asmc_spec

        return "asmc", asmc_spec(variant, switching)
    if isinstance(controller, BlockSpec):
        return controller.name, controller
    spec = getattr(controller, "spec", None)
    if isinstance(spec, BlockSpec):
        return controller.name, spec
    raise TypeError(
        f"controller must be 'oasmc', 'asmc', a declared block or a BlockSpec, got "
        f"{type(controller).__name__} (a plain ct.nlsys has no declaration to sample or "
        "print as C: write it with wmr_control.Block)"
    )


def controller_parts(controller="oasmc", *, sdot: str = "measured", **options) -> list:
    """The controller's blocks, ``[(name, discrete spec)]`` (module doc):
    the kinematic law if the dynamic block reads its outputs, the dynamic
    block, the backward difference if it reads accelerations and ``sdot`` is
    ``"measured"``; every one discretised."""
    from wmr_control.blocks.kinematic import kinematic_spec

    sdot = current_choice("sdot", sdot)
    name, spec = dynamic_part(controller, sdot=sdot, **options)
    reads = set(spec.default.inputs)
    if not {"tau_R_cmd", "tau_L_cmd"} <= set(spec.default.outputs):
        raise ValueError(f"controller {name!r} must output tau_R_cmd and tau_L_cmd")
    kin = kinematic_spec()
    parts = []
    if reads & set(kin.default.outputs):
        parts.append(("kin", discrete_spec(kin)))
    parts.append((name, discrete_spec(spec)))
    if sdot == "measured" and reads & set(ACCELERATIONS):
        parts.append(("diff", difference_spec(("v", "psidot"))))
    return parts


def _externals(parts, choices) -> list[str]:
    provided = {o for (_, spec), c in zip(parts, choices) for o in spec.declaration(c).outputs}
    wanted = []
    for (_, spec), c in zip(parts, choices):
        wanted += [i for i in spec.declaration(c).inputs if i not in provided and i not in wanted]
    known = [*REFERENCE, *MEASUREMENTS]
    return [n for n in known if n in wanted] + [n for n in wanted if n not in known]


def controller_program(
    controller="oasmc",
    *,
    variant=WMRVariant(),
    tracking: str = "feedforward",
    sdot: str = "measured",
    switching: str = "sat",
    kin_saturation: str = "smooth",
    kin_derivative: str = "exact",
    params: Mapping | None = None,
) -> DiscreteProgram:
    """The controller (:func:`controller_parts`) as one discrete program.

    Parameters
    ----------
    controller : {"oasmc", "asmc"}, BlockSpec or declared block
    variant : WMRVariant or Robot
        The robot the built-in dynamic controllers believe in.
    tracking, sdot, switching : str
        OASMC and ASMC options (:func:`dynamic_part`).
    kin_saturation, kin_derivative : str
        Options of the kinematic law.
    params : dict, optional
        Option values of a block of your own (its ``choice`` parameters).

    Returns
    -------
    DiscreteProgram
        Inputs the reference and the measurements its blocks read (in the
        order of :data:`REFERENCE` and :data:`MEASUREMENTS`, then any other).
    """
    parts = controller_parts(
        controller, variant=variant, tracking=tracking, sdot=sdot, switching=switching
    )
    values = {"kin_saturation": kin_saturation, "kin_derivative": kin_derivative}
    values.update(params or {})
    choices = [spec.choices(values) for _, spec in parts]
    blocks = [(n, spec, c) for (n, spec), c in zip(parts, choices)]
    name = parts[-2 if parts[-1][0] == "diff" else -1][0]
    return discrete_program(blocks, external=_externals(parts, choices), name=f"wmr_{name}")


def _program(controller, options: dict) -> DiscreteProgram:
    kin = {k: options.pop(k) for k in ("kin_saturation", "kin_derivative") if k in options}
    return controller_program(controller, **options, **kin)


def discrete_controller(
    controller="oasmc",
    *,
    sample_time: float,
    params: Mapping | None = None,
    name: str | None = None,
    **options,
) -> ct.NonlinearIOSystem:
    """The robot's discrete controller as ``ct.nlsys(..., dt=sample_time)``.

    ``options`` are those of :func:`controller_program`; ``params``
    overrides any of its parameters by full key (options such as
    ``kin_saturation`` select the program). Inputs the program's; outputs
    every output of its blocks (``tau_R_cmd, tau_L_cmd`` among them); states
    ``<block>_<state>``.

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
    for key in ("kin_saturation", "kin_derivative"):
        if key in params:
            options[key] = params[key]
    dp = _program(controller, dict(options))
    return discrete_system(dp, check_sample_time(sample_time), params, name=name or "controller")


# -- the C library ------------------------------------------------------------------------


def _init_rule(expr, dp: DiscreteProgram):
    """How ``<prefix>_init`` sets a state from its declared initial value."""
    by_sym = {
        sym: key for (key, entry), sym in zip(dp.slots, dp.program.parameters) if entry is None
    }
    inputs = dict(zip(dp.program.state[len(dp.state_labels) :], dp.input_labels))
    if expr in by_sym:
        return ("param", by_sym[expr])
    if expr in inputs:
        return ("input", inputs[expr])
    if expr.is_number:
        return ("value", float(expr))
    return ("expr", expr)


def c_source(
    controller="oasmc",
    *,
    sample_time: float = 0.005,
    params: Mapping | None = None,
    **options,
) -> tuple[str, str, DiscreteProgram, str]:
    """``(header, source, program, prefix)`` of the C library of a controller
    (the paper's, or a declared block of your own)."""
    from wmr_control.engine.ccode import c_library

    dp = _program(controller, dict(options))
    ts = check_sample_time(sample_time)
    values = dp.defaults({**dict(params or {}), SAMPLE_TIME_KEY: ts})
    prefix = dp.name
    opts = {
        **{k: v for k, v in options.items() if isinstance(v, (str, numbers.Real))},
        **{key: value for _, spec, ch in dp.blocks for key, value in zip(spec.option_keys, ch)},
    }
    title = {"wmr_oasmc": "the OASMC", "wmr_asmc": "the ASMC"}.get(prefix, f"the {prefix} law")
    units = dict(SIGNAL_DOCS)
    for bname, spec, ch in dp.blocks:
        for state, unit in spec.declaration(ch).units.items():
            units[f"{bname}_{state}"] = unit
    notes = [
        f"The controller {title} of a differential-drive robot as run by wmr-control, one "
        f"sample per call of {prefix}_step. Generated for: "
        + ", ".join(f"{k} = {v}" for k, v in sorted(opts.items()))
        + ".",
        "Continuous laws advance by forward Euler, x[k+1] = x[k] + Ts x'(x[k], u[k]), Ts = "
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
        measurements=[n for n in dp.input_labels if n in MEASUREMENTS],
        reference=[n for n in dp.input_labels if n not in MEASUREMENTS],
        torques=TORQUES,
        defaults=values,
        init={label: _init_rule(e, dp) for label, e in dp.initial.items()},
        units=units,
        title=f"{title} trajectory-tracking controller of a differential-drive robot",
        notes=notes,
    )
    return header, source, dp, prefix


def export_c(
    controller="oasmc",
    out: str | Path = ".",
    *,
    sample_time: float = 0.005,
    params: Mapping | None = None,
    **options,
) -> tuple[Path, Path]:
    """Write ``<prefix>.h`` and ``.c`` of a controller into ``out`` (atomically).

    ``controller`` is ``"oasmc"``, ``"asmc"``, or a declared block of your
    own (:class:`wmr_control.Block`, a ``BlockSpec``, a declared ``nlsys``):
    its discretised program, printed as C99. ``sample_time`` (s) is the
    default of ``p->sample_time``; ``params`` change other defaults (by full
    key); ``options`` are those of :func:`controller_program`. Returns the
    two paths.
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


def c_controller(controller="oasmc", *, sample_time: float = 0.005, params=None, **options):
    """The C library of a controller compiled (once per content, verified,
    in the cache folder) and loaded: a :class:`wmr_control.engine.ccode.CController`."""
    from wmr_control.engine.c_build import build_c_library
    from wmr_control.engine.ccode import CController

    header, source, dp, prefix = c_source(
        controller, sample_time=sample_time, params=params, **options
    )
    library = build_c_library(prefix, header, source)
    return CController(
        library,
        dp,
        prefix,
        [n for n in dp.input_labels if n in MEASUREMENTS],
        [n for n in dp.input_labels if n not in MEASUREMENTS],
    )


def describe_c_status(dp: DiscreteProgram, status: int) -> tuple[str, str | None]:
    """``(message, signal)`` of a C step's status: a guard of the program
    (its message without the value, which C does not report) or a
    non-finite result."""
    if 0 < status <= len(dp.guards):
        g = dp.guards[status - 1]
        return g.message.replace(" = {value:.3g}", "").replace("{value:.3g}", "?"), g.signal
    labels = [*dp.output_labels, *dp.state_labels]
    i = -1 - status
    return "non-finite result", labels[i] if 0 <= i < len(labels) else None
