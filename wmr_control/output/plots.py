"""Figures of the runs: the paper's Figs 6–11, an overview, any signals.

Every function returns a Matplotlib ``Figure`` and never changes the backend
(only the command line chooses one). Each controller keeps one colour across
every figure (:func:`controller_style`); the events of the run (the mass
change at 5 s, the friction from 8 s in the paper's scenarios) are dotted
vertical lines; torques are drawn with the actuator's ±limit; paths carry
the robot's outline, drawn to scale, at regular times and start/end markers.

``results`` arguments take one response or a mapping ``{name: response}``
(the name picks the colour: ``"oasmc"``, ``"asmc"`` or any other).
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from wmr_control.core.signals import SIGNAL_UNITS as _SIGNAL_UNITS
from wmr_control.output.named import NamedTrace, response_parts

__all__ = [
    "FIGURE_NUMBERS",
    "SIGNAL_UNITS",
    "controller_style",
    "effort_tracking_figure",
    "draw_robot",
    "event_times",
    "overview_figure",
    "path_figure",
    "paths_errors_figure",
    "robot_geometry",
    "robot_outline",
    "scenario_figures",
    "signals_figure",
    "sliding_gains_figure",
    "torques_figure",
    "velocity_errors_figure",
]

#: The paper's figure numbers for each scenario: paths+errors, velocity errors, torques.
FIGURE_NUMBERS = {"sim1": (6, 7, 8), "sim2": (9, 10, 11)}
SCENARIO_TITLES = {"sim1": "Simulation I", "sim2": "Simulation II"}

#: Fixed colours of the paper's controllers; any other name gets a colour of
#: :data:`_PALETTE` chosen from its name (the same in every figure and run).
CONTROLLER_STYLE = {
    "oasmc": {"color": "tab:blue", "label": "OASMC"},
    "asmc": {"color": "tab:red", "label": "ASMC"},
    "pi": {"color": "tab:green", "label": "PI (wheel speeds)"},
    "pd": {"color": "tab:purple", "label": "PD (wheel speeds)"},
}
_PALETTE = (
    "tab:green",
    "tab:purple",
    "tab:orange",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:cyan",
    "tab:gray",
)
REFERENCE_COLOR = "0.15"

#: Units of the closed loop's signals (for axis labels): the one signal table.
SIGNAL_UNITS = _SIGNAL_UNITS

#: Wheel width (m) for drawing only: Table 2 does not give it.
WHEEL_WIDTH = 0.025


def controller_style(name: str) -> dict:
    """``{"color", "label"}`` of a controller, the same in every figure."""
    key = str(name)
    if key.lower() in CONTROLLER_STYLE:
        return dict(CONTROLLER_STYLE[key.lower()])
    color = _PALETTE[zlib.crc32(key.encode()) % len(_PALETTE)]
    return {"color": color, "label": key}


def _runs(results) -> dict:
    """``{name: run}`` from one response or a mapping: a
    :class:`~wmr_control.output.response.SimulationResponse` as it is, a plain
    python-control response as a :class:`~wmr_control.output.named.NamedTrace`
    of the same parts (this module does not import ``response``: its
    ``SimulationResponse.plot()`` imports this one)."""
    if isinstance(results, Mapping):
        if not results:
            raise ValueError("results is empty: nothing to plot")
        runs = dict(results)
    else:
        label = getattr(results, "label", None) or getattr(results, "sysname", None) or "run"
        runs = {label: results}
    return {
        k: v if hasattr(v, "settings") else NamedTrace(*response_parts(v)) for k, v in runs.items()
    }


def _style(name, res) -> dict:
    return controller_style(name)


def _params(res) -> dict:
    settings = getattr(res, "settings", None) or {}
    return dict(settings.get("params") or getattr(res, "params", None) or {})


def _signal(res, name):
    return np.asarray(res[name], dtype=float)


def _has(res, name) -> bool:
    try:
        res[name]
    except (KeyError, ValueError, IndexError):
        return False
    return True


def event_times(res) -> list[tuple[float, str]]:
    """``[(time, label)]`` of the plant's events inside the run (from its params)."""
    p = _params(res)
    t_end = float(res.time[-1])
    out = []
    t_u = float(p.get("plant_uncertainty_time", math.inf))
    if 0.0 < t_u < t_end:
        scale = float(p.get("plant_uncertainty_scale", 1.25))
        out.append((t_u, f"mass {100 * (scale - 1):+.0f} %"))
    t_f = float(p.get("plant_friction_time", math.inf))
    if 0.0 < t_f < t_end and p.get("plant_friction_mode", "wheel_torque") != "none":
        out.append((t_f, "friction on"))
    return out


def _all_events(runs: Mapping) -> list[tuple[float, str]]:
    seen: dict = {}
    for res in runs.values():
        for t, label in event_times(res):
            seen.setdefault(round(t, 9), label)
    return sorted(seen.items())


def _mark_events(ax, events, text: bool, y: float = 0.98) -> None:
    """Dotted lines at the events; with ``text``, their names along the lines."""
    for t, label in events:
        ax.axvline(t, color="0.45", lw=0.9, ls=":", zorder=0)
        if text:
            ax.annotate(
                label,
                (t, y),
                xycoords=("data", "axes fraction"),
                xytext=(2, 0),
                textcoords="offset points",
                va="top",
                ha="left",
                rotation=90,
                fontsize=7.5,
                color="0.3",
            )


def _tau_limit(runs: Mapping) -> float:
    for res in runs.values():
        p = _params(res)
        if "act_tau_max" in p:
            return float(p["act_tau_max"])
    from wmr_control.blocks.actuator import ACTUATOR_PARAMS

    return float(ACTUATOR_PARAMS.defaults()["act_tau_max"])


def _mark_limit(ax, limit: float, data_max: float) -> None:
    ax.axhspan(limit, limit * 1.5, color="0.85", zorder=0, lw=0)
    ax.axhspan(-limit * 1.5, -limit, color="0.85", zorder=0, lw=0)
    for sign in (1, -1):
        ax.axhline(sign * limit, color="0.35", lw=0.9, ls="--", zorder=1)
    ax.annotate(
        f"limit ±{limit:g} N m",
        (1.0, limit),
        xycoords=("axes fraction", "data"),
        xytext=(-3, -3),
        textcoords="offset points",
        ha="right",
        va="top",
        fontsize=7.5,
        color="0.3",
    )
    top = max(limit * 1.08, data_max * 1.05)
    ax.set_ylim(-top, top)


def _ylabel(name: str) -> str:
    unit = SIGNAL_UNITS.get(name)
    return f"{name} ({unit})" if unit else name


def _figure_class():
    from matplotlib.figure import Figure

    class ResultFigure(Figure):
        """A pyplot figure that Jupyter shows once.

        A figure returned by the last line of a cell would be shown twice:
        as the cell's value, then by the inline backend, which shows every
        open figure when the cell ends. This one shows itself at most once
        per cell.
        """

        def _ipython_display_(self):
            from IPython import get_ipython
            from IPython.core.pylabtools import print_figure
            from IPython.display import Image, display

            count = _cell_count(get_ipython())
            if count is not None and getattr(self, "_shown_in_cell", None) == count:
                return
            self._shown_in_cell = count
            display(Image(print_figure(self, "png", bbox_inches="tight")))

    return ResultFigure


_FIGURE_CLASS = None
_CELLS = {"shell": None, "count": 0}


def _cell_count(shell) -> int | None:
    """How many cells this IPython shell has started running since we asked first."""
    if shell is None:
        return None
    if _CELLS["shell"] is not shell:

        def bump(*args):
            _CELLS["count"] += 1

        shell.events.register("pre_run_cell", bump)
        _CELLS["shell"] = shell
    return _CELLS["count"]


def _figure(figsize, title: str | None):
    import matplotlib.pyplot as plt

    global _FIGURE_CLASS
    if _FIGURE_CLASS is None:
        _FIGURE_CLASS = _figure_class()
    fig = plt.figure(figsize=figsize, layout="constrained", FigureClass=_FIGURE_CLASS)
    if title:
        fig.suptitle(title, fontsize=11)
    return fig


def _legend(fig, runs: Mapping, extra: Sequence = (), ncols: int = 8) -> None:
    """One legend for the whole figure, below the axes (never over the data):
    the controllers, then ``extra`` handles (the path's markers)."""
    from matplotlib.lines import Line2D

    handles = []
    for name, res in runs.items():
        st = _style(name, res)
        handles.append(Line2D([], [], color=st["color"], lw=1.6, label=st["label"]))
    handles += list(extra)
    fig.legend(
        handles=handles,
        loc="outside lower center",
        ncols=min(len(handles), ncols),
        frameon=False,
        fontsize=9 if not extra else 8,
    )


# -- the robot -------------------------------------------------------------------------
def robot_geometry(res=None) -> dict:
    """``{"d", "r", "l"}`` (m) of the run's plant (its params, else Table 2)."""
    from wmr_control.blocks.plant import PHYSICAL

    robot = getattr(res, "settings", {}).get("robot") if res is not None else None
    if robot is not None:  # a description (Python or URDF): drawn from it
        r = 0.5 * (robot.right_wheel.radius + robot.left_wheel.radius)
        outlines = [np.asarray(b.outline(), dtype=float) for b in robot.footprint]
        return {
            "d": float(robot.half_track),
            "r": float(r),
            "l": float(robot.platform.com[0]),
            "footprint": [o for o in outlines if len(o) >= 3],
        }
    p = _params(res) if res is not None else {}
    return {k: float(p.get(f"plant_{k}", PHYSICAL[k].default)) for k in ("d", "r", "l")}


def robot_outline(x: float, y: float, psi: float, geometry: Mapping | None = None) -> dict:
    """Polygons (world coordinates, m) of the robot at a pose.

    The axle midpoint O is at ``(x, y)``, the heading ``psi``. The wheels
    (length ``2 r``, width :data:`WHEEL_WIDTH`) are centred ``d`` either side
    of O; the body spans the track between them, from ``1.2 r`` behind O to
    ``l + 1.2 r`` ahead (G is ``l`` ahead of O).

    Returns
    -------
    dict
        ``body``, ``wheel_R``, ``wheel_L`` (arrays ``(4, 2)``), ``heading``
        (``(3, 2)``: a triangle pointing ahead) and ``G`` (``(2,)``).
    """
    g = dict(robot_geometry())
    g.update(geometry or {})
    d, r, l = g["d"], g["r"], g["l"]
    w = WHEEL_WIDTH
    half = d - w / 2 - 0.005
    back, front = -1.2 * r, l + 1.2 * r
    shapes = {
        "body": [(back, -half), (front, -half), (front, half), (back, half)],
        "wheel_R": [(-r, -d - w / 2), (r, -d - w / 2), (r, -d + w / 2), (-r, -d + w / 2)],
        "wheel_L": [(-r, d - w / 2), (r, d - w / 2), (r, d + w / 2), (-r, d + w / 2)],
        "heading": [(front - 0.6 * r, -0.35 * half), (front, 0.0), (front - 0.6 * r, 0.35 * half)],
        "G": [(l, 0.0)],
    }
    if g.get("footprint"):  # the description's collision boxes seen from above
        shapes["body"] = g["footprint"][0]
        for k, outline in enumerate(g["footprint"][1:]):
            shapes[f"box_{k}"] = outline
    c, s = math.cos(psi), math.sin(psi)
    rot = np.array([[c, -s], [s, c]])
    out = {k: np.asarray(v) @ rot.T + (x, y) for k, v in shapes.items()}
    out["G"] = out["G"][0]
    return out


def draw_robot(ax, x, y, psi, geometry=None, *, color="k", alpha=1.0, zorder=3) -> list:
    """Draw the robot's outline at a pose on ``ax``; returns the patches."""
    from matplotlib.patches import Polygon

    shapes = robot_outline(x, y, psi, geometry)
    patches = [
        Polygon(shapes["body"], closed=True, fc="none", ec=color, lw=1.0, alpha=alpha),
        Polygon(shapes["wheel_R"], closed=True, fc=color, ec=color, lw=0.6, alpha=alpha),
        Polygon(shapes["wheel_L"], closed=True, fc=color, ec=color, lw=0.6, alpha=alpha),
        Polygon(shapes["heading"], closed=True, fc=color, ec=color, lw=0.6, alpha=alpha),
    ]
    patches += [
        Polygon(shape, closed=True, fc="none", ec=color, lw=0.8, alpha=alpha)
        for key, shape in shapes.items()
        if key.startswith("box_")
    ]
    for p in patches:
        p.set_zorder(zorder)
        ax.add_patch(p)
    return patches


def _outline_times(runs: Mapping, outline_every) -> tuple[str, float | None]:
    """``("every", step)``, ``("ends", None)`` or ``("none", None)``.

    ``"auto"``: every 4 s when the paths are at least five robot widths
    across, else only at the start and the end (a small path would be hidden
    under outlines drawn to scale).
    """
    if outline_every is None or outline_every is False:
        return "none", None
    if outline_every != "auto":
        return "every", float(outline_every)
    width = 2 * robot_geometry(next(iter(runs.values())))["d"] + WHEEL_WIDTH
    extent = max(max(np.ptp(_signal(r, "x")), np.ptp(_signal(r, "y"))) for r in runs.values())
    return ("every", 4.0) if extent >= 5 * width else ("ends", None)


def _path_axes(ax, runs: Mapping, outline_every="auto") -> list:
    """Draw the paths on ``ax``; returns the legend handles of its markers."""
    from matplotlib.lines import Line2D

    mode, step = _outline_times(runs, outline_every)
    first = next(iter(runs.values()))
    if _has(first, "xr"):
        ax.plot(_signal(first, "xr"), _signal(first, "yr"), "--", color=REFERENCE_COLOR, lw=1.0)
        ax.plot(first["xr"][0], first["yr"][0], "x", color=REFERENCE_COLOR, ms=7, mew=1.5)
    for name, res in runs.items():
        st = _style(name, res)
        x, y, psi = _signal(res, "x"), _signal(res, "y"), _signal(res, "psi")
        ax.plot(x, y, color=st["color"], lw=1.3)
        geom = robot_geometry(res)
        t = np.asarray(res.time)
        if mode == "every":
            marks = [int(np.argmin(np.abs(t - tk))) for tk in np.arange(t[0], t[-1] + 1e-9, step)]
            if t[-1] - t[marks[-1]] > step / 8:
                marks.append(t.size - 1)  # and the final pose
        elif mode == "ends":
            marks = [0, t.size - 1]
        else:
            marks = []
        for k in marks:
            draw_robot(ax, x[k], y[k], psi[k], geom, color=st["color"], alpha=0.5)
        ax.plot(x[0], y[0], "o", mfc="white", mec=st["color"], ms=7, mew=1.5, zorder=5)
        ax.plot(x[-1], y[-1], "s", color=st["color"], ms=6, zorder=5)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, lw=0.4, alpha=0.5)
    keys = [Line2D([], [], ls="--", color=REFERENCE_COLOR, label="reference")]
    keys.append(Line2D([], [], marker="x", ls="", color=REFERENCE_COLOR, label="reference start"))
    keys.append(Line2D([], [], marker="o", ls="", mfc="white", mec="0.2", label="robot start"))
    keys.append(Line2D([], [], marker="s", ls="", color="0.2", label="robot end"))
    if mode != "none":
        text = f"robot every {step:g} s, at the end" if mode == "every" else "robot at start, end"
        keys.append(
            Line2D([], [], marker="s", ls="", mfc="none", mec="0.2", label=f"{text} (to scale)")
        )
    return keys


def _time_axes(ax, runs: Mapping, names: Sequence[str], styles=("-", "--", ":")) -> None:
    for name, res in runs.items():
        st = _style(name, res)
        for sig, ls in zip(names, styles):
            if _has(res, sig):
                ax.plot(res.time, _signal(res, sig), ls, color=st["color"], lw=1.1)
    ax.grid(True, lw=0.4, alpha=0.5)


def _finish_time_axes(axes, runs, text_on=(0,), y: float = 0.98) -> None:
    events = _all_events(runs)
    for i, ax in enumerate(axes):
        _mark_events(ax, events, text=i in text_on, y=y)
    t_end = max(float(r.time[-1]) for r in runs.values())
    t_0 = min(float(r.time[0]) for r in runs.values())
    for ax in axes:
        ax.set_xlim(t_0, t_end)
    axes[-1].set_xlabel("t (s)")


# -- figures ---------------------------------------------------------------------------
def _default_title(runs: Mapping) -> str | None:
    """The scenario's name (and the controller's, for a single run)."""
    first = next(iter(runs.values()))
    scenario = (getattr(first, "settings", None) or {}).get("scenario")
    if scenario is None:
        return getattr(first, "title", None)
    name = SCENARIO_TITLES.get(scenario, str(scenario))
    if len(runs) == 1:
        name += f", {_style(*next(iter(runs.items())))['label']}"
    return name


def path_figure(results, *, outline_every="auto", title=None, figsize=(6.5, 6)):
    """The paths of the robot(s) and the reference, with outlines and markers."""
    runs = _runs(results)
    fig = _figure(figsize, title)
    keys = _path_axes(fig.add_subplot(), runs, outline_every)
    _legend(fig, runs, keys, ncols=4)
    return fig


def overview_figure(results, *, title=None, figsize=(14, 8.5), outline_every="auto"):
    """A readable summary of one or more runs (the default of ``res.plot()``).

    Left: the path with the reference, robot outlines and start/end markers.
    Right: the posture errors (q1 and q2 in m; q3 in rad), the velocities
    against the desired ones, the wheel torques with the ±limit; the events
    as dotted lines.

    Returns
    -------
    matplotlib.figure.Figure
    """
    runs = _runs(results)
    fig = _figure(figsize, _default_title(runs) if title is None else title)
    gs = fig.add_gridspec(3, 3, width_ratios=[1.25, 1, 1])
    keys = _path_axes(fig.add_subplot(gs[:, 0]), runs, outline_every)
    axes = []
    share = None
    panels = (
        (("q1", "q2"), "q1, q2 (m)", "position errors: q1 solid, q2 dashed"),
        (("q3",), "q3 (rad)", "heading error q3"),
        (("v", "v_d"), "v, v_d (m/s)", "linear velocity v solid, desired v_d dashed"),
        (("psidot", "psidot_d"), "psidot, psidot_d (rad/s)", "angular velocity, desired dashed"),
        (("tau_R",), "tau_R (N m)", "right wheel torque"),
        (("tau_L",), "tau_L (N m)", "left wheel torque"),
    )
    limit = _tau_limit(runs)
    for k, (names, ylabel, sub) in enumerate(panels):
        ax = fig.add_subplot(gs[k // 2, 1 + k % 2], sharex=share)
        share = share or ax
        _time_axes(ax, runs, names)
        ax.set_ylabel(ylabel)
        ax.set_title(sub, fontsize=9)
        if names[0].startswith("tau"):
            peak = max(np.max(np.abs(_signal(r, names[0]))) for r in runs.values())
            _mark_limit(ax, limit, peak)
        axes.append(ax)
    _finish_time_axes(axes, runs, text_on=(0, 1))
    for ax in axes[:4]:
        ax.set_xlabel("")
        ax.tick_params(labelbottom=False)
    axes[4].set_xlabel("t (s)")
    _legend(fig, runs, keys)
    return fig


def signals_figure(results, signals: Sequence[str], *, title=None, figsize=None):
    """Any signals against time, one axis each (``res.plot(signals=[...])``).

    Parameters
    ----------
    results : response or mapping
    signals : list of str
        Output or state names; an unknown name raises ``KeyError`` listing
        the available ones.

    Returns
    -------
    matplotlib.figure.Figure
    """
    runs = _runs(results)
    signals = [signals] if isinstance(signals, str) else list(signals)
    if not signals:
        raise ValueError("signals is empty: name at least one signal")
    first = next(iter(runs.values()))
    for sig in signals:
        if not any(_has(r, sig) for r in runs.values()):
            first[sig]  # raises KeyError with the available names
    figsize = figsize or (9, 1.9 * len(signals) + 1.0)
    fig = _figure(figsize, _default_title(runs) if title is None else title)
    axes = fig.subplots(len(signals), 1, sharex=True, squeeze=False)[:, 0]
    limit = _tau_limit(runs)
    for ax, sig in zip(axes, signals):
        _time_axes(ax, runs, (sig,))
        ax.set_ylabel(_ylabel(sig))
        if sig in ("tau_R", "tau_L", "tau_R_cmd", "tau_L_cmd"):
            peak = max(np.max(np.abs(_signal(r, sig))) for r in runs.values() if _has(r, sig))
            _mark_limit(ax, limit, peak)
    _finish_time_axes(list(axes), runs, y=0.88 if signals[0].startswith("tau") else 0.98)
    _legend(fig, runs)
    return fig


def _fig_title(scenario: str, number, what: str) -> str:
    name = SCENARIO_TITLES.get(scenario, scenario)
    return f"Fig. {number} ({name}): {what}" if number is not None else f"{name}: {what}"


def paths_errors_figure(results, scenario: str = "", number=None, *, outline_every="auto"):
    """Figs 6 and 9: the paths, and the posture errors q1, q2 (m) and q3 (rad)."""
    runs = _runs(results)
    fig = _figure((13, 6.2), _fig_title(scenario, number, "paths and posture errors"))
    gs = fig.add_gridspec(3, 2, width_ratios=[1.1, 1])
    keys = _path_axes(fig.add_subplot(gs[:, 0]), runs, outline_every)
    axes = []
    for k, sig in enumerate(("q1", "q2", "q3")):
        ax = fig.add_subplot(gs[k, 1], sharex=axes[0] if axes else None)
        _time_axes(ax, runs, (sig,))
        ax.axhline(0.0, color="0.6", lw=0.6)
        ax.set_ylabel(_ylabel(sig))
        if k < 2:
            ax.tick_params(labelbottom=False)
        axes.append(ax)
    axes[0].set_title("q1: along the heading, q2: sideways, q3: heading error", fontsize=9)
    _finish_time_axes(axes, runs)
    _legend(fig, runs, keys)
    return fig


def velocity_errors_figure(results, scenario: str = "", number=None):
    """Figs 7 and 10: the velocity errors v_d - v (m/s) and psidot_d - psidot (rad/s)."""
    runs = _runs(results)
    fig = _figure((11, 5.4), _fig_title(scenario, number, "velocity tracking errors"))
    axes = fig.subplots(2, 1, sharex=True)
    for ax, (des, act, unit) in zip(axes, (("v_d", "v", "m/s"), ("psidot_d", "psidot", "rad/s"))):
        for name, res in runs.items():
            st = _style(name, res)
            ax.plot(res.time, _signal(res, des) - _signal(res, act), color=st["color"], lw=1.0)
        ax.axhline(0.0, color="0.6", lw=0.6)
        ax.grid(True, lw=0.4, alpha=0.5)
        ax.set_ylabel(f"{des} − {act} ({unit})")
    _finish_time_axes(list(axes), runs)
    _legend(fig, runs)
    return fig


def torques_figure(results, scenario: str = "", number=None):
    """Figs 8 and 11: the wheel torques (N m).

    Left: the whole range with the actuator's ±limit; right: the same
    torques zoomed to their own range, where their shape can be read.
    """
    runs = _runs(results)
    fig = _figure((13, 5.6), _fig_title(scenario, number, "wheel torques"))
    axes = fig.subplots(2, 2, sharex=True)
    limit = _tau_limit(runs)
    for row, sig, what in zip(axes, ("tau_R", "tau_L"), ("right", "left")):
        full, zoom = row
        for ax in row:
            _time_axes(ax, runs, (sig,))
            ax.set_ylabel(f"{sig} ({what}, N m)")
        peak = max(np.max(np.abs(_signal(r, sig))) for r in runs.values())
        _mark_limit(full, limit, peak)
        low = min(np.min(_signal(r, sig)) for r in runs.values())
        high = max(np.max(_signal(r, sig)) for r in runs.values())
        pad = 0.08 * max(high - low, 1e-6)
        zoom.set_ylim(low - pad, high + pad)
    axes[0, 0].set_title(f"with the actuator limit ±{limit:g} N m", fontsize=9)
    axes[0, 1].set_title("zoomed to the torques' range", fontsize=9)
    _finish_time_axes(list(axes[:, 0]), runs, y=0.9)
    _finish_time_axes(list(axes[:, 1]), runs, text_on=())
    axes[1, 1].set_xlabel("t (s)")
    _legend(fig, runs)
    return fig


def sliding_gains_figure(results, scenario: str = ""):
    """The sliding variables and adaptive gains of both loops, with units."""
    runs = _runs(results)
    name = SCENARIO_TITLES.get(scenario, scenario)
    fig = _figure((13, 9.5), f"{name}: sliding variables and adaptive gains".strip(": "))
    gs = fig.add_gridspec(4, 6)
    panels = [
        (gs[0, :3], "s1", "kinematic sliding variable s1, eq (57)"),
        (gs[0, 3:], "s2", "kinematic sliding variable s2, eq (57)"),
        (gs[1, :3], "K1", "kinematic gain K1, eq (21)"),
        (gs[1, 3:], "K2", "kinematic gain K2, eq (21)"),
        (gs[2, :3], "s_v", "dynamic sliding variable s_v (OASMC: eq (9); ASMC: v - v_d)"),
        (gs[2, 3:], "s_psidot", "s_psidot (OASMC: eq (9); ASMC: psidot - psidot_d)"),
        (gs[3, :2], "mu", "OASMC gain mu, eq (21)"),
        (gs[3, 2:4], "K_v", "ASMC gain K_v, eq (21)"),
        (gs[3, 4:], "K_psidot", "ASMC gain K_psidot, eq (21)"),
    ]
    axes = []
    for spec, sig, sub in panels:
        if not any(_has(r, sig) for r in runs.values()):
            continue
        ax = fig.add_subplot(spec, sharex=axes[0] if axes else None)
        _time_axes(ax, runs, (sig,))
        ax.set_ylabel(_ylabel(sig))
        ax.set_title(sub, fontsize=9)
        axes.append(ax)
    _finish_time_axes(axes, runs, text_on=(0, 1))
    for ax in axes:
        ax.set_xlabel("t (s)")
    _legend(fig, runs)
    return fig


def scenario_figures(results: Mapping, scenario: str, out_dir: str | Path) -> list[Path]:
    """Write the figures of one scenario as PNG files (the paper's Figs 6–11).

    Parameters
    ----------
    results : dict
        ``{controller name: SimulationResponse}`` for the scenario.
    scenario : str
        ``"sim1"`` or ``"sim2"`` (for the paper's figure numbers) or any name.
    out_dir : path
        Created if missing.

    Returns
    -------
    list of Path
        The files written: paths and posture errors, velocity errors,
        torques, sliding variables and gains, and an overview.
    """
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    f_paths, f_vel, f_tau = FIGURE_NUMBERS.get(scenario, (None, None, None))
    tag = {n: f"_fig{n}" if n is not None else "" for n in (f_paths, f_vel, f_tau)}
    figures = [
        (paths_errors_figure(results, scenario, f_paths), f"{tag[f_paths]}_paths_posture_errors"),
        (velocity_errors_figure(results, scenario, f_vel), f"{tag[f_vel]}_velocity_errors"),
        (torques_figure(results, scenario, f_tau), f"{tag[f_tau]}_torques"),
        (sliding_gains_figure(results, scenario), "_sliding_variables_gains"),
        (overview_figure(results), "_overview"),
    ]
    written = []
    for fig, stem in figures:
        path = out / f"{scenario}{stem}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


#: Where each controller's note sits beside its first point (points, alignment).
_NOTE_OFFSETS = {
    "oasmc": (7, 4, "left"),
    "asmc": (7, 4, "left"),
    "pi": (7, -11, "left"),
    "pd": (-7, 6, "right"),
}


def effort_tracking_figure(rows: Sequence[Mapping], *, figsize=(11, 4.6), title=None):
    """Control effort against tracking, one panel per scenario.

    Parameters
    ----------
    rows : sequence of dict
        As :func:`wmr_control.studies.sensitivity.controller_comparison`:
        ``scenario``, ``controller``, ``setting``, ``effort``
        (``int_tauR_sq + int_tauL_sq``) and ``errors``
        (``int_q1_sq + int_q2_sq + int_q3_sq``). Each controller's rows, in
        order, are joined by a line (a sweep of its gains); the first is
        drawn larger, with its setting written beside it (the setting of
        the comparison table).
    figsize : tuple
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
        Down is better tracking, left is less effort; the error axis is
        logarithmic.
    """
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    if not scenarios:
        raise ValueError("rows is empty: nothing to plot")
    fig = _figure(figsize, title)
    axes = fig.subplots(1, len(scenarios), squeeze=False)[0]
    names = {"sim1": "Simulation I", "sim2": "Simulation II"}
    for ax, scenario in zip(axes, scenarios):
        mine = [r for r in rows if r["scenario"] == scenario]
        for controller in dict.fromkeys(r["controller"] for r in mine):
            pts = [r for r in mine if r["controller"] == controller]
            st = controller_style(controller)
            x = [r["effort"] for r in pts]
            y = [r["errors"] for r in pts]
            ax.plot(x, y, "-o", color=st["color"], ms=4, lw=1.2, label=st["label"])
            ax.plot(x[:1], y[:1], "o", color=st["color"], ms=9, mfc="white", mew=2)
            dx, dy, ha = _NOTE_OFFSETS.get(controller, (6, 5, "left"))
            text = ", ".join(f"{k} {v:g}" for k, v in pts[0]["setting"].items())
            ax.annotate(
                text,
                (x[0], y[0]),
                xytext=(dx, dy),
                textcoords="offset points",
                fontsize=7,
                color=st["color"],
                ha=ha,
            )
        ax.set_yscale("log")
        ax.set_xlabel("effort: int tau_R^2 + int tau_L^2 dt (N^2 m^2 s)")
        ax.set_ylabel("tracking: int q1^2 + q2^2 + q3^2 dt")
        ax.set_title(f"{names.get(scenario, scenario)}, 20 s", fontsize=10)
        ax.grid(True, which="both", lw=0.4, alpha=0.5)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(
        handles, labels, loc="outside lower center", ncols=len(labels), frameon=False, fontsize=9
    )
    return fig
