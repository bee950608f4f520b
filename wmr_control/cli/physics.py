"""``wmr-control physics``: the slip study, Table 3 on MuJoCo against floor friction.

Runs a scenario's path in the sampled loop for every controller on the
ideal plant (the derived model, whose wheels cannot slip) and on the MuJoCo
plant for every floor friction coefficient, with the same controller,
sample time and robot, and writes into ``--out`` as one atomic commit:
``slip.csv`` (one row per run: the five Table 3 integrals, their deviation
from the ideal plant's, the largest slip, the least wheel load, the largest
torque, the status), ``lowest_friction.csv`` (per controller, the lowest
friction from which on every entry stays within 10 % of the ideal plant's),
``slip_path.png``, ``slip_slip.png``, ``slip_torques.png`` and
``manifest.json``. With ``--samples N`` it runs instead a Monte Carlo of N
random floors and robots per controller (friction log-uniform in
``--friction LO:HI``, the platform's mass and inertia and the wheels'
inertia within ``--spread`` of the robot's, seeded by ``--seed``), each on
the ideal plant and on MuJoCo, and writes ``montecarlo.csv``. The
scenario's events act on the derived plant's parameters only, so both
plants run without them. Needs the ``physics`` extra (``pip install "wmr-control[physics]"``).
"""

from __future__ import annotations

import argparse
import math
import sys

__all__ = ["add_parser", "parse_friction_range", "parse_frictions", "run"]

#: The Monte Carlo's defaults: friction range (-) and final time (s).
MC_FRICTION = "0.5:5"
MC_T_FINAL = 2.0


def add_parser(subparsers) -> None:
    from wmr_control.cli.commands import add_scenario_and_controllers

    p = subparsers.add_parser(
        "physics",
        help="slip study: Table 3 on the MuJoCo plant against floor friction",
        description=__doc__.split("\n\n")[1] if __doc__ else None,
    )
    add_scenario_and_controllers(p, "sim1 or sim2 (its path)")
    p.add_argument(
        "--friction",
        default=None,
        metavar="MU",
        help="comma-separated floor friction coefficients, each > 0 (default 1.0,0.5,0.2,0.1); "
        "with --samples a range LO:HI (default 0.5:5)",
    )
    p.add_argument(
        "--samples", default=None, metavar="N", help="Monte Carlo: N random floors and robots"
    )
    p.add_argument(
        "--spread", default=None, metavar="F", help="Monte Carlo: mass factors' half-width, 0.1"
    )
    p.add_argument("--seed", default=None, metavar="N", help="Monte Carlo: the draws' seed, 0")
    p.add_argument(
        "--t-final", default=None, metavar="S", help="final time (s), default 20 (2 with --samples)"
    )
    p.add_argument(
        "--sample-time", default="0.005", metavar="S", help="controller sample time (s), 0.005"
    )
    p.add_argument(
        "--timestep", default="0.001", metavar="S", help="MuJoCo's timestep (s), <= 0.002; 0.001"
    )
    p.add_argument(
        "--urdf", default=None, metavar="FILE", help="a robot of your own (default: the paper's)"
    )
    p.add_argument("--jobs", default=None, metavar="N", help="worker processes (default: CPUs)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.set_defaults(func=run)


#: ``--friction``'s default, the study's list.
DEFAULT_FRICTION = "1.0,0.5,0.2,0.1"


def _fraction(text: str) -> float:
    """``--spread``: a number with ``0 <= F < 1``."""
    try:
        value = float(text)
    except ValueError:
        raise _usage(f"--spread {text}: not a number") from None
    if not (math.isfinite(value) and 0 <= value < 1):
        raise _usage(f"--spread {text}: must be a number with 0 <= F < 1 (-)")
    return value


def _usage(message: str):
    from wmr_control.core.atomic import UsageError

    return UsageError(message)


def _positive(text: str, option: str, unit: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise _usage(f"{option} {text}: not a number") from None
    if not (math.isfinite(value) and value > 0):
        raise _usage(f"{option} {text}: must be a finite number > 0 ({unit})")
    return value


def parse_frictions(text: str) -> list[float]:
    """Friction coefficients from ``"1.0,0.5"``: each finite and > 0, none twice.

    >>> parse_frictions("1, 0.2")
    [1.0, 0.2]
    """
    items = [s.strip() for s in str(text).split(",") if s.strip()]
    if not items:
        raise _usage(f"--friction {text!r}: give at least one friction coefficient (> 0)")
    values = [_positive(item, "--friction", "-") for item in items]
    if len(set(values)) != len(values):
        raise _usage(f"--friction {text}: a value is repeated")
    return values


def parse_friction_range(text: str) -> tuple[float, float]:
    """A friction range from ``"0.5:5"``: both finite, ``0 < LO <= HI``.

    >>> parse_friction_range("0.5:5")
    (0.5, 5.0)
    """
    parts = str(text).split(":")
    if len(parts) != 2:
        raise _usage(f"--friction {text}: with --samples give a range LO:HI, e.g. 0.5:5")
    lo, hi = (_positive(part.strip(), "--friction", "-") for part in parts)
    if lo > hi:
        raise _usage(f"--friction {text}: LO must be <= HI")
    return lo, hi


def _integer(text: str, option: str, low: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise _usage(f"{option} {text}: not an integer") from None
    if value < low:
        raise _usage(f"{option} {text}: must be an integer >= {low}")
    return value


def run(args: argparse.Namespace) -> int:
    from wmr_control.cli.main import CONTROLLERS, SCENARIOS, name_list
    from wmr_control.core.atomic import check_folder_free, check_output_path

    if args.scenario not in SCENARIOS:
        raise _usage(f"--scenario {args.scenario}: allowed names are {', '.join(SCENARIOS)}")
    controllers = name_list(args.controller, "--controller", CONTROLLERS)
    mc_samples = None if args.samples is None else _integer(args.samples, "--samples", 1)
    if mc_samples is None:
        for option in ("spread", "seed"):
            if getattr(args, option) is not None:
                raise _usage(f"--{option} {getattr(args, option)}: needs --samples")
        frictions = parse_frictions(DEFAULT_FRICTION if args.friction is None else args.friction)
    else:
        friction_range = parse_friction_range(args.friction or MC_FRICTION)
        frictions = list(friction_range)
        spread = _fraction("0.1" if args.spread is None else args.spread)
        seed = _integer("0" if args.seed is None else args.seed, "--seed", 0)
    sample_time = _positive(args.sample_time, "--sample-time", "s")
    timestep = _positive(args.timestep, "--timestep", "s")
    from wmr_control.loop.scenarios import get_scenario

    t_final = get_scenario(args.scenario).t_final if mc_samples is None else MC_T_FINAL
    if args.t_final is not None:
        t_final = _positive(args.t_final, "--t-final", "s")
    samples = t_final / sample_time
    if abs(samples - round(samples)) > 1e-6 * max(1.0, samples):
        raise _usage(
            f"--t-final {t_final:g}: not a whole number of samples of --sample-time "
            f"{sample_time:g} s"
        )
    jobs = None
    if args.jobs is not None:
        try:
            jobs = int(args.jobs)
        except ValueError:
            jobs = 0
        if jobs <= 0:
            raise _usage(f"--jobs {args.jobs}: must be a positive integer")
    from wmr_control.cli.commands import robot_option

    robot = robot_option(args.urdf)
    out = check_output_path(args.out, kind="folder", option="--out")
    check_folder_free(out)
    from wmr_control.core.extras import require

    require("mujoco", "physics", "the MuJoCo plant")  # one line, exit 2, before any work
    from wmr_control.physics import mujoco_plant

    try:  # the timestep's range and whether the robot stands: before the runs
        mujoco_plant(robot, friction=frictions[0], timestep=timestep)
    except ValueError as exc:
        raise _usage(f"--timestep {args.timestep}: {exc}") from None

    from wmr_control.cli.main import file_backend

    file_backend()

    import pandas as pd

    from wmr_control.core.atomic import ResultFolder
    from wmr_control.core.signals import METRIC_NAMES
    from wmr_control.studies.slip import figures, lowest_frictions, slip_study

    def progress(done, total):
        print(f"  run {done}/{total}", file=sys.stderr, flush=True)

    if mc_samples is not None:
        return _monte_carlo(args, out, controllers, friction_range, spread, seed, mc_samples,
                            t_final, sample_time, timestep, robot, jobs, progress)  # fmt: skip

    table = slip_study(
        args.scenario,
        controllers,
        frictions,
        t_final=t_final,
        sample_time=sample_time,
        timestep=timestep,
        robot=robot,
        jobs=jobs,
        progress=progress,
    )
    lowest = lowest_frictions(table)
    figs = figures(table, args.scenario)
    public = table.drop(columns=[c for c in table.columns if c.startswith("_")])
    with ResultFolder(out) as folder:
        folder.write_text("slip.csv", public.to_csv(index=False))
        folder.write_text("lowest_friction.csv", lowest.to_csv(index=False))
        folder.write_figures(figs, "slip")
        settings = {k: v for k, v in vars(args).items() if k != "func"}
        folder.commit(settings=settings)
    with pd.option_context("display.width", 160, "display.float_format", "{:.4g}".format):
        cols = ["controller", "plant", "friction", *METRIC_NAMES, "slip_max", "status"]
        print(f"Slip study, {args.scenario} path (no events), t_final = {t_final:g} s, "
              f"Ts = {sample_time:g} s, MuJoCo timestep {timestep:g} s:")  # fmt: skip
        print(public[cols].to_string(index=False))
        print("\nLowest friction keeping every Table 3 entry within 10 % of the ideal plant:")
        shown = lowest.astype(object).where(lowest.notna(), "-")
        shown.loc[lowest["lowest_friction"].isna(), "lowest_friction"] = "none tested"
        print(shown.to_string(index=False))
    failed = int((public["status"] != "ok").sum())
    if failed:
        print(f"{failed} run(s) failed (status column of slip.csv)", file=sys.stderr)
    print(f"written to {out}/: slip.csv, lowest_friction.csv, slip_path.png, slip_slip.png, "
          "slip_torques.png")  # fmt: skip
    return 0


def _monte_carlo(args, out, controllers, friction, spread, seed, samples, t_final,
                 sample_time, timestep, robot, jobs, progress) -> int:  # fmt: skip
    """``--samples``: the Monte Carlo per controller, into ``montecarlo.csv``."""
    import pandas as pd

    from wmr_control.core.atomic import ResultFolder
    from wmr_control.studies.slip import slip_monte_carlo

    tables = []
    for controller in controllers:
        table = slip_monte_carlo(
            controller, samples, friction=friction, spread=spread, seed=seed,
            scenario=args.scenario, t_final=t_final, sample_time=sample_time,
            timestep=timestep, robot=robot, jobs=jobs, progress=progress,
        )  # fmt: skip
        tables.append(table.assign(controller=controller))
    table = pd.concat(tables, ignore_index=True)
    table = table[["controller", *[c for c in table.columns if c != "controller"]]]
    with ResultFolder(out) as folder:
        folder.write_text("montecarlo.csv", table.to_csv(index=False))
        folder.commit(settings={k: v for k, v in vars(args).items() if k != "func"})
    print(f"Slip Monte Carlo, {args.scenario} path (no events), {samples} samples per "
          f"controller, friction {friction[0]:g} to {friction[1]:g} (log-uniform), mass "
          f"factors within {spread:g}, seed {seed}, t_final = {t_final:g} s:")  # fmt: skip
    for controller, group in table.groupby("controller", sort=False):
        ok = int((group["status"] == "ok").sum())
        within = int(group["within"].sum())
        print(f"  {controller}: {ok}/{len(group)} runs completed, {within} with every Table 3 "
              "entry within 10 % of the ideal plant's")  # fmt: skip
    print(f"written to {out}/: montecarlo.csv")
    return 0
