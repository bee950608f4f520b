"""The composite optimal–robust controller (OASMC) of Section 2 as a block.

:func:`composite_controller` builds it for *any* control-affine system
``x' = f(x) + h(x) u`` given symbolically; :func:`wmr_oasmc` is the paper's
instance, fed the ``f`` and ``h`` of eqs (64)–(67) generated from the
Gibbs–Appell model (nothing retyped). The law itself is
:func:`symbolic.composite_law.composite_law`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from functools import lru_cache

import control as ct
import numpy as np
import sympy as sm

from symbolic.composite_law import SDOT_MODES, TRACKING_MODES, composite_law
from symbolic.functions import hadamard_bound
from symbolic.program import FIRST_STAGE_CODE, Program, Stage, python_function
from symbolic.safe_expr import safe_matrix, safe_symbols, symbol_map
from symbolic.staging import ModelStage, placeholders
from symbolic.wmr_model import WMRVariant, torque_allocation, velocity_dynamics, wmr_model
from wmr_control.blocks.plant import PHYSICAL
from wmr_control.core.errors import SimulationError
from wmr_control.core.parameters import LastCall, Param, ParamSet, by_params
from wmr_control.engine.cache import cache_dir

__all__ = ["composite_controller", "composite_parameters", "wmr_oasmc", "WMR_ALLOCATION"]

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


def _check_design(prefix: str, p: Mapping) -> None:
    ratio = p["alpha"] / p["beta"]
    if not 1.0 < ratio < 1.5:
        raise ValueError(
            f"{prefix}_alpha/{prefix}_beta = {p['alpha']}/{p['beta']} = {ratio:.4g} is invalid: "
            "eq (13) needs 1 < alpha/beta < 1.5"
        )
    for key in ("Q", "R"):
        mat = p[key]
        if not np.allclose(mat, mat.T):
            raise ValueError(f"{prefix}_{key} = {mat.tolist()} is invalid: must be symmetric")
    if np.linalg.eigvalsh(p["R"]).min() <= 0:
        raise ValueError(f"{prefix}_R = {p['R'].tolist()} is invalid: must be positive definite")
    if np.linalg.eigvalsh(p["Q"]).min() < -1e-12:
        raise ValueError(
            f"{prefix}_Q = {p['Q'].tolist()} is invalid: must be positive semi-definite"
        )


class _StagedLaw:
    """The composite law generated as a two-stage program: the nominal model
    (``f``, ``h``, ``dh/dx``) first, then the law built on placeholders for
    them (:mod:`symbolic.staging`), so the law's code does not grow with the
    model. ``scalar(*args)`` has the calling convention of
    :func:`symbolic.codegen.generate`'s functions: ``args`` are the law's
    arguments, then the model's parameters."""

    def __init__(self, f, h, x, lyapunov, tracking, sdot, name) -> None:
        n, m = h.shape
        model_syms = tuple(sorted((f.free_symbols | h.free_symbols) - set(x), key=lambda s: s.name))
        F, H = placeholders(x, n, m, f, h)
        law = composite_law(F, H, x, lyapunov=lyapunov, tracking=tracking, sdot=sdot)
        model = ModelStage(f, h, x, F, H, prefix="M_")
        exprs = [model.unstage(e) for e in list(law["outputs"]) + list(law["rates"])]
        # Last: the product of the rows' norms of a h, the scale of det(a h)
        # (Hadamard's bound), for a scale-free singularity test.
        exprs.append(hadamard_bound(sm.Matrix(m, n, law["symbols"]["a"]) * model.H))
        targets = tuple(sm.Symbol(f"L_{i}", real=True) for i in range(len(exprs)))
        # Placeholders that are plain symbols (entries constant in x) are
        # signals of the model stage, not arguments.
        staged = set(model.signals)
        self.args = tuple(a for a in law["args"] if a not in staged) + model_syms
        program = Program(
            f"{name}_law",
            sm.Symbol("t", real=True),
            (),
            self.args,
            (model.stage, Stage("composite law (8), (9)-(21)", targets, tuple(exprs))),
            targets,
        )
        self._fn = python_function(program, cache_dir())
        self._size = len(exprs)
        self.sizes = (n, m)
        self.symbols = {
            **{k: tuple(s for s in v if s not in staged) for k, v in law["symbols"].items()},
            "model": model_syms,
        }
        self.h = h

    def scalar(self, *values) -> list:
        out = [0.0] * self._size
        status = self._fn(0.0, (), values, out)
        if status >= FIRST_STAGE_CODE:
            raise ZeroDivisionError("composite law")
        return out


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


@lru_cache(maxsize=32)
def _generated_law(f, h, x, lyapunov, tracking, sdot, name):
    staged = _StagedLaw(sm.Matrix(f), sm.Matrix(h), list(x), lyapunov, tracking, sdot, name)
    law = {"sizes": staged.sizes, "symbols": staged.symbols, "h": staged.h, "args": staged.args}
    return law, staged


#: Smallest |det(a h)| accepted while simulating, relative to the product of
#: the norms of the rows of ``a h`` (its largest possible value).
SINGULAR_RATIO = 1e-12
#: Largest condition number of ``a h`` accepted (a scale-free test: ``a = 1e-7 I``
#: is as invertible as ``a = I``).
MAX_CONDITION = 1e12


def check_ah(a, h, prefix: str, nominal_names) -> None:
    """Refuse an ill-conditioned ``a h`` (eq (20) inverts it), naming the
    cause: the matrix ``{prefix}_a`` or the nominal model's ``h``."""
    h = np.asarray(h, dtype=float)
    a = np.asarray(a, dtype=float)
    cond = np.linalg.cond(a @ h)
    if np.isfinite(cond) and cond < MAX_CONDITION:
        return
    cond_h = np.linalg.cond(h)
    if not (np.isfinite(cond_h) and cond_h < MAX_CONDITION):
        raise ValueError(
            f"the nominal model's input matrix h = {h.tolist()} is singular (condition "
            f"number {cond_h:.3g} >= {MAX_CONDITION:g}); check {', '.join(sorted(nominal_names))}"
        )
    raise ValueError(
        f"{prefix}_a = {a.tolist()} is invalid: a h is singular (condition number "
        f"{cond:.3g} >= {MAX_CONDITION:g}); eq (20) needs a h invertible"
    )


def _check_invertible(law, values: Mapping, prefix: str, nominal_prefix: str, x) -> None:
    """:func:`check_ah` where ``h`` does not depend on the state (else it is
    checked at run time)."""
    h_syms = {s_: values[f"{nominal_prefix}_{s_.name}"] for s_ in law["symbols"]["model"]}
    h_num = law["h"].xreplace(h_syms)
    if h_num.free_symbols:
        return
    names = [f"{nominal_prefix}_{s_.name}" for s_ in law["symbols"]["model"]]
    check_ah(values[f"{prefix}_a"], np.array(h_num.tolist(), dtype=float), prefix, names)


def composite_controller(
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
    params: dict | None = None,
    prefix: str = "oasmc",
    nominal_prefix: str = "nominal",
    name: str = "oasmc",
) -> ct.NonlinearIOSystem:
    """Composite CLF (Sontag) + NTSMC controller for ``x' = f(x) + h(x) u``.

    Parameters
    ----------
    f, h : Matrix
        Nominal drift (n) and input matrix (n x m), SymPy, in the symbols ``x``
        and the nominal parameters.
    x : sequence of Symbol
        The state symbols.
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
    params : dict, optional
        Overrides of the design parameters (:func:`composite_parameters`).
    prefix, nominal_prefix, name : str

    Returns
    -------
    NonlinearIOSystem
        Inputs: ``x_names``, then ``{x}_d``, ``{x}_d_dot`` and (``sdot="measured"``)
        ``{x}_dot``. States: ``z_{x}`` (the integral of the nominal rate,
        start it at the initial state so that ``s(0) = 0``), ``u2_{u}``,
        ``mu`` (start at ``sigma``), and ``w_{i}`` for the filter. Outputs: the
        actuator outputs, ``u1_{u}``, ``u2_{u}``, ``s_{i}``, ``sdot_{i}``,
        ``I_{i}``, ``mu``.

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
    if tracking not in TRACKING_MODES:
        raise ValueError(f"tracking = {tracking!r} is invalid: allowed values are {TRACKING_MODES}")
    if sdot not in SDOT_MODES:
        raise ValueError(f"sdot = {sdot!r} is invalid: allowed values are {SDOT_MODES}")
    x = safe_symbols(x, name="x")
    known = symbol_map(x, [k for k in (nominal or {}) if isinstance(k, sm.Symbol)])
    f = sm.ImmutableMatrix(safe_matrix(f, name="f", symbols=known))
    h = sm.ImmutableMatrix(safe_matrix(h, name="h", symbols=known))
    law, generated = _generated_law(f, h, x, lyapunov, tracking, sdot, name)
    n, m = law["sizes"]
    x_names, u_names = list(x_names), list(u_names)
    if len(x_names) != n or len(u_names) != m:
        raise ValueError(f"x_names needs {n} names and u_names {m}, got {x_names}, {u_names}")
    nominal = dict(nominal or {})
    model_syms = law["symbols"]["model"]
    missing = [s.name for s in model_syms if s not in nominal]
    if missing:
        raise ValueError(f"nominal: give a value for every model parameter; missing {missing}")
    out_mat = np.eye(m) if output_matrix is None else np.asarray(output_matrix, dtype=float)
    if out_mat.ndim != 2 or out_mat.shape[1] != m:
        raise ValueError(f"output_matrix must have {m} columns, got shape {out_mat.shape}")
    out_names = list(output_names) if output_names is not None else [f"{u}_cmd" for u in u_names]
    if len(out_names) != out_mat.shape[0]:
        raise ValueError(f"output_names needs {out_mat.shape[0]} names, got {out_names}")

    design = composite_parameters(n, m, prefix)
    model_params = ParamSet(
        nominal_prefix,
        [
            PHYSICAL[s.name]
            if s.name in PHYSICAL and float(PHYSICAL[s.name].default) == float(nominal[s])
            else Param(s.name, float(nominal[s]), "", f"nominal value of {s.name}", "real")
            for s in model_syms
        ],
    )
    params = dict(params or {})
    nominal_overrides = {
        k: params.pop(k) for k in list(params) if k.startswith(nominal_prefix + "_")
    }
    defaults = {**design.defaults(params), **model_params.defaults(nominal_overrides)}
    _check_design(prefix, design.resolver()(defaults))
    _check_invertible(law, defaults, prefix, nominal_prefix, x)

    fn = generated.scalar
    n_out = 5 * m + 1
    design_resolve, model_resolve = design.resolver(), model_params.resolver()
    design_names = (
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

    def law_arguments(params):
        p = design_resolve(params)
        _check_design(prefix, p)
        mp = model_resolve(params)
        return (
            *(float(p[k]) for k in design_names),
            *p["Q"].ravel().tolist(),
            *p["R"].ravel().tolist(),
            *p["a"].ravel().tolist(),
            *(mp[s.name] for s in model_syms),
        )

    tail = by_params(law_arguments)
    last = LastCall()

    def evaluate(time, xs, us, params):
        key = (*xs, *us)
        hit = last.get(key, params)
        if hit is not None:
            return hit
        try:
            out = fn(*us, *xs, *tail(params))
        except ZeroDivisionError:
            raise SimulationError(
                f"{name}: division by zero in the composite law ({prefix}_a h(x) singular?)",
                time=float(time),
                signal=f"u2 of {name}",
            ) from None
        if not abs(out[5 * m]) > SINGULAR_RATIO * out[-1]:
            raise SimulationError(
                f"{name}: a h(x) is singular (det = {out[5 * m]:.3g}); eq (20) needs it invertible",
                time=float(time),
                signal=f"u2 of {name}",
            )
        return last.put(key, params, out)

    def output(time, xstate, u, params):
        xs, us = xstate.tolist(), u.tolist()
        out = evaluate(time, xs, us, params)
        u_total = out[m : 2 * m]
        act = (out_mat @ np.asarray(u_total)).tolist() if output_matrix is not None else u_total
        u2 = xs[n : n + m]
        return [*act, *out[:m], *u2, *out[2 * m : 5 * m], xs[n + m]]

    def rates(time, xstate, u, params):
        return evaluate(time, xstate.tolist(), u.tolist(), params)[n_out:-1]

    s_names = x_names if m == n else [str(i + 1) for i in range(m)]
    inputs = (
        x_names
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
    outputs = (
        out_names
        + [f"u1_{u}" for u in u_names]
        + [f"u2_{u}" for u in u_names]
        + [f"s_{v}" for v in s_names]
        + [f"sdot_{v}" for v in s_names]
        + [f"I_{v}" for v in s_names]
        + ["mu"]
    )
    sys = ct.nlsys(
        rates,
        output,
        inputs=inputs,
        outputs=outputs,
        states=states,
        name=name,
        params=defaults,
    )
    sys.law = _LazyLaw(
        lambda: composite_law(f, h, x, lyapunov=lyapunov, tracking=tracking, sdot=sdot)
    )
    # The actuator outputs do not depend on the measured acceleration (only
    # s', I do): lets a sorted interconnection evaluate this block first.
    sys.weak_inputs = tuple(f"{v}_dot" for v in x_names) if sdot == "measured" else ()
    return sys


def wmr_oasmc(
    params: dict | None = None,
    *,
    variant: WMRVariant = WMRVariant(),
    tracking: str = "feedforward",
    sdot: str = "measured",
    name: str = "oasmc",
) -> ct.NonlinearIOSystem:
    """The paper's dynamic controller (OASMC) for the robot, Section 3.2.2.

    The nominal model is eqs (64)–(67), generated from the Gibbs–Appell model of
    ``variant`` (the paper's robot by default) with the Table 2 values under
    the keys ``nominal_*``; ``u = (U1, U2) = (tau_R + tau_L, tau_R - tau_L)``.

    Parameters
    ----------
    params : dict, optional
        Design overrides (``oasmc_*``, eq (70) defaults; ``R = 10 I``,
        ``Q = I``, ``a = I``) and nominal-model overrides (``nominal_*``).
    variant : WMRVariant, optional
        The robot the controller *believes* in.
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
    f, h, x = velocity_dynamics(wmr_model(variant))
    model_syms = sorted((f.free_symbols | h.free_symbols) - set(x), key=lambda s: s.name)
    nominal = {s: PHYSICAL[s.name].default for s in model_syms}
    return composite_controller(
        f,
        h,
        x,
        x_names=["v", "psidot"],
        u_names=["U1", "U2"],
        nominal=nominal,
        output_matrix=WMR_ALLOCATION,
        output_names=["tau_R_cmd", "tau_L_cmd"],
        tracking=tracking,
        sdot=sdot,
        params=params,
        prefix="oasmc",
        name=name,
    )
