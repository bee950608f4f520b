"""Running a sampled loop: its generated module, initial state, runs, recordings and errors.

One driver (:func:`wmr_control.engine.integrators.run_sampled`) runs every
sampled loop: as plain Python over the Python flavour of the loop's
generated module (``compiled=False``; the C controller and external plants
plug in there), or as numba machine code over the numba flavour (one run,
or a batch spread over the cores). Failures are reported with the time and
the signal, as every loop's are.
"""

from __future__ import annotations

import math
import numbers
import time as _time
from dataclasses import dataclass

import numpy as np

from wmr_control.core.errors import SimulationError
from wmr_control.engine import integrators
from wmr_control.engine.compiled import (
    STATUS_TEXT,
    blamed_state,
    bound,
    compiled_batch_module,
    integrators_source,
)
from wmr_control.engine.hybrid import function_view, noise_table
from wmr_control.engine.status import describe_status
from wmr_control.loop.budget import DIVERGENCE_LIMIT, check_budget, monitored

__all__ = [
    "check_machine_code",
    "check_samples",
    "loop_state",
    "module",
    "run_many",
    "simulate",
    "state_labels",
]

METHODS = ("rk4", "RK45")
#: Most samples of one run: recorded by ``simulate``, run by the batch engine.
MAX_RECORDED_SAMPLES = 1_000_000
MAX_BATCH_SAMPLES = 20_000_000


def check_samples(sample_time: float, t_final: float, limit: int) -> int:
    """The number of whole samples in ``t_final``; ValueError naming both
    when a run would take more than ``limit`` samples."""
    n = int(math.floor(t_final / sample_time + 1e-9))
    if n > limit:
        raise ValueError(
            f"sample_time = {sample_time!r} is invalid with t_final = {t_final!r}: {n} samples, "
            f"more than the {limit} one run may take (a larger sample time or a shorter run)"
        )
    return n


#: The seed of the loop's noise channels (the gyro's), a parameter of the
#: loop: a Monte Carlo study can draw it per run.
SENSORS_SEED_KEY = "sensors_seed"


def check_seed(value) -> int:
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)
    if not (ok and value >= 0 and float(value) == int(value)):
        raise ValueError(
            f"{SENSORS_SEED_KEY} = {value!r} is invalid: must be a whole number >= 0 (the seed "
            "of the gyro's noise)"
        )
    return int(value)


@dataclass(frozen=True)
class RunValues:
    """One run's validated values (:meth:`SampledLoop.run_values`)."""

    sample_time: float
    values: dict
    vector: list
    switching: list
    seed: int


class _ContinuousView:
    """What the continuous part of a loop is called by name (its states,
    outputs, switching times)."""

    def __init__(self, loop) -> None:
        d = loop.definition
        self.state_labels = d.state_labels[: d.n_continuous]
        self.output_labels = list(d.output_labels)
        self.n_states = d.n_continuous
        self._loop = loop

    def switching_times(self, t_final: float) -> list[float]:
        times = self._loop.run_values().switching
        return [t for t in times if 0.0 < t < t_final]


def continuous_view(loop) -> _ContinuousView:
    """The continuous part of ``loop`` by name (``loop.continuous``)."""
    return _ContinuousView(loop)


def state_labels(loop) -> list[str]:
    """The loop's state labels: the definition's, the controller blocks'
    states prefixed ``controller_``."""
    d = loop.definition
    ctrl = {name for name, decl in d.discrete if name != "sensors"}
    out = []
    for label in d.state_labels:
        block = next((b for b in ctrl if label.startswith(f"{b}_")), None)
        out.append(f"controller_{label}" if block else label)
    return out


def module(loop, compiled: bool = False):
    """The loop's generated module: Python (the driver runs as Python) or
    numba machine code (compiled on first use)."""
    if compiled:
        return compiled_batch_module(loop.definition, ())
    return loop.definition.module((), "python", integrators_source())


def _functions(loop, compiled: bool, values):
    """``(module, functions)``: the functions the driver runs, the module's
    own when compiled; as Python, on lists, with the C step where it applies."""
    mod = module(loop, compiled)
    if compiled:
        return mod, mod
    overrides = {}
    if loop._c is not None:
        from wmr_control.loop.sampled_c import c_update

        overrides["update"] = c_update(loop, mod.update, values)
    ns = bound(mod, **overrides)
    plant = loop._build.get("plant")
    if plant is not None:
        from wmr_control.loop.external import external_advance

        d = loop.definition
        ns["advance"] = external_advance(
            plant,
            ns.advance,
            ns.out,
            [d.output_labels.index(n) for n in plant.inputs],
            list(range(d.n_continuous + d.n_held, d.discrete_start)),
            len(d.output_labels),
        )
    return mod, ns


def continuous_state(loop, plant_state) -> np.ndarray:
    """The continuous state at t = 0 from the robot's ``(x, y, psi, v, psidot)``:
    the plant's states, the reference's branch of atan2 at t = 0, the rest 0."""
    plant_state = np.asarray(plant_state, dtype=float).reshape(-1)
    if plant_state.size != 5 or not np.all(np.isfinite(plant_state)):
        raise ValueError(
            f"plant_state: need 5 finite values (x, y, psi, v, psidot), got {plant_state.tolist()}"
        )
    d = loop.definition
    labels = d.state_labels[: d.n_continuous]
    x0 = np.zeros(d.n_continuous)
    index = {lbl: i for i, lbl in enumerate(labels)}
    for name, value in zip(("x", "y", "psi", "v", "psidot"), plant_state):
        if f"plant_{name}" in index:  # an external plant keeps its own state
            x0[index[f"plant_{name}"]] = value
    if "reference_psir_int" in index:
        # psir_int = 0 picks the branch of atan2 nearest 0: the heading the
        # continuous loop starts from.
        mod = module(loop)
        out = np.zeros(len(d.output_labels))
        p = np.asarray(loop.run_values().vector, dtype=float)
        mod.out(0.0, np.zeros(len(d.state_labels)), p, out)
        x0[index["reference_psir_int"]] = out[d.output_labels.index("psir")]
    return x0


def loop_state(loop, plant_state, values, gain0=None, s0: str = "zero") -> np.ndarray:
    """The whole loop state at t = 0 (:meth:`SampledLoop.loop_state`)."""
    if s0 not in ("zero", "paper"):
        raise ValueError(f"s0 = {s0!r} is invalid: allowed values are ('zero', 'paper')")
    if gain0 is not None and not (
        isinstance(gain0, numbers.Real) and not isinstance(gain0, bool) and math.isfinite(gain0)
        and gain0 > 0
    ):  # fmt: skip
        raise ValueError(f"gain0 = {gain0!r} is invalid: must be a finite number > 0")
    d = loop.definition
    given = np.asarray(plant_state, dtype=float).reshape(-1)
    xc = given.copy() if given.size == d.n_continuous else continuous_state(loop, plant_state)
    y = np.zeros(len(d.state_labels))
    y[: d.n_continuous] = xc
    plant = loop._build.get("plant")
    if plant is not None:
        plant.reset(dict(zip(("x", "y", "psi", "v", "psidot"), map(float, plant_state[:5]))))
        y[d.n_continuous + d.n_held : d.discrete_start] = [float(v) for v in plant.output()]
    mod = _functions(loop, False, values)[0]
    arg = np.concatenate([y, noise_table(values.seed, 0, len(d.noise))[0]])
    first = np.zeros(d.n_discrete)
    status = mod.initial(0.0, arg, np.asarray(values.vector, dtype=float), first)
    if status:
        labels = d.state_labels[d.discrete_start :]
        message, signal = describe_status(int(status), function_view(mod, "initial"), labels)
        if "{value" in message:
            message = message.format(value=first[0])
        raise SimulationError(f"initial state: {message}", time=0.0, signal=signal)
    start = d.discrete_start
    for i, label in enumerate(d.state_labels[start:]):
        role = d.roles.get(label)
        if role == "gain" and gain0 is not None:
            first[i] = float(gain0)
        elif role == "integral" and s0 == "paper":
            first[i] = 0.0
    y[start:] = first
    return y


def _split_x0(loop, plant_state, values, gain0, s0):
    d = loop.definition
    given = np.asarray(plant_state, dtype=float).reshape(-1)
    if given.size == len(d.state_labels):
        if not np.all(np.isfinite(given)):
            raise ValueError(f"x0: non-finite values {given.tolist()}")
        return given.copy()
    if given.size == d.n_continuous and not np.all(np.isfinite(given)):
        raise ValueError(f"x0: non-finite values {given.tolist()}")
    return loop_state(loop, plant_state, values, gain0, s0)


def check_machine_code(loop, method: str, batch: bool = False) -> None:
    """What the machine-code loop runs, checked before any work: the
    integrators' methods, the generated (numba) controller step (the C
    library equals it to rounding, so the batch engine runs a C loop's
    program), and no external plant (it steps itself in Python)."""
    where = "in the batch engine" if batch else "with compiled=True"
    if method not in METHODS:
        raise ValueError(
            f"method = {method!r} is invalid for a sampled loop: allowed values are {METHODS} "
            "(the batch engine's integrators, restarted at every sample)"
        )
    if loop._build.get("plant") is not None:
        raise ValueError(
            f"an external plant is invalid {where}: it steps itself in Python (run the loop's "
            "simulate(compiled=False), one run per process)"
        )
    if loop.implementation != "python" and not batch:
        raise ValueError(
            f"implementation = {loop.implementation!r} is invalid with compiled=True: the "
            "compiled loop runs its own (numba) step; build the loop with implementation='python'"
        )


def _check_run(t_final, max_step, method, rtol, atol) -> None:
    if method not in METHODS:
        raise ValueError(
            f"method = {method!r} is invalid for a sampled loop: allowed values are {METHODS} "
            "(the batch engine's integrators, restarted at every sample)"
        )
    for key, value in (("t_final", t_final), ("max_step", max_step), ("rtol", rtol),
                       ("atol", atol)):  # fmt: skip
        if isinstance(value, bool) or not (
            isinstance(value, numbers.Real) and math.isfinite(value) and value > 0
        ):
            raise ValueError(f"{key} = {value!r} is invalid: must be a finite number > 0")


def _mask(loop) -> np.ndarray:
    d = loop.definition
    mask = np.zeros(len(d.state_labels), dtype=bool)
    mask[: d.n_continuous] = monitored(d.state_labels[: d.n_continuous])
    return mask


def _switching(values, t_final: float, breaks=()) -> np.ndarray:
    times = {*values.switching, *(float(b) for b in breaks)}
    return np.array(sorted(t for t in times if 0.0 < t < t_final), dtype=float)


def failure(loop, mod, status: int, where: int, y, p, t: float, value: float = math.nan):
    """``(message, signal)`` of a failed run."""
    d = loop.definition
    labels = state_labels(loop)
    if where == integrators.IN_UPDATE:
        message, signal = describe_status(status, function_view(mod, "update"), d.update_labels)
        if "{value" in message:
            message = message.format(value=value)
        return message, signal
    if where == integrators.IN_OUTPUTS:
        return describe_status(status, function_view(mod, "out"), d.output_labels)
    if status in STATUS_TEXT:
        blamed = blamed_state(status, t, y, p, mod, labels, _mask(loop), 1e-10, 1e-8)
        return STATUS_TEXT[status], blamed
    message, signal = describe_status(status, function_view(mod, "rhs"), labels)
    return ("non-finite right-hand side" if status < 0 else message), signal


def simulate(loop, t_final, plant_state, *, method, max_step, rtol, atol, gain0, s0, compiled,
             max_rhs_calls, breaks, ignore_errors):  # fmt: skip
    """:meth:`SampledLoop.simulate` (its docstring)."""
    from wmr_control.loop.scenarios import get_scenario

    sc = get_scenario(loop.scenario) if loop.scenario else None
    if t_final is None or plant_state is None:
        if sc is None:
            raise ValueError("t_final, plant_state: give them (the path is not a scenario)")
        t_final = sc.t_final if t_final is None else t_final
        plant_state = sc.plant_state if plant_state is None else plant_state
    if compiled:
        check_machine_code(loop, method)
    _check_run(t_final, max_step, method, rtol, atol)
    ts = loop.sample_time
    n = t_final / ts
    if abs(n - round(n)) > 1e-6 * max(1.0, n):
        raise ValueError(
            f"t_final = {t_final!r} is invalid: must be a whole number of samples of "
            f"sample_time = {ts!r} s"
        )
    n = int(round(n))
    check_samples(ts, float(t_final), MAX_RECORDED_SAMPLES)
    budget = check_budget(max_rhs_calls, float(t_final), method, float(max_step))
    values = loop.run_values()
    y = _split_x0(loop, plant_state, values, gain0, s0)
    mod, fns = _functions(loop, compiled, values)
    d = loop.definition
    p = np.asarray(values.vector, dtype=float)
    noise = noise_table(values.seed, n, len(d.noise))
    rec_y = np.empty((y.size, n + 1))
    rec_upd = np.empty((len(d.update_labels), n + 1))
    rec_out = np.empty((len(d.output_labels), n + 1))
    fail = np.zeros(4, dtype=np.int64)
    t_stop = np.zeros(2)
    start = _time.perf_counter()
    raised = None
    sw, mask = _switching(values, t_final, breaks), _mask(loop)
    if not compiled:  # the driver as Python runs faster on lists than on arrays
        y, p, noise, sw, mask = (a.tolist() for a in (y, p, noise, sw, mask))
    try:
        status = fns.run_sampled(
            y, p, noise, float(ts), n, float(ts) * n, sw, 0 if method == "RK45" else 1,
            float(rtol), float(atol), float(max_step), mask, DIVERGENCE_LIMIT, budget,
            d.n_continuous, rec_y, rec_upd, rec_out, 1, fail, t_stop,
        )  # fmt: skip
    except SimulationError as err:  # raised by a part run in Python (the C step)
        raised, status = err, -1
        fail[1] = int(round(err.time / ts)) if err.time is not None else 0
    wall = _time.perf_counter() - start
    y, p = np.asarray(y, dtype=float), np.asarray(p, dtype=float)
    times = ts * np.arange(n + 1)
    done = n + 1
    error = raised
    if status and raised is None:
        message, signal = failure(loop, mod, int(status), int(fail[2]), y, p, t_stop[0], t_stop[1])
        error = SimulationError(message, time=float(t_stop[0]), signal=signal)
    if error is not None:
        if not ignore_errors:
            raise error
        done = max(1, int(fail[1]))
    res = _response(loop, times[:done], rec_y[:, :done], rec_upd[:, :done], rec_out[:, :done],
                    int(fail[3]), wall, method, max_step, rtol, atol, t_final, plant_state,
                    compiled)  # fmt: skip
    res.success = error is None
    res.message = "ok" if error is None else str(error)
    res.t_stop = float(t_final) if error is None else error.time
    res.signal = None if error is None else error.signal
    return res


def _response(loop, times, rec_y, rec_upd, rec_out, calls, wall, method, max_step, rtol, atol,
              t_final, plant_state, compiled):  # fmt: skip
    from wmr_control.output.response import SimulationResponse

    d = loop.definition
    signals = dict(zip(d.output_labels, rec_out))
    for i, h in enumerate(d.held):
        signals[h] = rec_upd[i]
    for name, row in zip(d.discrete_outputs, rec_upd[d.outputs_start :]):
        signals[f"ctrl_{name}" if name in signals else name] = row
    states = dict(zip(state_labels(loop), rec_y))
    plant = np.asarray(plant_state, dtype=float).reshape(-1)
    if plant.size != 5:
        plant = rec_y[[state_labels(loop).index(f"plant_{n}") for n in ("x", "y", "psi", "v",
                                                                       "psidot")], 0]  # fmt: skip
    settings = {
        "scenario": loop.scenario or "custom",
        "controller": loop.controller,
        "sample_time": loop.sample_time,
        "delay": loop.delay,
        "sensors": loop.sensors.as_dict(),
        "implementation": "compiled" if compiled else loop.implementation,
        "method": method,
        "max_step": max_step if method == "rk4" else None,
        "rtol": rtol if method != "rk4" else None,
        "atol": atol if method != "rk4" else None,
        "t_final": float(t_final),
        "plant_state": [float(v) for v in plant],
        "params": {k: v for k, v in loop.params.items() if not isinstance(v, np.ndarray)},
        **loop.options,
        "discretisation": "euler",
    }
    return SimulationResponse(times, signals, states, settings, calls, wall)


def run_many(loop, x0, overrides, t_final, max_step, method) -> dict:
    """:meth:`SampledLoop.run_many` (its docstring)."""
    check_machine_code(loop, method, batch=True)
    _check_run(t_final, max_step, method, 1e-8, 1e-10)
    values = [loop.run_values(o) for o in overrides]
    d = loop.definition
    x0 = np.array(np.atleast_2d(np.asarray(x0, dtype=float)))
    n_runs = len(values)
    if x0.shape != (n_runs, len(d.state_labels)):
        raise ValueError(
            f"x0: need {n_runs} row(s) of {len(d.state_labels)} states {state_labels(loop)} "
            f"(loop.loop_state), got shape {x0.shape}"
        )
    if not np.all(np.isfinite(x0)):
        raise ValueError("x0: initial states must be finite")
    mod = module(loop, compiled=True)
    n_samples = np.array([check_samples(v.sample_time, t_final, MAX_BATCH_SAMPLES) for v in values])
    budget = check_budget(None, float(t_final), method, float(max_step))
    width = max(1, max(len(v.switching) for v in values))
    sw, nsw = np.zeros((n_runs, width)), np.zeros(n_runs, dtype=np.int64)
    for r, v in enumerate(values):
        inside = [t for t in v.switching if 0.0 < t < t_final]
        sw[r, : len(inside)], nsw[r] = inside, len(inside)
    m = int(n_samples.max())
    noise = np.zeros((n_runs, m + 1, len(d.noise)))
    tables: dict = {}
    for r, v in enumerate(values):
        if v.seed not in tables:
            tables[v.seed] = noise_table(v.seed, m, len(d.noise))
        noise[r] = tables[v.seed]
    y = np.ascontiguousarray(x0)
    p = np.array([v.vector for v in values], dtype=float).reshape(n_runs, -1)
    status = np.zeros(n_runs, dtype=np.int64)
    fail = np.zeros((n_runs, 4), dtype=np.int64)
    t_stop = np.zeros((n_runs, 2))
    mod.run_sampled_many(
        y, p, noise, np.array([v.sample_time for v in values]), n_samples, float(t_final), sw,
        nsw, 0 if method == "RK45" else 1, 1e-8, 1e-10, float(max_step), _mask(loop),
        DIVERGENCE_LIMIT, budget, d.n_continuous, len(d.update_labels), status, fail, t_stop,
    )  # fmt: skip
    messages, stops = [], np.full(n_runs, float(t_final))
    for r in range(n_runs):
        if status[r] == 0:
            messages.append("ok")
            continue
        stops[r] = min(float(t_stop[r, 0]), float(t_final))
        message, signal = failure(loop, mod, int(status[r]), int(fail[r, 2]), y[r], p[r],
                                  stops[r], t_stop[r, 1])  # fmt: skip
        where = f"t = {stops[r]:.6g} s" + (f", signal {signal!r}" if signal else "")
        messages.append(f"{message} ({where})")
    return {"final": y, "status": status, "t_stop": stops, "messages": messages}
