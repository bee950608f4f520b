"""The slip study as a Monte Carlo over friction and masses (issue 23, item 4):
seeded draws in their ranges, the drawn robot in MuJoCo, the same table
from the same seed whatever the processes, grip against ice, bad input."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from symbolic.robot import paper_robot
from wmr_control.core.signals import METRIC_NAMES
from wmr_control.studies.slip import DRAWS, _scaled_robot, slip_monte_carlo

SHORT = dict(t_final=0.25, sample_time=0.005)


def test_a_scaled_robot_is_what_mujoco_simulates():
    pytest.importorskip("mujoco")
    from wmr_control.physics import mujoco_plant

    nominal = paper_robot()
    drawn = _scaled_robot(nominal, 1.1, 0.8, 1.2)
    assert drawn.platform.mass == pytest.approx(1.1 * nominal.platform.mass)
    assert drawn.platform.inertia[2] == pytest.approx(0.8 * nominal.platform.inertia[2])
    assert drawn.left_wheel.inertia[1] == pytest.approx(1.2 * nominal.left_wheel.inertia[1])
    model = mujoco_plant(drawn).model
    base = model.body("base").id
    # the whole robot's mass in MuJoCo: the drawn platform's (the paper's wheels
    # are massless but for MuJoCo's 1e-6 kg each)
    assert model.body_subtreemass[base] == pytest.approx(1.1 * 6.64, abs=1e-4)
    wheel = model.body("wheel_R").id
    assert max(model.body_inertia[wheel]) == pytest.approx(1.2 * 0.0008, rel=1e-6)


def test_the_table_holds_the_draws_in_their_ranges_and_repeats_from_its_seed():
    pytest.importorskip("mujoco")
    options = dict(samples=2, friction=(1.0, 4.0), spread=0.2, seed=7, **SHORT)
    table = slip_monte_carlo("oasmc", jobs=1, **options)
    assert list(table["sample"]) == [0, 1]
    assert table["friction"].between(1.0, 4.0).all()
    for key in DRAWS[1:]:
        assert table[key].between(0.8, 1.2).all(), key
    assert len(set(table["M_factor"])) == 2  # drawn, not one value
    np.testing.assert_allclose(table["M"], 6.64 * table["M_factor"])
    np.testing.assert_allclose(table["I_w"], 0.0008 * table["I_w_factor"])
    assert (table["status"] == "ok").all() and (table["ideal_status"] == "ok").all()
    for m in METRIC_NAMES:
        np.testing.assert_allclose(table[f"dev_{m}"], table[m] / table[f"ideal_{m}"] - 1)
    # the same seed in two worker processes: the same table, to the bit
    again = slip_monte_carlo("oasmc", jobs=2, **options)
    pd.testing.assert_frame_equal(table, again, check_exact=True)
    other = slip_monte_carlo("oasmc", jobs=1, **{**options, "samples": 1, "seed": 8})
    assert other["friction"][0] != table["friction"][0]


def test_on_a_high_friction_floor_the_runs_keep_table_3_and_on_ice_they_do_not():
    """Half a second of sim1: the start's torques (about 0.5 N m, 6 N at the
    rim of a 0.08 m wheel) ask more than ice gives (0.05 x 25 N): the wheels
    spin and the integrals leave the ideal plant's; at friction 5 they stay
    within 10 % (measured: 1.2 %)."""
    pytest.importorskip("mujoco")
    options = dict(samples=1, spread=0.1, seed=3, t_final=0.5, jobs=1)
    grip = slip_monte_carlo("oasmc", friction=(5.0, 5.0), **options)
    ice = slip_monte_carlo("oasmc", friction=(0.05, 0.05), **options)
    assert grip["friction"][0] == pytest.approx(5.0) and ice["friction"][0] == pytest.approx(0.05)
    assert grip["M_factor"][0] == ice["M_factor"][0]  # the same robot on both floors
    assert bool(grip["within"][0]) and grip["slip_max"][0] < 1e-3
    assert not bool(ice["within"][0]) and ice["slip_max"][0] > 0.5


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(controller="pid"), r"controller = 'pid' is invalid: allowed values"),
        (dict(samples=0), r"samples = 0 is invalid: must be an integer >= 1"),
        (dict(samples=2.5), r"samples = 2.5 is invalid"),
        (dict(friction=(2.0, 1.0)), r"friction = \(2.0, 1.0\) is invalid: .*0 < lo <= hi"),
        (dict(friction=(0.0, 1.0)), r"friction = \(0.0, 1.0\) is invalid"),
        (dict(friction=(0.5, math.inf)), r"friction = \(0.5, inf\) is invalid"),
        (dict(friction=0.5), r"friction = 0.5 is invalid: give \(lo, hi\)"),
        (dict(spread=1.0), r"spread = 1.0 is invalid: must be a number with 0 <= spread < 1"),
        (dict(spread=-0.1), r"spread = -0.1 is invalid"),
        (dict(seed=1.5), r"seed = 1.5 is invalid: must be an integer"),
        (dict(t_final=0.0123), r"t_final = 0.0123 s is invalid: .*whole number of samples"),
    ],
)
def test_bad_input_is_named_before_any_run(kwargs, match):
    with pytest.raises(ValueError, match=match):
        slip_monte_carlo(**{"samples": 1, **kwargs})


# -- wmr-control physics --samples -----------------------------------------------------


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--samples", "0"], "--samples 0: must be an integer >= 1"),
        (["--samples", "2.5"], "--samples 2.5: not an integer"),
        (["--samples", "2", "--friction", "1,2"], "--friction 1,2: with --samples give a range"),
        (["--samples", "2", "--friction", "2:1"], "--friction 2:1: LO must be <= HI"),
        (["--samples", "2", "--friction", "0:1"], "--friction 0: must be a finite number > 0"),
        (["--samples", "2", "--spread", "1"], "--spread 1: must be a number with 0 <= F < 1"),
        (["--samples", "2", "--seed", "-1"], "--seed -1: must be an integer >= 0"),
        (["--seed", "3"], "--seed 3: needs --samples"),
        (["--spread", "0.2"], "--spread 0.2: needs --samples"),
    ],
)
def test_the_monte_carlo_s_usage_errors_are_one_line_before_any_work(
    extra, needle, tmp_path, capsys, monkeypatch
):
    import wmr_control.studies.slip as slip
    from wmr_control.cli.main import main

    def forbidden(*args, **kwargs):
        raise AssertionError("the Monte Carlo ran before the arguments were checked")

    monkeypatch.setattr(slip, "slip_monte_carlo", forbidden)
    out = tmp_path / "out"
    assert main(["physics", *extra, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("wmr-control physics: error: "), err
    assert needle in err, err
    assert not out.exists()


def test_the_command_writes_the_monte_carlo_s_table(tmp_path, capsys):
    pytest.importorskip("mujoco")
    from wmr_control.cli.main import main

    out = tmp_path / "mc"
    argv = ["physics", "--samples", "1", "--friction", "1:3", "--seed", "5", "--controller",
            "oasmc", "--t-final", "0.25", "--jobs", "1", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "montecarlo.csv"]
    written = pd.read_csv(out / "montecarlo.csv")
    direct = slip_monte_carlo("oasmc", 1, friction=(1.0, 3.0), seed=5, t_final=0.25, jobs=1)
    assert list(written["controller"]) == ["oasmc"]
    for column in (*DRAWS, *METRIC_NAMES, *(f"ideal_{m}" for m in METRIC_NAMES)):
        np.testing.assert_allclose(written[column], direct[column], rtol=1e-12, err_msg=column)
    assert "1/1 runs completed" in capsys.readouterr().out
