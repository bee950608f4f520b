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

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from wmr_control.blocks.metrics import METRIC_NAMES
from wmr_control.loop.fused import (
    CHOICE_KEYS,
    FusedLoop,
    generated_module,
    slot_values,
    validate_params,
)
from wmr_control.loop.fused import describe_status as fused_status
from wmr_control.loop.simulate import (
    DIVERGENCE_LIMIT,
    MIN_RHS_BUDGET,
    RHS_BUDGET_PER_SECOND,
    SWITCHING_TIME_KEYS,
    _monitored,
)

__all__ = ["BatchResult", "run_batch", "run_grid", "STATUS_TEXT", "describe_status"]

#: Integrator status codes (the generated function's own codes are the
#: guard numbers, and -1 - i for a non-finite rate of state i).
STEP_TOO_SMALL = -100_000
BUDGET_EXHAUSTED = -100_001
DIVERGING = -100_002
NONFINITE_STATE = -100_003
STATUS_TEXT = {
    STEP_TOO_SMALL: "the step size fell below the spacing of floating-point numbers",
    BUDGET_EXHAUSTED: "the budget of right-hand-side calls is exhausted",
    DIVERGING: "a state diverged",
    NONFINITE_STATE: "a state became non-finite",
}

# The integrators, appended to the generated module (numba flavour), where
# they call its ``rhs``. Dormand-Prince coefficients and step control follow
# scipy.integrate.RK45.
_INTEGRATORS = """

import numba as _nb
import numpy as _np

rhs = _nb.njit(cache=True, error_model="numpy")(rhs)
out = _nb.njit(cache=True, error_model="numpy")(out)

_C = _np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0])
_A = _np.array([
    [0.0, 0.0, 0.0, 0.0, 0.0],
    [1 / 5, 0.0, 0.0, 0.0, 0.0],
    [3 / 40, 9 / 40, 0.0, 0.0, 0.0],
    [44 / 45, -56 / 15, 32 / 9, 0.0, 0.0],
    [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0.0],
    [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656],
])
_B = _np.array([35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84])
_E = _np.array([-71 / 57600, 0.0, 71 / 16695, -71 / 1920, 17253 / 339200, -22 / 525, 1 / 40])


@_nb.njit(cache=True)
def _rms(v, scale):
    s = 0.0
    for i in range(v.size):
        z = v[i] / scale[i]
        s += z * z
    return math.sqrt(s / v.size)


@_nb.njit(cache=True)
def _bad_state(x, mask, limit):
    for i in range(x.size):
        if not math.isfinite(x[i]):
            return -100_003
        if mask[i] and abs(x[i]) > limit:
            return -100_002
    return 0


@_nb.njit(cache=True)
def _rk45_segment(t0, t1, y, p, rtol, atol, mask, limit, calls, max_calls, work):
    n = y.size
    f = work[0]
    K = work[1:8]
    ytmp = work[8]
    scale = work[9]
    status = rhs(t0, y, p, f)
    calls[0] += 1
    if status != 0:
        return status, t0
    # Initial step, as scipy's select_initial_step (order 4).
    for i in range(n):
        scale[i] = atol + abs(y[i]) * rtol
    d0 = _rms(y, scale)
    d1 = _rms(f, scale)
    interval = t1 - t0
    if d0 < 1e-5 or d1 < 1e-5:
        h0 = 1e-6
    else:
        h0 = 0.01 * d0 / d1
    h0 = min(h0, interval)
    for i in range(n):
        ytmp[i] = y[i] + h0 * f[i]
    status = rhs(t0 + h0, ytmp, p, K[0])
    calls[0] += 1
    if status != 0:
        return status, t0 + h0
    s = 0.0
    for i in range(n):
        z = (K[0][i] - f[i]) / scale[i]
        s += z * z
    d2 = math.sqrt(s / n) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / 5.0)
    h_abs = min(100 * h0, h1, interval)
    t = t0
    y_new = work[10]
    f_new = work[11]
    while t < t1:
        min_step = 10 * abs(_np.nextafter(t, _np.inf) - t)
        if h_abs < min_step:
            h_abs = min_step
        rejected = False
        while True:
            if h_abs < min_step:
                return -100_000, t
            h = h_abs
            t_new = t + h
            if t_new - t1 > 0:
                t_new = t1
            h = t_new - t
            h_abs = abs(h)
            for i in range(n):
                K[0][i] = f[i]
            for s_ in range(1, 6):
                for i in range(n):
                    acc = 0.0
                    for j in range(s_):
                        acc += K[j][i] * _A[s_, j]
                    ytmp[i] = y[i] + acc * h
                status = rhs(t + _C[s_] * h, ytmp, p, K[s_])
                calls[0] += 1
                if status != 0:
                    return status, t + _C[s_] * h
            for i in range(n):
                acc = 0.0
                for j in range(6):
                    acc += K[j][i] * _B[j]
                y_new[i] = y[i] + h * acc
            status = rhs(t + h, y_new, p, f_new)
            calls[0] += 1
            if status != 0:
                return status, t + h
            for i in range(n):
                K[6][i] = f_new[i]
            s = 0.0
            for i in range(n):
                acc = 0.0
                for j in range(7):
                    acc += K[j][i] * _E[j]
                sc = atol + max(abs(y[i]), abs(y_new[i])) * rtol
                z = acc * h / sc
                s += z * z
            error_norm = math.sqrt(s / n)
            if calls[0] > max_calls:
                return -100_001, t
            if error_norm < 1:
                if error_norm == 0:
                    factor = 10.0
                else:
                    factor = min(10.0, 0.9 * error_norm ** (-1.0 / 5.0))
                if rejected:
                    factor = min(1.0, factor)
                h_abs *= factor
                break
            h_abs *= max(0.2, 0.9 * error_norm ** (-1.0 / 5.0))
            rejected = True
        t = t_new
        for i in range(n):
            y[i] = y_new[i]
            f[i] = f_new[i]
        bad = _bad_state(y, mask, limit)
        if bad != 0:
            return bad, t
    return 0, t1


@_nb.njit(cache=True)
def _rk4_segment(t0, t1, y, p, step, mask, limit, calls, max_calls, work):
    n = y.size
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    ytmp = work[4]
    t = t0
    tol = 1e-9 * step
    while t < t1 - tol:
        h = min(step, t1 - t)
        if t1 - (t + h) < tol:
            h = t1 - t
        st = rhs(t, y, p, k1)
        if st != 0:
            return st, t
        for i in range(n):
            ytmp[i] = y[i] + h / 2 * k1[i]
        st = rhs(t + h / 2, ytmp, p, k2)
        if st != 0:
            return st, t + h / 2
        for i in range(n):
            ytmp[i] = y[i] + h / 2 * k2[i]
        st = rhs(t + h / 2, ytmp, p, k3)
        if st != 0:
            return st, t + h / 2
        for i in range(n):
            ytmp[i] = y[i] + h * k3[i]
        st = rhs(t + h, ytmp, p, k4)
        if st != 0:
            return st, t + h
        calls[0] += 4
        for i in range(n):
            y[i] = y[i] + h / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i])
        t = t1 if abs(t1 - (t + h)) < tol else t + h
        bad = _bad_state(y, mask, limit)
        if bad != 0:
            return bad, t
        if calls[0] > max_calls:
            return -100_001, t
    return 0, t1


@_nb.njit(cache=True)
def rk4_on_grid(y, p, t_out, step, mask, limit, max_calls, states, calls):
    # Fixed-step RK4 from t_out[0] through every time of t_out (one segment),
    # the states at exactly those times written to the columns of states.
    work = _np.empty((5, y.size))
    for i in range(y.size):
        states[i, 0] = y[i]
    for k in range(1, t_out.size):
        st, tf = _rk4_segment(
            t_out[k - 1], t_out[k], y, p, step, mask, limit, calls, max_calls, work
        )
        if st != 0:
            return st, tf
        for i in range(y.size):
            states[i, k] = y[i]
    return 0, t_out[t_out.size - 1]


@_nb.njit(cache=True)
def _one_run(y, p, breaks, nbreaks, method, rtol, atol, step, mask, limit, max_calls, work):
    calls = _np.zeros(1, dtype=_np.int64)
    for k in range(nbreaks - 1):
        if method == 0:
            st, tf = _rk45_segment(
                breaks[k], breaks[k + 1], y, p, rtol, atol, mask, limit, calls, max_calls, work
            )
        else:
            st, tf = _rk4_segment(
                breaks[k], breaks[k + 1], y, p, step, mask, limit, calls, max_calls, work
            )
        if st != 0:
            return st, tf, calls[0]
    return 0, breaks[nbreaks - 1], calls[0]


@_nb.njit(cache=True, parallel=True)
def run_many(x0, params, breaks, nbreaks, method, rtol, atol, step, mask, limit, max_calls,
             status, t_stop, calls):
    n_runs, n = x0.shape
    for r in _nb.prange(n_runs):
        work = _np.empty((12, n))
        st, tf, c = _one_run(
            x0[r], params[r], breaks[r], nbreaks[r], method, rtol, atol, step, mask, limit,
            max_calls, work,
        )
        status[r] = st
        t_stop[r] = tf
        calls[r] = c
"""


def _build(source: str) -> str:
    return _INTEGRATORS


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


def describe_status(status: int, module, labels) -> tuple[str, str | None]:
    """``(message, signal)`` of a non-zero status of the compiled code: an
    integrator's own (:data:`STATUS_TEXT`) or the generated function's."""
    if status in STATUS_TEXT:
        return STATUS_TEXT[status], None
    message, signal = fused_status(status, module, labels)
    if status < 0:
        message = "non-finite right-hand side"
    return message, signal


def _message(status: int, t: float, module, labels) -> str:
    if status == 0:
        return "ok"
    message, signal = describe_status(status, module, labels)
    where = f"t = {t:.6g} s" + (f", signal {signal!r}" if signal else "")
    return f"{message} ({where})"


def compiled_batch_module(loop, choices: tuple):
    """The numba flavour of the generated module of ``loop`` (a fused loop or
    its :class:`~wmr_control.loop.fused.LoopDefinition`), with the integrators
    (compiled on first use, then loaded from numba's on-disk cache)."""
    definition = getattr(loop, "definition", loop)
    return generated_module(definition, choices, flavour="numba", build=_build)


def run_batch(
    loop: FusedLoop,
    x0,
    params: Sequence[Mapping] | None = None,
    *,
    t_final: float = 20.0,
    method: str = "RK45",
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
    loop : FusedLoop
        From :func:`wmr_control.loop.fused.fused_loop` (or ``closed_loop(..., fused=True)``).
    x0 : array (runs x states) or (states,)
        Initial states (:func:`wmr_control.loop.closed_loop.initial_state`); one
        row is used for every run.
    params : sequence of dict, optional
        Per-run overrides of ``loop.params`` (one dict per run).
    t_final : float
        Final time (s).
    method : {"RK45", "rk4"}
        Adaptive Dormand–Prince with SciPy's step control, per run, or the
        fixed-step RK4 (``fixed_step``).
    rtol, atol, fixed_step, max_rhs_calls, divergence_limit
        As :func:`wmr_control.loop.simulate.simulate` (the budget is per run).

    Returns
    -------
    BatchResult
    """
    if not isinstance(loop, FusedLoop):
        raise TypeError(
            f"loop must be a fused loop (closed_loop(..., fused=True)), got {type(loop).__name__}"
        )
    if method not in ("RK45", "rk4"):
        raise ValueError(f"method = {method!r} is invalid: allowed values are ('RK45', 'rk4')")
    for key, value in (
        ("t_final", t_final),
        ("rtol", rtol),
        ("atol", atol),
        ("fixed_step", fixed_step),
        ("divergence_limit", divergence_limit),
    ):
        if not (isinstance(value, (int, float, np.number)) and math.isfinite(value) and value > 0):
            raise ValueError(f"{key} = {value!r} is invalid: must be a finite number > 0")
    x0 = np.atleast_2d(np.asarray(x0, dtype=float))
    n_states = len(loop.state_labels)
    if x0.shape[1] != n_states:
        raise ValueError(
            f"x0: each row needs {n_states} states {loop.state_labels}, got {x0.shape}"
        )
    overrides = list(params) if params is not None else [{}] * x0.shape[0]
    if x0.shape[0] == 1 and len(overrides) > 1:
        x0 = np.repeat(x0, len(overrides), axis=0)
    if len(overrides) != x0.shape[0]:
        raise ValueError(f"params: {len(overrides)} dicts for {x0.shape[0]} initial states")
    if not np.all(np.isfinite(x0)):
        raise ValueError("x0: initial states must be finite")
    if max_rhs_calls is None:
        max_rhs_calls = max(MIN_RHS_BUDGET, int(RHS_BUDGET_PER_SECOND * t_final))
    n_runs = x0.shape[0]
    checked = [validate_params(loop.definition, {**loop.params, **dict(o)}) for o in overrides]
    groups: dict = {}
    for i, c in enumerate(checked):
        groups.setdefault(tuple(c[k] for k in CHOICE_KEYS), []).append(i)
    status = np.zeros(n_runs, dtype=np.int64)
    t_stop = np.zeros(n_runs)
    calls = np.zeros(n_runs, dtype=np.int64)
    final = x0.copy()
    messages = [""] * n_runs
    mask = _monitored(loop.state_labels)
    for choices, rows in groups.items():
        module = compiled_batch_module(loop, choices)
        p = np.array([slot_values(module.PARAM_SLOTS, checked[i]) for i in rows], dtype=float)
        brk = np.zeros((len(rows), len(SWITCHING_TIME_KEYS) + 2))
        nbrk = np.zeros(len(rows), dtype=np.int64)
        for r, i in enumerate(rows):
            times = [float(checked[i][k]) for k in SWITCHING_TIME_KEYS]
            points = sorted({0.0, *(tb for tb in times if 0.0 < tb < t_final)}) + [float(t_final)]
            brk[r, : len(points)] = points
            nbrk[r] = len(points)
        y = np.ascontiguousarray(x0[rows])
        st = np.zeros(len(rows), dtype=np.int64)
        ts = np.zeros(len(rows))
        cs = np.zeros(len(rows), dtype=np.int64)
        module.run_many(
            y,
            p,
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
        for r, i in enumerate(rows):
            status[i], t_stop[i], calls[i] = st[r], ts[r], cs[r]
            final[i] = y[r]
            messages[i] = _message(int(st[r]), float(ts[r]), module, loop.state_labels)
    idx = [loop.state_labels.index(f"metrics_{m}") for m in METRIC_NAMES]
    metrics = final[:, idx].copy()
    metrics[status != 0] = np.nan
    return BatchResult(metrics, final, status, t_stop, messages, calls, list(loop.state_labels))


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
