"""``wmr-control sampled``: Table 3 against the controller's sample rate.

Runs the sampled-data loop (a continuous robot, the discrete controller,
torques held between samples) of a scenario for every controller, sample
rate and encoder resolution, beside the continuous loop, and writes into
``--out`` as one atomic commit: ``rates.csv`` (one row per run: the five
Table 3 integrals, their deviation from the continuous loop, the largest
torque, the status), ``minimum_rates.csv`` (per controller and encoder, the
lowest rate from which on every entry stays within 10 % of the continuous
value), ``rates_metrics.png`` (each metric against the rate),
``rates_torques.png`` (the torques at the slowest rate that still tracks)
and ``manifest.json``.
"""

from __future__ import annotations

import argparse
import math
import sys

__all__ = ["add_parser", "run", "parse_rates", "parse_encoders"]


def add_parser(subparsers) -> None:
    from wmr_control.cli.commands import add_scenario_and_controllers

    p = subparsers.add_parser(
        "sampled",
        help="rate study: Table 3 of the sampled-data loop against sample rate and encoder",
        description=__doc__.split("\n\n")[1] if __doc__ else None,
    )
    add_scenario_and_controllers(p, "sim1 or sim2")
    p.add_argument(
        "--rates",
        default="50,100,200,500,1000,2000",
        metavar="HZ",
        help="comma-separated sample rates in Hz (default 50,100,200,500,1000,2000)",
    )
    p.add_argument(
        "--encoder",
        default="1024,4096,ideal",
        metavar="COUNTS",
        help="comma-separated counts per wheel revolution, or 'ideal' (default 1024,4096,ideal)",
    )
    p.add_argument("--delay", default="0", metavar="N", help="computation delay: 0 or 1 samples")
    p.add_argument(
        "--implementation", default="python", metavar="IMPL", help="controller step: python or c"
    )
    p.add_argument("--t-final", default=None, metavar="S", help="final time (s), default 20")
    p.add_argument("--jobs", default=None, metavar="N", help="worker processes (default: CPUs)")
    p.add_argument(
        "--compiled",
        action="store_true",
        help="run each loop as numba machine code (the same results; faster)",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.set_defaults(func=run)


def _number(text: str, option: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise _usage(f"{option} {text}: not a number") from None
    if not math.isfinite(value):
        raise _usage(f"{option} {text}: must be finite")
    return value


def _usage(message: str):
    from wmr_control.core.atomic import UsageError

    return UsageError(message)


def parse_rates(text: str, t_final: float) -> list[float]:
    """Sample rates (Hz) from ``"50,100"``; each > 0 and a whole number of
    samples in ``t_final``."""
    items = [s.strip() for s in text.split(",") if s.strip()]
    if not items:
        raise _usage(f"--rates {text!r}: give at least one rate in Hz")
    rates = []
    for item in items:
        rate = _number(item, "--rates")
        if rate <= 0:
            raise _usage(f"--rates {item}: must be > 0 (Hz)")
        n = t_final * rate
        if abs(n - round(n)) > 1e-6 * max(1.0, n):
            raise _usage(
                f"--rates {item}: t_final = {t_final:g} s is not a whole number of samples at "
                f"{rate:g} Hz"
            )
        rates.append(rate)
    if len(set(rates)) != len(rates):
        raise _usage(f"--rates {text}: a rate is repeated")
    return rates


def parse_encoders(text: str) -> list[int | None]:
    """Encoder resolutions from ``"1024,4096,ideal"`` (``None`` for ideal)."""
    items = [s.strip() for s in text.split(",") if s.strip()]
    if not items:
        raise _usage(f"--encoder {text!r}: give counts per revolution or 'ideal'")
    out: list[int | None] = []
    for item in items:
        if item.lower() == "ideal":
            out.append(None)
            continue
        try:
            counts = int(item)
        except ValueError:
            raise _usage(
                f"--encoder {item}: must be a positive integer (counts per revolution) or 'ideal'"
            ) from None
        if counts <= 0:
            raise _usage(f"--encoder {item}: must be a positive integer (counts per revolution)")
        out.append(counts)
    if len(set(out)) != len(out):
        raise _usage(f"--encoder {text}: an entry is repeated")
    return out


def run(args: argparse.Namespace) -> int:
    from wmr_control.core.atomic import check_folder_free, check_output_path

    if args.scenario not in ("sim1", "sim2"):
        raise _usage(f"--scenario {args.scenario}: allowed names are sim1, sim2")
    controllers = [c.strip() for c in args.controller.split(",") if c.strip()]
    bad = [c for c in controllers if c not in ("oasmc", "asmc")]
    if bad or not controllers or len(set(controllers)) != len(controllers):
        raise _usage(f"--controller {args.controller}: allowed names are oasmc, asmc (each once)")
    t_final = 20.0 if args.t_final is None else _number(args.t_final, "--t-final")
    if not t_final > 0:
        raise _usage(f"--t-final {args.t_final}: must be > 0 (s)")
    rates = parse_rates(args.rates, t_final)
    encoders = parse_encoders(args.encoder)
    if args.delay not in ("0", "1"):
        raise _usage(f"--delay {args.delay}: allowed values are 0, 1 (samples)")
    if args.implementation not in ("python", "c"):
        raise _usage(f"--implementation {args.implementation}: allowed values are python, c")
    jobs = None
    if args.jobs is not None:
        try:
            jobs = int(args.jobs)
        except ValueError:
            jobs = 0
        if jobs <= 0:
            raise _usage(f"--jobs {args.jobs}: must be a positive integer")
    if args.compiled and args.implementation == "c":
        raise _usage("--compiled: the compiled loop runs its own step; drop --implementation c")
    if args.implementation == "c":
        from wmr_control.engine.ccode import c_compiler

        if c_compiler() is None:
            raise _usage("--implementation c: no C compiler found ($CC, cc, gcc or clang)")
    out = check_output_path(args.out, kind="folder", option="--out")
    check_folder_free(out)

    from wmr_control.cli.main import file_backend

    file_backend()

    from wmr_control.core.atomic import ResultFolder
    from wmr_control.core.signals import METRIC_NAMES
    from wmr_control.studies.rates import figures, minimum_rates, rate_study

    def progress(done, total):
        print(f"  run {done}/{total}", file=sys.stderr, flush=True)

    table = rate_study(
        args.scenario,
        controllers,
        rates,
        encoders,
        t_final=t_final,
        delay=int(args.delay),
        implementation=args.implementation,
        jobs=jobs,
        progress=progress,
        compiled=args.compiled,
    )
    minimum = minimum_rates(table)
    figs = figures(table, args.scenario)
    public = table.drop(columns=[c for c in table.columns if c.startswith("_")])
    with ResultFolder(out) as folder:
        folder.write_text("rates.csv", public.to_csv(index=False))
        folder.write_text("minimum_rates.csv", minimum.to_csv(index=False))
        folder.write_figures(figs, "rates")
        settings = {k: v for k, v in vars(args).items() if k != "func"}
        folder.commit(settings=settings)
    import pandas as pd

    with pd.option_context("display.width", 140, "display.float_format", "{:.4g}".format):
        cols = ["controller", "encoder", "rate_hz", *METRIC_NAMES, "status"]
        print(f"Rate study, {args.scenario}, t_final = {t_final:g} s:")
        print(public[cols].to_string(index=False))
        print("\nLowest rate keeping every Table 3 entry within 10 % of the continuous loop:")
        print(minimum.to_string(index=False))
    failed = int((public["status"] != "ok").sum())
    if failed:
        print(f"{failed} run(s) failed (status column of rates.csv)", file=sys.stderr)
    print(f"written to {out}/: rates.csv, minimum_rates.csv, rates_metrics.png, rates_torques.png")
    return 0
