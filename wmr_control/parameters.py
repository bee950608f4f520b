"""Declared, validated block parameters.

Every block declares its parameters once, as :class:`Param` entries with a
default, a unit and an allowed range. :class:`ParamSet` turns them into the
``params`` dict of a ``control.NonlinearIOSystem`` (keys prefixed by the block's
role, because python-control merges all blocks' ``params`` into one namespace
after ``interconnect``) and validates a dict at simulation time, naming the bad
key, its value and the allowed range.

Validation is cached on the identity of the dict: python-control hands a block
the same dict for a whole simulation, so the check runs once per simulation,
not once per right-hand-side call.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["LastCall", "Param", "ParamSet", "by_params", "check_scalar"]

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
            arr = np.asarray(value, dtype=float)
            if arr.shape != np.shape(self.default) or not np.all(np.isfinite(arr)):
                raise ValueError(
                    f"{key} = {value!r} is invalid: must be a finite array of shape "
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
    """A finite real number, or ``ValueError`` naming ``key``."""
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{key} = {value!r} is invalid: must be a real number") from None
    if not math.isfinite(out):
        raise ValueError(f"{key} = {value!r} is invalid: must be finite (not NaN or inf)")
    return out


def by_params(fn):
    """``fn(params)`` cached on the identity of the ``params`` dict.

    python-control hands a block the same dict for a whole simulation, so what
    a block derives from its parameters (validated values, argument tuples)
    is computed once per simulation, not once per right-hand-side call.
    """
    last: list = [None, None]

    def cached(params: Mapping):
        if params is not last[0]:
            last[1] = fn(params)
            last[0] = params
        return last[1]

    return cached


class LastCall:
    """The result of a block's last evaluation, for one key and one params dict.

    python-control calls a block's output function several times per step
    with the same arguments and then its update function once more: a hit
    returns the stored result instead of evaluating the law again.
    """

    __slots__ = ("key", "params", "value")

    def __init__(self) -> None:
        self.key = self.params = self.value = None

    def get(self, key, params=None):
        """The stored value for ``(key, params)``, or ``None``."""
        if params is self.params and key == self.key:
            return self.value
        return None

    def put(self, key, params, value):
        """Store and return ``value``."""
        self.key, self.params, self.value = key, params, value
        return value


class ParamSet:
    """The parameters of one block, under a key prefix.

    Parameters
    ----------
    prefix : str
        Prepended with ``_`` to every name (``"plant"`` gives ``plant_M``).
    params : iterable of Param
    """

    def __init__(self, prefix: str, params: Iterable[Param]) -> None:
        self.prefix = prefix
        self.params = tuple(params)
        self._by_key = {self.key(p.name): p for p in self.params}

    def key(self, name: str) -> str:
        return f"{self.prefix}_{name}" if self.prefix else name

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

    def resolver(self):
        """A function ``params dict -> dict of validated bare-name values``, cached
        on the identity of the dict it was last given."""

        def resolve(params: Mapping) -> dict:
            self.check_keys(params)
            values = {}
            for p in self.params:
                key = self.key(p.name)
                values[p.name] = p.check(key, params[key]) if key in params else p.default
            return values

        return by_params(resolve)

    def check_keys(self, params: Mapping) -> None:
        """Refuse a misspelt key of this block and a bare name that would be
        silently ignored (python-control gives every block the whole dict)."""
        head = self.prefix + "_"
        names = {p.name for p in self.params}
        for key in params:
            if not isinstance(key, str):
                continue
            if key.startswith(head) and key not in self._by_key:
                raise ValueError(
                    f"unknown parameter {key!r}; the {self.prefix!r} block knows "
                    f"{sorted(self._by_key)}"
                )
            if key in names:
                raise ValueError(
                    f"parameter {key!r} needs its block prefix here: use {self.key(key)!r}"
                )

    def table(self) -> list[tuple[str, Any, str, str]]:
        """Rows ``(key, default, unit, doc)`` for documentation."""
        return [(self.key(p.name), p.default, p.unit, p.doc) for p in self.params]
