"""One evaluator of generated programs: a call, its status as an error, the last call kept.

Every generated function is ``fn(t, x, p, out) -> status``
(:mod:`symbolic.program`). :class:`ProgramCall` calls one with the
arguments as floats, turns a non-zero status into the
:class:`~wmr_control.core.errors.SimulationError` that names the time and
the signal (:func:`~wmr_control.engine.status.status_error`), and keeps the
last call per thread, so the output and update functions python-control
calls one after the other with the same arguments evaluate the program once.
The block, the discrete controller, the sensors and the fused loop all
call their programs through it.
"""

from __future__ import annotations

import math
import threading

from wmr_control.engine.status import status_error

__all__ = ["ProgramCall"]


class ProgramCall:
    """Calls of one generated function (module doc).

    Parameters
    ----------
    view : object
        ``GUARDS`` and ``STAGES`` of the function (its module, or
        :func:`~wmr_control.engine.status.program_view`).
    labels : sequence of str
        Its results, in order.
    arg_labels : sequence of str
        Its arguments ``x``, in order.
    name : str
        Whose function it is, for messages.
    memo : bool
        Keep the last call per thread (for pairs of calls with the same
        arguments); a fused loop's right-hand side never repeats one.
    """

    def __init__(self, view, labels, arg_labels, name: str = "", memo: bool = True) -> None:
        self.view, self.name, self.memo = view, name, memo
        self.labels, self.arg_labels = list(labels), list(arg_labels)
        self._local = threading.local()

    def __call__(self, fn, t, xs: list, vector, out=None) -> list:
        """``out`` (a new list unless given) after ``fn(t, xs, vector, out)``;
        SimulationError with the time and the signal on a non-zero status."""
        t = float(t)
        if self.memo:
            last = getattr(self._local, "last", None)
            if last is not None and last[2] is vector and last[0] == t and last[1] == xs:
                return last[3]
        if out is None:
            out = [0.0] * len(self.labels)
        status = fn(t, xs, vector, out)
        if status:
            bad = [n for n, v in zip(self.arg_labels, xs) if not math.isfinite(v)]
            if bad and self.name:
                raise ValueError(
                    f"x, u: the state and input of {self.name!r} must be finite; NaN or inf "
                    f"in {bad}"
                )
            raise status_error(int(status), t, self.view, self.labels, self.arg_labels, xs, out)
        if self.memo:
            self._local.last = (t, xs, vector, out)
        return out
