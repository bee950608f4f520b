"""The reliability catalogue (docs/reliability.md): command line, files,
atomic results, fault injection and concurrent writers."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import pytest

from wmr_control.cli.main import main
from wmr_control.core import atomic
from wmr_control.core.atomic import (
    ConcurrentWriterError,
    IncompleteResultError,
    ResultFolder,
    UsageError,
    atomic_write_bytes,
    atomic_write_text,
    check_output_path,
    read_results,
)

ROOT = Path(__file__).resolve().parents[1]
LONG = "n" * 300


@pytest.fixture
def no_work(monkeypatch):
    """Fail the test if any simulation or derivation starts."""
    import symbolic.wmr_model as wm
    import wmr_control.studies.reproduce as rp

    def forbidden(*args, **kwargs):
        raise AssertionError("work started before the outputs were checked")

    monkeypatch.setattr(rp, "run_scenario", forbidden)
    monkeypatch.setattr(rp, "reproduce", forbidden)
    monkeypatch.setattr(wm, "wmr_model", forbidden)


def _one_line_exit_2(argv, capsys, *needles):
    assert main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("wmr-control ")
    for needle in needles:
        assert needle in lines[0], lines[0]
    assert "Traceback" not in captured.err
    return lines[0]


# --------------------------------------------------------------------------
# Command line: every output checked before any work, one line, exit 2
# --------------------------------------------------------------------------


def _cases(tmp: Path):
    afile = tmp / "afile"
    afile.write_text("x")
    return {
        "out-unwritable": (["reproduce", "--out", "/proc/wmr-out"], ["--out", "cannot create"]),
        "out-is-a-file": (["reproduce", "--out", str(afile)], ["--out", "not a folder"]),
        "out-under-a-file": (["reproduce", "--out", str(afile / "sub")], ["not a folder"]),
        "out-name-too-long": (["reproduce", "--out", str(tmp / LONG)], ["longer than"]),
        "json-missing-folder": (
            ["reproduce", "--out", str(tmp / "o"), "--json", str(tmp / "missing" / "t.json")],
            ["--json", "does not exist"],
        ),
        "json-is-a-folder": (
            ["reproduce", "--out", str(tmp / "o"), "--json", str(tmp)],
            ["--json", "is a folder"],
        ),
        "json-name-too-long": (
            ["reproduce", "--out", str(tmp / "o"), "--json", str(tmp / (LONG + ".json"))],
            ["--json", "longer than"],
        ),
        "json-inside-out-name-too-long": (
            ["reproduce", "--out", str(tmp / "o"), "--json", str(tmp / "o" / (LONG + ".json"))],
            ["--json", "255 bytes"],
        ),
        "latex-missing-folder": (
            ["derive", "--latex", str(tmp / "missing" / "eom.tex")],
            ["--latex", "does not exist"],
        ),
        "latex-name-too-long": (["derive", "--latex", str(tmp / (LONG + ".tex"))], ["--latex"]),
        "latex-unwritable": (["derive", "--latex", "/proc/eom.tex"], ["--latex", "cannot create"]),
        "signals-bad-suffix": (
            ["reproduce", "--out", str(tmp / "o"), "--signals", str(tmp / "s.txt")],
            ["--signals", ".parquet"],
        ),
        "signals-missing-folder": (
            ["reproduce", "--out", str(tmp / "o"), "--signals", str(tmp / "m" / "s.csv")],
            ["--signals", "does not exist"],
        ),
        "t-final-negative": (
            ["reproduce", "--out", str(tmp / "o"), "--t-final", "-1"],
            ["--t-final"],
        ),
        "t-final-nan": (["reproduce", "--out", str(tmp / "o"), "--t-final", "nan"], ["--t-final"]),
        "max-rhs-calls-zero": (
            ["reproduce", "--out", str(tmp / "o"), "--max-rhs-calls", "0"],
            ["--max-rhs-calls"],
        ),
        "variant-unknown": (["derive", "--variant", "wings"], ["--variant", "payload"]),
        "sensitivity-json-missing-folder": (
            ["sensitivity", "--json", str(tmp / "missing" / "s.json")],
            ["--json", "does not exist"],
        ),
        "sensitivity-only-unknown": (["sensitivity", "--only", "nope"], ["--only", "nope"]),
    }


CLI_CASES = sorted(_cases(Path(tempfile.mkdtemp(prefix="wmr-cli-cases-"))))


@pytest.mark.parametrize("case", CLI_CASES)
def test_cli_output_errors_before_any_work(case, tmp_path, capsys, no_work, monkeypatch):
    import wmr_control.studies.sensitivity as sens

    monkeypatch.setattr(sens, "sensitivity", lambda *a, **k: pytest.fail("work started"))
    argv, needles = _cases(tmp_path)[case]
    _one_line_exit_2(argv, capsys, *needles)
    assert not (tmp_path / "o").exists()  # nothing created either


def test_cli_second_writer_into_one_folder_is_refused_before_any_work(tmp_path, capsys, no_work):
    with ResultFolder(tmp_path / "out"):
        _one_line_exit_2(
            ["reproduce", "--out", str(tmp_path / "out")], capsys, "another wmr-control process"
        )


def test_cli_unforeseen_file_error_is_one_line(tmp_path, capsys, monkeypatch):
    import wmr_control.studies.reproduce as rp

    def disk_full(*args, **kwargs):
        raise OSError(28, "No space left on device", str(tmp_path / "x.png"))

    monkeypatch.setattr(rp, "reproduce", disk_full)
    _one_line_exit_2(["reproduce", "--out", str(tmp_path / "o")], capsys, "No space left")


def test_cli_failed_simulation_is_one_line_and_exit_1(tmp_path, capsys, monkeypatch):
    import wmr_control.studies.reproduce as rp
    from wmr_control.core.errors import SimulationError

    def fails(*args, **kwargs):
        raise SimulationError("state diverged", time=1.5, signal="v")

    monkeypatch.setattr(rp, "reproduce", fails)
    assert main(["reproduce", "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "a simulation failed" in err[0] and "1.5" in err[0]


def test_cli_t_final_other_than_the_paper_s_warns(tmp_path, capsys, monkeypatch):
    import wmr_control.studies.reproduce as rp

    monkeypatch.setattr(rp, "reproduce", lambda *a, **k: (_ for _ in ()).throw(ValueError("stop")))
    main(["reproduce", "--out", str(tmp_path / "o"), "--t-final", "5"])
    err = capsys.readouterr().err
    assert "warning: --t-final 5 s is not the paper's 20 s" in err
    assert "not like-for-like" in err


def test_cli_t_final_20_does_not_warn(tmp_path, capsys, monkeypatch):
    import wmr_control.studies.reproduce as rp

    monkeypatch.setattr(rp, "reproduce", lambda *a, **k: (_ for _ in ()).throw(ValueError("stop")))
    main(["reproduce", "--out", str(tmp_path / "o"), "--t-final", "20"])
    assert "warning" not in capsys.readouterr().err


def test_cli_derive_into_a_closed_pipe_has_no_traceback():
    proc = subprocess.Popen(
        [sys.executable, "-m", "wmr_control.cli.main", "derive"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    proc.stdout.close()  # like `| head` exiting at once
    err = proc.stderr.read().decode()
    status = proc.wait(timeout=120)
    assert "BrokenPipeError" not in err and "Traceback" not in err, err
    assert status in (0, 141)


def test_cli_reproduce_end_to_end_writes_a_committed_folder(tmp_path, capsys):
    out = tmp_path / "results"
    argv = [
        "reproduce",
        "--out",
        str(out),
        "--json",
        str(out / "table3.json"),
        "--t-final",
        "0.1",
        "--signals",
        str(tmp_path / "signals.csv"),
    ]
    assert main(argv) == 0
    manifest = read_results(out)
    assert "table3.json" in manifest["files"]
    assert sum(name.endswith(".png") for name in manifest["files"]) >= 6
    assert manifest["versions"]["sympy"] and manifest["settings"]["t_final"] == 0.1
    payload = json.loads((out / "table3.json").read_text())
    assert payload["sim1"]["oasmc"]["int_q1_sq"] > 0
    import pandas as pd

    frame = pd.read_csv(tmp_path / "signals.csv")
    assert set(frame["scenario"]) == {"sim1", "sim2"} and {"q1", "tau_R"} <= set(frame.columns)
    assert not list(out.glob(".wmr-control.stage-*"))


# --------------------------------------------------------------------------
# check_output_path: the shared helper for sub-commands
# --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "make, kind, message",
    [
        pytest.param(
            lambda p: p / "missing" / "f.json", "file", "does not exist", id="file-no-folder"
        ),
        pytest.param(lambda p: p, "file", "is a folder", id="file-is-folder"),
        pytest.param(lambda p: p / LONG, "file", "longer than", id="file-too-long"),
        pytest.param(lambda p: Path("/proc/x.json"), "file", "cannot create", id="file-unwritable"),
        pytest.param(lambda p: "", "file", "not a valid path", id="empty-path"),
        pytest.param(
            lambda p: Path("/proc/new"), "folder", "cannot create", id="folder-unwritable"
        ),
    ],
)
def test_check_output_path_refuses(tmp_path, make, kind, message):
    with pytest.raises(UsageError, match=message) as err:
        check_output_path(make(tmp_path), kind=kind, option="--x")
    assert "\n" not in str(err.value)


def test_check_output_path_accepts_and_creates_nothing(tmp_path):
    assert check_output_path(tmp_path / "f.json", kind="file") == tmp_path / "f.json"
    assert check_output_path(tmp_path / "a" / "b", kind="folder") == tmp_path / "a" / "b"
    assert list(tmp_path.iterdir()) == []


def test_check_output_path_refuses_a_bad_kind(tmp_path):
    with pytest.raises(ValueError, match="kind = 'dir' is invalid"):
        check_output_path(tmp_path, kind="dir")


# --------------------------------------------------------------------------
# Atomic files
# --------------------------------------------------------------------------


def test_atomic_write_failure_keeps_the_old_file(tmp_path, monkeypatch):
    path = tmp_path / "table.json"
    atomic_write_text(path, "old")

    def broken(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(atomic.os, "replace", broken)
    with pytest.raises(OSError):
        atomic_write_text(path, "new")
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["table.json"]  # no temp file left


def test_atomic_write_keeps_the_file_mode(tmp_path):
    path = tmp_path / "f.txt"
    atomic_write_bytes(path, b"1")
    assert path.stat().st_mode & 0o777 == 0o666 & ~_umask()
    os.chmod(path, 0o640)
    atomic_write_bytes(path, b"2")
    assert path.stat().st_mode & 0o777 == 0o640


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_result_folder_exception_before_commit_keeps_the_previous_result(tmp_path):
    folder = tmp_path / "r"
    with ResultFolder(folder) as out:
        out.write_text("a.txt", "old")
        out.commit()
    with pytest.raises(RuntimeError), ResultFolder(folder) as out:
        out.write_text("a.txt", "new")
        raise RuntimeError("killed")
    assert (folder / "a.txt").read_text() == "old"
    assert read_results(folder)["files"].keys() == {"a.txt"}
    assert not list(folder.glob(".wmr-control.stage-*"))


def test_result_folder_refuses_empty_or_missing_staged_files(tmp_path):
    with ResultFolder(tmp_path / "r") as out:
        out.stage_path("never_written.png")
        with pytest.raises(IncompleteResultError, match="not written"):
            out.commit()
    with ResultFolder(tmp_path / "r") as out:
        out.stage_path("empty.png").write_bytes(b"")
        with pytest.raises(IncompleteResultError, match="empty"):
            out.commit()


@pytest.mark.parametrize("name", ["../escape.txt", "/abs.txt", "manifest.json"])
def test_result_folder_refuses_names_outside_or_reserved(tmp_path, name):
    with ResultFolder(tmp_path / "r") as out, pytest.raises(ValueError, match="name = "):
        out.stage_path(name)


def test_read_results_detects_a_file_changed_after_the_commit(tmp_path):
    with ResultFolder(tmp_path / "r") as out:
        out.write_text("a.txt", "x")
        out.commit()
    (tmp_path / "r" / "a.txt").write_text("tampered")
    with pytest.raises(IncompleteResultError, match="does not match"):
        read_results(tmp_path / "r")


def test_two_result_folders_in_one_process_do_not_interleave(tmp_path):
    with ResultFolder(tmp_path / "r"):
        with pytest.raises(ConcurrentWriterError, match="another wmr-control process"):
            with ResultFolder(tmp_path / "r"):
                pass
    with ResultFolder(tmp_path / "r") as out:  # free again
        out.write_text("a.txt", "x")
        out.commit()


# --------------------------------------------------------------------------
# Fault injection: reproduce interrupted at several moments
# --------------------------------------------------------------------------

FAKE = textwrap.dedent(
    """
    import numpy as np
    from pathlib import Path
    import wmr_control.studies.reproduce as rp
    import wmr_control.output.plots as plots
    from wmr_control.loop.simulate import SimulationResult
    from wmr_control.blocks.metrics import METRIC_NAMES

    def fake_run(scenario, controller, *, t_final=None, **kw):
        sig = {k: np.array([0.0, float(t_final)]) for k in METRIC_NAMES}
        return SimulationResult(np.array([0.0, 1.0]), sig, {}, {"t_final": t_final})

    def fake_figures(by_ctrl, scenario, out_dir):
        tag = next(iter(by_ctrl.values())).settings["t_final"]
        paths = []
        for k in range(3):
            p = Path(out_dir) / f"{scenario}_fig{k}.png"
            p.write_bytes(b"PNG generation=%r " % tag + bytes(5000))
            paths.append(p)
        return paths

    """
)
#: In the child processes only: in-process, :func:`fake_reproduce` patches
#: with ``monkeypatch`` (assigning here first would make the fakes what its
#: undo restores, and every later test of the session would run them).
INSTALL_FAKE = textwrap.dedent(
    """
    rp.run_scenario = fake_run
    plots.scenario_figures = fake_figures
    """
)


@pytest.fixture
def fake_reproduce(monkeypatch):
    namespace: dict = {}
    exec(compile(FAKE, "fake_reproduce", "exec"), namespace)  # noqa: S102 - test double
    import wmr_control.output.plots as plots
    import wmr_control.studies.reproduce as rp

    monkeypatch.setattr(rp, "run_scenario", namespace["fake_run"])
    monkeypatch.setattr(plots, "scenario_figures", namespace["fake_figures"])
    return rp


def _generation(folder: Path) -> float:
    """Check the folder reads as one complete result; return its generation."""
    manifest = read_results(folder)  # completes an interrupted commit, checks hashes
    tags = set()
    for name in manifest["files"]:
        data = (folder / name).read_bytes()
        assert data, f"{name} is empty"
        if name.endswith(".png"):
            tags.add(float(data.split(b"generation=")[1].split(b" ")[0]))
        else:
            tags.add(json.loads(data)["settings"]["t_final"])
    assert len(tags) == 1, f"a mix of results: {tags}"
    assert manifest["settings"]["t_final"] in tags
    return tags.pop()


class Killed(BaseException):
    pass


MOMENTS = ["simulated", "figure sim1_fig0.png", "figure sim2_fig1.png", "json", "before commit"]


@pytest.mark.parametrize("moment", MOMENTS)
def test_reproduce_interrupted_before_the_commit_keeps_the_previous_result(
    fake_reproduce, tmp_path, monkeypatch, moment
):
    folder = tmp_path / "results"
    fake_reproduce.reproduce(folder, folder / "table3.json", t_final=1.0)
    assert _generation(folder) == 1.0

    def fault(at):
        if at == moment:
            raise Killed(at)

    monkeypatch.setattr(fake_reproduce, "_fault_point", fault)
    with pytest.raises(Killed):
        fake_reproduce.reproduce(folder, folder / "table3.json", t_final=2.0)
    assert _generation(folder) == 1.0


@pytest.mark.parametrize("renames", [1, 3, 6])
def test_reproduce_interrupted_during_the_commit_completes_to_the_new_result(
    fake_reproduce, tmp_path, monkeypatch, renames
):
    folder = tmp_path / "results"
    fake_reproduce.reproduce(folder, folder / "table3.json", t_final=1.0)
    real_replace = os.replace
    done = [0]

    def replace(src, dst):
        # The journal's own atomic write is one replace; count the moves.
        if ".wmr-control.stage-" in str(src) and ".tmp" not in str(src):
            if done[0] == renames:
                raise Killed("mid-commit")
            done[0] += 1
        return real_replace(src, dst)

    monkeypatch.setattr(atomic.os, "replace", replace)
    with pytest.raises(Killed):
        fake_reproduce.reproduce(folder, folder / "table3.json", t_final=2.0)
    monkeypatch.setattr(atomic.os, "replace", real_replace)
    assert _generation(folder) == 2.0  # the commit was finished (on exit or by the reader)
    assert not (folder / atomic.JOURNAL).exists()


def test_an_interrupted_commit_is_finished_by_the_next_reader(tmp_path, monkeypatch):
    folder = tmp_path / "r"
    with ResultFolder(folder) as out:
        out.write_text("a.txt", "old")
        out.commit()
    real_replace, moves = os.replace, [0]

    def replace(src, dst):
        if ".wmr-control.stage-" in str(src) and ".tmp" not in str(src):
            moves[0] += 1
            if moves[0] == 2:
                raise Killed("mid-commit")
        return real_replace(src, dst)

    monkeypatch.setattr(atomic.os, "replace", replace)
    monkeypatch.setattr(atomic.ResultFolder, "__exit__", lambda self, *exc: self._unlock())
    with pytest.raises(Killed), ResultFolder(folder) as out:  # as if killed: no clean-up
        out.write_text("a.txt", "new")
        out.write_text("b.txt", "new")
        out.commit()
    monkeypatch.setattr(atomic.os, "replace", real_replace)
    assert (folder / atomic.JOURNAL).exists()  # interrupted after the commit point
    assert read_results(folder)["files"].keys() == {"a.txt", "b.txt"}
    assert (folder / "a.txt").read_text() == (folder / "b.txt").read_text() == "new"


CHILD = (
    FAKE
    + INSTALL_FAKE
    + textwrap.dedent(
        """
    import os, signal, sys, time
    import wmr_control.core.atomic as atomic
    folder, t_final, moment = sys.argv[1], float(sys.argv[2]), sys.argv[3]

    def fault(at):
        if at == moment:
            os.kill(os.getpid(), signal.SIGKILL)
        if moment == "hold" and at == "simulated":
            # hold the folder's lock until the test says "release" (on stdin):
            # the test decides when, after it has seen the second writer answer
            print("holding", flush=True)
            sys.stdin.readline()

    rp._fault_point = fault
    if moment.startswith("rename"):
        n, real = int(moment[6:]), os.replace
        count = [0]

        def replace(src, dst):
            if ".wmr-control.stage-" in str(src) and ".tmp" not in str(src):
                if count[0] == n:
                    os.kill(os.getpid(), signal.SIGKILL)
                count[0] += 1
            return real(src, dst)

        atomic.os.replace = replace
    try:
        rp.reproduce(folder, os.path.join(folder, "table3.json"), t_final=t_final)
    except atomic.ConcurrentWriterError as exc:
        print(exc, file=sys.stderr)
        sys.exit(2)
    """
    )
)


def _child(folder, t_final, moment, **kw):
    return subprocess.Popen(
        [sys.executable, "-c", CHILD, str(folder), str(t_final), moment],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


@pytest.mark.parametrize(
    "moment, expected",
    [("figure sim1_fig2.png", 1.0), ("before commit", 1.0), ("rename4", 2.0), ("committed", 2.0)],
)
def test_reproduce_killed_by_sigkill_leaves_a_complete_result(
    fake_reproduce, tmp_path, moment, expected
):
    folder = tmp_path / "results"
    # the first generation written here (the same fake as the child's): one
    # process start less per case
    fake_reproduce.reproduce(folder, folder / "table3.json", t_final=1.0)
    assert _generation(folder) == 1.0
    proc = _child(folder, 2.0, moment)
    assert proc.wait(timeout=120) == -signal.SIGKILL
    assert _generation(folder) == expected


def test_two_processes_writing_one_folder_do_not_interleave(tmp_path):
    """A holds the folder's lock until B has answered (an event, not a fixed
    hold: B's start-up time under load does not matter). B is refused rather
    than waiting: A releases only after B's exit, so a B that waited for the
    lock would never exit and ``communicate`` would time out."""
    folder = tmp_path / "results"
    holder = _child(folder, 1.0, "hold", stdin=subprocess.PIPE)
    try:
        assert holder.stdout.readline().strip() == "holding"  # A holds the lock now
        second = _child(folder, 2.0, "none")
        try:
            _, err = second.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            second.kill()
            raise AssertionError("the second writer waited for the lock") from None
        assert second.returncode == 2, err
        assert "another wmr-control process" in err
        assert holder.poll() is None  # A was holding all along
    finally:
        holder.stdin.write("release\n")
        holder.stdin.close()
    assert holder.wait(timeout=120) == 0, holder.stderr.read()
    assert _generation(folder) == 1.0


def test_cli_max_rhs_calls_reaches_run_scenario(tmp_path, capsys, monkeypatch):
    import wmr_control.studies.reproduce as rp
    from wmr_control.core.errors import SimulationError

    seen = {}

    def run(*args, **kwargs):
        seen.update(kwargs)
        raise SimulationError("stop here", time=0.0, signal=None)

    monkeypatch.setattr(rp, "run_scenario", run)
    assert main(["reproduce", "--out", str(tmp_path / "o"), "--max-rhs-calls", "1234"]) == 1
    assert seen["max_rhs_calls"] == 1234
    assert not (tmp_path / "o" / "manifest.json").exists()


def test_signals_inside_the_folder_are_part_of_the_commit(fake_reproduce, tmp_path):
    import pandas as pd

    folder = tmp_path / "results"
    fake_reproduce.reproduce(folder, None, t_final=1.0, signals_path=folder / "signals.parquet")
    manifest = read_results(folder)
    assert "signals.parquet" in manifest["files"]
    frame = pd.read_parquet(folder / "signals.parquet")
    assert len(frame) == 8 and set(frame["controller"]) == {"oasmc", "asmc"}


def test_the_fakes_are_undone_after_their_tests():
    """The tests above ran ``reproduce`` on fakes; the session's later users
    of the module (tests/conftest.py's ``paper_reproduction``) get the real
    runs and figures (file order puts this test after them)."""
    import wmr_control.output.plots as plots
    import wmr_control.studies.reproduce as rp
    from wmr_control.loop.simulate import run_scenario

    assert rp.run_scenario is run_scenario
    assert plots.scenario_figures.__module__ == "wmr_control.output.plots"
