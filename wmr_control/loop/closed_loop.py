"""The paper's two-loop architecture (Fig. 5), joined by ``control.interconnect``.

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
and outputs ``tau_R_cmd, tau_L_cmd`` can take the OASMC's place.
"""

from __future__ import annotations

from collections.abc import Mapping

import control as ct
import numpy as np

from symbolic.wmr_model import WMRVariant
from wmr_control.blocks.actuator import actuator_saturation
from wmr_control.blocks.asmc import wmr_asmc
from wmr_control.blocks.composite import wmr_oasmc
from wmr_control.blocks.kinematic import kinematic_controller
from wmr_control.blocks.metrics import cost_integrals
from wmr_control.blocks.plant import wmr_plant
from wmr_control.blocks.reference import reference_generator
from wmr_control.core.parameters import bind_known_keys
from wmr_control.loop.interconnect import sorted_interconnect
from wmr_control.loop.scenarios import SCENARIOS

__all__ = ["CONTROLLERS", "closed_loop", "initial_state"]

CONTROLLERS = ("oasmc", "asmc")


def _dynamic_block(controller, *, by_prefix, variant, tracking, sdot, switching):
    if isinstance(controller, ct.NonlinearIOSystem):
        return controller
    nominal = by_prefix.get("nominal", {})
    if controller == "oasmc":
        params = {**by_prefix.get("oasmc", {}), **nominal}
        return wmr_oasmc(params, variant=variant, tracking=tracking, sdot=sdot)
    if controller == "asmc":
        params = {**by_prefix.get("asmc", {}), **nominal}
        return wmr_asmc(params, variant=variant, switching=switching)
    raise ValueError(
        f"controller = {controller!r} is invalid: use one of {CONTROLLERS} or a "
        "NonlinearIOSystem with outputs tau_R_cmd, tau_L_cmd"
    )


def closed_loop(
    path="sim1",
    *,
    controller="oasmc",
    params: Mapping | None = None,
    plant_variant: WMRVariant = WMRVariant(),
    controller_variant: WMRVariant = WMRVariant(),
    tracking: str = "feedforward",
    sdot: str = "measured",
    switching: str = "sat",
    horizon: float = 60.0,
    name: str = "wmr_closed_loop",
    fused: bool | None = False,
    compiled: bool | str = "auto",
) -> ct.NonlinearIOSystem:
    """Build the closed loop of Fig. 5.

    Parameters
    ----------
    path : str or pair
        The reference path (see :func:`wmr_control.blocks.reference.reference_generator`).
        A scenario's name (``"sim1"``, ``"sim2"``) also switches on that
        scenario's events (its ``Scenario.params``: the paper's mass
        uncertainty and friction); ``params`` override them.
    controller : {"oasmc", "asmc"} or NonlinearIOSystem
        The dynamic controller.
    params : dict, optional
        Parameter overrides for every block, by prefixed key (``plant_*``,
        ``kin_*``, ``oasmc_*``, ``asmc_*``, ``nominal_*``, ``act_*``).
    plant_variant, controller_variant : WMRVariant, optional
        The true robot and the one the dynamic controller believes in.
    tracking, sdot : str
        OASMC options (see :mod:`symbolic.composite_law`).
    switching : {"sat", "sgn"}
        ASMC switching function.
    horizon : float
        Time span (s) on which the path is checked.
    name : str
    fused : bool or None
        ``False`` (default): the blocks joined by ``control.interconnect``,
        for composing and inspecting diagrams. ``True``: the same loop as one
        generated function (:func:`wmr_control.loop.fused.fused_loop`: same
        states, outputs and ``params``, many times faster, picklable).
        ``None``: fused whenever possible (controller ``"oasmc"``/``"asmc"``
        and a symbolic path), else the blocks.
    compiled : {"auto", True, False}
        For a fused loop: evaluate with numba's machine code (see
        :func:`wmr_control.loop.fused.fused_loop`).

    Returns
    -------
    NonlinearIOSystem
        No external inputs; every block output is a system output, by name.
        An ``InterconnectedSystem`` for the block loop.
    """
    params = dict(params or {})
    if isinstance(path, str) and path in SCENARIOS:
        params = {**SCENARIOS[path].params, **params}
    if fused is None:
        from wmr_control.loop.fused import is_symbolic_path

        fused = isinstance(controller, str) and controller in CONTROLLERS and is_symbolic_path(path)
    if fused:
        from wmr_control.loop.fused import fused_loop

        return fused_loop(
            path,
            controller=controller,
            params=params,
            plant_variant=plant_variant,
            controller_variant=controller_variant,
            tracking=tracking,
            sdot=sdot,
            switching=switching,
            horizon=horizon,
            name=name,
            compiled=compiled,
        )
    by_prefix = {}
    for key, value in params.items():
        by_prefix.setdefault(key.split("_", 1)[0], {})[key] = value
    known = {"plant", "kin", "oasmc", "asmc", "nominal", "act"}
    stray = sorted(k for p, group in by_prefix.items() if p not in known for k in group)
    if stray and not isinstance(controller, ct.NonlinearIOSystem):
        raise ValueError(f"params: unknown key(s) {stray}; keys start with one of {sorted(known)}")
    dynamic = _dynamic_block(
        controller,
        by_prefix=by_prefix,
        variant=controller_variant,
        tracking=tracking,
        sdot=sdot,
        switching=switching,
    )
    needs_accel = any(lbl in dynamic.input_labels for lbl in ("v_dot", "psidot_dot"))
    blocks = [
        reference_generator(path, horizon=horizon),
        kinematic_controller(by_prefix.get("kin")),
        dynamic,
        actuator_saturation(by_prefix.get("act")),
        wmr_plant(by_prefix.get("plant"), variant=plant_variant, accelerations=needs_accel),
        cost_integrals(),
    ]
    missing = [s for s in ("tau_R_cmd", "tau_L_cmd") if s not in dynamic.output_labels]
    if missing:
        raise ValueError(f"controller: the dynamic controller must output {missing}")
    outputs = []
    for blk in blocks:
        outputs += [o for o in blk.output_labels if o not in outputs]
    sys = sorted_interconnect(blocks, inplist=[], outlist=outputs, outputs=outputs, name=name)
    sys.blocks = {blk.name: blk for blk in blocks}  # the blocks by name, for users
    # Apply every given value, also to a controller block built by the user
    # (its params were fixed at its construction), and refuse unknown keys.
    from wmr_control.loop.fused import _other_controller_params

    name_of = dynamic.name if isinstance(controller, ct.NonlinearIOSystem) else controller
    other = _other_controller_params(name_of) if name_of in CONTROLLERS else {}
    for key in [k for k in params if k not in sys.params and k in other]:
        other[key].check(key, params.pop(key))  # the other controller's: checked, not used
    unknown = sorted(k for k in params if k not in sys.params)
    if unknown:
        import difflib

        hints = [
            f"{k!r}"
            + (
                f" (did you mean {c[0]!r}?)"
                if (c := difflib.get_close_matches(k, list(sys.params), n=1))
                else ""
            )
            for k in unknown
        ]
        raise ValueError(f"params: unknown key(s) {', '.join(hints)} for this closed loop")
    sys.params.update(params)
    # Every block now refuses, while simulating, a key that no block of this
    # loop has (the other built-in controller's keys pass: shared dicts).
    bind_known_keys(list(sys.syslist), extra=tuple(other))
    return sys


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
        names = {lbl.split("_", 1)[0] for lbl in system.state_labels}
    else:
        blocks = {blk.name: blk for blk in getattr(system, "syslist", ())}
        for needed in ("wmr", "reference", "kinematic"):
            if needed not in blocks:
                raise ValueError(
                    f"system: no block named {needed!r}; initial_state expects the block "
                    "names of closed_loop (wmr, reference, kinematic, oasmc or asmc)"
                )
        heading = blocks["reference"].initial_heading
        names = set(blocks)
    for lbl, val in zip(("x", "y", "psi", "v", "psidot"), plant_state):
        x0[index[f"wmr_{lbl}"]] = val
    x0[index["reference_psir_int"]] = heading
    for k in ("K1", "K2"):
        x0[index[f"kinematic_{k}"]] = gain0 or values["kin_sigma"]
    if "oasmc" in names:
        x0[index["oasmc_mu"]] = gain0 or values["oasmc_sigma"]
        if s0 == "zero":
            x0[index["oasmc_z_v"]] = plant_state[3]
            x0[index["oasmc_z_psidot"]] = plant_state[4]
    if "asmc" in names:
        for k in ("K_v", "K_psidot"):
            x0[index[f"asmc_{k}"]] = gain0 or values["asmc_sigma"]
    return x0
