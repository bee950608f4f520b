"""The kinematic adaptive sliding-mode controller, eqs (57)–(60) with (21).

The law is generated from :func:`symbolic.kinematic_smc.kinematic_law`. The
block's states are the adaptive gains ``K1, K2``; its outputs are the desired
velocities ``v_d, psidot_d`` (the paper's u1, u2) and their exact time
derivatives ``v_d_dot, psidot_d_dot`` (chain rule along the error dynamics
(54)–(56) with the robot's actual velocities), which the dynamic controller
needs as ``x_d'``.

The denominator of (60), ``1 + vr q1 / (1 + (q2 vr)^2)``, vanishes when
``vr q1 = -(1 + (q2 vr)^2)``; the block raises :class:`SimulationError` (with
the time) when its magnitude falls below ``kin_min_denominator`` rather than
divide by nearly zero: a guard of the block's declaration, checked before
anything divides by it.
"""

from __future__ import annotations

import control as ct
import sympy as sm

from symbolic.kinematic_smc import kinematic_law
from wmr_control.core.parameters import Param, ParamSet
from wmr_control.engine.blocksystem import declared_block
from wmr_control.engine.declaration import (
    BlockSpec,
    Declaration,
    Guard,
    cached_factory,
    signal_symbols,
)

__all__ = ["KINEMATIC_PARAMS", "kinematic_controller", "kinematic_spec"]

KINEMATIC_INPUTS = (
    "xr",
    "yr",
    "psir",
    "vr",
    "vr_dot",
    "psidot_r",
    "vr_ddot",
    "psidot_r_dot",
    "x",
    "y",
    "psi",
    "v",
    "psidot",
)
KINEMATIC_OUTPUTS = (
    "q1",
    "q2",
    "q3",
    "v_d",
    "psidot_d",
    "v_d_dot",
    "psidot_d_dot",
    "s1",
    "s2",
    "K1",
    "K2",
)

KINEMATIC_PARAMS = ParamSet(
    "kin",
    [
        Param(
            "phi", 0.05, "m or rad", "boundary-layer width of sat(s/phi) replacing sgn (Remark 1)"
        ),
        Param("Xi", 0.5, "1/s", "adaptation rate Xi of (21) for K1, K2 (the paper's (70) value)"),
        Param("sigma", 0.8, "m/s or rad/s", "floor and floor rate sigma of (21) for K1, K2"),
        Param(
            "varsigma", 0.08, "m or rad", "threshold varsigma of (21): K grows while |s| > varsigma"
        ),
        Param(
            "width", 0.02, "m or rad", "width of sat((|s|-varsigma)/width) replacing sgn in (21)"
        ),
        Param(
            "band",
            0.01,
            "m/s or rad/s",
            "band above sigma over which (21)'s floor switch is blended",
        ),
        Param("min_denominator", 1e-3, "-", "smallest |1 + vr q1/(1+(q2 vr)^2)| of (60) accepted"),
        Param(
            "derivative",
            "exact",
            "-",
            "x_d' for the dynamic loop: exact chain rule, or zero",
            "choice",
            ("exact", "none"),
        ),
        Param(
            "saturation",
            "smooth",
            "-",
            "sgn replaced by the C1 saturation (continuous x_d') or the plain sat",
            "choice",
            ("smooth", "linear"),
        ),
    ],
)


LAW_PARAMS = ("phi", "Xi", "sigma", "varsigma", "width", "band")


def _declare(saturation: str, derivative: str) -> Declaration:
    law = kinematic_law(saturation)
    s = signal_symbols((*KINEMATIC_INPUTS, "K1", "K2"))
    P = KINEMATIC_PARAMS.symbol
    bind = dict(
        zip(
            law["pose_args"],
            (
                *(s[n] for n in KINEMATIC_INPUTS),
                s["K1"],
                s["K2"],
                *(P(n) for n in LAW_PARAMS),
            ),
        )
    )
    out = [e.xreplace(bind) for e in law["pose_outputs"]]
    rates = [e.xreplace(bind) for e in law["pose_gain_rates"]]
    d60 = sm.Symbol("D60", real=True)
    exprs = list(out[:9])
    if derivative == "none":
        exprs[5] = exprs[6] = sm.S.Zero
    return Declaration(
        "kin",
        inputs=KINEMATIC_INPUTS,
        states=("K1", "K2"),
        outputs=KINEMATIC_OUTPUTS,
        output_exprs=[*exprs, s["K1"], s["K2"]],
        rate_exprs=rates,
        # The gains start at their floor sigma: no prior knowledge of the bounds.
        initial_exprs=(P("sigma"), P("sigma")),
        roles={"K1": "gain", "K2": "gain"},
        units={"K1": "m/s", "K2": "rad/s"},
        symbols=s,
        params=KINEMATIC_PARAMS,
        internals=((d60, out[9]),),
        guards=(
            Guard(
                sm.Abs(d60) - P("min_denominator"),
                "kinematic law (60): denominator 1 + vr q1/(1 + (q2 vr)^2) = {value:.3g} "
                "(|.| < kin_min_denominator)",
                "psidot_d",
                d60,
            ),
        ),
        equations="(57)-(60), (21)",
    )


@cached_factory
def kinematic_spec() -> BlockSpec:
    """The declared kinematic controller (options ``kin_saturation``,
    ``kin_derivative``)."""
    return BlockSpec("kin", KINEMATIC_PARAMS, _declare, key=("kinematic",))


def kinematic_controller(params: dict | None = None, *, name: str = "kin") -> ct.NonlinearIOSystem:
    """The kinematic adaptive SMC, with the posture error (47)–(48) in front.

    Parameters
    ----------
    params : dict, optional
        Overrides of :data:`KINEMATIC_PARAMS` (keys ``kin_*`` or bare names).
    name : str, optional

    Returns
    -------
    NonlinearIOSystem
        Inputs: the reference ``xr, yr, psir, vr, vr_dot, psidot_r, vr_ddot,
        psidot_r_dot`` and the robot's ``x, y, psi, v, psidot``; states ``K1,
        K2``; outputs ``q1, q2, q3`` (the posture error, the same function as
        :func:`wmr_control.blocks.reference.posture_error_block`), ``v_d``
        (m/s), ``psidot_d`` (rad/s), ``v_d_dot``, ``psidot_d_dot``, ``s1``,
        ``s2``, ``K1``, ``K2``. Start the gains at ``kin_sigma`` (the floor
        of (21)) unless you know better.

    Examples
    --------
    On the reference (zero error) the desired velocities are the reference's:

    >>> kin = kinematic_controller()
    >>> ref = [0.0, 0.0, 0.0, 1.2, 0.0, 0.3, 0.0, 0.0]
    >>> y = kin.output(0, [0.8, 0.8], ref + [0.0, 0.0, 0.0, 1.2, 0.3])
    >>> [round(float(v), 6) for v in y[3:5]]
    [1.2, 0.3]
    """
    return declared_block(kinematic_spec(), params, name=name)
