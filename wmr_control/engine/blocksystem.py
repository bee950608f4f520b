"""A declared block as a ``control.NonlinearIOSystem``.

:func:`declared_block` generates, from a :class:`BlockSpec`'s declaration,
one function that computes every output and state rate of the block at once
(:func:`wmr_control.engine.assemble.assemble` on the block alone, its inputs
external) and wraps it with ``control.nlsys``. python-control calls the
output and update functions separately, often with the same arguments: the
last evaluation is kept per thread, keyed by the time, the state, the input
and the parameters, so a block keeps nothing another simulation (or thread)
could see.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping

import control as ct
import numpy as np

from wmr_control.core.parameters import by_params
from wmr_control.engine.assemble import assemble
from wmr_control.engine.declaration import BlockSpec
from wmr_control.engine.evaluator import ProgramCall
from wmr_control.engine.generated import generated_module, module_source, slot_values

__all__ = ["declared_block", "block_functions"]

_MODULES: dict = {}
_MODULES_LOCK = threading.Lock()


def block_functions(spec: BlockSpec, choices: tuple):
    """The generated module of one block and choice of options (cached per
    process; on disk when the spec has a key). Its function ``block(t, x,
    p, out)`` takes ``x = states + inputs`` and writes ``outputs + rates``."""
    cache_key = (id(spec), choices)
    found = _MODULES.get(cache_key)
    if found is not None and found[0] is spec:
        return found[1]

    def make_source() -> str:
        decl = spec.declaration(choices)
        asm = assemble([(decl.name, decl)], external=decl.inputs)
        program = asm.program("block", asm.outputs + asm.rates)
        return module_source([program], asm.slots)

    keyed = spec.key is not None
    module = generated_module(("block", spec.key, choices), make_source, keyed=keyed)
    with _MODULES_LOCK:
        _MODULES[cache_key] = (spec, module)
    return module


def _floats(values) -> list:
    if hasattr(values, "tolist"):
        return [float(v) for v in values.tolist()] if values.dtype != float else values.tolist()
    return [float(v) for v in values]


class _Evaluator:
    """Outputs and rates of a declared block, evaluated together."""

    def __init__(self, spec: BlockSpec, name: str) -> None:
        decl = spec.default
        self.spec, self.name = spec, name
        self.n_out = len(decl.outputs)
        self.labels = [*decl.outputs, *(f"{s}'" for s in decl.states)]
        self.arg_labels = [*decl.states, *decl.inputs]
        self.n_states, self.n_inputs = len(decl.states), len(decl.inputs)
        self._resolve = spec.params.resolver()
        self._prepared = by_params(self._prepare)
        self._calls: dict = {}

    def _prepare(self, params: Mapping):
        bare = self._resolve(params)
        values = {self.spec.params.key(k): v for k, v in bare.items()}
        choices = self.spec.choices(values)
        decl = self.spec.declaration(choices)
        if decl.validate is not None:
            decl.validate(values)
        module = block_functions(self.spec, choices)
        return module.block, slot_values(module.PARAM_SLOTS, values), module

    def evaluate(self, t, x, u, params) -> list:
        return self.run(self._prepared(params), t, x, u)

    def bind(self, params: Mapping):
        """``run(t, x, u) -> outputs + rates`` with ``params`` validated once
        (for evaluators that pass the same parameters to every call)."""
        prepared = self._prepared(params)

        def run(t, x, u):
            return self.run(prepared, t, x, u)

        return run

    def run(self, prepared, t, x, u) -> list:
        fn, vector, module = prepared
        if len(x) != self.n_states:
            raise ValueError(
                f"x: the state of {self.name!r} has {self.n_states} entries "
                f"{self.arg_labels[: self.n_states]}, got shape {np.shape(x)}"
            )
        if len(u) != self.n_inputs:
            raise ValueError(
                f"u: the input of {self.name!r} has {self.n_inputs} entries "
                f"{self.arg_labels[self.n_states :]}, got shape {np.shape(u)}"
            )
        call = self._calls.get(id(module))
        if call is None:  # one per generated module (a choice of options)
            call = ProgramCall(module, self.labels, self.arg_labels, self.name)
            self._calls[id(module)] = call
        return call(fn, t, _floats(x) + _floats(u), vector)

    def output(self, t, x, u, params):
        return self.evaluate(t, x, u, params)[: self.n_out]

    def rates(self, t, x, u, params):
        return self.evaluate(t, x, u, params)[self.n_out :]


def declared_block(
    spec: BlockSpec, params: Mapping | None = None, *, name: str | None = None
) -> ct.NonlinearIOSystem:
    """The ``control.NonlinearIOSystem`` of a declared block.

    Parameters
    ----------
    spec : BlockSpec
    params : dict, optional
        Overrides of the spec's defaults, by full key (``kin_phi``) or bare
        name (``phi``); validated here, naming the key, value and range.
    name : str, optional
        The block's name (default ``spec.name``).

    Returns
    -------
    NonlinearIOSystem
        With the declaration's inputs, states and outputs; ``params`` holds
        every parameter (options included) under its full key. The spec is
        kept as ``sys.spec``, so loops made of declared blocks can be fused.
    """
    if not isinstance(spec, BlockSpec):
        raise TypeError(f"spec must be a BlockSpec, got {type(spec).__name__}")
    name = spec.name if name is None else name
    decl = spec.default
    defaults = spec.check(params)
    evaluator = _Evaluator(spec, name)
    sys = ct.nlsys(
        evaluator.rates if decl.states else None,
        evaluator.output,
        inputs=list(decl.inputs),
        outputs=list(decl.outputs),
        states=list(decl.states) if decl.states else None,
        name=name,
        params=defaults,
    )
    sys.spec = spec
    return sys
