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

import control as ct
import sympy as sm

from symbolic.wmr_model import WMRVariant, friction_law, wmr_model
from wmr_control.core.parameters import Param, ParamSet
from wmr_control.engine.blocksystem import declared_block
from wmr_control.engine.declaration import (
    TIME,
    BlockSpec,
    Declaration,
    cached_factory,
    signal_symbols,
)

__all__ = [
    "STATE_NAMES",
    "INPUT_NAMES",
    "physical_parameters",
    "plant_parameters",
    "plant_spec",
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


def _physical(model, name: str) -> Param:
    """The parameter of a model symbol: Table 2 for the paper's robot and its
    variants, else the description's value, unit and meaning."""
    if isinstance(model.variant, WMRVariant) and model.description is None and name in PHYSICAL:
        return PHYSICAL[name]
    if name in PHYSICAL and getattr(model, "parameter_defaults", {}).get(name) in (
        None,
        PHYSICAL[name].default,
    ):
        return PHYSICAL[name]
    unit, doc = model.parameter_info.get(name, ("", f"{name} of the robot description"))
    kind = "nonnegative" if unit in ("kg", "kg m^2", "kg m²") else "real"
    return Param(name, float(model.parameter_defaults[name]), unit, doc, kind)


@cached_factory
def physical_parameters(description=WMRVariant()) -> ParamSet:
    """The robot's physical parameters (prefix ``plant_``: masses,
    inertias, geometry) for a robot description (a :class:`WMRVariant` or a
    :class:`symbolic.robot.Robot`), without the scenario's events."""
    model = wmr_model(description)
    return ParamSet("plant", [_physical(model, n) for n in model.parameters])


def plant_parameters(description=WMRVariant()) -> ParamSet:
    """The plant's parameters (prefix ``plant_``) for a robot description:
    :func:`physical_parameters` and the scenario's events."""
    return ParamSet("plant", list(physical_parameters(description).params) + list(SCENARIO_PARAMS))


def _declare(description, accelerations: bool, friction_mode: str) -> Declaration:
    model = wmr_model(description)
    pset = plant_parameters(description)
    P = pset.symbol
    t = TIME
    names = (*STATE_NAMES, *INPUT_NAMES)
    s = signal_symbols(names)
    rates = model.to_plain(model.pose_rates.col_join(model.accelerations))
    scaled = set(getattr(model, "mass_properties", ()) or MASS_PROPERTIES)
    off = sm.Piecewise((P("uncertainty_scale"), t >= P("uncertainty_time")), (1, True))
    bind = {
        sym: P(name) * off if name in scaled else P(name) for name, sym in model.parameters.items()
    }
    d1, fsym = friction_law()
    d1 = d1.xreplace(
        {
            fsym["v"]: s["v"],
            fsym["F_C"]: P("friction_FC"),
            fsym["B"]: P("friction_B"),
            fsym["v_eps"]: P("friction_v_eps"),
        }
    )
    acting = sm.Piecewise((d1, t >= P("friction_time")), (0, True))
    loads = model.inputs
    bind[loads["tau_R"]] = s["tau_R"]
    bind[loads["tau_L"]] = s["tau_L"]
    bind[loads["F_f"]] = acting if friction_mode == "force" else sm.S.Zero
    bind[loads["tau_f"]] = acting if friction_mode == "wheel_torque" else sm.S.Zero
    for other in set(loads) - {"tau_R", "tau_L", "F_f", "tau_f"}:
        bind[loads[other]] = sm.S.Zero
    bind.update(zip(model.state_symbols(), (s[n] for n in STATE_NAMES)))
    rate_exprs = [e.xreplace(bind) for e in rates]
    outputs = [s[n] for n in STATE_NAMES]
    out_names = list(STATE_NAMES)
    if accelerations:
        outputs += rate_exprs[3:5]
        out_names += list(ACCELERATION_NAMES)
    return Declaration(
        "plant",
        inputs=INPUT_NAMES,
        states=STATE_NAMES,
        outputs=out_names,
        output_exprs=outputs,
        rate_exprs=rate_exprs,
        symbols=s,
        params=pset,
        switching_times=("plant_uncertainty_time", "plant_friction_time"),
        equations="(43)-(46)",
    )


@cached_factory
def plant_spec(description=WMRVariant(), accelerations: bool = False) -> BlockSpec:
    """The declared robot (option ``plant_friction_mode``)."""
    if not isinstance(description, WMRVariant) and type(description).__name__ != "Robot":
        raise TypeError(f"variant must be a WMRVariant or a Robot, got {description!r}")
    return BlockSpec(
        "plant",
        plant_parameters(description),
        lambda friction_mode: _declare(description, accelerations, friction_mode),
        key=("plant", description, bool(accelerations)),
    )


def wmr_plant(
    params: dict | None = None,
    *,
    variant=WMRVariant(),
    robot=None,
    accelerations: bool = False,
    name: str = "plant",
) -> ct.NonlinearIOSystem:
    """The wheeled mobile robot as a python-control block.

    Parameters
    ----------
    params : dict, optional
        Overrides of the defaults, by prefixed key (``plant_M``) or bare name
        (``M``). Defaults: Table 2 (or the description's values), and no
        events (``plant_uncertainty_time`` and ``plant_friction_time`` are
        ``inf``; the paper's scenarios set them to 5 s and 8 s). See
        :func:`plant_parameters`.
    variant : WMRVariant, optional
        Physics options of the paper's robot (payload, caster, wheel
        diametral inertia, unequal radii).
    robot : symbolic.robot.Robot, optional
        Any differential-drive robot description (Python or URDF,
        :func:`symbolic.urdf.load_urdf`); replaces ``variant``.
    accelerations : bool, optional
        Also output the accelerations ``v_dot`` (m/s^2) and ``psidot_dot``
        (rad/s^2), an ideal accelerometer. They depend on the torques
        (feed-through); off by default.
    name : str, optional
        The block's name, ``"plant"`` by default (its parameter prefix).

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
    description = variant if robot is None else robot
    if not isinstance(description, WMRVariant) and type(description).__name__ != "Robot":
        raise TypeError(f"variant must be a WMRVariant (robot= a Robot), got {description!r}")
    return declared_block(plant_spec(description, bool(accelerations)), params, name=name)
