"""A generated Python step whose math errors end as IEEE arithmetic ends them.

CPython raises where IEEE arithmetic gives ``inf`` or NaN: ``x / 0.0``,
``1e200 ** 2``, ``math.sin(inf)``, ``math.sqrt(-1.0)``. The Python form of a
program (:func:`symbolic.program.program_source`) catches that and returns
the failing stage's code (``FIRST_STAGE_CODE + j``), while the C library of
the same program (:mod:`wmr_control.engine.ccode`) and its numba form go on
with ``inf`` or NaN until a guard or the finiteness check of the results
stops them (or a value that does not matter, a branch not taken, drops it).

:func:`ieee_step` gives a discrete controller one rule for both: when the
Python step raises, the very same function (its code object) runs again on
NumPy doubles, with NumPy's functions for ``math``'s and every floating-point
warning silenced, so its status (and results) are those of IEEE arithmetic,
hence of C. The first run is plain CPython floats, so a step that raises
nothing costs nothing more.
"""

from __future__ import annotations

import math
import types

import numpy as np

from symbolic.program import FIRST_STAGE_CODE

__all__ = ["ieee_step"]

#: ``math`` names whose NumPy function has another name.
_RENAMED = {
    "asin": "arcsin",
    "acos": "arccos",
    "atan": "arctan",
    "atan2": "arctan2",
    "asinh": "arcsinh",
    "acosh": "arccosh",
    "atanh": "arctanh",
    "pow": "power",
}


class _IEEEMath(types.SimpleNamespace):
    """``math`` as NumPy: every function on doubles, IEEE results, no error."""

    def __getattr__(self, name: str):
        value = getattr(np, _RENAMED.get(name, name), None)
        if value is None or not (callable(value) or isinstance(value, float)):
            raise AttributeError(
                f"math.{name} has no IEEE (NumPy) form for the generated step; "
                f"add it to {__name__}._RENAMED"
            )
        setattr(self, name, value)
        return value


_MATH = _IEEEMath(pi=math.pi, e=math.e, tau=math.tau, inf=math.inf, nan=math.nan)


def ieee_step(fn):
    """``fn(t, x, p, out) -> status`` (a generated Python step that catches
    math errors) with a math error resolved by IEEE arithmetic (module doc):
    the status is 0, a guard's or a non-finite result's code, as in C."""
    ieee = types.FunctionType(fn.__code__, {**fn.__globals__, "math": _MATH}, fn.__name__)

    def step(t, x, p, out):
        status = fn(t, x, p, out)
        if status < FIRST_STAGE_CODE:
            return status
        values = [np.float64(0.0)] * len(out)
        with np.errstate(all="ignore"):
            status = ieee(
                np.float64(t), [np.float64(v) for v in x], [np.float64(v) for v in p], values
            )
        for i, v in enumerate(values):
            out[i] = float(v)
        return int(status)

    step.__name__, step.__doc__ = fn.__name__, fn.__doc__
    step.__wrapped__ = fn
    return step
