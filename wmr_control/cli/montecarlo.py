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
import io
import json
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
    p.add_argument("--format", choices=("parquet", "csv"), default="parquet")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="a Dask scheduler (tcp://host:8786): chunks go to its workers",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from wmr_control.output.atomic import UsageError, check_output_path

    controllers = [c.strip() for c in args.controller.split(",") if c.strip()]
    bad = [c for c in controllers if c not in ("oasmc", "asmc")]
    if bad or not controllers:
        raise UsageError(f"--controller {args.controller}: allowed names are oasmc, asmc")
    if args.samples <= 0:
        raise UsageError(f"--samples {args.samples}: must be a positive integer")
    if args.chunk_size <= 0:
        raise UsageError(f"--chunk-size {args.chunk_size}: must be a positive integer")
    if not 0 <= args.spread < 1:
        raise UsageError(f"--spread {args.spread}: must be in [0, 1)")
    if args.t_final is not None and not args.t_final > 0:
        raise UsageError(f"--t-final {args.t_final}: must be > 0")
    out = check_output_path(args.out, kind="folder", option="--out")
    client = None
    if args.scheduler:
        try:
            from distributed import Client

            client = Client(args.scheduler, timeout="10s")
        except OSError as exc:
            raise UsageError(f"--scheduler {args.scheduler}: cannot connect ({exc})") from None

    import pandas as pd

    from wmr_control.blocks.metrics import METRIC_NAMES
    from wmr_control.output.atomic import atomic_write_bytes, atomic_write_text, write_table
    from wmr_control.studies.montecarlo import figures, monte_carlo, summary

    out.mkdir(parents=True, exist_ok=True)
    spread = {key: args.spread for key in ("plant_M", "plant_I", "plant_I_w")}
    tables = []
    for controller in controllers:
        tables.append(
            monte_carlo(
                args.scenario,
                controller,
                args.samples,
                spread=spread,
                seed=args.seed,
                t_final=args.t_final,
                chunk_size=args.chunk_size,
                client=client,
                checkpoint=out / "chunks" / controller,
                progress=True,
            )
        )
    table = pd.concat(tables, ignore_index=True)
    stats = summary(table)
    name = f"montecarlo.{args.format}"
    write_table(table, out / name)
    atomic_write_text(out / "summary.csv", stats.to_csv(index=False))
    written = [name, "summary.csv"]
    for key, fig in figures(table).items():
        png = io.BytesIO()
        fig.savefig(png, format="png", dpi=120)
        atomic_write_bytes(out / f"montecarlo_{key}.png", png.getvalue())
        written.append(f"montecarlo_{key}.png")
    manifest = {
        "files": written,
        "settings": {k: v for k, v in vars(args).items() if k != "func"},
        "runs": int(len(table)),
        "failed": int((table["status"] != "ok").sum()),
    }
    atomic_write_text(out / "manifest.json", json.dumps(manifest, indent=2))
    with pd.option_context("display.width", 120, "display.float_format", "{:.4g}".format):
        print(f"Monte Carlo, {args.scenario}, {args.samples} samples, seed {args.seed}:")
        print(stats.to_string(index=False))
    failed = manifest["failed"]
    if failed:
        first = table[table["status"] != "ok"].iloc[0]
        print(
            f"{failed} run(s) failed; first: sample {first['sample']}: {first['status']}",
            file=sys.stderr,
        )
    print(f"written to {out}/: {', '.join(written)} (metrics: {', '.join(METRIC_NAMES)})")
    if client is not None:
        client.close()
    return 0
