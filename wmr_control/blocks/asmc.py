"""The adaptive sliding-mode baseline (ASMC) as a block; law in
:mod:`symbolic.asmc_law`.

The same signals as the OASMC (inputs ``v, psidot, v_d, psidot_d, v_d_dot,
psidot_d_dot``; outputs ``tau_R_cmd, tau_L_cmd``), so the two swap in the loop.
"""

from __future__ import annotations

import control as ct
import sympy as sm

from symbolic.asmc_law import SWITCHING_MODES, asmc_law
from symbolic.staging import ModelStage, placeholders
from symbolic.wmr_model import WMRVariant, torque_allocation, velocity_dynamics, wmr_model
from wmr_control.blocks.plant import plant_parameters
from wmr_control.core.parameters import Param, ParamSet
from wmr_control.engine.blocksystem import declared_block
from wmr_control.engine.declaration import BlockSpec, Declaration, cached_factory, signal_symbols

__all__ = [
    "ASMC_PARAMS",
    "asmc_parameters",
    "asmc_spec",
    "nominal_parameters",
    "nominal_symbols",
    "wmr_asmc",
]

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


LAW_PARAMS = ("k", "phi", "Xi", "sigma", "varsigma", "width", "band")
INPUTS = ("v", "psidot", "v_d", "psidot_d", "v_d_dot", "psidot_d_dot")
OUTPUTS = ("tau_R_cmd", "tau_L_cmd", "U1", "U2", "s_v", "s_psidot", "K_v", "K_psidot")


def _declare(description, switching: str) -> Declaration:
    f, h, xv = velocity_dynamics(wmr_model(description))
    n, m = h.shape
    F, H = placeholders(xv, n, m, f, h)
    law = asmc_law(F, H, xv, switching=switching)
    pset = asmc_parameters(description)
    P = pset.symbol
    s = signal_symbols((*INPUTS, "K_v", "K_psidot"))
    model = ModelStage(
        f,
        h,
        xv,
        F,
        H,
        name="nominal model (64)-(67)",
        bind={
            **{sym: P(f"nominal_{sym.name}") for sym in nominal_symbols(f, h, xv)},
            xv[0]: s["v"],
            xv[1]: s["psidot"],
        },
    )
    args = law["args"]
    bind = dict(zip(args[:8], (s[k] for k in (*INPUTS, "K_v", "K_psidot"))))
    bind.update(zip(args[8:15], (P(k) for k in LAW_PARAMS)))
    outs = [model.unstage(e, bind) for e in law["outputs"]]
    rates = [model.unstage(e, bind) for e in law["rates"]]
    U = [sm.Symbol("U1", real=True), sm.Symbol("U2", real=True)]
    tau = torque_allocation()[0] * sm.Matrix(U)
    return Declaration(
        "asmc",
        inputs=INPUTS,
        states=("K_v", "K_psidot"),
        outputs=OUTPUTS,
        output_exprs=[*tau, *U, outs[2], outs[3], s["K_v"], s["K_psidot"]],
        rate_exprs=rates,
        initial_exprs=(P("sigma"), P("sigma")),
        roles={"K_v": "gain", "K_psidot": "gain"},
        units={"K_v": "m/s^2", "K_psidot": "rad/s^2"},
        symbols=s,
        params=pset,
        internals=(*zip(model.stage.targets, model.stage.exprs), *zip(U, outs[:2])),
        equations="(ASMC, (21))",
    )


def nominal_symbols(f, h, x) -> list:
    """The nominal model's parameters: every free symbol of ``f`` and ``h``
    other than the state, sorted by name."""
    return sorted((f.free_symbols | h.free_symbols) - set(x), key=lambda s: s.name)


@cached_factory
def nominal_parameters(description=WMRVariant()) -> ParamSet:
    """The controllers' nominal model parameters (prefix ``nominal_``):
    Table 2 (or the description's values) for every parameter of eqs (64)-(67)."""
    f, h, x = velocity_dynamics(wmr_model(description))
    plant = plant_parameters(description)
    return ParamSet("nominal", [plant.param(s.name) for s in nominal_symbols(f, h, x)])


@cached_factory
def asmc_parameters(description=WMRVariant()) -> ParamSet:
    """The ASMC's design parameters and its nominal model's."""
    return ParamSet.union(ASMC_PARAMS, nominal_parameters(description))


@cached_factory
def asmc_spec(description=WMRVariant(), switching: str = "sat") -> BlockSpec:
    """The declared ASMC for the robot ``description`` believes in."""
    if switching not in SWITCHING_MODES:
        raise ValueError(
            f"switching = {switching!r} is invalid: allowed values are {SWITCHING_MODES}"
        )
    return BlockSpec(
        "asmc",
        asmc_parameters(description),
        lambda: _declare(description, switching),
        key=("asmc", description, switching),
    )


def wmr_asmc(
    params: dict | None = None,
    *,
    variant=WMRVariant(),
    robot=None,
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
    robot : symbolic.robot.Robot, optional
        A robot description it believes in instead (replaces ``variant``).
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
    description = variant if robot is None else robot
    return declared_block(asmc_spec(description, switching), params, name=name)
