"""How much grip the controllers need: Table 3 on the MuJoCo plant against friction.

:func:`slip_study` runs a scenario's path in the sampled loop twice per
controller: once on the ideal plant (the derived Gibbs–Appell model, whose
wheels cannot slip) and once per floor friction coefficient on the MuJoCo
plant (:func:`wmr_control.physics.mujoco_plant`), where the wheels slip
when the torques ask more of the floor than it gives. The controller, its
sample time and the robot are the same in every run; only the plant
differs. The scenario's events (the paper's mass and friction changes at 5
and 8 s) act on the derived plant's parameters, which MuJoCo does not have,
so both plants run the path without them: the ideal row is not the paper's
Table 3 but its event-free twin.

:func:`lowest_frictions` reads the table: per controller, the lowest tested
friction from which on (it and every higher tested one) every Table 3
entry stays within :data:`TOLERANCE` (10 %) of the ideal plant's.
:func:`figures` draws the path, the wheels' slip and the torques.
:func:`slip_monte_carlo` runs the study as a Monte Carlo over the floor's
friction and the robot's masses, in worker processes (not on Dask: the
batch Monte Carlo's cluster path varies a compiled loop's parameters,
which the MuJoCo plant has not).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence

import numpy as np

from wmr_control.core.signals import METRIC_NAMES

__all__ = [
    "DEFAULT_FRICTIONS",
    "DRAWS",
    "IDEAL",
    "KEPT_SIGNALS",
    "TOLERANCE",
    "check_frictions",
    "figures",
    "lowest_frictions",
    "slip_monte_carlo",
    "slip_study",
]

#: Floor friction coefficients (-) of the default study: dry concrete down
#: to wet tiles.
DEFAULT_FRICTIONS = (1.0, 0.5, 0.2, 0.1)
#: Relative deviation from the ideal plant accepted for every Table 3 entry.
TOLERANCE = 0.10
#: The ``plant`` column of the ideal (derived, no-slip) plant's rows.
IDEAL = "ideal"
#: Signals kept per run for :func:`figures` (m, m/s, N m).
KEPT_SIGNALS = ("xr", "yr", "x", "y", "slip_R", "slip_L", "slip_lat_R", "slip_lat_L",
                "tau_R", "tau_L")  # fmt: skip


def check_frictions(frictions: Sequence[float]) -> list[float]:
    """The friction coefficients as floats: at least one, each finite and
    ``> 0``, none twice; else a ValueError naming the value."""
    values = list(frictions)
    if not values:
        raise ValueError("frictions = []: give at least one friction coefficient (> 0)")
    out = []
    for mu in values:
        ok = isinstance(mu, (int, float)) and not isinstance(mu, bool) and math.isfinite(mu)
        if not (ok and mu > 0):
            raise ValueError(f"friction = {mu!r} is invalid: must be a finite number > 0 (-)")
        out.append(float(mu))
    if len(set(out)) != len(out):
        raise ValueError(f"frictions = {values!r}: a value is repeated")
    return out


def _run_one(job: dict) -> dict:
    """One run of the study (a worker's job): a row of the table."""
    from wmr_control import closed_loop
    from wmr_control.blocks.reference import PATHS
    from wmr_control.core.errors import SimulationError
    from wmr_control.loop.scenarios import SCENARIOS

    friction = job["friction"]
    row = {
        "controller": job["controller"],
        "plant": IDEAL if friction is None else "mujoco",
        "friction": math.inf if friction is None else float(friction),
    }
    res = None
    try:
        plant = None
        if friction is not None:
            from wmr_control.physics import mujoco_plant

            plant = mujoco_plant(job["robot"], friction=friction, timestep=job["timestep"])
        loop = closed_loop(
            PATHS[job["scenario"]](),
            controller=job["controller"],
            sample_time=job["sample_time"],
            robot=job["robot"],
            nominal_robot=job.get("nominal_robot"),
            plant=plant,
        )
        res = loop.simulate(
            job["t_final"], SCENARIOS[job["scenario"]].plant_state, ignore_errors=True
        )
        status = "ok" if res.success else f"failed: {res.message}"
        row["t_stop"] = float(res.t_stop)
    except SimulationError as exc:  # the robot does not stand, or MuJoCo blew up
        status = f"failed: {exc}"
        row["t_stop"] = float(exc.time) if exc.time is not None else math.nan
    ok = status == "ok"
    row.update({m: res.metrics[m] if ok else math.nan for m in METRIC_NAMES})
    row["status"] = status
    row.setdefault("t_stop", math.nan)
    if res is None:
        row.update(slip_max=math.nan, slip_lat_max=math.nan, normal_min=math.nan, tau_max=math.nan)
        return row
    signals = {"time": np.asarray(res.time)}
    for name in KEPT_SIGNALS:
        if name in res.signals:
            signals[name] = np.asarray(res[name], dtype=float)
    row["tau_max"] = float(max(np.abs(signals["tau_R"]).max(), np.abs(signals["tau_L"]).max()))
    if plant is None:  # the derived plant: no slip, and no contact to report
        row.update(slip_max=0.0, slip_lat_max=0.0, normal_min=math.nan)
    else:
        both = lambda q: np.abs(np.concatenate([signals[f"{q}_R"], signals[f"{q}_L"]]))  # noqa: E731
        row["slip_max"] = float(both("slip").max())
        row["slip_lat_max"] = float(both("slip_lat").max())
        normal = np.minimum(np.asarray(res["normal_R"]), np.asarray(res["normal_L"]))
        row["normal_min"] = float(normal.min())
    row["_signals"] = signals
    return row


def slip_study(
    scenario: str = "sim1",
    controllers: Sequence[str] = ("oasmc", "asmc"),
    frictions: Sequence[float] = DEFAULT_FRICTIONS,
    *,
    t_final: float | None = None,
    sample_time: float = 0.005,
    timestep: float = 1e-3,
    robot=None,
    jobs: int | None = None,
    progress=None,
):
    """Table 3 on the ideal plant and on MuJoCo per friction (module doc).

    Parameters
    ----------
    scenario : {"sim1", "sim2"}
        Its path and start (not its events).
    controllers : sequence of {"oasmc", "asmc"}
    frictions : sequence of float
        The floor's sliding friction coefficients (-), each finite and > 0.
    t_final : float, optional
        Final time (s), a whole number of samples; default the scenario's (20 s).
    sample_time : float
        The controller's sample time (s).
    timestep : float
        MuJoCo's timestep (s), at most half the contact's time constant
        (4 ms by default: at most 2 ms).
    robot : symbolic.robot.Robot, optional
        The robot (Python or ``load_urdf``) of both plants and of the
        controller's model; the paper's by default.
    jobs : int, optional
        Worker processes (default: the CPUs; 1 runs here).
    progress : callable, optional
        ``progress(done, total)`` after each run.

    Returns
    -------
    pandas.DataFrame
        One row per controller and plant: ``controller``, ``plant``
        (``"ideal"`` or ``"mujoco"``), ``friction`` (inf for the ideal
        plant), the five integrals, ``status``, ``slip_max`` and
        ``slip_lat_max`` (m/s, the largest longitudinal and lateral slip of
        either wheel), ``normal_min`` (N, the least load on a wheel),
        ``tau_max`` (N m), ``dev_<metric>`` (relative to the ideal row),
        ``within`` (all five within :data:`TOLERANCE`) and ``_signals``
        (:data:`KEPT_SIGNALS` with ``time``, for :func:`figures`).
    """
    import pandas as pd

    from wmr_control.loop.controller import CONTROLLERS
    from wmr_control.loop.scenarios import get_scenario

    sc = get_scenario(scenario)
    controllers = list(controllers)
    bad = [c for c in controllers if c not in CONTROLLERS]
    if bad or not controllers or len(set(controllers)) != len(controllers):
        raise ValueError(
            f"controllers = {controllers!r} is invalid: allowed values are {CONTROLLERS}, each once"
        )
    frictions = check_frictions(frictions)
    t_final = _check_t_final(sc.t_final if t_final is None else t_final, sample_time)
    robot = _robot(robot)
    common = dict(scenario=sc.name, t_final=t_final, sample_time=float(sample_time),
                  timestep=float(timestep), robot=robot)  # fmt: skip
    job_list = [
        {**common, "controller": c, "friction": mu}
        for c in controllers
        for mu in (None, *frictions)
    ]
    # MuJoCo runs first (each many times an ideal run), so the pool ends together.
    order = sorted(range(len(job_list)), key=lambda i: job_list[i]["friction"] is None)
    rows = _run_all(_run_one, job_list, jobs, progress, order)
    return _deviations(pd.DataFrame(rows))


def _check_t_final(t_final, sample_time) -> float:
    """``t_final`` (s) as a float: > 0 and a whole number of samples; else a ValueError."""
    t_final = float(t_final)
    samples = t_final / sample_time if sample_time > 0 else math.nan
    if not (t_final > 0 and abs(samples - round(samples)) < 1e-6 * max(1.0, samples)):
        raise ValueError(
            f"t_final = {t_final!r} s is invalid: must be > 0 and a whole number of samples "
            f"of {sample_time!r} s"
        )
    return t_final


def _robot(robot):
    """The robot given, or the paper's."""
    if robot is None:
        from symbolic.robot import paper_robot

        robot = paper_robot()
    return robot


def _run_all(fn, job_list: list, jobs: int | None, progress, order=None) -> list:
    """``[fn(job) for job in job_list]``, in ``jobs`` worker processes (default:
    the CPUs; 1 runs here), submitted in ``order``; ``progress(done, total)``
    after each."""
    total = len(job_list)
    jobs = (os.cpu_count() or 1) if jobs is None else int(jobs)
    if jobs <= 1 or total <= 1:
        rows = []
        for k, job in enumerate(job_list):
            rows.append(fn(job))
            if progress:
                progress(k + 1, total)
        return rows
    from wmr_control.core.processes import worker_pool

    order = list(range(total)) if order is None else list(order)
    results: dict = {}
    with worker_pool(min(jobs, total)) as pool:
        rows_in_order = pool.map(fn, [job_list[i] for i in order])
        for done, (i, row) in enumerate(zip(order, rows_in_order), start=1):
            results[i] = row
            if progress:
                progress(done, total)
    return [results[i] for i in range(total)]


def _deviations(table, tolerance: float = TOLERANCE):
    """``dev_<metric>`` relative to the ideal row of the same controller, and ``within``."""
    table = table.copy()
    ideal = table[table["plant"] == IDEAL].set_index("controller")
    for m in METRIC_NAMES:
        base = table["controller"].map(ideal[m])
        table[f"dev_{m}"] = (table[m] - base) / base
    devs = table[[f"dev_{m}" for m in METRIC_NAMES]].abs()
    table["within"] = (devs <= tolerance).all(axis=1) & (table["status"] == "ok")
    return table


def lowest_frictions(table, tolerance: float = TOLERANCE):
    """Per controller, the lowest grip at which Table 3 holds (module doc).

    Returns
    -------
    pandas.DataFrame
        ``controller``; ``lowest_friction``: the lowest tested friction from
        which on (it and every higher tested one) all five entries are within
        ``tolerance`` of the ideal plant's (NaN: not even the highest);
        ``frictions_within``: every tested friction where they are
        (``"1;0.5"``); ``worst_dev``: the largest |deviation| at
        ``lowest_friction``, and ``worst_metric``: which entry it is.
    """
    import pandas as pd

    table = _deviations(table, tolerance)
    dev_cols = [f"dev_{m}" for m in METRIC_NAMES]
    rows = []
    runs = table[table["plant"] != IDEAL]
    for controller, group in runs.groupby("controller", sort=False):
        group = group.sort_values("friction", ascending=False)
        ok = group["within"].to_numpy()
        kept = 0
        while kept < len(ok) and ok[kept]:
            kept += 1
        row = {
            "controller": controller,
            "lowest_friction": math.nan,
            "frictions_within": ";".join(
                f"{f:g}" for f, good in zip(group["friction"], ok) if good
            ),
            "worst_dev": math.nan,
            "worst_metric": "",
        }
        if kept:
            at = group.iloc[kept - 1]
            devs = at[dev_cols].abs().astype(float)
            row.update(
                lowest_friction=float(at["friction"]),
                worst_dev=float(devs.max()),
                worst_metric=METRIC_NAMES[int(np.argmax(devs.to_numpy()))],
            )
        rows.append(row)
    return pd.DataFrame(rows)


# -- Monte Carlo over friction and masses --------------------------------------------

#: The columns of a Monte Carlo's draws: the floor's friction (-), and the
#: factors on the nominal robot's platform mass, platform inertia tensor and
#: both wheels' mass and inertia tensors.
DRAWS = ("friction", "M_factor", "I_factor", "I_w_factor")


def _scaled_robot(robot, m_factor: float, i_factor: float, w_factor: float):
    """``robot`` with its platform's mass times ``m_factor``, the platform's
    inertia tensor times ``i_factor`` and each wheel's mass and inertia
    tensor times ``w_factor`` (a scaled tensor stays physical)."""
    from dataclasses import replace

    platform = replace(
        robot.platform,
        mass=robot.platform.mass * m_factor,
        inertia=tuple(i_factor * c for c in robot.platform.inertia),
    )
    wheels = {
        side: replace(w, mass=w.mass * w_factor, inertia=tuple(w_factor * c for c in w.inertia))
        for side, w in (("right_wheel", robot.right_wheel), ("left_wheel", robot.left_wheel))
    }
    return replace(robot, platform=platform, **wheels)


def _run_draw(job: dict) -> dict:
    """One Monte Carlo sample (a worker's job): the drawn robot on the ideal
    plant and on MuJoCo, the controller believing in the nominal robot."""
    robot = _scaled_robot(job["robot"], job["M_factor"], job["I_factor"], job["I_w_factor"])
    common = {**job, "robot": robot, "nominal_robot": job["robot"]}
    ideal = _run_one({**common, "friction": None})
    run = _run_one(common)
    row = {"sample": job["sample"], **{k: job[k] for k in DRAWS}}
    row["M"] = robot.platform.mass
    row["I"] = robot.platform.inertia[2]
    row["I_w"] = robot.right_wheel.inertia[1]
    row.update({m: run[m] for m in METRIC_NAMES})
    row.update(status=run["status"], t_stop=run["t_stop"], slip_max=run["slip_max"],
               normal_min=run["normal_min"], tau_max=run["tau_max"])  # fmt: skip
    row.update({f"ideal_{m}": ideal[m] for m in METRIC_NAMES})
    row["ideal_status"] = ideal["status"]
    return row


def _check_range(name: str, value, unit: str) -> tuple[float, float]:
    """``(lo, hi)`` with ``0 < lo <= hi``, both finite; else a ValueError."""
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} is invalid: give (lo, hi) ({unit})") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
        raise ValueError(
            f"{name} = {value!r} is invalid: must be finite with 0 < lo <= hi ({unit})"
        )
    return lo, hi


def slip_monte_carlo(
    controller: str = "oasmc",
    samples: int = 16,
    *,
    friction: Sequence[float] = (0.5, 5.0),
    spread: float = 0.1,
    seed: int = 0,
    scenario: str = "sim1",
    t_final: float = 2.0,
    sample_time: float = 0.005,
    timestep: float = 1e-3,
    robot=None,
    jobs: int | None = None,
    progress=None,
):
    """The slip study as a Monte Carlo: random floors and robots on MuJoCo.

    Each sample draws the floor's friction log-uniform in ``friction`` and
    three factors uniform in ``[1 - spread, 1 + spread]`` on the nominal
    robot's platform mass, platform inertia tensor and wheels' mass and
    inertia tensors (:data:`DRAWS`), all from one generator seeded with
    ``seed`` before any run, so the table depends on the seed only (not on
    ``jobs``). The drawn robot then runs the scenario's path (without its
    events, module doc) on the ideal plant and on MuJoCo, with the
    controller's model the *nominal* robot: how a controller tuned for one
    robot does on another, on a floor that may let it slip.

    Parameters
    ----------
    controller : {"oasmc", "asmc"}
    samples : int
        Number of draws, ``>= 1``.
    friction : (float, float)
        ``(lo, hi)``: the friction coefficients' range (-), ``0 < lo <= hi``.
    spread : float
        Relative half-width of the mass factors (-), ``0 <= spread < 1``.
    seed : int
        Seed of the generator (``numpy.random.default_rng``).
    scenario, t_final, sample_time, timestep, robot, jobs, progress
        As for :func:`slip_study` (``t_final`` in s, 2 s by default: sim1's
        start and hard braking, where the slip happens).

    Returns
    -------
    pandas.DataFrame
        One row per sample, in order: ``sample``, the draws (:data:`DRAWS`),
        the drawn ``M`` (kg), ``I`` (kg m^2, the platform's about z) and
        ``I_w`` (kg m^2, a wheel's about its axle), the five Table 3
        integrals on MuJoCo, ``status``, ``t_stop``, ``slip_max`` (m/s),
        ``normal_min`` (N), ``tau_max`` (N m), ``ideal_<metric>`` and
        ``ideal_status`` (the same robot on the ideal plant), ``dev_<metric>``
        (relative to it) and ``within`` (all five within
        :data:`TOLERANCE`, both runs ok).
    """
    import pandas as pd

    from wmr_control.loop.controller import CONTROLLERS
    from wmr_control.loop.scenarios import get_scenario

    sc = get_scenario(scenario)
    if controller not in CONTROLLERS:
        raise ValueError(
            f"controller = {controller!r} is invalid: allowed values are {CONTROLLERS}"
        )
    if not (isinstance(samples, int) and not isinstance(samples, bool) and samples >= 1):
        raise ValueError(f"samples = {samples!r} is invalid: must be an integer >= 1")
    lo, hi = _check_range("friction", friction, "-")
    ok = isinstance(spread, (int, float)) and not isinstance(spread, bool)
    if not (ok and math.isfinite(spread) and 0 <= spread < 1):
        raise ValueError(f"spread = {spread!r} is invalid: must be a number with 0 <= spread < 1")
    if not (isinstance(seed, int) and not isinstance(seed, bool)):
        raise ValueError(f"seed = {seed!r} is invalid: must be an integer")
    t_final = _check_t_final(t_final, sample_time)
    robot = _robot(robot)
    rng = np.random.default_rng(seed)
    draws = {"friction": np.exp(rng.uniform(math.log(lo), math.log(hi), size=samples))}
    for key in DRAWS[1:]:
        draws[key] = rng.uniform(1 - spread, 1 + spread, size=samples)
    common = dict(scenario=sc.name, controller=controller, t_final=t_final,
                  sample_time=float(sample_time), timestep=float(timestep),
                  robot=robot)  # fmt: skip
    job_list = [
        {**common, "sample": k, **{key: float(draws[key][k]) for key in DRAWS}}
        for k in range(samples)
    ]
    table = pd.DataFrame(_run_all(_run_draw, job_list, jobs, progress))
    for m in METRIC_NAMES:
        table[f"dev_{m}"] = table[m] / table[f"ideal_{m}"] - 1
    devs = table[[f"dev_{m}" for m in METRIC_NAMES]].abs()
    both_ok = (table["status"] == "ok") & (table["ideal_status"] == "ok")
    table["within"] = (devs <= TOLERANCE).all(axis=1) & both_ok
    return table


def _runs(table, controller):
    """The rows of a controller with signals: the ideal first, then by falling friction."""
    rows = table[table["controller"] == controller].sort_values("friction", ascending=False)
    return [row for _, row in rows.iterrows() if isinstance(row.get("_signals"), dict)]


#: The slip axes end here (m/s): a run that loses its grip spins its wheels
#: up until MuJoCo's state blows up, far beyond it.
SLIP_AXIS = 100.0


def _label(row) -> str:
    name = (
        "ideal plant (no slip)"
        if row["plant"] == IDEAL
        else f"MuJoCo, friction {row['friction']:g}"
    )
    return name if row["status"] == "ok" else f"{name} (failed at {row['t_stop']:.2f} s)"


def _style(row, k: int) -> dict:
    if row["plant"] == IDEAL:
        return dict(color="k", linestyle="--", linewidth=1.2, zorder=5)
    return dict(color=f"C{k}", linewidth=1.0)


def figures(table, scenario: str = "sim1") -> dict:
    """``{"path": Figure, "slip": Figure, "torques": Figure}``: per controller
    (rows), the robot's path on every plant with the reference, each wheel's
    longitudinal and the larger lateral slip, and the torques."""
    import matplotlib.pyplot as plt

    controllers = list(dict.fromkeys(table["controller"]))
    n = len(controllers)
    figs = {}

    fig, axes = plt.subplots(1, n, figsize=(6.5 * n, 5.8), squeeze=False, constrained_layout=True)
    for ax, c in zip(axes[0], controllers):
        runs = _runs(table, c)
        if runs:
            ref = runs[0]["_signals"]
            ax.plot(ref["xr"], ref["yr"], color="0.6", linewidth=3, alpha=0.6, label="reference")
        for k, row in enumerate(runs):
            sig = row["_signals"]
            ax.plot(sig["x"], sig["y"], label=_label(row), **_style(row, k))
        # The axes span the reference and the completed runs: a failed run's
        # last samples (MuJoCo's state blowing up) would fly metres away.
        shown = [runs[0]["_signals"]] if runs else []
        shown += [row["_signals"] for row in runs if row["status"] == "ok"]
        if shown:
            xs = np.concatenate([np.r_[s["x"], s["xr"]] for s in shown])
            ys = np.concatenate([np.r_[s["y"], s["yr"]] for s in shown])
            pad = 0.15 * max(np.ptp(xs), np.ptp(ys), 0.1)
            ax.set_xlim(xs.min() - pad, xs.max() + pad)
            ax.set_ylim(ys.min() - pad, ys.max() + pad)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_title(f"{c.upper()}: the robot's path (point O)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    fig.suptitle(f"{scenario}: path on the ideal plant and on MuJoCo by floor friction")
    figs["path"] = fig

    panels = (
        ("slip_R", "right wheel: r ω − its centre's forward speed", "slip (m/s)"),
        ("slip_L", "left wheel: r ω − its centre's forward speed", "slip (m/s)"),
        ("slip_lat", "sideways slip, the larger wheel's", "|lateral slip| (m/s)"),
    )
    title = f"{scenario}: wheel slip on MuJoCo by floor friction (the ideal plant's is 0)"
    figs["slip"] = _time_figure(table, controllers, panels, title, ideal=False)
    panels = (("tau_R", "right wheel's torque", "tau_R (N m)"),
              ("tau_L", "left wheel's torque", "tau_L (N m)"))  # fmt: skip
    figs["torques"] = _time_figure(
        table, controllers, panels, f"{scenario}: wheel torques, ideal plant and MuJoCo", ideal=True
    )
    return figs


def _time_figure(table, controllers, panels, title: str, ideal: bool):
    """One row per controller, one column per ``(signal, title, y label)`` panel, against time."""
    import matplotlib.pyplot as plt

    rows, cols = len(controllers), len(panels)
    fig, axes = plt.subplots(
        rows, cols, figsize=(5.2 * cols, 3.6 * rows), squeeze=False, constrained_layout=True
    )
    for i, c in enumerate(controllers):
        for j, (name, what, ylabel) in enumerate(panels):
            ax = axes[i, j]
            for k, row in enumerate(_runs(table, c)):
                if row["plant"] == IDEAL and not ideal:
                    continue
                sig = row["_signals"]
                if name == "slip_lat":
                    y = np.maximum(np.abs(sig["slip_lat_R"]), np.abs(sig["slip_lat_L"]))
                else:
                    y = sig[name]
                (line,) = ax.plot(sig["time"], y, label=_label(row), **_style(row, k))
                if row["status"] != "ok":  # where the run stopped
                    end = (
                        float(np.clip(y[-1], -SLIP_AXIS, SLIP_AXIS))
                        if name.startswith("slip")
                        else y[-1]
                    )
                    ax.plot(sig["time"][-1], end, "x", color=line.get_color(), markersize=8)
            ax.set_xlabel("t (s)")
            ax.set_ylabel(ylabel)
            ax.set_title(f"{c.upper()}: {what}", fontsize=10)
            ax.grid(True, alpha=0.3)
            if name.startswith("slip"):
                ax.set_yscale("symlog", linthresh=1e-2)
                ax.set_ylim(0 if name == "slip_lat" else -SLIP_AXIS, SLIP_AXIS)
        axes[i, -1].legend(fontsize=7, loc="best")
    fig.suptitle(title)
    return fig
