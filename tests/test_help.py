"""Every command's ``--help``: plain text, one grammar, and an instant answer."""

from __future__ import annotations

import re
import subprocess
import sys
import time

import pytest

from wmr_control.cli.main import build_parser, main

PARSER = build_parser()
SUBPARSERS = next(a for a in PARSER._actions if a.dest == "command")
COMMANDS = sorted(SUBPARSERS.choices)
#: reStructuredText that must not reach a terminal.
MARKUP = re.compile(r"``|:(func|class|mod|meth|attr|data|doc|ref):`|`_\b|\*\*\w|\w`_")
#: Commands that run a scenario with a controller.
RUNNING = ("reproduce", "sensitivity", "animate", "montecarlo")
HEAVY = ("numpy", "scipy", "sympy", "control", "matplotlib", "pandas", "numba", "tqdm")


def test_the_commands_are_there():
    assert {"derive", "reproduce", "sensitivity", "animate", "montecarlo", "bound"} <= set(COMMANDS)


@pytest.mark.parametrize("command", COMMANDS)
def test_help_is_plain_text(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([command, "--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: wmr-control {command}")
    found = MARKUP.search(out)
    assert found is None, f"{command} --help shows markup {found.group(0)!r}:\n{out}"


def test_top_level_help_lists_every_command_in_plain_text(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    for command in COMMANDS:
        assert command in out
    assert MARKUP.search(out) is None


@pytest.mark.parametrize("command", RUNNING)
def test_every_running_command_takes_scenario_and_controller(command):
    options = {o for a in SUBPARSERS.choices[command]._actions for o in a.option_strings}
    assert {"--scenario", "--controller"} <= options, command


def test_bound_takes_scenario():
    options = {o for a in SUBPARSERS.choices["bound"]._actions for o in a.option_strings}
    assert "--scenario" in options


def _run(code: str) -> tuple[float, str]:
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=False
    )
    return time.perf_counter() - start, done.stdout


@pytest.mark.parametrize("flag", ["--version", "--help"])
def test_version_and_help_import_nothing_heavy_and_answer_at_once(flag):
    code = (
        "import sys\n"
        "from wmr_control.cli.main import main\n"
        "try:\n"
        f"    main([{flag!r}])\n"
        "except SystemExit:\n"
        "    pass\n"
        "print('MODULES', ' '.join(sorted({m.split('.')[0] for m in sys.modules})))\n"
    )
    times, bare = [], []
    for _ in range(5):
        elapsed, out = _run(code)
        times.append(elapsed)
        bare.append(_run("pass")[0])
    loaded = set(out.split("MODULES", 1)[1].split())
    assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))
    # What the command adds to a bare interpreter's start: about 0.25 s on an
    # idle 2-core machine, 0.37 s measured at load average 5.6. The bound is
    # generous (the suite must pass beside two CPU-bound processes, which slow
    # every import 2-3x); the precise guard is the module set above (numba's
    # import alone is 0.5 s on an idle machine).
    overhead = min(times) - min(bare)
    assert overhead < 1.5, f"wmr-control {flag}: {overhead:.2f} s above a bare interpreter"
