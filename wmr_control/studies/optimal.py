"""The physical limit: the smallest Table 3 integral any controller can reach.

With the actuators' limit ``|tau_R|, |tau_L| <= tau_max`` (15 N m in the
paper), :func:`physical_limit` computes the minimum of one Table 3 integral
(``int_q1_sq``, ``int_q2_sq``, ``int_q3_sq``, ``int_tauR_sq`` or
``int_tauL_sq``) over ``[0, T]`` from a scenario's initial pose, optionally
subject to upper limits on others (e.g. ``int_q1_sq`` subject to
``int_tauR_sq + int_tauL_sq <= X``). It is an optimal-control problem over
the torques, solved by direct multiple shooting with CasADi and IPOPT:

- the torques are piecewise constant on a grid of ``n`` intervals, graded
  ``t_k = T (k / n)**grading`` (fine where the initial transient is; every
  refinement ``n -> 2 n`` contains the previous grid, so the discrete minimum
  can only fall);
- on each interval the robot's equations and the integrands are integrated
  by RK4 with ``substeps`` steps, and continuity is imposed at the nodes;
- the dynamics, the reference (eq (71)) and the posture error (eqs
  (47)–(48), ``q3`` wrapped by ``atan2``) are the SymPy expressions of
  :mod:`symbolic.wmr_model`, :mod:`symbolic.reference` and
  :mod:`symbolic.kinematic_smc`, lambdified into CasADi — nothing is retyped.

Why the minimum over a short horizon bounds the 20 s integral from below
------------------------------------------------------------------------
Every integrand of Table 3 is a square, so for any controller
``int_0^20 q^2 dt >= int_0^T q^2 dt`` for every ``T <= 20``. On ``[0, T]``
with ``T`` no later than the plant's first event — the mass-property
uncertainty at 5 s (the friction starts at 8 s) — the robot *is* the nominal
model used here. The trajectory of any controller that respects the
actuator limit, restricted to ``[0, T]``, is therefore a feasible point of
the optimal-control problem, and its integral over ``[0, T]`` is at least
the problem's minimum. Hence ``minimum(T) <= int_0^T q^2 <= int_0^20 q^2``
for every such controller: the minimum is a lower bound of the 20 s entry,
and the bound grows with ``T``. This requires ``T <= 5 s`` in the paper's
scenarios (the first event, :func:`first_event`); a longer horizon would
need the uncertain plant (the optimiser would have to act on the true +25 %
robot with friction), and is refused here.

What the number is, and is not
------------------------------
The computed value is the minimum of a discretised, non-convex problem, found
by a local solver. Two approximations sit on opposite sides of the true
infimum: piecewise-constant torques on a finite grid can only *raise* the
minimum (refinement lowers it, and :func:`physical_limit` refines until the
value changes by less than ``rtol``); a local optimum may be above the global
one (several initial guesses — zero torque, the OASMC's closed-loop run, the
reference robot's states, short full-torque "bang" starts, random torques —
are tried on the first grid and the smallest is refined). The optimal torques are re-simulated on
the project's own plant (:func:`wmr_control.blocks.plant.wmr_plant`), reference
block and posture-error block with ``scipy.integrate.solve_ivp`` at
``rtol = 1e-10``, and must reproduce the optimum within ``rtol``.

Examples
--------
>>> res = physical_limit("sim1", "int_q3_sq", horizon=0.5, n=20, refine=False,
...                      guesses=("zero",))
>>> res.solver_converged, res.bound < PAPER_TABLE3["sim1"]["oasmc"]["int_q3_sq"]
(True, True)
"""

from __future__ import annotations

import contextlib
import functools
import math
import time as _time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import sympy as sm

from symbolic.reference import reference_expressions, sim1_path, sim2_path, t
from symbolic.wmr_model import WMRVariant, wmr_model
from wmr_control.blocks.metrics import METRIC_NAMES
from wmr_control.core.extras import require
from wmr_control.core.signals import metric_label
from wmr_control.loop.scenarios import PAPER_TABLE3, SCENARIOS, Scenario

ca = require("casadi", "optimal", "physical limits (wmr-control bound)")

__all__ = [
    "OBJECTIVES",
    "GUESSES",
    "BANG_PATTERNS",
    "OCPProblem",
    "Solve",
    "Resimulation",
    "BoundResult",
    "physical_limit",
    "solve_ocp",
    "resimulate",
    "controller_run",
    "limit_figure",
    "grid_times",
    "first_event",
    "PAPER_TABLE3",
]

#: The integrals that can be minimised or constrained (Table 3, over [0, T]).
OBJECTIVES = METRIC_NAMES

#: Guesses :func:`physical_limit` knows.
GUESSES = ("zero", "oasmc", "reference", "bang", "random")

#: Signs of the torques (tau_R, tau_L) at the limit of the "bang" guesses:
#: driving ahead, back, turning either way, one wheel alone.
BANG_PATTERNS = ((1, 1), (-1, -1), (1, -1), (-1, 1), (1, 0), (0, 1), (-1, 0), (0, -1))

_PATHS = {"sim1": sim1_path, "sim2": sim2_path}

# --------------------------------------------------------------------------
# The problem
# --------------------------------------------------------------------------


def first_event(params: Mapping | None = None) -> float:
    """The plant's first switching time (s): where the nominal model stops holding.

    The earlier of ``plant_uncertainty_time`` (5 s in the paper's
    scenarios) and ``plant_friction_time`` (8 s), from ``params`` (prefixed
    or bare keys) or the plant's defaults (``inf``: the plant alone has no
    events); a friction mode ``"none"`` removes the friction event.
    """
    from wmr_control.blocks.plant import plant_parameters

    values = plant_parameters().defaults(_plant_overrides(params, keep_scenario=True))
    times = [values["plant_uncertainty_time"]]
    if values["plant_friction_mode"] != "none":
        times.append(values["plant_friction_time"])
    return float(min(times))


def _plant_overrides(params: Mapping | None, keep_scenario: bool = False) -> dict:
    out = {}
    for key, value in dict(params or {}).items():
        bare = key[len("plant_") :] if key.startswith("plant_") else key
        if not keep_scenario and bare.startswith(("uncertainty_", "friction_")):
            continue
        out[bare] = value
    return out


@dataclass(frozen=True)
class OCPProblem:
    """One optimal-control problem: scenario, plant, limit, objective.

    Build it with :meth:`make`; :func:`solve_ocp` solves it on a grid.

    Attributes
    ----------
    name : str
        The scenario's name (for reports).
    path : str or pair
        ``"sim1"``, ``"sim2"`` or a pair of SymPy expressions of
        :data:`symbolic.reference.t`.
    plant_state : tuple of 5 floats
        ``x, y`` (m), ``psi`` (rad), ``v`` (m/s), ``psidot`` (rad/s) at t = 0.
    objective : str
        One of :data:`OBJECTIVES`.
    constraints : tuple of (tuple of str, float)
        Upper limits: ``((names...), X)`` means ``sum of the integrals <= X``.
    horizon : float
        T (s), ``0 < T <=`` :func:`first_event`.
    tau_max : float
        The actuator limit (N m) on each wheel.
    variant : WMRVariant
    physical : tuple of (str, float)
        The plant's parameter values (Table 2 unless overridden).
    params : tuple of (str, object)
        The scenario's parameters (the events of Section 3.3 for the paper's)
        and the overrides, as given to the plant and the controller runs.
    """

    name: str
    path: object
    plant_state: tuple
    objective: str
    constraints: tuple
    horizon: float
    tau_max: float
    variant: WMRVariant
    physical: tuple
    params: tuple = ()

    @classmethod
    def make(
        cls,
        scenario: str | Scenario = "sim1",
        objective: str = "int_q1_sq",
        *,
        horizon: float = 5.0,
        tau_max: float = 15.0,
        constraints: Mapping[str, float] | None = None,
        variant: WMRVariant = WMRVariant(),
        params: Mapping | None = None,
        path=None,
        plant_state: Sequence[float] | None = None,
    ) -> OCPProblem:
        """Validate and build a problem.

        Parameters
        ----------
        scenario : {"sim1", "sim2"} or Scenario
            Gives the path and the initial pose unless ``path`` or
            ``plant_state`` is given.
        objective : str
            One of :data:`OBJECTIVES`.
        horizon : float
            T (s), ``0 < T <=`` the plant's first event (:func:`first_event`,
            5 s by default).
        tau_max : float
            Actuator limit (N m), > 0.
        constraints : dict, optional
            ``{"int_tauR_sq+int_tauL_sq": X, "int_q2_sq": Y}``: each key one
            name of :data:`OBJECTIVES` or several joined by ``+``; the sum of
            those integrals over [0, T] is limited to the value.
        variant : WMRVariant, optional
            The robot (the paper's by default).
        params : dict, optional
            Plant parameters (``plant_M`` or ``M`` …; Table 2 by default) and
            the event times that limit ``horizon``.
        path : pair of SymPy expressions, optional
            A path of your own, ``(xr(t), yr(t))`` of :data:`symbolic.reference.t`.
        plant_state : sequence of 5 floats, optional
            Your own initial pose and speeds.

        Returns
        -------
        OCPProblem

        Raises
        ------
        ValueError
            Naming the parameter, the value and what is allowed.
        """
        from wmr_control.blocks.plant import plant_parameters

        if isinstance(scenario, Scenario):
            sc = scenario
        elif isinstance(scenario, str) and scenario in SCENARIOS:
            sc = SCENARIOS[scenario]
        else:
            raise ValueError(
                f"scenario = {scenario!r} is invalid: allowed values are {tuple(SCENARIOS)} "
                "or a wmr_control.loop.scenarios.Scenario"
            )
        if objective not in OBJECTIVES:
            raise ValueError(
                f"objective = {objective!r} is invalid: allowed values are {OBJECTIVES}"
            )
        from symbolic.robot import Robot

        if not isinstance(variant, (WMRVariant, Robot)):
            raise ValueError(
                f"variant = {variant!r} is invalid: must be a WMRVariant or a robot description"
            )
        if not (_is_number(tau_max) and tau_max > 0):
            raise ValueError(f"tau_max = {tau_max!r} is invalid: must be a finite number > 0 (N m)")
        merged = {**sc.params, **dict(params or {})}
        limit = first_event(merged)
        if not (_is_number(horizon) and 0 < horizon <= limit):
            raise ValueError(
                f"horizon = {horizon!r} is invalid: must be in (0, {limit:g}] s, the plant's "
                "first event (mass uncertainty or friction); beyond it the robot is not the "
                "nominal model and the minimum is no longer a bound for every controller"
            )
        the_path = sc.path if path is None else path
        if isinstance(the_path, str):
            if the_path not in _PATHS:
                raise ValueError(
                    f"path = {the_path!r} is invalid: built-in paths are {tuple(_PATHS)}"
                )
        elif not (
            isinstance(the_path, Sequence)
            and len(the_path) == 2
            and all(isinstance(p, sm.Expr) for p in the_path)
        ):
            raise ValueError(
                f"path = {the_path!r} is invalid: must be 'sim1', 'sim2' or a pair of SymPy "
                "expressions of symbolic.reference.t"
            )
        state = sc.plant_state if plant_state is None else plant_state
        state = tuple(float(v) for v in state)
        if len(state) != 5 or not all(map(math.isfinite, state)):
            raise ValueError(
                f"plant_state = {state!r} is invalid: must be 5 finite numbers "
                "(x, y, psi, v, psidot)"
            )
        cons = []
        for key, value in dict(constraints or {}).items():
            names = tuple(k.strip() for k in str(key).split("+"))
            bad = [k for k in names if k not in OBJECTIVES]
            if bad or not names:
                raise ValueError(
                    f"constraints key {key!r} is invalid: each term must be one of {OBJECTIVES}"
                )
            if not (_is_number(value) and value >= 0):
                raise ValueError(
                    f"constraints[{key!r}] = {value!r} is invalid: must be a finite number >= 0"
                )
            cons.append((names, float(value)))
        names = list(wmr_model(variant).parameters)
        values = plant_parameters(variant).defaults(_plant_overrides(merged))
        physical = tuple((n, float(values["plant_" + n])) for n in names)
        return cls(
            name=sc.name if path is None and plant_state is None else f"{sc.name} (user)",
            path=the_path if isinstance(the_path, str) else tuple(the_path),
            plant_state=state,
            objective=objective,
            constraints=tuple(cons),
            horizon=float(horizon),
            tau_max=float(tau_max),
            variant=variant,
            physical=physical,
            params=tuple(sorted(merged.items())),
        )


def _is_number(value) -> bool:
    return (
        isinstance(value, (int, float, np.floating, np.integer))
        and not isinstance(value, bool)
        and math.isfinite(value)
    )


def _check_integer(key: str, value, low: int, bound: str | None = None) -> None:
    """Refuse ``value`` unless it is an integer (not a bool) >= ``low``
    (``bound`` names the limit in the message)."""
    if isinstance(value, bool) or not (isinstance(value, (int, np.integer)) and value >= low):
        raise ValueError(f"{key} = {value!r} is invalid: must be an integer >= {bound or low}")


@functools.cache
def _model_functions(variant: WMRVariant, path) -> tuple[ca.Function, ca.Function]:
    """``rhs(state, torques, t, params) -> [state', integrands]`` and ``errors(state, t)``,
    built from the declarations of the reference, the posture error, the
    plant and the Table 3 integrals (the blocks' own expressions), before
    the first event (no friction, no mass change)."""
    from wmr_control.blocks.metrics import metrics_spec
    from wmr_control.blocks.plant import plant_spec
    from wmr_control.blocks.reference import posture_error_spec, reference_spec
    from wmr_control.engine.assemble import assemble
    from wmr_control.engine.casadi import casadi_program

    xr, yr = _PATHS[path]() if isinstance(path, str) else path
    plant = plant_spec(variant)
    asm = assemble(
        [
            ("reference", reference_spec(xr, yr).default),
            ("posture", posture_error_spec().default),
            ("wmr", plant.declaration({"plant_friction_mode": "none"})),
            ("metrics", metrics_spec().default),
        ],
        external=("tau_R", "tau_L"),
    )
    labels = asm.state_labels
    wanted = [asm.rates[labels.index(f"wmr_{s}")] for s in ("x", "y", "psi", "v", "psidot")]
    wanted += [asm.rates[labels.index(f"metrics_{m}")] for m in METRIC_NAMES]
    program = asm.program("ocp", wanted + [asm.signals[q] for q in ("q1", "q2", "q3")])
    model = wmr_model(variant)
    state = [ca.SX.sym(s) for s in ("x", "y", "psi", "v", "psidot")]
    tau = [ca.SX.sym("tau_R"), ca.SX.sym("tau_L")]
    time = ca.SX.sym("t")
    pars = [ca.SX.sym(n) for n in model.parameters]
    values = {program.time: time}
    for label, sym in zip(labels, program.state[: len(labels)]):
        block, _, name = label.partition("_")
        values[sym] = state[("x", "y", "psi", "v", "psidot").index(name)] if block == "wmr" else 0.0
    values.update(zip(program.state[len(labels) :], tau))
    by_key = dict(zip((k for k, _ in asm.slots), program.parameters))
    for key, sym in by_key.items():
        name = key[len("plant_") :]
        if name in model.parameters:
            values[sym] = pars[list(model.parameters).index(name)]
        elif key in ("plant_uncertainty_time", "plant_friction_time"):
            values[sym] = math.inf  # on [0, T], T before the first event
        else:
            values[sym] = float(plant.params.param(key).default)
    out = casadi_program(program, values)
    rhs = ca.Function("wmr_ocp_rhs", [*state, *tau, time, *pars], [ca.vertcat(*out[:10])])
    errors = ca.Function("wmr_ocp_errors", [*state, time], [ca.vertcat(*out[10:])])
    return rhs, errors


def grid_times(horizon: float, n: int, grading: float = 2.0) -> np.ndarray:
    """The nodes ``t_k = T (k / n)**grading``, k = 0 … n (s).

    Parameters
    ----------
    horizon : float
        T (s), > 0.
    n : int
        Number of intervals, >= 1.
    grading : float
        >= 1; 1 is a uniform grid, 2 (default) makes the first intervals
        ``n`` times finer than the average (where the transient is).
    """
    _check_integer("n", n, 1)
    if not (_is_number(grading) and grading >= 1):
        raise ValueError(f"grading = {grading!r} is invalid: must be a number >= 1")
    if not (_is_number(horizon) and horizon > 0):
        raise ValueError(f"horizon = {horizon!r} is invalid: must be > 0 (s)")
    return horizon * (np.arange(n + 1) / n) ** grading


# --------------------------------------------------------------------------
# Solving
# --------------------------------------------------------------------------


@dataclass
class Solve:
    """One IPOPT solve on one grid from one initial guess.

    Attributes
    ----------
    guess : str
    n : int
    value : float
        The objective at the solution (discrete, RK4), in the objective's unit.
    success : bool
        IPOPT reported success and the constraints hold to 1e-6.
    status : str
        IPOPT's return status.
    times : ndarray (n + 1,)
    states : ndarray (5, n + 1)
        ``x, y, psi, v, psidot`` at the nodes.
    torques : ndarray (2, n)
        ``tau_R, tau_L`` (N m) on each interval.
    metrics : dict
        All five integrals over [0, T] at the solution.
    wall_time : float
        Seconds.
    """

    guess: str
    n: int
    value: float
    success: bool
    status: str
    times: np.ndarray
    states: np.ndarray
    torques: np.ndarray
    metrics: dict
    wall_time: float


def _transcription(problem: OCPProblem, times: np.ndarray, substeps: int):
    """Symbolic NLP pieces: variables, shooting defects, integrals."""
    rhs, _ = _model_functions(problem.variant, problem.path)
    pars = [v for _, v in problem.physical]
    n = len(times) - 1
    X = ca.SX.sym("X", 5, n + 1)
    U = ca.SX.sym("U", 2, n)
    xs, u, tt, dt = ca.SX.sym("xs", 5), ca.SX.sym("u", 2), ca.SX.sym("t"), ca.SX.sym("dt")
    z = ca.vertcat(xs, ca.SX.zeros(5))

    def f(time, zz):
        return rhs(*ca.vertsplit(zz[:5]), u[0], u[1], time, *pars)

    h = dt / substeps
    for j in range(substeps):
        tj = tt + j * h
        k1 = f(tj, z)
        k2 = f(tj + h / 2, z + h / 2 * k1)
        k3 = f(tj + h / 2, z + h / 2 * k2)
        k4 = f(tj + h, z + h * k3)
        z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    step = ca.Function("interval", [xs, u, tt, dt], [z[:5], z[5:]])
    mapped = step.map(n)
    x_end, q = mapped(X[:, :-1], U, ca.DM(times[:-1]).T, ca.DM(np.diff(times)).T)
    defects = x_end - X[:, 1:]
    integrals = ca.sum2(q)
    return X, U, defects, integrals, step


def _rollout(step: ca.Function, x0, torques: np.ndarray, times: np.ndarray):
    """Node states and integrals of piecewise-constant torques (the NLP's own RK4)."""
    n = torques.shape[1]
    states = np.empty((5, n + 1))
    states[:, 0] = x0
    total = np.zeros(5)
    for k in range(n):
        x_next, q = step(states[:, k], torques[:, k], times[k], times[k + 1] - times[k])
        states[:, k + 1] = np.asarray(x_next).ravel()
        total += np.asarray(q).ravel()
    return states, total


def _guess(problem: OCPProblem, kind: str, times: np.ndarray, step, seed: int) -> tuple:
    rng = np.random.default_rng(seed)
    n = len(times) - 1
    x0 = np.array(problem.plant_state)
    if kind == "zero":
        torques = np.zeros((2, n))
    elif kind == "bang":
        # One of BANG_PATTERNS at the limit for the first 0.1 s (or T / 5), then zero.
        a, b = BANG_PATTERNS[seed % len(BANG_PATTERNS)]
        mids = 0.5 * (times[:-1] + times[1:])
        early = mids < min(0.1, problem.horizon / 5)
        torques = np.zeros((2, n))
        torques[0, early], torques[1, early] = a * problem.tau_max, b * problem.tau_max
    elif kind in ("reference", "random"):
        # States on the reference robot (the first node at the robot's pose);
        # zero or random torques within 30 % of the limit.
        states = _reference_states(problem.path, times)
        states[:, 0] = x0
        if kind == "reference":
            return states, np.zeros((2, n))
        return states, rng.uniform(-0.3, 0.3, size=(2, n)) * problem.tau_max
    elif kind == "oasmc":
        return _oasmc_guess(problem, times)
    else:
        raise ValueError(f"guess = {kind!r} is invalid: allowed values are {GUESSES}")
    states, _ = _rollout(step, x0, torques, times)
    if not np.all(np.isfinite(states)):
        states = np.repeat(x0[:, None], n + 1, axis=1)
    return states, torques


@functools.cache
def _reference_numeric(path):
    xr, yr = _PATHS[path]() if isinstance(path, str) else path
    ref = reference_expressions(xr, yr)
    names = ("xr", "yr", "psir", "vr", "psidot_r")
    return sm.lambdify(t, [ref[k] for k in names], modules="numpy")


def _reference_states(path, times: np.ndarray) -> np.ndarray:
    """The reference robot's ``x, y, psi`` (unwrapped), ``v``, ``psidot`` at ``times``."""
    fn = _reference_numeric(path)
    rows = [np.broadcast_to(np.asarray(v, dtype=float), times.shape) for v in fn(times)]
    states = np.array(rows, dtype=float)
    states[2] = np.unwrap(states[2])
    return states


def _oasmc_guess(problem: OCPProblem, times: np.ndarray) -> tuple:
    """The OASMC's closed-loop states at the nodes and its torques (interval means)."""
    res = controller_run(problem, "oasmc", t_final=problem.horizon)
    mids = 0.5 * (times[:-1] + times[1:])
    torques = np.vstack([np.interp(mids, res.time, res[k]) for k in ("tau_R", "tau_L")])
    torques = np.clip(torques, -problem.tau_max, problem.tau_max)
    states = np.vstack(
        [np.interp(times, res.time, res[k]) for k in ("x", "y", "psi", "v", "psidot")]
    )
    return states, torques


def controller_run(
    problem: OCPProblem, controller: str, *, t_final: float, dt: float | None = None
):
    """A closed-loop run of one of the project's controllers on the problem's scenario.

    The problem's path and initial pose as a :class:`Scenario`, run by
    :func:`wmr_control.loop.simulate.run_scenario` with the problem's plant
    parameters (output step ``dt``, default ``min(2 ms, t_final / 500)``).
    """
    from wmr_control.loop.simulate import run_scenario

    if dt is None:
        dt = min(0.002, t_final / 500)
    sc = Scenario(problem.name, problem.path, problem.plant_state, t_final=t_final)
    return run_scenario(sc, controller, params=dict(problem.params), t_final=t_final, dt=dt)


def solve_ocp(
    problem: OCPProblem,
    n: int,
    guess: str | tuple = "zero",
    *,
    grading: float = 2.0,
    substeps: int = 4,
    seed: int = 0,
    max_iter: int = 3000,
    verbose: bool = False,
) -> Solve:
    """Solve the problem on ``n`` graded intervals from one initial guess.

    Parameters
    ----------
    problem : OCPProblem
    n : int
        Number of torque intervals (>= 1).
    guess : {"zero", "oasmc", "reference", "random"} or (states, torques)
        Zero torque (states by rollout), the OASMC's closed-loop run, the
        reference robot's states with zero torque, the reference's states
        with random torques within 30 % of the limit (``seed``), one of
        :data:`BANG_PATTERNS` (``seed``) at the limit for the first 0.1 s
        then zero (states by rollout), or explicit arrays of shapes
        (5, n + 1) and (2, n).
    grading : float
        See :func:`grid_times`.
    substeps : int
        RK4 steps per interval (>= 1).
    seed : int
        For ``guess="random"`` (the generator's seed) and ``"bang"`` (the pattern).
    max_iter : int
        IPOPT's iteration limit.
    verbose : bool
        Print IPOPT's log.

    Returns
    -------
    Solve
    """
    _check_integer("substeps", substeps, 1)
    times = grid_times(problem.horizon, n, grading)
    start = _time.perf_counter()
    X, U, defects, integrals, step = _transcription(problem, times, substeps)
    names = list(OBJECTIVES)
    j = integrals[names.index(problem.objective)]
    if isinstance(guess, str):
        x_guess, u_guess = _guess(problem, guess, times, step, seed)
        label = guess
    else:
        x_guess, u_guess = (np.asarray(g, dtype=float) for g in guess)
        if x_guess.shape != (5, n + 1) or u_guess.shape != (2, n):
            raise ValueError(
                f"guess: arrays of shapes (5, {n + 1}) and (2, {n}) expected, got "
                f"{x_guess.shape} and {u_guess.shape}"
            )
        label = "given"
    # Scale the objective to order one at the guess (IPOPT's tolerances are absolute).
    _, q_guess = _rollout(step, problem.plant_state, u_guess, times)
    scale = 1.0 / max(float(q_guess[names.index(problem.objective)]), 1e-9)
    g = [ca.vec(defects), X[:, 0] - ca.DM(problem.plant_state)]
    lbg = [np.zeros(5 * n), np.zeros(5)]
    ubg = [np.zeros(5 * n), np.zeros(5)]
    for terms, limit in problem.constraints:
        g.append(sum(integrals[names.index(k)] for k in terms) / max(limit, 1e-12))
        lbg.append([-np.inf])
        ubg.append([1.0])
    w = ca.vertcat(ca.vec(X), ca.vec(U))
    nlp = {"x": w, "f": j * scale, "g": ca.vertcat(*g)}
    opts = {
        "ipopt.max_iter": max_iter,
        "ipopt.tol": 1e-8,
        "ipopt.acceptable_tol": 1e-6,
        "ipopt.print_level": 5 if verbose else 0,
        "print_time": verbose,
        "ipopt.sb": "yes",
        "ipopt.honor_original_bounds": "yes",  # the torques within the limit exactly
        "show_eval_warnings": verbose,
    }
    solver = ca.nlpsol("ocp", "ipopt", nlp, opts)
    inf = np.inf
    lbw = np.concatenate([np.full(5 * (n + 1), -inf), np.full(2 * n, -problem.tau_max)])
    ubw = np.concatenate([np.full(5 * (n + 1), inf), np.full(2 * n, problem.tau_max)])
    w0 = np.concatenate([x_guess.ravel(order="F"), u_guess.ravel(order="F")])
    with interruptible() as interrupted:
        sol = solver(x0=w0, lbx=lbw, ubx=ubw, lbg=np.concatenate(lbg), ubg=np.concatenate(ubg))
    stats = solver.stats()
    if interrupted:
        # CasADi turns Ctrl-C into a failed solve ("NonIpopt_Exception_Thrown")
        # and returns: stop here, never use or restart it.
        raise KeyboardInterrupt
    wopt = np.asarray(sol["x"]).ravel()
    states = wopt[: 5 * (n + 1)].reshape((5, n + 1), order="F")
    torques = wopt[5 * (n + 1) :].reshape((2, n), order="F")
    ints = np.asarray(ca.Function("ints", [w], [integrals])(wopt)).ravel()
    gval = np.asarray(sol["g"]).ravel()
    feasible = bool(
        np.all(gval <= np.concatenate(ubg) + 1e-6) and np.all(gval >= np.concatenate(lbg) - 1e-6)
    )
    status = str(stats.get("return_status", ""))
    ok = bool(stats.get("success", False)) and feasible
    metrics = dict(zip(names, map(float, ints)))
    return Solve(
        guess=label,
        n=n,
        value=metrics[problem.objective],
        success=ok,
        status=status,
        times=times,
        states=states,
        torques=torques,
        metrics=metrics,
        wall_time=_time.perf_counter() - start,
    )


@contextlib.contextmanager
def interruptible():
    """Ctrl-C during an IPOPT solve: the yielded list becomes non-empty.

    CasADi checks for signals between IPOPT's iterations; the handler raises
    ``KeyboardInterrupt`` there, which CasADi turns into a failed solve and
    returns from at once (measured: 1 ms). The caller then raises
    ``KeyboardInterrupt`` itself, so the first Ctrl-C stops the computation
    instead of being taken for one failed start. Outside the main thread
    (no signal handler can be set) the list stays empty.
    """
    import signal
    import threading

    flag: list = []
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return

    def handler(signum, frame):
        flag.append(signum)
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield flag
    finally:
        signal.signal(signal.SIGINT, previous)


def _refined_guess(sol: Solve, times: np.ndarray) -> tuple:
    """The previous solution on a finer grid (containing the old nodes)."""
    mids = 0.5 * (times[:-1] + times[1:])
    idx = np.clip(np.searchsorted(sol.times, mids) - 1, 0, sol.torques.shape[1] - 1)
    torques = sol.torques[:, idx]
    states = np.vstack([np.interp(times, sol.times, row) for row in sol.states])
    return states, torques


# --------------------------------------------------------------------------
# Re-simulation on the project's own blocks
# --------------------------------------------------------------------------


@dataclass
class Resimulation:
    """The optimal torques applied to the project's own plant.

    Attributes
    ----------
    time : ndarray
        Dense output times (s).
    signals : dict of str to ndarray
        ``x, y, psi, v, psidot, q1, q2, q3, tau_R, tau_L`` at ``time``.
    metrics : dict
        The five integrals over [0, T].
    """

    time: np.ndarray
    signals: dict
    metrics: dict


def resimulate(
    problem: OCPProblem,
    times: np.ndarray,
    torques: np.ndarray,
    *,
    rtol: float = 1e-10,
    atol: float = 1e-12,
    samples: int = 4,
) -> Resimulation:
    """Apply piecewise-constant torques to :func:`wmr_control.blocks.plant.wmr_plant`.

    The robot is the project's plant block (with the problem's parameters and
    variant), the reference its reference block and the errors its
    posture-error block; ``solve_ivp`` (DOP853) integrates interval by
    interval (the torque jumps at the nodes) the plant's state, the
    reference's heading state and the five integrals.

    Parameters
    ----------
    problem : OCPProblem
    times : ndarray (n + 1,)
        The nodes (s).
    torques : ndarray (2, n)
        ``tau_R, tau_L`` (N m) on each interval.
    rtol, atol : float
        Tolerances of ``solve_ivp``.
    samples : int
        Output points per interval (besides the nodes).

    Returns
    -------
    Resimulation
    """
    from scipy.integrate import solve_ivp

    from wmr_control.blocks.plant import wmr_plant
    from wmr_control.blocks.reference import posture_error_block, reference_generator

    times = np.asarray(times, dtype=float)
    torques = np.asarray(torques, dtype=float)
    if torques.shape != (2, len(times) - 1):
        raise ValueError(
            f"torques: shape (2, {len(times) - 1}) expected for {len(times)} nodes, "
            f"got {torques.shape}"
        )
    plant = wmr_plant(dict(problem.params), variant=problem.variant)
    ref = reference_generator(problem.path, horizon=max(problem.horizon, 1.0))
    post = posture_error_block()
    p_plant = plant.params

    def signals(tt, z, u):
        r = ref.output(tt, z[5:6], [])
        q = post.output(tt, [], [r[0], r[1], r[2], z[0], z[1], z[2]])
        return r, q

    def rhs(tt, z, u):
        dx = plant.dynamics(tt, z[:5], u, p_plant)
        r, q = signals(tt, z, u)
        dr = ref.dynamics(tt, z[5:6], [])
        return [*dx, dr[0], q[0] ** 2, q[1] ** 2, q[2] ** 2, u[0] ** 2, u[1] ** 2]

    z = np.concatenate([problem.plant_state, [ref.initial_heading], np.zeros(5)])
    out_t, out_z, out_u = [times[0]], [z.copy()], [torques[:, 0]]
    for k in range(len(times) - 1):
        u = torques[:, k]
        t_eval = np.linspace(times[k], times[k + 1], samples + 2)[1:]
        sol = solve_ivp(
            rhs,
            (times[k], times[k + 1]),
            z,
            method="DOP853",
            rtol=rtol,
            atol=atol,
            t_eval=t_eval,
            args=(u,),
        )
        if not sol.success:
            raise RuntimeError(f"re-simulation failed at t = {times[k]:.4g} s: {sol.message}")
        z = sol.y[:, -1]
        out_t += list(sol.t)
        out_z += list(sol.y.T)
        out_u += [u] * len(sol.t)
    zs = np.array(out_z).T
    us = np.array(out_u).T
    qs = np.array([signals(tt, zz, None)[1] for tt, zz in zip(out_t, zs.T)]).T
    names = ("x", "y", "psi", "v", "psidot")
    sig = {k: zs[i] for i, k in enumerate(names)}
    sig.update(q1=qs[0], q2=qs[1], q3=qs[2], tau_R=us[0], tau_L=us[1])
    metrics = dict(zip(OBJECTIVES, map(float, z[6:])))
    return Resimulation(np.array(out_t), sig, metrics)


# --------------------------------------------------------------------------
# The bound
# --------------------------------------------------------------------------


@dataclass
class BoundResult:
    """The minimum of one integral over [0, T], and how far it can be trusted.

    Attributes
    ----------
    scenario : str
    objective : str
    bound : float
        The smallest value found on the finest grid (the objective's unit).
    horizon : float
        T (s).
    tau_max : float
        N m.
    n : int
        Intervals of the finest grid.
    grading : float
    substeps : int
    constraints : dict
        ``{"a+b": X}`` as given.
    solver_converged : bool
        IPOPT succeeded on the finest grid.
    grid_converged : bool
        The last doubling of ``n`` changed the value by less than ``rtol``.
    resimulation_agrees : bool
        The re-simulated integral is within ``rtol`` of ``bound``.
    resimulated : float
        The objective of the re-simulation.
    metrics : dict
        All five integrals over [0, T] at the optimum (discrete model).
    resimulated_metrics : dict
    refinement : list of (int, float)
        ``(n, value)`` of each grid.
    starts : list of dict
        ``{"guess", "n", "value", "success", "status", "wall_time"}`` of every solve.
    times, states, torques : ndarray
        The optimum: nodes (s), states at the nodes, torques per interval (N m).
    trajectory : Resimulation
        The re-simulated optimum, densely sampled (``q1, q2, q3`` …).
    rtol : float
    wall_time : float
    """

    scenario: str
    objective: str
    bound: float
    horizon: float
    tau_max: float
    n: int
    grading: float
    substeps: int
    constraints: dict
    solver_converged: bool
    grid_converged: bool
    resimulation_agrees: bool
    resimulated: float
    metrics: dict
    resimulated_metrics: dict
    refinement: list
    starts: list
    times: np.ndarray
    states: np.ndarray
    torques: np.ndarray
    trajectory: Resimulation
    rtol: float
    wall_time: float = 0.0
    extra: dict = field(default_factory=dict)

    @property
    def converged(self) -> bool:
        """All three checks: solver, grid refinement, re-simulation."""
        return self.solver_converged and self.grid_converged and self.resimulation_agrees

    def summary(self) -> dict:
        """The JSON-able part (no arrays)."""
        keys = (
            "scenario objective bound horizon tau_max n grading substeps constraints "
            "converged solver_converged grid_converged resimulation_agrees resimulated "
            "metrics refinement starts"
        ).split()
        return {**{k: getattr(self, k) for k in keys}, "wall_time_s": self.wall_time}


def physical_limit(
    scenario: str | Scenario = "sim1",
    objective: str = "int_q1_sq",
    *,
    tau_max: float = 15.0,
    horizon: float = 5.0,
    constraints: Mapping[str, float] | None = None,
    variant: WMRVariant = WMRVariant(),
    params: Mapping | None = None,
    path=None,
    plant_state: Sequence[float] | None = None,
    n: int = 40,
    max_n: int = 640,
    refine: bool = True,
    rtol: float = 0.005,
    guesses: Sequence[str] = GUESSES,
    random_starts: int = 2,
    grading: float = 2.0,
    substeps: int = 4,
    seed: int = 0,
    max_iter: int = 3000,
    refine_max_iter: int = 20000,
    verbose: bool = False,
) -> BoundResult:
    """The smallest value of a Table 3 integral over [0, T] that any controller can reach.

    Solves the optimal-control problem (module docstring) from every initial
    guess on ``n`` intervals, keeps the best, doubles ``n`` (warm-started
    from the best) until the value changes by less than ``rtol`` or ``n``
    would exceed ``max_n``, and re-simulates the optimum on the project's own
    plant.

    Parameters
    ----------
    scenario : {"sim1", "sim2"} or Scenario
    objective : str
        One of :data:`OBJECTIVES`.
    tau_max : float
        Actuator limit per wheel (N m), > 0; 15 in the paper.
    horizon : float
        T (s), ``0 < T <=`` :func:`first_event` (5 s for the paper's plant).
    constraints : dict, optional
        Upper limits of integrals or their sums, ``{"int_tauR_sq+int_tauL_sq": X}``.
    variant : WMRVariant, optional
    params : dict, optional
        Plant parameters (Table 2 by default).
    path, plant_state : optional
        A path and initial pose of your own (see :meth:`OCPProblem.make`).
    n : int
        Intervals of the first grid (>= 2).
    max_n : int
        Largest grid (>= n).
    refine : bool
        Refine the grid (else one grid, ``grid_converged`` is False).
    rtol : float
        Relative tolerance of the refinement and the re-simulation check, in (0, 1).
    guesses : sequence of str
        Among :data:`GUESSES` (``"bang"`` tries every one of :data:`BANG_PATTERNS`).
    random_starts : int
        How many random guesses (seeds ``seed, seed + 1, …``) when
        ``"random"`` is among ``guesses`` (>= 1).
    grading, substeps, seed, verbose
        See :func:`solve_ocp`.
    max_iter : int
        IPOPT's iteration limit for each initial guess on the first grid.
    refine_max_iter : int
        The limit on the finer grids (warm-started, so each iteration is
        useful; the singular arcs of the ∫q2² problems need thousands).

    Returns
    -------
    BoundResult
    """
    start = _time.perf_counter()
    problem = OCPProblem.make(
        scenario,
        objective,
        horizon=horizon,
        tau_max=tau_max,
        constraints=constraints,
        variant=variant,
        params=params,
        path=path,
        plant_state=plant_state,
    )
    _check_integer("n", n, 2)
    _check_integer("max_n", max_n, n, f"n = {n}")
    if not (_is_number(rtol) and 0 < rtol < 1):
        raise ValueError(f"rtol = {rtol!r} is invalid: must be in (0, 1)")
    _check_integer("max_iter", max_iter, 1)
    _check_integer("refine_max_iter", refine_max_iter, 1)
    guesses = tuple(guesses)
    bad = [g for g in guesses if g not in GUESSES]
    if bad or not guesses:
        raise ValueError(f"guesses = {guesses!r} is invalid: a non-empty subset of {GUESSES}")
    starts = []
    solve = functools.partial(
        solve_ocp, problem, grading=grading, substeps=substeps, verbose=verbose
    )

    def record(sol: Solve) -> None:
        keys = ("guess", "n", "value", "success", "status", "wall_time")
        starts.append({k: getattr(sol, k) for k in keys})

    def best_of(sols):
        ok = [s for s in sols if s.success]
        return min(ok or sols, key=lambda s: s.value)

    _check_integer("random_starts", random_starts, 1)
    runs = [(g, seed) for g in guesses if g not in ("random", "bang")]
    if "bang" in guesses:
        runs += [("bang", k) for k in range(len(BANG_PATTERNS))]
    if "random" in guesses:
        runs += [("random", seed + k) for k in range(random_starts)]
    sols = []
    for g, s in runs:
        sol = solve(n, g, seed=s, max_iter=max_iter)
        if g == "random":
            sol.guess = f"random (seed {s})"
        elif g == "bang":
            sol.guess = f"bang {BANG_PATTERNS[s]}"
        record(sol)
        sols.append(sol)
    best = best_of(sols)
    refinement = [(n, best.value)]
    grid_ok = False
    while refine and 2 * best.n <= max_n:
        m = 2 * best.n
        times = grid_times(problem.horizon, m, grading)
        sol = solve(m, _refined_guess(best, times), max_iter=refine_max_iter)
        sol.guess = f"refined from n={best.n}"
        record(sol)
        if not sol.success and np.all(np.isfinite(sol.torques)):
            # Once more from where IPOPT stopped (usually its iteration limit).
            sol = solve(m, (sol.states, sol.torques), max_iter=refine_max_iter)
            sol.guess = f"refined from n={best.n}, restarted"
            record(sol)
        change = abs(sol.value - best.value) / max(abs(best.value), 1e-300)
        if not sol.success:
            break
        best = sol
        refinement.append((m, sol.value))
        if change < rtol:
            grid_ok = True
            break
    resim = resimulate(problem, best.times, best.torques)
    value = resim.metrics[objective]
    agrees = abs(value - best.value) <= rtol * abs(best.value)
    return BoundResult(
        scenario=problem.name,
        objective=objective,
        bound=best.value,
        horizon=problem.horizon,
        tau_max=problem.tau_max,
        n=best.n,
        grading=grading,
        substeps=substeps,
        constraints={"+".join(k): v for k, v in problem.constraints},
        solver_converged=best.success,
        grid_converged=grid_ok,
        resimulation_agrees=bool(agrees),
        resimulated=value,
        metrics=best.metrics,
        resimulated_metrics=resim.metrics,
        refinement=refinement,
        starts=starts,
        times=best.times,
        states=best.states,
        torques=best.torques,
        trajectory=resim,
        rtol=rtol,
        wall_time=_time.perf_counter() - start,
        extra={"problem": problem},
    )


# --------------------------------------------------------------------------
# Comparison with the project's controllers
# --------------------------------------------------------------------------


def limit_figure(result: BoundResult, runs: Mapping | None = None, *, t_max: float | None = None):
    """The optimal torques and errors beside the controllers' (a matplotlib Figure).

    Parameters
    ----------
    result : BoundResult
    runs : dict of str to SimulationResult, optional
        Closed-loop runs by label (e.g. ``{"OASMC": ..., "ASMC": ...}``), from
        :func:`wmr_control.loop.simulate.run_scenario` or :func:`controller_run`;
        drawn over ``[0, T]``.
    t_max : float, optional
        Right end of the time axis (s); default ``T``.

    Returns
    -------
    matplotlib.figure.Figure
        Five panels: ``q1``, ``q2`` (m), ``q3`` (rad), ``tau_R``, ``tau_L`` (N m).
    """
    from matplotlib.figure import Figure

    t_max = result.horizon if t_max is None else t_max
    fig = Figure(figsize=(9.0, 10.0), layout="constrained")
    axes = fig.subplots(5, 1, sharex=True)
    traj = result.trajectory
    panels = (
        ("q1", "q1 (m)"),
        ("q2", "q2 (m)"),
        ("q3", "q3 (rad)"),
        ("tau_R", "τR (N m)"),
        ("tau_L", "τL (N m)"),
    )
    styles = [("tab:blue", "-"), ("tab:orange", "--"), ("tab:green", ":")]
    label = f"minimum of {metric_label(result.objective, 'math')} (bound {result.bound:.3g})"
    for ax, (key, ylabel) in zip(axes, panels):
        if key.startswith("tau"):
            ax.stairs(
                result.torques[0 if key == "tau_R" else 1],
                result.times,
                color="black",
                lw=1.2,
                label=label,
                baseline=None,
            )
            for lim in (-result.tau_max, result.tau_max):
                ax.axhline(lim, color="0.6", lw=0.8, ls="-.")
        else:
            ax.plot(traj.time, traj.signals[key], color="black", lw=1.4, label=label)
        for (name, res), (color, ls) in zip(dict(runs or {}).items(), styles):
            keep = res.time <= t_max + 1e-12
            ax.plot(res.time[keep], res[key][keep], color=color, ls=ls, lw=1.2, label=name)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=3, fontsize=9, frameon=False)
    axes[3].text(
        0.99,
        0.04,
        f"limit ±{result.tau_max:g} N m (dash-dot)",
        transform=axes[3].transAxes,
        ha="right",
        va="bottom",
        fontsize=8,
        color="0.35",
    )
    axes[-1].set_xlabel("t (s)")
    axes[-1].set_xlim(0.0, t_max)
    fig.suptitle(
        f"{result.scenario}: the physical limit of {metric_label(result.objective, 'math')} over "
        f"[0, {result.horizon:g}] s with |τ| ≤ {result.tau_max:g} N m "
        f"(n = {result.n} intervals)",
        fontsize=10,
    )
    return fig
