"""``wmr-control animate``: a GIF (or MP4) of the robot following a scenario.

``wmr-control animate --scenario sim1 --controller oasmc,asmc --out sim1.gif``
runs the scenario with each controller and writes one animation with every
robot (:func:`wmr_control.output.animate.animate`), with a bar over the frames.
Every option, the output path, the frame rate (a GIF plays at most 50 frames
per second) and the number of frames (the memory budget) are checked before
any simulation: a bad one is one line on stderr and exit status 2. The old
form with the scenario as a positional argument (``animate sim1``) is refused
with a line that gives the new one.
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``animate`` sub-command to ``subparsers``."""
    p = subparsers.add_parser(
        "animate",
        help="animate the robot(s) on a scenario: a GIF (Pillow) or an MP4 (ffmpeg)",
        description="Run a scenario with one or more controllers and write an animation "
        "of the robots drawn to scale, the reference point and path, trails and the time.",
    )
    p.add_argument("--scenario", default="sim1", metavar="NAME", help="sim1 or sim2 (default sim1)")
    p.add_argument("old_scenario", nargs="?", default=None, help=argparse.SUPPRESS)
    p.add_argument(
        "--controller",
        default="oasmc",
        metavar="NAMES",
        help="comma-separated controllers, e.g. oasmc,asmc (default: oasmc)",
    )
    p.add_argument(
        "--out",
        metavar="FILE",
        default=None,
        help="a .gif or .mp4 file (default: SCENARIO.gif)",
    )
    p.add_argument(
        "--t-final", type=float, default=None, metavar="S", help="final time (s), default 20"
    )
    p.add_argument(
        "--fps",
        type=int,
        default=10,
        metavar="N",
        help="frames per second (default 10; a GIF plays at most 50)",
    )
    p.add_argument(
        "--speed",
        type=float,
        default=1.0,
        metavar="X",
        help="simulated seconds per second of animation (default 1)",
    )
    p.add_argument(
        "--urdf",
        metavar="FILE",
        help="run the scenario with the robot of this URDF file (the controller's nominal "
        "model from the same file) and draw it from its collision boxes",
    )
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Check the options and the output path, simulate, write; the exit status."""
    import math

    from wmr_control.cli.main import CONTROLLERS, name_list
    from wmr_control.core.atomic import UsageError
    from wmr_control.loop.scenarios import SCENARIOS
    from wmr_control.output import animate as animation

    if args.old_scenario is not None:
        raise UsageError(
            f"the scenario is an option now: wmr-control animate --scenario {args.old_scenario} "
            "(the positional form 'animate SCENARIO' is gone)"
        )
    if args.scenario not in SCENARIOS:
        raise UsageError(f"--scenario {args.scenario!r}: allowed names are {', '.join(SCENARIOS)}")
    controllers = name_list(args.controller, "--controller", CONTROLLERS)
    if args.fps <= 0:
        raise UsageError(f"--fps {args.fps}: must be a positive integer")
    if not (math.isfinite(args.speed) and args.speed > 0):
        raise UsageError(f"--speed {args.speed}: must be a positive number")
    if args.t_final is not None and not (math.isfinite(args.t_final) and args.t_final > 0):
        raise UsageError(f"--t-final {args.t_final}: must be a positive number of seconds")
    from wmr_control.cli.commands import robot_option

    robot = robot_option(args.urdf)
    out = args.out or f"{args.scenario}.gif"
    try:
        path = animation.check_output_path(out)
    except (OSError, ValueError) as exc:
        raise UsageError(f"--out: {exc}") from None
    t_final = SCENARIOS[args.scenario].t_final if args.t_final is None else args.t_final
    frames = animation.frame_count(t_final, args.fps, args.speed)
    try:
        animation.check_frames(frames, args.fps, path.suffix.lower())
    except ValueError as exc:
        raise UsageError(f"--fps {args.fps} --speed {args.speed:g}: {exc}") from None

    from wmr_control.cli.main import file_backend

    file_backend()
    from wmr_control.core.errors import SimulationError
    from wmr_control.loop.simulate import run_scenario
    from wmr_control.studies.reproduce import compiling

    runs = {}
    try:
        for name in controllers:
            # machine code, as reproduce: compiled once per machine, then loaded
            with compiling(args.scenario, name):
                runs[name] = run_scenario(
                    args.scenario, name, t_final=args.t_final, compiled=True, robot=robot
                )
            print(f"{args.scenario} {name}: simulated in {runs[name].wall_time:.1f} s")
    except (SimulationError, ValueError) as exc:
        print(f"wmr-control animate: a simulation failed: {exc}", file=sys.stderr)
        return 1
    anim = animation.animate(runs, path, fps=args.fps, speed=args.speed)
    frames = len(anim.frame_times)
    print(f"animation written to {path} ({frames} frames at {args.fps} fps)")
    return 0
