"""The robot as a ``control.NonlinearIOSystem`` (eqs (43)–(46), Section 3.3).

The right-hand side is generated from the Gibbs–Appell model of
:mod:`symbolic.wmr_model`; nothing here restates an equation of motion.

The plant is just the robot: by default nothing happens to it over time.
The two events of the paper's Section 3.3 are parameters of the block, off by
default (their times are ``inf``, "never"); the paper's scenarios
(:data:`wmr_control.loop.scenarios.SCENARIOS`, used by ``run_scenario``,
``closed_loop("sim1")`` and ``reproduce``) switch them on at 5 s and 8 s:

- from ``plant_uncertainty_time`` (s) the mass properties ``M``, ``I``, ``I_w``
  (and ``I_wd``) are multiplied by ``plant_uncertainty_scale`` (the paper's
  "25 % uncertainty"; its sign is an open point, the scale is 1.25 = +25 %);
- from ``plant_friction_time`` (s) the friction of eq (68),
  ``d1 = F_C sgn(v) + B v``, acts either as a resisting torque d1 in N m on
  each wheel (``plant_friction_mode = "wheel_torque"``, the default), as a
  force d1 in N at O (``"force"``, the paper's words), or not at all
  (``"none"``). The default is the reading that reproduces the magnitude of
  the paper's Table 3 torque integrals (within 20 %, against 20–100 times too
  small for the force reading; ``docs/design.md``).

The magnitudes (``uncertainty_scale``, ``friction_FC``, ``friction_B``) default
to the paper's values, so setting a time alone switches on the paper's event.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import control as ct
import numpy as np

from symbolic.codegen import GeneratedFunction, generate
from symbolic.wmr_model import WMRVariant, friction_law, wmr_model
from wmr_control.core.parameters import LastCall, Param, ParamSet, by_params

__all__ = [
    "STATE_NAMES",
    "INPUT_NAMES",
    "plant_parameters",
    "plant_functions",
    "wmr_plant",
]

STATE_NAMES = ("x", "y", "psi", "v", "psidot")
INPUT_NAMES = ("tau_R", "tau_L")
ACCELERATION_NAMES = ("v_dot", "psidot_dot")

#: Table 2 of the paper, and the physical meaning of every model symbol.
PHYSICAL = {
    "l": Param("l", 0.065, "m", "distance from O (axle midpoint) ahead to G, Table 2", "real"),
    "d": Param("d", 0.145, "m", "half the distance between the wheels, Table 2"),
    "r": Param("r", 0.08, "m", "wheel radius, Table 2"),
    "M": Param("M", 6.64, "kg", "total mass MTot, Table 2"),
    "I": Param("I", 0.06363, "kg m^2", "yaw inertia ITot about G, Table 2"),
    "I_w": Param("I_w", 0.0008, "kg m^2", "each wheel's inertia about its axle, Table 2"),
    "I_wd": Param(
        "I_wd", 0.0004, "kg m^2", "each wheel's inertia about a diameter (variant)", "nonnegative"
    ),
    "m_p": Param("m_p", 1.0, "kg", "payload point mass (variant)", "nonnegative"),
    "p_x": Param("p_x", 0.10, "m", "payload position ahead of O (variant)", "real"),
    "p_y": Param("p_y", 0.05, "m", "payload position left of O (variant)", "real"),
    "m_c": Param("m_c", 0.3, "kg", "caster point mass (variant)", "nonnegative"),
    "c_x": Param("c_x", -0.15, "m", "caster position ahead of O (variant)", "real"),
    "c_y": Param("c_y", 0.0, "m", "caster position left of O (variant)", "real"),
    "r_R": Param("r_R", 0.08, "m", "right wheel radius (variant)"),
    "r_L": Param("r_L", 0.079, "m", "left wheel radius (variant)"),
}

#: Symbols scaled by the mass-property uncertainty of Section 3.3.
MASS_PROPERTIES = ("M", "I", "I_w", "I_wd")


class EventTime(Param):
    """A switching time (s): ``>= 0``, or ``inf`` for an event that never happens."""

    def check(self, key: str, value):
        try:
            out = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{key} = {value!r} is invalid: must be a real number") from None
        if math.isnan(out) or out < 0:
            raise ValueError(f"{key} = {value!r} is invalid: must be >= 0 (s) or inf (never)")
        return out


#: Time-varying parts of Section 3.3: off by default (times ``inf``); the
#: paper's scenarios set the times (``wmr_control.loop.scenarios``).
SCENARIO_PARAMS = (
    EventTime(
        "uncertainty_time",
        math.inf,
        "s",
        "time from which the mass properties are off (inf: never; sim1/sim2: 5), Sec. 3.3",
    ),
    Param(
        "uncertainty_scale", 1.25, "-", "factor on M, I, I_w from then on (1.25 = +25 %)", "scale"
    ),
    EventTime(
        "friction_time",
        math.inf,
        "s",
        "time from which the friction (68) acts (inf: never; sim1/sim2: 8), Sec. 3.3",
    ),
    Param("friction_FC", 1.5, "N or N m", "Coulomb friction F_C of eq (68)", "nonnegative"),
    Param("friction_B", 0.8, "N s/m or N m s/m", "viscous coefficient B of eq (68)", "nonnegative"),
    Param("friction_v_eps", 1e-3, "m/s", "width of sat(v/v_eps) replacing sgn(v) in (68)"),
    Param(
        "friction_mode",
        "wheel_torque",
        "-",
        "how d1 acts: torque on each wheel (default), force at O, or none",
        "choice",
        ("force", "wheel_torque", "none"),
    ),
)


def plant_parameters(variant: WMRVariant = WMRVariant()) -> ParamSet:
    """The plant's parameters (prefix ``plant_``) for a variant."""
    names = list(wmr_model(variant).parameters)
    return ParamSet("plant", [PHYSICAL[n] for n in names] + list(SCENARIO_PARAMS))


@dataclass(frozen=True)
class PlantFunctions:
    """Generated numeric functions of one robot variant.

    Attributes
    ----------
    rhs : GeneratedFunction
        ``(x, y, psi, v, psidot, tau_R, tau_L, F_f, tau_f, *parameters)`` to
        ``[x', y', psi', v', psidot']``.
    friction : GeneratedFunction
        ``(v, F_C, B, v_eps)`` to ``d1`` of eq (68).
    parameter_names : tuple of str
        The order of the physical parameters in ``rhs``.
    """

    rhs: GeneratedFunction
    friction: GeneratedFunction
    parameter_names: tuple


def plant_functions(variant: WMRVariant = WMRVariant()) -> PlantFunctions:
    """Generate (once per process and variant) the plant's numeric functions."""
    if not isinstance(variant, WMRVariant):
        raise TypeError(f"variant must be a WMRVariant, got {variant!r}")
    return _generate_plant(variant)


@cache
def _generate_plant(variant: WMRVariant) -> PlantFunctions:
    model = wmr_model(variant)
    rates = model.to_plain(model.pose_rates.col_join(model.accelerations))
    names = tuple(model.parameters)
    args = (
        *model.state_symbols(),
        *(model.inputs[k] for k in ("tau_R", "tau_L", "F_f", "tau_f")),
        *(model.parameters[n] for n in names),
    )
    rhs = generate("wmr_rhs", rates, args)
    d1, sym = friction_law()
    friction = generate("friction_d1", [d1], [sym[k] for k in ("v", "F_C", "B", "v_eps")])
    return PlantFunctions(rhs, friction, names)


def wmr_plant(
    params: dict | None = None,
    *,
    variant: WMRVariant = WMRVariant(),
    accelerations: bool = False,
    name: str = "wmr",
) -> ct.NonlinearIOSystem:
    """The wheeled mobile robot as a python-control block.

    Parameters
    ----------
    params : dict, optional
        Overrides of the defaults, by prefixed key (``plant_M``) or bare name
        (``M``). Defaults: Table 2, and no events (``plant_uncertainty_time``
        and ``plant_friction_time`` are ``inf``; the paper's scenarios set them
        to 5 s and 8 s). See :func:`plant_parameters`.
    variant : WMRVariant, optional
        Physics options (payload, caster, wheel diametral inertia, unequal radii).
    accelerations : bool, optional
        Also output the accelerations ``v_dot`` (m/s^2) and ``psidot_dot``
        (rad/s^2), an ideal accelerometer. They depend on the torques
        (feed-through); off by default.
    name : str, optional
        The block's name, ``"wmr"`` by default.

    Returns
    -------
    NonlinearIOSystem
        States and outputs ``x, y`` (m), ``psi`` (rad), ``v`` (m/s),
        ``psidot`` (rad/s); inputs ``tau_R, tau_L`` (N m).

    Examples
    --------
    >>> plant = wmr_plant()
    >>> [round(float(v), 4) for v in plant.dynamics(0.0, [0, 0, 0, 1.0, 0], [1.0, 1.0])]
    [1.0, 0.0, 0.0, 3.6284, 0.0]
    """
    if not isinstance(variant, WMRVariant):
        raise TypeError(f"variant must be a WMRVariant, got {variant!r}")
    pset = plant_parameters(variant)
    defaults = pset.defaults(params)
    fns = plant_functions(variant)
    rhs_fn, friction_fn = fns.rhs.scalar, fns.friction.scalar
    names = fns.parameter_names
    scaled = [n in MASS_PROPERTIES for n in names]

    def prepare(values: dict):
        base = [values[n] for n in names]
        off = [v * values["uncertainty_scale"] if s else v for v, s in zip(base, scaled)]
        return (
            base,
            off,
            values["uncertainty_time"],
            values["friction_time"],
            values["friction_mode"],
            values["friction_FC"],
            values["friction_B"],
            values["friction_v_eps"],
        )

    resolve = pset.resolver()
    prepared = by_params(lambda params: prepare(resolve(params)))

    def rates(t: float, x, u, params: dict) -> list:
        if len(x) != 5:
            raise ValueError(
                f"x: the state of {name!r} has 5 entries {STATE_NAMES}, got shape {np.shape(x)}"
            )
        if len(u) != 2:
            raise ValueError(
                f"u: the input of {name!r} has 2 entries {INPUT_NAMES}, got shape {np.shape(u)}"
            )
        base, off, t_unc, t_fric, mode, f_c, b, v_eps = prepared(params)
        xs = x.tolist() if hasattr(x, "tolist") else list(x)
        if not all(map(math.isfinite, xs)):
            bad = [n for n, v in zip(STATE_NAMES, xs) if not math.isfinite(v)]
            raise ValueError(f"x: the state of {name!r} must be finite; NaN or inf in {bad}")
        f_f = tau_f = 0.0
        if t >= t_fric and mode != "none":
            d1 = friction_fn(xs[3], f_c, b, v_eps)[0]
            if mode == "force":
                f_f = d1
            else:
                tau_f = d1
        p = off if t >= t_unc else base
        return rhs_fn(*xs, float(u[0]), float(u[1]), f_f, tau_f, *p)

    outputs = list(STATE_NAMES)
    outfcn = None
    if accelerations:
        outputs += list(ACCELERATION_NAMES)

        last = LastCall()

        def outfcn(t, x, u, params):
            key = (t, *x.tolist(), *u.tolist())
            hit = last.get(key, params)
            if hit is not None:
                return hit
            r = rates(t, x, u, params)
            return last.put(key, params, [*key[1:6], r[3], r[4]])

    sys = ct.nlsys(
        rates,
        outfcn,
        inputs=list(INPUT_NAMES),
        outputs=outputs,
        states=list(STATE_NAMES),
        name=name,
        params=defaults,
    )
    # Only the accelerations depend on the torques (for sorted interconnection).
    sys.feedthrough_outputs = ACCELERATION_NAMES if accelerations else ()
    return sys
