"""Simulation results as python-control time responses.

:class:`SimulationResponse` is a :class:`control.TimeResponseData`: the
outputs of the closed loop are its ``outputs`` (``output_labels``), the
states its ``states`` (``state_labels``), and ``to_pandas()`` gives one
column per signal. On top of that it keeps what a run of this project needs:
the Table 3 integrals (:attr:`SimulationResponse.metrics`), the settings that
produced it, the solver's work, and indexing by signal name (``res["q1"]``).

:func:`response` is the one obvious way to get one from python-control:
``ct.input_output_response(closed_loop(...), ...)`` returns a plain
``control.TimeResponseData`` of a system with no inputs, and its ``plot()``
raises ``ValueError: input plotting requested but no inputs in time response
data`` (python-control plots the inputs by default). Either call
``resp.plot(plot_inputs=False)`` (python-control's plot: one axis per output,
39 for the closed loop) or wrap it: ``wmr_control.response(resp).plot()``
draws the path, the posture errors, the velocities and the torques, and gives
``res["q1"]``, ``res.metrics`` and ``res.to_pandas()`` too.

:func:`save_signals` writes every signal of many runs to one Parquet or CSV
file (Parquet needs pyarrow, the ``parquet`` extra; CSV needs nothing).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import control as ct
import numpy as np

from wmr_control.blocks.metrics import METRIC_NAMES
from wmr_control.core.names import current_label
from wmr_control.output.named import response_parts

__all__ = ["SignalMap", "SimulationResponse", "response", "save_signals", "signals_frame"]


class SignalMap(dict):
    """Signals by name (a ``dict`` of 1-D arrays) that is also a 2-D array.

    ``m["q1"]`` is one signal; ``np.asarray(m)`` stacks them in label order,
    so ``m[0]``, ``m[:, k]`` and ``m.shape`` index that array, as for a
    python-control ``NamedSignal``. Iterating gives the names (a ``dict``).
    """

    def __getitem__(self, key):
        if isinstance(key, str):
            try:
                return dict.__getitem__(self, current_label(key, self))
            except KeyError:
                raise KeyError(f"no signal {key!r}; available: {sorted(self)}") from None
        return self.array[key]

    @property
    def array(self) -> np.ndarray:
        """The signals stacked, shape ``(len(self), n_times)``."""
        return np.array(list(self.values())) if self else np.zeros((0, 0))

    @property
    def labels(self) -> list[str]:
        """The names, in order."""
        return list(self)

    @property
    def shape(self) -> tuple:
        return self.array.shape

    def __array__(self, dtype=None, copy=None):
        out = self.array
        return out if dtype is None else out.astype(dtype)


class SimulationResponse(ct.TimeResponseData):
    """The signals of one simulation, by name, as a python-control response.

    Parameters
    ----------
    time : array
        Times (s), increasing.
    signals : dict of str to array
        Every output of the closed loop (``q1``, ``tau_R``, ``s_v``, ``mu`` …),
        each of the length of ``time``.
    states : dict of str to array
        The states, by python-control label (``plant_x``, ``oasmc_mu`` …).
    settings : dict, optional
        Everything needed to run it again (scenario, controller, params, solver).
    rhs_calls : int, optional
        Right-hand-side evaluations by the solver.
    wall_time : float, optional
        Seconds of integration.

    Attributes
    ----------
    time : ndarray
    signals : SignalMap
        The outputs by name (a ``dict``; rows of :attr:`outputs`).
    states : SignalMap
        The states by label (a ``dict``, and ``np.asarray(res.states)`` is the
        ``(n_states, n_times)`` array). Unlike ``TimeResponseData.states``,
        iterating gives the names.
    outputs : NamedSignal
        python-control's array of the outputs, indexable by name.
    output_labels, state_labels : list of str
    metrics : dict
        Table 3: the integrals at the final time.
    settings : dict
    rhs_calls : int
    wall_time : float

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 1, 3)
    >>> res = SimulationResponse(t, {"q1": t, "int_q1_sq": t**3 / 3}, {})
    >>> float(res["q1"][-1]), res.metrics
    (1.0, {'int_q1_sq': 0.3333333333333333})
    >>> list(res.to_pandas().columns)
    ['time', 'q1', 'int_q1_sq']
    """

    def __init__(
        self,
        time,
        signals: Mapping,
        states: Mapping,
        settings: Mapping | None = None,
        rhs_calls: int = 0,
        wall_time: float = 0.0,
    ) -> None:
        time = np.asarray(time, dtype=float).reshape(-1)
        out_labels = [str(k) for k in signals]
        st_labels = [str(k) for k in states]
        y = np.empty((len(out_labels), time.size))
        for i, k in enumerate(signals):
            y[i] = np.asarray(signals[k], dtype=float).reshape(-1)
        x = None
        if st_labels:
            x = np.empty((len(st_labels), time.size))
            for i, k in enumerate(states):
                x[i] = np.asarray(states[k], dtype=float).reshape(-1)
        settings = dict(settings or {})
        title = " ".join(str(settings[k]) for k in ("scenario", "controller") if k in settings)
        super().__init__(
            time,
            y,
            states=x,
            output_labels=out_labels,
            state_labels=st_labels,
            issiso=False,
            title=title or None,
            sysname=settings.get("controller"),
            params=settings.get("params"),
            plot_inputs=False,
        )
        self.settings = settings
        self.rhs_calls = int(rhs_calls)
        self.wall_time = float(wall_time)

    @classmethod
    def from_response(
        cls, resp: ct.TimeResponseData, settings: Mapping | None = None
    ) -> SimulationResponse:
        """A :class:`SimulationResponse` of a python-control response.

        Parameters
        ----------
        resp : control.TimeResponseData
            E.g. from ``control.input_output_response`` on
            :func:`wmr_control.loop.closed_loop.closed_loop` (one trace).
        settings : dict, optional
            Stored as :attr:`settings`; by default ``{"params": resp.params}``
            when the response has parameters, so that the figures find the
            events and the torque limit given there.

        Returns
        -------
        SimulationResponse
        """
        if isinstance(resp, cls) and settings is None:
            return resp
        return cls(*response_parts(resp, settings))

    # -- signals by name ------------------------------------------------------------------
    @property
    def signals(self) -> SignalMap:
        """The outputs by name (views of the rows of the output array)."""
        return SignalMap(zip(self.output_labels, self.y))

    @property
    def states(self) -> SignalMap:
        """The states by label (a ``dict`` that is also the 2-D state array)."""
        if self.x is None:
            return SignalMap()
        return SignalMap(zip(self.state_labels, self.x))

    def __getitem__(self, name):
        """A signal by name (outputs first, then states); legacy integer
        indexing (``res[0]`` is the time, ``res[1]`` the outputs) as python-control."""
        if isinstance(name, str):
            outputs, states = list(self.output_labels or ()), list(self.state_labels or ())
            label = current_label(name, (*outputs, *states))
            if label in outputs:
                return self.y[outputs.index(label)]
            if label in states:
                return self.x[states.index(label)]
            raise KeyError(
                f"no signal {name!r}; available: {sorted(self.output_labels)}"
                + (f" and states {sorted(self.state_labels)}" if self.state_labels else "")
            )
        return super().__getitem__(name)

    def __contains__(self, name) -> bool:
        return name in self.output_labels or name in self.state_labels

    @property
    def metrics(self) -> dict:
        """Table 3: the integrals at the final time (keys of ``METRIC_NAMES``)."""
        return {k: float(self[k][-1]) for k in METRIC_NAMES if k in self.output_labels}

    @property
    def label(self) -> str:
        """The controller's name, or the title, for legends."""
        return str(self.settings.get("controller") or self.title or "run")

    def __repr__(self) -> str:
        span = f"{self.time[0]:g}-{self.time[-1]:g} s" if self.time.size else "empty"
        return (
            f"<SimulationResponse {self.title or ''!s}: {span}, {self.time.size} samples, "
            f"{len(self.output_labels)} outputs, {len(self.state_labels)} states>"
        )

    # -- pandas and plots -------------------------------------------------------------------
    def to_pandas(self):
        """A ``pandas.DataFrame``: a ``time`` column, then every output, then every state."""
        import pandas as pd

        data = {"time": self.time}
        data.update(zip(self.output_labels, self.y))
        if self.x is not None:
            data.update((k, v) for k, v in zip(self.state_labels, self.x) if k not in data)
        return pd.DataFrame(data)

    def plot(self, signals: list[str] | None = None, **kwargs):
        """Plot the run; returns a Matplotlib ``Figure``.

        Parameters
        ----------
        signals : list of str, optional
            Signals to plot, one axis each, against time. By default a
            readable selection (:func:`wmr_control.output.plots.overview_figure`):
            the path with the reference, the posture errors (q1, q2 in m and
            q3 in rad on separate axes), the velocities against the desired
            ones, and the torques with the ±limit.
        **kwargs
            Passed on to the figure function (``title``, ``figsize``).

        Returns
        -------
        matplotlib.figure.Figure
        """
        from wmr_control.output import plots

        runs = {self.label: self}
        if signals is None:
            return plots.overview_figure(runs, **kwargs)
        return plots.signals_figure(runs, signals, **kwargs)


def response(resp: ct.TimeResponseData, settings: Mapping | None = None) -> SimulationResponse:
    """A python-control response as a :class:`SimulationResponse`.

    ``ct.input_output_response(loop, T, 0, x0)`` on a closed loop of this
    project has no inputs, so its own ``plot()`` raises ``ValueError`` unless
    given ``plot_inputs=False``. The response returned here plots the run as
    the project does (path, posture errors, velocities, torques), and gives
    the signals by name and the Table 3 integrals.

    Parameters
    ----------
    resp : control.TimeResponseData
        One trace (e.g. of ``control.input_output_response``). A
        :class:`SimulationResponse` is returned as it is.
    settings : dict, optional
        As :meth:`SimulationResponse.from_response`: by default the
        response's parameters, so that the figures find the events and the
        torque limit given there.

    Returns
    -------
    SimulationResponse

    Raises
    ------
    TypeError
        ``resp`` is not a python-control time response.
    ValueError
        It has more than one trace.

    Examples
    --------
    >>> import control as ct
    >>> import numpy as np
    >>> sys = ct.nlsys(lambda t, x, u, p: -x, None, states=["x"], outputs=["x"], inputs=0)
    >>> resp = ct.input_output_response(sys, np.linspace(0, 1, 11), 0, [1.0])
    >>> res = response(resp)
    >>> round(float(res["x"][-1]), 2), type(res).__name__
    (0.37, 'SimulationResponse')
    """
    if not isinstance(resp, ct.TimeResponseData):
        raise TypeError(
            f"resp must be a control.TimeResponseData (e.g. of control.input_output_response), "
            f"got {type(resp).__name__}"
        )
    return SimulationResponse.from_response(resp, settings)


def _runs(results) -> list[tuple[dict, ct.TimeResponseData]]:
    """``[(keys, response)]`` for one response, a flat or a nested mapping."""
    if isinstance(results, ct.TimeResponseData):
        return [({}, results)]
    if not isinstance(results, Mapping):
        raise TypeError(f"results must be a response or a mapping of them, got {type(results)}")
    out = []
    for key, value in results.items():
        if isinstance(value, Mapping):
            for sub, resp in value.items():
                if not isinstance(resp, ct.TimeResponseData):
                    raise TypeError(f"results[{key!r}][{sub!r}] is not a response: {resp!r}")
                out.append(({"scenario": str(key), "controller": str(sub)}, resp))
        elif isinstance(value, ct.TimeResponseData):
            out.append(({"run": str(key)}, value))
        else:
            raise TypeError(f"results[{key!r}] is not a response: {value!r}")
    return out


def signals_frame(results: Any):
    """Every signal of every run, as one long ``pandas.DataFrame``.

    Parameters
    ----------
    results : SimulationResponse or mapping
        One response; ``{name: response}`` (a ``run`` column); or
        ``{scenario: {controller: response}}`` (``scenario`` and
        ``controller`` columns).

    Returns
    -------
    pandas.DataFrame
        The key columns, ``time``, then the union of every run's signals
        (missing ones, e.g. ``mu`` for the ASMC, are NaN).
    """
    import pandas as pd

    frames = []
    for keys, resp in _runs(results):
        df = resp.to_pandas()
        for i, (k, v) in enumerate(keys.items()):
            df.insert(i, k, v)
        frames.append(df)
    if not frames:
        raise ValueError("results is empty: no run to save")
    return pd.concat(frames, ignore_index=True, sort=False)


def save_signals(results: Any, path: str | os.PathLike) -> Path:
    """Write every signal of every run to Parquet or CSV, atomically.

    Parameters
    ----------
    results : SimulationResponse or mapping
        As :func:`signals_frame`: one response, ``{name: response}`` or
        ``{scenario: {controller: response}}``.
    path : path
        Ends in ``.parquet`` (or ``.pq``; needs pyarrow, the ``parquet``
        extra) or ``.csv``. The file is written to a temporary file in the
        same folder and renamed, so a reader never sees half a file.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ValueError
        On another suffix, or no run.
    FileNotFoundError
        When the folder does not exist.
    wmr_control.core.extras.MissingExtra
        A Parquet name without pyarrow: one line naming the extra (or use
        ``.csv``), before anything is written.
    """
    from wmr_control.core.atomic import TABLE_SUFFIXES, write_table

    path = Path(path)
    if path.suffix.lower() not in TABLE_SUFFIXES:
        raise ValueError(f"{path}: unknown format {path.suffix.lower()!r}; use .parquet or .csv")
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise FileNotFoundError(f"{path}: folder {folder} does not exist")
    if path.suffix.lower() != ".csv":
        from wmr_control.core.extras import require

        require("pyarrow", "parquet", f"writing {path.name} (or give a .csv name)")
    return write_table(signals_frame(results), path)
