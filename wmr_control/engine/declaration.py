"""One definition per block: a block declared once, in SymPy.

A :class:`Declaration` holds everything a block is: its named inputs, states
and outputs, its parameters (a :class:`~wmr_control.core.parameters.ParamSet`
with units, ranges and equation numbers), the SymPy expressions of its state
rates and outputs, named intermediate signals, guards (a condition, a
message, a signal), the parameters that are switching times, and a check of
its parameter values that no single range expresses.

A :class:`BlockSpec` is a block with discrete options: the parameters of kind
``"choice"`` of its ``ParamSet`` (``kin_saturation``, ``plant_friction_mode``)
select one declaration each; the signals and parameters are the same for
every choice. From one spec come

- the ``control.NonlinearIOSystem`` block (:func:`wmr_control.engine.blocksystem.declared_block`),
- its stages in a fused loop (:mod:`wmr_control.engine.assemble`, which
  connects declarations by signal names, as ``control.interconnect`` does),
- the numba machine code of the batch engine and Monte Carlo (through the
  fused loop).

A user's own block written this way reaches all of them::

    import sympy as sm
    from wmr_control.core.parameters import Param, ParamSet
    from wmr_control.engine.declaration import BlockSpec, Declaration, signal_symbols

    PD = ParamSet("pd", [Param("kp", 20.0, "N m s/m", "gain on the speed error")])

    def build(**choices):
        s = signal_symbols(["v", "v_d"])
        kp = PD.symbol("kp")
        tau = kp * (s["v_d"] - s["v"]) / 2
        return Declaration("pd", inputs=("v", "v_d"), outputs=("tau_R_cmd", "tau_L_cmd"),
                           output_exprs=(tau, tau), symbols=s, params=PD)

    pd = BlockSpec("pd", PD, build)

Symbols: an input or a state ``v`` is the real symbol named ``v`` (the
:func:`signal_symbols` helper); a parameter is :meth:`ParamSet.symbol`
(a symbol named ``P_<key>``, or a matrix of them); time is :data:`TIME`.
The short form, :class:`wmr_control.engine.builder.Block` (``wc.Block``),
declares the same in one call per signal, each returning its symbol.

A declaration is checked on entry (as ``sympy.physics.mechanics``'
``System.add_*``): each mistake is a one-line ``ValueError`` naming the
declaration and the symbol, at construction --- a symbol it does not
define; an input, state or internal whose symbol is another's (an internal
``v`` would silently redefine the input ``v``), the time's or a
parameter's; an output that is also an input; a condition (``v > 1``,
``And(...)``) as an output, rate, internal, initial value or guard value;
a guard whose value is a constant: ``>= 0`` always holds and the guard is
dropped, ``< 0`` (or NaN) would fail at every call and is an error; a jump
in time (a ``Piecewise`` condition or a ``Heaviside`` in the time and the
parameters only) in a declaration without ``switching_times``, which the
integrator would step across without a restart.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import sympy as sm

from symbolic.program import Guard
from wmr_control.core.parameters import Param, ParamSet

__all__ = [
    "Constraint",
    "ROLES",
    "SAMPLE_PARAMS",
    "SAMPLE_TIME_KEY",
    "TIME",
    "TS",
    "BlockSpec",
    "Declaration",
    "Guard",
    "cached_factory",
    "checked_guard",
    "signal_symbols",
]

#: The time symbol of every declaration.
TIME = sm.Symbol("t", real=True)

#: The sample time, a parameter of every discrete block (key ``sample_time``):
#: a discrete declaration's updates may use its symbol :data:`TS`.
SAMPLE_PARAMS = ParamSet(
    "sample",
    [Param("time", 0.005, "s", "sample time Ts of the discrete blocks (one update per Ts)")],
)
SAMPLE_TIME_KEY = SAMPLE_PARAMS.key("time")
TS = SAMPLE_PARAMS.symbol("time")

#: What a state's role tells the loops that start it: ``"gain"``, an adaptive
#: gain (``initial_state(..., gain0=g)`` starts every gain at ``g``);
#: ``"integral"``, the integral of an integral sliding variable
#: (``s0="paper"`` starts it at 0 instead of its declared initial value).
ROLES = ("gain", "integral")


def cached_factory(fn):
    """Cache a spec factory on its arguments as bound to its signature, so
    ``plant_spec()``, ``plant_spec(WMRVariant())`` and
    ``plant_spec(description=WMRVariant())`` are one spec (thread-safe)."""
    import functools
    import inspect

    signature = inspect.signature(fn)
    made: dict = {}
    lock = threading.Lock()

    @functools.wraps(fn)
    def factory(*args, **kwargs):
        bound = signature.bind(*args, **kwargs)
        bound.apply_defaults()
        key = tuple(bound.arguments.items())
        found = made.get(key)
        if found is None:
            with lock:
                found = made.get(key)
                if found is None:
                    found = made[key] = fn(*bound.args, **bound.kwargs)
        return found

    factory.cache_clear = made.clear
    return factory


def signal_symbols(names: Iterable[str]) -> dict[str, sm.Symbol]:
    """``{name: Symbol(name, real=True)}``: the symbols of inputs and states."""
    return {name: sm.Symbol(name, real=True) for name in names}


def _expr(value, what: str) -> sm.Expr:
    """A SymPy expression or a number; never a string (nothing is parsed)."""
    if isinstance(value, sm.Basic):
        return value
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return sm.Integer(value) if isinstance(value, int) else sm.Float(value)
    raise TypeError(f"{what} must be a SymPy expression or a number, got {value!r}")


_CONDITIONS = (
    sm.core.relational.Relational,
    sm.logic.boolalg.BooleanFunction,
    sm.logic.boolalg.BooleanAtom,
)


def _is_condition(expr) -> bool:
    """A relational or a boolean (``v > 1``, ``And(...)``, ``true``): a truth
    value, not a number (a Symbol is a SymPy Boolean too, and is not one)."""
    return isinstance(expr, _CONDITIONS)


def checked_guard(guard: Guard, where: str) -> Guard | None:
    """A guard checked on entry: a boolean value (``v > 1``: a guard holds
    while its value is ``>= 0``, it is no condition) is refused; a constant
    value (no free symbols) is decided now: ``>= 0`` always holds, so the
    guard is dropped with no effect (None); ``< 0`` (or NaN, or complex)
    would fail at every call, so it is a ``ValueError`` naming ``where``."""
    value = guard.value
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = sm.Float(value)
    if not isinstance(value, sm.Basic):  # nothing is parsed: a string is refused
        raise TypeError(f"{where}: guard {guard.message!r} needs a SymPy expression or a number")
    if _is_condition(value):
        raise ValueError(
            f"{where}: guard {guard.message!r} has the boolean value {value}: a guard's "
            "value is a number that must stay >= 0 (write v - 1, not v > 1)"
        )
    if value.free_symbols:
        return guard
    try:
        number = complex(sm.N(value))
    except (TypeError, ValueError):  # zoo, an undefined value
        number = complex(float("nan"))
    if number.imag == 0 and number.real >= 0:
        return None
    raise ValueError(
        f"{where}: guard {guard.message!r} has the constant value {value}, not >= 0: it "
        "would fail at every call"
    )


def _time_jump(expr, timed: set):
    """A condition of ``expr`` that switches at a time (a ``Piecewise``
    condition or a ``Heaviside`` argument in the time and parameters only,
    the time among them), or None. Conditions that read a signal too are
    state events, not time events, and pass."""
    for node in expr.atoms(sm.Piecewise, sm.Heaviside):
        tests = [c for _, c in node.args] if isinstance(node, sm.Piecewise) else [node.args[0]]
        for test in tests:
            free = getattr(test, "free_symbols", set())
            if TIME in free and free <= timed:
                return test
    return None


def _as_tuple(items) -> tuple:
    if isinstance(items, sm.MatrixBase):
        return tuple(items)
    return tuple(items)


@dataclass(frozen=True)
class Constraint:
    """A rule between a block's parameters, written as data so that code
    that cannot call the block's Python ``validate`` (the generated C
    library) checks it too.

    Attributes
    ----------
    name : str
        An identifier (the C macro ``<PREFIX>_BAD_RULE_<NAME>``).
    kind : {"ratio", "symmetric", "min_eigenvalue", "condition"}
        ``"ratio"``: ``low < keys[0] / keys[1] < high`` (either bound may be
        None); ``"symmetric"``: the matrix ``keys[0]`` equals its transpose
        (``numpy.allclose``'s tolerances); ``"min_eigenvalue"``: the
        smallest eigenvalue of the symmetric ``keys[0]`` is ``> low``
        (``>= low`` with ``inclusive``); ``"condition"``: ``matrix`` (SymPy,
        in the parameter symbols) is invertible with condition number
        ``< high``.
    keys : tuple of str
        Full parameter keys.
    message : str
        What is wrong when it fails.
    """

    name: str
    kind: str
    keys: tuple = ()
    message: str = ""
    low: float | None = None
    high: float | None = None
    inclusive: bool = False
    matrix: Any = None

    KINDS = ("ratio", "symmetric", "min_eigenvalue", "condition")

    def __post_init__(self) -> None:
        if self.kind not in self.KINDS:
            raise ValueError(f"Constraint {self.name}: kind = {self.kind!r}, allowed {self.KINDS}")

    @property
    def subject(self) -> str:
        """What the rule is about, for messages (``oasmc_alpha/oasmc_beta``, ``oasmc_R``)."""
        return "/".join(self.keys[:2]) if self.kind == "ratio" else self.keys[0]

    def check(self, values: Mapping) -> None:
        """Raise ValueError naming the parameters, their values and the rule
        when ``values`` (by full key) break it. A ``"condition"`` rule needs
        its matrix evaluated numerically: its block's ``validate`` checks it
        (with a diagnosis of the cause), this method refuses to guess."""
        if self.kind == "condition":
            raise NotImplementedError(f"{self.name}: a condition rule is checked by its block")
        # one definition of the rule, printed to Python here and to C
        # (wmr_control.engine.rules; the C library's check_params)
        from wmr_control.engine.rules import holds

        ok, value = holds(self, values)
        if ok:
            return
        if self.kind == "ratio":
            a, b = (float(values[k]) for k in self.keys[:2])
            raise ValueError(
                f"{self.subject} = {a:g}/{b:g} = {value:.4g} is invalid: {self.message}"
            )
        mat = [[float(v) for v in row] for row in values[self.keys[0]]]
        raise ValueError(f"{self.subject} = {mat} is invalid: {self.message}")


@dataclass(frozen=True, eq=False)
class Declaration:
    """A block, declared once (module docstring).

    Attributes
    ----------
    name : str
        The default block name (``"kinematic"``); states are labelled
        ``<block name>_<state>`` in a loop.
    inputs, states, outputs : tuple of str
        Signal names. An output may be a state (its expression is the state's
        symbol).
    output_exprs, rate_exprs : tuple of Expr
        One per output and one per state, in the symbols of the inputs, the
        states, the internals, the parameters and :data:`TIME`.
    symbols : Mapping
        The symbol of every input and state name.
    params : ParamSet
        The block's parameters; :meth:`ParamSet.symbol` gives their symbols.
    internals : tuple of (Symbol, Expr)
        Intermediate signals, in order; later expressions use their symbols
        (a law's parts computed once, a guarded denominator).
    guards : tuple of Guard
        Checked where their signals are known: the block fails with the
        guard's message and signal unless ``guard.value >= 0``.
    switching_times : tuple of str
        Parameter keys holding times (s) at which the expressions jump
        (``Piecewise`` in :data:`TIME`); simulations restart there.
    constraints : tuple of Constraint
        The rules between parameters that ``validate`` checks, as data, for
        the code generators that cannot call Python (the C library's
        ``check_params``, :mod:`wmr_control.engine.ccode`).
    validate : callable, optional
        ``validate(values)`` with the validated values by full key; raises
        ``ValueError`` for a combination no single range refuses.
    equations : str
        The paper's equation numbers, for stage names and messages.
    discrete : bool
        ``True``: the block is sampled (Drake's ``time_period``): each
        ``rate_exprs`` entry is the state's next value ``x[k+1]`` in the
        values at ``t_k`` (it may use the sample time :data:`TS`), and the
        outputs at ``t_k`` are held until ``t_(k+1)``. A continuous block
        becomes one by :func:`wmr_control.engine.discretize.discretize`.
    initial_exprs : tuple of Expr
        One per state: its value at the start, in the block's inputs (their
        values at the first instant: a controller starts from what it first
        measures) and parameters; default 0 for every state.
    units : dict
        ``{signal or state name: unit}`` (``"m/s"``), for docs, C comments
        and tables.
    roles : dict
        ``{state: role}`` with a role of :data:`ROLES` (how ``gain0`` and
        ``s0`` of the loops' initial states apply).
    """

    name: str
    inputs: tuple = ()
    states: tuple = ()
    outputs: tuple = ()
    output_exprs: tuple = ()
    rate_exprs: tuple = ()
    symbols: Mapping = field(default_factory=dict)
    params: ParamSet = field(default_factory=lambda: ParamSet("", []))
    internals: tuple = ()
    guards: tuple = ()
    switching_times: tuple = ()
    validate: Callable[[dict], None] | None = None
    equations: str = ""
    constraints: tuple = ()
    discrete: bool = False
    initial_exprs: tuple = ()
    units: Mapping = field(default_factory=dict)
    roles: Mapping = field(default_factory=dict)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        for attr in ("inputs", "states", "outputs", "output_exprs", "rate_exprs"):
            set_(self, attr, _as_tuple(getattr(self, attr)))
        where = f"declaration {self.name!r}"
        set_(
            self,
            "internals",
            tuple((s, _expr(e, f"{where}: internal {s}")) for s, e in self.internals),
        )
        set_(
            self,
            "output_exprs",
            tuple(_expr(e, f"{where}: output expression") for e in self.output_exprs),
        )
        set_(
            self,
            "rate_exprs",
            tuple(_expr(e, f"{where}: rate expression") for e in self.rate_exprs),
        )
        initial = _as_tuple(self.initial_exprs) or (sm.S.Zero,) * len(self.states)
        set_(self, "initial_exprs", tuple(_expr(e, f"{where}: initial value") for e in initial))
        set_(self, "units", dict(self.units))
        set_(self, "roles", dict(self.roles))
        set_(self, "guards", tuple(self._checked_guards()))
        self._check()

    def _checked_guards(self):
        """The guards, each checked on entry (:func:`checked_guard`)."""
        for guard in self.guards:
            kept = checked_guard(guard, f"declaration {self.name!r}")
            if kept is not None:
                yield kept

    def _check(self) -> None:
        where = f"declaration {self.name!r}"
        if len(self.output_exprs) != len(self.outputs):
            raise ValueError(
                f"{where}: {len(self.outputs)} outputs {list(self.outputs)} but "
                f"{len(self.output_exprs)} output expressions"
            )
        if len(self.rate_exprs) != len(self.states):
            raise ValueError(
                f"{where}: {len(self.states)} states {list(self.states)} but "
                f"{len(self.rate_exprs)} rate expressions"
            )
        if len(self.initial_exprs) != len(self.states):
            raise ValueError(
                f"{where}: {len(self.states)} states {list(self.states)} but "
                f"{len(self.initial_exprs)} initial values"
            )
        for state, role in self.roles.items():
            if state not in self.states or role not in ROLES:
                raise ValueError(
                    f"{where}: roles[{state!r}] = {role!r} is invalid: keys are its states "
                    f"{list(self.states)}, values one of {ROLES}"
                )
        for label, names in (("inputs", self.inputs), ("states", self.states)):
            if len(set(names)) != len(names):
                raise ValueError(f"{where}: {label} {list(names)} repeat a name")
        if len(set(self.outputs)) != len(self.outputs):
            raise ValueError(f"{where}: outputs {list(self.outputs)} repeat a name")
        both = set(self.inputs) & set(self.states)
        if both:
            raise ValueError(f"{where}: {sorted(both)} are both inputs and states")
        for name in self.outputs:
            if name in self.inputs:
                raise ValueError(
                    f"{where}: output {name!r} is also one of its inputs: a signal has one "
                    "source (give the output another name)"
                )
        missing = [n for n in (*self.inputs, *self.states) if n not in self.symbols]
        if missing:
            raise ValueError(f"{where}: no symbol for {missing} (see signal_symbols)")
        params = set(self.params.all_symbols())
        signal_of: dict = {}
        for kind, names in (("input", self.inputs), ("state", self.states)):
            for name in names:
                sym = self.symbols[name]
                if sym == TIME or sym == TS or sym in params:
                    what = "the time t" if sym == TIME else f"the parameter symbol {sym}"
                    raise ValueError(f"{where}: the symbol of {kind} {name!r} is {what}")
                if sym in signal_of:
                    raise ValueError(
                        f"{where}: {kind} {name!r} has the symbol {sym} of "
                        f"{signal_of[sym]}: give each signal its own symbol"
                    )
                signal_of[sym] = f"{kind} {name!r}"
        for sym, _ in self.internals:
            if sym in signal_of:
                raise ValueError(
                    f"{where}: internal {sym} would redefine its {signal_of[sym]}: "
                    "give the internal another name"
                )
            if sym == TIME or sym == TS or sym in params:
                what = "the time t" if sym == TIME else f"the parameter symbol {sym}"
                raise ValueError(f"{where}: internal {sym} would redefine {what}")
            signal_of[sym] = f"internal {sym}"
        for key in self.switching_times:
            if key not in self.params.keys():
                raise ValueError(f"{where}: switching time {key!r} is not one of its parameters")
        allowed = {TIME, *(self.symbols[n] for n in (*self.inputs, *self.states))}
        allowed |= params
        if self.discrete:
            allowed.add(TS)
        start = {*(self.symbols[n] for n in self.inputs), *params}
        for name, expr in zip(self.states, self.initial_exprs):
            if _is_condition(expr):
                raise ValueError(
                    f"declaration {self.name!r}: the initial value of state {name!r} is the "
                    f"condition {expr}, not a number"
                )
            strangers = expr.free_symbols - start - ({TS} if self.discrete else set())
            if strangers:
                raise ValueError(
                    f"declaration {self.name!r}: the initial value of state {name!r} uses "
                    f"{sorted(map(str, strangers))}: it may use the block's inputs (at the "
                    "first instant) and its parameters only"
                )
        timed = params | {TIME, TS}
        rate = "the update of state" if self.discrete else "the rate of state"
        for sym, expr in self.internals:
            self._refuse_strangers(expr, allowed, f"internal {sym}", timed)
            allowed.add(sym)
        for name, expr in zip(self.outputs, self.output_exprs):
            self._refuse_strangers(expr, allowed, f"output {name!r}", timed)
        for name, expr in zip(self.states, self.rate_exprs):
            self._refuse_strangers(expr, allowed, f"{rate} {name!r}", timed)
        for guard in self.guards:
            self._refuse_strangers(sm.S.Zero + guard.value, allowed, f"guard {guard.message!r}")

    def _refuse_strangers(self, expr, allowed: set, what: str, timed: set | None = None) -> None:
        """Refuse a symbol the declaration does not define; with ``timed``
        (the symbols of time events: the time and the parameters), also a
        boolean value and a jump in time the integrator would not see."""
        free = expr.free_symbols
        strangers = free - allowed
        if strangers:
            names = sorted(map(str, strangers))
            raise ValueError(
                f"declaration {self.name!r}: {what} uses {names}, which are neither its "
                "inputs, states, internals, parameters (ParamSet.symbol) nor the time t"
            )
        if timed is None:
            return
        if _is_condition(expr):
            raise ValueError(
                f"declaration {self.name!r}: {what} is the condition {expr}, not a number "
                "(use sm.Piecewise((1, cond), (0, True)) for a 0/1 signal)"
            )
        if TIME in free and not self.switching_times:
            jump = _time_jump(expr, timed)
            if jump is not None:
                raise ValueError(
                    f"declaration {self.name!r}: {what} jumps in time at {jump} but the "
                    "declaration has no switching_times: the integrator would step across "
                    "the jump; give the time as a parameter and name it in switching_times"
                )

    def feedthrough(self) -> dict[str, tuple[str, ...]]:
        """The inputs each output depends on directly (through internals,
        not through states): ``{}`` entries are outputs of the state alone."""
        by_symbol = {self.symbols[n]: n for n in self.inputs}
        reads: dict = {}
        for sym, expr in self.internals:
            found = set()
            for f in expr.free_symbols:
                if f in by_symbol:
                    found.add(by_symbol[f])
                found |= reads.get(f, set())
            reads[sym] = found
        out = {}
        for name, expr in zip(self.outputs, self.output_exprs):
            found = set()
            for f in expr.free_symbols:
                if f in by_symbol:
                    found.add(by_symbol[f])
                found |= reads.get(f, set())
            out[name] = tuple(n for n in self.inputs if n in found)
        return out

    @property
    def input_symbols(self) -> tuple:
        return tuple(self.symbols[n] for n in self.inputs)

    @property
    def state_symbols(self) -> tuple:
        return tuple(self.symbols[n] for n in self.states)


class BlockSpec:
    """A declared block with its discrete options (module docstring).

    Parameters
    ----------
    name : str
        The default block name.
    params : ParamSet
        Every parameter; those of kind ``"choice"`` are the options.
    build : callable
        ``build(**choices) -> Declaration``, with one keyword per option
        (bare names: ``saturation="smooth"``).
    key : hashable, optional
        What identifies the generated code of this spec across processes
        (the factory's arguments, e.g. ``("kinematic", "smooth")``): a fused
        loop of specs that all have a key is loaded from the disk cache
        without building any expression. Without it, the code is generated
        in each process and addressed by its content.
    doc : str, optional
        One line for tables and ``repr``.
    """

    def __init__(
        self,
        name: str,
        params: ParamSet,
        build: Callable[..., Declaration],
        *,
        key: Any = None,
        doc: str = "",
    ) -> None:
        if not isinstance(params, ParamSet):
            raise TypeError(f"params must be a ParamSet, got {type(params).__name__}")
        if not callable(build):
            raise TypeError(f"build must be callable, got {build!r}")
        self.name = name
        self.params = params
        self._build = build
        self._key = key
        self.doc = doc
        self.options = tuple(p.name for p in params.params if p.kind == "choice")
        self._option_defaults = tuple(
            (params.key(p.name), p.default) for p in params.params if p.kind == "choice"
        )
        self._declarations: dict = {}
        self._lock = threading.Lock()

    def __repr__(self) -> str:
        return f"BlockSpec({self.name!r}, options={self.options})"

    @property
    def option_keys(self) -> tuple:
        """The full keys of the options (``kin_saturation`` …)."""
        return tuple(self.params.key(o) for o in self.options)

    def choices(self, values: Mapping | None = None) -> tuple:
        """The options' values from a dict of validated values by full key
        (defaults where absent)."""
        values = values or {}
        return tuple(values.get(key, default) for key, default in self._option_defaults)

    def declaration(self, choices: tuple | Mapping | None = None) -> Declaration:
        """The declaration for one choice of the options (default: defaults).

        ``choices`` is a tuple in the order of :attr:`options` or a dict by
        full key. Built once per choice (thread-safe).
        """
        if not isinstance(choices, tuple):
            choices = self.choices(choices)
        found = self._declarations.get(choices)
        if found is not None:
            return found
        with self._lock:
            found = self._declarations.get(choices)
            if found is None:
                for option, value in zip(self.options, choices):
                    self.params.param(option).check(self.params.key(option), value)
                found = self._build(**dict(zip(self.options, choices)))
                if not isinstance(found, Declaration):
                    raise TypeError(
                        f"block {self.name!r}: build() must return a Declaration, got "
                        f"{type(found).__name__}"
                    )
                self._check_same_signals(found)
                self._declarations[choices] = found
        return found

    def check(self, values: Mapping | None = None) -> dict:
        """Every parameter by full key: the defaults, then ``values``
        (full keys or bare names) validated, then the chosen declaration's
        own ``validate``; raises ``ValueError`` naming the key and value."""
        full = self.params.defaults(values)
        decl = self.declaration(self.choices(full))
        if decl.validate is not None:
            decl.validate(full)
        return full

    def _check_same_signals(self, new: Declaration) -> None:
        for other in self._declarations.values():
            for attr in ("inputs", "states", "outputs"):
                if getattr(other, attr) != getattr(new, attr):
                    raise ValueError(
                        f"block {self.name!r}: every choice of {self.options} must declare "
                        f"the same {attr}; got {list(getattr(new, attr))} and "
                        f"{list(getattr(other, attr))}"
                    )

    @property
    def default(self) -> Declaration:
        """The declaration of the default choices."""
        return self.declaration()

    @property
    def key(self):
        """The identity of this spec's generated code across processes, or
        ``None``: its code is then addressed by its own content (generated
        in every process, which costs little for a small block)."""
        return self._key
