"""Monte Carlo robustness studies on the batch engine, locally or on Dask.

:func:`monte_carlo` draws every sample up front from one seeded generator
(so the table is the same whatever the chunking or the number of workers),
cuts the samples into chunks, runs each chunk on the compiled batch engine
(:func:`wmr_control.studies.batch.run_batch`: all local cores), or sends the chunks
to the workers of a ``distributed.Client``, and returns a pandas DataFrame:
one row per sample with the sampled values, the five Table 3 integrals and
the run's status. With ``checkpoint`` a folder, every finished chunk is
saved there (atomically) and a run killed half-way resumes from the chunks
already saved.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from wmr_control.blocks.metrics import METRIC_NAMES
from wmr_control.core.extras import require
from wmr_control.loop.scenarios import get_scenario

__all__ = [
    "DEFAULT_SPREAD",
    "INITIAL_KEYS",
    "ClusterError",
    "monte_carlo",
    "named",
    "prepare_study",
    "run_study",
    "summary",
    "figures",
]

#: ±25 % uniform on the plant's mass properties (the paper's uncertainty).
DEFAULT_SPREAD = {"plant_M": 0.25, "plant_I": 0.25, "plant_I_w": 0.25}
#: Sampled keys that set the robot's initial state instead of a parameter.
INITIAL_KEYS = ("initial_x", "initial_y", "initial_psi", "initial_v", "initial_psidot")
STATUS_OK = "ok"
#: The named distributions: ``(name, a, b)``.
DISTRIBUTIONS = ("uniform", "loguniform", "normal")


def _real(value) -> bool:
    """A real number, never a bool or a string."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_)
    )


def _check_real(name: str, value, *, low=None, high=None, low_open=False) -> float:
    """``value`` as a finite float, or ValueError naming ``name``, the value
    and the allowed range."""
    rng = ""
    if low is not None:
        rng = f" {'>' if low_open else '>='} {low:g}"
    if high is not None:
        rng += f"{' and' if rng else ''} <= {high:g}"
    if not _real(value) or not math.isfinite(float(value)):
        raise ValueError(f"{name} = {value!r} is invalid: must be a finite real number{rng}")
    v = float(value)
    if low is not None and (v <= low if low_open else v < low):
        raise ValueError(f"{name} = {value!r} is invalid: must be{rng}")
    if high is not None and v > high:
        raise ValueError(f"{name} = {value!r} is invalid: must be{rng}")
    return v


def _check_int(name: str, value, low: int) -> int:
    if not (isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))):
        raise ValueError(f"{name} = {value!r} is invalid: must be an integer >= {low}")
    if value < low:
        raise ValueError(f"{name} = {value!r} is invalid: must be an integer >= {low}")
    return int(value)


def named(name: str, sampler: Callable) -> tuple:
    """A callable distribution with a stable name, so that a study using it
    can resume: ``distributions={"plant_M": named("my-mass-v1", f)}``
    (``f(rng, n) -> n values``). Give a new name when ``f`` changes; the
    loaded chunks are also checked against the values drawn again."""
    if not (isinstance(name, str) and name.strip()):
        raise ValueError(f"named: name = {name!r} is invalid: must be a non-empty string")
    if not callable(sampler):
        raise ValueError(f"named({name!r}): {sampler!r} is not callable")
    return ("callable", name, sampler)


def _callable_identity(fn) -> str | None:
    """A name that means the same function in another process: a
    module-level function's ``module.qualname``; None for a lambda or a
    closure."""
    qual = getattr(fn, "__qualname__", None)
    module = getattr(fn, "__module__", None)
    if not qual or not module or "<" in qual:
        return None
    return f"{module}.{qual}"


def _sampler(spec, default: float, key: str, kind: str) -> tuple[Callable, object]:
    """``(rng, n -> values, identity)`` for one key (``kind``: "spread" or
    "distributions", for messages)."""
    where = f"{kind}[{key!r}]"
    if kind == "spread":
        width = _check_real(where, spec, low=0.0)
        if not width < 1:
            raise ValueError(f"{where} = {spec!r} is invalid: a relative half-width in [0, 1)")
        if default == 0 and width > 0:
            raise ValueError(
                f"{where} = {spec!r} is invalid: the default of {key!r} is 0, so a relative "
                f"spread is no spread; give distributions={{{key!r}: ('uniform', low, high)}}"
            )
        return (lambda rng, n: default * rng.uniform(1 - width, 1 + width, n)), width
    if callable(spec):
        ident = _callable_identity(spec)
        return spec, ("callable", ident)
    if isinstance(spec, tuple) and len(spec) == 3 and spec[0] == "callable" and callable(spec[2]):
        return spec[2], ("callable", f"named:{spec[1]}")
    if isinstance(spec, tuple) and len(spec) == 3 and spec[0] in DISTRIBUTIONS:
        kind_, a, b = spec
        a = _check_real(f"{where}[1]", a)
        b = _check_real(f"{where}[2]", b)
        if kind_ in ("uniform", "loguniform"):
            if not (a < b):
                raise ValueError(f"{where} = {spec!r}: needs low < high")
            if kind_ == "loguniform":
                if not a > 0:
                    raise ValueError(f"{where} = {spec!r}: needs 0 < low < high")
                la, lb = math.log(a), math.log(b)
                return (lambda rng, n: np.exp(rng.uniform(la, lb, n))), ("loguniform", a, b)
            return (lambda rng, n: rng.uniform(a, b, n)), ("uniform", a, b)
        if not b > 0:
            raise ValueError(f"{where} = {spec!r}: needs a standard deviation > 0")
        return (lambda rng, n: rng.normal(a, b, n)), ("normal", a, b)
    raise ValueError(
        f"{where} = {spec!r} is invalid: give ('uniform', low, high), ('loguniform', low, "
        "high), ('normal', mean, std), a callable (rng, n) -> values, or named(name, callable)"
    )


def _specs(spread, distributions) -> dict:
    if spread is not None and not isinstance(spread, Mapping):
        raise ValueError(f"spread = {spread!r} is invalid: a dict of relative half-widths by key")
    if distributions is not None and not isinstance(distributions, Mapping):
        raise ValueError(f"distributions = {distributions!r} is invalid: a dict by key")
    specs: dict = {}
    for key, spec in dict(DEFAULT_SPREAD if spread is None else spread).items():
        specs[key] = ("spread", spec)
    for key, spec in dict(distributions or {}).items():
        if key in specs and spread is not None:
            raise ValueError(f"{key!r} is in both spread and distributions: give it once")
        specs[key] = ("distributions", spec)
    return specs


def draw_samples(
    loop,
    plant_state,
    samples: int,
    *,
    spread: Mapping | None,
    distributions: Mapping | None,
    seed: int,
    identities: dict | None = None,
) -> pd.DataFrame:
    """Every sample, drawn in one fixed order from one generator
    (``identities``, if given, receives what identifies each key's
    distribution)."""
    samples = _check_int("samples", samples, 1)
    seed = _check_int("seed", seed, 0)
    specs = _specs(spread, distributions)
    rng = np.random.default_rng(seed)
    columns = {"sample": np.arange(samples)}
    for key in sorted(specs):
        if not isinstance(key, str):
            raise ValueError(f"{key!r}: sampled keys are parameter names (strings)")
        if key in INITIAL_KEYS:
            default = float(plant_state[INITIAL_KEYS.index(key)])
        elif key in loop.params:
            default = loop.params[key]
            if not _real(default):
                raise ValueError(
                    f"{key!r}: only real scalar parameters can be sampled (its default is "
                    f"{default!r})"
                )
        else:
            raise ValueError(
                f"{key!r} is not a parameter of this loop nor one of {INITIAL_KEYS}; "
                f"parameters: {sorted(loop.params)}"
            )
        kind, spec = specs[key]
        fn, ident = _sampler(spec, float(default), key, kind)
        if identities is not None:
            identities[key] = (kind, ident)
        raw = fn(rng, samples)
        values = np.asarray(raw)
        if values.dtype.kind not in "iuf" or values.shape != (samples,):
            raise ValueError(
                f"{kind}[{key!r}]: the sampler must give {samples} real numbers, got "
                f"{values.dtype} of shape {values.shape}"
            )
        values = values.astype(float)
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise ValueError(
                f"{kind}[{key!r}]: sample {int(bad[0])} is {values[bad[0]]!r}: the sampler must "
                "give finite values"
            )
        columns[key] = values
    return pd.DataFrame(columns)


def _sample_dicts(plant_state, frame: pd.DataFrame):
    """``(robot state, parameter overrides)`` of each sample of ``frame``."""
    keys = [c for c in frame.columns if c != "sample"]
    columns = {k: frame[k].to_numpy(dtype=float) for k in keys}
    for i in range(len(frame)):
        state = list(plant_state)
        params = {}
        for key in keys:
            if key in INITIAL_KEYS:
                state[INITIAL_KEYS.index(key)] = float(columns[key][i])
            else:
                params[key] = float(columns[key][i])
        yield state, params


def _inputs(loop, plant_state, frame: pd.DataFrame, gain0):
    """Initial states and parameter overrides of the samples of ``frame``."""
    from wmr_control.loop.closed_loop import initial_state

    x0s, overrides = [], []
    for state, params in _sample_dicts(plant_state, frame):
        x0s.append(initial_state(loop, state, params, gain0=gain0))
        overrides.append(params)
    return x0s, overrides


def validate_samples(loop, plant_state, table: pd.DataFrame, gain0=None, t_final=None) -> None:
    """Check every sample before the first run; ValueError naming the first
    invalid sample, its values and what is wrong."""
    from wmr_control.loop.closed_loop import initial_state
    from wmr_control.studies.batch import _validate

    keys = [c for c in table.columns if c != "sample"]
    sampled_state = any(k in INITIAL_KEYS for k in keys)
    base = dict(loop.params)
    if hasattr(loop, "run_values"):  # a sampled loop: its values and its samples
        from wmr_control.loop.sampled import MAX_BATCH_SAMPLES, check_samples

        def check(params):
            values = loop.run_values(params)
            if t_final is not None:
                check_samples(values.sample_time, t_final, MAX_BATCH_SAMPLES)

    else:

        def check(params):
            return _validate(loop.definition, {**base, **params})

    for k, (state, params) in enumerate(_sample_dicts(plant_state, table)):
        try:
            check(params)
            if sampled_state or k == 0:
                initial_state(loop, state, params, gain0=gain0)
        except (ValueError, TypeError) as exc:
            values = ", ".join(f"{key} = {float(table[key].iloc[k]):.6g}" for key in keys)
            raise ValueError(
                f"sample {int(table['sample'].iloc[k])} ({values}) is invalid: {exc}"
            ) from None


def _run_chunk(loop, plant_state, frame: pd.DataFrame, options: dict) -> pd.DataFrame:
    """Run the samples of ``frame`` (one chunk) on the batch engine."""
    from wmr_control.studies.batch import run_batch

    x0s, overrides = _inputs(loop, plant_state, frame, options.get("gain0"))
    res = run_batch(
        loop,
        np.array(x0s),
        overrides,
        t_final=options["t_final"],
        method=options["method"],
        rtol=options["rtol"],
        atol=options["atol"],
        fixed_step=options["fixed_step"],
    )
    out = frame.copy()
    for j, name in enumerate(METRIC_NAMES):
        out[name] = res.metrics[:, j]
    out["status"] = [STATUS_OK if s == 0 else m for s, m in zip(res.status, res.messages)]
    out["t_stop"] = res.t_stop
    out["rhs_calls"] = res.rhs_calls
    return out


def _settings_text(settings: Mapping) -> str:
    return json.dumps(settings, sort_keys=True, default=repr, indent=1)


#: With workers connected, how long the first chunk of a study may take
#: before it counts as no progress (cold workers import and compile, 5-60 s;
#: far more on a loaded machine).
COLD_START = 600.0


class ClusterError(RuntimeError):
    """A Dask cluster stopped making progress (no worker, or no chunk finished
    within the timeout) or was lost; the finished chunks are saved."""


@dataclass
class Study:
    """A Monte Carlo study checked and drawn, not yet run (:func:`prepare_study`)."""

    scenario: object
    controller: str
    loop: object
    table: pd.DataFrame
    chunks: list
    options: dict
    settings: dict
    folder: Path | None
    done: dict = field(default_factory=dict)


def prepare_study(
    scenario="sim1",
    controller: str = "oasmc",
    samples: int = 1000,
    *,
    spread: Mapping | None = None,
    distributions: Mapping | None = None,
    seed: int = 0,
    t_final: float | None = None,
    params: Mapping | None = None,
    method: str | None = None,
    rtol: float = 1e-5,
    atol: float = 1e-7,
    fixed_step: float = 1e-3,
    gain0: float | None = None,
    chunk_size: int = 250,
    checkpoint: str | Path | None = None,
    robot=None,
    nominal_robot=None,
    sample_time: float | None = None,
    delay: int = 0,
    sensors=None,
) -> Study:
    """Everything :func:`monte_carlo` checks before its first run: the
    settings, every sample (drawn and validated), and the checkpoint folder
    (its identity compared, its chunks checked against the samples).
    Raises ValueError naming what is wrong; runs nothing."""
    from wmr_control.engine.cache import code_key
    from wmr_control.loop.closed_loop import closed_loop

    sc = get_scenario(scenario)
    t_final = _check_real("t_final", sc.t_final if t_final is None else t_final, low=0.0,
                          low_open=True)  # fmt: skip
    chunk_size = _check_int("chunk_size", chunk_size, 1)
    samples = _check_int("samples", samples, 1)
    seed = _check_int("seed", seed, 0)
    sampled = sample_time is not None
    methods = ("rk4",) if sampled else ("RK45", "rk4")
    method = methods[0] if method is None else method
    if method not in methods:
        where = " for a sampled loop (sample_time given)" if sampled else ""
        raise ValueError(f"method = {method!r} is invalid{where}: allowed values are {methods}")
    for key, value in (("rtol", rtol), ("atol", atol), ("fixed_step", fixed_step)):
        _check_real(key, value, low=0.0, low_open=True)
    if gain0 is not None:
        _check_real("gain0", gain0, low=0.0, low_open=True)
    fixed = {**sc.params, **dict(params or {})}
    loop = closed_loop(
        sc.path,
        controller=controller,
        params=fixed,
        fused=True,
        robot=robot,
        nominal_robot=nominal_robot,
        sample_time=sample_time,
        delay=delay,
        sensors=sensors,
    )
    if sampled:
        from wmr_control.loop.sampled import check_machine_code

        check_machine_code(loop, method, batch=True)  # what the batch engine runs, before any work
    if robot is not None and spread is None:
        # Your robot's masses and inertias, by name (±25 % like the paper's).
        from symbolic.wmr_model import wmr_model

        spread = {
            f"plant_{n}": 0.25
            for n in wmr_model(robot).mass_properties
            if loop.params.get(f"plant_{n}", 0.0) != 0.0  # a zero stays zero
        }
    if not isinstance(controller, str):
        controller = controller.name
    identities: dict = {}
    table = draw_samples(
        loop,
        sc.plant_state,
        samples,
        spread=spread,
        distributions=distributions,
        seed=seed,
        identities=identities,
    )
    validate_samples(loop, sc.plant_state, table, gain0, t_final)
    options = {
        "t_final": t_final,
        "method": method,
        "rtol": float(rtol),
        "atol": float(atol),
        "fixed_step": float(fixed_step),
        "gain0": gain0,
    }
    chunks = [table.iloc[i : i + chunk_size] for i in range(0, len(table), chunk_size)]
    folder = Path(checkpoint) if checkpoint is not None else None
    settings = {
        "format": "wmr-control montecarlo study 2",
        "scenario": sc.name,
        "controller": controller,
        "samples": samples,
        "seed": seed,
        "chunk_size": chunk_size,
        "sampled": {k: list(v) if isinstance(v, tuple) else v for k, v in identities.items()},
        "params": fixed,
        **options,
        "code": code_key(),
        **({"robot": repr(robot)} if robot is not None else {}),
        **({"nominal_robot": repr(nominal_robot)} if nominal_robot is not None else {}),
        **(
            {
                "sample_time": loop.sample_time,
                "delay": loop.delay,
                "sensors": loop.sensors.as_dict(),
            }
            if sampled
            else {}
        ),
    }
    if folder is not None:
        unnamed = [k for k, (_, ident) in identities.items() if ident == ("callable", None)]
        if unnamed:
            raise ValueError(
                f"distributions[{unnamed[0]!r}] is a lambda or a local function: a checkpointed "
                "study needs a stable name to resume; use "
                f"distributions={{{unnamed[0]!r}: named('my-name', f)}}"
            )
    study = Study(sc, controller, loop, table, chunks, options, settings, folder)
    if folder is not None:
        study.done = _load_checkpoint(folder, settings, chunks)
    return study


def run_study(
    study: Study,
    *,
    client=None,
    progress: bool = False,
    cluster_timeout: float = 120.0,
    on_chunk: Callable | None = None,
) -> pd.DataFrame:
    """Run the chunks of a prepared study not yet done (see :func:`monte_carlo`)."""
    sc, chunks, done = study.scenario, study.chunks, study.done
    cluster_timeout = _check_real("cluster_timeout", cluster_timeout, low=0.0, low_open=True)
    todo = [k for k in range(len(chunks)) if k not in done]
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(
            total=len(chunks),
            initial=len(done),
            unit="chunk",
            desc=f"{sc.name} {study.controller}",
        )

    def finished(k: int, frame: pd.DataFrame) -> None:
        done[k] = frame
        if study.folder is not None:
            _save_chunk(study.folder, k, frame)
        if bar is not None:
            bar.update(1)
        if on_chunk is not None:
            on_chunk(k, frame)

    try:
        if client is None:
            for k in todo:
                finished(k, _run_chunk(study.loop, sc.plant_state, chunks[k], study.options))
        else:
            _run_on_cluster(study, client, todo, finished, cluster_timeout)
    finally:
        if bar is not None:
            bar.close()
    out = pd.concat([done[k] for k in range(len(chunks))], ignore_index=True)
    out.insert(1, "controller", study.controller)
    return out


def _run_on_cluster(study: Study, client, todo: list, finished, timeout: float) -> None:
    """Send the chunks to the cluster, a few per worker at a time; stop with
    :class:`ClusterError` when no worker is there, or no chunk finishes, for
    ``timeout`` seconds, or when the scheduler is lost."""
    import time

    distributed = require("dask.distributed", "cluster", "Monte Carlo on a cluster")

    def n_workers() -> int:
        return len(client.nthreads())

    def lost(exc) -> ClusterError:
        return ClusterError(
            f"the Dask scheduler {getattr(client, 'scheduler', None) and client.scheduler.address}"
            f" was lost ({type(exc).__name__}: {exc}); {len(study.done)} of "
            f"{len(study.chunks)} chunks are saved: run the same command to resume"
        )

    sc, loop, options = study.scenario, study.loop, study.options
    queue = list(todo)
    running: dict = {}
    last = time.monotonic()
    finished_any = False
    while queue or running:
        if client.status not in ("running", "connecting", "newly-created"):
            raise lost(RuntimeError(f"client status {client.status!r}"))
        try:
            workers = n_workers()
        except Exception as exc:  # the scheduler does not answer
            raise lost(exc) from None
        room = 2 * max(1, workers) - len(running)
        while queue and room > 0:
            k = queue.pop(0)
            future = client.submit(_run_chunk, loop, sc.plant_state, study.chunks[k], options,
                                   pure=False)  # fmt: skip
            running[future] = k
            room -= 1
        try:
            ready = distributed.wait(list(running), timeout=1.0, return_when="FIRST_COMPLETED")
            now_done = [f for f in ready.done if f in running]
        except TimeoutError:
            now_done = []
        for future in now_done:
            k = running.pop(future)
            if future.status == "error":
                exc = future.exception()
                if type(exc).__name__ == "KilledWorker":
                    raise ClusterError(
                        f"cluster: chunk {k} was on every worker that died ({exc}); "
                        f"{len(study.done)} of {len(study.chunks)} chunks are saved: run the "
                        "same command to resume"
                    ) from None
            finished(k, future.result())
            last = time.monotonic()
            finished_any = True
        if now_done:
            continue
        # Until this study's first chunk finishes, cold workers may still be
        # importing and compiling: no progress is judged over COLD_START.
        limit = timeout if finished_any or workers == 0 else max(timeout, COLD_START)
        if time.monotonic() - last >= limit:
            for future in running:
                future.cancel()
            why = "no worker is connected" if workers == 0 else (
                f"no chunk finished on {workers} worker(s)"
            )  # fmt: skip
            raise ClusterError(
                f"cluster: {why} for {limit:g} s (--cluster-timeout); {len(study.done)} of "
                f"{len(study.chunks)} chunks are saved: run the same command to resume"
            )


def monte_carlo(
    scenario="sim1",
    controller: str = "oasmc",
    samples: int = 1000,
    *,
    spread: Mapping | None = None,
    distributions: Mapping | None = None,
    seed: int = 0,
    t_final: float | None = None,
    params: Mapping | None = None,
    method: str | None = None,
    rtol: float = 1e-5,
    atol: float = 1e-7,
    fixed_step: float = 1e-3,
    gain0: float | None = None,
    chunk_size: int = 250,
    client=None,
    checkpoint: str | Path | None = None,
    progress: bool = False,
    cluster_timeout: float = 120.0,
    on_chunk: Callable | None = None,
    robot=None,
    nominal_robot=None,
    sample_time: float | None = None,
    delay: int = 0,
    sensors=None,
) -> pd.DataFrame:
    """Monte Carlo runs of one scenario and controller.

    Parameters
    ----------
    scenario : {"sim1", "sim2"} or Scenario
    controller : {"oasmc", "asmc"} or NonlinearIOSystem
        A built-in controller, or a declared block of your own (its name is
        the table's ``controller``).
    robot, nominal_robot : symbolic.robot.Robot, optional
        Your robot (Python or URDF) and the controller's model of it; the
        default spread is then ±25 % on its masses and inertias, by name
        (``plant_m_platform``, ``plant_Izz_platform`` …).
    samples : int
        Number of runs.
    spread : dict, optional
        Relative half-widths of uniform distributions around the defaults,
        by parameter key; default :data:`DEFAULT_SPREAD` (±25 % on the
        plant's mass properties). ``{}`` for none. A key whose default is 0
        is refused (give it a distribution).
    distributions : dict, optional
        Other distributions by key: ``("uniform", low, high)``,
        ``("loguniform", low, high)``, ``("normal", mean, std)``, a callable
        ``(rng, n) -> values``, or
        :func:`named` ``(name, callable)`` (a checkpointed study with a
        callable needs a stable name: a module-level function's, or
        :func:`named`). Keys are the loop's parameters or
        :data:`INITIAL_KEYS` (the robot's initial pose and speeds, absolute
        values).
    seed : int
        Seed (>= 0) of the one generator that draws every sample (in sorted
        key order): the same seed gives the same table for any
        ``chunk_size``, worker count or resumption.
    t_final : float, optional
        Default: the scenario's.
    params : dict, optional
        Fixed overrides for every run.
    method, rtol, atol, fixed_step
        Batch integrator (:func:`wmr_control.studies.batch.run_batch`);
        default ``"RK45"`` (``"rk4"``, steps of at most ``fixed_step``, for a
        sampled loop).
    sample_time : float, optional
        Run the controller as it runs on a robot: the sampled-data loop
        (``closed_loop(..., sample_time=Ts)``, ``docs/embedded.md``), every
        run on the batch engine. ``sample_time`` is then a parameter like
        any other: ``distributions={"sample_time": ("loguniform", 0.002,
        0.02)}`` samples it (a run's last sample interval is cut at
        ``t_final`` when ``t_final`` is not a whole number of its samples).
    delay, sensors
        Of the sampled loop (``delay`` 0 or 1 samples;
        :class:`wmr_control.blocks.sensors.Sensors`). The gyro's noise is a
        function of the seed and the sample index: by default every run of
        the study sees the same noise (common random numbers, so robots and
        controllers are compared on it); the seed is also the loop's
        parameter ``sensors_seed``, so ``distributions={"sensors_seed":
        named("per-run", lambda rng, n: np.arange(n))}`` gives each run its
        own noise.
    gain0 : float, optional
        Initial adaptive gains (:func:`wmr_control.loop.closed_loop.initial_state`).
    chunk_size : int
        Runs per chunk (one batch call, or one Dask task).
    client : distributed.Client, optional
        Send the chunks to this cluster's workers (two per worker at a
        time); without it, all local cores run each chunk.
    checkpoint : path, optional
        A folder: every finished chunk is saved there and reused when the
        same study (same settings and code version, ``study.json``) is run
        again; a saved chunk whose samples differ from those drawn again is
        recomputed. Another study's folder is refused; one of another code
        version is emptied (with a warning).
    progress : bool
        Show a tqdm progress bar (chunks, with ETA).
    cluster_timeout : float
        With ``client``: stop with :class:`ClusterError` when no worker is
        connected, or no chunk finishes, for this many seconds (the
        finished chunks stay saved; the same call resumes). Until the first
        chunk finishes on connected workers, which may be importing and
        compiling, no progress is judged over :data:`COLD_START` (600 s)
        when that is longer.
    on_chunk : callable, optional
        Called as ``on_chunk(k, frame)`` after chunk ``k`` is saved.

    Every setting and every sample is checked before the first run
    (:func:`prepare_study`): ValueError names the setting or the sample.

    Returns
    -------
    DataFrame
        ``sample``, the sampled keys, ``controller``, the five Table 3
        integrals (NaN for a failed run), ``status`` (``"ok"`` or what
        failed, with the time and the signal), ``t_stop``, ``rhs_calls``.

    Examples
    --------
    >>> table = monte_carlo("sim1", "asmc", samples=4, t_final=1.0, seed=1)
    >>> list(table["status"].unique())
    ['ok']
    """
    study = prepare_study(
        scenario,
        controller,
        samples,
        spread=spread,
        distributions=distributions,
        seed=seed,
        t_final=t_final,
        params=params,
        method=method,
        rtol=rtol,
        atol=atol,
        fixed_step=fixed_step,
        gain0=gain0,
        chunk_size=chunk_size,
        checkpoint=checkpoint,
        robot=robot,
        nominal_robot=nominal_robot,
        sample_time=sample_time,
        delay=delay,
        sensors=sensors,
    )
    return run_study(
        study, client=client, progress=progress, cluster_timeout=cluster_timeout,
        on_chunk=on_chunk,
    )  # fmt: skip


def _chunk_format() -> str:
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return "csv"
    return "parquet"


def _save_chunk(folder: Path, k: int, frame: pd.DataFrame) -> None:
    from wmr_control.core.atomic import write_table

    write_table(frame, folder / f"chunk_{k:05d}.{_chunk_format()}")


def _read_chunk(folder: Path, k: int) -> pd.DataFrame | None:
    for suffix in ("parquet", "csv"):
        path = folder / f"chunk_{k:05d}.{suffix}"
        if path.exists():
            if suffix == "parquet":
                require("pyarrow", "parquet", "reading Parquet chunks")
                return pd.read_parquet(path)
            return pd.read_csv(path)
    return None


def _chunk_matches(frame: pd.DataFrame, drawn: pd.DataFrame) -> bool:
    """A saved chunk holds exactly the drawn samples and every result column."""
    need = [*drawn.columns, *METRIC_NAMES, "status", "t_stop", "rhs_calls"]
    if list(frame.columns) != need or len(frame) != len(drawn):
        return False
    for column in drawn.columns:
        if not np.array_equal(frame[column].to_numpy(), drawn[column].to_numpy()):
            return False
    return True


def _differences(old: Mapping, new: Mapping) -> list[str]:
    keys = sorted(set(old) | set(new))
    return [
        f"{k}: {json.dumps(old.get(k), default=repr)} there, "
        f"{json.dumps(new.get(k), default=repr)} here"
        for k in keys
        if json.dumps(old.get(k), sort_keys=True, default=repr)
        != json.dumps(new.get(k), sort_keys=True, default=repr)
    ]


def _load_checkpoint(folder: Path, settings: Mapping, chunks: list) -> dict:
    """Chunks already saved for the same study, each checked against the
    drawn samples; another study's folder is refused, one of another code
    version emptied (module doc of :func:`monte_carlo`)."""
    import warnings

    from wmr_control.core.atomic import atomic_write_text

    folder.mkdir(parents=True, exist_ok=True)
    stamp = folder / "study.json"
    text = _settings_text(settings)
    if stamp.exists():
        try:
            old = json.loads(stamp.read_text())
        except ValueError:
            old = {}
        same = {k: v for k, v in old.items() if k != "code"}
        here = {k: v for k, v in json.loads(text).items() if k != "code"}
        diff = _differences(same, here)
        if old.get("format") != settings["format"]:
            diff = []  # a study of an earlier version of this module: computed again
            old["code"] = f"format {old.get('format')!r}"
        if diff:
            raise ValueError(
                f"checkpoint = {str(folder)!r} holds chunks of another study ("
                + "; ".join(diff[:3])
                + "); use another folder or delete it"
            )
        if old.get("code") != settings["code"]:
            stale = sorted(folder.glob("chunk_*"))
            warnings.warn(
                f"checkpoint {folder}: {len(stale)} chunk(s) of another code version "
                f"({old.get('code')}, now {settings['code']}) are removed and computed again",
                stacklevel=3,
            )
            for path in stale:
                path.unlink()
            atomic_write_text(stamp, text)
    else:
        for path in folder.glob("chunk_*"):
            path.unlink()  # chunks without a study stamp: of no known study
        atomic_write_text(stamp, text)
    done = {}
    for k, drawn in enumerate(chunks):
        try:
            frame = _read_chunk(folder, k)
        except Exception as exc:  # a damaged file: computed again
            warnings.warn(
                f"checkpoint {folder}: chunk {k} unreadable ({exc}); recomputed", stacklevel=3
            )
            frame = None
        if frame is None:
            continue
        if _chunk_matches(frame, drawn.reset_index(drop=True)):
            done[k] = frame
        else:
            warnings.warn(
                f"checkpoint {folder}: chunk {k} does not hold the samples drawn now; recomputed",
                stacklevel=3,
            )
    return done


def summary(table: pd.DataFrame) -> pd.DataFrame:
    """Mean, p5, p50, p95 of each metric per controller (successful runs),
    with the count of runs and of failures."""
    rows = []
    for controller, group in table.groupby("controller", sort=False):
        ok = group[group["status"] == STATUS_OK]
        for name in METRIC_NAMES:
            values = ok[name].to_numpy()
            rows.append(
                {
                    "controller": controller,
                    "metric": name,
                    "mean": float(np.mean(values)) if values.size else math.nan,
                    "p5": float(np.percentile(values, 5)) if values.size else math.nan,
                    "p50": float(np.percentile(values, 50)) if values.size else math.nan,
                    "p95": float(np.percentile(values, 95)) if values.size else math.nan,
                    "runs": int(len(group)),
                    "failed": int(len(group) - len(ok)),
                }
            )
    return pd.DataFrame(rows)


def figures(table: pd.DataFrame) -> dict:
    """``{"distributions": Figure, "effort_vs_tracking": Figure}`` (and
    ``"sample_rate"``: both against each run's sample rate, when the study
    sampled ``sample_time``).

    The distribution of the control effort ``∫τR² + ∫τL²`` and of the
    position-tracking error ``∫q1² + ∫q2²`` per controller, and effort
    against tracking, one colour per controller (the colours of
    :mod:`wmr_control.output.plots` where it defines them).
    """
    from matplotlib.figure import Figure

    colours = _controller_colours()
    ok = table[table["status"] == STATUS_OK].copy()
    ok["effort"] = ok["int_tauR_sq"] + ok["int_tauL_sq"]
    ok["tracking"] = ok["int_q1_sq"] + ok["int_q2_sq"]
    names = list(dict.fromkeys(ok["controller"]))
    dist = Figure(figsize=(4.2 * max(1, len(names)), 6), layout="constrained")
    axes = np.atleast_2d(dist.subplots(2, max(1, len(names)), squeeze=False))
    quantities = (
        ("effort", r"control effort $\int\tau_R^2+\int\tau_L^2$ [N$^2$ m$^2$ s]"),
        ("tracking", r"position error $\int q_1^2+\int q_2^2$ [m$^2$ s]"),
    )
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    for row, (column, label) in enumerate(quantities):
        by_controller = {c: ok[ok["controller"] == c][column].to_numpy() for c in names}
        edges, log = _shared_bins(by_controller)
        for col, controller in enumerate(names):
            ax = axes[row, col]
            values = by_controller[controller]
            # Each controller's own bins (its shape stays visible), on the
            # metric's one axis (the controllers compare by eye).
            own, _ = _shared_bins({controller: values}, log=log, n=20)
            ax.hist(values, bins=own, color=colours.get(controller, "tab:gray"), alpha=0.8)
            if log:
                ax.set_xscale("log")
                ax.xaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
                ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
                ax.xaxis.set_minor_formatter(NullFormatter())
            ax.set_xlim(edges[0], edges[-1])
            median = float(np.median(values)) if values.size else math.nan
            if values.size:
                ax.axvline(median, color="0.2", lw=1, ls="--")
            ax.set_title(
                f"{controller.upper()}: median {median:.4g} (n = {len(values)})", fontsize=10
            )
            ax.set_xlabel(label + (" (log scale)" if log else ""))
            ax.set_ylabel("runs")
    dist.suptitle("Monte Carlo: distribution over the sampled robots")
    scatter = Figure(figsize=(6, 4.5), layout="constrained")
    ax = scatter.subplots()
    for controller, group in ok.groupby("controller", sort=False):
        ax.scatter(
            group["tracking"],
            group["effort"],
            s=8,
            alpha=0.6,
            color=colours.get(controller),
            label=controller.upper(),
        )
    ax.set_xlabel(r"position error $\int q_1^2+\int q_2^2$ [m$^2$ s]")
    ax.set_ylabel(r"control effort $\int\tau_R^2+\int\tau_L^2$ [N$^2$ m$^2$ s]")
    ax.set_title("Effort against tracking, one point per run")
    ax.legend(loc="best", frameon=False)
    out = {"distributions": dist, "effort_vs_tracking": scatter}
    if "sample_time" in ok and ok["sample_time"].nunique() > 1:
        out["sample_rate"] = _rate_figure(ok, quantities, colours)
    return out


def _rate_figure(ok: pd.DataFrame, quantities, colours):
    """Effort and tracking against the sample rate of each run (a study
    that samples ``sample_time``), one colour per controller."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    fig = Figure(figsize=(9, 4), layout="constrained")
    axes = fig.subplots(1, 2)
    for ax, (column, label) in zip(axes, quantities):
        for controller, group in ok.groupby("controller", sort=False):
            ax.scatter(
                1.0 / group["sample_time"],
                group[column],
                s=8,
                alpha=0.6,
                color=colours.get(controller),
                label=controller.upper(),
            )
        ax.set_xscale("log")
        ax.xaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("sample rate 1/Ts [Hz] (log scale)")
        ax.set_ylabel(label)
    axes[0].legend(loc="best", frameon=False)
    fig.suptitle("Monte Carlo of the sampled-data loop: each run's own sample rate")
    return fig


def _shared_bins(
    by_controller: Mapping, n: int = 30, log: bool | None = None
) -> tuple[np.ndarray, bool]:
    """Bin edges shared by every controller's histogram of one metric, and
    whether they are logarithmic: when every value is positive and the
    controllers' ranges (their largest values) differ by a factor of 10 or
    more, so that each distribution keeps its shape on one axis."""
    arrays = [np.asarray(v, float) for v in by_controller.values() if np.size(v)]
    if not arrays:
        return np.linspace(0.0, 1.0, n + 1), False
    every = np.concatenate(arrays)
    lo, hi = float(every.min()), float(every.max())
    if log is not None:
        log = bool(log) and lo > 0
    elif lo > 0 and len(arrays) > 1:
        tops = [float(a.max()) for a in arrays]
        log = max(tops) >= 10 * min(tops)
    else:
        log = False
    if hi <= lo:
        pad = abs(lo) * 0.05 or 0.5
        lo, hi = lo - pad, hi + pad
        if log and lo <= 0:
            log = False
    if log:
        return np.geomspace(lo / 1.05, hi * 1.05, n + 1), True
    pad = 0.02 * (hi - lo)
    return np.linspace(lo - pad, hi + pad, n + 1), False


def _controller_colours() -> dict:
    """The colour of each controller in every figure of the project."""
    from wmr_control.output.plots import CONTROLLER_STYLE

    return {name: style["color"] for name, style in CONTROLLER_STYLE.items()}
