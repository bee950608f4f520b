"""Actuator saturation block, ``|tau_R|, |tau_L| <= tau_max`` (Section 3.3)."""

from __future__ import annotations

from functools import cache

import control as ct

from symbolic.actuator import saturation
from symbolic.codegen import generate
from wmr_control.core.parameters import Param, ParamSet

__all__ = ["ACTUATOR_PARAMS", "actuator_saturation"]

ACTUATOR_PARAMS = ParamSet(
    "act", [Param("tau_max", 15.0, "N m", "wheel torque limit, Section 3.3")]
)


@cache
def _saturation_function():
    exprs, args = saturation()
    return generate("saturation", exprs, args)


def actuator_saturation(
    params: dict | None = None, *, name: str = "actuator"
) -> ct.NonlinearIOSystem:
    """Static saturation of the commanded wheel torques.

    Inputs ``tau_R_cmd, tau_L_cmd``; outputs ``tau_R, tau_L`` (N m); parameter
    ``act_tau_max`` (N m, 15 by default).

    Examples
    --------
    >>> sat = actuator_saturation()
    >>> [float(v) for v in sat.output(0, [], [20.0, -3.0])]
    [15.0, -3.0]
    """
    defaults = ACTUATOR_PARAMS.defaults(params)
    resolve = ACTUATOR_PARAMS.resolver()
    fn = _saturation_function().scalar

    def output(time, x, u, params):
        return fn(float(u[0]), float(u[1]), resolve(params)["tau_max"])

    return ct.nlsys(
        None,
        output,
        inputs=["tau_R_cmd", "tau_L_cmd"],
        outputs=["tau_R", "tau_L"],
        name=name,
        params=defaults,
    )
