"""``wmr-control bound``: the physical limit of a Table 3 integral.

Prints the smallest value any controller can reach over [0, T] with the
actuator limit (:func:`wmr_control.studies.optimal.physical_limit`), the paper's
Table 3 value, and ours (the project's OASMC and ASMC over 20 s, and over
[0, T] for a like-for-like comparison). ``--table`` does it for every error
integral of both simulations.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
from pathlib import Path

__all__ = ["add_parser", "run", "check_output_path", "write_json_atomic"]

OBJECTIVES = ("int_q1_sq", "int_q2_sq", "int_q3_sq", "int_tauR_sq", "int_tauL_sq")
ERRORS = OBJECTIVES[:3]
CONTROLLERS = ("oasmc", "asmc")
#: What ``--figure`` can write (matplotlib's formats without a LaTeX install).
FIGURE_FORMATS = ("png", "pdf", "svg", "eps", "ps", "jpg", "jpeg", "tif", "tiff", "webp")


class UsageError(Exception):
    """A bad option or output path, found before any computation."""


def check_output_path(option: str, path: str | None) -> Path | None:
    """The path of an output file, or :class:`UsageError` if it cannot be written.

    The folder must exist and be writable, and the path must not be a folder.
    """
    if path is None:
        return None
    p = Path(path)
    folder = p.parent if str(p.parent) else Path(".")
    if p.is_dir():
        raise UsageError(f"{option} {path}: is a folder, not a file")
    if not folder.is_dir():
        raise UsageError(f"{option} {path}: the folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UsageError(f"{option} {path}: the folder {folder} is not writable")
    if p.exists() and not os.access(p, os.W_OK):
        raise UsageError(f"{option} {path}: the file is not writable")
    return p


def write_json_atomic(path: Path, data) -> None:
    """Write JSON through a temporary file in the same folder and ``os.replace``."""
    folder = path.parent if str(path.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(data, fh, indent=2)
            fh.write("\n")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _parse_constraint(text: str) -> tuple[str, float]:
    if "<=" not in text:
        raise UsageError(
            f"--constraint {text!r}: expected NAME[+NAME...]<=VALUE, "
            "e.g. int_tauR_sq+int_tauL_sq<=60"
        )
    lhs, rhs = text.split("<=", 1)
    names = [n.strip() for n in lhs.split("+")]
    bad = [n for n in names if n not in OBJECTIVES]
    if bad:
        raise UsageError(f"--constraint {text!r}: unknown integral(s) {bad}; allowed: {OBJECTIVES}")
    try:
        value = float(rhs)
    except ValueError:
        raise UsageError(f"--constraint {text!r}: {rhs!r} is not a number") from None
    if not (math.isfinite(value) and value >= 0):
        raise UsageError(f"--constraint {text!r}: the limit must be a finite number >= 0")
    return "+".join(names), value


def _validate(args: argparse.Namespace) -> dict:
    """Everything checkable before any work; raises UsageError."""
    if not (math.isfinite(args.tau_max) and args.tau_max > 0):
        raise UsageError(f"--tau-max {args.tau_max:g}: must be a finite number > 0 (N m)")
    if not (math.isfinite(args.horizon) and 0 < args.horizon <= 5.0):
        raise UsageError(
            f"--horizon {args.horizon:g}: must be in (0, 5] s (the plant is nominal until the "
            "mass uncertainty at 5 s; a longer horizon is no bound for every controller)"
        )
    if args.t_max is not None and not (math.isfinite(args.t_max) and 0 < args.t_max):
        raise UsageError(f"--t-max {args.t_max:g}: must be a finite number > 0 (s)")
    if args.n < 2:
        raise UsageError(f"--n {args.n}: must be >= 2")
    if args.max_n < args.n:
        raise UsageError(f"--max-n {args.max_n}: must be >= --n {args.n}")
    constraints = dict(_parse_constraint(c) for c in args.constraint or ())
    check_output_path("--json", args.json)
    check_output_path("--figure", args.figure)
    if args.figure:
        suffix = Path(args.figure).suffix.lower().lstrip(".")
        if suffix not in FIGURE_FORMATS:
            raise UsageError(
                f"--figure {args.figure}: unknown format {suffix!r}; use one of "
                f"{', '.join(FIGURE_FORMATS)}"
            )
    if args.json and args.figure and Path(args.json).resolve() == Path(args.figure).resolve():
        raise UsageError(f"--json and --figure are the same file {args.json}")
    return constraints


def _ours(scenario: str, horizon: float) -> dict:
    """Our controllers' integrals over 20 s and over [0, T], and the runs."""
    import numpy as np

    from wmr_control.loop.simulate import run_scenario

    out, runs = {}, {}
    for controller in CONTROLLERS:
        res = run_scenario(scenario, controller)
        runs[controller] = res
        out[controller] = {
            "t_final": res.metrics,
            "horizon": {k: float(np.interp(horizon, res.time, res[k])) for k in OBJECTIVES},
            "t_final_s": float(res.time[-1]),
        }
    return out, runs


def _limit(args, scenario: str, objective: str, constraints: dict):
    from wmr_control.studies.optimal import physical_limit

    return physical_limit(
        scenario,
        objective,
        tau_max=args.tau_max,
        horizon=args.horizon,
        constraints=constraints or None,
        n=args.n,
        max_n=args.max_n,
    )


def _report(scenario: str, objective: str, res, ours: dict) -> str:
    from wmr_control.loop.scenarios import PAPER_TABLE3

    flag = (
        "converged"
        if res.converged
        else (
            f"NOT converged (solver {res.solver_converged}, grid {res.grid_converged}, "
            f"re-simulation {res.resimulation_agrees})"
        )
    )
    label = "bound       " if res.converged else "NOT A BOUND "
    lines = [
        f"{scenario} {objective}: physical limit over [0, {res.horizon:g}] s with "
        f"|tau| <= {res.tau_max:g} N m",
        f"  {label} {res.bound:.5g}   (n = {res.n} intervals, {flag}; "
        f"re-simulated {res.resimulated:.5g})",
    ]
    if res.constraints:
        lines.append(f"  subject to   {res.constraints}")
    for c in CONTROLLERS:
        paper = PAPER_TABLE3[scenario][c][objective]
        full = ours[c]["t_final"][objective]
        short = ours[c]["horizon"][objective]
        verdict = "feasible" if paper >= res.bound else "BELOW the limit"
        lines.append(
            f"  {c:<6} paper {paper:<10.4g} ({verdict}, paper/bound {paper / res.bound:.3g})   "
            f"ours {full:.4g} over {ours[c]['t_final_s']:g} s, {short:.4g} over "
            f"[0, {res.horizon:g}] s (ours/bound {short / res.bound:.3g})"
        )
    return "\n".join(lines)


def _table(args, constraints, done: dict | None = None) -> tuple[str, list]:
    from wmr_control.loop.scenarios import PAPER_TABLE3

    rows = []
    for scenario in ("sim1", "sim2"):
        ours, _ = _ours(scenario, args.horizon)
        for objective in ERRORS:
            res = (done or {}).get((scenario, objective))  # already computed
            if res is None:
                res = _limit(args, scenario, objective, constraints)
            row = {
                "scenario": scenario,
                "objective": objective,
                "bound": res.bound,
                "n": res.n,
                "converged": res.converged,
            }
            for c in CONTROLLERS:
                row[c] = {
                    "paper": PAPER_TABLE3[scenario][c][objective],
                    "ours": ours[c]["t_final"][objective],
                    "ours_horizon": ours[c]["horizon"][objective],
                }
            rows.append(row)
    head = f"{'run':<6}{'quantity':<11}{'bound':>10}{'n':>5}" + "".join(
        f"{c + ' paper':>13} {'paper/b':>9} {'ours':>9} {'[0,T]/b':>9}" for c in CONTROLLERS
    )
    lines = [
        f"Table 3 error integrals and their physical limit (|tau| <= {args.tau_max:g} N m, "
        f"bound over [0, {args.horizon:g}] s = T; ours over 20 s; paper/b: the paper's value "
        "over the bound; [0,T]/b: ours over [0, T] over the bound)",
        head,
        "-" * len(head),
    ]
    for row in rows:
        cells = ""
        for c in CONTROLLERS:
            r = row[c]
            mark = "" if r["paper"] >= row["bound"] else "*"
            cells += (
                f"{r['paper']:>12.4g}{mark or ' '} {r['paper'] / row['bound']:>9.3g}"
                f" {r['ours']:>9.4g} {r['ours_horizon'] / row['bound']:>9.3g}"
            )
        conv = "" if row["converged"] else " (not converged)"
        lines.append(
            f"{row['scenario']:<6}{row['objective']:<11}{row['bound']:>10.4g}{row['n']:>5}"
            f"{cells}{conv}"
        )
    lines.append("* the paper's value is below the physical limit: no controller can reach it")
    return "\n".join(lines), rows


def _not_converged(res) -> str:
    """Why a result is no bound (empty when it is one)."""
    if res.converged:
        return ""
    why = []
    if not res.solver_converged:
        statuses = sorted({s["status"] for s in res.starts if not s["success"]})
        why.append(
            "the solver did not converge" + (f" ({', '.join(statuses)})" if statuses else "")
        )
        if any("nfeasib" in s for s in statuses):
            why.append("a constraint may be infeasible")
    if not res.grid_converged:
        why.append("the grid refinement did not converge (--max-n)")
    if not res.resimulation_agrees:
        why.append("the re-simulation does not agree")
    return "; ".join(why)


def _compute(args: argparse.Namespace, constraints: dict) -> dict:
    """The whole computation, writing no file: ``{"data", "figure", "problem"}``
    (the JSON payload, the figure's bytes, why it is no bound)."""
    import io

    from wmr_control.loop.scenarios import PAPER_TABLE3

    ours, runs = _ours(args.scenario, args.horizon)
    res = _limit(args, args.scenario, args.objective, constraints)
    problem = _not_converged(res)
    print(_report(args.scenario, args.objective, res, ours))
    data = {
        "objective": args.objective,
        "scenario": args.scenario,
        "converged": bool(res.converged),
        "bound": res.bound if res.converged else None,
        "paper": {c: PAPER_TABLE3[args.scenario][c][args.objective] for c in CONTROLLERS},
        "ours": {
            c: {
                "t_final": ours[c]["t_final"][args.objective],
                "horizon": ours[c]["horizon"][args.objective],
            }
            for c in CONTROLLERS
        },
        "horizon": res.horizon,
        "tau_max": res.tau_max,
        "constraints": res.constraints,
        "details": res.summary(),
    }
    if problem:
        data["not_a_bound"] = {"value": res.bound, "why": problem}
    if args.table:
        text, rows = _table(args, constraints, {(args.scenario, args.objective): res})
        print()
        print(text)
        data["table"] = rows
        if any(not r["converged"] for r in rows):
            problem = problem or "a bound of the table did not converge"
    figure = None
    if args.figure:
        from wmr_control.studies.optimal import limit_figure

        t_max = res.horizon if args.t_max is None else min(args.t_max, res.horizon)
        fig = limit_figure(res, {"OASMC": runs["oasmc"], "ASMC": runs["asmc"]}, t_max=t_max)
        buffer = io.BytesIO()
        fig.savefig(buffer, dpi=120, format=Path(args.figure).suffix.lower().lstrip("."))
        figure = buffer.getvalue()
    return {"data": json.loads(json.dumps(data, default=float)), "figure": figure,
            "problem": problem}  # fmt: skip


class _Forward:
    """A child's ``sys.stdout``/``sys.stderr``: every write goes to the parent."""

    def __init__(self, conn, name: str) -> None:
        self.conn, self.name = conn, name

    def write(self, text: str) -> int:
        if text:
            self.conn.send((self.name, text))
        return len(text)

    def flush(self) -> None:
        pass

    def isatty(self) -> bool:
        return False


def _child(conn, args, constraints) -> None:  # pragma: no cover - runs in the child
    from wmr_control.core.processes import exit_with_parent

    exit_with_parent()  # a killed parent takes its child with it
    sys.stdout, sys.stderr = _Forward(conn, "out"), _Forward(conn, "err")
    try:
        result = _compute(args, constraints)
        conn.send(("done", result))
    except BaseException as exc:
        try:
            conn.send(("error", exc))
        except Exception:
            conn.send(("error", RuntimeError(f"{type(exc).__name__}: {exc}")))
    finally:
        conn.close()
        os._exit(0)


def _compute_in_child(args, constraints) -> dict:
    """:func:`_compute` in a forked child, its output forwarded here as it
    comes. CasADi and IPOPT do not stop for Ctrl-C while they build or solve
    (CasADi takes it for one failed start and goes on): here the first
    Ctrl-C kills the child at once and raises ``KeyboardInterrupt``."""
    import multiprocessing

    ctx = multiprocessing.get_context("fork")
    mine, theirs = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(theirs, args, constraints), daemon=True)
    proc.start()
    theirs.close()
    try:
        while True:
            if mine.poll(0.05):
                try:
                    kind, payload = mine.recv()
                except EOFError:
                    raise RuntimeError(
                        f"the computation's process ended without a result (exit {proc.exitcode})"
                    ) from None
                if kind == "out":
                    sys.stdout.write(payload)
                    sys.stdout.flush()
                elif kind == "err":
                    sys.stderr.write(payload)
                    sys.stderr.flush()
                elif kind == "done":
                    return payload
                else:
                    raise payload
            elif not proc.is_alive() and not mine.poll(0.05):
                raise RuntimeError(
                    f"the computation's process died (exit {proc.exitcode}) without a result"
                )
    finally:
        if proc.is_alive():
            proc.kill()
        proc.join(timeout=5)
        mine.close()


def run(args: argparse.Namespace) -> int:
    """Run ``wmr-control bound``; the exit status (0: a converged bound; 1: a
    failed or unconverged computation, reported as no bound; 2: usage or file
    error, before any work; 130: interrupted within a second, nothing written).

    The computation runs in a child process (where ``fork`` exists and this
    is the main thread), so that Ctrl-C stops it at once."""
    import threading

    try:
        constraints = _validate(args)
    except UsageError as exc:
        print(f"wmr-control bound: {exc}", file=sys.stderr)
        return 2
    from wmr_control.core.errors import SimulationError

    child = (
        hasattr(os, "fork")
        and threading.current_thread() is threading.main_thread()
        and os.environ.get("WMR_CONTROL_BOUND_IN_PROCESS") != "1"
    )
    try:
        result = (_compute_in_child if child else _compute)(args, constraints)
    except (SimulationError, RuntimeError) as exc:
        print(f"wmr-control bound: the computation failed: {exc}", file=sys.stderr)
        return 1
    if args.figure:
        _write_atomic(Path(args.figure), result["figure"])
        print(f"figure written to {args.figure}")
    if args.json:
        write_json_atomic(Path(args.json), result["data"])
        print(f"results written to {args.json}")
    if result["problem"]:
        print(f"wmr-control bound: no bound: {result['problem']}", file=sys.stderr)
        return 1
    return 0


def _write_atomic(path: Path, data: bytes) -> None:
    """``data`` to ``path`` atomically (a failed write leaves no file and raises)."""
    from wmr_control.core.atomic import atomic_write_bytes

    atomic_write_bytes(path, data)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``bound`` to the ``wmr-control`` sub-commands."""
    p = subparsers.add_parser(
        "bound",
        help="the physical limit of a Table 3 integral under the actuator limit (optimal control)",
        description="The smallest value of a Table 3 integral over [0, T] that any controller "
        "can reach with |tau_R|, |tau_L| <= tau_max, by direct multiple shooting "
        "(CasADi + IPOPT), beside the paper's value and ours.",
    )
    p.add_argument("--scenario", choices=("sim1", "sim2"), default="sim1")
    p.add_argument("--objective", choices=OBJECTIVES, default="int_q1_sq")
    p.add_argument(
        "--tau-max",
        type=float,
        default=15.0,
        metavar="NM",
        help="actuator limit per wheel (N m), default 15",
    )
    p.add_argument(
        "--horizon",
        type=float,
        default=5.0,
        metavar="S",
        help="T (s), at most 5 (the first plant event), default 5",
    )
    p.add_argument("--n", type=int, default=40, help="intervals of the first grid (default 40)")
    p.add_argument("--max-n", type=int, default=640, help="largest grid (default 640)")
    p.add_argument(
        "--constraint",
        action="append",
        metavar="A[+B]<=X",
        help="an upper limit on integrals over [0, T], e.g. "
        "int_tauR_sq+int_tauL_sq<=60 (repeatable)",
    )
    p.add_argument("--json", metavar="FILE", help="write the results as JSON")
    p.add_argument("--figure", metavar="FILE", help="draw the optimum beside OASMC and ASMC")
    p.add_argument(
        "--t-max",
        type=float,
        default=None,
        metavar="S",
        help="right end of the figure's time axis (s), default the horizon",
    )
    p.add_argument(
        "--table",
        action="store_true",
        help="also: Table 3's error integrals of both simulations with their bounds",
    )

    def error(message: str):  # one line, status 2
        print(f"wmr-control bound: {message}", file=sys.stderr)
        sys.exit(2)

    p.error = error
    p.set_defaults(func=run)
    return p
