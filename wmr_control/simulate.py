"""Running the closed loop: switching times, solver settings, failures.

:func:`simulate` wraps ``control.input_output_response``:

- it integrates piecewise between the plant's switching times (the
  uncertainty at 5 s and the friction at 8 s), so the adaptive solver never
  steps across a jump of the right-hand side;
- it reports numerical trouble — a singular denominator, a non-finite or
  diverging state, a solver failure — as :class:`SimulationError` with the
  time and the signal;
- ``method="rk4"`` integrates with the classical fixed-step Runge–Kutta
  method (Simulink's ``ode4``), for laws with a true ``sgn`` whose switching
  would make an adaptive solver's step collapse: the switch is then evaluated
  at the stated step ``fixed_step``.

:func:`run_scenario` builds and runs one of the paper's experiments.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Mapping
from dataclasses import dataclass, field

import control as ct
import numpy as np

from wmr_control.closed_loop import closed_loop, initial_state
from wmr_control.errors import SimulationError
from wmr_control.metrics import METRIC_NAMES
from wmr_control.scenarios import get_scenario

__all__ = ["SimulationResult", "simulate", "run_scenario", "DEFAULT_SOLVER"]

#: Default solver settings: converged Table 3 values (docs/design.md).
DEFAULT_SOLVER = {"method": "LSODA", "rtol": 1e-5, "atol": 1e-7}
DIVERGENCE_LIMIT = 1e6
#: Parameters holding the times at which the plant's right-hand side jumps.
SWITCHING_TIME_KEYS = ("plant_uncertainty_time", "plant_friction_time")


#: The result of a run: a ``control.TimeResponseData`` with the Table 3
#: ``metrics`` and the ``settings`` (:mod:`wmr_control.response`).
from wmr_control.response import SimulationResponse as SimulationResult  # noqa: E402


def _check_state(system, times, states, start: int = 0) -> None:
    bad = ~np.isfinite(states) | (np.abs(states) > DIVERGENCE_LIMIT)
    if bad.any():
        col = int(np.argmax(bad.any(axis=0)))
        row = int(np.argmax(bad[:, col]))
        what = "non-finite" if not np.isfinite(states[row, col]) else "diverging"
        raise SimulationError(
            f"{what} state {states[row, col]!r} (|x| limit {DIVERGENCE_LIMIT:g})",
            time=float(times[col]),
            signal=system.state_labels[row],
        )


def _breaks(system, t_final: float, params: Mapping, extra=()) -> list:
    values = dict(system.params)
    values.update(params)
    candidates = [float(values.get(key, math.inf)) for key in SWITCHING_TIME_KEYS]
    candidates += [float(tb) for tb in extra]
    points = [0.0] + [tb for tb in candidates if 0.0 < tb < t_final]
    return sorted(set(points)) + [t_final]


def _rk4(system, t0, t1, x0, step, t_out):
    """Classical RK4 on a fixed step; states at ``t_out`` (which lie on the grid)."""
    n = max(1, int(round((t1 - t0) / step)))
    h = (t1 - t0) / n
    x = np.array(x0, dtype=float)
    empty = np.zeros(0)
    rhs = system._rhs
    out_idx = np.rint((np.asarray(t_out) - t0) / h).astype(int)
    states = np.empty((x.size, len(t_out)))
    k_out = 0
    for k in range(n + 1):
        while k_out < len(out_idx) and out_idx[k_out] == k:
            states[:, k_out] = x
            k_out += 1
        if k == n:
            break
        t = t0 + k * h
        k1 = rhs(t, x, empty)
        k2 = rhs(t + h / 2, x + h / 2 * k1, empty)
        k3 = rhs(t + h / 2, x + h / 2 * k2, empty)
        k4 = rhs(t + h, x + h * k3, empty)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if not np.all(np.isfinite(x)):
            _check_state(system, [t + h], x[:, None])
    return states


def simulate(
    system: ct.InterconnectedSystem,
    x0,
    t_final: float,
    *,
    params: Mapping | None = None,
    dt: float = 0.01,
    method: str = DEFAULT_SOLVER["method"],
    rtol: float = DEFAULT_SOLVER["rtol"],
    atol: float = DEFAULT_SOLVER["atol"],
    fixed_step: float = 1e-3,
    max_rhs_calls: int = 400_000,
    breaks=(),
    settings: Mapping | None = None,
) -> SimulationResult:
    """Simulate a closed loop without inputs from ``x0`` over ``[0, t_final]``.

    Parameters
    ----------
    system : InterconnectedSystem
        E.g. from :func:`wmr_control.closed_loop.closed_loop`.
    x0 : array
        Initial state (:func:`wmr_control.closed_loop.initial_state`).
    t_final : float
        Final time (s), > 0.
    params : dict, optional
        Parameter overrides, as for ``input_output_response``.
    dt : float
        Output sampling step (s); the Table 3 integrals are solver states and
        do not depend on it.
    method : str
        A ``scipy.integrate.solve_ivp`` method (``"RK45"``, ``"LSODA"`` …) or
        ``"rk4"`` (fixed step ``fixed_step``).
    rtol, atol : float
        Tolerances of the adaptive solvers.
    fixed_step : float
        Step (s) of ``method="rk4"``.
    breaks : sequence of float, optional
        More times (s) at which the right-hand side jumps, for plants of your
        own; the values of :data:`SWITCHING_TIME_KEYS` in the parameters are
        always used.
    max_rhs_calls : int
        Budget of right-hand-side calls; beyond it the run stops with a
        :class:`SimulationError` instead of hanging on a collapsed step.
    settings : dict, optional
        Stored in the result (for repeating it).

    Returns
    -------
    SimulationResult

    Raises
    ------
    SimulationError
        With the time and the signal, on a singular denominator, a
        non-finite or diverging state, or a solver failure.
    """
    for key, value, low in (
        ("t_final", t_final, 0.0),
        ("dt", dt, 0.0),
        ("rtol", rtol, 0.0),
        ("atol", atol, 0.0),
        ("fixed_step", fixed_step, 0.0),
    ):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > low):
            raise ValueError(f"{key} = {value!r} is invalid: must be a finite number > {low:g}")
    if not (isinstance(max_rhs_calls, int) and max_rhs_calls > 0):
        raise ValueError(f"max_rhs_calls = {max_rhs_calls!r} is invalid: must be a positive int")
    if dt > t_final:
        raise ValueError(f"dt = {dt!r} is invalid: must be <= t_final = {t_final!r}")
    params = dict(params or {})
    x0 = np.asarray(x0, dtype=float).reshape(-1)
    if x0.size != system.nstates:
        raise ValueError(
            f"x0: expected {system.nstates} states {system.state_labels}, got {x0.size}"
        )
    _check_state(system, [0.0], x0[:, None])
    breaks = _breaks(system, t_final, params, breaks)
    n_out = int(round(t_final / dt))
    grid = np.linspace(0.0, t_final, n_out + 1)
    calls = [0]
    rhs = system._rhs

    def counted(t, x, u):
        calls[0] += 1
        if calls[0] > max_rhs_calls:
            raise SimulationError(
                f"more than max_rhs_calls = {max_rhs_calls} right-hand-side calls: the "
                f"solver's step has collapsed (a discontinuous law under an adaptive "
                f"solver?); use method='rk4' with a stated fixed_step",
                time=float(t),
                signal=None,
            )
        return rhs(t, x, u)

    times, states = [], []
    start = _time.perf_counter()
    system._rhs = counted
    try:
        x_seg = x0
        for k, (ta, tb) in enumerate(zip(breaks[:-1], breaks[1:])):
            inner = grid[(grid > ta + 1e-12) & (grid < tb - 1e-12)]
            t_seg = np.concatenate([[ta], inner, [tb]])
            if method == "rk4":
                system._update_params(params)
                seg_states = _rk4(system, ta, tb, x_seg, fixed_step, t_seg)
            else:
                try:
                    resp = ct.input_output_response(
                        system,
                        t_seg,
                        0,
                        x_seg,
                        params=params,
                        solve_ivp_method=method,
                        solve_ivp_kwargs={"rtol": rtol, "atol": atol},
                        return_x=True,
                        ignore_errors=True,
                    )
                except ValueError as exc:  # e.g. BDF's check of a NaN right-hand side
                    if "infs or NaNs" not in str(exc):
                        raise
                    raise SimulationError(
                        f"solver {method} failed: non-finite right-hand side ({exc})",
                        time=ta,
                        signal=None,
                    ) from None
                if not resp.success:
                    raise SimulationError(
                        f"solver {method} failed: {resp.message}",
                        time=float(resp.time[-1]) if len(resp.time) else ta,
                        signal=None,
                    )
                seg_states = np.asarray(resp.states).reshape(system.nstates, -1)
            _check_state(system, t_seg, seg_states)
            keep = slice(0, None) if k == 0 else slice(1, None)
            times.append(t_seg[keep])
            states.append(seg_states[:, keep])
            x_seg = seg_states[:, -1]
    finally:
        del system._rhs
    wall = _time.perf_counter() - start
    time_all = np.concatenate(times)
    state_all = np.concatenate(states, axis=1)
    system._update_params(params)
    empty = np.zeros(0)
    outputs = np.empty((system.noutputs, time_all.size))
    for i, (t, x) in enumerate(zip(time_all, state_all.T)):
        outputs[:, i] = system._out(t, x, empty)
    signals = dict(zip(system.output_labels, outputs))
    state_map = dict(zip(system.state_labels, state_all))
    info = {
        "t_final": t_final,
        "dt": dt,
        "method": method,
        "rtol": rtol,
        "atol": atol,
        "fixed_step": fixed_step if method == "rk4" else None,
        "params": params,
        "breaks": breaks,
    }
    info.update(settings or {})
    return SimulationResult(time_all, signals, state_map, info, calls[0], wall)


def run_scenario(
    scenario="sim1",
    controller="oasmc",
    *,
    params: Mapping | None = None,
    t_final: float | None = None,
    s0: str = "zero",
    gain0: float | None = None,
    tracking: str = "feedforward",
    sdot: str = "measured",
    switching: str = "sat",
    dt: float = 0.01,
    method: str | None = None,
    rtol: float = DEFAULT_SOLVER["rtol"],
    atol: float = DEFAULT_SOLVER["atol"],
    fixed_step: float = 1e-3,
) -> SimulationResult:
    """Run one of the paper's experiments (Section 3.3).

    Parameters
    ----------
    scenario : {"sim1", "sim2"} or Scenario
    controller : {"oasmc", "asmc"} or NonlinearIOSystem
    params : dict, optional
        Overrides for any block (``plant_*``, ``kin_*``, ``oasmc_*`` …).
    t_final : float, optional
        Default: the scenario's (20 s).
    s0 : {"zero", "paper"}
        Initial integral sliding variable (:func:`initial_state`).
    gain0 : float, optional
        Initial value of the adaptive gains (default: their floors sigma).
    tracking, sdot, switching : str
        Controller options (:func:`wmr_control.closed_loop.closed_loop`).
    dt, method, rtol, atol, fixed_step
        As :func:`simulate`; ``method`` defaults to ``"rk4"`` for the laws
        that switch (the ``sgn`` ASMC, and the OASMC with
        ``tracking="sontag"``, whose Sontag law jumps at e = 0) and to
        ``"LSODA"`` (the default solver) otherwise.

    Returns
    -------
    SimulationResult

    Examples
    --------
    >>> res = run_scenario("sim1", "oasmc", t_final=2.0)
    >>> sorted(res.metrics)
    ['int_q1_sq', 'int_q2_sq', 'int_q3_sq', 'int_tauL_sq', 'int_tauR_sq']
    """
    sc = get_scenario(scenario)
    t_final = sc.t_final if t_final is None else t_final
    if not (isinstance(t_final, (int, float)) and math.isfinite(t_final) and t_final > 0):
        raise ValueError(f"t_final = {t_final!r} is invalid: must be a finite number > 0")
    params = {**sc.params, **dict(params or {})}
    if method is None:
        discontinuous = (controller == "asmc" and switching == "sgn") or (
            controller == "oasmc" and tracking == "sontag"
        )
        method = "rk4" if discontinuous else DEFAULT_SOLVER["method"]
    system = closed_loop(
        sc.path,
        controller=controller,
        params=params,
        tracking=tracking,
        sdot=sdot,
        switching=switching,
        horizon=max(t_final, 1.0),
    )
    x0 = initial_state(system, sc.plant_state, params, s0=s0, gain0=gain0)
    label = controller if isinstance(controller, str) else controller.name
    settings = {
        "scenario": sc.name,
        "controller": label,
        "s0": s0,
        "gain0": gain0,
        "tracking": tracking,
        "sdot": sdot,
        "switching": switching,
        "plant_state": list(sc.plant_state),
    }
    return simulate(
        system,
        x0,
        t_final,
        params=params,
        dt=dt,
        method=method,
        rtol=rtol,
        atol=atol,
        fixed_step=fixed_step,
        settings=settings,
    )
