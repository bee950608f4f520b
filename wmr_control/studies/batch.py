"""Many closed-loop runs at once, compiled: the batch engine.

The fused loop's generated right-hand side (:mod:`wmr_control.loop.fused`) is
compiled with numba together with an integrator, and every run of a batch —
its own initial state and parameters (mass properties, friction, gains,
event times) — is integrated in machine code, the runs spread over the local
cores (``numba.prange``).

Why numba: the generated code is straight-line scalar code on floats (the
subset :mod:`symbolic.program` prints), which numba compiles as it is, and
per-run adaptive step-size control needs a loop per run — vectorising across
runs with NumPy would force one step size on all of them or a masked,
branchy array code several times slower per run. ``cache=True`` keeps the
machine code on disk next to the generated module, so a new process (or a
Dask worker on the same machine) does not compile again.

The integrators:

- ``"RK45"``: the Dormand–Prince 5(4) pair with SciPy's ``RK45`` step-size
  control (same initial-step selection, error norm, safety factor and limits),
  per run; so the batch reproduces ``simulate(..., method="RK45")`` at the
  same tolerances;
- ``"rk4"``: the classical fixed step, for switching laws.

Both restart at each run's switching times (its ``plant_uncertainty_time``,
``plant_friction_time``), as :func:`wmr_control.loop.simulate.simulate` does.
A failing run (a guard, a non-finite or diverging state, a step below the
floating-point spacing, an exhausted budget) stops with its status, time and
signal; the other runs finish.
"""

from __future__ import annotations

import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from wmr_control.blocks.metrics import METRIC_NAMES
from wmr_control.engine.compiled import (
    INCOMPLETE,
    OUTPUT_FAILED,
    STATUS_TEXT,
    _drop_numba_cache,
    _validate,  # noqa: F401 - montecarlo's parameter check
    blamed_state,
    compiled_batch_module,
)
from wmr_control.engine.compiled import describe_compiled_status as describe_status
from wmr_control.engine.integrators import INTERNAL_ERROR, NOT_FINISHED
from wmr_control.engine.status import status_error
from wmr_control.loop.budget import DIVERGENCE_LIMIT, default_budget, monitored
from wmr_control.loop.fused import FusedLoop, slot_values
from wmr_control.loop.simulate import _breaks, _validate_numbers

__all__ = ["BatchResult", "run_batch", "run_grid", "STATUS_TEXT", "describe_status"]


@dataclass
class BatchResult:
    """The outcome of a batch of runs.

    Attributes
    ----------
    metrics : ndarray (runs x 5)
        The Table 3 integrals at the final time (NaN for a failed run), in
        the order of :data:`wmr_control.blocks.metrics.METRIC_NAMES`.
    final_state : ndarray (runs x states)
    status : ndarray of int
        0 for a run that reached ``t_final``.
    t_stop : ndarray
        Where each run ended (s).
    messages : list of str
        ``"ok"`` or what failed, with the time and the signal.
    rhs_calls : ndarray of int
    state_labels : list of str
    """

    metrics: np.ndarray
    final_state: np.ndarray
    status: np.ndarray
    t_stop: np.ndarray
    messages: list
    rhs_calls: np.ndarray
    state_labels: list = field(default_factory=list)

    @property
    def ok(self) -> np.ndarray:
        return self.status == 0

    def metrics_dicts(self) -> list[dict]:
        """One ``{metric: value}`` per run."""
        return [dict(zip(METRIC_NAMES, map(float, row))) for row in self.metrics]


def _message(status: int, t: float, module, labels, blamed: str | None = None) -> str:
    if status == 0:
        return "ok"
    message, signal = describe_status(status, module, labels)
    signal = signal or blamed
    where = f"t = {t:.6g} s" + (f", signal {signal!r}" if signal else "")
    return f"{message} ({where})"


def _integrate(module, y, p, starts, args) -> dict:
    """Run ``module.run_many`` on the rows of ``y`` (in place); if the
    compiled loop raises (a broken numba cache file, an exception inside the
    parallel loop), compile again in memory and run each run on its own, so
    that only a run that raises gets ``INTERNAL_ERROR``. Returns
    ``{row: exception text}`` of those."""
    status, t_stop, calls = args[-3:]
    try:
        module.run_many(y, p, *args)
        return {}
    except Exception as exc:  # reported per run below, never as "ok"
        first = exc
    import warnings

    warnings.warn(
        f"batch engine: the compiled loop raised {type(first).__name__}: {first}; "
        "compiling it again in memory and running each run on its own",
        RuntimeWarning,
        stacklevel=3,
    )
    _drop_numba_cache(module)
    module.jit(cache=False, again=True)
    errors = {}
    y[:] = starts
    for r in range(y.shape[0]):
        try:
            module.run_one(r, y, p, *args)
        except Exception as exc:
            status[r], t_stop[r], calls[r] = INTERNAL_ERROR, 0.0, 0
            errors[r] = f"{type(exc).__name__}: {exc}"
    return errors


def _runs(x0, params) -> tuple[np.ndarray, list]:
    """The initial states (one row per run; one row serves every run) and
    the overrides of ``run_batch``, checked."""
    error = TypeError(
        f"x0 = {x0!r} is invalid: must be an array of numbers (runs x states, or one row of states)"
    )
    try:  # NumPy would read the text "1.0" as a number, and True as 1
        if isinstance(x0, (str, bytes)) or np.asarray(x0).dtype.kind in "bSUV":
            raise error
        x0 = np.atleast_2d(np.asarray(x0, dtype=float))
    except (TypeError, ValueError):
        raise error from None
    overrides = list(params) if params is not None else [{}] * x0.shape[0]
    if x0.shape[0] == 1 and len(overrides) > 1:
        x0 = np.repeat(x0, len(overrides), axis=0)
    if len(overrides) != x0.shape[0]:
        raise ValueError(f"params: {len(overrides)} dicts for {x0.shape[0]} initial states")
    return x0, overrides


def _output_error(module, t: float, y, p, loop):
    """The :class:`SimulationError` of the loop's outputs at ``(t, y)`` (a
    law's command that is NaN or infinite before the actuator saturates it),
    or None: the Python loops check the outputs, the integrators only the
    rates, in which the saturation hides a NaN command."""
    y = np.ascontiguousarray(y, dtype=float)
    buf = np.zeros(len(loop.output_labels))
    code = int(module.out(float(t), y, p, buf))
    if code == 0:
        return None
    labels = list(loop.output_labels)
    return status_error(code, float(t), module, labels, loop.state_labels, list(y), buf)


def run_batch(
    loop: FusedLoop,
    x0,
    params: Sequence[Mapping] | None = None,
    *,
    t_final: float = 20.0,
    method: str | None = None,
    rtol: float = 1e-5,
    atol: float = 1e-7,
    fixed_step: float = 1e-3,
    max_rhs_calls: int | None = None,
    divergence_limit: float = DIVERGENCE_LIMIT,
) -> BatchResult:
    """Integrate many runs of one fused loop, each with its own initial state
    and parameter overrides.

    Parameters
    ----------
    loop : FusedLoop or SampledLoop
        From :func:`wmr_control.loop.fused.fused_loop` (or ``closed_loop(..., fused=True)``),
        or a sampled-data loop (``closed_loop(..., sample_time=Ts)``): its
        discrete controller and continuous plant as one machine-code loop
        per run (:meth:`~wmr_control.loop.sampled.SampledLoop.run_many`;
        ``method="rk4"`` with steps of at most ``fixed_step`` inside each
        sample; every sensor model).
    x0 : array (runs x states) or (states,)
        Initial states (:func:`wmr_control.loop.closed_loop.initial_state`); one
        row is used for every run.
    params : sequence of dict, optional
        Per-run overrides of ``loop.params`` (one dict per run); for a
        sampled loop ``sample_time`` too (the plant runs on from the last
        sample to ``t_final``, so ``t_final`` need not be a whole number of
        samples).
    t_final : float
        Final time (s).
    method : {"RK45", "rk4"}, optional
        Adaptive Dormand–Prince with SciPy's step control, per run, or the
        fixed-step RK4 (``fixed_step``). Default ``"RK45"``; ``"rk4"`` (the
        only one) for a sampled loop.
    rtol, atol, fixed_step, max_rhs_calls, divergence_limit
        As :func:`wmr_control.loop.simulate.simulate` (the budget is per run).

    Returns
    -------
    BatchResult
        A run whose loop outputs (a law's command before the actuator) are
        not finite at its start or at its end fails, naming the signal.

    Raises
    ------
    TypeError
        A loop that is neither fused nor sampled; ``x0`` not an array of numbers.
    ValueError
        A setting that is not a finite number > 0 (``max_rhs_calls``: an
        int >= 1), an unknown method, states of the wrong shape.
    """
    from wmr_control.loop.sampled import SampledLoop

    _validate_numbers(
        t_final=t_final,
        rtol=rtol,
        atol=atol,
        fixed_step=fixed_step,
        divergence_limit=divergence_limit,
    )
    if max_rhs_calls is not None and (
        isinstance(max_rhs_calls, bool)
        or not isinstance(max_rhs_calls, numbers.Integral)
        or max_rhs_calls < 1
    ):
        raise ValueError(f"max_rhs_calls = {max_rhs_calls!r} is invalid: must be an int >= 1")
    x0, overrides = _runs(x0, params)
    if isinstance(loop, SampledLoop):
        method = "rk4" if method is None else method
        return _run_sampled_batch(loop, x0, overrides, t_final, method, fixed_step)
    method = "RK45" if method is None else method
    if not isinstance(loop, FusedLoop):
        raise TypeError(
            "loop must be a fused loop (closed_loop(..., fused=True)) or a sampled loop "
            f"(closed_loop(..., sample_time=Ts)), got {type(loop).__name__}"
        )
    if method not in ("RK45", "rk4"):
        raise ValueError(f"method = {method!r} is invalid: allowed values are ('RK45', 'rk4')")
    n_states = len(loop.state_labels)
    if x0.shape[1] != n_states:
        raise ValueError(
            f"x0: each row needs {n_states} states {loop.state_labels}, got {x0.shape}"
        )
    if not np.all(np.isfinite(x0)):
        raise ValueError("x0: initial states must be finite")
    if max_rhs_calls is None:
        max_rhs_calls = default_budget(t_final)
    n_runs = x0.shape[0]
    definition = loop.definition
    checked = [definition.validate({**loop.params, **dict(o)}) for o in overrides]
    switching = tuple(definition.switching_time_keys)
    groups: dict = {}
    for i, c in enumerate(checked):
        groups.setdefault(tuple(c[k] for k in definition.choice_keys), []).append(i)
    status = np.full(n_runs, NOT_FINISHED, dtype=np.int64)
    t_stop = np.zeros(n_runs)
    calls = np.zeros(n_runs, dtype=np.int64)
    final = x0.copy()
    messages = [""] * n_runs
    mask = monitored(loop.state_labels)

    def output_failed(i: int, error) -> None:
        status[i], t_stop[i], messages[i] = OUTPUT_FAILED, error.time, str(error)

    for choices, rows in groups.items():
        module = compiled_batch_module(loop, choices)
        p = {i: np.array(slot_values(module.PARAM_SLOTS, checked[i]), dtype=float) for i in rows}
        at_start = {i: _output_error(module, 0.0, x0[i], p[i], loop) for i in rows}
        for i in [i for i in rows if at_start[i] is not None]:
            output_failed(i, at_start[i])
        rows = [i for i in rows if at_start[i] is None]
        if not rows:
            continue
        brk = np.zeros((len(rows), len(switching) + 2))
        nbrk = np.zeros(len(rows), dtype=np.int64)
        for r, i in enumerate(rows):
            points = _breaks(loop, float(t_final), checked[i])
            brk[r, : len(points)] = points
            nbrk[r] = len(points)
        y = np.ascontiguousarray(x0[rows])
        pr = np.array([p[i] for i in rows]).reshape(len(rows), -1)
        st = np.full(len(rows), NOT_FINISHED, dtype=np.int64)
        ts = np.zeros(len(rows))
        cs = np.zeros(len(rows), dtype=np.int64)
        args = (
            brk,
            nbrk,
            0 if method == "RK45" else 1,
            float(rtol),
            float(atol),
            float(fixed_step),
            mask,
            float(divergence_limit),
            int(max_rhs_calls),
            st,
            ts,
            cs,
        )
        errors = _integrate(module, y, pr, x0[rows], args)
        for r, i in enumerate(rows):
            code, t_end = int(st[r]), float(ts[r])
            if code == 0 and not (t_end >= t_final * (1 - 1e-12) and np.isfinite(y[r]).all()):
                code = INCOMPLETE  # never "ok" before the final time
            status[i], t_stop[i], calls[i] = code, t_end, cs[r]
            final[i] = y[r]
            blamed = blamed_state(
                code, t_end, y[r], pr[r], module, loop.state_labels, mask, atol, rtol
            )
            messages[i] = _message(code, t_end, module, loop.state_labels, blamed)
            if r in errors:
                messages[i] += f": {errors[r]}"
            at_end = _output_error(module, t_end, y[r], pr[r], loop) if code == 0 else None
            if at_end is not None:
                output_failed(i, at_end)
    return _result(final, status, t_stop, messages, calls, list(loop.state_labels))


def _result(final, status, t_stop, messages, calls, labels) -> BatchResult:
    """The batch's result; the Table 3 integrals of a failed run are NaN."""
    metrics = final[:, [labels.index(f"metrics_{m}") for m in METRIC_NAMES]].copy()
    metrics[status != 0] = np.nan
    return BatchResult(metrics, final, status, t_stop, messages, calls, labels)


def _run_sampled_batch(loop, x0, overrides, t_final, method, fixed_step) -> BatchResult:
    """The batch engine on a sampled-data loop (:meth:`SampledLoop.run_many`)."""
    out = loop.run_many(x0, overrides, t_final=float(t_final), max_step=float(fixed_step),
                        method=method)  # fmt: skip
    calls = np.zeros(len(out["status"]), dtype=np.int64)  # fixed steps: not counted
    return _result(
        out["final"], out["status"], out["t_stop"], out["messages"], calls, list(loop.state_labels)
    )


def run_grid(
    scenarios: Sequence[str] = ("sim1", "sim2"),
    controllers: Sequence[str] = ("oasmc", "asmc"),
    params: Sequence[Mapping] = ({},),
    plant_states: Sequence | None = None,
    *,
    t_final: float | None = None,
    gain0: float | None = None,
    **options,
):
    """Every combination of scenarios × controllers × parameter sets × initial
    robot states, on the batch engine; one row per run.

    Parameters
    ----------
    scenarios, controllers : sequences of names
    params : sequence of dict
        Parameter overrides, one set per entry (applied on top of each
        scenario's own events).
    plant_states : sequence of 5-sequences, optional
        Initial ``(x, y, psi, v, psidot)`` of the robot; default each
        scenario's.
    t_final : float, optional
        Default: each scenario's.
    gain0 : float, optional
        Initial adaptive gains (:func:`wmr_control.loop.closed_loop.initial_state`).
    **options
        Passed to :func:`run_batch` (``method``, ``rtol`` …).

    Returns
    -------
    pandas.DataFrame
        ``scenario, controller, params (index), state (index)``, the five
        Table 3 integrals, ``status`` (``"ok"`` or what failed), ``t_stop``,
        ``rhs_calls``.

    Examples
    --------
    >>> table = run_grid(["sim1"], ["asmc"], [{}, {"plant_M": 7.0}], t_final=1.0)
    >>> list(table["status"])
    ['ok', 'ok']
    """
    import pandas as pd

    from wmr_control.loop.closed_loop import closed_loop, initial_state
    from wmr_control.loop.scenarios import get_scenario

    rows = []
    for name in scenarios:
        sc = get_scenario(name)
        states = [sc.plant_state] if plant_states is None else list(plant_states)
        for controller in controllers:
            loop = closed_loop(sc.path, controller=controller, params=sc.params, fused=True)
            combos = [(i, j) for i in range(len(params)) for j in range(len(states))]
            overrides = [dict(params[i]) for i, _ in combos]
            x0s = [
                initial_state(loop, states[j], overrides[k], gain0=gain0)
                for k, (_, j) in enumerate(combos)
            ]
            res = run_batch(
                loop,
                np.array(x0s),
                overrides,
                t_final=sc.t_final if t_final is None else t_final,
                **options,
            )
            for k, (i, j) in enumerate(combos):
                row = {"scenario": sc.name, "controller": controller, "params": i, "state": j}
                row.update(zip(METRIC_NAMES, map(float, res.metrics[k])))
                row["status"] = "ok" if res.status[k] == 0 else res.messages[k]
                row["t_stop"] = float(res.t_stop[k])
                row["rhs_calls"] = int(res.rhs_calls[k])
                rows.append(row)
    return pd.DataFrame(rows)
