"""The reliability catalogue (docs/reliability.md): behaviours of
``simulate``, ``run_scenario``, ``closed_loop`` and the composite block that
issue 8 specifies (scale-free limits, fixed steps on the output grid, keys
applied or refused, NumPy scalars).

These tests are the specification of the rework of those modules; the
catalogue says which of them held when it was last run.
"""

from __future__ import annotations

import inspect

import numpy as np
import pytest
import sympy as sm

from wmr_control.core.errors import SimulationError
from wmr_control.loop.closed_loop import closed_loop, initial_state
from wmr_control.loop.simulate import run_scenario, simulate

PLANT0 = [-0.3, -0.1, np.radians(30), 1.0, 0.0]


@pytest.fixture(scope="module")
def loop():
    lp = closed_loop("sim1", controller="oasmc")
    return lp, initial_state(lp, PLANT0)


# -- fixed step --------------------------------------------------------------


def test_rk4_outputs_are_at_their_stated_times(loop):
    system, x0 = loop
    coarse = simulate(system, x0, 0.1, method="rk4", fixed_step=0.005, dt=0.01)
    fine = simulate(system, x0, 0.1, method="LSODA", rtol=1e-10, atol=1e-12, dt=0.01)
    assert np.allclose(coarse.time, np.linspace(0, 0.1, 11), rtol=0, atol=1e-12)
    third = simulate(system, x0, 0.1, method="rk4", fixed_step=0.01 / 3, dt=0.01)
    # An output taken at a neighbouring step instead of its time is off by
    # ~ v' * h ~ 1e-3 here; the RK4 error itself is ~1e-6.
    for name in ("x", "y", "v", "psidot"):
        assert np.allclose(coarse[name], fine[name], rtol=0, atol=1e-4), name
        assert np.allclose(third[name], fine[name], rtol=0, atol=1e-4), name


@pytest.mark.parametrize(
    "fixed_step, dt",
    [
        pytest.param(0.004, 0.01, id="step-not-dividing-dt"),
        pytest.param(0.02, 0.01, id="step-larger-than-dt"),
        pytest.param(10.0, 0.01, id="step-larger-than-t_final"),
    ],
)
def test_a_fixed_step_that_does_not_fit_the_output_grid_is_refused(loop, fixed_step, dt):
    system, x0 = loop
    with pytest.raises(ValueError, match=r"fixed_step.*dt|dt.*fixed_step"):
        simulate(system, x0, 0.2, method="rk4", fixed_step=fixed_step, dt=dt)


# -- right-hand-side budget --------------------------------------------------


def test_budget_default_scales_with_t_final():
    default = inspect.signature(simulate).parameters["max_rhs_calls"].default
    assert default is None


def test_run_scenario_exposes_the_budget():
    assert "max_rhs_calls" in inspect.signature(run_scenario).parameters
    with pytest.raises(SimulationError, match="budget") as err:
        run_scenario("sim1", "oasmc", t_final=1.0, max_rhs_calls=20)
    assert "collapsed" not in str(err.value)


def test_budget_exceeded_message_says_budget_not_collapse(loop):
    system, x0 = loop
    with pytest.raises(SimulationError) as err:
        simulate(system, x0, 1.0, max_rhs_calls=10)
    assert "budget" in str(err.value) and "collapsed" not in str(err.value)


# -- divergence judged on errors and velocities ------------------------------


def test_large_map_coordinates_are_not_divergence():
    t = sm.Symbol("t")
    offset = 1e7
    path = (offset + sm.sin(0.6 * t), offset + sm.sin(1.2 * t))
    system = closed_loop(path, controller="oasmc")
    x0 = initial_state(system, [offset - 0.3, offset - 0.1, np.radians(30), 1.0, 0.0])
    res = simulate(system, x0, 0.2)
    assert np.all(np.isfinite(res["q1"])) and abs(res["q1"][-1]) < 1.0


# -- a h invertibility -------------------------------------------------------


def test_a_small_but_well_conditioned_a_is_accepted():
    system = closed_loop("sim1", controller="oasmc", params={"oasmc_a": 1e-7 * np.eye(2)})
    assert system.nstates > 0


def test_a_singular_a_names_oasmc_a():
    with pytest.raises(ValueError, match="oasmc_a"):
        closed_loop("sim1", controller="oasmc", params={"oasmc_a": [[1.0, 0.0], [1.0, 0.0]]})


def test_a_badly_scaled_nominal_model_is_not_blamed_on_oasmc_a():
    try:
        closed_loop("sim1", controller="oasmc", params={"nominal_r": 1e9})
    except ValueError as exc:  # refused: then it must name the real cause
        assert "nominal_r" in str(exc) and "oasmc_a" not in str(exc)


# -- keys applied or refused -------------------------------------------------


def test_params_given_to_closed_loop_with_a_built_controller_are_applied():
    from wmr_control.blocks.composite import wmr_oasmc

    fast = closed_loop("sim1", controller=wmr_oasmc(), params={"oasmc_delta": 40.0})
    slow = closed_loop("sim1", controller=wmr_oasmc(), params={"oasmc_delta": 2.0})
    res = [simulate(s, initial_state(s, PLANT0), 1.0).metrics for s in (fast, slow)]
    assert res[0] != res[1]


def test_unknown_key_at_simulation_time_is_refused_without_binding_by_hand(loop):
    system, x0 = loop
    with pytest.raises(ValueError, match="plnt_M"):
        simulate(system, x0, 0.05, params={"plnt_M": 7.0})


# -- NumPy scalars and solver names -----------------------------------------


@pytest.mark.parametrize(
    "kwargs",
    [
        pytest.param({"t_final": np.float64(0.1)}, id="t_final"),
        pytest.param({"t_final": 0.1, "dt": np.float32(0.01)}, id="dt"),
        pytest.param({"t_final": 0.1, "rtol": np.float64(1e-6)}, id="rtol"),
        pytest.param({"t_final": 0.1, "atol": np.float32(1e-8)}, id="atol"),
        pytest.param(
            {"t_final": np.int64(1), "method": "rk4", "fixed_step": np.float64(0.005)},
            id="fixed_step",
        ),
    ],
)
def test_numpy_scalars_are_accepted(kwargs):
    res = run_scenario("sim1", "oasmc", **kwargs)
    assert np.all(np.isfinite(res["q1"]))


def test_unknown_solver_lists_the_allowed_ones_including_rk4(loop):
    system, x0 = loop
    with pytest.raises(ValueError, match=r"method = 'foo' is invalid.*'rk4'") as err:
        simulate(system, x0, 0.05, method="foo")
    assert "LSODA" in str(err.value)
