"""The batch engine's checks: a law whose command is NaN or infinite fails the
run (naming the signal and the time) instead of being saturated silently by
the actuator, and bad run settings are refused by name."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sm

import wmr_control as wc
from wmr_control.loop.simulate import simulate
from wmr_control.studies.batch import run_batch
from wmr_control.studies.montecarlo import monte_carlo

START = (0.0, 0.0, 0.0, 1.0, 0.0)


@pytest.fixture(scope="module")
def fragile():
    """A PD law on the speed with terms that are harmless at their defaults
    and undefined for some parameter values: ``sqrt(a)`` (a < 0), ``log(b)``
    (b = 0), ``d / c`` (c = 0: infinite, or NaN when d = 0 too)."""
    b = wc.Block("fragile", doc="PD with fragile terms")
    v, v_d = b.inputs("v", "v_d")
    k = b.param("k", 30.0, "N s", "gain on the speed error")
    a = b.param("a", 1.0, "N^2 m^2", "under a square root", kind="real")
    lb = b.param("b", 1.0, "-", "under a logarithm", kind="real")
    c = b.param("c", 1.0, "-", "a divisor", kind="real")
    d = b.param("d", 0.0, "N m", "its numerator", kind="real")
    extra = sm.sqrt(a) - 1 + sm.log(lb) + d / c
    b.outputs(tau_R_cmd=k * (v_d - v) / 2 + extra, tau_L_cmd=k * (v_d - v) / 2)
    loop = wc.closed_loop("sim1", controller=b, fused=True)
    return loop, wc.initial_state(loop, START)


BAD = [
    pytest.param({"fragile_a": -1.0}, id="sqrt-of-negative"),
    pytest.param({"fragile_b": 0.0}, id="log-0"),
    pytest.param({"fragile_c": 0.0, "fragile_d": 1.0}, id="divide-by-zero"),
    pytest.param({"fragile_c": 0.0}, id="zero-over-zero-nan"),
]


@pytest.mark.parametrize("method", ["RK45", "rk4"])
def test_a_non_finite_command_fails_the_run_naming_signal_and_time(fragile, method):
    loop, x0 = fragile
    bad = [case.values[0] for case in BAD]
    res = run_batch(loop, x0, [{}, *bad, {}], t_final=0.2, method=method)
    assert list(res.status == 0) == [True, False, False, False, False, True]
    for message in res.messages[1:-1]:
        assert "tau_R_cmd" in message and "t = 0 s" in message, message
    assert np.isnan(res.metrics[1:-1]).all() and np.isfinite(res.metrics[[0, -1]]).all()
    np.testing.assert_array_equal(res.t_stop[1:-1], 0.0)
    # The healthy runs are those of the same batch without the bad ones.
    alone = run_batch(loop, x0, [{}], t_final=0.2, method=method)
    np.testing.assert_array_equal(res.metrics[0], alone.metrics[0])


@pytest.mark.parametrize("override", BAD)
def test_the_python_loop_fails_the_same_run(fragile, override):
    """The independent reference: the fused loop run by ``simulate``."""
    loop, x0 = fragile
    with pytest.raises(wc.SimulationError, match=r"(tau_R_cmd|fragile).*t = 0 s"):
        simulate(loop, x0, 0.2, params=override)


def test_a_command_that_turns_nan_later_is_not_reported_ok(fragile):
    """Finite at t = 0, NaN from t = 0.1 s (``sqrt(0.1 - t)``): the run fails
    (the batch engine checks the outputs at the start and at the end)."""
    b = wc.Block("later", doc="PD whose command turns NaN at 0.1 s")
    v, v_d = b.inputs("v", "v_d")
    k = b.param("k", 30.0, "N s", "gain on the speed error")
    b.outputs(tau_R_cmd=k * (v_d - v) / 2 + sm.sqrt(0.1 - b.time), tau_L_cmd=k * (v_d - v) / 2)
    loop = wc.closed_loop("sim1", controller=b, fused=True)
    res = run_batch(loop, wc.initial_state(loop, START), [{}], t_final=0.2)
    assert res.status[0] != 0 and "tau_R_cmd" in res.messages[0]
    assert np.isnan(res.metrics).all()


def test_a_declared_nan_law_fails_in_monte_carlo():
    b = wc.Block("nanlaw", doc="a command that is NaN")
    v, v_d = b.inputs("v", "v_d")
    k = b.param("k", 30.0, "N s", "gain on the speed error")
    b.outputs(tau_R_cmd=sm.nan * k, tau_L_cmd=k * (v_d - v))
    table = monte_carlo("sim1", b, 2, t_final=0.2)
    assert all("tau_R_cmd" in s and "t = 0 s" in s for s in table["status"]), list(table["status"])


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        ({"max_rhs_calls": 0}, ValueError, r"max_rhs_calls = 0 is invalid: must be an int >= 1"),
        ({"max_rhs_calls": -5}, ValueError, r"max_rhs_calls = -5 is invalid"),
        ({"max_rhs_calls": 2.5}, ValueError, r"max_rhs_calls = 2.5 is invalid"),
        ({"max_rhs_calls": True}, ValueError, r"max_rhs_calls = True is invalid"),
        ({"t_final": True}, ValueError, r"t_final = True is invalid: must be a finite number > 0"),
        ({"rtol": False}, ValueError, r"rtol = False is invalid"),
        ({"x0": "abc"}, TypeError, r"x0 = 'abc' is invalid: must be an array of numbers"),
        ({"x0": "1.0"}, TypeError, r"x0 = '1.0' is invalid"),
        ({"x0": ["1.0"] * 13}, TypeError, r"x0 = .* is invalid"),
    ],
)
def test_bad_run_settings_are_refused_by_name(fragile, kwargs, error, match):
    loop, x0 = fragile
    args = {"x0": x0, **kwargs}
    with pytest.raises(error, match=match):
        run_batch(loop, args.pop("x0"), [{}], **args)


def test_a_sampled_batch_refuses_the_same_settings():
    loop = wc.closed_loop("sim1", controller="asmc", sample_time=0.005)
    x0 = wc.initial_state(loop, START)
    with pytest.raises(ValueError, match=r"max_rhs_calls = True is invalid"):
        run_batch(loop, x0, [{}], t_final=0.1, max_rhs_calls=True)
    with pytest.raises(TypeError, match=r"x0 = 'abc' is invalid"):
        run_batch(loop, "abc", [{}], t_final=0.1)
