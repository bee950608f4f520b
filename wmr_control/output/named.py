"""A python-control response's signals by name: what the figures read.

:func:`response_parts` takes one trace of a ``control.TimeResponseData``
apart (time, outputs and states by label, settings carrying its parameters);
:meth:`SimulationResponse.from_response
<wmr_control.output.response.SimulationResponse.from_response>` is built from
these parts, and so is :class:`NamedTrace`, the read-only view the figures
(:mod:`wmr_control.output.plots`) make of a plain python-control response.

The figures do not use :class:`~wmr_control.output.response.SimulationResponse`
itself: its ``plot()`` imports them, and imports run one way
(docs/architecture.md, "Layers").
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

__all__ = ["NamedTrace", "response_parts"]


def response_parts(resp, settings: Mapping | None = None) -> tuple:
    """``(time, signals, states, settings)`` of a one-trace python-control response.

    Parameters
    ----------
    resp : control.TimeResponseData
        One trace.
    settings : dict, optional
        Returned as given; by default ``{"params": resp.params}`` when the
        response has parameters, and ``"system"``: its system's name.

    Returns
    -------
    tuple
        The times, ``{output label: array}``, ``{state label: array}`` and
        the settings.

    Raises
    ------
    ValueError
        The response has more than one trace.
    """
    if getattr(resp, "ntraces", 0) not in (0, 1):
        raise ValueError(f"one trace expected, the response has {resp.ntraces}")
    y = np.asarray(resp.y).reshape(resp.noutputs, -1)
    signals = dict(zip(resp.output_labels, y))
    states = {}
    if resp.x is not None and resp.nstates:
        states = dict(zip(resp.state_labels, np.asarray(resp.x).reshape(resp.nstates, -1)))
    if settings is None:
        settings = {"params": dict(resp.params)} if getattr(resp, "params", None) else {}
        if getattr(resp, "sysname", None):
            settings["system"] = resp.sysname
    return resp.time, signals, states, settings


class NamedTrace:
    """One run as the figures read it: ``time``, ``settings``, ``title`` and
    the signals by name (``trace["q1"]``: outputs first, then states).

    Parameters are those of
    :class:`~wmr_control.output.response.SimulationResponse`
    (``NamedTrace(*response_parts(resp))``).
    """

    def __init__(self, time, signals: Mapping, states: Mapping, settings: Mapping | None = None):
        self.time = np.asarray(time, dtype=float).reshape(-1)
        self.signals = {str(k): np.asarray(v, dtype=float).reshape(-1) for k, v in signals.items()}
        self.states = {str(k): np.asarray(v, dtype=float).reshape(-1) for k, v in states.items()}
        self.settings = dict(settings or {})
        title = " ".join(
            str(self.settings[k]) for k in ("scenario", "controller") if k in self.settings
        )
        self.title = title or None

    def __getitem__(self, name: str) -> np.ndarray:
        if name in self.signals:
            return self.signals[name]
        if name in self.states:
            return self.states[name]
        raise KeyError(
            f"no signal {name!r}; available: {sorted(self.signals)}"
            + (f" and states {sorted(self.states)}" if self.states else "")
        )

    def __contains__(self, name) -> bool:
        return name in self.signals or name in self.states
