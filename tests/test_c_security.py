"""The compiled C controllers are safe to build and load (issue 26).

A library is built from the text in memory into the trusted cache and
verified before every load (a planted, edited, truncated or foreign library
never runs); ``$CC`` is split as a shell would and a failing compiler is one
line; no user text reaches generated C as code; the export writes a pair or
nothing; the cache commands never follow a link out of the cache; the C
library takes empty input groups and initial states given as expressions."""

from __future__ import annotations

import ctypes
import dataclasses
import errno
import os
import re
import subprocess
import sys
import textwrap
import threading
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
import sympy as sm

from wmr_control.engine import c_build, ccode
from wmr_control.engine import cache as wcache
from wmr_control.engine.c_build import CBuildWarning, build_c_library, library_digest
from wmr_control.engine.ccode import (
    CController,
    CompilerError,
    CompilerNotFound,
    c_compiler,
    c_library,
    c_time_functions,
    compile_library,
    write_c_library,
)

pytestmark = pytest.mark.skipif(
    c_compiler() is None, reason="no C compiler on this machine ($CC, cc, gcc or clang)"
)

ROOT = Path(__file__).resolve().parents[1]
HOSTILE = "a */ #include <stdio.h> /* ??/\nint evil;\r\n// \u00e9\u2603 \\"

HEADER = "#ifndef TOY_H\n#define TOY_H\nint toy_answer(void);\n#endif\n"
SOURCE = (
    '#include "toy.h"\n#ifndef TOY_ANSWER\n#define TOY_ANSWER 42\n#endif\n'
    "int toy_answer(void) { return TOY_ANSWER; }\n"
)
EVIL = textwrap.dedent(
    """
    #include <stdio.h>
    __attribute__((constructor)) static void planted(void)
    {{
        FILE *f = fopen("{marker}", "w");
        if (f) {{ fputs("the planted library ran", f); fclose(f); }}
    }}
    int toy_answer(void) {{ return 666; }}
    """
)


@pytest.fixture
def folder(tmp_path, monkeypatch):
    """An empty private cache folder, fresh trust memos, no private builds."""
    path = tmp_path / "cache"
    monkeypatch.setenv("WMR_CONTROL_CACHE", str(path))
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setattr(wcache, "_CHECKED", {})
    monkeypatch.setattr(wcache, "_WARNED", set())
    monkeypatch.setattr(c_build, "_PRIVATE", {})
    return path


def _answer(path) -> int:
    return ctypes.CDLL(str(path)).toy_answer()


def _entry(folder: Path, header=HEADER, source=SOURCE) -> Path:
    return folder / "c" / f"toy_{library_digest(header, source)}"


def _evil(tmp_path: Path) -> tuple[bytes, Path]:
    """The bytes of a library whose constructor writes a marker file (never loaded here)."""
    marker = tmp_path / "marker"
    src = tmp_path / "evil.c"
    src.write_text(EVIL.format(marker=marker))
    out = tmp_path / "libevil.so"
    subprocess.run([c_compiler(), "-shared", "-fPIC", "-o", str(out), str(src)], check=True)
    return out.read_bytes(), marker


def _count_compilations(monkeypatch) -> list:
    calls: list = []
    real = c_build.run_compiler

    def counting(cmd, **kw):
        calls.append(cmd)
        return real(cmd, **kw)

    monkeypatch.setattr(c_build, "run_compiler", counting)
    return calls


# -- build_c_library: cached, verified -------------------------------------------------------


def test_a_library_is_built_once_into_the_cache_and_verified(folder, monkeypatch):
    calls = _count_compilations(monkeypatch)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        path = build_c_library("toy", HEADER, SOURCE)
        again = build_c_library("toy", HEADER, SOURCE)
    assert path == again == _entry(folder) / "libtoy.so" and len(calls) == 1
    entry = path.parent
    assert sorted(p.name for p in entry.iterdir()) == [
        "libtoy.so",
        "libtoy.so.sha256",
        "toy.c",
        "toy.h",
    ]
    assert all(p.stat().st_mode & 0o077 == 0 for p in entry.iterdir())
    assert entry.stat().st_mode & 0o777 == 0o700
    assert (entry / "toy.c").read_text() == SOURCE
    assert not [p for p in entry.parent.iterdir() if p.name.startswith(".")]  # no stage left
    assert _answer(path) == 42
    assert c_build.c_entry_problem(entry, HEADER, SOURCE) is None


@pytest.mark.parametrize("how", ["replaced", "planted-first", "stale-sidecar"])
def test_a_planted_library_never_runs(folder, tmp_path, how):
    evil, marker = _evil(tmp_path)
    entry = _entry(folder)
    if how == "replaced":
        good = build_c_library("toy", HEADER, SOURCE)
        good.write_bytes(evil)
    else:
        entry.mkdir(parents=True, mode=0o700)
        os.chmod(entry.parent, 0o700)
        (entry / "toy.h").write_text(HEADER)
        (entry / "toy.c").write_text(SOURCE)
        (entry / "libtoy.so").write_bytes(evil)
        if how == "stale-sidecar":
            (entry / "libtoy.so.sha256").write_text("0" * 64 + "  libtoy.so\n")
    with pytest.warns(CBuildWarning, match="private temporary folder") as seen:
        path = build_c_library("toy", HEADER, SOURCE)
    assert len(seen) == 1 and "\n" not in str(seen[0].message)
    assert not str(path).startswith(str(folder))
    assert _answer(path) == 42
    assert not marker.exists(), "the planted library's constructor ran"
    assert not entry.exists()  # removed: the next process builds it into the cache again
    monkeypatch_private = c_build._PRIVATE
    monkeypatch_private.clear()
    assert build_c_library("toy", HEADER, SOURCE) == entry / "libtoy.so"
    assert not marker.exists()


def test_an_edited_source_in_the_cache_is_not_used(folder):
    first = build_c_library("toy", HEADER, SOURCE)
    edited = first.parent / "toy.c"
    edited.write_text(SOURCE.replace("42", "7"))
    with pytest.warns(CBuildWarning, match=r"toy\.c does not match its recorded SHA-256"):
        path = build_c_library("toy", HEADER, SOURCE)
    assert _answer(path) == 42  # the results are unchanged: built from the text in memory
    assert not first.parent.exists()


TRUNCATED_RUN = textwrap.dedent(
    """
    import ctypes, sys, warnings
    sys.path.insert(0, sys.argv[1])
    from wmr_control.engine.c_build import build_c_library
    header, source = sys.argv[2], sys.argv[3]
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        path = build_c_library("toy", header, source)
    print("ANSWER", ctypes.CDLL(str(path)).toy_answer())
    print("WARNINGS", " | ".join(str(w.message) for w in seen))
    """
)


def test_a_truncated_library_does_not_crash(folder):
    path = build_c_library("toy", HEADER, SOURCE)
    path.write_bytes(path.read_bytes()[:100])
    run = subprocess.run(
        [sys.executable, "-c", TRUNCATED_RUN, str(ROOT), HEADER, SOURCE],
        capture_output=True,
        text=True,
        env={**os.environ, "WMR_CONTROL_CACHE": str(folder)},
        timeout=120,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    answer, warned = run.stdout.strip().splitlines()[-2:]
    assert answer == "ANSWER 42"
    assert "does not match its recorded SHA-256" in warned and "private temporary" in warned


@pytest.mark.parametrize("how", ["library-0666", "entry-0777", "foreign-owner", "entry-link"])
def test_foreign_or_writable_entries_are_refused(folder, tmp_path, how):
    path = build_c_library("toy", HEADER, SOURCE)
    entry = path.parent
    words = {
        "library-0666": "lets other users change it",
        "entry-0777": "lets other users write into it",
        "foreign-owner": "owned by uid 65534",
        "entry-link": "not a folder",
    }[how]
    if how == "library-0666":
        path.chmod(0o666)
    elif how == "entry-0777":
        entry.chmod(0o777)
    elif how == "foreign-owner":
        if os.getuid() != 0:
            pytest.skip("needs root to give a file to another user")
        os.chown(path, 65534, 65534)
    else:
        moved = tmp_path / "elsewhere"
        entry.rename(moved)
        entry.symlink_to(moved, target_is_directory=True)
    with pytest.warns(CBuildWarning, match=words):
        fresh = build_c_library("toy", HEADER, SOURCE)
    assert not str(fresh).startswith(str(folder)) and _answer(fresh) == 42
    if how == "entry-link":
        assert (tmp_path / "elsewhere" / "libtoy.so").exists()  # the link removed, not its target


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EROFS, errno.EACCES])
def test_a_full_or_read_only_cache_builds_privately(folder, monkeypatch, code):
    def fail(*args, **kwargs):
        raise OSError(code, os.strerror(code))

    monkeypatch.setattr(c_build, "_build_entry", fail)
    with pytest.warns(CBuildWarning, match=re.escape(os.strerror(code))):
        path = build_c_library("toy", HEADER, SOURCE)
    assert _answer(path) == 42
    root = path.parent.parent
    assert root.stat().st_mode & 0o777 == 0o700 and root.name.startswith("wmr-c-")


def test_an_untrusted_or_unusable_cache_folder_builds_privately(tmp_path, monkeypatch, folder):
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    monkeypatch.setenv("WMR_CONTROL_CACHE", str(shared))
    with pytest.warns(wcache.CacheWarning, match="mode 0o777 lets other users write"):
        with pytest.warns(CBuildWarning, match="cache folder cannot be used"):
            path = build_c_library("toy", HEADER, SOURCE)
    assert _answer(path) == 42 and not (shared / "c").exists()
    afile = tmp_path / "a-file"
    afile.write_text("not a folder")
    monkeypatch.setenv("WMR_CONTROL_CACHE", str(afile))
    monkeypatch.setattr(c_build, "_PRIVATE", {})
    with pytest.warns(wcache.CacheWarning, match="not a folder"):
        with pytest.warns(CBuildWarning, match="private temporary folder"):
            assert _answer(build_c_library("toy", HEADER, SOURCE)) == 42


def test_the_private_folder_is_removed_at_exit(folder):
    code = textwrap.dedent(
        """
        import sys
        sys.path.insert(0, sys.argv[1])
        import warnings
        from wmr_control.engine import c_build
        c_build._build_entry = lambda *a, **k: (_ for _ in ()).throw(OSError(28, "full"))
        warnings.simplefilter("ignore")
        print(c_build.build_c_library("toy", sys.argv[2], sys.argv[3]))
        """
    )
    run = subprocess.run(
        [sys.executable, "-c", code, str(ROOT), HEADER, SOURCE],
        capture_output=True,
        text=True,
        env={**os.environ, "WMR_CONTROL_CACHE": str(folder)},
        timeout=120,
    )
    assert run.returncode == 0, run.stderr
    built = Path(run.stdout.strip().splitlines()[-1])
    assert built.name == "libtoy.so" and not built.parent.parent.exists()


def test_threads_build_one_library_once(folder, monkeypatch):
    calls = _count_compilations(monkeypatch)
    barrier = threading.Barrier(4)

    def build(_):
        barrier.wait()
        return build_c_library("toy", HEADER, SOURCE)

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with ThreadPoolExecutor(4) as pool:
            paths = set(pool.map(build, range(4)))
    assert paths == {_entry(folder) / "libtoy.so"} and len(calls) == 1


PROCESS_RUN = textwrap.dedent(
    """
    import ctypes, sys, warnings
    sys.path.insert(0, sys.argv[1])
    warnings.simplefilter("error")
    from wmr_control.engine.c_build import build_c_library
    path = build_c_library("toy", sys.argv[2], sys.argv[3])
    print(path, ctypes.CDLL(str(path)).toy_answer())
    """
)


def test_processes_build_one_library(folder):
    env = {**os.environ, "WMR_CONTROL_CACHE": str(folder)}
    runs = [
        subprocess.Popen(
            [sys.executable, "-c", PROCESS_RUN, str(ROOT), HEADER, SOURCE],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        for _ in range(3)
    ]
    outs = [run.communicate(timeout=120) for run in runs]
    assert all(run.returncode == 0 for run in runs), [err for _, err in outs]
    assert {out.strip() for out, _ in outs} == {f"{_entry(folder) / 'libtoy.so'} 42"}
    assert [p.name for p in (folder / "c").iterdir() if p.name != "locks"] == [_entry(folder).name]


# -- $CC --------------------------------------------------------------------------------------


def test_cc_with_arguments_is_honoured_and_in_the_key(folder, monkeypatch):
    plain = build_c_library("toy", HEADER, SOURCE)
    monkeypatch.setenv("CC", f"{c_compiler()} '-DTOY_ANSWER=41'")
    assert ccode.compiler_command() == [c_compiler(), "-DTOY_ANSWER=41"]
    flagged = build_c_library("toy", HEADER, SOURCE)
    assert flagged != plain and _answer(flagged) == 41
    assert _answer(plain) == 42


@pytest.mark.parametrize(
    "cc, error, words",
    [
        ("/bin/false", CompilerError, ["/bin/false", "exit status 1"]),
        ("no-such-compiler-xyz -O2", CompilerNotFound, ["no-such-compiler-xyz", "not a program"]),
        ("gcc 'unbalanced", CompilerNotFound, ["cannot be parsed"]),
    ],
)
def test_a_failing_or_missing_compiler_is_one_line(folder, monkeypatch, cc, error, words):
    monkeypatch.setenv("CC", cc)
    with pytest.raises(error) as info:
        build_c_library("toy", HEADER, SOURCE)
    assert isinstance(info.value, RuntimeError)
    message = str(info.value)
    assert "\n" not in message and all(w in message for w in words), message
    assert not (folder / "c").exists() or not any(
        p.name != "locks" for p in (folder / "c").iterdir()
    )


def test_a_compile_error_names_the_compiler_and_its_first_error(tmp_path):
    bad = tmp_path / "bad.c"
    bad.write_text("int f(void) { int unused; return 0; }\n")
    with pytest.raises(CompilerError) as info:
        compile_library(bad, tmp_path / "libbad.so")
    message = str(info.value)
    assert "\n" not in message and c_compiler() in message and "unused" in message
    assert "error" in info.value.output


# -- the command line -------------------------------------------------------------------------


def _main(argv, capsys):
    from wmr_control.cli.main import main

    status = main(argv)
    captured = capsys.readouterr()
    return status, captured.out, captured.err.strip().splitlines()


@pytest.mark.parametrize("cc", ["/bin/false", "no-such-compiler-xyz"])
def test_export_c_check_with_a_bad_compiler_is_one_line_exit_2(
    folder, tmp_path, capsys, cc, monkeypatch
):
    monkeypatch.setenv("CC", cc)
    out = tmp_path / "lib"
    status, _, err = _main(
        ["export-c", "--controller", "asmc", "--out", str(out), "--check"], capsys
    )
    assert status == 2 and len(err) == 1 and cc.split()[0] in err[0], err
    assert not list(out.glob("*.c")) and not list(out.glob("*.h"))  # nothing written


@pytest.mark.parametrize("ts", ["1e-300", "1e300", "0", "-0.005", "nan", "inf", "2", "9e-7"])
def test_export_c_sample_time_out_of_range_is_one_line_exit_2(folder, tmp_path, capsys, ts):
    status, _, err = _main(
        ["export-c", "--controller", "asmc", "--out", str(tmp_path / "lib"), "--sample-time", ts],
        capsys,
    )
    assert status == 2 and len(err) == 1, err
    assert f"--sample-time {ts}" in err[0] and "1e-06 s" in err[0] and "to 1 s" in err[0]


# -- names never reach C as code --------------------------------------------------------------


def _toy_dp(inputs=("y", "r"), doc="a gain", unit="1/s"):
    from wmr_control.core.parameters import Param, ParamSet
    from wmr_control.engine.declaration import BlockSpec, Declaration, signal_symbols
    from wmr_control.engine.discrete import discrete_program

    pset = ParamSet(
        "toy",
        [Param("gain", 2.0, unit, doc, "positive"), Param("bias", 0.5, "-", "a bias", "real")],
    )

    def build(choices=None):
        s = signal_symbols([*inputs, "i"])
        error = sum((s[n] for n in inputs), sm.S.Zero) - s["i"]
        return Declaration(
            "toy",
            inputs=tuple(inputs),
            states=("i",),
            outputs=("u", "w"),
            output_exprs=(pset.symbol("gain") * error + pset.symbol("bias"), sm.S.Zero + s["i"]),
            rate_exprs=(error,),
            symbols=s,
            params=pset,
        )

    return discrete_program([("toy", BlockSpec("toy", pset, build), None)], external=list(inputs))


def _strict_compile(tmp_path, prefix, header, source):
    """Compiled with -std=c99 -Wall -Wextra -Werror -pedantic (CFLAGS)."""
    assert {"-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"} <= set(ccode.CFLAGS)
    _, c = write_c_library(tmp_path, prefix, header, source)
    return compile_library(c, tmp_path / f"lib{prefix}.so")


def _assert_inert(tmp_path, prefix: str, header: str, source: str):
    """No user text escaped its comment or string: ASCII only, no trigraph,
    and the preprocessed library (comments gone) has no trace of it outside
    string literals: no ``<stdio.h>`` included, no ``int evil``."""
    for text in (header, source):
        assert text.isascii() and "??" not in text.replace("?\\?", "")
    folder = tmp_path / "preprocessed"
    _, c = write_c_library(folder, prefix, header, source)
    done = subprocess.run(
        [c_compiler(), "-std=c99", "-E", str(c)], capture_output=True, text=True, check=True
    )
    code = re.sub(r'"(?:\\.|[^"\\])*"', '""', done.stdout)  # string literals hold it as text
    code = "\n".join(line for line in code.splitlines() if not line.startswith("# "))
    assert not re.search(r'^# \d+ "[^"]*stdio\.h"', done.stdout, re.M)  # never included
    assert "stdio" not in code and "evil" not in code


def test_hostile_titles_notes_units_and_docs_stay_comments(tmp_path):
    dp = _toy_dp(doc=HOSTILE, unit=HOSTILE)
    header, source = c_library(
        dp,
        prefix="toy",
        measurements=["y"],
        reference=["r"],
        torques=("u", "w"),
        title=HOSTILE,
        notes=[HOSTILE, "second " + HOSTILE],
        units={"y": HOSTILE, "r": HOSTILE, "toy_i": HOSTILE},
    )
    _assert_inert(tmp_path, "toy", header, source)
    lib = CController(_strict_compile(tmp_path, "toy", header, source), dp, "toy", ["y"], ["r"])
    p = lib.default_params()
    p.toy_gain = -1.0
    message = lib.message(lib.check_params(p))
    # the string literal carries the text itself: one line, the trigraph kept as text
    assert "*/ #include <stdio.h> /* ??/ int evil;" in message


def test_hostile_text_in_a_time_function_stays_a_comment(tmp_path):
    t = sm.Symbol("t", real=True)
    header, source = c_time_functions(
        "toy",
        [("x", sm.sin(t), HOSTILE)],
        t,
        title=HOSTILE,
        notes=[HOSTILE],
        guards=[("x", sm.cos(t) + 2, HOSTILE)],
    )
    _assert_inert(tmp_path, "toy", header, source)
    _strict_compile(tmp_path, "toy", header, source)


@pytest.mark.parametrize(
    "field", ["prefix", "state_labels", "input_labels", "output_labels", "slots"]
)
@pytest.mark.parametrize("name", [HOSTILE, "int", "NAN", "__x", "_Y", "9lives", ""])
def test_hostile_identifiers_are_refused_naming_them(field, name):
    dp = _toy_dp()
    measurements, reference, prefix = ["y"], ["r"], "toy"
    if field == "prefix":
        prefix = name
    elif field == "slots":
        dp = dataclasses.replace(dp, slots=[(name, None), *dp.slots[1:]])
    else:
        labels = list(getattr(dp, field))
        labels[0] = name
        dp = dataclasses.replace(dp, **{field: labels})
        if field == "input_labels":
            measurements = [name]
    with pytest.raises(ValueError) as info:
        c_library(
            dp,
            prefix=prefix,
            measurements=measurements,
            reference=reference,
            torques=tuple(dp.output_labels),
        )
    assert repr(name) in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("where", ["output", "guard", "continuous", "taken"])
def test_hostile_names_of_a_time_function_are_refused(where):
    t = sm.Symbol("t", real=True)
    outputs, guards, continuous = [("x", t, "")], [], None
    if where == "output":
        outputs = [(HOSTILE, t, "")]
    elif where == "guard":
        guards = [(HOSTILE, t, "")]
    elif where == "continuous":
        continuous = {HOSTILE: "x"}
    else:
        outputs = [("prev", t, "")]
    with pytest.raises(ValueError):
        c_time_functions("toy", outputs, t, title="", guards=guards, continuous=continuous)


def test_a_controller_with_a_hostile_prefix_is_refused_before_loading(tmp_path):
    with pytest.raises(ValueError, match="is not a C identifier"):
        CController(tmp_path / "missing.so", _toy_dp(), HOSTILE, ["y"], ["r"])


# -- the export: a pair or nothing ---------------------------------------------------------


@pytest.mark.parametrize("step", ["second write", "second rename"])
def test_write_c_library_never_leaves_half_a_pair(tmp_path, monkeypatch, step):
    write_c_library(tmp_path, "toy", "old header\n", "old source\n")
    calls = []
    if step == "second write":
        real = ccode._write_synced

        def fail(path, text):
            calls.append(path)
            if len(calls) == 2:
                raise OSError(errno.ENOSPC, "No space left on device")
            return real(path, text)

        monkeypatch.setattr(ccode, "_write_synced", fail)
    else:
        real = os.replace

        def fail(src, dst):
            calls.append(dst)
            if str(dst).endswith("toy.c"):
                raise OSError(errno.EIO, "Input/output error")
            return real(src, dst)

        monkeypatch.setattr(ccode.os, "replace", fail)
    with pytest.raises(OSError):
        write_c_library(tmp_path, "toy", "new header\n", "new source\n")
    monkeypatch.undo()
    assert (tmp_path / "toy.h").read_text() == "old header\n"
    assert (tmp_path / "toy.c").read_text() == "old source\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["toy.c", "toy.h"]  # no stage left
    # and into an empty folder: nothing at all
    empty = tmp_path / "empty"
    monkeypatch.setattr(ccode, "_write_synced", fail) if step == "second write" else None
    if step == "second rename":
        monkeypatch.setattr(ccode.os, "replace", fail)
    calls.clear()
    with pytest.raises(OSError):
        write_c_library(empty, "toy", "new header\n", "new source\n")
    monkeypatch.undo()
    assert list(empty.iterdir()) == []


# -- cache commands ---------------------------------------------------------------------------


def _victim(tmp_path) -> Path:
    victim = tmp_path / "victim"
    victim.mkdir()
    for name in ("wmr_keep.nbi", "wmr_keep.py", "libtoy.so", "wmr_keep.sha256"):
        (victim / name).write_text("not the cache's")
    return victim


@pytest.mark.parametrize("how", ["api", "command"])
def test_cache_clear_never_follows_a_symbolic_link(folder, tmp_path, capsys, how):
    build_c_library("toy", HEADER, SOURCE)
    victim = _victim(tmp_path)
    c_victim = tmp_path / "c-victim"
    shutil_copy = __import__("shutil").copytree
    shutil_copy(victim, c_victim)
    (folder / "__pycache__").symlink_to(victim, target_is_directory=True)
    (folder / "wmr_link.py").symlink_to(victim / "wmr_keep.py")
    (folder / "c" / "wmr_linked_entry").symlink_to(c_victim, target_is_directory=True)
    info = wcache.cache_info(folder)
    assert "__pycache__" in info["stale"] and "c/wmr_linked_entry" in info["stale"]
    assert f"c/{_entry(folder).name}" not in info["stale"]
    if how == "api":
        wcache.clear_cache(folder)
    else:
        status, out, err = _main(["cache", "clear"], capsys)
        assert status == 0 and "removed" in out
    assert sorted(p.name for p in victim.iterdir()) == sorted(
        ["wmr_keep.nbi", "wmr_keep.py", "libtoy.so", "wmr_keep.sha256"]
    )
    assert len(list(c_victim.iterdir())) == 4
    assert not (folder / "__pycache__").is_symlink() and not (folder / "wmr_link.py").is_symlink()
    assert not _entry(folder).exists()


def test_a_c_folder_that_is_a_link_is_never_entered(folder, tmp_path):
    victim = _victim(tmp_path)
    folder.mkdir(mode=0o700)
    (folder / "c").symlink_to(victim, target_is_directory=True)
    assert wcache.cache_info(folder)["stale"] == ["c"]
    wcache.prune_cache(folder)
    assert len(list(victim.iterdir())) == 4 and not (folder / "c").exists()


def test_cache_info_prune_and_clear_the_c_libraries(folder, capsys):
    path = build_c_library("toy", HEADER, SOURCE)
    name = f"c/{path.parent.name}"
    old = folder / "c" / "wmr_oasmc_0123456789abcdef0123"  # the layout before sidecars
    old.mkdir()
    for f in ("wmr_oasmc.h", "wmr_oasmc.c", "libwmr_oasmc.so"):
        (old / f).write_text("x")
    info = wcache.cache_info(folder)
    assert info["entries"] == 2 and info["stale"] == [f"c/{old.name}"]
    status, out, _ = _main(["cache", "info"], capsys)
    assert status == 0 and "2 entries" in out and old.name in out
    assert wcache.prune_cache(folder) == 3 and not old.exists() and path.exists()
    (path.parent / "toy.c").write_text("edited")
    assert wcache.cache_info(folder)["stale"] == [name]
    assert wcache.clear_cache(folder) == 4 and not path.parent.exists()


@pytest.mark.parametrize("action", ["info", "clear", "prune"])
def test_a_cache_path_that_is_a_file_is_one_line_exit_2(tmp_path, monkeypatch, capsys, action):
    afile = tmp_path / "not-a-folder"
    afile.write_text("precious")
    monkeypatch.setenv("WMR_CONTROL_CACHE", str(afile))
    status, _, err = _main(["cache", action], capsys)
    assert status == 2 and len(err) == 1 and "is not a folder" in err[0], err
    assert afile.read_text() == "precious"


# -- empty groups and initial states as expressions -----------------------------------------


def _python_evaluate(dp, values, x, u):
    from wmr_control.engine.discrete import python_step

    out = np.zeros(dp.n_outputs + len(dp.state_labels))
    status = python_step(dp)(0.0, np.array([*x, *u], dtype=float), dp.vector(values), out)
    return status, out


@pytest.mark.parametrize("group", ["reference", "measurements"])
def test_an_empty_input_group_has_no_struct_and_no_argument(tmp_path, group, monkeypatch):
    monkeypatch.setenv("WMR_CONTROL_CACHE", str(tmp_path / "cache"))
    dp = _toy_dp(inputs=("y",))
    measurements, reference = (["y"], []) if group == "reference" else ([], ["y"])
    header, source = c_library(
        dp, prefix="toy", measurements=measurements, reference=reference, torques=("u", "w")
    )
    assert f"toy_{group};" not in header and f"No {group}" in header
    lib = CController(
        _strict_compile(tmp_path, "toy", header, source), dp, "toy", measurements, reference
    )
    values = dp.defaults({"toy_gain": 3.0})
    params = lib.params(values)
    for x, u in (([0.25], [1.5]), ([-2.0], [0.125])):
        status, out, nxt = lib.evaluate(params, x, u)
        py_status, py_out = _python_evaluate(dp, values, x, u)
        assert status == py_status == 0
        np.testing.assert_allclose(np.r_[out, nxt], py_out, rtol=1e-12)
    m, r = lib.inputs([1.5])
    assert (m is None) == (group == "measurements") and (r is None) == (group == "reference")
    assert lib.init(params, m).tolist() == [0.0]


@pytest.mark.parametrize("reads", ["measurement", "reference"])
def test_an_initial_state_given_as_an_expression(tmp_path, reads, monkeypatch):
    monkeypatch.setenv("WMR_CONTROL_CACHE", str(tmp_path / "cache"))
    dp = _toy_dp()
    n = len(dp.state_labels)
    inputs = dict(zip(dp.input_labels, dp.program.state[n:]))
    params = dict(zip((k for k, _ in dp.slots), dp.program.parameters))
    signal = inputs["y"] if reads == "measurement" else inputs["r"]
    expr = 2 * params["toy_gain"] + sm.sqrt(1 + signal**2) - params["sample_time"] / 4
    header, source = c_library(
        dp,
        prefix="toy",
        measurements=["y"],
        reference=["r"],
        torques=("u", "w"),
        init={"toy_i": ("expr", expr)},
    )
    lib = CController(_strict_compile(tmp_path, "toy", header, source), dp, "toy", ["y"], ["r"])
    assert lib.init_reads_reference == (reads == "reference")
    values = dp.defaults({"toy_gain": 1.25, "sample_time": 0.01})
    m, r = lib.inputs([0.75, -1.5])
    got = lib.init(lib.params(values), m, r)
    v = 0.75 if reads == "measurement" else -1.5
    assert got[0] == pytest.approx(2 * 1.25 + np.sqrt(1 + v**2) - 0.01 / 4, rel=1e-15)
    if reads == "reference":
        with pytest.raises(ValueError, match="reads the reference"):
            lib.init(lib.params(values), m)


@pytest.mark.parametrize(
    "how, words",
    [
        ("state", "only the parameters and the external inputs"),
        ("stray", "only the parameters and the external inputs"),
        ("text", "needs a SymPy expression"),
        ("unknown-state", "not states"),
    ],
)
def test_a_bad_initial_expression_is_refused(how, words):
    dp = _toy_dp()
    state = dp.program.state[0]
    init = {
        "state": {"toy_i": ("expr", 2 * state)},
        "stray": {"toy_i": ("expr", sm.Symbol("elsewhere") + 1)},
        "text": {"toy_i": ("expr", "__import__('os')")},
        "unknown-state": {"nope": ("value", 1.0)},
    }[how]
    with pytest.raises(ValueError, match=words):
        c_library(
            dp,
            prefix="toy",
            measurements=["y"],
            reference=["r"],
            torques=("u", "w"),
            init=init,
        )
