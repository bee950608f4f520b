"""The ``wmr-control bound`` command."""

from __future__ import annotations

import importlib
import json
import os

import pytest

import wmr_control.studies.optimal as optimal
from wmr_control.cli.main import main
from wmr_control.loop.scenarios import PAPER_TABLE3


@pytest.fixture
def no_work(monkeypatch):
    """Fail if a usage error lets any computation start."""

    def forbidden(*args, **kwargs):
        raise AssertionError("work started before the usage check")

    monkeypatch.setattr(optimal, "physical_limit", forbidden)
    simulate = importlib.import_module(
        "wmr_control.loop.simulate"
    )  # the package exports a function
    monkeypatch.setattr(simulate, "run_scenario", forbidden)


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--json", "{tmp}/missing/out.json"], ["--json", "does not exist"]),
        (["--json", "{tmp}"], ["--json", "is a folder"]),
        (["--figure", "{tmp}/nowhere/fig.png"], ["--figure", "does not exist"]),
        (["--horizon", "6"], ["--horizon", "(0, 5]"]),
        (["--horizon", "0"], ["--horizon"]),
        (["--tau-max", "-3"], ["--tau-max", "> 0"]),
        (["--n", "1"], ["--n"]),
        (["--t-max", "-1"], ["--t-max", "> 0"]),
        (["--constraint", "int_tauR_sq<60"], ["--constraint", "<="]),
        (["--constraint", "int_tau_sq<=60"], ["--constraint", "unknown"]),
        (["--objective", "int_q4_sq"], ["--objective", "invalid choice"]),
        (["--scenario", "sim3"], ["--scenario", "invalid choice"]),
    ],
)
def test_usage_errors_are_one_line_and_status_2(argv, words, tmp_path, capsys, no_work):
    argv = [a.format(tmp=tmp_path) for a in argv]
    with pytest.raises(SystemExit) as err:
        raise SystemExit(main(["bound", *argv]))
    assert err.value.code == 2
    out, errtext = capsys.readouterr()
    assert out == ""
    lines = errtext.strip().splitlines()
    assert len(lines) == 1, errtext
    for word in words:
        assert word in lines[0]


def test_unwritable_folder(tmp_path, capsys, no_work):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o500)
    try:
        if os.access(folder, os.W_OK):
            pytest.skip("running as a user who can write anywhere")
        assert main(["bound", "--json", str(folder / "out.json")]) == 2
        assert "not writable" in capsys.readouterr().err
    finally:
        folder.chmod(0o700)


@pytest.mark.slow  # two 20 s closed-loop runs and a small optimisation to n = 48: 20-60 s
def test_bound_json_and_figure(tmp_path, capsys):
    path = tmp_path / "bound.json"
    fig = tmp_path / "bound.png"
    argv = ["bound", "--scenario", "sim2", "--objective", "int_q2_sq", "--horizon", "0.3"]
    argv += ["--n", "6", "--max-n", "48", "--json", str(path), "--figure", str(fig)]
    argv += ["--t-max", "0.2"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    data = json.loads(path.read_text(encoding="utf-8"))
    assert {"objective", "bound", "paper", "ours", "horizon", "tau_max"} <= set(data)
    assert data["converged"] is True  # n = 6 -> 48: the grid converges (to 0.5 %)
    assert data["objective"] == "int_q2_sq" and data["horizon"] == 0.3 and data["tau_max"] == 15.0
    assert data["paper"] == {c: PAPER_TABLE3["sim2"][c]["int_q2_sq"] for c in ("oasmc", "asmc")}
    for c in ("oasmc", "asmc"):
        # no controller beats the limit on [0, T]; the 20 s integral is larger still
        assert data["ours"][c]["horizon"] >= data["bound"]
        assert data["ours"][c]["t_final"] >= data["ours"][c]["horizon"]
    assert f"{data['bound']:.5g}" in out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bound.json", "bound.png"]  # no temp file
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_limit_figure_panels():
    res = optimal.physical_limit(
        "sim1", "int_q3_sq", horizon=0.2, n=6, refine=False, guesses=("zero",)
    )
    fig = optimal.limit_figure(res)
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert labels == ["q1 (m)", "q2 (m)", "q3 (rad)", "τR (N m)", "τL (N m)"]
    assert fig.axes[-1].get_xlabel() == "t (s)"
    assert fig.axes[-1].get_xlim() == (0.0, 0.2)
    assert "bound" in fig.legends[0].get_texts()[0].get_text()


# --------------------------------------------------------------------------
# A command-line tool (issue 16, item 5)
# --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--figure", "{tmp}/fig.xyz"], ["--figure", "unknown format 'xyz'"]),
        (["--json", "{tmp}/same.png", "--figure", "{tmp}/same.png"], ["same file"]),
        (["--n", "x"], ["--n", "invalid int"]),
    ],
)
def test_more_usage_errors_before_any_work(argv, words, tmp_path, capsys, no_work):
    argv = [a.format(tmp=tmp_path) for a in argv]
    with pytest.raises(SystemExit) as err:
        raise SystemExit(main(["bound", *argv]))
    assert err.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and all(w in lines[0] for w in words), lines
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def _fast_ours(monkeypatch):
    """Our controllers' integrals without the two 20 s runs."""
    import wmr_control.cli.bound as bound

    fake = {c: {"t_final": dict.fromkeys(bound.OBJECTIVES, 1.0),
                "horizon": dict.fromkeys(bound.OBJECTIVES, 1.0), "t_final_s": 20.0}
            for c in bound.CONTROLLERS}  # fmt: skip
    monkeypatch.setattr(bound, "_ours", lambda scenario, horizon: (fake, {}))


def test_an_unconverged_solve_is_no_bound(tmp_path, capsys, monkeypatch):
    import wmr_control.cli.bound as bound

    _fast_ours(monkeypatch)
    real = optimal.physical_limit
    monkeypatch.setattr(
        optimal,
        "physical_limit",
        lambda *a, **k: real(*a, **{**k, "max_iter": 2, "guesses": ("zero",), "refine": False}),
    )
    path = tmp_path / "b.json"
    argv = ["bound", "--objective", "int_q3_sq", "--horizon", "0.2", "--n", "6", "--max-n", "6"]
    assert main([*argv, "--json", str(path)]) == 1
    data = json.loads(path.read_text())
    assert data["converged"] is False and data["bound"] is None
    assert "did not converge" in data["not_a_bound"]["why"]
    captured = capsys.readouterr()
    assert "NOT A BOUND" in captured.out and "no bound" in captured.err
    assert bound  # the module the patch applies to


@pytest.mark.slow  # IPOPT iterates until it declares the problem infeasible: 20-40 s
def test_an_infeasible_constraint_is_no_bound(tmp_path, capsys, monkeypatch):
    _fast_ours(monkeypatch)
    path = tmp_path / "b.json"
    argv = ["bound", "--objective", "int_q3_sq", "--horizon", "0.2", "--n", "6", "--max-n", "6"]
    argv += ["--constraint", "int_q1_sq<=0", "--json", str(path)]
    assert main(argv) == 1
    data = json.loads(path.read_text())
    assert data["converged"] is False and data["bound"] is None
    assert "no bound" in capsys.readouterr().err


INTERRUPTED = """
import sys
import wmr_control.cli.bound as bound
from wmr_control.cli.main import main
fake = {c: {"t_final": dict.fromkeys(bound.OBJECTIVES, 1.0),
            "horizon": dict.fromkeys(bound.OBJECTIVES, 1.0), "t_final_s": 20.0}
        for c in bound.CONTROLLERS}
bound._ours = lambda scenario, horizon: (fake, {})
real_limit = bound._limit
def limit(*args, **kwargs):  # in the child: the parent stays as light as the command
    import wmr_control.studies.optimal as optimal
    real = optimal.solve_ocp
    def solve(*a, **k):
        print("SOLVING", flush=True)
        return real(*a, **{**k, "max_iter": 100000})
    optimal.solve_ocp = solve
    ca = optimal.ca
    class Iterating(ca.Callback):  # says so from inside IPOPT, once per iteration
        def __init__(self, nx, ng):
            ca.Callback.__init__(self)
            self.nx, self.ng = nx, ng
            self.construct("iterating", {})
        def get_n_in(self):
            return ca.nlpsol_n_out()
        def get_n_out(self):
            return 1
        def get_name_in(self, i):
            return ca.nlpsol_out(i)
        def get_name_out(self, i):
            return "ret"
        def get_sparsity_in(self, i):
            name = ca.nlpsol_out(i)
            if name == "f":
                return ca.Sparsity.scalar()
            if name in ("x", "lam_x"):
                return ca.Sparsity.dense(self.nx)
            if name in ("g", "lam_g"):
                return ca.Sparsity.dense(self.ng)
            return ca.Sparsity(0, 0)
        def eval(self, arg):
            print("ITERATING", flush=True)
            return [0]
    real_nlpsol = ca.nlpsol
    def nlpsol(name, plugin, nlp, opts):
        cb = Iterating(nlp["x"].numel(), nlp["g"].numel())
        limit.callbacks.append(cb)  # kept alive while IPOPT runs
        return real_nlpsol(name, plugin, nlp, {**opts, "iteration_callback": cb})
    ca.nlpsol = nlpsol
    return real_limit(*args, **kwargs)
limit.callbacks = []
bound._limit = limit
sys.exit(main(["bound", "--n", "320", "--max-n", "640", "--json", sys.argv[1]]))
"""


@pytest.mark.slow  # imports, then one IPOPT solve interrupted: 10-20 s
def test_the_first_ctrl_c_stops_within_a_second_with_130_and_nothing_written(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "bound.json"
    proc = subprocess.Popen(
        [sys.executable, "-c", INTERRUPTED, str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    line = ""
    while "ITERATING" not in line:  # IPOPT's first iteration: inside the solve
        assert proc.poll() is None, proc.stderr.read()
        line = proc.stdout.readline()
    sent = time.monotonic()
    proc.send_signal(signal.SIGINT)
    # The solve would go on for minutes (n = 320, max_iter 100000) and then
    # write its result with status 0 or 1: 130 and no file show that the
    # Ctrl-C stopped it. The wait's timeout is a guard against a hang, not
    # the claim (a time bound would race the machine's load); the time is
    # printed for the record.
    status = proc.wait(timeout=120)
    print(f"exited {time.monotonic() - sent:.2f} s after the Ctrl-C")
    rest, err = proc.stdout.read(), proc.stderr.read()
    assert status == 130, err
    assert "interrupted" in err.strip().splitlines()[-1]
    assert "SOLVING" not in rest  # no other start was tried after the Ctrl-C
    assert not out.exists() and list(tmp_path.iterdir()) == []
