"""Declared, validated block parameters.

Every block declares its parameters once, as :class:`Param` entries with a
default, a unit and an allowed range. :class:`ParamSet` turns them into the
``params`` dict of a ``control.NonlinearIOSystem`` (keys prefixed by the block's
role, because python-control merges all blocks' ``params`` into one namespace
after ``interconnect``) and validates a dict at simulation time, naming the bad
key, its value and the allowed range.

Validation is cached on the *content* of the dict (a snapshot of its items,
compared by identity and, for arrays and lists, by value): python-control
hands a block the same dict for a whole simulation, so the check runs once
per simulation, and a dict changed in place is validated again.

A key that no block of a loop has (``plnt_M``) is refused for the whole
loop (:func:`unknown_keys_error`, naming the nearest known key) by
``closed_loop``, the fused loop and ``simulate``.
"""

from __future__ import annotations

import copy
import difflib
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import sympy as sm

__all__ = [
    "Param",
    "ParamSet",
    "Snapshot",
    "by_params",
    "check_scalar",
    "nearest_key",
    "unknown_keys_error",
]

_RANGES = {
    "positive": ("> 0", lambda v: v > 0),
    "nonnegative": (">= 0", lambda v: v >= 0),
    "real": ("finite", lambda v: True),
    "fraction": ("in [0, 1)", lambda v: 0 <= v < 1),
    "scale": ("> 0 (a factor)", lambda v: v > 0),
}


@dataclass(frozen=True)
class Param:
    """One parameter of a block.

    Attributes
    ----------
    name : str
        The name without the block prefix (``"M"``, ``"alpha"`` …).
    default : float, str or array
        The paper's value where it gives one.
    unit : str
        SI unit (``"kg"``, ``"N m"``, ``"-"``).
    doc : str
        What it is, with the paper's equation or table.
    kind : str
        ``positive``, ``nonnegative``, ``real``, ``fraction``, ``scale``,
        ``choice``, ``odd`` (odd positive integer) or ``matrix``.
    choices : tuple of str
        Allowed values for ``kind="choice"``.
    """

    name: str
    default: Any
    unit: str
    doc: str
    kind: str = "positive"
    choices: tuple = ()

    def check(self, key: str, value: Any) -> Any:
        """Return ``value`` converted, or raise ``ValueError`` naming ``key``."""
        if self.kind == "choice":
            if value not in self.choices:
                raise ValueError(f"{key} = {value!r} is invalid: allowed values are {self.choices}")
            return value
        if self.kind == "matrix":
            try:
                arr = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                raise ValueError(
                    f"{key} = {value!r} is invalid: must be a finite array of shape "
                    f"{np.shape(self.default)}"
                ) from None
            if arr.shape != np.shape(self.default) or not np.all(np.isfinite(arr)):
                shown = arr.tolist() if isinstance(value, np.ndarray) else value
                raise ValueError(
                    f"{key} = {shown!r} is invalid: must be a finite array of shape "
                    f"{np.shape(self.default)}"
                )
            return arr
        if self.kind == "odd":
            if (
                isinstance(value, bool)
                or not float(value).is_integer()
                or value < 1
                or value % 2 != 1
            ):
                raise ValueError(f"{key} = {value!r} is invalid: must be an odd positive integer")
            return int(value)
        value = check_scalar(key, value)
        text, ok = _RANGES[self.kind]
        if not ok(value):
            raise ValueError(f"{key} = {value!r} is invalid: must be {text} ({self.unit})")
        return value


def check_scalar(key: str, value: Any) -> float:
    """A finite real number (NumPy scalars included), or ``ValueError`` naming ``key``."""
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{key} = {value!r} is invalid: must be a real number, not a bool")
    if isinstance(value, str):
        raise ValueError(f"{key} = {value!r} is invalid: must be a real number, not a string")
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{key} = {value!r} is invalid: must be a real number") from None
    if not math.isfinite(out):
        raise ValueError(f"{key} = {value!r} is invalid: must be finite (not NaN or inf)")
    return out


class Snapshot:
    """What a params dict held when it was last seen, to detect in-place changes.

    Keys and values are compared by identity (at C speed); arrays, lists and
    dicts also by content (``params["oasmc_Q"][0, 0] = 5`` is a change).
    """

    __slots__ = ("obj", "keys", "ids", "mutable")

    def __init__(self, params: Mapping | None = None) -> None:
        self.obj = params
        if params is None:
            self.keys = self.ids = self.mutable = None
            return
        self.keys = tuple(params)
        values = list(params.values())
        self.ids = list(map(id, values))
        self.mutable = [
            (i, _content(v))
            for i, v in enumerate(values)
            if isinstance(v, (np.ndarray, list, dict, set))
        ]

    def matches(self, params: Mapping | None) -> bool:
        # Another dict with the same keys and the same value objects (the
        # copy python-control makes on every public updfcn/outfcn call)
        # matches too: what was derived from it is the same.
        if params is None or self.obj is None:
            return params is self.obj
        if len(params) != len(self.keys) or tuple(params) != self.keys:
            return False
        values = list(params.values())
        if list(map(id, values)) != self.ids:
            return False
        for i, content in self.mutable:
            if not _same_content(values[i], content):
                return False
        return True


def _content(value):
    if isinstance(value, np.ndarray):
        return (value.dtype, value.shape, value.tobytes())
    return copy.deepcopy(value)


def _same_content(current, content) -> bool:
    if isinstance(current, np.ndarray):
        return (current.dtype, current.shape, current.tobytes()) == content
    try:
        return bool(current == content)
    except (ValueError, TypeError):  # lists holding arrays: compare as arrays
        try:
            a, b = np.asarray(current, dtype=object), np.asarray(content, dtype=object)
            return bool(np.array_equal(a, b))
        except Exception:  # noqa: BLE001 - anything unreadable counts as changed
            return False


def by_params(fn):
    """``fn(params)`` cached on the content of the ``params`` dict.

    python-control hands a block the same dict for a whole simulation, so what
    a block derives from its parameters (validated values, argument tuples)
    is computed once per simulation, not once per right-hand-side call; a
    dict changed in place (same object, new values) is seen as new.
    """
    # One tuple, replaced whole: threads sharing a block never read one
    # call's snapshot with another call's value.
    last: list = [None]

    def cached(params: Mapping):
        entry = last[0]
        if entry is not None and entry[0].matches(params):
            return entry[1]
        value = fn(params)
        last[0] = (Snapshot(params), value)
        return value

    cached.__wrapped__ = fn
    return cached


def nearest_key(key: str, known: Iterable[str]) -> str | None:
    """The known key a misspelt ``key`` most likely meant (or None)."""
    known = sorted(k for k in known if isinstance(k, str))
    if not isinstance(key, str) or not known:
        return None
    tail = [k for k in known if k.endswith("_" + key)]
    if tail:
        return tail[0]
    close = difflib.get_close_matches(key, known, n=1, cutoff=0.5)
    return close[0] if close else None


def unknown_keys_error(keys, known, where: str = " for this closed loop") -> ValueError:
    """The one error for parameter keys nobody knows: each named, then the
    nearest known keys (``unknown parameter 'kin_fi' for this closed loop
    (did you mean 'kin_phi'?)``)."""
    known = list(known)
    keys = list(keys)
    guesses = [(k, nearest_key(k, known)) for k in keys]
    hints = [f"{g!r}" if len(keys) == 1 else f"{g!r} for {k!r}" for k, g in guesses if g]
    noun = "parameter" if len(keys) == 1 else "parameters"
    hint = f" (did you mean {', '.join(hints)}?)" if hints else ""
    return ValueError(f"unknown {noun} {', '.join(map(repr, keys))}{where}{hint}")


class Resolver:
    """``params dict -> dict of validated bare-name values`` for one block.

    Made by :meth:`ParamSet.resolver`; cached on the dict's content.
    """

    def __init__(self, pset: ParamSet) -> None:
        self.pset = pset
        self._cached = by_params(self._resolve)

    def _resolve(self, params: Mapping) -> dict:
        self.pset.check_keys(params)
        values = {}
        for p in self.pset.params:
            key = self.pset.key(p.name)
            values[p.name] = p.check(key, params[key]) if key in params else p.default
        return values

    def __call__(self, params: Mapping) -> dict:
        return self._cached(params)


class ParamSet:
    """The parameters of one block, under a key prefix.

    Parameters
    ----------
    prefix : str
        Prepended with ``_`` to every name (``"plant"`` gives ``plant_M``).
    params : iterable of Param
    """

    def __init__(self, prefix: str, params: Iterable[Param], *, groups: tuple = ()) -> None:
        self.prefix = prefix
        self.params = tuple(params)
        self.groups = tuple(groups) if groups else ((prefix,) if prefix else ())
        self._bare: dict = {}
        if not prefix:  # a union: names are full keys, bare names by group
            for p in self.params:
                for g in self.groups:
                    if p.name.startswith(g + "_"):
                        self._bare.setdefault(p.name[len(g) + 1 :], p.name)
        self._by_key = {self.key(p.name): p for p in self.params}

    @classmethod
    def union(cls, *sets: ParamSet) -> ParamSet:
        """One set holding several prefixed sets (a block with design and
        nominal-model parameters): keys stay ``<prefix>_<name>``."""
        from dataclasses import replace

        params = [replace(p, name=pset.key(p.name)) for pset in sets for p in pset.params]
        return cls("", params, groups=tuple(g for pset in sets for g in pset.groups))

    def key(self, name: str) -> str:
        if self.prefix:
            return f"{self.prefix}_{name}"
        if name in getattr(self, "_by_key", ()):
            return name
        return self._bare.get(name, name)

    def keys(self) -> tuple[str, ...]:
        """Every full key, in declaration order."""
        return tuple(self._by_key)

    def param(self, name: str) -> Param:
        """The :class:`Param` of a bare name or a full key."""
        found = self._by_key.get(name) or self._by_key.get(self.key(name))
        if found is None:
            raise KeyError(f"{name!r} is not a parameter of {self.prefix!r}: {list(self._by_key)}")
        return found

    def symbol(self, name: str):
        """The SymPy symbol of a parameter in declarations: ``P_<key>``, or a
        matrix of ``P_<key>_<i><j>`` for a matrix parameter."""
        p = self.param(name)
        key = self.key(p.name)
        if p.kind == "choice":
            raise ValueError(f"{key} is a discrete option: it selects a declaration, no symbol")
        if p.kind == "matrix":
            rows, cols = np.shape(p.default)
            return sm.Matrix(rows, cols, lambda i, j: sm.Symbol(f"P_{key}_{i}{j}", real=True))
        return sm.Symbol(f"P_{key}", real=True)

    def slots(self) -> list[tuple[str, tuple | None, sm.Symbol]]:
        """``(key, entry, symbol)`` of every numeric parameter: one slot per
        scalar, one per matrix entry (row by row); options have none."""
        out = []
        for p in self.params:
            if p.kind == "choice":
                continue
            sym = self.symbol(p.name)
            key = self.key(p.name)
            if isinstance(sym, sm.MatrixBase):
                rows, cols = sym.shape
                out += [(key, (i, j), sym[i, j]) for i in range(rows) for j in range(cols)]
            else:
                out.append((key, None, sym))
        return out

    def all_symbols(self) -> list[sm.Symbol]:
        """The symbols of every numeric parameter (see :meth:`slots`)."""
        return [slot[2] for slot in self.slots()]

    def defaults(self, overrides: Mapping | None = None) -> dict:
        """The block's ``params`` dict: defaults, then validated ``overrides``.

        ``overrides`` may use prefixed keys (``plant_M``) or bare names (``M``).
        """
        out = {self.key(p.name): p.default for p in self.params}
        for key, value in dict(overrides or {}).items():
            full = key if key in self._by_key else self.key(key)
            if full not in self._by_key:
                raise ValueError(
                    f"unknown parameter {key!r} for {self.prefix!r}; known: {sorted(self._by_key)}"
                )
            out[full] = self._by_key[full].check(full, value)
        for full, p in self._by_key.items():
            out[full] = p.check(full, out[full])
        return out

    def resolver(self) -> Resolver:
        """A :class:`Resolver`: ``params dict -> dict of validated bare-name
        values``, cached on the content of the dict it was last given."""
        return Resolver(self)

    def check_keys(self, params: Mapping) -> None:
        """Refuse a misspelt key of this block and a bare name that would be
        silently ignored (python-control gives every block the whole dict)."""
        heads = tuple(g + "_" for g in self.groups)
        names = set(self._bare) if not self.prefix else {p.name for p in self.params}
        for key in params:
            if not isinstance(key, str):
                continue
            if heads and key.startswith(heads) and key not in self._by_key:
                guess = nearest_key(key, self._by_key)
                hint = f" (did you mean {guess!r}?)" if guess else ""
                raise ValueError(
                    f"unknown parameter {key!r}{hint}; the {self.prefix or self.groups!r} block "
                    f"knows {sorted(self._by_key)}"
                )
            if key in names and key not in self._by_key:
                raise ValueError(
                    f"parameter {key!r} needs its block prefix here: use {self.key(key)!r}"
                )

    def table(self) -> list[tuple[str, Any, str, str]]:
        """Rows ``(key, default, unit, doc)`` for documentation."""
        return [(self.key(p.name), p.default, p.unit, p.doc) for p in self.params]
