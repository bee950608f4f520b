"""The C controller and its Python forms agree: the same arithmetic in the
sampled loop (bit for bit), the same status code at extreme inputs, the
same parameter rules."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sm
from test_ccode import cache  # noqa: F401  (the generated code's folder, one per module)

from wmr_control.engine.ccode import c_compiler

pytestmark = [
    pytest.mark.skipif(
        c_compiler() is None, reason="no C compiler on this machine ($CC, cc, gcc or clang)"
    ),
    pytest.mark.usefixtures("cache"),
]

CONTROLLERS = ("oasmc", "asmc")


@pytest.fixture(scope="module")
def compiled(request):
    """``{controller: (C library, Python discrete block)}``, compiled once."""
    request.getfixturevalue("cache")  # generated code in the tests' folder
    from wmr_control.loop.controller import c_controller, discrete_controller

    return {
        name: (c_controller(name, sample_time=0.005), discrete_controller(name, sample_time=0.005))
        for name in CONTROLLERS
    }


def _plausible(rng, dp) -> np.ndarray:
    """A state and input near the reference (most guards hold there)."""
    ref = dict(
        xr=rng.uniform(-1, 1),
        yr=rng.uniform(-1, 1),
        psir=rng.uniform(-4, 4),
        vr=rng.uniform(0.2, 1.5),
        vr_dot=rng.uniform(-1, 1),
        psidot_r=rng.uniform(-2, 2),
        vr_ddot=rng.uniform(-2, 2),
        psidot_r_dot=rng.uniform(-3, 3),
    )
    meas = dict(
        x=ref["xr"] + rng.normal(0, 0.2),
        y=ref["yr"] + rng.normal(0, 0.2),
        psi=ref["psir"] + rng.normal(0, 0.5),
        v=rng.uniform(0.0, 1.5),
        psidot=rng.uniform(-2, 2),
    )
    x = [rng.uniform(0.8, 3.0) if dp.roles.get(s) == "gain" else rng.uniform(-1, 1)
         for s in dp.state_labels]  # fmt: skip
    return np.array([*x, *({**ref, **meas}[n] for n in dp.input_labels)])


#: ±0, the smallest denormal and normal, the largest doubles, infinities, NaN.
EXTREME = (0.0, -0.0, 5e-324, -5e-324, 2.2250738585072014e-308, 1e308, -1e308,
           float("inf"), float("-inf"), float("nan"))  # fmt: skip


@pytest.mark.parametrize("name", CONTROLLERS)
def test_status_codes_agree_at_extreme_inputs(compiled, name):
    """4 000 plausible samples with one or two entries extreme: the C step
    and the Python step return the same code (a math error of CPython ends
    as IEEE arithmetic ends it, engine.ieee), and the same results when it
    is 0."""
    lib, py = compiled[name]
    dp = py.program
    params, vector, fn = lib.params(py.params), dp.vector(py.params), py.step_function
    n_states = len(dp.state_labels)
    rng = np.random.default_rng(20261218)
    codes, differ = {}, []
    for _ in range(4000):
        xu = _plausible(rng, dp)
        for k in rng.choice(xu.size, size=rng.integers(1, 3), replace=False):
            xu[k] = EXTREME[rng.integers(len(EXTREME))]
        code, y, x1 = lib.evaluate(params, xu[:n_states], xu[n_states:])
        out = [0.0] * (dp.n_outputs + n_states)
        expected = fn(0.0, xu.tolist(), vector, out)
        codes[expected] = codes.get(expected, 0) + 1
        if code != expected:
            differ.append((expected, code, xu.tolist()))
        elif code == 0:
            np.testing.assert_allclose(np.concatenate([y, x1]), out, rtol=1e-12, atol=0)
    assert not differ, f"{len(differ)} codes differ (python, C, inputs): {differ[:3]}"
    # The probe reaches every kind of code: success, guards, non-finite results.
    assert codes.get(0, 0) > 100 and any(c > 0 for c in codes) and any(c < 0 for c in codes)


def _wiring_probe(monkeypatch, loop):
    """Record, at every sample of ``loop``, the controller's values as the
    loop's Python update, the C library and the program's Python step
    compute them from the same inputs."""
    from wmr_control.engine.discrete import python_step
    from wmr_control.loop import sampled_c

    original = sampled_c.c_update
    rows = []

    def recording(loop_, update, values):
        dp = loop_._c.dp
        w = sampled_c.wiring(loop_.definition, dp)
        params = loop_._c.params({k: values.values[k] for k in dp.defaults()})
        vector = dp.vector({k: values.values[k] for k in dp.defaults()})
        fn = python_step(dp)
        inner = original(loop_, update, values)

        def run(t, x, p, out):
            status = update(t, x, p, out)
            assert status == 0
            xu = [float(x[i]) for i in w.states] + [float(out[i]) for i in w.inputs]
            n = len(w.states)
            _, y, x1 = loop_._c.evaluate(params, xu[:n], xu[n:])
            ref = [0.0] * (len(y) + len(x1))
            assert fn(float(t), xu, vector, ref) == 0
            in_loop = [out[i] for i in (*w.outputs, *w.next_states)]
            rows.append((in_loop, [*y, *x1], ref))
            return inner(t, x, p, out)

        return run

    monkeypatch.setattr(sampled_c, "c_update", recording)
    return rows


@pytest.mark.parametrize("name", CONTROLLERS)
def test_the_loop_runs_the_arithmetic_of_the_c_library(monkeypatch, name):
    """Over 1 s of the sampled loop (200 samples), the controller's outputs
    and next state are equal to the bit in the loop's Python update, in the
    C library and in the discrete program's Python step."""
    from wmr_control.loop.sampled import sampled_loop

    loop = sampled_loop("sim1", controller=name, sample_time=0.005, implementation="c")
    rows = _wiring_probe(monkeypatch, loop)
    loop.simulate(1.0)
    assert len(rows) == 201
    for in_loop, c, python in rows:
        assert in_loop == python
        assert c == python


def test_the_parts_are_renamed_apart_keeping_the_order_of_operations():
    """The loop renames each part's symbols with a suffix: every sum and
    product keeps its order (a prefix changes it, hence the rounding)."""
    from symbolic.program import Program, Stage, program_source
    from wmr_control.engine.hybrid import _APART

    names = ["kin_phi", "x_a", "u_x", "s_q1", "d_v", "r_b_K1", "i_k_0_e"]
    syms = [sm.Symbol(n, real=True) for n in names]
    expr = sum(a * b for a, b in zip(syms, syms[1:])) + syms[0] * syms[-1]

    def text(e, args):  # printed by position: equal text, equal order of operations
        stage = Stage("s", (sm.Symbol("y", real=True),), (e,))
        return program_source(Program("f", sm.Symbol("t"), tuple(args), (), (stage,), ()))

    for i in range(1, len(names)):  # rename all but a parameter-like first one
        renamed = {s: sm.Symbol(s.name + _APART + "controller", real=True) for s in syms[i:]}
        assert text(expr.xreplace(renamed), [renamed.get(s, s) for s in syms]) == text(expr, syms)
    prefixed = {s: sm.Symbol("d_" + s.name, real=True) for s in syms[1:]}
    assert text(expr.xreplace(prefixed), [prefixed.get(s, s) for s in syms]) != text(expr, syms)


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("low", "1", "low = '1' must be a number"),
        ("high", True, "high = True must be a number"),
        ("matrix", [["P_a", 0], [0, 1]], "matrix must be a SymPy matrix"),
    ],
)
def test_a_rule_refuses_a_string_for_sympy(field, value, message):
    """No text of a rule's data reaches SymPy's parser (sympify)."""
    from wmr_control.engine.declaration import Constraint
    from wmr_control.engine.rules import rule_form

    kind = "condition" if field == "matrix" else "ratio"
    c = Constraint("r", kind, ("a", "b"), "bad", **{field: value})
    with pytest.raises(TypeError, match=message):
        rule_form(c, {"a": None, "b": None})
