"""The reliability catalogue (docs/reliability.md): bad input and faults.

Groups: parameters; states and time grids; paths and expressions; numerical
faults; caches and shared state. Command line, files and concurrency are in
``test_reliability_files.py``; the behaviours of simulate/closed_loop that
are specified here for the lead's rework are in ``test_reliability_spec.py``.
Every row of the catalogue is one test id below.
"""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
import sympy as sm

from wmr_control.core.errors import SimulationError
from wmr_control.core.parameters import (
    Param,
    ParamSet,
    by_params,
    check_scalar,
    nearest_key,
)
from wmr_control.loop.closed_loop import closed_loop, initial_state
from wmr_control.loop.scenarios import SCENARIOS
from wmr_control.loop.simulate import simulate

PLANT0 = [-0.3, -0.1, np.radians(30), 1.0, 0.0]
T_SHORT = 0.05


@pytest.fixture(scope="module")
def bound_loop():
    """The paper's block loop, its initial state and the keys its blocks know."""
    loop = closed_loop("sim1", controller="oasmc")
    known = frozenset(k for blk in loop.syslist for k in blk.params) | frozenset(loop.params)
    return loop, initial_state(loop, PLANT0), known


# --------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------

BAD_PARAMETERS = [
    pytest.param({"plant_M": -1.0}, r"plant_M = -1\.0 is invalid: must be > 0", id="negative-mass"),
    pytest.param({"plant_M": 0.0}, r"plant_M = 0\.0 is invalid: must be > 0", id="zero-mass"),
    pytest.param({"plant_M": float("nan")}, r"plant_M = nan .*finite", id="nan-mass"),
    pytest.param({"plant_M": float("inf")}, r"plant_M = inf .*finite", id="inf-mass"),
    pytest.param({"plant_M": "heavy"}, r"plant_M = 'heavy' .*real number", id="string-mass"),
    pytest.param({"plant_M": True}, r"plant_M = True .*not a bool", id="bool-mass"),
    pytest.param(
        {"plant_M": [1.0, 2.0]}, r"plant_M = \[1\.0, 2\.0\] .*real number", id="list-mass"
    ),
    pytest.param({"plnt_M": 7.0}, r"'plnt_M'.*did you mean 'plant_M'", id="misspelt-prefix"),
    pytest.param({"plant_Mass": 7.0}, r"'plant_Mass'.*did you mean 'plant_M", id="misspelt-name"),
    pytest.param({"foo": 1.0}, r"unknown parameter 'foo': no block of this loop", id="unknown-key"),
    pytest.param({"M": 7.0}, r"unknown parameter 'M'.*did you mean '\w+_M'", id="bare-name"),
    pytest.param(
        {"kin_phi": 0.0}, r"kin_phi = 0\.0 is invalid: must be > 0", id="zero-boundary-layer"
    ),
    pytest.param({"kin_Xi": -0.5}, r"kin_Xi = -0\.5 is invalid", id="negative-rate"),
    pytest.param(
        {"plant_friction_mode": "sticky"},
        r"plant_friction_mode = 'sticky' is invalid: allowed values are",
        id="bad-choice",
    ),
    pytest.param({"oasmc_Q": np.eye(3)}, r"oasmc_Q = .*shape \(2, 2\)", id="matrix-shape"),
    pytest.param(
        {"oasmc_Q": [[1.0, np.nan], [np.nan, 1.0]]}, r"oasmc_Q = .*finite", id="matrix-nan"
    ),
    pytest.param(
        {"oasmc_R": [[1.0, 2.0], [0.0, 1.0]]}, r"oasmc_R = .*symmetric", id="matrix-asymmetric"
    ),
    pytest.param(
        {"oasmc_R": [[1.0, 0.0], [0.0, -1.0]]},
        r"oasmc_R = .*positive definite",
        id="matrix-indefinite",
    ),
    pytest.param(
        {"oasmc_alpha": 8}, r"oasmc_alpha = 8 is invalid: must be an odd", id="even-alpha"
    ),
    pytest.param(
        {"oasmc_alpha": 2.5},
        r"oasmc_alpha = 2\.5 is invalid: must be an odd",
        id="fractional-alpha",
    ),
    pytest.param(
        {"oasmc_alpha": 11, "oasmc_beta": 7}, r"1 < alpha/beta < 1\.5", id="exponent-out-of-range"
    ),
    pytest.param(
        {"plant_uncertainty_scale": -1.0}, r"plant_uncertainty_scale = -1\.0", id="negative-scale"
    ),
]


@pytest.mark.parametrize("params, message", BAD_PARAMETERS)
def test_bad_parameter_at_simulation_time_is_refused(bound_loop, params, message):
    loop, x0, _ = bound_loop
    with pytest.raises(ValueError, match=message):
        simulate(loop, x0, T_SHORT, params=params)


GOOD_PARAMETERS = [
    pytest.param({"plant_M": np.float32(7.0)}, id="numpy-float32"),
    pytest.param({"plant_M": np.int64(7)}, id="numpy-int64"),
    pytest.param({"oasmc_alpha": np.int64(9)}, id="numpy-int-odd"),
    pytest.param({"oasmc_Q": [[2.0, 0.0], [0.0, 1.0]]}, id="matrix-as-lists"),
]


@pytest.mark.parametrize("params", GOOD_PARAMETERS)
def test_good_parameter_forms_are_applied(bound_loop, params):
    loop, x0, _ = bound_loop
    res = simulate(loop, x0, T_SHORT, params=params)
    base = simulate(loop, x0, T_SHORT)
    assert np.all(np.isfinite(res["q1"]))
    if "plant_M" in params:  # applied, not ignored
        assert not np.allclose(res["v"], base["v"], rtol=0, atol=1e-12)


def test_unknown_key_at_closed_loop_is_refused():
    with pytest.raises(ValueError, match="plnt_M"):
        closed_loop("sim1", params={"plnt_M": 7.0})


def test_a_block_loop_knows_the_union_of_its_blocks_keys(bound_loop):
    """simulate refuses, for the whole loop, a key no block has (the union of
    the blocks' keys), and accepts every one of them."""
    loop, x0, known = bound_loop
    assert {"plant_M", "kin_phi", "oasmc_delta", "act_tau_max"} <= known
    res = simulate(loop, x0, T_SHORT, params={"kin_phi": 0.06, "act_tau_max": 14.0})
    assert np.all(np.isfinite(res["q1"]))
    with pytest.raises(ValueError, match="unknown parameter 'kin_phii'.*did you mean 'kin_phi'"):
        simulate(loop, x0, T_SHORT, params={"kin_phii": 0.06})


def test_user_block_bare_key_passes_when_a_block_of_the_loop_has_it():
    """A bare key of a user's block ("phi") is that block's in a loop that
    simulate evaluates (each declared block gets its own keys); alone, the
    kinematic block still refuses it as a bare name of its own."""
    from wmr_control.blocks.kinematic import kinematic_controller

    kin = kinematic_controller()
    u = np.zeros(kin.ninputs)
    u[kin.input_labels.index("vr")] = 1.0
    with pytest.raises(ValueError, match="'phi' needs its block prefix"):
        kin.output(0.0, [0.8, 0.8], u, params={"phi": 0.1})  # alone: a bare kinematic name
    loop = closed_loop("sim1", controller=_user_controller_with_phi())
    x0 = initial_state(loop, SCENARIOS["sim1"].plant_state)
    a = simulate(loop, x0, 0.5, params={"phi": 1.0}).metrics
    b = simulate(loop, x0, 0.5, params={"phi": 3.0}).metrics
    assert a["int_tauR_sq"] != pytest.approx(b["int_tauR_sq"], rel=1e-6)  # applied
    with pytest.raises(ValueError, match="unknown parameter 'phii'.*did you mean 'phi'"):
        simulate(loop, x0, 0.5, params={"phii": 0.1})


def _user_controller_with_phi():
    return ct.nlsys(
        None,
        lambda t, x, u, p: [p["phi"] * (u[2] - u[0])] * 2,
        inputs=["v", "psidot", "v_d"],
        outputs=["tau_R_cmd", "tau_L_cmd"],
        params={"phi": 2.0},
        name="user",
    )


@pytest.mark.parametrize(
    "key, known, expected",
    [
        ("plnt_M", ["plant_M", "nominal_M"], "plant_M"),
        ("M", ["plant_M", "kin_phi"], "plant_M"),
        ("zzz", ["plant_M"], None),
    ],
)
def test_nearest_key(key, known, expected):
    assert nearest_key(key, known) == expected


@pytest.mark.parametrize(
    "value, ok",
    [
        (np.float32(0.01), True),
        (np.int64(2), True),
        (2, True),
        (True, False),
        ("1", False),
        (None, False),
        (float("nan"), False),
        (1e400, False),
    ],
)
def test_check_scalar_accepts_numbers_and_numpy_scalars_only(value, ok):
    if ok:
        assert check_scalar("k", value) == pytest.approx(float(value))
    else:
        with pytest.raises(ValueError, match=r"^k = "):
            check_scalar("k", value)


# --------------------------------------------------------------------------
# States and time grids
# --------------------------------------------------------------------------

BAD_RUNS = [
    pytest.param({"t_final": 0.0}, ValueError, r"t_final = 0\.0 is invalid", id="t_final-zero"),
    pytest.param(
        {"t_final": -1.0}, ValueError, r"t_final = -1\.0 is invalid", id="t_final-negative"
    ),
    pytest.param(
        {"t_final": float("nan")}, ValueError, r"t_final = nan is invalid", id="t_final-nan"
    ),
    pytest.param(
        {"t_final": float("inf")}, ValueError, r"t_final = inf is invalid", id="t_final-inf"
    ),
    pytest.param({"t_final": "1"}, ValueError, r"t_final = '1' is invalid", id="t_final-string"),
    pytest.param({"dt": 0.0}, ValueError, r"dt = 0\.0 is invalid", id="dt-zero"),
    pytest.param(
        {"dt": 1.0}, ValueError, r"dt = 1\.0 is invalid: must be <= t_final", id="dt-beyond-t_final"
    ),
    pytest.param({"rtol": 0.0}, ValueError, r"rtol = 0\.0 is invalid", id="rtol-zero"),
    pytest.param({"atol": -1e-9}, ValueError, r"atol = -1e-09 is invalid", id="atol-negative"),
    pytest.param(
        {"max_rhs_calls": 0}, ValueError, r"max_rhs_calls = 0 is invalid", id="budget-zero"
    ),
    pytest.param(
        {"max_rhs_calls": 2.5}, ValueError, r"max_rhs_calls = 2\.5 is invalid", id="budget-float"
    ),
    pytest.param({"x0": "short"}, ValueError, r"x0: expected 18 states", id="x0-wrong-length"),
    pytest.param({"x0": "nan"}, SimulationError, r"non-finite state.*t = 0", id="x0-nan"),
]


@pytest.mark.parametrize("change, error, message", BAD_RUNS)
def test_bad_run_settings_are_refused(bound_loop, change, error, message):
    loop, x0, _ = bound_loop
    args = {"t_final": T_SHORT}
    args.update(change)
    if args.get("x0") == "short":
        args["x0"] = x0[:3]
    elif args.get("x0") == "nan":
        args["x0"] = np.where(np.arange(x0.size) == 0, np.nan, x0)
    else:
        args["x0"] = x0
    with pytest.raises(error, match=message):
        simulate(loop, args.pop("x0"), args.pop("t_final"), **args)


@pytest.mark.parametrize(
    "plant_state, message",
    [
        pytest.param([1.0, 2.0, 3.0], r"plant_state: need 5 finite values", id="plant-state-short"),
        pytest.param(
            [0, 0, 0, np.nan, 0], r"plant_state: need 5 finite values", id="plant-state-nan"
        ),
    ],
)
def test_bad_initial_robot_state_is_refused(bound_loop, plant_state, message):
    loop, _, _ = bound_loop
    with pytest.raises(ValueError, match=message):
        initial_state(loop, plant_state)


def test_the_paper_s_run_is_bit_for_bit_deterministic(bound_loop):
    loop, x0, _ = bound_loop
    a = simulate(loop, x0, 0.2)
    b = simulate(loop, x0, 0.2)
    for name in ("q1", "tau_R", "mu"):
        assert np.array_equal(a[name], b[name])


# --------------------------------------------------------------------------
# Paths and expressions
# --------------------------------------------------------------------------

t_plain = sm.Symbol("t")


def _signals_at(path, times=(0.0, 0.7, 3.1)):
    from wmr_control.blocks.reference import reference_generator

    ref = reference_generator(path, horizon=5.0)
    x = [ref.initial_heading]
    return np.array([ref.output(tt, x, []) for tt in times])


def test_user_symbol_t_without_assumptions_is_time():
    from symbolic.reference import sim1_path

    ours = _signals_at(sim1_path())
    theirs = _signals_at((sm.sin(0.6 * t_plain), sm.sin(1.2 * t_plain)))
    assert np.allclose(ours, theirs, rtol=1e-12, atol=1e-12)


def test_path_given_as_strings_is_parsed_safely():
    from symbolic.reference import sim1_path

    assert np.allclose(_signals_at(sim1_path()), _signals_at(("sin(0.6*t)", "sin(1.2*t)")))


BAD_PATHS = [
    pytest.param((sm.Abs(sm.sin(t_plain)), t_plain), r"Abs is not smooth", id="abs-path"),
    pytest.param((sm.sign(t_plain - 1) * t_plain, t_plain), r"sign is not smooth", id="sign-path"),
    pytest.param(("Max(t, 1)", "t"), r"Max is not smooth", id="max-path"),
    pytest.param(
        (sm.Symbol("a") * t_plain, t_plain),
        r"may depend on t only, found \['a'\]",
        id="extra-symbol",
    ),
    pytest.param(
        (sm.sqrt(t_plain - 1), t_plain), r"xr is NaN \(undefined\) at t = 0 s", id="nan-path"
    ),
    pytest.param(
        (sm.exp(100 * t_plain), t_plain), r"\(overflow\) at t = 2\.\d+ s", id="overflowing-path"
    ),
    pytest.param((0, 0), r"speed vanishes .* at t = 0\.0000 s", id="stationary-path"),
    pytest.param(
        ((t_plain - 1) ** 3, 0 * t_plain),
        r"speed vanishes .* at t = 1\.000\d s",
        id="stop-mid-path",
    ),
    pytest.param(("t", "zoo*t"), r"yr = .*zoo", id="complex-infinity"),
    pytest.param(("t", "x(t)"), r"a call of 'x'", id="undefined-function-string"),
]


@pytest.mark.parametrize("path, message", BAD_PATHS)
def test_bad_path_is_refused_with_its_reason(path, message):
    from wmr_control.blocks.reference import reference_generator

    with pytest.raises(ValueError, match=message):
        reference_generator(path, horizon=5.0)


@pytest.mark.parametrize(
    "path",
    [
        pytest.param({"x": 1}, id="dict-path"),
        pytest.param((1, 2, 3), id="three-coordinates"),
        pytest.param(object(), id="object-path"),
    ],
)
def test_path_of_the_wrong_kind_lists_the_allowed_forms(path):
    from wmr_control.blocks.reference import reference_generator

    with pytest.raises(TypeError, match="path must be 'sim1', 'sim2'"):
        reference_generator(path)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        pytest.param({"horizon": -1.0}, r"horizon = -1\.0 is invalid", id="negative-horizon"),
        pytest.param({"min_speed": 0.0}, r"min_speed = 0\.0 is invalid", id="zero-min-speed"),
        pytest.param(
            {"path": "sim3"}, r"path = 'sim3' is invalid: built-in paths are", id="unknown-path"
        ),
    ],
)
def test_bad_reference_options(kwargs, message):
    from wmr_control.blocks.reference import reference_generator

    with pytest.raises(ValueError, match=message):
        reference_generator(**kwargs)


def test_path_leaving_its_domain_after_the_horizon_is_a_simulation_error():
    from wmr_control.blocks.reference import reference_generator

    ref = reference_generator((t_plain, sm.sqrt(5 - t_plain)), horizon=1.0)
    with pytest.raises(SimulationError, match=r"cannot be evaluated .*domain") as err:
        ref.output(6.0, [ref.initial_heading], [])
    assert err.value.time == 6.0


def test_symbolic_reference_expressions_accept_plain_t_and_strings():
    from symbolic.reference import reference_expressions, t

    a = reference_expressions(sm.sin(t_plain), t_plain)
    b = reference_expressions("sin(t)", "t")
    assert sm.simplify(a["vr"] - b["vr"]) == 0
    assert a["vr"].free_symbols == {t}


# --------------------------------------------------------------------------
# Numerical faults
# --------------------------------------------------------------------------


def _scalar_system(rate, name):
    return ct.nlsys(
        lambda t, x, u, p: [rate(t, x[0])], None, inputs=0, states=["x"], outputs=["x"], name=name
    )


def test_nan_right_hand_side_is_a_simulation_error_with_time_and_signal():
    sys_ = _scalar_system(lambda t, x: np.nan if t > 0.5 else 1.0, "nan_rhs")
    with pytest.raises(SimulationError) as err:
        simulate(sys_, [1.0], 2.0)
    assert err.value.signal == "x" and 0 < err.value.time <= 0.6
    assert "non-finite" in str(err.value)


def test_nan_right_hand_side_under_rk4_is_a_simulation_error():
    sys_ = _scalar_system(lambda t, x: np.nan if t > 0.5 else 1.0, "nan_rhs_rk4")
    with pytest.raises(SimulationError, match="non-finite"):
        simulate(sys_, [1.0], 1.0, method="rk4", fixed_step=0.01, dt=0.01)


def test_exhausted_budget_is_a_simulation_error_naming_the_budget(bound_loop):
    loop, x0, _ = bound_loop
    with pytest.raises(SimulationError, match="max_rhs_calls = 10"):
        simulate(loop, x0, 1.0, max_rhs_calls=10)


def test_a_result_holds_no_nan(bound_loop):
    loop, x0, _ = bound_loop
    res = simulate(loop, x0, 0.3)
    for name, values in res.signals.items():
        assert np.all(np.isfinite(values)), name


def test_reference_speed_vanishing_during_a_run_is_a_simulation_error():
    from wmr_control.blocks.reference import reference_generator

    ref = reference_generator(((t_plain - 3) ** 3, 0 * t_plain), horizon=1.0)
    with pytest.raises(SimulationError, match="below min_speed") as err:
        ref.output(3.0, [ref.initial_heading], [])
    assert err.value.signal == "vr"


# --------------------------------------------------------------------------
# Caches and shared state
# --------------------------------------------------------------------------


def test_by_params_sees_a_dict_changed_in_place():
    calls = []
    fn = by_params(lambda p: calls.append(1) or p["a"] * 2)
    d = {"a": 1.0}
    assert fn(d) == 2.0 and fn(d) == 2.0 and len(calls) == 1  # cached
    d["a"] = 5.0
    assert fn(d) == 10.0
    d["b"] = 1.0
    fn(d)
    assert len(calls) == 3


def test_by_params_sees_an_array_changed_in_place():
    fn = by_params(lambda p: float(np.asarray(p["Q"]).sum()))
    d = {"Q": np.eye(2)}
    assert fn(d) == 2.0
    d["Q"][0, 0] = 10.0
    assert fn(d) == 11.0
    d["Q"] = [[1.0, 0.0], [0.0, 1.0]]
    assert fn(d) == 2.0
    d["Q"][0][0] = 3.0  # a nested list changed in place
    assert fn(d) == 4.0


def test_a_declared_block_misses_its_last_evaluation_after_an_in_place_change():
    """A declared block keeps its last evaluation (per thread) for the same
    time, state, input and parameters: a dict changed in place is new."""
    from wmr_control.blocks.plant import wmr_plant

    plant = wmr_plant()
    d = dict(plant.params)
    before = plant.dynamics(0.0, [0, 0, 0, 1.0, 0], [1.0, 1.0], params=d)[3]
    d["plant_M"] = 2 * d["plant_M"]
    after = plant.dynamics(0.0, [0, 0, 0, 1.0, 0], [1.0, 1.0], params=d)[3]
    assert after != pytest.approx(before, rel=1e-6)


def test_resolver_validates_a_dict_changed_in_place():
    resolve = ParamSet("p", [Param("x", 1.0, "m", "a length")]).resolver()
    d = {"p_x": 2.0}
    assert resolve(d)["x"] == 2.0
    d["p_x"] = -1.0
    with pytest.raises(ValueError, match=r"p_x = -1\.0 is invalid: must be > 0"):
        resolve(d)


def test_block_update_with_a_kept_dict_changed_in_place():
    from wmr_control.blocks.plant import wmr_plant

    plant = wmr_plant()
    params = dict(plant.params)
    x, u = [0.0, 0.0, 0.0, 1.0, 0.2], [1.0, 0.5]
    first = np.array(plant.updfcn(0.0, x, u, params))
    params["plant_M"] = 2 * params["plant_M"]
    second = np.array(plant.updfcn(0.0, x, u, params))
    assert not np.allclose(first[3], second[3])  # v' follows the new mass


def test_cached_model_matrices_cannot_be_poisoned():
    from symbolic.wmr_model import velocity_dynamics, wmr_model

    model = wmr_model()
    with pytest.raises(TypeError):
        model.mass_matrix[0, 0] = 0
    with pytest.raises(TypeError):
        model.forcing[0] = 0
    f, h, _ = velocity_dynamics(model)
    with pytest.raises(TypeError):
        h[0, 0] = 0
    with pytest.raises(TypeError):
        f[0] = 0
    assert wmr_model().mass_matrix[0, 0] != 0


def test_bound_blocks_do_not_affect_other_loops(bound_loop):
    fresh = closed_loop("sim1", controller="asmc")
    x0 = initial_state(fresh, PLANT0)
    res = simulate(fresh, x0, T_SHORT, params={"asmc_k": 3.0})
    assert np.all(np.isfinite(res["q1"]))


def test_reference_options_accept_numpy_scalars():
    from wmr_control.blocks.reference import reference_generator

    ref = reference_generator(
        (np.float32(0.5) * sm.sin(t_plain), np.int64(1) * t_plain),
        horizon=np.float32(5.0),
        min_speed=np.float64(1e-6),
    )
    assert np.all(np.isfinite(ref.output(1.0, [ref.initial_heading], [])))


def test_one_params_dict_serves_both_controllers():
    """The other built-in controller's keys are checked, not used; a typo of
    one is refused naming the nearest key."""
    loop = closed_loop("sim1", controller="oasmc")
    res = simulate(loop, initial_state(loop, PLANT0), T_SHORT, params={"asmc_k": 3.0})
    assert np.all(np.isfinite(res["q1"]))
    with pytest.raises(ValueError, match="did you mean 'asmc_k'"):
        simulate(loop, initial_state(loop, PLANT0), T_SHORT, params={"asmc_kk": 3.0})
