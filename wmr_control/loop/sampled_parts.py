"""Which blocks make a sampled loop: the composition, and the board's odometry geometry.

The continuous parts are the paper's reference, posture error, actuator,
plant (any robot description), Table 3's integrators and the wheel angles;
the discrete parts are the sensors and the controller
(:func:`~wmr_control.loop.controller.controller_parts`). Nothing here
names a controller's state or a law: any declared controller composes the
same way.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping
from dataclasses import dataclass

from wmr_control.blocks.sensors import Sensors
from wmr_control.engine.hybrid import HybridDefinition
from wmr_control.loop.controller import ACCELERATIONS, controller_parts

__all__ = ["Parts", "loop_parts", "odometry", "odometry_values"]


@dataclass(frozen=True)
class Parts:
    """The blocks of a sampled loop.

    Attributes
    ----------
    specs : list of (name, BlockSpec)
        Every block, continuous then discrete (for the parameters).
    definition : HybridDefinition
    ignored : tuple of ParamSet
        The other built-in controller's parameters (a params dict may hold
        them: one dict serves OASMC and ASMC runs).
    controller : str
        The dynamic controller's block name.
    fixed : dict
        The options (``choice`` parameters) the loop's code is made for.
    """

    specs: list
    definition: HybridDefinition
    ignored: tuple
    controller: str
    fixed: dict


def _path(path):
    from wmr_control.blocks.reference import PATHS

    if isinstance(path, str):
        if path not in PATHS:
            raise ValueError(f"path = {path!r} is invalid: built-in paths are {tuple(PATHS)}")
        return PATHS[path]()
    return tuple(path)


def _sensors_spec(sensors: Sensors):
    from wmr_control.blocks.sensors import sensors_spec

    return sensors_spec(sensors)


def _ignored(controller, variant) -> tuple:
    if controller == "oasmc":
        from wmr_control.blocks.asmc import asmc_parameters

        return (asmc_parameters(variant),)
    if controller == "asmc":
        from wmr_control.blocks.composite import oasmc_spec

        return (oasmc_spec(variant).params,)
    return ()


_DEFINITIONS: dict = {}
_LOCK = threading.Lock()


def _definition(cont, disc, choices, delay, plant_outputs=()) -> HybridDefinition:
    """One definition per composition (its programs and code are reused)."""
    parts = (*cont, *disc)
    ident = (tuple((n, id(s), c) for (n, s), c in zip(parts, choices)), delay, plant_outputs)
    with _LOCK:
        found = _DEFINITIONS.get(ident)
        if found is not None:
            return found[1]
        keys = [s.key for _, s in parts]
        key = None
        if all(k is not None for k in keys):
            key = (
                "sampled",
                tuple((n, k, c) for (n, _), k, c in zip(parts, keys, choices)),
                delay,
                plant_outputs,
            )
        n = len(cont)
        decls = [(name, spec.declaration(c)) for (name, spec), c in zip(parts, choices)]
        definition = HybridDefinition(
            decls[:n], decls[n:], delay=delay, key=key, plant_outputs=plant_outputs
        )
        _DEFINITIONS[ident] = (parts, definition)  # the specs kept alive with their ids
        return definition


def loop_parts(
    path,
    params: Mapping,
    *,
    controller,
    delay: int,
    sensors: Sensors,
    plant_variant,
    controller_variant,
    tracking: str,
    sdot: str,
    switching: str,
    implementation: str = "python",
    plant=None,
) -> Parts:
    """The blocks of the sampled loop of ``path`` (module doc)."""
    from wmr_control.blocks.actuator import actuator_spec
    from wmr_control.blocks.metrics import metrics_spec
    from wmr_control.blocks.plant import plant_spec
    from wmr_control.blocks.reference import posture_error_spec, reference_spec
    from wmr_control.blocks.wheels import wheels_spec

    if plant is not None:
        from wmr_control.loop.external import check_plant

        check_plant(plant)
    ctrl = controller_parts(
        controller, variant=controller_variant, tracking=tracking, sdot=sdot, switching=switching
    )
    disc = [("sensors", _sensors_spec(sensors)), *ctrl]
    provided = {o for _, s in disc for o in s.default.outputs}
    reads = {i for _, s in disc for i in s.default.inputs}
    accelerations = bool((reads - provided) & set(ACCELERATIONS))
    xr, yr = _path(path)
    cont = [
        ("reference", reference_spec(xr, yr)),
        ("posture_error", posture_error_spec()),
        ("act", actuator_spec()),
        ("plant", plant_spec(plant_variant, accelerations)),
        ("metrics", metrics_spec()),
        ("wheels", wheels_spec(plant_variant)),
    ]
    outputs = ()
    if plant is not None:  # it replaces the declared plant (and its wheels, if it has them)
        outputs = tuple(plant.outputs)
        drop = {"plant", *(("wheels",) if {"theta_R", "theta_L"} <= set(outputs) else ())}
        cont = [(n, s) for n, s in cont if n not in drop]
    specs = [*cont, *disc]
    values = dict(params)
    choices = []
    fixed: dict = {}
    for _, spec in specs:
        chosen = spec.choices(values)  # checked by spec.declaration, naming the key
        choices.append(chosen)
        fixed.update(zip(spec.option_keys, chosen))
    definition = _definition(cont, disc, choices, delay, outputs)
    dyn = ctrl[-2][0] if ctrl[-1][0] == "diff" else ctrl[-1][0]
    return Parts(specs, definition, _ignored(controller, controller_variant), dyn, fixed)


def odometry(loop, values: Mapping) -> tuple[float, float, float]:
    """``(r_R, r_L, d)`` (m) of the wheels the board believes in: the
    controller model's (:func:`~wmr_control.blocks.wheels.odometry_geometry`
    of its nominal values), unless :class:`Sensors` sets them."""
    from wmr_control.blocks.composite import nominal_parameters
    from wmr_control.blocks.wheels import odometry_geometry

    variant = loop._build["controller_variant"]
    # A controller without a nominal model (a PD of your own): the board's
    # wheels are still the nominal robot's.
    values = {**nominal_parameters(variant).defaults(), **values}
    r_R, r_L, d = odometry_geometry(variant, values)
    sensors = loop.sensors
    if sensors.wheel_radius:
        r_R = r_L = float(sensors.wheel_radius)
    return r_R, r_L, float(sensors.half_track or d)


def odometry_values(loop, values: Mapping) -> dict:
    """The sensor block's wheel parameters for a run's ``values``: the
    board's geometry (:func:`odometry`), which follows the nominal model."""
    keys = [k for k in ("sensors_r_R", "sensors_r_L", "sensors_d") if k in values]
    if not keys:
        return {}
    return dict(zip(("sensors_r_R", "sensors_r_L", "sensors_d"), odometry(loop, values)))
