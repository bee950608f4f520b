"""The closed loop of Fig. 5: physics along trajectories, and the paper's runs.

Fast tests run a few seconds of Simulation I; the full 20 s runs of Section 3.3
(both scenarios, both controllers) are marked ``slow``.

Measured with the defaults (LSODA, rtol 1e-5, atol 1e-7; the C1 saturation
z(3 - z^2)/2 in the kinematic law, kin_saturation='smooth'; friction from 8 s as a
torque on each wheel, +25 % mass properties from 5 s), t_f = 20 s (|q_i| at 20 s):

=========== ====== ======= ======= ======= ======= ======= ======= =======
run         |q1|   |q2|    |q3|    int q1² int q2² int q3² int τR² int τL²
=========== ====== ======= ======= ======= ======= ======= ======= =======
sim1 OASMC  0.0008 0.0022  0.0089  0.120   0.124   0.165   58.0    56.9
sim1 ASMC   0.0010 0.0043  0.0028  2.40    2.02    1.24    50.8    48.9
sim2 OASMC  0.0005 0.149   0.0106  0.0247  0.569   0.278   24.5    24.6
sim2 ASMC   0.0004 0.291   0.0206  0.188   0.752   0.397   23.2    23.1
paper OASMC (Sim I / II, Table 3): int τR² 48.975 / 25.201, int τL² 50.498 / 28.975
paper ASMC  (Sim I / II, Table 3): int τR² 798.2 / 361.8,   int τL² 768.6 / 339.7
=========== ====== ======= ======= ======= ======= ======= ======= =======

The friction onset at 8 s stalls the robot (Coulomb torque 1.5 N m per wheel)
and both controllers lose and then recover the track; the ASMC much more
(int q1² 20 times the OASMC's in Sim I). Torque total variation sum|Δτ_R| +
sum|Δτ_L| on the 0.01 s grid: sim1 OASMC 62.6, ASMC (sat) 117.4; sim2 OASMC
18.2, ASMC 32.7. Over [0, 8] s of sim1: OASMC 18.8, switching ASMC (sgn, rk4 at
1e-3 s) 78.5. Peak torques 2.0-4.4 N m (< 15, the saturation is never active).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmr_control.blocks.metrics import METRIC_NAMES
from wmr_control.loop.closed_loop import CONTROLLERS, closed_loop, initial_state
from wmr_control.loop.scenarios import PAPER_TABLE3, SCENARIOS
from wmr_control.loop.simulate import run_scenario

TAU_MAX = 15.0
SIGMA = 0.8  # the default floor of every adaptive gain (kin_, oasmc_, asmc_sigma)
PHI_KIN = 0.05  # kin_phi, the kinematic boundary layer


def _tv(res):
    return float(np.abs(np.diff(res["tau_R"])).sum() + np.abs(np.diff(res["tau_L"])).sum())


def _kink_free(res, pad=3):
    """Samples away from the kinematic boundary-layer crossings |s_i| = phi. With the
    default C1 saturation z(3 - z^2)/2 the slope is continuous there but its derivative
    jumps (from -3 z/phi^2 to 0), so v_d_dot, psidot_d_dot, the torques and v_dot have a
    kink, which a central difference of v_d, v smears over one step (with the plain sat,
    kin_saturation='linear', they jump)."""
    ok = np.ones(res.time.size, dtype=bool)
    for sig in ("s1", "s2"):
        side = np.abs(res[sig]) > PHI_KIN
        for i in np.flatnonzero(side[1:] != side[:-1]):
            ok[max(0, i - pad) : i + pad + 2] = False
    return ok


def _gains(res):
    return [k for k in ("K1", "K2", "mu", "K_v", "K_psidot") if k in res.signals]


# --------------------------------------------------------------------------- fast
SHORT_DT = 5e-4


@pytest.fixture(scope="module")
def short_run():
    """Two seconds of Simulation I with the OASMC on a fine output grid, solved tightly
    so that finite differences of the output see the model, not the solver.

    The grid is fine because the truncation error of a central difference, h^2/6 times
    the third derivative, is large here: inside the boundary layer the C1 saturation has
    slope up to 1.5/phi and curvature 3/phi^2 (phi = 0.05), so the third derivative of
    v_d has a term 3 K1 (s1'/phi)^3. Measured max |gradient(psidot_d) - psidot_d_dot|
    off the crossings: 0.022 at h = 2 ms, 0.0055 at 1 ms, 0.0014 at 0.5 ms (falling as
    h^2: truncation, not the law).
    """
    return run_scenario("sim1", "oasmc", t_final=2.0, dt=SHORT_DT, rtol=1e-9, atol=1e-11)


def test_no_slip_constraint_along_the_trajectory(short_run):
    """y' cos psi - x' sin psi = 0 (no lateral slip of O) and x' cos psi + y' sin psi = v,
    with x', y' by central differences of the simulated positions, at every sample: the
    torque is continuous with the C1 saturation, so v and psidot are C1 (measured max
    errors on the 0.5 ms grid: lateral 1.4e-6 m/s, v 1.0e-5 m/s, psidot 3.2e-5 rad/s)."""
    r = short_run
    t, x, y, psi, v = r.time, r["x"], r["y"], r["psi"], r["v"]
    dt = t[2:] - t[:-2]
    xd, yd = (x[2:] - x[:-2]) / dt, (y[2:] - y[:-2]) / dt
    c, s = np.cos(psi[1:-1]), np.sin(psi[1:-1])
    lateral = yd * c - xd * s
    assert np.max(np.abs(lateral)) < 1e-4
    np.testing.assert_allclose(xd * c + yd * s, v[1:-1], atol=1e-4)
    np.testing.assert_allclose((psi[2:] - psi[:-2]) / dt, r["psidot"][1:-1], atol=1e-3)


def test_posture_error_signals_are_47_48(short_run):
    r = short_run
    dx, dy = r["xr"] - r["x"], r["yr"] - r["y"]
    c, s = np.cos(r["psi"]), np.sin(r["psi"])
    np.testing.assert_allclose(r["q1"], c * dx + s * dy, atol=1e-12)
    np.testing.assert_allclose(r["q2"], -s * dx + c * dy, atol=1e-12)
    np.testing.assert_allclose(np.angle(np.exp(1j * (r["psir"] - r["psi"]))), r["q3"], atol=1e-12)


def test_exact_derivatives_along_the_trajectory(short_run):
    """v_d_dot, psidot_d_dot (chain rule) equal the time derivative of v_d, psidot_d on
    the simulated trajectory; the plant's v_dot, psidot_dot that of v, psidot.

    Off the boundary-layer crossings (_kink_free) the measured worst relative errors
    are 1.1e-4 (all four); at the crossings the kink gives 2.8e-3, hence the mask."""
    r = short_run
    t = r.time
    ok = _kink_free(r)
    assert ok.mean() > 0.95
    ok[:5] = ok[-5:] = False
    for sig, der, tol in (
        ("v_d", "v_d_dot", 1e-3),
        ("psidot_d", "psidot_d_dot", 1e-3),
        ("v", "v_dot", 3e-3),
        ("psidot", "psidot_dot", 3e-3),
    ):
        fd = np.gradient(r[sig], t)[ok]
        scale = max(1.0, np.max(np.abs(r[der])))
        assert np.max(np.abs(fd - r[der][ok])) < tol * scale, sig


def test_cost_integrals_are_the_integrals(short_run):
    """Table 3 states equal trapezoidal integrals of the squared signals (measured
    relative differences on the 0.5 ms grid: q 1e-7 at most, torques 1.7e-6; with the
    plain sat, kin_saturation='linear', the torques jump and it is 2e-3)."""
    r = short_run
    for name, sig in zip(METRIC_NAMES, ("q1", "q2", "q3", "tau_R", "tau_L"), strict=True):
        integral = np.trapezoid(r[sig] ** 2, r.time)
        assert r.metrics[name] == pytest.approx(integral, rel=1e-4, abs=1e-9), name


def test_integral_sliding_variable_starts_at_zero(short_run):
    """s0='zero' (default): z(0) = x(0) so s(0) = 0, no reaching phase; 'paper': s(0) = a x(0)."""
    r = short_run
    assert r["s_v"][0] == 0.0 and r["s_psidot"][0] == 0.0
    paper = run_scenario("sim1", "oasmc", t_final=0.05, s0="paper")
    v0, w0 = SCENARIOS["sim1"].plant_state[3:]
    assert paper["s_v"][0] == pytest.approx(v0) and paper["s_psidot"][0] == pytest.approx(w0)


def _max_jumps(res, step=1):
    """max |tau(t_k+1) - tau(t_k)| of both torques, on every step-th output sample."""
    return max(float(np.abs(np.diff(res[sig][::step])).max()) for sig in ("tau_R", "tau_L"))


def test_torque_is_continuous_in_time(short_run):
    """With the C1 saturation (default) the commanded torque is continuous: its largest
    change between samples shrinks in proportion to the sampling step. Measured on
    the same run: 0.034 N m between 0.5 ms samples, 0.59 N m between 10 ms samples
    (ratio 0.058 for a step ratio 1/20; both at the s1 crossing of the layer,
    t = 1.166 s, where the torque is steepest)."""
    r = short_run
    step = 20  # 10 ms samples of the same solution
    fine, coarse = _max_jumps(r), _max_jumps(r, step)
    assert fine < 0.1
    assert fine < 2.0 / step * coarse


def test_linear_saturation_makes_the_torque_jump():
    """The finding the C1 saturation fixes, kept as a check: with the plain sat
    (kin_saturation='linear') the torque jumps when s1 enters the layer |s1| < phi
    (sim1, t = 1.166 s): v_d_dot contains the slope of sat, which jumps from 0 to 1/phi,
    and the feedforward u1 = h^-1(x_d' - f) passes the jump on. Measured: 2.40 N m
    between 1 ms samples, 2.28 between 10 ms samples: it does not shrink with the step."""
    r = run_scenario("sim1", "oasmc", t_final=1.3, dt=1e-3, params={"kin_saturation": "linear"})
    fine, coarse = _max_jumps(r), _max_jumps(r, 10)
    assert fine > 1.0
    assert fine > 0.5 * coarse
    i = int(np.argmax(np.abs(np.diff(r["tau_R"]))))
    assert abs(r["s1"][i + 1]) < PHI_KIN <= abs(r["s1"][i])  # between these two samples


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_gains_never_below_their_floor(controller):
    """Eq (21) as regularised: K1, K2, mu (or K_v, K_psidot) >= sigma all along."""
    r = run_scenario("sim1", controller, t_final=3.0)
    for k in _gains(r):
        assert r[k].min() >= SIGMA - 1e-12, k
    assert r["K1"].max() > SIGMA  # the kinematic gains did adapt upward


def test_gain0_starts_the_gains_higher():
    r = run_scenario("sim1", "oasmc", t_final=0.1, gain0=2.0)
    for k in _gains(r):
        assert r[k][0] == 2.0
    with pytest.raises(ValueError, match="gain0"):
        run_scenario("sim1", "oasmc", t_final=0.1, gain0=-1.0)


def test_actuator_saturation_bounds_the_torques():
    """With act_tau_max = 1 N m the commands exceed it and the applied torques do not."""
    r = run_scenario("sim1", "asmc", t_final=1.0, params={"act_tau_max": 1.0})
    assert max(np.abs(r["tau_R_cmd"]).max(), np.abs(r["tau_L_cmd"]).max()) > 1.0
    assert max(np.abs(r["tau_R"]).max(), np.abs(r["tau_L"]).max()) <= 1.0 + 1e-12
    np.testing.assert_allclose(r["tau_R"], np.clip(r["tau_R_cmd"], -1, 1), atol=1e-12)


def test_closed_loop_structure_and_validation():
    sys = closed_loop("sim1")
    assert list(sys.blocks) == ["reference", "kin", "oasmc", "act", "plant", "metrics"]
    assert sys.ninputs == 0
    for name in ("q1", "tau_R", "v_dot", "mu", "int_tauL_sq"):
        assert name in sys.output_labels
    asmc_sys = closed_loop("sim1", controller="asmc")
    assert "v_dot" not in asmc_sys.output_labels  # no accelerometer needed
    with pytest.raises(ValueError, match="controller = 'pid'"):
        closed_loop("sim1", controller="pid")
    import control as ct

    dummy = ct.nlsys(
        None, lambda t, x, u, p: [0.0], inputs=["v"], outputs=["tau_R_cmd"], name="half"
    )
    with pytest.raises(ValueError, match="tau_L_cmd"):
        closed_loop("sim1", controller=dummy)
    x0 = initial_state(sys, SCENARIOS["sim1"].plant_state)
    assert x0.shape == (sys.nstates,)
    with pytest.raises(ValueError, match="plant_state"):
        initial_state(sys, [0.0, 0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="s0 = 'initial'"):
        initial_state(sys, SCENARIOS["sim1"].plant_state, s0="initial")


def test_a_custom_dynamic_controller_takes_the_oasmcs_place():
    """Any block with tau_*_cmd outputs: a PD-like velocity loop closes the loop too."""
    import control as ct

    def out(t, x, u, p):
        v, w, vd, wd = u
        big_u1, big_u2 = 20.0 * (vd - v), 4.0 * (wd - w)
        return [(big_u1 + big_u2) / 2, (big_u1 - big_u2) / 2]

    ctrl = ct.nlsys(
        None,
        out,
        inputs=["v", "psidot", "v_d", "psidot_d"],
        outputs=["tau_R_cmd", "tau_L_cmd"],
        name="pd",
    )
    r = run_scenario("sim1", ctrl, t_final=2.0)
    assert r.settings["controller"] == "pd"
    assert np.all(np.isfinite(r["q1"])) and abs(r["q1"][-1]) < abs(r["q1"][0]) + 0.1


# --------------------------------------------------------------------------- slow
# paper_runs: the four 20 s runs of reproduce(), once per session (tests/conftest.py)


@pytest.mark.slow
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_sim1_converges(paper_runs, controller):
    """Simulation I: the robot recovers from the friction onset (8 s) and over the
    last 2 s both kinematic sliding variables are inside the boundary layer
    |s| < phi = 0.05 (s1 = q1 itself), |q2| < 0.03 m and |q3| < 0.05 rad.

    Measured maxima on [18, 20] s: OASMC |q1| 0.0020, |q2| 0.0037, |q3| 0.0114,
    |s2| 0.0096; ASMC 0.0137, 0.0055, 0.0182, 0.0159. Inside the layer the C1
    saturation gives s' = -K s (3 - s^2/phi^2)/(2 phi), so the layer is what bounds s
    once reached; the q2, q3 bounds leave a factor 2.7-8 of margin.
    """
    r = paper_runs[("sim1", controller)]
    late = r.time >= 18.0
    assert np.abs(r["s1"][late]).max() < PHI_KIN
    assert np.abs(r["s2"][late]).max() < PHI_KIN
    assert np.abs(r["q1"][late]).max() < PHI_KIN
    assert np.abs(r["q2"][late]).max() < 0.03
    assert np.abs(r["q3"][late]).max() < 0.05
    # |q(0)| = (0.310, 0.063, 0.584): q1 and q3 reduced tenfold at least
    q0 = np.abs([r["q1"][0], r["q2"][0], r["q3"][0]])
    np.testing.assert_allclose(q0, [0.310, 0.063, 0.584], atol=1e-3)
    assert abs(r["q1"][-1]) < 0.1 * q0[0] and abs(r["q3"][-1]) < 0.1 * q0[2]


@pytest.mark.slow
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_sim2_converges_slowly_in_q2(paper_runs, controller):
    """Simulation II: q2 decays slowly. On s2 = 0, q3 = -atan(q2 vr), so
    q2' = vr sin q3 - q1 u2 ~ -vr^2 q2 with vr ~ 0.07 m/s: a time constant of
    about 1/vr^2 ~ 200 s. Before the friction onset (on [2, 7.9] s) |q2| is
    non-increasing and its logarithmic decay rate is within [0.7, 1.3] vr^2
    (measured 0.93 OASMC, 1.00 ASMC). The friction then stalls the slow robot
    and q2 moves again; at 20 s |q1| < 0.01 m, |q3| < 0.05 rad, |s2| < phi and
    |q2| < 0.35 m (measured 0.149 OASMC, 0.291 ASMC)."""
    r = paper_runs[("sim2", controller)]
    window = (r.time >= 2.0) & (r.time <= 7.9)
    q2 = np.abs(r["q2"][window])
    assert np.all(np.diff(q2) <= 1e-6)
    span = r.time[window][-1] - r.time[window][0]
    rate = math.log(q2[0] / q2[-1]) / span
    vr_sq = float(np.mean(r["vr"][window] ** 2))
    assert 0.7 * vr_sq < rate < 1.3 * vr_sq
    assert abs(r["q1"][-1]) < 0.01
    assert abs(r["q3"][-1]) < 0.05
    assert abs(r["s2"][-1]) < PHI_KIN
    assert abs(r["q2"][-1]) < 0.35
    # q3 is slaved to q2 on the surface: q3 = -atan(q2 vr) up to the layer
    np.testing.assert_allclose(r["q3"][-1], -math.atan(r["q2"][-1] * r["vr"][-1]), atol=PHI_KIN)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["sim1", "sim2"])
def test_torques_within_limits_and_smooth(paper_runs, scenario):
    """|tau| <= 15 N m everywhere, gains >= sigma; the OASMC torque's total variation
    is bounded (measured 62.6 sim1, 18.2 sim2) and below the ASMC's (117.4, 32.7)."""
    bound = {"sim1": 100.0, "sim2": 40.0}[scenario]
    for c in CONTROLLERS:
        r = paper_runs[(scenario, c)]
        assert np.abs(r["tau_R"]).max() <= TAU_MAX and np.abs(r["tau_L"]).max() <= TAU_MAX
        for k in _gains(r):
            assert r[k].min() >= SIGMA - 1e-12, k
    tv_o = _tv(paper_runs[(scenario, "oasmc")])
    tv_a = _tv(paper_runs[(scenario, "asmc")])
    assert tv_o < bound
    assert tv_o < tv_a


@pytest.mark.slow
def test_table3_ordering(paper_runs):
    """The ordering the defaults give (values in the module doc): the OASMC has the
    smaller error integrals int q1^2, q2^2, q3^2 in both simulations, for torque
    integrals within 25 % of the ASMC's (the ASMC's are 12-14 % lower in Sim I,
    5-6 % in Sim II). The OASMC's torque integrals are within 25 % of the paper's
    Table 3 (measured +18.5 %, +12.7 % in Sim I; -2.6 %, -15.2 % in Sim II); the
    paper's headline, the ASMC needing ~16 times more torque, is not reproduced (our
    ASMC: 50.8 and 23.2 against the paper's 798 and 362)."""
    for sc in ("sim1", "sim2"):
        o, a = paper_runs[(sc, "oasmc")].metrics, paper_runs[(sc, "asmc")].metrics
        print(sc, "oasmc", {k: round(v, 5) for k, v in o.items()})
        print(sc, "asmc ", {k: round(v, 5) for k, v in a.items()})
        assert set(o) == set(METRIC_NAMES)
        for k in ("int_q1_sq", "int_q2_sq", "int_q3_sq"):
            assert o[k] < a[k], k
        for k in ("int_tauR_sq", "int_tauL_sq"):
            assert 0.8 < o[k] / a[k] < 1.25, k
            assert o[k] == pytest.approx(PAPER_TABLE3[sc]["oasmc"][k], rel=0.25), k
        assert all(v > 0 for v in (*o.values(), *a.values()))


@pytest.mark.slow
def test_oasmc_smoother_than_switching_asmc():
    """Before the friction onset (on [0, 8] s of Simulation I) the OASMC torque's total
    variation (18.8 measured) is well below that of the ASMC with a true sgn (78.5,
    rk4 on 1e-3 s): < 0.3 times (0.24). Over the whole 10 s (43.3 vs 97.6) < 0.6
    times (0.44): from 8 s the OASMC's recovery from the stall moves its torque more
    (24.5 against 19.1 on [8, 10] s)."""
    oasmc = run_scenario("sim1", "oasmc", t_final=10.0)
    sgn = run_scenario("sim1", "asmc", switching="sgn", t_final=10.0)
    assert sgn.settings["method"] == "rk4" and sgn.settings["fixed_step"] == 1e-3
    np.testing.assert_allclose(sgn.time, oasmc.time)
    before = oasmc.time <= 8.0

    def tv(res, mask):
        return sum(float(np.abs(np.diff(res[k][mask])).sum()) for k in ("tau_R", "tau_L"))

    assert tv(oasmc, before) < 0.3 * tv(sgn, before)
    assert _tv(oasmc) < 0.6 * _tv(sgn)
    assert np.abs(sgn["tau_R"]).max() <= TAU_MAX


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["sim1", "sim2"])
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_table3_converged_in_rtol(paper_runs, scenario, controller):
    """rtol 1e-5 -> 1e-6 (atol 1e-7 -> 1e-8) changes every Table 3 entry by < 1 %
    (measured 1.9e-4 at most, sim1 OASMC). The coarse run is the session's
    paper run (the defaults are rtol 1e-5, atol 1e-7)."""
    from wmr_control.loop.simulate import DEFAULT_SOLVER

    assert (DEFAULT_SOLVER["rtol"], DEFAULT_SOLVER["atol"]) == (1e-5, 1e-7)
    coarse = paper_runs[(scenario, controller)]
    fine = run_scenario(scenario, controller, rtol=1e-6, atol=1e-8, compiled=True)
    assert fine.rhs_calls > coarse.rhs_calls  # the tolerance really was applied
    for k, v in fine.metrics.items():
        assert coarse.metrics[k] == pytest.approx(v, rel=1e-2), k


def test_closed_loop_with_a_sample_time_is_the_sampled_loop_and_converges():
    """closed_loop(sample_time=Ts): the laws sampled, the plant continuous;
    at 1 ms it is within 2 % of the continuous loop (first-order convergence,
    docs/embedded.md)."""
    from wmr_control.loop.simulate import simulate

    sampled = closed_loop("sim1", sample_time=1e-3)
    continuous = closed_loop("sim1", fused=True, compiled=False)
    plant = SCENARIOS["sim1"].plant_state
    a = simulate(sampled, initial_state(sampled, plant), 2.0).metrics
    b = simulate(
        continuous, initial_state(continuous, plant), 2.0, method="RK45", rtol=1e-8
    ).metrics
    for key in b:
        assert a[key] == pytest.approx(b[key], rel=2e-2), key
    coarse = simulate(closed_loop("sim1", sample_time=2e-2), initial_state(sampled, plant), 2.0)
    assert coarse.metrics["int_q1_sq"] != pytest.approx(a["int_q1_sq"], rel=1e-3)
