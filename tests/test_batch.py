"""The compiled batch engine against the single-run path, and per-run failures."""

from __future__ import annotations

import math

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
    starts[2][loop.state_labels.index("kin_K1")] = 2.0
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


# --------------------------------------------------------------------------
# No silent failures (issue 16, item 2)
# --------------------------------------------------------------------------

#: A finite but enormous right-hand side at t = 0 (|f| ~ 3e192): RK45's first
#: step underflows to 0 (it divided by zero inside the parallel loop).
EXTREME = {"kin_sigma": 1e150}
NORMAL = [{}, {"plant_M": 5.2}, {"plant_I": 0.07}, {"plant_friction_FC": 3.0}]


@pytest.fixture(scope="module")
def singles(loop, x0):
    return [run_batch(loop, x0, [o], t_final=1.0) for o in NORMAL]


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("position", range(len(NORMAL) + 1))
def test_an_extreme_run_at_any_position_leaves_the_others_exact(
    loop, x0, singles, position, threads
):
    import numba

    if threads > numba.config.NUMBA_NUM_THREADS:
        pytest.skip("one core")
    overrides = list(NORMAL)
    overrides.insert(position, EXTREME)
    before = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        res = run_batch(loop, x0, overrides, t_final=1.0)
    finally:
        numba.set_num_threads(before)
    assert res.status[position] != 0
    assert res.t_stop[position] == 0.0 and "t = 0 s" in res.messages[position]
    assert "step size" in res.messages[position] and "signal '" in res.messages[position]
    assert np.isnan(res.metrics[position]).all()
    others = [k for k in range(len(overrides)) if k != position]
    for k, single in zip(others, singles):
        assert res.status[k] == 0 and res.messages[k] == "ok"
        assert res.t_stop[k] == 1.0
        np.testing.assert_array_equal(res.metrics[k], single.metrics[0])
        np.testing.assert_array_equal(res.final_state[k], single.final_state[0])


def test_no_run_is_ok_before_its_final_time(loop, x0, monkeypatch):
    import wmr_control.studies.batch as batch

    real = batch._integrate

    def stops_early(module, y, p, starts, args):
        errors = real(module, y, p, starts, args)
        args[-2][1] = 0.5  # run 1 claims success at t = 0.5 s
        return errors

    monkeypatch.setattr(batch, "_integrate", stops_early)
    res = run_batch(loop, x0, [{}, {}, {}], t_final=1.0)
    assert list(res.ok) == [True, False, True]
    assert "before its final time" in res.messages[1] and "t = 0.5 s" in res.messages[1]


def test_an_exception_inside_the_compiled_loop_is_that_run_s_status(loop, x0, monkeypatch):
    """run_many raising (SystemError from the parallel loop): each run is
    repeated on its own; only the one that raises gets the status."""
    import wmr_control.studies.batch as batch

    module = batch.compiled_batch_module(loop, loop.choices())
    real_one = module.run_one

    def broken_many(*args):
        raise SystemError("exception in parallel region")

    def one(r, *args):
        if r == 1:
            raise ZeroDivisionError("division by zero")
        return real_one(r, *args)

    monkeypatch.setattr(module, "run_many", broken_many)
    monkeypatch.setattr(module, "jit", lambda cache=False, again=False: None)
    monkeypatch.setattr(module, "run_one", one)
    with pytest.warns(RuntimeWarning, match="SystemError"):
        res = run_batch(loop, x0, [{}, {}, {"plant_M": 5.2}], t_final=1.0)
    assert list(res.ok) == [True, False, True]
    assert "exception inside the compiled loop" in res.messages[1]
    assert "ZeroDivisionError" in res.messages[1]
    single = run_batch(loop, x0, [{"plant_M": 5.2}], t_final=1.0)
    np.testing.assert_array_equal(res.metrics[2], single.metrics[0])


# -- the integrators in plain Python --------------------------------------


@pytest.fixture
def integrators():
    """A private copy of wmr_control.engine.integrators, run as Python."""
    import importlib.util

    import wmr_control.engine.integrators as mod

    spec = importlib.util.spec_from_file_location("integrators_copy", mod.__file__)
    copy = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(copy)
    return copy


def _decay(rate):
    def rhs(t, x, p, out):
        for i in range(x.size):
            out[i] = -p[0] * x[i] * rate
        return 0

    return rhs


def _run(integ, rhs, x0, *, method=0, t_final=1.0, max_calls=100_000, breaks=None):
    integ.rhs = rhs
    x = np.array([x0], dtype=float)
    n = x.shape[1]
    b = np.array([breaks or [0.0, t_final]])
    st, ts, cs = np.full(1, -1, dtype=np.int64), np.zeros(1), np.zeros(1, dtype=np.int64)
    integ.run_many(
        x, np.array([[1.0]]), b, np.array([b.shape[1]]), method, 1e-8, 1e-10, 1e-3,
        np.ones(n, dtype=bool), 1e6, max_calls, st, ts, cs,
    )  # fmt: skip
    return int(st[0]), float(ts[0]), x[0]


@pytest.mark.parametrize("method", [0, 1])
def test_python_integrators_solve_exponential_decay(integrators, method):
    status, t, x = _run(integrators, _decay(2.0), [1.0, -3.0], method=method, breaks=[0, 0.3, 1])
    assert status == 0 and t == 1.0
    np.testing.assert_allclose(x, np.array([1.0, -3.0]) * np.exp(-2.0), rtol=1e-7)


def test_python_integrators_refuse_an_underflowing_first_step(integrators):
    status, t, _ = _run(integrators, _decay(1e300), [1e10, 1.0])
    assert status == integrators.STEP_TOO_SMALL and t == 0.0


def test_python_integrators_report_nonfinite_budget_and_rhs_status(integrators):
    def nan_later(t, x, p, out):
        out[0] = math.nan if t > 0.5 else -x[0]
        return 0

    def guard(t, x, p, out):
        out[0] = -x[0]
        return 3 if t > 0.25 else 0

    status, t, _ = _run(integrators, nan_later, [1.0], method=1)
    assert status == integrators.NONFINITE_STATE and 0.5 < t <= 0.502
    status, t, _ = _run(integrators, guard, [1.0])
    assert status == 3 and 0.25 < t < 0.5
    status, t, _ = _run(integrators, _decay(1.0), [1.0], max_calls=20)
    assert status == integrators.BUDGET_EXHAUSTED and t < 1.0


def test_python_integrators_refuse_a_run_without_segments(integrators):
    integrators.rhs = _decay(1.0)
    work = np.empty((12, 1))
    st, t, calls = integrators._one_run(
        np.ones(1), np.ones(1), np.zeros(3), 1, 0, 1e-6, 1e-9, 1e-3, np.ones(1, bool), 1e6,
        100, work,
    )  # fmt: skip
    assert st == integrators.STEP_TOO_SMALL and calls == 0
