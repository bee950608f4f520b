"""The adaptive sliding-mode baseline (ASMC) as a block; law in
:mod:`symbolic.asmc_law`.

The same signals as the OASMC (inputs ``v, psidot, v_d, psidot_d, v_d_dot,
psidot_d_dot``; outputs ``tau_R_cmd, tau_L_cmd``), so the two swap in the loop.
"""

from __future__ import annotations

from functools import cache

import control as ct
import numpy as np

from symbolic.asmc_law import SWITCHING_MODES, asmc_law
from symbolic.codegen import generate
from symbolic.wmr_model import WMRVariant, velocity_dynamics, wmr_model
from wmr_control.blocks.composite import WMR_ALLOCATION
from wmr_control.blocks.plant import PHYSICAL
from wmr_control.core.parameters import LastCall, Param, ParamSet, by_params

__all__ = ["ASMC_PARAMS", "wmr_asmc"]

ASMC_PARAMS = ParamSet(
    "asmc",
    [
        Param(
            "k", 2.0, "1/s", "linear reaching rate (the OASMC's delta, for a like-for-like test)"
        ),
        Param("phi", 0.05, "m/s or rad/s", "boundary layer of sat(s/phi) (switching='sat')"),
        Param("Xi", 0.5, "1/s", "adaptation rate of K_i, eq (21)"),
        Param("sigma", 0.8, "m/s^2 or rad/s^2", "floor (and floor rate) of K_i, eq (21)"),
        Param(
            "varsigma", 0.08, "m/s or rad/s", "threshold of (21): K_i grows while |s_i| > varsigma"
        ),
        Param(
            "width",
            0.02,
            "m/s or rad/s",
            "width of sat((|s|-varsigma)/width) replacing sgn in (21)",
        ),
        Param(
            "band", 0.01, "m/s^2 or rad/s^2", "band above sigma over which (21)'s floor is blended"
        ),
    ],
)


@cache
def _asmc_function(variant: WMRVariant, switching: str):
    f, h, x = velocity_dynamics(wmr_model(variant))
    law = asmc_law(f, h, x, switching=switching)
    return generate("asmc", list(law["outputs"]) + list(law["rates"]), law["args"]), law["model"]


def wmr_asmc(
    params: dict | None = None,
    *,
    variant: WMRVariant = WMRVariant(),
    switching: str = "sat",
    name: str = "asmc",
) -> ct.NonlinearIOSystem:
    """The ASMC baseline for the robot's velocity loop.

    Parameters
    ----------
    params : dict, optional
        Overrides of :data:`ASMC_PARAMS` (``asmc_*``) and of the nominal model
        (``nominal_*``, Table 2 by default; shared with the OASMC).
    variant : WMRVariant, optional
        The robot the controller believes in.
    switching : {"sat", "sgn"}
        Boundary layer (default) or true ``sgn``; simulate ``"sgn"`` on a fixed
        step (:func:`wmr_control.loop.simulate.simulate` with ``method="rk4"``).
    name : str

    Returns
    -------
    NonlinearIOSystem
        Inputs ``v, psidot, v_d, psidot_d, v_d_dot, psidot_d_dot``; states
        ``K_v, K_psidot`` (start at ``asmc_sigma``); outputs ``tau_R_cmd,
        tau_L_cmd`` (N m), ``U1, U2``, ``s_v, s_psidot``, ``K_v, K_psidot``.

    Examples
    --------
    >>> ctrl = wmr_asmc()
    >>> [round(float(v), 4) for v in ctrl.output(0, [0.8, 0.8], [1, 0, 1, 0, 0, 0])[:2]]
    [0.0, 0.0]
    """
    if switching not in SWITCHING_MODES:
        raise ValueError(
            f"switching = {switching!r} is invalid: allowed values are {SWITCHING_MODES}"
        )
    gen, model_syms = _asmc_function(variant, switching)
    fn = gen.scalar
    nominal = ParamSet("nominal", [PHYSICAL[s.name] for s in model_syms])
    params = dict(params or {})
    nominal_overrides = {k: params.pop(k) for k in list(params) if k.startswith("nominal_")}
    defaults = {**ASMC_PARAMS.defaults(params), **nominal.defaults(nominal_overrides)}
    design_resolve, model_resolve = ASMC_PARAMS.resolver(), nominal.resolver()
    allocation = np.asarray(WMR_ALLOCATION)
    names = ("k", "phi", "Xi", "sigma", "varsigma", "width", "band")

    def law_arguments(params):
        p, mp = design_resolve(params), model_resolve(params)
        return (*(p[k] for k in names), *(mp[s.name] for s in model_syms))

    tail = by_params(law_arguments)
    last = LastCall()

    def evaluate(xs, us, params):
        key = (*xs, *us)
        hit = last.get(key, params)
        if hit is not None:
            return hit
        return last.put(key, params, fn(*us, *xs, *tail(params)))

    def output(time, x, u, params):
        xs = x.tolist()
        out = evaluate(xs, u.tolist(), params)
        tau = (allocation @ np.asarray(out[:2])).tolist()
        return [*tau, *out[:4], *xs]

    def rates(time, x, u, params):
        return evaluate(x.tolist(), u.tolist(), params)[4:6]

    return ct.nlsys(
        rates,
        output,
        inputs=["v", "psidot", "v_d", "psidot_d", "v_d_dot", "psidot_d_dot"],
        outputs=["tau_R_cmd", "tau_L_cmd", "U1", "U2", "s_v", "s_psidot", "K_v", "K_psidot"],
        states=["K_v", "K_psidot"],
        name=name,
        params=defaults,
    )
