"""The fused closed loop against the block loop, and its guards."""

from __future__ import annotations

import pickle
import threading

import numpy as np
import pytest

from wmr_control.core.errors import SimulationError
from wmr_control.loop.closed_loop import closed_loop, fused_loop, initial_state
from wmr_control.loop.fused import FusedLoop
from wmr_control.loop.scenarios import SCENARIOS
from wmr_control.loop.simulate import run_scenario, simulate

CASES = [("sim1", "oasmc"), ("sim1", "asmc"), ("sim2", "oasmc"), ("sim2", "asmc")]


@pytest.fixture(scope="module")
def loops():
    out = {}
    for scenario, controller in CASES:
        fused = closed_loop(scenario, controller=controller, fused=True)
        blocks = closed_loop(scenario, controller=controller, fused=False)
        out[scenario, controller] = fused, blocks
    return out


@pytest.mark.parametrize("case", CASES)
def test_same_labels_and_params(loops, case):
    fused, blocks = loops[case]
    assert isinstance(fused, FusedLoop)
    assert fused.state_labels == blocks.state_labels
    assert fused.output_labels == blocks.output_labels
    assert set(fused.params) == set(blocks.params)
    for key, value in blocks.params.items():
        assert np.array_equal(np.asarray(fused.params[key]), np.asarray(value)), key


@pytest.mark.parametrize("case", CASES)
def test_rhs_and_outputs_equal_block_loop_at_random_states(loops, case, rng):
    fused, blocks = loops[case]
    x0 = initial_state(blocks, SCENARIOS[case[0]].plant_state)
    empty = np.zeros(0)
    params = dict(blocks.params)
    worst_rhs = worst_out = 0.0
    for _ in range(200):
        x = x0 + rng.normal(scale=0.3, size=x0.size)
        t = rng.uniform(0.0, 20.0)  # before and after both events
        a = fused.updfcn(t, x, empty, params)
        b = blocks.updfcn(t, x, empty, params)
        worst_rhs = max(worst_rhs, np.max(np.abs(np.subtract(a, b)) / np.maximum(np.abs(b), 1e-9)))
        ya = fused.outfcn(t, x, empty, params)
        yb = blocks.outfcn(t, x, empty, params)
        worst_out = max(
            worst_out, np.max(np.abs(np.subtract(ya, yb)) / np.maximum(np.abs(yb), 1e-9))
        )
    assert worst_rhs < 1e-9
    assert worst_out < 1e-9


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES)
def test_table3_integrals_equal_block_loop(case):
    """Same solver settings, tight enough that the step sequences agree."""
    settings = dict(method="RK45", rtol=1e-9, atol=1e-11)
    a = run_scenario(*case, fused=True, **settings).metrics
    b = run_scenario(*case, fused=False, **settings).metrics
    for key in a:
        assert abs(a[key] - b[key]) <= 1e-6 * abs(b[key]), (key, a[key], b[key])


def test_picklable_and_same_result_after_pickling():
    loop = closed_loop("sim1", controller="asmc", fused=True, params={"asmc_k": 3.0})
    copy = pickle.loads(pickle.dumps(loop))
    assert copy.params["asmc_k"] == 3.0 and copy.state_labels == loop.state_labels
    x0 = initial_state(loop, SCENARIOS["sim1"].plant_state)
    a = simulate(loop, x0, 1.0).metrics
    b = simulate(copy, x0, 1.0).metrics
    assert a == b


def test_two_threads_on_one_loop_match_separate_runs():
    loop = closed_loop("sim1", controller="oasmc", fused=True)
    x0 = initial_state(loop, SCENARIOS["sim1"].plant_state)
    settings = [{"oasmc_delta": 2.0}, {"oasmc_delta": 6.0}]
    alone = [simulate(loop, x0, 2.0, params=p).metrics for p in settings]
    together = [None, None]

    def work(i):
        together[i] = simulate(loop, x0, 2.0, params=settings[i]).metrics

    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert together == alone
    assert alone[0] != alone[1]


def test_given_params_are_applied():
    base = run_scenario("sim1", "oasmc", t_final=3.0).metrics
    other = run_scenario("sim1", "oasmc", t_final=3.0, params={"oasmc_delta": 40.0}).metrics
    assert base["int_tauR_sq"] != other["int_tauR_sq"]


@pytest.mark.parametrize("key", ["plnt_M", "oasmc_dleta", "phi"])
def test_unknown_key_refused_at_construction_and_simulation(key):
    with pytest.raises(ValueError, match="unknown parameter"):
        fused_loop("sim1", params={key: 1.0})
    loop = fused_loop("sim1")
    x0 = initial_state(loop, SCENARIOS["sim1"].plant_state)
    with pytest.raises(ValueError, match=key):
        simulate(loop, x0, 1.0, params={key: 1.0})


def test_bad_value_names_key_and_range():
    with pytest.raises(ValueError, match="oasmc_delta.*> 0"):
        fused_loop("sim1", params={"oasmc_delta": -1.0})


def test_denominator_guard_names_time_and_signal():
    loop = fused_loop("sim1", params={"kin_min_denominator": 10.0})
    x0 = initial_state(loop, SCENARIOS["sim1"].plant_state)
    with pytest.raises(SimulationError, match=r"\(60\).*t = 0 s.*psidot_d"):
        simulate(loop, x0, 1.0)


def test_nonfinite_state_reported_with_signal():
    loop = fused_loop("sim1", controller="asmc")
    x = initial_state(loop, SCENARIOS["sim1"].plant_state)
    x[loop.state_labels.index("asmc_K_v")] = np.nan
    with pytest.raises(SimulationError) as info:
        loop.updfcn(0.5, x, np.zeros(0), dict(loop.params))
    assert info.value.time == 0.5 and info.value.signal is not None


def test_callable_path_needs_block_loop():
    path = ([np.sin, np.cos, lambda t: -np.sin(t), lambda t: -np.cos(t)],) * 2
    with pytest.raises(ValueError, match="fused=False"):
        fused_loop(path)


def test_choice_parameter_switches_program():
    loop = fused_loop("sim1")
    x0 = initial_state(loop, SCENARIOS["sim1"].plant_state)
    smooth = simulate(loop, x0, 2.0).metrics
    linear = simulate(loop, x0, 2.0, params={"kin_saturation": "linear"}).metrics
    blocks = closed_loop("sim1", fused=False)
    reference = simulate(blocks, x0, 2.0, params={"kin_saturation": "linear"}).metrics
    assert smooth != linear
    for key in linear:
        assert linear[key] == pytest.approx(reference[key], rel=1e-3)


def test_compiled_evaluation_equals_python(rng):
    """numba's machine code of the same generated program (compiled=True)."""
    python = fused_loop("sim1", controller="asmc", compiled=False)
    machine = fused_loop("sim1", controller="asmc", compiled=True)
    x0 = initial_state(python, SCENARIOS["sim1"].plant_state)
    params, empty = dict(python.params), np.zeros(0)
    for _ in range(50):
        x = x0 + rng.normal(scale=0.3, size=x0.size)
        t = rng.uniform(0.0, 20.0)
        a, b = python.updfcn(t, x, empty, params), machine.updfcn(t, x, empty, params)
        assert np.allclose(a, b, rtol=1e-12, atol=1e-14)
        ya, yb = python.outfcn(t, x, empty, params), machine.outfcn(t, x, empty, params)
        assert np.allclose(ya, yb, rtol=1e-12, atol=1e-14)
    bad = {**params, "kin_min_denominator": 10.0}
    with pytest.raises(SimulationError, match=r"\(60\)"):
        machine.updfcn(0.0, x0, empty, bad)


def test_machine_rk4_equals_python_rk4_across_the_events():
    """Fixed-step RK4 inside the machine code and in Python agree through the
    switching times (both evaluate a step ending at an event with the
    dynamics before it), and the events act."""
    python = fused_loop("sim1", controller="asmc", compiled=False)
    machine = fused_loop("sim1", controller="asmc", compiled=True)
    x0 = initial_state(python, SCENARIOS["sim1"].plant_state)
    params = {"plant_uncertainty_time": 0.3, "plant_friction_time": 0.6}
    a = simulate(python, x0, 1.0, params=params, method="rk4", fixed_step=1e-3)
    b = simulate(machine, x0, 1.0, params=params, method="rk4", fixed_step=1e-3)
    for key in a.metrics:
        assert b.metrics[key] == pytest.approx(a.metrics[key], rel=1e-11), key
    none = simulate(python, x0, 1.0, method="rk4", fixed_step=1e-3).metrics
    assert none["int_tauR_sq"] != pytest.approx(a.metrics["int_tauR_sq"], rel=1e-4)
