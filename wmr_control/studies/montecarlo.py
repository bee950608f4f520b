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
from pathlib import Path

import numpy as np
import pandas as pd

from wmr_control.blocks.metrics import METRIC_NAMES
from wmr_control.loop.scenarios import get_scenario

__all__ = [
    "DEFAULT_SPREAD",
    "INITIAL_KEYS",
    "monte_carlo",
    "summary",
    "figures",
]

#: ±25 % uniform on the plant's mass properties (the paper's uncertainty).
DEFAULT_SPREAD = {"plant_M": 0.25, "plant_I": 0.25, "plant_I_w": 0.25}
#: Sampled keys that set the robot's initial state instead of a parameter.
INITIAL_KEYS = ("initial_x", "initial_y", "initial_psi", "initial_v", "initial_psidot")
STATUS_OK = "ok"


def _sampler(spec, default: float, key: str) -> Callable:
    """``rng, n -> values`` for one key."""
    if callable(spec):
        return spec
    if isinstance(spec, (int, float, np.number)) and not isinstance(spec, bool):
        width = float(spec)
        if not (math.isfinite(width) and 0 <= width < 1):
            raise ValueError(
                f"spread[{key!r}] = {spec!r} is invalid: a relative half-width in [0, 1)"
            )
        return lambda rng, n: default * rng.uniform(1 - width, 1 + width, n)
    if isinstance(spec, tuple) and len(spec) == 3 and spec[0] in ("uniform", "normal"):
        kind, a, b = spec
        if kind == "uniform":
            if not (a < b):
                raise ValueError(f"distributions[{key!r}] = {spec!r}: needs low < high")
            return lambda rng, n: rng.uniform(a, b, n)
        if not b > 0:
            raise ValueError(f"distributions[{key!r}] = {spec!r}: needs a standard deviation > 0")
        return lambda rng, n: rng.normal(a, b, n)
    raise ValueError(
        f"distributions[{key!r}] = {spec!r} is invalid: give ('uniform', low, high), "
        "('normal', mean, std) or a callable (rng, n) -> values"
    )


def draw_samples(
    loop,
    plant_state,
    samples: int,
    *,
    spread: Mapping | None,
    distributions: Mapping | None,
    seed: int,
) -> pd.DataFrame:
    """Every sample, drawn in one fixed order from one generator."""
    if not (isinstance(samples, (int, np.integer)) and samples > 0):
        raise ValueError(f"samples = {samples!r} is invalid: must be a positive integer")
    specs: dict = {}
    for key, spec in dict(DEFAULT_SPREAD if spread is None else spread).items():
        specs[key] = ("spread", spec)
    for key, spec in dict(distributions or {}).items():
        specs[key] = ("dist", spec)
    rng = np.random.default_rng(seed)
    columns = {"sample": np.arange(samples)}
    for key in sorted(specs):
        if key in INITIAL_KEYS:
            default = float(plant_state[INITIAL_KEYS.index(key)])
        elif key in loop.params:
            default = loop.params[key]
            if not isinstance(default, (int, float)):
                raise ValueError(f"{key!r}: only scalar parameters can be sampled")
        else:
            raise ValueError(
                f"{key!r} is not a parameter of this loop nor one of {INITIAL_KEYS}; "
                f"parameters: {sorted(loop.params)}"
            )
        values = np.asarray(_sampler(specs[key][1], float(default), key)(rng, samples), float)
        if values.shape != (samples,) or not np.all(np.isfinite(values)):
            raise ValueError(f"{key!r}: the sampler must give {samples} finite values")
        columns[key] = values
    return pd.DataFrame(columns)


def _run_chunk(loop, plant_state, frame: pd.DataFrame, options: dict) -> pd.DataFrame:
    """Run the samples of ``frame`` (one chunk) on the batch engine."""
    from wmr_control.loop.closed_loop import initial_state
    from wmr_control.studies.batch import run_batch

    keys = [c for c in frame.columns if c != "sample"]
    x0s, overrides = [], []
    for row in frame.itertuples(index=False):
        values = dict(zip(frame.columns, row))
        state = list(plant_state)
        params = {}
        for key in keys:
            if key in INITIAL_KEYS:
                state[INITIAL_KEYS.index(key)] = float(values[key])
            else:
                params[key] = float(values[key])
        x0s.append(initial_state(loop, state, params, gain0=options.get("gain0")))
        overrides.append(params)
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
    return json.dumps(settings, sort_keys=True, default=repr)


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
    method: str = "RK45",
    rtol: float = 1e-5,
    atol: float = 1e-7,
    fixed_step: float = 1e-3,
    gain0: float | None = None,
    chunk_size: int = 250,
    client=None,
    checkpoint: str | Path | None = None,
    progress: bool = False,
) -> pd.DataFrame:
    """Monte Carlo runs of one scenario and controller.

    Parameters
    ----------
    scenario : {"sim1", "sim2"} or Scenario
    controller : {"oasmc", "asmc"}
    samples : int
        Number of runs.
    spread : dict, optional
        Relative half-widths of uniform distributions around the defaults,
        by parameter key; default :data:`DEFAULT_SPREAD` (±25 % on the
        plant's mass properties). ``{}`` for none.
    distributions : dict, optional
        Other distributions by key: ``("uniform", low, high)``,
        ``("normal", mean, std)`` or a callable ``(rng, n) -> values``.
        Keys are the loop's parameters or :data:`INITIAL_KEYS` (the robot's
        initial pose and speeds, absolute values).
    seed : int
        Seed of the one generator that draws every sample (in sorted key
        order): the same seed gives the same table for any ``chunk_size``,
        worker count or resumption.
    t_final : float, optional
        Default: the scenario's.
    params : dict, optional
        Fixed overrides for every run.
    method, rtol, atol, fixed_step
        Batch integrator (:func:`wmr_control.studies.batch.run_batch`).
    gain0 : float, optional
        Initial adaptive gains (:func:`wmr_control.loop.closed_loop.initial_state`).
    chunk_size : int
        Runs per chunk (one batch call, or one Dask task).
    client : distributed.Client, optional
        Send the chunks to this cluster's workers; without it, all local
        cores run each chunk.
    checkpoint : path, optional
        A folder: every finished chunk is saved there and reused when the
        same study (same settings) is run again.
    progress : bool
        Show a tqdm progress bar (chunks, with ETA).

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
    from wmr_control.loop.closed_loop import closed_loop

    sc = get_scenario(scenario)
    t_final = float(sc.t_final if t_final is None else t_final)
    if not (isinstance(chunk_size, (int, np.integer)) and chunk_size > 0):
        raise ValueError(f"chunk_size = {chunk_size!r} is invalid: must be a positive integer")
    fixed = {**sc.params, **dict(params or {})}
    loop = closed_loop(sc.path, controller=controller, params=fixed, fused=True)
    table = draw_samples(
        loop, sc.plant_state, samples, spread=spread, distributions=distributions, seed=seed
    )
    options = {
        "t_final": t_final,
        "method": method,
        "rtol": rtol,
        "atol": atol,
        "fixed_step": fixed_step,
        "gain0": gain0,
    }
    chunks = [table.iloc[i : i + chunk_size] for i in range(0, len(table), chunk_size)]
    folder = Path(checkpoint) if checkpoint is not None else None
    done: dict[int, pd.DataFrame] = {}
    settings = {
        "scenario": sc.name,
        "controller": controller,
        "samples": int(samples),
        "seed": int(seed),
        "chunk_size": int(chunk_size),
        "spread": dict(DEFAULT_SPREAD if spread is None else spread),
        "distributions": {k: repr(v) for k, v in dict(distributions or {}).items()},
        "params": fixed,
        **options,
    }
    if folder is not None:
        done = _load_checkpoint(folder, settings, len(chunks))
    todo = [k for k in range(len(chunks)) if k not in done]
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(
            total=len(chunks), initial=len(done), unit="chunk", desc=f"{sc.name} {controller}"
        )

    def finished(k: int, frame: pd.DataFrame) -> None:
        done[k] = frame
        if folder is not None:
            _save_chunk(folder, k, frame)
        if bar is not None:
            bar.update(1)

    if client is None:
        for k in todo:
            finished(k, _run_chunk(loop, sc.plant_state, chunks[k], options))
    else:
        from distributed import as_completed

        futures = {
            client.submit(_run_chunk, loop, sc.plant_state, chunks[k], options, pure=False): k
            for k in todo
        }
        for future in as_completed(futures):
            finished(futures[future], future.result())
    if bar is not None:
        bar.close()
    out = pd.concat([done[k] for k in range(len(chunks))], ignore_index=True)
    out.insert(1, "controller", controller)
    return out


def _save_chunk(folder: Path, k: int, frame: pd.DataFrame) -> None:
    from wmr_control.output.atomic import write_table

    write_table(frame, folder / f"chunk_{k:05d}.parquet")


def _load_checkpoint(folder: Path, settings: Mapping, n_chunks: int) -> dict:
    """Chunks already saved for the same study; a folder of another study is refused."""
    from wmr_control.output.atomic import atomic_write_text

    folder.mkdir(parents=True, exist_ok=True)
    stamp = folder / "study.json"
    text = _settings_text(settings)
    if stamp.exists():
        if stamp.read_text() != text:
            raise ValueError(
                f"checkpoint = {str(folder)!r} holds chunks of another study (other "
                "settings); use another folder or delete it"
            )
    else:
        atomic_write_text(stamp, text)
    done = {}
    for k in range(n_chunks):
        path = folder / f"chunk_{k:05d}.parquet"
        if path.exists():
            done[k] = pd.read_parquet(path)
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
    """``{"distributions": Figure, "effort_vs_tracking": Figure}``.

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
    for col, controller in enumerate(names):
        group = ok[ok["controller"] == controller]
        for row, (column, label) in enumerate(quantities):
            ax = axes[row, col]
            values = group[column].to_numpy()
            ax.hist(values, bins=30, color=colours.get(controller, "tab:gray"), alpha=0.8)
            median = float(np.median(values))
            ax.axvline(median, color="0.2", lw=1, ls="--")
            ax.set_title(
                f"{controller.upper()}: median {median:.4g} (n = {len(values)})", fontsize=10
            )
            ax.set_xlabel(label)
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
    return {"distributions": dist, "effort_vs_tracking": scatter}


def _controller_colours() -> dict:
    """The colour of each controller in every figure of the project."""
    from wmr_control.output.plots import CONTROLLER_STYLE

    return {name: style["color"] for name, style in CONTROLLER_STYLE.items()}
