"""The compiled batch engine against the single-run path, and per-run failures."""

from __future__ import annotations

import numpy as np
import pytest

from wmr_control.loop.closed_loop import closed_loop, initial_state
from wmr_control.loop.scenarios import SCENARIOS
from wmr_control.loop.simulate import simulate
from wmr_control.studies.batch import run_batch


@pytest.fixture(scope="module")
def loop():
    return closed_loop("sim1", controller="oasmc", fused=True)


@pytest.fixture(scope="module")
def x0(loop):
    return initial_state(loop, SCENARIOS["sim1"].plant_state)


def test_each_run_equals_single_run_path(loop, x0):
    """Different masses and initial gains, through both events (t_f = 10 s)."""
    overrides = [{}, {"plant_M": 5.2, "plant_I": 0.07}, {"plant_friction_FC": 3.0}]
    starts = [x0, x0, x0.copy()]
    starts[2][loop.state_labels.index("kinematic_K1")] = 2.0
    res = run_batch(loop, np.array(starts), overrides, t_final=10.0, rtol=1e-5, atol=1e-7)
    assert list(res.status) == [0, 0, 0]
    for i, (start, params) in enumerate(zip(starts, overrides)):
        single = simulate(loop, start, 10.0, params=params, method="RK45", rtol=1e-5, atol=1e-7)
        for key, value in single.metrics.items():
            assert res.metrics_dicts()[i][key] == pytest.approx(value, rel=1e-4), (i, key)


def test_fixed_step_rk4_equals_simulate(loop, x0):
    res = run_batch(loop, x0, [{}], t_final=2.0, method="rk4", fixed_step=1e-3)
    single = simulate(loop, x0, 2.0, method="rk4", fixed_step=1e-3)
    for key, value in single.metrics.items():
        assert res.metrics_dicts()[0][key] == pytest.approx(value, rel=1e-9)


def test_one_failing_run_does_not_stop_the_others(loop, x0):
    overrides = [{}, {"kin_min_denominator": 10.0}, {}]
    res = run_batch(loop, x0, overrides, t_final=1.0)
    assert list(res.ok) == [True, False, True]
    assert "(60)" in res.messages[1] and "t = 0 s" in res.messages[1]
    assert "psidot_d" in res.messages[1]
    assert np.isnan(res.metrics[1]).all() and np.isfinite(res.metrics[[0, 2]]).all()


def test_budget_per_run_is_reported(loop, x0):
    res = run_batch(loop, x0, [{}], t_final=5.0, max_rhs_calls=500)
    assert res.status[0] != 0 and "budget" in res.messages[0]


def test_runs_with_different_options_are_grouped(loop, x0):
    res = run_batch(loop, x0, [{}, {"kin_saturation": "linear"}], t_final=1.0)
    assert res.ok.all() and not np.allclose(res.metrics[0], res.metrics[1])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"method": "LSODA"}, "method"),
        ({"t_final": -1.0}, "t_final"),
        ({"rtol": 0.0}, "rtol"),
    ],
)
def test_bad_arguments(loop, x0, kwargs, match):
    with pytest.raises(ValueError, match=match):
        run_batch(loop, x0, [{}], **kwargs)


def test_block_loop_refused(x0):
    with pytest.raises(TypeError, match="fused"):
        run_batch(closed_loop("sim1", fused=False), x0, [{}])


def test_unknown_override_refused(loop, x0):
    with pytest.raises(ValueError, match="plnt_M"):
        run_batch(loop, x0, [{"plnt_M": 1.0}])


def test_grid_of_scenarios_controllers_params_and_states():
    from wmr_control.studies.batch import run_grid

    states = [SCENARIOS["sim1"].plant_state, (-0.2, 0.0, 0.3, 0.5, 0.0)]
    table = run_grid(["sim1"], ["oasmc", "asmc"], [{}, {"plant_M": 7.5}], states, t_final=1.0)
    assert len(table) == 2 * 2 * 2 and (table["status"] == "ok").all()
    assert set(table["controller"]) == {"oasmc", "asmc"}
    # each combination is a different run
    assert table["int_tauR_sq"].nunique() == 8
    loop = closed_loop("sim1", controller="asmc", fused=True)
    x0 = initial_state(loop, states[1], {"plant_M": 7.5})
    single = simulate(loop, x0, 1.0, params={"plant_M": 7.5}, method="RK45")
    row = table[(table["controller"] == "asmc") & (table["params"] == 1) & (table["state"] == 1)]
    assert row["int_q1_sq"].item() == pytest.approx(single.metrics["int_q1_sq"], rel=1e-4)
