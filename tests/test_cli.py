"""The ``wmr-control`` command line: ``derive``, and the usage errors of
``derive``, ``reproduce`` and ``sensitivity`` (one line, exit 2, before any work)."""

from __future__ import annotations

import sys

import pytest
import sympy as sm

from wmr_control.cli.main import main

l, d, r, M, I, Iw = sm.symbols("l d r M I I_w")  # noqa: E741 (the paper's names)
#: The paper's eq (44), written here.
I_THETA = sm.diag(M + 2 * Iw / r**2, M * l**2 + I + 2 * Iw * d**2 / r**2)


def test_derive_prints_the_mass_matrix(capsys):
    assert main(["derive"]) == 0
    out = capsys.readouterr().out
    assert "Gibbs-Appell" in out
    assert sm.pretty(I_THETA, use_unicode=False) in out
    for name in ("tau_R", "tau_L", "psidot", "v_O", "F_f", "tau_f"):
        assert name in out
    assert "m_p" not in out and "LaTeX written" not in out


def test_derive_latex_file(tmp_path, capsys):
    path = tmp_path / "eom.tex"
    assert main(["derive", "--latex", str(path)]) == 0
    text = path.read_text(encoding="utf-8")
    assert "\\begin{equation}" in text and "\\end{equation}" in text
    assert text.index("\\begin{equation}") < text.index("\\end{equation}")
    assert sm.latex(I_THETA) in text
    assert str(path) in capsys.readouterr().out


@pytest.mark.parametrize(
    "variant, symbols",
    [
        ("payload", ["m_p", "p_x", "p_y"]),
        ("caster", ["m_c", "c_x"]),
        ("wheel_diametral_inertia", ["I_wd"]),
        ("unequal_wheel_radii", ["r_R", "r_L"]),
        ("payload,caster", ["m_p", "m_c"]),
    ],
)
def test_derive_variant(variant, symbols, capsys):
    assert main(["derive", "--variant", variant]) == 0
    out = capsys.readouterr().out
    mass_block = out.split("I_Theta (mass matrix")[1].split("T (forcing")[0]
    for name in symbols:
        assert name in mass_block


@pytest.mark.parametrize("bad", ["heavy", "payload,wings", "Payload"])
def test_bad_variant_exits_with_an_error(bad, capsys):
    assert main(["derive", "--variant", bad]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1
    assert "unknown option" in lines[0] and "payload" in lines[0]
    assert captured.out == ""  # nothing derived


def test_missing_or_unknown_command_exits_with_one_line(capsys):
    for argv in ([], ["simulate-everything"], ["reproduce", "--bogus"], ["derive", "extra"]):
        with pytest.raises(SystemExit) as err:
            main(argv)
        assert err.value.code == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and "error:" in lines[0] and "--help" in lines[0], (argv, lines)


def test_derive_wraps_wide_matrices_to_the_terminal(capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")
    assert main(["derive", "--variant", "payload,caster,unequal_wheel_radii"]) == 0
    out = capsys.readouterr().out
    assert max(map(len, out.splitlines())) <= 80
    assert ">" not in "".join(line[-1:] for line in out.splitlines())  # no cut strips
    # each entry of the wide matrices, labelled, and every symbol still there
    for label in ("I_Theta[1,1] =", "I_Theta[2,2] =", "T[1] =", "T[2] ="):
        assert label in out
    for name in ("m_p", "m_c", "r_R", "r_L", "tau_R", "tau_L"):
        assert name in out


@pytest.fixture
def no_work(monkeypatch):
    """Any simulation or reproduction fails the test: usage errors come first."""

    def forbidden(*args, **kwargs):
        raise AssertionError("work started before the usage error")

    import wmr_control.studies.reproduce as rp
    import wmr_control.studies.sensitivity as sens

    monkeypatch.setattr(rp, "reproduce", forbidden)
    monkeypatch.setattr(sens, "sensitivity", forbidden)
    monkeypatch.setattr(sys.modules["wmr_control.loop.simulate"], "run_scenario", forbidden)


def _one_line_error(argv, capsys, *needles):
    assert main(argv) == 2, argv
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, (argv, captured.err)
    for needle in needles:
        assert needle in lines[0], (argv, lines[0])
    assert captured.out == ""


@pytest.mark.parametrize(
    "argv, needles",
    [
        (["--scenario", "sim3"], ["--scenario", "sim3", "sim1, sim2"]),
        (["--scenario", "sim1,sim1"], ["--scenario", "twice"]),
        (["--controller", "pid"], ["--controller", "pid", "oasmc, asmc"]),
        (["--controller", ""], ["--controller", "oasmc, asmc"]),
        (["--t-final", "0"], ["--t-final", "> 0"]),
        (["--t-final", "inf"], ["--t-final"]),
        (["--max-rhs-calls", "0"], ["--max-rhs-calls", "positive"]),
        (["--signals", "s.txt"], ["--signals", ".parquet, .pq, .csv"]),
    ],
)
def test_reproduce_usage_errors(argv, needles, tmp_path, capsys, no_work):
    _one_line_error(["reproduce", "--out", str(tmp_path / "r"), *argv], capsys, *needles)
    assert not (tmp_path / "r").exists()


def test_reproduce_parquet_without_pyarrow_names_the_extra(tmp_path, capsys, no_work, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "pyarrow" else real(name, *a)
    )
    argv = ["reproduce", "--out", str(tmp_path / "r"), "--signals", str(tmp_path / "s.parquet")]
    _one_line_error(argv, capsys, "pyarrow", 'pip install "wmr-control[parquet]"', ".csv")


@pytest.mark.parametrize(
    "argv, needles",
    [
        (["--only", "nonsense"], ["--only", "nonsense"]),
        (["--scenario", "sim9"], ["--scenario", "sim1, sim2"]),
        (["--controller", "oasmc,pd"], ["--controller", "oasmc, asmc"]),
    ],
)
def test_sensitivity_usage_errors(argv, needles, tmp_path, capsys, no_work):
    _one_line_error(["sensitivity", *argv], capsys, *needles)


def test_sensitivity_json_path_checked_first(tmp_path, capsys, no_work):
    argv = ["sensitivity", "--json", str(tmp_path / "missing" / "rows.json")]
    _one_line_error(argv, capsys, "--json", "does not exist")


def test_a_missing_extra_is_one_line_with_exit_2(capsys, monkeypatch):
    from wmr_control.cli import main as cli
    from wmr_control.core.extras import require

    def needs_casadi(args):
        require("casadi_not_installed_here", "optimal", "physical limits")

    def imports_casadi(args):
        raise ModuleNotFoundError("No module named 'casadi'", name="casadi")

    for func in (needs_casadi, imports_casadi):
        monkeypatch.setattr(cli, "_derive", func)
        assert cli.main(["derive"]) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and 'pip install "wmr-control[optimal]"' in lines[0], lines


def test_version(capsys):
    with pytest.raises(SystemExit) as err:
        main(["--version"])
    assert err.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("wmr-control ") and out.strip().split()[-1][0].isdigit()


def _paper_like_metrics(scale_errors=1.0, asmc_effort=None):
    """Metrics like reproduce's: the paper's, errors scaled, the ASMC effort set."""
    import copy

    from wmr_control.loop.scenarios import PAPER_TABLE3

    metrics = copy.deepcopy({s: dict(PAPER_TABLE3[s]) for s in ("sim1", "sim2")})
    for s in metrics:
        for c in ("oasmc", "asmc"):
            metrics[s][c] = dict(metrics[s][c])
            for k in ("int_q1_sq", "int_q2_sq", "int_q3_sq"):
                metrics[s][c][k] *= scale_errors
            if asmc_effort is not None and c == "asmc":
                for k in ("int_tauR_sq", "int_tauL_sq"):
                    metrics[s][c][k] = asmc_effort * metrics[s]["oasmc"][k]
    return metrics


def test_discrepancies_name_their_design_sections():
    from wmr_control.studies.reproduce import DESIGN_SECTIONS, discrepancies, table3_text

    # the paper's own values: only the one below the physical limit is marked
    same = discrepancies(_paper_like_metrics())
    assert len(same) == 1 and same[0].startswith("* ") and DESIGN_SECTIONS["limit"] in same[0]
    assert "sim1 OASMC int q1^2" in same[0] and "0.00477" in same[0]
    # errors 50x the paper's and equal effort: all three kinds, each with its section
    lines = discrepancies(_paper_like_metrics(50.0, asmc_effort=0.9))
    assert len(lines) == 3
    for line, kind in zip(lines, ("limit", "effort", "gains")):
        assert DESIGN_SECTIONS[kind] in line, (kind, line)
    assert "sim1 0.9 against 15.8" in lines[1]
    assert "11 error integral(s)" in lines[2] and "50x" in lines[2]  # the 12th is "*"
    table = table3_text(_paper_like_metrics(50.0, asmc_effort=0.9))
    assert table.count("!") == 11 + 2 and table.count("*") == 1  # the marks the lines explain


def test_reproduce_prints_the_explanations_and_says_it_compiles(tmp_path, capsys, monkeypatch):
    """The lines under Table 3, and on a log (stderr not a terminal) a line per
    run and the compile message when a run takes long."""
    import threading

    import wmr_control.output.progress as progress
    import wmr_control.studies.reproduce as rp

    metrics = _paper_like_metrics(50.0, asmc_effort=0.9)

    class FakeRun:
        wall_time, rhs_calls, settings = 0.1, 10, {}

        def __init__(self, s, c):
            self.metrics = metrics[s][c]

    said = threading.Event()
    real_write = progress._write

    def write(line, stream):
        real_write(line, stream)
        if "compiling" in line:
            said.set()

    def slow_run(scenario, controller, **kwargs):
        if (scenario, controller) == ("sim1", "oasmc"):
            # as a first run compiling its loop: still running when the
            # message's timer fires (waits for the message, not a fixed time)
            assert said.wait(timeout=120), "the compile message never came"
        return FakeRun(scenario, controller)

    monkeypatch.setattr(progress, "_write", write)
    monkeypatch.setattr(rp, "run_scenario", slow_run)
    monkeypatch.setattr(rp, "_render_figures", lambda results, folder: [])
    assert main(["reproduce", "--out", str(tmp_path / "r")]) == 0
    captured = capsys.readouterr()
    out, err = captured.out, captured.err
    assert "Marked entries, and where docs/design.md explains them:" in out
    assert out.count('docs/design.md, "') == 3
    assert "compiling the Simulation I loop with the OASMC to machine code (once per machine" in err
    assert "done in" in err
    for k, run in enumerate(("sim1 oasmc", "sim1 asmc", "sim2 oasmc", "sim2 asmc"), 1):
        assert f"reproduce: {k}/4 {run}" in err
    assert err.count("compiling") == 2  # said once, and done: only the slow run


def test_reproduce_runs_the_chosen_scenario_and_controller(tmp_path, capsys, monkeypatch):
    import wmr_control.studies.reproduce as rp

    metrics = _paper_like_metrics()
    calls = []

    class FakeRun:
        wall_time, rhs_calls, settings = 0.1, 10, {}

        def __init__(self, s, c):
            self.metrics = metrics[s][c]

    def run(scenario, controller, **kwargs):
        calls.append((scenario, controller))
        return FakeRun(scenario, controller)

    monkeypatch.setattr(rp, "run_scenario", run)
    monkeypatch.setattr(rp, "_render_figures", lambda results, folder: [])
    argv = ["reproduce", "--out", str(tmp_path / "r"), "--scenario", "sim2"]
    assert main([*argv, "--controller", "asmc"]) == 0
    assert calls == [("sim2", "asmc")]
    out = capsys.readouterr().out
    assert "sim2 asmc" in out and "sim1" not in out.split("Marked")[0]
    assert "control effort" not in out  # needs both controllers
    assert "1 simulations" in out


def test_derive_urdf_prints_that_robots_equations(capsys, tmp_path):
    from pathlib import Path

    fixture = Path(__file__).parent / "fixtures" / "urdf" / "mast_casters.urdf"
    out = tmp_path / "eom.tex"
    assert main(["derive", "--urdf", str(fixture), "--latex", str(out)]) == 0
    text = capsys.readouterr().out
    assert "m_platform" in text and "Ispin_R" in text  # the description's own symbols
    assert "m_{platform}" in out.read_text()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["derive", "--urdf", "/no/such/robot.urdf"], "not found"),
        (["derive", "--urdf", "x.urdf", "--variant", "payload"], "give one robot"),
    ],
)
def test_derive_urdf_usage_errors_are_one_line(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err


def test_animate_urdf_usage_error_is_one_line_before_any_work(capsys, tmp_path):
    assert (
        main(["animate", "--urdf", str(tmp_path / "none.urdf"), "--out", str(tmp_path / "a.gif")])
        == 2
    )
    err = capsys.readouterr().err.strip()
    assert "--urdf" in err and "not found" in err and "\n" not in err
    assert not (tmp_path / "a.gif").exists()


def test_montecarlo_urdf_usage_error_is_one_line_before_any_work(capsys, tmp_path):
    out = tmp_path / "mc"
    assert main(["montecarlo", "--urdf", str(tmp_path / "no.urdf"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "--urdf" in err and "not found" in err and "\n" not in err
    assert not (out / "manifest.json").exists()
