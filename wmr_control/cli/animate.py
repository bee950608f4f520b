"""``wmr-control animate``: a GIF (or MP4) of the robot following a scenario.

``wmr-control animate sim1 --controller oasmc,asmc --out sim1.gif`` runs the
scenario with each controller and writes one animation with every robot
(:func:`wmr_control.output.animate.animate`). The output path is checked before any
simulation: a missing or unwritable folder is one line on stderr and exit
status 2.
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
    p.add_argument("scenario", help="sim1 or sim2")
    p.add_argument(
        "--controller",
        default="oasmc",
        metavar="NAMES",
        help="comma-separated controllers, e.g. oasmc,asmc (default: oasmc)",
    )
    p.add_argument(
        "--out", metavar="FILE", default=None, help="a .gif or .mp4 file (default: SCENARIO.gif)"
    )
    p.add_argument(
        "--t-final", type=float, default=None, metavar="S", help="final time (s), default 20"
    )
    p.add_argument("--fps", type=int, default=10, metavar="N", help="frames per second (10)")
    p.add_argument(
        "--speed",
        type=float,
        default=1.0,
        metavar="X",
        help="simulated seconds per second of animation (default 1)",
    )
    p.set_defaults(func=run)
    return p


def _fail(message: str) -> int:
    print(f"wmr-control animate: {message}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    """Check the options and the output path, simulate, write; the exit status."""
    import math

    from wmr_control.loop.scenarios import SCENARIOS
    from wmr_control.output.animate import check_output_path

    if args.scenario not in SCENARIOS:
        return _fail(f"unknown scenario {args.scenario!r}; known: {', '.join(SCENARIOS)}")
    controllers = [c.strip() for c in args.controller.split(",") if c.strip()]
    unknown = [c for c in controllers if c not in ("oasmc", "asmc")]
    if not controllers or unknown:
        return _fail(f"--controller {args.controller!r}: allowed names are oasmc, asmc")
    if len(set(controllers)) != len(controllers):
        return _fail(f"--controller {args.controller!r}: a controller is named twice")
    if args.fps <= 0:
        return _fail(f"--fps {args.fps}: must be a positive integer")
    if not (math.isfinite(args.speed) and args.speed > 0):
        return _fail(f"--speed {args.speed}: must be a positive number")
    if args.t_final is not None and not (math.isfinite(args.t_final) and args.t_final > 0):
        return _fail(f"--t-final {args.t_final}: must be a positive number of seconds")
    out = args.out or f"{args.scenario}.gif"
    try:
        path = check_output_path(out)
    except (OSError, ValueError) as exc:
        return _fail(f"--out: {exc}")

    from wmr_control.cli.main import file_backend

    file_backend()
    from wmr_control.core.errors import SimulationError
    from wmr_control.loop.simulate import run_scenario
    from wmr_control.output.animate import animate

    runs = {}
    try:
        for name in controllers:
            runs[name] = run_scenario(args.scenario, name, t_final=args.t_final)
            print(f"{args.scenario} {name}: simulated in {runs[name].wall_time:.1f} s")
    except (SimulationError, ValueError) as exc:
        print(f"wmr-control animate: a simulation failed: {exc}", file=sys.stderr)
        return 1
    anim = animate(runs, path, fps=args.fps, speed=args.speed)
    frames = len(anim.frame_times)
    print(f"animation written to {path} ({frames} frames at {args.fps} fps)")
    return 0
