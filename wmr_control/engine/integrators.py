"""Every loop's integrators: Dormand–Prince 5(4), fixed-step RK4, and the sampled driver.

This module's source is appended to a generated module (numba flavour) that
defines ``rhs(t, x, p, out) -> int`` and ``out(t, x, p, out) -> int``
(:mod:`symbolic.program`), and for a sampled loop ``update`` and
``initial`` (:mod:`wmr_control.engine.hybrid`); the integrators call that
module's ``rhs``. :func:`advance` integrates between two times, restarting
at switching times; :func:`run_sampled` is the one sample-and-hold driver
(an update at every sample, :func:`advance` between them). The same source
runs as Python (:func:`wmr_control.engine.compiled.bound` binds Python
functions to a copy and gives it lists): the Python and numba back ends of
one set of integrators.
:func:`jit` then turns them into numba machine code in place
(``error_model="numpy"``: a division by zero gives inf or NaN, which the
checks below turn into a status; nothing raises inside the parallel loop).
Imported on its own, the module has a placeholder ``rhs`` and runs as plain
Python: tests bind a Python ``rhs`` (``module.rhs = f``) and check the
integrators line by line.

Coefficients and step-size control follow ``scipy.integrate.RK45`` (initial
step, error norm, safety factor, limits). Every way a run can fail returns a
status and the time; a run is never "ok" before its final time:

- ``STEP_TOO_SMALL``: the step fell below ten times the floating-point
  spacing at ``t``, or is not a positive finite number (a finite but
  enormous right-hand side at t = 0 makes the first step underflow);
- ``BUDGET_EXHAUSTED``, ``DIVERGING``, ``NONFINITE_STATE``;
- the generated function's own status (a guard, a non-finite rate).
"""

import math

import numpy as np

#: Status codes of the integrators (the generated functions' own codes are
#: guard numbers >= 1 and -1 - i for a non-finite result i).
STEP_TOO_SMALL = -100_000
BUDGET_EXHAUSTED = -100_001
DIVERGING = -100_002
NONFINITE_STATE = -100_003
#: Set before a run starts; left only if the run never finished.
NOT_FINISHED = -100_004
#: An exception inside the compiled loop (the run was repeated on its own).
INTERNAL_ERROR = -100_005

if "rhs" not in globals():  # the generated module defines the real ones

    def rhs(t, x, p, out):  # pragma: no cover - replaced before any call
        raise NotImplementedError("integrators: bind a right-hand side first (module.rhs = f)")

    def out(t, x, p, out):  # pragma: no cover - replaced before any call
        raise NotImplementedError("integrators: bind an output function first (module.out = f)")


if "update" not in globals():  # a sampled loop's module defines them (engine.hybrid)

    def update(t, x, p, out):  # pragma: no cover - replaced before any call
        raise NotImplementedError("integrators: a loop without discrete parts has no update")

    def initial(t, x, p, out):  # pragma: no cover - replaced before any call
        raise NotImplementedError("integrators: a loop without discrete parts has no initial")


def _parallel_range(n):
    """``range`` in Python; :func:`jit` replaces it by ``numba.prange``."""
    return range(n)


def _buffer(n):
    """A scratch vector (a sampled loop run as Python binds a list here:
    element access on lists is several times faster than on arrays)."""
    return np.empty(n)


def _work(rows, n):
    """Scratch rows for the integrators (lists when run as Python, as :func:`_buffer`)."""
    return np.empty((rows, n))


_C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0])
_A = np.array(
    [
        [0.0, 0.0, 0.0, 0.0, 0.0],
        [1 / 5, 0.0, 0.0, 0.0, 0.0],
        [3 / 40, 9 / 40, 0.0, 0.0, 0.0],
        [44 / 45, -56 / 15, 32 / 9, 0.0, 0.0],
        [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0.0],
        [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656],
    ]
)
_B = np.array([35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84])
_E = np.array([-71 / 57600, 0.0, 71 / 16695, -71 / 1920, 17253 / 339200, -22 / 525, 1 / 40])


def _rms(v, scale):
    s = 0.0
    for i in range(len(v)):
        z = v[i] / scale[i]
        s += z * z
    return math.sqrt(s / len(v))


def _bad_state(x, mask, limit):
    for i in range(len(x)):
        if not math.isfinite(x[i]):
            return NONFINITE_STATE
        if mask[i] and abs(x[i]) > limit:
            return DIVERGING
    return 0


def _initial_step(t0, interval, y, f, p, rtol, atol, calls, work, t_lim):
    """``(status, h)``: scipy's ``select_initial_step`` (order 4), or
    ``STEP_TOO_SMALL`` when the step is not a positive finite number."""
    n = len(y)
    k0 = work[1]
    ytmp = work[8]
    scale = work[9]
    for i in range(n):
        scale[i] = atol + abs(y[i]) * rtol
    d0 = _rms(y, scale)
    d1 = _rms(f, scale)
    if d0 < 1e-5 or d1 < 1e-5:
        h0 = 1e-6
    else:
        h0 = 0.01 * d0 / d1
    h0 = min(h0, interval)
    if not (h0 > 0.0 and math.isfinite(h0)):
        return STEP_TOO_SMALL, 0.0
    for i in range(n):
        ytmp[i] = y[i] + h0 * f[i]
    status = rhs(min(t0 + h0, t_lim), ytmp, p, k0)
    calls[0] += 1
    if status != 0:
        return status, h0
    s = 0.0
    for i in range(n):
        z = (k0[i] - f[i]) / scale[i]
        s += z * z
    d2 = math.sqrt(s / n) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / 5.0)
    h = min(100 * h0, h1, interval)
    if not (h > 0.0 and math.isfinite(h)):
        return STEP_TOO_SMALL, 0.0
    return 0, h


def _rk45_segment(t0, t1, y, p, rtol, atol, mask, limit, calls, max_calls, work, t_lim):
    """Dormand–Prince from ``t0`` to ``t1`` in place on ``y``: ``(status, t)``;
    the right-hand side is evaluated at times up to ``t_lim`` (the left limit
    at a switching time that ends the segment)."""
    n = len(y)
    f = work[0]
    K = work[1:8]
    ytmp = work[8]
    status = rhs(t0, y, p, f)
    calls[0] += 1
    if status != 0:
        return status, t0
    status, h_abs = _initial_step(t0, t1 - t0, y, f, p, rtol, atol, calls, work, t_lim)
    if status != 0:
        return status, t0
    t = t0
    y_new = work[10]
    f_new = work[11]
    while t < t1:
        min_step = 10 * abs(np.nextafter(t, np.inf) - t)
        if h_abs < min_step:
            h_abs = min_step
        rejected = False
        while True:
            if not (h_abs >= min_step and math.isfinite(h_abs)):
                return STEP_TOO_SMALL, t
            t_new = t + h_abs
            if t_new - t1 > 0:
                t_new = t1
            h = t_new - t
            if not h > 0.0:
                return STEP_TOO_SMALL, t
            h_abs = h
            for i in range(n):
                K[0][i] = f[i]
            for s_ in range(1, 6):
                for i in range(n):
                    acc = 0.0
                    for j in range(s_):
                        acc += K[j][i] * _A[s_, j]
                    ytmp[i] = y[i] + acc * h
                status = rhs(min(t + _C[s_] * h, t_lim), ytmp, p, K[s_])
                calls[0] += 1
                if status != 0:
                    return status, t + _C[s_] * h
            for i in range(n):
                acc = 0.0
                for j in range(6):
                    acc += K[j][i] * _B[j]
                y_new[i] = y[i] + h * acc
            status = rhs(min(t + h, t_lim), y_new, p, f_new)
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
                return BUDGET_EXHAUSTED, t
            if error_norm < 1:
                if error_norm == 0:
                    factor = 10.0
                else:
                    factor = min(10.0, 0.9 * error_norm ** (-1.0 / 5.0))
                if rejected:
                    factor = min(1.0, factor)
                h_abs *= factor
                break
            if math.isfinite(error_norm):
                h_abs *= max(0.2, 0.9 * error_norm ** (-1.0 / 5.0))
            else:
                h_abs *= 0.2
            rejected = True
        t = t_new
        for i in range(n):
            y[i] = y_new[i]
            f[i] = f_new[i]
        bad = _bad_state(y, mask, limit)
        if bad != 0:
            return bad, t
    return 0, t1


def _rk4_segment(t0, t1, y, p, step, mask, limit, calls, max_calls, work, t_lim):
    """Fixed-step RK4 from ``t0`` to ``t1`` in place on ``y``: ``(status, t)``;
    the right-hand side is evaluated at times up to ``t_lim``."""
    n = len(y)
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
        if not h > 0.0:
            return STEP_TOO_SMALL, t
        st = rhs(t, y, p, k1)
        if st != 0:
            return st, t
        for i in range(n):
            ytmp[i] = y[i] + h / 2 * k1[i]
        st = rhs(min(t + h / 2, t_lim), ytmp, p, k2)
        if st != 0:
            return st, t + h / 2
        for i in range(n):
            ytmp[i] = y[i] + h / 2 * k2[i]
        st = rhs(min(t + h / 2, t_lim), ytmp, p, k3)
        if st != 0:
            return st, t + h / 2
        for i in range(n):
            ytmp[i] = y[i] + h * k3[i]
        st = rhs(min(t + h, t_lim), ytmp, p, k4)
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
            return BUDGET_EXHAUSTED, t
    return 0, t1


def rk4_on_grid(y, p, t_out, step, mask, limit, max_calls, states, calls, t_lim):
    """Fixed-step RK4 from ``t_out[0]`` through every time of ``t_out`` (one
    segment), the states at exactly those times written to the columns of
    ``states``: ``(status, t)``."""
    work = _work(5, len(y))
    for i in range(len(y)):
        states[i, 0] = y[i]
    for k in range(1, len(t_out)):
        st, tf = _rk4_segment(
            t_out[k - 1], t_out[k], y, p, step, mask, limit, calls, max_calls, work, t_lim
        )
        if st != 0:
            return st, tf
        for i in range(len(y)):
            states[i, k] = y[i]
    return 0, t_out[len(t_out) - 1]


def _left_limit(t1, sw):
    """``t1``, or the float just below it when ``t1`` is a switching time
    (the dynamics of a segment are those before its closing switch)."""
    for i in range(len(sw)):
        if sw[i] == t1:
            return np.nextafter(t1, -np.inf)
    return t1


def _segment(t0, t1, y, p, method, rtol, atol, step, mask, limit, calls, max_calls, work, sw):
    if method == 0:
        return _rk45_segment(
            t0, t1, y, p, rtol, atol, mask, limit, calls, max_calls, work, _left_limit(t1, sw)
        )
    return _rk4_segment(
        t0, t1, y, p, step, mask, limit, calls, max_calls, work, _left_limit(t1, sw)
    )


def advance(t0, t1, y, p, sw, method, rtol, atol, step, mask, limit, calls, max_calls, work):
    """Integrate ``y`` in place from ``t0`` to ``t1``, restarting at every
    switching time of ``sw`` inside: ``(status, t)``; ``method`` 0 is RK45,
    1 is RK4."""
    ta = t0
    for i in range(len(sw)):
        s = sw[i]
        if s > ta and s < t1:
            st, tf = _segment(ta, s, y, p, method, rtol, atol, step, mask, limit, calls,
                              max_calls, work, sw)  # fmt: skip
            if st != 0:
                return st, tf
            ta = s
    return _segment(ta, t1, y, p, method, rtol, atol, step, mask, limit, calls, max_calls,
                    work, sw)  # fmt: skip


def _one_run(y, p, breaks, nbreaks, method, rtol, atol, step, mask, limit, max_calls, work):
    """One run through its segments (restarting at each switching time):
    ``(status, t_stop, rhs_calls)``; ``method`` 0 is RK45, 1 is RK4."""
    calls = np.zeros(1, dtype=np.int64)
    if nbreaks < 2:
        return STEP_TOO_SMALL, breaks[0], calls[0]
    st, tf = advance(breaks[0], breaks[nbreaks - 1], y, p, breaks[1 : nbreaks - 1], method,
                     rtol, atol, step, mask, limit, calls, max_calls, work)  # fmt: skip
    return st, tf, calls[0]


#: Where a sampled run failed (``fail[2]``): the continuous part (its
#: integration or ``rhs``), the sample update, the recorded outputs.
IN_CONTINUOUS, IN_UPDATE, IN_OUTPUTS = 0, 1, 2


def run_sampled(y, p, noise, ts, n_samples, t_end, sw, method, rtol, atol, step, mask, limit,
                max_calls, n_cont, rec_y, rec_upd, rec_out, record, fail, t_stop):  # fmt: skip
    """A sampled-data run (:mod:`wmr_control.engine.hybrid`) in place on ``y``.

    At every sample ``t_k = k ts``, ``k = 0 .. n_samples``: ``update`` from
    the loop state and row ``k`` of ``noise`` writes the held values and the
    discrete states (``y[n_cont:]``); then the continuous part is advanced
    to the next sample (after the last one, to ``t_end >= n_samples ts``,
    the last values held). ``record`` 1: column ``k`` of ``rec_y`` (the state
    before the update), ``rec_upd`` (what ``update`` wrote: held values,
    next discrete states, discrete outputs) and ``rec_out`` (the continuous
    outputs, with the new held values); 0: only column 0, overwritten.
    Returns the status (0, or the failure's code with ``fail = [code,
    sample, where]``, ``t_stop[0]`` the time); ``fail[3]`` the rhs calls.
    """
    n = len(y)
    n_noise = len(noise[0])
    arg = _buffer(n + n_noise)
    upd = _buffer(rec_upd.shape[0])
    obuf = _buffer(rec_out.shape[0])
    work = _work(12, n)
    calls = np.zeros(1, dtype=np.int64)
    for k in range(n_samples + 1):
        t = ts * k
        col = k if record else 0
        for i in range(n):
            arg[i] = y[i]
            rec_y[i, col] = y[i]
        for j in range(n_noise):
            arg[n + j] = noise[k][j]
        st = update(t, arg, p, upd)
        if st != 0:
            fail[0], fail[1], fail[2], fail[3] = st, k, IN_UPDATE, calls[0]
            t_stop[0] = t
            return st
        for i in range(n - n_cont):
            y[n_cont + i] = upd[i]
        for i in range(len(upd)):
            rec_upd[i, col] = upd[i]
        if record:
            st = out(t, y, p, obuf)
            if st != 0:
                fail[0], fail[1], fail[2], fail[3] = st, k, IN_OUTPUTS, calls[0]
                t_stop[0] = t
                return st
            for i in range(len(obuf)):
                rec_out[i, col] = obuf[i]
        t_next = ts * (k + 1)
        if k == n_samples:
            if t_end - t <= 1e-12 * ts:
                break
            t_next = t_end
        st, tf = advance(t, t_next, y, p, sw, method, rtol, atol, step, mask, limit, calls,
                         max_calls, work)  # fmt: skip
        if st != 0:
            fail[0], fail[1], fail[2], fail[3] = st, k, IN_CONTINUOUS, calls[0]
            t_stop[0] = tf
            return st
    fail[3] = calls[0]
    t_stop[0] = t_end
    return 0


def run_sampled_many(y, p, noise, ts, n_samples, t_end, sw, nsw, method, rtol, atol, step, mask,
                     limit, max_calls, n_cont, n_upd, status, fail, t_stop):  # fmt: skip
    """Every run of a sampled batch, spread over the cores (in place on ``y``;
    one row per run, each with its own parameters, noise, sample time and
    switching times)."""
    for r in _parallel_range(y.shape[0]):
        status[r] = NOT_FINISHED
        rec_y = np.empty((y.shape[1], 1))
        rec_upd = np.empty((n_upd, 1))
        rec_out = np.empty((0, 1))
        status[r] = run_sampled(
            y[r], p[r], noise[r], ts[r], n_samples[r], t_end, sw[r, : nsw[r]], method, rtol,
            atol, step, mask, limit, max_calls, n_cont, rec_y, rec_upd, rec_out, 0, fail[r],
            t_stop[r : r + 1],
        )  # fmt: skip


def run_one(r, x0, params, breaks, nbreaks, method, rtol, atol, step, mask, limit, max_calls,
            status, t_stop, calls):  # fmt: skip
    """Run ``r`` of a batch (in place on ``x0[r]``); its status is
    ``NOT_FINISHED`` until it has one."""
    status[r] = NOT_FINISHED
    work = np.empty((12, x0.shape[1]))
    st, tf, c = _one_run(
        x0[r], params[r], breaks[r], nbreaks[r], method, rtol, atol, step, mask, limit,
        max_calls, work,
    )  # fmt: skip
    t_stop[r] = tf
    calls[r] = c
    status[r] = st


def run_many(x0, params, breaks, nbreaks, method, rtol, atol, step, mask, limit, max_calls,
             status, t_stop, calls):  # fmt: skip
    """Every run of a batch, spread over the cores (in place on ``x0``)."""
    for r in _parallel_range(x0.shape[0]):
        run_one(r, x0, params, breaks, nbreaks, method, rtol, atol, step, mask, limit,
                max_calls, status, t_stop, calls)  # fmt: skip


#: The functions :func:`jit` compiles, callees first.
JITTED = (
    "rhs",
    "out",
    "update",
    "initial",
    "_buffer",
    "_work",
    "_rms",
    "_bad_state",
    "_initial_step",
    "_rk45_segment",
    "_rk4_segment",
    "rk4_on_grid",
    "_left_limit",
    "_segment",
    "advance",
    "_one_run",
    "run_one",
    "run_sampled",
)
#: Compiled with ``parallel=True`` (one run per core).
PARALLEL = ("run_many", "run_sampled_many")


def jit(cache: bool = True, *, again: bool = False) -> None:
    """Compile ``rhs``, ``out`` and the integrators with numba, in this
    module's namespace (once; ``cache``: keep the machine code on disk;
    ``again``: compile anew, e.g. in memory after a broken cache file)."""
    g = globals()
    if g.get("JIT_DONE") and not again:
        return
    import numba

    for name in (*JITTED, *PARALLEL):
        g[name] = getattr(g[name], "py_func", g[name])
    for name in JITTED:
        g[name] = numba.njit(cache=cache, error_model="numpy")(g[name])
    g["_parallel_range"] = numba.prange
    for name in PARALLEL:
        g[name] = numba.njit(cache=cache, parallel=True, error_model="numpy")(g[name])
    g["JIT_DONE"] = True
