"""The reference generator (eq (71)) and the posture error (eqs (47)–(48)).

Both are generated from :mod:`symbolic.reference` and
:mod:`symbolic.kinematic_smc`; this module only arranges them as blocks.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Sequence
from functools import cache

import control as ct
import numpy as np
import sympy as sm

from symbolic.codegen import generate
from symbolic.kinematic_smc import posture_error
from symbolic.reference import (
    DERIVATIVE_SYMBOLS,
    REFERENCE_SIGNALS,
    _path_expr,
    reference_expressions,
    reference_formulas,
    sim1_path,
    sim2_path,
    t,
)
from wmr_control.core.errors import SimulationError
from wmr_control.core.parameters import ParamSet
from wmr_control.engine.blocksystem import declared_block
from wmr_control.engine.declaration import (
    BlockSpec,
    Declaration,
    Guard,
    cached_factory,
    signal_symbols,
)

__all__ = [
    "PATHS",
    "continuous_heading",
    "is_symbolic_path",
    "posture_error_spec",
    "reference_spec",
    "REFERENCE_SIGNALS",
    "posture_error_block",
    "ref_initial_heading",
    "reference_generator",
]

#: The paper's built-in paths.
PATHS = {"sim1": sim1_path, "sim2": sim2_path}


@cache
def _symbolic_reference(xr: sm.Expr, yr: sm.Expr):
    exprs = reference_expressions(xr, yr)
    return generate("reference", [exprs[k] for k in REFERENCE_SIGNALS], [t])


@cache
def _formula_function():
    return generate("reference_formulas", reference_formulas(), DERIVATIVE_SYMBOLS)


def _path_function(path) -> tuple[Callable, Callable, str]:
    """Scalar and vectorized functions ``t -> the 8 reference signals``."""
    if isinstance(path, str):
        if path not in PATHS:
            raise ValueError(f"path = {path!r} is invalid: built-in paths are {tuple(PATHS)}")
        fn = _symbolic_reference(*PATHS[path]())
        return fn.scalar, fn.vectorized, path
    if (
        isinstance(path, Sequence)
        and len(path) == 2
        and all(isinstance(p, (sm.Expr, str, numbers.Real)) for p in path)
    ):
        xr, yr = _path_expr(path[0], "xr"), _path_expr(path[1], "yr")
        fn = _symbolic_reference(xr, yr)
        return fn.scalar, fn.vectorized, f"({xr}, {yr})"
    if (
        isinstance(path, Sequence)
        and len(path) == 2
        and all(isinstance(p, Sequence) and len(p) == 4 and all(map(callable, p)) for p in path)
    ):
        formulas = _formula_function()
        xs, ys = path

        def scalar(time: float) -> list:
            values = []
            for k in range(4):
                values += [float(xs[k](time)), float(ys[k](time))]
            return formulas.scalar(*values)

        def vectorized(times):
            return np.array([scalar(tt) for tt in np.atleast_1d(times)]).T

        return scalar, vectorized, "callables"
    raise TypeError(
        "path must be 'sim1', 'sim2', a pair of SymPy expressions of t "
        "(symbolic.reference.t), or a pair of 4-sequences of callables "
        "(x, x', x'', x''') and (y, y', y'', y''')"
    )


def _check_finite_path(label, grid, signals) -> None:
    """Refuse a path whose signals are NaN or overflow on the checked horizon,
    naming the first such time and signal (not as a vanishing speed)."""
    finite = np.isfinite(signals)
    speed = signals[3]
    # Where the speed itself is (finitely) too small, the derived signals
    # divide by zero: that is the vanishing-speed case, reported separately.
    finite[:, np.isfinite(speed) & (speed < 1e-6)] = True
    if finite.all():
        return
    column = int(np.argmax(~finite.all(axis=0)))
    row = int(np.argmax(~finite[:, column]))
    value = signals[row, column]
    with np.errstate(all="ignore"):
        column_values = np.abs(signals[:, column])
        overflow = np.isinf(column_values).any() or np.nanmax(column_values, initial=0) > 1e100
    kind = "infinite or NaN (overflow)" if overflow or np.isinf(value) else "NaN (undefined)"
    raise ValueError(
        f"path {label}: reference signal {REFERENCE_SIGNALS[row]} is {kind} at "
        f"t = {grid[column]:.4g} s; the path must be finite with finite derivatives on "
        f"[0, horizon = {grid[-1]:g} s]"
    )


def _speed(scalar, time: float) -> float:
    try:
        return float(scalar(float(time))[3])
    except ZeroDivisionError:  # psidot_r divides by the speed squared
        return 0.0


def _slowest_point(scalar, grid, speeds, min_speed):
    """The first time the speed falls below ``min_speed``, or ``(None, None)``.

    The grid's samples are checked, then every local minimum of the sampled
    speed is refined (bounded Brent search), so a zero between two samples
    is not missed.
    """
    from scipy.optimize import minimize_scalar

    bad = ~(np.isfinite(speeds) & (speeds >= min_speed))
    if bad.any():
        i = int(np.argmax(bad))
        return float(grid[i]), float(speeds[i])
    interior = np.flatnonzero((speeds[1:-1] <= speeds[:-2]) & (speeds[1:-1] <= speeds[2:])) + 1
    brackets = [(grid[i - 1], grid[i + 1]) for i in interior]
    if speeds[0] <= speeds[1]:  # a minimum in the first interval (or at t = 0)
        brackets.insert(0, (grid[0], grid[1]))
    if speeds[-1] <= speeds[-2]:  # ... or in the last one
        brackets.append((grid[-2], grid[-1]))
    for lo, hi in brackets:
        res = minimize_scalar(
            lambda tt: _speed(scalar, tt),
            bounds=(lo, hi),
            method="bounded",
            options={"xatol": 1e-12},
        )
        if res.fun < min_speed:
            return float(res.x), float(res.fun)
    return None, None


def reference_generator(
    path="sim1",
    *,
    horizon: float = 60.0,
    min_speed: float = 1e-6,
    name: str = "reference",
) -> ct.NonlinearIOSystem:
    """The reference robot of a path, eq (71).

    Parameters
    ----------
    path : str or pair
        ``"sim1"`` (eq (69)), ``"sim2"`` (eq (72)), a pair ``(xr, yr)`` of SymPy
        expressions of :data:`symbolic.reference.t`, or a pair of 4-sequences
        of callables ``(x, x', x'', x''')`` and ``(y, y', y'', y''')``.
    horizon : float, optional
        The path is checked on ``[0, horizon]`` (s): a speed below
        ``min_speed`` there (heading undefined) is refused.
    min_speed : float, optional
        Smallest admissible reference speed (m/s); also checked while simulating.
    name : str, optional

    Returns
    -------
    NonlinearIOSystem
        No inputs; one state ``psir_int`` (the integral of ``psidot_r``, which
        picks the branch of ``atan2`` so that ``psir`` is continuous); outputs
        ``xr, yr`` (m), ``psir`` (rad), ``vr`` (m/s), ``vr_dot`` (m/s^2),
        ``psidot_r`` (rad/s), ``vr_ddot`` (m/s^3), ``psidot_r_dot`` (rad/s^2).

    Examples
    --------
    >>> ref = reference_generator("sim1")
    >>> y = ref.output(0.0, [ref_initial_heading(ref)], [])
    >>> [round(float(v), 4) for v in y[:4]]
    [0.0, 0.0, 1.1071, 1.3416]
    """
    if not (np.isfinite(horizon) and horizon > 0):
        raise ValueError(f"horizon = {horizon!r} is invalid: must be > 0 (s)")
    if not (np.isfinite(min_speed) and min_speed > 0):
        raise ValueError(f"min_speed = {min_speed!r} is invalid: must be > 0 (m/s)")
    scalar, vectorized, label = _path_function(path)
    grid = np.linspace(0.0, horizon, int(min(200_000, max(2_001, horizon * 1000))))
    with np.errstate(all="ignore"):
        signals = np.asarray(vectorized(grid), dtype=float)
    _check_finite_path(label, grid, signals)
    speeds = signals[3]
    t_bad, v_bad = _slowest_point(scalar, grid, speeds, min_speed)
    if t_bad is not None:
        raise ValueError(
            f"path {label}: the reference speed vanishes (vr = {v_bad:.3g} m/s "
            f"< min_speed = {min_speed:g}) at t = {t_bad:.4f} s, where the heading is undefined"
        )

    def evaluate(time: float) -> list:
        try:
            values = scalar(float(time))
        except ZeroDivisionError:
            values = [0.0] * 8
        except (OverflowError, ValueError) as exc:
            raise SimulationError(
                f"path {label}: the reference cannot be evaluated ({exc}): the path "
                "overflows or leaves its domain",
                time=float(time),
                signal="xr",
            ) from None
        bad = [k for k, v in zip(REFERENCE_SIGNALS, values) if not math.isfinite(v)]
        if bad:
            raise SimulationError(
                f"path {label}: reference signal {bad[0]} = "
                f"{values[REFERENCE_SIGNALS.index(bad[0])]} is not finite (NaN or overflow)",
                time=float(time),
                signal=bad[0],
            )
        if not values[3] >= min_speed:
            raise SimulationError(
                f"reference speed vr = {values[3]:.3g} m/s below min_speed; heading undefined",
                time=float(time),
                signal="vr",
            )
        return values

    symbolic = _symbolic_pair(path)
    if symbolic is not None:
        sys = declared_block(reference_spec(*symbolic, min_speed=min_speed), name=name)
    else:
        sys = _callable_reference(evaluate, name)
    sys.initial_heading = float(scalar(0.0)[2])
    return sys


def continuous_heading(wrapped, psir_int):
    """The reference heading ``psir`` on the branch nearest ``psir_int``:
    ``wrapped + 2 pi floor((psir_int - wrapped) / (2 pi) + 1/2)`` (a tie goes
    up). SymPy in, SymPy out; numbers in, a float out (the same formula)."""
    if isinstance(wrapped, sm.Basic) or isinstance(psir_int, sm.Basic):
        two_pi = 2 * sm.pi
        return wrapped + two_pi * sm.floor((psir_int - wrapped) / two_pi + sm.S.Half)
    turn = 2.0 * math.pi
    return wrapped + turn * math.floor((psir_int - wrapped) / turn + 0.5)


def is_symbolic_path(path) -> bool:
    """Whether a path is given symbolically (a built-in name or a pair of
    expressions of t), so its reference block is declared and can be fused."""
    try:
        return _symbolic_pair(path) is not None
    except (TypeError, ValueError):
        return False


def _symbolic_pair(path):
    if isinstance(path, str):
        return PATHS[path]() if path in PATHS else None
    if (
        isinstance(path, Sequence)
        and len(path) == 2
        and all(isinstance(p, (sm.Expr, str, numbers.Real)) for p in path)
    ):
        return _path_expr(path[0], "xr"), _path_expr(path[1], "yr")
    return None


def _declare_reference(xr, yr, min_speed) -> Declaration:
    exprs = reference_expressions(xr, yr)
    s = signal_symbols(["psir_int"])
    wrapped = sm.Symbol("psir_wrapped", real=True)
    vr = sm.Symbol("vr_value", real=True)
    outputs = {k: exprs[k] for k in REFERENCE_SIGNALS}
    outputs["psir"] = continuous_heading(wrapped, s["psir_int"])
    outputs["vr"] = vr
    return Declaration(
        "reference",
        states=("psir_int",),
        outputs=REFERENCE_SIGNALS,
        output_exprs=[outputs[k] for k in REFERENCE_SIGNALS],
        rate_exprs=[exprs["psidot_r"]],
        symbols=s,
        params=ParamSet("reference", []),
        internals=((wrapped, exprs["psir"]), (vr, exprs["vr"])),
        guards=(
            Guard(
                vr - min_speed,
                "reference speed vr = {value:.3g} m/s below min_speed = "
                f"{min_speed:g} m/s; heading undefined",
                "vr",
                vr,
            ),
        ),
        equations="(71)",
    )


@cached_factory
def reference_spec(xr: sm.Expr, yr: sm.Expr, min_speed: float = 1e-6) -> BlockSpec:
    """The declared reference of a symbolic path ``(xr(t), yr(t))`` (eq (71))."""
    xr, yr = _path_expr(xr, "xr"), _path_expr(yr, "yr")
    key = ("reference", sm.srepr(xr), sm.srepr(yr), float(min_speed))
    return BlockSpec(
        "reference",
        ParamSet("reference", []),
        lambda: _declare_reference(xr, yr, min_speed),
        key=key,
    )


def _callable_reference(evaluate, name: str) -> ct.NonlinearIOSystem:
    """The reference of a path given as callables (a plain block: no
    declaration, so loops with it are not fused)."""

    def output(time, x, u, params):
        values = evaluate(time)
        values[2] = continuous_heading(values[2], float(x[0]))
        return values

    def rates(time, x, u, params):
        return [evaluate(time)[5]]

    return ct.nlsys(
        rates,
        output,
        inputs=0,
        outputs=list(REFERENCE_SIGNALS),
        states=["psir_int"],
        name=name,
    )


def ref_initial_heading(reference: ct.NonlinearIOSystem) -> float:
    """The heading ``psir(0)`` (rad): the initial state of the reference block."""
    return reference.initial_heading


POSTURE_INPUTS = ("xr", "yr", "psir", "x", "y", "psi")


def _declare_posture() -> Declaration:
    q, args = posture_error()
    s = signal_symbols(POSTURE_INPUTS)
    bind = dict(zip(args, (s[n] for n in POSTURE_INPUTS)))
    return Declaration(
        "posture_error",
        inputs=POSTURE_INPUTS,
        outputs=("q1", "q2", "q3"),
        output_exprs=[e.xreplace(bind) for e in q],
        symbols=s,
        params=ParamSet("posture", []),
        equations="(47)-(48)",
    )


@cached_factory
def posture_error_spec() -> BlockSpec:
    """The declared posture error (47)-(48)."""
    return BlockSpec("posture_error", ParamSet("posture", []), _declare_posture, key=("posture",))


def posture_error_block(name: str = "posture_error") -> ct.NonlinearIOSystem:
    """The posture error of O in the robot frame, eqs (47)–(48).

    Inputs ``xr, yr, psir, x, y, psi``; outputs ``q1`` (m, along the robot's
    axis), ``q2`` (m, to its left), ``q3`` (rad, ``psir - psi`` wrapped to
    (-pi, pi]). Static (no state).

    Examples
    --------
    >>> blk = posture_error_block()
    >>> [round(float(v), 3) for v in blk.output(0, [], [1.0, 0.0, 0.0, 0.0, 0.0, np.pi / 2])]
    [0.0, -1.0, -1.571]
    """
    return declared_block(posture_error_spec(), name=name)
