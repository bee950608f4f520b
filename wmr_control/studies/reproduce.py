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
from wmr_control.loop.scenarios import PAPER_TABLE3
from wmr_control.loop.simulate import DEFAULT_SOLVER, SimulationResult, run_scenario

__all__ = ["reproduce", "save_signals", "table3_text", "RUNS"]

RUNS = (("sim1", "oasmc"), ("sim1", "asmc"), ("sim2", "oasmc"), ("sim2", "asmc"))
LABELS = {
    "int_q1_sq": "int q1^2 dt",
    "int_q2_sq": "int q2^2 dt",
    "int_q3_sq": "int q3^2 dt",
    "int_tauR_sq": "int tauR^2 dt",
    "int_tauL_sq": "int tauL^2 dt",
}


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


def _inside(path: Path, folder: Path) -> str | None:
    try:
        return path.resolve().relative_to(folder.resolve()).as_posix()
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
    **options,
) -> dict:
    """Run the four simulations of Table 3.

    Parameters
    ----------
    out_dir : path, optional
        Where to write the PNG figures and ``manifest.json`` (none if omitted).
        The folder is written as one commit (:class:`wmr_control.output.atomic.ResultFolder`):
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

    from wmr_control.output.atomic import ResultFolder, atomic_write_json

    # Machine code for the four loops: compiled once per machine (about half
    # a minute), loaded from the disk cache in every later run.
    options.setdefault("compiled", True)

    folder = ResultFolder(out_dir) if out_dir is not None else nullcontext()
    with folder as out:  # locks the folder before any simulation
        results: dict = {}
        metrics: dict = {}
        settings: dict = {}
        for scenario, controller in RUNS:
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
            for paths in _render_figures(results, out.stage):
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
        json_inside = None
        if json_path is not None and out is not None:
            json_inside = _inside(Path(json_path), Path(out_dir))
        if json_inside is not None:
            out.write_json(json_inside, payload)
            _fault_point("json")
        signals_inside = None
        if signals_path is not None and out is not None:
            signals_inside = _inside(Path(signals_path), Path(out_dir))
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


def save_signals(results, path) -> Path:
    """Every signal of every run of :func:`reproduce` to Parquet or CSV
    (:func:`wmr_control.output.response.save_signals`: ``scenario, controller,
    time``, then one column per signal)."""
    from wmr_control.output.response import save_signals as save_responses

    return save_responses(results, path)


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
            from concurrent.futures import ProcessPoolExecutor

            context = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
            pool = ProcessPoolExecutor(max_workers=len(items) - 1, mp_context=context)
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


def table3_text(metrics: Mapping) -> str:
    """Table 3 as text: ours, the paper's, and ours / paper for each entry."""
    lines = []
    header = f"{'quantity':<16}{'unit':<11}" + "".join(f"{s + ' ' + c:>30}" for s, c in RUNS)
    lines.append(header)
    lines.append(" " * 27 + "".join(f"{'ours  paper  ratio':>30}" for _ in RUNS))
    for key, unit in zip(METRIC_NAMES, METRIC_UNITS):
        row = f"{LABELS[key]:<16}{unit:<11}"
        for scenario, controller in RUNS:
            ours = metrics[scenario][controller][key]
            paper = PAPER_TABLE3[scenario][controller][key]
            row += f"{ours:>12.4g} {paper:>8.4g} {ours / paper:>7.3g}".rjust(30)
        lines.append(row)
    for scenario in ("sim1", "sim2"):
        ours = {
            c: sum(metrics[scenario][c][k] for k in ("int_tauR_sq", "int_tauL_sq"))
            for c in ("oasmc", "asmc")
        }
        paper = {
            c: sum(PAPER_TABLE3[scenario][c][k] for k in ("int_tauR_sq", "int_tauL_sq"))
            for c in ("oasmc", "asmc")
        }
        lines.append(
            f"{scenario}: control effort ASMC / OASMC = {ours['asmc'] / ours['oasmc']:.3g} "
            f"(paper: {paper['asmc'] / paper['oasmc']:.3g})"
        )
    return "\n".join(lines)
