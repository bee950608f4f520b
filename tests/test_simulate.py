"""simulate / run_scenario: argument checks, failure reports, segments, rk4."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

from wmr_control.blocks.metrics import METRIC_NAMES
from wmr_control.core.errors import SimulationError
from wmr_control.loop.closed_loop import closed_loop, initial_state
from wmr_control.loop.scenarios import PAPER_TABLE3, SCENARIOS, get_scenario
from wmr_control.loop.simulate import DEFAULT_SOLVER, SimulationResult, run_scenario, simulate


@pytest.fixture(scope="module")
def loop():
    sys = closed_loop("sim1", horizon=20.0)
    return sys, initial_state(sys, SCENARIOS["sim1"].plant_state)


def _growth(rate=10.0):
    """x' = rate x: |x| passes the divergence limit 1e6 at t = ln(1e6)/rate."""
    blk = ct.nlsys(
        lambda t, x, u, p: [rate * x[0]], None, inputs=0, outputs=["x"], states=["x"], name="growth"
    )
    return ct.interconnect([blk], inplist=[], outlist=["growth.x"], outputs=["x"])


def _nan_after(t_bad=0.5):
    """x' = 1 until t_bad, NaN afterwards."""
    blk = ct.nlsys(
        lambda t, x, u, p: [1.0 if t < t_bad else math.nan],
        None,
        inputs=0,
        outputs=["x"],
        states=["xs"],
        name="bad",
    )
    return ct.interconnect([blk], inplist=[], outlist=["bad.x"], outputs=["x"])


# --------------------------------------------------------------------------- failures
@pytest.mark.parametrize("method", ["RK45", "LSODA", "rk4"])
def test_diverging_state_is_reported_with_time_and_signal(method):
    sys = _growth(10.0)
    with pytest.raises(SimulationError, match=r"diverging.*signal 'growth_x'") as err:
        simulate(sys, [1.0], 3.0, method=method)
    t_cross = math.log(1e6) / 10.0  # 1.3816 s
    assert err.value.signal == "growth_x"
    assert t_cross - 1e-9 <= err.value.time <= t_cross + 0.011


def test_nan_state_is_reported():
    with pytest.raises(SimulationError, match=r"non-finite.*t = 0\.5") as err:
        simulate(_nan_after(0.5), [0.0], 1.0, method="rk4", fixed_step=0.01)
    assert err.value.signal == "bad_xs"


@pytest.mark.parametrize("method", ["RK45", "RK23", "DOP853", "Radau"])
@pytest.mark.parametrize("dt", [0.01, 0.1])
def test_solver_failure_is_a_simulation_error(method, dt):
    """x' = NaN from 0.5 s: the solver's step collapses there. Reported as SimulationError
    naming the method, at the last output time the solver reached (0.5 - dt <= t < 0.5;
    measured 0.49 for dt = 0.01, 0.4 for dt = 0.1)."""
    with pytest.raises(SimulationError, match=rf"solver {method} failed") as err:
        simulate(_nan_after(0.5), [0.0], 1.0, method=method, dt=dt)
    assert 0.5 - dt - 1e-9 <= err.value.time < 0.5


def test_bdf_failure_is_a_simulation_error():
    with pytest.raises(SimulationError, match="BDF"):
        simulate(_nan_after(0.5), [0.0], 1.0, method="BDF")


def test_nan_with_the_default_solver_is_a_simulation_error():
    """LSODA integrates past the output times, so the NaN reaches the interpolated
    states (reported at an output time up to one LSODA step before 0.5 s)."""
    with pytest.raises(SimulationError, match="non-finite") as err:
        simulate(_nan_after(0.5), [0.0], 1.0)
    assert err.value.signal == "bad_xs" and 0.0 < err.value.time <= 0.5


def test_non_finite_or_huge_x0_is_refused(loop):
    sys, x0 = loop
    bad = x0.copy()
    bad[sys.state_labels.index("plant_v")] = math.nan
    with pytest.raises(SimulationError, match=r"non-finite.*t = 0 s.*'plant_v'"):
        simulate(sys, bad, 1.0)
    bad[sys.state_labels.index("plant_v")] = 1e7
    with pytest.raises(SimulationError, match=r"diverging.*'plant_v'"):
        simulate(sys, bad, 1.0)


BAD_NUMBERS = [
    ({"t_final": 0.0}, "t_final"),
    ({"t_final": -1.0}, "t_final"),
    ({"t_final": math.nan}, "t_final"),
    ({"t_final": math.inf}, "t_final"),
    ({"t_final": "2"}, "t_final"),
    ({"dt": 0.0}, "dt"),
    ({"dt": -0.01}, "dt"),
    ({"dt": 2.0}, "dt"),
    ({"rtol": 0.0}, "rtol"),
    ({"atol": -1.0}, "atol"),
    ({"fixed_step": 0.0}, "fixed_step"),
]


@pytest.mark.parametrize("kwargs, key", BAD_NUMBERS, ids=[str(k) for k, _ in BAD_NUMBERS])
def test_invalid_numbers_are_refused_by_simulate(loop, kwargs, key):
    sys, x0 = loop
    args = {"t_final": 1.0, **kwargs}
    t_final = args.pop("t_final")
    with pytest.raises(ValueError, match=rf"^{key} = "):
        simulate(sys, x0, t_final, **args)


FINITE_BAD = [(k, key) for k, key in BAD_NUMBERS if key != "t_final" or k[key] in (0.0, -1.0)]


@pytest.mark.parametrize("kwargs, key", FINITE_BAD, ids=[str(k) for k, _ in FINITE_BAD])
def test_invalid_numbers_are_refused_by_run_scenario(kwargs, key):
    args = {"t_final": 1.0, **kwargs}
    with pytest.raises(ValueError, match=rf"^{key} = "):
        run_scenario("sim1", "oasmc", **args)


@pytest.mark.parametrize("t_final", [math.nan, math.inf, "2"], ids=["nan", "inf", "str"])
def test_non_finite_t_final_is_named_by_run_scenario(t_final):
    with pytest.raises(ValueError, match=r"^t_final = "):
        run_scenario("sim1", "oasmc", t_final=t_final)


def test_wrong_x0_size_is_refused(loop):
    sys, x0 = loop
    with pytest.raises(ValueError, match=rf"x0: expected {sys.nstates} states"):
        simulate(sys, x0[:-1], 1.0)
    with pytest.raises(ValueError, match="x0"):
        simulate(sys, np.zeros((2, sys.nstates)), 1.0)


@pytest.mark.parametrize(
    "kwargs, pattern",
    [
        ({"scenario": "sim3"}, "scenario = 'sim3'"),
        ({"controller": "pid"}, "controller = 'pid'"),
        ({"s0": "one"}, "s0 = 'one'"),
        ({"tracking": "exact"}, "tracking = 'exact'"),
        ({"sdot": "observer"}, "sdot = 'observer'"),
        ({"controller": "asmc", "switching": "tanh"}, "switching = 'tanh'"),
        ({"params": {"kin_foo": 1.0}}, "'kin_foo'"),
        ({"params": {"plant_foo": 1.0}}, "'plant_foo'"),
        ({"params": {"act_foo": 1.0}}, "'act_foo'"),
        ({"params": {"oasmc_foo": 1.0}}, "'oasmc_foo'"),
        ({"params": {"kin_phi": -1.0}}, "kin_phi"),
        ({"params": {"plant_M": 0.0}}, "plant_M"),
        ({"params": {"act_tau_max": math.nan}}, "act_tau_max"),
        ({"params": {"plant_friction_mode": "stiction"}}, "plant_friction_mode"),
        ({"params": {"foo_gain": 1.0}}, r"unknown (key|parameter).*'foo_gain'"),
    ],
    ids=lambda v: str(v),
)
def test_bad_run_scenario_arguments_are_named(kwargs, pattern):
    kwargs = {"t_final": 0.1, **kwargs}
    with pytest.raises(ValueError, match=pattern):
        run_scenario(**kwargs)


@pytest.mark.parametrize("key", ["kin_foo", "plant_foo", "act_foo", "oasmc_foo", "nominal_foo"])
def test_unknown_parameter_key_at_simulation_time(loop, key):
    """python-control gives every block the whole params dict: each block refuses a
    misspelt key with its prefix."""
    sys, x0 = loop
    with pytest.raises(ValueError, match=f"unknown parameter '{key}'"):
        simulate(sys, x0, 0.05, params={key: 1.0})


def test_unprefixed_parameter_is_refused(loop):
    sys, x0 = loop
    with pytest.raises(ValueError, match="'phi'.*(needs its block prefix|no block of this loop)"):
        simulate(sys, x0, 0.05, params={"phi": 0.1})


# --------------------------------------------------------------------------- results
def test_result_structure():
    r = run_scenario("sim1", "oasmc", t_final=0.5, dt=0.05)
    assert isinstance(r, SimulationResult)
    np.testing.assert_allclose(r.time, np.linspace(0, 0.5, 11), atol=1e-12)
    assert r.rhs_calls > 0 and r.wall_time > 0
    assert sorted(r.metrics) == sorted(METRIC_NAMES)
    assert all(r[k].shape == r.time.shape for k in r.signals)
    assert set(r.states) == set(closed_loop("sim1").state_labels)
    with pytest.raises(KeyError, match="no signal 'tau'"):
        r["tau"]
    s = r.settings
    assert (s["scenario"], s["controller"], s["s0"], s["method"]) == (
        "sim1",
        "oasmc",
        "zero",
        DEFAULT_SOLVER["method"],
    )
    assert s["breaks"] == [0.0, 0.5]
    # the settings reproduce the run
    again = run_scenario(
        s["scenario"],
        s["controller"],
        t_final=s["t_final"],
        dt=s["dt"],
        rtol=s["rtol"],
        atol=s["atol"],
    )
    np.testing.assert_array_equal(again["tau_R"], r["tau_R"])


def test_segments_at_the_plant_switching_times():
    """The solver is restarted at the uncertainty (5 s) and friction (8 s) times, and
    these appear once in the time grid even off the output grid."""
    r = run_scenario("sim2", "asmc", t_final=9.0, dt=0.3)
    assert r.settings["breaks"] == [0.0, 5.0, 8.0, 9.0]
    assert np.all(np.diff(r.time) > 0)
    for tb in (5.0, 8.0):
        assert np.sum(np.isclose(r.time, tb, atol=1e-12)) == 1
    moved = run_scenario(
        "sim2",
        "asmc",
        t_final=9.0,
        dt=0.3,
        params={"plant_uncertainty_time": 2.0, "plant_friction_time": 20.0},
    )
    assert moved.settings["breaks"] == [0.0, 2.0, 9.0]


def test_rk4_agrees_with_rk45():
    """The fixed-step RK4 (1e-3 s) and a tight RK45 agree to 2e-6 until the first
    kinematic boundary-layer crossing |s_i| = phi (the right-hand side has only kinks,
    from sat and eq (21), before it), where the torque jumps: RK4 on a fixed grid
    steps across that jump and is only first-order accurate after it (the error
    halves with the step)."""
    a = run_scenario("sim1", "asmc", t_final=1.0, rtol=1e-10, atol=1e-12)
    b = run_scenario("sim1", "asmc", t_final=1.0, method="rk4", fixed_step=1e-3)
    c = run_scenario("sim1", "asmc", t_final=1.0, method="rk4", fixed_step=5e-4)
    assert b.settings["method"] == "rk4" and b.rhs_calls == 4 * 1000
    inside = (np.abs(a["s1"]) < 0.05) | (np.abs(a["s2"]) < 0.05)
    t_jump = a.time[np.argmax(inside)]
    assert 0.2 < t_jump < 0.9
    before = a.time < t_jump - 0.01
    keys = ("x", "y", "psi", "v", "psidot", "K1", "K_v")
    for k in keys:
        np.testing.assert_allclose(b[k][before], a[k][before], atol=2e-6, err_msg=k)
    err_b = max(np.abs(b[k] - a[k]).max() for k in keys)
    err_c = max(np.abs(c[k] - a[k]).max() for k in keys)
    assert err_b < 1e-2
    assert 0.3 < err_c / err_b < 0.7  # first order: the discontinuity dominates


def test_switching_laws_default_to_rk4():
    r = run_scenario("sim1", "asmc", switching="sgn", t_final=0.2)
    assert r.settings["method"] == "rk4" and r.settings["fixed_step"] == 1e-3
    r = run_scenario("sim1", "oasmc", tracking="sontag", t_final=0.2)
    assert r.settings["method"] == "rk4"
    r = run_scenario("sim1", "oasmc", t_final=0.2)
    assert r.settings["method"] == DEFAULT_SOLVER["method"] and r.settings["fixed_step"] is None


def test_rhs_budget_stops_a_run(loop):
    sys, x0 = loop
    with pytest.raises(SimulationError, match="max_rhs_calls = 50"):
        simulate(sys, x0, 1.0, max_rhs_calls=50)
    with pytest.raises(ValueError, match="max_rhs_calls"):
        simulate(sys, x0, 1.0, max_rhs_calls=0)


def test_scenarios_are_the_papers():
    s1, s2 = get_scenario("sim1"), get_scenario("sim2")
    assert s1.plant_state == pytest.approx((-0.3, -0.1, math.radians(30), 1.0, 0.0))
    assert s2.plant_state == pytest.approx((0.2, -0.1, math.radians(45), 0.1, 0.0))
    assert get_scenario(s1) is s1
    assert set(PAPER_TABLE3) == {"sim1", "sim2"}
    for table in PAPER_TABLE3.values():
        for row in table.values():
            assert sorted(row) == sorted(METRIC_NAMES)


def test_extra_breaks_split_the_integration():
    """A user's own switching times are integration breaks too (sorted, inside (0, t_f))."""
    from wmr_control.loop.closed_loop import closed_loop, initial_state
    from wmr_control.loop.simulate import simulate

    system = closed_loop("sim1")
    x0 = initial_state(system, [-0.3, -0.1, 0.5, 1.0, 0.0])
    res = simulate(system, x0, 3.0, breaks=[2.5, 1.5, 7.0])
    assert res.settings["breaks"] == [0.0, 1.5, 2.5, 3.0]


def test_ignore_errors_returns_what_was_simulated_with_status_time_and_signal():
    """python-control's convention: the same failure as the raised error, as a
    result with success False, the message, the time and the signal."""
    loop = closed_loop("sim1", fused=True, compiled=False)
    x0 = initial_state(loop, SCENARIOS["sim1"].plant_state)
    params = {"plant_uncertainty_time": 0.5, "plant_uncertainty_scale": 1e-9}
    with pytest.raises(SimulationError) as err:
        simulate(loop, x0, 3.0, params=params, method="rk4")
    res = simulate(loop, x0, 3.0, params=params, method="rk4", ignore_errors=True)
    assert res.success is False
    assert res.message == str(err.value)
    assert res.t_stop == err.value.time and res.signal == err.value.signal
    assert 0.0 < res.time[-1] <= err.value.time
    assert np.all(np.isfinite(res.outputs))
    ok = simulate(loop, x0, 0.2, ignore_errors=True)
    assert ok.success is True and ok.message == "ok" and ok.t_stop == pytest.approx(0.2)
