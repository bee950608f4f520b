"""The whole closed loop of Fig. 5 as one generated function.

:func:`fused_loop` composes the same SymPy expressions that the blocks use —
the reference (71), the posture error (47)–(48) and kinematic law (57)–(60)
with its gains (21), the OASMC (1)–(21) or the ASMC, the actuator saturation,
the Gibbs–Appell plant (43)–(46) with the uncertainty and friction events, and
the Table 3 integrals — into one straight-line program
(:mod:`symbolic.program`), and wraps it as a single
``control.NonlinearIOSystem`` built with python-control's public API
(``control.nlsys``). It has the same state labels, output labels and
``params`` keys as the block loop of :func:`wmr_control.loop.closed_loop.closed_loop`,
so anything written for one runs on the other; it is picklable (the generated
source travels with it and is compiled again, or loaded from the disk cache,
on the other side); its guards raise :class:`SimulationError` with the time
and the signal.

How it is made (see also ``docs/performance.md``):

- the dynamic controller's nominal model enters its law through placeholder
  functions ``F_i(x)``, ``H_ij(x)`` whose values and derivatives are computed
  in a stage of their own, so the law's size does not grow with the robot
  model (a variant robot's controller builds in seconds);
- the controller is split where the loop requires it: the torques do not
  depend on the measured accelerations, which the plant computes from the
  torques, so the program is reference → kinematic → controller torques →
  actuator → plant → controller rates → integrals;
- the discrete options (``kin_saturation``, ``kin_derivative``,
  ``plant_friction_mode``) select one of several generated programs, built
  when first used.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from functools import cache
from pathlib import Path

import control as ct
import numpy as np
import sympy as sm

from symbolic.actuator import saturation
from symbolic.asmc_law import SWITCHING_MODES, asmc_law
from symbolic.composite_law import SDOT_MODES, TRACKING_MODES, composite_law
from symbolic.functions import hadamard_bound
from symbolic.kinematic_smc import kinematic_law
from symbolic.program import (
    FIRST_STAGE_CODE,
    Guard,
    Program,
    Stage,
    import_source,
    program_source,
    source_digest,
    write_atomically,
)
from symbolic.reference import REFERENCE_SIGNALS, reference_expressions
from symbolic.staging import ModelStage, placeholders, replace_symbols
from symbolic.wmr_model import (
    WMRVariant,
    friction_law,
    torque_allocation,
    velocity_dynamics,
    wmr_model,
)
from wmr_control.blocks.actuator import ACTUATOR_PARAMS
from wmr_control.blocks.asmc import ASMC_PARAMS
from wmr_control.blocks.composite import composite_parameters
from wmr_control.blocks.kinematic import KINEMATIC_OUTPUTS, KINEMATIC_PARAMS
from wmr_control.blocks.metrics import METRIC_NAMES, METRIC_SIGNALS
from wmr_control.blocks.plant import (
    ACCELERATION_NAMES,
    MASS_PROPERTIES,
    PHYSICAL,
    SCENARIO_PARAMS,
    STATE_NAMES,
)
from wmr_control.blocks.reference import PATHS, reference_generator
from wmr_control.core.errors import SimulationError
from wmr_control.core.parameters import ParamSet
from wmr_control.engine.cache import cache_dir
from wmr_control.loop.scenarios import SCENARIOS

__all__ = ["FusedLoop", "fused_loop", "cache_dir", "LoopDefinition"]

#: Discrete parameters that select the generated program.
CHOICE_KEYS = ("kin_saturation", "kin_derivative", "plant_friction_mode")
#: Smallest reference speed (m/s) accepted while simulating (as the block's).
MIN_SPEED = 1e-6
#: Relative floor of |det(a h)| against the product of its row norms.
SINGULAR_RATIO = 1e-12


# --------------------------------------------------------------------------
# Symbols and parameters
# --------------------------------------------------------------------------


def _sym(name: str) -> sm.Symbol:
    return sm.Symbol(name, real=True)


class _ParamVector:
    """The loop's numeric parameters as a flat vector of symbols.

    Scalars take one slot, matrices one slot per entry (row by row).
    """

    def __init__(self) -> None:
        self.slots: list[tuple[str, tuple | None]] = []
        self.symbols: list[sm.Symbol] = []
        self.index: dict = {}

    def scalar(self, key: str) -> sm.Symbol:
        if key not in self.index:
            sym = _sym(f"P_{key}")
            self.index[key] = sym
            self.slots.append((key, None))
            self.symbols.append(sym)
        return self.index[key]

    def matrix(self, key: str, rows: int, cols: int) -> sm.Matrix:
        if key not in self.index:
            entries = []
            for i in range(rows):
                for j in range(cols):
                    sym = _sym(f"P_{key}_{i}{j}")
                    self.slots.append((key, (i, j)))
                    self.symbols.append(sym)
                    entries.append(sym)
            self.index[key] = sm.Matrix(rows, cols, entries)
        return self.index[key]


# --------------------------------------------------------------------------
# The loop's definition: everything needed to generate its programs
# --------------------------------------------------------------------------


class LoopDefinition:
    """The symbolic closed loop for one path, controller and robot pair.

    Holds the state and output labels, the parameter sets and defaults, and
    builds the generated programs (:meth:`programs`) per choice of the
    discrete options. Built by :func:`fused_loop`; cached per arguments.
    """

    def __init__(
        self,
        path,
        controller: str,
        plant_variant: WMRVariant,
        controller_variant: WMRVariant,
        tracking: str,
        sdot: str,
        switching: str,
    ) -> None:
        self.path = path
        self.controller = controller
        self.plant_variant = plant_variant
        self.controller_variant = controller_variant
        self.tracking, self.sdot, self.switching = tracking, sdot, switching
        self.t = sm.Symbol("t", real=True)
        self.params = _ParamVector()
        self.key = (path, controller, plant_variant, controller_variant, tracking, sdot, switching)
        self.meta = _definition_meta(self)
        self.param_sets = self._param_sets()
        self._labels()

    # -- parameters --------------------------------------------------------

    def _param_sets(self) -> list[ParamSet]:
        sets = [KINEMATIC_PARAMS]
        if self.controller == "oasmc":
            sets.append(composite_parameters(2, 2, "oasmc"))
        else:
            sets.append(ASMC_PARAMS)
        nominal = ParamSet("nominal", [PHYSICAL[n] for n in self.meta["nominal"]])
        plant = ParamSet("plant", [PHYSICAL[n] for n in self.meta["plant"]] + list(SCENARIO_PARAMS))
        return sets + [nominal, ACTUATOR_PARAMS, plant]

    def nominal_h(self):
        """``(keys, function)``: the nominal ``h`` of eqs (64)-(67) as a function
        of the ``nominal_*`` values (``function(*values)`` gives its entries
        row by row), or ``(keys, None)`` when ``h`` depends on the state
        (checked while simulating). Generated once and kept on disk."""
        if hasattr(self, "_nominal_h"):
            return self._nominal_h
        keys = [f"nominal_{n}" for n in self.meta["nominal"]]
        stem = f"wmr_nominal_h_{_key_digest(self)}"
        path = cache_dir() / f"{stem}.py"
        if path.exists():
            module = import_source(path.read_text(), stem, cache_dir())
        else:
            f, h, xv = velocity_dynamics(wmr_model(self.controller_variant))
            syms = sorted((f.free_symbols | h.free_symbols) - set(xv), key=lambda s: s.name)
            targets = tuple(sm.Symbol(f"h_{i}", real=True) for i in range(len(h)))
            depends = bool(h.free_symbols & set(xv))
            program = Program(
                "nominal_h",
                self.t,
                tuple(xv) if depends else (),
                tuple(syms),
                (Stage("nominal h", targets, tuple(h)),),
                targets,
            )
            source = program_source(program) + f"\nDEPENDS_ON_STATE = {depends!r}\n"
            module = import_source(source, stem, cache_dir())
        fn = None
        if not module.DEPENDS_ON_STATE:

            def fn(*values, _f=module.nominal_h):
                out = [0.0] * 4
                _f(0.0, (), values, out)
                return out

        self._nominal_h = (keys, fn)
        return self._nominal_h

    def defaults(self) -> dict:
        out: dict = {}
        for pset in self.param_sets:
            out.update(pset.defaults())
        return out

    # -- labels --------------------------------------------------------------

    def _labels(self) -> None:
        ctrl = self.controller
        states = ["reference_psir_int", "kinematic_K1", "kinematic_K2"]
        if ctrl == "oasmc":
            states += ["oasmc_z_v", "oasmc_z_psidot", "oasmc_u2_U1", "oasmc_u2_U2", "oasmc_mu"]
            if self.sdot == "filter":
                states += ["oasmc_w_v", "oasmc_w_psidot"]
            dyn_out = [
                "tau_R_cmd",
                "tau_L_cmd",
                "u1_U1",
                "u1_U2",
                "u2_U1",
                "u2_U2",
                "s_v",
                "s_psidot",
                "sdot_v",
                "sdot_psidot",
                "I_v",
                "I_psidot",
                "mu",
            ]
        else:
            states += ["asmc_K_v", "asmc_K_psidot"]
            dyn_out = ["tau_R_cmd", "tau_L_cmd", "U1", "U2", "s_v", "s_psidot", "K_v", "K_psidot"]
        self.needs_accel = ctrl == "oasmc" and self.sdot == "measured"
        states += [f"wmr_{s}" for s in STATE_NAMES]
        states += [f"metrics_{m}" for m in METRIC_NAMES]
        outputs: list[str] = []
        plant_out = list(STATE_NAMES) + (list(ACCELERATION_NAMES) if self.needs_accel else [])
        for group in (
            REFERENCE_SIGNALS,
            KINEMATIC_OUTPUTS,
            dyn_out,
            ("tau_R", "tau_L"),
            plant_out,
            METRIC_NAMES,
        ):
            outputs += [o for o in group if o not in outputs]
        self.state_labels = states
        self.output_labels = outputs

    # -- the programs ------------------------------------------------------

    def programs(self, choices: tuple) -> tuple[Program, Program]:
        """The right-hand-side and output programs for one choice of the
        discrete options (:data:`CHOICE_KEYS`)."""
        saturation_mode, derivative, friction_mode = choices
        t, P = self.t, self.params
        x = {lbl: _sym(lbl) for lbl in self.state_labels}
        sig: dict[str, sm.Symbol] = {}  # signals by name
        stages: list[Stage] = []

        def signals(names):
            for n in names:
                sig[n] = _sym(f"S_{n}")
            return tuple(sig[n] for n in names)

        # Reference, eq (71).
        ref_exprs = reference_expressions(*_path_exprs(self.path))
        ref_names = ["xr", "yr", "psir_wrapped", *REFERENCE_SIGNALS[3:]]
        stages.append(
            Stage(
                "reference (71)",
                signals(ref_names),
                tuple(ref_exprs[k] for k in REFERENCE_SIGNALS),
                (
                    Guard(
                        sig["vr"] - MIN_SPEED,
                        f"reference speed vr below min_speed = {MIN_SPEED:g} m/s; "
                        "heading undefined",
                        "vr",
                    ),
                ),
            )
        )
        two_pi = 2 * sm.pi
        psir = sig["psir_wrapped"] + two_pi * sm.floor(
            (x["reference_psir_int"] - sig["psir_wrapped"]) / two_pi + sm.S.Half
        )

        # Kinematic law (57)-(60), gains (21).
        law = kinematic_law(saturation_mode)
        kin_bind = dict(
            zip(
                law["pose_args"],
                (
                    sig["xr"],
                    sig["yr"],
                    sig["psir_wrapped"],
                    *(sig[n] for n in REFERENCE_SIGNALS[3:]),
                    x["wmr_x"],
                    x["wmr_y"],
                    x["wmr_psi"],
                    x["wmr_v"],
                    x["wmr_psidot"],
                    x["kinematic_K1"],
                    x["kinematic_K2"],
                    *(
                        P.scalar(f"kin_{n}")
                        for n in ("phi", "Xi", "sigma", "varsigma", "width", "band")
                    ),
                ),
            )
        )
        kin_out = [e.xreplace(kin_bind) for e in law["pose_outputs"]]
        kin_rates = [e.xreplace(kin_bind) for e in law["pose_gain_rates"]]
        (d60,) = signals(["D60"])
        stages.append(
            Stage(
                "kinematic law (60) denominator",
                (d60,),
                (kin_out[9],),
                (
                    Guard(
                        sm.Abs(d60) - P.scalar("kin_min_denominator"),
                        "kinematic law (60): denominator 1 + vr q1/(1 + (q2 vr)^2) below "
                        "kin_min_denominator",
                        "psidot_d",
                    ),
                ),
            )
        )
        kin_names = ["q1", "q2", "q3", "v_d", "psidot_d", "v_d_dot", "psidot_d_dot", "s1", "s2"]
        exprs = list(kin_out[:9])
        if derivative == "none":
            exprs[5] = exprs[6] = sm.S.Zero
        stages.append(
            Stage(
                "kinematic law (57)-(60)",
                signals(kin_names + ["K1_rate", "K2_rate"]),
                tuple(exprs + kin_rates),
            )
        )

        # The dynamic controller's nominal model, as a stage of its own.
        f, h, xv = velocity_dynamics(wmr_model(self.controller_variant))
        n, m = 2, 2
        plant_x = {xv[0]: x["wmr_v"], xv[1]: x["wmr_psidot"]}
        model_bind = {
            s: P.scalar(f"nominal_{s.name}") for s in (f.free_symbols | h.free_symbols) - set(xv)
        }
        F, H = placeholders(xv, n, m, f, h)
        model = ModelStage(
            f, h, xv, F, H, name="nominal model (64)-(67)", bind={**model_bind, **plant_x}
        )
        stages.append(model.stage)
        H_s = list(model.H)

        def unstage(expr, bind):
            return model.unstage(expr, {**plant_x, **bind})

        allocation = torque_allocation()[0]
        if self.controller == "oasmc":
            law = composite_law(F, H, xv, tracking=self.tracking, sdot=self.sdot)
            sy = law["symbols"]
            design = ("alpha", "beta", "lambda", "delta", "Xi", "sigma", "varsigma", "width")
            design += ("band", "phi", "T_f")
            bind = dict(zip(sy["design"], (P.scalar(f"oasmc_{k}") for k in design)))
            bind.update(zip(sy["Q"], P.matrix("oasmc_Q", n, n)))
            bind.update(zip(sy["R"], P.matrix("oasmc_R", m, m)))
            bind.update(zip(sy["a"], P.matrix("oasmc_a", m, n)))
            bind.update(zip(sy["xd"], (sig["v_d"], sig["psidot_d"])))
            bind.update(zip(sy["xd_dot"], (sig["v_d_dot"], sig["psidot_d_dot"])))
            bind.update(zip(sy["z"], (x["oasmc_z_v"], x["oasmc_z_psidot"])))
            bind.update(zip(sy["u2"], (x["oasmc_u2_U1"], x["oasmc_u2_U2"])))
            bind[sy["mu"][0]] = x["oasmc_mu"]
            if self.sdot == "filter":
                bind.update(zip(sy["w"], (x["oasmc_w_v"], x["oasmc_w_psidot"])))
            accel = signals(["v_dot", "psidot_dot"])
            bind.update(zip(sy["xdot"], accel))
            outs = [unstage(e, bind) for e in law["outputs"]]
            rates = [unstage(e, bind) for e in law["rates"]]
            u1 = [unstage(e, bind) for e in law["u1"]]
            ah = P.matrix("oasmc_a", m, n) * sm.Matrix(2, 2, list(H_s))
            det_s, scale_s = signals(["det_ah", "det_ah_scale"])
            stages.append(
                Stage(
                    "OASMC: a h of eq (20)",
                    (det_s, scale_s),
                    (outs[5 * m], hadamard_bound(ah)),  # the law's det(a h), its largest value
                    (
                        Guard(
                            sm.Abs(det_s) - sm.Max(SINGULAR_RATIO * scale_s, 1e-300),
                            "OASMC: a h(x) is singular (eq (20) needs it invertible; check "
                            "oasmc_a and the nominal model nominal_*)",
                            "u2",
                        ),
                    ),
                )
            )
            U1 = signals(["u1_U1", "u1_U2"])
            stages.append(Stage("OASMC: optimal part u1 (8)", U1, tuple(u1)))
            to_u1 = dict(zip(u1, U1))
            u_total = [U1[i] + x[lbl] for i, lbl in enumerate(("oasmc_u2_U1", "oasmc_u2_U2"))]
            tau_cmd = allocation * sm.Matrix(u_total)
            late_names = ["s_v", "s_psidot", "sdot_v", "sdot_psidot", "I_v", "I_psidot"]
            late_outputs = [replace_symbols(e, to_u1) for e in outs[2 * m : 5 * m]]
            late_rates = [replace_symbols(e, to_u1) for e in rates]
            rate_names = ["z_v_rate", "z_psidot_rate", "u2_U1_rate", "u2_U2_rate", "mu_rate"]
            if self.sdot == "filter":
                rate_names += ["w_v_rate", "w_psidot_rate"]
            dyn_states = [s for s in self.state_labels if s.startswith("oasmc_")]
        else:
            law = asmc_law(F, H, xv, switching=self.switching)
            names = ("k", "phi", "Xi", "sigma", "varsigma", "width", "band")
            args = law["args"]
            bind = dict(zip(args[:2], (x["wmr_v"], x["wmr_psidot"])))
            bind.update(zip(args[2:4], (sig["v_d"], sig["psidot_d"])))
            bind.update(zip(args[4:6], (sig["v_d_dot"], sig["psidot_d_dot"])))
            bind.update(zip(args[6:8], (x["asmc_K_v"], x["asmc_K_psidot"])))
            bind.update(zip(args[8:15], (P.scalar(f"asmc_{k}") for k in names)))
            outs = [unstage(e, bind) for e in law["outputs"]]
            rates = [unstage(e, bind) for e in law["rates"]]
            U = signals(["U1", "U2"])
            stages.append(Stage("ASMC law", U + signals(["s_v", "s_psidot"]), tuple(outs)))
            tau_cmd = allocation * sm.Matrix(U)
            late_names, late_outputs = [], []
            late_rates = rates
            rate_names = ["K_v_rate", "K_psidot_rate"]
            dyn_states = ["asmc_K_v", "asmc_K_psidot"]

        # Actuator saturation, Section 3.3.
        sat_exprs, sat_args = saturation()
        stages.append(Stage("torque command", signals(["tau_R_cmd", "tau_L_cmd"]), tuple(tau_cmd)))
        sat_bind = dict(
            zip(sat_args, (sig["tau_R_cmd"], sig["tau_L_cmd"], P.scalar("act_tau_max")))
        )
        stages.append(
            Stage(
                "actuator saturation",
                signals(["tau_R", "tau_L"]),
                tuple(e.xreplace(sat_bind) for e in sat_exprs),
            )
        )

        # The plant (43)-(46) with the events of Section 3.3.
        model = wmr_model(self.plant_variant)
        plant_rates = model.to_plain(model.pose_rates.col_join(model.accelerations))
        uncertain = sm.Piecewise(
            (P.scalar("plant_uncertainty_scale"), t >= P.scalar("plant_uncertainty_time")),
            (1, True),
        )
        plant_bind = {}
        for name, symbol in model.parameters.items():
            value = P.scalar(f"plant_{name}")
            plant_bind[symbol] = value * uncertain if name in MASS_PROPERTIES else value
        d1, fsym = friction_law()
        d1 = d1.xreplace(
            {
                fsym["v"]: x["wmr_v"],
                fsym["F_C"]: P.scalar("plant_friction_FC"),
                fsym["B"]: P.scalar("plant_friction_B"),
                fsym["v_eps"]: P.scalar("plant_friction_v_eps"),
            }
        )
        acting = sm.Piecewise((d1, t >= P.scalar("plant_friction_time")), (0, True))
        loads = model.inputs
        plant_bind[loads["tau_R"]] = sig["tau_R"]
        plant_bind[loads["tau_L"]] = sig["tau_L"]
        plant_bind[loads["F_f"]] = acting if friction_mode == "force" else sm.S.Zero
        plant_bind[loads["tau_f"]] = acting if friction_mode == "wheel_torque" else sm.S.Zero
        plant_bind.update(zip(model.state_symbols(), (x[f"wmr_{s}"] for s in STATE_NAMES)))
        plant_names = [f"{s}_rate" for s in STATE_NAMES]
        stages.append(
            Stage(
                "plant (43)-(46)",
                signals(plant_names),
                tuple(e.xreplace(plant_bind) for e in plant_rates),
            )
        )
        if self.needs_accel:
            stages.append(
                Stage(
                    "accelerations",
                    (sig["v_dot"], sig["psidot_dot"]),
                    (sig["v_rate"], sig["psidot_rate"]),
                )
            )
        stages.append(
            Stage(
                "dynamic controller rates",
                signals(late_names + rate_names),
                tuple(late_outputs + late_rates),
            )
        )

        # Right-hand side in the order of the state labels.
        rate_of = {"reference_psir_int": sig["psidot_r"], "kinematic_K1": sig["K1_rate"]}
        rate_of["kinematic_K2"] = sig["K2_rate"]
        rate_of.update(zip(dyn_states, (sig[r] for r in rate_names)))
        rate_of.update({f"wmr_{s}": sig[f"{s}_rate"] for s in STATE_NAMES})
        for metric, source in zip(METRIC_NAMES, METRIC_SIGNALS):
            rate_of[f"metrics_{metric}"] = sig[source] ** 2
        rhs = tuple(rate_of[lbl] for lbl in self.state_labels)

        # Outputs in the order of the block loop's.
        value_of = {n: sig[n] for n in sig}
        value_of["psir"] = psir
        value_of["K1"], value_of["K2"] = x["kinematic_K1"], x["kinematic_K2"]
        if self.controller == "oasmc":
            value_of["u2_U1"], value_of["u2_U2"] = x["oasmc_u2_U1"], x["oasmc_u2_U2"]
            value_of["mu"] = x["oasmc_mu"]
        else:
            value_of["K_v"], value_of["K_psidot"] = x["asmc_K_v"], x["asmc_K_psidot"]
        for s in STATE_NAMES:
            value_of[s] = x[f"wmr_{s}"]
        for metric in METRIC_NAMES:
            value_of[metric] = x[f"metrics_{metric}"]
        outputs = tuple(value_of[lbl] for lbl in self.output_labels)

        state = tuple(x[lbl] for lbl in self.state_labels)
        common = dict(time=t, state=state, parameters=tuple(P.symbols), stages=tuple(stages))
        return (
            Program("fused_rhs", results=rhs, **common),
            Program("fused_out", results=outputs, **common),
        )


def _path_exprs(path) -> tuple:
    if isinstance(path, str):
        return PATHS[path]()
    return tuple(path)  # SymPy expressions already (checked by is_symbolic_path)


def is_symbolic_path(path) -> bool:
    """Whether a fused loop can be made for ``path``: a built-in one or a pair
    of SymPy expressions of t (paths of callables need the block loop)."""
    if isinstance(path, str):
        return path in PATHS
    return (
        isinstance(path, (tuple, list))
        and len(path) == 2
        and all(isinstance(p, sm.Expr) for p in path)
    )


@cache
def _definition(path, controller, plant_variant, controller_variant, tracking, sdot, switching):
    return LoopDefinition(
        path, controller, plant_variant, controller_variant, tracking, sdot, switching
    )


def _code_version() -> str:
    """A digest of the code that generates the programs (cache invalidation)."""
    here = Path(__file__).resolve().parent
    files = sorted((here.parent / "symbolic").glob("*.py")) + [Path(__file__).resolve()]
    return source_digest([f.read_bytes().hex() for f in files], sm.__version__)


_CODE_VERSION = None


def _key_digest(definition: LoopDefinition, extra=()) -> str:
    global _CODE_VERSION
    if _CODE_VERSION is None:
        _CODE_VERSION = _code_version()
    return source_digest(repr(definition.key), repr(tuple(extra)), _CODE_VERSION)


def _definition_meta(definition: LoopDefinition) -> dict:
    """Names of the nominal and plant parameters (from the derived models),
    kept on disk so that a new process does not derive the models again."""
    import json

    path = cache_dir() / f"wmr_loopdef_{_key_digest(definition)}.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        pass
    f, h, x = velocity_dynamics(wmr_model(definition.controller_variant))
    nominal = sorted(s.name for s in (f.free_symbols | h.free_symbols) - set(x))
    meta = {"nominal": nominal, "plant": list(wmr_model(definition.plant_variant).parameters)}
    write_atomically(path, json.dumps(meta))
    return meta


def module_stem(definition: LoopDefinition, choices: tuple, flavour: str) -> str:
    """The cache file name (without ``.py``) of a generated module."""
    return f"wmr_fused_{flavour}_{_key_digest(definition, (choices, flavour))}"


def compiled_on_disk(definition: LoopDefinition, choices: tuple, function: str = "rhs") -> bool:
    """Whether numba's machine code of the loop's ``function`` (``"rhs"`` or
    ``"out"``) is in the disk cache, so using it costs no compilation."""
    folder = cache_dir() / "__pycache__"
    stem = module_stem(definition, choices, "numba")
    return any(folder.glob(f"{stem}.{function}-*.nbi"))


def generated_module(
    definition: LoopDefinition, choices: tuple, flavour: str = "python", build=None
):
    """The generated module of one loop and choice of options, from the disk
    cache or generated now (and cached).

    ``flavour="python"``: ``fused_rhs``/``fused_out`` that catch a division
    by zero; ``"numba"``: ``rhs``/``out`` without it, plus what ``build``
    (a function of the source of those two) appends.
    """
    stem = module_stem(definition, choices, flavour)
    path = cache_dir() / f"{stem}.py"
    if not path.exists():
        rhs_prog, out_prog = definition.programs(choices)
        python = flavour == "python"
        rhs_src = program_source(rhs_prog, catch_zero_division=python)
        out_src = program_source(out_prog, catch_zero_division=python).split("import math\n", 1)[1]
        if not python:
            rhs_src = rhs_src.replace("def fused_rhs(", "def rhs(")
            out_src = out_src.replace("def fused_out(", "def out(")
        meta = (
            f"\nGUARDS = {[(g.message, g.signal) for g in rhs_prog.guards]!r}\n"
            f"STAGES = {[s.name for s in rhs_prog.stages]!r}\n"
            f"PARAM_SLOTS = {definition.params.slots!r}\n"
            f"N_PARAMS = {len(rhs_prog.parameters)}\n"
        )
        source = rhs_src + "\n\n" + out_src + meta
        if build is not None:
            source += build(source)
        write_atomically(path, source)
    return import_source(path.read_text(), stem, path.parent)


@cache
def _compiled(definition: LoopDefinition, choices: tuple):
    """``(rhs, out, module)`` of one choice of options (Python flavour)."""
    module = generated_module(definition, choices)
    return module.fused_rhs, module.fused_out, module


def slot_values(slots, params: Mapping) -> list[float]:
    """The parameter vector of a generated module from a params dict."""
    out = []
    for key, where in slots:
        value = params[key]
        out.append(float(value if where is None else np.asarray(value)[tuple(where)]))
    return out


# --------------------------------------------------------------------------
# The system
# --------------------------------------------------------------------------


class _Evaluator:
    """Picklable right-hand side and output function of a fused loop.

    Only the definition's arguments travel in a pickle; the program is
    generated again (or loaded from the on-disk cache) on the other side.
    """

    def __init__(self, key: tuple, kind: str, compiled="auto") -> None:
        self.key, self.kind, self.compiled = key, kind, compiled
        self._setup()

    def _setup(self) -> None:
        self.definition = _definition(*self.key)
        self.n = len(self.definition.state_labels)
        self.n_out = len(self.definition.output_labels)
        # (params dict, its values, prepared): replaced as one tuple, so that
        # threads sharing this evaluator never mix two calls' entries.
        self._cache = (None, (), None)

    def __getstate__(self):
        return {"key": self.key, "kind": self.kind, "compiled": self.compiled}

    def __setstate__(self, state) -> None:
        self.key, self.kind = state["key"], state["kind"]
        self.compiled = state.get("compiled", "auto")
        self._setup()

    def _functions(self, choices: tuple):
        """``(function, module, compiled?)`` for one choice of options."""
        use = self.compiled
        if use == "auto":
            use = compiled_on_disk(self.definition, choices, self.kind)
        if use:
            from wmr_control.studies.batch import compiled_batch_module

            module = compiled_batch_module(self.definition, choices)
            return (module.rhs if self.kind == "rhs" else module.out), module, True
        rhs, out, module = _compiled(self.definition, choices)
        return (rhs if self.kind == "rhs" else out), module, False

    def prepare(self, params: Mapping):
        """Validated numeric parameters and the functions for their choices.

        Cached on the dict and the identity of its values: a dict changed in
        place (a value replaced, a key added) is validated again.
        """
        last_params, last_values, prepared = self._cache
        values = tuple(params.values())
        if (
            params is last_params
            and len(values) == len(last_values)
            and all(a is b for a, b in zip(values, last_values))
        ):
            return prepared
        checked = validate_params(self.definition, params)
        choices = tuple(checked[k] for k in CHOICE_KEYS)
        fn, module, compiled = self._functions(choices)
        vector = slot_values(module.PARAM_SLOTS, checked)
        if compiled:
            vector = np.asarray(vector, dtype=float)
        prepared = (fn, vector, module, compiled)
        self._cache = (params, values, prepared)
        return prepared

    def __call__(self, t, x, u, params):
        fn, p, module, compiled = self.prepare(params)
        size = self.n if self.kind == "rhs" else self.n_out
        if compiled:
            out = np.empty(size)
            xs = np.ascontiguousarray(x, dtype=float)  # one compiled signature
            status = fn(float(t), xs, p, out)
        else:
            out = [0.0] * size
            xs = x.tolist() if hasattr(x, "tolist") else list(x)
            status = fn(float(t), xs, p, out)
        if status:
            raise _status_error(status, float(t), module, self.definition, self.kind, list(xs))
        return out


def describe_status(status: int, module, labels) -> tuple[str, str | None]:
    """``(message, signal)`` of a generated function's non-zero status:
    a failed guard, a division by zero in a stage, or a non-finite result
    (``labels`` name the results)."""
    if 0 < status < FIRST_STAGE_CODE:
        return tuple(module.GUARDS[status - 1])
    if status >= FIRST_STAGE_CODE:
        stage = module.STAGES[status - FIRST_STAGE_CODE]
        return f"division by zero in the {stage}", stage
    return "non-finite result", labels[-1 - status]


def _status_error(status, t, module, definition, kind, xs) -> SimulationError:
    """The :class:`SimulationError` of a generated function's status code."""
    labels = definition.state_labels if kind == "rhs" else definition.output_labels
    message, signal = describe_status(status, module, labels)
    if status < 0 and kind == "rhs":
        bad = [lbl for lbl, v in zip(definition.state_labels, xs) if not math.isfinite(v)]
        what = f"non-finite state {bad}" if bad else "non-finite right-hand side"
        message = f"{what} (rate of {signal})"
    elif status < 0:
        message = "non-finite output"
    return SimulationError(message, time=t, signal=signal)


def validate_params(definition: LoopDefinition, params: Mapping) -> dict:
    """Every parameter of the loop, validated (key, value and allowed range
    named on error); unknown keys are refused."""
    known = {}
    for pset in definition.param_sets:
        for p in pset.params:
            known[pset.key(p.name)] = p
    other = _other_controller_params(definition.controller)
    unknown = sorted(k for k in params if k not in known and k not in other)
    if unknown:
        import difflib

        hints = []
        for k in unknown:
            close = difflib.get_close_matches(str(k), list(known), n=1)
            hints.append(f"{k!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
        raise ValueError(f"unknown parameter(s) {', '.join(hints)} for this closed loop")
    for key in params:
        if key in other and key not in known:
            other[key].check(key, params[key])  # the other controller's: checked, not used
    checked = {}
    for key, p in known.items():
        checked[key] = p.check(key, params[key]) if key in params else p.check(key, p.default)
    if definition.controller == "oasmc":
        from wmr_control.blocks.composite import _check_design, check_ah

        _check_design(
            "oasmc", {k[len("oasmc_") :]: v for k, v in checked.items() if k.startswith("oasmc_")}
        )
        names, h_of = definition.nominal_h()
        if h_of is not None:
            h = np.reshape(h_of(*(checked[k] for k in names)), (2, 2))
            check_ah(checked["oasmc_a"], h, "oasmc", names)
    return checked


def _other_controller_params(controller: str) -> dict:
    """The parameters of the other built-in controller, by key.

    A dict of overrides shared by OASMC and ASMC runs (``reproduce(params=…)``)
    holds both controllers' keys; each loop checks the other's values (a typo
    is still refused) and uses only its own.
    """
    pset = ASMC_PARAMS if controller == "oasmc" else composite_parameters(2, 2, "oasmc")
    return {pset.key(p.name): p for p in pset.params}


class FusedLoop(ct.NonlinearIOSystem):
    """A closed loop as one generated function (see :func:`fused_loop`).

    Attributes
    ----------
    definition : LoopDefinition
    initial_heading : float
        ``psir(0)`` (rad), the reference's initial state.
    """

    def __init__(
        self, key: tuple, params: dict, name: str, initial_heading: float, compiled="auto"
    ) -> None:
        definition = _definition(*key)
        self.compiled = compiled
        super().__init__(
            _Evaluator(key, "rhs", compiled),
            _Evaluator(key, "out", compiled),
            inputs=0,
            outputs=list(definition.output_labels),
            states=list(definition.state_labels),
            name=name,
            params=params,
        )
        self.key = key
        self.definition = definition
        self.initial_heading = initial_heading

    def __reduce__(self):
        return (
            _rebuild,
            (self.key, dict(self.params), self.name, self.initial_heading, self.compiled),
        )

    @property
    def source(self) -> str:
        """The generated Python source for the current ``params``' options."""
        checked = validate_params(self.definition, self.params)
        module = _compiled(self.definition, tuple(checked[k] for k in CHOICE_KEYS))[2]
        return Path(module.__file__).read_text()

    def choices(self, params: Mapping | None = None) -> tuple:
        checked = validate_params(self.definition, {**self.params, **dict(params or {})})
        return tuple(checked[k] for k in CHOICE_KEYS)


def _rebuild(key, params, name, initial_heading, compiled="auto"):
    return FusedLoop(key, params, name, initial_heading, compiled)


def fused_loop(
    path="sim1",
    *,
    controller: str = "oasmc",
    params: Mapping | None = None,
    plant_variant: WMRVariant = WMRVariant(),
    controller_variant: WMRVariant = WMRVariant(),
    tracking: str = "feedforward",
    sdot: str = "measured",
    switching: str = "sat",
    horizon: float = 60.0,
    name: str = "wmr_closed_loop",
    compiled: bool | str = "auto",
) -> FusedLoop:
    """The closed loop of Fig. 5 as one generated ``NonlinearIOSystem``.

    Takes the arguments of :func:`wmr_control.loop.closed_loop.closed_loop`
    (the controller must be ``"oasmc"`` or ``"asmc"`` and the path symbolic)
    and returns a system with the same states, outputs and ``params``.

    ``compiled``: ``"auto"`` (default) evaluates with numba's machine code
    when it is already in the disk cache (a batch run or ``compiled=True``
    put it there) and with the generated Python code otherwise; ``True``
    compiles if needed (about 10-20 s, once per machine and code version);
    ``False`` always uses Python. Results agree to rounding.

    Examples
    --------
    >>> loop = fused_loop("sim1", controller="asmc")
    >>> loop.state_labels[:3]
    ['reference_psir_int', 'kinematic_K1', 'kinematic_K2']
    """
    if controller not in ("oasmc", "asmc"):
        raise ValueError(
            f"controller = {controller!r} is invalid for a fused loop: use 'oasmc' or 'asmc' "
            "(a block of your own needs the block loop: closed_loop(..., fused=False))"
        )
    if tracking not in TRACKING_MODES:
        raise ValueError(f"tracking = {tracking!r} is invalid: allowed values are {TRACKING_MODES}")
    if sdot not in SDOT_MODES:
        raise ValueError(f"sdot = {sdot!r} is invalid: allowed values are {SDOT_MODES}")
    if switching not in SWITCHING_MODES:
        raise ValueError(
            f"switching = {switching!r} is invalid: allowed values are {SWITCHING_MODES}"
        )
    for label, variant in (
        ("plant_variant", plant_variant),
        ("controller_variant", controller_variant),
    ):
        if not isinstance(variant, WMRVariant):
            raise TypeError(f"{label} must be a WMRVariant, got {variant!r}")
    if not is_symbolic_path(path):
        raise ValueError(
            f"path = {path!r}: a fused loop needs 'sim1', 'sim2' or a pair of SymPy expressions "
            "of t (paths given as callables need the block loop: closed_loop(..., fused=False))"
        )
    reference = reference_generator(path, horizon=horizon)  # checks the path's speed
    key_path = path if isinstance(path, str) else tuple(path)
    key = (key_path, controller, plant_variant, controller_variant, tracking, sdot, switching)
    definition = _definition(*key)
    values = definition.defaults()
    given = dict(params or {})
    if isinstance(path, str) and path in SCENARIOS:  # the scenario's events, as closed_loop
        given = {**SCENARIOS[path].params, **given}
    checked = validate_params(definition, {**values, **given})
    values.update({k: checked[k] for k in given if k in checked})
    if compiled not in ("auto", True, False):
        raise ValueError(
            f"compiled = {compiled!r} is invalid: allowed values are 'auto', True, False"
        )
    return FusedLoop(key, values, name, reference.initial_heading, compiled)
