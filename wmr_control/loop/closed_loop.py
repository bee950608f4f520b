"""The paper's two-loop architecture (Fig. 5), joined by signal names.

::

    reference ──► kinematic ──────► dynamic ──────► actuator ──► wmr
                  (q1,q2,q3;        (tau_*_cmd)      (tau_R,      │
                   v_d, psidot_d,                    tau_L)       │
                   and x_d')                                      │
                     ▲    x, y, psi, v, psidot                    │
                     └──────────────────────────◄─────────────────┤
                         v, psidot (and v_dot, psidot_dot) ◄──────┘
                         to the dynamic controller
    metrics integrates q1², q2², q3², tau_R², tau_L² (Table 3)

Blocks are connected by signal name, so any dynamic controller with inputs
among ``v, psidot, v_d, psidot_d, v_d_dot, psidot_d_dot, v_dot, psidot_dot``
and outputs ``tau_R_cmd, tau_L_cmd`` can take the OASMC's place. The same
blocks make the block loop (``control.interconnect``) and, when every block
is declared (:mod:`wmr_control.engine.declaration`), the fused loop
(:func:`wmr_control.loop.fused.fuse`): one set of declarations, two ways to
run it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import control as ct
import numpy as np
import sympy as sm

from symbolic.wmr_model import WMRVariant
from wmr_control.blocks.actuator import actuator_saturation
from wmr_control.blocks.asmc import asmc_spec, wmr_asmc
from wmr_control.blocks.composite import oasmc_spec, wmr_oasmc
from wmr_control.blocks.kinematic import kinematic_controller
from wmr_control.blocks.metrics import cost_integrals
from wmr_control.blocks.plant import wmr_plant
from wmr_control.blocks.reference import is_symbolic_path, reference_generator
from wmr_control.core.names import BlocksByName, current_block_name, current_label
from wmr_control.core.parameters import unknown_keys_error
from wmr_control.engine.blocksystem import declared_block
from wmr_control.engine.declaration import BlockSpec
from wmr_control.loop.evaluate import check_algebraic_loops
from wmr_control.loop.fused import fuse
from wmr_control.loop.scenarios import SCENARIOS

__all__ = ["CONTROLLERS", "closed_loop", "fused_loop", "initial_state"]

CONTROLLERS = ("oasmc", "asmc")


def _description(variant, robot):
    return variant if robot is None else robot


def described_params(description, params: Mapping | None) -> dict:
    """``params`` on top of what the robot description says of the loop's
    parameters: ``act_tau_max`` from its ``torque_limit`` (a URDF's
    ``<limit effort>``) when it has a finite one. A value the user gives wins;
    a description without one leaves the paper's default."""
    limit = getattr(description, "torque_limit", math.inf)
    described = {"act_tau_max": float(limit)} if math.isfinite(limit) else {}
    return {**described, **dict(params or {})}


def _dynamic_block(controller, *, params, description, tracking, sdot, switching):
    if isinstance(controller, ct.NonlinearIOSystem):
        return controller
    if isinstance(controller, BlockSpec):
        return declared_block(controller)
    if controller == "oasmc":
        return wmr_oasmc(params, robot=description, tracking=tracking, sdot=sdot)
    if controller == "asmc":
        return wmr_asmc(params, robot=description, switching=switching)
    raise ValueError(
        f"controller = {controller!r} is invalid: use one of {CONTROLLERS} or a "
        "NonlinearIOSystem with outputs tau_R_cmd, tau_L_cmd"
    )


def _other_controller(controller, description, tracking, sdot, switching) -> tuple:
    """The other built-in controller's parameters: a params dict shared by
    OASMC and ASMC runs may hold them (checked, not used)."""
    if controller == "oasmc":
        return (asmc_spec(description, switching).params,)
    if controller == "asmc":
        return (oasmc_spec(description, tracking, sdot).params,)
    return ()


def closed_loop(
    path="sim1",
    *,
    controller="oasmc",
    params: Mapping | None = None,
    plant_variant: WMRVariant = WMRVariant(),
    controller_variant: WMRVariant = WMRVariant(),
    robot=None,
    nominal_robot=None,
    tracking: str = "feedforward",
    sdot: str = "measured",
    switching: str = "sat",
    horizon: float = 60.0,
    name: str = "wmr_closed_loop",
    fused: bool | None = False,
    compiled: bool | str = "auto",
    sample_time: float | None = None,
    delay: int = 0,
    sensors=None,
    implementation: str = "python",
    plant=None,
) -> ct.NonlinearIOSystem:
    """Build the closed loop of Fig. 5.

    Parameters
    ----------
    path : str or pair
        The reference path (see :func:`wmr_control.blocks.reference.reference_generator`).
        A scenario's name (``"sim1"``, ``"sim2"``) also switches on that
        scenario's events (its ``Scenario.params``: the paper's mass
        uncertainty and friction); ``params`` override them.
    controller : {"oasmc", "asmc"}, NonlinearIOSystem or BlockSpec
        The dynamic controller: a built-in one, or a block of your own with
        outputs ``tau_R_cmd, tau_L_cmd`` (a declared block keeps the loop
        fusable, and runs sampled with ``sample_time``).
    params : dict, optional
        Parameter overrides for every block, by prefixed key (``plant_*``,
        ``kin_*``, ``oasmc_*``, ``asmc_*``, ``nominal_*``, ``act_*``, or your
        block's).
    plant_variant, controller_variant : WMRVariant, optional
        The true robot and the one the dynamic controller believes in.
    robot, nominal_robot : symbolic.robot.Robot, optional
        Robot descriptions (Python or URDF) replacing the variants: the true
        robot, and the one the controller believes in (default: ``robot``),
        for model-error studies.
    tracking, sdot : str
        OASMC options (see :mod:`symbolic.composite_law`).
    switching : {"sat", "sgn"}
        ASMC switching function.
    horizon : float
        Time span (s) on which the path is checked.
    name : str
    fused : bool or None
        ``False`` (default): the blocks joined by ``control.interconnect``,
        for composing and inspecting diagrams. ``True``: the same blocks'
        declarations as one generated function (:func:`wmr_control.loop.fused.fuse`:
        same states, outputs and ``params``, many times faster, picklable).
        ``None``: fused whenever every block is declared.
    compiled : {"auto", True, False}
        For a fused loop: evaluate with numba's machine code (see
        :func:`wmr_control.loop.fused.fuse`).
    sample_time : float, optional
        The controller as it runs on a robot: the kinematic and dynamic laws
        sampled every ``sample_time`` s (forward Euler of their declared
        rates, torques held), the continuous plant integrated between samples
        (:func:`wmr_control.loop.sampled.sampled_loop`, ``docs/embedded.md``).
        Returns a :class:`~wmr_control.loop.sampled.SampledLoop`, which
        :func:`initial_state`, :func:`wmr_control.loop.simulate.simulate`,
        the batch engine and Monte Carlo take; ``robot``/``nominal_robot``
        apply as here; ``fused=True`` makes its ``simulate`` run the whole
        loop as machine code (``compiled``: not ``False``).
    delay : {0, 1}
        Samples of computation delay (sampled loop only).
    sensors : wmr_control.blocks.sensors.Sensors, optional
        Encoders, gyro and pose source (sampled loop only; ideal by default).
    implementation : {"python", "c"}
        The sampled controller in Python or as the generated C library.
    plant : wmr_control.loop.external.ExternalPlant, optional
        A plant that steps itself (a physics engine) instead of the derived
        one (sampled loop only).

    Returns
    -------
    NonlinearIOSystem
        No external inputs; every block output is a system output, by name.
        An ``InterconnectedSystem`` for the block loop (its blocks by name in
        ``sys.blocks``).

    Raises
    ------
    ValueError
        An unknown parameter key (the nearest named), a controller without
        ``tau_R_cmd, tau_L_cmd``, or an algebraic loop (its signals named).
    """
    if sample_time is not None:
        from wmr_control.loop.sampled import sampled_loop

        if nominal_robot is None and robot is not None and controller_variant == WMRVariant():
            nominal_robot = robot
        if compiled not in ("auto", True, False):
            raise ValueError(
                f"compiled = {compiled!r} is invalid: allowed values are ('auto', True, False)"
            )
        return sampled_loop(
            path,
            controller=controller,
            sample_time=sample_time,
            delay=delay,
            sensors=sensors,
            params=described_params(_description(plant_variant, robot), params),
            implementation=implementation,
            plant_variant=_description(plant_variant, robot),
            controller_variant=_description(controller_variant, nominal_robot),
            tracking=tracking,
            sdot=sdot,
            switching=switching,
            compiled=bool(fused) and compiled is not False and implementation == "python",
            plant=plant,
        )
    given = {
        "delay": delay != 0,
        "sensors": sensors is not None,
        "implementation": implementation != "python",
        "plant": plant is not None,
    }
    if any(given.values()):
        names = ", ".join(k for k, v in given.items() if v)
        raise ValueError(f"{names}: options of a sampled loop; give sample_time too")
    plant_description = _description(plant_variant, robot)
    params = described_params(plant_description, params)
    if isinstance(path, str) and path in SCENARIOS:
        params = {**SCENARIOS[path].params, **params}
    if nominal_robot is None and robot is not None and controller_variant == WMRVariant():
        nominal_robot = robot
    nominal_description = _description(controller_variant, nominal_robot)
    if fused and not is_symbolic_path(path):
        raise ValueError(
            f"path = {path!r}: a fused loop needs 'sim1', 'sim2' or a pair of SymPy expressions "
            "of t (paths given as callables need the block loop: closed_loop(..., fused=False))"
        )
    user_block = isinstance(controller, (ct.NonlinearIOSystem, BlockSpec))
    dynamic = _dynamic_block(
        controller,
        params=None,
        description=nominal_description,
        tracking=tracking,
        sdot=sdot,
        switching=switching,
    )
    missing = [s for s in ("tau_R_cmd", "tau_L_cmd") if s not in dynamic.output_labels]
    if missing:
        raise ValueError(f"controller: the dynamic controller must output {missing}")
    needs_accel = any(lbl in dynamic.input_labels for lbl in ("v_dot", "psidot_dot"))
    blocks = [
        reference_generator(path, horizon=horizon),
        kinematic_controller(),
        dynamic,
        actuator_saturation(),
        wmr_plant(robot=plant_description, accelerations=needs_accel),
        cost_integrals(),
    ]
    ignored = (
        ()
        if user_block
        else _other_controller(controller, nominal_description, tracking, sdot, switching)
    )
    if fused is None:
        fused = all(getattr(blk, "spec", None) is not None for blk in blocks)
    if fused:
        recipe = None
        if not user_block:
            recipe = (
                fused_loop,
                dict(
                    path=path if isinstance(path, str) else tuple(path),
                    controller=controller,
                    plant_variant=plant_variant,
                    controller_variant=controller_variant,
                    robot=robot,
                    nominal_robot=nominal_robot,
                    tracking=tracking,
                    sdot=sdot,
                    switching=switching,
                    horizon=horizon,
                ),
            )
        return fuse(
            blocks, params=params, name=name, compiled=compiled, ignored=ignored, recipe=recipe
        )
    check_algebraic_loops(blocks)
    outputs = [o for blk in blocks for o in blk.output_labels]
    sys = ct.interconnect(blocks, inplist=[], outlist=outputs, outputs=outputs, name=name)
    sys.blocks = BlocksByName((blk.name, blk) for blk in blocks)  # by name, for users
    other = {k: ps.param(k) for ps in ignored for k in ps.keys()}
    for key in [k for k in params if k not in sys.params and k in other]:
        other[key].check(key, params.pop(key))  # the other controller's: checked, not used
    unknown = [k for k in params if k not in sys.params]
    if unknown:
        raise unknown_keys_error(unknown, sys.params)
    for blk in blocks:  # every given value is checked by its block now
        own = {k: v for k, v in params.items() if k in blk.params}
        if own and getattr(blk, "spec", None) is not None:
            blk.spec.check({**blk.params, **own})
    sys.params.update(params)
    sys.ignored_params = tuple(other)
    return sys


def fused_loop(path="sim1", **kwargs) -> ct.NonlinearIOSystem:
    """The closed loop of Fig. 5 as one generated ``NonlinearIOSystem``:
    :func:`closed_loop` with ``fused=True`` (same arguments).

    Examples
    --------
    >>> loop = fused_loop("sim1", controller="asmc")
    >>> loop.state_labels[:3]
    ['reference_psir_int', 'kin_K1', 'kin_K2']
    """
    kwargs.pop("fused", None)
    return closed_loop(path, fused=True, **kwargs)


def initial_state(
    system: ct.InterconnectedSystem,
    plant_state,
    params: Mapping | None = None,
    s0: str = "zero",
    gain0: float | None = None,
) -> np.ndarray:
    """The closed loop's initial state from the robot's.

    Parameters
    ----------
    system : NonlinearIOSystem
        From :func:`closed_loop` (fused or not), or composed by hand from the same blocks
        (with their default names).
    plant_state : sequence of 5 floats
        ``(x, y, psi, v, psidot)`` of the robot at t = 0.
    params : dict, optional
        The simulation's parameter overrides (for the gains' floors).
    s0 : {"zero", "paper"}
        ``"zero"``: the integral sliding variable starts at s(0) = 0 (the
        usual integral sliding mode, no reaching phase); ``"paper"``: eq (9)
        literally, the integral starting at zero so s(0) = a x(0).
    gain0 : float, optional
        Initial value of every adaptive gain (K1, K2, mu, K_v, K_psidot);
        default: each gain's floor sigma (no prior knowledge of the bounds).

    Returns
    -------
    ndarray
        The state vector, ordered as ``system.state_labels``.
    """
    if hasattr(system, "sample_time") and hasattr(system, "loop_state"):  # sampled
        return system.loop_state(plant_state, params, gain0=gain0, s0=s0)
    if s0 not in ("zero", "paper"):
        raise ValueError(f"s0 = {s0!r} is invalid: allowed values are ('zero', 'paper')")
    if gain0 is not None and not (np.isfinite(gain0) and gain0 > 0):
        raise ValueError(f"gain0 = {gain0!r} is invalid: must be > 0")
    plant_state = np.asarray(plant_state, dtype=float).reshape(-1)
    if plant_state.size != 5 or not np.all(np.isfinite(plant_state)):
        raise ValueError(
            f"plant_state: need 5 finite values (x, y, psi, v, psidot), got {plant_state.tolist()}"
        )
    values = dict(system.params)
    values.update(params or {})
    x0 = np.zeros(system.nstates)
    index = {lbl: i for i, lbl in enumerate(system.state_labels)}
    if hasattr(system, "initial_heading"):  # a fused loop
        heading = system.initial_heading
        parts = list(system.definition.parts)
    else:
        # a hand-built loop may use the old names (with a DeprecationWarning)
        blocks = {current_block_name(blk.name): blk for blk in getattr(system, "syslist", ())}
        for needed in ("plant", "reference"):
            if needed not in blocks:
                raise ValueError(
                    f"system: no block named {needed!r}; initial_state expects the block "
                    "names of closed_loop (plant, reference, kin, oasmc or asmc)"
                )
        if blocks["plant"].name != "plant":
            index = {current_label(lbl): i for lbl, i in index.items()}
        heading = blocks["reference"].initial_heading
        parts = [(n, b.spec) for n, b in blocks.items() if getattr(b, "spec", None)]
    robot = dict(zip(("x", "y", "psi", "v", "psidot"), map(float, plant_state)))
    for lbl, val in robot.items():
        x0[index[f"plant_{lbl}"]] = val
    x0[index["reference_psir_int"]] = heading
    parts = [(b, s) for b, s in parts if b not in ("plant", "reference")]
    deferred = []
    for bname, spec in parts:
        for state, value in _declared_start(bname, spec, values, robot, gain0, s0).items():
            if value is None:
                deferred.append((bname, spec))
            else:
                x0[index[f"{bname}_{state}"]] = value
    if deferred:  # initial values that read other signals: the loop's outputs at t = 0
        signals = dict(zip(system.output_labels, np.asarray(system.output(0.0, x0, []))))
        for bname, spec in dict.fromkeys(deferred):
            start = _declared_start(bname, spec, values, {**signals, **robot}, gain0, s0)
            for state, value in start.items():
                if value is None:
                    raise ValueError(
                        f"initial_state: the initial value of {bname}_{state} reads signals "
                        "the loop does not output: give the loop's initial state yourself"
                    )
                x0[index[f"{bname}_{state}"]] = value
    return x0


def _declared_start(bname, spec, values, robot, gain0, s0) -> dict:
    """Each state's declared initial value (``Declaration.initial_exprs``)
    at the signals given (the robot's state, or the loop's outputs at t = 0)
    and the parameters, None where it reads a signal not given; ``gain0``
    for every adaptive gain, 0 for the integrals of sliding variables with
    ``s0="paper"``."""
    full = spec.params.defaults({k: v for k, v in values.items() if k in spec.params.keys()})
    decl = spec.declaration(spec.choices(full))
    subs = {sym: sm.Float(full[key]) for key, entry, sym in spec.params.slots() if entry is None
            and not isinstance(full[key], str)}  # fmt: skip
    subs.update({decl.symbols[n]: sm.Float(robot[n]) for n in decl.inputs if n in robot})
    out = {}
    for state, expr in zip(decl.states, decl.initial_exprs):
        role = decl.roles.get(state)
        if role == "gain" and gain0 is not None:
            out[state] = float(gain0)
        elif role == "integral" and s0 == "paper":
            out[state] = 0.0
        else:
            value = expr.xreplace(subs)
            out[state] = float(value) if value.is_number else None
    return out
