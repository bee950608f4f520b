"""The closed loop of Fig. 5: physics along trajectories, and the paper's runs.

Fast tests run a few seconds of Simulation I; the full 20 s runs of Section 3.3
(both scenarios, both controllers) are marked ``slow``.

Measured with the default solver (RK45, rtol 1e-5, atol 1e-7), t_f = 20 s:

=========== ====== ======= ======= ======= ======= ======= =======
run          |q1|   |q2|    |q3|   int q1² int q2² int q3² int τR² int τL²
=========== ====== ======= ======= ======= ======= ======= =======
sim1 OASMC  0.0019 0.0016  0.0115  0.0728  0.0231  0.1004  2.333   2.153
sim1 ASMC   0.0015 0.0035  0.0029  0.0285  0.0747  0.1486  2.937   2.797
sim2 OASMC  0.0003 0.174   0.0124  0.0205  0.656   0.279   0.153   0.211
sim2 ASMC   0.0007 0.075   0.0052  0.0114  0.122   0.394   0.458   0.493
=========== ====== ======= ======= ======= ======= ======= =======

Torque total variation sum|Δτ_R| + sum|Δτ_L| on the 0.01 s grid: sim1 OASMC 40.7,
ASMC (sat) 49.8; sim2 OASMC 12.7, ASMC 16.1; over 10 s of sim1 OASMC 25.5 and the
switching ASMC (sgn, rk4 at 1e-3 s) 139.8. Peak torques 3.2-4.0 N m (< 15).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmr_control.closed_loop import CONTROLLERS, closed_loop, initial_state
from wmr_control.metrics import METRIC_NAMES
from wmr_control.scenarios import SCENARIOS
from wmr_control.simulate import run_scenario

TAU_MAX = 15.0
SIGMA = 0.8  # the default floor of every adaptive gain (kin_, oasmc_, asmc_sigma)
PHI_KIN = 0.05  # kin_phi, the kinematic boundary layer


def _tv(res):
    return float(np.abs(np.diff(res["tau_R"])).sum() + np.abs(np.diff(res["tau_L"])).sum())


def _kink_free(res, pad=3):
    """Samples away from the kinematic boundary-layer crossings |s_i| = phi, where the
    slope of sat jumps, so v_d_dot, psidot_d_dot, the torques and v_dot jump too."""
    ok = np.ones(res.time.size, dtype=bool)
    for sig in ("s1", "s2"):
        side = np.abs(res[sig]) > PHI_KIN
        for i in np.flatnonzero(side[1:] != side[:-1]):
            ok[max(0, i - pad) : i + pad + 2] = False
    return ok


def _gains(res):
    return [k for k in ("K1", "K2", "mu", "K_v", "K_psidot") if k in res.signals]


# --------------------------------------------------------------------------- fast
@pytest.fixture(scope="module")
def short_run():
    """Two seconds of Simulation I with the OASMC on a fine output grid."""
    return run_scenario("sim1", "oasmc", t_final=2.0, dt=0.002)


def test_no_slip_constraint_along_the_trajectory(short_run):
    """y' cos psi - x' sin psi = 0 (no lateral slip of O) and x' cos psi + y' sin psi = v,
    with x', y' by central differences of the simulated positions."""
    r = short_run
    t, x, y, psi, v = r.time, r["x"], r["y"], r["psi"], r["v"]
    dt = t[2:] - t[:-2]
    xd, yd = (x[2:] - x[:-2]) / dt, (y[2:] - y[:-2]) / dt
    c, s = np.cos(psi[1:-1]), np.sin(psi[1:-1])
    lateral = yd * c - xd * s
    assert np.max(np.abs(lateral)) < 1e-4
    # (v is only C0 where the torque jumps, see _kink_free: skip those samples)
    ok = _kink_free(r)[1:-1]
    assert ok.mean() > 0.95
    np.testing.assert_allclose((xd * c + yd * s)[ok], v[1:-1][ok], atol=1e-4)
    np.testing.assert_allclose((psi[2:] - psi[:-2])[ok] / dt[ok], r["psidot"][1:-1][ok], atol=1e-3)


def test_posture_error_signals_are_47_48(short_run):
    r = short_run
    dx, dy = r["xr"] - r["x"], r["yr"] - r["y"]
    c, s = np.cos(r["psi"]), np.sin(r["psi"])
    np.testing.assert_allclose(r["q1"], c * dx + s * dy, atol=1e-12)
    np.testing.assert_allclose(r["q2"], -s * dx + c * dy, atol=1e-12)
    np.testing.assert_allclose(np.angle(np.exp(1j * (r["psir"] - r["psi"]))), r["q3"], atol=1e-12)


def test_exact_derivatives_along_the_trajectory(short_run):
    """v_d_dot, psidot_d_dot (chain rule) equal the time derivative of v_d, psidot_d on
    the simulated trajectory; the plant's v_dot, psidot_dot that of v, psidot."""
    r = short_run
    t = r.time
    ok = _kink_free(r)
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
    """Table 3 states equal trapezoidal integrals of the squared signals (the torques
    jump at boundary-layer crossings, which the trapezoidal rule smears: 2 %)."""
    r = short_run
    for name, sig in zip(METRIC_NAMES, ("q1", "q2", "q3", "tau_R", "tau_L"), strict=True):
        integral = np.trapezoid(r[sig] ** 2, r.time)
        rel = 2e-2 if sig.startswith("tau") else 1e-4
        assert r.metrics[name] == pytest.approx(integral, rel=rel, abs=1e-9), name


def test_integral_sliding_variable_starts_at_zero(short_run):
    """s0='zero' (default): z(0) = x(0) so s(0) = 0, no reaching phase; 'paper': s(0) = a x(0)."""
    r = short_run
    assert r["s_v"][0] == 0.0 and r["s_psidot"][0] == 0.0
    paper = run_scenario("sim1", "oasmc", t_final=0.05, s0="paper")
    v0, w0 = SCENARIOS["sim1"].plant_state[3:]
    assert paper["s_v"][0] == pytest.approx(v0) and paper["s_psidot"][0] == pytest.approx(w0)


@pytest.mark.xfail(
    strict=True,
    reason="FINDING: the commanded torque jumps (2.4 N m at t = 1.166 s in sim1) when a "
    "kinematic sliding variable enters the boundary layer |s| < phi: v_d_dot, psidot_d_dot "
    "contain the slope of sat, which jumps from 0 to 1/phi, and the feedforward "
    "u1 = h^-1(x_d' - f) passes the jump to the torque",
)
def test_torque_is_continuous_in_time(short_run):
    """Between 2 ms samples a continuous torque moves by ~0.1 N m at most here."""
    r = short_run
    for sig in ("tau_R", "tau_L"):
        assert np.max(np.abs(np.diff(r[sig]))) < 0.5, sig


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
    assert list(sys.blocks) == ["reference", "kinematic", "oasmc", "actuator", "wmr", "metrics"]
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
@pytest.fixture(scope="module")
def paper_runs():
    return {(sc, c): run_scenario(sc, c) for sc in ("sim1", "sim2") for c in CONTROLLERS}


@pytest.mark.slow
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_sim1_converges(paper_runs, controller):
    """Simulation I: over the last 5 s |q1| < 0.01 m, |q2| < 0.02 m, |q3| < 0.05 rad and
    both sliding variables stay inside the kinematic boundary layer |s| < phi = 0.05.

    Measured maxima on [15, 20] s: OASMC 0.0021, 0.0042, 0.0136; ASMC 0.0018,
    0.0040, 0.021. The boundary layer is what bounds s1 = q1 and s2 = q3 +
    atan(q2 vr) once reached (sat = s/phi makes s' = -K s/phi inside); the bounds
    leave a factor 2-5 of margin for solver and platform differences.
    """
    r = paper_runs[("sim1", controller)]
    late = r.time >= 15.0
    assert np.abs(r["q1"][late]).max() < 0.01
    assert np.abs(r["q2"][late]).max() < 0.02
    assert np.abs(r["q3"][late]).max() < 0.05
    assert np.abs(r["s1"][late]).max() < PHI_KIN
    assert np.abs(r["s2"][late]).max() < PHI_KIN
    # a tenfold reduction at least from |q(0)| = (0.310, 0.063, 0.584)
    q0 = np.abs([r["q1"][0], r["q2"][0], r["q3"][0]])
    np.testing.assert_allclose(q0, [0.310, 0.063, 0.584], atol=1e-3)
    assert np.all(np.abs([r["q1"][-1], r["q2"][-1], r["q3"][-1]]) < 0.1 * q0)


@pytest.mark.slow
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_sim2_converges_slowly_in_q2(paper_runs, controller):
    """Simulation II: |q1(20)| < 0.01 m, |q3(20)| < 0.05 rad, |s2| < phi, but q2 decays
    slowly: on s2 = 0, q3 = -atan(q2 vr), so q2' = vr sin q3 - q1 u2 ~ -vr^2 q2 with
    vr ~ 0.07 m/s: a time constant of about 1/vr^2 ~ 200 s. Hence |q2(20)| < 0.2 m
    (measured 0.174 OASMC, 0.075 ASMC), |q2| non-increasing on [5, 20] s, and its
    logarithmic decay rate within [0.5, 1.2] vr^2 (measured 0.90 and 0.74 vr^2; the
    q1 u2 term slows it)."""
    r = paper_runs[("sim2", controller)]
    assert abs(r["q1"][-1]) < 0.01
    assert abs(r["q3"][-1]) < 0.05
    assert abs(r["s2"][-1]) < PHI_KIN
    assert abs(r["q2"][-1]) < 0.2
    after = r.time >= 5.0
    q2 = np.abs(r["q2"][after])
    assert np.all(np.diff(q2) <= 1e-6)
    rate = math.log(q2[0] / q2[-1]) / (r.time[-1] - 5.0)
    vr_sq = float(np.mean(r["vr"][after] ** 2))
    assert 0.5 * vr_sq < rate < 1.2 * vr_sq
    # q3 is slaved to q2 on the surface: q3 = -atan(q2 vr) up to the layer
    np.testing.assert_allclose(r["q3"][-1], -math.atan(r["q2"][-1] * r["vr"][-1]), atol=PHI_KIN)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["sim1", "sim2"])
def test_torques_within_limits_and_smooth(paper_runs, scenario):
    """|tau| <= 15 N m everywhere; the OASMC torque's total variation is bounded
    (measured 40.7 sim1, 12.7 sim2) and no larger than the ASMC's (49.8, 16.1)."""
    bound = {"sim1": 60.0, "sim2": 20.0}[scenario]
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
    """The ordering the defaults give (all four runs, see the module doc for values):
    the OASMC needs less torque (int tau_R^2, int tau_L^2) and has a smaller heading
    error (int q3^2) in both simulations; the ASMC has the smaller int q1^2 in both.
    The paper reports the OASMC lower in torque by ~16x (Sim I) and ~13x (Sim II);
    here the gap is 1.2-1.3x (Sim I) and 2.3-3x (Sim II)."""
    for sc in ("sim1", "sim2"):
        o, a = paper_runs[(sc, "oasmc")].metrics, paper_runs[(sc, "asmc")].metrics
        print(sc, "oasmc", {k: round(v, 5) for k, v in o.items()})
        print(sc, "asmc ", {k: round(v, 5) for k, v in a.items()})
        assert set(o) == set(METRIC_NAMES)
        assert o["int_tauR_sq"] < a["int_tauR_sq"]
        assert o["int_tauL_sq"] < a["int_tauL_sq"]
        assert o["int_q3_sq"] < a["int_q3_sq"]
        assert a["int_q1_sq"] < o["int_q1_sq"]
        assert all(v > 0 for v in (*o.values(), *a.values()))


@pytest.mark.slow
def test_oasmc_smoother_than_switching_asmc():
    """Over 10 s of Simulation I the OASMC torque's total variation (25.5 measured) is
    well below that of the ASMC with a true sgn (139.8, rk4 on 1e-3 s), < 0.3 times."""
    oasmc = run_scenario("sim1", "oasmc", t_final=10.0)
    sgn = run_scenario("sim1", "asmc", switching="sgn", t_final=10.0)
    assert sgn.settings["method"] == "rk4" and sgn.settings["fixed_step"] == 1e-3
    assert _tv(oasmc) < 0.3 * _tv(sgn)
    assert np.abs(sgn["tau_R"]).max() <= TAU_MAX


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["sim1", "sim2"])
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_table3_converged_in_rtol(scenario, controller):
    """rtol 1e-5 -> 1e-6 (atol 1e-7 -> 1e-8) changes every Table 3 entry by < 1 %."""
    coarse = run_scenario(scenario, controller, rtol=1e-5, atol=1e-7)
    fine = run_scenario(scenario, controller, rtol=1e-6, atol=1e-8)
    assert fine.rhs_calls > coarse.rhs_calls  # the tolerance really was applied
    for k, v in fine.metrics.items():
        assert coarse.metrics[k] == pytest.approx(v, rel=1e-2), k
