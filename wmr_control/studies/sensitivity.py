"""How the paper's open points move Table 3 (``wmr-control sensitivity``).

Each :class:`Variant` changes one open choice from its documented default
(``docs/design.md``); :func:`sensitivity` runs every variant on both scenarios
and both controllers (or the one it concerns) and reports each Table 3 entry
and its change from the defaults.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from wmr_control.blocks.metrics import METRIC_NAMES
from wmr_control.core.parameters import check_scalar
from wmr_control.core.signals import metric_label
from wmr_control.loop.simulate import run_scenario
from wmr_control.studies.rates import peak_torque
from wmr_control.studies.reproduce import RUNS

__all__ = [
    "pi_wheel_speeds",
    "pd_wheel_speeds",
    "baseline_run",
    "controller_comparison",
    "BASELINE_GAINS",
    "Variant",
    "VARIANTS",
    "SONTAG_STEP",
    "SGN_STEP",
    "sensitivity",
    "sensitivity_text",
    "step_convergence",
    "gain0_sweep",
]

#: Fixed RK4 steps (s) of the switching rows, from :func:`step_convergence`
#: (halving the step changes no Table 3 entry by 1 % or more; docs/design.md).
SONTAG_STEP = 6.25e-5
SGN_STEP = 5e-4


def _rhs_budget(t_final: float, step: float) -> int:
    """Right-hand-side calls of a fixed-step RK4 run, with room to spare."""
    return int(4.5 * t_final / step) + 10_000


def _change(metrics: Mapping, ref: Mapping) -> dict:
    """The relative change of each Table 3 entry from ``ref``'s."""
    return {k: metrics[k] / ref[k] - 1.0 for k in METRIC_NAMES}


def _check_positive(key: str, value, *, strict: bool = True) -> None:
    """Refuse a bool, a non-number, NaN, inf, or a value not > 0 (``strict``)
    or not >= 0, naming it."""
    number = check_scalar(key, value)
    if not (number > 0 or (number == 0 and not strict)):
        allowed = "> 0" if strict else ">= 0"
        raise ValueError(f"{key} = {value!r} is invalid: must be finite and {allowed}")


@dataclass(frozen=True)
class Variant:
    """One alternative to a default choice.

    Attributes
    ----------
    name : str
    open_point : str
        Which open point of ``docs/equations.md`` it concerns.
    options : dict
        Keyword arguments of :func:`run_scenario` (``tracking``, ``sdot``, ``s0`` …).
    params : dict
        Parameter overrides.
    controllers : tuple of str
        The controllers it applies to.
    """

    name: str
    open_point: str
    options: dict = field(default_factory=dict)
    params: dict = field(default_factory=dict)
    controllers: tuple = ("oasmc", "asmc")


def _nominal_inverse_a() -> list:
    from symbolic.wmr_model import velocity_dynamics, wmr_model
    from wmr_control.blocks.plant import PHYSICAL

    _, h, _ = velocity_dynamics(wmr_model())
    values = {s: PHYSICAL[s.name].default for s in h.free_symbols}
    return np.linalg.inv(np.array(h.xreplace(values), dtype=float)).tolist()


VARIANTS = (
    Variant("defaults", "-"),
    Variant(
        "tracking=sontag",
        "CLF law for a moving x_d",
        {
            "tracking": "sontag",
            "method": "rk4",
            "fixed_step": SONTAG_STEP,
            "max_rhs_calls": _rhs_budget(20.0, SONTAG_STEP),
        },
        controllers=("oasmc",),
    ),
    Variant("sdot=filter", "how s' is obtained", {"sdot": "filter"}, controllers=("oasmc",)),
    Variant("xd_dot=0", "how x_d' is obtained", params={"kin_derivative": "none"}),
    Variant("s0=paper", "s(0) of eq (9)", {"s0": "paper"}, controllers=("oasmc",)),
    Variant("a=h^-1", "the matrix a", params={"oasmc_a": None}, controllers=("oasmc",)),
    Variant(
        "phi x0.2",
        "boundary-layer widths",
        params={"kin_phi": 0.01, "oasmc_phi": 0.01, "asmc_phi": 0.01},
    ),
    Variant(
        "phi x4",
        "boundary-layer widths",
        params={"kin_phi": 0.2, "oasmc_phi": 0.2, "asmc_phi": 0.2},
    ),
    Variant(
        "kinematic sat linear",
        "sgn vs sat in the kinematic law",
        params={"kin_saturation": "linear"},
    ),
    Variant("gain0=1", "initial adaptive gains", {"gain0": 1.0}),
    Variant("gain0=5", "initial adaptive gains", {"gain0": 5.0}),
    Variant(
        "(21) sgn-like",
        "sgn vs sat in the adaptive law",
        params={"kin_width": 1e-3, "oasmc_width": 1e-3, "asmc_width": 1e-3},
    ),
    Variant(
        "ASMC sgn",
        "sgn vs sat in the ASMC",
        {"switching": "sgn", "method": "rk4", "fixed_step": SGN_STEP},
        controllers=("asmc",),
    ),
    Variant(
        "friction=force",
        "friction as force or wheel torque",
        params={"plant_friction_mode": "force"},
    ),
    Variant("solver RK45", "solver", {"method": "RK45"}),
    Variant("rtol x0.1", "solver tolerance", {"rtol": 1e-6, "atol": 1e-8}),
    Variant("uncertainty -25%", "sign of the 25% change", params={"plant_uncertainty_scale": 0.75}),
    Variant("t_f=15", "final time", {"t_final": 15.0}),
    Variant("t_f=30", "final time", {"t_final": 30.0}),
)


def _params_for(variant: Variant) -> dict:
    params = dict(variant.params)
    if "oasmc_a" in params and params["oasmc_a"] is None:
        params["oasmc_a"] = _nominal_inverse_a()
    return params


def sensitivity(
    variants: Sequence[Variant] = VARIANTS,
    *,
    scenarios: Sequence[str] = ("sim1", "sim2"),
    controllers: Sequence[str] = ("oasmc", "asmc"),
    progress: Callable[[str], None] | None = None,
    compiled: bool | str = True,
) -> list[dict]:
    """Run every variant; rows ``{variant, open_point, scenario, controller, metrics, change}``.

    ``change`` is the relative change of each Table 3 entry from the defaults'
    (the first variant must be ``"defaults"``). ``compiled`` as for
    :func:`wmr_control.loop.simulate.run_scenario`: by default every loop runs as
    machine code (compiled once per machine and loop, then loaded from the
    disk cache), which the fine fixed steps of the switching rows need.
    ``scenarios`` and ``controllers`` restrict the runs (a variant of a
    controller not chosen is skipped).
    """
    rows: list[dict] = []
    base: dict = {}
    for variant, scenario, controller in _runs(variants, scenarios, controllers):
        res = run_scenario(
            scenario,
            controller,
            params=_params_for(variant),
            compiled=compiled,
            **variant.options,
        )
        metrics = res.metrics
        if variant.name == "defaults":
            base[(scenario, controller)] = metrics
        ref = base.get((scenario, controller))
        rows.append(
            {
                "variant": variant.name,
                "open_point": variant.open_point,
                "scenario": scenario,
                "controller": controller,
                "metrics": metrics,
                "change": _change(metrics, ref) if ref else None,
                "wall_time_s": res.wall_time,
                "rhs_calls": res.rhs_calls,
            }
        )
        if progress is not None:
            progress(f"{variant.name}: {scenario} {controller}")
    return rows


def _runs(variants, scenarios, controllers):
    """``(variant, scenario, controller)`` of every run of :func:`sensitivity`."""
    for v in variants:
        for s, c in RUNS:
            if s in scenarios and c in v.controllers and c in controllers:
                yield v, s, c


def count_runs(
    variants: Sequence[Variant] = VARIANTS,
    scenarios: Sequence[str] = ("sim1", "sim2"),
    controllers: Sequence[str] = ("oasmc", "asmc"),
) -> int:
    """How many simulations :func:`sensitivity` will run."""
    return sum(1 for _ in _runs(variants, scenarios, controllers))


def sensitivity_text(rows: Sequence[Mapping]) -> str:
    """The sensitivity table: each entry and its change from the defaults."""
    head = f"{'variant':<22}{'open point':<36}{'run':<12}" + "".join(
        f"{metric_label(k, 'short'):>18}" for k in METRIC_NAMES
    )
    lines = [head, "-" * len(head)]
    for row in rows:
        cells = ""
        for k in METRIC_NAMES:
            value = row["metrics"][k]
            change = row["change"]
            txt = (
                f"{value:.4g}"
                if not change or row["variant"] == "defaults"
                else (f"{value:.4g} ({100 * change[k]:+.0f}%)")
            )
            cells += f"{txt:>18}"
        lines.append(
            f"{row['variant']:<22}{row['open_point'][:35]:<36}"
            f"{row['scenario'] + ' ' + row['controller']:<12}{cells}"
        )
    return "\n".join(lines)


#: The switching laws whose fixed RK4 step :func:`step_convergence` checks.
SWITCHING_CASES = (
    ("sim1", "oasmc", {"tracking": "sontag"}),
    ("sim2", "oasmc", {"tracking": "sontag"}),
    ("sim1", "asmc", {"switching": "sgn"}),
    ("sim2", "asmc", {"switching": "sgn"}),
)


def step_convergence(
    cases: Sequence[tuple] = SWITCHING_CASES,
    *,
    first_step: float = 1e-3,
    smallest_step: float = 1e-5,
    tol: float = 0.01,
    t_final: float = 20.0,
    progress: Callable[[str], None] | None = None,
) -> list[dict]:
    """Halve the fixed RK4 step of each switching law until Table 3 settles.

    For each ``(scenario, controller, options)`` the step starts at
    ``first_step`` and is halved until every Table 3 entry changes by less
    than ``tol`` (relative) from the previous step; outputs at ``dt = 0.01 s``
    (every step divides it).

    Parameters
    ----------
    cases : sequence of (str, str, dict)
        Scenario, controller and options of :func:`run_scenario`.
    first_step : float
        The first step (s), > 0, dividing the output step 0.01 s (so do its
        halvings); 1 ms is the setting of such papers.
    smallest_step : float
        Stop (unconverged) below this step (s).
    tol : float
        Relative change accepted, in (0, 1).
    t_final : float
        Final time (s).
    progress : callable, optional
        Called with a label after each run.

    Returns
    -------
    list of dict
        One row per run: ``scenario, controller, options, step, metrics,
        change`` (largest relative change from the previous step, None for
        the first), ``converged`` (this step's change < tol) and ``wall_time_s``.
    """
    for key, value in (("first_step", first_step), ("smallest_step", smallest_step)):
        if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
            raise ValueError(f"{key} = {value!r} is invalid: must be a finite number > 0 (s)")
    if not (isinstance(tol, (int, float)) and 0 < tol < 1):
        raise ValueError(f"tol = {tol!r} is invalid: must be in (0, 1)")
    rows: list[dict] = []
    for scenario, controller, options in cases:
        step, previous = first_step, None
        while step >= smallest_step:
            res = run_scenario(
                scenario,
                controller,
                t_final=t_final,
                dt=0.01,
                method="rk4",
                fixed_step=step,
                max_rhs_calls=_rhs_budget(t_final, step),
                compiled=True,
                **options,
            )
            metrics = res.metrics
            change = (
                None if previous is None else max(map(abs, _change(metrics, previous).values()))
            )
            rows.append(
                {
                    "scenario": scenario,
                    "controller": controller,
                    "options": dict(options),
                    "step": step,
                    "metrics": metrics,
                    "change": change,
                    "converged": change is not None and change < tol,
                    "wall_time_s": res.wall_time,
                }
            )
            if progress is not None:
                progress(f"{scenario} {controller} {options} step {step:g}")
            if change is not None and change < tol:
                break
            previous, step = metrics, step / 2
    return rows


def gain0_sweep(
    gains: Sequence[float] = (0.8, 1.0, 2.0, 3.0, 5.0),
    *,
    runs: Sequence[tuple] = RUNS,
    t_final: float | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[dict]:
    """Table 3 for each initial value of the adaptive gains (``run_scenario(gain0=g)``).

    Parameters
    ----------
    gains : sequence of float
        Initial values (> 0) of every adaptive gain (K1, K2, mu, K_v,
        K_psidot); 0.8 is the default (the floor sigma).
    runs : sequence of (str, str)
        ``(scenario, controller)`` pairs; the paper's four by default.
    t_final : float, optional
        Final time (s); the scenario's (20 s) by default.
    progress : callable, optional
        Called with a label after each run.

    Returns
    -------
    list of dict
        ``{gain0, scenario, controller, metrics, change}``, ``change``
        relative to the first gain's run.
    """
    for g in gains:
        if not (isinstance(g, (int, float)) and np.isfinite(g) and g > 0):
            raise ValueError(f"gains: {g!r} is invalid: every gain must be a finite number > 0")
    rows: list[dict] = []
    base: dict = {}
    for g in gains:
        for scenario, controller in runs:
            metrics = run_scenario(scenario, controller, gain0=float(g), t_final=t_final).metrics
            ref = base.setdefault((scenario, controller), metrics)
            rows.append(
                {
                    "gain0": float(g),
                    "scenario": scenario,
                    "controller": controller,
                    "metrics": metrics,
                    "change": _change(metrics, ref),
                }
            )
            if progress is not None:
                progress(f"gain0={g}: {scenario} {controller}")
    return rows


# -- Is the OASMC a good controller? Plain baselines on the wheel speeds ------------------------

#: Inputs and outputs of a dynamic controller of the closed loop (Fig. 5).
BASELINE_INPUTS = ("v", "psidot", "v_d", "psidot_d")
BASELINE_OUTPUTS = ("tau_R_cmd", "tau_L_cmd")


def _wheel_speeds(v, psidot, d: float, r: float):
    """Right and left wheel speeds (rad/s) of the body velocities."""
    return (v + d * psidot) / r, (v - d * psidot) / r


def _wheel_errors(u, d: float, r: float) -> np.ndarray:
    """Desired minus measured wheel speeds (rad/s) of the inputs
    ``v, psidot, v_d, psidot_d``."""
    return np.array(_wheel_speeds(u[2], u[3], d, r)) - _wheel_speeds(u[0], u[1], d, r)


def pi_wheel_speeds(kp: float = 0.25, ki: float = 1.25, *, d=0.145, r=0.08, name="pi"):
    """A PI controller on each wheel's speed, as a plain ``control.nlsys``.

    ``tau = kp e + ki * integral(e)``, with ``e`` the wheel's desired speed
    (of ``v_d, psidot_d``) minus its speed (of ``v, psidot``), in rad/s; the
    states are the two integrals. No model, no adaptation, no switching: a
    baseline for the OASMC and the ASMC (``closed_loop("sim1", controller=...)``).

    Parameters
    ----------
    kp : float
        Proportional gain (N m s/rad), > 0.
    ki : float
        Integral gain (N m/rad), >= 0.
    d, r : float
        Half track and wheel radius (m) of the nominal robot (Table 2).
    name : str

    Returns
    -------
    control.NonlinearIOSystem
        Inputs ``v, psidot, v_d, psidot_d``; outputs ``tau_R_cmd, tau_L_cmd``.
    """
    import control as ct

    _check_positive("kp", kp)
    _check_positive("ki", ki, strict=False)

    return ct.nlsys(
        lambda t, x, u, p: _wheel_errors(u, d, r),
        lambda t, x, u, p: kp * _wheel_errors(u, d, r) + ki * np.asarray(x),
        inputs=list(BASELINE_INPUTS),
        outputs=list(BASELINE_OUTPUTS),
        states=["int_eR", "int_eL"],
        name=name,
    )


def pd_wheel_speeds(
    kp: float = 0.5, kd: float = 0.025, tf: float = 0.02, *, d=0.145, r=0.08, name="pd"
):
    """A PD controller on each wheel's speed, as a plain ``control.nlsys``.

    ``tau = kp e - kd * dw/dt`` with the derivative of the measured wheel
    speed ``w`` (not of the error: no kick when the desired speed jumps)
    through a first-order filter of time constant ``tf``; the states are the
    filtered wheel speeds (start them at the initial wheel speeds:
    :func:`baseline_run` does).

    Parameters
    ----------
    kp : float
        Proportional gain (N m s/rad), > 0.
    kd : float
        Derivative gain (N m s^2/rad), >= 0.
    tf : float
        Filter time constant (s), > 0.
    d, r, name
        As :func:`pi_wheel_speeds`.

    Returns
    -------
    control.NonlinearIOSystem
    """
    import control as ct

    _check_positive("kp", kp)
    _check_positive("kd", kd, strict=False)
    _check_positive("tf", tf)

    def speeds(u):
        return np.array(_wheel_speeds(u[0], u[1], d, r))

    def out(t, x, u, p):
        return kp * _wheel_errors(u, d, r) - kd * (speeds(u) - np.asarray(x)) / tf

    return ct.nlsys(
        lambda t, x, u, p: (speeds(u) - np.asarray(x)) / tf,
        out,
        inputs=list(BASELINE_INPUTS),
        outputs=list(BASELINE_OUTPUTS),
        states=["w_R_f", "w_L_f"],
        name=name,
    )


def baseline_run(scenario: str, block, t_final: float | None = None):
    """Run ``scenario`` with a dynamic controller block (the PI or PD above, or
    any ``nlsys`` with those inputs and outputs): ``closed_loop(scenario,
    controller=block)``, then :func:`wmr_control.loop.simulate.simulate` with
    the scenario's events. A PD's filter states start at the initial wheel
    speeds."""
    from wmr_control.loop.closed_loop import closed_loop, initial_state
    from wmr_control.loop.scenarios import SCENARIOS
    from wmr_control.loop.simulate import simulate

    sc = SCENARIOS[scenario]
    loop = closed_loop(scenario, controller=block)
    x0 = np.array(initial_state(loop, sc.plant_state), dtype=float)
    v0, w0 = sc.plant_state[3], sc.plant_state[4]
    start = dict(zip(("w_R_f", "w_L_f"), _wheel_speeds(v0, w0, 0.145, 0.08)))
    for key, value in start.items():
        label = f"{block.name}_{key}"
        if label in loop.state_labels:
            x0[loop.state_labels.index(label)] = value
    t_final = sc.t_final if t_final is None else t_final
    return simulate(
        loop,
        x0,
        t_final,
        params=sc.params,
        settings={"scenario": scenario, "controller": block.name},
    )


#: The baselines' gains in the comparison of docs/design.md ("Is the OASMC a
#: good controller?"): the PI's peak torque is about the OASMC's.
BASELINE_GAINS = {"pi": {"kp": 0.25, "ki": 1.25}, "pd": {"kp": 0.5, "kd": 0.025}}
#: Gain sweeps of the effort-against-tracking figure (the first is the table's).
BASELINE_SWEEPS = {
    "pi": [{"kp": k, "ki": 5.0 * k} for k in (0.25, 0.5, 1.0, 2.0)],
    "pd": [{"kp": k, "kd": 0.05 * k} for k in (0.5, 1.0, 2.0, 4.0)],
}
#: Initial adaptive gains swept for the OASMC and the ASMC in that figure.
GAIN0_SWEEP = (0.8, 1.0, 2.0, 3.0, 5.0)


def controller_comparison(
    scenarios: Sequence[str] = ("sim1", "sim2"),
    sweeps: Mapping | None = None,
    gain0s: Sequence[float] = GAIN0_SWEEP,
    progress: Callable[[str], None] | None = None,
) -> list[dict]:
    """The OASMC and the ASMC (over their initial gains) beside the PI and PD
    baselines (over their gains): rows ``{scenario, controller, setting,
    metrics, effort, errors, peak_torque}``.

    ``effort`` is ``int_tauR_sq + int_tauL_sq``, ``errors`` is
    ``int_q1_sq + int_q2_sq + int_q3_sq`` and ``peak_torque`` the largest
    ``|tau|`` (N m). The first setting of each controller is the table's
    (``gain0`` = sigma = 0.8 for the OASMC and ASMC, :data:`BASELINE_GAINS`).
    """
    sweeps = BASELINE_SWEEPS if sweeps is None else sweeps
    rows = []

    def add(scenario, controller, setting, res):
        m = res.metrics
        rows.append(
            {
                "scenario": scenario,
                "controller": controller,
                "setting": setting,
                "metrics": m,
                "effort": m["int_tauR_sq"] + m["int_tauL_sq"],
                "errors": m["int_q1_sq"] + m["int_q2_sq"] + m["int_q3_sq"],
                "peak_torque": peak_torque(res),
            }
        )
        if progress is not None:
            progress(f"{scenario} {controller} {setting}")

    for scenario in scenarios:
        for controller in ("oasmc", "asmc"):
            for g in gain0s:
                res = run_scenario(scenario, controller, gain0=g, compiled=True)
                add(scenario, controller, {"gain0": g}, res)
        for kind, make in (("pi", pi_wheel_speeds), ("pd", pd_wheel_speeds)):
            settings = [BASELINE_GAINS[kind]] + [
                s for s in sweeps.get(kind, ()) if s != BASELINE_GAINS[kind]
            ]
            for setting in settings:
                add(scenario, kind, dict(setting), baseline_run(scenario, make(**setting)))
    return rows
