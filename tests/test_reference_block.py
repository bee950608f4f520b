"""The reference generator (eq (71)) and the posture-error block (eqs (47)-(48)).

Initial values are checked against the paper's Section 3.3 and against
derivatives of the paths computed here by finite differences.
"""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest
import sympy as sm

from symbolic.reference import t as T_SYM
from wmr_control.blocks.reference import (
    REFERENCE_SIGNALS,
    posture_error_block,
    ref_initial_heading,
    reference_generator,
)
from wmr_control.core.errors import SimulationError

IDX = {name: i for i, name in enumerate(REFERENCE_SIGNALS)}


def _sim1(t):
    return math.sin(0.6 * t), math.sin(1.2 * t)


def _sim2(t):
    rho = 0.02 * (20 + math.cos(36 * t / 35))
    return rho * math.cos(6 * t / 35), rho * math.sin(6 * t / 35)


PATHS = {"sim1": _sim1, "sim2": _sim2}


def _fd_reference(path, t, h=1e-3):
    """Eq (71) from finite differences of the path (independent of the library)."""
    xs = np.array([path(t + k * h) for k in (-2, -1, 0, 1, 2)])
    d1 = (xs[3] - xs[1]) / (2 * h)
    d2 = (xs[3] - 2 * xs[2] + xs[1]) / h**2
    speed = math.hypot(*d1)
    heading = math.atan2(d1[1], d1[0])
    yaw_rate = (d2[1] * d1[0] - d2[0] * d1[1]) / speed**2
    return xs[2], heading, speed, yaw_rate


def _output(ref, t, psir_int=None):
    x = [ref_initial_heading(ref) if psir_int is None else psir_int]
    return np.asarray(ref.output(t, x, []))


def test_sim1_initial_values_are_the_papers():
    """Sec. 3.3: xr = yr = 0, psir = 63.43 deg, vr = 1.34 m/s, psidot_r = 0."""
    ref = reference_generator("sim1")
    y = _output(ref, 0.0)
    assert y[IDX["xr"]] == 0.0 and y[IDX["yr"]] == 0.0
    assert math.degrees(y[IDX["psir"]]) == pytest.approx(63.43, abs=0.005)
    assert y[IDX["vr"]] == pytest.approx(1.34, abs=0.005)
    assert y[IDX["psidot_r"]] == pytest.approx(0.0, abs=1e-12)
    # exactly: vr = sqrt(0.6^2 + 1.2^2), psir = atan(2)
    assert y[IDX["vr"]] == pytest.approx(math.sqrt(0.36 + 1.44), rel=1e-14)
    assert y[IDX["psir"]] == pytest.approx(math.atan(2.0), rel=1e-14)


def test_sim2_initial_values_are_the_papers():
    """Sec. 3.3: (0.42, 0), psir = 90 deg, vr = 0.07 m/s (the paper rounds
    0.42 * 6/35 = 0.072).

    The paper also prints psidot_r(0) = 0.033 rad/s. Eq (71) applied to (72) gives
    0.4653 rad/s (checked here against finite differences of the path): the
    circle alone contributes vr/rho = 0.072/0.42 = 0.171 rad/s and the ripple's
    radial acceleration 0.02 (36/35)^2 = 0.0212 m/s^2 the rest. The paper's 0.033
    is not reproduced by eq (71); it is close to |xr''(0)| = 0.0335 m/s^2.
    """
    ref = reference_generator("sim2")
    y = _output(ref, 0.0)
    assert y[IDX["xr"]] == pytest.approx(0.42, abs=1e-14)
    assert y[IDX["yr"]] == pytest.approx(0.0, abs=1e-14)
    assert math.degrees(y[IDX["psir"]]) == pytest.approx(90.0, abs=1e-9)
    assert y[IDX["vr"]] == pytest.approx(0.07, abs=0.005)
    assert y[IDX["vr"]] == pytest.approx(0.42 * 6 / 35, rel=1e-13)
    _, _, _, yaw_rate = _fd_reference(_sim2, 0.0)
    assert y[IDX["psidot_r"]] == pytest.approx(yaw_rate, rel=1e-5)
    xr_ddot0 = -0.02 * (36 / 35) ** 2 - 0.42 * (6 / 35) ** 2
    assert y[IDX["psidot_r"]] == pytest.approx(-xr_ddot0 / (0.42 * 6 / 35), rel=1e-12)
    assert abs(xr_ddot0) == pytest.approx(0.033, abs=0.001)


@pytest.mark.parametrize("name", ["sim1", "sim2"])
def test_reference_signals_equal_finite_differences_of_the_path(name, rng):
    """Eq (71) and the derivatives vr', vr'', psir'' against finite differences."""
    ref = reference_generator(name)
    path = PATHS[name]
    h = 1e-4
    for t in rng.uniform(0.1, 40.0, 15):
        y = ref.output(t, [0.0], [])  # the branch of psir is checked elsewhere
        pos, heading, speed, yaw_rate = _fd_reference(path, t)
        np.testing.assert_allclose([y[IDX["xr"]], y[IDX["yr"]]], pos, atol=1e-14)
        assert math.remainder(y[IDX["psir"]] - heading, 2 * math.pi) == pytest.approx(0, abs=1e-6)
        assert y[IDX["vr"]] == pytest.approx(speed, rel=1e-6)
        assert y[IDX["psidot_r"]] == pytest.approx(yaw_rate, rel=1e-4, abs=1e-6)
        up, dn = ref.output(t + h, [0.0], []), ref.output(t - h, [0.0], [])
        for sig, der in (("vr", "vr_dot"), ("vr_dot", "vr_ddot"), ("psidot_r", "psidot_r_dot")):
            fd = (up[IDX[sig]] - dn[IDX[sig]]) / (2 * h)
            assert y[IDX[der]] == pytest.approx(fd, rel=1e-5, abs=1e-7), der


def test_psir_is_continuous_over_a_sim1_run():
    """psir follows the heading continuously over 20 s of the figure-eight, where
    atan2 of the path's velocity wraps (at t = 5 pi / 4 s: xr' < 0, yr' changes sign)."""
    ref = reference_generator("sim1", horizon=20.0)
    times = np.linspace(0.0, 20.0, 2001)
    resp = ct.input_output_response(
        ref, times, 0, [ref_initial_heading(ref)], solve_ivp_kwargs={"rtol": 1e-9, "atol": 1e-9}
    )
    psir = resp.outputs[IDX["psir"]]
    assert np.max(np.abs(np.diff(psir))) < 0.5
    wrapped = np.arctan2(1.2 * np.cos(1.2 * times), 0.6 * np.cos(0.6 * times))
    assert np.max(np.abs(np.diff(wrapped))) > math.pi  # atan2 does wrap
    # the same angle modulo 2 pi
    np.testing.assert_allclose(
        np.remainder(psir - wrapped + math.pi, 2 * math.pi) - math.pi, 0, atol=1e-9
    )
    # and it leaves (-pi, pi]: the continuous heading is needed
    assert psir.min() < -math.pi
    # the block's state integrates psidot_r, so it is psir itself up to solver error
    # (it only picks the branch of atan2, which tolerates any error below pi)
    assert np.max(np.abs(resp.states[0] - psir)) < 1e-5


@pytest.mark.parametrize(
    "xr, yr, t_bad",
    [(T_SYM**2, sm.S(0), 0.0), (sm.S(0), (T_SYM - 1) ** 3, 1.0)],
    ids=["t_squared_at_0", "cubic_at_1"],
)
def test_vanishing_speed_is_refused_naming_the_time(xr, yr, t_bad):
    """A path whose speed vanishes (heading undefined) is refused with the time."""
    with pytest.raises(ValueError, match=r"speed vanishes") as err:
        reference_generator((xr, yr), horizon=2.0)
    found = float(str(err.value).split("t = ")[1].split(" s")[0])
    assert found == pytest.approx(t_bad, abs=2e-3)


def _refused_at(path, horizon):
    with pytest.raises(ValueError, match=r"speed vanishes") as err:
        reference_generator(path, horizon=horizon)
    return float(str(err.value).split("t = ")[1].split(" s")[0])


def test_speed_vanishing_between_grid_points_is_refused():
    """xr = sin t, yr = 0: the speed |cos t| vanishes at t = pi/2, between the samples
    of the check's grid; the local minima of the sampled speed are refined."""
    assert _refused_at((sm.sin(T_SYM), sm.S(0)), 5.0) == pytest.approx(math.pi / 2, abs=1e-4)
    # the first zero is named (sin 7t: 7|cos 7t| = 0 at pi/14, 3 pi/14, ...)
    assert _refused_at((sm.sin(7 * T_SYM), sm.S(0)), 20.0) == pytest.approx(math.pi / 14, abs=1e-4)
    # a speed that only dips (sqrt(cos^2 t + 0.01) >= 0.1) is accepted
    reference_generator((sm.sin(T_SYM), T_SYM / 10), horizon=5.0)


@pytest.mark.parametrize(
    "path, horizon, t_bad",
    [
        ((sm.sin(T_SYM), sm.S(0)), math.pi / 2 + 1e-4, math.pi / 2),
        ((sm.sin(T_SYM), sm.S(0)), math.pi / 2 + 3e-4, math.pi / 2),
        # speed |sin(t - 1e-4)|: zero at 1e-4 s, between the first two samples (0, 1 ms)
        ((sm.sin(T_SYM + sm.pi / 2 - sm.Rational(1, 10_000)), sm.S(0)), 2.0, 1e-4),
    ],
    ids=["end_1e-4", "end_3e-4", "start_1e-4"],
)
def test_speed_vanishing_in_an_end_grid_interval_is_refused(path, horizon, t_bad):
    assert _refused_at(path, horizon) == pytest.approx(t_bad, abs=1e-4)


def test_speed_below_min_speed_while_simulating_raises_simulation_error():
    """Beyond the checked horizon the block still refuses a vanishing speed."""
    ref = reference_generator((sm.S(0), T_SYM - T_SYM**2 / 10), horizon=1.0)  # v = 0 at 5 s
    t_near = 5.0 + 1e-9
    with pytest.raises(SimulationError, match=r"t = 5 s.*'vr'") as err:
        ref.output(t_near, [0.0], [])
    assert err.value.time == t_near and err.value.signal == "vr"


def test_speed_exactly_zero_while_simulating_raises_simulation_error():
    """At t = 5 s exactly the speed of (0, t - t^2/10) is 0 (psidot_r divides by it)."""
    ref = reference_generator((sm.S(0), T_SYM - T_SYM**2 / 10), horizon=1.0)
    with pytest.raises(SimulationError, match=r"vr = 0 m/s.*t = 5 s.*'vr'") as err:
        ref.output(5.0, [0.0], [])
    assert err.value.time == 5.0 and err.value.signal == "vr"


def test_callables_path_equals_the_sympy_path(rng):
    """A path given as hand-written derivatives equals the SymPy sim1 path."""
    xs = (
        lambda t: math.sin(0.6 * t),
        lambda t: 0.6 * math.cos(0.6 * t),
        lambda t: -0.36 * math.sin(0.6 * t),
        lambda t: -0.216 * math.cos(0.6 * t),
    )
    ys = (
        lambda t: math.sin(1.2 * t),
        lambda t: 1.2 * math.cos(1.2 * t),
        lambda t: -1.44 * math.sin(1.2 * t),
        lambda t: -1.728 * math.cos(1.2 * t),
    )
    by_callables = reference_generator((xs, ys), horizon=20.0)
    by_sympy = reference_generator("sim1", horizon=20.0)
    by_exprs = reference_generator((sm.sin(3 * T_SYM / 5), sm.sin(6 * T_SYM / 5)), horizon=20.0)
    assert ref_initial_heading(by_callables) == pytest.approx(ref_initial_heading(by_sympy))
    for t in rng.uniform(0, 20, 25):
        a = by_callables.output(t, [1.0], [])
        b = by_sympy.output(t, [1.0], [])
        c = by_exprs.output(t, [1.0], [])
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(c, b, rtol=1e-14, atol=1e-14)


def test_reference_generator_validation():
    with pytest.raises(ValueError, match="path = 'sim3'"):
        reference_generator("sim3")
    with pytest.raises(TypeError, match="path must be"):
        reference_generator(42)
    with pytest.raises(ValueError, match="horizon"):
        reference_generator("sim1", horizon=0.0)
    with pytest.raises(ValueError, match="min_speed"):
        reference_generator("sim1", min_speed=-1.0)
    with pytest.raises(ValueError, match=r"t only.*'a'"):
        reference_generator((sm.Symbol("a") * T_SYM, T_SYM))


def test_reference_block_signals():
    ref = reference_generator("sim1")
    assert ref.ninputs == 0 and ref.state_labels == ["psir_int"]
    assert ref.output_labels == list(REFERENCE_SIGNALS)
    # the state's rate is psidot_r
    for t in (0.3, 2.0, 7.1):
        assert ref.dynamics(t, [0.0], [])[0] == pytest.approx(ref.output(t, [0.0], [])[5])


def test_posture_error_block_is_47_48(rng):
    """q is the world-frame error rotated into the robot frame; q3 in (-pi, pi]."""
    blk = posture_error_block()
    assert blk.nstates == 0 and blk.output_labels == ["q1", "q2", "q3"]
    for _ in range(30):
        xr, yr, x, y = rng.uniform(-3, 3, 4)
        psir, psi = rng.uniform(-12, 12, 2)
        q = blk.output(0.0, [], [xr, yr, psir, x, y, psi])
        rot = np.array([[math.cos(psi), math.sin(psi)], [-math.sin(psi), math.cos(psi)]])
        np.testing.assert_allclose(q[:2], rot @ [xr - x, yr - y], atol=1e-12)
        assert -math.pi < q[2] <= math.pi
        assert math.cos(q[2]) == pytest.approx(math.cos(psir - psi), abs=1e-12)
        assert math.sin(q[2]) == pytest.approx(math.sin(psir - psi), abs=1e-12)
