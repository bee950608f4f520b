"""wmr-control: composite optimal–robust control of a wheeled mobile robot.

Blocks are ``control.NonlinearIOSystem`` objects with named signals; see the
README for how they fit together (the paper's Fig. 5) and
``docs/architecture.md`` for the layers of the package:

``core`` (errors, parameters, signal table) → ``engine`` (block declarations,
code generation, code cache, compiled integrators) → ``blocks`` (the paper's
blocks, declared once) → ``output`` (results, figures, files) → ``loop``
(closed loops, fused loops, simulation) → ``studies`` (scenarios, batches,
Monte Carlo, sensitivity, reproduction, physical limits) → ``cli``.

Every public name below is imported when first used (``import wmr_control``
itself costs nothing: ``wmr-control --version`` answers at once).
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

#: Public name -> the module that defines it.
_PUBLIC = {
    # blocks
    "WMRVariant": "symbolic.wmr_model",
    "actuator_saturation": "wmr_control.blocks.actuator",
    "wmr_asmc": "wmr_control.blocks.asmc",
    "composite_controller": "wmr_control.blocks.composite",
    "wmr_oasmc": "wmr_control.blocks.composite",
    "kinematic_controller": "wmr_control.blocks.kinematic",
    "cost_integrals": "wmr_control.blocks.metrics",
    "plant_parameters": "wmr_control.blocks.plant",
    "wmr_plant": "wmr_control.blocks.plant",
    "posture_error_block": "wmr_control.blocks.reference",
    "reference_generator": "wmr_control.blocks.reference",
    # declarations
    "BlockSpec": "wmr_control.engine.declaration",
    "Declaration": "wmr_control.engine.declaration",
    "declared_block": "wmr_control.engine.blocksystem",
    "AlgebraicLoopError": "wmr_control.engine.assemble",
    "Param": "wmr_control.core.parameters",
    "ParamSet": "wmr_control.core.parameters",
    "SimulationError": "wmr_control.core.errors",
    # loops and simulation
    "Block": "wmr_control.engine.builder",
    "closed_loop": "wmr_control.loop.closed_loop",
    "initial_state": "wmr_control.loop.closed_loop",
    "fused_loop": "wmr_control.loop.closed_loop",
    "fuse": "wmr_control.loop.fused",
    "Sensors": "wmr_control.blocks.sensors",
    "ExternalPlant": "wmr_control.loop.external",
    "export_c": "wmr_control.loop.controller",
    "simulate": "wmr_control.loop.simulate",
    "SimulationResult": "wmr_control.loop.simulate",
    "run_scenario": "wmr_control.loop.simulate",
    "SCENARIOS": "wmr_control.loop.scenarios",
    "PAPER_EVENTS": "wmr_control.loop.scenarios",
    "PAPER_TABLE3": "wmr_control.loop.scenarios",
    "Scenario": "wmr_control.loop.scenarios",
    # results
    "SimulationResponse": "wmr_control.output.response",
    "response": "wmr_control.output.response",
    "save_signals": "wmr_control.output.response",
    "animate": "wmr_control.output.animate",
    # studies
    "run_batch": "wmr_control.studies.batch",
    "run_grid": "wmr_control.studies.batch",
    "monte_carlo": "wmr_control.studies.montecarlo",
    "sensitivity": "wmr_control.studies.sensitivity",
    "reproduce": "wmr_control.studies.reproduce",
    "physical_limit": "wmr_control.studies.optimal",
}

__all__ = sorted(_PUBLIC)


def __getattr__(name: str):
    try:
        module = _PUBLIC[name]
    except KeyError:
        raise AttributeError(f"module 'wmr_control' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_PUBLIC))
