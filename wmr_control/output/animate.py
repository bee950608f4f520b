"""Animation of runs: the robot drawn to scale following the reference.

:func:`animate` returns a ``matplotlib.animation.FuncAnimation`` (in a
notebook, ``anim.to_jshtml()`` shows it inline) and, given a path, writes it
as a GIF (Pillow) or an MP4 (when ffmpeg is installed), with a tqdm bar over
the frames (on a terminal or in a notebook; a line before and after in a log).
It never changes the Matplotlib backend.

Limits, checked before anything is drawn (:func:`check_frames`):

- a GIF stores each frame's delay in whole hundredths of a second, and
  viewers play delays under 2 cs slowly, so a GIF is at most
  :data:`MAX_FPS` ``[".gif"]`` = 50 frames per second (an MP4: 120);
- every frame is kept in memory (Pillow holds the RGBA frames of a GIF until
  it is written; ``to_jshtml`` holds every PNG), so the frames may take at
  most :data:`MEMORY_BUDGET` = 1 GiB as RGBA images: 1024 frames at the
  default size (512 x 512 pixels).
"""

from __future__ import annotations

import numbers
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from wmr_control.core.parameters import check_scalar
from wmr_control.output import plots

__all__ = [
    "animate",
    "check_output_path",
    "check_frames",
    "frame_count",
    "WRITERS",
    "MAX_FPS",
    "MEMORY_BUDGET",
]

#: Writer of each file suffix.
WRITERS = {".gif": "pillow", ".mp4": "ffmpeg"}
#: Highest frame rate each format plays (GIF delays are whole centiseconds,
#: and viewers slow down delays under 2 cs).
MAX_FPS = {".gif": 50, ".mp4": 120}
#: Bytes the frames may take in memory, as RGBA images (1 GiB).
MEMORY_BUDGET = 1 << 30


def _check_positive(name: str, value, *, integral: bool = False) -> None:
    """Refuse a bool, a non-number, or a value that is not finite and > 0
    (``integral``: an int >= 1), naming it."""
    number = check_scalar(name, value)  # not a bool, a string, NaN or inf
    if number <= 0 or (integral and not isinstance(value, numbers.Integral)):
        allowed = "a positive int" if integral else "a finite number > 0"
        raise ValueError(f"{name} = {value!r} is invalid: must be {allowed}")


def frame_count(t_span: float, fps: int, speed: float = 1.0) -> int:
    """Frames of an animation of ``t_span`` simulated seconds.

    >>> frame_count(20.0, 10)
    201
    """
    return max(2, int(round(t_span * fps / speed)) + 1)


def check_frames(
    n_frames: int,
    fps: int,
    suffix: str | None = None,
    *,
    figsize: tuple = (6.4, 6.4),
    dpi: int = 80,
) -> None:
    """Refuse a frame rate the format cannot play, or frames beyond the
    memory budget, before anything is simulated or drawn.

    Parameters
    ----------
    n_frames : int
    fps : int
    suffix : str, optional
        ``".gif"`` or ``".mp4"`` (the file's), or None (no file: only the
        memory budget applies).
    figsize, dpi
        The frame size (inches, dots per inch).

    Raises
    ------
    ValueError
        Naming the value, the limit and how to stay within it.

    Examples
    --------
    >>> check_frames(201, 10, ".gif")
    >>> try:
    ...     check_frames(201, 100, ".gif")
    ... except ValueError as exc:
    ...     print(str(exc).split(" (")[0])
    fps = 100 is invalid for a .gif: at most 50
    """
    _check_positive("fps", fps, integral=True)
    if suffix is not None and fps > MAX_FPS[suffix]:
        why = (
            "GIF frame delays are whole hundredths of a second"
            if suffix == ".gif"
            else "a higher rate is more than a screen shows"
        )
        other = "; use --fps 50 or less, or .mp4" if suffix == ".gif" else ""
        raise ValueError(
            f"fps = {fps} is invalid for a {suffix}: at most {MAX_FPS[suffix]} ({why}){other}"
        )
    width, height = round(figsize[0] * dpi), round(figsize[1] * dpi)
    frame_bytes = 4 * width * height
    most = MEMORY_BUDGET // frame_bytes
    if n_frames > most:
        raise ValueError(
            f"{n_frames} frames of {width} x {height} pixels need "
            f"{n_frames * frame_bytes / 2**30:.2f} GiB, above the memory budget of "
            f"{MEMORY_BUDGET / 2**30:g} GiB ({most} frames): lower the frame rate, raise "
            "the speed or shorten the time"
        )


def check_output_path(path: str | os.PathLike) -> Path:
    """Refuse, before any simulation, a path that cannot be written.

    Parameters
    ----------
    path : path
        Ends in ``.gif`` or ``.mp4``; its folder must exist and be writable.

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        Another suffix, or ``.mp4`` without ffmpeg.
    FileNotFoundError
        The folder does not exist.
    IsADirectoryError
        ``path`` is a folder.
    PermissionError
        The folder (or the existing file) is not writable.
    """
    from matplotlib import animation

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in WRITERS:
        raise ValueError(f"{path}: unknown format {suffix!r}; use .gif or .mp4")
    if suffix == ".mp4" and not animation.writers.is_available("ffmpeg"):
        raise ValueError(f"{path}: writing .mp4 needs ffmpeg, which is not installed; use .gif")
    folder = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise IsADirectoryError(f"{path}: is a folder, not a file")
    if not folder.is_dir():
        raise FileNotFoundError(f"{path}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise PermissionError(f"{path}: not writable")
    return path


def _runs(result_or_results) -> dict:
    if isinstance(result_or_results, Mapping) and not result_or_results:
        raise ValueError("results is empty: nothing to animate")
    return plots._runs(result_or_results)


def animate(
    result_or_results,
    path: str | os.PathLike | None = None,
    *,
    fps: int = 10,
    speed: float = 1.0,
    t_final: float | None = None,
    trail: float | None = 3.0,
    figsize: tuple = (6.4, 6.4),
    dpi: int = 80,
    title: str | None = None,
    progress: bool = True,
):
    """Animate one or more runs of the robot.

    Each frame shows the reference path (dashed) and the reference point
    (a black dot), each robot drawn to scale (body, wheels, heading; the
    half-track ``d`` and wheel radius ``r`` of its plant, 0.145 m and 0.08 m
    by default) in its controller's colour with the trail of its axle
    midpoint, and the time.

    Parameters
    ----------
    result_or_results : SimulationResponse or mapping
        One run, or ``{name: run}`` (e.g. both controllers on one scenario);
        each needs the signals ``x, y, psi`` and, for the reference,
        ``xr, yr``. Plain ``control.TimeResponseData`` are accepted too.
    path : path, optional
        Write the animation there: ``.gif`` (Pillow) or ``.mp4`` (ffmpeg),
        atomically (a temporary file in the same folder, then renamed).
    fps : int
        Frames per second of the file. GIF delays are whole hundredths of a
        second, so 10 (the default), 20, 25 or 50 play at exactly ``speed``;
        a GIF takes at most 50, an MP4 120 (:data:`MAX_FPS`).
    speed : float
        Simulated seconds per second of animation (2 = twice as fast).
    t_final : float, optional
        Stop at this time (s); default the end of the runs.
    trail : float or None
        Seconds of trail behind each robot; ``None`` for the whole path so far.
    figsize, dpi
        Size of the frames (inches, dots per inch).
    title : str, optional
        Default: the scenario's name.
    progress : bool, optional
        While writing ``path``: a tqdm bar over the frames (terminal or
        notebook), and a line before and after on stderr.

    Returns
    -------
    matplotlib.animation.FuncAnimation
        With ``frame_times``, the simulated time (s) of each frame.

    Raises
    ------
    ValueError
        A bad option, a frame rate the format cannot play, or more frames
        than :data:`MEMORY_BUDGET` holds (:func:`check_frames`), before
        anything is drawn.

    Examples
    --------
    >>> from wmr_control import run_scenario
    >>> anim = animate(run_scenario("sim1", "oasmc", t_final=1.0), fps=5)
    >>> len(anim.frame_times)
    6
    >>> html = anim.to_jshtml()  # in a notebook: IPython.display.HTML(html)
    """
    from matplotlib import animation
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    _check_positive("fps", fps, integral=True)
    _check_positive("speed", speed)
    if path is not None:
        path = check_output_path(path)
    runs = _runs(result_or_results)
    t_end = min(float(r.time[-1]) for r in runs.values())
    t_start = max(float(r.time[0]) for r in runs.values())
    if t_final is not None:
        _check_positive("t_final", t_final)
        if not t_start < t_final:
            raise ValueError(f"t_final = {t_final!r} is invalid: must be > {t_start:g}")
        t_end = min(t_end, float(t_final))
    n_frames = frame_count(t_end - t_start, fps, speed)
    check_frames(
        n_frames, fps, None if path is None else path.suffix.lower(), figsize=figsize, dpi=dpi
    )
    frame_times = np.linspace(t_start, t_end, n_frames)

    # Pyplot-free figure: nothing is shown twice in a notebook, no backend needed.
    fig = Figure(figsize=figsize, dpi=dpi, layout="constrained")
    ax = fig.add_subplot()
    first = next(iter(runs.values()))
    has_ref = plots._has(first, "xr")
    xs = [np.asarray(r["x"]) for r in runs.values()]
    ys = [np.asarray(r["y"]) for r in runs.values()]
    if has_ref:
        xr, yr = np.asarray(first["xr"]), np.asarray(first["yr"])
        ax.plot(xr, yr, "--", color=plots.REFERENCE_COLOR, lw=1.0)
        xs.append(xr)
        ys.append(yr)
    width = 2 * plots.robot_geometry(first)["d"] + plots.WHEEL_WIDTH
    margin = 0.6 * width
    ax.set_xlim(min(map(np.min, xs)) - margin, max(map(np.max, xs)) + margin)
    ax.set_ylim(min(map(np.min, ys)) - margin, max(map(np.max, ys)) + margin)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, lw=0.4, alpha=0.5)
    if title is None:
        title = plots._default_title(runs)
    # The time goes in the title line, above the axes, where no robot can hide it.
    clock = ax.set_title(title or "", fontsize=10, loc="left")

    robots = []
    handles = []
    for name, res in runs.items():
        st = plots.controller_style(name)
        t = np.asarray(res.time)
        sig = {k: np.interp(frame_times, t, np.asarray(res[k])) for k in ("x", "y", "psi")}
        (line,) = ax.plot([], [], color=st["color"], lw=1.4)
        patches = plots.draw_robot(
            ax,
            sig["x"][0],
            sig["y"][0],
            sig["psi"][0],
            plots.robot_geometry(res),
            color=st["color"],
            alpha=0.85,
        )
        robots.append((res, sig, line, patches, plots.robot_geometry(res)))
        handles.append(Line2D([], [], color=st["color"], lw=1.6, label=st["label"]))
    ref_point = None
    if has_ref:
        t0 = np.asarray(first.time)
        ref = {k: np.interp(frame_times, t0, np.asarray(first[k])) for k in ("xr", "yr")}
        (ref_point,) = ax.plot([], [], "o", color="k", ms=5, zorder=6)
        handles.append(Line2D([], [], ls="--", color=plots.REFERENCE_COLOR, label="reference"))
        handles.append(Line2D([], [], marker="o", ls="", color="k", ms=5, label="reference point"))
    fig.legend(
        handles=handles, loc="outside lower center", ncols=len(handles), fontsize=8, frameon=False
    )
    events = plots._all_events(runs)
    keys = ("body", "wheel_R", "wheel_L", "heading")

    def draw(k: int):
        tk = frame_times[k]
        artists = []
        for res, sig, line, patches, geom in robots:
            lo = 0 if trail is None else int(np.searchsorted(frame_times, tk - trail))
            full_t = np.asarray(res.time)
            mask = (full_t <= tk) & (full_t >= frame_times[lo])
            line.set_data(np.append(np.asarray(res["x"])[mask], sig["x"][k]),
                          np.append(np.asarray(res["y"])[mask], sig["y"][k]))  # fmt: skip
            shapes = plots.robot_outline(sig["x"][k], sig["y"][k], sig["psi"][k], geom)
            boxes = sorted(key for key in shapes if key.startswith("box_"))
            for patch, key in zip(patches, (*keys, *boxes)):
                patch.set_xy(shapes[key])
            artists += [line, *patches]
        if ref_point is not None:
            ref_point.set_data([ref["xr"][k]], [ref["yr"][k]])
            artists.append(ref_point)
        note = ", ".join(label for te, label in events if tk >= te)
        now = f"t = {tk:5.2f} s" + (f" ({note})" if note else "")
        clock.set_text(f"{title}    {now}" if title else now)
        artists.append(clock)
        return artists

    draw(0)
    anim = animation.FuncAnimation(
        fig, draw, frames=n_frames, interval=1000.0 / fps, blit=False, repeat=True
    )
    anim.frame_times = frame_times
    if path is not None:
        _save(anim, path, fps, dpi, n_frames, progress)
    return anim


def _save(anim, path: Path, fps: int, dpi: int, n_frames: int, progress: bool = True) -> None:
    from contextlib import nullcontext

    from matplotlib import animation

    from wmr_control.output.progress import ProgressBar, step

    suffix = path.suffix.lower()
    writer = (
        animation.PillowWriter(fps=fps) if suffix == ".gif" else animation.FFMpegWriter(fps=fps)
    )
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    said = step(f"rendering {n_frames} frames into {path}") if progress else nullcontext()
    try:
        with (
            said,
            ProgressBar(
                n_frames, desc="animate", unit="frame", disable=not progress or None
            ) as bar,
        ):
            anim.save(tmp, writer=writer, dpi=dpi, progress_callback=lambda i, n: bar.update())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
