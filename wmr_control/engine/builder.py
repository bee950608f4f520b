"""A block declared one call at a time: each call returns its SymPy symbol.

:class:`Block` is the short way to write a :class:`~wmr_control.engine.declaration.BlockSpec`,
in the spirit of do-mpc's ``Model.set_variable`` (declaring a variable
returns its symbol) and Drake's ``SymbolicVectorSystem`` (one declaration,
continuous or discrete)::

    import wmr_control as wc

    pd = wc.Block("pd", doc="PD on the wheel speeds")
    v, w, v_d, w_d = pd.inputs("v", "psidot", "v_d", "psidot_d")
    kv = pd.param("kv", 30.0, "N s", "gain on the speed error")
    kw = pd.param("kw", 2.0, "N m s", "gain on the yaw-rate error")
    U1, U2 = kv * (v_d - v), kw * (w_d - w)
    pd.outputs(tau_R_cmd=(U1 + U2) / 2, tau_L_cmd=(U1 - U2) / 2)
    loop = wc.closed_loop("sim1", controller=wc.declared_block(pd), fused=True)

A ``Block`` *is* a ``BlockSpec`` (a subclass): it goes wherever a spec goes
(:func:`~wmr_control.engine.blocksystem.declared_block`, :func:`~wmr_control.loop.fused.fuse`
as a ``(name, spec)`` pair, the batch engine through the fused loop). Its
:meth:`Block.build` is the :class:`~wmr_control.engine.declaration.Declaration`
of what was declared; the first use builds it, and from then on the block is
fixed (declaring more is an error naming the block).
"""

from __future__ import annotations

import keyword
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import sympy as sm

from wmr_control.core.parameters import Param, ParamSet
from wmr_control.engine.declaration import (
    ROLES,
    TIME,
    TS,
    BlockSpec,
    Declaration,
    Guard,
    _expr,
    _is_condition,
    checked_guard,
)

__all__ = ["Block", "BoundedParam"]

_KINDS = ("positive", "nonnegative", "real", "fraction", "scale", "odd", "matrix")


@dataclass(frozen=True)
class BoundedParam(Param):
    """A :class:`Param` with bounds of its own: ``low <= value <= high``
    (either may be None; entry by entry for a matrix), checked after the
    kind's own range, wherever the parameter is validated."""

    low: float | None = None
    high: float | None = None

    def check(self, key, value):
        value = super().check(key, value)
        arr = np.asarray(value, dtype=float)
        if (self.low is not None and np.any(arr < self.low)) or (
            self.high is not None and np.any(arr > self.high)
        ):
            lo = "-inf" if self.low is None else f"{self.low:g}"
            hi = "inf" if self.high is None else f"{self.high:g}"
            shown = arr.tolist() if isinstance(value, np.ndarray) else value
            raise ValueError(f"{key} = {shown!r} is invalid: must be in [{lo}, {hi}] ({self.unit})")
        return value


def _a(kind: str) -> str:
    return f"an {kind}" if kind[0] in "aeiou" else f"a {kind}"


class Block(BlockSpec):
    """A block declared call by call; every call returns its symbol.

    Parameters
    ----------
    name : str
        The block's name, an identifier. One naming rule holds for the
        block: its parameter keys are ``<name>_<param>`` (the ParamSet
        prefix is the block's name: ``pd_kv``), its states are labelled
        ``<name>_<state>`` in a loop (``pd_z``); its inputs and outputs are
        the loop's signal names as written (``v``, ``tau_R_cmd``), connected
        by name.
    doc : str, optional
        One line for tables and ``repr``.
    discrete : bool, optional
        ``True``: a sampled block (Drake's ``time_period``): :meth:`update`
        gives each state's next value ``x[k+1]``, which may use
        :attr:`sample_time`; ``False`` (default): :meth:`rate` gives each
        state's rate.
    key : hashable, optional
        What identifies this block's generated code across processes (see
        :class:`BlockSpec`); default None, the code addressed by its content.
        Give one only if it changes whenever the declaration does.
    equations : str, optional
        Equation numbers, for stage names and messages.

    Notes
    -----
    Names are identifiers, each used once in the block (inputs, states,
    internals and parameters share one namespace; ``t`` is the time). An
    output may repeat the name of a state or an internal only to output it
    (``pd.outputs(z)`` or ``pd.outputs(z=z)``), never the name of an input.
    Expressions may use the symbols declared before them, the time
    :attr:`time` and, in a discrete block, :attr:`sample_time`. The block
    has no discrete options (parameters of kind ``"choice"``): for those,
    write a :class:`BlockSpec` with its ``build(**choices)``; the long form
    (a ``Declaration`` returned by a ``BlockSpec``'s build function) works
    as before.
    """

    def __init__(
        self,
        name: str,
        *,
        doc: str = "",
        discrete: bool = False,
        key=None,
        equations: str = "",
    ) -> None:
        if not isinstance(name, str) or not name.isidentifier() or keyword.iskeyword(name):
            raise ValueError(f"Block {name!r}: the block's name must be an identifier")
        self.discrete = bool(discrete)
        self.equations = equations
        self._inputs: list[str] = []
        self._states: list[str] = []
        self._outputs: dict[str, sm.Expr] = {}
        self._internals: list[tuple[sm.Symbol, sm.Expr]] = []
        self._guards: list[Guard] = []
        self._param_list: list[Param] = []
        self._rates: dict[str, sm.Expr] = {}
        self._initial: dict[str, sm.Expr] = {}
        self._units: dict[str, str] = {}
        self._roles: dict[str, str] = {}
        self._switching: list[str] = []
        self._symbols: dict[str, sm.Symbol] = {}
        self._kind_of: dict[str, str] = {}  # every declared name -> what it is
        self._param_symbols: set = set()
        self._built = False
        super().__init__(name, ParamSet(name, []), self._declare, key=key, doc=doc)

    # -- what the block is -------------------------------------------------------

    def __repr__(self) -> str:
        kind = "discrete " if self.discrete else ""
        return (
            f"Block({self.name!r}, {kind}inputs={self._inputs}, states={self._states}, "
            f"outputs={list(self._outputs)}, params={list(self.params.keys())})"
        )

    @property
    def time(self) -> sm.Symbol:
        """The time symbol ``t`` (:data:`~wmr_control.engine.declaration.TIME`)."""
        return TIME

    @property
    def sample_time(self) -> sm.Symbol:
        """The sample time's symbol (:data:`~wmr_control.engine.declaration.TS`,
        the loop parameter ``sample_time``), for a discrete block's updates."""
        if not self.discrete:
            raise ValueError(
                f"block {self.name!r} is continuous: it has no sample time "
                "(Block(..., discrete=True) declares a sampled block)"
            )
        return TS

    def build(self) -> Declaration:
        """The :class:`Declaration` of what was declared (built once; the
        block is fixed from then on)."""
        return self.declaration()

    # -- declaring ---------------------------------------------------------------

    def input(self, name: str, unit: str | None = None) -> sm.Symbol:
        """Declare one input (a signal of the loop, by name); its symbol."""
        self._open()
        sym = self._new_signal(name, "input")
        self._inputs.append(name)
        if unit is not None:
            self._units[name] = str(unit)
        return sym

    def inputs(self, *names: str, units: Mapping | None = None) -> tuple:
        """Declare inputs; their symbols, in order (a tuple, even of one).
        ``units``: ``{input: unit}``."""
        units = dict(units or {})
        for extra in set(units) - set(names):
            raise ValueError(f"block {self.name!r}: units[{extra!r}]: {extra!r} is not given here")
        return tuple(self.input(n, units.get(n)) for n in names)

    def state(self, name: str, initial=0.0, unit: str | None = None, role: str | None = None):
        """Declare a state; its symbol.

        Parameters
        ----------
        initial : number or Expr
            Its value at the start, in the block's inputs (their values at
            the first instant) and parameters (declared before).
        unit : str, optional
        role : {"gain", "integral"}, optional
            How the loops' ``gain0`` and ``s0`` apply to it (:data:`ROLES`).
        """
        self._open()
        if role is not None and role not in ROLES:
            raise ValueError(
                f"block {self.name!r}: state {name!r} has role = {role!r}; allowed: {ROLES} or None"
            )
        start = _expr(initial, f"block {self.name!r}: the initial value of state {name!r}")
        if _is_condition(start):
            raise ValueError(
                f"block {self.name!r}: the initial value of state {name!r} is the condition "
                f"{start}, not a number"
            )
        inputs = {self._symbols[n] for n in self._inputs}
        strangers = start.free_symbols - inputs - self._param_symbols
        if strangers:
            raise ValueError(
                f"block {self.name!r}: the initial value of state {name!r} uses "
                f"{sorted(map(str, strangers))}: it may use the block's inputs and parameters"
            )
        sym = self._new_signal(name, "state")
        self._states.append(name)
        self._initial[name] = start
        if unit is not None:
            self._units[name] = str(unit)
        if role is not None:
            self._roles[name] = role
        return sym

    def rate(self, state, expr) -> None:
        """The rate ``d state / dt`` of a continuous block's state."""
        if self.discrete:
            raise ValueError(
                f"block {self.name!r} is discrete: give its states' next values with "
                "update(state, expr), not rate()"
            )
        self._set_next(state, expr, "rate")

    def update(self, state, expr) -> None:
        """The next value ``x[k+1]`` of a discrete block's state, in the
        values at ``t_k`` (it may use :attr:`sample_time`)."""
        if not self.discrete:
            raise ValueError(
                f"block {self.name!r} is continuous: give its states' rates with "
                "rate(state, expr), or declare Block(..., discrete=True)"
            )
        self._set_next(state, expr, "update")

    def internal(self, name: str, expr) -> sm.Symbol:
        """A named intermediate signal (computed once, in order); its symbol,
        for later expressions. Output it with ``outputs(e)``."""
        self._open()
        value = self._checked(expr, f"internal {name!r}")
        sym = self._new_signal(name, "internal")
        self._internals.append((sym, value))
        return sym

    def param(
        self,
        name: str,
        default,
        unit: str = "-",
        doc: str = "",
        *,
        kind: str | None = None,
        low: float | None = None,
        high: float | None = None,
        switching: bool = False,
    ):
        """Declare a parameter (key ``<block>_<name>``); its symbol, or a
        matrix of symbols for a matrix parameter.

        Parameters
        ----------
        default : float or array
            Its value unless a loop's ``params`` give another.
        unit, doc : str
        kind : str, optional
            A :class:`Param` kind: ``"positive"``, ``"nonnegative"``,
            ``"real"``, ``"fraction"``, ``"scale"``, ``"odd"`` or
            ``"matrix"``. Default: ``"matrix"`` for an array default,
            ``"real"`` when ``low`` or ``high`` is given, ``"nonnegative"``
            for a switching time, else ``"positive"`` (as :class:`Param`).
        low, high : float, optional
            Bounds of its own, ``low <= value <= high`` (:class:`BoundedParam`).
        switching : bool
            The parameter is a time (s) at which the expressions jump
            (``Piecewise`` in :attr:`time`): simulations restart there.
        """
        self._open()
        self._new_name(name, "parameter")
        if kind is None:
            if np.ndim(default) >= 1:
                kind = "matrix"
            elif low is not None or high is not None:
                kind = "real"
            else:
                kind = "nonnegative" if switching else "positive"
        if kind == "choice":
            raise ValueError(
                f"block {self.name!r}: parameter {name!r}: a Block has one declaration, so no "
                "option of kind 'choice'; write a BlockSpec with build(**choices) for options"
            )
        if kind not in _KINDS:
            raise ValueError(
                f"block {self.name!r}: parameter {name!r} has kind = {kind!r}; allowed: {_KINDS}"
            )
        if switching and kind == "matrix":
            raise ValueError(f"block {self.name!r}: switching time {name!r} must be a scalar")
        if kind == "matrix":
            default = np.asarray(default, dtype=float)
        for bound, label in ((low, "low"), (high, "high")):
            if bound is not None and not np.isfinite(bound):
                raise ValueError(f"block {self.name!r}: parameter {name!r}: {label} must be finite")
        if low is not None and high is not None and low > high:
            raise ValueError(f"block {self.name!r}: parameter {name!r}: low {low} > high {high}")
        if low is None and high is None:
            entry = Param(name, default, unit, doc, kind)
        else:
            entry = BoundedParam(name, default, unit, doc, kind, low=low, high=high)
        key = f"{self.name}_{name}"
        try:
            entry.check(key, default)
        except ValueError as err:
            raise ValueError(f"block {self.name!r}: the default of parameter {err}") from None
        self._param_list.append(entry)
        self.params = ParamSet(self.name, self._param_list)
        self._kind_of[name] = "parameter"
        if switching:
            self._switching.append(key)
        sym = self.params.symbol(name)
        self._param_symbols |= set(sym) if isinstance(sym, sm.MatrixBase) else {sym}
        return sym

    def guard(self, value, message: str, signal, quantity=None) -> None:
        """A check where its signals are known: the block fails with
        ``message`` (``{value}`` in it is replaced by ``quantity``, or the
        value) blaming ``signal`` (a name or a symbol) unless ``value >= 0``.
        A constant ``value >= 0`` always holds and is dropped; a constant
        ``< 0`` is an error now."""
        self._open()
        where = f"block {self.name!r}"
        if isinstance(signal, sm.Symbol):
            signal = signal.name
        if not isinstance(signal, str):
            raise TypeError(f"{where}: guard {message!r}: signal must be a name, got {signal!r}")
        guard = Guard(_expr(value, f"{where}: guard {message!r}"), str(message), signal)
        if checked_guard(guard, where) is None:  # a constant >= 0: always holds
            return
        value = self._checked(value, f"guard {message!r}")
        if quantity is not None:
            quantity = self._checked(quantity, f"guard {message!r}: its quantity")
        self._guards.append(Guard(value, str(message), signal, quantity))

    def outputs(self, *signals, units: Mapping | None = None, **named) -> None:
        """Declare outputs: ``name=expr`` keywords, or a state's or an
        internal's symbol (or name) to output it under its own name.
        ``units``: ``{output: unit}``."""
        self._open()
        items = []
        for sig in signals:
            label = sig.name if isinstance(sig, sm.Symbol) else sig
            if not isinstance(label, str) or self._kind_of.get(label) not in ("state", "internal"):
                raise ValueError(
                    f"block {self.name!r}: outputs({sig!r}): a positional output is a state or "
                    "an internal of the block; give others as name=expr"
                )
            items.append((label, self._symbols[label]))
        items += list(named.items())
        for name, expr in items:
            self._check_name(name, "output")
            if name in self._outputs:
                raise ValueError(f"block {self.name!r}: output {name!r} is declared twice")
            kind = self._kind_of.get(name)
            value = self._checked(expr, f"output {name!r}")
            if kind == "input":
                raise ValueError(
                    f"block {self.name!r}: output {name!r} is also an input: a signal has one "
                    "source (give the output another name)"
                )
            if kind is not None and not (
                kind in ("state", "internal") and value == self._symbols[name]
            ):
                raise ValueError(
                    f"block {self.name!r}: output {name!r} is already {_a(kind)} "
                    f"(an output may take a state's or an internal's name only to output it)"
                )
            self._outputs[name] = value
        for name, unit in dict(units or {}).items():
            if name not in self._outputs:
                raise ValueError(f"block {self.name!r}: units[{name!r}]: no such output")
            self._units[name] = str(unit)

    # -- helpers -----------------------------------------------------------------

    def _open(self) -> None:
        if self._built:
            raise ValueError(
                f"block {self.name!r} is already built (used in a loop, by declared_block or "
                "build()): declare everything before using the block"
            )

    def _check_name(self, name, what: str) -> None:
        if not isinstance(name, str) or not name.isidentifier() or keyword.iskeyword(name):
            raise ValueError(f"block {self.name!r}: {what} name {name!r} is not an identifier")
        if name == TIME.name:
            raise ValueError(
                f"block {self.name!r}: {what} name {name!r} is the time (use {self.name}.time)"
            )

    def _new_name(self, name, what: str) -> None:
        self._check_name(name, what)
        if name in self._kind_of:
            raise ValueError(
                f"block {self.name!r}: {what} name {name!r} is already {_a(self._kind_of[name])}"
            )
        if name in self._outputs:
            raise ValueError(f"block {self.name!r}: {what} name {name!r} is already an output")

    def _new_signal(self, name: str, what: str) -> sm.Symbol:
        self._new_name(name, what)
        sym = sm.Symbol(name, real=True)
        self._kind_of[name] = what
        self._symbols[name] = sym
        return sym

    def _known(self) -> set:
        known = set(self._symbols.values()) | self._param_symbols | {TIME}
        if self.discrete:
            known.add(TS)
        return known

    def _checked(self, expr, what: str) -> sm.Expr:
        """An expression of this block, checked at the call that gives it."""
        value = _expr(expr, f"block {self.name!r}: {what}")
        if _is_condition(value):
            raise ValueError(
                f"block {self.name!r}: {what} is the condition {value}, not a number "
                "(use sm.Piecewise((1, cond), (0, True)) for a 0/1 signal)"
            )
        strangers = value.free_symbols - self._known()
        if strangers:
            extra = " (the sample time is a discrete block's)" if TS in strangers else ""
            raise ValueError(
                f"block {self.name!r}: {what} uses {sorted(map(str, strangers))}, not declared "
                f"in this block (yet){extra}: declare inputs, states, parameters and internals "
                "before the expressions that use them"
            )
        return value

    def _set_next(self, state, expr, what: str) -> None:
        self._open()
        label = state.name if isinstance(state, sm.Symbol) else state
        if self._kind_of.get(label) != "state":
            raise ValueError(f"block {self.name!r}: {what}({state!r}): not a state of the block")
        if label in self._rates:
            raise ValueError(f"block {self.name!r}: the {what} of state {label!r} is given twice")
        self._rates[label] = self._checked(expr, f"the {what} of state {label!r}")

    def _declare(self) -> Declaration:
        missing = [s for s in self._states if s not in self._rates]
        if missing:
            how = "update" if self.discrete else "rate"
            raise ValueError(
                f"block {self.name!r}: state {missing[0]!r} has no {how} "
                f"({self.name}.{how}({missing[0]}, expr))"
            )
        decl = Declaration(
            self.name,
            inputs=tuple(self._inputs),
            states=tuple(self._states),
            outputs=tuple(self._outputs),
            output_exprs=tuple(self._outputs.values()),
            rate_exprs=tuple(self._rates[s] for s in self._states),
            symbols={n: self._symbols[n] for n in (*self._inputs, *self._states)},
            params=self.params,
            internals=tuple(self._internals),
            guards=tuple(self._guards),
            switching_times=tuple(self._switching),
            equations=self.equations,
            discrete=self.discrete,
            initial_exprs=tuple(self._initial[s] for s in self._states),
            units=dict(self._units),
            roles=dict(self._roles),
        )
        self._built = True
        return decl
