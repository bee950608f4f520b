"""Shared helpers and session fixtures for the test suite.

One compile cache for the whole run: ``pytest_configure`` points
``$WMR_CONTROL_CACHE`` at one folder (``$WMR_CONTROL_TEST_CACHE``, else
``~/.cache/wmr-control-tests``; the user's own cache is not touched), so a
loop compiled by one test is loaded by every later one, by the notebooks'
kernels and the tests' subprocesses (they inherit the environment), and by the
next run on the machine (entries are keyed by the code that generates them,
:func:`wmr_control.engine.cache.code_key`). Only the tests of the cache itself
(tests/test_cache.py) use a private folder.

Heavy cases computed once per session: :func:`paper_reproduction` (the
paper's four 20 s runs) and :func:`mast_robot` (the URDF robot, read once).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import sympy as sm

# Let `pytest` run from a checkout without installing the package.
ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

URDF_FIXTURES = ROOT / "tests" / "fixtures" / "urdf"


_CLOCK: dict = {}


def session_cache_folder() -> Path:
    """The compile cache of the test suite (see the module's docstring)."""
    explicit = os.environ.get("WMR_CONTROL_TEST_CACHE")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "wmr-control-tests"


def pytest_configure(config):
    # Before collection, so that doctests, module-level code and xdist
    # workers (each runs this hook) all see the one folder.
    _CLOCK["start"] = time.monotonic()
    config._wmr_cache_before = os.environ.get("WMR_CONTROL_CACHE")
    os.environ["WMR_CONTROL_CACHE"] = str(session_cache_folder())


def pytest_unconfigure(config):
    before = getattr(config, "_wmr_cache_before", None)
    if before is None:
        os.environ.pop("WMR_CONTROL_CACHE", None)
    else:
        os.environ["WMR_CONTROL_CACHE"] = before


def pytest_collection_modifyitems(config, items):
    """The slow tests last (a stable sort: otherwise in file order), so that
    one ``python -m pytest`` (what .ci/run runs) gives the fast set's verdict
    first and starts, collects and computes the session fixtures once."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is not None)


def _cpu_seconds() -> float:
    """CPU time (user + system) of this process and of its children that have
    been waited for (notebook kernels, subprocesses)."""
    import resource

    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """Each test's CPU time (setup, call and teardown; with its children) as
    the property ``cpu_s`` (in the junit file with ``-o junit_family=xunit1``);
    with ``$WMR_TEST_CPU_REPORT`` set to a file, the CPU time per test file and
    of the 40 costliest tests is written there at the end. On a busy machine
    wall times (``--durations``) measure the load; CPU times measure the test."""
    before = _cpu_seconds()
    yield
    spent = _cpu_seconds() - before
    item.user_properties.append(("cpu_s", round(spent, 3)))
    by_file = _CLOCK.setdefault("cpu_by_file", {})
    key = item.nodeid.split("::", 1)[0]
    by_file[key] = by_file.get(key, 0.0) + spent
    _CLOCK.setdefault("cpu_by_test", {})[item.nodeid] = spent


def pytest_sessionfinish(session, exitstatus):
    target = os.environ.get("WMR_TEST_CPU_REPORT")
    by_file = _CLOCK.get("cpu_by_file")
    if not target or not by_file:
        return
    from wmr_control.core.atomic import atomic_write_text

    def lines(table: dict, n: int | None = None) -> list:
        rows = sorted(table.items(), key=lambda kv: -kv[1])[:n]
        return [f"{cpu:9.1f} s  {name}" for name, cpu in rows]

    total = sum(by_file.values())
    text = [f"{total:9.1f} s  total (tests)", *lines(by_file), "", "costliest tests:"]
    text += lines(_CLOCK["cpu_by_test"], 40)
    atomic_write_text(Path(target), "\n".join(text) + "\n")


def pytest_runtest_setup(item):
    # one line when the slow set begins after fast tests: how long they took
    if item.get_closest_marker("slow") is None:
        _CLOCK["fast"] = True
        return
    if "slow" in _CLOCK:
        return
    _CLOCK["slow"] = time.monotonic()
    reporter = item.config.pluginmanager.get_plugin("terminalreporter")
    capture = item.config.pluginmanager.get_plugin("capturemanager")
    if reporter is not None and capture is not None and "fast" in _CLOCK:
        elapsed = _CLOCK["slow"] - _CLOCK["start"]
        with capture.global_and_fixture_disabled():  # setup's output is captured
            reporter.write_line(f"\n[fast set done in {elapsed:.0f} s; the slow set now]")
    if "fast" in _CLOCK and item.session.testsfailed:
        # as two steps would: a failing fast set stops the run before the slow one
        item.session.shouldstop = "the fast set failed: the slow set is not run"
        pytest.skip("the fast set failed")


@pytest.fixture(scope="session", autouse=True)
def session_cache() -> Path:
    """The one compile cache of the run (``$WMR_CONTROL_CACHE`` for every test)."""
    folder = session_cache_folder()
    assert os.environ.get("WMR_CONTROL_CACHE") == str(folder), "a test changed the cache folder"
    return folder


@pytest.fixture(scope="session")
def paper_reproduction() -> dict:
    """``reproduce()`` once per session: the paper's four 20 s runs (Section
    3.3, compiled loops), as ``wmr-control reproduce`` computes them. Its
    ``"results"`` hold the :class:`SimulationResult` of each run (read them,
    do not change them: every test of the session shares them)."""
    from wmr_control.studies.reproduce import reproduce

    return reproduce()


@pytest.fixture(scope="session")
def paper_runs(paper_reproduction) -> dict:
    """``{(scenario, controller): SimulationResult}`` of :func:`paper_reproduction`."""
    results = paper_reproduction["results"]
    return {(s, c): results[s][c] for s in results for c in results[s]}


@pytest.fixture(scope="session")
def mast_robot():
    """``tests/fixtures/urdf/mast_casters.urdf``, read once per session."""
    from symbolic.urdf import load_urdf

    return load_urdf(URDF_FIXTURES / "mast_casters.urdf")


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator, so that a failure can be reproduced."""
    return np.random.default_rng(20210418)


def rename_symbols(expr, targets):
    """Replace each free ``Symbol`` of ``expr`` by the one of ``targets`` with its name.

    The library creates its symbols with assumptions (``positive=True`` …) and
    the tests create their own; SymPy treats two symbols with the same name but
    different assumptions as different, so compare by name.
    """
    by_name = {s.name: s for s in targets}
    mapping = {
        s: by_name[s.name]
        for s in expr.free_symbols
        if isinstance(s, sm.Symbol) and s.name in by_name and by_name[s.name] != s
    }
    return expr.xreplace(mapping)


def is_zero_matrix(m) -> bool:
    """``simplify`` every entry; True if all are 0."""
    return all(sm.simplify(e) == 0 for e in sm.Matrix(m))


@pytest.fixture
def cli(capsys):
    """``cli(argv) -> (status, stdout, stderr)``: ``wmr-control`` run in-process."""
    from wmr_control.cli.main import main

    def run(argv):
        status = main(argv)
        out = capsys.readouterr()
        return status, out.out, out.err

    return run
