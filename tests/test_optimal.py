"""The physical limit (wmr_control.studies.optimal): model, optimiser, re-simulation, bound."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sm

from symbolic.reference import t as t_sym
from symbolic.wmr_model import WMRVariant
from wmr_control.blocks.plant import wmr_plant
from wmr_control.blocks.reference import posture_error_block, reference_generator
from wmr_control.loop.scenarios import SCENARIOS
from wmr_control.loop.simulate import run_scenario
from wmr_control.studies.optimal import (
    OCPProblem,
    _model_functions,
    first_event,
    grid_times,
    physical_limit,
    resimulate,
    solve_ocp,
)

T = 0.5  # a short horizon: every solve here takes about a second


@pytest.fixture(scope="module")
def sim1_q3():
    problem = OCPProblem.make("sim1", "int_q3_sq", horizon=T)
    return problem, solve_ocp(problem, 16, "zero")


def test_lambdified_dynamics_equal_the_plant_block():
    rhs, _ = _model_functions(WMRVariant(), "sim1")
    plant = wmr_plant()
    physical = [v for _, v in OCPProblem.make("sim1", "int_q1_sq").physical]
    rng = np.random.default_rng(1)
    for _ in range(5):
        x = rng.normal(size=5)
        u = rng.uniform(-15, 15, size=2)
        ours = np.asarray(rhs(*x, *u, 1.0, *physical)).ravel()
        theirs = plant.dynamics(1.0, x, u, plant.params)
        np.testing.assert_allclose(ours[:5], theirs, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(ours[8:], u**2, rtol=1e-12)


def test_lambdified_errors_equal_the_posture_error_block():
    _, errors = _model_functions(WMRVariant(), "sim2")
    ref = reference_generator("sim2")
    post = posture_error_block()
    rng = np.random.default_rng(2)
    for time in (0.0, 1.3, 4.0):
        x = rng.normal(size=5)
        r = ref.output(time, [ref.initial_heading], [])
        expected = post.output(time, [], [r[0], r[1], r[2], x[0], x[1], x[2]])
        ours = np.asarray(errors(*x, time)).ravel()
        np.testing.assert_allclose(ours, expected, rtol=1e-12, atol=1e-12)


def test_variant_parameters_reach_the_model():
    heavy = OCPProblem.make("sim1", "int_q1_sq", params={"M": 10.0})
    assert dict(heavy.physical)["M"] == 10.0
    payload = OCPProblem.make("sim1", "int_q1_sq", variant=WMRVariant(payload=True))
    assert "m_p" in dict(payload.physical)


def test_the_optimum_respects_the_limit_and_beats_the_zero_torque_guess(sim1_q3):
    problem, sol = sim1_q3
    assert sol.success, sol.status
    assert np.all(np.abs(sol.torques) <= problem.tau_max + 1e-9)
    np.testing.assert_allclose(sol.states[:, 0], problem.plant_state, atol=1e-9)
    zero = np.zeros_like(sol.torques)
    coast = resimulate(problem, sol.times, zero)
    assert sol.value < 0.5 * coast.metrics["int_q3_sq"]


def test_the_re_simulated_optimum_reproduces_the_value(sim1_q3):
    problem, sol = sim1_q3
    res = resimulate(problem, sol.times, sol.torques)
    assert res.metrics["int_q3_sq"] == pytest.approx(sol.value, rel=5e-3)
    # the other integrals of the discrete model agree too
    for key in ("int_q1_sq", "int_tauR_sq", "int_tauL_sq"):
        assert res.metrics[key] == pytest.approx(sol.metrics[key], rel=5e-3)


@pytest.mark.parametrize("controller", ["oasmc", "asmc"])
def test_no_controller_beats_the_bound(sim1_q3, controller):
    _, sol = sim1_q3
    run = run_scenario("sim1", controller, t_final=T, dt=0.005)
    assert run.metrics["int_q3_sq"] >= sol.value
    assert np.max(np.abs(run["tau_R"])) <= 15.0 + 1e-9


def test_a_finer_nested_grid_never_raises_the_minimum(sim1_q3):
    problem, coarse = sim1_q3
    times = grid_times(T, 32)
    assert set(np.round(coarse.times, 12)) <= set(np.round(times, 12))  # nested
    idx = np.searchsorted(coarse.times, 0.5 * (times[:-1] + times[1:])) - 1
    guess = (
        np.vstack([np.interp(times, coarse.times, r) for r in coarse.states]),
        coarse.torques[:, idx],
    )
    fine = solve_ocp(problem, 32, guess)
    assert fine.success
    assert fine.value <= coarse.value * (1 + 1e-6)


def test_a_weaker_actuator_raises_the_minimum(sim1_q3):
    _, strong = sim1_q3
    weak = solve_ocp(OCPProblem.make("sim1", "int_q3_sq", horizon=T, tau_max=5.0), 16, "zero")
    assert weak.success
    assert np.all(np.abs(weak.torques) <= 5.0 + 1e-9)
    assert weak.value > 1.2 * strong.value


def test_effort_constraint_holds_and_costs_accuracy(sim1_q3):
    _, free = sim1_q3
    effort = free.metrics["int_tauR_sq"] + free.metrics["int_tauL_sq"]
    limit = 0.5 * effort
    problem = OCPProblem.make(
        "sim1", "int_q3_sq", horizon=T, constraints={"int_tauR_sq+int_tauL_sq": limit}
    )
    sol = solve_ocp(problem, 16, "zero")
    assert sol.success
    assert sol.metrics["int_tauR_sq"] + sol.metrics["int_tauL_sq"] <= limit * (1 + 1e-6)
    assert sol.value > free.value


def test_physical_limit_result():
    res = physical_limit(
        "sim2", "int_q1_sq", horizon=0.3, n=6, max_n=24, guesses=("zero", "reference")
    )
    assert res.objective == "int_q1_sq" and res.horizon == 0.3 and res.tau_max == 15.0
    assert res.solver_converged and res.resimulation_agrees
    assert res.grid_converged == (abs(res.refinement[-1][1] / res.refinement[-2][1] - 1) < 0.005)
    values = [v for _, v in res.refinement]
    assert all(b <= a * (1 + 1e-6) for a, b in zip(values, values[1:]))
    assert res.bound == pytest.approx(values[-1]) and res.n == res.refinement[-1][0]
    assert {s["guess"] for s in res.starts} >= {"zero", "reference"}
    assert res.trajectory.signals["q1"].shape == res.trajectory.time.shape
    assert abs(res.trajectory.signals["q1"][0]) > 0.1  # starts off the path
    summary = res.summary()
    assert summary["bound"] == res.bound and summary["converged"] == res.converged


def test_a_user_path_and_pose():
    circle = (sm.cos(t_sym / 2), sm.sin(t_sym / 2))
    problem = OCPProblem.make(
        "sim1", "int_q2_sq", horizon=0.3, path=circle, plant_state=(0.9, 0.0, math.pi / 2, 0.5, 0.0)
    )
    sol = solve_ocp(problem, 8, "reference")
    assert sol.success
    res = resimulate(problem, sol.times, sol.torques)
    assert res.signals["q2"][0] == pytest.approx(-0.1, abs=1e-9)  # 0.1 m left of the path
    assert res.metrics["int_q2_sq"] == pytest.approx(sol.value, rel=5e-3)


def test_first_event():
    paper = SCENARIOS["sim1"].params
    assert first_event(paper) == 5.0
    assert first_event({**paper, "plant_uncertainty_time": 9.0}) == 8.0
    assert first_event({**paper, "uncertainty_time": 9.0, "friction_mode": "none"}) == 9.0
    assert first_event() == math.inf  # the plant alone has no events


@pytest.mark.parametrize(
    "kwargs, words",
    [
        ({"horizon": 6.0}, ["horizon", "6.0", "(0, 5]"]),
        ({"horizon": 4.0, "params": {"plant_uncertainty_time": 3.0}}, ["horizon", "(0, 3]"]),
        ({"horizon": 0.0}, ["horizon"]),
        ({"tau_max": -1.0}, ["tau_max", "-1.0", "> 0"]),
        ({"objective": "int_q4_sq"}, ["objective", "int_q4_sq", "int_q1_sq"]),
        ({"scenario": "sim3"}, ["scenario", "sim3", "sim1"]),
        ({"constraints": {"int_tau_sq": 1.0}}, ["constraints", "int_tau_sq"]),
        ({"constraints": {"int_tauR_sq": -1.0}}, ["constraints", ">= 0"]),
        ({"plant_state": (0, 0, 0)}, ["plant_state", "5 finite"]),
        ({"path": "sim9"}, ["path", "sim9"]),
    ],
)
def test_bad_input_is_refused_by_name(kwargs, words):
    kwargs = {"scenario": "sim1", "objective": "int_q1_sq", **kwargs}
    with pytest.raises(ValueError) as err:
        OCPProblem.make(kwargs.pop("scenario"), kwargs.pop("objective"), **kwargs)
    for word in words:
        assert word in str(err.value)


@pytest.mark.parametrize(
    "kwargs, word",
    [
        ({"n": 1}, "n = 1"),
        ({"max_n": 4, "n": 8}, "max_n"),
        ({"rtol": 0.0}, "rtol"),
        ({"guesses": ("clever",)}, "guesses"),
        ({"random_starts": 0}, "random_starts"),
        ({"refine_max_iter": 0}, "refine_max_iter"),
    ],
)
def test_bad_solver_options_are_refused_by_name(kwargs, word):
    with pytest.raises(ValueError, match=word):
        physical_limit("sim1", "int_q1_sq", horizon=0.2, **kwargs)


def test_grid_times():
    g = grid_times(2.0, 4)
    np.testing.assert_allclose(g, [0, 0.125, 0.5, 1.125, 2.0])
    np.testing.assert_allclose(grid_times(2.0, 4, grading=1.0), [0, 0.5, 1, 1.5, 2])
    with pytest.raises(ValueError, match="grading"):
        grid_times(2.0, 4, grading=0.5)


# The open choices measured in the light of the bound (wmr_control.studies.sensitivity).


def test_step_convergence_halves_until_settled():
    from wmr_control.studies.sensitivity import step_convergence

    rows = step_convergence(
        [("sim1", "asmc", {"switching": "sgn"})], first_step=5e-3, t_final=0.5, tol=0.02
    )
    steps = [r["step"] for r in rows]
    assert steps == [5e-3 / 2**k for k in range(len(steps))]
    assert rows[0]["change"] is None and not rows[0]["converged"]
    assert rows[-1]["converged"] and all(not r["converged"] for r in rows[:-1])
    for prev, row in zip(rows, rows[1:]):
        expected = max(abs(row["metrics"][k] / prev["metrics"][k] - 1) for k in row["metrics"])
        assert row["change"] == pytest.approx(expected)
    assert rows[-1]["change"] < 0.02


def test_gain0_sweep_changes_are_relative_to_the_first_gain():
    from wmr_control.studies.sensitivity import gain0_sweep

    rows = gain0_sweep((0.8, 2.0), runs=[("sim1", "oasmc")], t_final=1.0)
    assert [r["gain0"] for r in rows] == [0.8, 2.0]
    assert all(v == 0 for v in rows[0]["change"].values())
    first, second = rows[0]["metrics"], rows[1]["metrics"]
    for k, v in rows[1]["change"].items():
        assert v == pytest.approx(second[k] / first[k] - 1)
    # larger initial gains remove the initial heading error faster
    assert second["int_q3_sq"] < first["int_q3_sq"]


@pytest.mark.parametrize(
    "call, word",
    [
        (lambda s: s.step_convergence(first_step=0.0), "first_step"),
        (lambda s: s.step_convergence(tol=1.5), "tol"),
        (lambda s: s.gain0_sweep((1.0, -2.0)), "gains"),
    ],
)
def test_sensitivity_helpers_refuse_bad_input(call, word):
    import wmr_control.studies.sensitivity as sens

    with pytest.raises(ValueError, match=word):
        call(sens)


def test_switching_rows_use_the_converged_steps():
    from wmr_control.studies.sensitivity import SGN_STEP, SONTAG_STEP, VARIANTS

    rows = {v.name: v for v in VARIANTS}
    assert rows["tracking=sontag"].options["fixed_step"] == SONTAG_STEP
    assert rows["ASMC sgn"].options["fixed_step"] == SGN_STEP
    for step in (SONTAG_STEP, SGN_STEP):
        assert abs(0.01 / step - round(0.01 / step)) < 1e-9  # divides the output step


def test_a_variant_robot_matches_its_plant_block_and_re_simulates():
    variant = WMRVariant(payload=True, caster=True, unequal_wheel_radii=True)
    problem = OCPProblem.make("sim1", "int_q3_sq", horizon=0.4, variant=variant)
    rhs, _ = _model_functions(variant, "sim1")
    plant = wmr_plant(variant=variant)
    x, u = np.array([0.1, 0.2, 0.3, 0.5, 0.7]), np.array([3.0, -2.0])
    ours = np.asarray(rhs(*x, *u, 0.5, *[v for _, v in problem.physical])).ravel()[:5]
    np.testing.assert_allclose(ours, plant.dynamics(0.5, x, u, plant.params), rtol=1e-12)
    sol = solve_ocp(problem, 10, "reference")
    assert sol.success
    res = resimulate(problem, sol.times, sol.torques)
    assert res.metrics["int_q3_sq"] == pytest.approx(sol.value, rel=5e-3)


@pytest.mark.parametrize("variant", [WMRVariant(), WMRVariant(payload=True, caster=True)])
def test_casadi_model_is_the_declared_blocks(variant, rng):
    """The optimal-control dynamics come from the same declarations as the
    blocks: the plant block's rates and the posture error's squares, at random
    states, torques and times, to rounding."""
    from symbolic.wmr_model import wmr_model
    from wmr_control.blocks.plant import plant_parameters, wmr_plant
    from wmr_control.blocks.reference import posture_error_block, reference_generator
    from wmr_control.studies.optimal import _model_functions

    rhs, errors = _model_functions(variant, "sim2")
    plant = wmr_plant(variant=variant)
    reference, posture = reference_generator("sim2"), posture_error_block()
    pars = [plant_parameters(variant).param(n).default for n in wmr_model(variant).parameters]
    for _ in range(50):
        x, tau, t = rng.normal(size=5), rng.normal(size=2) * 5, rng.uniform(0, 5)
        got = np.array(rhs(*x, *tau, t, *pars)).ravel()
        ref = reference.output(t, [reference.initial_heading], [])
        q = posture.output(t, [], [*ref[:3], *x[:3]])
        want = [*plant.dynamics(t, x, tau), *(np.square(q)), *np.square(tau)]
        assert np.allclose(got, want, rtol=1e-12, atol=1e-12)
        assert np.allclose(np.array(errors(*x, t)).ravel(), q, rtol=1e-12, atol=1e-12)
