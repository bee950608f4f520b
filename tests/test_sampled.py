"""The sampled-data loop: convergence to the continuous loop as Ts -> 0,
the hold and the delay, sensors in the loop, the solver inside a sample,
and argument errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmr_control.loop.sampled import SampledLoop, sampled_loop, simulate_sampled


def _continuous(controller, t_final):
    from wmr_control.loop.simulate import run_scenario

    return run_scenario("sim1", controller, t_final=t_final, rtol=1e-10, atol=1e-12).metrics


def _errors(controller, t_final, sample_times):
    ref = _continuous(controller, t_final)
    out = []
    for ts in sample_times:
        m = sampled_loop("sim1", controller=controller, sample_time=ts).simulate(t_final).metrics
        out.append(max(abs(m[k] - ref[k]) / abs(ref[k]) for k in ref))
    return np.array(out)


def _order(sample_times, errors) -> float:
    """Least-squares slope of log(error) against log(Ts)."""
    return float(np.polyfit(np.log(sample_times), np.log(errors), 1)[0])


def test_metrics_converge_to_the_continuous_loop_first_order():
    ts = np.array([0.008, 0.004, 0.002])
    err = _errors("asmc", 3.0, ts)
    assert np.all(np.diff(err) < 0)
    assert 0.7 < _order(ts, err) < 1.5
    assert err[-1] < 0.02


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["oasmc", "asmc"])
def test_sim1_metrics_converge_to_the_continuous_loop_20s(controller):
    ts = np.array([0.004, 0.002, 0.001])
    err = _errors(controller, 20.0, ts)
    assert np.all(np.diff(err) < 0)
    order = _order(ts, err)
    assert 0.7 < order < 1.5, (order, err)
    assert err[-1] < 0.005


def test_outputs_are_held_and_the_delay_shifts_them_one_sample():
    loop0 = sampled_loop("sim1", controller="asmc", sample_time=0.01)
    loop1 = sampled_loop("sim1", controller="asmc", sample_time=0.01, delay=1)
    assert loop0.discrete.dt == 0.01 and loop0.discrete.isdtime(strict=True)
    r0, r1 = loop0.simulate(1.0), loop1.simulate(1.0)
    np.testing.assert_array_equal(r0["tau_R_cmd"], r0["ctrl_tau_R_cmd"])
    assert r1["tau_R_cmd"][0] == 0.0 and r1["tau_L_cmd"][0] == 0.0
    np.testing.assert_array_equal(r1["tau_R_cmd"][1:], r1["ctrl_tau_R_cmd"][:-1])
    # The applied torque is the saturated held command.
    np.testing.assert_allclose(r0["tau_R"], np.clip(r0["tau_R_cmd"], -15, 15))
    assert r1.metrics["int_q1_sq"] != r0.metrics["int_q1_sq"]
    assert r0.settings["sample_time"] == 0.01 and r1.settings["delay"] == 1


def test_rk4_inside_a_sample_agrees_with_an_adaptive_solver():
    loop = sampled_loop("sim1", controller="oasmc", sample_time=0.01)
    a = loop.simulate(2.0).metrics
    b = loop.simulate(2.0, method="RK45", rtol=1e-10, atol=1e-12).metrics
    for k in a:
        assert a[k] == pytest.approx(b[k], rel=1e-6)


def test_switching_times_inside_a_sample_split_it():
    loop = sampled_loop("sim1", controller="asmc", sample_time=0.003)
    assert loop.continuous.switching_times(20.0) == [5.0, 8.0]
    res = simulate_sampled(loop, 5.4)
    assert res.time[-1] == pytest.approx(5.4) and np.isfinite(res.metrics["int_q1_sq"])


def test_a_whole_initial_state_is_accepted():
    from wmr_control.loop.scenarios import SCENARIOS

    loop = sampled_loop("sim1", controller="asmc", sample_time=0.01)
    plant = SCENARIOS["sim1"].plant_state
    x0 = loop.initial_state(plant)
    assert len(x0) == len(loop.continuous.state_labels)
    a, b = loop.simulate(0.5, plant), loop.simulate(0.5, x0)
    np.testing.assert_array_equal(a["x"], b["x"])
    assert a.metrics == b.metrics


def test_encoders_in_the_loop():
    from wmr_control.blocks.sensors import Sensors

    loop = sampled_loop(
        "sim1", controller="oasmc", sample_time=0.005, sensors=Sensors(encoder_counts=1024)
    )
    res = loop.simulate(1.0)
    assert np.abs(res["meas_v"] - res["v"]).max() > 0
    assert np.abs(res["meas_v"][1:] - res["v"][1:]).max() < 1.0
    assert all(math.isfinite(v) for v in res.metrics.values())
    assert res.settings["sensors"]["encoder_counts"] == 1024


def test_argument_errors_name_the_argument():
    with pytest.raises(ValueError, match=r"delay = 2 is invalid: allowed values are \(0, 1\)"):
        sampled_loop("sim1", sample_time=0.01, delay=2)
    with pytest.raises(ValueError, match="implementation = 'java' is invalid"):
        sampled_loop("sim1", sample_time=0.01, implementation="java")
    with pytest.raises(ValueError, match=r"sample_time = -0.1 is invalid: must be a finite"):
        sampled_loop("sim1", sample_time=-0.1)
    with pytest.raises(ValueError, match=r"controller = 'lqr' is invalid"):
        sampled_loop("sim1", controller="lqr", sample_time=0.01)
    with pytest.raises(ValueError, match=r"unknown parameter 'kin_phy' for the sampled loop"):
        sampled_loop("sim1", sample_time=0.01, params={"kin_phy": 0.1})
    with pytest.raises(ValueError, match=r"kin_phi = -0.1 is invalid"):
        sampled_loop("sim1", sample_time=0.01, params={"kin_phi": -0.1})
    with pytest.raises(TypeError, match="sensors must be a Sensors"):
        sampled_loop("sim1", sample_time=0.01, sensors="ideal")
    loop = sampled_loop("sim1", controller="asmc", sample_time=0.03)
    assert isinstance(loop, SampledLoop)
    with pytest.raises(ValueError, match="t_final = 1.0 is invalid: must be a whole number"):
        loop.simulate(1.0)
    with pytest.raises(ValueError, match="plant_state: need 5 finite values"):
        loop.simulate(0.3, [0.0, 0.0])


def test_a_parameter_reaches_the_discrete_controller_and_the_plant():
    base = sampled_loop("sim1", controller="asmc", sample_time=0.01).simulate(0.5).metrics
    slow = sampled_loop(
        "sim1", controller="asmc", sample_time=0.01, params={"asmc_k": 4.0, "plant_M": 7.0}
    )
    assert slow.params["asmc_k"] == 4.0 and slow.params["plant_M"] == 7.0
    assert slow.simulate(0.5).metrics["int_tauR_sq"] != base["int_tauR_sq"]


# -- the command line ----------------------------------------------------------------------


@pytest.mark.parametrize(
    "args, message",
    [
        (["--controller", "foo"], "--controller foo: allowed names are oasmc, asmc"),
        (["--controller", "oasmc,oasmc"], "each once"),
        (["--rates", "0,100"], "--rates 0: must be > 0 (Hz)"),
        (["--rates", "fast"], "--rates fast: not a number"),
        (["--rates", "0.33"], "not a whole number of samples at 0.33 Hz"),
        (["--rates", "50,50"], "a rate is repeated"),
        (["--encoder", "0"], "--encoder 0: must be a positive integer"),
        (["--encoder", "many"], "--encoder many: must be a positive integer"),
        (["--delay", "2"], "--delay 2: allowed values are 0, 1"),
        (["--implementation", "java"], "--implementation java: allowed values are python, c"),
        (["--t-final", "-1"], "--t-final -1: must be > 0"),
        (["--jobs", "0"], "--jobs 0: must be a positive integer"),
        (["--scenario", "sim9"], "--scenario sim9: allowed names are sim1, sim2"),
    ],
)
def test_sampled_usage_errors_are_one_line_exit_2_before_any_work(args, message, cli, tmp_path):
    out = tmp_path / "study"
    status, stdout, stderr = cli(["sampled", *args, "--out", str(out)])
    assert status == 2
    assert stderr.strip().count("\n") == 0 and message in stderr
    assert not out.exists() and stdout == ""


def test_sampled_refuses_an_unwritable_out(cli, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    status, _, stderr = cli(["sampled", "--out", str(blocker / "sub")])
    assert status == 2 and stderr.count("\n") == 1 and "--out" in stderr


def test_sampled_command_writes_the_study(cli, tmp_path):
    import pandas as pd

    from wmr_control.core.atomic import read_results

    out = tmp_path / "study"
    argv = ["sampled", "--controller", "asmc", "--rates", "50,100", "--encoder", "ideal,4096"]
    argv += ["--t-final", "1", "--jobs", "1", "--out", str(out)]
    status, stdout, _ = cli(argv)
    assert status == 0, stdout
    manifest = read_results(out)
    assert set(manifest["files"]) == {
        "rates.csv",
        "minimum_rates.csv",
        "rates_metrics.png",
        "rates_torques.png",
    }
    table = pd.read_csv(out / "rates.csv")
    assert len(table) == 1 + 2 * 2
    assert set(table["encoder"].astype(str)) == {"continuous", "ideal", "4096"}
    assert (table["status"] == "ok").all()
    ideal = table[table["encoder"] == "ideal"].sort_values("rate_hz")
    # Faster sampling with ideal sensors is closer to the continuous loop.
    assert ideal["dev_int_tauR_sq"].abs().iloc[1] < ideal["dev_int_tauR_sq"].abs().iloc[0]
    minimum = pd.read_csv(out / "minimum_rates.csv")
    assert set(minimum.columns) >= {"controller", "encoder", "min_rate_hz", "rates_within"}
    assert "Lowest rate" in stdout


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["oasmc", "asmc"])
def test_compiled_sampled_loop_equals_python(controller):
    loop = sampled_loop("sim1", controller=controller, sample_time=0.01, delay=1)
    a, b = loop.simulate(2.0), loop.simulate(2.0, compiled=True)
    assert b.settings["implementation"] == "compiled"
    for key in a.metrics:
        assert b.metrics[key] == pytest.approx(a.metrics[key], rel=1e-9)
    for name in ("x", "y", "tau_R_cmd", "ctrl_tau_R_cmd", "controller_kin_K1"):
        np.testing.assert_allclose(b[name], a[name], rtol=1e-9, atol=1e-12)


def test_compiled_loop_refuses_what_it_cannot_run():

    loop = sampled_loop("sim1", sample_time=0.01)
    with pytest.raises(ValueError, match="method = 'LSODA' is invalid for a sampled loop"):
        loop.simulate(0.1, method="LSODA", compiled=True)
    from wmr_control.engine.ccode import c_compiler

    if c_compiler() is not None:
        loop = sampled_loop("sim1", controller="asmc", sample_time=0.01, implementation="c")
        with pytest.raises(ValueError, match="implementation = 'c' is invalid with compiled"):
            loop.simulate(0.1, compiled=True)
