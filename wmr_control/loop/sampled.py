"""The sampled-data loop: a continuous robot and a discrete controller.

::

    t_k = k Ts:   sensors ──► discrete controller ──► (delay) ──► hold ──┐
                   ▲  (declared blocks:  any declared law, forward Euler   │ tau_R_cmd,
                   │   encoders, gyro,   of its rates, or discrete blocks)  │ tau_L_cmd
                   │   odometry)                                           ▼
    continuous:  reference ── posture error ── actuator ── robot ── metrics, wheel angles
                 (integrated between samples: the solver restarts at every
                  sample and at the plant's switching times)

A composition of declared blocks (:class:`~wmr_control.engine.hybrid.HybridDefinition`)
run by the one sampled driver of :mod:`wmr_control.engine.integrators`:
the continuous parts (reference, posture error, actuator, plant, Table 3's
integrators, the wheel angles the encoders read), the sensors (a discrete
declaration, :func:`wmr_control.blocks.sensors.sensors_spec`) and the
controller (:func:`wmr_control.loop.controller.controller_parts`: the
paper's OASMC or ASMC or a declared block of your own, discretised). The
same programs run as Python (``compiled=False``) or numba machine code,
one run or a batch; with ``implementation="c"`` the controller's update is
the generated C library (:func:`~wmr_control.loop.controller.c_controller`),
called through ``ctypes`` inside the Python driver.
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import cached_property

import numpy as np

from symbolic.wmr_model import WMRVariant
from wmr_control.blocks.sensors import Sensors
from wmr_control.core.names import current_choice
from wmr_control.engine.declaration import SAMPLE_PARAMS, SAMPLE_TIME_KEY
from wmr_control.engine.generated import slot_values
from wmr_control.engine.values import check_values
from wmr_control.loop import sampled_run as run
from wmr_control.loop.controller import (
    CONTROLLERS,
    MEASUREMENTS,
    MIN_SAMPLE_TIME,
    REFERENCE,
    SDOT_MODES,
    TORQUES,
    c_controller,
    c_source,
    check_sample_time,
    controller_program,
    discrete_controller,
    export_c,
    export_reference_c,
    reference_c_source,
)
from wmr_control.loop.sampled_run import (
    MAX_BATCH_SAMPLES,
    MAX_RECORDED_SAMPLES,
    SENSORS_SEED_KEY,
    RunValues,
    check_machine_code,
    check_samples,
    check_seed,
    continuous_view,
)

__all__ = [
    "CONTROLLERS",
    "MAX_BATCH_SAMPLES",
    "MAX_RECORDED_SAMPLES",
    "MIN_SAMPLE_TIME",
    "check_machine_code",
    "check_samples",
    "IMPLEMENTATIONS",
    "MEASUREMENTS",
    "REFERENCE",
    "SDOT_MODES",
    "TORQUES",
    "SampledLoop",
    "c_controller",
    "c_source",
    "check_sample_time",
    "controller_program",
    "discrete_controller",
    "export_c",
    "export_reference_c",
    "reference_c_source",
    "sampled_loop",
    "simulate_sampled",
]

IMPLEMENTATIONS = ("python", "c")


class SampledLoop:
    """A sampled-data closed loop (module doc); made by :func:`sampled_loop`.

    Attributes
    ----------
    controller : str
        The dynamic controller's block name.
    sample_time : float
    delay : int
    sensors : Sensors
    implementation : {"python", "c"}
    definition : HybridDefinition
    program : DiscreteProgram
        The controller's blocks as one discrete program (its C library's).
    discrete : NonlinearIOSystem
        That program as python-control's ``ct.nlsys(..., dt=sample_time)``.
    params : dict
        Every parameter of the loop by full key.
    state_labels : list of str
        The continuous states, ``hold_*``, the sensors' and the controller's
        (``controller_<block>_<state>``), ``pending_*``.
    """

    def __init__(self, path, *, sample_time, params, scenario, compiled, **build) -> None:
        from wmr_control.loop.sampled_parts import loop_parts

        self.path, self.scenario, self.compiled = path, scenario, bool(compiled)
        self.sample_time = check_sample_time(sample_time)
        self._build = dict(build)
        self.delay = build["delay"]
        self.sensors = build["sensors"]
        self.implementation = build["implementation"]
        params = dict(params or {})
        if SAMPLE_TIME_KEY in params and params[SAMPLE_TIME_KEY] != self.sample_time:
            raise ValueError(
                f"params[{SAMPLE_TIME_KEY!r}] = {params[SAMPLE_TIME_KEY]!r} differs from "
                f"sample_time = {sample_time!r}: give the sample time once"
            )
        params.setdefault(SENSORS_SEED_KEY, self.sensors.seed)
        self._given = params
        parts = loop_parts(path, params, **build)
        self.parts, self.definition, self.ignored = parts.specs, parts.definition, parts.ignored
        self.controller = parts.controller
        self.fixed = parts.fixed
        self.program = controller_program(
            build["controller"], **self._controller_options(), params=parts.fixed
        )
        self.params = self._values(params)
        ctrl_keys = {k for ps in self.program.param_sets() for k in ps.keys()}
        self.ctrl_values = {k: v for k, v in self.params.items() if k in ctrl_keys}
        self.continuous = continuous_view(self)
        self.state_labels = run.state_labels(self)
        self.options = {k: build[k] for k in ("tracking", "sdot", "switching")}
        self._c = None
        if self.implementation == "c":
            self._c = c_controller(
                build["controller"],
                sample_time=self.sample_time,
                params={k: v for k, v in self.ctrl_values.items() if k != SAMPLE_TIME_KEY},
                **self._controller_options(),
            )

    @cached_property
    def discrete(self):
        """The controller as python-control's ``ct.nlsys(..., dt=sample_time)``
        (made when first asked for: the loop runs its own programs)."""
        return discrete_controller(
            self._build["controller"],
            sample_time=self.sample_time,
            params={k: v for k, v in self.ctrl_values.items() if k != SAMPLE_TIME_KEY},
            **self._controller_options(),
        )

    def _controller_options(self) -> dict:
        b = self._build
        out = {k: b[k] for k in ("tracking", "sdot", "switching")}
        out["variant"] = b["controller_variant"]
        for key in ("kin_saturation", "kin_derivative"):
            if key in self.fixed:
                out[key] = self.fixed[key]
        return out

    def __reduce__(self):
        # Rebuilt from what made it (the generated code is found again in the
        # cache), so a loop goes to Dask workers and process pools.
        return (_rebuild, (self.path, self.sample_time, self._given, self._build, self.scenario,
                           self.compiled))  # fmt: skip

    def __repr__(self) -> str:
        return (
            f"<SampledLoop {self.controller}, Ts = {self.sample_time:g} s, delay {self.delay}, "
            f"sensors {self.sensors.describe()}, {self.implementation}>"
        )

    def _values(self, overrides: Mapping) -> dict:
        overrides = dict(overrides)
        ts = check_sample_time(overrides.pop(SAMPLE_TIME_KEY, self.sample_time))
        seed = check_seed(overrides.pop(SENSORS_SEED_KEY, self.sensors.seed))
        values = check_values(
            self.parts,
            overrides,
            extra=(SAMPLE_PARAMS,),
            ignored=self.ignored,
            fixed=self.fixed,
            where=" for the sampled loop",
        )
        values[SAMPLE_TIME_KEY], values[SENSORS_SEED_KEY] = ts, seed
        from wmr_control.loop.sampled_parts import odometry_values

        values.update(odometry_values(self, values))
        return values

    def run_values(self, overrides: Mapping | None = None) -> RunValues:
        """The validated values of one run with ``overrides`` (by full key,
        ``sample_time`` and ``sensors_seed`` among them) on top of the
        loop's: ValueError naming the key, the value and the allowed range;
        an option that would need other code (``kin_saturation`` …) is
        refused, naming the loop it needs."""
        values = self._values({**self._given, **dict(overrides or {})})
        keys = self.definition.switching_time_keys
        return RunValues(
            values[SAMPLE_TIME_KEY],
            values,
            slot_values(run.module(self).PARAM_SLOTS, values),
            sorted({float(values[k]) for k in keys}),
            values[SENSORS_SEED_KEY],
        )

    def odometry(self, values: Mapping) -> tuple[float, float, float]:
        """``(r_R, r_L, d)`` (m) the encoders' velocities and odometry use."""
        from wmr_control.loop.sampled_parts import odometry

        return odometry(self, values)

    def initial_state(self, plant_state) -> np.ndarray:
        """The continuous state at t = 0 from the robot's ``(x, y, psi, v, psidot)``."""
        return run.continuous_state(self, plant_state)

    def loop_state(
        self, plant_state, params: Mapping | None = None, *, gain0=None, s0: str = "zero"
    ) -> np.ndarray:
        """The whole loop's state at t = 0, ordered as :attr:`state_labels`:
        the continuous state of :meth:`initial_state`, then the discrete
        blocks' declared initial values at the first sample (a controller
        starts from what its sensors first report); ``gain0`` starts every
        adaptive gain (state role ``"gain"``) there, ``s0="paper"`` every
        integral of a sliding variable (role ``"integral"``) at 0."""
        return run.loop_state(self, plant_state, self.run_values(params), gain0, s0)

    def with_params(self, params: Mapping) -> SampledLoop:
        """The same loop with more parameter overrides (``sample_time``
        among them); the loop itself is left as it is."""
        params = dict(params)
        ts = params.pop(SAMPLE_TIME_KEY, self.sample_time)
        return SampledLoop(
            self.path,
            sample_time=ts,
            params={**self._given, **params},
            scenario=self.scenario,
            compiled=self.compiled,
            **self._build,
        )

    def run_many(self, x0, overrides, *, t_final: float, max_step: float = 1e-3, method="rk4"):
        """Many runs of this loop as machine code, spread over the cores (the
        batch engine's form; use :func:`wmr_control.studies.batch.run_batch`).

        ``x0``: rows of the whole loop state (:meth:`loop_state`);
        ``overrides``: one dict per row (``sample_time`` may differ per row;
        the plant runs on from the last sample to ``t_final`` with the last
        values held). Returns ``final``, ``status``, ``t_stop``, ``messages``."""
        return run.run_many(self, x0, overrides, t_final, max_step, method)

    def simulate(
        self,
        t_final: float | None = None,
        plant_state=None,
        *,
        method: str = "rk4",
        max_step: float = 1e-3,
        rtol: float = 1e-8,
        atol: float = 1e-10,
        gain0: float | None = None,
        s0: str = "zero",
        compiled: bool | None = None,
        params: Mapping | None = None,
        max_rhs_calls: int | None = None,
        breaks=(),
        ignore_errors: bool = False,
    ):
        """Run the loop from ``plant_state`` (default: the scenario's) over
        ``[0, t_final]`` (default: the scenario's, 20 s).

        Parameters
        ----------
        t_final : float
            A whole number of samples.
        plant_state : sequence of floats, optional
            The robot's ``(x, y, psi, v, psidot)``, a whole continuous state
            (:meth:`initial_state`), or the whole loop's (:meth:`loop_state`:
            ``gain0`` and ``s0`` are then not used).
        method : {"rk4", "RK45"}
            Between samples: classical Runge–Kutta with steps of at most
            ``max_step`` (the held values are constant there), or
            Dormand–Prince with ``rtol``, ``atol``, restarted at every sample
            (the batch engine's integrators, :mod:`wmr_control.engine.integrators`).
        gain0, s0 : optional
            The discrete states' start (:meth:`loop_state`).
        compiled : bool, optional
            Run as numba machine code (the same programs and driver; the
            first call compiles). Default: the loop's (``closed_loop(...,
            sample_time=Ts, fused=True)`` compiles).
        params : dict, optional
            Parameter overrides for this run (``sample_time`` among them).
        max_rhs_calls : int, optional
            Budget of right-hand-side calls (default 50 000 per simulated
            second, at least 200 000); an RK4 run that needs more is refused
            before it starts, any other stops with a message.
        breaks : sequence of float, optional
            More times (s) at which the continuous part jumps.
        ignore_errors : bool
            Return what was simulated up to a failure with ``success =
            False``, ``message``, ``t_stop`` and ``signal`` instead of
            raising :class:`SimulationError` (as every loop's ``simulate``).

        Returns
        -------
        SimulationResponse
            At the sample times: the continuous outputs (``q1 …
            int_tauL_sq``), the applied held values ``tau_R_cmd,
            tau_L_cmd``, the measurements ``meas_*``, and the discrete
            outputs (those whose name the continuous part also has
            prefixed ``ctrl_``).
        """
        if params:
            loop = self.with_params(params)
            return loop.simulate(
                t_final, plant_state, method=method, max_step=max_step, rtol=rtol, atol=atol,
                gain0=gain0, s0=s0, compiled=compiled, max_rhs_calls=max_rhs_calls,
                breaks=breaks, ignore_errors=ignore_errors,
            )  # fmt: skip
        compiled = self.compiled if compiled is None else bool(compiled)
        return run.simulate(
            self, t_final, plant_state, method=method, max_step=max_step, rtol=rtol,
            atol=atol, gain0=gain0, s0=s0, compiled=compiled, max_rhs_calls=max_rhs_calls,
            breaks=breaks, ignore_errors=ignore_errors,
        )  # fmt: skip


def _rebuild(path, sample_time, given, build, scenario, compiled) -> SampledLoop:
    return SampledLoop(
        path, sample_time=sample_time, params=given, scenario=scenario, compiled=compiled, **build
    )


def sampled_loop(
    path="sim1",
    *,
    controller="oasmc",
    sample_time: float,
    delay: int = 0,
    sensors: Sensors | None = None,
    params: Mapping | None = None,
    implementation: str = "python",
    plant_variant=WMRVariant(),
    controller_variant=WMRVariant(),
    tracking: str = "feedforward",
    sdot: str = "measured",
    switching: str = "sat",
    compiled: bool = False,
    plant=None,
) -> SampledLoop:
    """The sampled-data loop of a path (module doc).

    Parameters
    ----------
    path : str or pair
        ``"sim1"``, ``"sim2"`` (also switching on the scenario's events) or
        ``(xr(t), yr(t))`` as SymPy expressions in ``t``.
    controller : {"oasmc", "asmc"}, declared block or BlockSpec
        The dynamic controller (a block of your own: any declared law with
        outputs ``tau_R_cmd, tau_L_cmd``; the kinematic law joins it when it
        reads ``v_d``, ``psidot_d`` …).
    sample_time : float
        ``Ts`` (s), >= 1e-6.
    delay : {0, 1}
        Samples between a measurement and the torque it gives (1: zero
        torque over the first sample).
    sensors : Sensors, optional
        Default ideal (:class:`wmr_control.blocks.sensors.Sensors`).
    params : dict, optional
        Overrides by full key for any block.
    implementation : {"python", "c"}
        The controller's update: the generated Python, or the generated C
        library (compiled with the system's compiler, called by ctypes).
    plant_variant, controller_variant : WMRVariant or Robot
    tracking, sdot, switching : str
        Controller options (:func:`~wmr_control.loop.controller.controller_program`).
    compiled : bool
        :meth:`SampledLoop.simulate`'s default: the loop as numba machine code.
    plant : ExternalPlant, optional
        A plant that steps itself (:class:`wmr_control.loop.external.ExternalPlant`:
        named inputs and outputs and ``step(dt)``, e.g. a physics engine)
        instead of the declared one; it runs in the Python driver.

    Returns
    -------
    SampledLoop
    """
    from wmr_control.loop.scenarios import SCENARIOS

    if isinstance(controller, str) and controller not in CONTROLLERS:
        raise ValueError(f"controller = {controller!r} is invalid: allowed values are "
                         f"{CONTROLLERS}, or a declared block")  # fmt: skip
    if implementation not in IMPLEMENTATIONS:
        raise ValueError(
            f"implementation = {implementation!r} is invalid: allowed values are {IMPLEMENTATIONS}"
        )
    sdot = current_choice("sdot", sdot)
    if sdot not in SDOT_MODES:
        raise ValueError(f"sdot = {sdot!r} is invalid: allowed values are {SDOT_MODES}")
    if delay not in (0, 1) or isinstance(delay, bool):
        raise ValueError(f"delay = {delay!r} is invalid: allowed values are (0, 1) samples")
    if sensors is not None and not isinstance(sensors, Sensors):
        raise TypeError(f"sensors must be a Sensors or None, got {type(sensors).__name__}")
    if compiled not in (True, False):
        raise ValueError(f"compiled = {compiled!r} is invalid: allowed values are (True, False)")
    params = dict(params or {})
    scenario = None
    if isinstance(path, str) and path in SCENARIOS:
        if plant is not None and SCENARIOS[path].params:
            raise ValueError(
                f"path = {path!r}: the scenario's events ({', '.join(SCENARIOS[path].params)}) "
                f"act on the derived plant, an external plant takes none; give the path alone, "
                f"PATHS[{path!r}]() (wmr_control.blocks.reference)"
            )
        scenario = path
        params = {**SCENARIOS[path].params, **params}
    return SampledLoop(
        path,
        sample_time=sample_time,
        params=params,
        scenario=scenario,
        compiled=compiled,
        controller=controller,
        delay=int(delay),
        sensors=Sensors() if sensors is None else sensors,
        implementation=implementation,
        plant_variant=plant_variant,
        controller_variant=controller_variant,
        tracking=tracking,
        sdot=sdot,
        switching=switching,
        plant=plant,
    )


def simulate_sampled(loop: SampledLoop, t_final: float | None = None, plant_state=None, **kwargs):
    """:meth:`SampledLoop.simulate` as a function."""
    if not isinstance(loop, SampledLoop):
        raise TypeError(f"loop must be a SampledLoop (sampled_loop), got {type(loop).__name__}")
    return loop.simulate(t_final, plant_state, **kwargs)
