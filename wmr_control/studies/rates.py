"""What sample rate the controllers need: Table 3 against rate and encoder.

:func:`rate_study` runs the sampled-data loop
(:func:`wmr_control.loop.sampled.sampled_loop`) of a scenario for every
controller, sample rate and encoder resolution (``None``: ideal sensors),
and the continuous loop once per controller as the reference. Each row of
its table holds the Table 3 integrals, their deviation from the continuous
values, the largest torque, and the run's status (a guard or a divergence
is a row too, not an exception).

:func:`minimum_rates` reads the table: the lowest tested rate from which
on (that rate and every faster one) a controller keeps every Table 3 entry
within a tolerance (10 %) of its continuous value. :func:`figures` draws
each metric against the rate, one line per controller and encoder, and the
torques at the slowest rate that still tracks.
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Sequence

import numpy as np

from wmr_control.core.processes import worker_pool
from wmr_control.core.signals import METRIC_NAMES

__all__ = [
    "DEFAULT_RATES",
    "DEFAULT_ENCODERS",
    "TOLERANCE",
    "rate_study",
    "minimum_rates",
    "tracking_rates",
    "figures",
    "encoder_label",
    "peak_torque",
]

DEFAULT_RATES = (50, 100, 200, 500, 1000, 2000)
DEFAULT_ENCODERS = (1024, 4096, None)
#: Relative deviation from the continuous loop accepted for every entry.
TOLERANCE = 0.10
#: A run "still tracks" when it completes and every posture-error integral
#: stays within this factor of the continuous one.
TRACKING_FACTOR = 2.0


def encoder_label(counts) -> str:
    """``"ideal"`` or ``"1024"``."""
    return "ideal" if counts is None else str(int(counts))


def peak_torque(res) -> float:
    """The largest ``|tau_R|`` or ``|tau_L|`` of a run (N m)."""
    return float(max(np.abs(res["tau_R"]).max(), np.abs(res["tau_L"]).max()))


def _outcome(res, keep: bool) -> dict:
    """The Table 3 integrals, the peak torque and the status of a completed
    run; with ``keep``, its torques (column ``_signals``, for :func:`figures`)."""
    row = {**res.metrics, "tau_max": peak_torque(res), "status": "ok"}
    if keep:
        row["_signals"] = {
            "time": res.time,
            "tau_R": np.asarray(res["tau_R"]),
            "tau_L": np.asarray(res["tau_L"]),
        }
    return row


def _run_one(job: dict) -> dict:
    from wmr_control.blocks.sensors import Sensors
    from wmr_control.core.errors import SimulationError
    from wmr_control.loop.sampled import sampled_loop

    row = {
        "scenario": job["scenario"],
        "controller": job["controller"],
        "rate_hz": float(job["rate"]),
        "sample_time": 1.0 / job["rate"],
        "encoder": encoder_label(job["encoder"]),
        "delay": job["delay"],
    }
    sensors = None
    if job["encoder"] is not None:
        sensors = Sensors(encoder_counts=int(job["encoder"]))
    try:
        loop = sampled_loop(
            job["scenario"],
            controller=job["controller"],
            sample_time=1.0 / job["rate"],
            delay=job["delay"],
            sensors=sensors,
            implementation=job["implementation"],
        )
        res = loop.simulate(job["t_final"], compiled=job.get("compiled", False))
    except SimulationError as exc:
        row.update({m: math.nan for m in METRIC_NAMES})
        row.update(status=f"failed: {exc}", tau_max=math.nan)
        return row
    return {**row, **_outcome(res, bool(job.get("keep")))}


def _continuous(scenario: str, controller: str, t_final: float) -> dict:
    from wmr_control.loop.simulate import run_scenario

    res = run_scenario(scenario, controller, t_final=t_final)
    row = {
        "scenario": scenario,
        "controller": controller,
        "rate_hz": math.inf,
        "sample_time": 0.0,
        "encoder": "continuous",
        "delay": 0,
    }
    return {**row, **_outcome(res, True)}


def rate_study(
    scenario: str = "sim1",
    controllers: Sequence[str] = ("oasmc", "asmc"),
    rates: Sequence[float] = DEFAULT_RATES,
    encoders: Sequence[int | None] = DEFAULT_ENCODERS,
    *,
    t_final: float | None = None,
    delay: int = 0,
    implementation: str = "python",
    jobs: int | None = None,
    keep_signals: bool = True,
    progress=None,
    compiled: bool = False,
):
    """Table 3 against sample rate and encoder (module doc).

    Parameters
    ----------
    scenario : {"sim1", "sim2"}
    controllers : sequence of {"oasmc", "asmc"}
    rates : sequence of float
        Sample rates (Hz); ``t_final`` must be a whole number of samples.
    encoders : sequence of int or None
        Counts per revolution; ``None``: ideal sensors.
    t_final : float, optional
        Default the scenario's (20 s).
    delay : {0, 1}
    implementation : {"python", "c"}
    jobs : int, optional
        Worker processes (default: the CPUs; 1 runs here).
    keep_signals : bool
        Keep the torques of every run (column ``_signals``) for :func:`figures`.
    progress : callable, optional
        ``progress(done, total)`` after each run.
    compiled : bool
        Run each loop as numba machine code (``SampledLoop.simulate(compiled=True)``;
        the same results to rounding, about ten times faster once compiled).

    Returns
    -------
    pandas.DataFrame
        One row per run and one ``encoder="continuous"`` row per controller:
        ``scenario, controller, rate_hz, sample_time, encoder, delay``, the
        five integrals, ``tau_max``, ``status``, and ``dev_<metric>`` (the
        relative deviation from the continuous value) and ``within`` (all
        five within :data:`TOLERANCE`).
    """
    import pandas as pd

    from wmr_control.loop.scenarios import get_scenario

    sc = get_scenario(scenario)
    t_final = sc.t_final if t_final is None else float(t_final)
    for rate in rates:
        n = t_final * rate
        if not (rate > 0 and abs(n - round(n)) < 1e-6 * max(1.0, n)):
            raise ValueError(
                f"rates: {rate!r} Hz is invalid: t_final = {t_final:g} s must be a whole number "
                "of samples"
            )
    job_list = [
        {
            "scenario": sc.name,
            "controller": c,
            "rate": float(r),
            "encoder": e,
            "delay": int(delay),
            "implementation": implementation,
            "t_final": t_final,
            "keep": keep_signals,
            "compiled": bool(compiled),
        }
        for c in controllers
        for e in encoders
        for r in rates
    ]
    rows = [_continuous(sc.name, c, t_final) for c in controllers]
    total = len(job_list)
    jobs = (os.cpu_count() or 1) if jobs is None else int(jobs)
    # Longest runs first (the fastest rates), so a pool ends together.
    order = sorted(range(total), key=lambda i: -job_list[i]["rate"])
    pool = worker_pool(min(jobs, total)) if jobs > 1 and total > 1 else None
    results: dict = {}
    with pool or contextlib.nullcontext():
        done = (pool.map if pool else map)(_run_one, [job_list[i] for i in order])
        for k, (i, row) in enumerate(zip(order, done)):
            results[i] = row
            if progress:
                progress(k + 1, total)
    rows += [results[i] for i in range(total)]
    table = pd.DataFrame(rows)
    if not keep_signals and "_signals" in table:
        table = table.drop(columns="_signals")
    return add_deviations(table)


def add_deviations(table, tolerance: float = TOLERANCE, factor: float = TRACKING_FACTOR):
    """``dev_<metric>`` (relative to the continuous row of the same
    controller), ``within`` (every entry within ``tolerance``) and ``tracks``
    (completed, every posture-error integral within ``factor`` times the
    continuous one)."""
    import pandas as pd

    table = table.copy()
    cont = table[table["encoder"] == "continuous"].set_index("controller")
    for m in METRIC_NAMES:
        base = table["controller"].map(cont[m])
        table[f"dev_{m}"] = (table[m] - base) / base
    devs = table[[f"dev_{m}" for m in METRIC_NAMES]].abs()
    table["within"] = (devs <= tolerance).all(axis=1) & (table["status"] == "ok")
    errors = [m for m in METRIC_NAMES if m.startswith("int_q")]
    ratio = pd.concat([table[m] / table["controller"].map(cont[m]) for m in errors], axis=1)
    table["tracks"] = (ratio <= factor).all(axis=1) & (table["status"] == "ok")
    return table


def minimum_rates(table, tolerance: float = TOLERANCE):
    """Per controller and encoder, where all five Table 3 entries stay within
    ``tolerance`` of the continuous loop's.

    Returns
    -------
    pandas.DataFrame
        ``controller, encoder``; ``min_rate_hz``: the lowest tested rate at
        which every entry is within tolerance (NaN: none); ``min_rate_from_hz``:
        the lowest tested rate from which on (it and every faster tested
        rate) they are (NaN: none; with quantised encoders faster sampling can
        be worse, so the two differ); ``rates_within``: every such rate
        (``"50;100"``); ``worst_dev_at_min``: the largest |deviation| at
        ``min_rate_hz``; ``best_rate_hz``, ``best_worst_dev``: the rate with
        the smallest largest deviation, and that deviation.
    """
    import pandas as pd

    table = add_deviations(table, tolerance)
    dev_cols = [f"dev_{m}" for m in METRIC_NAMES]
    rows = []
    runs = table[table["encoder"] != "continuous"]
    for (controller, encoder), group in runs.groupby(["controller", "encoder"], sort=False):
        group = group.sort_values("rate_hz")
        ok = group["within"].to_numpy()
        rates = group["rate_hz"].to_numpy()
        worst = group[dev_cols].abs().max(axis=1).to_numpy()
        worst = np.where(group["status"].to_numpy() == "ok", worst, np.inf)
        within = [float(r) for r, good in zip(rates, ok) if good]
        first = next((i for i in range(len(ok)) if ok[i]), None)
        first_from = next((i for i in range(len(ok)) if ok[i:].all()), None)
        best = int(np.argmin(worst))
        rows.append(
            {
                "controller": controller,
                "encoder": encoder,
                "min_rate_hz": math.nan if first is None else float(rates[first]),
                "min_rate_from_hz": math.nan if first_from is None else float(rates[first_from]),
                "rates_within": ";".join(f"{r:g}" for r in within),
                "worst_dev_at_min": math.nan if first is None else float(worst[first]),
                "best_rate_hz": float(rates[best]),
                "best_worst_dev": float(worst[best]),
            }
        )
    return pd.DataFrame(rows)


def tracking_rates(table, factor: float = TRACKING_FACTOR) -> dict:
    """The slowest tested rate at which each controller (ideal sensors
    first, else any encoder) completes and keeps every posture-error integral
    within ``factor`` of the continuous one: ``{controller: (rate, encoder)}``."""
    out = {}
    table = add_deviations(table, factor=factor)
    runs = table[(table["encoder"] != "continuous") & table["tracks"]]
    for controller, group in runs.groupby("controller", sort=False):
        keys = [
            (r, 0 if e == "ideal" else 1, e) for r, e in zip(group["rate_hz"], group["encoder"])
        ]
        rate, _, encoder = min(keys)
        out[controller] = (float(rate), str(encoder))
    return out


def figures(table, scenario: str = "sim1") -> dict:
    """``{"metrics": Figure, "torques": Figure}`` (module doc)."""
    import matplotlib.pyplot as plt

    from wmr_control.core.signals import METRICS, metric_label

    runs = add_deviations(table)
    runs = runs[runs["encoder"] != "continuous"]
    cont = table[table["encoder"] == "continuous"].set_index("controller")
    controllers = list(dict.fromkeys(table["controller"]))
    encoders = list(dict.fromkeys(runs["encoder"]))
    colors = {c: f"C{i}" for i, c in enumerate(controllers)}
    styles = ["-", "--", ":", "-."]
    markers = ["o", "s", "^", "D"]
    fig, axes = plt.subplots(2, 3, figsize=(14, 8), constrained_layout=True)
    axes = axes.ravel()
    for ax, m in zip(axes, METRIC_NAMES):
        # The axis spans the runs that track; runs off it (lost tracking)
        # are drawn as crosses on its upper edge.
        shown = runs.loc[runs["tracks"], m].dropna()
        values = np.concatenate([shown.to_numpy(), cont[m].to_numpy()])
        top = float(values.max()) * 2.0 if values.size else None
        bottom = float(values.min()) / 1.5 if values.size else None
        for c in controllers:
            for j, e in enumerate(encoders):
                g = runs[(runs["controller"] == c) & (runs["encoder"] == e)].sort_values("rate_hz")
                y = g[m].to_numpy(dtype=float)
                off = ~np.isfinite(y) | ((y > top) if top is not None else False)
                ax.plot(
                    g["rate_hz"],
                    np.where(off, top if top is not None else np.nan, y),
                    linestyle=styles[j % 4],
                    marker=markers[j % 4],
                    color=colors[c],
                    label=f"{c.upper()}, encoder {e}",
                )
                if off.any():
                    ax.plot(
                        g["rate_hz"].to_numpy()[off],
                        np.full(int(off.sum()), top),
                        "x",
                        color=colors[c],
                        markersize=10,
                        clip_on=False,
                    )
        if top is not None:
            ax.set_ylim(bottom, top)
            if c in cont.index:
                base = cont.loc[c, m]
                ax.axhline(base, color=colors[c], linewidth=0.8, alpha=0.6)
                ax.axhspan(base * 0.9, base * 1.1, color=colors[c], alpha=0.08)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("sample rate (Hz)")
        ax.set_ylabel(f"{metric_label(m, 'math')} ({METRICS[m][4]})")
        ax.set_title(metric_label(m, "math"))
        ax.grid(True, which="both", alpha=0.3)
    axes[-1].axis("off")
    handles, labels = axes[0].get_legend_handles_labels()
    axes[-1].legend(handles, labels, loc="center", title="lines: sampled loop")
    axes[-1].text(
        0.5,
        0.02,
        "thin line and band: continuous loop ±10 %\nx on the upper edge: off scale (tracking lost)",
        ha="center",
        transform=axes[-1].transAxes,
    )
    fig.suptitle(f"{scenario}: Table 3 against the controller's sample rate")

    chosen = tracking_rates(table)
    fig2, axes2 = plt.subplots(
        len(controllers),
        3,
        figsize=(15, 3.8 * len(controllers)),
        squeeze=False,
        constrained_layout=True,
    )
    for i, c in enumerate(controllers):
        if c not in chosen:
            for ax in axes2[i]:
                ax.text(0.5, 0.5, f"{c.upper()}: no tested rate tracks", ha="center")
            continue
        rate, _ = chosen[c]
        base = cont.loc[c, "_signals"] if "_signals" in cont else None
        same_rate = runs[(runs["controller"] == c) & (runs["rate_hz"] == rate)]
        for col, (side, window) in enumerate(
            (("tau_R", None), ("tau_L", None), ("tau_R", (7.5, 10.0)))
        ):
            ax = axes2[i, col]
            for j, (_, row) in enumerate(same_rate.iterrows()):
                sig = row.get("_signals")
                if not isinstance(sig, dict):
                    continue
                ax.step(
                    sig["time"],
                    sig[side],
                    where="post",
                    linewidth=0.9,
                    color=f"C{j + 2}" if row["encoder"] != "ideal" else colors[c],
                    alpha=1.0 if row["encoder"] == "ideal" else 0.55,
                    label=f"{rate:g} Hz, encoder {row['encoder']} (held)",
                )
            if isinstance(base, dict):
                ax.plot(
                    base["time"], base[side], "k--", linewidth=0.9, label="continuous", zorder=5
                )
            if window is not None:
                ax.set_xlim(*window)
                ax.set_title(
                    f"{c.upper()}: {side}, {window[0]:g}-{window[1]:g} s (friction at 8 s)"
                )
            else:
                ax.set_title(f"{c.upper()}: {side} at {rate:g} Hz")
            ax.set_xlabel("t (s)")
            ax.set_ylabel(f"{side} (N m)")
            ax.grid(True, alpha=0.3)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(loc="lower right", fontsize=7)
    fig2.suptitle(
        f"{scenario}: torques at the slowest tested rate that still tracks (completes, "
        f"posture-error integrals within {TRACKING_FACTOR:g}x the continuous ones, ideal "
        "sensors first)"
    )
    return {"metrics": fig, "torques": fig2}
