"""The discrete controller from declarations: forward Euler of the declared
rates, delay states, python-control's discrete block, and the robot's
controller equal to the continuous blocks at a sample."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
import sympy as sm

from wmr_control.core.parameters import Param, ParamSet
from wmr_control.engine.declaration import TIME, BlockSpec, Declaration, Guard, signal_symbols
from wmr_control.engine.discrete import (
    SAMPLE_TIME_KEY,
    difference_spec,
    discrete_program,
    discrete_system,
)

PI = ParamSet(
    "pi", [Param("kp", 2.0, "-", "proportional gain"), Param("ki", 1.0, "1/s", "integral gain")]
)


def _pi_build():
    s = signal_symbols(["y", "r", "i"])
    e = s["r"] - s["y"]
    return Declaration(
        "pi",
        inputs=("y", "r"),
        states=("i",),
        outputs=("u",),
        output_exprs=(PI.symbol("kp") * e + PI.symbol("ki") * s["i"],),
        rate_exprs=(e * (1 + s["i"] ** 2),),
        symbols=s,
        params=PI,
        guards=(Guard(1 - sm.Abs(e), "error too big", "u"),),
    )


PI_SPEC = BlockSpec("pi", PI, _pi_build)


def _toy(ts=0.1):
    dp = discrete_program(
        [("pi", PI_SPEC, None), ("diff", difference_spec(("y",)), None)], external=["y", "r"]
    )
    return dp, discrete_system(dp, ts)


def test_state_update_is_forward_euler_of_the_declared_rates(rng):
    from wmr_control.engine.blocksystem import declared_block

    ts = 0.05
    dp, sys = _toy(ts)
    assert sys.dt == ts and sys.isdtime(strict=True)
    assert dp.state_labels == ["pi_i", "diff_y_prev"]
    # the difference block is discrete: y_prev[k+1] = y[k], starting at the first y
    assert difference_spec(("y",)).default.discrete
    assert str(dp.initial["diff_y_prev"]) == "u_y" and dp.initial["pi_i"] == 0
    cont = declared_block(PI_SPEC)
    for _ in range(50):
        i, y_prev = rng.normal(size=2)
        y, r = rng.uniform(-0.4, 0.4, size=2)
        nxt = sys.dynamics(0.0, [i, y_prev], [y, r])
        rate = cont.dynamics(0.0, [i], [y, r])[0]
        assert nxt[0] == pytest.approx(i + ts * rate, rel=1e-15, abs=1e-15)
        assert nxt[1] == y  # a delay state: exactly the last sample
        out = sys.output(0.0, [i, y_prev], [y, r])
        assert out[0] == pytest.approx(cont.output(0.0, [i], [y, r])[0], rel=1e-15)
        assert out[1] == pytest.approx((y - y_prev) / ts, rel=1e-15)


def test_python_control_simulates_the_discrete_block():
    dp, sys = _toy(0.1)
    t = np.arange(0, 2.0, 0.1)
    y = 0.3 * np.sin(t)
    r = np.full_like(t, 0.2)
    resp = ct.input_output_response(sys, t, [y, r], [0.0, 0.0])
    x = np.array([0.0, 0.0])
    for k in range(len(t)):
        np.testing.assert_allclose(resp.outputs[:, k], sys.output(t[k], x, [y[k], r[k]]))
        x = np.asarray(sys.dynamics(t[k], x, [y[k], r[k]]))


def test_guard_raises_with_time_and_signal():
    from wmr_control.core.errors import SimulationError

    _, sys = _toy(0.1)
    with pytest.raises(SimulationError, match="error too big") as info:
        sys.output(0.3, [0.0, 0.0], [0.0, 2.0])
    assert info.value.time == pytest.approx(0.3)


def test_parameters_are_validated_naming_key_value_and_range():
    dp, _ = _toy()
    with pytest.raises(ValueError, match=r"pi_kp = -1.0 is invalid: must be > 0"):
        discrete_system(dp, 0.1, {"pi_kp": -1.0})
    with pytest.raises(ValueError, match=r"unknown parameter 'pi_kq' for the discrete"):
        discrete_system(dp, 0.1, {"pi_kq": 1.0})
    with pytest.raises(ValueError, match=r"sample_time = 0.0 is invalid: must be > 0"):
        discrete_system(dp, 0.0)
    with pytest.raises(ValueError, match="must equal sample_time"):
        discrete_system(dp, 0.1, {SAMPLE_TIME_KEY: 0.2})
    sys = discrete_system(dp, 0.1)
    with pytest.raises(ValueError, match="this discrete block has dt = 0.1"):
        sys.output(0.0, [0.0, 0.0], [0.0, 0.0], params={SAMPLE_TIME_KEY: 0.2})
    with pytest.raises(ValueError, match="method = 'rk4' is invalid"):
        discrete_program([("pi", PI_SPEC, None)], external=["y", "r"], method="rk4")


def test_a_law_of_time_is_refused():
    def build():
        s = signal_symbols(["y"])
        return Declaration(
            "clock", inputs=("y",), outputs=("u",), output_exprs=(s["y"] * TIME,), symbols=s
        )

    with pytest.raises(ValueError, match="depends on the time t"):
        discrete_program(
            [("clock", BlockSpec("clock", ParamSet("", []), build), None)], external=["y"]
        )


# -- the robot's controller --------------------------------------------------------------

REF = dict(
    xr=0.3, yr=-0.2, psir=0.4, vr=1.1, vr_dot=0.2, psidot_r=0.5, vr_ddot=-0.3, psidot_r_dot=0.1
)
MEAS = dict(x=0.25, y=-0.15, psi=0.3, v=1.0, psidot=0.4)


@pytest.mark.parametrize("controller", ["oasmc", "asmc"])
def test_robot_controller_equals_the_continuous_blocks_at_a_sample(controller):
    """Outputs at t_k equal the continuous blocks' (the OASMC fed v_dot by the
    backward difference), and x[k+1] = x[k] + Ts x'."""
    from wmr_control.blocks.kinematic import kinematic_controller
    from wmr_control.loop.sampled import discrete_controller

    ts = 0.004
    ctrl = discrete_controller(controller, sample_time=ts)
    dp = ctrl.program
    u = [{**REF, **MEAS}[n] for n in ctrl.input_labels]
    x = {
        "kin_K1": 0.9,
        "kin_K2": 1.1,
        "oasmc_z_v": 0.97,
        "oasmc_z_psidot": 0.42,
        "oasmc_u2_U1": 0.3,
        "oasmc_u2_U2": -0.2,
        "oasmc_mu": 0.85,
        "diff_v_prev": 0.99,
        "diff_psidot_prev": 0.41,
        "asmc_K_v": 0.9,
        "asmc_K_psidot": 1.2,
    }
    xk = [x[s] for s in dp.state_labels]
    out = dict(zip(ctrl.output_labels, ctrl.output(0.0, xk, u)))
    nxt = dict(zip(dp.state_labels, ctrl.dynamics(0.0, xk, u)))

    kin = kinematic_controller()
    ku = [{**REF, **MEAS}[n] for n in kin.input_labels]
    kx = [x["kin_K1"], x["kin_K2"]]
    kout = dict(zip(kin.output_labels, kin.output(0.0, kx, ku)))
    for name, value in kout.items():
        assert out[name] == pytest.approx(value, rel=1e-12, abs=1e-12), name
    for s, rate in zip(("K1", "K2"), kin.dynamics(0.0, kx, ku)):
        assert nxt[f"kin_{s}"] == pytest.approx(x[f"kin_{s}"] + ts * rate, rel=1e-14)

    if controller == "oasmc":
        from wmr_control.blocks.composite import wmr_oasmc

        dyn = wmr_oasmc()
        accel = {
            "v_dot": (MEAS["v"] - x["diff_v_prev"]) / ts,
            "psidot_dot": (MEAS["psidot"] - x["diff_psidot_prev"]) / ts,
        }
        assert out["v_dot"] == pytest.approx(accel["v_dot"], rel=1e-14)
    else:
        from wmr_control.blocks.asmc import wmr_asmc

        dyn = wmr_asmc()
        accel = {}
    signals = {**MEAS, **kout, **accel}
    du = [signals[n] for n in dyn.input_labels]
    dx = [x[f"{controller}_{s}"] for s in dyn.state_labels]
    dout = dict(zip(dyn.output_labels, dyn.output(0.0, dx, du)))
    for name, value in dout.items():
        key = name if name in out else None
        assert key is not None, name
        assert out[key] == pytest.approx(value, rel=1e-10, abs=1e-10), name
    for s, rate in zip(dyn.state_labels, dyn.dynamics(0.0, dx, du)):
        label = f"{controller}_{s}"
        assert nxt[label] == pytest.approx(x[label] + ts * rate, rel=1e-12, abs=1e-14), label
    if controller == "oasmc":
        assert nxt["diff_v_prev"] == MEAS["v"] and nxt["diff_psidot_prev"] == MEAS["psidot"]


def test_options_select_the_program_and_a_different_one_is_refused():
    from wmr_control.loop.sampled import discrete_controller

    ctrl = discrete_controller("asmc", sample_time=0.01, params={"kin_saturation": "linear"})
    assert ctrl.params["kin_saturation"] == "linear"
    assert ctrl.program.blocks[0][2] == ("exact", "linear")
    with pytest.raises(ValueError, match="kin_saturation = 'smooth' differs from the option"):
        discrete_system(ctrl.program, 0.01, {"kin_saturation": "smooth"})


def test_filter_mode_needs_a_sample_time_below_twice_its_time_constant():
    from wmr_control.loop.sampled import discrete_controller

    ctrl = discrete_controller("oasmc", sample_time=0.005, sdot="filter")
    assert "oasmc_w_v" in ctrl.state_labels and "diff_v_prev" not in ctrl.state_labels
    with pytest.raises(
        ValueError, match=r"sample_time/oasmc_T_f = 0.02/0.01 = 2 is invalid: .*sdot='filter'"
    ):
        discrete_controller("oasmc", sample_time=0.02, sdot="filter")
    with pytest.raises(ValueError, match="controller = 'pid' is invalid"):
        discrete_controller("pid", sample_time=0.01)
