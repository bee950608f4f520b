"""The wheel angles a robot's encoders read, and the geometry that inverts them.

The rolling constraints of the robot's model (its kinematic differential
equations as the Gibbs–Appell derivation gives them, eq (33) for the
paper's robot) integrated as a continuous block (:func:`wheels_spec`); the
board's odometry inverts them with the controller model's wheels
(:func:`odometry_geometry`).
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import cache

import sympy as sm

from symbolic.wmr_model import WMRVariant
from wmr_control.engine.declaration import BlockSpec, Declaration, signal_symbols

__all__ = ["odometry_geometry", "wheels_spec"]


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
    used = tuple(
        (name, float(values[f"{prefix}_{name}"]))
        for name in sorted(parameters)
        if f"{prefix}_{name}" in values
    )
    return _geometry(description, used, prefix)


@cache
def _geometry(description, used: tuple, prefix: str) -> tuple:
    """:func:`odometry_geometry` for the parameter values ``used`` (once per values)."""
    jac, parameters, rates = _wheel_jacobian(description)
    jac = jac.xreplace({parameters[name]: value for name, value in used})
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
