"""``wmr-control montecarlo``: robustness of the controllers over sampled robots.

Runs :func:`wmr_control.studies.montecarlo.monte_carlo` for each controller with the
same samples (same seed: common random numbers, so the controllers are
compared on the same robots), prints the summary (mean, p5, p50, p95 of each
Table 3 integral per controller) and writes, into ``--out``: the table
(``montecarlo.parquet`` or ``.csv``), ``summary.csv``, two figures and
``manifest.json``, each atomically. Chunks are saved under
``--out/chunks/<controller>`` as they finish, so a killed run resumes.
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "montecarlo",
        help="Monte Carlo runs over uncertain robots (compiled batch engine; Dask optional)",
        description=__doc__.split("\n\n")[1] if __doc__ else None,
    )
    p.add_argument("--scenario", default="sim1", choices=("sim1", "sim2"))
    p.add_argument(
        "--controller",
        default="oasmc,asmc",
        metavar="NAMES",
        help="comma-separated: oasmc, asmc (default both)",
    )
    p.add_argument("--samples", type=int, default=1000, metavar="N")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--spread",
        type=float,
        default=0.25,
        metavar="F",
        help="relative half-width of the uniform spread of M, I, I_w (default 0.25)",
    )
    p.add_argument(
        "--t-final",
        type=float,
        default=None,
        metavar="S",
        help="final time (s), default the scenario's 20",
    )
    p.add_argument("--chunk-size", type=int, default=250, metavar="N")
    p.add_argument(
        "--format",
        choices=("parquet", "csv"),
        default=None,
        help="the table's format (default: parquet with pyarrow installed, else csv)",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="a Dask scheduler (tcp://host:8786): chunks go to its workers",
    )
    p.add_argument(
        "--cluster-timeout",
        type=float,
        default=120.0,
        metavar="S",
        help="with --scheduler: stop when no worker is connected, or no chunk finishes, for S "
        "seconds (finished chunks are kept; the same command resumes); default 120 (the first "
        "chunk, while cold workers compile, gets up to 600 s)",
    )
    p.add_argument(
        "--sample-time",
        metavar="S|LOW:HIGH",
        help="run the controllers as on a robot: sampled every S seconds (the sampled-data "
        "loop, docs/embedded.md), or a sample time drawn per run, log-uniform on [LOW, HIGH]",
    )
    p.add_argument(
        "--encoder",
        type=int,
        default=None,
        metavar="N",
        help="with --sample-time: wheel encoders of N counts per revolution (default ideal)",
    )
    p.add_argument(
        "--delay",
        type=int,
        default=0,
        choices=(0, 1),
        help="with --sample-time: computation delay in samples (default 0)",
    )
    p.add_argument(
        "--urdf",
        metavar="FILE",
        help="run your robot from this URDF file (the controller's nominal model from the "
        "same file); --spread then applies to its masses and inertias, by name",
    )
    p.set_defaults(func=run)


#: Every file this command writes into ``--out`` (one table format at a time).
RESULT_FILES = (
    "montecarlo.parquet",
    "montecarlo.csv",
    "summary.csv",
    "montecarlo_distributions.png",
    "montecarlo_effort_vs_tracking.png",
    "montecarlo_sample_rate.png",
)


def _check(args: argparse.Namespace) -> tuple[list, object]:
    """Every usage error, before any work: UsageError (one line, exit 2)."""
    import math

    from wmr_control.core.atomic import UsageError, check_folder_free, check_output_path

    controllers = [c.strip() for c in args.controller.split(",") if c.strip()]
    bad = [c for c in controllers if c not in ("oasmc", "asmc")]
    if bad or not controllers:
        raise UsageError(f"--controller {args.controller}: allowed names are oasmc, asmc")
    twice = sorted({c for c in controllers if controllers.count(c) > 1})
    if twice:
        raise UsageError(
            f"--controller {args.controller}: {', '.join(twice)} given twice (each controller "
            "runs once on the same robots)"
        )
    if args.samples <= 0:
        raise UsageError(f"--samples {args.samples}: must be a positive integer")
    if args.seed < 0:
        raise UsageError(f"--seed {args.seed}: must be an integer >= 0")
    if args.chunk_size <= 0:
        raise UsageError(f"--chunk-size {args.chunk_size}: must be a positive integer")
    if not (math.isfinite(args.spread) and 0 <= args.spread < 1):
        raise UsageError(f"--spread {args.spread:g}: must be in [0, 1)")
    if args.t_final is not None and not (math.isfinite(args.t_final) and args.t_final > 0):
        raise UsageError(f"--t-final {args.t_final:g}: must be a finite number > 0 (s)")
    if not (math.isfinite(args.cluster_timeout) and args.cluster_timeout > 0):
        raise UsageError(
            f"--cluster-timeout {args.cluster_timeout:g}: must be a finite number > 0 (s)"
        )
    args.sampling = _sampling(args)
    if args.scheduler is not None and not _address_ok(args.scheduler):
        raise UsageError(f"--scheduler {args.scheduler}: not a scheduler address (tcp://HOST:PORT)")
    out = check_output_path(args.out, kind="folder", option="--out")
    if out.exists():
        check_folder_free(out)
    if args.format is None:  # the README's command runs after the core install
        import importlib.util

        args.format = "parquet" if importlib.util.find_spec("pyarrow") is not None else "csv"
        if args.format == "csv":
            print(
                "note: pyarrow is not installed: writing montecarlo.csv (pip install "
                '"wmr-control[parquet]" for .parquet)',
                file=sys.stderr,
            )
    if args.format == "parquet":
        from wmr_control.core.extras import MissingExtra, require

        try:
            require("pyarrow", "parquet", "--format parquet")
        except MissingExtra as exc:
            raise UsageError(f"--format parquet: {exc} (or --format csv)") from None
    if args.scheduler is not None:
        from wmr_control.core.extras import MissingExtra, require

        try:
            require("dask.distributed", "cluster", "--scheduler")
        except MissingExtra as exc:
            raise UsageError(f"--scheduler: {exc}") from None
    return controllers, out


def _sampling(args: argparse.Namespace) -> dict:
    """``prepare_study``'s sampled-loop keywords from ``--sample-time``,
    ``--encoder``, ``--delay`` (UsageError naming the option)."""
    import math

    from wmr_control.core.atomic import UsageError

    text = args.sample_time
    if text is None:
        for option, value, default in (
            ("--encoder", args.encoder, None),
            ("--delay", args.delay, 0),
        ):
            if value != default:
                raise UsageError(f"{option} {value}: needs --sample-time (a sampled loop)")
        return {}
    parts = text.split(":")
    try:
        values = [float(v) for v in parts]
    except ValueError:
        raise UsageError(f"--sample-time {text}: not a number (S or LOW:HIGH, seconds)") from None
    from wmr_control.loop.sampled import MAX_BATCH_SAMPLES, MIN_SAMPLE_TIME

    if len(values) > 2 or not all(math.isfinite(v) and v >= MIN_SAMPLE_TIME for v in values):
        raise UsageError(
            f"--sample-time {text}: give S or LOW:HIGH, each a number >= {MIN_SAMPLE_TIME:g} s"
        )
    if len(values) == 2 and not values[0] < values[1]:
        raise UsageError(f"--sample-time {text}: needs LOW < HIGH")
    t_final = 20.0 if args.t_final is None else args.t_final
    if t_final / values[0] > MAX_BATCH_SAMPLES:
        raise UsageError(
            f"--sample-time {text}: {t_final / values[0]:.3g} samples in {t_final:g} s, more "
            f"than the {MAX_BATCH_SAMPLES} one run may take"
        )
    if args.encoder is not None and args.encoder <= 0:
        raise UsageError(f"--encoder {args.encoder}: must be a positive integer (counts per turn)")
    out = {"sample_time": values[0], "delay": args.delay}
    if args.encoder is not None:
        from wmr_control.blocks.sensors import Sensors

        out["sensors"] = Sensors(encoder_counts=args.encoder)
    if len(values) == 2:
        out["distributions"] = {"sample_time": ("loguniform", values[0], values[1])}
    return out


def _address_ok(address: str) -> bool:
    import re

    return bool(re.fullmatch(r"(tcp|tls|inproc|ucx|ws|wss)://[^\s/:]+(:\d{1,5})?/?", address))


def _connect(address: str, timeout: float):
    """A Dask client of ``address``, or a one-line UsageError. The connection
    runs in a daemon thread that this one waits for at most ``timeout``
    seconds (at most 10 s): Dask's own ``timeout`` bounds the TCP connect, not
    the handshake, which waits for good on a port that is not a scheduler
    (an HTTP server)."""
    import threading

    from wmr_control.core.atomic import UsageError

    distributed = __import__("distributed")
    limit = min(timeout, 10.0)
    made: dict = {}

    def connect() -> None:
        try:
            made["client"] = distributed.Client(address, timeout=f"{limit:g}s")
        except BaseException as exc:  # handed to the waiting thread
            made["error"] = exc

    worker = threading.Thread(target=connect, name="wmr-dask-connect", daemon=True)
    worker.start()
    worker.join(limit + 5.0)  # Dask's own timeout first, then ours
    if worker.is_alive():
        raise UsageError(
            f"--scheduler {address}: no Dask scheduler answered within {limit + 5.0:g} s "
            "(is it a Dask scheduler's address?)"
        )
    exc = made.get("error")
    if isinstance(exc, (OSError, TimeoutError, ValueError, TypeError)):
        text = " ".join(str(exc).split())[:200]
        raise UsageError(f"--scheduler {address}: cannot connect ({text})") from None
    if exc is not None:
        raise exc
    return made["client"]


def run(args: argparse.Namespace) -> int:
    from wmr_control.core.atomic import ResultFolder, UsageError

    controllers, out = _check(args)
    from wmr_control.cli.commands import robot_option
    from wmr_control.studies.montecarlo import ClusterError, prepare_study, run_study

    robot = robot_option(args.urdf)
    if robot is not None:
        from symbolic.wmr_model import wmr_model

        model = wmr_model(robot)
        spread = {
            f"plant_{n}": args.spread
            for n in model.mass_properties
            if model.parameter_defaults.get(n, 0.0) != 0.0
        }
    else:
        spread = {key: args.spread for key in ("plant_M", "plant_I", "plant_I_w")}
    client = None
    try:
        with ResultFolder(out) as folder:  # the lock: one writer into --out
            studies = []
            for controller in controllers:  # every setting, sample, checkpoint: before any run
                try:
                    studies.append(
                        prepare_study(
                            args.scenario,
                            controller,
                            args.samples,
                            spread=spread,
                            seed=args.seed,
                            t_final=args.t_final,
                            chunk_size=args.chunk_size,
                            checkpoint=out / "chunks" / controller,
                            robot=robot,
                            **args.sampling,
                        )
                    )
                except ValueError as exc:
                    raise UsageError(str(exc)) from None
            if args.scheduler:
                client = _connect(args.scheduler, args.cluster_timeout)
            tables = []
            for study in studies:
                try:
                    tables.append(
                        run_study(
                            study,
                            client=client,
                            progress=True,
                            cluster_timeout=args.cluster_timeout,
                        )
                    )
                except ClusterError as exc:
                    print(f"wmr-control montecarlo: {exc}", file=sys.stderr)
                    return 1
            _write(args, out, folder, tables)
    finally:
        if client is not None:
            client.close()
    return 0


def _write(args, out, folder, tables) -> None:
    import pandas as pd

    from wmr_control import __version__ as version
    from wmr_control.blocks.metrics import METRIC_NAMES
    from wmr_control.core.atomic import write_table
    from wmr_control.engine.cache import code_key
    from wmr_control.studies.montecarlo import figures, summary

    table = pd.concat(tables, ignore_index=True)
    stats = summary(table)
    name = f"montecarlo.{args.format}"
    write_table(table, folder.stage_path(name))
    folder.write_text("summary.csv", stats.to_csv(index=False))
    written = [name, "summary.csv"]
    written += folder.write_figures(figures(table), "montecarlo", dpi=120)
    # Files of a previous run that this one did not write: removed.
    for old in RESULT_FILES:
        if old not in written and (out / old).exists():
            (out / old).unlink()
    settings = {k: v for k, v in vars(args).items() if k not in ("func", "sampling")}
    failed = int((table["status"] != "ok").sum())
    folder.commit(
        settings={**settings, "runs": int(len(table)), "failed": failed},
        versions={"wmr-control": version, "code": code_key()},
    )
    with pd.option_context("display.width", 120, "display.float_format", "{:.4g}".format):
        print(f"Monte Carlo, {args.scenario}, {args.samples} samples, seed {args.seed}:")
        print(stats.to_string(index=False))
    if failed:
        first = table[table["status"] != "ok"].iloc[0]
        print(
            f"{failed} run(s) failed; first: sample {first['sample']}: {first['status']}",
            file=sys.stderr,
        )
    print(f"written to {out}/: {', '.join(written)} (metrics: {', '.join(METRIC_NAMES)})")
