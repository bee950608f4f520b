"""The paper's experiment end to end: both scenarios, both controllers, Table 3.

:func:`reproduce` runs Simulations I and II with the OASMC and the ASMC,
returns the Table 3 integrals with the paper's values and their ratios, and
optionally writes the figures and a JSON file with the settings used.
"""

from __future__ import annotations

import os
import platform
from collections.abc import Mapping
from pathlib import Path

import control
import numpy as np
import scipy
import sympy

from wmr_control.blocks.metrics import METRIC_NAMES, METRIC_UNITS
from wmr_control.core.signals import metric_label
from wmr_control.loop.scenarios import PAPER_TABLE3
from wmr_control.loop.simulate import DEFAULT_SOLVER, SimulationResult, run_scenario

#: Every signal of every run of :func:`reproduce` to Parquet or CSV
#: (``scenario, controller, time``, then one column per signal).
from wmr_control.output.response import save_signals

__all__ = [
    "reproduce",
    "save_signals",
    "table3_text",
    "discrepancies",
    "compiling",
    "select_runs",
    "RUNS",
    "PHYSICAL_LIMITS",
    "DESIGN_SECTIONS",
]

RUNS = (("sim1", "oasmc"), ("sim1", "asmc"), ("sim2", "oasmc"), ("sim2", "asmc"))
SCENARIO_NAMES = {"sim1": "Simulation I", "sim2": "Simulation II"}
CONTROLLER_NAMES = {"oasmc": "OASMC", "asmc": "ASMC"}

#: The physical limit of each Table 3 error integral: the smallest value any
#: controller can reach over [0, 5 s] with ``|tau| <= 15`` N m from the paper's
#: initial conditions (``wmr-control bound --table``; docs/design.md,
#: "The bounds against Table 3"). A 20 s integral is at least its [0, 5 s] part.
PHYSICAL_LIMITS = {
    ("sim1", "int_q1_sq"): 0.00477,
    ("sim1", "int_q2_sq"): 4.461e-05,
    ("sim1", "int_q3_sq"): 0.008548,
    ("sim2", "int_q1_sq"): 0.002041,
    ("sim2", "int_q2_sq"): 0.0001382,
    ("sim2", "int_q3_sq"): 0.01821,
}
#: Where docs/design.md explains each kind of discrepancy with the paper.
DESIGN_SECTIONS = {
    "limit": 'docs/design.md, "Physical limits" > "The bounds against Table 3"',
    "effort": 'docs/design.md, "8. The ASMC baseline" and "Is the OASMC a good controller?"',
    "gains": 'docs/design.md, "5. Adaptive gains: parameters and initial values" and '
    '"The initial adaptive gains in the light of the bound"',
}
#: ours / paper beyond this factor (either way) marks an error integral.
FAR = 3.0
#: The ASMC / OASMC effort ratio marked when ours and the paper's differ by more.
EFFORT_FAR = 2.0


def select_runs(scenarios=None, controllers=None) -> tuple:
    """The runs of :data:`RUNS` with the given scenarios and controllers.

    Parameters
    ----------
    scenarios, controllers : sequence of str, optional
        Default all (``sim1, sim2``; ``oasmc, asmc``).

    Raises
    ------
    ValueError
        An unknown or repeated name, or none, naming what is allowed.

    Examples
    --------
    >>> select_runs(["sim2"], ["asmc", "oasmc"])
    (('sim2', 'oasmc'), ('sim2', 'asmc'))
    """
    chosen = {}
    for what, names, allowed in (
        ("scenario", scenarios, ("sim1", "sim2")),
        ("controller", controllers, ("oasmc", "asmc")),
    ):
        names = list(allowed if names is None else names)
        bad = [n for n in names if n not in allowed]
        if bad or not names:
            raise ValueError(
                f"{what} {','.join(map(str, names)) or '(none)'}: allowed names are "
                f"{', '.join(allowed)}"
            )
        if len(set(names)) != len(names):
            raise ValueError(f"{what} {','.join(names)}: a name is given twice")
        chosen[what] = set(names)
    return tuple((s, c) for s, c in RUNS if s in chosen["scenario"] and c in chosen["controller"])


def _fault_point(moment: str) -> None:
    """A named moment of :func:`reproduce`'s writing (a hook for fault-injection tests)."""


def _versions() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    try:
        ours = version("wmr-control")
    except PackageNotFoundError:  # pragma: no cover - run from a source tree
        ours = "unknown"
    return {
        "wmr-control": ours,
        "python": platform.python_version(),
        "control": control.__version__,
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "sympy": sympy.__version__,
    }


def _inside(path, folder, out) -> str | None:
    """``path`` relative to the result folder being written (``out``), or
    None: no path, no folder, or a path outside it."""
    if path is None or out is None:
        return None
    try:
        return Path(path).resolve().relative_to(Path(folder).resolve()).as_posix()
    except ValueError:
        return None


def reproduce(
    out_dir: str | Path | None = None,
    json_path: str | Path | None = None,
    *,
    t_final: float | None = None,
    params: Mapping | None = None,
    progress=None,
    signals_path: str | Path | None = None,
    runs=RUNS,
    **options,
) -> dict:
    """Run the four simulations of Table 3.

    Parameters
    ----------
    out_dir : path, optional
        Where to write the PNG figures and ``manifest.json`` (none if omitted).
        The folder is written as one commit (:class:`wmr_control.core.atomic.ResultFolder`):
        killed at any moment it holds the previous complete result or the new
        one; a second concurrent writer into it is refused before any work.
    json_path : path, optional
        Where to write the metrics and settings as JSON (atomically; inside
        ``out_dir`` it is part of the folder's commit).
    t_final : float, optional
        Final time (s); the scenarios' default (20 s) if omitted.
    params : dict, optional
        Parameter overrides for every run.
    progress : callable, optional
        Called with a label after each run.
    signals_path : path, optional
        Save every signal of every run (``.parquet``/``.pq`` or ``.csv``);
        inside ``out_dir`` it is part of the folder's commit.
    runs : sequence of (scenario, controller), optional
        A subset of :data:`RUNS` (:func:`select_runs`); default all four.
    **options
        Passed to :func:`wmr_control.loop.simulate.run_scenario` (``s0``,
        ``tracking``, ``sdot``, ``switching``, ``rtol``, ``max_rhs_calls`` …).

    Returns
    -------
    dict
        ``{"sim1": {"oasmc": {...}, "asmc": {...}}, "sim2": {...},
        "settings": {...}}`` and, under ``"results"``, the
        :class:`SimulationResult` objects (not written to JSON).
    """
    from contextlib import nullcontext

    from wmr_control.core.atomic import ResultFolder, atomic_write_json
    from wmr_control.output.progress import step

    runs = tuple((str(s), str(c)) for s, c in runs)
    unknown = [r for r in runs if r not in RUNS]
    if unknown or not runs:
        raise ValueError(f"runs {unknown or '(none)'}: each must be one of {list(RUNS)}")
    # Machine code for the four loops: compiled once per machine (about half
    # a minute), loaded from the disk cache in every later run.
    options.setdefault("compiled", True)

    folder = ResultFolder(out_dir) if out_dir is not None else nullcontext()
    with folder as out:  # locks the folder before any simulation
        results: dict = {}
        metrics: dict = {}
        settings: dict = {}
        for scenario, controller in runs:
            with compiling(scenario, controller, options["compiled"]):
                res = run_scenario(scenario, controller, params=params, t_final=t_final, **options)
            results.setdefault(scenario, {})[controller] = res
            metrics.setdefault(scenario, {})[controller] = res.metrics
            settings[f"{scenario}/{controller}"] = _jsonable(res.settings) | {
                "rhs_calls": res.rhs_calls,
                "wall_time_s": round(res.wall_time, 3),
            }
            if progress is not None:
                progress(f"{scenario} {controller}")
        _fault_point("simulated")
        figures = []
        if out is not None:
            with step(f"drawing the figures into {out_dir}", after=1.0):
                rendered = _render_figures(results, out.stage)
            for paths in rendered:
                for path in paths:
                    name = out.adopt(path)
                    figures.append(str(Path(out_dir) / name))
                    _fault_point(f"figure {name}")
        versions = _versions()
        payload = {
            **metrics,
            "settings": {
                "runs": settings,
                "t_final": t_final,
                "solver_defaults": DEFAULT_SOLVER,
                "paper_table3": PAPER_TABLE3,
                "versions": versions,
                "figures": figures,
            },
        }
        json_inside = _inside(json_path, out_dir, out)
        if json_inside is not None:
            out.write_json(json_inside, payload)
            _fault_point("json")
        signals_inside = _inside(signals_path, out_dir, out)
        if signals_inside is not None:
            save_signals(results, out.stage_path(signals_inside))
            _fault_point("signals")
        if out is not None:
            _fault_point("before commit")
            out.commit(
                settings=_jsonable({"t_final": t_final, "params": params or {}, **options}),
                versions=versions,
            )
            _fault_point("committed")
        if json_path is not None and json_inside is None:
            Path(json_path).parent.mkdir(parents=True, exist_ok=True)
            atomic_write_json(json_path, payload)
        if signals_path is not None and signals_inside is None:
            save_signals(results, signals_path)
    payload["results"] = results
    return payload


def compiling(scenario: str, controller: str, compiled=True):
    """A context manager that says, if the run inside is still going after
    1 s, that it compiles the loop to machine code once per machine (a run
    whose machine code is on disk takes a fraction of that);
    :func:`wmr_control.output.progress.step`. Nothing for ``compiled`` other
    than True."""
    from contextlib import nullcontext

    from wmr_control.output.progress import step

    if compiled is not True:
        return nullcontext()
    try:
        from wmr_control.engine.cache import cache_dir

        where = f", kept in {cache_dir()}"
    except Exception:  # noqa: BLE001 - only for the message
        where = ""
    return step(
        f"compiling the {SCENARIO_NAMES.get(scenario, scenario)} loop with the "
        f"{CONTROLLER_NAMES.get(controller, controller)} to machine code "
        f"(once per machine, 10-60 s{where})",
        after=1.0,
    )


def _picklable(obj) -> bool:
    import pickle

    try:
        pickle.dumps(obj)
    except (pickle.PicklingError, AttributeError, TypeError):
        return False
    return True


def _render_figures(results: Mapping, folder) -> list[list]:
    """Each scenario's figures (paths in ``folder``), in scenario order.

    Drawing is most of ``reproduce``'s time: with more than one core, every
    scenario after the first is drawn in a worker process meanwhile (the
    figures are the same; if a worker cannot be had, they are drawn here).
    """
    from wmr_control.output.plots import scenario_figures

    items = list(results.items())
    pending = []
    pool = None
    if len(items) > 1 and (os.cpu_count() or 1) > 1 and _picklable(scenario_figures):
        try:
            import multiprocessing as mp

            from wmr_control.core.processes import worker_pool

            context = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
            pool = worker_pool(len(items) - 1, mp_context=context)
            pending = [pool.submit(scenario_figures, by, sc, folder) for sc, by in items[1:]]
        except (OSError, ValueError, ImportError):
            pool, pending = None, []
    try:
        out = [scenario_figures(items[0][1], items[0][0], folder)] if items else []
        if pool is not None:
            out += [future.result() for future in pending]
        else:
            out += [scenario_figures(by, sc, folder) for sc, by in items[1:]]
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    return out


def _jsonable(value):
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, SimulationResult):  # pragma: no cover - not expected in settings
        return None
    return value if isinstance(value, (str, int, float, bool, type(None))) else repr(value)


def _runs_of(metrics: Mapping) -> tuple:
    return tuple((s, c) for s, c in RUNS if isinstance(metrics.get(s), Mapping) and c in metrics[s])


def _mark(scenario: str, controller: str, key: str, ours: float) -> str:
    """``*`` for a paper value below the physical limit, ``!`` for ours / paper
    beyond :data:`FAR` on an error integral, else ``""``."""
    paper = PAPER_TABLE3[scenario][controller][key]
    limit = PHYSICAL_LIMITS.get((scenario, key))
    if limit is not None and paper < limit:
        return "*"
    if key in ERROR_KEYS and not (1 / FAR <= ours / paper <= FAR):
        return "!"
    return ""


ERROR_KEYS = ("int_q1_sq", "int_q2_sq", "int_q3_sq")


def _effort(values: Mapping) -> float:
    return values["int_tauR_sq"] + values["int_tauL_sq"]


def _effort_ratios(metrics: Mapping, runs) -> list[tuple]:
    """``(scenario, ours, paper, far)``: the ASMC / OASMC effort ratio of each
    scenario run with both controllers, the paper's, and whether they differ
    by more than :data:`EFFORT_FAR`."""
    out = []
    for scenario in ("sim1", "sim2"):
        if (scenario, "oasmc") in runs and (scenario, "asmc") in runs:
            ours = _effort(metrics[scenario]["asmc"]) / _effort(metrics[scenario]["oasmc"])
            table = PAPER_TABLE3[scenario]
            paper = _effort(table["asmc"]) / _effort(table["oasmc"])
            out.append((scenario, ours, paper, not 1 / EFFORT_FAR <= ours / paper <= EFFORT_FAR))
    return out


def table3_text(metrics: Mapping) -> str:
    """Table 3 as text: ours, the paper's, and ours / paper for each entry.

    The ratio carries ``*`` where the paper's value is below the physical
    limit and ``!`` where ours is more than :data:`FAR` times off on an error
    integral; :func:`discrepancies` explains them. With both controllers of a
    scenario, a line gives the ASMC / OASMC effort ratio beside the paper's.
    """
    runs = _runs_of(metrics)
    lines = []
    header = f"{'quantity':<16}{'unit':<11}" + "".join(f"{s + ' ' + c:>31}" for s, c in runs)
    lines.append(header)
    lines.append(" " * 27 + "".join(f"{'ours  paper  ratio':>30} " for _ in runs))
    for key, unit in zip(METRIC_NAMES, METRIC_UNITS):
        row = f"{metric_label(key):<16}{unit:<11}"
        for scenario, controller in runs:
            ours = metrics[scenario][controller][key]
            paper = PAPER_TABLE3[scenario][controller][key]
            mark = _mark(scenario, controller, key, ours)
            row += f"{ours:>12.4g} {paper:>8.4g} {ours / paper:>7.3g}".rjust(30) + f"{mark:<1}"
        lines.append(row.rstrip())
    for scenario, ours, paper, far in _effort_ratios(metrics, runs):
        lines.append(
            f"{scenario}: control effort ASMC / OASMC = {ours:.3g} (paper: {paper:.3g})"
            + (" !" if far else "")
        )
    return "\n".join(lines)


def discrepancies(metrics: Mapping) -> list[str]:
    """One line per kind of marked discrepancy of :func:`table3_text` with the
    paper, each naming the section of ``docs/design.md`` that explains it.

    Parameters
    ----------
    metrics : dict
        ``{scenario: {controller: {metric: value}}}`` (what :func:`reproduce`
        returns).

    Returns
    -------
    list of str
        Empty when nothing is marked.
    """
    runs = _runs_of(metrics)
    lines = []
    below = [
        (s, c, k)
        for s, c in runs
        for k in ERROR_KEYS
        if PAPER_TABLE3[s][c][k] < PHYSICAL_LIMITS.get((s, k), 0.0)
    ]
    if below:
        what = "; ".join(
            f"{s} {c.upper()} {metric_label(k)} {PAPER_TABLE3[s][c][k]:.4g} < "
            f"{PHYSICAL_LIMITS[(s, k)]:.4g}"
            for s, c, k in below
        )
        lines.append(
            f"* the paper's value is below the physical limit ({what}): no controller with "
            f"|tau| <= 15 N m reaches it from the stated initial pose; {DESIGN_SECTIONS['limit']}"
        )
    far_effort = [
        f"{scenario} {ours:.3g} against {paper:.3g}"
        for scenario, ours, paper, far in _effort_ratios(metrics, runs)
        if far
    ]
    if far_effort:
        lines.append(
            f"! ASMC / OASMC effort far from the paper's ({'; '.join(far_effort)}): the "
            "paper does not specify its ASMC; ours is a textbook ASMC on the same model "
            f"and gains, and neither is tuned to confirm the claim; {DESIGN_SECTIONS['effort']}"
        )
    far = [
        (metrics[s][c][k] / PAPER_TABLE3[s][c][k], s, c, k)
        for s, c in runs
        for k in ERROR_KEYS
        if _mark(s, c, k, metrics[s][c][k]) == "!"
    ]
    if far:
        worst = max(far, key=lambda x: max(x[0], 1 / x[0]))
        lines.append(
            f"! {len(far)} error integral(s) more than {FAR:g}x off the paper's (up to "
            f"{worst[0]:.3g}x, {worst[1]} {worst[2].upper()} {metric_label(worst[3])}): they are "
            "dominated by the first second's transient, set by the initial adaptive gains "
            "the paper does not state (gain0 = 5 lowers sim1 OASMC int q1^2 by 76 %); "
            f"{DESIGN_SECTIONS['gains']}"
        )
    return lines
