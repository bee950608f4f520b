"""A loop of declared blocks as one generated function.

:func:`fuse` takes the blocks of a diagram (each a declared block, see
:mod:`wmr_control.engine.declaration`), connects their declarations by signal
names as ``control.interconnect`` does, sorts them into stages
(:func:`wmr_control.engine.assemble.assemble`) and wraps the straight-line
program as one ``control.NonlinearIOSystem`` built with python-control's
public API (``control.nlsys``). Nothing here names a particular block: the
paper's loop, a variant robot's, or one with a controller of your own are
fused the same way. The fused system has the block loop's state labels,
output labels and ``params`` keys, so code written for one runs on the
other; its guards raise :class:`SimulationError` with the time and the
signal; it keeps no state between calls, so threads may share it.

The discrete options of the blocks (``kin_saturation``,
``plant_friction_mode`` …) select one generated program per combination,
built when first used. With machine code (``compiled=True``, or ``"auto"``
when it is on disk) the same program runs through numba; fixed-step RK4 and
the batch engine then run inside the machine code.
"""

from __future__ import annotations

import itertools
import threading
from collections.abc import Mapping, Sequence
from pathlib import Path

import control as ct
import numpy as np

from wmr_control.engine.assemble import assemble
from wmr_control.engine.declaration import BlockSpec
from wmr_control.engine.generated import generated_module, module_source, slot_values
from wmr_control.engine.status import describe_status, status_error
from wmr_control.engine.values import check_values

__all__ = [
    "FusedLoop",
    "LoopDefinition",
    "fuse",
    "describe_status",
    "slot_values",
    "validate_params",
]


class LoopDefinition:
    """Declared blocks, by name, and everything to generate their loop.

    Parameters
    ----------
    parts : sequence of (str, BlockSpec)
        Block names and specs, in diagram order.
    ignored : sequence of ParamSet, optional
        Parameter sets whose keys a params dict may hold without this loop
        using them (checked, not used): the other built-in controller's, so
        one dict serves OASMC and ASMC runs.
    """

    def __init__(self, parts: Sequence[tuple[str, BlockSpec]], ignored=()) -> None:
        self.parts = tuple((str(n), s) for n, s in parts)
        for name, spec in self.parts:
            if not isinstance(spec, BlockSpec):
                raise TypeError(f"block {name!r}: a fused loop needs declared blocks (BlockSpec)")
        decls = [(n, s.default) for n, s in self.parts]
        self.state_labels = [f"{n}_{st}" for n, d in decls for st in d.states]
        self.output_labels = [o for _, d in decls for o in d.outputs]
        self.choice_keys = tuple(dict.fromkeys(k for _, s in self.parts for k in s.option_keys))
        self.switching_time_keys = tuple(
            dict.fromkeys(k for _, d in decls for k in d.switching_times)
        )
        self.param_sets = [s.params for _, s in self.parts]
        self.ignored = tuple(ignored)
        keys = [s.key for _, s in self.parts]
        self.key = None if any(k is None for k in keys) else tuple(zip(self.names, keys))
        self._modules: dict = {}
        self._lock = threading.Lock()
        # Check the connections now (an unconnected input, an algebraic loop):
        # generating the default program does, and a keyed loop whose code is
        # already on disk passed the same check when it was generated.
        self.module(self.default_choices())

    @property
    def names(self) -> tuple:
        return tuple(n for n, _ in self.parts)

    def default_choices(self) -> tuple:
        values = self.defaults()
        return tuple(values[k] for k in self.choice_keys)

    def defaults(self) -> dict:
        out: dict = {}
        for pset in self.param_sets:
            out.update(pset.defaults())
        return out

    def _declarations(self, choices: tuple) -> list:
        chosen = dict(zip(self.choice_keys, choices))
        return [(n, s.declaration(s.choices(chosen))) for n, s in self.parts]

    def programs(self, choices: tuple):
        """The right-hand-side and output programs for one choice of the
        options (:attr:`choice_keys`), and the parameter slots."""
        found = self._modules.get(("programs", choices))
        if found is None:
            asm = assemble(self._declarations(choices))
            found = (
                asm.program("fused_rhs", asm.rates),
                asm.program("fused_out", asm.outputs),
                asm.slots,
            )
            self._modules[("programs", choices)] = found
        return found

    def module(self, choices: tuple, flavour: str = "python", extra_source: str = ""):
        """The generated module of one choice of options: ``fused_rhs`` and
        ``fused_out`` (Python; ``rhs``/``out`` in the numba flavour) plus
        ``extra_source`` appended (the batch engine's integrators)."""
        cache_key = (choices, flavour, extra_source)
        found = self._modules.get(cache_key)
        if found is not None:
            return found

        def make_source() -> str:
            rhs, out, slots = self.programs(choices)
            if flavour != "python":
                rhs = _renamed(rhs, "rhs")
                out = _renamed(out, "out")
            return module_source([rhs, out], slots, flavour=flavour) + extra_source

        module = generated_module(
            ("fused", self.key, choices, flavour, extra_source),
            make_source,
            keyed=self.key is not None,
        )
        with self._lock:
            self._modules[cache_key] = module
        return module

    def validate(self, params: Mapping) -> dict:
        """Every parameter of the loop, validated (key, value and allowed
        range named on error); an unknown key is refused, naming the nearest
        one; each block's own check (its declaration's ``validate``) runs on
        the values (:func:`~wmr_control.engine.values.check_values`)."""
        return check_values(self.parts, params, ignored=self.ignored)


def _renamed(program, name: str):
    from dataclasses import replace

    return replace(program, name=name)


def validate_params(definition: LoopDefinition, params: Mapping) -> dict:
    """:meth:`LoopDefinition.validate` (for callers that hold a definition)."""
    return definition.validate(params)


class _Evaluator:
    """Right-hand side (``kind="rhs"``) or outputs of a fused loop."""

    def __init__(self, definition: LoopDefinition, kind: str, compiled="auto") -> None:
        self.definition, self.kind, self.compiled = definition, kind, compiled
        self.n = len(definition.state_labels)
        self.n_out = len(definition.output_labels)
        # (params dict, its values, prepared): replaced as one tuple, so that
        # threads sharing this evaluator never mix two calls' entries.
        self._cache = (None, (), None)

    def _functions(self, choices: tuple):
        """``(function, module, compiled?)`` for one choice of options."""
        use = self.compiled
        if use == "auto":
            use = _compiled_on_disk(self.definition, choices)
        if use:
            from wmr_control.engine.compiled import compiled_batch_module

            module = compiled_batch_module(self.definition, choices)
            return (module.rhs if self.kind == "rhs" else module.out), module, True
        module = self.definition.module(choices)
        return (module.fused_rhs if self.kind == "rhs" else module.fused_out), module, False

    def prepare(self, params: Mapping):
        """Validated numeric parameters and the function for their choices,
        cached on the dict and the identity of its values."""
        last_params, last_values, prepared = self._cache
        values = tuple(params.values())
        if (
            params is last_params
            and len(values) == len(last_values)
            and all(a is b for a, b in zip(values, last_values))
        ):
            return prepared
        checked = self.definition.validate(params)
        choices = tuple(checked[k] for k in self.definition.choice_keys)
        fn, module, compiled = self._functions(choices)
        vector = slot_values(module.PARAM_SLOTS, checked)
        if compiled:
            vector = np.asarray(vector, dtype=float)
        prepared = (fn, vector, module, compiled)
        self._cache = (params, values, prepared)
        return prepared

    def __call__(self, t, x, u, params):
        fn, p, module, compiled = self.prepare(params)
        size = self.n if self.kind == "rhs" else self.n_out
        if compiled:
            out = np.empty(size)
            xs = np.ascontiguousarray(x, dtype=float)  # one compiled signature
            status = fn(float(t), xs, p, out)
        else:
            out = [0.0] * size
            xs = x.tolist() if hasattr(x, "tolist") else list(x)
            status = fn(float(t), xs, p, out)
        if status:
            d = self.definition
            labels = d.state_labels if self.kind == "rhs" else d.output_labels
            raise status_error(int(status), float(t), module, labels, d.state_labels, list(xs), out)
        return out


def _compiled_on_disk(definition: LoopDefinition, choices: tuple) -> bool:
    """Whether numba's machine code of this loop is on disk (so using it
    costs no compilation)."""
    from wmr_control.engine.compiled import compiled_on_disk

    return bool(compiled_on_disk(definition, choices))


class FusedLoop(ct.NonlinearIOSystem):
    """A closed loop as one generated function (see :func:`fuse`).

    Attributes
    ----------
    definition : LoopDefinition
    initial_heading : float or None
        ``psir(0)`` (rad) of the loop's reference, when it has one.
    """

    def __init__(
        self,
        definition: LoopDefinition,
        params: dict,
        name: str,
        initial_heading: float | None = None,
        compiled="auto",
        recipe=None,
    ) -> None:
        self.compiled = compiled
        super().__init__(
            _Evaluator(definition, "rhs", compiled),
            _Evaluator(definition, "out", compiled),
            inputs=0,
            outputs=list(definition.output_labels),
            states=list(definition.state_labels),
            name=name,
            params=params,
        )
        self.definition = definition
        self.initial_heading = initial_heading
        self.recipe = recipe

    @property
    def switching_time_keys(self) -> tuple:
        return self.definition.switching_time_keys

    def __reduce__(self):
        if self.recipe is None:  # cloudpickle (Dask) can still send it whole
            return super().__reduce__()
        return (_rebuild, (self.recipe, dict(self.params), self.name, self.compiled))

    @property
    def source(self) -> str:
        """The generated Python source for the current ``params``' options."""
        module = self.definition.module(self.choices())
        return Path(module.__file__).read_text() if getattr(module, "__file__", None) else ""

    def choices(self, params: Mapping | None = None) -> tuple:
        checked = self.definition.validate({**self.params, **dict(params or {})})
        return tuple(checked[k] for k in self.definition.choice_keys)

    def all_choices(self) -> list[tuple]:
        """Every combination of the options (for tests and warm-up)."""
        options = []
        for key in self.definition.choice_keys:
            for pset in self.definition.param_sets:
                if key in pset.keys():
                    options.append(pset.param(key).choices)
                    break
        return list(itertools.product(*options))


def _rebuild(recipe, params, name, compiled):
    builder, kwargs = recipe
    return builder(**{**kwargs, "params": params, "name": name, "compiled": compiled})


def fuse(
    blocks: Sequence,
    *,
    params: Mapping | None = None,
    name: str = "fused_loop",
    compiled: bool | str = "auto",
    ignored=(),
    recipe=None,
) -> FusedLoop:
    """One generated system for a diagram of declared blocks.

    Parameters
    ----------
    blocks : sequence
        Declared blocks (``NonlinearIOSystem`` with ``.spec``, from the
        factories or :func:`wmr_control.engine.blocksystem.declared_block`),
        or ``(name, BlockSpec)`` pairs. Every input must be some block's
        output (a loop without external inputs).
    params : dict, optional
        Overrides of the blocks' parameters (each block's own ``params`` are
        the defaults).
    name : str
    compiled : {"auto", True, False}
        ``"auto"``: numba's machine code when it is already on disk, else
        the generated Python; ``True`` compiles if needed (10-20 s, once per
        machine); ``False`` always Python. Results agree to rounding.
    ignored : sequence of ParamSet, optional
        Keys a params dict may hold without this loop using them.
    recipe : (callable, kwargs), optional
        How to build this loop again (for pickling).

    Raises
    ------
    TypeError
        A block without a declaration (a plain ``ct.nlsys``): simulate that
        diagram as a block loop instead.
    ValueError
        An unconnected input, a repeated output, an algebraic loop (named).
    """
    parts, values, heading = [], {}, None
    for blk in blocks:
        if isinstance(blk, tuple):
            bname, spec = blk
            values.update(spec.params.defaults())
        else:
            spec = getattr(blk, "spec", None)
            if spec is None:
                raise TypeError(
                    f"block {getattr(blk, 'name', blk)!r} has no declaration: only declared "
                    "blocks can be fused (write it as a BlockSpec, or simulate the block loop)"
                )
            bname = blk.name
            values.update(blk.params)
            heading = getattr(blk, "initial_heading", heading)
        parts.append((bname, spec))
    if compiled not in ("auto", True, False):
        raise ValueError(
            f"compiled = {compiled!r} is invalid: allowed values are 'auto', True, False"
        )
    definition = _definition(tuple(parts), tuple(ignored))
    given = dict(params or {})
    checked = definition.validate({**values, **given})
    values.update({k: checked[k] for k in given if k in checked})
    values.update({k: v for k, v in given.items() if k not in checked})  # ignored keys
    for k in [k for k in values if k not in checked]:
        values.pop(k)
    return FusedLoop(definition, values, name, heading, compiled, recipe)


_DEFINITIONS: dict = {}
_DEFINITIONS_LOCK = threading.Lock()


def _definition(parts: tuple, ignored: tuple) -> LoopDefinition:
    key = (tuple((n, id(s)) for n, s in parts), tuple(map(id, ignored)))
    found = _DEFINITIONS.get(key)
    if found is not None and all(a is b for (_, a), (_, b) in zip(found.parts, parts)):
        return found
    with _DEFINITIONS_LOCK:
        definition = LoopDefinition(parts, ignored)
        _DEFINITIONS[key] = definition
    return definition
