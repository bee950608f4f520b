"""``wmr-control physics``: the slip study's usage errors (one line, exit 2,
before any work), its result folder, and what it reports."""

from __future__ import annotations

import json
import math
import sys

import pandas as pd
import pytest

from wmr_control.cli.main import main
from wmr_control.core.signals import METRIC_NAMES


@pytest.fixture
def no_work(monkeypatch):
    """Fail the test if the study starts: every usage error comes first."""
    import wmr_control.studies.slip as slip

    def forbidden(*args, **kwargs):
        raise AssertionError("the study ran before the arguments were checked")

    monkeypatch.setattr(slip, "slip_study", forbidden)


def _one_line_error(argv, capsys, *needles):
    assert main(argv) == 2, argv
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith("wmr-control physics: error: "), err
    for needle in needles:
        assert needle in err, (needle, err)


@pytest.mark.parametrize(
    "extra, needles",
    [
        (["--friction", "1,abc"], ["--friction abc: not a number"]),
        (["--friction", "1,0"], ["--friction 0: must be a finite number > 0 (-)"]),
        (["--friction", "-0.5"], ["--friction -0.5: must be a finite number > 0"]),
        (["--friction", "inf"], ["--friction inf: must be a finite number > 0"]),
        (["--friction", "1,1.0"], ["--friction 1,1.0: a value is repeated"]),
        (["--friction", " , "], ["give at least one friction coefficient"]),
        (["--controller", "oasmc,pid"], ["--controller 'oasmc,pid'", "oasmc, asmc"]),
        (["--scenario", "sim3"], ["--scenario sim3: allowed names are sim1, sim2"]),
        (["--t-final", "0"], ["--t-final 0: must be a finite number > 0 (s)"]),
        (["--t-final", "1.0001"], ["not a whole number of samples of --sample-time 0.005 s"]),
        (["--timestep", "0.003"], ["--timestep 0.003:", "<= 0.002 (s)"]),
        (["--jobs", "0"], ["--jobs 0: must be a positive integer"]),
        (["--urdf", "/nonexistent/robot.urdf"], ["--urdf /nonexistent/robot.urdf"]),
    ],
)
def test_usage_errors_are_one_line_before_any_work(extra, needles, tmp_path, capsys, no_work):
    out = tmp_path / "out"
    _one_line_error(["physics", *extra, "--out", str(out)], capsys, *needles)
    assert not out.exists()


def test_an_output_folder_that_cannot_be_made_is_refused_first(tmp_path, capsys, no_work):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    _one_line_error(["physics", "--out", str(blocker / "out")], capsys, "--out")


def test_without_mujoco_the_error_names_the_extra(tmp_path, capsys, monkeypatch, no_work):
    monkeypatch.setitem(sys.modules, "mujoco", None)  # "import mujoco" fails
    _one_line_error(
        ["physics", "--out", str(tmp_path / "out")], capsys, 'pip install "wmr-control[physics]"'
    )
    assert not (tmp_path / "out").exists()


def test_lowest_friction_is_the_lowest_from_which_on_all_hold():
    from wmr_control.studies.slip import IDEAL, lowest_frictions

    def row(friction, scale, status="ok"):
        plant = IDEAL if friction == math.inf else "mujoco"
        values = dict.fromkeys(METRIC_NAMES, 1.0)
        values["int_tauR_sq"] = scale
        return dict(controller="oasmc", plant=plant, friction=friction, status=status, **values)

    # Within 10 % at 1 and 0.5, not at 0.2 (+30 %), within again at 0.1 by
    # chance: the grip it needs is 0.5, not 0.1.
    rows = [row(math.inf, 1.0), row(1.0, 1.02), row(0.5, 0.93), row(0.2, 1.3), row(0.1, 1.05)]
    got = lowest_frictions(pd.DataFrame(rows)).iloc[0]
    assert got["lowest_friction"] == 0.5 and got["frictions_within"] == "1;0.5;0.1"
    assert got["worst_dev"] == pytest.approx(0.07) and got["worst_metric"] == "int_tauR_sq"
    # A failed run is never within, whatever its numbers; nothing holds: NaN.
    rows = [row(math.inf, 1.0), row(1.0, 1.0, status="failed: t = 3 s"), row(0.5, 1.0)]
    got = lowest_frictions(pd.DataFrame(rows)).iloc[0]
    assert math.isnan(got["lowest_friction"]) and got["frictions_within"] == "0.5"


def test_the_study_checks_its_arguments_by_name():
    from wmr_control.studies.slip import slip_study

    with pytest.raises(ValueError, match=r"friction = 0.0 is invalid: must be a finite number > 0"):
        slip_study(frictions=[1.0, 0.0])
    with pytest.raises(ValueError, match=r"frictions = \[1.0, 1.0\]: a value is repeated"):
        slip_study(frictions=[1.0, 1.0])
    with pytest.raises(ValueError, match=r"controllers = \['pid'\] is invalid"):
        slip_study(controllers=["pid"])
    with pytest.raises(ValueError, match=r"t_final = 0.0021 s is invalid: .* samples of 0.005"):
        slip_study(t_final=0.0021)


def test_a_short_study_writes_its_folder_and_finds_the_grip(tmp_path, capsys):
    pytest.importorskip("mujoco")
    out = tmp_path / "out"
    argv = ["physics", "--controller", "oasmc", "--friction", "1,0.05", "--t-final", "0.3"]
    assert main([*argv, "--jobs", "1", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "Lowest friction keeping every Table 3 entry within 10 %" in printed
    names = {p.name for p in out.iterdir()}
    pngs = {"slip_path.png", "slip_slip.png", "slip_torques.png"}
    assert {"slip.csv", "lowest_friction.csv", "manifest.json", *pngs} <= names
    manifest = json.loads((out / "manifest.json").read_text())
    assert set(manifest["files"]) >= {"slip.csv", *pngs}
    table = pd.read_csv(out / "slip.csv").set_index("friction")
    assert list(table["plant"]) == ["ideal", "mujoco", "mujoco"]
    assert (table["status"] == "ok").all()
    # On a dry floor the wheels keep their grip (the soft contact's creep,
    # under 1 cm/s) and Table 3 is the ideal plant's within 10 % (measured:
    # 1.2 % at most over the first second); on ice (0.05 x 25 N against the
    # 0.7 N m / 0.08 m the path's start asks) the wheels spin.
    dry, ice = table.loc[1.0], table.loc[0.05]
    assert dry["slip_max"] < 0.01 and dry["normal_min"] > 10.0
    for m in METRIC_NAMES:
        assert abs(dry[f"dev_{m}"]) < 0.10, m
    assert ice["slip_max"] > 1.0 and not ice["within"]
    lowest = pd.read_csv(out / "lowest_friction.csv").iloc[0]
    assert lowest["controller"] == "oasmc" and lowest["lowest_friction"] == 1.0


@pytest.mark.slow
def test_the_full_study_finds_the_grip_each_controller_needs(tmp_path, capsys):
    pytest.importorskip("mujoco")
    out = tmp_path / "out"
    assert main(["physics", "--friction", "3,1.5,1,0.5", "--jobs", "2", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    table = pd.read_csv(out / "slip.csv")
    lowest = pd.read_csv(out / "lowest_friction.csv").set_index("controller")["lowest_friction"]
    # Over sim1's 20 s (measured): the OASMC keeps Table 3 within 10 % down
    # to friction 1.5 (its tau_R integral +7.1 %), at 1 its wheel slips and
    # lifts at sim1's braking (+50 %); the ASMC's switching torques need 3
    # (+4.1 %; at 1.5 they are +209 %).
    assert lowest.to_dict() == {"oasmc": 1.5, "asmc": 3.0}
    dry = table[(table["friction"] == 1.0) & (table["controller"] == "oasmc")].iloc[0]
    assert dry["status"] == "ok" and dry["dev_int_tauR_sq"] > 0.2 and dry["normal_min"] < 1.0
    # At 0.5 the wheels spin up without bound until MuJoCo's state blows up:
    # a failed row naming the time and the signal, not an exception.
    for _, row in table[table["friction"] == 0.5].iterrows():
        assert row["status"].startswith("failed: ") and "t = " in row["status"], row["status"]
        assert 0 < row["t_stop"] < 20
    assert "Lowest friction keeping every Table 3 entry within 10 %" in printed
