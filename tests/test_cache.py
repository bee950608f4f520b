"""The code cache only ever runs code this process would have generated (issue 16, item 1)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import pytest

from symbolic.program import source_digest
from wmr_control.engine import cache
from wmr_control.engine.cache import import_source, write_atomically

ROOT = Path(__file__).resolve().parents[1]
SOURCE = "import math\n\n\ndef f(x):\n    return math.sqrt(x) + 1.0\n"


@pytest.fixture
def folder(tmp_path, monkeypatch):
    """An empty private cache folder, and a fresh trust memo."""
    path = tmp_path / "cache"
    monkeypatch.setenv("WMR_CONTROL_CACHE", str(path))
    monkeypatch.setattr(cache, "_CHECKED", {})
    monkeypatch.setattr(cache, "_WARNED", set())
    for name in [m for m in sys.modules if m.startswith("wmr_test_")]:
        del sys.modules[name]
    yield path
    for name in [m for m in sys.modules if m.startswith("wmr_test_")]:
        del sys.modules[name]


def _stem(tag: str = "") -> str:
    return f"wmr_test_{tag}{time.monotonic_ns()}"


def _keyed(stem, text=SOURCE, calls=None):
    def make():
        if calls is not None:
            calls.append(1)
        return text

    return cache.load_module(stem, make)


# -- determinism -------------------------------------------------------------

GENERATE = textwrap.dedent(
    """
    import hashlib, json, os, sys
    from wmr_control.loop.closed_loop import closed_loop
    loop = closed_loop("sim1", controller="{controller}", fused=True)
    d = loop.definition
    choices = loop.choices()
    if hasattr(d, "module") and hasattr(d, "programs") and len(d.programs(choices)) == 3:
        from wmr_control.engine.generated import module_source
        rhs, out, slots = d.programs(choices)
        text = module_source([rhs, out], slots, flavour="numba")
    else:
        from symbolic.program import program_source
        rhs, out = d.programs(choices)
        text = program_source(rhs) + program_source(out) + repr(d.params.slots)
    print(hashlib.sha256(text.encode()).hexdigest())
    """
)


@pytest.mark.slow  # three processes deriving the loop: 20-60 s
@pytest.mark.parametrize("controller", ["oasmc", "asmc"])
def test_generated_source_is_the_same_under_every_hash_seed(controller, tmp_path):
    digests = set()
    for seed in ("0", "1", "12345"):
        env = {**os.environ, "PYTHONHASHSEED": seed, "WMR_CONTROL_CACHE": str(tmp_path / seed)}
        run = subprocess.run(
            [sys.executable, "-c", GENERATE.format(controller=controller)],
            capture_output=True,
            text=True,
            env=env,
            cwd=ROOT,
            timeout=600,
        )
        assert run.returncode == 0, run.stderr[-2000:]
        digests.add(run.stdout.split()[-1])
    assert len(digests) == 1, digests


def test_source_digest_is_stable_across_processes():
    code = "from symbolic.program import source_digest; print(source_digest('a', ['b', 1]))"
    outs = {
        subprocess.run(
            [sys.executable, "-c", code],
            capture_output=True,
            text=True,
            env={**os.environ, "PYTHONHASHSEED": seed},
            cwd=ROOT,
        ).stdout.strip()
        for seed in ("0", "7")
    }
    assert outs == {source_digest("a", ["b", 1])}


# -- the key -------------------------------------------------------------------


def test_code_key_covers_integrators_plant_and_versions():
    patterns = cache.GENERATING
    covered = {p for pat in patterns for p in ROOT.glob(pat)}
    for path in (
        "wmr_control/engine/integrators.py",
        "wmr_control/studies/batch.py",
        "wmr_control/blocks/plant.py",
        "wmr_control/loop/fused.py",
        "symbolic/program.py",
        "symbolic/wmr_model.py",
    ):
        assert ROOT / path in covered, path
    env = cache.environment()
    for key in ("python", "numba", "llvmlite", "llvm", "numpy", "sympy", "wmr-control"):
        assert env[key], key


def test_code_key_changes_with_a_numba_option(monkeypatch):
    before = cache.code_key()
    monkeypatch.setattr(cache, "_KEY", {})
    monkeypatch.setenv("NUMBA_OPT", "0")
    assert cache.code_key() != before


# -- verification on load ------------------------------------------------------


def test_keyed_module_is_written_once_with_its_sidecar(folder):
    stem, calls = _stem(), []
    module = _keyed(stem, calls=calls)
    assert module.f(4.0) == 3.0 and calls == [1]
    assert (folder / f"{stem}.py").read_text() == SOURCE
    digest, key = (folder / f"{stem}.sha256").read_text().split()
    assert key == cache.code_key()
    assert not list(folder.glob("**/*.pyc"))  # no bytecode written or read
    del sys.modules[stem]
    assert _keyed(stem, calls=calls).f(9.0) == 4.0 and calls == [1]  # not generated again


def test_an_edited_keyed_module_is_regenerated_with_a_warning(folder):
    stem = _stem()
    _keyed(stem)
    del sys.modules[stem]
    (folder / f"{stem}.py").write_text(SOURCE.replace("+ 1.0", "+ 666.0"))
    with pytest.warns(cache.CacheWarning, match="does not match its recorded SHA-256"):
        module = _keyed(stem)
    assert module.f(4.0) == 3.0
    assert (folder / f"{stem}.py").read_text() == SOURCE


def test_a_module_of_another_code_version_is_regenerated(folder, monkeypatch):
    stem, calls = _stem(), []
    _keyed(stem, calls=calls)
    del sys.modules[stem]
    monkeypatch.setattr(cache, "_KEY", {"key": "another-version"})
    assert _keyed(stem, calls=calls).f(1.0) == 2.0 and calls == [1, 1]
    assert (folder / f"{stem}.sha256").read_text().split()[1] == "another-version"


def test_a_planted_module_without_sidecar_is_not_run(folder):
    stem = _stem()
    folder.mkdir(mode=0o700)
    (folder / f"{stem}.py").write_text("raise SystemExit('planted code ran')\n")
    with pytest.warns(cache.CacheWarning, match="does not match"):
        module = _keyed(stem)
    assert module.f(4.0) == 3.0


def test_content_addressed_file_that_differs_is_rewritten(folder):
    stem = f"wmr_test_{source_digest(SOURCE)}"
    folder.mkdir(mode=0o700)
    (folder / f"{stem}.py").write_text("raise SystemExit('planted code ran')\n")
    with pytest.warns(cache.CacheWarning, match="does not match the code generated"):
        module = import_source(SOURCE, stem, folder)
    assert module.f(0.0) == 1.0 and (folder / f"{stem}.py").read_text() == SOURCE


def test_a_corrupted_file_does_not_fail_forever(folder):
    stem = _stem()
    _keyed(stem)
    del sys.modules[stem]
    (folder / f"{stem}.py").write_bytes(b"\xff\xfe\x00 not python")
    with pytest.warns(cache.CacheWarning):
        assert _keyed(stem).f(4.0) == 3.0
    del sys.modules[stem]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert _keyed(stem).f(4.0) == 3.0  # healed: no warning the second time


def test_a_module_that_does_not_import_is_removed(folder):
    stem = _stem()
    with pytest.raises(ZeroDivisionError):
        _keyed(stem, text="x = 1 / 0\n")
    assert not (folder / f"{stem}.py").exists()


# -- owners and modes ------------------------------------------------------------


def test_a_folder_others_can_write_is_never_imported_from(folder, tmp_path):
    folder.mkdir()
    folder.chmod(0o1777)  # a lab's shared cache
    stem = _stem()
    (folder / f"{stem}.py").write_text("raise SystemExit('planted code ran')\n")
    with pytest.warns(cache.CacheWarning, match=r"mode 0o1777 lets other users write"):
        module = _keyed(stem)
    assert module.f(4.0) == 3.0 and module.__file__.startswith("<")
    assert module.NUMBA_CACHE is False
    assert "raise SystemExit" in (folder / f"{stem}.py").read_text()  # not touched


def test_a_folder_of_another_user_is_refused(folder):
    if os.getuid() != 0:
        pytest.skip("needs root to give a folder to another user")
    folder.mkdir(mode=0o700)
    os.chown(folder, 65534, 65534)
    with pytest.warns(cache.CacheWarning, match="owned by uid 65534"):
        assert cache.trusted_folder() is None


def test_a_file_of_another_user_or_writable_by_others_is_not_used(folder):
    stem = _stem()
    _keyed(stem)
    del sys.modules[stem]
    path = folder / f"{stem}.py"
    path.chmod(0o666)
    with pytest.warns(cache.CacheWarning, match="lets other users change it"):
        _keyed(stem)
    assert path.stat().st_mode & 0o022 == 0  # rewritten privately


def test_a_parent_folder_others_can_write_is_refused(tmp_path, monkeypatch):
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)  # not sticky: anyone can rename our folder away
    monkeypatch.setattr(cache, "_CHECKED", {})
    with pytest.raises(cache.UnsafeCacheError, match=r"shared, has mode 0o777"):
        (shared / "mine").mkdir(mode=0o700)
        cache.check_private_folder(shared / "mine")


def test_numba_cache_files_of_others_are_removed(folder):
    nb = folder / "__pycache__"
    nb.mkdir(parents=True, mode=0o700)
    stem = _stem()
    bad = nb / f"{stem}.rhs-3.py311.nbi"
    bad.write_bytes(b"pickle payload")
    bad.chmod(0o666)
    with pytest.warns(cache.CacheWarning, match="numba's cache file removed"):
        assert cache.numba_cache_allowed(folder, stem) is True
    assert not bad.exists()
    nb.chmod(0o777)
    with pytest.warns(cache.CacheWarning, match="numba's cache not used"):
        assert cache.numba_cache_allowed(folder, stem) is False


def test_a_read_only_or_broken_cache_compiles_in_memory(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("WMR_CONTROL_CACHE", str(blocker / "cache"))
    monkeypatch.setattr(cache, "_CHECKED", {})
    monkeypatch.setattr(cache, "_WARNED", set())
    with pytest.warns(cache.CacheWarning, match="cannot be used"):
        module = _keyed(_stem())
    assert module.f(4.0) == 3.0 and module.NUMBA_CACHE is False


def test_run_scenario_works_with_a_broken_cache(tmp_path, monkeypatch):
    from wmr_control.loop.simulate import run_scenario

    blocker = tmp_path / "file"
    blocker.write_text("x")
    monkeypatch.setenv("WMR_CONTROL_CACHE", str(blocker / "cache"))
    monkeypatch.setattr(cache, "_CHECKED", {})
    monkeypatch.setattr(cache, "_WARNED", set())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", cache.CacheWarning)
        res = run_scenario("sim1", "asmc", t_final=0.2, compiled=False)
    assert res.time[-1] == pytest.approx(0.2)


# -- concurrency ----------------------------------------------------------------

WRITER = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from wmr_control.engine import cache
    cache._KEY["key"] = sys.argv[3]  # one code version (the tree may be edited meanwhile)
    arrived = Path(sys.argv[4])
    def make():
        # The generator holds the entry's lock until every writer has arrived
        # at load_module (a condition, not a fixed sleep): the others contend.
        deadline = time.monotonic() + 120  # a guard against a hang, not a timing claim
        while len(list(arrived.iterdir())) < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        return "VALUE = " + repr(sys.argv[2]) + "\\n"
    (arrived / sys.argv[2]).touch()
    print(cache.load_module(sys.argv[1], make).VALUE)
    """
)


def test_concurrent_compilers_agree_on_one_entry(folder, tmp_path):
    stem = _stem()
    env = {**os.environ, "WMR_CONTROL_CACHE": str(folder)}
    arrived = tmp_path / "arrived"
    arrived.mkdir()
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", WRITER, stem, tag, cache.code_key(), str(arrived)],
            stdout=subprocess.PIPE,
            text=True,
            env=env,
            cwd=ROOT,
        )
        for tag in ("first", "second", "third")
    ]
    values = {p.communicate(timeout=120)[0].strip() for p in procs}
    assert len(values) == 1, values  # everyone runs the one file that was written
    (value,) = values
    assert (folder / f"{stem}.py").read_text() == f"VALUE = {value!r}\n"


def test_write_atomically_leaves_no_temporary_file(tmp_path):
    path = tmp_path / "sub" / "x.json"
    write_atomically(path, "{}")
    assert path.read_text() == "{}" and sorted(p.name for p in path.parent.iterdir()) == ["x.json"]
    assert (path.parent.stat().st_mode & 0o777) == 0o700


# -- info, clear, prune ----------------------------------------------------------


def test_cache_info_clear_prune(folder, monkeypatch):
    a, b = _stem("a"), _stem("b")
    _keyed(a)
    _keyed(b)
    info = cache.cache_info()
    assert info["trusted"] and info["entries"] == 2 and info["stale"] == []
    (folder / f"{b}.py").write_text("edited = True\n")
    assert cache.cache_info()["stale"] == [b]
    assert cache.prune_cache() == 2  # b's module and sidecar
    assert sorted(p.name for p in folder.glob("wmr_*")) == [f"{a}.py", f"{a}.sha256"]
    assert cache.clear_cache() == 2 and not list(folder.glob("wmr_*"))


def test_cache_command(folder, capsys):
    from wmr_control.cli.main import main

    _keyed(_stem())
    assert main(["cache", "info"]) == 0
    out = capsys.readouterr().out
    assert str(folder) in out and "1 entries" in out
    assert main(["cache", "prune", "--older-than", "0"]) == 0
    assert "removed 2 file(s)" in capsys.readouterr().out
    assert main(["cache", "clear"]) == 0


@pytest.mark.parametrize(
    "argv, words",
    [
        (["cache", "prune", "--older-than", "-1"], ["--older-than", ">= 0"]),
        (["cache", "prune", "--older-than", "nan"], ["--older-than"]),
        (["cache", "explode"], ["invalid choice"]),
    ],
)
def test_cache_command_usage_errors(folder, capsys, argv, words):
    with pytest.raises(SystemExit) as err:
        raise SystemExit(__import__("wmr_control.cli.main", fromlist=["main"]).main(argv))
    assert err.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and all(w in lines[0] for w in words), lines


CORRUPT_RUN = textwrap.dedent(
    """
    import sys, warnings
    import wmr_control.engine.cache as cache
    cache._KEY["key"] = sys.argv[1]  # the parent's code version: the same module names
    from wmr_control.loop.closed_loop import closed_loop, initial_state
    from wmr_control.loop.scenarios import SCENARIOS
    from wmr_control.studies.batch import run_batch
    loop = closed_loop("sim1", controller="oasmc", fused=True)
    x0 = initial_state(loop, SCENARIOS["sim1"].plant_state)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        res = run_batch(loop, x0, [{}], t_final=0.5)
    print(res.messages[0], repr(float(res.metrics[0][0])))
    from wmr_control.studies.batch import compiled_batch_module
    print("MODULE", compiled_batch_module(loop, loop.choices()).__name__)
    print("WARNINGS", " | ".join(str(w.message) for w in seen))
    """
)


@pytest.mark.slow  # copies the compiled cache, then a process loads it: 15-40 s
def test_a_corrupted_numba_cache_file_is_removed_and_compiled_in_memory(tmp_path):
    import shutil

    from wmr_control.loop.closed_loop import closed_loop, initial_state
    from wmr_control.loop.scenarios import SCENARIOS
    from wmr_control.studies.batch import compiled_batch_module, run_batch

    loop = closed_loop("sim1", controller="oasmc", fused=True)
    x0 = initial_state(loop, SCENARIOS["sim1"].plant_state)
    expected = run_batch(loop, x0, [{}], t_final=0.5).metrics[0][0]
    module = compiled_batch_module(loop, loop.choices())
    source = Path(module.__file__).parent
    # Copy this one entry (module, sidecar, numba's files), not the whole
    # folder: the session's cache is shared with other processes (other test
    # runs, xdist workers) that write into it meanwhile, and copying a folder
    # whose temporary files are renamed away under it failed under load
    # (shutil.Error: No such file or directory). copy2 keeps the module's
    # mtime, which numba's index checks.
    copy = tmp_path / "cache"
    (copy / "__pycache__").mkdir(parents=True, mode=0o700)
    copy.chmod(0o700)
    stem = module.__name__
    for name in (f"{stem}.py", f"{stem}{cache.SIDECAR}"):
        shutil.copy2(source / name, copy / name)
    for path in (source / "__pycache__").glob(f"{stem}.*"):
        shutil.copy2(path, copy / "__pycache__" / path.name)
    broken = sorted((copy / "__pycache__").glob(f"{stem}.rhs-*.nbc"))
    assert broken, "the machine code of rhs is on disk"
    for path in broken:
        path.write_bytes(b"\x80\x04 this is not numba's data")
    env = {**os.environ, "WMR_CONTROL_CACHE": str(copy)}
    for attempt in ("broken", "healed"):
        run = subprocess.run(
            [sys.executable, "-c", CORRUPT_RUN, cache.code_key()],
            capture_output=True,
            text=True,
            env=env,
            cwd=ROOT,
            timeout=600,
        )
        assert run.returncode == 0, run.stderr[-2000:]
        first, name, warned = run.stdout.strip().splitlines()[-3:]
        assert name == f"MODULE {module.__name__}"
        assert first.startswith("ok ") and float(first.split()[1]) == expected
        if attempt == "broken":
            assert "did not load" in warned and "compiling in memory" in warned
        else:
            assert "did not load" not in warned  # the broken files are gone
