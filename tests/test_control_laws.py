"""The symbolic control laws: sig/sat and the C1 saturation, the adaptive law (21),
the kinematic SMC (57)-(63) with either saturation, the error dynamics (54)-(56) and
the NTSMC surface (12)-(15).

Every expected value is derived here independently (by hand-written formulas,
SymPy identities or finite differences), never copied from the library's output.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sm

from symbolic.adaptive import adaptive_gain_rate
from symbolic.codegen import generate
from symbolic.composite_law import composite_law
from symbolic.functions import Sat, SmoothSat, abs_pow, sat, sig, smooth_sat
from symbolic.kinematic_smc import error_dynamics, kinematic_law, posture_error

X = sm.Symbol("x", real=True)


# --------------------------------------------------------------------------- sig, |x|^p
@pytest.mark.parametrize("alpha, beta", [(9, 7), (11, 9), (7, 5), (13, 11)])
def test_sig_is_the_real_odd_power_in_generated_code(alpha, beta, rng):
    """sig(x, a/b) is the real value of x^(a/b) for odd a, b: odd and real for x < 0.

    The real branch is computed independently as the real b-th root of x^a.
    """
    p = sm.Rational(alpha, beta)
    fn = generate("sig", [sig(X, p)], [X])
    xs = rng.uniform(-3.0, 3.0, 40)
    xs[:4] = [-1.0, 1.0, -0.5, 0.0]
    want = [float(sm.real_root(sm.Float(v, 30) ** alpha, beta)) for v in xs]
    got = [fn.scalar(float(v))[0] for v in xs]
    assert all(isinstance(g, float) and math.isfinite(g) for g in got)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)
    vec = fn.vectorized(xs)[0]
    assert vec.dtype == float and np.all(np.isfinite(vec))
    np.testing.assert_allclose(vec, want, rtol=1e-12, atol=1e-15)
    # odd: sig(-x) = -sig(x), and the sign of x is kept
    np.testing.assert_allclose(fn.vectorized(-xs)[0], -vec, rtol=0, atol=0)
    assert np.all(np.sign(vec) == np.sign(xs))


@pytest.mark.parametrize("num, den", [(2, 7), (2, 9), (4, 5)])
def test_abs_pow_is_the_even_power(num, den, rng):
    """|x|^(even/odd) is the real value of x^(num/den): even and >= 0 (eq (15))."""
    p = sm.Rational(num, den)
    fn = generate("abs_pow", [abs_pow(X, p)], [X])
    xs = rng.uniform(-3.0, 3.0, 40)
    want = [float(sm.real_root(sm.Float(v, 30) ** num, den)) for v in xs]
    np.testing.assert_allclose(fn.vectorized(xs)[0], want, rtol=1e-12)
    np.testing.assert_allclose(fn.vectorized(-xs)[0], fn.vectorized(xs)[0], rtol=0, atol=0)
    assert np.all(fn.vectorized(xs)[0] >= 0)
    assert [fn.scalar(float(v))[0] for v in xs] == pytest.approx(want, rel=1e-12)


@pytest.mark.parametrize("alpha, beta", [(9, 7), (11, 9), (7, 5)])
def test_power_identities_of_eq_14(alpha, beta, rng):
    """d/dx sig(x)^(a/b) = (a/b)|x|^phi (phi = a/b - 1) and |x|^phi sig(x)^eps = x
    (eps = 2 - a/b): the identities behind I' = kappa s'^phi (s'^eps/kappa + s'')."""
    p = sm.Rational(alpha, beta)
    phi, eps = p - 1, 2 - p
    fn = generate("powers", [sig(X, p), abs_pow(X, phi) * sig(X, eps)], [X])
    xs = rng.uniform(-2.0, 2.0, 30)
    xs = xs[np.abs(xs) > 0.05]
    h = 1e-6
    fd = (fn.vectorized(xs + h)[0] - fn.vectorized(xs - h)[0]) / (2 * h)
    np.testing.assert_allclose(fd, float(p) * np.abs(xs) ** float(phi), rtol=1e-7)
    np.testing.assert_allclose(fn.vectorized(xs)[1], xs, rtol=1e-13)


def test_sat_is_the_unit_saturation(rng):
    w = sm.Symbol("w", positive=True)
    fn = generate("sat", [sat(X, w), Sat(X).diff(X)], [X, w])
    xs = rng.uniform(-3, 3, 50)
    widths = rng.uniform(0.1, 2, 50)
    np.testing.assert_allclose(fn.vectorized(xs, widths)[0], np.clip(xs / widths, -1, 1))
    assert [fn.scalar(float(a), float(b))[0] for a, b in zip(xs, widths, strict=True)] == (
        pytest.approx(np.clip(xs / widths, -1, 1).tolist())
    )
    np.testing.assert_array_equal(fn.vectorized(xs, 1.0)[1], (np.abs(xs) < 1).astype(float))


def _smooth_sat(z):
    """The C1 saturation, written here: z (3 - z^2)/2 for |z| < 1, sign(z) outside."""
    z = np.asarray(z, dtype=float)
    return np.where(np.abs(z) < 1, z * (3 - z**2) / 2, np.sign(z))


def test_smooth_sat_is_the_c1_saturation(rng):
    """smooth_sat(x, w) = z (3 - z^2)/2 (z = x/w) inside, sign(z) outside; its derivative
    1.5 (1 - z^2) inside and 0 outside, its second derivative -3 z inside and 0 outside,
    in both generated forms (scalar and vectorized)."""
    w = sm.Symbol("w", positive=True)
    fn = generate(
        "smooth_sat",
        [smooth_sat(X, w), SmoothSat(X).diff(X), SmoothSat(X).diff(X, 2)],
        [X, w],
    )
    xs = np.concatenate([rng.uniform(-3, 3, 50), [0.0, 1.0, -1.0]])
    widths = np.concatenate([rng.uniform(0.1, 2, 50), [1.0, 1.0, 1.0]])
    z = xs / widths
    want = _smooth_sat(z)
    np.testing.assert_allclose(fn.vectorized(xs, widths)[0], want, rtol=1e-14, atol=1e-15)
    scalar = [fn.scalar(float(a), float(b))[0] for a, b in zip(xs, widths, strict=True)]
    np.testing.assert_allclose(scalar, want, rtol=1e-14, atol=1e-15)
    inside = np.abs(xs) < 1
    np.testing.assert_allclose(fn.vectorized(xs, 1.0)[1], np.where(inside, 1.5 * (1 - xs**2), 0))
    np.testing.assert_allclose(fn.vectorized(xs, 1.0)[2], np.where(inside, -3 * xs, 0))
    for a in xs:
        assert fn.scalar(float(a), 1.0)[1:] == pytest.approx(
            [1.5 * (1 - a**2) if abs(a) < 1 else 0.0, -3 * a if abs(a) < 1 else 0.0]
        )
    # C1: value and slope continuous at |z| = 1 (the slope 1.5 (1 - z^2) vanishes there)
    eps = 1e-9
    for edge in (-1.0, 1.0):
        lo, hi = fn.scalar(edge - eps, 1.0), fn.scalar(edge + eps, 1.0)
        assert lo[0] == pytest.approx(hi[0], abs=1e-8)
        assert lo[1] == pytest.approx(hi[1], abs=1e-8)
    # odd, exact at numbers, and sympy's derivative agrees with finite differences
    assert SmoothSat(-X) == -SmoothSat(X)
    assert SmoothSat(sm.Rational(1, 2)) == sm.Rational(11, 16)
    assert SmoothSat(sm.S(2)) == 1 and SmoothSat(sm.S(-3)) == -1
    h = 1e-6
    for a in rng.uniform(-0.99, 0.99, 20):
        fd = (_smooth_sat(a + h) - _smooth_sat(a - h)) / (2 * h)
        assert fn.scalar(float(a), 1.0)[1] == pytest.approx(float(fd), rel=1e-7)


def test_kinematic_law_saturation_is_validated():
    with pytest.raises(ValueError, match="saturation = 'tanh'"):
        kinematic_law("tanh")
    default, smooth = kinematic_law(), kinematic_law("smooth")
    assert default["lyapunov_rate"] == smooth["lyapunov_rate"]  # the default
    assert default["pose_outputs"] == smooth["pose_outputs"]
    assert default["lyapunov_rate"].atoms(SmoothSat) and not default["lyapunov_rate"].atoms(Sat)


# --------------------------------------------------------------------------- eq (21)
ADAPT_ARGS = sm.symbols("mu s_abs Xi sigma varsigma width band", real=True)
XI, SIGMA, VARSIGMA, WIDTH, BAND = 0.5, 0.8, 0.08, 0.02, 0.01


@pytest.fixture(scope="module")
def adapt():
    return generate("adapt", [adaptive_gain_rate(*ADAPT_ARGS)], ADAPT_ARGS)


def _rate(adapt, mu, s, **kw):
    p = {"Xi": XI, "sigma": SIGMA, "varsigma": VARSIGMA, "width": WIDTH, "band": BAND, **kw}
    return adapt.scalar(mu, s, p["Xi"], p["sigma"], p["varsigma"], p["width"], p["band"])[0]


def test_adaptive_gain_grows_outside_and_shrinks_inside_the_threshold(adapt, rng):
    """Eq (21) with mu > sigma + band: mu' = Xi |s| sgn(|s| - varsigma) off the width."""
    for mu in rng.uniform(SIGMA + BAND + 1e-6, 5.0, 30):
        for s in rng.uniform(VARSIGMA + WIDTH, 3.0, 5):
            assert _rate(adapt, mu, s) == pytest.approx(XI * s, rel=1e-14)
            assert _rate(adapt, mu, s) > 0
        for s in rng.uniform(1e-4, VARSIGMA - WIDTH, 5):
            assert _rate(adapt, mu, s) == pytest.approx(-XI * s, rel=1e-14)
            assert _rate(adapt, mu, s) < 0
        # inside the sat width: linear in |s| - varsigma, zero at the threshold
        assert _rate(adapt, mu, VARSIGMA) == pytest.approx(0.0, abs=1e-15)
        s = VARSIGMA + 0.3 * WIDTH
        assert _rate(adapt, mu, s) == pytest.approx(XI * s * 0.3, rel=1e-12)


def test_adaptive_gain_floor(adapt, rng):
    """mu <= sigma: mu' = sigma (> 0), whatever |s| is, so mu cannot cross sigma down."""
    for mu in rng.uniform(-1.0, SIGMA, 20):
        for s in rng.uniform(0, 3, 5):
            assert _rate(adapt, mu, s) == SIGMA
    assert _rate(adapt, SIGMA, 0.0) == SIGMA


def test_adaptive_gain_is_continuous(adapt, rng):
    """The regularised law is continuous in mu and |s|: Lipschitz across every switch."""
    eps = 1e-9
    switches_mu = [SIGMA, SIGMA + BAND]
    switches_s = [VARSIGMA - WIDTH, VARSIGMA + WIDTH, VARSIGMA]
    for s in rng.uniform(0, 1, 20):
        for m in switches_mu:
            assert abs(_rate(adapt, m + eps, s) - _rate(adapt, m - eps, s)) < 1e-6
    for mu in rng.uniform(SIGMA - 0.1, 2.0, 20):
        for s in switches_s:
            assert abs(_rate(adapt, mu, s + eps) - _rate(adapt, mu, s - eps)) < 1e-6
    # and on a dense grid: no jump larger than a Lipschitz bound
    mus = np.linspace(SIGMA - 0.05, SIGMA + 0.05, 2001)
    for s in (0.0, 0.03, VARSIGMA, 0.2):
        vals = np.array([_rate(adapt, m, s) for m in mus])
        lip = (XI * s + SIGMA) / BAND
        assert np.max(np.abs(np.diff(vals))) <= lip * (mus[1] - mus[0]) * (1 + 1e-9)


def test_adaptive_gain_tends_to_eq_21(adapt, rng):
    """width, band -> 0: the law is eq (21) itself."""
    for _ in range(50):
        mu = rng.uniform(0, 3)
        s = rng.uniform(0, 0.3)
        want = SIGMA if mu <= SIGMA else XI * s * np.sign(s - VARSIGMA)
        if abs(mu - SIGMA) < 1e-6 or abs(s - VARSIGMA) < 1e-6:
            continue
        got = _rate(adapt, mu, s, width=1e-9, band=1e-9)
        assert got == pytest.approx(want, rel=1e-6, abs=1e-12)


def test_adaptive_gain_never_below_the_floor_when_integrated(adapt):
    """mu' = rate(mu, |s(t)|) with |s| settling below varsigma - width: the gain
    first grows, then decreases, and never falls below sigma (explicit Euler)."""
    mu, dt, s_end = 1.5, 1e-2, 0.03
    trace = []
    for k in range(20000):
        s = 0.5 * math.exp(-k * dt) + s_end
        mu += dt * _rate(adapt, mu, s)
        trace.append(mu)
    trace = np.array(trace)
    assert trace.max() > 1.5  # it grew while |s| > varsigma + width
    assert trace.min() >= SIGMA
    # it settles where the blend balances: b (-Xi s) + (1 - b) sigma = 0
    blend = SIGMA / (SIGMA + XI * s_end)
    assert mu == pytest.approx(SIGMA + blend * BAND, abs=1e-6)


# --------------------------------------------------------------------------- (47)-(56)
def test_error_dynamics_54_56_from_the_posture_error_47_48():
    """d/dt of (47)-(48) along x' = v cos psi, y' = v sin psi, psi' = psidot and the
    reference's xr' = vr cos psir, yr' = vr sin psir, psir' = psidot_r is (54)-(56)."""
    q, (xr, yr, psir, x, y, psi) = posture_error()
    vr, wr, v, w = sm.symbols("vr psidot_r v psidot", real=True)
    rates = {
        xr: vr * sm.cos(psir),
        yr: vr * sm.sin(psir),
        psir: wr,
        x: v * sm.cos(psi),
        y: v * sm.sin(psi),
        psi: w,
    }
    qdot = sm.Matrix([sum(e.diff(s) * r for s, r in rates.items()) for e in q])
    q1, q2, q3 = q
    # (54)-(56), written here from the paper
    paper = sm.Matrix([vr * sm.cos(q3) - v + q2 * w, vr * sm.sin(q3) - q1 * w, wr - w])
    diff = (qdot - paper).applyfunc(lambda e: sm.simplify(sm.expand_trig(e)))
    assert diff == sm.zeros(3, 1)
    # the library's error_dynamics is the same function
    assert sm.simplify(error_dynamics(q, vr, wr, v, w) - paper) == sm.zeros(3, 1)


def test_posture_error_is_the_robot_frame_error(rng):
    q, args = posture_error()
    fn = generate("q", q, args)
    for _ in range(30):
        xr, yr, x, y = rng.uniform(-2, 2, 4)
        psir, psi = rng.uniform(-10, 10, 2)
        q1, q2, q3 = fn.scalar(xr, yr, psir, x, y, psi)
        # rotating (q1, q2) by psi gives the world-frame error
        np.testing.assert_allclose(
            [q1 * math.cos(psi) - q2 * math.sin(psi), q1 * math.sin(psi) + q2 * math.cos(psi)],
            [xr - x, yr - y],
            atol=1e-12,
        )
        assert -math.pi < q3 <= math.pi
        assert math.remainder(q3 - (psir - psi), 2 * math.pi) == pytest.approx(0, abs=1e-12)


# --------------------------------------------------------------------------- (57)-(63)
SATURATIONS = ("smooth", "linear")


@pytest.fixture(scope="module", params=SATURATIONS)
def kin(request):
    law = kinematic_law(request.param)
    by = {s.name: s for s in law["args"]}
    fn = generate(
        f"kin_test_{request.param}", [law["lyapunov_rate"], *law["surfaces"]], law["args"]
    )
    return law, by, fn, request.param


def _kin_point(rng, names, s_range):
    """Random kinematic arguments with |s1|, |s2| in s_range."""
    while True:
        vals = {
            "q1": rng.choice([-1, 1]) * rng.uniform(*s_range),
            "q2": rng.uniform(-0.5, 0.5),
            "vr": rng.uniform(0.1, 1.5),
            "vr_dot": rng.uniform(-1, 1),
            "psidot_r": rng.uniform(-1, 1),
            "vr_ddot": rng.uniform(-1, 1),
            "psidot_r_dot": rng.uniform(-1, 1),
            "v": rng.uniform(-1, 1),
            "psidot": rng.uniform(-1, 1),
            "K1": rng.uniform(0.8, 3),
            "K2": rng.uniform(0.8, 3),
            "phi": 0.05,
            "Xi": 0.5,
            "sigma": 0.8,
            "varsigma": 0.08,
            "width": 0.02,
            "band": 0.01,
        }
        s2_target = rng.choice([-1, 1]) * rng.uniform(*s_range)
        vals["q3"] = s2_target - math.atan(vals["q2"] * vals["vr"])
        d = 1 + vals["vr"] * vals["q1"] / (1 + (vals["q2"] * vals["vr"]) ** 2)
        if abs(vals["q3"]) < 3.0 and abs(d) > 0.2:
            return [vals[n] for n in names]


def test_lyapunov_rate_outside_the_boundary_layer(kin, rng):
    """Theorem 2, eq (63): V' = -K1|s1| - K2|s2| where (either) sat = sgn (|s_i| > phi)."""
    law, by, fn, _ = kin
    names = [s.name for s in law["args"]]
    for _ in range(100):
        vals = _kin_point(rng, names, (0.06, 1.0))
        vdot, s1, s2 = fn.scalar(*vals)
        p = dict(zip(names, vals, strict=True))
        assert abs(s1) > p["phi"] and abs(s2) > p["phi"]
        assert vdot == pytest.approx(-p["K1"] * abs(s1) - p["K2"] * abs(s2), rel=1e-10)


def test_lyapunov_rate_inside_the_boundary_layer(kin, rng):
    """|s_i| < phi: 'linear' V' = -K1 s1^2/phi - K2 s2^2/phi; 'smooth'
    V' = -K1 s1 smooth_sat(s1/phi) - K2 s2 smooth_sat(s2/phi), smooth_sat(z) = z(3-z^2)/2."""
    law, by, fn, saturation = kin
    names = [s.name for s in law["args"]]
    for _ in range(100):
        vals = _kin_point(rng, names, (1e-4, 0.049))
        vdot, s1, s2 = fn.scalar(*vals)
        p = dict(zip(names, vals, strict=True))
        z1, z2 = s1 / p["phi"], s2 / p["phi"]
        if saturation == "smooth":
            want = -p["K1"] * s1 * z1 * (3 - z1**2) / 2 - p["K2"] * s2 * z2 * (3 - z2**2) / 2
        else:
            want = -(p["K1"] * s1**2 + p["K2"] * s2**2) / p["phi"]
        assert vdot == pytest.approx(want, rel=1e-8, abs=1e-14)
        assert vdot < 0


@pytest.mark.parametrize(
    "saturation, used, unused", [("smooth", SmoothSat, Sat), ("linear", Sat, SmoothSat)]
)
def test_lyapunov_rate_symbolically(saturation, used, unused):
    """With the saturations of s_i/phi kept as symbols z_i: V' = -K1 s1 z1 - K2 s2 z2
    exactly; the law uses the chosen saturation only. Inside the layer, with the
    saturations written out here (z/phi or z(3 - z^2)/2 at z = s/phi), V' is the
    formula of the inside test."""
    law = kinematic_law(saturation)
    by = {s.name: s for s in law["args"]}
    s1, s2 = law["surfaces"]
    z1, z2 = sm.symbols("z1 z2", real=True)
    assert not law["lyapunov_rate"].atoms(unused)
    sub = {}
    for a in law["lyapunov_rate"].atoms(used):
        if sm.simplify(a.args[0] - s1 / by["phi"]) == 0:
            sub[a] = z1
        elif sm.simplify(a.args[0] - s2 / by["phi"]) == 0:
            sub[a] = z2
    assert sorted(sub.values(), key=str) == [z1, z2]
    vdot = law["lyapunov_rate"].xreplace(sub)
    want = -by["K1"] * s1 * z1 - by["K2"] * s2 * z2
    assert sm.simplify(sm.together(vdot - want)) == 0

    def inside(z):
        return z * (3 - z**2) / 2 if saturation == "smooth" else z

    phi = by["phi"]
    layer = {a: inside(a.args[0]) for a in law["lyapunov_rate"].atoms(used)}
    want_inside = -by["K1"] * s1 * inside(s1 / phi) - by["K2"] * s2 * inside(s2 / phi)
    assert sm.simplify(sm.together(law["lyapunov_rate"].xreplace(layer) - want_inside)) == 0


def test_sliding_derivative_58():
    """s2' of (58) from (57) and (54)-(56), symbolically for any (u1, u2)."""
    q1, q2, q3, vr, vr_dot, wr, u1, u2 = sm.symbols("q1 q2 q3 vr vr_dot psidot_r u1 u2", real=True)
    s2 = q3 + sm.atan(q2 * vr)
    qd = [vr * sm.cos(q3) - u1 + q2 * u2, vr * sm.sin(q3) - q1 * u2, wr - u2]
    s2dot = s2.diff(q1) * qd[0] + s2.diff(q2) * qd[1] + s2.diff(q3) * qd[2] + s2.diff(vr) * vr_dot
    paper = wr - u2 + (vr * (vr * sm.sin(q3) - q1 * u2) + q2 * vr_dot) / (1 + (q2 * vr) ** 2)
    assert sm.simplify(s2dot - paper) == 0


# --------------------------------------------------------------------------- (12) NTSMC
@pytest.mark.parametrize("alpha, beta", [(9, 7), (11, 9), (7, 5)])
def test_ntsmc_surface_is_real_for_negative_sdot(alpha, beta, rng):
    """I = s + lambda sig(s')^(alpha/beta) of (12), real for s' < 0, in generated code."""
    x1 = sm.Symbol("x1", real=True)
    b, c = sm.symbols("b c", positive=True)
    law = composite_law([-c * x1], [[b]], [x1])
    names = [s.name for s in law["args"]]
    fn = generate("ntsmc", law["outputs"], law["args"])
    # outputs [u1, u, s, sdot, I, det]
    for _ in range(30):
        p = {n: 0.0 for n in names}
        p.update(
            x1=rng.uniform(-2, 2),
            xd_0=rng.uniform(-2, 2),
            xd_dot_0=rng.uniform(-1, 1),
            xdot_0=rng.uniform(-3, 3),
            z_0=rng.uniform(-2, 2),
            u2_0=rng.uniform(-1, 1),
            mu=1.0,
            alpha=alpha,
            beta=beta,
            **{"lambda": rng.uniform(0.1, 2)},
            delta=2.0,
            Xi=0.5,
            sigma=0.8,
            varsigma=0.08,
            width=0.02,
            band=0.01,
            phi=0.05,
            T_f=0.01,
            Q_00=1.0,
            R_00=rng.uniform(0.5, 10),
            a_00=rng.uniform(0.5, 2),
            b=2.0,
            c=1.0,
        )
        out = fn.scalar(*[p[n] for n in names])
        s, sdot, surface = out[2], out[3], out[4]
        u1 = out[0]
        # independent: s = a (x - z), s' = a (x' - f - h u1)
        assert s == pytest.approx(p["a_00"] * (p["x1"] - p["z_0"]), rel=1e-12)
        assert sdot == pytest.approx(
            p["a_00"] * (p["xdot_0"] + p["c"] * p["x1"] - p["b"] * u1), rel=1e-10, abs=1e-12
        )
        real_pow = float(sm.real_root(sm.Float(sdot, 30) ** alpha, beta))
        assert math.isfinite(surface)
        assert surface == pytest.approx(s + p["lambda"] * real_pow, rel=1e-10, abs=1e-12)
