"""Actuator saturation block, ``|tau_R|, |tau_L| <= tau_max`` (Section 3.3),
declared from :func:`symbolic.actuator.saturation`."""

from __future__ import annotations

import control as ct

from symbolic.actuator import saturation
from wmr_control.core.parameters import Param, ParamSet
from wmr_control.engine.blocksystem import declared_block
from wmr_control.engine.declaration import BlockSpec, Declaration, cached_factory, signal_symbols

__all__ = ["ACTUATOR_PARAMS", "actuator_saturation", "actuator_spec"]

ACTUATOR_PARAMS = ParamSet(
    "act", [Param("tau_max", 15.0, "N m", "wheel torque limit, Section 3.3")]
)
INPUTS = ("tau_R_cmd", "tau_L_cmd")
OUTPUTS = ("tau_R", "tau_L")


def _declare() -> Declaration:
    exprs, (tr, tl, tmax) = saturation()
    s = signal_symbols(INPUTS)
    bind = {tr: s["tau_R_cmd"], tl: s["tau_L_cmd"], tmax: ACTUATOR_PARAMS.symbol("tau_max")}
    return Declaration(
        "act",
        inputs=INPUTS,
        outputs=OUTPUTS,
        output_exprs=[e.xreplace(bind) for e in exprs],
        symbols=s,
        params=ACTUATOR_PARAMS,
        equations="Section 3.3",
    )


@cached_factory
def actuator_spec() -> BlockSpec:
    """The declared saturation block."""
    return BlockSpec("act", ACTUATOR_PARAMS, _declare, key=("actuator",))


def actuator_saturation(params: dict | None = None, *, name: str = "act") -> ct.NonlinearIOSystem:
    """Static saturation of the commanded wheel torques.

    Inputs ``tau_R_cmd, tau_L_cmd``; outputs ``tau_R, tau_L`` (N m); parameter
    ``act_tau_max`` (N m, 15 by default).

    Examples
    --------
    >>> sat = actuator_saturation()
    >>> [float(v) for v in sat.output(0, [], [20.0, -3.0])]
    [15.0, -3.0]
    """
    return declared_block(actuator_spec(), params, name=name)
