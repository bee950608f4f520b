"""Declared blocks as one discrete-time controller: ``control.nlsys(..., dt=Ts)``.

A controller made of declarations (the kinematic law and the OASMC or ASMC,
:mod:`wmr_control.blocks`, or any block of your own) runs on a robot once
per sample. Discretisation is a transform of any declaration,
:func:`discretize` (:func:`discrete_spec` for a spec): the state update of
one sample

    x[k+1] = x[k] + Ts * x'(x[k], u[k])        (forward Euler of the rates)

becomes the declaration's update (``Declaration.discrete``); a block that is
discrete already (the backward difference of :func:`difference_spec`,
``x[k+1] = u[k]``; the sensors) keeps its own. The outputs at ``t_k`` are
computed from ``x[k]`` and the inputs at ``t_k`` and are held by the loop
until ``t_(k+1)`` (zero-order hold). :func:`discrete_program` connects such
blocks with :func:`wmr_control.engine.assemble.assemble` (external inputs:
the measured robot signals and the reference) into one program.

Why forward Euler (docs/embedded.md, "Discretisation"): the loop's
measurements exist only at the sample instants and its torques are held
constant between them, so the sampled loop is first order in ``Ts``
whatever the controller's update; a higher-order update (Runge–Kutta) needs
the measurements between samples, which a board does not have. Forward
Euler is explicit (one evaluation of the laws per sample, the cheapest on
a microcontroller), keeps every guard of the continuous laws where it was,
and converges to the continuous controller as ``Ts -> 0`` (order 1, as the
hold). The measured rate ``s'`` of the OASMC (``sdot="measured"``, an ideal
accelerometer in the continuous loop) is replaced by the backward difference
of the measured velocities: :func:`difference_spec` (``v_dot[k] = (v[k] -
v[k-1]) / Ts``), a discrete block with the previous samples as states.

The same :class:`DiscreteProgram` is printed as Python (the ``nlsys`` of
:func:`discrete_system`) and as C (:mod:`wmr_control.engine.ccode`): one
set of SymPy expressions, one common-subexpression elimination per stage.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import control as ct
import sympy as sm

from symbolic.program import Program, Stage
from wmr_control.core.parameters import Param, ParamSet, by_params
from wmr_control.engine.assemble import assemble
from wmr_control.engine.cache import cache_dir, python_function
from wmr_control.engine.declaration import (
    SAMPLE_PARAMS,
    SAMPLE_TIME_KEY,
    TS,
    BlockSpec,
    Declaration,
    signal_symbols,
)
from wmr_control.engine.evaluator import ProgramCall
from wmr_control.engine.generated import slot_values
from wmr_control.engine.ieee import ieee_step
from wmr_control.engine.status import program_view
from wmr_control.engine.values import check_values

__all__ = [
    "METHODS",
    "SAMPLE_PARAMS",
    "SAMPLE_TIME_KEY",
    "DiscreteProgram",
    "difference_spec",
    "discrete_spec",
    "discretize",
    "discrete_program",
    "discrete_system",
]

#: Discretisations of the controller's state rates.
METHODS = ("euler",)


def discretize(decl: Declaration, method: str = "euler") -> Declaration:
    """The discrete declaration of a continuous one (module doc): every state
    advanced by ``method`` over one sample, ``x[k+1] = x[k] + Ts x'(x[k],
    u[k])`` for forward Euler, its outputs at ``t_k`` unchanged (held until
    ``t_(k+1)``). A declaration that is discrete already is returned as it is.
    """
    if method not in METHODS:
        raise ValueError(f"method = {method!r} is invalid: allowed values are {METHODS}")
    if decl.discrete:
        return decl
    nxt = tuple(decl.symbols[n] + TS * rate for n, rate in zip(decl.states, decl.rate_exprs))
    return replace(decl, discrete=True, rate_exprs=nxt)


_DISCRETE_SPECS: dict = {}
_DISCRETE_LOCK = threading.Lock()


def discrete_spec(spec: BlockSpec, method: str = "euler") -> BlockSpec:
    """The spec whose every declaration is :func:`discretize` of ``spec``'s
    (one per spec and method, so its generated code is found again)."""
    if not isinstance(spec, BlockSpec):
        raise TypeError(f"spec must be a BlockSpec, got {type(spec).__name__}")
    if method not in METHODS:
        raise ValueError(f"method = {method!r} is invalid: allowed values are {METHODS}")
    found = _DISCRETE_SPECS.get((id(spec), method))
    if found is not None and found[0] is spec:
        return found[1]
    with _DISCRETE_LOCK:
        made = BlockSpec(
            spec.name,
            spec.params,
            lambda **choices: discretize(spec.declaration(tuple(choices.values())), method),
            key=None if spec.key is None else ("discrete", method, spec.key),
            doc=spec.doc,
        )
        _DISCRETE_SPECS[(id(spec), method)] = (spec, made)
    return made


def _declare_difference(signals: tuple) -> Declaration:
    names = (*signals, *(f"{s}_prev" for s in signals))
    s = signal_symbols(names)
    return Declaration(
        "difference",
        inputs=signals,
        states=tuple(f"{n}_prev" for n in signals),
        outputs=tuple(f"{n}_dot" for n in signals),
        output_exprs=[(s[n] - s[f"{n}_prev"]) / TS for n in signals],
        rate_exprs=[s[n] for n in signals],  # x[k+1] = u[k]: the previous sample
        initial_exprs=[s[n] for n in signals],  # the first difference is 0
        symbols=s,
        params=SAMPLE_PARAMS,
        equations="backward difference",
        discrete=True,
    )


_DIFF_SPECS: dict = {}


def difference_spec(signals: Sequence[str] = ("v", "psidot")) -> BlockSpec:
    """Backward differences ``<s>_dot = (s[k] - s[k-1]) / Ts`` of measured
    signals (a discrete block: states ``<s>_prev``, the previous samples)."""
    signals = tuple(signals)
    spec = _DIFF_SPECS.get(signals)
    if spec is None:
        spec = BlockSpec(
            "difference",
            SAMPLE_PARAMS,
            lambda: _declare_difference(signals),
            key=("difference", signals),
            doc="backward difference of measured signals",
        )
        _DIFF_SPECS[signals] = spec
    return spec


@dataclass(frozen=True)
class DiscreteProgram:
    """A discrete controller's program and what describes it.

    Attributes
    ----------
    name : str
    program : Program
        Arguments ``x = states + external inputs``, parameters the slots;
        results ``outputs + next states`` (``len(output_labels)`` then
        ``len(state_labels)``).
    state_labels, input_labels, output_labels : list of str
        ``<block>_<state>``; the external inputs; every block output.
    slots : list of (key, entry)
        The parameter vector (``sample_time`` among them).
    blocks : tuple of (name, BlockSpec, choices)
        The discrete specs (:func:`discrete_spec` of continuous ones).
    initial : dict
        ``{state label: Expr}``: each state's declared initial value in the
        program's parameter symbols and external-input symbols.
    roles : dict
        ``{state label: role}`` (:data:`~wmr_control.engine.declaration.ROLES`).
    method : str
        The state update of the continuous blocks (``"euler"``).
    """

    name: str
    program: Program
    state_labels: list
    input_labels: list
    output_labels: list
    slots: list
    blocks: tuple
    initial: dict
    roles: dict
    method: str = "euler"

    @property
    def guards(self) -> tuple:
        return self.program.guards

    @property
    def n_outputs(self) -> int:
        return len(self.output_labels)

    def param_sets(self) -> list[ParamSet]:
        """Every ParamSet of the blocks (once each, by prefix)."""
        out, seen = [], set()
        for pset in (*(spec.params for _, spec, _ in self.blocks), SAMPLE_PARAMS):
            keys = pset.keys()
            if keys not in seen:
                seen.add(keys)
                out.append(pset)
        return out

    def param(self, key: str) -> Param:
        """The :class:`Param` of a full key."""
        for pset in self.param_sets():
            if key in pset.keys():
                return pset.param(key)
        raise KeyError(f"{key!r} is not a parameter of {self.name!r}")

    def defaults(self, overrides: Mapping | None = None) -> dict:
        """Every parameter by full key (options included), defaults then
        validated ``overrides`` (:func:`~wmr_control.engine.values.check_values`);
        an option other than the program's is refused."""
        parts = [(bname, spec) for bname, spec, _ in self.blocks]
        fixed = {
            key: value
            for _, spec, choices in self.blocks
            for key, value in zip(spec.option_keys, choices)
        }
        where = f" for the discrete controller {self.name!r}"
        return check_values(
            parts, dict(overrides or {}), extra=(SAMPLE_PARAMS,), fixed=fixed, where=where
        )

    def vector(self, values: Mapping) -> list[float]:
        """The parameter vector of validated values by full key."""
        return slot_values(self.slots, values)

    def initial_state(self, values: Mapping, inputs: Mapping) -> list[float]:
        """The declared initial state from parameter ``values`` (by full key)
        and the first sample's external ``inputs`` (by name)."""
        subs = {sym: float(v) for sym, v in zip(self.program.parameters, self.vector(values))}
        for name, sym in zip(self.input_labels, self.program.state[len(self.state_labels) :]):
            if name in inputs:
                subs[sym] = float(inputs[name])
        return [float(self.initial[label].xreplace(subs)) for label in self.state_labels]


def _external_initial(bname: str, decl: Declaration, asm, external: set) -> list:
    """A discrete block's initial values in the assembly's symbols: its
    inputs must be external ones (a controller starts from what it measures)."""
    by_name = dict(zip(asm.external, asm.inputs))
    out = []
    for state, expr in zip(decl.states, decl.initial_exprs):
        rename = {}
        for name in decl.inputs:
            sym = decl.symbols[name]
            if sym in expr.free_symbols:
                if name not in external:
                    raise ValueError(
                        f"block {bname!r}: the initial value of {state!r} uses {name!r}, which "
                        "is computed by another block; a discrete program starts from its "
                        "external inputs and parameters only"
                    )
                rename[sym] = by_name[name]
        out.append(expr.xreplace(rename))
    return out


def discrete_program(
    blocks: Sequence[tuple[str, BlockSpec, tuple | Mapping | None]],
    *,
    external: Sequence[str],
    method: str = "euler",
    name: str = "controller",
) -> DiscreteProgram:
    """Connect declared blocks and discretise their states (module doc).

    Parameters
    ----------
    blocks : sequence of (name, BlockSpec, choices)
        ``choices`` as for :meth:`BlockSpec.declaration` (``None``: defaults).
        Continuous specs are discretised by ``method``
        (:func:`discrete_spec`); discrete ones keep their updates.
    external : sequence of str
        The inputs of the discrete controller (measurements and reference);
        every other input must be a block's output.
    method : {"euler"}
        Forward Euler of the rates (the module doc says why).
    name : str
        The program's (and the C library's) name.

    Returns
    -------
    DiscreteProgram
    """
    if method not in METHODS:
        raise ValueError(f"method = {method!r} is invalid: allowed values are {METHODS}")
    resolved = []
    decls = []
    for bname, spec, choices in blocks:
        if not isinstance(spec, BlockSpec):
            raise TypeError(f"block {bname!r}: expected a BlockSpec, got {type(spec).__name__}")
        if not isinstance(choices, tuple):
            choices = spec.choices(choices)
        if not spec.default.discrete:
            spec = discrete_spec(spec, method)
        decl = spec.declaration(choices)
        resolved.append((bname, spec, choices))
        decls.append((bname, decl))
    asm = assemble(decls, external=external)
    used_time = set()
    for stage in asm.stages:
        for expr in stage.exprs:
            used_time |= {s for s in expr.free_symbols if s.name == "t"}
    if used_time:
        raise ValueError(
            f"discrete controller {name!r}: a law depends on the time t; a sampled controller "
            "takes time only through its inputs"
        )
    slots = list(asm.slots)
    parameters = list(asm.parameters)
    if (SAMPLE_TIME_KEY, None) not in slots:
        slots.append((SAMPLE_TIME_KEY, None))
        parameters.append(TS)
    targets = [sm.Symbol(f"n_{label}", real=True) for label in asm.state_labels]
    update = Stage(f"state update ({method})", tuple(targets), tuple(asm.rates))
    program = Program(
        name,
        sm.Symbol("t", real=True),
        tuple(asm.states) + tuple(asm.inputs),
        tuple(parameters),
        tuple(asm.stages) + (update,),
        tuple(asm.outputs) + tuple(targets),
    )
    initial, roles = {}, {}
    external_set = set(external)
    labels = iter(asm.state_labels)
    for bname, decl in decls:
        for state, value in zip(decl.states, _external_initial(bname, decl, asm, external_set)):
            label = next(labels)
            initial[label] = value
            if state in decl.roles:
                roles[label] = decl.roles[state]
    return DiscreteProgram(
        name=name,
        program=program,
        state_labels=list(asm.state_labels),
        input_labels=list(asm.external),
        output_labels=list(asm.output_labels),
        slots=slots,
        blocks=tuple(resolved),
        initial=initial,
        roles=roles,
        method=method,
    )


_FUNCTIONS: dict = {}
_FUNCTIONS_LOCK = threading.Lock()


def python_step(dp: DiscreteProgram):
    """The Python function of a discrete program, ``fn(t, x, p, out) ->
    status`` (:func:`symbolic.program.program_source`), imported from a
    content-addressed file in the cache folder; a math error ends as IEEE
    arithmetic (and the C library) ends it (:func:`~wmr_control.engine.ieee.ieee_step`)."""
    found = _FUNCTIONS.get(id(dp))
    if found is not None and found[0] is dp:
        return found[1]
    fn = ieee_step(python_function(dp.program, cache_dir()))
    with _FUNCTIONS_LOCK:
        _FUNCTIONS[id(dp)] = (dp, fn)
    return fn


class _Evaluator:
    """Outputs and next state of a discrete program, evaluated together and
    kept per thread for the calls python-control makes with the same
    arguments (``outfcn`` then ``updfcn``)."""

    def __init__(self, dp: DiscreteProgram, sample_time: float, name: str) -> None:
        self.dp, self.name = dp, name
        self.sample_time = sample_time
        self.fn = python_step(dp)
        self.n_out, self.n_states = dp.n_outputs, len(dp.state_labels)
        self.labels = [*dp.output_labels, *(f"{s}[k+1]" for s in dp.state_labels)]
        self.arg_labels = [*dp.state_labels, *dp.input_labels]
        self._vector = by_params(self._prepare)
        self.call = ProgramCall(program_view(dp.program), self.labels, self.arg_labels)

    def _prepare(self, params: Mapping):
        values = self.dp.defaults({k: v for k, v in params.items()})
        ts = values[SAMPLE_TIME_KEY]
        if ts != self.sample_time:
            raise ValueError(
                f"{SAMPLE_TIME_KEY} = {ts!r} is invalid: this discrete block has dt = "
                f"{self.sample_time!r} s; build another one for another sample time"
            )
        return self.dp.vector(values)

    def evaluate(self, t, x, u, params) -> list:
        vector = self._vector(params)
        xs = [float(v) for v in x] + [float(v) for v in u]
        if len(xs) != len(self.arg_labels):
            raise ValueError(
                f"discrete controller {self.name!r}: expected {self.n_states} states and "
                f"{len(self.dp.input_labels)} inputs {self.dp.input_labels}, got {len(x)} and "
                f"{len(u)} values"
            )
        return self.call(self.fn, t, xs, vector)

    def output(self, t, x, u, params):
        return self.evaluate(t, x, u, params)[: self.n_out]

    def update(self, t, x, u, params):
        return self.evaluate(t, x, u, params)[self.n_out :]


def discrete_system(
    dp: DiscreteProgram,
    sample_time: float,
    params: Mapping | None = None,
    *,
    name: str | None = None,
) -> ct.NonlinearIOSystem:
    """The python-control discrete block of a :class:`DiscreteProgram`.

    Parameters
    ----------
    dp : DiscreteProgram
    sample_time : float
        ``Ts`` (s), > 0: the block's ``dt`` and the parameter ``sample_time``.
    params : dict, optional
        Overrides by full key, validated here (key, value and range named).
    name : str, optional

    Returns
    -------
    NonlinearIOSystem
        ``dt = sample_time``; ``updfcn`` gives ``x[k+1]``, ``outfcn`` the
        outputs at ``t_k``; ``params`` holds every parameter by full key.
        ``sys.program`` is ``dp``; ``sys.step_function`` the generated
        function (``fn(t, x, p, out) -> status``).
    """
    params = dict(params or {})
    ts = SAMPLE_PARAMS.param("time").check(SAMPLE_TIME_KEY, sample_time)
    given = params.get(SAMPLE_TIME_KEY, ts)
    if given != ts:
        raise ValueError(
            f"{SAMPLE_TIME_KEY} = {given!r} is invalid: it must equal sample_time = {ts!r}"
        )
    params[SAMPLE_TIME_KEY] = ts
    defaults = dp.defaults(params)
    name = dp.name if name is None else name
    ev = _Evaluator(dp, ts, name)
    sys = ct.nlsys(
        ev.update,
        ev.output,
        inputs=list(dp.input_labels),
        outputs=list(dp.output_labels),
        states=list(dp.state_labels),
        dt=ts,
        name=name,
        params=defaults,
    )
    sys.program = dp
    sys.step_function = ev.fn
    sys.evaluator = ev
    return sys
