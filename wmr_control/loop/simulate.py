"""Running the closed loop: switching times, solver settings, failures.

:func:`simulate` integrates a system without inputs with
``scipy.integrate.solve_ivp`` through the system's public ``updfcn`` and
``outfcn`` (the same calls ``control.input_output_response`` makes), with
what a long or failing run needs on top:

- it integrates piecewise between the plant's switching times (the
  uncertainty at 5 s and the friction at 8 s), so the adaptive solver never
  steps across a jump of the right-hand side;
- it reports numerical trouble — a singular denominator, a non-finite or
  diverging state, a solver failure — as :class:`SimulationError` with the
  time and the signal;
- ``method="rk4"`` integrates with the classical fixed-step Runge–Kutta
  method (Simulink's ``ode4``), for laws with a true ``sgn`` whose switching
  would make an adaptive solver's step collapse: the switch is then evaluated
  at the stated step ``fixed_step``, and the outputs are the states at
  exactly their stated times;
- it counts right-hand-side calls against a budget that scales with
  ``t_final``, so a run stuck on a discontinuity stops with a message.

:func:`run_scenario` builds and runs one of the paper's experiments.
"""

from __future__ import annotations

import math
import numbers
import time as _time
from collections.abc import Mapping

import control as ct
import numpy as np
from scipy.integrate import solve_ivp

from wmr_control.core.errors import SimulationError
from wmr_control.core.parameters import unknown_keys_error
from wmr_control.loop.budget import (
    DIVERGENCE_LIMIT,
    RHS_BUDGET_PER_SECOND,
    check_budget,
    monitored,
)
from wmr_control.loop.closed_loop import closed_loop, initial_state
from wmr_control.loop.evaluate import BlockLoop
from wmr_control.loop.scenarios import get_scenario

__all__ = ["SimulationResult", "simulate", "run_scenario", "DEFAULT_SOLVER"]

#: Default solver settings: converged Table 3 values (docs/design.md).
DEFAULT_SOLVER = {"method": "LSODA", "rtol": 1e-5, "atol": 1e-7}
#: Posture errors checked for divergence when the system outputs them.
ERROR_SIGNALS = ("q1", "q2", "q3")
#: Solvers: those of ``scipy.integrate.solve_ivp`` and the fixed-step RK4.
METHODS = ("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA", "rk4")
#: Parameters holding the times at which the plant's right-hand side jumps.


#: The result of a run: a ``control.TimeResponseData`` with the Table 3
#: ``metrics`` and the ``settings`` (:mod:`wmr_control.output.response`).
from wmr_control.output.response import SimulationResponse as SimulationResult  # noqa: E402


def _is_number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


_monitored = monitored


def _check_state(system, times, states, limit: float = DIVERGENCE_LIMIT) -> None:
    """Refuse non-finite states anywhere and diverging ones where size means
    something (velocities, gains, sliding variables; not absolute positions)."""
    states = np.asarray(states, dtype=float)
    nonfinite = ~np.isfinite(states)
    big = np.zeros_like(nonfinite)
    mon = _monitored(system.state_labels)
    with np.errstate(invalid="ignore"):
        big[mon] = np.abs(states[mon]) > limit
    bad = nonfinite | big
    if bad.any():
        col = int(np.argmax(bad.any(axis=0)))
        row = int(np.argmax(bad[:, col]))
        what = "non-finite" if nonfinite[row, col] else "diverging"
        raise SimulationError(
            f"{what} state {states[row, col]!r} (divergence limit {limit:g})",
            time=float(times[col]),
            signal=system.state_labels[row],
        )


def _check_errors(system, times, outputs, limit: float) -> None:
    for name in ERROR_SIGNALS:
        if name not in system.output_labels:
            continue
        row = outputs[system.output_labels.index(name)]
        bad = ~np.isfinite(row) | (np.abs(row) > limit)
        if bad.any():
            i = int(np.argmax(bad))
            raise SimulationError(
                f"diverging tracking error {name} = {row[i]!r} (limit {limit:g})",
                time=float(times[i]),
                signal=name,
            )


def switching_time_keys(system) -> tuple:
    """The parameter keys holding the switching times of a loop's blocks
    (their declarations' ``switching_times``)."""
    keys = getattr(system, "switching_time_keys", None)
    if keys is not None:
        return tuple(keys)
    found: dict = {}
    for blk in getattr(system, "syslist", ()) or (system,):
        spec = getattr(blk, "spec", None)
        if spec is not None:
            found.update(dict.fromkeys(spec.default.switching_times))
    return tuple(found)


def _breaks(system, t_final: float, params: Mapping, extra=()) -> list:
    values = dict(system.params)
    values.update(params)
    candidates = [float(values.get(key, math.inf)) for key in switching_time_keys(system)]
    candidates += [float(tb) for tb in extra]
    points = [0.0] + [tb for tb in candidates if 0.0 < tb < t_final]
    return sorted(set(points)) + [t_final]


def _rk4(fun, x0, step, t_out, limit, t_lim):
    """Classical RK4 (Simulink's ``ode4``) through the times ``t_out``: the
    integrators' :func:`~wmr_control.engine.integrators.rk4_on_grid` run as
    Python with ``fun(t, x)`` as the right-hand side (steps of ``step`` s,
    each shortened to land exactly on the next output time). Returns
    ``(states, t, x)``: ``x`` the state where a state diverged or became
    non-finite, else None."""
    from wmr_control.engine import integrators
    from wmr_control.engine.compiled import bound

    def rhs(t, x, p, out):
        out[:] = fun(t, x).tolist()
        return 0

    ns = bound(integrators, rhs=rhs)
    y = np.array(x0, dtype=float).tolist()
    states = np.empty((len(y), len(t_out)))
    mask = np.ones(len(y), dtype=bool).tolist()
    calls = np.zeros(1, dtype=np.int64)
    status, t = ns.rk4_on_grid(y, [], list(t_out), step, mask, limit, 2**62, states, calls, t_lim)
    return states, t, (np.array(y) if status else None)


def _validate_numbers(**values) -> None:
    for key, value in values.items():
        if not (_is_number(value) and math.isfinite(value) and value > 0):
            raise ValueError(f"{key} = {value!r} is invalid: must be a finite number > 0")


def _check_block_loop_keys(system, params: Mapping) -> None:
    """Refuse a key no block of a block loop has, naming the nearest one."""
    known = set(system.params) | set(getattr(system, "ignored_params", ()))
    for blk in system.syslist:
        known |= set(blk.params)
    unknown = [k for k in params if k not in known]
    if unknown:
        raise unknown_keys_error(unknown, known, ": no block of this loop has it")


def _system_functions(system, params: Mapping):
    """``(rhs(t, x), out(t, x), merged params)`` through public API only.

    Neither a fused loop nor a block loop keeps state between calls here
    (a block loop is evaluated by :class:`wmr_control.loop.evaluate.BlockLoop`,
    its parameters passed to every call), so one loop can be simulated from
    several threads at once. (python-control's own ``input_output_response``
    stores the parameters of its last call on the blocks: give each thread
    its own loop there.)
    """
    merged = {**system.params, **dict(params)}
    if isinstance(system, ct.InterconnectedSystem):
        _check_block_loop_keys(system, params)
        rhs, out = BlockLoop(system).functions(params)
        return rhs, out, merged
    empty = np.zeros(0)
    updfcn, outfcn = system.updfcn, system.outfcn
    if hasattr(updfcn, "prepare"):
        updfcn.prepare(merged)  # validate every key once, before any work
    if outfcn is None:

        def out(t, x):
            return np.asarray(x, dtype=float)

    else:

        def out(t, x):
            return np.asarray(outfcn(t, x, empty, merged), dtype=float).reshape(-1)

    def rhs(t, x):
        return np.asarray(updfcn(t, x, empty, merged), dtype=float).reshape(-1)

    return rhs, out, merged


def _compiled_rk4(system, merged: Mapping):
    """For a fused loop whose right-hand side runs as machine code: fixed-step
    RK4 inside it (no Python call per step), else ``None``."""
    updfcn = system.updfcn
    if not hasattr(updfcn, "prepare"):
        return None
    fn, vector, module, compiled = updfcn.prepare(merged)
    if not compiled:
        return None
    mask = _monitored(system.state_labels)

    def run(t_seg, x_seg, step, limit, budget, calls, t_lim):
        y = np.array(x_seg, dtype=float)
        states = np.empty((y.size, len(t_seg)))
        used = np.zeros(1, dtype=np.int64)
        used[0] = calls[0]
        status, t_stop = module.rk4_on_grid(
            y,
            vector,
            np.asarray(t_seg, dtype=float),
            step,
            mask,
            limit,
            budget,
            states,
            used,
            float(t_lim),
        )
        calls[0] = int(used[0])
        if status != 0:
            from wmr_control.engine.compiled import describe_compiled_status as describe_status

            message, signal = describe_status(int(status), module, system.state_labels)
            raise SimulationError(message, time=float(t_stop), signal=signal)
        return states

    return run


def simulate(
    system: ct.NonlinearIOSystem,
    x0,
    t_final: float,
    *,
    params: Mapping | None = None,
    dt: float | None = None,
    method: str | None = None,
    rtol: float = DEFAULT_SOLVER["rtol"],
    atol: float = DEFAULT_SOLVER["atol"],
    fixed_step: float = 1e-3,
    max_rhs_calls: int | None = None,
    divergence_limit: float = DIVERGENCE_LIMIT,
    breaks=(),
    settings: Mapping | None = None,
    ignore_errors: bool = False,
) -> SimulationResult:
    """Simulate a closed loop without inputs from ``x0`` over ``[0, t_final]``.

    Parameters
    ----------
    system : NonlinearIOSystem
        E.g. from :func:`wmr_control.loop.closed_loop.closed_loop` (fused or block
        loop), or any system without inputs.
    x0 : array
        Initial state (:func:`wmr_control.loop.closed_loop.initial_state`).
    t_final : float
        Final time (s), > 0.
    params : dict, optional
        Parameter overrides, as for ``input_output_response``; every key must
        be one of the system's.
    dt : float, optional
        Output sampling step (s), default 0.01 (a sampled loop's outputs are
        at its samples: not given); the Table 3 integrals are solver states and
        do not depend on it.
    method : str, optional
        One of :data:`METHODS`: a ``scipy.integrate.solve_ivp`` method or
        ``"rk4"`` (fixed step ``fixed_step``); default ``DEFAULT_SOLVER``'s
        (``"rk4"`` inside the samples of a sampled loop).
    rtol, atol : float
        Tolerances of the adaptive solvers.
    fixed_step : float
        Step (s) of ``method="rk4"``; ``dt`` must be a whole multiple of it.
    max_rhs_calls : int, optional
        Budget of right-hand-side calls; beyond it the run stops with a
        :class:`SimulationError` instead of hanging; an RK4 run that needs
        more is refused before it starts. Default:
        :func:`wmr_control.loop.budget.default_budget` (50 000 per simulated
        second, at least 200 000, at most 20 million).
    divergence_limit : float
        Largest magnitude of a monitored state or posture error.
    breaks : sequence of float, optional
        More times (s) at which the right-hand side jumps, for plants of your
        own; the blocks' declared switching times
        (:func:`switching_time_keys`) are always used.
    settings : dict, optional
        Stored in the result (for repeating it).
    ignore_errors : bool, optional
        As python-control's ``input_output_response``: instead of raising
        :class:`SimulationError`, return what was simulated up to the failure
        with ``success = False``, ``message`` (what failed, with the time and
        the signal), ``t_stop`` and ``signal`` (the batch engine reports a
        failed run the same way: ``status``, ``t_stop``, ``messages``).

    Returns
    -------
    SimulationResult
        A ``control.TimeResponseData`` with ``metrics`` and ``settings``.

    Raises
    ------
    SimulationError
        With the time and the signal, on a singular denominator, a
        non-finite or diverging state, a solver failure or an exhausted budget.
    """
    if hasattr(system, "sample_time") and hasattr(system, "simulate"):  # a sampled loop
        if dt is not None and abs(dt - system.sample_time) > 1e-12 * system.sample_time:
            raise ValueError(
                f"dt = {dt!r} is invalid for a sampled loop: its outputs are at its samples, "
                f"dt = sample_time = {system.sample_time!r} s (or leave dt out)"
            )
        # One driver: RK4 of at most fixed_step inside each sample, or RK45.
        solver = {} if method is None else {"method": method}
        return system.simulate(
            t_final, x0, params=params, max_step=fixed_step, rtol=rtol, atol=atol,
            max_rhs_calls=max_rhs_calls, breaks=breaks, ignore_errors=ignore_errors, **solver,
        )  # fmt: skip
    dt = 0.01 if dt is None else dt
    method = DEFAULT_SOLVER["method"] if method is None else method
    _validate_numbers(
        t_final=t_final,
        dt=dt,
        rtol=rtol,
        atol=atol,
        fixed_step=fixed_step,
        divergence_limit=divergence_limit,
    )
    t_final, dt, fixed_step = float(t_final), float(dt), float(fixed_step)
    if method not in METHODS:
        raise ValueError(f"method = {method!r} is invalid: allowed values are {METHODS}")
    max_rhs_calls = check_budget(max_rhs_calls, t_final, method, fixed_step, "fixed_step")
    if dt > t_final:
        raise ValueError(f"dt = {dt!r} is invalid: must be <= t_final = {t_final!r}")
    n_out = t_final / dt
    if abs(n_out - round(n_out)) > 1e-6 * max(1.0, n_out):  # float32 inputs pass
        raise ValueError(
            f"dt = {dt!r} is invalid: t_final = {t_final!r} must be a whole number of output steps"
        )
    if method == "rk4":
        ratio = dt / fixed_step
        if fixed_step > dt * (1 + 1e-9) or abs(ratio - round(ratio)) > 1e-6 * ratio:
            raise ValueError(
                f"fixed_step = {fixed_step!r} is invalid: the output step dt = {dt!r} must be a "
                "whole multiple of it (outputs are at their stated times)"
            )
    params = dict(params or {})
    x0 = np.asarray(x0, dtype=float).reshape(-1)
    if x0.size != system.nstates:
        raise ValueError(
            f"x0: expected {system.nstates} states {system.state_labels}, got {x0.size}"
        )
    _check_state(system, [0.0], x0[:, None], divergence_limit)
    rhs, out, merged = _system_functions(system, params)
    breaks = _breaks(system, t_final, params, breaks)
    grid = np.linspace(0.0, t_final, int(round(n_out)) + 1)
    calls = [0]

    def counted(t, x):
        calls[0] += 1
        if calls[0] > max_rhs_calls:
            raise SimulationError(
                f"the budget of max_rhs_calls = {max_rhs_calls} right-hand-side calls is "
                f"exhausted at t = {t:.6g} of {t_final:g} s (default: "
                f"{RHS_BUDGET_PER_SECOND} per simulated second); raise max_rhs_calls, or use "
                "method='rk4' with a stated fixed_step for a switching law",
                time=float(t),
                signal=None,
            )
        # Inside a segment the dynamics are those *before* its closing switch:
        # a stage evaluated at the break itself takes the left limit, so an
        # event at tb acts from tb on, never inside the step that ends there.
        return rhs(min(t, segment_end[0]), x)

    segment_end = [t_final]
    times, states = [], []
    start = _time.perf_counter()
    x_seg = x0
    machine = _compiled_rk4(system, merged) if method == "rk4" else None
    failure = None
    try:
        for k, (ta, tb) in enumerate(zip(breaks[:-1], breaks[1:])):
            segment_end[0] = tb if tb >= t_final else float(np.nextafter(tb, -np.inf))
            inner = grid[(grid > ta + 1e-12) & (grid < tb - 1e-12)]
            t_seg = np.concatenate([[ta], inner, [tb]])
            if machine is not None:
                seg_states = machine(
                    t_seg, x_seg, fixed_step, divergence_limit, max_rhs_calls, calls, segment_end[0]
                )
            elif method == "rk4":
                seg_states, t_stop, x_bad = _rk4(
                    counted, x_seg, fixed_step, t_seg, math.inf, segment_end[0]
                )
                if x_bad is not None:
                    _check_state(system, [t_stop], x_bad[:, None], divergence_limit)
            else:
                try:
                    sol = solve_ivp(
                        counted,
                        (ta, tb),
                        x_seg,
                        method=method,
                        t_eval=t_seg,
                        rtol=rtol,
                        atol=atol,
                    )
                except ValueError as exc:  # e.g. BDF's check of a NaN right-hand side
                    if "infs or NaNs" not in str(exc):
                        raise
                    raise SimulationError(
                        f"solver {method} failed: non-finite right-hand side ({exc})",
                        time=ta,
                        signal=None,
                    ) from None
                if sol.status != 0:
                    raise SimulationError(
                        f"solver {method} failed: {sol.message}",
                        time=float(sol.t[-1]) if len(sol.t) else ta,
                        signal=None,
                    )
                seg_states = sol.y
            _check_state(system, t_seg, seg_states, divergence_limit)
            keep = slice(0, None) if k == 0 else slice(1, None)
            times.append(t_seg[keep])
            states.append(seg_states[:, keep])
            x_seg = seg_states[:, -1]
    except SimulationError as err:
        if not ignore_errors:
            raise
        failure = err
    wall = _time.perf_counter() - start
    if not times:  # failed in the first segment: the initial state only
        times, states = [np.array([0.0])], [x0[:, None]]
    time_all = np.concatenate(times)
    state_all = np.concatenate(states, axis=1)
    outputs = np.empty((system.noutputs, time_all.size))
    try:
        for i, (t, x) in enumerate(zip(time_all, state_all.T)):
            outputs[:, i] = out(t, x)
        _check_errors(system, time_all, outputs, divergence_limit)
    except SimulationError as err:
        if not ignore_errors:
            raise
        failure = failure or err
        keep = time_all <= (err.time if err.time is not None else time_all[-1])
        keep[0] = True
        time_all, state_all, outputs = time_all[keep], state_all[:, keep], outputs[:, keep]
    signals = dict(zip(system.output_labels, outputs))
    state_map = dict(zip(system.state_labels, state_all))
    info = {
        "t_final": t_final,
        "dt": dt,
        "method": method,
        "rtol": rtol,
        "atol": atol,
        "fixed_step": fixed_step if method == "rk4" else None,
        "max_rhs_calls": max_rhs_calls,
        "params": params,
        "breaks": breaks,
        "fused": bool(getattr(system, "definition", None) is not None),
    }
    info.update(settings or {})
    result = SimulationResult(time_all, signals, state_map, info, calls[0], wall)
    # python-control's convention (input_output_response(..., ignore_errors=True)),
    # and the batch engine's: a status, the time and the signal where it stopped.
    result.success = failure is None
    result.message = "ok" if failure is None else str(failure)
    result.t_stop = float(time_all[-1]) if failure is None else failure.time
    result.signal = None if failure is None else failure.signal
    return result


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
    max_rhs_calls: int | None = None,
    fused: bool | None = None,
    compiled: bool | str = "auto",
    robot=None,
    nominal_robot=None,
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
        Controller options (:func:`wmr_control.loop.closed_loop.closed_loop`).
    dt, method, rtol, atol, fixed_step, max_rhs_calls
        As :func:`simulate`; ``method`` defaults to ``"rk4"`` for the laws
        that switch (the ``sgn`` ASMC, and the OASMC with
        ``tracking="sontag"``, whose Sontag law jumps at e = 0) and to
        ``"LSODA"`` (the default solver) otherwise.
    fused : bool, optional
        Run the fused loop (one generated function; the default whenever the
        controller is ``"oasmc"``/``"asmc"`` and the path symbolic) or the
        block loop (``False``).
    robot, nominal_robot : symbolic.robot.Robot, optional
        Another robot (and the controller's model of it), as
        :func:`wmr_control.loop.closed_loop.closed_loop` takes them: the
        scenario's path and events on your robot.
    compiled : {"auto", True, False}
        Evaluate the fused loop with numba's machine code: ``"auto"`` when
        it is already in the disk cache, ``True`` compiling it if needed
        (seconds, once per machine), ``False`` never. Same results.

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
    _validate_numbers(t_final=t_final)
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
        horizon=max(float(t_final), 1.0),
        fused=fused,
        compiled=compiled,
        robot=robot,
        nominal_robot=nominal_robot,
    )
    x0 = initial_state(system, sc.plant_state, params, s0=s0, gain0=gain0)
    label = controller if isinstance(controller, str) else controller.name
    settings = {
        **({"robot": robot} if robot is not None else {}),
        "scenario": sc.name,
        "controller": label,
        "s0": s0,
        "gain0": gain0,
        "tracking": tracking,
        "sdot": sdot,
        "switching": switching,
        "plant_state": list(sc.plant_state),
        "compiled": compiled,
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
        max_rhs_calls=max_rhs_calls,
        settings=settings,
    )
