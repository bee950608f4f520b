"""The composite optimal–robust controller (OASMC) of Section 2 as a block.

:func:`composite_controller` builds it for *any* control-affine system
``x' = f(x) + h(x) u`` given symbolically; :func:`wmr_oasmc` is the paper's
instance, fed the ``f`` and ``h`` of eqs (64)–(67) generated from the
Gibbs–Appell model (nothing retyped). The law itself is
:func:`symbolic.composite_law.composite_law`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import control as ct
import numpy as np
import sympy as sm

from symbolic.composite_law import SDOT_MODES, TRACKING_MODES, composite_law
from symbolic.functions import hadamard_bound
from symbolic.safe_expr import safe_matrix, safe_symbols, symbol_map
from symbolic.staging import ModelStage, placeholders, replace_symbols
from symbolic.wmr_model import WMRVariant, torque_allocation, velocity_dynamics, wmr_model
from wmr_control.blocks.asmc import nominal_parameters
from wmr_control.blocks.plant import PHYSICAL
from wmr_control.core.parameters import Param, ParamSet
from wmr_control.engine.blocksystem import declared_block
from wmr_control.engine.declaration import (
    BlockSpec,
    Constraint,
    Declaration,
    Guard,
    cached_factory,
    signal_symbols,
)
from wmr_control.engine.rules import condition_number

__all__ = [
    "WMR_ALLOCATION",
    "check_ah",
    "composite_controller",
    "composite_parameters",
    "composite_spec",
    "oasmc_spec",
    "wmr_oasmc",
]

#: Wheel torques from (U1, U2) = (tau_R + tau_L, tau_R - tau_L).
WMR_ALLOCATION = tuple(tuple(float(v) for v in row) for row in torque_allocation()[0].tolist())


def composite_parameters(n: int, m: int, prefix: str = "oasmc") -> ParamSet:
    """Design parameters of the composite law (eq (70) defaults), prefixed."""
    return ParamSet(
        prefix,
        [
            Param(
                "alpha",
                9,
                "-",
                "numerator of the terminal exponent alpha/beta, eqs (12)-(13)",
                "odd",
            ),
            Param(
                "beta", 7, "-", "denominator of alpha/beta; 1 < alpha/beta < 1.5, eq (13)", "odd"
            ),
            Param("lambda", 0.5, "s^(alpha/beta)", "terminal sliding weight lambda > 0, eq (12)"),
            Param("delta", 2.0, "1/s", "proportional reaching rate delta, eqs (17)-(18)"),
            Param("Xi", 0.5, "1/s", "adaptation rate of mu, eq (21)"),
            Param("sigma", 0.8, "-", "floor (and floor rate) of mu, eq (21)"),
            Param(
                "varsigma", 0.08, "units of s", "threshold of (21): mu grows while |s| > varsigma"
            ),
            Param(
                "width",
                0.02,
                "units of s",
                "width of sat((|s|-varsigma)/width) replacing sgn in (21)",
            ),
            Param("band", 0.01, "-", "band above sigma over which (21)'s floor switch is blended"),
            Param(
                "phi", 0.05, "units of I", "boundary layer of sat(I/phi) replacing sgn(I), Remark 1"
            ),
            Param("T_f", 0.01, "s", "time constant of the s' differentiator (sdot='filter' only)"),
            Param(
                "Q",
                np.eye(n),
                "-",
                "state weight of r(e) = e^T Q e, eq (5); symmetric >= 0",
                "matrix",
            ),
            Param("R", 10.0 * np.eye(m), "-", "input weight of eq (5); symmetric > 0", "matrix"),
            Param(
                "a",
                np.eye(m, n),
                "-",
                "sliding-variable matrix a of eq (9); a h invertible",
                "matrix",
            ),
        ],
    )


class _LazyLaw(Mapping):
    """:func:`symbolic.composite_law.composite_law` on the full model, built
    when first read (for inspecting the law's expressions, ``sys.law``)."""

    def __init__(self, build) -> None:
        self._build, self._law = build, None

    def _get(self) -> dict:
        if self._law is None:
            self._law = self._build()
        return self._law

    def __getitem__(self, key):
        return self._get()[key]

    def __iter__(self):
        return iter(self._get())

    def __len__(self) -> int:
        return len(self._get())


#: Smallest |det(a h)| accepted while simulating, relative to the product of
#: the norms of the rows of ``a h`` (its largest possible value).
SINGULAR_RATIO = 1e-12
#: Largest condition number of ``a h`` accepted (a scale-free test: ``a = 1e-7 I``
#: is as invertible as ``a = I``).
MAX_CONDITION = 1e12

DESIGN_NAMES = (
    "alpha",
    "beta",
    "lambda",
    "delta",
    "Xi",
    "sigma",
    "varsigma",
    "width",
    "band",
    "phi",
    "T_f",
)


def check_ah(a, h, prefix: str, nominal_names) -> None:
    """Refuse an ill-conditioned ``a h`` (eq (20) inverts it), naming the
    cause: the matrix ``{prefix}_a`` or the nominal model's ``h``."""
    h = np.asarray(h, dtype=float)
    a = np.asarray(a, dtype=float)
    # the C library's rule, from one definition (engine.rules)
    cond = condition_number(a @ h)
    if np.isfinite(cond) and cond < MAX_CONDITION:
        return
    cond_h = condition_number(h)
    if not (np.isfinite(cond_h) and cond_h < MAX_CONDITION):
        raise ValueError(
            f"the nominal model's input matrix h = {h.tolist()} is singular (condition "
            f"number {cond_h:.3g} >= {MAX_CONDITION:g}); check {', '.join(sorted(nominal_names))}"
        )
    raise ValueError(
        f"{prefix}_a = {a.tolist()} is invalid: a h is singular (condition number "
        f"{cond:.3g} >= {MAX_CONDITION:g}); eq (20) needs a h invertible"
    )


def _validator(h, x, prefix: str, nominal_prefix: str, model_syms, constraints):
    """``validate(values)``: the block's constraints (:func:`_constraints`:
    eq (13)'s exponent, Q and R, and in a discrete controller with the
    ``s'`` filter its sample time), and (where ``h`` does not depend on the
    state) the condition of ``a h`` at construction and before every
    simulation, naming its cause (a state-dependent ``h`` is guarded while
    simulating)."""
    names = [f"{nominal_prefix}_{s.name}" for s in model_syms]
    constant = not (sm.Matrix(h).free_symbols & set(x))
    shape = sm.Matrix(h).shape
    h_of = sm.lambdify(list(model_syms), list(sm.Matrix(h)), "math") if constant else None
    # the condition of a h is check_ah's below (it tells h from a)
    plain = [c for c in constraints if c.kind != "condition"]

    def validate(values: dict) -> None:
        for constraint in plain:
            if all(k in values for k in constraint.keys):  # sample_time: sampled only
                constraint.check(values)
        if h_of is not None:
            try:
                h_num = np.reshape(np.asarray(h_of(*(values[n] for n in names)), float), shape)
            except (OverflowError, ZeroDivisionError, ValueError) as exc:
                given = ", ".join(f"{n} = {values[n]!r}" for n in names)
                raise ValueError(
                    f"the nominal model's input matrix h cannot be evaluated at {given} "
                    f"({type(exc).__name__}: {exc}); check {', '.join(sorted(names))}"
                ) from None
            check_ah(values[f"{prefix}_a"], h_num, prefix, names)

    return validate


def _declare_composite(
    f,
    h,
    x,
    x_names,
    u_names,
    out_mat,
    out_names,
    lyapunov,
    tracking,
    sdot,
    pset,
    prefix,
    nominal_prefix,
) -> Declaration:
    n, m = h.shape
    model_syms = _model_symbols(f, h, x)
    F, H = placeholders(x, n, m, f, h)
    law = composite_law(F, H, x, lyapunov=lyapunov, tracking=tracking, sdot=sdot)
    sy = law["symbols"]
    P = pset.symbol
    s_names = x_names if m == n else [str(i + 1) for i in range(m)]
    inputs, states = _signals(x_names, u_names, s_names, sdot)
    s = signal_symbols((*inputs, *states))
    x_sig = [s[v] for v in x_names]
    bind = dict(zip(sy["design"], (P(f"{prefix}_{k}") for k in DESIGN_NAMES)))
    for key in ("Q", "R", "a"):
        bind.update(zip(sy[key], P(f"{prefix}_{key}")))
    bind.update(zip(sy["x"], x_sig))
    bind.update(zip(sy["xd"], (s[f"{v}_d"] for v in x_names)))
    bind.update(zip(sy["xd_dot"], (s[f"{v}_d_dot"] for v in x_names)))
    bind.update(zip(sy["xdot"], (s[f"{v}_dot"] for v in x_names)))
    bind.update(zip(sy["z"], (s[f"z_{v}"] for v in x_names)))
    bind.update(zip(sy["u2"], (s[f"u2_{u}"] for u in u_names)))
    bind[sy["mu"][0]] = s["mu"]
    bind.update(zip(sy["w"], (s[f"w_{v}"] for v in s_names)))
    model = ModelStage(
        f,
        h,
        x,
        F,
        H,
        name="nominal model",
        bind={**{q: P(f"{nominal_prefix}_{q.name}") for q in model_syms}, **dict(zip(x, x_sig))},
    )
    outs = [model.unstage(e, bind) for e in law["outputs"]]
    rates = [model.unstage(e, bind) for e in law["rates"]]
    u1 = [model.unstage(e, bind) for e in law["u1"]]
    U1 = [sm.Symbol(f"u1_{u}", real=True) for u in u_names]
    to_u1 = dict(zip(u1, U1))
    det_ah, scale = sm.Symbol("det_ah", real=True), sm.Symbol("det_ah_scale", real=True)
    ah = P(f"{prefix}_a") * model.H
    u_total = sm.Matrix([U1[i] + s[f"u2_{u}"] for i, u in enumerate(u_names)])
    act = list(sm.Matrix(out_mat) * u_total) if out_mat is not None else list(u_total)
    late = [replace_symbols(e, to_u1) for e in outs[2 * m : 5 * m]]
    internals = [
        *zip(model.stage.targets, model.stage.exprs),
        (det_ah, outs[5 * m]),
        (scale, hadamard_bound(ah)),
        *zip(U1, u1),
    ]
    constraints = _constraints(h, x, prefix, nominal_prefix, model_syms, P, sdot)
    initial = {f"z_{v}": s[v] for v in x_names}
    initial["mu"] = P(f"{prefix}_sigma")
    return Declaration(
        prefix if prefix else "composite",
        inputs=inputs,
        states=states,
        outputs=_outputs(out_names, u_names, s_names),
        output_exprs=[*act, *U1, *(s[f"u2_{u}"] for u in u_names), *late, s["mu"]],
        rate_exprs=[replace_symbols(e, to_u1) for e in rates],
        # z(0) = x(0): s(0) = a (x - z) = 0, no reaching phase (s0="paper"
        # starts the integral at 0 instead: eq (9) literally); mu at its floor.
        initial_exprs=[initial.get(n, 0) for n in states],
        roles={"mu": "gain", **{f"z_{v}": "integral" for v in x_names}},
        symbols=s,
        params=pset,
        internals=tuple(internals),
        guards=(
            Guard(
                sm.Abs(det_ah) - sm.Max(SINGULAR_RATIO * scale, 1e-300),
                "a h(x) is singular (det = {value:.3g}); eq (20) needs it invertible: check "
                f"{prefix}_a and the nominal model {nominal_prefix}_*",
                "u2",
                det_ah,
            ),
        ),
        validate=_validator(h, x, prefix, nominal_prefix, model_syms, constraints),
        equations="(1)-(21)",
        constraints=constraints,
    )


def _constraints(h, x, prefix, nominal_prefix, model_syms, P, sdot) -> tuple:
    """What :func:`_validator` checks, as data (:class:`Constraint`), for the
    C library: eq (13), ``Q`` and ``R``, the condition of ``a h`` (``h`` of
    the nominal model, when it does not depend on the state), and with the
    ``s'`` filter forward Euler's ``Ts < 2 T_f`` (the sampled controller's
    bound, :func:`wmr_control.loop.sampled.discrete_controller`)."""
    from wmr_control.engine.discrete import SAMPLE_TIME_KEY

    key = f"{prefix}_{{}}".format
    out = [
        Constraint(
            f"{prefix}_alpha_beta",
            "ratio",
            (key("alpha"), key("beta")),
            "eq (13) needs 1 < alpha/beta < 1.5",
            low=1.0,
            high=1.5,
        ),
        Constraint(f"{prefix}_Q_symmetric", "symmetric", (key("Q"),), "must be symmetric"),
        Constraint(f"{prefix}_R_symmetric", "symmetric", (key("R"),), "must be symmetric"),
        Constraint(
            f"{prefix}_R_definite",
            "min_eigenvalue",
            (key("R"),),
            "must be positive definite",
            low=0.0,
        ),
        Constraint(
            f"{prefix}_Q_semidefinite",
            "min_eigenvalue",
            (key("Q"),),
            "must be positive semi-definite (smallest eigenvalue >= -1e-12)",
            low=-1e-12,
            inclusive=True,
        ),
    ]
    h = sm.Matrix(h)
    if not h.free_symbols & set(x):
        nominal = {q: P(f"{nominal_prefix}_{q.name}") for q in model_syms}
        names = ", ".join(f"{nominal_prefix}_{q.name}" for q in model_syms)
        out.append(
            Constraint(
                f"{prefix}_a_h_condition",
                "condition",
                (key("a"), *(f"{nominal_prefix}_{q.name}" for q in model_syms)),
                f"{key('a')} h must be invertible, condition number < {MAX_CONDITION:g} (eq (20); "
                f"h: the nominal model's input matrix, from {names})",
                high=MAX_CONDITION,
                matrix=P(key("a")) * h.xreplace(nominal),
            )
        )
    if sdot == "filter":
        out.append(
            Constraint(
                f"{SAMPLE_TIME_KEY}_{key('T_f')}",
                "ratio",
                (SAMPLE_TIME_KEY, key("T_f")),
                f"forward Euler of the s' filter (sdot='filter') needs {SAMPLE_TIME_KEY} < 2 "
                f"{key('T_f')}",
                high=2.0,
            )
        )
    return tuple(out)


def _model_symbols(f, h, x) -> tuple:
    return tuple(sorted((f.free_symbols | h.free_symbols) - set(x), key=lambda s: s.name))


def _signals(x_names, u_names, s_names, sdot) -> tuple[tuple, tuple]:
    inputs = (
        [*x_names]
        + [f"{v}_d" for v in x_names]
        + [f"{v}_d_dot" for v in x_names]
        + ([f"{v}_dot" for v in x_names] if sdot == "measured" else [])
    )
    states = (
        [f"z_{v}" for v in x_names]
        + [f"u2_{u}" for u in u_names]
        + ["mu"]
        + ([f"w_{v}" for v in s_names] if sdot == "filter" else [])
    )
    return tuple(inputs), tuple(states)


def _outputs(out_names, u_names, s_names) -> tuple:
    return tuple(
        [*out_names]
        + [f"u1_{u}" for u in u_names]
        + [f"u2_{u}" for u in u_names]
        + [f"s_{v}" for v in s_names]
        + [f"sdot_{v}" for v in s_names]
        + [f"I_{v}" for v in s_names]
        + ["mu"]
    )


def composite_spec(
    f,
    h,
    x: Sequence[sm.Symbol],
    *,
    x_names: Sequence[str],
    u_names: Sequence[str],
    nominal: Mapping[sm.Symbol, float] | None = None,
    output_matrix=None,
    output_names: Sequence[str] | None = None,
    lyapunov: Callable | None = None,
    tracking: str = "feedforward",
    sdot: str = "measured",
    prefix: str = "oasmc",
    nominal_prefix: str = "nominal",
    name: str | None = None,
    nominal_params: ParamSet | None = None,
    key=None,
) -> BlockSpec:
    """The declared composite controller for ``x' = f(x) + h(x) u`` (the
    arguments of :func:`composite_controller`). ``nominal_params`` replaces
    the parameter set made from ``nominal``; ``key`` names the generated
    code across processes (see :class:`BlockSpec`)."""
    if tracking not in TRACKING_MODES:
        raise ValueError(f"tracking = {tracking!r} is invalid: allowed values are {TRACKING_MODES}")
    if sdot not in SDOT_MODES:
        raise ValueError(f"sdot = {sdot!r} is invalid: allowed values are {SDOT_MODES}")
    x = safe_symbols(x, name="x")
    known = symbol_map(x, [k for k in (nominal or {}) if isinstance(k, sm.Symbol)])
    f = sm.ImmutableMatrix(safe_matrix(f, name="f", symbols=known))
    h = sm.ImmutableMatrix(safe_matrix(h, name="h", symbols=known))
    n, m = h.shape
    if f.shape != (n, 1):
        raise ValueError(f"f must have {n} entries (one per state), got shape {f.shape}")
    x_names, u_names = list(x_names), list(u_names)
    if len(x_names) != n or len(u_names) != m:
        raise ValueError(f"x_names needs {n} names and u_names {m}, got {x_names}, {u_names}")
    model_syms = _model_symbols(f, h, x)
    if nominal_params is None:
        nominal = dict(nominal or {})
        missing = [s.name for s in model_syms if s not in nominal]
        if missing:
            raise ValueError(f"nominal: give a value for every model parameter; missing {missing}")
        nominal_params = ParamSet(
            nominal_prefix,
            [
                PHYSICAL[s.name]
                if s.name in PHYSICAL and float(PHYSICAL[s.name].default) == float(nominal[s])
                else Param(s.name, float(nominal[s]), "", f"nominal value of {s.name}", "real")
                for s in model_syms
            ],
        )
    out_mat = None if output_matrix is None else np.asarray(output_matrix, dtype=float)
    if out_mat is not None and (out_mat.ndim != 2 or out_mat.shape[1] != m):
        raise ValueError(f"output_matrix must have {m} columns, got shape {out_mat.shape}")
    rows = m if out_mat is None else out_mat.shape[0]
    out_names = list(output_names) if output_names is not None else [f"{u}_cmd" for u in u_names]
    if len(out_names) != rows:
        raise ValueError(f"output_names needs {rows} names, got {out_names}")
    pset = ParamSet.union(composite_parameters(n, m, prefix), nominal_params)
    mat = None if out_mat is None else sm.Matrix(out_mat.tolist())
    return BlockSpec(
        name or prefix,
        pset,
        lambda: _declare_composite(
            f,
            h,
            x,
            x_names,
            u_names,
            mat,
            out_names,
            lyapunov,
            tracking,
            sdot,
            pset,
            prefix,
            nominal_prefix,
        ),
        key=key,
    )


def composite_controller(
    f,
    h,
    x: Sequence[sm.Symbol],
    *,
    params: dict | None = None,
    name: str = "oasmc",
    **options,
) -> ct.NonlinearIOSystem:
    """Composite CLF (Sontag) + NTSMC controller for ``x' = f(x) + h(x) u``.

    Parameters
    ----------
    f, h : Matrix
        Nominal drift (n) and input matrix (n x m), SymPy, in the symbols ``x``
        and the nominal parameters.
    x : sequence of Symbol
        The state symbols.
    params : dict, optional
        Overrides of the design parameters (:func:`composite_parameters`)
        and of the nominal ones.
    name : str
    **options
        The arguments of :func:`composite_spec`:
    x_names, u_names : sequence of str
        Signal names of the state (read from the plant) and of ``u``.
    nominal : dict, optional
        Values of the nominal parameters (every free symbol of ``f``, ``h``
        other than ``x``); keys ``{nominal_prefix}_{symbol}`` in ``params``.
    output_matrix : array (k x m), optional
        Maps ``u`` to the block's actuator outputs (default identity).
    output_names : sequence of str, optional
        Names of those outputs (default ``{u}_cmd``).
    lyapunov : callable, optional
        ``V(e)`` of the tracking error (default ``e^T e / 2``).
    tracking : {"feedforward", "sontag"}
    sdot : {"measured", "filter"}
        See :mod:`symbolic.composite_law`.
    prefix, nominal_prefix : str

    Returns
    -------
    NonlinearIOSystem
        Inputs: ``x_names``, then ``{x}_d``, ``{x}_d_dot`` and (``sdot="measured"``)
        ``{x}_dot``. States: ``z_{x}`` (the integral of the nominal rate,
        start it at the initial state so that ``s(0) = 0``), ``u2_{u}``,
        ``mu`` (start at ``sigma``), and ``w_{i}`` for the filter. Outputs: the
        actuator outputs, ``u1_{u}``, ``u2_{u}``, ``s_{i}``, ``sdot_{i}``,
        ``I_{i}``, ``mu``. A declared block: loops with it can be fused.

    Examples
    --------
    A double-integrator-like velocity loop ``x' = -c x + b u``:

    >>> xs = sm.symbols("x1", real=True)
    >>> b, c = sm.symbols("b c", positive=True)
    >>> ctrl = composite_controller([-c * xs], [[b]], [xs], x_names=["x1"], u_names=["u"],
    ...                             nominal={b: 2.0, c: 1.0}, params={"R": [[1.0]]})
    >>> ctrl.input_labels
    ['x1', 'x1_d', 'x1_d_dot', 'x1_dot']
    """
    spec = composite_spec(f, h, x, name=name, **options)
    sys = declared_block(spec, params, name=name)
    law_options = {k: options[k] for k in ("lyapunov", "tracking", "sdot") if k in options}
    sys.law = _LazyLaw(lambda: composite_law(f, h, x, **law_options))
    return sys


@cached_factory
def oasmc_spec(
    description=WMRVariant(), tracking: str = "feedforward", sdot: str = "measured"
) -> BlockSpec:
    """The declared OASMC for the robot ``description`` believes in
    (eqs (64)-(67) from its Gibbs–Appell model; ``u = (U1, U2)``)."""
    f, h, x = velocity_dynamics(wmr_model(description))
    return composite_spec(
        f,
        h,
        x,
        x_names=["v", "psidot"],
        u_names=["U1", "U2"],
        output_matrix=WMR_ALLOCATION,
        output_names=["tau_R_cmd", "tau_L_cmd"],
        tracking=tracking,
        sdot=sdot,
        prefix="oasmc",
        nominal_params=nominal_parameters(description),
        key=("oasmc", description, tracking, sdot),
    )


def wmr_oasmc(
    params: dict | None = None,
    *,
    variant=WMRVariant(),
    robot=None,
    tracking: str = "feedforward",
    sdot: str = "measured",
    name: str = "oasmc",
) -> ct.NonlinearIOSystem:
    """The paper's dynamic controller (OASMC) for the robot, Section 3.2.2.

    The nominal model is eqs (64)–(67), generated from the Gibbs–Appell model of
    ``variant`` (the paper's robot by default; or ``robot``, any description)
    with the Table 2 values under the keys ``nominal_*``;
    ``u = (U1, U2) = (tau_R + tau_L, tau_R - tau_L)``.

    Parameters
    ----------
    params : dict, optional
        Design overrides (``oasmc_*``, eq (70) defaults; ``R = 10 I``,
        ``Q = I``, ``a = I``) and nominal-model overrides (``nominal_*``).
    variant : WMRVariant, optional
        The robot the controller *believes* in.
    robot : symbolic.robot.Robot, optional
        A robot description it believes in instead (replaces ``variant``).
    tracking, sdot : str
        See :mod:`symbolic.composite_law`.
    name : str

    Returns
    -------
    NonlinearIOSystem
        Inputs ``v, psidot, v_d, psidot_d, v_d_dot, psidot_d_dot`` (and
        ``v_dot, psidot_dot`` when ``sdot="measured"``); outputs
        ``tau_R_cmd, tau_L_cmd`` (N m), ``u1_U1, u1_U2, u2_U1, u2_U2``,
        ``s_v, s_psidot, sdot_v, sdot_psidot, I_v, I_psidot, mu``.
    """
    description = variant if robot is None else robot
    f, h, x = velocity_dynamics(wmr_model(description))
    sys = declared_block(oasmc_spec(description, tracking, sdot), params, name=name)
    sys.law = _LazyLaw(lambda: composite_law(f, h, x, tracking=tracking, sdot=sdot))
    return sys
