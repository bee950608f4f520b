"""The sampled-data loop in the batch engine, Monte Carlo and the command
line: the batch runs equal single simulations, the sample time is a
parameter like any other, robots of your own are sensed with their own
wheels, and what the batch engine cannot run is refused before any work."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from wmr_control.blocks.metrics import METRIC_NAMES
from wmr_control.blocks.sensors import Sensors
from wmr_control.loop.closed_loop import closed_loop, initial_state
from wmr_control.loop.scenarios import SCENARIOS
from wmr_control.studies.batch import run_batch
from wmr_control.studies.montecarlo import monte_carlo, named

PLANT = SCENARIOS["sim1"].plant_state
FIXTURES = Path(__file__).parent / "fixtures" / "urdf"


@pytest.mark.parametrize(
    "controller, encoder, delay", [("oasmc", None, 0), ("asmc", 1024, 1), ("oasmc", 1024, 0)]
)
def test_batch_runs_equal_single_simulations(controller, encoder, delay):
    sensors = None if encoder is None else Sensors(encoder_counts=encoder)
    loop = closed_loop("sim1", controller=controller, sample_time=0.01, sensors=sensors,
                       delay=delay)  # fmt: skip
    runs = [{}, {"plant_M": 7.5, "plant_I": 0.07}, {"sample_time": 0.005}, {"kin_phi": 0.5}]
    x0 = [initial_state(loop, PLANT, o) for o in runs]
    res = run_batch(loop, np.array(x0), runs, t_final=1.0)
    assert list(res.status) == [0] * len(runs) and res.messages == ["ok"] * len(runs)
    assert res.state_labels == loop.state_labels
    for row, over in zip(res.metrics, runs):
        alone = loop.simulate(1.0, params=over, compiled=False).metrics
        # the Python loop (ct.nlsys controller, generated continuous part)
        # and the batch's machine code: the same programs, the same RK4
        np.testing.assert_allclose(row, [alone[m] for m in METRIC_NAMES], rtol=1e-9)
    # the sample time matters: a different Ts gives different integrals
    assert abs(res.metrics[2, 0] / res.metrics[0, 0] - 1) > 1e-4


SENSOR_MODELS = {
    "odometry": Sensors(encoder_counts=1024, pose="odometry"),
    "odometry_gyro": Sensors(
        encoder_counts=512, pose="odometry_gyro", yaw_rate="gyro", gyro_noise=0.01,
        gyro_bias=0.02, seed=3,
    ),
    "gyro_only": Sensors(gyro_noise=0.005, yaw_rate="gyro", seed=1),
    "window": Sensors(encoder_counts=1024, velocity_window=4),
}  # fmt: skip


@pytest.mark.parametrize("model", sorted(SENSOR_MODELS))
def test_every_sensor_model_runs_as_machine_code_and_in_the_batch(model):
    # One definition of the sensor equations (blocks.sensors.sensors_spec): the
    # Python block runs it as Python, the compiled loop as machine code, with
    # the same gyro numbers (a function of the seed and the sample index).
    # The controller starts from the first measurement in all three.
    sensors = SENSOR_MODELS[model]
    loop = closed_loop("sim1", controller="oasmc", sample_time=0.01, sensors=sensors)
    python = loop.simulate(1.0)
    machine = loop.simulate(1.0, compiled=True)
    for name in ("meas_x", "meas_psi", "meas_v", "meas_psidot", "tau_R_cmd"):
        np.testing.assert_allclose(machine[name], python[name], rtol=1e-9, atol=1e-12)
    batch = run_batch(loop, initial_state(loop, PLANT), [{}], t_final=1.0)
    np.testing.assert_allclose(
        batch.metrics[0], [python.metrics[m] for m in METRIC_NAMES], rtol=1e-9
    )
    # the model is in the loop: the measurements are not the truth
    assert np.abs(python["meas_psidot"] - python["psidot"]).max() > 1e-4


def test_monte_carlo_with_a_noisy_gyro_and_odometry():
    sensors = SENSOR_MODELS["odometry_gyro"]
    table = monte_carlo("sim1", "asmc", 4, t_final=1.0, seed=2, sample_time=0.01,
                        sensors=sensors)  # fmt: skip
    assert (table["status"] == "ok").all()
    loop = closed_loop("sim1", controller="asmc", sample_time=0.01, sensors=sensors)
    row = table.iloc[1]
    over = {k: float(row[k]) for k in ("plant_M", "plant_I", "plant_I_w")}
    alone = loop.simulate(1.0, params=over).metrics
    for m in METRIC_NAMES:
        assert row[m] == pytest.approx(alone[m], rel=1e-9)


def test_a_last_sample_cut_at_t_final_is_bracketed_by_whole_samples():
    # Ts = 3 ms does not divide 1 s: the plant runs on from the last sample
    # (0.999 s) to 1 s with the last torques held. Every Table 3 integrand is a
    # square, so the integrals at 1 s lie between those at 0.999 s and 1.002 s.
    loop = closed_loop("sim1", controller="asmc", sample_time=0.003)
    res = run_batch(loop, initial_state(loop, PLANT), [{}], t_final=1.0)
    assert res.status[0] == 0 and res.t_stop[0] == 1.0
    before, after = loop.simulate(0.999).metrics, loop.simulate(1.002).metrics
    for j, m in enumerate(METRIC_NAMES):
        assert before[m] < res.metrics[0, j] < after[m]


def test_monte_carlo_samples_the_sample_time_and_matches_single_runs():
    choices = np.array([0.005, 0.01, 0.02])

    def pick(rng, n):
        return choices[rng.integers(0, len(choices), n)]

    kwargs = dict(
        t_final=1.0,
        seed=4,
        sample_time=0.01,
        distributions={"sample_time": named("ts-choice", pick)},
    )
    table = monte_carlo("sim1", "oasmc", 6, **kwargs)
    assert (table["status"] == "ok").all() and set(table["sample_time"]) <= set(choices)
    assert table["plant_M"].between(6.64 * 0.75, 6.64 * 1.25).all()
    again = monte_carlo("sim1", "oasmc", 6, chunk_size=4, **kwargs)
    pd.testing.assert_frame_equal(table, again)
    loop = closed_loop("sim1", controller="oasmc", sample_time=0.01)
    for _, row in table.iloc[:3].iterrows():
        over = {k: float(row[k]) for k in ("plant_M", "plant_I", "plant_I_w", "sample_time")}
        alone = loop.simulate(1.0, params=over).metrics
        for m in METRIC_NAMES:
            assert row[m] == pytest.approx(alone[m], rel=1e-9)


def test_monte_carlo_log_uniform_sample_time_with_encoders():
    table = monte_carlo(
        "sim1",
        "asmc",
        8,
        t_final=0.5,
        seed=1,
        spread={},
        sample_time=0.005,
        sensors=Sensors(encoder_counts=1024),
        distributions={"sample_time": ("loguniform", 0.002, 0.02)},
    )
    assert (table["status"] == "ok").all()
    assert table["sample_time"].between(0.002, 0.02).all() and table["sample_time"].nunique() == 8
    assert np.isfinite(table[list(METRIC_NAMES)].to_numpy()).all()


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"method": "LSODA"}, r"method = 'LSODA' is invalid for a sampled loop"),
        ({"params": {"kin_phy": 0.1}}, r"unknown parameter 'kin_phy'.*did you mean 'kin_phi'"),
        ({"distributions": {"sample_time": ("uniform", -0.01, 0.01)}}, r"sample_time = -0"),
        ({"distributions": {"sample_time": ("loguniform", 0.0, 0.01)}}, r"needs 0 < low < high"),
    ],
)
def test_monte_carlo_refuses_before_any_run(kwargs, message):
    kw = {"sample_time": 0.01, "t_final": 0.2, **kwargs}
    with pytest.raises(ValueError, match=message):
        monte_carlo("sim1", "asmc", 3, seed=0, **kw)


def test_batch_refuses_bad_runs_naming_them():
    loop = closed_loop("sim1", controller="oasmc", sample_time=0.01)
    x0 = initial_state(loop, PLANT)
    with pytest.raises(ValueError, match=r"kin_saturation.*differs from the option"):
        run_batch(loop, x0, [{"kin_saturation": "linear"}], t_final=0.1)
    with pytest.raises(ValueError, match=r"sample_time = 0 is invalid: must be a finite number"):
        run_batch(loop, x0, [{"sample_time": 0}], t_final=0.1)
    with pytest.raises(ValueError, match=r"plant_friction_mode"):
        run_batch(loop, x0, [{"plant_friction_mode": "force"}], t_final=0.1)
    with pytest.raises(ValueError, match=r"oasmc_sigma = -1"):
        run_batch(loop, x0, [{"oasmc_sigma": -1.0}], t_final=0.1)
    n = len(loop.state_labels)
    with pytest.raises(ValueError, match=rf"x0: need 1 row\(s\) of {n} states"):
        run_batch(loop, x0[:-2], [{}], t_final=0.1)
    with pytest.raises(ValueError, match=r"method = 'LSODA' is invalid for a sampled loop"):
        run_batch(loop, x0, [{}], t_final=0.1, method="LSODA")


def test_a_failing_run_reports_its_time_and_signal_the_others_finish():
    # A reference speed scaled far beyond the robot's: the kinematic guard
    # of (60) (or a diverging state) stops that run alone.
    loop = closed_loop("sim1", controller="asmc", sample_time=0.01)
    x0 = initial_state(loop, PLANT)
    bad = {"kin_min_denominator": 50.0}
    res = run_batch(loop, x0, [{}, bad], t_final=0.5)
    assert res.status[0] == 0 and res.status[1] != 0
    assert np.isnan(res.metrics[1]).all() and np.isfinite(res.metrics[0]).all()
    assert "t = " in res.messages[1] and res.t_stop[1] < 0.5


def test_your_robot_is_sensed_with_its_own_wheels():
    from symbolic.urdf import load_urdf

    robot = load_urdf(FIXTURES / "unequal_wheels.urdf")
    enc = 4096
    loop = closed_loop(
        "sim1",
        controller="asmc",
        sample_time=0.01,
        robot=robot,
        sensors=Sensors(encoder_counts=enc),
    )
    # the fixture's wheels: collision cylinders of radius 0.1 m (right) and
    # 0.095 m (left), axles 0.18 m either side of the base
    r_R, r_L, d = loop.odometry(loop.ctrl_values)
    assert (r_R, r_L, d) == pytest.approx((0.1, 0.095, 0.18), rel=1e-12)
    res = loop.simulate(2.0)
    th_R, th_L = res.states["wheels_theta_R"], res.states["wheels_theta_L"]
    # the wheel angles follow the rolling constraints theta' = (v -/+ y w)/r
    dt = np.diff(res.time)
    for theta, y, r in ((th_R, -d, r_R), (th_L, d, r_L)):
        rate = (res["v"] - y * res["psidot"]) / r
        np.testing.assert_allclose(np.diff(theta), dt * (rate[1:] + rate[:-1]) / 2, atol=2e-5)
    # the encoders' speed is the distance the wheels rolled over the last
    # sample, r_R dtheta_R/2 + r_L dtheta_L/2, within one count of each
    # wheel, and without bias (a wrong radius, 0.08 m, would give ~15 %)
    rolled = (r_R * np.diff(th_R) + r_L * np.diff(th_L)) / 2 / dt
    err = res["meas_v"][1:] - rolled
    quantum = max(r_R, r_L) * 2 * np.pi / enc / 0.01
    assert np.abs(err).max() < quantum
    assert abs(err.mean()) < 0.02 * quantum
    # and the batch engine runs it as the Python loop does
    batch = run_batch(loop, initial_state(loop, PLANT), [{}], t_final=2.0)
    assert batch.status[0] == 0
    assert batch.metrics[0, 0] == pytest.approx(res.metrics["int_q1_sq"], rel=1e-6)


def test_sampled_loop_pickles_and_runs_the_same():
    loop = closed_loop("sim1", controller="asmc", sample_time=0.01, delay=1,
                       params={"plant_M": 7.0})  # fmt: skip
    again = pickle.loads(pickle.dumps(loop))
    assert again.params == loop.params and again.delay == 1
    assert again.simulate(0.3).metrics == loop.simulate(0.3).metrics


def test_simulate_takes_params_and_the_fused_flag():
    from wmr_control.loop.simulate import simulate

    loop = closed_loop("sim1", controller="asmc", sample_time=0.01)
    x0 = initial_state(loop, PLANT)
    base = simulate(loop, x0, 0.5).metrics
    heavy = simulate(loop, x0, 0.5, params={"plant_M": 9.0}).metrics
    assert heavy["int_tauR_sq"] > base["int_tauR_sq"]
    assert heavy == loop.with_params({"plant_M": 9.0}).simulate(0.5).metrics
    fused = closed_loop("sim1", controller="asmc", sample_time=0.01, fused=True)
    res = fused.simulate(0.5)
    assert res.settings["implementation"] == "compiled"
    assert res.metrics["int_q1_sq"] == pytest.approx(base["int_q1_sq"], rel=1e-9)
    assert simulate(loop, x0, 0.5, ignore_errors=True).success is True  # one error model
    with pytest.raises(ValueError, match="sensors: options of a sampled loop"):
        closed_loop("sim1", sensors=Sensors(encoder_counts=100))


def test_s0_paper_starts_the_integral_sliding_variable_at_the_state():
    loop = closed_loop("sim1", controller="oasmc", sample_time=0.01)
    zero = loop.simulate(0.2)
    paper = loop.simulate(0.2, s0="paper")
    # s = x - z: s(0) = 0 with s0="zero"; s(0) = x(0) with z(0) = 0 (eq (9))
    assert zero["s_v"][0] == 0.0 and paper["s_v"][0] == pytest.approx(PLANT[3])
    assert paper.states["controller_oasmc_z_v"][0] == 0.0
    full = initial_state(loop, PLANT, s0="paper")
    assert full[loop.state_labels.index("controller_oasmc_z_v")] == 0.0
    np.testing.assert_array_equal(loop.simulate(0.2, full)["x"], paper["x"])
    with pytest.raises(ValueError, match="s0 = 'maybe' is invalid"):
        loop.simulate(0.2, s0="maybe")


@pytest.mark.parametrize(
    "args, message",
    [
        (["--encoder", "1024"], "--encoder 1024: needs --sample-time"),
        (["--delay", "1"], "--delay 1: needs --sample-time"),
        (["--sample-time", "fast"], "--sample-time fast: not a number"),
        (["--sample-time", "0.01:0.001"], "needs LOW < HIGH"),
        (["--sample-time", "-0.01"], "each a number >= 1e-06 s"),
        (["--sample-time", "0.01", "--encoder", "0"], "--encoder 0: must be a positive"),
    ],
)
def test_montecarlo_sampled_usage_errors(args, message, cli, tmp_path):
    status, _, stderr = cli(["montecarlo", *args, "--out", str(tmp_path / "o")])
    assert status == 2
    err = stderr.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not (tmp_path / "o").exists()


def test_montecarlo_command_runs_the_sampled_loop(cli, tmp_path):
    out = tmp_path / "mc"
    argv = ["montecarlo", "--controller", "asmc", "--samples", "4", "--t-final", "0.5"]
    argv += ["--sample-time", "0.004:0.02", "--encoder", "2048", "--format", "csv"]
    status, stdout, _ = cli([*argv, "--out", str(out)])
    assert status == 0
    table = pd.read_csv(out / "montecarlo.csv")
    assert table["sample_time"].between(0.004, 0.02).all() and (table["status"] == "ok").all()
    import json

    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["settings"]["sample_time"] == "0.004:0.02"
    assert manifest["settings"]["encoder"] == 2048
    # the runs' own sample rates drawn: a figure against them
    assert (out / "montecarlo_sample_rate.png").stat().st_size > 10_000


def test_the_sample_time_is_given_once():
    with pytest.raises(
        ValueError, match=r"params\['sample_time'\] = 0.02 differs from sample_time"
    ):
        closed_loop("sim1", controller="asmc", sample_time=0.005, params={"sample_time": 0.02})
    with pytest.raises(ValueError, match=r"differs from sample_time = 0.005"):
        monte_carlo("sim1", "asmc", 1, t_final=0.2, sample_time=0.005,
                    params={"sample_time": 0.02})  # fmt: skip
    same = closed_loop("sim1", controller="asmc", sample_time=0.005, params={"sample_time": 0.005})
    assert same.sample_time == 0.005


@pytest.mark.parametrize("ts", [1e-300, 1e-9, 0.0])
def test_a_sample_time_too_small_is_refused_before_any_work(ts, tmp_path, cli):
    loop = closed_loop("sim1", controller="asmc", sample_time=0.01)
    with pytest.raises(
        ValueError, match=r"sample_time = .* is invalid: must be a finite number >= 1e-06"
    ):
        run_batch(loop, initial_state(loop, PLANT), [{"sample_time": ts}], t_final=0.2)
    with pytest.raises(ValueError, match=r"sample_time = .* is invalid"):
        loop.simulate(0.2, params={"sample_time": ts})
    status, _, stderr = cli(
        ["montecarlo", "--sample-time", repr(ts), "--samples", "2", "--out", str(tmp_path / "o")]
    )
    assert status == 2 and stderr.count("\n") == 1 and not (tmp_path / "o").exists()


def test_too_many_samples_for_one_run_is_refused_naming_both():
    loop = closed_loop("sim1", controller="asmc", sample_time=0.01)
    with pytest.raises(ValueError, match=r"sample_time = 1e-06 is invalid with t_final = 20.0"):
        loop.simulate(20.0, params={"sample_time": 1e-6})  # 2e7 recorded samples
    with pytest.raises(ValueError, match=r"more than the 20000000 one run may take"):
        monte_carlo("sim1", "asmc", 2, t_final=100.0, sample_time=1e-6, spread={})


def test_one_sampled_loop_simulated_from_many_threads():
    from concurrent.futures import ThreadPoolExecutor

    loop = closed_loop("sim1", controller="asmc", sample_time=0.005)
    ref = loop.simulate(0.3).metrics
    with ThreadPoolExecutor(4) as pool:
        outs = list(pool.map(lambda _: loop.simulate(0.3).metrics, range(8)))
    assert all(o == ref for o in outs)


def test_simulate_passes_the_method_and_refuses_dt_for_a_sampled_loop():
    from wmr_control.loop.simulate import simulate

    loop = closed_loop("sim1", controller="asmc", sample_time=0.01)
    x0 = initial_state(loop, PLANT)
    assert simulate(loop, x0, 0.2, method="RK45").settings["method"] == "RK45"
    assert simulate(loop, x0, 0.2).settings["method"] == "rk4"
    assert simulate(loop, x0, 0.2, dt=0.01).time[1] == pytest.approx(0.01)
    with pytest.raises(ValueError, match="dt = 0.05 is invalid for a sampled loop"):
        simulate(loop, x0, 0.2, dt=0.05)


def test_with_params_keeps_the_machine_code_flag():
    fused = closed_loop("sim1", controller="asmc", sample_time=0.01, fused=True)
    assert fused.with_params({"plant_M": 7.0}).compiled is True


def test_a_guard_message_is_complete_in_every_path():
    # kin_min_denominator above every |denominator|: the kinematic law's guard
    loop = closed_loop("sim1", controller="asmc", sample_time=0.01)
    bad = {"kin_min_denominator": 50.0}
    from wmr_control.core.errors import SimulationError

    with pytest.raises(SimulationError) as exc:
        loop.simulate(0.5, params=bad)
    assert "{value" not in str(exc.value) and "denominator" in str(exc.value)
    res = run_batch(loop, initial_state(loop, PLANT, bad), [bad], t_final=0.5)
    assert "{value" not in res.messages[0] and "?" not in res.messages[0]


@pytest.mark.parametrize(
    "matrix",
    [
        {"oasmc_R": np.diag([1.0, 1e-17])},  # positive definite, badly scaled
        {"oasmc_R": np.diag([1e8, 1e-9])},
        {"oasmc_Q": np.diag([1e6, -2e-12])},  # not semi-definite
        {"oasmc_Q": np.diag([1e6, -5e-13])},  # within the tolerance
    ],
)
def test_badly_scaled_matrices_get_the_same_verdict_in_c_and_python(matrix):
    from wmr_control.engine.ccode import c_compiler

    if c_compiler() is None:
        pytest.skip("no C compiler on this machine (cc)")
    from wmr_control.loop.sampled import c_controller

    lib = c_controller("oasmc", sample_time=0.005)
    try:
        lib.dp.defaults(matrix)
        python_ok = True
    except ValueError:
        python_ok = False
    assert (lib.check_params(lib.params({**lib.dp.defaults(), **matrix})) == 0) == python_ok


def test_each_run_may_have_its_own_gyro_noise():
    # sensors_seed is a parameter of the sampled loop: drawn per run, each run
    # has its own noise; a batch row equals the single run with that seed
    sensors = Sensors(gyro_noise=0.01, yaw_rate="gyro", seed=0)
    loop = closed_loop("sim1", controller="asmc", sample_time=0.01, sensors=sensors)
    assert loop.params["sensors_seed"] == 0
    x0 = initial_state(loop, PLANT)
    runs = [{}, {"sensors_seed": 0}, {"sensors_seed": 5}, {"sensors_seed": 6}]
    res = run_batch(loop, np.array([x0] * 4), runs, t_final=1.0)
    q1 = res.metrics[:, 0]
    assert q1[0] == q1[1] and len({q1[1], q1[2], q1[3]}) == 3
    for row, seed in ((2, 5), (3, 6)):
        alone = loop.simulate(1.0, params={"sensors_seed": seed}).metrics
        assert res.metrics[row, 0] == pytest.approx(alone["int_q1_sq"], rel=1e-9)
    table = monte_carlo(
        "sim1", "asmc", 4, t_final=1.0, sample_time=0.01, sensors=sensors, spread={},
        distributions={"sensors_seed": named("per-run", lambda rng, n: np.arange(n))},
    )  # fmt: skip
    assert list(table["sensors_seed"]) == [0, 1, 2, 3] and table["int_q1_sq"].nunique() == 4
    with pytest.raises(ValueError, match=r"sensors_seed = 1.5 is invalid: must be a whole"):
        run_batch(loop, x0, [{"sensors_seed": 1.5}], t_final=0.1)
